//! Robot kinematics from any URDF chain: forward kinematics of any link, the geometric
//! Jacobian, and damped-least-squares inverse kinematics with joint limits.
//!
//! Joints may be revolute, continuous, prismatic or fixed, with origins given as `xyz` + `rpy`
//! (URDF's fixed-axis roll-pitch-yaw: `R = Rz(yaw) Ry(pitch) Rx(roll)`). Meshes are never read
//! for kinematics: a URDF whose meshes are missing, or in any format, still gives kinematics,
//! and [`RobotModel::warnings`] says what was not read.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6xX, Translation3, Unit, UnitQuaternion, Vector3, Vector6};

/// Kind of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis.
    Prismatic,
    /// No motion.
    Fixed,
}

/// Limits of a movable joint (URDF `<limit>`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lower position (rad or m); `-inf` for continuous joints.
    pub lower: f64,
    /// Upper position.
    pub upper: f64,
    /// Maximum effort (N m or N); `inf` if the URDF gives 0.
    pub effort: f64,
    /// Maximum velocity (rad/s or m/s); `inf` if the URDF gives 0.
    pub velocity: f64,
}

/// One joint of the tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Joint name.
    pub name: String,
    /// Kind.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Pose of the joint frame in the parent link's frame.
    pub origin: Isometry3<f64>,
    /// Axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Limits (movable joints).
    pub limits: Limits,
}

/// A URDF's kinematic tree.
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// Robot name.
    pub name: String,
    /// Link names.
    pub links: Vec<String>,
    /// Joints (URDF order).
    pub joints: Vec<Joint>,
    /// Index of the root link.
    pub root: usize,
    /// For each link, the joint whose child it is.
    parent_joint: Vec<Option<usize>>,
    /// What was not read (meshes, unsupported tags), for the user to see.
    pub warnings: Vec<String>,
}

/// A URDF that cannot give kinematics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}: {message}")]
pub struct UrdfError {
    /// The file.
    pub source_name: String,
    /// What was wrong.
    pub message: String,
}

fn v3(v: &urdf_rs::Vec3) -> Vector3<f64> {
    Vector3::new(v.0[0], v.0[1], v.0[2])
}

/// URDF `<origin xyz rpy>` as an isometry.
pub fn origin_to_isometry(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

impl RobotModel {
    /// Reads a URDF file. Mesh files are checked relative to the URDF's folder only to warn.
    pub fn from_urdf_file(path: &Path) -> Result<Self, UrdfError> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| UrdfError { source_name: name.clone(), message: format!("cannot read: {e}") })?;
        Self::from_urdf_str(&text, &name, path.parent())
    }

    /// Parses URDF text; `base_dir` (if any) is where relative mesh paths are looked for.
    pub fn from_urdf_str(text: &str, source: &str, base_dir: Option<&Path>) -> Result<Self, UrdfError> {
        let err = |message: String| UrdfError { source_name: source.to_string(), message };
        let robot = urdf_rs::read_from_string(text).map_err(|e| err(format!("not a valid URDF: {e}")))?;
        let mut warnings = Vec::new();
        let links: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        let index: HashMap<&str, usize> = links.iter().enumerate().map(|(i, l)| (l.as_str(), i)).collect();
        if links.is_empty() {
            return Err(err("the URDF has no links".into()));
        }
        for l in &robot.links {
            let geoms = l.visual.iter().map(|v| &v.geometry).chain(l.collision.iter().map(|c| &c.geometry));
            for g in geoms {
                if let urdf_rs::Geometry::Mesh { filename, .. } = g {
                    let missing = if filename.starts_with("package://") {
                        " (package:// paths are not resolved)".to_string()
                    } else {
                        let p = filename.strip_prefix("file://").unwrap_or(filename);
                        let full = base_dir.map(|b| b.join(p)).unwrap_or_else(|| Path::new(p).to_path_buf());
                        if full.exists() { String::new() } else { " (file not found)".into() }
                    };
                    warnings.push(format!("link {:?}: mesh {filename:?} not loaded{missing}; kinematics do not need it", l.name));
                }
            }
        }
        let mut joints = Vec::new();
        let mut parent_joint = vec![None; links.len()];
        for j in &robot.joints {
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    warnings.push(format!("joint {:?}: type {other:?} is not supported; treated as fixed", j.name));
                    JointKind::Fixed
                }
            };
            if j.mimic.is_some() {
                warnings.push(format!("joint {:?}: <mimic> is ignored; the joint is independent", j.name));
            }
            let parent = *index
                .get(j.parent.link.as_str())
                .ok_or_else(|| err(format!("joint {:?}: parent link {:?} does not exist", j.name, j.parent.link)))?;
            let child = *index
                .get(j.child.link.as_str())
                .ok_or_else(|| err(format!("joint {:?}: child link {:?} does not exist", j.name, j.child.link)))?;
            if parent_joint[child].is_some() {
                return Err(err(format!("link {:?} is the child of two joints", j.child.link)));
            }
            let axis_v = v3(&j.axis.xyz);
            let axis = if kind == JointKind::Fixed {
                Vector3::z_axis()
            } else {
                Unit::try_new(axis_v, 1e-12).ok_or_else(|| err(format!("joint {:?}: axis {:?} has zero length", j.name, j.axis.xyz.0)))?
            };
            let lim = &j.limit;
            let limits = match kind {
                JointKind::Continuous | JointKind::Fixed => Limits {
                    lower: f64::NEG_INFINITY,
                    upper: f64::INFINITY,
                    effort: if lim.effort > 0.0 { lim.effort } else { f64::INFINITY },
                    velocity: if lim.velocity > 0.0 { lim.velocity } else { f64::INFINITY },
                },
                _ => {
                    if lim.lower > lim.upper {
                        return Err(err(format!("joint {:?}: lower limit {} is above upper limit {}", j.name, lim.lower, lim.upper)));
                    }
                    Limits {
                        lower: lim.lower,
                        upper: lim.upper,
                        effort: if lim.effort > 0.0 { lim.effort } else { f64::INFINITY },
                        velocity: if lim.velocity > 0.0 { lim.velocity } else { f64::INFINITY },
                    }
                }
            };
            parent_joint[child] = Some(joints.len());
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent,
                child,
                origin: origin_to_isometry(j.origin.xyz.0, j.origin.rpy.0),
                axis,
                limits,
            });
        }
        let roots: Vec<usize> = (0..links.len()).filter(|&l| parent_joint[l].is_none()).collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots.iter().map(|&r| links[r].as_str()).collect();
            return Err(err(format!("the URDF must be one tree with one root link; roots: {names:?}")));
        }
        // cycles: walking up from every link must reach the root
        for l in 0..links.len() {
            let mut cur = l;
            let mut steps = 0;
            while let Some(j) = parent_joint[cur] {
                cur = joints[j].parent;
                steps += 1;
                if steps > links.len() {
                    return Err(err(format!("the joints form a cycle through link {:?}", links[l])));
                }
            }
        }
        Ok(RobotModel { name: robot.name, links, joints, root: roots[0], parent_joint, warnings })
    }

    /// Index of a link by name.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l == name)
    }

    /// Index of a joint by name.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The chain from the root to `link`: every joint on the path, root first.
    pub fn chain(&self, link: &str) -> Result<Chain, String> {
        let Some(mut cur) = self.link(link) else {
            return Err(format!("no link {link:?}; links are {}", self.links.join(", ")));
        };
        let mut path = Vec::new();
        while let Some(j) = self.parent_joint[cur] {
            path.push(self.joints[j].clone());
            cur = self.joints[j].parent;
        }
        path.reverse();
        Ok(Chain::new(path))
    }

    /// Movable joints, URDF order.
    pub fn movable_joints(&self) -> Vec<usize> {
        (0..self.joints.len()).filter(|&j| self.joints[j].kind != JointKind::Fixed).collect()
    }

    /// Poses of every link in the root frame, for joint positions given per joint index
    /// (`q[j]`; ignored for fixed joints).
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        assert_eq!(q.len(), self.joints.len());
        let mut poses: Vec<Option<Isometry3<f64>>> = vec![None; self.links.len()];
        poses[self.root] = Some(Isometry3::identity());
        // joints may be listed in any order: resolve parents first
        let mut done = 0;
        while done < self.links.len() - 1 {
            let before = done;
            for (j, jt) in self.joints.iter().enumerate() {
                if poses[jt.child].is_none()
                    && let Some(p) = poses[jt.parent]
                {
                    poses[jt.child] = Some(p * jt.origin * joint_motion(jt, q[j]));
                    done += 1;
                }
            }
            if done == before {
                break;
            }
        }
        poses.into_iter().map(|p| p.unwrap_or_else(Isometry3::identity)).collect()
    }
}

/// The motion of a joint at position `q`, in its own frame.
pub fn joint_motion(j: &Joint, q: f64) -> Isometry3<f64> {
    match j.kind {
        JointKind::Revolute | JointKind::Continuous => {
            Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&j.axis, q))
        }
        JointKind::Prismatic => Isometry3::from_parts(Translation3::from(j.axis.into_inner() * q), UnitQuaternion::identity()),
        JointKind::Fixed => Isometry3::identity(),
    }
}

/// A serial chain from the root to a link; its variables are the movable joints on the path,
/// root first (URDF order along the path).
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// Every joint on the path, fixed ones included.
    pub joints: Vec<Joint>,
    /// Indices into `joints` of the movable ones, in variable order.
    pub movable: Vec<usize>,
}

/// Options of [`Chain::inverse`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Damping `λ` of `J^T (J J^T + λ² I)^-1`.
    pub damping: f64,
    /// Largest joint step per iteration (rad or m).
    pub max_step: f64,
    /// Iterations at most.
    pub max_iter: usize,
    /// Position tolerance (m).
    pub tol_position: f64,
    /// Orientation tolerance (rad).
    pub tol_rotation: f64,
    /// Weight of the orientation error relative to position (m per rad).
    pub rotation_weight: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions { damping: 0.05, max_step: 0.2, max_iter: 500, tol_position: 1e-4, tol_rotation: 1e-3, rotation_weight: 0.3 }
    }
}

/// What [`Chain::inverse`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint positions (within limits).
    pub q: DVector<f64>,
    /// Remaining position error (m).
    pub position_error: f64,
    /// Remaining orientation error (rad; 0 if no orientation was asked for).
    pub rotation_error: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Whether both tolerances were met.
    pub converged: bool,
}

impl Chain {
    fn new(joints: Vec<Joint>) -> Self {
        let movable = (0..joints.len()).filter(|&i| joints[i].kind != JointKind::Fixed).collect();
        Chain { joints, movable }
    }

    /// Number of variables (movable joints).
    pub fn dof(&self) -> usize {
        self.movable.len()
    }

    /// Names of the variables.
    pub fn joint_names(&self) -> Vec<String> {
        self.movable.iter().map(|&i| self.joints[i].name.clone()).collect()
    }

    /// Limits of the variables.
    pub fn limits(&self) -> Vec<Limits> {
        self.movable.iter().map(|&i| self.joints[i].limits).collect()
    }

    fn check(&self, q: &[f64]) {
        assert_eq!(q.len(), self.dof(), "chain has {} movable joints, got {} positions", self.dof(), q.len());
    }

    /// Forward kinematics: the pose of the chain's last link in the root frame.
    pub fn forward(&self, q: &[f64]) -> Isometry3<f64> {
        self.check(q);
        let mut t = Isometry3::identity();
        let mut v = 0;
        for j in &self.joints {
            let qi = if j.kind == JointKind::Fixed {
                0.0
            } else {
                v += 1;
                q[v - 1]
            };
            t = t * j.origin * joint_motion(j, qi);
        }
        t
    }

    /// Geometric Jacobian of the last link's origin in the root frame: rows 0..3 linear velocity,
    /// rows 3..6 angular velocity, one column per variable.
    pub fn jacobian(&self, q: &[f64]) -> Matrix6xX<f64> {
        self.check(q);
        let mut t = Isometry3::identity();
        let mut axes = Vec::with_capacity(self.dof());
        let mut v = 0;
        for j in &self.joints {
            let frame = t * j.origin;
            if j.kind == JointKind::Fixed {
                t = frame;
                continue;
            }
            let axis_w = frame.rotation * j.axis.into_inner();
            axes.push((j.kind, axis_w, frame.translation.vector));
            t = frame * joint_motion(j, q[v]);
            v += 1;
        }
        let p_end = t.translation.vector;
        let mut jac = Matrix6xX::zeros(self.dof());
        for (c, (kind, a, p)) in axes.into_iter().enumerate() {
            let col = match kind {
                JointKind::Prismatic => Vector6::new(a.x, a.y, a.z, 0.0, 0.0, 0.0),
                _ => {
                    let lin = a.cross(&(p_end - p));
                    Vector6::new(lin.x, lin.y, lin.z, a.x, a.y, a.z)
                }
            };
            jac.set_column(c, &col);
        }
        jac
    }

    /// Damped-least-squares inverse kinematics from `q0` to a target position and, if given,
    /// orientation; every iterate is clamped to the joint limits.
    pub fn inverse(
        &self,
        target_position: &Vector3<f64>,
        target_rotation: Option<&UnitQuaternion<f64>>,
        q0: &[f64],
        opts: &IkOptions,
    ) -> IkSolution {
        self.check(q0);
        let lim = self.limits();
        let n = self.dof();
        let mut q = DVector::from_iterator(n, q0.iter().enumerate().map(|(i, v)| v.clamp(lim[i].lower, lim[i].upper)));
        let rows = if target_rotation.is_some() { 6 } else { 3 };
        let mut it = 0;
        loop {
            let pose = self.forward(q.as_slice());
            let ep = target_position - pose.translation.vector;
            let er = target_rotation.map(|r| (r * pose.rotation.inverse()).scaled_axis()).unwrap_or_else(Vector3::zeros);
            let (pe, re) = (ep.norm(), er.norm());
            let converged = pe <= opts.tol_position && re <= opts.tol_rotation;
            if converged || it >= opts.max_iter {
                return IkSolution { q, position_error: pe, rotation_error: re, iterations: it, converged };
            }
            let jfull = self.jacobian(q.as_slice());
            let mut j = DMatrix::zeros(rows, n);
            let mut e = DVector::zeros(rows);
            for c in 0..n {
                for r in 0..3 {
                    j[(r, c)] = jfull[(r, c)];
                }
                if rows == 6 {
                    for r in 0..3 {
                        j[(3 + r, c)] = opts.rotation_weight * jfull[(3 + r, c)];
                    }
                }
            }
            for r in 0..3 {
                e[r] = ep[r];
                if rows == 6 {
                    e[3 + r] = opts.rotation_weight * er[r];
                }
            }
            let mut a = &j * j.transpose();
            for i in 0..rows {
                a[(i, i)] += opts.damping * opts.damping;
            }
            let Some(ch) = a.cholesky() else {
                return IkSolution { q, position_error: pe, rotation_error: re, iterations: it, converged: false };
            };
            let mut dq = j.transpose() * ch.solve(&e);
            let big = dq.amax();
            if big > opts.max_step {
                dq *= opts.max_step / big;
            }
            q += dq;
            for i in 0..n {
                q[i] = q[i].clamp(lim[i].lower, lim[i].upper);
            }
            it += 1;
        }
    }
}

/// A pose as `position` and `quaternion` `[x, y, z, w]` with `w >= 0`.
pub fn pose_arrays(p: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    ([t.x, t.y, t.z], [s * q.i, s * q.j, s * q.k, s * q.w])
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLANAR: &str = r#"<robot name="planar">
      <link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="tipj" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.3 0 0" rpy="0 0 1.5707963267948966"/></joint>
    </robot>"#;

    #[test]
    fn planar_two_link_fk_matches_the_closed_form() {
        let m = RobotModel::from_urdf_str(PLANAR, "planar", None).unwrap();
        let c = m.chain("tip").unwrap();
        assert_eq!(c.joint_names(), vec!["j1", "j2"]);
        for (a, b) in [(0.0, 0.0), (0.3, -1.1), (2.0, 0.7)] {
            let p = c.forward(&[a, b]);
            let x = 0.5 * f64::cos(a) + 0.3 * f64::cos(a + b);
            let y = 0.5 * f64::sin(a) + 0.3 * f64::sin(a + b);
            assert!((p.translation.vector - Vector3::new(x, y, 0.1)).norm() < 1e-12);
            let yaw = p.rotation.euler_angles().2;
            let expect =
                (a + b + std::f64::consts::FRAC_PI_2 + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
            assert!((yaw - expect).abs() < 1e-12, "{yaw} vs {expect}");
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = RobotModel::from_urdf_str(PLANAR, "planar", None).unwrap();
        let c = m.chain("tip").unwrap();
        let q = [0.4, -0.9];
        let j = c.jacobian(&q);
        let h = 1e-7;
        for k in 0..2 {
            let mut qp = q;
            qp[k] += h;
            let d = (c.forward(&qp).translation.vector - c.forward(&q).translation.vector) / h;
            for r in 0..3 {
                assert!((j[(r, k)] - d[r]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn ik_reaches_a_reachable_point_and_respects_limits() {
        let m = RobotModel::from_urdf_str(PLANAR, "planar", None).unwrap();
        let c = m.chain("tip").unwrap();
        let target = c.forward(&[0.8, 1.2]).translation.vector;
        let s = c.inverse(&target, None, &[0.0, 0.1], &IkOptions::default());
        assert!(s.converged && s.position_error < 1e-4, "{s:?}");
        // unreachable: 2 m away; stays within limits and reports not converged
        let s = c.inverse(&Vector3::new(2.0, 0.0, 0.1), None, &[0.0, 0.0], &IkOptions::default());
        assert!(!s.converged);
        assert!(s.q.iter().all(|v| (-3.0..=3.0).contains(v)));
    }

    #[test]
    fn bad_urdfs_are_errors_and_meshes_are_warnings() {
        let e = RobotModel::from_urdf_str("<robot name='x'><link name='a'/><link name='b'/></robot>", "two.urdf", None).unwrap_err();
        assert!(e.to_string().contains("one root link"), "{e}");
        let e = RobotModel::from_urdf_str("<robot", "bad.urdf", None).unwrap_err();
        assert!(e.to_string().starts_with("bad.urdf: not a valid URDF"), "{e}");
        let with_mesh = r#"<robot name="m"><link name="a"><visual><geometry><mesh filename="package://x/a.dae"/></geometry></visual></link>
          <link name="b"><collision><geometry><mesh filename="nothere.stl"/></geometry></collision></link>
          <joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/></joint></robot>"#;
        let m = RobotModel::from_urdf_str(with_mesh, "m.urdf", Some(Path::new("/nonexistent"))).unwrap();
        assert_eq!(m.warnings.len(), 2);
        assert!(m.warnings[1].contains("file not found"));
        let c = m.chain("b").unwrap();
        assert_eq!(c.dof(), 1);
        let p = c.forward(&[1.0]);
        assert!((p.rotation.angle() - 1.0).abs() < 1e-12);
        assert!(m.chain("zz").unwrap_err().contains("no link \"zz\""));
    }
}
