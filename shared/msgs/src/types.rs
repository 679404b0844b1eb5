//! The payload types, one per key (see [`crate::keys`]). Times are cell seconds (the `clock`
//! topic's time base, sim time in simulation). Every type is versioned by its
//! [`Message::VERSION`](crate::Message::VERSION): a change to a type's fields bumps it.
//!
//! Postcard is not self-describing: fields are never skipped, every `Option` is written.

use serde::{Deserialize, Serialize};

use crate::Message;

macro_rules! message {
    ($t:ty, $schema:literal, $version:literal) => {
        impl Message for $t {
            const SCHEMA: &'static str = $schema;
            const VERSION: u32 = $version;
        }
    };
}

/// `clock`: the cell's time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Clock {
    /// Cell time, seconds since the cell started.
    pub t: f64,
    /// How many cell seconds pass per wall second (1 = real time).
    pub time_scale: f64,
    /// Increases by one per tick.
    pub seq: u64,
}
message!(Clock, "aip.Clock", 1);

/// `human/wrist`: one wrist marker sample, as a mocap system gives it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WristSample {
    /// Cell time of the sample.
    pub stamp: f64,
    /// Increases by one per sample; a gap means lost samples.
    pub seq: u64,
    /// Marker position in the cell frame (m).
    pub position: [f64; 3],
}
message!(WristSample, "aip.WristSample", 1);

/// `robot/joint_state`: the robot's joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct JointState {
    /// Cell time.
    pub stamp: f64,
    /// Increases by one per message.
    pub seq: u64,
    /// Joint names, arm then hand, in the URDF's order.
    pub names: Vec<String>,
    /// Positions (rad or m).
    pub q: Vec<f64>,
    /// Velocities.
    pub qdot: Vec<f64>,
}
message!(JointState, "aip.JointState", 1);

/// What a robot command is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Purpose {
    /// From rest to the pre-grasp of a part (pre-triggered or reactive).
    PreGrasp,
    /// Grasp the part and hand it over (the conditioned handover trajectory).
    Handover,
    /// Back off from a wrong pre-grasp (the contingency trajectory).
    Return,
    /// Back to the rest posture.
    Home,
    /// Version 2: to the hedging posture between the stations, to wait there while the
    /// forecast of the next part is too unsure to pre-grasp one (`primitives/decision`).
    Hedge,
}

/// One point of a joint trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrajectoryPoint {
    /// Seconds from the trajectory's start.
    pub t: f64,
    /// Joint positions, in `JointTrajectory::joints` order.
    pub q: Vec<f64>,
    /// Joint velocities (may be empty: then derived from `q`).
    pub qdot: Vec<f64>,
}

/// A joint-space trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct JointTrajectory {
    /// Joint names of the columns.
    pub joints: Vec<String>,
    /// Points with strictly increasing `t`.
    pub points: Vec<TrajectoryPoint>,
}

/// `robot/command`: a trajectory to execute.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RobotCommand {
    /// Command id; a newer revision of the same id replaces the rest of the running trajectory.
    pub id: u64,
    /// 0 for the first version, increasing as the handover is re-conditioned.
    pub revision: u32,
    /// What the motion is for.
    pub purpose: Purpose,
    /// Task step (0-based) the command serves.
    pub step: u32,
    /// Label of the part involved (e.g. `FP`, `SC`).
    pub part: String,
    /// Cell time at which the trajectory's `t = 0` is meant to be.
    pub start: f64,
    /// The motion.
    pub trajectory: JointTrajectory,
    /// Close the hand at the end (grasp) / open it at the end (release).
    pub grasp: Option<bool>,
}
impl Message for RobotCommand {
    const SCHEMA: &'static str = "aip.RobotCommand";
    /// Version 2 adds the purpose `hedge`.
    const VERSION: u32 = 2;
    // the arm validates every number (aip_cell::trajectory) and answers `Rejected` with the
    // point and the joint, which a decoder's refusal could not tell the sender
    const DECODE_REFUSES_NON_FINITE: bool = false;

    /// Version 1 is version 2 without the purpose `hedge`: read as it is.
    fn decode_version(version: u32, bytes: &[u8], codec: crate::Codec) -> Option<Result<Self, String>> {
        (version == 1).then(|| crate::codec::decode_bytes::<RobotCommand>(bytes, codec))
    }
}

/// State of a command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CommandState {
    /// Accepted and started.
    Accepted,
    /// Running; fraction of the trajectory's duration done.
    Progress { fraction: f64 },
    /// Reached the end.
    Done,
    /// Stopped before the end (replaced, pre-empted, a fault).
    Aborted { reason: String },
    /// Not started: it violated a limit, held NaN, named unknown joints.
    Rejected { reason: String },
}

/// `robot/status`: what happened to a command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RobotStatus {
    /// Cell time.
    pub stamp: f64,
    /// The command id.
    pub id: u64,
    /// Its revision.
    pub revision: u32,
    /// Its state.
    pub state: CommandState,
}
message!(RobotStatus, "aip.RobotStatus", 1);

/// `task/action`: the human's action as confirmed by recognition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TaskAction {
    /// Cell time of the confirmation.
    pub stamp: f64,
    /// 0-based step index in the assembly.
    pub step: u32,
    /// Confirmed part label.
    pub label: String,
    /// Recognised interaction type (e.g. `plate`, `screw`).
    pub interaction: String,
    /// The label that had been predicted for this step, if any.
    pub predicted: Option<String>,
}
message!(TaskAction, "aip.TaskAction", 1);

/// One outcome of a predictive distribution and its probability.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Probability {
    /// A label (`FP`) or an interaction type (`plate`).
    pub name: String,
    /// Its probability (0..1).
    pub p: f64,
}

/// `sequence/prediction`: the next part after the confirmed history: eq. (1) (`predictor`
/// `nn`) or the probabilistic predictor (`forecast`, with the distribution).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
pub struct Prediction {
    /// Cell time.
    pub stamp: f64,
    /// Number of confirmed actions the prediction is based on (`K`).
    pub history_len: u32,
    /// Predicted next label `S*[K+1]`, none when waiting or complete.
    pub next: Option<String>,
    /// The whole predicted sequence `S*`.
    pub sequence: Vec<String>,
    /// Nearest row of the table.
    pub row: Option<u64>,
    /// Its distance over the `K` steps.
    pub distance: Option<u64>,
    /// Share of the rows at that distance agreeing on `next` (`nn`); `P(next)` (`forecast`).
    pub confidence: Option<f64>,
    /// Version 2: which predictor answered: `nn` (eq. 1) or `forecast`; empty from a version 1
    /// sender.
    #[serde(default)]
    pub predictor: String,
    /// Version 2: `P(label | history)` per label of the toolbox (`forecast`; empty from `nn`).
    #[serde(default)]
    pub labels: Vec<Probability>,
    /// Version 2: `P(type | history)` per interaction type (`forecast`; empty from `nn`).
    #[serde(default)]
    pub types: Vec<Probability>,
}

impl Message for Prediction {
    const SCHEMA: &'static str = "aip.Prediction";
    const VERSION: u32 = 2;

    /// Version 1 (eq. 1 only, no distribution) is read, its new fields empty.
    fn decode_version(version: u32, bytes: &[u8], codec: crate::Codec) -> Option<Result<Self, String>> {
        #[derive(Deserialize)]
        struct V1 {
            stamp: f64,
            history_len: u32,
            next: Option<String>,
            sequence: Vec<String>,
            row: Option<u64>,
            distance: Option<u64>,
            confidence: Option<f64>,
        }
        (version == 1).then(|| {
            crate::codec::decode_bytes::<V1>(bytes, codec).map(|v| Prediction {
                stamp: v.stamp,
                history_len: v.history_len,
                next: v.next,
                sequence: v.sequence,
                row: v.row,
                distance: v.distance,
                confidence: v.confidence,
                predictor: String::new(),
                labels: vec![],
                types: vec![],
            })
        })
    }
}

/// One motion the executive weighed while the human works, and its expected wait.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DecisionOption {
    /// `rest`, `hedge` or `pregrasp`.
    pub motion: String,
    /// The interaction type pre-grasped (`pregrasp` only).
    pub interaction: Option<String>,
    /// Expected wait (s) from the human's reach onset to the part in the hand.
    pub expected_wait_s: f64,
}

/// `primitives/decision`: what the robot does while the human works, before the request, and
/// the expected waits it was chosen on (`aip_core::pretrigger`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Decision {
    /// Cell time.
    pub stamp: f64,
    /// Task step (0-based) the decision is for.
    pub step: u32,
    /// `always` (the paper: pre-grasp the predicted part) or `expected` (the motion of the
    /// least expected wait).
    pub rule: String,
    /// The motion taken: `rest`, `hedge` or `pregrasp`.
    pub motion: String,
    /// The interaction type pre-grasped (`pregrasp`).
    pub interaction: Option<String>,
    /// The part pre-grasped (`pregrasp`).
    pub part: Option<String>,
    /// `P(type)` the expectation is over: the forecast's, or one-hot on eq. (1)'s prediction.
    pub types: Vec<Probability>,
    /// How long the human has been working since the last handover (s).
    pub worked_s: f64,
    /// The expected remaining work (s), over the work times observed so far; `None` when none
    /// is observed yet (taken as longer than any motion).
    pub remaining_s: Option<f64>,
    /// The work times observed so far that the expectation is over.
    pub work_samples: u32,
    /// The time recognition is expected to take from the reach onset to its decision (s).
    pub decide_s: f64,
    /// Every motion weighed: rest, the hedge (when the cell has one), a pre-grasp per type.
    pub options: Vec<DecisionOption>,
    /// Expected wait of the motion taken minus that of staying at rest (s; negative = saves).
    pub expected_gain_s: f64,
}
message!(Decision, "aip.Decision", 1);

/// Why an offer did not end in the human's hand, in [`ExecutiveEventKind::Refused`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RefusalCause {
    /// The handover motion ended and the human did not take the part within the executive's
    /// offer timeout: the recognised type, or the place, was not what the human wanted.
    NotTaken,
    /// The grasp at the station was aborted (no such part there): what was recognised cannot
    /// be what is wanted.
    GraspAborted,
}

/// What the executive concluded, in [`ExecutiveEvent`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ExecutiveEventKind {
    /// An offer was refused; the robot backs off with the part and switches (or places, or
    /// gives up: the events that follow say which).
    Refused {
        /// The part offered.
        part: String,
        /// Its interaction type.
        interaction: String,
        /// The offer was at the observed hand (the fallback), not on the type's primitive.
        placed: bool,
        /// Why.
        cause: RefusalCause,
    },
    /// The part is offered at the observed hand (inverse kinematics to the latest wrist
    /// position plus the type's handover offset), not on a primitive: its primitive's offer
    /// ended out of the resting hand's reach, or every interaction's primitive handover was
    /// refused.
    Placed {
        /// The part offered.
        part: String,
        /// Its interaction type.
        interaction: String,
        /// Where its grasp frame goes (cell frame, m).
        target: [f64; 3],
    },
    /// Every part was refused, on the primitives and at the hand (or the hand was out of the
    /// arm's reach): the part goes back, the step's confirmed action is withdrawn, and the
    /// next reach is recognised afresh.
    GaveUp {
        /// The part in the robot's hand, put back (empty: none).
        part: String,
        /// The step's first reach onset (cell s): its wait still counts from there.
        requested_at: Option<f64>,
    },
}

/// `primitives/event`: what the executive concluded from the cell, beyond its commands: a
/// refused offer, the fallback to an offer at the observed hand, a reach given up. Durable
/// (never dropped); a real cell's operator interface can show it, the recorder keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ExecutiveEvent {
    /// Cell time.
    pub stamp: f64,
    /// Task step (0-based).
    pub step: u32,
    /// What happened.
    pub event: ExecutiveEventKind,
}
message!(ExecutiveEvent, "aip.ExecutiveEvent", 1);

/// `sequence/predict` request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PredictRequest {
    /// Confirmed labels so far.
    pub history: Vec<String>,
}
message!(PredictRequest, "aip.PredictRequest", 1);

/// `sequence/predict` reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PredictReply {
    /// The prediction.
    Ok(Prediction),
    /// The history could not be matched (unknown label, too long).
    Error { message: String },
}
message!(PredictReply, "aip.PredictReply", 1);

/// One interaction's score in a recognition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct InteractionScore {
    /// Interaction name.
    pub name: String,
    /// `p(n | y*)`, eq. (4).
    pub posterior: f64,
    /// `log p(y* | n)`, eq. (5).
    pub log_likelihood: f64,
    /// Version 2: the movement's duration estimated under this interaction (posterior mean, s;
    /// phase estimation), `None` when not estimated (a version 1 sender).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Version 2: its posterior standard deviation (s).
    #[serde(default)]
    pub duration_std_s: Option<f64>,
    /// Version 2: the estimated phase (0..1) of the latest sample under this interaction.
    #[serde(default)]
    pub phase: Option<f64>,
    /// Version 3: the movement's onset estimated under this interaction (cell s): the reach
    /// detector's dated onset plus the posterior mean over the candidate onsets, or the dated
    /// onset itself when the onset is not estimated; `None` from an earlier sender.
    #[serde(default)]
    pub onset_s: Option<f64>,
    /// Version 3: its posterior standard deviation (s; 0 when the onset is not estimated).
    #[serde(default)]
    pub onset_std_s: Option<f64>,
}

/// `primitives/recognition`: eq. (4)–(6) as samples arrive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Recognition {
    /// Cell time.
    pub stamp: f64,
    /// Task step.
    pub step: u32,
    /// Observed fraction of the human's movement (phase of the last sample).
    pub observed_fraction: f64,
    /// Number of wrist samples used.
    pub samples: u32,
    /// One score per interaction.
    pub scores: Vec<InteractionScore>,
    /// Version 2: the estimated phase (0..1) of the latest sample under the most probable
    /// interaction; `None` from a version 1 sender.
    #[serde(default)]
    pub phase: Option<f64>,
    /// Version 3: the reach's onset as the reach detector dated it (cell s), where the phase
    /// of every sample counts from; `None` from an earlier sender.
    #[serde(default)]
    pub onset: Option<f64>,
}

impl Message for Recognition {
    const SCHEMA: &'static str = "aip.Recognition";
    const VERSION: u32 = 3;

    /// Version 1 (no phase estimation) and version 2 (no onsets) are read, the fields they
    /// lack `None`.
    fn decode_version(version: u32, bytes: &[u8], codec: crate::Codec) -> Option<Result<Self, String>> {
        #[derive(Deserialize)]
        struct ScoreV1 {
            name: String,
            posterior: f64,
            log_likelihood: f64,
        }
        #[derive(Deserialize)]
        struct V1 {
            stamp: f64,
            step: u32,
            observed_fraction: f64,
            samples: u32,
            scores: Vec<ScoreV1>,
        }
        #[derive(Deserialize)]
        struct ScoreV2 {
            name: String,
            posterior: f64,
            log_likelihood: f64,
            duration_s: Option<f64>,
            duration_std_s: Option<f64>,
            phase: Option<f64>,
        }
        #[derive(Deserialize)]
        struct V2 {
            stamp: f64,
            step: u32,
            observed_fraction: f64,
            samples: u32,
            scores: Vec<ScoreV2>,
            phase: Option<f64>,
        }
        let v2 = match version {
            1 => crate::codec::decode_bytes::<V1>(bytes, codec).map(|v| V2 {
                stamp: v.stamp,
                step: v.step,
                observed_fraction: v.observed_fraction,
                samples: v.samples,
                scores: v
                    .scores
                    .into_iter()
                    .map(|s| ScoreV2 {
                        name: s.name,
                        posterior: s.posterior,
                        log_likelihood: s.log_likelihood,
                        duration_s: None,
                        duration_std_s: None,
                        phase: None,
                    })
                    .collect(),
                phase: None,
            }),
            2 => crate::codec::decode_bytes::<V2>(bytes, codec),
            _ => return None,
        };
        Some(v2.map(|v| {
            Recognition {
                stamp: v.stamp,
                step: v.step,
                observed_fraction: v.observed_fraction,
                samples: v.samples,
                scores: v
                    .scores
                    .into_iter()
                    .map(|s| InteractionScore {
                        name: s.name,
                        posterior: s.posterior,
                        log_likelihood: s.log_likelihood,
                        duration_s: s.duration_s,
                        duration_std_s: s.duration_std_s,
                        phase: s.phase,
                        onset_s: None,
                        onset_std_s: None,
                    })
                    .collect(),
                phase: v.phase,
                onset: None,
            }
        }))
    }
}

/// `task/handover`: one handover, the waiting-time metric.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Handover {
    /// Task step (0-based).
    pub step: u32,
    /// Part handed over.
    pub label: String,
    /// Its interaction type.
    pub interaction: String,
    /// Cell time the human's reach started (the request).
    pub requested_at: f64,
    /// Cell time the part was in the human's hand.
    pub delivered_at: f64,
    /// `delivered_at - requested_at`.
    pub wait_s: f64,
    /// Was a pre-grasp started before the request?
    pub pretriggered: bool,
    /// Was the pre-triggered part the right one (false when not pre-triggered).
    pub correct: bool,
    /// The part the human really wanted, where known (simulation).
    pub true_label: Option<String>,
}
message!(Handover, "aip.Handover", 1);

/// What happened in the simulated cell (the simulation's ground truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SimEventKind {
    /// The human started reaching for the next part: the request.
    ReachStarted {
        /// Task step (0-based).
        step: u32,
        /// The part the human wants.
        label: String,
        /// Its interaction type.
        interaction: String,
    },
    /// The hand closed on a part at its station.
    Grasped {
        /// The part's label.
        label: String,
    },
    /// The hand closed with no matching part within reach.
    GraspMissed {
        /// The label the command asked for.
        label: String,
    },
    /// A part is in the human's hand.
    Delivered {
        /// Task step.
        step: u32,
        /// The part handed over.
        label: String,
        /// The part the human wanted (a part of the right type but another label is taken,
        /// and counted as wrong by whoever reads this).
        wanted: String,
        /// When the reach started.
        requested_at: f64,
    },
    /// A `return` command put the part in the hand back in its fixture.
    PutBack {
        /// The part's label.
        label: String,
    },
    /// The human has every part of the scenario.
    Finished,
    /// Version 2: the human, left waiting with the hand out while the robot did nothing for
    /// them for their patience, lowers the hand to reach again for the same part (a second
    /// `reach_started` of the same step follows). Their wait still counts from the first reach.
    AskedAgain {
        /// Task step.
        step: u32,
        /// The part the human wants.
        label: String,
        /// How long they had waited since the first reach (s).
        waited_s: f64,
    },
}

/// `sim/event`: one event of the simulated cell, so that recordings and `aip cell` can score
/// the executive against the truth. A real cell has no such topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimEvent {
    /// Cell time.
    pub stamp: f64,
    /// Increases by one per event.
    pub seq: u64,
    /// What happened.
    pub event: SimEventKind,
}
impl Message for SimEvent {
    const SCHEMA: &'static str = "aip.SimEvent";
    /// Version 2 adds the event `asked_again`.
    const VERSION: u32 = 2;

    /// Version 1 is version 2 without the event `asked_again`: read as it is.
    fn decode_version(version: u32, bytes: &[u8], codec: crate::Codec) -> Option<Result<Self, String>> {
        (version == 1).then(|| crate::codec::decode_bytes::<SimEvent>(bytes, codec))
    }
}

/// Where a part is, in [`SimScene`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PartPlace {
    /// In its station's fixture.
    Station,
    /// In the robot's hand.
    Robot,
    /// Handed over: with the human.
    Human,
}

/// One part of the toolbox in [`SimScene`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PartPose {
    /// Label (`FP`, `SC`, ...).
    pub label: String,
    /// Its interaction type (`plate`, `screw`): the part's shape.
    pub interaction: String,
    /// Where it is.
    pub place: PartPlace,
    /// Its centre in the cell frame (m).
    pub position: [f64; 3],
    /// Its orientation in the cell frame, quaternion `[x, y, z, w]`.
    pub orientation: [f64; 4],
}

/// `sim/scene`: the simulated cell's ground truth of what moves besides the robot (the parts and
/// the human's wrist, without marker noise), for 3D views. A real cell has none (its parts can
/// come from a perception node publishing the same type).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimScene {
    /// Cell time.
    pub stamp: f64,
    /// Increases by one per message.
    pub seq: u64,
    /// The human's true wrist position in the cell frame (m).
    pub wrist: [f64; 3],
    /// Every part of the toolbox.
    pub parts: Vec<PartPose>,
}
message!(SimScene, "aip.SimScene", 1);

/// `primitives/handover_point`: where eq. (7) expects the human's hand at the end of the
/// movement (phase 1), with its uncertainty, each time the handover is (re-)conditioned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct HandoverPoint {
    /// Cell time of the conditioning.
    pub stamp: f64,
    /// Task step (0-based).
    pub step: u32,
    /// The part being handed over.
    pub part: String,
    /// Its interaction type.
    pub interaction: String,
    /// Posterior mean of the human's wrist at phase 1, cell frame (m).
    pub position: [f64; 3],
    /// Its posterior covariance (m², row-major 3x3, symmetric).
    pub covariance: [f64; 9],
    /// Where the robot's grasp frame is planned to meet it (`position` plus the type's handover
    /// offset, m).
    pub grasp_target: [f64; 3],
    /// Wrist samples conditioned on (0: the hand's position now taken as the end).
    pub samples: u32,
}
message!(HandoverPoint, "aip.HandoverPoint", 1);
