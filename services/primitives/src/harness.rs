//! The executive against the simulated cell in one process, with the sequencer's logic (eq. 1
//! on the confirmed history) in the loop: the same messages the services exchange over zenoh,
//! passed by hand. For tests and quick evaluation.

use aip_arm_sim::world::{Event, World};
use aip_core::lookup::{Init, LookupTable};
use aip_msgs::{CommandState, Handover, Prediction};

use crate::executive::{Executive, Output};

/// One handover as the simulation saw it (ground truth) and as the executive reported it.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The executive's report.
    pub report: Handover,
    /// The part the human wanted.
    pub wanted: String,
    /// The part delivered.
    pub delivered: String,
    /// True request time (the reach started).
    pub requested_at: f64,
    /// True delivery time.
    pub delivered_at: f64,
}

impl Step {
    /// The human's true waiting time.
    pub fn wait(&self) -> f64 {
        self.delivered_at - self.requested_at
    }
}

/// What a run produced.
#[derive(Debug, Clone, Default)]
pub struct RunResult {
    /// One per handover.
    pub steps: Vec<Step>,
    /// Commands the arm rejected (should be none).
    pub rejected: Vec<String>,
    /// Mismatches: recognised type differed from the pre-triggered one.
    pub mismatches: usize,
    /// Cell time at the end.
    pub end: f64,
}

fn wire(p: &aip_core::Prediction, k: usize) -> Prediction {
    Prediction {
        stamp: 0.0,
        history_len: k as u32,
        next: p.next.clone(),
        sequence: p.sequence.clone(),
        row: p.row.map(|r| r as u64),
        distance: p.distance.map(|d| d as u64),
        confidence: p.confidence,
    }
}

/// Runs the world with the executive until the scenario finishes or `max_time` passes. When
/// `sequencer` is `None` no prediction ever arrives (as with the sequencer gone).
pub fn run(world: &mut World, exec: &mut Executive, sequencer: Option<(&LookupTable, Init)>, max_time: f64) -> RunResult {
    run_with(world, exec, sequencer, max_time, |_| {})
}

/// [`run`], calling `after_step(cell time)` after every simulation step (e.g. to pace the run
/// against the wall clock).
pub fn run_with(
    world: &mut World,
    exec: &mut Executive,
    sequencer: Option<(&LookupTable, Init)>,
    max_time: f64,
    after_step: impl FnMut(f64),
) -> RunResult {
    let predict = |h: &[String]| sequencer.and_then(|(t, init)| t.predict(h, init).ok());
    run_observed(world, exec, predict, max_time, after_step, |_, _| {})
}

/// What a run passes between the executive and the cell, for whoever wants to see it (a
/// timeline, durations): a command sent, a status, a cell event.
#[derive(Debug, Clone, Copy)]
pub enum Seen<'a> {
    /// The executive commanded the arm.
    Command(&'a aip_msgs::RobotCommand),
    /// The arm's answer or progress.
    Status(&'a aip_msgs::RobotStatus),
    /// The simulation's ground truth.
    Event(&'a Event),
}

/// The general loop: `predict(confirmed history)` plays the sequencer (eq. 1, an oracle, or
/// nothing: `None`), asked at the start and after every confirmed action; `observe(cell time,
/// what)` sees every command, status and cell event.
pub fn run_observed(
    world: &mut World,
    exec: &mut Executive,
    mut predict: impl FnMut(&[String]) -> Option<aip_core::Prediction>,
    max_time: f64,
    mut after_step: impl FnMut(f64),
    mut observe: impl FnMut(f64, Seen),
) -> RunResult {
    let mut res = RunResult::default();
    let mut history: Vec<String> = vec![];
    let mut pending_reports: Vec<Handover> = vec![];
    let mut truth: Vec<(String, String, f64, f64)> = vec![];
    let mut queue: Vec<Output> = vec![];
    if let Some(p) = predict(&[]) {
        queue.extend(exec.on_prediction(&wire(&p, 0), 0.0));
    }
    while world.now() < max_time && !world.finished() {
        let out = world.step();
        exec.on_joints(&world.arm_q());
        for s in &out.status {
            observe(world.now(), Seen::Status(s));
            queue.extend(exec.on_status(s));
        }
        if let Some(w) = &out.wrist {
            queue.extend(exec.on_wrist(w));
        }
        for e in &out.events {
            observe(world.now(), Seen::Event(e));
            if let Event::Delivered { label, wanted, requested_at, at, .. } = e {
                truth.push((label.clone(), wanted.clone(), *requested_at, *at));
            }
        }
        while let Some(o) = (!queue.is_empty()).then(|| queue.remove(0)) {
            match o {
                Output::Command(c) => {
                    observe(world.now(), Seen::Command(&c));
                    let st = world.command(c);
                    observe(world.now(), Seen::Status(&st));
                    if let CommandState::Rejected { reason } = &st.state {
                        res.rejected.push(reason.clone());
                    }
                }
                Output::Action(a) => {
                    if a.predicted.as_ref().is_some_and(|p| world.layout.toolbox.interaction_of(p) != Some(a.interaction.as_str())) {
                        res.mismatches += 1;
                    }
                    history.truncate(a.step as usize);
                    history.push(a.label.clone());
                    if let Some(p) = predict(&history) {
                        queue.extend(exec.on_prediction(&wire(&p, history.len()), a.stamp));
                    }
                }
                Output::Recognition(_) => {}
                Output::Handover(h) => pending_reports.push(h),
            }
        }
        after_step(world.now());
    }
    for (mut h, (delivered, wanted, req, at)) in pending_reports.into_iter().zip(truth) {
        h.true_label = Some(wanted.clone());
        res.steps.push(Step { report: h, wanted, delivered, requested_at: req, delivered_at: at });
    }
    res.end = world.now();
    res
}
