//! The arm as the cell sees it: joint limits from the URDF, command validation, and trajectory
//! tracking. [`KinematicArm`] is the kinematic fidelity mode: the joints follow the commanded
//! trajectory exactly (no contact dynamics), for fast evaluation runs and for demonstrations.

use aip_core::kinematics::{Limits, RobotModel};
use aip_msgs::{JointTrajectory, RobotCommand};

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

/// Checks a trajectory against the joints: known names, finite values, strictly increasing
/// times, positions within limits, velocities (given or between points) within limits.
/// The error says which point and joint, and why.
pub fn validate(joints: &[ArmJoint], traj: &JointTrajectory) -> Result<Vec<usize>, String> {
    if traj.points.is_empty() {
        return Err("trajectory has no points".into());
    }
    let mut idx = Vec::with_capacity(traj.joints.len());
    for (c, n) in traj.joints.iter().enumerate() {
        let i = joints.iter().position(|j| &j.name == n).ok_or_else(|| format!("unknown joint {n:?}"))?;
        if idx.contains(&i) {
            return Err(format!("joint {n:?} appears twice"));
        }
        idx.push(i);
        let _ = c;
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

/// What happened to a command this step.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// No command running.
    Idle,
    /// Running, fraction done.
    Running(f64),
    /// Finished this step.
    Done,
}

/// The command being executed and the trajectory it asks for: shared by the kinematic and the
/// physics arm, which differ only in how the joints get there.
#[derive(Default)]
pub struct Tracker {
    active: Option<(RobotCommand, Vec<usize>, f64)>,
    /// Cell time of the last step.
    now: f64,
}

impl Tracker {
    /// Validates `cmd` against `joints` and the current positions `q`, and makes it the running
    /// command. Trajectories are stamped in cell time: where the command says the arm should
    /// be now (its first point if it starts later, a later point if it was sent a little late,
    /// as a revision of a running command is) must be within 0.05 rad of where the arm is.
    pub fn accept(&mut self, joints: &[ArmJoint], q: &[f64], cmd: RobotCommand) -> Result<(), String> {
        let idx = validate(joints, &cmd.trajectory)?;
        let mut want = q.to_vec();
        sample(&cmd.trajectory, &idx, (self.now - cmd.start).max(0.0), &mut want);
        for &i in &idx {
            let d = (want[i] - q[i]).abs();
            if d > 0.05 {
                return Err(format!(
                    "starts {d:.3} rad away from the current position of {} (at cell time {:.3}, {:.3} s into it)",
                    joints[i].name,
                    self.now,
                    (self.now - cmd.start).max(0.0)
                ));
            }
        }
        let duration = cmd.trajectory.points.last().unwrap().t;
        self.active = Some((cmd, idx, duration));
        Ok(())
    }

    /// The running command's id and revision.
    pub fn active(&self) -> Option<(u64, u32)> {
        self.active.as_ref().map(|(c, ..)| (c.id, c.revision))
    }

    /// Drops the running command.
    pub fn abort(&mut self) -> Option<RobotCommand> {
        self.active.take().map(|(c, ..)| c)
    }

    /// Writes the desired positions at cell time `now` into `target` (joints the command does
    /// not name keep their value) and says how far the command is; a finished command is
    /// dropped after reporting `Done` once.
    pub fn desired(&mut self, now: f64, target: &mut [f64]) -> Progress {
        self.now = now;
        let Some((cmd, idx, duration)) = &self.active else {
            return Progress::Idle;
        };
        let t = now - cmd.start;
        sample(&cmd.trajectory, idx, t, target);
        if t >= *duration {
            self.active = None;
            Progress::Done
        } else {
            Progress::Running((t / *duration).clamp(0.0, 1.0))
        }
    }
}

/// The kinematic fidelity arm: follows accepted commands exactly.
pub struct KinematicArm {
    /// The joints (every movable joint of the URDF, URDF order).
    pub joints: Vec<ArmJoint>,
    /// Current positions.
    pub q: Vec<f64>,
    /// Current velocities (finite differences of the last step).
    pub qdot: Vec<f64>,
    tracker: Tracker,
}

impl KinematicArm {
    /// The movable joints of a URDF, at `q0` (zeros if `None`, clamped to limits).
    pub fn new(model: &RobotModel, q0: Option<&[f64]>) -> Self {
        let joints: Vec<ArmJoint> = model
            .movable_joints()
            .into_iter()
            .map(|j| ArmJoint { name: model.joints[j].name.clone(), limits: model.joints[j].limits })
            .collect();
        let q = (0..joints.len())
            .map(|i| q0.and_then(|v| v.get(i).copied()).unwrap_or(0.0).clamp(joints[i].limits.lower, joints[i].limits.upper))
            .collect();
        let n = joints.len();
        KinematicArm { joints, q, qdot: vec![0.0; n], tracker: Tracker::default() }
    }

    /// Accepts a command if it is valid and starts where the arm is (within 0.05 rad at its
    /// first point); otherwise rejects it, and the arm holds its pose (and any running command).
    pub fn command(&mut self, cmd: RobotCommand) -> Result<(), String> {
        self.tracker.accept(&self.joints, &self.q, cmd)
    }

    /// The running command's id and revision.
    pub fn active(&self) -> Option<(u64, u32)> {
        self.tracker.active()
    }

    /// Stops the running command where it is.
    pub fn abort(&mut self) -> Option<RobotCommand> {
        self.tracker.abort()
    }

    /// Sets a joint directly (the fingers, which are kinematically driven in both modes).
    pub fn set_joint(&mut self, index: usize, value: f64) {
        let l = self.joints[index].limits;
        self.q[index] = value.clamp(l.lower, l.upper);
    }

    /// Advances to cell time `now` (`dt` since the last step).
    pub fn step(&mut self, now: f64, dt: f64) -> Progress {
        let before = self.q.clone();
        let p = self.tracker.desired(now, &mut self.q);
        for i in 0..self.q.len() {
            self.qdot[i] = if dt > 0.0 { (self.q[i] - before[i]) / dt } else { 0.0 };
        }
        p
    }
}
