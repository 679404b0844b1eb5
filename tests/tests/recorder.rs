//! The recorder binary over zenoh on loopback, killed with SIGKILL mid-recording: the file it
//! leaves is read by the PyPI `mcap` package (an independent, indexed reader) and by `aip
//! replay`'s reader, holds every message up to the last closed chunk, and loses at most a
//! second of messages; `aip recover` rewrites it whole. Stopped with SIGTERM right after a
//! burst, it still records every message published before the signal (`--linger`).

use std::path::Path;
use std::time::{Duration, Instant};

use aip_integration_tests::*;
use aip_msgs::{Codec, WristSample};

const BIN: &str = env!("CARGO_BIN_EXE_it-recorder");

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorder_killed_mid_recording_leaves_a_complete_file_missing_at_most_a_second() {
    let dir = std::env::temp_dir().join(format!("aip-it-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("killed.mcap");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let s = hub(&ep).await;
    let args = cell_args(&ep, "sk");
    let mut a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let out = file.to_string_lossy().into_owned();
    // chunks close every 0.5 s: a kill loses what came since, half the bound of 1 s, so
    // that the timer's jitter on a busy CI machine does not decide the test
    a.extend(["-o", &out, "--flush-every", "0.5"]);
    let mut rec = Service::start(BIN, &a);
    assert!(wait_alive(&s, "aip/sk/alive/recorder", Duration::from_secs(20)).await, "{}", rec.log_text());
    tokio::time::sleep(Duration::from_millis(300)).await;

    // wrist samples at 200 Hz, stamped with the wall time since the start, for 3.3 s
    let t0 = Instant::now();
    let mut sent = 0u64;
    while t0.elapsed() < Duration::from_millis(3300) {
        let stamp = t0.elapsed().as_secs_f64();
        put(&s, "aip/sk/human/wrist", &WristSample { stamp, seq: sent, position: [0.1, 0.2, 0.3] }, Codec::Postcard).await;
        sent += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let last_sent = t0.elapsed().as_secs_f64();
    rec.kill(); // SIGKILL: no summary written at exit
    assert!(!rec.running());

    // the PyPI mcap package's indexed reader (make_reader on a seekable file) reads it
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/read_recording.py");
    let py = std::process::Command::new("python3").arg(&script).arg(&file).output().expect("python3");
    if !py.status.success() && std::env::var_os("CI").is_none() && String::from_utf8_lossy(&py.stderr).contains("No module named") {
        eprintln!("SKIPPED the PyPI reader: pip install mcap (CI installs it)");
    } else {
        assert!(py.status.success(), "the mcap package cannot read the killed recording:\n{}", String::from_utf8_lossy(&py.stderr));
        let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
        let n = v["counts"]["aip/sk/human/wrist"].as_u64().unwrap_or(0);
        assert_eq!(v["message_count"].as_u64(), Some(n), "the summary counts what is in the file: {v}");
        let last = v["last_log_time_ns"]["aip/sk/human/wrist"].as_f64().unwrap_or(0.0) / 1e9;
        check_loss(n, last, sent, last_sent);
    }

    // aip replay's reader: the same messages, in order, with no gap
    let back = aip_recorder::read(&file).unwrap();
    let seqs: Vec<u64> = back
        .iter()
        .filter(|m| m.key == "aip/sk/human/wrist")
        .map(|m| aip_msgs::decode::<WristSample>(&m.encoding, &m.payload).unwrap().seq)
        .collect();
    assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>(), "every sample up to the last recorded one, in order");
    let last = back.last().map(|m| m.t).unwrap_or(0.0);
    check_loss(seqs.len() as u64, last, sent, last_sent);

    // aip recover: a complete copy with the same messages
    let fixed = dir.join("recovered.mcap");
    let r = aip_recorder::recover(&file, &fixed, aip_recorder::DEFAULT_CHUNK_SIZE).unwrap();
    assert_eq!(r.messages as usize, back.len());
    assert_eq!(aip_recorder::read(&fixed).unwrap(), back);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A cell stopped as a whole (SIGTERM to every service at once, as `docker compose down` and the
/// load test do) has its last messages still on their way to the recorder: in its socket, in
/// its session's queues. The recorder lingers until they stop coming, so every message
/// published before the signal is in the file. `AIP_IT_LINGER=0` shows the loss without it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorder_stopped_right_after_a_burst_records_every_message_published_before_the_signal() {
    let dir = std::env::temp_dir().join(format!("aip-it-rec-term-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("stopped.mcap");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let s = hub(&ep).await;
    let args = cell_args(&ep, "st");
    let mut a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let out = file.to_string_lossy().into_owned();
    let linger = std::env::var("AIP_IT_LINGER").unwrap_or_else(|_| "1.0".into());
    a.extend(["-o", &out, "--linger", &linger]);
    let mut rec = Service::start(BIN, &a);
    assert!(wait_alive(&s, "aip/st/alive/recorder", Duration::from_secs(20)).await, "{}", rec.log_text());
    tokio::time::sleep(Duration::from_millis(300)).await;
    // a burst, as fast as the session takes it, then the signal at once
    let sent = 3000u64;
    for seq in 0..sent {
        put(&s, "aip/st/human/wrist", &WristSample { stamp: seq as f64 * 1e-3, seq, position: [0.1, 0.2, 0.3] }, Codec::Postcard).await;
    }
    let st = rec.terminate(Duration::from_secs(20));
    assert!(st.is_some_and(|s| s.success()), "the recorder did not stop cleanly: {st:?}\n{}", rec.log_text());
    let seqs: Vec<u64> = aip_recorder::read(&file)
        .unwrap()
        .iter()
        .filter(|m| m.key == "aip/st/human/wrist")
        .map(|m| aip_msgs::decode::<WristSample>(&m.encoding, &m.payload).unwrap().seq)
        .collect();
    eprintln!("recorded {} of {sent} samples published before SIGTERM (--linger {linger})", seqs.len());
    assert_eq!(seqs, (0..sent).collect::<Vec<_>>(), "every sample published before the signal, in order");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Everything up to the last recorded sample is there, and what is missing spans ≤ 1 s.
fn check_loss(recorded: u64, last_recorded: f64, sent: u64, last_sent: f64) {
    let lost_s = last_sent - last_recorded;
    eprintln!("recorded {recorded} of {sent} samples; lost the last {:.3} s ({} samples)", lost_s, sent - recorded);
    assert!(recorded > 0, "nothing recorded");
    assert!(lost_s <= 1.0, "lost {lost_s:.3} s of messages ({} of {sent})", sent - recorded);
}
