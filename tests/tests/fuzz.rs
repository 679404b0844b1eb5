//! Property-based fuzzing of every decoder and parser (#16): wire messages (both codecs), the
//! lookup table, the toolbox TOML, demonstration CSV, the model JSON, the URDF and recordings.
//!
//! Inputs are generated from a valid seed by structure-aware mutations (lines deleted,
//! duplicated or swapped; tokens replaced by the values that break parsers: NaN, inf, 1e400,
//! -0, 2^64, empty, very long, control characters, brackets; JSON nodes replaced, removed or
//! nested; bytes flipped, spliced, cut), not only random bytes. Every input must give `Ok` or a
//! clear error naming its source, never a panic; what a decoder accepts must hold no
//! non-finite number and survive a round trip.
//!
//! `AIP_FUZZ_CASES` sets the cases per target (default 64, what CI runs); a long run is e.g.
//! `AIP_FUZZ_CASES=20000 cargo test -p aip-integration-tests --test fuzz --release`. A failing case
//! is minimised by proptest and its seed kept in `tests/tests/fuzz.proptest-regressions`
//! (committed: the corpus), which every later run replays first.

use aip_msgs::{Codec, Message};
use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence};

fn config() -> Config {
    let cases = std::env::var("AIP_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64);
    Config { cases, failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))), ..Config::default() }
}

/// Tokens that break parsers.
const NASTY: &[&str] = &[
    "",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "infinity",
    "1e400",
    "-1e400",
    "1e-400",
    "-0",
    "0",
    "-1",
    "18446744073709551616",
    "4294967296",
    "65536",
    "1e308",
    "0x10",
    "\u{0}",
    "\u{7f}",
    "é",
    "🙂",
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    "<",
    ">",
    "=",
    ",",
    "#",
    "\\",
    "\t",
    "true",
    "null",
];

/// One mutation of a text, chosen by `op` and positioned by `a`, `b` (any numbers).
fn mutate_text(text: &str, op: u8, a: usize, b: usize, token: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    if lines.is_empty() {
        lines.push(String::new());
    }
    let n = lines.len();
    match op % 8 {
        0 => {
            lines.remove(a % n);
        }
        1 => {
            let l = lines[a % n].clone();
            lines.insert(b % (n + 1), l);
        }
        2 => lines.swap(a % n, b % n),
        3 | 4 => {
            // a token (split at spaces, commas, '=', quotes) replaced
            let l = &lines[a % n];
            let spans: Vec<(usize, usize)> = token_spans(l);
            if let Some(&(s, e)) = spans.get(b % spans.len().max(1)) {
                lines[a % n] = format!("{}{}{}", &l[..s], token, &l[e..]);
            } else {
                lines[a % n] = token.to_string();
            }
        }
        5 => {
            let l = &lines[a % n];
            let cut = floor_char(l, b % (l.len() + 1));
            lines[a % n] = l[..cut].to_string();
        }
        6 => {
            let long = token.repeat(1 + b % 5000);
            lines.insert(a % (n + 1), long);
        }
        _ => {
            let all = lines.join("\n");
            let cut = floor_char(&all, a % (all.len() + 1));
            return all[..cut].to_string();
        }
    }
    lines.join("\n") + "\n"
}

fn floor_char(s: &str, mut i: usize) -> usize {
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Byte spans of the tokens of a line (separated by whitespace, `,`, `=`, quotes, `<`, `>`).
fn token_spans(l: &str) -> Vec<(usize, usize)> {
    let sep = |c: char| c.is_whitespace() || ",=\"'<>".contains(c);
    let mut out = vec![];
    let mut start = None;
    for (i, c) in l.char_indices() {
        match (sep(c), start) {
            (true, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            (false, None) => start = Some(i),
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, l.len()));
    }
    out
}

/// A strategy for a chain of up to `k` text mutations.
fn mutations(k: usize) -> impl Strategy<Value = Vec<(u8, usize, usize, usize)>> {
    proptest::collection::vec((any::<u8>(), any::<usize>(), any::<usize>(), 0..NASTY.len()), 1..=k)
}

fn apply(seed: &str, muts: &[(u8, usize, usize, usize)]) -> String {
    muts.iter().fold(seed.to_string(), |t, &(op, a, b, tok)| mutate_text(&t, op, a, b, NASTY[tok]))
}

/// One structural mutation of a JSON value: a node replaced, an object key removed, an array
/// cut or grown.
fn mutate_json(v: &mut serde_json::Value, path: &[usize], op: u8, nasty: usize) {
    use serde_json::Value;
    let replacement = || -> Value {
        match nasty % 12 {
            0 => Value::Null,
            1 => Value::Bool(true),
            2 => serde_json::json!(-1),
            3 => serde_json::json!(1e308),
            4 => serde_json::json!(-0.0),
            5 => serde_json::json!(u64::MAX),
            6 => Value::String(NASTY[nasty % NASTY.len()].to_string()),
            7 => serde_json::json!([]),
            8 => serde_json::json!({}),
            9 => serde_json::json!([[[[1]]]]),
            10 => serde_json::json!(1.5),
            _ => Value::String("x".repeat(10_000)),
        }
    };
    let node = node_at(v, path);
    match (op % 4, node) {
        (1, Value::Object(o)) if !o.is_empty() => {
            let k = o.keys().nth(nasty % o.len()).unwrap().clone();
            o.remove(&k);
        }
        (2, Value::Array(a)) => a.truncate(nasty % (a.len() + 1)),
        (3, Value::Array(a)) if !a.is_empty() => {
            let x = a[0].clone();
            a.extend(std::iter::repeat_n(x, 1 + nasty % 50));
        }
        (_, n) => *n = replacement(),
    }
}

/// The node `path` leads to (each step picks a child by index modulo the children; it stops at
/// a leaf or an empty container).
fn node_at<'a>(v: &'a mut serde_json::Value, path: &[usize]) -> &'a mut serde_json::Value {
    use serde_json::Value;
    let Some((p, rest)) = path.split_first() else { return v };
    let leaf = match &*v {
        Value::Array(a) => a.is_empty(),
        Value::Object(o) => o.is_empty(),
        _ => true,
    };
    if leaf {
        return v;
    }
    match v {
        Value::Array(a) => {
            let i = p % a.len();
            node_at(&mut a[i], rest)
        }
        Value::Object(o) => {
            let k = o.keys().nth(p % o.len()).unwrap().clone();
            node_at(o.get_mut(&k).unwrap(), rest)
        }
        _ => unreachable!("a leaf returned above"),
    }
}

fn json_mutations() -> impl Strategy<Value = Vec<(Vec<usize>, u8, usize)>> {
    proptest::collection::vec((proptest::collection::vec(any::<usize>(), 0..8), any::<u8>(), any::<usize>()), 1..4)
}

/// A valid message of every type, as JSON, with its schema.
fn message_seeds() -> Vec<(String, serde_json::Value)> {
    use aip_msgs::*;
    let traj = JointTrajectory {
        joints: vec!["a".into(), "b".into()],
        points: vec![
            TrajectoryPoint { t: 0.0, q: vec![0.0, 1.0], qdot: vec![] },
            TrajectoryPoint { t: 0.5, q: vec![0.1, 0.9], qdot: vec![0.2, -0.2] },
        ],
    };
    let cmd = RobotCommand {
        id: 3,
        revision: 1,
        purpose: Purpose::Handover,
        step: 2,
        part: "SC".into(),
        start: 1.0,
        trajectory: traj,
        grasp: Some(true),
    };
    let status = RobotStatus { stamp: 1.0, id: 3, revision: 1, state: CommandState::Aborted { reason: "x".into() } };
    let pred = Prediction {
        stamp: 1.0,
        history_len: 2,
        next: Some("SC".into()),
        sequence: vec!["FP".into(), "SP".into()],
        row: Some(1),
        distance: Some(0),
        confidence: Some(0.5),
        predictor: "forecast".into(),
        labels: vec![Probability { name: "SC".into(), p: 0.7 }],
        types: vec![Probability { name: "screw".into(), p: 0.7 }],
    };
    let rec = Recognition {
        stamp: 2.0,
        step: 1,
        observed_fraction: 0.3,
        samples: 10,
        scores: vec![InteractionScore {
            name: "plate".into(),
            posterior: 0.9,
            log_likelihood: -3.0,
            duration_s: Some(1.0),
            duration_std_s: Some(0.1),
            phase: Some(0.3),
            onset_s: Some(1.72),
            onset_std_s: Some(0.01),
        }],
        phase: Some(0.3),
        onset: Some(1.7),
    };
    let v = |m: &dyn erased::Json| m.json();
    vec![
        (schema::<Clock>(), v(&Clock { t: 1.0, time_scale: 10.0, seq: 4 })),
        (schema::<WristSample>(), v(&WristSample { stamp: 1.0, seq: 2, position: [0.1, 0.2, 0.3] })),
        (schema::<JointState>(), v(&JointState { stamp: 1.0, seq: 1, names: vec!["a".into()], q: vec![0.5], qdot: vec![0.0] })),
        (schema::<RobotCommand>(), v(&cmd)),
        (schema::<RobotStatus>(), v(&status)),
        (schema::<Prediction>(), v(&pred)),
        (schema::<Recognition>(), v(&rec)),
    ]
}

fn schema<M: Message>() -> String {
    format!("{}/{}", M::SCHEMA, M::VERSION)
}

mod erased {
    pub trait Json {
        fn json(&self) -> serde_json::Value;
    }
    impl<T: serde::Serialize> Json for T {
        fn json(&self) -> serde_json::Value {
            serde_json::to_value(self).unwrap()
        }
    }
}

/// Decodes `bytes` as the type `schema` names; what decodes must hold only finite numbers and
/// come back the same through the other codec.
fn check_wire(schema: &str, codec: Codec, bytes: &[u8]) -> Result<(), TestCaseError> {
    let enc = format!("{};{schema}", codec.mime());
    macro_rules! try_type {
        ($($t:ty),*) => {$(
            if schema == self::schema::<$t>() {
                if let Ok(m) = aip_msgs::decode::<$t>(&enc, bytes) {
                    if <$t as Message>::DECODE_REFUSES_NON_FINITE {
                        prop_assert!(aip_msgs::finite::check(&m).is_ok());
                    }
                    let other = if codec == Codec::Json { Codec::Postcard } else { Codec::Json };
                    if aip_msgs::finite::check(&m).is_ok() {
                        let (b, e) = aip_msgs::encode(&m, other);
                        let back: $t = aip_msgs::decode(&e, &b).map_err(|e| TestCaseError::fail(format!("round trip: {e}")))?;
                        prop_assert_eq!(back, m);
                    }
                }
                let _ = aip_msgs::decode_to_json(&enc, bytes);
                return Ok(());
            }
        )*};
    }
    use aip_msgs::*;
    try_type!(Clock, WristSample, JointState, RobotCommand, RobotStatus, Prediction, Recognition);
    Err(TestCaseError::fail(format!("no type for {schema}")))
}

fn shipped_demo() -> String {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/demos/plate");
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let text = std::fs::read_to_string(&files[0]).unwrap();
    // the first 40 samples: enough structure, fast to parse thousands of times
    text.lines().take(41).collect::<Vec<_>>().join("\n")
}

fn small_model_json() -> String {
    use aip_core::ipromp::{InteractionPrimitive, TrainOptions};
    let text = shipped_demo();
    let d = aip_core::demos::Trajectory::parse_csv(&text, "demo.csv").unwrap();
    let human: Vec<String> = d.columns.iter().filter(|c| c.starts_with("wrist")).cloned().collect();
    let robot: Vec<String> = d.columns.iter().filter(|c| !c.starts_with("wrist")).take(2).cloned().collect();
    let demos = vec![d.clone(), d.clone(), d];
    let opts = TrainOptions { basis: 4, ..Default::default() };
    let p = InteractionPrimitive::train("plate", &human, &robot, &demos, &opts).unwrap();
    aip_core::model::Model::new(vec![p]).unwrap().to_json()
}

proptest! {
    #![proptest_config(config())]

    /// Wire messages: their JSON form mutated structurally, decoded as JSON; and their postcard
    /// bytes flipped, cut and spliced.
    #[test]
    fn wire_messages(which in 0usize..7, muts in json_mutations(), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..6), cut in any::<usize>()) {
        let seeds = message_seeds();
        let (schema, seed) = &seeds[which % seeds.len()];
        let mut v = seed.clone();
        for (path, op, nasty) in &muts {
            mutate_json(&mut v, path, *op, *nasty);
        }
        check_wire(schema, Codec::Json, &serde_json::to_vec(&v).unwrap())?;
        // postcard: the seed's bytes, flipped and cut
        let enc = format!("application/json;{schema}");
        let json = aip_msgs::decode_to_json(&enc, &serde_json::to_vec(seed).unwrap()).unwrap();
        let mut bytes = postcard_of(schema, &json);
        for (i, x) in &flips {
            if !bytes.is_empty() {
                let n = bytes.len();
                bytes[i % n] ^= x;
            }
        }
        bytes.truncate(cut % (bytes.len() + 2));
        check_wire(schema, Codec::Postcard, &bytes)?;
    }

    /// The lookup table: mutated lines of the shipped table. An error names the source.
    #[test]
    fn lookup_table(muts in mutations(4)) {
        let text = apply(aip_core::lookup::SHIPPED_TABLE, &muts);
        if let Err(e) = aip_core::LookupTable::parse(&text, "fuzz.txt", None) {
            prop_assert!(e.to_string().contains("fuzz.txt"), "{}", e);
        }
        if let Ok(t) = aip_core::LookupTable::parse(&text, "fuzz.txt", None) {
            let _ = t.predict::<&str>(&[], aip_core::lookup::Init::MostFrequent);
        }
    }

    /// The toolbox TOML: mutated lines of the shipped toolbox.
    #[test]
    fn toolbox(muts in mutations(4)) {
        let text = apply(aip_core::task::DEFAULT_TOOLBOX, &muts);
        if let Err(e) = aip_core::task::Toolbox::parse(&text, "fuzz.toml") {
            prop_assert!(e.contains("fuzz.toml"), "{}", e);
        }
    }

    /// Demonstration CSV: mutated lines of a shipped demonstration.
    #[test]
    fn demo_csv(muts in mutations(4)) {
        let text = apply(&shipped_demo(), &muts);
        match aip_core::demos::Trajectory::parse_csv(&text, "fuzz.csv") {
            Err(e) => prop_assert!(e.to_string().contains("fuzz.csv"), "{}", e),
            Ok(d) => prop_assert!(d.values.iter().all(|x| x.is_finite()) && d.t.windows(2).all(|w| w[0] < w[1])),
        }
    }

    /// The model JSON: structural mutations of a small trained model.
    #[test]
    fn model_json(muts in json_mutations()) {
        let seed: serde_json::Value = serde_json::from_str(&model_seed()).unwrap();
        let mut v = seed;
        for (path, op, nasty) in &muts {
            mutate_json(&mut v, path, *op, *nasty);
        }
        if let Err(e) = aip_core::model::Model::from_json(&v.to_string(), "fuzz.json") {
            prop_assert!(e.to_string().contains("fuzz.json"), "{}", e);
        }
    }

    /// The URDF: mutated attribute values and lines of the shipped robot; the cell's layout
    /// over what parses.
    #[test]
    fn urdf(muts in mutations(3)) {
        let text = apply(aip_cell::shipped::DEFAULT_URDF, &muts);
        if let Err(e) = aip_core::kinematics::RobotModel::from_urdf_str(&text, "fuzz.urdf", None) {
            prop_assert!(e.to_string().contains("fuzz.urdf"), "{}", e);
        }
        if let Err(e) = aip_cell::CellLayout::from_urdf(&text, "fuzz.urdf", aip_core::task::Toolbox::default_toolbox()) {
            prop_assert!(e.contains("fuzz.urdf"), "{}", e);
        }
    }

    /// Recordings: a valid recording's bytes flipped, spliced and cut; read (as `aip replay`
    /// does) and recovered.
    #[test]
    fn recordings(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8), cut in any::<usize>(), splice in any::<(usize, usize)>()) {
        let mut bytes = recording_seed().to_vec();
        let n = bytes.len();
        for (i, x) in &flips {
            bytes[8 + i % (n - 8)] ^= x;
        }
        let (a, b) = (splice.0 % n, splice.1 % n);
        if a < b && b - a < 4096 {
            let part = bytes[a..b].to_vec();
            bytes.splice(a..a, part);
        }
        bytes.truncate(cut % (bytes.len() + 1));
        let dir = tempfile_dir();
        let path = dir.join("fuzz.mcap");
        std::fs::write(&path, &bytes).unwrap();
        if let Err(e) = aip_recorder::read(&path) {
            prop_assert!(e.to_string().contains("fuzz.mcap"), "{}", e);
        }
        match aip_recorder::recover(&path, &dir.join("out.mcap"), 1 << 16) {
            Err(e) => prop_assert!(format!("{e:#}").contains("fuzz.mcap"), "{:#}", e),
            Ok(r) => {
                // a complete, indexed MCAP file with what was recovered (a corrupt channel stays
                // corrupt: then reading it as a recording is an error naming the file)
                let out = std::fs::read(dir.join("out.mcap")).unwrap();
                let summary = mcap::Summary::read(&out).map_err(|e| TestCaseError::fail(format!("recovered file has no summary: {e}")))?;
                prop_assert_eq!(summary.and_then(|s| s.stats).map(|s| s.message_count), Some(r.messages));
                if let Err(e) = aip_recorder::read(&dir.join("out.mcap")) {
                    prop_assert!(e.to_string().contains("out.mcap"), "{}", e);
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

fn postcard_of(schema: &str, json: &serde_json::Value) -> Vec<u8> {
    macro_rules! try_type {
        ($($t:ty),*) => {$(
            if schema == self::schema::<$t>() {
                let m: $t = serde_json::from_value(json.clone()).unwrap();
                return aip_msgs::encode(&m, Codec::Postcard).0;
            }
        )*};
    }
    use aip_msgs::*;
    try_type!(Clock, WristSample, JointState, RobotCommand, RobotStatus, Prediction, Recognition);
    panic!("no type for {schema}")
}

fn model_seed() -> String {
    static SEED: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    SEED.get_or_init(small_model_json).clone()
}

fn recording_seed() -> &'static [u8] {
    static SEED: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    SEED.get_or_init(|| {
        let dir = tempfile_dir();
        let path = dir.join("seed.mcap");
        let keys = aip_msgs::Keys::new("fz").unwrap();
        let mut rec = aip_recorder::Recorder::create(&path, aip_recorder::Format::Json, 2048).unwrap();
        for i in 0..200u64 {
            let (b, e) = aip_msgs::encode(&aip_msgs::Clock { t: i as f64 * 0.01, time_scale: 1.0, seq: i }, Codec::Postcard);
            rec.record(&keys.clock(), &e, &b).unwrap();
            let w = aip_msgs::WristSample { stamp: i as f64 * 0.01, seq: i, position: [0.1, 0.2, i as f64] };
            let (b, e) = aip_msgs::encode(&w, Codec::Postcard);
            rec.record(&keys.human_wrist(), &e, &b).unwrap();
        }
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        bytes
    })
}

fn tempfile_dir() -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let d = std::env::temp_dir().join(format!("aip-fuzz-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The mutators themselves do what they say (a fuzzer whose mutations do nothing tests nothing).
#[test]
fn the_mutations_change_their_input() {
    let seed = "a b c\nd e f\ng h i\n";
    assert_eq!(mutate_text(seed, 0, 1, 0, "x"), "a b c\ng h i\n");
    assert_eq!(mutate_text(seed, 3, 1, 2, "NaN"), "a b c\nd e NaN\ng h i\n");
    assert_eq!(mutate_text(seed, 2, 0, 2, ""), "g h i\nd e f\na b c\n");
    assert_eq!(mutate_text(seed, 7, 3, 0, ""), "a b");
    let mut v = serde_json::json!({"a": [1.0, 2.0], "b": "x"});
    mutate_json(&mut v, &[0, 1], 0, 0);
    assert_eq!(v, serde_json::json!({"a": [1.0, null], "b": "x"}));
    // every seed parses unmutated, so each target starts from a valid input
    aip_core::LookupTable::parse(aip_core::lookup::SHIPPED_TABLE, "t", None).unwrap();
    aip_core::task::Toolbox::parse(aip_core::task::DEFAULT_TOOLBOX, "t").unwrap();
    aip_core::demos::Trajectory::parse_csv(&shipped_demo(), "d").unwrap();
    aip_core::model::Model::from_json(&model_seed(), "m").unwrap();
    let dir = tempfile_dir();
    std::fs::write(dir.join("seed.mcap"), recording_seed()).unwrap();
    assert_eq!(aip_recorder::read(&dir.join("seed.mcap")).unwrap().len(), 400);
    let _ = std::fs::remove_dir_all(&dir);
    for (schema, v) in message_seeds() {
        check_wire(&schema, Codec::Json, &serde_json::to_vec(&v).unwrap()).unwrap();
    }
}
