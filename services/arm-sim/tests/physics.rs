//! The physics arm: the multibody matches the URDF's kinematics, holds its pose under gravity,
//! tracks a commanded trajectory within the documented error, and rejects bad commands.

use aip_arm_sim::arm::Progress;
use aip_arm_sim::physics::{Gains, PhysicsArm};
use aip_cell::motions::min_jerk_trajectory;
use aip_cell::shipped::DEFAULT_URDF;
use aip_cell::{CellLayout, HOME};
use aip_msgs::{Purpose, RobotCommand};

fn start(layout: &CellLayout) -> PhysicsArm {
    let mut q0 = vec![0.0; 18];
    q0[..7].copy_from_slice(&HOME);
    PhysicsArm::new(&layout.model, DEFAULT_URDF, "link7", &q0, Gains::default(), 1e-3).unwrap()
}

#[test]
fn the_multibody_agrees_with_the_urdf_kinematics() {
    let layout = CellLayout::default_cell();
    let mut arm = start(&layout);
    // the multibody starts where it was asked to, not at its zero coordinates
    for (j, h) in HOME.iter().enumerate() {
        assert!((arm.q[j] - h).abs() < 1e-5, "joint {j} starts at {} instead of {h}", arm.q[j]);
    }
    let link7 = layout.model.chain("link7").unwrap();
    let tip = arm.tip_pose().unwrap();
    assert!((tip.translation.vector - link7.forward(&HOME).translation.vector).norm() < 1e-5);
    for k in 0..200 {
        arm.step(k as f64 * 1e-3);
    }
    let tip = arm.tip_pose().unwrap();
    let fk = link7.forward(&arm.q[..7]);
    let dp = (tip.translation.vector - fk.translation.vector).norm();
    let dr = (tip.rotation * fk.rotation.inverse()).angle();
    assert!(dp < 1e-4 && dr < 1e-3, "multibody tip vs FK of its own joints: {dp} m, {dr} rad");
}

/// A 3 s min-jerk move from `from` to the plate's pre-grasp, starting at `start`.
fn pregrasp(layout: &CellLayout, from: &[f64], start: f64) -> RobotCommand {
    let q1 = layout.pregrasp("plate").unwrap();
    RobotCommand {
        id: 1,
        revision: 0,
        purpose: Purpose::PreGrasp,
        step: 0,
        part: "FP".into(),
        start,
        trajectory: min_jerk_trajectory(&layout.arm_joints(), from, &q1, 3.0, 100.0),
        grasp: None,
    }
}

/// Holds HOME for 0.5 s, then follows a 3 s pre-grasp: (hold error, worst tracking error,
/// final error), rad.
fn hold_and_track(arm: &mut PhysicsArm, layout: &CellLayout) -> (f64, f64, f64) {
    for k in 0..500 {
        arm.step(k as f64 * 1e-3);
    }
    let hold: f64 = (0..7).map(|j| (arm.q[j] - HOME[j]).abs()).fold(0.0, f64::max);
    let q1 = layout.pregrasp("plate").unwrap();
    arm.command(pregrasp(layout, &arm.q[..7], 0.5)).unwrap();
    let mut worst: f64 = 0.0;
    let mut done = false;
    for k in 500..4500 {
        if arm.step(k as f64 * 1e-3) == Progress::Done {
            done = true;
        }
        for j in 0..7 {
            worst = worst.max((arm.q[j] - arm.q_desired[j]).abs());
        }
    }
    assert!(done);
    let end: f64 = (0..7).map(|j| (arm.q[j] - q1[j]).abs()).fold(0.0, f64::max);
    (hold, worst, end)
}

#[test]
fn the_arm_holds_its_pose_under_gravity_and_tracks_a_pregrasp() {
    let layout = CellLayout::default_cell();
    let (hold, worst, end) = hold_and_track(&mut start(&layout), &layout);
    eprintln!("hold error {hold}, tracking: worst {worst} rad, final {end} rad");
    assert!(hold < 0.02, "holding HOME under gravity: {hold} rad");
    assert!(worst < 0.03, "tracking error {worst} rad");
    assert!(end < 0.02, "final error {end} rad");
}

#[test]
fn one_solver_iteration_per_step_tracks_as_rapier_s_default_four() {
    // the default (SOLVER_ITERATIONS = 1) against rapier's own default of 4 substeps
    let layout = CellLayout::default_cell();
    let one = hold_and_track(&mut start(&layout), &layout);
    let mut arm = start(&layout);
    arm.set_solver_iterations(4);
    let four = hold_and_track(&mut arm, &layout);
    eprintln!("1 iteration {one:?}, 4 iterations {four:?}");
    for (what, a, b) in [("hold", one.0, four.0), ("worst tracking", one.1, four.1), ("final", one.2, four.2)] {
        assert!((a - b).abs() <= 0.05 * b, "{what}: {a} rad with 1 iteration, {b} with 4");
    }
}

#[test]
fn a_still_arm_skips_its_physics_and_moves_on_as_if_every_step_were_solved() {
    use aip_arm_sim::physics::PartShape;
    // the same second of holding HOME, a 3 s pre-grasp, half a second there, a plate closed
    // in the hand and 3.5 s holding it, with the still steps skipped and with every step solved
    let layout = CellLayout::default_cell();
    let (mut skip, mut every) = (start(&layout), start(&layout));
    every.set_skip_at_rest(false);
    let mut worst: f64 = 0.0;
    let mut skipped_while_holding = 0;
    let mut parts = None;
    for k in 0..8000 {
        let t = k as f64 * 1e-3;
        if k == 1000 {
            for arm in [&mut skip, &mut every] {
                arm.command(pregrasp(&layout, &HOME, 1.0)).unwrap();
            }
        }
        if k == 4500 {
            // at the pre-grasp, at rest: a plate at the hand, closed on
            let at = skip.tip_pose().unwrap().translation.vector;
            parts = Some((skip.add_part(PartShape::Plate, &at), every.add_part(PartShape::Plate, &at)));
            skip.attach(parts.unwrap().0);
            every.attach(parts.unwrap().1);
            skipped_while_holding = skip.skipped_steps();
        }
        let (a, b) = (skip.step(t), every.step(t));
        assert_eq!(a, b, "step {k}");
        for j in 0..7 {
            worst = worst.max((skip.q[j] - every.q[j]).abs()).max((skip.qdot[j] - every.qdot[j]).abs());
        }
    }
    let (pa, pb) = parts.unwrap();
    let dp = (skip.part_position(pa) - every.part_position(pb)).norm();
    eprintln!(
        "skipped {} of 8000 steps ({skipped_while_holding} before the plate), worst difference {worst:e}, plate {dp:e} m",
        skip.skipped_steps()
    );
    assert_eq!(every.skipped_steps(), 0);
    // HOME settles in about half a second, the pre-grasp in a fifth: most of each hold is
    // skipped (a plate held in the hand keeps the solver from a fixed point: those steps are
    // all solved), and neither the arm nor the plate ends anywhere else
    assert!(skipped_while_holding > 500, "{skipped_while_holding} steps skipped holding HOME and the pre-grasp");
    assert_eq!(worst, 0.0, "the joints differ by up to {worst:e}");
    assert_eq!(dp, 0.0, "the plate differs by {dp:e} m");
}
