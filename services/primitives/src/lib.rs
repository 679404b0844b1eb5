//! `aip-primitives`: Interaction ProMP inference and the anticipative executive. Today: the
//! executive as a pure state machine ([`executive`]) and reach-onset detection ([`onset`]),
//! tested against the simulated cell in-process. The zenoh service around it is not built yet.

pub mod executive;
pub mod harness;
pub mod onset;
