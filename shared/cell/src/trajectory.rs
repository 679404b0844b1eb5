//! Joint trajectories as the robot takes them: validation against the joints' limits (what a
//! robot driver must check before it moves) and sampling (where a trajectory says the arm is
//! at a time). The simulator and the executive both use them.

use aip_core::kinematics::{Limits, RobotModel};
use aip_msgs::JointTrajectory;

/// A movable joint of the cell's robot.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmJoint {
    /// URDF name.
    pub name: String,
    /// URDF limits.
    pub limits: Limits,
}

/// Tolerance on limits: numerical noise in a planner's output is not a violation.
const LIMIT_TOL: f64 = 1e-6;

/// The most points a trajectory may have: 1,000 s at the executive's 100 Hz (a handover has a
/// few hundred). A robot keeps the running trajectory in memory; more is refused, not stored.
pub const MAX_POINTS: usize = 100_000;

/// Checks a trajectory against the joints: at most [`MAX_POINTS`] points, known names, finite
/// values, strictly increasing times, positions within limits, velocities (given or between
/// points) within limits. The error says which point and joint, and why.
pub fn validate(joints: &[ArmJoint], traj: &JointTrajectory) -> Result<Vec<usize>, String> {
    if traj.points.is_empty() {
        return Err("trajectory has no points".into());
    }
    if traj.points.len() > MAX_POINTS {
        return Err(format!("trajectory has {} points: at most {MAX_POINTS}", traj.points.len()));
    }
    let mut idx = Vec::with_capacity(traj.joints.len());
    for n in &traj.joints {
        let i = joints.iter().position(|j| &j.name == n).ok_or_else(|| format!("unknown joint {n:?}"))?;
        if idx.contains(&i) {
            return Err(format!("joint {n:?} appears twice"));
        }
        idx.push(i);
    }
    let mut prev: Option<(f64, &[f64])> = None;
    for (k, p) in traj.points.iter().enumerate() {
        if !p.t.is_finite() || p.t < 0.0 {
            return Err(format!("point {k}: time {} is not a finite number >= 0", p.t));
        }
        if p.q.len() != idx.len() {
            return Err(format!("point {k}: {} positions for {} joints", p.q.len(), idx.len()));
        }
        if !p.qdot.is_empty() && p.qdot.len() != idx.len() {
            return Err(format!("point {k}: {} velocities for {} joints", p.qdot.len(), idx.len()));
        }
        for (c, &q) in p.q.iter().enumerate() {
            let j = &joints[idx[c]];
            if !q.is_finite() {
                return Err(format!("point {k}: {} position is {q}", j.name));
            }
            if q < j.limits.lower - LIMIT_TOL || q > j.limits.upper + LIMIT_TOL {
                return Err(format!("point {k}: {} = {q:.4} is outside its limits [{:.4}, {:.4}]", j.name, j.limits.lower, j.limits.upper));
            }
            if let Some(&v) = p.qdot.get(c)
                && (!v.is_finite() || v.abs() > j.limits.velocity * (1.0 + LIMIT_TOL))
            {
                return Err(format!("point {k}: {} velocity {v:.4} exceeds its limit {:.4}", j.name, j.limits.velocity));
            }
        }
        if let Some((t0, q0)) = prev {
            let dt = p.t - t0;
            if dt <= 0.0 {
                return Err(format!("point {k}: time {} does not increase (previous {t0})", p.t));
            }
            for (c, (&a, &b)) in q0.iter().zip(&p.q).enumerate() {
                let j = &joints[idx[c]];
                let v = (b - a) / dt;
                if v.abs() > j.limits.velocity * (1.0 + 1e-3) {
                    return Err(format!(
                        "points {}..{k}: {} moves at {:.4} rad/s, over its limit {:.4}",
                        k - 1,
                        j.name,
                        v.abs(),
                        j.limits.velocity
                    ));
                }
            }
        }
        prev = Some((p.t, &p.q));
    }
    Ok(idx)
}

/// A command may start at most this far from the arm's clock (cell s), before or after.
pub const MAX_START_SKEW_S: f64 = 10.0;

/// Checks a command's start time against the arm's clock `now`: a finite cell time within
/// [`MAX_START_SKEW_S`] (a start of NaN, infinity or 1e300 would never begin nor end).
pub fn validate_start(start: f64, now: f64) -> Result<(), String> {
    if !start.is_finite() {
        return Err(format!("start {start} is not a finite cell time"));
    }
    if (start - now).abs() > MAX_START_SKEW_S {
        return Err(format!("start {start} is {:.1} s from the arm's clock ({now:.3}); at most {MAX_START_SKEW_S} s", (start - now).abs()));
    }
    Ok(())
}

/// Linear interpolation of a validated trajectory at `t` seconds from its start (held at the
/// ends). Writes the positions into `out[idx[c]]`.
pub fn sample(traj: &JointTrajectory, idx: &[usize], t: f64, out: &mut [f64]) {
    let pts = &traj.points;
    let k = pts.partition_point(|p| p.t <= t);
    let (a, b) = if k == 0 {
        (&pts[0], &pts[0])
    } else if k >= pts.len() {
        (&pts[pts.len() - 1], &pts[pts.len() - 1])
    } else {
        (&pts[k - 1], &pts[k])
    };
    let w = if b.t > a.t { ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0) } else { 0.0 };
    for (c, &i) in idx.iter().enumerate() {
        out[i] = a.q[c] + (b.q[c] - a.q[c]) * w;
    }
}

/// The movable joints of a robot model, in URDF order.
pub fn movable_joints(model: &RobotModel) -> Vec<ArmJoint> {
    model.movable_joints().into_iter().map(|j| ArmJoint { name: model.joints[j].name.clone(), limits: model.joints[j].limits }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use aip_msgs::TrajectoryPoint;

    fn joints() -> Vec<ArmJoint> {
        let l = Limits { lower: -1.0, upper: 1.0, velocity: 2.0, effort: 10.0 };
        vec![ArmJoint { name: "a".into(), limits: l }, ArmJoint { name: "b".into(), limits: l }]
    }

    fn traj(names: &[&str], pts: &[(f64, &[f64])]) -> JointTrajectory {
        JointTrajectory {
            joints: names.iter().map(|s| s.to_string()).collect(),
            points: pts.iter().map(|(t, q)| TrajectoryPoint { t: *t, q: q.to_vec(), qdot: vec![] }).collect(),
        }
    }

    #[test]
    fn valid_trajectories_map_their_joints() {
        assert_eq!(validate(&joints(), &traj(&["b", "a"], &[(0.0, &[0.0, 0.0]), (1.0, &[0.5, -0.5])])), Ok(vec![1, 0]));
    }

    #[test]
    fn invalid_trajectories_say_which_point_and_joint() {
        let j = joints();
        assert_eq!(validate(&j, &traj(&["a"], &[])).unwrap_err(), "trajectory has no points");
        assert_eq!(validate(&j, &traj(&["x"], &[(0.0, &[0.0])])).unwrap_err(), "unknown joint \"x\"");
        assert_eq!(validate(&j, &traj(&["a", "a"], &[(0.0, &[0.0, 0.0])])).unwrap_err(), "joint \"a\" appears twice");
        assert!(validate(&j, &traj(&["a"], &[(0.0, &[0.0]), (0.0, &[0.0])])).unwrap_err().starts_with("point 1: time 0 does not increase"));
        assert!(validate(&j, &traj(&["a"], &[(0.0, &[1.5])])).unwrap_err().contains("outside its limits"));
        assert_eq!(validate(&j, &traj(&["a"], &[(0.0, &[f64::NAN])])).unwrap_err(), "point 0: a position is NaN");
        assert!(validate(&j, &traj(&["a"], &[(0.0, &[0.0]), (0.1, &[0.9])])).unwrap_err().contains("over its limit"));
        assert!(validate(&j, &traj(&["a"], &[(f64::INFINITY, &[0.0])])).unwrap_err().contains("not a finite number"));
    }

    #[test]
    fn a_start_must_be_a_finite_time_near_the_arm_s_clock() {
        assert_eq!(validate_start(12.0, 12.3), Ok(()));
        assert_eq!(validate_start(20.0, 12.0), Ok(()));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(validate_start(bad, 12.0).unwrap_err().contains("not a finite cell time"), "{bad}");
        }
        assert!(validate_start(1e300, 12.0).unwrap_err().contains("from the arm's clock"));
        assert!(validate_start(-30.0, 12.0).is_err());
    }

    #[test]
    fn sampling_interpolates_and_holds_at_the_ends() {
        let t = traj(&["b"], &[(0.0, &[0.0]), (1.0, &[1.0]), (3.0, &[0.0])]);
        let mut out = [9.0, 9.0];
        for (at, want) in [(-1.0, 0.0), (0.0, 0.0), (0.25, 0.25), (2.0, 0.5), (3.0, 0.0), (10.0, 0.0)] {
            sample(&t, &[1], at, &mut out);
            assert!((out[1] - want).abs() < 1e-12, "t {at}: {} (want {want})", out[1]);
            assert_eq!(out[0], 9.0, "a joint the trajectory does not name keeps its value");
        }
    }
}
