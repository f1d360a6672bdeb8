//! The per-chunk loops of [`super::net::Net`]'s parallel passes: each runs the
//! pass for the agents `i0 .. i0 + m` of one chunk, on the calling thread or as
//! one rayon task, reading the shared arrays and writing only the chunk's rows.

use super::net::{Ctx, Est};
use super::{at, at_mut, dim, measure_agent, span};
use crate::estimator::EstimatorKind;
use crate::kernel::{
    err2, sq, Eval, PlantInput, PlantState, PredictInput, PredictOutput, Scratch, PREFETCH_AHEAD,
};
use crate::trigger::violated;

/// What [`measure_chunk`] reads for every agent: the references, the true
/// `x, ζ, φ, z̃` and the predictions `p̃`.
pub(super) struct MeasureIn<'s, 'a> {
    pub(super) c: &'s Ctx<'a>,
    pub(super) r: &'s [f64],
    pub(super) x: &'s [f64],
    pub(super) zeta: &'s [f64],
    pub(super) phi: &'s [f64],
    pub(super) ztil: &'s [f64],
    pub(super) p_til: &'s [f64],
}

/// A chunk of step 1's outputs: `α, u, (cos, sin) φ, y, p` and the blocks.
pub(super) type MeasChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [(f64, f64)],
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
    for li in 0..tc.len() {
        let i = i0 + li;
        outside |= measure_agent(
            ev,
            &mut sc,
            c.frame,
            at(rd.r, i, ny),
            (
                at(rd.x, i, nx),
                at(rd.zeta, i, ny),
                (rd.phi[i], None),
                at(rd.ztil, i, ny),
                at(rd.p_til, i, ny),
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

/// A chunk of the predictions and event counts: `x̃, ζ̃, φ̃, (cos, sin) φ̃, p̃`, events.
pub(super) type TildeChunk<'m> = (
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [f64],
    &'m mut [(f64, f64)],
    &'m mut [f64],
    &'m mut [u64],
);

/// A chunk of the true states and step-1 outputs: `x, ζ, z̃, φ, α, u,
/// (cos, sin) φ, y, p` and the Laplacian blocks.
pub(super) type OwnChunk<'m> = (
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

/// [`Net::advance`] for the agents `i0 ..` of one chunk. (Over 80 lines: one
/// loop over the 23 per-agent rows of the chunk, zipped so that no index is
/// bounds-checked; cutting it would split the per-agent arithmetic in two
/// passes over memory.)
pub(super) fn advance_chunk<const NY: usize, const NX: usize, const NU: usize, const NS: usize>(
    sh: &Shared<'_, '_>,
    ev: &mut Eval<'_>,
    i0: usize,
    (xt, zt, pht, tt, pt, ec): TildeChunk<'_>,
    (xc, zc, ztc, pc, ac, uc, tc, yc, pp, bc): OwnChunk<'_>,
) -> (bool, bool) {
    let c = sh.c;
    let (ny, nx, nu, ns) = (dim(NY, c.ny), dim(NX, c.nx), dim(NU, c.nu), dim(NS, c.ns));
    let bs = 4 * ny;
    let (cfg, frame, k) = (c.cfg, c.frame, sh.k);
    let cle = c.estimator == EstimatorKind::Cle;
    let mut sc = Scratch::new(c.model);
    let (mut xh_small, mut xh_big) = ([0.0f64; 16], Vec::new());
    let xh: &mut [f64] = if nx <= 16 {
        &mut xh_small[..nx]
    } else {
        xh_big.resize(nx, 0.0);
        &mut xh_big
    };
    let (mut finite, mut outside) = (true, false);
    let m = pc.len();
    let est = sh.est;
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
        let (sent_i, wa) = (*sent_i, *wa);
        *ec += u64::from(sent_i);
        if c.predicts_state {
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
            w: (sh.any_w && wa).then(|| at(sh.w, i0 + li, c.nw)),
        };
        let st = PlantState {
            x: xc,
            zeta: zc,
            ztil: ztc,
            phi: pc,
        };
        ev.plant(c.lp.alpha_z, c.lp.beta_z, frame, &inp, st, &mut sc);
        finite &= xc.iter().all(|v| v.is_finite());
        if sh.fuse {
            // A sender's prediction φ̃ = φ + c_φᵀx is its new heading, the
            // same operations on the same values: its pair is reused.
            let known = c.predicts_state.then_some((*pht, *tt));
            outside |= measure_agent(
                ev,
                &mut sc,
                frame,
                ri,
                (xc, zc, (*pc, known), ztc, pt),
                (ac, uc, tc, yc, pp, bc),
            );
        }
    }
    (finite, outside)
}
