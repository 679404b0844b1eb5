//! Cross-check against numbers computed by an independent ProMP implementation
//! (`movement_primitives` 0.9.1 from PyPI; see `../shared/reference/README.md`).

use aip_core::basis::{GaussianBasis, ridge_fit};
use aip_core::promp::{self, LowRankGaussian, Observation};
use nalgebra::{DMatrix, DVector};
use serde_json::Value;

fn golden() -> Value {
    serde_json::from_str(include_str!("data/movement_primitives_0.9.1_golden.json")).unwrap()
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol, "{what}[{i}]: ours {x} vs reference {y}");
    }
}

fn t_grid(g: &Value) -> Vec<f64> {
    vec_of(&g["T"])
}

fn basis(g: &Value) -> GaussianBasis {
    let k = g["K"].as_u64().unwrap() as usize;
    GaussianBasis::linspace(k, g["h"].as_f64().unwrap(), true)
}

#[test]
fn basis_matches_movement_primitives() {
    let g = golden();
    let b = basis(&g);
    let t = vec_of(&g["T"]);
    let phi = b.design(&t); // T x K; theirs is K x T
    for (k, row) in g["Phi"].as_array().unwrap().iter().enumerate() {
        let ours: Vec<f64> = phi.column(k).iter().copied().collect();
        close(&ours, &vec_of(row), 1e-14, &format!("Phi[{k}]"));
    }
}

#[test]
fn ridge_fit_matches_movement_primitives() {
    let g = golden();
    let b = basis(&g);
    let t = vec_of(&g["T"]);
    let y: Vec<f64> = t.iter().map(|z| (2.0 * std::f64::consts::PI * z).sin()).collect();
    let w = ridge_fit(&b, &t, &y, 1e-12).unwrap();
    close(w.as_slice(), &vec_of(&g["w_sin"]), 1e-9, "w_sin");
    let recon = b.design(&t) * &w;
    close(recon.as_slice(), &vec_of(&g["recon_sin"]), 1e-9, "recon_sin");
}

#[test]
fn conditioning_matches_movement_primitives() {
    let g = golden();
    let b = basis(&g);
    let k = b.len();
    let n = 2 * k;
    let mean = DVector::zeros(n);
    let cov = DMatrix::identity(n, n);
    let y = DVector::from_vec(vec![0.3, -0.2]);
    let ht = promp::observation_matrix(&b, 2, &[0, 1], &[0.5]);
    let (mw, cw) = promp::condition_dense(&mean, &cov, &ht, &y, 1e-2).unwrap();
    close(mw.as_slice(), &vec_of(&g["cond_mean_w"]), 1e-12, "cond_mean_w (dense eq. 7)");
    let diag: Vec<f64> = cw.diagonal().iter().copied().collect();
    close(&diag, &vec_of(&g["cond_cov_diag"]), 1e-12, "cond_cov_diag (dense eq. 7)");

    // the fast low-rank path gives the same posterior
    let lr = LowRankGaussian::from_covariance(mean, &cov, k, 1e-12).unwrap();
    let obs = Observation { phases: vec![0.5], dofs: vec![0, 1], values: DMatrix::from_row_slice(1, 2, &[0.3, -0.2]) };
    let post = lr.condition(&b, &obs, 1e-2).unwrap();
    close(lr.weight_mean(&post).as_slice(), &vec_of(&g["cond_mean_w"]), 1e-12, "cond_mean_w (low rank)");
    let diag: Vec<f64> = lr.weight_covariance(&post).diagonal().iter().copied().collect();
    close(&diag, &vec_of(&g["cond_cov_diag"]), 1e-12, "cond_cov_diag (low rank)");
    // `cond_mean_traj_t0.5` is, despite its name, the posterior mean at T[3] = 0.6 of the
    // reference's phase grid (equal to T[2] = 0.4 by symmetry): phi(0.6)^T w+ reproduces it to
    // 1e-12, phi(0.5)^T w+ gives 0.2957. We check the grid point it was computed at.
    let traj = lr.mean_trajectory(&b, &post, &[0, 1], &[t_grid(&g)[3], t_grid(&g)[2], 0.5]);
    let reference = vec_of(&g["cond_mean_traj_t0.5"]);
    close(&[traj[(0, 0)], traj[(0, 1)]], &reference, 1e-12, "cond_mean_traj at T[3]");
    close(&[traj[(1, 0)], traj[(1, 1)]], &reference, 1e-12, "cond_mean_traj at T[2]");
    // and at z = 0.5 itself, the closed form phi(0.5)^T w+ from the reference's own weights
    let phi = b.eval(0.5);
    let w = vec_of(&g["cond_mean_w"]);
    let expect0: f64 = (0..k).map(|i| phi[i] * w[i]).sum();
    assert!((traj[(2, 0)] - expect0).abs() < 1e-12);
}
