//! Foxglove's own message schemas (<https://docs.foxglove.dev/docs/visualization/message-schemas>),
//! the subset the cell's 3D scene uses, as serde types whose JSON form is exactly Foxglove's:
//! `foxglove.FrameTransforms`, `foxglove.SceneUpdate`, `foxglove.PosesInFrame` and
//! `foxglove.Log`. They are published on the `aip/{cell}/viz/*` keys, always as JSON
//! ([`Message::CODEC`]), and recorded with Foxglove's published JSON Schemas (vendored in
//! `shared/msgs/schemas/foxglove/`, MIT), so that a recording opens in Foxglove as a scene.
//!
//! Every field of every type is always written: Foxglove's schemas list them all as required.

use serde::{Deserialize, Serialize};

use crate::{Codec, Message};

/// Foxglove's JSON Schema of `name` (e.g. `foxglove.SceneUpdate`), as vendored.
pub fn json_schema(name: &str) -> Option<&'static str> {
    Some(match name {
        "foxglove.FrameTransforms" => include_str!("../schemas/foxglove/FrameTransforms.json"),
        "foxglove.SceneUpdate" => include_str!("../schemas/foxglove/SceneUpdate.json"),
        "foxglove.PosesInFrame" => include_str!("../schemas/foxglove/PosesInFrame.json"),
        "foxglove.Log" => include_str!("../schemas/foxglove/Log.json"),
        _ => return None,
    })
}

/// A timestamp (`sec` + `nsec` since the clock's epoch: cell time here).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, 0..1e9.
    pub nsec: u32,
}

impl Time {
    /// Cell seconds as a timestamp (negative and non-finite times are 0).
    pub fn from_secs(t: f64) -> Self {
        if !(t.is_finite() && t > 0.0) {
            return Time::default();
        }
        let ns = (t * 1e9).round() as u64;
        Time { sec: (ns / 1_000_000_000).min(u32::MAX as u64) as u32, nsec: (ns % 1_000_000_000) as u32 }
    }

    /// Seconds.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nsec as f64 * 1e-9
    }
}

/// A time span (an entity's lifetime; zero: until replaced or deleted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, 0..1e9.
    pub nsec: u32,
}

impl Duration {
    /// A span of `s` seconds (s >= 0).
    pub fn from_secs(s: f64) -> Self {
        let t = Time::from_secs(s);
        Duration { sec: t.sec.min(i32::MAX as u32) as i32, nsec: t.nsec }
    }

    /// Seconds.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nsec as f64 * 1e-9
    }
}

/// Serialises an `f64` at `f32` precision in human-readable formats (JSON: `0.93055165` instead
/// of `0.9305516411481988`), exactly elsewhere. Foxglove draws in 32-bit floats, so the digits
/// past `f32`'s are never seen, and they are most of what a recording of the scene would hold
/// (zstd cannot compress them): the recorded `viz/tf` of an assembly takes 30 % fewer bytes.
/// Values beyond `f32`'s range stay `f64`.
fn display_f64<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    let narrow = *x as f32;
    if s.is_human_readable() && narrow.is_finite() {
        // the f64 nearest f32's shortest decimal, so that it stays short through a
        // `serde_json::Value` too (an f32 itself would widen there to all its binary digits)
        s.serialize_f64(narrow.to_string().parse().unwrap_or(*x))
    } else {
        s.serialize_f64(*x)
    }
}

/// A 3D vector.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    #[serde(serialize_with = "display_f64")]
    pub x: f64,
    /// y.
    #[serde(serialize_with = "display_f64")]
    pub y: f64,
    /// z.
    #[serde(serialize_with = "display_f64")]
    pub z: f64,
}

/// A point (same fields as [`Vector3`]).
pub type Point3 = Vector3;

/// A rotation quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    #[serde(serialize_with = "display_f64")]
    pub x: f64,
    /// y.
    #[serde(serialize_with = "display_f64")]
    pub y: f64,
    /// z.
    #[serde(serialize_with = "display_f64")]
    pub z: f64,
    /// w.
    #[serde(serialize_with = "display_f64")]
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// A position and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// An RGBA colour, each channel 0..1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Color {
    /// Red.
    #[serde(serialize_with = "display_f64")]
    pub r: f64,
    /// Green.
    #[serde(serialize_with = "display_f64")]
    pub g: f64,
    /// Blue.
    #[serde(serialize_with = "display_f64")]
    pub b: f64,
    /// Alpha (1 opaque).
    #[serde(serialize_with = "display_f64")]
    pub a: f64,
}

impl Color {
    /// An opaque colour from 0..255 channels.
    pub const fn rgb8(r: u8, g: u8, b: u8) -> Self {
        Color { r: r as f64 / 255.0, g: g as f64 / 255.0, b: b as f64 / 255.0, a: 1.0 }
    }

    /// The same colour with alpha `a`.
    pub const fn alpha(self, a: f64) -> Self {
        Color { a, ..self }
    }
}

/// The pose of `child_frame_id` in `parent_frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// Time of the transform.
    pub timestamp: Time,
    /// Parent frame.
    pub parent_frame_id: String,
    /// Child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent frame.
    pub translation: Vector3,
    /// The child's orientation in the parent frame.
    pub rotation: Quaternion,
}

/// `foxglove.FrameTransforms`: several transforms at once.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FrameTransforms {
    /// The transforms.
    pub transforms: Vec<FrameTransform>,
}

/// A box centred at `pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CubePrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Edge lengths along the pose's axes.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// An ellipsoid centred at `pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpherePrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Diameters along the pose's axes.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// A cylinder (or cone) along the pose's z axis, centred at `pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CylinderPrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Bounding box: diameters in x and y, length in z.
    pub size: Vector3,
    /// Scale of the bottom face's diameter (1 = `size`).
    pub bottom_scale: f64,
    /// Scale of the top face's diameter.
    pub top_scale: f64,
    /// Colour.
    pub color: Color,
}

/// An arrow along the pose's x axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArrowPrimitive {
    /// Tail and orientation.
    pub pose: Pose,
    /// Length of the shaft.
    pub shaft_length: f64,
    /// Diameter of the shaft.
    pub shaft_diameter: f64,
    /// Length of the head.
    pub head_length: f64,
    /// Diameter of the head.
    pub head_diameter: f64,
    /// Colour.
    pub color: Color,
}

/// Line types of [`LinePrimitive`].
pub mod line_type {
    /// Connected points.
    pub const LINE_STRIP: u8 = 0;
    /// Connected points, closed.
    pub const LINE_LOOP: u8 = 1;
    /// Pairs of points.
    pub const LINE_LIST: u8 = 2;
}

/// A polyline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinePrimitive {
    /// [`line_type`].
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of the points.
    pub pose: Pose,
    /// Width (m, or pixels if `scale_invariant`).
    pub thickness: f64,
    /// Width in pixels?
    pub scale_invariant: bool,
    /// Points in the pose's frame.
    pub points: Vec<Point3>,
    /// Colour of every point (unless `colors`).
    pub color: Color,
    /// Per-point colours (empty: `color`).
    pub colors: Vec<Color>,
    /// Indices into `points` (empty: all in order).
    pub indices: Vec<u32>,
}

/// A text label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TextPrimitive {
    /// Where (the text's origin).
    pub pose: Pose,
    /// Always face the camera?
    pub billboard: bool,
    /// Size (m, or pixels if `scale_invariant`).
    pub font_size: f64,
    /// Size in pixels?
    pub scale_invariant: bool,
    /// Colour.
    pub color: Color,
    /// The text.
    pub text: String,
}

/// A key-value pair of an entity's metadata.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyValuePair {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// One object of a scene: primitives in one frame, replaced as a whole by a later entity with
/// the same `id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntity {
    /// Time of the entity.
    pub timestamp: Time,
    /// The frame its primitives are in.
    pub frame_id: String,
    /// Identity (per topic): a later entity with this id replaces it.
    pub id: String,
    /// Removed this long after `timestamp` (zero: kept until replaced or deleted).
    pub lifetime: Duration,
    /// Does it move with its frame when the frame moves later (true), or stay where the frame
    /// was at `timestamp` (false)?
    pub frame_locked: bool,
    /// Metadata.
    pub metadata: Vec<KeyValuePair>,
    /// Arrows.
    pub arrows: Vec<ArrowPrimitive>,
    /// Boxes.
    pub cubes: Vec<CubePrimitive>,
    /// Ellipsoids.
    pub spheres: Vec<SpherePrimitive>,
    /// Cylinders.
    pub cylinders: Vec<CylinderPrimitive>,
    /// Lines.
    pub lines: Vec<LinePrimitive>,
    /// Triangle lists (aip writes none; kept as JSON when read).
    pub triangles: Vec<serde_json::Value>,
    /// Texts.
    pub texts: Vec<TextPrimitive>,
    /// Models (aip writes none; kept as JSON when read).
    pub models: Vec<serde_json::Value>,
}

impl SceneEntity {
    /// An empty entity `id` in `frame_id` at `t`, kept until replaced, not frame-locked.
    pub fn new(id: impl Into<String>, frame_id: impl Into<String>, t: f64) -> Self {
        SceneEntity {
            timestamp: Time::from_secs(t),
            frame_id: frame_id.into(),
            id: id.into(),
            lifetime: Duration::default(),
            frame_locked: false,
            metadata: vec![],
            arrows: vec![],
            cubes: vec![],
            spheres: vec![],
            cylinders: vec![],
            lines: vec![],
            triangles: vec![],
            texts: vec![],
            models: vec![],
        }
    }
}

/// Deletion types of [`SceneEntityDeletion`].
pub mod deletion_type {
    /// The entity with the given id.
    pub const MATCHING_ID: u8 = 0;
    /// Every entity of the topic.
    pub const ALL: u8 = 1;
}

/// Removes entities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntityDeletion {
    /// Applies to entities older than this.
    pub timestamp: Time,
    /// [`deletion_type`].
    #[serde(rename = "type")]
    pub kind: u8,
    /// The id (for `MATCHING_ID`).
    pub id: String,
}

/// `foxglove.SceneUpdate`: entities added or replaced, and deletions.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SceneUpdate {
    /// Deletions, applied first.
    pub deletions: Vec<SceneEntityDeletion>,
    /// Entities.
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.PosesInFrame`: a list of poses (a path) in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosesInFrame {
    /// Time.
    pub timestamp: Time,
    /// Frame.
    pub frame_id: String,
    /// The poses.
    pub poses: Vec<Pose>,
}

/// Log levels of [`Log`].
pub mod log_level {
    /// Information.
    pub const INFO: u8 = 2;
    /// Warning.
    pub const WARNING: u8 = 3;
}

/// `foxglove.Log`: a log line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Log {
    /// Time.
    pub timestamp: Time,
    /// [`log_level`].
    pub level: u8,
    /// The text.
    pub message: String,
    /// Who logged it.
    pub name: String,
    /// Source file (empty).
    pub file: String,
    /// Source line (0).
    pub line: u32,
}

macro_rules! foxglove {
    ($t:ty, $schema:literal) => {
        impl Message for $t {
            const SCHEMA: &'static str = $schema;
            /// Foxglove's schemas are not versioned; `1` is aip's adoption of them as vendored.
            const VERSION: u32 = 1;
            const CODEC: Option<Codec> = Some(Codec::Json);
        }
    };
}
foxglove!(FrameTransforms, "foxglove.FrameTransforms");
foxglove!(SceneUpdate, "foxglove.SceneUpdate");
foxglove!(PosesInFrame, "foxglove.PosesInFrame");
foxglove!(Log, "foxglove.Log");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_carries_poses_at_f32_precision_and_postcard_whole() {
        let q = Quaternion { x: 0.0, y: 0.48859985978130893, z: -0.36616067942420294, w: 0.9305516411481988 };
        let p = Vector3 { x: 1.2089133262634277, y: 1e40, z: f64::NAN };
        let json = serde_json::to_string(&q).unwrap();
        assert_eq!(json, r#"{"x":0.0,"y":0.48859987,"z":-0.3661607,"w":0.93055165}"#);
        // the same through a serde_json::Value (what the recorder and the finite check use)
        assert_eq!(serde_json::to_value(q).unwrap().to_string(), r#"{"w":0.93055165,"x":0.0,"y":0.48859987,"z":-0.3661607}"#);
        let back: Quaternion = serde_json::from_str(&json).unwrap();
        for (a, b) in [(back.y, q.y), (back.z, q.z), (back.w, q.w)] {
            assert!((a - b).abs() <= b.abs() * f32::EPSILON as f64, "{a} vs {b}");
        }
        // beyond f32's range the f64 stays; a NaN is JSON's null as before
        assert_eq!(serde_json::to_string(&p).unwrap(), r#"{"x":1.2089133,"y":1e+40,"z":null}"#);
        // a binary codec keeps every bit
        let bytes = postcard::to_allocvec(&q).unwrap();
        assert_eq!(postcard::from_bytes::<Quaternion>(&bytes).unwrap(), q);
        let c = Color::rgb8(200, 130, 70);
        assert_eq!(serde_json::to_string(&c).unwrap(), r#"{"r":0.78431374,"g":0.50980395,"b":0.27450982,"a":1.0}"#);
    }

    #[test]
    fn times_round_trip_to_the_nanosecond() {
        let t = Time::from_secs(12.345678901);
        assert_eq!(t, Time { sec: 12, nsec: 345_678_901 });
        assert!((t.secs() - 12.345678901).abs() < 1e-12);
        assert_eq!(Time::from_secs(-1.0), Time::default());
        assert_eq!(Time::from_secs(f64::NAN), Time::default());
        assert_eq!(Duration::from_secs(0.25), Duration { sec: 0, nsec: 250_000_000 });
    }

    #[test]
    fn the_json_form_uses_foxglove_s_field_names() {
        let mut e = SceneEntity::new("table", "world", 1.5);
        e.lines.push(LinePrimitive {
            kind: line_type::LINE_STRIP,
            pose: Pose::default(),
            thickness: 0.01,
            scale_invariant: false,
            points: vec![Vector3::default()],
            color: Color::rgb8(255, 0, 0),
            colors: vec![],
            indices: vec![],
        });
        let v = serde_json::to_value(SceneUpdate { deletions: vec![], entities: vec![e] }).unwrap();
        assert_eq!(v["entities"][0]["timestamp"]["sec"], 1);
        assert_eq!(v["entities"][0]["lines"][0]["type"], 0);
        assert_eq!(v["entities"][0]["lines"][0]["pose"]["orientation"]["w"], 1.0);
        for name in ["foxglove.FrameTransforms", "foxglove.SceneUpdate", "foxglove.PosesInFrame", "foxglove.Log"] {
            let s: serde_json::Value = serde_json::from_str(json_schema(name).unwrap()).unwrap();
            assert_eq!(s["title"], name);
        }
    }
}
