//! `aip watch` against a publisher on loopback.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use aip_msgs::{Codec, Handover};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watch_prints_every_sample_decoded_by_its_encoding() {
    let (s, ep) = common::listening_session().await;
    let mut child = Command::new(env!("CARGO_BIN_EXE_aip"))
        .args(["watch", "aip/w/**", "-e", &ep, "--no-multicast-scouting", "--count", "3", "--timeout", "30"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let h = Handover {
        step: 3,
        label: "SC".into(),
        interaction: "screw".into(),
        requested_at: 1.0,
        delivered_at: 32.0,
        wait_s: 31.0,
        pretriggered: false,
        correct: false,
        true_label: Some("SC".into()),
    };
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || BufReader::new(stdout).lines().map(|l| l.unwrap()).collect::<Vec<_>>());
    // publish until the watcher has connected and seen three samples
    let mut sent = 0;
    while !reader.is_finished() && sent < 300 {
        let (b, e) = aip_msgs::encode(&h, if sent % 2 == 0 { Codec::Postcard } else { Codec::Json });
        s.put("aip/w/task/handover", b).encoding(zenoh::bytes::Encoding::from(e.as_str())).await.unwrap();
        s.put("aip/w/garbage", vec![1u8, 2, 3]).await.unwrap();
        sent += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let lines = reader.join().unwrap();
    assert!(child.wait().unwrap().success());
    assert_eq!(lines.len(), 3, "{lines:?}");
    let vs: Vec<serde_json::Value> = lines.iter().map(|l| serde_json::from_str(l).unwrap()).collect();
    let handovers: Vec<&serde_json::Value> = vs.iter().filter(|v| v["key"] == "aip/w/task/handover").collect();
    assert!(!handovers.is_empty());
    for v in handovers {
        assert_eq!(v["value"]["wait_s"], 31.0);
        assert!(v["encoding"].as_str().unwrap().ends_with(";aip.Handover/1"));
    }
    for v in vs.iter().filter(|v| v["key"] == "aip/w/garbage") {
        assert!(v["error"].as_str().unwrap().contains("not an aip encoding"));
    }
    s.close().await.unwrap();
}
