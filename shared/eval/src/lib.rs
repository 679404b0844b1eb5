//! `aip-eval`: measuring the cell. [`harness`] runs the executive node that the primitives
//! service runs against the simulated cell in one process (`aip sim`, `aip eval`); [`record`]
//! turns the cell's messages into per-handover records, the same code for `aip cell` over
//! zenoh and for the harness; [`table1`] computes the paper's Table 1 from them, once.
//! [`results`] holds what `aip eval` measures and the metrics behind it, [`plots`] draws it
//! (PNG and SVG) and [`report`] writes it up as Markdown.
//!
//! It sits on the simulation side: it links the simulator (`aip-arm-sim`), the executive
//! (`aip-primitives`) and the sequencer's logic (`aip-sequencer`), which link neither each
//! other nor it.

pub mod harness;
pub mod onset;
pub mod plots;
pub mod record;
pub mod render;
pub mod report;
pub mod results;
pub mod table1;
pub mod viz;

pub use harness::{RunOptions, RunResult, Seen, Tap, run, run_tapped};
pub use record::{MotionTimes, RunOut, RunRecorder, StepRecord, progress_line};
pub use table1::{HumanPace, Summary, TypeSummary, paper_reduction, print_table, summarize};
