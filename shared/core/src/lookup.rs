//! The lookup table of demonstrated assembly sequences and its nearest-neighbour prediction
//! (eq. 1 of the paper).
//!
//! Text format (documented in `docs/formats.md`): one demonstrated sequence per line, labels
//! separated by white space, `#` starts a comment, blank lines are skipped. Every data line has
//! the same number of labels.
//!
//! Prediction scans the *distinct* sequences of the table once, each packed into 64-bit words
//! with a few bits per label, and counts differing labels with a branch-free bit trick; a table
//! of a million 17-step rows is searched in a few milliseconds.

use std::collections::HashMap;
use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// Where a table came from, for error messages.
fn src_name(source: &str) -> &str {
    if source.is_empty() { "<table>" } else { source }
}

/// A table that could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableError {
    /// The file could not be read at all.
    #[error("{source_name}: cannot read: {message}")]
    Io { source_name: String, message: String },
    /// No data line.
    #[error("{source_name}: the table has no sequences (every line is blank or a comment)")]
    Empty { source_name: String },
    /// A row whose length differs from the first row's.
    #[error("{source_name}:{line}: row has {found} labels, expected {expected} like line {first_line}")]
    Ragged { source_name: String, line: usize, found: usize, expected: usize, first_line: usize },
    /// A label outside the given alphabet.
    #[error("{source_name}:{line}: label {label:?} is not in the alphabet [{}]", alphabet.join(" "))]
    UnknownLabel { source_name: String, line: usize, label: String, alphabet: Vec<String> },
    /// The alphabet itself is unusable.
    #[error("{source_name}: bad alphabet: {message}")]
    BadAlphabet { source_name: String, message: String },
}

/// A history that cannot be matched against the table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// Longer than the table's rows.
    #[error("history has {found} steps but the table's sequences have only {len}")]
    TooLong { found: usize, len: usize },
    /// A label the table does not know.
    #[error("history step {step} is {label:?}, which is not in the table's alphabet [{}]", alphabet.join(" "))]
    UnknownLabel { step: usize, label: String, alphabet: Vec<String> },
}

/// What to do before the first action is seen (`K = 0`), the paper's two initialisations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// Do not predict; wait for the human's first action.
    Wait,
    /// Assume the sequence that occurs most often in the table.
    #[default]
    MostFrequent,
}

impl std::str::FromStr for Init {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "wait" => Ok(Init::Wait),
            "most-frequent" => Ok(Init::MostFrequent),
            _ => Err(format!("unknown init {s:?}: use wait or most-frequent")),
        }
    }
}

impl fmt::Display for Init {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Init::Wait => "wait",
            Init::MostFrequent => "most-frequent",
        })
    }
}

/// The result of eq. (1) on a history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// `S*[K+1]`, the predicted next label; `None` when waiting (`K = 0`, init `wait`) or when the
    /// history is already as long as the rows.
    pub next: Option<String>,
    /// The whole predicted sequence `S*` (the nearest row), empty when waiting.
    pub sequence: Vec<String>,
    /// 0-based index of the nearest row, counting data lines only.
    pub row: Option<usize>,
    /// Eq. (1): number of the first `K` steps where the row differs from the history.
    pub distance: Option<usize>,
    /// Share of the rows at the minimal distance that agree on `next`.
    pub confidence: Option<f64>,
    /// Why there is no `next`, when there is none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// `P(label | history)` and `P(type | history)` from the probabilistic predictor
    /// ([`crate::forecast`]); `None` from eq. (1), which gives one answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distribution: Option<crate::forecast::Distribution>,
}

/// The lookup table `L` of the paper (`D` rows of `N` labels).
#[derive(Debug, Clone)]
pub struct LookupTable {
    source: String,
    alphabet: Vec<String>,
    pub(crate) index: HashMap<String, u16>,
    len: usize,
    rows: usize,
    /// Codes of the distinct sequences, `len` per sequence, in order of first occurrence.
    pub(crate) unique_codes: Vec<u16>,
    /// Per distinct sequence: first data row and number of occurrences.
    pub(crate) unique_first: Vec<u32>,
    pub(crate) unique_count: Vec<u32>,
    /// For each row, its distinct sequence.
    row_to_unique: Vec<u32>,
    /// Packed codes, `words` u64 per distinct sequence, plane-major (`packed[i * distinct + u]`
    /// is word `i` of sequence `u`).
    pub(crate) packed: Vec<u64>,
    pub(crate) words: usize,
    pub(crate) bits: u32,
}

/// The shipped users' table, `data/sequences.txt` (26 users of the toolbox), embedded: the
/// default of every command and service that takes `--table`.
pub const SHIPPED_TABLE: &str = include_str!("../../../data/sequences.txt");

/// How the shipped table is named in messages.
pub const SHIPPED_TABLE_NAME: &str = "data/sequences.txt (embedded)";

impl LookupTable {
    /// The shipped users' table ([`SHIPPED_TABLE`]).
    pub fn shipped() -> Self {
        Self::parse(SHIPPED_TABLE, SHIPPED_TABLE_NAME, None).expect("the shipped table is valid")
    }

    /// `path`'s table, or the shipped one when `None`.
    pub fn from_path_or_shipped(path: Option<&Path>) -> Result<Self, TableError> {
        match path {
            Some(p) => Self::from_path(p, None),
            None => Ok(Self::shipped()),
        }
    }

    /// Reads a table file. With `alphabet`, every label must belong to it.
    pub fn from_path(path: &Path, alphabet: Option<&[String]>) -> Result<Self, TableError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| TableError::Io { source_name: name.clone(), message: e.to_string() })?;
        Self::parse(&text, &name, alphabet)
    }

    /// Parses the table format; `source` names the input in errors.
    pub fn parse(text: &str, source: &str, alphabet: Option<&[String]>) -> Result<Self, TableError> {
        let sname = src_name(source).to_string();
        let mut rows: Vec<(usize, Vec<&str>)> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("");
            let labels: Vec<&str> = line.split_whitespace().collect();
            if labels.is_empty() {
                continue;
            }
            if let Some((first_line, first)) = rows.first()
                && labels.len() != first.len()
            {
                return Err(TableError::Ragged {
                    source_name: sname,
                    line: i + 1,
                    found: labels.len(),
                    expected: first.len(),
                    first_line: *first_line,
                });
            }
            rows.push((i + 1, labels));
        }
        if rows.is_empty() {
            return Err(TableError::Empty { source_name: sname });
        }
        let alphabet_given = alphabet.is_some();
        let mut alpha: Vec<String> = match alphabet {
            Some(a) => {
                let mut seen = std::collections::HashSet::new();
                for l in a {
                    if l.is_empty() || l.contains(char::is_whitespace) || l.contains('#') {
                        return Err(TableError::BadAlphabet {
                            source_name: sname,
                            message: format!("label {l:?} is empty or holds white space or '#'"),
                        });
                    }
                    if !seen.insert(l.as_str()) {
                        return Err(TableError::BadAlphabet { source_name: sname, message: format!("label {l:?} appears twice") });
                    }
                }
                a.to_vec()
            }
            None => Vec::new(),
        };
        let mut index: HashMap<String, u16> = alpha.iter().enumerate().map(|(i, l)| (l.clone(), i as u16)).collect();
        let len = rows[0].1.len();
        let mut codes = Vec::with_capacity(rows.len() * len);
        for (line, labels) in &rows {
            for l in labels {
                let c = match index.get(*l) {
                    Some(c) => *c,
                    None if alphabet_given => {
                        return Err(TableError::UnknownLabel { source_name: sname, line: *line, label: l.to_string(), alphabet: alpha });
                    }
                    None => {
                        if alpha.len() >= u16::MAX as usize {
                            return Err(TableError::BadAlphabet { source_name: sname, message: "more than 65535 distinct labels".into() });
                        }
                        let c = alpha.len() as u16;
                        alpha.push(l.to_string());
                        index.insert(l.to_string(), c);
                        c
                    }
                };
                codes.push(c);
            }
        }
        Ok(Self::from_codes(source.to_string(), alpha, index, len, &codes))
    }

    fn from_codes(source: String, alphabet: Vec<String>, index: HashMap<String, u16>, len: usize, codes: &[u16]) -> Self {
        let rows = codes.len() / len.max(1);
        let mut seen: HashMap<&[u16], usize> = HashMap::new();
        let mut unique_codes = Vec::new();
        let mut unique_first = Vec::new();
        let mut unique_count: Vec<u32> = Vec::new();
        let mut row_to_unique = Vec::with_capacity(rows);
        for r in 0..rows {
            let row = &codes[r * len..(r + 1) * len];
            match seen.get(row) {
                Some(&u) => {
                    unique_count[u] += 1;
                    row_to_unique.push(u as u32);
                }
                None => {
                    row_to_unique.push(unique_first.len() as u32);
                    seen.insert(row, unique_first.len());
                    unique_codes.extend_from_slice(row);
                    unique_first.push(r as u32);
                    unique_count.push(1);
                }
            }
        }
        let bits: u32 = if alphabet.len() <= 16 {
            4
        } else if alphabet.len() <= 256 {
            8
        } else {
            16
        };
        let per_word = (64 / bits) as usize;
        let words = len.div_ceil(per_word).max(1);
        let n_unique = unique_first.len();
        // plane-major: word i of every distinct sequence, then word i + 1, ...
        let mut packed = vec![0u64; n_unique * words];
        let mut buf = vec![0u64; words];
        for u in 0..n_unique {
            pack_into(&unique_codes[u * len..(u + 1) * len], bits, &mut buf);
            for (i, w) in buf.iter().enumerate() {
                packed[i * n_unique + u] = *w;
            }
        }
        LookupTable { source, alphabet, index, len, rows, unique_codes, unique_first, unique_count, row_to_unique, packed, words, bits }
    }

    /// Number of data rows `D`.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Length `N` of every sequence.
    pub fn sequence_len(&self) -> usize {
        self.len
    }

    /// The labels, in order of first appearance (or as given).
    pub fn alphabet(&self) -> &[String] {
        &self.alphabet
    }

    /// Number of distinct sequences.
    pub fn distinct(&self) -> usize {
        self.unique_first.len()
    }

    /// Where the table came from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The same table, named `source` in messages.
    pub fn renamed(mut self, source: String) -> Self {
        self.source = source;
        self
    }

    /// Row `i` (0-based, data lines only) as labels.
    pub fn row(&self, i: usize) -> Option<Vec<String>> {
        if i >= self.rows {
            return None;
        }
        self.row_to_unique.get(i).map(|&u| {
            self.unique_codes[u as usize * self.len..(u as usize + 1) * self.len]
                .iter()
                .map(|&c| self.alphabet[c as usize].clone())
                .collect()
        })
    }

    /// Codes of a history, checked against the table.
    pub fn encode_history<S: AsRef<str>>(&self, history: &[S]) -> Result<Vec<u16>, PredictError> {
        if history.len() > self.len {
            return Err(PredictError::TooLong { found: history.len(), len: self.len });
        }
        history
            .iter()
            .enumerate()
            .map(|(i, l)| {
                self.index.get(l.as_ref()).copied().ok_or_else(|| PredictError::UnknownLabel {
                    step: i + 1,
                    label: l.as_ref().to_string(),
                    alphabet: self.alphabet.clone(),
                })
            })
            .collect()
    }

    /// The table without row `i` (0-based): for leave-one-user-out evaluation, so that a user's
    /// own sequence is never among the rows eq. (1) searches. Keeps the alphabet.
    pub fn without_row(&self, i: usize) -> Result<LookupTable, TableError> {
        let text: String = (0..self.rows).filter(|r| *r != i).filter_map(|r| self.row(r)).map(|row| row.join(" ") + "\n").collect();
        LookupTable::parse(&text, &format!("{} without row {i}", self.source), Some(&self.alphabet))
    }

    /// Eq. (1): the nearest row to `history` over its `K = history.len()` steps, with the
    /// paper's initialisation for `K = 0`.
    ///
    /// Ties at the minimal distance go to the row whose whole sequence occurs most often in the
    /// table, then to the earliest row. For `K = 0` every row is at distance 0, so `most-frequent`
    /// is eq. (1) with this tie rule.
    pub fn predict<S: AsRef<str>>(&self, history: &[S], init: Init) -> Result<Prediction, PredictError> {
        let codes = self.encode_history(history)?;
        Ok(self.predict_codes(&codes, init, |_| true))
    }

    /// Eq. (1) restricted to rows whose next label (at step `K + 1`) satisfies `allow`: used when
    /// recognition has told the *type* of the next part and the table must say which part it is.
    /// Rows with no next label are never allowed; if none is allowed, nothing is predicted.
    pub fn predict_where<S: AsRef<str>>(&self, history: &[S], allow: impl Fn(&str) -> bool) -> Result<Prediction, PredictError> {
        let codes = self.encode_history(history)?;
        if codes.len() == self.len {
            return Ok(self.predict_codes(&codes, Init::MostFrequent, |_| true));
        }
        let allowed: Vec<bool> = self.alphabet.iter().map(|l| allow(l)).collect();
        let k = codes.len();
        Ok(self.predict_codes(&codes, Init::MostFrequent, |u| allowed[self.unique_codes[u * self.len + k] as usize]))
    }

    fn predict_codes(&self, codes: &[u16], init: Init, allow: impl Fn(usize) -> bool + Sync) -> Prediction {
        let k = codes.len();
        if k == 0 && init == Init::Wait {
            return Prediction {
                next: None,
                sequence: vec![],
                row: None,
                distance: None,
                confidence: None,
                reason: Some("init wait: no prediction before the first confirmed action".into()),
                distribution: None,
            };
        }
        let mut hist = vec![0u64; self.words];
        pack_into(codes, self.bits, &mut hist);
        let (low, high) = field_masks(self.bits, k, self.words);
        let per_word = (64 / self.bits) as usize;
        // Only the words that hold the first K labels are compared, and the next label is read
        // from the packed word that holds position K: for K < 16 (4-bit labels) one 8-byte word
        // per distinct sequence is all the scan touches.
        let dist_words = k.div_ceil(per_word);
        let has_next = k < self.len;
        let (next_word, next_shift) = (k / per_word, (k % per_word) as u32 * self.bits);
        let field = if self.bits == 64 { u64::MAX } else { (1u64 << self.bits) - 1 };
        let n = self.distinct();
        let scan = Scan { hist: &hist, low: &low, high: &high, dist_words, next: has_next.then_some((next_word, next_shift, field)) };
        // large tables are scanned on every core, each a contiguous range of the distinct
        // sequences, and the ranges merged in order: the same result as one scan
        let threads =
            if n >= PARALLEL_MIN_ROWS { std::thread::available_parallelism().map_or(1, |t| t.get()).min(MAX_SCAN_THREADS) } else { 1 };
        let best = if threads > 1 {
            let chunk = n.div_ceil(threads);
            let allow = &allow;
            std::thread::scope(|sc| {
                let handles: Vec<_> = (0..threads)
                    .map(|t| {
                        let scan = &scan;
                        sc.spawn(move || self.scan_range(scan, t * chunk..((t + 1) * chunk).min(n), allow))
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().expect("a scan thread does not panic")).reduce(Best::then).expect("at least one range")
            })
        } else {
            self.scan_range(&scan, 0..n, &allow)
        };
        let Best { d: best_d, u: best_u, total, next_counts, .. } = best;
        if best_u == usize::MAX {
            return Prediction {
                next: None,
                sequence: vec![],
                row: None,
                distance: None,
                confidence: None,
                reason: Some("no row of the table is allowed".into()),
                distribution: None,
            };
        }
        let seq: Vec<String> =
            self.unique_codes[best_u * self.len..(best_u + 1) * self.len].iter().map(|&c| self.alphabet[c as usize].clone()).collect();
        let (next, confidence, reason) = if k < self.len {
            let nc = self.unique_codes[best_u * self.len + k] as usize;
            (Some(seq[k].clone()), Some(next_counts[nc] as f64 / total as f64), None)
        } else {
            (None, None, Some(format!("history is complete: all {} steps are done", self.len)))
        };
        Prediction {
            next,
            sequence: seq,
            row: Some(self.unique_first[best_u] as usize),
            distance: Some(best_d as usize),
            confidence,
            reason,
            distribution: None,
        }
    }
}

/// Tables with at least this many distinct sequences are scanned by several threads (below, a
/// thread costs more than it saves).
pub const PARALLEL_MIN_ROWS: usize = 100_000;

/// At most this many threads scan one table.
pub const MAX_SCAN_THREADS: usize = 8;

/// What a scan compares: the packed history, the masks, how many words, and where the next
/// label is read (word, shift, field mask) when the history is not complete.
struct Scan<'a> {
    hist: &'a [u64],
    low: &'a [u64],
    high: &'a [u64],
    dist_words: usize,
    next: Option<(usize, u32, u64)>,
}

/// The nearest distinct sequences of a range: their distance, the most frequent of them (the
/// earliest on a tie), how many rows they hold, and those rows' next labels.
struct Best {
    d: u32,
    u: usize,
    count: u32,
    total: u64,
    next_counts: Vec<u64>,
}

impl Best {
    /// This range's best followed by the next range's: the nearer wins; at the same distance
    /// the counts add up and the most frequent sequence wins, this (earlier) range's on a tie.
    fn then(self, later: Best) -> Best {
        if later.u == usize::MAX || later.d > self.d {
            return self;
        }
        if self.u == usize::MAX || later.d < self.d {
            return later;
        }
        let next_counts = self.next_counts.iter().zip(&later.next_counts).map(|(a, b)| a + b).collect();
        let (u, count) = if later.count > self.count { (later.u, later.count) } else { (self.u, self.count) };
        Best { d: self.d, u, count, total: self.total + later.total, next_counts }
    }
}

impl LookupTable {
    /// Eq. (1) over the distinct sequences `range`.
    fn scan_range(&self, scan: &Scan, range: std::ops::Range<usize>, allow: &impl Fn(usize) -> bool) -> Best {
        let n = self.distinct();
        let plane = |i: usize| &self.packed[i * n..(i + 1) * n];
        let mut best = Best {
            d: u32::MAX,
            u: usize::MAX,
            count: 0,
            total: 0,
            next_counts: vec![0; if scan.next.is_some() { self.alphabet.len() } else { 0 }],
        };
        let mut dist = vec![0u32; SCAN_BLOCK];
        for start in range.clone().step_by(SCAN_BLOCK) {
            let end = (start + SCAN_BLOCK).min(range.end);
            let dist = &mut dist[..end - start];
            dist.iter_mut().for_each(|d| *d = 0);
            for i in 0..scan.dist_words {
                add_field_distances(dist, &plane(i)[start..end], scan.hist[i], scan.low[i], scan.high[i]);
            }
            // most blocks hold no sequence as near as the nearest so far: skip them whole
            if dist.iter().copied().min().is_none_or(|m| m > best.d) {
                continue;
            }
            for (off, &d) in dist.iter().enumerate() {
                let u = start + off;
                if d > best.d || !allow(u) {
                    continue;
                }
                if d < best.d {
                    best.d = d;
                    best.u = usize::MAX;
                    best.count = 0;
                    best.total = 0;
                    best.next_counts.iter_mut().for_each(|c| *c = 0);
                }
                let count = self.unique_count[u];
                best.total += count as u64;
                if let Some((word, shift, field)) = scan.next {
                    best.next_counts[((plane(word)[u] >> shift) & field) as usize] += count as u64;
                }
                if count > best.count {
                    best.count = count;
                    best.u = u;
                }
            }
        }
        best
    }
}

/// Distinct sequences scanned per block: their distances stay in L1 between the word planes.
pub(crate) const SCAN_BLOCK: usize = 4096;

/// `d[j] += ` the number of `bits`-wide fields among the masked ones in which `words[j]`
/// differs from `h`: the Hamming distance of eq. (1) over packed labels. `low` holds the lower
/// bits of each compared field and `high` its top bit ([`field_masks`]); a field that differs
/// has a non-zero bit, which `(x & low) + low | x` carries into the top bit.
///
/// This is the inner loop of eq. (1) and of the forecast. It runs on the widest population
/// count the CPU has, detected at run time (AVX-512 VPOPCNTDQ: eight words per instruction;
/// else the scalar POPCNT instruction); the portable build's x86-64 baseline has neither and
/// counts bits with shifts and masks. Every variant computes the same integers.
#[inline]
pub(crate) fn add_field_distances(d: &mut [u32], words: &[u64], h: u64, low: u64, high: u64) {
    #[cfg(target_arch = "x86_64")]
    {
        if avx512_popcount() {
            // SAFETY: the CPU has the features this variant is compiled for (checked above)
            return unsafe { field_distances_avx512(d, words, h, low, high) };
        }
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: as above
            return unsafe { field_distances_popcnt(d, words, h, low, high) };
        }
    }
    field_distances(d, words, h, low, high)
}

/// The CPU counts eight words' bits in one instruction (AVX-512 F, VL and VPOPCNTDQ).
#[cfg(target_arch = "x86_64")]
fn avx512_popcount() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512vl")
        && std::arch::is_x86_feature_detected!("avx512vpopcntdq")
}

#[inline(always)]
fn field_distances(d: &mut [u32], words: &[u64], h: u64, low: u64, high: u64) {
    for (d, &w) in d.iter_mut().zip(words) {
        let x = w ^ h;
        *d += ((((x & low).wrapping_add(low)) | x) & high).count_ones();
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512vpopcntdq")]
fn field_distances_avx512(d: &mut [u32], words: &[u64], h: u64, low: u64, high: u64) {
    field_distances(d, words, h, low, high)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
fn field_distances_popcnt(d: &mut [u32], words: &[u64], h: u64, low: u64, high: u64) {
    field_distances(d, words, h, low, high)
}

/// Masks for counting non-zero `bits`-wide fields among the first `k` positions: `low` holds the
/// lower `bits - 1` bits of each field, `high` the top bit.
pub(crate) fn field_masks(bits: u32, k: usize, words: usize) -> (Vec<u64>, Vec<u64>) {
    let per_word = (64 / bits) as usize;
    let mut low = vec![0u64; words];
    let mut high = vec![0u64; words];
    let field_low = (1u64 << (bits - 1)) - 1;
    for j in 0..k {
        let sh = (j % per_word) as u32 * bits;
        low[j / per_word] |= field_low << sh;
        high[j / per_word] |= 1u64 << (sh + bits - 1);
    }
    (low, high)
}

pub(crate) fn pack_into(codes: &[u16], bits: u32, out: &mut [u64]) {
    let per_word = (64 / bits) as usize;
    out.iter_mut().for_each(|w| *w = 0);
    for (j, &c) in codes.iter().enumerate() {
        out[j / per_word] |= (c as u64) << ((j % per_word) as u32 * bits);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three example rows of the paper.
    const PAPER: &str = "# the paper's three example users\n\
FP SP SC SC FP SC SC BP MP SC SC BP SP\n\
FP SP SC SC FP SC SC BP MP SC SC BP SP\n\
\n\
FP SC SC SP SC SC FP BP MP SC SC BP SP  # user 3 asks for one plate, then its screws\n";

    fn h(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn paper_table_parses() {
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        assert_eq!(t.rows(), 3);
        assert_eq!(t.sequence_len(), 13);
        assert_eq!(t.distinct(), 2);
        assert_eq!(t.alphabet(), &h("FP SP SC BP MP")[..]);
        assert_eq!(t.row(2).unwrap(), h("FP SC SC SP SC SC FP BP MP SC SC BP SP"));
        assert_eq!(t.row(1), t.row(0));
        assert_eq!(t.row(3), None);
    }

    #[test]
    fn paper_history_fp_sp_sc_predicts_the_first_users_screw() {
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        let p = t.predict(&h("FP SP SC"), Init::Wait).unwrap();
        assert_eq!(p.next.as_deref(), Some("SC"));
        assert_eq!(p.row, Some(0));
        assert_eq!(p.distance, Some(0));
        assert_eq!(p.confidence, Some(1.0));
        assert_eq!(p.sequence, h("FP SP SC SC FP SC SC BP MP SC SC BP SP"));
    }

    #[test]
    fn paper_mismatch_is_recomputed_with_the_corrected_history() {
        // Most frequent start predicts FP then SP; the third user asks for SC second.
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        let p0 = t.predict::<String>(&[], Init::MostFrequent).unwrap();
        assert_eq!((p0.next.as_deref(), p0.row, p0.distance), (Some("FP"), Some(0), Some(0)));
        assert_eq!(p0.confidence, Some(1.0));
        let p1 = t.predict(&h("FP"), Init::MostFrequent).unwrap();
        assert_eq!(p1.next.as_deref(), Some("SP"));
        assert!((p1.confidence.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        // the human asked for SC: mismatch, call eq. (1) again on the corrected history
        let p2 = t.predict(&h("FP SC"), Init::MostFrequent).unwrap();
        assert_eq!((p2.next.as_deref(), p2.row, p2.distance), (Some("SC"), Some(2), Some(0)));
        let p3 = t.predict(&h("FP SC SC"), Init::MostFrequent).unwrap();
        assert_eq!(p3.next.as_deref(), Some("SP"));
        assert_eq!(p3.row, Some(2));
    }

    #[test]
    fn wait_init_gives_no_prediction_for_an_empty_history() {
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        let p = t.predict::<String>(&[], Init::Wait).unwrap();
        assert_eq!(p.next, None);
        assert_eq!(p.row, None);
        assert!(p.reason.unwrap().contains("wait"));
    }

    #[test]
    fn a_complete_history_has_no_next_label_and_says_so() {
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        let p = t.predict(&h("FP SC SC SP SC SC FP BP MP SC SC BP SP"), Init::Wait).unwrap();
        assert_eq!(p.next, None);
        assert_eq!(p.row, Some(2));
        assert_eq!(p.distance, Some(0));
        assert!(p.reason.unwrap().contains("complete"));
        let e = t.predict(&h("FP SC SC SP SC SC FP BP MP SC SC BP SP SC"), Init::Wait).unwrap_err();
        assert_eq!(e, PredictError::TooLong { found: 14, len: 13 });
    }

    #[test]
    fn ties_go_to_the_most_frequent_whole_sequence_then_the_earliest_row() {
        let text = "A B C\nA C C\nA C C\nA B B\n";
        let t = LookupTable::parse(text, "t", None).unwrap();
        // history "A": all four rows at distance 0; "A C C" occurs twice and wins over row 0
        let p = t.predict(&h("A"), Init::Wait).unwrap();
        assert_eq!((p.row, p.next.as_deref()), (Some(1), Some("C")));
        assert!((p.confidence.unwrap() - 0.5).abs() < 1e-12);
        // history "A B": rows 0 and 3 tie with one occurrence each: the earliest wins
        let p = t.predict(&h("A B"), Init::Wait).unwrap();
        assert_eq!((p.row, p.next.as_deref()), (Some(0), Some("C")));
        assert!((p.confidence.unwrap() - 0.5).abs() < 1e-12);
        // history "B B": nearest rows are at distance 1
        let p = t.predict(&h("B B"), Init::Wait).unwrap();
        assert_eq!((p.row, p.distance), (Some(0), Some(1)));
    }

    #[test]
    fn predict_where_restricts_the_next_label() {
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        // history FP: nearest rows say SP next; if the human was seen to want a screw, row 2 says SC
        let p = t.predict_where(&h("FP"), |l| l == "SC").unwrap();
        assert_eq!((p.next.as_deref(), p.row, p.distance), (Some("SC"), Some(2), Some(0)));
        let p = t.predict_where(&h("FP"), |l| l == "XX").unwrap();
        assert_eq!(p.next, None);
    }

    #[test]
    fn bad_tables_name_the_file_and_line() {
        let e = LookupTable::parse("# only a comment\n\n   \n", "empty.txt", None).unwrap_err();
        assert_eq!(e.to_string(), "empty.txt: the table has no sequences (every line is blank or a comment)");
        let e = LookupTable::parse("A B C\n# c\nA B\n", "ragged.txt", None).unwrap_err();
        assert_eq!(e.to_string(), "ragged.txt:3: row has 2 labels, expected 3 like line 1");
        let alpha = h("FP SP BP MP SC");
        let e = LookupTable::parse("FP SP\nFP XX\n", "bad.txt", Some(&alpha)).unwrap_err();
        assert_eq!(e.to_string(), "bad.txt:2: label \"XX\" is not in the alphabet [FP SP BP MP SC]");
        let e = LookupTable::from_path(Path::new("/nonexistent/table.txt"), None).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/table.txt: cannot read"));
    }

    #[test]
    fn unknown_history_labels_are_an_error() {
        let t = LookupTable::parse(PAPER, "paper.txt", None).unwrap();
        let e = t.predict(&h("FP ZZ"), Init::Wait).unwrap_err();
        assert!(e.to_string().contains("step 2 is \"ZZ\""));
    }

    #[test]
    fn wide_alphabets_use_wider_fields() {
        // 300 labels need 16-bit fields; rows longer than one word.
        let names: Vec<String> = (0..300).map(|i| format!("P{i}")).collect();
        let rows: Vec<String> =
            (0..5).map(|r| (0..9).map(|j| names[(r * 61 + j * 37) % 300].clone()).collect::<Vec<_>>().join(" ")).collect();
        let t = LookupTable::parse(&rows.join("\n"), "wide", Some(&names)).unwrap();
        assert_eq!(t.bits, 16);
        let hist: Vec<&str> = rows[3].split(' ').take(6).collect();
        let p = t.predict(&hist, Init::Wait).unwrap();
        assert_eq!((p.row, p.distance), (Some(3), Some(0)));
        assert_eq!(p.next.as_deref(), rows[3].split(' ').nth(6));
    }

    /// Brute force eq. (1), straight from the paper, for the property test.
    fn brute(rows: &[Vec<u16>], hist: &[u16]) -> (usize, usize) {
        let dist = |r: &Vec<u16>| r.iter().zip(hist).filter(|(a, b)| a != b).count();
        let dmin = rows.iter().map(dist).min().unwrap();
        let count = |r: &Vec<u16>| rows.iter().filter(|x| *x == r).count();
        let mut best = None;
        for (i, r) in rows.iter().enumerate() {
            if dist(r) == dmin && best.map(|(_, c)| count(r) > c).unwrap_or(true) {
                best = Some((i, count(r)));
            }
        }
        (best.unwrap().0, dmin)
    }

    #[test]
    fn every_population_count_variant_counts_the_differing_fields() {
        // the portable loop against every variant this CPU runs, on random words, for every
        // field width and number of compared fields, at lengths that end mid-vector
        let mut s = 11u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            s ^ (s >> 29)
        };
        for bits in [1u32, 2, 3, 4, 5, 8, 16, 32] {
            let per_word = (64 / bits) as usize;
            for k in [1, per_word / 2 + 1, per_word] {
                let (low, high) = field_masks(bits, k, 1);
                for len in [1usize, 7, 8, 9, 33, 1000] {
                    let words: Vec<u64> = (0..len).map(|_| next()).collect();
                    let h = next();
                    // the truth: fields compared one by one
                    let field = if bits == 64 { u64::MAX } else { (1u64 << bits) - 1 };
                    let truth: Vec<u32> = words
                        .iter()
                        .map(|&w| {
                            (0..k).filter(|j| (w >> (*j as u32 * bits)) & field != (h >> (*j as u32 * bits)) & field).count() as u32 + 3
                        })
                        .collect();
                    let mut portable = vec![3u32; len];
                    field_distances(&mut portable, &words, h, low[0], high[0]);
                    assert_eq!(portable, truth, "portable, bits {bits}, k {k}, len {len}");
                    let mut dispatched = vec![3u32; len];
                    add_field_distances(&mut dispatched, &words, h, low[0], high[0]);
                    assert_eq!(dispatched, truth, "dispatched, bits {bits}, k {k}, len {len}");
                    #[cfg(target_arch = "x86_64")]
                    {
                        if std::arch::is_x86_feature_detected!("popcnt") {
                            let mut v = vec![3u32; len];
                            // SAFETY: the CPU has POPCNT (checked)
                            unsafe { field_distances_popcnt(&mut v, &words, h, low[0], high[0]) };
                            assert_eq!(v, truth, "popcnt, bits {bits}, k {k}, len {len}");
                        }
                        if avx512_popcount() {
                            let mut v = vec![3u32; len];
                            // SAFETY: the CPU has the AVX-512 features (checked)
                            unsafe { field_distances_avx512(&mut v, &words, h, low[0], high[0]) };
                            assert_eq!(v, truth, "avx512, bits {bits}, k {k}, len {len}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_large_table_scanned_on_several_threads_gives_what_one_scan_gives() {
        // more distinct sequences than PARALLEL_MIN_ROWS, and the most frequent sequence of the
        // nearest ones only in the last range (it is repeated at the end of the table)
        let (len, labels) = (17usize, 5u64);
        let mut s = 7u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) % labels) as u16
        };
        let mut table: Vec<Vec<u16>> = (0..PARALLEL_MIN_ROWS + 20_000).map(|_| (0..len).map(|_| next()).collect()).collect();
        let late = table[table.len() - 1].clone();
        table.extend(std::iter::repeat_n(late.clone(), 3));
        let names: Vec<String> = (0..labels).map(|i| format!("L{i}")).collect();
        let text: String =
            table.iter().map(|r| r.iter().map(|&c| names[c as usize].clone()).collect::<Vec<_>>().join(" ") + "\n").collect();
        let t = LookupTable::parse(&text, "large", Some(&names)).unwrap();
        assert!(t.distinct() >= PARALLEL_MIN_ROWS, "{} distinct", t.distinct());
        for k in [0usize, 3, 9, 16, 17] {
            let hist: Vec<u16> = late[..k].to_vec();
            let hist_s: Vec<String> = hist.iter().map(|&c| names[c as usize].clone()).collect();
            let p = t.predict(&hist_s, Init::MostFrequent).unwrap();
            // eq. (1) by brute force (the property test's, with the counts hashed: 120k rows)
            let dist = |r: &Vec<u16>| r.iter().zip(&hist).filter(|(a, b)| a != b).count();
            let d = table.iter().map(dist).min().unwrap();
            let mut counts: HashMap<&Vec<u16>, usize> = HashMap::new();
            table.iter().for_each(|r| *counts.entry(r).or_default() += 1);
            let mut row = None::<(usize, usize)>;
            for (i, r) in table.iter().enumerate().filter(|(_, r)| dist(r) == d) {
                if row.is_none_or(|(_, c)| counts[r] > c) {
                    row = Some((i, counts[r]));
                }
            }
            let row = row.unwrap().0;
            assert_eq!((p.row, p.distance), (Some(row), Some(d)), "K = {k}");
            if k < len {
                let near: Vec<&Vec<u16>> = table.iter().filter(|r| dist(r) == d).collect();
                let agree = near.iter().filter(|r| r[k] == table[row][k]).count();
                assert_eq!(p.confidence, Some(agree as f64 / near.len() as f64), "K = {k}");
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn packed_search_equals_brute_force(
            n_labels in 1usize..40,
            len in 1usize..40,
            seed in 0u64..10_000,
            rows in 1usize..30,
            k_frac in 0.0f64..1.0,
        ) {
            let mut s = seed.wrapping_add(1);
            let mut next = |m: usize| { s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((s >> 33) as usize) % m };
            // few distinct labels per position so that ties and duplicates happen
            let table: Vec<Vec<u16>> = (0..rows).map(|_| (0..len).map(|_| next(n_labels.min(3)) as u16).collect()).collect();
            let names: Vec<String> = (0..n_labels).map(|i| format!("L{i}")).collect();
            let text: String = table.iter().map(|r| r.iter().map(|&c| names[c as usize].clone()).collect::<Vec<_>>().join(" ") + "\n").collect();
            let t = LookupTable::parse(&text, "prop", Some(&names)).unwrap();
            let k = ((len as f64) * k_frac) as usize;
            let hist: Vec<u16> = (0..k).map(|_| next(n_labels) as u16).collect();
            let hist_s: Vec<String> = hist.iter().map(|&c| names[c as usize].clone()).collect();
            let p = t.predict(&hist_s, Init::MostFrequent).unwrap();
            let (row, d) = brute(&table, &hist);
            proptest::prop_assert_eq!(p.row, Some(row));
            proptest::prop_assert_eq!(p.distance, Some(d));
        }
    }
}
