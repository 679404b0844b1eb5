//! `aip sim`: one simulated user assembling the toolbox with a purely reactive robot (the
//! paper's semi-autonomous baseline), in the simulated cell, no zenoh.

use std::path::PathBuf;

use aip_arm_sim::scripted::{ReactiveDriver, Timings};
use aip_arm_sim::world::{Event, Fidelity, Pacer, World, WorldConfig};
use aip_core::LookupTable;
use anyhow::{Result, bail};
use clap::Args;

/// The shipped users' table, the default for `--user`.
pub const SHIPPED_TABLE: &str = include_str!("../../../data/sequences.txt");

#[derive(Args)]
pub struct SimArgs {
    /// The user whose sequence to assemble: a row of --table (0-based).
    #[arg(long, conflicts_with = "sequence")]
    user: Option<usize>,
    /// The sequence to assemble, labels separated by white space.
    #[arg(long)]
    sequence: Option<String>,
    /// Lookup table the user is taken from (default: the shipped data/sequences.txt, embedded).
    #[arg(long)]
    table: Option<PathBuf>,
    /// Arm fidelity: physics (rapier) or kinematic.
    #[arg(long, default_value = "physics")]
    fidelity: Fidelity,
    /// Cell seconds per wall second (1 = real time); default as fast as possible.
    #[arg(long)]
    time_scale: Option<f64>,
    /// Seed of the human's randomness.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(a: SimArgs) -> Result<()> {
    let labels: Vec<String> = match (&a.sequence, a.user) {
        (Some(s), _) => s.split_whitespace().map(String::from).collect(),
        (None, u) => {
            let (text, name) = match &a.table {
                Some(p) => {
                    (std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", p.display()))?, p.display().to_string())
                }
                None => (SHIPPED_TABLE.to_string(), "data/sequences.txt (embedded)".to_string()),
            };
            let t = LookupTable::parse(&text, &name, None)?;
            let u = u.unwrap_or(0);
            if u >= t.rows() {
                bail!("--user {u}: {name} has users 0..{}", t.rows() - 1);
            }
            t.row(u).expect("row exists")
        }
    };
    if let Some(s) = a.time_scale {
        if !(s > 0.0) {
            bail!("--time-scale {s}: must be positive");
        }
    }
    let cfg = WorldConfig { fidelity: a.fidelity, seed: a.seed, ..WorldConfig::default() };
    let mut world = World::new(cfg, labels.clone()).map_err(anyhow::Error::msg)?;
    let mut driver = ReactiveDriver::new(Timings::default());
    let pacer = Pacer::new(a.time_scale.unwrap_or(f64::INFINITY));
    let wall = std::time::Instant::now();
    eprintln!("simulated cell ({:?}), {} handovers, reactive robot: {}", a.fidelity, labels.len(), labels.join(" "));
    println!("{:>4}  {:<5} {:>10} {:>10} {:>8}", "step", "part", "asked (s)", "got (s)", "wait (s)");
    let mut waits: Vec<(String, f64)> = vec![];
    let limit = 200.0 * labels.len() as f64;
    while !world.finished() && world.now() < limit {
        let out = world.step();
        driver.on_step(&mut world, &out).map_err(anyhow::Error::msg)?;
        for e in &out.events {
            if let Event::Delivered { step, label, requested_at, at, .. } = e {
                println!("{:>4}  {:<5} {:>10.2} {:>10.2} {:>8.2}", step + 1, label, requested_at, at, at - requested_at);
                waits.push((label.clone(), at - requested_at));
            }
        }
        pacer.wait_until(world.now());
    }
    if !driver.rejected.is_empty() {
        bail!("the arm rejected commands: {:?}", driver.rejected);
    }
    if !world.finished() {
        bail!("the assembly did not finish within {limit} cell seconds");
    }
    for ty in ["plate", "screw"] {
        let w: Vec<f64> = waits.iter().filter(|(l, _)| world.layout.toolbox.interaction_of(l) == Some(ty)).map(|(_, w)| *w).collect();
        if !w.is_empty() {
            println!("{ty}: {} handovers, mean wait {:.2} s", w.len(), w.iter().sum::<f64>() / w.len() as f64);
        }
    }
    eprintln!("done: {:.1} cell seconds in {:.1} wall seconds", world.now(), wall.elapsed().as_secs_f64());
    Ok(())
}
