//! How well the cell dates a reach's start: the executive's reach detector
//! ([`aip_primitives::onset::ReachDetector`]) on reaches drawn from the toolbox's reach models,
//! the hand at rest before each, the wrist stream at the mocap rate with the simulator's marker
//! noise. What `aip eval --onset-error` stands in for.

use aip_core::task::Toolbox;
use aip_primitives::onset::ReachDetector;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

/// One dated reach.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Dating {
    /// The reach's interaction type's index in the toolbox (in its order).
    pub kind: usize,
    /// True start minus dated start (s): positive when the detector dates the start early.
    pub early: f64,
    /// When the reach was noticed, after its true start (s).
    pub noticed: f64,
}

/// Dates `n` reaches (cycling over the toolbox's interaction types) as the executive does: each
/// after 2 s of rest at its start (the detector arms after 0.5 s still), sampled at `rate` Hz
/// with Gaussian marker noise of standard deviation `noise` m per axis, the true start at a
/// random time within one sample. `None` entries are reaches never detected within 4 s.
pub fn dating(toolbox: &Toolbox, n: usize, rate: f64, noise: f64, seed: u64) -> Vec<Option<Dating>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let kinds: Vec<_> = toolbox.types.values().map(|t| t.reach.clone()).collect();
    let dt = 1.0 / rate;
    (0..n)
        .map(|i| {
            let kind = i % kinds.len().max(1);
            let reach = kinds[kind].sample(&mut rng);
            let start = 2.0 + rng.random_range(0.0..dt);
            let mut d = ReachDetector::default();
            for k in 0..((6.0 * rate) as usize) {
                let t = k as f64 * dt;
                let p = if t < start { reach.start } else { reach.position(t - start) };
                let e = Vector3::new(
                    aip_arm_sim::demos::gauss(&mut rng),
                    aip_arm_sim::demos::gauss(&mut rng),
                    aip_arm_sim::demos::gauss(&mut rng),
                );
                if let Some(s) = d.push(t, p + e * noise) {
                    return (t >= start).then_some(Dating { kind, early: start - s, noticed: t - start });
                }
            }
            None
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_detector_dates_reaches_within_tens_of_milliseconds_and_never_on_rest() {
        let tb = Toolbox::default_toolbox();
        let d = dating(&tb, 60, 100.0, 0.001, 3);
        assert!(d.iter().all(|x| x.is_some()), "every reach detected after its start: {d:?}");
        let early: Vec<f64> = d.iter().flatten().map(|x| x.early).collect();
        let med = aip_core::eval::median(&early).unwrap();
        assert!(early.iter().all(|e| e.abs() < 0.1), "{early:?}");
        assert!(med.abs() < 0.05, "median {med}");
        // without noise the cube-root fit dates a minimum-jerk onset to within a sample or two
        let exact = dating(&tb, 20, 100.0, 0.0, 4);
        for x in exact.iter().flatten() {
            assert!(x.early.abs() < 0.025, "{x:?}");
        }
        // the same seed, the same reaches
        assert_eq!(dating(&tb, 5, 100.0, 0.001, 9), dating(&tb, 5, 100.0, 0.001, 9));
    }
}
