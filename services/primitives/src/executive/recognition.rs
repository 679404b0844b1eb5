//! Recognition of the current reach, sample by sample (eq. 4–6) with the phase estimated
//! (`aip_core::phase`): for every interaction a [`PhaseTracker`] folds each wrist sample into
//! every candidate duration's posterior (incremental eq. 7) and its evidence (eq. 5);
//! recognition marginalises the duration, and the posterior over interactions is eq. (4) with
//! the prior `p(n)` the sequence forecast gives the interaction's type when the reach starts
//! ([`Recognizer::set_prior`], `ExecConfig::task_prior_floor`), uniform without one. When to
//! decide (eq. 6, with the executive's guards) is [`should_decide`]. The trackers keep taking
//! samples after the decision: the handover is planned from them.

use aip_core::model::Model;
use aip_core::phase::{PhaseCandidates, PhaseEstimate, PhaseTracker};
use aip_core::promp::LatentPosterior;
use aip_core::stats::posterior_from_log;
use nalgebra::Vector3;

use super::ExecConfig;

/// After this many mean durations of the longest interaction the reach is over: the human
/// holds still. Recognition decides by then ([`should_decide`]); later samples still inform the
/// handover, thinned to one per [`REST_PERIOD`].
pub const REACH_OVER: f64 = 1.5;

/// While the hand rests after the reach, one sample per this many seconds is folded into the
/// trackers (at their phase 1: where the hand is). Resting samples repeat the same position,
/// and a few per second say as much as a hundred.
pub const REST_PERIOD: f64 = 0.1;

/// The recognition of one reach.
#[derive(Debug, Clone)]
pub struct Recognizer {
    /// The reach onset (cell s).
    pub onset: f64,
    /// The wrist samples of the reach (until it is over).
    pub samples: Vec<(f64, Vector3<f64>)>,
    /// Per interaction: the candidates' posteriors (eq. 7) and evidences (eq. 5).
    trackers: Vec<PhaseTracker>,
    /// Cell time of the latest sample folded into the trackers.
    folded_at: Option<f64>,
    /// The interaction decided (index into the model), once decided.
    pub decided: Option<usize>,
    /// The latest posterior over the interactions (eq. 4).
    pub posterior: Vec<f64>,
    /// Eq. (4)'s `log p(n)` (uniform until [`Recognizer::set_prior`]).
    log_prior: Vec<f64>,
    /// Interactions the human refused this step (in the current round of offers).
    pub refused: Vec<usize>,
    /// Every interaction's offer on its primitive was refused: this reach's offers now go to
    /// the observed hand by inverse kinematics ([`Recognizer::place`]).
    pub placing: bool,
    /// The interactions whose part was offered at the observed hand this reach (by the
    /// fallback, or because its primitive's offer ended out of the resting hand's reach): the
    /// fallback's round does not offer them there again.
    pub placed: Vec<usize>,
}

/// What one sample told.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// Eq. (4): the posterior over the interactions.
    pub posterior: Vec<f64>,
    /// Eq. (5), marginalised over the candidate durations.
    pub log_likelihood: Vec<f64>,
    /// The most probable interaction (the first of equals).
    pub best: usize,
    /// The estimated phase of the latest sample under the best interaction.
    pub fraction: f64,
    /// Per interaction: the estimated duration and phase.
    pub estimates: Vec<PhaseEstimate>,
}

impl Recognizer {
    /// A recognition starting at `onset`, with `candidates` durations per interaction covering
    /// each one's demonstrated durations and a human 0.7-1.4x their mean speed, by the candidate
    /// onsets `(centre, half-width, count)` (s after `onset`,
    /// [`PhaseCandidates::with_onsets`]).
    pub fn new(model: &Model, candidates: usize, onsets: (f64, f64, usize), onset: f64) -> Result<Self, String> {
        let trackers = model
            .interactions
            .iter()
            .map(|m| {
                PhaseCandidates::covering(&m.duration, candidates)
                    .and_then(|c| c.with_onsets(onsets.0, onsets.1, onsets.2))
                    .map(|c| PhaseTracker::new(m, c))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())?;
        Ok(Recognizer {
            onset,
            samples: vec![],
            trackers,
            folded_at: None,
            decided: None,
            posterior: vec![],
            log_prior: vec![0.0; model.interactions.len()],
            refused: vec![],
            placing: false,
            placed: vec![],
        })
    }

    /// Takes the sample `p` at `t`: folds it into every interaction's tracker (every sample
    /// during the reach, one per [`REST_PERIOD`] after it) with observation variance the larger
    /// of `obs_noise` and the model's own. `None` when the reach is over or a decision is made;
    /// otherwise the updated posterior (eq. 4), likelihoods (eq. 5) and phase estimates.
    pub fn update(&mut self, model: &Model, obs_noise: f64, t: f64, p: Vector3<f64>) -> Option<Update> {
        let longest = model.interactions.iter().map(|m| m.duration.mean).fold(0.0, f64::max);
        let elapsed = t - self.onset;
        let over = elapsed > REACH_OVER * longest;
        if elapsed < 0.0 || self.folded_at.is_some_and(|f| t < f) {
            return None;
        }
        if !over || self.folded_at.is_none_or(|f| t - f >= REST_PERIOD) {
            for (m, tr) in model.interactions.iter().zip(self.trackers.iter_mut()) {
                if let Err(e) = tr.update(m, elapsed, p.as_slice(), obs_noise.max(m.obs_noise)) {
                    tracing::debug!(error = %e, "wrist sample not folded in");
                    return None;
                }
            }
            self.folded_at = Some(t);
        }
        if over {
            return None;
        }
        self.samples.push((t, p));
        if self.decided.is_some() {
            return None;
        }
        let log_likelihood: Vec<f64> = self.trackers.iter().map(|t| t.log_likelihood()).collect();
        let posterior = posterior_from_log(&log_likelihood, &self.log_prior);
        let best = (0..posterior.len()).fold(0, |b, i| if posterior[i] > posterior[b] { i } else { b });
        self.posterior = posterior.clone();
        let estimates: Vec<PhaseEstimate> = self.trackers.iter().map(|t| t.estimate()).collect();
        Some(Update { posterior, log_likelihood, best, fraction: estimates[best].phase, estimates })
    }

    /// Eq. (4)'s `log p(n)`, one per interaction of the model
    /// (`aip_core::stats::task_log_prior`). Ignored, and the prior left as it was, when the
    /// count differs or a value is NaN or `+∞`.
    pub fn set_prior(&mut self, log_prior: Vec<f64>) {
        if log_prior.len() == self.log_prior.len() && log_prior.iter().all(|l| !l.is_nan() && *l < f64::INFINITY) {
            self.log_prior = log_prior;
        }
    }

    /// Eq. (4)'s `log p(n)` in use.
    pub fn prior(&self) -> &[f64] {
        &self.log_prior
    }

    /// Eq. (7) for interaction `i` on every sample so far at its estimated phase (at the most
    /// probable duration, [`aip_core::phase::PhaseTracker::posterior`]); `None` before any sample.
    pub fn conditioned(&self, i: usize) -> Option<LatentPosterior> {
        let t = self.trackers.get(i)?;
        (t.samples() > 0).then(|| t.posterior())
    }

    /// Wrist samples taken under interaction `i`.
    pub fn samples(&self, i: usize) -> Option<usize> {
        self.trackers.get(i).map(|t| t.samples())
    }

    /// The phase estimate under interaction `i`.
    pub fn estimate(&self, i: usize) -> Option<PhaseEstimate> {
        self.trackers.get(i).map(|t| t.estimate())
    }

    /// After a refusal: the most probable interaction not yet refused (the decided one is
    /// refused first), which becomes the decided one.
    /// `None` when every interaction has been refused (the last stays decided: recognition
    /// does not decide again for this reach).
    pub fn switch(&mut self) -> Option<usize> {
        if let Some(d) = self.decided
            && !self.refused.contains(&d)
        {
            self.refused.push(d);
        }
        let post = &self.posterior;
        let next = (0..self.trackers.len())
            .filter(|i| !self.refused.contains(i))
            .max_by(|a, b| post.get(*a).unwrap_or(&0.0).total_cmp(post.get(*b).unwrap_or(&0.0)))?;
        self.decided = Some(next);
        Some(next)
    }

    /// Every interaction refused: [`Recognizer::switch`] has nothing left.
    pub fn exhausted(&self) -> bool {
        (0..self.trackers.len()).all(|i| self.refused.contains(&i))
    }

    /// Every interaction refused on its primitive's handover: a second round of offers, each
    /// placed at the observed hand, starts with the decided interaction (its part is in the
    /// robot's hand) and switches on as before, leaving out the interactions already offered at
    /// the hand ([`Recognizer::placed`]). `false` when that round has already been had, or every
    /// interaction was offered at the hand: nothing is left to offer for this reach.
    pub fn place(&mut self) -> bool {
        if self.placing {
            return false;
        }
        if (0..self.trackers.len()).all(|i| self.placed.contains(&i)) {
            return false;
        }
        self.placing = true;
        self.refused = self.placed.clone();
        true
    }
}

/// Eq. (6) with the executive's guards: decide when the best posterior reaches
/// `cfg.confidence` after at least `cfg.min_samples` samples and `cfg.min_fraction` of the
/// best interaction's mean duration, or at the latest (the arg-max) when `cfg.max_fraction` of
/// the longest interaction's mean duration has passed since the onset.
pub fn should_decide(cfg: &ExecConfig, samples: usize, u: &Update, elapsed: f64, longest: f64) -> bool {
    let sure = samples >= cfg.min_samples && u.fraction >= cfg.min_fraction && u.posterior[u.best] >= cfg.confidence;
    sure || elapsed >= cfg.max_fraction * longest
}

#[cfg(test)]
mod tests {
    use super::*;
    use aip_cell::CellLayout;

    fn update(best: usize, p: f64, fraction: f64) -> Update {
        let mut posterior = vec![1.0 - p, 1.0 - p];
        posterior[best] = p;
        let e = PhaseEstimate {
            duration: 1.0,
            duration_std: 0.1,
            phase: fraction,
            map_duration: 1.0,
            onset: 0.0,
            onset_std: 0.0,
            peak_duration: 1.0,
        };
        Update { posterior, log_likelihood: vec![0.0, 0.0], best, fraction, estimates: vec![e, e] }
    }

    #[test]
    fn decides_when_sure_after_enough_of_the_movement_or_at_the_latest() {
        let cfg = ExecConfig::default();
        // sure, but too early (fraction) or too few samples
        assert!(!should_decide(&cfg, 20, &update(0, 0.99, 0.1), 0.2, 1.7));
        assert!(!should_decide(&cfg, 3, &update(0, 0.99, 0.5), 0.5, 1.7));
        // sure and late enough
        assert!(should_decide(&cfg, 20, &update(1, 0.95, 0.3), 0.4, 1.7));
        // not sure: only at max_fraction of the longest mean duration
        assert!(!should_decide(&cfg, 50, &update(1, 0.6, 0.6), 0.7 * 1.7 - 0.01, 1.7));
        assert!(should_decide(&cfg, 50, &update(1, 0.6, 0.6), 0.7 * 1.7, 1.7));
    }

    #[test]
    fn a_shipped_demonstration_is_recognised_as_its_interaction() {
        let layout = CellLayout::default_cell();
        let model = aip_cell::shipped::default_model(&layout).unwrap();
        let sets = aip_cell::shipped::default_demos().unwrap();
        let cfg = ExecConfig::default();
        let candidates = cfg.phase_candidates;
        for set in &sets {
            let want = model.interactions.iter().position(|m| m.name == set.name).unwrap();
            let d = &set.demos[0];
            let mut r = Recognizer::new(&model, candidates, cfg.onsets(), 0.0).unwrap();
            let mut last = None;
            for (i, t) in d.t.iter().enumerate() {
                let p = Vector3::new(d.values[(i, 0)], d.values[(i, 1)], d.values[(i, 2)]);
                if let Some(u) = r.update(&model, 0.0, *t, p) {
                    last = Some(u);
                }
            }
            let u = last.unwrap();
            assert_eq!(u.best, want, "{}: posterior {:?}", set.name, u.posterior);
            assert!(u.posterior[want] > 0.99, "{}: {:?}", set.name, u.posterior);
            assert!((u.posterior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            // the whole movement seen: the phase is near its end and the duration near the truth
            let e = r.estimate(want).unwrap();
            assert!(u.fraction > 0.9, "{}: phase {}", set.name, u.fraction);
            assert!((e.duration - d.duration()).abs() < 0.1 * d.duration(), "{}: {} s for {} s", set.name, e.duration, d.duration());
            // a sample past the reach is not part of it
            let n = r.samples.len();
            assert!(r.update(&model, 0.0, 10.0, Vector3::zeros()).is_none());
            assert_eq!(r.samples.len(), n);
        }
    }

    #[test]
    fn a_refusal_switches_to_the_most_probable_interaction_not_refused() {
        let model = aip_cell::shipped::default_model(&CellLayout::default_cell()).unwrap();
        let mut r = Recognizer::new(&model, 1, (0.0, 0.0, 1), 0.0).unwrap();
        r.posterior = vec![0.7, 0.3];
        r.decided = Some(0);
        assert_eq!(r.switch(), Some(1));
        assert_eq!(r.refused, vec![0]);
        assert!(!r.exhausted());
        assert_eq!(r.switch(), None, "both refused");
        assert!(r.exhausted());
        assert_eq!(r.decided, Some(1), "the last refused stays decided: no new decision for this reach");
        // asked again (every wrist sample while the offer stays refused): still nothing, and the
        // refusals do not pile up
        assert_eq!(r.switch(), None);
        assert_eq!(r.refused, vec![0, 1]);
        // a second round, placed at the hand: the decided one first, then the switches again
        assert!(r.place() && r.placing && r.refused.is_empty() && !r.exhausted());
        assert_eq!(r.switch(), Some(0), "the placed part refused too: the other");
        assert_eq!(r.switch(), None);
        assert!(r.exhausted() && !r.place(), "no third round");
    }

    #[test]
    fn the_round_at_the_hand_leaves_out_what_was_already_offered_there() {
        let model = aip_cell::shipped::default_model(&CellLayout::default_cell()).unwrap();
        let fresh = || {
            let mut r = Recognizer::new(&model, 1, (0.0, 0.0, 1), 0.0).unwrap();
            r.posterior = vec![0.7, 0.3];
            r.decided = Some(0);
            r
        };
        // interaction 1's offer was placed at the hand early (out of reach) and refused there
        let mut r = fresh();
        r.placed = vec![1];
        assert_eq!(r.switch(), Some(1));
        assert_eq!(r.switch(), None);
        assert!(r.place() && r.refused == vec![1], "only 0 is left for the hand: {:?}", r.refused);
        assert_eq!(r.switch(), Some(0));
        assert_eq!(r.switch(), None);
        // both were offered at the hand already: no round at all
        let mut r = fresh();
        r.placed = vec![0, 1];
        assert_eq!((r.switch(), r.switch()), (Some(1), None));
        assert!(!r.place() && !r.placing);
    }
}
