//! The anticipative executive in the simulated cell: the paper's Table 1.

use aip_arm_sim::cell::CellLayout;
use aip_arm_sim::world::{Fidelity, World, WorldConfig};
use aip_core::ipromp::TrainOptions;
use aip_core::lookup::{Init, LookupTable};
use aip_core::model::Model;
use aip_primitives::executive::{ExecConfig, Executive, Mode};
use aip_primitives::harness::{RunResult, run};
use std::path::Path;

fn model() -> Model {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/demos");
    let sets = aip_core::demos::read_demo_dir(&dir).unwrap();
    let human: Vec<String> = ["wrist_x", "wrist_y", "wrist_z"].iter().map(|s| s.to_string()).collect();
    let robot: Vec<String> = (1..=7).map(|i| format!("lwr_a{i}")).collect();
    Model::train(&sets, &human, &robot, &TrainOptions::default()).unwrap()
}

fn table() -> LookupTable {
    LookupTable::from_path(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sequences.txt"), None).unwrap()
}

fn go(mode: Mode, scenario: Vec<String>, t: &LookupTable, m: &Model, fidelity: Fidelity) -> RunResult {
    let cfg = WorldConfig { fidelity, ..WorldConfig::default() };
    let mut world = World::new(cfg, scenario).unwrap();
    let mut exec = Executive::new(ExecConfig { mode, ..ExecConfig::default() }, CellLayout::default_cell(), m.clone(), t.clone()).unwrap();
    let r = run(&mut world, &mut exec, Some((t, Init::MostFrequent)), 3000.0);
    assert!(world.finished(), "{mode:?}: the assembly did not finish (t = {:.0}); rejected: {:?}", world.now(), r.rejected);
    r
}

fn world_type(label: &str) -> &'static str {
    if label == "SC" { "screw" } else { "plate" }
}

fn mean_wait(r: &RunResult, ty: &str, only_correct: bool) -> f64 {
    let w: Vec<f64> =
        r.steps.iter().filter(|s| s.report.interaction == ty && (!only_correct || s.report.correct)).map(|s| s.wait()).collect();
    w.iter().sum::<f64>() / w.len() as f64
}

#[test]
fn anticipation_cuts_the_waiting_time_as_in_table_1() {
    let t = table();
    let m = model();
    let scenario = t.row(19).unwrap(); // a user whose sequence is in the table
    let reactive = go(Mode::Reactive, scenario.clone(), &t, &m, Fidelity::Kinematic);
    let antic = go(Mode::Anticipative, scenario.clone(), &t, &m, Fidelity::Kinematic);
    for r in [&reactive, &antic] {
        assert!(r.rejected.is_empty(), "{:?}", r.rejected);
        assert_eq!(r.steps.len(), 17);
        // recognition tells plate from screw; which plate is the table's guess: count the misses
        let wrong_type = r.steps.iter().filter(|s| s.report.interaction != world_type(&s.wanted)).count();
        assert_eq!(wrong_type, 0, "recognition gave the wrong interaction type");
        let wrong_label = r.steps.iter().filter(|s| s.wanted != s.delivered).count();
        eprintln!("parts of the right type but another label: {wrong_label} of 17");
    }
    assert!(antic.steps.iter().all(|s| s.report.pretriggered));
    let right = antic.steps.iter().filter(|s| s.report.correct).count();
    eprintln!("pre-triggers of the right type: {right} of 17, mismatches {}", antic.mismatches);
    assert!(right >= 12, "a user in the table is mostly predicted right: {right} of 17");
    for (ty, paper) in [("plate", 0.37), ("screw", 0.35)] {
        let (rw, aw) = (mean_wait(&reactive, ty, false), mean_wait(&antic, ty, true));
        let red = 1.0 - aw / rw;
        eprintln!("{ty}: reactive {rw:.2} s, anticipative {aw:.2} s, reduction {:.1} % (paper {:.0} %)", red * 100.0, paper * 100.0);
        assert!((red - paper).abs() <= 0.02, "{ty}: reduction {red:.3} vs the paper's {paper}");
    }
    // the executive's own reports agree with the simulation's ground truth
    for s in &antic.steps {
        assert!((s.report.delivered_at - s.delivered_at).abs() < 1e-6);
        assert!(
            (s.report.requested_at - s.requested_at).abs() < 0.25,
            "onset detected {:.2} s off",
            s.report.requested_at - s.requested_at
        );
    }
}

#[test]
fn a_user_absent_from_the_table_causes_mismatches_back_off_and_switch_and_still_completes() {
    let t = table();
    let m = model();
    // plates first, then every screw: a style the pairwise-heavy table mostly mispredicts
    let odd: Vec<String> = "FP SP BP MP BP FP SP SC SC SC SC SC SC SC SC SC SC".split(' ').map(String::from).collect();
    t.predict(&odd, Init::Wait).unwrap();
    let r = go(Mode::Anticipative, odd.clone(), &t, &m, Fidelity::Kinematic);
    assert!(r.rejected.is_empty(), "{:?}", r.rejected);
    assert_eq!(r.steps.len(), 17);
    assert!(r.mismatches >= 1, "expected a mismatch");
    let wrong: Vec<_> = r.steps.iter().filter(|s| s.report.pretriggered && !s.report.correct).collect();
    assert!(!wrong.is_empty());
    // a mismatch costs more than reacting would have: back-off + pre-grasp + grasp + handover
    for s in &wrong {
        let ty = &s.report.interaction;
        let reactive = if ty == "plate" { 27.0 } else { 31.0 };
        if t.predict(&odd, Init::Wait).is_ok() {
            assert!(s.wait() > reactive - 1.0, "{ty}: {:.1} s", s.wait());
        }
    }
}

#[test]
fn a_refused_part_is_taken_back_and_the_other_type_brought() {
    // an executive that decides far too early misrecognises some reaches; the human does not
    // take a part of the wrong type, the executive backs off with it and switches
    let t = table();
    let m = model();
    let scenario = t.row(2).unwrap();
    let mut world = World::new(WorldConfig::default(), scenario).unwrap();
    let cfg = ExecConfig { confidence: 0.5, min_fraction: 0.0, min_samples: 1, ..ExecConfig::default() };
    let mut exec = Executive::new(cfg, CellLayout::default_cell(), m, t.clone()).unwrap();
    let r = run(&mut world, &mut exec, Some((&t, Init::MostFrequent)), 4000.0);
    assert!(world.finished(), "did not finish; rejected {:?}", r.rejected);
    assert!(r.rejected.is_empty());
    assert_eq!(r.steps.len(), 17);
    for s in &r.steps {
        assert_eq!(world_type(&s.wanted), world_type(&s.delivered), "step {}: the right type in the end", s.report.step);
    }
}

#[test]
fn the_newest_command_can_be_sent_again_re_stamped_three_times() {
    use aip_msgs::Prediction;
    use aip_primitives::executive::Output;
    let mut exec = Executive::new(ExecConfig::default(), CellLayout::default_cell(), model(), table()).unwrap();
    assert_eq!(exec.newest_command(), None);
    assert!(exec.resend_newest(1.0).is_none(), "nothing sent, nothing to send again");
    let p = Prediction {
        stamp: 0.0,
        history_len: 0,
        next: Some("FP".into()),
        sequence: vec!["FP".into()],
        row: Some(0),
        distance: Some(0),
        confidence: Some(1.0),
    };
    let first =
        exec.on_prediction(&p, 0.0).into_iter().find_map(|o| if let Output::Command(c) = o { Some(c) } else { None }).expect("a pre-grasp");
    assert_eq!(exec.newest_command(), Some(first.id));
    for k in 1..=3u32 {
        let again = exec.resend_newest(2.0 * k as f64).expect("sent again");
        assert_eq!(again.id, first.id);
        assert_eq!(again.revision, first.revision + k);
        assert_eq!(again.start, 2.0 * k as f64);
        assert_eq!(again.purpose, first.purpose);
        assert_eq!(again.trajectory, first.trajectory);
    }
    assert!(exec.resend_newest(10.0).is_none(), "three tries, then it gives up");
}
