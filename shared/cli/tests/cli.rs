//! The CLI commands on the files they document.

#[path = "../../core/tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::{Command, Output};

fn aip(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aip")).args(args).output().expect("run aip")
}

fn ok(args: &[&str]) -> String {
    let o = aip(args);
    assert!(o.status.success(), "aip {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

fn fails(args: &[&str]) -> String {
    let o = aip(args);
    assert!(!o.status.success(), "aip {args:?} should fail");
    String::from_utf8(o.stderr).unwrap()
}

fn write_csv(path: &Path, traj: &aip_core::demos::Trajectory, cols: usize, rows: usize) {
    let mut s = String::from("t");
    for c in &traj.columns[..cols] {
        s.push(',');
        s.push_str(c);
    }
    s.push('\n');
    for i in 0..rows {
        s.push_str(&traj.t[i].to_string());
        for c in 0..cols {
            s.push(',');
            s.push_str(&traj.values[(i, c)].to_string());
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

const PAPER: &str =
    "FP SP SC SC FP SC SC BP MP SC SC BP SP\nFP SP SC SC FP SC SC BP MP SC SC BP SP\nFP SC SC SP SC SC FP BP MP SC SC BP SP\n";

#[test]
fn predict_prints_the_documented_json() {
    let d = tempfile::tempdir().unwrap();
    let t = d.path().join("table.txt");
    std::fs::write(&t, PAPER).unwrap();
    let out = ok(&["predict", "--table", t.to_str().unwrap(), "--history", "FP SP SC", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["next"], "SC");
    assert_eq!(v["row"], 0);
    assert_eq!(v["distance"], 0);
    assert_eq!(v["confidence"], 1.0);
    assert_eq!(v["sequence"].as_array().unwrap().len(), 13);
    // mismatch case of the paper: recomputed on the corrected history
    let v: serde_json::Value =
        serde_json::from_str(&ok(&["predict", "--table", t.to_str().unwrap(), "--history", "FP SC", "--json"])).unwrap();
    assert_eq!((v["next"].as_str(), v["row"].as_u64()), (Some("SC"), Some(2)));
    // both initialisations for K = 0
    let v: serde_json::Value = serde_json::from_str(&ok(&["predict", "--table", t.to_str().unwrap(), "--init", "wait", "--json"])).unwrap();
    assert!(v["next"].is_null() && v["row"].is_null());
    let v: serde_json::Value =
        serde_json::from_str(&ok(&["predict", "--table", t.to_str().unwrap(), "--init", "most-frequent", "--json"])).unwrap();
    assert_eq!(v["next"], "FP");
    // text output
    assert!(ok(&["predict", "--table", t.to_str().unwrap(), "--history", "FP"]).contains("next: SP"));
    // errors name the file and line
    let bad = d.path().join("bad.txt");
    std::fs::write(&bad, "FP SP\nFP\n").unwrap();
    let e = fails(&["predict", "--table", bad.to_str().unwrap(), "--history", "FP"]);
    assert!(e.contains("bad.txt:2: row has 1 labels, expected 2"), "{e}");
    std::fs::write(&bad, "FP FP\nFP SP\n").unwrap();
    let e = fails(&["predict", "--table", bad.to_str().unwrap(), "--alphabet", "FP", "--history", "FP"]);
    assert!(e.contains("bad.txt:2: label \"SP\" is not in the alphabet [FP]"), "{e}");
    let e = fails(&["predict", "--table", t.to_str().unwrap(), "--history", "FP XX"]);
    assert!(e.contains("--history: history step 2 is \"XX\""), "{e}");
    let e = fails(&["predict", "--table", t.to_str().unwrap(), "--init", "sometimes"]);
    assert!(e.contains("wait or most-frequent"), "{e}");
    // the forecast: the documented fields, and the distribution, which never names a part
    // that cannot come next (after FP SP: no divider, the screws possible)
    let v: serde_json::Value =
        serde_json::from_str(&ok(&["predict", "--table", t.to_str().unwrap(), "--history", "FP SP", "--predictor", "forecast", "--json"]))
            .unwrap();
    assert_eq!(v["next"], "SC", "{v}");
    let types = v["distribution"]["types"].as_array().unwrap();
    let total: f64 = types.iter().map(|t| t["p"].as_f64().unwrap()).sum();
    assert!((total - 1.0).abs() < 1e-9, "{v}");
    let mp = v["distribution"]["labels"].as_array().unwrap().iter().find(|l| l["name"] == "MP").unwrap()["p"].as_f64().unwrap();
    assert_eq!(mp, 0.0, "the divider cannot come before its bottom plate");
    assert!(ok(&["predict", "--table", t.to_str().unwrap(), "--history", "FP SP", "--predictor", "forecast"]).contains("types: plate"));
    let e = fails(&["predict", "--table", t.to_str().unwrap(), "--predictor", "oracle"]);
    assert!(e.contains("nn (eq. 1) or forecast"), "{e}");
}

#[test]
fn train_recognize_condition_round_trip() {
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    for (kind, name) in ["plate", "screw"].iter().enumerate() {
        std::fs::create_dir_all(demos.join(name)).unwrap();
        for s in 0..15u64 {
            let tr = common::demo(kind, s, 50.0, 0.002);
            write_csv(&demos.join(name).join(format!("{s:02}.csv")), &tr, 10, tr.t.len());
        }
    }
    let model = d.path().join("model.json");
    let o =
        aip(&["train", "--demos", demos.to_str().unwrap(), "--human-dofs", "hx,hy,hz", "--out", model.to_str().unwrap(), "--basis", "12"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(log.contains("[1/2] plate: 15 demonstrations") && log.contains("[2/2] screw"), "{log}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(m["format"], "aip-ipromp");
    assert_eq!(m["interactions"][0]["robot_dofs"].as_array().unwrap().len(), 7);
    assert_eq!(m["interactions"][0]["mean"].as_array().unwrap().len(), 120);

    // a held-out screw reach, 40 % observed
    let tr = common::demo(1, 99, 50.0, 0.002);
    let n = tr.t.len() * 2 / 5;
    let obs = d.path().join("obs.csv");
    write_csv(&obs, &tr, 3, n);
    let v: serde_json::Value =
        serde_json::from_str(&ok(&["recognize", "--model", model.to_str().unwrap(), "--observation", obs.to_str().unwrap(), "--json"]))
            .unwrap();
    let ps = v["posterior"]["screw"].as_f64().unwrap();
    let pp = v["posterior"]["plate"].as_f64().unwrap();
    assert!(ps > 0.9 && (ps + pp - 1.0).abs() < 1e-9, "{v}");
    assert!(v["log_likelihood"]["screw"].as_f64().unwrap() > v["log_likelihood"]["plate"].as_f64().unwrap());
    assert!(ok(&["recognize", "--model", model.to_str().unwrap(), "--observation", obs.to_str().unwrap()]).contains("recognized: screw"));
    // without --duration the duration is estimated and reported per interaction
    let e = &v["duration"]["screw"];
    assert_eq!(e["estimated"], true);
    let est = e["mean_s"].as_f64().unwrap();
    assert!((est - tr.duration()).abs() < 0.15 * tr.duration(), "estimated {est} s for {} s", tr.duration());
    assert!(e["std_s"].as_f64().unwrap() >= 0.0 && (e["phase"].as_f64().unwrap() - 0.4).abs() < 0.1, "{e}");
    let given: serde_json::Value = serde_json::from_str(&ok(&[
        "recognize",
        "--model",
        model.to_str().unwrap(),
        "--observation",
        obs.to_str().unwrap(),
        "--duration",
        "1.1",
        "--json",
    ]))
    .unwrap();
    assert_eq!(given["duration"]["screw"]["mean_s"], 1.1);
    assert_eq!(given["duration"]["screw"]["estimated"], false);
    // absurd priors and observations are errors, not NaN posteriors
    for prior in ["plate=inf,screw=1", "plate=-1,screw=1", "plate=1e308,screw=1e308"] {
        let e = fails(&["recognize", "--model", model.to_str().unwrap(), "--observation", obs.to_str().unwrap(), "--prior", prior]);
        assert!(e.contains("--prior") || e.contains("prior"), "{prior}: {e}");
    }
    let huge = d.path().join("huge.csv");
    std::fs::write(&huge, "t,hx,hy,hz\n0,1e160,0,0\n0.1,1e160,0,0\n").unwrap();
    let e = fails(&["recognize", "--model", model.to_str().unwrap(), "--observation", huge.to_str().unwrap()]);
    assert!(e.contains("out of any"), "{e}");
    let e = fails(&[
        "condition",
        "--model",
        model.to_str().unwrap(),
        "--interaction",
        "screw",
        "--observation",
        huge.to_str().unwrap(),
        "--out",
        d.path().join("h.csv").to_str().unwrap(),
    ]);
    assert!(e.contains("huge.csv") && (e.contains("far outside") || e.contains("not positive definite")), "{e}");
    assert!(!d.path().join("h.csv").exists());
    let e =
        fails(&["train", "--demos", demos.to_str().unwrap(), "--human-dofs", "hx,hx", "--out", d.path().join("m3.json").to_str().unwrap()]);
    assert!(e.contains("appears twice"), "{e}");
    let e = fails(&[
        "train",
        "--demos",
        demos.to_str().unwrap(),
        "--human-dofs",
        "hx,hy,hz",
        "--basis",
        "100000",
        "--out",
        d.path().join("m3.json").to_str().unwrap(),
    ]);
    assert!(e.contains("100000 basis functions"), "{e}");

    let out = d.path().join("robot.csv");
    let dur = tr.duration().to_string();
    ok(&[
        "condition",
        "--model",
        model.to_str().unwrap(),
        "--interaction",
        "screw",
        "--observation",
        obs.to_str().unwrap(),
        "--duration",
        &dur,
        "--samples",
        "25",
        "--out",
        out.to_str().unwrap(),
    ]);
    let robot = aip_core::demos::Trajectory::read_csv(&out).unwrap();
    assert_eq!(robot.columns, common::names(&common::ROBOT));
    assert_eq!(robot.t.len(), 25);
    assert!((robot.t[24] - tr.duration()).abs() < 1e-9);
    // the conditioned end pose is near the demonstration's own end pose
    let truth = common::final_robot(&tr);
    let err: f64 = (0..7).map(|j| (robot.values[(24, j)] - truth[j]).abs()).fold(0.0, f64::max);
    assert!(err < 0.05, "end-pose error {err} rad");

    ok(&[
        "condition",
        "--model",
        model.to_str().unwrap(),
        "--interaction",
        "screw",
        "--observation",
        obs.to_str().unwrap(),
        "--std",
        "--out",
        out.to_str().unwrap(),
    ]);
    let robot = aip_core::demos::Trajectory::read_csv(&out).unwrap();
    assert_eq!(robot.columns.len(), 14);
    assert_eq!(robot.columns[7], "q1_std");
    // no --duration: written over the estimated duration
    let end = *robot.t.last().unwrap();
    assert!((end - tr.duration()).abs() < 0.15 * tr.duration(), "written over {end} s for a {} s movement", tr.duration());

    // errors
    let e = fails(&[
        "condition",
        "--model",
        model.to_str().unwrap(),
        "--interaction",
        "bolt",
        "--observation",
        obs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--interaction \"bolt\": the model has plate, screw"), "{e}");
    let bad = d.path().join("bad_obs.csv");
    std::fs::write(&bad, "t,hx,hy\n0,0,0\n").unwrap();
    let e = fails(&["recognize", "--model", model.to_str().unwrap(), "--observation", bad.to_str().unwrap()]);
    assert!(e.contains("bad_obs.csv:1: missing column \"hz\""), "{e}");
    std::fs::write(&bad, "t,hx,hy,hz\n0,0,0,0\n0.1,0,NaN,0\n").unwrap();
    let e = fails(&["recognize", "--model", model.to_str().unwrap(), "--observation", bad.to_str().unwrap()]);
    assert!(e.contains("bad_obs.csv:3: column \"hy\": NaN is not a finite number"), "{e}");
    std::fs::write(d.path().join("demos/screw/zz.csv"), "t,hx,hy,hz,q1,q2,q3,q4,q5,q6,q7\n0,0,0,0,0,0,0,0,0,0,0\n0,0,0,0,0,0,0,0,0,0,0\n")
        .unwrap();
    let e = fails(&[
        "train",
        "--demos",
        demos.to_str().unwrap(),
        "--human-dofs",
        "hx,hy,hz",
        "--out",
        d.path().join("m2.json").to_str().unwrap(),
    ]);
    assert!(e.contains("zz.csv:3: t = 0 does not increase"), "{e}");
    assert!(!d.path().join("m2.json").exists());
    let e = fails(&["recognize", "--model", obs.to_str().unwrap(), "--observation", obs.to_str().unwrap()]);
    assert!(e.contains("obs.csv: (file): not valid JSON"), "{e}");
}

#[test]
fn sim_compares_reactive_and_anticipative_on_the_embedded_data() {
    let d = tempfile::tempdir().unwrap();
    let summary = d.path().join("sim.json");
    let out = ok(&["sim", "--user", "19", "--fidelity", "kinematic", "--summary", summary.to_str().unwrap()]);
    // one progress line per handover and mode, as aip cell prints them
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with('[') && l.contains("/17]")).collect();
    assert_eq!(rows.len(), 34, "17 handovers per mode:\n{out}");
    assert!(out.contains("reactive baseline") && out.contains("wait anticipative (s)"), "{out}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!((s["mode"].as_str(), s["delivered"].as_u64()), (Some("anticipative"), Some(17)), "{s}");
    assert_eq!(s["baseline_handovers"].as_array().map(|v| v.len()), Some(17));
    // the paper's Table 1: 37 % (plate) and 35 % (screw), within 2 points
    let reduction = |ty: &str| s["per_type"][ty]["reduction"].as_f64().unwrap() * 100.0;
    assert!((reduction("plate") - 37.0).abs() <= 2.0, "{out}");
    assert!((reduction("screw") - 35.0).abs() <= 2.0, "{out}");
    let plate = out.lines().find(|l| l.starts_with("plate ")).expect("a plate row in the table");
    assert!(plate.contains("37 %"), "the paper's figure beside ours: {plate}");
    // eq. (7)'s own end posture (--no-handover-ik): every part delivered, none sooner than with
    // the end on IK, the screws as fast; where eq. (7)'s end is a few cm off the hand a plate
    // takes the human longer (here two plates, 2.3-2.5 s: 18.1 s against 17.4 s per plate; on
    // primitives of other seeds' demonstrations some plates much longer, docs/executive.md),
    // which is why the IK end is the default
    let eq7 = d.path().join("eq7.json");
    ok(&["sim", "--user", "19", "--fidelity", "kinematic", "--no-handover-ik", "--summary", eq7.to_str().unwrap()]);
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&eq7).unwrap()).unwrap();
    assert_eq!(t["delivered"].as_u64(), Some(17), "{t}");
    for ty in ["plate", "screw"] {
        let (a, b) = (s["per_type"][ty]["wait_s"].as_f64().unwrap(), t["per_type"][ty]["wait_s"].as_f64().unwrap());
        assert!(b >= a - 0.1, "{ty}: {a} s with IK, {b} s without: the IK end is never slower");
        if ty == "screw" {
            assert!((a - b).abs() < 0.1, "{ty}: {a} s with IK, {b} s without");
        }
    }
    // the paper's uniform recognition prior (--task-prior-floor 1): every part delivered, the
    // waits within a tenth of a second (recognition decides after a quarter of the reach,
    // where the movement alone is sure)
    let uniform = d.path().join("uniform.json");
    ok(&["sim", "--user", "19", "--fidelity", "kinematic", "--task-prior-floor", "1", "--summary", uniform.to_str().unwrap()]);
    let u: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&uniform).unwrap()).unwrap();
    assert_eq!(u["delivered"].as_u64(), Some(17), "{u}");
    for ty in ["plate", "screw"] {
        let (a, b) = (s["per_type"][ty]["wait_s"].as_f64().unwrap(), u["per_type"][ty]["wait_s"].as_f64().unwrap());
        assert!((a - b).abs() < 0.1, "{ty}: {a} s with the task prior, {b} s with the uniform one");
    }
    for cmd in ["sim", "cell"] {
        let e = fails(&[cmd, "--user", "19", "--task-prior-floor", "1.5"]);
        assert!(e.contains("--task-prior-floor") && e.contains("not a weight in [0, 1]"), "aip {cmd}: {e}");
    }
    let e = fails(&["sim", "--sequence", "SC FP"]);
    assert!(e.contains("scenario: step 1"), "{e}");
    let e = fails(&["sim", "--user", "99"]);
    assert!(e.contains("--user 99"), "{e}");
    let e = fails(&["sim", "--mode", "sometimes"]);
    assert!(e.contains("anticipative or reactive"), "{e}");
}

/// `--work-time` sets how long the simulated human works between a part in hand and the next
/// reach (the hand goes back in 1 s first); `--work-time` and `--patience` values that cannot run
/// are refused by the flag's name in `aip sim` and `aip cell`.
#[test]
fn the_human_s_pace_is_set_by_flags_and_bad_values_are_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    // the gaps between a delivery and the next request, and the summary's record of the human
    let gaps = |extra: &[&str], name: &str| -> (Vec<f64>, serde_json::Value) {
        let summary = d.path().join(name);
        let mut args = vec!["sim", "--sequence", "FP SP SC", "--fidelity", "kinematic", "--mode", "reactive"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--summary", summary.to_str().unwrap()]);
        ok(&args);
        let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        let h = s["handovers"].as_array().expect("handovers");
        assert_eq!(h.len(), 3, "{s}");
        let at = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
        (h.windows(2).map(|p| at(&p[1], "requested_at") - at(&p[0], "delivered_at")).collect(), s["human"].clone())
    };
    let (fixed, human) = gaps(&["--work-time", "2", "--patience", "inf", "--seed", "7"], "fixed.json");
    assert!(fixed.iter().all(|g| (g - 3.0).abs() < 0.02), "1 s back and 2 s of work: {fixed:?}");
    assert_eq!(human, serde_json::json!({"seed": 7, "work_time_s": [2.0, 2.0], "patience_s": null}), "never asks again: null");
    let (ranged, human) = gaps(&["--work-time", "4..6", "--patience", "12.5"], "ranged.json");
    assert!(ranged.iter().all(|g| (4.98..=7.02).contains(g)), "{ranged:?}");
    assert_eq!(human, serde_json::json!({"seed": 1, "work_time_s": [4.0, 6.0], "patience_s": 12.5}));
    let (default, human) = gaps(&[], "default.json");
    assert!(default.iter().all(|g| (15.98..=31.02).contains(g)), "the world's 15-30 s: {default:?}");
    assert_eq!(human, serde_json::json!({"seed": 1, "work_time_s": [15.0, 30.0], "patience_s": 10.0}), "the world's defaults");
    for cmd in ["sim", "cell"] {
        let e = fails(&[cmd, "--work-time", "30..15"]);
        assert!(e.contains("--work-time") && e.contains("minimum 30 s is above the maximum 15 s"), "aip {cmd}: {e}");
        let e = fails(&[cmd, "--patience", "0"]);
        assert!(e.contains("--patience") && e.contains("above 0"), "aip {cmd}: {e}");
    }
}

/// `aip cell --sequence ""` and `aip sim --sequence ""`: a clear error naming the problem,
/// never a panic.
#[test]
fn an_empty_scenario_is_a_clear_error() {
    for cmd in ["cell", "sim"] {
        let e = fails(&[cmd, "--sequence", "", "--fidelity", "kinematic"]);
        assert!(e.contains("the sequence has no labels") && !e.contains("panicked"), "aip {cmd}: {e}");
    }
}

/// `aip condition --handover-ik` on primitives trained on the cell's own demonstrations: the
/// written trajectory ends with the grasp frame on the handover point it reports (checked with
/// `aip robot fk`), eq. (7)'s own end does not, the start is eq. (7)'s; a model whose robot
/// DoFs are not the arm's joints, or a type the toolbox lacks, is a clear error.
#[test]
fn condition_with_handover_ik_ends_on_the_predicted_handover_point() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    ok(&["data", "demos", "--per-interaction", "8", "--seed", "3", "--out", &p("demos")]);
    ok(&["train", "--demos", &p("demos"), "--human-dofs", "wrist_x,wrist_y,wrist_z", "--out", &p("m.json")]);
    // without --basis, the basis the cell's shipped primitives have (it was 20 until 2026-12-25
    // while the cell's was 8)
    let model = aip_core::Model::load(&d.path().join("m.json")).unwrap();
    assert!(model.interactions.iter().all(|m| m.basis.len() == aip_core::ipromp::DEFAULT_BASIS));
    // 60 % of a plate demonstration, its wrist columns
    let demo = aip_core::demos::Trajectory::read_csv(&d.path().join("demos/plate/demo_000.csv")).unwrap();
    let n = demo.t.len() * 6 / 10;
    write_csv(&d.path().join("obs.csv"), &demo, 3, n);
    let cond = |extra: &[&str], out: &str| {
        let o = aip(&[
            &["condition", "--model", &p("m.json"), "--interaction", "plate", "--observation", &p("obs.csv"), "--out", &p(out)][..],
            extra,
        ]
        .concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let said = cond(&["--handover-ik"], "ik.csv");
    cond(&[], "eq7.csv");
    // "end on IK of the handover point [x, y, z] ..."
    let inside = said.split("handover point [").nth(1).and_then(|r| r.split(']').next()).unwrap_or_else(|| panic!("{said}"));
    let target: Vec<f64> = inside.split(',').map(|v| v.trim().parse().unwrap()).collect();
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/lwr4_hand.urdf");
    let grasp = |file: &str| -> (Vec<f64>, Vec<f64>, f64) {
        let t = aip_core::demos::Trajectory::read_csv(&d.path().join(file)).unwrap();
        let last: Vec<String> = t.values.row(t.t.len() - 1).iter().map(|v| v.to_string()).collect();
        let fk: serde_json::Value = serde_json::from_str(&ok(&[
            "robot",
            "fk",
            "--urdf",
            urdf.to_str().unwrap(),
            "--link",
            "grasp_frame",
            "--q",
            &last.join(" "),
            "--json",
        ]))
        .unwrap();
        let pos: Vec<f64> = fk["position"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let miss = pos.iter().zip(&target).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        (t.values.row(0).iter().copied().collect(), pos, miss)
    };
    let ((ik_start, _, ik_miss), (eq7_start, _, eq7_miss)) = (grasp("ik.csv"), grasp("eq7.csv"));
    // the reported point is rounded to 0.1 mm; IK stops within 0.5 mm of it
    assert!(ik_miss < 7e-4, "with IK the grasp frame ends {ik_miss} m from the handover point ({said})");
    assert!(eq7_miss > 2.0 * ik_miss && eq7_miss > 1e-3, "eq. (7)'s end is {eq7_miss} m from it, IK's {ik_miss} m");
    assert_eq!(ik_start, eq7_start, "the start is eq. (7)'s");
    // another robot: its joints are not the model's robot DoFs
    let two = d.path().join("two.urdf");
    std::fs::write(
        &two,
        r#"<robot name="two"><link name="base"/><link name="l1"/><link name="grasp_frame"/>
        <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
          <limit lower="-1" upper="2" effort="1" velocity="1"/></joint>
        <joint name="j2" type="revolute"><parent link="l1"/><child link="grasp_frame"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
          <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#,
    )
    .unwrap();
    let e = fails(&[
        "condition",
        "--model",
        &p("m.json"),
        "--interaction",
        "plate",
        "--observation",
        &p("obs.csv"),
        "--out",
        &p("x.csv"),
        "--handover-ik",
        "--urdf",
        two.to_str().unwrap(),
    ]);
    assert!(e.contains("--handover-ik") && e.contains("lwr_a1") && e.contains("j1"), "{e}");
    assert!(!d.path().join("x.csv").exists());
}
