//! The human coworker's reach towards the handover: a minimum-jerk motion of the wrist whose
//! shape, endpoint and speed differ by interaction type and vary between repetitions.

use nalgebra::Vector3;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Minimum-jerk position profile `s(τ) = 10τ³ - 15τ⁴ + 6τ⁵` for `τ ∈ [0, 1]` (clamped).
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// Derivative of [`min_jerk`] with respect to `τ`.
pub fn min_jerk_rate(tau: f64) -> f64 {
    if !(0.0..=1.0).contains(&tau) {
        return 0.0;
    }
    30.0 * tau * tau * (1.0 - tau) * (1.0 - tau)
}

/// How one interaction type's reach is distributed (cell frame, metres, seconds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachModel {
    /// Mean of the wrist's start (where the human works).
    pub start: [f64; 3],
    /// Uniform spread of the start, ± per axis.
    pub start_spread: [f64; 3],
    /// Mean of the wrist's end point (where the part is taken).
    pub end: [f64; 3],
    /// Uniform spread of the end point, ± per axis.
    pub end_spread: [f64; 3],
    /// Mean duration.
    pub duration: f64,
    /// Relative spread of the duration (± fraction).
    pub duration_spread: f64,
    /// Bulge of the path: offset added along `arc_dir` times `sin(π s)`, mean (m).
    pub arc: f64,
    /// Direction of the bulge (normalised when used).
    pub arc_dir: [f64; 3],
    /// Relative spread of the bulge (± fraction).
    pub arc_spread: f64,
}

impl ReachModel {
    /// Draws one repetition.
    pub fn sample(&self, rng: &mut impl Rng) -> Reach {
        let mut u = |m: f64, s: f64| if s > 0.0 { m + rng.random_range(-s..=s) } else { m };
        let start = Vector3::new(
            u(self.start[0], self.start_spread[0]),
            u(self.start[1], self.start_spread[1]),
            u(self.start[2], self.start_spread[2]),
        );
        let end = Vector3::new(u(self.end[0], self.end_spread[0]), u(self.end[1], self.end_spread[1]), u(self.end[2], self.end_spread[2]));
        let duration = u(self.duration, self.duration * self.duration_spread);
        let arc = u(self.arc, self.arc.abs() * self.arc_spread);
        let dir = Vector3::from(self.arc_dir);
        let arc_dir = if dir.norm() > 0.0 { dir.normalize() } else { Vector3::z() };
        Reach { start, end, duration, arc, arc_dir }
    }
}

/// One reach of the wrist.
#[derive(Debug, Clone, PartialEq)]
pub struct Reach {
    /// Start position.
    pub start: Vector3<f64>,
    /// End position.
    pub end: Vector3<f64>,
    /// Duration (s).
    pub duration: f64,
    /// Bulge amplitude (m).
    pub arc: f64,
    /// Bulge direction (unit).
    pub arc_dir: Vector3<f64>,
}

impl Reach {
    /// Wrist position `t` seconds after the reach started (held at the ends outside).
    pub fn position(&self, t: f64) -> Vector3<f64> {
        let tau = (t / self.duration).clamp(0.0, 1.0);
        let s = min_jerk(tau);
        self.start + (self.end - self.start) * s + self.arc_dir * (self.arc * (std::f64::consts::PI * s).sin())
    }

    /// The reverse motion (back to work), same timing law.
    pub fn reversed(&self) -> Reach {
        Reach { start: self.end, end: self.start, duration: self.duration, arc: self.arc, arc_dir: self.arc_dir }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn min_jerk_has_zero_velocity_at_both_ends_and_is_symmetric() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
        assert_eq!(min_jerk_rate(0.0), 0.0);
        assert_eq!(min_jerk_rate(1.0), 0.0);
        assert!((min_jerk_rate(0.5) - 1.875).abs() < 1e-15);
        // derivative matches finite differences
        let h = 1e-6;
        for tau in [0.1, 0.3, 0.77] {
            assert!(((min_jerk(tau + h) - min_jerk(tau - h)) / (2.0 * h) - min_jerk_rate(tau)).abs() < 1e-6);
        }
    }

    #[test]
    fn reaches_start_and_end_where_drawn_and_differ_by_type() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let tb = crate::task::Toolbox::default_toolbox();
        let r = tb.types["plate"].reach.sample(&mut rng);
        assert!((r.position(0.0) - r.start).norm() < 1e-12);
        assert!((r.position(r.duration) - r.end).norm() < 1e-12);
        assert!((r.position(r.duration + 5.0) - r.end).norm() < 1e-12);
        // plates bulge upward mid-way, screws sideways
        let mid = r.position(r.duration / 2.0);
        assert!(mid.z > (r.start.z + r.end.z) / 2.0 + 0.05);
        let s = tb.types["screw"].reach.sample(&mut rng);
        // screws are quicker on average; every draw is within the spread
        let (pm, sm) = (&tb.types["plate"].reach, &tb.types["screw"].reach);
        assert!(sm.duration < pm.duration);
        assert!((s.duration - sm.duration).abs() <= sm.duration * sm.duration_spread + 1e-12);
        assert!((r.duration - pm.duration).abs() <= pm.duration * pm.duration_spread + 1e-12);
        let mid = s.position(s.duration / 2.0);
        assert!(mid.y < (s.start.y + s.end.y) / 2.0 - 0.02);
    }
}
