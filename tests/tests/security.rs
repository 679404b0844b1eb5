//! TLS with mutual authentication and the router's access control, as shipped
//! (deploy/zenoh/router.json5), on loopback: a router with that config, the real arm-sim binary,
//! and clients holding each service's certificate (made by `aip_node::certs`, as `aip certs`
//! does). The compose tests (tests/docker) check the same across containers with the whole cell.

use std::path::{Path, PathBuf};
use std::time::Duration;

use aip_integration_tests::{Service, free_port, put, wait_alive};
use aip_msgs::{Codec, CommandState, Handover, JointTrajectory, Prediction, Purpose, RobotCommand, RobotStatus};
use aip_node::NodeArgs;

const ARM: &str = env!("CARGO_BIN_EXE_it-arm-sim");
const CELL: &str = "sec";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn certs(dir: &Path) {
    let names = aip_node::certs::CELL_NAMES.iter().map(|s| s.to_string()).collect();
    let req = aip_node::certs::Request {
        dir: dir.into(),
        names,
        hosts: vec!["localhost".into(), "127.0.0.1".into()],
        days: 2,
        force: false,
        ca_dir: None,
    };
    aip_node::certs::make(&req).unwrap();
}

/// A folder of the cell's certificates, a free port, and the endpoint a client connects to.
fn setup() -> (tempfile::TempDir, u16, String) {
    let dir = tempfile::tempdir().unwrap();
    certs(dir.path());
    let port = free_port();
    (dir, port, format!("quic/localhost:{port}"))
}

/// The cell's router with the shipped config (deploy/zenoh/router.json5) on loopback.
async fn router(dir: &Path, port: u16) -> zenoh::Session {
    let args = NodeArgs {
        config: Some(repo().join("deploy/zenoh/router.json5")),
        listen: vec![format!("quic/127.0.0.1:{port}")],
        tls: Some(dir.into()),
        ..NodeArgs::default()
    };
    zenoh::open(args.zenoh_config_as("router").unwrap()).await.expect("the shipped router config opens")
}

/// A client of the router at `ep` with the certificate `name` from `dir`.
async fn client_as(dir: &Path, name: &str, ep: &str) -> zenoh::Session {
    let a = NodeArgs {
        mode: Some("client".into()),
        connect: vec![ep.into()],
        no_multicast_scouting: true,
        tls: Some(dir.into()),
        tls_name: Some(name.into()),
        ..NodeArgs::default()
    };
    zenoh::open(a.zenoh_config().unwrap()).await.unwrap_or_else(|e| panic!("{name} connects: {e}"))
}

fn command(id: u64) -> RobotCommand {
    RobotCommand {
        id,
        revision: 0,
        purpose: Purpose::Home,
        step: 0,
        part: String::new(),
        start: 0.0,
        // no points: the arm answers Rejected, which is all this test needs to know it heard it
        trajectory: JointTrajectory { joints: vec![], points: vec![] },
        grasp: None,
    }
}

fn handover(step: u32) -> Handover {
    Handover {
        step,
        label: "FP".into(),
        interaction: "plate".into(),
        requested_at: 1.0,
        delivered_at: 2.0,
        wait_s: 1.0,
        pretriggered: false,
        correct: false,
        true_label: None,
    }
}

/// Every sample on `key` (decoded as `M` when it decodes), collected in the background.
async fn collect<M: aip_msgs::Message + Send + 'static>(
    s: &zenoh::Session,
    key: &str,
) -> (zenoh::pubsub::Subscriber<()>, std::sync::Arc<std::sync::Mutex<Vec<M>>>) {
    let got = std::sync::Arc::new(std::sync::Mutex::new(vec![]));
    let g = got.clone();
    let sub = s
        .declare_subscriber(key)
        .callback(move |sample| {
            if let Ok(m) = aip_node::decode_sample::<M>(&sample) {
                g.lock().unwrap().push(m);
            }
        })
        .await
        .unwrap();
    (sub, got)
}

async fn eventually(what: &str, timeout: Duration, f: impl Fn() -> bool) {
    let t0 = std::time::Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "{what}: not within {timeout:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[test]
fn only_the_executive_commands_the_arm_nobody_connects_without_a_certificate_and_the_recorder_cannot_publish() {
    let (dir, port, ep) = setup();
    let rt = aip_node::runtime(2).unwrap();
    rt.block_on(async {
        let router = router(dir.path(), port).await;
        let d = dir.path().to_string_lossy().to_string();
        let mut arm = Service::start(
            ARM,
            &[
                "-m",
                "client",
                "-e",
                &ep,
                "--tls",
                &d,
                "--tls-name",
                "arm-sim",
                "--cell",
                CELL,
                "--fidelity",
                "kinematic",
                "--time-scale",
                "1",
            ],
        );
        let operator = client_as(dir.path(), "operator", &ep).await;
        assert!(
            wait_alive(&operator, &format!("aip/{CELL}/alive/arm-sim"), Duration::from_secs(30)).await,
            "arm-sim up over TLS: {}",
            arm.log_text()
        );
        let (_s1, statuses) = collect::<RobotStatus>(&operator, &format!("aip/{CELL}/robot/status")).await;
        let (_s2, commands) = collect::<RobotCommand>(&operator, &format!("aip/{CELL}/robot/command")).await;
        let (_s3, handovers) = collect::<Handover>(&operator, &format!("aip/{CELL}/task/handover")).await;
        let (_s4, predictions) = collect::<Prediction>(&operator, &format!("aip/{CELL}/sequence/prediction")).await;
        let (_s5, wrist) = collect::<aip_msgs::WristSample>(&operator, &format!("aip/{CELL}/human/wrist")).await;
        eventually("the operator reads the arm's wrist stream", Duration::from_secs(10), || !wrist.lock().unwrap().is_empty()).await;

        // no certificate: the TLS handshake is refused; plain TCP: nothing listens
        for (what, endpoint, ca) in
            [("TLS without a certificate", ep.as_str(), true), ("plain TCP", &format!("tcp/127.0.0.1:{port}"), false)]
        {
            let mut c = zenoh::Config::default();
            for (k, v) in [
                ("mode", "\"client\"".to_string()),
                ("connect/endpoints", serde_json::to_string(&[endpoint]).unwrap()),
                ("connect/timeout_ms", "2000".into()),
                ("connect/exit_on_failure", "true".into()),
                ("scouting/multicast/enabled", "false".into()),
            ] {
                c.insert_json5(k, &v).unwrap();
            }
            if ca {
                let ca = serde_json::to_string(&aip_node::certs::ca_path(dir.path())).unwrap();
                c.insert_json5("transport/link/tls/root_ca_certificate", &ca).unwrap();
            }
            assert!(zenoh::open(c).await.is_err(), "{what}: a session was opened");
        }

        // who may not command the arm: the sequencer, the recorder, the arm-sim's own identity
        let sequencer = client_as(dir.path(), "sequencer", &ep).await;
        let recorder = client_as(dir.path(), "recorder", &ep).await;
        let imposter_arm = client_as(dir.path(), "arm-sim", &ep).await;
        let key = format!("aip/{CELL}/robot/command");
        put(&sequencer, &key, &command(9001), Codec::Json).await;
        put(&recorder, &key, &command(9002), Codec::Json).await;
        put(&imposter_arm, &key, &command(9003), Codec::Json).await;
        // the recorder publishes nothing, not even a handover or a prediction
        let h = handover(99);
        put(&recorder, &format!("aip/{CELL}/task/handover"), &h, Codec::Json).await;
        put(&recorder, &format!("aip/{CELL}/sequence/prediction"), &Prediction { history_len: 99, ..Prediction::default() }, Codec::Json)
            .await;
        // the sequencer may predict; it may not read the human's wrist
        let (_s6, sequencer_wrist) = collect::<aip_msgs::WristSample>(&sequencer, &format!("aip/{CELL}/human/wrist")).await;
        put(&sequencer, &format!("aip/{CELL}/sequence/prediction"), &Prediction { history_len: 7, ..Prediction::default() }, Codec::Json)
            .await;
        eventually("the sequencer's prediction", Duration::from_secs(5), || predictions.lock().unwrap().iter().any(|p| p.history_len == 7))
            .await;

        // the executive's identity commands the arm, which answers
        let primitives = client_as(dir.path(), "primitives", &ep).await;
        let (_s7, primitives_wrist) = collect::<aip_msgs::WristSample>(&primitives, &format!("aip/{CELL}/human/wrist")).await;
        put(&primitives, &key, &command(9004), Codec::Json).await;
        eventually("the arm's answer to the executive's command", Duration::from_secs(10), || {
            statuses.lock().unwrap().iter().any(|s| s.id == 9004)
        })
        .await;
        eventually("the executive reads the wrist", Duration::from_secs(5), || !primitives_wrist.lock().unwrap().is_empty()).await;
        tokio::time::sleep(Duration::from_secs(1)).await;

        let st = statuses.lock().unwrap().clone();
        assert!(matches!(st.iter().find(|s| s.id == 9004).unwrap().state, CommandState::Rejected { .. }), "{st:?}");
        assert!(st.iter().all(|s| s.id == 9004), "the arm answered a command it must never have seen: {st:?}");
        let ids: Vec<u64> = commands.lock().unwrap().iter().map(|c| c.id).collect();
        assert_eq!(ids, vec![9004], "only the executive's command went through the router");
        assert!(handovers.lock().unwrap().is_empty(), "the recorder published a handover");
        assert!(predictions.lock().unwrap().iter().all(|p| p.history_len != 99), "the recorder published a prediction");
        assert!(sequencer_wrist.lock().unwrap().is_empty(), "the sequencer read the wrist");
        let log = arm.log_text();
        // by the field the arm logs a command's id with: a bare "9003" also matches a timestamp
        // (seen: "10:01:48.639003Z")
        assert!(["id=9001", "id=9002", "id=9003"].iter().all(|id| !log.contains(id)), "{log}");
        assert!(log.contains("id=9004"), "the arm logs the ids it sees: {log}");

        for s in [operator, sequencer, recorder, imposter_arm, primitives] {
            s.close().await.unwrap();
        }
        assert!(arm.terminate(Duration::from_secs(10)).is_some_and(|s| s.success()), "{}", arm.log_text());
        router.close().await.unwrap();
    });
}

#[test]
fn durable_topics_recover_through_the_access_control() {
    // zenoh-ext's advanced publishers and subscribers use KEY/@adv/** (cache queryables,
    // liveliness tokens): the shipped rules let exactly the services through that need it
    let (dir, port, ep) = setup();
    let rt = aip_node::runtime(2).unwrap();
    rt.block_on(async {
        let router = router(dir.path(), port).await;
        let node = || NodeArgs {
            mode: Some("client".into()),
            connect: vec![ep.clone()],
            no_multicast_scouting: true,
            cell: CELL.into(),
            tls: Some(dir.path().into()),
            wire: Codec::Json,
            ..NodeArgs::default()
        };
        let primitives = aip_node::Node::open("primitives", &node()).await.unwrap();
        let handovers = primitives.publisher(aip_msgs::topics::TASK_HANDOVER).await.unwrap();
        for step in 0..3 {
            handovers.put(&handover(step)).await.unwrap();
        }
        // a recorder that starts afterwards gets them from the executive's cache
        let recorder = aip_node::Node::open("recorder", &node()).await.unwrap();
        let history = aip_node::subscribe(&recorder.session, &recorder.keys.task_handover(), true, true).await.unwrap();
        let mut steps = vec![];
        while steps.len() < 3 {
            let s = tokio::time::timeout(Duration::from_secs(10), history.recv_async())
                .await
                .expect("the cached handovers within 10 s")
                .unwrap();
            steps.push(aip_node::decode_sample::<Handover>(&s).unwrap().step);
        }
        assert_eq!(steps, vec![0, 1, 2]);
        // and the sequencer reads the executive's actions durably
        let sequencer = aip_node::Node::open("sequencer", &node()).await.unwrap();
        let actions = sequencer.subscriber(aip_msgs::topics::TASK_ACTION).await.unwrap();
        let action_pub = primitives.publisher(aip_msgs::topics::TASK_ACTION).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let a = aip_msgs::TaskAction { stamp: 1.0, step: 0, label: "FP".into(), interaction: "plate".into(), predicted: None };
        action_pub.put(&a).await.unwrap();
        let got = tokio::time::timeout(Duration::from_secs(10), actions.recv()).await.expect("the action within 10 s");
        assert_eq!(got, Some(a));
        drop((history, actions, action_pub, handovers));
        for n in [primitives, recorder, sequencer] {
            n.close().await.unwrap();
        }
        router.close().await.unwrap();
    });
}

#[test]
fn the_whole_cell_runs_over_quic_with_the_access_control_and_its_links_hold() {
    // the four service binaries, each with its own certificate, through the shipped router
    // config: the assembly goes on, and no link drops (zenoh's tls/ link dropped every second or
    // two under this traffic, zenoh#2557; docs/deploy.md)
    let (dir, port, ep) = setup();
    let rt = aip_node::runtime(2).unwrap();
    rt.block_on(async {
        let router = router(dir.path(), port).await;
        let d = dir.path().to_string_lossy().to_string();
        let rec = dir.path().join("cell.mcap").to_string_lossy().to_string();
        let args = |extra: &[&str]| {
            let mut v = vec!["-m", "client", "-e", &ep, "--tls", &d, "--cell", CELL];
            v.extend_from_slice(extra);
            v.iter().map(|s| s.to_string()).collect::<Vec<_>>()
        };
        let start = |bin: &str, a: Vec<String>| Service::start(bin, &a.iter().map(|s| s.as_str()).collect::<Vec<_>>());
        let mut procs = vec![
            start(env!("CARGO_BIN_EXE_it-sequencer"), args(&[])),
            start(env!("CARGO_BIN_EXE_it-primitives"), args(&[])),
            start(env!("CARGO_BIN_EXE_it-recorder"), args(&["-o", &rec])),
        ];
        let operator = client_as(dir.path(), "operator", &ep).await;
        for s in ["sequencer", "primitives", "recorder"] {
            assert!(wait_alive(&operator, &format!("aip/{CELL}/alive/{s}"), Duration::from_secs(30)).await, "{s} up");
        }
        let (_h, handovers) = collect::<Handover>(&operator, &format!("aip/{CELL}/task/handover")).await;
        procs.push(start(ARM, args(&["--fidelity", "kinematic", "--time-scale", "4", "--sequence", "FP SP SC SC"])));
        eventually("two handovers", Duration::from_secs(120), || handovers.lock().unwrap().len() >= 2).await;
        let primitives = procs[1].log_text();
        assert!(
            !primitives.contains("the sequencer is gone"),
            "the sequencer's token flapped: {}",
            aip_integration_tests::tail_lines(&primitives, 20)
        );
        assert!(
            handovers.lock().unwrap().iter().take(2).all(|h| h.pretriggered),
            "anticipated with the sequencer: {:?}",
            handovers.lock().unwrap()
        );
        operator.close().await.unwrap();
        for p in procs.iter_mut().rev() {
            assert!(p.terminate(Duration::from_secs(15)).is_some_and(|s| s.success()), "{}", p.log_text());
        }
        let recorded = aip_recorder::read(std::path::Path::new(&rec)).unwrap();
        assert!(recorded.iter().any(|m| m.key.ends_with("/task/handover")), "the recorder recorded through the access control");
        router.close().await.unwrap();
    });
}

/// Who publishes each key (`docs/formats.md`'s table, "from"): the certificate name's subject
/// in deploy/zenoh/router.json5. A new key must be added here, and so to the access control.
fn publisher_of(t: aip_msgs::Topic) -> &'static str {
    use aip_msgs::Topic::*;
    match t {
        Clock | HumanWrist | RobotJointState | RobotStatus | SimEvent | SimScene => "arm_sim",
        RobotCommand
        | TaskAction
        | PrimitivesRecognition
        | TaskHandover
        | PrimitivesHandoverPoint
        | PrimitivesCaughtUp
        | PrimitivesDecision
        | PrimitivesEvent
        | VizTransforms
        | VizScene
        | VizHandoverPath
        | VizLog => "primitives",
        SequencePrediction | SequencePredict => "sequencer",
    }
}

/// The shipped access control lets each key's publisher put it (or, for `sequence/predict`,
/// answer it), lets a durable key's publisher announce and serve its cache, and lets the
/// recorder read every key and ask for every durable cache. Read from the config itself (no
/// network), so a key added to `aip_msgs::Topic` without its rules fails here, not in a cell.
#[test]
fn the_shipped_access_control_allows_every_key_to_its_publisher_and_the_recorder() {
    let path = repo().join("deploy/zenoh/router.json5");
    let cfg = zenoh::Config::from_file(&path).expect("the shipped router config parses");
    let acl: serde_json::Value = serde_json::from_str(&cfg.get_json("access_control").unwrap()).unwrap();
    assert_eq!(acl["enabled"], true, "{acl}");
    assert_eq!(acl["default_permission"], "deny", "{acl}");
    let strings = |v: &serde_json::Value| -> Vec<String> {
        v.as_array().unwrap_or(&vec![]).iter().filter_map(|s| s.as_str().map(String::from)).collect()
    };
    // every key expression the subject may send as `message` into the router
    let allowed = |subject: &str, message: &str| -> Vec<String> {
        let rules: Vec<String> = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| strings(&p["subjects"]).iter().any(|s| s == subject))
            .flat_map(|p| strings(&p["rules"]))
            .collect();
        acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| rules.iter().any(|id| r["id"] == id.as_str()))
            .filter(|r| r["permission"] == "allow" && strings(&r["flows"]).iter().any(|f| f == "ingress"))
            .filter(|r| strings(&r["messages"]).iter().any(|m| m == message))
            .flat_map(|r| strings(&r["key_exprs"]))
            .collect()
    };
    let covers = |subject: &str, message: &str, key: &str| -> bool {
        let k = zenoh::key_expr::KeyExpr::try_from(key.to_string()).unwrap();
        allowed(subject, message).iter().any(|e| zenoh::key_expr::KeyExpr::try_from(e.clone()).unwrap().includes(&k))
    };
    let keys = aip_msgs::Keys::new(CELL).unwrap();
    let mut missing = vec![];
    for t in aip_msgs::Topic::ALL {
        let (key, by) = (keys.key(t), publisher_of(t));
        let adv = format!("{key}/@adv/pub/1a2b/3/_");
        let mut need = vec![];
        if t == aip_msgs::Topic::SequencePredict {
            need.extend([(by, "declare_queryable", key.clone()), (by, "reply", key.clone()), ("primitives", "query", key.clone())]);
        } else {
            need.extend([(by, "put", key.clone()), ("recorder", "declare_subscriber", key.clone())]);
        }
        if t.is_durable() {
            need.extend([
                (by, "liveliness_token", adv.clone()),
                (by, "declare_queryable", adv.clone()),
                ("recorder", "declare_subscriber", adv.clone()),
                ("recorder", "query", adv.clone()),
            ]);
        }
        for (who, what, k) in need {
            if !covers(who, what, &k) {
                missing.push(format!("{who} may not {what} {k}"));
            }
        }
    }
    assert!(missing.is_empty(), "deploy/zenoh/router.json5 lacks:\n{}", missing.join("\n"));
    // and it is not allow-all: the recorder may not put, nor the arm command itself
    assert!(!covers("recorder", "put", &keys.key(aip_msgs::Topic::TaskHandover)));
    assert!(!covers("arm_sim", "put", &keys.key(aip_msgs::Topic::RobotCommand)));
}
