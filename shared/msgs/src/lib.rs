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
pub use keys::{Keys, Topic};
pub use types::*;

/// A payload type: its schema name and version travel in the encoding of every publication.
pub trait Message: serde::Serialize + serde::de::DeserializeOwned {
    /// Schema name, `aip.<Type>`.
    const SCHEMA: &'static str;
    /// Schema version; bumped on any change to the type's fields.
    const VERSION: u32;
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
            $crate::Handover
        )
    };
}
