//! Phase estimation for Interaction ProMPs (Maeda et al., IJRR 2017, "Phase estimation for fast
//! action recognition and trajectory generation in human-robot collaboration").
//!
//! Eq. (5) and (7) need the phase `z` of every observed sample. A movement of unknown duration
//! `d` maps time to phase as `z = t / d`; taking `d` as the demonstrated mean compares a fast or
//! slow human's samples with the wrong part of the primitive. Here `d` is a latent variable over
//! a grid of candidates ([`PhaseCandidates`]): each candidate `k` keeps its own posterior over
//! the weights (eq. 7) and its evidence `p(y | n, d_k)` (eq. 5), both updated in O(1) per new
//! sample ([`PhaseTracker::update`]), so
//!
//! - recognition (eq. 4–6) marginalises the duration: `p(y | n) = Σ_k p(d_k) p(y | n, d_k)`;
//! - the duration's posterior `p(d_k | y, n) ∝ p(d_k) p(y | n, d_k)` gives the estimated
//!   duration, its spread, and the phase of the latest sample;
//! - conditioning (eq. 7) uses the **mixture** over candidates, moment-matched to one Gaussian
//!   ([`PhaseTracker::mixture`]): its mean is the posterior mean of the weights with the phase
//!   integrated out (the least-squares estimate of where the robot should go), and its
//!   covariance adds the spread between candidates, so the uncertainty of the phase shows in the
//!   robot's trajectory. While the duration is uncertain the arg-max candidate can jump between
//!   neighbours from one sample to the next; the mixture moves smoothly, and once the posterior
//!   concentrates it equals the arg-max candidate's.
//!
//! A sample later than a candidate's duration is at that candidate's phase 1: the human holds
//! the end of the movement. When the hand comes to rest, the candidates that end there explain
//! the resting samples best, and the estimated phase of the latest sample reaches 1 by itself.

use nalgebra::{DMatrix, DVector};

use crate::ipromp::{Duration, HumanObservation, InteractionPrimitive, PrimitiveError};
use crate::promp::{LatentPosterior, Observation, UpdateScratch};
use crate::stats::{log_sum_exp, posterior_from_log};

/// Slowest and fastest human, relative to the demonstrated mean speed, that the default
/// candidates cover: durations from `mean / 1.4` to `mean / 0.7`.
pub const SPEED_RANGE: (f64, f64) = (0.7, 1.4);

/// Candidates per interaction by default: a geometric grid whose neighbours differ by about 6 %
/// in duration over the default range (so the phase of any sample is within 3 % of a
/// candidate's).
pub const DEFAULT_CANDIDATES: usize = 15;

/// The candidate durations of a movement and their prior.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseCandidates {
    /// Durations (s), increasing.
    pub durations: Vec<f64>,
    /// `log p(d_k)`, normalised.
    pub log_prior: Vec<f64>,
}

impl PhaseCandidates {
    /// `n` durations spaced geometrically (evenly in speed ratio) from
    /// `min(demonstrated shortest, mean / 1.4)` to `max(demonstrated longest, mean / 0.7)`
    /// (see [`SPEED_RANGE`]), with a uniform prior: a new human's speed is not assumed to
    /// follow the teachers'.
    pub fn covering(d: &Duration, n: usize) -> Result<Self, PrimitiveError> {
        let lo = d.min.min(d.mean / SPEED_RANGE.1);
        let hi = d.max.max(d.mean / SPEED_RANGE.0);
        Self::geometric(lo, hi, n)
    }

    /// `n` durations spaced geometrically from `lo` to `hi` seconds, uniform prior.
    pub fn geometric(lo: f64, hi: f64, n: usize) -> Result<Self, PrimitiveError> {
        if !(lo > 0.0 && lo.is_finite() && hi >= lo && hi.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("candidate durations {lo}..{hi} s must be positive, finite and increasing")));
        }
        if n == 0 {
            return Err(PrimitiveError::Numeric("at least one candidate duration is needed".into()));
        }
        let durations: Vec<f64> =
            if n == 1 { vec![(lo * hi).sqrt()] } else { (0..n).map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64)).collect() };
        Ok(PhaseCandidates { log_prior: vec![-(n as f64).ln(); n], durations })
    }

    /// One known duration (what `--duration` gives): no phase estimation.
    pub fn known(duration: f64) -> Result<Self, PrimitiveError> {
        Self::geometric(duration, duration, 1)
    }

    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.durations.len()
    }

    /// True when there are none (never, for a value made by the constructors).
    pub fn is_empty(&self) -> bool {
        self.durations.is_empty()
    }
}

/// Phase of a sample `t` seconds into a movement of `duration` seconds, held at 1 after its end
/// (and at 0 before its start).
pub fn phase_of(t: f64, duration: f64) -> f64 {
    (t / duration).clamp(0.0, 1.0)
}

/// The duration and phase estimated from what was observed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PhaseEstimate {
    /// Posterior mean of the duration (s).
    pub duration: f64,
    /// Posterior standard deviation of the duration (s).
    pub duration_std: f64,
    /// Posterior mean of the phase of the latest sample, in `[0, 1]`.
    pub phase: f64,
    /// The most probable candidate duration (s).
    pub map_duration: f64,
}

/// Eq. (5) and (7) for one primitive over every candidate duration, sample by sample.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseTracker {
    candidates: PhaseCandidates,
    posts: Vec<LatentPosterior>,
    scratch: UpdateScratch,
    dofs: Vec<usize>,
    /// Time of the latest sample (s from the movement's start).
    last_t: Option<f64>,
}

impl PhaseTracker {
    /// Nothing observed yet: every candidate at the prior.
    pub fn new(p: &InteractionPrimitive, candidates: PhaseCandidates) -> Self {
        let posts = vec![p.prior.prior_latent(); candidates.len()];
        PhaseTracker { posts, scratch: UpdateScratch::new(&p.prior), dofs: p.human_indices(), candidates, last_t: None }
    }

    /// The candidates.
    pub fn candidates(&self) -> &PhaseCandidates {
        &self.candidates
    }

    /// Number of samples folded in.
    pub fn samples(&self) -> usize {
        self.posts.first().map_or(0, |p| p.observed / self.dofs.len().max(1))
    }

    /// Folds one sample of the human DoFs (`values`, in the primitive's order), `t` seconds
    /// after the movement started, into every candidate (incremental eq. 7, with its eq. 5
    /// term), with observation variance `noise_var`. Samples must come in time order.
    pub fn update(&mut self, p: &InteractionPrimitive, t: f64, values: &[f64], noise_var: f64) -> Result<(), PrimitiveError> {
        if values.len() != self.dofs.len() {
            return Err(PrimitiveError::Numeric(format!(
                "a sample has {} values, the primitive observes {}",
                values.len(),
                self.dofs.len()
            )));
        }
        if !t.is_finite() || values.iter().any(|v| !v.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("sample at t = {t} has a non-finite time or value: {values:?}")));
        }
        if self.last_t.is_some_and(|l| t < l) {
            return Err(PrimitiveError::Numeric(format!(
                "sample at t = {t} s is older than the previous one ({} s)",
                self.last_t.unwrap_or(0.0)
            )));
        }
        if !(noise_var > 0.0 && noise_var.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("observation noise {noise_var} must be positive and finite")));
        }
        for (d, post) in self.candidates.durations.iter().zip(self.posts.iter_mut()) {
            p.prior.update_with(&p.basis, post, &self.dofs, phase_of(t, *d), values, noise_var, &mut self.scratch);
        }
        self.last_t = Some(t);
        Ok(())
    }

    /// Batch form of the same: every candidate conditioned on the whole observation at once
    /// (eq. 5 and 7 in closed form). Equal to folding the samples in one by one.
    pub fn batch(
        p: &InteractionPrimitive,
        candidates: PhaseCandidates,
        obs: &HumanObservation,
        noise_var: f64,
    ) -> Result<Self, PrimitiveError> {
        check_observation(p, obs)?;
        if !(noise_var > 0.0 && noise_var.is_finite()) {
            return Err(PrimitiveError::Numeric(format!("observation noise {noise_var} must be positive and finite")));
        }
        let dofs = p.human_indices();
        let posts = candidates
            .durations
            .iter()
            .map(|d| {
                let o = Observation {
                    phases: obs.t.iter().map(|t| phase_of(*t, *d)).collect(),
                    dofs: dofs.clone(),
                    values: obs.values.clone(),
                };
                p.prior
                    .condition(&p.basis, &o, noise_var)
                    .ok_or_else(|| PrimitiveError::Numeric(format!("{}: the innovation covariance is not positive definite", p.name)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(PhaseTracker { posts, scratch: UpdateScratch::new(&p.prior), dofs, candidates, last_t: obs.t.last().copied() })
    }

    /// `log p(y | d_k)` of every candidate (eq. 5).
    pub fn log_likelihoods(&self) -> Vec<f64> {
        self.posts.iter().map(|p| p.log_likelihood).collect()
    }

    /// Eq. (5) with the duration marginalised: `log Σ_k p(d_k) p(y | d_k)`.
    pub fn log_likelihood(&self) -> f64 {
        let joint: Vec<f64> = self.posts.iter().zip(&self.candidates.log_prior).map(|(p, l)| p.log_likelihood + l).collect();
        log_sum_exp(&joint)
    }

    /// `p(d_k | y)`, the posterior over the candidates.
    pub fn weights(&self) -> Vec<f64> {
        posterior_from_log(&self.log_likelihoods(), &self.candidates.log_prior)
    }

    /// The duration's posterior mean and spread, and the phase of the latest sample.
    pub fn estimate(&self) -> PhaseEstimate {
        let w = self.weights();
        let d = &self.candidates.durations;
        let mean: f64 = w.iter().zip(d).map(|(w, d)| w * d).sum();
        let var: f64 = w.iter().zip(d).map(|(w, d)| w * (d - mean).powi(2)).sum();
        let t = self.last_t.unwrap_or(0.0);
        let phase: f64 = w.iter().zip(d).map(|(w, d)| w * phase_of(t, *d)).sum();
        let best = (0..w.len()).fold(0, |b, i| if w[i] > w[b] { i } else { b });
        PhaseEstimate { duration: mean, duration_std: var.max(0.0).sqrt(), phase: phase.clamp(0.0, 1.0), map_duration: d[best] }
    }

    /// The posterior of candidate `k` (eq. 7 at that duration).
    pub fn candidate(&self, k: usize) -> &LatentPosterior {
        &self.posts[k]
    }

    /// Eq. (7) with the phase integrated out: the mixture `Σ_k p(d_k | y) N(m_k, P_k)` over the
    /// latent weights, moment-matched (mean `Σ w_k m_k`, covariance
    /// `Σ w_k (P_k + (m_k - m)(m_k - m)ᵀ)`). All candidates share the prior's factor, so this is
    /// also the moment match in weight space. Its `log_likelihood` is the marginal one.
    pub fn mixture(&self) -> LatentPosterior {
        let w = self.weights();
        let r = self.posts[0].mean.len();
        let mut mean = DVector::zeros(r);
        for (wk, p) in w.iter().zip(&self.posts) {
            mean.axpy(*wk, &p.mean, 1.0);
        }
        let mut cov = DMatrix::zeros(r, r);
        for (wk, p) in w.iter().zip(&self.posts) {
            if *wk < 1e-12 {
                continue;
            }
            cov += &p.cov * *wk;
            let dm = &p.mean - &mean;
            cov.ger(*wk, &dm, &dm, 1.0);
        }
        crate::promp::symmetrize(&mut cov);
        LatentPosterior { mean, cov, log_likelihood: self.log_likelihood(), observed: self.posts[0].observed }
    }
}

/// Checks that an observation can be used: as many columns as human DoFs, at least one sample,
/// finite, non-negative and non-decreasing times, finite values.
pub fn check_observation(p: &InteractionPrimitive, obs: &HumanObservation) -> Result<(), PrimitiveError> {
    let bad = |m: String| Err(PrimitiveError::Numeric(m));
    if obs.t.is_empty() {
        return bad("the observation has no samples".into());
    }
    if obs.values.nrows() != obs.t.len() || obs.values.ncols() != p.human_dofs.len() {
        return bad(format!(
            "the observation is {}x{} for {} times, expected one column per human DoF ({})",
            obs.values.nrows(),
            obs.values.ncols(),
            obs.t.len(),
            p.human_dofs.len()
        ));
    }
    if let Some(i) = obs.t.iter().position(|t| !(t.is_finite() && *t >= 0.0)) {
        return bad(format!("sample {i}: time {} must be finite and >= 0 (seconds since the movement started)", obs.t[i]));
    }
    if let Some(i) = obs.t.windows(2).position(|w| w[1] < w[0]) {
        return bad(format!("sample {}: time {} is before the previous sample's {}", i + 1, obs.t[i + 1], obs.t[i]));
    }
    for i in 0..obs.values.nrows() {
        for (j, name) in p.human_dofs.iter().enumerate() {
            let v = obs.values[(i, j)];
            if !v.is_finite() {
                return bad(format!("sample {i} (t = {}): {name} is {v}, not a finite number", obs.t[i]));
            }
        }
    }
    Ok(())
}

/// The result of recognition with phase estimation over a set of primitives.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseRecognition {
    /// Eq. (4)–(6) with every primitive's duration marginalised; its `conditioned` posteriors
    /// are the mixtures of [`PhaseTracker::mixture`].
    pub recognition: crate::ipromp::Recognition,
    /// Per primitive, the estimated duration and phase.
    pub estimates: Vec<PhaseEstimate>,
}

/// Eq. (4)–(6) with the phase estimated: every primitive tracks `candidates(p)` durations;
/// `prior` is `p(n)` (uniform when `None`).
pub fn recognize(
    primitives: &[InteractionPrimitive],
    obs: &HumanObservation,
    prior: Option<&[f64]>,
    candidates: impl Fn(&InteractionPrimitive) -> Result<PhaseCandidates, PrimitiveError>,
) -> Result<PhaseRecognition, PrimitiveError> {
    let log_prior = crate::ipromp::log_prior(prior, primitives.len())?;
    let mut trackers = Vec::with_capacity(primitives.len());
    for p in primitives {
        trackers.push(PhaseTracker::batch(p, candidates(p)?, obs, p.obs_noise)?);
    }
    let r = from_trackers(primitives, &trackers, &log_prior);
    if r.recognition.log_likelihood.iter().all(|l| !l.is_finite()) {
        return Err(PrimitiveError::Numeric(format!(
            "the observation has likelihood {:?} under every interaction: its values are out of any range the primitives can explain",
            r.recognition.log_likelihood
        )));
    }
    Ok(r)
}

/// Eq. (4)–(6) from trackers that have seen the same samples.
pub fn from_trackers(primitives: &[InteractionPrimitive], trackers: &[PhaseTracker], log_prior: &[f64]) -> PhaseRecognition {
    let ll: Vec<f64> = trackers.iter().map(|t| t.log_likelihood()).collect();
    let posterior = posterior_from_log(&ll, log_prior);
    let best = (0..posterior.len()).fold(0, |b, i| if posterior[i] > posterior[b] { i } else { b });
    PhaseRecognition {
        recognition: crate::ipromp::Recognition {
            names: primitives.iter().map(|p| p.name.clone()).collect(),
            log_likelihood: ll,
            posterior,
            best,
            conditioned: trackers.iter().map(|t| t.mixture()).collect(),
        },
        estimates: trackers.iter().map(|t| t.estimate()).collect(),
    }
}
