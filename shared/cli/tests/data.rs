//! The shipped data is what the data commands make.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn aip(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_aip")).args(args).output().unwrap();
    assert!(o.status.success(), "aip {args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn regenerating_the_sequences_with_the_same_seed_gives_the_shipped_file() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("seq.txt");
    aip(&["data", "sequences", "--users", "26", "--seed", "1", "--out", out.to_str().unwrap()]);
    let ours = std::fs::read_to_string(&out).unwrap().replace(out.to_str().unwrap(), "");
    let shipped = std::fs::read_to_string(repo().join("data/sequences.txt")).unwrap();
    assert_eq!(ours, shipped);
    // another seed gives another table, still a valid lookup table of 26 x 17
    let out2 = d.path().join("seq2.txt");
    aip(&["data", "sequences", "--users", "26", "--seed", "2", "--out", out2.to_str().unwrap()]);
    let t = aip_core::LookupTable::from_path(&out2, None).unwrap();
    assert_eq!((t.rows(), t.sequence_len()), (26, 17));
    assert_ne!(std::fs::read_to_string(&out2).unwrap(), shipped);
}

#[test]
fn regenerating_the_demonstrations_with_the_same_seed_gives_the_shipped_files() {
    let d = tempfile::tempdir().unwrap();
    aip(&["data", "demos", "--per-interaction", "20", "--seed", "1", "--out", d.path().to_str().unwrap()]);
    for kind in ["plate", "screw"] {
        for i in 0..20 {
            let name = format!("{kind}/demo_{i:03}.csv");
            let ours = std::fs::read_to_string(d.path().join(&name)).unwrap();
            let shipped = std::fs::read_to_string(repo().join("data/demos").join(&name)).unwrap();
            assert!(ours == shipped, "{name} differs from the shipped file");
        }
    }
}

#[test]
fn the_shipped_demonstrations_train_primitives_that_recognise_and_coordinate() {
    // held-out demonstrations (another seed), 30 % observed
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("model.json");
    aip(&[
        "train",
        "--demos",
        repo().join("data/demos").to_str().unwrap(),
        "--human-dofs",
        "wrist_x,wrist_y,wrist_z",
        "--out",
        model.to_str().unwrap(),
    ]);
    let held = d.path().join("held");
    aip(&["data", "demos", "--per-interaction", "6", "--seed", "77", "--out", held.to_str().unwrap()]);
    let model = aip_core::Model::load(&model).unwrap();
    let human: Vec<String> = ["wrist_x", "wrist_y", "wrist_z"].iter().map(|s| s.to_string()).collect();
    let mut correct = 0;
    let mut err_post = 0.0;
    let mut err_prior = 0.0;
    let mut err_phase_60 = 0.0;
    let cands = |p: &aip_core::InteractionPrimitive| aip_core::phase::PhaseCandidates::covering(&p.duration, 15);
    for (k, kind) in ["plate", "screw"].iter().enumerate() {
        for i in 0..6 {
            let tr = aip_core::demos::Trajectory::read_csv(&held.join(format!("{kind}/demo_{i:03}.csv"))).unwrap();
            let full = aip_core::ipromp::HumanObservation::from_trajectory(&tr, &human).unwrap();
            let m = tr.t.len() * 3 / 10;
            let obs = aip_core::ipromp::HumanObservation { t: full.t[..m].to_vec(), values: full.values.rows(0, m).into_owned() };
            // the duration unknown: phase estimation
            let r = aip_core::phase::recognize(&model.interactions, &obs, None, cands).unwrap().recognition;
            if r.best == k {
                correct += 1;
            }
            let m60 = tr.t.len() * 6 / 10;
            let obs60 = aip_core::ipromp::HumanObservation { t: full.t[..m60].to_vec(), values: full.values.rows(0, m60).into_owned() };
            let p = &model.interactions[k];
            let t60 = aip_core::phase::PhaseTracker::batch(p, cands(p).unwrap(), &obs60, p.obs_noise).unwrap();
            let at60 = p.robot_trajectory(&t60.posterior(), tr.duration(), 2);
            let (_, post) = p.condition(&obs, Some(tr.duration())).unwrap();
            let traj = p.robot_trajectory(&post, tr.duration(), 2);
            let prior = p.robot_trajectory(&p.prior.prior_latent(), tr.duration(), 2);
            let last = tr.t.len() - 1;
            for j in 0..7 {
                err_post += (traj.mean[(1, j)] - tr.values[(last, 3 + j)]).abs();
                err_prior += (prior.mean[(1, j)] - tr.values[(last, 3 + j)]).abs();
                err_phase_60 += (at60.mean[(1, j)] - tr.values[(last, 3 + j)]).abs();
            }
        }
    }
    assert_eq!(correct, 12, "recognition from 30 % of the reach, the duration estimated");
    // with the duration known, 30 % of the reach already beats the prior; with it estimated,
    // 60 % of the reach is within half the prior's error (docs/results.md has the curve)
    assert!(err_post < err_prior, "conditioning on 30 % observed: {err_post} vs prior {err_prior}");
    assert!(err_phase_60 < 0.5 * err_prior, "phase estimated, 60 % observed: {err_phase_60} vs prior {err_prior}");
}
