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
//! * Agents are told apart by color, estimators by line style (ZOH: wide
//!   translucent solid line, OLE: dashed, CLE: dotted); in the per-estimator
//!   figures the estimator has its own color.
//! * At most [`MAX_AGENTS`] agents are drawn: the first [`MAX_AGENTS`] columns
//!   of the records, which hold the agents [`Drawn::agents`] names. `etfc
//!   simulate` fills them with agents spread over the formation
//!   (`select::spread_agents`: farthest-point sampling of the references), not
//!   with agents 1, 2, …; the caption names the drawn agents when some are left
//!   out.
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

/// At most this many agents are drawn in a figure: the first this many record
/// columns, i.e. the first of [`Drawn::agents`] (the caller picks which agents
/// those are; `etfc simulate` spreads them over the formation).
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

mod data;
mod legend;
mod simulation;
mod style;
mod sweep;
#[cfg(test)]
mod tests;
mod theta;

use data::*;
use legend::*;
use simulation::*;
use style::*;
use sweep::*;
use theta::*;

pub use simulation::write_simulation_figures;
pub(crate) use style::{agent_rgb, ensure_font};
pub use sweep::write_sweep_figure;
