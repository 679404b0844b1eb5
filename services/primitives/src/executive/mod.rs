//! The anticipative executive of the paper (Figure 2), per handover step:
//!
//! 1. take the prediction `S*[K+1]` (eq. 1, from the sequencer);
//! 2. pre-trigger: move to the pre-grasp of the predicted part while the human is busy;
//! 3. watch the wrist: detect the reach, recognise the interaction type with eq. (4)-(6) as
//!    samples arrive ([`recognition`]);
//! 4. match: grasp, then hand over on the robot trajectory of the Interaction ProMP conditioned
//!    on the observed wrist (eq. 7, [`offer`]);
//! 5. mismatch: back off on the contingency trajectory, pre-grasp the recognised part, hand it
//!    over; the confirmed action goes to the sequencer, which recomputes `S*` (eq. 1 again);
//! 6. report the handover with the human's waiting time.
//!
//! In `reactive` mode (or while no prediction is available) step 2 is skipped: the robot moves
//! only once recognition has told what the human wants, the paper's semi-autonomous baseline.
//!
//! The executive is a pure state machine: wrist samples, predictions and command statuses in,
//! commands, confirmed actions, recognitions and handover reports out. This module coordinates
//! the robot's motions through the phases of a step ([`step`]); `crate::node` adds what the cell
//! needs around it, and the zenoh service and the in-process runner drive that node.

pub mod offer;
pub mod recognition;
pub mod step;

use std::sync::Arc;

use aip_cell::CellLayout;
use aip_cell::motions::{HANDOVER_SPLIT, MOTION_RATE, Move, Timings, back_off, grasp_posture, motion};
use aip_core::LookupTable;
use aip_core::model::Model;
use aip_core::pretrigger::{self, Motion};
use aip_msgs::{
    CommandState, Handover, InteractionScore, JointTrajectory, Prediction, Purpose, Recognition, RobotCommand, RobotStatus, TaskAction,
    TrajectoryPoint, WristSample,
};
use nalgebra::Vector3;

use crate::onset::ReachDetector;
use recognition::{Recognizer, should_decide};
use step::{Offer, Part, Phase, Step};

/// Wrist samples kept (the newest), for the reach's backlog at its onset and for the hand's
/// position at the handover.
pub const WRIST_BUFFER: usize = 400;

/// A reach onset this soon after a handover is the human's hand going back with the part, not
/// the next request (s).
pub const RETURN_GRACE: f64 = 0.5;

/// A rejected or lost command is sent again at most this many times.
pub const MAX_RESENDS: u32 = 3;

/// A motion sent again starts at most this long (cell s) after it is sent, however late the
/// arm has been judging commands (the arm refuses a start more than 10 s from its clock).
pub const MAX_LEAD: f64 = 5.0;

/// How fast an observed lateness is forgotten: each new observation keeps this share of the
/// previous estimate when it is larger.
pub const LATENESS_DECAY: f64 = 0.8;

/// How late the arm judges new motions: the cell time between planning a motion and the arm's
/// verdict on it (planning, the network, the arm's own loop). New motions start when they are
/// planned (on a quiet cell the arm judges them a few milliseconds later, well within its
/// tolerance); one the arm rejected, already too far into it on a loaded cell (a debug build
/// at 10x real time, a busy network: seconds of cell time), is sent again to start twice the
/// lateness later, so the arm finds it not yet started and at its first point, where it holds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Lateness {
    estimate: f64,
}

impl Lateness {
    /// A verdict came `late` cell s after the motion was planned (ignored unless finite and
    /// non-negative: the arm's clock and the executive's are the same cell clock).
    pub fn observe(&mut self, late: f64) {
        if late.is_finite() && late >= 0.0 {
            self.estimate = late.max(self.estimate * LATENESS_DECAY);
        }
    }

    /// The current estimate (cell s).
    pub fn estimate(&self) -> f64 {
        self.estimate
    }

    /// How long after it is sent again a rejected motion starts: twice the estimate, at most
    /// [`MAX_LEAD`].
    pub fn lead(&self) -> f64 {
        (2.0 * self.estimate).min(MAX_LEAD)
    }
}

/// The newest motion sent: the command, when it was planned, whether the arm's verdict on this
/// version came, and how often it was sent again.
#[derive(Debug, Clone)]
struct Sent {
    cmd: RobotCommand,
    planned_at: f64,
    judged: bool,
    tries: u32,
}

impl Sent {
    /// The same motion as `revision`, planned `now` and starting `lead` later: the arm holds
    /// where it is after a rejection or while a command is lost, so the motion still starts
    /// there.
    fn again(&mut self, now: f64, lead: f64, revision: u32) -> RobotCommand {
        self.tries += 1;
        self.cmd.revision = revision;
        self.cmd.start = now + lead;
        self.planned_at = now;
        self.judged = false;
        self.cmd.clone()
    }
}

/// A revision of the handover is only worth sending while at least this many trajectory
/// points of the approach are left.
pub const MIN_POINTS_LEFT: f64 = 2.0;

/// Anticipation on or off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Pre-trigger the predicted part (the paper's method).
    Anticipative,
    /// Wait for recognition (the semi-autonomous baseline).
    Reactive,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "anticipative" => Ok(Mode::Anticipative),
            "reactive" => Ok(Mode::Reactive),
            _ => Err(format!("unknown mode {s:?}: use anticipative or reactive")),
        }
    }
}

/// When to pre-trigger while the human works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pretrigger {
    /// Pre-grasp the predicted part on every prediction (the paper, Figure 2).
    Always,
    /// Take the motion of the least expected wait: pre-grasp a type, move to the hedging
    /// posture between the stations, or stay at rest (`aip_core::pretrigger`), over the
    /// forecast's type probabilities (one-hot on eq. (1)'s prediction), the cell's motion
    /// times, recognition's observed delay and the human's observed work times.
    Expected,
}

impl std::str::FromStr for Pretrigger {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "always" => Ok(Pretrigger::Always),
            "expected" => Ok(Pretrigger::Expected),
            _ => Err(format!("unknown pre-trigger rule {s:?}: use always or expected")),
        }
    }
}

impl Pretrigger {
    /// Its name on the command line and in `primitives/decision`.
    pub fn name(self) -> &'static str {
        match self {
            Pretrigger::Always => "always",
            Pretrigger::Expected => "expected",
        }
    }
}

/// The pre-trigger rule weighs the human's remaining work over this many of the newest
/// observed work times (from a handover to the next reach onset), and recognition's delay over
/// this many of its newest decisions.
pub const WORK_MEMORY: usize = 20;

/// The shortest motion sent (s): two trajectory points.
pub const MIN_MOTION_S: f64 = 2.0 / MOTION_RATE;

/// Parameters of the executive.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecConfig {
    /// Anticipation on or off.
    pub mode: Mode,
    /// Posterior at which recognition decides (eq. 6).
    pub confidence: f64,
    /// Fewest wrist samples before deciding.
    pub min_samples: usize,
    /// Decide with the arg-max at the latest when this fraction of the longest interaction's
    /// mean duration has been observed.
    pub max_fraction: f64,
    /// Points per second of the conditioned handover trajectory.
    pub trajectory_rate: f64,
    /// Floor of the observation noise variance used by recognition and coordination (m²):
    /// each interaction uses the larger of this and its model's `obs_noise` (cross-validated
    /// over the demonstrations by `aip train`). 0 = the model's.
    pub observation_noise: f64,
    /// Fewest observed fraction (of the leading interaction's mean duration) before deciding.
    pub min_fraction: f64,
    /// The movement's duration is not known online: recognition and coordination estimate it
    /// (`aip_core::phase`) over this many candidate durations per interaction, covering its
    /// demonstrated durations and a human 0.7-1.4x its mean speed, each at every candidate
    /// onset (`onset_candidates`).
    pub phase_candidates: usize,
    /// The reach's start is dated by the detector ([`ReachDetector`]) from the first samples
    /// that leave rest, some tens of milliseconds off: recognition and coordination take it as
    /// latent too, over this many candidate onsets (by the candidate durations) spread evenly
    /// over `onset_centre ± onset_window` seconds after the dated start. 1: the dated start.
    pub onset_candidates: usize,
    /// See `onset_candidates` (s).
    pub onset_window: f64,
    /// See `onset_candidates` (s).
    pub onset_centre: f64,
    /// An offered part not taken within this many seconds after the approach ended was the
    /// wrong one (recognition erred): back off with it and bring the next most likely type.
    pub offer_timeout: f64,
    /// While the robot approaches the human's hand, the handover trajectory is conditioned
    /// again on every wrist sample so far at its estimated phase (eq. 7) and sent as a new
    /// revision of the same command at most this often (cell seconds); 0 = on every wrist
    /// sample; infinite = never.
    pub revision_period: f64,
    /// A revision is sent only when it moves some point of the rest of the trajectory at
    /// least this far (rad) from the one the arm follows; 0 = every revision. Once the human's
    /// hand has settled, eq. (7) keeps giving the same trajectory (to ~1e-5 rad): sending it
    /// ten times a second is load on the arm, the network and the recording, not control.
    pub revision_tolerance: f64,
    /// When to pre-trigger: always (the paper) or when the expected wait says it pays.
    pub pretrigger: Pretrigger,
    /// An offer on a primitive whose approach has ended with the grasp frame farther than this
    /// (m) from where the resting hand takes the part (the latest wrist position plus the
    /// type's handover offset) is placed at the hand at once, the same part (item 8 of
    /// docs/executive.md), instead of waiting out `offer_timeout` where the human cannot take
    /// it. Infinite: never.
    pub place_distance: f64,
    /// The handover trajectory ends on IK of the handover point that eq. (7)'s posterior
    /// predicts (the human's wrist at phase 1 plus the type's offset), from eq. (7)'s own end
    /// posture, blended in over the motion (`aip_core::ipromp::retarget_end`; item 6 of
    /// docs/executive.md): the grasp frame arrives where the published handover point says.
    /// Off: eq. (7)'s posture, an affine map of the observations (off by 0.5-1 cm late in the
    /// reach on the shipped data, more over a wider range).
    pub handover_ik: bool,
    /// Eq. (4)'s prior `p(n)` over the interactions: the sequence forecast's probability of
    /// each interaction's type for the step being served (the newest prediction's `types`, when
    /// it is about the confirmed history), mixed with the uniform prior by this weight
    /// (`aip_core::stats::task_log_prior`), so that the movement can still overrule a forecast
    /// that gave its interaction nothing. The recognition of a reach's first tenth, where the
    /// wrist has barely moved, is then mostly the task's (docs/executive.md item 4). `None`, or a
    /// prediction without a distribution (eq. (1)'s), is the paper's uniform prior.
    pub task_prior_floor: Option<f64>,
}

/// [`ExecConfig::task_prior_floor`]'s default.
pub const TASK_PRIOR_FLOOR: f64 = 0.05;

impl ExecConfig {
    /// The candidate onsets `(centre, half-width, count)`, as [`Recognizer::new`] takes them.
    pub fn onsets(&self) -> (f64, f64, usize) {
        (self.onset_centre, self.onset_window, self.onset_candidates)
    }
}

impl Default for ExecConfig {
    fn default() -> Self {
        ExecConfig {
            mode: Mode::Anticipative,
            confidence: 0.9,
            min_samples: 5,
            max_fraction: 0.7,
            trajectory_rate: 20.0,
            observation_noise: 1e-4,
            min_fraction: 0.25,
            phase_candidates: aip_core::phase::DEFAULT_CANDIDATES,
            onset_centre: 0.0,
            onset_window: 0.0,
            onset_candidates: 1,
            offer_timeout: 4.0,
            revision_period: 0.05,
            revision_tolerance: 1e-3,
            pretrigger: Pretrigger::Always,
            place_distance: PLACE_DISTANCE,
            handover_ik: true,
            task_prior_floor: Some(TASK_PRIOR_FLOOR),
        }
    }
}

/// [`ExecConfig::place_distance`]'s default (m). In the simulated cell the shipped primitives'
/// offers end 0.5-1.4 cm from the resting hand's handover point (`aip sim`, users 0, 7, 19);
/// with the primitives trained under each other's names, the offers on the wrong type's
/// primitive end 6-14 cm from it, 12-18 cm from the wrist, where the simulated human (12 cm)
/// does not take them (docs/executive.md item 8).
pub const PLACE_DISTANCE: f64 = 0.08;

/// The hand counts as at rest when its wrist samples of the latest [`REST_WINDOW_S`] seconds
/// stay within this distance of their mean (m).
const REST_SPREAD_M: f64 = 0.015;

/// See [`REST_SPREAD_M`] (s).
const REST_WINDOW_S: f64 = 0.2;

/// What the executive asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A robot command.
    Command(RobotCommand),
    /// A confirmed human action (for the sequencer).
    Action(TaskAction),
    /// Recognition as samples arrive.
    Recognition(Recognition),
    /// A finished handover.
    Handover(Handover),
    /// Where eq. (7) expects the handover, each time the handover is (re-)conditioned.
    HandoverPoint(aip_msgs::HandoverPoint),
    /// What the robot does while the human works, and the expected waits it weighed.
    Decision(aip_msgs::Decision),
    /// What the executive concluded: an offer refused, an offer placed at the observed hand
    /// (the fallback), a reach given up (`primitives/event`).
    Event(aip_msgs::ExecutiveEvent),
    /// Ask the sequencer for the prediction after this confirmed history (`sequence/predict`;
    /// the reply goes back in as a prediction). Only the [`crate::node::ExecutiveNode`] asks.
    AskPrediction(Vec<String>),
}

impl Output {
    /// `primitives/event`: what the executive concluded at `stamp` about `step`.
    fn event(stamp: f64, step: u32, event: aip_msgs::ExecutiveEventKind) -> Self {
        Output::Event(aip_msgs::ExecutiveEvent { stamp, step, event })
    }
}

/// The executive.
pub struct Executive {
    cfg: ExecConfig,
    layout: CellLayout,
    /// Motion durations: the toolbox's per type.
    timings: Timings,
    model: Model,
    table: LookupTable,
    history: Vec<String>,
    prediction: Option<String>,
    /// `P(label | history)` of the newest prediction (empty from eq. 1), and the history length
    /// it is about.
    label_probs: (u32, Vec<aip_msgs::Probability>),
    phase: Phase,
    next_id: u64,
    detector: ReachDetector,
    /// The newest wrist samples (at most [`WRIST_BUFFER`]).
    buffer: Vec<(f64, Vector3<f64>)>,
    recog: Option<Recognizer>,
    /// The step being served.
    current: Option<Step>,
    /// The arm's joints now, as its joint states say.
    q: Vec<f64>,
    /// The motion the arm follows (the newest version it accepted; it holds at its end when
    /// done): where the arm will be, even before the joint states of the last moments come.
    following: Option<Arc<RobotCommand>>,
    /// The offer (command id) found out of the resting hand's reach whose part could not be
    /// placed at the hand (no inverse kinematics there): not tried again on every sample.
    unplaceable: Option<u64>,
    /// The newest motion commanded.
    active: Option<Sent>,
    /// How late the arm's verdicts come.
    lateness: Lateness,
    /// The handover point of the newest conditioning, not yet output.
    point: Option<aip_msgs::HandoverPoint>,
    /// The interaction types, in the toolbox's order (the pre-trigger rule's indices).
    types: Vec<String>,
    /// `P(type | history)` of the newest prediction (empty from eq. 1), and the history
    /// length it is about.
    type_probs: (u32, Vec<aip_msgs::Probability>),
    /// The hedging posture, if the cell has one.
    hedge: Option<Hedge>,
    /// When the human started the current work (the last handover; the first prediction for
    /// the first step).
    work_since: Option<f64>,
    /// The newest observed work times (s), at most [`WORK_MEMORY`].
    work_times: Vec<f64>,
    /// The newest observed delays from a reach onset to recognition's decision (s).
    decide_delays: Vec<f64>,
    /// When the last part was handed over.
    delivered_at: Option<f64>,
    /// A reach onset seen while the robot went home after a handover: the next request, served
    /// once the robot is home.
    deferred: Option<f64>,
}

/// The hedging posture and the motion times around it.
#[derive(Debug, Clone)]
struct Hedge {
    q: Vec<f64>,
    /// Rest → hedge (s).
    reach: f64,
    /// Hedge → pre-grasp, per type in `Executive::types` order (s).
    to_pregrasp: Vec<f64>,
}

/// What the pre-trigger rule weighed: the expected waits, the type probabilities and the
/// remaining-work samples they are over.
struct Weighed {
    choice: pretrigger::Choice,
    p: Vec<f64>,
    remaining: Vec<f64>,
}

fn push_newest(v: &mut Vec<f64>, x: f64) {
    v.push(x);
    if v.len() > WORK_MEMORY {
        v.remove(0);
    }
}

impl Executive {
    /// An executive for a cell, trained primitives and the lookup table (for the part of a
    /// recognised type after a mismatch: the nearest row whose next label has that type).
    pub fn new(cfg: ExecConfig, layout: CellLayout, model: Model, table: LookupTable) -> Result<Self, String> {
        for ty in layout.toolbox.interactions.values() {
            if model.get(ty).is_none() {
                return Err(format!(
                    "the model has no interaction {ty:?} (it has {:?})",
                    model.interactions.iter().map(|p| &p.name).collect::<Vec<_>>()
                ));
            }
        }
        let arm = layout.arm_joints();
        for p in &model.interactions {
            if p.robot_dofs != arm {
                return Err(format!("interaction {:?} predicts {:?}, the arm's joints are {:?}", p.name, p.robot_dofs, arm));
            }
        }
        let timings = Timings::from_toolbox(&layout.toolbox);
        let q = layout.home().to_vec();
        let types: Vec<String> = timings.pregrasp.keys().cloned().collect();
        let hedge = layout.hedge().and_then(|q| {
            let to_pregrasp = types
                .iter()
                .map(|ty| layout.pregrasp(ty).and_then(|pg| timings.scaled(&layout, ty, &pg, &q, &pg)).map(|d| d.max(MIN_MOTION_S)))
                .collect::<Result<Vec<f64>, String>>()?;
            Ok(Hedge { reach: timings.to_hedge(&layout, &q)?.max(MIN_MOTION_S), q, to_pregrasp })
        });
        let hedge = match hedge {
            Ok(h) => Some(h),
            Err(e) => {
                tracing::info!(reason = %e, "no hedging posture in this cell");
                None
            }
        };
        Ok(Executive {
            cfg,
            timings,
            layout,
            model,
            table,
            history: vec![],
            prediction: None,
            label_probs: (0, vec![]),
            phase: Phase::Rest,
            next_id: 1,
            detector: ReachDetector::default(),
            buffer: vec![],
            recog: None,
            current: None,
            q,
            following: None,
            unplaceable: None,
            active: None,
            lateness: Lateness::default(),
            point: None,
            types,
            type_probs: (0, vec![]),
            hedge,
            work_since: None,
            work_times: vec![],
            decide_delays: vec![],
            delivered_at: None,
            deferred: None,
        })
    }

    /// A new prediction from the sequencer. Pre-triggers when the robot is free.
    pub fn on_prediction(&mut self, p: &Prediction, now: f64) -> Vec<Output> {
        let out = self.prediction_impl(p, now);
        self.track(out)
    }

    /// A wrist marker sample.
    pub fn on_wrist(&mut self, w: &WristSample) -> Vec<Output> {
        let out = self.wrist_impl(w);
        self.track(out)
    }

    /// A command's status.
    pub fn on_status(&mut self, s: &RobotStatus) -> Vec<Output> {
        let out = self.status_impl(s);
        self.track(out)
    }

    /// A joint state: the arm's current positions (arm joints, base first).
    pub fn on_joints(&mut self, q_arm: &[f64]) {
        self.q = q_arm.to_vec();
    }

    /// The id of the newest motion commanded.
    pub fn newest_command(&self) -> Option<u64> {
        self.active.as_ref().map(|a| a.cmd.id)
    }

    /// How late the arm's verdicts on new motions have been coming.
    pub fn lateness(&self) -> Lateness {
        self.lateness
    }

    /// The newest command again, re-stamped to start [`Lateness::lead`] after `now`, with the next revision, for a caller
    /// that found it lost on the way (the arm keeps reporting on an older one: a router
    /// restart, a cut link). At most [`MAX_RESENDS`] times per command, like a rejected one.
    pub fn resend_newest(&mut self, now: f64) -> Option<RobotCommand> {
        let lead = self.lateness.lead();
        let a = self.active.as_mut()?;
        if a.tries >= MAX_RESENDS {
            return None;
        }
        tracing::warn!(id = a.cmd.id, revision = a.cmd.revision, "no word of the newest command from the arm: sending it again");
        Some(a.again(now, lead, a.cmd.revision + 1))
    }

    /// Remembers the newest command of each new motion (a rejected one is re-stamped and sent
    /// again, see `status_impl`).
    fn track(&mut self, mut out: Vec<Output>) -> Vec<Output> {
        if let Some(p) = self.point.take() {
            out.push(Output::HandoverPoint(p));
        }
        for o in &out {
            if let Output::Command(c) = o
                && self.active.as_ref().is_none_or(|a| a.cmd.id != c.id)
            {
                self.active = Some(Sent { cmd: c.clone(), planned_at: c.start, judged: false, tries: 0 });
            }
        }
        out
    }

    /// Its parameters.
    pub fn config(&self) -> &ExecConfig {
        &self.cfg
    }

    /// The cell it serves.
    pub fn layout(&self) -> &CellLayout {
        &self.layout
    }

    /// The confirmed history.
    pub fn history(&self) -> &[String] {
        &self.history
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.cfg.mode
    }

    /// Switches anticipation on or off (e.g. when the sequencer goes away or comes back).
    pub fn set_mode(&mut self, mode: Mode) {
        self.cfg.mode = mode;
    }

    /// The prediction is no longer valid (the sequencer went away).
    pub fn forget_prediction(&mut self) {
        self.prediction = None;
    }

    fn part(&self, label: &str) -> Option<Part> {
        self.layout.toolbox.interaction_of(label).map(|ty| Part { label: label.to_string(), ty: ty.to_string() })
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// The step being served (the one after the confirmed history until it is confirmed).
    fn step(&self) -> u32 {
        self.current.as_ref().map(|c| c.step).unwrap_or(self.history.len() as u32)
    }

    /// What a command of this step is for, starting `now`.
    fn what<'a>(&self, id: u64, purpose: Purpose, part: &'a str, now: f64, grasp: Option<bool>) -> Move<'a> {
        Move { id, purpose, step: self.step(), part, start: now, grasp }
    }

    /// A motion of the arm from where it will be when the motion starts to `to`.
    fn go(&self, m: Move, to: &[f64], duration: f64) -> RobotCommand {
        tracing::debug!(id = m.id, purpose = ?m.purpose, step = m.step, part = m.part, start = m.start, duration, "motion");
        motion(&self.layout, m, &self.position_at(m.start), to, duration)
    }

    /// Where the arm will be at cell time `t`: on the motion it follows or is about to (a
    /// pre-empted motion hands over where it will be, a finished one where it ended) or, when
    /// it follows none, where its joint states say it is.
    fn position_at(&self, t: f64) -> Vec<f64> {
        // a motion sent and not judged yet: the arm will most likely follow it
        let on = match &self.active {
            Some(a) if !a.judged => Some(&a.cmd),
            _ => self.following.as_deref(),
        };
        match on {
            Some(f) if f.trajectory.joints.len() == self.q.len() => {
                let idx: Vec<usize> = (0..self.q.len()).collect();
                let mut q = self.q.clone();
                aip_cell::trajectory::sample(&f.trajectory, &idx, t - f.start, &mut q);
                q
            }
            _ => self.q.clone(),
        }
    }

    /// See [`Executive::on_prediction`].
    fn prediction_impl(&mut self, p: &Prediction, now: f64) -> Vec<Output> {
        if p.history_len as usize != self.history.len() {
            return vec![]; // about another history (stale or ahead): ignore
        }
        self.prediction = p.next.clone();
        self.label_probs = (p.history_len, p.labels.clone());
        self.type_probs = (p.history_len, p.types.clone());
        self.maybe_pretrigger(now)
    }

    /// The human's work times observed so far, for the pre-trigger rule.
    pub fn work_times(&self) -> &[f64] {
        &self.work_times
    }

    /// How long recognition is expected to take from a reach onset to its decision: the mean
    /// of the newest observed delays; before any, the least observed fraction it may decide at
    /// of the interactions' mean duration.
    fn decide_delay(&self) -> f64 {
        if self.decide_delays.is_empty() {
            let n = self.model.interactions.len().max(1) as f64;
            return self.cfg.min_fraction * self.model.interactions.iter().map(|m| m.duration.mean).sum::<f64>() / n;
        }
        self.decide_delays.iter().sum::<f64>() / self.decide_delays.len() as f64
    }

    /// The expected wait of every motion the robot can make now ([`pretrigger::choose`]), with
    /// the type probabilities it used and the remaining-work samples.
    fn weigh(&self, predicted: &Part, worked: f64) -> Result<Weighed, String> {
        let p: Vec<f64> = self
            .forecast_types(self.types.iter().map(String::as_str))
            .unwrap_or_else(|| self.types.iter().map(|ty| if *ty == predicted.ty { 1.0 } else { 0.0 }).collect());
        let types = self
            .types
            .iter()
            .enumerate()
            .map(|(i, ty)| {
                Ok(pretrigger::TypeTimes {
                    pregrasp: self.timings.pregrasp_of(ty)?,
                    handover: self.timings.handover_of(ty)?,
                    from_hedge: self.hedge.as_ref().map(|h| h.to_pregrasp[i]).unwrap_or(0.0),
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let times = pretrigger::Times {
            types,
            back_off: self.timings.back_off,
            hedge: self.hedge.as_ref().map(|h| h.reach),
            decide: self.decide_delay(),
        };
        let remaining: Vec<f64> = if self.work_times.is_empty() {
            vec![]
        } else {
            let left: Vec<f64> = self.work_times.iter().filter(|w| **w > worked).map(|w| w - worked).collect();
            // every human observed so far would have asked by now: the request is imminent
            if left.is_empty() { vec![0.0] } else { left }
        };
        let choice = pretrigger::choose(&times, &p, &remaining).map_err(|e| e.to_string())?;
        Ok(Weighed { choice, p, remaining })
    }

    fn decision_message(&self, now: f64, w: &Weighed, worked: f64, taken: Motion, part: Option<&Part>) -> aip_msgs::Decision {
        let name = |m: Motion| match m {
            Motion::Rest => ("rest".to_string(), None),
            Motion::Hedge => ("hedge".to_string(), None),
            Motion::PreGrasp(i) => ("pregrasp".to_string(), Some(self.types[i].clone())),
        };
        let (motion, interaction) = name(taken);
        let Weighed { choice, p, remaining } = w;
        let wait_of = |m: Motion| choice.wait_of(m).unwrap_or(f64::NAN);
        aip_msgs::Decision {
            stamp: now,
            step: self.history.len() as u32,
            rule: self.cfg.pretrigger.name().to_string(),
            motion,
            interaction,
            part: part.map(|p| p.label.clone()),
            types: self.types.iter().zip(p).map(|(ty, p)| aip_msgs::Probability { name: ty.clone(), p: *p }).collect(),
            worked_s: worked,
            remaining_s: (!remaining.is_empty()).then(|| remaining.iter().sum::<f64>() / remaining.len() as f64),
            work_samples: self.work_times.len() as u32,
            decide_s: self.decide_delay(),
            options: choice
                .options
                .iter()
                .map(|o| {
                    let (motion, interaction) = name(o.motion);
                    aip_msgs::DecisionOption { motion, interaction, expected_wait_s: o.expected_wait }
                })
                .collect(),
            expected_gain_s: wait_of(taken) - wait_of(Motion::Rest),
        }
    }

    /// At rest with a prediction, while the human works: pre-grasp the predicted part (rule
    /// `always`), or the motion of the least expected wait (rule `expected`); either way the
    /// decision goes out with the expected waits of every motion.
    fn maybe_pretrigger(&mut self, now: f64) -> Vec<Output> {
        if self.cfg.mode != Mode::Anticipative || self.phase != Phase::Rest || self.recog.is_some() {
            return vec![];
        }
        let Some(predicted) = self.prediction.as_deref().and_then(|l| self.part(l)) else { return vec![] };
        let worked = (now - *self.work_since.get_or_insert(now)).max(0.0);
        let weighed = self.weigh(&predicted, worked);
        if let Err(e) = &weighed {
            tracing::warn!(error = %e, "cannot weigh the pre-trigger: pre-grasping the prediction");
        }
        let predicted_motion = Motion::PreGrasp(self.types.iter().position(|t| *t == predicted.ty).unwrap_or(0));
        let motion = match (&weighed, self.cfg.pretrigger) {
            (Ok(w), Pretrigger::Expected) => w.choice.motion(),
            _ => predicted_motion,
        };
        let part = match motion {
            Motion::PreGrasp(_) if motion == predicted_motion => Some(predicted),
            Motion::PreGrasp(i) => Some(Part { label: self.label_for(&self.types[i]), ty: self.types[i].clone() }),
            _ => None,
        };
        let mut out = vec![];
        if let Ok(w) = &weighed {
            out.push(Output::Decision(self.decision_message(now, w, worked, motion, part.as_ref())));
        }
        let step = self.history.len() as u32;
        match (motion, part) {
            (Motion::PreGrasp(_), Some(part)) => match self.pregrasp(&part, now) {
                Ok(o) => {
                    out.extend(o);
                    self.current.get_or_insert_with(|| Step::new(step)).pretriggered = Some(part.label);
                }
                Err(e) => tracing::warn!(part = %part.label, error = %e, "no pre-trigger"),
            },
            (Motion::Hedge, _) => {
                if let Some(h) = self.hedge.clone() {
                    let id = self.id();
                    out.push(Output::Command(self.go(self.what(id, Purpose::Hedge, "", now, Some(false)), &h.q, h.reach)));
                    self.phase = Phase::Hedge { id };
                    self.current.get_or_insert_with(|| Step::new(step));
                }
            }
            _ => {}
        }
        out
    }

    /// To the pre-grasp of a part: from rest in the toolbox's time; from the hedge (or on the
    /// way to it) at the same peak joint speed ([`Timings::scaled`]).
    fn pregrasp(&mut self, part: &Part, now: f64) -> Result<Vec<Output>, String> {
        let target = self.layout.pregrasp(&part.ty)?;
        let d = match self.phase {
            Phase::Hedge { .. } | Phase::AtHedge => {
                self.timings.scaled(&self.layout, &part.ty, &target, &self.position_at(now), &target)?.max(MIN_MOTION_S)
            }
            _ => self.timings.pregrasp_of(&part.ty)?,
        };
        let id = self.id();
        let c = self.go(self.what(id, Purpose::PreGrasp, &part.label, now, Some(false)), &target, d);
        self.phase = Phase::PreGrasp { id, part: part.clone() };
        Ok(vec![Output::Command(c)])
    }

    fn grasp(&mut self, part: &Part, now: f64) -> Vec<Output> {
        let from = self.position_at(now);
        let (target, d) = match (grasp_posture(&self.layout, &part.ty, &from), self.timings.handover_of(&part.ty)) {
            (Ok(t), Ok(d)) => (t, d),
            (Err(e), _) | (_, Err(e)) => {
                tracing::warn!(part = %part.label, error = %e, "no grasp");
                return vec![];
            }
        };
        let id = self.id();
        let c = self.go(self.what(id, Purpose::Handover, &part.label, now, Some(true)), &target, d * HANDOVER_SPLIT[0]);
        self.phase = Phase::Grasp { id, part: part.clone() };
        vec![Output::Command(c)]
    }

    /// Back off to rest (the contingency), with `label` in the hand or not.
    fn back_off(&mut self, label: &str, now: f64) -> Output {
        let id = self.id();
        let c = back_off(&self.layout, id, self.step(), label, now, &self.position_at(now), &self.timings);
        self.phase = Phase::BackOff { id };
        Output::Command(c)
    }

    /// The label to bring for a recognised type: the most probable label of that type in the
    /// newest forecast, or else the nearest row of the table (eq. 1) whose next label has the
    /// type, or the toolbox's first label of the type.
    fn label_for(&self, ty: &str) -> String {
        let tb = &self.layout.toolbox;
        let (k, probs) = &self.label_probs;
        let forecast = probs
            .iter()
            .filter(|_| *k as usize == self.history.len())
            .filter(|p| p.p > 0.0 && tb.interaction_of(&p.name) == Some(ty))
            .fold(None::<&aip_msgs::Probability>, |b, p| if b.is_some_and(|b| b.p >= p.p) { b } else { Some(p) });
        if let Some(p) = forecast {
            return p.name.clone();
        }
        match self.table.predict_where(&self.history, |l| tb.interaction_of(l) == Some(ty)) {
            Ok(aip_core::Prediction { next: Some(next), .. }) => next,
            _ => tb.labels().into_iter().find(|l| tb.interaction_of(l) == Some(ty)).unwrap_or_default(),
        }
    }

    /// See [`Executive::on_wrist`].
    fn wrist_impl(&mut self, w: &WristSample) -> Vec<Output> {
        let mut out = vec![];
        if let Phase::Offer(o) = &self.phase
            && w.stamp > o.until
        {
            out = self.refused(w.stamp);
        }
        out.extend(self.watch(w));
        if out.is_empty() {
            out = self.place_if_out_of_reach(w.stamp);
        }
        if let Some(c) = self.revise_offer(w.stamp) {
            out.push(Output::Command(c));
        }
        out
    }

    /// An offer on a primitive whose approach has ended farther than
    /// [`ExecConfig::place_distance`] from a resting hand: the same part is placed at the hand
    /// now ([`Executive::place_offer`]), since the place is wrong whatever the type. Nothing
    /// while the approach runs, the hand moves, or the hand cannot be reached (the offer then
    /// runs out and is refused as before).
    fn place_if_out_of_reach(&mut self, now: f64) -> Vec<Output> {
        let Phase::Offer(o) = &self.phase else { return vec![] };
        if o.placed
            || !self.cfg.place_distance.is_finite()
            || self.unplaceable == Some(o.id)
            || self.following.as_ref().is_none_or(|f| f.id != o.id)
        {
            return vec![];
        }
        let dof = self.layout.dof();
        let Some(end) = o.cmd.trajectory.points.last().filter(|p| p.q.len() >= dof) else { return vec![] };
        if now < o.cmd.start + end.t {
            return vec![];
        }
        let Some(hand) = offer::resting_hand(&self.buffer, now, REST_WINDOW_S, REST_SPREAD_M) else { return vec![] };
        let Ok(off) = self.layout.handover_offset(&o.part.ty) else { return vec![] };
        let g = self.layout.arm.forward(&end.q[..dof]).translation.vector;
        let distance = (g - (hand + off)).norm();
        if distance <= self.cfg.place_distance {
            tracing::trace!(now, distance, wrist_distance = (g - hand).norm(), "the offer ended within reach of the resting hand");
            return vec![];
        }
        let (id, part) = (o.id, o.part.clone());
        tracing::warn!(now, part = %part.label, distance, "the offer ended out of the resting hand's reach: placing it at the hand");
        let out = self.place_offer(part, now);
        if out.is_empty() {
            self.unplaceable = Some(id);
        }
        out
    }

    /// The human did not take the offered part: recognition was wrong. Back off with it (it goes
    /// back to its fixture), switch to the most likely interaction not yet refused, correct the
    /// confirmed action (the sequencer recomputes), and bring that part.
    fn refused(&mut self, now: f64) -> Vec<Output> {
        let Some(step) = self.current.as_ref().map(|c| c.step) else {
            tracing::warn!(now, "refused outside a step: nothing to switch");
            return vec![];
        };
        let (part, placed, cause) = match &self.phase {
            Phase::Offer(o) => (Some(&o.part), o.placed, aip_msgs::RefusalCause::NotTaken),
            Phase::Grasp { part, .. } => (Some(part), false, aip_msgs::RefusalCause::GraspAborted),
            _ => (None, false, aip_msgs::RefusalCause::NotTaken),
        };
        let event = part.map(|p| {
            let event = aip_msgs::ExecutiveEventKind::Refused { part: p.label.clone(), interaction: p.ty.clone(), placed, cause };
            Output::event(now, step, event)
        });
        let mut out: Vec<Output> = event.into_iter().collect();
        out.extend(self.switch_or_place(step, now));
        out
    }

    /// After a refusal at `step`: see [`Executive::refused`].
    fn switch_or_place(&mut self, step: u32, now: f64) -> Vec<Output> {
        let Some(next) = self.recog.as_mut().and_then(|r| r.switch()) else {
            // every primitive's handover refused: the part may be right and the place wrong
            // (a model trained in another cell, a hand where no demonstration went), so each
            // part is offered once more where the hand is; when that fails too, give up
            let held = match &self.phase {
                Phase::Offer(o) => Some(o.part.clone()),
                _ => None,
            };
            let label = held.as_ref().map(|p| p.label.clone()).unwrap_or_default();
            if let Some(part) = held
                && self.recog.as_mut().is_some_and(|r| r.place())
            {
                // a type already offered at the hand this reach (its offer ended out of reach)
                // is not offered there again: the next type not yet placed is fetched instead
                let was_placed = self.recog.as_ref().is_some_and(|r| r.decided.is_some_and(|d| r.placed.contains(&d)));
                if !was_placed {
                    tracing::warn!(now, step, part = %part.label, "every primitive's handover was refused: offering at the observed hand");
                    let out = self.place_offer(part, now);
                    if !out.is_empty() {
                        return out;
                    }
                } else if let Some(next) = self.recog.as_mut().and_then(|r| r.switch()) {
                    return self.switch_to(step, next, now);
                }
            }
            return self.give_up(&label, now);
        };
        self.switch_to(step, next, now)
    }

    /// Switch the step's confirmed action to interaction `next`: back off with the part in the
    /// hand, correct the confirmed action, bring a part of `next` (see [`Executive::refused`]).
    fn switch_to(&mut self, step: u32, next: usize, now: f64) -> Vec<Output> {
        tracing::debug!(now, step, to = %self.model.interactions[next].name, "refused: switching");
        let ty = self.model.interactions[next].name.clone();
        let previous = self.current.as_ref().and_then(|c| c.confirmed.as_ref()).map(|p| p.label.clone());
        self.history.truncate(step as usize);
        let label = self.label_for(&ty);
        self.history.push(label.clone());
        if let Some(cur) = self.current.as_mut() {
            cur.confirmed = Some(Part { label: label.clone(), ty: ty.clone() });
        }
        let back = self.back_off(previous.as_deref().unwrap_or(""), now);
        vec![Output::Action(TaskAction { stamp: now, step, label, interaction: ty, predicted: previous }), back]
    }

    /// Offers `part` (in the robot's hand) at the observed hand: the grasp frame at the latest
    /// wrist position plus the type's handover offset, in the handover orientation
    /// ([`CellLayout::handover_posture`], IK from where the arm is), at the pre-grasp moves'
    /// peak joint speed ([`Timings::scaled`]). Nothing (after a warning) when no wrist sample
    /// has come or the hand is out of the arm's reach.
    fn place_offer(&mut self, part: Part, now: f64) -> Vec<Output> {
        let from = self.position_at(now);
        let Some(hand) = offer::hand_position(&self.buffer) else {
            tracing::warn!(now, "no wrist sample: the part cannot be placed at the hand");
            return vec![];
        };
        let planned = self.layout.handover_posture(&part.ty, &hand, &from).and_then(|q| {
            let pg = self.layout.pregrasp(&part.ty)?;
            Ok((self.timings.scaled(&self.layout, &part.ty, &pg, &from, &q)?.max(MIN_MOTION_S), q))
        });
        let (d, q) = match planned {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!(now, part = %part.label, error = %e, "the part cannot be placed at the hand");
                return vec![];
            }
        };
        let id = self.id();
        let cmd = self.go(self.what(id, Purpose::Handover, &part.label, now, Some(false)), &q, d);
        if let Some(c) = self.current.as_mut() {
            c.offer_start = Some(now);
        }
        let until = now + d + self.cfg.offer_timeout;
        let sent = Arc::new(cmd.clone());
        let step = self.current.as_ref().map_or(self.history.len() as u32, |c| c.step);
        if let Some(i) = self.model.interactions.iter().position(|m| m.name == part.ty)
            && let Some(r) = self.recog.as_mut()
            && !r.placed.contains(&i)
        {
            r.placed.push(i);
        }
        let target = self.layout.handover_offset(&part.ty).map(|off| hand + off).unwrap_or(hand);
        let event = aip_msgs::ExecutiveEventKind::Placed { part: part.label.clone(), interaction: part.ty.clone(), target: target.into() };
        self.phase = Phase::Offer(Box::new(Offer { id, part, until, cmd: sent.clone(), revised_at: now, base: sent, placed: true }));
        vec![Output::event(now, step, event), Output::Command(cmd)]
    }

    /// Every part refused, on the primitives and at the hand: the part goes back to its
    /// fixture, the step's confirmed action is withdrawn, and the next reach the detector sees
    /// is recognised afresh (the step's wait still counts from its first reach).
    /// `held`: the label of the part in the robot's hand ("" for none).
    fn give_up(&mut self, held: &str, now: f64) -> Vec<Output> {
        let Some(step) = self.current.as_ref().map(|c| c.step) else { return vec![] };
        tracing::warn!(
            now,
            step,
            "every part was refused, on the primitives and at the hand: putting it back and waiting for the next reach"
        );
        self.recog = None;
        self.history.truncate(step as usize);
        let mut requested_at = None;
        if let Some(c) = self.current.as_mut() {
            requested_at = c.first_requested_at.or(c.requested_at);
            (c.confirmed, c.requested_at, c.offer_start) = (None, None, None);
        }
        let event = aip_msgs::ExecutiveEventKind::GaveUp { part: held.to_string(), requested_at };
        vec![Output::event(now, step, event), self.back_off(held, now)]
    }

    /// Eq. (4)'s `log p(n)` per interaction of the model from the newest prediction's type
    /// probabilities ([`ExecConfig::task_prior_floor`]); `None` (uniform) without a floor, or
    /// without a distribution about the confirmed history.
    fn task_prior(&self) -> Option<Vec<f64>> {
        let floor = self.cfg.task_prior_floor?;
        let p = self.forecast_types(self.model.interactions.iter().map(|m| m.name.as_str()))?;
        let prior = aip_core::stats::task_log_prior(&p, floor);
        if prior.is_none() {
            tracing::warn!(?p, floor, "the forecast's type probabilities are not a prior: recognising with the uniform one");
        }
        prior
    }

    /// The newest forecast's probability of each of `names` (types or interactions; 0 for a
    /// name it does not give), when that forecast is about the confirmed history and gives any
    /// type a probability; `None` otherwise (eq. (1)'s predictions carry no probabilities).
    fn forecast_types<'n>(&self, names: impl Iterator<Item = &'n str>) -> Option<Vec<f64>> {
        let (k, probs) = &self.type_probs;
        if *k as usize != self.history.len() || !probs.iter().any(|p| p.p > 0.0) {
            return None;
        }
        Some(names.map(|n| probs.iter().find(|p| p.name == n).map(|p| p.p).unwrap_or(0.0)).collect())
    }

    /// A wrist sample: detect the reach's onset, then recognise it.
    fn watch(&mut self, w: &WristSample) -> Vec<Output> {
        let p = Vector3::from(w.position);
        self.buffer.push((w.stamp, p));
        let keep = self.buffer.len().saturating_sub(WRIST_BUFFER);
        self.buffer.drain(..keep);
        if self.recog.is_some() {
            return self.recognise(w.stamp, p, w.stamp);
        }
        let Some(onset) = self.detector.push(w.stamp, p) else { return vec![] };
        // only a request when the robot is not busy handing over
        if !self.phase.takes_requests() || self.current.as_ref().is_some_and(|c| c.requested_at.is_some()) {
            // a human who works less than the robot takes to go home reaches before it is
            // there: that reach is the next request, served when the robot is home (the hand
            // going back with the part, just after the handover, is not one)
            if matches!(self.phase, Phase::Home { .. })
                && self.current.is_none()
                && self.delivered_at.is_none_or(|d| onset > d + RETURN_GRACE)
            {
                tracing::debug!(onset, "a reach while the robot goes home: served once it is there");
                self.deferred = Some(onset);
            }
            return vec![];
        }
        self.take_request(onset, w.stamp)
    }

    /// The human asks for the next part with a reach that started at `onset`: recognise it,
    /// from the wrist samples since then, deciding no earlier than `now`.
    fn take_request(&mut self, onset: f64, now: f64) -> Vec<Output> {
        match Recognizer::new(&self.model, self.cfg.phase_candidates, self.cfg.onsets(), onset) {
            Ok(mut r) => {
                if let Some(prior) = self.task_prior() {
                    r.set_prior(prior);
                }
                self.recog = Some(r)
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot recognise this reach");
                return vec![];
            }
        }
        let step = self.history.len() as u32;
        let cur = self.current.get_or_insert_with(|| Step::new(step));
        cur.requested_at = Some(onset);
        cur.first_requested_at.get_or_insert(onset);
        if let Some(since) = self.work_since.take()
            && onset >= since
        {
            push_newest(&mut self.work_times, onset - since);
        }
        let backlog: Vec<(f64, Vector3<f64>)> = self.buffer.iter().filter(|(t, _)| *t >= onset).cloned().collect();
        let mut out = vec![];
        for (t, p) in backlog {
            out.extend(self.recognise(t, p, now));
        }
        out
    }

    /// Folds the wrist sample of time `t` into the recognition; a decision it brings acts at
    /// `now` (later than `t` for a backlog of samples taken while the robot was busy).
    fn recognise(&mut self, t: f64, p: Vector3<f64>, now: f64) -> Vec<Output> {
        let Some(r) = self.recog.as_mut() else { return vec![] };
        let Some(u) = r.update(&self.model, self.cfg.observation_noise, t, p) else { return vec![] };
        let longest = self.model.interactions.iter().map(|m| m.duration.mean).fold(0.0, f64::max);
        let rec = Recognition {
            stamp: t,
            step: self.history.len() as u32,
            observed_fraction: u.fraction.min(1.0),
            samples: r.samples.len() as u32,
            scores: self
                .model
                .interactions
                .iter()
                .zip(u.posterior.iter().zip(&u.log_likelihood))
                .zip(&u.estimates)
                .map(|((m, (p, l)), e)| InteractionScore {
                    name: m.name.clone(),
                    posterior: *p,
                    // -inf (an impossible interaction) goes out as the lowest finite number:
                    // messages carry no non-finite numbers (aip_msgs::finite)
                    log_likelihood: l.max(f64::MIN),
                    duration_s: Some(e.duration),
                    duration_std_s: Some(e.duration_std),
                    phase: Some(e.phase),
                    onset_s: Some(r.onset + e.onset),
                    onset_std_s: Some(e.onset_std),
                })
                .collect(),
            phase: Some(u.fraction),
            onset: Some(r.onset),
        };
        let mut out = vec![Output::Recognition(rec)];
        if should_decide(&self.cfg, r.samples.len(), &u, t - r.onset, longest) {
            r.decided = Some(u.best);
            push_newest(&mut self.decide_delays, t - r.onset);
            out.extend(self.decided(self.model.interactions[u.best].name.clone(), now.max(t)));
        }
        out
    }

    /// Recognition said `ty`: confirm the label and act (eq. 6 then Figure 2's match / mismatch).
    fn decided(&mut self, ty: String, now: f64) -> Vec<Output> {
        let predicted = self.current.as_ref().and_then(|c| c.pretriggered.clone()).or(self.prediction.clone());
        let label = match &predicted {
            Some(l) if self.layout.toolbox.interaction_of(l) == Some(ty.as_str()) => l.clone(),
            _ => self.label_for(&ty),
        };
        let part = Part { label: label.clone(), ty: ty.clone() };
        let mut out =
            vec![Output::Action(TaskAction { stamp: now, step: self.step(), label: label.clone(), interaction: ty.clone(), predicted })];
        if let Some(c) = self.current.as_mut() {
            c.confirmed = Some(part.clone());
        }
        // the confirmed history grows now: the sequencer's next prediction is about the step
        // after this one
        self.history.push(label.clone());
        self.prediction = None;
        match self.phase.clone() {
            Phase::AtPreGrasp { part: at } if at.ty == ty => out.extend(self.grasp(&part, now)),
            Phase::PreGrasp { part: going, .. } if going.ty == ty => {} // grasp when the pre-grasp is reached
            Phase::PreGrasp { .. } | Phase::AtPreGrasp { .. } => out.push(self.back_off(&label, now)), // mismatch
            Phase::Rest | Phase::Hedge { .. } | Phase::AtHedge => match self.pregrasp(&part, now) {
                Ok(o) => out.extend(o),
                Err(e) => tracing::warn!(%ty, error = %e, "no pre-grasp"),
            },
            _ => {}
        }
        out
    }

    /// The approach to the human's hand, from where the arm is (`from`), `elapsed` s into a
    /// motion of `duration` s: eq. (7) on every wrist sample of the reach so far at its
    /// estimated phase (the recogniser's trackers), spliced onto the motion. Without a
    /// recognised reach (no samples), eq. (7) on the hand's position now as the movement's end
    /// ([`offer::conditioned_mean`]).
    fn conditioned_offer(
        &mut self,
        ty: &str,
        label: &str,
        duration: f64,
        elapsed: f64,
        from: &[f64],
        now: f64,
    ) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        let idx = self.model.interactions.iter().position(|m| m.name == ty)?;
        let p = &self.model.interactions[idx];
        let k = ((duration * self.cfg.trajectory_rate).ceil() as usize).max(2);
        let conditioned = self.recog.as_ref().and_then(|r| r.conditioned(idx));
        let samples = self.recog.as_ref().and_then(|r| r.samples(idx)).unwrap_or(0);
        let hand = offer::hand_position(&self.buffer);
        let (mut mean, end) = match conditioned {
            Some(post) => (p.robot_mean(&post, k + 1), Some(p.human_at(&post, 1.0))),
            None => (offer::conditioned_mean(p, &hand?, k)?, None),
        };
        let (position, covariance) = match end {
            Some((m, c)) if m.len() == 3 => ([m[0], m[1], m[2]], std::array::from_fn(|i| c[(i / 3, i % 3)])),
            // the hand's position now taken as the end: no spread to draw
            _ => (hand.map(|h| h.into()).unwrap_or([0.0; 3]), [0.0; 9]),
        };
        let offset = self.layout.handover_offset(ty).unwrap_or_default();
        self.point = Some(aip_msgs::HandoverPoint {
            stamp: now,
            step: self.step(),
            part: label.to_string(),
            interaction: ty.to_string(),
            position,
            covariance,
            grasp_target: std::array::from_fn(|i| position[i] + offset[i]),
            samples: samples as u32,
        });
        if self.cfg.handover_ik {
            offer::end_at_handover_point(&self.layout, ty, &Vector3::from(position), &mut mean);
        }
        let (ts, mut qs) = offer::splice(&mean, duration, elapsed, from)?;
        let moved = offer::clamp_to_limits(&mut qs, &self.layout.arm.limits());
        if moved > 0 {
            tracing::debug!(moved, "conditioned handover clamped to the joints' limits");
        }
        Some((ts, qs))
    }

    fn offer_command(&self, id: u64, revision: u32, part: &str, start: f64, ts: Vec<f64>, qs: Vec<Vec<f64>>) -> RobotCommand {
        let points = ts.into_iter().zip(qs).map(|(t, q)| TrajectoryPoint { t, q, qdot: vec![] }).collect();
        RobotCommand {
            id,
            revision,
            purpose: Purpose::Handover,
            step: self.step(),
            part: part.to_string(),
            start,
            trajectory: JointTrajectory { joints: self.layout.arm_joints(), points },
            grasp: Some(false),
        }
    }

    /// While approaching the human's hand: a new revision of the handover command, conditioned
    /// on the latest wrist samples, when `revision_period` has passed and enough of the motion
    /// is left to change.
    fn revise_offer(&mut self, now: f64) -> Option<RobotCommand> {
        let Phase::Offer(o) = &self.phase else { return None };
        if o.placed {
            return None;
        }
        // a revision replaces the rest of a running trajectory: not before the arm runs it
        if self.following.as_ref().is_none_or(|f| f.id != o.id) {
            return None;
        }
        let offer_start = self.current.as_ref().and_then(|c| c.offer_start)?;
        let duration = o.cmd.trajectory.points.last()?.t + (o.cmd.start - offer_start);
        let elapsed = now - offer_start;
        if now - o.revised_at < self.cfg.revision_period || elapsed < 0.0 || duration - elapsed < MIN_POINTS_LEFT / self.cfg.trajectory_rate
        {
            return None;
        }
        // where the arm is told to be now: the revision starts there
        let dof = self.layout.dof();
        let idx: Vec<usize> = (0..dof).collect();
        let mut from = vec![0.0; dof];
        aip_cell::trajectory::sample(&o.cmd.trajectory, &idx, now - o.cmd.start, &mut from);
        let (ty, label) = (o.part.ty.clone(), o.part.label.clone());
        let (ts, qs) = self.conditioned_offer(&ty, &label, duration, elapsed, &from, now)?;
        let Phase::Offer(o) = &mut self.phase else { return None };
        if offer::max_departure(&o.cmd.trajectory, now - o.cmd.start, &ts, &qs) < self.cfg.revision_tolerance {
            o.revised_at = now;
            return None;
        }
        let Phase::Offer(o) = &self.phase else { return None };
        let c = self.offer_command(o.id, o.cmd.revision + 1, &o.part.label, now, ts, qs);
        if let Phase::Offer(o) = &mut self.phase {
            o.cmd = Arc::new(c.clone());
            o.revised_at = now;
        }
        Some(c)
    }

    /// See [`Executive::on_status`].
    fn status_impl(&mut self, s: &RobotStatus) -> Vec<Output> {
        let now = s.stamp;
        // the arm's first verdict on the newest motion as sent: how late it came
        if let Some(a) = self.active.as_mut()
            && (a.cmd.id, a.cmd.revision) == (s.id, s.revision)
            && !a.judged
            && matches!(s.state, CommandState::Accepted | CommandState::Rejected { .. })
        {
            a.judged = true;
            self.lateness.observe(now - a.planned_at);
            if s.state == CommandState::Accepted {
                self.following = Some(Arc::new(a.cmd.clone()));
            }
        }
        // stopped short: it holds where it is, which only the joint states know
        if matches!(s.state, CommandState::Aborted { .. }) && self.following.as_ref().is_some_and(|f| f.id == s.id) {
            self.following = None;
        }
        // a revision of the handover: the arm follows the newest it accepted
        if let Phase::Offer(o) = &mut self.phase
            && o.id == s.id
        {
            match &s.state {
                CommandState::Accepted if o.cmd.revision == s.revision => {
                    o.base = o.cmd.clone();
                    self.following = Some(o.cmd.clone());
                    return vec![];
                }
                CommandState::Rejected { .. } if s.revision > 0 => {
                    tracing::debug!(id = s.id, revision = s.revision, "revision rejected; the arm keeps the previous one");
                    o.cmd = o.base.clone();
                    return vec![];
                }
                _ => {}
            }
        }
        if let CommandState::Rejected { reason } = &s.state {
            tracing::warn!(id = s.id, revision = s.revision, %reason, "command rejected");
            // the arm has not moved since (it holds on a rejection): the same motion, stamped
            // from now, starts where it is; a few tries, then give up loudly
            let lead = self.lateness.lead();
            if let Some(a) = self.active.as_mut()
                && a.cmd.id == s.id
                && a.tries < MAX_RESENDS
            {
                let c = a.again(now, lead, a.cmd.revision.max(s.revision) + 1);
                tracing::debug!(id = c.id, revision = c.revision, lead, "sent again, starting later");
                // the handover's first version: its revisions follow the one sent now
                if let Phase::Offer(o) = &mut self.phase
                    && o.id == c.id
                {
                    o.until += c.start - o.cmd.start;
                    let sent = Arc::new(c.clone());
                    (o.cmd, o.base, o.revised_at) = (sent.clone(), sent, now);
                    if let Some(step) = self.current.as_mut() {
                        step.offer_start = Some(c.start);
                    }
                }
                return vec![Output::Command(c)];
            }
            return vec![];
        }
        if self.phase.command() != Some(s.id) {
            return vec![];
        }
        match (&s.state, self.phase.clone()) {
            // no such part at the station: what was recognised cannot be what is wanted
            (CommandState::Aborted { .. }, Phase::Grasp { .. }) => self.refused(now),
            (CommandState::Done, phase) => self.done(phase, now),
            _ => vec![],
        }
    }

    /// The motion of `phase` is done.
    fn done(&mut self, phase: Phase, now: f64) -> Vec<Output> {
        match phase {
            Phase::PreGrasp { part, .. } => {
                self.phase = Phase::AtPreGrasp { part: part.clone() };
                match self.current.as_ref().and_then(|c| c.confirmed.clone()) {
                    Some(want) if want.ty == part.ty => self.grasp(&want, now),
                    Some(want) => vec![self.back_off(&want.label, now)],
                    None => vec![],
                }
            }
            Phase::BackOff { .. } => {
                self.phase = Phase::Rest;
                match self.current.as_ref().and_then(|c| c.confirmed.clone()) {
                    Some(want) => self.pregrasp(&want, now).unwrap_or_else(|e| {
                        tracing::warn!(part = %want.label, error = %e, "no pre-grasp");
                        vec![]
                    }),
                    None => vec![],
                }
            }
            Phase::Grasp { part, .. } => {
                let (Some(p), Ok(d)) = (self.model.get(&part.ty), self.timings.handover_of(&part.ty)) else { return vec![] };
                // lift to where the handover primitive starts: its prior mean at phase 0
                let z0 = p.robot_mean(&p.prior.prior_latent(), 2);
                let target: Vec<f64> = (0..self.layout.dof()).map(|j| z0[(0, j)]).collect();
                let id = self.id();
                let c = self.go(self.what(id, Purpose::Handover, &part.label, now, None), &target, d * HANDOVER_SPLIT[1]);
                self.phase = Phase::Lift { id, part };
                vec![Output::Command(c)]
            }
            Phase::Lift { part, .. } if self.recog.as_ref().is_some_and(|r| r.placing) => {
                let label = part.label.clone();
                let out = self.place_offer(part, now);
                if out.is_empty() { self.give_up(&label, now) } else { out }
            }
            Phase::Lift { part, .. } => {
                let Ok(d) = self.timings.handover_of(&part.ty) else { return vec![] };
                let d = d * HANDOVER_SPLIT[2];
                let start = now;
                let q = self.position_at(start);
                let Some((ts, qs)) = self.conditioned_offer(&part.ty, &part.label, d, 0.0, &q, now) else { return vec![] };
                let id = self.id();
                let cmd = self.offer_command(id, 0, &part.label, start, ts, qs);
                if let Some(c) = self.current.as_mut() {
                    c.offer_start = Some(start);
                }
                let until = start + d + self.cfg.offer_timeout;
                let sent = Arc::new(cmd.clone());
                self.phase =
                    Phase::Offer(Box::new(Offer { id, part, until, cmd: sent.clone(), revised_at: now, base: sent, placed: false }));
                vec![Output::Command(cmd)]
            }
            Phase::Offer(o) => {
                // the part is in the human's hand
                let mut out = vec![];
                match self.current.take() {
                    Some(c) => {
                        // the human works from here to the next request
                        self.work_since = Some(now);
                        self.delivered_at = Some(now);
                        self.deferred = None;
                        out.push(Output::Handover(self.report(&c, &o.part, now)))
                    }
                    None => tracing::warn!(id = o.id, "a part was handed over outside a step; not reported"),
                }
                self.recog = None;
                let id = self.id();
                let home = self.layout.home().to_vec();
                out.push(Output::Command(self.go(self.what(id, Purpose::Home, "", now, None), &home, self.timings.home)));
                self.phase = Phase::Home { id };
                out
            }
            Phase::Home { .. } => {
                self.phase = Phase::Rest;
                let mut out = self.maybe_pretrigger(now);
                if let Some(onset) = self.deferred.take()
                    && self.recog.is_none()
                    && self.phase.takes_requests()
                {
                    out.extend(self.take_request(onset, now));
                }
                out
            }
            Phase::Hedge { .. } => {
                self.phase = Phase::AtHedge;
                vec![]
            }
            Phase::Rest | Phase::AtPreGrasp { .. } | Phase::AtHedge => vec![],
        }
    }

    /// The handover report of a step: right when the pre-grasp was of the type handed over
    /// (the pre-grasp is per station, that is per type); which part of the type it was is the
    /// table's guess.
    fn report(&self, c: &Step, part: &Part, now: f64) -> Handover {
        let requested_at = c.first_requested_at.or(c.requested_at).unwrap_or_else(|| {
            tracing::warn!(step = c.step, "a handover without a detected request: its wait counts from the delivery");
            now
        });
        let pre_ty = c.pretriggered.as_deref().and_then(|l| self.layout.toolbox.interaction_of(l));
        let confirmed = c.confirmed.clone().unwrap_or_else(|| part.clone());
        Handover {
            step: c.step,
            label: confirmed.label,
            interaction: confirmed.ty.clone(),
            requested_at,
            delivered_at: now,
            wait_s: now - requested_at,
            pretriggered: c.pretriggered.is_some(),
            correct: pre_ty == Some(confirmed.ty.as_str()),
            true_label: None,
        }
    }
}
