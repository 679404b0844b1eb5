//! `aip predict`.

use std::path::PathBuf;

use aip_core::forecast::{NextPart, PredictorKind};
use aip_core::lookup::{Init, LookupTable};
use aip_core::task::Toolbox;
use anyhow::Result;
use clap::Args;

#[derive(Args)]
pub struct PredictArgs {
    /// Lookup table: one demonstrated sequence per line, labels separated by white space.
    #[arg(long)]
    table: PathBuf,
    /// The confirmed actions so far, separated by white space (empty for none).
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    history: String,
    /// What to predict before any action is confirmed.
    #[arg(long, default_value_t = Init::MostFrequent)]
    init: Init,
    /// Only these labels are valid (white-space separated); any other label in the table is an error.
    #[arg(long)]
    alphabet: Option<String>,
    /// Print JSON: {"next","sequence","row","distance","confidence"}, and with `--predictor
    /// forecast` also "distribution": {"labels": [{"name","p"}], "types": [{"name","p"}]}.
    #[arg(long)]
    json: bool,
    /// nn: eq. (1) of the paper (the default here, as documented); forecast: the probability of
    /// every next part with the toolbox's rules (the cell's default).
    #[arg(long, default_value_t = PredictorKind::Nn)]
    predictor: PredictorKind,
    /// Toolbox task file whose rules the forecast obeys (default: the shipped
    /// robots/toolbox.toml, embedded).
    #[arg(long)]
    toolbox: Option<PathBuf>,
}

pub fn run(a: PredictArgs) -> Result<()> {
    let alphabet: Option<Vec<String>> = a.alphabet.map(|s| s.split_whitespace().map(String::from).collect());
    let table = LookupTable::from_path(&a.table, alphabet.as_deref())?;
    let history: Vec<&str> = a.history.split_whitespace().collect();
    let toolbox = match &a.toolbox {
        Some(p) => Toolbox::load(p).map_err(anyhow::Error::msg)?,
        None => Toolbox::default_toolbox(),
    };
    let predictor = NextPart::new(a.predictor, table, &toolbox, a.init).map_err(anyhow::Error::msg)?;
    let p = predictor.predict(&history).map_err(|e| anyhow::anyhow!("--history: {e}"))?;
    if a.json {
        println!("{}", serde_json::to_string(&p)?);
        return Ok(());
    }
    match &p.next {
        Some(n) => println!("next: {n}"),
        None => println!("next: none ({})", p.reason.as_deref().unwrap_or("")),
    }
    if let (Some(row), Some(d)) = (p.row, p.distance) {
        println!("row: {row} (distance {d} over {} steps)", history.len());
        println!("sequence: {}", p.sequence.join(" "));
    }
    if let Some(c) = p.confidence {
        println!("confidence: {c:.3}");
    }
    if let Some(d) = &p.distribution {
        let show = |v: &[aip_core::forecast::Prob]| v.iter().map(|p| format!("{} {:.3}", p.name, p.p)).collect::<Vec<_>>().join(", ");
        println!("types: {}", show(&d.types));
        println!("labels: {}", show(&d.labels));
    }
    Ok(())
}
