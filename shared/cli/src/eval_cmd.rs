//! `aip eval`: reproduces the paper's Table 1 and measures each part of the method on data that
//! anyone can regenerate: eq. (1) by step (leave-one-user-out), eq. (4)-(6) and (7) versus the
//! observed fraction (cross-validated), and the speed. Writes `results.json` and figures (PNG +
//! SVG) into a folder, and optionally the Markdown report (docs/results.md). Uses the same cell
//! (`aip-arm-sim`), executive (`aip-primitives`) and maths (`aip-core`) as `aip cell`, in one
//! process without zenoh (`harness`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use aip_arm_sim::world::{Event, Fidelity, World, WorldConfig};
use aip_cell::CellLayout;
use aip_core::eval::{HeldOut, StepAccuracy, cross_validate, median, next_action_loo};
use aip_core::ipromp::{HumanObservation, TrainOptions, recognize};
use aip_core::lookup::{Init, LookupTable};
use aip_core::model::Model;
use aip_eval::{RunOptions, RunOut, Seen, Summary, TypeSummary, summarize};
use aip_msgs::Purpose;
use aip_primitives::executive::{ExecConfig, Executive, Mode};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use nalgebra::Vector3;
use serde::Serialize;

use crate::plots;

/// `aip eval` options.
#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// Output folder: results.json and the figures (PNG and SVG).
    #[arg(short = 'o', long, default_value = "eval")]
    pub out: PathBuf,
    /// Also write the Markdown report here (e.g. docs/results.md), its figure links relative to it.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Lookup table (default: the shipped data/sequences.txt, embedded).
    #[arg(long)]
    pub table: Option<PathBuf>,
    /// Demonstrations folder DIR/<interaction>/*.csv (default: the shipped data/demos, embedded).
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Run the simulated assemblies for the first N users only (default: every user). The table
    /// held out against is always the whole table minus that user.
    #[arg(long)]
    pub users: Option<usize>,
    /// Folds of the recognition and coordination cross-validation.
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Observed fractions of the human's movement (comma-separated).
    #[arg(long, default_value = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0")]
    pub fractions: String,
    /// The user whose assembly the timeline figure shows.
    #[arg(long, default_value_t = 19)]
    pub timeline_user: usize,
    /// Arm fidelity of the simulated assemblies: kinematic (fast) or physics.
    #[arg(long, default_value = "kinematic")]
    pub fidelity: Fidelity,
    /// Seed of the simulated human.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Repetitions of the speed measurement.
    #[arg(long, default_value_t = 300)]
    pub speed_reps: usize,
}

/// The paper's Table 1 (reduction per type) and its total, for the side-by-side.
const PAPER_REDUCTION: [(&str, f64); 2] = [("plate", 0.37), ("screw", 0.35)];
const PAPER_SAVED_S: f64 = 180.0;
const PAPER_SPEED_S: f64 = 0.5;
/// A decision is confident when the true interaction's posterior exceeds this.
const CONFIDENT: f64 = 0.9;

/// Table 1 over many users, one predictor.
#[derive(Debug, Clone, Serialize)]
pub struct Table1 {
    /// Users assembled.
    pub users: usize,
    /// Per part type, pooled over the users (as `aip cell --summary`'s `per_type`).
    pub per_type: BTreeMap<String, TypeSummary>,
    /// Waiting saved per toolbox (mean over users), seconds.
    pub saved_per_toolbox_s: Option<f64>,
    /// 1 - anticipative / reactive total waiting.
    pub net_reduction: Option<f64>,
    /// Pre-triggers of the wrong type per assembly (mean).
    pub mismatches_per_assembly: f64,
    /// Handovers where the human got another part of the wanted type.
    pub wrong_parts: usize,
    /// Assemblies that did not finish (should be 0).
    pub unfinished: usize,
}

/// Next-action accuracy of eq. (1) at one step.
#[derive(Debug, Clone, Serialize)]
pub struct StepScore {
    pub k: usize,
    pub accuracy: f64,
    pub type_accuracy: f64,
    pub predicted: usize,
    pub total: usize,
}

/// Eq. (1) for one initialisation.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceScores {
    pub init: String,
    pub by_step: Vec<StepScore>,
    /// Mean over steps.
    pub accuracy: f64,
    /// Predicted steps whose type was wrong, per user's assembly (mean, and per user).
    pub mismatches_per_assembly: f64,
    pub mismatches: Vec<usize>,
}

/// Recognition and coordination at one observed fraction.
#[derive(Debug, Clone, Serialize)]
pub struct FractionScore {
    pub fraction: f64,
    /// Held-out demonstrations recognised correctly (eq. 6), all interactions.
    pub accuracy: f64,
    /// ... per interaction.
    pub accuracy_by_interaction: BTreeMap<String, f64>,
    /// Median distance (m) of the robot's grasp frame at the end of the posterior-mean
    /// handover (eq. 7) from where the human's wrist really ended (plus the cell's handover offset).
    pub posterior_error_m: f64,
    /// The same for the prior mean (nothing observed).
    pub prior_error_m: f64,
    /// The same conditioned on the latest wrist position as the movement's end (the executive's
    /// online rule while it approaches the hand).
    pub latest_error_m: f64,
    /// Held-out cases.
    pub n: usize,
}

/// Time to a confident decision.
#[derive(Debug, Clone, Serialize)]
pub struct Decision {
    /// Median fraction of the movement observed at the first confident (> 0.9) correct posterior.
    pub median_fraction: Option<f64>,
    /// ... in seconds of the movement.
    pub median_s: Option<f64>,
    /// Held-out demonstrations never confidently recognised.
    pub never: usize,
    /// Fractions at which a wrong interaction had > 0.9.
    pub wrong_confident: usize,
    pub n: usize,
}

/// Speed of recognition + conditioning.
#[derive(Debug, Clone, Serialize)]
pub struct Speed {
    /// Median of `speed_reps` runs of eq. (4)-(6) over all interactions plus the robot's
    /// 100-step posterior-mean trajectory (eq. 7, 3), measured here.
    pub median_us: f64,
    pub p90_us: f64,
    pub reps: usize,
    /// Human samples observed.
    pub samples: usize,
    /// criterion's median of the same work (`cargo bench -p aip-core --bench ipromp`), if its
    /// results are in target/criterion (or $CARGO_TARGET_DIR/criterion).
    pub criterion_median_us: Option<f64>,
    /// The paper: "usually less than 0.5 seconds".
    pub paper_s: f64,
}

/// `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    pub format: String,
    pub setting: serde_json::Value,
    pub table1_oracle: Table1,
    pub table1_nearest_neighbour: Table1,
    pub paper: serde_json::Value,
    pub sequence: Vec<SequenceScores>,
    pub recognition: Vec<FractionScore>,
    pub decision: Decision,
    pub speed: Speed,
    pub timeline_user: usize,
    pub timeline: Vec<TimelineRun>,
    pub wall_s: BTreeMap<String, f64>,
}

/// One lane segment of the timeline.
#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    pub lane: String,
    pub kind: String,
    pub start: f64,
    pub end: f64,
    pub label: String,
}

/// The timeline of one assembly.
#[derive(Debug, Clone, Serialize)]
pub struct TimelineRun {
    pub mode: String,
    pub segments: Vec<Segment>,
    pub total_wait_s: f64,
    pub end_s: f64,
}

fn progress(section: &str, done: usize, total: usize, what: &str) {
    eprintln!("[{section}] {done}/{total} {what}");
}

fn fractions(text: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>().map_err(|_| anyhow!("--fractions: {s:?} is not a number")))
        .collect::<Result<_>>()?;
    if v.is_empty() || v.iter().any(|f| !(*f > 0.0 && *f <= 1.0)) {
        bail!("--fractions {text}: give fractions in (0, 1]");
    }
    Ok(v)
}

/// One simulated assembly with a predictor; the run as `aip cell` measures it, and its timeline.
fn assemble(
    mode: Mode,
    labels: &[String],
    exec_table: &LookupTable,
    model: &Model,
    a: &EvalArgs,
    layout: &CellLayout,
    mut predict: impl FnMut(&[String]) -> Option<aip_core::Prediction>,
) -> Result<(RunOut, Vec<Segment>)> {
    let cfg = WorldConfig { fidelity: a.fidelity, seed: a.seed, ..WorldConfig::default() };
    let mut world = World::with_layout(layout.clone(), cfg, labels.to_vec()).map_err(|e| anyhow!(e))?;
    let exec = Executive::new(ExecConfig { mode, ..ExecConfig::default() }, layout.clone(), model.clone(), exec_table.clone())
        .map_err(|e| anyhow!(e))?;
    let mut human: Vec<Segment> = vec![];
    let mut last_delivery = 0.0;
    let opts = RunOptions { max_time: 200.0 * labels.len() as f64, ..RunOptions::default() };
    let r = aip_eval::run(
        &mut world,
        exec,
        Some(&mut predict),
        &opts,
        |_| {},
        |_, seen| {
            if let Seen::Event(e) = seen {
                match e {
                    Event::ReachStarted { at, .. } => {
                        human.push(Segment {
                            lane: "human".into(),
                            kind: "working".into(),
                            start: last_delivery,
                            end: *at,
                            label: String::new(),
                        });
                    }
                    Event::Delivered { label, requested_at, at, .. } => {
                        human.push(Segment {
                            lane: "human".into(),
                            kind: "waiting".into(),
                            start: *requested_at,
                            end: *at,
                            label: label.clone(),
                        });
                        last_delivery = *at;
                    }
                    _ => {}
                }
            }
        },
    );
    let out = r.out;
    let ends = r.ends;
    // the robot's lane: each command from its start to its end (done, aborted, or replaced)
    let cmds = &r.commands;
    let ids: Vec<u64> = cmds.keys().copied().collect();
    let mut segs = human;
    for (i, id) in ids.iter().enumerate() {
        let c = &cmds[id];
        let planned = c.start + c.trajectory.points.last().map(|p| p.t).unwrap_or(0.0);
        let next = ids.get(i + 1).map(|n| cmds[n].start).unwrap_or(f64::INFINITY);
        let end = ends.get(id).copied().unwrap_or(planned).min(next).min(out.cell_s);
        let kind = match (c.purpose, c.grasp) {
            (Purpose::PreGrasp, _) => "pre-grasp",
            (Purpose::Handover, Some(true)) => "grasp",
            (Purpose::Handover, _) => "handover",
            (Purpose::Return, _) => "back off",
            (Purpose::Home, _) => "home",
        };
        segs.push(Segment { lane: "robot".into(), kind: kind.into(), start: c.start, end, label: c.part.clone() });
    }
    Ok((out, segs))
}

fn oracle(truth: &[String]) -> impl FnMut(&[String]) -> Option<aip_core::Prediction> + '_ {
    move |h: &[String]| {
        let next = truth.get(h.len())?.clone();
        Some(aip_core::Prediction {
            next: Some(next),
            sequence: truth.to_vec(),
            row: None,
            distance: Some(0),
            confidence: Some(1.0),
            reason: None,
        })
    }
}

/// Pools runs of many users into one (keys user * 1000 + step) for `summarize`.
fn pool(runs: &[RunOut]) -> RunOut {
    let mut p = RunOut { mode: runs.first().and_then(|r| r.mode), finished: true, ..RunOut::default() };
    for (u, r) in runs.iter().enumerate() {
        for (k, s) in &r.steps {
            p.steps.insert(u as u32 * 1000 + k, s.clone());
        }
        p.pregrasp.extend(r.pregrasp.iter().cloned());
        p.handover.extend(r.handover.iter().cloned());
        p.finished &= r.finished;
        p.cell_s += r.cell_s;
    }
    p
}

fn table1(main: &[RunOut], baseline: &[RunOut], layout: &CellLayout) -> Table1 {
    let s: Summary = summarize(&pool(main), Some(&pool(baseline)), &[], layout);
    let users = main.len();
    Table1 {
        users,
        per_type: s.per_type,
        saved_per_toolbox_s: s.saved_s.map(|v| v / users.max(1) as f64),
        net_reduction: s.net_reduction,
        mismatches_per_assembly: s.mismatches as f64 / users.max(1) as f64,
        wrong_parts: s.wrong_parts,
        unfinished: main.iter().chain(baseline).filter(|r| !r.finished).count(),
    }
}

fn sequence_scores(table: &LookupTable, init: Init, layout: &CellLayout) -> Result<SequenceScores> {
    let (by, mism): (Vec<StepAccuracy>, Vec<usize>) =
        next_action_loo(table, init, |l| layout.toolbox.interaction_of(l).map(String::from)).map_err(|e| anyhow!(e))?;
    let by_step: Vec<StepScore> = by
        .iter()
        .map(|s| StepScore {
            k: s.k,
            accuracy: s.correct as f64 / s.total as f64,
            type_accuracy: s.type_correct as f64 / s.total as f64,
            predicted: s.predicted,
            total: s.total,
        })
        .collect();
    Ok(SequenceScores {
        init: init.to_string(),
        accuracy: by_step.iter().map(|s| s.accuracy).sum::<f64>() / by_step.len().max(1) as f64,
        mismatches_per_assembly: mism.iter().sum::<usize>() as f64 / mism.len().max(1) as f64,
        mismatches: mism,
        by_step,
    })
}

/// The grasp frame's distance from where it should meet the human's real final wrist position.
fn handover_error(layout: &CellLayout, interaction: &str, q_final: &[f64], wrist_final: &[f64]) -> f64 {
    let p = layout.arm.forward(q_final).translation.vector;
    let target = Vector3::new(wrist_final[0], wrist_final[1], wrist_final[2])
        + layout.handover_offset(interaction).unwrap_or_else(|_| Vector3::zeros());
    (p - target).norm()
}

fn fraction_scores(held: &[HeldOut], fractions: &[f64], layout: &CellLayout) -> Vec<FractionScore> {
    fractions
        .iter()
        .map(|&f| {
            let at: Vec<&HeldOut> = held.iter().filter(|h| (h.fraction - f).abs() < 1e-12).collect();
            let mut by: BTreeMap<String, (usize, usize)> = BTreeMap::new();
            for h in &at {
                let e = by.entry(h.interaction.clone()).or_default();
                e.1 += 1;
                if h.recognised == h.interaction {
                    e.0 += 1;
                }
            }
            let post: Vec<f64> =
                at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_posterior, &h.human_final)).collect();
            let prior: Vec<f64> = at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_prior, &h.human_final)).collect();
            let latest: Vec<f64> =
                at.iter().map(|h| handover_error(layout, &h.interaction, &h.robot_final_latest, &h.human_final)).collect();
            FractionScore {
                fraction: f,
                accuracy: at.iter().filter(|h| h.recognised == h.interaction).count() as f64 / at.len().max(1) as f64,
                accuracy_by_interaction: by.into_iter().map(|(k, (c, n))| (k, c as f64 / n.max(1) as f64)).collect(),
                posterior_error_m: median(&post).unwrap_or(f64::NAN),
                prior_error_m: median(&prior).unwrap_or(f64::NAN),
                latest_error_m: median(&latest).unwrap_or(f64::NAN),
                n: at.len(),
            }
        })
        .collect()
}

fn decision(held: &[HeldOut]) -> Decision {
    let mut by_demo: BTreeMap<(String, usize), Vec<&HeldOut>> = BTreeMap::new();
    for h in held {
        by_demo.entry((h.interaction.clone(), h.demo)).or_default().push(h);
    }
    let (mut fr, mut secs, mut never, mut wrong) = (vec![], vec![], 0, 0);
    for v in by_demo.values_mut() {
        v.sort_by(|a, b| a.fraction.total_cmp(&b.fraction));
        wrong += v.iter().filter(|h| h.recognised != h.interaction && 1.0 - h.posterior_true > CONFIDENT).count();
        match v.iter().find(|h| h.posterior_true > CONFIDENT) {
            Some(h) => {
                fr.push(h.fraction);
                secs.push(h.observed_s);
            }
            None => never += 1,
        }
    }
    Decision { median_fraction: median(&fr), median_s: median(&secs), never, wrong_confident: wrong, n: by_demo.len() }
}

fn speed(model: &Model, sets: &[aip_core::demos::InteractionDemos], human: &[String], reps: usize) -> Result<Speed> {
    let demo = &sets[0].demos[0];
    let obs: HumanObservation = aip_core::eval::observed_prefix(demo, human, 0.3).map_err(|e| anyhow!(e))?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let t0 = Instant::now();
        let r = recognize(&model.interactions, &obs, None, None)?;
        let m = model.interactions[r.best].robot_mean(&r.conditioned[r.best], 100);
        std::hint::black_box(m);
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("target"));
    let criterion = std::fs::read_to_string(target.join("criterion/recognize_2_and_condition_mean_30obs/new/estimates.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["median"]["point_estimate"].as_f64())
        .map(|ns| ns / 1e3);
    Ok(Speed {
        median_us: median(&times).unwrap_or(f64::NAN),
        p90_us: times[(times.len() * 9 / 10).min(times.len() - 1)],
        reps: times.len(),
        samples: obs.t.len(),
        criterion_median_us: criterion,
        paper_s: PAPER_SPEED_S,
    })
}

/// `aip eval`.
pub fn run(a: EvalArgs) -> Result<()> {
    let wall = Instant::now();
    let mut walls = BTreeMap::new();
    let fr = fractions(&a.fractions)?;
    if a.folds < 2 {
        bail!("--folds {}: need at least 2", a.folds);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let table = LookupTable::from_path_or_shipped(a.table.as_deref())?;
    if a.timeline_user >= table.rows() {
        bail!("--timeline-user {}: {} has users 0..{}", a.timeline_user, table.source(), table.rows() - 1);
    }
    let layout = CellLayout::default_cell();
    let (human, robot) = aip_cell::shipped::dofs(&layout);
    let sets = match &a.demos {
        Some(d) => aip_core::demos::read_demo_dir(d)?,
        None => aip_cell::shipped::default_demos()?,
    };
    let model = Model::train(&sets, &human, &robot, &TrainOptions::default()).map_err(|e| anyhow!(e))?;
    let users = a.users.unwrap_or(table.rows()).min(table.rows());

    // -- sequence prediction (eq. 1), leave-one-user-out
    let t = Instant::now();
    let sequence = vec![sequence_scores(&table, Init::MostFrequent, &layout)?, sequence_scores(&table, Init::Wait, &layout)?];
    progress("sequence", 2, 2, "initialisations scored (leave-one-user-out)");
    walls.insert("sequence".into(), t.elapsed().as_secs_f64());

    // -- recognition and coordination, cross-validated
    let t = Instant::now();
    let held = cross_validate(&sets, &human, &robot, &TrainOptions::default(), a.folds, &fr, |d, n| progress("recognition", d, n, "folds"))
        .map_err(|e| anyhow!(e))?;
    let recognition = fraction_scores(&held, &fr, &layout);
    let decision = decision(&held);
    walls.insert("recognition".into(), t.elapsed().as_secs_f64());

    // -- Table 1: reactive, nearest neighbour (leave-one-user-out) and oracle assemblies
    let t = Instant::now();
    let (mut reactive, mut nn, mut orc) = (vec![], vec![], vec![]);
    let mut timeline = vec![];
    let mut eval_users: Vec<usize> = (0..users).collect();
    if !eval_users.contains(&a.timeline_user) {
        eval_users.push(a.timeline_user);
    }
    let total = eval_users.len();
    for (i, &u) in eval_users.iter().enumerate() {
        let truth = table.row(u).expect("in range");
        let rest = table.without_row(u)?;
        let (r, seg_r) = assemble(Mode::Reactive, &truth, &rest, &model, &a, &layout, |_| None)?;
        let (n, seg_n) = assemble(Mode::Anticipative, &truth, &rest, &model, &a, &layout, |h| rest.predict(h, Init::MostFrequent).ok())?;
        let (o, _) = assemble(Mode::Anticipative, &truth, &rest, &model, &a, &layout, oracle(&truth))?;
        let wait = |r: &RunOut| r.steps.values().filter_map(|s| s.wait_s).sum::<f64>();
        progress(
            "table 1",
            i + 1,
            total,
            &format!("user {u}: waiting reactive {:.0} s, nearest neighbour {:.0} s, oracle {:.0} s", wait(&r), wait(&n), wait(&o)),
        );
        if u == a.timeline_user {
            timeline.push(TimelineRun { mode: "reactive".into(), total_wait_s: wait(&r), end_s: r.cell_s, segments: seg_r });
            timeline.push(TimelineRun { mode: "anticipative".into(), total_wait_s: wait(&n), end_s: n.cell_s, segments: seg_n });
        }
        if u < users {
            reactive.push(r);
            nn.push(n);
            orc.push(o);
        }
    }
    let table1_nn = table1(&nn, &reactive, &layout);
    let table1_oracle = table1(&orc, &reactive, &layout);
    walls.insert("table1".into(), t.elapsed().as_secs_f64());

    // -- speed
    let speed = speed(&model, &sets, &human, a.speed_reps)?;
    progress("speed", 1, 1, &format!("recognition + conditioning median {:.0} µs", speed.median_us));

    // -- figures
    let t = Instant::now();
    let mut figures = vec![];
    for s in &sets {
        figures.push(plots::interaction_figure(&a.out, s, &human, &robot)?);
    }
    figures.push(plots::recognition_figure(&a.out, &recognition)?);
    figures.push(plots::sequence_figure(&a.out, &sequence)?);
    figures.push(plots::timeline_figure(&a.out, a.timeline_user, &timeline)?);
    progress("figures", figures.len(), figures.len(), &format!("written to {}", a.out.display()));
    walls.insert("figures".into(), t.elapsed().as_secs_f64());
    walls.insert("total".into(), wall.elapsed().as_secs_f64());

    let results = Results {
        format: "aip-eval/1".into(),
        setting: serde_json::json!({
            "users": users,
            "table": table.source(),
            "demos": a.demos.as_ref().map(|d| d.display().to_string()).unwrap_or_else(|| "data/demos (embedded)".into()),
            "fidelity": format!("{:?}", a.fidelity).to_lowercase(),
            "seed": a.seed,
            "folds": a.folds,
            "fractions": fr,
            "confident": CONFIDENT,
        }),
        table1_oracle,
        table1_nearest_neighbour: table1_nn,
        paper: serde_json::json!({
            "reduction": PAPER_REDUCTION.iter().map(|(k, v)| (k.to_string(), *v)).collect::<BTreeMap<_, _>>(),
            "saved_per_toolbox_s": PAPER_SAVED_S,
            "recognition_and_conditioning_s": PAPER_SPEED_S,
        }),
        sequence,
        recognition,
        decision,
        speed,
        timeline_user: a.timeline_user,
        timeline,
        wall_s: walls,
    };
    let json = serde_json::to_string_pretty(&results)? + "\n";
    let jpath = a.out.join("results.json");
    crate::write_atomic(&jpath, &json)?;
    let report_path = a.report.clone().unwrap_or_else(|| a.out.join("results.md"));
    let md = crate::report::markdown(&results, &figures, &report_path, &a)?;
    crate::write_atomic(&report_path, &md)?;
    println!("{}", crate::report::headline(&results));
    eprintln!("aip eval: {} and {} written in {:.0} s", jpath.display(), report_path.display(), wall.elapsed().as_secs_f64());
    Ok(())
}

/// Relative path from the folder of `from` to `to` (for links in the report).
pub fn relative(from_file: &Path, to: &Path) -> String {
    let base = from_file.parent().unwrap_or(Path::new(""));
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (b, t) = (abs(base), abs(to));
    let bc: Vec<_> = b.components().collect();
    let tc: Vec<_> = t.components().collect();
    let common = bc.iter().zip(&tc).take_while(|(x, y)| x == y).count();
    let mut parts: Vec<String> = vec!["..".to_string(); bc.len() - common];
    parts.extend(tc[common..].iter().map(|c| c.as_os_str().to_string_lossy().into_owned()));
    parts.join("/")
}
