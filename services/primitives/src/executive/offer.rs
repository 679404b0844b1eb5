//! The handover trajectory (eq. 7 in the loop): the robot's trajectory of the Interaction
//! Primitive conditioned on where the human's hand is, spliced onto the motion the arm is
//! following so that a revision joins it without a jump.

use aip_core::ipromp::{HumanObservation, InteractionPrimitive};
use nalgebra::{DMatrix, Vector3};

/// The hand's position is the mean of this many of the latest wrist samples.
pub const HAND_SAMPLES: usize = 10;

/// A point of the conditioned mean must lie this far past the elapsed phase to be kept.
const PHASE_EPS: f64 = 1e-9;

/// Eq. (7): the robot's posterior-mean trajectory of `p` conditioned on the human's hand at
/// `hand` at the end of the movement (phase 1; the paper: "conditioning the confirmed IP for
/// the task on the current position of the human hand"), sampled at `k + 1` evenly spaced
/// phases: a `(k + 1) x dof` matrix.
pub fn conditioned_mean(p: &InteractionPrimitive, hand: &Vector3<f64>, k: usize) -> Option<DMatrix<f64>> {
    let d = p.duration.mean;
    let obs = HumanObservation { t: vec![d], values: DMatrix::from_fn(1, 3, |_, j| hand[j]) };
    let (_, post) = p.condition(&obs, Some(d)).ok()?;
    Some(p.robot_mean(&post, k + 1))
}

/// Ends `mean` (eq. 7's handover trajectory, one row per phase) on IK of the handover point
/// for the hand at `hand` ([`aip_cell::CellLayout::end_on_handover_point`]). Returns whether
/// it did: where IK does not converge from eq. (7)'s end posture, `mean` stays eq. (7)'s.
pub fn end_at_handover_point(layout: &aip_cell::CellLayout, ty: &str, hand: &Vector3<f64>, mean: &mut DMatrix<f64>) -> bool {
    let done = layout.end_on_handover_point(ty, hand, mean).is_some();
    if !done {
        tracing::debug!(%ty, hand = ?hand.as_slice(), "no IK of the handover point from eq. (7)'s end posture: eq. (7)'s kept");
    }
    done
}

/// The mean of the latest [`HAND_SAMPLES`] wrist samples (`None` without samples).
pub fn hand_position(buffer: &[(f64, Vector3<f64>)]) -> Option<Vector3<f64>> {
    let last: Vec<&Vector3<f64>> = buffer.iter().rev().take(HAND_SAMPLES).map(|(_, w)| w).collect();
    (!last.is_empty()).then(|| last.iter().copied().sum::<Vector3<f64>>() / last.len() as f64)
}

/// The hand's position when it is at rest: the mean of the wrist samples of the latest
/// `window` seconds before `now` when each is within `spread` (m) of it, and the buffer spans
/// the window; `None` while the hand moves (or too little is seen).
pub fn resting_hand(buffer: &[(f64, Vector3<f64>)], now: f64, window: f64, spread: f64) -> Option<Vector3<f64>> {
    let first = buffer.first()?.0;
    if first > now - window {
        return None;
    }
    let recent: Vec<&Vector3<f64>> = buffer.iter().filter(|(t, _)| *t >= now - window && *t <= now).map(|(_, w)| w).collect();
    if recent.is_empty() {
        return None;
    }
    let mean = recent.iter().copied().sum::<Vector3<f64>>() / recent.len() as f64;
    recent.iter().all(|w| (*w - mean).norm() <= spread).then_some(mean)
}

/// Splices the rest of a trajectory onto the arm's motion. `mean` holds `k + 1` postures at
/// evenly spaced phases of a motion lasting `duration` s, of which `elapsed` s are over; the
/// arm is at `from` now. Returns times (from now, starting at 0) and postures: the first is
/// `from` exactly, then the remaining points of `mean` with the offset between `from` and the
/// mean at the elapsed phase fading linearly to zero at the end, so the trajectory ends on
/// the conditioned mean. `None` when nothing is left.
pub fn splice(mean: &DMatrix<f64>, duration: f64, elapsed: f64, from: &[f64]) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
    let (rows, dof) = mean.shape();
    if rows < 2 || from.len() < dof || duration.is_nan() || duration <= 0.0 {
        return None;
    }
    let k = rows - 1;
    let z0 = (elapsed / duration).clamp(0.0, 1.0);
    let f = z0 * k as f64;
    let (i0, w) = ((f.floor() as usize).min(k - 1), f - f.floor().min((k - 1) as f64));
    let m0: Vec<f64> = (0..dof).map(|j| mean[(i0, j)] + (mean[(i0 + 1, j)] - mean[(i0, j)]) * w).collect();
    let rest: Vec<usize> = (0..=k).filter(|&i| i as f64 / k as f64 > z0 + PHASE_EPS).collect();
    let remaining = duration - elapsed;
    if rest.is_empty() || remaining <= 0.0 {
        return None;
    }
    let mut ts = vec![0.0];
    let mut qs = vec![from[..dof].to_vec()];
    for i in rest {
        let t = duration * i as f64 / k as f64 - elapsed;
        let fade = 1.0 - t / remaining;
        ts.push(t);
        qs.push((0..dof).map(|j| mean[(i, j)] + (from[j] - m0[j]) * fade).collect());
    }
    Some((ts, qs))
}

/// Keeps every posture within the joints' position limits (`limits[j]` for joint `j`), returning
/// how many values were moved. Eq. (7) extrapolates: a hand near the edge of the demonstrated
/// range can condition a posture a little past a joint's limit, which the arm would reject.
pub fn clamp_to_limits(qs: &mut [Vec<f64>], limits: &[aip_core::kinematics::Limits]) -> usize {
    let mut moved = 0;
    for q in qs.iter_mut() {
        for (v, l) in q.iter_mut().zip(limits) {
            let c = v.clamp(l.lower, l.upper);
            if c != *v {
                *v = c;
                moved += 1;
            }
        }
    }
    moved
}

/// How far (rad, the largest joint difference) a new version of a trajectory, `qs` at times
/// `ts` from now, departs from `current`, which is `elapsed` s in now.
pub fn max_departure(current: &aip_msgs::JointTrajectory, elapsed: f64, ts: &[f64], qs: &[Vec<f64>]) -> f64 {
    let idx: Vec<usize> = (0..current.joints.len()).collect();
    let mut on = vec![0.0; idx.len()];
    ts.iter().zip(qs).fold(0.0, |worst: f64, (t, q)| {
        aip_cell::trajectory::sample(current, &idx, elapsed + t, &mut on);
        q.iter().zip(&on).fold(worst, |w, (a, b)| w.max((a - b).abs()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 11 postures of 2 joints: joint 0 goes 0 → 1, joint 1 stays at 0.5.
    fn ramp() -> DMatrix<f64> {
        DMatrix::from_fn(11, 2, |i, j| if j == 0 { i as f64 / 10.0 } else { 0.5 })
    }

    #[test]
    fn from_the_start_on_the_mean_it_is_the_mean() {
        let (ts, qs) = splice(&ramp(), 2.0, 0.0, &[0.0, 0.5]).unwrap();
        assert_eq!(ts.len(), 11, "the start, then every point after phase 0");
        assert_eq!(qs[0], vec![0.0, 0.5]);
        for (i, (t, q)) in ts.iter().zip(&qs).enumerate().skip(1) {
            assert!((t - 0.2 * i as f64).abs() < 1e-12, "t {t}");
            assert!((q[0] - i as f64 / 10.0).abs() < 1e-12 && (q[1] - 0.5).abs() < 1e-12);
        }
    }

    #[test]
    fn a_revision_starts_where_the_arm_is_and_ends_on_the_mean() {
        // 0.5 s of 2 s over (phase 0.25), the arm 0.1 rad off the mean there
        let (ts, qs) = splice(&ramp(), 2.0, 0.5, &[0.35, 0.4]).unwrap();
        assert_eq!(ts[0], 0.0);
        assert_eq!(qs[0], vec![0.35, 0.4]);
        assert!(ts.windows(2).all(|w| w[1] > w[0]), "times increase: {ts:?}");
        assert!((ts.last().unwrap() - 1.5).abs() < 1e-12, "ends when the motion does");
        let end = qs.last().unwrap();
        assert!((end[0] - 1.0).abs() < 1e-12 && (end[1] - 0.5).abs() < 1e-12, "{end:?}");
        // the offset fades linearly
        let (t, q) = (ts[1], &qs[1]);
        assert!((q[1] - (0.5 - 0.1 * (1.0 - t / 1.5))).abs() < 1e-12);
    }

    #[test]
    fn nothing_is_left_at_the_end() {
        assert!(splice(&ramp(), 2.0, 2.0, &[1.0, 0.5]).is_none());
        assert!(splice(&ramp(), 2.0, 3.0, &[1.0, 0.5]).is_none());
        assert!(splice(&ramp(), 0.0, 0.0, &[1.0, 0.5]).is_none());
        assert!(splice(&ramp(), 2.0, 0.0, &[1.0]).is_none(), "too few joints");
    }

    #[test]
    fn postures_past_a_limit_are_clamped_to_it() {
        use aip_core::kinematics::Limits;
        let l = Limits { lower: -1.0, upper: 1.0, velocity: 1.0, effort: 1.0 };
        let mut qs = vec![vec![0.5, 1.2], vec![-1.5, 0.0]];
        assert_eq!(clamp_to_limits(&mut qs, &[l, l]), 2);
        assert_eq!(qs, vec![vec![0.5, 1.0], vec![-1.0, 0.0]]);
    }

    #[test]
    fn the_hand_is_the_mean_of_the_latest_samples() {
        assert_eq!(hand_position(&[]), None);
        let buf: Vec<(f64, Vector3<f64>)> = (0..30).map(|i| (i as f64, Vector3::new(i as f64, 0.0, 1.0))).collect();
        let h = hand_position(&buf).unwrap();
        assert!((h - Vector3::new(24.5, 0.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn departure_is_the_largest_joint_difference_from_the_running_trajectory_at_the_same_times() {
        let pt = |t: f64, q: Vec<f64>| aip_msgs::TrajectoryPoint { t, q, qdot: vec![] };
        let current = aip_msgs::JointTrajectory {
            joints: vec!["a".into(), "b".into()],
            points: vec![pt(0.0, vec![0.0, 0.0]), pt(2.0, vec![2.0, -2.0])],
        };
        // 0.5 s in: the same line, from where it is now
        let (ts, same) = (vec![0.0, 1.5], vec![vec![0.5, -0.5], vec![2.0, -2.0]]);
        assert!(max_departure(&current, 0.5, &ts, &same) < 1e-12);
        let moved = vec![vec![0.5, -0.5], vec![2.0, -2.3]];
        assert!((max_departure(&current, 0.5, &ts, &moved) - 0.3).abs() < 1e-12);
        // past its end the running one holds its last point
        assert!((max_departure(&current, 0.5, &[3.0], &[vec![2.1, -2.0]]) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_hand_is_at_rest_when_the_window_s_samples_stay_close_to_their_mean() {
        // 100 Hz: still at (1, 0, 0) with 1 mm jitter from 1 s on, moving before
        let buf: Vec<(f64, Vector3<f64>)> = (0..150)
            .map(|i| {
                let t = i as f64 * 0.01;
                let x = if t < 1.0 { t } else { 1.0 + if i % 2 == 0 { 0.001 } else { -0.001 } };
                (t, Vector3::new(x, 0.0, 0.0))
            })
            .collect();
        let at = |now: f64| resting_hand(&buf[..=(now * 100.0).round() as usize], now, 0.2, 0.015);
        // moving: the window reaches back into the motion (10 cm in 0.1 s)
        assert_eq!(at(1.1), None);
        let h = at(1.4).expect("at rest");
        assert!((h - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-3, "{h:?}");
        // too little seen to tell
        assert_eq!(resting_hand(&buf[140..], 1.45, 0.2, 0.015), None);
        assert_eq!(resting_hand(&[], 1.0, 0.2, 0.015), None);
    }
}
