//! The state of one handover step: which part, where the robot is in its motions (the phase,
//! carrying the part it is about), and what the step has seen so far.

use std::sync::Arc;

use aip_msgs::RobotCommand;

/// A part to hand over: its label and its interaction type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    /// The label (`FP`, `SC`).
    pub label: String,
    /// Its interaction type (`plate`, `screw`).
    pub ty: String,
}

/// Where the robot is in a handover's motions. Every phase that moves a part carries it, so
/// that no later phase has to look it up.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// At (or going to) rest, nothing pre-triggered.
    Rest,
    /// Moving to the pre-grasp of a part (command id).
    PreGrasp { id: u64, part: Part },
    /// Waiting at the pre-grasp of a part.
    AtPreGrasp { part: Part },
    /// Moving to the hedging posture between the stations (command id): the forecast was too
    /// unsure to pre-grasp one part (`aip_core::pretrigger`).
    Hedge { id: u64 },
    /// Waiting at the hedging posture.
    AtHedge,
    /// Backing off a wrong pre-grasp (or with a refused part).
    BackOff { id: u64 },
    /// Descending and closing the hand on a part.
    Grasp { id: u64, part: Part },
    /// Lifting the part to the start of the handover primitive.
    Lift { id: u64, part: Part },
    /// Reaching the human's hand and offering the part (done when it is taken); refused if not
    /// taken by `until`.
    Offer(Box<Offer>),
    /// Going home after the handover.
    Home { id: u64 },
}

/// The offer to the human's hand: the command's revisions.
#[derive(Debug, Clone, PartialEq)]
pub struct Offer {
    /// Command id.
    pub id: u64,
    /// The part offered.
    pub part: Part,
    /// Refused if not taken by then (cell s).
    pub until: f64,
    /// The latest revision sent (re-conditioned as the wrist moves).
    pub cmd: Arc<RobotCommand>,
    /// When it was sent.
    pub revised_at: f64,
    /// The latest revision the arm accepted: what it follows if a newer one is rejected.
    pub base: Arc<RobotCommand>,
    /// Placed at the observed hand by inverse kinematics, not on a primitive (the fallback
    /// once every primitive's handover was refused): not revised.
    pub placed: bool,
}

impl Phase {
    /// The command id the phase waits on, if it waits on one.
    pub fn command(&self) -> Option<u64> {
        match self {
            Phase::PreGrasp { id, .. }
            | Phase::Hedge { id }
            | Phase::BackOff { id }
            | Phase::Grasp { id, .. }
            | Phase::Lift { id, .. }
            | Phase::Home { id } => Some(*id),
            Phase::Offer(o) => Some(o.id),
            Phase::Rest | Phase::AtPreGrasp { .. } | Phase::AtHedge => None,
        }
    }

    /// Whether the robot is free to take a request (at rest, hedging or about a pre-grasp).
    pub fn takes_requests(&self) -> bool {
        matches!(self, Phase::Rest | Phase::PreGrasp { .. } | Phase::AtPreGrasp { .. } | Phase::Hedge { .. } | Phase::AtHedge)
    }
}

/// The step being served, from the pre-trigger (or the request) to the handover.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Task step (0-based).
    pub step: u32,
    /// The part confirmed by recognition (label and type), once it is.
    pub confirmed: Option<Part>,
    /// The label pre-triggered, if one was.
    pub pretriggered: Option<String>,
    /// The reach onset being served, once the human has asked.
    pub requested_at: Option<f64>,
    /// The first reach onset of the step: a reach given up on (every part refused) and asked
    /// again keeps it, so that the step's wait counts from the first ask.
    pub first_requested_at: Option<f64>,
    /// When the approach to the human's hand started.
    pub offer_start: Option<f64>,
}

impl Step {
    /// A step with nothing seen yet.
    pub fn new(step: u32) -> Self {
        Step { step, confirmed: None, pretriggered: None, requested_at: None, first_requested_at: None, offer_start: None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_name_the_command_they_wait_on_and_whether_the_robot_takes_requests() {
        let p = Part { label: "FP".into(), ty: "plate".into() };
        assert_eq!(Phase::Rest.command(), None);
        assert_eq!(Phase::AtPreGrasp { part: p.clone() }.command(), None);
        assert_eq!(Phase::Grasp { id: 4, part: p.clone() }.command(), Some(4));
        assert_eq!(Phase::Home { id: 9 }.command(), Some(9));
        assert!(Phase::Rest.takes_requests() && Phase::PreGrasp { id: 1, part: p.clone() }.takes_requests());
        assert!(!Phase::Lift { id: 2, part: p }.takes_requests());
        assert!(!Phase::BackOff { id: 3 }.takes_requests());
        assert_eq!(Phase::Hedge { id: 6 }.command(), Some(6));
        assert_eq!(Phase::AtHedge.command(), None);
        assert!(Phase::Hedge { id: 6 }.takes_requests() && Phase::AtHedge.takes_requests());
        let s = Step::new(5);
        assert_eq!((s.step, s.requested_at, s.confirmed), (5, None, None));
    }
}
