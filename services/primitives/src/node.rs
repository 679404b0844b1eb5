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
    /// The newest cell time seen.
    now: f64,
}

impl ExecutiveNode {
    /// A node around `exec`, reactive until the sequencer is seen ([`Input::SequencerUp`]).
    pub fn new(mut exec: Executive) -> Self {
        let configured = exec.mode();
        exec.set_mode(Mode::Reactive);
        let arm = exec.layout().arm_joints();
        ExecutiveNode { exec, configured, arm, arm_idx: None, robot_seen: false, held: None, lost: LostCommand::default(), now: 0.0 }
    }

    /// The executive inside.
    pub fn executive(&self) -> &Executive {
        &self.exec
    }

    /// The mode asked for (the executive's own is reactive while the sequencer is away).
    pub fn configured_mode(&self) -> Mode {
        self.configured
    }

    /// Whether the robot has been seen (a joint state with the arm's joints arrived).
    pub fn robot_seen(&self) -> bool {
        self.robot_seen
    }

    /// One input at wall time `wall` (s, monotonic); what to publish.
    pub fn handle(&mut self, input: Input, wall: f64) -> Vec<Output> {
        let out = match input {
            Input::Wrist(w) => {
                self.now = self.now.max(w.stamp);
                self.exec.on_wrist(&w)
            }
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
