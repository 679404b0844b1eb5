//! `aip-primitives`: Interaction ProMP inference and the anticipative executive. The executive
//! is a pure state machine ([`executive`], with reach-onset detection in [`onset`]); [`service`]
//! wires it to zenoh; [`harness`] runs it against the simulated cell in one process.

pub mod executive;
pub mod harness;
pub mod onset;
pub mod service;

use aip_arm_sim::cell::CellLayout;
use aip_core::ipromp::{InteractionPrimitive, TrainOptions};
use aip_core::model::Model;

/// The shipped demonstrations (`data/demos/<interaction>/*.csv`), embedded at build time.
pub const DEMOS: &[(&str, &str)] = &include!(concat!(env!("OUT_DIR"), "/demos.rs"));

/// The default model: Interaction ProMPs trained (default options) from the embedded
/// demonstrations, human DoFs the wrist marker, robot DoFs the arm's joints.
pub fn default_model() -> anyhow::Result<Model> {
    let human: Vec<String> = aip_arm_sim::demos::HUMAN_DOFS.iter().map(|s| s.to_string()).collect();
    let robot: Vec<String> = CellLayout::default_cell().arm_joints();
    let mut by_kind: Vec<(String, Vec<aip_core::demos::Trajectory>)> = vec![];
    for (path, text) in DEMOS {
        let kind = path.split('/').next().unwrap_or("").to_string();
        let t = aip_core::demos::Trajectory::parse_csv(text, &format!("data/demos/{path}"))?;
        match by_kind.iter_mut().find(|(k, _)| *k == kind) {
            Some((_, v)) => v.push(t),
            None => by_kind.push((kind, vec![t])),
        }
    }
    let prims = by_kind
        .iter()
        .map(|(k, d)| InteractionPrimitive::train(k, &human, &robot, d, &TrainOptions::default()))
        .collect::<Result<Vec<_>, _>>()?;
    Model::new(prims).map_err(anyhow::Error::msg)
}
