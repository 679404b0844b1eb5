//! The primitives service: the [`Executive`] on zenoh. It subscribes to `human/wrist`,
//! `robot/joint_state`, `robot/status` and `sequence/prediction`, publishes `robot/command`,
//! `task/action`, `primitives/recognition` and `task/handover`, and watches the sequencer's
//! liveliness token: while it is gone the executive works purely reactively (recognise, then
//! pre-grasp and hand over); when it comes back the confirmed history is sent to it again and
//! anticipation resumes.

use std::future::Future;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use aip_arm_sim::cell::CellLayout;
use aip_core::LookupTable;
use aip_core::model::Model;
use aip_msgs::{
    CommandState, Handover, JointState, PredictReply, PredictRequest, Prediction, Recognition, RobotCommand, RobotStatus, TaskAction,
    Topic, WristSample,
};
use aip_node::{Node, NodeArgs, TypedPublisher};
use anyhow::{Result, anyhow};
use clap::Parser;
use zenoh::sample::SampleKind;

use crate::executive::{ExecConfig, Executive, Mode, Output};

/// The shipped users' table (the default `--table`).
pub const SHIPPED_TABLE: &str = include_str!("../../../data/sequences.txt");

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
    /// Posterior at which recognition decides (eq. 6).
    #[arg(long, default_value_t = 0.9)]
    pub confidence: f64,
    /// Re-condition the handover trajectory at most this often while approaching (cell s).
    #[arg(long, default_value_t = 0.05)]
    pub revision_period: f64,
    /// Zenoh and cell options.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// Loads the model and table of `cfg` and builds the executive.
pub fn executive(cfg: &Config) -> Result<Executive> {
    let model = match &cfg.model {
        Some(p) => Model::load(p)?,
        None => crate::default_model()?,
    };
    let table = match &cfg.table {
        Some(p) => LookupTable::from_path(p, None)?,
        None => LookupTable::parse(SHIPPED_TABLE, "data/sequences.txt (embedded)", None)?,
    };
    if !(cfg.confidence > 0.0 && cfg.confidence <= 1.0) {
        return Err(anyhow!("--confidence {}: must be in (0, 1]", cfg.confidence));
    }
    if cfg.revision_period.is_nan() || cfg.revision_period < 0.0 {
        return Err(anyhow!("--revision-period {}: must be >= 0", cfg.revision_period));
    }
    let ec = ExecConfig { mode: cfg.exec_mode, confidence: cfg.confidence, revision_period: cfg.revision_period, ..ExecConfig::default() };
    Executive::new(ec, CellLayout::default_cell(), model, table).map_err(anyhow::Error::msg)
}

struct Outputs {
    command: TypedPublisher<RobotCommand>,
    action: TypedPublisher<TaskAction>,
    recognition: TypedPublisher<Recognition>,
    handover: TypedPublisher<Handover>,
}

impl Outputs {
    async fn send(&self, out: Vec<Output>) -> Result<()> {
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
                Output::Handover(h) => {
                    tracing::info!(step = h.step, label = %h.label, wait = h.wait_s, pretriggered = h.pretriggered, correct = h.correct, "handover");
                    self.handover.put(&h).await?
                }
            }
        }
        Ok(())
    }
}

/// Wall time after which a command the arm has not reported on counts as lost.
pub const LOST_AFTER: Duration = Duration::from_millis(1500);

/// Notices a command lost on the way to the arm: the arm re-announces its newest command's
/// state periodically, so when it keeps reporting on an older command [`LOST_AFTER`] (wall
/// time, immune to the cell clock's backlog) after the newest was sent, that one never arrived.
#[derive(Debug, Default)]
struct LostCommand {
    /// The newest command id sent, when, and whether the arm has reported on it.
    sent: Option<(u64, Instant, bool)>,
}

impl LostCommand {
    /// A status from the arm: true when it shows the newest command lost.
    fn lost(&mut self, s: &RobotStatus) -> bool {
        match self.sent.as_mut() {
            Some((id, _, acked)) if s.id >= *id => {
                *acked = true;
                false
            }
            Some((_, at, false)) => !matches!(s.state, CommandState::Rejected { .. }) && at.elapsed() >= LOST_AFTER,
            _ => false,
        }
    }

    /// Remembers the newest command among `out`.
    fn note(&mut self, exec: &Executive, out: &[Output]) {
        for o in out {
            if let Output::Command(c) = o
                && exec.newest_command() == Some(c.id)
            {
                match self.sent {
                    Some((id, _, acked)) if id == c.id && acked => {}
                    _ => self.sent = Some((c.id, Instant::now(), false)),
                }
            }
        }
    }
}

/// Runs the executive on an open node until `shutdown` resolves.
pub async fn run(node: &Node, mut exec: Executive, shutdown: impl Future<Output = ()>) -> Result<()> {
    let wrist = node.subscriber::<WristSample>(Topic::HumanWrist).await?;
    let joints = node.subscriber::<JointState>(Topic::RobotJointState).await?;
    let status = node.subscriber::<RobotStatus>(Topic::RobotStatus).await?;
    let predictions = node.subscriber::<Prediction>(Topic::SequencePrediction).await?;
    let out = Outputs {
        command: node.publisher(Topic::RobotCommand).await?,
        action: node.publisher(Topic::TaskAction).await?,
        recognition: node.publisher(Topic::PrimitivesRecognition).await?,
        handover: node.publisher(Topic::TaskHandover).await?,
    };
    let sequencer = node
        .session
        .liveliness()
        .declare_subscriber(node.keys.alive("sequencer"))
        .history(true)
        .await
        .map_err(|e| anyhow!("watch the sequencer's token: {e}"))?;
    let configured = exec.mode();
    let layout = CellLayout::default_cell();
    let arm = layout.arm_joints();
    let mut arm_idx: Option<(Vec<String>, Vec<usize>)> = None;
    let (ptx, mut prx) = tokio::sync::mpsc::unbounded_channel::<Prediction>();
    exec.set_mode(Mode::Reactive); // until the sequencer is seen
    let mut now = 0.0;
    // no command before the robot is known to be there (its first joint state): a prediction
    // that arrives earlier waits
    let mut robot_seen = false;
    let mut held: Option<Prediction> = None;
    let mut lost = LostCommand::default();
    node.ready().await?;
    tracing::info!(mode = ?configured, "primitives running; reactive until the sequencer is seen");
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            w = wrist.recv() => {
                let Some(w) = w else { break };
                now = w.stamp;
                { let o = exec.on_wrist(&w); lost.note(&exec, &o); out.send(o).await?; }
            }
            s = status.recv() => {
                let Some(s) = s else { break };
                now = s.stamp;
                let mut o = exec.on_status(&s);
                if o.is_empty() && lost.lost(&s) && let Some(c) = exec.resend_newest(now) {
                    o.push(Output::Command(c));
                }
                lost.note(&exec, &o);
                out.send(o).await?;
            }
            j = joints.recv() => {
                let Some(j) = j else { break };
                if arm_idx.as_ref().is_none_or(|(names, _)| *names != j.names) {
                    let idx: Option<Vec<usize>> = arm.iter().map(|a| j.names.iter().position(|n| n == a)).collect();
                    match idx {
                        Some(idx) => arm_idx = Some((j.names.clone(), idx)),
                        None => {
                            tracing::warn!(names = ?j.names, "robot/joint_state lacks arm joints; ignored");
                            continue;
                        }
                    }
                }
                let (_, idx) = arm_idx.as_ref().expect("set above");
                if idx.iter().all(|&i| i < j.q.len()) {
                    exec.on_joints(&idx.iter().map(|&i| j.q[i]).collect::<Vec<_>>());
                    if !robot_seen {
                        robot_seen = true;
                        now = now.max(j.stamp);
                        tracing::info!(t = j.stamp, "the robot is there");
                        if let Some(p) = held.take() && exec.mode() == Mode::Anticipative {
                            { let o = exec.on_prediction(&p, now); lost.note(&exec, &o); out.send(o).await?; }
                        }
                    }
                }
            }
            p = predictions.recv() => {
                let Some(p) = p else { break };
                tracing::debug!(k = p.history_len, next = ?p.next, "prediction");
                if !robot_seen {
                    held = Some(p);
                } else if exec.mode() == Mode::Anticipative {
                    { let o = exec.on_prediction(&p, now); lost.note(&exec, &o); out.send(o).await?; }
                }
            }
            p = prx.recv() => {
                if let Some(p) = p {
                    if !robot_seen {
                        held = Some(p);
                    } else if exec.mode() == Mode::Anticipative {
                        { let o = exec.on_prediction(&p, now); lost.note(&exec, &o); out.send(o).await?; }
                    }
                }
            }
            t = sequencer.recv_async() => {
                let Ok(t) = t else { break };
                match t.kind() {
                    SampleKind::Put => {
                        tracing::info!(k = exec.history().len(), "the sequencer is up: anticipation {}", if configured == Mode::Anticipative { "on" } else { "stays off" });
                        exec.set_mode(configured);
                        // the sequencer may have missed actions while it was away: send it the
                        // confirmed history again (it corrects from step 0), and ask it directly
                        // for the prediction after it
                        for (i, label) in exec.history().iter().enumerate() {
                            let interaction = layout.toolbox.interaction_of(label).unwrap_or_default().to_string();
                            let a = TaskAction { stamp: now, step: i as u32, label: label.clone(), interaction, predicted: None };
                            out.action.put(&a).await?;
                        }
                        if configured == Mode::Anticipative {
                            let history = exec.history().to_vec();
                            let (session, keys, codec, tx) = (node.session.clone(), node.keys.clone(), node.codec, ptx.clone());
                            tokio::spawn(async move {
                                if let Some(p) = ask(&session, &keys, codec, history, Duration::from_secs(5)).await {
                                    let _ = tx.send(p);
                                }
                            });
                        }
                    }
                    SampleKind::Delete => {
                        tracing::warn!(k = exec.history().len(), "the sequencer is gone: reactive until it returns");
                        exec.set_mode(Mode::Reactive);
                        exec.forget_prediction();
                    }
                }
            }
        }
    }
    tracing::info!(rejected = node.rejected.get(), steps = exec.history().len(), "primitives stopped");
    Ok(())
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
    let (bytes, enc) = aip_msgs::encode(&PredictRequest { history }, codec);
    let replies = session
        .get(keys.sequence_predict())
        .payload(bytes)
        .encoding(zenoh::bytes::Encoding::from(enc.as_str()))
        .timeout(timeout)
        .await
        .ok()?;
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            match aip_node::decode_sample::<PredictReply>(s) {
                Ok(PredictReply::Ok(p)) => return Some(p),
                Ok(PredictReply::Error { message }) => tracing::warn!(%message, "the sequencer could not predict"),
                Err(e) => tracing::warn!(error = %e, "bad reply from sequence/predict"),
            }
        }
    }
    None
}

/// The binary: parse, open the node, run until SIGINT / SIGTERM, close cleanly.
pub fn main_entry() -> std::process::ExitCode {
    let cfg = Config::parse();
    aip_node::serve("primitives", &cfg.node, async |node| {
        let exec = executive(&cfg)?;
        run(node, exec, aip_node::shutdown_signal()).await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(id: u64, state: CommandState) -> RobotStatus {
        RobotStatus { stamp: 0.0, id, revision: 0, state }
    }

    #[test]
    fn a_command_is_lost_when_the_arm_keeps_reporting_an_older_one_for_long_enough() {
        let mut l = LostCommand::default();
        assert!(!l.lost(&st(1, CommandState::Done)), "nothing sent");
        // sent just now: news of an older command is not yet a loss
        l.sent = Some((5, Instant::now(), false));
        assert!(!l.lost(&st(4, CommandState::Done)));
        // long enough ago, and the arm still reports on an older one (not a rejection)
        l.sent = Some((5, Instant::now() - LOST_AFTER - Duration::from_millis(10), false));
        assert!(!l.lost(&st(4, CommandState::Rejected { reason: "x".into() })));
        assert!(l.lost(&st(4, CommandState::Done)));
        assert!(l.lost(&st(3, CommandState::Progress { fraction: 0.5 })));
        // once the arm reports on it, it is not lost, whatever comes later
        assert!(!l.lost(&st(5, CommandState::Accepted)));
        assert!(!l.lost(&st(4, CommandState::Done)));
    }
}
