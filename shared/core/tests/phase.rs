//! Phase estimation (Maeda et al. 2017) and the calibration of the observation noise.

mod common;

use aip_core::basis::GaussianBasis;
use aip_core::demos::Trajectory;
use aip_core::ipromp::{self, HumanObservation, InteractionPrimitive, TrainOptions};
use aip_core::phase::{self, PhaseCandidates, PhaseTracker};
use aip_core::promp::{self, LowRankGaussian, Observation};
use common::*;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn train(kind: usize, n: u64) -> InteractionPrimitive {
    let demos: Vec<_> = (0..n).map(|s| demo(kind, s, 100.0, 0.002)).collect();
    InteractionPrimitive::train(["plate", "screw"][kind], &names(&HUMAN), &names(&ROBOT), &demos, &TrainOptions::default()).unwrap()
}

/// The same movement `factor` times slower (its times stretched).
fn stretched(d: &Trajectory, factor: f64) -> Trajectory {
    Trajectory { t: d.t.iter().map(|t| t * factor).collect(), ..d.clone() }
}

fn prefix(d: &Trajectory, frac: f64) -> HumanObservation {
    let full = HumanObservation::from_trajectory(d, &names(&HUMAN)).unwrap();
    let m = ((d.t.len() as f64) * frac).ceil() as usize;
    HumanObservation { t: full.t[..m].to_vec(), values: full.values.rows(0, m).into_owned() }
}

fn end_error(p: &InteractionPrimitive, post: &aip_core::LatentPosterior, d: &Trajectory) -> f64 {
    let m = p.robot_mean(post, 2);
    let truth = final_robot(d);
    (0..7).map(|j| (m[(1, j)] - truth[j]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn candidates_cover_the_demonstrated_range_and_the_speed_range() {
    let d = ipromp::Duration { mean: 1.0, std: 0.1, min: 0.8, max: 1.3 };
    let c = PhaseCandidates::covering(&d, 15).unwrap();
    assert_eq!(c.len(), 15);
    assert!((c.durations[0] - 1.0 / 1.4).abs() < 1e-12, "the fastest: mean / 1.4");
    assert!((c.durations[14] - 1.0 / 0.7).abs() < 1e-12, "the slowest: mean / 0.7");
    let ratios: Vec<f64> = c.durations.windows(2).map(|w| w[1] / w[0]).collect();
    assert!(ratios.iter().all(|r| (r - ratios[0]).abs() < 1e-12), "geometric");
    assert!((c.log_prior.iter().map(|l| l.exp()).sum::<f64>() - 1.0).abs() < 1e-12);
    // demonstrations wider than the speed range widen the grid
    let wide = ipromp::Duration { mean: 1.0, std: 0.3, min: 0.5, max: 2.0 };
    let c = PhaseCandidates::covering(&wide, 5).unwrap();
    assert!((c.durations[0] - 0.5).abs() < 1e-12 && (c.durations[4] - 2.0).abs() < 1e-12);
    assert_eq!(PhaseCandidates::known(1.7).unwrap().durations, vec![1.7]);
    assert!(PhaseCandidates::geometric(0.0, 1.0, 3).is_err());
    assert!(PhaseCandidates::geometric(1.0, f64::INFINITY, 3).is_err());
    assert!(PhaseCandidates::geometric(1.0, 2.0, 0).is_err());
}

#[test]
fn incremental_tracking_equals_the_batch_and_one_known_duration_equals_eq7() {
    let p = train(0, 20);
    let d = stretched(&demo(0, 300, 100.0, 0.002), 1.25);
    let obs = prefix(&d, 0.6);
    let cands = PhaseCandidates::covering(&p.duration, 9).unwrap();
    let batch = PhaseTracker::batch(&p, cands.clone(), &obs, p.obs_noise).unwrap();
    let mut inc = PhaseTracker::new(&p, cands);
    for i in 0..obs.t.len() {
        let v: Vec<f64> = obs.values.row(i).iter().copied().collect();
        inc.update(&p, obs.t[i], &v, p.obs_noise).unwrap();
    }
    assert_eq!(inc.samples(), obs.t.len());
    for (a, b) in inc.log_likelihoods().iter().zip(batch.log_likelihoods()) {
        assert!((a - b).abs() < 1e-8 * b.abs().max(1.0), "{a} vs {b}");
    }
    let (mi, mb) = (inc.mixture(), batch.mixture());
    assert!((&mi.mean - &mb.mean).amax() < 1e-8);
    assert!((&mi.cov - &mb.cov).amax() < 1e-8);
    assert_eq!(inc.estimate(), inc.estimate());
    let (ei, eb) = (inc.estimate(), batch.estimate());
    assert!((ei.duration - eb.duration).abs() < 1e-9 && (ei.phase - eb.phase).abs() < 1e-9);

    // one candidate at a known duration is eq. (7) at that duration
    let known = PhaseTracker::batch(&p, PhaseCandidates::known(2.0).unwrap(), &obs, p.obs_noise).unwrap();
    let (ll, post) = p.condition(&obs, Some(2.0)).unwrap();
    assert!((known.log_likelihood() - ll).abs() < 1e-9 * ll.abs());
    // (the batch's lane-wise sums round differently from eq. (7)'s gemm: 3e-12 on means of 2)
    assert!((&known.mixture().mean - &post.mean).amax() < 1e-10 * post.mean.amax().max(1.0));
    assert_eq!(known.weights(), vec![1.0]);
}

#[test]
fn the_mixture_is_the_moment_match_of_the_candidates() {
    let p = train(1, 15);
    let obs = prefix(&demo(1, 400, 100.0, 0.002), 0.3);
    let t = PhaseTracker::batch(&p, PhaseCandidates::covering(&p.duration, 7).unwrap(), &obs, p.obs_noise).unwrap();
    let w = t.weights();
    assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let m = t.mixture();
    let r = m.mean.len();
    let mut mean = DVector::zeros(r);
    let mut second = DMatrix::zeros(r, r);
    for (k, wk) in w.iter().enumerate() {
        let c = t.candidate(k);
        mean += &c.mean * *wk;
        second += (&c.cov + &c.mean * c.mean.transpose()) * *wk;
    }
    assert!((&m.mean - &mean).amax() < 1e-10);
    assert!((&m.cov - (second - &mean * mean.transpose())).amax() < 1e-9, "E[zzᵀ] - E[z]E[z]ᵀ");
}

#[test]
fn the_duration_of_a_slow_or_fast_human_is_estimated_and_improves_eq7() {
    // held-out movements 0.75x and 1.35x the demonstrated mean duration: with the duration
    // estimated, the robot's end posture after half of the movement is closer to the truth than
    // with the demonstrated mean duration, and the estimate is within 10 % of the truth
    let p = train(0, 20);
    let cands = PhaseCandidates::covering(&p.duration, phase::DEFAULT_CANDIDATES).unwrap();
    let (mut better, mut total) = (0, 0);
    for seed in 500..510u64 {
        for factor in [0.75, 1.35] {
            let base = demo(0, seed, 100.0, 0.002);
            let d = stretched(&base, factor * p.duration.mean / base.duration());
            let obs = prefix(&d, 0.5);
            let t = PhaseTracker::batch(&p, cands.clone(), &obs, p.obs_noise).unwrap();
            let est = t.estimate();
            let truth = d.duration();
            assert!((est.duration - truth).abs() < 0.1 * truth, "seed {seed} x{factor}: {} s for {truth} s", est.duration);
            assert!((est.phase - 0.5).abs() < 0.1, "phase {}", est.phase);
            let (_, mean_dur) = p.condition(&obs, None).unwrap();
            total += 1;
            if end_error(&p, &t.mixture(), &d) < end_error(&p, &mean_dur, &d) {
                better += 1;
            }
        }
    }
    assert!(better >= total * 9 / 10, "better in {better} of {total}");
}

#[test]
fn the_most_probable_duration_between_the_candidates_sharpens_eq7_late_in_the_movement() {
    // held-out movements whose durations fall midway between two candidates (in ln d): once
    // most of the movement is seen, the peak of the evidence is closer to the true duration than
    // the best candidate, and eq. (7) at it is closer to the robot's true end posture than the
    // mixture over the candidates (which then equals the best candidate's posterior)
    let p = train(0, 20);
    let cands = PhaseCandidates::covering(&p.duration, phase::DEFAULT_CANDIDATES).unwrap();
    let (mut closer, mut better, mut total) = (0, 0, 0);
    let mut worst_peak: f64 = 0.0;
    for seed in 700..710u64 {
        for k in [4, 9] {
            let target = (cands.durations[k] * cands.durations[k + 1]).sqrt();
            let base = demo(0, seed, 100.0, 0.002);
            let d = stretched(&base, target / base.duration());
            let t = PhaseTracker::batch(&p, cands.clone(), &prefix(&d, 0.9), p.obs_noise).unwrap();
            let (est, truth) = (t.estimate(), d.duration());
            total += 1;
            worst_peak = worst_peak.max((est.peak_duration / truth - 1.0).abs());
            if (est.peak_duration - truth).abs() < (est.map_duration - truth).abs() {
                closer += 1;
            }
            if end_error(&p, &t.posterior(), &d) < end_error(&p, &t.mixture(), &d) {
                better += 1;
            }
        }
    }
    assert!(closer >= total * 9 / 10, "the peak is closer to the truth than the best candidate in {closer} of {total}");
    assert!(better >= total * 8 / 10, "eq. (7) at the peak beats the mixture in {better} of {total}");
    // the candidates are 6 % apart: the best of them is 3 % off the truth here
    assert!(worst_peak < 0.01, "the peak is {:.1} % off the true duration at worst", worst_peak * 100.0);
}

#[test]
fn a_hand_at_rest_after_the_movement_reaches_phase_one() {
    let p = train(1, 20);
    let d = demo(1, 600, 100.0, 0.002);
    let mut obs = HumanObservation::from_trajectory(&d, &names(&HUMAN)).unwrap();
    // half a second more of the hand holding still at the end
    let last = obs.values.nrows() - 1;
    let end: Vec<f64> = obs.values.row(last).iter().copied().collect();
    let t_end = *obs.t.last().unwrap();
    let extra = 50;
    let mut values = DMatrix::zeros(obs.values.nrows() + extra, 3);
    values.rows_mut(0, obs.values.nrows()).copy_from(&obs.values);
    for i in 0..extra {
        for j in 0..3 {
            values[(last + 1 + i, j)] = end[j];
        }
        obs.t.push(t_end + 0.01 * (i + 1) as f64);
    }
    obs.values = values;
    let t = PhaseTracker::batch(&p, PhaseCandidates::covering(&p.duration, 15).unwrap(), &obs, p.obs_noise).unwrap();
    let e = t.estimate();
    assert!(e.phase > 0.97, "phase {}", e.phase);
    assert!((e.duration - d.duration()).abs() < 0.12 * d.duration(), "{} vs {}", e.duration, d.duration());
}

#[test]
fn bad_observations_get_clear_errors_and_edge_cases_documented_results() {
    let p = train(0, 10);
    let c = || PhaseCandidates::covering(&p.duration, 5).unwrap();
    let one = HumanObservation { t: vec![0.0], values: DMatrix::from_row_slice(1, 3, &[0.3, -0.3, 0.05]) };
    // one sample: a result, every candidate sees it at phase 0
    let t = PhaseTracker::batch(&p, c(), &one, p.obs_noise).unwrap();
    assert!(t.log_likelihood().is_finite());
    assert_eq!(t.estimate().phase, 0.0);
    // longer than every candidate: all samples past the end are at phase 1
    let long = HumanObservation {
        t: vec![0.0, 10.0, 20.0],
        values: DMatrix::from_row_slice(3, 3, &[0.3, -0.3, 0.05, 0.5, 0.1, 0.3, 0.5, 0.1, 0.3]),
    };
    let t = PhaseTracker::batch(&p, c(), &long, p.obs_noise).unwrap();
    assert!((t.estimate().phase - 1.0).abs() < 1e-12);
    let err = |o: &HumanObservation| PhaseTracker::batch(&p, c(), o, p.obs_noise).unwrap_err().to_string();
    let empty = HumanObservation { t: vec![], values: DMatrix::zeros(0, 3) };
    assert!(err(&empty).contains("no samples"));
    let mut nan = one.clone();
    nan.values[(0, 1)] = f64::NAN;
    assert!(err(&nan).contains("hy is NaN"), "{}", err(&nan));
    let mut inf_t = long.clone();
    inf_t.t[1] = f64::INFINITY;
    assert!(err(&inf_t).contains("sample 1: time inf"));
    let mut back = long.clone();
    back.t[2] = 5.0;
    assert!(err(&back).contains("before the previous"));
    let narrow = HumanObservation { t: vec![0.0], values: DMatrix::zeros(1, 2) };
    assert!(err(&narrow).contains("one column per human DoF"));
    // incremental: the same checks, and the tracker is unchanged by a rejected sample
    let mut t = PhaseTracker::new(&p, c());
    t.update(&p, 0.1, &[0.3, -0.3, 0.05], p.obs_noise).unwrap();
    let before = t.clone();
    assert!(t.update(&p, 0.2, &[f64::INFINITY, 0.0, 0.0], p.obs_noise).is_err());
    assert!(t.update(&p, 0.05, &[0.3, -0.3, 0.05], p.obs_noise).is_err(), "older than the previous");
    assert!(t.update(&p, 0.2, &[0.3, -0.3], p.obs_noise).is_err());
    assert!(t.update(&p, 0.2, &[0.3, -0.3, 0.05], 0.0).is_err());
    assert_eq!(t, before);
}

#[test]
fn recognition_with_phase_estimation_marginalises_the_duration() {
    let model = [train(0, 20), train(1, 20)];
    let d = stretched(&demo(1, 700, 100.0, 0.002), 1.3);
    let obs = prefix(&d, 0.3);
    let r = phase::recognize(&model, &obs, None, |p| PhaseCandidates::covering(&p.duration, 15)).unwrap();
    assert_eq!(r.recognition.best, 1, "{:?}", r.recognition.posterior);
    assert!((r.recognition.posterior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert_eq!(r.estimates.len(), 2);
    // a prior is applied as in eq. (4)
    let skewed = phase::recognize(&model, &obs, Some(&[1.0, 0.0]), |p| PhaseCandidates::covering(&p.duration, 15)).unwrap();
    assert_eq!(skewed.recognition.posterior, vec![1.0, 0.0]);
    assert!(phase::recognize(&model, &obs, Some(&[f64::INFINITY, 1.0]), |p| PhaseCandidates::covering(&p.duration, 3)).is_err());
    assert!(phase::recognize(&model, &obs, Some(&[1e308, 1e308]), |p| PhaseCandidates::covering(&p.duration, 3)).is_err(), "sum overflows");
}

/// Demonstrations drawn from a known ProMP and observed with a known noise: the
/// cross-validated `σ²` recovers the true noise.
#[test]
fn cross_validation_recovers_a_known_observation_noise() {
    let k = 8;
    let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, false), false);
    let dofs = 2;
    // a true prior of rank 3 over 2 DoFs
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let f = DMatrix::from_fn(k * dofs, 3, |_, _| 0.3 * common::gauss(&mut rng));
    let mean = DVector::from_fn(k * dofs, |i, _| (i as f64 * 0.5).sin());
    let true_noise: f64 = 4e-4;
    let z: Vec<f64> = (0..80).map(|i| i as f64 / 79.0).collect();
    let mut weights = vec![];
    let mut observed = vec![];
    let mut sq = 0.0;
    let mut n = 0;
    for _ in 0..40 {
        let u = DVector::from_fn(3, |_, _| common::gauss(&mut rng));
        let w = &mean + &f * u;
        let ht = promp::observation_matrix(&basis, dofs, &[0, 1], &z);
        let clean = &ht * &w;
        let y = DVector::from_fn(clean.len(), |i, _| clean[i] + true_noise.sqrt() * common::gauss(&mut rng));
        let values = DMatrix::from_fn(z.len(), 2, |i, j| y[i * 2 + j]);
        let fit = promp::stack_weights(&basis, &z, &values, 1e-8).unwrap();
        let phi = basis.design(&z);
        for j in 0..2 {
            sq += (&phi * fit.rows(j * k, k) - values.column(j)).norm_squared();
            n += z.len();
        }
        weights.push(fit);
        observed.push(Observation { phases: z.clone(), dofs: vec![0, 1], values });
    }
    let residual = sq / n as f64;
    let cal = ipromp::calibrate(&basis, &weights, &observed, &TrainOptions::default(), residual).unwrap();
    assert!((cal.obs_noise / true_noise - 1.0).abs() < 0.25, "σ² {} for a true {true_noise}", cal.obs_noise);
    assert!(cal.record.held_out_log_likelihood.unwrap().is_finite());
    assert_eq!(cal.record.method, "cross-validated");
    // given values are kept
    let given = TrainOptions { obs_noise: Some(1e-3), shrinkage: Some(0.2), ..Default::default() };
    let cal = ipromp::calibrate(&basis, &weights, &observed, &given, residual).unwrap();
    assert_eq!((cal.obs_noise, cal.shrinkage, cal.record.method.as_str()), (1e-3, 0.2, "given"));
    let bad = TrainOptions { shrinkage: Some(2.0), ..Default::default() };
    assert!(ipromp::calibrate(&basis, &weights, &observed, &bad, residual).is_err());
    let _ = LowRankGaussian::from_covariance(mean, &(&f * f.transpose()), k, 1e-12).unwrap();
}

#[test]
fn training_rejects_absurd_options_and_duplicate_dofs() {
    let demos: Vec<_> = (0..4).map(|s| demo(0, s, 100.0, 0.002)).collect();
    let train = |h: &[&str], r: &[&str], o: &TrainOptions| InteractionPrimitive::train("p", &names(h), &names(r), &demos, o);
    let e = train(&HUMAN, &ROBOT, &TrainOptions { basis: 100_000, ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("100000 basis functions: use 1 to 1000"), "{e}");
    let e = train(&["hx", "hx"], &ROBOT, &TrainOptions::default()).unwrap_err().to_string();
    assert!(e.contains("\"hx\" appears twice"), "{e}");
    let e = train(&HUMAN, &["hx", "q1"], &TrainOptions::default()).unwrap_err().to_string();
    assert!(e.contains("\"hx\" is both a human and a robot DoF"), "{e}");
    let e = train(&HUMAN, &ROBOT, &TrainOptions { obs_noise: Some(f64::INFINITY), ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("observation noise inf"), "{e}");
}

/// The observation as a detector that dated the movement's start `late` seconds too early
/// would give it: every time `late` later, and the hand at rest (its first sample) before.
fn dated_early(obs: &HumanObservation, late: f64) -> HumanObservation {
    let rest: Vec<f64> = obs.values.row(0).iter().copied().collect();
    let before = (late / 0.01).round() as usize;
    let mut values = DMatrix::zeros(obs.values.nrows() + before, obs.values.ncols());
    for i in 0..before {
        for (j, v) in rest.iter().enumerate() {
            values[(i, j)] = *v;
        }
    }
    values.rows_mut(before, obs.values.nrows()).copy_from(&obs.values);
    let t = (0..before).map(|i| i as f64 * 0.01).chain(obs.t.iter().map(|t| t + late)).collect();
    HumanObservation { t, values }
}

#[test]
fn candidate_onsets_make_a_grid_of_onsets_by_durations_and_reject_bad_windows() {
    let d = ipromp::Duration { mean: 1.0, std: 0.1, min: 0.8, max: 1.3 };
    let c = PhaseCandidates::covering(&d, 5).unwrap();
    assert_eq!(c.onsets, vec![0.0], "the onset known by default");
    let c = c.with_onsets(0.02, 0.04, 5).unwrap();
    assert_eq!(c.len(), 25);
    for (o, want) in c.onsets.iter().zip([-0.02, 0.0, 0.02, 0.04, 0.06]) {
        assert!((o - want).abs() < 1e-15, "{:?}", c.onsets);
    }
    // candidate 7 is onset 1, duration 2
    assert_eq!((c.onset_of(7), c.duration_of(7)), (c.onsets[1], c.durations[2]));
    assert_eq!(c.phase(7, 0.5), phase::phase_of(0.5 - c.onsets[1], c.durations[2]));
    assert_eq!(c.phase(0, -1.0), 0.0, "before its onset a candidate is at phase 0");
    assert_eq!(c.clone().with_onsets(0.01, 0.0, 4).unwrap().onsets, vec![0.01]);
    for bad in [(f64::NAN, 0.1, 3), (0.0, -0.1, 3), (0.0, f64::INFINITY, 3), (0.0, 0.1, 0)] {
        assert!(c.clone().with_onsets(bad.0, bad.1, bad.2).is_err(), "{bad:?}");
    }
}

#[test]
fn a_misdated_onset_is_estimated_and_recovers_what_the_known_onset_gives() {
    // movements dated 40 ms before they started: with candidate onsets the tracker finds the
    // true start, and its candidate at the true onset is the known onset's tracker, exactly
    let p = train(1, 20);
    let durations = PhaseCandidates::covering(&p.duration, 9).unwrap();
    let onsets = durations.clone().with_onsets(0.0, 0.06, 7).unwrap(); // every 20 ms
    let (mut found, mut total) = (0, 0);
    for seed in 800..806u64 {
        let d = demo(1, seed, 100.0, 0.002);
        let obs = prefix(&d, 0.3);
        let shifted = dated_early(&obs, 0.04);
        let known = PhaseTracker::batch(&p, durations.clone(), &obs, p.obs_noise).unwrap();
        let t = PhaseTracker::batch(&p, onsets.clone(), &shifted, p.obs_noise).unwrap();
        // candidates at onset 0.04 (index 5) see the movement's samples at the known
        // onset's phases, and four samples at rest before it at phase 0
        let e = t.estimate();
        total += 1;
        if (e.onset - 0.04).abs() < 0.02 {
            found += 1;
        }
        assert!(e.onset_std < 0.05 && e.onset_std >= 0.0);
        // the phase of the latest sample is the known onset's
        assert!((e.phase - known.estimate().phase).abs() < 0.05, "{} vs {}", e.phase, known.estimate().phase);
        // ignoring the misdating costs evidence
        let blind = PhaseTracker::batch(&p, durations.clone(), &shifted, p.obs_noise).unwrap();
        assert!(t.log_likelihood() > blind.log_likelihood(), "seed {seed}");
    }
    assert!(found >= total - 1, "the onset found within 20 ms in {found} of {total}");
    // one candidate onset at the true start, on a movement with no samples before it, gives
    // the known onset's posterior
    let d = demo(1, 900, 100.0, 0.002);
    let obs = prefix(&d, 0.5);
    let late = HumanObservation { t: obs.t.iter().map(|t| t + 0.25).collect(), values: obs.values.clone() };
    let at = PhaseTracker::batch(&p, durations.clone().with_onsets(0.25, 0.0, 1).unwrap(), &late, p.obs_noise).unwrap();
    let known = PhaseTracker::batch(&p, durations.clone(), &obs, p.obs_noise).unwrap();
    for (a, b) in at.log_likelihoods().iter().zip(known.log_likelihoods()) {
        assert!((a - b).abs() < 1e-8 * b.abs().max(1.0), "{a} vs {b}");
    }
    assert!((&at.posterior().mean - &known.posterior().mean).amax() < 1e-8);
    assert!((at.estimate().onset - 0.25).abs() < 1e-12 && at.estimate().onset_std < 1e-9, "{:?}", at.estimate());
}

#[test]
fn incremental_tracking_equals_the_batch_with_candidate_onsets() {
    let p = train(0, 20);
    let obs = dated_early(&prefix(&demo(0, 950, 100.0, 0.002), 0.5), 0.03);
    let cands = PhaseCandidates::covering(&p.duration, 6).unwrap().with_onsets(0.02, 0.04, 3).unwrap();
    let batch = PhaseTracker::batch(&p, cands.clone(), &obs, p.obs_noise).unwrap();
    let mut inc = PhaseTracker::new(&p, cands);
    for i in 0..obs.t.len() {
        let v: Vec<f64> = obs.values.row(i).iter().copied().collect();
        inc.update(&p, obs.t[i], &v, p.obs_noise).unwrap();
    }
    assert_eq!(inc.log_likelihoods().len(), 18);
    for (a, b) in inc.log_likelihoods().iter().zip(batch.log_likelihoods()) {
        assert!((a - b).abs() < 1e-8 * b.abs().max(1.0), "{a} vs {b}");
    }
    let (pi, pb) = (inc.posterior(), batch.posterior());
    assert!((&pi.mean - &pb.mean).amax() < 1e-8);
    let (ei, eb) = (inc.estimate(), batch.estimate());
    assert!((ei.onset - eb.onset).abs() < 1e-9 && (ei.peak_duration - eb.peak_duration).abs() < 1e-9);
    // the peak lies along the best candidate's onset: its bracketing candidates share it
    let pk = inc.peak();
    let c = inc.candidates();
    assert_eq!(c.onset_of(pk.lo), c.onset_of(pk.hi));
}
