//! Bring your own task: a toolbox with a third part type (a handle, with its own station,
//! motion durations and human reach; `tests/data/toolbox-handle.toml`) runs end to end: its
//! users' sequences and its demonstrations are generated, the primitives trained, and
//! `aip sim` hands every part over, the handle included, on the handle's own timings.

use std::path::Path;
use std::process::Command;

fn aip(args: &[&str]) -> String {
    let r = Command::new(env!("CARGO_BIN_EXE_aip")).args(args).output().unwrap();
    let (out, err) = (String::from_utf8_lossy(&r.stdout).to_string(), String::from_utf8_lossy(&r.stderr).to_string());
    assert!(r.status.success(), "aip {args:?} failed:\n{out}\n{err}");
    out + &err
}

#[test]
fn a_toolbox_with_a_third_part_type_runs_end_to_end_in_aip_sim() {
    let tb = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/toolbox-handle.toml");
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    aip(&["data", "sequences", "--toolbox", tb, "--users", "6", "--out", &p("table.txt")]);
    aip(&["data", "demos", "--toolbox", tb, "--per-interaction", "8", "--out", &p("demos")]);
    for ty in ["handle", "plate", "screw"] {
        assert_eq!(std::fs::read_dir(Path::new(&p("demos")).join(ty)).unwrap().count(), 8, "{ty} demonstrations");
    }
    aip(&["train", "--demos", &p("demos"), "--human-dofs", "wrist_x,wrist_y,wrist_z", "--out", &p("model.json")]);
    // user 5 of this table puts the handle on in the middle of the assembly
    let table = std::fs::read_to_string(p("table.txt")).unwrap();
    let user = table.lines().filter(|l| !l.starts_with('#')).position(|l| l.contains("HD")).expect("a user with the handle");
    let u = user.to_string();
    let args = ["sim", "--toolbox", tb, "--table", &p("table.txt"), "--model", &p("model.json"), "--user", &u, "--fidelity", "kinematic"];
    let out = aip(&[&args[..], &["--summary", &p("summary.json")]].concat());
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("summary.json")).unwrap()).unwrap();
    assert_eq!((s["steps"].as_u64(), s["delivered"].as_u64()), (Some(18), Some(18)), "{out}");
    let h = &s["per_type"]["handle"];
    assert_eq!(h["count"].as_u64(), Some(1), "{s}");
    // the handle's own durations from the toolbox: pre-grasp 8 s, grasp + handover 14 s
    assert!((h["pregrasp_s"].as_f64().unwrap() - 8.0).abs() < 0.1, "{h}");
    assert!((h["handover_s"].as_f64().unwrap() - 14.0).abs() < 0.3, "{h}");
    let handle = s["handovers"].as_array().unwrap().iter().find(|r| r["wanted"] == "HD").unwrap();
    assert_eq!((handle["recognised"].as_str(), handle["delivered"].as_str()), (Some("handle"), Some("HD")), "{handle}");
    assert!(out.lines().any(|l| l.starts_with("handle ")), "Table 1 has a handle row:\n{out}");
    // without a model, the shipped demonstrations cannot serve a handle: the error says what to do
    let r = Command::new(env!("CARGO_BIN_EXE_aip")).args(["sim", "--toolbox", tb, "--fidelity", "kinematic"]).output().unwrap();
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("no interaction handle") && err.contains("aip data demos --toolbox"), "{err}");
}

#[test]
fn the_robot_comes_from_urdf_and_a_robot_without_a_grasp_frame_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/lwr4_hand.urdf");
    let out = dir.path().join("demos");
    let log = aip(&["data", "demos", "--urdf", urdf, "--per-interaction", "2", "--out", out.to_str().unwrap()]);
    assert!(log.contains("robot: lwr_a1,lwr_a2,lwr_a3,lwr_a4,lwr_a5,lwr_a6,lwr_a7"), "{log}");
    let bad = dir.path().join("gripperless.urdf");
    std::fs::write(
        &bad,
        r#"<robot name="r"><link name="base"/><link name="l1"/>
           <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
           <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#,
    )
    .unwrap();
    for cmd in [&["sim", "--fidelity", "kinematic"][..], &["data", "demos", "--per-interaction", "1", "--out", out.to_str().unwrap()][..]] {
        let r = Command::new(env!("CARGO_BIN_EXE_aip")).args(cmd).args(["--urdf", bad.to_str().unwrap()]).output().unwrap();
        assert!(!r.status.success(), "{cmd:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains("gripperless.urdf") && err.contains("grasp_frame"), "{cmd:?}: {err}");
    }
}
