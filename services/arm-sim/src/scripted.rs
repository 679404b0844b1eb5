//! The robot's motions of one handover with the paper's Table 1 timings, and a purely reactive
//! driver (semi-autonomous: wait for the request, then pre-grasp, grasp and hand over) that runs
//! a scenario in the world. The anticipative executive (issue 4) uses the same motions.

use aip_msgs::{JointTrajectory, Purpose, RobotCommand};
use nalgebra::Vector3;

use crate::cell::{CellLayout, HOME, min_jerk_trajectory, pregrasp_rotation};
use crate::world::{Event, StepOutput, World};

/// Durations of the robot's motions (s), by interaction type: Table 1 of the paper.
#[derive(Debug, Clone, PartialEq)]
pub struct Timings {
    /// Rest → pre-grasp: plate, screw.
    pub pregrasp: (f64, f64),
    /// Grasp + handover: plate, screw.
    pub handover: (f64, f64),
    /// Back to rest after a handover.
    pub home: f64,
    /// The contingency: back off from a wrong pre-grasp to rest (the paper hand-codes it).
    pub back_off: f64,
}

impl Default for Timings {
    fn default() -> Self {
        Timings { pregrasp: (10.0, 11.0), handover: (17.0, 20.0), home: 5.0, back_off: 5.0 }
    }
}

impl Timings {
    /// Pre-grasp duration of an interaction type.
    pub fn pregrasp_of(&self, interaction: &str) -> f64 {
        if interaction == "plate" { self.pregrasp.0 } else { self.pregrasp.1 }
    }
    /// Grasp + handover duration of an interaction type.
    pub fn handover_of(&self, interaction: &str) -> f64 {
        if interaction == "plate" { self.handover.0 } else { self.handover.1 }
    }
}

/// Shares of the grasp + handover time: descend and close, lift to the ready posture, reach
/// the human's hand.
pub const HANDOVER_SPLIT: [f64; 3] = [0.2, 0.4, 0.4];

/// The station's grasp posture (the hand at the part, fingers down), from the pre-grasp.
pub fn grasp_posture(layout: &CellLayout, interaction: &str, q_pregrasp: &[f64]) -> Result<Vec<f64>, String> {
    let st = layout.toolbox.stations.get(interaction).ok_or_else(|| format!("no station for {interaction:?}"))?;
    let target = Vector3::new(st[0], st[1], st[2]);
    let s = layout.ik(&target, &pregrasp_rotation(), q_pregrasp);
    if !s.converged {
        return Err(format!("cannot reach the {interaction} station"));
    }
    Ok(s.q.iter().copied().collect())
}

/// The contingency trajectory: from wherever a wrong pre-grasp left the arm back to rest, so
/// that the correct pre-grasp can start (purpose `return`).
pub fn back_off(layout: &CellLayout, id: u64, step: u32, part: &str, start: f64, from: &[f64], timings: &Timings) -> RobotCommand {
    motion(layout, id, Purpose::Return, step, part, start, from, &HOME, timings.back_off, Some(false))
}

/// A command for a min-jerk move.
pub fn motion(
    layout: &CellLayout,
    id: u64,
    purpose: Purpose,
    step: u32,
    part: &str,
    start: f64,
    from: &[f64],
    to: &[f64],
    duration: f64,
    grasp: Option<bool>,
) -> RobotCommand {
    let trajectory: JointTrajectory = min_jerk_trajectory(&layout.arm_joints(), from, to, duration, 50.0);
    RobotCommand { id, revision: 0, purpose, step, part: part.to_string(), start, trajectory, grasp }
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Idle,
    PreGrasp { step: usize, label: String, ty: String },
    Grasp { step: usize, label: String, ty: String },
    Lift { step: usize, label: String, ty: String },
    Handover,
    Home,
}

/// The purely reactive robot: it starts moving when the human asks.
pub struct ReactiveDriver {
    /// Motion durations.
    pub timings: Timings,
    phase: Phase,
    next_id: u64,
    last_wrist: Option<Vector3<f64>>,
    /// Rejections seen (should stay empty).
    pub rejected: Vec<String>,
}

impl ReactiveDriver {
    /// A driver with these timings.
    pub fn new(timings: Timings) -> Self {
        ReactiveDriver { timings, phase: Phase::Idle, next_id: 1, last_wrist: None, rejected: vec![] }
    }

    fn send(
        &mut self,
        world: &mut World,
        from: &[f64],
        to: &[f64],
        duration: f64,
        purpose: Purpose,
        step: usize,
        label: &str,
        grasp: Option<bool>,
    ) {
        let c = motion(&world.layout, self.next_id, purpose, step as u32, label, world.now(), from, to, duration, grasp);
        self.next_id += 1;
        let st = world.command(c);
        if let aip_msgs::CommandState::Rejected { reason } = st.state {
            self.rejected.push(reason);
        }
    }

    /// Reacts to what the world did this step.
    pub fn on_step(&mut self, world: &mut World, out: &StepOutput) -> Result<(), String> {
        if let Some(w) = &out.wrist {
            self.last_wrist = Some(Vector3::from(w.position));
        }
        let done = out.status.iter().any(|s| s.state == aip_msgs::CommandState::Done);
        for e in &out.events {
            match e {
                Event::ReachStarted { step, label, interaction, .. } if matches!(self.phase, Phase::Idle | Phase::Home) => {
                    let q = world.arm_q();
                    let target = world.layout.pregrasp(interaction)?;
                    let d = self.timings.pregrasp_of(interaction);
                    self.send(world, &q, &target, d, Purpose::PreGrasp, *step, label, Some(false));
                    self.phase = Phase::PreGrasp { step: *step, label: label.clone(), ty: interaction.clone() };
                }
                Event::Delivered { step, label, .. } => {
                    let q = world.arm_q();
                    self.send(world, &q, &HOME, self.timings.home, Purpose::Home, *step, label, None);
                    self.phase = Phase::Home;
                }
                _ => {}
            }
        }
        if !done {
            return Ok(());
        }
        let q = world.arm_q();
        match self.phase.clone() {
            Phase::PreGrasp { step, label, ty } => {
                let target = grasp_posture(&world.layout, &ty, &q)?;
                let d = self.timings.handover_of(&ty) * HANDOVER_SPLIT[0];
                self.send(world, &q, &target, d, Purpose::Handover, step, &label, Some(true));
                self.phase = Phase::Grasp { step, label, ty };
            }
            Phase::Grasp { step, label, ty } => {
                let target = world.layout.ready(&ty)?;
                let d = self.timings.handover_of(&ty) * HANDOVER_SPLIT[1];
                self.send(world, &q, &target, d, Purpose::Handover, step, &label, None);
                self.phase = Phase::Lift { step, label, ty };
            }
            Phase::Lift { step, label, ty } => {
                let wrist = self.last_wrist.unwrap_or_else(|| world.wrist());
                let target = world.layout.handover_posture(&ty, &wrist, &q)?;
                let d = self.timings.handover_of(&ty) * HANDOVER_SPLIT[2];
                self.send(world, &q, &target, d, Purpose::Handover, step, &label, Some(false));
                self.phase = Phase::Handover;
            }
            Phase::Home => self.phase = Phase::Idle,
            Phase::Idle | Phase::Handover => {}
        }
        Ok(())
    }
}

/// Runs `world` with the reactive driver until the scenario finishes or `max_time` cell
/// seconds pass; returns every event.
pub fn run_reactive(world: &mut World, timings: Timings, max_time: f64) -> Result<Vec<Event>, String> {
    let mut driver = ReactiveDriver::new(timings);
    let mut events = Vec::new();
    while world.now() < max_time {
        let out = world.step();
        driver.on_step(world, &out)?;
        let fin = out.events.iter().any(|e| matches!(e, Event::Finished { .. }));
        events.extend(out.events);
        if fin {
            break;
        }
    }
    if !driver.rejected.is_empty() {
        return Err(format!("commands were rejected: {:?}", driver.rejected));
    }
    Ok(events)
}
