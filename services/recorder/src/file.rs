//! An MCAP file that is complete after every flush: a recorder killed at any moment (SIGKILL, a
//! power cut of the process, a panic) leaves a file that every MCAP reader opens, indexed
//! readers included, holding every message up to the last closed chunk.
//!
//! How: the data section grows by whole chunks. Messages gather in memory per channel (a
//! channel's messages compress far better beside their own kind); a flush compresses them into
//! chunks (zstd, multithreaded; a channel holding little shares a chunk with the others) and
//! builds the chunk records, their message indexes, then a fresh `DataEnd`, summary (schemas,
//! channels, statistics, chunk and metadata indexes) and footer, and writes all of it in one
//! `write` at the end of the data section, over the previous summary. Schema and channel
//! records stand outside the chunks, written just ahead of the first chunk that needs them.
//! Chunks of different channels cover overlapping times: indexed readers merge them by log
//! time (MCAP allows this); [`crate::read`] sorts what it reads linearly. The file only grows, so a reader always finds a
//! footer that points at a summary describing chunks that are all on disk. (The `mcap` crate's
//! seeking writer streams a chunk into the file and patches its length at the end: killed
//! mid-chunk it left a length of `u64::MAX` that indexed readers cannot get past.)
//!
//! The only window left is the `write` itself: if the process dies inside it, the tail is a mix
//! of old and new bytes and the footer is gone. Linear readers (`aip replay`, `aip recover`)
//! still read every chunk before it; `aip recover IN OUT` rewrites such a file complete.
//! A flush is a `write`, not an `fsync`: what it wrote survives the process, not the machine;
//! [`McapFile::sync`] (called by [`McapFile::finish`]) goes to the disk.
//!
//! Record layouts follow the MCAP specification (<https://mcap.dev/spec>): every record is an
//! opcode byte, a little-endian `u64` length and its fields; strings are a `u32` length and
//! UTF-8; maps a `u32` byte length and their entries.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// The MCAP magic that starts and ends a file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const DATA_END: u8 = 0x0F;
}

/// Little-endian field writer for one record's body.
#[derive(Default)]
struct Body(Vec<u8>);

impl Body {
    fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.0.extend_from_slice(s.as_bytes());
        self
    }
    fn bytes32(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
        self
    }
    fn string_map(&mut self, m: &BTreeMap<String, String>) -> &mut Self {
        let mut inner = Body::default();
        for (k, v) in m {
            inner.str(k).str(v);
        }
        self.bytes32(&inner.0)
    }
    fn u16_u64_map(&mut self, m: &BTreeMap<u16, u64>) -> &mut Self {
        let mut inner = Body::default();
        for (k, v) in m {
            inner.u16(*k).u64(*v);
        }
        self.bytes32(&inner.0)
    }
}

/// Appends the record `opcode` with `body` to `out`.
fn record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
}

impl Schema {
    fn write(&self, out: &mut Vec<u8>) {
        let mut b = Body::default();
        b.u16(self.id).str(&self.name).str(&self.encoding).bytes32(&self.data);
        record(out, op::SCHEMA, &b.0);
    }
}

impl Channel {
    fn write(&self, out: &mut Vec<u8>) {
        let mut b = Body::default();
        b.u16(self.id).u16(self.schema_id).str(&self.topic).str(&self.message_encoding).string_map(&self.metadata);
        record(out, op::CHANNEL, &b.0);
    }
}

/// One channel's records waiting for a chunk, uncompressed: a channel's messages compress far
/// better side by side with their own kind than interleaved with other channels' (an assembly's
/// recording: 1.8 MB smaller at the same level).
#[derive(Default)]
struct Pending {
    records: Vec<u8>,
    /// (log time, offset in `records`) per message.
    index: Vec<(u64, u64)>,
    start: u64,
    end: u64,
}

/// A closed chunk, compressed, waiting to be written.
struct ClosedChunk {
    compressed: Vec<u8>,
    len: u64,
    crc: u32,
    start: u64,
    end: u64,
    messages: u64,
    index: BTreeMap<u16, Vec<(u64, u64)>>,
}

impl ClosedChunk {
    /// The records of `parts` (channel, its pending records) side by side in one chunk, zstd at
    /// [`COMPRESSION_LEVEL`] on `workers` threads.
    fn close(parts: Vec<(u16, Pending)>, workers: u32) -> std::io::Result<Self> {
        let len: usize = parts.iter().map(|(_, p)| p.records.len()).sum();
        let mut raw = Vec::with_capacity(len);
        let (mut start, mut end, mut messages) = (u64::MAX, 0, 0);
        let mut index = BTreeMap::new();
        for (channel, p) in parts {
            let base = raw.len() as u64;
            raw.extend_from_slice(&p.records);
            if !p.index.is_empty() {
                (start, end) = (start.min(p.start), end.max(p.end));
                messages += p.index.len() as u64;
                index.insert(channel, p.index.into_iter().map(|(t, o)| (t, o + base)).collect());
            }
        }
        let mut encoder = zstd::stream::write::Encoder::new(Vec::with_capacity(len / 8), COMPRESSION_LEVEL)?;
        if workers > 1 {
            encoder.multithread(workers)?;
        }
        encoder.write_all(&raw)?;
        let compressed = encoder.finish()?;
        if messages == 0 {
            start = 0;
        }
        Ok(ClosedChunk { compressed, len: raw.len() as u64, crc: crc32fast::hash(&raw), start, end, messages, index })
    }
}

/// The zstd level of the chunks. Measured on an assembly's recording (`aip cell --user 19`):
/// level 3 (zstd's default) makes the chunks 16.9 MB, level 9 15.4 MB (interleaved channels);
/// compressing at 170-250 MB/s on this data, far above what a cell publishes (about 10 MB/s at
/// `--time-scale max`). Levels 15 and above compress at 3-25 MB/s: too slow to keep up.
pub const COMPRESSION_LEVEL: i32 = 9;

/// A channel's pending records go into a chunk of their own at a flush when they reach this
/// share of the chunk size; smaller ones share one chunk (a recorder at real time flushing every
/// second would otherwise write a tiny chunk per channel per second).
const ALONE_SHARE: usize = 16;

/// What the file holds so far, for the statistics record.
#[derive(Default, Clone, Copy)]
struct Totals {
    messages: u64,
    chunks: u32,
    start: u64,
    end: u64,
}

/// A chunked, zstd-compressed MCAP file that is a complete MCAP file after every
/// [`McapFile::flush`] (module docs).
pub struct McapFile {
    file: File,
    path: PathBuf,
    /// Where the data section ends (the next chunk goes here, over the summary).
    data_end: u64,
    chunk_size: usize,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    /// Schema and channel records not yet in the file: written ahead of the next chunks.
    meta: Vec<u8>,
    /// Per channel, the records not yet in a chunk.
    open: BTreeMap<u16, Pending>,
    /// Closed chunks whose write failed, written first at the next flush.
    pending: Vec<ClosedChunk>,
    workers: u32,
    chunk_indexes: Vec<Vec<u8>>,
    metadata_indexes: Vec<Vec<u8>>,
    per_channel: BTreeMap<u16, u64>,
    totals: Totals,
}

impl McapFile {
    /// Creates (or replaces) `path` with the header and `metadata` records (name, key/values);
    /// the file is complete (and empty of messages) when this returns. Each channel's messages
    /// gather apart; a channel's chunk is closed when its uncompressed records reach
    /// `chunk_size` bytes, and every channel's at every [`McapFile::flush`] (those holding less
    /// than a sixteenth of `chunk_size` then share one chunk).
    pub fn create(
        path: &Path,
        profile: &str,
        library: &str,
        metadata: &[(&str, BTreeMap<String, String>)],
        chunk_size: u64,
    ) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("{}: cannot create", path.display()))?;
        // zstd's worker threads: as many as the machine has cores, at most 4
        let workers = std::thread::available_parallelism().map(|n| n.get().min(4) as u32).unwrap_or(1);
        let mut head = MAGIC.to_vec();
        let mut b = Body::default();
        b.str(profile).str(library);
        record(&mut head, op::HEADER, &b.0);
        let mut metadata_indexes = vec![];
        for (name, map) in metadata {
            let offset = head.len() as u64;
            let mut b = Body::default();
            b.str(name).string_map(map);
            record(&mut head, op::METADATA, &b.0);
            let mut ix = Body::default();
            ix.u64(offset).u64(head.len() as u64 - offset).str(name);
            metadata_indexes.push(ix.0);
        }
        let mut f = McapFile {
            file,
            path: path.to_path_buf(),
            data_end: 0,
            chunk_size: chunk_size.max(1024) as usize,
            schemas: vec![],
            channels: vec![],
            meta: vec![],
            open: BTreeMap::new(),
            pending: vec![],
            workers,
            chunk_indexes: vec![],
            metadata_indexes,
            per_channel: BTreeMap::new(),
            totals: Totals::default(),
        };
        f.write_tail(head)?;
        Ok(f)
    }

    /// Adds a schema; returns its id (1, 2, ...; 0 means "no schema" in MCAP).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        let id = self.schemas.len() as u16 + 1;
        let s = Schema { id, name: name.to_string(), encoding: encoding.to_string(), data: data.to_vec() };
        s.write(&mut self.meta);
        self.schemas.push(s);
        id
    }

    /// Adds a channel on `topic` (schema 0: none); returns its id.
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, message_encoding: &str, metadata: &BTreeMap<String, String>) -> u16 {
        let id = self.channels.len() as u16;
        let c =
            Channel { id, schema_id, topic: topic.to_string(), message_encoding: message_encoding.to_string(), metadata: metadata.clone() };
        c.write(&mut self.meta);
        self.channels.push(c);
        id
    }

    /// How many channels there are (the next channel's id).
    pub fn channel_count(&self) -> usize {
        self.channels.len()
    }

    /// Writes one message on `channel`; the channel's chunk is closed and written when it is
    /// full. An error is either a channel never added (nothing written) or a failed write of the
    /// full chunk: then the message is kept, with the whole chunk, for the next flush.
    pub fn write(&mut self, channel: u16, sequence: u32, log_time: u64, publish_time: u64, data: &[u8]) -> Result<()> {
        anyhow::ensure!((channel as usize) < self.channels.len(), "channel {channel} was never added");
        let p = self.open.entry(channel).or_default();
        if p.index.is_empty() {
            (p.start, p.end) = (log_time, log_time);
        }
        p.start = p.start.min(log_time);
        p.end = p.end.max(log_time);
        p.index.push((log_time, p.records.len() as u64));
        let mut b = Body::default();
        b.u16(channel).u32(sequence).u64(log_time).u64(publish_time);
        p.records.push(op::MESSAGE);
        p.records.extend_from_slice(&((b.0.len() + data.len()) as u64).to_le_bytes());
        p.records.extend_from_slice(&b.0);
        p.records.extend_from_slice(data);
        *self.per_channel.entry(channel).or_insert(0) += 1;
        if p.records.len() >= self.chunk_size {
            let p = self.open.remove(&channel).expect("just filled");
            let closed = ClosedChunk::close(vec![(channel, p)], self.workers).with_context(|| format!("{}: zstd", self.path.display()))?;
            self.pending.push(closed);
            self.write_pending()?;
        }
        Ok(())
    }

    /// Closes every channel's open chunk and writes them with a new summary and footer: from
    /// here on the file is complete with every message written so far. A channel holding at
    /// least a sixteenth of the chunk size gets a chunk of its own; the others share one.
    /// Nothing to do when no record is pending. When the write fails, the closed chunks are
    /// kept and written first by the next flush (nothing accepted is dropped), and the file on
    /// disk is as it was before, unless the failure was partway through the write.
    pub fn flush(&mut self) -> Result<()> {
        // chunks whose write failed go first; while they cannot be written, the open records
        // stay open and keep what they accepted
        self.write_pending()?;
        if self.open.is_empty() {
            return Ok(());
        }
        let (alone, shared): (Vec<_>, Vec<_>) =
            std::mem::take(&mut self.open).into_iter().partition(|(_, p)| p.records.len() >= self.chunk_size / ALONE_SHARE);
        let zstd = || format!("{}: zstd", self.path.display());
        for part in alone {
            self.pending.push(ClosedChunk::close(vec![part], self.workers).with_context(zstd)?);
        }
        if !shared.is_empty() {
            self.pending.push(ClosedChunk::close(shared, self.workers).with_context(zstd)?);
        }
        self.write_pending()
    }

    /// Writes the pending closed chunks, if any, in one write; on failure they stay pending.
    fn write_pending(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let (totals, indexes) = (self.totals, self.chunk_indexes.len());
        // the schema and channel records added since the last write go first: a linear reader
        // meets a channel before its messages
        let mut out = self.meta.clone();
        let pending = std::mem::take(&mut self.pending);
        for chunk in &pending {
            self.append_chunk(&mut out, chunk);
        }
        let written = self.write_tail(out);
        if written.is_ok() {
            self.meta.clear();
        } else {
            self.totals = totals;
            self.chunk_indexes.truncate(indexes);
            self.pending = pending;
        }
        written
    }

    /// Appends `chunk`'s record and message indexes to `out` (which will be written at the end of
    /// the data section), and its chunk index to the summary's.
    fn append_chunk(&mut self, out: &mut Vec<u8>, chunk: &ClosedChunk) {
        let compressed = &chunk.compressed;
        let at = self.data_end + out.len() as u64;
        let mut b = Body::default();
        b.u64(chunk.start).u64(chunk.end).u64(chunk.len).u32(chunk.crc).str("zstd");
        b.u64(compressed.len() as u64);
        b.0.extend_from_slice(compressed);
        let before = out.len();
        record(out, op::CHUNK, &b.0);
        let chunk_length = (out.len() - before) as u64;
        let mut index_offsets = BTreeMap::new();
        for (channel, entries) in &chunk.index {
            index_offsets.insert(*channel, self.data_end + out.len() as u64);
            let mut inner = Body::default();
            for (t, off) in entries {
                inner.u64(*t).u64(*off);
            }
            let mut b = Body::default();
            b.u16(*channel).bytes32(&inner.0);
            record(out, op::MESSAGE_INDEX, &b.0);
        }
        let mut ix = Body::default();
        ix.u64(chunk.start).u64(chunk.end).u64(at).u64(chunk_length).u16_u64_map(&index_offsets);
        ix.u64((out.len() - before) as u64 - chunk_length).str("zstd").u64(compressed.len() as u64).u64(chunk.len);
        if chunk.messages > 0 {
            let t = &mut self.totals;
            if t.messages == 0 {
                (t.start, t.end) = (chunk.start, chunk.end);
            }
            t.start = t.start.min(chunk.start);
            t.end = t.end.max(chunk.end);
            t.messages += chunk.messages;
        }
        self.totals.chunks += 1;
        self.chunk_indexes.push(ix.0);
    }

    /// Writes `data` (new data-section records) at the end of the data section, followed by a
    /// fresh data end, summary and footer, in one write.
    fn write_tail(&mut self, data: Vec<u8>) -> Result<()> {
        let mut out = data;
        let data_end = self.data_end + out.len() as u64;
        record(&mut out, op::DATA_END, &0u32.to_le_bytes()); // CRC 0: not computed
        let summary_start = self.data_end + out.len() as u64;
        for s in &self.schemas {
            s.write(&mut out);
        }
        for c in &self.channels {
            c.write(&mut out);
        }
        let t = self.totals;
        let mut st = Body::default();
        st.u64(t.messages).u16(self.schemas.len() as u16).u32(self.channels.len() as u32).u32(0);
        st.u32(self.metadata_indexes.len() as u32).u32(t.chunks).u64(t.start).u64(t.end).u16_u64_map(&self.per_channel);
        record(&mut out, op::STATISTICS, &st.0);
        for ix in &self.chunk_indexes {
            record(&mut out, op::CHUNK_INDEX, ix);
        }
        for ix in &self.metadata_indexes {
            record(&mut out, op::METADATA_INDEX, ix);
        }
        let mut footer = Body::default();
        footer.u64(summary_start).u64(0).u32(0); // no summary offsets, summary CRC not computed
        record(&mut out, op::FOOTER, &footer.0);
        out.extend_from_slice(MAGIC);
        let ctx = || format!("{}: cannot write", self.path.display());
        self.file.seek(SeekFrom::Start(self.data_end)).with_context(ctx)?;
        self.file.write_all(&out).with_context(ctx)?;
        self.data_end = data_end;
        Ok(())
    }

    /// Appends a metadata record (`name`, key/values) to the data section, after the messages
    /// written so far (the open chunk is closed first), and indexes it in the summary.
    pub fn add_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        self.flush()?;
        let mut out = vec![];
        let mut b = Body::default();
        b.str(name).string_map(map);
        record(&mut out, op::METADATA, &b.0);
        let mut ix = Body::default();
        ix.u64(self.data_end).u64(out.len() as u64).str(name);
        self.metadata_indexes.push(ix.0);
        let written = self.write_tail(out);
        if written.is_err() {
            self.metadata_indexes.pop();
        }
        written
    }

    /// Flushes and asks the OS to put the file on the disk.
    pub fn sync(&mut self) -> Result<()> {
        self.flush()?;
        self.file.sync_data().with_context(|| format!("{}: cannot sync", self.path.display()))
    }

    /// Flushes, syncs and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.sync()
    }

    /// Messages written so far (flushed or not).
    pub fn message_count(&self) -> u64 {
        self.totals.messages
            + self.open.values().map(|p| p.index.len() as u64).sum::<u64>()
            + self.pending.iter().map(|c| c.messages).sum::<u64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> Vec<(&'static str, BTreeMap<String, String>)> {
        vec![("aip", BTreeMap::from([("format".to_string(), "aip-recording/1".to_string())]))]
    }

    /// Every message of `bytes` through the mcap crate's linear reader (checks each chunk's CRC).
    fn linear(bytes: &[u8]) -> Vec<(String, u32, u64, Vec<u8>)> {
        mcap::MessageStream::new(bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.sequence, m.log_time, m.data.to_vec())
            })
            .collect()
    }

    #[test]
    fn the_file_is_complete_after_creation_and_after_every_flush() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.mcap");
        let mut f = McapFile::create(&path, "aip", "test", &meta(), 1 << 20).unwrap();
        let summary = mcap::Summary::read(&std::fs::read(&path).unwrap()).unwrap().expect("a summary from the start");
        assert_eq!(summary.stats.as_ref().unwrap().message_count, 0);
        let s = f.add_schema("aip.Clock", "jsonschema", b"{}");
        let a = f.add_channel(s, "aip/t/clock", "json", &BTreeMap::from([("aip.encoding".into(), "x".into())]));
        let b = f.add_channel(0, "aip/t/raw", "postcard", &BTreeMap::new());
        let mut sent = vec![];
        for i in 0..30u32 {
            let (ch, topic) = if i % 3 == 0 { (b, "aip/t/raw") } else { (a, "aip/t/clock") };
            let data = format!("{{\"t\":{i}}}").into_bytes();
            f.write(ch, i, 1_000 * i as u64, 1_000 * i as u64, &data).unwrap();
            sent.push((topic.to_string(), i, 1_000 * i as u64, data));
            if i % 10 == 9 {
                f.flush().unwrap();
                // the file on disk, as a killed writer would leave it, is whole: the indexed
                // summary (what seeking readers use) and the linear read agree with what was sent
                let bytes = std::fs::read(&path).unwrap();
                assert_eq!(&bytes[bytes.len() - 8..], MAGIC);
                let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
                let stats = summary.stats.as_ref().unwrap();
                assert_eq!(stats.message_count, i as u64 + 1);
                assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
                assert_eq!(stats.message_end_time, 1_000 * i as u64);
                assert_eq!(summary.channels.len(), 2);
                let mut indexed = 0;
                for ci in &summary.chunk_indexes {
                    for m in summary.stream_chunk(&bytes, ci).unwrap() {
                        m.unwrap();
                        indexed += 1;
                    }
                    // the message indexes point at the messages
                    let ix = summary.read_message_indexes(&bytes, ci).unwrap();
                    assert_eq!(ix.values().map(|v| v.len()).sum::<usize>(), summary.stream_chunk(&bytes, ci).unwrap().count());
                    for e in ix.values().flatten() {
                        assert_eq!(summary.seek_message(&bytes, ci, e).unwrap().log_time, e.log_time);
                    }
                }
                assert_eq!(indexed, i + 1);
                // each channel's messages in the order sent; across channels, in log time
                // order once sorted (the chunks of different channels overlap in time)
                let mut read = linear(&bytes);
                for topic in ["aip/t/raw", "aip/t/clock"] {
                    let of = |v: &[(String, u32, u64, Vec<u8>)]| v.iter().filter(|m| m.0 == topic).cloned().collect::<Vec<_>>();
                    assert_eq!(of(&read), of(&sent));
                }
                read.sort_by_key(|m| m.2);
                assert_eq!(read, sent);
            }
        }
        // unflushed messages are not on disk; finish writes them
        f.write(a, 99, 99_000, 99_000, b"{}").unwrap();
        assert_eq!(linear(&std::fs::read(&path).unwrap()).len(), 30);
        assert_eq!(f.message_count(), 31);
        f.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(linear(&bytes).len(), 31);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.stats.unwrap().channel_message_counts, BTreeMap::from([(a, 21), (b, 10)]));
    }

    #[test]
    fn a_busy_channel_gets_chunks_of_its_own_and_quiet_ones_share_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.mcap");
        let mut f = McapFile::create(&path, "aip", "test", &[], 8 << 10).unwrap();
        let busy = f.add_channel(0, "busy", "raw", &BTreeMap::new());
        let quiet: Vec<u16> = (0..3).map(|i| f.add_channel(0, &format!("quiet{i}"), "raw", &BTreeMap::new())).collect();
        for i in 0..200u32 {
            f.write(busy, i, i as u64, i as u64, &[1u8; 100]).unwrap();
            if i % 50 == 0 {
                for q in &quiet {
                    f.write(*q, i, i as u64, i as u64, b"q").unwrap();
                }
            }
            if i % 100 == 99 {
                f.flush().unwrap();
            }
        }
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let channels: Vec<Vec<u16>> = summary.chunk_indexes.iter().map(|c| c.message_index_offsets.keys().copied().collect()).collect();
        // between two flushes the busy channel fills a chunk alone (8 KiB: 63 messages of 131
        // bytes) and the flush closes its rest alone (37 messages, more than 512 bytes) and the
        // quiet channels' few messages together
        assert_eq!(channels.iter().filter(|c| **c == vec![busy]).count(), 4, "{channels:?}");
        assert_eq!(channels.iter().filter(|c| **c == quiet).count(), 2, "{channels:?}");
        assert_eq!(channels.len(), 6);
        assert_eq!(linear(&bytes).len(), 200 + 4 * 3);
    }

    #[test]
    fn a_write_that_fails_loses_nothing_and_the_next_flush_writes_it_all() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.mcap");
        let mut f = McapFile::create(&path, "aip", "test", &[], 4096).unwrap();
        let a = f.add_channel(0, "a", "raw", &BTreeMap::new());
        for i in 0..10u32 {
            f.write(a, i, i as u64, i as u64, b"before").unwrap();
        }
        f.flush().unwrap();
        let good = std::fs::read(&path).unwrap();
        // the disk fills up (every write now fails with ENOSPC)
        let real = std::mem::replace(&mut f.file, File::options().write(true).open("/dev/full").unwrap());
        let b = f.add_channel(0, "b", "raw", &BTreeMap::new());
        let mut failed = 0;
        for i in 10..100u32 {
            // b's messages fill a chunk of their own (4 KiB) that cannot be written
            if f.write(b, i, i as u64, i as u64, &[9u8; 100]).is_err() {
                failed += 1;
            }
            f.write(a, i, i as u64, i as u64, b"during").unwrap_or(());
        }
        assert!(failed > 0, "a full chunk's write reports the failure");
        assert!(f.flush().is_err());
        assert_eq!(std::fs::read(&path).unwrap(), good, "the file on disk is as it was");
        assert_eq!(f.message_count(), 10 + 2 * 90);
        // space again: the next flush writes everything accepted, channel b's record first
        f.file = real;
        f.flush().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let read = linear(&bytes);
        assert_eq!(read.len(), 10 + 2 * 90);
        assert_eq!(read.iter().filter(|m| m.0 == "b").count(), 90);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.stats.unwrap().message_count, 190);
        assert_eq!(summary.channels.len(), 2);
    }

    #[test]
    fn a_full_chunk_is_written_without_a_flush() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.mcap");
        let mut f = McapFile::create(&path, "aip", "test", &[], 1024).unwrap();
        let c = f.add_channel(0, "k", "raw", &BTreeMap::new());
        for i in 0..100u32 {
            f.write(c, i, i as u64, i as u64, &[7u8; 100]).unwrap();
        }
        let summary = mcap::Summary::read(&std::fs::read(&path).unwrap()).unwrap().unwrap();
        assert!(summary.chunk_indexes.len() >= 9, "{} chunks", summary.chunk_indexes.len());
        assert!(summary.stats.unwrap().message_count >= 90);
        assert!(f.write(5, 0, 0, 0, b"").unwrap_err().to_string().contains("channel 5"));
    }
}
