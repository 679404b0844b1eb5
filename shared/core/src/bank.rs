//! The latent posteriors of many phase candidates of one primitive, updated together: the
//! incremental eq. (7) of [`LowRankGaussian::update_with`] for every candidate of a
//! [`crate::phase::PhaseTracker`] at once.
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
//! `u = L⁻¹ e`, `z̄ += Q u`, `P -= Q Qᵀ`, `log p = -½ (p log 2π + log|S| + uᵀu)`) with its sums
//! taken in plain order: the same posterior to rounding (tested against it), and the same
//! bits on every CPU (no fused multiply-adds; the AVX2 build only widens the vectors).

use crate::basis::GaussianBasis;
use crate::promp::{LN_2PI, LatentPosterior, LowRankGaussian};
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
    one: Vec<f64>,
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
                let k = g * LANES + lane;
                let p = &posts[if k < posts.len() { k } else { g * LANES }];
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
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature this variant is compiled for (checked above)
            unsafe { self.update_avx2(prior, basis, dofs, phases, values, noise_var, scratch) };
            self.observed += dofs.len();
            return;
        }
        self.update_groups(prior, basis, dofs, phases, values, noise_var, scratch);
        self.observed += dofs.len();
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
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
        let BankScratch { one, phi, g, pg, e, chol } = scratch;
        one.resize(kb, 0.0);
        phi.resize(kb, [0.0; LANES]);
        g.resize(p * r, [0.0; LANES]);
        pg.resize(p * r, [0.0; LANES]);
        e.resize(p, [0.0; LANES]);
        chol.resize(p * p, [0.0; LANES]);
        let rows = prior.factor_row_major();
        let mu = prior.mean.as_slice();
        let noise: Lanes = [noise_var; LANES];
        for grp in 0..self.n.div_ceil(LANES) {
            // the basis at each lane's phase
            for lane in 0..LANES {
                let k = grp * LANES + lane;
                basis.eval_into(phases[if k < self.n { k } else { grp * LANES }], one);
                for (ph, &v) in phi.iter_mut().zip(one.iter()) {
                    ph[lane] = v;
                }
            }
            let zbar = &mut self.mean[grp * r..(grp + 1) * r];
            let cov = &mut self.cov[grp * r * r..(grp + 1) * r * r];
            // G's rows (g_j[c] = Σ_kk φ_kk F[d_j k + kk][c]) and the innovations
            // e_j = y_j - φᵀ μ[d_j] - g_j · z̄
            for (j, (&d, &y)) in dofs.iter().zip(values).enumerate() {
                let gj = &mut g[j * r..(j + 1) * r];
                gj.iter_mut().for_each(|v| *v = [0.0; LANES]);
                let mut m: Lanes = [0.0; LANES];
                for (kk, &ph) in phi.iter().enumerate() {
                    let row = d * kb + kk;
                    m = add(m, mul(ph, splat(mu[row])));
                    for (gc, &f) in gj.iter_mut().zip(&rows[row * r..(row + 1) * r]) {
                        *gc = add(*gc, mul(ph, splat(f)));
                    }
                }
                let mut dot: Lanes = [0.0; LANES];
                for (gc, zc) in gj.iter().zip(zbar.iter()) {
                    dot = add(dot, mul(*gc, *zc));
                }
                e[j] = sub(sub(splat(y), m), dot);
            }
            // P Gᵀ: pg_j += g_j[c] P[:, c], by P's rows (P symmetric: row c is column c), so
            // that the sums are independent of each other, not one chain per element
            pg.iter_mut().for_each(|v| *v = [0.0; LANES]);
            for c in 0..r {
                let prow = &cov[c * r..(c + 1) * r];
                if p == 3 {
                    // the three rows in one pass over P's row
                    let (o0, rest) = pg.split_at_mut(r);
                    let (o1, o2) = rest.split_at_mut(r);
                    let (a, b, d) = (g[c], g[r + c], g[2 * r + c]);
                    for (((x, y), z), pc) in o0.iter_mut().zip(o1.iter_mut()).zip(o2[..r].iter_mut()).zip(prow) {
                        *x = add(*x, mul(*pc, a));
                        *y = add(*y, mul(*pc, b));
                        *z = add(*z, mul(*pc, d));
                    }
                    continue;
                }
                for j in 0..p {
                    let gjc = g[j * r + c];
                    for (o, pc) in pg[j * r..(j + 1) * r].iter_mut().zip(prow) {
                        *o = add(*o, mul(*pc, gjc));
                    }
                }
            }
            // S = G P Gᵀ + σ² I and its Cholesky factor, lane-wise (lower, row-major p × p)
            let mut bad = false;
            for j in 0..p {
                for k in 0..=j {
                    let mut v: Lanes = [0.0; LANES];
                    for (gc, pc) in g[j * r..(j + 1) * r].iter().zip(&pg[k * r..(k + 1) * r]) {
                        v = add(v, mul(*gc, *pc));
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
                    *zc = add(*zc, mul(*q, u));
                }
            }
            for i in 0..r {
                let prow = &mut cov[i * r..(i + 1) * r];
                if p == 3 {
                    // the three rows in one pass over P's row
                    let (q0, q1, q2) = (&pg[..r], &pg[r..2 * r], &pg[2 * r..3 * r]);
                    let (a, b, d) = (q0[i], q1[i], q2[i]);
                    for (((o, x), y), z) in prow.iter_mut().zip(q0).zip(q1).zip(q2) {
                        *o = sub(*o, add(add(mul(a, *x), mul(b, *y)), mul(d, *z)));
                    }
                    continue;
                }
                for j in 0..p {
                    let qi = pg[j * r + i];
                    for (o, q) in prow.iter_mut().zip(&pg[j * r..(j + 1) * r]) {
                        *o = sub(*o, mul(qi, *q));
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

    #[test]
    fn the_bank_updates_every_candidate_as_the_one_by_one_update_does() {
        let (g, basis) = prior(12, 9);
        let r = g.rank();
        let dofs = [0, 1, 2];
        // 7 candidates: a spare lane in the second group
        let durations = [0.7, 0.8, 0.9, 1.0, 1.15, 1.3, 1.45];
        let mut bank = LatentBank::prior(r, durations.len());
        let mut posts = vec![g.prior_latent(); durations.len()];
        let mut scratch = BankScratch::default();
        let mut one = crate::promp::UpdateScratch::new(&g);
        for step in 0..25 {
            let t = 0.05 * step as f64;
            let y = [0.3 * t, -0.2 * t * t, 0.05 + 0.01 * step as f64];
            let phases: Vec<f64> = durations.iter().map(|d| (t / d).clamp(0.0, 1.0)).collect();
            bank.update(&g, &basis, &dofs, &phases, &y, 1e-3, &mut scratch);
            for (post, z) in posts.iter_mut().zip(&phases) {
                g.update_with(&basis, post, &dofs, *z, &y, 1e-3, &mut one);
            }
            check_against_one_by_one(&bank, &posts);
        }
        // and a bank made from posteriors holds them
        let again = LatentBank::from_posteriors(&posts);
        check_against_one_by_one(&again, &posts);
        assert_eq!(again.posterior(6), posts[6]);
    }

    #[test]
    fn the_portable_and_the_avx2_builds_give_the_same_bits() {
        let (g, basis) = prior(12, 9);
        let (mut portable, mut dispatched) = (LatentBank::prior(g.rank(), 6), LatentBank::prior(g.rank(), 6));
        let (mut a, mut b) = (BankScratch::default(), BankScratch::default());
        for step in 0..20 {
            let t = 0.06 * step as f64;
            let y = [0.3 * t, -0.2 * t * t, 0.05 + 0.01 * step as f64];
            let phases: Vec<f64> = (0..6).map(|k| (t / (0.8 + 0.1 * k as f64)).min(1.0)).collect();
            portable.update_groups(&g, &basis, &[0, 1, 2], &phases, &y, 1e-3, &mut a);
            portable.observed += 3;
            dispatched.update(&g, &basis, &[0, 1, 2], &phases, &y, 1e-3, &mut b);
        }
        assert_eq!(portable, dispatched);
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
}
