//! The 3D scene of a recording: the cell's messages through the same
//! [`SceneBuilder`](aip_cell::scene::SceneBuilder) the primitives service runs live, for
//! recordings made without it (`aip export foxglove`, `aip render`).

use std::path::Path;

use aip_cell::CellLayout;
use aip_cell::scene::{SceneBuilder, SceneIn, SceneOptions, SceneOut};
use aip_msgs::{Codec, Topic};
use aip_recorder::Recorded;
use anyhow::{Context, Result, anyhow, bail};

/// Is this key one of the scene's (`aip/{cell}/viz/*`)?
pub fn is_viz(key: &str) -> bool {
    aip_msgs::keys::parse_key(key).is_some_and(|(_, t)| t.suffix().starts_with(aip_msgs::keys::VIZ_PREFIX))
}

/// The scene's messages for a recording's (in log-time order), on the `viz/*` keys of the
/// recording's cell, JSON-encoded; with how many messages did not decode (skipped).
pub fn scene_of(messages: &[Recorded], layout: &CellLayout, opts: SceneOptions) -> Result<(Vec<Recorded>, u64)> {
    let mut b = SceneBuilder::new(layout, opts).map_err(|e| anyhow!(e))?;
    let Some(cell) = messages.iter().find_map(|m| aip_msgs::keys::parse_key(&m.key).map(|(c, _)| c.to_string())) else {
        return Ok((vec![], 0));
    };
    let keys = aip_msgs::Keys::new(&cell).map_err(|e| anyhow!("{e}"))?;
    let mut out = vec![];
    let mut bad = 0u64;
    for m in messages {
        let Some((_, topic)) = aip_msgs::keys::parse_key(&m.key) else { continue };
        macro_rules! feed {
            ($variant:ident) => {
                match aip_msgs::decode(&m.encoding, &m.payload) {
                    Ok(x) => b.input(SceneIn::$variant(&x)),
                    Err(e) => {
                        bad += 1;
                        tracing::debug!(key = %m.key, error = %e, "skipped");
                        vec![]
                    }
                }
            };
        }
        let produced = match topic {
            Topic::RobotJointState => feed!(Joints),
            Topic::SimScene => feed!(Sim),
            Topic::HumanWrist => feed!(Wrist),
            Topic::PrimitivesHandoverPoint => feed!(Point),
            Topic::PrimitivesRecognition => feed!(Recognition),
            Topic::SequencePrediction => feed!(Prediction),
            Topic::TaskAction => feed!(Action),
            Topic::SimEvent => feed!(Event),
            Topic::RobotCommand => feed!(Command),
            Topic::PrimitivesEvent => feed!(Executive),
            _ => vec![],
        };
        for o in produced {
            let (topic, (payload, encoding)) = match &o {
                SceneOut::Transforms(x) => (Topic::VizTransforms, aip_msgs::encode(x, Codec::Json)),
                SceneOut::Scene(x) => (Topic::VizScene, aip_msgs::encode(x, Codec::Json)),
                SceneOut::Path(x) => (Topic::VizHandoverPath, aip_msgs::encode(x, Codec::Json)),
                SceneOut::Log(x) => (Topic::VizLog, aip_msgs::encode(x, Codec::Json)),
            };
            out.push(Recorded { t: m.t, key: keys.key(topic), encoding, payload });
        }
    }
    Ok((out, bad))
}

/// What [`export_foxglove`] wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Exported {
    /// Messages copied from the input.
    pub copied: usize,
    /// `viz/*` messages of the input replaced by the new scene.
    pub replaced: usize,
    /// Scene messages written.
    pub scene: usize,
    /// Input messages that did not decode (copied as they were, not used for the scene).
    pub undecodable: u64,
}

/// `aip export foxglove`: `input`'s messages (its own `viz/*` ones replaced) and the scene
/// built from them, into a new recording at `output`.
pub fn export_foxglove(input: &Path, output: &Path, layout: &CellLayout, opts: SceneOptions) -> Result<Exported> {
    if input == output {
        bail!("{}: the output must be another file than the input", output.display());
    }
    let messages = aip_recorder::read(input)?;
    let (kept, old): (Vec<Recorded>, Vec<Recorded>) = messages.into_iter().partition(|m| !is_viz(&m.key));
    let (scene, undecodable) = scene_of(&kept, layout, opts).with_context(|| format!("{}: cannot build the scene", input.display()))?;
    let mut all: Vec<&Recorded> = kept.iter().chain(scene.iter()).collect();
    all.sort_by(|a, b| a.t.total_cmp(&b.t));
    let tmp = output.with_extension("mcap.part");
    let mut rec = aip_recorder::Recorder::create(&tmp, aip_recorder::Format::Json, aip_recorder::DEFAULT_CHUNK_SIZE)?;
    for m in all {
        rec.record(&m.key, &m.encoding, &m.payload).map_err(|e| anyhow!("{}: {e}", input.display()))?;
    }
    rec.finish().with_context(|| format!("{}: cannot finish", tmp.display()))?;
    std::fs::rename(&tmp, output).with_context(|| format!("{}: cannot write", output.display()))?;
    Ok(Exported { copied: kept.len(), replaced: old.len(), scene: scene.len(), undecodable })
}
