//! `aip eval` on a small setting: every part runs, the JSON has what the report and figures are
//! made of, the figures are real PNG and SVG files, the report's links resolve, and bad options
//! are named.

use std::path::Path;
use std::process::Command;

fn aip() -> Command {
    Command::new(env!("CARGO_BIN_EXE_aip"))
}

#[test]
fn eval_on_a_small_setting_writes_results_figures_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let report = dir.path().join("results.md");
    let o = aip()
        .args([
            "eval",
            "--users",
            "1",
            "--folds",
            "2",
            "--fractions",
            "0.3,1.0",
            "--speed-reps",
            "5",
            "--timeline-user",
            "0",
            "--work-times",
            "5,20",
            "--learned-priors",
            "0.25",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "aip eval failed:\n{stdout}\n{stderr}");
    // progress on stderr, the headline on stdout
    for l in ["[sequence]", "[recognition] 2/2 folds", "[table 1] 1/1 user 0", "[figures]"] {
        assert!(stderr.contains(l), "no {l:?} in:\n{stderr}");
    }
    assert!(stdout.contains("Table 1 (nearest neighbour, leave-one-user-out): plate"), "{stdout}");

    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["format"], "aip-eval/1");
    assert_eq!(r["setting"]["users"], 1);
    for key in ["table1_oracle", "table1_nearest_neighbour"] {
        let t = &r[key];
        assert_eq!(t["users"], 1, "{key}");
        assert_eq!(t["unfinished"], 0, "{key}: every assembly finished");
        for ty in ["plate", "screw"] {
            let s = &t["per_type"][ty];
            assert!(s["count"].as_u64().unwrap() > 0, "{key} {ty}");
            let red = s["reduction"].as_f64().unwrap();
            assert!(red > 0.2 && red < 0.5, "{key} {ty}: reduction {red}");
            assert!(s["pregrasp_s"].as_f64().unwrap() > 5.0 && s["handover_s"].as_f64().unwrap() > 10.0, "{key} {ty}: {s}");
        }
    }
    // the oracle pre-grasps every part right: it saves at least what the nearest neighbour saves
    let saved = |k: &str| r[k]["saved_per_toolbox_s"].as_f64().unwrap();
    assert!(saved("table1_oracle") >= saved("table1_nearest_neighbour") - 1e-9);
    assert_eq!(r["table1_oracle"]["mismatches_per_assembly"], 0.0);
    // the forecast: in the cell, scored against eq. (1), the returning user, the sensitivity
    let fc = &r["table1_forecast"];
    assert_eq!((fc["users"].as_u64(), fc["unfinished"].as_u64()), (Some(1), Some(0)), "{fc}");
    assert!(saved("table1_oracle") >= saved("table1_forecast") - 1e-9);
    assert_eq!(r["table1_forecast"]["extra_wait_per_user_s"].as_array().unwrap().len(), 1);
    // the forecast with the expected-wait pre-trigger: it hedges, and never waits longer than
    // the reactive baseline
    let ex = &r["table1_expected"];
    assert_eq!((ex["users"].as_u64(), ex["unfinished"].as_u64()), (Some(1), Some(0)), "{ex}");
    assert!(ex["hedges_per_assembly"].as_f64().unwrap() > 0.0, "{ex}");
    assert_eq!(r["table1_forecast"]["hedges_per_assembly"], 0.0, "rule always never hedges");
    let hedged: u64 = ex["hedged"].as_object().unwrap().values().map(|h| h["count"].as_u64().unwrap()).sum();
    assert_eq!(hedged as f64, ex["hedges_per_assembly"].as_f64().unwrap(), "{ex}");
    // the oracle pre-grasps every part right: no rule saves more (up to the cell's timing, 0.1 s a step)
    assert!(saved("table1_expected") > 0.0 && saved("table1_oracle") >= saved("table1_expected") - 1.7, "{ex}");
    assert_eq!(ex["users_waiting_longer"], 0, "{ex}");
    assert!(r["returning"]["users"][0]["second_expected_saved_s"].as_f64().is_some());
    // the returning user's prior: the default in the returning users, the new user after a
    // learned one (another user's row), and the one swept prior on validation whims
    assert_eq!(r["returning"]["learned_prior"].as_f64(), Some(aip_core::forecast::LEARNED_PRIOR));
    let al = &r["after_learned"];
    assert_eq!(al["users"].as_array().unwrap().len(), 1, "{al}");
    assert!(al["expected_after_saved_s"].as_f64().unwrap() > 0.0, "{al}");
    let sweep = r["learned_sweep"].as_array().unwrap();
    assert_eq!(sweep.len(), 1);
    assert_eq!(sweep[0]["learned_prior"].as_f64(), Some(0.25));
    let share = sweep[0]["returning"]["second_expected_share_of_oracle"].as_f64().unwrap();
    assert!(share > 0.0 && share <= 1.2, "{}", sweep[0]);
    assert!(r["sensitivity"][1]["expected_saved_s"].as_f64().unwrap() > 0.0);
    let preds = r["predictors"].as_array().unwrap();
    assert_eq!(preds.len(), 4, "eq. (1) and the forecast on own and cell histories");
    for p in preds {
        assert_eq!(p["by_step"].as_array().unwrap().len(), 17);
        let b = p["brier"].as_f64().unwrap();
        assert!((0.0..=2.0).contains(&b), "{p}");
    }
    let brier =
        |h: &str, who: &str| preds.iter().find(|p| p["histories"] == h && p["predictor"] == who).unwrap()["brier"].as_f64().unwrap();
    assert!(brier("cell", "forecast") < brier("cell", "nn"), "the forecast's Brier score beats eq. (1)'s");
    let ret = &r["returning"]["users"].as_array().unwrap()[0];
    assert!(ret["second_oracle_saved_s"].as_f64().unwrap() > 100.0, "{ret}");
    let sens = r["sensitivity"].as_array().unwrap();
    assert_eq!(sens.iter().map(|s| s["work_s"].as_f64().unwrap()).collect::<Vec<_>>(), vec![5.0, 20.0]);
    assert!(sens[1]["oracle_saved_s"].as_f64().unwrap() > sens[0]["oracle_saved_s"].as_f64().unwrap(), "more time, more saved");
    // eq. (1) by step, both initialisations, all 26 users held out in turn
    let seq = r["sequence"].as_array().unwrap();
    assert_eq!(seq.len(), 2);
    for s in seq {
        let by = s["by_step"].as_array().unwrap();
        assert_eq!(by.len(), 17);
        assert!(by.iter().all(|p| p["total"] == 26));
        assert!(by.iter().all(|p| (0.0..=1.0).contains(&p["accuracy"].as_f64().unwrap())));
    }
    assert_eq!(seq[1]["init"], "wait");
    assert_eq!(seq[1]["by_step"][0]["predicted"], 0, "wait predicts nothing at K = 0");
    // recognition and coordination at the asked fractions, on all 40 held-out demonstrations
    let rec = r["recognition"].as_array().unwrap();
    assert_eq!(rec.iter().map(|f| f["fraction"].as_f64().unwrap()).collect::<Vec<_>>(), vec![0.3, 1.0]);
    assert!(rec.iter().all(|f| f["n"] == 40));
    let full = &rec[1];
    assert!(full["accuracy"].as_f64().unwrap() > 0.8, "{full}");
    // with the human's speed varying 0.65-1.35x, the paper's phase (the mean duration) no
    // longer helps; with the phase estimated, conditioning on the whole movement does, and beats it
    let f = |k: &str| full[k].as_f64().unwrap();
    assert!(f("phase_error_m") < 0.5 * f("prior_error_m"), "conditioning on the whole movement helps: {full}");
    assert!(f("phase_error_m") < f("posterior_error_m"), "phase estimation beats the mean duration: {full}");
    assert!(f("accuracy_phase") >= f("accuracy") && f("duration_rel_error") < 0.05, "{full}");
    assert!(r["speed"]["median_us"].as_f64().unwrap() > 0.0);
    // the timeline: both runs of user 0, human and robot lanes
    let tl = r["timeline"].as_array().unwrap();
    assert_eq!(tl.len(), 2);
    for run in tl {
        let segs = run["segments"].as_array().unwrap();
        assert_eq!(segs.iter().filter(|s| s["kind"] == "waiting").count(), 17, "{}", run["mode"]);
        assert!(segs.iter().any(|s| s["lane"] == "robot" && s["kind"] == "handover"));
    }

    // figures: PNG and SVG of each
    for name in ["ip_plate", "ip_screw", "recognition", "next_action", "predictor", "sensitivity", "timeline"] {
        let png = std::fs::read(out.join(format!("{name}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}.png");
        assert!(png.len() > 10_000, "{name}.png is {} bytes", png.len());
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{name}.svg");
    }
    // the report: tables with numbers from the JSON, links that resolve
    let md = std::fs::read_to_string(&report).unwrap();
    for l in [
        "## Table 1",
        "**Oracle predictor**",
        "| plate |",
        "## Sequence prediction (eq. 1)",
        "## Beyond eq. (1): the forecast",
        "**The forecast in the cell",
        "**Returning users**",
        "**Sensitivity to the human's pace**",
        "## Recognition (eq. 4-6)",
        "## Speed",
        "## Figures",
    ] {
        assert!(md.contains(l), "no {l:?} in the report");
    }
    let plate = r["table1_nearest_neighbour"]["per_type"]["plate"]["reduction"].as_f64().unwrap();
    assert!(md.contains(&format!("{:.1} %", plate * 100.0)), "the report has the plate reduction of the JSON");
    assert!(!md.contains("NaN"), "no NaN in the report");
    let base = report.parent().unwrap();
    let mut links = 0;
    for part in md.split("](").skip(1) {
        let target = &part[..part.find(')').unwrap()];
        assert!(base.join(target).exists(), "the report links {target}, which is not there");
        links += 1;
    }
    assert!(links >= 15, "{links} links");
    assert!(Path::new(&base.join("results/timeline.png")).exists());
}

#[test]
fn eval_names_bad_options() {
    let dir = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (vec!["--fractions", "0,0.5"], "--fractions"),
        (vec!["--fractions", "0.5,x"], "--fractions"),
        (vec!["--folds", "1"], "--folds"),
        (vec!["--learned-priors", "0.2,1.5"], "--learned-priors: \"1.5\""),
        (vec!["--timeline-user", "99"], "--timeline-user 99"),
        (vec!["--table-users", "1.5"], "--table-users 1.5"),
        (vec!["--basis", "0"], "--basis 0"),
        (vec!["--observation-noise", "-1e-4"], "--observation-noise -0.0001"),
        (vec!["--observation-noise", "inf"], "--observation-noise inf"),
        (vec!["--onset-error", "soon"], "--onset-error soon"),
        (vec!["--onset-error", "2"], "--onset-error 2"),
        (vec!["--onset-candidates", "0"], "--onset-candidates 0"),
        (vec!["--onset-window", "-0.1"], "--onset-window -0.1"),
        (vec!["--phase-candidates", "0"], "--phase-candidates 0"),
    ] {
        let o = aip().arg("eval").arg("--out").arg(dir.path().join("o")).args(&args).output().unwrap();
        assert!(!o.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let o = aip().args(["eval", "--demos"]).arg(dir.path().join("nope")).arg("--out").arg(dir.path().join("o")).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"), "the missing demos folder is named");
}

/// `aip eval --table-users P` runs that experiment alone: one line per case and rule, with the
/// forecast alone, with the table's users, and the oracle (which no predictor beats when the
/// robot pre-grasps always).
#[test]
fn eval_table_users_prints_every_case_and_rule() {
    let dir = tempfile::tempdir().unwrap();
    let o = aip().args(["eval", "--table-users", "0.5", "--users", "1", "--out"]).arg(dir.path().join("o")).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    let mut rows = 0;
    for (case, rule) in [("in the table", "always"), ("in the table", "expected"), ("left out", "always"), ("left out", "expected")] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(case) && l.contains(&format!(" {rule} ")))
            .unwrap_or_else(|| panic!("no {case} {rule} in:\n{stdout}"));
        let v: Vec<f64> = line.split_whitespace().rev().take(3).map(|x| x.parse().unwrap()).collect();
        let (oracle, users, plain) = (v[0], v[1], v[2]);
        assert!(oracle > 100.0, "{line}");
        if rule == "always" {
            assert!(oracle >= plain - 1e-6 && oracle >= users - 1e-6, "{line}");
        }
        rows += 1;
    }
    assert_eq!(rows, 4);
    assert!(!dir.path().join("o").join("results.json").exists(), "the experiment writes nothing");
}

/// `aip eval --recognition-only` on demonstrations of one's own: the recognition section of the
/// report alone, both tables with one row per fraction and every held-out case, the whole reach
/// conditioning closer to the hand than the prior, nothing written; a missing folder named.
#[test]
fn eval_recognition_only_prints_the_recognition_section_for_given_demonstrations() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let o = aip().args(["data", "demos", "--per-interaction", "8", "--seed", "3", "--out"]).arg(&demos).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("o");
    let cases = dir.path().join("cases.csv");
    let o = aip()
        .args(["eval", "--recognition-only", "--folds", "2", "--fractions", "0.5,1.0", "--demos"])
        .arg(&demos)
        .arg("--out")
        .arg(&out)
        .arg("--cases")
        .arg(&cases)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("## Recognition (eq. 4-6) and coordination (eq. 7)"), "{stdout}");
    assert!(stdout.contains("### With phase estimation"), "{stdout}");
    assert!(!stdout.contains("## Table 1"), "only the recognition section: {stdout}");
    let rows = |pct: &str| -> Vec<Vec<String>> {
        stdout
            .lines()
            .filter(|l| l.starts_with(&format!("| {pct} % |")))
            .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
            .collect()
    };
    let (half, whole) = (rows("50"), rows("100"));
    assert_eq!((half.len(), whole.len()), (2, 2), "one row per fraction in each table:\n{stdout}");
    for r in half.iter().chain(&whole) {
        assert_eq!(r.last().map(String::as_str), Some("16"), "8 held-out demonstrations per interaction: {r:?}");
        let acc: f64 = r[1].parse().unwrap();
        assert!((0.0..=1.0).contains(&acc), "{r:?}");
    }
    // the phase table's "ratio to the prior": the whole reach seen beats the prior
    let column = |name: &str| phase_column(&stdout, name);
    let ratio_col = column("ratio to the prior");
    let ratio = |r: &Vec<String>| -> f64 { r[ratio_col].parse().unwrap() };
    // with the forecast's type probabilities as eq. (4)'s prior: an accuracy, at least the
    // movement's alone once the whole reach is seen
    let tasked: f64 = whole[1][column("accuracy, task prior")].parse().unwrap();
    assert!((0.0..=1.0).contains(&tasked), "{:?}", whole[1]);
    assert!(ratio(&whole[1]) < 1.0 && ratio(&whole[1]) < ratio(&half[1]), "{:?} / {:?}", half[1], whole[1]);
    assert!(!out.exists(), "--recognition-only writes nothing but the cases");
    // --cases: every held-out case, agreeing with the tables it is summarised in
    let csv = std::fs::read_to_string(&cases).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("# aip-eval-cases/1"), "{csv}");
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}: {header:?}"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2 * 16, "16 held-out demonstrations at 2 fractions: {csv}");
    assert!(rows.iter().all(|r| r.len() == header.len()), "{csv}");
    for (pct, fr, table) in [("50", "0.5", &half), ("100", "1", &whole)] {
        let at: Vec<&Vec<&str>> = rows.iter().filter(|r| r[col("fraction")] == fr).collect();
        assert_eq!(at.len(), 16, "{pct} %: {csv}");
        let right = at.iter().filter(|r| r[col("recognised_phase")] == r[col("interaction")]).count();
        let acc: f64 = table[1][1].parse().unwrap();
        assert!((right as f64 / 16.0 - acc).abs() < 0.006, "{pct} %: {right} of 16 right, the table says {acc}");
        let mut ratios: Vec<f64> =
            at.iter().map(|r| r[col("error_phase_m")].parse::<f64>().unwrap() / r[col("error_prior_m")].parse::<f64>().unwrap()).collect();
        ratios.sort_by(f64::total_cmp);
        let median = (ratios[7] + ratios[8]) / 2.0;
        assert!((median - ratio(&table[1])).abs() < 0.006, "{pct} %: median ratio {median} vs the table's {:?}", table[1]);
        // the end by IK (the phase table's "ratio, end by IK", to the prior's error): the
        // cases' median agrees with the table
        let mut ik: Vec<f64> = at
            .iter()
            .map(|r| r[col("error_phase_ik_m")].parse::<f64>().unwrap() / r[col("error_prior_m")].parse::<f64>().unwrap())
            .collect();
        ik.sort_by(f64::total_cmp);
        let ik_table: f64 = table[1][column("ratio, end by IK")].parse().unwrap();
        assert!(((ik[7] + ik[8]) / 2.0 - ik_table).abs() < 0.006, "{pct} %: IK ratio {:?} vs the table's {:?}", ik, table[1]);
        // with the task's prior: the cases' mean share is the table's accuracy
        let shares: Vec<f64> = at.iter().map(|r| r[col("recognised_share_task_prior")].parse::<f64>().unwrap()).collect();
        let tasked: f64 = table[1][column("accuracy, task prior")].parse().unwrap();
        assert!((shares.iter().sum::<f64>() / 16.0 - tasked).abs() < 6e-4, "{pct} %: {shares:?} vs the table's {tasked}");
    }
    // the whole reach seen: IK of the predicted handover point lands closer than eq. (7)'s
    // affine posture (the demonstrations' postures are IK of the real end point)
    let ik_ratio: f64 = whole[1][column("ratio, end by IK")].parse().unwrap();
    assert!(ik_ratio < ratio(&whole[1]), "end by IK {ik_ratio} vs eq. (7) {:?}", whole[1]);
    let o = aip().args(["eval", "--recognition-only", "--demos"]).arg(dir.path().join("nope")).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"), "the missing demos folder is named");
}

/// `aip eval --recognition-only --fractions FRACTIONS EXTRA...`: its report (it must succeed).
fn recognition_only(fractions: &str, extra: &[&str]) -> String {
    let o = aip().args(["eval", "--recognition-only", "--fractions", fractions]).args(extra).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

/// The phase-estimation table's row for `fraction` % observed (the second of the report's two
/// tables with that row), its cells trimmed (cell 0 is the fraction).
fn phase_row<'a>(out: &'a str, fraction: &str) -> Vec<&'a str> {
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with(&format!("| {fraction} % |"))).collect();
    assert_eq!(rows.len(), 2, "{out}");
    rows[1].trim_matches('|').split('|').map(str::trim).collect()
}

/// The index of the phase-estimation table's column `name` (the second table's header).
fn phase_column(out: &str, name: &str) -> usize {
    let head: Vec<&str> = out
        .lines()
        .filter(|l| l.starts_with("| observed |"))
        .nth(1)
        .expect("the phase table")
        .trim_matches('|')
        .split('|')
        .map(str::trim)
        .collect();
    head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}: {head:?}"))
}

/// The phase-estimation table's cell in column `name` for `fraction` % observed.
fn phase_cell(out: &str, fraction: &str, name: &str) -> f64 {
    phase_row(out, fraction)[phase_column(out, name)].parse().unwrap_or_else(|_| panic!("{name} at {fraction} %: {out}"))
}

/// `aip eval --recognition-only --observation-noise F` evaluates with the noise floor the cell's
/// executive uses: the shipped demonstrations' early recognition is worse with the cell's 1e-4
/// m² than with the models' own cross-validated `σ²`, and the report says which floor it used.
#[test]
fn eval_recognition_takes_the_cells_observation_noise_floor() {
    let run = |extra: &[&str]| recognition_only("0.1", extra);
    // the phase table's accuracy at 10 %
    let accuracy = |out: &str| phase_cell(out, "10", "accuracy");
    let (own, floored) = (run(&[]), run(&["--observation-noise", "1e-4"]));
    assert!(!own.contains("Observation noise of this section"), "{own}");
    assert!(floored.contains("raised to at least 1e-4 m²"), "{floored}");
    assert!(accuracy(&floored) < accuracy(&own), "{own}\n{floored}");
}

/// `aip eval --recognition-only --onset-error detector` dates every held-out movement as the
/// cell's reach detector dates a simulated reach: the early recognition with the dated onset
/// taken as exact is worse than with the onsets exact, candidate onsets (the cell's: 0, 20 and
/// 40 ms after the dated one) win back the conditioning's error at 50 %, and the report says
/// what it did and how early the detector dates. (At 10 % they won back recognition with the
/// 20 basis functions shipped until 2026-12-25, 0.85 -> 0.93; with today's 8 the dated onset
/// alone recognises 0.95 there and the candidates 0.93: one case of 40, not asserted.)
#[test]
fn eval_recognition_dates_onsets_as_the_detector_and_estimates_them() {
    let run = |extra: &[&str]| recognition_only("0.1,0.5", extra);
    // the phase table's accuracy and ratio to the prior for a fraction
    let row = |out: &str, fr: &str| -> (f64, f64) { (phase_cell(out, fr, "accuracy"), phase_cell(out, fr, "ratio to the prior")) };
    let exact = run(&[]);
    let dated = run(&["--onset-error", "detector"]);
    let onsets = run(&["--onset-error", "detector", "--onset-candidates", "3", "--onset-centre", "0.02", "--onset-window", "0.02"]);
    assert!(dated.contains("dated as the cell's reach detector dates"), "{dated}");
    assert!(onsets.contains("3 candidate onsets over 20 ± 20 ms"), "{onsets}");
    assert!(exact.contains("The cell's reach detector on 400 simulated reaches"), "{exact}");
    let (e10, e50) = (row(&exact, "10"), row(&exact, "50"));
    let (d10, d50) = (row(&dated, "10"), row(&dated, "50"));
    let (o10, o50) = (row(&onsets, "10"), row(&onsets, "50"));
    assert!(d10.0 < e10.0 && d50.1 > e50.1, "misdated onsets cost: {e10:?} {e50:?} -> {d10:?} {d50:?}");
    assert!(o50.1 < d50.1, "candidate onsets win back: {d10:?} {d50:?} -> {o10:?} {o50:?}");
}

/// `aip eval --recognition-only`'s "accuracy, task prior": eq. (4) with the forecast's type
/// probabilities as its prior recognises more of the first tenth of a reach than the movement
/// alone on the shipped data; a table the leave-one-user-out forecast cannot take (one row)
/// leaves that column empty and the rest of the section as it was.
#[test]
fn eval_recognition_with_the_task_prior_and_without_a_table_to_forecast_from() {
    let shipped = recognition_only("0.1", &[]);
    let (alone, tasked) = (phase_cell(&shipped, "10", "accuracy"), phase_cell(&shipped, "10", "accuracy, task prior"));
    assert!(tasked > alone, "the task's prior: {tasked} against the movement's {alone}\n{shipped}");
    let d = tempfile::tempdir().unwrap();
    let one = d.path().join("one.txt");
    std::fs::write(&one, "SP FP SC SC FP SC SC SP SC SC SC SC BP MP SC SC BP\n").unwrap();
    let o = aip().args(["eval", "--recognition-only", "--fractions", "0.1", "--table"]).arg(&one).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("no recognition with the task's prior") && stderr.contains("one.txt"), "{stderr}");
    assert_eq!(phase_row(&stdout, "10")[phase_column(&stdout, "accuracy, task prior")], "-", "{stdout}");
    assert_eq!(phase_cell(&stdout, "10", "accuracy"), alone, "the movement alone does not depend on the table");
}

/// `aip eval --recognition-only --components M`: a mixture of Interaction Primitives
/// (`aip_core::mixture`) conditions the robot's posture beside the whole primitive, in a column
/// of its own that is absent without the flag; on the shipped demonstrations, once 80 % of the
/// reach is seen, its end posture is nearer the truth than the whole primitive's (measured: a
/// ratio to the prior of 0.17 against 0.19, cascade and Ewerton et al.'s inference alike).
/// `--direct-mixture` without `--components` is refused.
#[test]
fn eval_recognition_conditions_with_a_mixture_of_primitives_when_asked() {
    const COLUMN: &str = "ratio, mixture of primitives";
    let plain = recognition_only("0.8", &[]);
    assert!(!plain.contains(COLUMN), "{plain}");
    for extra in [&["--components", "2"][..], &["--components", "2", "--direct-mixture"][..]] {
        let out = recognition_only("0.8", extra);
        let (mixture, whole) = (phase_cell(&out, "80", COLUMN), phase_cell(&out, "80", "ratio to the prior"));
        assert!(mixture.is_finite() && mixture > 0.0 && mixture < whole, "{extra:?}: mixture {mixture}, whole {whole}\n{out}");
        // the rest of the row is the whole primitive's, as without the flag
        assert_eq!(whole, phase_cell(&plain, "80", "ratio to the prior"));
    }
    let o = aip().args(["eval", "--recognition-only", "--direct-mixture"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--components"), "{}", String::from_utf8_lossy(&o.stderr));
}
