//! The recorder: every sample on `aip/{cell}/**` into an MCAP file, and replay of such a file
//! back onto zenoh.
//!
//! One MCAP channel per key (the channel's topic is the key). With `--format json` (the default)
//! a message is the JSON form of the typed payload, the channel's message encoding is `json`
//! and its schema is the type's JSON Schema (`jsonschema`), so that Foxglove and any MCAP reader
//! can show it; with `--format raw` the payload is kept as it came (postcard or JSON), the
//! message encoding is `postcard` or `json` (one channel per key and codec) and the schema name
//! is in the channel's metadata.
//! Either way the channel's metadata `aip.encoding` is the zenoh encoding the messages were
//! published with (for replay). Log and publish times are cell time (the message's own stamp, or
//! the latest `clock` when it has none), in nanoseconds.
//!
//! The file is chunked (zstd) and a chunk is closed at least every `--flush-every` wall seconds,
//! so a killed recorder loses at most the last chunk; SIGINT / SIGTERM write the summary and
//! close the file properly. Payloads that do not decode as the key's type are counted, logged
//! and not recorded. Format details: `docs/formats.md`.

use std::collections::{BTreeMap, HashMap};
use std::future::Future;
use std::path::{Path, PathBuf};
use std::time::Duration;

use aip_msgs::{Codec, Topic, WireEncoding};
use aip_node::{Node, NodeArgs};
use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;

pub mod file;
pub use file::McapFile;

/// The MCAP profile written in the header.
pub const PROFILE: &str = "aip";
/// The library written in the header.
pub const LIBRARY: &str = concat!("aip-recorder ", env!("CARGO_PKG_VERSION"));
/// The channel metadata key holding the zenoh encoding of the channel's messages.
pub const ENCODING_KEY: &str = "aip.encoding";
/// The recording format version, in the MCAP metadata record `aip` (key `format`).
pub const FORMAT_VERSION: &str = "aip-recording/1";

/// The default target size of a chunk before compression (4 MiB): one channel's messages
/// compress much better side by side with many of their kind (a 256 KiB chunk made an
/// assembly's recording 1.4x larger); a chunk is still closed at least every `--flush-every`.
pub const DEFAULT_CHUNK_SIZE: u64 = 4 << 20;

/// What a recording stores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// JSON messages with JSON Schemas.
    Json,
    /// The payloads as received.
    Raw,
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "json" => Ok(Format::Json),
            "raw" => Ok(Format::Raw),
            _ => Err(format!("unknown format {s:?}: use json or raw")),
        }
    }
}

/// `aip-recorder` options.
#[derive(Parser, Debug, Clone)]
#[command(name = "aip-recorder", version, about = "aip recorder: every aip/{cell}/** message into MCAP")]
pub struct Config {
    /// The MCAP file to write (replaced if it exists, unless --keep-existing).
    #[arg(short = 'o', long, env = "AIP_RECORD", default_value = "aip.mcap")]
    pub output: PathBuf,
    /// Never replace a file: when the output exists, write NAME-1.mcap, NAME-2.mcap, ... instead
    /// (a restarted recorder container keeps the earlier recording).
    #[arg(long, env = "AIP_RECORD_KEEP")]
    pub keep_existing: bool,
    /// json (JSON messages with JSON Schemas, for Foxglove) or raw (payloads as received).
    #[arg(long, default_value = "json")]
    pub format: Format,
    /// Target uncompressed size of a chunk (bytes).
    #[arg(long, default_value_t = DEFAULT_CHUNK_SIZE)]
    pub chunk_size: u64,
    /// Close the current chunk at least this often (wall seconds).
    #[arg(long, default_value_t = 1.0)]
    pub flush_every: f64,
    /// After SIGINT / SIGTERM, keep recording what is still arriving for up to this long (wall
    /// seconds), stopping as soon as [`QUIET`] passes with nothing new: what was published just
    /// before the signal (the last handover of a cell stopped as a whole) is still on its way.
    /// 0 stops at once.
    #[arg(long, default_value_t = 1.0)]
    pub linger: f64,
    /// A stream sample (wrist, joint states, clock, recognition, scene, viz: superseded by the
    /// next one) that has waited longer than this for the file (wall seconds) is dropped
    /// unrecorded and counted (the `aip.dropped` metadata record), so that a recorder that
    /// cannot keep up stays current and stops promptly; every other sample is always recorded.
    #[arg(long, default_value_t = DEFAULT_MAX_STREAM_LAG)]
    pub max_stream_lag: f64,
    /// Zenoh and cell options.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// `path` if nothing is there, else the first free `STEM-N.EXT` beside it (N = 1, 2, ...).
pub fn free_path(path: &Path) -> PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    (1u32..).map(|n| path.with_file_name(format!("{stem}-{n}{ext}"))).find(|p| !p.exists()).expect("some name is free")
}

/// What was recorded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counts {
    /// Messages per key.
    pub per_key: BTreeMap<String, u64>,
    /// Samples not recorded (unknown key, wrong schema, garbage).
    pub rejected: u64,
    /// Stream samples dropped per key because the recording fell behind (`--max-stream-lag`).
    pub dropped: BTreeMap<String, u64>,
}

/// The MCAP metadata record naming, per key, how many stream samples a recording that fell
/// behind dropped (`--max-stream-lag`); written at the end, only when some were.
pub const DROPPED_METADATA: &str = "aip.dropped";

/// The default `--max-stream-lag` (wall s).
pub const DEFAULT_MAX_STREAM_LAG: f64 = 1.0;

/// An MCAP file being written: complete on disk after every flush ([`file::McapFile`]).
pub struct Recorder {
    writer: McapFile,
    format: Format,
    channels: HashMap<String, u16>,
    schemas: HashMap<String, u16>,
    sequence: HashMap<u16, u32>,
    clock: f64,
    counts: Counts,
}

impl Recorder {
    /// Creates (or replaces) `path`: a complete, empty recording from the start.
    pub fn create(path: &Path, format: Format, chunk_size: u64) -> Result<Self> {
        let meta = BTreeMap::from([("format".to_string(), FORMAT_VERSION.to_string())]);
        let writer = McapFile::create(path, PROFILE, LIBRARY, &[("aip", meta)], chunk_size)
            .with_context(|| format!("{}: cannot start the recording", path.display()))?;
        Ok(Recorder {
            writer,
            format,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            sequence: HashMap::new(),
            clock: 0.0,
            counts: Counts::default(),
        })
    }

    /// What has been recorded so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Records one sample. A key that is no aip topic, a payload of another type than its key's,
    /// or one that does not decode is not recorded: the reason is returned (and counted as
    /// rejected). A sample that was recorded but whose full chunk could not be written to the
    /// file is kept for the next flush; that error is returned too, and not counted as rejected.
    pub fn record(&mut self, key: &str, encoding: &str, bytes: &[u8]) -> Result<(), String> {
        let (channel, t, data) = match self.accept(key, encoding, bytes) {
            Ok(v) => v,
            Err(e) => {
                self.counts.rejected += 1;
                return Err(e);
            }
        };
        let seq = self.sequence.entry(channel).or_insert(0);
        *seq += 1;
        let ns = (t * 1e9).round() as u64;
        *self.counts.per_key.entry(key.to_string()).or_insert(0) += 1;
        self.writer.write(channel, *seq, ns, ns, &data).map_err(|e| format!("{key}: recorded, but the file cannot be written: {e:#}"))
    }

    /// The channel, cell time and bytes to record for a sample, or why it is not recorded.
    fn accept(&mut self, key: &str, encoding: &str, bytes: &[u8]) -> Result<(u16, f64, Vec<u8>), String> {
        let (_, topic) = aip_msgs::keys::parse_key(key).ok_or_else(|| format!("{key}: not an aip topic"))?;
        let enc = WireEncoding::parse(encoding).map_err(|e| format!("{key}: {e}"))?;
        if enc.schema != topic.schema() || topic == Topic::SequencePredict {
            return Err(format!("{key}: carries {} where {} is expected", enc.schema, topic.schema()));
        }
        let value = aip_msgs::decode_to_json(encoding, bytes).map_err(|e| format!("{key}: {e}"))?;
        let stamp = value.get("stamp").or_else(|| value.get("t")).and_then(|v| v.as_f64()).or_else(|| foxglove_stamp(&value));
        if topic == Topic::Clock
            && let Some(t) = stamp
        {
            self.clock = self.clock.max(t);
        }
        let t = stamp.filter(|t| t.is_finite() && *t >= 0.0).unwrap_or(self.clock);
        let channel = self.channel(key, topic, &enc);
        let data = match self.format {
            Format::Json => serde_json::to_vec(&value).expect("JSON values serialise"),
            Format::Raw => bytes.to_vec(),
        };
        Ok((channel, t, data))
    }

    fn channel(&mut self, key: &str, topic: Topic, enc: &WireEncoding) -> u16 {
        // raw: one channel per key and wire codec (a key may carry both)
        let id_key = match self.format {
            Format::Json => key.to_string(),
            Format::Raw => format!("{key} {}", enc.codec),
        };
        if let Some(c) = self.channels.get(&id_key) {
            return *c;
        }
        let (schema_id, message_encoding, wire) = match self.format {
            Format::Json => {
                let name = topic.schema();
                let id = match self.schemas.get(name) {
                    Some(id) => *id,
                    None => {
                        let data = aip_msgs::json_schema(name).unwrap_or_default();
                        let id = self.writer.add_schema(name, "jsonschema", data.as_bytes());
                        self.schemas.insert(name.to_string(), id);
                        id
                    }
                };
                (id, "json", WireEncoding { codec: Codec::Json, schema: enc.schema.clone(), version: enc.version })
            }
            Format::Raw => (
                0,
                match enc.codec {
                    Codec::Json => "json",
                    Codec::Postcard => "postcard",
                },
                enc.clone(),
            ),
        };
        let meta = BTreeMap::from([(ENCODING_KEY.to_string(), wire.to_string())]);
        let id = self.writer.add_channel(schema_id, key, message_encoding, &meta);
        self.channels.insert(id_key, id);
        id
    }

    /// Closes the current chunk and writes it with a new summary: the file on disk is a
    /// complete recording of everything recorded so far.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush()
    }

    /// Counts a stream sample on `key` dropped unrecorded because it waited too long.
    pub fn dropped(&mut self, key: &str) {
        *self.counts.dropped.entry(key.to_string()).or_insert(0) += 1;
    }

    /// Flushes and syncs the file to the disk; the dropped samples' counts, if any, go into the
    /// [`DROPPED_METADATA`] record first.
    pub fn finish(mut self) -> Result<Counts> {
        if !self.counts.dropped.is_empty() {
            let map = self.counts.dropped.iter().map(|(k, n)| (k.clone(), n.to_string())).collect();
            self.writer.add_metadata(DROPPED_METADATA, &map)?;
        }
        self.writer.finish()?;
        Ok(self.counts)
    }
}

/// The time of a message in Foxglove's schemas: its `timestamp`, or its first transform's,
/// entity's or deletion's (`sec` + `nsec`).
pub fn foxglove_stamp(value: &serde_json::Value) -> Option<f64> {
    let time = |t: &serde_json::Value| Some(t.get("sec")?.as_f64()? + t.get("nsec")?.as_f64()? * 1e-9);
    if let Some(t) = value.get("timestamp") {
        return time(t);
    }
    ["transforms", "entities", "deletions"].iter().find_map(|k| time(value.get(*k)?.get(0)?.get("timestamp")?))
}

/// A sample waiting for the file: when it came, and whether it is a stream's (droppable).
struct Queued {
    sample: zenoh::sample::Sample,
    arrived: std::time::Instant,
    stream: bool,
}

/// How many samples may wait for the file before the recorder warns that it falls behind.
pub const BACKLOG_WARN: usize = 10_000;

/// How long nothing may arrive after the signal before the recorder closes (see `--linger`).
pub const QUIET: Duration = Duration::from_millis(250);

/// Records on an open node until `shutdown` resolves, and what still arrives within `--linger`
/// after it, then finishes the file.
pub async fn run(node: &Node, cfg: &Config, shutdown: impl Future<Output = ()>) -> Result<Counts> {
    if !(cfg.flush_every > 0.0 && cfg.flush_every.is_finite()) {
        bail!("--flush-every {}: must be a positive number of seconds", cfg.flush_every);
    }
    if !(cfg.linger >= 0.0 && cfg.linger <= 60.0) {
        bail!("--linger {}: must be between 0 and 60 seconds", cfg.linger);
    }
    if cfg.max_stream_lag.is_nan() || cfg.max_stream_lag <= 0.0 {
        bail!("--max-stream-lag {}: must be a positive number of seconds (inf: never drop)", cfg.max_stream_lag);
    }
    let max_lag = Duration::try_from_secs_f64(cfg.max_stream_lag).unwrap_or(Duration::MAX);
    let output = if cfg.keep_existing { free_path(&cfg.output) } else { cfg.output.clone() };
    let mut rec = Recorder::create(&output, cfg.format, cfg.chunk_size)?;
    let key = node.keys.all();
    // Every sample goes from zenoh's thread into one unbounded queue: a subscription's callback
    // never waits for the file. (zenoh's default bounded channel blocks the link's reader when
    // the recording falls behind, e.g. under a restarted recorder's history; that pushed back
    // through the router onto the executive until zenoh closed its link and the compose cell
    // stalled.) A recording that cannot keep up grows in memory instead, and says so.
    // Stream samples are superseded by the next one: one that waited more than
    // `--max-stream-lag` is dropped when it comes out of the queue, unrecorded and counted, so a
    // recorder that falls behind (8 cells on 2 cores) neither grows without bound nor takes
    // minutes to write its backlog when stopped. Nothing else is ever dropped.
    let (tx, mut queue) = tokio::sync::mpsc::unbounded_channel::<Queued>();
    let stream_keys: std::collections::HashSet<String> =
        Topic::ALL.into_iter().filter(|t| t.is_stream()).map(|t| node.keys.key(t)).collect();
    // every key of the cell, but the durable topics; those come from advanced subscribers of
    // their own, which first ask the publishers' caches for their history (what was published
    // before this recorder started, e.g. while it restarted) and then recover any gap (a router
    // restart)
    let durable: Vec<Topic> = Topic::ALL.into_iter().filter(|t| node.is_durable(*t)).collect();
    let durable_keys: std::collections::HashSet<String> = durable.iter().map(|t| node.keys.key(*t)).collect();
    let mut subs = vec![];
    let plain = {
        let (tx, durable_keys) = (tx.clone(), durable_keys.clone());
        move |s: zenoh::sample::Sample| {
            let key = s.key_expr().as_str();
            if !durable_keys.contains(key) {
                let stream = stream_keys.contains(key);
                let _ = tx.send(Queued { sample: s, arrived: std::time::Instant::now(), stream });
            }
        }
    };
    subs.push(aip_node::subscribe_callback(&node.session, &key, false, false, plain).await?);
    for topic in durable {
        let tx = tx.clone();
        // history of the small topics only: the commands' (64 whole trajectories, ~1.3 MB)
        // replied at once to a restarted recorder held the executive's link in the compose cell
        // until zenoh closed it, and the cell stalled (docs/deploy.md)
        let history = topic != Topic::RobotCommand;
        subs.push(
            aip_node::subscribe_callback(&node.session, &node.keys.key(topic), true, history, move |s| {
                let _ = tx.send(Queued { sample: s, arrived: std::time::Instant::now(), stream: false });
            })
            .await?,
        );
    }
    drop(tx);
    node.ready().await?;
    tracing::info!(output = %output.display(), format = ?cfg.format, %key, "recording");
    let mut flush = tokio::time::interval(Duration::from_secs_f64(cfg.flush_every));
    tokio::pin!(shutdown);
    let mut backlog_warned = 0usize;
    let (mut dropped, mut dropped_warned) = (0u64, 0u64);
    let mut record = |rec: &mut Recorder, q: &Queued, backlog: usize| {
        let s = &q.sample;
        if q.stream && q.arrived.elapsed() > max_lag {
            rec.dropped(s.key_expr().as_str());
            dropped += 1;
            // warn at the first, then at each doubling
            if dropped > dropped_warned * 2 || dropped_warned == 0 {
                dropped_warned = dropped;
                tracing::warn!(
                    dropped,
                    waiting = backlog,
                    max_stream_lag = cfg.max_stream_lag,
                    "the recording falls behind: stream samples dropped"
                );
            }
            return;
        }
        let enc = s.encoding().to_string();
        if let Err(e) = rec.record(s.key_expr().as_str(), &enc, &s.payload().to_bytes()) {
            tracing::warn!(error = %e, encoding = %enc, rejected = rec.counts().rejected, "not recorded");
        }
        // warn at 10,000 waiting samples, then at each doubling
        if backlog >= BACKLOG_WARN.max(backlog_warned * 2) {
            backlog_warned = backlog;
            tracing::warn!(waiting = backlog, "the recording falls behind: samples wait in memory");
        }
    };
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = flush.tick() => rec.flush().with_context(|| format!("{}: cannot write", output.display()))?,
            s = queue.recv() => {
                let Some(s) = s else { break };
                let backlog = queue.len();
                record(&mut rec, &s, backlog);
            }
        }
    }
    // linger: what was published just before the signal is still on its way (in the socket, in
    // the router); keep it, until QUIET passes with nothing new or `--linger` is up
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(cfg.linger);
    let mut lingered = 0u64;
    loop {
        let now = tokio::time::Instant::now();
        if now >= end {
            break;
        }
        tokio::select! {
            _ = tokio::time::sleep(QUIET.min(end - now)) => break,
            s = queue.recv() => {
                let Some(s) = s else { break };
                let backlog = queue.len();
                record(&mut rec, &s, backlog);
                lingered += 1;
            }
        }
    }
    // then no more: what is queued already is kept
    drop(subs);
    if !queue.is_empty() {
        tracing::info!(waiting = queue.len(), "writing the samples still waiting before closing");
    }
    while let Ok(s) = queue.try_recv() {
        record(&mut rec, &s, 0);
        lingered += 1;
    }
    if lingered > 0 {
        tracing::debug!(messages = lingered, "recorded after the signal");
    }
    let counts = rec.finish().with_context(|| format!("{}: cannot finish the recording", output.display()))?;
    let total: u64 = counts.per_key.values().sum();
    let dropped: u64 = counts.dropped.values().sum();
    tracing::info!(output = %output.display(), messages = total, channels = counts.per_key.len(), rejected = counts.rejected, dropped, "recording closed");
    Ok(counts)
}

/// The largest chunk (uncompressed) a recording may claim: 1 GiB. The recorder writes chunks of
/// a few MiB; a corrupt length field must not make a reader allocate exabytes.
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// A chunk record's body whose records a reader may parse: a stated uncompressed size of at
/// most [`MAX_CHUNK_BYTES`], zstd (or no compression) that decompresses to exactly that size,
/// and records inside whose lengths fit in it.
fn sane_chunk(body: &[u8]) -> Result<(), String> {
    let u64_at = |p: usize| body.get(p..p + 8).map(|b| u64::from_le_bytes(b.try_into().unwrap()));
    let size = u64_at(16).ok_or("cut in its header")?;
    if size > MAX_CHUNK_BYTES {
        return Err(format!("claims {size} bytes uncompressed (at most {MAX_CHUNK_BYTES})"));
    }
    let name_len = body.get(28..32).map(|b| u32::from_le_bytes(b.try_into().unwrap()) as usize).ok_or("cut in its header")?;
    let name = body.get(32..32 + name_len).ok_or("its compression name runs past it")?;
    let records_at = 32 + name_len + 8;
    let records_len = u64_at(32 + name_len).ok_or("cut before its records")?;
    let records =
        body.get(records_at..).filter(|r| r.len() as u64 == records_len).ok_or("its records' length does not match the record")?;
    let plain = match name {
        b"" => std::borrow::Cow::Borrowed(records),
        b"zstd" => std::borrow::Cow::Owned(zstd::bulk::decompress(records, size as usize).map_err(|e| format!("zstd: {e}"))?),
        other => return Err(format!("compression {:?} is not read by this build (zstd or none)", String::from_utf8_lossy(other))),
    };
    if plain.len() as u64 != size {
        return Err(format!("decompresses to {} bytes, not the {size} it states", plain.len()));
    }
    let mut p = 0usize;
    while p < plain.len() {
        let len = plain.get(p + 1..p + 9).map(|b| u64::from_le_bytes(b.try_into().unwrap())).ok_or("a record header inside is cut")?;
        let end = (p as u64 + 9)
            .checked_add(len)
            .filter(|e| *e <= plain.len() as u64)
            .ok_or_else(|| format!("a record inside claims {len} bytes"))?;
        p = end as usize;
    }
    Ok(())
}

/// How much of an MCAP file's bytes a reader may parse: the records from the start whose
/// lengths fit in the file and whose chunks claim at most [`MAX_CHUNK_BYTES`], up to the data
/// end. Returns that length and, when the file stopped being sane before its data end, where
/// and why (a file cut short, or corrupt). The `mcap` crate trusts the lengths inside a chunk
/// and reserves them: a flipped bit aborted `aip replay` on a 2.5e18-byte allocation (found by
/// tests/tests/fuzz.rs). Every chunk is decompressed once more here to check them.
pub fn sane_prefix(bytes: &[u8]) -> (usize, Option<String>) {
    let u64_at = |p: usize| bytes.get(p..p + 8).map(|b| u64::from_le_bytes(b.try_into().unwrap()));
    let mut pos = file::MAGIC.len();
    while pos < bytes.len() {
        let (Some(&op), Some(len)) = (bytes.get(pos), u64_at(pos + 1)) else {
            return (pos, Some(format!("a record header cut at byte {pos}")));
        };
        let body = pos + 9;
        let end = (body as u64).checked_add(len).filter(|e| *e <= bytes.len() as u64);
        let Some(end) = end else {
            return (pos, Some(format!("the record at byte {pos} (opcode 0x{op:02x}) claims {len} bytes, past the end of the file")));
        };
        if op == 0x06
            && let Err(why) = sane_chunk(&bytes[body..end as usize])
        {
            return (pos, Some(format!("the chunk at byte {pos}: {why}")));
        }
        pos = end as usize;
        if op == 0x0F {
            return (pos, None); // data end: the summary follows
        }
    }
    (pos, Some("the file ends before its data end record".into()))
}

/// One message of a recording, as replay publishes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// Cell time (s).
    pub t: f64,
    /// The key.
    pub key: String,
    /// The zenoh encoding to publish with.
    pub encoding: String,
    /// The payload.
    pub payload: Vec<u8>,
}

/// Reads a recording written by [`Recorder`], in log-time order. A file cut short (a killed
/// recorder) is read up to its last complete chunk. Channels without the `aip.encoding`
/// metadata, or with an encoding this build does not know, are an error naming the channel.
pub fn read(path: &Path) -> Result<Vec<Recorded>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    if bytes.len() < 8 || &bytes[..8] != b"\x89MCAP0\r\n" {
        bail!("{}: not an MCAP file", path.display());
    }
    let mut out = vec![];
    let opts = mcap::read::Options::IgnoreEndMagic.into();
    let (sane, why) = sane_prefix(&bytes);
    if let Some(why) = &why {
        tracing::warn!(file = %path.display(), reason = %why, "reading the recording up to there");
    }
    // each channel's encoding is checked once, at its first message
    let mut checked = std::collections::HashSet::new();
    for m in mcap::MessageStream::new_with_options(&bytes[..sane], opts)
        .with_context(|| format!("{}: not a readable MCAP file", path.display()))?
    {
        let m = match m {
            Ok(m) => m,
            Err(e) if out.is_empty() => return Err(anyhow!("{}: {e}", path.display())),
            Err(e) => {
                tracing::warn!(file = %path.display(), error = %e, read = out.len(), "the recording ends early (cut short?): replaying what was read");
                break;
            }
        };
        let enc = m.channel.metadata.get(ENCODING_KEY).ok_or_else(|| {
            anyhow!("{}: channel {} has no {ENCODING_KEY} metadata: not an aip recording", path.display(), m.channel.topic)
        })?;
        if checked.insert(m.channel.id) {
            let w = WireEncoding::parse(enc).map_err(|e| anyhow!("{}: channel {}: {e}", path.display(), m.channel.topic))?;
            if !aip_msgs::reads_version(&w.schema, w.version) {
                let (file, topic) = (path.display(), &m.channel.topic);
                match aip_msgs::schema_version(&w.schema) {
                    Some(v) => bail!(
                        "{file}: channel {topic} holds {}/{}, and this build reads {} up to version {v} (recorded by a newer aip?)",
                        w.schema,
                        w.version,
                        w.schema
                    ),
                    None => bail!("{file}: channel {topic} holds {}/{}, a message type this build does not have", w.schema, w.version),
                }
            }
        }
        out.push(Recorded { t: m.log_time as f64 / 1e9, key: m.channel.topic.clone(), encoding: enc.clone(), payload: m.data.to_vec() });
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    Ok(out)
}

/// What [`recover`] read from its input and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// Messages copied.
    pub messages: u64,
    /// Channels copied.
    pub channels: usize,
    /// Metadata records copied.
    pub metadata: usize,
    /// Why the input ended before its end magic (a cut file), or `None` if it was complete.
    pub cut: Option<String>,
}

/// Rewrites the MCAP file `input` (complete, or cut short by a killed writer) into a complete,
/// indexed file `output`: the header, every metadata record, every schema and channel and every
/// message up to the last one that reads whole, in the order they were written, plus a metadata
/// record `aip.recovered` saying where they came from. `output` must not be `input`.
pub fn recover(input: &Path, output: &Path, chunk_size: u64) -> Result<Recovered> {
    let bytes = std::fs::read(input).with_context(|| format!("{}: cannot read", input.display()))?;
    if bytes.len() < 8 || &bytes[..8] != file::MAGIC {
        bail!("{}: not an MCAP file (no MCAP magic at the start)", input.display());
    }
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize())
        && a == b
    {
        bail!("{}: the output is the input; write the recovered file elsewhere", output.display());
    }
    let opts: mcap::read::Options = mcap::read::Options::IgnoreEndMagic;
    let (sane, mut cut) = sane_prefix(&bytes);
    if cut.is_none() && (!bytes.ends_with(file::MAGIC) || !matches!(mcap::Summary::read(&bytes), Ok(Some(_)))) {
        cut = Some("the data section is whole, but the summary or footer after it is missing or damaged".into());
    }
    let bytes = &bytes[..sane];
    // the header and the metadata records are outside chunks: one linear pass over the records
    let (mut profile, mut library) = (String::new(), String::new());
    let mut metadata = vec![];
    let reader = mcap::read::LinearReader::new_with_options(bytes, opts.into())
        .with_context(|| format!("{}: not a readable MCAP file", input.display()))?;
    for r in reader {
        match r {
            Ok(mcap::records::Record::Header(h)) => (profile, library) = (h.profile, h.library),
            Ok(mcap::records::Record::Metadata(m)) => metadata.push((m.name, m.metadata)),
            Ok(_) => {}
            Err(e) => {
                cut.get_or_insert_with(|| e.to_string());
                break;
            }
        }
    }
    let name = input.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut meta: Vec<(&str, BTreeMap<String, String>)> = metadata.iter().map(|(n, m)| (n.as_str(), m.clone())).collect();
    let provenance = BTreeMap::from([
        ("from".to_string(), name),
        ("cut".to_string(), cut.clone().unwrap_or_else(|| "no".into())),
        ("by".to_string(), LIBRARY.to_string()),
    ]);
    meta.push(("aip.recovered", provenance));
    let mut out = McapFile::create(output, &profile, &library, &meta, chunk_size)?;
    let (mut schemas, mut channels) = (HashMap::new(), HashMap::new());
    let mut messages = 0u64;
    let stream = mcap::MessageStream::new_with_options(bytes, opts.into())
        .with_context(|| format!("{}: not a readable MCAP file", input.display()))?;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                cut.get_or_insert_with(|| e.to_string());
                break;
            }
        };
        let channel = match channels.get(&m.channel.id) {
            Some(c) => *c,
            None => {
                let schema = match &m.channel.schema {
                    None => 0,
                    Some(s) => *schemas.entry(s.id).or_insert_with(|| out.add_schema(&s.name, &s.encoding, &s.data)),
                };
                let c = out.add_channel(schema, &m.channel.topic, &m.channel.message_encoding, &m.channel.metadata);
                channels.insert(m.channel.id, c);
                c
            }
        };
        out.write(channel, m.sequence, m.log_time, m.publish_time, &m.data)?;
        messages += 1;
    }
    out.finish()?;
    Ok(Recovered { messages, channels: channels.len(), metadata: metadata.len(), cut })
}

/// Publishes a recording on `session`, `speed` cell seconds per wall second (infinite: as fast
/// as possible), calling `progress(done, total)` now and then. Returns how many were published.
pub async fn replay(session: &zenoh::Session, messages: &[Recorded], speed: f64, mut progress: impl FnMut(usize, usize)) -> Result<usize> {
    if speed.is_nan() || speed <= 0.0 {
        bail!("--speed {speed}: must be a positive number (or inf)");
    }
    let t0 = messages.first().map(|m| m.t).unwrap_or(0.0);
    let start = tokio::time::Instant::now();
    let mut publishers: HashMap<&str, zenoh::pubsub::Publisher<'_>> = HashMap::new();
    for (i, m) in messages.iter().enumerate() {
        if speed.is_finite() {
            let due = start + Duration::from_secs_f64(((m.t - t0) / speed).max(0.0));
            tokio::time::sleep_until(due).await;
        }
        if !publishers.contains_key(m.key.as_str()) {
            let p = session.declare_publisher(m.key.clone()).await.map_err(|e| anyhow!("declare publisher {}: {e}", m.key))?;
            publishers.insert(m.key.as_str(), p);
        }
        let p = &publishers[m.key.as_str()];
        p.put(m.payload.clone())
            .encoding(zenoh::bytes::Encoding::from(m.encoding.as_str()))
            .await
            .map_err(|e| anyhow!("publish {}: {e}", m.key))?;
        if i % 1000 == 0 || i + 1 == messages.len() {
            progress(i + 1, messages.len());
        }
    }
    Ok(messages.len())
}

/// The binary: parse, open the node, record until SIGINT / SIGTERM, close the file.
pub fn main_entry() -> std::process::ExitCode {
    let cfg = Config::parse();
    aip_node::serve("recorder", &cfg.node, async |node| run(node, &cfg, aip_node::shutdown_signal()).await.map(|_| ()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_path_never_names_an_existing_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("aip.mcap");
        assert_eq!(free_path(&p), p);
        std::fs::write(&p, b"x").unwrap();
        assert_eq!(free_path(&p), dir.path().join("aip-1.mcap"));
        std::fs::write(dir.path().join("aip-1.mcap"), b"x").unwrap();
        assert_eq!(free_path(&p), dir.path().join("aip-2.mcap"));
        let bare = dir.path().join("rec");
        std::fs::write(&bare, b"x").unwrap();
        assert_eq!(free_path(&bare), dir.path().join("rec-1"));
    }
    use aip_msgs::{Clock, Handover, Keys, WristSample};

    fn sample_set() -> Vec<(String, String, Vec<u8>)> {
        let k = Keys::new("t").unwrap();
        let mut v = vec![];
        for i in 0..50u64 {
            let c = Clock { t: i as f64 * 0.1, time_scale: 1.0, seq: i };
            let (b, e) = aip_msgs::encode(&c, Codec::Postcard);
            v.push((k.clock(), e, b));
            let w = WristSample { stamp: i as f64 * 0.1 + 0.05, seq: i, position: [0.1, 0.2, i as f64] };
            let (b, e) = aip_msgs::encode(&w, if i % 2 == 0 { Codec::Postcard } else { Codec::Json });
            v.push((k.human_wrist(), e, b));
        }
        let h = Handover {
            step: 0,
            label: "FP".into(),
            interaction: "plate".into(),
            requested_at: 1.0,
            delivered_at: 3.0,
            wait_s: 2.0,
            pretriggered: true,
            correct: true,
            true_label: None,
        };
        let (b, e) = aip_msgs::encode(&h, Codec::Postcard);
        v.push((k.task_handover(), e, b));
        v
    }

    #[test]
    fn records_reads_back_and_rejects_what_does_not_fit_its_key() {
        for format in [Format::Json, Format::Raw] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("r.mcap");
            let mut rec = Recorder::create(&path, format, 4096).unwrap();
            for (k, e, b) in sample_set() {
                rec.record(&k, &e, &b).unwrap();
            }
            // garbage, a wrong schema on a key, an unknown key, an unknown version: not recorded
            assert!(rec.record("aip/t/clock", "application/octet-stream;aip.Clock/1", &[1, 2]).is_err());
            let (b, e) = aip_msgs::encode(&Clock { t: 0.0, time_scale: 1.0, seq: 0 }, Codec::Postcard);
            assert!(rec.record("aip/t/human/wrist", &e, &b).unwrap_err().contains("aip.WristSample"));
            assert!(rec.record("aip/t/nothing", &e, &b).is_err());
            assert!(rec.record("aip/t/clock", "application/octet-stream;aip.Clock/9", &b).is_err());
            // a NaN in a postcard payload: rejected by name (JSON would have written null)
            let (b, e) = aip_msgs::encode(&WristSample { stamp: 1.0, seq: 0, position: [f64::NAN, 0.0, 0.0] }, Codec::Postcard);
            let err = rec.record("aip/t/human/wrist", &e, &b).unwrap_err();
            assert!(err.contains("position[0] is NaN"), "{err}");
            assert_eq!(rec.counts().rejected, 5);
            let counts = rec.finish().unwrap();
            assert_eq!(counts.per_key["aip/t/clock"], 50);
            assert_eq!(counts.per_key["aip/t/human/wrist"], 50);
            let back = read(&path).unwrap();
            assert_eq!(back.len(), 101);
            assert!(back.windows(2).all(|w| w[0].t <= w[1].t), "log-time order");
            // every message decodes by its recorded encoding to what was sent
            let wrist: Vec<WristSample> =
                back.iter().filter(|m| m.key == "aip/t/human/wrist").map(|m| aip_msgs::decode(&m.encoding, &m.payload).unwrap()).collect();
            assert_eq!(wrist.len(), 50);
            assert_eq!(wrist[7].position, [0.1, 0.2, 7.0]);
            // a message without a stamp is logged at the latest clock
            assert!((back.iter().find(|m| m.key == "aip/t/task/handover").unwrap().t - 4.9).abs() < 1e-9);
        }
    }

    /// A payload of an earlier version that the type still reads (here `aip.SimEvent/1`, from an
    /// arm-sim before `asked_again`) is recorded and read back: a raw recording keeps it as sent.
    #[test]
    fn an_earlier_version_a_type_still_reads_is_recorded_and_read_back() {
        use aip_msgs::{SimEvent, SimEventKind};
        let e = SimEvent { stamp: 2.0, seq: 1, event: SimEventKind::PutBack { label: "FP".into() } };
        for format in [Format::Json, Format::Raw] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("v1.mcap");
            let mut rec = Recorder::create(&path, format, 4096).unwrap();
            let b = aip_msgs::codec::encode_bytes(&e, Codec::Postcard);
            rec.record("aip/t/sim/event", "application/octet-stream;aip.SimEvent/1", &b).unwrap();
            rec.finish().unwrap();
            let back = read(&path).unwrap();
            assert_eq!(back.len(), 1, "{format:?}");
            assert_eq!(aip_msgs::decode::<SimEvent>(&back[0].encoding, &back[0].payload).unwrap(), e, "{format:?}");
        }
    }

    /// A channel of a version this build does not read (a newer sender's), or of a type it does
    /// not have, is an error naming the file, the channel and what this build reads.
    #[test]
    fn a_newer_version_or_an_unknown_type_is_refused_by_channel() {
        let dir = tempfile::tempdir().unwrap();
        for (name, wire, why) in [
            ("newer.mcap", "application/json;aip.SimEvent/99", "holds aip.SimEvent/99, and this build reads aip.SimEvent up to version 2"),
            ("unknown.mcap", "application/json;aip.Nothing/1", "holds aip.Nothing/1, a message type this build does not have"),
        ] {
            let path = dir.path().join(name);
            let mut f = McapFile::create(&path, "aip", LIBRARY, &[], 4096).unwrap();
            let meta = BTreeMap::from([(ENCODING_KEY.to_string(), wire.to_string())]);
            let c = f.add_channel(0, "aip/t/sim/event", "json", &meta);
            f.write(c, 0, 1_000_000_000, 1_000_000_000, b"{}").unwrap();
            f.finish().unwrap();
            let e = read(&path).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains("channel aip/t/sim/event") && e.contains(why), "{e}");
        }
    }

    #[test]
    fn a_killed_recording_is_complete_up_to_its_last_flush_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.mcap");
        let mut rec = Recorder::create(&path, Format::Json, 1 << 20).unwrap();
        let set = sample_set();
        for (k, e, b) in &set[..60] {
            rec.record(k, e, b).unwrap();
        }
        rec.flush().unwrap();
        for (k, e, b) in &set[60..] {
            rec.record(k, e, b).unwrap();
        }
        // killed: never finished; what was flushed is on disk, as a complete, indexed file
        std::mem::forget(rec);
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(summary.stats.unwrap().message_count, 60);
        assert_eq!(read(&path).unwrap().len(), 60);
        std::fs::write(dir.path().join("x.mcap"), b"not mcap at all").unwrap();
        let e = read(&dir.path().join("x.mcap")).unwrap_err().to_string();
        assert!(e.contains("x.mcap") && e.contains("not an MCAP"), "{e}");
        let e = recover(&dir.path().join("x.mcap"), &dir.path().join("y.mcap"), 4096).unwrap_err().to_string();
        assert!(e.contains("x.mcap") && e.contains("not an MCAP"), "{e}");
        let e = recover(&path, &path, 4096).unwrap_err().to_string();
        assert!(e.contains("the output is the input"), "{e}");
    }

    /// A chunk whose stated size is absurd (a flipped bit) ends what is read, with the reason,
    /// instead of an allocation that aborts the process.
    #[test]
    fn a_chunk_claiming_exabytes_is_where_reading_stops() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut rec = Recorder::create(&path, Format::Raw, 1024).unwrap();
        for (k, e, b) in sample_set() {
            rec.record(&k, &e, &b).unwrap();
        }
        rec.finish().unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        assert_eq!(sane_prefix(&bytes), (sane_prefix(&bytes).0, None));
        // the second chunk's uncompressed size, set to 2^61
        let chunks: Vec<usize> = (0..bytes.len() - 9).filter(|&p| bytes[p] == 0x06 && sane_prefix(&bytes[..p]).0 == p).collect();
        let second = chunks[1];
        bytes[second + 9 + 16..second + 9 + 24].copy_from_slice(&(1u64 << 61).to_le_bytes());
        let (n, why) = sane_prefix(&bytes);
        assert_eq!(n, second);
        assert!(why.unwrap().contains("claims 2305843009213693952 bytes uncompressed"));
        std::fs::write(&path, &bytes).unwrap();
        let first = read(&path).unwrap();
        assert!(!first.is_empty() && first.len() < 101, "the first chunk's messages: {}", first.len());
        let r = recover(&path, &dir.path().join("fixed.mcap"), 1024).unwrap();
        assert_eq!(r.messages as usize, first.len());
        assert!(r.cut.unwrap().contains("uncompressed"));
    }

    /// The messages of a file in the order they were written.
    fn read_unsorted(path: &Path) -> Vec<Recorded> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let encoding = m.channel.metadata[ENCODING_KEY].clone();
                Recorded { t: m.log_time as f64 / 1e9, key: m.channel.topic.clone(), encoding, payload: m.data.to_vec() }
            })
            .collect()
    }

    /// A file cut at any byte (a writer killed inside a write) is read up to its last whole
    /// chunk, and `recover` makes it a complete, indexed file with exactly those messages.
    #[test]
    fn a_file_cut_anywhere_is_read_and_recovered_up_to_its_last_whole_chunk() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("whole.mcap");
        let mut rec = Recorder::create(&path, Format::Raw, 1024).unwrap();
        for (k, e, b) in sample_set() {
            rec.record(&k, &e, &b).unwrap();
        }
        rec.finish().unwrap();
        let whole = std::fs::read(&path).unwrap();
        let all = read(&path).unwrap();
        assert_eq!(all.len(), 101);
        let r = recover(&path, &dir.path().join("again.mcap"), 1024).unwrap();
        assert_eq!((r.messages, r.channels, r.metadata, r.cut.is_none()), (101, 4, 1, true), "{r:?}");
        let mut last = usize::MAX;
        for cut_at in (9..whole.len()).step_by(37) {
            let cut = dir.path().join("cut.mcap");
            std::fs::write(&cut, &whole[..cut_at]).unwrap();
            let out = dir.path().join("rec.mcap");
            let r = recover(&cut, &out, 1024).unwrap_or_else(|e| panic!("cut at {cut_at}: {e:#}"));
            let fixed = std::fs::read(&out).unwrap();
            let summary = mcap::Summary::read(&fixed).unwrap().expect("a summary");
            assert_eq!(summary.stats.unwrap().message_count, r.messages);
            // what is read is what was written, message for message, up to the cut
            let back = read(&out).unwrap();
            assert_eq!(back.len() as u64, r.messages);
            let mut prefix: Vec<Recorded> = read_unsorted(&path).into_iter().take(back.len()).collect();
            prefix.sort_by(|a, b| a.t.total_cmp(&b.t));
            assert_eq!(back, prefix, "cut at {cut_at}");
            let linear = read(&cut).map(|v| v.len()).unwrap_or(0);
            assert_eq!(linear as u64, r.messages, "cut at {cut_at}: read and recover agree");
            assert!(last == usize::MAX || linear >= last, "more bytes never read fewer messages");
            last = linear;
            let meta = mcap::read::LinearReader::new(&fixed)
                .unwrap()
                .filter_map(|r| match r.unwrap() {
                    mcap::records::Record::Metadata(m) => Some(m.name),
                    _ => None,
                })
                .collect::<Vec<_>>();
            assert!(meta.contains(&"aip.recovered".to_string()), "{meta:?}");
        }
        assert_eq!(last, 101, "the whole file minus its last bytes still holds every chunk");
    }
}
