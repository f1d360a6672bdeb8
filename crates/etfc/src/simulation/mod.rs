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
//! The state of a run and its passes are `net::Net`'s (simulation/net.rs);
//! [`simulate`]'s loop orders the passes and sums the metrics.

use crate::error::{Divergence, Error, Result};
use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::kernel::{sq, Eval, Heading, Scratch};
use crate::metrics::{Metrics, Observer, RunInfo, StepView};
use crate::model::LpvModel;
use std::time::Instant;

mod agents;

pub use crate::config::{Disturbance, Exogenous, LoopParameters, SimConfig};
pub use agents::{simulate_agents, Assembler};

/// Agents per parallel task.
pub(crate) const CHUNK: usize = 256;
// A chunk owns whole words of the trigger test's bitset (`net::Work::fired`).
const _: () = assert!(CHUNK.is_multiple_of(64));
/// Below this many agents the per-agent loops run on the calling thread.
pub const PARALLEL_MIN_AGENTS: usize = 1024;

/// Simulates the network with one estimator at the loop parameters `lp` (trigger
/// level and filter, normally the design's); `observer` sees every step.
///
/// With faults (`cfg.faults`) the network runs agent by agent
/// ([`simulate_agents`]); otherwise vectorized, with one shared copy of each
/// estimate.
pub fn simulate(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    model.validate()?;
    gains.validate_for(model)?;
    cfg.validate(model, graph, estimator)?;
    lp.validate()?;
    if cfg.faults.is_active() {
        // Holders of an estimate can disagree: every agent keeps its own copies.
        return simulate_agents(model, graph, gains, cfg, lp, estimator, observer);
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
        return run::<2, 4, 2, 2>(model, graph, gains, cfg, *lp, estimator, observer);
    }
    match model.ny() {
        1 => run::<1, 0, 0, 0>(model, graph, gains, cfg, *lp, estimator, observer),
        2 => run::<2, 0, 0, 0>(model, graph, gains, cfg, *lp, estimator, observer),
        3 => run::<3, 0, 0, 0>(model, graph, gains, cfg, *lp, estimator, observer),
        4 => run::<4, 0, 0, 0>(model, graph, gains, cfg, *lp, estimator, observer),
        _ => run::<0, 0, 0, 0>(model, graph, gains, cfg, *lp, estimator, observer),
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

// After the macros, which they use.
mod chunks;
mod net;

/// Step 1's outputs for one agent: convex coordinates, input, own-frame and
/// world outputs, and the agent's Laplacian block.
type Meas<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
);

/// Step 1 for one agent ([`Eval::measure_known`]) from `(x, ζ, φ, z̃, p̃)`, and
/// its block `[r − p̃ | r − p | z̃ | p̃ − p]`; returns the heading pair and
/// whether θ ∉ Θ.
#[inline(always)]
fn measure_agent(
    ev: &mut Eval<'_>,
    sc: &mut Scratch,
    frame: bool,
    ri: &[f64],
    (xi, zi, phii, zti, pti): (&[f64], &[f64], Heading, &[f64], &[f64]),
    (ai, ui, yi, pi, bi): Meas<'_>,
) -> ((f64, f64), bool) {
    let (tr, out) = ev.measure_known(xi, zi, phii, frame, ai, sc, ui, yi, pi);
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
    (tr, out)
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
        let r: Vec<f64> =
            crate::hugepage::collect(n * ny, cfg.references.iter().flatten().copied());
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
            w: crate::hugepage::filled(n * nw, 0.0),
            w_active: crate::hugepage::filled(n, false),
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
            // Ascending and without repeats, for `w_sq`.
            self.w_rows.sort_unstable();
            self.w_rows.dedup();
        }
    }

    /// `Σ w²` of step `k`, bit for bit what `sq(&self.w)` sums, visiting only
    /// the rows that can be non-zero (the pulses' rows, or the exogenous rows
    /// with a non-zero entry), in agent order: every other row is zeros, and
    /// adding `+0.0` leaves a sum of squares unchanged (its only effect, on an
    /// initial `−0.0`, vanishes in `r_sq + w_sq`).
    fn w_sq(&self) -> f64 {
        let mut s = 0.0;
        let mut add = |a: usize| {
            for v in at(&self.w, a, self.nw) {
                s += v * v;
            }
        };
        if self.cfg.exogenous.is_some() {
            let rows = self.w_active.iter().enumerate();
            rows.filter(|(_, on)| **on).for_each(|(a, _)| add(a));
        } else {
            self.w_rows.iter().for_each(|&a| add(a));
        }
        s
    }
}

/// The simulation loop; `NY`, `NX`, `NU`, `NS` are the output, state and input
/// widths and the vertex count when known at compile time (0: read them from
/// the model). The state and its passes are [`net::Net`]'s; this loop orders
/// them, sums the metrics and shows each step to the observer.
///
/// Size: about 115 lines: the step loop in the order of docs/method.md §5; each
/// pass is a [`net::Net`] method, what stays here is the sums of the metrics
/// and the observer's view of the step, which read the arrays of several passes.
fn run<const NY: usize, const NX: usize, const NU: usize, const NS: usize>(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: LoopParameters,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    let started = Instant::now();
    let (n, ts, kk) = (graph.n(), model.ts, cfg.steps(model.ts));
    let mut net = net::Net::<NY, NX, NU, NS>::new(model, graph, gains, cfg, lp, estimator);
    let details = observer.wants_details();
    let nt = if observer.wants_theta() {
        model.ntheta()
    } else {
        0
    };
    let mut theta = vec![0.0; n * nt];
    observer.begin(&RunInfo {
        estimator,
        agents: n,
        steps: kk,
        ny: net.c.ny,
    });
    let mut sum_eta = 0.0;
    let (mut z2, mut f2) = (0.0, 0.0);
    let mut outside = 0usize;
    // Whether the measurements of the current step were taken at the end of
    // the previous one (with its plant update; same references and θ map).
    let mut measured: Option<bool> = None;
    for k in 0..kk {
        let t = k as f64 * ts;
        // Step 1 of this step was fused into the previous one only when no
        // reference change is due now.
        debug_assert!(measured.is_none() || !net.inputs.change_due(k));
        net.inputs.advance(k, &mut net.ev);
        // 1. Scheduling, outputs and inputs from the true state.
        let any_outside = match measured.take() {
            Some(out) => out,
            None => net.measure(),
        };
        if any_outside {
            outside += 1;
        }
        // 2. The trigger test and the messages; afterwards lap_hat = L(r − p̂)
        // in the world frame and p̂, ζ̂ are the post-message estimates.
        net.trigger_test();
        net.trigger_rounds();
        // 3. Metrics: true formation error and performance output z = L z̃.
        let (eta2, zz) = net.observe(details);
        let eta_norm = eta2.sqrt();
        sum_eta += eta_norm;
        z2 += zz;
        f2 += net.inputs.r_sq
            + if lp.include_disturbance {
                net.inputs.w_sq()
            } else {
                0.0
            };
        // θ^i of the state the step measured (x is updated after the observer).
        if nt > 0 {
            let mut xi = vec![0.0; net.c.nx];
            for (i, th) in theta.chunks_exact_mut(nt).enumerate() {
                match net.ev.fixed_theta {
                    true => th.copy_from_slice(&net.ev.fixed_buf),
                    false => {
                        net.state_of(i, &mut xi);
                        model.scheduling_into(&xi, th)
                    }
                }
            }
        }
        let (tr, es, wk) = (&net.truth, &net.est, &net.work);
        observer.step(&StepView {
            k,
            t,
            eta_norm,
            eta: &es.lap_true,
            sent: &es.sent,
            positions: &tr.p,
            headings: &tr.phi,
            outside_theta: any_outside,
            theta: &theta,
            estimates: &es.p_hat,
            error_sq: &wk.err_sq,
            eta_hat_sq: &wk.eta_sq,
            zeta: &tr.zeta,
            zeta_hat: &es.zeta_hat,
        });
        // 5. and 4. Predictions for k + 1, plant updates and, when nothing
        // exogenous changes at k + 1, step 1 of k + 1.
        let fuse = k + 1 < kk && cfg.exogenous.is_none() && !net.inputs.change_due(k + 1);
        let (finite, next_outside) = net.advance(k, fuse);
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
    let events_per_agent = net.events().to_vec();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Disturbance, Exogenous, SimConfig};
    use crate::gains::VertexGains;
    use crate::model::{Scheduling, UnicycleParams};
    use nalgebra::DMatrix;

    /// `Inputs::w_sq` visits only the rows that can be non-zero; at every step
    /// it must equal `sq(&w)` over all `N·nw` entries to the bit: pulses that
    /// overlap on one agent (listed out of agent order, one pair cancelling to
    /// an exact zero, one underflowing), and exogenous rows.
    #[test]
    fn w_sq_equals_the_full_sum_of_squares_bit_for_bit() {
        let model = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        let gains = Gains {
            vertices: (0..model.vertices.len())
                .map(|l| VertexGains {
                    theta: model.vertex_theta(l),
                    fx: DMatrix::zeros(2, 4),
                    fzeta: DMatrix::zeros(2, 2),
                })
                .collect(),
            gamma: 1.0,
            sigma: 1e-3,
        };
        let mut ev = Eval::new(&model, &gains, Scheduling::Clamp);
        let (n, ts) = (9, model.ts);
        let (ny, nw) = (model.ny(), model.nw());
        let mut cfg = SimConfig::new(n, &model, 40.0 * ts);
        let pulse = |agent, channel, value, from: f64, to: f64| Disturbance {
            agent,
            channel,
            value,
            from: from * ts,
            to: to * ts,
        };
        cfg.disturbances = vec![
            pulse(7, 1, 10.0, 3.0, 20.0),
            pulse(2, 0, -2.5, 5.0, 30.0),
            pulse(7, 3, 0.3, 10.0, 12.0),
            pulse(4, 2, 2.0, 8.0, 25.0),
            pulse(4, 2, -2.0, 8.0, 15.0),
            pulse(0, 0, 1e-200, 1.0, 35.0),
        ];
        let check = |cfg: &SimConfig, ev: &mut Eval<'_>| {
            let mut inputs = Inputs::new(cfg, n, ny, nw, ts);
            let mut nonzero = 0;
            for k in 0..cfg.steps(ts) {
                inputs.advance(k, ev);
                let (fast, full) = (inputs.w_sq(), sq(&inputs.w));
                assert_eq!(fast.to_bits(), full.to_bits(), "step {k}: {fast} vs {full}");
                nonzero += usize::from(full > 0.0);
            }
            assert!(nonzero > 20, "the pulses must be on ({nonzero} steps)");
        };
        check(&cfg, &mut ev);
        let kk = cfg.steps(ts);
        let mut w = vec![0.0; kk * n * nw];
        for (q, v) in w.iter_mut().enumerate() {
            if q % 7 == 0 || q % 11 == 3 {
                *v = (q as f64 * 0.37).sin() * 3.0;
            }
        }
        cfg.disturbances.clear();
        cfg.exogenous = Some(Exogenous {
            r: vec![0.0; kk * n * ny],
            w,
            theta: None,
        });
        check(&cfg, &mut ev);
    }
}
