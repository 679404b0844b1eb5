//! A probabilistic next-part predictor: `P(label | history)` and `P(type | history)` from the
//! lookup table, with the task model as hard knowledge. It goes beyond eq. (1) of the paper,
//! which returns the next label of the one nearest row and assumes the user's own sequence is in
//! the table.
//!
//! Every row `r` of the table votes for its label at step `K + 1` with the weight
//!
//! ```text
//! w_r = exp(-β_type · d_type(r) - β_recent · d_recent(r) - β_label · d_label(r))
//! ```
//!
//! where `d_type` counts the first `K` steps where the row's interaction *type* differs from the
//! history's, `d_recent` the same over the last [`ForecastParams::recent_steps`] steps only, and
//! `d_label` the steps where the label differs (eq. 1's distance). Types come first because the
//! robot's pre-grasp is per type, and because a confirmed history departs from the user's own
//! sequence in labels, not types, whenever the robot brought another part of the wanted type.
//!
//! The votes are then made to respect the task ([`Toolbox::next_labels`]):
//!
//! - a label that cannot be handed over next (a divider before its bottom plate, a screw with no
//!   plate of its joint in place, a part already used up) gets probability 0;
//! - its votes stay with its type, shared among the type's possible labels;
//! - a Dirichlet pseudo-count of [`ForecastParams::smoothing`] rows, spread by how many parts of
//!   each possible label remain, keeps every possible label above 0 and calibrates a small table.
//!
//! Cost: one pass over the table's distinct sequences, three popcounts per packed word. Formats
//! and the defaults' choice are in `docs/predictor.md`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::lookup::{LookupTable, PredictError, Prediction, SCAN_BLOCK, add_field_distances, field_masks, pack_into};
use crate::task::Toolbox;

/// One outcome and its probability.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prob {
    /// A label (`FP`) or an interaction type (`plate`).
    pub name: String,
    /// Its probability.
    pub p: f64,
}

/// The predictive distribution of the next handover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Distribution {
    /// `P(label | history)` for every label of the toolbox, in the toolbox's label order; 0 for
    /// a label that cannot come next.
    pub labels: Vec<Prob>,
    /// `P(type | history)` for every interaction type, in the toolbox's order.
    pub types: Vec<Prob>,
}

impl Distribution {
    /// The probability of a label (0 when absent).
    pub fn label(&self, name: &str) -> f64 {
        self.labels.iter().find(|p| p.name == name).map_or(0.0, |p| p.p)
    }

    /// The probability of an interaction type (0 when absent).
    pub fn interaction(&self, name: &str) -> f64 {
        self.types.iter().find(|p| p.name == name).map_or(0.0, |p| p.p)
    }

    /// The most probable type (the first on ties).
    pub fn best_type(&self) -> Option<&Prob> {
        best(&self.types)
    }
}

/// The most probable outcome (the first on ties).
fn best<'a>(v: impl IntoIterator<Item = &'a Prob>) -> Option<&'a Prob> {
    v.into_iter().fold(None, |b: Option<&Prob>, p| match b {
        Some(b) if b.p >= p.p => Some(b),
        _ => Some(p),
    })
}

/// The predictor's parameters. The defaults minimise the leave-one-user-out log loss of the
/// type over the shipped table, on the histories the cell confirms ([`Histories::Cell`]), in a
/// grid search that `docs/predictor.md` gives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForecastParams {
    /// `β_type`: weight of a step whose type differs.
    pub type_weight: f64,
    /// `β_recent`: extra weight of a type difference among the last `recent_steps` steps.
    pub recent_weight: f64,
    /// How many of the latest steps count as recent.
    pub recent_steps: usize,
    /// `β_label`: weight of a step whose label differs (eq. 1's distance).
    pub label_weight: f64,
    /// Dirichlet pseudo-count, in rows, spread over the possible next labels by the parts left.
    pub smoothing: f64,
    /// `π₀`: the prior probability that the user at the cell is one whose assembly the cell
    /// learned (a returning user), shared equally among the learned rows
    /// ([`Forecaster::with_learned`]; `aip-sequencer --learn`). 0 ignores the learned rows
    /// beyond their place in the table. The default's choice is in `docs/predictor.md`.
    #[serde(default = "default_learned_prior")]
    pub learned_prior: f64,
    /// `ε`: how often a returning user departs from their learned assembly at a step.
    #[serde(default = "default_whim")]
    pub whim: f64,
}

/// The default [`ForecastParams::learned_prior`].
pub const LEARNED_PRIOR: f64 = 0.5;
/// The default [`ForecastParams::whim`]. With [`LEARNED_PRIOR`], chosen on validation whims
/// (`aip eval --learned-priors`, `--whim`; `docs/predictor.md`, "The table that learns").
pub const WHIM: f64 = 0.2;

fn default_learned_prior() -> f64 {
    LEARNED_PRIOR
}

fn default_whim() -> f64 {
    WHIM
}

impl Default for ForecastParams {
    fn default() -> Self {
        ForecastParams {
            type_weight: 0.0,
            recent_weight: 3.0,
            recent_steps: 3,
            label_weight: 0.5,
            smoothing: 0.3,
            learned_prior: LEARNED_PRIOR,
            whim: WHIM,
        }
    }
}

impl ForecastParams {
    /// Checks that every weight is a finite number ≥ 0 (and the smoothing > 0).
    pub fn check(&self) -> Result<(), String> {
        for (k, v) in [("type_weight", self.type_weight), ("recent_weight", self.recent_weight), ("label_weight", self.label_weight)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k}: {v} must be a finite number >= 0"));
            }
        }
        if !(self.smoothing.is_finite() && self.smoothing > 0.0) {
            return Err(format!("smoothing: {} must be a finite number > 0", self.smoothing));
        }
        for (k, v) in [("learned_prior", self.learned_prior), ("whim", self.whim)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{k}: {v} must be a probability in [0, 1]"));
            }
        }
        if self.recent_steps > 64 {
            return Err(format!("recent_steps: {} must be at most 64", self.recent_steps));
        }
        Ok(())
    }
}

/// The predictor: a table, the task it is about, and the parameters.
#[derive(Debug, Clone)]
pub struct Forecaster {
    table: LookupTable,
    toolbox: Toolbox,
    params: ForecastParams,
    /// Type index of each label code of the table.
    type_of_code: Vec<usize>,
    /// The toolbox's interaction types, in order.
    types: Vec<String>,
    /// Type codes of the distinct sequences, packed like the table's labels; only built when
    /// the scan cannot read the recent types from the labels ([`Forecaster::reads_types_from_labels`]).
    type_packed: Vec<u64>,
    /// Parts per label in a whole assembly.
    counts: BTreeMap<String, u32>,
    /// The rows the cell learned (they are also in `table`): each one a returning user who
    /// may be at the cell.
    learned: Vec<Vec<String>>,
    /// The likelihoods of the last history forecast with learned rows, so that the next one,
    /// one step longer (the sequencer's history grows a step at a time), scans the table once.
    prefix: PrefixCache,
}

/// [`Forecaster::forecast`]'s likelihoods of its last history (a clone starts empty).
#[derive(Default)]
struct PrefixCache(std::sync::Mutex<Option<Prefix>>);

/// A history, the log-likelihoods of the table and of each learned row over it, and the
/// table's forecast after it.
struct Prefix {
    history: Vec<String>,
    log_t: f64,
    log_r: Vec<f64>,
    last: Distribution,
}

impl Clone for PrefixCache {
    fn clone(&self) -> Self {
        PrefixCache::default()
    }
}

impl std::fmt::Debug for PrefixCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PrefixCache")
    }
}

impl Forecaster {
    /// A predictor over `table` for `toolbox`'s task. Every label of the table must be one of
    /// the toolbox's.
    pub fn new(table: LookupTable, toolbox: &Toolbox, params: ForecastParams) -> Result<Self, String> {
        params.check()?;
        let types = types_by_label(toolbox);
        let mut type_of_code = Vec::with_capacity(table.alphabet().len());
        for l in table.alphabet() {
            let Some(t) = toolbox.interaction_of(l) else {
                return Err(format!("{}: label {l:?} is not a label of the toolbox ({})", table.source(), toolbox.labels().join(" ")));
            };
            type_of_code.push(types.iter().position(|x| x == t).expect("every type is listed"));
        }
        let n = table.distinct();
        let (len, bits, words) = (table.sequence_len(), table.bits, table.words);
        let plane = !reads_types_from_labels(&params, bits, len);
        let mut type_packed = vec![0u64; if plane { n * words } else { 0 }];
        let mut codes = vec![0u16; len];
        let mut buf = vec![0u64; words];
        for u in (0..n).filter(|_| plane) {
            for (c, &l) in codes.iter_mut().zip(&table.unique_codes[u * len..(u + 1) * len]) {
                *c = type_of_code[l as usize] as u16;
            }
            pack_into(&codes, bits, &mut buf);
            for (i, w) in buf.iter().enumerate() {
                type_packed[i * n + u] = *w;
            }
        }
        Ok(Forecaster {
            counts: toolbox.label_counts(),
            table,
            toolbox: toolbox.clone(),
            params,
            type_of_code,
            types,
            type_packed,
            learned: vec![],
            prefix: PrefixCache::default(),
        })
    }

    /// A predictor over `table` (the lookup table with the learned rows after its own, as
    /// `aip-sequencer --learn` merges them) that also asks whether the user is one of those it
    /// learned (`learned`: those same rows on their own). Each learned row is a returning
    /// user who repeats it, departing from it at a step with probability `ε`; the table is
    /// everyone else. The forecast is the mixture of the two, each weighted by its prior
    /// (`π₀` shared among the learned rows, `1 - π₀` the table) times how well it predicted
    /// the history so far:
    ///
    /// ```text
    /// P(l | h) = π_T(h) P_T(l | h) + Σ_r π_r(h) q_r(l | h)
    /// π_r(h) ∝ π₀/m · Π_j q_r(h_j | h_<j),   π_T(h) ∝ (1 - π₀) · Π_j P_T(h_j | h_<j)
    /// q_r(l | h) = (1 - ε) [l = r_K] + ε u(l | h)
    /// ```
    ///
    /// where `u` spreads over the labels that can come next by the parts left (all of `q_r`
    /// when `r_K` cannot come next). Both tables must have the same alphabet.
    pub fn with_learned(
        table: LookupTable,
        learned: Option<LookupTable>,
        toolbox: &Toolbox,
        params: ForecastParams,
    ) -> Result<Self, String> {
        let mut f = Forecaster::new(table, toolbox, params)?;
        if let Some(l) = learned {
            if l.alphabet() != f.table.alphabet() || l.sequence_len() != f.table.sequence_len() {
                return Err(format!(
                    "{}: the learned rows' alphabet [{}] or length {} differs from the table's [{}] and {}",
                    l.source(),
                    l.alphabet().join(" "),
                    l.sequence_len(),
                    f.table.alphabet().join(" "),
                    f.table.sequence_len()
                ));
            }
            f.learned = (0..l.rows()).filter_map(|r| l.row(r)).collect();
        }
        Ok(f)
    }

    /// How many learned rows (returning users) the forecast weighs.
    pub fn learned_rows(&self) -> usize {
        self.learned.len()
    }

    /// The table.
    pub fn table(&self) -> &LookupTable {
        &self.table
    }

    /// The parameters.
    pub fn params(&self) -> &ForecastParams {
        &self.params
    }

    /// The distribution of the next handover after `history`, and the row with the largest
    /// weight (the first on ties) with its eq. (1) distance.
    pub fn forecast<S: AsRef<str>>(&self, history: &[S]) -> Result<(Distribution, Option<(usize, usize)>), PredictError> {
        if self.learned.is_empty() || self.params.learned_prior == 0.0 {
            return self.forecast_table(history);
        }
        let (d, best) = self.forecast_table(history)?;
        if d.labels.is_empty() {
            return Ok((d, best));
        }
        let h: Vec<&str> = history.iter().map(|x| x.as_ref()).collect();
        // how well the table and each learned row predicted the history, step by step, from
        // the last history forecast if this one continues it
        let mut cache = self.prefix.0.lock().unwrap_or_else(|e| e.into_inner());
        let (start, mut log_t, mut log_r, mut last) = match cache.take() {
            Some(c) if c.history.len() <= h.len() && c.history.iter().zip(&h).all(|(a, b)| a == b) => {
                (c.history.len(), c.log_t, c.log_r, Some(c.last))
            }
            _ => (
                0,
                (1.0 - self.params.learned_prior).ln(),
                vec![(self.params.learned_prior / self.learned.len() as f64).ln(); self.learned.len()],
                None,
            ),
        };
        for j in start..h.len() {
            let dj = match last.take() {
                Some(d) => d,
                None => self.forecast_table(&h[..j])?.0,
            };
            log_t += dj.label(h[j]).max(1e-300).ln();
            let next = self.next_parts(&h[..j]);
            for (lr, row) in log_r.iter_mut().zip(&self.learned) {
                *lr += self.repeat(&next, row, j).get(h[j]).copied().unwrap_or(0.0).max(1e-300).ln();
            }
        }
        *cache = Some(Prefix { history: h.iter().map(|x| x.to_string()).collect(), log_t, log_r: log_r.clone(), last: d.clone() });
        drop(cache);
        let top = log_r.iter().copied().fold(log_t, f64::max);
        let wt = (log_t - top).exp();
        let wr: Vec<f64> = log_r.iter().map(|l| (l - top).exp()).collect();
        let total = wt + wr.iter().sum::<f64>();
        let mut p: BTreeMap<&str, f64> = d.labels.iter().map(|x| (x.name.as_str(), x.p * wt / total)).collect();
        let next = self.next_parts(&h);
        for (w, row) in wr.iter().zip(&self.learned) {
            for (l, q) in self.repeat(&next, row, h.len()) {
                if let Some(v) = p.get_mut(l.as_str()) {
                    *v += q * w / total;
                }
            }
        }
        let labels: Vec<Prob> = d.labels.iter().map(|x| Prob { name: x.name.clone(), p: p[x.name.as_str()] }).collect();
        let types = self
            .types
            .iter()
            .map(|t| Prob {
                name: t.clone(),
                p: labels.iter().filter(|x| self.toolbox.interaction_of(&x.name) == Some(t.as_str())).map(|x| x.p).sum(),
            })
            .collect();
        Ok((Distribution { labels, types }, best))
    }

    /// The labels that can come next after `history` and their parts left (at least 1): what
    /// every learned row's [`Forecaster::repeat`] departs to, computed once per history.
    fn next_parts(&self, history: &[&str]) -> (Vec<String>, Vec<f64>) {
        let possible: Vec<String> = match self.toolbox.next_labels(history) {
            Ok(p) => p,
            Err(_) => self.toolbox.labels().into_iter().filter(|l| self.left(l, history) > 0).collect(),
        };
        let left = possible.iter().map(|l| self.left(l, history).max(1) as f64).collect();
        (possible, left)
    }

    /// `q_r(· | history)` for a history of `k` steps whose next parts are `next`
    /// ([`Forecaster::next_parts`]): a returning user who repeats `row`, departing from it with
    /// probability `ε` to any label that can come next (by the parts left).
    fn repeat(&self, (possible, left): &(Vec<String>, Vec<f64>), row: &[String], k: usize) -> BTreeMap<String, f64> {
        let sum: f64 = left.iter().sum::<f64>().max(1.0);
        let own = row.get(k).filter(|l| possible.contains(l));
        let eps = if own.is_some() { self.params.whim } else { 1.0 };
        let mut q: BTreeMap<String, f64> = possible.iter().zip(left).map(|(l, n)| (l.clone(), eps * n / sum)).collect();
        if let Some(l) = own {
            *q.get_mut(l).expect("possible") += 1.0 - eps;
        }
        q
    }

    /// The table's forecast alone (no returning users).
    fn forecast_table<S: AsRef<str>>(&self, history: &[S]) -> Result<(Distribution, Option<(usize, usize)>), PredictError> {
        let codes = self.table.encode_history(history)?;
        let k = codes.len();
        let labels = self.toolbox.labels();
        if k >= self.table.sequence_len() {
            return Ok((Distribution { labels: vec![], types: vec![] }, None));
        }
        // the task model: which labels can come next, and how many parts of each are left
        let left: BTreeMap<&str, u32> = labels.iter().map(|l| (l.as_str(), self.left(l, history))).collect();
        let possible: Vec<String> = match self.toolbox.next_labels(history) {
            Ok(p) => p,
            // a history no assignment of parts explains (the cell confirmed something the rules
            // forbid): fall back on the parts left
            Err(_) => labels.iter().filter(|l| left[l.as_str()] > 0).cloned().collect(),
        };
        let (votes, best) = self.scan(&codes);
        // votes per type, and per label of the toolbox
        let mut type_votes = vec![0.0; self.types.len()];
        let mut label_votes: BTreeMap<&str, f64> = BTreeMap::new();
        for (c, v) in votes.iter().enumerate() {
            type_votes[self.type_of_code[c]] += v;
            *label_votes.entry(self.table.alphabet()[c].as_str()).or_insert(0.0) += v;
        }
        let alpha = self.params.smoothing;
        let left_total: f64 = possible.iter().map(|l| left[l.as_str()] as f64).sum::<f64>().max(1.0);
        let type_index = |l: &str| self.types.iter().position(|t| Some(t.as_str()) == self.toolbox.interaction_of(l)).unwrap_or(0);
        // per type: its possible labels' prior share and their smoothed votes
        let mut type_mass = vec![0.0; self.types.len()];
        let mut within: Vec<Vec<(&str, f64)>> = vec![vec![]; self.types.len()];
        for l in &possible {
            let t = type_index(l);
            let prior = alpha * left[l.as_str()].max(1) as f64 / left_total;
            type_mass[t] += prior;
            within[t].push((l.as_str(), label_votes.get(l.as_str()).copied().unwrap_or(0.0) + prior));
        }
        for (t, m) in type_mass.iter_mut().enumerate() {
            if !within[t].is_empty() {
                *m += type_votes[t];
            }
        }
        let total: f64 = type_mass.iter().sum();
        let types: Vec<Prob> = self.types.iter().zip(&type_mass).map(|(t, m)| Prob { name: t.clone(), p: m / total }).collect();
        let mut lp: BTreeMap<&str, f64> = BTreeMap::new();
        for (t, w) in within.iter().enumerate() {
            let s: f64 = w.iter().map(|(_, v)| v).sum();
            for (l, v) in w {
                lp.insert(l, types[t].p * v / s);
            }
        }
        let labels = labels.iter().map(|l| Prob { name: l.clone(), p: lp.get(l.as_str()).copied().unwrap_or(0.0) }).collect();
        Ok((Distribution { labels, types }, best))
    }

    /// The forecast as a prediction: `next` is the most probable label of the most probable
    /// type (the robot pre-grasps per type), `confidence` its probability, `row` and `sequence`
    /// the row with the largest weight.
    pub fn predict<S: AsRef<str>>(&self, history: &[S]) -> Result<Prediction, PredictError> {
        let (d, best_row) = self.forecast(history)?;
        let row = best_row.map(|(u, _)| u);
        let sequence = row.and_then(|u| self.table.row(self.table.unique_first[u] as usize)).unwrap_or_default();
        let Some(ty) = d.best_type().map(|t| t.name.clone()) else {
            return Ok(Prediction {
                next: None,
                sequence,
                row: row.map(|u| self.table.unique_first[u] as usize),
                distance: best_row.map(|(_, d)| d),
                confidence: None,
                reason: Some(format!("history is complete: all {} steps are done", self.table.sequence_len())),
                distribution: Some(d),
            });
        };
        let next = best(d.labels.iter().filter(|p| self.toolbox.interaction_of(&p.name) == Some(ty.as_str()))).cloned();
        Ok(Prediction {
            next: next.as_ref().map(|p| p.name.clone()),
            sequence,
            row: row.map(|u| self.table.unique_first[u] as usize),
            distance: best_row.map(|(_, d)| d),
            confidence: next.map(|p| p.p),
            reason: None,
            distribution: Some(d),
        })
    }

    /// Parts of `label` not yet handed over in `history`.
    fn left<S: AsRef<str>>(&self, label: &str, history: &[S]) -> u32 {
        let used = history.iter().filter(|h| h.as_ref() == label).count() as u32;
        self.counts.get(label).copied().unwrap_or(0).saturating_sub(used)
    }

    /// One pass over the distinct sequences: the weighted votes per label code for step `K + 1`,
    /// and the distinct sequence of largest weight with its label distance.
    fn scan(&self, codes: &[u16]) -> (Vec<f64>, Option<(usize, usize)>) {
        let t = &self.table;
        let (k, bits, words, n) = (codes.len(), t.bits, t.words, t.distinct());
        let per_word = (64 / bits) as usize;
        let mut hist = vec![0u64; words];
        pack_into(codes, bits, &mut hist);
        let tcodes: Vec<u16> = codes.iter().map(|&c| self.type_of_code[c as usize] as u16).collect();
        let mut thist = vec![0u64; words];
        pack_into(&tcodes, bits, &mut thist);
        let (low, high) = field_masks(bits, k, words);
        let recent_from = k.saturating_sub(self.params.recent_steps);
        let (rlow, rhigh) = range_masks(bits, recent_from, k, words);
        let dist_words = k.div_ceil(per_word);
        let (next_word, next_shift) = (k / per_word, (k % per_word) as u32 * bits);
        let field = if bits == 64 { u64::MAX } else { (1u64 << bits) - 1 };
        let r = k - recent_from;
        // exp(-...) of every (d_type, d_recent, d_label), looked up per row
        let p = &self.params;
        // a distance whose weight is 0 is not counted (its dimension collapses to 0)
        let kt = if p.type_weight > 0.0 { k } else { 0 };
        let r = if p.recent_weight > 0.0 { r } else { 0 };
        let mut weight = vec![0.0; (kt + 1) * (r + 1) * (k + 1)];
        for dt in 0..=kt {
            for dr in 0..=r {
                for dl in 0..=k {
                    weight[(dt * (r + 1) + dr) * (k + 1) + dl] =
                        (-(p.type_weight * dt as f64 + p.recent_weight * dr as f64 + p.label_weight * dl as f64)).exp();
                }
            }
        }
        // the recent type differences from the labels: for every combination of the `r` recent
        // 4-bit labels of a row, how many differ in type from the history's
        let (recent_word, recent_shift) = (recent_from / per_word, (recent_from % per_word) as u32 * bits);
        let recent_table: Vec<u8> = if r > 0 && self.type_packed.is_empty() {
            debug_assert!(reads_types_from_labels(p, bits, t.sequence_len()) && (k - 1) / per_word == recent_word);
            (0..1usize << (4 * r))
                .map(|combo| {
                    (0..r)
                        .filter(|&i| {
                            let c = (combo >> (4 * i)) & 0xF;
                            self.type_of_code.get(c).is_some_and(|&ty| ty != tcodes[recent_from + i] as usize)
                        })
                        .count() as u8
                })
                .collect()
        } else {
            vec![]
        };
        // The scan only counts: per bucket (d_type, d_recent, d_label) and next label, how many
        // rows; the weights are applied to the buckets afterwards (the counts stay in L1: 4
        // bytes per bucket and label). Counter `((d_type (r + 1) + d_recent) (k + 1) + d_label)
        // a + label`.
        let nb = weight.len();
        let a = t.alphabet().len();
        let mut counts = vec![0u32; nb * a];
        // The best row is the first of the heaviest non-empty bucket: with the buckets ranked by
        // weight (0 the heaviest, equal weights one rank), the first row of least rank, a
        // running minimum over the rows (rank per counter, so no division by `a` per row).
        let rank: Vec<u32> = {
            let mut order: Vec<usize> = (0..nb).collect();
            order.sort_by(|&x, &y| weight[y].total_cmp(&weight[x]));
            let mut by_bucket = vec![0u32; nb];
            let mut rk = 0u32;
            for (i, &b) in order.iter().enumerate() {
                if i > 0 && weight[b] != weight[order[i - 1]] {
                    rk += 1;
                }
                by_bucket[b] = rk;
            }
            by_bucket.iter().flat_map(|&rk| std::iter::repeat_n(rk, a)).collect()
        };
        let (mut best_rank, mut best_row, mut best_cell) = (u32::MAX, usize::MAX, 0usize);
        let next = &t.packed[next_word * n..(next_word + 1) * n];
        let (stride_l, stride_r) = (a as u32, ((k + 1) * a) as u32);
        let stride_t = (r as u32 + 1) * stride_r;
        let mut cell = vec![0u32; SCAN_BLOCK];
        // distances of a block of rows first (a loop the compiler vectorises), then the counts
        let mut dl = vec![0u32; SCAN_BLOCK];
        let mut dt = vec![0u32; SCAN_BLOCK];
        let mut dr = vec![0u32; SCAN_BLOCK];
        let distances = |start: usize, end: usize, dl: &mut [u32], dt: &mut [u32], dr: &mut [u32]| {
            for v in [&mut *dl, &mut *dt, &mut *dr] {
                v.iter_mut().for_each(|d| *d = 0);
            }
            for i in 0..dist_words {
                let (lo, hi, rlo, rhi, h, th) = (low[i], high[i], rlow[i], rhigh[i], hist[i], thist[i]);
                let lab = &t.packed[i * n + start..i * n + end];
                let typ: &[u64] = if self.type_packed.is_empty() { &[] } else { &self.type_packed[i * n + start..i * n + end] };
                add_field_distances(dl, lab, h, lo, hi);
                if kt > 0 {
                    add_field_distances(dt, typ, th, lo, hi);
                }
                if r > 0 && recent_table.is_empty() {
                    add_field_distances(dr, typ, th, rlo, rhi);
                }
            }
            if !recent_table.is_empty() {
                let lab = &t.packed[recent_word * n + start..recent_word * n + end];
                let mask = (1u64 << (4 * r)) - 1;
                for (dr, &l) in dr.iter_mut().zip(lab) {
                    *dr = recent_table[((l >> recent_shift) & mask) as usize] as u32;
                }
            }
        };
        for start in (0..n).step_by(SCAN_BLOCK) {
            let end = (start + SCAN_BLOCK).min(n);
            let m = end - start;
            distances(start, end, &mut dl[..m], &mut dt[..m], &mut dr[..m]);
            // every row's counter, in a loop the compiler vectorises; then the counting, whose
            // read-modify-write of a counter is all that is left per row
            let strides = (stride_t, stride_r, stride_l);
            row_cells(&mut cell[..m], (&dl[..m], &dt[..m], &dr[..m]), &next[start..end], (next_shift, field), strides);
            let block_rank = count_cells(&mut counts, &rank, &cell[..m], &t.unique_count[start..end]);
            if block_rank < best_rank {
                // a heavier bucket than any before: its first row in this block
                let j = cell[..m].iter().position(|&c| rank[c as usize] == block_rank).expect("the block's least rank is a row's");
                (best_rank, best_row, best_cell) = (block_rank, start + j, cell[j] as usize);
            }
        }
        let mut votes = vec![0.0; a];
        for (b, w) in weight.iter().enumerate() {
            for c in 0..a {
                votes[c] += w * counts[b * a + c] as f64;
            }
        }
        // the best row and its label distance
        let best = (best_row != usize::MAX).then_some((best_row, (best_cell / a) % (k + 1)));
        (votes, best)
    }
}

/// Every row's counter in [`Forecaster::scan`]: `d_type s_t + d_recent s_r + d_label s_l` plus
/// the row's next label (`(next >> shift) & field`). Compiled for AVX2 where the CPU has it (8
/// rows per instruction; the portable build has no 32-bit vector multiply).
fn row_cells(out: &mut [u32], d: (&[u32], &[u32], &[u32]), next: &[u64], label: (u32, u64), strides: (u32, u32, u32)) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has the feature this variant is compiled for (checked above)
        return unsafe { row_cells_avx2(out, d, next, label, strides) };
    }
    row_cells_portable(out, d, next, label, strides)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn row_cells_avx2(out: &mut [u32], d: (&[u32], &[u32], &[u32]), next: &[u64], label: (u32, u64), strides: (u32, u32, u32)) {
    row_cells_portable(out, d, next, label, strides)
}

#[inline(always)]
fn row_cells_portable(
    out: &mut [u32],
    (dl, dt, dr): (&[u32], &[u32], &[u32]),
    next: &[u64],
    (shift, field): (u32, u64),
    (st, sr, sl): (u32, u32, u32),
) {
    let n = out.len();
    let (dl, dt, dr, next) = (&dl[..n], &dt[..n], &dr[..n], &next[..n]);
    for i in 0..n {
        out[i] = dt[i] * st + dr[i] * sr + dl[i] * sl + ((next[i] >> shift) & field) as u32;
    }
}

/// Adds every row's count to its counter, and returns the least rank among the rows' counters
/// (`u32::MAX` for no rows): the counting of [`Forecaster::scan`], on its own so that its
/// running minimum stays in a register.
#[inline(never)]
fn count_cells(counts: &mut [u32], rank: &[u32], cells: &[u32], row_counts: &[u32]) -> u32 {
    let mut least = u32::MAX;
    for (&c, &n) in cells.iter().zip(row_counts) {
        counts[c as usize] += n;
        least = least.min(rank[c as usize]);
    }
    least
}

/// Whether the scan can count the recent type differences from the packed labels alone (4-bit
/// labels, at most [`RECENT_LOOKUP`] recent steps, all in one word, no weight on the whole
/// history's types): then no plane of type codes is kept, and the scan reads half the memory.
fn reads_types_from_labels(p: &ForecastParams, bits: u32, len: usize) -> bool {
    bits == 4 && p.type_weight == 0.0 && p.recent_steps <= RECENT_LOOKUP && len <= 17
}

/// Most recent steps whose types are read from the labels by a table of `16^steps` entries.
const RECENT_LOOKUP: usize = 3;

/// [`field_masks`] for the positions `from..to` only.
fn range_masks(bits: u32, from: usize, to: usize, words: usize) -> (Vec<u64>, Vec<u64>) {
    let (lo_to, hi_to) = field_masks(bits, to, words);
    let (lo_from, hi_from) = field_masks(bits, from, words);
    (lo_to.iter().zip(&lo_from).map(|(a, b)| a & !b).collect(), hi_to.iter().zip(&hi_from).map(|(a, b)| a & !b).collect())
}

/// Brier score of one forecast: `Σ_l (p_l - [l = truth])²` over the outcomes (0 is perfect, 2
/// the worst; a one-hot forecast scores 0 when right and 2 when wrong).
pub fn brier(probs: &[Prob], truth: &str) -> f64 {
    let mut s: f64 = probs.iter().map(|p| (p.p - if p.name == truth { 1.0 } else { 0.0 }).powi(2)).sum();
    if !probs.iter().any(|p| p.name == truth) {
        s += 1.0;
    }
    s
}

/// The toolbox's interaction types in the order of their first label (the order of every
/// [`Distribution::types`]).
fn types_by_label(toolbox: &Toolbox) -> Vec<String> {
    let mut types: Vec<String> = vec![];
    for l in toolbox.labels() {
        let t = toolbox.interaction_of(&l).unwrap_or_default().to_string();
        if !types.contains(&t) {
            types.push(t);
        }
    }
    types
}

/// Eq. (1)'s answer as a forecast: probability 1 on its label (and its type), 0 elsewhere.
pub fn one_hot(toolbox: &Toolbox, next: Option<&str>) -> Distribution {
    let one = |hit: bool| if hit { 1.0 } else { 0.0 };
    let labels = toolbox.labels().into_iter().map(|l| Prob { p: one(Some(l.as_str()) == next), name: l }).collect();
    let ty = next.and_then(|l| toolbox.interaction_of(l));
    let types = types_by_label(toolbox).into_iter().map(|t| Prob { p: one(Some(t.as_str()) == ty), name: t }).collect();
    Distribution { labels, types }
}

/// Which next-part predictor a service or command uses (`--predictor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PredictorKind {
    /// Eq. (1) of the paper: the next label of the nearest row (what the Table 1 reproduction
    /// uses).
    Nn,
    /// [`Forecaster`]: the distribution of the next part, with the task's rules; the cell's
    /// default (it wins under leave-one-user-out, `docs/results.md`).
    #[default]
    Forecast,
}

impl std::str::FromStr for PredictorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "nn" => Ok(PredictorKind::Nn),
            "forecast" => Ok(PredictorKind::Forecast),
            _ => Err(format!("unknown predictor {s:?}: use nn (eq. 1) or forecast")),
        }
    }
}

impl std::fmt::Display for PredictorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PredictorKind::Nn => "nn",
            PredictorKind::Forecast => "forecast",
        })
    }
}

/// A ready next-part predictor: eq. (1) on a table, or the [`Forecaster`].
#[derive(Debug, Clone)]
pub enum NextPart {
    /// Eq. (1) with its initialisation.
    Nn(Box<LookupTable>, crate::lookup::Init),
    /// The forecast; the initialisation `wait` still means no prediction before the first action.
    Forecast(Box<Forecaster>, crate::lookup::Init),
}

impl NextPart {
    /// `kind` over `table` for `toolbox`'s task, with the default parameters.
    pub fn new(kind: PredictorKind, table: LookupTable, toolbox: &Toolbox, init: crate::lookup::Init) -> Result<Self, String> {
        Ok(match kind {
            PredictorKind::Nn => NextPart::Nn(Box::new(table), init),
            PredictorKind::Forecast => NextPart::Forecast(Box::new(Forecaster::new(table, toolbox, ForecastParams::default())?), init),
        })
    }

    /// `kind` over `table` (the lookup table with the rows the cell learned after its own),
    /// the forecast asking whether the user is one of `learned` (those rows on their own) with
    /// the prior `learned_prior` ([`Forecaster::with_learned`]). Eq. (1) ignores it: it takes
    /// the nearest row of `table`, as the paper does.
    pub fn with_learned(
        kind: PredictorKind,
        table: LookupTable,
        learned: Option<LookupTable>,
        toolbox: &Toolbox,
        init: crate::lookup::Init,
        learned_prior: f64,
    ) -> Result<Self, String> {
        Ok(match kind {
            PredictorKind::Nn => NextPart::Nn(Box::new(table), init),
            PredictorKind::Forecast => {
                let params = ForecastParams { learned_prior, ..ForecastParams::default() };
                NextPart::Forecast(Box::new(Forecaster::with_learned(table, learned, toolbox, params)?), init)
            }
        })
    }

    /// The prediction after `history`.
    pub fn predict<S: AsRef<str>>(&self, history: &[S]) -> Result<Prediction, PredictError> {
        match self {
            NextPart::Nn(t, init) => t.predict(history, *init),
            NextPart::Forecast(f, crate::lookup::Init::Wait) if history.is_empty() => f.table().predict(history, crate::lookup::Init::Wait),
            NextPart::Forecast(f, _) => f.predict(history),
        }
    }

    /// The table it predicts from.
    pub fn table(&self) -> &LookupTable {
        match self {
            NextPart::Nn(t, _) => t,
            NextPart::Forecast(f, _) => f.table(),
        }
    }

    /// Which predictor this is.
    pub fn kind(&self) -> PredictorKind {
        match self {
            NextPart::Nn(..) => PredictorKind::Nn,
            NextPart::Forecast(..) => PredictorKind::Forecast,
        }
    }
}

/// One step `K` of a leave-one-user-out evaluation of a predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct StepForecastScore {
    /// Confirmed steps before the prediction.
    pub k: usize,
    /// Users scored at this step.
    pub total: usize,
    /// Share whose most probable label (the prediction's `next`) was the user's.
    pub accuracy: f64,
    /// Share whose predicted type was the user's.
    pub type_accuracy: f64,
    /// Mean Brier score over the labels (0 best, 2 worst).
    pub brier: f64,
    /// Mean Brier score over the types.
    pub type_brier: f64,
    /// Mean `-ln P(true type)` (infinite when the truth got probability 0).
    pub type_log_loss: f64,
}

/// The whole leave-one-user-out evaluation of a predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ForecastScores {
    /// `nn` (eq. 1 as a one-hot forecast) or `forecast`.
    pub predictor: String,
    /// Per step.
    pub by_step: Vec<StepForecastScore>,
    /// Means over every step of every user.
    pub accuracy: f64,
    /// Type accuracy over every step.
    pub type_accuracy: f64,
    /// Mean label Brier score.
    pub brier: f64,
    /// Mean type Brier score.
    pub type_brier: f64,
    /// Mean type log loss.
    pub type_log_loss: f64,
    /// Predictions of the wrong type per assembly.
    pub wrong_types_per_assembly: f64,
    /// Reliability of the predicted type: per bin of its stated probability (`[lo, hi)`), the
    /// number of predictions, their mean stated probability and how often the type was right.
    pub reliability: Vec<ReliabilityBin>,
}

/// One bin of a reliability curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ReliabilityBin {
    /// Lower edge of the stated probability.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Predictions in the bin.
    pub n: usize,
    /// Their mean stated probability.
    pub stated: f64,
    /// The share that was right.
    pub observed: f64,
}

/// Which predictor [`forecast_loo`] scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scored {
    /// Eq. (1), `init most-frequent`, as a one-hot forecast.
    NearestNeighbour,
    /// [`Forecaster`] with these parameters.
    Forecast(ForecastParams),
}

/// Which history the predictor sees in [`forecast_loo`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Histories {
    /// The user's own sequence.
    Own,
    /// The history the cell confirms: when the predicted type was right, the robot brought the
    /// predicted label and the human took it (any part of the wanted type will do), so that
    /// label is what the history records; when it was wrong, the predictor's most probable
    /// label of the true type (eq. 1 restricted to rows with that type next, for `nn`). The
    /// history then departs from the user's own sequence in labels, never in types.
    Cell,
}

/// Leave-one-user-out: for every row `u`, the table without `u` predicts `S_u[K]` from the
/// first `K` steps of the history `histories` says, for every `K`.
pub fn forecast_loo(table: &LookupTable, toolbox: &Toolbox, scored: Scored, histories: Histories) -> Result<ForecastScores, String> {
    forecast_loo_each(table, toolbox, scored, histories, |_| {})
}

/// One prediction of [`forecast_loo_each`]: user `user` (their row left out) at step `k`.
#[derive(Debug, Clone, Copy)]
pub struct LooStep<'a> {
    /// The row left out.
    pub user: usize,
    /// The step (the history's length).
    pub k: usize,
    /// The label the user really wanted next, `S_u[k]`.
    pub truth: &'a str,
    /// What the predictor gave (eq. (1) as a one-hot distribution).
    pub forecast: &'a Distribution,
}

/// [`forecast_loo`], which also hands `each` every prediction it scores, in the order of the
/// rows and then of the steps.
pub fn forecast_loo_each(
    table: &LookupTable,
    toolbox: &Toolbox,
    scored: Scored,
    histories: Histories,
    mut each: impl FnMut(LooStep<'_>),
) -> Result<ForecastScores, String> {
    if table.rows() < 2 {
        return Err(format!("{}: leave-one-out needs at least 2 rows, it has {}", table.source(), table.rows()));
    }
    let n = table.sequence_len();
    let mut by: Vec<StepForecastScore> = (0..n).map(|k| StepForecastScore { k, ..Default::default() }).collect();
    let mut stated: Vec<(f64, bool)> = vec![];
    let mut wrong = 0usize;
    for u in 0..table.rows() {
        let truth = table.row(u).expect("row in range");
        let mut seen: Vec<String> = vec![];
        let rest = table.without_row(u).map_err(|e| e.to_string())?;
        let f = match scored {
            Scored::Forecast(p) => Some(Forecaster::new(rest.clone(), toolbox, p)?),
            Scored::NearestNeighbour => None,
        };
        for (k, s) in by.iter_mut().enumerate() {
            let (next, d) = match &f {
                Some(f) => {
                    let p = f.predict(&seen[..k]).map_err(|e| e.to_string())?;
                    (p.next, p.distribution.unwrap_or_default())
                }
                None => {
                    let p = rest.predict(&seen[..k], crate::lookup::Init::MostFrequent).map_err(|e| e.to_string())?;
                    let d = one_hot(toolbox, p.next.as_deref());
                    (p.next, d)
                }
            };
            each(LooStep { user: u, k, truth: &truth[k], forecast: &d });
            let ty = toolbox.interaction_of(&truth[k]).unwrap_or_default();
            let said = next.as_deref().and_then(|l| toolbox.interaction_of(l));
            seen.push(match (histories, &next) {
                (Histories::Own, _) => truth[k].clone(),
                (Histories::Cell, Some(l)) if said == Some(ty) => l.clone(),
                (Histories::Cell, _) => {
                    let of_type = |l: &str| toolbox.interaction_of(l) == Some(ty);
                    match (&f, best(d.labels.iter().filter(|p| of_type(&p.name) && p.p > 0.0))) {
                        (Some(_), Some(b)) => b.name.clone(),
                        _ => rest.predict_where(&seen, of_type).ok().and_then(|p| p.next).unwrap_or_else(|| truth[k].clone()),
                    }
                }
            });
            s.total += 1;
            s.accuracy += (next.as_deref() == Some(truth[k].as_str())) as u8 as f64;
            s.type_accuracy += (said == Some(ty)) as u8 as f64;
            wrong += (said.is_some() && said != Some(ty)) as usize;
            s.brier += brier(&d.labels, &truth[k]);
            s.type_brier += brier(&d.types, ty);
            s.type_log_loss += -d.interaction(ty).ln();
            if let Some(b) = d.best_type() {
                stated.push((b.p, Some(b.name.as_str()) == Some(ty)));
            }
        }
    }
    let all = by.iter().map(|s| s.total).sum::<usize>().max(1) as f64;
    let mean = |f: fn(&StepForecastScore) -> f64| by.iter().map(f).sum::<f64>() / all;
    let (accuracy, type_accuracy, brier_m, type_brier, type_log_loss) =
        (mean(|s| s.accuracy), mean(|s| s.type_accuracy), mean(|s| s.brier), mean(|s| s.type_brier), mean(|s| s.type_log_loss));
    for s in &mut by {
        let t = s.total.max(1) as f64;
        s.accuracy /= t;
        s.type_accuracy /= t;
        s.brier /= t;
        s.type_brier /= t;
        s.type_log_loss /= t;
    }
    let edges = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0 + 1e-9];
    let mut reliability = vec![];
    for w in edges.windows(2) {
        let inb: Vec<&(f64, bool)> = stated.iter().filter(|(p, _)| *p >= w[0] && *p < w[1]).collect();
        let m = inb.len().max(1) as f64;
        reliability.push(ReliabilityBin {
            lo: w[0],
            hi: w[1].min(1.0),
            n: inb.len(),
            stated: inb.iter().map(|(p, _)| p).sum::<f64>() / m,
            observed: inb.iter().filter(|(_, r)| *r).count() as f64 / m,
        });
    }
    Ok(ForecastScores {
        predictor: match scored {
            Scored::NearestNeighbour => "nn".into(),
            Scored::Forecast(_) => "forecast".into(),
        },
        by_step: by,
        accuracy,
        type_accuracy,
        brier: brier_m,
        type_brier,
        type_log_loss,
        wrong_types_per_assembly: wrong as f64 / table.rows() as f64,
        reliability,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Action;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn h(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    fn shipped() -> Forecaster {
        Forecaster::new(LookupTable::shipped(), &Toolbox::default_toolbox(), ForecastParams::default()).unwrap()
    }

    /// A random assembly that obeys the toolbox's rules, as labels.
    fn random_assembly(tb: &Toolbox, rng: &mut ChaCha8Rng) -> Vec<String> {
        let mut s = tb.start();
        let mut out = vec![];
        while out.len() < tb.steps() {
            let f: Vec<Action> = tb.feasible(&s);
            let a = f[rng.random_range(0..f.len())];
            out.push(tb.label_of(a).to_string());
            s = tb.apply(&s, a);
        }
        out
    }

    #[test]
    fn probabilities_sum_to_one_and_every_label_is_listed() {
        let f = shipped();
        let tb = Toolbox::default_toolbox();
        for k in 0..17 {
            let row = f.table().row(3).unwrap();
            let (d, _) = f.forecast(&row[..k]).unwrap();
            let s: f64 = d.labels.iter().map(|p| p.p).sum();
            let st: f64 = d.types.iter().map(|p| p.p).sum();
            assert!((s - 1.0).abs() < 1e-12 && (st - 1.0).abs() < 1e-12, "K = {k}: {s} {st}");
            assert_eq!(d.labels.iter().map(|p| p.name.clone()).collect::<Vec<_>>(), tb.labels());
            for t in &d.types {
                let of: f64 = d.labels.iter().filter(|p| tb.interaction_of(&p.name) == Some(t.name.as_str())).map(|p| p.p).sum();
                assert!((of - t.p).abs() < 1e-12, "a type's probability is the sum of its labels'");
            }
        }
    }

    /// A toolbox of three plates A, B, C: no rules, no screws.
    fn abc_toolbox() -> Toolbox {
        Toolbox::parse(
            "format = \"aip-toolbox\"\nversion = 1\njoints = []\n[interactions]\nA = \"plate\"\nB = \"plate\"\nC = \"plate\"\n\
             [[plates]]\nid = \"A\"\nlabel = \"A\"\n[[plates]]\nid = \"B\"\nlabel = \"B\"\n[[plates]]\nid = \"C\"\nlabel = \"C\"\n\
             [stations]\nplate = [0.4, -0.4, 0.05]\n",
            "t",
        )
        .unwrap()
    }

    #[test]
    fn closed_form_on_a_table_of_one_repeated_row() {
        // two identical rows "A B C" of a toolbox with plates A, B, C (no rules, no screws):
        // after "A", every row votes B with weight 2 (distance 0); the pseudo-count 0.5 is spread
        // over the possible B and C by their parts left (1 each): P(B) = (2 + 0.25) / 2.5
        let tb = abc_toolbox();
        let table = LookupTable::parse("A B C\nA B C\n", "t", None).unwrap();
        let f = Forecaster::new(table, &tb, ForecastParams { smoothing: 0.5, ..ForecastParams::default() }).unwrap();
        let (d, best) = f.forecast(&h("A")).unwrap();
        assert!((d.label("B") - 2.25 / 2.5).abs() < 1e-12, "{d:?}");
        assert!((d.label("C") - 0.25 / 2.5).abs() < 1e-12);
        assert_eq!(d.label("A"), 0.0, "A is used up");
        assert_eq!(best, Some((0, 0)));
        // after "B", both rows vote B again, which is used up: their votes stay with the type
        // (plate) and are shared among its possible labels A and C by the parts left
        let (d, _) = f.forecast(&h("B")).unwrap();
        assert_eq!(d.label("B"), 0.0);
        assert!((d.label("A") - 0.5).abs() < 1e-12 && (d.label("C") - 0.5).abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn a_returning_user_is_recognised_from_the_history_in_closed_form() {
        // plates A, B, C, no rules; the table "A B C" twice, and the learned row "A C B" (also
        // in the merged table). After "A": the table predicted A with P_T(A | -) and the
        // learned row with q(A) = (1 - ε) + ε/3; the mixture weighs them by prior x that
        let tb = abc_toolbox();
        let merged = LookupTable::parse("A B C\nA B C\nA C B\n", "t", None).unwrap();
        let learned = LookupTable::parse("A C B\n", "learned", Some(merged.alphabet())).unwrap();
        let (pi, eps) = (0.4, 0.1);
        let params = ForecastParams { learned_prior: pi, whim: eps, ..ForecastParams::default() };
        let f = Forecaster::with_learned(merged.clone(), Some(learned), &tb, params).unwrap();
        assert_eq!(f.learned_rows(), 1);
        let (t0, _) = f.forecast_table(&h("")).unwrap();
        let (t1, _) = f.forecast_table(&h("A")).unwrap();
        let wt = (1.0 - pi) * t0.label("A");
        let wr = pi * ((1.0 - eps) + eps / 3.0);
        let (post_t, post_r) = (wt / (wt + wr), wr / (wt + wr));
        // after "A" the learned row says C with 1 - ε, and ε over the possible B and C
        let (d, _) = f.forecast(&h("A")).unwrap();
        let want_c = post_t * t1.label("C") + post_r * ((1.0 - eps) + eps / 2.0);
        let want_b = post_t * t1.label("B") + post_r * (eps / 2.0);
        assert!((d.label("C") - want_c).abs() < 1e-12, "{d:?} vs {want_c}");
        assert!((d.label("B") - want_b).abs() < 1e-12);
        assert_eq!(d.label("A"), 0.0, "A is used up: no component gives it probability");
        assert!((d.types[0].p - 1.0).abs() < 1e-12);
        // no returning user (prior 0) is the table alone
        let plain = Forecaster::with_learned(merged, None, &tb, ForecastParams::default()).unwrap();
        let zero = Forecaster { params: ForecastParams { learned_prior: 0.0, ..params }, ..f.clone() };
        assert_eq!(zero.forecast(&h("A")).unwrap().0.labels, plain.forecast(&h("A")).unwrap().0.labels);
        // a bad prior or whim rate is refused by name
        for (k, bad) in
            [("learned_prior", ForecastParams { learned_prior: 1.5, ..params }), ("whim", ForecastParams { whim: f64::NAN, ..params })]
        {
            let e = Forecaster::new(LookupTable::parse("A B C\n", "t", None).unwrap(), &tb, bad).unwrap_err();
            assert!(e.contains(k), "{e}");
        }
    }

    #[test]
    fn the_shipped_table_recognises_a_returning_user_and_forgets_a_new_one() {
        let tb = Toolbox::default_toolbox();
        let base = LookupTable::shipped();
        let own = base.row(5).unwrap();
        let text: String = (0..base.rows()).map(|r| base.row(r).unwrap().join(" ") + "\n").collect::<String>() + &own.join(" ");
        let merged = LookupTable::parse(&text, "t", Some(base.alphabet())).unwrap();
        let learned = LookupTable::parse(&own.join(" "), "learned", Some(base.alphabet())).unwrap();
        let f = Forecaster::with_learned(merged.clone(), Some(learned), &tb, ForecastParams::default()).unwrap();
        let table = Forecaster::new(merged, &tb, ForecastParams::default()).unwrap();
        // the returning user: after a few steps that all match, the posterior of the learned
        // row passes 0.9, so the forecast of its next part is within a tenth of the way from
        // the row's own q_r (1 - ε and a share of ε) to the table's
        for k in 4..16 {
            let (d, _) = f.forecast(&own[..k]).unwrap();
            let (t, _) = table.forecast(&own[..k]).unwrap();
            let hk: Vec<&str> = own[..k].iter().map(String::as_str).collect();
            let q = f.repeat(&f.next_parts(&hk), &own, hk.len())[&own[k]];
            let (p, pt) = (d.label(&own[k]), t.label(&own[k]));
            assert!(q > 1.0 - WHIM, "K = {k}: {q}");
            assert!((p - q).abs() <= 0.1 * (pt - q).abs() + 1e-12, "K = {k}: {p}, the row's {q}, the table's {pt}");
            let s: f64 = d.labels.iter().map(|p| p.p).sum();
            assert!((s - 1.0).abs() < 1e-9, "K = {k}: {s}");
        }
        // another user, whose sequence departs from the learned row: the forecast comes back
        // to the table's within a few steps
        let other = base.row(20).unwrap();
        assert!(other.iter().zip(&own).take(8).filter(|(a, b)| a != b).count() >= 3, "row 20 departs from row 5");
        let (d, _) = f.forecast(&other[..12]).unwrap();
        let (t, _) = table.forecast(&other[..12]).unwrap();
        for (x, y) in d.labels.iter().zip(&t.labels) {
            assert!((x.p - y.p).abs() < 0.02, "{}: {} vs the table's {}", x.name, x.p, y.p);
        }
        // the likelihoods kept between forecasts: a history forecast step by step, then a
        // correction (a shorter, different history), give exactly the forecasts from scratch
        let stepwise = f.clone();
        for k in (0..17).chain([9, 3, 12]) {
            let fresh = f.clone();
            let hk: Vec<String> = if k == 9 { other[..9].to_vec() } else { own[..k].to_vec() };
            assert_eq!(stepwise.forecast(&hk).unwrap().0, fresh.forecast(&hk).unwrap().0, "K = {k}");
        }
        // a learned table of another alphabet is refused
        let odd = LookupTable::parse("FP SP SC SC SC SC SC SC SC SC SC SC SC SC SC SC SC", "x", None).unwrap();
        let e = Forecaster::with_learned(table.table().clone(), Some(odd), &tb, ForecastParams::default()).unwrap_err();
        assert!(e.contains("x: the learned rows' alphabet"), "{e}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: std::env::var("AIP_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300),
            ..Default::default()
        })]
        /// Over histories generated by the toolbox's own rules (a random feasible handover at
        /// every step), the forecast gives probability exactly to the parts that can come next.
        #[test]
        fn never_gives_probability_to_a_part_that_cannot_come_next(seed in proptest::prelude::any::<u64>(), k in 0usize..17) {
            let tb = Toolbox::default_toolbox();
            let a = random_assembly(&tb, &mut ChaCha8Rng::seed_from_u64(seed));
            let possible = tb.next_labels(&a[..k]).unwrap();
            proptest::prop_assert!(possible.contains(&a[k]), "the true next part is possible");
            let (d, _) = shipped().forecast(&a[..k]).unwrap();
            for p in &d.labels {
                proptest::prop_assert!(p.p >= 0.0 && p.p.is_finite());
                proptest::prop_assert_eq!(p.p > 0.0, possible.contains(&p.name), "after {:?}: {} has p = {}", &a[..k], p.name, p.p);
            }
        }
    }

    #[test]
    fn a_divider_never_comes_before_its_bottom_plate_nor_a_screw_first() {
        let f = shipped();
        let (d, _) = f.forecast::<String>(&[]).unwrap();
        assert_eq!(d.label("MP"), 0.0);
        assert_eq!(d.label("SC"), 0.0);
        assert_eq!(d.interaction("screw"), 0.0);
        assert!(d.interaction("plate") > 0.999);
    }

    #[test]
    fn beats_eq_1_under_leave_one_user_out_on_the_cells_histories() {
        // the cell's confirmed history departs from the user's own sequence in labels whenever
        // the robot brought another part of the wanted type; eq. (1) on it makes 3.31 wrong-type
        // predictions per assembly (as the cell measures), the forecast fewer, with a lower Brier
        // score than eq. (1) as a one-hot forecast
        let (t, tb) = (LookupTable::shipped(), Toolbox::default_toolbox());
        for h in [Histories::Own, Histories::Cell] {
            let nn = forecast_loo(&t, &tb, Scored::NearestNeighbour, h).unwrap();
            let f = forecast_loo(&t, &tb, Scored::Forecast(ForecastParams::default()), h).unwrap();
            assert!(f.brier < nn.brier && f.type_brier < nn.type_brier, "{h:?}: brier {} vs {}", f.brier, nn.brier);
            assert!(
                f.wrong_types_per_assembly < nn.wrong_types_per_assembly,
                "{h:?}: {} vs {}",
                f.wrong_types_per_assembly,
                nn.wrong_types_per_assembly
            );
            assert!(f.type_log_loss.is_finite(), "the true type never got probability 0");
        }
        let nn = forecast_loo(&t, &tb, Scored::NearestNeighbour, Histories::Cell).unwrap();
        assert!((nn.wrong_types_per_assembly - 3.31).abs() < 0.01, "{}", nn.wrong_types_per_assembly);
    }

    #[test]
    fn each_prediction_leave_one_user_out_scores_is_handed_out_once() {
        // every user's every step, in order, and the distributions handed out are the ones
        // scored: their type Brier score is the scores' own
        let (t, tb) = (LookupTable::shipped(), Toolbox::default_toolbox());
        let mut seen = vec![];
        let mut brier_sum = 0.0;
        let s = forecast_loo_each(&t, &tb, Scored::Forecast(ForecastParams::default()), Histories::Own, |x| {
            assert_eq!(x.truth, t.row(x.user).unwrap()[x.k]);
            brier_sum += brier(&x.forecast.types, tb.interaction_of(x.truth).unwrap());
            seen.push((x.user, x.k));
        })
        .unwrap();
        let all: Vec<(usize, usize)> = (0..t.rows()).flat_map(|u| (0..t.sequence_len()).map(move |k| (u, k))).collect();
        assert_eq!(seen, all);
        assert!((brier_sum / all.len() as f64 - s.type_brier).abs() < 1e-12, "{} vs {}", brier_sum / all.len() as f64, s.type_brier);
        assert_eq!(s, forecast_loo(&t, &tb, Scored::Forecast(ForecastParams::default()), Histories::Own).unwrap());
    }

    #[test]
    fn reading_recent_types_from_the_labels_equals_the_type_plane() {
        // the default reads the recent types from the packed labels; a type weight of 1e-300
        // (exp(-1e-300 d) == 1 in f64) forces the plane of type codes: the same numbers
        let (t, tb) = (LookupTable::shipped(), Toolbox::default_toolbox());
        let fast = Forecaster::new(t.clone(), &tb, ForecastParams::default()).unwrap();
        let plane = Forecaster::new(t.clone(), &tb, ForecastParams { type_weight: 1e-300, ..ForecastParams::default() }).unwrap();
        assert!(fast.type_packed.is_empty() && !plane.type_packed.is_empty());
        for u in 0..t.rows() {
            let row = t.row(u).unwrap();
            for k in 0..row.len() {
                let (a, ba) = fast.forecast(&row[..k]).unwrap();
                let (b, bb) = plane.forecast(&row[..k]).unwrap();
                assert_eq!(ba, bb);
                for (x, y) in a.labels.iter().zip(&b.labels) {
                    assert!((x.p - y.p).abs() < 1e-12, "user {u}, K = {k}: {x:?} vs {y:?}");
                }
            }
        }
    }

    /// The scan's weighted votes and heaviest row, by their definition: every distinct row's
    /// distances and weight, one row at a time.
    fn scan_by_definition(f: &Forecaster, history: &[String]) -> (Vec<f64>, Option<(usize, usize)>) {
        let (t, p, k) = (&f.table, &f.params, history.len());
        let type_of = |l: &str| f.toolbox.interaction_of(l).unwrap().to_string();
        let mut votes = vec![0.0; t.alphabet().len()];
        let mut best: Option<(usize, f64, usize)> = None;
        for u in 0..t.distinct() {
            let row = t.row(t.unique_first[u] as usize).unwrap();
            let dl = (0..k).filter(|&i| row[i] != history[i]).count();
            let dt = if p.type_weight > 0.0 { (0..k).filter(|&i| type_of(&row[i]) != type_of(&history[i])).count() } else { 0 };
            let from = k.saturating_sub(p.recent_steps);
            let dr = if p.recent_weight > 0.0 { (from..k).filter(|&i| type_of(&row[i]) != type_of(&history[i])).count() } else { 0 };
            let w = (-(p.type_weight * dt as f64 + p.recent_weight * dr as f64 + p.label_weight * dl as f64)).exp();
            let code = t.alphabet().iter().position(|a| *a == row[k]).unwrap();
            votes[code] += w * t.unique_count[u] as f64;
            if best.is_none_or(|(_, bw, _)| w > bw) {
                best = Some((u, w, dl));
            }
        }
        (votes, best.map(|(u, _, d)| (u, d)))
    }

    #[test]
    fn the_scan_counts_what_weighting_every_row_gives() {
        // more distinct rows than three scan blocks, with repeats, and histories whose nearest
        // rows are first met in a late block
        let tb = Toolbox::default_toolbox();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let pool: Vec<Vec<String>> = (0..3 * SCAN_BLOCK + 500).map(|_| random_assembly(&tb, &mut rng)).collect();
        let mut rows: Vec<&Vec<String>> = pool.iter().collect();
        for _ in 0..2000 {
            rows.push(&pool[rng.random_range(0..pool.len())]);
        }
        let text: String = rows.iter().map(|r| r.join(" ") + "\n").collect();
        let table = LookupTable::parse(&text, "random", None).unwrap();
        assert!(table.distinct() > 3 * SCAN_BLOCK && table.rows() > table.distinct());
        let late = pool.last().unwrap().clone();
        let params = [ForecastParams::default(), ForecastParams { type_weight: 0.3, recent_steps: 5, ..ForecastParams::default() }];
        for p in params {
            let f = Forecaster::new(table.clone(), &tb, p).unwrap();
            for (i, history) in [late.clone(), pool[17].clone(), random_assembly(&tb, &mut rng)].iter().enumerate() {
                for k in [0, 1, 2, 5, 9, 13, 16] {
                    let h = &history[..k];
                    let codes = table.encode_history(h).unwrap();
                    let (votes, best) = f.scan(&codes);
                    let (want, want_best) = scan_by_definition(&f, h);
                    assert_eq!(best, want_best, "history {i}, K = {k}");
                    for (c, (a, b)) in votes.iter().zip(&want).enumerate() {
                        assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "history {i}, K = {k}, label {c}: {a} vs {b}");
                    }
                }
            }
            // the late row's own prefix: its nearest row is itself, in the last block
            let (_, best) = f.scan(&table.encode_history(&late[..16]).unwrap());
            assert!(best.is_some_and(|(u, d)| d == 0 && u > 2 * SCAN_BLOCK), "{best:?}");
        }
    }

    #[test]
    fn brier_of_a_one_hot_forecast_is_0_or_2() {
        let tb = Toolbox::default_toolbox();
        let d = one_hot(&tb, Some("FP"));
        assert_eq!(brier(&d.labels, "FP"), 0.0);
        assert_eq!(brier(&d.labels, "SP"), 2.0);
        assert_eq!(brier(&d.types, "plate"), 0.0);
        assert_eq!(brier(&one_hot(&tb, None).labels, "SP"), 1.0);
    }

    #[test]
    fn a_table_label_outside_the_toolbox_is_refused_by_name() {
        let table = LookupTable::parse("FP XX\n", "mine.txt", None).unwrap();
        let e = Forecaster::new(table, &Toolbox::default_toolbox(), ForecastParams::default()).unwrap_err();
        assert!(e.contains("mine.txt") && e.contains("\"XX\""), "{e}");
        let e = ForecastParams { smoothing: f64::NAN, ..ForecastParams::default() }.check().unwrap_err();
        assert!(e.contains("smoothing"), "{e}");
    }
}
