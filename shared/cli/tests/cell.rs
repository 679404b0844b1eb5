//! `aip cell` end to end: a short assembly (kinematic arm, fast), reactive baseline then
//! anticipative, JSON on the wire, an outside Python zenoh client on the `-l` endpoint, the
//! summary JSON with every field the contract names, and the recording.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn aip_cell_runs_a_short_assembly_reports_table_1_and_serves_outside_clients() {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let summary = dir.path().join("summary.json");
    let record = dir.path().join("run.mcap");
    // a plain zenoh CLI (zenoh-cli from PyPI), reading the JSON as text, started before the cell
    // and retrying until the cell listens: started after it, the Python client was still
    // starting when the first of the three handovers went by (it showed fewer than 3 in a run here)
    let cli = Command::new("zenoh")
        .args(["--mode", "client", "--connect", &ep, "--cfg", "connect/timeout_ms:-1", "--cfg", "connect/exit_on_failure:false"])
        .args(["subscribe", "-k", "aip/clitest/task/handover", "--decoder", "text"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn();
    let cell = Command::new(env!("CARGO_BIN_EXE_aip"))
        .args(["cell", "--sequence", "FP SP SC", "--fidelity", "kinematic", "--time-scale", "10", "--wire", "json", "-l", &ep])
        .args(["--cell", "clitest", "--summary", summary.to_str().unwrap(), "--record", record.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the outside clients connect once: wait until the cell listens (a fixed 1.5 s sleep was
    // too short on a slow machine, and the Python client failed "Unable to connect")
    let t0 = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(t0.elapsed() < std::time::Duration::from_secs(60), "aip cell did not listen on {ep} within 60 s");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/python/handover_listener.py");
    // both cells, the anticipative `clitest` and its baseline beside it, `clitest-baseline`
    let listener =
        Command::new("python3").args([script, &ep, "clitest$*", "6", "120"]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn();
    let out = cell.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "aip cell failed:\n{stdout}\n{stderr}");
    // progress, then the table
    for l in ["reactive baseline", "[ 1/3]", "[ 3/3]", "pre-grasp (s)", "wait anticipative (s)"] {
        assert!(stdout.contains(l), "no {l:?} in:\n{stdout}");
    }
    let plate = stdout.lines().find(|l| l.starts_with("plate ")).expect("a plate row");
    assert!(plate.contains('%'), "{plate}");

    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    for k in ["mode", "steps", "delivered", "mismatches", "saved_s", "net_reduction", "per_type"] {
        assert!(s.get(k).is_some(), "no {k} in {s}");
    }
    assert_eq!((s["mode"].as_str(), s["steps"].as_u64(), s["delivered"].as_u64()), (Some("anticipative"), Some(3), Some(3)));
    // the simulated human it ran with: the world's defaults
    assert_eq!(s["human"], serde_json::json!({"seed": 1, "work_time_s": [15.0, 30.0], "patience_s": 10.0}), "{s}");
    for (ty, n) in [("plate", 2), ("screw", 1)] {
        let t = &s["per_type"][ty];
        for k in ["count", "correct", "pregrasp_s", "handover_s", "wait_s", "reactive_wait_s", "reduction", "mismatch_wait_s"] {
            assert!(t.get(k).is_some(), "no per_type.{ty}.{k} in {s}");
        }
        assert_eq!(t["count"].as_u64(), Some(n), "{t}");
        // the reactive baseline waits pre-grasp + grasp + handover (Table 1: 27 s / 31 s)
        let rw = t["reactive_wait_s"].as_f64().unwrap();
        let table1 = if ty == "plate" { 27.0 } else { 31.0 };
        assert!((rw - table1).abs() < 1.5, "{ty} reactive wait {rw}\n{}", warnings(&stderr));
        let pg = t["pregrasp_s"].as_f64().unwrap();
        assert!((pg - if ty == "plate" { 10.0 } else { 11.0 }).abs() < 0.5, "{ty} pre-grasp {pg}\n{}", warnings(&stderr));
    }
    // a right pre-trigger saves the pre-grasp time
    let plate = &s["per_type"]["plate"];
    if plate["correct"].as_u64().unwrap() > 0 {
        assert!(plate["reduction"].as_f64().unwrap() > 0.25, "{plate}");
    }
    let bytes = std::fs::read(&record).unwrap();
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n");
    assert!(dir.path().join("run-reactive.mcap").exists(), "the baseline's recording");

    // the zenoh CLI printed the handovers as readable JSON text
    match cli {
        Ok(mut child) => {
            std::thread::sleep(std::time::Duration::from_millis(500));
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            let text = String::from_utf8_lossy(&o.stdout).to_string();
            let n = text.lines().filter(|l| l.contains("\"wait_s\"") && l.contains("\"pretriggered\"")).count();
            assert!(n >= 3, "zenoh subscribe --decoder text showed {n} handovers:\n{text}");
        }
        Err(_) if std::env::var_os("CI").is_none() => eprintln!("SKIPPED the zenoh CLI check: pip install zenoh-cli (CI installs it)"),
        Err(e) => panic!("cannot run the zenoh CLI (zenoh-cli): {e}"),
    }
    // the outside client saw the handovers, as plain JSON
    match listener {
        Ok(child) => {
            let o = child.wait_with_output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr).to_string();
            if err.contains("No module named") && std::env::var_os("CI").is_none() {
                eprintln!("SKIPPED the outside-client check: pip install eclipse-zenoh==1.10.2 (CI installs it)");
                return;
            }
            let lines: Vec<serde_json::Value> =
                BufReader::new(&o.stdout[..]).lines().map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect();
            let handovers: Vec<&serde_json::Value> = lines.iter().filter(|l| l.get("payload").is_some()).collect();
            assert_eq!(handovers.len(), 6, "baseline and anticipative handovers: {lines:?}\n{err}");
            for h in handovers {
                assert_eq!(h["encoding"], "application/json;aip.Handover/1");
                assert!(h["payload"]["wait_s"].as_f64().unwrap() > 0.0);
            }
        }
        Err(e) => panic!("cannot run python3: {e}"),
    }
}

/// `aip cell --pretrigger expected` over zenoh: the executive hedges where the forecast is unsure
/// and pre-grasps where it is sure, every decision is published on `primitives/decision` with
/// its expected waits, recorded, and in the summary.
#[test]
fn aip_cell_with_the_expected_wait_rule_hedges_when_unsure_and_records_its_decisions() {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let record = dir.path().join("run.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_aip"))
        .args(["cell", "--sequence", "FP SP SC SC", "--fidelity", "kinematic", "--pretrigger", "expected", "--no-baseline"])
        .args(["--cell", "clitest-expected", "--summary", summary.to_str().unwrap(), "--record", record.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "aip cell failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("hedged"), "no hedged handover in:\n{stdout}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let steps = s["handovers"].as_array().unwrap();
    assert_eq!(steps.len(), 4, "{s}");
    let kinds: Vec<&str> = steps.iter().map(|h| h["decision"].as_str().unwrap_or("none")).collect();
    assert!(kinds.contains(&"hedge") && kinds.contains(&"pregrasp"), "{kinds:?}\n{}", warnings(&stderr));
    for h in steps {
        assert!(h["expected_gain_s"].as_f64().unwrap() <= 0.0, "a decision never expects to lose against rest: {h}");
        if h["decision"] == "hedge" {
            assert_eq!(h["pretriggered"], false, "{h}");
        }
    }
    // Table 1's pre-grasp time is the move from rest: the short moves from the hedge are not in it
    for (ty, configured) in [("plate", 10.0), ("screw", 11.0)] {
        let pg = &s["per_type"][ty]["pregrasp_s"];
        assert!(pg.is_null() || (pg.as_f64().unwrap() - configured).abs() < 0.5, "{ty} pre-grasp {pg}");
    }
    // the recording holds every decision, with its schema, and the hedge commands
    let bytes = std::fs::read(&record).unwrap();
    let mut decisions = vec![];
    let mut hedges = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic.ends_with("/primitives/decision") {
            assert_eq!(m.channel.schema.as_ref().unwrap().name, "aip.Decision");
            decisions.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap());
        }
        if m.channel.topic.ends_with("/robot/command")
            && serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()["purpose"] == "hedge"
        {
            hedges += 1;
        }
    }
    assert!(decisions.len() >= 4, "{} decisions recorded", decisions.len());
    for d in &decisions {
        assert_eq!(d["rule"], "expected");
        let least = d["options"].as_array().unwrap().iter().map(|o| o["expected_wait_s"].as_f64().unwrap()).fold(f64::INFINITY, f64::min);
        let taken =
            d["options"].as_array().unwrap().iter().find(|o| o["motion"] == d["motion"] && o["interaction"] == d["interaction"]).unwrap();
        assert_eq!(taken["expected_wait_s"].as_f64().unwrap(), least, "{d}");
    }
    assert_eq!(hedges, kinds.iter().filter(|k| **k == "hedge").count(), "one hedge command per hedged step");
}

/// The cell's warnings and errors, for a failed check.
fn warnings(stderr: &str) -> String {
    stderr.lines().filter(|l| l.contains("WARN") || l.contains("ERROR")).collect::<Vec<_>>().join("\n")
}
