//! `aip`: the user's command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

mod cell_cmd;
mod certs_cmd;
mod data_cmd;
mod eval_cmd;
mod ipromp_cmd;
mod predict_cmd;
mod replay_cmd;
mod robot_cmd;
mod sim_cmd;
mod viz_cmd;
mod watch_cmd;

/// aip: anticipative interaction primitives for human-robot collaboration.
#[derive(Parser)]
#[command(name = "aip", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Predict the next action from a history with the lookup table (eq. 1).
    Predict(predict_cmd::PredictArgs),
    /// Train Interaction ProMPs from demonstrations (eq. 2, 3) into a model file.
    Train(ipromp_cmd::TrainArgs),
    /// Recognise the interaction from an observed human movement (eq. 4-6).
    Recognize(ipromp_cmd::RecognizeArgs),
    /// Condition an interaction on an observed human movement and write the robot's trajectory (eq. 7).
    Condition(ipromp_cmd::ConditionArgs),
    /// Generate the seeded data: users' sequences, handover demonstrations.
    #[command(subcommand)]
    Data(data_cmd::DataCmd),
    /// The whole cell over zenoh on this computer: one simulated user, anticipation on, Table 1.
    Cell(cell_cmd::CellArgs),
    /// One simulated user's assembly with the executive in one process (no zenoh), fast.
    Sim(sim_cmd::SimArgs),
    /// Reproduce Table 1 and measure every part of the method: JSON, figures, report.
    Eval(eval_cmd::EvalArgs),
    /// Put a recording (MCAP from the recorder or `aip cell`) back onto zenoh.
    Replay(replay_cmd::ReplayArgs),
    /// Rewrite a recording cut short (a killed recorder) into a complete, indexed MCAP file.
    Recover(replay_cmd::RecoverArgs),
    /// Make a local CA and a certificate per service for TLS with mutual authentication (docs/deploy.md).
    Certs(certs_cmd::CertsArgs),
    /// Print every sample on a key expression as a JSON line, decoded by its encoding.
    Watch(watch_cmd::WatchArgs),
    /// Convert a recording: `aip export foxglove IN OUT` adds the 3D scene in Foxglove's schemas.
    #[command(subcommand)]
    Export(viz_cmd::ExportCmd),
    /// An animation (GIF) or pictures (PNG) of the cell from a recording.
    Render(viz_cmd::RenderArgs),
    /// Robot kinematics from a URDF.
    #[command(subcommand)]
    Robot(robot_cmd::RobotCmd),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Predict(a) => predict_cmd::run(a),
        Cmd::Train(a) => ipromp_cmd::train(a),
        Cmd::Recognize(a) => ipromp_cmd::recognize(a),
        Cmd::Condition(a) => ipromp_cmd::condition(a),
        Cmd::Robot(c) => robot_cmd::run(c),
        Cmd::Data(c) => data_cmd::run(c),
        Cmd::Sim(a) => sim_cmd::run(a),
        Cmd::Eval(a) => eval_cmd::run(a),
        Cmd::Cell(a) => cell_cmd::run(a),
        Cmd::Replay(a) => replay_cmd::run(a),
        Cmd::Recover(a) => replay_cmd::recover(a),
        Cmd::Certs(a) => certs_cmd::run(a),
        Cmd::Watch(a) => watch_cmd::run(a),
        Cmd::Export(c) => viz_cmd::export(c),
        Cmd::Render(a) => viz_cmd::render_run(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Writes `text` to `path` through a temporary file in the same folder, so that a reader never
/// sees half a file and a failure leaves any earlier file intact.
pub(crate) fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().with_context(|| format!("{}: not a file path", path.display()))?;
    let tmp: PathBuf = dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(())
}

/// Splits a comma-separated list of names, rejecting empty entries.
pub(crate) fn name_list(s: &str, what: &str) -> Result<Vec<String>> {
    let v: Vec<String> = s.split(',').map(|x| x.trim().to_string()).collect();
    if v.iter().any(String::is_empty) {
        bail!("{what} {s:?} has an empty name");
    }
    Ok(v)
}
