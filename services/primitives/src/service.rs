//! The primitives service: the [`Executive`] on zenoh. It subscribes to `human/wrist`,
//! `robot/joint_state`, `robot/status` and `sequence/prediction`, publishes `robot/command`,
//! `task/action`, `primitives/recognition` and `task/handover`, and watches the sequencer's
//! liveliness token: while it is gone the executive works purely reactively (recognise, then
//! pre-grasp and hand over); when it comes back the confirmed history is sent to it again and
//! anticipation resumes.

use std::future::Future;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use aip_cell::CellFiles;
use aip_cell::scene::SceneOptions;
use aip_core::LookupTable;
use aip_core::model::Model;
use aip_msgs::{Handover, PredictReply, PredictRequest, Prediction, Recognition, RobotCommand, TaskAction, topics};
use aip_node::{Node, NodeArgs, TypedPublisher};
use anyhow::{Result, anyhow};
use clap::Parser;

use crate::executive::{ExecConfig, Executive, Mode, Output, Pretrigger};
use crate::node::{ExecutiveNode, Input};

/// `aip-primitives` options.
#[derive(Parser, Debug, Clone)]
#[command(name = "aip-primitives", version, about = "aip Interaction ProMP inference and the anticipative executive")]
pub struct Config {
    /// Interaction ProMP model (`aip train`); default: trained at start from the shipped
    /// demonstrations (embedded).
    #[arg(long, env = "AIP_MODEL")]
    pub model: Option<PathBuf>,
    /// Lookup table, used after a mismatch for the part of the recognised type (default: the
    /// shipped data/sequences.txt, embedded).
    #[arg(long, env = "AIP_TABLE")]
    pub table: Option<PathBuf>,
    /// anticipative (pre-trigger the predicted part while the sequencer is alive) or reactive.
    #[arg(long = "exec-mode", env = "AIP_MODE", default_value = "anticipative")]
    pub exec_mode: Mode,
    /// When to pre-trigger while the human works: always (the paper: pre-grasp the predicted
    /// part) or expected (the motion of the least expected wait: pre-grasp, hedge or rest).
    #[arg(long, env = "AIP_PRETRIGGER", default_value = "always")]
    pub pretrigger: Pretrigger,
    /// Posterior at which recognition decides (eq. 6).
    #[arg(long, default_value_t = 0.9)]
    pub confidence: f64,
    /// Re-condition the handover trajectory at most this often while approaching (cell s).
    #[arg(long, default_value_t = 0.05)]
    pub revision_period: f64,
    /// Send a revision only when it moves the rest of the trajectory at least this far (rad)
    /// from the one the arm follows; 0 = every revision.
    #[arg(long, default_value_t = 1e-3)]
    pub revision_tolerance: f64,
    /// An offer on a primitive that ends farther than this (m) from the resting hand's
    /// handover point is placed at the hand at once (`inf`: never).
    #[arg(long, default_value_t = crate::executive::PLACE_DISTANCE)]
    pub place_distance: f64,
    /// End the handover trajectory on eq. (7)'s own posture instead of IK of the handover point
    /// its posterior predicts (docs/executive.md, item 6).
    #[arg(long)]
    pub no_handover_ik: bool,
    /// Eq. (4)'s prior over the interactions is the sequence forecast's type probabilities
    /// mixed with the uniform prior by this weight, in [0, 1]; 1 is the paper's uniform prior
    /// (docs/executive.md, item 4). Eq. (1)'s predictions carry no probabilities: uniform.
    #[arg(long, default_value_t = crate::executive::TASK_PRIOR_FLOOR, value_parser = weight, allow_hyphen_values = true)]
    pub task_prior_floor: f64,
    /// Floor of the observation noise variance of recognition and coordination (m²): each
    /// interaction uses the larger of this and its model's cross-validated `σ²`.
    #[arg(long, default_value_t = ExecConfig::default().observation_noise, allow_hyphen_values = true)]
    pub observation_noise: f64,
    /// Candidate durations per interaction of the phase estimation, covering its demonstrated
    /// durations and a human 0.7-1.4x its mean speed.
    #[arg(long, default_value_t = ExecConfig::default().phase_candidates)]
    pub phase_candidates: usize,
    /// Candidate onsets of the reach (1: the detector's dated start alone), spread evenly over
    /// `--onset-centre ± --onset-window` seconds after the dated start, by the candidate
    /// durations (docs/executive.md).
    #[arg(long, default_value_t = ExecConfig::default().onset_candidates)]
    pub onset_candidates: usize,
    /// See `--onset-candidates` (s).
    #[arg(long, default_value_t = ExecConfig::default().onset_window, allow_hyphen_values = true)]
    pub onset_window: f64,
    /// See `--onset-candidates` (s).
    #[arg(long, default_value_t = ExecConfig::default().onset_centre, allow_hyphen_values = true)]
    pub onset_centre: f64,
    /// The robot and the task.
    #[command(flatten)]
    pub cell: CellFiles,
    /// Rate of `viz/tf`, the robot's transform tree (Hz).
    #[arg(long, default_value_t = aip_cell::scene::TF_RATE_HZ)]
    pub tf_rate: f64,
    /// Rate of the moving entities on `viz/scene` (Hz).
    #[arg(long, default_value_t = aip_cell::scene::SCENE_RATE_HZ)]
    pub scene_rate: f64,
    /// Do not publish the 3D scene (`viz/*`).
    #[arg(long)]
    pub no_scene: bool,
    /// Zenoh and cell options.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// A weight in [0, 1] (`--task-prior-floor` here, on `aip sim` and on `aip cell`).
pub fn weight(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|w| (0.0..=1.0).contains(w))
        .ok_or_else(|| format!("{s:?} is not a weight in [0, 1] (1: the uniform prior)"))
}

/// Loads the model and table of `cfg` and builds the executive.
pub fn executive(cfg: &Config) -> Result<Executive> {
    let layout = cfg.cell.layout()?;
    let model = match &cfg.model {
        Some(p) => Model::load(p)?,
        None => aip_cell::shipped::default_model(&layout)?,
    };
    let table = LookupTable::from_path_or_shipped(cfg.table.as_deref())?;
    if !(cfg.confidence > 0.0 && cfg.confidence <= 1.0) {
        return Err(anyhow!("--confidence {}: must be in (0, 1]", cfg.confidence));
    }
    if cfg.revision_period.is_nan() || cfg.revision_period < 0.0 {
        return Err(anyhow!("--revision-period {}: must be >= 0", cfg.revision_period));
    }
    if !(cfg.revision_tolerance >= 0.0 && cfg.revision_tolerance.is_finite()) {
        return Err(anyhow!("--revision-tolerance {}: must be a number of rad >= 0", cfg.revision_tolerance));
    }
    if cfg.place_distance.is_nan() || cfg.place_distance <= 0.0 {
        return Err(anyhow!("--place-distance {}: must be a distance in m > 0 (inf: never)", cfg.place_distance));
    }
    if !(cfg.observation_noise >= 0.0 && cfg.observation_noise.is_finite()) {
        return Err(anyhow!("--observation-noise {}: must be a variance in m², finite and >= 0", cfg.observation_noise));
    }
    if cfg.phase_candidates == 0 || cfg.phase_candidates > 64 {
        return Err(anyhow!("--phase-candidates {}: must be 1 to 64", cfg.phase_candidates));
    }
    if cfg.onset_candidates == 0 || cfg.onset_candidates > 64 {
        return Err(anyhow!("--onset-candidates {}: must be 1 to 64", cfg.onset_candidates));
    }
    if !((0.0..=1.0).contains(&cfg.onset_window) && cfg.onset_centre.is_finite() && cfg.onset_centre.abs() <= 1.0) {
        return Err(anyhow!(
            "--onset-window {} / --onset-centre {}: must be seconds, the window in [0, 1], the centre at most 1 either way",
            cfg.onset_window,
            cfg.onset_centre
        ));
    }
    let ec = ExecConfig {
        mode: cfg.exec_mode,
        observation_noise: cfg.observation_noise,
        phase_candidates: cfg.phase_candidates,
        onset_candidates: cfg.onset_candidates,
        onset_window: cfg.onset_window,
        onset_centre: cfg.onset_centre,
        pretrigger: cfg.pretrigger,
        confidence: cfg.confidence,
        revision_period: cfg.revision_period,
        revision_tolerance: cfg.revision_tolerance,
        place_distance: cfg.place_distance,
        handover_ik: !cfg.no_handover_ik,
        task_prior_floor: Some(cfg.task_prior_floor),
        ..ExecConfig::default()
    };
    Executive::new(ec, layout, model, table).map_err(anyhow::Error::msg)
}

struct Outputs {
    command: TypedPublisher<RobotCommand>,
    action: TypedPublisher<TaskAction>,
    recognition: TypedPublisher<Recognition>,
    handover: TypedPublisher<Handover>,
    point: TypedPublisher<aip_msgs::HandoverPoint>,
    decision: TypedPublisher<aip_msgs::Decision>,
    event: TypedPublisher<aip_msgs::ExecutiveEvent>,
}

impl Outputs {
    /// Publishes what the node asks for; a prediction request goes to the sequencer's
    /// queryable in a task of its own, whose reply comes back through `replies`.
    async fn send(&self, node: &Node, out: Vec<Output>, replies: &tokio::sync::mpsc::UnboundedSender<Prediction>) -> Result<()> {
        for o in out {
            match o {
                Output::Command(c) => {
                    tracing::debug!(id = c.id, revision = c.revision, purpose = ?c.purpose, part = %c.part, "command");
                    self.command.put(&c).await?
                }
                Output::Action(a) => {
                    tracing::info!(step = a.step, label = %a.label, interaction = %a.interaction, predicted = ?a.predicted, "confirmed");
                    self.action.put(&a).await?
                }
                Output::Recognition(r) => self.recognition.put(&r).await?,
                Output::HandoverPoint(p) => self.point.put(&p).await?,
                Output::Decision(d) => {
                    tracing::info!(step = d.step, rule = %d.rule, motion = %d.motion, part = ?d.part, gain = d.expected_gain_s, "decision");
                    self.decision.put(&d).await?
                }
                Output::Event(e) => {
                    tracing::info!(step = e.step, event = ?e.event, "executive event");
                    self.event.put(&e).await?
                }
                Output::Handover(h) => {
                    tracing::info!(step = h.step, label = %h.label, wait = h.wait_s, pretriggered = h.pretriggered, correct = h.correct, "handover");
                    self.handover.put(&h).await?
                }
                Output::AskPrediction(history) => {
                    let (session, keys, codec, tx) = (node.session.clone(), node.keys.clone(), node.codec, replies.clone());
                    tokio::spawn(async move {
                        if let Some(p) = ask(&session, &keys, codec, history, Duration::from_secs(5)).await {
                            let _ = tx.send(p);
                        }
                    });
                }
            }
        }
        Ok(())
    }
}

/// The scene options of `cfg` (`None` with `--no-scene`), checked.
pub fn scene_options(cfg: &Config) -> Result<Option<SceneOptions>> {
    if cfg.no_scene {
        return Ok(None);
    }
    let o = SceneOptions { tf_rate: cfg.tf_rate, scene_rate: cfg.scene_rate };
    o.check().map_err(anyhow::Error::msg)?;
    Ok(Some(o))
}

/// Runs the executive on an open node until `shutdown` resolves, with the 3D scene at its
/// default rates ([`run_with`]).
pub async fn run(node: &Node, exec: Executive, shutdown: impl Future<Output = ()>) -> Result<()> {
    run_with(node, exec, Some(SceneOptions::default()), shutdown).await
}

/// Runs the executive on an open node until `shutdown` resolves, and beside it the 3D scene
/// ([`crate::scene`]) unless `scene` is `None`.
pub async fn run_with(node: &Node, exec: Executive, scene: Option<SceneOptions>, shutdown: impl Future<Output = ()>) -> Result<()> {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let layout = exec.layout().clone();
    let stopper = async {
        shutdown.await;
        let _ = stop_tx.send(true);
        Ok::<(), anyhow::Error>(())
    };
    let scene_loop = async {
        match scene {
            Some(o) => crate::scene::run(node, &layout, o, stop_rx.clone()).await,
            None => Ok(()),
        }
    };
    tokio::try_join!(stopper, executive_loop(node, exec, stop_rx.clone()), scene_loop)?;
    Ok(())
}

/// Every sample becomes an [`Input`] of the [`ExecutiveNode`], whose outputs are published.
/// Wall time for the node is measured from the start of this call.
async fn executive_loop(node: &Node, exec: Executive, mut stop: tokio::sync::watch::Receiver<bool>) -> Result<()> {
    let wrist = node.subscriber(topics::HUMAN_WRIST).await?;
    let joints = node.subscriber(topics::ROBOT_JOINT_STATE).await?;
    let status = node.subscriber(topics::ROBOT_STATUS).await?;
    let predictions = node.subscriber(topics::SEQUENCE_PREDICTION).await?;
    let out = Outputs {
        command: node.publisher(topics::ROBOT_COMMAND).await?,
        action: node.publisher(topics::TASK_ACTION).await?,
        recognition: node.publisher(topics::PRIMITIVES_RECOGNITION).await?,
        handover: node.publisher(topics::TASK_HANDOVER).await?,
        point: node.publisher(topics::PRIMITIVES_HANDOVER_POINT).await?,
        decision: node.publisher(topics::PRIMITIVES_DECISION).await?,
        event: node.publisher(topics::PRIMITIVES_EVENT).await?,
    };
    let caught_up = node.publisher(topics::PRIMITIVES_CAUGHT_UP).await?;
    let mut handled = Handled::default();
    let sequencer = node.watch_alive("sequencer").await?;
    let mut exec = ExecutiveNode::new(exec);
    let (ptx, mut prx) = tokio::sync::mpsc::unbounded_channel::<Prediction>();
    let t0 = Instant::now();
    // a state, re-announced: a simulator that subscribed after the last one still hears it
    let mut again = tokio::time::interval(CAUGHT_UP_AGAIN);
    node.ready().await?;
    tracing::info!(mode = ?exec.configured_mode(), "primitives running; reactive until the sequencer is seen");
    loop {
        let input = tokio::select! {
            _ = stop.wait_for(|s| *s) => break,
            w = wrist.recv() => match w { Some(w) => Some(Input::Wrist(w)), None => break },
            s = status.recv() => match s { Some(s) => Some(Input::Status(s)), None => break },
            j = joints.recv() => match j { Some(j) => Some(Input::Joints(j)), None => break },
            p = predictions.recv() => match p { Some(p) => Some(Input::Prediction(p)), None => break },
            p = prx.recv() => match p { Some(p) => Some(Input::Prediction(p)), None => continue },
            _ = again.tick() => None,
            t = sequencer.recv() => match t {
                Some(true) => Some(Input::SequencerUp),
                Some(false) => Some(Input::SequencerDown),
                None => break,
            },
        };
        let Some(input) = input else {
            if let Some(c) = handled.last() {
                caught_up.put(&c).await?;
            }
            continue;
        };
        let stamp = match &input {
            Input::Wrist(w) => Some((true, w.stamp)),
            Input::Joints(j) => Some((false, j.stamp)),
            _ => None,
        };
        let o = exec.handle(input, t0.elapsed().as_secs_f64());
        out.send(node, o, &ptx).await?;
        if let Some((wrist, t)) = stamp
            && let Some(c) = handled.saw(wrist, t)
        {
            caught_up.put(&c).await?;
        }
    }
    tracing::info!(rejected = node.rejected.get(), steps = exec.executive().history().len(), "primitives stopped");
    Ok(())
}

/// `primitives/caught_up` goes out at most this often (cell s).
pub const CAUGHT_UP_EVERY: f64 = 0.05;

/// ... and again this often (wall), unchanged, while nothing new is handled.
pub const CAUGHT_UP_AGAIN: Duration = Duration::from_millis(200);

/// What the executive has handled: the newest wrist and joint-state stamps. The cell time it
/// has caught up with is the older of the two (both streams drained up to it), announced on
/// `primitives/caught_up` every [`CAUGHT_UP_EVERY`] cell s, so that a simulator does not run
/// ahead of an executive that is still working through a backlog.
#[derive(Debug, Default)]
pub struct Handled {
    wrist: Option<f64>,
    joints: Option<f64>,
    announced: Option<f64>,
    seq: u64,
}

impl Handled {
    /// The newest announcement, again.
    pub fn last(&self) -> Option<aip_msgs::Clock> {
        self.announced.map(|t| aip_msgs::Clock { t, time_scale: 0.0, seq: self.seq })
    }

    /// A wrist sample (`wrist`) or a joint state stamped `t` was handled; returns the
    /// announcement when one is due.
    pub fn saw(&mut self, wrist: bool, t: f64) -> Option<aip_msgs::Clock> {
        if !t.is_finite() {
            return None;
        }
        let newest = if wrist { &mut self.wrist } else { &mut self.joints };
        *newest = Some(newest.map_or(t, |n| n.max(t)));
        let upto = self.wrist?.min(self.joints?);
        if self.announced.is_some_and(|a| upto < a + CAUGHT_UP_EVERY) {
            return None;
        }
        self.announced = Some(upto);
        self.seq += 1;
        Some(aip_msgs::Clock { t: upto, time_scale: 0.0, seq: self.seq })
    }
}

/// Asks the sequencer for the prediction after `history` (its `sequence/predict` queryable),
/// giving up after `timeout`.
pub async fn ask(
    session: &zenoh::Session,
    keys: &aip_msgs::Keys,
    codec: aip_msgs::Codec,
    history: Vec<String>,
    timeout: Duration,
) -> Option<Prediction> {
    let replies = match aip_node::query(session, keys, codec, topics::SEQUENCE_PREDICT, &PredictRequest { history }, timeout).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(error = %e, "could not ask the sequencer");
            return None;
        }
    };
    for r in replies {
        match r {
            Ok(PredictReply::Ok(p)) => return Some(p),
            Ok(PredictReply::Error { message }) => tracing::warn!(%message, "the sequencer could not predict"),
            Err(e) => tracing::warn!(error = %e, "bad reply from sequence/predict"),
        }
    }
    None
}

/// The binary: parse, open the node, run until SIGINT / SIGTERM, close cleanly.
pub fn main_entry() -> std::process::ExitCode {
    let cfg = Config::parse();
    aip_node::serve("primitives", &cfg.node, async |node| {
        let exec = executive(&cfg)?;
        let scene = scene_options(&cfg)?;
        run_with(node, exec, scene, aip_node::shutdown_signal()).await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caught_up_is_the_older_stream_announced_every_fifty_cell_ms() {
        let mut h = Handled::default();
        assert_eq!(h.saw(true, 1.0), None, "no joint state yet: nothing is known to be handled");
        let c = h.saw(false, 0.9).expect("both streams seen");
        assert_eq!((c.t, c.seq), (0.9, 1), "the joint states are behind");
        assert_eq!(h.saw(false, 0.93), None, "less than 50 ms later");
        assert_eq!(h.saw(false, 0.96).map(|c| (c.t, c.seq)), Some((0.96, 2)));
        // the wrist stream now the older one
        assert_eq!(h.saw(false, 1.5), None, "the wrist is still at 1.0: less than 50 ms past 0.96");
        assert_eq!(h.saw(true, 1.2).map(|c| c.t), Some(1.2));
        // an old or non-finite stamp does not move it back
        assert_eq!(h.saw(true, 0.1), None);
        assert_eq!(h.saw(true, f64::NAN), None);
        assert_eq!(h.saw(true, 1.3).map(|c| c.t), Some(1.3));
        assert_eq!(h.last().map(|c| (c.t, c.seq)), Some((1.3, 4)), "the newest, again");
        assert_eq!(Handled::default().last(), None);
    }

    #[test]
    fn bad_recognition_options_are_named_and_good_ones_reach_the_executive() {
        use clap::Parser;
        let parse = |extra: &[&str]| Config::try_parse_from(["aip-primitives"].iter().chain(extra)).unwrap();
        for (args, needle) in [
            (&["--onset-candidates", "0"][..], "--onset-candidates 0"),
            (&["--phase-candidates", "0"][..], "--phase-candidates 0"),
            (&["--onset-window", "2"][..], "--onset-window 2"),
            (&["--onset-centre", "nan"][..], "--onset-centre NaN"),
            (&["--observation-noise", "-1"][..], "--observation-noise -1"),
            (&["--place-distance", "0"][..], "--place-distance 0"),
            (&["--place-distance", "nan"][..], "--place-distance NaN"),
        ] {
            let e = executive(&parse(args)).err().expect("rejected").to_string();
            assert!(e.contains(needle), "{args:?}: {e}");
        }
        let d = ExecConfig::default();
        let c = parse(&[]);
        assert_eq!(
            (c.observation_noise, c.phase_candidates, c.onset_candidates, c.onset_window, c.onset_centre),
            (d.observation_noise, d.phase_candidates, d.onset_candidates, d.onset_window, d.onset_centre)
        );
        assert!(executive(&parse(&["--onset-candidates", "5", "--onset-window", "0.04", "--onset-centre", "-0.01"])).is_ok());
        assert_eq!(c.place_distance, d.place_distance);
        assert!(executive(&parse(&["--place-distance", "inf"])).is_ok(), "inf: never placed early");
        assert!(executive(&parse(&[])).unwrap().config().handover_ik, "on by default");
        assert!(!executive(&parse(&["--no-handover-ik"])).unwrap().config().handover_ik);
        assert_eq!(executive(&parse(&[])).unwrap().config().task_prior_floor, d.task_prior_floor);
        assert_eq!(executive(&parse(&["--task-prior-floor", "1"])).unwrap().config().task_prior_floor, Some(1.0));
        for bad in ["1.5", "-0.1", "NaN"] {
            let e = Config::try_parse_from(["aip-primitives", "--task-prior-floor", bad]).map(|_| ()).expect_err("refused").to_string();
            assert!(e.contains("--task-prior-floor") && e.contains("not a weight in [0, 1]"), "{e}");
        }
    }
}
