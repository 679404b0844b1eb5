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

/// The shipped demonstrations, parsed: one set per interaction, in name order.
pub fn default_demos() -> anyhow::Result<Vec<aip_core::demos::InteractionDemos>> {
    let mut sets: Vec<aip_core::demos::InteractionDemos> = vec![];
    for (path, text) in DEMOS {
        let kind = path.split('/').next().unwrap_or("").to_string();
        let t = aip_core::demos::Trajectory::parse_csv(text, &format!("data/demos/{path}"))?;
        match sets.iter_mut().find(|s| s.name == kind) {
            Some(s) => s.demos.push(t),
            None => sets.push(aip_core::demos::InteractionDemos { dir: format!("data/demos/{kind}").into(), name: kind, demos: vec![t] }),
        }
    }
    Ok(sets)
}

/// The human DoFs (the wrist marker) and robot DoFs (the arm's joints) of the default model.
pub fn default_dofs() -> (Vec<String>, Vec<String>) {
    (aip_arm_sim::demos::HUMAN_DOFS.iter().map(|s| s.to_string()).collect(), CellLayout::default_cell().arm_joints())
}

/// The default model: Interaction ProMPs trained (default options) from the embedded
/// demonstrations, human DoFs the wrist marker, robot DoFs the arm's joints.
pub fn default_model() -> anyhow::Result<Model> {
    let (human, robot) = default_dofs();
    let prims = default_demos()?
        .iter()
        .map(|s| InteractionPrimitive::train(&s.name, &human, &robot, &s.demos, &TrainOptions::default()))
        .collect::<Result<Vec<_>, _>>()?;
    Model::new(prims).map_err(anyhow::Error::msg)
}
