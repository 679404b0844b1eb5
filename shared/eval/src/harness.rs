//! The cell in one process: the [`ExecutiveNode`] that the primitives service runs, against the
//! simulated [`World`] that the arm-sim service runs, with the sequencer's part played by a
//! predictor, and every message passed by hand in the order the services exchange them:
//! per simulation step the arm's statuses, the wrist sample, the cell's events, and at the
//! joint-state rate the joint state; commands go to the arm before the next step, and its answer
//! comes back. No zenoh, no wall clock: a run takes seconds and is deterministic.

use aip_arm_sim::service::sim_event;
use aip_arm_sim::world::{Event, World};
use aip_msgs::{CommandState, RobotCommand, RobotStatus, SimEvent};
use aip_primitives::executive::{Executive, Output};
use aip_primitives::node::{ExecutiveNode, Input};
use aip_sequencer::{History, to_wire};

use crate::record::{RunOut, RunRecorder};

/// What a run passes between the executive and the cell, for whoever wants to see it (a
/// timeline, durations).
#[derive(Debug, Clone, Copy)]
pub enum Seen<'a> {
    /// The executive commanded the arm.
    Command(&'a RobotCommand),
    /// The arm's answer or progress.
    Status(&'a RobotStatus),
    /// The simulation's ground truth.
    Event(&'a Event),
}

/// Options of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Stop after this much cell time.
    pub max_time: f64,
    /// Rate of `robot/joint_state` (Hz), as the arm-sim service's `--state-rate`.
    pub state_rate: f64,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { max_time: 4000.0, state_rate: 100.0 }
    }
}

/// What a run produced.
#[derive(Debug, Clone, Default)]
pub struct RunResult {
    /// Per handover, as `aip cell` records it.
    pub out: RunOut,
    /// Commands the arm rejected (should be none).
    pub rejected: Vec<String>,
    /// Every command sent, by id (its start the earliest of its revisions).
    pub commands: std::collections::BTreeMap<u64, RobotCommand>,
    /// Per command id, the cell time of the first word that it ended.
    pub ends: std::collections::BTreeMap<u64, f64>,
}

/// The sequencer's part: the prediction after a confirmed history (`None`: no prediction).
pub type Predictor<'a> = &'a mut dyn FnMut(&[String]) -> Option<aip_core::Prediction>;

/// Every message of a run as the services would publish it: its topic and its JSON encoding
/// (payload, encoding string), in the order they happen (for recordings of in-process runs).
pub type Tap<'a> = &'a mut dyn FnMut(aip_msgs::Topic, (Vec<u8>, String));

/// A tapped run's `clock` says `time_scale` 0: not paced against the wall clock.
/// Rate of `sim/scene` in a tapped run (Hz), as the arm-sim service's `--scene-rate` default.
pub const SCENE_RATE_HZ: f64 = 10.0;

/// Runs `world` with the executive until the scenario finishes or `opts.max_time` passes.
/// `predict(confirmed history)` plays the sequencer (eq. 1, an oracle; `None`: no sequencer,
/// the executive stays reactive); `after_step(cell time)` runs after every simulation step
/// (e.g. to pace the run against the wall clock); `observe` sees every command, status and
/// cell event.
pub fn run(
    world: &mut World,
    exec: Executive,
    predict: Option<Predictor>,
    opts: &RunOptions,
    after_step: impl FnMut(f64),
    observe: impl FnMut(f64, Seen),
) -> RunResult {
    run_tapped(world, exec, predict, opts, after_step, observe, None)
}

/// [`run`], with every message (and `sim/scene` at [`SCENE_RATE_HZ`]) also given to `tap`.
pub fn run_tapped(
    world: &mut World,
    exec: Executive,
    mut predict: Option<Predictor>,
    opts: &RunOptions,
    mut after_step: impl FnMut(f64),
    mut observe: impl FnMut(f64, Seen),
    mut tap: Option<Tap>,
) -> RunResult {
    use aip_msgs::{Codec, Topic};
    macro_rules! put {
        ($topic:expr, $m:expr) => {
            if let Some(t) = tap.as_mut() {
                t($topic, aip_msgs::encode($m, Codec::Json));
            }
        };
    }
    let scene_every = ((1.0 / SCENE_RATE_HZ) / world.dt()).round().max(1.0) as u64;
    let mut scene_seq = 0u64;
    let mode = exec.mode();
    let mut node = ExecutiveNode::new(exec);
    let mut rec = RunRecorder::new(mode);
    let mut rejected = vec![];
    // the sequencer's confirmed history, kept from the confirmed actions by its own code
    let mut history = History::default();
    let ty = |tb: &aip_core::task::Toolbox, l: &str| tb.interaction_of(l).unwrap_or("?").to_string();
    let toolbox = world.layout.toolbox.clone();
    let state_every = ((1.0 / opts.state_rate) / world.dt()).round().max(1.0) as u64;
    let mut ticks = 0u64;
    let mut event_seq = 0u64;
    let mut inputs: Vec<Input> = vec![];
    if predict.is_some() {
        inputs.push(Input::SequencerUp);
        // the sequencer's first prediction (K = 0), published when it starts
        if let Some(p) = predict.as_mut().and_then(|f| f(&[])) {
            let p = to_wire(&p, 0, 0.0);
            rec.prediction(&p);
            put!(Topic::SequencePrediction, &p);
            inputs.push(Input::Prediction(p));
        }
    }
    loop {
        // everything the node has to take in before the next step, and whatever follows from it
        while !inputs.is_empty() {
            let input = inputs.remove(0);
            let now = world.now();
            for o in node.handle(input, now) {
                match o {
                    Output::Command(c) => {
                        rec.command(&c);
                        put!(Topic::RobotCommand, &c);
                        observe(now, Seen::Command(&c));
                        let st = world.command(c);
                        if let CommandState::Rejected { reason } = &st.state {
                            rejected.push(reason.clone());
                        }
                        rec.status(&st, |l| ty(&toolbox, l));
                        put!(Topic::RobotStatus, &st);
                        observe(now, Seen::Status(&st));
                        inputs.push(Input::Status(st));
                    }
                    Output::Action(a) => {
                        rec.action(&a);
                        put!(Topic::TaskAction, &a);
                        if let Err(e) = history.apply(a.step as usize, &a.label) {
                            tracing::warn!(error = %e, "ignored task/action");
                        }
                        let h = history.labels();
                        if let Some(p) = predict.as_mut().and_then(|f| f(h)) {
                            let p = to_wire(&p, h.len(), a.stamp);
                            rec.prediction(&p);
                            put!(Topic::SequencePrediction, &p);
                            inputs.push(Input::Prediction(p));
                        }
                    }
                    Output::AskPrediction(h) => {
                        if let Some(p) = predict.as_mut().and_then(|f| f(&h)) {
                            inputs.push(Input::Prediction(to_wire(&p, h.len(), now)));
                        }
                    }
                    Output::Recognition(r) => {
                        put!(Topic::PrimitivesRecognition, &r);
                        rec.recognition(&r)
                    }
                    Output::HandoverPoint(p) => put!(Topic::PrimitivesHandoverPoint, &p),
                    Output::Decision(d) => {
                        put!(Topic::PrimitivesDecision, &d);
                        rec.decision(&d)
                    }
                    Output::Handover(h) => {
                        put!(Topic::TaskHandover, &h);
                        rec.handover(&h)
                    }
                    Output::Event(e) => {
                        put!(Topic::PrimitivesEvent, &e);
                        rec.executive(&e)
                    }
                }
            }
        }
        if world.now() >= opts.max_time || world.finished() {
            break;
        }
        let out = world.step();
        ticks += 1;
        let now = world.now();
        for s in out.status {
            rec.status(&s, |l| ty(&toolbox, l));
            put!(Topic::RobotStatus, &s);
            observe(now, Seen::Status(&s));
            inputs.push(Input::Status(s));
        }
        if let Some(w) = out.wrist {
            put!(Topic::HumanWrist, &w);
            inputs.push(Input::Wrist(w));
        }
        for e in &out.events {
            event_seq += 1;
            let se: SimEvent = sim_event(e, event_seq);
            rec.event(&se);
            put!(Topic::SimEvent, &se);
            observe(now, Seen::Event(e));
        }
        if ticks.is_multiple_of(state_every) {
            let js = world.joint_state();
            // the clock dates the messages without a stamp of their own in a recording
            put!(Topic::Clock, &aip_msgs::Clock { t: now, time_scale: 0.0, seq: ticks / state_every });
            put!(Topic::RobotJointState, &js);
            inputs.push(Input::Joints(js));
            rec.clock(now);
        }
        if tap.is_some() && ticks.is_multiple_of(scene_every) {
            scene_seq += 1;
            put!(Topic::SimScene, &world.scene(scene_seq));
        }
        after_step(now);
    }
    rec.clock(world.now());
    rec.out.cell_s = world.now();
    rec.out.finished = world.finished();
    let commands = rec.commands().clone();
    RunResult { out: rec.out, rejected, commands, ends: rec.ends }
}
