//! The sequencer binary over zenoh on loopback.

use std::time::Duration;

use aip_integration_tests::*;
use aip_msgs::{Codec, PredictReply, PredictRequest, Prediction, TaskAction};
use zenoh::bytes::Encoding;

const BIN: &str = env!("CARGO_BIN_EXE_it-sequencer");

fn action(step: u32, label: &str) -> TaskAction {
    TaskAction {
        stamp: step as f64,
        step,
        label: label.into(),
        interaction: if label == "SC" { "screw" } else { "plate" }.into(),
        predicted: None,
    }
}

/// The next prediction that answers a confirmed action. The sequencer also publishes one for the
/// empty history as soon as a cell is served; on a busy machine that one can reach a subscriber
/// declared after the cell's liveliness token, so it is skipped here (no action in these tests
/// empties a history again).
async fn next_prediction(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> (Prediction, String) {
    loop {
        let s = tokio::time::timeout(Duration::from_secs(10), sub.recv_async()).await.expect("a prediction within 10 s").unwrap();
        let enc = s.encoding().to_string();
        let p = aip_node::decode_sample::<Prediction>(&s).unwrap();
        if p.history_len > 0 {
            return (p, enc);
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sequencer_predicts_answers_queries_survives_garbage_and_stops_cleanly() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut svc = Service::start(BIN, &["-m", "peer", "-l", &ep, "--no-multicast-scouting", "--cell", "it1"]);
    let s = client(&ep).await;
    assert!(wait_alive(&s, "aip/it1/alive/sequencer", Duration::from_secs(20)).await, "no liveliness token; log:\n{}", svc.log_text());
    let sub = s.declare_subscriber("aip/it1/sequence/prediction").await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;

    // the first user of the shipped table, one confirmed action at a time (eq. 1 each time)
    put(&s, "aip/it1/task/action", &action(0, "FP"), Codec::Postcard).await;
    let (p, enc) = next_prediction(&sub).await;
    assert_eq!(enc, "application/octet-stream;aip.Prediction/2");
    assert_eq!(p.history_len, 1);
    assert!(p.next.is_some() && p.sequence.len() == 17 && p.distance == Some(0));
    put(&s, "aip/it1/task/action", &action(1, "SP"), Codec::Postcard).await;
    put(&s, "aip/it1/task/action", &action(2, "SC"), Codec::Postcard).await;
    let _ = next_prediction(&sub).await;
    let (p, _) = next_prediction(&sub).await;
    assert_eq!((p.history_len, p.next.as_deref()), (3, Some("SC")));

    // garbage, a wrong schema, an unknown version on task/action: ignored, counted, logged
    s.put("aip/it1/task/action", vec![0xffu8; 7]).encoding(Encoding::from("application/octet-stream;aip.TaskAction/1")).await.unwrap();
    let (b, e) = aip_msgs::encode(&p, Codec::Postcard);
    s.put("aip/it1/task/action", b).encoding(Encoding::from(e.as_str())).await.unwrap();
    s.put("aip/it1/task/action", vec![1u8, 2, 3]).encoding(Encoding::from("application/octet-stream;aip.TaskAction/9")).await.unwrap();
    s.put("aip/it1/task/action", "hello").await.unwrap();
    // the corrected history of the paper's mismatch case: step 1 was SC, not SP
    put(&s, "aip/it1/task/action", &action(1, "SC"), Codec::Json).await;
    let (p, _) = next_prediction(&sub).await;
    assert_eq!(p.history_len, 2, "the correction after the garbage is applied");
    assert!(svc.running());

    // sequence/predict, request / reply
    let (b, e) = aip_msgs::encode(&PredictRequest { history: vec!["FP".into(), "SP".into(), "SC".into()] }, Codec::Postcard);
    let replies =
        s.get("aip/it1/sequence/predict").payload(b).encoding(Encoding::from(e.as_str())).timeout(Duration::from_secs(5)).await.unwrap();
    let r = replies.recv_async().await.unwrap().into_result().unwrap();
    let reply: PredictReply = aip_node::decode_sample(&r).unwrap();
    match reply {
        PredictReply::Ok(p) => assert_eq!((p.next.as_deref(), p.history_len), (Some("SC"), 3)),
        other => panic!("{other:?}"),
    }
    // a bad request gets an error reply, not silence
    let replies = s
        .get("aip/it1/sequence/predict")
        .payload(vec![9u8; 3])
        .encoding(Encoding::from("application/octet-stream;aip.PredictRequest/1"))
        .timeout(Duration::from_secs(5))
        .await
        .unwrap();
    let r = replies.recv_async().await.unwrap().into_result().unwrap();
    assert!(matches!(aip_node::decode_sample::<PredictReply>(&r).unwrap(), PredictReply::Error { .. }));
    let (b, e) = aip_msgs::encode(&PredictRequest { history: vec!["XX".into()] }, Codec::Postcard);
    let replies =
        s.get("aip/it1/sequence/predict").payload(b).encoding(Encoding::from(e.as_str())).timeout(Duration::from_secs(5)).await.unwrap();
    let r = replies.recv_async().await.unwrap().into_result().unwrap();
    match aip_node::decode_sample::<PredictReply>(&r).unwrap() {
        PredictReply::Error { message } => assert!(message.contains("XX"), "{message}"),
        other => panic!("{other:?}"),
    }

    // SIGTERM: a clean exit, the token goes away
    let status = svc.terminate(Duration::from_secs(10)).expect("exits on SIGTERM");
    assert!(status.success(), "exit status {status:?}; log:\n{}", svc.log_text());
    assert!(wait_gone(&s, "aip/it1/alive/sequencer", Duration::from_secs(10)).await);
    let log = svc.log_text();
    assert!(log.contains("ignored a payload") && log.contains("rejected=4"), "rejections are logged and counted:\n{log}");
    s.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_wire_json_predictions_are_plain_json() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let _svc = Service::start(BIN, &["-l", &ep, "--no-multicast-scouting", "--cell", "it2", "--wire", "json"]);
    let s = client(&ep).await;
    assert!(wait_alive(&s, "aip/it2/alive/sequencer", Duration::from_secs(20)).await);
    let sub = s.declare_subscriber("aip/it2/sequence/prediction").await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    put(&s, "aip/it2/task/action", &action(0, "FP"), Codec::Postcard).await;
    let smp = tokio::time::timeout(Duration::from_secs(10), sub.recv_async()).await.unwrap().unwrap();
    assert_eq!(smp.encoding().to_string(), "application/json;aip.Prediction/2");
    let v: serde_json::Value = serde_json::from_slice(&smp.payload().to_bytes()).unwrap();
    assert_eq!(v["history_len"], 1);
    assert!(v["next"].is_string());
    s.close().await.unwrap();
}

#[test]
fn a_python_zenoh_client_receives_predictions() {
    let has_zenoh = std::process::Command::new("python3").args(["-c", "import zenoh"]).status().map(|s| s.success()).unwrap_or(false);
    if !has_zenoh {
        assert!(std::env::var_os("CI").is_none(), "CI must install eclipse-zenoh (see .ci/run)");
        eprintln!("SKIPPED: python3 has no zenoh module (pip install eclipse-zenoh==1.10.2)");
        return;
    }
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let _svc = Service::start(BIN, &["-l", &ep, "--no-multicast-scouting", "--cell", "it3", "--wire", "json"]);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/python/prediction_client.py");
    let out = std::process::Command::new("python3").args([script, &ep, "it3"]).output().unwrap();
    assert!(out.status.success(), "python client: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["encoding"], "application/json;aip.Prediction/2");
    assert_eq!(v["payload"]["history_len"], 1);
    assert_eq!(v["payload"]["sequence"].as_array().unwrap().len(), 17);
}

/// `--learn`: a finished assembly becomes a row of the learned table, which the sequencer
/// predicts from; SIGKILL at any moment of a stream of assemblies never corrupts the file nor
/// loses a row it held; a corrupt line stops the sequencer at start with the file and line.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_learning_table_survives_sigkill_at_any_moment() {
    let dir = std::env::temp_dir().join(format!("aip-it-learn-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("learned.txt");
    let file_s = file.to_str().unwrap().to_string();
    let table = aip_core::LookupTable::shipped();
    let toolbox = aip_core::task::Toolbox::default_toolbox();
    let rows_in = |f: &std::path::Path| -> Vec<Vec<String>> {
        let t = aip_sequencer::learn::LearnedTable::open(f, 17, table.alphabet())
            .unwrap_or_else(|e| panic!("the learned table is corrupt: {e}"));
        let text = std::fs::read_to_string(f).unwrap_or_default();
        let rows: Vec<Vec<String>> = text
            .lines()
            .map(|l| l.split('#').next().unwrap().split_whitespace().map(String::from).collect::<Vec<_>>())
            .filter(|r| !r.is_empty())
            .collect();
        assert_eq!(rows.len(), t.rows());
        for r in &rows {
            toolbox.check_sequence(r).unwrap();
        }
        rows
    };
    let assembly = |u: usize| table.row(u % table.rows()).unwrap();
    let mut held: Vec<Vec<String>> = vec![];
    // a deterministic spread of kill moments over the first 0.4 s of streaming
    for (i, delay_ms) in [0u64, 7, 23, 41, 66, 90, 130, 170, 220, 280, 340, 400].into_iter().enumerate() {
        let port = free_port();
        let ep = format!("tcp/127.0.0.1:{port}");
        let mut svc = Service::start(BIN, &["-m", "peer", "-l", &ep, "--no-multicast-scouting", "--cell", "learn", "--learn", &file_s]);
        let s = client(&ep).await;
        assert!(wait_alive(&s, "aip/learn/alive/sequencer", Duration::from_secs(20)).await, "log:\n{}", svc.log_text());
        let stream = async {
            for u in 0.. {
                for (k, l) in assembly(u + i).iter().enumerate() {
                    put(&s, "aip/learn/task/action", &action(k as u32, l), Codec::Postcard).await;
                }
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
        };
        let _ = tokio::time::timeout(Duration::from_millis(delay_ms), stream).await;
        svc.kill();
        let now = rows_in(&file);
        assert!(now.len() >= held.len() && now[..held.len()] == held[..], "kill {i} after {delay_ms} ms lost rows it held");
        eprintln!("kill {i} after {delay_ms} ms of streaming: {} rows learned", now.len());
        held = now;
        s.close().await.unwrap();
    }
    assert!(!held.is_empty(), "some assemblies were learned");

    // a learned row is predicted from: the learned table alone, one row, predicts it exactly
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let only = dir.join("only.txt");
    std::fs::write(&only, format!("{}\n", assembly(7).join(" "))).unwrap();
    let mut svc = Service::start(
        BIN,
        &["-m", "peer", "-l", &ep, "--no-multicast-scouting", "--cell", "learn2", "--table", only.to_str().unwrap(), "--learn", &file_s],
    );
    let s = client(&ep).await;
    assert!(wait_alive(&s, "aip/learn2/alive/sequencer", Duration::from_secs(20)).await, "log:\n{}", svc.log_text());
    assert!(svc.log_text().contains(&format!("rows={}", held.len())), "{}", svc.log_text());
    svc.terminate(Duration::from_secs(10));
    s.close().await.unwrap();

    // a corrupt line: the sequencer refuses to start, naming the file and the line
    std::fs::write(&file, format!("{}\nFP SP SC\n", assembly(0).join(" "))).unwrap();
    let mut svc = Service::start(BIN, &["-m", "peer", "--no-multicast-scouting", "--cell", "learn3", "--learn", &file_s]);
    let t0 = std::time::Instant::now();
    while svc.running() && t0.elapsed() < Duration::from_secs(20) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(!svc.running(), "a corrupt learned table must stop the sequencer");
    assert!(svc.log_text().contains("learned.txt:2: row has 3 labels"), "{}", svc.log_text());

    // a returning user's prior that is no probability: refused at start, by name
    std::fs::remove_file(&file).unwrap();
    let mut svc =
        Service::start(BIN, &["-m", "peer", "--no-multicast-scouting", "--cell", "learn4", "--learn", &file_s, "--learned-prior", "1.5"]);
    let t0 = std::time::Instant::now();
    while svc.running() && t0.elapsed() < Duration::from_secs(20) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(!svc.running(), "a prior of 1.5 must stop the sequencer");
    assert!(svc.log_text().contains("learned_prior: 1.5 must be a probability in [0, 1]"), "{}", svc.log_text());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--cells`: one sequencer serves several cells on one session, each with its own token,
/// history and queryable; with `--learn`, an assembly one cell finished is predicted from in
/// the other.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_sequencer_serves_several_cells_each_with_its_own_history() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let dir = std::env::temp_dir().join(format!("aip-it-cells-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let learn = dir.join("learned.txt");
    let learn_s = learn.to_string_lossy().into_owned();
    let mut svc =
        Service::start(BIN, &["-l", &ep, "--no-multicast-scouting", "--cells", "mc1,mc2,mc3", "--predictor", "nn", "--learn", &learn_s]);
    let s = client(&ep).await;
    for c in ["mc1", "mc2", "mc3"] {
        assert!(wait_alive(&s, &format!("aip/{c}/alive/sequencer"), Duration::from_secs(20)).await, "{c}: {}", svc.log_text());
    }
    let sub1 = s.declare_subscriber("aip/mc1/sequence/prediction").await.unwrap();
    let sub2 = s.declare_subscriber("aip/mc2/sequence/prediction").await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // a user that is not in the table (user 0 with the first two plates swapped), confirmed in
    // full on mc1: learned
    let novel: Vec<&str> = "FP SP SC SC FP SC SC SP SC SC SC SC BP MP SC SC BP".split(' ').collect();
    let table = aip_core::LookupTable::shipped();
    assert!((0..table.rows()).all(|r| table.row(r).unwrap() != novel), "not a row of the shipped table");
    aip_core::task::Toolbox::default_toolbox().check_sequence(&novel.iter().map(|l| l.to_string()).collect::<Vec<_>>()).unwrap();
    for (k, l) in novel.iter().enumerate() {
        put(&s, "aip/mc1/task/action", &action(k as u32, l), Codec::Postcard).await;
        let (p, _) = next_prediction(&sub1).await;
        assert_eq!(p.history_len as usize, k + 1);
    }
    // mc2's history is its own: one action there gives a prediction for K = 1, not 18
    put(&s, "aip/mc2/task/action", &action(0, "FP"), Codec::Postcard).await;
    let (p, _) = next_prediction(&sub2).await;
    assert_eq!(p.history_len, 1);
    // mc3 answers queries from the table that now holds mc1's assembly: its prefix is predicted
    // by that row at distance 0
    let (b, e) = aip_msgs::encode(&PredictRequest { history: novel[..12].iter().map(|l| l.to_string()).collect() }, Codec::Postcard);
    let replies =
        s.get("aip/mc3/sequence/predict").payload(b).encoding(Encoding::from(e.as_str())).timeout(Duration::from_secs(5)).await.unwrap();
    let r = replies.recv_async().await.unwrap().into_result().unwrap();
    match aip_node::decode_sample::<PredictReply>(&r).unwrap() {
        PredictReply::Ok(p) => {
            assert_eq!(p.distance, Some(0), "{p:?}");
            assert_eq!(p.sequence, novel.iter().map(|l| l.to_string()).collect::<Vec<_>>());
        }
        other => panic!("{other:?}"),
    }
    let text = std::fs::read_to_string(&learn).unwrap();
    assert!(text.contains("cell mc1, assembly 1"), "{text}");
    let status = svc.terminate(Duration::from_secs(10)).expect("exits on SIGTERM");
    assert!(status.success(), "{}", svc.log_text());
    for c in ["mc1", "mc2", "mc3"] {
        assert!(wait_gone(&s, &format!("aip/{c}/alive/sequencer"), Duration::from_secs(10)).await);
    }
    // a cell named twice is refused
    let out = std::process::Command::new(BIN).args(["--cells", "a,b,a", "-l", &format!("tcp/127.0.0.1:{}", free_port())]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("a cell is named twice"));
    let _ = std::fs::remove_dir_all(&dir);
    s.close().await.unwrap();
}
