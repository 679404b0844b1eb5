//! The Markdown report of `aip eval` (docs/results.md): every number in it comes from the
//! results, none is typed by hand.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::plots::Figure;
use crate::results::{Decision, FractionScore, PAPER_SAVED_S, Results, Table1};
use crate::table1::paper_reduction;

fn pct(v: Option<f64>) -> String {
    v.map(|v| format!("{:.1} %", 100.0 * v)).unwrap_or_else(|| "-".into())
}

/// The paper's reduction for a type, as it prints it (whole percent).
fn paper_pct(ty: &str) -> String {
    paper_reduction(ty).map(|v| format!("{:.0} %", 100.0 * v)).unwrap_or_else(|| "-".into())
}

fn secs(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into())
}

fn table1_md(out: &mut String, t: &Table1, paper: &serde_json::Value) {
    let _ = writeln!(
        out,
        "| part | handovers | right pre-grasps | pre-grasp (s) | grasp + handover (s) | wait reactive (s) | wait anticipative (s) | reduction | paper | wait after a wrong guess (s) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|");
    for (ty, s) in &t.per_type {
        let p = paper["reduction"][ty].as_f64();
        let _ = writeln!(
            out,
            "| {ty} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            s.count,
            s.correct,
            secs(s.pregrasp_s),
            secs(s.handover_s),
            secs(s.reactive_wait_s),
            secs(s.wait_s),
            pct(s.reduction),
            pct(p),
            secs(s.mismatch_wait_s)
        );
    }
    let _ = writeln!(
        out,
        "\n{} assemblies; waiting saved per toolbox **{} s** (paper: ~{:.0} s), {} of all waiting; {:.2} wrong-type pre-grasps per assembly; {} handovers of another part of the wanted type; {} unfinished.\n",
        t.users,
        t.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
        paper["saved_per_toolbox_s"].as_f64().unwrap_or(f64::NAN),
        pct(t.net_reduction),
        t.mismatches_per_assembly,
        t.wrong_parts,
        t.unfinished
    );
}

/// The section on the probabilistic predictor: its scores against eq. (1), Table 1 in the cell,
/// and the returning users.
fn forecast_md(o: &mut String, r: &Results) {
    let _ = writeln!(o, "## Beyond eq. (1): the forecast\n");
    let _ = writeln!(
        o,
        "`aip_core::forecast` (`docs/predictor.md`): the probability of every next part from the table's rows, weighted by how much they \
         agree with the history in the types of the last steps and in labels, with the toolbox's rules as hard knowledge (a part that \
         cannot come next gets 0). Leave-one-user-out: each user predicted from the table without its own row, on the user's own \
         history and on the history the cell confirms (where the robot brought another part of the wanted type, the history records \
         that part). Eq. (1) is scored as a one-hot forecast (Brier 0 when right, 2 when wrong).\n"
    );
    let _ = writeln!(
        o,
        "| histories | predictor | part accuracy | type accuracy | Brier (part) | Brier (type) | log loss (type) | wrong types per assembly |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|");
    for p in &r.predictors {
        let s = &p.scores;
        let _ = writeln!(
            o,
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {:.2} |",
            p.histories,
            if s.predictor == "nn" { "eq. (1)" } else { "forecast" },
            s.accuracy,
            s.type_accuracy,
            s.brier,
            s.type_brier,
            if s.type_log_loss.is_finite() { format!("{:.3}", s.type_log_loss) } else { "inf".into() },
            s.wrong_types_per_assembly
        );
    }
    let _ = writeln!(
        o,
        "\n**The forecast in the cell, leave-one-user-out** (pre-grasping the most probable type, as eq. (1) does; the cell's default):\n"
    );
    table1_md(o, &r.table1_forecast, &r.paper);
    let _ = writeln!(
        o,
        "**The forecast with the expected-wait pre-trigger** (`--pretrigger expected`, `aip_core::pretrigger`): at each prediction the \
         robot takes the motion of the least expected wait over the forecast's type probabilities: pre-grasp a type, move to the hedging \
         posture above the middle of the stations (from which either pre-grasp is a short move at the same joint speed), or stay at \
         rest. The right pre-grasps and their waits are counted as above; the hedged handovers are below the table.\n"
    );
    table1_md(o, &r.table1_expected, &r.paper);
    let e = &r.table1_expected;
    let _ = writeln!(
        o,
        "{:.2} hedges per assembly; hedged handovers: {}.\n",
        e.hedges_per_assembly,
        if e.hedged.is_empty() {
            "none".to_string()
        } else {
            e.hedged.iter().map(|(ty, h)| format!("{ty} {} (mean wait {} s)", h.count, secs(h.wait_s))).collect::<Vec<_>>().join(", ")
        }
    );
    let longer = |t: &Table1| t.users_waiting_longer;
    let _ = writeln!(
        o,
        "Users who waited longer in all than under the reactive baseline: {} with the forecast, {} with the forecast and the expected-wait pre-trigger, {} with eq. (1).\n",
        longer(&r.table1_forecast),
        longer(&r.table1_expected),
        longer(&r.table1_nearest_neighbour)
    );
    if let Some(rel) = r.predictors.iter().find(|p| p.histories == "cell" && p.scores.predictor == "forecast") {
        let _ = writeln!(o, "Reliability of the forecast's most probable type (the cell's histories):\n");
        let _ = writeln!(o, "| stated probability | predictions | mean stated | share right |\n|---|---|---|---|");
        for b in rel.scores.reliability.iter().filter(|b| b.n > 0) {
            let _ = writeln!(o, "| {:.1}-{:.1} | {} | {:.3} | {:.3} |", b.lo, b.hi, b.n, b.stated, b.observed);
        }
        let _ = writeln!(o);
    }
    let rt = &r.returning;
    if !rt.users.is_empty() {
        let _ = writeln!(
            o,
            "**Returning users** (the table learns, as `aip-sequencer --learn` does): each user's first toolbox with their row left out \
             of the table, then a second toolbox (their sequence with the generator's whims: {} of {} users changed at least one step) after the \
             table learned the first one's confirmed history. Waiting saved per toolbox: first {:.0} s, second {:.0} s; the oracle saves {:.0} s \
             on the second, so the second reaches {:.1} % of the oracle's saving on average, {:.1} % for the worst user.\n",
            rt.users.iter().filter(|u| u.whims > 0).count(),
            rt.users.len(),
            rt.first_saved_s,
            rt.second_saved_s,
            rt.second_oracle_saved_s,
            rt.second_share_of_oracle * 100.0,
            rt.min_second_share_of_oracle * 100.0
        );
        let _ = writeln!(
            o,
            "With the expected-wait pre-trigger on the second toolbox: {:.0} s saved, {:.1} % of the oracle's saving on average, {:.1} % for the worst user.\n",
            rt.second_expected_saved_s,
            rt.second_expected_share_of_oracle * 100.0,
            rt.min_second_expected_share_of_oracle * 100.0
        );
        let group = |whims: bool| {
            let g: Vec<&crate::results::Returning> = rt.users.iter().filter(|u| (u.whims > 0) == whims).collect();
            if g.is_empty() {
                "none".to_string()
            } else {
                format!("{:.1} % on average, {:.1} % for the worst", share(g.iter().copied()) * 100.0, worst(g.iter().copied()) * 100.0)
            }
        };
        let _ = writeln!(
            o,
            "The forecast asks whether the user is the one it learned (prior {}, `--learned-prior`). With the expected-wait pre-trigger, users \
             whose second toolbox repeats the first: {}; users with whims: {}.\n",
            rt.learned_prior,
            group(false),
            group(true),
        );
    }
    let al = &r.after_learned;
    if !al.users.is_empty() {
        let _ = writeln!(
            o,
            "**A new user after a learned one** (what asking costs the users who are not returning): each user leave-one-user-out, \
             the table having learned the previous user's toolbox (prior {}). Waiting saved per toolbox: forecast {:.0} s (nothing learned: {:.0} s), \
             with the expected-wait pre-trigger {:.0} s (nothing learned: {:.0} s); {} of {} users save at least 1 s less with the rule.\n",
            al.learned_prior,
            al.forecast_after_saved_s,
            al.forecast_saved_s,
            al.expected_after_saved_s,
            al.expected_saved_s,
            al.expected_users_worse,
            al.users.len()
        );
    }
    if !r.learned_sweep.is_empty() {
        let _ = writeln!(
            o,
            "**The returning user's prior**, swept on whims of other seeds than those above (`aip eval --learned-priors`): the returning users' second \
             toolbox (share of the oracle's saving, mean and worst) and a new user after a learned one (waiting saved per toolbox), expected-wait pre-trigger.\n"
        );
        let _ = writeln!(
            o,
            "| prior | returning, mean | returning, worst | returning, always | new user after a learned one (s) | new users worse |"
        );
        let _ = writeln!(o, "|---|---|---|---|---|---|");
        for p in &r.learned_sweep {
            let _ = writeln!(
                o,
                "| {} | {:.1} % | {:.1} % | {:.1} % | {:.0} | {} |",
                p.learned_prior,
                p.returning.second_expected_share_of_oracle * 100.0,
                p.returning.min_second_expected_share_of_oracle * 100.0,
                p.returning.second_share_of_oracle * 100.0,
                p.after_learned.expected_after_saved_s,
                p.after_learned.expected_users_worse
            );
        }
        let _ = writeln!(o);
    }
}

/// The mean share of the oracle's saving on the second toolbox (expected-wait rule).
fn share<'a>(users: impl Iterator<Item = &'a crate::results::Returning>) -> f64 {
    let v: Vec<f64> = users.map(|u| u.second_expected_share_of_oracle).collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The smallest share of the oracle's saving on the second toolbox (expected-wait rule).
fn worst<'a>(users: impl Iterator<Item = &'a crate::results::Returning>) -> f64 {
    users.map(|u| u.second_expected_share_of_oracle).fold(f64::INFINITY, f64::min)
}

/// The sensitivity experiment's table.
fn sensitivity_md(o: &mut String, r: &Results) {
    if r.sensitivity.is_empty() {
        return;
    }
    let _ = writeln!(
        o,
        "**Sensitivity to the human's pace**: waiting saved per toolbox when the human works a fixed time between requests (the \
         cell's human works 15-30 s, longer than any pre-grasp), over the first {} users, leave-one-user-out:\n",
        r.sensitivity[0].users
    );
    let _ = writeln!(
        o,
        "| work (s) | eq. (1) (s) | forecast (s) | forecast, expected-wait pre-trigger (s) | oracle (s) |\n|---|---|---|---|---|"
    );
    for s in &r.sensitivity {
        let _ = writeln!(
            o,
            "| {:.0} | {:.0} | {:.0} | {:.0} | {:.0} |",
            s.work_s, s.nn_saved_s, s.forecast_saved_s, s.expected_saved_s, s.oracle_saved_s
        );
    }
    let _ = writeln!(o);
}

/// The storyboard of one recorded run (see [`crate::render::storyboard`]).
#[derive(Debug, Clone)]
pub struct Storyboard {
    /// The picture.
    pub png: std::path::PathBuf,
    /// The recording it was rendered from.
    pub recording: std::path::PathBuf,
    /// What each panel shows.
    pub moments: Vec<crate::render::Moment>,
}

/// The report, its figure links relative to `path`; `out` is the folder of results.json and
/// the figures (and the storyboard, if any), `users` the `--users` given.
pub fn markdown(
    r: &Results,
    figures: &[Figure],
    story: Option<&Storyboard>,
    path: &Path,
    out: &Path,
    users: Option<usize>,
) -> Result<String> {
    let mut o = String::new();
    let cmd = format!(
        "cargo run --release -p aip -- eval --out {} --report {}{}",
        out.display(),
        path.display(),
        users.map(|u| format!(" --users {u}")).unwrap_or_default()
    );
    let _ = writeln!(o, "# Results\n");
    let _ = writeln!(
        o,
        "Generated by `{cmd}` from the shipped data ({}, {}); do not edit: run the command again. \
         It took {:.0} s on this machine (2 cores). The numbers are also in [results.json]({}).\n",
        r.setting["table"].as_str().unwrap_or("?"),
        r.setting["demos"].as_str().unwrap_or("?"),
        r.wall_s.get("total").copied().unwrap_or(f64::NAN),
        relative(path, &out.join("results.json"))
    );
    let _ = writeln!(
        o,
        "Assemblies run in the simulated cell ({} arm, seed {}), with the same executive as `aip cell`, in one process. \
         Recognition and coordination are {}-fold cross-validated over the demonstrations.\n",
        r.setting["fidelity"].as_str().unwrap_or("?"),
        r.setting["seed"],
        r.setting["folds"]
    );

    let _ = writeln!(o, "## Table 1: waiting time per handover\n");
    let _ = writeln!(
        o,
        "As the paper's Table 1: the anticipative wait and the reduction count the handovers whose pre-grasp was of the right type; \
         the last column is the wait after a wrong guess (back off, switch). Reactive is the same assembly with no prediction.\n"
    );
    let _ = writeln!(
        o,
        "**Nearest neighbour, leave-one-user-out** (eq. 1 over the table without the user's own sequence; the paper's method, without its optimism):\n"
    );
    table1_md(&mut o, &r.table1_nearest_neighbour, &r.paper);
    let _ = writeln!(o, "**Oracle predictor** (the user's true next part: the upper bound of pre-triggering):\n");
    table1_md(&mut o, &r.table1_oracle, &r.paper);
    let nn = &r.table1_nearest_neighbour;
    let or = &r.table1_oracle;
    let _ = writeln!(
        o,
        "Side by side with the paper: it reports {} (plate) and {} (screw) from the robot's motion times alone, 10 / (10 + 17) and 11 / (11 + 20), \
         and about {:.0} s per toolbox, counting every handover as pre-triggered right. The cell reproduces the per-type reductions with the oracle \
         ({} / {}) and, for the right guesses, with the nearest neighbour ({} / {}); what the paper leaves out is the cost of the wrong guesses: \
         with the users' own sequences left out of the table the saving per toolbox is {} s instead of {} s.\n",
        paper_pct("plate"),
        paper_pct("screw"),
        PAPER_SAVED_S,
        pct(or.per_type.get("plate").and_then(|s| s.reduction)),
        pct(or.per_type.get("screw").and_then(|s| s.reduction)),
        pct(nn.per_type.get("plate").and_then(|s| s.reduction)),
        pct(nn.per_type.get("screw").and_then(|s| s.reduction)),
        nn.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
        or.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
    );
    if let Some(mf) = r.sequence.iter().find(|s| s.init == "most-frequent") {
        let _ = writeln!(
            o,
            "The cell makes {:.2} wrong-type pre-grasps per assembly where eq. (1) on the users' true histories makes {:.2} (next section): \
             the simulated human takes any part of the wanted type, so a delivery of another part of that type ({} here) makes the confirmed \
             history, which the sequencer sees, depart from the user's own sequence.\n",
            nn.mismatches_per_assembly, mf.mismatches_per_assembly, nn.wrong_parts
        );
    }

    let _ = writeln!(o, "## Sequence prediction (eq. 1)\n");
    let _ = writeln!(o, "Next-action accuracy at step K over the users, each predicted from the table without its own row.\n");
    let mut head = String::from("| K |");
    let mut sep = String::from("|---|");
    for s in &r.sequence {
        let _ = write!(head, " part, {} | type, {} |", s.init, s.init);
        sep.push_str("---|---|");
    }
    let _ = writeln!(o, "{head}\n{sep}");
    let n = r.sequence.first().map(|s| s.by_step.len()).unwrap_or(0);
    for k in 0..n {
        let mut row = format!("| {k} |");
        for s in &r.sequence {
            let p = &s.by_step[k];
            let _ = write!(row, " {:.2} | {:.2} |", p.accuracy, p.type_accuracy);
        }
        let _ = writeln!(o, "{row}");
    }
    let _ = writeln!(o);
    for s in &r.sequence {
        let _ = writeln!(
            o,
            "- init `{}`: mean part accuracy {:.2}; {:.2} predictions of the wrong type per assembly (each a back-off and switch).",
            s.init, s.accuracy, s.mismatches_per_assembly
        );
    }
    let _ = writeln!(o);

    forecast_md(&mut o, r);
    sensitivity_md(&mut o, r);

    recognition_md(&mut o, &r.recognition, &r.decision, r.setting["confident"].as_f64().unwrap_or(crate::results::CONFIDENT));
    noise_floor_md(&mut o, r.setting["observation_noise"].as_f64().unwrap_or(0.0));
    let n = r.setting["onset_candidates"].as_u64().unwrap_or(1) as usize;
    let onsets = (n > 1).then(|| (r.setting["onset_centre"].as_f64().unwrap_or(0.0), r.setting["onset_window"].as_f64().unwrap_or(0.0), n));
    let durations = r.setting["phase_candidates"].as_u64().map_or(aip_core::phase::DEFAULT_CANDIDATES, |n| n as usize);
    onset_md(&mut o, r.setting["onset_error"].as_str().unwrap_or("0"), onsets, durations);

    let _ = writeln!(o, "## Speed\n");
    let s = &r.speed;
    let _ = writeln!(
        o,
        "Recognition over all interactions plus the robot's 100-step posterior-mean trajectory, {} wrist samples: median **{:.0} µs** (p90 {:.0} µs, {} runs, measured by `aip eval`){}; \
         the paper: \"usually less than {} seconds\". The zenoh path (a wrist sample in, the re-conditioned trajectory at the arm) is in the README's benchmarks \
         (`cargo bench -p aip-eval --bench latency`).\n",
        s.samples,
        s.median_us,
        s.p90_us,
        s.reps,
        s.criterion_median_us
            .map(|v| format!("; criterion (`cargo bench -p aip-core --bench ipromp`, 30 samples): {v:.0} µs"))
            .unwrap_or_else(|| "; run `cargo bench -p aip-core --bench ipromp` for criterion's figure".into()),
        s.paper_s
    );

    let _ = writeln!(o, "## Figures\n");
    for f in figures {
        let _ = writeln!(o, "![{}]({})\n\n{} ([SVG]({}))\n", f.name, relative(path, &f.png), f.caption, relative(path, &f.svg));
    }
    if let Some(s) = story {
        let _ = writeln!(o, "## One handover as the cell saw it\n");
        let _ = writeln!(
            o,
            "Rendered by `aip eval` (`aip_eval::render`, the renderer of `aip render`) from the recording of user {}'s anticipative \
             assembly, `{}` (the in-process run's messages recorded as the recorder records them; written by `aip eval`, not \
             committed; `aip render {} --out storyboard.gif` animates it):\n",
            r.timeline_user,
            s.recording.display(),
            s.recording.display()
        );
        let _ = writeln!(o, "![storyboard]({})\n", relative(path, &s.png));
        for m in &s.moments {
            // the captions are numbered: an ordered list
            let _ = writeln!(o, "{} (cell time {:.1} s)", m.caption, m.t);
        }
        let _ = writeln!(o);
    }
    let _ = writeln!(o, "## How long it took\n");
    let _ = writeln!(o, "| part | wall (s) |\n|---|---|");
    for (k, v) in &r.wall_s {
        let _ = writeln!(o, "| {k} | {v:.1} |");
    }
    Ok(o)
}

/// The section "Recognition (eq. 4-6) and coordination (eq. 7)": cross-validated recognition
/// and the handover error by observed fraction, with the phase from the mean duration (the
/// paper) and estimated (`aip_core::phase`), and when a decision became confident
/// (`aip eval --recognition-only` prints it alone).
/// The recognition section's observation noise floor (`aip eval --observation-noise`), when
/// one was set: nothing for the models' own `σ²`.
pub fn noise_floor_md(o: &mut String, floor: f64) {
    if floor > 0.0 {
        let _ = writeln!(
            o,
            "Observation noise of this section: each interaction's cross-validated `σ²` raised to at least {floor:e} m² (`--observation-noise`), as the cell's executive does with its floor.\n"
        );
    }
}

/// What the recognition section's onsets were (`aip eval --onset-error`, `--onset-candidates`):
/// nothing when the onsets were exact and known.
pub fn onset_md(o: &mut String, error: &str, onsets: Option<(f64, f64, usize)>, durations: usize) {
    if durations != aip_core::phase::DEFAULT_CANDIDATES {
        let _ =
            writeln!(o, "Phase estimation of this section with {durations} candidate durations per interaction (`--phase-candidates`).\n");
    }
    match error.parse::<f64>() {
        Ok(0.0) => {}
        Ok(e) => {
            let _ = writeln!(
                o,
                "Onsets of this section: every held-out movement dated {:.0} ms before its true start (`--onset-error`).\n",
                e * 1e3
            );
        }
        Err(_) => {
            let _ = writeln!(
                o,
                "Onsets of this section: every held-out movement dated as the cell's reach detector dates a simulated reach (`--onset-error {error}`).\n"
            );
        }
    }
    if let Some((c, h, n)) = onsets {
        let _ = writeln!(
            o,
            "Phase estimation with {n} candidate onsets over {:.0} ± {:.0} ms after the dated one (`--onset-candidates`), by the candidate durations.\n",
            c * 1e3,
            h * 1e3
        );
    }
}

/// How early the cell's reach detector dates simulated reaches ([`crate::onset::dating`]).
pub fn dating_md(o: &mut String, dated: &[Option<crate::onset::Dating>], rate: f64, noise: f64) {
    let mut early: Vec<f64> = dated.iter().flatten().map(|d| d.early * 1e3).collect();
    let noticed: Vec<f64> = dated.iter().flatten().map(|d| d.noticed * 1e3).collect();
    early.sort_by(f64::total_cmp);
    let q = |p: f64| early.get(((early.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
    let _ = writeln!(
        o,
        "The cell's reach detector on {} simulated reaches ({rate:.0} Hz, {:.1} mm marker noise; {} never detected): it dates the start {:.0} ms early (median; 5-95 %: {:.0} to {:.0} ms) and notices the reach {:.0} ms after it started (median).\n",
        dated.len(),
        noise * 1e3,
        dated.iter().filter(|d| d.is_none()).count(),
        q(0.5),
        q(0.05),
        q(0.95),
        aip_core::eval::median(&noticed).unwrap_or(f64::NAN)
    );
}

pub fn recognition_md(o: &mut String, recognition: &[FractionScore], decision: &Decision, confident: f64) {
    let _ = writeln!(o, "## Recognition (eq. 4-6) and coordination (eq. 7)\n");
    let _ = writeln!(
        o,
        "Held-out demonstrations observed up to a fraction of the movement (phase from the demonstrated mean duration, as the paper does). \
         Handover error: distance of the robot's grasp frame at the end of the mean handover trajectory from where it should meet the human's real final wrist position \
         (the wrist plus the cell's designed handover offset), median, for the posterior (eq. 7 on the observed part of the movement), the prior, \
         and eq. 7 on the latest wrist sample taken as the end of the movement (the paper's rule for the handover; the executive now uses eq. 7 with phase estimation, below).\n"
    );
    let names: Vec<String> = recognition.first().map(|f| f.accuracy_by_interaction.keys().cloned().collect()).unwrap_or_default();
    let mut head = String::from("| observed | accuracy |");
    let mut sep = String::from("|---|---|");
    for nme in &names {
        let _ = write!(head, " {nme} |");
        sep.push_str("---|");
    }
    let _ =
        writeln!(o, "{head} error, posterior (cm) | error, prior (cm) | error, latest wrist as end (cm) | cases |\n{sep}---|---|---|---|");
    for f in recognition {
        let mut row = format!("| {:.0} % | {:.2} |", f.fraction * 100.0, f.accuracy);
        for nme in &names {
            let _ = write!(row, " {:.2} |", f.accuracy_by_interaction.get(nme).copied().unwrap_or(f64::NAN));
        }
        let _ = writeln!(
            o,
            "{row} {:.1} | {:.1} | {:.1} | {} |",
            f.posterior_error_m * 100.0,
            f.prior_error_m * 100.0,
            f.latest_error_m * 100.0,
            f.n
        );
    }
    let _ = writeln!(
        o,
        "\n### With phase estimation (the duration unknown)\n\n\
         The same held-out demonstrations, now with the movement's duration estimated (`aip_core::phase`, Maeda et al. 2017): {} candidate durations per interaction \
         covering its demonstrated durations and a human 0.7-1.4x its mean speed, recognition marginalising them, eq. (7) at the most probable duration \
         (the log-evidence's peak between the candidates, `PhaseTracker::posterior`: what the executive conditions on); \
         the observation noise and the prior's shrinkage cross-validated by `aip train`. The shipped demonstrations' speeds vary 0.65-1.35x the mean. \
         Ratio: the median over cases of the conditioned end posture's error divided by the prior's (the issue's goal: at most 0.5 at 30 %, 0.3 at 50 %, 0.1 at 80 %); \
         beside it the same ratio for eq. (7) on the mixture over the candidates (the duration integrated out, what the cell used before). \
         Duration error: of the posterior mean, and of the most probable duration. \
         End by IK: what the executive commands by default (`--no-handover-ik` turns it off): the handover trajectory ends on IK of the handover point \
         the same posterior predicts (its wrist at phase 1 plus the type's offset), from eq. (7)'s end posture; its ratio to the prior's error as above, \
         and to the prior's handover point by IK (nothing observed, the same correction). \
         Accuracy, task prior: eq. (4) with the prior `p(n)` the sequence forecast gives the interaction's type, as the executive recognises \
         (`--task-prior-floor`, {}: the forecast mixed with the uniform prior by that weight): each case under the forecasts of every step of its type \
         of the table's users, each user left out of the table, averaged.\n",
        aip_core::phase::DEFAULT_CANDIDATES,
        crate::results::TASK_PRIOR_FLOOR
    );
    let mut head = String::from("| observed | accuracy |");
    let mut sep = String::from("|---|---|");
    for nme in &names {
        let _ = write!(head, " {nme} |");
        sep.push_str("---|");
    }
    head.push_str(" accuracy, task prior |");
    sep.push_str("---|");
    // the mixture of primitives' column only when one was evaluated (`aip eval --components`)
    let components = recognition.iter().any(|f| f.components_error_ratio.is_some());
    let (mix_head, mix_sep) = if components { (" ratio, mixture of primitives |", "---|") } else { ("", "") };
    let _ = writeln!(
        o,
        "{head} error, posterior (cm) | ratio to the prior | ratio, mixture |{mix_head} error, end by IK (cm) | ratio, end by IK | ratio, end by IK, to the prior by IK | phase error | duration error | duration error, most probable | cases |\n{sep}---|---|---|{mix_sep}---|---|---|---|---|---|---|"
    );
    for f in recognition {
        let mut row = format!("| {:.0} % | {:.2} |", f.fraction * 100.0, f.accuracy_phase);
        for nme in &names {
            let _ = write!(row, " {:.2} |", f.accuracy_phase_by_interaction.get(nme).copied().unwrap_or(f64::NAN));
        }
        let _ = write!(row, " {} |", f.accuracy_task_prior.map(|a| format!("{a:.3}")).unwrap_or_else(|| "-".into()));
        let _ = writeln!(
            o,
            "{row} {:.1} | {:.2} | {:.2} |{} {:.1} | {:.2} | {:.2} | {:.3} | {:.1} % | {:.1} % | {} |",
            f.phase_error_m * 100.0,
            f.phase_error_ratio,
            f.mixture_error_ratio,
            if components { format!(" {:.3} |", f.components_error_ratio.unwrap_or(f64::NAN)) } else { String::new() },
            f.ik_error_m * 100.0,
            f.ik_error_ratio,
            f.ik_error_ratio_ik_prior,
            f.phase_abs_error,
            f.duration_rel_error * 100.0,
            f.peak_duration_rel_error * 100.0,
            f.n
        );
    }
    let d = decision;
    let _ = writeln!(
        o,
        "\nA confident decision (posterior of the true interaction > {}) comes after a median {} of the movement ({} s); {} of {} held-out demonstrations never got one, \
         and in {} observations a wrong interaction had a posterior above it.\n",
        confident,
        d.median_fraction.map(|v| format!("{:.0} %", v * 100.0)).unwrap_or_else(|| "-".into()),
        secs(d.median_s),
        d.never,
        d.n,
        d.wrong_confident
    );
    let _ = writeln!(
        o,
        "How far these ratios are from what the demonstrations allow: `python3 scripts/reach_floor.py DEMOS` predicts the hand's end point and recognises the \
         interaction as well as anything can, knowing the generator's own reach model (the early floors), `python3 scripts/linear_floor.py DEMOS` maps the hand's end point to the robot's posture as well as \
         any affine map can (the late floor); docs/executive.md quotes both and how the ratios fall with more demonstrations \
         (`aip eval --recognition-only --demos DIR`).\n"
    );
}

/// One line with the headline numbers.
pub fn headline(r: &Results) -> String {
    let nn = &r.table1_nearest_neighbour;
    let red = |t: &Table1, ty: &str| pct(t.per_type.get(ty).and_then(|s| s.reduction));
    format!(
        "Table 1 (nearest neighbour, leave-one-user-out): plate {}, screw {}, saved {} s per toolbox; oracle: plate {}, screw {}, saved {} s; paper: {}, {}, ~{:.0} s. \
         The forecast, leave-one-user-out: saved {} s per toolbox, {:.2} wrong-type pre-grasps per assembly; with the expected-wait pre-trigger: saved {} s, {:.2} wrong-type pre-grasps, {:.2} hedges. \
         Recognition at 30 % observed: {:.2}; recognition + conditioning {:.0} µs.",
        red(nn, "plate"),
        red(nn, "screw"),
        nn.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
        red(&r.table1_oracle, "plate"),
        red(&r.table1_oracle, "screw"),
        r.table1_oracle.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
        paper_pct("plate"),
        paper_pct("screw"),
        PAPER_SAVED_S,
        r.table1_forecast.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
        r.table1_forecast.mismatches_per_assembly,
        r.table1_expected.saved_per_toolbox_s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into()),
        r.table1_expected.mismatches_per_assembly,
        r.table1_expected.hedges_per_assembly,
        r.recognition.iter().find(|f| (f.fraction - 0.3).abs() < 1e-9).map(|f| f.accuracy).unwrap_or(f64::NAN),
        r.speed.median_us
    )
}

/// Relative path from the folder of `from` to `to` (for links in the report).
pub fn relative(from_file: &Path, to: &Path) -> String {
    let base = from_file.parent().unwrap_or(Path::new(""));
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (b, t) = (abs(base), abs(to));
    let bc: Vec<_> = b.components().collect();
    let tc: Vec<_> = t.components().collect();
    let common = bc.iter().zip(&tc).take_while(|(x, y)| x == y).count();
    let mut parts: Vec<String> = vec!["..".to_string(); bc.len() - common];
    parts.extend(tc[common..].iter().map(|c| c.as_os_str().to_string_lossy().into_owned()));
    parts.join("/")
}
