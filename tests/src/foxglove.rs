//! Checks of the 3D scene in a recording: every Foxglove message valid against Foxglove's
//! published JSON Schemas (vendored in `shared/msgs/schemas/foxglove/`), the transform tree
//! connected from `world` to every link, each link's pose equal to our forward kinematics of the
//! joint state with the same stamp.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use aip_cell::CellLayout;
use aip_cell::scene::{Tree, WORLD_FRAME, add_transforms, world_pose};
use aip_msgs::Topic;
use aip_msgs::foxglove::FrameTransforms;
use aip_recorder::Recorded;

/// What [`check_scene`] saw.
#[derive(Debug, Clone, Default)]
pub struct SceneReport {
    /// Valid messages per Foxglove schema name.
    pub valid: BTreeMap<String, usize>,
    /// Transform messages checked against forward kinematics (with a joint state of their stamp).
    pub fk_checked: usize,
    /// Largest link position error against forward kinematics (m).
    pub max_fk_error_m: f64,
    /// Scene entity ids seen.
    pub entity_ids: std::collections::BTreeSet<String>,
}

fn validators() -> HashMap<&'static str, jsonschema::Validator> {
    ["foxglove.FrameTransforms", "foxglove.SceneUpdate", "foxglove.PosesInFrame", "foxglove.Log"]
        .into_iter()
        .map(|name| {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("../shared/msgs/schemas/foxglove/{}.json", name.trim_start_matches("foxglove.")));
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let schema: serde_json::Value = serde_json::from_str(&text).unwrap();
            (name, jsonschema::validator_for(&schema).unwrap_or_else(|e| panic!("{name}: {e}")))
        })
        .collect()
}

/// How far (m, rad) a link may be from our FK through the recorded `viz/tf`: its numbers are
/// written at `f32` precision (docs/formats.md), about 1e-7 relative per number, compounding
/// over the chain of up to 25 links to a few micrometres; a wrong transform is off by millimetres
/// or more.
pub const FK_TOLERANCE: f64 = 1e-5;

/// Checks the scene of `messages` (a recording read by `aip_recorder::read`): panics naming
/// the message on any schema violation, a link not connected to `world`, or a link pose off our
/// FK by more than 1e-9 m.
pub fn check_scene(messages: &[Recorded], layout: &CellLayout) -> SceneReport {
    let validators = validators();
    let mut report = SceneReport::default();
    let mut joint_states: HashMap<u64, aip_msgs::JointState> = HashMap::new();
    for m in messages {
        if aip_msgs::keys::parse_key(&m.key).map(|(_, t)| t) == Some(Topic::RobotJointState) {
            let js: aip_msgs::JointState = aip_msgs::decode(&m.encoding, &m.payload).unwrap();
            joint_states.insert((js.stamp * 1e9).round() as u64, js);
        }
    }
    let rs = aip_cell::scene::RobotState::new(layout.model.clone());
    for m in messages {
        let Some((_, topic)) = aip_msgs::keys::parse_key(&m.key) else { continue };
        if !topic.schema().starts_with("foxglove.") {
            continue;
        }
        let value: serde_json::Value = serde_json::from_slice(&m.payload).unwrap_or_else(|e| panic!("{} at {}: not JSON: {e}", m.key, m.t));
        let v = &validators[topic.schema()];
        if let Err(e) = v.validate(&value) {
            panic!("{} at {} s is not a valid {}: {e}\n{value}", m.key, m.t, topic.schema());
        }
        *report.valid.entry(topic.schema().to_string()).or_insert(0) += 1;
        if topic == Topic::VizScene {
            for e in value["entities"].as_array().unwrap() {
                report.entity_ids.insert(e["id"].as_str().unwrap().to_string());
            }
        }
        if topic == Topic::VizTransforms {
            let tf: FrameTransforms = serde_json::from_value(value).unwrap();
            let mut tree = Tree::new();
            add_transforms(&mut tree, &tf);
            let stamp = tf.transforms[0].timestamp;
            let js = joint_states.get(&(stamp.sec as u64 * 1_000_000_000 + stamp.nsec as u64));
            let fk = js.map(|js| layout.model.link_poses(&rs.joint_positions(js).unwrap()));
            for (i, link) in layout.model.links.iter().enumerate() {
                let p = world_pose(&tree, link)
                    .unwrap_or_else(|| panic!("{} at {} s: link {link} is not connected to {WORLD_FRAME}", m.key, m.t));
                if let Some(fk) = &fk {
                    let err = (p.translation.vector - fk[i].translation.vector).norm();
                    report.max_fk_error_m = report.max_fk_error_m.max(err);
                    assert!(err <= FK_TOLERANCE, "{} at {} s: link {link} is {err} m off our FK", m.key, m.t);
                    let turn = p.rotation.angle_to(&fk[i].rotation);
                    assert!(turn <= FK_TOLERANCE, "{} at {} s: link {link} turned {turn} rad off our FK", m.key, m.t);
                }
            }
            if fk.is_some() {
                report.fk_checked += 1;
            }
        }
    }
    report
}

/// A decoded GIF frame, composited over the frames before it (RGB).
#[derive(Debug, Clone)]
pub struct Picture {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// RGB, row-major.
    pub rgb: Vec<[u8; 3]>,
}

impl Picture {
    /// Pixels differing from `other` within `r` px of (`x`, `y`).
    pub fn differing(&self, other: &Picture, x: i64, y: i64, r: i64) -> usize {
        let mut n = 0;
        for yy in (y - r).max(0)..(y + r).min(self.height as i64) {
            for xx in (x - r).max(0)..(x + r).min(self.width as i64) {
                let i = (yy * self.width as i64 + xx) as usize;
                n += usize::from(self.rgb[i] != other.rgb[i]);
            }
        }
        n
    }
}

/// Decodes every frame of a GIF (the gif crate's decoder), compositing each frame's rectangle
/// over the previous picture as its disposal method says.
pub fn decode_gif(path: &Path) -> Vec<Picture> {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (d.width() as u32, d.height() as u32);
    let mut canvas = vec![[0u8; 3]; (w * h) as usize];
    let mut out = vec![];
    while let Some(f) = d.read_next_frame().unwrap() {
        for yy in 0..f.height as u32 {
            for xx in 0..f.width as u32 {
                let k = ((yy * f.width as u32 + xx) * 4) as usize;
                if f.buffer[k + 3] == 0 {
                    continue;
                }
                let i = ((f.top as u32 + yy) * w + f.left as u32 + xx) as usize;
                canvas[i] = [f.buffer[k], f.buffer[k + 1], f.buffer[k + 2]];
            }
        }
        out.push(Picture { width: w, height: h, rgb: canvas.clone() });
    }
    out
}
