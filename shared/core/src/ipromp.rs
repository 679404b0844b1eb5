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
    /// Shortest demonstration.
    pub min: f64,
    /// Longest demonstration.
    pub max: f64,
}

impl Duration {
    /// The statistics of some durations (`None` when there are none or one is not a positive
    /// finite number).
    pub fn of(durations: &[f64]) -> Option<Self> {
        if durations.is_empty() || durations.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
            return None;
        }
        let (mean, std) = stats::mean_std(durations);
        let min = durations.iter().copied().fold(f64::INFINITY, f64::min);
        let max = durations.iter().copied().fold(0.0, f64::max);
        // the mean lies in [min, max], but its rounding may not: three demonstrations of 0.39 s
        // have a computed mean of 0.38999999999999996 s (found by tests/tests/fuzz.rs)
        Some(Duration { mean: mean.clamp(min, max), std, min, max })
    }
}

/// How the observation noise `σ²` and the prior's shrinkage `ρ` were chosen (recorded in the
/// model file, version 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// `cross-validated` (both chosen by held-out likelihood), `given` (both set by the user),
    /// `partly given` (one set, the other cross-validated), `residual` (σ² from the fit
    /// residuals, ρ = 0: too few demonstrations to cross-validate, or a version 1 file).
    pub method: String,
    /// Folds of the cross-validation (0 when none).
    pub folds: usize,
    /// Mean held-out log-likelihood per observed value at the chosen `σ²` and `ρ`, or `None`.
    pub held_out_log_likelihood: Option<f64>,
    /// The `σ²` the fit residuals alone would give (marker noise), for comparison.
    pub residual_noise: f64,
}

/// How to train a primitive.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Number of basis functions per DoF, `K` (default [`DEFAULT_BASIS`]).
    pub basis: usize,
    /// Basis width `h` (a variance in phase units); `None` for [`GaussianBasis::default_width`].
    pub width: Option<f64>,
    /// Normalise the basis activations.
    pub normalized: bool,
    /// Ridge `λ` of the per-DoF regression.
    pub ridge: f64,
    /// Observation noise variance `σ²` of the human DoFs; `None` chooses it by cross-validation
    /// (see [`calibrate`]), or from the fit residuals with fewer than 3 demonstrations.
    pub obs_noise: Option<f64>,
    /// Shrinkage `ρ` of `Σ_w`'s eigenvalues ([`LowRankGaussian::shrunk`]); `None` chooses it by
    /// cross-validation together with `σ²`.
    pub shrinkage: Option<f64>,
    /// Folds of the cross-validation (at most one per demonstration).
    pub folds: usize,
}

/// The default number of basis functions per DoF, `K = 8`: chosen on demonstrations that the
/// shipped ones are not (`aip data demos --per-interaction 20 --seed S` for S = 2..5, each
/// 5-fold cross-validated by `aip eval --recognition-only --demos DIR --basis K` for K in
/// 6, 8, 10, 12, 14, 16, 20, 24), as the `K` that recognises best at 10 % of the movement with
/// nothing lost at a later fraction: 0.93 on every seed, where K = 20 gave 0.65-0.82; the
/// conditioned end posture's error at 30 % is the same (mean ratio to the prior's 0.48 against
/// 0.49). A reach is smooth: 8 overlapping Gaussians over the phase fit it within 1.3 mm; why
/// more of them recognise a reach's first tenth worse is not isolated (docs/executive.md item 6
/// has the sweep and what the choice costs).
pub const DEFAULT_BASIS: usize = 8;

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions { basis: DEFAULT_BASIS, width: None, normalized: false, ridge: 1e-8, obs_noise: None, shrinkage: None, folds: 10 }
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
    /// Shrinkage `ρ` applied to `Σ_w` (already in `cov`; kept for the record).
    pub shrinkage: f64,
    /// How `obs_noise` and `shrinkage` were chosen.
    pub calibration: Calibration,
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
    /// normalised to phase `[0, 1]`; their durations are kept (mean, std, range). The
    /// observation noise `σ²` and the shrinkage `ρ` of `Σ_w` are cross-validated ([`calibrate`])
    /// unless `opts` gives them.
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
        check_dofs(human_dofs, robot_dofs)?;
        if opts.basis == 0 || opts.basis > MAX_BASIS {
            return Err(PrimitiveError::Numeric(format!("{} basis functions: use 1 to {MAX_BASIS}", opts.basis)));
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
        if let Some(v) = opts.obs_noise
            && !(v > 0.0 && v.is_finite())
        {
            return Err(PrimitiveError::Numeric(format!("observation noise {v} must be a positive finite variance")));
        }
        let dofs: Vec<String> = human_dofs.iter().chain(robot_dofs).cloned().collect();
        let mut weights = Vec::with_capacity(demos.len());
        let mut durations = Vec::with_capacity(demos.len());
        let mut observed = Vec::with_capacity(demos.len());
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
            // residuals of the human DoFs: the marker noise, for comparison and for the fallback
            let phi = basis.design(&z);
            let k = basis.len();
            for h in 0..human_dofs.len() {
                let fit = &phi * w.rows(h * k, k);
                sq_res += (fit - y.column(h)).norm_squared();
                n_res += z.len();
            }
            observed.push(Observation {
                phases: z,
                dofs: (0..human_dofs.len()).collect(),
                values: y.columns(0, human_dofs.len()).into_owned(),
            });
            weights.push(w);
            durations.push(d.duration());
        }
        let duration = Duration::of(&durations)
            .ok_or_else(|| PrimitiveError::Numeric(format!("interaction {name:?}: every demonstration must last a positive time")))?;
        let (mean, cov) = promp::weight_statistics(&weights);
        let residual_noise = (sq_res / n_res.max(1) as f64).max(1e-12);
        let cal = calibrate(&basis, &weights, &observed, opts, residual_noise)?;
        let prior = LowRankGaussian::from_covariance(mean.clone(), &cov, basis.len(), 1e-12)
            .map_err(PrimitiveError::Numeric)?
            .shrunk(cal.shrinkage)
            .map_err(PrimitiveError::Numeric)?;
        let mut cov = prior.covariance();
        promp::symmetrize(&mut cov);
        Self::new(
            name.to_string(),
            human_dofs.to_vec(),
            robot_dofs.to_vec(),
            basis,
            opts.ridge,
            mean,
            cov,
            cal.obs_noise,
            duration,
            demos.len(),
        )
        .map(|p| p.with_calibration(cal.shrinkage, cal.record))
    }

    /// The same primitive with its calibration record.
    pub fn with_calibration(mut self, shrinkage: f64, calibration: Calibration) -> Self {
        self.shrinkage = shrinkage;
        self.calibration = calibration;
        self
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
        check_dofs(&human_dofs, &robot_dofs)?;
        let n = (human_dofs.len() + robot_dofs.len()) * basis.len();
        if mean.len() != n {
            return Err(PrimitiveError::Numeric(format!("mean has {} entries, expected {n} ((human + robot DoFs) x basis)", mean.len())));
        }
        if !(obs_noise > 0.0 && obs_noise.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("obs_noise {obs_noise} must be positive")));
        }
        if !(duration.mean > 0.0 && duration.mean.is_finite() && duration.std >= 0.0 && duration.std.is_finite()) {
            return Err(PrimitiveError::Numeric(format!(
                "duration mean {} / std {} must be positive / non-negative",
                duration.mean, duration.std
            )));
        }
        if !(duration.min > 0.0 && duration.min <= duration.mean && duration.mean <= duration.max && duration.max.is_finite()) {
            return Err(PrimitiveError::Numeric(format!(
                "duration range {} .. {} s must be positive and contain the mean {} s",
                duration.min, duration.max, duration.mean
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
            shrinkage: 0.0,
            calibration: Calibration { method: "given".into(), folds: 0, held_out_log_likelihood: None, residual_noise: obs_noise },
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
    /// Eq. (3) at phase `z` under a posterior, for the human's DoFs: the mean and covariance of
    /// where the human is (at `z = 1`: the handover point that eq. (7)'s conditioning predicts,
    /// the ellipsoid a 3D view draws around it).
    pub fn human_at(&self, post: &LatentPosterior, z: f64) -> (DVector<f64>, DMatrix<f64>) {
        let dofs = self.human_indices();
        let m = self.prior.mean_trajectory(&self.basis, post, &dofs, &[z]);
        let c = self.prior.step_covariances(&self.basis, post, &dofs, &[z]);
        (m.row(0).transpose(), c.into_iter().next().expect("one phase, one covariance"))
    }

    /// Eq. (3) under a posterior, the mean only: the robot's mean trajectory at `n` evenly
    /// spaced phases over 0..1 (one row per phase), without the per-step covariances of
    /// [`InteractionPrimitive::robot_trajectory`] (what an online executive needs, cheaply).
    pub fn robot_mean(&self, post: &LatentPosterior, n: usize) -> DMatrix<f64> {
        let z: Vec<f64> = if n == 1 { vec![0.0] } else { (0..n).map(|i| i as f64 / (n - 1) as f64).collect() };
        self.prior.mean_trajectory(&self.basis, post, &self.robot_indices(), &z)
    }
}

/// Moves the end of a mean trajectory onto `goal`, keeping its start and its shape: row `i` of
/// `mean` (`n` rows at evenly spaced phases `z_i = i / (n - 1)`, one column per DoF) gains
/// `s(z_i) (goal - mean_end)`, with `s` the minimum-jerk profile ([`crate::human::min_jerk`]:
/// 0 at phase 0 and 1 at phase 1, with zero slope and curvature at both), so the first row is
/// unchanged, the last is `goal` exactly, and no velocity is added at either end.
///
/// Not an equation of the paper. Eq. (7)'s mean is affine in what it observes, while the
/// demonstrated robot posture is IK of where the hand goes, a curved function of it; the
/// executive uses this to end the conditioned trajectory (eq. 3 under eq. 7's posterior) on IK
/// of the handover point the same posterior predicts (docs/executive.md, item 6). `goal` must
/// hold one value per column; with fewer than two rows nothing changes.
pub fn retarget_end(mean: &mut DMatrix<f64>, goal: &[f64]) {
    let (n, dof) = mean.shape();
    assert_eq!(goal.len(), dof, "retarget_end: one goal value per DoF");
    if n < 2 {
        return;
    }
    let delta: Vec<f64> = (0..dof).map(|j| goal[j] - mean[(n - 1, j)]).collect();
    for i in 1..n {
        let s = crate::human::min_jerk(i as f64 / (n - 1) as f64);
        for (j, d) in delta.iter().enumerate() {
            mean[(i, j)] += s * d;
        }
    }
    // exactly the goal, whatever the rounding of s(1) * delta
    for (j, g) in goal.iter().enumerate() {
        mean[(n - 1, j)] = *g;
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
    let log_prior = log_prior(prior, primitives.len())?;
    let mut ll = Vec::with_capacity(primitives.len());
    let mut conditioned = Vec::with_capacity(primitives.len());
    for p in primitives {
        let (l, post) = p.condition(obs, duration)?;
        ll.push(l);
        conditioned.push(post);
    }
    if let Some((i, l)) = ll.iter().enumerate().find(|(_, l)| l.is_nan()) {
        return Err(PrimitiveError::Numeric(format!(
            "the likelihood of {:?} is {l}: the observation's values are out of any numeric range",
            primitives[i].name
        )));
    }
    let posterior = stats::posterior_from_log(&ll, &log_prior);
    let best = (0..posterior.len()).fold(0, |b, i| if posterior[i] > posterior[b] { i } else { b });
    Ok(Recognition { names: primitives.iter().map(|p| p.name.clone()).collect(), log_likelihood: ll, posterior, best, conditioned })
}

/// `log p(n)` from a prior given per primitive (normalised; uniform when `None`). Every entry
/// must be finite and non-negative and their sum positive.
pub fn log_prior(prior: Option<&[f64]>, n: usize) -> Result<Vec<f64>, PrimitiveError> {
    if n == 0 {
        return Err(PrimitiveError::Numeric("no primitives to recognise from".into()));
    }
    match prior {
        Some(p) if p.len() == n && p.iter().all(|v| v.is_finite() && *v >= 0.0) && p.iter().sum::<f64>() > 0.0 => {
            let s: f64 = p.iter().sum();
            if !s.is_finite() {
                return Err(PrimitiveError::Numeric(format!("prior {p:?}: the entries' sum overflows")));
            }
            Ok(p.iter().map(|v| (v / s).ln()).collect())
        }
        Some(p) => Err(PrimitiveError::Numeric(format!(
            "prior {p:?} must have one finite non-negative entry per primitive ({n}) and a positive sum"
        ))),
        None => Ok(vec![-(n as f64).ln(); n]),
    }
}

/// The most basis functions per DoF a primitive may have (a model of 10 DoFs then has 10,000
/// weights and a 800 MB covariance: far beyond any movement's need).
pub const MAX_BASIS: usize = 1000;

/// DoF names must be non-empty, distinct, and a human DoF never also a robot DoF.
fn check_dofs(human: &[String], robot: &[String]) -> Result<(), PrimitiveError> {
    if human.is_empty() {
        return Err(PrimitiveError::Numeric("no human DoFs".into()));
    }
    let all: Vec<&String> = human.iter().chain(robot).collect();
    if let Some(e) = all.iter().find(|n| n.trim().is_empty()) {
        return Err(PrimitiveError::Numeric(format!("a DoF name is empty ({e:?})")));
    }
    for (i, a) in all.iter().enumerate() {
        if all[..i].contains(a) {
            let which = if human.contains(a) && robot.contains(a) { "is both a human and a robot DoF" } else { "appears twice" };
            return Err(PrimitiveError::Numeric(format!("DoF {a:?} {which}")));
        }
    }
    Ok(())
}

/// What [`calibrate`] chose.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrated {
    /// `σ²`.
    pub obs_noise: f64,
    /// `ρ`.
    pub shrinkage: f64,
    /// The record for the model file.
    pub record: Calibration,
}

/// Candidate shrinkages tried by [`calibrate`].
pub const SHRINKAGE_GRID: [f64; 7] = [0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75];

/// Observation noise `σ²` and shrinkage `ρ` by `k`-fold cross-validation over the
/// demonstrations: for every fold the prior (eq. 3) is estimated from the other demonstrations,
/// shrunk by `ρ`, and the held-out demonstrations' human trajectories (at their own phases) are
/// scored by eq. (5); the pair with the highest total held-out log-likelihood wins (a proper
/// scoring rule, so the predictive distributions of eq. 4-7 are calibrated on data the prior
/// has not seen). `σ²` is searched on a log grid from the marker noise to the data's variance,
/// then refined by golden section. The fit residuals alone (`residual_noise`, the marker noise)
/// are far too small: a held-out movement is not in the span of the demonstrations, and eq. (7)
/// would trust every misfit. Fewer than 3 demonstrations: `σ²` from the residuals, `ρ = 0`.
pub fn calibrate(
    basis: &GaussianBasis,
    weights: &[DVector<f64>],
    observed: &[Observation],
    opts: &TrainOptions,
    residual_noise: f64,
) -> Result<Calibrated, PrimitiveError> {
    if let Some(r) = opts.shrinkage
        && !(0.0..=1.0).contains(&r)
    {
        return Err(PrimitiveError::Numeric(format!("shrinkage {r} must be in [0, 1]")));
    }
    let record = |method: &str, folds: usize, ll: Option<f64>| Calibration {
        method: method.into(),
        folds,
        held_out_log_likelihood: ll,
        residual_noise,
    };
    if let (Some(noise), Some(rho)) = (opts.obs_noise, opts.shrinkage) {
        return Ok(Calibrated { obs_noise: noise, shrinkage: rho, record: record("given", 0, None) });
    }
    if weights.len() < 3 {
        return Ok(Calibrated {
            obs_noise: opts.obs_noise.unwrap_or(residual_noise),
            shrinkage: opts.shrinkage.unwrap_or(0.0),
            record: record("residual", 0, None),
        });
    }
    let folds = crate::eval::folds(weights.len(), opts.folds.max(2));
    // sufficient statistics of each held-out demonstration under its fold's prior: GᵀG, Gᵀr,
    // rᵀr, n, and the fold's eigenvalues (the columns' squared norms)
    struct Held {
        gtg: DMatrix<f64>,
        gtr: DVector<f64>,
        rr: f64,
        n: usize,
        lambdas: Vec<f64>,
    }
    let mut held = vec![];
    for f in &folds {
        let train: Vec<DVector<f64>> = weights.iter().enumerate().filter(|(i, _)| !f.contains(i)).map(|(_, w)| w.clone()).collect();
        let (mean, cov) = promp::weight_statistics(&train);
        let prior = LowRankGaussian::from_covariance(mean, &cov, basis.len(), 1e-12).map_err(PrimitiveError::Numeric)?;
        let lambdas: Vec<f64> = (0..prior.rank()).map(|c| prior.factor.column(c).norm_squared()).collect();
        for &i in f {
            let promp::ObservedStatistics { gtg, gtr, rr, n } = prior.observed_statistics(basis, &observed[i]);
            held.push(Held { gtg, gtr, rr, n, lambdas: lambdas.clone() });
        }
    }
    let total_n: usize = held.iter().map(|h| h.n).sum();
    let score = |rho: f64, noise: f64| -> f64 {
        let mut total = 0.0;
        for h in &held {
            let r = h.lambdas.len();
            let mean_l = if r == 0 { 0.0 } else { h.lambdas.iter().sum::<f64>() / r as f64 };
            let s: Vec<f64> =
                h.lambdas.iter().map(|l| if *l > 0.0 { (((1.0 - rho) * l + rho * mean_l) / l).sqrt() } else { 1.0 }).collect();
            let mut lambda = DMatrix::from_fn(r, r, |a, b| s[a] * h.gtg[(a, b)] * s[b] / noise);
            for a in 0..r {
                lambda[(a, a)] += 1.0;
            }
            let b = DVector::from_fn(r, |a, _| s[a] * h.gtr[a]);
            let Some(ch) = lambda.cholesky() else { return f64::NEG_INFINITY };
            let lb = ch.solve(&b);
            let logdet: f64 = 2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
            let quad = (h.rr - b.dot(&lb) / noise) / noise;
            total += -0.5 * (h.n as f64 * (2.0 * std::f64::consts::PI).ln() + h.n as f64 * noise.ln() + logdet + quad);
        }
        total
    };
    // σ² from the marker noise up to the held-out residuals' own variance (the prior explains nothing)
    let top = held.iter().map(|h| h.rr).sum::<f64>() / total_n.max(1) as f64;
    let (lo, hi) = (residual_noise.min(top) * 0.1, top.max(residual_noise) * 10.0);
    let noises: Vec<f64> = match opts.obs_noise {
        Some(v) => vec![v],
        None => (0..=40).map(|i| lo * (hi / lo).powf(i as f64 / 40.0)).collect(),
    };
    let rhos: Vec<f64> = match opts.shrinkage {
        Some(r) => vec![r],
        None => SHRINKAGE_GRID.to_vec(),
    };
    let mut best = (f64::NEG_INFINITY, rhos[0], noises[0], 0usize);
    for &rho in &rhos {
        for (i, &v) in noises.iter().enumerate() {
            let sc = score(rho, v);
            if sc > best.0 {
                best = (sc, rho, v, i);
            }
        }
    }
    if !best.0.is_finite() {
        return Err(PrimitiveError::Numeric("cross-validation of the observation noise failed: no held-out likelihood is finite".into()));
    }
    let (mut sc, rho, mut noise) = (best.0, best.1, best.2);
    if opts.obs_noise.is_none() {
        // golden section on log σ² between the grid neighbours of the best
        let (mut a, mut b) = (noises[best.3.saturating_sub(1)].ln(), noises[(best.3 + 1).min(noises.len() - 1)].ln());
        // each step keeps one interior point and its score, so it scores once
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
        let (mut sc_c, mut sc_d) = (score(rho, c.exp()), score(rho, d.exp()));
        for _ in 0..30 {
            if sc_c > sc_d {
                (b, d, sc_d) = (d, c, sc_c);
                c = b - g * (b - a);
                sc_c = score(rho, c.exp());
            } else {
                (a, c, sc_c) = (c, d, sc_d);
                d = a + g * (b - a);
                sc_d = score(rho, d.exp());
            }
        }
        let v = ((a + b) / 2.0).exp();
        let s2 = score(rho, v);
        if s2 > sc {
            sc = s2;
            noise = v;
        }
    }
    let method = match (opts.obs_noise, opts.shrinkage) {
        (None, None) => "cross-validated",
        _ => "partly given",
    };
    Ok(Calibrated { obs_noise: noise, shrinkage: rho, record: record(method, folds.len(), Some(sc / total_n.max(1) as f64)) })
}
