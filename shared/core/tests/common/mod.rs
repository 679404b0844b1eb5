//! Synthetic handover demonstrations for tests and benchmarks: a human wrist reaching with a
//! minimum-jerk profile to a goal that varies per demonstration, and a 7-joint robot whose motion
//! is a linear function of that goal (so conditioning on the human is meaningful).
#![allow(dead_code)]

use aip_core::demos::Trajectory;
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const HUMAN: [&str; 3] = ["hx", "hy", "hz"];
pub const ROBOT: [&str; 7] = ["q1", "q2", "q3", "q4", "q5", "q6", "q7"];

pub fn names(n: &[&str]) -> Vec<String> {
    n.iter().map(|s| s.to_string()).collect()
}

pub fn min_jerk(z: f64) -> f64 {
    let z = z.clamp(0.0, 1.0);
    10.0 * z.powi(3) - 15.0 * z.powi(4) + 6.0 * z.powi(5)
}

/// Which kind of reach: 0 = plate (far, high, an arc), 1 = screw (near, low, straight).
pub struct Kind {
    pub start: [f64; 3],
    pub goal: [f64; 3],
    pub goal_spread: f64,
    pub arc: f64,
    pub duration: f64,
}

pub fn kinds() -> [Kind; 2] {
    [
        Kind { start: [0.3, -0.3, 0.05], goal: [0.55, 0.1, 0.35], goal_spread: 0.06, arc: 0.12, duration: 1.6 },
        Kind { start: [0.3, -0.3, 0.05], goal: [0.45, -0.05, 0.15], goal_spread: 0.06, arc: 0.0, duration: 1.1 },
    ]
}

/// One demonstration of `kind` sampled at `hz`, with marker noise `noise` (m).
pub fn demo(kind: usize, seed: u64, hz: f64, noise: f64) -> Trajectory {
    let k = &kinds()[kind];
    let mut rng = ChaCha8Rng::seed_from_u64(seed * 2 + kind as u64);
    let goal: Vec<f64> = (0..3).map(|i| k.goal[i] + rng.random_range(-k.goal_spread..k.goal_spread)).collect();
    let dur = k.duration * rng.random_range(0.85..1.15);
    let n = (dur * hz).round() as usize + 1;
    let mut data = Vec::with_capacity(n * 10);
    let mut t = Vec::with_capacity(n);
    for i in 0..n {
        let ti = dur * i as f64 / (n - 1) as f64;
        let z = ti / dur;
        let s = min_jerk(z);
        let mut h = [0.0; 3];
        for d in 0..3 {
            h[d] = k.start[d] + (goal[d] - k.start[d]) * s + rng.random_range(-noise..=noise);
        }
        h[2] += k.arc * (std::f64::consts::PI * z).sin();
        data.extend_from_slice(&h);
        // robot joints: a rest posture moving to a goal-dependent configuration
        for j in 0..7 {
            let jf = j as f64;
            let target = 0.2 * (jf - 3.0)
                + 1.5 * (goal[0] - 0.5) * (jf * 0.7).cos()
                + 2.0 * (goal[1]) * (jf * 0.4).sin()
                + 1.2 * goal[2] * ((kind as f64) - 0.5);
            data.push(0.1 * jf + (target - 0.1 * jf) * s);
        }
        t.push(ti);
    }
    let mut columns = names(&HUMAN);
    columns.extend(names(&ROBOT));
    Trajectory { source: format!("synthetic/{kind}/{seed}.csv"), columns, t, values: DMatrix::from_row_slice(n, 10, &data) }
}

/// The final robot joints and the human goal of a demonstration.
pub fn final_robot(d: &Trajectory) -> Vec<f64> {
    let last = d.t.len() - 1;
    (3..10).map(|c| d.values[(last, c)]).collect()
}

/// A standard normal draw (Box-Muller).
pub fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
