//! The cell's layout: the robot (a URDF with a [`GRASP_LINK`]; the shipped
//! `robots/lwr4_hand.urdf` by default), the toolbox (`robots/toolbox.toml` by default) with its
//! part stations and per-type parameters, the rest, pre-grasp, ready and handover postures.

use aip_core::human::ReachModel;
use aip_core::kinematics::{Chain, IkOptions, IkSolution, RobotModel};
use aip_core::task::Toolbox;
use nalgebra::{DMatrix, UnitQuaternion, Vector3};

use crate::shipped::DEFAULT_URDF;

/// The link that grasps parts and meets the human's hand.
pub const GRASP_LINK: &str = "grasp_frame";

/// Rest posture of the shipped 7-DoF arm (rad): elbow bent, hand above the table between the
/// stations. Another arm rests at its joints' mid-range (see [`CellLayout::home`]).
pub const HOME: [f64; 7] = [0.0, -0.5, 0.0, 1.3, 0.0, -0.9, 0.0];

/// Height above a station from which the hand pre-grasps a part (m).
pub const PREGRASP_HEIGHT: f64 = 0.12;

/// The ready posture holds the part this far short of the mean handover point, towards the
/// robot (m, along -x).
pub const READY_STANDOFF: f64 = 0.10;

/// IK restarts from spread-out postures when damped least squares stalls.
const IK_RESTARTS: usize = 12;
/// The restarts cover this share of each joint's range, around its middle.
const IK_RESTART_SPREAD: f64 = 0.7;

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
    /// The robot's URDF text (the simulator builds its bodies from it).
    pub urdf: String,
    /// The arm chain from the base to [`GRASP_LINK`].
    pub arm: Chain,
    /// The task.
    pub toolbox: Toolbox,
    /// The arm's rest posture.
    home: Vec<f64>,
}

impl CellLayout {
    /// The shipped robot and toolbox.
    pub fn default_cell() -> Self {
        Self::from_urdf(DEFAULT_URDF, "robots/lwr4_hand.urdf", Toolbox::default_toolbox()).expect("the shipped robot has a grasp frame")
    }

    /// A cell from a URDF's text (`source` names it in errors) and a toolbox.
    pub fn from_urdf(urdf: &str, source: &str, toolbox: Toolbox) -> Result<Self, String> {
        let model = RobotModel::from_urdf_str(urdf, source, None).map_err(|e| e.to_string())?;
        Self::new(model, urdf.to_string(), toolbox).map_err(|e| format!("{source}: {e}"))
    }

    /// A cell from a robot (and the URDF text it was read from) and a toolbox; the robot needs
    /// a [`GRASP_LINK`] on a chain of movable joints. The rest posture is [`HOME`] when the arm
    /// has 7 joints and it is within their limits, the middle of each joint's range otherwise
    /// (0 for a continuous joint).
    fn new(model: RobotModel, urdf: String, toolbox: Toolbox) -> Result<Self, String> {
        let arm = model.chain(GRASP_LINK)?;
        if arm.dof() == 0 {
            return Err(format!("the chain to {GRASP_LINK} has no movable joint"));
        }
        let lim = arm.limits();
        let home = if arm.dof() == HOME.len() && HOME.iter().zip(&lim).all(|(q, l)| *q >= l.lower && *q <= l.upper) {
            HOME.to_vec()
        } else {
            lim.iter().map(|l| if l.lower.is_finite() && l.upper.is_finite() { 0.5 * (l.lower + l.upper) } else { 0.0 }).collect()
        };
        Ok(CellLayout { model, urdf, arm, toolbox, home })
    }

    /// Names of the arm's joints, base first.
    pub fn arm_joints(&self) -> Vec<String> {
        self.arm.joint_names()
    }

    /// The number of the arm's joints.
    pub fn dof(&self) -> usize {
        self.arm.dof()
    }

    /// The arm's rest posture (rad, base first).
    pub fn home(&self) -> &[f64] {
        &self.home
    }

    /// Where the robot's grasp frame goes relative to the human's wrist at the handover of an
    /// interaction type (m): `[types.<type>] handover_offset` of the toolbox.
    pub fn handover_offset(&self, interaction: &str) -> Result<Vector3<f64>, String> {
        Ok(Vector3::from(self.toolbox.type_params(interaction)?.handover_offset))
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
        let mut starts: Vec<Vec<f64>> = vec![self.home.clone()];
        for _ in 0..IK_RESTARTS {
            starts.push(
                lim.iter()
                    .map(|l| {
                        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                        IK_RESTART_SPREAD * (l.lower + (l.upper - l.lower) * u)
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
        let s = self.ik(&target, &pregrasp_rotation(), &self.home);
        if !s.converged {
            return Err(format!("the {interaction} station at {st:?} is out of reach (IK error {:.3} m)", s.position_error));
        }
        Ok(s.q.iter().copied().collect())
    }

    /// The hedging posture: above the middle of the stations (the mean of their pre-grasp
    /// points), fingers down, from the joint-space mean of the pre-grasp postures. From here
    /// every pre-grasp is a short move; the executive may wait here when its forecast of the
    /// next part is too unsure to pre-grasp one (`aip_core::pretrigger`). An error when a
    /// station is out of reach, or the middle is.
    pub fn hedge(&self) -> Result<Vec<f64>, String> {
        let types: Vec<&String> = self.toolbox.stations.keys().collect();
        if types.is_empty() {
            return Err("the toolbox has no station".into());
        }
        let mut mean_q = vec![0.0; self.dof()];
        let mut target = Vector3::zeros();
        for ty in &types {
            let q = self.pregrasp(ty)?;
            for (m, x) in mean_q.iter_mut().zip(&q) {
                *m += x / types.len() as f64;
            }
            let st = self.toolbox.stations[*ty];
            target += Vector3::new(st[0], st[1], st[2] + PREGRASP_HEIGHT) / types.len() as f64;
        }
        let s = self.ik(&target, &pregrasp_rotation(), &mean_q);
        if !s.converged {
            return Err(format!(
                "the hedge above the stations' middle {:?} is out of reach (IK error {:.3} m)",
                target.as_slice(),
                s.position_error
            ));
        }
        Ok(s.q.iter().copied().collect())
    }

    /// The ready posture of an interaction: the part held in front of the robot,
    /// [`READY_STANDOFF`] short of the mean handover point, fingers towards the human. The
    /// handover primitive starts here (the grasp trajectory ends here).
    pub fn ready(&self, interaction: &str) -> Result<Vec<f64>, String> {
        let m = self.reach_model(interaction)?;
        let target = Vector3::from(m.end) + self.handover_offset(interaction)? - Vector3::new(READY_STANDOFF, 0.0, 0.0);
        let s = self.ik(&target, &handover_rotation(), &self.home);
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
        let target = wrist + self.handover_offset(interaction)?;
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

    /// The arm posture that meets the human's wrist at `wrist` for an interaction, found by IK
    /// from `q_seed` alone (damped least squares, no restarts): the solution next to the seed,
    /// or `None` when it does not converge from there (out of reach, or a joint limit in the
    /// way), or when `q_seed` is not one value per arm joint. The executive ends eq. (7)'s handover trajectory on it, seeded with that
    /// trajectory's own end posture (docs/executive.md, item 6); cheap when the seed is close.
    pub fn handover_posture_near(&self, interaction: &str, wrist: &Vector3<f64>, q_seed: &[f64]) -> Option<Vec<f64>> {
        if q_seed.len() != self.dof() {
            return None;
        }
        let target = wrist + self.handover_offset(interaction).ok()?;
        let opts = IkOptions { max_iter: 100, tol_position: 5e-4, tol_rotation: 5e-3, ..IkOptions::default() };
        let s = self.arm.inverse(&target, Some(&handover_rotation()), q_seed, &opts);
        s.converged.then(|| s.q.iter().copied().collect())
    }

    /// Ends `mean` (a trajectory of the arm, one row per evenly spaced phase, one column per arm
    /// joint) on [`CellLayout::handover_posture_near`] of `wrist`, seeded with its own last row,
    /// blended in over the motion (`aip_core::ipromp::retarget_end`). Returns how far its end
    /// moved (rad, the largest joint), or `None` where IK does not converge from there, `mean`
    /// unchanged. What the executive's handover and `aip condition --handover-ik` end on.
    pub fn end_on_handover_point(&self, interaction: &str, wrist: &Vector3<f64>, mean: &mut DMatrix<f64>) -> Option<f64> {
        let last = mean.nrows().checked_sub(1)?;
        let end: Vec<f64> = mean.row(last).iter().copied().collect();
        let q = self.handover_posture_near(interaction, wrist, &end)?;
        let moved = q.iter().zip(&end).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        aip_core::ipromp::retarget_end(mean, &q);
        Some(moved)
    }

    /// The reach model of the (simulated) human for an interaction type: `[types.<type>.reach]`
    /// of the toolbox.
    pub fn reach_model(&self, interaction: &str) -> Result<ReachModel, String> {
        Ok(self.toolbox.type_params(interaction)?.reach.clone())
    }

    /// Where the human's wrist rests while working: the mean start of the first type's reach.
    pub fn human_rest(&self) -> Vector3<f64> {
        self.toolbox.types.values().next().map(|t| Vector3::from(t.reach.start)).unwrap_or_else(Vector3::zeros)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_arm_rests_mid_range_and_its_dof_come_from_the_chain() {
        let urdf = r#"<robot name="two"><link name="base"/><link name="l1"/><link name="grasp_frame"/>
            <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
              <limit lower="-1" upper="2" effort="1" velocity="1"/></joint>
            <joint name="j2" type="continuous"><parent link="l1"/><child link="grasp_frame"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/></joint>
            </robot>"#;
        let c = CellLayout::from_urdf(urdf, "two.urdf", Toolbox::default_toolbox()).unwrap();
        assert_eq!(c.dof(), 2);
        assert_eq!(c.arm_joints(), vec!["j1", "j2"]);
        assert_eq!(c.home(), &[0.5, 0.0]);
        let shipped = CellLayout::default_cell();
        assert_eq!((shipped.dof(), shipped.home()), (7, &HOME[..]));
        let e = CellLayout::from_urdf("<robot name=\"r\"><link name=\"base\"/></robot>", "r.urdf", Toolbox::default_toolbox()).unwrap_err();
        assert!(e.starts_with("r.urdf") && e.contains(GRASP_LINK), "{e}");
    }

    #[test]
    fn the_handover_posture_near_a_seed_is_the_ik_solution_next_to_it_or_none() {
        let c = CellLayout::default_cell();
        // where the plate's reach ends on average, 3 cm off sideways
        let wrist = Vector3::from(c.reach_model("plate").unwrap().end) + Vector3::new(0.0, 0.03, 0.0);
        let q = c.handover_posture("plate", &wrist, c.home()).unwrap();
        // seeded 0.05 rad off the solution: back to a posture meeting the same point
        let seed: Vec<f64> = q.iter().enumerate().map(|(i, v)| v + if i % 2 == 0 { 0.05 } else { -0.05 }).collect();
        let near = c.handover_posture_near("plate", &wrist, &seed).expect("converges from next to a solution");
        let pose = c.arm.forward(&near);
        let target = wrist + c.handover_offset("plate").unwrap();
        assert!((pose.translation.vector - target).norm() <= 5e-4, "{:?}", pose.translation);
        assert!((handover_rotation() * pose.rotation.inverse()).angle() <= 5e-3);
        assert!(near.iter().zip(&seed).all(|(a, b)| (a - b).abs() < 0.3), "next to the seed: {near:?} from {seed:?}");
        // out of reach, or an unknown type: none
        assert!(c.handover_posture_near("plate", &Vector3::new(3.0, 0.0, 0.3), &seed).is_none());
        assert!(c.handover_posture_near("handle", &wrist, &seed).is_none());
        assert!(c.handover_posture_near("plate", &wrist, &seed[..6]).is_none(), "6 values for 7 joints");
    }
}
