use aip_msgs::*;
use proptest::prelude::*;

fn samples() -> (Prediction, RobotCommand, Handover, Recognition) {
    let p = Prediction {
        stamp: 12.5,
        history_len: 3,
        next: Some("SC".into()),
        sequence: "FP SP SC SC".split(' ').map(String::from).collect(),
        row: Some(0),
        distance: Some(0),
        confidence: Some(1.0),
        predictor: "forecast".into(),
        labels: vec![Probability { name: "SC".into(), p: 0.8 }, Probability { name: "FP".into(), p: 0.2 }],
        types: vec![Probability { name: "plate".into(), p: 0.2 }, Probability { name: "screw".into(), p: 0.8 }],
    };
    let c = RobotCommand {
        id: 7,
        revision: 2,
        purpose: Purpose::Handover,
        step: 4,
        part: "FP".into(),
        start: 30.0,
        trajectory: JointTrajectory {
            joints: vec!["j1".into(), "j2".into()],
            points: vec![
                TrajectoryPoint { t: 0.0, q: vec![0.1, 0.2], qdot: vec![] },
                TrajectoryPoint { t: 1.0, q: vec![0.3, 0.4], qdot: vec![0.0, 0.0] },
            ],
        },
        grasp: Some(false),
    };
    let h = Handover {
        step: 4,
        label: "FP".into(),
        interaction: "plate".into(),
        requested_at: 10.0,
        delivered_at: 27.0,
        wait_s: 17.0,
        pretriggered: true,
        correct: true,
        true_label: None,
    };
    let r = Recognition {
        stamp: 1.0,
        step: 2,
        observed_fraction: 0.3,
        samples: 30,
        scores: vec![InteractionScore {
            name: "plate".into(),
            posterior: 0.9,
            log_likelihood: -3.0,
            duration_s: Some(1.6),
            duration_std_s: Some(0.1),
            phase: Some(0.31),
            onset_s: Some(0.52),
            onset_std_s: Some(0.01),
        }],
        phase: Some(0.31),
        onset: Some(0.5),
    };
    (p, c, h, r)
}

#[test]
fn every_type_round_trips_in_both_codecs() {
    let (p, c, h, r) = samples();
    for codec in [Codec::Postcard, Codec::Json] {
        let (b, e) = encode(&p, codec);
        assert_eq!(decode::<Prediction>(&e, &b).unwrap(), p);
        let (b, e) = encode(&c, codec);
        assert_eq!(decode::<RobotCommand>(&e, &b).unwrap(), c);
        let (b, e) = encode(&h, codec);
        assert_eq!(decode::<Handover>(&e, &b).unwrap(), h);
        let (b, e) = encode(&r, codec);
        assert_eq!(decode::<Recognition>(&e, &b).unwrap(), r);
        let s = RobotStatus { stamp: 1.0, id: 3, revision: 0, state: CommandState::Rejected { reason: "q3 beyond its limit".into() } };
        let (b, e) = encode(&s, codec);
        assert_eq!(decode::<RobotStatus>(&e, &b).unwrap(), s);
        let rep = PredictReply::Error { message: "bad".into() };
        let (b, e) = encode(&rep, codec);
        assert_eq!(decode::<PredictReply>(&e, &b).unwrap(), rep);
    }
}

#[test]
fn the_encoding_names_codec_schema_and_version() {
    let (p, ..) = samples();
    let (_, e) = encode(&p, Codec::Postcard);
    assert_eq!(e, "application/octet-stream;aip.Prediction/2");
    let (b, e) = encode(&p, Codec::Json);
    assert_eq!(e, "application/json;aip.Prediction/2");
    let v: serde_json::Value = serde_json::from_slice(&b).unwrap();
    assert_eq!(v["next"], "SC");
    assert_eq!(codec::schema_of::<Handover>(), "aip.Handover/1");
    for t in Topic::ALL {
        let viz = t.suffix().starts_with(aip_msgs::keys::VIZ_PREFIX);
        assert_eq!(t.schema().starts_with("foxglove."), viz, "{}: viz/* keys carry Foxglove's schemas, the rest aip's", t.schema());
        assert!(viz || t.schema().starts_with("aip."), "{}", t.schema());
    }
    // Foxglove's schemas are always JSON, whatever the node's wire format
    let (b, e) = encode(
        &aip_msgs::foxglove::Log {
            timestamp: aip_msgs::foxglove::Time { sec: 1, nsec: 2 },
            level: 2,
            message: "m".into(),
            name: "aip".into(),
            file: String::new(),
            line: 0,
        },
        Codec::Postcard,
    );
    assert_eq!(e, "application/json;foxglove.Log/1");
    let v: serde_json::Value = serde_json::from_slice(&b).unwrap();
    assert_eq!(v["timestamp"]["nsec"], 2);
    // a postcard payload claiming a Foxglove schema is a typed error, not a panic
    assert!(matches!(
        decode::<aip_msgs::foxglove::Log>("application/octet-stream;foxglove.Log/1", &[1, 2, 3]),
        Err(DecodeError::Malformed { .. })
    ));
    assert!(matches!(decode::<aip_msgs::foxglove::Log>("application/json;foxglove./1", &b), Err(DecodeError::UnknownEncoding(_))));
}

#[test]
fn wrong_type_unknown_version_and_garbage_are_typed_errors() {
    let (p, ..) = samples();
    let (b, e) = encode(&p, Codec::Postcard);
    assert_eq!(
        decode::<Handover>(&e, &b).unwrap_err(),
        DecodeError::WrongSchema { expected: "aip.Handover", found: "aip.Prediction/2".into() }
    );
    assert_eq!(
        decode::<Prediction>("application/octet-stream;aip.Prediction/3", &b).unwrap_err(),
        DecodeError::UnknownVersion { schema: "aip.Prediction".into(), found: 3, supported: 2 }
    );
    assert!(matches!(decode::<Prediction>("text/plain;aip.Prediction/2", &b), Err(DecodeError::UnknownEncoding(_))));
    assert!(matches!(decode::<Prediction>("application/octet-stream", &b), Err(DecodeError::UnknownEncoding(_))));
    assert!(matches!(decode::<Prediction>(&e, &[0xff; 3]), Err(DecodeError::Malformed { .. })));
    let mut longer = b.clone();
    longer.push(0);
    let err = decode::<Prediction>(&e, &longer).unwrap_err();
    assert!(err.to_string().contains("1 trailing bytes"), "{err}");
    assert!(matches!(decode::<Prediction>("application/json;aip.Prediction/1", b"{\"next\":1}"), Err(DecodeError::Malformed { .. })));
}

/// A NaN or an infinity decodes from postcard's bits but is refused, by field; JSON's `null`
/// for one is refused by the parser; a payload over the limit is refused before parsing.
#[test]
fn non_finite_numbers_and_huge_payloads_are_refused_by_name() {
    let w = WristSample { stamp: 0.5, seq: 1, position: [0.0, f64::INFINITY, 0.0] };
    let (b, e) = encode(&w, Codec::Postcard);
    let err = decode::<WristSample>(&e, &b).unwrap_err().to_string();
    assert!(err.contains("position[1] is inf"), "{err}");
    let err = decode_to_json(&e, &b).unwrap_err().to_string();
    assert!(err.contains("position[1] is inf"), "aip watch and the recorder say why: {err}");
    let json = br#"{"stamp":0.5,"seq":1,"position":[0.0,null,0.0]}"#;
    assert!(matches!(decode::<WristSample>("application/json;aip.WristSample/1", json), Err(DecodeError::Malformed { .. })));
    // a robot command is left to the arm, which answers Rejected naming the point and joint;
    // its JSON form (the recorder's, aip watch's) is still refused
    let point = TrajectoryPoint { t: 0.0, q: vec![f64::NAN], qdot: vec![] };
    let cmd = RobotCommand {
        id: 1,
        revision: 0,
        purpose: Purpose::Home,
        step: 0,
        part: "FP".into(),
        start: 0.0,
        trajectory: JointTrajectory { joints: vec!["j".into()], points: vec![point] },
        grasp: None,
    };
    let (b, e) = encode(&cmd, Codec::Postcard);
    assert!(decode::<RobotCommand>(&e, &b).unwrap().trajectory.points[0].q[0].is_nan());
    let err = decode_to_json(&e, &b).unwrap_err().to_string();
    assert!(err.contains("trajectory.points[0].q[0] is NaN"), "{err}");
    let huge = vec![0u8; codec::MAX_PAYLOAD_BYTES + 1];
    assert_eq!(
        decode::<RobotCommand>("application/octet-stream;aip.RobotCommand/1", &huge).unwrap_err(),
        DecodeError::TooLarge { schema: "aip.RobotCommand".into(), bytes: codec::MAX_PAYLOAD_BYTES + 1, max: codec::MAX_PAYLOAD_BYTES }
    );
}

#[test]
fn any_payload_decodes_to_json_by_its_encoding() {
    let (_, c, ..) = samples();
    let (b, e) = encode(&c, Codec::Postcard);
    let v = decode_to_json(&e, &b).unwrap();
    assert_eq!(v["purpose"], "handover");
    assert_eq!(v["trajectory"]["points"][1]["q"][1], 0.4);
    assert!(decode_to_json("application/octet-stream;aip.Nothing/1", &b).is_err());
}

fn encodings() -> Vec<String> {
    let mut v = vec![];
    macro_rules! all {
        ($($t:ty),*) => { $( for c in [Codec::Postcard, Codec::Json] { v.push(WireEncoding::of::<$t>(c).to_string()); } )* };
    }
    aip_msgs::for_each_message!(all);
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Random bytes under every type's encoding, and random encodings: an Ok or a typed error,
    /// never a panic.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256), idx in 0usize..22, enc in ".{0,60}") {
        let encs = encodings();
        let e = &encs[idx % encs.len()];
        let _ = decode_to_json(e, &bytes);
        let _ = decode::<Prediction>(e, &bytes);
        let _ = decode::<RobotCommand>(e, &bytes);
        let _ = decode::<JointState>(e, &bytes);
        let _ = decode_to_json(&enc, &bytes);
    }

    /// Every truncation of a valid payload is an error, not a panic.
    #[test]
    fn truncated_payloads_are_errors(cut in 0usize..200) {
        let (_, c, ..) = samples();
        let (b, e) = encode(&c, Codec::Postcard);
        if cut < b.len() {
            prop_assert!(decode::<RobotCommand>(&e, &b[..cut]).is_err());
        }
    }
}

#[test]
fn every_topic_has_a_json_schema_and_a_known_version() {
    for t in Topic::ALL {
        let text = aip_msgs::json_schema(t.schema()).unwrap_or_else(|| panic!("no JSON Schema for {}", t.schema()));
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        if t.schema().starts_with("foxglove.") {
            // Foxglove's own published schema, titled with the schema name
            assert_eq!(v["title"], t.schema());
            assert_eq!(aip_msgs::schema_version(t.schema()), Some(1));
            continue;
        }
        assert_eq!(v["$schema"], "https://json-schema.org/draft/2020-12/schema", "{}", t.schema());
        assert!(v["properties"].is_object() || v["oneOf"].is_array(), "{}: {v}", t.schema());
        let want = match t.schema() {
            "aip.Recognition" => 3,
            "aip.Prediction" | "aip.RobotCommand" | "aip.SimEvent" => 2,
            _ => 1,
        };
        assert_eq!(aip_msgs::schema_version(t.schema()), Some(want), "{}", t.schema());
        // every version from 1 to the current one is read, the next one is not
        for v in 1..=want {
            assert!(aip_msgs::reads_version(t.schema(), v), "{} reads /{v}", t.schema());
        }
        assert!(!aip_msgs::reads_version(t.schema(), want + 1) && !aip_msgs::reads_version(t.schema(), 0), "{}", t.schema());
    }
    assert_eq!(aip_msgs::json_schema("aip.Nothing"), None);
    assert!(!aip_msgs::reads_version("aip.Nothing", 1));
    // a schema names the fields of its type
    let h: serde_json::Value = serde_json::from_str(&aip_msgs::json_schema("aip.Handover").unwrap()).unwrap();
    for f in ["step", "label", "requested_at", "delivered_at", "wait_s", "pretriggered", "correct"] {
        assert!(h["properties"][f].is_object(), "{f}");
    }
}

/// A version 1 recognition (before phase estimation) and a version 2 one (before onsets), as
/// old senders put them, are still read in both codecs, the fields they lack `None`; version 4
/// is not.
#[test]
fn versions_1_and_2_of_a_recognition_are_still_read() {
    #[derive(serde::Serialize)]
    struct ScoreV1 {
        name: String,
        posterior: f64,
        log_likelihood: f64,
    }
    #[derive(serde::Serialize)]
    struct V1 {
        stamp: f64,
        step: u32,
        observed_fraction: f64,
        samples: u32,
        scores: Vec<ScoreV1>,
    }
    let v1 = V1 {
        stamp: 2.0,
        step: 1,
        observed_fraction: 0.4,
        samples: 12,
        scores: vec![ScoreV1 { name: "screw".into(), posterior: 0.7, log_likelihood: -5.0 }],
    };
    for (codec, mime) in [(Codec::Postcard, "application/octet-stream"), (Codec::Json, "application/json")] {
        let bytes = aip_msgs::codec::encode_bytes(&v1, codec);
        let r: Recognition = decode(&format!("{mime};aip.Recognition/1"), &bytes).unwrap();
        assert_eq!((r.stamp, r.step, r.samples, r.phase), (2.0, 1, 12, None));
        assert_eq!(r.scores[0].name, "screw");
        assert_eq!((r.scores[0].duration_s, r.scores[0].phase), (None, None));
        let e = decode::<Recognition>(&format!("{mime};aip.Recognition/4"), &bytes).unwrap_err();
        assert!(e.to_string().contains('4'), "{e}");
        // a version 1 encoding with garbage is a clear error naming version 1
        let e = decode::<Recognition>(&format!("{mime};aip.Recognition/1"), b"\xff\xff").unwrap_err();
        assert!(matches!(e, aip_msgs::DecodeError::Malformed { version: 1, .. }), "{e:?}");
    }
    #[derive(serde::Serialize)]
    struct ScoreV2 {
        name: String,
        posterior: f64,
        log_likelihood: f64,
        duration_s: Option<f64>,
        duration_std_s: Option<f64>,
        phase: Option<f64>,
    }
    #[derive(serde::Serialize)]
    struct V2 {
        stamp: f64,
        step: u32,
        observed_fraction: f64,
        samples: u32,
        scores: Vec<ScoreV2>,
        phase: Option<f64>,
    }
    let score = ScoreV2 {
        name: "plate".into(),
        posterior: 0.6,
        log_likelihood: -4.0,
        duration_s: Some(1.5),
        duration_std_s: Some(0.2),
        phase: Some(0.35),
    };
    let v2 = V2 { stamp: 3.0, step: 4, observed_fraction: 0.35, samples: 20, scores: vec![score], phase: Some(0.35) };
    for (codec, mime) in [(Codec::Postcard, "application/octet-stream"), (Codec::Json, "application/json")] {
        let bytes = aip_msgs::codec::encode_bytes(&v2, codec);
        let r: Recognition = decode(&format!("{mime};aip.Recognition/2"), &bytes).unwrap();
        assert_eq!((r.stamp, r.step, r.samples, r.phase, r.onset), (3.0, 4, 20, Some(0.35), None));
        let s = &r.scores[0];
        assert_eq!((s.name.as_str(), s.duration_s, s.duration_std_s, s.phase), ("plate", Some(1.5), Some(0.2), Some(0.35)));
        assert_eq!((s.onset_s, s.onset_std_s), (None, None));
        let e = decode::<Recognition>(&format!("{mime};aip.Recognition/2"), b"\xff\xff").unwrap_err();
        assert!(matches!(e, aip_msgs::DecodeError::Malformed { version: 2, .. }), "{e:?}");
    }
    // version 3 as this build writes it: every field back
    let (_, _, _, r) = samples();
    for codec in [Codec::Postcard, Codec::Json] {
        let (b, e) = aip_msgs::encode(&r, codec);
        assert!(e.ends_with("aip.Recognition/3"), "{e}");
        assert_eq!(decode::<Recognition>(&e, &b).unwrap(), r);
    }
}

/// A version 1 prediction (eq. 1 only), as an old sequencer puts it, is still read in both
/// codecs, with no predictor named and no distribution; version 3 is not.
#[test]
fn a_version_1_prediction_is_still_read() {
    #[derive(serde::Serialize)]
    struct V1 {
        stamp: f64,
        history_len: u32,
        next: Option<String>,
        sequence: Vec<String>,
        row: Option<u64>,
        distance: Option<u64>,
        confidence: Option<f64>,
    }
    let v1 = V1 {
        stamp: 3.0,
        history_len: 2,
        next: Some("SC".into()),
        sequence: vec!["FP".into(), "SP".into(), "SC".into()],
        row: Some(4),
        distance: Some(1),
        confidence: Some(0.5),
    };
    for (codec, mime) in [(Codec::Postcard, "application/octet-stream"), (Codec::Json, "application/json")] {
        let bytes = aip_msgs::codec::encode_bytes(&v1, codec);
        let p: Prediction = decode(&format!("{mime};aip.Prediction/1"), &bytes).unwrap();
        assert_eq!((p.history_len, p.next.as_deref(), p.row, p.confidence), (2, Some("SC"), Some(4), Some(0.5)));
        assert!(p.predictor.is_empty() && p.labels.is_empty() && p.types.is_empty());
        let e = decode::<Prediction>(&format!("{mime};aip.Prediction/3"), &bytes).unwrap_err();
        assert!(e.to_string().contains('3'), "{e}");
    }
}

/// A version 1 robot command (no `hedge` purpose yet) is still read in both codecs; a version
/// 2 command with the new purpose and the decision message round-trip; version 3 is refused.
#[test]
fn a_version_1_robot_command_is_still_read_and_a_decision_round_trips() {
    let (_, c, _, _) = samples();
    for (codec, mime) in [(Codec::Postcard, "application/octet-stream"), (Codec::Json, "application/json")] {
        let bytes = aip_msgs::codec::encode_bytes(&c, codec);
        let old: RobotCommand = decode(&format!("{mime};aip.RobotCommand/1"), &bytes).unwrap();
        assert_eq!(old, c);
        let e = decode::<RobotCommand>(&format!("{mime};aip.RobotCommand/3"), &bytes).unwrap_err();
        assert!(e.to_string().contains('3'), "{e}");
        let hedge = RobotCommand { purpose: Purpose::Hedge, part: String::new(), ..c.clone() };
        let (b, enc) = encode(&hedge, codec);
        assert!(enc.ends_with("aip.RobotCommand/2"), "{enc}");
        assert_eq!(decode::<RobotCommand>(&enc, &b).unwrap(), hedge);
        let d = Decision {
            stamp: 40.0,
            step: 3,
            rule: "expected".into(),
            motion: "hedge".into(),
            interaction: None,
            part: None,
            types: vec![Probability { name: "plate".into(), p: 0.6 }, Probability { name: "screw".into(), p: 0.4 }],
            worked_s: 5.0,
            remaining_s: Some(12.5),
            work_samples: 3,
            decide_s: 0.41,
            options: vec![
                DecisionOption { motion: "rest".into(), interaction: None, expected_wait_s: 29.0 },
                DecisionOption { motion: "hedge".into(), interaction: None, expected_wait_s: 19.5 },
                DecisionOption { motion: "pregrasp".into(), interaction: Some("plate".into()), expected_wait_s: 24.0 },
            ],
            expected_gain_s: -9.5,
        };
        let (b, enc) = encode(&d, codec);
        assert!(enc.ends_with("aip.Decision/1"), "{enc}");
        assert_eq!(decode::<Decision>(&enc, &b).unwrap(), d);
        let j = decode_to_json(&enc, &b).unwrap();
        assert_eq!(j["options"][1]["expected_wait_s"], 19.5);
    }
}

/// A version 1 cell event (no `asked_again` yet) is still read in both codecs, and the new
/// event round-trips as version 2 with the wait in its JSON; version 3 is refused.
#[test]
fn a_version_1_sim_event_is_still_read_and_asked_again_round_trips() {
    let v1 = SimEvent {
        stamp: 3.5,
        seq: 9,
        event: SimEventKind::Delivered { step: 2, label: "SP".into(), wanted: "FP".into(), requested_at: 1.25 },
    };
    for (codec, mime) in [(Codec::Postcard, "application/octet-stream"), (Codec::Json, "application/json")] {
        let bytes = aip_msgs::codec::encode_bytes(&v1, codec);
        assert_eq!(decode::<SimEvent>(&format!("{mime};aip.SimEvent/1"), &bytes).unwrap(), v1);
        let e = decode::<SimEvent>(&format!("{mime};aip.SimEvent/3"), &bytes).unwrap_err();
        assert!(e.to_string().contains('3'), "{e}");
        let again = SimEvent { stamp: 40.0, seq: 10, event: SimEventKind::AskedAgain { step: 3, label: "SC".into(), waited_s: 12.5 } };
        let (b, enc) = encode(&again, codec);
        assert!(enc.ends_with("aip.SimEvent/2"), "{enc}");
        assert_eq!(decode::<SimEvent>(&enc, &b).unwrap(), again);
        let j = decode_to_json(&enc, &b).unwrap();
        assert_eq!(j["event"]["asked_again"]["waited_s"], 12.5, "{j}");
    }
}

/// The executive's events (`primitives/event`) round-trip in both codecs with their version,
/// read as JSON with the event's kind as its key; another version and a payload of another type
/// are refused by name.
#[test]
fn an_executive_event_round_trips_and_another_version_is_refused() {
    let events = [
        ExecutiveEvent {
            stamp: 81.25,
            step: 2,
            event: ExecutiveEventKind::Refused {
                part: "SC".into(),
                interaction: "screw".into(),
                placed: false,
                cause: RefusalCause::NotTaken,
            },
        },
        ExecutiveEvent {
            stamp: 82.0,
            step: 2,
            event: ExecutiveEventKind::Placed { part: "FP".into(), interaction: "plate".into(), target: [0.9, 0.1, 0.4] },
        },
        ExecutiveEvent { stamp: 95.5, step: 2, event: ExecutiveEventKind::GaveUp { part: "FP".into(), requested_at: Some(70.5) } },
        ExecutiveEvent { stamp: 96.0, step: 3, event: ExecutiveEventKind::GaveUp { part: String::new(), requested_at: None } },
    ];
    for (codec, mime) in [(Codec::Postcard, "application/octet-stream"), (Codec::Json, "application/json")] {
        for e in &events {
            let (b, enc) = encode(e, codec);
            assert!(enc.ends_with("aip.ExecutiveEvent/1"), "{enc}");
            assert_eq!(&decode::<ExecutiveEvent>(&enc, &b).unwrap(), e);
            let err = decode::<ExecutiveEvent>(&format!("{mime};aip.ExecutiveEvent/2"), &b).unwrap_err();
            assert!(err.to_string().contains('2'), "{err}");
            let err = decode::<Decision>(&enc, &b).unwrap_err();
            assert!(err.to_string().contains("aip.ExecutiveEvent"), "{err}");
        }
        let (b, enc) = encode(&events[0], codec);
        let j = decode_to_json(&enc, &b).unwrap();
        assert_eq!(j["event"]["refused"]["cause"], "not_taken", "{j}");
        let (b, enc) = encode(&events[1], codec);
        assert_eq!(decode_to_json(&enc, &b).unwrap()["event"]["placed"]["target"][2], 0.4);
    }
    assert_eq!(topics::PRIMITIVES_EVENT.topic.suffix(), "primitives/event");
    assert!(Topic::PrimitivesEvent.is_durable() && !Topic::PrimitivesEvent.is_stream());
    assert!(json_schema("aip.ExecutiveEvent").is_some_and(|s| s.contains("gave_up")));
}
