//! `aip-msgs`: the typed messages of the aip cell, the one module that spells key expressions
//! ([`keys`]), and the wire codec ([`codec`]).
//!
//! Every payload is a serde type implementing [`Message`], postcard-encoded by default (JSON on
//! request), published with an encoding string naming codec, schema and version, e.g.
//! `application/octet-stream;aip.Prediction/1`. Receivers decode by that string and get a typed
//! [`DecodeError`] for anything else (wrong type, unknown version, garbage), never a panic.

pub mod codec;
pub mod finite;
pub mod foxglove;
pub mod keys;
pub mod types;

pub use codec::{Codec, DecodeError, WireEncoding, decode, decode_to_json, encode};
pub use keys::{Keys, Topic, TypedQuery, TypedTopic, topics};
pub use types::*;

/// A payload type: its schema name and version travel in the encoding of every publication.
pub trait Message: serde::Serialize + serde::de::DeserializeOwned {
    /// Schema name, `aip.<Type>`.
    const SCHEMA: &'static str;
    /// Schema version; bumped on any change to the type's fields.
    const VERSION: u32;

    /// Decodes a payload of an earlier `version` that this type still reads, converting it;
    /// `None` when that version is not read (the default: only [`Message::VERSION`] is).
    fn decode_version(_version: u32, _bytes: &[u8], _codec: Codec) -> Option<Result<Self, String>> {
        None
    }

    /// Whether [`decode`] refuses a payload holding a NaN or an infinity ([`finite`]): yes,
    /// except for a type whose receiver validates every number itself and answers the sender
    /// with the reason (a robot command: the arm replies `Rejected`, naming the point and the
    /// joint). Publishers never send one, and [`decode_to_json`] always refuses one.
    const DECODE_REFUSES_NON_FINITE: bool = true;

    /// The codec this type is always published with, whatever the node's wire format
    /// (`Some(Json)` for Foxglove's schemas, which are JSON); `None`: the node's.
    const CODEC: Option<Codec> = None;
}

/// Calls `$m!(T1, T2, ...)` with every message type, aip's and Foxglove's.
#[macro_export]
macro_rules! for_each_message {
    ($m:ident) => {
        $m!(
            $crate::Clock,
            $crate::WristSample,
            $crate::JointState,
            $crate::RobotCommand,
            $crate::RobotStatus,
            $crate::TaskAction,
            $crate::Prediction,
            $crate::PredictRequest,
            $crate::PredictReply,
            $crate::Recognition,
            $crate::Handover,
            $crate::SimEvent,
            $crate::SimScene,
            $crate::HandoverPoint,
            $crate::Decision,
            $crate::ExecutiveEvent,
            $crate::foxglove::FrameTransforms,
            $crate::foxglove::SceneUpdate,
            $crate::foxglove::PosesInFrame,
            $crate::foxglove::Log
        )
    };
}

/// Calls `$m!(T1, T2, ...)` with aip's own message types (`aip.*`, their JSON Schemas generated).
macro_rules! for_each_aip_message {
    ($m:ident) => {
        $m!(
            Clock,
            WristSample,
            JointState,
            RobotCommand,
            RobotStatus,
            TaskAction,
            Prediction,
            PredictRequest,
            PredictReply,
            Recognition,
            Handover,
            SimEvent,
            SimScene,
            HandoverPoint,
            Decision,
            ExecutiveEvent
        )
    };
}

/// The JSON Schema (as JSON text) of the message type named `schema`, for MCAP channels with
/// `jsonschema` schemas (Foxglove reads them): draft 2020-12 generated from the type for `aip.*`
/// (e.g. `aip.Prediction`), Foxglove's own published schema for `foxglove.*`.
pub fn json_schema(schema: &str) -> Option<String> {
    if let Some(s) = foxglove::json_schema(schema) {
        return Some(s.to_string());
    }
    macro_rules! find {
        ($($t:ty),*) => {
            $(
                if schema == <$t as Message>::SCHEMA {
                    let s = schemars::schema_for!($t);
                    return Some(serde_json::to_string(&s).expect("a schema is JSON"));
                }
            )*
        };
    }
    for_each_aip_message!(find);
    None
}

/// Whether this build reads version `version` of the message type named `schema`: its
/// [`Message::VERSION`], or an earlier one that [`Message::decode_version`] converts. What a
/// reader of recordings checks a channel's encoding against (a recording made by an earlier
/// sender still replays).
pub fn reads_version(schema: &str, version: u32) -> bool {
    macro_rules! find {
        ($($t:ty),*) => {
            $(
                if schema == <$t as Message>::SCHEMA {
                    return version == <$t as Message>::VERSION || <$t as Message>::decode_version(version, &[], Codec::Json).is_some();
                }
            )*
        };
    }
    for_each_message!(find);
    false
}

/// The version of the message type named `schema`.
pub fn schema_version(schema: &str) -> Option<u32> {
    macro_rules! find {
        ($($t:ty),*) => {
            $(
                if schema == <$t as Message>::SCHEMA {
                    return Some(<$t as Message>::VERSION);
                }
            )*
        };
    }
    for_each_message!(find);
    None
}
