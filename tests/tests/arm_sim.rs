//! The arm-sim binary over zenoh on loopback: its streams, command execution and rejection,
//! garbage on its command key, clean shutdown.

use std::time::Duration;

use aip_cell::motions::{Move, motion};
use aip_cell::{CellLayout, HOME};
use aip_integration_tests::*;
use aip_msgs::{Clock, Codec, CommandState, JointState, Purpose, RobotStatus, WristSample};
use zenoh::bytes::Encoding;

const BIN: &str = env!("CARGO_BIN_EXE_it-arm-sim");

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arm_sim_streams_executes_rejects_and_stops_cleanly() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut svc = Service::start(
        BIN,
        &["-l", &ep, "--no-multicast-scouting", "--cell", "as1", "--fidelity", "kinematic", "--time-scale", "5", "--sequence", "FP"],
    );
    let s = client(&ep).await;
    assert!(wait_alive(&s, "aip/as1/alive/arm-sim", Duration::from_secs(20)).await, "no token; log:\n{}", svc.log_text());
    // the streams go into rings (the oldest dropped): a full FIFO of a stream this test reads
    // only now and then would hold up the session's other subscribers (the statuses)
    let ring = || zenoh::handlers::RingChannel::new(64);
    let wrist = s.declare_subscriber("aip/as1/human/wrist").with(ring()).await.unwrap();
    let joints = s.declare_subscriber("aip/as1/robot/joint_state").with(ring()).await.unwrap();
    let clock = s.declare_subscriber("aip/as1/clock").with(ring()).await.unwrap();
    let status = s.declare_subscriber("aip/as1/robot/status").await.unwrap();

    // the streams: wrist at 100 Hz of cell time, joint states with every joint, the clock
    let mut w: Vec<WristSample> = vec![];
    while w.len() < 50 {
        let smp = tokio::time::timeout(Duration::from_secs(10), wrist.recv_async()).await.expect("wrist samples").unwrap();
        w.push(aip_node::decode_sample(&smp).unwrap());
    }
    let gaps: Vec<f64> = w.windows(2).filter(|p| p[1].seq == p[0].seq + 1).map(|p| p[1].stamp - p[0].stamp).collect();
    assert!(gaps.len() > 40 && gaps.iter().all(|g| (g - 0.01).abs() < 1e-6), "100 Hz of cell time: {gaps:?}");
    let js: JointState =
        aip_node::decode_sample(&tokio::time::timeout(Duration::from_secs(10), joints.recv_async()).await.unwrap().unwrap()).unwrap();
    assert_eq!(js.names.len(), 18);
    let c: Clock =
        aip_node::decode_sample(&tokio::time::timeout(Duration::from_secs(10), clock.recv_async()).await.unwrap().unwrap()).unwrap();
    assert_eq!(c.time_scale, 5.0);

    let layout = CellLayout::default_cell();
    let q_arm: Vec<f64> = js.q[..7].to_vec();
    for (a, b) in q_arm.iter().zip(HOME) {
        assert!((a - b).abs() < 1e-9, "starts at rest");
    }
    // garbage on the command key: ignored
    s.put("aip/as1/robot/command", vec![0u8; 5]).encoding(Encoding::from("application/octet-stream;aip.RobotCommand/1")).await.unwrap();
    s.put("aip/as1/robot/command", "nonsense").await.unwrap();
    // a NaN command: rejected with the reason
    let pre = layout.pregrasp("plate").unwrap();
    let mut bad =
        motion(&layout, Move { id: 7, purpose: Purpose::PreGrasp, step: 0, part: "FP", start: c.t, grasp: Some(false) }, &HOME, &pre, 2.0);
    bad.trajectory.points[3].q[2] = f64::NAN;
    put(&s, "aip/as1/robot/command", &bad, Codec::Postcard).await;
    let st = next_status(&status, 7).await;
    match st.state {
        CommandState::Rejected { reason } => assert!(reason.contains("NaN") && reason.contains("lwr_a3"), "{reason}"),
        other => panic!("{other:?}"),
    }
    // too many points: refused with the limit named, not stored
    let mut long = bad.clone();
    long.id = 9;
    let last = long.trajectory.points.last().unwrap().clone();
    let n = aip_cell::trajectory::MAX_POINTS + 1;
    long.trajectory.points = (0..n).map(|k| aip_msgs::TrajectoryPoint { t: k as f64 * 1e-3, q: last.q.clone(), qdot: vec![] }).collect();
    put(&s, "aip/as1/robot/command", &long, Codec::Postcard).await;
    match next_status(&status, 9).await.state {
        CommandState::Rejected { reason } => assert!(reason.contains("100001 points: at most 100000"), "{reason}"),
        other => panic!("{other:?}"),
    }
    // a payload over the 16 MiB limit (10^6 points, sent with blocking congestion control so
    // that zenoh delivers it): refused before it is parsed, counted; the arm goes on
    long.id = 10;
    long.trajectory.points =
        (0..1_000_000).map(|k| aip_msgs::TrajectoryPoint { t: k as f64 * 1e-3, q: last.q.clone(), qdot: vec![] }).collect();
    let (bytes, enc) = aip_msgs::encode(&long, Codec::Postcard);
    assert!(bytes.len() > aip_msgs::codec::MAX_PAYLOAD_BYTES);
    s.put("aip/as1/robot/command", bytes)
        .encoding(Encoding::from(enc.as_str()))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    drop(long);
    // a good one, starting just after the current cell time (the newest clock sample:
    // trajectories are stamped in cell time, and one that says the arm should already be
    // elsewhere is refused; the clock sample read behind the 16 MiB payload above was 0.3 s of
    // cell time old on a loaded CI machine, so the start is half a second ahead, where the arm
    // still holds HOME): accepted, progress, done, and the arm is there
    while let Ok(Some(_)) = clock.try_recv() {}
    let now: Clock = aip_node::decode_sample(&clock.recv_async().await.unwrap()).unwrap();
    let start = now.t + 0.5;
    let good =
        motion(&layout, Move { id: 8, purpose: Purpose::PreGrasp, step: 0, part: "FP", start, grasp: Some(false) }, &HOME, &pre, 2.0);
    put(&s, "aip/as1/robot/command", &good, Codec::Json).await;
    assert_eq!(next_status(&status, 8).await.state, CommandState::Accepted);
    loop {
        let st = next_status(&status, 8).await;
        if st.state == CommandState::Done {
            break;
        }
        assert!(matches!(st.state, CommandState::Progress { .. }), "{:?}", st.state);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let js: JointState = loop {
        let j: JointState = aip_node::decode_sample(&joints.recv_async().await.unwrap()).unwrap();
        if j.stamp > start + 2.0 {
            break j;
        }
    };
    for (a, b) in js.q[..7].iter().zip(&pre) {
        assert!((a - b).abs() < 1e-9, "at the pre-grasp");
    }
    assert!(svc.running());
    let status_code = svc.terminate(Duration::from_secs(10)).expect("exits on SIGTERM");
    assert!(status_code.success(), "{status_code:?}\n{}", svc.log_text());
    let log = svc.log_text();
    assert!(log.contains("rejected=3"), "garbage and the huge payload counted:\n{log}");
    assert!(log.contains("over the limit of 16777216 bytes"), "the huge payload named:\n{log}");
    s.close().await.unwrap();
}

async fn next_status(sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>, id: u64) -> RobotStatus {
    loop {
        let smp = tokio::time::timeout(Duration::from_secs(30), sub.recv_async()).await.expect("a status within 30 s").unwrap();
        let st: RobotStatus = aip_node::decode_sample(&smp).unwrap();
        if st.id == id {
            return st;
        }
    }
}

/// An empty scenario (`--sequence ""`, `AIP_SIM_SEQUENCE=""`) is a clear error at start, never
/// a panic (it was an index out of bounds at the first request).
#[test]
fn an_empty_scenario_is_a_clear_error_not_a_panic() {
    for (flag, env) in [(true, None), (false, Some(""))] {
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let mut cmd = std::process::Command::new(BIN);
        cmd.args(["-l", &ep, "--no-multicast-scouting", "--cell", "empty", "--fidelity", "kinematic"]);
        if flag {
            cmd.args(["--sequence", ""]);
        }
        if let Some(v) = env {
            cmd.env("AIP_SIM_SEQUENCE", v);
        }
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{err}");
        assert!(err.contains("the sequence has no labels") && !err.contains("panicked"), "{err}");
    }
}
