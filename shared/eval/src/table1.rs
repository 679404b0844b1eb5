//! The paper's Table 1 from per-handover records: per part type the pre-grasp and grasp +
//! handover durations, the reactive and the anticipative waiting time and the reduction, plus
//! what the paper leaves out (the wait after a wrong pre-grasp, wrong parts, net saving). The
//! one place where Table 1 is computed and where the paper's figures are written down.

use std::collections::{BTreeMap, BTreeSet};

use aip_cell::CellLayout;
use aip_primitives::executive::Mode;
use serde::Serialize;

use crate::record::{RunOut, StepRecord};

/// The paper's Table 1: reduction of the waiting time per part type when the pre-trigger was
/// right (plate 37 %, screw 35 %).
pub const PAPER_REDUCTION: [(&str, f64); 2] = [("plate", 0.37), ("screw", 0.35)];

/// The paper's reduction for a part type, if it reports one.
pub fn paper_reduction(ty: &str) -> Option<f64> {
    PAPER_REDUCTION.iter().find(|(p, _)| *p == ty).map(|(_, r)| *r)
}

/// Per part type, as the paper's Table 1 (plus what it leaves out).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TypeSummary {
    pub count: usize,
    pub correct: usize,
    /// Mean pre-grasp motion from rest (the hedge's short moves left out).
    pub pregrasp_s: Option<f64>,
    pub handover_s: Option<f64>,
    pub wait_s: Option<f64>,
    pub reactive_wait_s: Option<f64>,
    pub reduction: Option<f64>,
    pub mismatch_wait_s: Option<f64>,
}

/// The simulated human of a run (`--seed`, `--work-time`, `--patience`), so that a summary
/// says what it was measured with.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HumanPace {
    /// Seed of the human's randomness.
    pub seed: u64,
    /// The work between a part in hand and the next reach, drawn uniformly from `[min, max]`
    /// cell s (`min == max`: always that).
    pub work_time_s: [f64; 2],
    /// How long the human waits with the hand out before asking again; `None` (JSON `null`):
    /// never (`--patience inf`; JSON has no infinity).
    pub patience_s: Option<f64>,
}

impl HumanPace {
    /// The human of the world `cfg` (an infinite patience is `None`).
    pub fn of(cfg: &aip_arm_sim::world::WorldConfig) -> Self {
        let (lo, hi) = cfg.work_time;
        HumanPace { seed: cfg.seed, work_time_s: [lo, hi], patience_s: cfg.patience.is_finite().then_some(cfg.patience) }
    }
}

/// The `--summary` JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub mode: String,
    pub steps: usize,
    pub delivered: usize,
    pub mismatches: usize,
    pub saved_s: Option<f64>,
    pub net_reduction: Option<f64>,
    pub per_type: BTreeMap<String, TypeSummary>,
    /// Handovers where the human got another part than the one wanted.
    pub wrong_parts: usize,
    /// Offers the human did not take, over every step (`primitives/event`).
    pub refused_offers: u32,
    /// Grasps aborted at a station (no such part there), taken as refusals of the type.
    pub grasps_aborted: u32,
    /// Offers at the observed hand: the fallback once every primitive's handover was refused.
    pub placed_offers: u32,
    /// Reaches given up (every offer refused; the next reach recognised afresh).
    pub given_up: u32,
    pub sequence: Vec<String>,
    pub time_scale: f64,
    pub fidelity: String,
    pub cell_s: f64,
    pub wall_s: f64,
    pub baseline_wall_s: Option<f64>,
    pub recording: Option<String>,
    /// The simulated human the run was made with (`None` until the command that ran it says).
    pub human: Option<HumanPace>,
    pub handovers: Vec<StepRecord>,
    pub baseline_handovers: Vec<StepRecord>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn ty_of(layout: &CellLayout, r: &StepRecord) -> Option<String> {
    r.interaction.clone().or_else(|| r.wanted.as_deref().and_then(|l| layout.toolbox.interaction_of(l)).map(String::from))
}

/// The summary of a run against its baseline (`None`: no comparison).
pub fn summarize(main: &RunOut, baseline: Option<&RunOut>, labels: &[String], layout: &CellLayout) -> Summary {
    let anticipative = main.mode == Some(Mode::Anticipative);
    let mut per_type = BTreeMap::new();
    let types: Vec<String> = layout.toolbox.interactions.values().cloned().collect::<BTreeSet<_>>().into_iter().collect();
    for t in &types {
        let of = |r: &RunOut| r.steps.values().filter(|s| ty_of(layout, s).as_deref() == Some(t.as_str())).cloned().collect::<Vec<_>>();
        let steps = of(main);
        let waits = |f: &dyn Fn(&StepRecord) -> bool| steps.iter().filter(|s| f(s)).filter_map(|s| s.wait_s).collect::<Vec<f64>>();
        let right = waits(&|s| s.pretriggered && s.correct);
        let wrong = waits(&|s| s.pretriggered && !s.correct);
        let all = waits(&|_| true);
        let wait_s = if anticipative { mean(&right) } else { mean(&all) };
        let reactive_wait_s = match baseline {
            Some(b) => mean(&of(b).iter().filter_map(|s| s.wait_s).collect::<Vec<_>>()),
            None if !anticipative => mean(&all),
            None => None,
        };
        let reduction = match (anticipative, wait_s, reactive_wait_s) {
            (true, Some(w), Some(r)) if r > 0.0 => Some(1.0 - w / r),
            _ => None,
        };
        let durations = |v: &[(String, f64)]| mean(&v.iter().filter(|(k, _)| k == t).map(|(_, d)| *d).collect::<Vec<_>>());
        per_type.insert(
            t.clone(),
            TypeSummary {
                count: steps.len(),
                correct: steps.iter().filter(|s| s.pretriggered && s.correct).count(),
                pregrasp_s: durations(&main.pregrasp),
                handover_s: durations(&main.handover),
                wait_s,
                reactive_wait_s,
                reduction,
                mismatch_wait_s: mean(&wrong),
            },
        );
    }
    let total = |r: &RunOut| r.steps.values().filter_map(|s| s.wait_s).sum::<f64>();
    let (saved_s, net_reduction) = match (anticipative, baseline) {
        (true, Some(b)) if total(b) > 0.0 => (Some(total(b) - total(main)), Some(1.0 - total(main) / total(b))),
        _ => (None, None),
    };
    Summary {
        mode: if anticipative { "anticipative" } else { "reactive" }.into(),
        steps: labels.len(),
        delivered: main.steps.values().filter(|s| s.delivered.is_some()).count(),
        mismatches: main.steps.values().filter(|s| s.pretriggered && !s.correct).count(),
        saved_s,
        net_reduction,
        per_type,
        wrong_parts: main.steps.values().filter(|s| s.delivered.is_some() && s.delivered != s.wanted).count(),
        refused_offers: main.steps.values().map(|s| s.refused).sum(),
        grasps_aborted: main.steps.values().map(|s| s.grasps_aborted).sum(),
        placed_offers: main.steps.values().map(|s| s.placed).sum(),
        given_up: main.steps.values().map(|s| s.given_up).sum(),
        sequence: labels.to_vec(),
        time_scale: 0.0,
        fidelity: String::new(),
        cell_s: main.cell_s,
        wall_s: main.wall_s,
        baseline_wall_s: baseline.map(|b| b.wall_s),
        recording: None,
        human: None,
        handovers: main.steps.values().cloned().collect(),
        baseline_handovers: baseline.map(|b| b.steps.values().cloned().collect()).unwrap_or_default(),
    }
}

/// Prints the summary as the paper's Table 1.
pub fn print_table(s: &Summary) {
    let f = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    let pct = |v: Option<f64>| v.map(|x| format!("{:.1} %", 100.0 * x)).unwrap_or_else(|| "-".into());
    println!();
    println!(
        "{:<6} {:>5} {:>7} {:>13} {:>15} {:>17} {:>21} {:>10} {:>7} {:>17}",
        "part",
        "n",
        "right",
        "pre-grasp (s)",
        "grasp+hand (s)",
        "wait reactive (s)",
        "wait anticipative (s)",
        "reduction",
        "paper",
        "wait if wrong (s)"
    );
    for (t, v) in &s.per_type {
        let paper = paper_reduction(t).map(|r| format!("{:.0} %", 100.0 * r)).unwrap_or_else(|| "-".into());
        let antic = if s.mode == "anticipative" { f(v.wait_s) } else { "-".into() };
        println!(
            "{:<6} {:>5} {:>7} {:>13} {:>15} {:>17} {:>21} {:>10} {:>7} {:>17}",
            t,
            v.count,
            v.correct,
            f(v.pregrasp_s),
            f(v.handover_s),
            f(v.reactive_wait_s),
            antic,
            pct(v.reduction),
            paper,
            f(v.mismatch_wait_s)
        );
    }
    println!(
        "{} handovers, {} delivered, {} wrong parts, {} mismatches; saved {} s per toolbox ({} of all waiting)",
        s.steps,
        s.delivered,
        s.wrong_parts,
        s.mismatches,
        f(s.saved_s),
        pct(s.net_reduction)
    );
    println!("(the anticipative wait and the reduction count the handovers whose pre-trigger was right, as the paper's Table 1 does)");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(step: u32, ty: &str, wait: f64, pretriggered: bool, correct: bool) -> StepRecord {
        StepRecord {
            step,
            interaction: Some(ty.into()),
            wanted: Some("x".into()),
            delivered: Some("x".into()),
            wait_s: Some(wait),
            pretriggered,
            correct,
            ..StepRecord::default()
        }
    }

    fn run(mode: Mode, steps: Vec<StepRecord>) -> RunOut {
        RunOut { mode: Some(mode), steps: steps.into_iter().map(|s| (s.step, s)).collect(), finished: true, ..RunOut::default() }
    }

    #[test]
    fn the_reduction_counts_the_right_pre_triggers_against_the_reactive_run() {
        let layout = CellLayout::default_cell();
        let base = run(
            Mode::Reactive,
            vec![rec(0, "plate", 27.0, false, false), rec(1, "plate", 27.0, false, false), rec(2, "screw", 31.0, false, false)],
        );
        let main = run(
            Mode::Anticipative,
            vec![rec(0, "plate", 17.0, true, true), rec(1, "plate", 33.0, true, false), rec(2, "screw", 20.0, true, true)],
        );
        let s = summarize(&main, Some(&base), &["FP".into(), "SP".into(), "SC".into()], &layout);
        let plate = &s.per_type["plate"];
        assert_eq!((plate.count, plate.correct), (2, 1));
        assert_eq!((plate.wait_s, plate.reactive_wait_s, plate.mismatch_wait_s), (Some(17.0), Some(27.0), Some(33.0)));
        assert!((plate.reduction.unwrap() - (1.0 - 17.0 / 27.0)).abs() < 1e-12);
        assert!((s.per_type["screw"].reduction.unwrap() - (1.0 - 20.0 / 31.0)).abs() < 1e-12);
        assert_eq!((s.mismatches, s.delivered, s.steps), (1, 3, 3));
        // every handover counts in the net figures
        assert!((s.saved_s.unwrap() - (85.0 - 70.0)).abs() < 1e-12);
        assert!((s.net_reduction.unwrap() - (1.0 - 70.0 / 85.0)).abs() < 1e-12);
        // without a baseline nothing is compared
        let alone = summarize(&main, None, &[], &layout);
        assert_eq!((alone.saved_s, alone.per_type["plate"].reduction), (None, None));
        assert_eq!(paper_reduction("plate"), Some(0.37));
        assert_eq!(paper_reduction("handle"), None);
    }
}
