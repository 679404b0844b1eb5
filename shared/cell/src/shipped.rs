//! What ships with aip, embedded in the binaries: the robot (`robots/lwr4_hand.urdf`) and the
//! handover demonstrations (`data/demos/<interaction>/*.csv`, the default model's training
//! data). The toolbox (`robots/toolbox.toml`) is `aip_core::task::DEFAULT_TOOLBOX` and the users'
//! table (`data/sequences.txt`) `aip_core::lookup::SHIPPED_TABLE`.

use aip_core::demos::{InteractionDemos, Trajectory};
use aip_core::ipromp::TrainOptions;
use aip_core::model::Model;

use crate::layout::CellLayout;

/// The shipped robot: a 7-DoF lightweight arm with a 5-finger hand.
pub const DEFAULT_URDF: &str = include_str!("../../../robots/lwr4_hand.urdf");

/// The shipped demonstrations (`data/demos/<interaction>/*.csv`), bundled by the build script:
/// each file after a line `@@ <interaction>/<file>.csv`. [`demos`] splits it.
pub const DEMOS_BUNDLE: &str = include_str!(concat!(env!("OUT_DIR"), "/demos.bundle"));

/// The shipped demonstrations as (path under data/demos, text).
pub fn demos() -> Vec<(&'static str, &'static str)> {
    DEMOS_BUNDLE.split("@@ ").filter(|c| !c.is_empty()).filter_map(|c| c.split_once('\n')).collect()
}

/// Human DoF names of the demonstrations: the wrist marker.
pub const HUMAN_DOFS: [&str; 3] = ["wrist_x", "wrist_y", "wrist_z"];

/// The shipped demonstrations, parsed: one set per interaction, in name order.
pub fn default_demos() -> anyhow::Result<Vec<InteractionDemos>> {
    let mut sets: Vec<InteractionDemos> = vec![];
    for (path, text) in demos() {
        let kind = path.split('/').next().unwrap_or("").to_string();
        let t = Trajectory::parse_csv(text, &format!("data/demos/{path}"))?;
        match sets.iter_mut().find(|s| s.name == kind) {
            Some(s) => s.demos.push(t),
            None => sets.push(InteractionDemos { dir: format!("data/demos/{kind}").into(), name: kind, demos: vec![t] }),
        }
    }
    Ok(sets)
}

/// The human DoFs (the wrist marker) and the robot DoFs (the arm's joints) of a cell's model.
pub fn dofs(layout: &CellLayout) -> (Vec<String>, Vec<String>) {
    (HUMAN_DOFS.iter().map(|s| s.to_string()).collect(), layout.arm_joints())
}

/// The default model of a cell: Interaction ProMPs trained (default options) from the embedded
/// demonstrations, human DoFs the wrist marker, robot DoFs the arm's joints. The shipped
/// demonstrations are of the shipped robot and toolbox: a cell with another arm or another
/// interaction type needs its own (`aip data demos --urdf --toolbox`, then `aip train`), and
/// the error says so.
pub fn default_model(layout: &CellLayout) -> anyhow::Result<Model> {
    let (human, robot) = dofs(layout);
    let sets = default_demos()?;
    let missing: Vec<String> = layout.toolbox.types().into_iter().filter(|t| !sets.iter().any(|s| &s.name == t)).collect();
    if !missing.is_empty() {
        anyhow::bail!(
            "the shipped demonstrations have no interaction {} of this toolbox: make demonstrations (aip data demos --toolbox FILE), train them (aip train) and pass --model",
            missing.join(", ")
        );
    }
    let shipped_robot = crate::layout::CellLayout::default_cell().arm_joints();
    if robot != shipped_robot {
        anyhow::bail!(
            "the shipped demonstrations are of the arm joints {shipped_robot:?}, this robot's are {robot:?}: make demonstrations (aip data demos --urdf FILE), train them (aip train) and pass --model"
        );
    }
    let sets: Vec<InteractionDemos> = sets.into_iter().filter(|s| layout.toolbox.types.contains_key(&s.name)).collect();
    Model::train(&sets, &human, &robot, &TrainOptions::default()).map_err(anyhow::Error::msg)
}
