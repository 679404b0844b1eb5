//! An MCAP file that is complete after every flush: a recorder killed at any moment (SIGKILL, a
//! power cut of the process, a panic) leaves a file that every MCAP reader opens, indexed
//! readers included, holding every message up to the last closed chunk.
//!
//! How: the data section grows by whole chunks. Records go into the open chunk's zstd stream
//! (in memory, multithreaded) as they come; each flush finishes that stream and builds the chunk
//! record, its message indexes, then a fresh `DataEnd`, summary (schemas, channels, statistics,
//! chunk and metadata indexes) and footer, and writes all of it in one `write` at the end of the
//! data section, over the previous summary. The file only grows, so a reader always finds a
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

/// The chunk being filled: its records go straight into a zstd stream (multithreaded, so the
/// compression runs beside the recorder rather than in a burst when the chunk closes), with
/// their CRC and length; and, per channel, where each message is.
struct OpenChunk {
    encoder: zstd::stream::write::Encoder<'static, Vec<u8>>,
    crc: crc32fast::Hasher,
    len: u64,
    start: u64,
    end: u64,
    messages: u64,
    index: BTreeMap<u16, Vec<(u64, u64)>>,
    /// Records appended since the last write to the encoder (a few KiB: one syscall-free
    /// `write` to zstd per batch instead of per field).
    buf: Vec<u8>,
}

impl OpenChunk {
    fn new(workers: u32) -> std::io::Result<Self> {
        let mut encoder = zstd::stream::write::Encoder::new(Vec::new(), COMPRESSION_LEVEL)?;
        if workers > 1 {
            encoder.multithread(workers)?;
        }
        Ok(OpenChunk { encoder, crc: crc32fast::Hasher::new(), len: 0, start: 0, end: 0, messages: 0, index: BTreeMap::new(), buf: vec![] })
    }

    fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The uncompressed offset of the next record.
    fn offset(&self) -> u64 {
        self.len
    }

    fn push(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.crc.update(bytes);
        self.len += bytes.len() as u64;
        self.buf.extend_from_slice(bytes);
        if self.buf.len() >= 64 << 10 {
            self.encoder.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    fn close(mut self) -> std::io::Result<ClosedChunk> {
        self.encoder.write_all(&self.buf)?;
        let compressed = self.encoder.finish()?;
        Ok(ClosedChunk {
            compressed,
            len: self.len,
            crc: self.crc.finalize(),
            start: self.start,
            end: self.end,
            messages: self.messages,
            index: self.index,
        })
    }
}

/// The zstd level of the chunks. Measured on an assembly's recording (`aip cell --user 19`,
/// recompressing its chunks): level 3 (zstd's default) 16.9 MB, level 9 15.4 MB, level 12
/// 15.2 MB; on this data level 9 compresses at 170-250 MB/s, far above what a cell publishes
/// (about 10 MB/s at `--time-scale max`), and levels 15 and above at 3-25 MB/s, too slow to keep
/// up. (Chunks of one channel each were tried too: with a flush every second they came out no
/// smaller, 14.40 MB against 14.36 MB interleaved.)
pub const COMPRESSION_LEVEL: i32 = 9;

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
    chunk: OpenChunk,
    /// A closed chunk whose write failed, written first at the next flush.
    pending: Option<ClosedChunk>,
    workers: u32,
    chunk_indexes: Vec<Vec<u8>>,
    metadata_indexes: Vec<Vec<u8>>,
    per_channel: BTreeMap<u16, u64>,
    totals: Totals,
    /// A failure of the zstd stream, reported by the next flush.
    failed: Option<String>,
}

impl McapFile {
    /// Creates (or replaces) `path` with the header and `metadata` records (name, key/values);
    /// the file is complete (and empty of messages) when this returns. A chunk is closed when its
    /// uncompressed records reach `chunk_size` bytes, and at every [`McapFile::flush`].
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
            chunk: OpenChunk::new(workers).with_context(|| format!("{}: zstd", path.display()))?,
            pending: None,
            workers,
            chunk_indexes: vec![],
            metadata_indexes,
            per_channel: BTreeMap::new(),
            totals: Totals::default(),
            failed: None,
        };
        f.write_tail(head)?;
        Ok(f)
    }

    /// Adds a schema; returns its id (1, 2, ...; 0 means "no schema" in MCAP).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        let id = self.schemas.len() as u16 + 1;
        let s = Schema { id, name: name.to_string(), encoding: encoding.to_string(), data: data.to_vec() };
        let mut r = vec![];
        s.write(&mut r);
        self.schemas.push(s);
        self.pushed(&r);
        id
    }

    /// Appends records to the open chunk. A failure of zstd's stream (out of memory) is kept
    /// and reported by the next flush.
    fn pushed(&mut self, records: &[u8]) {
        if let Err(e) = self.chunk.push(records) {
            self.failed.get_or_insert(e.to_string());
        }
    }

    /// Adds a channel on `topic` (schema 0: none); returns its id.
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, message_encoding: &str, metadata: &BTreeMap<String, String>) -> u16 {
        let id = self.channels.len() as u16;
        let c =
            Channel { id, schema_id, topic: topic.to_string(), message_encoding: message_encoding.to_string(), metadata: metadata.clone() };
        let mut r = vec![];
        c.write(&mut r);
        self.channels.push(c);
        self.pushed(&r);
        id
    }

    /// How many channels there are (the next channel's id).
    pub fn channel_count(&self) -> usize {
        self.channels.len()
    }

    /// Writes one message on `channel`; the chunk is closed and written when it is full. An
    /// error is either a channel never added (nothing written) or a failed write of the full
    /// chunk: then the message is kept, with the whole chunk, for the next flush.
    pub fn write(&mut self, channel: u16, sequence: u32, log_time: u64, publish_time: u64, data: &[u8]) -> Result<()> {
        anyhow::ensure!((channel as usize) < self.channels.len(), "channel {channel} was never added");
        let c = &mut self.chunk;
        if c.messages == 0 {
            (c.start, c.end) = (log_time, log_time);
        }
        c.start = c.start.min(log_time);
        c.end = c.end.max(log_time);
        let at = c.offset();
        c.index.entry(channel).or_default().push((log_time, at));
        c.messages += 1;
        let mut r = Vec::with_capacity(9 + 22 + data.len());
        let mut b = Body::default();
        b.u16(channel).u32(sequence).u64(log_time).u64(publish_time);
        b.0.extend_from_slice(data);
        record(&mut r, op::MESSAGE, &b.0);
        self.pushed(&r);
        *self.per_channel.entry(channel).or_insert(0) += 1;
        if self.chunk.len >= self.chunk_size as u64 {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk and writes it with a new summary and footer: from here on the file
    /// is complete with every message written so far. Nothing to do when no record is pending.
    /// When the write fails, the closed chunk is kept and written first by the next flush
    /// (nothing accepted is dropped), and the file on disk is as it was before, unless the
    /// failure was partway through the write.
    pub fn flush(&mut self) -> Result<()> {
        if let Some(e) = self.failed.take() {
            anyhow::bail!("{}: zstd: {e}", self.path.display());
        }
        // a chunk whose write failed goes first (its records precede the open chunk's); while it
        // cannot be written, the open chunk stays open and keeps what it accepted
        self.write_pending()?;
        if self.chunk.is_empty() {
            return Ok(());
        }
        let fresh = OpenChunk::new(self.workers).with_context(|| format!("{}: zstd", self.path.display()))?;
        let closed = std::mem::replace(&mut self.chunk, fresh).close().with_context(|| format!("{}: zstd", self.path.display()))?;
        self.pending = Some(closed);
        self.write_pending()
    }

    /// Writes the pending closed chunk, if any; on failure it stays pending.
    fn write_pending(&mut self) -> Result<()> {
        let Some(chunk) = self.pending.take() else { return Ok(()) };
        let before = self.totals;
        let written = self.write_chunk(&chunk);
        if written.is_err() {
            self.totals = before;
            self.pending = Some(chunk);
        }
        written
    }

    fn write_chunk(&mut self, chunk: &ClosedChunk) -> Result<()> {
        let compressed = &chunk.compressed;
        let mut out = Vec::with_capacity(compressed.len() + 4096);
        let mut b = Body::default();
        b.u64(chunk.start).u64(chunk.end).u64(chunk.len).u32(chunk.crc).str("zstd");
        b.u64(compressed.len() as u64);
        b.0.extend_from_slice(compressed);
        record(&mut out, op::CHUNK, &b.0);
        let chunk_length = out.len() as u64;
        let mut index_offsets = BTreeMap::new();
        for (channel, entries) in &chunk.index {
            index_offsets.insert(*channel, self.data_end + out.len() as u64);
            let mut inner = Body::default();
            for (t, off) in entries {
                inner.u64(*t).u64(*off);
            }
            let mut b = Body::default();
            b.u16(*channel).bytes32(&inner.0);
            record(&mut out, op::MESSAGE_INDEX, &b.0);
        }
        let mut ix = Body::default();
        ix.u64(chunk.start).u64(chunk.end).u64(self.data_end).u64(chunk_length).u16_u64_map(&index_offsets);
        ix.u64(out.len() as u64 - chunk_length).str("zstd").u64(compressed.len() as u64).u64(chunk.len);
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
        let written = self.write_tail(out);
        if written.is_err() {
            self.chunk_indexes.pop();
        }
        written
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
        self.totals.messages + self.chunk.messages + self.pending.as_ref().map_or(0, |c| c.messages)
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
                assert_eq!(linear(&bytes), sent);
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
            // the messages fill chunks (4 KiB) that cannot be written
            if f.write(b, i, i as u64, i as u64, &[9u8; 100]).is_err() {
                failed += 1;
            }
            // a's writes may be the ones that fill a chunk and fail the same way: what counts is
            // that the message is kept (the count and the read below)
            let _ = f.write(a, i, i as u64, i as u64, b"during");
        }
        assert!(failed > 0, "a full chunk's write reports the failure");
        assert!(f.flush().is_err());
        assert_eq!(std::fs::read(&path).unwrap(), good, "the file on disk is as it was");
        assert_eq!(f.message_count(), 10 + 2 * 90);
        // space again: the next flush writes everything accepted, channel b's record before its
        // messages (the linear read below would fail on a message of an unknown channel)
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
