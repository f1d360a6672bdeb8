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
use crate::faults::Faults;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::metrics::{Metrics, Observer, StepView};
use crate::model::{LpvModel, Scheduling};
use crate::trigger::{violated, TriggerMode};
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
    /// Message loss and delay (beyond the paper; none by default).
    pub faults: Faults,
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
            faults: Faults::default(),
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
        self.faults.validate()?;
        if self.faults.is_active() && self.exogenous.is_some() {
            return e("faults and exogenous signals cannot be combined".into());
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

mod agents;
mod kernels;

pub use agents::{simulate_agents, Assembler, CLE_AGENTS_MAX};

pub use kernels::PARALLEL_MIN_AGENTS;
pub(crate) use kernels::*;

/// Simulates the network with one estimator; `observer` sees every step.
///
/// With faults (`cfg.faults`) the network runs agent by agent
/// ([`simulate_agents`]); otherwise vectorized, with one shared copy of each
/// estimate.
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
    if cfg.faults.is_active() {
        // Holders of an estimate can disagree: every agent keeps its own copies.
        return simulate_agents(model, graph, gains, cfg, estimator, observer);
    }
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
            let mut sc = Scratch::new(model);
            let mut outside = false;
            for li in 0..tc.len() {
                let i = i0 + li;
                let (tr, out) = ev.measure(
                    &x[i * nx..(i + 1) * nx],
                    &zeta[i * ny..(i + 1) * ny],
                    phi[i],
                    frame,
                    &mut ac[li * ns..(li + 1) * ns],
                    &mut sc,
                    &mut uc[li * nu..(li + 1) * nu],
                    &mut yc[li * ny..(li + 1) * ny],
                    &mut pc[li * ny..(li + 1) * ny],
                );
                tc[li] = tr;
                outside |= out;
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
                    let mut sc = Scratch::new(model);
                    for lj in 0..tt.len() {
                        let j = j0 + lj;
                        let inp = PredictInput {
                            x_hat: &x_hat[j * nx..(j + 1) * nx],
                            zeta_hat: &zeta_hat[j * ny..(j + 1) * ny],
                            phi_hat: phi_hat[j],
                            lap_hat: &lap_hat[j * ny..(j + 1) * ny],
                            sent_trig: sent[j].then_some(trig[j]),
                            k,
                        };
                        let out = PredictOutput {
                            x_til: &mut xt[lj * nx..(lj + 1) * nx],
                            zeta_til: &mut zt[lj * ny..(lj + 1) * ny],
                            phi_til: &mut pht[lj],
                            trig_til: &mut tt[lj],
                            p_til: &mut pt[lj * ny..(lj + 1) * ny],
                        };
                        ev.predict(cle, cfg.cle_heading, frame, &inp, out, &mut sc);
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
            let mut sc = Scratch::new(model);
            for li in 0..pc.len() {
                let i = i0 + li;
                let inp = PlantInput {
                    r: &r[i * ny..(i + 1) * ny],
                    trig: trig[i],
                    y: &y[i * ny..(i + 1) * ny],
                    lap_hat: &lap_hat[i * ny..(i + 1) * ny],
                    alpha: &alpha[i * ns..(i + 1) * ns],
                    u: &u[i * nu..(i + 1) * nu],
                    w: (any_w && w_active[i]).then(|| &w[i * nw..(i + 1) * nw]),
                };
                let st = PlantState {
                    x: &mut xc[li * nx..(li + 1) * nx],
                    zeta: &mut zc[li * ny..(li + 1) * ny],
                    ztil: &mut ztc[li * ny..(li + 1) * ny],
                    phi: &mut pc[li],
                };
                ev.plant(cfg.alpha_z, cfg.beta_z, frame, &inp, st, &mut sc);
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
