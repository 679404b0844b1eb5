//! Recognition and conditioning at the size: 3 human + 7 robot DoFs, K = 20, 20
//! demonstrations, 30 observed samples (targets: recognition over 2 interactions plus
//! conditioning under 200 us; one incremental update under 20 us); the phase estimation's two
//! figures also at the shipped K (`shipped_k_*`, `ipromp::DEFAULT_BASIS`).

#[path = "../tests/common/mod.rs"]
mod common;

use aip_core::ipromp::{self, HumanObservation, InteractionPrimitive, TrainOptions};
use aip_core::promp;
use common::*;
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

/// The plate and screw primitives, each from 20 demonstrations.
fn primitives(opts: &TrainOptions) -> Vec<InteractionPrimitive> {
    (0..2)
        .map(|k| {
            let demos: Vec<_> = (0..20u64).map(|s| demo(k, s, 100.0, 0.002)).collect();
            InteractionPrimitive::train(["plate", "screw"][k], &names(&HUMAN), &names(&ROBOT), &demos, opts).unwrap()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let prims = primitives(&TrainOptions { basis: 20, ..Default::default() });
    eprintln!("weights {}, factor rank {} / {}", prims[0].mean.len(), prims[0].prior.rank(), prims[1].prior.rank());
    // 30 samples of a held-out plate reach (30 % of a ~1.6 s reach at ~60 Hz)
    let d = demo(0, 999, 60.0, 0.002);
    let full = HumanObservation::from_trajectory(&d, &names(&HUMAN)).unwrap();
    let obs = HumanObservation { t: full.t[..30].to_vec(), values: full.values.rows(0, 30).into_owned() };

    c.bench_function("recognize_2_and_condition_mean_30obs", |b| {
        b.iter(|| {
            let r = ipromp::recognize(black_box(&prims), black_box(&obs), None, None).unwrap();
            let p = &prims[r.best];
            let w = p.prior.weight_mean(&r.conditioned[r.best]);
            black_box((r.posterior, w))
        })
    });
    c.bench_function("recognize_2_condition_and_robot_trajectory_100_steps_with_cov", |b| {
        b.iter(|| {
            let r = ipromp::recognize(black_box(&prims), black_box(&obs), None, None).unwrap();
            let p = &prims[r.best];
            black_box(p.robot_trajectory(&r.conditioned[r.best], p.duration.mean, 100))
        })
    });
    // what the executive computes on every revision of a handover (`robot_mean`): the robot's
    // posterior-mean trajectory, 161 steps (an 8 s offer at its 20 Hz trajectory rate)
    let post = ipromp::recognize(&prims, &obs, None, None).unwrap().conditioned.swap_remove(0);
    c.bench_function("robot_mean_161_steps", |b| b.iter(|| black_box(prims[0].robot_mean(black_box(&post), 161))));
    // one incremental update: a new wrist sample folded into a posterior that has 29 already
    let p = &prims[0];
    let (o, _) = p.observation(&obs, None);
    let mut base = p.prior.prior_latent();
    for i in 0..29 {
        let v: Vec<f64> = o.values.row(i).iter().copied().collect();
        p.prior.update(&p.basis, &mut base, &o.dofs, o.phases[i], &v, p.obs_noise);
    }
    let v29: Vec<f64> = o.values.row(29).iter().copied().collect();
    c.bench_function("incremental_update_one_sample", |b| {
        b.iter_batched_ref(
            || base.clone(),
            |post| black_box(p.prior.update(&p.basis, post, &o.dofs, o.phases[29], &v29, p.obs_noise)),
            criterion::BatchSize::SmallInput,
        )
    });
    // phase estimation (aip_core::phase), the default 15 candidates per interaction: one new
    // wrist sample folded into both interactions' trackers (every candidate), and the batch
    // recognition + conditioning (at the most probable duration) over 30 samples
    let cands = |p: &InteractionPrimitive| aip_core::phase::PhaseCandidates::covering(&p.duration, aip_core::phase::DEFAULT_CANDIDATES);
    // both interactions' trackers after the first 29 samples; the bench folds in the 30th
    type Cands<'a> = &'a dyn Fn(&InteractionPrimitive) -> aip_core::phase::PhaseCandidates;
    let warmed = |prims: &[InteractionPrimitive], c: Cands| -> Vec<aip_core::phase::PhaseTracker> {
        let mut ts: Vec<_> = prims.iter().map(|p| aip_core::phase::PhaseTracker::new(p, c(p))).collect();
        for i in 0..29 {
            let v: Vec<f64> = obs.values.row(i).iter().copied().collect();
            for (t, p) in ts.iter_mut().zip(prims) {
                t.update(p, obs.t[i], &v, p.obs_noise).unwrap();
            }
        }
        ts
    };
    let bench_update = |c: &mut Criterion, name: &str, prims: &[InteractionPrimitive], trackers: Vec<aip_core::phase::PhaseTracker>| {
        c.bench_function(name, |b| {
            b.iter_batched_ref(
                || trackers.clone(),
                |ts| {
                    for (t, p) in ts.iter_mut().zip(prims) {
                        t.update(p, obs.t[29], &v29, p.obs_noise).unwrap();
                    }
                    black_box(ts[0].log_likelihood())
                },
                criterion::BatchSize::SmallInput,
            )
        });
    };
    bench_update(c, "phase_update_one_sample_2_interactions_15_candidates", &prims, warmed(&prims, &|p| cands(p).unwrap()));
    // the same by the candidate onsets that cover the detector's dating error
    // (aip_core::phase::DETECTOR_ONSETS: 15 durations by 3 onsets, what the executive folds
    // every wrist sample into with `--onset-candidates 3`)
    let (oc, ow, on) = aip_core::phase::DETECTOR_ONSETS;
    let with_onsets = |p: &InteractionPrimitive| cands(p)?.with_onsets(oc, ow, on);
    bench_update(c, "phase_update_one_sample_2_interactions_15_candidates_3_onsets", &prims, warmed(&prims, &|p| with_onsets(p).unwrap()));
    c.bench_function("phase_recognize_2_and_condition_mean_30obs_3_onsets", |b| {
        b.iter(|| {
            let r = aip_core::phase::recognize(black_box(&prims), black_box(&obs), None, with_onsets).unwrap();
            let best = r.recognition.best;
            black_box(prims[best].prior.weight_mean(&r.recognition.conditioned[best]))
        })
    });
    c.bench_function("phase_recognize_2_and_condition_mean_30obs", |b| {
        b.iter(|| {
            let r = aip_core::phase::recognize(black_box(&prims), black_box(&obs), None, cands).unwrap();
            let best = r.recognition.best;
            black_box(prims[best].prior.weight_mean(&r.recognition.conditioned[best]))
        })
    });
    // the two phase-estimation figures again with the shipped primitives' K
    // (ipromp::DEFAULT_BASIS: what the cell and `aip train` use by default; the rows above keep
    // K = 20, the size of the movement_primitives anchor)
    let shipped = primitives(&TrainOptions::default());
    // read by scripts/bench.sh: the K the shipped_k_* rows ran with
    println!("shipped_k {}", shipped[0].prior.k);
    let trackers = warmed(&shipped, &|p| cands(p).unwrap());
    bench_update(c, "shipped_k_phase_update_one_sample_2_interactions_15_candidates", &shipped, trackers);
    c.bench_function("shipped_k_phase_recognize_2_and_condition_mean_30obs", |b| {
        b.iter(|| {
            let r = aip_core::phase::recognize(black_box(&shipped), black_box(&obs), None, cands).unwrap();
            let best = r.recognition.best;
            black_box(shipped[best].prior.weight_mean(&r.recognition.conditioned[best]))
        })
    });
    // the dense, literal eq. (5) + (7) for comparison (H as a full 90 x 200 matrix)
    let ht = promp::observation_matrix(&p.basis, 10, &o.dofs, &o.phases);
    let y = o.stacked();
    c.bench_function("dense_reference_2_likelihoods_and_condition", |b| {
        b.iter(|| {
            let l0 = promp::log_likelihood_dense(&prims[0].mean, &prims[0].cov, &ht, &y, prims[0].obs_noise).unwrap();
            let l1 = promp::log_likelihood_dense(&prims[1].mean, &prims[1].cov, &ht, &y, prims[1].obs_noise).unwrap();
            black_box((l0, l1, promp::condition_dense(&p.mean, &p.cov, &ht, &y, p.obs_noise).unwrap()))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
