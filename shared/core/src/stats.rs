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

/// Eq. (4)'s `p(n)` from what the task says comes next: `ln((1 - λ) P(n) + λ / N)` for the
/// `N` interactions, where `P(n)` is the sequence forecast's probability of interaction `n`'s
/// type (`aip_core::forecast`, renormalised over these interactions) and `λ = floor` mixes in
/// the uniform prior, so that an interaction the task rules out (`P(n) = 0`) can still be
/// recognised from the movement should the human do it anyway. The paper's eq. (4) with its
/// uniform `p(n)` is `floor = 1`, and the result when `probs` carry no probability (eq. (1)'s
/// prediction has none). `None` when `floor` is not in `[0, 1]` or a probability is negative or
/// not finite.
pub fn task_log_prior(probs: &[f64], floor: f64) -> Option<Vec<f64>> {
    if !(0.0..=1.0).contains(&floor) || probs.iter().any(|p| !p.is_finite() || *p < 0.0) {
        return None;
    }
    let n = probs.len() as f64;
    let total: f64 = probs.iter().sum();
    if total <= 0.0 {
        return Some(vec![-n.ln(); probs.len()]);
    }
    Some(probs.iter().map(|p| ((1.0 - floor) * p / total + floor / n).ln()).collect())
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
    fn the_task_prior_mixes_the_forecast_with_the_uniform_prior() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        // floor 0: the forecast itself; floor 1: the paper's uniform p(n)
        let p = task_log_prior(&[0.8, 0.2], 0.0).unwrap();
        assert!(close(p[0], 0.8f64.ln()) && close(p[1], 0.2f64.ln()));
        let p = task_log_prior(&[0.8, 0.2], 1.0).unwrap();
        assert!(close(p[0], 0.5f64.ln()) && close(p[1], 0.5f64.ln()));
        // floor 0.1 by hand: 0.9 * 0.8 + 0.05 = 0.77, 0.9 * 0.2 + 0.05 = 0.23, and a type
        // the task rules out keeps floor / N
        let p = task_log_prior(&[0.8, 0.2], 0.1).unwrap();
        assert!(close(p[0], 0.77f64.ln()) && close(p[1], 0.23f64.ln()));
        let p = task_log_prior(&[1.0, 0.0], 0.1).unwrap();
        assert!(close(p[1], 0.05f64.ln()), "{p:?}");
        // probabilities over more types than these interactions are renormalised over them
        let p = task_log_prior(&[0.3, 0.1], 0.0).unwrap();
        assert!(close(p[0], 0.75f64.ln()) && close(p[1], 0.25f64.ln()));
        // nothing forecast: uniform
        assert_eq!(task_log_prior(&[0.0, 0.0, 0.0], 0.2).unwrap(), vec![-(3f64.ln()); 3]);
        // eq. (4) with it: equal likelihoods give the prior back
        let post = posterior_from_log(&[-3.0, -3.0], &task_log_prior(&[0.9, 0.1], 0.0).unwrap());
        assert!(close(post[0], 0.9));
        for (probs, floor) in [(vec![0.5, f64::NAN], 0.1), (vec![0.5, -0.1], 0.1), (vec![0.5, 0.5], 1.5), (vec![0.5, 0.5], -0.1)] {
            assert_eq!(task_log_prior(&probs, floor), None, "{probs:?} {floor}");
        }
    }

    #[test]
    fn mean_std_matches_hand_computation() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }
}
