//! The one module that spells aip's key expressions. Every key is `aip/{cell}/...`; nothing
//! else in the code base writes a key string.

use std::fmt;
use std::marker::PhantomData;

/// Root of every key.
pub const ROOT: &str = "aip";

/// A cell id that cannot be part of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cell id {0:?} is not valid: use letters, digits, '-' and '_' (no '/', '*', '$', '#', '?', spaces)")]
pub struct BadCellId(pub String);

/// A topic of the cell: each has one key and one payload type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// `clock`: cell time, arm-sim → all. Payload [`crate::Clock`].
    Clock,
    /// `human/wrist`: wrist marker, arm-sim or a mocap bridge → primitives, recorder. Payload [`crate::WristSample`].
    HumanWrist,
    /// `robot/joint_state`: arm and hand joints, arm-sim → primitives, recorder. Payload [`crate::JointState`].
    RobotJointState,
    /// `robot/command`: joint trajectory with an id and a purpose, primitives → arm-sim. Payload [`crate::RobotCommand`].
    RobotCommand,
    /// `robot/status`: progress / done / aborted per command id, arm-sim → primitives. Payload [`crate::RobotStatus`].
    RobotStatus,
    /// `task/action`: the human's action as confirmed by recognition, primitives → sequencer. Payload [`crate::TaskAction`].
    TaskAction,
    /// `sequence/prediction`: predicted next action and sequence, sequencer → primitives. Payload [`crate::Prediction`].
    SequencePrediction,
    /// `sequence/predict`: queryable on the sequencer; request [`crate::PredictRequest`], reply [`crate::PredictReply`].
    SequencePredict,
    /// `primitives/recognition`: posterior over interaction types, primitives → anyone. Payload [`crate::Recognition`].
    PrimitivesRecognition,
    /// `task/handover`: per step timing, the waiting-time metric, primitives → anyone. Payload [`crate::Handover`].
    TaskHandover,
    /// `sim/event`: the simulated cell's ground truth (what the human wanted, what they got), arm-sim → recorder, `aip cell`. Payload [`crate::SimEvent`]. A real cell has none.
    SimEvent,
    /// `sim/scene`: where the parts and the human's wrist truly are, arm-sim → 3D views. Payload [`crate::SimScene`]. A real cell has none.
    SimScene,
    /// `primitives/handover_point`: eq. (7)'s expected handover point and its covariance, primitives → 3D views. Payload [`crate::HandoverPoint`].
    PrimitivesHandoverPoint,
    /// `primitives/caught_up`: the newest cell time the executive has handled (the older of its newest wrist and joint-state stamps), primitives → arm-sim, which does not run ahead of it by more than its `--max-ahead`. Payload [`crate::Clock`]. A real robot does not wait.
    PrimitivesCaughtUp,
    /// `primitives/decision`: what the robot does while the human works (rest, hedge, pre-grasp) and the expected waits it weighed, primitives → recorder, anyone. Payload [`crate::Decision`].
    PrimitivesDecision,
    /// `primitives/event`: what the executive concluded (an offer refused, the fallback to an offer at the observed hand, a reach given up), primitives → recorder, anyone. Payload [`crate::ExecutiveEvent`].
    PrimitivesEvent,
    /// `viz/tf`: every link's transform, one message per joint-state sample taken, robot-state publisher → Foxglove. Payload `foxglove.FrameTransforms`.
    VizTransforms,
    /// `viz/scene`: the cell as 3D entities (robot links, table, stations, parts, human, handover point, label). Payload `foxglove.SceneUpdate`.
    VizScene,
    /// `viz/handover_path`: the grasp frame's path along the newest handover command. Payload `foxglove.PosesInFrame`.
    VizHandoverPath,
    /// `viz/log`: the cell's events as log lines. Payload `foxglove.Log`.
    VizLog,
}

/// How many samples the publisher of a durable topic keeps for late or reconnecting
/// subscribers ([`Topic::is_durable`]): more than one whole assembly's actions, handovers,
/// predictions and events; for commands and their status, the last minutes of a cell at 10x.
pub const DURABLE_CACHE: usize = 512;

/// How many commands the executive's `robot/command` publisher keeps: a command is a whole
/// trajectory (~20 kB), so 512 of them were ~10 MB, and the restarted recorder's history query
/// had that much replied at once, which held the executive's link long enough for zenoh to close
/// it (the compose cell stalled). 64 are more than a router restart's worth (the executive revises
/// at most a few times a second), ~1.3 MB.
pub const COMMAND_CACHE: usize = 64;

/// The prefix (after `aip/{cell}/`) of the keys carrying Foxglove's schemas.
pub const VIZ_PREFIX: &str = "viz/";

impl Topic {
    /// Every topic.
    pub const ALL: [Topic; 20] = [
        Topic::Clock,
        Topic::HumanWrist,
        Topic::RobotJointState,
        Topic::RobotCommand,
        Topic::RobotStatus,
        Topic::TaskAction,
        Topic::SequencePrediction,
        Topic::SequencePredict,
        Topic::PrimitivesRecognition,
        Topic::TaskHandover,
        Topic::SimEvent,
        Topic::SimScene,
        Topic::PrimitivesHandoverPoint,
        Topic::PrimitivesCaughtUp,
        Topic::PrimitivesDecision,
        Topic::PrimitivesEvent,
        Topic::VizTransforms,
        Topic::VizScene,
        Topic::VizHandoverPath,
        Topic::VizLog,
    ];

    /// The key suffix after `aip/{cell}/`.
    pub fn suffix(self) -> &'static str {
        match self {
            Topic::Clock => "clock",
            Topic::HumanWrist => "human/wrist",
            Topic::RobotJointState => "robot/joint_state",
            Topic::RobotCommand => "robot/command",
            Topic::RobotStatus => "robot/status",
            Topic::TaskAction => "task/action",
            Topic::SequencePrediction => "sequence/prediction",
            Topic::SequencePredict => "sequence/predict",
            Topic::PrimitivesRecognition => "primitives/recognition",
            Topic::TaskHandover => "task/handover",
            Topic::SimEvent => "sim/event",
            Topic::SimScene => "sim/scene",
            Topic::PrimitivesHandoverPoint => "primitives/handover_point",
            Topic::PrimitivesCaughtUp => "primitives/caught_up",
            Topic::PrimitivesDecision => "primitives/decision",
            Topic::PrimitivesEvent => "primitives/event",
            Topic::VizTransforms => "viz/tf",
            Topic::VizScene => "viz/scene",
            Topic::VizHandoverPath => "viz/handover_path",
            Topic::VizLog => "viz/log",
        }
    }

    /// How a publication on this topic is delivered when a receiver or the network cannot keep
    /// up: a *stream* (samples superseded by the next one: wrist, joint states, clock, the
    /// recognition, the 3D scene) is dropped (zenoh's `CongestionControl::Drop`, its default), so
    /// a slow receiver never stalls the sender; everything else (commands, their status, the
    /// task's actions and handovers, predictions, the simulator's events, the executive's
    /// caught-up time) is never dropped: the publisher waits (`CongestionControl::Block`).
    pub fn is_stream(self) -> bool {
        matches!(
            self,
            Topic::Clock
                | Topic::HumanWrist
                | Topic::RobotJointState
                | Topic::PrimitivesRecognition
                | Topic::SimScene
                | Topic::PrimitivesHandoverPoint
                | Topic::VizTransforms
                | Topic::VizScene
                | Topic::VizHandoverPath
                | Topic::VizLog
        )
    }

    /// Whether every sample on this topic matters to someone who joins late or lost the router
    /// for a while: the task's actions and handovers, the robot's commands and their status, the
    /// predictions and the simulator's events. Their publishers keep the last
    /// [`DURABLE_CACHE`] samples and announce their sequence numbers; their subscribers notice a
    /// gap and ask for what they missed (zenoh-ext's advanced publishers and subscribers, under
    /// `aip/{cell}/{topic}/@adv/...`). The recorder also asks for the cached history when it
    /// starts. Streams are superseded by the next sample and are not cached.
    pub fn is_durable(self) -> bool {
        matches!(
            self,
            Topic::TaskAction
                | Topic::TaskHandover
                | Topic::RobotCommand
                | Topic::RobotStatus
                | Topic::SequencePrediction
                | Topic::PrimitivesDecision
                | Topic::PrimitivesEvent
                | Topic::SimEvent
        )
    }

    /// How many samples a durable topic's publisher keeps ([`DURABLE_CACHE`]; [`COMMAND_CACHE`]
    /// for `robot/command`); 0 for the others.
    pub fn cache_size(self) -> usize {
        match self {
            Topic::RobotCommand => COMMAND_CACHE,
            t if t.is_durable() => DURABLE_CACHE,
            _ => 0,
        }
    }

    /// The schema name of the payload published on this topic (for `sequence/predict`, the reply).
    pub fn schema(self) -> &'static str {
        use crate::Message;
        match self {
            Topic::Clock => crate::Clock::SCHEMA,
            Topic::HumanWrist => crate::WristSample::SCHEMA,
            Topic::RobotJointState => crate::JointState::SCHEMA,
            Topic::RobotCommand => crate::RobotCommand::SCHEMA,
            Topic::RobotStatus => crate::RobotStatus::SCHEMA,
            Topic::TaskAction => crate::TaskAction::SCHEMA,
            Topic::SequencePrediction => crate::Prediction::SCHEMA,
            Topic::SequencePredict => crate::PredictReply::SCHEMA,
            Topic::PrimitivesRecognition => crate::Recognition::SCHEMA,
            Topic::TaskHandover => crate::Handover::SCHEMA,
            Topic::SimEvent => crate::SimEvent::SCHEMA,
            Topic::SimScene => crate::SimScene::SCHEMA,
            Topic::PrimitivesHandoverPoint => crate::HandoverPoint::SCHEMA,
            Topic::PrimitivesCaughtUp => crate::Clock::SCHEMA,
            Topic::PrimitivesDecision => crate::Decision::SCHEMA,
            Topic::PrimitivesEvent => crate::ExecutiveEvent::SCHEMA,
            Topic::VizTransforms => crate::foxglove::FrameTransforms::SCHEMA,
            Topic::VizScene => crate::foxglove::SceneUpdate::SCHEMA,
            Topic::VizHandoverPath => crate::foxglove::PosesInFrame::SCHEMA,
            Topic::VizLog => crate::foxglove::Log::SCHEMA,
        }
    }
}

/// A topic together with its payload type, so that publishing or subscribing the wrong type on
/// a key is a compile error: `node.subscriber(topics::HUMAN_WRIST)` yields
/// [`crate::WristSample`]s. One constant per key in [`topics`].
pub struct TypedTopic<M> {
    /// The topic.
    pub topic: Topic,
    _m: PhantomData<fn() -> M>,
}

impl<M> TypedTopic<M> {
    const fn new(topic: Topic) -> Self {
        TypedTopic { topic, _m: PhantomData }
    }
}

impl<M> Clone for TypedTopic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for TypedTopic<M> {}

impl<M> fmt::Debug for TypedTopic<M> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "TypedTopic({})", self.topic.suffix())
    }
}

/// A request/reply key: the request and the reply types.
pub struct TypedQuery<Q, R> {
    /// The topic.
    pub topic: Topic,
    _m: PhantomData<fn(Q) -> R>,
}

impl<Q, R> Clone for TypedQuery<Q, R> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<Q, R> Copy for TypedQuery<Q, R> {}

/// Every key of the cell with its payload type (`aip/{cell}/` + the suffix).
pub mod topics {
    use super::{Topic, TypedQuery, TypedTopic};
    use crate::*;

    /// `clock`: cell time, arm-sim → all.
    pub const CLOCK: TypedTopic<Clock> = TypedTopic::new(Topic::Clock);
    /// `human/wrist`: the wrist marker, arm-sim or a mocap bridge → primitives, recorder.
    pub const HUMAN_WRIST: TypedTopic<WristSample> = TypedTopic::new(Topic::HumanWrist);
    /// `robot/joint_state`: arm and hand joints, arm-sim → primitives, recorder.
    pub const ROBOT_JOINT_STATE: TypedTopic<JointState> = TypedTopic::new(Topic::RobotJointState);
    /// `robot/command`: a joint trajectory with an id and a purpose, primitives → arm-sim.
    pub const ROBOT_COMMAND: TypedTopic<RobotCommand> = TypedTopic::new(Topic::RobotCommand);
    /// `robot/status`: per command id, arm-sim → primitives.
    pub const ROBOT_STATUS: TypedTopic<RobotStatus> = TypedTopic::new(Topic::RobotStatus);
    /// `task/action`: the human's action confirmed by recognition, primitives → sequencer.
    pub const TASK_ACTION: TypedTopic<TaskAction> = TypedTopic::new(Topic::TaskAction);
    /// `sequence/prediction`: the next action and the sequence, sequencer → primitives.
    pub const SEQUENCE_PREDICTION: TypedTopic<Prediction> = TypedTopic::new(Topic::SequencePrediction);
    /// `sequence/predict`: the sequencer's queryable, a history in, a prediction out.
    pub const SEQUENCE_PREDICT: TypedQuery<PredictRequest, PredictReply> =
        TypedQuery { topic: Topic::SequencePredict, _m: std::marker::PhantomData };
    /// `primitives/recognition`: the posterior over interaction types, primitives → anyone.
    pub const PRIMITIVES_RECOGNITION: TypedTopic<Recognition> = TypedTopic::new(Topic::PrimitivesRecognition);
    /// `task/handover`: per step timing (the waiting-time metric), primitives → anyone.
    pub const TASK_HANDOVER: TypedTopic<Handover> = TypedTopic::new(Topic::TaskHandover);
    /// `sim/event`: the simulated cell's ground truth, arm-sim → recorder, `aip cell`.
    pub const SIM_EVENT: TypedTopic<SimEvent> = TypedTopic::new(Topic::SimEvent);
    /// `sim/scene`
    pub const SIM_SCENE: TypedTopic<SimScene> = TypedTopic::new(Topic::SimScene);
    /// `primitives/handover_point`
    pub const PRIMITIVES_HANDOVER_POINT: TypedTopic<HandoverPoint> = TypedTopic::new(Topic::PrimitivesHandoverPoint);
    /// `primitives/caught_up`: the cell time the executive has caught up with, primitives → arm-sim.
    pub const PRIMITIVES_CAUGHT_UP: TypedTopic<Clock> = TypedTopic::new(Topic::PrimitivesCaughtUp);
    /// `primitives/decision`: what the robot does while the human works and why, primitives → recorder, anyone.
    pub const PRIMITIVES_DECISION: TypedTopic<Decision> = TypedTopic::new(Topic::PrimitivesDecision);
    /// `primitives/event`: what the executive concluded (refused offers, the fallback, a reach given up), primitives → recorder, anyone.
    pub const PRIMITIVES_EVENT: TypedTopic<ExecutiveEvent> = TypedTopic::new(Topic::PrimitivesEvent);
    /// `viz/tf`
    pub const VIZ_TRANSFORMS: TypedTopic<foxglove::FrameTransforms> = TypedTopic::new(Topic::VizTransforms);
    /// `viz/scene`
    pub const VIZ_SCENE: TypedTopic<foxglove::SceneUpdate> = TypedTopic::new(Topic::VizScene);
    /// `viz/handover_path`
    pub const VIZ_HANDOVER_PATH: TypedTopic<foxglove::PosesInFrame> = TypedTopic::new(Topic::VizHandoverPath);
    /// `viz/log`
    pub const VIZ_LOG: TypedTopic<foxglove::Log> = TypedTopic::new(Topic::VizLog);
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.suffix())
    }
}

/// The keys of one cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    cell: String,
}

impl Keys {
    /// Keys of cell `cell`; the id must be one plain key chunk.
    pub fn new(cell: &str) -> Result<Self, BadCellId> {
        let ok = !cell.is_empty() && cell.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok { Ok(Keys { cell: cell.to_string() }) } else { Err(BadCellId(cell.to_string())) }
    }

    /// The cell id.
    pub fn cell(&self) -> &str {
        &self.cell
    }

    /// `aip/{cell}/{topic}`.
    pub fn key(&self, topic: Topic) -> String {
        format!("{ROOT}/{}/{}", self.cell, topic.suffix())
    }

    /// `aip/{cell}/clock`: [`crate::Clock`].
    pub fn clock(&self) -> String {
        self.key(Topic::Clock)
    }
    /// `aip/{cell}/human/wrist`: [`crate::WristSample`].
    pub fn human_wrist(&self) -> String {
        self.key(Topic::HumanWrist)
    }
    /// `aip/{cell}/robot/joint_state`: [`crate::JointState`].
    pub fn robot_joint_state(&self) -> String {
        self.key(Topic::RobotJointState)
    }
    /// `aip/{cell}/robot/command`: [`crate::RobotCommand`].
    pub fn robot_command(&self) -> String {
        self.key(Topic::RobotCommand)
    }
    /// `aip/{cell}/robot/status`: [`crate::RobotStatus`].
    pub fn robot_status(&self) -> String {
        self.key(Topic::RobotStatus)
    }
    /// `aip/{cell}/task/action`: [`crate::TaskAction`].
    pub fn task_action(&self) -> String {
        self.key(Topic::TaskAction)
    }
    /// `aip/{cell}/sequence/prediction`: [`crate::Prediction`].
    pub fn sequence_prediction(&self) -> String {
        self.key(Topic::SequencePrediction)
    }
    /// `aip/{cell}/sequence/predict`: queryable, [`crate::PredictRequest`] in, [`crate::PredictReply`] out.
    pub fn sequence_predict(&self) -> String {
        self.key(Topic::SequencePredict)
    }
    /// `aip/{cell}/primitives/recognition`: [`crate::Recognition`].
    pub fn primitives_recognition(&self) -> String {
        self.key(Topic::PrimitivesRecognition)
    }
    /// `aip/{cell}/task/handover`: [`crate::Handover`].
    pub fn task_handover(&self) -> String {
        self.key(Topic::TaskHandover)
    }
    /// `aip/{cell}/sim/event`: [`crate::SimEvent`].
    pub fn sim_event(&self) -> String {
        self.key(Topic::SimEvent)
    }
    /// `aip/{cell}/alive/{service}`: liveliness token of a service (no payload).
    pub fn alive(&self, service: &str) -> String {
        format!("{ROOT}/{}/alive/{service}", self.cell)
    }
    /// `aip/{cell}/alive/*`: every liveliness token of the cell.
    pub fn alive_all(&self) -> String {
        format!("{ROOT}/{}/alive/*", self.cell)
    }
    /// `aip/{cell}/**`: everything of the cell.
    pub fn all(&self) -> String {
        format!("{ROOT}/{}/**", self.cell)
    }

    /// The topic a concrete key belongs to, if it is one of this cell's.
    pub fn topic_of(&self, key: &str) -> Option<Topic> {
        let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?.strip_prefix(self.cell.as_str())?.strip_prefix('/')?;
        Topic::ALL.into_iter().find(|t| t.suffix() == rest)
    }
}

/// The topic of any `aip/<cell>/<suffix>` key, whatever the cell, with the cell id.
pub fn parse_key(key: &str) -> Option<(&str, Topic)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (cell, suffix) = rest.split_once('/')?;
    Topic::ALL.into_iter().find(|t| t.suffix() == suffix).map(|t| (cell, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_spelled_under_the_cell() {
        let k = Keys::new("cell-1").unwrap();
        assert_eq!(k.clock(), "aip/cell-1/clock");
        assert_eq!(k.human_wrist(), "aip/cell-1/human/wrist");
        assert_eq!(k.robot_joint_state(), "aip/cell-1/robot/joint_state");
        assert_eq!(k.robot_command(), "aip/cell-1/robot/command");
        assert_eq!(k.robot_status(), "aip/cell-1/robot/status");
        assert_eq!(k.task_action(), "aip/cell-1/task/action");
        assert_eq!(k.sequence_prediction(), "aip/cell-1/sequence/prediction");
        assert_eq!(k.sequence_predict(), "aip/cell-1/sequence/predict");
        assert_eq!(k.primitives_recognition(), "aip/cell-1/primitives/recognition");
        assert_eq!(k.task_handover(), "aip/cell-1/task/handover");
        assert_eq!(k.sim_event(), "aip/cell-1/sim/event");
        assert_eq!(k.key(Topic::VizScene), "aip/cell-1/viz/scene");
        assert_eq!(k.key(Topic::VizTransforms), "aip/cell-1/viz/tf");
        assert_eq!(k.alive("sequencer"), "aip/cell-1/alive/sequencer");
        assert_eq!(k.all(), "aip/cell-1/**");
    }

    #[test]
    fn keys_map_back_to_topics() {
        let k = Keys::new("c").unwrap();
        for t in Topic::ALL {
            assert_eq!(k.topic_of(&k.key(t)), Some(t));
            assert_eq!(parse_key(&k.key(t)), Some(("c", t)));
        }
        assert_eq!(k.topic_of("aip/other/clock"), None);
        assert_eq!(k.topic_of("aip/c/nothing"), None);
        assert_eq!(parse_key("aip/c"), None);
    }

    #[test]
    fn every_typed_topic_carries_the_schema_of_its_key() {
        use crate::Message;
        fn check<M: Message>(t: TypedTopic<M>) -> Topic {
            assert_eq!(t.topic.schema(), M::SCHEMA, "{t:?}");
            t.topic
        }
        let typed = [
            check(topics::CLOCK),
            check(topics::HUMAN_WRIST),
            check(topics::ROBOT_JOINT_STATE),
            check(topics::ROBOT_COMMAND),
            check(topics::ROBOT_STATUS),
            check(topics::TASK_ACTION),
            check(topics::SEQUENCE_PREDICTION),
            check(topics::PRIMITIVES_RECOGNITION),
            check(topics::TASK_HANDOVER),
            check(topics::SIM_EVENT),
            check(topics::SIM_SCENE),
            check(topics::PRIMITIVES_HANDOVER_POINT),
            check(topics::PRIMITIVES_CAUGHT_UP),
            check(topics::PRIMITIVES_DECISION),
            check(topics::PRIMITIVES_EVENT),
            check(topics::VIZ_TRANSFORMS),
            check(topics::VIZ_SCENE),
            check(topics::VIZ_HANDOVER_PATH),
            check(topics::VIZ_LOG),
        ];
        // the query's reply type is the schema its key announces
        assert_eq!(topics::SEQUENCE_PREDICT.topic.schema(), crate::PredictReply::SCHEMA);
        let mut all: Vec<Topic> = typed.to_vec();
        all.push(topics::SEQUENCE_PREDICT.topic);
        assert_eq!(all.len(), Topic::ALL.len());
        assert!(Topic::ALL.iter().all(|t| all.contains(t)), "every key has its typed constant");
    }

    #[test]
    fn bad_cell_ids_are_rejected() {
        for bad in ["", "a/b", "*", "a b", "$x", "a#", "a?"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
    }
}
