//! The per-chunk loops of [`super::net::Net`]'s parallel passes: each runs the
//! pass for the agents `i0 .. i0 + m` of one chunk, on the calling thread or as
//! one rayon task, reading the shared arrays and writing only the chunk's rows.

use super::net::{group_of, Ctx, Est};
use super::{at, at_mut, dim, measure_agent, span};
use crate::estimator::EstimatorKind;
use crate::kernel::eval::Shape;
use crate::kernel::fixed::{PlantFrom, PredictFrom};
use crate::kernel::lanes::{load, row_of, set_row, store, Pack, Portable, Rows, F4, LANES};
#[cfg(target_arch = "x86_64")]
use crate::kernel::lanes::{Avx, A4};
use crate::kernel::{
    err2, sq, Eval, PlantInput, PlantState, PredictInput, PredictOutput, Scratch, PREFETCH_AHEAD,
};
use crate::trigger::violated;

/// What [`measure_chunk`] reads for every agent: the references, the true
/// `x, ζ, φ, z̃` (`x, z̃` in the grouped layout of `g`) and the predictions `p̃`.
pub(super) struct MeasureIn<'s, 'a> {
    pub(super) c: &'s Ctx<'a>,
    pub(super) r: &'s [f64],
    pub(super) x: &'s [f64],
    pub(super) zeta: &'s [f64],
    pub(super) phi: &'s [f64],
    pub(super) ztil: &'s [f64],
    pub(super) p_til: &'s [f64],
    /// Agents per group of the grouped arrays ([`crate::kernel::lanes::grouped`]).
    pub(super) g: usize,
}

/// A chunk of step 1's outputs: `α, u, (cos, sin) φ, y` (grouped), `p` and
/// the blocks.
pub(super) type MeasChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
);

/// [`super::net::Net::measure`] for the agents `i0 ..` of one chunk; returns
/// whether some θ ∉ Θ.
pub(super) fn measure_chunk<const NY: usize, const NX: usize, const NU: usize, const NS: usize>(
    rd: &MeasureIn<'_, '_>,
    ev: &mut Eval<'_>,
    i0: usize,
    (ac, uc, tc, yc, pc, bc): MeasChunk<'_>,
) -> bool {
    let c = rd.c;
    let (ny, nx, nu, ns) = (dim(NY, c.ny), dim(NX, c.nx), dim(NU, c.nu), dim(NS, c.ns));
    let bs = 4 * ny;
    let mut sc = Scratch::new(c.model);
    let mut outside = false;
    let g = rd.g;
    // The agent's rows of the grouped arrays, copied out and back.
    let (mut xb, mut zb, mut ab, mut ub, mut yb) = (
        vec![0.0; nx],
        vec![0.0; ny],
        vec![0.0; ns],
        vec![0.0; nu],
        vec![0.0; ny],
    );
    for li in 0..pc.len() / ny {
        let i = i0 + li;
        row_of(rd.x, i, g, &mut xb);
        row_of(rd.ztil, i, g, &mut zb);
        let (tr, out) = measure_agent(
            ev,
            &mut sc,
            c.frame,
            at(rd.r, i, ny),
            (
                &xb,
                at(rd.zeta, i, ny),
                (rd.phi[i], None),
                &zb,
                at(rd.p_til, i, ny),
            ),
            (
                &mut ab,
                &mut ub,
                &mut yb,
                at_mut(pc, li, ny),
                at_mut(bc, li, bs),
            ),
        );
        outside |= out;
        set_row(ac, li, g, &ab);
        set_row(uc, li, g, &ub);
        set_row(tc, li, g, &[tr.0, tr.1]);
        set_row(yc, li, g, &yb);
    }
    outside
}

/// What [`test_chunk`] reads for every agent: the blocks (and their sums on a
/// complete graph), `p̃, p` and, for the state estimators, `ζ, ζ̃`.
pub(super) struct TestIn<'s, 'a> {
    pub(super) c: &'s Ctx<'a>,
    pub(super) blk: &'s [f64],
    pub(super) sums: &'s [f64],
    pub(super) p_til: &'s [f64],
    pub(super) p: &'s [f64],
    pub(super) zeta: &'s [f64],
    pub(super) zeta_til: &'s [f64],
}

/// A chunk of the first test's outputs: the rows `L(r − p̃)`, `L(r − p)`,
/// `L z̃`, who sent, and the post-message `p̂, ζ̂`.
pub(super) type TestChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [bool],
    &'m mut [f64],
    &'m mut [f64],
);

/// [`super::net::Net::trigger_test`] for the agents `i0 ..` of one chunk; the
/// chunk's senders (ascending) into `list` and as the bits of `fc` (bit `l`
/// of the chunk's words: agent `i0 + l`; `i0` a multiple of 64).
pub(super) fn test_chunk<const NY: usize>(
    rd: &TestIn<'_, '_>,
    i0: usize,
    (lhc, ltc, lzc, sc, phc, zhc): TestChunk<'_>,
    (list, fc): (&mut Vec<usize>, &mut [u64]),
) {
    let c = rd.c;
    let ny = dim(NY, c.ny);
    let bs = 4 * ny;
    let (lap, sigma) = (&c.lap, c.lp.sigma);
    list.clear();
    fc.fill(0);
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
        span(rd.p_til, i0, m, ny),
        span(rd.p, i0, m, ny),
        i0..i0 + m
    );
    for zpat!(lh, lt, lz, si, ph, pti, pi, i) in rows {
        lap.prefetch_row(i + PREFETCH_AHEAD, rd.blk, bs, |_| true);
        lap.rows_of(i, rd.blk, bs, rd.sums, acc);
        lh.copy_from_slice(at(acc, 0, ny));
        lt.copy_from_slice(at(acc, 1, ny));
        lz.copy_from_slice(at(acc, 2, ny));
        let fire = violated(err2(pti, pi), sq(lh), sigma);
        *si = fire;
        if fire {
            list.push(i);
            fc[(i - i0) / 64] |= 1 << ((i - i0) % 64);
        }
        ph.copy_from_slice(if fire { pi } else { pti });
    }
    if c.predicts_state {
        let rows = zip!(
            zhc.chunks_exact_mut(ny),
            sc.iter(),
            span(rd.zeta, i0, m, ny),
            span(rd.zeta_til, i0, m, ny)
        );
        for zpat!(zh, si, zi, zti) in rows {
            zh.copy_from_slice(if *si { zi } else { zti });
        }
    }
}

/// What [`advance_chunk`] reads for every agent.
pub(super) struct Shared<'s, 'a> {
    pub(super) c: &'s Ctx<'a>,
    pub(super) k: usize,
    pub(super) fuse: bool,
    pub(super) any_w: bool,
    pub(super) r: &'s [f64],
    pub(super) w: &'s [f64],
    pub(super) w_active: &'s [bool],
    pub(super) est: &'s Est,
}

/// A chunk of the predictions and event counts: `x̃, ζ̃, φ̃, (cos, sin) φ̃, p̃`,
/// events (`x̃` and the pairs in the grouped layout).
pub(super) type TildeChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [u64],
);

/// A chunk of the true states and step-1 outputs: `x, ζ, z̃, φ, α, u,
/// (cos, sin) φ, y, p` and the Laplacian blocks (`x, z̃, α, u`, the pairs and
/// `y` in the grouped layout).
pub(super) type OwnChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
);

/// How [`advance_chunk`] runs the unicycle's kernels: one agent at a time, or
/// four side by side in [`F4`] lanes (bit for bit the same, [`crate::kernel::lanes`]),
/// compiled for the baseline instruction set or, when the CPU has it, for AVX.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Lanes {
    /// Every agent by the scalar kernels (what the tests compare the lanes with).
    #[cfg_attr(not(test), allow(dead_code))]
    Off,
    /// Groups of four in `F4` lanes (SSE2 on x86-64: two instructions a lane group).
    Portable,
    /// Groups of four in `F4` lanes, compiled for AVX2 (one instruction; no
    /// FMA, which would round differently).
    Avx,
}

impl Lanes {
    /// The fastest the running CPU supports.
    pub(super) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") && std::arch::is_x86_feature_detected!("avx2")
        {
            return Lanes::Avx;
        }
        Lanes::Portable
    }
}

/// One agent's rows of a [`TildeChunk`] (a heading pair: `[cos, sin]`).
type TildeRow<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut f64,
    &'m mut [f64],
    &'m mut [f64],
    &'m mut u64,
);

/// One agent's rows of an [`OwnChunk`].
type OwnRow<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut f64,
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
);

/// What one agent's advance reads of the estimates and inputs: whether it
/// sent, `L(r − p̂)`, `ζ̂`, `p̂`, `r`, whether `w` is on, and its index in the
/// chunk.
type SharedRow<'s> = (
    bool,
    &'s [f64],
    &'s [f64],
    &'s [f64],
    &'s [f64],
    bool,
    usize,
);

/// The per-agent scratch of [`advance_agent`].
struct AgentScratch {
    sc: Scratch,
    xh_small: [f64; 16],
    xh_big: Vec<f64>,
}

impl AgentScratch {
    fn new(c: &Ctx<'_>) -> Self {
        AgentScratch {
            sc: Scratch::new(c.model),
            xh_small: [0.0; 16],
            xh_big: vec![0.0; if c.nx > 16 { c.nx } else { 0 }],
        }
    }
}

/// Steps 5, 4 and (with `fuse`) step 1 of `k + 1` for one agent, by the scalar
/// kernels; returns (its state finite, θ ∉ Θ at `k + 1`).
///
/// Size: about 85 lines: the three kernels' inputs and outputs spelled out
/// field by field (`PredictInput`, `PlantInput`, the fused step 1), with the
/// heading pairs copied between their `[cos, sin]` rows and the kernels' tuples.
#[inline(always)]
fn advance_agent(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    scr: &mut AgentScratch,
    i0: usize,
    (xt, zt, pht, tt, pt, ec): TildeRow<'_>,
    (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc): OwnRow<'_>,
    (sent_i, lh, zh, ph, ri, wa, li): SharedRow<'_>,
) -> (bool, bool) {
    let c = sh.c;
    let (cfg, frame, k) = (c.cfg, c.frame, sh.k);
    let cle = c.estimator == EstimatorKind::Cle;
    let sc = &mut scr.sc;
    let pair = |v: &[f64]| (v[0], v[1]);
    let trig = pair(tc);
    *ec += u64::from(sent_i);
    if c.predicts_state {
        let xh: &mut [f64] = if c.nx <= 16 {
            &mut scr.xh_small[..c.nx]
        } else {
            &mut scr.xh_big
        };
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
            sent_trig: sent_i.then_some(trig),
            k,
        };
        let mut trig_til = pair(tt);
        let out = PredictOutput {
            x_til: xt,
            zeta_til: zt,
            phi_til: pht,
            trig_til: &mut trig_til,
            p_til: pt,
        };
        ev.predict(cle, cfg.cle_heading, frame, &inp, out, sc);
        tt.copy_from_slice(&[trig_til.0, trig_til.1]);
    } else {
        pt.copy_from_slice(ph);
    }
    let inp = PlantInput {
        r: ri,
        trig,
        y: yc,
        lap_hat: lh,
        alpha: ac,
        u: uc,
        w: (sh.any_w && wa).then(|| at(sh.w, i0 + li, c.nw)),
    };
    let st = PlantState {
        x: xc,
        zeta: zc,
        ztil: ztc,
        phi: pc,
    };
    ev.plant(c.lp.alpha_z, c.lp.beta_z, frame, &inp, st, sc);
    let finite = xc.iter().all(|v| v.is_finite());
    let mut outside = false;
    if sh.fuse {
        // A sender's prediction φ̃ = φ + c_φᵀx is its new heading, the
        // same operations on the same values: its pair is reused.
        let known = c.predicts_state.then_some((*pht, pair(tt)));
        let (tr, out) = measure_agent(
            ev,
            sc,
            frame,
            ri,
            (xc, zc, (*pc, known), ztc, pt),
            (ac, uc, yc, pp, bc),
        );
        tc.copy_from_slice(&[tr.0, tr.1]);
        outside = out;
    }
    (finite, outside)
}

/// [`Net::advance`] for the agents `i0 ..` of one chunk: by [`F4`] lanes for
/// the unicycle's compiled kernels when `lanes` allows, else agent by agent.
pub(super) fn advance_chunk<const NY: usize, const NX: usize, const NU: usize, const NS: usize>(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    i0: usize,
    til: TildeChunk<'_>,
    own: OwnChunk<'_>,
) -> (bool, bool) {
    let unicycle = (NY, NX, NU, NS) == (2, 4, 2, 2) && ev.shape == Shape::U4x2x2x4x1;
    debug_assert_eq!(unicycle, group_of(NY, NX, NU, NS) == LANES);
    match (unicycle, sh.c.lanes, ev.sparse) {
        (false, _, _) => advance_scalar::<NY, NX, NU, NS>(sh, ev, i0, til, own),
        (true, Lanes::Off, _) => {
            advance_lanes::<false, false, _, F4>(sh, ev, i0, til, own, Portable)
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Lanes::Avx` is chosen only when the CPU has AVX2 (`Lanes::detect`).
        (true, Lanes::Avx, true) => unsafe { advance_avx::<true>(sh, ev, i0, til, own) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (true, Lanes::Avx, false) => unsafe { advance_avx::<false>(sh, ev, i0, til, own) },
        (true, _, true) => advance_lanes::<true, true, _, F4>(sh, ev, i0, til, own, Portable),
        (true, _, false) => advance_lanes::<false, true, _, F4>(sh, ev, i0, til, own, Portable),
    }
}

/// [`advance_lanes`] compiled for AVX2 (without FMA: Rust never contracts
/// `a * b + c` into one rounding, and the feature is not enabled here).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,avx2")]
unsafe fn advance_avx<const SP: bool>(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    i0: usize,
    til: TildeChunk<'_>,
    own: OwnChunk<'_>,
) -> (bool, bool) {
    // SAFETY: this function runs only on a CPU with AVX2.
    let rows = unsafe { Avx::new() };
    advance_lanes::<SP, true, _, A4>(sh, ev, i0, til, own, rows)
}

/// The chunk in groups of four agents in [`F4`] lanes ([`advance_group`]),
/// its arrays in the grouped layout of [`LANES`] (so that a group's rows are
/// plain vector loads and stores); a group that one lane would take through
/// another branch (a disturbance, a non-finite value the masked kernels must
/// not meet), every group without `GROUPS` (`Lanes::Off`), and the last
/// `m mod 4` agents run by [`advance_agent`], on copies of their rows.
#[inline(always)]
fn advance_lanes<const SP: bool, const GROUPS: bool, R: Rows, V: Pack>(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    i0: usize,
    til: TildeChunk<'_>,
    own: OwnChunk<'_>,
    rows_io: R,
) -> (bool, bool) {
    let c = sh.c;
    let mut scr = AgentScratch::new(c);
    let (xt, zt, pht, tt, pt, ec) = til;
    let (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc) = own;
    let m = pc.len();
    let (mut finite, mut outside) = (true, false);
    for l0 in (0..m).step_by(LANES) {
        if GROUPS && l0 + LANES <= m {
            let rows = GroupRows {
                til: (&mut *xt, &mut *zt, &mut *pht, &mut *tt, &mut *pt, &mut *ec),
                own: (
                    &mut *xc, &mut *zc, &mut *ztc, &mut *pc, &mut *ac, &mut *uc, &mut *tc,
                    &mut *yc, &mut *pp, &mut *bc,
                ),
            };
            if let Some((f, o)) = advance_group::<SP, R, V>(sh, ev, i0, l0, rows, rows_io) {
                finite &= f;
                outside |= o;
                continue;
            }
        }
        for li in l0..m.min(l0 + LANES) {
            let rows = GroupRows {
                til: (&mut *xt, &mut *zt, &mut *pht, &mut *tt, &mut *pt, &mut *ec),
                own: (
                    &mut *xc, &mut *zc, &mut *ztc, &mut *pc, &mut *ac, &mut *uc, &mut *tc,
                    &mut *yc, &mut *pp, &mut *bc,
                ),
            };
            let (f, o) = advance_grouped_agent(sh, ev, &mut scr, (i0, li), rows);
            finite &= f;
            outside |= o;
        }
    }
    (finite, outside)
}

/// [`advance_agent`] for agent `i0 + li` of a chunk whose arrays are grouped
/// by [`LANES`]: its rows of the grouped arrays copied out, and back after.
#[inline(always)]
fn advance_grouped_agent(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    scr: &mut AgentScratch,
    (i0, li): (usize, usize),
    rows: GroupRows<'_>,
) -> (bool, bool) {
    let est = sh.est;
    let (xt, zt, pht, tt, pt, ec) = rows.til;
    let (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc) = rows.own;
    let i = i0 + li;
    // The agent's rows of the grouped arrays, copied out and back.
    let (mut xtl, mut ttl, mut xl, mut ztl) = ([0.0; 4], [0.0; 2], [0.0; 4], [0.0; 2]);
    let (mut al, mut ul, mut tl, mut yl) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]);
    let grouped: [(&[f64], &mut [f64]); 8] = [
        (xt, &mut xtl),
        (tt, &mut ttl),
        (xc, &mut xl),
        (ztc, &mut ztl),
        (ac, &mut al),
        (uc, &mut ul),
        (tc, &mut tl),
        (yc, &mut yl),
    ];
    for (v, row) in grouped {
        row_of(v, li, LANES, row);
    }
    let (f, o) = advance_agent(
        sh,
        ev,
        scr,
        i0,
        (
            &mut xtl,
            at_mut(zt, li, 2),
            &mut pht[li],
            &mut ttl,
            at_mut(pt, li, 2),
            &mut ec[li],
        ),
        (
            &mut xl,
            at_mut(zc, li, 2),
            &mut ztl,
            &mut pc[li],
            &mut al,
            &mut ul,
            &mut tl,
            &mut yl,
            at_mut(pp, li, 2),
            at_mut(bc, li, 8),
        ),
        (
            est.sent[i],
            at(&est.lap_hat, i, 2),
            at(&est.zeta_hat, i, 2),
            at(&est.p_hat, i, 2),
            at(sh.r, i, 2),
            sh.w_active[i],
            li,
        ),
    );
    let back: [(&mut [f64], &[f64]); 8] = [
        (xt, &xtl),
        (tt, &ttl),
        (xc, &xl),
        (ztc, &ztl),
        (ac, &al),
        (uc, &ul),
        (tc, &tl),
        (yc, &yl),
    ];
    for (v, row) in back {
        set_row(v, li, LANES, row);
    }
    (f, o)
}

/// A chunk's arrays, reborrowed for one [`advance_group`].
struct GroupRows<'m> {
    til: TildeChunk<'m>,
    own: OwnChunk<'m>,
}

/// Steps 5, 4 and (with `fuse`) step 1 of `k + 1` for the four agents
/// `i0 + l0 ..` of the chunk in [`F4`] lanes, each lane the operations of
/// [`advance_agent`]; `None`, with nothing written, when a lane would take
/// another branch of the scalar kernels (then the caller runs them). The
/// grouped arrays are read and written by [`load`] and [`store`], the
/// agent-major ones through `io`.
///
/// Size: about 110 lines: loads of the rows into lanes, the three kernels,
/// and the stores of every row they write, which must all come after the
/// kernels' last possible `None`.
#[inline(always)]
fn advance_group<const SP: bool, R: Rows, V: Pack>(
    sh: &Shared<'_, '_>,
    ev: &Eval<'_>,
    i0: usize,
    l0: usize,
    rows: GroupRows<'_>,
    io: R,
) -> Option<(bool, bool)> {
    let c = sh.c;
    let est = sh.est;
    let g0 = i0 + l0;
    let w_on = &sh.w_active[g0..g0 + LANES];
    if sh.any_w && w_on.iter().any(|&on| on) {
        return None;
    }
    let (xt, zt, pht, tt, pt, ec) = rows.til;
    let (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc) = rows.own;
    let sent: [bool; LANES] = est.sent[g0..g0 + LANES].try_into().unwrap();
    let frame = c.frame;
    let lap_hat = lanes::<V, 2>(io.gather::<2>(&est.lap_hat, g0));
    let [tr_c, tr_s] = load::<2>(tc, l0);
    let trig = (V::from_f4(tr_c), V::from_f4(tr_s));
    let pick = |a: F4, b: F4| V::from_f4(F4::from_fn(|l| if sent[l] { a.0[l] } else { b.0[l] }));
    let pred = if c.predicts_state {
        let (x_now, x_til) = (load::<4>(xc, l0), load::<4>(xt, l0));
        let x_hat: [V; 4] = std::array::from_fn(|q| pick(x_now[q], x_til[q]));
        let (phi_now, phi_til) = (F4::from_fn(|l| pc[l0 + l]), F4::from_fn(|l| pht[l0 + l]));
        let [tt_c, tt_s] = load::<2>(tt, l0);
        let from = PredictFrom {
            x_hat: &x_hat,
            zeta_hat: &lanes(io.gather::<2>(&est.zeta_hat, g0)),
            phi_hat: pick(phi_now, phi_til),
            lap_hat: &lap_hat,
            est_trig: (pick(tr_c, tt_c), pick(tr_s, tt_s)),
            trig_til: (V::from_f4(tt_c), V::from_f4(tt_s)),
            k: sh.k,
        };
        let cle = c.estimator == EstimatorKind::Cle;
        Some(ev.predict_core::<V, 4, 2, 2, 1, 2, SP>(cle, c.cfg.cle_heading, frame, &from)?)
    } else {
        None
    };
    let p_til = match &pred {
        Some(p) => p.p_til,
        None => lanes(io.gather::<2>(&est.p_hat, g0)),
    };
    let r = lanes::<V, 2>(io.gather::<2>(sh.r, g0));
    let (alpha, u) = (lanes(load::<2>(ac, l0)), lanes(load::<2>(uc, l0)));
    let inp = PlantFrom::<V, 4, 2, 2, 4, 2> {
        r: &r,
        trig,
        y: &lanes(load::<2>(yc, l0)),
        lap_hat: &lap_hat,
        alpha: &alpha,
        u: &u,
        w: None,
    };
    let mut x = lanes::<V, 4>(load::<4>(xc, l0));
    let mut zeta = lanes::<V, 2>(io.gather::<2>(zc, l0));
    let mut ztil = lanes::<V, 2>(load::<2>(ztc, l0));
    let mut phi = V::from_f4(F4::from_fn(|l| pc[l0 + l]));
    let st = (&mut x, &mut zeta, &mut ztil, &mut phi);
    let (az, bz) = (c.lp.alpha_z, c.lp.beta_z);
    if !ev.plant_core::<V, 4, 2, 2, 4, 2, SP>(az, bz, frame, &inp, st) {
        return None;
    }
    let finite = crate::kernel::fixed::finite(&x);
    let meas = if sh.fuse {
        let known = pred.as_ref().map(|p| (p.phi_til, p.trig_til));
        Some(ev.measure_core::<V, 4, 2, 2, 1, 2, SP>(&x, &zeta, (phi, known), frame)?)
    } else {
        None
    };
    // Nothing can fail from here on: write the rows.
    for (e, s) in ec[l0..l0 + LANES].iter_mut().zip(sent) {
        *e += u64::from(s);
    }
    if let Some(p) = &pred {
        store(&mem(p.x_til), xt, l0);
        if let Some(z) = p.zeta_til {
            io.scatter(&mem(z), zt, l0);
        }
        io.scatter(&mem([p.phi_til]), pht, l0);
        store(&mem([p.trig_til.0, p.trig_til.1]), tt, l0);
    }
    io.scatter(&mem(p_til), pt, l0);
    store(&mem(x), xc, l0);
    io.scatter(&mem(zeta), zc, l0);
    store(&mem(ztil), ztc, l0);
    io.scatter(&mem([phi]), pc, l0);
    let mut outside = false;
    if let Some((a, uv, tr, y, p, out)) = meas {
        outside = out;
        store(&mem(a), ac, l0);
        store(&mem(uv), uc, l0);
        store(&mem([tr.0, tr.1]), tc, l0);
        store(&mem(y), yc, l0);
        io.scatter(&mem(p), pp, l0);
        let blk: [V; 8] = [
            r[0] - p_til[0],
            r[1] - p_til[1],
            r[0] - p[0],
            r[1] - p[1],
            ztil[0],
            ztil[1],
            p_til[0] - p[0],
            p_til[1] - p[1],
        ];
        io.scatter(&mem(blk), bc, l0);
    }
    Some((finite, outside))
}

/// `W` quantities from their memory form into the lane type `V`.
#[inline(always)]
fn lanes<V: Pack, const W: usize>(a: [F4; W]) -> [V; W] {
    // Plain loops (here and in `mem`): no generic call left compiled without AVX.
    let mut out = [V::splat(0.0); W];
    for q in 0..W {
        out[q] = V::from_f4(a[q]);
    }
    out
}

/// [`lanes`]' inverse.
#[inline(always)]
fn mem<V: Pack, const W: usize>(a: [V; W]) -> [F4; W] {
    let mut out = [F4([0.0; LANES]); W];
    for q in 0..W {
        out[q] = a[q].to_f4();
    }
    out
}

/// [`advance_chunk`] agent by agent, for the shapes whose arrays are
/// agent-major (groups of one). (Over 80 lines: one loop over the 23
/// per-agent rows of the chunk, zipped so that no index is bounds-checked.)
fn advance_scalar<const NY: usize, const NX: usize, const NU: usize, const NS: usize>(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    i0: usize,
    (xt, zt, pht, tt, pt, ec): TildeChunk<'_>,
    (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc): OwnChunk<'_>,
) -> (bool, bool) {
    let c = sh.c;
    let (ny, nx, nu, ns) = (dim(NY, c.ny), dim(NX, c.nx), dim(NU, c.nu), dim(NS, c.ns));
    let bs = 4 * ny;
    debug_assert_eq!(group_of(NY, NX, NU, NS), 1);
    let mut scr = AgentScratch::new(c);
    let (mut finite, mut outside) = (true, false);
    let m = pc.len();
    let est = sh.est;
    let rows = zip!(
        xt.chunks_exact_mut(nx),
        zt.chunks_exact_mut(ny),
        pht.iter_mut(),
        tt.chunks_exact_mut(2),
        pt.chunks_exact_mut(ny),
        ec.iter_mut(),
        xc.chunks_exact_mut(nx),
        zc.chunks_exact_mut(ny),
        ztc.chunks_exact_mut(ny),
        pc.iter_mut(),
        ac.chunks_exact_mut(ns),
        uc.chunks_exact_mut(nu),
        tc.chunks_exact_mut(2),
        yc.chunks_exact_mut(ny),
        pp.chunks_exact_mut(ny),
        bc.chunks_exact_mut(bs),
        est.sent[i0..i0 + m].iter(),
        span(&est.lap_hat, i0, m, ny),
        span(&est.zeta_hat, i0, m, ny),
        span(&est.p_hat, i0, m, ny),
        span(sh.r, i0, m, ny),
        sh.w_active[i0..i0 + m].iter(),
        0..m
    );
    for zpat!(
        xt, zt, pht, tt, pt, ec, xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc, sent_i, lh, zh, ph, ri,
        wa, li
    ) in rows
    {
        let (f, o) = advance_agent(
            sh,
            ev,
            &mut scr,
            i0,
            (xt, zt, pht, tt, pt, ec),
            (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc),
            (*sent_i, lh, zh, ph, ri, *wa, li),
        );
        finite &= f;
        outside |= o;
    }
    (finite, outside)
}
