//! A whole scenario in the simulated cell: the human asks for every part of the toolbox, the
//! (purely reactive) robot pre-grasps, grasps and hands each over on the paper's timings.

use aip_arm_sim::scripted::run_reactive;
use aip_arm_sim::world::{Event, Fidelity, PartPlace, World, WorldConfig};
use aip_cell::Timings;

const USER1: &str = "FP SP SC SC FP SC SC BP MP SC SC BP SP SC SC SC SC";

fn labels(s: &str) -> Vec<String> {
    s.split_whitespace().map(String::from).collect()
}

fn deliveries(events: &[Event]) -> Vec<(usize, String, f64, f64)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Delivered { step, label, requested_at, at, .. } => Some((*step, label.clone(), *requested_at, *at)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_whole_assembly_runs_and_every_part_is_delivered_once() {
    let cfg = WorldConfig { work_time: (3.0, 6.0), ..WorldConfig::default() };
    let mut world = World::new(cfg, labels(USER1)).unwrap();
    let events = run_reactive(&mut world, Timings::default(), 3000.0).unwrap();
    assert!(world.finished(), "scenario did not finish by t = {}", world.now());
    let d = deliveries(&events);
    assert_eq!(d.len(), 17);
    for (i, (step, label, req, at)) in d.iter().enumerate() {
        assert_eq!(*step, i);
        assert_eq!(label, &labels(USER1)[i]);
        // reactive: the human waits for the whole pre-grasp plus grasp + handover (Table 1)
        let (pre, hand) = if label == "SC" { (11.0, 20.0) } else { (10.0, 17.0) };
        let wait = at - req;
        assert!((wait - (pre + hand)).abs() < 0.01, "step {i} {label}: waited {wait:.3} s");
    }
    assert!(world.parts.iter().all(|p| p.place == PartPlace::Human), "every part ends in the human's hand");
    assert_eq!(events.iter().filter(|e| matches!(e, Event::Grasped { .. })).count(), 17);
    assert!(!events.iter().any(|e| matches!(e, Event::GraspMissed { .. })));
}

#[test]
fn kinematic_and_physics_fidelity_give_the_same_handover_timings() {
    // the first five handovers of the paper's first user, in both modes, same seed
    let scenario = labels("FP SP SC SC FP");
    let mut times = vec![];
    for fidelity in [Fidelity::Kinematic, Fidelity::Physics] {
        let cfg = WorldConfig { fidelity, work_time: (3.0, 6.0), ..WorldConfig::default() };
        let mut world = World::new(cfg, scenario.clone()).unwrap();
        let events = run_reactive(&mut world, Timings::default(), 1000.0).unwrap();
        assert!(world.finished(), "{fidelity:?} did not finish");
        times.push(deliveries(&events));
    }
    assert_eq!(times[0].len(), 5);
    for (k, p) in times[0].iter().zip(&times[1]) {
        let (dk, dp) = (k.3 - k.2, p.3 - p.2);
        eprintln!("step {}: waiting kinematic {dk:.3} s, physics {dp:.3} s", k.0);
        assert!((dk - dp).abs() < 0.25, "step {}: kinematic {dk:.3} s vs physics {dp:.3} s", k.0);
    }
}

#[test]
fn bad_scenarios_are_rejected() {
    let e = World::new(WorldConfig::default(), labels("SC FP")).err().unwrap();
    assert!(e.contains("scenario: step 1"), "{e}");
    // an empty scenario is an error, not a world that panics at its first request
    let e = World::new(WorldConfig::default(), vec![]).err().unwrap();
    assert!(e.contains("no labels"), "{e}");
}

#[test]
fn in_physics_fidelity_the_part_is_a_body_carried_by_the_hand() {
    use aip_arm_sim::scripted::ReactiveDriver;
    let cfg = WorldConfig { fidelity: Fidelity::Physics, work_time: (2.0, 3.0), ..WorldConfig::default() };
    let mut world = World::new(cfg, labels("FP")).unwrap();
    let mut driver = ReactiveDriver::new(Timings::default());
    let mut carried_steps = 0;
    let mut worst: f64 = 0.0;
    let mut offset: Option<nalgebra::Vector3<f64>> = None;
    let mut delivered = false;
    while world.now() < 60.0 && !world.finished() {
        let out = world.step();
        driver.on_step(&mut world, &out).unwrap();
        if let Some(i) = world.holding_index() {
            carried_steps += 1;
            // the plate stays where the hand closed on it, relative to the grasp frame (the
            // offset is a world-frame vector: compare it in the hand's frame)
            let r = world.layout.arm.forward(&world.arm_q()).rotation;
            let rel = r.inverse() * (world.part_position(i) - world.grasp_position());
            let o = *offset.get_or_insert(rel);
            worst = worst.max((rel - o).norm());
        }
        if out.events.iter().any(|e| matches!(e, Event::Delivered { .. })) {
            delivered = true;
            let i = world.parts.iter().position(|p| p.place == PartPlace::Human).unwrap();
            world.step();
            assert!((world.part_position(i) - world.wrist()).norm() < 0.02, "the plate is in the human's hand");
        }
    }
    assert!(delivered && driver.rejected.is_empty());
    assert!(carried_steps > 10_000, "carried for {carried_steps} steps");
    assert!(worst < 0.005, "the plate moved {worst} m in the hand");
}

#[test]
fn a_wrong_pregrasp_backs_off_to_rest_on_the_contingency_trajectory() {
    use aip_cell::HOME;
    use aip_cell::motions::{Move, back_off, motion};
    use aip_msgs::{CommandState, Purpose};
    for fidelity in [Fidelity::Kinematic, Fidelity::Physics] {
        let cfg = WorldConfig { fidelity, work_time: (30.0, 30.0), ..WorldConfig::default() };
        let mut world = World::new(cfg, labels("FP")).unwrap();
        // pre-trigger the screw (wrong: the human will want a plate)
        let pre = world.layout.pregrasp("screw").unwrap();
        let c = motion(
            &world.layout,
            Move { id: 1, purpose: Purpose::PreGrasp, step: 0, part: "SC", start: 0.0, grasp: Some(false) },
            &HOME,
            &pre,
            11.0,
        );
        assert_eq!(world.command(c).state, CommandState::Accepted);
        while world.now() < 11.5 {
            world.step();
        }
        let c = back_off(&world.layout, 2, 0, "SC", world.now(), &world.arm_q(), &Timings::default());
        assert_eq!(c.purpose, Purpose::Return);
        assert_eq!(world.command(c).state, CommandState::Accepted);
        let mut done = false;
        while world.now() < 17.0 {
            let out = world.step();
            done |= out.status.iter().any(|s| s.id == 2 && s.state == CommandState::Done);
        }
        assert!(done, "{fidelity:?}: the back-off finished in its 5 s");
        let err: f64 = world.arm_q().iter().zip(HOME).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 0.02, "{fidelity:?}: back at rest within {err} rad");
    }
}
