//! The cell's layout: the robot (from `robots/lwr4_hand.urdf`, embedded), the toolbox (from
//! `robots/toolbox.toml`, embedded) with its part stations, the rest and pre-grasp postures.

use aip_core::human::{ReachModel, min_jerk, min_jerk_rate};
use aip_core::kinematics::{Chain, IkOptions, IkSolution, RobotModel};
use aip_core::task::Toolbox;
use aip_msgs::{JointTrajectory, TrajectoryPoint};
use nalgebra::{UnitQuaternion, Vector3};

/// The shipped robot.
pub const DEFAULT_URDF: &str = include_str!("../../../robots/lwr4_hand.urdf");

/// The link that grasps parts and meets the human's hand.
pub const GRASP_LINK: &str = "grasp_frame";

/// Rest posture of the arm (rad): elbow bent, hand above the table between the stations.
pub const HOME: [f64; 7] = [0.0, -0.5, 0.0, 1.3, 0.0, -0.9, 0.0];

/// Height above a station from which the hand pre-grasps a part (m).
pub const PREGRASP_HEIGHT: f64 = 0.12;

/// Where the robot's grasp frame goes relative to the human's wrist at the handover (m): a
/// little in front of the wrist, towards the robot, so that the part lands in the palm.
pub fn handover_offset(interaction: &str) -> Vector3<f64> {
    match interaction {
        "plate" => Vector3::new(-0.09, 0.0, 0.02),
        _ => Vector3::new(-0.06, 0.0, 0.0),
    }
}

/// The hand's orientation when it pre-grasps (fingers down) and when it hands over (fingers
/// towards the human, +x).
pub fn pregrasp_rotation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
}

/// See [`pregrasp_rotation`].
pub fn handover_rotation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0)
}

/// The cell.
#[derive(Debug, Clone)]
pub struct CellLayout {
    /// The robot model.
    pub model: RobotModel,
    /// The arm chain from the base to [`GRASP_LINK`].
    pub arm: Chain,
    /// The task.
    pub toolbox: Toolbox,
}

impl CellLayout {
    /// The shipped robot and toolbox.
    pub fn default_cell() -> Self {
        let model = RobotModel::from_urdf_str(DEFAULT_URDF, "robots/lwr4_hand.urdf", None).expect("the shipped URDF is valid");
        Self::new(model, Toolbox::default_toolbox()).expect("the shipped robot has a grasp frame")
    }

    /// A cell from a robot and a toolbox; the robot needs a [`GRASP_LINK`] on a 7-DoF chain.
    pub fn new(model: RobotModel, toolbox: Toolbox) -> Result<Self, String> {
        let arm = model.chain(GRASP_LINK)?;
        if arm.dof() != 7 {
            return Err(format!("the chain to {GRASP_LINK} has {} movable joints, expected 7", arm.dof()));
        }
        Ok(CellLayout { model, arm, toolbox })
    }

    /// Names of the arm's joints, base first.
    pub fn arm_joints(&self) -> Vec<String> {
        self.arm.joint_names()
    }

    /// IK of the arm for a grasp-frame position and orientation, from `q0`. If damped least
    /// squares from `q0` stalls (a joint limit, a local minimum), it restarts from [`HOME`] and
    /// from a fixed set of spread-out postures, and keeps the converged solution nearest `q0`.
    /// Deterministic.
    pub fn ik(&self, position: &Vector3<f64>, rotation: &UnitQuaternion<f64>, q0: &[f64]) -> IkSolution {
        let opts = IkOptions { max_iter: 400, tol_position: 5e-4, tol_rotation: 5e-3, ..IkOptions::default() };
        let first = self.arm.inverse(position, Some(rotation), q0, &opts);
        if first.converged {
            return first;
        }
        let lim = self.arm.limits();
        let mut best = first;
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut starts: Vec<Vec<f64>> = vec![HOME.to_vec()];
        for _ in 0..12 {
            starts.push(
                lim.iter()
                    .map(|l| {
                        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                        0.7 * (l.lower + (l.upper - l.lower) * u)
                    })
                    .collect(),
            );
        }
        let dist = |q: &[f64]| q.iter().zip(q0).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        for s0 in starts {
            let s = self.arm.inverse(position, Some(rotation), &s0, &opts);
            let better = match (s.converged, best.converged) {
                (true, false) => true,
                (true, true) => dist(s.q.as_slice()) < dist(best.q.as_slice()),
                (false, false) => s.position_error < best.position_error,
                (false, true) => false,
            };
            if better {
                best = s;
            }
        }
        best
    }

    /// The pre-grasp posture for parts of an interaction type: above its station, fingers down.
    pub fn pregrasp(&self, interaction: &str) -> Result<Vec<f64>, String> {
        let st = self.toolbox.stations.get(interaction).ok_or_else(|| format!("no station for {interaction:?}"))?;
        let target = Vector3::new(st[0], st[1], st[2] + PREGRASP_HEIGHT);
        let s = self.ik(&target, &pregrasp_rotation(), &HOME);
        if !s.converged {
            return Err(format!("the {interaction} station at {st:?} is out of reach (IK error {:.3} m)", s.position_error));
        }
        Ok(s.q.iter().copied().collect())
    }

    /// The ready posture of an interaction: the part held in front of the robot, 10 cm short of
    /// the mean handover point, fingers towards the human. The handover primitive starts here
    /// (the grasp trajectory ends here).
    pub fn ready(&self, interaction: &str) -> Result<Vec<f64>, String> {
        let m = self.reach_model(interaction);
        let target = Vector3::from(m.end) + handover_offset(interaction) + Vector3::new(-0.10, 0.0, 0.0);
        let s = self.ik(&target, &handover_rotation(), &HOME);
        if !s.converged {
            return Err(format!(
                "the {interaction} ready point {:?} is out of reach (IK error {:.3} m)",
                target.as_slice(),
                s.position_error
            ));
        }
        Ok(s.q.iter().copied().collect())
    }

    /// The arm posture that meets the human's wrist at `wrist` for an interaction, from `q0`.
    pub fn handover_posture(&self, interaction: &str, wrist: &Vector3<f64>, q0: &[f64]) -> Result<Vec<f64>, String> {
        let target = wrist + handover_offset(interaction);
        let s = self.ik(&target, &handover_rotation(), q0);
        if !s.converged {
            return Err(format!(
                "handover at {:?} is out of reach (IK error {:.4} m, {:.4} rad)",
                target.as_slice(),
                s.position_error,
                s.rotation_error
            ));
        }
        Ok(s.q.iter().copied().collect())
    }

    /// The reach model of the simulated human for an interaction type.
    pub fn reach_model(&self, interaction: &str) -> ReachModel {
        match interaction {
            "plate" => ReachModel::plate(),
            _ => ReachModel::screw(),
        }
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

/// Duration at which a minimum-jerk move from `q0` to `q1` peaks at `fraction` of the slowest
/// joint's velocity limit (the peak of the profile is 1.875 |Δq| / T).
pub fn min_jerk_duration(layout: &CellLayout, q0: &[f64], q1: &[f64], fraction: f64) -> f64 {
    layout.arm.limits().iter().zip(q0.iter().zip(q1)).map(|(l, (a, b))| 1.875 * (b - a).abs() / (l.velocity * fraction)).fold(0.0, f64::max)
}
