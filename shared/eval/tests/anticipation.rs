//! The anticipative executive in the simulated cell, through the executive node the
//! primitives service runs: the paper's Table 1.

use aip_arm_sim::world::{Fidelity, World, WorldConfig};
use aip_cell::CellLayout;
use aip_core::lookup::{Init, LookupTable};
use aip_core::model::Model;
use aip_eval::{RunOptions, RunResult, StepRecord, run};
use aip_primitives::executive::{ExecConfig, Executive, Mode};

fn model() -> Model {
    aip_cell::shipped::default_model(&CellLayout::default_cell()).unwrap()
}

fn table() -> LookupTable {
    LookupTable::shipped()
}

fn go_with(cfg: ExecConfig, wcfg: WorldConfig, scenario: Vec<String>, t: &LookupTable, m: &Model) -> (RunResult, World) {
    let mut world = World::new(wcfg, scenario).unwrap();
    let exec = Executive::new(cfg, CellLayout::default_cell(), m.clone(), t.clone()).unwrap();
    let mut predict = |h: &[String]| t.predict(h, Init::MostFrequent).ok();
    let r = run(&mut world, exec, Some(&mut predict), &RunOptions::default(), |_| {}, |_, _| {});
    assert!(world.finished(), "the assembly did not finish (t = {:.0}); rejected: {:?}", world.now(), r.rejected);
    (r, world)
}

fn go(mode: Mode, scenario: Vec<String>, t: &LookupTable, m: &Model, fidelity: Fidelity) -> RunResult {
    go_with(ExecConfig { mode, ..ExecConfig::default() }, WorldConfig { fidelity, ..WorldConfig::default() }, scenario, t, m).0
}

fn world_type(label: &str) -> &'static str {
    if label == "SC" { "screw" } else { "plate" }
}

fn steps(r: &RunResult) -> Vec<&StepRecord> {
    r.out.steps.values().collect()
}

fn s_(s: &Option<String>) -> &str {
    s.as_deref().unwrap_or("-")
}

fn mean_wait(r: &RunResult, ty: &str, only_correct: bool) -> f64 {
    let w: Vec<f64> =
        steps(r).iter().filter(|s| s_(&s.recognised) == ty && (!only_correct || s.correct)).filter_map(|s| s.wait_s).collect();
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
        assert_eq!(r.out.steps.len(), 17);
        // recognition tells plate from screw; which plate is the table's guess: count the misses
        let wrong_type = steps(r).iter().filter(|s| s_(&s.recognised) != world_type(s_(&s.wanted))).count();
        assert_eq!(wrong_type, 0, "recognition gave the wrong interaction type");
        let wrong_label = steps(r).iter().filter(|s| s.wanted != s.delivered).count();
        eprintln!("parts of the right type but another label: {wrong_label} of 17");
    }
    assert!(steps(&antic).iter().all(|s| s.pretriggered));
    let right = steps(&antic).iter().filter(|s| s.correct).count();
    eprintln!("pre-triggers of the right type: {right} of 17");
    assert!(right >= 12, "a user in the table is mostly predicted right: {right} of 17");
    for (ty, paper) in aip_eval::table1::PAPER_REDUCTION {
        let (rw, aw) = (mean_wait(&reactive, ty, false), mean_wait(&antic, ty, true));
        let red = 1.0 - aw / rw;
        eprintln!("{ty}: reactive {rw:.2} s, anticipative {aw:.2} s, reduction {:.1} % (paper {:.0} %)", red * 100.0, paper * 100.0);
        assert!((red - paper).abs() <= 0.02, "{ty}: reduction {red:.3} vs the paper's {paper}");
    }
    // the executive's own reports agree with the simulation's ground truth
    for s in steps(&antic) {
        assert!((s.report_wait_s.unwrap() + s.report_requested_at.unwrap() - s.delivered_at.unwrap()).abs() < 1e-6);
        let off = s.report_requested_at.unwrap() - s.requested_at.unwrap();
        assert!(off.abs() < 0.25, "onset detected {off:.2} s off");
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
    assert_eq!(r.out.steps.len(), 17);
    let wrong: Vec<_> = steps(&r).into_iter().filter(|s| s.pretriggered && !s.correct).collect();
    assert!(!wrong.is_empty(), "expected a mismatch");
    // a mismatch costs more than reacting would have: back-off + pre-grasp + grasp + handover
    for s in &wrong {
        let ty = s_(&s.recognised);
        let reactive = if ty == "plate" { 27.0 } else { 31.0 };
        let w = s.wait_s.unwrap();
        assert!(w > reactive - 1.0, "{ty}: {w:.1} s");
    }
}

#[test]
fn a_refused_part_is_taken_back_and_the_other_type_brought() {
    // an executive that decides far too early misrecognises some reaches; the human does not
    // take a part of the wrong type, the executive backs off with it and switches
    let t = table();
    let m = model();
    let scenario = t.row(2).unwrap();
    let cfg = ExecConfig { confidence: 0.5, min_fraction: 0.0, min_samples: 1, ..ExecConfig::default() };
    let (r, _) = go_with(cfg, WorldConfig::default(), scenario, &t, &m);
    assert!(r.rejected.is_empty());
    assert_eq!(r.out.steps.len(), 17);
    for s in steps(&r) {
        assert_eq!(world_type(s_(&s.wanted)), world_type(s_(&s.delivered)), "step {}: the right type in the end", s.step);
    }
}

#[test]
fn primitives_that_cannot_reach_the_hand_fall_back_to_a_handover_at_the_observed_hand() {
    // the plate's primitive named screw and the screw's named plate (as a model trained on
    // demonstrations filed in each other's folders would be): every reach is recognised as the
    // other type, whose part is refused, and the switched part's primitive ends far from the
    // hand, so it is refused too. Before the fallback the robot held that part for ever. (With
    // the end on IK of the predicted handover point, the default, the switched part's
    // primitive ends at the hand and is taken: the next test. Here eq. (7)'s own posture.)
    let t = table();
    let m = swapped_model();
    let scenario = t.row(0).unwrap();
    let cfg = ExecConfig { mode: Mode::Reactive, handover_ik: false, ..ExecConfig::default() };
    let (r, _) = go_with(cfg, WorldConfig::default(), scenario, &t, &m);
    assert!(r.rejected.is_empty(), "{:?}", r.rejected);
    assert_eq!(r.out.steps.len(), 17);
    for s in steps(&r) {
        assert_eq!(world_type(s_(&s.wanted)), world_type(s_(&s.delivered)), "step {}: the right type in the end", s.step);
    }
    // offers per step (handover commands that end by opening the hand; revisions share an id):
    // the two primitives' and at least one placed at the hand, in some step
    let mut offers = std::collections::BTreeMap::<u32, usize>::new();
    for c in r.commands.values().filter(|c| c.purpose == aip_msgs::Purpose::Handover && c.grasp == Some(false)) {
        *offers.entry(c.step).or_default() += 1;
    }
    let most = offers.values().copied().max().unwrap_or(0);
    assert!(most >= 3, "no step needed a third offer: {offers:?}");
    // primitives/event counted them: every offer but the one taken was refused or, ending out
    // of the resting hand's reach, replaced at once by one placed at the hand; the placed ones
    // are among the offers (every step with a third offer has one), some steps placed early (the wrong type's primitive ends 6-14 cm
    // from the hand), and no step was given up (each ended with the right type in the hand)
    let mut early = 0;
    for s in steps(&r) {
        let n = offers.get(&s.step).copied().unwrap_or(0) as u32;
        assert!(
            s.refused < n.max(1) && n <= s.refused + 1 + s.placed,
            "step {}: {} refused, {} placed of {n} offers",
            s.step,
            s.refused,
            s.placed
        );
        assert!(s.placed <= n && (n < 3 || s.placed > 0), "step {}: {} placed of {n} offers", s.step, s.placed);
        assert_eq!(s.given_up, 0, "step {}", s.step);
        early += n.saturating_sub(s.refused + 1);
    }
    assert!(early > 0, "no offer was placed early");
    // the step's wait counts from the reach, as the world saw it
    for s in steps(&r) {
        let off = s.report_requested_at.unwrap() - s.requested_at.unwrap();
        assert!(off.abs() < 0.25, "step {}: onset reported {off:.2} s off", s.step);
    }
}

/// The shipped primitives with their names swapped (as a model trained on demonstrations filed
/// in each other's folders would be).
fn swapped_model() -> aip_core::model::Model {
    let mut m = model();
    let (a, b) = (m.interactions[0].name.clone(), m.interactions[1].name.clone());
    (m.interactions[0].name, m.interactions[1].name) = (b, a);
    m
}

#[test]
fn with_the_end_on_ik_of_the_predicted_handover_point_the_switched_part_reaches_the_hand() {
    // the swapped primitives again, now with the handover ending on IK of the handover point
    // the posterior predicts (the default): after the wrong type's refusal the right part,
    // though carried on the other type's primitive, ends where the observed reach says the
    // hand is, and is taken; no step needs a third offer, and the human waits less than with
    // eq. (7)'s posture
    let t = table();
    let m = swapped_model();
    let scenario = t.row(0).unwrap();
    let run = |handover_ik: bool| {
        let cfg = ExecConfig { mode: Mode::Reactive, handover_ik, ..ExecConfig::default() };
        go_with(cfg, WorldConfig::default(), scenario.clone(), &t, &m).0
    };
    let (ik, eq7) = (run(true), run(false));
    assert!(ik.rejected.is_empty(), "{:?}", ik.rejected);
    assert_eq!(ik.out.steps.len(), 17);
    let mut offers = std::collections::BTreeMap::<u32, usize>::new();
    for c in ik.commands.values().filter(|c| c.purpose == aip_msgs::Purpose::Handover && c.grasp == Some(false)) {
        *offers.entry(c.step).or_default() += 1;
    }
    for s in steps(&ik) {
        assert_eq!(world_type(s_(&s.wanted)), world_type(s_(&s.delivered)), "step {}: the right type in the end", s.step);
        let n = offers.get(&s.step).copied().unwrap_or(0);
        assert!(n <= 2, "step {}: {n} offers ({} refused, {} placed)", s.step, s.refused, s.placed);
        assert_eq!((s.given_up, s.placed), (0, 0), "step {}", s.step);
    }
    let total = |r: &RunResult| steps(r).iter().map(|s| s.wait_s.unwrap()).sum::<f64>();
    assert!(total(&ik) < total(&eq7), "waits with IK {:.1} s, without {:.1} s", total(&ik), total(&eq7));
}

/// A human who works less between requests (2 s) than the robot takes to go home after a
/// handover (5 s) reaches while it is on its way: that reach is served once the robot is home
/// (it was dropped, and the step never ended). The simulated human's patience is off, so that
/// only the executive can end the steps; the reactive robot serves each request on arrival home.
#[test]
fn a_reach_while_the_robot_goes_home_is_served_when_it_is_there() {
    let t = table();
    let m = model();
    let scenario: Vec<String> = ["FP", "SP", "SC", "SC"].map(String::from).to_vec();
    let wcfg = WorldConfig { work_time: (2.0, 2.0), patience: f64::INFINITY, ..WorldConfig::default() };
    let (r, _) = go_with(ExecConfig { mode: Mode::Reactive, ..ExecConfig::default() }, wcfg, scenario, &t, &m);
    assert!(r.rejected.is_empty(), "no command started in the past: {:?}", r.rejected);
    let waits: Vec<f64> = steps(&r).iter().map(|s| s.wait_s.unwrap()).collect();
    assert_eq!(waits.len(), 4);
    // the first request finds the robot at rest (27-31 s, Table 1's reactive waits); each later
    // one waits for the robot to get home first, at most the 5 s home move longer
    assert!(waits[0] < 32.0, "{waits:?}");
    assert!(waits[1..].iter().all(|w| (27.0..37.0).contains(w)), "{waits:?}");
    // and the executive dates those requests where they started, not when it took them
    for s in steps(&r) {
        let off = s.report_requested_at.unwrap() - s.requested_at.unwrap();
        assert!(off.abs() < 0.25, "onset detected {off:.2} s off");
    }
}
