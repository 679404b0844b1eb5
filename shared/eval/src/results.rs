//! What `aip eval` measures, as data: Table 1 over many users, eq. (1)'s accuracy by step,
//! recognition and coordination by observed fraction, the time to a confident decision, speed,
//! the timeline of one assembly; and the metrics that compute them from runs and held-out
//! demonstrations. `results.json` is [`Results`] (`docs/formats.md`).

use std::collections::BTreeMap;

use aip_cell::CellLayout;
use aip_core::eval::{HeldOut, StepAccuracy, median, next_action_loo};
use aip_core::lookup::{Init, LookupTable};
use nalgebra::Vector3;
use serde::Serialize;

use crate::record::RunOut;
use crate::table1::{Summary, TypeSummary, summarize};

/// The paper's saving per toolbox (s), for the side-by-side (its reductions per type are
/// [`crate::table1::PAPER_REDUCTION`]).
pub const PAPER_SAVED_S: f64 = 180.0;
/// The paper's time for recognition + conditioning: "usually less than 0.5 seconds".
pub const PAPER_SPEED_S: f64 = 0.5;
/// A decision is confident when the true interaction's posterior exceeds this.
pub const CONFIDENT: f64 = 0.9;

/// Table 1 over many users, one predictor.
#[derive(Debug, Clone, Serialize)]
pub struct Table1 {
    /// Users assembled.
    pub users: usize,
    /// Per part type, pooled over the users (as `aip cell --summary`'s `per_type`).
    pub per_type: BTreeMap<String, TypeSummary>,
    /// Waiting saved per toolbox (mean over users), seconds.
    pub saved_per_toolbox_s: Option<f64>,
    /// 1 - anticipative / reactive total waiting.
    pub net_reduction: Option<f64>,
    /// Pre-triggers of the wrong type per assembly (mean).
    pub mismatches_per_assembly: f64,
    /// Handovers where the human got another part of the wanted type.
    pub wrong_parts: usize,
    /// Assemblies that did not finish (should be 0).
    pub unfinished: usize,
    /// Per user: total waiting of this run minus the reactive run's (s; negative is saved).
    pub extra_wait_per_user_s: Vec<f64>,
    /// Users who waited longer in all than under the reactive baseline.
    pub users_waiting_longer: usize,
    /// Hedges per assembly: steps where the robot waited at the hedging posture instead of
    /// pre-grasping (the pre-trigger rule `expected`; 0 for `always`).
    pub hedges_per_assembly: f64,
    /// Per part type, the handovers the robot hedged for and their mean wait (s).
    pub hedged: BTreeMap<String, Hedged>,
}

/// The handovers of one type that the robot hedged for.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Hedged {
    pub count: usize,
    pub wait_s: Option<f64>,
}

/// Next-action accuracy of eq. (1) at one step.
#[derive(Debug, Clone, Serialize)]
pub struct StepScore {
    pub k: usize,
    pub accuracy: f64,
    pub type_accuracy: f64,
    pub predicted: usize,
    pub total: usize,
}

/// Eq. (1) for one initialisation.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceScores {
    pub init: String,
    pub by_step: Vec<StepScore>,
    /// Mean over steps.
    pub accuracy: f64,
    /// Predicted steps whose type was wrong, per user's assembly (mean, and per user).
    pub mismatches_per_assembly: f64,
    pub mismatches: Vec<usize>,
}

/// Recognition and coordination at one observed fraction.
#[derive(Debug, Clone, Serialize)]
pub struct FractionScore {
    pub fraction: f64,
    /// Held-out demonstrations recognised correctly (eq. 6), all interactions.
    pub accuracy: f64,
    /// ... per interaction.
    pub accuracy_by_interaction: BTreeMap<String, f64>,
    /// Median distance (m) of the robot's grasp frame at the end of the posterior-mean
    /// handover (eq. 7) from where the human's wrist really ended (plus the cell's handover offset).
    pub posterior_error_m: f64,
    /// The same for the prior mean (nothing observed).
    pub prior_error_m: f64,
    /// The same conditioned on the latest wrist position as the movement's end (the executive's
    /// online rule while it approaches the hand).
    pub latest_error_m: f64,
    /// With phase estimation (duration unknown): recognition accuracy.
    pub accuracy_phase: f64,
    /// The same with eq. (4)'s prior the sequence forecast's type probabilities, as the
    /// executive takes them (`ExecConfig::task_prior_floor`): each case's share of the table
    /// users' steps of its interaction's type under whose forecast (the user left out of the
    /// table) it is recognised, averaged over the cases ([`task_prior_share`]). `None` when the
    /// table's types are not the demonstrations' interactions, or no step was forecast (a
    /// table that cannot be forecast from leaving a user out).
    pub accuracy_task_prior: Option<f64>,
    /// ... per interaction.
    pub accuracy_phase_by_interaction: BTreeMap<String, f64>,
    /// With phase estimation: median handover error of eq. (7) at the most probable duration
    /// (what the executive conditions on).
    pub phase_error_m: f64,
    /// Median ratio of that error to the prior's, per held-out case.
    pub phase_error_ratio: f64,
    /// The same ratio for eq. (7) on the mixture over the candidate durations (the duration
    /// integrated out).
    pub mixture_error_ratio: f64,
    /// The same ratio for the mixture of Interaction Primitives (`aip_core::mixture`) at the
    /// most probable duration; `None` without one (`aip eval --components`).
    pub components_error_ratio: Option<f64>,
    /// With phase estimation and the end on IK (what the executive commands by default,
    /// `ExecConfig::handover_ik`): median handover error of the posture IK finds for the
    /// predicted handover point from eq. (7)'s end posture ([`ik_final`]).
    pub ik_error_m: f64,
    /// Median ratio of that error to the prior's (the same prior as `phase_error_ratio`).
    pub ik_error_ratio: f64,
    /// The prior's handover point by IK (nothing observed), median error.
    pub prior_ik_error_m: f64,
    /// Median ratio of `ik_error_m`'s cases to the prior's by IK, per case.
    pub ik_error_ratio_ik_prior: f64,
    /// Median absolute error of the estimated phase of the latest sample.
    pub phase_abs_error: f64,
    /// Median relative error of the estimated duration (posterior mean), `|d̂ - d| / d`.
    pub duration_rel_error: f64,
    /// The same for the most probable duration (between the candidates).
    pub peak_duration_rel_error: f64,
    /// Held-out cases.
    pub n: usize,
}

/// Time to a confident decision.
#[derive(Debug, Clone, Serialize)]
pub struct Decision {
    /// Median fraction of the movement observed at the first confident (> 0.9) correct posterior.
    pub median_fraction: Option<f64>,
    /// ... in seconds of the movement.
    pub median_s: Option<f64>,
    /// Held-out demonstrations never confidently recognised.
    pub never: usize,
    /// Fractions at which a wrong interaction had > 0.9.
    pub wrong_confident: usize,
    pub n: usize,
}

/// Speed of recognition + conditioning.
#[derive(Debug, Clone, Serialize)]
pub struct Speed {
    /// Median of `speed_reps` runs of eq. (4)-(6) over all interactions plus the robot's
    /// 100-step posterior-mean trajectory (eq. 7, 3), measured here.
    pub median_us: f64,
    pub p90_us: f64,
    pub reps: usize,
    /// Human samples observed.
    pub samples: usize,
    /// criterion's median of the same work (`cargo bench -p aip-core --bench ipromp`), if its
    /// results are in target/criterion (or $CARGO_TARGET_DIR/criterion).
    pub criterion_median_us: Option<f64>,
    /// The paper: "usually less than 0.5 seconds".
    pub paper_s: f64,
}

/// `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    pub format: String,
    pub setting: serde_json::Value,
    pub table1_oracle: Table1,
    pub table1_nearest_neighbour: Table1,
    /// The probabilistic predictor (`aip_core::forecast`), leave-one-user-out, pre-triggering
    /// on its most probable type.
    pub table1_forecast: Table1,
    /// The forecast with the decision-theoretic pre-trigger (`--pretrigger expected`).
    pub table1_expected: Table1,
    /// Eq. (1) and the forecast scored leave-one-user-out, on the users' own histories and on
    /// the histories the cell confirms.
    pub predictors: Vec<PredictorScores>,
    /// The returning-user experiment (forecast, learning table).
    pub returning: ReturningSummary,
    /// New users after the table learned another user's toolbox.
    pub after_learned: AfterLearnedSummary,
    /// The returning user's prior swept on validation whims (`aip eval --learned-priors`).
    pub learned_sweep: Vec<LearnedPriorPoint>,
    /// Waiting saved per toolbox against how long the human works between requests.
    pub sensitivity: Vec<Sensitivity>,
    pub paper: serde_json::Value,
    pub sequence: Vec<SequenceScores>,
    pub recognition: Vec<FractionScore>,
    pub decision: Decision,
    pub speed: Speed,
    pub timeline_user: usize,
    pub timeline: Vec<TimelineRun>,
    pub wall_s: BTreeMap<String, f64>,
}

/// One predictor's leave-one-user-out scores on one kind of history.
#[derive(Debug, Clone, Serialize)]
pub struct PredictorScores {
    /// `own` (the user's sequence) or `cell` (as the cell confirms it).
    pub histories: String,
    #[serde(flatten)]
    pub scores: aip_core::forecast::ForecastScores,
}

/// Eq. (1) and the forecast with its defaults, on both kinds of history.
pub fn predictor_scores(table: &LookupTable, layout: &CellLayout) -> Result<Vec<PredictorScores>, String> {
    use aip_core::forecast::{ForecastParams, Histories, Scored, forecast_loo};
    let mut v = vec![];
    for (h, name) in [(Histories::Own, "own"), (Histories::Cell, "cell")] {
        for s in [Scored::NearestNeighbour, Scored::Forecast(ForecastParams::default())] {
            v.push(PredictorScores { histories: name.into(), scores: forecast_loo(table, &layout.toolbox, s, h)? });
        }
    }
    Ok(v)
}

/// One user's returning-user experiment: the first toolbox with the user unseen (their row
/// left out of the table), the second (their sequence with the generator's whims) after the
/// table learned the first one's confirmed history.
#[derive(Debug, Clone, Serialize)]
pub struct Returning {
    pub user: usize,
    /// Steps where the second toolbox departs from the first.
    pub whims: usize,
    /// Waiting saved against the reactive run, first toolbox (forecast, unseen user), and the
    /// oracle's saving on it.
    pub first_saved_s: f64,
    pub first_oracle_saved_s: f64,
    /// The same for the second toolbox, after learning.
    pub second_saved_s: f64,
    pub second_oracle_saved_s: f64,
    /// `second_saved_s / second_oracle_saved_s`.
    pub second_share_of_oracle: f64,
    /// The second toolbox with the expected-wait pre-trigger (`--pretrigger expected`), and
    /// its share of the oracle's saving.
    pub second_expected_saved_s: f64,
    pub second_expected_share_of_oracle: f64,
}

/// A run's total waiting (s): the sum of its handovers' waits.
pub fn total_wait(r: &RunOut) -> f64 {
    r.steps.values().filter_map(|s| s.wait_s).sum()
}

impl Returning {
    /// From the runs: reactive, forecast, and oracle of each toolbox.
    #[allow(clippy::too_many_arguments)]
    pub fn of(
        user: usize,
        first: &[String],
        second: &[String],
        r1: &RunOut,
        f1: &RunOut,
        r2: &RunOut,
        f2: &RunOut,
        o2: &RunOut,
        o1: &RunOut,
        e2: &RunOut,
    ) -> Self {
        let s2 = total_wait(r2) - total_wait(f2);
        let o2s = total_wait(r2) - total_wait(o2);
        let e2s = total_wait(r2) - total_wait(e2);
        Returning {
            user,
            whims: first.iter().zip(second).filter(|(a, b)| a != b).count(),
            first_saved_s: total_wait(r1) - total_wait(f1),
            first_oracle_saved_s: total_wait(r1) - total_wait(o1),
            second_saved_s: s2,
            second_oracle_saved_s: o2s,
            second_share_of_oracle: s2 / o2s.max(1e-9),
            second_expected_saved_s: e2s,
            second_expected_share_of_oracle: e2s / o2s.max(1e-9),
        }
    }
}

/// Waiting saved per toolbox (mean over `users`, leave-one-user-out) when the human works
/// `work_s` between requests.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Sensitivity {
    pub work_s: f64,
    pub users: usize,
    pub nn_saved_s: f64,
    pub forecast_saved_s: f64,
    /// The forecast with the pre-trigger rule `expected`.
    pub expected_saved_s: f64,
    pub oracle_saved_s: f64,
}

/// The returning-user experiment over the users.
#[derive(Debug, Clone, Serialize, Default)]
pub struct ReturningSummary {
    /// The prior probability of a returning user the forecast used.
    pub learned_prior: f64,
    pub users: Vec<Returning>,
    /// Mean saving per toolbox, first and second, and the oracle's on the second.
    pub first_saved_s: f64,
    pub second_saved_s: f64,
    pub second_oracle_saved_s: f64,
    /// Mean of the per-user shares of the oracle's saving on the second toolbox.
    pub second_share_of_oracle: f64,
    /// The smallest per-user share (the goal: every user at 95 % or more).
    pub min_second_share_of_oracle: f64,
    /// The same with the expected-wait pre-trigger on the second toolbox.
    pub second_expected_saved_s: f64,
    pub second_expected_share_of_oracle: f64,
    pub min_second_expected_share_of_oracle: f64,
}

/// A new user at a cell whose table learned another user's toolbox (the previous user's
/// sequence), against the same user with nothing learned: what asking whether the user is a
/// returning one costs the users who are not.
#[derive(Debug, Clone, Serialize)]
pub struct AfterLearned {
    pub user: usize,
    /// Waiting saved against the reactive run, forecast pre-triggering always and with the
    /// expected-wait rule: with nothing learned, and after the other user was learned.
    pub forecast_saved_s: f64,
    pub expected_saved_s: f64,
    pub forecast_after_saved_s: f64,
    pub expected_after_saved_s: f64,
}

impl AfterLearned {
    /// From the runs: reactive, forecast and expected with nothing learned, then after.
    pub fn of(user: usize, r: &RunOut, f: &RunOut, e: &RunOut, fa: &RunOut, ea: &RunOut) -> Self {
        let saved = |x: &RunOut| total_wait(r) - total_wait(x);
        AfterLearned {
            user,
            forecast_saved_s: saved(f),
            expected_saved_s: saved(e),
            forecast_after_saved_s: saved(fa),
            expected_after_saved_s: saved(ea),
        }
    }
}

/// [`AfterLearned`] over the users.
#[derive(Debug, Clone, Serialize, Default)]
pub struct AfterLearnedSummary {
    pub learned_prior: f64,
    pub users: Vec<AfterLearned>,
    /// Means per toolbox.
    pub forecast_saved_s: f64,
    pub expected_saved_s: f64,
    pub forecast_after_saved_s: f64,
    pub expected_after_saved_s: f64,
    /// Users who save at least 1 s less after the other user was learned (expected-wait rule).
    pub expected_users_worse: usize,
}

impl AfterLearnedSummary {
    pub fn of(users: Vec<AfterLearned>, learned_prior: f64) -> Self {
        let n = users.len().max(1) as f64;
        let mean = |f: fn(&AfterLearned) -> f64| users.iter().map(f).sum::<f64>() / n;
        AfterLearnedSummary {
            learned_prior,
            forecast_saved_s: mean(|u| u.forecast_saved_s),
            expected_saved_s: mean(|u| u.expected_saved_s),
            forecast_after_saved_s: mean(|u| u.forecast_after_saved_s),
            expected_after_saved_s: mean(|u| u.expected_after_saved_s),
            expected_users_worse: users.iter().filter(|u| u.expected_after_saved_s < u.expected_saved_s - 1.0).count(),
            users,
        }
    }
}

/// One prior of a returning user, on validation whims: the returning users' second toolbox
/// and the new users after a learned one.
#[derive(Debug, Clone, Serialize)]
pub struct LearnedPriorPoint {
    pub learned_prior: f64,
    pub returning: ReturningSummary,
    pub after_learned: AfterLearnedSummary,
}

impl LearnedPriorPoint {
    pub fn of(learned_prior: f64, returning: Vec<Returning>, after: Vec<AfterLearned>) -> Self {
        let mut returning = ReturningSummary::of(returning, learned_prior);
        let mut after_learned = AfterLearnedSummary::of(after, learned_prior);
        // the per-user rows are in the run's log; the sweep keeps the means
        returning.users.clear();
        after_learned.users.clear();
        LearnedPriorPoint { learned_prior, returning, after_learned }
    }
}

impl ReturningSummary {
    pub fn of(users: Vec<Returning>, learned_prior: f64) -> Self {
        let n = users.len().max(1) as f64;
        let mean = |f: fn(&Returning) -> f64| users.iter().map(f).sum::<f64>() / n;
        ReturningSummary {
            first_saved_s: mean(|r| r.first_saved_s),
            second_saved_s: mean(|r| r.second_saved_s),
            second_oracle_saved_s: mean(|r| r.second_oracle_saved_s),
            second_share_of_oracle: mean(|r| r.second_share_of_oracle),
            min_second_share_of_oracle: users.iter().map(|r| r.second_share_of_oracle).fold(f64::INFINITY, f64::min),
            second_expected_saved_s: mean(|r| r.second_expected_saved_s),
            second_expected_share_of_oracle: mean(|r| r.second_expected_share_of_oracle),
            min_second_expected_share_of_oracle: users.iter().map(|r| r.second_expected_share_of_oracle).fold(f64::INFINITY, f64::min),
            learned_prior,
            users,
        }
    }
}

/// One lane segment of the timeline.
#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    pub lane: String,
    pub kind: String,
    pub start: f64,
    pub end: f64,
    pub label: String,
}

/// The timeline of one assembly.
#[derive(Debug, Clone, Serialize)]
pub struct TimelineRun {
    pub mode: String,
    pub segments: Vec<Segment>,
    pub total_wait_s: f64,
    pub end_s: f64,
}

/// Pools runs of many users into one (keys user * 1000 + step) for `summarize`.
pub fn pool(runs: &[RunOut]) -> RunOut {
    let mut p = RunOut { mode: runs.first().and_then(|r| r.mode), finished: true, ..RunOut::default() };
    for (u, r) in runs.iter().enumerate() {
        for (k, s) in &r.steps {
            p.steps.insert(u as u32 * 1000 + k, s.clone());
        }
        p.pregrasp.extend(r.pregrasp.iter().cloned());
        p.pregrasp_from_hedge.extend(r.pregrasp_from_hedge.iter().cloned());
        p.handover.extend(r.handover.iter().cloned());
        p.finished &= r.finished;
        p.cell_s += r.cell_s;
    }
    p
}

pub fn table1(main: &[RunOut], baseline: &[RunOut], layout: &CellLayout) -> Table1 {
    let s: Summary = summarize(&pool(main), Some(&pool(baseline)), &[], layout);
    let users = main.len();
    let extra: Vec<f64> = main.iter().zip(baseline).map(|(m, b)| total_wait(m) - total_wait(b)).collect();
    Table1 {
        users,
        per_type: s.per_type,
        saved_per_toolbox_s: s.saved_s.map(|v| v / users.max(1) as f64),
        net_reduction: s.net_reduction,
        mismatches_per_assembly: s.mismatches as f64 / users.max(1) as f64,
        wrong_parts: s.wrong_parts,
        unfinished: main.iter().chain(baseline).filter(|r| !r.finished).count(),
        extra_wait_per_user_s: extra.clone(),
        users_waiting_longer: extra.iter().filter(|e| **e > 0.0).count(),
        hedges_per_assembly: main.iter().flat_map(|r| r.steps.values()).filter(|s| s.decision.as_deref() == Some("hedge")).count() as f64
            / users.max(1) as f64,
        hedged: hedged(main),
    }
}

fn hedged(runs: &[RunOut]) -> BTreeMap<String, Hedged> {
    let mut waits: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for s in runs.iter().flat_map(|r| r.steps.values()).filter(|s| s.decision.as_deref() == Some("hedge")) {
        if let (Some(ty), Some(w)) = (&s.interaction, s.wait_s) {
            waits.entry(ty.clone()).or_default().push(w);
        }
    }
    waits.into_iter().map(|(ty, w)| (ty, Hedged { count: w.len(), wait_s: Some(w.iter().sum::<f64>() / w.len() as f64) })).collect()
}

pub fn sequence_scores(table: &LookupTable, init: Init, layout: &CellLayout) -> Result<SequenceScores, String> {
    let (by, mism): (Vec<StepAccuracy>, Vec<usize>) = next_action_loo(table, init, |l| layout.toolbox.interaction_of(l).map(String::from))?;
    let by_step: Vec<StepScore> = by
        .iter()
        .map(|s| StepScore {
            k: s.k,
            accuracy: s.correct as f64 / s.total as f64,
            type_accuracy: s.type_correct as f64 / s.total as f64,
            predicted: s.predicted,
            total: s.total,
        })
        .collect();
    Ok(SequenceScores {
        init: init.to_string(),
        accuracy: by_step.iter().map(|s| s.accuracy).sum::<f64>() / by_step.len().max(1) as f64,
        mismatches_per_assembly: mism.iter().sum::<usize>() as f64 / mism.len().max(1) as f64,
        mismatches: mism,
        by_step,
    })
}

/// The grasp frame's distance from where it should meet the human's real final wrist position.
pub fn handover_error(layout: &CellLayout, interaction: &str, q_final: &[f64], wrist_final: &[f64]) -> f64 {
    let p = layout.arm.forward(q_final).translation.vector;
    let target = Vector3::new(wrist_final[0], wrist_final[1], wrist_final[2])
        + layout.handover_offset(interaction).unwrap_or_else(|_| Vector3::zeros());
    (p - target).norm()
}

/// The end posture the executive commands by default (`ExecConfig::handover_ik`): IK of the
/// handover point for the predicted wrist `human_pred` (plus the type's offset), from eq. (7)'s
/// end posture `q_eq7` ([`CellLayout::handover_posture_near`]); eq. (7)'s where IK does not
/// converge from there, as the executive does.
pub fn ik_final(layout: &CellLayout, interaction: &str, q_eq7: &[f64], human_pred: &[f64]) -> Vec<f64> {
    if human_pred.len() != 3 {
        return q_eq7.to_vec();
    }
    let hand = Vector3::new(human_pred[0], human_pred[1], human_pred[2]);
    layout.handover_posture_near(interaction, &hand, q_eq7).unwrap_or_else(|| q_eq7.to_vec())
}

/// The first line of [`cases_csv`]: its format and version (`docs/formats.md`).
pub const CASES_FORMAT: &str = "# aip-eval-cases/1";

/// Every held-out case of the recognition and coordination cross-validation as CSV
/// (`aip eval --cases`, `docs/formats.md`): one row per demonstration and observed fraction,
/// the handover errors in metres as [`handover_error`] measures them.
pub fn cases_csv(held: &[HeldOut], layout: &CellLayout, steps: &[StepForecast]) -> String {
    let mut o = format!("{CASES_FORMAT}\n");
    o.push_str(
        "interaction,demo,fraction,observed_s,recognised,posterior_true,recognised_phase,posterior_true_phase,\
         duration_true_s,duration_estimated_s,duration_std_s,duration_peak_s,phase_true,phase_estimated,\
         error_prior_m,error_posterior_m,error_latest_m,error_phase_m,error_mixture_m,error_phase_ik_m,error_prior_ik_m,recognised_share_task_prior\n",
    );
    for h in held {
        let err = |q: &[f64]| handover_error(layout, &h.interaction, q, &h.human_final);
        let v = [
            h.duration_true,
            h.duration_estimated,
            h.duration_std,
            h.duration_peak,
            h.phase_true,
            h.phase_estimated,
            err(&h.robot_final_prior),
            err(&h.robot_final_posterior),
            err(&h.robot_final_latest),
            err(&h.robot_final_phase),
            err(&h.robot_final_mixture),
            err(&ik_final(layout, &h.interaction, &h.robot_final_phase, &h.human_final_phase)),
            err(&ik_final(layout, &h.interaction, &h.robot_final_prior, &h.human_final_prior)),
        ];
        let mut v: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
        v.push(task_prior_share(h, steps, TASK_PRIOR_FLOOR).map(|s| format!("{s:.4}")).unwrap_or_default());
        o.push_str(&format!(
            "{},{},{},{:.4},{},{:.6},{},{:.6},{}\n",
            csv_field(&h.interaction),
            h.demo,
            h.fraction,
            h.observed_s,
            csv_field(&h.recognised),
            h.posterior_true,
            csv_field(&h.recognised_phase),
            h.posterior_true_phase,
            v.join(",")
        ));
    }
    o
}

/// A CSV field: quoted (RFC 4180) when it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

/// The share of held-out cases whose recognised interaction (`said`) is the true one.
fn accuracy(at: &[&HeldOut], said: fn(&HeldOut) -> &String) -> f64 {
    at.iter().filter(|h| *said(h) == h.interaction).count() as f64 / at.len().max(1) as f64
}

/// [`accuracy`] per true interaction.
fn accuracy_by_interaction(at: &[&HeldOut], said: fn(&HeldOut) -> &String) -> BTreeMap<String, f64> {
    let mut by: BTreeMap<String, Vec<&HeldOut>> = BTreeMap::new();
    for h in at {
        by.entry(h.interaction.clone()).or_default().push(h);
    }
    by.into_iter().map(|(k, v)| (k, accuracy(&v, said))).collect()
}

/// One step of a table user's assembly: its interaction type, and the type probabilities the
/// sequence forecast gave it from the steps before, with the user left out of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct StepForecast {
    /// The type of the part the user really wanted.
    pub truth: String,
    /// `P(type | history)`.
    pub types: BTreeMap<String, f64>,
}

/// Every step of the first `users` users of `table` (all, when fewer), forecast
/// leave-one-user-out ([`StepForecast`]).
pub fn step_forecasts(table: &LookupTable, toolbox: &aip_core::task::Toolbox, users: usize) -> Result<Vec<StepForecast>, String> {
    use aip_core::forecast::{ForecastParams, Histories, Scored, forecast_loo_each};
    let mut out = vec![];
    forecast_loo_each(table, toolbox, Scored::Forecast(ForecastParams::default()), Histories::Own, |s| {
        if let (true, Some(ty)) = (s.user < users, toolbox.interaction_of(s.truth)) {
            out.push(StepForecast { truth: ty.to_string(), types: s.forecast.types.iter().map(|t| (t.name.clone(), t.p)).collect() });
        }
    })?;
    Ok(out)
}

/// The share of `steps` of the case's interaction type under whose forecast, taken as eq. (4)'s
/// prior (`aip_core::stats::task_log_prior` with `floor`), the case is recognised: its
/// interaction's posterior above every other's. `None` without such steps.
pub fn task_prior_share(h: &HeldOut, steps: &[StepForecast], floor: f64) -> Option<f64> {
    let truth = h.names.iter().position(|n| *n == h.interaction)?;
    let (mut right, mut n) = (0usize, 0usize);
    for s in steps.iter().filter(|s| s.truth == h.interaction) {
        let p: Vec<f64> = h.names.iter().map(|n| s.types.get(n).copied().unwrap_or(0.0)).collect();
        let prior = aip_core::stats::task_log_prior(&p, floor)?;
        let post = aip_core::stats::posterior_from_log(&h.log_likelihood_phase, &prior);
        n += 1;
        if post.iter().enumerate().all(|(i, q)| i == truth || *q < post[truth]) {
            right += 1;
        }
    }
    (n > 0).then(|| right as f64 / n as f64)
}

/// The floor the evaluation's task prior mixes in: the executive's default.
pub const TASK_PRIOR_FLOOR: f64 = aip_primitives::executive::TASK_PRIOR_FLOOR;

pub fn fraction_scores(held: &[HeldOut], fractions: &[f64], layout: &CellLayout, steps: &[StepForecast]) -> Vec<FractionScore> {
    fractions
        .iter()
        .map(|&f| {
            let at: Vec<&HeldOut> = held.iter().filter(|h| (h.fraction - f).abs() < 1e-12).collect();
            let post: Vec<f64> =
                at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_posterior, &h.human_final)).collect();
            let prior: Vec<f64> = at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_prior, &h.human_final)).collect();
            let latest: Vec<f64> =
                at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_latest, &h.human_final)).collect();
            let with_phase: Vec<f64> =
                at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_phase, &h.human_final)).collect();
            let ratio: Vec<f64> = with_phase.iter().zip(&prior).map(|(a, b)| a / b.max(1e-9)).collect();
            let mixture_ratio: Vec<f64> = at
                .iter()
                .zip(&prior)
                .map(|(h, b)| handover_error(layout, &h.interaction, &h.robot_final_mixture, &h.human_final) / b.max(1e-9))
                .collect();
            let components_ratio: Vec<f64> = at
                .iter()
                .zip(&prior)
                .filter(|(h, _)| !h.robot_final_components.is_empty())
                .map(|(h, b)| handover_error(layout, &h.interaction, &h.robot_final_components, &h.human_final) / b.max(1e-9))
                .collect();
            let ik: Vec<f64> = at
                .iter()
                .map(|h| {
                    handover_error(
                        layout,
                        &h.interaction,
                        &ik_final(layout, &h.interaction, &h.robot_final_phase, &h.human_final_phase),
                        &h.human_final,
                    )
                })
                .collect();
            let prior_ik: Vec<f64> = at
                .iter()
                .map(|h| {
                    handover_error(
                        layout,
                        &h.interaction,
                        &ik_final(layout, &h.interaction, &h.robot_final_prior, &h.human_final_prior),
                        &h.human_final,
                    )
                })
                .collect();
            let ik_ratio: Vec<f64> = ik.iter().zip(&prior).map(|(a, b)| a / b.max(1e-9)).collect();
            let ik_ratio_ik: Vec<f64> = ik.iter().zip(&prior_ik).map(|(a, b)| a / b.max(1e-9)).collect();
            let rel =
                |d: fn(&HeldOut) -> f64| median(&at.iter().map(|h| (d(h) - h.duration_true).abs() / h.duration_true).collect::<Vec<_>>());
            FractionScore {
                fraction: f,
                accuracy: accuracy(&at, |h| &h.recognised),
                accuracy_by_interaction: accuracy_by_interaction(&at, |h| &h.recognised),
                posterior_error_m: median(&post).unwrap_or(f64::NAN),
                prior_error_m: median(&prior).unwrap_or(f64::NAN),
                latest_error_m: median(&latest).unwrap_or(f64::NAN),
                accuracy_phase: accuracy(&at, |h| &h.recognised_phase),
                accuracy_task_prior: at
                    .iter()
                    .map(|h| task_prior_share(h, steps, TASK_PRIOR_FLOOR))
                    .collect::<Option<Vec<f64>>>()
                    .filter(|v| !v.is_empty())
                    .map(|v| v.iter().sum::<f64>() / v.len() as f64),
                accuracy_phase_by_interaction: accuracy_by_interaction(&at, |h| &h.recognised_phase),
                phase_error_m: median(&with_phase).unwrap_or(f64::NAN),
                phase_error_ratio: median(&ratio).unwrap_or(f64::NAN),
                mixture_error_ratio: median(&mixture_ratio).unwrap_or(f64::NAN),
                components_error_ratio: median(&components_ratio),
                ik_error_m: median(&ik).unwrap_or(f64::NAN),
                ik_error_ratio: median(&ik_ratio).unwrap_or(f64::NAN),
                prior_ik_error_m: median(&prior_ik).unwrap_or(f64::NAN),
                ik_error_ratio_ik_prior: median(&ik_ratio_ik).unwrap_or(f64::NAN),
                phase_abs_error: median(&at.iter().map(|h| (h.phase_estimated - h.phase_true).abs()).collect::<Vec<_>>())
                    .unwrap_or(f64::NAN),
                duration_rel_error: rel(|h| h.duration_estimated).unwrap_or(f64::NAN),
                peak_duration_rel_error: rel(|h| h.duration_peak).unwrap_or(f64::NAN),
                n: at.len(),
            }
        })
        .collect()
}

pub fn decision(held: &[HeldOut]) -> Decision {
    let mut by_demo: BTreeMap<(String, usize), Vec<&HeldOut>> = BTreeMap::new();
    for h in held {
        by_demo.entry((h.interaction.clone(), h.demo)).or_default().push(h);
    }
    let (mut fr, mut secs, mut never, mut wrong) = (vec![], vec![], 0, 0);
    for v in by_demo.values_mut() {
        v.sort_by(|a, b| a.fraction.total_cmp(&b.fraction));
        wrong += v.iter().filter(|h| h.recognised != h.interaction && 1.0 - h.posterior_true > CONFIDENT).count();
        match v.iter().find(|h| h.posterior_true > CONFIDENT) {
            Some(h) => {
                fr.push(h.fraction);
                secs.push(h.observed_s);
            }
            None => never += 1,
        }
    }
    Decision { median_fraction: median(&fr), median_s: median(&secs), never, wrong_confident: wrong, n: by_demo.len() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(truth: &str, plate: f64) -> StepForecast {
        StepForecast { truth: truth.into(), types: [("plate".to_string(), plate), ("screw".to_string(), 1.0 - plate)].into() }
    }

    #[test]
    fn a_case_is_recognised_under_the_forecasts_whose_prior_its_movement_outweighs() {
        // a screw case whose movement favours the plate by e^1 (posterior 0.73 uniform): it is
        // recognised under the steps whose prior odds for the screw beat e^1, by hand
        let h = HeldOut {
            interaction: "screw".into(),
            names: vec!["plate".into(), "screw".into()],
            log_likelihood_phase: vec![-10.0, -11.0],
            ..HeldOut::default()
        };
        // λ = 0: P(screw) 0.9 (odds 9 > e) and 0.8 (4 > e) recognise it, 0.7 (2.33 < e) and 0.5
        // do not; plate steps do not count for a screw case
        let steps = [step("screw", 0.1), step("screw", 0.2), step("screw", 0.3), step("screw", 0.5), step("plate", 0.0)];
        assert_eq!(task_prior_share(&h, &steps, 0.0), Some(0.5));
        // λ = 1 is the uniform prior: the movement alone, a plate
        assert_eq!(task_prior_share(&h, &steps, 1.0), Some(0.0));
        // λ = 0.5: P(screw) 0.9 -> 0.7 (odds 2.33 < e): none
        assert_eq!(task_prior_share(&h, &steps, 0.5), Some(0.0));
        // no step of its type, or its interaction unknown to the forecast's cases: no share
        assert_eq!(task_prior_share(&h, &steps[4..], 0.0), None);
        assert_eq!(task_prior_share(&HeldOut { interaction: "bolt".into(), ..h.clone() }, &steps, 0.0), None);
    }
}
