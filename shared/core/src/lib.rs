//! `aip-core`: the algorithms of *Anticipative Interaction Primitives for Human-Robot
//! Collaboration* (Maeda et al.), with no I/O beyond reading the files they are defined over, and
//! no async.
//!
//! | paper | here |
//! |---|---|
//! | eq. (1), lookup table, both initialisations | [`lookup`] |
//! | beyond the paper: `P(next part | history)` with the task's rules | [`forecast`] |
//! | eq. (2), (3): basis, ridge fit, weight distribution | [`basis`], [`promp`] |
//! | eq. (4)–(6): recognition | [`ipromp::recognize`] |
//! | eq. (5), (7): likelihood, conditioning | [`promp`] (dense reference and fast low-rank form), [`ipromp`] |
//! | beyond the paper: pre-trigger only when it pays (expected waits) | [`pretrigger`] |
//! | demonstrations, model files | [`demos`], [`model`] |

pub mod bank;
pub mod basis;
pub mod demos;
pub mod eval;
pub mod forecast;
pub mod human;
pub mod ipromp;
pub mod kinematics;
pub mod lookup;
pub mod mixture;
pub mod model;
pub mod phase;
pub mod pretrigger;
pub mod promp;
pub mod stats;
pub mod task;

pub use basis::GaussianBasis;
pub use forecast::{Distribution, ForecastParams, Forecaster};
pub use ipromp::{InteractionPrimitive, Recognition};
pub use lookup::{Init, LookupTable, Prediction};
pub use model::Model;
pub use promp::{LatentPosterior, LowRankGaussian, Observation};
