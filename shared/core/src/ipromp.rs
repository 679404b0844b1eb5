//! Interaction ProMPs (Maeda et al. 2016) as the paper uses them: one primitive per interaction
//! pattern (e.g. plate handover, screw handover) over the stacked human and robot DoFs,
//! recognition of the pattern from the human alone (eq. 4–6), and conditioning of the robot on
//! the observed human (eq. 7).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::basis::GaussianBasis;
use crate::demos::{DataError, Trajectory};
use crate::promp::{self, LatentPosterior, LowRankGaussian, Observation};
use crate::stats;

/// Duration statistics of the demonstrations (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Duration {
    /// Mean duration.
    pub mean: f64,
    /// Sample standard deviation.
    pub std: f64,
}

/// How to train a primitive.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Number of basis functions per DoF, `K`.
    pub basis: usize,
    /// Basis width `h` (a variance in phase units); `None` for [`GaussianBasis::default_width`].
    pub width: Option<f64>,
    /// Normalise the basis activations.
    pub normalized: bool,
    /// Ridge `λ` of the per-DoF regression.
    pub ridge: f64,
    /// Observation noise variance `σ²` of the human DoFs; `None` estimates it from the residuals
    /// of the human DoFs' ridge fits (floored at `1e-6`).
    pub obs_noise: Option<f64>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions { basis: 20, width: None, normalized: false, ridge: 1e-8, obs_noise: None }
    }
}

/// One trained Interaction ProMP.
#[derive(Debug, Clone, PartialEq)]
pub struct InteractionPrimitive {
    /// Name of the interaction pattern.
    pub name: String,
    /// Human DoFs (observed), first in the stacked weights.
    pub human_dofs: Vec<String>,
    /// Robot DoFs (predicted).
    pub robot_dofs: Vec<String>,
    /// Basis shared by all DoFs.
    pub basis: GaussianBasis,
    /// Ridge used for training (kept for the record).
    pub ridge: f64,
    /// `μ_w`, dof-major, human first.
    pub mean: DVector<f64>,
    /// `Σ_w`.
    pub cov: DMatrix<f64>,
    /// `σ²` of eq. (5) and (7), per observed human value.
    pub obs_noise: f64,
    /// Demonstrated durations.
    pub duration: Duration,
    /// Number of demonstrations it was trained on (0 if unknown).
    pub demonstrations: usize,
    /// `Σ_w` factored for fast inference.
    pub prior: LowRankGaussian,
}

/// A human observation in time: `t` (s from the start of the movement) and the human DoFs in the
/// primitives' order.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanObservation {
    /// Time since the movement started, seconds.
    pub t: Vec<f64>,
    /// One row per sample, one column per human DoF.
    pub values: DMatrix<f64>,
}

impl HumanObservation {
    /// Takes the human DoFs of a CSV trajectory (`t,<human dofs>`), checking every column is there.
    pub fn from_trajectory(traj: &Trajectory, human_dofs: &[String]) -> Result<Self, DataError> {
        Ok(HumanObservation { t: traj.t.clone(), values: traj.select(human_dofs)? })
    }

    /// Phases for a movement of `duration` seconds, clamped to `[0, 1]`; also how many were
    /// clamped (a human slower than `duration` holds the end of the movement).
    pub fn phases(&self, duration: f64) -> (Vec<f64>, usize) {
        let mut clamped = 0;
        let z = self
            .t
            .iter()
            .map(|t| {
                let z = t / duration;
                if !(0.0..=1.0).contains(&z) {
                    clamped += 1;
                }
                z.clamp(0.0, 1.0)
            })
            .collect();
        (z, clamped)
    }
}

/// Errors of training and inference.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PrimitiveError {
    /// Training data unusable.
    #[error("{0}")]
    Data(#[from] DataError),
    /// Something numerically impossible (a singular system, a bad parameter).
    #[error("{0}")]
    Numeric(String),
}

impl InteractionPrimitive {
    /// Trains one primitive from demonstrations (eq. 2 and 3). Each demonstration is time
    /// normalised to phase `[0, 1]`; their durations are kept as mean and std.
    pub fn train(
        name: &str,
        human_dofs: &[String],
        robot_dofs: &[String],
        demos: &[Trajectory],
        opts: &TrainOptions,
    ) -> Result<Self, PrimitiveError> {
        if demos.is_empty() {
            return Err(PrimitiveError::Numeric(format!("interaction {name:?} has no demonstrations")));
        }
        let basis = GaussianBasis::linspace(
            opts.basis,
            opts.width.unwrap_or_else(|| GaussianBasis::default_width(opts.basis, opts.normalized)),
            opts.normalized,
        );
        basis.validate().map_err(PrimitiveError::Numeric)?;
        if !(opts.ridge >= 0.0 && opts.ridge.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("ridge {} must be a finite number >= 0", opts.ridge)));
        }
        let dofs: Vec<String> = human_dofs.iter().chain(robot_dofs).cloned().collect();
        let mut weights = Vec::with_capacity(demos.len());
        let mut durations = Vec::with_capacity(demos.len());
        let mut sq_res = 0.0;
        let mut n_res = 0usize;
        for d in demos {
            if d.t.len() < 2 {
                return Err(
                    DataError { file: d.source.clone(), line: None, message: "a demonstration needs at least two samples".into() }.into()
                );
            }
            let y = d.select(&dofs)?;
            let z = d.phases();
            let w = promp::stack_weights(&basis, &z, &y, opts.ridge)
                .ok_or_else(|| PrimitiveError::Numeric(format!("{}: the ridge regression is singular; raise --ridge", d.source)))?;
            // residuals of the human DoFs, for the default observation noise
            let phi = basis.design(&z);
            let k = basis.len();
            for h in 0..human_dofs.len() {
                let fit = &phi * w.rows(h * k, k);
                sq_res += (fit - y.column(h)).norm_squared();
                n_res += z.len();
            }
            weights.push(w);
            durations.push(d.duration());
        }
        let (mean, cov) = promp::weight_statistics(&weights);
        let (dm, ds) = stats::mean_std(&durations);
        let obs_noise = opts.obs_noise.unwrap_or_else(|| (sq_res / n_res.max(1) as f64).max(1e-6));
        Self::new(
            name.to_string(),
            human_dofs.to_vec(),
            robot_dofs.to_vec(),
            basis,
            opts.ridge,
            mean,
            cov,
            obs_noise,
            Duration { mean: dm, std: ds },
            demos.len(),
        )
    }

    /// Builds a primitive from its parameters (as read from a model file), checking them.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: String,
        human_dofs: Vec<String>,
        robot_dofs: Vec<String>,
        basis: GaussianBasis,
        ridge: f64,
        mean: DVector<f64>,
        cov: DMatrix<f64>,
        obs_noise: f64,
        duration: Duration,
        demonstrations: usize,
    ) -> Result<Self, PrimitiveError> {
        basis.validate().map_err(PrimitiveError::Numeric)?;
        if human_dofs.is_empty() {
            return Err(PrimitiveError::Numeric("no human DoFs".into()));
        }
        let n = (human_dofs.len() + robot_dofs.len()) * basis.len();
        if mean.len() != n {
            return Err(PrimitiveError::Numeric(format!("mean has {} entries, expected {n} ((human + robot DoFs) x basis)", mean.len())));
        }
        if !(obs_noise > 0.0 && obs_noise.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("obs_noise {obs_noise} must be positive")));
        }
        if !(duration.mean > 0.0 && duration.mean.is_finite() && duration.std >= 0.0) {
            return Err(PrimitiveError::Numeric(format!(
                "duration mean {} / std {} must be positive / non-negative",
                duration.mean, duration.std
            )));
        }
        let prior = LowRankGaussian::from_covariance(mean.clone(), &cov, basis.len(), 1e-12).map_err(PrimitiveError::Numeric)?;
        Ok(InteractionPrimitive {
            name,
            human_dofs,
            robot_dofs,
            basis,
            ridge: ridge.max(0.0),
            mean,
            cov,
            obs_noise,
            duration,
            demonstrations,
            prior,
        })
    }

    /// Indices of the human DoFs in the stacked weights.
    pub fn human_indices(&self) -> Vec<usize> {
        (0..self.human_dofs.len()).collect()
    }

    /// Indices of the robot DoFs in the stacked weights.
    pub fn robot_indices(&self) -> Vec<usize> {
        let p = self.human_dofs.len();
        (p..p + self.robot_dofs.len()).collect()
    }

    /// The observation in this primitive's phase, for a movement of `duration` seconds (the
    /// demonstrated mean when `None`).
    pub fn observation(&self, obs: &HumanObservation, duration: Option<f64>) -> (Observation, usize) {
        let (phases, clamped) = obs.phases(duration.unwrap_or(self.duration.mean));
        (Observation { phases, dofs: self.human_indices(), values: obs.values.clone() }, clamped)
    }

    /// Eq. (5) and (7): log-likelihood of the observed human and the posterior.
    pub fn condition(&self, obs: &HumanObservation, duration: Option<f64>) -> Result<(f64, LatentPosterior), PrimitiveError> {
        let (o, _) = self.observation(obs, duration);
        self.prior
            .condition_with_likelihood(&self.basis, &o, self.obs_noise)
            .ok_or_else(|| PrimitiveError::Numeric(format!("{}: the innovation covariance is not positive definite", self.name)))
    }

    /// Eq. (3) under a posterior: the robot's mean trajectory and per-step covariance at `n`
    /// evenly spaced times over `duration` seconds.
    pub fn robot_trajectory(&self, post: &LatentPosterior, duration: f64, n: usize) -> ConditionedTrajectory {
        let t: Vec<f64> = if n == 1 { vec![0.0] } else { (0..n).map(|i| duration * i as f64 / (n - 1) as f64).collect() };
        let z: Vec<f64> = t.iter().map(|t| t / duration).collect();
        let dofs = self.robot_indices();
        ConditionedTrajectory {
            t,
            dofs: self.robot_dofs.clone(),
            mean: self.prior.mean_trajectory(&self.basis, post, &dofs, &z),
            cov: self.prior.step_covariances(&self.basis, post, &dofs, &z),
        }
    }
}

impl InteractionPrimitive {
    /// Eq. (3) under a posterior, the mean only: the robot's mean trajectory at `n` evenly
    /// spaced phases over 0..1 (one row per phase), without the per-step covariances of
    /// [`InteractionPrimitive::robot_trajectory`] (what an online executive needs, cheaply).
    pub fn robot_mean(&self, post: &LatentPosterior, n: usize) -> DMatrix<f64> {
        let z: Vec<f64> = if n == 1 { vec![0.0] } else { (0..n).map(|i| i as f64 / (n - 1) as f64).collect() };
        self.prior.mean_trajectory(&self.basis, post, &self.robot_indices(), &z)
    }
}

/// A robot trajectory from eq. (3) under the conditioned weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionedTrajectory {
    /// Times (s).
    pub t: Vec<f64>,
    /// Robot DoF names, the columns of `mean`.
    pub dofs: Vec<String>,
    /// Mean, one row per time.
    pub mean: DMatrix<f64>,
    /// Covariance of the robot DoFs at each time.
    pub cov: Vec<DMatrix<f64>>,
}

/// The result of eq. (4)–(6) over a set of primitives.
#[derive(Debug, Clone, PartialEq)]
pub struct Recognition {
    /// The primitives' names.
    pub names: Vec<String>,
    /// `log p(y* | n)`, eq. (5).
    pub log_likelihood: Vec<f64>,
    /// `p(n | y*)`, eq. (4).
    pub posterior: Vec<f64>,
    /// Index of `Ŝ`, eq. (6).
    pub best: usize,
    /// The posterior over weights of each primitive given the same observation (eq. 7), so the
    /// recognised one can be used without conditioning again.
    pub conditioned: Vec<LatentPosterior>,
}

/// Eq. (4)–(6): recognise the interaction from the human observation. `prior` is `p(n)`
/// (uniform when `None`); `duration` is the movement's duration (each primitive's demonstrated
/// mean when `None`).
pub fn recognize(
    primitives: &[InteractionPrimitive],
    obs: &HumanObservation,
    duration: Option<f64>,
    prior: Option<&[f64]>,
) -> Result<Recognition, PrimitiveError> {
    if primitives.is_empty() {
        return Err(PrimitiveError::Numeric("no primitives to recognise from".into()));
    }
    let log_prior: Vec<f64> = match prior {
        Some(p) if p.len() == primitives.len() && p.iter().all(|v| *v >= 0.0) && p.iter().sum::<f64>() > 0.0 => {
            let s: f64 = p.iter().sum();
            p.iter().map(|v| (v / s).ln()).collect()
        }
        Some(p) => {
            return Err(PrimitiveError::Numeric(format!(
                "prior {p:?} must have one non-negative entry per primitive ({}) and a positive sum",
                primitives.len()
            )));
        }
        None => vec![-(primitives.len() as f64).ln(); primitives.len()],
    };
    let mut ll = Vec::with_capacity(primitives.len());
    let mut conditioned = Vec::with_capacity(primitives.len());
    for p in primitives {
        let (l, post) = p.condition(obs, duration)?;
        ll.push(l);
        conditioned.push(post);
    }
    let posterior = stats::posterior_from_log(&ll, &log_prior);
    let best = (0..posterior.len()).fold(0, |b, i| if posterior[i] > posterior[b] { i } else { b });
    Ok(Recognition { names: primitives.iter().map(|p| p.name.clone()).collect(), log_likelihood: ll, posterior, best, conditioned })
}
