//! Simulation of the closed-loop network with event-triggered communication
//! (paper §III, docs/method.md §3 and §5).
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
//!
//! **Passes.** A step makes two passes over the agents (three when a large
//! first round of messages is applied row by row), each in parallel chunks for
//! large N: (a) the Laplacian rows of `r − p̃` (trigger test), `r − p` and `z̃`
//! (metrics) from one per-agent block, the test and the post-message `p̂, ζ̂`;
//! (b) per agent, steps 5 and 4 and, unless a reference change or exogenous
//! signal intervenes, step 1 of `k + 1`. What couples the agents (the sums over
//! all agents, the order of the trigger rounds) runs in agent order, so every
//! agent's arithmetic and every reduction is the same as in the plain order of
//! the steps above, bit for bit, sequential or parallel.
//!
//! (This file is over the 800 lines of docs/architecture.md's working rule
//! because of `run`, whose reason is written at its top.)

use crate::error::{Divergence, Error, Result};
use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::kernel::{
    err2, rot_world, sq, Eval, Laplacian, PlantInput, PlantState, PredictInput, PredictOutput,
    Scratch,
};
use crate::metrics::{Metrics, Observer, RunInfo, StepView};
use crate::model::LpvModel;
use crate::trigger::{violated, TriggerMode};
use rayon::prelude::*;
use std::time::Instant;

mod agents;

pub use crate::config::{Disturbance, Exogenous, SimConfig};
pub use agents::{simulate_agents, Assembler, CLE_AGENTS_MAX};

/// Agents per parallel task.
pub(crate) const CHUNK: usize = 256;
/// Below this many agents the per-agent loops run on the calling thread.
pub const PARALLEL_MIN_AGENTS: usize = 1024;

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
    // `0..ny` unroll (ny = 2 for planar formations); the shape with compiled
    // kernels also fixes the state, input and vertex counts (row strides).
    if (
        model.nx(),
        model.nu(),
        model.ny(),
        model.nw(),
        model.ntheta(),
    ) == (4, 2, 2, 4, 1)
    {
        return run::<2, 4, 2, 2>(model, graph, gains, cfg, estimator, observer);
    }
    match model.ny() {
        1 => run::<1, 0, 0, 0>(model, graph, gains, cfg, estimator, observer),
        2 => run::<2, 0, 0, 0>(model, graph, gains, cfg, estimator, observer),
        3 => run::<3, 0, 0, 0>(model, graph, gains, cfg, estimator, observer),
        4 => run::<4, 0, 0, 0>(model, graph, gains, cfg, estimator, observer),
        _ => run::<0, 0, 0, 0>(model, graph, gains, cfg, estimator, observer),
    }
}

/// `v[i·w .. (i+1)·w]` (with a constant `w`, the length is known at compile time).
#[inline(always)]
fn at(v: &[f64], i: usize, w: usize) -> &[f64] {
    &v[i * w..][..w]
}

/// `&mut v[i·w .. (i+1)·w]`.
#[inline(always)]
fn at_mut(v: &mut [f64], i: usize, w: usize) -> &mut [f64] {
    &mut v[i * w..][..w]
}

/// The rows `i0 .. i0 + m` of width `w` of `v`.
#[inline(always)]
fn span(v: &[f64], i0: usize, m: usize, w: usize) -> std::slice::ChunksExact<'_, f64> {
    v[i0 * w..(i0 + m) * w].chunks_exact(w)
}

/// `C` when non-zero, else the runtime value.
#[inline(always)]
const fn dim(c: usize, runtime: usize) -> usize {
    if c == 0 {
        runtime
    } else {
        c
    }
}

/// `a.zip(b).zip(c)…`: one iterator over several, in lockstep.
macro_rules! zip {
    ($a:expr $(, $rest:expr)* $(,)?) => { $a $(.zip($rest))* };
}

/// The pattern `((a, b), c)…` of the items of [`zip!`].
macro_rules! zpat {
    ($a:pat $(, $rest:pat)* $(,)?) => { zpat!(@acc $a $(, $rest)*) };
    (@acc $acc:pat) => { $acc };
    (@acc $acc:pat, $b:pat $(, $rest:pat)*) => { zpat!(@acc ($acc, $b) $(, $rest)*) };
}

/// A chunk of the predictions and event counts: `x̃, ζ̃, φ̃, (cos, sin) φ̃, p̃`, events.
type TildeChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [(f64, f64)],
    &'m mut [f64],
    &'m mut [u64],
);

/// A chunk of the true states and step-1 outputs: `x, ζ, z̃, φ, α, u,
/// (cos, sin) φ, y, p` and the Laplacian blocks.
type OwnChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [(f64, f64)],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
);

/// Step 1's outputs for one agent: convex coordinates, input, heading pair,
/// own-frame and world outputs, and the agent's Laplacian block.
type Meas<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut (f64, f64),
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
);

/// Step 1 for one agent ([`Eval::measure`]) from `(x, ζ, φ, z̃, p̃)`, and its
/// block `[r − p̃ | r − p | z̃ | p̃ − p]`; returns whether θ ∉ Θ.
#[inline(always)]
fn measure_agent(
    ev: &mut Eval<'_>,
    sc: &mut Scratch,
    frame: bool,
    ri: &[f64],
    (xi, zi, phii, zti, pti): (&[f64], &[f64], f64, &[f64], &[f64]),
    (ai, ui, tri, yi, pi, bi): Meas<'_>,
) -> bool {
    let (tr, out) = ev.measure(xi, zi, phii, frame, ai, sc, ui, yi, pi);
    *tri = tr;
    let ny = ri.len();
    let (b0, rest) = bi.split_at_mut(ny);
    let (b1, rest) = rest.split_at_mut(ny);
    let (b2, b3) = rest.split_at_mut(ny);
    for q in 0..ny {
        b0[q] = ri[q] - pti[q];
        b1[q] = ri[q] - pi[q];
        b2[q] = zti[q];
        b3[q] = pti[q] - pi[q];
    }
    out
}

/// The exogenous inputs of a run, step by step: the world references (with
/// their scheduled changes), the disturbance `w` (pulses or exogenous rows)
/// and the common θ of an exogenous scheduling sequence.
struct Inputs<'c> {
    cfg: &'c SimConfig,
    n: usize,
    ny: usize,
    nw: usize,
    ts: f64,
    /// World references, agent-major (N × ny), and `Σ r²`.
    r: Vec<f64>,
    r_sq: f64,
    /// Disturbances (N × nw), whether an agent's row can be non-zero, and the
    /// rows the last step's pulses set.
    w: Vec<f64>,
    w_active: Vec<bool>,
    w_rows: Vec<usize>,
    /// Reference changes in time order and the next one due.
    changes: Vec<(f64, Vec<Vec<f64>>)>,
    next_change: usize,
    /// The sample windows of the pulses.
    windows: Vec<(usize, usize)>,
}

impl<'c> Inputs<'c> {
    fn new(cfg: &'c SimConfig, n: usize, ny: usize, nw: usize, ts: f64) -> Self {
        let r: Vec<f64> = cfg.references.concat();
        let mut changes = cfg.reference_changes.clone();
        changes.sort_by(|a, b| a.0.total_cmp(&b.0));
        Inputs {
            cfg,
            n,
            ny,
            nw,
            ts,
            r_sq: sq(&r),
            r,
            w: vec![0.0; n * nw],
            w_active: vec![false; n],
            w_rows: Vec::new(),
            changes,
            next_change: 0,
            windows: cfg.disturbance_windows(ts),
        }
    }

    /// Whether a reference change takes effect at step `k`.
    fn change_due(&self, k: usize) -> bool {
        self.next_change < self.changes.len()
            && self.changes[self.next_change].0 <= k as f64 * self.ts + 1e-9 * self.ts
    }

    /// Whether `w` can be non-zero in this run.
    fn any_w(&self) -> bool {
        !self.windows.is_empty() || self.cfg.exogenous.is_some()
    }

    /// The inputs of step `k`: the reference changes due, then the exogenous
    /// rows (θ into `ev`), then the disturbance pulses active at `t_k`.
    fn advance(&mut self, k: usize, ev: &mut Eval<'_>) {
        let (n, ny, nw, cfg) = (self.n, self.ny, self.nw, self.cfg);
        while self.change_due(k) {
            self.r = self.changes[self.next_change].1.concat();
            self.r_sq = sq(&self.r);
            self.next_change += 1;
        }
        // Disturbances active at t_k.
        if let Some(ex) = &cfg.exogenous {
            self.r.copy_from_slice(&ex.r[k * n * ny..(k + 1) * n * ny]);
            self.r_sq = sq(&self.r);
            self.w.copy_from_slice(&ex.w[k * n * nw..(k + 1) * n * nw]);
            for i in 0..n {
                self.w_active[i] = self.w[i * nw..(i + 1) * nw].iter().any(|v| *v != 0.0);
            }
            if let Some(th) = &ex.theta {
                let nt = ev.ntheta();
                ev.fixed_theta = true;
                ev.fixed_buf.copy_from_slice(&th[k * nt..(k + 1) * nt]);
            }
        }
        if !self.windows.is_empty() && cfg.exogenous.is_none() {
            // Only the rows of the last step's pulses can be non-zero.
            for &a in &self.w_rows {
                at_mut(&mut self.w, a, nw).fill(0.0);
                self.w_active[a] = false;
            }
            self.w_rows.clear();
            for (d, &(a, b)) in cfg.disturbances.iter().zip(&self.windows) {
                if k >= a && k <= b {
                    self.w[d.agent * nw + d.channel] += d.value;
                    self.w_active[d.agent] = true;
                    self.w_rows.push(d.agent);
                }
            }
        }
    }
}

/// The simulation loop; `NY`, `NX`, `NU`, `NS` are the output, state and input
/// widths and the vertex count when known at compile time (0: read them from
/// the model).
///
/// Why one long function (docs/architecture.md, working rules): the passes
/// (step 1, the trigger test, the trigger rounds, prediction and plant) are
/// closures over disjoint borrows of the per-agent arrays, each run either on
/// the calling thread or chunk by chunk on rayon's pool; the order of every
/// floating-point operation is fixed by tests/it/agents.rs, dense_reference.rs
/// and threads.rs. Cutting it into a state struct with one method per pass is
/// planned (issue 12) and must keep that order bit for bit.
fn run<const NY: usize, const NX: usize, const NU: usize, const NS: usize>(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    let started = Instant::now();
    let n = graph.n();
    let ny = dim(NY, model.ny());
    let (nx, nu, nw) = (dim(NX, model.nx()), dim(NU, model.nu()), model.nw());
    let ns = dim(NS, model.n_vertices());
    debug_assert!((ny, nx, nu, ns) == (model.ny(), model.nx(), model.nu(), model.n_vertices()));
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
    let nt = if observer.wants_theta() {
        model.ntheta()
    } else {
        0
    };
    observer.begin(&RunInfo {
        estimator,
        agents: n,
        steps: kk,
        ny,
    });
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
    // Per step: plant coordinates, heading trig, own-frame and world outputs, input.
    let mut alpha = vec![0.0; n * ns];
    let mut trig = vec![NO_ROT; n];
    let mut y = vec![0.0; n * ny];
    let mut p = vec![0.0; n * ny];
    let mut u = vec![0.0; n * nu];

    // Shared estimates: post-message (hat) and predictions (tilde, with trig of φ̃).
    // The post-message state and heading x̂, φ̂ are read where the estimator
    // needs them (the truth for senders, the prediction otherwise).
    let mut p_hat = vec![0.0; n * ny];
    let mut p_til = vec![0.0; n * ny];
    let mut zeta_hat = zeta.clone();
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

    // Per agent and step, the vectors the Laplacian acts on, side by side in
    // one block (one cache line for ny = 2) so that a neighbour costs one
    // access: [r − p̃ | r − p | z̃ | p̃ − p] (trigger test, metrics η and z,
    // message deltas).
    let bs = 4 * ny;
    let mut blk_buf = vec![0.0; n * bs + 8];
    let off = (blk_buf.as_ptr() as usize / 8).wrapping_neg() % 8;
    // Row j of a round's L·Δv is gathered from j's neighbour list when the
    // stored weights are symmetric (always, for graphs built by `Graph`).
    let gather = lap.complete.is_some() || lap.symmetric();
    let mut sent = vec![false; n];
    // Per parallel chunk, the chunk's senders of a trigger round (ascending).
    let mut lists: Vec<Vec<usize>> = vec![Vec::new(); n.div_ceil(CHUNK)];
    let mut dv: Vec<f64> = Vec::new();
    let mut round: Vec<usize> = Vec::new();
    let mut candidates: Vec<usize> = Vec::new();
    let mut mark = vec![false; n];
    let mut lap_hat = vec![0.0; n * ny];
    let mut lap_true = vec![0.0; n * ny];
    let mut lap_z = vec![0.0; n * ny];
    // Σ_j of the first three vectors of the blocks (complete graph, one weight).
    let mut sums = vec![0.0; 3 * ny];
    let mut sum_dv = vec![0.0; ny];
    let mut err_sq = vec![0.0; n];
    let mut eta_sq = vec![0.0; n];
    let mut theta = vec![0.0; n * nt];
    let mut events_per_agent = vec![0u64; n];
    let mut sum_eta = 0.0;
    let (mut z2, mut f2) = (0.0, 0.0);
    let mut outside = 0usize;
    let mut inputs = Inputs::new(cfg, n, ny, nw, ts);
    // Whether the measurements of the current step were taken at the end of
    // the previous one (with its plant update; same references and θ map).
    let mut measured: Option<bool> = None;

    for k in 0..kk {
        let t = k as f64 * ts;
        // Step 1 of this step was fused into the previous one only when no
        // reference change is due now.
        debug_assert!(measured.is_none() || !inputs.change_due(k));
        inputs.advance(k, &mut ev);
        let any_w = inputs.any_w();
        // 1. Scheduling, outputs and inputs from the true state (u depends on
        // step k only), and the block of agent i.
        let blk = &mut blk_buf[off..off + n * bs];
        let r_ref = &inputs.r;
        let any_outside = match measured.take() {
            Some(out) => out,
            None => {
                let step1 = |ev: &mut Eval<'_>,
                             i0: usize,
                             ac: &mut [f64],
                             uc: &mut [f64],
                             tc: &mut [(f64, f64)],
                             yc: &mut [f64],
                             pc: &mut [f64],
                             bc: &mut [f64]|
                 -> bool {
                    // Captured widths are runtime values in a closure: use the constants.
                    let (ny, nx, nu, ns) = (dim(NY, ny), dim(NX, nx), dim(NU, nu), dim(NS, ns));
                    let bs = 4 * ny;
                    let mut sc = Scratch::new(model);
                    let mut outside = false;
                    for li in 0..tc.len() {
                        let i = i0 + li;
                        outside |= measure_agent(
                            ev,
                            &mut sc,
                            frame,
                            at(r_ref, i, ny),
                            (
                                at(&x, i, nx),
                                at(&zeta, i, ny),
                                phi[i],
                                at(&ztil, i, ny),
                                at(&p_til, i, ny),
                            ),
                            (
                                at_mut(ac, li, ns),
                                at_mut(uc, li, nu),
                                &mut tc[li],
                                at_mut(yc, li, ny),
                                at_mut(pc, li, ny),
                                at_mut(bc, li, bs),
                            ),
                        );
                    }
                    outside
                };
                if parallel {
                    (
                        alpha.par_chunks_mut(ns * CHUNK),
                        u.par_chunks_mut(nu * CHUNK),
                        trig.par_chunks_mut(CHUNK),
                        y.par_chunks_mut(ny * CHUNK),
                        p.par_chunks_mut(ny * CHUNK),
                        blk.par_chunks_mut(bs * CHUNK),
                    )
                        .into_par_iter()
                        .enumerate()
                        .map_init(
                            || ev.clone(),
                            |ev, (c, (ac, uc, tc, yc, pc, bc))| {
                                step1(ev, c * CHUNK, ac, uc, tc, yc, pc, bc)
                            },
                        )
                        .reduce(|| false, |a, b| a || b)
                } else {
                    step1(
                        &mut ev, 0, &mut alpha, &mut u, &mut trig, &mut y, &mut p, blk,
                    )
                }
            }
        };
        if any_outside {
            outside += 1;
        }
        // 2. Trigger test on the predictions, η̃ = L(r − p̃) (rotations keep
        // norms: world frame), with the rows of the metrics' η = L(r − p) and
        // z = L z̃; the post-message p̂, ζ̂ of this test's senders.
        let blk = &*blk;
        if lap.complete.is_some() {
            // Σ_j in agent order, as `Laplacian::apply`.
            sums.fill(0.0);
            for bi in blk.chunks_exact(bs) {
                for (s, v) in sums.iter_mut().zip(&bi[..3 * ny]) {
                    *s += v;
                }
            }
        }
        let step2 = |i0: usize,
                     lhc: &mut [f64],
                     ltc: &mut [f64],
                     lzc: &mut [f64],
                     sc: &mut [bool],
                     phc: &mut [f64],
                     zhc: &mut [f64],
                     list: &mut Vec<usize>| {
            // Captured widths are runtime values in a closure: use the constants.
            let ny = dim(NY, ny);
            let bs = 4 * ny;
            list.clear();
            let mut big = vec![0.0; if NY == 0 { 3 * ny } else { 0 }];
            let mut small = [0.0f64; 12];
            let acc: &mut [f64] = if NY == 0 {
                &mut big
            } else {
                &mut small[..3 * NY]
            };
            let m = sc.len();
            let rows = zip!(
                lhc.chunks_exact_mut(ny),
                ltc.chunks_exact_mut(ny),
                lzc.chunks_exact_mut(ny),
                sc.iter_mut(),
                phc.chunks_exact_mut(ny),
                span(&p_til, i0, m, ny),
                span(&p, i0, m, ny),
                i0..i0 + m
            );
            for zpat!(lh, lt, lz, si, ph, pti, pi, i) in rows {
                lap.rows_of(i, blk, bs, &sums, acc);
                lh.copy_from_slice(at(acc, 0, ny));
                lt.copy_from_slice(at(acc, 1, ny));
                lz.copy_from_slice(at(acc, 2, ny));
                let fire = violated(err2(pti, pi), sq(lh), cfg.sigma);
                *si = fire;
                if fire {
                    list.push(i);
                }
                ph.copy_from_slice(if fire { pi } else { pti });
            }
            if predicts_state {
                let rows = zip!(
                    zhc.chunks_exact_mut(ny),
                    sc.iter(),
                    span(&zeta, i0, m, ny),
                    span(&zeta_til, i0, m, ny)
                );
                for zpat!(zh, si, zi, zti) in rows {
                    zh.copy_from_slice(if *si { zi } else { zti });
                }
            }
        };
        if parallel {
            (
                lap_hat.par_chunks_mut(ny * CHUNK),
                lap_true.par_chunks_mut(ny * CHUNK),
                lap_z.par_chunks_mut(ny * CHUNK),
                sent.par_chunks_mut(CHUNK),
                p_hat.par_chunks_mut(ny * CHUNK),
                zeta_hat.par_chunks_mut(ny * CHUNK),
                lists.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .for_each(|(c, (lhc, ltc, lzc, sc, phc, zhc, list))| {
                    step2(c * CHUNK, lhc, ltc, lzc, sc, phc, zhc, list)
                });
        } else {
            step2(
                0,
                &mut lap_hat,
                &mut lap_true,
                &mut lap_z,
                &mut sent,
                &mut p_hat,
                &mut zeta_hat,
                &mut lists[0],
            );
        }
        // The senders in ascending order (chunk by chunk).
        round.clear();
        for l in &lists {
            round.extend_from_slice(l);
        }
        // Messages set the estimates to the truth (p̂ ← p, so Δp̂ = p̃ − p); L(r − p̂)
        // is updated incrementally. Fixpoint: retest the agents whose η̂ changed
        // (the neighbours of this round's senders) until nobody new violates.
        // A large first round is applied row by row (in parallel), with the
        // senders of each row in ascending order as `add_delta` applies them.
        let fixpoint = cfg.trigger == TriggerMode::Fixpoint;
        let mut first = true;
        while !round.is_empty() {
            let rows =
                first && gather && (lap.complete.is_some() || (parallel && round.len() * 8 >= n));
            first = false;
            if rows {
                if lap.complete.is_some() {
                    sum_dv.fill(0.0);
                    for &i in &round {
                        let d = &at(blk, i, bs)[3 * ny..];
                        for q in 0..ny {
                            sum_dv[q] += d[q];
                        }
                    }
                }
                let sent_r = &sent;
                let sum_dv = &sum_dv;
                let rows1 = |i0: usize, lhc: &mut [f64], list: &mut Vec<usize>| {
                    // Captured widths are runtime values in a closure: use the constants.
                    let ny = dim(NY, ny);
                    let bs = 4 * ny;
                    list.clear();
                    for (li, lh) in lhc.chunks_exact_mut(ny).enumerate() {
                        let j = i0 + li;
                        let touched = lap.row_delta(j, sent_r, blk, bs, 3 * ny, sum_dv, lh);
                        if fixpoint
                            && touched
                            && !sent_r[j]
                            && violated(err2(at(&p_til, j, ny), at(&p, j, ny)), sq(lh), cfg.sigma)
                        {
                            list.push(j);
                        }
                    }
                };
                if parallel {
                    lap_hat
                        .par_chunks_mut(ny * CHUNK)
                        .zip(lists.par_iter_mut())
                        .enumerate()
                        .for_each(|(c, (lhc, list))| rows1(c * CHUNK, lhc, list));
                } else {
                    rows1(0, &mut lap_hat, &mut lists[0]);
                }
                round.clear();
                for l in &lists {
                    round.extend_from_slice(l);
                }
            } else {
                dv.clear();
                for &i in &round {
                    dv.extend_from_slice(&at(blk, i, bs)[3 * ny..]);
                }
                lap.add_delta(&round, &dv, &mut lap_hat);
                if !fixpoint {
                    break;
                }
                // Each candidate's test reads only its own row, so the order of
                // the tests does not matter; the new round is sorted afterwards.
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
                    for &j in &candidates {
                        mark[j] = false;
                    }
                }
                round.clear();
                for &j in &candidates {
                    if violated(
                        err2(at(&p_hat, j, ny), at(&p, j, ny)),
                        sq(at(&lap_hat, j, ny)),
                        cfg.sigma,
                    ) {
                        round.push(j);
                    }
                }
                round.sort_unstable();
            }
            for &j in &round {
                sent[j] = true;
                at_mut(&mut p_hat, j, ny).copy_from_slice(at(&p, j, ny));
                if predicts_state {
                    at_mut(&mut zeta_hat, j, ny).copy_from_slice(at(&zeta, j, ny));
                }
            }
        }
        // lap_hat = L(r − p̂) in the world frame; p̂, ζ̂ are the post-message estimates.
        // 3. Metrics: true formation error and performance output z = L z̃.
        // Σ of squares in order, as `sq` (both sums in one pass; a sum of
        // squares does not depend on the sign of its initial zero).
        let (mut eta2, mut zz) = (0.0, 0.0);
        for (a, b) in lap_true.iter().zip(&lap_z) {
            eta2 += a * a;
            zz += b * b;
        }
        let eta_norm = eta2.sqrt();
        sum_eta += eta_norm;
        z2 += zz;
        f2 += inputs.r_sq
            + if cfg.include_disturbance {
                sq(&inputs.w)
            } else {
                0.0
            };

        if details {
            for i in 0..n {
                let s = ny * i..ny * (i + 1);
                err_sq[i] = err2(&p_hat[s.clone()], &p[s.clone()]);
                eta_sq[i] = sq(&lap_hat[s]);
            }
        }
        // θ^i of the state the step measured (x is updated after the observer).
        for (i, th) in theta.chunks_exact_mut(nt.max(1)).enumerate() {
            match ev.fixed_theta {
                true => th.copy_from_slice(&ev.fixed_buf),
                false => model.scheduling_into(at(&x, i, nx), th),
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
            theta: &theta,
            estimates: &p_hat,
            error_sq: &err_sq,
            eta_hat_sq: &eta_sq,
            zeta: &zeta,
            zeta_hat: &zeta_hat,
        });

        // 5. Predictions for k + 1 from the estimates of step k, 4. plant,
        // integrator, filter and heading updates, agent by agent (each reads
        // and writes only its own rows), and when nothing exogenous changes at
        // k + 1, step 1 of k + 1 for the same agent.
        let cle = estimator == EstimatorKind::Cle;
        let fuse = k + 1 < kk && cfg.exogenous.is_none() && !inputs.change_due(k + 1);
        let (sent, lap_hat, p_hat, zeta_hat) = (&sent, &lap_hat, &p_hat, &zeta_hat);
        let (w, w_active) = (&inputs.w, &inputs.w_active);
        let step45 = |ev: &mut Eval<'_>,
                      i0: usize,
                      (xt, zt, pht, tt, pt, ec): TildeChunk<'_>,
                      (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc): OwnChunk<'_>|
         -> (bool, bool) {
            // Captured widths are runtime values in a closure: use the constants.
            let (ny, nx, nu, ns) = (dim(NY, ny), dim(NX, nx), dim(NU, nu), dim(NS, ns));
            let bs = 4 * ny;
            let mut sc = Scratch::new(model);
            let (mut xh_small, mut xh_big) = ([0.0f64; 16], Vec::new());
            let xh: &mut [f64] = if nx <= 16 {
                &mut xh_small[..nx]
            } else {
                xh_big.resize(nx, 0.0);
                &mut xh_big
            };
            let (mut finite, mut outside) = (true, false);
            let m = pc.len();
            let rows = zip!(
                xt.chunks_exact_mut(nx),
                zt.chunks_exact_mut(ny),
                pht.iter_mut(),
                tt.iter_mut(),
                pt.chunks_exact_mut(ny),
                ec.iter_mut(),
                xc.chunks_exact_mut(nx),
                zc.chunks_exact_mut(ny),
                ztc.chunks_exact_mut(ny),
                pc.iter_mut(),
                ac.chunks_exact_mut(ns),
                uc.chunks_exact_mut(nu),
                tc.iter_mut(),
                yc.chunks_exact_mut(ny),
                pp.chunks_exact_mut(ny),
                bc.chunks_exact_mut(bs),
                sent[i0..i0 + m].iter(),
                span(lap_hat, i0, m, ny),
                span(zeta_hat, i0, m, ny),
                span(p_hat, i0, m, ny),
                span(r_ref, i0, m, ny),
                w_active[i0..i0 + m].iter(),
                0..m
            );
            for zpat!(
                xt, zt, pht, tt, pt, ec, xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc, sent_i, lh, zh,
                ph, ri, wa, li
            ) in rows
            {
                let (sent_i, wa) = (*sent_i, *wa);
                *ec += u64::from(sent_i);
                if predicts_state {
                    // The post-message estimate of agent i's state and heading.
                    let phi_hat = if sent_i {
                        xh.copy_from_slice(xc);
                        *pc
                    } else {
                        xh.copy_from_slice(xt);
                        *pht
                    };
                    let inp = PredictInput {
                        x_hat: xh,
                        zeta_hat: zh,
                        phi_hat,
                        lap_hat: lh,
                        sent_trig: sent_i.then_some(*tc),
                        k,
                    };
                    let out = PredictOutput {
                        x_til: xt,
                        zeta_til: zt,
                        phi_til: pht,
                        trig_til: tt,
                        p_til: pt,
                    };
                    ev.predict(cle, cfg.cle_heading, frame, &inp, out, &mut sc);
                } else {
                    pt.copy_from_slice(ph);
                }
                let inp = PlantInput {
                    r: ri,
                    trig: *tc,
                    y: yc,
                    lap_hat: lh,
                    alpha: ac,
                    u: uc,
                    w: (any_w && wa).then(|| at(w, i0 + li, nw)),
                };
                let st = PlantState {
                    x: xc,
                    zeta: zc,
                    ztil: ztc,
                    phi: pc,
                };
                ev.plant(cfg.alpha_z, cfg.beta_z, frame, &inp, st, &mut sc);
                finite &= xc.iter().all(|v| v.is_finite());
                if fuse {
                    outside |= measure_agent(
                        ev,
                        &mut sc,
                        frame,
                        ri,
                        (xc, zc, *pc, ztc, pt),
                        (ac, uc, tc, yc, pp, bc),
                    );
                }
            }
            (finite, outside)
        };
        let blk = &mut blk_buf[off..off + n * bs];
        let (finite, next_outside) = if parallel {
            (
                x_til.par_chunks_mut(nx * CHUNK),
                zeta_til.par_chunks_mut(ny * CHUNK),
                phi_til.par_chunks_mut(CHUNK),
                trig_til.par_chunks_mut(CHUNK),
                p_til.par_chunks_mut(ny * CHUNK),
                events_per_agent.par_chunks_mut(CHUNK),
            )
                .into_par_iter()
                .zip(
                    (
                        x.par_chunks_mut(nx * CHUNK),
                        zeta.par_chunks_mut(ny * CHUNK),
                        ztil.par_chunks_mut(ny * CHUNK),
                        phi.par_chunks_mut(CHUNK),
                        alpha.par_chunks_mut(ns * CHUNK),
                        u.par_chunks_mut(nu * CHUNK),
                        trig.par_chunks_mut(CHUNK),
                        y.par_chunks_mut(ny * CHUNK),
                        p.par_chunks_mut(ny * CHUNK),
                        blk.par_chunks_mut(bs * CHUNK),
                    )
                        .into_par_iter(),
                )
                .enumerate()
                .map_init(
                    || ev.clone(),
                    |ev, (c, (til, own))| step45(ev, c * CHUNK, til, own),
                )
                .reduce(|| (true, false), |a, b| (a.0 && b.0, a.1 || b.1))
        } else {
            step45(
                &mut ev,
                0,
                (
                    &mut x_til,
                    &mut zeta_til,
                    &mut phi_til,
                    &mut trig_til,
                    &mut p_til,
                    &mut events_per_agent,
                ),
                (
                    &mut x, &mut zeta, &mut ztil, &mut phi, &mut alpha, &mut u, &mut trig, &mut y,
                    &mut p, blk,
                ),
            )
        };
        if !finite {
            return Err(Error::Diverged(Divergence {
                agent: None,
                t,
                estimator,
                check_gains: true,
            }));
        }
        if fuse {
            measured = Some(next_outside);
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
