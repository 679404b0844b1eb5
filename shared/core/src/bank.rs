//! The latent posteriors of many phase candidates of one primitive, updated together: the
//! incremental eq. (7) of [`LowRankGaussian::update_with`] for every candidate of a
//! [`crate::phase::PhaseTracker`] at once ([`LatentBank::update`]), and the batch eq. (5) and
//! (7) of [`LowRankGaussian::condition_with_likelihood`] likewise ([`LatentBank::condition`]).
//!
//! Every candidate sees the same sample through the same prior; only its phase differs. So the
//! candidates are stored interleaved, [`LANES`] to a group (`mean[group][i][lane]`,
//! `cov[group][i][j][lane]`), and one pass over a group does the same arithmetic for all its
//! lanes: the loops over the latent dimension `r` run once per group where they ran once per
//! candidate, and each step is one vector instruction across the lanes, with no remainder
//! whatever `r` is. A group's spare lanes (when the candidates are not a multiple of
//! [`LANES`]) repeat its first lane's phase and are never read.
//!
//! Per lane, the arithmetic is that of [`LowRankGaussian::update_with`] (one block Kalman
//! update for the sample's `p` values: `S = G P Gᵀ + σ² I = L Lᵀ`, `Q = P Gᵀ L⁻ᵀ`,
//! `u = L⁻¹ e`, `z̄ += Q u`, `P -= Q Qᵀ`, `log p = -½ (p log 2π + log|S| + uᵀu)`): the same
//! posterior to rounding (tested against it). Its products are blocks of accumulators kept in
//! registers (`G`'s rows, `P Gᵀ`) and fused multiply-adds: one instruction on CPUs with AVX2
//! and FMA, `libm`'s correctly rounded `fma` elsewhere, so that every CPU gives the same bits.

use crate::basis::GaussianBasis;
use crate::promp::{LN_2PI, LatentPosterior, LowRankGaussian, Observation};
use nalgebra::{DMatrix, DVector};

/// Candidates per group: four doubles, one AVX2 register.
pub const LANES: usize = 4;

type Lanes = [f64; LANES];

/// Latent posteriors `z ~ N(mean_k, cov_k)` of `n` candidates under one prior of rank `r`,
/// each with its accumulated `log p(y)` (eq. 5). All have folded in the same samples.
#[derive(Debug, Clone, PartialEq)]
pub struct LatentBank {
    r: usize,
    n: usize,
    /// `[group][i]`, a lane per candidate of the group.
    mean: Vec<Lanes>,
    /// `[group][i][j]`, the full symmetric `r × r`.
    cov: Vec<Lanes>,
    log_likelihood: Vec<f64>,
    observed: usize,
}

/// Work buffers of [`LatentBank::update`] (one per bank; no allocation per sample once sized).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BankScratch {
    phi: Vec<Lanes>,
    g: Vec<Lanes>,
    pg: Vec<Lanes>,
    e: Vec<Lanes>,
    chol: Vec<Lanes>,
}

impl LatentBank {
    /// `n` candidates at the prior (`z ~ N(0, I)`, nothing observed).
    pub fn prior(r: usize, n: usize) -> Self {
        let groups = n.div_ceil(LANES);
        let mut cov = vec![[0.0; LANES]; groups * r * r];
        for g in 0..groups {
            for i in 0..r {
                cov[(g * r + i) * r + i] = [1.0; LANES];
            }
        }
        LatentBank { r, n, mean: vec![[0.0; LANES]; groups * r], cov, log_likelihood: vec![0.0; n], observed: 0 }
    }

    /// The bank holding `posts` (all of rank `r`, having observed as many values).
    pub fn from_posteriors(posts: &[LatentPosterior]) -> Self {
        let r = posts.first().map_or(0, |p| p.mean.len());
        let mut b = LatentBank::prior(r, posts.len());
        b.observed = posts.first().map_or(0, |p| p.observed);
        for g in 0..posts.len().div_ceil(LANES) {
            for lane in 0..LANES {
                // spare lanes repeat the group's first
                let p = &posts[lane_candidate(g, lane, posts.len())];
                for i in 0..r {
                    b.mean[g * r + i][lane] = p.mean[i];
                    for j in 0..r {
                        b.cov[(g * r + i) * r + j][lane] = p.cov[(i, j)];
                    }
                }
            }
        }
        for (l, p) in b.log_likelihood.iter_mut().zip(posts) {
            *l = p.log_likelihood;
        }
        b
    }

    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the bank has no candidates.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Rank `r` of the latent space.
    pub fn rank(&self) -> usize {
        self.r
    }

    /// Number of scalar values every candidate has folded in.
    pub fn observed(&self) -> usize {
        self.observed
    }

    /// Every candidate's `log p(y | k)`.
    pub fn log_likelihoods(&self) -> &[f64] {
        &self.log_likelihood
    }

    /// Candidate `k`'s posterior mean.
    pub fn mean(&self, k: usize) -> DVector<f64> {
        let (g, lane) = (k / LANES, k % LANES);
        DVector::from_fn(self.r, |i, _| self.mean[g * self.r + i][lane])
    }

    /// `acc += w P_k` (candidate `k`'s covariance, weighted), without materialising `P_k`.
    pub fn add_cov_to(&self, k: usize, w: f64, acc: &mut DMatrix<f64>) {
        let (g, lane, r) = (k / LANES, k % LANES, self.r);
        for j in 0..r {
            for i in 0..r {
                acc[(i, j)] += w * self.cov[(g * r + i) * r + j][lane];
            }
        }
    }

    /// Candidate `k`'s posterior.
    pub fn posterior(&self, k: usize) -> LatentPosterior {
        let mut cov = DMatrix::zeros(self.r, self.r);
        self.add_cov_to(k, 1.0, &mut cov);
        LatentPosterior { mean: self.mean(k), cov, log_likelihood: self.log_likelihood[k], observed: self.observed }
    }

    /// Folds one sample (the values of `dofs`, at candidate `k`'s phase `phases[k]`) into every
    /// candidate, with observation variance `noise_var`: each candidate's `log p` of the sample
    /// given the earlier ones is added to its log-likelihood. The caller checks the inputs
    /// (finite, as many values as DoFs, `noise_var > 0`). A group with a lane whose `S` does
    /// not factor (a covariance no longer positive definite) is redone one candidate at a time
    /// by [`LowRankGaussian::update_with`], whose own fallback is the scalar updates.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        prior: &LowRankGaussian,
        basis: &GaussianBasis,
        dofs: &[usize],
        phases: &[f64],
        values: &[f64],
        noise_var: f64,
        scratch: &mut BankScratch,
    ) {
        assert_eq!(phases.len(), self.n, "one phase per candidate");
        assert_eq!(dofs.len(), values.len());
        assert_eq!(prior.rank(), self.r);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has the features this variant is compiled for (checked above)
            unsafe { self.update_avx2(prior, basis, dofs, phases, values, noise_var, scratch) };
            self.observed += dofs.len();
            return;
        }
        self.update_groups(prior, basis, dofs, phases, values, noise_var, scratch);
        self.observed += dofs.len();
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    fn update_avx2(
        &mut self,
        prior: &LowRankGaussian,
        basis: &GaussianBasis,
        dofs: &[usize],
        phases: &[f64],
        values: &[f64],
        noise_var: f64,
        scratch: &mut BankScratch,
    ) {
        self.update_groups(prior, basis, dofs, phases, values, noise_var, scratch)
    }

    /// The block update of every group, lane-wise; inlined into each variant so it is compiled
    /// for that variant's instructions.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn update_groups(
        &mut self,
        prior: &LowRankGaussian,
        basis: &GaussianBasis,
        dofs: &[usize],
        phases: &[f64],
        values: &[f64],
        noise_var: f64,
        scratch: &mut BankScratch,
    ) {
        let (r, p, kb) = (self.r, dofs.len(), prior.k);
        let BankScratch { phi, g, pg, e, chol } = scratch;
        phi.resize(kb, [0.0; LANES]);
        g.resize(p * r, [0.0; LANES]);
        pg.resize(p * r, [0.0; LANES]);
        e.resize(p, [0.0; LANES]);
        chol.resize(p * p, [0.0; LANES]);
        let rows = prior.factor_row_major();
        let mu = prior.mean.as_slice();
        let noise: Lanes = [noise_var; LANES];
        for grp in 0..self.n.div_ceil(LANES) {
            // the basis at each lane's phase (spare lanes repeat the group's first)
            let z: Lanes = std::array::from_fn(|lane| phases[lane_candidate(grp, lane, self.n)]);
            basis_lanes(basis, z, phi);
            let zbar = &mut self.mean[grp * r..(grp + 1) * r];
            let cov = &mut self.cov[grp * r * r..(grp + 1) * r * r];
            // G's rows (g_j[c] = Σ_kk φ_kk F[d_j k + kk][c]) and the innovations
            // e_j = y_j - φᵀ μ[d_j] - g_j · z̄
            for (j, (&d, &y)) in dofs.iter().zip(values).enumerate() {
                let gj = &mut g[j * r..(j + 1) * r];
                let fd = &rows[d * kb * r..(d + 1) * kb * r];
                for (c0, w) in blocks(r) {
                    by_width!(w, basis_times_scalar_rows, phi, fd, r, c0, &mut gj[c0..c0 + w]);
                }
                let mut m: Lanes = [0.0; LANES];
                for (&ph, &mv) in phi.iter().zip(&mu[d * kb..(d + 1) * kb]) {
                    m = fused(ph, splat(mv), m);
                }
                let mut dot: Lanes = [0.0; LANES];
                for (gc, zc) in gj.iter().zip(zbar.iter()) {
                    dot = fused(*gc, *zc, dot);
                }
                e[j] = sub(sub(splat(y), m), dot);
            }
            // P Gᵀ: pg_j[i] = Σ_c g_j[c] P[c][i] (P symmetric: row c is column c), a block of
            // P's columns at a time in registers
            for j in 0..p {
                let (gj, oj) = (&g[j * r..(j + 1) * r], &mut pg[j * r..(j + 1) * r]);
                for (i0, w) in blocks(r) {
                    by_width!(w, weighted_rows, gj, cov, r, i0, &mut oj[i0..i0 + w]);
                }
            }
            // S = G P Gᵀ + σ² I and its Cholesky factor, lane-wise (lower, row-major p × p)
            let mut bad = false;
            for j in 0..p {
                for k in 0..=j {
                    let mut v: Lanes = [0.0; LANES];
                    for (gc, pc) in g[j * r..(j + 1) * r].iter().zip(&pg[k * r..(k + 1) * r]) {
                        v = fused(*gc, *pc, v);
                    }
                    if j == k {
                        v = add(v, noise);
                    }
                    for m in 0..k {
                        v = sub(v, mul(chol[j * p + m], chol[k * p + m]));
                    }
                    if j == k {
                        bad |= v.iter().any(|x| !(*x > 0.0 && x.is_finite()));
                        chol[j * p + j] = v.map(f64::sqrt);
                    } else {
                        chol[j * p + k] = div(v, chol[k * p + k]);
                    }
                }
            }
            if bad {
                let mut one_by_one = crate::promp::UpdateScratch::new(prior);
                for lane in 0..LANES {
                    let k = grp * LANES + lane;
                    if k >= self.n {
                        // a spare lane: the group's first, updated
                        for v in zbar.iter_mut().chain(cov.iter_mut()) {
                            v[lane] = v[0];
                        }
                        continue;
                    }
                    let mut post = LatentPosterior {
                        mean: DVector::from_fn(r, |i, _| zbar[i][lane]),
                        cov: DMatrix::from_fn(r, r, |i, j| cov[i * r + j][lane]),
                        log_likelihood: 0.0,
                        observed: self.observed,
                    };
                    let ll = prior.update_with(basis, &mut post, dofs, phases[k], values, noise_var, &mut one_by_one);
                    for i in 0..r {
                        zbar[i][lane] = post.mean[i];
                        for j in 0..r {
                            cov[i * r + j][lane] = post.cov[(i, j)];
                        }
                    }
                    self.log_likelihood[k] += ll;
                }
                continue;
            }
            // Q = P Gᵀ L⁻ᵀ in place of P Gᵀ, u = L⁻¹ e in place, and the log-likelihood
            let mut ll: Lanes = [-0.5 * p as f64 * LN_2PI; LANES];
            for j in 0..p {
                let (done, rest) = pg.split_at_mut(j * r);
                let qj = &mut rest[..r];
                for m in 0..j {
                    let ljm = chol[j * p + m];
                    for (o, q) in qj.iter_mut().zip(&done[m * r..(m + 1) * r]) {
                        *o = sub(*o, mul(ljm, *q));
                    }
                    e[j] = sub(e[j], mul(ljm, e[m]));
                }
                let ljj = chol[j * p + j];
                for o in qj.iter_mut() {
                    *o = div(*o, ljj);
                }
                let u = div(e[j], ljj);
                e[j] = u;
                for lane in 0..LANES {
                    ll[lane] -= ljj[lane].ln() + 0.5 * u[lane] * u[lane];
                }
            }
            // z̄ += Q u, P -= Q Qᵀ
            for j in 0..p {
                let u = e[j];
                for (zc, q) in zbar.iter_mut().zip(&pg[j * r..(j + 1) * r]) {
                    *zc = fused(*q, u, *zc);
                }
            }
            for i in 0..r {
                let prow = &mut cov[i * r..(i + 1) * r];
                if p == 3 {
                    // the three rows in one pass over P's row
                    let (q0, q1, q2) = (&pg[..r], &pg[r..2 * r], &pg[2 * r..3 * r]);
                    let (a, b, d) = (q0[i], q1[i], q2[i]);
                    let (a, b, d) = (neg(a), neg(b), neg(d));
                    for (((o, x), y), z) in prow.iter_mut().zip(q0).zip(q1).zip(q2) {
                        *o = fused(d, *z, fused(b, *y, fused(a, *x, *o)));
                    }
                    continue;
                }
                for j in 0..p {
                    let qi = neg(pg[j * r + i]);
                    for (o, q) in prow.iter_mut().zip(&pg[j * r..(j + 1) * r]) {
                        *o = fused(qi, *q, *o);
                    }
                }
            }
            for (lane, l) in ll.iter().enumerate() {
                let k = grp * LANES + lane;
                if k < self.n {
                    self.log_likelihood[k] += l;
                }
            }
        }
    }
}

/// Work buffers of [`LatentBank::condition`], for one group of candidates.
struct BatchScratch {
    /// `[sample][basis]`: the basis at each lane's phase of the sample.
    phi: Vec<Lanes>,
    /// `[sample][c]`, `c < r + 1`: DoF `d`'s rows of `[G | r]`.
    g: Vec<Lanes>,
    /// `[a][c]`, lower triangle of `[G | r]ᵀ [G | r]` summed over the DoFs: `GᵀG`, `Gᵀr` (row
    /// `r`) and `rᵀr` (at `r, r`).
    gram: Vec<Lanes>,
    /// `[a][c]`, the lower Cholesky factor of `Λ`, then (in place) its inverse.
    chol: Vec<Lanes>,
}

impl LatentBank {
    /// Eq. (5) and (7) in closed form for every candidate at once: the prior conditioned on all
    /// of `values` (one row per sample, one column per DoF of `dofs`), candidate `k` seeing
    /// sample `i` at phase `phases[k * samples + i]`, with observation variance `noise_var`.
    ///
    /// Per lane the arithmetic of [`LowRankGaussian::condition_with_likelihood`]: with
    /// `G = Hᵀ F` and `r = y - Hᵀ μ_w`, the Gram matrix of `[G | r]` over the DoFs (its blocks
    /// are `GᵀG`, `Gᵀr` and `rᵀr`), `Λ = I + GᵀG / σ² = L Lᵀ`,
    /// `log p(y) = -½ (n log 2π + n log σ² + log|Λ| + (rᵀr - bᵀ Λ⁻¹ b / σ²) / σ²)` with `b = Gᵀr`,
    /// and `z ~ N(Λ⁻¹ b / σ², Λ⁻¹)`; `Λ⁻¹ b` by the triangular solves, `Λ⁻¹ = L⁻ᵀ L⁻¹`. The same
    /// posterior to rounding (tested against it). The two products that take most of the time
    /// (`Φ [F_d | μ_d]` and the Gram matrix) are fused multiply-adds, one instruction on CPUs
    /// with AVX2 and FMA and `libm`'s correctly rounded `fma` elsewhere: the same bits on every
    /// CPU. The basis at each lane's phase is a vector exponential per basis function
    /// (`basis_lanes`): a few ulp from the definition, 1e-12 relative from
    /// [`GaussianBasis::eval_into`], whose recurrence drifts in the far tails (tested). The
    /// caller checks the inputs (finite, one phase per candidate and sample, `noise_var > 0`).
    /// A lane whose `Λ` does not factor is redone by
    /// [`LowRankGaussian::condition_with_likelihood`]; `Err(k)` names the first candidate that
    /// fails there too. With no samples the phases name no candidate: the bank is empty.
    pub fn condition(
        prior: &LowRankGaussian,
        basis: &GaussianBasis,
        dofs: &[usize],
        phases: &[f64],
        values: &DMatrix<f64>,
        noise_var: f64,
    ) -> Result<Self, usize> {
        assert_eq!(values.ncols(), dofs.len(), "one column per DoF");
        let s = values.nrows();
        assert!(s == 0 || phases.len().is_multiple_of(s), "one phase per candidate and sample");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has the features this variant is compiled for (checked above)
            return unsafe { Self::condition_avx2(prior, basis, dofs, phases, values, noise_var) };
        }
        Self::condition_groups(prior, basis, dofs, phases, values, noise_var)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn condition_avx2(
        prior: &LowRankGaussian,
        basis: &GaussianBasis,
        dofs: &[usize],
        phases: &[f64],
        values: &DMatrix<f64>,
        noise_var: f64,
    ) -> Result<Self, usize> {
        Self::condition_groups(prior, basis, dofs, phases, values, noise_var)
    }

    /// [`LatentBank::condition`], group by group; inlined into each variant.
    #[inline(always)]
    fn condition_groups(
        prior: &LowRankGaussian,
        basis: &GaussianBasis,
        dofs: &[usize],
        phases: &[f64],
        values: &DMatrix<f64>,
        noise_var: f64,
    ) -> Result<Self, usize> {
        let (r, kb, s) = (prior.rank(), prior.k, values.nrows());
        let n = phases.len().checked_div(s).unwrap_or(0);
        let r1 = r + 1;
        // [F_d | μ_d], row-major, for each observed DoF: Φ times it gives G_d and Φ μ_d together
        // (plain values, broadcast across the lanes as the kernel loads them: a quarter of the
        // bytes of splatted ones, so that it stays in the L1 cache)
        let rows = prior.factor_row_major();
        let mu = prior.mean.as_slice();
        let mut faug = vec![0.0; dofs.len() * kb * r1];
        for (j, &d) in dofs.iter().enumerate() {
            for kk in 0..kb {
                let w = d * kb + kk;
                let out = &mut faug[(j * kb + kk) * r1..(j * kb + kk + 1) * r1];
                out[..r].copy_from_slice(&rows[w * r..(w + 1) * r]);
                out[r] = mu[w];
            }
        }
        let mut bank = LatentBank::prior(r, n);
        bank.observed = s * dofs.len();
        let mut sc = BatchScratch {
            phi: vec![[0.0; LANES]; s * kb],
            g: vec![[0.0; LANES]; s * r1],
            gram: vec![[0.0; LANES]; r1 * r1],
            chol: vec![[0.0; LANES]; r * r],
        };
        let inv_noise = splat(1.0 / noise_var);
        let nobs = (s * dofs.len()) as f64;
        let ll0 = -0.5 * (nobs * LN_2PI + nobs * noise_var.ln());
        for grp in 0..n.div_ceil(LANES) {
            // the basis at each lane's phases (spare lanes repeat the group's first candidate)
            let lane_k: [usize; LANES] = std::array::from_fn(|lane| lane_candidate(grp, lane, n));
            for i in 0..s {
                basis_lanes(basis, lane_k.map(|k| phases[k * s + i]), &mut sc.phi[i * kb..(i + 1) * kb]);
            }
            // the Gram matrix of [G | r], DoF by DoF
            sc.gram.iter_mut().for_each(|v| *v = [0.0; LANES]);
            for j in 0..dofs.len() {
                let fd = &faug[j * kb * r1..(j + 1) * kb * r1];
                // two samples at a time, so that each value of [F_d | μ_d] loaded serves both
                for i in (0..s).step_by(2) {
                    let phi = &sc.phi[i * kb..];
                    if i + 1 < s {
                        let (ga, gb) = sc.g[i * r1..(i + 2) * r1].split_at_mut(r1);
                        for (c0, w) in blocks_of(r1, PAIR_BLOCK) {
                            by_width!(
                                w,
                                basis_times_scalar_rows_2,
                                (&phi[..kb], &phi[kb..2 * kb]),
                                fd,
                                r1,
                                c0,
                                (&mut ga[c0..c0 + w], &mut gb[c0..c0 + w])
                            );
                        }
                    } else {
                        let gi = &mut sc.g[i * r1..(i + 1) * r1];
                        for (c0, w) in blocks(r1) {
                            by_width!(w, basis_times_scalar_rows, &phi[..kb], fd, r1, c0, &mut gi[c0..c0 + w]);
                        }
                    }
                }
                // the last column held Φ μ_d: r_d = y_d - Φ μ_d
                for i in 0..s {
                    sc.g[i * r1 + r] = sub(splat(values[(i, j)]), sc.g[i * r1 + r]);
                }
                for a in 0..r1 {
                    let (g, row) = (&sc.g, &mut sc.gram[a * r1..a * r1 + a + 1]);
                    for (c0, w) in blocks(a + 1) {
                        by_width!(w, column_dots, g, r1, a, c0, &mut row[c0..c0 + w]);
                    }
                }
            }
            // Λ = I + GᵀG / σ² and its Cholesky factor, lane-wise (lower, row-major r × r)
            let (gram, l) = (&sc.gram, &mut sc.chol);
            let mut bad = [false; LANES];
            for a in 0..r {
                for c in 0..=a {
                    let mut v = mul(gram[a * r1 + c], inv_noise);
                    if a == c {
                        v = add(v, splat(1.0));
                    }
                    for m in 0..c {
                        v = sub(v, mul(l[a * r + m], l[c * r + m]));
                    }
                    if a == c {
                        for (b, x) in bad.iter_mut().zip(&v) {
                            *b |= !(*x > 0.0 && x.is_finite());
                        }
                        l[a * r + a] = v.map(f64::sqrt);
                    } else {
                        l[a * r + c] = div(v, l[c * r + c]);
                    }
                }
            }
            // Λ⁻¹ b: L x = b, then Lᵀ x = x, in the group's mean
            let zbar = &mut bank.mean[grp * r..(grp + 1) * r];
            for a in 0..r {
                let mut v = gram[r * r1 + a];
                for m in 0..a {
                    v = sub(v, mul(l[a * r + m], zbar[m]));
                }
                zbar[a] = div(v, l[a * r + a]);
            }
            for a in (0..r).rev() {
                let mut v = zbar[a];
                for m in a + 1..r {
                    v = sub(v, mul(l[m * r + a], zbar[m]));
                }
                zbar[a] = div(v, l[a * r + a]);
            }
            // log p(y) with b·Λ⁻¹b, then the mean Λ⁻¹ b / σ²
            let mut quad = [0.0; LANES];
            for a in 0..r {
                quad = add(quad, mul(gram[r * r1 + a], zbar[a]));
            }
            let quad = mul(sub(gram[r * r1 + r], mul(quad, inv_noise)), inv_noise);
            for zc in zbar.iter_mut() {
                *zc = mul(*zc, inv_noise);
            }
            for lane in 0..LANES {
                let k = grp * LANES + lane;
                if k < n {
                    let logdet: f64 = (0..r).map(|a| 2.0 * l[a * r + a][lane].ln()).sum();
                    bank.log_likelihood[k] = ll0 - 0.5 * (logdet + quad[lane]);
                }
            }
            // L⁻¹ in place (lower), then Λ⁻¹ = L⁻ᵀ L⁻¹ into the group's covariance
            for a in 0..r {
                l[a * r + a] = div(splat(1.0), l[a * r + a]);
                for c in 0..a {
                    // (L⁻¹)[a][c] = -(Σ_{c<=m<a} L[a][m] (L⁻¹)[m][c]) / L[a][a]
                    let mut v = [0.0; LANES];
                    for m in c..a {
                        v = add(v, mul(l[a * r + m], l[m * r + c]));
                    }
                    l[a * r + c] = sub([0.0; LANES], mul(v, l[a * r + a]));
                }
            }
            let cov = &mut bank.cov[grp * r * r..(grp + 1) * r * r];
            for a in 0..r {
                for c in 0..=a {
                    let mut v = [0.0; LANES];
                    for m in a..r {
                        v = add(v, mul(l[m * r + a], l[m * r + c]));
                    }
                    cov[a * r + c] = v;
                    cov[c * r + a] = v;
                }
            }
            // a lane whose Λ does not factor: that candidate by the one-by-one route
            for (lane, _) in bad.iter().enumerate().filter(|(_, b)| **b) {
                let k = grp * LANES + lane;
                if k >= n {
                    continue;
                }
                let obs = Observation { phases: phases[k * s..(k + 1) * s].to_vec(), dofs: dofs.to_vec(), values: values.clone() };
                let (ll, post) = prior.condition_with_likelihood(basis, &obs, noise_var).ok_or(k)?;
                bank.set(k, &post);
                bank.log_likelihood[k] = ll;
            }
        }
        Ok(bank)
    }

    /// Puts `post`'s mean and covariance in candidate `k`'s lane.
    fn set(&mut self, k: usize, post: &LatentPosterior) {
        let (g, lane, r) = (k / LANES, k % LANES, self.r);
        for i in 0..r {
            self.mean[g * r + i][lane] = post.mean[i];
            for j in 0..r {
                self.cov[(g * r + i) * r + j][lane] = post.cov[(i, j)];
            }
        }
    }
}

/// The candidate whose phase lane `lane` of group `grp` computes among `n`: its own, or for a
/// spare lane (past the last candidate) the group's first, whose results are never read.
#[inline(always)]
fn lane_candidate(grp: usize, lane: usize, n: usize) -> usize {
    let k = grp * LANES + lane;
    if k < n { k } else { grp * LANES }
}

/// Most columns per block of the kernels below: twelve accumulators and their operands in the
/// 16 AVX2 registers (the blocks are plain loops, not closures: a closure would not be compiled
/// for AVX2).
const BLOCK: usize = 12;

/// `0..n` in the fewest blocks of at most [`BLOCK`] columns, of balanced widths (20 columns are
/// two blocks of 10, not 12 and 8): `(start, width)`. A block of few columns has too few
/// independent sums to keep the multiply-add units busy.
fn blocks(n: usize) -> impl Iterator<Item = (usize, usize)> {
    blocks_of(n, BLOCK)
}

/// [`blocks`] of at most `most` columns.
fn blocks_of(n: usize, most: usize) -> impl Iterator<Item = (usize, usize)> {
    let nb = n.div_ceil(most);
    (0..nb).map(move |b| (b * n / nb, (b + 1) * n / nb - b * n / nb))
}

/// Calls `$f::<W>(args)` for the run-time width `$w` in `1..=BLOCK`, so that each width's
/// accumulators are a fixed-size array the compiler keeps in registers.
macro_rules! by_width {
    ($w:expr, $f:ident, $($a:expr),*) => {
        match $w {
            1 => $f::<1>($($a),*),
            2 => $f::<2>($($a),*),
            3 => $f::<3>($($a),*),
            4 => $f::<4>($($a),*),
            5 => $f::<5>($($a),*),
            6 => $f::<6>($($a),*),
            7 => $f::<7>($($a),*),
            8 => $f::<8>($($a),*),
            9 => $f::<9>($($a),*),
            10 => $f::<10>($($a),*),
            11 => $f::<11>($($a),*),
            _ => $f::<12>($($a),*),
        }
    };
}
use by_width;

/// `out[t] = Σ_b φ_b rows[b][c0 + t]`: one row of `Φ M` for `W` columns of the row-major `M`
/// (`stride` wide, plain values, each broadcast across the lanes as it is loaded), lane-wise.
#[inline(always)]
fn basis_times_scalar_rows<const W: usize>(phi: &[Lanes], rows: &[f64], stride: usize, c0: usize, out: &mut [Lanes]) {
    let mut acc = [[0.0; LANES]; W];
    for (&ph, row) in phi.iter().zip(rows.chunks_exact(stride)) {
        let m: &[f64; W] = row[c0..c0 + W].try_into().expect("W columns");
        for t in 0..W {
            acc[t] = fused(ph, splat(m[t]), acc[t]);
        }
    }
    out[..W].copy_from_slice(&acc);
}

/// Most columns per block of [`basis_times_scalar_rows_2`]: two accumulators a column.
const PAIR_BLOCK: usize = 6;

/// [`basis_times_scalar_rows`] for two rows of `Φ` at once (`phi.0`, `phi.1`): each value of
/// `M` loaded and broadcast once for both.
#[inline(always)]
fn basis_times_scalar_rows_2<const W: usize>(
    phi: (&[Lanes], &[Lanes]),
    rows: &[f64],
    stride: usize,
    c0: usize,
    out: (&mut [Lanes], &mut [Lanes]),
) {
    let (mut acc_a, mut acc_b) = ([[0.0; LANES]; W], [[0.0; LANES]; W]);
    for ((&pa, &pb), row) in phi.0.iter().zip(phi.1).zip(rows.chunks_exact(stride)) {
        let m: &[f64; W] = row[c0..c0 + W].try_into().expect("W columns");
        for t in 0..W {
            let v = splat(m[t]);
            acc_a[t] = fused(pa, v, acc_a[t]);
            acc_b[t] = fused(pb, v, acc_b[t]);
        }
    }
    out.0[..W].copy_from_slice(&acc_a);
    out.1[..W].copy_from_slice(&acc_b);
}

/// `out[t] = Σ_c x[c] m[c][c0 + t]` over the rows of the row-major `m` (`stride` wide, as many
/// rows as `x` has entries): `W` entries of `xᵀ M`, lane-wise.
#[inline(always)]
fn weighted_rows<const W: usize>(x: &[Lanes], m: &[Lanes], stride: usize, c0: usize, out: &mut [Lanes]) {
    let mut acc = [[0.0; LANES]; W];
    for (&xc, row) in x.iter().zip(m.chunks_exact(stride)) {
        let mr: &[Lanes; W] = row[c0..c0 + W].try_into().expect("W columns");
        for t in 0..W {
            acc[t] = fused(xc, mr[t], acc[t]);
        }
    }
    out[..W].copy_from_slice(&acc);
}

/// `out[t] += Σ_i g[i][a] g[i][c0 + t]` over the rows of the row-major `g` (`stride` wide):
/// `W` entries of row `a` of `gᵀ g`, lane-wise.
#[inline(always)]
fn column_dots<const W: usize>(g: &[Lanes], stride: usize, a: usize, c0: usize, out: &mut [Lanes]) {
    let mut acc = [[0.0; LANES]; W];
    for row in g.chunks_exact(stride) {
        let x = row[a];
        let m: &[Lanes; W] = row[c0..c0 + W].try_into().expect("W columns");
        for t in 0..W {
            acc[t] = fused(x, m[t], acc[t]);
        }
    }
    for t in 0..W {
        out[t] = add(out[t], acc[t]);
    }
}

/// `φ(z)` of every basis function at each lane's phase `z[lane]` ([`GaussianBasis::eval_into`]
/// lane-wise): `out[b][lane] = exp(-(z - c_b)² / 2h)`, divided by the lane's sum when the
/// basis is normalised. Each exponential is [`exp_nonpositive`] over the lanes, so a group's
/// basis costs one vector exponential per function where the scalar route took a call per
/// lane. The values are a few units in the last place from the definition and within 1e-12
/// relative of `eval_into`'s recurrence, which drifts further in the far tails (tested).
#[inline(always)]
fn basis_lanes(basis: &GaussianBasis, z: Lanes, out: &mut [Lanes]) {
    let inv = splat(-0.5 / basis.width);
    for (o, &c) in out.iter_mut().zip(&basis.centers) {
        let d = sub(z, splat(c));
        *o = exp_nonpositive(mul(mul(d, d), inv));
    }
    if basis.normalized {
        let mut sum = [0.0; LANES];
        for o in out.iter() {
            sum = add(sum, *o);
        }
        // a lane whose activations all underflow stays 0, as in `eval_into`
        let scale = sum.map(|s| if s > 0.0 { 1.0 / s } else { 1.0 });
        for o in out.iter_mut() {
            *o = mul(*o, scale);
        }
    }
}

/// `e^x` lane-wise for `x <= 0` (and `-∞`): `2^k e^f` with `k` the integer nearest `x / ln 2`
/// and `f = x - k ln 2` (`|f| <= ln 2 / 2`, `ln 2` in two parts so that `f` is exact to
/// rounding), `e^f` by its Taylor polynomial to degree 13 (remainder below 1e-17), and `2^k`
/// built from its exponent bits in two halves so that results below `f64::MIN_POSITIVE` come
/// out subnormal as `f64::exp`'s do. Within 2 ulp of `f64::exp` (tested); plain arithmetic and
/// fused multiply-adds only, so the same bits on every CPU. Below -745.2 the result is 0.
#[inline(always)]
fn exp_nonpositive(x: Lanes) -> Lanes {
    // ln 2's leading 32 bits (so that k ln2_hi is exact for |k| < 2^11) and the rest, fdlibm's
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // round to nearest by adding and subtracting 1.5 · 2^52 (exact for |x / ln 2| < 2^51)
    const ROUND: f64 = 6_755_399_441_055_744.0;
    // below this e^x is under half the least subnormal: 0 (and -∞ stays out of the integer
    // conversion)
    let x = x.map(|v| v.max(-746.0));
    let k = sub(fused(x, splat(std::f64::consts::LOG2_E), splat(ROUND)), splat(ROUND));
    let f = fused(k, splat(-LN2_LO), fused(k, splat(-LN2_HI), x));
    // Horner from 1/13! down to 1
    let mut p = splat(1.0 / 6_227_020_800.0);
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = fused(p, f, splat(c));
    }
    // 2^k = 2^(k/2) 2^(k - k/2), each half a normal number for k >= -1077
    let mut out = [0.0; LANES];
    for lane in 0..LANES {
        let k = k[lane] as i64;
        let (k1, k2) = (k / 2, k - k / 2);
        let two = |e: i64| f64::from_bits(((e + 1023) as u64) << 52);
        out[lane] = p[lane] * two(k1) * two(k2);
    }
    out
}

// Lane-wise arithmetic: one vector instruction each where the CPU has the width.
#[inline(always)]
fn splat(x: f64) -> Lanes {
    [x; LANES]
}
#[inline(always)]
fn add(a: Lanes, b: Lanes) -> Lanes {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
}
#[inline(always)]
fn sub(a: Lanes, b: Lanes) -> Lanes {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3]]
}
#[inline(always)]
fn mul(a: Lanes, b: Lanes) -> Lanes {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]]
}
/// `a b + c` rounded once (IEEE 754's fused multiply-add): one instruction where the variant
/// has FMA, the same bits by `libm`'s `fma` elsewhere (slowly: only CPUs without AVX2 take
/// that route).
#[inline(always)]
fn fused(a: Lanes, b: Lanes, c: Lanes) -> Lanes {
    [a[0].mul_add(b[0], c[0]), a[1].mul_add(b[1], c[1]), a[2].mul_add(b[2], c[2]), a[3].mul_add(b[3], c[3])]
}
#[inline(always)]
fn neg(a: Lanes) -> Lanes {
    [-a[0], -a[1], -a[2], -a[3]]
}
#[inline(always)]
fn div(a: Lanes, b: Lanes) -> Lanes {
    [a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A prior of rank `r` over 3 DoFs of `k` basis functions, deterministic.
    fn prior(k: usize, r: usize) -> (LowRankGaussian, GaussianBasis) {
        let n = 3 * k;
        let mut s = 7u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let f = DMatrix::from_fn(n, r, |_, _| 0.1 * next());
        let mean = DVector::from_fn(n, |_, _| next());
        let g = LowRankGaussian::from_covariance(mean, &(&f * f.transpose()), k, 1e-12).unwrap();
        (g, GaussianBasis::linspace(k, GaussianBasis::default_width(k, false), false))
    }

    fn close(a: f64, b: f64) -> bool {
        (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-10 * b.abs().max(1.0)
    }

    /// Every lane of the bank against [`LowRankGaussian::update_with`] on that candidate alone.
    fn check_against_one_by_one(bank: &LatentBank, posts: &[LatentPosterior]) {
        assert_eq!(bank.len(), posts.len());
        for (k, want) in posts.iter().enumerate() {
            let got = bank.posterior(k);
            assert!(close(got.log_likelihood, want.log_likelihood), "candidate {k}: {} vs {}", got.log_likelihood, want.log_likelihood);
            assert_eq!(got.observed, want.observed);
            for (a, b) in got.mean.iter().zip(want.mean.iter()).chain(got.cov.iter().zip(want.cov.iter())) {
                assert!(close(*a, *b), "candidate {k}: {a} vs {b}");
            }
        }
    }

    /// Distance in units in the last place between two non-negative doubles.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn the_lane_wise_exponential_is_within_2_ulp_of_f64_exp_down_to_the_subnormals() {
        let mut worst = 0;
        // every 1e-3 from 0 to -746, and points around the edges
        let mut xs: Vec<f64> = (0..=746_000).map(|i| -(i as f64) * 1e-3).collect();
        xs.extend([
            -0.0,
            -1e-300,
            -5e-324,
            -0.346_573_590_279_972_6,
            -708.396_418_532_264,
            -709.1,
            -744.4,
            -745.133_219_101_941_1,
            -745.2,
            -1e6,
            f64::NEG_INFINITY,
        ]);
        for chunk in xs.chunks(LANES) {
            let mut x = [chunk[0]; LANES];
            x[..chunk.len()].copy_from_slice(chunk);
            let got = exp_nonpositive(x);
            for (g, v) in got.iter().zip(&x) {
                let want = v.exp();
                let u = ulps(*g, want);
                assert!(u <= 2, "exp({v:e}): {g:e} vs {want:e}, {u} ulp");
                worst = worst.max(u);
            }
        }
        assert_eq!(exp_nonpositive([0.0; LANES]), [1.0; LANES]);
        assert_eq!(exp_nonpositive([f64::NEG_INFINITY; LANES]), [0.0; LANES]);
        eprintln!("worst {worst} ulp");
    }

    #[test]
    fn the_lane_wise_basis_is_the_definition_to_a_few_ulp_and_eval_into_to_1e_12() {
        let uneven = GaussianBasis { centers: vec![-0.1, 0.2, 0.25, 0.7, 1.3], width: 0.02, normalized: true };
        for basis in [
            GaussianBasis::linspace(20, GaussianBasis::default_width(20, false), false),
            GaussianBasis::linspace(20, GaussianBasis::default_width(20, true), true),
            GaussianBasis::linspace(60, 1e-4, false),
            uneven,
        ] {
            let mut out = vec![[0.0; LANES]; basis.len()];
            let mut one = vec![0.0; basis.len()];
            for i in 0..100 {
                let z: Lanes = std::array::from_fn(|lane| -0.2 + 1.4 * (4 * i + lane) as f64 / 400.0);
                basis_lanes(&basis, z, &mut out);
                for (lane, &zl) in z.iter().enumerate() {
                    // the definition with f64::exp (the same argument, so that only the
                    // exponentials differ): to a few ulp
                    let direct: Vec<f64> = basis.centers.iter().map(|c| ((zl - c) * (zl - c) * (-0.5 / basis.width)).exp()).collect();
                    let sum: f64 = if basis.normalized { direct.iter().sum() } else { 1.0 };
                    // eval_into's recurrence (evenly spaced centres) drifts further in the far
                    // tails, about 1e-14 relative 13 centres away
                    basis.eval_into(zl, &mut one);
                    for (b, (o, w)) in out.iter().zip(&one).enumerate() {
                        let d = direct[b] / sum;
                        assert!((o[lane] - d).abs() <= 1e-15 * d + 1e-310, "φ_{b}({zl}) of {basis:?}: {} vs {d} by definition", o[lane]);
                        assert!((o[lane] - w).abs() <= 1e-12 * w.abs() + 1e-300, "φ_{b}({zl}) of {basis:?}: {} vs {w}", o[lane]);
                    }
                }
            }
        }
    }

    #[test]
    fn the_kernels_blocks_cover_the_columns_in_balanced_widths() {
        for n in 0..40 {
            let b: Vec<(usize, usize)> = blocks(n).collect();
            assert_eq!(b.len(), n.div_ceil(BLOCK), "{n} columns: {b:?}");
            assert_eq!(b.iter().map(|x| x.1).sum::<usize>(), n);
            for (i, &(start, w)) in b.iter().enumerate() {
                assert_eq!(start, b[..i].iter().map(|x| x.1).sum::<usize>(), "{n} columns: {b:?}");
                assert!((1..=BLOCK).contains(&w) && w + 1 >= n.div_ceil(b.len()), "{n} columns: {b:?}");
            }
        }
        assert_eq!(blocks(20).collect::<Vec<_>>(), [(0, 10), (10, 10)]);
    }

    #[test]
    fn the_bank_updates_every_candidate_as_the_one_by_one_update_does() {
        // ranks within one of the kernels' column blocks, filling it and across two; samples of
        // 3 DoFs, 2 and 1
        for (r, dofs) in [(9, &[0, 1, 2][..]), (3, &[0, 1, 2]), (12, &[2, 0]), (19, &[0, 1, 2]), (9, &[1])] {
            let (g, basis) = prior(12, r);
            // 7 candidates: a spare lane in the second group
            let durations = [0.7, 0.8, 0.9, 1.0, 1.15, 1.3, 1.45];
            let mut bank = LatentBank::prior(g.rank(), durations.len());
            let mut posts = vec![g.prior_latent(); durations.len()];
            let mut scratch = BankScratch::default();
            let mut one = crate::promp::UpdateScratch::new(&g);
            for step in 0..25 {
                let t = 0.05 * step as f64;
                let y = [0.3 * t, -0.2 * t * t, 0.05 + 0.01 * step as f64];
                let y = &y[..dofs.len()];
                let phases: Vec<f64> = durations.iter().map(|d| (t / d).clamp(0.0, 1.0)).collect();
                bank.update(&g, &basis, dofs, &phases, y, 1e-3, &mut scratch);
                for (post, z) in posts.iter_mut().zip(&phases) {
                    g.update_with(&basis, post, dofs, *z, y, 1e-3, &mut one);
                }
                check_against_one_by_one(&bank, &posts);
            }
        }
        let (g, basis) = prior(12, 9);
        let durations = [0.7, 0.8, 0.9, 1.0, 1.15, 1.3, 1.45];
        let mut posts = vec![g.prior_latent(); durations.len()];
        let mut one = crate::promp::UpdateScratch::new(&g);
        for step in 0..25 {
            let t = 0.05 * step as f64;
            for (post, d) in posts.iter_mut().zip(&durations) {
                g.update_with(&basis, post, &[0, 1, 2], (t / d).clamp(0.0, 1.0), &[0.3 * t, -0.2 * t * t, 0.05], 1e-3, &mut one);
            }
        }
        // and a bank made from posteriors holds them
        let again = LatentBank::from_posteriors(&posts);
        check_against_one_by_one(&again, &posts);
        assert_eq!(again.posterior(6), posts[6]);
    }

    #[test]
    fn the_portable_and_the_avx2_builds_give_the_same_bits() {
        for dofs in [&[0, 1, 2][..], &[1, 2]] {
            let (g, basis) = prior(12, 9);
            let (mut portable, mut dispatched) = (LatentBank::prior(g.rank(), 6), LatentBank::prior(g.rank(), 6));
            let (mut a, mut b) = (BankScratch::default(), BankScratch::default());
            for step in 0..20 {
                let t = 0.06 * step as f64;
                let y = [0.3 * t, -0.2 * t * t, 0.05 + 0.01 * step as f64];
                let y = &y[..dofs.len()];
                let phases: Vec<f64> = (0..6).map(|k| (t / (0.8 + 0.1 * k as f64)).min(1.0)).collect();
                portable.update_groups(&g, &basis, dofs, &phases, y, 1e-3, &mut a);
                portable.observed += dofs.len();
                dispatched.update(&g, &basis, dofs, &phases, y, 1e-3, &mut b);
            }
            assert_eq!(portable, dispatched);
        }
    }

    #[test]
    fn a_candidate_whose_innovation_covariance_does_not_factor_falls_back_to_the_one_by_one_update() {
        let (g, basis) = prior(10, 6);
        let r = g.rank();
        let mut posts = vec![g.prior_latent(); 5];
        // candidate 2's covariance is no covariance (negative definite): S = G P Gᵀ + σ² < 0
        posts[2].cov = DMatrix::identity(r, r) * -1.0;
        let mut bank = LatentBank::from_posteriors(&posts);
        let (dofs, y, phases) = ([0, 1, 2], [0.1, 0.2, 0.3], [0.2, 0.25, 0.3, 0.35, 0.4]);
        bank.update(&g, &basis, &dofs, &phases, &y, 1e-4, &mut BankScratch::default());
        let mut one = crate::promp::UpdateScratch::new(&g);
        for (post, z) in posts.iter_mut().zip(&phases) {
            g.update_with(&basis, post, &dofs, *z, &y, 1e-4, &mut one);
        }
        assert!(posts[2].log_likelihood.is_nan(), "the definition gives no likelihood there");
        check_against_one_by_one(&bank, &posts);
    }

    /// A few samples of three DoFs, and every candidate's phases of them (candidate-major).
    fn batch_input(durations: &[f64], s: usize) -> (DMatrix<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..s).map(|i| 0.04 * i as f64).collect();
        let y = DMatrix::from_fn(s, 3, |i, j| [0.3 * t[i], -0.2 * t[i] * t[i], 0.05 + 0.01 * i as f64][j]);
        let phases = durations.iter().flat_map(|d| t.iter().map(move |t| (t / d).clamp(0.0, 1.0))).collect();
        (y, phases)
    }

    #[test]
    fn the_batch_conditions_every_candidate_as_condition_with_likelihood_does() {
        for (k, r, s) in [(12, 9, 30), (20, 19, 30), (10, 6, 1), (12, 9, 7), (14, 25, 30)] {
            // at rank 25 (three column blocks) with σ² = 1e-6, Λ's condition amplifies the
            // rounding of the sums' order alone past 1e-10 (2e-10, the same basis values in
            // both routes); the other sizes agree within 2e-11 at both noises, so that rank is
            // checked at 1e-3 only
            let noises: &[f64] = if r > 20 { &[1e-3] } else { &[1e-3, 1e-6] };
            let (g, basis) = prior(k, r);
            // 7 candidates (a spare lane), the longer samples past some candidates' ends
            let durations = [0.5, 0.7, 0.8, 0.9, 1.0, 1.15, 1.3];
            let (y, phases) = batch_input(&durations, s);
            for &noise in noises {
                let bank = LatentBank::condition(&g, &basis, &[0, 1, 2], &phases, &y, noise).unwrap();
                let want: Vec<LatentPosterior> = (0..durations.len())
                    .map(|c| {
                        let o = Observation { phases: phases[c * s..(c + 1) * s].to_vec(), dofs: vec![0, 1, 2], values: y.clone() };
                        g.condition(&basis, &o, noise).unwrap()
                    })
                    .collect();
                check_against_one_by_one(&bank, &want);
            }
        }
    }

    #[test]
    fn the_batch_equals_folding_the_samples_in_one_by_one() {
        let (g, basis) = prior(12, 9);
        let durations = [0.6, 0.9, 1.2, 1.5, 1.8];
        let (y, phases) = batch_input(&durations, 20);
        let batch = LatentBank::condition(&g, &basis, &[0, 1, 2], &phases, &y, 1e-3).unwrap();
        let mut folded = LatentBank::prior(g.rank(), durations.len());
        let mut scratch = BankScratch::default();
        for i in 0..20 {
            let z: Vec<f64> = (0..durations.len()).map(|c| phases[c * 20 + i]).collect();
            let v: Vec<f64> = y.row(i).iter().copied().collect();
            folded.update(&g, &basis, &[0, 1, 2], &z, &v, 1e-3, &mut scratch);
        }
        let want: Vec<LatentPosterior> = (0..durations.len()).map(|c| folded.posterior(c)).collect();
        // the two routes round differently: equal to 1e-8 relative, not to the last bits
        for (c, w) in want.iter().enumerate() {
            let got = batch.posterior(c);
            assert_eq!(got.observed, w.observed);
            assert!((got.log_likelihood - w.log_likelihood).abs() < 1e-8 * w.log_likelihood.abs().max(1.0), "{c}");
            for (a, b) in got.mean.iter().zip(w.mean.iter()).chain(got.cov.iter().zip(w.cov.iter())) {
                assert!((a - b).abs() < 1e-8 * b.abs().max(1.0), "candidate {c}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn the_portable_and_the_avx2_batch_give_the_same_bits() {
        let (g, basis) = prior(20, 19);
        let (y, phases) = batch_input(&[0.8, 0.9, 1.0, 1.1, 1.2, 1.3], 30);
        let portable = LatentBank::condition_groups(&g, &basis, &[0, 1, 2], &phases, &y, 1e-4).unwrap();
        let dispatched = LatentBank::condition(&g, &basis, &[0, 1, 2], &phases, &y, 1e-4).unwrap();
        assert_eq!(portable, dispatched);
    }

    #[test]
    fn a_batch_whose_precision_does_not_factor_names_the_candidate() {
        let (g, basis) = prior(10, 6);
        let (y, phases) = batch_input(&[0.8, 1.0, 1.2], 10);
        // σ² so small that GᵀG / σ² overflows: Λ is not a finite positive definite matrix, for
        // the lane-wise factor nor for condition_with_likelihood's
        assert_eq!(LatentBank::condition(&g, &basis, &[0, 1, 2], &phases, &y, 1e-320), Err(0));
        // no candidates: an empty bank
        let empty = LatentBank::condition(&g, &basis, &[0, 1, 2], &[], &y, 1e-3).unwrap();
        assert!(empty.is_empty());
    }
}
