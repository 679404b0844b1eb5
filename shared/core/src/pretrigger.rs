//! Beyond the paper: when to pre-trigger. The paper pre-grasps the predicted part on every
//! prediction (Figure 2). With a distribution over the next part's type ([`crate::forecast`])
//! the robot can instead take the motion whose *expected* waiting time is lowest: pre-grasp a
//! type, stay at rest, or move to a hedging posture between the stations from which every
//! pre-grasp is shorter. This module is the expected-value computation; the executive
//! (`aip-primitives`) supplies the motion times of its cell, the type probabilities of the
//! newest forecast, how long recognition takes to decide, and how long the human may still
//! work before asking.
//!
//! The wait of a handover counts from the human's reach onset to the part in the hand, as in
//! Table 1. With `w` the time from the decision to the reach onset (the human's remaining
//! work), `r` the time recognition takes to decide after the onset, and for the type `t` the
//! human truly wants:
//!
//! | motion | wait |
//! |---|---|
//! | rest (the reactive robot) | `r + P_t + H_t` |
//! | pre-grasp `a`, `a = t` | `max(P_a - w, r) + H_a` |
//! | pre-grasp `a`, `a ≠ t` | `r + B + P_t + H_t` (back off, then pre-grasp `t`) |
//! | hedge, reached (`w + r ≥ G`) | `r + Q_t + H_t` |
//! | hedge, on the way (`w + r < G`) | `r + P_t - s((w + r) / G) (P_t - Q_t) + H_t` |
//!
//! `P_t`: rest → pre-grasp of `t`; `H_t`: grasp + handover; `B`: the contingency (back off to
//! rest from wherever the wrong pre-grasp left the arm, the paper's fixed-time motion); `G`:
//! rest → hedge; `Q_t`: hedge → pre-grasp of `t`; `s` the minimum-jerk progress. The last row
//! interpolates the pre-grasp's time linearly in the progress towards the hedge, exact at both
//! ends (a move's time grows with its largest joint excursion, which is convex along the way,
//! so the interpolation never promises less than the arm will take).
//!
//! The expectation is over the type (its probabilities) and over `w`: an empirical
//! distribution (samples of the remaining work, e.g. the work times the cell has observed so
//! far, less the time already worked), or, with no sample, a human who works longer than any
//! of the robot's motions (the paper's assumption: `w = ∞`).

use crate::human::min_jerk;

/// What the robot can do while the human works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Stay at rest and wait for the request (the reactive robot).
    Rest,
    /// Move to the hedging posture between the stations.
    Hedge,
    /// Pre-grasp the part of this type (an index into [`Times::types`]).
    PreGrasp(usize),
}

/// The motion times (s) of one interaction type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TypeTimes {
    /// Rest → pre-grasp (`P_t`).
    pub pregrasp: f64,
    /// Grasp + handover (`H_t`).
    pub handover: f64,
    /// Hedge → pre-grasp (`Q_t`); unused without a hedge.
    pub from_hedge: f64,
}

/// The cell's motion times and recognition's delay.
#[derive(Debug, Clone, PartialEq)]
pub struct Times {
    /// Per interaction type.
    pub types: Vec<TypeTimes>,
    /// The contingency: back off to rest (`B`).
    pub back_off: f64,
    /// Rest → hedge (`G`); `None`: the cell has no hedging posture.
    pub hedge: Option<f64>,
    /// From the reach onset to recognition's decision (`r`).
    pub decide: f64,
}

/// One motion's expected wait.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expected {
    /// The motion.
    pub motion: Motion,
    /// Its expected wait (s), from the reach onset to the part in the hand.
    pub expected_wait: f64,
}

/// The expected wait of every motion, and the best.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    /// Rest first, then the hedge (if the cell has one), then a pre-grasp per type.
    pub options: Vec<Expected>,
    /// Index into `options` of the lowest expected wait (rest on a tie: moving must pay).
    pub best: usize,
}

impl Choice {
    /// The chosen motion.
    pub fn motion(&self) -> Motion {
        self.options[self.best].motion
    }

    /// The expected wait of a motion, if it was an option.
    pub fn wait_of(&self, m: Motion) -> Option<f64> {
        self.options.iter().find(|o| o.motion == m).map(|o| o.expected_wait)
    }
}

/// The wait of `motion` when the human wants type `t` and asks `w` s from now (see the
/// module's table).
pub fn wait(times: &Times, motion: Motion, t: usize, w: f64) -> f64 {
    let tt = &times.types[t];
    let r = times.decide;
    let reactive = r + tt.pregrasp + tt.handover;
    match motion {
        Motion::Rest => reactive,
        Motion::PreGrasp(a) if a == t => (tt.pregrasp - w).max(r) + tt.handover,
        Motion::PreGrasp(_) => reactive + times.back_off,
        Motion::Hedge => match times.hedge {
            None => reactive,
            Some(g) if w + r >= g => r + tt.from_hedge + tt.handover,
            Some(g) => {
                let s = min_jerk((w + r) / g);
                r + tt.pregrasp - s * (tt.pregrasp - tt.from_hedge) + tt.handover
            }
        },
    }
}

/// Errors of [`choose`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChoiceError {
    /// The probabilities do not match the types, are negative, non-finite or sum to 0.
    #[error("type probabilities: {0}")]
    Probabilities(String),
    /// A time is negative or not finite.
    #[error("motion times: {0}")]
    Times(String),
}

/// The expected wait of staying at rest, of the hedge (if the cell has one) and of each type's
/// pre-grasp, with `p[t]` the probability that the human wants type `t` next (normalised here)
/// and `remaining` samples of the time until the human asks (empty: longer than any motion),
/// and the lowest. A pre-grasp of a type with probability 0 is still listed (it is a motion
/// the robot could make; its expected wait says why it does not).
pub fn choose(times: &Times, p: &[f64], remaining: &[f64]) -> Result<Choice, ChoiceError> {
    if p.len() != times.types.len() {
        return Err(ChoiceError::Probabilities(format!("{} probabilities for {} types", p.len(), times.types.len())));
    }
    if let Some(x) = p.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
        return Err(ChoiceError::Probabilities(format!("{x} is not a probability")));
    }
    let z: f64 = p.iter().sum();
    if z <= 0.0 {
        return Err(ChoiceError::Probabilities("they sum to 0".into()));
    }
    let all = times.types.iter().flat_map(|t| [t.pregrasp, t.handover, t.from_hedge]).chain([times.back_off, times.decide]);
    if let Some(x) = all.chain(times.hedge).find(|x| !(x.is_finite() && *x >= 0.0)) {
        return Err(ChoiceError::Times(format!("{x} s is not a duration")));
    }
    if let Some(x) = remaining.iter().find(|x| x.is_nan() || **x < 0.0) {
        return Err(ChoiceError::Times(format!("a remaining work time of {x} s")));
    }
    let ws: &[f64] = if remaining.is_empty() { &[f64::INFINITY] } else { remaining };
    let mut motions = vec![Motion::Rest];
    if times.hedge.is_some() {
        motions.push(Motion::Hedge);
    }
    motions.extend((0..p.len()).map(Motion::PreGrasp));
    let options: Vec<Expected> = motions
        .into_iter()
        .map(|m| {
            let e = ws.iter().map(|&w| (0..p.len()).map(|t| p[t] / z * wait(times, m, t, w)).sum::<f64>()).sum::<f64>() / ws.len() as f64;
            Expected { motion: m, expected_wait: e }
        })
        .collect();
    // strictly better than everything before it: rest wins a tie, then the hedge
    let best = (1..options.len()).fold(0, |b, i| if options[i].expected_wait < options[b].expected_wait - 1e-9 { i } else { b });
    Ok(Choice { options, best })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped toolbox's Table 1 times, a hedge 2 s from rest and 4 s from each pre-grasp.
    fn times() -> Times {
        Times {
            types: vec![
                TypeTimes { pregrasp: 10.0, handover: 17.0, from_hedge: 4.0 },
                TypeTimes { pregrasp: 11.0, handover: 20.0, from_hedge: 4.0 },
            ],
            back_off: 5.0,
            hedge: Some(2.0),
            decide: 0.4,
        }
    }

    fn no_hedge() -> Times {
        Times { hedge: None, ..times() }
    }

    #[test]
    fn the_waits_of_table_1() {
        let t = no_hedge();
        // reactive 0.4 + 10 + 17; right pre-grasp 0.4 + 17; wrong: + the 5 s back-off
        assert!((wait(&t, Motion::Rest, 0, 30.0) - 27.4).abs() < 1e-12);
        assert!((wait(&t, Motion::PreGrasp(0), 0, 30.0) - 17.4).abs() < 1e-12);
        assert!((wait(&t, Motion::PreGrasp(1), 0, 30.0) - 32.4).abs() < 1e-12);
        // asked 3 s after the pre-grasp started: 7 s of it left
        assert!((wait(&t, Motion::PreGrasp(0), 0, 3.0) - 24.0).abs() < 1e-12);
        // asked at once: no saving, and no cost either
        assert!((wait(&t, Motion::PreGrasp(0), 0, 0.0) - 27.0).abs() < 1e-12);
    }

    #[test]
    fn the_hedge_saves_what_it_shortens_once_reached_and_nothing_before_it_starts() {
        let t = times();
        assert!((wait(&t, Motion::Hedge, 0, 30.0) - (0.4 + 4.0 + 17.0)).abs() < 1e-12);
        // decided at w + r = 1 s, halfway to the hedge: min-jerk progress 0.5
        assert!((wait(&t, Motion::Hedge, 0, 0.6) - (0.4 + 10.0 - 0.5 * 6.0 + 17.0)).abs() < 1e-12);
        let at_once = wait(&t, Motion::Hedge, 1, 0.0);
        assert!(at_once < wait(&t, Motion::Rest, 1, 0.0) && at_once > wait(&t, Motion::Hedge, 1, 30.0));
        assert_eq!(wait(&no_hedge(), Motion::Hedge, 1, 5.0), wait(&no_hedge(), Motion::Rest, 1, 5.0));
    }

    #[test]
    fn without_a_hedge_two_types_pre_grasp_the_most_probable_above_a_third() {
        // p P > (1 - p) B: p > B / (P + B) = 5 / 15 for the plate
        let t = no_hedge();
        let c = choose(&t, &[0.34, 0.66], &[]).unwrap();
        assert_eq!(c.motion(), Motion::PreGrasp(1));
        let c = choose(&Times { types: vec![t.types[0]; 2], ..t.clone() }, &[0.5, 0.5], &[]).unwrap();
        assert_eq!(c.motion(), Motion::PreGrasp(0), "a tie between pre-grasps goes to the first");
        // three types, nobody above a third: stay at rest
        let t3 = Times { types: vec![t.types[0]; 3], ..t };
        let c = choose(&t3, &[0.33, 0.33, 0.34], &[]).unwrap();
        assert_eq!(c.motion(), Motion::PreGrasp(2), "0.34 > 1/3");
        let c = choose(&t3, &[0.32, 0.32, 0.32], &[]).unwrap();
        assert_eq!(c.motion(), Motion::Rest);
        assert!((c.wait_of(Motion::Rest).unwrap() - 27.4).abs() < 1e-12);
    }

    #[test]
    fn an_uncertain_forecast_hedges_a_sure_one_pre_grasps() {
        let t = times();
        // hedge: 0.4 + 4 + H; pre-grasp plate at p: p (17.4) + (1-p)(0.4 + 5 + 11 + 20)
        assert_eq!(choose(&t, &[0.99, 0.01], &[]).unwrap().motion(), Motion::PreGrasp(0));
        assert_eq!(choose(&t, &[0.7, 0.3], &[]).unwrap().motion(), Motion::Hedge);
        let c = choose(&t, &[0.7, 0.3], &[]).unwrap();
        let e = 0.7 * (0.4 + 4.0 + 17.0) + 0.3 * (0.4 + 4.0 + 20.0);
        assert!((c.wait_of(Motion::Hedge).unwrap() - e).abs() < 1e-12);
        // probabilities are normalised
        assert_eq!(choose(&t, &[7.0, 3.0], &[]).unwrap(), c);
    }

    #[test]
    fn a_human_about_to_ask_makes_a_wrong_guess_not_worth_it() {
        // with w = 1 s a right pre-grasp saves 1.4 s, a wrong one costs 5
        let t = no_hedge();
        assert_eq!(choose(&t, &[0.7, 0.3], &[30.0]).unwrap().motion(), Motion::PreGrasp(0));
        assert_eq!(choose(&t, &[0.7, 0.3], &[1.0]).unwrap().motion(), Motion::Rest);
        // the expectation over w: half of the humans ask at once, half much later
        let c = choose(&t, &[0.7, 0.3], &[0.0, 30.0]).unwrap();
        let e = |w: f64| 0.7 * wait(&t, Motion::PreGrasp(0), 0, w) + 0.3 * wait(&t, Motion::PreGrasp(0), 1, w);
        assert!((c.wait_of(Motion::PreGrasp(0)).unwrap() - (e(0.0) + e(30.0)) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_an_error_naming_what() {
        let t = times();
        assert!(matches!(choose(&t, &[1.0], &[]), Err(ChoiceError::Probabilities(m)) if m.contains("1 probabilities for 2")));
        assert!(choose(&t, &[f64::NAN, 1.0], &[]).is_err());
        assert!(choose(&t, &[-0.1, 1.0], &[]).is_err());
        assert!(matches!(choose(&t, &[0.0, 0.0], &[]), Err(ChoiceError::Probabilities(m)) if m.contains("sum to 0")));
        assert!(matches!(choose(&t, &[0.5, 0.5], &[-1.0]), Err(ChoiceError::Times(_))));
        assert!(choose(&Times { back_off: f64::NAN, ..times() }, &[0.5, 0.5], &[]).is_err());
        assert!(choose(&Times { hedge: Some(-1.0), ..times() }, &[0.5, 0.5], &[]).is_err());
        // an infinite remaining work time is the paper's human
        assert_eq!(choose(&t, &[0.5, 0.5], &[f64::INFINITY]).unwrap(), choose(&t, &[0.5, 0.5], &[]).unwrap());
    }
}
