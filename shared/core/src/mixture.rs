//! A mixture of Interaction Primitives for the robot's posture (after Ewerton et al.,
//! "Learning multiple collaborative tasks with a mixture of Interaction Primitives", ICRA 2015).
//! Not part of the paper; measured by `aip eval --components M` (docs/executive.md, item 6).
//!
//! Eq. (7)'s posterior mean is affine in what it observes of the human, while a demonstrated
//! robot posture is IK of where the hand goes, a curved function of it: over a handover range
//! as wide as the arm reaches no affine map fits (`scripts/linear_floor.py`). A mixture of
//! primitives, each trained on the demonstrations that end near each other, is affine only
//! locally. Ewerton et al. fit a Gaussian mixture to the weights by EM; with 20 demonstrations
//! of 10 DoFs x 8 basis functions that fit is degenerate, so here the components are the
//! clusters of the demonstrations' end points of the human (k-means, [`end_clusters`]: where the
//! curvature lives), each a whole [`InteractionPrimitive`] of its members, with the mixture
//! weight `π_k = N_k / N`.
//!
//! Two ways to infer with it:
//!
//! - [`condition_components`], Ewerton et al.'s: every component conditioned on the observed
//!   samples (eq. 7 within the component) and weighted by eq. (4) among the components,
//!   `p(k | y) ∝ π_k p(y | k)`.
//! - [`condition_cascade`]: the components share the interaction's whole primitive as the
//!   model of the human and differ only in how the robot follows:
//!   `p(w_r | y) = Σ_k p(k | y) p(w_r | w_h = E[w_h | y], k)`. The whole primitive's posterior
//!   (what recognition and the phase estimation already compute) predicts the human's
//!   movement; each component is conditioned on that predicted movement (eq. 7 on its mean at
//!   [`CASCADE_PHASES`] phases), and weighted by where the movement is predicted to end,
//!   [`end_responsibilities`]. A component of few demonstrations predicts the rest of a
//!   half-seen reach worse than the whole primitive does; this keeps the whole primitive's
//!   prediction of the human and takes only the local coupling from the component.
//!
//! Both give the robot's trajectory as the responsibilities' average of the components'
//! posterior means ([`robot_mean`]). Recognition between interactions and the phase estimation
//! stay on the interaction's whole primitive.

use nalgebra::{DMatrix, DVector};

use crate::demos::Trajectory;
use crate::ipromp::{HumanObservation, InteractionPrimitive, PrimitiveError, TrainOptions};
use crate::promp::LatentPosterior;

/// The fewest demonstrations a component is trained on: an affine map of a 3-D end point
/// needs 4, and one more leaves the cross-validation of its `σ²` something to hold out.
pub const MIN_PER_COMPONENT: usize = 5;

/// Phases at which [`condition_cascade`] hands the predicted human movement to the components.
pub const CASCADE_PHASES: usize = 21;

/// One component: a primitive of some of the interaction's demonstrations and its weight.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    /// `π_k`, the share of the demonstrations it was trained on.
    pub weight: f64,
    /// The component's primitive (same DoFs and basis as the interaction's).
    pub primitive: InteractionPrimitive,
}

/// A component's posterior after an observation.
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentPosterior {
    /// `p(k | y)`.
    pub responsibility: f64,
    /// Eq. (7) within the component.
    pub posterior: LatentPosterior,
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The index of the largest `f(i)` for `i` in `0..n` (`n > 0`).
fn argmax(n: usize, f: impl Fn(usize) -> f64) -> usize {
    (0..n).max_by(|&a, &b| f(a).total_cmp(&f(b))).unwrap_or(0)
}

/// K-means of `points` (all of one length) into `m` clusters: the label of each point.
/// Deterministic: the first centre is the point farthest from the points' mean, each next the
/// point farthest from the centres so far; then Lloyd's iterations until no label changes (at
/// most 100). A cluster left empty takes the point farthest from its centre. `m` is clamped to
/// `1..=points.len()`.
pub fn end_clusters(points: &[Vec<f64>], m: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 {
        return vec![];
    }
    let m = m.clamp(1, n);
    let dim = points[0].len();
    let centroid = |members: &[&Vec<f64>]| -> Vec<f64> {
        (0..dim).map(|j| members.iter().map(|p| p[j]).sum::<f64>() / members.len() as f64).collect()
    };
    let mean = centroid(&points.iter().collect::<Vec<_>>());
    let mut centres: Vec<Vec<f64>> = vec![points[argmax(n, |i| dist2(&points[i], &mean))].clone()];
    while centres.len() < m {
        let far = argmax(n, |i| centres.iter().map(|c| dist2(&points[i], c)).fold(f64::INFINITY, f64::min));
        centres.push(points[far].clone());
    }
    let nearest = |p: &[f64], centres: &[Vec<f64>]| -> usize {
        (0..centres.len()).min_by(|&a, &b| dist2(p, &centres[a]).total_cmp(&dist2(p, &centres[b]))).unwrap_or(0)
    };
    let mut labels: Vec<usize> = points.iter().map(|p| nearest(p, &centres)).collect();
    for _ in 0..100 {
        for (c, centre) in centres.iter_mut().enumerate() {
            let members: Vec<&Vec<f64>> = points.iter().zip(&labels).filter(|(_, l)| **l == c).map(|(p, _)| p).collect();
            if !members.is_empty() {
                *centre = centroid(&members);
            }
        }
        let mut next: Vec<usize> = points.iter().map(|p| nearest(p, &centres)).collect();
        for c in 0..m {
            if !next.contains(&c) {
                let far = argmax(n, |i| dist2(&points[i], &centres[next[i]]));
                next[far] = c;
            }
        }
        if next == labels {
            break;
        }
        labels = next;
    }
    labels
}

/// Trains up to `m` components of an interaction from its demonstrations: the demonstrations
/// clustered by the human DoFs' final values ([`end_clusters`]), with fewer clusters until
/// each has at least [`MIN_PER_COMPONENT`] members; each cluster a primitive trained with
/// `opts` (its own `σ²` and shrinkage, cross-validated unless `opts` gives them), named
/// `<name>#<k>`. Empty when not even two clusters are that large (the interaction's whole
/// primitive is then all there is).
pub fn train_components(
    name: &str,
    human_dofs: &[String],
    robot_dofs: &[String],
    demos: &[Trajectory],
    opts: &TrainOptions,
    m: usize,
) -> Result<Vec<Component>, PrimitiveError> {
    let mut ends = Vec::with_capacity(demos.len());
    for d in demos {
        let h = d.select(human_dofs)?;
        if h.nrows() == 0 {
            return Err(PrimitiveError::Numeric(format!("{}: a demonstration with no samples", d.source)));
        }
        ends.push(h.row(h.nrows() - 1).iter().copied().collect::<Vec<f64>>());
    }
    let mut m = m.min(demos.len() / MIN_PER_COMPONENT);
    while m >= 2 {
        let labels = end_clusters(&ends, m);
        if (0..m).all(|c| labels.iter().filter(|l| **l == c).count() >= MIN_PER_COMPONENT) {
            return (0..m)
                .map(|c| {
                    let members: Vec<Trajectory> = demos.iter().zip(&labels).filter(|(_, l)| **l == c).map(|(d, _)| d.clone()).collect();
                    let primitive = InteractionPrimitive::train(&format!("{name}#{c}"), human_dofs, robot_dofs, &members, opts)?;
                    Ok(Component { weight: members.len() as f64 / demos.len() as f64, primitive })
                })
                .collect();
        }
        m -= 1;
    }
    Ok(vec![])
}

/// `exp(l_k) / Σ exp(l)` without overflow; `None` when no entry is finite.
fn normalised(logs: &[f64]) -> Option<Vec<f64>> {
    let top = logs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if !top.is_finite() {
        return None;
    }
    let w: Vec<f64> = logs.iter().map(|l| (l - top).exp()).collect();
    let s: f64 = w.iter().sum();
    Some(w.into_iter().map(|v| v / s).collect())
}

/// Ewerton et al.'s inference: every component conditioned on `obs` at `duration` seconds (the
/// demonstrated mean when `None`; eq. 7 with the component's own `σ²`), and its responsibility
/// `p(k | y) ∝ π_k p(y | k)` (eq. 4 and 5 among the components).
pub fn condition_components(
    components: &[Component],
    obs: &HumanObservation,
    duration: Option<f64>,
) -> Result<Vec<ComponentPosterior>, PrimitiveError> {
    let mut logs = Vec::with_capacity(components.len());
    let mut posts = Vec::with_capacity(components.len());
    for c in components {
        let (ll, post) = c.primitive.condition(obs, duration)?;
        logs.push(c.weight.ln() + ll);
        posts.push(post);
    }
    let r = normalised(&logs).ok_or_else(|| PrimitiveError::Numeric("no component gives the observation a finite likelihood".into()))?;
    Ok(r.into_iter().zip(posts).map(|(responsibility, posterior)| ComponentPosterior { responsibility, posterior }).collect())
}

/// Responsibilities from where the movement is predicted to end:
/// `p(k | y) ∝ π_k ∫ N(x; μ_k, Σ_k) N(x; m, P) dx = π_k N(m; μ_k, Σ_k + P)`, with `(m, P)` the
/// predicted end of the human's DoFs (the whole primitive's posterior at phase 1,
/// [`InteractionPrimitive::human_at`]) and `(μ_k, Σ_k)` component `k`'s prior of it. `None`
/// when a covariance sum is not positive definite or nothing is finite.
pub fn end_responsibilities(components: &[Component], end: &(DVector<f64>, DMatrix<f64>)) -> Option<Vec<f64>> {
    let mut logs = Vec::with_capacity(components.len());
    for c in components {
        let (mu, cov) = c.primitive.human_at(&c.primitive.prior.prior_latent(), 1.0);
        if mu.len() != end.0.len() || end.1.shape() != (mu.len(), mu.len()) {
            return None;
        }
        let ch = (cov + &end.1).cholesky()?;
        let d = &end.0 - mu;
        let quad = d.dot(&ch.solve(&d));
        let logdet: f64 = 2.0 * (0..d.len()).map(|i| ch.l_dirty()[(i, i)].ln()).sum::<f64>();
        logs.push(c.weight.ln() - 0.5 * (quad + logdet));
    }
    normalised(&logs)
}

/// The cascade (module documentation): `whole`'s posterior `post` predicts the human's
/// movement over `duration` seconds; each component is conditioned on its mean at
/// [`CASCADE_PHASES`] evenly spaced phases (eq. 7 with the component's own `σ²`), and weighted
/// by [`end_responsibilities`] of `whole`'s predicted end.
pub fn condition_cascade(
    whole: &InteractionPrimitive,
    post: &LatentPosterior,
    duration: f64,
    components: &[Component],
) -> Result<Vec<ComponentPosterior>, PrimitiveError> {
    if !(duration > 0.0 && duration.is_finite()) {
        return Err(PrimitiveError::Numeric(format!("duration {duration} s must be positive and finite")));
    }
    let z: Vec<f64> = (0..CASCADE_PHASES).map(|i| i as f64 / (CASCADE_PHASES - 1) as f64).collect();
    let predicted = HumanObservation {
        t: z.iter().map(|z| z * duration).collect(),
        values: whole.prior.mean_trajectory(&whole.basis, post, &whole.human_indices(), &z),
    };
    let r = end_responsibilities(components, &whole.human_at(post, 1.0))
        .ok_or_else(|| PrimitiveError::Numeric(format!("{}: the components' end points do not match its human DoFs", whole.name)))?;
    components
        .iter()
        .zip(r)
        .map(|(c, responsibility)| {
            Ok(ComponentPosterior { responsibility, posterior: c.primitive.condition(&predicted, Some(duration))?.1 })
        })
        .collect()
}

/// Eq. (3) under the mixture posterior: the robot's mean trajectory at `n` evenly spaced
/// phases (one row per phase), the responsibilities' average of the components' posterior
/// means. `None` without components.
pub fn robot_mean(components: &[Component], posts: &[ComponentPosterior], n: usize) -> Option<DMatrix<f64>> {
    components.iter().zip(posts).map(|(c, p)| c.primitive.robot_mean(&p.posterior, n) * p.responsibility).reduce(|a, b| a + b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reach of the human's one DoF from 0 to `e` and the robot's DoF from 0 to `|e|`
    /// (minimum-jerk in phase): a robot posture that is a curved (two-branch) function of
    /// where the hand ends, which no affine map of the hand follows.
    fn demo(e: f64) -> Trajectory {
        let n = 51;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let s = |z: f64| crate::human::min_jerk(z);
        Trajectory {
            source: format!("e={e}"),
            columns: vec!["hx".into(), "ry".into()],
            values: DMatrix::from_fn(n, 2, |i, j| if j == 0 { e * s(t[i]) } else { e.abs() * s(t[i]) }),
            t,
        }
    }

    fn names(s: &str) -> Vec<String> {
        vec![s.to_string()]
    }

    fn opts() -> TrainOptions {
        TrainOptions { obs_noise: Some(1e-6), shrinkage: Some(0.0), ..TrainOptions::default() }
    }

    fn demos() -> Vec<Trajectory> {
        // ends at -1.0 .. -0.1 and 0.1 .. 1.0, the held-out 0.65 not among them
        (1..=10).flat_map(|i| [-0.1 * i as f64, 0.1 * i as f64]).map(demo).collect()
    }

    #[test]
    fn k_means_of_two_blobs_finds_them_whatever_the_order() {
        let pts: Vec<Vec<f64>> = [0.0, 0.1, 0.2, 5.0, 5.1, 5.3, 0.05].iter().map(|x| vec![*x, -*x]).collect();
        let l = end_clusters(&pts, 2);
        assert_eq!(l.len(), 7);
        assert!(l[0] == l[1] && l[1] == l[2] && l[2] == l[6], "{l:?}");
        assert!(l[3] == l[4] && l[4] == l[5] && l[3] != l[0], "{l:?}");
        assert_eq!(end_clusters(&pts, 2), l, "deterministic");
        let mut rev = pts.clone();
        rev.reverse();
        // reversed: 0.05, 5.3, 5.1, 5.0, 0.2, 0.1, 0.0
        let lr = end_clusters(&rev, 2);
        assert!(lr[0] == lr[4] && lr[4] == lr[5] && lr[5] == lr[6], "{lr:?}");
        assert!(lr[1] == lr[2] && lr[2] == lr[3] && lr[1] != lr[0], "{lr:?}");
        // as many clusters as points: each its own; none asked for: one
        let all = end_clusters(&pts, 99);
        assert_eq!(all.iter().collect::<std::collections::BTreeSet<_>>().len(), 7);
        assert!(end_clusters(&pts, 0).iter().all(|l| *l == 0));
        assert!(end_clusters(&[], 3).is_empty());
    }

    #[test]
    fn components_follow_a_curved_coupling_that_the_whole_primitive_cannot() {
        let d = demos();
        let whole = InteractionPrimitive::train("reach", &names("hx"), &names("ry"), &d, &opts()).unwrap();
        let comps = train_components("reach", &names("hx"), &names("ry"), &d, &opts(), 2).unwrap();
        assert_eq!(comps.len(), 2);
        assert_eq!(comps.iter().map(|c| c.primitive.demonstrations).sum::<usize>(), 20);
        assert!((comps.iter().map(|c| c.weight).sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(comps[0].primitive.name, "reach#0");
        let held = demo(0.65);
        let obs = HumanObservation::from_trajectory(&held, &names("hx")).unwrap();
        let (_, post) = whole.condition(&obs, Some(1.0)).unwrap();
        let end = |m: DMatrix<f64>| m[(m.nrows() - 1, 0)];
        // the whole primitive: an affine map of |e| on symmetric e is flat near the mean of |e|
        let whole_err = (end(whole.robot_mean(&post, 2)) - 0.65).abs();
        assert!(whole_err > 0.05, "the whole primitive's error {whole_err}");
        for posts in [condition_components(&comps, &obs, Some(1.0)).unwrap(), condition_cascade(&whole, &post, 1.0, &comps).unwrap()] {
            let r: Vec<f64> = posts.iter().map(|p| p.responsibility).collect();
            assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{r:?}");
            let mix_err = (end(robot_mean(&comps, &posts, 2).unwrap()) - 0.65).abs();
            assert!(mix_err < 0.01 && mix_err < whole_err / 10.0, "mixture {mix_err} vs whole {whole_err}, responsibilities {r:?}");
        }
        // a reach to the other side goes to the other component
        let obs = HumanObservation::from_trajectory(&demo(-0.65), &names("hx")).unwrap();
        let posts = condition_components(&comps, &obs, Some(1.0)).unwrap();
        let (_, post) = whole.condition(&obs, Some(1.0)).unwrap();
        let cascade = condition_cascade(&whole, &post, 1.0, &comps).unwrap();
        for p in [&posts, &cascade] {
            let best = argmax(2, |k| p[k].responsibility);
            assert!(comps[best].primitive.mean[comps[best].primitive.basis.len() - 1] < 0.0, "the component of negative ends");
            assert!((end(robot_mean(&comps, p, 2).unwrap()) - 0.65).abs() < 0.01);
        }
    }

    #[test]
    fn too_few_demonstrations_give_no_components_and_bad_input_an_error() {
        let d: Vec<Trajectory> = demos().into_iter().take(9).collect();
        // 9 demonstrations cannot make two components of 5
        assert!(train_components("reach", &names("hx"), &names("ry"), &d, &opts(), 2).unwrap().is_empty());
        assert!(train_components("reach", &names("hx"), &names("ry"), &demos(), &opts(), 1).unwrap().is_empty());
        assert!(robot_mean(&[], &[], 5).is_none());
        // a DoF the demonstrations lack is named
        let e = train_components("reach", &names("nope"), &names("ry"), &demos(), &opts(), 2).unwrap_err();
        assert!(e.to_string().contains("nope"), "{e}");
        let whole = InteractionPrimitive::train("reach", &names("hx"), &names("ry"), &demos(), &opts()).unwrap();
        let comps = train_components("reach", &names("hx"), &names("ry"), &demos(), &opts(), 2).unwrap();
        let post = whole.prior.prior_latent();
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(condition_cascade(&whole, &post, bad, &comps).is_err(), "duration {bad}");
        }
        // an end of the wrong dimension has no responsibilities
        assert!(end_responsibilities(&comps, &(DVector::zeros(2), DMatrix::identity(2, 2))).is_none());
    }
}
