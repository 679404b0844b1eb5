//! The recorder binary over zenoh on loopback, killed with SIGKILL mid-recording: the file it
//! leaves is read by the PyPI `mcap` package (an independent, indexed reader) and by `aip
//! replay`'s reader, holds every message up to the last closed chunk, and loses at most a
//! second of messages; `aip recover` rewrites it whole. Stopped with SIGTERM right after a
//! burst, it still records every message published before the signal (`--linger`).

use std::path::Path;
use std::time::{Duration, Instant};

use aip_integration_tests::*;
use aip_msgs::{Clock, Codec, WristSample};

const BIN: &str = env!("CARGO_BIN_EXE_it-recorder");

/// What the PyPI `mcap` package reads in `file` (`python/read_recording.py`); `None` when the
/// package is not installed outside CI.
fn pypi_read(file: &Path) -> Option<serde_json::Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/read_recording.py");
    let py = std::process::Command::new("python3").arg(&script).arg(file).output().expect("python3");
    if !py.status.success() && std::env::var_os("CI").is_none() && String::from_utf8_lossy(&py.stderr).contains("No module named") {
        eprintln!("SKIPPED the PyPI reader: pip install mcap (CI installs it)");
        return None;
    }
    assert!(py.status.success(), "the mcap package cannot read {}:\n{}", file.display(), String::from_utf8_lossy(&py.stderr));
    Some(serde_json::from_slice(&py.stdout).unwrap())
}

/// A recorder of cell `cell` writing `file` (its folder made), `extra` options, on a hub of its
/// own: the hub's session and the running recorder, once its token is up.
async fn recorder(cell: &str, file: &Path, extra: &[&str]) -> (zenoh::Session, Service) {
    std::fs::create_dir_all(file.parent().unwrap()).unwrap();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let s = hub(&ep).await;
    let mut a = cell_args(&ep, cell);
    a.extend(["-o".to_string(), file.to_string_lossy().into_owned()]);
    a.extend(extra.iter().map(|e| e.to_string()));
    let rec = Service::start(BIN, &a.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert!(wait_alive(&s, &format!("aip/{cell}/alive/recorder"), Duration::from_secs(20)).await, "{}", rec.log_text());
    tokio::time::sleep(Duration::from_millis(300)).await;
    (s, rec)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorder_killed_mid_recording_leaves_a_complete_file_missing_at_most_a_second() {
    let dir = std::env::temp_dir().join(format!("aip-it-rec-{}", std::process::id()));
    let file = dir.join("killed.mcap");
    // chunks close every 0.5 s: a kill loses what came since, half the bound of 1 s, so
    // that the timer's jitter on a busy CI machine does not decide the test
    let (s, mut rec) = recorder("sk", &file, &["--flush-every", "0.5"]).await;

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
    if let Some(v) = pypi_read(&file) {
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
    let file = dir.join("stopped.mcap");
    let linger = std::env::var("AIP_IT_LINGER").unwrap_or_else(|_| "1.0".into());
    let (s, mut rec) = recorder("st", &file, &["--linger", &linger]).await;
    // a burst, as fast as the session takes it, then the signal at once; on a topic that is no
    // stream (the executive's caught-up time), which the recorder never drops however late
    let sent = 3000u64;
    for seq in 0..sent {
        put(&s, "aip/st/primitives/caught_up", &Clock { t: seq as f64 * 1e-3, time_scale: 1.0, seq }, Codec::Postcard).await;
    }
    let st = rec.terminate(Duration::from_secs(20));
    assert!(st.is_some_and(|s| s.success()), "the recorder did not stop cleanly: {st:?}\n{}", rec.log_text());
    let seqs: Vec<u64> = aip_recorder::read(&file)
        .unwrap()
        .iter()
        .filter(|m| m.key == "aip/st/primitives/caught_up")
        .map(|m| aip_msgs::decode::<Clock>(&m.encoding, &m.payload).unwrap().seq)
        .collect();
    eprintln!("recorded {} of {sent} samples published before SIGTERM (--linger {linger})", seqs.len());
    assert_eq!(seqs, (0..sent).collect::<Vec<_>>(), "every sample published before the signal, in order");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recorder that cannot keep up drops the stream samples that waited longer than
/// `--max-stream-lag`, counts them per key in the file's `aip.dropped` metadata record (read
/// back by the PyPI `mcap` package), and still records every sample of the other topics, in
/// order; it stops promptly, with no backlog left to write.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorder_behind_drops_only_stale_stream_samples_and_says_how_many() {
    let dir = std::env::temp_dir().join(format!("aip-it-rec-lag-{}", std::process::id()));
    let file = dir.join("behind.mcap");
    // 1 ms: a burst of 20,000 samples cannot all be written that fast, so some must go
    let (s, mut rec) = recorder("sl", &file, &["--max-stream-lag", "0.001"]).await;
    let (sent, every) = (20_000u64, 100u64);
    // zenoh may not drop any on the way (its default for a put): every loss must be the recorder's
    async fn put_all<M: aip_msgs::Message>(s: &zenoh::Session, key: &str, msg: &M) {
        let (bytes, enc) = aip_msgs::encode(msg, Codec::Postcard);
        let put = s.put(key, bytes).encoding(zenoh::bytes::Encoding::from(enc.as_str()));
        put.congestion_control(zenoh::qos::CongestionControl::Block).await.unwrap();
    }
    for seq in 0..sent {
        put_all(&s, "aip/sl/human/wrist", &WristSample { stamp: seq as f64 * 1e-3, seq, position: [0.1, 0.2, 0.3] }).await;
        if seq % every == 0 {
            put_all(&s, "aip/sl/primitives/caught_up", &Clock { t: seq as f64 * 1e-3, time_scale: 1.0, seq }).await;
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let t0 = Instant::now();
    let st = rec.terminate(Duration::from_secs(20));
    assert!(st.is_some_and(|s| s.success()), "the recorder did not stop cleanly: {st:?}\n{}", rec.log_text());
    eprintln!("stopped {:.2} s after SIGTERM", t0.elapsed().as_secs_f64());
    let back = aip_recorder::read(&file).unwrap();
    let seqs = |key: &str| -> Vec<u64> {
        back.iter()
            .filter(|m| m.key == key)
            .map(|m| {
                if key.ends_with("wrist") {
                    aip_msgs::decode::<WristSample>(&m.encoding, &m.payload).unwrap().seq
                } else {
                    aip_msgs::decode::<Clock>(&m.encoding, &m.payload).unwrap().seq
                }
            })
            .collect()
    };
    assert_eq!(seqs("aip/sl/primitives/caught_up"), (0..sent).step_by(every as usize).collect::<Vec<_>>(), "no other sample dropped");
    let wrist = seqs("aip/sl/human/wrist");
    assert!(wrist.windows(2).all(|w| w[0] < w[1]), "the wrist samples kept, in order");
    let dropped = sent - wrist.len() as u64;
    eprintln!("recorded {} of {sent} wrist samples, dropped {dropped}", wrist.len());
    assert!(dropped > 0, "a 1 ms lag allowed for 20,000 samples in a burst, and none dropped");
    assert!(rec.log_text().contains("stream samples dropped"), "the drop is logged:\n{}", rec.log_text());
    // the count, in the file, for any MCAP reader
    if let Some(v) = pypi_read(&file) {
        assert_eq!(v["metadata"]["aip.dropped"]["aip/sl/human/wrist"].as_str(), Some(dropped.to_string().as_str()), "{v}");
        assert_eq!(v["metadata"]["aip"]["format"].as_str(), Some("aip-recording/1"), "{v}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Everything up to the last recorded sample is there, and what is missing spans ≤ 1 s.
fn check_loss(recorded: u64, last_recorded: f64, sent: u64, last_sent: f64) {
    let lost_s = last_sent - last_recorded;
    eprintln!("recorded {recorded} of {sent} samples; lost the last {:.3} s ({} samples)", lost_s, sent - recorded);
    assert!(recorded > 0, "nothing recorded");
    assert!(lost_s <= 1.0, "lost {lost_s:.3} s of messages ({} of {sent})", sent - recorded);
}

/// Bad timing options are refused at start, naming the option and what it must be.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_timing_options_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let _s = hub(&ep).await;
    let out = dir.path().join("x.mcap").to_string_lossy().into_owned();
    for (flag, value, says) in [
        ("--max-stream-lag", "0", "--max-stream-lag 0: must be a positive number of seconds"),
        ("--max-stream-lag", "NaN", "--max-stream-lag NaN: must be a positive number of seconds"),
        ("--linger", "61", "--linger 61: must be between 0 and 60 seconds"),
        ("--flush-every=-1", "", "--flush-every -1: must be a positive number of seconds"),
    ] {
        let mut a = cell_args(&ep, "bad");
        a.extend(["-o".into(), out.clone(), flag.into()]);
        if !value.is_empty() {
            a.push(value.into());
        }
        let o = std::process::Command::new(BIN).args(&a).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{flag} {value}: {:?}\n{err}", o.status);
    }
}
