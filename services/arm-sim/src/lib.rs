//! `aip-arm-sim`: the simulated cell (`docs/cell.md`): the kinematic and the physics (rapier)
//! arm (the cell's layout, motions and trajectory validation are `aip-cell`'s), the world with its parts and
//! the human coworker, the demonstration generator, and the zenoh service (`aip-arm-sim`).

pub mod arm;
pub mod demos;
pub mod physics;
pub mod scenario;
pub mod scripted;
pub mod service;
pub mod world;
