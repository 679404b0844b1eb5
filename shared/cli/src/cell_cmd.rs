//! `aip cell`: the whole cell on one computer, no router, no Docker. Each service (sequencer,
//! primitives, arm-sim, recorder) runs its own library code in its own zenoh session, peers on
//! loopback; this command's own session is the one they all connect to (and the one `-l`
//! opens to outside clients such as `aip watch` or a zenoh CLI). One simulated user assembles
//! the toolbox; in anticipative mode a reactive run of the same user comes first, as the
//! baseline of the paper's Table 1. Progress per handover, then the table; `--summary` writes
//! it as JSON, `--record` the MCAP recording.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aip_arm_sim::cell::CellLayout;
use aip_arm_sim::world::Fidelity;
use aip_core::LookupTable;
use aip_core::lookup::Init;
use aip_core::model::Model;
use aip_msgs::{
    Clock, Codec, CommandState, Handover, Prediction, Purpose, Recognition, RobotCommand, RobotStatus, SimEvent, SimEventKind, TaskAction,
    Topic,
};
use aip_node::{Node, NodeArgs};
use aip_primitives::executive::{ExecConfig, Executive, Mode};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use serde::Serialize;
use tokio::task::JoinHandle;

#[derive(Args)]
pub struct CellArgs {
    /// The user whose sequence to assemble: a row of --table (0-based). Default: 0.
    #[arg(long, conflicts_with = "sequence")]
    user: Option<usize>,
    /// The sequence to assemble, labels separated by white space.
    #[arg(long)]
    sequence: Option<String>,
    /// Cell seconds per wall second.
    #[arg(long, default_value_t = 10.0)]
    time_scale: f64,
    /// anticipative (after a reactive baseline run of the same user) or reactive.
    #[arg(long, default_value = "anticipative")]
    mode: Mode,
    /// Lookup table (default: the shipped data/sequences.txt, embedded).
    #[arg(long)]
    table: Option<PathBuf>,
    /// Interaction ProMP model (default: trained at start from the shipped demonstrations).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The MCAP recording of the run (the baseline's goes beside it, `<name>-reactive.mcap`).
    #[arg(long, default_value = "aip-cell.mcap")]
    record: PathBuf,
    /// Do not record.
    #[arg(long)]
    no_record: bool,
    /// Wire format of every service: postcard or json (so that a plain zenoh CLI shows it).
    #[arg(long, default_value = "postcard")]
    wire: Codec,
    /// Endpoint on which outside clients can connect to the running cell (repeatable),
    /// e.g. tcp/127.0.0.1:7447. Default: a free loopback port.
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Write the summary as JSON to this file.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Arm fidelity: physics (rapier) or kinematic.
    #[arg(long, default_value = "physics")]
    fidelity: Fidelity,
    /// Seed of the simulated human.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The cell id (keys aip/{cell}/...).
    #[arg(long, env = "AIP_CELL", default_value = "cell")]
    cell: String,
    /// In anticipative mode, skip the reactive baseline run (no reductions then).
    #[arg(long)]
    no_baseline: bool,
}

/// One handover as the cell saw it: the simulation's truth joined with the executive's report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StepRecord {
    /// Task step (0-based).
    pub step: u32,
    /// The part the human wanted (simulation).
    pub wanted: Option<String>,
    /// Its interaction type.
    pub interaction: Option<String>,
    /// When the human's reach started (simulation).
    pub requested_at: Option<f64>,
    /// The part the human got.
    pub delivered: Option<String>,
    /// When.
    pub delivered_at: Option<f64>,
    /// The human's waiting time.
    pub wait_s: Option<f64>,
    /// The sequencer's prediction for this step (eq. 1).
    pub predicted: Option<String>,
    /// The interaction recognition decided (eq. 6).
    pub recognised: Option<String>,
    /// Its posterior at the last update.
    pub posterior: Option<f64>,
    /// The observed fraction of the movement at the last update.
    pub observed_fraction: Option<f64>,
    /// The executive pre-triggered a pre-grasp before the request.
    pub pretriggered: bool,
    /// ... of the right type.
    pub correct: bool,
    /// The executive's own waiting time (from the reach onset it detected).
    pub report_wait_s: Option<f64>,
}

/// What one run measured.
#[derive(Debug, Clone, Default)]
pub struct RunOut {
    /// Mode of the run.
    pub mode: Option<Mode>,
    /// Per step.
    pub steps: BTreeMap<u32, StepRecord>,
    /// Pre-grasp durations (type, s), start to done.
    pub pregrasp: Vec<(String, f64)>,
    /// Grasp + handover durations (type, s), grasp start to the part taken.
    pub handover: Vec<(String, f64)>,
    /// The human had every part.
    pub finished: bool,
    /// Cell time at the end.
    pub cell_s: f64,
    /// Wall time of the run.
    pub wall_s: f64,
}

/// The robot's motion durations as Table 1 counts them, from the commands and statuses a run
/// passed: pre-grasp from its start to its end; grasp + handover from the grasp's start to the
/// end of the handover. Only a command's first `done` counts: the arm re-announces its newest
/// command's state. Shared by `aip cell` (zenoh) and `aip eval` (in one process).
#[derive(Debug, Default)]
pub struct MotionTimes {
    /// Every command by id, its start the earliest of its revisions.
    pub cmds: BTreeMap<u64, RobotCommand>,
    grasp_start: BTreeMap<u32, f64>,
    done: std::collections::BTreeSet<u64>,
}

impl MotionTimes {
    /// A command (or a revision of one) sent.
    pub fn command(&mut self, c: &RobotCommand) {
        let start = self.cmds.get(&c.id).map(|o| o.start.min(c.start)).unwrap_or(c.start);
        self.cmds.insert(c.id, RobotCommand { start, ..c.clone() });
    }

    /// A status: a command's first `done` adds its duration to `out` (`ty`: a part's type).
    pub fn status(&mut self, s: &RobotStatus, out: &mut RunOut, ty: impl Fn(&str) -> String) {
        if s.state != CommandState::Done || !self.done.insert(s.id) {
            return;
        }
        let Some(c) = self.cmds.get(&s.id) else { return };
        match (c.purpose, c.grasp) {
            (Purpose::PreGrasp, _) => out.pregrasp.push((ty(&c.part), s.stamp - c.start)),
            (Purpose::Handover, Some(true)) => {
                self.grasp_start.insert(c.step, c.start);
            }
            (Purpose::Handover, Some(false)) => {
                if let Some(g) = self.grasp_start.get(&c.step) {
                    out.handover.push((ty(&c.part), s.stamp - g))
                }
            }
            _ => {}
        }
    }
}

/// Per part type, as the paper's Table 1 (plus what it leaves out).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TypeSummary {
    pub count: usize,
    pub correct: usize,
    pub pregrasp_s: Option<f64>,
    pub handover_s: Option<f64>,
    pub wait_s: Option<f64>,
    pub reactive_wait_s: Option<f64>,
    pub reduction: Option<f64>,
    pub mismatch_wait_s: Option<f64>,
}

/// The `--summary` JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub mode: String,
    pub steps: usize,
    pub delivered: usize,
    pub mismatches: usize,
    pub saved_s: Option<f64>,
    pub net_reduction: Option<f64>,
    pub per_type: BTreeMap<String, TypeSummary>,
    /// Handovers where the human got another part than the one wanted.
    pub wrong_parts: usize,
    pub sequence: Vec<String>,
    pub time_scale: f64,
    pub fidelity: String,
    pub cell_s: f64,
    pub wall_s: f64,
    pub baseline_wall_s: Option<f64>,
    pub recording: Option<String>,
    pub handovers: Vec<StepRecord>,
    pub baseline_handovers: Vec<StepRecord>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn ty_of(layout: &CellLayout, r: &StepRecord) -> Option<String> {
    r.interaction.clone().or_else(|| r.wanted.as_deref().and_then(|l| layout.toolbox.interaction_of(l)).map(String::from))
}

/// The summary of a run against its baseline (`None`: no comparison).
pub fn summarize(main: &RunOut, baseline: Option<&RunOut>, labels: &[String], layout: &CellLayout) -> Summary {
    let anticipative = main.mode == Some(Mode::Anticipative);
    let mut per_type = BTreeMap::new();
    let types: Vec<String> = layout.toolbox.interactions.values().cloned().collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    for t in &types {
        let of = |r: &RunOut| r.steps.values().filter(|s| ty_of(layout, s).as_deref() == Some(t.as_str())).cloned().collect::<Vec<_>>();
        let steps = of(main);
        let waits = |f: &dyn Fn(&StepRecord) -> bool| steps.iter().filter(|s| f(s)).filter_map(|s| s.wait_s).collect::<Vec<f64>>();
        let right = waits(&|s| s.pretriggered && s.correct);
        let wrong = waits(&|s| s.pretriggered && !s.correct);
        let all = waits(&|_| true);
        let wait_s = if anticipative { mean(&right) } else { mean(&all) };
        let reactive_wait_s = match baseline {
            Some(b) => mean(&of(b).iter().filter_map(|s| s.wait_s).collect::<Vec<_>>()),
            None if !anticipative => mean(&all),
            None => None,
        };
        let reduction = match (anticipative, wait_s, reactive_wait_s) {
            (true, Some(w), Some(r)) if r > 0.0 => Some(1.0 - w / r),
            _ => None,
        };
        let durations = |v: &[(String, f64)]| mean(&v.iter().filter(|(k, _)| k == t).map(|(_, d)| *d).collect::<Vec<_>>());
        per_type.insert(
            t.clone(),
            TypeSummary {
                count: steps.len(),
                correct: steps.iter().filter(|s| s.pretriggered && s.correct).count(),
                pregrasp_s: durations(&main.pregrasp),
                handover_s: durations(&main.handover),
                wait_s,
                reactive_wait_s,
                reduction,
                mismatch_wait_s: mean(&wrong),
            },
        );
    }
    let total = |r: &RunOut| r.steps.values().filter_map(|s| s.wait_s).sum::<f64>();
    let (saved_s, net_reduction) = match (anticipative, baseline) {
        (true, Some(b)) if total(b) > 0.0 => (Some(total(b) - total(main)), Some(1.0 - total(main) / total(b))),
        _ => (None, None),
    };
    Summary {
        mode: if anticipative { "anticipative" } else { "reactive" }.into(),
        steps: labels.len(),
        delivered: main.steps.values().filter(|s| s.delivered.is_some()).count(),
        mismatches: main.steps.values().filter(|s| s.pretriggered && !s.correct).count(),
        saved_s,
        net_reduction,
        per_type,
        wrong_parts: main.steps.values().filter(|s| s.delivered.is_some() && s.delivered != s.wanted).count(),
        sequence: labels.to_vec(),
        time_scale: 0.0,
        fidelity: String::new(),
        cell_s: main.cell_s,
        wall_s: main.wall_s,
        baseline_wall_s: baseline.map(|b| b.wall_s),
        recording: None,
        handovers: main.steps.values().cloned().collect(),
        baseline_handovers: baseline.map(|b| b.steps.values().cloned().collect()).unwrap_or_default(),
    }
}

/// The paper's Table 1 reductions, for the side-by-side.
const PAPER: [(&str, f64); 2] = [("plate", 0.37), ("screw", 0.35)];

/// Prints the summary as the paper's Table 1.
pub fn print_table(s: &Summary) {
    let f = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    let pct = |v: Option<f64>| v.map(|x| format!("{:.1} %", 100.0 * x)).unwrap_or_else(|| "-".into());
    println!();
    println!(
        "{:<6} {:>5} {:>7} {:>13} {:>15} {:>17} {:>21} {:>10} {:>7} {:>17}",
        "part",
        "n",
        "right",
        "pre-grasp (s)",
        "grasp+hand (s)",
        "wait reactive (s)",
        "wait anticipative (s)",
        "reduction",
        "paper",
        "wait if wrong (s)"
    );
    for (t, v) in &s.per_type {
        let paper = PAPER.iter().find(|(p, _)| p == t).map(|(_, r)| format!("{:.0} %", 100.0 * r)).unwrap_or_else(|| "-".into());
        let antic = if s.mode == "anticipative" { f(v.wait_s) } else { "-".into() };
        println!(
            "{:<6} {:>5} {:>7} {:>13} {:>15} {:>17} {:>21} {:>10} {:>7} {:>17}",
            t,
            v.count,
            v.correct,
            f(v.pregrasp_s),
            f(v.handover_s),
            f(v.reactive_wait_s),
            antic,
            pct(v.reduction),
            paper,
            f(v.mismatch_wait_s)
        );
    }
    println!(
        "{} handovers, {} delivered, {} wrong parts, {} mismatches; saved {} s per toolbox ({} of all waiting)",
        s.steps,
        s.delivered,
        s.wrong_parts,
        s.mismatches,
        f(s.saved_s),
        pct(s.net_reduction)
    );
    println!("(the anticipative wait and the reduction count the handovers whose pre-trigger was right, as the paper's Table 1 does)");
}

fn node_args(cell: &str, wire: Codec, connect: &[String], listen: Vec<String>) -> NodeArgs {
    NodeArgs {
        config: None,
        mode: Some("peer".into()),
        connect: connect.to_vec(),
        listen,
        no_multicast_scouting: true,
        cell: cell.to_string(),
        wire,
    }
}

fn loopback() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).unwrap_or(0);
    format!("tcp/127.0.0.1:{port}")
}

type Stop = tokio::sync::watch::Receiver<bool>;

fn stopped(mut rx: Stop) -> impl std::future::Future<Output = ()> {
    async move {
        let _ = rx.wait_for(|v| *v).await;
    }
}

/// Opens a service's node, runs `body` until stopped, closes the node.
fn spawn_service<F, Fut>(name: &'static str, args: NodeArgs, body: F) -> JoinHandle<Result<()>>
where
    F: FnOnce(Arc<Node>) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<()>> + Send + 'static,
{
    tokio::spawn(async move {
        let node = Arc::new(Node::open(name, &args).await.with_context(|| format!("{name}: cannot open its session"))?);
        let r = body(node.clone()).await.with_context(|| format!("{name} failed"));
        if let Ok(node) = Arc::try_unwrap(node) {
            node.close().await?;
        }
        r
    })
}

struct Inputs<'a> {
    a: &'a CellArgs,
    labels: &'a [String],
    table: &'a LookupTable,
    model: &'a Model,
    hub: Vec<String>,
}

fn progress_line(r: &StepRecord, n: usize) -> String {
    let o = |v: &Option<String>| v.clone().unwrap_or_else(|| "-".into());
    let pre = match (r.pretriggered, r.correct) {
        (false, _) => "reactive",
        (true, true) => "pre-trigger right",
        (true, false) => "pre-trigger WRONG",
    };
    let rec = match (&r.recognised, r.posterior, r.observed_fraction) {
        (Some(t), Some(p), Some(f)) => format!("{t} (p {p:.2} at {:.0} %)", 100.0 * f),
        (Some(t), ..) => t.clone(),
        _ => "-".into(),
    };
    format!(
        "[{:>2}/{n}] t {:>7.1} s  wants {:<4} predicted {:<4} recognised {:<22} got {:<4} wait {:>6} s  {pre}",
        r.step + 1,
        r.delivered_at.unwrap_or(f64::NAN),
        o(&r.wanted),
        o(&r.predicted),
        rec,
        o(&r.delivered),
        r.wait_s.map(|w| format!("{w:.2}")).unwrap_or_else(|| "-".into()),
    )
}

async fn one_run(mode: Mode, inp: &Inputs<'_>, monitor: &Node, record: Option<PathBuf>) -> Result<RunOut> {
    let a = inp.a;
    let n = inp.labels.len();
    let layout = CellLayout::default_cell();
    // the monitor's subscriptions exist before any service starts
    let handovers = monitor.subscriber::<Handover>(Topic::TaskHandover).await?;
    let events = monitor.subscriber::<SimEvent>(Topic::SimEvent).await?;
    let predictions = monitor.subscriber::<Prediction>(Topic::SequencePrediction).await?;
    let recognitions = monitor.subscriber::<Recognition>(Topic::PrimitivesRecognition).await?;
    let actions = monitor.subscriber::<TaskAction>(Topic::TaskAction).await?;
    let commands = monitor.subscriber::<RobotCommand>(Topic::RobotCommand).await?;
    let statuses = monitor.subscriber::<RobotStatus>(Topic::RobotStatus).await?;
    let clock = monitor.subscriber::<Clock>(Topic::Clock).await?;

    let (tx, rx) = tokio::sync::watch::channel(false);
    let mut tasks: Vec<(&str, JoinHandle<Result<()>>)> = vec![];
    let args = |_: &str| node_args(&a.cell, a.wire, &inp.hub, vec![loopback()]);
    if let Some(path) = record.clone() {
        let cfg = aip_recorder::Config {
            output: path,
            keep_existing: false,
            format: aip_recorder::Format::Json,
            chunk_size: 256 * 1024,
            flush_every: 1.0,
            node: args("recorder"),
        };
        let stop = stopped(rx.clone());
        tasks.push((
            "recorder",
            spawn_service("recorder", args("recorder"), move |node| async move { aip_recorder::run(&node, &cfg, stop).await.map(|_| ()) }),
        ));
    }
    let (table, stop) = (inp.table.clone(), stopped(rx.clone()));
    tasks.push((
        "sequencer",
        spawn_service("sequencer", args("sequencer"), move |node| async move {
            aip_sequencer::run(&node, table, Init::MostFrequent, stop).await
        }),
    ));
    let exec = Executive::new(ExecConfig { mode, ..ExecConfig::default() }, layout.clone(), inp.model.clone(), inp.table.clone())
        .map_err(anyhow::Error::msg)?;
    let stop = stopped(rx.clone());
    tasks.push((
        "primitives",
        spawn_service("primitives", args("primitives"), move |node| async move { aip_primitives::service::run(&node, exec, stop).await }),
    ));
    for (s, _) in &tasks {
        if !monitor.wait_alive(s, Duration::from_secs(20)).await {
            let _ = tx.send(true);
            bail!("the {s} service did not come up within 20 s");
        }
    }
    let sim = aip_arm_sim::service::Config {
        fidelity: a.fidelity,
        time_scale: a.time_scale,
        sequence: Some(inp.labels.join(" ")),
        user: None,
        table: None,
        seed: a.seed,
        state_rate: 100.0,
        status_every: 0.5,
        node: args("arm-sim"),
    };
    let stop = stopped(rx.clone());
    tasks.push((
        "arm-sim",
        spawn_service("arm-sim", args("arm-sim"), move |node| async move { aip_arm_sim::service::run(&node, &sim, stop).await }),
    ));

    let mut out = RunOut { mode: Some(mode), ..RunOut::default() };
    let wall = Instant::now();
    let deadline = Duration::from_secs_f64(200.0 * n as f64 / a.time_scale + 60.0);
    let mut motions = MotionTimes::default();
    let mut printed: std::collections::BTreeSet<u32> = Default::default();
    let mut latest_prediction: Option<Prediction> = None;
    let mut finished_at: Option<Instant> = None;
    let ty = |l: &str| layout.toolbox.interaction_of(l).unwrap_or("?").to_string();
    let result: Result<()> = loop {
        if let Some(f) = finished_at
            && (out.steps.values().filter(|s| s.report_wait_s.is_some()).count() >= n || f.elapsed() > Duration::from_secs(3))
        {
            break Ok(());
        }
        if wall.elapsed() > deadline {
            break Err(anyhow!(
                "the assembly did not finish within {:.0} wall seconds (cell time {:.1} s)",
                deadline.as_secs_f64(),
                out.cell_s
            ));
        }
        if let Some((_, t)) = tasks.iter().find(|(_, t)| t.is_finished()) {
            let _ = t;
            break Err(anyhow!("a service stopped during the run"));
        }
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break Err(anyhow!("interrupted")),
            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            c = clock.recv() => if let Some(c) = c { out.cell_s = out.cell_s.max(c.t) },
            p = predictions.recv() => if let Some(p) = p { latest_prediction = Some(p) },
            r = recognitions.recv() => if let Some(r) = r {
                let s = out.steps.entry(r.step).or_insert_with(|| StepRecord { step: r.step, ..Default::default() });
                if let Some(best) = r.scores.iter().max_by(|x, y| x.posterior.total_cmp(&y.posterior)) && s.recognised.is_none() {
                    s.posterior = Some(best.posterior);
                    s.observed_fraction = Some(r.observed_fraction);
                }
            },
            x = actions.recv() => if let Some(x) = x {
                let s = out.steps.entry(x.step).or_insert_with(|| StepRecord { step: x.step, ..Default::default() });
                if x.predicted.is_some() || s.recognised.is_none() {
                    s.recognised = Some(x.interaction.clone());
                }
            },
            e = events.recv() => if let Some(e) = e {
                match e.event {
                    SimEventKind::ReachStarted { step, label, interaction } => {
                        let s = out.steps.entry(step).or_insert_with(|| StepRecord { step, ..Default::default() });
                        s.wanted = Some(label);
                        s.interaction = Some(interaction);
                        s.requested_at = Some(e.stamp);
                        s.predicted = latest_prediction.as_ref().filter(|p| p.history_len == step).and_then(|p| p.next.clone());
                    }
                    SimEventKind::Delivered { step, label, wanted, requested_at } => {
                        let s = out.steps.entry(step).or_insert_with(|| StepRecord { step, ..Default::default() });
                        s.delivered = Some(label);
                        s.wanted = Some(wanted);
                        s.requested_at = Some(requested_at);
                        s.delivered_at = Some(e.stamp);
                        s.wait_s = Some(e.stamp - requested_at);
                    }
                    SimEventKind::Finished => {
                        out.finished = true;
                        finished_at = Some(Instant::now());
                    }
                    _ => {}
                }
            },
            h = handovers.recv() => if let Some(h) = h {
                let s = out.steps.entry(h.step).or_insert_with(|| StepRecord { step: h.step, ..Default::default() });
                s.pretriggered = h.pretriggered;
                s.correct = h.correct;
                s.report_wait_s = Some(h.wait_s);
                if s.recognised.is_none() {
                    s.recognised = Some(h.interaction.clone());
                }
            },
            c = commands.recv() => if let Some(c) = c {
                motions.command(&c);
            },
            st = statuses.recv() => if let Some(st) = st {
                motions.status(&st, &mut out, ty);
            },
        }
        for (k, s) in &out.steps {
            if !printed.contains(k) && s.delivered.is_some() && s.report_wait_s.is_some() {
                printed.insert(*k);
                println!("{}", progress_line(s, n));
            }
        }
    };
    out.wall_s = wall.elapsed().as_secs_f64();
    let _ = tx.send(true);
    let mut failures = vec![];
    for (name, t) in tasks {
        match tokio::time::timeout(Duration::from_secs(15), t).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => failures.push(format!("{e:#}")),
            Ok(Err(e)) => failures.push(format!("{name}: {e}")),
            Err(_) => failures.push(format!("{name} did not stop within 15 s")),
        }
    }
    for (k, s) in &out.steps {
        if !printed.contains(k) && s.delivered.is_some() {
            println!("{}", progress_line(s, n));
        }
    }
    result?;
    if !failures.is_empty() {
        bail!("{}", failures.join("; "));
    }
    Ok(out)
}

fn baseline_path(p: &Path) -> PathBuf {
    let stem = p.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "aip-cell".into());
    p.with_file_name(format!("{stem}-reactive.mcap"))
}

pub fn run(a: CellArgs) -> Result<()> {
    // zenoh's own start-up notices (scouting delay) are not the user's concern here
    aip_node::init_tracing_default("warn,zenoh=error");
    if !(a.time_scale > 0.0 && a.time_scale.is_finite()) {
        bail!("--time-scale {}: must be a positive number", a.time_scale);
    }
    let (table, labels) = crate::sim_cmd::scenario(a.table.as_deref(), a.sequence.as_deref(), a.user)?;
    let layout = CellLayout::default_cell();
    layout.toolbox.check_prefix(&labels).map_err(|e| anyhow!("scenario: {e}"))?;
    let model = match &a.model {
        Some(p) => Model::load(p)?,
        None => aip_primitives::default_model()?,
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let listen = if a.listen.is_empty() { vec![loopback()] } else { a.listen.clone() };
        let margs = node_args(&a.cell, a.wire, &[], listen.clone());
        let monitor = Node::open("cell", &margs).await.with_context(|| format!("cannot listen on {}", listen.join(", ")))?;
        monitor.ready().await?;
        eprintln!(
            "aip cell: {} handovers ({}), {:?} arm, time scale {}, cell {:?} open on {}",
            labels.len(),
            labels.join(" "),
            a.fidelity,
            a.time_scale,
            a.cell,
            listen.join(", ")
        );
        let inp = Inputs { a: &a, labels: &labels, table: &table, model: &model, hub: listen.clone() };
        let record = (!a.no_record).then(|| a.record.clone());
        let baseline = if a.mode == Mode::Anticipative && !a.no_baseline {
            println!("reactive baseline (the robot waits for recognition):");
            Some(one_run(Mode::Reactive, &inp, &monitor, record.as_deref().map(baseline_path)).await?)
        } else {
            None
        };
        println!("{}:", if a.mode == Mode::Anticipative { "anticipative (pre-trigger the predicted part)" } else { "reactive" });
        let main = one_run(a.mode, &inp, &monitor, record.clone()).await?;
        monitor.close().await?;
        let mut s = summarize(&main, baseline.as_ref(), &labels, &layout);
        s.time_scale = a.time_scale;
        s.fidelity = format!("{:?}", a.fidelity).to_lowercase();
        s.recording = record.map(|p| p.display().to_string());
        print_table(&s);
        if let Some(p) = &a.summary {
            crate::write_atomic(p, &(serde_json::to_string_pretty(&s)? + "\n"))?;
            eprintln!("summary: {}", p.display());
        }
        if let Some(r) = &s.recording {
            eprintln!("recording: {r}");
        }
        eprintln!("wall time {:.1} s (baseline {:.1} s)", main.wall_s, baseline.as_ref().map(|b| b.wall_s).unwrap_or(0.0));
        if !main.finished || s.delivered < labels.len() {
            bail!("the assembly did not complete: {} of {} delivered", s.delivered, labels.len());
        }
        Ok(())
    })
}
