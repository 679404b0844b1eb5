//! Per-handover records of a run, built from the messages the cell passes (predictions,
//! recognitions, confirmed actions, commands, statuses, the simulation's ground truth, the
//! handover reports): the same code for `aip cell` (what its monitor session receives over
//! zenoh) and for the in-process runner (what the harness passes by hand).

use std::collections::{BTreeMap, BTreeSet};

use aip_msgs::{
    CommandState, Decision, ExecutiveEvent, ExecutiveEventKind, Handover, Prediction, Purpose, Recognition, RefusalCause, RobotCommand,
    RobotStatus, SimEvent, SimEventKind, TaskAction,
};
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
    /// What the robot did while the human worked (`primitives/decision`): `rest`, `hedge` or
    /// `pregrasp`; `None` when it made no decision (reactive, or no prediction).
    pub decision: Option<String>,
    /// The decision's expected wait minus staying at rest's (s).
    pub expected_gain_s: Option<f64>,
    /// Offers of this step the human did not take (`primitives/event`), on the primitives and
    /// at the hand.
    pub refused: u32,
    /// Grasps of this step aborted at the station (no such part there), which the executive
    /// takes as a refusal of the recognised type.
    pub grasps_aborted: u32,
    /// Offers of this step at the observed hand (the fallback once every primitive's handover
    /// was refused).
    pub placed: u32,
    /// Times this step's reach was given up (every offer refused; the next reach recognised
    /// afresh).
    pub given_up: u32,
}

/// What one run measured.
#[derive(Debug, Clone, Default)]
pub struct RunOut {
    /// Mode of the run.
    pub mode: Option<Mode>,
    /// Per step.
    pub steps: BTreeMap<u32, StepRecord>,
    /// Pre-grasp durations (type, s), start to done, of the pre-grasps from rest (Table 1's).
    pub pregrasp: Vec<(String, f64)>,
    /// Pre-grasps that started from the hedging posture (type, s): the short move the
    /// expected-wait rule buys by hedging, kept out of Table 1's pre-grasp time.
    pub pregrasp_from_hedge: Vec<(String, f64)>,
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
/// end of the handover. A motion starts with the earliest of its revisions that the arm did not
/// reject: a command the arm refused (it came too late to start where the arm was) and that the
/// executive sent again, starting later, moved the arm only from the later start. Only a
/// command's first `done` counts: the arm re-announces its newest command's state. Shared by
/// `aip cell` (zenoh) and `aip eval` (in one process).
#[derive(Debug, Default)]
pub struct MotionTimes {
    /// Every command by id, its start the earliest of its revisions not rejected (of all of
    /// them while every one was).
    pub cmds: BTreeMap<u64, RobotCommand>,
    /// Per command id, each revision's start.
    starts: BTreeMap<u64, BTreeMap<u32, f64>>,
    rejected: BTreeSet<(u64, u32)>,
    grasp_start: BTreeMap<u32, f64>,
    done: BTreeSet<u64>,
    /// The pre-grasp commands sent right after a hedge (the arm came from the hedging posture).
    from_hedge: BTreeSet<u64>,
    last: Option<Purpose>,
}

impl MotionTimes {
    /// A command (or a revision of one) sent.
    pub fn command(&mut self, c: &RobotCommand) {
        if !self.starts.contains_key(&c.id) {
            if c.purpose == Purpose::PreGrasp && self.last == Some(Purpose::Hedge) {
                self.from_hedge.insert(c.id);
            }
            self.last = Some(c.purpose);
        }
        self.starts.entry(c.id).or_default().insert(c.revision, c.start);
        let start = self.start_of(c.id).unwrap_or(c.start);
        self.cmds.insert(c.id, RobotCommand { start, ..c.clone() });
    }

    /// The earliest start of command `id`'s revisions not rejected; of all of them while every
    /// one was.
    fn start_of(&self, id: u64) -> Option<f64> {
        let revs = self.starts.get(&id)?;
        let earliest = |ok: &dyn Fn(u32) -> bool| revs.iter().filter(|(r, _)| ok(**r)).map(|(_, s)| *s).reduce(f64::min);
        earliest(&|r| !self.rejected.contains(&(id, r))).or_else(|| earliest(&|_| true))
    }

    /// A status: a rejection takes that revision out of the motion's start; a command's first
    /// `done` adds its duration to `out` (`ty`: a part's type).
    pub fn status(&mut self, s: &RobotStatus, out: &mut RunOut, ty: impl Fn(&str) -> String) {
        if let CommandState::Rejected { .. } = s.state
            && self.rejected.insert((s.id, s.revision))
            && let Some(start) = self.start_of(s.id)
            && let Some(c) = self.cmds.get_mut(&s.id)
        {
            c.start = start;
        }
        if s.state != CommandState::Done || !self.done.insert(s.id) {
            return;
        }
        let Some(c) = self.cmds.get(&s.id) else { return };
        match (c.purpose, c.grasp) {
            (Purpose::PreGrasp, _) if self.from_hedge.contains(&s.id) => out.pregrasp_from_hedge.push((ty(&c.part), s.stamp - c.start)),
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
    /// Per step, the stamp of the recognition whose posterior the step holds.
    recognition_stamps: BTreeMap<u32, f64>,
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

    /// `primitives/recognition`: the posterior and observed fraction of the step's newest
    /// recognition by its stamp. The executive stops recognising a reach once it has decided
    /// (the next recognitions are about the next step), so that is the deciding one, whether it
    /// arrives before or after the `task/action` it led to: over zenoh the two topics reach a
    /// subscriber in no common order.
    pub fn recognition(&mut self, r: &Recognition) {
        let Some(best) = r.scores.iter().max_by(|x, y| x.posterior.total_cmp(&y.posterior)) else { return };
        if self.recognition_stamps.get(&r.step).is_some_and(|&t| t > r.stamp) {
            return;
        }
        self.recognition_stamps.insert(r.step, r.stamp);
        let s = self.step(r.step);
        s.posterior = Some(best.posterior);
        s.observed_fraction = Some(r.observed_fraction);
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
                // a second reach of the step (the human asked again) does not move the request
                s.requested_at.get_or_insert(e.stamp);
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

    /// `primitives/decision`: the newest for its step.
    pub fn decision(&mut self, d: &Decision) {
        let s = self.step(d.step);
        s.decision = Some(d.motion.clone());
        s.expected_gain_s = Some(d.expected_gain_s);
    }

    /// `primitives/event`: the refusals, placed offers and given-up reaches per step.
    pub fn executive(&mut self, e: &ExecutiveEvent) {
        let s = self.step(e.step);
        match e.event {
            ExecutiveEventKind::Refused { cause: RefusalCause::NotTaken, .. } => s.refused += 1,
            ExecutiveEventKind::Refused { cause: RefusalCause::GraspAborted, .. } => s.grasps_aborted += 1,
            ExecutiveEventKind::Placed { .. } => s.placed += 1,
            ExecutiveEventKind::GaveUp { .. } => s.given_up += 1,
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

    /// Every command seen, by id (its start the earliest of its revisions the arm did not
    /// reject, [`MotionTimes`]).
    pub fn commands(&self) -> &BTreeMap<u64, RobotCommand> {
        &self.motions.cmds
    }
}

/// One progress line per handover, as `aip cell` and `aip sim` print them.
pub fn progress_line(r: &StepRecord, n: usize) -> String {
    let o = |v: &Option<String>| v.clone().unwrap_or_else(|| "-".into());
    let pre = match (r.pretriggered, r.correct) {
        (false, _) if r.decision.as_deref() == Some("hedge") => "hedged",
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

#[cfg(test)]
mod tests {
    use super::*;
    use aip_msgs::InteractionScore;

    fn prediction(k: u32, next: &str) -> Prediction {
        Prediction {
            stamp: 0.0,
            history_len: k,
            next: Some(next.into()),
            sequence: vec![],
            row: None,
            distance: None,
            confidence: None,
            ..Prediction::default()
        }
    }

    fn event(stamp: f64, event: SimEventKind) -> SimEvent {
        SimEvent { stamp, seq: 0, event }
    }

    fn action(step: u32, ty: &str, predicted: Option<&str>) -> TaskAction {
        TaskAction { stamp: 0.0, step, label: "x".into(), interaction: ty.into(), predicted: predicted.map(String::from) }
    }

    #[test]
    fn a_step_is_put_together_from_the_cell_s_messages() {
        let mut r = RunRecorder::new(Mode::Anticipative);
        // the prediction that counts is the newest about this step's history
        r.prediction(&prediction(0, "FP"));
        r.prediction(&prediction(1, "SC"));
        r.prediction(&prediction(0, "SP"));
        r.event(&event(20.0, SimEventKind::ReachStarted { step: 0, label: "FP".into(), interaction: "plate".into() }));
        let scores = vec![
            InteractionScore {
                name: "plate".into(),
                posterior: 0.8,
                log_likelihood: -1.0,
                duration_s: Some(1.7),
                duration_std_s: Some(0.1),
                phase: Some(0.3),
                onset_s: Some(20.0),
                onset_std_s: Some(0.0),
            },
            InteractionScore {
                name: "screw".into(),
                posterior: 0.2,
                log_likelihood: -2.0,
                duration_s: Some(1.2),
                duration_std_s: Some(0.1),
                phase: Some(0.4),
                onset_s: Some(20.0),
                onset_std_s: Some(0.0),
            },
        ];
        r.recognition(&Recognition {
            stamp: 20.4,
            step: 0,
            observed_fraction: 0.3,
            samples: 30,
            scores,
            phase: Some(0.3),
            onset: Some(20.0),
        });
        // a history sent again to a returning sequencer does not overwrite the recognised type;
        // a correction after a refusal (it names what was predicted) does
        r.action(&action(0, "plate", None));
        r.action(&action(0, "screw", None));
        r.action(&action(0, "screw", Some("FP")));
        // the human asks again: the request stays the first reach's
        r.event(&event(31.0, SimEventKind::AskedAgain { step: 0, label: "FP".into(), waited_s: 11.0 }));
        r.event(&event(33.0, SimEventKind::ReachStarted { step: 0, label: "FP".into(), interaction: "plate".into() }));
        assert_eq!(r.out.steps[&0].requested_at, Some(20.0));
        r.event(&event(38.0, SimEventKind::Delivered { step: 0, label: "FP".into(), wanted: "FP".into(), requested_at: 20.0 }));
        r.handover(&Handover {
            step: 0,
            label: "FP".into(),
            interaction: "plate".into(),
            requested_at: 20.1,
            delivered_at: 38.0,
            wait_s: 17.9,
            pretriggered: true,
            correct: true,
            true_label: None,
        });
        let s = &r.out.steps[&0];
        assert_eq!(s.predicted.as_deref(), Some("SP"));
        assert_eq!((s.posterior, s.observed_fraction), (Some(0.8), Some(0.3)));
        assert_eq!(s.recognised.as_deref(), Some("screw"));
        assert_eq!((s.wanted.as_deref(), s.delivered.as_deref(), s.wait_s), (Some("FP"), Some("FP"), Some(18.0)));
        assert_eq!((s.pretriggered, s.correct, s.report_wait_s, s.report_requested_at), (true, true, Some(17.9), Some(20.1)));
        r.event(&event(500.0, SimEventKind::Finished));
        assert!(r.out.finished);
    }

    #[test]
    fn the_deciding_recognition_is_the_newest_whatever_order_the_topics_arrive_in() {
        let rec = |stamp: f64, fraction: f64, plate: f64| Recognition {
            stamp,
            step: 3,
            observed_fraction: fraction,
            samples: 1,
            scores: ["plate", "screw"]
                .iter()
                .zip([plate, 1.0 - plate])
                .map(|(n, p)| InteractionScore {
                    name: n.to_string(),
                    posterior: p,
                    log_likelihood: p.ln(),
                    duration_s: None,
                    duration_std_s: None,
                    phase: None,
                    onset_s: None,
                    onset_std_s: None,
                })
                .collect(),
            phase: None,
            onset: None,
        };
        let mut r = RunRecorder::new(Mode::Anticipative);
        // the monitor drains task/action before the recognitions queued ahead of it
        r.recognition(&rec(20.01, 0.01, 0.53));
        r.action(&action(3, "plate", Some("FP")));
        r.recognition(&rec(20.30, 0.25, 0.97));
        r.recognition(&rec(20.20, 0.17, 0.80));
        let s = &r.out.steps[&3];
        assert_eq!((s.posterior, s.observed_fraction), (Some(0.97), Some(0.25)));
        assert_eq!(
            progress_line(s, 17).split("recognised ").nth(1).map(|t| t.split_whitespace().take(5).collect::<Vec<_>>().join(" ")),
            Some("plate (p 0.97 at 25".into())
        );
        // a recognition without scores changes nothing
        r.recognition(&Recognition { scores: vec![], ..rec(21.0, 0.5, 0.5) });
        assert_eq!(r.out.steps[&3].posterior, Some(0.97));
    }

    #[test]
    fn table_1_durations_count_a_command_s_first_done_from_its_earliest_start() {
        use aip_msgs::{JointTrajectory, TrajectoryPoint};
        let cmd = |id: u64, purpose: Purpose, grasp: Option<bool>, start: f64| RobotCommand {
            id,
            revision: 0,
            purpose,
            step: 0,
            part: "FP".into(),
            start,
            trajectory: JointTrajectory { joints: vec!["a".into()], points: vec![TrajectoryPoint { t: 0.0, q: vec![0.0], qdot: vec![] }] },
            grasp,
        };
        let done = |id: u64, stamp: f64| RobotStatus { stamp, id, revision: 0, state: CommandState::Done };
        let ty = |_: &str| "plate".to_string();
        let mut r = RunRecorder::new(Mode::Anticipative);
        r.command(&cmd(1, Purpose::PreGrasp, Some(false), 0.0));
        r.status(&done(1, 10.0), ty);
        r.status(&done(1, 10.5), ty); // the arm re-announces: not counted again
        r.command(&cmd(2, Purpose::Handover, Some(true), 20.0));
        r.status(&done(2, 23.4), ty);
        r.command(&cmd(3, Purpose::Handover, Some(false), 30.0));
        r.command(&RobotCommand { revision: 1, ..cmd(3, Purpose::Handover, Some(false), 31.0) }); // a revision
        r.status(&done(3, 37.0), ty);
        assert_eq!(r.out.pregrasp, vec![("plate".to_string(), 10.0)]);
        assert_eq!(r.out.handover, vec![("plate".to_string(), 17.0)], "grasp start to the part taken");
        assert_eq!(r.commands()[&3].start, 30.0, "the earliest start of its revisions");
        assert_eq!(r.ends[&1], 10.0);
        // a pre-grasp refused (it came 1.6 s late) and sent again starting at 43.0: the arm
        // moved from 43.0, and that is the motion's 10 s (the wait counts the delay, not this)
        r.command(&cmd(4, Purpose::PreGrasp, Some(false), 40.0));
        let rejected = CommandState::Rejected { reason: "starts 0.062 rad away".into() };
        r.status(&RobotStatus { stamp: 41.6, id: 4, revision: 0, state: rejected.clone() }, ty);
        assert_eq!(r.commands()[&4].start, 40.0, "while every revision was refused, the earliest");
        r.command(&RobotCommand { revision: 1, ..cmd(4, Purpose::PreGrasp, Some(false), 43.0) });
        r.status(&RobotStatus { stamp: 43.0, id: 4, revision: 1, state: CommandState::Accepted }, ty);
        r.status(&RobotStatus { stamp: 53.0, id: 4, revision: 1, state: CommandState::Done }, ty);
        assert_eq!(r.out.pregrasp[1], ("plate".to_string(), 10.0), "from the start of the revision that ran");
        // a handover revision refused (the arm keeps the previous one): the start stays
        r.command(&cmd(5, Purpose::Handover, Some(false), 60.0));
        r.command(&RobotCommand { revision: 1, ..cmd(5, Purpose::Handover, Some(false), 61.0) });
        r.status(&RobotStatus { stamp: 61.0, id: 5, revision: 1, state: rejected }, ty);
        assert_eq!(r.commands()[&5].start, 60.0);
        // a pre-grasp from the hedging posture is not Table 1's pre-grasp (from rest)
        r.command(&cmd(6, Purpose::Hedge, None, 70.0));
        r.status(&done(6, 81.9), ty);
        r.command(&cmd(7, Purpose::PreGrasp, Some(false), 85.0));
        r.command(&RobotCommand { revision: 1, ..cmd(7, Purpose::PreGrasp, Some(false), 85.0) }); // a revision
        r.status(&done(7, 85.74), ty);
        assert_eq!(r.out.pregrasp.len(), 2, "{:?}", r.out.pregrasp);
        assert_eq!(r.out.pregrasp_from_hedge.len(), 1);
        assert!((r.out.pregrasp_from_hedge[0].1 - 0.74).abs() < 1e-9);
        // and one sent after anything else is
        r.command(&cmd(8, Purpose::Home, None, 90.0));
        r.command(&cmd(9, Purpose::PreGrasp, Some(false), 95.0));
        r.status(&done(9, 105.0), ty);
        assert_eq!(r.out.pregrasp.len(), 3);
    }
}
