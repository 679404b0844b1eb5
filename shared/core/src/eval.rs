//! Evaluation of the method's parts on held-out data: leave-one-user-out next-action accuracy
//! of eq. (1), cross-validated recognition (eq. 4-6) and coordination (eq. 7) versus the
//! observed fraction of the human's movement. Pure functions; `aip eval` runs them and plots.

use nalgebra::DMatrix;

use crate::demos::{InteractionDemos, Trajectory};
use crate::ipromp::{HumanObservation, InteractionPrimitive, TrainOptions, recognize};
use crate::lookup::{Init, LookupTable};
use crate::model::Model;

/// Eq. (1) at one step `K` (the history's length) over all held-out users.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepAccuracy {
    /// History length `K` (0-based step of the predicted action).
    pub k: usize,
    /// Users for whom the predicted label was the one they took.
    pub correct: usize,
    /// ... whose predicted label had the right interaction type (what decides a pre-trigger).
    pub type_correct: usize,
    /// Users for whom a label was predicted at all (`wait` predicts nothing at `K = 0`).
    pub predicted: usize,
    /// Users.
    pub total: usize,
}

/// Leave-one-user-out next-action accuracy of eq. (1): for every user `u`, the table without
/// row `u` predicts `S_u[K]` from the true history `S_u[..K]`, for `K = 0 .. N-1`. Also the
/// mismatches per user's assembly: predicted steps whose interaction type was wrong (each costs
/// a back-off and switch). `type_of` maps a label to its interaction type.
pub fn next_action_loo(
    table: &LookupTable,
    init: Init,
    type_of: impl Fn(&str) -> Option<String>,
) -> Result<(Vec<StepAccuracy>, Vec<usize>), String> {
    if table.rows() < 2 {
        return Err(format!("{}: leave-one-out needs at least 2 rows, it has {}", table.source(), table.rows()));
    }
    let n = table.sequence_len();
    let mut steps: Vec<StepAccuracy> = (0..n).map(|k| StepAccuracy { k, correct: 0, type_correct: 0, predicted: 0, total: 0 }).collect();
    let mut mismatches = Vec::with_capacity(table.rows());
    for u in 0..table.rows() {
        let truth = table.row(u).expect("row in range");
        let rest = table.without_row(u).map_err(|e| e.to_string())?;
        let mut m = 0;
        for (k, acc) in steps.iter_mut().enumerate() {
            acc.total += 1;
            let p = rest.predict(&truth[..k], init).map_err(|e| e.to_string())?;
            let Some(next) = p.next else { continue };
            acc.predicted += 1;
            if next == truth[k] {
                acc.correct += 1;
            }
            if type_of(&next) == type_of(&truth[k]) {
                acc.type_correct += 1;
            } else {
                m += 1;
            }
        }
        mismatches.push(m);
    }
    Ok((steps, mismatches))
}

/// Folds of `n` items for `k`-fold cross-validation: item `i` is held out in fold `i % k`.
pub fn folds(n: usize, k: usize) -> Vec<Vec<usize>> {
    let k = k.clamp(1, n.max(1));
    (0..k).map(|f| (0..n).filter(|i| i % k == f).collect()).collect()
}

/// The first `fraction` of a demonstration (by time; at least 2 samples), its human DoFs.
pub fn observed_prefix(demo: &Trajectory, human: &[String], fraction: f64) -> Result<HumanObservation, String> {
    let full = HumanObservation::from_trajectory(demo, human).map_err(|e| e.to_string())?;
    let t0 = demo.t[0];
    let end = t0 + fraction.clamp(0.0, 1.0) * demo.duration();
    let n = demo.t.iter().take_while(|t| **t <= end + 1e-9).count().max(2).min(demo.t.len());
    Ok(HumanObservation { t: full.t[..n].iter().map(|t| t - t0).collect(), values: full.values.rows(0, n).into_owned() })
}

/// One held-out demonstration observed up to one fraction.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct HeldOut {
    /// Its interaction (the truth).
    pub interaction: String,
    /// Its index among that interaction's demonstrations.
    pub demo: usize,
    /// Observed fraction of the movement.
    pub fraction: f64,
    /// Seconds observed.
    pub observed_s: f64,
    /// Eq. (6): the interaction recognised.
    pub recognised: String,
    /// Eq. (4): the posterior of the true interaction.
    pub posterior_true: f64,
    /// Eq. (7): the robot's final posture under the posterior mean (true interaction's
    /// primitive), one value per robot DoF.
    pub robot_final_posterior: Vec<f64>,
    /// The same under the prior mean (nothing observed).
    pub robot_final_prior: Vec<f64>,
    /// The same conditioned on the latest wrist sample alone, taken as the movement's end
    /// (phase 1): what the executive streams while it approaches the hand.
    pub robot_final_latest: Vec<f64>,
    /// The human DoFs at the demonstration's end (where the hand really went).
    pub human_final: Vec<f64>,
    /// With phase estimation (the duration unknown, [`crate::phase`]): the interaction
    /// recognised.
    pub recognised_phase: String,
    /// With phase estimation: the posterior of the true interaction.
    pub posterior_true_phase: f64,
    /// With phase estimation: eq. (5), `log p(y | n)` of every interaction, in the order of
    /// `names`, so that eq. (4) can be taken again under another prior `p(n)`.
    pub log_likelihood_phase: Vec<f64>,
    /// The interactions, in the order of `log_likelihood_phase`.
    pub names: Vec<String>,
    /// With phase estimation: the robot's final posture under the true interaction's posterior
    /// at the most probable duration ([`crate::phase::PhaseTracker::posterior`], what the
    /// executive conditions on).
    pub robot_final_phase: Vec<f64>,
    /// The same under the mixture over the candidate durations
    /// ([`crate::phase::PhaseTracker::mixture`], eq. 7 with the duration integrated out).
    pub robot_final_mixture: Vec<f64>,
    /// With phase estimation: the robot's final posture under the mixture of primitives
    /// ([`crate::mixture`], [`Online::components`]) at the most probable duration; the whole
    /// primitive's (`robot_final_phase`) where the fold made no components; empty when no
    /// mixture was asked for.
    pub robot_final_components: Vec<f64>,
    /// With phase estimation: the human DoFs the true interaction's posterior at the most
    /// probable duration predicts for the movement's end (phase 1; the executive's handover
    /// point, `primitives/handover_point`, is this plus the type's offset).
    pub human_final_phase: Vec<f64>,
    /// The same under the prior (nothing observed).
    pub human_final_prior: Vec<f64>,
    /// The demonstration's real duration (s).
    pub duration_true: f64,
    /// The true interaction's estimated duration (posterior mean, s) and its spread.
    pub duration_estimated: f64,
    /// Its posterior standard deviation (s).
    pub duration_std: f64,
    /// Its most probable value, between the candidates (s).
    pub duration_peak: f64,
    /// The real phase of the latest observed sample.
    pub phase_true: f64,
    /// Its estimated phase.
    pub phase_estimated: f64,
}

/// What the held-out demonstrations are observed under, as the cell's executive observes a reach:
/// its observation noise floor, its onset dated off the true start, and the candidate onsets the
/// phase estimation then considers. The default observes as the demonstrations were recorded
/// (exact onsets, the models' own noise, no candidate onsets).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Online {
    /// Floor of the observation noise variance (m²), 0 for the models' alone.
    pub noise_floor: f64,
    /// Each held-out movement's onset dated this many seconds before its true start (negative:
    /// after it): every sample's time is later by this, with the hand at rest (the first sample)
    /// for the time before; a negative error drops the samples before the dated onset. The
    /// `i`-th held-out demonstration takes `onset_errors[i % len]` (for every fraction);
    /// empty: exact onsets.
    pub onset_errors: Vec<f64>,
    /// Candidate onsets of the phase estimation, `(centre, half-width, count)` in seconds
    /// after the dated onset ([`crate::phase::PhaseCandidates::with_onsets`]); `None` for the
    /// dated onset alone.
    pub onsets: Option<(f64, f64, usize)>,
    /// Candidate durations per interaction ([`crate::phase::PhaseCandidates::covering`]); 0
    /// for [`crate::phase::DEFAULT_CANDIDATES`].
    pub durations: usize,
    /// Components of the mixture of primitives ([`crate::mixture`]) trained per interaction
    /// and fold ([`crate::mixture::train_components`]); 0 or 1: none.
    pub components: usize,
    /// Infer with the mixture as Ewerton et al. do ([`crate::mixture::condition_components`])
    /// instead of the cascade ([`crate::mixture::condition_cascade`]).
    pub direct_mixture: bool,
}

/// `obs` (times from the true start) as seen with its start dated `error` seconds early
/// ([`Online::onset_error`]), sampled at `dt`.
pub fn misdated(obs: &HumanObservation, error: f64, dt: f64) -> HumanObservation {
    if error == 0.0 || obs.t.is_empty() {
        return obs.clone();
    }
    if error < 0.0 {
        let keep: Vec<usize> = (0..obs.t.len()).filter(|&i| obs.t[i] + error >= -1e-12).collect();
        let keep = if keep.is_empty() { vec![obs.t.len() - 1] } else { keep };
        let values = DMatrix::from_fn(keep.len(), obs.values.ncols(), |i, j| obs.values[(keep[i], j)]);
        return HumanObservation { t: keep.iter().map(|&i| (obs.t[i] + error).max(0.0)).collect(), values };
    }
    let before = ((error / dt).ceil() as usize).max(1);
    let mut t: Vec<f64> = (0..before).map(|i| i as f64 * error / before as f64).collect();
    t.extend(obs.t.iter().map(|t| t + error));
    let values = DMatrix::from_fn(t.len(), obs.values.ncols(), |i, j| obs.values[(i.saturating_sub(before), j)]);
    HumanObservation { t, values }
}

/// `k`-fold cross-validated recognition and conditioning: for every fold, the primitives are
/// trained on the other folds' demonstrations (eq. 2-3), then every held-out demonstration is
/// observed up to each of `fractions` and recognised (eq. 4-6, uniform prior, the movement's
/// duration taken as the demonstrated mean, as online) and the true interaction's primitive is
/// conditioned on it (eq. 7). Demonstrations are folded per interaction. Each primitive
/// observes with the larger of its cross-validated `σ²` and `online.noise_floor` (m², 0 for the
/// model's alone), as the cell's executive does with its floor, and every observation is dated
/// as `online` says. `progress(done, total)` after each fold.
#[allow(clippy::too_many_arguments)]
pub fn cross_validate(
    sets: &[InteractionDemos],
    human: &[String],
    robot: &[String],
    opts: &TrainOptions,
    online: Online,
    k: usize,
    fractions: &[f64],
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<HeldOut>, String> {
    let per_set: Vec<Vec<Vec<usize>>> = sets.iter().map(|s| folds(s.demos.len(), k)).collect();
    let k = per_set.iter().map(|f| f.len()).min().unwrap_or(0);
    if k < 2 {
        return Err("cross-validation needs at least 2 demonstrations per interaction".into());
    }
    let mut out = vec![];
    let mut held_out = 0;
    for fold in 0..k {
        let train: Vec<InteractionDemos> = sets
            .iter()
            .zip(&per_set)
            .map(|(s, f)| InteractionDemos {
                name: s.name.clone(),
                dir: s.dir.clone(),
                demos: s.demos.iter().enumerate().filter(|(i, _)| !f[fold].contains(i)).map(|(_, d)| d.clone()).collect(),
            })
            .collect();
        let mut model = Model::train(&train, human, robot, opts)?;
        for p in &mut model.interactions {
            p.obs_noise = p.obs_noise.max(online.noise_floor);
        }
        for ((s, f), train) in sets.iter().zip(&per_set).zip(&train) {
            let prim = model.get(&s.name).ok_or_else(|| format!("no primitive {}", s.name))?;
            let mut components = if online.components > 1 {
                crate::mixture::train_components(&s.name, human, robot, &train.demos, opts, online.components)
                    .map_err(|e| format!("interaction {:?}: {e}", s.name))?
            } else {
                vec![]
            };
            for c in &mut components {
                c.primitive.obs_noise = c.primitive.obs_noise.max(online.noise_floor);
            }
            let prior_final = final_row(&prim.robot_mean(&prim.prior.prior_latent(), 2));
            let human_prior: Vec<f64> = prim.human_at(&prim.prior.prior_latent(), 1.0).0.iter().copied().collect();
            for &i in &f[fold] {
                let demo = &s.demos[i];
                let onset_error =
                    if online.onset_errors.is_empty() { 0.0 } else { online.onset_errors[held_out % online.onset_errors.len()] };
                held_out += 1;
                let full = HumanObservation::from_trajectory(demo, human).map_err(|e| e.to_string())?;
                let human_final: Vec<f64> = full.values.row(full.values.nrows() - 1).iter().copied().collect();
                for &fr in fractions {
                    let truth = observed_prefix(demo, human, fr)?;
                    let dt = demo.duration() / (demo.t.len().max(2) - 1) as f64;
                    let obs = misdated(&truth, onset_error, dt);
                    let r = recognize(&model.interactions, &obs, None, None).map_err(|e| e.to_string())?;
                    let last = obs.values.nrows() - 1;
                    let end = HumanObservation { t: vec![prim.duration.mean], values: obs.values.rows(last, 1).into_owned() };
                    let (_, at_end) = prim.condition(&end, None).map_err(|e| e.to_string())?;
                    let true_idx = model.interactions.iter().position(|p| p.name == s.name).expect("trained");
                    let (ph, trackers) = crate::phase::recognize_with_trackers(&model.interactions, &obs, None, |p| {
                        let n = if online.durations == 0 { crate::phase::DEFAULT_CANDIDATES } else { online.durations };
                        let c = crate::phase::PhaseCandidates::covering(&p.duration, n)?;
                        match online.onsets {
                            Some((centre, half, n)) => c.with_onsets(centre, half, n),
                            None => Ok(c),
                        }
                    })
                    .map_err(|e| e.to_string())?;
                    let est = ph.estimates[true_idx];
                    let mixture = trackers[true_idx].mixture();
                    // the mixture of primitives, or the whole primitive where the fold's
                    // demonstrations make no components (as a model without them conditions)
                    let robot_final_components = if online.components < 2 {
                        vec![]
                    } else {
                        let post = &ph.recognition.conditioned[true_idx];
                        let posts = if components.is_empty() {
                            None
                        } else if online.direct_mixture {
                            Some(crate::mixture::condition_components(&components, &obs, Some(est.peak_duration)))
                        } else {
                            Some(crate::mixture::condition_cascade(prim, post, est.peak_duration, &components))
                        };
                        match posts.transpose().map_err(|e| format!("interaction {:?}: {e}", s.name))? {
                            Some(posts) => crate::mixture::robot_mean(&components, &posts, 2).map(|m| final_row(&m)).unwrap_or_default(),
                            None => final_row(&prim.robot_mean(post, 2)),
                        }
                    };
                    out.push(HeldOut {
                        interaction: s.name.clone(),
                        demo: i,
                        fraction: fr,
                        observed_s: *truth.t.last().unwrap_or(&0.0),
                        recognised: r.names[r.best].clone(),
                        posterior_true: r.posterior[true_idx],
                        robot_final_posterior: final_row(&prim.robot_mean(&r.conditioned[true_idx], 2)),
                        robot_final_prior: prior_final.clone(),
                        robot_final_latest: final_row(&prim.robot_mean(&at_end, 2)),
                        human_final: human_final.clone(),
                        recognised_phase: ph.recognition.names[ph.recognition.best].clone(),
                        posterior_true_phase: ph.recognition.posterior[true_idx],
                        log_likelihood_phase: ph.recognition.log_likelihood.clone(),
                        names: ph.recognition.names.clone(),
                        robot_final_phase: final_row(&prim.robot_mean(&ph.recognition.conditioned[true_idx], 2)),
                        robot_final_mixture: final_row(&prim.robot_mean(&mixture, 2)),
                        robot_final_components,
                        human_final_phase: prim.human_at(&ph.recognition.conditioned[true_idx], 1.0).0.iter().copied().collect(),
                        human_final_prior: human_prior.clone(),
                        duration_true: demo.duration(),
                        duration_estimated: est.duration,
                        duration_std: est.duration_std,
                        duration_peak: est.peak_duration,
                        phase_true: (truth.t.last().copied().unwrap_or(0.0) / demo.duration()).clamp(0.0, 1.0),
                        phase_estimated: est.phase,
                    });
                }
            }
        }
        progress(fold + 1, k);
    }
    Ok(out)
}

fn final_row(m: &DMatrix<f64>) -> Vec<f64> {
    m.row(m.nrows() - 1).iter().copied().collect()
}

/// The primitives' prior (mean and std per phase) of one DoF, for plots: eq. (3) with `Σ_w`.
pub fn dof_band(p: &InteractionPrimitive, post: &crate::promp::LatentPosterior, dof: usize, n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let z: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1).max(1) as f64).collect();
    let mean = p.prior.mean_trajectory(&p.basis, post, &[dof], &z);
    let cov = p.prior.step_covariances(&p.basis, post, &[dof], &z);
    let std = cov.iter().map(|c| c[(0, 0)].max(0.0).sqrt()).collect();
    (z, mean.column(0).iter().copied().collect(), std)
}

/// Median of a sample (`None` when empty).
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let m = s.len() / 2;
    Some(if s.len() % 2 == 1 { s[m] } else { 0.5 * (s[m - 1] + s[m]) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_misdated_observation_is_shifted_with_the_hand_at_rest_before_or_cut_after() {
        let obs = HumanObservation { t: vec![0.0, 0.01, 0.02, 0.03], values: DMatrix::from_fn(4, 2, |i, j| (10 * i + j) as f64) };
        assert_eq!(misdated(&obs, 0.0, 0.01), obs);
        // dated 25 ms early: three samples at rest (the first's values) over the 25 ms, then the
        // movement 25 ms later
        let e = misdated(&obs, 0.025, 0.01);
        assert_eq!(e.t.len(), 7);
        for (a, b) in e.t.iter().zip([0.0, 0.025 / 3.0, 0.05 / 3.0, 0.025, 0.035, 0.045, 0.055]) {
            assert!((a - b).abs() < 1e-12, "{:?}", e.t);
        }
        assert_eq!(e.values.column(0).iter().copied().collect::<Vec<_>>(), vec![0.0, 0.0, 0.0, 0.0, 10.0, 20.0, 30.0]);
        assert_eq!(e.values.column(1).iter().copied().collect::<Vec<_>>(), vec![1.0, 1.0, 1.0, 1.0, 11.0, 21.0, 31.0]);
        // dated 15 ms late: the samples before it are not seen, the rest 15 ms earlier
        let l = misdated(&obs, -0.015, 0.01);
        assert_eq!(l.values.column(0).iter().copied().collect::<Vec<_>>(), vec![20.0, 30.0]);
        assert!((l.t[0] - 0.005).abs() < 1e-12 && (l.t[1] - 0.015).abs() < 1e-12);
        // later than the whole observation: its last sample, at 0
        let all = misdated(&obs, -0.5, 0.01);
        assert_eq!((all.t.clone(), all.values[(0, 0)]), (vec![0.0], 30.0));
    }

    fn table(text: &str) -> LookupTable {
        LookupTable::parse(text, "t", None).unwrap()
    }

    #[test]
    fn folds_partition_the_items() {
        let f = folds(7, 3);
        assert_eq!(f, vec![vec![0, 3, 6], vec![1, 4], vec![2, 5]]);
        let mut all: Vec<usize> = f.concat();
        all.sort();
        assert_eq!(all, (0..7).collect::<Vec<_>>());
        assert_eq!(folds(2, 5).len(), 2);
    }

    #[test]
    fn leave_one_out_never_sees_the_held_out_row() {
        // two identical users and one different: each identical user is predicted perfectly
        // by the other; the odd one is predicted from the others only
        let t = table("A B C\nA B C\nC B A\n");
        let ty = |l: &str| Some(if l == "B" { "b".to_string() } else { "ac".to_string() });
        let (acc, mism) = next_action_loo(&t, Init::MostFrequent, ty).unwrap();
        assert_eq!(acc.len(), 3);
        assert!(acc.iter().all(|a| a.total == 3 && a.predicted == 3));
        // K = 0: most frequent of the other rows: users 0, 1 get A (right), user 2 gets A (wrong)
        assert_eq!(acc[0].correct, 2);
        // K = 1: user 2's history [C] is nearest to A B C at distance 1 for both other rows -> B right
        assert_eq!(acc[1].correct, 3);
        // K = 2: user 2 gets C (from A B C), wrong; users 0, 1 right
        assert_eq!(acc[2].correct, 2);
        // user 2's wrong labels A (for C) and C (for A) are of the same type: no mismatch
        assert_eq!(mism, vec![0, 0, 0]);
        // with wait, nothing is predicted at K = 0
        let (acc, _) = next_action_loo(&t, Init::Wait, |_| None).unwrap();
        assert_eq!(acc[0].predicted, 0);
        assert_eq!(acc[0].correct, 0);
        assert!(next_action_loo(&table("A B\n"), Init::Wait, |_| None).is_err());
    }

    #[test]
    fn without_row_drops_exactly_that_row() {
        let t = table("A B\nB A\nA A\n");
        let r = t.without_row(1).unwrap();
        assert_eq!(r.rows(), 2);
        assert_eq!(r.row(0).unwrap(), vec!["A", "B"]);
        assert_eq!(r.row(1).unwrap(), vec!["A", "A"]);
        assert_eq!(r.alphabet(), t.alphabet());
    }

    #[test]
    fn the_median_of_even_and_odd_samples() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
    }
}
