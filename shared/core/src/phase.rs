//! Phase estimation for Interaction ProMPs (Maeda et al., IJRR 2017, "Phase estimation for fast
//! action recognition and trajectory generation in human-robot collaboration").
//!
//! Eq. (5) and (7) need the phase `z` of every observed sample. A movement of unknown duration
//! `d` maps time to phase as `z = t / d`; taking `d` as the demonstrated mean compares a fast or
//! slow human's samples with the wrong part of the primitive. Here `d` is a latent variable over
//! a grid of candidates ([`PhaseCandidates`]): each candidate `k` keeps its own posterior over
//! the weights (eq. 7) and its evidence `p(y | n, d_k)` (eq. 5), both updated in O(1) per new
//! sample ([`PhaseTracker::update`]; the candidates are held in a [`LatentBank`] and updated
//! together, four to a vector instruction), so
//!
//! - recognition (eq. 4–6) marginalises the duration: `p(y | n) = Σ_k p(d_k) p(y | n, d_k)`;
//! - the duration's posterior `p(d_k | y, n) ∝ p(d_k) p(y | n, d_k)` gives the estimated
//!   duration, its spread, and the phase of the latest sample;
//! - conditioning (eq. 7) uses the posterior at the **most probable duration**, found between
//!   the candidates ([`PhaseTracker::posterior`], [`PhaseTracker::peak`]): the vertex of the
//!   parabola through the log-posterior of the best candidate and its two neighbours (in `ln d`,
//!   where the grid is even), and the weights' posterior interpolated between the two candidates
//!   that bracket it. Its covariance is the candidates' mixture's spread about that mean, so the
//!   uncertainty of the phase still shows in the robot's trajectory.
//!
//!   Why not the mixture ([`PhaseTracker::mixture`], the posterior mean with the duration
//!   integrated out)? Once the movement is mostly seen the posterior over the duration is
//!   narrower than the grid's 6 % spacing, and any estimate that only has the grid's points
//!   (the mixture then equals the arg-max candidate) keeps up to 3 % of duration error. On a
//!   calibrated model that error, not the data, sets the error of the conditioned end posture.
//!   `aip eval` on the shipped demonstrations (5-fold; the grasp frame's distance from where it
//!   should meet the hand, median ratio to the prior's): the mixture gives 0.26 / 0.19 / 0.24
//!   at 60 / 80 / 100 % observed, *growing* as the movement ends, the peak 0.16 / 0.13 / 0.13,
//!   with the duration's error 1.4 % against 0.3 %. Early on the two agree (0.89 against 0.86
//!   at 30 %, 0.35 against 0.32 at 50 %). Both move smoothly from one sample to the next; the
//!   arg-max candidate alone jumps between neighbours.
//!
//! The movement's start is known only as well as the reach detector dates it (some tens of
//! milliseconds early or late: `aip eval --recognition-only` measures the cell's). Dated early,
//! every sample is compared with a later part of the primitive than it belongs to, which
//! eq. (7) at the model's own small `σ²` trusts. So the onset can be latent as well
//! ([`PhaseCandidates::with_onsets`]): every candidate duration at every candidate onset, the
//! samples before a candidate's onset at its phase 0 (the hand at rest), recognition
//! marginalising both, and eq. (7) with the onset integrated out ([`PhaseTracker::posterior`]).
//!
//! A sample later than a candidate's duration is at that candidate's phase 1: the human holds
//! the end of the movement. When the hand comes to rest, the candidates that end there explain
//! the resting samples best, and the estimated phase of the latest sample reaches 1 by itself.

use nalgebra::{DMatrix, DVector};

use crate::bank::{BankScratch, LatentBank};
use crate::ipromp::{Duration, HumanObservation, InteractionPrimitive, PrimitiveError};
use crate::promp::LatentPosterior;
use crate::stats::{log_sum_exp, posterior_from_log};

/// Slowest and fastest human, relative to the demonstrated mean speed, that the default
/// candidates cover: durations from `mean / 1.4` to `mean / 0.7`.
pub const SPEED_RANGE: (f64, f64) = (0.7, 1.4);

/// Candidates per interaction by default: a geometric grid whose neighbours differ by about 6 %
/// in duration over the default range (so the phase of any sample is within 3 % of a
/// candidate's).
pub const DEFAULT_CANDIDATES: usize = 15;

/// Candidate onsets, `(centre, half-width, count)` in seconds after the reach detector's dated
/// start ([`PhaseCandidates::with_onsets`]), that cover the cell's detector's dating error: 0, 20
/// and 40 ms. The detector dates a simulated reach 16 ms early (median; 5-95 %: -8 to 46 ms;
/// `aip eval --recognition-only` measures it). The primitives service takes them with
/// `--onset-candidates 3 --onset-centre 0.02 --onset-window 0.02`; its default is the dated
/// start alone (docs/executive.md says why).
pub const DETECTOR_ONSETS: (f64, f64, usize) = (0.02, 0.02, 3);

/// The candidate durations of a movement and their prior, and the candidate onsets.
///
/// The tracker's candidates are every pair of an onset and a duration: candidate
/// `c = o · durations.len() + k` starts at `onsets[o]` and lasts `durations[k]`, so a sample
/// `t` seconds after the dated start is at phase `(t - onsets[o]) / durations[k]`. With the
/// onset known (`onsets == [0.0]`, what every constructor gives) the candidates are the
/// durations alone.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseCandidates {
    /// Durations (s), increasing.
    pub durations: Vec<f64>,
    /// `log p(d_k)`, normalised.
    pub log_prior: Vec<f64>,
    /// Where the movement may really have started, in seconds after the time origin of the
    /// samples (the dated onset): increasing, uniform prior. A detector that dates a reach's
    /// start from the first samples that leave rest is off by some tens of milliseconds
    /// (`aip-primitives`' `ReachDetector`); the onset is then a latent variable as the duration
    /// is, as in Bayesian Interaction Primitives' filter over the phase (Campbell and Ben Amor,
    /// CoRL 2017), here on a grid.
    pub onsets: Vec<f64>,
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
        Ok(PhaseCandidates { log_prior: vec![-(n as f64).ln(); n], durations, onsets: vec![0.0] })
    }

    /// One known duration (what `--duration` gives): no phase estimation.
    pub fn known(duration: f64) -> Result<Self, PrimitiveError> {
        Self::geometric(duration, duration, 1)
    }

    /// The same durations with `n` candidate onsets spaced evenly over `center ± half_width`
    /// seconds (one at `center` when `n == 1` or `half_width == 0`), uniform prior.
    pub fn with_onsets(self, center: f64, half_width: f64, n: usize) -> Result<Self, PrimitiveError> {
        if !(center.is_finite() && half_width.is_finite() && half_width >= 0.0) {
            return Err(PrimitiveError::Numeric(format!(
                "candidate onsets {center} ± {half_width} s: the centre must be finite and the half-width finite and >= 0"
            )));
        }
        if n == 0 {
            return Err(PrimitiveError::Numeric("at least one candidate onset is needed".into()));
        }
        let onsets = if n == 1 || half_width == 0.0 {
            vec![center]
        } else {
            (0..n).map(|i| center - half_width + 2.0 * half_width * i as f64 / (n - 1) as f64).collect()
        };
        Ok(PhaseCandidates { onsets, ..self })
    }

    /// Number of candidates: onsets times durations.
    pub fn len(&self) -> usize {
        self.durations.len() * self.onsets.len()
    }

    /// Candidate `c`'s duration (s).
    pub fn duration_of(&self, c: usize) -> f64 {
        self.durations[c % self.durations.len()]
    }

    /// Candidate `c`'s onset (s after the samples' time origin).
    pub fn onset_of(&self, c: usize) -> f64 {
        self.onsets[c / self.durations.len()]
    }

    /// Phase of a sample `t` seconds after the samples' time origin under candidate `c`.
    pub fn phase(&self, c: usize, t: f64) -> f64 {
        phase_of(t - self.onset_of(c), self.duration_of(c))
    }

    /// `log p(c)` of every candidate: the duration's prior, the onset's uniform.
    fn joint_log_prior(&self) -> Vec<f64> {
        let lo = -(self.onsets.len() as f64).ln();
        (0..self.len()).map(|c| self.log_prior[c % self.durations.len()] + lo).collect()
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
    /// Posterior mean of the movement's onset, in seconds after the samples' time origin
    /// (0 when the onset is known: [`PhaseCandidates::onsets`]).
    pub onset: f64,
    /// Its posterior standard deviation (s).
    pub onset_std: f64,
    /// The most probable duration between the candidates (s): [`PhaseTracker::peak`], where
    /// eq. (7) is conditioned ([`PhaseTracker::posterior`]).
    pub peak_duration: f64,
}

/// Where `p(d | y)` peaks between the candidate durations ([`PhaseTracker::peak`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// The duration (s).
    pub duration: f64,
    /// The candidate at or below it.
    pub lo: usize,
    /// The candidate at or above it (`lo` itself at either end of the grid).
    pub hi: usize,
    /// How far from `lo` to `hi` it lies, in `ln d`, in `[0, 1]`.
    pub frac: f64,
}

/// Eq. (5) and (7) for one primitive over every candidate duration, sample by sample.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseTracker {
    candidates: PhaseCandidates,
    /// `log p(c)` of every candidate (onset and duration).
    log_prior: Vec<f64>,
    /// Every candidate's posterior, updated together ([`LatentBank`]).
    posts: LatentBank,
    scratch: BankScratch,
    /// Each candidate's phase of the latest sample (the bank's input; kept to reuse its buffer).
    phases: Vec<f64>,
    dofs: Vec<usize>,
    /// Time of the latest sample (s from the movement's start).
    last_t: Option<f64>,
}

impl PhaseTracker {
    /// Nothing observed yet: every candidate at the prior.
    pub fn new(p: &InteractionPrimitive, candidates: PhaseCandidates) -> Self {
        let posts = LatentBank::prior(p.prior.rank(), candidates.len());
        PhaseTracker {
            posts,
            scratch: BankScratch::default(),
            phases: vec![],
            dofs: p.human_indices(),
            log_prior: candidates.joint_log_prior(),
            candidates,
            last_t: None,
        }
    }

    /// The candidates.
    pub fn candidates(&self) -> &PhaseCandidates {
        &self.candidates
    }

    /// Number of samples folded in.
    pub fn samples(&self) -> usize {
        self.posts.observed() / self.dofs.len().max(1)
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
        self.phases.clear();
        self.phases.extend((0..self.candidates.len()).map(|c| self.candidates.phase(c, t)));
        self.posts.update(&p.prior, &p.basis, &self.dofs, &self.phases, values, noise_var, &mut self.scratch);
        self.last_t = Some(t);
        Ok(())
    }

    /// Batch form of the same: every candidate conditioned on the whole observation at once
    /// (eq. 5 and 7 in closed form, four candidates to a vector instruction:
    /// [`LatentBank::condition`]). Equal to folding the samples in one by one.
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
        let phases: Vec<f64> =
            (0..candidates.len()).flat_map(|c| obs.t.iter().map(move |t| (c, *t))).map(|(c, t)| candidates.phase(c, t)).collect();
        let posts = LatentBank::condition(&p.prior, &p.basis, &dofs, &phases, &obs.values, noise_var).map_err(|k| {
            PrimitiveError::Numeric(format!(
                "{}: the innovation covariance is not positive definite (candidate duration {} s, onset {} s)",
                p.name,
                candidates.duration_of(k),
                candidates.onset_of(k)
            ))
        })?;
        Ok(PhaseTracker {
            posts,
            scratch: BankScratch::default(),
            phases: vec![],
            dofs,
            log_prior: candidates.joint_log_prior(),
            candidates,
            last_t: obs.t.last().copied(),
        })
    }

    /// `log p(y | d_k)` of every candidate (eq. 5), in the order of [`PhaseCandidates`].
    pub fn log_likelihoods(&self) -> Vec<f64> {
        self.posts.log_likelihoods().to_vec()
    }

    /// Eq. (5) with the duration (and the onset) marginalised: `log Σ_k p(d_k) p(y | d_k)`.
    pub fn log_likelihood(&self) -> f64 {
        let joint: Vec<f64> = self.posts.log_likelihoods().iter().zip(&self.log_prior).map(|(p, l)| p + l).collect();
        log_sum_exp(&joint)
    }

    /// `p(d_k | y)`, the posterior over the candidates.
    pub fn weights(&self) -> Vec<f64> {
        posterior_from_log(&self.log_likelihoods(), &self.log_prior)
    }

    /// The duration's posterior mean and spread, and the phase of the latest sample.
    pub fn estimate(&self) -> PhaseEstimate {
        let w = self.weights();
        let c = &self.candidates;
        let moments = |f: &dyn Fn(usize) -> f64| {
            let mean: f64 = w.iter().enumerate().map(|(k, w)| w * f(k)).sum();
            let var: f64 = w.iter().enumerate().map(|(k, w)| w * (f(k) - mean).powi(2)).sum();
            (mean, var.max(0.0).sqrt())
        };
        let (duration, duration_std) = moments(&|k| c.duration_of(k));
        let (onset, onset_std) = moments(&|k| c.onset_of(k));
        let t = self.last_t.unwrap_or(0.0);
        let phase: f64 = w.iter().enumerate().map(|(k, w)| w * c.phase(k, t)).sum();
        let best = (0..w.len()).fold(0, |b, i| if w[i] > w[b] { i } else { b });
        PhaseEstimate {
            duration,
            duration_std,
            phase: phase.clamp(0.0, 1.0),
            map_duration: c.duration_of(best),
            onset,
            onset_std,
            peak_duration: self.peak().duration,
        }
    }

    /// The posterior of candidate `k` (eq. 7 at that duration).
    pub fn candidate(&self, k: usize) -> LatentPosterior {
        self.posts.posterior(k)
    }

    /// Eq. (7) with the phase integrated out: the mixture `Σ_k p(d_k | y) N(m_k, P_k)` over the
    /// latent weights, moment-matched (mean `Σ w_k m_k`, covariance
    /// `Σ w_k (P_k + (m_k - m)(m_k - m)ᵀ)`). All candidates share the prior's factor, so this is
    /// also the moment match in weight space. Its `log_likelihood` is the marginal one.
    pub fn mixture(&self) -> LatentPosterior {
        let w = self.weights();
        let mut mean = DVector::zeros(self.posts.rank());
        for (k, wk) in w.iter().enumerate() {
            mean.axpy(*wk, &self.posts.mean(k), 1.0);
        }
        self.about(&w, mean)
    }

    /// The most probable duration, between the candidates: the vertex of the parabola through
    /// `ln p(d_k | y)` at the best candidate and its two neighbours, as a function of `ln d`
    /// (sub-grid peak interpolation; on the geometric grid of [`PhaseCandidates::geometric`]
    /// the points are evenly spaced there). The best candidate itself at either end of the grid,
    /// with fewer than 3 candidates, or where a neighbour's evidence is not finite. With
    /// candidate onsets, along the durations at the best candidate's onset.
    pub fn peak(&self) -> Peak {
        let lp = self.log_joint();
        self.peak_in_row(&lp, best_of(&lp) / self.candidates.durations.len())
    }

    /// `log p(c) p(y | c)` of every candidate.
    fn log_joint(&self) -> Vec<f64> {
        self.posts.log_likelihoods().iter().zip(&self.log_prior).map(|(p, l)| p + l).collect()
    }

    /// [`PhaseTracker::peak`] along the durations of candidate onset `o`, given `lp`
    /// ([`PhaseTracker::log_joint`]).
    fn peak_in_row(&self, lp: &[f64], o: usize) -> Peak {
        let d = &self.candidates.durations;
        let row = o * d.len();
        let lr = &lp[row..row + d.len()];
        let k = best_of(lr);
        let best = row + k;
        let at = Peak { duration: d[k], lo: best, hi: best, frac: 0.0 };
        if k == 0 || k + 1 >= d.len() {
            return at;
        }
        let (x0, x1, x2) = (d[k - 1].ln(), d[k].ln(), d[k + 1].ln());
        let (y0, y1, y2) = (lp[row + k - 1], lp[best], lp[row + k + 1]);
        if !(y0.is_finite() && y1.is_finite() && y2.is_finite() && x0 < x1 && x1 < x2) {
            return at;
        }
        // y1 is the largest of the three, so the parabola through them opens downwards (or is
        // flat: no better point than the best candidate)
        let (a, b) = (x1 - x0, x1 - x2);
        let den = a * (y1 - y2) - b * (y1 - y0);
        if den.is_nan() || den <= 0.0 {
            return at;
        }
        let x = (x1 - 0.5 * (a * a * (y1 - y2) - b * b * (y1 - y0)) / den).clamp(x0, x2);
        if x < x1 {
            Peak { duration: x.exp(), lo: best - 1, hi: best, frac: (x - x0) / (x1 - x0) }
        } else {
            Peak { duration: x.exp(), lo: best, hi: best + 1, frac: (x - x1) / (x2 - x1) }
        }
    }

    /// Eq. (7) at the most probable duration ([`PhaseTracker::peak`]): the weights' posterior
    /// mean interpolated between the two candidates that bracket it (linearly in `ln d`), with
    /// the candidates' mixture's spread about that mean as covariance,
    /// `Σ w_k (P_k + (m_k - m)(m_k - m)ᵀ)` (at least the mixture's own). What the module's
    /// documentation says, and why, is above. Its `log_likelihood` is the marginal one.
    ///
    /// With candidate onsets the onset is integrated out: the mean is the mixture, over the
    /// onsets by their posterior mass, of each onset's mean at its own most probable duration
    /// ([`PhaseTracker::peak`] along that onset's durations). The onset is a nuisance here; the
    /// duration's peak is kept for the reason above. (On the shipped demonstrations dated as the
    /// cell's detector dates them, `aip eval --recognition-only --onset-error detector
    /// --onset-candidates 3 --onset-centre 0.025 --onset-window 0.025`, this gives 0.51 of the
    /// prior's error at 50 % observed where the best onset's peak alone gives 0.58.)
    pub fn posterior(&self) -> LatentPosterior {
        let w = self.weights();
        if self.candidates.onsets.len() > 1 {
            let lp = self.log_joint();
            let nd = self.candidates.durations.len();
            let mut mean = DVector::zeros(self.posts.rank());
            for o in 0..self.candidates.onsets.len() {
                let wo: f64 = w[o * nd..(o + 1) * nd].iter().sum();
                let pk = self.peak_in_row(&lp, o);
                mean.axpy(wo * (1.0 - pk.frac), &self.posts.mean(pk.lo), 1.0);
                mean.axpy(wo * pk.frac, &self.posts.mean(pk.hi), 1.0);
            }
            return self.about(&w, mean);
        }
        let pk = self.peak();
        let mut mean = self.posts.mean(pk.lo) * (1.0 - pk.frac);
        mean.axpy(pk.frac, &self.posts.mean(pk.hi), 1.0);
        self.about(&w, mean)
    }

    /// The candidates weighted by `w`, as one Gaussian with mean `mean`: covariance
    /// `Σ w_k (P_k + (m_k - mean)(m_k - mean)ᵀ)`.
    fn about(&self, w: &[f64], mean: DVector<f64>) -> LatentPosterior {
        let r = mean.len();
        let mut cov = DMatrix::zeros(r, r);
        for (k, wk) in w.iter().enumerate() {
            if *wk < 1e-12 {
                continue;
            }
            self.posts.add_cov_to(k, *wk, &mut cov);
            let dm = self.posts.mean(k) - &mean;
            cov.ger(*wk, &dm, &dm, 1.0);
        }
        crate::promp::symmetrize(&mut cov);
        LatentPosterior { mean, cov, log_likelihood: self.log_likelihood(), observed: self.posts.observed() }
    }
}

/// Index of the largest of `lp` (the first of equals; a finite value beats a non-finite one, a
/// NaN is never the best unless all are).
fn best_of(lp: &[f64]) -> usize {
    (0..lp.len()).fold(0, |b, i| if lp[i] > lp[b] || (lp[i].is_finite() && !lp[b].is_finite()) { i } else { b })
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
    /// are eq. (7) at the most probable duration ([`PhaseTracker::posterior`]).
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
    recognize_with_trackers(primitives, obs, prior, candidates).map(|(r, _)| r)
}

/// [`recognize`], and the trackers it was made from (one per primitive, in order): for what
/// else the candidates give, such as [`PhaseTracker::mixture`], without conditioning again.
pub fn recognize_with_trackers(
    primitives: &[InteractionPrimitive],
    obs: &HumanObservation,
    prior: Option<&[f64]>,
    candidates: impl Fn(&InteractionPrimitive) -> Result<PhaseCandidates, PrimitiveError>,
) -> Result<(PhaseRecognition, Vec<PhaseTracker>), PrimitiveError> {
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
    Ok((r, trackers))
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
            conditioned: trackers.iter().map(|t| t.posterior()).collect(),
        },
        estimates: trackers.iter().map(|t| t.estimate()).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tracker whose candidates have the given log-evidences and the means `[k]` (candidate
    /// `k`'s index), zero covariance.
    fn tracker(durations: &[f64], ll: &[f64]) -> PhaseTracker {
        tracker_with_onsets(durations, &[0.0], ll)
    }

    fn tracker_with_onsets(durations: &[f64], onsets: &[f64], ll: &[f64]) -> PhaseTracker {
        let posts: Vec<LatentPosterior> = ll
            .iter()
            .enumerate()
            .map(|(k, l)| LatentPosterior {
                mean: DVector::from_element(1, k as f64),
                cov: DMatrix::zeros(1, 1),
                log_likelihood: *l,
                observed: 3,
            })
            .collect();
        let n = durations.len();
        let candidates = PhaseCandidates { durations: durations.to_vec(), log_prior: vec![-(n as f64).ln(); n], onsets: onsets.to_vec() };
        PhaseTracker {
            log_prior: candidates.joint_log_prior(),
            candidates,
            posts: LatentBank::from_posteriors(&posts),
            scratch: BankScratch::default(),
            phases: vec![],
            dofs: vec![0],
            last_t: Some(1.0),
        }
    }

    #[test]
    fn the_peak_is_the_vertex_of_a_parabolic_log_evidence() {
        // log p(y | d) = -(ln d - ln 1.3)^2 / 0.002 on a geometric grid: the peak is 1.3 exactly,
        // between the candidates at 1.25 and 1.3225
        let d = PhaseCandidates::geometric(1.0, 1.0 * 1.05f64.powi(8), 9).unwrap().durations;
        let ll: Vec<f64> = d.iter().map(|d| -(d.ln() - 1.3f64.ln()).powi(2) / 0.002).collect();
        let t = tracker(&d, &ll);
        let pk = t.peak();
        assert!((pk.duration - 1.3).abs() < 1e-12, "{pk:?}");
        let (lo, hi) = (pk.lo, pk.hi);
        assert_eq!(hi, lo + 1);
        assert!(d[lo] <= 1.3 && 1.3 <= d[hi]);
        let frac = (1.3f64.ln() - d[lo].ln()) / (d[hi].ln() - d[lo].ln());
        assert!((pk.frac - frac).abs() < 1e-12);
        // the posterior's mean is interpolated between the bracketing candidates
        let post = t.posterior();
        assert!((post.mean[0] - (lo as f64 + frac)).abs() < 1e-12, "{}", post.mean[0]);
        // its covariance is the spread of the weighted candidates about that mean
        let w = t.weights();
        let spread: f64 = w.iter().enumerate().map(|(k, w)| w * (k as f64 - post.mean[0]).powi(2)).sum();
        assert!((post.cov[(0, 0)] - spread).abs() < 1e-12);
        assert!(post.cov[(0, 0)] >= t.mixture().cov[(0, 0)] - 1e-15, "at least the mixture's own spread");
        assert_eq!(t.estimate().peak_duration, pk.duration);
        // a non-uniform grid: the vertex of the parabola through unevenly spaced points
        let d2 = [1.0, 1.1, 1.4, 1.5];
        let ll2: Vec<f64> = d2.iter().map(|d: &f64| -(d.ln() - 1.2f64.ln()).powi(2)).collect();
        assert!((tracker(&d2, &ll2).peak().duration - 1.2).abs() < 1e-12);
    }

    #[test]
    fn with_candidate_onsets_the_onset_is_integrated_out_and_each_onset_peaks_on_its_own() {
        // two onsets over five durations: onset 0 peaks at 1.2 (log-evidence up to 0), onset 1
        // at 1.35 (up to -1): the peak is onset 0's; the posterior mean mixes each onset's own
        // peak by the onset's mass
        let d = [1.0, 1.1, 1.21, 1.331, 1.4641];
        let row = |c: f64, top: f64| d.iter().map(move |x: &f64| top - (x.ln() - c.ln()).powi(2) / 0.01).collect::<Vec<f64>>();
        let ll: Vec<f64> = row(1.2, 0.0).into_iter().chain(row(1.35, -1.0)).collect();
        let t = tracker_with_onsets(&d, &[0.0, 0.05], &ll);
        let pk = t.peak();
        assert!((pk.duration - 1.2).abs() < 1e-12 && pk.hi < 5, "{pk:?}");
        let lp = t.log_joint();
        let p1 = t.peak_in_row(&lp, 1);
        assert!((p1.duration - 1.35).abs() < 1e-12 && p1.lo >= 5, "{p1:?}");
        let w = t.weights();
        let (w0, w1): (f64, f64) = (w[..5].iter().sum(), w[5..].iter().sum());
        let want = w0 * (pk.lo as f64 + pk.frac * (pk.hi - pk.lo) as f64) + w1 * (p1.lo as f64 + p1.frac * (p1.hi - p1.lo) as f64);
        assert!((t.posterior().mean[0] - want).abs() < 1e-12, "{} vs {want}", t.posterior().mean[0]);
        // the onset's estimate is its posterior mean
        let e = t.estimate();
        assert!((e.onset - w1 * 0.05).abs() < 1e-12 && (e.onset_std - (w0 * w1).sqrt() * 0.05).abs() < 1e-12, "{e:?}");
        assert_eq!(e.peak_duration, pk.duration);
    }

    #[test]
    fn at_the_grid_s_ends_or_without_finite_neighbours_the_peak_is_the_best_candidate() {
        let d = [1.0, 1.1, 1.21, 1.331];
        // best at either end
        let t = tracker(&d, &[0.0, -1.0, -2.0, -3.0]);
        assert_eq!(t.peak(), Peak { duration: 1.0, lo: 0, hi: 0, frac: 0.0 });
        assert_eq!(t.posterior().mean, t.candidate(0).mean);
        assert_eq!(tracker(&d, &[-3.0, -2.0, -1.0, 0.0]).peak().duration, 1.331);
        // a flat evidence: nothing better than the first of the best
        assert_eq!(tracker(&d, &[-1.0; 4]).peak(), Peak { duration: 1.0, lo: 0, hi: 0, frac: 0.0 });
        // an impossible neighbour
        assert_eq!(tracker(&d, &[f64::NEG_INFINITY, 0.0, -1.0, -2.0]).peak().duration, 1.1);
        // a NaN evidence is never the best; symmetric neighbours leave the best where it is
        assert!((tracker(&d, &[f64::NAN, -1.0, 0.0, -1.0]).peak().duration - 1.21).abs() < 1e-9);
        // one or two candidates
        assert_eq!(tracker(&[2.0], &[0.0]).peak().duration, 2.0);
        assert_eq!(tracker(&[1.0, 2.0], &[-1.0, 0.0]).peak().duration, 2.0);
    }
}
