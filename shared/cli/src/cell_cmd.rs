//! `aip cell`: the whole cell on one computer, no router, no Docker. Each service (sequencer,
//! primitives, arm-sim, recorder) runs its own library code in its own zenoh session, peers on
//! loopback; this command's own session is the one they all connect to (and the one `-l`
//! opens to outside clients such as `aip watch` or a zenoh CLI). One simulated user assembles
//! the toolbox; in anticipative mode a reactive run of the same user comes first, as the
//! baseline of the paper's Table 1. Progress per handover, then the table; `--summary` writes
//! it as JSON, `--record` the MCAP recording.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aip_arm_sim::scenario::{HumanArgs, ScenarioArgs};
use aip_arm_sim::world::{Fidelity, WorldConfig};
use aip_cell::{CellFiles, CellLayout};
use aip_core::LookupTable;
use aip_core::forecast::{NextPart, PredictorKind};
use aip_core::lookup::Init;
use aip_core::model::Model;
use aip_eval::{HumanPace, RunOut, RunRecorder, print_table, progress_line, summarize};
use aip_msgs::{Codec, SimEventKind, topics};
use aip_node::{Node, NodeArgs};
use aip_primitives::executive::{ExecConfig, Executive, Mode, Pretrigger};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use tokio::task::JoinHandle;

#[derive(Args)]
pub struct CellArgs {
    /// What the human assembles.
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// The robot and the task.
    #[command(flatten)]
    files: CellFiles,
    /// Cell seconds per wall second, or `max` (the default): as fast as the services keep up
    /// (the simulator never runs more than 0.25 cell s ahead of the executive, at any time
    /// scale). `1`: real time.
    #[arg(long, default_value = "max", value_parser = aip_cell::args::parse_time_scale)]
    time_scale: f64,
    /// anticipative (after a reactive baseline run of the same user) or reactive.
    #[arg(long, default_value = "anticipative")]
    mode: Mode,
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
    /// e.g. tcp/127.0.0.1:7447. Default: tcp/127.0.0.1:0, a loopback port the kernel picks
    /// (the "open on" line names it).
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
    /// How the simulated human paces the work.
    #[command(flatten)]
    human: HumanArgs,
    /// The cell id (keys aip/{cell}/...).
    #[arg(long, env = "AIP_CELL", default_value = "cell")]
    cell: String,
    /// In anticipative mode, skip the reactive baseline run (no reductions then).
    #[arg(long)]
    no_baseline: bool,
    /// The sequencer's next-part predictor: forecast (the distribution, with the task's rules)
    /// or nn (eq. 1 of the paper).
    #[arg(long, default_value_t = PredictorKind::Forecast)]
    predictor: PredictorKind,
    /// When the robot pre-triggers while the human works: always (the paper: pre-grasp the
    /// predicted part) or expected (the motion of the least expected wait: pre-grasp, hedge
    /// between the stations, or rest; each decision is published on primitives/decision).
    #[arg(long, default_value = "always")]
    pretrigger: Pretrigger,
    /// Recognition's eq. (4) prior: the forecast's type probabilities mixed with the uniform
    /// prior by this weight in [0, 1] (1: the paper's uniform prior), as
    /// `aip-primitives --task-prior-floor`.
    #[arg(long, default_value_t = aip_primitives::executive::TASK_PRIOR_FLOOR, value_parser = aip_primitives::service::weight, allow_hyphen_values = true)]
    task_prior_floor: f64,
    /// The sequencer learns: every finished assembly is appended to this table file and
    /// predicted from (as `aip-sequencer --learn`); run the cell twice for a returning user.
    #[arg(long)]
    learn: Option<PathBuf>,
    /// With `--learn` and the forecast: the prior probability that the user is a returning one
    /// (one whose assembly was learned).
    #[arg(long, default_value_t = aip_core::forecast::LEARNED_PRIOR)]
    learned_prior: f64,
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
        // aip cell is one process tree on loopback: plain TCP (docs/deploy.md)
        tls: None,
        tls_name: None,
        // one process, no router: nothing restarts alone, durability would only cost time
        no_durable: true,
    }
}

/// A loopback endpoint on a port the kernel picks when zenoh binds it (zenoh gives the bound
/// port in the session's locators). A port found free first (bind, drop, hand it to zenoh) is
/// not held in between: another session could take it, and the service whose session then
/// fails to listen stops. (The likely cause of a CI run where `aip cell` waited 20 s for a
/// recorder that never came up and did not say why.)
const LOOPBACK: &str = "tcp/127.0.0.1:0";

/// Whether the endpoint `e` asks for port 0 (any port the kernel gives).
fn on_any_port(e: &str) -> bool {
    e.split(['?', '#']).next().is_some_and(|a| a.ends_with(":0"))
}

type Stop = tokio::sync::watch::Receiver<bool>;

async fn stopped(mut rx: Stop) {
    let _ = rx.wait_for(|v| *v).await;
}

/// Opens a service's node, runs `body` until stopped, closes the node: on a runtime of its own
/// (one worker thread), as a separate process would be, so that one service's busy loop
/// (the simulator stepping physics) never holds up another's (the executive receiving a
/// status), and two cells side by side share the cores by the kernel's scheduling.
fn spawn_service<F, Fut>(name: &'static str, args: NodeArgs, body: F) -> JoinHandle<Result<()>>
where
    F: FnOnce(Arc<Node>) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<()>> + 'static,
{
    tokio::task::spawn_blocking(move || {
        // zenoh needs a multi-thread scheduler; one worker is this service's thread
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name(name)
            .enable_all()
            .build()
            .with_context(|| format!("{name}: no runtime"))?;
        rt.block_on(async move {
            let node = Arc::new(Node::open(name, &args).await.with_context(|| format!("{name}: cannot open its session"))?);
            let r = body(node.clone()).await.with_context(|| format!("{name} failed"));
            if let Ok(node) = Arc::try_unwrap(node) {
                node.close().await?;
            }
            r
        })
    })
}

struct Inputs<'a> {
    a: &'a CellArgs,
    layout: &'a CellLayout,
    labels: &'a [String],
    table: &'a LookupTable,
    model: &'a Model,
    hub: Vec<String>,
}

/// One run of the cell `cell` (its services' keys `aip/{cell}/...`), watched by `monitor` (a
/// node of that cell); progress lines start with `tag`.
async fn one_run(mode: Mode, inp: &Inputs<'_>, monitor: &Node, record: Option<PathBuf>, cell: &str, tag: &str) -> Result<RunOut> {
    let a = inp.a;
    let n = inp.labels.len();
    let layout = inp.layout.clone();
    // the monitor's subscriptions exist before any service starts
    let handovers = monitor.subscriber(topics::TASK_HANDOVER).await?;
    let events = monitor.subscriber(topics::SIM_EVENT).await?;
    let predictions = monitor.subscriber(topics::SEQUENCE_PREDICTION).await?;
    let recognitions = monitor.subscriber(topics::PRIMITIVES_RECOGNITION).await?;
    let actions = monitor.subscriber(topics::TASK_ACTION).await?;
    let commands = monitor.subscriber(topics::ROBOT_COMMAND).await?;
    let statuses = monitor.subscriber(topics::ROBOT_STATUS).await?;
    let clock = monitor.subscriber(topics::CLOCK).await?;
    let decisions = monitor.subscriber(topics::PRIMITIVES_DECISION).await?;
    let executive = monitor.subscriber(topics::PRIMITIVES_EVENT).await?;

    let (tx, rx) = tokio::sync::watch::channel(false);
    let mut tasks: Tasks = vec![];
    let args = |_: &str| node_args(cell, a.wire, &inp.hub, vec![LOOPBACK.to_string()]);
    if let Some(path) = record.clone() {
        let cfg = aip_recorder::Config {
            output: path,
            keep_existing: false,
            format: aip_recorder::Format::Json,
            chunk_size: aip_recorder::DEFAULT_CHUNK_SIZE,
            flush_every: 1.0,
            linger: 1.0,
            max_stream_lag: aip_recorder::DEFAULT_MAX_STREAM_LAG,
            node: args("recorder"),
        };
        let stop = stopped(rx.clone());
        tasks.push((
            "recorder",
            spawn_service("recorder", args("recorder"), move |node| async move { aip_recorder::run(&node, &cfg, stop).await.map(|_| ()) }),
        ));
    }
    // the learning table learns the anticipative run only (the baseline assembles the same)
    let (predictor, learner) = match (&a.learn, mode) {
        (Some(path), Mode::Anticipative) => {
            let (p, l) = aip_sequencer::Learner::new(
                path,
                inp.table.clone(),
                layout.toolbox.clone(),
                a.predictor,
                Init::MostFrequent,
                a.learned_prior,
            )?;
            (p, Some(l))
        }
        _ => (NextPart::new(a.predictor, inp.table.clone(), &layout.toolbox, Init::MostFrequent).map_err(anyhow::Error::msg)?, None),
    };
    let stop = stopped(rx.clone());
    tasks.push((
        "sequencer",
        spawn_service("sequencer", args("sequencer"), move |node| async move {
            aip_sequencer::run_learning(&node, predictor, learner, stop).await
        }),
    ));
    let exec = Executive::new(
        ExecConfig { mode, pretrigger: a.pretrigger, task_prior_floor: Some(a.task_prior_floor), ..ExecConfig::default() },
        layout.clone(),
        inp.model.clone(),
        inp.table.clone(),
    )
    .map_err(anyhow::Error::msg)?;
    let stop = stopped(rx.clone());
    tasks.push((
        "primitives",
        spawn_service("primitives", args("primitives"), move |node| async move { aip_primitives::service::run(&node, exec, stop).await }),
    ));
    if let Err(e) = wait_up(monitor, &tasks, Duration::from_secs(20)).await {
        let _ = tx.send(true);
        let failures = stop_all(tasks).await;
        bail!("{e}{}", and_failures(&failures));
    }
    let sim = aip_arm_sim::service::Config {
        fidelity: a.fidelity,
        time_scale: a.time_scale,
        scenario: ScenarioArgs { sequence: Some(inp.labels.join(" ")), user: None, table: None },
        cell: a.files.clone(),
        seed: a.seed,
        human: a.human.clone(),
        state_rate: 100.0,
        max_ahead: 0.25,
        status_every: 0.5,
        scene_rate: 10.0,
        node: args("arm-sim"),
    };
    let stop = stopped(rx.clone());
    tasks.push((
        "arm-sim",
        spawn_service("arm-sim", args("arm-sim"), move |node| async move { aip_arm_sim::service::run(&node, &sim, stop).await }),
    ));

    let mut rec = RunRecorder::new(mode);
    let wall = Instant::now();
    // at `max` the pace is unknown: as if 10x
    let deadline = Duration::from_secs_f64(200.0 * n as f64 / a.time_scale.min(10.0) + 60.0);
    let mut printed: std::collections::BTreeSet<u32> = Default::default();
    let mut finished_at: Option<Instant> = None;
    let ty = |l: &str| layout.toolbox.interaction_of(l).unwrap_or("?").to_string();
    let result: Result<()> = loop {
        if let Some(f) = finished_at
            && (rec.out.steps.values().filter(|s| s.report_wait_s.is_some()).count() >= n || f.elapsed() > Duration::from_secs(3))
        {
            break Ok(());
        }
        if wall.elapsed() > deadline {
            break Err(anyhow!(
                "the assembly did not finish within {:.0} wall seconds (cell time {:.1} s)",
                deadline.as_secs_f64(),
                rec.out.cell_s
            ));
        }
        if tasks.iter().any(|(_, t)| t.is_finished()) {
            break Err(anyhow!("a service stopped during the run"));
        }
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break Err(anyhow!("interrupted")),
            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            c = clock.recv() => if let Some(c) = c { rec.clock(c.t) },
            p = predictions.recv() => if let Some(p) = p { rec.prediction(&p) },
            r = recognitions.recv() => if let Some(r) = r { rec.recognition(&r) },
            x = actions.recv() => if let Some(x) = x { rec.action(&x) },
            d = decisions.recv() => if let Some(d) = d { rec.decision(&d) },
            e = executive.recv() => if let Some(e) = e { rec.executive(&e) },
            e = events.recv() => if let Some(e) = e {
                if e.event == SimEventKind::Finished {
                    finished_at = Some(Instant::now());
                }
                rec.event(&e);
            },
            h = handovers.recv() => if let Some(h) = h { rec.handover(&h) },
            c = commands.recv() => if let Some(c) = c { rec.command(&c) },
            st = statuses.recv() => if let Some(st) = st { rec.status(&st, ty) },
        }
        for (k, s) in &rec.out.steps {
            if !printed.contains(k) && s.delivered.is_some() && s.report_wait_s.is_some() {
                printed.insert(*k);
                println!("{tag}{}", progress_line(s, n));
            }
        }
    };
    let mut out = rec.out;
    out.wall_s = wall.elapsed().as_secs_f64();
    let _ = tx.send(true);
    let failures = stop_all(tasks).await;
    for (k, s) in &out.steps {
        if !printed.contains(k) && s.delivered.is_some() {
            println!("{tag}{}", progress_line(s, n));
        }
    }
    // a service that stopped says why
    if let Err(e) = result {
        bail!("{e}{}", and_failures(&failures));
    }
    if !failures.is_empty() {
        bail!("{}", failures.join("; "));
    }
    Ok(out)
}

type Tasks<'a> = Vec<(&'a str, JoinHandle<Result<()>>)>;

/// Waits up to `within` for each service's liveliness token; a service that stops before it
/// is up ends the wait at once (its error comes from [`stop_all`]).
async fn wait_up(monitor: &Node, tasks: &Tasks<'_>, within: Duration) -> Result<()> {
    let t0 = Instant::now();
    for (s, t) in tasks {
        while !monitor.wait_alive(s, Duration::from_millis(250)).await {
            if t.is_finished() {
                bail!("the {s} service stopped before it came up");
            }
            if t0.elapsed() > within {
                bail!("the {s} service did not come up within {} s", within.as_secs_f64());
            }
        }
    }
    Ok(())
}

/// `failures` as they follow an error: each after a "; ".
fn and_failures(failures: &[String]) -> String {
    failures.iter().map(|f| format!("; {f}")).collect()
}

/// Waits up to 15 s for each service to stop (after the stop signal); what each one that
/// failed said.
async fn stop_all(tasks: Tasks<'_>) -> Vec<String> {
    let mut failures = vec![];
    for (name, t) in tasks {
        match tokio::time::timeout(Duration::from_secs(15), t).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => failures.push(format!("{e:#}")),
            Ok(Err(e)) => failures.push(format!("{name}: {e}")),
            Err(_) => failures.push(format!("{name} did not stop within 15 s")),
        }
    }
    failures
}

/// The cell id of the reactive baseline run beside the cell `cell`.
pub fn baseline_cell(cell: &str) -> String {
    format!("{cell}-baseline")
}

fn baseline_path(p: &Path) -> PathBuf {
    let stem = p.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "aip-cell".into());
    p.with_file_name(format!("{stem}-reactive.mcap"))
}

pub fn run(a: CellArgs) -> Result<()> {
    let started = Instant::now();
    // zenoh's own start-up notices (scouting delay) are not the user's concern here
    aip_node::init_tracing_default("warn,zenoh=error");
    if a.time_scale.is_nan() || a.time_scale <= 0.0 {
        bail!("--time-scale {}: must be a positive number or max", a.time_scale);
    }
    let layout = a.files.layout()?;
    let (table, labels) = a.scenario.load(&layout.toolbox)?;
    let model = crate::sim_cmd::model(a.model.as_deref(), &layout)?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let listen = if a.listen.is_empty() { vec![LOOPBACK.to_string()] } else { a.listen.clone() };
        let margs = node_args(&a.cell, a.wire, &[], listen.clone());
        let monitor = Node::open("cell", &margs).await.with_context(|| format!("cannot listen on {}", listen.join(", ")))?;
        monitor.ready().await?;
        // the services connect to where the monitor listens, its ports as bound (port 0, ours
        // or the user's: the kernel's choice)
        let listen: Vec<String> = if listen.iter().any(|e| on_any_port(e)) { monitor.locators().await } else { listen };
        if listen.is_empty() {
            bail!("the cell's session listens nowhere");
        }
        eprintln!(
            "aip cell: {} handovers ({}), {:?} arm, time scale {}, cell {:?} open on {}",
            labels.len(),
            labels.join(" "),
            a.fidelity,
            a.time_scale,
            a.cell,
            listen.join(", ")
        );
        let inp = Inputs { a: &a, layout: &layout, labels: &labels, table: &table, model: &model, hub: listen.clone() };
        let record = (!a.no_record).then(|| a.record.clone());
        let what = if a.mode == Mode::Anticipative { "anticipative (pre-trigger the predicted part)" } else { "reactive" };
        let (main, baseline) = if a.mode == Mode::Anticipative && !a.no_baseline {
            // the baseline is independent of the anticipative run: a second cell beside it, on
            // the same session graph, at the same time
            let bcell = baseline_cell(&a.cell);
            let bmon = Node::open("cell", &node_args(&bcell, a.wire, &listen, vec![])).await.context("the baseline's monitor")?;
            bmon.ready().await?;
            println!("reactive baseline (the robot waits for recognition), cell {bcell:?}, beside the {what} run, cell {:?}:", a.cell);
            let brecord = record.as_deref().map(baseline_path);
            let (b, m) = tokio::join!(
                one_run(Mode::Reactive, &inp, &bmon, brecord, &bcell, "baseline     "),
                one_run(a.mode, &inp, &monitor, record.clone(), &a.cell, "anticipative ")
            );
            bmon.close().await?;
            (m?, Some(b?))
        } else {
            println!("{what}:");
            (one_run(a.mode, &inp, &monitor, record.clone(), &a.cell, "").await?, None)
        };
        monitor.close().await?;
        let mut s = summarize(&main, baseline.as_ref(), &labels, &layout);
        s.time_scale = if a.time_scale.is_finite() { a.time_scale } else { 0.0 }; // 0: max
        s.fidelity = format!("{:?}", a.fidelity).to_lowercase();
        s.recording = record.map(|p| p.display().to_string());
        s.human = Some(HumanPace::of(&a.human.apply(WorldConfig { seed: a.seed, ..WorldConfig::default() })));
        print_table(&s);
        if let Some(p) = &a.summary {
            crate::write_atomic(p, &(serde_json::to_string_pretty(&s)? + "\n"))?;
            eprintln!("summary: {}", p.display());
        }
        if let Some(r) = &s.recording {
            eprintln!("recording: {r}");
        }
        match &baseline {
            Some(b) => eprintln!(
                "wall time {:.1} s in all (the runs side by side: anticipative {:.1} s, baseline {:.1} s)",
                started.elapsed().as_secs_f64(),
                main.wall_s,
                b.wall_s
            ),
            None => eprintln!("wall time {:.1} s in all (the run {:.1} s)", started.elapsed().as_secs_f64(), main.wall_s),
        }
        if !main.finished || s.delivered < labels.len() {
            bail!("the assembly did not complete: {} of {} delivered", s.delivered, labels.len());
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
    }

    #[test]
    fn an_endpoint_on_port_0_is_told_apart_from_one_on_a_port_ending_in_0() {
        for (e, any) in [
            ("tcp/127.0.0.1:0", true),
            ("tcp/[::1]:0", true),
            ("tcp/127.0.0.1:0#iface=lo", true),
            ("tcp/127.0.0.1:7440", false),
            ("tcp/127.0.0.1:7447", false),
            ("tcp/127.0.0.1:10#iface=lo", false),
        ] {
            assert_eq!(on_any_port(e), any, "{e}");
        }
    }

    #[test]
    fn services_listen_on_ports_of_their_own_and_the_monitor_says_where() {
        rt().block_on(async {
            let hub = Node::open("cell", &node_args("porttest", Codec::Postcard, &[], vec![LOOPBACK.into()])).await.unwrap();
            let at = hub.locators().await;
            assert_eq!(at.len(), 1, "{at:?}");
            assert!(at[0].starts_with("tcp/127.0.0.1:") && !at[0].ends_with(":0"), "{at:?}");
            // many services at once, each on a port the kernel gives it at bind
            let mut nodes = vec![];
            for _ in 0..6 {
                nodes.push(Node::open("svc", &node_args("porttest", Codec::Postcard, &at, vec![LOOPBACK.into()])).await.unwrap());
            }
            let mut ports: Vec<String> = vec![];
            for n in &nodes {
                ports.extend(n.locators().await);
            }
            ports.sort();
            ports.dedup();
            assert_eq!(ports.len(), 6, "{ports:?}");
            for n in nodes {
                n.close().await.unwrap();
            }
            hub.close().await.unwrap();
        });
    }

    #[test]
    fn a_service_that_stops_before_it_is_up_is_named_at_once_with_its_error() {
        rt().block_on(async {
            let monitor = Node::open("cell", &node_args("stoptest", Codec::Postcard, &[], vec![LOOPBACK.into()])).await.unwrap();
            let tasks: Tasks = vec![("recorder", tokio::spawn(async { Err(anyhow!("cannot create run.mcap: disk full")) }))];
            let t0 = Instant::now();
            let e = wait_up(&monitor, &tasks, Duration::from_secs(20)).await.unwrap_err().to_string();
            assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
            assert_eq!(e, "the recorder service stopped before it came up");
            assert_eq!(stop_all(tasks).await, vec!["cannot create run.mcap: disk full".to_string()]);
            // one that never comes up and never stops: named when the wait is over
            let (_tx, rx) = tokio::sync::watch::channel(false);
            let tasks: Tasks = vec![(
                "sequencer",
                tokio::spawn(async move {
                    stopped(rx).await;
                    Ok(())
                }),
            )];
            let e = wait_up(&monitor, &tasks, Duration::from_millis(600)).await.unwrap_err().to_string();
            assert_eq!(e, "the sequencer service did not come up within 0.6 s");
            monitor.close().await.unwrap();
        });
    }
}
