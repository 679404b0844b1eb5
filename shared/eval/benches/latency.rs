//! Latency from a wrist sample published on `human/wrist` to the handover trajectory
//! re-conditioned on it (eq. 7) received on `robot/command`, over zenoh on loopback: the
//! primitives service (its `run`, its own session) and the sequencer (likewise) against a
//! driver that plays the arm-sim's part (a kinematic [`World`], stepped in real time while the
//! robot approaches the human's hand, faster otherwise) and timestamps both ends.
//!
//! Its anchor, in the same run first: a bare zenoh ping-pong between two sessions of the same
//! topology (one listening, one connected to it), 120-byte payloads every 5 ms, each round trip
//! timed to its own echo: the floor under the cell's figure, which crosses the same two hops plus the work.
//!
//! `cargo bench -p aip-eval --bench latency [-- --handovers N] [-- --pings N]`

use std::collections::HashMap;
use std::time::{Duration, Instant};

use aip_arm_sim::world::{Fidelity, World, WorldConfig};
use aip_msgs::{Codec, Purpose, RobotCommand, topics};
use aip_node::{Node, NodeArgs};
use aip_primitives::executive::{ExecConfig, Executive, Mode};

fn args(hub: &[String], listen: String) -> NodeArgs {
    NodeArgs {
        config: None,
        mode: Some("peer".into()),
        connect: hub.to_vec(),
        listen: vec![listen],
        no_multicast_scouting: true,
        cell: "lat".into(),
        wire: Codec::Postcard,
        ..NodeArgs::default()
    }
}

/// A loopback endpoint on the port the kernel gives at zenoh's bind (a port found free first
/// can be taken by another session before it is bound).
fn loopback() -> String {
    "tcp/127.0.0.1:0".into()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Round trips (ms, sorted) of `n` 120-byte pings from a listening session to a connected one
/// that sends each straight back.
async fn ping_pong(n: usize) -> Vec<f64> {
    let ping = Node::open("ping", &args(&[], loopback())).await.unwrap();
    let pong = Node::open("pong", &args(&ping.locators().await, loopback())).await.unwrap();
    let (ping_key, pong_key) = ("lat/anchor/ping", "lat/anchor/pong");
    let echo_pub = pong.session.declare_publisher(pong_key).await.unwrap();
    let echo_sub = pong.session.declare_subscriber(ping_key).await.unwrap();
    let echo = tokio::spawn(async move {
        while let Ok(s) = echo_sub.recv_async().await {
            if echo_pub.put(s.payload().clone()).await.is_err() {
                break;
            }
        }
    });
    let out = ping.session.declare_publisher(ping_key).await.unwrap();
    let back = ping.session.declare_subscriber(pong_key).await.unwrap();
    // each ping carries its number, and only its own echo ends its round trip: an echo of a
    // ping sent while the route was being set up cannot stand in for a later one
    let ping_bytes = |i: u64| {
        let mut p = vec![7u8; 120];
        p[..8].copy_from_slice(&i.to_le_bytes());
        p
    };
    let number = |s: &zenoh::sample::Sample| {
        let b = s.payload().to_bytes();
        b.get(..8).map(|h| u64::from_le_bytes(h.try_into().expect("8 bytes")))
    };
    // until the route exists
    let mut i = 0u64;
    loop {
        out.put(ping_bytes(i)).await.unwrap();
        i += 1;
        if tokio::time::timeout(Duration::from_millis(100), back.recv_async()).await.is_ok() {
            break;
        }
    }
    let mut rtts = Vec::with_capacity(n);
    for k in 0..n + 50 {
        let t0 = Instant::now();
        out.put(ping_bytes(i)).await.unwrap();
        while number(&back.recv_async().await.unwrap()) != Some(i) {}
        if k >= 50 {
            rtts.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        i += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    echo.abort();
    drop((out, back));
    ping.close().await.unwrap();
    pong.close().await.unwrap();
    rtts.sort_by(f64::total_cmp);
    rtts
}

fn main() {
    let mut handovers = 3usize;
    let mut pings = 1000usize;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        if a == "--handovers" {
            handovers = it.next().and_then(|v| v.parse().ok()).unwrap_or(handovers);
        }
        if a == "--pings" {
            pings = it.next().and_then(|v| v.parse().ok()).unwrap_or(pings);
        }
    }
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async move {
        let rtts = ping_pong(pings).await;
        println!(
            "anchor: bare zenoh ping-pong, loopback, 120 bytes, {} round trips: p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            rtts.len(),
            percentile(&rtts, 0.5),
            percentile(&rtts, 0.9),
            percentile(&rtts, 0.99),
            rtts[rtts.len() - 1]
        );
        let driver = Node::open("arm-sim", &args(&[], loopback())).await.unwrap();
        let hub = driver.locators().await;
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let stop = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
            let _ = rx.wait_for(|v| *v).await;
        };
        let table = aip_core::LookupTable::shipped();
        let seq_node = Node::open("sequencer", &args(&hub, loopback())).await.unwrap();
        let (t2, s2) = (table.clone(), stop(stop_rx.clone()));
        let seq = tokio::spawn(async move {
            aip_sequencer::run(&seq_node, aip_core::forecast::NextPart::Nn(Box::new(t2), aip_core::lookup::Init::MostFrequent), s2).await.unwrap();
            seq_node.close().await.unwrap();
        });
        let layout = aip_cell::CellLayout::default_cell();
        let model = aip_cell::shipped::default_model(&layout).unwrap();
        // a revision on every wrist sample, however little it changes: every sample is a
        // measurement
        let cfg = ExecConfig { mode: Mode::Anticipative, revision_period: 0.0, revision_tolerance: 0.0, ..ExecConfig::default() };
        let exec = Executive::new(cfg, layout, model, table.clone()).unwrap();
        let prim_node = Node::open("primitives", &args(&hub, loopback())).await.unwrap();
        let s3 = stop(stop_rx.clone());
        let prim = tokio::spawn(async move {
            aip_primitives::service::run(&prim_node, exec, s3).await.unwrap();
            prim_node.close().await.unwrap();
        });
        let commands = driver.subscriber(topics::ROBOT_COMMAND).await.unwrap();
        let wrist = driver.publisher(topics::HUMAN_WRIST).await.unwrap();
        let joints = driver.publisher(topics::ROBOT_JOINT_STATE).await.unwrap();
        let status = driver.publisher(topics::ROBOT_STATUS).await.unwrap();
        for s in ["sequencer", "primitives"] {
            loop {
                let r = driver.session.liveliness().get(driver.keys.alive(s)).await.unwrap();
                if r.recv_async().await.is_ok() {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        tokio::time::sleep(Duration::from_millis(500)).await; // the sequencer's first prediction

        let scenario = table.row(19).unwrap()[..handovers].to_vec();
        let mut world = World::new(WorldConfig { fidelity: Fidelity::Kinematic, seed: 1, ..WorldConfig::default() }, scenario).unwrap();
        let (ctx, mut crx) = tokio::sync::mpsc::unbounded_channel::<(RobotCommand, Instant)>();
        tokio::spawn(async move {
            while let Some(c) = commands.recv().await {
                let _ = ctx.send((c, Instant::now()));
            }
        });
        let mut sent: HashMap<u64, Instant> = HashMap::new(); // wrist stamp (ns) -> when published
        let mut latencies: Vec<f64> = vec![];
        let mut offering = false;
        let wall = Instant::now();
        let mut next = Instant::now();
        let mut ticks = 0u64;
        while !world.finished() && wall.elapsed() < Duration::from_secs(600) {
            while let Ok((c, at)) = crx.try_recv() {
                if c.purpose == Purpose::Handover && c.grasp == Some(false) {
                    offering = true;
                    if c.revision > 0
                        && let Some(t0) = sent.remove(&((c.start * 1e9).round() as u64))
                    {
                        latencies.push(at.duration_since(t0).as_secs_f64() * 1e3);
                    }
                } else {
                    offering = false;
                }
                let st = world.command(c);
                status.put(&st).await.unwrap();
            }
            let out = world.step();
            ticks += 1;
            for s in &out.status {
                if s.state == aip_msgs::CommandState::Done {
                    offering = false;
                }
                status.put(s).await.unwrap();
            }
            if ticks.is_multiple_of(10) {
                joints.put(&world.joint_state()).await.unwrap();
            }
            if let Some(w) = &out.wrist {
                if offering {
                    sent.insert((w.stamp * 1e9).round() as u64, Instant::now());
                }
                wrist.put(w).await.unwrap();
                // real time while the robot approaches the hand (a fair load), 20x otherwise
                let scale = if offering { 1.0 } else { 20.0 };
                next = next.max(Instant::now() - Duration::from_millis(20)) + Duration::from_secs_f64(0.01 / scale);
                tokio::time::sleep_until(next.into()).await;
            }
        }
        let _ = stop_tx.send(true);
        let _ = tokio::time::timeout(Duration::from_secs(10), async {
            let _ = seq.await;
            let _ = prim.await;
        })
        .await;
        driver.close().await.unwrap();
        latencies.sort_by(f64::total_cmp);
        if latencies.is_empty() {
            eprintln!("no revision was received: nothing measured");
            std::process::exit(1);
        }
        println!(
            "wrist sample -> re-conditioned handover trajectory at the arm, zenoh loopback, {} samples over {} handovers: p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            latencies.len(),
            handovers,
            percentile(&latencies, 0.5),
            percentile(&latencies, 0.9),
            percentile(&latencies, 0.99),
            latencies[latencies.len() - 1]
        );
    });
}
