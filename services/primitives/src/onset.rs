//! Detecting the start of the human's reach from the wrist marker stream.

use nalgebra::Vector3;

/// Detects when the wrist leaves its rest position.
///
/// The detector arms itself once the wrist has stayed within `still_radius` of one place for
/// `still_time` (that place becomes the rest position). Then a reach is detected when the
/// average of the last `window` samples is more than `threshold` from rest; its start is dated
/// back (so that the phase of the movement starts where the movement does, not where it was
/// noticed): a reach leaves rest smoothly, its displacement growing as `(t - t0)³` (the start of
/// a minimum-jerk profile, and of any movement whose velocity and acceleration start at 0), so
/// the cube root of the displacements since the hand left `start_radius` is fitted by a line
/// in time, whose zero is `t0`; it is kept between half a second before the last sample within
/// `start_radius` of rest and that sample.
#[derive(Debug, Clone)]
pub struct ReachDetector {
    /// Displacement that counts as a reach (m).
    pub threshold: f64,
    /// Displacement below which the hand is still at rest (m).
    pub start_radius: f64,
    /// Radius and duration of stillness that (re)arm the detector.
    pub still_radius: f64,
    /// See `still_radius` (s).
    pub still_time: f64,
    /// Samples averaged.
    pub window: usize,
    recent: Vec<(f64, Vector3<f64>)>,
    rest: Option<Vector3<f64>>,
    still_since: Option<(f64, Vector3<f64>, usize)>,
    last_at_rest: Option<f64>,
    /// Time and displacement of the samples since the last one at rest.
    leaving: Vec<(f64, f64)>,
}

impl Default for ReachDetector {
    fn default() -> Self {
        ReachDetector {
            threshold: 0.02,
            start_radius: 0.005,
            still_radius: 0.01,
            still_time: 0.5,
            window: 3,
            recent: vec![],
            rest: None,
            still_since: None,
            last_at_rest: None,
            leaving: vec![],
        }
    }
}

/// Samples kept while the hand leaves rest (at 100 Hz, two seconds).
const MAX_LEAVING: usize = 200;

/// While armed, the rest position follows the hand as long as it stays within `start_radius`:
/// each sample's window average moves it this fraction of the way (a running mean over about
/// 50 samples, half a second at 100 Hz). The place where the detector armed is the average of
/// its first `still_time` within `still_radius` of one place, which may still hold the slow end
/// of the movement that brought the hand there (the simulated human's return to its next
/// reach's start); a rest off by a few millimetres dates the next reach's start tens of
/// milliseconds off in either direction.
const REST_TRACKING: f64 = 0.02;

/// The zero `t0` of `d(t) ≈ c (t - t0)³`: a least-squares line through `(t, d^⅓)`. `None` with
/// fewer than two samples or no rise.
pub fn cubic_start(samples: &[(f64, f64)]) -> Option<f64> {
    if samples.len() < 2 {
        return None;
    }
    let n = samples.len() as f64;
    let (st, sy) = samples.iter().fold((0.0, 0.0), |(a, b), (t, d)| (a + t, b + d.cbrt()));
    let (mt, my) = (st / n, sy / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (t, d) in samples {
        sxy += (t - mt) * (d.cbrt() - my);
        sxx += (t - mt) * (t - mt);
    }
    let slope = sxy / sxx;
    (sxx > 0.0 && slope > 0.0 && slope.is_finite()).then(|| mt - my / slope)
}

impl ReachDetector {
    /// Feeds one sample; returns the estimated start time of a reach when one is detected.
    /// After a detection the detector disarms until the hand is still again.
    pub fn push(&mut self, t: f64, p: Vector3<f64>) -> Option<f64> {
        self.recent.push((t, p));
        if self.recent.len() > self.window {
            self.recent.remove(0);
        }
        let avg = self.recent.iter().map(|(_, p)| *p).sum::<Vector3<f64>>() / self.recent.len() as f64;
        match self.rest {
            None => {
                // wait for stillness
                match &mut self.still_since {
                    Some((t0, c, n)) if (avg - *c).norm() <= self.still_radius => {
                        *c = (*c * *n as f64 + avg) / (*n as f64 + 1.0);
                        *n += 1;
                        if t - *t0 >= self.still_time {
                            self.rest = Some(*c);
                            self.last_at_rest = Some(t);
                        }
                    }
                    _ => self.still_since = Some((t, avg, 1)),
                }
                None
            }
            Some(rest) => {
                let d = (avg - rest).norm();
                if d <= self.start_radius {
                    self.last_at_rest = Some(t);
                    self.leaving.clear();
                    self.rest = Some(rest + (avg - rest) * REST_TRACKING);
                } else if self.leaving.len() < MAX_LEAVING {
                    self.leaving.push((t, (p - rest).norm()));
                }
                if d > self.threshold {
                    let at_rest = self.last_at_rest.unwrap_or(t);
                    let start = cubic_start(&self.leaving).map_or(at_rest, |t0| t0.clamp(at_rest - 0.5, at_rest));
                    self.rest = None;
                    self.still_since = None;
                    self.leaving.clear();
                    return Some(start);
                }
                None
            }
        }
    }

    /// Is it armed (waiting for a reach)?
    pub fn armed(&self) -> bool {
        self.rest.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aip_core::task::Toolbox;
    use rand::SeedableRng;

    #[test]
    fn detects_a_reach_soon_after_it_starts_and_dates_it_back() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let kinds: Vec<_> = Toolbox::default_toolbox().types.values().map(|t| t.reach.clone()).collect();
        for kind in kinds.iter().cycle().take(40) {
            let reach = kind.sample(&mut rng);
            let mut d = ReachDetector::default();
            let start = 2.0;
            let mut found = None;
            for k in 0..400 {
                let t = k as f64 * 0.01;
                let p = if t < start { reach.start } else { reach.position(t - start) };
                let noise =
                    Vector3::new(((k * 7919) % 13) as f64 - 6.0, ((k * 104729) % 11) as f64 - 5.0, ((k * 1299709) % 9) as f64 - 4.0)
                        * 0.0002;
                if let Some(s) = d.push(t, p + noise) {
                    found = Some((t, s));
                    break;
                }
            }
            let (noticed, s) = found.expect("a reach is detected");
            assert!(noticed - start < 0.45, "noticed {:.2} s after the start", noticed - start);
            assert!((s - start).abs() < 0.1, "dated to {s:.3}, started at {start} ({} s reach)", reach.duration);
        }
    }

    #[test]
    fn the_start_of_a_cubic_rise_is_its_zero() {
        let s: Vec<(f64, f64)> = (0..10).map(|i| (1.0 + 0.01 * i as f64, 2.0 * (0.3 + 0.01 * i as f64).powi(3))).collect();
        assert!((cubic_start(&s).unwrap() - 0.7).abs() < 1e-9);
        assert_eq!(cubic_start(&s[..1]), None);
        assert_eq!(cubic_start(&[(1.0, 0.1), (2.0, 0.1)]), None, "no rise");
    }

    #[test]
    fn stays_quiet_while_the_hand_is_still_and_rearms_after_stillness() {
        let mut d = ReachDetector::default();
        let rest = Vector3::new(1.2, 0.3, 0.12);
        for k in 0..300 {
            assert!(d.push(k as f64 * 0.01, rest + Vector3::new(0.0005 * ((k % 3) as f64 - 1.0), 0.0, 0.0)).is_none());
        }
        assert!(d.armed());
        // jumps away: detected (the average of the window passes the threshold), once
        let mut hit = 0;
        for k in 0..5 {
            hit += d.push(3.0 + k as f64 * 0.01, rest + Vector3::new(0.2, 0.0, 0.0)).is_some() as usize;
        }
        assert!(hit == 1 && !d.armed());
        // not armed while moving back; armed after 0.5 s still
        for k in 0..100 {
            d.push(3.1 + k as f64 * 0.01, rest);
        }
        assert!(d.armed());
    }
}
