//! `aip sim`: one simulated user assembles the toolbox in the simulated cell, with the executive
//! node that the primitives service runs (anticipative, reactive, or both to compare) and the
//! sequencer's eq. (1) in the loop, all in one process (no zenoh): `aip_eval::harness`. It
//! prints what `aip cell` prints (a line per handover, the paper's Table 1) and writes the same
//! `--summary` JSON.

use std::path::{Path, PathBuf};

use aip_arm_sim::scenario::{HumanArgs, ScenarioArgs};
use aip_arm_sim::world::{Fidelity, Pacer, World, WorldConfig};
use aip_cell::{CellFiles, CellLayout};
use aip_core::LookupTable;
use aip_core::forecast::{NextPart, PredictorKind};
use aip_core::lookup::Init;
use aip_core::model::Model;
use aip_eval::{HumanPace, RunOptions, RunOut, print_table, progress_line, summarize};
use aip_primitives::executive::{ExecConfig, Executive, Mode, Pretrigger};
use anyhow::{Result, bail};
use clap::Args;

#[derive(Args)]
pub struct SimArgs {
    /// What the human assembles.
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// The robot and the task.
    #[command(flatten)]
    files: CellFiles,
    /// Interaction ProMP model (default: trained at start from the shipped demonstrations).
    #[arg(long)]
    model: Option<PathBuf>,
    /// anticipative, reactive, or compare (a reactive baseline, then anticipative: Table 1).
    #[arg(long, default_value = "compare")]
    mode: String,
    /// Arm fidelity: physics (rapier) or kinematic.
    #[arg(long, default_value = "physics")]
    fidelity: Fidelity,
    /// Seed of the human's randomness.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// How the human paces the work.
    #[command(flatten)]
    human: HumanArgs,
    /// Cell seconds per wall second (1 = real time); default: as fast as possible. The same
    /// code runs either way.
    #[arg(long)]
    time_scale: Option<f64>,
    /// Write the summary as JSON to this file (the format of `aip cell --summary`).
    #[arg(long)]
    summary: Option<PathBuf>,
    /// The sequencer's next-part predictor: forecast (the distribution, with the task's rules)
    /// or nn (eq. 1 of the paper), as `aip cell --predictor`.
    #[arg(long, default_value_t = PredictorKind::Forecast)]
    predictor: PredictorKind,
    /// When the robot pre-triggers: always (the paper) or expected (the least expected wait:
    /// pre-grasp, hedge or rest), as `aip cell --pretrigger`.
    #[arg(long, default_value = "always")]
    pretrigger: Pretrigger,
    /// End the handover trajectory on eq. (7)'s own posture instead of IK of the handover point
    /// its posterior predicts, as `aip-primitives --no-handover-ik`.
    #[arg(long)]
    no_handover_ik: bool,
    /// Recognition's eq. (4) prior: the forecast's type probabilities mixed with the uniform
    /// prior by this weight in [0, 1] (1: the paper's uniform prior), as
    /// `aip-primitives --task-prior-floor`.
    #[arg(long, default_value_t = aip_primitives::executive::TASK_PRIOR_FLOOR, value_parser = aip_primitives::service::weight, allow_hyphen_values = true)]
    task_prior_floor: f64,
}

/// The model of `path`, or the cell's default (trained from the shipped demonstrations).
pub fn model(path: Option<&Path>, layout: &CellLayout) -> Result<Model> {
    match path {
        Some(p) => Ok(Model::load(p)?),
        None => aip_cell::shipped::default_model(layout),
    }
}

/// One run in one process, as `aip cell` runs it over zenoh.
pub struct SimRun<'a> {
    /// The cell.
    pub layout: &'a CellLayout,
    /// The sequence to assemble.
    pub labels: &'a [String],
    /// The sequencer's table (and the executive's, after a mismatch).
    pub table: &'a LookupTable,
    /// The primitives.
    pub model: &'a Model,
    /// Arm fidelity.
    pub fidelity: Fidelity,
    /// Seed of the human.
    pub seed: u64,
    /// The human's pace (work time, patience).
    pub human: &'a HumanArgs,
    /// Cell seconds per wall second (infinite: as fast as possible).
    pub time_scale: f64,
    /// The sequencer's predictor (over `table`).
    pub predictor: PredictorKind,
    /// When the executive pre-triggers.
    pub pretrigger: Pretrigger,
    /// [`ExecConfig::handover_ik`].
    pub handover_ik: bool,
    /// [`ExecConfig::task_prior_floor`].
    pub task_prior_floor: Option<f64>,
}

impl SimRun<'_> {
    /// Runs the assembly in `mode`, printing a line per handover.
    pub fn run(&self, mode: Mode) -> Result<RunOut> {
        let cfg = self.human.apply(WorldConfig { fidelity: self.fidelity, seed: self.seed, ..WorldConfig::default() });
        let mut world = World::with_layout(self.layout.clone(), cfg, self.labels.to_vec()).map_err(anyhow::Error::msg)?;
        let exec = Executive::new(
            ExecConfig {
                mode,
                pretrigger: self.pretrigger,
                handover_ik: self.handover_ik,
                task_prior_floor: self.task_prior_floor,
                ..ExecConfig::default()
            },
            self.layout.clone(),
            self.model.clone(),
            self.table.clone(),
        )
        .map_err(anyhow::Error::msg)?;
        let pacer = Pacer::new(self.time_scale);
        let predictor =
            NextPart::new(self.predictor, self.table.clone(), &self.layout.toolbox, Init::MostFrequent).map_err(anyhow::Error::msg)?;
        let mut predict = |h: &[String]| predictor.predict(h).ok();
        let opts = RunOptions { max_time: 200.0 * self.labels.len() as f64, ..RunOptions::default() };
        let wall = std::time::Instant::now();
        let r = aip_eval::run(&mut world, exec, Some(&mut predict), &opts, |t| pacer.wait_until(t), |_, _| {});
        if !r.rejected.is_empty() {
            bail!("the arm rejected commands: {:?}", r.rejected);
        }
        for s in r.out.steps.values() {
            println!("{}", progress_line(s, self.labels.len()));
        }
        if !world.finished() {
            bail!("the assembly did not finish within {:.0} cell seconds", world.now());
        }
        let mut out = r.out;
        out.wall_s = wall.elapsed().as_secs_f64();
        Ok(out)
    }
}

pub fn run(a: SimArgs) -> Result<()> {
    aip_node::init_tracing_default("warn");
    let layout = a.files.layout()?;
    let (table, labels) = a.scenario.load(&layout.toolbox)?;
    if let Some(s) = a.time_scale
        && !(s > 0.0 && s.is_finite())
    {
        bail!("--time-scale {s}: must be a positive number");
    }
    let model = model(a.model.as_deref(), &layout)?;
    let (baseline_mode, mode) = match a.mode.as_str() {
        "compare" => (Some(Mode::Reactive), Mode::Anticipative),
        m => (None, m.parse().map_err(anyhow::Error::msg)?),
    };
    eprintln!("simulated cell ({}), {} handovers: {}", a.fidelity, labels.len(), labels.join(" "));
    let sim = SimRun {
        layout: &layout,
        labels: &labels,
        table: &table,
        model: &model,
        fidelity: a.fidelity,
        seed: a.seed,
        human: &a.human,
        time_scale: a.time_scale.unwrap_or(f64::INFINITY),
        predictor: a.predictor,
        pretrigger: a.pretrigger,
        handover_ik: !a.no_handover_ik,
        task_prior_floor: Some(a.task_prior_floor),
    };
    let baseline = match baseline_mode {
        Some(b) => {
            println!("reactive baseline (the robot waits for recognition):");
            Some(sim.run(b)?)
        }
        None => None,
    };
    println!("{}:", if mode == Mode::Anticipative { "anticipative (pre-trigger the predicted part)" } else { "reactive" });
    let main = sim.run(mode)?;
    let mut s = summarize(&main, baseline.as_ref(), &labels, &layout);
    s.time_scale = a.time_scale.unwrap_or(0.0);
    s.fidelity = a.fidelity.to_string();
    s.human = Some(HumanPace::of(&a.human.apply(WorldConfig { seed: a.seed, ..WorldConfig::default() })));
    print_table(&s);
    if let Some(p) = &a.summary {
        crate::write_atomic(p, &(serde_json::to_string_pretty(&s)? + "\n"))?;
        eprintln!("summary: {}", p.display());
    }
    eprintln!("done in {:.1} wall seconds", main.wall_s + baseline.as_ref().map(|b| b.wall_s).unwrap_or(0.0));
    Ok(())
}
