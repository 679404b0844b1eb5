//! Load: 8 cells (distinct `--cell` ids) on one zenoh router, every service a client of it as
//! in `docker compose`, one sequencer serving every cell (`--cells`), a primitives service, an
//! arm-sim (kinematic, `--time-scale max`) and a recorder per cell. Every handover of every
//! cell must be delivered and recorded: 0 lost. The services' resident memory is measured when
//! all are up and at the end, and printed.
//!
//! The same test is the soak run (outside CI, `tests/soak/README.md`): `AIP_LOAD_SCALE=1
//! AIP_LOAD_HOLD_S=600` paces the cells at real time and keeps them running for 10 minutes;
//! then no service's memory may have grown by more than half.
//! `AIP_LOAD_CELLS` sets the number of cells (default 8), `AIP_LOAD_STEPS` how many parts of
//! its user's sequence each cell's human assembles (default 5 of 17, to keep CI's time; the
//! soak run uses 17).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use aip_integration_tests::*;
use aip_msgs::Handover;

const SEQUENCER: &str = env!("CARGO_BIN_EXE_it-sequencer");
const PRIMITIVES: &str = env!("CARGO_BIN_EXE_it-primitives");
const ARM_SIM: &str = env!("CARGO_BIN_EXE_it-arm-sim");
const RECORDER: &str = env!("CARGO_BIN_EXE_it-recorder");

fn env_or(key: &str, default: &str) -> String {
    std::env::var(key).unwrap_or_else(|_| default.to_string())
}

/// Resident memory of a process (kB), from /proc.
fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

struct Proc {
    name: String,
    svc: Service,
}

fn start(name: String, bin: &str, args: Vec<String>) -> Proc {
    let a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    Proc { name, svc: Service::start(bin, &a) }
}

/// A router session on `endpoint`, as `aip-router` runs (zenoh's router mode).
async fn router(endpoint: &str) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"router\"").unwrap();
    c.insert_json5("listen/endpoints", &serde_json::to_string(&[endpoint]).unwrap()).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zenoh::open(c).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn eight_cells_on_one_router_with_one_sequencer_lose_no_handover() {
    let n: usize = env_or("AIP_LOAD_CELLS", "8").parse().expect("AIP_LOAD_CELLS: a number of cells");
    let scale = env_or("AIP_LOAD_SCALE", "max");
    let steps: usize = env_or("AIP_LOAD_STEPS", "5").parse().expect("AIP_LOAD_STEPS: a number of parts");
    let hold = Duration::from_secs_f64(env_or("AIP_LOAD_HOLD_S", "0").parse().expect("AIP_LOAD_HOLD_S: seconds"));
    let dir = std::env::temp_dir().join(format!("aip-it-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let _router = router(&ep).await;
    let cells: Vec<String> = (0..n).map(|i| format!("load{i}")).collect();
    let client_args = |cell: &str| -> Vec<String> { ["-m", "client", "-e", &ep, "--cell", cell].iter().map(|s| s.to_string()).collect() };
    let watcher = client(&ep).await;

    let mut procs = vec![];
    let mut seq_args = client_args("load0");
    seq_args.extend(["--cells".to_string(), cells.join(",")]);
    procs.push(start("sequencer".into(), SEQUENCER, seq_args));
    for c in &cells {
        let mut r = client_args(c);
        r.extend(["-o".to_string(), dir.join(format!("{c}.mcap")).to_string_lossy().into_owned()]);
        procs.push(start(format!("recorder {c}"), RECORDER, r));
        procs.push(start(format!("primitives {c}"), PRIMITIVES, client_args(c)));
    }
    for c in &cells {
        for s in ["sequencer", "recorder", "primitives"] {
            assert!(wait_alive(&watcher, &format!("aip/{c}/alive/{s}"), Duration::from_secs(60)).await, "{c}: {s} did not come up");
        }
    }
    // every handover of every cell, as published
    let seen: Arc<Mutex<BTreeMap<String, Vec<Handover>>>> = Arc::default();
    let sink = seen.clone();
    let _sub = watcher
        .declare_subscriber("aip/*/task/handover")
        .callback(move |s| {
            let cell = s.key_expr().as_str().split('/').nth(1).unwrap_or("").to_string();
            if let Ok(h) = aip_node::decode_sample::<Handover>(&s) {
                sink.lock().unwrap().entry(cell).or_default().push(h);
            }
        })
        .await
        .unwrap();
    // each cell's human: a user of the shipped table (users 0..n), the first `steps` parts of
    // their sequence (a prefix of a valid assembly is valid)
    let table = aip_core::LookupTable::shipped();
    let mut expected = BTreeMap::new();
    for (i, c) in cells.iter().enumerate() {
        let row = table.row(i % table.rows()).unwrap();
        let parts = row[..steps.min(row.len())].join(" ");
        expected.insert(c.clone(), steps.min(row.len()));
        let mut a = client_args(c);
        a.extend(["--fidelity", "kinematic", "--time-scale", &scale, "--sequence", &parts].iter().map(|s| s.to_string()));
        procs.push(start(format!("arm-sim {c}"), ARM_SIM, a));
    }
    for c in &cells {
        assert!(wait_alive(&watcher, &format!("aip/{c}/alive/arm-sim"), Duration::from_secs(60)).await, "{c}: arm-sim did not come up");
    }
    let t0 = Instant::now();
    let rss_start: Vec<Option<u64>> = procs.iter().map(|p| rss_kb(p.svc.child.id())).collect();
    let timeout = Duration::from_secs(if scale == "max" { 1200 } else { 3600 });
    let done = |s: &BTreeMap<String, Vec<Handover>>| expected.iter().all(|(c, k)| s.get(c).is_some_and(|v| v.len() >= *k));
    while !done(&seen.lock().unwrap()) && t0.elapsed() < timeout {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let wall = t0.elapsed();
    while t0.elapsed() < hold {
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let rss_end: Vec<Option<u64>> = procs.iter().map(|p| rss_kb(p.svc.child.id())).collect();
    let logs = |procs: &[Proc]| procs.iter().map(|p| format!("--- {}\n{}", p.name, tail(&p.svc.log_text()))).collect::<String>();
    {
        let s = seen.lock().unwrap();
        for (c, k) in &expected {
            let steps: Vec<u32> = s.get(c).map(|v| v.iter().map(|h| h.step).collect()).unwrap_or_default();
            assert_eq!(steps, (0..*k as u32).collect::<Vec<_>>(), "{c}: every handover once, in order\n{}", logs(&procs));
        }
    }
    eprintln!("{n} cells, {steps} parts each, time scale {scale}: every assembly finished in {:.1} s of wall time", wall.as_secs_f64());
    // SIGTERM to all at once, then each must exit 0; the recorders close their files
    for p in &procs {
        let _ = std::process::Command::new("kill").args(["-TERM", &p.svc.child.id().to_string()]).status();
    }
    for p in procs.iter_mut() {
        let st = p.svc.terminate(Duration::from_secs(30));
        assert!(st.is_some_and(|s| s.success()), "{} did not stop cleanly: {st:?}\n{}", p.name, tail(&p.svc.log_text()));
    }
    // every handover recorded, in every cell's own file
    for (c, k) in &expected {
        let rec = aip_recorder::read(&dir.join(format!("{c}.mcap"))).unwrap();
        let mut steps: Vec<u32> = rec
            .iter()
            .filter(|m| m.key == format!("aip/{c}/task/handover"))
            .map(|m| aip_msgs::decode::<Handover>(&m.encoding, &m.payload).unwrap().step)
            .collect();
        steps.sort();
        assert_eq!(steps, (0..*k as u32).collect::<Vec<_>>(), "{c}: every handover recorded once");
        assert!(rec.iter().all(|m| m.key.starts_with(&format!("aip/{c}/"))), "{c}: only its own cell's keys");
    }
    eprintln!("resident memory (MB), when all were up -> at the end ({:.0} s later):", t0.elapsed().as_secs_f64());
    let mut grew = vec![];
    for ((p, a), b) in procs.iter().zip(&rss_start).zip(&rss_end) {
        if let (Some(a), Some(b)) = (a, b) {
            eprintln!("  {:<22} {:>7.1} -> {:>7.1}", p.name, *a as f64 / 1024.0, *b as f64 / 1024.0);
            if *b as f64 > *a as f64 * 1.5 {
                grew.push(format!("{}: {} -> {} kB", p.name, a, b));
            }
        }
    }
    if !hold.is_zero() {
        assert!(grew.is_empty(), "memory grew by more than half over the soak: {grew:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn tail(s: &str) -> String {
    tail_lines(s, 15)
}
