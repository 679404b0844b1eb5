//! The simulated cell as one world stepped in cell time: the arm (kinematic or physics
//! fidelity, the same code path around it), the toolbox's parts at their stations, grasping and
//! the handover, and the human coworker following a scenario and streaming their wrist marker.
//!
//! A real robot driver and a mocap bridge replace this by publishing and subscribing the same
//! messages: commands go in ([`World::command`]), joint states, statuses, wrist samples and
//! task events come out ([`World::step`]).

use aip_core::human::Reach;
use aip_msgs::{CommandState, JointState, RobotCommand, RobotStatus, WristSample};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::arm::{KinematicArm, Progress};
use crate::demos::gauss;
use crate::physics::{Gains, PartShape, PhysicsArm};
use aip_cell::{CellLayout, GRASP_LINK};

/// How faithfully the arm is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fidelity {
    /// Joints follow their commands exactly; no dynamics.
    Kinematic,
    /// rapier3d multibody with joint impedance control.
    Physics,
}

impl std::fmt::Display for Fidelity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Fidelity::Kinematic => "kinematic",
            Fidelity::Physics => "physics",
        })
    }
}

impl std::str::FromStr for Fidelity {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "kinematic" => Ok(Fidelity::Kinematic),
            "physics" => Ok(Fidelity::Physics),
            _ => Err(format!("unknown fidelity {s:?}: use kinematic or physics")),
        }
    }
}

/// Parameters of the world (documented in `docs/cell.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// Arm fidelity.
    pub fidelity: Fidelity,
    /// Physics / control rate (Hz).
    pub physics_rate: f64,
    /// Wrist marker rate (Hz).
    pub mocap_rate: f64,
    /// Marker noise standard deviation (m).
    pub marker_noise: f64,
    /// The mocap's resolution (m): marker positions are reported rounded to it, as a real
    /// motion-capture system reports them (written as the short decimal, so a recording does not
    /// carry digits below it). 0: not rounded.
    pub marker_resolution: f64,
    /// How long the human works between two requests: uniform in `[min, max]` seconds.
    pub work_time: (f64, f64),
    /// The grasp frame must be this close to a part when the hand closes to pick it up (m).
    pub grasp_distance: f64,
    /// The human takes the part when the robot presents it (a command with `grasp: false` has
    /// finished while holding it, no command runs, the hand is slower than `handover_speed`)
    /// with the grasp frame this close to the wrist (m).
    pub handover_distance: f64,
    /// See `handover_distance` (m/s).
    pub handover_speed: f64,
    /// A human who waits with the hand out while the robot does nothing for them (no command
    /// runs and no part is in its hand) for this long lowers the hand and asks again: back to
    /// where the reach started (1 s), then a new reach for the same part 1 s later. Their wait
    /// still counts from the first reach. What a person does when the robot has put the part
    /// back and stopped (the executive gives a reach up when every offer was refused, and waits
    /// for the next one); without it such a step never ends. `f64::INFINITY`: wait for ever.
    pub patience: f64,
    /// Seed of the human's randomness.
    pub seed: u64,
}

impl WorldConfig {
    /// Why this configuration cannot run, naming the field; `Ok` when it can.
    pub fn check(&self) -> Result<(), String> {
        let (lo, hi) = self.work_time;
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0) {
            return Err(format!("work_time: [{lo}, {hi}] s: each bound must be a finite number of seconds, at least 0"));
        }
        if lo > hi {
            return Err(format!("work_time: [{lo}, {hi}] s: the minimum is above the maximum"));
        }
        if self.patience.is_nan() || self.patience <= 0.0 {
            return Err(format!("patience: {} s: must be more than 0 (infinite: the human never asks again)", self.patience));
        }
        for (name, v) in [("physics_rate", self.physics_rate), ("mocap_rate", self.mocap_rate)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name}: {v} Hz: must be a finite rate above 0"));
            }
        }
        Ok(())
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            fidelity: Fidelity::Kinematic,
            physics_rate: 1000.0,
            mocap_rate: 100.0,
            marker_noise: 0.001,
            marker_resolution: 1e-6,
            work_time: (15.0, 30.0),
            grasp_distance: 0.03,
            handover_distance: 0.12,
            handover_speed: 0.005,
            patience: 10.0,
            seed: 1,
        }
    }
}

/// Something that happened in the cell.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The human started reaching for the next part: the request.
    ReachStarted {
        /// Step (0-based).
        step: usize,
        /// The part the human wants (the simulation's ground truth).
        label: String,
        /// Its interaction type.
        interaction: String,
        /// Cell time.
        at: f64,
    },
    /// The hand closed on a part at its station.
    Grasped {
        /// The part's label.
        label: String,
        /// Cell time.
        at: f64,
    },
    /// The hand closed with no matching part within reach.
    GraspMissed {
        /// The label the command asked for.
        label: String,
        /// Cell time.
        at: f64,
    },
    /// The part is in the human's hand.
    Delivered {
        /// Step.
        step: usize,
        /// The part's label.
        label: String,
        /// The part the human wanted (the simulation's ground truth); a part of the right type
        /// but another label is taken, and counted as wrong by whoever reads this.
        wanted: String,
        /// When the reach started.
        requested_at: f64,
        /// Cell time.
        at: f64,
    },
    /// Backing off (a `return` command) with a part in the hand put it back in its fixture.
    PutBack {
        /// The part's label.
        label: String,
        /// Cell time.
        at: f64,
    },
    /// The whole scenario is done.
    Finished {
        /// Cell time.
        at: f64,
    },
    /// The human ran out of patience (`WorldConfig::patience`) and lowers the hand to reach
    /// again for the same part; a second `ReachStarted` of the step follows.
    AskedAgain {
        /// Step.
        step: usize,
        /// The part the human wants.
        label: String,
        /// How long they had waited since the first reach (s).
        waited: f64,
        /// Cell time.
        at: f64,
    },
}

enum Arm {
    Kinematic(Box<KinematicArm>),
    Physics(Box<PhysicsArm>),
}

/// `x` rounded to a multiple of `resolution` (0: unchanged). When `1 / resolution` is a whole
/// number (1e-6 m, ...) the result is the nearest f64 to the short decimal, so it is written
/// with no more digits than the resolution has.
pub fn quantize(x: f64, resolution: f64) -> f64 {
    if resolution.is_nan() || resolution <= 0.0 || !x.is_finite() {
        return x;
    }
    let inv = 1.0 / resolution;
    if (inv - inv.round()).abs() < 1e-6 * inv { (x * inv.round()).round() / inv.round() } else { (x / resolution).round() * resolution }
}

/// The f64 nearest to the shortest decimal that reads back as `x as f32`: a value the physics
/// engine computed in f32 (rapier's glam maths), reported with the digits it has and not the
/// ~9 more that widening it to f64 makes up.
pub fn f32_decimal(x: f64) -> f64 {
    let f = x as f32;
    if !f.is_finite() {
        return x;
    }
    format!("{f}").parse().unwrap_or(x)
}

impl Arm {
    /// Joint values as reported on `robot/joint_state`: exact for the kinematic arm, at the
    /// physics engine's f32 precision for the physics arm ([`f32_decimal`]).
    fn reported(&self, v: &[f64]) -> Vec<f64> {
        match self {
            Arm::Kinematic(_) => v.to_vec(),
            Arm::Physics(_) => v.iter().map(|&x| f32_decimal(x)).collect(),
        }
    }
    fn q(&self) -> &[f64] {
        match self {
            Arm::Kinematic(a) => &a.q,
            Arm::Physics(a) => &a.q,
        }
    }
    fn qdot(&self) -> &[f64] {
        match self {
            Arm::Kinematic(a) => &a.qdot,
            Arm::Physics(a) => &a.qdot,
        }
    }
    fn command(&mut self, c: RobotCommand) -> Result<(), String> {
        match self {
            Arm::Kinematic(a) => a.command(c),
            Arm::Physics(a) => a.command(c),
        }
    }
    fn abort(&mut self) -> Option<RobotCommand> {
        match self {
            Arm::Kinematic(a) => a.abort(),
            Arm::Physics(a) => a.abort(),
        }
    }
    fn step(&mut self, now: f64, dt: f64) -> Progress {
        match self {
            Arm::Kinematic(a) => a.step(now, dt),
            Arm::Physics(a) => a.step(now),
        }
    }
    fn set_joint(&mut self, i: usize, v: f64) {
        match self {
            Arm::Kinematic(a) => a.set_joint(i, v),
            Arm::Physics(a) => a.set_joint(i, v),
        }
    }
}

/// Where a part is.
#[derive(Debug, Clone, PartialEq)]
pub enum PartPlace {
    /// Waiting at its station, at this position.
    Station(Vector3<f64>),
    /// In the robot's hand.
    Robot,
    /// Handed over.
    Human,
}

/// One part of the toolbox.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Label (`FP`, `SC`, ...).
    pub label: String,
    /// Where it is.
    pub place: PartPlace,
}

enum Human {
    /// Working at the assembly until `until`; the next reach is already drawn (the wrist rests
    /// at its start).
    Working {
        until: f64,
        next: Option<Reach>,
    },
    Reaching {
        reach: Reach,
        t0: f64,
    },
    Waiting {
        at: Vector3<f64>,
        /// When the hand came to rest there.
        since: f64,
    },
    Returning {
        reach: Reach,
        t0: f64,
    },
    Done,
}

/// The simulated cell.
pub struct World {
    /// The layout.
    pub layout: CellLayout,
    cfg: WorldConfig,
    arm: Arm,
    arm_idx: Vec<usize>,
    hand_idx: Vec<usize>,
    joint_names: Vec<String>,
    grasp_chain: aip_core::kinematics::Chain,
    /// The parts.
    pub parts: Vec<Part>,
    scenario: Vec<String>,
    step_index: usize,
    requested_at: f64,
    human: Human,
    holding: Option<usize>,
    rng: ChaCha8Rng,
    now: f64,
    ticks: u64,
    wrist_seq: u64,
    joint_seq: u64,
    pending: Option<Pending>,
    last_grasp: Vector3<f64>,
    grasp_speed: f64,
    offering: bool,
    offer: Option<(u64, u32)>,
    next_reach: Option<Reach>,
    /// Since when the robot has done nothing for the human (no command, no part in its hand).
    idle_since: Option<f64>,
    /// The human is asking again for the part of this step (`WorldConfig::patience`).
    asking_again: bool,
    out_status: Vec<RobotStatus>,
}

/// The command being executed, as the world tracks it.
#[derive(Debug, Clone)]
struct Pending {
    id: u64,
    revision: u32,
    grasp: Option<bool>,
    part: String,
    purpose: aip_msgs::Purpose,
    /// Fraction last reported in a `progress` status.
    reported: Option<f64>,
}

/// What one step produced.
#[derive(Debug, Default)]
pub struct StepOutput {
    /// Task events.
    pub events: Vec<Event>,
    /// A wrist marker sample, when the mocap rate says so.
    pub wrist: Option<WristSample>,
    /// Status changes of commands.
    pub status: Vec<RobotStatus>,
}

/// Closed finger posture (rad) for a joint name (0 for joints that are not fingers).
fn closed(name: &str) -> f64 {
    if name.ends_with("_mcp") || name.ends_with("_pip") || name.ends_with("_ip") {
        1.0
    } else if name == "thumb_opposition" {
        1.2
    } else {
        0.0
    }
}

impl World {
    /// A world with the default robot and toolbox; the human follows `scenario` (labels).
    pub fn new(cfg: WorldConfig, scenario: Vec<String>) -> Result<Self, String> {
        Self::with_layout(CellLayout::default_cell(), cfg, scenario)
    }

    /// A world of a cell (its robot's URDF, its toolbox); the human follows `scenario` (labels).
    pub fn with_layout(layout: CellLayout, cfg: WorldConfig, scenario: Vec<String>) -> Result<Self, String> {
        cfg.check()?;
        if scenario.is_empty() {
            return Err("scenario: the human's sequence has no labels".into());
        }
        layout.toolbox.check_prefix(&scenario).map_err(|e| format!("scenario: {e}"))?;
        let movable = layout.model.movable_joints();
        let joint_names: Vec<String> = movable.iter().map(|&j| layout.model.joints[j].name.clone()).collect();
        let arm_names = layout.arm_joints();
        let arm_idx: Vec<usize> = arm_names.iter().map(|n| joint_names.iter().position(|m| m == n).unwrap()).collect();
        let hand_idx: Vec<usize> = (0..joint_names.len()).filter(|i| !arm_idx.contains(i)).collect();
        let mut q0 = vec![0.0; joint_names.len()];
        for (k, &i) in arm_idx.iter().enumerate() {
            q0[i] = layout.home()[k];
        }
        let dt = 1.0 / cfg.physics_rate;
        let tip = layout
            .arm
            .joints
            .iter()
            .rev()
            .find(|j| j.kind != aip_core::kinematics::JointKind::Fixed)
            .map(|j| layout.model.links[j.child].clone())
            .unwrap();
        let arm = match cfg.fidelity {
            Fidelity::Kinematic => Arm::Kinematic(Box::new(KinematicArm::new(&layout.model, Some(&q0)))),
            Fidelity::Physics => Arm::Physics(Box::new(PhysicsArm::new(&layout.model, &layout.urdf, &tip, &q0, Gains::default(), dt)?)),
        };
        let mut parts = Vec::new();
        for p in &layout.toolbox.plates {
            parts.push(p.label.clone());
        }
        for j in &layout.toolbox.joints {
            for _ in 0..j.screws {
                parts.push(layout.toolbox.screw_label.clone());
            }
        }
        let parts: Vec<Part> = parts
            .into_iter()
            .map(|label| {
                let ty = layout.toolbox.interaction_of(&label).unwrap().to_string();
                let st = layout.toolbox.stations[&ty];
                Part { label, place: PartPlace::Station(Vector3::new(st[0], st[1], st[2])) }
            })
            .collect();
        let mut arm = arm;
        if let Arm::Physics(pa) = &mut arm {
            for p in &parts {
                let PartPlace::Station(at) = &p.place else { unreachable!() };
                let shape = if p.label == layout.toolbox.screw_label { PartShape::Screw } else { PartShape::Plate };
                pa.add_part(shape, at);
            }
        }
        let grasp_chain = layout.model.chain(GRASP_LINK)?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let first = rng.random_range(cfg.work_time.0..=cfg.work_time.1);
        let mut w = World {
            layout,
            arm,
            arm_idx,
            hand_idx,
            joint_names,
            grasp_chain,
            parts,
            scenario,
            step_index: 0,
            requested_at: 0.0,
            human: Human::Working { until: first, next: None },
            holding: None,
            rng,
            now: 0.0,
            ticks: 0,
            wrist_seq: 0,
            joint_seq: 0,
            pending: None,
            last_grasp: Vector3::zeros(),
            grasp_speed: 0.0,
            offering: false,
            offer: None,
            next_reach: None,
            idle_since: None,
            asking_again: false,
            out_status: vec![],
            cfg,
        };
        let next = w.draw_reach(0);
        w.human = Human::Working { until: first, next };
        Ok(w)
    }

    /// Cell time (s).
    pub fn now(&self) -> f64 {
        self.now
    }

    /// Steps taken so far, and of those the steps whose physics was skipped with the arm at
    /// rest ([`PhysicsArm::set_skip_at_rest`]; 0 for the kinematic arm).
    pub fn steps(&self) -> (u64, u64) {
        let skipped = match &self.arm {
            Arm::Physics(a) => a.skipped_steps(),
            Arm::Kinematic(_) => 0,
        };
        (self.ticks, skipped)
    }

    /// Step length (s).
    pub fn dt(&self) -> f64 {
        1.0 / self.cfg.physics_rate
    }

    /// Joint names, URDF order of the movable joints.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Arm joint positions (the chain to the grasp frame).
    pub fn arm_q(&self) -> Vec<f64> {
        self.arm_idx.iter().map(|&i| self.arm.q()[i]).collect()
    }

    /// Position of the grasp frame.
    pub fn grasp_position(&self) -> Vector3<f64> {
        self.grasp_chain.forward(&self.arm_q()).translation.vector
    }

    /// The human's true wrist position (no marker noise).
    pub fn wrist(&self) -> Vector3<f64> {
        match &self.human {
            Human::Working { next: Some(r), .. } => r.start,
            Human::Working { .. } | Human::Done => self.layout.human_rest(),
            Human::Reaching { reach, t0 } | Human::Returning { reach, t0 } => reach.position(self.now - t0),
            Human::Waiting { at, .. } => *at,
        }
    }

    /// Where part `i` is now (in physics fidelity, where its rigid body is).
    pub fn part_position(&self, i: usize) -> Vector3<f64> {
        if let Arm::Physics(pa) = &self.arm {
            return pa.part_position(i);
        }
        match &self.parts[i].place {
            PartPlace::Station(at) => *at,
            PartPlace::Robot => self.grasp_position(),
            PartPlace::Human => self.wrist(),
        }
    }

    /// The ground truth of the parts and the human's wrist (`sim/scene`).
    pub fn scene(&self, seq: u64) -> aip_msgs::SimScene {
        let grasp = self.grasp_chain.forward(&self.arm_q()).rotation;
        let parts = self
            .parts
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let place = match p.place {
                    PartPlace::Station(_) => aip_msgs::PartPlace::Station,
                    PartPlace::Robot => aip_msgs::PartPlace::Robot,
                    PartPlace::Human => aip_msgs::PartPlace::Human,
                };
                let orientation = match (&self.arm, place) {
                    (Arm::Physics(pa), _) => pa.part_rotation(i),
                    (_, aip_msgs::PartPlace::Robot) => [grasp.i, grasp.j, grasp.k, grasp.w],
                    _ => [0.0, 0.0, 0.0, 1.0],
                };
                aip_msgs::PartPose {
                    label: p.label.clone(),
                    interaction: self.layout.toolbox.interaction_of(&p.label).unwrap_or("?").to_string(),
                    place,
                    position: self.part_position(i).into(),
                    orientation,
                }
            })
            .collect();
        aip_msgs::SimScene { stamp: self.now, seq, wrist: self.wrist().into(), parts }
    }

    /// Index of the part the robot holds.
    pub fn holding_index(&self) -> Option<usize> {
        self.holding
    }

    /// The part the robot holds.
    pub fn holding(&self) -> Option<&str> {
        self.holding.map(|i| self.parts[i].label.as_str())
    }

    /// Has the scenario finished?
    pub fn finished(&self) -> bool {
        matches!(self.human, Human::Done)
    }

    /// The joint state now.
    pub fn joint_state(&mut self) -> JointState {
        self.joint_seq += 1;
        JointState {
            stamp: self.now,
            seq: self.joint_seq,
            names: self.joint_names.clone(),
            q: self.arm.reported(self.arm.q()),
            qdot: self.arm.reported(self.arm.qdot()),
        }
    }

    /// Executes a command: rejected ones leave the arm holding its pose (and any running
    /// command) and answer `rejected` with the reason; an accepted one replaces the running one
    /// (which is reported `aborted`).
    pub fn command(&mut self, cmd: RobotCommand) -> RobotStatus {
        let (id, rev, grasp, part, purpose) = (cmd.id, cmd.revision, cmd.grasp, cmd.part.clone(), cmd.purpose);
        let previous = self.pending.clone();
        let state = match self.arm.command(cmd) {
            Ok(()) => {
                if let Some(p) = previous
                    && p.id != id
                {
                    self.out_status.push(RobotStatus {
                        stamp: self.now,
                        id: p.id,
                        revision: p.revision,
                        state: CommandState::Aborted { reason: format!("replaced by command {id}") },
                    });
                }
                self.pending = Some(Pending { id, revision: rev, grasp, part, purpose, reported: None });
                self.offering = false;
                if let Some((oid, orev)) = self.offer.take() {
                    self.out_status.push(RobotStatus {
                        stamp: self.now,
                        id: oid,
                        revision: orev,
                        state: CommandState::Aborted { reason: format!("offer withdrawn by command {id}") },
                    });
                }
                CommandState::Accepted
            }
            Err(reason) => CommandState::Rejected { reason },
        };
        RobotStatus { stamp: self.now, id, revision: rev, state }
    }

    /// Stops the running command where the arm is.
    pub fn abort(&mut self, reason: &str) -> Option<RobotStatus> {
        let c = self.arm.abort()?;
        self.pending = None;
        Some(RobotStatus { stamp: self.now, id: c.id, revision: c.revision, state: CommandState::Aborted { reason: reason.to_string() } })
    }

    fn set_hand(&mut self, close: bool) {
        for k in 0..self.hand_idx.len() {
            let i = self.hand_idx[k];
            let v = if close { closed(&self.joint_names[i]) } else { 0.0 };
            self.arm.set_joint(i, v);
        }
    }

    /// Advances the world by one physics step.
    pub fn step(&mut self) -> StepOutput {
        let dt = self.dt();
        self.ticks += 1;
        self.now = self.ticks as f64 * dt;
        let mut out = StepOutput { status: std::mem::take(&mut self.out_status), ..Default::default() };
        let progress = self.arm.step(self.now, dt);
        if let Progress::Done = progress {
            if let Some(Pending { id, revision: rev, grasp, part, purpose, .. }) = self.pending.take() {
                if purpose == aip_msgs::Purpose::Return && self.holding.is_some() {
                    // backing off with a part: it goes back to its fixture
                    if let Some(label) = self.put_back() {
                        out.events.push(Event::PutBack { label, at: self.now });
                    }
                    out.status.push(RobotStatus { stamp: self.now, id, revision: rev, state: CommandState::Done });
                } else if grasp == Some(false) && self.holding.is_some() {
                    // an offer is done when the human has taken the part
                    self.offer = Some((id, rev));
                } else if grasp == Some(true) {
                    // a grasp is done when the hand holds a part
                    let state = if self.close_on(&part, &mut out) {
                        CommandState::Done
                    } else {
                        CommandState::Aborted {
                            reason: format!("grasp missed: no {part} within {} m of the hand", self.cfg.grasp_distance),
                        }
                    };
                    out.status.push(RobotStatus { stamp: self.now, id, revision: rev, state });
                } else {
                    out.status.push(RobotStatus { stamp: self.now, id, revision: rev, state: CommandState::Done });
                }
                match grasp {
                    Some(true) => {}
                    // holding a part, opening the hand is offering it: it opens when the
                    // human takes it
                    Some(false) if self.holding.is_some() => self.offering = true,
                    Some(false) => self.set_hand(false),
                    None => {}
                }
            }
        } else if let Progress::Running(f) = progress
            && let Some(Pending { id, revision: rev, reported: last, .. }) = self.pending.as_mut()
            && last.is_none_or(|l| f - l >= 0.1)
        {
            *last = Some(f);
            out.status.push(RobotStatus { stamp: self.now, id: *id, revision: *rev, state: CommandState::Progress { fraction: f } });
        }
        let idle = self.pending.is_none() && self.holding.is_none();
        self.idle_since = if idle { Some(self.idle_since.unwrap_or(self.now)) } else { None };
        self.step_human(&mut out);
        // the handover: the part goes to the human when they want it, their hand is close and the
        // robot's hand has stopped
        if let Some(i) = self.holding {
            let g = self.grasp_position();
            self.grasp_speed = (g - self.last_grasp).norm() / dt;
            self.last_grasp = g;
            let tb = &self.layout.toolbox;
            let wanted = self.scenario.get(self.step_index).cloned().unwrap_or_default();
            let wants = !wanted.is_empty() && tb.interaction_of(&wanted) == tb.interaction_of(&self.parts[i].label);
            // the robot presents the part: a command that ends by opening the hand has finished,
            // no other has started, and the hand is still
            let presented = self.offering && self.pending.is_none() && self.grasp_speed <= self.cfg.handover_speed;
            let near = presented && (self.wrist() - g).norm() <= self.cfg.handover_distance;
            if wants && near && matches!(self.human, Human::Waiting { .. } | Human::Reaching { .. }) {
                self.asking_again = false;
                self.parts[i].place = PartPlace::Human;
                self.holding = None;
                self.offering = false;
                let w = self.wrist();
                if let Arm::Physics(pa) = &mut self.arm {
                    pa.release_to(i, &w);
                }
                self.set_hand(false);
                if let Some((id, rev)) = self.offer.take() {
                    out.status.push(RobotStatus { stamp: self.now, id, revision: rev, state: CommandState::Done });
                }
                out.events.push(Event::Delivered {
                    step: self.step_index,
                    label: self.parts[i].label.clone(),
                    wanted,
                    requested_at: self.requested_at,
                    at: self.now,
                });
                let from = self.wrist();
                // the next reach is drawn now: the hand goes back to where it will start from
                self.next_reach = self.draw_reach(self.step_index + 1);
                let rest = self.next_reach.as_ref().map(|r| r.start).unwrap_or_else(|| self.layout.human_rest());
                self.human = Human::Returning { reach: hand_back(from, rest), t0: self.now };
                self.step_index += 1;
            }
        }
        // parts in the human's hand go where the hand goes
        if let Arm::Physics(pa) = &mut self.arm {
            let w = match &self.human {
                Human::Reaching { reach, t0 } | Human::Returning { reach, t0 } => reach.position(self.now - t0),
                Human::Waiting { at, .. } => *at,
                Human::Working { next: Some(r), .. } => r.start,
                _ => self.layout.human_rest(),
            };
            for (i, p) in self.parts.iter().enumerate() {
                if p.place == PartPlace::Human {
                    pa.move_part(i, &w);
                }
            }
        }
        // the mocap stream
        let every = (self.cfg.physics_rate / self.cfg.mocap_rate).round().max(1.0) as u64;
        if self.ticks.is_multiple_of(every) {
            let w = self.wrist();
            let n = self.cfg.marker_noise;
            let r = self.cfg.marker_resolution;
            let noisy =
                [w.x + n * gauss(&mut self.rng), w.y + n * gauss(&mut self.rng), w.z + n * gauss(&mut self.rng)].map(|x| quantize(x, r));
            self.wrist_seq += 1;
            out.wrist = Some(WristSample { stamp: self.now, seq: self.wrist_seq, position: noisy });
        }
        out
    }

    fn close_on(&mut self, label: &str, out: &mut StepOutput) -> bool {
        self.set_hand(true);
        let g = self.grasp_position();
        let at_hand = |i: usize| {
            matches!(self.parts[i].place, PartPlace::Station(_)) && (self.part_position(i) - g).norm() <= self.cfg.grasp_distance
        };
        let ty = self.layout.toolbox.interaction_of(label);
        // the part asked for, or (when none is left) another of the same type in that fixture
        let near = (0..self.parts.len()).find(|&i| self.parts[i].label == label && at_hand(i)).or_else(|| {
            (0..self.parts.len()).find(|&i| ty.is_some() && self.layout.toolbox.interaction_of(&self.parts[i].label) == ty && at_hand(i))
        });
        match (near, self.holding) {
            (Some(i), None) => {
                self.parts[i].place = PartPlace::Robot;
                if let Arm::Physics(pa) = &mut self.arm {
                    pa.attach(i);
                }
                self.holding = Some(i);
                out.events.push(Event::Grasped { label: self.parts[i].label.clone(), at: self.now });
                true
            }
            _ => {
                out.events.push(Event::GraspMissed { label: label.to_string(), at: self.now });
                false
            }
        }
    }

    /// Puts the held part back at its station (after a wrong pre-trigger).
    pub fn put_back(&mut self) -> Option<String> {
        let i = self.holding.take()?;
        let ty = self.layout.toolbox.interaction_of(&self.parts[i].label).unwrap().to_string();
        let st = self.layout.toolbox.stations[&ty];
        let at = Vector3::new(st[0], st[1], st[2]);
        self.parts[i].place = PartPlace::Station(at);
        self.offering = false;
        if let Arm::Physics(pa) = &mut self.arm {
            pa.release_to(i, &at);
        }
        self.set_hand(false);
        Some(self.parts[i].label.clone())
    }

    /// Draws the reach of step `k` of the scenario.
    fn draw_reach(&mut self, k: usize) -> Option<Reach> {
        let label = self.scenario.get(k)?;
        let ty = self.layout.toolbox.interaction_of(label)?.to_string();
        Some(self.layout.reach_model(&ty).ok()?.sample(&mut self.rng))
    }

    fn step_human(&mut self, out: &mut StepOutput) {
        let now = self.now;
        let next = match &self.human {
            Human::Working { until, next } if now >= *until => {
                let label = self.scenario[self.step_index].clone();
                let ty = self.layout.toolbox.interaction_of(&label).unwrap().to_string();
                let reach = next.clone().expect("the next reach is drawn when work starts");
                if !std::mem::take(&mut self.asking_again) {
                    self.requested_at = now;
                }
                out.events.push(Event::ReachStarted { step: self.step_index, label, interaction: ty, at: now });
                Some(Human::Reaching { reach, t0: now })
            }
            Human::Reaching { reach, t0 } if now - t0 >= reach.duration => Some(Human::Waiting { at: reach.end, since: now }),
            Human::Waiting { at, since } if self.idle_since.is_some_and(|t| now - t.max(*since) >= self.cfg.patience) => {
                // nobody is bringing the part: lower the hand and ask again
                let at = *at;
                out.events.push(Event::AskedAgain {
                    step: self.step_index,
                    label: self.scenario[self.step_index].clone(),
                    waited: now - self.requested_at,
                    at: now,
                });
                let again = self.draw_reach(self.step_index);
                let start = again.as_ref().map(|r| r.start).unwrap_or_else(|| self.layout.human_rest());
                self.next_reach = again;
                self.asking_again = true;
                Some(Human::Returning { reach: hand_back(at, start), t0: now })
            }
            Human::Returning { reach, t0 } if now - t0 >= reach.duration => {
                if self.asking_again {
                    Some(Human::Working { until: now + 1.0, next: self.next_reach.take() })
                } else if self.step_index >= self.scenario.len() {
                    out.events.push(Event::Finished { at: now });
                    Some(Human::Done)
                } else {
                    let w = self.rng.random_range(self.cfg.work_time.0..=self.cfg.work_time.1);
                    let next = self.next_reach.take().or_else(|| self.draw_reach(self.step_index));
                    Some(Human::Working { until: now + w, next })
                }
            }
            _ => None,
        };
        if let Some(h) = next {
            self.human = h;
        }
    }
}

/// The human's hand going back from `from` to `to`: straight, in 1 s.
fn hand_back(from: Vector3<f64>, to: Vector3<f64>) -> Reach {
    Reach { start: from, end: to, duration: 1.0, arc: 0.0, arc_dir: Vector3::z() }
}

/// Paces cell time against the wall clock: `time_scale` cell seconds per wall second
/// (`f64::INFINITY`: as fast as possible). The same world code runs either way.
pub struct Pacer {
    start: std::time::Instant,
    scale: f64,
}

impl Pacer {
    /// Starts the clock.
    pub fn new(time_scale: f64) -> Self {
        Pacer { start: std::time::Instant::now(), scale: time_scale }
    }

    /// Sleeps until the wall clock has caught up with cell time `t`.
    pub fn wait_until(&self, t: f64) {
        if !self.scale.is_finite() {
            return;
        }
        let due = std::time::Duration::from_secs_f64((t / self.scale).max(0.0));
        let el = self.start.elapsed();
        if due > el {
            std::thread::sleep(due - el);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pacer_runs_cell_time_at_the_time_scale() {
        // 0.5 cell seconds at 10x take about 50 ms of wall time; as fast as possible, none
        let p = Pacer::new(10.0);
        let t0 = std::time::Instant::now();
        for k in 1..=50 {
            p.wait_until(k as f64 * 0.01);
        }
        let el = t0.elapsed().as_secs_f64();
        assert!((0.045..0.5).contains(&el), "{el} s");
        let p = Pacer::new(f64::INFINITY);
        let t0 = std::time::Instant::now();
        p.wait_until(1000.0);
        assert!(t0.elapsed().as_secs_f64() < 0.01);
    }

    #[test]
    fn reported_values_carry_the_digits_they_have_and_no_more() {
        // the mocap's resolution: the short decimal, within half a step
        for &(x, r, text) in &[(0.123_456_789_1, 1e-6, "0.123457"), (-1.000_000_49, 1e-6, "-1"), (0.73, 1e-5, "0.73"), (2.0e-7, 1e-6, "0")]
        {
            let q = quantize(x, r);
            assert!((q - x).abs() <= r / 2.0 + 1e-15, "{x} -> {q}");
            assert_eq!(format!("{}", q + 0.0), text, "{x} at {r}");
        }
        assert_eq!(quantize(0.123_456_789, 0.0), 0.123_456_789, "0: not rounded");
        assert!(quantize(f64::NAN, 1e-6).is_nan());
        // an f32 value widened to f64 has ~17 digits; reported, the shortest that reads back
        let wide = -0.735_004_66_f32 as f64;
        assert_eq!(format!("{wide}"), "-0.7350046634674072");
        let short = f32_decimal(wide);
        assert_eq!(format!("{short}"), "-0.73500466");
        assert_eq!(short as f32, wide as f32, "the same f32");
        assert_eq!(f32_decimal(0.0), 0.0);
        assert!(f32_decimal(f64::INFINITY).is_infinite());
    }

    #[test]
    fn joint_states_of_the_physics_arm_are_at_f32_precision_and_the_kinematic_arm_exact() {
        for fidelity in [Fidelity::Physics, Fidelity::Kinematic] {
            let mut w = World::new(WorldConfig { fidelity, ..WorldConfig::default() }, vec!["FP".into()]).unwrap();
            for _ in 0..50 {
                w.step();
            }
            let js = w.joint_state();
            for (k, v) in js.q.iter().chain(&js.qdot).enumerate() {
                match fidelity {
                    Fidelity::Physics => {
                        assert_eq!(*v, f32_decimal(*v), "value {k}: {v} is not at f32 precision");
                    }
                    Fidelity::Kinematic => assert_eq!(*v, w.arm.q().iter().chain(w.arm.qdot()).nth(k).copied().unwrap()),
                }
            }
        }
    }

    #[test]
    fn a_human_nobody_serves_asks_again_after_their_patience() {
        // no command ever comes: with the default patience the human lowers the hand and
        // reaches again for the same part, again and again; without patience they wait
        let reaches = |patience: f64| -> Vec<(usize, f64)> {
            let cfg = WorldConfig { patience, ..WorldConfig::default() };
            let mut w = World::new(cfg, vec!["FP".into(), "SP".into()]).unwrap();
            let mut seen = vec![];
            let mut first = None;
            while w.now() < 90.0 {
                for e in w.step().events {
                    match e {
                        Event::ReachStarted { step, at, .. } => {
                            first.get_or_insert(at);
                            seen.push((step, at));
                        }
                        Event::AskedAgain { step, label, waited, at } => {
                            // said before each new reach, the wait counted from the first one
                            assert_eq!((step, label.as_str()), (0, "FP"));
                            assert!((waited - (at - first.unwrap())).abs() < 1e-9, "{waited} s at {at}");
                            assert!(at > seen.last().unwrap().1 + 10.0, "after the patience: {at} {seen:?}");
                            seen.push((usize::MAX, at));
                        }
                        other => panic!("nothing but reaches happens: {other:?}"),
                    }
                }
            }
            // every ask-again is followed by its reach
            for p in seen.windows(2).filter(|p| p[0].0 == usize::MAX) {
                assert_eq!(p[1].0, 0, "{seen:?}");
            }
            let asked = seen.iter().filter(|s| s.0 == usize::MAX).count();
            seen.retain(|s| s.0 != usize::MAX);
            assert_eq!(asked, seen.len() - 1, "one ask-again per repeated reach: {seen:?}");
            seen
        };
        let patient = reaches(10.0);
        assert!(patient.len() >= 3, "{patient:?}");
        assert!(patient.iter().all(|(step, _)| *step == 0), "always the first part: {patient:?}");
        for p in patient.windows(2) {
            // the reach (1.1-2.3 s for a plate), the patience, 1 s back and 1 s before reaching
            let gap = p[1].1 - p[0].1;
            assert!((12.0..=15.0).contains(&gap), "{gap} s between two reaches: {patient:?}");
        }
        let forever = reaches(f64::INFINITY);
        assert_eq!(forever.len(), 1, "{forever:?}");
        assert_eq!(forever[0].1, patient[0].1, "the first reach is the same");
    }

    #[test]
    fn a_world_that_cannot_run_is_refused_by_the_field_that_is_wrong() {
        let refused = |cfg: WorldConfig| World::new(cfg, vec!["FP".into()]).err().expect("refused");
        let e = refused(WorldConfig { work_time: (5.0, 2.0), ..WorldConfig::default() });
        assert!(e.starts_with("work_time: [5, 2] s") && e.contains("minimum is above"), "{e}");
        let e = refused(WorldConfig { work_time: (-1.0, 2.0), ..WorldConfig::default() });
        assert!(e.starts_with("work_time"), "{e}");
        let e = refused(WorldConfig { work_time: (1.0, f64::INFINITY), ..WorldConfig::default() });
        assert!(e.starts_with("work_time"), "{e}");
        for p in [0.0, -3.0, f64::NAN] {
            let e = refused(WorldConfig { patience: p, ..WorldConfig::default() });
            assert!(e.starts_with("patience"), "{e}");
        }
        let e = refused(WorldConfig { mocap_rate: 0.0, ..WorldConfig::default() });
        assert!(e.starts_with("mocap_rate"), "{e}");
        // a fixed work time and a human who never asks again are fine
        let cfg = WorldConfig { work_time: (2.0, 2.0), patience: f64::INFINITY, ..WorldConfig::default() };
        assert!(World::new(cfg, vec!["FP".into()]).is_ok());
    }

    #[test]
    fn the_wrist_stream_has_the_mocap_rate_and_marker_noise() {
        let cfg = WorldConfig { mocap_rate: 100.0, marker_noise: 0.002, ..WorldConfig::default() };
        let mut w = World::new(cfg, vec!["FP".into()]).unwrap();
        let mut samples = vec![];
        for _ in 0..2000 {
            let out = w.step();
            if let Some(s) = out.wrist {
                samples.push((s, w.wrist()));
            }
        }
        assert_eq!(samples.len(), 200, "100 Hz over 2 s");
        assert!(samples.windows(2).all(|p| p[1].0.seq == p[0].0.seq + 1 && (p[1].0.stamp - p[0].0.stamp - 0.01).abs() < 1e-9));
        // reported at the mocap's resolution (1 um): no more than 6 decimals
        assert!(samples.iter().all(|(s, _)| s.position.iter().all(|&x| quantize(x, 1e-6) == x)));
        let err: Vec<f64> = samples.iter().map(|(s, truth)| s.position[0] - truth.x).collect();
        let (m, sd) = aip_core::stats::mean_std(&err);
        assert!(m.abs() < 0.0006 && (sd - 0.002).abs() < 0.0005, "noise mean {m}, std {sd}");
    }
}
