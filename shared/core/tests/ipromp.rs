//! Interaction ProMP behaviour: training, recognition (eq. 4-6), conditioning (eq. 7).

mod common;

use aip_core::basis::GaussianBasis;
use aip_core::ipromp::{self, HumanObservation, InteractionPrimitive, TrainOptions};
use aip_core::model::Model;
use aip_core::promp::{self, Observation};
use common::*;
use nalgebra::{DMatrix, DVector};

fn train_both(n: usize) -> Model {
    let opts = TrainOptions { basis: 12, ..Default::default() };
    let prims = (0..2)
        .map(|kind| {
            let demos: Vec<_> = (0..n as u64).map(|s| demo(kind, s, 100.0, 0.002)).collect();
            InteractionPrimitive::train(["plate", "screw"][kind], &names(&HUMAN), &names(&ROBOT), &demos, &opts).unwrap()
        })
        .collect();
    Model::new(prims).unwrap()
}

fn prefix(d: &aip_core::demos::Trajectory, frac: f64) -> HumanObservation {
    let full = HumanObservation::from_trajectory(d, &names(&HUMAN)).unwrap();
    let m = ((d.t.len() as f64) * frac).ceil() as usize;
    HumanObservation { t: full.t[..m].to_vec(), values: full.values.rows(0, m).into_owned() }
}

#[test]
fn a_promp_reproduces_a_noiseless_demonstration() {
    // One demonstration: the mean trajectory is the ridge fit of that demonstration; for a smooth
    // minimum-jerk reach it is within a millimetre / milliradian with 20 basis functions, and
    // within 2 with the default 8 (measured: 1.3): fewer Gaussians fit the reach less closely,
    // at a scale of the demonstrations' own 1 mm marker noise.
    let d = demo(0, 7, 100.0, 0.0);
    for (basis, bound) in [(20, 1e-3), (ipromp::DEFAULT_BASIS, 2e-3)] {
        let opts = TrainOptions { basis, ..TrainOptions::default() };
        let p = InteractionPrimitive::train("plate", &names(&HUMAN), &names(&ROBOT), std::slice::from_ref(&d), &opts).unwrap();
        assert_eq!(p.prior.rank(), 0, "one demonstration has no spread");
        let post = p.prior.prior_latent();
        let z = d.phases();
        let all: Vec<usize> = (0..10).collect();
        let mean = p.prior.mean_trajectory(&p.basis, &post, &all, &z);
        let err = (mean - &d.values).amax();
        assert!(err < bound, "K = {basis}: max reproduction error {err}");
        assert!((p.duration.mean - d.duration()).abs() < 1e-12);
        assert_eq!(p.duration.std, 0.0);
    }
}

#[test]
fn recognition_tells_plate_from_screw_on_held_out_demonstrations() {
    let model = train_both(20);
    let mut correct = 0;
    let mut total = 0;
    for kind in 0..2 {
        for s in 100..120u64 {
            let d = demo(kind, s, 100.0, 0.002);
            let obs = prefix(&d, 0.4);
            let r = ipromp::recognize(&model.interactions, &obs, None, None).unwrap();
            assert!((r.posterior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            total += 1;
            if r.best == kind {
                correct += 1;
            }
        }
    }
    assert!(correct as f64 / total as f64 >= 0.95, "{correct}/{total} recognised");
}

#[test]
fn recognition_with_no_observation_returns_the_prior() {
    let model = train_both(8);
    let obs = HumanObservation { t: vec![], values: DMatrix::zeros(0, 3) };
    let r = ipromp::recognize(&model.interactions, &obs, None, Some(&[3.0, 1.0])).unwrap();
    assert!((r.posterior[0] - 0.75).abs() < 1e-12);
    assert!(ipromp::recognize(&model.interactions, &obs, None, Some(&[1.0])).is_err());
}

#[test]
fn conditioning_on_the_human_predicts_the_robot_better_than_the_prior() {
    let model = train_both(20);
    let plate = model.get("plate").unwrap();
    let mut err_post = 0.0;
    let mut err_prior = 0.0;
    for s in 200..215u64 {
        let d = demo(0, s, 100.0, 0.002);
        let truth = final_robot(&d);
        let obs = prefix(&d, 0.6);
        let (_, post) = plate.condition(&obs, Some(d.duration())).unwrap();
        let traj = plate.robot_trajectory(&post, d.duration(), 50);
        let prior = plate.robot_trajectory(&plate.prior.prior_latent(), d.duration(), 50);
        for (j, t) in truth.iter().enumerate().take(7) {
            err_post += (traj.mean[(49, j)] - t).abs();
            err_prior += (prior.mean[(49, j)] - t).abs();
        }
        // the trajectory ends where the written CSV says, at t = duration
        assert!((traj.t[49] - d.duration()).abs() < 1e-12);
        assert_eq!(traj.cov.len(), 50);
    }
    assert!(err_post < 0.3 * err_prior, "posterior error {err_post} vs prior {err_prior}");
}

fn eigen_min(m: &DMatrix<f64>) -> f64 {
    m.clone().symmetric_eigen().eigenvalues.iter().cloned().fold(f64::INFINITY, f64::min)
}

#[test]
fn posterior_covariance_is_symmetric_psd_and_never_above_the_prior() {
    let model = train_both(20);
    for p in &model.interactions {
        let d = demo(if p.name == "plate" { 0 } else { 1 }, 300, 100.0, 0.002);
        let prior_cov = p.prior.covariance();
        let scale = prior_cov.amax();
        for frac in [0.1, 0.3, 0.6, 1.0] {
            let (_, post) = p.condition(&prefix(&d, frac), None).unwrap();
            let c = p.prior.weight_covariance(&post);
            assert!((&c - c.transpose()).amax() == 0.0, "not symmetric");
            assert!(eigen_min(&c) > -1e-10 * scale, "not PSD: {}", eigen_min(&c));
            let mut diff = &prior_cov - &c;
            promp::symmetrize(&mut diff);
            assert!(eigen_min(&diff) > -1e-10 * scale, "posterior above prior: {}", eigen_min(&diff));
        }
    }
}

#[test]
fn more_observations_never_raise_the_posterior_entropy() {
    // Full-rank prior (dense reference) and the low-rank latent posterior (log det of Λ⁻¹).
    let k = 8;
    let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, false), false);
    let n = 3 * k;
    let f = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) as f64 * 0.61).sin());
    let cov = &f * f.transpose() + DMatrix::identity(n, n) * 1e-2;
    let mean = DVector::zeros(n);
    let lr = aip_core::LowRankGaussian::from_covariance(mean.clone(), &cov, k, 1e-12).unwrap();
    let mut post = lr.prior_latent();
    let mut prev_dense = promp::gaussian_entropy(&cov).unwrap();
    let mut prev_latent = promp::gaussian_entropy(&post.cov).unwrap();
    let mut phases = vec![];
    let mut vals = vec![];
    for i in 0..15 {
        let z = (i as f64 * 0.37) % 1.0;
        let y = [(z * 3.0).sin(), z];
        phases.push(z);
        vals.extend_from_slice(&y);
        lr.update(&basis, &mut post, &[0, 2], z, &y, 1e-3);
        let ent_latent = promp::gaussian_entropy(&post.cov).unwrap();
        assert!(ent_latent <= prev_latent + 1e-9, "latent entropy rose at {i}");
        prev_latent = ent_latent;
        let ht = promp::observation_matrix(&basis, 3, &[0, 2], &phases);
        let (_, c) = promp::condition_dense(&mean, &cov, &ht, &DVector::from_vec(vals.clone()), 1e-3).unwrap();
        let ent = promp::gaussian_entropy(&c).unwrap();
        assert!(ent <= prev_dense + 1e-9, "entropy rose at {i}: {ent} > {prev_dense}");
        prev_dense = ent;
        let obs = Observation { phases: phases.clone(), dofs: vec![0, 2], values: DMatrix::from_row_slice(phases.len(), 2, &vals) };
        let batch = lr.condition(&basis, &obs, 1e-3).unwrap();
        assert!((&batch.mean - &post.mean).amax() < 1e-9);
        assert!((&batch.cov - &post.cov).amax() < 1e-9);
        assert!((batch.log_likelihood - post.log_likelihood).abs() < 1e-9 * batch.log_likelihood.abs().max(1.0));
    }
}

#[test]
fn incremental_conditioning_of_a_trained_primitive_equals_batch() {
    let model = train_both(20);
    let p = model.get("screw").unwrap();
    let d = demo(1, 400, 100.0, 0.002);
    let obs = prefix(&d, 0.5);
    let (ll, batch) = p.condition(&obs, None).unwrap();
    let (o, _) = p.observation(&obs, None);
    let mut inc = p.prior.prior_latent();
    for i in 0..o.len() {
        let v: Vec<f64> = o.values.row(i).iter().copied().collect();
        p.prior.update(&p.basis, &mut inc, &o.dofs, o.phases[i], &v, p.obs_noise);
    }
    assert!((p.prior.weight_mean(&inc) - p.prior.weight_mean(&batch)).amax() < 1e-9);
    assert!((p.prior.weight_covariance(&inc) - p.prior.weight_covariance(&batch)).amax() < 1e-9);
    assert!((inc.log_likelihood - ll).abs() < 1e-9 * ll.abs());
}

#[test]
fn model_file_round_trips_and_rejects_bad_files() {
    let model = train_both(6);
    let json = model.to_json();
    let back = Model::from_json(&json, "m.json").unwrap();
    assert_eq!(back.interactions.len(), 2);
    for (a, b) in model.interactions.iter().zip(&back.interactions) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.mean, b.mean);
        assert_eq!(a.cov, b.cov);
        assert_eq!(a.basis, b.basis);
        assert_eq!(a.duration, b.duration);
        assert_eq!(a.obs_noise, b.obs_noise);
        assert_eq!(a.shrinkage, b.shrinkage);
        assert_eq!(a.calibration, b.calibration);
    }
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["format"], "aip-ipromp");
    assert_eq!(v["version"], 2);
    for key in ["name", "human_dofs", "robot_dofs", "basis", "ridge", "mean", "cov", "obs_noise", "duration", "shrinkage", "calibration"] {
        assert!(v["interactions"][0].get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["interactions"][0]["basis"]["kind"], "gaussian");
    assert_eq!(v["interactions"][0]["calibration"]["method"], "cross-validated");
    for key in ["mean", "std", "min", "max"] {
        assert!(v["interactions"][0]["duration"][key].as_f64().unwrap() > 0.0, "duration.{key}");
    }

    // a version 1 file (no shrinkage, no calibration, no duration range) is still read
    let mut v1 = v.clone();
    v1["version"] = 1.into();
    for i in v1["interactions"].as_array_mut().unwrap() {
        let o = i.as_object_mut().unwrap();
        o.remove("shrinkage");
        o.remove("calibration");
        let d = o.get_mut("duration").unwrap().as_object_mut().unwrap();
        d.remove("min");
        d.remove("max");
    }
    let old = Model::from_json(&v1.to_string(), "v1.json").unwrap();
    let (a, b) = (&old.interactions[0], &model.interactions[0]);
    assert_eq!((a.mean.clone(), a.cov.clone(), a.obs_noise), (b.mean.clone(), b.cov.clone(), b.obs_noise));
    assert_eq!(a.calibration.method, "residual");
    assert!(a.duration.min < a.duration.mean && a.duration.max > a.duration.mean);
    // ... but version 2 needs them
    let mut bad = v.clone();
    bad["interactions"][0].as_object_mut().unwrap().remove("calibration");
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().starts_with("m.json: interactions[0].calibration:"), "{e}");
    let mut bad = v.clone();
    bad["interactions"][0]["shrinkage"] = 1.5.into();
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().starts_with("m.json: interactions[0].shrinkage: 1.5"), "{e}");
    // duplicate DoFs, and a DoF both human and robot
    let mut bad = v.clone();
    bad["interactions"][0]["human_dofs"][1] = bad["interactions"][0]["human_dofs"][0].clone();
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().contains("appears twice"), "{e}");
    let mut bad = v.clone();
    bad["interactions"][0]["robot_dofs"][0] = bad["interactions"][0]["human_dofs"][0].clone();
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().contains("is both a human and a robot DoF"), "{e}");

    let mut bad = v.clone();
    bad["version"] = 3.into();
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert_eq!(e.to_string(), "m.json: version: 3 is not supported; this reader knows versions [1, 2]");
    let mut bad = v.clone();
    bad["format"] = "something".into();
    assert!(Model::from_json(&bad.to_string(), "m.json").unwrap_err().to_string().contains("format: is \"something\""));
    let mut bad = v.clone();
    bad["interactions"][1]["cov"].as_array_mut().unwrap().pop();
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().starts_with("m.json: interactions[1].cov: has"), "{e}");
    let mut bad = v.clone();
    bad["interactions"][0]["cov"][0][1] = 5.0.into();
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().contains("interactions[0]") && e.to_string().contains("symmetric"), "{e}");
    let mut bad = v.clone();
    bad["interactions"][1]["human_dofs"] = serde_json::json!(["hx", "hy", "hw"]);
    let e = Model::from_json(&bad.to_string(), "m.json").unwrap_err();
    assert!(e.to_string().contains("all must be the same") || e.to_string().contains("mean has"), "{e}");
    assert!(Model::from_json("{not json", "m.json").unwrap_err().to_string().contains("not valid JSON"));
}

/// Demonstrations of one and the same duration (0.39 s, whose computed mean rounds below it)
/// train: the duration range contains its mean (a regression found by tests/tests/fuzz.rs).
#[test]
fn identical_durations_train() {
    let d = aip_core::ipromp::Duration::of(&[0.39, 0.39, 0.39]).unwrap();
    assert!(d.min <= d.mean && d.mean <= d.max, "{d:?}");
    let demo0 = demo(0, 1, 100.0, 0.002);
    let opts = TrainOptions { basis: 6, ..Default::default() };
    InteractionPrimitive::train("plate", &names(&HUMAN), &names(&ROBOT), &[demo0.clone(), demo0.clone(), demo0], &opts).unwrap();
}

/// `retarget_end` against its closed form: row i gains s(z_i) (goal - end) with s the
/// minimum-jerk profile, so the start stays, the end is the goal, and half-way it has moved
/// half the correction (s(0.5) = 0.5); the slope of the correction is zero at both ends.
#[test]
fn retargeting_the_end_keeps_the_start_and_ends_on_the_goal() {
    let n = 41;
    let mean = DMatrix::from_fn(n, 2, |i, j| (i as f64 / (n - 1) as f64) * (1.0 + j as f64) + 0.1 * j as f64);
    let goal = [1.3, 1.7];
    let mut m = mean.clone();
    ipromp::retarget_end(&mut m, &goal);
    let delta = [goal[0] - mean[(n - 1, 0)], goal[1] - mean[(n - 1, 1)]];
    for i in 0..n {
        let z = i as f64 / (n - 1) as f64;
        let s = 10.0 * z.powi(3) - 15.0 * z.powi(4) + 6.0 * z.powi(5);
        for j in 0..2 {
            assert!((m[(i, j)] - (mean[(i, j)] + s * delta[j])).abs() < 1e-12, "row {i} dof {j}");
        }
    }
    assert_eq!(m.row(0), mean.row(0));
    assert_eq!((m[(n - 1, 0)], m[(n - 1, 1)]), (goal[0], goal[1]));
    assert!((m[(20, 0)] - (mean[(20, 0)] + 0.5 * delta[0])).abs() < 1e-12);
    // no velocity added at the ends: the first and last steps change by O(1/n^3) of the correction
    let step = |a: &DMatrix<f64>, i: usize| a[(i + 1, 0)] - a[(i, 0)];
    assert!((step(&m, 0) - step(&mean, 0)).abs() < 1e-3 * delta[0].abs());
    assert!((step(&m, n - 2) - step(&mean, n - 2)).abs() < 1e-3 * delta[0].abs());
    // one row, or a goal equal to the end: unchanged
    let mut one = DMatrix::from_element(1, 2, 0.4);
    ipromp::retarget_end(&mut one, &goal);
    assert_eq!(one, DMatrix::from_element(1, 2, 0.4));
    let mut same = mean.clone();
    ipromp::retarget_end(&mut same, &[mean[(n - 1, 0)], mean[(n - 1, 1)]]);
    assert!((same - &mean).abs().max() < 1e-15);
}
