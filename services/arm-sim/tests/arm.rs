//! The kinematic arm: tracking, and rejection of commands that violate limits or hold NaN.

use aip_arm_sim::arm::{KinematicArm, Progress};
use aip_cell::motions::min_jerk_trajectory;
use aip_cell::{CellLayout, HOME};
use aip_msgs::{Purpose, RobotCommand};

fn cmd(traj: aip_msgs::JointTrajectory, start: f64) -> RobotCommand {
    RobotCommand { id: 1, revision: 0, purpose: Purpose::PreGrasp, step: 0, part: "FP".into(), start, trajectory: traj, grasp: None }
}

fn arm_at_home(layout: &CellLayout) -> KinematicArm {
    let mut q0 = vec![0.0; 18];
    q0[..7].copy_from_slice(&HOME);
    KinematicArm::new(&layout.model, Some(&q0))
}

#[test]
fn the_kinematic_arm_follows_a_pregrasp_exactly() {
    let layout = CellLayout::default_cell();
    let q1 = layout.pregrasp("plate").unwrap();
    let traj = min_jerk_trajectory(&layout.arm_joints(), &HOME, &q1, 10.0, 50.0);
    let mut arm = arm_at_home(&layout);
    arm.command(cmd(traj.clone(), 2.0)).unwrap();
    let mut done_at = None;
    for k in 0..=13_000 {
        let now = k as f64 * 1e-3;
        if let Progress::Done = arm.step(now, 1e-3) {
            done_at = Some(now);
        }
        if (now - 7.0).abs() < 1e-9 {
            // mid-way: exactly the min-jerk profile
            let s = aip_core::human::min_jerk(0.5);
            for j in 0..7 {
                assert!((arm.q[j] - (HOME[j] + (q1[j] - HOME[j]) * s)).abs() < 1e-3);
            }
        }
    }
    assert!((done_at.unwrap() - 12.0).abs() < 1.5e-3);
    for (j, q) in q1.iter().enumerate() {
        assert!((arm.q[j] - q).abs() < 1e-12);
    }
    // the hand is above the plate station, fingers down
    let p = layout.arm.forward(&arm.q[..7]).translation.vector;
    let st = layout.toolbox.stations["plate"];
    assert!((p.x - st[0]).abs() < 1e-3 && (p.y - st[1]).abs() < 1e-3 && (p.z - st[2] - 0.12).abs() < 1e-3, "{p}");
}

#[test]
fn limit_violating_and_nan_commands_are_rejected_and_the_arm_holds_its_pose() {
    let layout = CellLayout::default_cell();
    let joints = layout.arm_joints();
    let mut arm = arm_at_home(&layout);
    let before = arm.q.clone();
    // beyond the position limit of a2 (±120°)
    let mut far = HOME;
    far[1] = 2.5;
    let e = arm.command(cmd(min_jerk_trajectory(&joints, &HOME, &far, 10.0, 50.0), 0.0)).unwrap_err();
    assert!(e.contains("lwr_a2") && e.contains("outside its limits"), "{e}");
    // too fast: 1 rad in 0.2 s on a1
    let mut quick = HOME;
    quick[0] = 1.0;
    let e = arm.command(cmd(min_jerk_trajectory(&joints, &HOME, &quick, 0.2, 50.0), 0.0)).unwrap_err();
    assert!(e.contains("lwr_a1") && e.contains("velocity"), "{e}");
    // NaN
    let mut t = min_jerk_trajectory(&joints, &HOME, &HOME, 1.0, 10.0);
    t.points[3].q[4] = f64::NAN;
    let e = arm.command(cmd(t, 0.0)).unwrap_err();
    assert!(e.contains("point 3") && e.contains("NaN"), "{e}");
    // unknown joint, time going back, not starting at the current pose
    let mut t = min_jerk_trajectory(&joints, &HOME, &HOME, 1.0, 10.0);
    t.joints[0] = "elbow".into();
    assert!(arm.command(cmd(t, 0.0)).unwrap_err().contains("unknown joint \"elbow\""));
    let mut t = min_jerk_trajectory(&joints, &HOME, &HOME, 1.0, 10.0);
    t.points[5].t = 0.1;
    assert!(arm.command(cmd(t, 0.0)).unwrap_err().contains("does not increase"));
    let mut off = HOME;
    off[2] = 0.5;
    assert!(
        arm.command(cmd(min_jerk_trajectory(&joints, &off, &off, 1.0, 10.0), 0.0)).unwrap_err().contains("away from the current position")
    );
    // a start that is not a time near the arm's clock: it would never begin nor end
    for start in [f64::NAN, f64::INFINITY, 1e300] {
        let e = arm.command(cmd(min_jerk_trajectory(&joints, &HOME, &HOME, 1.0, 10.0), start)).unwrap_err();
        assert!(e.contains("start"), "{start}: {e}");
    }
    // nothing moved
    for k in 0..100 {
        assert_eq!(arm.step(k as f64 * 1e-3, 1e-3), Progress::Idle);
    }
    assert_eq!(arm.q, before);
}
