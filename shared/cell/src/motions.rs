//! The robot's motions of one handover: minimum-jerk joint trajectories to the pre-grasp, the
//! grasp, the ready posture and home, the contingency (back off from a wrong pre-grasp), with
//! the durations of the toolbox's `[types.<type>]` (the paper's Table 1 for the shipped one).
//! The executive sends them to whichever arm is there: the simulator or a real robot.

use std::collections::BTreeMap;

use aip_core::human::{min_jerk, min_jerk_rate};
use aip_core::task::Toolbox;
use aip_msgs::{JointTrajectory, Purpose, RobotCommand, TrajectoryPoint};
use nalgebra::Vector3;

use crate::layout::{CellLayout, pregrasp_rotation};

/// Back to rest after a handover (s).
pub const HOME_S: f64 = 5.0;
/// The contingency: back off from a wrong pre-grasp to rest (s; the paper hand-codes it).
pub const BACK_OFF_S: f64 = 5.0;
/// Points per second of the scripted (minimum-jerk) motions.
pub const MOTION_RATE: f64 = 50.0;

/// Shares of the grasp + handover time: descend and close, lift to the ready posture, reach
/// the human's hand.
pub const HANDOVER_SPLIT: [f64; 3] = [0.2, 0.4, 0.4];

/// Durations of the robot's motions (s): per interaction type from the toolbox, and the two
/// that do not depend on the part.
#[derive(Debug, Clone, PartialEq)]
pub struct Timings {
    /// Rest → pre-grasp, per interaction type.
    pub pregrasp: BTreeMap<String, f64>,
    /// Grasp + handover, per interaction type.
    pub handover: BTreeMap<String, f64>,
    /// Back to rest after a handover.
    pub home: f64,
    /// The contingency: back off from a wrong pre-grasp to rest.
    pub back_off: f64,
}

impl Default for Timings {
    /// The shipped toolbox's: the paper's Table 1.
    fn default() -> Self {
        Self::from_toolbox(&Toolbox::default_toolbox())
    }
}

impl Timings {
    /// The toolbox's durations (`[types.<type>] pregrasp_s, handover_s`), [`HOME_S`] and
    /// [`BACK_OFF_S`].
    pub fn from_toolbox(tb: &Toolbox) -> Self {
        Timings {
            pregrasp: tb.types.iter().map(|(k, v)| (k.clone(), v.pregrasp_s)).collect(),
            handover: tb.types.iter().map(|(k, v)| (k.clone(), v.handover_s)).collect(),
            home: HOME_S,
            back_off: BACK_OFF_S,
        }
    }

    /// Pre-grasp duration of an interaction type.
    pub fn pregrasp_of(&self, interaction: &str) -> Result<f64, String> {
        self.pregrasp.get(interaction).copied().ok_or_else(|| format!("no pre-grasp duration for interaction type {interaction:?}"))
    }

    /// Grasp + handover duration of an interaction type.
    pub fn handover_of(&self, interaction: &str) -> Result<f64, String> {
        self.handover.get(interaction).copied().ok_or_else(|| format!("no handover duration for interaction type {interaction:?}"))
    }
}

/// The largest joint excursion between two postures (rad).
pub fn excursion(from: &[f64], to: &[f64]) -> f64 {
    from.iter().zip(to).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
}

impl Timings {
    /// How long a move from `from` to `to` takes at the peak joint speed of the toolbox's rest
    /// → pre-grasp move of `interaction` (its configured duration over its largest joint
    /// excursion): a minimum-jerk move's duration grows linearly with its largest excursion at
    /// a given peak speed. The rest → pre-grasp move itself takes exactly its configured time.
    /// `pregrasp` is the type's pre-grasp posture ([`CellLayout::pregrasp`], an IK solve the
    /// callers have already made).
    pub fn scaled(&self, layout: &CellLayout, interaction: &str, pregrasp: &[f64], from: &[f64], to: &[f64]) -> Result<f64, String> {
        let d = self.pregrasp_of(interaction)?;
        let reference = excursion(layout.home(), pregrasp);
        if reference <= 0.0 {
            return Ok(d);
        }
        Ok(d * excursion(from, to) / reference)
    }

    /// How long the move from rest to the hedging posture takes: at the slowest of the types'
    /// pre-grasp speeds ([`Timings::scaled`]).
    pub fn to_hedge(&self, layout: &CellLayout, hedge: &[f64]) -> Result<f64, String> {
        let mut d: f64 = 0.0;
        for ty in self.pregrasp.keys() {
            d = d.max(self.scaled(layout, ty, &layout.pregrasp(ty)?, layout.home(), hedge)?);
        }
        Ok(d)
    }
}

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
    motion(layout, Move { id, purpose: Purpose::Return, step, part, start, grasp: Some(false) }, from, layout.home(), timings.back_off)
}

/// What a command is for: its id, purpose, step, part, start (cell time) and grasp flag.
#[derive(Debug, Clone, Copy)]
pub struct Move<'a> {
    /// Command id.
    pub id: u64,
    /// Purpose.
    pub purpose: Purpose,
    /// Task step.
    pub step: u32,
    /// The part's label ("" for none).
    pub part: &'a str,
    /// Cell time the trajectory starts.
    pub start: f64,
    /// Close (`Some(true)`) or open (`Some(false)`) the hand at the end; `None`: leave it.
    pub grasp: Option<bool>,
}

/// A command for a min-jerk move of the arm from `from` to `to` over `duration` s.
pub fn motion(layout: &CellLayout, m: Move, from: &[f64], to: &[f64], duration: f64) -> RobotCommand {
    let trajectory = min_jerk_trajectory(&layout.arm_joints(), from, to, duration, MOTION_RATE);
    RobotCommand {
        id: m.id,
        revision: 0,
        purpose: m.purpose,
        step: m.step,
        part: m.part.to_string(),
        start: m.start,
        trajectory,
        grasp: m.grasp,
    }
}

/// A minimum-jerk joint trajectory from `q0` to `q1` over `duration` s, with points every
/// `1/rate` s (and velocities).
pub fn min_jerk_trajectory(joints: &[String], q0: &[f64], q1: &[f64], duration: f64, rate: f64) -> JointTrajectory {
    let n = ((duration * rate).ceil() as usize).max(1);
    let points = (0..=n)
        .map(|k| {
            let t = duration * k as f64 / n as f64;
            let tau = t / duration;
            let s = min_jerk(tau);
            let ds = min_jerk_rate(tau) / duration;
            TrajectoryPoint {
                t,
                q: q0.iter().zip(q1).map(|(a, b)| a + (b - a) * s).collect(),
                qdot: q0.iter().zip(q1).map(|(a, b)| (b - a) * ds).collect(),
            }
        })
        .collect();
    JointTrajectory { joints: joints.to_vec(), points }
}

/// Peak of the minimum-jerk velocity profile per unit of displacement and time: `1.875 |Δq| / T`.
const MIN_JERK_PEAK: f64 = 1.875;

/// Duration at which a minimum-jerk move from `q0` to `q1` peaks at `fraction` of the slowest
/// joint's velocity limit.
pub fn min_jerk_duration(layout: &CellLayout, q0: &[f64], q1: &[f64], fraction: f64) -> f64 {
    layout
        .arm
        .limits()
        .iter()
        .zip(q0.iter().zip(q1))
        .map(|(l, (a, b))| MIN_JERK_PEAK * (b - a).abs() / (l.velocity * fraction))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timings_come_from_the_toolbox() {
        let t = Timings::from_toolbox(&Toolbox::default_toolbox());
        assert_eq!(t.pregrasp_of("plate"), Ok(10.0));
        assert_eq!(t.pregrasp_of("screw"), Ok(11.0));
        assert_eq!(t.handover_of("plate"), Ok(17.0));
        assert_eq!(t.handover_of("screw"), Ok(20.0));
        assert!(t.handover_of("bolt").unwrap_err().contains("bolt"));
    }

    #[test]
    fn scaled_moves_keep_the_pre_grasp_speed_and_the_hedge_is_between_the_stations() {
        let layout = CellLayout::default_cell();
        let t = Timings::default();
        for ty in ["plate", "screw"] {
            let pg = layout.pregrasp(ty).unwrap();
            // the configured move takes its configured time; half the excursion half of it
            assert!((t.scaled(&layout, ty, &pg, layout.home(), &pg).unwrap() - t.pregrasp_of(ty).unwrap()).abs() < 1e-12);
            let half: Vec<f64> = layout.home().iter().zip(&pg).map(|(a, b)| (a + b) / 2.0).collect();
            assert!((t.scaled(&layout, ty, &pg, &half, &pg).unwrap() - t.pregrasp_of(ty).unwrap() / 2.0).abs() < 1e-9);
            assert_eq!(t.scaled(&layout, ty, &pg, &pg, &pg).unwrap(), 0.0);
        }
        assert!(t.scaled(&layout, "bolt", layout.home(), layout.home(), layout.home()).is_err());
        let hedge = layout.hedge().unwrap();
        // fingers down above the middle of the two stations
        let st = &layout.toolbox.stations;
        let mid = (Vector3::from(st["plate"]) + Vector3::from(st["screw"])) / 2.0 + Vector3::new(0.0, 0.0, crate::layout::PREGRASP_HEIGHT);
        let at = layout.arm.forward(&hedge);
        assert!((at.translation.vector - mid).norm() < 1e-3, "{:?}", at.translation.vector);
        // from the hedge both pre-grasps are shorter than from rest
        for ty in ["plate", "screw"] {
            let pg = layout.pregrasp(ty).unwrap();
            let from_hedge = t.scaled(&layout, ty, &pg, &hedge, &pg).unwrap();
            assert!(from_hedge < 0.8 * t.pregrasp_of(ty).unwrap(), "{ty}: {from_hedge} s from the hedge");
        }
        let g = t.to_hedge(&layout, &hedge).unwrap();
        assert!(g > 0.0 && g.is_finite());
    }

    #[test]
    fn a_min_jerk_trajectory_starts_and_ends_at_rest_where_asked() {
        let j = vec!["a".to_string(), "b".to_string()];
        let tr = min_jerk_trajectory(&j, &[0.0, 1.0], &[1.0, -1.0], 2.0, 10.0);
        assert_eq!(tr.points.len(), 21);
        let (first, last) = (&tr.points[0], tr.points.last().unwrap());
        assert_eq!((first.t, last.t), (0.0, 2.0));
        assert_eq!(first.q, vec![0.0, 1.0]);
        assert!((last.q[0] - 1.0).abs() < 1e-12 && (last.q[1] + 1.0).abs() < 1e-12);
        assert!(first.qdot.iter().chain(&last.qdot).all(|v| v.abs() < 1e-12));
        // the peak velocity is 1.875 |dq| / T at the middle
        assert!((tr.points[10].qdot[0] - MIN_JERK_PEAK / 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_back_off_goes_home() {
        let layout = CellLayout::default_cell();
        let t = Timings::from_toolbox(&layout.toolbox);
        let from = layout.pregrasp("plate").unwrap();
        let c = back_off(&layout, 7, 3, "FP", 12.0, &from, &t);
        assert_eq!((c.id, c.step, c.purpose, c.start, c.grasp), (7, 3, Purpose::Return, 12.0, Some(false)));
        assert_eq!(c.trajectory.points[0].q, from);
        assert_eq!(c.trajectory.points.last().unwrap().t, BACK_OFF_S);
        let end = &c.trajectory.points.last().unwrap().q;
        assert!(end.iter().zip(layout.home()).all(|(a, b)| (a - b).abs() < 1e-12));
    }
}
