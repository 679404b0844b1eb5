//! `aip train`, `aip recognize`, `aip condition`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use aip_core::demos::{Trajectory, read_demo_dir};
use aip_core::ipromp::{self, HumanObservation, TrainOptions};
use aip_core::model::Model;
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
    /// Number of basis functions per DoF (K).
    #[arg(long, default_value_t = 20)]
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
    /// Observation noise variance of the human DoFs; default: estimated from the fit residuals.
    #[arg(long)]
    obs_noise: Option<f64>,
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
    let opts = TrainOptions { basis: a.basis, width: a.width, normalized: a.normalized, ridge: a.ridge, obs_noise: a.obs_noise };
    let model = Model::train(&sets, &human, &robot, &opts).map_err(anyhow::Error::msg)?;
    for (i, (p, s)) in model.interactions.iter().zip(&sets).enumerate() {
        eprintln!(
            "[{}/{}] {}: {} demonstrations, duration {:.3} ± {:.3} s, {} weights, covariance rank {}, obs noise {:.3e}",
            i + 1,
            sets.len(),
            p.name,
            s.demos.len(),
            p.duration.mean,
            p.duration.std,
            p.mean.len(),
            p.prior.rank(),
            p.obs_noise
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
    /// Duration of the whole movement (s); default: each interaction's demonstrated mean.
    #[arg(long)]
    duration: Option<f64>,
    /// Prior p(n) as name=weight,... (normalised); default uniform.
    #[arg(long)]
    prior: Option<String>,
    /// Print JSON: {"posterior":{name:p},"log_likelihood":{name:l}}.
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
    warn_clamped(&model, &obs, a.duration);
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
                w[i] = v.trim().parse().with_context(|| format!("--prior: {v:?} is not a number"))?;
            }
            Some(w)
        }
    };
    let r = ipromp::recognize(&model.interactions, &obs, a.duration, prior.as_deref())?;
    if a.json {
        let mut post = serde_json::Map::new();
        let mut ll = serde_json::Map::new();
        for i in 0..r.names.len() {
            post.insert(r.names[i].clone(), r.posterior[i].into());
            ll.insert(r.names[i].clone(), r.log_likelihood[i].into());
        }
        let out = serde_json::json!({
            "posterior": post,
            "log_likelihood": ll,
            "recognized": r.names[r.best],
            "samples": obs.t.len(),
        });
        println!("{out}");
    } else {
        println!("{:<16} {:>10} {:>16}", "interaction", "posterior", "log-likelihood");
        for i in 0..r.names.len() {
            println!("{:<16} {:>10.4} {:>16.3}", r.names[i], r.posterior[i], r.log_likelihood[i]);
        }
        println!("recognized: {} (from {} samples)", r.names[r.best], obs.t.len());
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
    /// Duration of the whole movement (s); default: the interaction's demonstrated mean.
    #[arg(long)]
    duration: Option<f64>,
    /// Number of evenly spaced samples to write over the duration.
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Append a <dof>_std column (posterior standard deviation) per robot DoF.
    #[arg(long)]
    std: bool,
    /// CSV to write: t,<robot dofs>.
    #[arg(long)]
    out: PathBuf,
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
    warn_clamped(&Model::new(vec![p.clone()]).map_err(anyhow::Error::msg)?, &obs, a.duration);
    let (_, post) = p.condition(&obs, a.duration)?;
    let dur = a.duration.unwrap_or(p.duration.mean);
    let traj = p.robot_trajectory(&post, dur, a.samples);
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
