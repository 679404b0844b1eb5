//! The figures of `aip eval` (plotters): every figure is drawn twice, into a PNG and an SVG.
//! Text uses the bundled DejaVu Sans (assets/), so no system font library is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use aip_core::demos::InteractionDemos;
use aip_core::eval::{dof_band, observed_prefix};
use aip_core::ipromp::{InteractionPrimitive, TrainOptions};
use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::results::{FractionScore, PredictorScores, Sensitivity, SequenceScores, TimelineRun};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// A figure written as `NAME.png` and `NAME.svg`.
#[derive(Debug, Clone)]
pub struct Figure {
    pub name: String,
    pub caption: String,
    pub png: PathBuf,
    pub svg: PathBuf,
}

type Drawn = std::result::Result<(), String>;

fn e<E: std::fmt::Display>(x: E) -> String {
    x.to_string()
}

/// Draws `draw` into `dir/NAME.png` and `dir/NAME.svg`.
macro_rules! render {
    ($dir:expr, $name:expr, $caption:expr, $size:expr, $draw:ident ( $($arg:expr),* )) => {{
        REGISTER.call_once(|| {
            let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
        });
        let png = $dir.join(format!("{}.png", $name));
        let svg = $dir.join(format!("{}.svg", $name));
        {
            let root = BitMapBackend::new(&png, $size).into_drawing_area();
            $draw(&root, $($arg),*).map_err(|m| anyhow!("{}: {m}", png.display()))?;
            root.present().map_err(|m| anyhow!("{}: {m}", png.display()))?;
        }
        {
            let root = SVGBackend::new(&svg, $size).into_drawing_area();
            $draw(&root, $($arg),*).map_err(|m| anyhow!("{}: {m}", svg.display()))?;
            root.present().map_err(|m| anyhow!("{}: {m}", svg.display()))?;
        }
        Ok(Figure { name: $name.to_string(), caption: $caption.to_string(), png, svg })
    }};
}

const BLUE_: RGBColor = RGBColor(31, 119, 180);
const ORANGE_: RGBColor = RGBColor(255, 127, 14);
const GREEN_: RGBColor = RGBColor(44, 160, 44);
const RED_: RGBColor = RGBColor(214, 39, 40);
const GRAY_: RGBColor = RGBColor(150, 150, 150);
const PURPLE_: RGBColor = RGBColor(148, 103, 189);
const BROWN_: RGBColor = RGBColor(140, 86, 75);

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// A titled x-y chart over `x` and `y` on `area`.
fn chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    y_area: u32,
) -> std::result::Result<Chart<'a, DB>, String> {
    ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x, y)
        .map_err(e)
}

/// The legend box at `pos`.
fn legend<'a, DB: DrawingBackend + 'a>(c: &mut Chart<'a, DB>, pos: SeriesLabelPosition) -> Drawn {
    c.configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(e)
}

/// A labelled line through `pts` with a dot at each.
fn dotted_line<'a, DB: DrawingBackend + 'a>(c: &mut Chart<'a, DB>, pts: &[(f64, f64)], col: RGBColor, width: u32, label: &str) -> Drawn {
    c.draw_series(LineSeries::new(pts.to_vec(), col.stroke_width(width)))
        .map_err(e)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(width)));
    c.draw_series(pts.iter().map(|p| Circle::new(*p, 3, col.filled()))).map_err(e)?;
    Ok(())
}

/// A band (mean +/- 2 std) over phase.
struct Band {
    label: String,
    color: RGBColor,
    z: Vec<f64>,
    mean: Vec<f64>,
    std: Vec<f64>,
}

/// One panel of the interaction figure.
struct Panel {
    title: String,
    dof: String,
    demos: Vec<Vec<(f64, f64)>>,
    bands: Vec<Band>,
    truth: Vec<(f64, f64)>,
    observed: Vec<(f64, Vec<(f64, f64)>)>,
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Drawn {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for d in &p.demos {
        for (_, v) in d {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    for b in &p.bands {
        for (m, s) in b.mean.iter().zip(&b.std) {
            lo = lo.min(m - 2.0 * s);
            hi = hi.max(m + 2.0 * s);
        }
    }
    let pad = 0.08 * (hi - lo).max(1e-6);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, (lo - pad)..(hi + pad))
        .map_err(e)?;
    chart.configure_mesh().x_desc("phase").y_desc(p.dof.as_str()).light_line_style(WHITE.mix(0.0)).draw().map_err(e)?;
    for (i, d) in p.demos.iter().enumerate() {
        let s = chart.draw_series(LineSeries::new(d.iter().copied(), GRAY_.mix(0.35))).map_err(e)?;
        if i == 0 {
            s.label("demonstrations").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GRAY_));
        }
    }
    for b in &p.bands {
        let mut pts: Vec<(f64, f64)> = b.z.iter().zip(b.mean.iter().zip(&b.std)).map(|(z, (m, s))| (*z, m + 2.0 * s)).collect();
        pts.extend(b.z.iter().zip(b.mean.iter().zip(&b.std)).rev().map(|(z, (m, s))| (*z, m - 2.0 * s)));
        chart.draw_series(std::iter::once(Polygon::new(pts, b.color.mix(0.18).filled()))).map_err(e)?;
        let c = b.color;
        chart
            .draw_series(LineSeries::new(b.z.iter().copied().zip(b.mean.iter().copied()), c.stroke_width(2)))
            .map_err(e)?
            .label(b.label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.mix(0.4).filled()));
    }
    if !p.truth.is_empty() {
        chart
            .draw_series(LineSeries::new(p.truth.iter().copied(), BLACK.stroke_width(1)))
            .map_err(e)?
            .label("held-out demonstration")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    for (f, obs) in &p.observed {
        let c = if *f < 0.45 { ORANGE_ } else { GREEN_ };
        chart
            .draw_series(LineSeries::new(obs.iter().copied(), c.stroke_width(3)))
            .map_err(e)?
            .label(format!("observed {:.0} %", f * 100.0))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

fn draw_two<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, left: &Panel, right: &Panel) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let halves = root.split_evenly((1, 2));
    draw_panel(&halves[0], left)?;
    draw_panel(&halves[1], right)
}

/// The column of a demonstration whose final value varies most across the demonstrations.
fn most_varied(demos: &[aip_core::demos::Trajectory], names: &[String]) -> Result<usize> {
    let mut best = (0, -1.0);
    for (i, n) in names.iter().enumerate() {
        let v: Vec<f64> =
            demos.iter().map(|d| d.select(std::slice::from_ref(n)).map(|m| m[(m.nrows() - 1, 0)])).collect::<Result<_, _>>()?;
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
        if var > best.1 {
            best = (i, var);
        }
    }
    Ok(best.0)
}

fn series(d: &aip_core::demos::Trajectory, name: &str) -> Result<Vec<(f64, f64)>> {
    let col = d.select(&[name.to_string()])?;
    Ok(d.phases().into_iter().zip(col.column(0).iter().copied()).collect())
}

/// Eq. (7) on `obs` as the executive conditions: the movement's duration estimated
/// (`aip_core::phase`, the default candidates), the posterior at the evidence's peak between
/// them; and that duration (s).
pub fn conditioned_with_phase(
    p: &InteractionPrimitive,
    obs: &aip_core::ipromp::HumanObservation,
) -> Result<(aip_core::LatentPosterior, f64)> {
    use aip_core::phase::{DEFAULT_CANDIDATES, PhaseCandidates, PhaseTracker};
    let t = PhaseTracker::batch(p, PhaseCandidates::covering(&p.duration, DEFAULT_CANDIDATES)?, obs, p.obs_noise)?;
    Ok((t.posterior(), t.peak().duration))
}

/// For one interaction: the learned distributions (mean +/- 2 std) of a human and a robot DoF
/// with the demonstrations, and the posterior after 30 % and 60 % of a held-out demonstration
/// observed. The primitive is trained without that demonstration.
pub fn interaction_figure(dir: &Path, s: &InteractionDemos, human: &[String], robot: &[String]) -> Result<Figure> {
    if s.demos.len() < 3 {
        return Err(anyhow!("{}: the figure needs at least 3 demonstrations", s.name));
    }
    let held = &s.demos[0];
    let train = &s.demos[1..];
    let p = InteractionPrimitive::train(&s.name, human, robot, train, &TrainOptions::default())?;
    let h = most_varied(train, human)?;
    let r = most_varied(train, robot)?;
    let (hd, rd) = (p.human_indices()[h], p.robot_indices()[r]);
    let prior = p.prior.prior_latent();
    let band = |post: &aip_core::LatentPosterior, dof: usize, label: &str, color: RGBColor| {
        let (z, mean, std) = dof_band(&p, post, dof, 100);
        Band { label: label.to_string(), color, z, mean, std }
    };
    let mut robot_bands = vec![band(&prior, rd, "prior (mean ± 2 std)", BLUE_)];
    let mut observed = vec![];
    for (f, color) in [(0.3, ORANGE_), (0.6, GREEN_)] {
        let obs = observed_prefix(held, human, f).map_err(|m| anyhow!(m))?;
        let (post, d) = conditioned_with_phase(&p, &obs)?;
        robot_bands.push(band(&post, rd, &format!("posterior after {:.0} % observed", f * 100.0), color));
        // the samples drawn at the phases of the estimated duration
        observed.push((f, obs.t.iter().zip(obs.values.column(h).iter()).map(|(t, v)| ((t / d).min(1.0), *v)).collect::<Vec<_>>()));
    }
    let human_panel = Panel {
        title: format!("{}: human {} (observed)", s.name, human[h]),
        dof: human[h].clone(),
        demos: train.iter().map(|d| series(d, &human[h])).collect::<Result<_>>()?,
        bands: vec![band(&prior, hd, "prior (mean ± 2 std)", BLUE_)],
        truth: series(held, &human[h])?,
        observed,
    };
    let robot_panel = Panel {
        title: format!("{}: robot {} (predicted, eq. 7)", s.name, robot[r]),
        dof: format!("{} (rad)", robot[r]),
        demos: train.iter().map(|d| series(d, &robot[r])).collect::<Result<_>>()?,
        bands: robot_bands,
        truth: series(held, &robot[r])?,
        observed: vec![],
    };
    let name = format!("ip_{}", s.name);
    let caption = format!(
        "Interaction {}: learned distribution of the human's {} and the robot's {} ({} demonstrations, grey), and the robot's posterior (eq. 7) after 30 % and 60 % of a held-out demonstration (black) is observed, its duration estimated as the executive estimates it (`aip_core::phase`; the observed samples drawn at the phases of the estimated duration).",
        s.name,
        human[h],
        robot[r],
        train.len()
    );
    render!(dir, name, caption, (1400, 520), draw_two(&human_panel, &robot_panel))
}

fn draw_recognition<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, rec: &[FractionScore]) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let halves = root.split_evenly((1, 2));
    let x_desc = "observed fraction of the human's movement";
    let mut c = chart(&halves[0], "Recognition (eq. 4-6), held-out demonstrations", 0.0..1.05, 0.0..1.05, 55)?;
    c.configure_mesh().x_desc(x_desc).y_desc("accuracy").draw().map_err(e)?;
    let names: Vec<String> = rec.first().map(|r| r.accuracy_by_interaction.keys().cloned().collect()).unwrap_or_default();
    let colors = [ORANGE_, GREEN_, PURPLE_, BROWN_];
    for (i, n) in names.iter().enumerate() {
        let pts: Vec<(f64, f64)> =
            rec.iter().map(|r| (r.fraction, r.accuracy_by_interaction.get(n).copied().unwrap_or(f64::NAN))).collect();
        dotted_line(&mut c, &pts, colors[i % colors.len()], 2, n)?;
    }
    let all: Vec<(f64, f64)> = rec.iter().map(|r| (r.fraction, r.accuracy)).collect();
    dotted_line(&mut c, &all, RGBColor(0, 0, 0), 3, "all, mean duration")?;
    let all: Vec<(f64, f64)> = rec.iter().map(|r| (r.fraction, r.accuracy_phase)).collect();
    dotted_line(&mut c, &all, BLUE_, 3, "all, phase estimated")?;
    let tasked: Vec<(f64, f64)> = rec.iter().filter_map(|r| r.accuracy_task_prior.map(|a| (r.fraction, a))).collect();
    if !tasked.is_empty() {
        dotted_line(&mut c, &tasked, RED_, 3, "all, phase estimated, the forecast as prior (the executive)")?;
    }
    legend(&mut c, SeriesLabelPosition::LowerRight)?;

    let top = rec.iter().map(|r| r.prior_error_m.max(r.posterior_error_m).max(r.latest_error_m).max(r.phase_error_m)).fold(0.0, f64::max)
        * 100.0
        * 1.1
        + 0.1;
    let mut c = chart(&halves[1], "Handover position error (eq. 7), held-out demonstrations", 0.0..1.05, 0.0..top, 55)?;
    c.configure_mesh().x_desc(x_desc).y_desc("median error (cm)").draw().map_err(e)?;
    let curve = |f: fn(&FractionScore) -> f64| rec.iter().map(|r| (r.fraction, f(r) * 100.0)).collect::<Vec<_>>();
    dotted_line(&mut c, &curve(|r| r.ik_error_m), PURPLE_, 3, "eq. 7, phase estimated, end on IK (the executive)")?;
    dotted_line(&mut c, &curve(|r| r.phase_error_m), BLUE_, 3, "eq. 7, phase estimated")?;
    dotted_line(&mut c, &curve(|r| r.posterior_error_m), ORANGE_, 2, "eq. 7, mean duration (the paper)")?;
    dotted_line(&mut c, &curve(|r| r.prior_error_m), GRAY_, 2, "prior mean (not conditioned)")?;
    dotted_line(&mut c, &curve(|r| r.latest_error_m), GREEN_, 2, "latest wrist as the end")?;
    legend(&mut c, SeriesLabelPosition::UpperRight)
}

/// Recognition accuracy and handover error versus the observed fraction.
pub fn recognition_figure(dir: &Path, rec: &[FractionScore]) -> Result<Figure> {
    let caption = "Left: recognition accuracy of eq. (4)-(6) versus the observed fraction of the human's movement (cross-validated; with the phase estimated, also with eq. (4)'s prior the sequence forecast's type probabilities, as the executive recognises). Right: distance of the robot's grasp frame at the end of the handover from where the human's wrist really ended: eq. 7 on the observed part with the phase estimated and the end on IK of the handover point it predicts (what the executive plans the handover with), the same with eq. 7's own end posture, eq. 7 with the demonstrated mean duration (the paper), the prior mean, and eq. 7 on the latest wrist sample taken as the end of the movement.";
    render!(dir, "recognition", caption, (1400, 520), draw_recognition(rec))
}

fn draw_sequence<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, seq: &[SequenceScores]) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let n = seq.first().map(|s| s.by_step.len()).unwrap_or(1);
    let mut c = chart(root, "Next-action prediction (eq. 1), leave-one-user-out", -0.5..(n as f64 - 0.5), 0.0..1.05, 55)?;
    c.configure_mesh()
        .x_desc("step K (actions already seen)")
        .y_desc("accuracy")
        .x_labels(n)
        .x_label_formatter(&|x: &f64| format!("{x:.0}"))
        .draw()
        .map_err(e)?;
    let colors = [BLUE_, RED_];
    for (i, s) in seq.iter().enumerate() {
        let col = colors[i % 2];
        let label: Vec<(f64, f64)> = s.by_step.iter().map(|p| (p.k as f64, p.accuracy)).collect();
        let ty: Vec<(f64, f64)> = s.by_step.iter().map(|p| (p.k as f64, p.type_accuracy)).collect();
        dotted_line(&mut c, &label, col, 2, &format!("part, init {}", s.init))?;
        c.draw_series(LineSeries::new(ty.clone(), col.mix(0.5).stroke_width(1)))
            .map_err(e)?
            .label(format!("part type, init {}", s.init))
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 5, col.mix(0.5).filled()));
        c.draw_series(ty.iter().map(|p| TriangleMarker::new(*p, 5, col.mix(0.5).filled()))).map_err(e)?;
    }
    legend(&mut c, SeriesLabelPosition::LowerRight)?;
    Ok(())
}

/// Next-action accuracy by step, both initialisations.
pub fn sequence_figure(dir: &Path, seq: &[SequenceScores]) -> Result<Figure> {
    let caption = "Accuracy of eq. (1) at each step K over the 26 users, each predicted from the table without its own row: the part (circles) and its interaction type (triangles, what decides whether a pre-grasp is right), for both initialisations at K = 0.";
    render!(dir, "next_action", caption, (1100, 520), draw_sequence(seq))
}

fn draw_predictors<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &[PredictorScores]) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let (left, right) = root.split_horizontally(720);
    let cell: Vec<&PredictorScores> = p.iter().filter(|s| s.histories == "cell").collect();
    let n = cell.first().map(|s| s.scores.by_step.len()).unwrap_or(1);
    let mut c = chart(&left, "Type of the next part, leave-one-user-out (the cell's histories)", -0.5..(n as f64 - 0.5), 0.0..1.05, 55)?;
    c.configure_mesh()
        .x_desc("step K (actions already seen)")
        .y_desc("type accuracy")
        .x_labels(n)
        .x_label_formatter(&|x: &f64| format!("{x:.0}"))
        .draw()
        .map_err(e)?;
    let colors = [RED_, BLUE_];
    for (i, s) in cell.iter().enumerate() {
        let pts: Vec<(f64, f64)> = s.scores.by_step.iter().map(|b| (b.k as f64, b.type_accuracy)).collect();
        let name = if s.scores.predictor == "nn" { "eq. (1)" } else { "forecast" };
        dotted_line(&mut c, &pts, colors[i % 2], 2, &format!("{name}: {:.2} wrong types per assembly", s.scores.wrong_types_per_assembly))?;
    }
    legend(&mut c, SeriesLabelPosition::LowerRight)?;
    let mut r = chart(&right, "Reliability of the forecast's type", 0.45..1.02, 0.0..1.05, 55)?;
    r.configure_mesh().x_desc("stated probability of the predicted type").y_desc("share right").draw().map_err(e)?;
    r.draw_series(LineSeries::new(vec![(0.5, 0.5), (1.0, 1.0)], BLACK.mix(0.4).stroke_width(1)))
        .map_err(e)?
        .label("calibrated")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
    for (i, s) in cell.iter().enumerate().filter(|(_, s)| s.scores.predictor == "forecast") {
        let pts: Vec<(f64, f64)> = s.scores.reliability.iter().filter(|b| b.n > 0).map(|b| (b.stated, b.observed)).collect();
        dotted_line(&mut r, &pts, colors[i % 2], 2, &format!("forecast, Brier (type) {:.3}", s.scores.type_brier))?;
    }
    legend(&mut r, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

/// The forecast against eq. (1): type accuracy by step and the reliability curve.
pub fn predictor_figure(dir: &Path, p: &[PredictorScores]) -> Result<Figure> {
    let caption = "Left: how often the predicted next part has the right interaction type (what decides whether a pre-grasp is right), \
                   eq. (1) against the forecast, each user predicted from the table without its own row, on the histories the cell confirms. \
                   Right: the forecast's stated probability of its type against how often it was right (the diagonal is calibrated).";
    render!(dir, "predictor", caption, (1200, 520), draw_predictors(p))
}

fn draw_sensitivity<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, v: &[Sensitivity]) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let xmax = v.iter().map(|s| s.work_s).fold(1.0, f64::max);
    let ymax = v.iter().flat_map(|s| [s.nn_saved_s, s.forecast_saved_s, s.oracle_saved_s]).fold(1.0, f64::max) * 1.1;
    let ymin = v.iter().flat_map(|s| [s.nn_saved_s, s.forecast_saved_s, s.oracle_saved_s]).fold(0.0, f64::min);
    let users = v.first().map(|s| s.users).unwrap_or(0);
    let mut c =
        chart(root, &format!("Waiting saved per toolbox against the human's work time ({users} users)"), 0.0..xmax * 1.05, ymin..ymax, 60)?;
    c.configure_mesh().x_desc("seconds the human works between two requests").y_desc("waiting saved per toolbox (s)").draw().map_err(e)?;
    type Series = (&'static str, RGBColor, fn(&Sensitivity) -> f64);
    let series: [Series; 3] = [
        ("eq. (1), leave-one-user-out", RED_, |s| s.nn_saved_s),
        ("forecast, leave-one-user-out", BLUE_, |s| s.forecast_saved_s),
        ("oracle", GREEN_, |s| s.oracle_saved_s),
    ];
    for (name, col, f) in series {
        let pts: Vec<(f64, f64)> = v.iter().map(|s| (s.work_s, f(s))).collect();
        dotted_line(&mut c, &pts, col, 2, name)?;
    }
    legend(&mut c, SeriesLabelPosition::LowerRight)?;
    Ok(())
}

/// Waiting saved against the human's work time between requests.
pub fn sensitivity_figure(dir: &Path, v: &[Sensitivity]) -> Result<Figure> {
    let caption = "Waiting saved per toolbox (reactive minus anticipative, mean over users, each predicted from the table without its own row) \
                   when the human works a fixed time between requests: with less time than a pre-grasp takes (10-11 s), the robot is still \
                   on its way when the request comes, and a wrong guess costs its back-off on top.";
    render!(dir, "sensitivity", caption, (1000, 520), draw_sensitivity(v))
}

fn kind_color(kind: &str) -> RGBColor {
    match kind {
        "working" => RGBColor(200, 200, 200),
        "waiting" => RED_,
        "pre-grasp" => BLUE_,
        "grasp" => ORANGE_,
        "handover" => GREEN_,
        "back off" => PURPLE_,
        "hedge" => RGBColor(0, 160, 160),
        _ => GRAY_,
    }
}

fn draw_timeline<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, user: usize, runs: &[TimelineRun]) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let end = runs.iter().map(|r| r.end_s).fold(1.0, f64::max);
    // lanes from the top: reactive human, reactive robot, anticipative human, anticipative robot
    let lanes: Vec<(String, String, String)> = runs
        .iter()
        .flat_map(|r| {
            [
                (r.mode.clone(), "human".to_string(), format!("{} human", r.mode)),
                (r.mode.clone(), "robot".to_string(), format!("{} robot", r.mode)),
            ]
        })
        .collect();
    let n = lanes.len() as f64;
    let names: Vec<String> = lanes.iter().map(|l| l.2.clone()).collect();
    let title = format!(
        "One assembly (user {user}): {}",
        runs.iter().map(|r| format!("{} waits {:.0} s in all", r.mode, r.total_wait_s)).collect::<Vec<_>>().join(", ")
    );
    let mut c = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(150)
        .build_cartesian_2d(0.0..end * 1.01, 0.0..n)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("cell time (s)")
        .y_labels(lanes.len() * 2 + 1)
        .y_label_formatter(&|y: &f64| {
            let i = (n - y - 0.5).round();
            if (y.fract() - 0.5).abs() < 0.01 && i >= 0.0 && (i as usize) < names.len() { names[i as usize].clone() } else { String::new() }
        })
        .disable_y_mesh()
        .draw()
        .map_err(e)?;
    for (li, (mode, lane, _)) in lanes.iter().enumerate() {
        let y0 = n - li as f64 - 0.9;
        let y1 = n - li as f64 - 0.1;
        let Some(run) = runs.iter().find(|r| &r.mode == mode) else { continue };
        for s in run.segments.iter().filter(|s| &s.lane == lane && s.end > s.start) {
            let col = kind_color(&s.kind);
            c.draw_series(std::iter::once(Rectangle::new([(s.start, y0), (s.end, y1)], col.mix(0.85).filled()))).map_err(e)?;
            if s.kind == "waiting" && s.end - s.start > end * 0.012 {
                c.draw_series(std::iter::once(Text::new(
                    format!("{:.0}", s.end - s.start),
                    (s.start + 0.1, y1 - 0.12),
                    ("sans-serif", 11).into_font().color(&WHITE),
                )))
                .map_err(e)?;
            }
        }
    }
    for kind in ["working", "waiting", "pre-grasp", "hedge", "grasp", "handover", "back off", "home"] {
        let col = kind_color(kind);
        c.draw_series(std::iter::once(Rectangle::new([(0.0, -1.0), (0.0, -1.0)], col.filled())))
            .map_err(e)?
            .label(if kind == "waiting" { "human waiting (s)" } else { kind })
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], col.filled()));
    }
    legend(&mut c, SeriesLabelPosition::LowerRight)?;
    Ok(())
}

/// A Gantt chart of one assembly: human and robot lanes, reactive above anticipative.
pub fn timeline_figure(dir: &Path, user: usize, runs: &[TimelineRun]) -> Result<Figure> {
    let caption = format!(
        "User {user}'s assembly in the simulated cell, reactive (above) and anticipative with the nearest-neighbour sequence (below): the human works (grey) and waits for each part (red, seconds); the robot pre-grasps, grasps, hands over, backs off after a wrong guess, and goes home."
    );
    render!(dir, "timeline", caption, (1600, 460), draw_timeline(user, runs))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RMS over phase and every robot DoF of `post`'s mean robot trajectory from `truth`'s.
    fn robot_error(
        p: &InteractionPrimitive,
        post: &aip_core::LatentPosterior,
        truth: &aip_core::demos::Trajectory,
        robot: &[String],
    ) -> f64 {
        let want = truth.select(robot).unwrap();
        let mean = p.robot_mean(post, want.nrows());
        ((&mean - &want).map(|x| x * x).sum() / want.len() as f64).sqrt()
    }

    /// What the interaction figures show: on each shipped interaction's held-out demonstration,
    /// the posterior with the duration estimated comes closer to the robot's demonstrated
    /// trajectory the more of the human's movement is seen (prior, 30 %, 60 %), and at 60 % it is
    /// closer than eq. (7) with the demonstrated mean duration (the paper's phase).
    #[test]
    fn the_figures_posterior_converges_on_the_held_out_demonstration() {
        let layout = aip_cell::CellLayout::default_cell();
        let (human, robot) = aip_cell::shipped::dofs(&layout);
        for s in aip_cell::shipped::default_demos().unwrap() {
            let (held, train) = (&s.demos[0], &s.demos[1..]);
            let p = InteractionPrimitive::train(&s.name, &human, &robot, train, &TrainOptions::default()).unwrap();
            let prior = robot_error(&p, &p.prior.prior_latent(), held, &robot);
            let at = |f: f64| {
                let obs = observed_prefix(held, &human, f).unwrap();
                let (post, d) = conditioned_with_phase(&p, &obs).unwrap();
                let (_, paper) = p.condition(&obs, None).unwrap();
                (robot_error(&p, &post, held, &robot), robot_error(&p, &paper, held, &robot), d)
            };
            let ((e30, _, _), (e60, paper60, d60)) = (at(0.3), at(0.6));
            assert!(e60 < e30 && e30 < prior, "{}: prior {prior:.4}, 30 % {e30:.4}, 60 % {e60:.4} rad", s.name);
            assert!(e60 < paper60, "{}: 60 %: {e60:.4} rad with the duration estimated, {paper60:.4} with the mean", s.name);
            assert!((d60 - held.duration()).abs() < 0.1 * held.duration(), "{}: estimated {d60} s of {} s", s.name, held.duration());
        }
    }
}
