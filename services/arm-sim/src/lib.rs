//! `aip-arm-sim`: the simulated cell (`docs/cell.md`): the cell layout (robot and toolbox),
//! command validation, the kinematic and the physics (rapier) arm, the world with its parts and
//! the human coworker, the demonstration generator, and the zenoh service (`aip-arm-sim`).

pub mod arm;
pub mod cell;
pub mod demos;
pub mod physics;
pub mod scripted;
pub mod service;
pub mod world;
