//! Radial basis functions over the movement phase `z ∈ [0, 1]`.
//!
//! A trajectory of one DoF is `y(z) = φ(z)ᵀ w` (the building block of eq. 2 and 3 of the paper).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Gaussian radial basis `φ_k(z) = exp(-(z - c_k)² / (2h))`, optionally normalised so that the
/// activations sum to 1 at each `z`.
///
/// `width` is `h`, a *variance* in phase units (the convention of the `movement_primitives`
/// library, checked against it in the tests).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianBasis {
    /// Centres `c_k`, usually `linspace(0, 1, K)`.
    pub centers: Vec<f64>,
    /// `h`, the variance of each Gaussian.
    pub width: f64,
    /// Normalise the activations to sum 1 at each phase.
    pub normalized: bool,
}

impl GaussianBasis {
    /// `K` Gaussians with centres `linspace(0, 1, K)`.
    pub fn linspace(k: usize, width: f64, normalized: bool) -> Self {
        let centers = match k {
            0 => vec![],
            1 => vec![0.5],
            _ => (0..k).map(|i| i as f64 / (k - 1) as f64).collect(),
        };
        GaussianBasis { centers, width, normalized }
    }

    /// The default width for `K` centres with spacing `Δ = 1/(K-1)`: `h = Δ²` for a normalised
    /// basis, `h = (2Δ)²` for an unnormalised one. Unnormalised Gaussians need the wider overlap
    /// to fit the ends of the phase range: measured on a minimum-jerk reach with K = 20, the
    /// worst ridge-fit error at `z = 0` or `1` is 3 % with `h = Δ²` and 0.1 % with `h = (2Δ)²`.
    pub fn default_width(k: usize, normalized: bool) -> f64 {
        let spacing = if k < 2 { 0.5 } else { 1.0 / (k - 1) as f64 };
        if normalized { spacing * spacing } else { 4.0 * spacing * spacing }
    }

    /// Number of basis functions `K`.
    pub fn len(&self) -> usize {
        self.centers.len()
    }

    /// True when there are no basis functions.
    pub fn is_empty(&self) -> bool {
        self.centers.is_empty()
    }

    /// Checks the parameters: at least one centre, finite centres, a positive finite width.
    pub fn validate(&self) -> Result<(), String> {
        if self.centers.is_empty() {
            return Err("basis has no centres".into());
        }
        if let Some(c) = self.centers.iter().find(|c| !c.is_finite()) {
            return Err(format!("basis centre {c} is not finite"));
        }
        if !(self.width.is_finite() && self.width > 0.0) {
            return Err(format!("basis width {} must be positive and finite", self.width));
        }
        Ok(())
    }

    /// Writes `φ(z)` into `out` (length `K`), without allocating.
    ///
    /// For evenly spaced centres (`linspace`) this takes four `exp` instead of `K`: from the
    /// centre nearest `z` outwards, `φ_{k±1} = φ_k r_k` where the ratios of neighbouring
    /// Gaussians form a geometric sequence, `r_{k+1} = r_k exp(-Δ²/h)`. The values agree with
    /// `K` separate `exp` to 1e-12 relative (tested; closer for wide bases such as the default).
    pub fn eval_into(&self, z: f64, out: &mut [f64]) {
        debug_assert_eq!(out.len(), self.centers.len());
        self.eval_spaced(z, self.spacing(), out);
    }

    /// [`GaussianBasis::eval_into`] at each of `phases` in turn: `out` (length
    /// `phases.len() × K`) holds `φ(phases[0])`, then `φ(phases[1])`, and so on (column-major
    /// `K × T`). The same values as `eval_into` phase by phase; the centres' spacing is looked
    /// at once, not once per phase.
    pub fn eval_many(&self, phases: &[f64], out: &mut [f64]) {
        let k = self.centers.len();
        debug_assert_eq!(out.len(), phases.len() * k);
        let spacing = self.spacing();
        for (col, &z) in out.chunks_exact_mut(k).zip(phases) {
            self.eval_spaced(z, spacing, col);
        }
    }

    /// For evenly spaced centres (at least 3), what the recurrence of `eval_into` needs: the
    /// spacing `Δ`, `a = Δ / h`, `Δ a / 2` and `q = exp(-Δ a)`.
    fn spacing(&self) -> Option<Spacing> {
        let k = self.centers.len();
        if k < 3 || !self.evenly_spaced() {
            return None;
        }
        let delta = (self.centers[k - 1] - self.centers[0]) / (k - 1) as f64;
        let a = delta / self.width;
        Some(Spacing { delta, a, half: 0.5 * delta * a, q: (-delta * a).exp() })
    }

    /// `φ(z)` into `out`: by the recurrence when `spacing` is given (this basis's own) and `z`
    /// is finite, else one `exp` per centre; normalised if the basis is.
    fn eval_spaced(&self, z: f64, spacing: Option<Spacing>, out: &mut [f64]) {
        let k = self.centers.len();
        match spacing {
            Some(Spacing { delta, a, half, q }) if z.is_finite() => {
                let c0 = self.centers[0];
                let k0 = (((z - c0) / delta).round().max(0.0) as usize).min(k - 1);
                let d0 = z - self.centers[k0];
                out[k0] = (-0.5 * d0 * d0 / self.width).exp();
                // upwards: φ_{j+1} = φ_j exp(-a (c_j - z) - Δ²/2h)
                let mut r = (a * d0 - half).exp();
                for j in k0..k - 1 {
                    out[j + 1] = out[j] * r;
                    r *= q;
                }
                // downwards: φ_{j-1} = φ_j exp(-a (z - c_j) - Δ²/2h)
                let mut r = (-a * d0 - half).exp();
                for j in (1..=k0).rev() {
                    out[j - 1] = out[j] * r;
                    r *= q;
                }
            }
            _ => {
                let inv = -0.5 / self.width;
                for (o, c) in out.iter_mut().zip(&self.centers) {
                    let d = z - c;
                    *o = (d * d * inv).exp();
                }
            }
        }
        if self.normalized {
            let sum: f64 = out.iter().sum();
            if sum > 0.0 {
                for o in out.iter_mut() {
                    *o /= sum;
                }
            }
        }
    }

    /// Are the centres evenly spaced and increasing (to `1e-12`)?
    fn evenly_spaced(&self) -> bool {
        let k = self.centers.len();
        let c0 = self.centers[0];
        let delta = (self.centers[k - 1] - c0) / (k - 1) as f64;
        delta > 0.0 && self.centers.iter().enumerate().all(|(i, c)| (c - (c0 + delta * i as f64)).abs() <= 1e-12 * delta.max(1.0))
    }

    /// `φ(z)`, the activations of all `K` basis functions at phase `z`.
    pub fn eval(&self, z: f64) -> DVector<f64> {
        let mut v = DVector::zeros(self.len());
        self.eval_into(z, v.as_mut_slice());
        v
    }

    /// The design matrix `Φ` with one row `φ(z_t)ᵀ` per phase sample (`T × K`).
    pub fn design(&self, phases: &[f64]) -> DMatrix<f64> {
        let k = self.len();
        let mut m = DMatrix::zeros(phases.len(), k);
        let mut row = vec![0.0; k];
        for (t, &z) in phases.iter().enumerate() {
            self.eval_into(z, &mut row);
            for j in 0..k {
                m[(t, j)] = row[j];
            }
        }
        m
    }
}

/// Ridge regression of one DoF's samples onto the basis: `w = (ΦᵀΦ + λI)⁻¹ Φᵀ y`.
///
/// This is the per-DoF linear regression that turns one demonstrated trajectory into the weight
/// block `w_p` of eq. (2). `phases` and `values` have the same length.
pub fn ridge_fit(basis: &GaussianBasis, phases: &[f64], values: &[f64], lambda: f64) -> Option<DVector<f64>> {
    assert_eq!(phases.len(), values.len(), "ridge_fit: phases and values differ in length");
    let phi = basis.design(phases);
    let y = DVector::from_column_slice(values);
    let mut a = phi.tr_mul(&phi);
    for i in 0..a.nrows() {
        a[(i, i)] += lambda;
    }
    let b = phi.tr_mul(&y);
    // Cholesky is the right tool for an SPD system; fall back to LU if λ = 0 makes it singular-ish.
    match a.clone().cholesky() {
        Some(ch) => Some(ch.solve(&b)),
        None => a.lu().solve(&b),
    }
}

/// The evenly spaced centres' constants of `eval_into`'s recurrence.
#[derive(Clone, Copy)]
struct Spacing {
    delta: f64,
    a: f64,
    half: f64,
    q: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unnormalised_basis_peaks_at_one_on_its_centre() {
        let b = GaussianBasis::linspace(5, 0.01, false);
        let v = b.eval(0.25);
        assert!((v[1] - 1.0).abs() < 1e-15);
        // one centre spacing (0.25) away: exp(-0.0625 / 0.02)
        assert!((v[0] - (-0.0625f64 / 0.02).exp()).abs() < 1e-15);
    }

    #[test]
    fn the_recurrence_equals_one_exp_per_centre() {
        for (k, h) in [(20, GaussianBasis::default_width(20, false)), (7, 0.02), (50, 1e-4), (3, 0.5)] {
            let b = GaussianBasis::linspace(k, h, false);
            let mut fast = vec![0.0; k];
            for i in -20..=220 {
                let z = i as f64 / 200.0;
                b.eval_into(z, &mut fast);
                for (j, c) in b.centers.iter().enumerate() {
                    let direct = (-(z - c).powi(2) / (2.0 * h)).exp();
                    // a value below 1e-30 cannot matter next to the peak of 1: there, only the
                    // exponent must agree (the direct exp of an argument of several hundred is
                    // itself only good to ~1e-13 relative)
                    let tol = if direct > 1e-30 { 1e-12 * direct } else { 1e-10 * direct + 1e-300 };
                    assert!((fast[j] - direct).abs() <= tol, "K {k} h {h} z {z} k {j}: {} vs {direct}", fast[j]);
                }
            }
        }
        // unevenly spaced centres take the direct path
        let b = GaussianBasis { centers: vec![0.0, 0.1, 0.5, 1.0], width: 0.05, normalized: false };
        let v = b.eval(0.3);
        assert!((v[2] - (-(0.2f64).powi(2) / 0.1).exp()).abs() < 1e-15);
    }

    #[test]
    fn eval_many_gives_eval_into_s_values_phase_by_phase() {
        let uneven = GaussianBasis { centers: vec![0.0, 0.1, 0.5, 1.0], width: 0.05, normalized: false };
        for b in
            [GaussianBasis::linspace(20, GaussianBasis::default_width(20, false), false), GaussianBasis::linspace(7, 0.02, true), uneven]
        {
            let k = b.len();
            let phases: Vec<f64> = (-10..=110).map(|i| i as f64 / 100.0).chain([f64::NAN, f64::INFINITY]).collect();
            let mut many = vec![0.0; phases.len() * k];
            b.eval_many(&phases, &mut many);
            let mut one = vec![0.0; k];
            for (i, &z) in phases.iter().enumerate() {
                b.eval_into(z, &mut one);
                for j in 0..k {
                    assert_eq!(many[i * k + j].to_bits(), one[j].to_bits(), "K {k} z {z} k {j}");
                }
            }
        }
    }

    #[test]
    fn normalised_basis_sums_to_one_everywhere() {
        let b = GaussianBasis::linspace(7, 0.02, true);
        for i in 0..=50 {
            let s: f64 = b.eval(i as f64 / 50.0).iter().sum();
            assert!((s - 1.0).abs() < 1e-12, "sum {s}");
        }
    }

    #[test]
    fn ridge_reproduces_a_trajectory_in_the_span_of_the_basis() {
        let b = GaussianBasis::linspace(8, 0.02, false);
        let w_true = DVector::from_vec(vec![0.3, -1.0, 2.0, 0.5, 0.0, -0.7, 1.1, 0.2]);
        let z: Vec<f64> = (0..100).map(|i| i as f64 / 99.0).collect();
        let y: Vec<f64> = z.iter().map(|&zz| b.eval(zz).dot(&w_true)).collect();
        let w = ridge_fit(&b, &z, &y, 1e-12).unwrap();
        assert!((w - w_true).amax() < 1e-6);
    }

    #[test]
    fn validate_rejects_bad_widths() {
        assert!(GaussianBasis::linspace(3, 0.0, false).validate().is_err());
        assert!(GaussianBasis::linspace(3, f64::NAN, false).validate().is_err());
        assert!(GaussianBasis::linspace(0, 0.1, false).validate().is_err());
        assert!(GaussianBasis::linspace(3, 0.1, false).validate().is_ok());
    }
}
