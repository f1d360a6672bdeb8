//! `formation.gif` (`--gif` with `--out`): the formation moving in the plane.
//!
//! One panel per estimator, side by side, on one time axis: every drawn agent
//! (all of them up to [`GIF_AGENTS`], else that many spread over the formation)
//! as a dot with a short line along its heading, its target (the reference moved
//! to the agents' centroid) as a hollow square, and a red ring for
//! [`crate::mcap::FLASH_SECONDS`] after it sent a message. The caption carries
//! the time stamp. A frame is taken every `step` simulation steps and shown for
//! `1/fps` seconds.

use anyhow::{Context, Result};
use etfc::estimator::EstimatorKind;
use etfc::metrics::{Observer, StepView};
use plotters::prelude::*;
use std::path::Path;

/// At most this many agents are drawn in the animation.
pub const GIF_AGENTS: usize = 200;

/// Panel size in pixels.
const PANEL: u32 = 300;

/// The fixed palette: 3 bits red, 3 green, 2 blue (no per-frame quantization,
/// so encoding stays fast and deterministic).
fn palette() -> Vec<u8> {
    let mut p = Vec::with_capacity(768);
    for i in 0..=255u8 {
        let (r, g, b) = (i >> 5, (i >> 2) & 7, i & 3);
        p.extend_from_slice(&[
            (u16::from(r) * 255 / 7) as u8,
            (u16::from(g) * 255 / 7) as u8,
            (u16::from(b) * 255 / 3) as u8,
        ]);
    }
    p
}

/// The palette index of an RGB pixel (rounded to the nearest level).
fn index(r: u8, g: u8, b: u8) -> u8 {
    let q = |v: u8, levels: u16| ((u16::from(v) * levels + 127) / 255) as u8;
    (q(r, 7) << 5) | (q(g, 7) << 2) | q(b, 3)
}

/// One frame of one run.
struct Frame {
    t: f64,
    /// (x, y, heading, flash age in frames or None) per drawn agent.
    agents: Vec<(f64, f64, f64, Option<usize>)>,
}

/// Records the frames of one run (an [`Observer`]).
pub struct GifRecorder {
    estimator: EstimatorKind,
    agents: Vec<usize>,
    step: usize,
    flash_steps: usize,
    last_sent: Vec<Option<usize>>,
    frames: Vec<Frame>,
    ny: usize,
}

impl GifRecorder {
    /// Frames every `step` steps of the `agents` (0-based) of a run of `e`;
    /// `flash_steps` is how long a sender is marked.
    pub fn new(
        e: EstimatorKind,
        agents: Vec<usize>,
        ny: usize,
        step: usize,
        flash_steps: usize,
    ) -> Self {
        let n = agents.len();
        GifRecorder {
            estimator: e,
            agents,
            step: step.max(1),
            flash_steps: flash_steps.max(1),
            last_sent: vec![None; n],
            frames: Vec::new(),
            ny,
        }
    }
}

impl Observer for GifRecorder {
    fn step(&mut self, v: &StepView<'_>) {
        for (c, &i) in self.agents.iter().enumerate() {
            if v.sent[i] {
                self.last_sent[c] = Some(v.k);
            }
        }
        if !v.k.is_multiple_of(self.step) {
            return;
        }
        let ny = self.ny;
        let agents = self
            .agents
            .iter()
            .enumerate()
            .map(|(c, &i)| {
                let x = v.positions[i * ny];
                let y = if ny > 1 { v.positions[i * ny + 1] } else { 0.0 };
                let age = self.last_sent[c]
                    .map(|k| v.k - k)
                    .filter(|a| *a < self.flash_steps);
                (x, y, v.headings[i], age)
            })
            .collect();
        self.frames.push(Frame { t: v.t, agents });
    }

    fn wants_details(&self) -> bool {
        false
    }
}

/// The plane shown in every frame: x and y ranges (equal aspect) holding
/// every position and target of every run, and the length of a heading line.
struct View {
    xr: std::ops::Range<f64>,
    yr: std::ops::Range<f64>,
    heading_len: f64,
}

impl View {
    fn of(runs: &[GifRecorder], references: &[Vec<f64>]) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let mut add = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                lo = [lo[0].min(x), lo[1].min(y)];
                hi = [hi[0].max(x), hi[1].max(y)];
            }
        };
        for r in runs {
            for f in &r.frames {
                for a in &f.agents {
                    add(a.0, a.1);
                }
                for (x, y) in targets(f, references) {
                    add(x, y);
                }
            }
        }
        if lo[0] > hi[0] {
            lo = [-1.0, -1.0];
            hi = [1.0, 1.0];
        }
        let half = 0.55 * (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-6);
        let (cx, cy) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
        View {
            xr: (cx - half)..(cx + half),
            yr: (cy - half)..(cy + half),
            heading_len: 0.06 * half,
        }
    }
}

fn plot_error(
    e: plotters::drawing::DrawingAreaErrorKind<impl std::error::Error + Send + Sync>,
) -> anyhow::Error {
    anyhow::anyhow!("animation: {e}")
}

/// Writes `path` from the recorded runs; `references` are the drawn agents'
/// references (rows of ny), `fps` the frame rate. Returns the frame count.
pub fn write_gif(
    path: &Path,
    runs: &[GifRecorder],
    references: &[Vec<f64>],
    fps: f64,
) -> Result<usize> {
    crate::plots::ensure_font()?;
    let cols = runs.len().max(1) as u32;
    let size = (PANEL * cols, PANEL + 40);
    let delay = (1000.0 / fps).round().max(10.0) as u32;
    let frames = runs.iter().map(|r| r.frames.len()).min().unwrap_or(0);
    let view = View::of(runs, references);
    let file =
        std::fs::File::create(path).with_context(|| format!("writing {}", path.display()))?;
    let mut enc = gif::Encoder::new(
        std::io::BufWriter::new(file),
        size.0 as u16,
        size.1 as u16,
        &palette(),
    )
    .with_context(|| format!("writing {}", path.display()))?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let mut rgb = vec![255u8; (size.0 * size.1 * 3) as usize];
    let mut idx = vec![0u8; (size.0 * size.1) as usize];
    for k in 0..frames {
        draw_frame(&mut rgb, size, runs, k, references, &view)?;
        for (o, px) in idx.iter_mut().zip(rgb.chunks_exact(3)) {
            *o = index(px[0], px[1], px[2]);
        }
        let mut frame = gif::Frame::from_indexed_pixels(size.0 as u16, size.1 as u16, &idx, None);
        frame.delay = (delay / 10) as u16;
        enc.write_frame(&frame)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(frames)
}

/// Draws frame `k` into `rgb`: the time stamp and one panel per run.
fn draw_frame(
    rgb: &mut [u8],
    size: (u32, u32),
    runs: &[GifRecorder],
    k: usize,
    references: &[Vec<f64>],
    view: &View,
) -> Result<()> {
    let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let t = runs[0].frames[k].t;
    let body = root
        .titled(
            &format!("t = {t:.2} s"),
            ("sans-serif", 22).into_font().color(&BLACK),
        )
        .map_err(plot_error)?;
    let panels = body.split_evenly((1, runs.len().max(1)));
    for (run, panel) in runs.iter().zip(panels.iter()) {
        draw_panel(panel, run, &run.frames[k], references, view)?;
    }
    root.present().map_err(plot_error)?;
    Ok(())
}

/// One run's panel of a frame: targets, agents with their headings, and the
/// rings of recent senders.
fn draw_panel<DB: DrawingBackend>(
    panel: &DrawingArea<DB, plotters::coord::Shift>,
    run: &GifRecorder,
    f: &Frame,
    references: &[Vec<f64>],
    view: &View,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let pe = plot_error;
    let mut chart = ChartBuilder::on(panel)
        .caption(
            run.estimator.name().to_uppercase(),
            ("sans-serif", 18).into_font().color(&BLACK),
        )
        .margin(6)
        .build_cartesian_2d(view.xr.clone(), view.yr.clone())
        .map_err(pe)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .x_labels(0)
        .y_labels(0)
        .draw()
        .map_err(pe)?;
    chart
        .draw_series(
            targets(f, references)
                .into_iter()
                .enumerate()
                .map(|(c, q)| {
                    let col = agent_color(run.agents[c]);
                    EmptyElement::at(q)
                        + Rectangle::new([(-5, -5), (5, 5)], col.mix(0.6).stroke_width(1))
                }),
        )
        .map_err(pe)?;
    for (c, &(x, y, phi, age)) in f.agents.iter().enumerate() {
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let col = agent_color(run.agents[c]);
        let tip = (
            x + view.heading_len * phi.cos(),
            y + view.heading_len * phi.sin(),
        );
        chart
            .draw_series([
                PathElement::new(vec![(x, y), tip], col.stroke_width(2)).into_dyn(),
                Circle::new((x, y), 4, col.filled()).into_dyn(),
            ])
            .map_err(pe)?;
        if let Some(a) = age {
            let alpha = 1.0 - a as f64 / run.flash_steps as f64;
            chart
                .draw_series([Circle::new(
                    (x, y),
                    9,
                    RGBColor(220, 20, 20).mix(alpha.max(0.2)).stroke_width(2),
                )])
                .map_err(pe)?;
        }
    }
    Ok(())
}

/// The targets of a frame: the references moved to the drawn agents' centroid.
fn targets(f: &Frame, references: &[Vec<f64>]) -> Vec<(f64, f64)> {
    let n = f.agents.len().min(references.len());
    if n == 0 {
        return Vec::new();
    }
    let r = |c: usize| {
        (
            references[c][0],
            references[c].get(1).copied().unwrap_or(0.0),
        )
    };
    let (mut dx, mut dy) = (0.0, 0.0);
    for c in 0..n {
        dx += f.agents[c].0 - r(c).0;
        dy += f.agents[c].1 - r(c).1;
    }
    let (dx, dy) = (dx / n as f64, dy / n as f64);
    (0..n).map(|c| (r(c).0 + dx, r(c).1 + dy)).collect()
}

fn agent_color(i: usize) -> RGBColor {
    let (r, g, b) = crate::plots::agent_rgb(i);
    RGBColor(r, g, b)
}
