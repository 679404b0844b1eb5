//! The anticipative executive of the paper (Figure 2), per handover step:
//!
//! 1. take the prediction `S*[K+1]` (eq. 1, from the sequencer);
//! 2. pre-trigger: move to the pre-grasp of the predicted part while the human is busy;
//! 3. watch the wrist: detect the reach, recognise the interaction type with eq. (4)-(6) as
//!    samples arrive;
//! 4. match: grasp, then hand over on the robot trajectory of the Interaction ProMP conditioned
//!    on the observed wrist (eq. 7);
//! 5. mismatch: back off on the contingency trajectory, pre-grasp the recognised part, hand it
//!    over; the confirmed action goes to the sequencer, which recomputes `S*` (eq. 1 again);
//! 6. report the handover with the human's waiting time.
//!
//! In `reactive` mode (or while no prediction is available) step 2 is skipped: the robot moves
//! only once recognition has told what the human wants, the paper's semi-autonomous baseline.
//!
//! The executive is a pure state machine: wrist samples, predictions and command statuses in,
//! commands, confirmed actions, recognitions and handover reports out. The service wires it to
//! zenoh; tests drive it against the simulated cell in-process.

use aip_cell::CellLayout;
use aip_cell::motions::{HANDOVER_SPLIT, Move, Timings, back_off, grasp_posture, motion};
use aip_core::LookupTable;
use aip_core::ipromp::{HumanObservation, InteractionPrimitive};
use aip_core::model::Model;
use aip_core::promp::LatentPosterior;
use aip_core::stats::posterior_from_log;
use aip_msgs::{
    CommandState, Handover, InteractionScore, JointTrajectory, Prediction, Purpose, Recognition, RobotCommand, RobotStatus, TaskAction,
    TrajectoryPoint, WristSample,
};
use nalgebra::{DMatrix, Vector3};

use crate::onset::ReachDetector;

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
    /// Observation noise variance used by recognition and coordination (m²). The models'
    /// own `obs_noise` is the marker noise of the demonstrations; online, the phase of the
    /// movement is only estimated (from the detected onset and the mean duration), and a
    /// larger variance keeps eq. (4)-(6) from being over-confident about an early guess.
    pub observation_noise: f64,
    /// Fewest observed fraction (of the leading interaction's mean duration) before deciding.
    pub min_fraction: f64,
    /// The movement's duration is not known online: recognition and coordination weigh
    /// these multiples of each interaction's mean duration (a uniform prior over them) and
    /// coordination conditions with the most likely one.
    pub duration_scales: Vec<f64>,
    /// An offered part not taken within this many seconds after the approach ended was the
    /// wrong one (recognition erred): back off with it and bring the next most likely type.
    pub offer_timeout: f64,
    /// While the robot approaches the human's hand, the handover trajectory is conditioned
    /// again on the latest wrist position (eq. 7) and sent as a new revision of the same
    /// command at most this often (cell seconds); 0 = on every wrist sample; infinite = never.
    pub revision_period: f64,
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
            duration_scales: (0..9).map(|i| 0.8 + 0.05 * i as f64).collect(),
            offer_timeout: 4.0,
            revision_period: 0.05,
        }
    }
}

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
    /// Ask the sequencer for the prediction after this confirmed history (`sequence/predict`;
    /// the reply goes back in as a prediction). Only the [`crate::node::ExecutiveNode`] asks.
    AskPrediction(Vec<String>),
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// At (or going to) rest, nothing pre-triggered.
    Rest,
    /// Moving to a pre-grasp (command id), for a label of a type.
    PreGrasp { id: u64, label: String, ty: String },
    /// Waiting at the pre-grasp.
    AtPreGrasp { label: String, ty: String },
    /// Backing off a wrong pre-grasp.
    BackOff { id: u64 },
    /// Descending and closing the hand.
    Grasp { id: u64 },
    /// Lifting to the start of the handover primitive.
    Lift { id: u64 },
    /// Reaching the human's hand and offering the part (done when it is taken); refused if
    /// not taken by `until`. `cmd` is the latest revision sent (re-conditioned as the wrist
    /// moves), `revised_at` when it was sent, `base` the latest the arm accepted (what it
    /// follows if a newer one is rejected).
    Offer { id: u64, until: f64, cmd: Box<RobotCommand>, revised_at: f64, base: Box<RobotCommand> },
    /// Going home after the handover.
    Home { id: u64 },
}

/// Recognition of the current reach.
struct Recog {
    onset: f64,
    samples: Vec<(f64, Vector3<f64>)>,
    /// Per interaction, per candidate duration: the incremental posterior (eq. 7) and its
    /// log-likelihood (eq. 5).
    posts: Vec<Vec<LatentPosterior>>,
    decided: Option<usize>,
    /// The latest posterior over the interactions (eq. 4).
    posterior: Vec<f64>,
    /// Interactions the human refused this step.
    refused: Vec<usize>,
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
    phase: Phase,
    next_id: u64,
    detector: ReachDetector,
    buffer: Vec<(f64, Vector3<f64>)>,
    recog: Option<Recog>,
    /// The step being served: label confirmed, type, pre-triggered label, onset.
    current: Option<Current>,
    q: Vec<f64>,
    /// The newest motion commanded and how often it was re-sent after a rejection.
    active: Option<(RobotCommand, u32)>,
}

#[derive(Debug, Clone)]
struct Current {
    step: u32,
    label: Option<String>,
    ty: Option<String>,
    pretriggered: Option<String>,
    requested_at: f64,
    confirmed_sent: bool,
    /// When the approach to the human's hand started.
    offer_start: Option<f64>,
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
        Ok(Executive {
            cfg,
            timings,
            layout,
            model,
            table,
            history: vec![],
            prediction: None,
            phase: Phase::Rest,
            next_id: 1,
            detector: ReachDetector::default(),
            buffer: vec![],
            recog: None,
            current: None,
            q,
            active: None,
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

    /// The id of the newest motion commanded.
    pub fn newest_command(&self) -> Option<u64> {
        self.active.as_ref().map(|(c, _)| c.id)
    }

    /// The newest command again, re-stamped from `now` with the next revision, for a caller
    /// that found it lost on the way (the arm keeps reporting on an older one: a router
    /// restart, a cut link). At most three times per command, like a rejected one.
    pub fn resend_newest(&mut self, now: f64) -> Option<RobotCommand> {
        let (c, tries) = self.active.as_mut()?;
        if *tries >= 3 {
            return None;
        }
        *tries += 1;
        tracing::warn!(id = c.id, revision = c.revision, "no word of the newest command from the arm: sending it again");
        c.revision += 1;
        c.start = now;
        Some(c.clone())
    }

    /// Remembers the newest command of each new motion (a rejected one is re-stamped and sent
    /// again, see `status_impl`).
    fn track(&mut self, out: Vec<Output>) -> Vec<Output> {
        for o in &out {
            if let Output::Command(c) = o
                && self.active.as_ref().is_none_or(|(a, _)| a.id != c.id)
            {
                self.active = Some((c.clone(), 0));
            }
        }
        out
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

    fn ty_of(&self, label: &str) -> Option<String> {
        self.layout.toolbox.interaction_of(label).map(String::from)
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// The step being served (the one after the confirmed history until it is confirmed).
    fn step(&self) -> u32 {
        self.current.as_ref().map(|c| c.step).unwrap_or(self.history.len() as u32)
    }

    /// See [`Executive::on_prediction`].
    fn prediction_impl(&mut self, p: &Prediction, now: f64) -> Vec<Output> {
        if p.history_len as usize != self.history.len() {
            return vec![]; // about another history (stale or ahead): ignore
        }
        self.prediction = p.next.clone();
        self.maybe_pretrigger(now)
    }

    /// The prediction is no longer valid (the sequencer went away).
    pub fn forget_prediction(&mut self) {
        self.prediction = None;
    }

    fn maybe_pretrigger(&mut self, now: f64) -> Vec<Output> {
        if self.cfg.mode != Mode::Anticipative || self.phase != Phase::Rest || self.recog.is_some() {
            return vec![];
        }
        let Some(label) = self.prediction.clone() else { return vec![] };
        let Some(ty) = self.ty_of(&label) else { return vec![] };
        match self.pregrasp(&label, &ty, now) {
            Ok(out) => {
                if let Some(c) = self.current.as_mut() {
                    c.pretriggered = Some(label.clone());
                } else {
                    self.current = Some(Current {
                        step: self.history.len() as u32,
                        label: None,
                        ty: None,
                        pretriggered: Some(label),
                        requested_at: f64::NAN,
                        confirmed_sent: false,
                        offer_start: None,
                    });
                }
                out
            }
            Err(_) => vec![],
        }
    }

    fn pregrasp(&mut self, label: &str, ty: &str, now: f64) -> Result<Vec<Output>, String> {
        let target = self.layout.pregrasp(ty)?;
        let id = self.id();
        let d = self.timings.pregrasp_of(ty)?;
        let m = Move { id, purpose: Purpose::PreGrasp, step: self.step(), part: label, start: now, grasp: Some(false) };
        let c = motion(&self.layout, m, &self.q, &target, d);
        self.phase = Phase::PreGrasp { id, label: label.to_string(), ty: ty.to_string() };
        Ok(vec![Output::Command(c)])
    }

    /// A joint state: the arm's current positions (arm joints, base first).
    pub fn on_joints(&mut self, q_arm: &[f64]) {
        self.q = q_arm.to_vec();
    }

    /// See [`Executive::on_wrist`].
    fn wrist_impl(&mut self, w: &WristSample) -> Vec<Output> {
        let mut recovery = vec![];
        if let Phase::Offer { until, .. } = self.phase
            && w.stamp > until
        {
            recovery = self.refused(w.stamp);
        }
        let mut out = self.on_wrist_inner(w);
        recovery.append(&mut out);
        if let Some(c) = self.revise_offer(w.stamp) {
            recovery.push(Output::Command(c));
        }
        recovery
    }

    /// The human did not take the offered part: recognition was wrong. Back off with it (it goes
    /// back to its fixture), switch to the most likely interaction not yet refused, correct the
    /// confirmed action (the sequencer recomputes), and bring that part.
    fn refused(&mut self, now: f64) -> Vec<Output> {
        let Some(c) = self.current.clone() else { return vec![] };
        let Some(r) = self.recog.as_mut() else { return vec![] };
        if let Some(d) = r.decided {
            r.refused.push(d);
        }
        let refused = r.refused.clone();
        let post = r.posterior.clone();
        let Some(next) = (0..self.model.interactions.len())
            .filter(|i| !refused.contains(i))
            .max_by(|a, b| post.get(*a).unwrap_or(&0.0).total_cmp(post.get(*b).unwrap_or(&0.0)))
        else {
            return vec![];
        };
        r.decided = Some(next);
        let ty = self.model.interactions[next].name.clone();
        let previous = c.label.clone();
        self.history.truncate(c.step as usize);
        let tb = &self.layout.toolbox;
        let label = match self.table.predict_where(&self.history, |l| tb.interaction_of(l) == Some(ty.as_str())) {
            Ok(p) if p.next.is_some() => p.next.unwrap(),
            _ => tb.labels().into_iter().find(|l| tb.interaction_of(l) == Some(ty.as_str())).unwrap_or_default(),
        };
        self.history.push(label.clone());
        if let Some(cur) = self.current.as_mut() {
            cur.label = Some(label.clone());
            cur.ty = Some(ty.clone());
        }
        let id = self.id();
        let back = back_off(&self.layout, id, c.step, previous.as_deref().unwrap_or(""), now, &self.q, &self.timings);
        self.phase = Phase::BackOff { id };
        vec![Output::Action(TaskAction { stamp: now, step: c.step, label, interaction: ty, predicted: previous }), Output::Command(back)]
    }

    fn on_wrist_inner(&mut self, w: &WristSample) -> Vec<Output> {
        let p = Vector3::from(w.position);
        self.buffer.push((w.stamp, p));
        let keep = self.buffer.len().saturating_sub(400);
        self.buffer.drain(..keep);
        let mut out = vec![];
        if self.recog.is_none() {
            if let Some(onset) = self.detector.push(w.stamp, p) {
                // only a request when the robot is not busy handing over
                if matches!(self.phase, Phase::Rest | Phase::PreGrasp { .. } | Phase::AtPreGrasp { .. })
                    && self.current.as_ref().is_none_or(|c| c.requested_at.is_nan())
                {
                    let posts =
                        self.model.interactions.iter().map(|m| vec![m.prior.prior_latent(); self.cfg.duration_scales.len()]).collect();
                    self.recog = Some(Recog { onset, samples: vec![], posts, decided: None, posterior: vec![], refused: vec![] });
                    match self.current.as_mut() {
                        Some(c) => c.requested_at = onset,
                        None => {
                            self.current = Some(Current {
                                step: self.history.len() as u32,
                                label: None,
                                ty: None,
                                pretriggered: None,
                                requested_at: onset,
                                confirmed_sent: false,
                                offer_start: None,
                            })
                        }
                    }
                    let backlog: Vec<(f64, Vector3<f64>)> = self.buffer.iter().filter(|(t, _)| *t >= onset).cloned().collect();
                    for (t, p) in backlog {
                        out.extend(self.recognise(t, p));
                    }
                }
            }
        } else {
            out.extend(self.recognise(w.stamp, p));
        }
        out
    }

    fn recognise(&mut self, t: f64, p: Vector3<f64>) -> Vec<Output> {
        let Some(r) = self.recog.as_mut() else { return vec![] };
        let longest = self.model.interactions.iter().map(|m| m.duration.mean).fold(0.0, f64::max);
        if t - r.onset > 1.5 * longest {
            return vec![]; // the reach is over: the human holds still
        }
        r.samples.push((t, p));
        if r.decided.is_some() {
            return vec![];
        }
        for (m, posts) in self.model.interactions.iter().zip(r.posts.iter_mut()) {
            for (scale, post) in self.cfg.duration_scales.iter().zip(posts.iter_mut()) {
                let z = ((t - r.onset) / (m.duration.mean * scale)).clamp(0.0, 1.0);
                m.prior.update(&m.basis, post, &m.human_indices(), z, p.as_slice(), self.cfg.observation_noise.max(m.obs_noise));
            }
        }
        // eq. (5) with the duration marginalised over its candidates
        let ll: Vec<f64> = r
            .posts
            .iter()
            .map(|posts| {
                let l: Vec<f64> = posts.iter().map(|p| p.log_likelihood).collect();
                aip_core::stats::log_sum_exp(&l) - (l.len() as f64).ln()
            })
            .collect();
        let prior = vec![0.0; ll.len()];
        let post = posterior_from_log(&ll, &prior);
        let best = (0..post.len()).fold(0, |b, i| if post[i] > post[b] { i } else { b });
        r.posterior = post.clone();
        let frac = (t - r.onset) / self.model.interactions[best].duration.mean;
        let rec = Recognition {
            stamp: t,
            step: self.history.len() as u32,
            observed_fraction: frac.min(1.0),
            samples: r.samples.len() as u32,
            scores: self
                .model
                .interactions
                .iter()
                .zip(post.iter().zip(&ll))
                .map(|(m, (p, l))| InteractionScore { name: m.name.clone(), posterior: *p, log_likelihood: *l })
                .collect(),
        };
        let mut out = vec![Output::Recognition(rec)];
        let sure = r.samples.len() >= self.cfg.min_samples && frac >= self.cfg.min_fraction && post[best] >= self.cfg.confidence;
        if sure || t - r.onset >= self.cfg.max_fraction * longest {
            r.decided = Some(best);
            out.extend(self.decided(self.model.interactions[best].name.clone(), t));
        }
        out
    }

    /// Recognition said `ty`: confirm the label and act (eq. 6 then Figure 2's match / mismatch).
    fn decided(&mut self, ty: String, now: f64) -> Vec<Output> {
        let predicted = self.current.as_ref().and_then(|c| c.pretriggered.clone()).or(self.prediction.clone());
        let label = match &predicted {
            Some(l) if self.ty_of(l).as_deref() == Some(ty.as_str()) => l.clone(),
            _ => {
                let tb = &self.layout.toolbox;
                match self.table.predict_where(&self.history, |l| tb.interaction_of(l) == Some(ty.as_str())) {
                    Ok(p) if p.next.is_some() => p.next.unwrap(),
                    _ => tb.labels().into_iter().find(|l| tb.interaction_of(l) == Some(ty.as_str())).unwrap_or_default(),
                }
            }
        };
        let mut out = vec![Output::Action(TaskAction {
            stamp: now,
            step: self.step(),
            label: label.clone(),
            interaction: ty.clone(),
            predicted: predicted.clone(),
        })];
        if let Some(c) = self.current.as_mut() {
            c.label = Some(label.clone());
            c.ty = Some(ty.clone());
            c.confirmed_sent = true;
        }
        // the confirmed history grows now: the sequencer's next prediction is about the step
        // after this one
        self.history.push(label.clone());
        self.prediction = None;
        match self.phase.clone() {
            Phase::AtPreGrasp { ty: t, .. } if t == ty => out.extend(self.grasp(&label, &ty, now)),
            Phase::PreGrasp { ty: t, .. } if t == ty => {} // grasp when the pre-grasp is reached
            Phase::PreGrasp { .. } | Phase::AtPreGrasp { .. } => {
                // mismatch: back off, then the right part
                let id = self.id();
                let c = back_off(&self.layout, id, self.step(), &label, now, &self.q, &self.timings);
                self.phase = Phase::BackOff { id };
                out.push(Output::Command(c));
            }
            Phase::Rest => match self.pregrasp(&label, &ty, now) {
                Ok(o) => out.extend(o),
                Err(e) => tracing::warn!(%ty, error = %e, "no pre-grasp"),
            },
            _ => {}
        }
        out
    }

    fn grasp(&mut self, label: &str, ty: &str, now: f64) -> Vec<Output> {
        let Ok(target) = grasp_posture(&self.layout, ty, &self.q) else { return vec![] };
        let id = self.id();
        let Ok(d) = self.timings.handover_of(ty) else { return vec![] };
        self.phase = Phase::Grasp { id };
        let m = Move { id, purpose: Purpose::Handover, step: self.step(), part: label, start: now, grasp: Some(true) };
        vec![Output::Command(motion(&self.layout, m, &self.q, &target, d * HANDOVER_SPLIT[0]))]
    }

    fn primitive(&self, ty: &str) -> &InteractionPrimitive {
        self.model.get(ty).expect("checked in new")
    }

    /// Eq. (7): the robot's handover trajectory conditioned on where the human's hand is now
    /// (the paper: "conditioning the confirmed IP for the task on the current position of the
    /// human hand"), i.e. the mean of the latest wrist samples taken as the end of the movement
    /// (phase 1). The primitive's phase 0..1 is stretched over `duration` s; the trajectory
    /// returned covers what is left after `elapsed` s and starts exactly at `from` (the offset
    /// to the posterior mean fades out by the end), so that a revision joins the motion the
    /// arm is following without a jump.
    fn conditioned_offer(&self, ty: &str, duration: f64, elapsed: f64, from: &[f64]) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        let p = self.primitive(ty);
        let last: Vec<&(f64, Vector3<f64>)> = self.buffer.iter().rev().take(10).collect();
        let dof = self.layout.dof();
        if last.is_empty() || from.len() < dof {
            return None;
        }
        let hand = last.iter().map(|(_, w)| *w).sum::<Vector3<f64>>() / last.len() as f64;
        let d = p.duration.mean;
        let obs = HumanObservation { t: vec![d], values: DMatrix::from_fn(1, 3, |_, j| hand[j]) };
        let (_, post) = p.condition(&obs, Some(d)).ok()?;
        let k = ((duration * self.cfg.trajectory_rate).ceil() as usize).max(2);
        let mean = p.robot_mean(&post, k + 1);
        let z0 = (elapsed / duration).clamp(0.0, 1.0);
        let f = z0 * k as f64;
        let (i0, w) = ((f.floor() as usize).min(k - 1), f - f.floor().min((k - 1) as f64));
        let m0: Vec<f64> = (0..dof).map(|j| mean[(i0, j)] + (mean[(i0 + 1, j)] - mean[(i0, j)]) * w).collect();
        let rest: Vec<usize> = (0..=k).filter(|&i| i as f64 / k as f64 > z0 + 1e-9).collect();
        let remaining = duration - elapsed;
        if rest.is_empty() || remaining <= 0.0 {
            return None;
        }
        let mut ts = vec![0.0];
        let mut qs = vec![from[..dof].to_vec()];
        for i in rest {
            let t = duration * i as f64 / k as f64 - elapsed;
            let fade = 1.0 - t / remaining;
            ts.push(t);
            qs.push((0..dof).map(|j| mean[(i, j)] + (from[j] - m0[j]) * fade).collect());
        }
        Some((ts, qs))
    }

    /// While approaching the human's hand: a new revision of the handover command, conditioned
    /// on the latest wrist samples, when `revision_period` has passed and enough of the motion
    /// is left to change.
    fn revise_offer(&mut self, now: f64) -> Option<RobotCommand> {
        let Phase::Offer { id, until, cmd, revised_at, base } = &self.phase else { return None };
        let base = base.clone();
        let offer_start = self.offer_start()?;
        let duration = cmd.trajectory.points.last()?.t + (cmd.start - offer_start);
        let elapsed = now - offer_start;
        if now - revised_at < self.cfg.revision_period || elapsed < 0.0 || duration - elapsed < 2.0 / self.cfg.trajectory_rate {
            return None;
        }
        // where the arm is told to be now: the revision starts there
        let dof = self.layout.dof();
        let idx: Vec<usize> = (0..dof).collect();
        let mut from = vec![0.0; dof];
        aip_cell::trajectory::sample(&cmd.trajectory, &idx, now - cmd.start, &mut from);
        let ty = self.current.as_ref()?.ty.clone()?;
        let (id, until, revision, part, step) = (*id, *until, cmd.revision + 1, cmd.part.clone(), cmd.step);
        let (ts, qs) = self.conditioned_offer(&ty, duration, elapsed, &from)?;
        let points = ts.iter().zip(qs).map(|(t, q)| TrajectoryPoint { t: *t, q, qdot: vec![] }).collect();
        let c = RobotCommand {
            id,
            revision,
            purpose: Purpose::Handover,
            step,
            part,
            start: now,
            trajectory: JointTrajectory { joints: self.layout.arm_joints(), points },
            grasp: Some(false),
        };
        self.phase = Phase::Offer { id, until, cmd: Box::new(c.clone()), revised_at: now, base };
        Some(c)
    }

    /// When the current offer's first revision started.
    fn offer_start(&self) -> Option<f64> {
        self.current.as_ref().and_then(|c| c.offer_start)
    }

    /// See [`Executive::on_status`].
    fn status_impl(&mut self, s: &RobotStatus) -> Vec<Output> {
        let now = s.stamp;
        let mut out = vec![];
        match (&s.state, &mut self.phase) {
            // a revision of the handover: the arm follows the newest it accepted
            (CommandState::Accepted, Phase::Offer { id, cmd, base, .. }) if *id == s.id && cmd.revision == s.revision => {
                *base = cmd.clone();
                return out;
            }
            (CommandState::Rejected { .. }, Phase::Offer { id, cmd, base, .. }) if *id == s.id && s.revision > 0 => {
                tracing::debug!(id = s.id, revision = s.revision, "revision rejected; the arm keeps the previous one");
                *cmd = base.clone();
                return out;
            }
            _ => {}
        }
        match (&s.state, self.phase.clone()) {
            (CommandState::Rejected { reason }, _) => {
                tracing::warn!(id = s.id, revision = s.revision, %reason, "command rejected");
                // the arm has not moved since (it holds on a rejection): the same motion,
                // stamped from now, starts where it is; a few tries, then give up loudly
                if let Some((c, tries)) = self.active.as_mut()
                    && c.id == s.id
                    && *tries < 3
                {
                    *tries += 1;
                    c.revision = c.revision.max(s.revision) + 1;
                    c.start = now;
                    out.push(Output::Command(c.clone()));
                    return out;
                }
            }
            (CommandState::Aborted { .. }, Phase::Grasp { id }) if id == s.id => {
                // no such part at the station: what was recognised cannot be what is wanted
                out.extend(self.refused(now));
            }
            (CommandState::Done, Phase::PreGrasp { id, label, ty }) if id == s.id => {
                self.phase = Phase::AtPreGrasp { label: label.clone(), ty: ty.clone() };
                if let Some(c) = self.current.clone()
                    && let (Some(l), Some(t)) = (c.label, c.ty)
                {
                    if t == ty {
                        out.extend(self.grasp(&l, &t, now));
                    } else {
                        let id = self.id();
                        let cmd = back_off(&self.layout, id, self.step(), &l, now, &self.q, &self.timings);
                        self.phase = Phase::BackOff { id };
                        out.push(Output::Command(cmd));
                    }
                }
            }
            (CommandState::Done, Phase::BackOff { id }) if id == s.id => {
                self.phase = Phase::Rest;
                if let Some(c) = self.current.clone()
                    && let (Some(l), Some(t)) = (c.label, c.ty)
                    && let Ok(o) = self.pregrasp(&l, &t, now)
                {
                    out.extend(o);
                }
            }
            (CommandState::Done, Phase::Grasp { id }) if id == s.id => {
                let c = self.current.clone().unwrap();
                let ty = c.ty.clone().unwrap();
                let label = c.label.clone().unwrap();
                let p = self.primitive(&ty);
                // lift to where the handover primitive starts: its prior mean at phase 0
                let z0 = p.robot_mean(&p.prior.prior_latent(), 2);
                let target: Vec<f64> = (0..self.layout.dof()).map(|j| z0[(0, j)]).collect();
                let id = self.id();
                let Ok(d) = self.timings.handover_of(&ty) else { return out };
                let d = d * HANDOVER_SPLIT[1];
                self.phase = Phase::Lift { id };
                let m = Move { id, purpose: Purpose::Handover, step: self.step(), part: &label, start: now, grasp: None };
                out.push(Output::Command(motion(&self.layout, m, &self.q, &target, d)));
            }
            (CommandState::Done, Phase::Lift { id }) if id == s.id => {
                let c = self.current.clone().unwrap();
                let ty = c.ty.clone().unwrap();
                let label = c.label.clone().unwrap();
                let Ok(d) = self.timings.handover_of(&ty) else { return out };
                let d = d * HANDOVER_SPLIT[2];
                let q = self.q.clone();
                if let Some((ts, qs)) = self.conditioned_offer(&ty, d, 0.0, &q) {
                    let id = self.id();
                    let points = ts.iter().zip(qs).map(|(t, q)| TrajectoryPoint { t: *t, q, qdot: vec![] }).collect();
                    let cmd = RobotCommand {
                        id,
                        revision: 0,
                        purpose: Purpose::Handover,
                        step: self.step(),
                        part: label,
                        start: now,
                        trajectory: JointTrajectory { joints: self.layout.arm_joints(), points },
                        grasp: Some(false),
                    };
                    if let Some(c) = self.current.as_mut() {
                        c.offer_start = Some(now);
                    }
                    self.phase = Phase::Offer {
                        id,
                        until: now + d + self.cfg.offer_timeout,
                        cmd: Box::new(cmd.clone()),
                        revised_at: now,
                        base: Box::new(cmd.clone()),
                    };
                    out.push(Output::Command(cmd));
                }
            }
            (CommandState::Done, Phase::Offer { id, .. }) if id == s.id => {
                // the part is in the human's hand
                let c = self.current.take().unwrap();
                let label = c.label.clone().unwrap_or_default();
                let ty = c.ty.clone().unwrap_or_default();
                // right when the pre-grasp was of the recognised type (the pre-grasp is per
                // station, that is per type); which part of the type it was is the table's guess
                let correct = c.pretriggered.as_deref().and_then(|l| self.ty_of(l)).as_deref() == Some(ty.as_str());
                out.push(Output::Handover(Handover {
                    step: c.step,
                    label: label.clone(),
                    interaction: ty,
                    requested_at: c.requested_at,
                    delivered_at: now,
                    wait_s: now - c.requested_at,
                    pretriggered: c.pretriggered.is_some(),
                    correct: c.pretriggered.is_some() && correct,
                    true_label: None,
                }));
                self.recog = None;
                let id = self.id();
                let m = Move { id, purpose: Purpose::Home, step: self.step(), part: "", start: now, grasp: None };
                let cmd = motion(&self.layout, m, &self.q, self.layout.home(), self.timings.home);
                self.phase = Phase::Home { id };
                out.push(Output::Command(cmd));
            }
            (CommandState::Done, Phase::Home { id }) if id == s.id => {
                self.phase = Phase::Rest;
                out.extend(self.maybe_pretrigger(now));
            }
            _ => {}
        }
        out
    }
}
