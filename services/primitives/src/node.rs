//! The executive as the cell runs it, transport-free: every input the primitives service
//! receives goes in ([`Input`]), everything it must publish comes out ([`Output`]), and time
//! is an argument (`wall`, seconds on any monotonic clock). The zenoh service
//! ([`crate::service`]) and the in-process runner (`aip-eval`'s harness, behind `aip sim` and
//! `aip eval`) are thin adapters around it, so that every figure measures the loop `aip cell`
//! runs. On top of the [`Executive`]'s state machine it:
//!
//! - maps `robot/joint_state` (any joint order, any extra joints) to the arm's joints;
//! - holds a prediction until the robot has been seen (its first joint state): no command
//!   goes to an arm that is not there;
//! - follows the sequencer's liveliness: reactive while it is gone (the prediction is
//!   forgotten), and when it comes (back) the confirmed history is sent to it again and the
//!   prediction after it asked for ([`Output::AskPrediction`]);
//! - notices a command lost on the way to the arm (the arm keeps reporting an older one for
//!   [`LOST_AFTER_S`] after the newest was sent) and sends it again.

use aip_msgs::{CommandState, JointState, Prediction, RobotStatus, TaskAction, WristSample};

use crate::executive::{Executive, Mode, Output};

/// Wall seconds after which a command the arm has not reported on counts as lost.
pub const LOST_AFTER_S: f64 = 1.5;

/// A wrist marker farther than this from the robot's base (m) is not a human in the cell.
pub const WRIST_RANGE_M: f64 = 5.0;
/// A wrist faster than this (m/s) between two samples is a glitch of the marker, not a hand.
pub const WRIST_SPEED_M_S: f64 = 10.0;
/// After this many samples in a row refused as too fast, the marker has really moved (or the
/// sample before was the glitch): the next one is taken as the new reference.
pub const WRIST_JUMP_RESET: u32 = 10;
/// A wrist sample stamped more than this (s) off the robot's newest joint state is refused.
pub const WRIST_STAMP_SKEW_S: f64 = 5.0;
/// Refused samples are logged at most once per this many wall seconds (with their count).
pub const WARN_EVERY_S: f64 = 1.0;

/// Why a wrist sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadWrist {
    /// A stamp or a coordinate is NaN or infinite.
    NotFinite,
    /// Farther than [`WRIST_RANGE_M`] from the base.
    OutOfRange,
    /// Older than the newest sample taken.
    Backwards,
    /// More than [`WRIST_STAMP_SKEW_S`] off the robot's clock.
    Skewed,
    /// Faster than [`WRIST_SPEED_M_S`] from the last sample taken.
    Jump,
}

/// Checks wrist samples before they reach recognition: a single NaN, infinite, far-away,
/// backwards, mis-stamped or impossibly fast sample would otherwise make every later
/// likelihood of the reach `-inf` or start a phantom reach.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct WristGate {
    last: Option<(f64, [f64; 3])>,
    jumps: u32,
    /// Samples refused so far.
    pub refused: u64,
    warned_at: Option<f64>,
    since_warned: u64,
}

impl WristGate {
    /// Whether `w` may be used, given the robot's newest joint-state stamp (if any).
    pub fn check(&mut self, w: &WristSample, robot_clock: Option<f64>) -> Result<(), BadWrist> {
        if !w.stamp.is_finite() || w.position.iter().any(|x| !x.is_finite()) {
            return Err(BadWrist::NotFinite);
        }
        if w.position.iter().map(|x| x * x).sum::<f64>().sqrt() > WRIST_RANGE_M {
            return Err(BadWrist::OutOfRange);
        }
        if robot_clock.is_some_and(|t| (w.stamp - t).abs() > WRIST_STAMP_SKEW_S) {
            return Err(BadWrist::Skewed);
        }
        if let Some((t0, p0)) = self.last {
            if w.stamp < t0 {
                return Err(BadWrist::Backwards);
            }
            let d = p0.iter().zip(&w.position).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            let dt = (w.stamp - t0).max(1e-3);
            if d / dt > WRIST_SPEED_M_S && self.jumps < WRIST_JUMP_RESET {
                self.jumps += 1;
                return Err(BadWrist::Jump);
            }
        }
        self.jumps = 0;
        self.last = Some((w.stamp, w.position));
        Ok(())
    }

    /// Counts a refusal; true when it is time to log (at most once per [`WARN_EVERY_S`]).
    fn count(&mut self, wall: f64) -> bool {
        self.refused += 1;
        self.since_warned += 1;
        if self.warned_at.is_none_or(|t| wall - t >= WARN_EVERY_S) {
            self.warned_at = Some(wall);
            return true;
        }
        false
    }
}

/// What the primitives service receives.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// `human/wrist`.
    Wrist(WristSample),
    /// `robot/joint_state`.
    Joints(JointState),
    /// `robot/status`.
    Status(RobotStatus),
    /// `sequence/prediction`, or the reply to an [`Output::AskPrediction`].
    Prediction(Prediction),
    /// The sequencer's liveliness token appeared.
    SequencerUp,
    /// The sequencer's liveliness token went away.
    SequencerDown,
}

/// Notices a command lost on the way to the arm: the arm re-announces its newest command's
/// state periodically, so when it keeps reporting on an older command [`LOST_AFTER_S`] (wall
/// time, immune to the cell clock's backlog) after the newest was sent, that one never arrived.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct LostCommand {
    /// The newest command id sent, when (wall s), and whether the arm has reported on it.
    sent: Option<(u64, f64, bool)>,
}

impl LostCommand {
    /// A status from the arm at wall time `wall`: true when it shows the newest command lost.
    pub fn lost(&mut self, s: &RobotStatus, wall: f64) -> bool {
        match self.sent.as_mut() {
            Some((id, _, acked)) if s.id >= *id => {
                *acked = true;
                false
            }
            Some((_, at, false)) => !matches!(s.state, CommandState::Rejected { .. }) && wall - *at >= LOST_AFTER_S,
            _ => false,
        }
    }

    /// Remembers the newest command among `out`, sent at wall time `wall`.
    pub fn note(&mut self, newest: Option<u64>, out: &[Output], wall: f64) {
        for o in out {
            if let Output::Command(c) = o
                && newest == Some(c.id)
            {
                match self.sent {
                    Some((id, _, acked)) if id == c.id && acked => {}
                    _ => self.sent = Some((c.id, wall, false)),
                }
            }
        }
    }
}

/// The executive node.
pub struct ExecutiveNode {
    exec: Executive,
    /// The mode asked for; the executive runs reactively while the sequencer is away.
    configured: Mode,
    /// The arm's joints, base first.
    arm: Vec<String>,
    /// The last joint names seen and where the arm's joints are among them.
    arm_idx: Option<(Vec<String>, Vec<usize>)>,
    robot_seen: bool,
    held: Option<Prediction>,
    lost: LostCommand,
    wrist: WristGate,
    /// The stamp of the robot's newest joint state.
    robot_clock: Option<f64>,
    /// The newest cell time seen.
    now: f64,
}

impl ExecutiveNode {
    /// A node around `exec`, reactive until the sequencer is seen ([`Input::SequencerUp`]).
    pub fn new(mut exec: Executive) -> Self {
        let configured = exec.mode();
        exec.set_mode(Mode::Reactive);
        let arm = exec.layout().arm_joints();
        ExecutiveNode {
            exec,
            configured,
            arm,
            arm_idx: None,
            robot_seen: false,
            held: None,
            lost: LostCommand::default(),
            wrist: WristGate::default(),
            robot_clock: None,
            now: 0.0,
        }
    }

    /// The executive inside.
    pub fn executive(&self) -> &Executive {
        &self.exec
    }

    /// The mode asked for (the executive's own is reactive while the sequencer is away).
    pub fn configured_mode(&self) -> Mode {
        self.configured
    }

    /// Wrist samples refused so far (see [`WristGate`]).
    pub fn refused_wrist_samples(&self) -> u64 {
        self.wrist.refused
    }

    /// Whether the robot has been seen (a joint state with the arm's joints arrived).
    pub fn robot_seen(&self) -> bool {
        self.robot_seen
    }

    /// One input at wall time `wall` (s, monotonic); what to publish.
    pub fn handle(&mut self, input: Input, wall: f64) -> Vec<Output> {
        let out = match input {
            Input::Wrist(w) => match self.wrist.check(&w, self.robot_clock) {
                Ok(()) => {
                    self.now = self.now.max(w.stamp);
                    self.exec.on_wrist(&w)
                }
                Err(why) => {
                    if self.wrist.count(wall) {
                        let n = std::mem::take(&mut self.wrist.since_warned);
                        tracing::warn!(?why, stamp = w.stamp, position = ?w.position, refused = self.wrist.refused, since_last_warning = n, "wrist sample refused");
                    }
                    vec![]
                }
            },
            Input::Status(s) => {
                self.now = self.now.max(s.stamp);
                let mut o = self.exec.on_status(&s);
                if o.is_empty()
                    && self.lost.lost(&s, wall)
                    && let Some(c) = self.exec.resend_newest(self.now)
                {
                    o.push(Output::Command(c));
                }
                o
            }
            Input::Joints(j) => self.joints(&j),
            Input::Prediction(p) => self.prediction(p),
            Input::SequencerUp => self.sequencer_up(),
            Input::SequencerDown => {
                tracing::warn!(k = self.exec.history().len(), "the sequencer is gone: reactive until it returns");
                self.exec.set_mode(Mode::Reactive);
                self.exec.forget_prediction();
                vec![]
            }
        };
        self.lost.note(self.exec.newest_command(), &out, wall);
        out
    }

    fn joints(&mut self, j: &JointState) -> Vec<Output> {
        if self.arm_idx.as_ref().is_none_or(|(names, _)| *names != j.names) {
            let idx: Option<Vec<usize>> = self.arm.iter().map(|a| j.names.iter().position(|n| n == a)).collect();
            match idx {
                Some(idx) => self.arm_idx = Some((j.names.clone(), idx)),
                None => {
                    tracing::warn!(names = ?j.names, "robot/joint_state lacks arm joints; ignored");
                    return vec![];
                }
            }
        }
        let Some((_, idx)) = self.arm_idx.as_ref() else { return vec![] };
        if idx.iter().any(|&i| i >= j.q.len()) {
            tracing::warn!(names = j.names.len(), positions = j.q.len(), "robot/joint_state has fewer positions than names; ignored");
            return vec![];
        }
        let q: Vec<f64> = idx.iter().map(|&i| j.q[i]).collect();
        if !j.stamp.is_finite() || q.iter().any(|x| !x.is_finite()) {
            tracing::warn!(stamp = j.stamp, "robot/joint_state with a value that is not finite; ignored");
            return vec![];
        }
        self.robot_clock = Some(self.robot_clock.map_or(j.stamp, |t| t.max(j.stamp)));
        self.exec.on_joints(&q);
        if self.robot_seen {
            return vec![];
        }
        self.robot_seen = true;
        self.now = self.now.max(j.stamp);
        tracing::info!(t = j.stamp, "the robot is there");
        match self.held.take() {
            Some(p) if self.exec.mode() == Mode::Anticipative => self.exec.on_prediction(&p, self.now),
            _ => vec![],
        }
    }

    fn prediction(&mut self, p: Prediction) -> Vec<Output> {
        tracing::debug!(k = p.history_len, next = ?p.next, "prediction");
        if !self.robot_seen {
            self.held = Some(p);
            vec![]
        } else if self.exec.mode() == Mode::Anticipative {
            self.exec.on_prediction(&p, self.now)
        } else {
            vec![]
        }
    }

    fn sequencer_up(&mut self) -> Vec<Output> {
        let anticipative = self.configured == Mode::Anticipative;
        tracing::info!(
            k = self.exec.history().len(),
            "the sequencer is up: anticipation {}",
            if anticipative { "on" } else { "stays off" }
        );
        self.exec.set_mode(self.configured);
        // the sequencer may have missed actions while it was away: send it the confirmed
        // history again (it corrects from step 0), and ask it for the prediction after it
        let tb = &self.exec.layout().toolbox;
        let mut out: Vec<Output> = self
            .exec
            .history()
            .iter()
            .enumerate()
            .map(|(i, label)| {
                let interaction = tb.interaction_of(label).unwrap_or_default().to_string();
                Output::Action(TaskAction { stamp: self.now, step: i as u32, label: label.clone(), interaction, predicted: None })
            })
            .collect();
        if anticipative {
            out.push(Output::AskPrediction(self.exec.history().to_vec()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(stamp: f64, position: [f64; 3]) -> WristSample {
        WristSample { stamp, seq: 0, position }
    }

    #[test]
    fn the_wrist_gate_refuses_what_no_hand_does() {
        let mut g = WristGate::default();
        assert_eq!(g.check(&w(1.0, [1.2, 0.3, 0.1]), Some(1.0)), Ok(()));
        assert_eq!(g.check(&w(1.01, [f64::NAN, f64::NAN, f64::NAN]), Some(1.0)), Err(BadWrist::NotFinite));
        assert_eq!(g.check(&w(f64::INFINITY, [1.2, 0.3, 0.1]), Some(1.0)), Err(BadWrist::NotFinite));
        assert_eq!(g.check(&w(1.01, [f64::INFINITY, 0.0, 0.0]), Some(1.0)), Err(BadWrist::NotFinite));
        assert_eq!(g.check(&w(1.01, [1e160, 0.0, 0.0]), Some(1.0)), Err(BadWrist::OutOfRange));
        assert_eq!(g.check(&w(1e9, [1.2, 0.3, 0.1]), Some(1.0)), Err(BadWrist::Skewed));
        assert_eq!(g.check(&w(0.5, [1.2, 0.3, 0.1]), Some(1.0)), Err(BadWrist::Backwards));
        // 1 m in 10 ms
        assert_eq!(g.check(&w(1.02, [0.2, 0.3, 0.1]), Some(1.0)), Err(BadWrist::Jump));
        // a hand that moves, at a hand's speed
        assert_eq!(g.check(&w(1.03, [1.21, 0.3, 0.1]), Some(1.0)), Ok(()));
        // a marker that really moved far: after the resets, the new place is taken
        for k in 0..WRIST_JUMP_RESET {
            assert_eq!(g.check(&w(1.04 + 0.01 * k as f64, [0.2, 0.3, 0.1]), Some(1.0)), Err(BadWrist::Jump));
        }
        assert_eq!(g.check(&w(1.2, [0.2, 0.3, 0.1]), Some(1.0)), Ok(()));
        // logging: once per WARN_EVERY_S
        assert!(g.count(0.0));
        assert!(!g.count(0.5));
        assert!(g.count(1.0));
    }

    fn st(id: u64, state: CommandState) -> RobotStatus {
        RobotStatus { stamp: 0.0, id, revision: 0, state }
    }

    #[test]
    fn a_command_is_lost_when_the_arm_keeps_reporting_an_older_one_for_long_enough() {
        let mut l = LostCommand::default();
        assert!(!l.lost(&st(1, CommandState::Done), 0.0), "nothing sent");
        // sent just now: news of an older command is not yet a loss
        l.sent = Some((5, 10.0, false));
        assert!(!l.lost(&st(4, CommandState::Done), 10.0));
        // long enough ago, and the arm still reports on an older one (not a rejection)
        let late = 10.0 + LOST_AFTER_S + 0.01;
        assert!(!l.lost(&st(4, CommandState::Rejected { reason: "x".into() }), late));
        assert!(l.lost(&st(4, CommandState::Done), late));
        assert!(l.lost(&st(3, CommandState::Progress { fraction: 0.5 }), late));
        // once the arm reports on it, it is not lost, whatever comes later
        assert!(!l.lost(&st(5, CommandState::Accepted), late));
        assert!(!l.lost(&st(4, CommandState::Done), late + 100.0));
    }
}
