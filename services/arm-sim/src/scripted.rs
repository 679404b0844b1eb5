//! A purely reactive robot driver (semi-autonomous: wait for the request, then pre-grasp, grasp
//! and hand over) that runs a scenario in the world with the robot's motions of `aip_cell`, for
//! the simulator's own tests and benches. The anticipative executive (`aip-primitives`) uses
//! the same motions.

use aip_cell::motions::{HANDOVER_SPLIT, Move, Timings, grasp_posture, motion};
use aip_msgs::Purpose;
use nalgebra::Vector3;

use crate::world::{Event, StepOutput, World};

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

    /// Sends a motion to `to` over `duration`: `what` is (purpose, step, part, grasp).
    fn send(&mut self, world: &mut World, to: &[f64], duration: f64, what: (Purpose, usize, &str, Option<bool>)) {
        let (purpose, step, label, grasp) = what;
        let m = Move { id: self.next_id, purpose, step: step as u32, part: label, start: world.now(), grasp };
        let c = motion(&world.layout, m, &world.arm_q(), to, duration);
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
                    let target = world.layout.pregrasp(interaction)?;
                    let d = self.timings.pregrasp_of(interaction)?;
                    self.send(world, &target, d, (Purpose::PreGrasp, *step, label, Some(false)));
                    self.phase = Phase::PreGrasp { step: *step, label: label.clone(), ty: interaction.clone() };
                }
                Event::Delivered { step, label, .. } => {
                    let home = world.layout.home().to_vec();
                    self.send(world, &home, self.timings.home, (Purpose::Home, *step, label, None));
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
                let d = self.timings.handover_of(&ty)? * HANDOVER_SPLIT[0];
                self.send(world, &target, d, (Purpose::Handover, step, &label, Some(true)));
                self.phase = Phase::Grasp { step, label, ty };
            }
            Phase::Grasp { step, label, ty } => {
                let target = world.layout.ready(&ty)?;
                let d = self.timings.handover_of(&ty)? * HANDOVER_SPLIT[1];
                self.send(world, &target, d, (Purpose::Handover, step, &label, None));
                self.phase = Phase::Lift { step, label, ty };
            }
            Phase::Lift { step, label, ty } => {
                let wrist = self.last_wrist.unwrap_or_else(|| world.wrist());
                let target = world.layout.handover_posture(&ty, &wrist, &q)?;
                let d = self.timings.handover_of(&ty)? * HANDOVER_SPLIT[2];
                self.send(world, &target, d, (Purpose::Handover, step, &label, Some(false)));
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
