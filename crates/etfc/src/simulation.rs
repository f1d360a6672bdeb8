//! Simulation of the closed-loop network with event-triggered communication
//! (paper §III, SPEC §3 and §5).
//!
//! One step `k`, for every agent at once:
//! 1. true world outputs `p^j = R(φ^j)ᵀ C_y x^j`, prediction errors `e^j = p̃^j − p^j`;
//! 2. trigger test on the predictions, `η̃^i = R(φ^i) Σ_j L_ij (r^j − p̃^j)`; a message
//!    sets every holder's estimate of the sender to the truth (fixpoint mode
//!    repeats the test on the updated estimates);
//! 3. `η̂^i = R(φ^i) Σ_j L_ij (r^j − p̂^j)` (eq. (4)), `u^i = F_x(θ^i)x^i + F_ζ(θ^i)ζ^i` (eq. (7));
//! 4. plant `x⁺ = A(θ)x + B_u u + B_w w`, `ζ⁺ = ζ + η̂` (eq. (6)),
//!    `z̃⁺ = −α_z z̃ + β_z (R(φ)r − y)` (eq. (10)), `φ⁺ = φ + c_φᵀx`;
//! 5. the estimator's predictions for `k + 1`.
//!
//! Sparse graphs cost `O(N + E)` per step; a complete graph with one common edge
//! weight costs `O(N)` (`Σ_j L_ij v_j = w(N v_i − Σ_j v_j)`); the CLE's network
//! estimate is computed once per step, since every agent holds the same one.

use crate::error::{Error, Result};
use crate::estimator::{CleHeading, EstimatorKind};
use crate::gains::Gains;
use crate::graph::Graph;
use crate::metrics::{Metrics, Observer, StepView};
use crate::model::{LpvModel, Scheduling};
use crate::trigger::{violated, TriggerMode};
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// A rectangular disturbance pulse on one channel of one agent's `w`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Agent (0-based here; 1-based in files).
    pub agent: usize,
    /// Channel of `w` (0-based here; 1-based in files).
    pub channel: usize,
    /// Value while active.
    pub value: f64,
    /// Start time in seconds (inclusive).
    pub from: f64,
    /// End time in seconds (inclusive).
    pub to: f64,
}

/// Everything a run needs besides model, graph and gains.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Final time `T` in seconds; `K = T/Ts + 1` samples.
    pub t_final: f64,
    /// Trigger level `σ`.
    pub sigma: f64,
    /// Filter `α_z` (performance output).
    pub alpha_z: f64,
    /// Filter `β_z`.
    pub beta_z: f64,
    /// Whether `f = [r; w]` (ℓ2 ratio) or `f = r`.
    pub include_disturbance: bool,
    /// Trigger iteration.
    pub trigger: TriggerMode,
    /// CLE heading variant.
    pub cle_heading: CleHeading,
    /// Controller scheduling outside Θ.
    pub controller: Scheduling,
    /// Constant world-frame references, one row of `ny` per agent.
    pub references: Vec<Vec<f64>>,
    /// Reference changes: from time `t` (s) on, the rows given (N × ny).
    pub reference_changes: Vec<(f64, Vec<Vec<f64>>)>,
    /// Initial states, one row of `nx` per agent.
    pub initial_state: Vec<Vec<f64>>,
    /// Initial headings (rad), one per agent (ignored without a rotating frame).
    pub initial_heading: Vec<f64>,
    /// Disturbance pulses.
    pub disturbances: Vec<Disturbance>,
    /// Exogenous signals per step, replacing references, pulses and the
    /// scheduling map (used by `verify` for the ℓ2 test of Theorem 1).
    pub exogenous: Option<Exogenous>,
}

/// Per-step exogenous signals (`K` steps): references, disturbances and,
/// optionally, a scheduling sequence common to all agents (homogeneous
/// scheduling, Assumption 1) that replaces `θ = C_θ x` in plant and controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Exogenous {
    /// `r_k`, `K × (N·ny)`, agent-major within a step.
    pub r: Vec<f64>,
    /// `w_k`, `K × (N·nw)`.
    pub w: Vec<f64>,
    /// `θ_k`, `K × nθ`, common to all agents (None: `θ = C_θ x`).
    pub theta: Option<Vec<f64>>,
}

impl SimConfig {
    /// A configuration with zero references, states and no disturbances, the clean
    /// semantics (fixpoint trigger, CLE heading estimate, clamped controller).
    pub fn new(n: usize, model: &LpvModel, t_final: f64, sigma: f64) -> Self {
        SimConfig {
            t_final,
            sigma,
            alpha_z: 0.01,
            beta_z: 0.1,
            include_disturbance: false,
            trigger: TriggerMode::Fixpoint,
            cle_heading: CleHeading::Estimate,
            controller: Scheduling::Clamp,
            references: vec![vec![0.0; model.ny()]; n],
            reference_changes: vec![],
            initial_state: vec![vec![0.0; model.nx()]; n],
            initial_heading: vec![0.0; n],
            disturbances: vec![],
            exogenous: None,
        }
    }

    /// Number of samples `K = T/Ts + 1`.
    pub fn steps(&self, ts: f64) -> usize {
        (self.t_final / ts + 1e-9).floor() as usize + 1
    }

    /// Checks sizes and ranges against model and graph; errors name the item.
    pub fn validate(&self, model: &LpvModel, graph: &Graph, est: EstimatorKind) -> Result<()> {
        let n = graph.n();
        let e = |m: String| Err(Error::Simulation(m));
        if !(self.t_final.is_finite() && self.t_final > 0.0) {
            return e(format!("t_final must be > 0 (got {})", self.t_final));
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return e(format!("sigma must be > 0 (got {})", self.sigma));
        }
        if est == EstimatorKind::Cle && !graph.is_complete() {
            return e(format!(
                "the closed-loop estimator (cle) needs a complete graph: every agent simulates \
                 the whole network, but this {:?} graph on {n} agents is not complete; use zoh \
                 or ole",
                graph.kind()
            ));
        }
        let rows = |what: &str, r: &[Vec<f64>], width: usize| -> Result<()> {
            if r.len() != n {
                return Err(Error::Simulation(format!(
                    "{what} has {} rows, expected one per agent (N = {n})",
                    r.len()
                )));
            }
            for (i, row) in r.iter().enumerate() {
                if row.len() != width {
                    return Err(Error::Simulation(format!(
                        "{what}: row of agent {} has {} values, expected {width}",
                        i + 1,
                        row.len()
                    )));
                }
                if row.iter().any(|v| !v.is_finite()) {
                    return Err(Error::Simulation(format!(
                        "{what}: row of agent {} has a non-finite value",
                        i + 1
                    )));
                }
            }
            Ok(())
        };
        rows("reference", &self.references, model.ny())?;
        for (t, r) in &self.reference_changes {
            if !(t.is_finite() && *t >= 0.0 && *t <= self.t_final) {
                return e(format!(
                    "a reference change at t = {t} lies outside the run [0, {}]",
                    self.t_final
                ));
            }
            rows(&format!("reference change at t = {t}"), r, model.ny())?;
        }
        rows("initial_state", &self.initial_state, model.nx())?;
        if self.initial_heading.len() != n || self.initial_heading.iter().any(|v| !v.is_finite()) {
            return e(format!(
                "initial_heading needs {n} finite values, got {}",
                self.initial_heading.len()
            ));
        }
        for (k, d) in self.disturbances.iter().enumerate() {
            let k = k + 1;
            if d.agent >= n {
                return e(format!(
                    "disturbance {k}: agent {} does not exist (agents are 1..{n})",
                    d.agent + 1
                ));
            }
            if d.channel >= model.nw() {
                return e(format!(
                    "disturbance {k}: channel {} does not exist (w has channels 1..{})",
                    d.channel + 1,
                    model.nw()
                ));
            }
            if !(d.value.is_finite() && d.from.is_finite() && d.to.is_finite()) {
                return e(format!("disturbance {k}: value and window must be finite"));
            }
            if d.from > d.to {
                return e(format!(
                    "disturbance {k}: window from = {} is after to = {}",
                    d.from, d.to
                ));
            }
            if d.from < 0.0 || d.to > self.t_final {
                return e(format!(
                    "disturbance {k}: window [{}, {}] lies outside the run [0, {}]",
                    d.from, d.to, self.t_final
                ));
            }
        }
        if let Some(x) = &self.exogenous {
            let kk = self.steps(model.ts);
            if x.r.len() != kk * n * model.ny() || x.w.len() != kk * n * model.nw() {
                return e(format!(
                    "exogenous signals need {kk} steps of N·ny = {} references and N·nw = {} \
                     disturbances",
                    n * model.ny(),
                    n * model.nw()
                ));
            }
            if let Some(th) = &x.theta {
                if th.len() != kk * model.ntheta() {
                    return e(format!("exogenous θ needs {kk} × nθ values"));
                }
            }
            if x.r.iter().chain(&x.w).any(|v| !v.is_finite()) {
                return e("exogenous signals must be finite".into());
            }
        }
        Ok(())
    }
}

/// The Laplacian product `out_i = Σ_j L_ij v_j` on blocks of width `w`
/// (eq. (4)): `O(N + E)` on sparse graphs, `O(N)` on a complete graph with one
/// common weight `c`, where `Σ_j L_ij v_j = c·(N·v_i − Σ_j v_j)`.
struct Laplacian<'a> {
    g: &'a Graph,
    complete: Option<f64>,
    w: usize,
}

impl<'a> Laplacian<'a> {
    fn new(g: &'a Graph, w: usize) -> Self {
        Laplacian {
            g,
            complete: g.uniform_complete_weight(),
            w,
        }
    }

    fn apply(&self, v: &[f64], out: &mut [f64]) {
        let (n, w) = (self.g.n(), self.w);
        if let Some(c) = self.complete {
            let mut sum = [0.0f64; 8];
            let mut big = Vec::new();
            let sum: &mut [f64] = if w <= 8 {
                &mut sum[..w]
            } else {
                big.resize(w, 0.0);
                &mut big
            };
            for vi in v.chunks_exact(w) {
                for (s, x) in sum.iter_mut().zip(vi) {
                    *s += x;
                }
            }
            let nf = n as f64;
            for (oi, vi) in out.chunks_exact_mut(w).zip(v.chunks_exact(w)) {
                for q in 0..w {
                    oi[q] = c * (nf * vi[q] - sum[q]);
                }
            }
            return;
        }
        match w {
            1 => self.apply_sparse::<1>(v, out),
            2 => self.apply_sparse::<2>(v, out),
            3 => self.apply_sparse::<3>(v, out),
            4 => self.apply_sparse::<4>(v, out),
            _ => {
                for i in 0..n {
                    let d = self.g.degree(i);
                    let oi = &mut out[i * w..(i + 1) * w];
                    for q in 0..w {
                        oi[q] = d * v[i * w + q];
                    }
                    for &(j, wij) in self.g.stored_neighbors(i) {
                        let vj = &v[j * w..(j + 1) * w];
                        for q in 0..w {
                            oi[q] -= wij * vj[q];
                        }
                    }
                }
            }
        }
    }

    /// The sparse product with a block width known at compile time.
    fn apply_sparse<const W: usize>(&self, v: &[f64], out: &mut [f64]) {
        let blocks: &[[f64; W]] = as_blocks(v);
        let outb: &mut [[f64; W]] = as_blocks_mut(out);
        for (i, oi) in outb.iter_mut().enumerate() {
            let d = self.g.degree(i);
            let mut acc = [0.0; W];
            for q in 0..W {
                acc[q] = d * blocks[i][q];
            }
            for &(j, wij) in self.g.stored_neighbors(i) {
                let vj = &blocks[j];
                for q in 0..W {
                    acc[q] -= wij * vj[q];
                }
            }
            *oi = acc;
        }
    }

    /// `out += L·Δv` where `Δv` is non-zero only at the agents `idx` (values
    /// `dv`, `w` per agent): `O(Σ deg)` on sparse graphs, `O(N)` on a complete one.
    fn add_delta(&self, idx: &[usize], dv: &[f64], out: &mut [f64]) {
        let w = self.w;
        if let Some(c) = self.complete {
            let nf = self.g.n() as f64;
            let mut sum = vec![0.0; w];
            for d in dv.chunks_exact(w) {
                for q in 0..w {
                    sum[q] += d[q];
                }
            }
            for o in out.chunks_exact_mut(w) {
                for q in 0..w {
                    o[q] -= c * sum[q];
                }
            }
            for (&i, d) in idx.iter().zip(dv.chunks_exact(w)) {
                for q in 0..w {
                    out[i * w + q] += c * nf * d[q];
                }
            }
            return;
        }
        for (&i, d) in idx.iter().zip(dv.chunks_exact(w)) {
            let di = self.g.degree(i);
            for q in 0..w {
                out[i * w + q] += di * d[q];
            }
            for &(j, wij) in self.g.stored_neighbors(i) {
                for q in 0..w {
                    out[j * w + q] -= wij * d[q];
                }
            }
        }
    }
}

#[inline]
fn sq(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

/// `&[f64]` (length a multiple of `W`) as `&[[f64; W]]`.
fn as_blocks<const W: usize>(v: &[f64]) -> &[[f64; W]] {
    let (blocks, rest) = v.as_chunks::<W>();
    debug_assert!(rest.is_empty());
    blocks
}

/// `&mut [f64]` as `&mut [[f64; W]]`.
fn as_blocks_mut<const W: usize>(v: &mut [f64]) -> &mut [[f64; W]] {
    let (blocks, rest) = v.as_chunks_mut::<W>();
    debug_assert!(rest.is_empty());
    blocks
}

/// Agents per parallel task.
const CHUNK: usize = 1024;
/// Below this many agents the per-agent loops run on the calling thread.
pub const PARALLEL_MIN_AGENTS: usize = 4096;

/// `v ← R(φ)·v` on pairs with precomputed `(cos φ, sin φ)`.
#[inline]
fn rot_into(cs: (f64, f64), v: &mut [f64]) {
    let (c, s) = cs;
    for pair in v.chunks_exact_mut(2) {
        let (a, b) = (pair[0], pair[1]);
        pair[0] = c * a + s * b;
        pair[1] = -s * a + c * b;
    }
}

/// `v ← R(φ)ᵀ·v` on pairs with precomputed `(cos φ, sin φ)`.
#[inline]
fn rot_world(cs: (f64, f64), v: &mut [f64]) {
    rot_into((cs.0, -cs.1), v);
}

/// The model evaluated for simulation, without allocation per step.
///
/// The vertex matrices are stacked row-major, `[A^1 … A^s]` and
/// `[F^1 … F^s]` with `F^l = [F_x^l F_ζ^l]`, so that `Σ_l α_l M^l v` is one
/// dot product per row with the stacked vector `α ⊗ v`; matrices that do not
/// depend on θ are applied once instead of once per vertex.
#[derive(Clone)]
struct Eval<'a> {
    model: &'a LpvModel,
    clamp: bool,
    nx: usize,
    s: usize,
    a_rows: Vec<f64>,
    bu_rows: Vec<f64>,
    bw_rows: Vec<f64>,
    cy_rows: Vec<f64>,
    f_rows: Vec<f64>,
    cy_const: bool,
    bu_const: bool,
    bw_const: bool,
    c_phi: Vec<f64>,
    theta: Vec<f64>,
    fixed_theta: bool,
    fixed_buf: Vec<f64>,
    zbuf: Vec<f64>,
}

/// Row-major `[M^1 … M^s]` (or just `M^1` when `single`).
fn stack_rows(ms: &[&DMatrix<f64>], single: bool) -> Vec<f64> {
    let ms = if single { &ms[..1] } else { ms };
    let (r, c) = ms[0].shape();
    let mut out = Vec::with_capacity(r * c * ms.len());
    for i in 0..r {
        for m in ms {
            for j in 0..c {
                out.push(m[(i, j)]);
            }
        }
    }
    out
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for q in 0..4 {
            acc[q] += x[q] * y[q];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `out[r] = rows[r]·z` (add when `add`).
#[inline]
fn rows_times(rows: &[f64], z: &[f64], out: &mut [f64], add: bool) {
    let w = z.len();
    for (o, row) in out.iter_mut().zip(rows.chunks_exact(w)) {
        let v = dot(row, z);
        if add {
            *o += v;
        } else {
            *o = v;
        }
    }
}

/// `buf = α ⊗ v` (vertex-major).
#[inline]
fn kron_into(alpha: &[f64], v: &[f64], buf: &mut [f64]) {
    let n = v.len();
    for (l, a) in alpha.iter().enumerate() {
        for (b, x) in buf[l * n..(l + 1) * n].iter_mut().zip(v) {
            *b = a * x;
        }
    }
}

impl<'a> Eval<'a> {
    fn new(model: &'a LpvModel, gains: &'a Gains, controller: Scheduling) -> Self {
        let v = &model.vertices;
        let all = |f: &dyn Fn(&crate::model::VertexMatrices) -> &DMatrix<f64>| {
            v.iter().all(|m| f(m) == f(&v[0]))
        };
        let (cy_const, bu_const, bw_const) = (all(&|m| &m.cy), all(&|m| &m.bu), all(&|m| &m.bw));
        let pick =
            |f: &dyn Fn(&crate::model::VertexMatrices) -> &DMatrix<f64>| -> Vec<&DMatrix<f64>> {
                v.iter().map(f).collect()
            };
        let f_full: Vec<DMatrix<f64>> = gains
            .vertices
            .iter()
            .map(|g| {
                let mut f = DMatrix::zeros(g.fx.nrows(), g.fx.ncols() + g.fzeta.ncols());
                f.columns_mut(0, g.fx.ncols()).copy_from(&g.fx);
                f.columns_mut(g.fx.ncols(), g.fzeta.ncols())
                    .copy_from(&g.fzeta);
                f
            })
            .collect();
        let f_refs: Vec<&DMatrix<f64>> = f_full.iter().collect();
        let (nx, nu, nw, ny, s) = (model.nx(), model.nu(), model.nw(), model.ny(), v.len());
        Eval {
            model,
            clamp: controller == Scheduling::Clamp,
            nx,
            s,
            a_rows: stack_rows(&pick(&|m| &m.a), false),
            bu_rows: stack_rows(&pick(&|m| &m.bu), bu_const),
            bw_rows: stack_rows(&pick(&|m| &m.bw), bw_const),
            cy_rows: stack_rows(&pick(&|m| &m.cy), cy_const),
            f_rows: stack_rows(&f_refs, false),
            cy_const,
            bu_const,
            bw_const,
            c_phi: model
                .heading_rate
                .as_ref()
                .map_or(vec![0.0; nx], |c| c.iter().copied().collect()),
            theta: vec![0.0; model.ntheta()],
            fixed_theta: false,
            fixed_buf: vec![0.0; model.ntheta()],
            zbuf: vec![0.0; s * (nx + ny).max(nu).max(nw)],
        }
    }

    /// Plant convex coordinates at `θ = C_θ x` (or the common exogenous θ)
    /// into `alpha`; `true` when θ ∈ Θ.
    fn coords(&mut self, x: &[f64], alpha: &mut [f64]) -> bool {
        if self.fixed_theta {
            self.theta.copy_from_slice(&self.fixed_buf);
        } else {
            self.model.scheduling_into(x, &mut self.theta);
        }
        self.model
            .convex_coordinates_into(&self.theta, false, alpha);
        self.model.contains(&self.theta)
    }

    /// Controller coordinates (clamped or extrapolated) for the last `coords` call.
    fn control_coords(&self, alpha_plant: &[f64], alpha_c: &mut [f64]) {
        if self.clamp && !self.model.contains(&self.theta) {
            self.model
                .convex_coordinates_into(&self.theta, true, alpha_c);
        } else {
            alpha_c.copy_from_slice(alpha_plant);
        }
    }

    /// `out = C_y(α) x`.
    fn output(&mut self, alpha: &[f64], x: &[f64], out: &mut [f64]) {
        if self.cy_const {
            rows_times(&self.cy_rows, x, out, false);
        } else {
            let z = &mut self.zbuf[..self.s * self.nx];
            kron_into(alpha, x, z);
            rows_times(&self.cy_rows, z, out, false);
        }
    }

    /// `u = Σ_l α_l (F_x^l x + F_ζ^l ζ)` (eq. (7)–(8)).
    fn control(&mut self, alpha_c: &[f64], x: &[f64], zeta: &[f64], u: &mut [f64]) {
        let (nx, ny) = (x.len(), zeta.len());
        let w = nx + ny;
        let z = &mut self.zbuf[..self.s * w];
        for (l, a) in alpha_c.iter().enumerate() {
            let zl = &mut z[l * w..(l + 1) * w];
            for (b, v) in zl[..nx].iter_mut().zip(x) {
                *b = a * v;
            }
            for (b, v) in zl[nx..].iter_mut().zip(zeta) {
                *b = a * v;
            }
        }
        rows_times(&self.f_rows, z, u, false);
    }

    /// `out = A(α)x + B_u(α)u + B_w(α)w`.
    fn advance(&mut self, alpha: &[f64], x: &[f64], u: &[f64], w: Option<&[f64]>, out: &mut [f64]) {
        let z = &mut self.zbuf[..self.s * self.nx];
        kron_into(alpha, x, z);
        rows_times(&self.a_rows, z, out, false);
        if self.bu_const {
            rows_times(&self.bu_rows, u, out, true);
        } else {
            let z = &mut self.zbuf[..self.s * u.len()];
            kron_into(alpha, u, z);
            rows_times(&self.bu_rows, z, out, true);
        }
        if let Some(w) = w {
            if self.bw_const {
                rows_times(&self.bw_rows, w, out, true);
            } else {
                let z = &mut self.zbuf[..self.s * w.len()];
                kron_into(alpha, w, z);
                rows_times(&self.bw_rows, z, out, true);
            }
        }
    }

    fn heading_step(&self, x: &[f64]) -> f64 {
        dot(&self.c_phi, x)
    }
}

/// Simulates the network with one estimator; `observer` sees every step.
pub fn simulate(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    model.validate()?;
    gains.validate_for(model)?;
    cfg.validate(model, graph, estimator)?;
    // Monomorphize on the output width so that the many per-agent loops over
    // `0..ny` unroll (ny = 2 for planar formations).
    match model.ny() {
        1 => run::<1>(model, graph, gains, cfg, estimator, observer),
        2 => run::<2>(model, graph, gains, cfg, estimator, observer),
        3 => run::<3>(model, graph, gains, cfg, estimator, observer),
        4 => run::<4>(model, graph, gains, cfg, estimator, observer),
        _ => run::<0>(model, graph, gains, cfg, estimator, observer),
    }
}

/// The simulation loop; `NY` is the output width when known at compile time
/// (0: read it from the model).
fn run<const NY: usize>(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    let started = Instant::now();
    let n = graph.n();
    let ny = if NY == 0 { model.ny() } else { NY };
    let (nx, nu, nw) = (model.nx(), model.nu(), model.nw());
    let ns = model.n_vertices();
    let frame = model.has_frame();
    let kk = cfg.steps(model.ts);
    let ts = model.ts;
    let lap = Laplacian::new(graph, ny);
    let mut ev = Eval::new(model, gains, cfg.controller);
    let predicts_state = estimator != EstimatorKind::Zoh;
    // Per-agent work runs on rayon's pool for large N; every agent's arithmetic
    // is the same either way, so the results do not depend on it (bit for bit).
    let parallel = n >= PARALLEL_MIN_AGENTS && rayon::current_num_threads() > 1;
    let details = observer.wants_details();
    const NO_ROT: (f64, f64) = (1.0, 0.0);

    // True states.
    let mut x: Vec<f64> = cfg.initial_state.concat();
    let mut phi: Vec<f64> = if frame {
        cfg.initial_heading.clone()
    } else {
        vec![0.0; n]
    };
    let mut zeta = vec![0.0; n * ny];
    let mut ztil = vec![0.0; n * ny];
    let mut r: Vec<f64> = cfg.references.concat();
    // Per step: plant coordinates, heading trig, own-frame and world outputs, input.
    let mut alpha = vec![0.0; n * ns];
    let mut trig = vec![NO_ROT; n];
    let mut y = vec![0.0; n * ny];
    let mut p = vec![0.0; n * ny];
    let mut u = vec![0.0; n * nu];

    // Shared estimates: post-message (hat) and predictions (tilde, with trig of φ̃).
    let mut p_hat = vec![0.0; n * ny];
    let mut p_til = vec![0.0; n * ny];
    let (mut x_hat, mut phi_hat, mut zeta_hat) = (x.clone(), phi.clone(), zeta.clone());
    let (mut x_til, mut phi_til, mut zeta_til) = (x.clone(), phi.clone(), zeta.clone());
    let mut trig_til = vec![NO_ROT; n];
    let mut alpha_hat = vec![0.0; ns];
    if let Some(th) = cfg.exogenous.as_ref().and_then(|x| x.theta.as_ref()) {
        ev.fixed_theta = true;
        ev.fixed_buf.copy_from_slice(&th[..model.ntheta()]);
    }
    // Initial predictions equal the true initial state (known to all; no message).
    for i in 0..n {
        ev.coords(&x[i * nx..(i + 1) * nx], &mut alpha_hat);
        if frame {
            trig_til[i] = {
                let (s, c) = phi[i].sin_cos();
                (c, s)
            };
        }
        let pi = &mut p_til[i * ny..(i + 1) * ny];
        ev.output(&alpha_hat, &x[i * nx..(i + 1) * nx], pi);
        rot_world(trig_til[i], pi);
    }

    let mut sent = vec![false; n];
    let mut dv: Vec<f64> = Vec::new();
    let mut candidates: Vec<usize> = Vec::new();
    let mut mark = vec![false; n];
    let mut v = vec![0.0; n * ny];
    let mut lap_hat = vec![0.0; n * ny];
    let mut lap_true = vec![0.0; n * ny];
    let mut lap_z = vec![0.0; n * ny];
    let mut w = vec![0.0; n * nw];
    let mut w_active = vec![false; n];
    let mut err_sq = vec![0.0; n];
    let mut eta_sq = vec![0.0; n];
    let mut events_per_agent = vec![0u64; n];
    let mut sum_eta = 0.0;
    let (mut z2, mut f2) = (0.0, 0.0);
    let mut outside = 0usize;
    let mut changes = cfg.reference_changes.clone();
    changes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut next_change = 0;
    let mut r_sq = sq(&r);
    let windows: Vec<(usize, usize)> = cfg
        .disturbances
        .iter()
        .map(|d| {
            let a = (d.from / ts - 1e-9).ceil().max(0.0) as usize;
            let b = (d.to / ts + 1e-9).floor() as usize;
            (a, b)
        })
        .collect();
    let err2 =
        |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };

    for k in 0..kk {
        let t = k as f64 * ts;
        while next_change < changes.len() && changes[next_change].0 <= t + 1e-9 * ts {
            r = changes[next_change].1.concat();
            r_sq = sq(&r);
            next_change += 1;
        }
        // Disturbances active at t_k.
        if let Some(ex) = &cfg.exogenous {
            r.copy_from_slice(&ex.r[k * n * ny..(k + 1) * n * ny]);
            r_sq = sq(&r);
            w.copy_from_slice(&ex.w[k * n * nw..(k + 1) * n * nw]);
            for i in 0..n {
                w_active[i] = w[i * nw..(i + 1) * nw].iter().any(|v| *v != 0.0);
            }
            if let Some(th) = &ex.theta {
                let nt = model.ntheta();
                ev.fixed_theta = true;
                ev.fixed_buf.copy_from_slice(&th[k * nt..(k + 1) * nt]);
            }
        }
        let any_w = !windows.is_empty() || cfg.exogenous.is_some();
        if !windows.is_empty() && cfg.exogenous.is_none() {
            w.fill(0.0);
            w_active.fill(false);
            for (d, &(a, b)) in cfg.disturbances.iter().zip(&windows) {
                if k >= a && k <= b {
                    w[d.agent * nw + d.channel] += d.value;
                    w_active[d.agent] = true;
                }
            }
        }
        // 1. Scheduling, outputs and inputs from the true state (u depends on step k only).
        let step1 = |ev: &mut Eval<'_>,
                     i0: usize,
                     ac: &mut [f64],
                     uc: &mut [f64],
                     tc: &mut [(f64, f64)],
                     yc: &mut [f64],
                     pc: &mut [f64]|
         -> bool {
            let mut alpha_c = vec![0.0; ns];
            let mut outside = false;
            for li in 0..tc.len() {
                let i = i0 + li;
                let xi = &x[i * nx..(i + 1) * nx];
                let ai = &mut ac[li * ns..(li + 1) * ns];
                outside |= !ev.coords(xi, ai);
                ev.control_coords(ai, &mut alpha_c);
                ev.control(
                    &alpha_c,
                    xi,
                    &zeta[i * ny..(i + 1) * ny],
                    &mut uc[li * nu..(li + 1) * nu],
                );
                if frame {
                    let (s, c) = phi[i].sin_cos();
                    tc[li] = (c, s);
                }
                let yi = &mut yc[li * ny..(li + 1) * ny];
                ev.output(ai, xi, yi);
                let pi = &mut pc[li * ny..(li + 1) * ny];
                pi.copy_from_slice(yi);
                rot_world(tc[li], pi);
            }
            outside
        };
        let any_outside = if parallel {
            alpha
                .par_chunks_mut(ns * CHUNK)
                .zip(u.par_chunks_mut(nu * CHUNK))
                .zip(trig.par_chunks_mut(CHUNK))
                .zip(y.par_chunks_mut(ny * CHUNK))
                .zip(p.par_chunks_mut(ny * CHUNK))
                .enumerate()
                .map_init(
                    || ev.clone(),
                    |ev, (c, ((((ac, uc), tc), yc), pc))| step1(ev, c * CHUNK, ac, uc, tc, yc, pc),
                )
                .reduce(|| false, |a, b| a || b)
        } else {
            step1(&mut ev, 0, &mut alpha, &mut u, &mut trig, &mut y, &mut p)
        };
        if any_outside {
            outside += 1;
        }
        // 2. Trigger test on the predictions (rotations keep norms: world frame).
        for q in 0..n * ny {
            v[q] = r[q] - p_til[q];
        }
        lap.apply(&v, &mut lap_hat);
        p_hat.copy_from_slice(&p_til);
        let mut round: Vec<usize> = Vec::new();
        for i in 0..n {
            let s = ny * i..ny * (i + 1);
            sent[i] = violated(
                err2(&p_til[s.clone()], &p[s.clone()]),
                sq(&lap_hat[s]),
                cfg.sigma,
            );
            if sent[i] {
                round.push(i);
            }
        }
        // Messages set the estimates to the truth; L(r − p̂) is updated
        // incrementally. Fixpoint: retest the agents whose η̂ changed (the
        // neighbours of this round's senders) until nobody new violates.
        while !round.is_empty() {
            dv.clear();
            for &i in &round {
                for q in i * ny..(i + 1) * ny {
                    dv.push(p_hat[q] - p[q]);
                    p_hat[q] = p[q];
                }
            }
            lap.add_delta(&round, &dv, &mut lap_hat);
            if cfg.trigger != TriggerMode::Fixpoint {
                break;
            }
            candidates.clear();
            if lap.complete.is_some() {
                candidates.extend((0..n).filter(|&j| !sent[j]));
            } else {
                for &i in &round {
                    for &(j, _) in graph.stored_neighbors(i) {
                        if !sent[j] && !mark[j] {
                            mark[j] = true;
                            candidates.push(j);
                        }
                    }
                }
                candidates.sort_unstable();
                for &j in &candidates {
                    mark[j] = false;
                }
            }
            round.clear();
            for &j in &candidates {
                let s = ny * j..ny * (j + 1);
                if violated(
                    err2(&p_hat[s.clone()], &p[s.clone()]),
                    sq(&lap_hat[s]),
                    cfg.sigma,
                ) {
                    round.push(j);
                }
            }
            for &j in &round {
                sent[j] = true;
            }
        }
        // lap_hat = L(r − p̂) in the world frame; the post-message estimator state.
        for i in 0..n {
            if sent[i] {
                events_per_agent[i] += 1;
            }
        }
        if predicts_state {
            for i in 0..n {
                let xs = i * nx..(i + 1) * nx;
                let ys = i * ny..(i + 1) * ny;
                if sent[i] {
                    x_hat[xs.clone()].copy_from_slice(&x[xs]);
                    phi_hat[i] = phi[i];
                    zeta_hat[ys.clone()].copy_from_slice(&zeta[ys]);
                } else {
                    x_hat[xs.clone()].copy_from_slice(&x_til[xs]);
                    phi_hat[i] = phi_til[i];
                    zeta_hat[ys.clone()].copy_from_slice(&zeta_til[ys]);
                }
            }
        }
        // 3. Metrics: true formation error and performance output z = L z̃.
        for q in 0..n * ny {
            v[q] = r[q] - p[q];
        }
        lap.apply(&v, &mut lap_true);
        let eta_norm = sq(&lap_true).sqrt();
        sum_eta += eta_norm;
        lap.apply(&ztil, &mut lap_z);
        z2 += sq(&lap_z);
        f2 += r_sq + if cfg.include_disturbance { sq(&w) } else { 0.0 };

        if details {
            for i in 0..n {
                let s = ny * i..ny * (i + 1);
                err_sq[i] = err2(&p_hat[s.clone()], &p[s.clone()]);
                eta_sq[i] = sq(&lap_hat[s]);
            }
        }
        observer.step(&StepView {
            k,
            t,
            eta_norm,
            sent: &sent,
            positions: &p,
            headings: &phi,
            outside_theta: any_outside,
            estimates: &p_hat,
            error_sq: &err_sq,
            eta_hat_sq: &eta_sq,
            zeta: &zeta,
            zeta_hat: &zeta_hat,
        });

        // 5. Predictions for k + 1 from the estimates of step k.
        match estimator {
            EstimatorKind::Zoh => p_til.copy_from_slice(&p_hat),
            EstimatorKind::Ole | EstimatorKind::Cle => {
                let cle = estimator == EstimatorKind::Cle;
                let predict = |ev: &mut Eval<'_>,
                               j0: usize,
                               xt: &mut [f64],
                               zt: &mut [f64],
                               pht: &mut [f64],
                               tt: &mut [(f64, f64)],
                               pt: &mut [f64]| {
                    let (mut alpha_hat, mut alpha_c) = (vec![0.0; ns], vec![0.0; ns]);
                    let (mut u_hat, mut x_next, mut buf_y) =
                        (vec![0.0; nu], vec![0.0; nx], vec![0.0; ny]);
                    for lj in 0..tt.len() {
                        let j = j0 + lj;
                        let xh = &x_hat[j * nx..(j + 1) * nx];
                        ev.coords(xh, &mut alpha_hat);
                        if cle {
                            ev.control_coords(&alpha_hat, &mut alpha_c);
                            ev.control(&alpha_c, xh, &zeta_hat[j * ny..(j + 1) * ny], &mut u_hat);
                        } else {
                            u_hat.fill(0.0);
                        }
                        ev.advance(&alpha_hat, xh, &u_hat, None, &mut x_next);
                        if cle {
                            // ζ̃ = ζ̂ + R(φ̄) Σ_l L_jl (r^l − p̂^l)
                            buf_y.copy_from_slice(&lap_hat[j * ny..(j + 1) * ny]);
                            let mut scale = 1.0;
                            if frame {
                                match cfg.cle_heading {
                                    CleHeading::Published if k == 0 => scale = 0.0,
                                    CleHeading::Published => rot_into(tt[lj], &mut buf_y),
                                    CleHeading::Estimate => {
                                        let cs = if sent[j] { trig[j] } else { tt[lj] };
                                        rot_into(cs, &mut buf_y)
                                    }
                                }
                            }
                            for q in 0..ny {
                                zt[lj * ny + q] = zeta_hat[j * ny + q] + scale * buf_y[q];
                            }
                        }
                        pht[lj] = phi_hat[j] + ev.heading_step(xh);
                        xt[lj * nx..(lj + 1) * nx].copy_from_slice(&x_next);
                        ev.coords(&x_next, &mut alpha_hat);
                        let pj = &mut pt[lj * ny..(lj + 1) * ny];
                        ev.output(&alpha_hat, &x_next, pj);
                        if frame {
                            let (s, c) = pht[lj].sin_cos();
                            tt[lj] = (c, s);
                            rot_world(tt[lj], pj);
                        }
                    }
                };
                if parallel {
                    x_til
                        .par_chunks_mut(nx * CHUNK)
                        .zip(zeta_til.par_chunks_mut(ny * CHUNK))
                        .zip(phi_til.par_chunks_mut(CHUNK))
                        .zip(trig_til.par_chunks_mut(CHUNK))
                        .zip(p_til.par_chunks_mut(ny * CHUNK))
                        .enumerate()
                        .for_each_init(
                            || ev.clone(),
                            |ev, (c, ((((xt, zt), pht), tt), pt))| {
                                predict(ev, c * CHUNK, xt, zt, pht, tt, pt)
                            },
                        );
                } else {
                    predict(
                        &mut ev,
                        0,
                        &mut x_til,
                        &mut zeta_til,
                        &mut phi_til,
                        &mut trig_til,
                        &mut p_til,
                    );
                }
            }
        }

        // 4. Plant, integrator, filter and heading updates.
        let plant = |ev: &mut Eval<'_>,
                     i0: usize,
                     xc: &mut [f64],
                     zc: &mut [f64],
                     ztc: &mut [f64],
                     pc: &mut [f64]| {
            let (mut x_next, mut buf_y) = (vec![0.0; nx], vec![0.0; ny]);
            for li in 0..pc.len() {
                let i = i0 + li;
                // z̃⁺ = −α_z z̃ + β_z (R(φ) r − y), y in the agent's own frame
                buf_y.copy_from_slice(&r[i * ny..(i + 1) * ny]);
                rot_into(trig[i], &mut buf_y);
                for q in 0..ny {
                    let zi = li * ny + q;
                    ztc[zi] = -cfg.alpha_z * ztc[zi] + cfg.beta_z * (buf_y[q] - y[i * ny + q]);
                }
                // ζ⁺ = ζ + η̂, η̂ = R(φ) L(r − p̂)
                buf_y.copy_from_slice(&lap_hat[i * ny..(i + 1) * ny]);
                rot_into(trig[i], &mut buf_y);
                for q in 0..ny {
                    zc[li * ny + q] += buf_y[q];
                }
                let wi = (any_w && w_active[i]).then(|| &w[i * nw..(i + 1) * nw]);
                let xi = &mut xc[li * nx..(li + 1) * nx];
                ev.advance(
                    &alpha[i * ns..(i + 1) * ns],
                    xi,
                    &u[i * nu..(i + 1) * nu],
                    wi,
                    &mut x_next,
                );
                if frame {
                    pc[li] += ev.heading_step(xi);
                }
                xi.copy_from_slice(&x_next);
            }
        };
        if parallel {
            x.par_chunks_mut(nx * CHUNK)
                .zip(zeta.par_chunks_mut(ny * CHUNK))
                .zip(ztil.par_chunks_mut(ny * CHUNK))
                .zip(phi.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each_init(
                    || ev.clone(),
                    |ev, (c, (((xc, zc), ztc), pc))| plant(ev, c * CHUNK, xc, zc, ztc, pc),
                );
        } else {
            plant(&mut ev, 0, &mut x, &mut zeta, &mut ztil, &mut phi);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(Error::Diverged(format!(
                "the state became non-finite at t = {t:.4} s with the {} estimator: the closed \
                 loop diverged (check the gains with `etfc verify`)",
                estimator.name()
            )));
        }
    }
    let events: u64 = events_per_agent.iter().sum();
    Ok(Metrics {
        estimator,
        agents: n,
        steps: kk,
        mean_eta: sum_eta / kk as f64,
        events,
        events_per_agent,
        rate: events as f64 / (n * kk) as f64,
        steps_outside_theta: outside,
        l2_ratio: if f2 > 0.0 { (z2 / f2).sqrt() } else { f64::NAN },
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}
