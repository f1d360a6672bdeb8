//! The state of a vectorized simulation ([`Net`]) and one method per pass of a
//! step (module docs of [`super`]): [`Net::measure`] (step 1),
//! [`Net::trigger_test`] (step 2's first test), [`Net::trigger_rounds`] (the
//! messages and the fixpoint's later rounds), [`Net::observe`] (step 3's
//! metrics) and [`Net::advance`] (steps 5 and 4, and step 1 of `k + 1`).
//!
//! The arrays are grouped by who writes them in a pass (the true states,
//! the predictions, the post-message estimates, the rounds' work lists) so
//! that a pass borrows the groups it writes mutably and the rest shared, and
//! hands chunk-sized pieces of them to rayon. Every agent's arithmetic and
//! every reduction is in the order of the plain, sequential steps, bit for bit
//! (tests/it/agents.rs, dense_reference.rs, threads.rs, simulation.rs).
//!
//! Size: over 800 lines (about 710 without the unit test): the state and its
//! passes, and the test that runs them in every lane mode side by side.

use super::chunks::{advance_chunk, measure_chunk, test_chunk, Lanes, MeasureIn, Shared, TestIn};
use super::{at, at_mut, dim, Inputs, CHUNK, PARALLEL_MIN_AGENTS};
use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::hugepage::{copied, filled};
use crate::kernel::lanes::{grouped_len, row_of, set_row, to_grouped, LANES};
use crate::kernel::{err2, rot_world, sq, Eval, Laplacian, PREFETCH_AHEAD};
use crate::model::LpvModel;
use crate::trigger::{violated, TriggerMode};
use rayon::prelude::*;

const NO_ROT: (f64, f64) = (1.0, 0.0);

/// Agents per group of the arrays only step 1 and the advance pass read
/// (`x, x̃, z̃, α, u, y` and the heading pairs, [`crate::kernel::lanes::grouped`]):
/// four for the unicycle's dimensions, whose advance pass runs in lanes of
/// four, else one (agent-major).
pub(super) const fn group_of(ny: usize, nx: usize, nu: usize, ns: usize) -> usize {
    if ny == 2 && nx == 4 && nu == 2 && ns == 2 {
        LANES
    } else {
        1
    }
}

/// What a run fixes: the model, graph and configuration, the widths, and the
/// flags that choose a pass's branches.
pub(super) struct Ctx<'a> {
    pub(super) model: &'a LpvModel,
    pub(super) graph: &'a Graph,
    pub(super) cfg: &'a crate::config::SimConfig,
    /// Trigger level and filter.
    pub(super) lp: crate::config::LoopParameters,
    pub(super) lap: Laplacian<'a>,
    pub(super) estimator: EstimatorKind,
    pub(super) n: usize,
    pub(super) ny: usize,
    pub(super) nx: usize,
    pub(super) nu: usize,
    pub(super) nw: usize,
    pub(super) ns: usize,
    pub(super) frame: bool,
    pub(super) predicts_state: bool,
    /// Per-agent work runs on rayon's pool (large N, more than one thread);
    /// every agent's arithmetic is the same either way.
    pub(super) parallel: bool,
    /// Row `j` of a round's `L·Δv` can be gathered from `j`'s neighbor list
    /// (symmetric stored weights: always, for graphs built by `Graph`).
    pub(super) gather: bool,
    pub(super) fixpoint: bool,
    /// How the advance pass runs the unicycle's kernels (agent by agent or in
    /// lanes of four agents; the same bits).
    pub(super) lanes: Lanes,
}

/// The true states and what step 1 computes from them: `x, φ, ζ, z̃`, plant
/// coordinates, heading `(cos, sin)`, own-frame and world outputs, input, and
/// per agent the block `[r − p̃ | r − p | z̃ | p̃ − p]` the Laplacian acts on
/// (one cache line for ny = 2, so that a neighbor costs one access).
/// `x, z̃, α, u, y` and the pairs `[cos, sin]` are in the grouped layout of
/// [`group_of`] (read one agent's row with [`Net::state_of`] or
/// [`crate::kernel::lanes::row_of`]); the rest is agent-major.
pub(super) struct Truth {
    x: Vec<f64>,
    pub(super) phi: Vec<f64>,
    pub(super) zeta: Vec<f64>,
    ztil: Vec<f64>,
    alpha: Vec<f64>,
    trig: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) p: Vec<f64>,
    u: Vec<f64>,
    /// The blocks, from `off` (64-byte aligned), `n · 4ny` long.
    blk_buf: Vec<f64>,
    off: usize,
}

/// The estimator's predictions for the current step, `x̃, ζ̃, φ̃, (cos, sin) φ̃,
/// p̃`, and the events per agent (counted where the predictions are made);
/// `x̃` and the pairs in the grouped layout of [`group_of`].
struct Pred {
    x_til: Vec<f64>,
    zeta_til: Vec<f64>,
    phi_til: Vec<f64>,
    trig_til: Vec<f64>,
    p_til: Vec<f64>,
    events: Vec<u64>,
}

/// The trigger test's results: who sent, the post-message `p̂, ζ̂`, and the
/// rows `L(r − p̂)` (updated message by message), `L(r − p)` and `L z̃`.
pub(super) struct Est {
    pub(super) sent: Vec<bool>,
    pub(super) p_hat: Vec<f64>,
    pub(super) zeta_hat: Vec<f64>,
    pub(super) lap_hat: Vec<f64>,
    pub(super) lap_true: Vec<f64>,
    pub(super) lap_z: Vec<f64>,
}

/// The trigger rounds' work space, allocated once: per parallel chunk the
/// chunk's senders (ascending), the round's senders and message deltas, the
/// candidates of the next round, the block sums of a complete graph, and the
/// per-agent quantities observers with details see.
pub(super) struct Work {
    lists: Vec<Vec<usize>>,
    /// The first test's senders as bits (agent `j`: bit `j % 64` of word
    /// `j / 64`): 1/8 of `sent`'s bytes, so that the row-by-row round's random
    /// look-ups of the neighbors' flags stay in the core's cache at 10^6 agents.
    fired: Vec<u64>,
    dv: Vec<f64>,
    round: Vec<usize>,
    candidates: Vec<usize>,
    mark: Vec<bool>,
    /// `Σ_j` of the first three vectors of the blocks (complete graph).
    sums: Vec<f64>,
    sum_dv: Vec<f64>,
    pub(super) err_sq: Vec<f64>,
    pub(super) eta_sq: Vec<f64>,
}

/// A vectorized simulation between steps; `NY, NX, NU, NS` as in
/// [`super::run`].
pub(super) struct Net<'a, const NY: usize, const NX: usize, const NU: usize, const NS: usize> {
    pub(super) c: Ctx<'a>,
    pub(super) ev: Eval<'a>,
    pub(super) inputs: Inputs<'a>,
    pub(super) truth: Truth,
    pred: Pred,
    pub(super) est: Est,
    pub(super) work: Work,
}

impl<'a, const NY: usize, const NX: usize, const NU: usize, const NS: usize>
    Net<'a, NY, NX, NU, NS>
{
    /// The state at `k = 0`: the configured initial states, and predictions
    /// equal to them (known to all; no message). (Over 80 lines: the initial
    /// value of every array of the groups, one field a line.)
    pub(super) fn new(
        model: &'a LpvModel,
        graph: &'a Graph,
        gains: &'a Gains,
        cfg: &'a crate::config::SimConfig,
        lp: crate::config::LoopParameters,
        estimator: EstimatorKind,
    ) -> Self {
        let n = graph.n();
        let ny = dim(NY, model.ny());
        let (nx, nu, nw) = (dim(NX, model.nx()), dim(NU, model.nu()), model.nw());
        let ns = dim(NS, model.n_vertices());
        debug_assert!((ny, nx, nu, ns) == (model.ny(), model.nx(), model.nu(), model.n_vertices()));
        let frame = model.has_frame();
        let lap = Laplacian::new(graph, ny);
        let mut ev = Eval::new(model, gains, cfg.controller);
        let gather = lap.complete.is_some() || lap.symmetric();
        let c = Ctx {
            model,
            graph,
            cfg,
            lp,
            lap,
            estimator,
            n,
            ny,
            nx,
            nu,
            nw,
            ns,
            frame,
            predicts_state: estimator != EstimatorKind::Zoh,
            parallel: n >= PARALLEL_MIN_AGENTS && rayon::current_num_threads() > 1,
            gather,
            fixpoint: cfg.trigger == TriggerMode::Fixpoint,
            lanes: Lanes::detect(),
        };
        // Every per-agent array in huge pages (crate::hugepage): at 10^6
        // agents the gathers of neighbors' blocks would miss the TLB.
        let x: Vec<f64> =
            crate::hugepage::collect(n * nx, cfg.initial_state.iter().flatten().copied());
        let phi: Vec<f64> = if frame {
            copied(&cfg.initial_heading)
        } else {
            filled(n, 0.0)
        };
        let zeta = filled(n * ny, 0.0);
        let mut p_til = filled(n * ny, 0.0);
        let mut trig_til = vec![NO_ROT; n];
        let mut alpha_hat = vec![0.0; ns];
        if let Some(th) = cfg.exogenous.as_ref().and_then(|x| x.theta.as_ref()) {
            ev.fixed_theta = true;
            ev.fixed_buf.copy_from_slice(&th[..model.ntheta()]);
        }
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
        let bs = 4 * ny;
        let blk_buf = filled(n * bs + 8, 0.0);
        let off = (blk_buf.as_ptr() as usize / 8).wrapping_neg() % 8;
        let g = Self::G;
        // The grouped arrays, each agent-major original dropped at once (peak memory).
        let pairs = |t: &dyn Fn(usize) -> (f64, f64)| {
            let mut v = filled(grouped_len(n, 2, g), 0.0);
            for i in 0..n {
                set_row(&mut v, i, g, &<[f64; 2]>::from(t(i)));
            }
            v
        };
        let trig_til = {
            let v = pairs(&|i| trig_til[i]);
            drop(trig_til);
            v
        };
        let x = {
            let v = to_grouped(&x, nx, g);
            drop(x);
            v
        };
        let pred = Pred {
            x_til: copied(&x),
            zeta_til: copied(&zeta),
            phi_til: copied(&phi),
            trig_til,
            p_til,
            events: filled(n, 0u64),
        };
        let est = Est {
            sent: filled(n, false),
            p_hat: filled(n * ny, 0.0),
            zeta_hat: copied(&zeta),
            lap_hat: filled(n * ny, 0.0),
            lap_true: filled(n * ny, 0.0),
            lap_z: filled(n * ny, 0.0),
        };
        let work = Work {
            lists: vec![Vec::new(); n.div_ceil(CHUNK)],
            fired: vec![0; n.div_ceil(64)],
            dv: Vec::new(),
            round: Vec::new(),
            candidates: Vec::new(),
            mark: filled(n, false),
            sums: vec![0.0; 3 * ny],
            sum_dv: vec![0.0; ny],
            err_sq: filled(n, 0.0),
            eta_sq: filled(n, 0.0),
        };
        let truth = Truth {
            x,
            phi,
            zeta,
            ztil: filled(grouped_len(n, ny, g), 0.0),
            alpha: filled(grouped_len(n, ns, g), 0.0),
            trig: pairs(&|_| NO_ROT),
            y: filled(grouped_len(n, ny, g), 0.0),
            p: filled(n * ny, 0.0),
            u: filled(grouped_len(n, nu, g), 0.0),
            blk_buf,
            off,
        };
        let inputs = Inputs::new(cfg, n, ny, nw, model.ts);
        Net {
            c,
            ev,
            inputs,
            truth,
            pred,
            est,
            work,
        }
    }

    /// The events per agent so far.
    pub(super) fn events(&self) -> &[u64] {
        &self.pred.events
    }

    /// Agents per group of the grouped arrays ([`group_of`]).
    const G: usize = group_of(
        dim(NY, usize::MAX),
        dim(NX, usize::MAX),
        dim(NU, usize::MAX),
        dim(NS, usize::MAX),
    );

    /// Agent `i`'s true state `x^i` (of width `out.len()` = nx), from the
    /// grouped layout.
    pub(super) fn state_of(&self, i: usize, out: &mut [f64]) {
        row_of(&self.truth.x, i, Self::G, out);
    }

    /// Step 1 from the true state: scheduling, outputs, input (of step `k`
    /// only) and every agent's block; returns whether some θ ∉ Θ.
    pub(super) fn measure(&mut self) -> bool {
        let Net {
            c,
            ev,
            inputs,
            truth,
            pred,
            ..
        } = self;
        let (ny, nu, ns) = (dim(NY, c.ny), dim(NU, c.nu), dim(NS, c.ns));
        let bs = 4 * ny;
        let Truth {
            x,
            phi,
            zeta,
            ztil,
            alpha,
            trig,
            y,
            p,
            u,
            blk_buf,
            off,
        } = truth;
        let blk = &mut blk_buf[*off..*off + c.n * bs];
        let rd = MeasureIn {
            c,
            r: &inputs.r,
            x,
            zeta,
            phi,
            ztil,
            p_til: &pred.p_til,
            g: Self::G,
        };
        let step1 = |ev: &mut Eval<'_>,
                     i0,
                     ac: &mut _,
                     uc: &mut _,
                     tc: &mut _,
                     yc: &mut _,
                     pc: &mut _,
                     bc: &mut _| {
            measure_chunk::<NY, NX, NU, NS>(&rd, ev, i0, (ac, uc, tc, yc, pc, bc))
        };
        if c.parallel {
            let ev = &*ev;
            (
                alpha.par_chunks_mut(ns * CHUNK),
                u.par_chunks_mut(nu * CHUNK),
                trig.par_chunks_mut(2 * CHUNK),
                y.par_chunks_mut(ny * CHUNK),
                p.par_chunks_mut(ny * CHUNK),
                blk.par_chunks_mut(bs * CHUNK),
            )
                .into_par_iter()
                .enumerate()
                .map_init(
                    || ev.clone(),
                    |ev, (ci, (ac, uc, tc, yc, pc, bc))| {
                        step1(ev, ci * CHUNK, ac, uc, tc, yc, pc, bc)
                    },
                )
                .reduce(|| false, |a, b| a || b)
        } else {
            step1(ev, 0, alpha, u, trig, y, p, blk)
        }
    }

    /// Step 2's first test on the predictions, `η̃ = L(r − p̃)` (rotations keep
    /// norms: world frame), with the rows of the metrics' `η = L(r − p)` and
    /// `z = L z̃`, and the post-message `p̂, ζ̂` of this test's senders, whose
    /// list (ascending) becomes the first round. (Over 80 lines: the
    /// disjoint borrows of the arrays and their chunks for rayon, one a line;
    /// the arithmetic is [`test_chunk`]'s.)
    pub(super) fn trigger_test(&mut self) {
        let Net {
            c,
            truth,
            pred,
            est,
            work,
            ..
        } = self;
        let ny = dim(NY, c.ny);
        let bs = 4 * ny;
        let blk = &truth.blk_buf[truth.off..truth.off + c.n * bs];
        let Work {
            lists,
            fired,
            sums,
            round,
            ..
        } = work;
        if c.lap.complete.is_some() {
            // Σ_j in agent order, as `Laplacian::apply`.
            sums.fill(0.0);
            for bi in blk.chunks_exact(bs) {
                for (s, v) in sums.iter_mut().zip(&bi[..3 * ny]) {
                    *s += v;
                }
            }
        }
        let rd = TestIn {
            c,
            blk,
            sums,
            p_til: &pred.p_til,
            p: &truth.p,
            zeta: &truth.zeta,
            zeta_til: &pred.zeta_til,
        };
        let step2 = |i0,
                     lhc: &mut _,
                     ltc: &mut _,
                     lzc: &mut _,
                     sc: &mut _,
                     phc: &mut _,
                     zhc: &mut _,
                     list: &mut _,
                     fc: &mut _| {
            test_chunk::<NY>(&rd, i0, (lhc, ltc, lzc, sc, phc, zhc), (list, fc))
        };
        let Est {
            sent,
            p_hat,
            zeta_hat,
            lap_hat,
            lap_true,
            lap_z,
        } = est;
        if c.parallel {
            (
                lap_hat.par_chunks_mut(ny * CHUNK),
                lap_true.par_chunks_mut(ny * CHUNK),
                lap_z.par_chunks_mut(ny * CHUNK),
                sent.par_chunks_mut(CHUNK),
                p_hat.par_chunks_mut(ny * CHUNK),
                zeta_hat.par_chunks_mut(ny * CHUNK),
                lists.par_iter_mut(),
                fired.par_chunks_mut(CHUNK / 64),
            )
                .into_par_iter()
                .enumerate()
                .for_each(|(ci, (lhc, ltc, lzc, sc, phc, zhc, list, fc))| {
                    step2(ci * CHUNK, lhc, ltc, lzc, sc, phc, zhc, list, fc)
                });
        } else {
            step2(
                0,
                lap_hat,
                lap_true,
                lap_z,
                sent,
                p_hat,
                zeta_hat,
                &mut lists[0],
                fired,
            );
        }
        // The senders in ascending order (chunk by chunk).
        round.clear();
        for l in lists.iter() {
            round.extend_from_slice(l);
        }
    }

    /// The messages of step 2: a message sets every holder's estimate of the
    /// sender to the truth (`p̂ ← p`, so `Δp̂ = p̃ − p`) and `L(r − p̂)` is
    /// updated incrementally. Fixpoint: retest the agents whose `η̂` changed
    /// (the neighbors of the round's senders) until nobody new violates. A
    /// large first round is applied row by row (in parallel), with the senders
    /// of each row in ascending order as `add_delta` applies them.
    pub(super) fn trigger_rounds(&mut self) {
        let mut first = true;
        while !self.work.round.is_empty() {
            let c = &self.c;
            let rows = first
                && c.gather
                && (c.lap.complete.is_some() || (c.parallel && self.work.round.len() * 8 >= c.n));
            first = false;
            if rows {
                self.round_by_rows();
            } else if !self.round_by_senders() {
                break;
            }
            self.send_round();
        }
    }

    /// One round applied row by row: every row gathers the deltas of its
    /// senders; the next round is the fixpoint's new violators (ascending).
    fn round_by_rows(&mut self) {
        let Net {
            c,
            truth,
            pred,
            est,
            work,
            ..
        } = self;
        let ny = dim(NY, c.ny);
        let bs = 4 * ny;
        let blk = &truth.blk_buf[truth.off..truth.off + c.n * bs];
        let Work {
            lists,
            fired,
            round,
            sum_dv,
            ..
        } = work;
        if c.lap.complete.is_some() {
            sum_dv.fill(0.0);
            for &i in round.iter() {
                let d = &at(blk, i, bs)[3 * ny..];
                for q in 0..ny {
                    sum_dv[q] += d[q];
                }
            }
        }
        // This round's senders are the first test's: `fired` holds `sent`.
        let (fired, sum_dv) = (&*fired, &*sum_dv);
        let sent_r = |j: usize| fired[j / 64] >> (j % 64) & 1 == 1;
        debug_assert!((0..c.n).all(|j| sent_r(j) == est.sent[j]));
        let (p_til, p) = (&pred.p_til, &truth.p);
        let (lap, sigma, fixpoint) = (&c.lap, c.lp.sigma, c.fixpoint);
        let rows1 = |i0: usize, lhc: &mut [f64], list: &mut Vec<usize>| {
            list.clear();
            for (li, lh) in lhc.chunks_exact_mut(ny).enumerate() {
                let j = i0 + li;
                lap.prefetch_row(j + PREFETCH_AHEAD, blk, bs, sent_r);
                let touched = lap.row_delta(j, sent_r, blk, bs, 3 * ny, sum_dv, lh);
                if fixpoint
                    && touched
                    && !sent_r(j)
                    && violated(err2(at(p_til, j, ny), at(p, j, ny)), sq(lh), sigma)
                {
                    list.push(j);
                }
            }
        };
        if c.parallel {
            est.lap_hat
                .par_chunks_mut(ny * CHUNK)
                .zip(lists.par_iter_mut())
                .enumerate()
                .for_each(|(ci, (lhc, list))| rows1(ci * CHUNK, lhc, list));
        } else {
            rows1(0, &mut est.lap_hat, &mut lists[0]);
        }
        round.clear();
        for l in lists.iter() {
            round.extend_from_slice(l);
        }
    }

    /// One round applied sender by sender ([`Laplacian::add_delta`]); then,
    /// in fixpoint mode, the next round from the senders' neighbors (each
    /// candidate's test reads only its own row, so the order of the tests
    /// does not matter; the round is sorted afterwards). Returns `false` when
    /// the rounds end here (single-pass mode).
    fn round_by_senders(&mut self) -> bool {
        let Net {
            c,
            truth,
            est,
            work,
            ..
        } = self;
        let ny = dim(NY, c.ny);
        let bs = 4 * ny;
        let blk = &truth.blk_buf[truth.off..truth.off + c.n * bs];
        let Work {
            dv,
            round,
            candidates,
            mark,
            ..
        } = work;
        dv.clear();
        for &i in round.iter() {
            dv.extend_from_slice(&at(blk, i, bs)[3 * ny..]);
        }
        c.lap.add_delta(round, dv, &mut est.lap_hat);
        if !c.fixpoint {
            return false;
        }
        let sent = &est.sent;
        candidates.clear();
        if c.lap.complete.is_some() {
            candidates.extend((0..c.n).filter(|&j| !sent[j]));
        } else {
            for &i in round.iter() {
                for &(j, _) in c.graph.stored_neighbors(i) {
                    if !sent[j] && !mark[j] {
                        mark[j] = true;
                        candidates.push(j);
                    }
                }
            }
            for &j in candidates.iter() {
                mark[j] = false;
            }
        }
        round.clear();
        for &j in candidates.iter() {
            if violated(
                err2(at(&est.p_hat, j, ny), at(&truth.p, j, ny)),
                sq(at(&est.lap_hat, j, ny)),
                c.lp.sigma,
            ) {
                round.push(j);
            }
        }
        round.sort_unstable();
        true
    }

    /// The round's senders send: their `p̂` (and `ζ̂`) become the truth.
    fn send_round(&mut self) {
        let ny = dim(NY, self.c.ny);
        let (est, truth) = (&mut self.est, &self.truth);
        for &j in &self.work.round {
            est.sent[j] = true;
            at_mut(&mut est.p_hat, j, ny).copy_from_slice(at(&truth.p, j, ny));
            if self.c.predicts_state {
                at_mut(&mut est.zeta_hat, j, ny).copy_from_slice(at(&truth.zeta, j, ny));
            }
        }
    }

    /// Step 3's sums: `(‖η‖², ‖z‖²)` of the true formation error and the
    /// performance output, in agent order as `sq` (both in one pass; a sum of
    /// squares does not depend on the sign of its initial zero); with
    /// `details`, every agent's `e'e` and `η̂'η̂` for the observer.
    pub(super) fn observe(&mut self, details: bool) -> (f64, f64) {
        let (est, truth) = (&self.est, &self.truth);
        let (mut eta2, mut zz) = (0.0, 0.0);
        for (a, b) in est.lap_true.iter().zip(&est.lap_z) {
            eta2 += a * a;
            zz += b * b;
        }
        if details {
            let ny = self.c.ny;
            for i in 0..self.c.n {
                let s = ny * i..ny * (i + 1);
                self.work.err_sq[i] = err2(&est.p_hat[s.clone()], &truth.p[s.clone()]);
                self.work.eta_sq[i] = sq(&est.lap_hat[s]);
            }
        }
        (eta2, zz)
    }

    /// Steps 5 and 4 for every agent: the predictions for `k + 1` from the
    /// estimates of step `k`, the plant, integrator, filter and heading
    /// updates (each agent reads and writes only its own rows), and with
    /// `fuse` (nothing exogenous changes at `k + 1`) step 1 of `k + 1`.
    /// Returns (all states finite, some θ ∉ Θ at `k + 1` when fused). (Over
    /// 80 lines: the disjoint borrows of the 16 arrays it writes and their
    /// chunks for rayon, one a line; the arithmetic is [`advance_chunk`]'s.)
    pub(super) fn advance(&mut self, k: usize, fuse: bool) -> (bool, bool) {
        let Net {
            c,
            ev,
            inputs,
            truth,
            pred,
            est,
            ..
        } = self;
        let (ny, nx, nu, ns) = (dim(NY, c.ny), dim(NX, c.nx), dim(NU, c.nu), dim(NS, c.ns));
        let bs = 4 * ny;
        let sh = Shared {
            c,
            k,
            fuse,
            any_w: inputs.any_w(),
            r: &inputs.r,
            w: &inputs.w,
            w_active: &inputs.w_active,
            est,
        };
        let Truth {
            x,
            phi,
            zeta,
            ztil,
            alpha,
            trig,
            y,
            p,
            u,
            blk_buf,
            off,
        } = truth;
        let blk = &mut blk_buf[*off..*off + c.n * bs];
        let Pred {
            x_til,
            zeta_til,
            phi_til,
            trig_til,
            p_til,
            events,
        } = pred;
        if c.parallel {
            let ev = &*ev;
            (
                x_til.par_chunks_mut(nx * CHUNK),
                zeta_til.par_chunks_mut(ny * CHUNK),
                phi_til.par_chunks_mut(CHUNK),
                trig_til.par_chunks_mut(2 * CHUNK),
                p_til.par_chunks_mut(ny * CHUNK),
                events.par_chunks_mut(CHUNK),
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
                        trig.par_chunks_mut(2 * CHUNK),
                        y.par_chunks_mut(ny * CHUNK),
                        p.par_chunks_mut(ny * CHUNK),
                        blk.par_chunks_mut(bs * CHUNK),
                    )
                        .into_par_iter(),
                )
                .enumerate()
                .map_init(
                    || ev.clone(),
                    |ev, (ci, (til, own))| {
                        advance_chunk::<NY, NX, NU, NS>(&sh, ev, ci * CHUNK, til, own)
                    },
                )
                .reduce(|| (true, false), |a, b| (a.0 && b.0, a.1 || b.1))
        } else {
            advance_chunk::<NY, NX, NU, NS>(
                &sh,
                ev,
                0,
                (x_til, zeta_til, phi_til, trig_til, p_til, events),
                (x, zeta, ztil, phi, alpha, u, trig, y, p, blk),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    //! The advance pass in lanes against the same pass agent by agent, bit for
    //! bit, array by array and step by step.
    use super::*;
    use crate::config::{Disturbance, LoopParameters, SimConfig};
    use crate::gains::VertexGains;
    use crate::model::{Scheduling, UnicycleParams};
    use nalgebra::DMatrix;

    /// Every array of a run's state, as bits.
    fn snapshot(net: &Net<'_, 2, 4, 2, 2>) -> Vec<u64> {
        let (t, p, e) = (&net.truth, &net.pred, &net.est);
        let arrays: [&[f64]; 19] = [
            &t.x,
            &t.phi,
            &t.zeta,
            &t.ztil,
            &t.alpha,
            &t.trig,
            &t.y,
            &t.p,
            &t.u,
            &t.blk_buf[t.off..t.off + 8 * net.c.n],
            &p.x_til,
            &p.zeta_til,
            &p.phi_til,
            &p.trig_til,
            &p.p_til,
            &e.p_hat,
            &e.zeta_hat,
            &e.lap_hat,
            &e.lap_true,
        ];
        let bits = arrays.iter().flat_map(|a| a.iter().map(|v| v.to_bits()));
        bits.chain(p.events.iter().copied())
            .chain(e.sent.iter().map(|&s| u64::from(s)))
            .collect()
    }

    /// ZOH, OLE and CLE (both headings) on 37 agents (nine groups of four and
    /// a tail of one), with senders and non-senders in one group, θ outside Θ
    /// (clamped and extrapolated), a disturbance pulse (its group runs agent
    /// by agent) and an agent whose state overflows (the masked kernels
    /// decline its group): every lane mode (`Portable`: `F4` lanes, `Avx`:
    /// `A4` registers, both on the grouped arrays) gives the bits of
    /// `Lanes::Off` (agent by agent, on copies of the grouped rows).
    ///
    /// Size: about 110 lines (a test): the six configurations, the nets side by
    /// side and the loop of `super::super::run` over them, compared per step.
    #[test]
    fn lanes_match_agent_by_agent_bit_for_bit() {
        let model = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        let gains = Gains {
            vertices: (0..model.vertices.len())
                .map(|l| VertexGains {
                    theta: model.vertex_theta(l),
                    fx: DMatrix::from_fn(2, 4, |r, c| -0.3 - 0.1 * (r + 2 * c + l) as f64),
                    fzeta: DMatrix::from_fn(2, 2, |r, c| if r == c { 0.8 } else { 0.05 }),
                })
                .collect(),
            gamma: 1.0,
            sigma: 1e-3,
        };
        let n = 37;
        let graph = Graph::random_regular(n, 4, 3).unwrap().normalized();
        let mut modes = vec![Lanes::Off, Lanes::Portable];
        if Lanes::detect() == Lanes::Avx {
            modes.push(Lanes::Avx);
        }
        let mut groups_declined = 0;
        use crate::estimator::CleHeading::{Estimate, Published};
        for (estimator, sched, heading, overflow) in [
            (EstimatorKind::Zoh, Scheduling::Clamp, Estimate, false),
            (EstimatorKind::Ole, Scheduling::Clamp, Estimate, false),
            (EstimatorKind::Ole, Scheduling::Extrapolate, Estimate, false),
            (EstimatorKind::Cle, Scheduling::Clamp, Estimate, false),
            (EstimatorKind::Cle, Scheduling::Clamp, Published, false),
            (EstimatorKind::Ole, Scheduling::Clamp, Estimate, true),
        ] {
            let mut cfg = SimConfig::new(n, &model, 1.0);
            cfg.controller = sched;
            cfg.cle_heading = heading;
            for i in 0..n {
                let s = i as f64;
                cfg.references[i] = vec![(0.7 * s).cos(), (0.7 * s).sin()];
                // θ = x₄ in and out of Θ.
                cfg.initial_state[i] = vec![
                    0.5 * (1.7 * s).sin(),
                    0.5 * (2.3 * s).cos(),
                    1.5 * (0.9 * s).sin(),
                    3.0 * (1.3 * s).sin(),
                ];
                cfg.initial_heading[i] = 0.4 * s;
            }
            if overflow {
                // Its neighbors' rows overflow too, and after a few steps every state.
                cfg.initial_state[9] = vec![1e155, 0.0, 1e155, 0.0];
            }
            cfg.disturbances = vec![Disturbance {
                agent: 21,
                channel: 1,
                value: 10.0,
                from: 0.1,
                to: 0.3,
            }];
            let lp = LoopParameters::default();
            let mut nets: Vec<_> = modes
                .iter()
                .map(|&mode| {
                    let mut net =
                        Net::<2, 4, 2, 2>::new(&model, &graph, &gains, &cfg, lp, estimator);
                    net.c.lanes = mode;
                    net
                })
                .collect();
            let kk = cfg.steps(model.ts);
            let mut measured = vec![None; nets.len()];
            let (mut sent_mixed, mut sends) = (0, 0);
            for k in 0..kk {
                let mut snaps = Vec::new();
                for (net, meas) in nets.iter_mut().zip(&mut measured) {
                    net.inputs.advance(k, &mut net.ev);
                    if meas.take().is_none() {
                        net.measure();
                    }
                    net.trigger_test();
                    net.trigger_rounds();
                    let s = &net.est.sent;
                    sends += s.iter().filter(|&&b| b).count();
                    sent_mixed += (0..n / 4)
                        .filter(|g| s[4 * g..4 * g + 4].iter().any(|&b| b))
                        .filter(|g| s[4 * g..4 * g + 4].iter().any(|&b| !b))
                        .count();
                    let fuse = k + 1 < kk && !net.inputs.change_due(k + 1);
                    let (_, out) = net.advance(k, fuse);
                    if fuse {
                        *meas = Some(out);
                    }
                    snaps.push(snapshot(net));
                }
                for (m, s) in modes.iter().zip(&snaps).skip(1) {
                    let first = (0..s.len()).find(|&q| s[q] != snaps[0][q]);
                    assert!(
                        first.is_none(),
                        "{estimator:?} {sched:?} step {k}: {m:?} differs at {first:?}: {:e} vs {:e}",
                        f64::from_bits(s[first.unwrap_or(0)]),
                        f64::from_bits(snaps[0][first.unwrap_or(0)])
                    );
                }
            }
            assert!(
                overflow || sent_mixed > 0,
                "some group mixes senders and non-senders ({sends} sends)"
            );
            let mut x9 = [0.0; 4];
            nets[0].state_of(9, &mut x9);
            groups_declined += usize::from(!x9.iter().all(|v| v.is_finite()));
        }
        assert!(groups_declined > 0, "agent 9's state overflows");
    }
}
