//! `aip replay`: a recording back onto zenoh, on its keys, with its encodings, paced by
//! `--speed`; a recording this build cannot replay is refused with the channel named.

mod common;

use std::collections::BTreeMap;
use std::process::Command;
use std::time::{Duration, Instant};

use aip_msgs::{Clock, Codec, Handover, Keys};
use aip_recorder::{Format, Recorder};

fn recording(path: &std::path::Path) {
    let k = Keys::new("rp").unwrap();
    let mut rec = Recorder::create(path, Format::Json, 4096).unwrap();
    for i in 0..=20u64 {
        let (b, e) = aip_msgs::encode(&Clock { t: i as f64 * 0.1, time_scale: 1.0, seq: i }, Codec::Postcard);
        rec.record(&k.clock(), &e, &b).unwrap();
        if i % 4 == 0 {
            let h = Handover {
                step: (i / 4) as u32,
                label: "SC".into(),
                interaction: "screw".into(),
                requested_at: 0.0,
                delivered_at: i as f64 * 0.1,
                wait_s: i as f64 * 0.1,
                pretriggered: true,
                correct: true,
                true_label: None,
            };
            let (b, e) = aip_msgs::encode(&h, Codec::Postcard);
            rec.record(&k.task_handover(), &e, &b).unwrap();
        }
    }
    rec.finish().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_publishes_the_recording_on_its_keys_at_the_asked_speed() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("r.mcap");
    recording(&file);
    let (s, ep) = common::listening_session().await;
    let sub = s.declare_subscriber("aip/rp/**").await.unwrap();
    // 2 cell seconds at 4x: about half a second
    let t0 = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_aip"))
        .args(["replay", file.to_str().unwrap(), "--speed", "4", "-e", &ep, "--no-multicast-scouting"])
        .output()
        .unwrap();
    let wall = t0.elapsed();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut per_key: BTreeMap<String, usize> = BTreeMap::new();
    let mut waits = vec![];
    while let Ok(Ok(smp)) = tokio::time::timeout(Duration::from_millis(500), sub.recv_async()).await {
        *per_key.entry(smp.key_expr().as_str().to_string()).or_insert(0) += 1;
        assert!(smp.encoding().to_string().starts_with("application/json;aip."), "{}", smp.encoding());
        if smp.key_expr().as_str().ends_with("task/handover") {
            waits.push(aip_node::decode_sample::<Handover>(&smp).unwrap().wait_s);
        }
    }
    assert_eq!(per_key.get("aip/rp/clock"), Some(&21), "{per_key:?}");
    let waits: Vec<f64> = waits.iter().map(|w| (w * 10.0).round() / 10.0).collect();
    assert_eq!(waits, [0.0, 0.4, 0.8, 1.2, 1.6, 2.0], "in order, every one");
    assert!(wall >= Duration::from_millis(450), "paced at 4x: {wall:?}");

    // a file that is not a recording: refused with its name
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"nothing").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_aip")).args(["replay", bad.to_str().unwrap(), "-e", &ep]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("bad.mcap") && err.contains("not an MCAP"), "{err}");
}

/// `aip recover`: a recording cut in the middle of its last write becomes a complete file with
/// every message before the cut; a missing input and the input as output are named errors.
#[test]
fn recover_makes_a_cut_recording_complete() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole.mcap");
    recording(&whole);
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.path().join("cut.mcap");
    // the footer and part of the summary gone, as a writer killed inside its last write leaves it
    std::fs::write(&cut, &bytes[..bytes.len() - 40]).unwrap();
    assert!(mcap::Summary::read(&std::fs::read(&cut).unwrap()).is_err(), "the cut file has no footer");
    let fixed = dir.path().join("fixed.mcap");
    let aip = env!("CARGO_BIN_EXE_aip");
    let out = Command::new(aip).args(["recover", cut.to_str().unwrap(), fixed.to_str().unwrap()]).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("cut short"), "{stderr}");
    assert!(stdout.contains("27 messages on 2 channels, 1 metadata record"), "{stdout}");
    let summary = mcap::Summary::read(&std::fs::read(&fixed).unwrap()).unwrap().expect("a summary");
    assert_eq!(summary.stats.unwrap().message_count, 27);
    assert_eq!(aip_recorder::read(&fixed).unwrap(), aip_recorder::read(&whole).unwrap());
    let out = Command::new(aip).args(["recover", "/nonexistent/r.mcap", fixed.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("/nonexistent/r.mcap"));
    let out = Command::new(aip).args(["recover", fixed.to_str().unwrap(), fixed.to_str().unwrap()]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("the output is the input"), "{}", String::from_utf8_lossy(&out.stderr));
}
