//! `aip-arm-sim`: the simulated cell. Today: the cell layout (robot and toolbox), command
//! validation and the kinematic fidelity arm, the human coworker's reaches, and the
//! demonstration generator. The rapier physics mode and the zenoh service are not built yet
//! (issue 3 and 4).

pub mod arm;
pub mod cell;
pub mod demos;
pub mod physics;
pub mod scripted;
pub mod world;
