//! Recognition of the current reach, sample by sample (eq. 4–6): for every interaction and
//! every candidate duration an incremental eq. (7) update gives the sample's predictive
//! likelihood; eq. (5) is marginalised over the candidate durations (a uniform prior), and the
//! posterior over interactions is eq. (4) with a uniform prior. When to decide (eq. 6, with the
//! executive's guards) is [`should_decide`].

use aip_core::model::Model;
use aip_core::promp::LatentPosterior;
use aip_core::stats::{log_sum_exp, posterior_from_log};
use nalgebra::Vector3;

use super::ExecConfig;

/// After this many mean durations of the longest interaction the reach is over: the human
/// holds still, and later samples are not part of it.
pub const REACH_OVER: f64 = 1.5;

/// The recognition of one reach.
#[derive(Debug, Clone)]
pub struct Recognizer {
    /// The reach onset (cell s).
    pub onset: f64,
    /// The wrist samples of the reach.
    pub samples: Vec<(f64, Vector3<f64>)>,
    /// Per interaction, per candidate duration: the incremental posterior (eq. 7) with its
    /// log-likelihood (eq. 5).
    posts: Vec<Vec<LatentPosterior>>,
    /// The interaction decided (index into the model), once decided.
    pub decided: Option<usize>,
    /// The latest posterior over the interactions (eq. 4).
    pub posterior: Vec<f64>,
    /// Interactions the human refused this step.
    pub refused: Vec<usize>,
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
    /// The observed fraction of the best interaction's mean duration.
    pub fraction: f64,
}

impl Recognizer {
    /// A recognition starting at `onset`, with `candidates` durations per interaction.
    pub fn new(model: &Model, candidates: usize, onset: f64) -> Self {
        let posts = model.interactions.iter().map(|m| vec![m.prior.prior_latent(); candidates]).collect();
        Recognizer { onset, samples: vec![], posts, decided: None, posterior: vec![], refused: vec![] }
    }

    /// Takes the sample `p` at `t`. `None` when it is past the reach or a decision is made
    /// (it is kept with the reach's samples then, unless past it); otherwise the updated
    /// posterior (eq. 4) and likelihoods (eq. 5). Candidate `k` of interaction `m` maps `t` to
    /// phase `(t - onset) / (m.duration.mean * scales[k])`; the observation variance is the
    /// larger of `obs_noise` and the model's own.
    pub fn update(&mut self, model: &Model, scales: &[f64], obs_noise: f64, t: f64, p: Vector3<f64>) -> Option<Update> {
        let longest = model.interactions.iter().map(|m| m.duration.mean).fold(0.0, f64::max);
        if t - self.onset > REACH_OVER * longest {
            return None;
        }
        self.samples.push((t, p));
        if self.decided.is_some() {
            return None;
        }
        for (m, posts) in model.interactions.iter().zip(self.posts.iter_mut()) {
            for (scale, post) in scales.iter().zip(posts.iter_mut()) {
                let z = ((t - self.onset) / (m.duration.mean * scale)).clamp(0.0, 1.0);
                m.prior.update(&m.basis, post, &m.human_indices(), z, p.as_slice(), obs_noise.max(m.obs_noise));
            }
        }
        let log_likelihood: Vec<f64> = self
            .posts
            .iter()
            .map(|posts| {
                let l: Vec<f64> = posts.iter().map(|p| p.log_likelihood).collect();
                log_sum_exp(&l) - (l.len() as f64).ln()
            })
            .collect();
        let posterior = posterior_from_log(&log_likelihood, &vec![0.0; log_likelihood.len()]);
        let best = (0..posterior.len()).fold(0, |b, i| if posterior[i] > posterior[b] { i } else { b });
        self.posterior = posterior.clone();
        let fraction = (t - self.onset) / model.interactions[best].duration.mean;
        Some(Update { posterior, log_likelihood, best, fraction })
    }

    /// After a refusal: the most probable interaction not yet refused (the decided one is
    /// refused first), which becomes the decided one.
    pub fn switch(&mut self) -> Option<usize> {
        if let Some(d) = self.decided {
            self.refused.push(d);
        }
        let post = &self.posterior;
        let next = (0..self.posts.len())
            .filter(|i| !self.refused.contains(i))
            .max_by(|a, b| post.get(*a).unwrap_or(&0.0).total_cmp(post.get(*b).unwrap_or(&0.0)))?;
        self.decided = Some(next);
        Some(next)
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
        Update { posterior, log_likelihood: vec![0.0, 0.0], best, fraction }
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
        let scales = ExecConfig::default().duration_scales;
        for set in &sets {
            let want = model.interactions.iter().position(|m| m.name == set.name).unwrap();
            let d = &set.demos[0];
            let mut r = Recognizer::new(&model, scales.len(), 0.0);
            let mut last = None;
            for (i, t) in d.t.iter().enumerate() {
                let p = Vector3::new(d.values[(i, 0)], d.values[(i, 1)], d.values[(i, 2)]);
                if let Some(u) = r.update(&model, &scales, 1e-4, *t, p) {
                    last = Some(u);
                }
            }
            let u = last.unwrap();
            assert_eq!(u.best, want, "{}: posterior {:?}", set.name, u.posterior);
            assert!(u.posterior[want] > 0.99, "{}: {:?}", set.name, u.posterior);
            assert!((u.posterior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            // a sample past the reach is not part of it
            let n = r.samples.len();
            assert!(r.update(&model, &scales, 1e-4, 10.0, Vector3::zeros()).is_none());
            assert_eq!(r.samples.len(), n);
        }
    }

    #[test]
    fn a_refusal_switches_to_the_most_probable_interaction_not_refused() {
        let model = aip_cell::shipped::default_model(&CellLayout::default_cell()).unwrap();
        let mut r = Recognizer::new(&model, 1, 0.0);
        r.posterior = vec![0.7, 0.3];
        r.decided = Some(0);
        assert_eq!(r.switch(), Some(1));
        assert_eq!(r.refused, vec![0]);
        assert_eq!(r.switch(), None, "both refused");
    }
}
