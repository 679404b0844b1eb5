//! Small numerical helpers.

/// `log Σ exp(x_i)`, computed without overflow. `-∞` for an empty slice or all `-∞`.
pub fn log_sum_exp(xs: &[f64]) -> f64 {
    let m = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    if m == f64::INFINITY {
        return m;
    }
    m + xs.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// Eq. (4) normalised: `p(n | y) = p(y | n) p(n) / Σ_m p(y | m) p(m)` from log-likelihoods and
/// log-priors, with log-sum-exp so that likelihoods of `e^-1000` still compare.
pub fn posterior_from_log(log_lik: &[f64], log_prior: &[f64]) -> Vec<f64> {
    assert_eq!(log_lik.len(), log_prior.len());
    let joint: Vec<f64> = log_lik.iter().zip(log_prior).map(|(l, p)| l + p).collect();
    let z = log_sum_exp(&joint);
    if !z.is_finite() {
        // nothing is possible (all -inf) or everything overflowed: fall back to the prior
        let zp = log_sum_exp(log_prior);
        return log_prior.iter().map(|p| (p - zp).exp()).collect();
    }
    joint.iter().map(|j| (j - z).exp()).collect()
}

/// Mean and sample standard deviation (`1/(n-1)`; 0 for fewer than two values).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (m, 0.0);
    }
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_sum_exp_is_stable() {
        assert!((log_sum_exp(&[-1000.0, -1000.0]) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert!((log_sum_exp(&[1000.0, 0.0]) - 1000.0).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
    }

    #[test]
    fn posterior_is_normalised_and_respects_the_prior() {
        let p = posterior_from_log(&[-1000.0, -1001.0], &[0.5f64.ln(), 0.5f64.ln()]);
        assert!((p[0] - 1.0 / (1.0 + (-1f64).exp())).abs() < 1e-12);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let p = posterior_from_log(&[0.0, 0.0], &[0.9f64.ln(), 0.1f64.ln()]);
        assert!((p[0] - 0.9).abs() < 1e-12);
        let p = posterior_from_log(&[f64::NEG_INFINITY, f64::NEG_INFINITY], &[0.25f64.ln(), 0.75f64.ln()]);
        assert!((p[1] - 0.75).abs() < 1e-12);
    }

    #[test]
    fn mean_std_matches_hand_computation() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }
}
