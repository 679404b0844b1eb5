//! `aip eval`: reproduces the paper's Table 1 and measures each part of the method on data that
//! anyone can regenerate: eq. (1) by step (leave-one-user-out), eq. (4)-(6) and (7) versus the
//! observed fraction (cross-validated), and the speed. Writes `results.json` and figures (PNG +
//! SVG) into a folder, and optionally the Markdown report (docs/results.md). Uses the same cell
//! (`aip-arm-sim`), executive node (`aip-primitives`) and maths (`aip-core`) as `aip cell`, in one
//! process without zenoh (`aip_eval::harness`); what it measures, the plots and the report are
//! `aip_eval::{results, plots, report}`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use aip_arm_sim::world::{Event, Fidelity, World, WorldConfig};
use aip_cell::CellLayout;
use aip_core::demos::InteractionDemos;
use aip_core::eval::{Online, cross_validate, median};
use aip_core::forecast::{ForecastParams, Forecaster};
use aip_core::ipromp::{HumanObservation, TrainOptions, recognize};
use aip_core::lookup::{Init, LookupTable};
use aip_core::model::Model;
use aip_eval::{RunOptions, RunOut, Seen};
use aip_msgs::Purpose;
use aip_primitives::executive::{ExecConfig, Executive, Mode, Pretrigger};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;

use aip_eval::plots;
use aip_eval::results::{
    CONFIDENT, Decision, FractionScore, PAPER_SAVED_S, PAPER_SPEED_S, Results, Segment, Speed, TimelineRun, decision, fraction_scores,
    predictor_scores, sequence_scores, table1,
};
use aip_eval::table1::PAPER_REDUCTION;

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
    /// Run the simulated assemblies for the first N users only (default: every user), and take
    /// the recognition's task prior from their steps' forecasts. The table held out against is
    /// always the whole table minus that user.
    #[arg(long)]
    pub users: Option<usize>,
    /// Folds of the recognition and coordination cross-validation.
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Basis functions per DoF (`K`) of the primitives the evaluation trains, as `aip train
    /// --basis` (the cell's shipped primitives use the default).
    #[arg(long, default_value_t = TrainOptions::default().basis)]
    pub basis: usize,
    /// Floor of the observation noise variance (m²) of the recognition and coordination
    /// cross-validation: each interaction uses the larger of this and its model's
    /// cross-validated `σ²`, as the cell's executive does with its own floor (1e-4,
    /// `observation_noise`). 0 = the model's alone.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub observation_noise: f64,
    /// The recognition and coordination cross-validation's held-out movements dated this many
    /// seconds before their true start (negative: after it): every sample later by this, the
    /// hand at rest before. `detector`: each dated as the cell's reach detector dated one of
    /// 400 simulated reaches (the toolbox's types in turn, the 100 Hz wrist stream, 1 mm marker
    /// noise; `--recognition-only` prints how early).
    #[arg(long, default_value = "0", allow_hyphen_values = true)]
    pub onset_error: String,
    /// Candidate onsets of the phase estimation in the cross-validation (1: the dated onset
    /// alone), spread evenly over `--onset-centre ± --onset-window` seconds after it.
    #[arg(long, default_value_t = 1)]
    pub onset_candidates: usize,
    /// See `--onset-candidates` (s).
    #[arg(long, default_value_t = 0.06, allow_hyphen_values = true)]
    pub onset_window: f64,
    /// See `--onset-candidates` (s).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub onset_centre: f64,
    /// Candidate durations per interaction of the cross-validation's phase estimation.
    #[arg(long, default_value_t = aip_core::phase::DEFAULT_CANDIDATES)]
    pub phase_candidates: usize,
    /// Components of a mixture of Interaction Primitives (`aip_core::mixture`, clusters of the
    /// demonstrations' end points, at least 5 demonstrations each) that the recognition and
    /// coordination cross-validation also conditions the robot's posture with, trained per
    /// interaction and fold: the column "ratio, mixture of primitives". 0: none.
    #[arg(long, default_value_t = 0)]
    pub components: usize,
    /// With `--components`: infer as Ewerton et al. (every component conditioned on the
    /// observed samples, weighted by their likelihood) instead of the cascade (the components
    /// conditioned on the whole primitive's predicted movement, weighted by its predicted end).
    #[arg(long, requires = "components")]
    pub direct_mixture: bool,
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
    /// Users of the sensitivity experiment (waiting saved against how long the human works
    /// between requests; at most --users); 0 skips it.
    #[arg(long, default_value_t = 6)]
    pub sensitivity_users: usize,
    /// The human's work times of the sensitivity experiment (seconds, comma-separated).
    #[arg(long, default_value = "2,5,10,15,20,30")]
    pub work_times: String,
    /// The prior probability of a returning user, in the returning-user experiment and the new
    /// user after a learned one (`aip-sequencer --learned-prior`).
    #[arg(long, default_value_t = aip_core::forecast::LEARNED_PRIOR)]
    pub learned_prior: f64,
    /// Also sweep that prior over these values (comma-separated; empty: no sweep), on whims of
    /// other seeds than the returning-user experiment's, so that the prior is chosen on data the
    /// reported figures are not taken from.
    #[arg(long, default_value = "")]
    pub learned_priors: String,
    /// How often the forecast expects a returning user to depart from their learned assembly
    /// at a step (`ε`, in [0, 1]).
    #[arg(long, default_value_t = aip_core::forecast::WHIM)]
    pub whim: f64,
    /// Run one experiment alone and print it: the table's own demonstrators as possible
    /// returning users (every row of the table a learned row, sharing this prior), for a user
    /// whose row is in the table and for one left out of it, pre-triggering always and with
    /// the expected-wait rule. Writes nothing.
    #[arg(long)]
    pub table_users: Option<f64>,
    /// Run only the cross-validated recognition and coordination (eq. 4-7) on the
    /// demonstrations (`--demos`, `--folds`, `--fractions`) and print its section of the report
    /// (Markdown): what to run on demonstrations of your own. Writes nothing but `--cases`.
    #[arg(long)]
    pub recognition_only: bool,
    /// Also write every held-out case of the recognition and coordination cross-validation to
    /// this CSV file (one row per demonstration and observed fraction, `docs/formats.md`): which
    /// demonstrations are misrecognised, at what fraction, and how far their handover ends.
    #[arg(long)]
    pub cases: Option<PathBuf>,
}

/// The forecast over `rest` with `rows` learned, a returning user having the prior `prior` (as
/// `aip-sequencer --learn` predicts).
fn learned_forecaster(rest: &LookupTable, rows: &[Vec<String>], layout: &CellLayout, prior: f64, whim: f64) -> Result<Forecaster> {
    let merged = aip_sequencer::learn::merge_rows(rest, rows).map_err(|e| anyhow!(e))?;
    let learned = aip_sequencer::learn::rows_table(rest, rows, "learned rows").map_err(|e| anyhow!(e))?;
    let params = ForecastParams { learned_prior: prior, whim, ..ForecastParams::default() };
    Forecaster::with_learned(merged, learned, &layout.toolbox, params).map_err(|e| anyhow!(e))
}

/// The human's work times of `--work-times` (s).
fn work_times(text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .map(|w| {
            w.trim()
                .parse::<f64>()
                .ok()
                .filter(|w| *w > 0.0 && w.is_finite())
                .ok_or_else(|| anyhow!("--work-times: {w:?} is not a positive number of seconds"))
        })
        .collect()
}

/// The priors of `--learned-priors`.
fn priors(text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .map(str::trim)
        .filter(|w| !w.is_empty())
        .map(|w| {
            w.parse::<f64>()
                .ok()
                .filter(|w| (0.0..=1.0).contains(w))
                .ok_or_else(|| anyhow!("--learned-priors: {w:?} is not a probability in [0, 1]"))
        })
        .collect()
}

/// The demonstrations of `--demos`, or the shipped ones.
fn demo_sets(a: &EvalArgs) -> Result<Vec<InteractionDemos>> {
    Ok(match &a.demos {
        Some(d) => aip_core::demos::read_demo_dir(d)?,
        None => aip_cell::shipped::default_demos()?,
    })
}

/// Recognition and coordination (eq. 4-7), cross-validated over `sets` and scored per observed
/// fraction: what the report's recognition section shows.
fn recognition_stage(a: &EvalArgs, sets: &[InteractionDemos], layout: &CellLayout, fr: &[f64]) -> Result<(Vec<FractionScore>, Decision)> {
    let (human, robot) = aip_cell::shipped::dofs(layout);
    let held =
        cross_validate(sets, &human, &robot, &train_options(a), online(a)?, a.folds, fr, |d, n| progress("recognition", d, n, "folds"))
            .map_err(|e| anyhow!(e))?;
    // the forecast's type probabilities at every step of the table's users (each left out),
    // for recognition with eq. (4)'s prior the task's, as the executive recognises
    // (over `--users`' users, as Table 1; a table the forecast cannot take, one row for
    // instance, leaves that column out rather than the section)
    let table = LookupTable::from_path_or_shipped(a.table.as_deref())?;
    let users = a.users.unwrap_or(table.rows());
    let steps = aip_eval::results::step_forecasts(&table, &layout.toolbox, users).unwrap_or_else(|e| {
        eprintln!("[recognition] no recognition with the task's prior: the forecast of {}: {e}", table.source());
        vec![]
    });
    if let Some(path) = &a.cases {
        std::fs::write(path, aip_eval::results::cases_csv(&held, layout, &steps)).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("[recognition] {} held-out cases written to {}", held.len(), path.display());
    }
    Ok((fraction_scores(&held, fr, layout, &steps), decision(&held)))
}

/// How the cross-validation observes (`--observation-noise`, `--onset-*`).
fn online(a: &EvalArgs) -> Result<Online> {
    Ok(Online {
        noise_floor: a.observation_noise,
        onset_errors: match onset_error(a)? {
            OnsetError::Fixed(0.0) => vec![],
            OnsetError::Fixed(e) => vec![e],
            OnsetError::Detector => detector_dating(a).iter().flatten().map(|d| d.early).collect(),
        },
        onsets: (a.onset_candidates > 1 || a.onset_centre != 0.0).then_some((a.onset_centre, a.onset_window, a.onset_candidates)),
        durations: a.phase_candidates,
        components: a.components,
        direct_mixture: a.direct_mixture,
    })
}

/// `--onset-error`: seconds, or as the detector dates.
enum OnsetError {
    Fixed(f64),
    Detector,
}

fn onset_error(a: &EvalArgs) -> Result<OnsetError> {
    if a.onset_error == "detector" {
        return Ok(OnsetError::Detector);
    }
    match a.onset_error.parse::<f64>() {
        Ok(e) if e.is_finite() && e.abs() <= 1.0 => Ok(OnsetError::Fixed(e)),
        _ => bail!("--onset-error {}: give seconds (at most 1 either way) or `detector`", a.onset_error),
    }
}

/// The cell's reach detector on 400 simulated reaches ([`aip_eval::onset::dating`]).
fn detector_dating(a: &EvalArgs) -> Vec<Option<aip_eval::onset::Dating>> {
    let w = WorldConfig::default();
    aip_eval::onset::dating(&aip_core::task::Toolbox::default_toolbox(), 400, w.mocap_rate, w.marker_noise, a.seed)
}

/// The training options of `--basis`, the rest as `aip train`'s defaults.
fn train_options(a: &EvalArgs) -> TrainOptions {
    TrainOptions { basis: a.basis, ..TrainOptions::default() }
}

/// `aip eval --recognition-only`: the recognition section alone, printed.
fn recognition_only(a: &EvalArgs, fr: &[f64]) -> Result<()> {
    let layout = CellLayout::default_cell();
    let (recognition, decision) = recognition_stage(a, &demo_sets(a)?, &layout, fr)?;
    let mut o = String::new();
    aip_eval::report::recognition_md(&mut o, &recognition, &decision, CONFIDENT);
    aip_eval::report::noise_floor_md(&mut o, a.observation_noise);
    aip_eval::report::onset_md(&mut o, &a.onset_error, online(a)?.onsets, a.phase_candidates);
    let w = WorldConfig::default();
    aip_eval::report::dating_md(&mut o, &detector_dating(a), w.mocap_rate, w.marker_noise);
    print!("{o}");
    Ok(())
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

/// The human's lane of the timeline from the cell's events: working from a delivery (or the
/// start) to the next reach, waiting from that reach to the part in hand. A second reach of a
/// step (the human asked again) is still waiting.
#[derive(Default)]
struct HumanLane {
    segments: Vec<Segment>,
    last_delivery: f64,
    /// The step of the newest reach (steps only advance: a reach of the same step is a repeat).
    reached: Option<usize>,
}

impl HumanLane {
    fn see(&mut self, e: &Event) {
        match e {
            Event::ReachStarted { step, at, .. } if self.reached.replace(*step) != Some(*step) => self.segments.push(Segment {
                lane: "human".into(),
                kind: "working".into(),
                start: self.last_delivery,
                end: *at,
                label: String::new(),
            }),
            Event::Delivered { label, requested_at, at, .. } => {
                self.segments.push(Segment {
                    lane: "human".into(),
                    kind: "waiting".into(),
                    start: *requested_at,
                    end: *at,
                    label: label.clone(),
                });
                self.last_delivery = *at;
            }
            _ => {}
        }
    }
}

/// What every simulated assembly of an evaluation shares.
#[derive(Clone, Copy)]
struct Setup<'a> {
    /// The table the executive falls back on (the user held out).
    exec_table: &'a LookupTable,
    model: &'a Model,
    a: &'a EvalArgs,
    layout: &'a CellLayout,
    /// How long the human works between requests (default: the world's, 15-30 s).
    work_time: Option<(f64, f64)>,
    /// When the executive pre-triggers.
    pretrigger: Pretrigger,
}

/// One simulated assembly with a predictor; the run as `aip cell` measures it, and its timeline.
fn assemble(
    mode: Mode,
    labels: &[String],
    setup: &Setup,
    mut predict: impl FnMut(&[String]) -> Option<aip_core::Prediction>,
    tap: Option<aip_eval::Tap>,
) -> Result<(RunOut, Vec<Segment>)> {
    let Setup { exec_table, model, a, layout, work_time, pretrigger } = *setup;
    let mut cfg = WorldConfig { fidelity: a.fidelity, seed: a.seed, ..WorldConfig::default() };
    if let Some(w) = work_time {
        cfg.work_time = w;
    }
    let mut world = World::with_layout(layout.clone(), cfg, labels.to_vec()).map_err(|e| anyhow!(e))?;
    let exec = Executive::new(ExecConfig { mode, pretrigger, ..ExecConfig::default() }, layout.clone(), model.clone(), exec_table.clone())
        .map_err(|e| anyhow!(e))?;
    let mut human = HumanLane::default();
    let opts = RunOptions { max_time: 200.0 * labels.len() as f64, ..RunOptions::default() };
    let r = aip_eval::run_tapped(
        &mut world,
        exec,
        Some(&mut predict),
        &opts,
        |_| {},
        |_, seen| {
            if let Seen::Event(e) = seen {
                human.see(e);
            }
        },
        tap,
    );
    let out = r.out;
    let ends = r.ends;
    // the robot's lane: each command from its start to its end (done, aborted, or replaced)
    let cmds = &r.commands;
    let ids: Vec<u64> = cmds.keys().copied().collect();
    let mut segs = human.segments;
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
            (Purpose::Hedge, _) => "hedge",
        };
        segs.push(Segment { lane: "robot".into(), kind: kind.into(), start: c.start, end, label: c.part.clone() });
    }
    Ok((out, segs))
}

/// The recording of the timeline user's anticipative run (`storyboard.mcap` in the output
/// folder), made from the in-process run's messages as the recorder makes it from zenoh's.
struct StoryRecorder {
    rec: aip_recorder::Recorder,
    keys: aip_msgs::Keys,
    failed: Option<String>,
}

impl StoryRecorder {
    fn create(out: &std::path::Path) -> Result<Self> {
        let rec = aip_recorder::Recorder::create(&out.join(STORY_MCAP), aip_recorder::Format::Json, aip_recorder::DEFAULT_CHUNK_SIZE)?;
        Ok(StoryRecorder { rec, keys: aip_msgs::Keys::new("eval").expect("a valid cell id"), failed: None })
    }

    fn record(&mut self, topic: aip_msgs::Topic, (bytes, enc): (Vec<u8>, String)) {
        if let Err(e) = self.rec.record(&self.keys.key(topic), &enc, &bytes) {
            self.failed.get_or_insert(e);
        }
    }

    fn finish(self) -> Result<()> {
        if let Some(e) = self.failed {
            bail!("the storyboard recording: {e}");
        }
        self.rec.finish()?;
        Ok(())
    }
}

/// The recording of the storyboard run, in the output folder.
const STORY_MCAP: &str = "storyboard.mcap";

/// The storyboard of the recorded run: its moments rendered into `storyboard.png`.
fn storyboard(out: &std::path::Path, layout: &CellLayout) -> Result<aip_eval::report::Storyboard> {
    let rec = out.join(STORY_MCAP);
    let messages = aip_recorder::read(&rec)?;
    let tl = aip_eval::render::Timeline::of(&messages, layout)?;
    let moments = aip_eval::render::storyboard_moments(&messages);
    let png = out.join("storyboard.png");
    aip_eval::render::storyboard(&tl, &moments, 480, 360, &png)?;
    progress("storyboard", moments.len(), 4, &format!("pictures rendered from {} into {}", rec.display(), png.display()));
    Ok(aip_eval::report::Storyboard { png, recording: rec, moments })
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
            distribution: None,
        })
    }
}

fn speed(model: &Model, sets: &[InteractionDemos], human: &[String], reps: usize) -> Result<Speed> {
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

/// `aip eval --table-users P`: waiting saved per toolbox with the forecast alone and with every
/// row of the table as a possible returning user, for the user's row in the table (as `aip cell
/// --user N`) and left out (a new user), pre-triggering always and with the expected-wait rule.
fn table_users(a: &EvalArgs, table: &LookupTable, model: &Model, layout: &CellLayout, users: usize, prior: f64) -> Result<()> {
    let rows = |t: &LookupTable| -> Vec<Vec<String>> { (0..t.rows()).filter_map(|i| t.row(i)).collect() };
    let params = ForecastParams { learned_prior: prior, whim: a.whim, ..ForecastParams::default() };
    let wait = aip_eval::results::total_wait;
    // per case (in table / left out) and rule (always / expected): saved with the forecast
    // alone, saved with the table's users, the oracle's saving
    let mut sums = [[[0.0f64; 3]; 2]; 2];
    for u in 0..users {
        let truth = table.row(u).expect("in range");
        let rest = table.without_row(u)?;
        for (c, base) in [table.clone(), rest].into_iter().enumerate() {
            let plain = Forecaster::new(base.clone(), &layout.toolbox, ForecastParams::default()).map_err(|e| anyhow!(e))?;
            let learned = aip_sequencer::learn::rows_table(&base, &rows(&base), "the table's users").map_err(|e| anyhow!(e))?;
            let users_f = Forecaster::with_learned(base.clone(), learned, &layout.toolbox, params).map_err(|e| anyhow!(e))?;
            let always = Setup { exec_table: &base, model, a, layout, work_time: None, pretrigger: Pretrigger::Always };
            let (r, _) = assemble(Mode::Reactive, &truth, &always, |_| None, None)?;
            let (o, _) = assemble(Mode::Anticipative, &truth, &always, oracle(&truth), None)?;
            for (k, rule) in [Pretrigger::Always, Pretrigger::Expected].into_iter().enumerate() {
                let setup = Setup { pretrigger: rule, ..always };
                let (f, _) = assemble(Mode::Anticipative, &truth, &setup, |h| plain.predict(h).ok(), None)?;
                let (t, _) = assemble(Mode::Anticipative, &truth, &setup, |h| users_f.predict(h).ok(), None)?;
                sums[c][k][0] += wait(&r) - wait(&f);
                sums[c][k][1] += wait(&r) - wait(&t);
                sums[c][k][2] += wait(&r) - wait(&o);
            }
        }
        progress("table users", u + 1, users, &format!("user {u}"));
    }
    println!("the table's users as returning users (prior {prior}, whim {}), mean waiting saved per toolbox over {users} users:", a.whim);
    println!("{:<28} {:<10} {:>14} {:>20} {:>10}", "user", "rule", "forecast (s)", "+ table users (s)", "oracle (s)");
    for (c, case) in ["in the table", "left out (a new user)"].iter().enumerate() {
        for (k, rule) in ["always", "expected"].iter().enumerate() {
            let m = |i: usize| sums[c][k][i] / users.max(1) as f64;
            println!("{case:<28} {rule:<10} {:>14.1} {:>20.1} {:>10.1}", m(0), m(1), m(2));
        }
    }
    Ok(())
}

/// What the stages of `aip eval` share.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    a: &'a EvalArgs,
    table: &'a LookupTable,
    model: &'a Model,
    layout: &'a CellLayout,
    /// The first `users` users of the table are evaluated.
    users: usize,
}

impl<'a> Ctx<'a> {
    /// Setup of user `u`'s assemblies: the table without `u`, pre-triggering always.
    fn setup(&self, rest: &'a LookupTable, work_time: Option<(f64, f64)>) -> Setup<'a> {
        Setup { exec_table: rest, model: self.model, a: self.a, layout: self.layout, work_time, pretrigger: Pretrigger::Always }
    }

    /// The forecast over the table without the user (`rest`), default parameters.
    fn forecaster(&self, rest: &LookupTable) -> Result<Forecaster> {
        Forecaster::new(rest.clone(), &self.layout.toolbox, ForecastParams::default()).map_err(|e| anyhow!(e))
    }

    /// The rows the table learns from a finished assembly, as `aip-sequencer --learn` does: its
    /// confirmed history (the parts delivered), if that is a valid sequence of the toolbox.
    fn learned_rows(&self, run: &RunOut) -> Vec<Vec<String>> {
        let first: Vec<String> = run.steps.values().filter_map(|s| s.delivered.clone()).collect();
        if self.layout.toolbox.check_sequence(&first).is_ok() { vec![first] } else { vec![] }
    }
}

/// `f` and its wall time (s).
fn timed<R>(f: impl FnOnce() -> R) -> (R, f64) {
    let t = Instant::now();
    let r = f();
    (r, t.elapsed().as_secs_f64())
}

/// The result of a scoped thread; its panic goes on in this one.
fn joined<R>(h: std::thread::ScopedJoinHandle<'_, R>) -> R {
    h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))
}

/// `f` and `g` at once (two threads), e.g. two independent assemblies.
fn both<A: Send, B>(f: impl FnOnce() -> A + Send, g: impl FnOnce() -> B) -> (A, B) {
    std::thread::scope(|sc| {
        let a = sc.spawn(f);
        let b = g();
        (joined(a), b)
    })
}

/// `f` of every item, the items shared among as many threads as the machine has cores; the
/// results in the items' order, or the first error (the remaining items are then not started).
/// Every simulated assembly is deterministic (seeded), so the results do not depend on the
/// number of threads.
fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> Result<R> + Sync) -> Result<Vec<R>> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(items.len()).max(1);
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, R)> = std::thread::scope(|sc| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                sc.spawn(|| -> Result<Vec<(usize, R)>> {
                    let mut mine = vec![];
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= items.len() {
                            return Ok(mine);
                        }
                        match f(&items[i]) {
                            Ok(r) => mine.push((i, r)),
                            Err(e) => {
                                next.store(items.len(), Ordering::Relaxed);
                                return Err(e);
                            }
                        }
                    }
                })
            })
            .collect();
        handles.into_iter().map(joined).collect::<Result<Vec<_>>>()
    })?
    .into_iter()
    .flatten()
    .collect();
    done.sort_by_key(|(i, _)| *i);
    Ok(done.into_iter().map(|(_, r)| r).collect())
}

/// Table 1's runs: per user, reactive, nearest neighbour (eq. 1), the forecast, the forecast
/// with the expected-wait rule, the oracle; the returning users and the new users after a
/// learned one; the timeline user's two runs.
#[derive(Default)]
struct Table1Runs {
    reactive: Vec<RunOut>,
    nn: Vec<RunOut>,
    fc: Vec<RunOut>,
    fe: Vec<RunOut>,
    orc: Vec<RunOut>,
    returning: Vec<aip_eval::results::Returning>,
    after_learned: Vec<aip_eval::results::AfterLearned>,
    timeline: Vec<TimelineRun>,
}

/// Table 1: reactive, nearest neighbour (leave-one-user-out) and oracle assemblies, and per
/// user the returning user's second toolbox; the users shared among the cores, each user's
/// assemblies in two threads.
fn table1_stage(ctx: &Ctx) -> Result<Table1Runs> {
    let Ctx { a, table, layout, users, .. } = *ctx;
    let mut eval_users: Vec<usize> = (0..users).collect();
    if !eval_users.contains(&a.timeline_user) {
        eval_users.push(a.timeline_user);
    }
    let total = eval_users.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let per_user = par_map(&eval_users, |&u| {
        let truth = table.row(u).expect("in range");
        let rest = table.without_row(u)?;
        let setup = ctx.setup(&rest, None);
        let expected = Setup { pretrigger: Pretrigger::Expected, ..setup };
        let forecaster = ctx.forecaster(&rest)?;
        // the same user returns for a second toolbox (with the generator's whims)
        let second = aip_core::task::with_whims(&layout.toolbox, &truth, aip_core::task::UserModel::default().whim, 1000 + u as u64);
        let returns = u < users;
        let (first_half, second_half) = both(
            || -> Result<_> {
                let (r, seg_r) = assemble(Mode::Reactive, &truth, &setup, |_| None, None)?;
                // the timeline user's anticipative run is also recorded, for the storyboard
                let mut recorder = if u == a.timeline_user { Some(StoryRecorder::create(&a.out)?) } else { None };
                let mut tap = |t: aip_msgs::Topic, m: (Vec<u8>, String)| {
                    if let Some(r) = recorder.as_mut() {
                        r.record(t, m);
                    }
                };
                let tap: Option<aip_eval::Tap> = if u == a.timeline_user { Some(&mut tap) } else { None };
                let (n, seg_n) = assemble(Mode::Anticipative, &truth, &setup, |h| rest.predict(h, Init::MostFrequent).ok(), tap)?;
                if let Some(r) = recorder.take() {
                    r.finish()?;
                }
                let (o, _) = assemble(Mode::Anticipative, &truth, &setup, oracle(&truth), None)?;
                let second_runs = if returns {
                    let (r2, _) = assemble(Mode::Reactive, &second, &setup, |_| None, None)?;
                    let (o2, _) = assemble(Mode::Anticipative, &second, &setup, oracle(&second), None)?;
                    Some((r2, o2))
                } else {
                    None
                };
                Ok((r, seg_r, n, seg_n, o, second_runs))
            },
            || -> Result<_> {
                let (f, _) = assemble(Mode::Anticipative, &truth, &setup, |h| forecaster.predict(h).ok(), None)?;
                let (e, _) = assemble(Mode::Anticipative, &truth, &expected, |h| forecaster.predict(h).ok(), None)?;
                if !returns {
                    return Ok((f, e, None));
                }
                // the table has learned the first toolbox
                let learned_rows = ctx.learned_rows(&f);
                let fl = learned_forecaster(&rest, &learned_rows, layout, a.learned_prior, a.whim)?;
                let (f2, _) = assemble(Mode::Anticipative, &second, &setup, |h| fl.predict(h).ok(), None)?;
                let (e2, _) = assemble(Mode::Anticipative, &second, &expected, |h| fl.predict(h).ok(), None)?;
                // a new user after the cell learned another user's toolbox (the previous
                // user's sequence): what asking whether they are a returning user costs
                // someone who is not
                let other = table.row((u + table.rows() - 1) % table.rows()).expect("in range");
                let fo = learned_forecaster(&rest, &[other], layout, a.learned_prior, a.whim)?;
                let (fn_, _) = assemble(Mode::Anticipative, &truth, &setup, |h| fo.predict(h).ok(), None)?;
                let (en, _) = assemble(Mode::Anticipative, &truth, &expected, |h| fo.predict(h).ok(), None)?;
                Ok((f, e, Some((f2, e2, fn_, en))))
            },
        );
        let (r, seg_r, n, seg_n, o, second_runs) = first_half?;
        let (f, e, learned_runs) = second_half?;
        let wait = aip_eval::results::total_wait;
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(
            "table 1",
            d,
            total,
            &format!(
                "user {u}: waiting reactive {:.0} s, nearest neighbour {:.0} s, forecast {:.0} s, forecast + expected-wait pre-trigger {:.0} s, oracle {:.0} s",
                wait(&r),
                wait(&n),
                wait(&f),
                wait(&e),
                wait(&o)
            ),
        );
        let learned = match (second_runs, learned_runs) {
            (Some((r2, o2)), Some((f2, e2, fn_, en))) => Some((
                aip_eval::results::Returning::of(u, &truth, &second, &r, &f, &r2, &f2, &o2, &o, &e2),
                aip_eval::results::AfterLearned::of(u, &r, &f, &e, &fn_, &en),
            )),
            _ => None,
        };
        let timeline = if u == a.timeline_user {
            vec![
                TimelineRun { mode: "reactive".into(), total_wait_s: wait(&r), end_s: r.cell_s, segments: seg_r },
                TimelineRun { mode: "anticipative".into(), total_wait_s: wait(&n), end_s: n.cell_s, segments: seg_n },
            ]
        } else {
            vec![]
        };
        Ok((u, [r, n, f, e, o], learned, timeline))
    })?;
    let mut out = Table1Runs::default();
    for (u, [r, n, f, e, o], learned, timeline) in per_user {
        if let Some((ret, aft)) = learned {
            out.returning.push(ret);
            out.after_learned.push(aft);
        }
        out.timeline.extend(timeline);
        if u < users {
            out.reactive.push(r);
            out.nn.push(n);
            out.fc.push(f);
            out.fe.push(e);
            out.orc.push(o);
        }
    }
    Ok(out)
}

/// The returning user's prior, swept on whims of other seeds (validation, not the report's);
/// the users shared among the cores.
fn learned_sweep_stage(ctx: &Ctx, sweep_priors: &[f64]) -> Result<Vec<aip_eval::results::LearnedPriorPoint>> {
    let Ctx { a, table, layout, users, .. } = *ctx;
    if sweep_priors.is_empty() {
        return Ok(vec![]);
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let all: Vec<usize> = (0..users).collect();
    let per_user = par_map(&all, |&u| -> Result<Vec<(aip_eval::results::Returning, aip_eval::results::AfterLearned)>> {
        let truth = table.row(u).expect("in range");
        let rest = table.without_row(u)?;
        let setup = ctx.setup(&rest, None);
        let expected = Setup { pretrigger: Pretrigger::Expected, ..setup };
        let forecaster = ctx.forecaster(&rest)?;
        let (r, _) = assemble(Mode::Reactive, &truth, &setup, |_| None, None)?;
        let (f, _) = assemble(Mode::Anticipative, &truth, &setup, |h| forecaster.predict(h).ok(), None)?;
        let (e, _) = assemble(Mode::Anticipative, &truth, &expected, |h| forecaster.predict(h).ok(), None)?;
        let (o, _) = assemble(Mode::Anticipative, &truth, &setup, oracle(&truth), None)?;
        let first = ctx.learned_rows(&f);
        let second = aip_core::task::with_whims(&layout.toolbox, &truth, aip_core::task::UserModel::default().whim, 2000 + u as u64);
        let (r2, _) = assemble(Mode::Reactive, &second, &setup, |_| None, None)?;
        let (o2, _) = assemble(Mode::Anticipative, &second, &setup, oracle(&second), None)?;
        let other = table.row((u + table.rows() - 1) % table.rows()).expect("in range");
        let mut out = vec![];
        for w in sweep_priors {
            let fl = learned_forecaster(&rest, &first, layout, *w, a.whim)?;
            let (f2, _) = assemble(Mode::Anticipative, &second, &setup, |h| fl.predict(h).ok(), None)?;
            let (e2, _) = assemble(Mode::Anticipative, &second, &expected, |h| fl.predict(h).ok(), None)?;
            let fo = learned_forecaster(&rest, std::slice::from_ref(&other), layout, *w, a.whim)?;
            let (fn_, _) = assemble(Mode::Anticipative, &truth, &setup, |h| fo.predict(h).ok(), None)?;
            let (en, _) = assemble(Mode::Anticipative, &truth, &expected, |h| fo.predict(h).ok(), None)?;
            out.push((
                aip_eval::results::Returning::of(u, &truth, &second, &r, &f, &r2, &f2, &o2, &o, &e2),
                aip_eval::results::AfterLearned::of(u, &r, &f, &e, &fn_, &en),
            ));
        }
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress("learned prior", d, users, &format!("user {u}: {} priors", sweep_priors.len()));
        Ok(out)
    })?;
    Ok(sweep_priors
        .iter()
        .enumerate()
        .map(|(i, w)| {
            let (ret, aft): (Vec<_>, Vec<_>) = per_user.iter().map(|v| v[i].clone()).unzip();
            aip_eval::results::LearnedPriorPoint::of(*w, ret, aft)
        })
        .collect())
}

/// Sensitivity: waiting saved against how long the human works between requests; every (work
/// time, user) pair shared among the cores.
fn sensitivity_stage(ctx: &Ctx, work_times: &[f64]) -> Result<Vec<aip_eval::results::Sensitivity>> {
    let Ctx { a, table, users, .. } = *ctx;
    let su = a.sensitivity_users.min(users);
    let jobs: Vec<(f64, usize)> = work_times.iter().flat_map(|&w| (0..su).map(move |u| (w, u))).collect();
    // per job: the waiting of reactive, nearest neighbour, forecast, forecast + expected, oracle
    let waits = par_map(&jobs, |&(w, u)| -> Result<[f64; 5]> {
        let truth = table.row(u).expect("in range");
        let rest = table.without_row(u)?;
        let setup = ctx.setup(&rest, Some((w, w)));
        let wait = aip_eval::results::total_wait;
        let (r, _) = assemble(Mode::Reactive, &truth, &setup, |_| None, None)?;
        let (n, _) = assemble(Mode::Anticipative, &truth, &setup, |h| rest.predict(h, Init::MostFrequent).ok(), None)?;
        let forecaster = ctx.forecaster(&rest)?;
        let (f, _) = assemble(Mode::Anticipative, &truth, &setup, |h| forecaster.predict(h).ok(), None)?;
        let expected = Setup { pretrigger: Pretrigger::Expected, ..setup };
        let (e, _) = assemble(Mode::Anticipative, &truth, &expected, |h| forecaster.predict(h).ok(), None)?;
        let (o, _) = assemble(Mode::Anticipative, &truth, &setup, oracle(&truth), None)?;
        Ok([wait(&r), wait(&n), wait(&f), wait(&e), wait(&o)])
    })?;
    let mut sensitivity = vec![];
    for (i, &w) in work_times.iter().enumerate().filter(|_| su > 0) {
        let mut saved = aip_eval::results::Sensitivity { work_s: w, users: su, ..Default::default() };
        for [r, n, f, e, o] in &waits[i * su..(i + 1) * su] {
            saved.nn_saved_s += (r - n) / su as f64;
            saved.forecast_saved_s += (r - f) / su as f64;
            saved.expected_saved_s += (r - e) / su as f64;
            saved.oracle_saved_s += (r - o) / su as f64;
        }
        progress(
            "sensitivity",
            i + 1,
            work_times.len(),
            &format!(
                "work {w} s: saved per toolbox nn {:.0} s, forecast {:.0} s, forecast + expected-wait pre-trigger {:.0} s, oracle {:.0} s ({su} users)",
                saved.nn_saved_s, saved.forecast_saved_s, saved.expected_saved_s, saved.oracle_saved_s
            ),
        );
        sensitivity.push(saved);
    }
    Ok(sensitivity)
}

/// `aip eval`.
pub fn run(a: EvalArgs) -> Result<()> {
    let wall = Instant::now();
    let mut walls = BTreeMap::new();
    let fr = fractions(&a.fractions)?;
    let sweep_priors = priors(&a.learned_priors)?;
    let work_times = work_times(&a.work_times)?;
    if !(0.0..=1.0).contains(&a.whim) {
        bail!("--whim {}: give a probability in [0, 1]", a.whim);
    }
    if !(0.0..=1.0).contains(&a.learned_prior) {
        bail!("--learned-prior {}: give a probability in [0, 1]", a.learned_prior);
    }
    if let Some(p) = a.table_users.filter(|p| !(0.0..=1.0).contains(p)) {
        bail!("--table-users {p}: give a probability in [0, 1]");
    }
    if a.folds < 2 {
        bail!("--folds {}: need at least 2", a.folds);
    }
    if !(a.observation_noise.is_finite() && a.observation_noise >= 0.0) {
        bail!("--observation-noise {}: give a variance in m², finite and >= 0 (0: the model's own)", a.observation_noise);
    }
    onset_error(&a)?;
    if a.phase_candidates == 0 || a.phase_candidates > 64 {
        bail!("--phase-candidates {}: give 1 to 64", a.phase_candidates);
    }
    if a.onset_candidates == 0 || a.onset_candidates > 64 {
        bail!("--onset-candidates {}: give 1 to 64", a.onset_candidates);
    }
    if !(a.onset_window.is_finite() && (0.0..=1.0).contains(&a.onset_window) && a.onset_centre.is_finite() && a.onset_centre.abs() <= 1.0) {
        bail!(
            "--onset-window {} / --onset-centre {}: give seconds, the window in [0, 1], the centre at most 1 either way",
            a.onset_window,
            a.onset_centre
        );
    }
    if a.basis == 0 || a.basis > aip_core::ipromp::MAX_BASIS {
        bail!("--basis {}: give 1 to {} basis functions per DoF", a.basis, aip_core::ipromp::MAX_BASIS);
    }
    if a.recognition_only {
        return recognition_only(&a, &fr);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let table = LookupTable::from_path_or_shipped(a.table.as_deref())?;
    if a.timeline_user >= table.rows() {
        bail!("--timeline-user {}: {} has users 0..{}", a.timeline_user, table.source(), table.rows() - 1);
    }
    let layout = CellLayout::default_cell();
    let (human, robot) = aip_cell::shipped::dofs(&layout);
    let sets = demo_sets(&a)?;
    let model = Model::train(&sets, &human, &robot, &train_options(&a)).map_err(|e| anyhow!(e))?;
    let users = a.users.unwrap_or(table.rows()).min(table.rows());
    if let Some(prior) = a.table_users {
        return table_users(&a, &table, &model, &layout, users, prior);
    }

    // -- sequence prediction (eq. 1), leave-one-user-out
    let t = Instant::now();
    let sequence = vec![
        sequence_scores(&table, Init::MostFrequent, &layout).map_err(|e| anyhow!(e))?,
        sequence_scores(&table, Init::Wait, &layout).map_err(|e| anyhow!(e))?,
    ];
    progress("sequence", 2, 2, "initialisations scored (leave-one-user-out)");
    let predictors = predictor_scores(&table, &layout).map_err(|e| anyhow!(e))?;
    progress("sequence", 4, 4, "eq. (1) and the forecast scored (leave-one-user-out, own and cell histories)");
    walls.insert("sequence".into(), t.elapsed().as_secs_f64());

    // -- recognition and coordination (cross-validated), Table 1 with the returning users, the
    // returning user's prior swept, and the sensitivity: independent of one another, so they
    // run at once, each sharing its own users among the cores (`par_map`); each stage's wall
    // time in results.json is its own, overlapping the others'
    let ctx = Ctx { a: &a, table: &table, model: &model, layout: &layout, users };
    let (recognized, t1, sweep, sens) = std::thread::scope(|sc| {
        let t1 = sc.spawn(|| timed(|| table1_stage(&ctx)));
        let sweep = sc.spawn(|| timed(|| learned_sweep_stage(&ctx, &sweep_priors)));
        let sens = sc.spawn(|| timed(|| sensitivity_stage(&ctx, &work_times)));
        let recognized = timed(|| recognition_stage(&a, &sets, &layout, &fr));
        (recognized, joined(t1), joined(sweep), joined(sens))
    });
    let ((recognition, decision), w) = (recognized.0?, recognized.1);
    walls.insert("recognition".into(), w);
    let (t1, w) = (t1.0?, t1.1);
    walls.insert("table1".into(), w);
    let (learned_sweep, w) = (sweep.0?, sweep.1);
    walls.insert("learned_prior".into(), w);
    let (sensitivity, w) = (sens.0?, sens.1);
    walls.insert("sensitivity".into(), w);
    let Table1Runs { reactive, nn, fc, fe, orc, returning, after_learned, timeline } = t1;
    let table1_nn = table1(&nn, &reactive, &layout);
    let table1_oracle = table1(&orc, &reactive, &layout);
    let table1_forecast = table1(&fc, &reactive, &layout);
    let table1_expected = table1(&fe, &reactive, &layout);

    // -- speed
    let speed = speed(&model, &sets, &human, a.speed_reps)?;
    progress("speed", 1, 1, &format!("recognition + conditioning median {:.0} µs", speed.median_us));

    // -- figures
    let t = Instant::now();
    // every figure and the storyboard at once
    type FigureJob<'f> = Box<dyn Fn() -> Result<plots::Figure> + Sync + 'f>;
    let mut jobs: Vec<FigureJob> =
        sets.iter().map(|s| Box::new(|| plots::interaction_figure(&a.out, s, &human, &robot)) as FigureJob).collect();
    jobs.push(Box::new(|| plots::recognition_figure(&a.out, &recognition)));
    jobs.push(Box::new(|| plots::sequence_figure(&a.out, &sequence)));
    jobs.push(Box::new(|| plots::predictor_figure(&a.out, &predictors)));
    if !sensitivity.is_empty() {
        jobs.push(Box::new(|| plots::sensitivity_figure(&a.out, &sensitivity)));
    }
    jobs.push(Box::new(|| plots::timeline_figure(&a.out, a.timeline_user, &timeline)));
    let (figures, story) = both(|| par_map(&jobs, |job| job()), || storyboard(&a.out, &layout));
    let (figures, story) = (figures?, story?);
    drop(jobs);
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
            "learned_prior": a.learned_prior,
            "whim": a.whim,
            "folds": a.folds,
            "basis": a.basis,
            "observation_noise": a.observation_noise,
            "onset_error": a.onset_error,
            "onset_candidates": a.onset_candidates,
            "onset_window": a.onset_window,
            "onset_centre": a.onset_centre,
            "phase_candidates": a.phase_candidates,
            "components": a.components,
            "direct_mixture": a.direct_mixture,
            "fractions": fr,
            "confident": CONFIDENT,
        }),
        table1_oracle,
        table1_nearest_neighbour: table1_nn,
        table1_forecast,
        table1_expected,
        predictors,
        returning: aip_eval::results::ReturningSummary::of(returning, a.learned_prior),
        after_learned: aip_eval::results::AfterLearnedSummary::of(after_learned, a.learned_prior),
        learned_sweep,
        sensitivity,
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
    let md = aip_eval::report::markdown(&results, &figures, Some(&story), &report_path, &a.out, a.users)?;
    crate::write_atomic(&report_path, &md)?;
    println!("{}", aip_eval::report::headline(&results));
    eprintln!("aip eval: {} and {} written in {:.0} s", jpath.display(), report_path.display(), wall.elapsed().as_secs_f64());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_human_who_asks_again_is_waiting_on_the_timeline_not_working() {
        let reach = |step, at| Event::ReachStarted { step, label: "FP".into(), interaction: "plate".into(), at };
        let mut lane = HumanLane::default();
        for e in [
            reach(0, 20.0),
            Event::AskedAgain { step: 0, label: "FP".into(), waited: 12.0, at: 32.0 },
            reach(0, 34.0),
            Event::Delivered { step: 0, label: "FP".into(), wanted: "FP".into(), requested_at: 20.0, at: 50.0 },
            reach(1, 70.0),
        ] {
            lane.see(&e);
        }
        let segs: Vec<(&str, f64, f64)> = lane.segments.iter().map(|s| (s.kind.as_str(), s.start, s.end)).collect();
        assert_eq!(segs, [("working", 0.0, 20.0), ("waiting", 20.0, 50.0), ("working", 50.0, 70.0)]);
    }
}
