//! The paper's metrics (docs/method.md §6) and per-step records.
//!
//! Samples `k = 0 … K−1`, `K = T/Ts + 1`. Mean formation error
//! `(1/K) Σ_k ‖η_k‖₂` over the whole network (true positions); trigger events =
//! all messages of all agents; trigger rate = events/(N·K); steps with some true
//! `θ` outside `Θ`; ℓ2 ratio `‖z‖/‖f‖` with `f` as in the synthesis.

use crate::estimator::EstimatorKind;
use serde::Serialize;
use std::io::Write;

/// Results of one simulation run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// The estimator that ran.
    pub estimator: EstimatorKind,
    /// Number of agents `N`.
    pub agents: usize,
    /// Number of samples `K`.
    pub steps: usize,
    /// `(1/K) Σ_k ‖η_k‖₂`.
    pub mean_eta: f64,
    /// Total trigger events (messages).
    pub events: u64,
    /// Events per agent (agent 1 first).
    pub events_per_agent: Vec<u64>,
    /// `events / (N·K)`.
    pub rate: f64,
    /// Steps where some agent's true θ lies outside Θ.
    pub steps_outside_theta: usize,
    /// `‖z‖_ℓ2 / ‖f‖_ℓ2` over the run (NaN when `f ≡ 0`).
    pub l2_ratio: f64,
    /// Wall time of the run, seconds (not part of the deterministic output).
    pub wall_seconds: f64,
}

/// What the simulator exposes at every step (borrowed; copy what you keep).
#[derive(Debug)]
pub struct StepView<'a> {
    /// Step index `k`.
    pub k: usize,
    /// Time `t_k = k·Ts`.
    pub t: f64,
    /// `‖η_k‖₂` of the whole network (true positions).
    pub eta_norm: f64,
    /// The true formation error of every agent, `η^i = Σ_j L_ij (r^j − p^j)`
    /// in the world frame (N × ny, agent-major): `eta_norm` is its 2-norm.
    pub eta: &'a [f64],
    /// Which agents sent a message at this step.
    pub sent: &'a [bool],
    /// World positions `p^i` (N × ny, agent-major).
    pub positions: &'a [f64],
    /// Headings `φ^i` (zeros without a rotating frame).
    pub headings: &'a [f64],
    /// Whether some agent's θ lies outside Θ.
    pub outside_theta: bool,
    /// The true scheduling vectors `θ^i` of this step (N × nθ, agent-major):
    /// `C_θ x^i`, or the common exogenous θ. Empty unless the observer asks
    /// ([`Observer::wants_theta`]) and on the agent-by-agent path (faults).
    pub theta: &'a [f64],
    /// Post-message estimates `p̂^i` as every holder has them (N × ny).
    pub estimates: &'a [f64],
    /// `e^iᵀe^i` with the post-message estimates (`e = p̂ − p`).
    pub error_sq: &'a [f64],
    /// `η̂^iᵀη̂^i` of the formation error actually used by the controller.
    pub eta_hat_sq: &'a [f64],
    /// True integrator states `ζ^i` (N × ny), before the update of this step.
    pub zeta: &'a [f64],
    /// The shared estimates `ζ̂^i` (CLE; equal to the predictions otherwise unused).
    pub zeta_hat: &'a [f64],
}

/// The size of a run, given to [`Observer::begin`] before its first step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunInfo {
    /// The estimator that runs.
    pub estimator: EstimatorKind,
    /// Number of agents `N`.
    pub agents: usize,
    /// Number of steps `K` that [`Observer::step`] will see (fewer if the run fails).
    pub steps: usize,
    /// Output dimension `ny` (positions per agent).
    pub ny: usize,
}

/// Receives every step of a simulation: the library's hook for streaming
/// output ([`CsvWriter`]), bounded recorders ([`SampledRecorder`]) and
/// progress bars.
///
/// The simulator calls [`Observer::begin`] once with the run's size, then
/// [`Observer::step`] once per step `k = 0 … K−1`, in order, on the calling
/// thread. A progress bar needs only `begin` (for `K`) and `step` (`view.k`).
/// What an observer keeps is its own business: the simulator holds nothing
/// for it, so memory grows with the steps only if the observer makes it grow.
pub trait Observer {
    /// Called once before the first step (the default ignores it).
    fn begin(&mut self, _run: &RunInfo) {}

    /// Called once per step, after the trigger and before the plant update.
    fn step(&mut self, view: &StepView<'_>);

    /// Whether the per-agent trigger terms (`error_sq`, `eta_hat_sq`) are read;
    /// `false` saves their computation.
    fn wants_details(&self) -> bool {
        true
    }

    /// Whether [`StepView::theta`] is read; `false` (the default) leaves it
    /// empty and saves its computation.
    fn wants_theta(&self) -> bool {
        false
    }
}

/// An observer that ignores everything.
impl Observer for () {
    fn step(&mut self, _: &StepView<'_>) {}
    fn wants_details(&self) -> bool {
        false
    }
}

/// Keeps the whole time series in memory (for figures and CSV files).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Recorder {
    /// Output dimension (positions per agent).
    pub ny: usize,
    /// Times.
    pub t: Vec<f64>,
    /// `‖η_k‖₂`.
    pub eta_norm: Vec<f64>,
    /// Messages per step (all agents).
    pub messages: Vec<u32>,
    /// Per step, per agent: sent or not.
    pub sent: Vec<Vec<bool>>,
    /// Per step: world positions (N × ny, agent-major).
    pub positions: Vec<Vec<f64>>,
    /// Per step: headings.
    pub headings: Vec<Vec<f64>>,
    /// Per step: scheduling vectors θ (N × nθ, agent-major; empty when the
    /// simulator gave none, [`StepView::theta`]).
    pub theta: Vec<Vec<f64>>,
    /// Per step: whether some agent's θ (of all N) lay outside Θ.
    pub outside_theta: Vec<bool>,
}

impl Recorder {
    /// A recorder for outputs of dimension `ny`.
    pub fn new(ny: usize) -> Self {
        Recorder {
            ny,
            ..Default::default()
        }
    }
}

impl Observer for Recorder {
    fn step(&mut self, v: &StepView<'_>) {
        self.t.push(v.t);
        self.eta_norm.push(v.eta_norm);
        self.messages
            .push(v.sent.iter().filter(|s| **s).count() as u32);
        self.sent.push(v.sent.to_vec());
        self.positions.push(v.positions.to_vec());
        self.headings.push(v.headings.to_vec());
        self.theta.push(v.theta.to_vec());
        self.outside_theta.push(v.outside_theta);
    }

    fn wants_theta(&self) -> bool {
        true
    }
}

/// What `--out` writes per step to an estimator's CSV file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Record {
    /// No CSV time series (the summary and figures are still written).
    None,
    /// Only the network columns `t, eta_norm, messages`, every step.
    Metrics,
    /// Every agent's columns, at the steps `k` with `k mod K = 0`; `Every(1)`,
    /// every agent at every step, is the default.
    Every(usize),
}

impl Default for Record {
    fn default() -> Self {
        Record::Every(1)
    }
}

impl Record {
    /// The step stride of the per-agent columns (`None` without them).
    pub fn stride(self) -> Option<usize> {
        match self {
            Record::Every(k) => Some(k.max(1)),
            Record::None | Record::Metrics => None,
        }
    }

    /// Estimated CSV bytes for `steps` steps of `agents` agents with outputs of
    /// dimension `ny` (about 12 bytes per number).
    pub fn estimated_bytes(self, steps: usize, agents: usize, ny: usize) -> f64 {
        let (steps, agents, ny) = (steps as f64, agents as f64, ny as f64);
        match self {
            Record::None => 0.0,
            Record::Metrics => steps * 3.0 * 12.0,
            Record::Every(_) => {
                let k = self.stride().unwrap_or(1) as f64;
                let rows = (steps / k).ceil();
                rows * (3.0 + agents * (ny + 2.0)) * 12.0
            }
        }
    }
}

impl std::fmt::Display for Record {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Record::None => f.write_str("none"),
            Record::Metrics => f.write_str("metrics"),
            Record::Every(k) => write!(f, "every={k}"),
        }
    }
}

impl std::str::FromStr for Record {
    type Err = String;

    /// `none`, `metrics` or `every=K` (`K ≥ 1`).
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "--record {}: give none, metrics or every=K with an integer K ≥ 1",
                crate::text::escape(s)
            )
        };
        match s {
            "none" => Ok(Record::None),
            "metrics" => Ok(Record::Metrics),
            _ => {
                let k: usize = s
                    .strip_prefix("every=")
                    .ok_or_else(bad)?
                    .parse()
                    .map_err(|_| bad())?;
                if k == 0 {
                    return Err(bad());
                }
                Ok(Record::Every(k))
            }
        }
    }
}

/// A number for CSV: the shortest round-trip form, in scientific notation
/// outside `[1e−4, 1e15)` so that tiny values stay short.
pub(crate) struct CsvNum(pub f64);

impl std::fmt::Display for CsvNum {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || (1e-4..1e15).contains(&a) || !a.is_finite() {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Streams the steps of a run as CSV into `W` as they come: `t, eta_norm,
/// messages`, then (unless [`Record::Metrics`]) per agent `p<i>_<q>` (world
/// output), `phi<i>`, `sent<i>`.
///
/// Nothing is kept between steps: every value is formatted straight into `W`
/// (give it a `BufWriter`), so memory does not grow with the number of steps.
/// With [`Record::Every`] the per-agent columns are written at every `K`-th
/// step only (`messages` and `sent<i>` are then those of that step).
pub struct CsvWriter<W: Write> {
    out: W,
    record: Record,
    header: bool,
    bytes: u64,
    error: Option<std::io::Error>,
}

impl<W: Write> CsvWriter<W> {
    /// A writer of `record` into `out`.
    pub fn new(out: W, record: Record) -> Self {
        CsvWriter {
            out,
            record,
            header: false,
            bytes: 0,
            error: None,
        }
    }

    /// Bytes handed to `W` so far.
    pub fn bytes_written(&self) -> u64 {
        self.bytes
    }

    /// The writer (to inspect what it holds).
    pub fn get_ref(&self) -> &W {
        &self.out
    }

    /// Flushes `W` and returns it, or the first write error.
    pub fn finish(mut self) -> std::io::Result<W> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.out.flush()?;
        Ok(self.out)
    }

    fn write_step(&mut self, v: &StepView<'_>) -> std::io::Result<()> {
        let n = v.sent.len();
        let ny = v.positions.len() / n.max(1);
        let per_agent = match self.record.stride() {
            Some(k) => v.k.is_multiple_of(k),
            None => false,
        };
        let mut out = Counting {
            inner: &mut self.out,
            bytes: &mut self.bytes,
        };
        if !self.header {
            self.header = true;
            out.write_all(b"t,eta_norm,messages")?;
            if self.record.stride().is_some() {
                for i in 1..=n {
                    for q in 1..=ny {
                        write!(out, ",p{i}_{q}")?;
                    }
                    write!(out, ",phi{i},sent{i}")?;
                }
            }
            out.write_all(b"\n")?;
        }
        if self.record.stride().is_some() && !per_agent {
            return Ok(());
        }
        let msgs = v.sent.iter().filter(|s| **s).count();
        write!(out, "{},{},{msgs}", CsvNum(v.t), CsvNum(v.eta_norm))?;
        if per_agent {
            for i in 0..n {
                for q in 0..ny {
                    write!(out, ",{}", CsvNum(v.positions[i * ny + q]))?;
                }
                write!(out, ",{},{}", CsvNum(v.headings[i]), u8::from(v.sent[i]))?;
            }
        }
        out.write_all(b"\n")
    }
}

/// Counts the bytes passed on to the inner writer.
struct Counting<'a, W: Write> {
    inner: &'a mut W,
    bytes: &'a mut u64,
}

impl<W: Write> Write for Counting<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let k = self.inner.write(buf)?;
        *self.bytes += k as u64;
        Ok(k)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Write> Observer for CsvWriter<W> {
    fn step(&mut self, v: &StepView<'_>) {
        if self.error.is_some() || self.record == Record::None {
            return;
        }
        if let Err(e) = self.write_step(v) {
            self.error = Some(e);
        }
    }

    fn wants_details(&self) -> bool {
        false
    }
}

/// Keeps a few agents' records for figures in bounded memory: every step
/// while the run has at most `cap` steps; beyond that, pairs of samples are
/// merged and the stride doubles, so at most `cap` samples are held however
/// long the run.
///
/// A merged sample keeps the first step's time, `‖η‖`, positions,
/// headings and θ, the sum of the messages (so the event total is exact),
/// whether some θ left Θ at any of the merged steps and, per agent, whether it
/// sent at any of them.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledRecorder {
    /// The records (columns in the order of `agents`).
    pub rec: Recorder,
    /// The agents kept (0-based).
    pub agents: Vec<usize>,
    cap: usize,
    stride: usize,
    seen: usize,
}

/// The default sample bound of [`SampledRecorder`]: runs of up to this many
/// steps are kept whole.
pub const SAMPLED_CAP: usize = 1 << 16;

impl SampledRecorder {
    /// A recorder of `agents` (0-based) with outputs of dimension `ny`, holding
    /// at most `cap` samples (rounded up to an even number ≥ 2).
    pub fn new(ny: usize, agents: Vec<usize>, cap: usize) -> Self {
        SampledRecorder {
            rec: Recorder::new(ny),
            agents,
            cap: cap.max(2).next_multiple_of(2),
            stride: 1,
            seen: 0,
        }
    }

    /// Steps per sample now (1 until the run exceeds the cap).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Merges sample pairs: `(2i, 2i+1) → i`.
    fn halve(&mut self) {
        let r = &mut self.rec;
        let m = r.t.len() / 2;
        for i in 0..m {
            let (a, b) = (2 * i, 2 * i + 1);
            r.t[i] = r.t[a];
            r.eta_norm[i] = r.eta_norm[a];
            r.messages[i] = r.messages[a].saturating_add(r.messages[b]);
            let sb = std::mem::take(&mut r.sent[b]);
            let mut sa = std::mem::take(&mut r.sent[a]);
            for (x, y) in sa.iter_mut().zip(sb) {
                *x |= y;
            }
            r.sent[i] = sa;
            r.positions.swap(i, a);
            r.headings.swap(i, a);
            r.theta.swap(i, a);
            r.outside_theta[i] = r.outside_theta[a] || r.outside_theta[b];
        }
        for v in [&mut r.positions, &mut r.headings, &mut r.theta] {
            v.truncate(m);
        }
        r.t.truncate(m);
        r.eta_norm.truncate(m);
        r.messages.truncate(m);
        r.sent.truncate(m);
        r.outside_theta.truncate(m);
        self.stride *= 2;
    }
}

impl Observer for SampledRecorder {
    fn step(&mut self, v: &StepView<'_>) {
        let msgs = v.sent.iter().filter(|s| **s).count() as u32;
        if self.seen.is_multiple_of(self.stride) && self.rec.t.len() == self.cap {
            self.halve();
        }
        let start = self.seen.is_multiple_of(self.stride);
        self.seen += 1;
        let r = &mut self.rec;
        if !start {
            let last = r.t.len() - 1;
            r.messages[last] = r.messages[last].saturating_add(msgs);
            for (s, &i) in r.sent[last].iter_mut().zip(&self.agents) {
                *s |= v.sent[i];
            }
            r.outside_theta[last] |= v.outside_theta;
            return;
        }
        let ny = r.ny;
        r.t.push(v.t);
        r.eta_norm.push(v.eta_norm);
        r.messages.push(msgs);
        r.outside_theta.push(v.outside_theta);
        r.sent
            .push(self.agents.iter().map(|&i| v.sent[i]).collect());
        r.positions.push(
            self.agents
                .iter()
                .flat_map(|&i| v.positions[i * ny..(i + 1) * ny].iter().copied())
                .collect(),
        );
        r.headings
            .push(self.agents.iter().map(|&i| v.headings[i]).collect());
        let nt = v.theta.len() / v.sent.len().max(1);
        r.theta.push(
            self.agents
                .iter()
                .flat_map(|&i| v.theta[i * nt..(i + 1) * nt].iter().copied())
                .collect(),
        );
    }

    fn wants_details(&self) -> bool {
        false
    }

    fn wants_theta(&self) -> bool {
        true
    }
}
