//! `aip-msgs`: the typed messages of the aip cell, the one module that spells key expressions
//! ([`keys`]), and the wire codec ([`codec`]).
//!
//! Every payload is a serde type implementing [`Message`], postcard-encoded by default (JSON on
//! request), published with an encoding string naming codec, schema and version, e.g.
//! `application/octet-stream;aip.Prediction/1`. Receivers decode by that string and get a typed
//! [`DecodeError`] for anything else (wrong type, unknown version, garbage), never a panic.

pub mod codec;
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
}

/// Calls `$m!(T1, T2, ...)` with every message type.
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
            $crate::SimEvent
        )
    };
}

/// The JSON Schema (draft 2020-12, as JSON text) of the message type named `schema` (e.g.
/// `aip.Prediction`), for MCAP channels with `jsonschema` schemas (Foxglove reads them).
pub fn json_schema(schema: &str) -> Option<String> {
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
    for_each_message!(find);
    None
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
