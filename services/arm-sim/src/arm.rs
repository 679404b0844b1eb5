//! The arm as the simulator runs it: trajectory tracking (validation and sampling are
//! `aip_cell::trajectory`'s). [`KinematicArm`] is the kinematic fidelity mode: the joints follow the commanded
//! trajectory exactly (no contact dynamics), for fast evaluation runs and for demonstrations.

use aip_cell::trajectory::{ArmJoint, movable_joints, sample, validate, validate_start};
use aip_core::kinematics::RobotModel;
use aip_msgs::RobotCommand;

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
        validate_start(cmd.start, self.now)?;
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
        let joints = movable_joints(model);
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
        for ((v, q), b) in self.qdot.iter_mut().zip(&self.q).zip(&before) {
            *v = if dt > 0.0 { (q - b) / dt } else { 0.0 };
        }
        p
    }
}
