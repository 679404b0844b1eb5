//! `aip sim`: one simulated user assembles the toolbox in the simulated cell, with the
//! executive of `aip-primitives` (anticipative, reactive, or both to compare) and the
//! sequencer's eq. (1) in the loop, all in one process (no zenoh).

use std::path::PathBuf;

use aip_arm_sim::cell::CellLayout;
use aip_arm_sim::world::{Fidelity, World, WorldConfig};
use aip_core::LookupTable;
use aip_core::lookup::Init;
use aip_core::model::Model;
use aip_primitives::executive::{ExecConfig, Executive, Mode};
use aip_primitives::harness::{self, RunResult};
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
    /// Lookup table (default: the shipped data/sequences.txt, embedded).
    #[arg(long)]
    table: Option<PathBuf>,
    /// Interaction ProMP model (default: trained at start from the shipped demonstrations).
    #[arg(long)]
    model: Option<PathBuf>,
    /// anticipative, reactive, or compare (both, and the reduction per part type).
    #[arg(long, default_value = "compare")]
    mode: String,
    /// Arm fidelity: physics (rapier) or kinematic.
    #[arg(long, default_value = "physics")]
    fidelity: Fidelity,
    /// Seed of the human's randomness.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Cell seconds per wall second (1 = real time); default: as fast as possible. The same
    /// code runs either way.
    #[arg(long)]
    time_scale: Option<f64>,
}

/// The default model: trained at start from the shipped demonstrations.
pub use aip_primitives::default_model;

fn once(mode: Mode, a: &SimArgs, labels: &[String], table: &LookupTable, model: &Model) -> Result<RunResult> {
    let cfg = WorldConfig { fidelity: a.fidelity, seed: a.seed, ..WorldConfig::default() };
    let mut world = World::new(cfg, labels.to_vec()).map_err(anyhow::Error::msg)?;
    let mut exec = Executive::new(ExecConfig { mode, ..ExecConfig::default() }, CellLayout::default_cell(), model.clone(), table.clone())
        .map_err(anyhow::Error::msg)?;
    let pacer = aip_arm_sim::world::Pacer::new(a.time_scale.unwrap_or(f64::INFINITY));
    let r =
        harness::run_with(&mut world, &mut exec, Some((table, Init::MostFrequent)), 200.0 * labels.len() as f64, |t| pacer.wait_until(t));
    if !r.rejected.is_empty() {
        bail!("the arm rejected commands: {:?}", r.rejected);
    }
    if !world.finished() {
        bail!("the assembly did not finish within {:.0} cell seconds", world.now());
    }
    println!("\n{mode:?}:");
    println!("{:>4}  {:<5} {:<6} {:<12} {:>10} {:>10} {:>8}", "step", "want", "got", "pre-trigger", "asked (s)", "got (s)", "wait (s)");
    for s in &r.steps {
        let pre = match (s.report.pretriggered, s.report.correct) {
            (false, _) => "-".to_string(),
            (true, true) => "right".to_string(),
            (true, false) => "wrong".to_string(),
        };
        println!(
            "{:>4}  {:<5} {:<6} {:<12} {:>10.2} {:>10.2} {:>8.2}",
            s.report.step + 1,
            s.wanted,
            s.delivered,
            pre,
            s.requested_at,
            s.delivered_at,
            s.wait()
        );
    }
    Ok(r)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The lookup table (`--table`, or the shipped one) and the sequence to assemble: `--sequence`,
/// or row `--user` (default 0) of the table. Shared by `aip sim` and `aip cell`.
pub fn scenario(table: Option<&std::path::Path>, sequence: Option<&str>, user: Option<usize>) -> Result<(LookupTable, Vec<String>)> {
    let (text, name) = match table {
        Some(p) => (std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", p.display()))?, p.display().to_string()),
        None => (SHIPPED_TABLE.to_string(), "data/sequences.txt (embedded)".to_string()),
    };
    let table = LookupTable::parse(&text, &name, None)?;
    let labels: Vec<String> = match (sequence, user) {
        (Some(s), _) => s.split_whitespace().map(String::from).collect(),
        (None, u) => {
            let u = u.unwrap_or(0);
            table.row(u).ok_or_else(|| anyhow::anyhow!("--user {u}: {name} has users 0..{}", table.rows() - 1))?
        }
    };
    Ok((table, labels))
}

pub fn run(a: SimArgs) -> Result<()> {
    let (table, labels) = scenario(a.table.as_deref(), a.sequence.as_deref(), a.user)?;
    if let Some(s) = a.time_scale
        && !(s > 0.0 && s.is_finite())
    {
        bail!("--time-scale {s}: must be a positive number");
    }
    CellLayout::default_cell().toolbox.check_prefix(&labels).map_err(|e| anyhow::anyhow!("scenario: {e}"))?;
    let model = match &a.model {
        Some(p) => Model::load(p)?,
        None => default_model()?,
    };
    let modes: Vec<Mode> = match a.mode.as_str() {
        "compare" => vec![Mode::Reactive, Mode::Anticipative],
        m => vec![m.parse().map_err(anyhow::Error::msg)?],
    };
    eprintln!("simulated cell ({:?}), {} handovers: {}", a.fidelity, labels.len(), labels.join(" "));
    let wall = std::time::Instant::now();
    let mut results = vec![];
    for m in &modes {
        results.push((*m, once(*m, &a, &labels, &table, &model)?));
    }
    println!("\n{:<6} {:>11} {:>10} {:>13} {:>13} {:>10}", "part", "mode", "handovers", "mean wait (s)", "right pre (n)", "reduction");
    let reactive = results.iter().find(|(m, _)| *m == Mode::Reactive).map(|(_, r)| r.clone());
    for ty in ["plate", "screw"] {
        for (m, r) in &results {
            let all: Vec<f64> = r.steps.iter().filter(|s| s.report.interaction == ty).map(|s| s.wait()).collect();
            let right: Vec<f64> = r.steps.iter().filter(|s| s.report.interaction == ty && s.report.correct).map(|s| s.wait()).collect();
            let red = match (&reactive, m) {
                (Some(rr), Mode::Anticipative) if !right.is_empty() => {
                    let rw: Vec<f64> = rr.steps.iter().filter(|s| s.report.interaction == ty).map(|s| s.wait()).collect();
                    format!("{:.1} %", 100.0 * (1.0 - mean(&right) / mean(&rw)))
                }
                _ => "-".into(),
            };
            let shown = if *m == Mode::Anticipative && !right.is_empty() { mean(&right) } else { mean(&all) };
            println!("{ty:<6} {:>11} {:>10} {:>13.2} {:>13} {:>10}", format!("{m:?}").to_lowercase(), all.len(), shown, right.len(), red);
        }
    }
    println!(
        "(the anticipative mean wait and the reduction count the handovers whose pre-trigger was right, as the paper's Table 1; paper: plate 37 %, screw 35 %)"
    );
    eprintln!("done in {:.1} wall seconds", wall.elapsed().as_secs_f64());
    Ok(())
}
