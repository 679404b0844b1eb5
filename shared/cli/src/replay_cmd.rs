//! `aip replay FILE [--speed X]`: a recording back onto zenoh, on the keys it was recorded from;
//! `aip recover IN OUT`: a recording cut short rewritten complete.

use std::path::PathBuf;

use aip_node::NodeArgs;
use anyhow::{Result, anyhow};
use clap::Args;

#[derive(Args)]
pub struct ReplayArgs {
    /// The MCAP file (from the recorder or `aip cell`).
    file: PathBuf,
    /// Cell seconds per wall second (inf: as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Zenoh options (--cell and --wire are not used: messages go out on their recorded keys,
    /// with their recorded encodings).
    #[command(flatten)]
    node: NodeArgs,
}

pub fn run(a: ReplayArgs) -> Result<()> {
    aip_node::init_tracing_default("warn");
    if a.speed.is_nan() || a.speed <= 0.0 {
        return Err(anyhow!("--speed {}: must be a positive number (or inf)", a.speed));
    }
    let messages = aip_recorder::read(&a.file)?;
    let span = messages.last().map(|m| m.t).unwrap_or(0.0) - messages.first().map(|m| m.t).unwrap_or(0.0);
    eprintln!("{}: {} messages over {:.1} cell s; replaying at {}x", a.file.display(), messages.len(), span, a.speed);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let session = zenoh::open(a.node.zenoh_config()?).await.map_err(|e| anyhow!("cannot open the zenoh session: {e}"))?;
        // give subscribers a moment to see this session before the first message
        tokio::time::sleep(std::time::Duration::from_millis(500)).await;
        let n = aip_recorder::replay(&session, &messages, a.speed, |done, total| {
            eprint!("\rreplayed {done}/{total}");
        })
        .await?;
        eprintln!();
        session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
        eprintln!("replayed {n} messages");
        Ok(())
    })
}

#[derive(Args)]
pub struct RecoverArgs {
    /// The MCAP file to read (complete, or cut short by a killed writer).
    input: PathBuf,
    /// The complete MCAP file to write (replaced if it exists; not the input).
    output: PathBuf,
}

pub fn recover(a: RecoverArgs) -> Result<()> {
    let r = aip_recorder::recover(&a.input, &a.output, aip_recorder::DEFAULT_CHUNK_SIZE)?;
    match &r.cut {
        Some(why) => eprintln!("{}: cut short ({why}); read up to there", a.input.display()),
        None => eprintln!("{}: complete", a.input.display()),
    }
    let records = if r.metadata == 1 { "record" } else { "records" };
    println!("{}: {} messages on {} channels, {} metadata {records}", a.output.display(), r.messages, r.channels, r.metadata);
    Ok(())
}
