//! The cell as a 3D scene in Foxglove's schemas (`aip_msgs::foxglove`), computed by the side
//! that owns the knowledge:
//!
//! - [`RobotState`] is the robot-state publisher (as ROS's `robot_state_publisher`): joint
//!   states in, the transform tree out, `world` → the URDF's root link → every link, by forward
//!   kinematics. It needs nothing but the URDF, so it serves a real robot as well.
//! - [`SceneBuilder`] adds the scene entities: the robot's links as their URDF collision shapes
//!   (frame-locked to the links), the table, the stations, every part where it is (from the
//!   simulator's `sim/scene`, or a perception node's), the human's wrist and hand, the handover
//!   point eq. (7) expects with its ±2σ ellipsoid (`primitives/handover_point`), the planned path
//!   of the grasp frame along the newest handover command, and a label of the current step,
//!   wanted / predicted / recognised part. Cell events become `foxglove.Log` lines.
//!
//! The same builder runs live (the primitives service publishes its output on `aip/{cell}/viz/*`)
//! and offline (`aip export foxglove`, `aip render` on a recording made without it), so both
//! give the same scene. Rates and entity ids are documented in `docs/formats.md`.

use std::collections::BTreeMap;

use aip_core::kinematics::{JointKind, RobotModel, joint_motion};
use aip_msgs::foxglove::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log, Pose, PosesInFrame, Quaternion,
    SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive, TextPrimitive, Time, Vector3 as FVec, deletion_type, line_type,
    log_level,
};
use aip_msgs::{
    ExecutiveEvent, ExecutiveEventKind, HandoverPoint, JointState, PartPlace, Prediction, Purpose, Recognition, RefusalCause, RobotCommand,
    SimEvent, SimEventKind, SimScene, TaskAction, WristSample,
};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::CellLayout;

/// The root frame of the scene (the cell frame: the robot's base at its origin, the table top
/// at z = 0, the human at +x).
pub const WORLD_FRAME: &str = "world";
/// Default rate of `viz/tf` (Hz): one `foxglove.FrameTransforms` per joint-state sample, at most
/// this often.
pub const TF_RATE_HZ: f64 = 20.0;
/// Default rate of the moving entities on `viz/scene` (Hz).
pub const SCENE_RATE_HZ: f64 = 10.0;
/// The entities that do not move (robot links, table, stations) are sent again this often
/// (cell s), so that a viewer that joins late gets them.
pub const STATIC_EVERY_S: f64 = 2.0;
/// The handover ellipsoid's semi-axes are this many posterior standard deviations.
pub const ELLIPSOID_SIGMAS: f64 = 2.0;
/// The smallest semi-axis drawn (m), so that a near-certain point stays visible.
pub const MIN_SEMI_AXIS_M: f64 = 0.004;

/// The planned path is drawn with at most this many poses (evenly taken from the command).
pub const PATH_POSES: usize = 40;
/// A re-conditioned handover path is sent again at most this often (cell s).
pub const PATH_EVERY_S: f64 = 0.25;

/// Entity id of the table.
pub const TABLE_ID: &str = "table";

/// Entity id of the text label (`aip render` shows it as the title line).
pub const LABEL_ID: &str = "label";

const ARM_COLOR: Color = Color::rgb8(236, 120, 36);
const HAND_COLOR: Color = Color::rgb8(90, 96, 110);
const TABLE_COLOR: Color = Color::rgb8(196, 170, 132);
const FIXTURE_COLOR: Color = Color::rgb8(120, 120, 128);
const SKIN_COLOR: Color = Color::rgb8(232, 182, 150);
const SLEEVE_COLOR: Color = Color::rgb8(60, 110, 180);
const POINT_COLOR: Color = Color::rgb8(40, 200, 90);
const PATH_COLOR: Color = Color::rgb8(40, 160, 90);

fn fvec(v: &Vector3<f64>) -> FVec {
    FVec { x: v.x, y: v.y, z: v.z }
}

fn fquat(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

/// An isometry as a Foxglove pose.
pub fn pose_of(iso: &Isometry3<f64>) -> Pose {
    Pose { position: fvec(&iso.translation.vector), orientation: fquat(&iso.rotation) }
}

/// A Foxglove pose as an isometry (the quaternion normalised; a zero one is the identity).
pub fn iso_of(p: &Pose) -> Isometry3<f64> {
    let q = nalgebra::Quaternion::new(p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z);
    let rot = if q.norm() > 1e-12 { UnitQuaternion::from_quaternion(q) } else { UnitQuaternion::identity() };
    Isometry3::from_parts(Translation3::new(p.position.x, p.position.y, p.position.z), rot)
}

/// A transform as the isometry of its child frame in its parent frame.
pub fn transform_iso(t: &FrameTransform) -> Isometry3<f64> {
    iso_of(&Pose { position: t.translation, orientation: t.rotation })
}

/// A transform tree: each child frame's parent and pose in it.
pub type Tree = std::collections::HashMap<String, (String, Isometry3<f64>)>;

/// Adds (or replaces) the transforms of a message in a tree.
pub fn add_transforms(tree: &mut Tree, tf: &FrameTransforms) {
    for t in &tf.transforms {
        tree.insert(t.child_frame_id.clone(), (t.parent_frame_id.clone(), transform_iso(t)));
    }
}

/// The pose of `frame` in [`WORLD_FRAME`], walking the tree up; `None` when the frame is not
/// connected to it (or the walk does not end: a cycle).
pub fn world_pose(tree: &Tree, frame: &str) -> Option<Isometry3<f64>> {
    let mut cur = frame;
    let mut pose = Isometry3::identity();
    for _ in 0..=tree.len() {
        if cur == WORLD_FRAME {
            return Some(pose);
        }
        let (parent, iso) = tree.get(cur)?;
        pose = iso * pose;
        cur = parent;
    }
    None
}

fn at(x: f64, y: f64, z: f64) -> Pose {
    Pose { position: FVec { x, y, z }, orientation: Quaternion::default() }
}

/// The robot-state publisher: joint states to the transform tree.
#[derive(Debug, Clone)]
pub struct RobotState {
    model: RobotModel,
}

impl RobotState {
    /// For a robot model (its URDF's kinematic tree).
    pub fn new(model: RobotModel) -> Self {
        RobotState { model }
    }

    /// The model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Joint positions per joint index of the model from a joint state (any order, extra joints
    /// ignored). A movable joint missing from it, names and positions of different lengths, or
    /// a position that is not finite are errors naming the joint.
    pub fn joint_positions(&self, js: &JointState) -> Result<Vec<f64>, String> {
        if js.names.len() != js.q.len() {
            return Err(format!("joint state {}: {} names but {} positions", js.seq, js.names.len(), js.q.len()));
        }
        let by_name: BTreeMap<&str, f64> = js.names.iter().map(|n| n.as_str()).zip(js.q.iter().copied()).collect();
        self.model
            .joints
            .iter()
            .map(|j| {
                if j.kind == JointKind::Fixed {
                    return Ok(0.0);
                }
                match by_name.get(j.name.as_str()) {
                    Some(q) if q.is_finite() => Ok(*q),
                    Some(q) => Err(format!("joint state {}: joint {:?} is {q}", js.seq, j.name)),
                    None => Err(format!("joint state {}: no position for joint {:?}", js.seq, j.name)),
                }
            })
            .collect()
    }

    /// The transform tree at a joint state: `world` → root link (identity: the robot's base is
    /// the cell frame), then one transform per URDF joint, parent link → child link.
    pub fn transforms(&self, js: &JointState) -> Result<FrameTransforms, String> {
        let q = self.joint_positions(js)?;
        let timestamp = Time::from_secs(js.stamp);
        let mut transforms = Vec::with_capacity(self.model.joints.len() + 1);
        transforms.push(FrameTransform {
            timestamp,
            parent_frame_id: WORLD_FRAME.into(),
            child_frame_id: self.model.links[self.model.root].clone(),
            translation: FVec::default(),
            rotation: Quaternion::default(),
        });
        for (j, jt) in self.model.joints.iter().enumerate() {
            let t = jt.origin * joint_motion(jt, q[j]);
            transforms.push(FrameTransform {
                timestamp,
                parent_frame_id: self.model.links[jt.parent].clone(),
                child_frame_id: self.model.links[jt.child].clone(),
                translation: fvec(&t.translation.vector),
                rotation: fquat(&t.rotation),
            });
        }
        Ok(FrameTransforms { transforms })
    }
}

/// A URDF primitive shape as scene primitives in its link's frame, `None` for a mesh.
fn shape_entity(e: &mut SceneEntity, g: &urdf_rs::Geometry, origin: &Isometry3<f64>, color: Color) -> bool {
    match g {
        urdf_rs::Geometry::Box { size } => {
            e.cubes.push(CubePrimitive { pose: pose_of(origin), size: FVec { x: size.0[0], y: size.0[1], z: size.0[2] }, color })
        }
        urdf_rs::Geometry::Cylinder { radius, length } => e.cylinders.push(CylinderPrimitive {
            pose: pose_of(origin),
            size: FVec { x: 2.0 * radius, y: 2.0 * radius, z: *length },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color,
        }),
        urdf_rs::Geometry::Capsule { radius, length } => {
            e.cylinders.push(CylinderPrimitive {
                pose: pose_of(origin),
                size: FVec { x: 2.0 * radius, y: 2.0 * radius, z: *length },
                bottom_scale: 1.0,
                top_scale: 1.0,
                color,
            });
            for s in [-0.5, 0.5] {
                let end = origin * Translation3::new(0.0, 0.0, s * length);
                let d = 2.0 * radius;
                e.spheres.push(SpherePrimitive { pose: pose_of(&end), size: FVec { x: d, y: d, z: d }, color });
            }
        }
        urdf_rs::Geometry::Sphere { radius } => {
            let d = 2.0 * radius;
            e.spheres.push(SpherePrimitive { pose: pose_of(origin), size: FVec { x: d, y: d, z: d }, color })
        }
        urdf_rs::Geometry::Mesh { .. } => return false,
    }
    true
}

/// One entity per link (`robot/<link>`, in the link's frame, frame-locked) with the link's
/// collision shapes (its visual ones where it has no collision shape; meshes are skipped).
/// Hand links (not on the arm chain) are darker.
pub fn robot_entities(layout: &CellLayout, t: f64) -> Result<Vec<SceneEntity>, String> {
    let robot = urdf_rs::read_from_string(&layout.urdf).map_err(|e| format!("not a valid URDF: {e}"))?;
    let arm_links: Vec<&str> = layout.arm.joints.iter().map(|j| layout.model.links[j.child].as_str()).collect();
    let root = layout.model.links[layout.model.root].as_str();
    let mut out = vec![];
    for l in &robot.links {
        let color = if arm_links.contains(&l.name.as_str()) || l.name == root { ARM_COLOR } else { HAND_COLOR };
        let mut e = SceneEntity::new(format!("robot/{}", l.name), l.name.clone(), t);
        e.frame_locked = true;
        let mut any = false;
        for c in &l.collision {
            let o = aip_core::kinematics::origin_to_isometry(c.origin.xyz.0, c.origin.rpy.0);
            any |= shape_entity(&mut e, &c.geometry, &o, color);
        }
        if !any {
            for v in &l.visual {
                let o = aip_core::kinematics::origin_to_isometry(v.origin.xyz.0, v.origin.rpy.0);
                shape_entity(&mut e, &v.geometry, &o, color);
            }
        }
        if !(e.cubes.is_empty() && e.cylinders.is_empty() && e.spheres.is_empty()) {
            out.push(e);
        }
    }
    Ok(out)
}

/// The table (top at z = 0) and a fixture under every station.
pub fn cell_entities(layout: &CellLayout, t: f64) -> Vec<SceneEntity> {
    let mut table = SceneEntity::new(TABLE_ID, WORLD_FRAME, t);
    table.cubes.push(CubePrimitive { pose: at(0.55, 0.0, -0.02), size: FVec { x: 1.5, y: 1.5, z: 0.04 }, color: TABLE_COLOR });
    let mut out = vec![table];
    for (ty, p) in &layout.toolbox.stations {
        let (sx, sy) = part_footprint(ty);
        let h = (p[2] - part_half_height(ty)).max(0.005);
        let mut e = SceneEntity::new(format!("station/{ty}"), WORLD_FRAME, t);
        e.cubes.push(CubePrimitive {
            pose: at(p[0], p[1], h / 2.0),
            size: FVec { x: sx + 0.04, y: sy + 0.04, z: h },
            color: FIXTURE_COLOR,
        });
        out.push(e);
    }
    out
}

fn is_screw(ty: &str) -> bool {
    ty == "screw"
}

fn part_footprint(ty: &str) -> (f64, f64) {
    if is_screw(ty) { (0.008, 0.008) } else { (0.20, 0.15) }
}

fn part_half_height(ty: &str) -> f64 {
    if is_screw(ty) { 0.02 } else { 0.0025 }
}

fn part_color(ty: &str) -> Color {
    if is_screw(ty) { Color::rgb8(212, 175, 55) } else { Color::rgb8(70, 130, 200) }
}

/// A part as an entity (`part/<label>`): a 20 x 15 x 0.5 cm plate or a 4 cm screw.
pub fn part_entity(label: &str, ty: &str, place: PartPlace, position: [f64; 3], orientation: [f64; 4], t: f64) -> SceneEntity {
    let pose = Pose {
        position: FVec { x: position[0], y: position[1], z: position[2] },
        orientation: Quaternion { x: orientation[0], y: orientation[1], z: orientation[2], w: orientation[3] },
    };
    let color = part_color(ty);
    let mut e = SceneEntity::new(format!("part/{label}"), WORLD_FRAME, t);
    e.metadata.push(aip_msgs::foxglove::KeyValuePair { key: "place".into(), value: format!("{place:?}").to_lowercase() });
    if is_screw(ty) {
        e.cylinders.push(CylinderPrimitive { pose, size: FVec { x: 0.008, y: 0.008, z: 0.04 }, bottom_scale: 1.0, top_scale: 1.0, color });
    } else {
        e.cubes.push(CubePrimitive { pose, size: FVec { x: 0.20, y: 0.15, z: 0.005 }, color });
    }
    e
}

/// A cylinder primitive from `a` to `b` of diameter `d`.
fn segment(a: &Vector3<f64>, b: &Vector3<f64>, d: f64, color: Color) -> CylinderPrimitive {
    let axis = b - a;
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(UnitQuaternion::identity);
    let mid = 0.5 * (a + b);
    CylinderPrimitive {
        pose: pose_of(&Isometry3::from_parts(mid.into(), rot)),
        size: FVec { x: d, y: d, z: axis.norm() },
        bottom_scale: 1.0,
        top_scale: 1.0,
        color,
    }
}

/// The human: the wrist (a sphere) where the marker is, the hand (a box towards the robot), the
/// forearm and upper arm (cylinders) from a fixed shoulder beyond the table's far edge through
/// an elbow below the straight line, the torso and the head.
pub fn human_entity(wrist: [f64; 3], t: f64) -> SceneEntity {
    let w = Vector3::from(wrist);
    let shoulder = Vector3::new(1.55, 0.32, 0.42);
    let elbow = 0.5 * (w + shoulder) + Vector3::new(0.04, 0.0, -0.14);
    let mut e = SceneEntity::new("human", WORLD_FRAME, t);
    e.spheres.push(SpherePrimitive { pose: at(w.x, w.y, w.z), size: FVec { x: 0.06, y: 0.06, z: 0.06 }, color: SKIN_COLOR });
    e.cubes.push(CubePrimitive { pose: at(w.x - 0.06, w.y, w.z), size: FVec { x: 0.10, y: 0.085, z: 0.03 }, color: SKIN_COLOR });
    e.cylinders.push(segment(&elbow, &w, 0.06, SLEEVE_COLOR));
    e.cylinders.push(segment(&shoulder, &elbow, 0.08, SLEEVE_COLOR));
    e.cubes.push(CubePrimitive { pose: at(1.62, 0.12, 0.22), size: FVec { x: 0.22, y: 0.46, z: 0.56 }, color: SLEEVE_COLOR });
    e.spheres.push(SpherePrimitive { pose: at(1.62, 0.12, 0.64), size: FVec { x: 0.2, y: 0.2, z: 0.22 }, color: SKIN_COLOR });
    e
}

/// The semi-axes (m) and their orientation of the ±`sigmas` ellipsoid of a 3x3 covariance
/// (eigen-decomposition; a right-handed rotation, axes no smaller than [`MIN_SEMI_AXIS_M`]).
pub fn ellipsoid(cov: &Matrix3<f64>, sigmas: f64) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let sym = 0.5 * (cov + cov.transpose());
    let eig = sym.symmetric_eigen();
    let mut v = eig.eigenvectors;
    if v.determinant() < 0.0 {
        v.set_column(2, &(-v.column(2)));
    }
    let axes = eig.eigenvalues.map(|l| (sigmas * l.max(0.0).sqrt()).max(MIN_SEMI_AXIS_M));
    (axes, UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(v)))
}

/// The handover point (`handover/point`): the expected wrist at phase 1 with its ±2σ ellipsoid
/// (translucent), and the grasp frame's target (a small opaque sphere).
pub fn handover_entity(p: &HandoverPoint) -> SceneEntity {
    let mut e = SceneEntity::new("handover/point", WORLD_FRAME, p.stamp);
    let cov = Matrix3::from_row_slice(&p.covariance);
    let (axes, rot) = ellipsoid(&cov, ELLIPSOID_SIGMAS);
    let centre = Vector3::from(p.position);
    e.spheres.push(SpherePrimitive {
        pose: pose_of(&Isometry3::from_parts(centre.into(), rot)),
        size: fvec(&(2.0 * axes)),
        color: POINT_COLOR.alpha(0.45),
    });
    let g = p.grasp_target;
    e.spheres.push(SpherePrimitive { pose: at(g[0], g[1], g[2]), size: FVec { x: 0.02, y: 0.02, z: 0.02 }, color: POINT_COLOR });
    e.metadata.push(aip_msgs::foxglove::KeyValuePair { key: "samples".into(), value: p.samples.to_string() });
    e
}

/// Options of the [`SceneBuilder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneOptions {
    /// `viz/tf` at most this often (Hz).
    pub tf_rate: f64,
    /// Moving entities at most this often (Hz).
    pub scene_rate: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions { tf_rate: TF_RATE_HZ, scene_rate: SCENE_RATE_HZ }
    }
}

impl SceneOptions {
    /// Checks the rates.
    pub fn check(&self) -> Result<(), String> {
        for (name, r) in [("--tf-rate", self.tf_rate), ("--scene-rate", self.scene_rate)] {
            if !(r > 0.0 && r.is_finite()) {
                return Err(format!("{name} {r}: must be a positive number of Hz"));
            }
        }
        Ok(())
    }
}

/// What the builder takes in: the cell's own messages.
#[derive(Debug, Clone, Copy)]
pub enum SceneIn<'a> {
    /// `robot/joint_state`: drives `viz/tf` and the scene's clock.
    Joints(&'a JointState),
    /// `sim/scene`: the parts and the human's true wrist.
    Sim(&'a SimScene),
    /// `human/wrist`: the wrist marker (used when no `sim/scene` is seen).
    Wrist(&'a WristSample),
    /// `primitives/handover_point`.
    Point(&'a HandoverPoint),
    /// `primitives/recognition`.
    Recognition(&'a Recognition),
    /// `sequence/prediction`.
    Prediction(&'a Prediction),
    /// `task/action`.
    Action(&'a TaskAction),
    /// `sim/event`.
    Event(&'a SimEvent),
    /// `robot/command`.
    Command(&'a RobotCommand),
    /// `primitives/event`: a refused offer, the fallback to the observed hand, a reach given up.
    Executive(&'a ExecutiveEvent),
}

/// What the builder gives out, each for its `viz/*` key.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneOut {
    /// `viz/tf`.
    Transforms(FrameTransforms),
    /// `viz/scene`.
    Scene(SceneUpdate),
    /// `viz/handover_path`.
    Path(PosesInFrame),
    /// `viz/log`.
    Log(Log),
}

/// Builds the scene from the cell's messages (see the module doc).
pub struct SceneBuilder {
    layout: CellLayout,
    robot: RobotState,
    opts: SceneOptions,
    robot_entities: Vec<SceneEntity>,
    last_tf: Option<f64>,
    last_scene: Option<f64>,
    last_static: Option<f64>,
    sim: Option<SimScene>,
    wrist: Option<[f64; 3]>,
    point: Option<HandoverPoint>,
    path: Option<SceneEntity>,
    path_sent: bool,
    last_path: Option<(u64, f64)>,
    delete: Vec<String>,
    step: Option<u32>,
    wanted: Option<String>,
    /// The sequencer's prediction per history length (the step it is for).
    predicted: BTreeMap<u32, Option<String>>,
    recognised: Option<(String, f64)>,
    doing: String,
    /// Where each part was last sent (label: place and position).
    sent_parts: BTreeMap<String, (PartPlace, [f64; 3])>,
    /// Joint states that could not be turned into transforms.
    pub refused: u64,
}

impl SceneBuilder {
    /// A builder for a cell.
    pub fn new(layout: &CellLayout, opts: SceneOptions) -> Result<Self, String> {
        opts.check()?;
        Ok(SceneBuilder {
            robot: RobotState::new(layout.model.clone()),
            robot_entities: robot_entities(layout, 0.0)?,
            layout: layout.clone(),
            opts,
            last_tf: None,
            last_scene: None,
            last_static: None,
            sim: None,
            wrist: None,
            point: None,
            path: None,
            path_sent: false,
            last_path: None,
            delete: vec![],
            step: Some(0),
            wanted: None,
            predicted: BTreeMap::new(),
            recognised: None,
            doing: "rest".into(),
            sent_parts: BTreeMap::new(),
            refused: 0,
        })
    }

    /// The robot-state publisher inside.
    pub fn robot(&self) -> &RobotState {
        &self.robot
    }

    /// The label's text now: step, wanted / predicted / recognised part, what the robot does.
    pub fn label(&self) -> String {
        let step = self.step.map(|s| format!("step {}", s + 1)).unwrap_or_else(|| "step -".into());
        let wanted = self.wanted.as_deref().unwrap_or("-");
        let predicted = self.step.and_then(|s| self.predicted.get(&s).cloned().flatten()).unwrap_or_else(|| "-".into());
        let recognised = match &self.recognised {
            Some((n, p)) => format!("{n} {:.0}%", 100.0 * p),
            None => "-".into(),
        };
        format!("{step} | wants {wanted} | predicted {predicted} | recognised {recognised} | robot: {}", self.doing)
    }

    /// Takes one message; returns what is due on the `viz/*` keys.
    pub fn input(&mut self, m: SceneIn) -> Vec<SceneOut> {
        let mut out = vec![];
        match m {
            SceneIn::Joints(js) => {
                let t = js.stamp;
                if self.last_tf.is_none_or(|l| t - l >= 1.0 / self.opts.tf_rate - 1e-9 || t < l) {
                    match self.robot.transforms(js) {
                        Ok(tf) => {
                            self.last_tf = Some(t);
                            out.push(SceneOut::Transforms(tf));
                        }
                        Err(e) => {
                            self.refused += 1;
                            if self.refused.is_power_of_two() {
                                tracing::warn!(error = %e, refused = self.refused, "no transforms for a joint state");
                            }
                        }
                    }
                }
                if self.last_scene.is_none_or(|l| t - l >= 1.0 / self.opts.scene_rate - 1e-9 || t < l) {
                    self.last_scene = Some(t);
                    out.push(SceneOut::Scene(self.scene(t)));
                }
            }
            SceneIn::Sim(s) => self.sim = Some(s.clone()),
            SceneIn::Wrist(w) => self.wrist = Some(w.position),
            SceneIn::Point(p) => self.point = Some(p.clone()),
            SceneIn::Recognition(r) => {
                let best = r.scores.iter().max_by(|a, b| a.posterior.total_cmp(&b.posterior));
                self.recognised = best.map(|b| (b.name.clone(), b.posterior));
            }
            SceneIn::Prediction(p) => {
                self.predicted.insert(p.history_len, p.next.clone());
            }
            SceneIn::Action(a) => {
                let predicted = a.predicted.as_deref().map(|p| format!(" (predicted {p})")).unwrap_or_default();
                out.push(self.log(
                    a.stamp,
                    log_level::INFO,
                    format!("step {}: recognised {}: {}{predicted}", a.step + 1, a.interaction, a.label),
                ));
            }
            SceneIn::Event(e) => {
                let (level, text) = match &e.event {
                    SimEventKind::ReachStarted { step, label, interaction } => {
                        self.step = Some(*step);
                        self.wanted = Some(label.clone());
                        self.recognised = None;
                        (log_level::INFO, format!("step {}: the human reaches for {label} ({interaction})", step + 1))
                    }
                    SimEventKind::Grasped { label } => (log_level::INFO, format!("the robot grasped {label}")),
                    SimEventKind::GraspMissed { label } => (log_level::WARNING, format!("the grasp of {label} missed")),
                    SimEventKind::Delivered { step, label, wanted, requested_at } => {
                        self.point = None;
                        self.delete.push("handover/point".into());
                        if self.path.take().is_some() {
                            self.delete.push("handover/path".into());
                        }
                        // the next step is served from now on; what it wants is not known yet
                        self.step = Some(step + 1);
                        self.wanted = None;
                        self.recognised = None;
                        let level = if label == wanted { log_level::INFO } else { log_level::WARNING };
                        (level, format!("step {}: {label} delivered (wanted {wanted}), waited {:.1} s", step + 1, e.stamp - requested_at))
                    }
                    SimEventKind::PutBack { label } => (log_level::WARNING, format!("{label} put back: the guess was wrong")),
                    SimEventKind::Finished => (log_level::INFO, "the human has every part".to_string()),
                    SimEventKind::AskedAgain { step, label, waited_s } => (
                        log_level::WARNING,
                        format!("step {}: nothing brought after {waited_s:.1} s: the human asks again for {label}", step + 1),
                    ),
                };
                out.push(self.log(e.stamp, level, text));
            }
            SceneIn::Executive(e) => {
                let n = e.step + 1;
                let text = match &e.event {
                    ExecutiveEventKind::Refused { part, interaction, placed, cause } => {
                        let at = if *placed { " at the hand" } else { "" };
                        let why = match cause {
                            RefusalCause::NotTaken => "not taken",
                            RefusalCause::GraspAborted => "the grasp was aborted",
                        };
                        format!("step {n}: {part} ({interaction}) offered{at} was refused: {why}")
                    }
                    ExecutiveEventKind::Placed { part, .. } => {
                        format!("step {n}: offering {part} at the observed hand, not on its primitive")
                    }
                    ExecutiveEventKind::GaveUp { part, .. } if part.is_empty() => {
                        format!("step {n}: every offer was refused: waiting for the next reach")
                    }
                    ExecutiveEventKind::GaveUp { part, .. } => {
                        format!("step {n}: every offer was refused: {part} goes back, waiting for the next reach")
                    }
                };
                out.push(self.log(e.stamp, log_level::WARNING, text));
            }
            SceneIn::Command(c) => {
                let what = match c.purpose {
                    Purpose::PreGrasp => format!("pre-grasp {}", c.part),
                    Purpose::Handover if c.grasp == Some(true) => format!("grasp {}", c.part),
                    Purpose::Handover => format!("handover {}", c.part),
                    Purpose::Return => format!("back off {}", c.part),
                    Purpose::Home => "home".into(),
                    Purpose::Hedge => "hedge between the stations".into(),
                };
                self.doing = what;
                // a revision of the same command within PATH_EVERY_S is not drawn again
                let due = self.last_path.is_none_or(|(id, t)| id != c.id || c.start - t >= PATH_EVERY_S || c.start < t);
                if c.purpose == Purpose::Handover
                    && due
                    && let Some(p) = self.path_of(c)
                {
                    self.last_path = Some((c.id, c.start));
                    self.path_sent = false;
                    let mut line = SceneEntity::new("handover/path", WORLD_FRAME, c.start);
                    line.lines.push(LinePrimitive {
                        kind: line_type::LINE_STRIP,
                        pose: Pose::default(),
                        thickness: 0.006,
                        scale_invariant: false,
                        points: p.poses.iter().map(|p| p.position).collect(),
                        color: PATH_COLOR,
                        colors: vec![],
                        indices: vec![],
                    });
                    self.path = Some(line);
                    out.push(SceneOut::Path(p));
                }
            }
        }
        out
    }

    fn log(&self, t: f64, level: u8, message: String) -> SceneOut {
        SceneOut::Log(Log { timestamp: Time::from_secs(t), level, message, name: "aip".into(), file: String::new(), line: 0 })
    }

    /// The grasp frame's path along a command (FK of its points), `None` if its joints are not
    /// the arm's.
    fn path_of(&self, c: &RobotCommand) -> Option<PosesInFrame> {
        if c.trajectory.joints != self.layout.arm_joints() {
            return None;
        }
        let poses =
            c.trajectory.points.iter().filter(|p| p.q.len() == self.layout.dof() && p.q.iter().all(|q| q.is_finite())).collect::<Vec<_>>();
        let n = poses.len();
        let take = n.min(PATH_POSES);
        let poses: Vec<Pose> = (0..take)
            .map(|i| if take == 1 { n - 1 } else { i * (n - 1) / (take - 1) })
            .map(|i| pose_of(&self.layout.arm.forward(&poses[i].q)))
            .collect();
        (!poses.is_empty()).then(|| PosesInFrame { timestamp: Time::from_secs(c.start), frame_id: WORLD_FRAME.into(), poses })
    }

    /// The scene update at `t`: the moving entities, the static ones when due, deletions.
    fn scene(&mut self, t: f64) -> SceneUpdate {
        let ts = Time::from_secs(t);
        let mut entities = vec![];
        let refresh = self.last_static.is_none_or(|l| t - l >= STATIC_EVERY_S || t < l);
        if refresh {
            self.last_static = Some(t);
            for e in &self.robot_entities {
                entities.push(SceneEntity { timestamp: ts, ..e.clone() });
            }
            entities.extend(cell_entities(&self.layout, t));
        }
        if let Some(s) = &self.sim {
            // a part is sent when it moved (by more than 1 mm) or changed place, and with the
            // static entities
            for p in &s.parts {
                let moved = self.sent_parts.get(&p.label).is_none_or(|(place, at)| {
                    *place != p.place || at.iter().zip(&p.position).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() > 1e-6
                });
                if refresh || moved {
                    self.sent_parts.insert(p.label.clone(), (p.place, p.position));
                    entities.push(part_entity(&p.label, &p.interaction, p.place, p.position, p.orientation, t));
                }
            }
        }
        if let Some(w) = self.sim.as_ref().map(|s| s.wrist).or(self.wrist) {
            entities.push(human_entity(w, t));
        }
        if let Some(p) = &self.point {
            entities.push(SceneEntity { timestamp: ts, ..handover_entity(p) });
        }
        if let Some(l) = &self.path
            && (refresh || !self.path_sent)
        {
            self.path_sent = true;
            entities.push(SceneEntity { timestamp: ts, ..l.clone() });
        }
        let mut label = SceneEntity::new(LABEL_ID, WORLD_FRAME, t);
        label.texts.push(TextPrimitive {
            pose: at(0.6, 0.0, 0.95),
            billboard: true,
            font_size: 16.0,
            scale_invariant: true,
            color: Color::rgb8(20, 20, 20),
            text: self.label(),
        });
        entities.push(label);
        let deletions = std::mem::take(&mut self.delete)
            .into_iter()
            .map(|id| SceneEntityDeletion { timestamp: ts, kind: deletion_type::MATCHING_ID, id })
            .collect();
        SceneUpdate { deletions, entities }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn js(layout: &CellLayout, q: &[f64], t: f64) -> JointState {
        let movable = layout.model.movable_joints();
        let names: Vec<String> = movable.iter().map(|&j| layout.model.joints[j].name.clone()).collect();
        let mut qs = vec![0.0; names.len()];
        for (k, v) in q.iter().enumerate() {
            qs[k] = *v;
        }
        JointState { stamp: t, seq: 1, names, qdot: vec![0.0; qs.len()], q: qs }
    }

    fn compose(tf: &FrameTransforms, link: &str) -> Option<Isometry3<f64>> {
        let mut tree = Tree::new();
        add_transforms(&mut tree, tf);
        world_pose(&tree, link)
    }

    #[test]
    fn the_tree_reaches_every_link_at_its_forward_kinematics() {
        let layout = CellLayout::default_cell();
        let rs = RobotState::new(layout.model.clone());
        let q = [0.3, -0.7, 0.2, 1.4, -0.5, 0.6, 0.1, 0.4, 0.9];
        let state = js(&layout, &q, 3.25);
        let tf = rs.transforms(&state).unwrap();
        let per_joint = rs.joint_positions(&state).unwrap();
        let fk = layout.model.link_poses(&per_joint);
        for (i, link) in layout.model.links.iter().enumerate() {
            let p = compose(&tf, link).unwrap_or_else(|| panic!("{link} is not connected to world"));
            assert!((p.translation.vector - fk[i].translation.vector).norm() < 1e-9, "{link}");
            assert!(p.rotation.angle_to(&fk[i].rotation) < 1e-9, "{link}");
        }
        // the grasp frame also agrees with the arm chain's FK
        let g = compose(&tf, crate::GRASP_LINK).unwrap();
        let arm_q: Vec<f64> = layout.arm_joints().iter().map(|n| per_joint[layout.model.joint(n).unwrap()]).collect();
        assert!((g.translation.vector - layout.arm.forward(&arm_q).translation.vector).norm() < 1e-9);
        assert_eq!(tf.transforms[0].timestamp, Time { sec: 3, nsec: 250_000_000 });
    }

    #[test]
    fn a_joint_state_without_a_joint_or_with_nan_is_refused_by_name() {
        let layout = CellLayout::default_cell();
        let rs = RobotState::new(layout.model.clone());
        let mut s = js(&layout, &[0.0; 7], 1.0);
        let name = s.names.remove(2);
        s.q.remove(2);
        assert!(rs.transforms(&s).unwrap_err().contains(&name));
        let mut s = js(&layout, &[0.0; 7], 1.0);
        s.q[0] = f64::NAN;
        assert!(rs.transforms(&s).unwrap_err().contains(&s.names[0]));
        let mut s = js(&layout, &[0.0; 7], 1.0);
        s.q.pop();
        assert!(rs.transforms(&s).unwrap_err().contains("names"));
        // the builder counts it and goes on
        let mut b = SceneBuilder::new(&layout, SceneOptions::default()).unwrap();
        let out = b.input(SceneIn::Joints(&s));
        assert_eq!(b.refused, 1);
        assert!(out.iter().all(|o| !matches!(o, SceneOut::Transforms(_))));
    }

    #[test]
    fn the_ellipsoid_has_the_covariance_s_axes() {
        // axis-aligned: semi-axes 2 sigma along x, y, z
        let cov = Matrix3::from_diagonal(&Vector3::new(0.01, 0.0004, 0.0001));
        let (axes, rot) = ellipsoid(&cov, 2.0);
        let mut a: Vec<f64> = axes.iter().copied().collect();
        a.sort_by(f64::total_cmp);
        assert!((a[0] - 0.02).abs() < 1e-12 && (a[1] - 0.04).abs() < 1e-12 && (a[2] - 0.2).abs() < 1e-12, "{a:?}");
        // rotated: R diag R^T gives back R's axes
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.9);
        let d = Matrix3::from_diagonal(&Vector3::new(0.04, 0.01, 0.0025));
        let cov = r.to_rotation_matrix().matrix() * d * r.to_rotation_matrix().matrix().transpose();
        let (axes, rot2) = ellipsoid(&cov, 1.0);
        // the ellipsoid's quadratic form equals the covariance's
        let m = rot2.to_rotation_matrix().matrix()
            * Matrix3::from_diagonal(&axes.map(|x| x * x))
            * rot2.to_rotation_matrix().matrix().transpose();
        assert!((m - cov).norm() < 1e-12, "{m} vs {cov}");
        assert!(rot.to_rotation_matrix().matrix().determinant() > 0.0);
        // a singular covariance still draws a visible point
        let (axes, _) = ellipsoid(&Matrix3::zeros(), 2.0);
        assert!(axes.iter().all(|a| *a == MIN_SEMI_AXIS_M));
    }

    #[test]
    fn the_scene_has_the_robot_the_cell_and_a_label_with_the_step() {
        let layout = CellLayout::default_cell();
        let mut b = SceneBuilder::new(&layout, SceneOptions::default()).unwrap();
        let ev =
            SimEvent { stamp: 0.5, seq: 1, event: SimEventKind::ReachStarted { step: 2, label: "FP".into(), interaction: "plate".into() } };
        let logs = b.input(SceneIn::Event(&ev));
        assert!(matches!(&logs[0], SceneOut::Log(l) if l.message.contains("step 3") && l.message.contains("FP")));
        let out = b.input(SceneIn::Joints(&js(&layout, &crate::HOME, 1.0)));
        let SceneOut::Scene(s) = &out[1] else { panic!("{out:?}") };
        let ids: Vec<&str> = s.entities.iter().map(|e| e.id.as_str()).collect();
        for id in ["robot/link1", "robot/base_link", "table", "station/plate", "station/screw", LABEL_ID] {
            assert!(ids.contains(&id), "{id} in {ids:?}");
        }
        let label = s.entities.iter().find(|e| e.id == LABEL_ID).unwrap();
        assert!(label.texts[0].text.starts_with("step 3 | wants FP"), "{}", label.texts[0].text);
        // 30 ms later: a transform is due at 20 Hz only after 50 ms, the scene after 100 ms
        let out = b.input(SceneIn::Joints(&js(&layout, &crate::HOME, 1.03)));
        assert!(out.is_empty(), "{out:?}");
        let out = b.input(SceneIn::Joints(&js(&layout, &crate::HOME, 1.05)));
        assert_eq!(out.len(), 1);
        // the static entities are not repeated before STATIC_EVERY_S
        let out = b.input(SceneIn::Joints(&js(&layout, &crate::HOME, 1.1)));
        let SceneOut::Scene(s) = out.iter().find(|o| matches!(o, SceneOut::Scene(_))).unwrap() else { unreachable!() };
        assert!(!s.entities.iter().any(|e| e.id == "table"));
        // a human who asks again is a warning in the log, with the step and the wait
        let again = SimEvent { stamp: 12.0, seq: 2, event: SimEventKind::AskedAgain { step: 2, label: "FP".into(), waited_s: 11.5 } };
        let logs = b.input(SceneIn::Event(&again));
        assert!(
            matches!(&logs[0], SceneOut::Log(l) if l.level == log_level::WARNING && l.message == "step 3: nothing brought after 11.5 s: the human asks again for FP"),
            "{logs:?}"
        );
    }

    #[test]
    fn the_executive_s_events_are_warnings_in_the_log_naming_the_step_and_the_part() {
        let layout = CellLayout::default_cell();
        let mut b = SceneBuilder::new(&layout, SceneOptions::default()).unwrap();
        let ev = |event| ExecutiveEvent { stamp: 40.0, step: 4, event };
        let cases = [
            (
                ev(ExecutiveEventKind::Refused {
                    part: "SC".into(),
                    interaction: "screw".into(),
                    placed: false,
                    cause: RefusalCause::NotTaken,
                }),
                "step 5: SC (screw) offered was refused: not taken",
            ),
            (
                ev(ExecutiveEventKind::Refused {
                    part: "FP".into(),
                    interaction: "plate".into(),
                    placed: true,
                    cause: RefusalCause::NotTaken,
                }),
                "step 5: FP (plate) offered at the hand was refused: not taken",
            ),
            (
                ev(ExecutiveEventKind::Refused {
                    part: "FP".into(),
                    interaction: "plate".into(),
                    placed: false,
                    cause: RefusalCause::GraspAborted,
                }),
                "step 5: FP (plate) offered was refused: the grasp was aborted",
            ),
            (
                ev(ExecutiveEventKind::Placed { part: "FP".into(), interaction: "plate".into(), target: [0.9, 0.1, 0.4] }),
                "step 5: offering FP at the observed hand, not on its primitive",
            ),
            (
                ev(ExecutiveEventKind::GaveUp { part: "FP".into(), requested_at: Some(30.0) }),
                "step 5: every offer was refused: FP goes back, waiting for the next reach",
            ),
            (
                ev(ExecutiveEventKind::GaveUp { part: String::new(), requested_at: None }),
                "step 5: every offer was refused: waiting for the next reach",
            ),
        ];
        for (e, want) in cases {
            let out = b.input(SceneIn::Executive(&e));
            assert!(
                matches!(&out[..], [SceneOut::Log(l)] if l.message == want && l.level == log_level::WARNING && l.timestamp == Time::from_secs(40.0)),
                "{out:?}"
            );
        }
    }
}
