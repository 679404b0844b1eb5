//! The wire codec: postcard by default, JSON on request, and the encoding string that names the
//! codec, the schema and its version, e.g. `application/octet-stream;aip.Prediction/1`
//! (postcard) or `application/json;aip.Prediction/1`. This is zenoh's `Encoding` text form
//! (`<prefix>;<schema>`), so a zenoh CLI shows the type; the receiver decodes by it.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::Message;

/// MIME prefix of postcard payloads.
pub const POSTCARD_MIME: &str = "application/octet-stream";
/// MIME prefix of JSON payloads.
pub const JSON_MIME: &str = "application/json";

/// How a payload is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Codec {
    /// postcard (compact, binary); the default.
    #[default]
    Postcard,
    /// JSON text (readable by any zenoh client).
    Json,
}

impl Codec {
    /// The MIME prefix of the encoding.
    pub fn mime(self) -> &'static str {
        match self {
            Codec::Postcard => POSTCARD_MIME,
            Codec::Json => JSON_MIME,
        }
    }
}

impl FromStr for Codec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "postcard" => Ok(Codec::Postcard),
            "json" => Ok(Codec::Json),
            _ => Err(format!("unknown wire format {s:?}: use postcard or json")),
        }
    }
}

impl fmt::Display for Codec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Codec::Postcard => "postcard",
            Codec::Json => "json",
        })
    }
}

/// The largest payload a receiver decodes (16 MiB): a trajectory at the robot's point limit
/// fits in postcard and in JSON; a larger payload is refused before it is parsed, so a flood of
/// huge messages cannot make a service allocate for them. Publishers refuse to send more.
pub const MAX_PAYLOAD_BYTES: usize = 16 << 20;

/// A payload could not be decoded. Never a panic.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The encoding string is not `<mime>;<schema>/<version>` with a known MIME.
    #[error("encoding {0:?} is not an aip encoding (expected application/octet-stream;aip.<Type>/<version> or application/json;...)")]
    UnknownEncoding(String),
    /// A payload of another type.
    #[error("expected schema {expected}, the payload is {found}")]
    WrongSchema { expected: &'static str, found: String },
    /// A version this build does not know.
    #[error("{schema} version {found} is not supported (this build reads version {supported})")]
    UnknownVersion { schema: String, found: u32, supported: u32 },
    /// A payload over [`MAX_PAYLOAD_BYTES`].
    #[error("{schema}: a payload of {bytes} bytes, over the limit of {max} bytes")]
    TooLarge { schema: String, bytes: usize, max: usize },
    /// Bytes that do not decode as the named schema.
    #[error("{schema}/{version} ({codec}): malformed payload: {message}")]
    Malformed { schema: String, version: u32, codec: Codec, message: String },
}

/// A parsed encoding: codec, schema and version.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireEncoding {
    /// The codec.
    pub codec: Codec,
    /// Schema name, e.g. `aip.Prediction`.
    pub schema: String,
    /// Schema version.
    pub version: u32,
}

impl WireEncoding {
    /// The encoding of message type `M` under `codec`.
    /// A type with its own [`Message::CODEC`] keeps it.
    pub fn of<M: Message>(codec: Codec) -> Self {
        let codec = M::CODEC.unwrap_or(codec);
        WireEncoding { codec, schema: M::SCHEMA.to_string(), version: M::VERSION }
    }

    /// Parses `application/octet-stream;aip.Prediction/1` (and the JSON form;
    /// `application/json;foxglove.SceneUpdate/1` for Foxglove's schemas).
    pub fn parse(s: &str) -> Result<Self, DecodeError> {
        let bad = || DecodeError::UnknownEncoding(s.to_string());
        let (mime, schema) = s.split_once(';').ok_or_else(bad)?;
        let codec = match mime {
            POSTCARD_MIME => Codec::Postcard,
            JSON_MIME => Codec::Json,
            _ => return Err(bad()),
        };
        let (name, version) = schema.rsplit_once('/').ok_or_else(bad)?;
        let family = ["aip.", "foxglove."].into_iter().find(|p| name.starts_with(p)).ok_or_else(bad)?;
        if name.len() <= family.len() {
            return Err(bad());
        }
        let version: u32 = version.parse().map_err(|_| bad())?;
        Ok(WireEncoding { codec, schema: name.to_string(), version })
    }
}

impl fmt::Display for WireEncoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{};{}/{}", self.codec.mime(), self.schema, self.version)
    }
}

/// The schema part of the encoding of `M`, `aip.Prediction/1` (what zenoh calls the schema).
pub fn schema_of<M: Message>() -> String {
    format!("{}/{}", M::SCHEMA, M::VERSION)
}

/// Encodes `msg`, returning the bytes and the encoding string to publish with them (under the
/// type's own [`Message::CODEC`] if it has one).
pub fn encode<M: Message>(msg: &M, codec: Codec) -> (Vec<u8>, String) {
    let codec = M::CODEC.unwrap_or(codec);
    (encode_bytes(msg, codec), WireEncoding::of::<M>(codec).to_string())
}

/// Encodes `msg` under `codec` (no encoding string).
pub fn encode_bytes<T: Serialize>(msg: &T, codec: Codec) -> Vec<u8> {
    match codec {
        // Serialising our own types to a Vec cannot fail (no maps with non-string keys, no
        // unsized sequences).
        Codec::Postcard => postcard::to_stdvec(msg).expect("postcard encodes aip messages"),
        Codec::Json => serde_json::to_vec(msg).expect("JSON encodes aip messages"),
    }
}

/// Decodes a payload of type `M` by its encoding string: checks the schema and version, then
/// the bytes. Trailing bytes after a postcard message are an error, and so is a NaN or an
/// infinity anywhere in the message ([`crate::finite`]; JSON cannot carry them at all).
pub fn decode<M: Message>(encoding: &str, bytes: &[u8]) -> Result<M, DecodeError> {
    let enc = WireEncoding::parse(encoding)?;
    if enc.schema != M::SCHEMA {
        return Err(DecodeError::WrongSchema { expected: M::SCHEMA, found: format!("{}/{}", enc.schema, enc.version) });
    }
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(DecodeError::TooLarge { schema: M::SCHEMA.to_string(), bytes: bytes.len(), max: MAX_PAYLOAD_BYTES });
    }
    if enc.version != M::VERSION {
        return match M::decode_version(enc.version, bytes, enc.codec) {
            Some(r) => r.and_then(finite_unless_validated::<M>).map_err(|message| DecodeError::Malformed {
                schema: M::SCHEMA.to_string(),
                version: enc.version,
                codec: enc.codec,
                message,
            }),
            None => Err(DecodeError::UnknownVersion { schema: enc.schema, found: enc.version, supported: M::VERSION }),
        };
    }
    decode_bytes(bytes, enc.codec).and_then(finite_unless_validated::<M>).map_err(|message| DecodeError::Malformed {
        schema: M::SCHEMA.to_string(),
        version: M::VERSION,
        codec: enc.codec,
        message,
    })
}

/// `m`, unless it holds a non-finite number and `M` does not leave that to its receiver
/// ([`Message::DECODE_REFUSES_NON_FINITE`]).
fn finite_unless_validated<M: Message>(m: M) -> Result<M, String> {
    if M::DECODE_REFUSES_NON_FINITE {
        crate::finite::check(&m)?;
    }
    Ok(m)
}

pub fn decode_bytes<T: DeserializeOwned>(bytes: &[u8], codec: Codec) -> Result<T, String> {
    match codec {
        Codec::Postcard => {
            let (v, rest) = postcard::take_from_bytes::<T>(bytes).map_err(|e| e.to_string())?;
            if rest.is_empty() { Ok(v) } else { Err(format!("{} trailing bytes", rest.len())) }
        }
        Codec::Json => serde_json::from_slice(bytes).map_err(|e| e.to_string()),
    }
}

/// Decodes any aip payload by its encoding into JSON (for `aip watch`, the recorder, tools).
pub fn decode_to_json(encoding: &str, bytes: &[u8]) -> Result<serde_json::Value, DecodeError> {
    let enc = WireEncoding::parse(encoding)?;
    macro_rules! try_types {
        ($($t:ty),*) => {
            $(
                if enc.schema == <$t as Message>::SCHEMA {
                    let m: $t = decode(encoding, bytes)?;
                    // JSON has no NaN: refused here too for a type whose decoder leaves them
                    // to its receiver (the others' decoders already refused them)
                    if !<$t as Message>::DECODE_REFUSES_NON_FINITE {
                        crate::finite::check(&m).map_err(|message| DecodeError::Malformed {
                            schema: enc.schema.clone(),
                            version: enc.version,
                            codec: enc.codec,
                            message,
                        })?;
                    }
                    return Ok(serde_json::to_value(&m).expect("aip messages convert to JSON"));
                }
            )*
        };
    }
    crate::for_each_message!(try_types);
    Err(DecodeError::WrongSchema { expected: "a known aip schema", found: format!("{}/{}", enc.schema, enc.version) })
}
