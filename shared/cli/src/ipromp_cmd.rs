//! `aip train`, `aip recognize`, `aip condition`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use aip_core::demos::{Trajectory, read_demo_dir};
use aip_core::ipromp::{HumanObservation, TrainOptions};
use aip_core::model::Model;
use aip_core::phase::{self, PhaseCandidates, PhaseTracker};
use anyhow::{Context, Result, bail};
use clap::Args;

use crate::{name_list, write_atomic};

#[derive(Args)]
pub struct TrainArgs {
    /// Folder of demonstrations: DIR/<interaction>/*.csv, header t,<human dofs>,<robot dofs>.
    #[arg(long)]
    demos: PathBuf,
    /// Human (observed) DoFs, comma separated, as named in the CSV header.
    #[arg(long)]
    human_dofs: String,
    /// Robot DoFs, comma separated; default: every other column, in header order.
    #[arg(long)]
    robot_dofs: Option<String>,
    /// Model file to write.
    #[arg(long)]
    out: PathBuf,
    /// Number of basis functions per DoF (K); the default is the one the cell's shipped
    /// primitives are trained with (`aip_core::ipromp::DEFAULT_BASIS`).
    #[arg(long, default_value_t = TrainOptions::default().basis)]
    basis: usize,
    /// Basis width h (a variance in phase units); default (2/(K-1))^2, or (1/(K-1))^2 with --normalized.
    #[arg(long)]
    width: Option<f64>,
    /// Normalise the basis activations to sum 1 at each phase.
    #[arg(long)]
    normalized: bool,
    /// Ridge lambda of the per-DoF regression.
    #[arg(long, default_value_t = 1e-8)]
    ridge: f64,
    /// Observation noise variance of the human DoFs; default: cross-validated over the
    /// demonstrations (the held-out likelihood's best), or the fit residuals with fewer than 3.
    #[arg(long)]
    obs_noise: Option<f64>,
    /// Shrinkage (0..1) of the weight covariance's eigenvalues towards their mean; default:
    /// cross-validated together with the observation noise.
    #[arg(long)]
    shrinkage: Option<f64>,
    /// Folds of the cross-validation.
    #[arg(long, default_value_t = 10)]
    folds: usize,
}

pub fn train(a: TrainArgs) -> Result<()> {
    let human = name_list(&a.human_dofs, "--human-dofs")?;
    let sets = read_demo_dir(&a.demos)?;
    let robot = match &a.robot_dofs {
        Some(r) => name_list(r, "--robot-dofs")?,
        None => {
            let first = &sets[0].demos[0];
            first.columns.iter().filter(|c| !human.contains(c)).cloned().collect()
        }
    };
    if robot.is_empty() {
        bail!("no robot DoFs: the demonstrations have no column besides t and --human-dofs");
    }
    let opts = TrainOptions {
        basis: a.basis,
        width: a.width,
        normalized: a.normalized,
        ridge: a.ridge,
        obs_noise: a.obs_noise,
        shrinkage: a.shrinkage,
        folds: a.folds,
    };
    let model = Model::train(&sets, &human, &robot, &opts).map_err(anyhow::Error::msg)?;
    for (i, (p, s)) in model.interactions.iter().zip(&sets).enumerate() {
        eprintln!(
            "[{}/{}] {}: {} demonstrations, duration {:.3} ± {:.3} s ({:.3} .. {:.3}), {} weights, covariance rank {}, obs noise {:.3e} and shrinkage {} ({}; marker noise {:.3e})",
            i + 1,
            sets.len(),
            p.name,
            s.demos.len(),
            p.duration.mean,
            p.duration.std,
            p.duration.min,
            p.duration.max,
            p.mean.len(),
            p.prior.rank(),
            p.obs_noise,
            p.shrinkage,
            p.calibration.method,
            p.calibration.residual_noise
        );
    }
    write_atomic(&a.out, &model.to_json())?;
    eprintln!("wrote {} ({} interactions, human {:?}, robot {:?})", a.out.display(), model.interactions.len(), human, robot);
    Ok(())
}

#[derive(Args)]
pub struct RecognizeArgs {
    /// Model file written by `aip train`.
    #[arg(long)]
    model: PathBuf,
    /// Observed human movement: CSV t,<human dofs>, t in seconds from the start of the movement.
    #[arg(long)]
    observation: PathBuf,
    /// Duration of the whole movement (s); default: estimated per interaction (phase
    /// estimation over candidate durations covering the demonstrated ones and a human 0.7-1.4x
    /// their mean speed) and reported.
    #[arg(long)]
    duration: Option<f64>,
    /// Candidate durations per interaction when the duration is estimated.
    #[arg(long, default_value_t = aip_core::phase::DEFAULT_CANDIDATES)]
    candidates: usize,
    /// Prior p(n) as name=weight,... (normalised); default uniform.
    #[arg(long)]
    prior: Option<String>,
    /// Print JSON: {"posterior":{name:p},"log_likelihood":{name:l},"recognized","samples",
    /// "duration":{name:{"mean_s","std_s","phase","estimated"}}}.
    #[arg(long)]
    json: bool,
}

fn load(model: &Path, observation: &Path, duration: Option<f64>) -> Result<(Model, HumanObservation)> {
    if let Some(d) = duration
        && !(d > 0.0 && d.is_finite())
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    let model = Model::load(model)?;
    let traj = Trajectory::read_csv(observation)?;
    let obs = HumanObservation::from_trajectory(&traj, model.human_dofs())?;
    if let Some(t) = obs.t.first()
        && *t < 0.0
    {
        bail!("{}: t starts at {t}; t is seconds since the movement started, so it must be >= 0", observation.display());
    }
    Ok((model, obs))
}

/// The candidate durations: the one given, or the covering grid.
fn candidates(
    p: &aip_core::InteractionPrimitive,
    duration: Option<f64>,
    n: usize,
) -> Result<PhaseCandidates, aip_core::ipromp::PrimitiveError> {
    match duration {
        Some(d) => PhaseCandidates::known(d),
        None => PhaseCandidates::covering(&p.duration, n),
    }
}

fn warn_clamped(model: &Model, obs: &HumanObservation, duration: Option<f64>) {
    for p in &model.interactions {
        let (_, clamped) = p.observation(obs, duration);
        if clamped > 0 {
            eprintln!(
                "warning: {clamped} samples are past the end of {:?} ({:.3} s): they are taken as its end (phase 1); pass --duration if the movement is slower",
                p.name,
                duration.unwrap_or(p.duration.mean)
            );
        }
    }
}

pub fn recognize(a: RecognizeArgs) -> Result<()> {
    let (model, obs) = load(&a.model, &a.observation, a.duration)?;
    if a.candidates == 0 || a.candidates > 1000 {
        bail!("--candidates {}: use 1 to 1000", a.candidates);
    }
    if a.duration.is_some() {
        warn_clamped(&model, &obs, a.duration);
    }
    let prior = match &a.prior {
        None => None,
        Some(s) => {
            let mut w = vec![0.0; model.interactions.len()];
            for item in s.split(',') {
                let (name, v) = item.split_once('=').with_context(|| format!("--prior: {item:?} is not name=weight"))?;
                let i = model
                    .interactions
                    .iter()
                    .position(|p| p.name == name.trim())
                    .with_context(|| format!("--prior: no interaction {:?} in the model", name.trim()))?;
                let x: f64 = v.trim().parse().with_context(|| format!("--prior: {v:?} is not a number"))?;
                if !(x.is_finite() && x >= 0.0) {
                    bail!("--prior: {}={x}: a weight must be a finite number >= 0", name.trim());
                }
                w[i] = x;
            }
            Some(w)
        }
    };
    let ph = phase::recognize(&model.interactions, &obs, prior.as_deref(), |p| candidates(p, a.duration, a.candidates))
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.observation.display()))?;
    let r = &ph.recognition;
    if let Some(i) = (0..r.names.len()).find(|&i| !r.posterior[i].is_finite() || r.log_likelihood[i].is_nan()) {
        bail!(
            "{}: the posterior of {:?} is not a number: the observation's values are out of any usable range",
            a.observation.display(),
            r.names[i]
        );
    }
    if a.json {
        let mut post = serde_json::Map::new();
        let mut ll = serde_json::Map::new();
        let mut dur = serde_json::Map::new();
        for i in 0..r.names.len() {
            post.insert(r.names[i].clone(), r.posterior[i].into());
            // -inf (an impossible observation) is written as a string: JSON has no infinities
            ll.insert(r.names[i].clone(), json_number(r.log_likelihood[i]));
            let e = &ph.estimates[i];
            dur.insert(
                r.names[i].clone(),
                serde_json::json!({"mean_s": e.duration, "std_s": e.duration_std, "peak_s": e.peak_duration, "phase": e.phase, "estimated": a.duration.is_none()}),
            );
        }
        let out = serde_json::json!({
            "posterior": post,
            "log_likelihood": ll,
            "recognized": r.names[r.best],
            "samples": obs.t.len(),
            "duration": dur,
        });
        println!("{out}");
    } else {
        println!("{:<16} {:>10} {:>16} {:>16} {:>8}", "interaction", "posterior", "log-likelihood", "duration (s)", "phase");
        for i in 0..r.names.len() {
            let e = &ph.estimates[i];
            println!(
                "{:<16} {:>10.4} {:>16.3} {:>9.3} ± {:<5.3} {:>7.3}",
                r.names[i], r.posterior[i], r.log_likelihood[i], e.duration, e.duration_std, e.phase
            );
        }
        let how = if a.duration.is_some() { "given" } else { "estimated" };
        println!("recognized: {} (from {} samples; duration {how})", r.names[r.best], obs.t.len());
    }
    Ok(())
}

#[derive(Args)]
pub struct ConditionArgs {
    /// Model file written by `aip train`.
    #[arg(long)]
    model: PathBuf,
    /// The interaction to condition.
    #[arg(long)]
    interaction: String,
    /// Observed human movement: CSV t,<human dofs>.
    #[arg(long)]
    observation: PathBuf,
    /// Duration of the whole movement (s); default: estimated from the observation (phase
    /// estimation), and the trajectory written for the estimated duration.
    #[arg(long)]
    duration: Option<f64>,
    /// Candidate durations when the duration is estimated.
    #[arg(long, default_value_t = aip_core::phase::DEFAULT_CANDIDATES)]
    candidates: usize,
    /// Number of evenly spaced samples to write over the duration.
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Append a <dof>_std column (posterior standard deviation) per robot DoF.
    #[arg(long)]
    std: bool,
    /// CSV to write: t,<robot dofs>.
    #[arg(long)]
    out: PathBuf,
    /// End the trajectory on IK of the handover point the posterior predicts (the wrist at
    /// phase 1 plus the interaction type's `handover_offset`), from eq. (7)'s end posture, as
    /// the cell's executive does (docs/executive.md, item 6). Needs a cell (`--urdf`,
    /// `--toolbox`) whose arm's joints are the model's robot DoFs, a toolbox type named as the
    /// interaction, and the wrist's x, y, z as the human DoFs. The `_std` columns stay eq. (7)'s.
    #[arg(long)]
    handover_ik: bool,
    /// The robot and the task (for `--handover-ik`).
    #[command(flatten)]
    cell: aip_cell::CellFiles,
}

pub fn condition(a: ConditionArgs) -> Result<()> {
    if a.samples < 2 {
        bail!("--samples {}: need at least 2", a.samples);
    }
    let (model, obs) = load(&a.model, &a.observation, a.duration)?;
    let Some(p) = model.get(&a.interaction) else {
        let names: Vec<&str> = model.interactions.iter().map(|p| p.name.as_str()).collect();
        bail!("--interaction {:?}: the model has {}", a.interaction, names.join(", "));
    };
    if a.candidates == 0 || a.candidates > 1000 {
        bail!("--candidates {}: use 1 to 1000", a.candidates);
    }
    if a.duration.is_some() {
        warn_clamped(&Model::new(vec![p.clone()]).map_err(anyhow::Error::msg)?, &obs, a.duration);
    }
    let tracker = PhaseTracker::batch(p, candidates(p, a.duration, a.candidates)?, &obs, p.obs_noise)?;
    let post = tracker.posterior();
    let est = tracker.estimate();
    // the posterior is conditioned at the most probable duration: the trajectory lasts that long
    let dur = a.duration.unwrap_or(est.peak_duration);
    let mut traj = p.robot_trajectory(&post, dur, a.samples);
    if a.handover_ik {
        end_on_handover_point(&a, p, &post, &mut traj)?;
    }
    if let Some((i, j)) = (0..traj.t.len()).flat_map(|i| (0..traj.dofs.len()).map(move |j| (i, j))).find(|&(i, j)| {
        let v = traj.mean[(i, j)];
        !v.is_finite() || v.abs() > 1e6
    }) {
        bail!(
            "{}: the conditioned {} at t = {:.3} s is {}: the observation is far outside anything demonstrated",
            a.observation.display(),
            traj.dofs[j],
            traj.t[i],
            traj.mean[(i, j)]
        );
    }
    if a.duration.is_none() {
        eprintln!(
            "estimated duration {:.3} ± {:.3} s, most probable {:.3} s (latest sample at phase {:.3})",
            est.duration, est.duration_std, est.peak_duration, est.phase
        );
    }
    let mut out = String::from("t");
    for d in &traj.dofs {
        write!(out, ",{d}").unwrap();
    }
    if a.std {
        for d in &traj.dofs {
            write!(out, ",{d}_std").unwrap();
        }
    }
    out.push('\n');
    for i in 0..traj.t.len() {
        write!(out, "{}", traj.t[i]).unwrap();
        for j in 0..traj.dofs.len() {
            write!(out, ",{}", traj.mean[(i, j)]).unwrap();
        }
        if a.std {
            for j in 0..traj.dofs.len() {
                write!(out, ",{}", traj.cov[i][(j, j)].max(0.0).sqrt()).unwrap();
            }
        }
        out.push('\n');
    }
    write_atomic(&a.out, &out)?;
    eprintln!("wrote {} ({} samples over {:.3} s, conditioned on {} human samples)", a.out.display(), traj.t.len(), dur, obs.t.len());
    Ok(())
}

/// `aip condition --handover-ik`: the trajectory's end moved onto IK of the handover point the
/// posterior predicts, as the executive does (`aip_core::ipromp::retarget_end`).
fn end_on_handover_point(
    a: &ConditionArgs,
    p: &aip_core::ipromp::InteractionPrimitive,
    post: &aip_core::promp::LatentPosterior,
    traj: &mut aip_core::ipromp::ConditionedTrajectory,
) -> Result<()> {
    let layout = a.cell.layout()?;
    let arm = layout.arm_joints();
    if traj.dofs != arm {
        bail!("--handover-ik: the model's robot DoFs {:?} are not the arm's joints {:?} (pass the robot with --urdf)", traj.dofs, arm);
    }
    let offset = layout.handover_offset(&a.interaction).map_err(|e| anyhow::anyhow!("--handover-ik: {e}"))?;
    let (m, _) = p.human_at(post, 1.0);
    if m.len() != 3 {
        bail!("--handover-ik: the human DoFs {:?} must be the wrist's x, y, z (m)", p.human_dofs);
    }
    let wrist = nalgebra::Vector3::new(m[0], m[1], m[2]);
    let target = wrist + offset;
    match layout.end_on_handover_point(&a.interaction, &wrist, &mut traj.mean) {
        Some(moved) => {
            eprintln!(
                "end on IK of the handover point [{:.4}, {:.4}, {:.4}] (the predicted wrist plus the offset): eq. (7)'s end moved by at most {moved:.4} rad",
                target.x, target.y, target.z
            );
        }
        None => eprintln!(
            "IK of the handover point [{:.4}, {:.4}, {:.4}] does not converge from eq. (7)'s end posture: eq. (7)'s trajectory written",
            target.x, target.y, target.z
        ),
    }
    Ok(())
}

/// A number for JSON: finite values as numbers, infinities and NaN as their names (JSON has
/// neither).
fn json_number(v: f64) -> serde_json::Value {
    if v.is_finite() { v.into() } else { v.to_string().into() }
}
