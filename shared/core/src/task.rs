//! The assembly task: the toolbox's parts, which label each has, what may come before what, and
//! a seeded generator of users' preferred sequences (the rows of the lookup table, eq. 1).
//!
//! Format (`aip-toolbox` v2, TOML; v1 still read) in `docs/formats.md`; the default is `robots/toolbox.toml`,
//! embedded in the binary.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::human::ReachModel;

/// The shipped toolbox, `robots/toolbox.toml`.
pub const DEFAULT_TOOLBOX: &str = include_str!("../../../robots/toolbox.toml");

/// A plate of the toolbox.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Plate {
    /// Unique id (`FP1`).
    pub id: String,
    /// Label in sequences (`FP`).
    pub label: String,
    /// Description.
    #[serde(default)]
    pub name: String,
    /// Plates that must be in place first.
    #[serde(default)]
    pub after: Vec<String>,
}

/// A screwed joint between two plates.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ScrewJoint {
    /// The two plates it joins.
    pub plates: [String; 2],
    /// Number of screws.
    pub screws: u32,
}

/// What the cell needs to know about one interaction type (`[types.<type>]`, version 2): the
/// robot's motion durations (the paper's Table 1 for plates and screws), where the robot's grasp
/// frame meets the human's wrist, and how the human reaches (the simulated coworker follows it;
/// the robot's ready posture faces its mean end point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TypeParams {
    /// Rest → pre-grasp above the type's station (s).
    pub pregrasp_s: f64,
    /// Grasp + handover: descend and close, lift to the ready posture, reach the hand (s).
    pub handover_s: f64,
    /// The grasp frame's offset from the human's wrist at the handover (cell frame, m).
    pub handover_offset: [f64; 3],
    /// The human's reach towards the handover.
    pub reach: ReachModel,
}

impl TypeParams {
    fn check(&self, key: &str) -> Result<(), String> {
        let r = &self.reach;
        for (name, v) in [("pregrasp_s", self.pregrasp_s), ("handover_s", self.handover_s), ("reach.duration", r.duration)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{key}.{name}: {v} is not a positive number of seconds"));
            }
        }
        let vectors = [
            ("handover_offset", self.handover_offset),
            ("reach.start", r.start),
            ("reach.end", r.end),
            ("reach.start_spread", r.start_spread),
            ("reach.end_spread", r.end_spread),
            ("reach.arc_dir", r.arc_dir),
        ];
        for (name, v) in vectors {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(format!("{key}.{name}: {v:?} has a value that is not a finite number"));
            }
        }
        for (name, v) in [("reach.duration_spread", r.duration_spread), ("reach.arc_spread", r.arc_spread)] {
            if !(0.0..1.0).contains(&v) {
                return Err(format!("{key}.{name}: {v} must be in [0, 1)"));
            }
        }
        if !r.arc.is_finite() {
            return Err(format!("{key}.reach.arc: {} is not a finite number", r.arc));
        }
        Ok(())
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    format: String,
    version: u32,
    interactions: BTreeMap<String, String>,
    plates: Vec<Plate>,
    joints: Vec<ScrewJoint>,
    stations: BTreeMap<String, [f64; 3]>,
    #[serde(default)]
    types: Option<BTreeMap<String, TypeParams>>,
}

/// The toolbox task.
#[derive(Debug, Clone, PartialEq)]
pub struct Toolbox {
    /// Interaction type of each label (`FP` → `plate`, `SC` → `screw`).
    pub interactions: BTreeMap<String, String>,
    /// The plates.
    pub plates: Vec<Plate>,
    /// The screwed joints.
    pub joints: Vec<ScrewJoint>,
    /// Where the parts of each interaction type wait (cell frame, m).
    pub stations: BTreeMap<String, [f64; 3]>,
    /// Per interaction type: motion durations, handover offset, the human's reach.
    pub types: BTreeMap<String, TypeParams>,
    /// The label of screws.
    pub screw_label: String,
    after_mask: Vec<u32>,
    joint_mask: Vec<u32>,
}

/// Assembly state: plates in place (bit per plate) and screws used per joint.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct AssemblyState {
    /// Bit `i`: plate `i` is in place.
    pub plates: u32,
    /// Screws already handed over per joint.
    pub screws: Vec<u32>,
}

/// One possible next handover.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    /// Plate index.
    Plate(usize),
    /// A screw of joint index.
    Screw(usize),
}

impl Toolbox {
    /// Parses the TOML; `source` names it in errors.
    pub fn parse(text: &str, source: &str) -> Result<Self, String> {
        let f: File = toml::from_str(text).map_err(|e| format!("{source}: {e}"))?;
        if f.format != "aip-toolbox" {
            return Err(format!("{source}: format: is {:?}, expected \"aip-toolbox\"", f.format));
        }
        if !(1..=2).contains(&f.version) {
            return Err(format!("{source}: version: {} is not supported; this reader knows versions 1 and 2", f.version));
        }
        if f.plates.is_empty() || f.plates.len() > 32 {
            return Err(format!("{source}: plates: need 1 to 32 plates, found {}", f.plates.len()));
        }
        let idx = |id: &str, key: String| {
            f.plates.iter().position(|p| p.id == id).ok_or_else(|| format!("{source}: {key}: no plate with id {id:?}"))
        };
        let mut after_mask = Vec::new();
        for (i, p) in f.plates.iter().enumerate() {
            if f.plates[..i].iter().any(|q| q.id == p.id) {
                return Err(format!("{source}: plates[{i}].id: {:?} appears twice", p.id));
            }
            if !f.interactions.contains_key(&p.label) {
                return Err(format!("{source}: plates[{i}].label: {:?} has no entry in [interactions]", p.label));
            }
            let mut m = 0u32;
            for a in &p.after {
                m |= 1 << idx(a, format!("plates[{i}].after"))?;
            }
            after_mask.push(m);
        }
        let mut joint_mask = Vec::new();
        for (i, j) in f.joints.iter().enumerate() {
            let a = idx(&j.plates[0], format!("joints[{i}].plates"))?;
            let b = idx(&j.plates[1], format!("joints[{i}].plates"))?;
            if a == b {
                return Err(format!("{source}: joints[{i}].plates: a joint needs two different plates"));
            }
            joint_mask.push((1 << a) | (1 << b));
        }
        let plate_labels: HashSet<&str> = f.plates.iter().map(|p| p.label.as_str()).collect();
        let screw_labels: Vec<&String> = f.interactions.keys().filter(|l| !plate_labels.contains(l.as_str())).collect();
        let screw_label = match (screw_labels.as_slice(), f.joints.is_empty()) {
            ([one], _) => (*one).clone(),
            ([], true) => String::new(),
            _ => {
                return Err(format!(
                    "{source}: interactions: exactly one label must be the screws' (a label no plate has); found {screw_labels:?}"
                ));
            }
        };
        for (ty, _) in f.interactions.values().map(|v| (v, ())) {
            if !f.stations.contains_key(ty) {
                return Err(format!("{source}: stations: no station for interaction type {ty:?}"));
            }
        }
        let types = match (f.version, f.types) {
            (1, Some(_)) => return Err(format!("{source}: types: per-type parameters need version = 2")),
            (1, None) => {
                // a version 1 file names no motion parameters: its types take the shipped toolbox's
                let shipped = Self::parse(DEFAULT_TOOLBOX, "robots/toolbox.toml")?.types;
                let mut t = BTreeMap::new();
                for ty in f.interactions.values() {
                    let p = shipped.get(ty).ok_or_else(|| {
                        format!("{source}: interaction type {ty:?} has no motion parameters: a version 1 file can only use the shipped types ({}); give [types.{ty}] in a version 2 file", shipped.keys().cloned().collect::<Vec<_>>().join(", "))
                    })?;
                    t.insert(ty.clone(), p.clone());
                }
                t
            }
            (_, None) => return Err(format!("{source}: types: missing; a version 2 file gives [types.<type>] for every interaction type")),
            (_, Some(t)) => t,
        };
        for ty in f.interactions.values() {
            if !types.contains_key(ty) {
                return Err(format!("{source}: types: no [types.{ty}] for interaction type {ty:?}"));
            }
        }
        for (ty, p) in &types {
            if !f.interactions.values().any(|v| v == ty) {
                return Err(format!("{source}: types.{ty}: no label has interaction type {ty:?}"));
            }
            p.check(&format!("{source}: types.{ty}"))?;
        }
        Ok(Toolbox {
            interactions: f.interactions,
            plates: f.plates,
            joints: f.joints,
            stations: f.stations,
            types,
            screw_label,
            after_mask,
            joint_mask,
        })
    }

    /// The shipped toolbox.
    pub fn default_toolbox() -> Self {
        Self::parse(DEFAULT_TOOLBOX, "robots/toolbox.toml").expect("the shipped toolbox is valid")
    }

    /// Reads a toolbox file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Number of handovers of a full assembly.
    pub fn steps(&self) -> usize {
        self.plates.len() + self.joints.iter().map(|j| j.screws as usize).sum::<usize>()
    }

    /// The distinct labels, plates' first (in plate order), then the screw label.
    pub fn labels(&self) -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        for p in &self.plates {
            if !v.contains(&p.label) {
                v.push(p.label.clone());
            }
        }
        if !self.screw_label.is_empty() {
            v.push(self.screw_label.clone());
        }
        v
    }

    /// The interaction types, in name order.
    pub fn types(&self) -> Vec<String> {
        self.types.keys().cloned().collect()
    }

    /// The parameters of an interaction type.
    pub fn type_params(&self, interaction: &str) -> Result<&TypeParams, String> {
        self.types
            .get(interaction)
            .ok_or_else(|| format!("the toolbox has no interaction type {interaction:?} (it has {})", self.types().join(", ")))
    }

    /// The interaction type of a label.
    pub fn interaction_of(&self, label: &str) -> Option<&str> {
        self.interactions.get(label).map(String::as_str)
    }

    /// The start of an assembly.
    pub fn start(&self) -> AssemblyState {
        AssemblyState { plates: 0, screws: vec![0; self.joints.len()] }
    }

    /// Every handover possible in `s`.
    pub fn feasible(&self, s: &AssemblyState) -> Vec<Action> {
        let mut v = Vec::new();
        for i in 0..self.plates.len() {
            if s.plates & (1 << i) == 0 && s.plates & self.after_mask[i] == self.after_mask[i] {
                v.push(Action::Plate(i));
            }
        }
        for (j, joint) in self.joints.iter().enumerate() {
            if s.plates & self.joint_mask[j] != 0 && s.screws[j] < joint.screws {
                v.push(Action::Screw(j));
            }
        }
        v
    }

    /// `s` after `a`.
    pub fn apply(&self, s: &AssemblyState, a: Action) -> AssemblyState {
        let mut n = s.clone();
        match a {
            Action::Plate(i) => n.plates |= 1 << i,
            Action::Screw(j) => n.screws[j] += 1,
        }
        n
    }

    /// The label of an action.
    pub fn label_of(&self, a: Action) -> &str {
        match a {
            Action::Plate(i) => &self.plates[i].label,
            Action::Screw(_) => &self.screw_label,
        }
    }

    /// Checks that `labels` can be the start of an assembly (some assignment of parts to labels
    /// obeys every rule). The error names the first step that cannot be.
    pub fn check_prefix<S: AsRef<str>>(&self, labels: &[S]) -> Result<(), String> {
        self.consistent_states(labels).map(|_| ())
    }

    /// Every assembly state that `labels` can have led to (each assignment of parts to labels
    /// that obeys the rules), or why `labels` cannot be the start of an assembly.
    pub fn consistent_states<S: AsRef<str>>(&self, labels: &[S]) -> Result<HashSet<AssemblyState>, String> {
        if labels.len() > self.steps() {
            return Err(format!("{} steps, the toolbox has {}", labels.len(), self.steps()));
        }
        let mut states: HashSet<AssemblyState> = HashSet::from([self.start()]);
        for (k, l) in labels.iter().enumerate() {
            let l = l.as_ref();
            if !self.interactions.contains_key(l) {
                return Err(format!("step {}: {l:?} is not a label of the toolbox ({})", k + 1, self.labels().join(" ")));
            }
            let next: HashSet<AssemblyState> = states
                .iter()
                .flat_map(|s| self.feasible(s).into_iter().filter(|a| self.label_of(*a) == l).map(|a| self.apply(s, a)).collect::<Vec<_>>())
                .collect();
            if next.is_empty() {
                return Err(format!(
                    "step {}: no {l} can be handed over after {}",
                    k + 1,
                    labels[..k].iter().map(|x| x.as_ref()).collect::<Vec<_>>().join(" ")
                ));
            }
            states = next;
        }
        Ok(states)
    }

    /// The labels that can be handed over next after `labels`: those of a feasible handover in
    /// some state `labels` can have led to (the task model as hard knowledge: a divider before
    /// its bottom plate, a screw with no plate of its joint in place, a part already used up
    /// never appear), in the order of [`Toolbox::labels`].
    pub fn next_labels<S: AsRef<str>>(&self, labels: &[S]) -> Result<Vec<String>, String> {
        let states = self.consistent_states(labels)?;
        let possible: HashSet<&str> = states.iter().flat_map(|s| self.feasible(s)).map(|a| self.label_of(a)).collect();
        Ok(self.labels().into_iter().filter(|l| possible.contains(l.as_str())).collect())
    }

    /// How many parts carry each label in a whole assembly (plates per label, screws in all).
    pub fn label_counts(&self) -> BTreeMap<String, u32> {
        let mut m = BTreeMap::new();
        for p in &self.plates {
            *m.entry(p.label.clone()).or_insert(0) += 1;
        }
        let screws: u32 = self.joints.iter().map(|j| j.screws).sum();
        if screws > 0 {
            m.insert(self.screw_label.clone(), screws);
        }
        m
    }

    /// Checks a whole assembly: a valid prefix with every part.
    pub fn check_sequence<S: AsRef<str>>(&self, labels: &[S]) -> Result<(), String> {
        self.check_prefix(labels)?;
        if labels.len() != self.steps() {
            return Err(format!("{} steps, a whole assembly has {}", labels.len(), self.steps()));
        }
        Ok(())
    }
}

/// How a user likes to assemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Two plates, then the screws that join them (the paper's users 1 and 2).
    Pairwise,
    /// One plate, then its screws in the holes, then the next plate (the paper's user 3).
    ScrewsEarly,
    /// Every plate first, then every screw.
    PlatesFirst,
}

impl Style {
    /// Name used in files.
    pub fn name(self) -> &'static str {
        match self {
            Style::Pairwise => "pairwise",
            Style::ScrewsEarly => "screws-early",
            Style::PlatesFirst => "plates-first",
        }
    }
}

/// One generated user.
#[derive(Debug, Clone, PartialEq)]
pub struct User {
    /// Assembly style.
    pub style: Style,
    /// Index of an earlier user whose sequence this one repeats, if any.
    pub copies: Option<usize>,
    /// The preferred sequence (labels).
    pub labels: Vec<String>,
    /// The same sequence as parts (`FP1`, `SC` joint indices as `SC@FP1-SP1`).
    pub parts: Vec<String>,
}

/// Parameters of the user model (defaults documented in `docs/formats.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct UserModel {
    /// Probability of each style (pairwise, screws-early, plates-first).
    pub style_weights: [f64; 3],
    /// Probability that a user repeats an earlier user's sequence exactly.
    pub repeat: f64,
    /// Personal plate order: up to this many random adjacent swaps of the canonical order.
    pub max_swaps: usize,
    /// Probability per step of a whim: any feasible handover instead of the style's choice.
    pub whim: f64,
}

impl Default for UserModel {
    fn default() -> Self {
        UserModel { style_weights: [0.55, 0.3, 0.15], repeat: 0.25, max_swaps: 2, whim: 0.04 }
    }
}

fn part_name(tb: &Toolbox, a: Action) -> String {
    match a {
        Action::Plate(i) => tb.plates[i].id.clone(),
        Action::Screw(j) => format!("{}@{}-{}", tb.screw_label, tb.joints[j].plates[0], tb.joints[j].plates[1]),
    }
}

/// One user's sequence under `style` with a personal plate `order` (indices, most wanted first).
fn assemble(tb: &Toolbox, style: Style, order: &[usize], whim: f64, rng: &mut ChaCha8Rng) -> Vec<Action> {
    let mut s = tb.start();
    let mut seq = Vec::with_capacity(tb.steps());
    let mut last_plate: Option<usize> = None;
    while seq.len() < tb.steps() {
        let f = tb.feasible(&s);
        assert!(!f.is_empty(), "the toolbox's rules leave no handover possible after {} steps", seq.len());
        let plate = order.iter().copied().find(|i| f.contains(&Action::Plate(*i))).map(Action::Plate);
        let both = |j: usize| s.plates & tb.joint_mask[j] == tb.joint_mask[j];
        // screws: the joint touching the latest plate first, then joint order
        let mut screws: Vec<usize> = f.iter().filter_map(|a| if let Action::Screw(j) = a { Some(*j) } else { None }).collect();
        screws.sort_by_key(|&j| (last_plate.is_none_or(|p| tb.joint_mask[j] & (1 << p) == 0), j));
        let screw_both = screws.iter().copied().find(|&j| both(j)).map(Action::Screw);
        let screw_any = screws.first().copied().map(Action::Screw);
        // the joint between the latest plate and the next plate the user wants: its screws go
        // into the holes before that plate comes
        let next_plate = order.iter().copied().find(|i| s.plates & (1 << i) == 0);
        let screw_ahead = match (last_plate, next_plate) {
            (Some(a), Some(b)) => screws.iter().copied().find(|&j| tb.joint_mask[j] == (1 << a) | (1 << b)).map(Action::Screw),
            _ => None,
        };
        let choice = if rng.random_bool(whim) {
            f[rng.random_range(0..f.len())]
        } else {
            match style {
                Style::Pairwise => screw_both.or(plate).or(screw_any),
                Style::ScrewsEarly => screw_ahead.or(screw_both).or(plate).or(screw_any),
                Style::PlatesFirst => plate.or(screw_any),
            }
            .expect("a feasible handover exists")
        };
        if let Action::Plate(i) = choice {
            last_plate = Some(i);
        }
        s = tb.apply(&s, choice);
        seq.push(choice);
    }
    seq
}

/// Generates `n` users' preferred sequences, deterministically from `seed`.
pub fn generate_users(tb: &Toolbox, n: usize, seed: u64, model: &UserModel) -> Vec<User> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut users: Vec<User> = Vec::with_capacity(n);
    let total: f64 = model.style_weights.iter().sum();
    for _ in 0..n {
        if !users.is_empty() && rng.random_bool(model.repeat) {
            let j = rng.random_range(0..users.len());
            let mut u = users[j].clone();
            u.copies = Some(u.copies.unwrap_or(j));
            users.push(u);
            continue;
        }
        let r = rng.random_range(0.0..total);
        let style = if r < model.style_weights[0] {
            Style::Pairwise
        } else if r < model.style_weights[0] + model.style_weights[1] {
            Style::ScrewsEarly
        } else {
            Style::PlatesFirst
        };
        let mut order: Vec<usize> = (0..tb.plates.len()).collect();
        for _ in 0..rng.random_range(0..=model.max_swaps) {
            let i = rng.random_range(0..order.len().saturating_sub(1).max(1));
            if i + 1 < order.len() {
                order.swap(i, i + 1);
            }
        }
        let seq = assemble(tb, style, &order, model.whim, &mut rng);
        users.push(User {
            style,
            copies: None,
            labels: seq.iter().map(|a| tb.label_of(*a).to_string()).collect(),
            parts: seq.iter().map(|a| part_name(tb, *a)).collect(),
        });
    }
    users
}

/// The same user another day: `labels` with the generator's whims: at each step, with
/// probability `whim`, the step is swapped with a later one of another label, where the result
/// is still an assembly the toolbox allows. Deterministic from `seed`.
pub fn with_whims(tb: &Toolbox, labels: &[String], whim: f64, seed: u64) -> Vec<String> {
    let rng = &mut ChaCha8Rng::seed_from_u64(seed);
    let mut v = labels.to_vec();
    for k in 0..v.len() {
        if !rng.random_bool(whim.clamp(0.0, 1.0)) {
            continue;
        }
        let mut later: Vec<usize> = ((k + 1)..v.len()).filter(|&j| v[j] != v[k]).collect();
        while !later.is_empty() {
            let j = later.swap_remove(rng.random_range(0..later.len()));
            v.swap(k, j);
            if tb.check_sequence(&v).is_ok() {
                break;
            }
            v.swap(k, j);
        }
    }
    v
}

/// The users as a lookup-table file (one row per user, a comment saying who they are).
pub fn users_to_table(users: &[User], header: &str) -> String {
    let mut s = String::new();
    for l in header.lines() {
        s.push_str("# ");
        s.push_str(l);
        s.push('\n');
    }
    for (i, u) in users.iter().enumerate() {
        s.push_str(&u.labels.join(" "));
        match u.copies {
            Some(j) => s.push_str(&format!("  # user {i}: {}, repeats user {j}\n", u.style.name())),
            None => s.push_str(&format!("  # user {i}: {}\n", u.style.name())),
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(s: &str) -> Vec<&str> {
        s.split_whitespace().collect()
    }

    #[test]
    fn the_default_toolbox_has_7_plates_10_screws_17_steps() {
        let tb = Toolbox::default_toolbox();
        assert_eq!(tb.plates.len(), 7);
        assert_eq!(tb.joints.iter().map(|j| j.screws).sum::<u32>(), 10);
        assert_eq!(tb.steps(), 17);
        assert_eq!(tb.labels(), vec!["FP", "SP", "BP", "MP", "SC"]);
        // the pairwise style with the canonical order and no whims is the paper's first user
        let order: Vec<usize> = (0..7).collect();
        let seq = assemble(&tb, Style::Pairwise, &order, 0.0, &mut ChaCha8Rng::seed_from_u64(0));
        let labels: Vec<&str> = seq.iter().map(|a| tb.label_of(*a)).collect();
        assert_eq!(labels.join(" "), "FP SP SC SC FP SC SC BP MP SC SC BP SP SC SC SC SC");
        let seq = assemble(&tb, Style::ScrewsEarly, &order, 0.0, &mut ChaCha8Rng::seed_from_u64(0));
        let labels: Vec<&str> = seq.iter().map(|a| tb.label_of(*a)).collect();
        assert!(labels.join(" ").starts_with("FP SC SC SP SC SC FP BP"), "{}", labels.join(" "));
        assert_eq!(tb.interaction_of("SC"), Some("screw"));
        assert_eq!(tb.interaction_of("MP"), Some("plate"));
    }

    #[test]
    fn the_papers_three_rows_are_valid_prefixes() {
        let tb = Toolbox::default_toolbox();
        for row in ["FP SP SC SC FP SC SC BP MP SC SC BP SP", "FP SC SC SP SC SC FP BP MP SC SC BP SP"] {
            tb.check_prefix(&split(row)).unwrap();
            // and completing with the remaining four screws gives a whole assembly
            tb.check_sequence(&split(&format!("{row} SC SC SC SC"))).unwrap();
        }
    }

    #[test]
    fn rule_breaking_sequences_are_rejected_with_the_step() {
        let tb = Toolbox::default_toolbox();
        assert_eq!(tb.check_prefix(&split("SC")).unwrap_err(), "step 1: no SC can be handed over after ");
        assert!(tb.check_prefix(&split("MP")).unwrap_err().starts_with("step 1: no MP"));
        assert!(tb.check_prefix(&split("FP FP FP")).unwrap_err().starts_with("step 3"));
        assert!(tb.check_prefix(&split("FP XX")).unwrap_err().contains("not a label"));
        assert!(tb.check_sequence(&split("FP SP")).unwrap_err().contains("a whole assembly has 17"));
    }

    #[test]
    fn generated_users_are_valid_seeded_and_sometimes_repeat_each_other() {
        let tb = Toolbox::default_toolbox();
        let a = generate_users(&tb, 26, 42, &UserModel::default());
        let b = generate_users(&tb, 26, 42, &UserModel::default());
        assert_eq!(a, b);
        assert_ne!(a, generate_users(&tb, 26, 43, &UserModel::default()));
        for u in &a {
            tb.check_sequence(&u.labels).unwrap();
        }
        assert!(a.iter().any(|u| u.copies.is_some()));
        let distinct: HashSet<&Vec<String>> = a.iter().map(|u| &u.labels).collect();
        assert!(distinct.len() >= 10, "only {} distinct sequences", distinct.len());
        for st in [Style::Pairwise, Style::ScrewsEarly] {
            assert!(a.iter().any(|u| u.style == st));
        }
    }

    #[test]
    fn bad_toolbox_files_name_the_key() {
        let e = Toolbox::parse(&DEFAULT_TOOLBOX.replace("version = 2", "version = 3"), "tb.toml").unwrap_err();
        assert_eq!(e, "tb.toml: version: 3 is not supported; this reader knows versions 1 and 2");
        let e = Toolbox::parse(&DEFAULT_TOOLBOX.replace("after = [\"BP1\"]", "after = [\"BP9\"]"), "tb.toml").unwrap_err();
        assert_eq!(e, "tb.toml: plates[4].after: no plate with id \"BP9\"");
        let v1: String = DEFAULT_TOOLBOX.split("\n[types.plate]").next().unwrap().replace("version = 2", "version = 1");
        let old = Toolbox::parse(&v1, "old.toml").unwrap();
        assert_eq!(old.types, Toolbox::default_toolbox().types, "a version 1 file takes the shipped types' parameters");
        let e = Toolbox::parse(&v1.replace("SC = \"screw\"", "SC = \"bolt\"").replace("screw = [", "bolt = ["), "old.toml").unwrap_err();
        assert!(e.starts_with("old.toml: interaction type \"bolt\" has no motion parameters"), "{e}");
        let e = Toolbox::parse(&DEFAULT_TOOLBOX.replace("pregrasp_s = 11.0", "pregrasp_s = -1"), "tb.toml").unwrap_err();
        assert_eq!(e, "tb.toml: types.screw.pregrasp_s: -1 is not a positive number of seconds");
        let e = Toolbox::parse(
            &DEFAULT_TOOLBOX.replace("[types.screw]", "[types.bolt]").replace("[types.screw.reach]", "[types.bolt.reach]"),
            "tb.toml",
        )
        .unwrap_err();
        assert_eq!(e, "tb.toml: types: no [types.screw] for interaction type \"screw\"");
        let e = Toolbox::parse("format = \"aip-toolbox\"\nversion = 1\n", "tb.toml").unwrap_err();
        assert!(e.starts_with("tb.toml: "), "{e}");
    }

    #[test]
    fn whims_keep_an_assembly_and_change_it_sometimes() {
        let tb = Toolbox::default_toolbox();
        let users = generate_users(&tb, 26, 1, &UserModel::default());
        let mut changed = 0;
        for (i, u) in users.iter().enumerate() {
            let w = with_whims(&tb, &u.labels, 0.04, 3 + i as u64);
            tb.check_sequence(&w).unwrap();
            let mut a = w.clone();
            let mut b = u.labels.clone();
            a.sort();
            b.sort();
            assert_eq!(a, b, "the same parts");
            changed += (w != u.labels) as usize;
        }
        assert!(changed > 3 && changed < 26, "{changed} of 26 changed");
        assert_eq!(with_whims(&tb, &users[0].labels, 0.0, 1), users[0].labels);
    }
}
