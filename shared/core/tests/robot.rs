//! Kinematics on the shipped arm + hand URDF.

use aip_core::kinematics::{IkOptions, RobotModel};
use nalgebra::Vector3;
use std::path::Path;

fn model() -> RobotModel {
    RobotModel::from_urdf_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/lwr4_hand.urdf")).unwrap()
}

#[test]
fn the_arm_and_hand_load_with_seven_arm_and_eleven_hand_joints() {
    let m = model();
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    assert_eq!(m.movable_joints().len(), 18);
    let arm = m.chain("link7").unwrap();
    assert_eq!(arm.joint_names(), (1..=7).map(|i| format!("lwr_a{i}")).collect::<Vec<_>>());
    // the thumb has opposition + two flexions; the fingers two joints each
    assert_eq!(m.chain("thumb_distal").unwrap().dof(), 10);
    assert_eq!(m.chain("index_distal").unwrap().dof(), 9);
    // LWR 4 segment lengths: 0.3105 + 0.4 + 0.39 + 0.078 to the flange, stretched upright at q = 0
    let p = arm.forward(&[0.0; 7]).translation.vector;
    assert!((p - Vector3::new(0.0, 0.0, 0.3105 + 0.4 + 0.39 + 0.078)).norm() < 1e-12, "{p}");
}

#[test]
fn jacobian_of_the_arm_matches_finite_differences() {
    let m = model();
    let c = m.chain("grasp_frame").unwrap();
    let q = [0.3, -0.7, 0.2, 1.1, -0.4, 0.6, 0.1];
    let j = c.jacobian(&q);
    let h = 1e-7;
    for k in 0..7 {
        let mut qp = q;
        qp[k] += h;
        let (a, b) = (c.forward(&q), c.forward(&qp));
        let dp = (b.translation.vector - a.translation.vector) / h;
        let dr = (b.rotation * a.rotation.inverse()).scaled_axis() / h;
        for r in 0..3 {
            assert!((j[(r, k)] - dp[r]).abs() < 1e-5, "linear {r},{k}");
            assert!((j[(3 + r, k)] - dr[r]).abs() < 1e-5, "angular {r},{k}");
        }
    }
}

#[test]
fn ik_reaches_handover_poses_within_limits() {
    let m = model();
    let c = m.chain("grasp_frame").unwrap();
    let lim = c.limits();
    let q0 = [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0];
    for (i, qt) in [[0.4, 0.6, 0.1, -1.0, 0.2, 0.9, 0.0], [-0.5, 0.9, -0.3, -0.6, 0.1, 0.5, 0.4], [1.0, 0.3, 0.5, -1.5, -0.3, 1.0, -0.2]]
        .iter()
        .enumerate()
    {
        let target = c.forward(qt);
        // position only
        let s = c.inverse(&target.translation.vector, None, &q0, &IkOptions::default());
        assert!(s.converged, "case {i}: {s:?}");
        assert!((c.forward(s.q.as_slice()).translation.vector - target.translation.vector).norm() < 1e-4);
        // position and orientation
        let s = c.inverse(&target.translation.vector, Some(&target.rotation), &q0, &IkOptions::default());
        assert!(s.converged, "case {i} with orientation: {s:?}");
        for (v, l) in s.q.iter().zip(&lim) {
            assert!(*v >= l.lower && *v <= l.upper);
        }
    }
}
