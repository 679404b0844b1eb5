//! Probabilistic Movement Primitives over stacked weights: the maths of eq. (2), (3), (5) and (7).
//!
//! Weights are stacked dof-major: the weight of DoF `d` and basis function `k` is at index
//! `d * K + k`, and in an Interaction ProMP the human DoFs come first (eq. 2).
//!
//! Two implementations of the Gaussian algebra live here:
//! - the *dense* functions ([`observation_matrix`], [`log_likelihood_dense`], [`condition_dense`])
//!   spell eq. (5) and (7) literally with a full `Hᵀ`; they are the reference;
//! - [`LowRankGaussian`] factors the prior `Σ_w = F Fᵀ` once and exploits that `Hᵀ` has `K`
//!   non-zeros per row, so that recognition and conditioning cost `O(n r K + n r²)` for `n`
//!   observed values and a factor of rank `r` (at most the number of demonstrations), instead of
//!   `O(n² D_w + n³)`. Tests check both give the same numbers.

use crate::basis::GaussianBasis;
use nalgebra::{DMatrix, DVector};

pub(crate) const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Observed values of some DoFs at some phases (not necessarily a prefix, not necessarily evenly
/// spaced): `values[(i, j)]` is DoF `dofs[j]` at phase `phases[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Phase of each observed sample.
    pub phases: Vec<f64>,
    /// Indices (into the stacked DoFs) of the observed DoFs, the columns of `values`.
    pub dofs: Vec<usize>,
    /// One row per sample, one column per observed DoF.
    pub values: DMatrix<f64>,
}

impl Observation {
    /// An observation with no samples yet of the given DoFs.
    pub fn empty(dofs: Vec<usize>) -> Self {
        let p = dofs.len();
        Observation { phases: vec![], dofs, values: DMatrix::zeros(0, p) }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.phases.len()
    }

    /// True when nothing was observed.
    pub fn is_empty(&self) -> bool {
        self.phases.is_empty()
    }

    /// The observations stacked sample-major, `y = [y_1(z_1) .. y_P(z_1), y_1(z_2), ..]`.
    pub fn stacked(&self) -> DVector<f64> {
        let (m, p) = self.values.shape();
        DVector::from_fn(m * p, |r, _| self.values[(r / p, r % p)])
    }
}

/// Eq. (2): the stacked weight vector of one demonstration, one ridge fit per DoF.
///
/// `trajectory` has one row per sample (at `phases`) and one column per DoF, human DoFs first.
pub fn stack_weights(basis: &GaussianBasis, phases: &[f64], trajectory: &DMatrix<f64>, ridge: f64) -> Option<DVector<f64>> {
    let k = basis.len();
    let dofs = trajectory.ncols();
    let mut w = DVector::zeros(dofs * k);
    for d in 0..dofs {
        let col: Vec<f64> = trajectory.column(d).iter().copied().collect();
        let wd = crate::basis::ridge_fit(basis, phases, &col, ridge)?;
        w.rows_mut(d * k, k).copy_from(&wd);
    }
    Some(w)
}

/// Eq. (3): mean and (unbiased, `1/(D-1)`) covariance of the demonstrations' weight vectors.
/// With a single demonstration the covariance is zero.
pub fn weight_statistics(weights: &[DVector<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    assert!(!weights.is_empty(), "weight_statistics needs at least one demonstration");
    let n = weights[0].len();
    let d = weights.len() as f64;
    let mut mean = DVector::zeros(n);
    for w in weights {
        mean += w;
    }
    mean /= d;
    let mut cov = DMatrix::zeros(n, n);
    if weights.len() > 1 {
        for w in weights {
            let c = w - &mean;
            cov.ger(1.0, &c, &c, 1.0);
        }
        cov /= d - 1.0;
    }
    (mean, cov)
}

/// Eq. (3) at one phase: the mean (per DoF) and covariance (DoF × DoF) of the trajectories of the
/// given DoFs at phase `z`, under weights `N(mean, cov)`.
pub fn trajectory_moments(
    basis: &GaussianBasis,
    mean: &DVector<f64>,
    cov: &DMatrix<f64>,
    dofs: &[usize],
    z: f64,
) -> (DVector<f64>, DMatrix<f64>) {
    let ht = observation_matrix(basis, mean.len() / basis.len(), dofs, &[z]);
    (&ht * mean, &ht * cov * ht.transpose())
}

/// `Hᵀ` of eq. (5) and (7), dense: one row per (sample, observed DoF), sample-major, with `φ(z_i)ᵀ`
/// placed in the block of that DoF. `total_dofs` is the number of stacked DoFs (human + robot).
pub fn observation_matrix(basis: &GaussianBasis, total_dofs: usize, dofs: &[usize], phases: &[f64]) -> DMatrix<f64> {
    let k = basis.len();
    let p = dofs.len();
    let mut ht = DMatrix::zeros(phases.len() * p, total_dofs * k);
    let mut phi = vec![0.0; k];
    for (i, &z) in phases.iter().enumerate() {
        basis.eval_into(z, &mut phi);
        for (j, &d) in dofs.iter().enumerate() {
            for (kk, v) in phi.iter().enumerate() {
                ht[(i * p + j, d * k + kk)] = *v;
            }
        }
    }
    ht
}

/// Eq. (5), dense reference: `log N(y | Hᵀ μ_w, Hᵀ Σ_w H + σ² I)`.
pub fn log_likelihood_dense(mean: &DVector<f64>, cov: &DMatrix<f64>, ht: &DMatrix<f64>, y: &DVector<f64>, noise_var: f64) -> Option<f64> {
    let n = y.len();
    let s = ht * cov * ht.transpose() + DMatrix::identity(n, n) * noise_var;
    let ch = s.cholesky()?;
    let r = y - ht * mean;
    let alpha = ch.solve(&r);
    let logdet: f64 = 2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    Some(-0.5 * (n as f64 * LN_2PI + logdet + r.dot(&alpha)))
}

/// Eq. (7), dense and literal: `K = Σ_w H (Σ_y + Hᵀ Σ_w H)⁻¹`, `μ⁺ = μ_w + K (y - Hᵀ μ_w)`,
/// `Σ⁺ = Σ_w - K Hᵀ Σ_w`, with `Σ_y = σ² I`.
pub fn condition_dense(
    mean: &DVector<f64>,
    cov: &DMatrix<f64>,
    ht: &DMatrix<f64>,
    y: &DVector<f64>,
    noise_var: f64,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let n = y.len();
    let hs = ht * cov; // Hᵀ Σ_w
    let s = &hs * ht.transpose() + DMatrix::identity(n, n) * noise_var;
    let ch = s.cholesky()?;
    // Kᵀ = S⁻¹ Hᵀ Σ_w (S and Σ_w symmetric)
    let kt = ch.solve(&hs);
    let r = y - ht * mean;
    let mean_post = mean + kt.tr_mul(&r);
    let mut cov_post = cov - kt.tr_mul(&hs);
    symmetrize(&mut cov_post);
    Some((mean_post, cov_post))
}

/// Makes a square matrix exactly symmetric (averages it with its transpose).
pub fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// Differential entropy of a Gaussian with covariance `cov` (natural log), `½ log det(2πe Σ)`.
/// `None` when `cov` is not positive definite.
pub fn gaussian_entropy(cov: &DMatrix<f64>) -> Option<f64> {
    let n = cov.nrows() as f64;
    let ch = cov.clone().cholesky()?;
    let logdet: f64 = 2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    Some(0.5 * (n * (1.0 + LN_2PI) + logdet))
}

/// A Gaussian over stacked weights whose covariance is held as a factor, `Σ_w = F Fᵀ`.
///
/// `F` is `D_w × r`. For a covariance estimated from `D` demonstrations `r ≤ D - 1`, which is what
/// makes recognition and conditioning fast (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct LowRankGaussian {
    /// `μ_w`.
    pub mean: DVector<f64>,
    /// `F` with `Σ_w = F Fᵀ`.
    pub factor: DMatrix<f64>,
    /// Number of basis functions per DoF.
    pub k: usize,
    /// `F` row-major, for the inner loops (row `i` is `factor_rows[i * r..(i + 1) * r]`).
    factor_rows: Vec<f64>,
}

impl LowRankGaussian {
    /// Factors a symmetric PSD covariance by its eigen-decomposition, keeping the directions whose
    /// eigenvalue exceeds `rel_tol` times the largest (`1e-12` keeps everything that matters in
    /// double precision). Fails if `cov` has a clearly negative eigenvalue or a non-finite entry.
    pub fn from_covariance(mean: DVector<f64>, cov: &DMatrix<f64>, k: usize, rel_tol: f64) -> Result<Self, String> {
        let n = mean.len();
        if cov.shape() != (n, n) {
            return Err(format!("covariance is {}x{}, the mean has {} entries", cov.nrows(), cov.ncols(), n));
        }
        if k == 0 || !n.is_multiple_of(k) {
            return Err(format!("{n} weights are not a whole number of DoFs of {k} basis functions"));
        }
        if cov.iter().any(|v| !v.is_finite()) || mean.iter().any(|v| !v.is_finite()) {
            return Err("mean or covariance has a non-finite entry".into());
        }
        let asym = (cov - cov.transpose()).amax();
        let scale = cov.amax().max(f64::MIN_POSITIVE);
        if asym > 1e-9 * scale {
            return Err(format!("covariance is not symmetric (largest asymmetry {asym:e})"));
        }
        let mut c = cov.clone();
        symmetrize(&mut c);
        let eig = c.symmetric_eigen();
        let lmax = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
        let lmin = eig.eigenvalues.iter().cloned().fold(f64::INFINITY, f64::min);
        if lmin < -1e-8 * lmax.max(f64::MIN_POSITIVE) {
            return Err(format!("covariance is not positive semi-definite (eigenvalue {lmin:e})"));
        }
        let keep: Vec<usize> = (0..n).filter(|&i| eig.eigenvalues[i] > rel_tol * lmax && lmax > 0.0).collect();
        let mut f = DMatrix::zeros(n, keep.len());
        for (j, &i) in keep.iter().enumerate() {
            let s = eig.eigenvalues[i].sqrt();
            f.set_column(j, &(eig.eigenvectors.column(i) * s));
        }
        let factor_rows = row_major(&f);
        Ok(LowRankGaussian { mean, factor: f, k, factor_rows })
    }

    /// `F` row-major: row `i` (weight `i`) is `[i * r..(i + 1) * r]`.
    pub(crate) fn factor_row_major(&self) -> &[f64] {
        &self.factor_rows
    }

    /// Rank `r` of the factor.
    pub fn rank(&self) -> usize {
        self.factor.ncols()
    }

    /// Number of stacked DoFs.
    pub fn dofs(&self) -> usize {
        self.mean.len() / self.k
    }

    /// `Σ_w = F Fᵀ`, materialised.
    pub fn covariance(&self) -> DMatrix<f64> {
        &self.factor * self.factor.transpose()
    }

    /// Row `φ(z)ᵀ F[block d]` of `G = Hᵀ F` into `out` (length `r`), and `φ(z)ᵀ μ[block d]`.
    #[inline(always)]
    fn projected_row(&self, phi: &[f64], d: usize, out: &mut [f64]) -> f64 {
        let k = self.k;
        let r = self.rank();
        out.iter_mut().for_each(|v| *v = 0.0);
        let m = dot4(phi, &self.mean.as_slice()[d * k..(d + 1) * k]);
        for (kk, &p) in phi.iter().enumerate() {
            let row = d * k + kk;
            if p == 0.0 {
                continue;
            }
            for (o, f) in out.iter_mut().zip(&self.factor_rows[row * r..(row + 1) * r]) {
                *o += p * f;
            }
        }
        m
    }

    /// `G = Hᵀ F` (`n × r`) and the residual `y - Hᵀ μ_w` for an observation, using the block
    /// structure of `Hᵀ`: the definition [`LowRankGaussian::observed_statistics`] is tested
    /// against.
    #[cfg(test)]
    pub(crate) fn project(&self, basis: &GaussianBasis, obs: &Observation) -> (DMatrix<f64>, DVector<f64>) {
        let p = obs.dofs.len();
        let n = obs.len() * p;
        let r = self.rank();
        let mut g = DMatrix::zeros(n, r);
        let mut res = DVector::zeros(n);
        let mut phi = vec![0.0; self.k];
        let mut row = vec![0.0; r];
        for (i, &z) in obs.phases.iter().enumerate() {
            basis.eval_into(z, &mut phi);
            for (j, &d) in obs.dofs.iter().enumerate() {
                let m = self.projected_row(&phi, d, &mut row);
                let idx = i * p + j;
                for c in 0..r {
                    g[(idx, c)] = row[c];
                }
                res[idx] = obs.values[(i, j)] - m;
            }
        }
        (g, res)
    }

    /// Eq. (5): `log N(y | Hᵀ μ_w, Hᵀ Σ_w H + σ² I)` via the matrix determinant lemma and
    /// Woodbury's identity on `Σ_w = F Fᵀ`.
    pub fn log_likelihood(&self, basis: &GaussianBasis, obs: &Observation, noise_var: f64) -> Option<f64> {
        self.condition_with_likelihood(basis, obs, noise_var).map(|(l, _)| l)
    }

    /// Eq. (7): the posterior over weights after `obs`, in closed form.
    pub fn condition(&self, basis: &GaussianBasis, obs: &Observation, noise_var: f64) -> Option<LatentPosterior> {
        self.condition_with_likelihood(basis, obs, noise_var).map(|(_, p)| p)
    }

    /// The sufficient statistics of an observation for eq. (5) and (7): `GᵀG`, `Gᵀr`, `rᵀr` and
    /// the number of values, where `G = Hᵀ F` and `r = y - Hᵀ μ_w`.
    ///
    /// By DoF, as matrix products: every observed DoF is seen at the same phases, so with `Φ` the
    /// basis at the observed phases (samples × K) and `F_d`, `μ_d` the factor's and the mean's
    /// rows of DoF `d`, DoF `d`'s rows of `G` are `G_d = Φ F_d` and its residuals
    /// `r_d = y_d - Φ μ_d`; `GᵀG = Σ_d G_dᵀ G_d`, `Gᵀr = Σ_d G_dᵀ r_d`. Keeping the Gram form
    /// `G_dᵀ G_d` matters: `F_dᵀ (ΦᵀΦ) F_d` takes fewer multiplications but, with the small `σ²`
    /// of a calibrated model, `Λ = I + GᵀG / σ²` is ill-conditioned and that route moved the
    /// posterior mean by 5e-8 (the Gram form and the sample-by-sample update agree to 2e-12).
    pub fn observed_statistics(&self, basis: &GaussianBasis, obs: &Observation) -> ObservedStatistics {
        let k = self.k;
        let r = self.rank();
        let s = obs.len();
        let mut phis = vec![0.0; s * k];
        basis.eval_many(&obs.phases, &mut phis);
        // Φᵀ (K × samples, column i the basis at sample i) and Φ; the products below go to
        // nalgebra's gemm (matrixmultiply, which picks AVX2 / FMA kernels at run time)
        let phit = DMatrix::from_vec(k, s, phis);
        let phi = phit.transpose();
        let nd = obs.dofs.len();
        let mut g = DMatrix::zeros(s * nd, r);
        let mut res = DVector::zeros(s * nd);
        for (j, &d) in obs.dofs.iter().enumerate() {
            let mu = self.mean.rows(d * k, k);
            // r_d = y_d - Φ μ_d
            let mut rd = res.rows_mut(j * s, s);
            rd.copy_from(&obs.values.column(j));
            rd.gemv(-1.0, &phi, &mu, 1.0);
            // G_d = Φ F_d (samples × r): DoF d's rows of G
            g.rows_mut(j * s, s).gemm(1.0, &phi, &self.factor.rows(d * k, k), 0.0);
        }
        // GᵀG and Gᵀr over every DoF's rows at once: one product each
        let gt = g.transpose();
        let gtg = &gt * &g;
        let gtr = &gt * &res;
        ObservedStatistics { gtg, gtr, rr: res.norm_squared(), n: s * nd }
    }

    /// Eq. (5) and (7) together; they share all the expensive work.
    ///
    /// With `G = Hᵀ F`, `r = y - Hᵀ μ_w` and `Λ = I + Gᵀ G / σ²`:
    /// `log|S| = n log σ² + log|Λ|`, `rᵀ S⁻¹ r = (rᵀ r - bᵀ Λ⁻¹ b / σ²) / σ²` with `b = Gᵀ r`, and the
    /// posterior is `w = μ_w + F z`, `z ~ N(Λ⁻¹ b / σ², Λ⁻¹)`.
    pub fn condition_with_likelihood(&self, basis: &GaussianBasis, obs: &Observation, noise_var: f64) -> Option<(f64, LatentPosterior)> {
        if noise_var.is_nan() || noise_var <= 0.0 {
            return None;
        }
        let ObservedStatistics { gtg, gtr: b, rr, n } = self.observed_statistics(basis, obs);
        let r = self.rank();
        let mut lambda = gtg / noise_var;
        for i in 0..r {
            lambda[(i, i)] += 1.0;
        }
        let ch = lambda.cholesky()?;
        let l = ch.l_dirty();
        let logdet_lambda: f64 = 2.0 * (0..r).map(|i| l[(i, i)].ln()).sum::<f64>();
        let cov = inverse_from_cholesky(l);
        // Λ⁻¹ b by the factor, not by the inverse: with a small σ² Λ is ill-conditioned and the
        // triangular solves are the backward-stable route
        let lb = ch.solve(&b);
        let logdet = n as f64 * noise_var.ln() + logdet_lambda;
        let quad = (rr - b.dot(&lb) / noise_var) / noise_var;
        let ll = -0.5 * (n as f64 * LN_2PI + logdet + quad);
        let post = LatentPosterior { mean: lb / noise_var, cov, log_likelihood: ll, observed: n };
        Some((ll, post))
    }

    /// The prior as a latent posterior with no observation (`z ~ N(0, I)`).
    pub fn prior_latent(&self) -> LatentPosterior {
        let r = self.rank();
        LatentPosterior { mean: DVector::zeros(r), cov: DMatrix::identity(r, r), log_likelihood: 0.0, observed: 0 }
    }

    /// Incremental eq. (7): fold one sample (values of `dofs` at phase `z`) into `post`, one
    /// Kalman update with the sample's values together (see [`LowRankGaussian::update_with`]).
    /// Returns the log-likelihood of the new values given the earlier ones, which
    /// `post.log_likelihood` accumulates (the prediction-error decomposition of eq. 5). Equal to
    /// the batch result to rounding.
    pub fn update(&self, basis: &GaussianBasis, post: &mut LatentPosterior, dofs: &[usize], z: f64, values: &[f64], noise_var: f64) -> f64 {
        let mut scratch = UpdateScratch::new(self);
        self.update_with(basis, post, dofs, z, values, noise_var, &mut scratch)
    }

    /// [`LowRankGaussian::update`] without allocating: `scratch` holds the work buffers (made
    /// once per primitive by [`UpdateScratch::new`]). What an online recogniser calls per sample.
    ///
    /// One block update for the sample's `p` values (`G` the `p × r` rows of the sample, `P`
    /// the latent covariance): `S = G P Gᵀ + σ² I = L Lᵀ`, `Q = P Gᵀ L⁻ᵀ`, `u = L⁻¹ e` with the
    /// innovation `e = y - Hᵀ μ_w - G z̄`; then `z̄ += Q u`, `P -= Q Qᵀ` and the log-likelihood is
    /// `-½ (p log 2π + log|S| + uᵀu)`. The same posterior as `p` scalar updates in a row, with
    /// one pass over `P` for `P Gᵀ` and one for the update where the scalar updates take `p`
    /// of each. Falls back to the scalar updates if `S` does not factor (non-finite input).
    ///
    /// On x86-64 CPUs with AVX2 the same code runs compiled for AVX2 (picked at run time, as
    /// the lookup table's scan does): four values per instruction in the loops over `P` where
    /// the portable build has two; the dot products keep four partial sums so the
    /// additions do not wait on each other. No fused multiply-adds, and both variants add in
    /// the same order: they give the same bits (tested).
    #[allow(clippy::too_many_arguments)]
    pub fn update_with(
        &self,
        basis: &GaussianBasis,
        post: &mut LatentPosterior,
        dofs: &[usize],
        z: f64,
        values: &[f64],
        noise_var: f64,
        scratch: &mut UpdateScratch,
    ) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature this variant is compiled for (checked above)
            return unsafe { self.update_avx2(basis, post, dofs, z, values, noise_var, scratch) };
        }
        self.update_block(basis, post, dofs, z, values, noise_var, scratch)
    }

    /// [`LowRankGaussian::update_block`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn update_avx2(
        &self,
        basis: &GaussianBasis,
        post: &mut LatentPosterior,
        dofs: &[usize],
        z: f64,
        values: &[f64],
        noise_var: f64,
        scratch: &mut UpdateScratch,
    ) -> f64 {
        self.update_block(basis, post, dofs, z, values, noise_var, scratch)
    }

    /// The block update of [`LowRankGaussian::update_with`], portable; inlined into each
    /// variant so it is compiled for that variant's instructions.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn update_block(
        &self,
        basis: &GaussianBasis,
        post: &mut LatentPosterior,
        dofs: &[usize],
        z: f64,
        values: &[f64],
        noise_var: f64,
        scratch: &mut UpdateScratch,
    ) -> f64 {
        assert_eq!(dofs.len(), values.len());
        let r = self.rank();
        let p = dofs.len();
        debug_assert_eq!(post.mean.len(), r);
        let UpdateScratch { phi, g, pg, e, l } = scratch;
        g.resize(p * r, 0.0);
        pg.resize(p * r, 0.0);
        e.resize(p, 0.0);
        l.resize(p * p, 0.0);
        basis.eval_into(z, phi);
        // G's rows and the innovations
        for (j, (&d, &y)) in dofs.iter().zip(values).enumerate() {
            let gj = &mut g[j * r..(j + 1) * r];
            let m = self.projected_row(phi, d, gj);
            e[j] = y - m - dot4(gj, post.mean.as_slice());
        }
        // P Gᵀ, by P's columns (P symmetric, column-major)
        pg.iter_mut().for_each(|v| *v = 0.0);
        if p == 3 {
            block3(post.cov.as_slice(), r, g, pg);
        } else {
            for (c, col) in post.cov.as_slice().chunks_exact(r).enumerate() {
                for j in 0..p {
                    let gjc = g[j * r + c];
                    for (o, &pc) in pg[j * r..(j + 1) * r].iter_mut().zip(col) {
                        *o += gjc * pc;
                    }
                }
            }
        }
        // S = G P Gᵀ + σ² I and its Cholesky factor L (lower, row-major p × p)
        for j in 0..p {
            for k in 0..=j {
                let mut v = dot4(&g[j * r..(j + 1) * r], &pg[k * r..(k + 1) * r]);
                if j == k {
                    v += noise_var;
                }
                for m in 0..k {
                    v -= l[j * p + m] * l[k * p + m];
                }
                if j == k {
                    if !(v > 0.0 && v.is_finite()) {
                        return self.update_sequential(basis, post, dofs, z, values, noise_var, scratch);
                    }
                    l[j * p + j] = v.sqrt();
                } else {
                    l[j * p + k] = v / l[k * p + k];
                }
            }
        }
        // Q = P Gᵀ L⁻ᵀ in place of P Gᵀ (row j of pg becomes column j of Q), u = L⁻¹ e in place
        let mut ll = -0.5 * p as f64 * LN_2PI;
        for j in 0..p {
            let (done, rest) = pg.split_at_mut(j * r);
            let qj = &mut rest[..r];
            for m in 0..j {
                let ljm = l[j * p + m];
                for (o, &q) in qj.iter_mut().zip(&done[m * r..(m + 1) * r]) {
                    *o -= ljm * q;
                }
                e[j] -= ljm * e[m];
            }
            let ljj = l[j * p + j];
            qj.iter_mut().for_each(|v| *v /= ljj);
            e[j] /= ljj;
            ll -= ljj.ln() + 0.5 * e[j] * e[j];
        }
        // z̄ += Q u, P -= Q Qᵀ
        for j in 0..p {
            for (m, &q) in post.mean.iter_mut().zip(&pg[j * r..(j + 1) * r]) {
                *m += q * e[j];
            }
        }
        let cov = post.cov.as_mut_slice();
        if p == 3 {
            rank3_down(cov, r, pg);
        } else {
            for (c, col) in cov.chunks_exact_mut(r).enumerate() {
                for j in 0..p {
                    let qjc = pg[j * r + c];
                    for (o, &q) in col.iter_mut().zip(&pg[j * r..(j + 1) * r]) {
                        *o -= qjc * q;
                    }
                }
            }
        }
        post.observed += p;
        post.log_likelihood += ll;
        ll
    }

    /// The same update as `p` scalar Kalman updates, one value after the other: the definition
    /// the block update is tested against, and its fallback.
    #[allow(clippy::too_many_arguments)]
    fn update_sequential(
        &self,
        basis: &GaussianBasis,
        post: &mut LatentPosterior,
        dofs: &[usize],
        z: f64,
        values: &[f64],
        noise_var: f64,
        scratch: &mut UpdateScratch,
    ) -> f64 {
        let r = self.rank();
        let UpdateScratch { phi, g, pg, .. } = scratch;
        g.resize(r, 0.0);
        pg.resize(r, 0.0);
        let (g, pg) = (&mut g[..r], &mut pg[..r]);
        basis.eval_into(z, phi);
        let mut ll = 0.0;
        for (&d, &y) in dofs.iter().zip(values) {
            let m = self.projected_row(phi, d, g);
            // innovation e and its variance s; P g by columns (P is symmetric, column-major)
            let mut e = y - m;
            pg.iter_mut().for_each(|v| *v = 0.0);
            let cov = post.cov.as_slice();
            for (j, &gj) in g.iter().enumerate() {
                e -= gj * post.mean[j];
                for (o, c) in pg.iter_mut().zip(&cov[j * r..(j + 1) * r]) {
                    *o += gj * c;
                }
            }
            let s = g.iter().zip(pg.iter()).map(|(a, b)| a * b).sum::<f64>() + noise_var;
            ll += -0.5 * (LN_2PI + s.ln() + e * e / s);
            let gain = e / s;
            for (m, p) in post.mean.iter_mut().zip(pg.iter()) {
                *m += gain * p;
            }
            let cov = post.cov.as_mut_slice();
            for (j, &pj) in pg.iter().enumerate() {
                let f = -pj / s;
                for (c, p) in cov[j * r..(j + 1) * r].iter_mut().zip(pg.iter()) {
                    *c += f * p;
                }
            }
            post.observed += 1;
        }
        post.log_likelihood += ll;
        ll
    }

    /// The prior with its eigenvalues shrunk towards their mean, `λᵢ' = (1 - ρ) λᵢ + ρ λ̄`, in the
    /// subspace the demonstrations span (the factor's columns are the scaled eigenvectors, so the
    /// rank, and with it the speed of inference, is kept). With few demonstrations the sample
    /// covariance's large eigenvalues come out too large and its small ones too small (the bias
    /// that Ledoit and Wolf's shrinkage towards `λ̄ I` corrects); this is that correction
    /// restricted to the span. `ρ = 0` is the sample covariance; `ρ = 1` makes every
    /// demonstrated direction equally likely.
    pub fn shrunk(&self, rho: f64) -> Result<LowRankGaussian, String> {
        if !(0.0..=1.0).contains(&rho) {
            return Err(format!("shrinkage {rho} must be in [0, 1]"));
        }
        let r = self.rank();
        let lambdas: Vec<f64> = (0..r).map(|c| self.factor.column(c).norm_squared()).collect();
        let mean_l = if r == 0 { 0.0 } else { lambdas.iter().sum::<f64>() / r as f64 };
        let mut f = self.factor.clone();
        for (c, &l) in lambdas.iter().enumerate() {
            if l > 0.0 {
                let scale = (((1.0 - rho) * l + rho * mean_l) / l).sqrt();
                f.column_mut(c).scale_mut(scale);
            }
        }
        let factor_rows = row_major(&f);
        Ok(LowRankGaussian { mean: self.mean.clone(), factor: f, k: self.k, factor_rows })
    }

    /// Posterior weight mean `μ_w + F z̄`.
    pub fn weight_mean(&self, post: &LatentPosterior) -> DVector<f64> {
        &self.mean + &self.factor * &post.mean
    }

    /// Posterior weight covariance `F Λ⁻¹ Fᵀ`, materialised (`D_w × D_w`).
    pub fn weight_covariance(&self, post: &LatentPosterior) -> DMatrix<f64> {
        let fp = &self.factor * &post.cov;
        let mut c = fp * self.factor.transpose();
        symmetrize(&mut c);
        c
    }

    /// Eq. (3) under the posterior: the mean of `dofs` at each phase (`T × dofs` matrix),
    /// `Φ(z_t)ᵀ w_d` for the weight mean `w = μ_w + F z̄`. As one product `Φᵀ W` (`Φ` the basis at
    /// every phase, `K × T`; `W` the chosen DoFs' weights side by side, `K × dofs`): an online
    /// executive computes this on every revision of a handover.
    pub fn mean_trajectory(&self, basis: &GaussianBasis, post: &LatentPosterior, dofs: &[usize], phases: &[f64]) -> DMatrix<f64> {
        let w = self.weight_mean(post);
        let k = self.k;
        let mut phis = vec![0.0; phases.len() * k];
        basis.eval_many(phases, &mut phis);
        let phit = DMatrix::from_vec(k, phases.len(), phis);
        let wd = DMatrix::from_fn(k, dofs.len(), |i, j| w[dofs[j] * k + i]);
        phit.transpose() * wd
    }

    /// Eq. (3) under the posterior: the covariance (`dofs × dofs`) of the given DoFs at each phase.
    pub fn step_covariances(&self, basis: &GaussianBasis, post: &LatentPosterior, dofs: &[usize], phases: &[f64]) -> Vec<DMatrix<f64>> {
        let r = self.rank();
        let mut phi = vec![0.0; self.k];
        let mut row = vec![0.0; r];
        phases
            .iter()
            .map(|&z| {
                basis.eval_into(z, &mut phi);
                let mut a = DMatrix::zeros(dofs.len(), r);
                for (j, &d) in dofs.iter().enumerate() {
                    self.projected_row(&phi, d, &mut row);
                    for c in 0..r {
                        a[(j, c)] = row[c];
                    }
                }
                let ap = &a * &post.cov;
                let mut c = DMatrix::zeros(dofs.len(), dofs.len());
                for i in 0..dofs.len() {
                    for j in 0..=i {
                        let v = ap.row(i).dot(&a.row(j));
                        c[(i, j)] = v;
                        c[(j, i)] = v;
                    }
                }
                c
            })
            .collect()
    }
}

/// What eq. (5) and (7) need of an observation under a [`LowRankGaussian`] prior
/// ([`LowRankGaussian::observed_statistics`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedStatistics {
    /// `GᵀG` (`r × r`), with `G = Hᵀ F`.
    pub gtg: DMatrix<f64>,
    /// `Gᵀr`, with `r = y - Hᵀ μ_w`.
    pub gtr: DVector<f64>,
    /// `rᵀr`.
    pub rr: f64,
    /// Number of observed values (samples × DoFs).
    pub n: usize,
}

/// `A⁻¹ = L⁻ᵀ L⁻¹` from the Cholesky factor `L` of a symmetric positive definite `A = L Lᵀ`
/// (the posterior covariance `Λ⁻¹` of eq. 7). Reads only the lower triangle of `l`, so the
/// factor of `nalgebra`'s `Cholesky::l_dirty` can be passed as it is. `L⁻¹` by forward
/// substitution column by column (`n³/6` multiply-adds), then the product by gemm; solving
/// `A X = I` with the factor, as `Cholesky::inverse` does, takes `n³` in triangular solves.
pub fn inverse_from_cholesky(l: &DMatrix<f64>) -> DMatrix<f64> {
    let n = l.nrows();
    assert_eq!(l.ncols(), n, "a Cholesky factor is square");
    let ls = l.as_slice();
    // X = L⁻¹, lower triangular, column-major: column j solves L x = e_j
    let mut x = vec![0.0; n * n];
    for j in 0..n {
        let col = &mut x[j * n..(j + 1) * n];
        col[j] = 1.0;
        for m in j..n {
            let xm = col[m] / ls[m * n + m];
            col[m] = xm;
            if xm != 0.0 {
                for (o, &lim) in col[m + 1..].iter_mut().zip(&ls[m * n + m + 1..(m + 1) * n]) {
                    *o -= lim * xm;
                }
            }
        }
    }
    // L⁻ᵀ L⁻¹ through gemm (matrixmultiply's AVX2 / FMA kernels beat the triangle's dot
    // products at this size although they also multiply the zeros)
    let x = DMatrix::from_vec(n, n, x);
    let mut inv = x.transpose() * &x;
    // exactly symmetric, as the covariance it is
    for a in 0..n {
        for b in a + 1..n {
            inv[(b, a)] = inv[(a, b)];
        }
    }
    inv
}

/// The posterior of eq. (7) in the latent coordinates of a [`LowRankGaussian`]:
/// `w = μ_w + F z` with `z ~ N(mean, cov)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LatentPosterior {
    /// Posterior mean of `z`.
    pub mean: DVector<f64>,
    /// Posterior covariance of `z` (`Λ⁻¹`, `r × r`).
    pub cov: DMatrix<f64>,
    /// `log p(y)` of everything observed so far (eq. 5).
    pub log_likelihood: f64,
    /// Number of observed scalar values folded in.
    pub observed: usize,
}

/// `f` row-major (row `i` at `[i * cols..(i + 1) * cols]`), the layout the inner loops read.
fn row_major(f: &DMatrix<f64>) -> Vec<f64> {
    f.transpose().as_slice().to_vec()
}

/// `aᵀ b` summed in four interleaved partial sums (`i mod 4`), added at the end: a quarter of
/// the dependent additions of a left-to-right sum, the same result on every CPU.
#[inline(always)]
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// `out_j += Σ_c g_j[c] P[:, c]` for the three rows `g_j` of `g` (`P` column-major `r × r`):
/// each element of `P` loaded once for the three products.
#[inline(always)]
fn block3(cov: &[f64], r: usize, g: &[f64], out: &mut [f64]) {
    let (o0, rest) = out.split_at_mut(r);
    let (o1, o2) = rest.split_at_mut(r);
    let (g0, g1, g2) = (&g[..r], &g[r..2 * r], &g[2 * r..3 * r]);
    for (c, col) in cov.chunks_exact(r).enumerate() {
        let (a, b, d) = (g0[c], g1[c], g2[c]);
        for (((x, y), z), &pc) in o0.iter_mut().zip(o1.iter_mut()).zip(o2.iter_mut()).zip(col) {
            *x += a * pc;
            *y += b * pc;
            *z += d * pc;
        }
    }
}

/// `P -= Σ_j q_j q_jᵀ` for the three rows `q_j` of `q` (`P` column-major `r × r`): one pass.
#[inline(always)]
fn rank3_down(cov: &mut [f64], r: usize, q: &[f64]) {
    let (q0, q1, q2) = (&q[..r], &q[r..2 * r], &q[2 * r..3 * r]);
    for (c, col) in cov.chunks_exact_mut(r).enumerate() {
        let (a, b, d) = (q0[c], q1[c], q2[c]);
        for (((o, &x), &y), &z) in col.iter_mut().zip(q0).zip(q1).zip(q2) {
            *o -= a * x + b * y + d * z;
        }
    }
}

/// Work buffers of [`LowRankGaussian::update_with`], sized for one prior.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateScratch {
    phi: Vec<f64>,
    g: Vec<f64>,
    pg: Vec<f64>,
    e: Vec<f64>,
    l: Vec<f64>,
}

impl UpdateScratch {
    /// Buffers for updates under `prior`.
    pub fn new(prior: &LowRankGaussian) -> Self {
        UpdateScratch { phi: vec![0.0; prior.k], g: vec![0.0; prior.rank()], pg: vec![0.0; prior.rank()], e: vec![], l: vec![] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_spd(n: usize, rank: usize, seed: u64) -> DMatrix<f64> {
        // deterministic pseudo-random factor
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let f = DMatrix::from_fn(n, rank, |_, _| next());
        &f * f.transpose()
    }

    #[test]
    fn conditioning_a_scalar_gaussian_matches_the_closed_form() {
        // One DoF, one basis function that is 1 everywhere (normalised single Gaussian):
        // w ~ N(m, s²), y = w + ε, ε ~ N(0, σ²)  ⇒  posterior mean m + s²/(s²+σ²)(y - m),
        // variance s²σ²/(s²+σ²), evidence N(y | m, s² + σ²).
        let basis = GaussianBasis::linspace(1, 0.1, true);
        let (m, s2, n2, y) = (0.7, 2.0, 0.5, 1.9);
        let mean = DVector::from_vec(vec![m]);
        let cov = DMatrix::from_vec(1, 1, vec![s2]);
        let ht = observation_matrix(&basis, 1, &[0], &[0.3]);
        let yv = DVector::from_vec(vec![y]);
        let (mp, cp) = condition_dense(&mean, &cov, &ht, &yv, n2).unwrap();
        assert!((mp[0] - (m + s2 / (s2 + n2) * (y - m))).abs() < 1e-14);
        assert!((cp[(0, 0)] - s2 * n2 / (s2 + n2)).abs() < 1e-14);
        let ll = log_likelihood_dense(&mean, &cov, &ht, &yv, n2).unwrap();
        let v = s2 + n2;
        let expect = -0.5 * ((2.0 * std::f64::consts::PI * v).ln() + (y - m).powi(2) / v);
        assert!((ll - expect).abs() < 1e-14);

        let lr = LowRankGaussian::from_covariance(mean, &cov, 1, 1e-12).unwrap();
        let obs = Observation { phases: vec![0.3], dofs: vec![0], values: DMatrix::from_vec(1, 1, vec![y]) };
        let (ll2, post) = lr.condition_with_likelihood(&basis, &obs, n2).unwrap();
        assert!((ll2 - expect).abs() < 1e-12);
        assert!((lr.weight_mean(&post)[0] - mp[0]).abs() < 1e-12);
        assert!((lr.weight_covariance(&post)[(0, 0)] - cp[(0, 0)]).abs() < 1e-12);
    }

    #[test]
    fn two_correlated_dofs_conditioning_matches_the_closed_form() {
        // Two DoFs with one constant basis each: [a, b] ~ N(0, [[1, ρ], [ρ, 1]]); observing a = y
        // exactly (tiny noise) gives E[b | a] = ρ y, Var[b | a] = 1 - ρ².
        let basis = GaussianBasis::linspace(1, 0.1, true);
        let rho = 0.8;
        let cov = DMatrix::from_row_slice(2, 2, &[1.0, rho, rho, 1.0]);
        let mean = DVector::zeros(2);
        let ht = observation_matrix(&basis, 2, &[0], &[0.5]);
        let y = DVector::from_vec(vec![1.5]);
        let (mp, cp) = condition_dense(&mean, &cov, &ht, &y, 1e-12).unwrap();
        assert!((mp[1] - rho * 1.5).abs() < 1e-9);
        assert!((cp[(1, 1)] - (1.0 - rho * rho)).abs() < 1e-9);
    }

    #[test]
    fn observed_statistics_equal_the_projection_they_avoid() {
        // G = Hᵀ F and r = y - Hᵀ μ formed row by row (the definition) against the per-DoF
        // matrix products: fewer samples than basis functions and more, a DoF subset in any
        // order, phases outside [0, 1], a full-rank and a low-rank factor
        for (seed, k, dofs, rank, obs_dofs, phases) in [
            (4u64, 5usize, 3usize, 15usize, vec![2usize, 0], vec![0.1, 0.5]),
            (5, 8, 4, 6, vec![1, 3, 0], vec![-0.05, 0.0, 0.2, 0.21, 0.5, 0.77, 0.9, 1.0, 1.1, 0.3, 0.4]),
            (6, 20, 2, 19, vec![0, 1], (0..30).map(|i| i as f64 / 29.0).collect()),
        ] {
            let n = k * dofs;
            let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, true), true);
            let cov = random_spd(n, rank, seed) + DMatrix::identity(n, n) * 1e-6;
            let mean = DVector::from_fn(n, |i, _| (i as f64 * 0.61).cos());
            let values = DMatrix::from_fn(phases.len(), obs_dofs.len(), |i, j| ((i * 7 + j) as f64 * 0.13).sin());
            let obs = Observation { phases, dofs: obs_dofs, values };
            let lr = LowRankGaussian::from_covariance(mean, &cov, k, 1e-12).unwrap();
            let (g, res) = lr.project(&basis, &obs);
            let st = lr.observed_statistics(&basis, &obs);
            let scale = g.tr_mul(&g).amax().max(1.0);
            assert!((&st.gtg - g.tr_mul(&g)).amax() < 1e-12 * scale, "seed {seed}: GᵀG");
            assert!((&st.gtr - g.tr_mul(&res)).amax() < 1e-12 * scale, "seed {seed}: Gᵀr");
            assert!((st.rr - res.dot(&res)).abs() < 1e-12 * res.dot(&res).max(1.0), "seed {seed}: rᵀr");
            assert_eq!(st.n, res.len());
        }
    }

    #[test]
    fn the_block_update_equals_one_scalar_update_per_value() {
        // 1 to 4 values per sample, a full-rank and a low-rank factor, a small noise (an
        // ill-conditioned S) and a large one; ten samples folded in each way
        for (seed, k, dofs, rank, obs_dofs, noise) in [
            (7u64, 6usize, 4usize, 24usize, vec![1usize], 1e-2),
            (8, 6, 4, 9, vec![3, 0], 1e-6),
            (9, 10, 3, 12, vec![0, 1, 2], 1e-4),
            (10, 5, 4, 20, vec![2, 0, 3, 1], 1.0),
        ] {
            let n = k * dofs;
            let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, true), true);
            let cov = random_spd(n, rank, seed) + DMatrix::identity(n, n) * 1e-6;
            let mean = DVector::from_fn(n, |i, _| (i as f64 * 0.29).sin());
            let lr = LowRankGaussian::from_covariance(mean, &cov, k, 1e-12).unwrap();
            let (mut block, mut seq) = (lr.prior_latent(), lr.prior_latent());
            let mut scratch = UpdateScratch::new(&lr);
            for i in 0..10 {
                let z = i as f64 / 9.0;
                let v: Vec<f64> = (0..obs_dofs.len()).map(|j| ((i * 3 + j) as f64 * 0.7).cos()).collect();
                let lb = lr.update_with(&basis, &mut block, &obs_dofs, z, &v, noise, &mut scratch);
                let ls = lr.update_sequential(&basis, &mut seq, &obs_dofs, z, &v, noise, &mut scratch);
                assert!((lb - ls).abs() < 1e-9 * ls.abs().max(1.0), "seed {seed} sample {i}: {lb} vs {ls}");
            }
            assert!((&block.mean - &seq.mean).amax() < 1e-9 * seq.mean.amax().max(1.0), "seed {seed}: mean");
            assert!((&block.cov - &seq.cov).amax() < 1e-9, "seed {seed}: cov");
            assert_eq!(block.observed, seq.observed);
            assert!((block.log_likelihood - seq.log_likelihood).abs() < 1e-9 * seq.log_likelihood.abs().max(1.0));
        }
        // non-finite input gives a NaN log-likelihood as the scalar updates do, never a panic: a
        // NaN value (S factors, the innovation is NaN) and a NaN phase (S does not factor: the
        // scalar updates run instead)
        let basis = GaussianBasis::linspace(4, GaussianBasis::default_width(4, true), true);
        let lr = LowRankGaussian::from_covariance(DVector::zeros(8), &(random_spd(8, 8, 3) + DMatrix::identity(8, 8)), 4, 1e-12).unwrap();
        for (z, v) in [(0.5, [f64::NAN, 1.0]), (f64::NAN, [0.2, 1.0])] {
            let mut post = lr.prior_latent();
            let ll = lr.update(&basis, &mut post, &[0, 1], z, &v, 1e-3);
            assert!(ll.is_nan() && post.log_likelihood.is_nan(), "z {z}, values {v:?}");
            assert_eq!(post.observed, 2);
        }
    }

    #[test]
    fn the_update_compiled_for_this_cpu_gives_the_portable_build_s_bits() {
        // update_with picks the AVX2 variant where the CPU has it; the portable body is
        // update_block. Same operations in the same order: the same bits, every sample (on a CPU
        // without AVX2 both are the portable code and this holds trivially)
        #[cfg(target_arch = "x86_64")]
        eprintln!("AVX2 variant in use: {}", std::arch::is_x86_feature_detected!("avx2"));
        for (seed, k, dofs, rank, obs_dofs) in
            [(21u64, 20usize, 10usize, 19usize, vec![0usize, 1, 2]), (22, 7, 3, 5, vec![2]), (23, 8, 4, 31, vec![1, 3])]
        {
            let n = k * dofs;
            let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, true), true);
            let cov = random_spd(n, rank, seed) + DMatrix::identity(n, n) * 1e-6;
            let mean = DVector::from_fn(n, |i, _| (i as f64 * 0.37).cos());
            let lr = LowRankGaussian::from_covariance(mean, &cov, k, 1e-12).unwrap();
            let (mut fast, mut portable) = (lr.prior_latent(), lr.prior_latent());
            let (mut s1, mut s2) = (UpdateScratch::new(&lr), UpdateScratch::new(&lr));
            for i in 0..25 {
                let z = i as f64 / 24.0;
                let v: Vec<f64> = (0..obs_dofs.len()).map(|j| ((i * 5 + j) as f64 * 0.3).sin()).collect();
                let a = lr.update_with(&basis, &mut fast, &obs_dofs, z, &v, 1e-4, &mut s1);
                let b = lr.update_block(&basis, &mut portable, &obs_dofs, z, &v, 1e-4, &mut s2);
                assert_eq!(a.to_bits(), b.to_bits(), "seed {seed} sample {i}: log-likelihood");
            }
            assert_eq!(fast, portable, "seed {seed}: the posteriors differ");
        }
    }

    #[test]
    fn the_inverse_from_a_cholesky_factor_is_the_inverse() {
        for (n, seed) in [(1usize, 1u64), (2, 2), (7, 3), (19, 4)] {
            let a = random_spd(n, n, seed) + DMatrix::identity(n, n) * 0.1;
            let ch = a.clone().cholesky().unwrap();
            // the dirty factor's upper triangle is left as it was: it must not be read
            let inv = inverse_from_cholesky(ch.l_dirty());
            assert!((&inv * &a - DMatrix::identity(n, n)).amax() < 1e-10, "n {n}");
            assert!((&inv - inv.transpose()).amax() == 0.0, "n {n}: symmetric by construction");
            assert!((&inv - ch.inverse()).amax() < 1e-10 * inv.amax(), "n {n}");
        }
        let one = DMatrix::from_vec(1, 1, vec![2.0]);
        assert!((inverse_from_cholesky(&one)[(0, 0)] - 0.25).abs() < 1e-15);
    }

    #[test]
    fn the_mean_trajectory_is_eq_3_at_every_phase() {
        let (k, dofs) = (20, 5);
        let n = k * dofs;
        let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, false), false);
        let mean = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
        let lr = LowRankGaussian::from_covariance(mean, &random_spd(n, 9, 4), k, 1e-12).unwrap();
        let r = lr.rank();
        let post = LatentPosterior {
            mean: DVector::from_fn(r, |i, _| 0.3 - 0.1 * i as f64),
            cov: DMatrix::identity(r, r),
            log_likelihood: 0.0,
            observed: 0,
        };
        let w = lr.weight_mean(&post);
        let phases: Vec<f64> = (0..161).map(|i| i as f64 / 160.0).chain([1.2, -0.1]).collect();
        let chosen = [4, 0, 2];
        let m = lr.mean_trajectory(&basis, &post, &chosen, &phases);
        assert_eq!(m.shape(), (phases.len(), chosen.len()));
        for (i, &z) in phases.iter().enumerate() {
            let phi = basis.eval(z);
            for (j, &d) in chosen.iter().enumerate() {
                let direct = phi.dot(&w.rows(d * k, k));
                assert!((m[(i, j)] - direct).abs() < 1e-13 * direct.abs().max(1.0), "z {z} dof {d}: {} vs {direct}", m[(i, j)]);
            }
        }
        assert_eq!(lr.mean_trajectory(&basis, &post, &chosen, &[]).shape(), (0, 3));
    }

    #[test]
    fn low_rank_equals_dense_on_random_problems() {
        let k = 6;
        let dofs = 4;
        let n = k * dofs;
        for (seed, rank) in [(1u64, 3usize), (2, 10), (3, n)] {
            let basis = GaussianBasis::linspace(k, GaussianBasis::default_width(k, seed % 2 == 0), seed % 2 == 0);
            let cov = random_spd(n, rank, seed) + DMatrix::identity(n, n) * if rank == n { 1e-3 } else { 0.0 };
            let mean = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
            let obs_dofs = vec![0, 2];
            let phases = vec![0.05, 0.2, 0.33, 0.9];
            let values = DMatrix::from_fn(phases.len(), 2, |i, j| (i as f64 - j as f64) * 0.3);
            let obs = Observation { phases: phases.clone(), dofs: obs_dofs.clone(), values };
            let noise = 0.01;
            let ht = observation_matrix(&basis, dofs, &obs_dofs, &phases);
            let y = obs.stacked();
            let (md, cd) = condition_dense(&mean, &cov, &ht, &y, noise).unwrap();
            let lld = log_likelihood_dense(&mean, &cov, &ht, &y, noise).unwrap();
            let lr = LowRankGaussian::from_covariance(mean.clone(), &cov, k, 1e-12).unwrap();
            assert!(lr.rank() <= rank);
            let (ll, post) = lr.condition_with_likelihood(&basis, &obs, noise).unwrap();
            assert!((ll - lld).abs() < 1e-8 * lld.abs().max(1.0), "{ll} vs {lld}");
            assert!((lr.weight_mean(&post) - &md).amax() < 1e-9);
            assert!((lr.weight_covariance(&post) - &cd).amax() < 1e-9);

            // incremental, one sample at a time, equals batch
            let mut inc = lr.prior_latent();
            for (i, z) in phases.iter().enumerate() {
                let v: Vec<f64> = obs.values.row(i).iter().copied().collect();
                lr.update(&basis, &mut inc, &obs_dofs, *z, &v, noise);
            }
            assert!((inc.log_likelihood - ll).abs() < 1e-9 * ll.abs().max(1.0));
            assert!((&inc.mean - &post.mean).amax() < 1e-9);
            assert!((&inc.cov - &post.cov).amax() < 1e-9);
        }
    }

    #[test]
    fn shrinkage_keeps_the_span_and_trace_and_pulls_eigenvalues_to_their_mean() {
        let n = 12;
        let cov = random_spd(n, 4, 7);
        let lr = LowRankGaussian::from_covariance(DVector::zeros(n), &cov, 3, 1e-12).unwrap();
        assert_eq!(lr.shrunk(0.0).unwrap(), lr);
        let full = lr.shrunk(1.0).unwrap();
        assert_eq!(full.rank(), lr.rank());
        let c0 = lr.covariance();
        let c1 = full.covariance();
        assert!((c0.trace() - c1.trace()).abs() < 1e-12 * c0.trace());
        // every non-zero eigenvalue equal to the mean; the null space unchanged
        let mut ev: Vec<f64> = c1.clone().symmetric_eigen().eigenvalues.iter().copied().filter(|v| v.abs() > 1e-12).collect();
        ev.sort_by(f64::total_cmp);
        assert_eq!(ev.len(), 4);
        assert!((ev[0] - ev[3]).abs() < 1e-10 * ev[3], "{ev:?}");
        let half = lr.shrunk(0.5).unwrap().covariance();
        assert!((half - (&c0 + &c1) * 0.5).amax() < 1e-12, "linear in rho");
        assert!(lr.shrunk(1.5).is_err() && lr.shrunk(f64::NAN).is_err());
    }

    #[test]
    fn from_covariance_rejects_bad_matrices() {
        let mean = DVector::zeros(2);
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(LowRankGaussian::from_covariance(mean.clone(), &asym, 1, 1e-12).unwrap_err().contains("symmetric"));
        let neg = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        assert!(LowRankGaussian::from_covariance(mean.clone(), &neg, 1, 1e-12).unwrap_err().contains("semi-definite"));
        let nan = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, f64::NAN]);
        assert!(LowRankGaussian::from_covariance(mean.clone(), &nan, 1, 1e-12).unwrap_err().contains("finite"));
        assert!(LowRankGaussian::from_covariance(mean, &DMatrix::identity(2, 2), 3, 1e-12).is_err());
    }
}
