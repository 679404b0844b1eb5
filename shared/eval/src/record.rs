//! Per-handover records of a run, built from the messages the cell passes (predictions,
//! recognitions, confirmed actions, commands, statuses, the simulation's ground truth, the
//! handover reports): the same code for `aip cell` (what its monitor session receives over
//! zenoh) and for the in-process runner (what the harness passes by hand).

use std::collections::{BTreeMap, BTreeSet};

use aip_msgs::{CommandState, Handover, Prediction, Purpose, Recognition, RobotCommand, RobotStatus, SimEvent, SimEventKind, TaskAction};
use aip_primitives::executive::Mode;
use serde::Serialize;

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
    /// The reach onset the executive detected (its `requested_at`).
    pub report_requested_at: Option<f64>,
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
    done: BTreeSet<u64>,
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

/// Turns the cell's messages into a [`RunOut`]. Feed it every message of a run in the order
/// it arrives; `ty` maps a part's label to its interaction type.
#[derive(Debug, Default)]
pub struct RunRecorder {
    /// What was measured so far.
    pub out: RunOut,
    motions: MotionTimes,
    latest_prediction: Option<Prediction>,
    /// Per command id, the cell time of the first word that it ended (done or aborted).
    pub ends: BTreeMap<u64, f64>,
}

impl RunRecorder {
    /// A recorder for a run in `mode`.
    pub fn new(mode: Mode) -> Self {
        RunRecorder { out: RunOut { mode: Some(mode), ..RunOut::default() }, ..RunRecorder::default() }
    }

    fn step(&mut self, step: u32) -> &mut StepRecord {
        self.out.steps.entry(step).or_insert_with(|| StepRecord { step, ..Default::default() })
    }

    /// `sequence/prediction`.
    pub fn prediction(&mut self, p: &Prediction) {
        self.latest_prediction = Some(p.clone());
    }

    /// `primitives/recognition`: the posterior and observed fraction until a decision.
    pub fn recognition(&mut self, r: &Recognition) {
        let s = self.step(r.step);
        if let Some(best) = r.scores.iter().max_by(|x, y| x.posterior.total_cmp(&y.posterior))
            && s.recognised.is_none()
        {
            s.posterior = Some(best.posterior);
            s.observed_fraction = Some(r.observed_fraction);
        }
    }

    /// `task/action`: the recognised type (a correction after a refusal replaces it; the
    /// history sent again to a returning sequencer does not).
    pub fn action(&mut self, x: &TaskAction) {
        let s = self.step(x.step);
        if x.predicted.is_some() || s.recognised.is_none() {
            s.recognised = Some(x.interaction.clone());
        }
    }

    /// `sim/event`: the ground truth.
    pub fn event(&mut self, e: &SimEvent) {
        match &e.event {
            SimEventKind::ReachStarted { step, label, interaction } => {
                let predicted = self.latest_prediction.as_ref().filter(|p| p.history_len == *step).and_then(|p| p.next.clone());
                let s = self.step(*step);
                s.wanted = Some(label.clone());
                s.interaction = Some(interaction.clone());
                s.requested_at = Some(e.stamp);
                s.predicted = predicted;
            }
            SimEventKind::Delivered { step, label, wanted, requested_at } => {
                let s = self.step(*step);
                s.delivered = Some(label.clone());
                s.wanted = Some(wanted.clone());
                s.requested_at = Some(*requested_at);
                s.delivered_at = Some(e.stamp);
                s.wait_s = Some(e.stamp - requested_at);
            }
            SimEventKind::Finished => self.out.finished = true,
            _ => {}
        }
    }

    /// `task/handover`: the executive's report.
    pub fn handover(&mut self, h: &Handover) {
        let s = self.step(h.step);
        s.pretriggered = h.pretriggered;
        s.correct = h.correct;
        s.report_wait_s = Some(h.wait_s);
        s.report_requested_at = Some(h.requested_at);
        if s.recognised.is_none() {
            s.recognised = Some(h.interaction.clone());
        }
    }

    /// `robot/command`.
    pub fn command(&mut self, c: &RobotCommand) {
        self.motions.command(c);
    }

    /// `robot/status`; `ty` maps a label to its interaction type.
    pub fn status(&mut self, s: &RobotStatus, ty: impl Fn(&str) -> String) {
        if matches!(s.state, CommandState::Done | CommandState::Aborted { .. }) {
            self.ends.entry(s.id).or_insert(s.stamp);
        }
        self.motions.status(s, &mut self.out, ty);
    }

    /// `clock`.
    pub fn clock(&mut self, t: f64) {
        self.out.cell_s = self.out.cell_s.max(t);
    }

    /// Every command seen, by id (its start the earliest of its revisions).
    pub fn commands(&self) -> &BTreeMap<u64, RobotCommand> {
        &self.motions.cmds
    }

    /// Handovers with both the simulation's delivery and the executive's report.
    pub fn reported(&self) -> usize {
        self.out.steps.values().filter(|s| s.delivered.is_some() && s.report_wait_s.is_some()).count()
    }
}

/// One progress line per handover, as `aip cell` and `aip sim` print them.
pub fn progress_line(r: &StepRecord, n: usize) -> String {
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
