//! The physics fidelity arm: the robot from its URDF as a rapier3d multibody on a fixed base,
//! stepped at 1 kHz, tracking commanded joint trajectories with joint-space impedance (PD)
//! control whose torque is capped at the URDF's effort limits.
//!
//! The arm (the chain to the hand) is a reduced-coordinate multibody, so joints cannot drift
//! apart; the hand's links ride on the last arm link (their masses lumped onto it) and its
//! finger joints are kinematically driven: they follow their commands exactly. That is the
//! lighter hand model that keeps 1 kHz well faster than real time (measured: see
//! `benches/sim.rs`). Contacts between the robot's own links are off.

use std::collections::HashMap;

use aip_core::kinematics::{JointKind, RobotModel};
use aip_msgs::RobotCommand;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use aip_cell::trajectory::ArmJoint;

use crate::arm::{Progress, Tracker};

/// Impedance gains of the arm's joint controllers (N m / rad and N m s / rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Stiffness.
    pub stiffness: f64,
    /// Damping.
    pub damping: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Gains { stiffness: 4000.0, damping: 150.0 }
    }
}

fn v(x: &Vector3<f64>) -> Vector {
    Vector::new(x.x as f32, x.y as f32, x.z as f32)
}

fn pose(p: &Isometry3<f64>) -> Pose {
    let q = p.rotation.quaternion();
    Pose::from_parts(v(&p.translation.vector), Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize())
}

/// Rotation taking the x axis onto `axis` (rapier's revolute joints turn about their frame's x).
fn x_to(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI))
}

/// Collision groups: the robot's links, the table, the parts.
const ROBOT: Group = Group::GROUP_1;
const TABLE: Group = Group::GROUP_2;
const PARTS: Group = Group::GROUP_3;

/// Shapes of the toolbox's parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartShape {
    /// A 20 x 15 x 0.5 cm plate, 300 g.
    Plate,
    /// A 4 cm screw, 8 mm across, 10 g.
    Screw,
}

struct PartBody {
    body: RigidBodyHandle,
    joint: Option<ImpulseJointHandle>,
}

/// A rapier collider for a URDF primitive, with the rotation that aligns rapier's shape axis
/// (cylinders and capsules along y) with URDF's (along z). A cylinder at least as long as it is
/// wide becomes its inscribed capsule (below). Meshes have no collider (the link keeps its mass).
fn collider_of(g: &urdf_rs::Geometry) -> Option<(ColliderBuilder, Pose)> {
    let along_z = Pose::from_rotation(Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2));
    match g {
        urdf_rs::Geometry::Box { size } => {
            Some((ColliderBuilder::cuboid(size.0[0] as f32 / 2.0, size.0[1] as f32 / 2.0, size.0[2] as f32 / 2.0), Pose::IDENTITY))
        }
        // an elongated cylinder (a link) becomes the capsule inscribed in it: same radius and
        // length, the rim rounded off. parry computes a cylinder's bounding box from six support
        // points and a capsule's in closed form; rapier updates the box of every moving collider
        // at every step, and with the arm's cylinders that was 7 % of `aip cell`'s CPU (perf).
        // A flat one (a flange, a disc) keeps its shape: its inscribed capsule would be a ball.
        urdf_rs::Geometry::Cylinder { radius, length } if *length >= 2.0 * *radius => {
            let (r, half) = (*radius as f32, *length as f32 / 2.0);
            Some((ColliderBuilder::capsule_y(half - r, r), along_z))
        }
        urdf_rs::Geometry::Cylinder { radius, length } => Some((ColliderBuilder::cylinder(*length as f32 / 2.0, *radius as f32), along_z)),
        urdf_rs::Geometry::Capsule { radius, length } => Some((ColliderBuilder::capsule_y(*length as f32 / 2.0, *radius as f32), along_z)),
        urdf_rs::Geometry::Sphere { radius } => Some((ColliderBuilder::ball(*radius as f32), Pose::IDENTITY)),
        urdf_rs::Geometry::Mesh { .. } => None,
    }
}

struct ArmLink {
    joint_index: usize,
    body: RigidBodyHandle,
    handle: MultibodyJointHandle,
}

/// The physics arm.
pub struct PhysicsArm {
    /// Every movable joint of the URDF, URDF order.
    pub joints: Vec<ArmJoint>,
    /// Measured positions (arm joints from the multibody; finger joints as commanded).
    pub q: Vec<f64>,
    /// Measured velocities.
    pub qdot: Vec<f64>,
    /// Desired positions (the controller's set point).
    pub q_desired: Vec<f64>,
    gains: Gains,
    world: PhysicsWorld,
    arm: Vec<ArmLink>,
    hand: Vec<usize>,
    tip: RigidBodyHandle,
    parts: Vec<PartBody>,
    tracker: Tracker,
    dt: f64,
    /// Consecutive steps the arm has been still with nothing to do ([`PhysicsArm::step`]).
    still_steps: u32,
    /// Something changed since the last step (a command, the hand, a part): step physics.
    disturbed: bool,
    /// Whether a still arm's steps may be skipped ([`PhysicsArm::set_skip_at_rest`]).
    skip_at_rest: bool,
    /// Steps whose physics was skipped (the arm at rest).
    skipped: u64,
    /// The arm's joint positions and velocities and the poses of the parts in the hand after
    /// the last solved step, to tell a step that changed nothing; and the buffer the next
    /// step's are read into.
    last_state: Vec<f32>,
    state: Vec<f32>,
}

/// Steps the arm's state must have come out of the solver unchanged, with no command, before
/// its physics is skipped ([`PhysicsArm::set_skip_at_rest`]).
pub const REST_STEPS: u32 = 100;

/// Solver iterations per 1 ms step (rapier's substeps; its default is 4). At 1 kHz one is
/// enough for a position-controlled arm: holding HOME under gravity 7.64e-3 rad off (4: 7.57e-3),
/// worst tracking error of a pre-grasp 9.89e-3 rad (4: 9.71e-3), the carried plate stays in the
/// hand, the cell's Table 1 unchanged; the step takes 14 us instead of 37 (`cargo bench -p
/// aip-arm-sim --bench rtf`, `docs/performance.md`). [`PhysicsArm::set_solver_iterations`]
/// changes it for a stiffer or heavier robot.
pub const SOLVER_ITERATIONS: usize = 1;

impl PhysicsArm {
    /// Sets the solver iterations per step (at least 1; see [`SOLVER_ITERATIONS`]).
    pub fn set_solver_iterations(&mut self, n: usize) {
        self.world.integration_parameters.num_solver_iterations = n.max(1);
    }

    /// Builds the arm from `model` and the URDF text (for the links' inertials), the chain to
    /// `tip` being the multibody; every other movable joint is kinematically driven. `q0` (per
    /// movable joint, URDF order) is where it starts.
    pub fn new(model: &RobotModel, urdf: &str, tip: &str, q0: &[f64], gains: Gains, dt: f64) -> Result<Self, String> {
        let robot = urdf_rs_inertials(urdf)?;
        let movable = model.movable_joints();
        if q0.len() != movable.len() {
            return Err(format!("{} start positions for {} movable joints", q0.len(), movable.len()));
        }
        let chain = model.chain(tip)?;
        let chain_names = chain.joint_names();
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = dt as f32;
        world.integration_parameters.num_solver_iterations = SOLVER_ITERATIONS;

        // links of the arm chain, and which links ride on which arm body
        let mut body_of_link: HashMap<usize, RigidBodyHandle> = HashMap::new();
        let root = world.insert_body(RigidBodyBuilder::fixed().build());
        body_of_link.insert(model.root, root);
        let poses = {
            let mut qj = vec![0.0; model.joints.len()];
            for (k, &j) in movable.iter().enumerate() {
                qj[j] = q0[k];
            }
            model.link_poses(&qj)
        };
        let mut arm = Vec::new();
        let mut parent_body = root;
        for jt in &chain.joints {
            let j = model.joint(&jt.name).unwrap();
            let child_pose = poses[jt.child];
            if jt.kind == JointKind::Fixed {
                body_of_link.insert(jt.child, parent_body);
                continue;
            }
            if jt.kind == JointKind::Prismatic {
                return Err(format!("joint {:?}: prismatic joints in the arm chain are not supported by the physics mode", jt.name));
            }
            let body = world.insert_body(RigidBodyBuilder::dynamic().pose(pose(&child_pose)).build());
            body_of_link.insert(jt.child, body);
            let lim = jt.limits;
            let align = x_to(&jt.axis.into_inner());
            let frame1 = jt.origin * Isometry3::from_parts(Default::default(), align);
            let frame2 = Isometry3::from_parts(Default::default(), align);
            let k = movable.iter().position(|&m| m == j).unwrap();
            let mut builder = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(pose(&frame1))
                .local_frame2(pose(&frame2))
                .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                .motor_position(JointAxis::AngX, q0[k] as f32, gains.stiffness as f32, gains.damping as f32);
            if lim.effort.is_finite() {
                builder = builder.motor_max_force(JointAxis::AngX, lim.effort as f32);
            }
            if lim.lower.is_finite() && lim.upper.is_finite() {
                builder = builder.limits(JointAxis::AngX, [lim.lower as f32, lim.upper as f32]);
            }
            let handle = world
                .insert_multibody_joint(parent_body, body, builder.build())
                .ok_or_else(|| format!("joint {:?}: rapier refused the multibody joint", jt.name))?;
            arm.push(ArmLink { joint_index: k, body, handle });
            parent_body = body;
        }
        // multibody joints are inserted at coordinate 0: put them at q0 and move the bodies there
        if let Some(first) = arm.first() {
            let mut disp = vec![0.0f32; 0];
            if let Some((mb, _)) = world.multibody_joints.get(first.handle) {
                disp = vec![0.0; mb.ndofs()];
                for a in &arm {
                    let (_, link_id) = world.multibody_joints.get(a.handle).unwrap();
                    let link = mb.link(link_id).unwrap();
                    disp[link.assembly_id()] = q0[a.joint_index] as f32 - link.joint().coords()[3];
                }
            }
            if let Some((mb, _)) = world.multibody_joints.get_mut(first.handle) {
                mb.apply_displacements(&disp);
                mb.forward_kinematics(&world.bodies, false);
                mb.update_rigid_bodies(&mut world.bodies, false);
            }
        }
        // every other link rides on the body of its nearest arm ancestor
        let tip_body = parent_body;
        for l in 0..model.links.len() {
            if body_of_link.contains_key(&l) {
                continue;
            }
            body_of_link.insert(l, tip_body_for(model, l, &body_of_link).unwrap_or(tip_body));
        }
        // mass properties: each link's inertial, expressed in its body's frame
        for (l, name) in model.links.iter().enumerate() {
            let Some(inertial) = robot.get(name) else { continue };
            if inertial.mass <= 0.0 {
                continue;
            }
            let body = body_of_link[&l];
            let body_pose = world.bodies[body].position();
            let link_pose = pose(&poses[l]);
            let rel = body_pose.inverse() * link_pose * pose(&inertial.origin);
            let i = &inertial.inertia;
            let m3 = Matrix::from_cols_array(&[
                i[0] as f32,
                i[1] as f32,
                i[2] as f32,
                i[1] as f32,
                i[3] as f32,
                i[4] as f32,
                i[2] as f32,
                i[4] as f32,
                i[5] as f32,
            ]);
            let rot = Matrix::from_quat(rel.rotation);
            let inertia_body = rot * m3 * rot.transpose();
            let mp = MassProperties::with_inertia_matrix(rel.translation, inertial.mass as f32, inertia_body);
            let mut props = world.bodies[body].mass_properties().local_mprops;
            props += mp;
            world.bodies[body].set_additional_mass_properties(props, true);
        }
        if let Some(mb) = arm.first().and_then(|a| world.multibody_joints.get_mut(a.handle)).map(|(mb, _)| mb) {
            mb.set_self_contacts_enabled(false);
        }
        let hand: Vec<usize> = (0..movable.len()).filter(|k| !chain_names.contains(&model.joints[movable[*k]].name)).collect();
        let joints: Vec<ArmJoint> =
            movable.iter().map(|&j| ArmJoint { name: model.joints[j].name.clone(), limits: model.joints[j].limits }).collect();
        let n = joints.len();
        // collision shapes of the robot (contacts with the table only; none between its links)
        let urdf_robot = urdf_rs::read_from_string(urdf).map_err(|e| format!("not a valid URDF: {e}"))?;
        for l in &urdf_robot.links {
            let Some(li) = model.link(&l.name) else { continue };
            let body = body_of_link[&li];
            let body_pose = *world.bodies[body].position();
            for c in &l.collision {
                let Some(shape) = collider_of(&c.geometry) else { continue };
                let origin = aip_core::kinematics::origin_to_isometry(c.origin.xyz.0, c.origin.rpy.0);
                let rel = body_pose.inverse() * pose(&poses[li]) * pose(&origin) * shape.1;
                let col = shape
                    .0
                    .density(0.0)
                    .position(rel)
                    .collision_groups(InteractionGroups::new(ROBOT, TABLE, InteractionTestMode::And))
                    .build();
                world.insert_collider(col, Some(body));
            }
        }
        // the table top at z = 0
        let table = world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.02)).build());
        let table_groups = InteractionGroups::new(TABLE, ROBOT | PARTS, InteractionTestMode::And);
        world.insert_collider(ColliderBuilder::cuboid(1.5, 1.5, 0.02).collision_groups(table_groups).build(), Some(table));
        let mut s = PhysicsArm {
            joints,
            q: q0.to_vec(),
            qdot: vec![0.0; n],
            q_desired: q0.to_vec(),
            gains,
            world,
            arm,
            hand,
            tip: tip_body,
            parts: vec![],
            tracker: Tracker::default(),
            dt,
            still_steps: 0,
            disturbed: true,
            skip_at_rest: true,
            skipped: 0,
            last_state: vec![],
            state: vec![],
        };
        s.read_state();
        Ok(s)
    }

    fn read_state(&mut self) {
        for a in &self.arm {
            if let Some((mb, link_id)) = self.world.multibody_joints.get(a.handle) {
                let link = mb.link(link_id).unwrap();
                self.q[a.joint_index] = link.joint().coords()[3] as f64;
                let v = mb.joint_velocity(link);
                self.qdot[a.joint_index] = v.get(0).copied().unwrap_or(0.0) as f64;
            }
        }
    }

    /// Accepts a valid command starting where the arm is; otherwise rejects it and holds.
    pub fn command(&mut self, cmd: RobotCommand) -> Result<(), String> {
        self.disturbed = true;
        self.tracker.accept(&self.joints, &self.q, cmd)
    }

    /// The running command's id and revision.
    pub fn active(&self) -> Option<(u64, u32)> {
        self.tracker.active()
    }

    /// Stops the running command: the arm holds the position it has reached.
    pub fn abort(&mut self) -> Option<RobotCommand> {
        self.disturbed = true;
        self.q_desired = self.q.clone();
        self.tracker.abort()
    }

    /// Sets a finger joint directly (kinematically driven); arm joints are left to the
    /// controller (this is a no-op for them).
    pub fn set_joint(&mut self, index: usize, value: f64) {
        if self.hand.contains(&index) {
            let l = self.joints[index].limits;
            let q = value.clamp(l.lower, l.upper);
            self.disturbed |= q != self.q_desired[index];
            self.q_desired[index] = q;
            self.q[index] = q;
        }
    }

    /// Whether the physics of an arm at rest is skipped (default on). Holding a posture, the
    /// solver reaches a fixed point: after about half a second of holding HOME every joint's
    /// position and velocity come out of each step bit for bit as they went in. Once that has
    /// held for [`REST_STEPS`] steps with no command running and nothing else changed (the
    /// set point, the hand, a part moved, grasped or let go), a step leaves the world as it is
    /// instead of solving it again: what the cell sees is the same. Anything that changes the
    /// world makes the next step solved again. Off, every step is solved, as a reference.
    pub fn set_skip_at_rest(&mut self, on: bool) {
        self.skip_at_rest = on;
        self.disturbed = true;
    }

    /// Steps whose physics was skipped because the arm was at rest.
    pub fn skipped_steps(&self) -> u64 {
        self.skipped
    }

    /// Advances one physics step to cell time `now`.
    pub fn step(&mut self, now: f64) -> Progress {
        let before = self.q_desired.clone();
        let p = self.tracker.desired(now, &mut self.q_desired);
        let idle = matches!(p, Progress::Idle) && before == self.q_desired && !std::mem::take(&mut self.disturbed);
        if !idle {
            self.still_steps = 0;
        }
        if self.skip_at_rest && idle && self.still_steps >= REST_STEPS {
            self.skipped += 1;
            return p;
        }
        for a in &self.arm {
            let k = a.joint_index;
            let vd = (self.q_desired[k] - before[k]) / self.dt;
            if let Some((mb, link_id)) = self.world.multibody_joints.get_mut(a.handle) {
                let link = mb.link_mut(link_id).unwrap();
                link.joint.data.set_motor(
                    JointAxis::AngX,
                    self.q_desired[k] as f32,
                    vd as f32,
                    self.gains.stiffness as f32,
                    self.gains.damping as f32,
                );
            }
        }
        for &k in &self.hand {
            self.qdot[k] = (self.q_desired[k] - self.q[k]) / self.dt;
            self.q[k] = self.q_desired[k];
        }
        if let Some(a) = self.arm.first() {
            self.world.wake_up(a.body, true);
        }
        self.world.step();
        self.read_state();
        let mut state = std::mem::take(&mut self.state);
        self.state_bits(&mut state);
        if idle && state == self.last_state {
            self.still_steps = self.still_steps.saturating_add(1);
        } else {
            self.still_steps = 0;
        }
        self.state = std::mem::replace(&mut self.last_state, state);
        p
    }

    /// The arm's joint positions and velocities as the solver holds them, and the poses of the
    /// parts in the hand, into `s` (its previous content dropped).
    fn state_bits(&self, s: &mut Vec<f32>) {
        s.clear();
        for a in &self.arm {
            if let Some((mb, link_id)) = self.world.multibody_joints.get(a.handle) {
                let link = mb.link(link_id).unwrap();
                s.push(link.joint().coords()[3]);
                s.push(mb.joint_velocity(link).get(0).copied().unwrap_or(0.0));
            }
        }
        for p in self.parts.iter().filter(|p| p.joint.is_some()) {
            let b = &self.world.bodies[p.body];
            let (t, r) = (b.translation(), b.rotation());
            s.extend([t.x, t.y, t.z, r.x, r.y, r.z, r.w]);
        }
    }

    /// Adds a part held by its station's fixture at `at` (kinematic until grasped); returns its
    /// index.
    pub fn add_part(&mut self, shape: PartShape, at: &Vector3<f64>) -> usize {
        let body = self.world.insert_body(RigidBodyBuilder::kinematic_position_based().translation(v(at)).build());
        let (builder, mass) = match shape {
            PartShape::Plate => (ColliderBuilder::cuboid(0.10, 0.075, 0.0025), 0.3),
            PartShape::Screw => (ColliderBuilder::cylinder(0.02, 0.004), 0.01),
        };
        let col = builder.mass(mass).collision_groups(InteractionGroups::new(PARTS, TABLE, InteractionTestMode::And)).build();
        self.world.insert_collider(col, Some(body));
        self.parts.push(PartBody { body, joint: None });
        self.disturbed = true;
        self.parts.len() - 1
    }

    /// Position of a part.
    pub fn part_position(&self, part: usize) -> Vector3<f64> {
        let t = self.world.bodies[self.parts[part].body].translation();
        Vector3::new(t.x as f64, t.y as f64, t.z as f64)
    }

    /// Orientation of a part, quaternion `[x, y, z, w]`.
    pub fn part_rotation(&self, part: usize) -> [f64; 4] {
        let r = self.world.bodies[self.parts[part].body].rotation();
        [r.x as f64, r.y as f64, r.z as f64, r.w as f64]
    }

    /// The hand closes on a part: it becomes a dynamic body fixed to the hand (its mass now
    /// loads the arm).
    pub fn attach(&mut self, part: usize) {
        let pb = &self.parts[part];
        let tip_pose = *self.world.bodies[self.tip].position();
        let part_pose = *self.world.bodies[pb.body].position();
        let rel = tip_pose.inverse() * part_pose;
        self.world.bodies[pb.body].set_body_type(RigidBodyType::Dynamic, true);
        let joint = FixedJointBuilder::new().local_frame1(rel).local_frame2(Pose::IDENTITY).build();
        let h = self.world.insert_impulse_joint(self.tip, pb.body, joint);
        self.parts[part].joint = Some(h);
        self.disturbed = true;
    }

    /// The part leaves the hand and is held at `at` (by the human's hand or by its fixture).
    pub fn release_to(&mut self, part: usize, at: &Vector3<f64>) {
        if let Some(j) = self.parts[part].joint.take() {
            self.world.remove_impulse_joint(j);
        }
        let b = &mut self.world.bodies[self.parts[part].body];
        b.set_body_type(RigidBodyType::KinematicPositionBased, true);
        b.set_translation(v(at), true);
        b.set_next_kinematic_translation(v(at));
        self.disturbed = true;
    }

    /// Moves a held (kinematic) part to `at` by the next step.
    pub fn move_part(&mut self, part: usize, at: &Vector3<f64>) {
        let b = &mut self.world.bodies[self.parts[part].body];
        self.disturbed |= b.translation() != v(at);
        b.set_next_kinematic_translation(v(at));
    }

    /// World pose of the body carrying the chain's tip (the last arm link).
    pub fn tip_pose(&self) -> Option<Isometry3<f64>> {
        let b = self.arm.last()?.body;
        let p = self.world.bodies[b].position();
        let t = p.translation;
        let r = p.rotation;
        Some(Isometry3::from_parts(
            Vector3::new(t.x as f64, t.y as f64, t.z as f64).into(),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w as f64, r.x as f64, r.y as f64, r.z as f64)),
        ))
    }
}

fn tip_body_for(model: &RobotModel, link: usize, known: &HashMap<usize, RigidBodyHandle>) -> Option<RigidBodyHandle> {
    let mut cur = link;
    loop {
        let j = model.joints.iter().find(|j| j.child == cur)?;
        if let Some(b) = known.get(&j.parent) {
            return Some(*b);
        }
        cur = j.parent;
    }
}

/// A link's inertial from the URDF: mass, origin, and the inertia tensor's
/// `[ixx, ixy, ixz, iyy, iyz, izz]` about the centre of mass in the origin's frame.
struct Inertial {
    mass: f64,
    origin: Isometry3<f64>,
    inertia: [f64; 6],
}

fn urdf_rs_inertials(urdf: &str) -> Result<HashMap<String, Inertial>, String> {
    let robot = urdf_rs::read_from_string(urdf).map_err(|e| format!("not a valid URDF: {e}"))?;
    Ok(robot
        .links
        .iter()
        .map(|l| {
            let i = &l.inertial;
            let origin = aip_core::kinematics::origin_to_isometry(i.origin.xyz.0, i.origin.rpy.0);
            (
                l.name.clone(),
                Inertial {
                    mass: i.mass.value,
                    origin,
                    inertia: [i.inertia.ixx, i.inertia.ixy, i.inertia.ixz, i.inertia.iyy, i.inertia.iyz, i.inertia.izz],
                },
            )
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cylinder(radius: f64, length: f64) -> urdf_rs::Geometry {
        urdf_rs::Geometry::Cylinder { radius, length }
    }

    #[test]
    fn an_elongated_cylinder_becomes_its_inscribed_capsule_and_a_flat_one_stays() {
        let (link, pose) = collider_of(&cylinder(0.06, 0.2)).unwrap();
        let link = link.build();
        let capsule = link.shape().as_capsule().expect("a link's cylinder is a capsule");
        assert!((capsule.radius - 0.06).abs() < 1e-6);
        // end to end as long as the cylinder, along URDF's z
        let bb = link.shape().compute_aabb(&pose);
        assert!((bb.maxs.z - 0.1).abs() < 1e-6 && (bb.mins.z + 0.1).abs() < 1e-6, "{bb:?}");
        assert!((bb.maxs.x - 0.06).abs() < 1e-6 && (bb.maxs.y - 0.06).abs() < 1e-6, "{bb:?}");
        // a disc (a flange) keeps its shape: the capsule inscribed in it would be a ball
        let (disc, _) = collider_of(&cylinder(0.045, 0.02)).unwrap();
        assert!(disc.build().shape().as_cylinder().is_some());
    }
}
