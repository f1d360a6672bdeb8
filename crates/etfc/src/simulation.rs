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
use crate::model::{rotate_into_frame, rotate_to_world, LpvModel, Scheduling};
use crate::trigger::{violated, TriggerMode};
use nalgebra::DMatrix;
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
        Ok(())
    }
}

/// `out_i = Σ_j L_ij v_j` for blocks of width `w` (eq. (4)'s Laplacian product).
fn laplacian_apply(g: &Graph, w: usize, v: &[f64], out: &mut [f64], scratch: &mut [f64]) {
    let n = g.n();
    if let Some(c) = g.uniform_complete_weight() {
        let sum = &mut scratch[..w];
        sum.fill(0.0);
        for i in 0..n {
            for q in 0..w {
                sum[q] += v[i * w + q];
            }
        }
        let nf = n as f64;
        for i in 0..n {
            for q in 0..w {
                out[i * w + q] = c * (nf * v[i * w + q] - sum[q]);
            }
        }
        return;
    }
    for i in 0..n {
        let d = g.degree(i);
        for q in 0..w {
            out[i * w + q] = d * v[i * w + q];
        }
        for &(j, wij) in g.neighbors(i) {
            for q in 0..w {
                out[i * w + q] -= wij * v[j * w + q];
            }
        }
    }
}

#[inline]
fn matvec_acc(out: &mut [f64], m: &DMatrix<f64>, x: &[f64], scale: f64) {
    let (r, c) = m.shape();
    let data = m.as_slice();
    for (j, &xj) in x.iter().enumerate().take(c) {
        let s = scale * xj;
        if s == 0.0 {
            continue;
        }
        let col = &data[j * r..(j + 1) * r];
        for (o, a) in out.iter_mut().zip(col) {
            *o += a * s;
        }
    }
}

#[inline]
fn sq(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

/// Per-agent model evaluation with scratch buffers (no allocation per step).
struct Agent<'a> {
    model: &'a LpvModel,
    gains: &'a Gains,
    controller: Scheduling,
    theta: Vec<f64>,
    alpha: Vec<f64>,
}

impl<'a> Agent<'a> {
    fn new(model: &'a LpvModel, gains: &'a Gains, controller: Scheduling) -> Self {
        Agent {
            model,
            gains,
            controller,
            theta: vec![0.0; model.ntheta()],
            alpha: vec![0.0; model.n_vertices()],
        }
    }

    /// Plant coordinates (unclipped) at `θ = C_θ x`; returns whether θ ∈ Θ.
    fn schedule(&mut self, x: &[f64]) -> bool {
        self.model.scheduling_into(x, &mut self.theta);
        self.model
            .convex_coordinates_into(&self.theta, false, &mut self.alpha);
        self.model.contains(&self.theta)
    }

    /// World output `R(φ)ᵀ C_y(θ) x` (call `schedule(x)` first).
    fn world_output(&self, x: &[f64], phi: f64, frame: bool, out: &mut [f64]) {
        self.frame_output(x, out);
        if frame {
            rotate_to_world(phi, out);
        }
    }

    /// Own-frame output `C_y(θ) x` (call `schedule(x)` first).
    fn frame_output(&self, x: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        for (a, v) in self.alpha.iter().zip(&self.model.vertices) {
            matvec_acc(out, &v.cy, x, *a);
        }
    }

    /// `u = F_x(θ) x + F_ζ(θ) ζ` with the controller's clamp/extrapolate rule.
    fn control(&self, x: &[f64], zeta: &[f64], u: &mut [f64], alpha_c: &mut [f64]) {
        let clamp = self.controller == Scheduling::Clamp;
        self.model
            .convex_coordinates_into(&self.theta, clamp, alpha_c);
        u.fill(0.0);
        for (a, v) in alpha_c.iter().zip(&self.gains.vertices) {
            matvec_acc(u, &v.fx, x, *a);
            matvec_acc(u, &v.fzeta, zeta, *a);
        }
    }

    /// `x⁺ = A(θ)x + B_u(θ)u + B_w(θ)w` at the plant coordinates.
    fn advance(&self, x: &[f64], u: &[f64], w: Option<&[f64]>, out: &mut [f64]) {
        out.fill(0.0);
        for (a, v) in self.alpha.iter().zip(&self.model.vertices) {
            matvec_acc(out, &v.a, x, *a);
            matvec_acc(out, &v.bu, u, *a);
            if let Some(w) = w {
                matvec_acc(out, &v.bw, w, *a);
            }
        }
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
    gains.validate_for(model)?;
    cfg.validate(model, graph, estimator)?;
    let started = Instant::now();
    let n = graph.n();
    let (nx, nu, ny, nw) = (model.nx(), model.nu(), model.ny(), model.nw());
    let frame = model.has_frame();
    let c_phi: Vec<f64> = model
        .heading_rate
        .as_ref()
        .map_or(vec![0.0; nx], |c| c.iter().copied().collect());
    let dot = |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(x, y)| x * y).sum() };
    let kk = cfg.steps(model.ts);
    let ts = model.ts;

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

    // Shared estimates: post-message (hat) and predictions (tilde).
    let mut p = vec![0.0; n * ny];
    let mut p_hat = vec![0.0; n * ny];
    let mut x_hat = x.clone();
    let mut phi_hat = phi.clone();
    let mut zeta_hat = zeta.clone();
    let mut x_til = x.clone();
    let mut phi_til = phi.clone();
    let mut zeta_til = zeta.clone();
    let mut p_til = vec![0.0; n * ny];

    let mut ag = Agent::new(model, gains, cfg.controller);
    let mut alpha_c = vec![0.0; model.n_vertices()];
    // Initial predictions equal the true initial state (known to all; no message).
    for i in 0..n {
        let xi = &x[i * nx..(i + 1) * nx];
        ag.schedule(xi);
        ag.world_output(xi, phi[i], frame, &mut p_til[i * ny..(i + 1) * ny]);
    }

    let mut sent = vec![false; n];
    let mut v = vec![0.0; n * ny];
    let mut lap = vec![0.0; n * ny];
    let mut scratch = vec![0.0; ny.max(1)];
    let mut w = vec![0.0; n * nw];
    let mut u = vec![0.0; nu];
    let mut buf_y = vec![0.0; ny];
    let mut rr = vec![0.0; ny];
    let mut err_sq = vec![0.0; n];
    let mut eta_sq = vec![0.0; n];
    let mut x_next = vec![0.0; nx];
    let mut zl = vec![0.0; n * ny];
    let mut events_per_agent = vec![0u64; n];
    let mut sum_eta = 0.0;
    let (mut z2, mut f2) = (0.0, 0.0);
    let mut outside = 0usize;
    let mut changes = cfg.reference_changes.clone();
    changes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut next_change = 0;
    let r_sq_of = |r: &[f64]| sq(r);
    let mut r_sq = r_sq_of(&r);
    let windows: Vec<(usize, usize)> = cfg
        .disturbances
        .iter()
        .map(|d| {
            let a = (d.from / ts - 1e-9).ceil().max(0.0) as usize;
            let b = (d.to / ts + 1e-9).floor() as usize;
            (a, b)
        })
        .collect();

    for k in 0..kk {
        let t = k as f64 * ts;
        while next_change < changes.len() && changes[next_change].0 <= t + 1e-9 * ts {
            r = changes[next_change].1.concat();
            r_sq = r_sq_of(&r);
            next_change += 1;
        }
        // Disturbances active at t_k.
        w.fill(0.0);
        for (d, &(a, b)) in cfg.disturbances.iter().zip(&windows) {
            if k >= a && k <= b {
                w[d.agent * nw + d.channel] += d.value;
            }
        }
        // 1. True world outputs and θ ∈ Θ.
        let mut any_outside = false;
        for i in 0..n {
            let xi = &x[i * nx..(i + 1) * nx];
            any_outside |= !ag.schedule(xi);
            ag.world_output(xi, phi[i], frame, &mut p[i * ny..(i + 1) * ny]);
        }
        if any_outside {
            outside += 1;
        }
        // 2. Trigger test on the predictions. Rotations do not change norms, so
        //    the test uses the world-frame Laplacian product directly.
        for q in 0..n * ny {
            v[q] = r[q] - p_til[q];
        }
        laplacian_apply(graph, ny, &v, &mut lap, &mut scratch);
        p_hat.copy_from_slice(&p_til);
        for i in 0..n {
            let s = ny * i..ny * (i + 1);
            let e_sq: f64 = p_til[s.clone()]
                .iter()
                .zip(&p[s.clone()])
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            sent[i] = violated(e_sq, sq(&lap[s]), cfg.sigma);
        }
        let apply = |i: usize, p_hat: &mut [f64]| {
            let s = ny * i..ny * (i + 1);
            p_hat[s.clone()].copy_from_slice(&p[s]);
        };
        for i in 0..n {
            if sent[i] {
                apply(i, &mut p_hat);
            }
        }
        if cfg.trigger == TriggerMode::Fixpoint {
            loop {
                for q in 0..n * ny {
                    v[q] = r[q] - p_hat[q];
                }
                laplacian_apply(graph, ny, &v, &mut lap, &mut scratch);
                let mut new = false;
                for i in 0..n {
                    if sent[i] {
                        continue;
                    }
                    let s = ny * i..ny * (i + 1);
                    let e_sq: f64 = p_hat[s.clone()]
                        .iter()
                        .zip(&p[s.clone()])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                    if violated(e_sq, sq(&lap[s]), cfg.sigma) {
                        sent[i] = true;
                        new = true;
                        apply(i, &mut p_hat);
                    }
                }
                if !new {
                    break;
                }
            }
        }
        // Estimator state after messages.
        for i in 0..n {
            if sent[i] {
                events_per_agent[i] += 1;
                x_hat[i * nx..(i + 1) * nx].copy_from_slice(&x[i * nx..(i + 1) * nx]);
                phi_hat[i] = phi[i];
                zeta_hat[i * ny..(i + 1) * ny].copy_from_slice(&zeta[i * ny..(i + 1) * ny]);
            } else {
                x_hat[i * nx..(i + 1) * nx].copy_from_slice(&x_til[i * nx..(i + 1) * nx]);
                phi_hat[i] = phi_til[i];
                zeta_hat[i * ny..(i + 1) * ny].copy_from_slice(&zeta_til[i * ny..(i + 1) * ny]);
            }
        }
        // 3. η̂ from the post-message estimates (lap = L(r − p̂) in the world frame).
        for q in 0..n * ny {
            v[q] = r[q] - p_hat[q];
        }
        laplacian_apply(graph, ny, &v, &mut lap, &mut scratch);
        // True formation error for the metric.
        for q in 0..n * ny {
            v[q] = r[q] - p[q];
        }
        laplacian_apply(graph, ny, &v, &mut zl, &mut scratch);
        let eta_norm = sq(&zl).sqrt();
        sum_eta += eta_norm;
        // Performance output z = L z̃ and f.
        laplacian_apply(graph, ny, &ztil, &mut zl, &mut scratch);
        z2 += sq(&zl);
        f2 += r_sq + if cfg.include_disturbance { sq(&w) } else { 0.0 };

        for i in 0..n {
            let s = ny * i..ny * (i + 1);
            err_sq[i] = p_hat[s.clone()]
                .iter()
                .zip(&p[s.clone()])
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            eta_sq[i] = sq(&lap[s]);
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

        // 5 (first, it reads the estimates of step k): predictions for k + 1.
        match estimator {
            EstimatorKind::Zoh => p_til.copy_from_slice(&p_hat),
            EstimatorKind::Ole | EstimatorKind::Cle => {
                for j in 0..n {
                    let xs = j * nx..(j + 1) * nx;
                    let ys = j * ny..(j + 1) * ny;
                    ag.schedule(&x_hat[xs.clone()]);
                    if estimator == EstimatorKind::Cle {
                        ag.control(
                            &x_hat[xs.clone()],
                            &zeta_hat[ys.clone()],
                            &mut u,
                            &mut alpha_c,
                        );
                    } else {
                        u.fill(0.0);
                    }
                    ag.advance(&x_hat[xs.clone()], &u, None, &mut x_next);
                    if estimator == EstimatorKind::Cle {
                        // ζ̃ = ζ̂ + R(φ̄) Σ_l L_jl (r^l − p̂^l)
                        buf_y.copy_from_slice(&lap[ys.clone()]);
                        let mut scale = 1.0;
                        if frame {
                            match cfg.cle_heading {
                                CleHeading::Published => {
                                    if k == 0 {
                                        scale = 0.0;
                                    } else {
                                        rotate_into_frame(phi_til[j], &mut buf_y);
                                    }
                                }
                                CleHeading::Estimate => rotate_into_frame(phi_hat[j], &mut buf_y),
                            }
                        }
                        for q in 0..ny {
                            zeta_til[j * ny + q] = zeta_hat[j * ny + q] + scale * buf_y[q];
                        }
                    }
                    phi_til[j] = phi_hat[j] + dot(&c_phi, &x_hat[xs.clone()]);
                    x_til[xs.clone()].copy_from_slice(&x_next);
                    ag.schedule(&x_next);
                    ag.world_output(&x_next, phi_til[j], frame, &mut p_til[ys]);
                }
            }
        }

        // 4. Control and plant update.
        for i in 0..n {
            let xs = i * nx..(i + 1) * nx;
            let ys = i * ny..(i + 1) * ny;
            ag.schedule(&x[xs.clone()]);
            ag.control(&x[xs.clone()], &zeta[ys.clone()], &mut u, &mut alpha_c);
            // z̃⁺ = −α_z z̃ + β_z (R(φ) r − y), y = C_y x (own frame)
            ag.frame_output(&x[xs.clone()], &mut buf_y);
            rr.copy_from_slice(&r[ys.clone()]);
            if frame {
                rotate_into_frame(phi[i], &mut rr);
            }
            for q in 0..ny {
                let zi = i * ny + q;
                ztil[zi] = -cfg.alpha_z * ztil[zi] + cfg.beta_z * (rr[q] - buf_y[q]);
            }
            // ζ⁺ = ζ + η̂, η̂ = R(φ) L(r − p̂)
            buf_y.copy_from_slice(&lap[ys.clone()]);
            if frame {
                rotate_into_frame(phi[i], &mut buf_y);
            }
            for q in 0..ny {
                zeta[i * ny + q] += buf_y[q];
            }
            let wi = if w[i * nw..(i + 1) * nw].iter().any(|v| *v != 0.0) {
                Some(&w[i * nw..(i + 1) * nw])
            } else {
                None
            };
            ag.advance(&x[xs.clone()], &u, wi, &mut x_next);
            phi[i] += dot(&c_phi, &x[xs.clone()]);
            x[xs].copy_from_slice(&x_next);
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(Error::Simulation(format!(
                "the state became non-finite at t = {t:.4} s: the closed loop diverged"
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
