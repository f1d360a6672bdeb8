//! Figures of simulations and sweeps, written as PNG and SVG with `plotters`.
//!
//! * [`write_simulation_figures`]: `spatial` (paper Fig. 4: world x and y of every
//!   agent over time, all estimators overlaid), `formation_error` (paper Fig. 5:
//!   ‖η_k‖₂ and the trigger events per step, one panel per estimator) and `paths`
//!   (the agents' paths in the plane, equal aspect) and `theta` (θ_j(t) of the
//!   drawn agents against the box Θ, one row per scheduling coordinate, with the
//!   steps where some agent's θ left Θ marked; only when θ was recorded).
//! * [`write_sweep_figure`]: trigger events and mean ‖η‖₂ against the swept
//!   quantity, described by a [`SweepAxis`]: `tradeoff` against σ (log axis,
//!   [`SweepAxis::SIGMA`]) or `loss` against the loss probability (linear,
//!   [`SweepAxis::LOSS`]).
//!
//! Conventions:
//!
//! * Agents are told apart by colour, estimators by line style (ZOH: wide
//!   translucent solid line, OLE: dashed, CLE: dotted); in the per-estimator
//!   figures the estimator has its own colour.
//! * At most [`MAX_AGENTS`] agents (the first ones) are drawn; the caption says so
//!   when agents are left out.
//! * Time series longer than [`MAX_POINTS`] samples are decimated by keeping the
//!   minimum and the maximum of every bucket (peaks survive).
//! * With one output per agent (`ny == 1`) the spatial figure has a single panel
//!   `p [m]` and no `paths` figure is written; with `ny > 2` only the first two
//!   components (x, y) are drawn.
//! * Constant or empty signals get a padded axis range; non-finite samples are
//!   left out (the line breaks there).
//! * Text uses the embedded DejaVu Sans (`assets/DejaVuSans.ttf`), registered once
//!   as `sans-serif`; no system font is needed.

use anyhow::{anyhow, bail, Context, Result};
use etfc::estimator::EstimatorKind;
use etfc::metrics::Recorder;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

/// At most this many agents (the first ones) are drawn in a figure.
pub const MAX_AGENTS: usize = 12;

/// Time series longer than this are decimated (min/max per bucket) before drawing.
pub const MAX_POINTS: usize = 5000;

/// One estimator's run, as plotted.
#[derive(Debug, Clone, Copy)]
pub struct Run<'a> {
    /// The estimator that ran.
    pub estimator: EstimatorKind,
    /// Its recorded time series.
    pub record: &'a Recorder,
}

/// The agents drawn in the simulation figures and the formation they should reach.
#[derive(Debug, Clone, Copy)]
pub struct Drawn<'a> {
    /// The drawn agents' numbers (0-based), in the order of the records' columns.
    pub agents: &'a [usize],
    /// The number of agents of the run.
    pub total: usize,
    /// The references `r^i` of the drawn agents (rows of ny): the target formation.
    pub references: &'a [Vec<f64>],
    /// Graph edges among the drawn agents, as positions in `agents`.
    pub edges: &'a [(usize, usize)],
    /// The scheduling box Θ = [θ_min, θ_max] (empty: no θ figure).
    pub theta_min: &'a [f64],
    /// Upper corner of Θ (as long as `theta_min`).
    pub theta_max: &'a [f64],
}

impl Drawn<'_> {
    /// The agent of record column `c` (0-based), `c` itself when unknown.
    fn agent(&self, c: usize) -> usize {
        self.agents.get(c).copied().unwrap_or(c)
    }
}

/// The kind of a failed sweep point from its status: `infeasible` (the synthesis
/// found no controller), `diverged` (the closed loop blew up) or `failed`.
pub fn failure_kind(status: etfc::sweep::PointStatus) -> &'static str {
    use etfc::sweep::PointStatus as S;
    match status {
        S::Infeasible => "infeasible",
        S::Diverged => "diverged",
        _ => "failed",
    }
}

/// One point of a sweep for one estimator (None = no result, e.g. an infeasible
/// σ or a diverged run: marked on the x axis and counted in the caption).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepPoint {
    /// The swept value (σ, or the loss probability).
    pub x: f64,
    /// The estimator.
    pub estimator: EstimatorKind,
    /// Total trigger events, `None` without a result.
    pub events: Option<u64>,
    /// Mean ‖η‖₂, `None` without a result.
    pub mean_eta: Option<f64>,
    /// Why there is no result ([`failure_kind`]), `None` when it ran.
    pub failed: Option<&'static str>,
}

/// The x-axis of a sweep figure: what was swept and how it is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepAxis {
    /// File stem: the figure is written to `{stem}.png` and `{stem}.svg`.
    pub stem: &'static str,
    /// Name of the sweep in the caption (`σ sweep`).
    pub title: &'static str,
    /// Axis description (`σ`), also used in the caption (`… vs σ`).
    pub label: &'static str,
    /// What the x values are called in the caption (`σ values`).
    pub values: &'static str,
    /// What a value with a result is called in the caption (`feasible`).
    pub ok: &'static str,
    /// Logarithmic axis (x ≤ 0 is then left out); linear otherwise.
    pub log: bool,
}

impl SweepAxis {
    /// The trigger level σ, log axis: `tradeoff.{png,svg}`.
    pub const SIGMA: SweepAxis = SweepAxis {
        stem: "tradeoff",
        title: "σ sweep",
        label: "σ",
        values: "σ values",
        ok: "feasible",
        log: true,
    };

    /// The message-loss probability, linear axis: `loss.{png,svg}`.
    pub const LOSS: SweepAxis = SweepAxis {
        stem: "loss",
        title: "loss sweep",
        label: "loss probability",
        values: "points",
        ok: "ran",
        log: false,
    };

    /// Tick label of a value on this axis.
    fn tick(&self, v: f64) -> String {
        if self.log {
            fmt_sigma(v)
        } else {
            fmt_linear(v)
        }
    }

    /// Whether `x` can be drawn on this axis.
    fn drawable(&self, x: f64) -> bool {
        x.is_finite() && (!self.log || x > 0.0)
    }
}

// ---------------------------------------------------------------------------
// Fonts, sizes, colours
// ---------------------------------------------------------------------------

const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

const CAPTION_SIZE: u32 = 26;
const PANEL_TITLE_SIZE: u32 = 20;
const AXIS_DESC_SIZE: u32 = 19;
const TICK_SIZE: u32 = 15;
const LEGEND_SIZE: u32 = 17;

/// Width of every figure, pixels.
const WIDTH: u32 = 1200;
/// Height of the ordinary figures, pixels.
const HEIGHT: u32 = 800;
/// Height of one estimator's block in `formation_error`, pixels.
const BLOCK_HEIGHT: u32 = 340;
/// Width of the legend column of `spatial` and `paths`, pixels.
const LEGEND_WIDTH: u32 = 210;

/// Registers the embedded font once; fails if it could not be parsed.
pub(crate) fn ensure_font() -> Result<()> {
    static ONCE: Once = Once::new();
    static OK: AtomicBool = AtomicBool::new(false);
    ONCE.call_once(|| {
        let ok = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok();
        OK.store(ok, Ordering::SeqCst);
    });
    if OK.load(Ordering::SeqCst) {
        Ok(())
    } else {
        bail!("the embedded font assets/DejaVuSans.ttf could not be loaded")
    }
}

/// Agent colours (tab10 and two more).
const AGENT_COLORS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 128),
    RGBColor(128, 0, 0),
];

fn agent_color(i: usize) -> RGBColor {
    AGENT_COLORS[i % AGENT_COLORS.len()]
}

/// The colour of agent `i` (0-based) as RGB bytes, shared with the recordings.
pub fn agent_rgb(i: usize) -> (u8, u8, u8) {
    let c = agent_color(i);
    (c.0, c.1, c.2)
}

fn estimator_color(e: EstimatorKind) -> RGBColor {
    match e {
        EstimatorKind::Zoh => RGBColor(31, 119, 180),
        EstimatorKind::Ole => RGBColor(230, 110, 0),
        EstimatorKind::Cle => RGBColor(34, 139, 34),
    }
}

/// Upper-case legend label of an estimator.
fn label(e: EstimatorKind) -> String {
    e.name().to_uppercase()
}

fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// A tick formatter for a linear f64 axis over `range`: as many decimals as the
/// tick spacing needs, no trailing `.`, and never `-0`.
fn tick_fmt(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let span = (range.end - range.start).abs();
    let step = if span.is_finite() && span > 0.0 {
        span / 10.0
    } else {
        1.0
    };
    let decimals = (-step.log10().floor()).clamp(0.0, 12.0) as usize;
    move |v: &f64| fmt_tick(*v, decimals)
}

/// `v` with `decimals` decimals, trailing zeros and `.` trimmed, `-0` as `0`;
/// large magnitudes in scientific notation.
fn fmt_tick(v: f64, decimals: usize) -> String {
    if v.abs() >= 1e5 {
        return fmt_sigma(v);
    }
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    if s == "-0" {
        s = "0".into();
    }
    s
}

/// A plotters error as an `anyhow` error.
fn pe<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting failed: {e}")
}

fn with_prefix(title: &str, rest: &str) -> String {
    if title.trim().is_empty() {
        rest.to_string()
    } else {
        format!("{title}: {rest}")
    }
}

// ---------------------------------------------------------------------------
// Writing one figure to PNG and SVG
// ---------------------------------------------------------------------------

/// Something drawable on any backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Draws `fig` into `dir/stem.png` and `dir/stem.svg`, appending the paths to `out`.
fn write_figure(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    fig: &impl Figure,
    out: &mut Vec<PathBuf>,
) -> Result<()> {
    let png = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(pe)
            .and_then(|_| fig.draw(&root))
            .and_then(|_| root.present().map_err(pe))
            .with_context(|| format!("writing {}", png.display()))?;
    }
    out.push(png);
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(pe)
            .and_then(|_| fig.draw(&root))
            .and_then(|_| root.present().map_err(pe))
            .with_context(|| format!("writing {}", svg.display()))?;
    }
    out.push(svg);
    Ok(())
}

fn prepare_dir(dir: &Path) -> Result<()> {
    ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

// ---------------------------------------------------------------------------
// Data helpers: ranges, decimation, segments
// ---------------------------------------------------------------------------

/// Running minimum and maximum of the finite values seen.
#[derive(Debug, Clone, Copy)]
struct Bounds {
    lo: f64,
    hi: f64,
}

impl Bounds {
    fn new() -> Self {
        Bounds {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    fn is_empty(&self) -> bool {
        // NaN-safe: an empty bound has lo = +inf > hi = -inf.
        self.lo > self.hi
    }

    /// A drawable range: 5 % padding, or a fixed padding for constant data,
    /// `0..1` when nothing was seen.
    fn padded(&self) -> Range<f64> {
        if self.is_empty() {
            return 0.0..1.0;
        }
        let span = self.hi - self.lo;
        let scale = self.lo.abs().max(self.hi.abs());
        if span <= 1e-9 * scale || span == 0.0 {
            let pad = if scale > 0.0 { 0.1 * scale } else { 1.0 };
            return (self.lo - pad)..(self.hi + pad);
        }
        let pad = 0.05 * span;
        (self.lo - pad)..(self.hi + pad)
    }

    /// Like [`Bounds::padded`] but starting at 0 when all data are non-negative.
    fn padded_from_zero(&self) -> Range<f64> {
        let mut b = *self;
        if b.is_empty() {
            return 0.0..1.0;
        }
        if b.lo >= 0.0 {
            b.lo = 0.0;
            let r = b.padded();
            return 0.0..r.end;
        }
        b.padded()
    }
}

/// The `n` samples `get(0..n)`, reduced to at most about `max` points by keeping,
/// per bucket, the samples with the smallest and the largest finite `y` (in time
/// order). A bucket without finite samples becomes one `NaN` point (a break).
fn decimate(n: usize, max: usize, get: impl Fn(usize) -> (f64, f64)) -> Vec<(f64, f64)> {
    if n <= max {
        return (0..n).map(get).collect();
    }
    let buckets = (max / 2).max(1);
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = ((b + 1) * n / buckets).clamp(lo + 1, n);
        let mut ext: Option<((usize, f64), (usize, f64))> = None;
        for i in lo..hi {
            let y = get(i).1;
            if !y.is_finite() {
                continue;
            }
            ext = Some(match ext {
                None => ((i, y), (i, y)),
                Some((mn, mx)) => (
                    if y < mn.1 { (i, y) } else { mn },
                    if y > mx.1 { (i, y) } else { mx },
                ),
            });
        }
        match ext {
            Some(((a, _), (c, _))) => {
                let (first, second) = if a <= c { (a, c) } else { (c, a) };
                out.push(get(first));
                if second != first {
                    out.push(get(second));
                }
            }
            None => out.push((get(lo).0, f64::NAN)),
        }
    }
    out
}

/// Splits a polyline at non-finite points.
fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Number of agents of a record (0 without positions).
fn agents_of(rec: &Recorder) -> usize {
    if rec.ny == 0 {
        return 0;
    }
    rec.positions.first().map_or(0, |p| p.len() / rec.ny)
}

/// Number of usable samples of a record.
fn steps_of(rec: &Recorder) -> usize {
    rec.t.len()
}

/// Component `c` of agent `a` over time, decimated.
fn position_series(rec: &Recorder, a: usize, c: usize) -> Vec<(f64, f64)> {
    let n = rec.t.len().min(rec.positions.len());
    let idx = a * rec.ny + c;
    decimate(n, MAX_POINTS, |k| {
        (
            rec.t[k],
            rec.positions[k].get(idx).copied().unwrap_or(f64::NAN),
        )
    })
}

/// Agent `a`'s path in the plane (components 0 and 1), decimated by stride.
fn plane_path(rec: &Recorder, a: usize) -> Vec<(f64, f64)> {
    let n = rec.positions.len();
    let stride = n.div_ceil(MAX_POINTS).max(1);
    let (ix, iy) = (a * rec.ny, a * rec.ny + 1);
    let get = |k: usize| {
        let p = &rec.positions[k];
        (
            p.get(ix).copied().unwrap_or(f64::NAN),
            p.get(iy).copied().unwrap_or(f64::NAN),
        )
    };
    let mut out: Vec<(f64, f64)> = (0..n).step_by(stride).map(get).collect();
    if n > 0 && !(n - 1).is_multiple_of(stride) {
        out.push(get(n - 1));
    }
    out
}

/// First and last finite point of a path.
fn endpoints(path: &[(f64, f64)]) -> Option<((f64, f64), (f64, f64))> {
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let first = path.iter().find(finite)?;
    let last = path.iter().rev().find(finite)?;
    Some((*first, *last))
}

// ---------------------------------------------------------------------------
// Styled lines and the legend column
// ---------------------------------------------------------------------------

/// One agent's polyline of one run: `(estimator, agent, points)`.
type AgentLine = (EstimatorKind, usize, Vec<(f64, f64)>);

/// How one sweep panel reads its value out of a point.
type SweepValue = Box<dyn Fn(&SweepPoint) -> Option<f64>>;

type F64Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws a polyline in the estimator's line style and the given colour.
fn draw_styled<DB: DrawingBackend>(
    chart: &mut F64Chart<'_, DB>,
    points: &[(f64, f64)],
    est: EstimatorKind,
    color: RGBColor,
) -> Result<()> {
    for seg in segments(points) {
        match est {
            EstimatorKind::Zoh => {
                chart
                    .draw_series(LineSeries::new(seg, color.mix(0.45).stroke_width(5)))
                    .map_err(pe)?;
            }
            EstimatorKind::Ole => {
                chart
                    .draw_series(std::iter::once(DashedPathElement::new(
                        seg,
                        10,
                        6,
                        color.stroke_width(2),
                    )))
                    .map_err(pe)?;
            }
            EstimatorKind::Cle => {
                chart
                    .draw_series(std::iter::once(DashedPathElement::new(
                        seg,
                        2,
                        4,
                        color.stroke_width(2),
                    )))
                    .map_err(pe)?;
            }
        }
    }
    Ok(())
}

/// One line of the legend column.
enum LegendItem {
    /// A bold-ish heading.
    Header(String),
    /// A solid line in an agent colour.
    Agent(usize),
    /// A sample of the estimator's line style.
    Estimator(EstimatorKind),
    /// Start marker (hollow circle).
    Start,
    /// End marker (filled circle).
    End,
    /// Target formation marker (hollow square).
    Target,
    /// A graph edge (dashed grey).
    Edge,
    /// The scheduling box Θ (shaded, dashed bounds).
    ThetaBox,
    /// A step where some θ lay outside Θ (red tick).
    Outside,
    /// Plain text.
    Note(String),
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[LegendItem],
) -> Result<()> {
    let step = 25;
    let mut y = 30;
    let (x0, x1, xt) = (10, 52, 60);
    for item in items {
        let mid = y + LEGEND_SIZE as i32 / 2;
        match item {
            LegendItem::Header(s) => {
                area.draw(&Text::new(s.clone(), (x0, y), font(LEGEND_SIZE + 1)))
                    .map_err(pe)?;
            }
            LegendItem::Agent(i) => {
                area.draw(&PathElement::new(
                    vec![(x0, mid), (x1, mid)],
                    agent_color(*i).stroke_width(3),
                ))
                .map_err(pe)?;
                area.draw(&Text::new(
                    format!("agent {}", i + 1),
                    (xt, y),
                    font(LEGEND_SIZE),
                ))
                .map_err(pe)?;
            }
            LegendItem::Estimator(e) => {
                let pts = vec![(x0, mid), (x1, mid)];
                let c = RGBColor(40, 40, 40);
                match e {
                    EstimatorKind::Zoh => area
                        .draw(&PathElement::new(pts, c.mix(0.45).stroke_width(5)))
                        .map_err(pe)?,
                    EstimatorKind::Ole => area
                        .draw(&DashedPathElement::new(pts, 10, 6, c.stroke_width(2)))
                        .map_err(pe)?,
                    EstimatorKind::Cle => area
                        .draw(&DashedPathElement::new(pts, 2, 4, c.stroke_width(2)))
                        .map_err(pe)?,
                }
                area.draw(&Text::new(label(*e), (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Start => {
                area.draw(&Circle::new(((x0 + x1) / 2, mid), 6, BLACK.stroke_width(2)))
                    .map_err(pe)?;
                area.draw(&Text::new("start", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::End => {
                area.draw(&Circle::new(((x0 + x1) / 2, mid), 6, BLACK.filled()))
                    .map_err(pe)?;
                area.draw(&Text::new("end", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Target => {
                let c = ((x0 + x1) / 2, mid);
                area.draw(&Rectangle::new(
                    [(c.0 - 7, c.1 - 7), (c.0 + 7, c.1 + 7)],
                    BLACK.stroke_width(2),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("target", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Edge => {
                area.draw(&DashedPathElement::new(
                    vec![(x0, mid), (x1, mid)],
                    6,
                    4,
                    RGBColor(150, 150, 150).stroke_width(1),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("graph edge", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::ThetaBox => {
                area.draw(&Rectangle::new(
                    [(x0, mid - 7), (x1, mid + 7)],
                    RGBColor(60, 160, 90).mix(0.12).filled(),
                ))
                .map_err(pe)?;
                area.draw(&DashedPathElement::new(
                    vec![(x0, mid - 7), (x1, mid - 7)],
                    6,
                    4,
                    RGBColor(40, 120, 60).stroke_width(2),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("Θ (box)", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Outside => {
                let c = (x0 + x1) / 2;
                area.draw(&PathElement::new(
                    vec![(c, mid - 8), (c, mid + 8)],
                    RED.stroke_width(2),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("some θ ∉ Θ", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Note(s) => {
                area.draw(&Text::new(s.clone(), (x0, y), font(LEGEND_SIZE - 2)))
                    .map_err(pe)?;
            }
        }
        y += step;
        if matches!(item, LegendItem::Header(_)) {
            y += 2;
        }
    }
    Ok(())
}

/// Legend items shared by `spatial` and `paths`.
fn agent_legend(info: &SimInfo, runs: &[Run<'_>], styles: bool) -> Vec<LegendItem> {
    let mut items = vec![LegendItem::Header("Agents".into())];
    items.extend(
        (0..info.shown).map(|c| LegendItem::Agent(info.drawn_agents.get(c).copied().unwrap_or(c))),
    );
    if info.shown < info.total_agents {
        items.push(LegendItem::Note(format!(
            "({} of {}, spread",
            info.shown, info.total_agents
        )));
        items.push(LegendItem::Note("over the formation)".into()));
    }
    if info.shown == 0 {
        items.push(LegendItem::Note("(no agents)".into()));
    }
    if styles {
        items.push(LegendItem::Header("Estimators".into()));
        let mut kinds: Vec<EstimatorKind> = runs.iter().map(|r| r.estimator).collect();
        kinds.sort();
        kinds.dedup();
        items.extend(kinds.into_iter().map(LegendItem::Estimator));
    }
    items
}

// ---------------------------------------------------------------------------
// Simulation figures
// ---------------------------------------------------------------------------

/// Facts shared by the simulation figures.
struct SimInfo {
    ny: usize,
    /// Number of agents of the run.
    total_agents: usize,
    /// Record columns drawn.
    shown: usize,
    /// The agent (0-based) of each drawn column.
    drawn_agents: Vec<usize>,
    /// Time range over all runs.
    t_range: Range<f64>,
}

impl SimInfo {
    fn new(runs: &[Run<'_>], drawn: &Drawn<'_>) -> Result<Self> {
        let ny = runs[0].record.ny;
        if let Some(r) = runs.iter().find(|r| r.record.ny != ny) {
            bail!(
                "runs disagree on the output dimension ({} has ny = {}, {} has ny = {ny})",
                label(r.estimator),
                r.record.ny,
                label(runs[0].estimator)
            );
        }
        let columns = runs.iter().map(|r| agents_of(r.record)).max().unwrap_or(0);
        let mut tb = Bounds::new();
        for r in runs {
            if let (Some(a), Some(b)) = (r.record.t.first(), r.record.t.last()) {
                tb.add(*a);
                tb.add(*b);
            }
        }
        let t_range = if !tb.is_empty() && tb.hi > tb.lo {
            tb.lo..tb.hi
        } else {
            tb.padded()
        };
        let shown = columns.min(MAX_AGENTS);
        Ok(SimInfo {
            ny,
            total_agents: drawn.total.max(columns),
            shown,
            drawn_agents: (0..shown).map(|c| drawn.agent(c)).collect(),
            t_range,
        })
    }

    /// Caption suffix when agents are left out: which ones are drawn.
    fn agents_note(&self) -> String {
        if self.shown < self.total_agents {
            format!(
                " — agents {}",
                crate::select::describe(&self.drawn_agents, self.total_agents)
            )
        } else {
            String::new()
        }
    }
}

/// Mesh styling shared by every panel.
fn style_mesh<DB: DrawingBackend, X: Ranged, Y: Ranged>(
    m: &mut plotters::chart::MeshStyle<'_, '_, X, Y, DB>,
) {
    m.label_style(font(TICK_SIZE))
        .axis_desc_style(font(AXIS_DESC_SIZE))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210));
}

struct Spatial<'r, 'a> {
    caption: String,
    runs: &'r [Run<'a>],
    info: &'r SimInfo,
}

impl Figure for Spatial<'_, '_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        let (w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        let comps: Vec<(usize, &str)> = if self.info.ny >= 2 {
            vec![(0, "x [m]"), (1, "y [m]")]
        } else {
            vec![(0, "p [m]")]
        };
        // One column per estimator, one row per component; shared y per row.
        let cols = self.runs.len().max(1);
        let panels = plot.split_evenly((comps.len(), cols));
        for (row, &(c, desc)) in comps.iter().enumerate() {
            let mut series = Vec::new();
            let mut yb = Bounds::new();
            for run in self.runs {
                let n = agents_of(run.record).min(self.info.shown);
                let lines: Vec<(usize, Vec<(f64, f64)>)> = (0..n)
                    .map(|a| (a, position_series(run.record, a, c)))
                    .collect();
                lines.iter().flat_map(|l| &l.1).for_each(|p| yb.add(p.1));
                series.push(lines);
            }
            let yr = yb.padded();
            for (col, (run, lines)) in self.runs.iter().zip(&series).enumerate() {
                let panel = &panels[row * cols + col];
                let mut b = ChartBuilder::on(panel);
                b.margin_left(8)
                    .margin_right(24)
                    .margin_top(6)
                    .margin_bottom(4)
                    .x_label_area_size(45)
                    .y_label_area_size(if col == 0 { 70 } else { 45 });
                if row == 0 {
                    b.caption(label(run.estimator), font(PANEL_TITLE_SIZE));
                }
                let mut chart = b
                    .build_cartesian_2d(self.info.t_range.clone(), yr.clone())
                    .map_err(pe)?;
                let (tf, yf) = (tick_fmt(&self.info.t_range), tick_fmt(&yr));
                let mut mesh = chart.configure_mesh();
                mesh.x_desc("t [s]")
                    .x_labels(6)
                    .y_labels(8)
                    .x_label_formatter(&tf)
                    .y_label_formatter(&yf);
                if col == 0 {
                    mesh.y_desc(desc);
                }
                style_mesh(&mut mesh);
                mesh.draw().map_err(pe)?;
                for (a, s) in lines {
                    let color = agent_color(self.info.drawn_agents[*a]);
                    for seg in segments(s) {
                        chart
                            .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                            .map_err(pe)?;
                    }
                }
            }
        }
        let items = agent_legend(self.info, self.runs, false);
        draw_legend(&legend, &items)
    }
}

struct FormationError<'r, 'a> {
    caption: String,
    runs: &'r [Run<'a>],
    info: &'r SimInfo,
}

impl Figure for FormationError<'_, '_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        // Shared y ranges so the estimators compare at a glance.
        let mut eb = Bounds::new();
        let mut max_msgs = 0u32;
        let mut prepared = Vec::new();
        for run in self.runs {
            let rec = run.record;
            let n = steps_of(rec).min(rec.eta_norm.len());
            let eta = decimate(n, MAX_POINTS, |k| (rec.t[k], rec.eta_norm[k]));
            eta.iter().for_each(|p| eb.add(p.1));
            let nm = rec.t.len().min(rec.messages.len());
            let stems = stems_of(&rec.t[..nm], &rec.messages[..nm]);
            max_msgs = max_msgs.max(stems.iter().map(|s| s.1).max().unwrap_or(0));
            let events: u64 = rec.messages.iter().map(|&m| u64::from(m)).sum();
            let finite: Vec<f64> = rec
                .eta_norm
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            let mean = if finite.is_empty() {
                f64::NAN
            } else {
                finite.iter().sum::<f64>() / finite.len() as f64
            };
            prepared.push((run, eta, stems, events, mean));
        }
        let eta_range = eb.padded_from_zero();
        let stem_top = i64::from(max_msgs.max(1)) + 1;
        let shown = self.info.shown;
        let blocks = body.split_evenly((prepared.len().max(1), 1));
        for ((run, eta, stems, events, mean), block) in prepared.iter().zip(blocks.iter()) {
            let est = run.estimator;
            let color = estimator_color(est);
            let (_, h) = block.dim_in_pixel();
            let h = f64::from(h);
            let (top, rest) = block.split_vertically((h * 0.45) as u32);
            let (mid, bottom) = rest.split_vertically((h * 0.22) as u32);
            let mean_txt = if mean.is_finite() {
                format!(", mean ‖η‖₂ = {mean:.4}")
            } else {
                String::new()
            };
            // ‖η‖ (no x tick labels: the panels below carry the time axis).
            let mut chart = ChartBuilder::on(&top)
                .caption(
                    format!("{} — {events} trigger events{mean_txt}", label(est)),
                    font(PANEL_TITLE_SIZE),
                )
                .margin_left(12)
                .margin_right(30)
                .margin_top(4)
                .x_label_area_size(6)
                .y_label_area_size(75)
                .build_cartesian_2d(self.info.t_range.clone(), eta_range.clone())
                .map_err(pe)?;
            let yf = tick_fmt(&eta_range);
            let none = |_: &f64| String::new();
            let mut mesh = chart.configure_mesh();
            mesh.y_desc("‖η‖₂")
                .y_labels(5)
                .x_label_formatter(&none)
                .y_label_formatter(&yf);
            style_mesh(&mut mesh);
            mesh.draw().map_err(pe)?;
            for seg in segments(eta) {
                chart
                    .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                    .map_err(pe)?;
            }
            // Messages per step (whole network).
            let mut sc = ChartBuilder::on(&mid)
                .margin_left(12)
                .margin_right(30)
                .margin_top(8)
                .x_label_area_size(6)
                .y_label_area_size(75)
                .build_cartesian_2d(self.info.t_range.clone(), 0i64..stem_top)
                .map_err(pe)?;
            let int = |v: &i64| v.to_string();
            let mut mesh = sc.configure_mesh();
            mesh.y_desc("msgs")
                .y_labels(3)
                .x_label_formatter(&none)
                .y_label_formatter(&int);
            style_mesh(&mut mesh);
            mesh.draw().map_err(pe)?;
            sc.draw_series(stems.iter().map(|&(t, m)| {
                PathElement::new(vec![(t, 0i64), (t, i64::from(m))], color.stroke_width(1))
            }))
            .map_err(pe)?;
            // Event raster: who sent when (drawn agents, top = first).
            let rows = shown.max(1) as f64;
            let mut rc = ChartBuilder::on(&bottom)
                .margin_left(12)
                .margin_right(30)
                .margin_top(8)
                .margin_bottom(4)
                .x_label_area_size(40)
                .y_label_area_size(75)
                .build_cartesian_2d(self.info.t_range.clone(), 0.0..rows)
                .map_err(pe)?;
            let ids = self.info.drawn_agents.clone();
            let agent_tick = move |v: &f64| {
                let r = (rows - v - 0.5).round();
                if (rows - v - 0.5 - r).abs() < 1e-6 && r >= 0.0 && (r as usize) < ids.len() {
                    format!("{}", ids[r as usize] + 1)
                } else {
                    String::new()
                }
            };
            let tf = tick_fmt(&self.info.t_range);
            let mut mesh = rc.configure_mesh();
            mesh.x_desc("t [s]")
                .y_desc("agent")
                .x_labels(8)
                .y_labels(shown.min(12) * 2 + 1)
                .x_label_formatter(&tf)
                .y_label_formatter(&agent_tick)
                .disable_y_mesh();
            style_mesh(&mut mesh);
            mesh.draw().map_err(pe)?;
            let rec = run.record;
            let nk = rec.t.len().min(rec.sent.len());
            let mut marks = Vec::new();
            for k in 0..nk {
                for (c, &sent) in rec.sent[k].iter().enumerate().take(shown) {
                    if sent && rec.t[k].is_finite() {
                        let y0 = rows - c as f64 - 0.9;
                        marks.push((rec.t[k], y0, y0 + 0.8, c));
                    }
                }
            }
            rc.draw_series(marks.into_iter().map(|(t, a, b, c)| {
                PathElement::new(
                    vec![(t, a), (t, b)],
                    agent_color(self.info.drawn_agents[c]).stroke_width(1),
                )
            }))
            .map_err(pe)?;
        }
        Ok(())
    }
}

/// Steps with trigger events as `(t, count)`; over [`MAX_POINTS`] steps the
/// maximum of each bucket is kept.
fn stems_of(t: &[f64], messages: &[u32]) -> Vec<(f64, u32)> {
    let n = t.len().min(messages.len());
    let buckets = if n > MAX_POINTS { MAX_POINTS } else { n };
    let mut out = Vec::new();
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = ((b + 1) * n / buckets).clamp(lo + 1, n);
        let best = (lo..hi).max_by_key(|&k| messages[k]).unwrap_or(lo);
        if messages[best] > 0 && t[best].is_finite() {
            out.push((t[best], messages[best]));
        }
    }
    out
}

struct Paths<'r, 'a> {
    caption: String,
    runs: &'r [Run<'a>],
    info: &'r SimInfo,
    drawn: &'r Drawn<'a>,
}

impl Paths<'_, '_> {
    /// The target formation of a run: the references of the drawn agents moved
    /// to the centroid of their final positions (the formation is defined up to
    /// a common offset).
    fn targets(&self, rec: &Recorder) -> Option<Vec<(f64, f64)>> {
        let n = agents_of(rec).min(self.info.shown);
        let last = rec.positions.last()?;
        let refs = self.drawn.references;
        if n == 0 || refs.len() < n || refs.iter().take(n).any(|r| r.len() < 2) {
            return None;
        }
        let (mut px, mut py, mut rx, mut ry) = (0.0, 0.0, 0.0, 0.0);
        for a in 0..n {
            px += last[a * rec.ny];
            py += last[a * rec.ny + 1];
            rx += refs[a][0];
            ry += refs[a][1];
        }
        let (dx, dy) = ((px - rx) / n as f64, (py - ry) / n as f64);
        let t: Vec<(f64, f64)> = (0..n).map(|a| (refs[a][0] + dx, refs[a][1] + dy)).collect();
        t.iter()
            .all(|p| p.0.is_finite() && p.1.is_finite())
            .then_some(t)
    }
}

impl Figure for Paths<'_, '_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        let (w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        let mut lines: Vec<AgentLine> = Vec::new();
        let (mut xb, mut yb) = (Bounds::new(), Bounds::new());
        let mut targets = Vec::new();
        for run in self.runs {
            let n = agents_of(run.record).min(self.info.shown);
            for a in 0..n {
                let p = plane_path(run.record, a);
                for q in &p {
                    if q.0.is_finite() && q.1.is_finite() {
                        xb.add(q.0);
                        yb.add(q.1);
                    }
                }
                lines.push((run.estimator, a, p));
            }
            if let Some(t) = self.targets(run.record) {
                for q in &t {
                    xb.add(q.0);
                    yb.add(q.1);
                }
                targets.push((run.estimator, t));
            }
        }
        // Equal aspect: widen the tighter range to the pixel ratio of the plot area.
        const MARGIN: u32 = 15;
        const XLAB: u32 = 50;
        const YLAB: u32 = 75;
        let (pw, ph) = plot.dim_in_pixel();
        let pw = f64::from(pw.saturating_sub(2 * MARGIN + YLAB + 15).max(1));
        let ph = f64::from(ph.saturating_sub(2 * MARGIN + XLAB).max(1));
        let (xr, yr) = (xb.padded(), yb.padded());
        let (sx, sy) = (xr.end - xr.start, yr.end - yr.start);
        let scale = (sx / pw).max(sy / ph);
        let (cx, cy) = ((xr.start + xr.end) / 2.0, (yr.start + yr.end) / 2.0);
        let (hx, hy) = (scale * pw / 2.0, scale * ph / 2.0);
        let (xr, yr) = ((cx - hx)..(cx + hx), (cy - hy)..(cy + hy));
        let mut chart = ChartBuilder::on(&plot)
            .margin(MARGIN)
            .margin_right(MARGIN + 15)
            .x_label_area_size(XLAB)
            .y_label_area_size(YLAB)
            .build_cartesian_2d(xr.clone(), yr.clone())
            .map_err(pe)?;
        let (xf, yf) = (tick_fmt(&xr), tick_fmt(&yr));
        let mut mesh = chart.configure_mesh();
        mesh.x_desc("x [m]")
            .y_desc("y [m]")
            .x_label_formatter(&xf)
            .y_label_formatter(&yf);
        style_mesh(&mut mesh);
        mesh.draw().map_err(pe)?;
        // The graph among the drawn agents, on the first run's target formation.
        if let Some((_, t)) = targets.first() {
            for &(a, b) in self.drawn.edges {
                if a < t.len() && b < t.len() {
                    chart
                        .draw_series(std::iter::once(DashedPathElement::new(
                            vec![t[a], t[b]],
                            6,
                            4,
                            RGBColor(150, 150, 150).stroke_width(1),
                        )))
                        .map_err(pe)?;
                }
            }
        }
        let mut order: Vec<&AgentLine> = lines.iter().collect();
        order.sort_by_key(|l| l.0);
        for (est, a, p) in &order {
            draw_styled(&mut chart, p, *est, agent_color(self.info.drawn_agents[*a]))?;
        }
        for (_, a, p) in &order {
            if let Some((s, e)) = endpoints(p) {
                let c = agent_color(self.info.drawn_agents[*a]);
                chart
                    .draw_series([
                        Circle::new(s, 7, c.stroke_width(2)),
                        Circle::new(e, 6, c.filled()),
                    ])
                    .map_err(pe)?;
            }
        }
        for (_, t) in &targets {
            chart
                .draw_series(t.iter().enumerate().map(|(a, &q)| {
                    let c = agent_color(self.info.drawn_agents[a]);
                    EmptyElement::at(q) + Rectangle::new([(-9, -9), (9, 9)], c.stroke_width(2))
                }))
                .map_err(pe)?;
        }
        let mut items = agent_legend(self.info, self.runs, true);
        items.push(LegendItem::Header("Markers".into()));
        items.push(LegendItem::Start);
        items.push(LegendItem::End);
        if !targets.is_empty() {
            items.push(LegendItem::Target);
            if !self.drawn.edges.is_empty() {
                items.push(LegendItem::Edge);
            }
        }
        draw_legend(&legend, &items)
    }
}

/// Writes the figures of a simulation into `dir` as PNG and SVG; returns the paths written.
///
/// Files (each as `.png` and `.svg`):
///
/// * `spatial`: paper Fig. 4, world x and y of every drawn agent over time, one
///   column of panels per estimator (one row `p [m]` when `ny == 1`), agents by
///   colour, y ranges shared along a row; legend column on the right.
/// * `formation_error`: paper Fig. 5, one block per run: ‖η_k‖₂ over time, the
///   messages per step as stems, and an event raster (a tick per message of every
///   drawn agent); the block title names the estimator, its total events and its
///   mean ‖η‖₂. The y ranges are shared between blocks. The figure is 60 px +
///   340 px per run high (at least 800 px).
/// * `paths`: the agents' paths in the plane (x vs y, equal aspect), start marked
///   by a hollow circle and end by a filled one, estimators by line style; the
///   target formation (the references moved to the agents' final centroid) as
///   squares and the graph's edges among the drawn agents as dashed lines. Not
///   written when `ny == 1`.
///
/// The record columns are the agents `drawn.agents` (at most [`MAX_AGENTS`] are
/// drawn); the caption names them when some are left out. Series longer than
/// [`MAX_POINTS`] samples are decimated. `title` is a short caption prefix (e.g.
/// "paper scenario"). Fails when `runs` is empty, the runs disagree on `ny`, the
/// directory cannot be created or a file cannot be written.
pub fn write_simulation_figures(
    dir: &Path,
    title: &str,
    runs: &[Run<'_>],
    drawn: &Drawn<'_>,
) -> Result<Vec<PathBuf>> {
    if runs.is_empty() {
        bail!("no runs to plot");
    }
    prepare_dir(dir)?;
    let info = SimInfo::new(runs, drawn)?;
    let names: Vec<String> = runs.iter().map(|r| label(r.estimator)).collect();
    let names = names.join(", ");
    let note = info.agents_note();
    let mut out = Vec::new();

    let spatial = Spatial {
        caption: with_prefix(title, &format!("spatial response, {names}{note}")),
        runs,
        info: &info,
    };
    write_figure(dir, "spatial", (WIDTH, HEIGHT), &spatial, &mut out)?;

    let fe = FormationError {
        caption: with_prefix(
            title,
            &format!("formation error ‖η‖₂ (network), messages per step, events{note}"),
        ),
        runs,
        info: &info,
    };
    let fe_height = (60 + BLOCK_HEIGHT * runs.len() as u32).max(HEIGHT);
    write_figure(dir, "formation_error", (WIDTH, fe_height), &fe, &mut out)?;

    if info.ny >= 2 {
        let paths = Paths {
            caption: with_prefix(title, &format!("paths in the plane, {names}{note}")),
            runs,
            info: &info,
            drawn,
        };
        write_figure(dir, "paths", (WIDTH, HEIGHT), &paths, &mut out)?;
    }

    let nt = drawn.theta_min.len().min(drawn.theta_max.len());
    let has_theta = runs
        .iter()
        .any(|r| r.record.theta.iter().any(|th| !th.is_empty()));
    if nt > 0 && has_theta {
        let theta = Theta {
            caption: with_prefix(title, &format!("scheduling θ(t) against Θ, {names}{note}")),
            runs,
            info: &info,
            drawn,
            nt,
        };
        let height = (60 + 300 * nt as u32).max(HEIGHT);
        write_figure(dir, "theta", (WIDTH, height), &theta, &mut out)?;
    }
    Ok(out)
}

/// θ_j(t) of the drawn agents, one row per scheduling coordinate and one column
/// per estimator, with the box [θ_min, θ_max] shaded and, along the bottom, the
/// steps where some agent's θ (of all N) lay outside Θ.
struct Theta<'r, 'a> {
    caption: String,
    runs: &'r [Run<'a>],
    info: &'r SimInfo,
    drawn: &'r Drawn<'a>,
    nt: usize,
}

/// Coordinate `j` of column `a`'s θ over time (`nt` per agent), decimated.
fn theta_series(rec: &Recorder, a: usize, j: usize, nt: usize) -> Vec<(f64, f64)> {
    let n = rec.t.len().min(rec.theta.len());
    let idx = a * nt + j;
    decimate(n, MAX_POINTS, |k| {
        (rec.t[k], rec.theta[k].get(idx).copied().unwrap_or(f64::NAN))
    })
}

/// The times of the samples where some θ lay outside Θ, at most one per
/// [`MAX_POINTS`]-th of the run.
fn outside_times(rec: &Recorder) -> Vec<f64> {
    let n = rec.t.len().min(rec.outside_theta.len());
    let buckets = n.min(MAX_POINTS);
    (0..buckets)
        .filter_map(|b| {
            let (lo, hi) = (
                b * n / buckets,
                ((b + 1) * n / buckets).max(b * n / buckets + 1),
            );
            (lo..hi.min(n))
                .find(|&k| rec.outside_theta[k])
                .map(|k| rec.t[k])
        })
        .filter(|t| t.is_finite())
        .collect()
}

impl Figure for Theta<'_, '_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        let (w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        let cols = self.runs.len().max(1);
        let panels = plot.split_evenly((self.nt, cols));
        for j in 0..self.nt {
            let (lo, hi) = (self.drawn.theta_min[j], self.drawn.theta_max[j]);
            let mut series = Vec::new();
            let mut yb = Bounds::new();
            yb.add(lo);
            yb.add(hi);
            for run in self.runs {
                let n = agents_of(run.record).min(self.info.shown);
                let lines: Vec<(usize, Vec<(f64, f64)>)> = (0..n)
                    .map(|a| (a, theta_series(run.record, a, j, self.nt)))
                    .collect();
                lines.iter().flat_map(|l| &l.1).for_each(|p| yb.add(p.1));
                series.push(lines);
            }
            let yr = yb.padded();
            let rug = 0.04 * (yr.end - yr.start);
            for (col, (run, lines)) in self.runs.iter().zip(&series).enumerate() {
                let outside = outside_times(run.record);
                let steps_out = run.record.outside_theta.iter().filter(|o| **o).count();
                let panel = &panels[j * cols + col];
                let mut b = ChartBuilder::on(panel);
                b.margin_left(8)
                    .margin_right(24)
                    .margin_top(6)
                    .margin_bottom(4)
                    .x_label_area_size(45)
                    .y_label_area_size(if col == 0 { 70 } else { 45 })
                    .caption(
                        format!("{} — {steps_out} samples with θ ∉ Θ", label(run.estimator)),
                        font(PANEL_TITLE_SIZE),
                    );
                let mut chart = b
                    .build_cartesian_2d(self.info.t_range.clone(), yr.clone())
                    .map_err(pe)?;
                let (tf, yf) = (tick_fmt(&self.info.t_range), tick_fmt(&yr));
                let mut mesh = chart.configure_mesh();
                mesh.x_desc("t [s]")
                    .x_labels(6)
                    .y_labels(8)
                    .x_label_formatter(&tf)
                    .y_label_formatter(&yf);
                if col == 0 {
                    mesh.y_desc(format!("θ{} ", j + 1));
                }
                style_mesh(&mut mesh);
                mesh.draw().map_err(pe)?;
                let (t0, t1) = (self.info.t_range.start, self.info.t_range.end);
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(t0, lo), (t1, hi)],
                        RGBColor(60, 160, 90).mix(0.12).filled(),
                    )))
                    .map_err(pe)?;
                for bound in [lo, hi] {
                    chart
                        .draw_series(std::iter::once(DashedPathElement::new(
                            vec![(t0, bound), (t1, bound)],
                            6,
                            4,
                            RGBColor(40, 120, 60).stroke_width(2),
                        )))
                        .map_err(pe)?;
                }
                for (a, s) in lines {
                    let color = agent_color(self.info.drawn_agents[*a]);
                    for seg in segments(s) {
                        chart
                            .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                            .map_err(pe)?;
                    }
                }
                chart
                    .draw_series(outside.iter().map(|&t| {
                        PathElement::new(
                            vec![(t, yr.start), (t, yr.start + rug)],
                            RED.stroke_width(1),
                        )
                    }))
                    .map_err(pe)?;
            }
        }
        let mut items = agent_legend(self.info, self.runs, false);
        items.push(LegendItem::Header("Scheduling".into()));
        items.push(LegendItem::ThetaBox);
        items.push(LegendItem::Outside);
        draw_legend(&legend, &items)
    }
}

// ---------------------------------------------------------------------------
// Sweep figure
// ---------------------------------------------------------------------------

/// Compact tick label for a log axis (σ): `1e-3`, `2.5e-4`.
fn fmt_sigma(v: f64) -> String {
    let s = format!("{v:.2e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let m = if m.contains('.') {
                m.trim_end_matches('0').trim_end_matches('.')
            } else {
                m
            };
            format!("{m}e{e}")
        }
        None => s,
    }
}

/// Compact tick label for a linear axis: `0`, `0.25`, `1e-4` for tiny steps.
fn fmt_linear(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    if v.abs() < 1e-3 || v.abs() >= 1e6 {
        return fmt_sigma(v);
    }
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

struct Tradeoff<'p> {
    points: &'p [SweepPoint],
    axis: SweepAxis,
}

impl Tradeoff<'_> {
    /// Per estimator (sorted), the `(x, value)` segments between points without a
    /// result, sorted by x; x that the axis cannot draw are left out.
    #[allow(clippy::type_complexity)]
    fn series(
        &self,
        value: impl Fn(&SweepPoint) -> Option<f64>,
    ) -> Vec<(EstimatorKind, Vec<Vec<(f64, f64)>>)> {
        let mut kinds: Vec<EstimatorKind> = self.points.iter().map(|p| p.estimator).collect();
        kinds.sort();
        kinds.dedup();
        kinds
            .into_iter()
            .map(|k| {
                let mut pts: Vec<&SweepPoint> = self
                    .points
                    .iter()
                    .filter(|p| p.estimator == k && self.axis.drawable(p.x))
                    .collect();
                pts.sort_by(|a, b| a.x.total_cmp(&b.x));
                let line: Vec<(f64, f64)> = pts
                    .iter()
                    .map(|p| (p.x, value(p).unwrap_or(f64::NAN)))
                    .collect();
                (k, segments(&line))
            })
            .collect()
    }

    /// The x range: padded by a factor on a log axis, by 5 % on a linear one.
    fn x_range(&self) -> Range<f64> {
        let mut b = Bounds::new();
        for p in self.points {
            if self.axis.drawable(p.x) {
                b.add(p.x);
            }
        }
        if !self.axis.log {
            return b.padded();
        }
        if b.is_empty() {
            1e-4..1e-2
        } else if b.hi / b.lo < 1.0 + 1e-9 {
            (b.lo / 2.0)..(b.hi * 2.0)
        } else {
            let f = (b.hi / b.lo).powf(0.04);
            (b.lo / f)..(b.hi * f)
        }
    }
}

impl Figure for Tradeoff<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        // Count x values, not (x, estimator) pairs.
        let mut all: Vec<f64> = self.points.iter().map(|p| p.x).collect();
        all.sort_by(|a, b| a.total_cmp(b));
        all.dedup();
        // x values where every estimator has a result.
        let failed = |p: &SweepPoint| p.events.is_none() && p.mean_eta.is_none();
        let complete = all
            .iter()
            .filter(|&&x| !self.points.iter().any(|p| p.x == x && failed(p)))
            .count();
        let total = all.len();
        let ax = self.axis;
        let caption = format!("{}: trigger events and mean ‖η‖₂ vs {}", ax.title, ax.label);
        let body = root.titled(&caption, font(CAPTION_SIZE)).map_err(pe)?;
        // Second line: how many points ran, and which did not, per estimator.
        let mut kinds: Vec<EstimatorKind> = self.points.iter().map(|p| p.estimator).collect();
        kinds.sort();
        kinds.dedup();
        let mut missing = Vec::new();
        for k in &kinds {
            let mut by: Vec<(&str, usize)> = Vec::new();
            for p in self
                .points
                .iter()
                .filter(|p| p.estimator == *k && failed(p))
            {
                let why = p.failed.unwrap_or("no result");
                match by.iter_mut().find(|b| b.0 == why) {
                    Some(b) => b.1 += 1,
                    None => by.push((why, 1)),
                }
            }
            if !by.is_empty() {
                let parts: Vec<String> = by.iter().map(|(w, c)| format!("{c} {w}")).collect();
                missing.push(format!("{} {}", label(*k), parts.join(", ")));
            }
        }
        let mut counts = format!(
            "{complete} of {total} {} {} for every estimator",
            ax.values, ax.ok
        );
        if !missing.is_empty() {
            counts.push_str(&format!(
                "; without a result (× on the axis): {}",
                missing.join("; ")
            ));
        }
        let (bw, _) = body.dim_in_pixel();
        let (line, body) = body.split_vertically(30);
        line.draw(&Text::new(
            counts,
            (bw as i32 / 2, 4),
            font(LEGEND_SIZE).pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            )),
        ))
        .map_err(pe)?;
        let panels = body.split_evenly((1, 2));
        let xr = self.x_range();
        let specs: [(&str, SweepValue, SeriesLabelPosition); 2] = [
            (
                "trigger events",
                Box::new(|p: &SweepPoint| p.events.map(|e| e as f64)),
                SeriesLabelPosition::UpperRight,
            ),
            (
                "mean ‖η‖₂",
                Box::new(|p: &SweepPoint| p.mean_eta),
                SeriesLabelPosition::UpperLeft,
            ),
        ];
        for ((desc, value, pos), panel) in specs.iter().zip(panels.iter()) {
            let series = self.series(value);
            let mut yb = Bounds::new();
            for (_, segs) in &series {
                segs.iter().flatten().for_each(|p| yb.add(p.1));
            }
            let yr = yb.padded_from_zero();
            let legend = legend_position(&series, pos, &xr, &yr, ax.log);
            let mut builder = ChartBuilder::on(panel);
            builder
                .margin(15)
                .x_label_area_size(50)
                .y_label_area_size(80);
            let mut failures: Vec<(EstimatorKind, f64)> = self
                .points
                .iter()
                .filter(|p| failed(p) && ax.drawable(p.x))
                .map(|p| (p.estimator, p.x))
                .collect();
            failures.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            let panel = TradeoffPanel {
                axis: ax,
                desc,
                series: &series,
                legend,
                failures: &failures,
                y0: yr.start,
            };
            if ax.log {
                let chart = builder
                    .build_cartesian_2d(xr.clone().log_scale(), yr)
                    .map_err(pe)?;
                panel.draw(chart)?;
            } else {
                let chart = builder.build_cartesian_2d(xr.clone(), yr).map_err(pe)?;
                panel.draw(chart)?;
            }
        }
        Ok(())
    }
}

/// Where the legend of a sweep panel goes: `preferred` unless the lines or
/// markers cross its box there, else the candidate place (corners, then the
/// middles of the sides) that the fewest samples of the lines fall into.
#[allow(clippy::type_complexity)]
fn legend_position(
    series: &[(EstimatorKind, Vec<Vec<(f64, f64)>>)],
    preferred: &SeriesLabelPosition,
    xr: &Range<f64>,
    yr: &Range<f64>,
    log: bool,
) -> SeriesLabelPosition {
    use SeriesLabelPosition::*;
    // The line samples in plot coordinates, 0..1 on both axes.
    let fx = |x: f64| {
        if log {
            (x.ln() - xr.start.ln()) / (xr.end.ln() - xr.start.ln())
        } else {
            (x - xr.start) / (xr.end - xr.start)
        }
    };
    let fy = |y: f64| (y - yr.start) / (yr.end - yr.start);
    let mut samples = Vec::new();
    for seg in series.iter().flat_map(|(_, segs)| segs) {
        let pts: Vec<(f64, f64)> = seg.iter().map(|&(x, y)| (fx(x), fy(y))).collect();
        samples.extend(pts.iter().copied());
        for w in pts.windows(2) {
            for i in 1..16 {
                let t = i as f64 / 16.0;
                samples.push((
                    w[0].0 + t * (w[1].0 - w[0].0),
                    w[0].1 + t * (w[1].1 - w[0].1),
                ));
            }
        }
    }
    // The legend box (with a margin) as a fraction of the plot: about 110 px of
    // 490 wide, 25 px per line of 680 high.
    let (w, h) = (0.25, 0.05 + 0.04 * series.len() as f64);
    let hits = |p: &SeriesLabelPosition| {
        let x0 = match p {
            UpperLeft | MiddleLeft | LowerLeft => 0.0,
            UpperRight | MiddleRight | LowerRight => 1.0 - w,
            _ => 0.5 - w / 2.0,
        };
        let y0 = match p {
            UpperLeft | UpperMiddle | UpperRight => 1.0 - h,
            LowerLeft | LowerMiddle | LowerRight => 0.0,
            _ => 0.5 - h / 2.0,
        };
        let (xs, ys) = (x0..x0 + w, y0..y0 + h);
        samples
            .iter()
            .filter(|(x, y)| xs.contains(x) && ys.contains(y))
            .count()
    };
    let candidates = [
        preferred.clone(),
        UpperRight,
        UpperLeft,
        LowerRight,
        LowerLeft,
        MiddleRight,
        MiddleLeft,
        UpperMiddle,
        LowerMiddle,
    ];
    let mut best = (usize::MAX, preferred.clone());
    for c in candidates {
        let n = hits(&c);
        if n < best.0 {
            best = (n, c);
        }
        if best.0 == 0 {
            break;
        }
    }
    best.1
}

/// One panel of a sweep figure: the mesh, one line with markers per estimator
/// and the legend, on a log or a linear x coordinate.
struct TradeoffPanel<'s> {
    axis: SweepAxis,
    desc: &'s str,
    #[allow(clippy::type_complexity)]
    series: &'s [(EstimatorKind, Vec<Vec<(f64, f64)>>)],
    legend: SeriesLabelPosition,
    /// Points without a result: `(estimator, x)`, marked × on the x axis.
    failures: &'s [(EstimatorKind, f64)],
    /// The bottom of the y range (where the × marks go).
    y0: f64,
}

impl TradeoffPanel<'_> {
    fn draw<'a, DB, X>(
        &self,
        mut chart: ChartContext<'a, DB, Cartesian2d<X, RangedCoordf64>>,
    ) -> Result<()>
    where
        DB: DrawingBackend + 'a,
        X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let int_fmt = |v: &f64| fmt_tick(*v, 0);
        let tick = |v: &f64| self.axis.tick(*v);
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(self.axis.label)
            .y_desc(self.desc)
            .x_label_formatter(&tick)
            .label_style(font(TICK_SIZE))
            .axis_desc_style(font(AXIS_DESC_SIZE))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210));
        if self.desc == "trigger events" {
            mesh.y_label_formatter(&int_fmt);
        }
        mesh.draw().map_err(pe)?;
        for (k, segs) in self.series {
            let color = estimator_color(*k);
            let style = color.stroke_width(2);
            chart
                .draw_series(LineSeries::new(std::iter::empty(), style))
                .map_err(pe)?
                .label(label(*k))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            for seg in segs {
                chart
                    .draw_series(LineSeries::new(seg.iter().copied(), style))
                    .map_err(pe)?;
                let pts = seg.iter().copied();
                match k {
                    EstimatorKind::Zoh => chart
                        .draw_series(pts.map(|p| Circle::new(p, 5, color.filled())))
                        .map(|_| ()),
                    EstimatorKind::Ole => chart
                        .draw_series(pts.map(|p| TriangleMarker::new(p, 7, color.filled())))
                        .map(|_| ()),
                    EstimatorKind::Cle => chart
                        .draw_series(pts.map(|p| Cross::new(p, 6, color.stroke_width(2))))
                        .map(|_| ()),
                }
                .map_err(pe)?;
            }
        }
        if !self.failures.is_empty() {
            let y0 = self.y0;
            chart
                .draw_series(
                    self.failures
                        .iter()
                        .map(|&(k, x)| Cross::new((x, y0), 7, estimator_color(k).stroke_width(3))),
                )
                .map_err(pe)?
                .label("no result")
                .legend(|(x, y)| Cross::new((x + 12, y), 6, RGBColor(90, 90, 90).stroke_width(3)));
        }
        if !self.series.is_empty() {
            chart
                .configure_series_labels()
                .position(self.legend.clone())
                .label_font(font(LEGEND_SIZE))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    }
}

/// Figure of a sweep: `{axis.stem}.{png,svg}` (1200×800), two panels: trigger
/// events vs x and mean ‖η‖₂ vs x, one line with markers per estimator (ZOH
/// circles, OLE triangles, CLE crosses); x on a log axis ([`SweepAxis::SIGMA`]:
/// `tradeoff`, points with σ ≤ 0 are ignored) or a linear one
/// ([`SweepAxis::LOSS`]: `loss`). Points without a result (`None`: an infeasible
/// σ, a diverged run) are left out and break the line. An empty sweep gives
/// empty axes. Returns the paths written.
pub fn write_sweep_figure(
    dir: &Path,
    points: &[SweepPoint],
    axis: SweepAxis,
) -> Result<Vec<PathBuf>> {
    prepare_dir(dir)?;
    let mut out = Vec::new();
    write_figure(
        dir,
        axis.stem,
        (WIDTH, HEIGHT),
        &Tradeoff { points, axis },
        &mut out,
    )?;
    Ok(out)
}

// ---------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{SystemTime, UNIX_EPOCH};

    /// A fresh directory under the system temp dir.
    fn temp_dir(name: &str) -> PathBuf {
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let d =
            std::env::temp_dir().join(format!("etfc-plots-{name}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Removes the directory unless `ETFC_KEEP_PLOTS` is set (then prints it).
    fn cleanup(dir: &Path) {
        if std::env::var_os("ETFC_KEEP_PLOTS").is_some() {
            eprintln!("figures kept in {}", dir.display());
        } else {
            let _ = std::fs::remove_dir_all(dir);
        }
    }

    /// A synthetic record: `n` agents, `k` steps of 0.01 s, sinusoid positions.
    fn record(n: usize, k: usize, ny: usize, phase: f64, every: usize) -> Recorder {
        let mut r = Recorder::new(ny);
        for s in 0..k {
            let t = s as f64 * 0.01;
            r.t.push(t);
            r.eta_norm
                .push((-t).exp() * (1.0 + 0.2 * (5.0 * t + phase).sin()).abs());
            let sent: Vec<bool> = (0..n).map(|i| (s + i) % every == 0).collect();
            r.messages.push(sent.iter().filter(|b| **b).count() as u32);
            r.sent.push(sent);
            let mut p = Vec::with_capacity(n * ny);
            for i in 0..n {
                for c in 0..ny {
                    let a = i as f64 + 0.3 * c as f64;
                    p.push(a + (t * (1.0 + 0.5 * c as f64) + phase + a).sin());
                }
            }
            r.positions.push(p);
            r.headings.push(vec![0.0; n]);
        }
        r
    }

    /// Every column of an `n`-agent record drawn, references on a line, a path graph.
    struct Formation {
        agents: Vec<usize>,
        refs: Vec<Vec<f64>>,
        edges: Vec<(usize, usize)>,
    }

    impl Formation {
        fn new(n: usize) -> Self {
            Formation {
                agents: (0..n).collect(),
                refs: (0..n).map(|i| vec![i as f64, 0.5]).collect(),
                edges: (1..n).map(|i| (i - 1, i)).collect(),
            }
        }
        fn drawn(&self) -> Drawn<'_> {
            Drawn {
                agents: &self.agents,
                total: self.agents.len(),
                references: &self.refs,
                edges: &self.edges,
                theta_min: &[],
                theta_max: &[],
            }
        }
    }

    fn three_runs(recs: &[Recorder]) -> Vec<Run<'_>> {
        EstimatorKind::ALL
            .iter()
            .zip(recs)
            .map(|(&estimator, record)| Run { estimator, record })
            .collect()
    }

    fn png_size(path: &Path) -> (u32, u32) {
        let b = std::fs::read(path).unwrap();
        assert!(b.len() > 24, "{} too short", path.display());
        assert_eq!(
            &b[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} not a PNG",
            path.display()
        );
        let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
        (w, h)
    }

    fn read_svg(path: &Path) -> String {
        let s = std::fs::read_to_string(path).unwrap();
        let body = s.trim_start();
        let body = if body.starts_with("<?xml") {
            &body[body.find("?>").unwrap() + 2..]
        } else {
            body
        };
        assert!(
            body.trim_start().starts_with("<svg"),
            "{} does not start with <svg",
            path.display()
        );
        assert!(s.contains("<text"), "{} has no text", path.display());
        s
    }

    fn names(paths: &[PathBuf]) -> Vec<String> {
        paths
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect()
    }

    /// Checks existence, PNG sizes and SVG text for every returned file.
    fn check_files(paths: &[PathBuf], labels: &[&str]) {
        for p in paths {
            assert!(p.exists(), "{} missing", p.display());
            match p.extension().and_then(|e| e.to_str()) {
                Some("png") => {
                    let (w, h) = png_size(p);
                    assert_eq!(w, WIDTH, "{}", p.display());
                    if p.file_stem().unwrap() == "formation_error" {
                        assert!(h >= HEIGHT, "{}", p.display());
                    } else {
                        assert_eq!(h, HEIGHT, "{}", p.display());
                    }
                }
                Some("svg") => {
                    let s = read_svg(p);
                    for l in labels {
                        assert!(s.contains(l), "{} lacks {l}", p.display());
                    }
                }
                other => panic!("unexpected file type {other:?}"),
            }
        }
    }

    #[test]
    fn theta_figure_shows_the_box_and_counts_the_outside_samples() {
        let dir = temp_dir("theta");
        let mut recs: Vec<Recorder> = (0..2)
            .map(|j| record(3, 201, 2, 0.1 * j as f64, 7 + j))
            .collect();
        // θ of the three columns: sinusoids of amplitude 1.5 (Θ = [−1, 1]).
        for (j, r) in recs.iter_mut().enumerate() {
            for s in 0..r.t.len() {
                let th: Vec<f64> = (0..3)
                    .map(|a| 1.5 * (0.05 * s as f64 + a as f64 + j as f64).sin())
                    .collect();
                r.outside_theta.push(th.iter().any(|v| v.abs() > 1.0));
                r.theta.push(th);
            }
        }
        let runs: Vec<Run<'_>> = three_runs(&recs);
        let f = Formation::new(3);
        let drawn = Drawn {
            theta_min: &[-1.0],
            theta_max: &[1.0],
            ..f.drawn()
        };
        let paths = write_simulation_figures(&dir, "synthetic", &runs, &drawn).unwrap();
        let got = names(&paths);
        assert!(got.contains(&"theta.png".to_string()), "{got:?}");
        assert!(got.contains(&"theta.svg".to_string()), "{got:?}");
        assert_eq!(png_size(&dir.join("theta.png")), (WIDTH, HEIGHT));
        let svg = read_svg(&dir.join("theta.svg"));
        for (run, rec) in runs.iter().zip(&recs) {
            let out = rec.outside_theta.iter().filter(|o| **o).count();
            assert!(out > 0);
            assert!(
                svg.contains(&format!(
                    "{} — {out} samples with θ ∉ Θ",
                    label(run.estimator)
                )),
                "{out} outside samples of {}",
                label(run.estimator)
            );
        }
        assert!(svg.contains("θ1"));
        // Without a box (or without θ) there is no θ figure.
        let plain = write_simulation_figures(&dir, "synthetic", &runs, &f.drawn()).unwrap();
        assert!(!names(&plain).iter().any(|n| n.starts_with("theta")));
        cleanup(&dir);
    }

    #[test]
    fn simulation_figures_are_written() {
        let dir = temp_dir("sim");
        let recs: Vec<Recorder> = (0..3)
            .map(|j| record(3, 201, 2, 0.1 * j as f64, 7 + j))
            .collect();
        let runs = three_runs(&recs);
        let paths =
            write_simulation_figures(&dir, "synthetic", &runs, &Formation::new(3).drawn()).unwrap();
        let mut got = names(&paths);
        got.sort();
        assert_eq!(
            got,
            [
                "formation_error.png",
                "formation_error.svg",
                "paths.png",
                "paths.svg",
                "spatial.png",
                "spatial.svg"
            ]
        );
        check_files(&paths, &["ZOH", "OLE", "CLE"]);
        let fe = read_svg(&dir.join("formation_error.svg"));
        let events: u64 = recs[0].messages.iter().map(|&m| u64::from(m)).sum();
        assert!(fe.contains(&format!("{events} trigger events")));
        assert!(read_svg(&dir.join("spatial.svg")).contains("x [m]"));
        assert!(read_svg(&dir.join("spatial.svg")).contains("y [m]"));
        assert_eq!(png_size(&dir.join("formation_error.png")), (WIDTH, 1080));
        cleanup(&dir);
    }

    #[test]
    fn constant_signals_do_not_panic() {
        let dir = temp_dir("const");
        let mut r = record(2, 50, 2, 0.0, 1_000_000);
        for p in &mut r.positions {
            p.iter_mut().for_each(|v| *v = 0.5);
        }
        r.eta_norm.iter_mut().for_each(|v| *v = 0.0);
        r.messages.iter_mut().for_each(|m| *m = 0);
        let single = record(1, 1, 2, 0.0, 1);
        let empty = Recorder::new(2);
        let runs = [
            Run {
                estimator: EstimatorKind::Zoh,
                record: &r,
            },
            Run {
                estimator: EstimatorKind::Ole,
                record: &single,
            },
            Run {
                estimator: EstimatorKind::Cle,
                record: &empty,
            },
        ];
        let paths = write_simulation_figures(&dir, "", &runs, &Formation::new(3).drawn()).unwrap();
        assert_eq!(paths.len(), 6);
        check_files(&paths, &["ZOH", "OLE", "CLE"]);
        // Non-finite samples are skipped, not fatal.
        let mut nan = record(2, 30, 2, 0.0, 3);
        nan.eta_norm[10] = f64::NAN;
        nan.positions[5][0] = f64::INFINITY;
        let runs = [Run {
            estimator: EstimatorKind::Ole,
            record: &nan,
        }];
        let paths =
            write_simulation_figures(&dir.join("nan"), "nan", &runs, &Formation::new(3).drawn())
                .unwrap();
        check_files(&paths, &["OLE"]);
        cleanup(&dir);
    }

    #[test]
    fn single_output_skips_paths() {
        let dir = temp_dir("ny1");
        let recs: Vec<Recorder> = (0..3)
            .map(|j| record(3, 201, 1, 0.2 * j as f64, 5))
            .collect();
        let runs = three_runs(&recs);
        let paths =
            write_simulation_figures(&dir, "ny = 1", &runs, &Formation::new(3).drawn()).unwrap();
        let mut got = names(&paths);
        got.sort();
        assert_eq!(
            got,
            [
                "formation_error.png",
                "formation_error.svg",
                "spatial.png",
                "spatial.svg"
            ]
        );
        check_files(&paths, &["ZOH", "OLE", "CLE"]);
        assert!(read_svg(&dir.join("spatial.svg")).contains("p [m]"));
        cleanup(&dir);
    }

    #[test]
    fn many_agents_and_long_series_are_reduced() {
        let dir = temp_dir("big");
        let rec = record(20, 12_001, 2, 0.0, 9);
        let runs = [Run {
            estimator: EstimatorKind::Cle,
            record: &rec,
        }];
        // 20 recorded columns of a 10,000-agent run, agents 1, 501, 1001, …
        let mut f = Formation::new(20);
        f.agents = (0..20).map(|i| 500 * i).collect();
        let drawn = Drawn {
            total: 10_000,
            ..f.drawn()
        };
        let start = std::time::Instant::now();
        let paths = write_simulation_figures(&dir, "big", &runs, &drawn).unwrap();
        eprintln!("big figures in {:?}", start.elapsed());
        check_files(&paths, &["CLE"]);
        for f in ["spatial.svg", "paths.svg", "formation_error.svg"] {
            assert!(
                read_svg(&dir.join(f)).contains("agents 1, 501, 1001, …, 5501 (12 of 10000)"),
                "{f}"
            );
        }
        let s = read_svg(&dir.join("spatial.svg"));
        assert!(s.contains("agent 5501") && !s.contains("agent 6001"));
        assert!(!s.contains("agent 2<"));
        cleanup(&dir);
    }

    #[test]
    fn mismatched_or_missing_runs_fail() {
        let dir = temp_dir("bad");
        assert!(write_simulation_figures(&dir, "x", &[], &Formation::new(2).drawn()).is_err());
        let a = record(2, 10, 2, 0.0, 3);
        let b = record(2, 10, 1, 0.0, 3);
        let runs = [
            Run {
                estimator: EstimatorKind::Zoh,
                record: &a,
            },
            Run {
                estimator: EstimatorKind::Ole,
                record: &b,
            },
        ];
        assert!(write_simulation_figures(&dir, "x", &runs, &Formation::new(3).drawn()).is_err());
        cleanup(&dir);
    }

    #[test]
    fn sweep_figure_is_written() {
        let dir = temp_dir("sweep");
        let mut points = Vec::new();
        for (j, &e) in EstimatorKind::ALL.iter().enumerate() {
            for i in 0..7 {
                let sigma = 1e-4 * 10f64.powf(i as f64 * 0.5);
                let feasible = !(j == 1 && i == 3 || j == 2 && i == 6);
                points.push(SweepPoint {
                    x: sigma,
                    estimator: e,
                    events: feasible.then(|| (3000.0 / (1.0 + (i + j) as f64)) as u64),
                    mean_eta: feasible.then_some(0.3 + 0.05 * i as f64 + 0.01 * j as f64),
                    failed: (!feasible).then_some("diverged"),
                });
            }
        }
        let paths = write_sweep_figure(&dir, &points, SweepAxis::SIGMA).unwrap();
        assert_eq!(names(&paths), ["tradeoff.png", "tradeoff.svg"]);
        check_files(
            &paths,
            &[
                "ZOH",
                "OLE",
                "CLE",
                "σ",
                "5 of 7 σ values feasible for every estimator",
                "OLE 1 diverged; CLE 1 diverged",
                "no result",
            ],
        );
        cleanup(&dir);
    }

    #[test]
    fn loss_figure_is_written_on_a_linear_axis() {
        let dir = temp_dir("loss");
        let mut points = Vec::new();
        for (j, &e) in EstimatorKind::ALL.iter().enumerate() {
            for i in 0..6 {
                let drop = 0.1 * i as f64;
                let ran = !(j == 0 && i == 5);
                points.push(SweepPoint {
                    x: drop,
                    estimator: e,
                    events: ran.then(|| 300 + 40 * i as u64 - 100 * j as u64),
                    mean_eta: ran.then_some(0.38 + 0.02 * i as f64),
                    failed: None,
                });
            }
        }
        let paths = write_sweep_figure(&dir, &points, SweepAxis::LOSS).unwrap();
        assert_eq!(names(&paths), ["loss.png", "loss.svg"]);
        check_files(
            &paths,
            &[
                "ZOH",
                "OLE",
                "CLE",
                "loss probability",
                "5 of 6 points ran for every estimator",
                "ZOH 1 no result",
            ],
        );
        // Linear ticks, x = 0 included (a log axis would drop it).
        let svg = read_svg(&dir.join("loss.svg"));
        let texts: Vec<&str> = svg.lines().map(str::trim).collect();
        assert!(
            texts.contains(&"0.2") && texts.contains(&"0"),
            "no linear ticks"
        );
        assert!(!svg.contains("e-1"), "log-style ticks on a linear axis");
        check_files(
            &write_sweep_figure(&dir, &[], SweepAxis::LOSS).unwrap(),
            &[],
        );
        let one = [SweepPoint {
            x: 0.0,
            estimator: EstimatorKind::Cle,
            events: Some(54),
            mean_eta: Some(0.39),
            failed: None,
        }];
        check_files(
            &write_sweep_figure(&dir, &one, SweepAxis::LOSS).unwrap(),
            &["CLE"],
        );
        cleanup(&dir);
    }

    #[test]
    fn degenerate_sweeps_do_not_panic() {
        let dir = temp_dir("sweep-degenerate");
        let paths = write_sweep_figure(&dir, &[], SweepAxis::SIGMA).unwrap();
        check_files(&paths, &[]);
        let one = [SweepPoint {
            x: 1e-3,
            estimator: EstimatorKind::Zoh,
            events: Some(5),
            mean_eta: Some(0.4),
            failed: None,
        }];
        check_files(
            &write_sweep_figure(&dir, &one, SweepAxis::SIGMA).unwrap(),
            &["ZOH"],
        );
        let infeasible = [
            SweepPoint {
                x: 1e-3,
                estimator: EstimatorKind::Ole,
                events: None,
                mean_eta: None,
                failed: None,
            },
            SweepPoint {
                x: 0.0,
                estimator: EstimatorKind::Ole,
                events: Some(1),
                mean_eta: Some(1.0),
                failed: None,
            },
        ];
        check_files(
            &write_sweep_figure(&dir, &infeasible, SweepAxis::SIGMA).unwrap(),
            &["OLE"],
        );
        cleanup(&dir);
    }

    #[test]
    fn helpers() {
        assert_eq!(fmt_sigma(1e-3), "1e-3");
        assert_eq!(fmt_sigma(2.5e-4), "2.5e-4");
        assert_eq!(fmt_linear(0.0), "0");
        assert_eq!(fmt_linear(0.25), "0.25");
        assert_eq!(fmt_linear(0.30000000000000004), "0.3");
        assert_eq!(fmt_linear(1.0), "1");
        assert_eq!(fmt_linear(1e-4), "1e-4");
        let f = tick_fmt(&(-1.0..1.0));
        assert_eq!(f(&-1e-17), "0");
        assert_eq!(f(&-0.0), "0");
        assert_eq!(f(&0.4), "0.4");
        assert_eq!(tick_fmt(&(0.0..100_000.0))(&100_000.0), "1e5");
        assert_eq!(tick_fmt(&(0.0..10.0))(&10.0), "10");
        // A legend leaves a corner that a line runs through.
        let top = vec![(EstimatorKind::Zoh, vec![vec![(0.0, 0.95), (1.0, 0.95)]])];
        let pos = legend_position(
            &top,
            &SeriesLabelPosition::UpperRight,
            &(0.0..1.0),
            &(0.0..1.0),
            false,
        );
        assert!(matches!(pos, SeriesLabelPosition::LowerRight), "{pos:?}");
        let free = legend_position(
            &top,
            &SeriesLabelPosition::MiddleLeft,
            &(0.0..1.0),
            &(0.0..1.0),
            false,
        );
        assert!(matches!(free, SeriesLabelPosition::MiddleLeft), "{free:?}");
        let mut b = Bounds::new();
        assert_eq!(b.padded(), 0.0..1.0);
        b.add(2.0);
        let r = b.padded();
        assert!(r.start < 2.0 && r.end > 2.0);
        b.add(f64::NAN);
        assert!(!b.is_empty());
        let d = decimate(100_000, 1000, |k| (k as f64, (k as f64 * 0.01).sin()));
        assert!(d.len() <= 1000 && d.len() >= 900);
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        let s = stems_of(&vec![0.0; 20_000], &vec![1; 20_000]);
        assert!(s.len() <= MAX_POINTS);
        assert_eq!(
            segments(&[(0.0, 1.0), (1.0, f64::NAN), (2.0, 1.0)]).len(),
            2
        );
    }
}
