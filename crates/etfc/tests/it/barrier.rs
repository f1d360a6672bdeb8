//! The barrier (path-following) fast path for `min t` (`synthesis::barrier`)
//! against Clarabel: the paper scenario, random feasible LPV problems, an
//! infeasible design, the unbounded problem without a decay rate, small problems
//! with known answers, the sped-up analytic center against reference gains, and
//! a timing report (`cargo test --release -p etfc --test it -- barrier:: --nocapture`).
//!
//! Every barrier answer is checked on its own, without trusting either solver:
//! the point is strictly feasible, and the returned dual matrices `Z_i ⪰ 0` with
//! `Σ_i tr(B_ik Z_i) = [k = t] − r_k` give, by weak duality, `t ≥ D + Σ_k v_k r_k`
//! for every feasible `v` (`D = −Σ_i tr(C_i Z_i)`). Clarabel's answer at its
//! default tolerance (1e-8) is *not* the minimum on these badly scaled problems
//! (on the paper's it is 1.4 % above it in `t`): the comparisons check that
//! both answers respect the certified bracket, and report the differences.

use crate::common::*;
use etfc::model::{LpvModel, VertexMatrices};
use etfc::synthesis::check::min_eigenvalues;
use etfc::synthesis::solver::barrier::{self, BarrierError, BarrierOutcome};
use etfc::synthesis::solver::center::{analytic_center, strictly_feasible};
use etfc::synthesis::solver::conic::{self, ConicObjective, ConicOutcome, ConicProblem};
use etfc::synthesis::{AffineLmi, LmiProblem};
use nalgebra::DMatrix;
use std::time::Instant;

const TOL: f64 = 1e-9;

/// The blocks of `synthesize`: every LMI, then `S ≻ 0`.
fn blocks_of(p: &LmiProblem) -> Vec<AffineLmi> {
    let mut b: Vec<AffineLmi> = (0..p.lmis.len()).map(|i| p.affine_lmi(i)).collect();
    b.push(p.affine_s());
    b
}

fn paper_problem() -> LmiProblem {
    LmiProblem::new(
        &paper_model(),
        &[3.0, 3.0],
        1e-3,
        0.01,
        0.1,
        false,
        Some(0.997),
    )
}

fn clarabel_min(p: &LmiProblem, blocks: &[AffineLmi]) -> ConicOutcome {
    conic::solve(&ConicProblem {
        n_vars: p.n_vars(),
        blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::Minimize(p.t_index()),
    })
    .expect("Clarabel runs")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `tr(B Z)` for `B` given by its lower-triangle entries.
fn tr_bz(entries: &[(usize, usize, f64)], z: &DMatrix<f64>) -> f64 {
    entries
        .iter()
        .map(|&(r, c, b)| {
            if r == c {
                b * z[(r, c)]
            } else {
                2.0 * b * z[(r, c)]
            }
        })
        .sum()
}

/// The weak-duality certificate of a barrier answer, recomputed from its `Z_i`.
struct Certificate {
    /// `D = −Σ_i tr(C_i Z_i)`.
    dual_objective: f64,
    /// `r_k = [k = obj] − Σ_i tr(B_ik Z_i)`.
    residual: Vec<f64>,
    /// Eigenvalues of every `Z_i`.
    dual_eigenvalues: Vec<Vec<f64>>,
}

impl Certificate {
    /// Lower bound on `v_obj` for a *feasible* point `v`: `D + Σ_k v_k r_k`.
    fn bound_at(&self, v: &[f64]) -> f64 {
        self.dual_objective
            + v.iter()
                .zip(&self.residual)
                .map(|(a, b)| a * b)
                .sum::<f64>()
    }

    /// Lower bound on `v_obj` at *any* point `v`, feasible or not.
    ///
    /// Expanding `F_i(v) = C_i + Σ_k v_k B_ik` and using the definitions of `D`
    /// and `r` gives the identity `v_obj = D + Σ_k v_k r_k + Σ_i tr(F_i(v) Z_i)`.
    /// Weak duality drops the last sum, which is ≥ 0 only when every `F_i(v) ⪰ 0`.
    /// In general, with `Z_i = Σ_j μ_j q_j q_jᵀ` (orthonormal `q_j`),
    /// `tr(F Z) = Σ_j μ_j q_jᵀ F q_j` and `q_jᵀ F q_j ∈ [λmin(F), λmax(F)]`, so
    /// `tr(F_i Z_i) ≥ Σ_j μ_j · (λmin(F_i) if μ_j ≥ 0 else λmax(F_i))`.
    /// Returns that bound and the correction (the last sum; negative when `v`
    /// violates a block).
    fn bound_anywhere(&self, blocks: &[AffineLmi], v: &[f64]) -> (f64, f64) {
        let mut correction = 0.0;
        for (b, mu) in blocks.iter().zip(&self.dual_eigenvalues) {
            let f = b.eval(v).symmetric_eigenvalues();
            let (lo, hi) = (f.min(), f.max());
            correction += mu
                .iter()
                .map(|&m| if m >= 0.0 { m * lo } else { m * hi })
                .sum::<f64>();
        }
        (self.bound_at(v) + correction, correction)
    }
}

/// Checks a barrier answer independently: strictly feasible point (raw smallest
/// eigenvalue of every block > 0), `Z_i ⪰ 0`, and a duality gap matching the
/// reported one. Returns the certificate.
fn check_answer(blocks: &[AffineLmi], n: usize, obj: usize, out: &BarrierOutcome) -> Certificate {
    assert_eq!(out.x.len(), n);
    assert_eq!(out.objective, out.x[obj]);
    assert!(strictly_feasible(blocks, &out.x).is_ok());
    for b in blocks {
        let (raw, _) = min_eigenvalues(&b.eval(&out.x));
        assert!(raw > 0.0, "smallest eigenvalue {raw:e}");
    }
    assert_eq!(out.dual.len(), blocks.len());
    let mut residual = vec![0.0; n];
    residual[obj] = 1.0;
    let mut d = 0.0;
    // The size of the terms the bound sums: its rounding error is ~1e−16 of it.
    let mut magnitude = 0.0;
    let mut dual_eigenvalues = Vec::with_capacity(blocks.len());
    for (b, z) in blocks.iter().zip(&out.dual) {
        let zmax = z.abs().max();
        let mu = z.clone().symmetric_eigenvalues();
        let zmin = mu.min();
        dual_eigenvalues.push(mu.iter().copied().collect());
        assert!(zmin >= -1e-9 * zmax, "Z not ⪰ 0: {zmin:e} (max {zmax:e})");
        for (k, entries) in &b.terms {
            let tz = tr_bz(entries, z);
            residual[*k] -= tz;
            magnitude += (out.x[*k] * tz).abs();
        }
        d -= b.constant.dot(z);
        magnitude += b.constant.dot(z).abs();
    }
    let cert = Certificate {
        dual_objective: d,
        residual,
        dual_eigenvalues,
    };
    let bound = cert.bound_at(&out.x);
    // The recomputed bracket [bound, objective] has the reported width, up to the
    // rounding of Z = (W − W ΔF W)/τ near the boundary (W ~ 1/λ_min(F)) and of
    // the sum itself (large iterates of an unbounded set: 1e−12 of its terms).
    let scale = out.objective.abs().max(1.0);
    let rounding = 1e-12 * magnitude;
    assert!(bound <= out.objective + 1e-12 * scale + rounding);
    assert!(
        out.objective - bound <= (10.0 * out.gap).max(1e-8 * scale) + rounding,
        "recomputed gap {:e} vs reported {:e} (sum of terms of size {magnitude:e})",
        out.objective - bound,
        out.gap
    );
    // Two-sided: the plain dual objective D itself lies within the reported
    // gap of the objective (to the factor the acceptance allows), so a dual
    // residual term Σ_k x_k r_k of either sign is part of the reported gap.
    assert!(
        (out.objective - cert.dual_objective).abs() <= 10.0 * out.gap + 1e-12 * scale + rounding,
        "objective − D = {:e} vs reported gap {:e}",
        out.objective - cert.dual_objective,
        out.gap
    );
    assert!(out.gap <= TOL * scale);
    cert
}

#[test]
fn paper_min_t_against_clarabel() {
    let p = paper_problem();
    let blocks = blocks_of(&p);
    let (n, ti) = (p.n_vars(), p.t_index());
    let cl = clarabel_min(&p, &blocks);
    assert!(cl.solved, "{}", cl.status);
    let out = barrier::minimize(&blocks, n, ti, None, TOL).expect("barrier solves the paper LMI");
    let cert = check_answer(&blocks, n, ti, &out);
    let (g_b, g_c) = (out.objective.sqrt(), cl.x[ti].sqrt());
    let cl_feasible = strictly_feasible(&blocks, &cl.x).is_ok();
    let (cl_bound, correction) = cert.bound_anywhere(&blocks, &cl.x);
    eprintln!(
        "paper: γ_min barrier {g_b:.10} (t {:.10e}, certified gap {:.1e}, {} Newton iterations, \
         {} in phase I); Clarabel {g_c:.10} (t {:.10e}, {}{}); rel. diff of γ {:.2e}; the dual \
         certificate bounds t ≥ {:.10e} at Clarabel's point (correction {correction:.1e})",
        out.objective,
        out.gap,
        out.iterations,
        out.phase1_iterations,
        cl.x[ti],
        cl.status,
        if cl_feasible {
            ""
        } else {
            ", point not strictly feasible"
        },
        rel(g_b, g_c),
        cl_bound
    );
    // Both answers respect the certified bracket: Clarabel's t is above the
    // lower bound at its point (exact for infeasible points too, see
    // `bound_anywhere`; the tolerance is rounding only), and the barrier's
    // optimum is no worse than Clarabel's point when that point is feasible.
    assert!(cl.x[ti] >= cl_bound - 1e-8 * cl.x[ti].abs().max(1.0));
    if cl_feasible {
        assert!(out.objective <= cl.x[ti] * (1.0 + 1e-9));
    }
    // Clarabel's default-tolerance γ_min is 0.7 % above the minimum (docs/method.md §4's
    // 0.4187 = 1.3 · 0.32206 is defined by it): the barrier's point is strictly
    // feasible with t 1.4 % lower, checked on the dense LMIs of the certificate.
    let c = p.unpack(&out.x);
    for i in 0..p.lmis.len() {
        let (raw, _) = min_eigenvalues(&p.lmi_matrix(i, &c, true));
        assert!(raw > 0.0);
    }
    assert!(min_eigenvalues(&c.s).0 > 0.0);
    assert!(out.objective < 0.99 * cl.x[ti]);

    // From a strictly feasible start (Clarabel's point with t raised, or the
    // barrier's own if that is not strictly feasible): no phase I, the same
    // optimum.
    let mut start = cl.x.clone();
    start[ti] *= 1.5;
    if strictly_feasible(&blocks, &start).is_err() {
        eprintln!("paper: Clarabel's point with t raised is not strictly feasible; warm start from the barrier's point");
        start = out.x.clone();
        start[ti] *= 1.5;
    }
    assert!(strictly_feasible(&blocks, &start).is_ok());
    let warm = barrier::minimize(&blocks, n, ti, Some(&start), TOL).unwrap();
    assert_eq!(warm.phase1_iterations, 0);
    check_answer(&blocks, n, ti, &warm);
    assert!(rel(warm.objective, out.objective) <= 1e-8);
    eprintln!("paper, warm start: {} Newton iterations", warm.iterations);
    // Deterministic: bit-for-bit the same answer again.
    let again = barrier::minimize(&blocks, n, ti, None, TOL).unwrap();
    assert_eq!(again.x, out.x);
    assert_eq!(again.iterations, out.iterations);
}

/// xorshift64*: a deterministic generator for the random problems.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + ((hi - lo + 1) as f64 * self.next()) as usize
    }
    fn matrix(&mut self, r: usize, c: usize, s: f64) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| self.uniform(-s, s))
    }
}

/// A random small LPV agent (nθ = 1: two vertices) with a stable-ish `A`.
fn random_model(rng: &mut Rng, nx: usize, nu: usize, ny: usize) -> LpvModel {
    let a0 = DMatrix::<f64>::identity(nx, nx) * rng.uniform(0.8, 0.98) + rng.matrix(nx, nx, 0.1);
    let bu0 = rng.matrix(nx, nu, 1.0);
    let cy = rng.matrix(ny, nx, 1.0);
    let vertices = (0..2)
        .map(|_| VertexMatrices {
            a: &a0 + rng.matrix(nx, nx, 0.05),
            bu: &bu0 + rng.matrix(nx, nu, 0.1),
            bw: rng.matrix(nx, 1, 0.5),
            cy: cy.clone(),
        })
        .collect();
    LpvModel::from_vertices(
        0.1,
        vec![-1.0],
        vec![1.0],
        vertices,
        rng.matrix(1, nx, 1.0),
        None,
    )
    .expect("valid random model")
}

/// `λ2`, `λN` of a random connected graph (a path plus random extra edges,
/// random weights).
fn random_lambdas(rng: &mut Rng) -> (f64, f64) {
    let n = rng.int(3, 5);
    let mut edges = Vec::new();
    for i in 0..n - 1 {
        edges.push((i, i + 1, rng.uniform(0.3, 1.5)));
    }
    for i in 0..n {
        for j in i + 2..n {
            if rng.next() < 0.4 {
                edges.push((i, j, rng.uniform(0.3, 1.5)));
            }
        }
    }
    etfc::graph::Graph::from_weighted_edges(n, &edges)
        .expect("valid graph")
        .lambda2_lambda_n()
        .unwrap()
}

/// A random design: `σ` below `1/λN²`, decay rate in [0.99, 0.999], random filter pole.
fn random_problem(rng: &mut Rng, nx: usize, nu: usize, ny: usize) -> LmiProblem {
    let model = random_model(rng, nx, nu, ny);
    let (l2, ln) = random_lambdas(rng);
    let sigma = rng.uniform(0.01, 0.3) / (ln * ln);
    let r = rng.uniform(0.99, 0.999);
    let alpha_z = rng.uniform(-0.5, 0.5);
    LmiProblem::new(&model, &[l2, ln], sigma, alpha_z, 0.1, false, Some(r))
}

/// Random fully observed agents (nx = ny = nu = 2): well-posed problems (bounded
/// sublevel sets; the analytic center of the centered objective exists).
#[test]
fn random_lpv_problems_against_clarabel() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let (mut compared, mut agree, mut skipped) = (0, 0, 0);
    for case in 0..16 {
        let p = random_problem(&mut rng, 2, 2, 2);
        let blocks = blocks_of(&p);
        let (n, ti) = (p.n_vars(), p.t_index());
        let cl = clarabel_min(&p, &blocks);
        if !cl.solved {
            eprintln!("case {case}: Clarabel {}: skipped", cl.status);
            skipped += 1;
            continue;
        }
        let out = barrier::minimize(&blocks, n, ti, None, TOL)
            .unwrap_or_else(|e| panic!("case {case}: barrier failed: {e}"));
        let cert = check_answer(&blocks, n, ti, &out);
        let d = rel(out.objective, cl.x[ti]);
        let cl_feasible = strictly_feasible(&blocks, &cl.x).is_ok();
        eprintln!(
            "case {case}: σ {:.2e} r {:.4}: t barrier {:.10e} (gap {:.0e}, {} its, {} phase I), \
             Clarabel {:.10e} ({}{}), rel. diff {d:.1e}",
            p.sigma,
            p.decay_rate.unwrap(),
            out.objective,
            out.gap,
            out.iterations,
            out.phase1_iterations,
            cl.x[ti],
            cl.status,
            if cl_feasible {
                ""
            } else {
                ", point not strictly feasible"
            }
        );
        // The certified bracket holds for Clarabel's point, with the exact
        // correction for a point that violates a block (`bound_anywhere`: weak
        // duality alone, `cert.bound_at`, holds only at feasible points; an
        // `AlmostSolved` point may lie outside the feasible set with t below the
        // minimum). The tolerance is for rounding only. The barrier is never worse
        // than a strictly feasible Clarabel point.
        let (bound, correction) = cert.bound_anywhere(&blocks, &cl.x);
        eprintln!(
            "case {case}: certified bound at Clarabel's point {bound:.10e} (weak duality \
             {:.10e}, correction {correction:.1e})",
            cert.bound_at(&cl.x)
        );
        assert!(
            cl.x[ti] >= bound - 1e-8 * cl.x[ti].abs().max(1.0),
            "case {case}: Clarabel's t {:e} below the certified bound {bound:e} (correction \
             {correction:e})",
            cl.x[ti]
        );
        if cl_feasible {
            assert!(correction >= -1e-8 * cl.x[ti].abs().max(1.0), "case {case}");
            assert!(out.objective <= cl.x[ti] * (1.0 + 1e-9), "case {case}");
        }
        compared += 1;
        if d <= 1e-6 {
            agree += 1;
        }
    }
    eprintln!(
        "{compared} random problems compared ({agree} agree to 1e-6; the others: Clarabel above \
         the certified minimum), {skipped} skipped"
    );
    assert!(compared >= 5);
    assert!(agree >= 3);
}

/// Partially observed agents (ny < nx) often have unbounded feasible sets: the
/// barrier must then stop cleanly (an error for the fallback, or a certified
/// answer), never loop or panic.
#[test]
fn random_unbounded_problems_stop_cleanly() {
    let mut rng = Rng(0x0123_4567_89AB_CDEF);
    let (mut ok, mut errors) = (0, 0);
    for case in 0..6 {
        let p = random_problem(&mut rng, 3, 1 + case % 2, 1);
        let blocks = blocks_of(&p);
        let (n, ti) = (p.n_vars(), p.t_index());
        let started = Instant::now();
        match barrier::minimize(&blocks, n, ti, None, TOL) {
            Ok(out) => {
                check_answer(&blocks, n, ti, &out);
                // Within the iteration budget (no timing assertion: a loaded
                // machine is slow, not wrong).
                assert!(out.iterations <= barrier::MAX_NEWTON, "case {case}");
                ok += 1;
            }
            Err(e) => {
                eprintln!("case {case}: {e}");
                errors += 1;
            }
        }
        eprintln!(
            "case {case}: {:.1} ms",
            started.elapsed().as_secs_f64() * 1e3
        );
    }
    eprintln!("partially observed: {ok} certified answers, {errors} errors (fallback)");
}

#[test]
fn infeasible_design_is_reported() {
    // σλ² = 0.2·9 ≥ 1: the constant e/η̂ block [[1, −λ], [−λ, 1/σ]] is indefinite.
    let p = LmiProblem::new(
        &paper_model(),
        &[3.0, 3.0],
        0.2,
        0.01,
        0.1,
        false,
        Some(0.997),
    );
    let blocks = blocks_of(&p);
    let r = barrier::minimize(&blocks, p.n_vars(), p.t_index(), None, TOL);
    assert_eq!(r.unwrap_err(), BarrierError::Infeasible);
    let cl = clarabel_min(&p, &blocks);
    assert!(cl.infeasible, "{}", cl.status);
}

#[test]
fn unbounded_without_decay_rate_stops() {
    // Without the decay rate the feasible set is unbounded along a ray (docs/method.md §4).
    let p = LmiProblem::new(&paper_model(), &[3.0, 3.0], 1e-3, 0.01, 0.1, false, None);
    let blocks = blocks_of(&p);
    let started = Instant::now();
    let r = barrier::minimize(&blocks, p.n_vars(), p.t_index(), None, TOL);
    eprintln!(
        "no decay rate: {} after {:.1} ms",
        match &r {
            Ok(o) => format!("t = {:e} ({} iterations)", o.objective, o.iterations),
            Err(e) => e.to_string(),
        },
        started.elapsed().as_secs_f64() * 1e3
    );
    match r {
        Err(BarrierError::Stalled(_))
        | Err(BarrierError::Excluded { .. })
        | Err(BarrierError::Singular)
        | Err(BarrierError::IterationLimit(_)) => {}
        // Acceptable only with a valid certificate.
        Ok(o) => {
            check_answer(&blocks, p.n_vars(), p.t_index(), &o);
        }
        Err(e) => panic!("unexpected {e:?}"),
    }
}

fn scalar(c: f64, terms: Vec<(usize, f64)>) -> AffineLmi {
    AffineLmi {
        constant: DMatrix::from_element(1, 1, c),
        terms: terms
            .into_iter()
            .map(|(k, b)| (k, vec![(0, 0, b)]))
            .collect(),
    }
}

#[test]
fn small_problems_with_known_answers() {
    // min x s.t. x − 1 > 0, 3 − x > 0: x* = 1 (phase I from 0).
    let b = [scalar(-1.0, vec![(0, 1.0)]), scalar(3.0, vec![(0, -1.0)])];
    let out = barrier::minimize(&b, 1, 0, None, 1e-10).unwrap();
    assert!((out.objective - 1.0).abs() <= 1e-9, "{}", out.objective);
    assert!(out.phase1_iterations > 0);
    // min y s.t. y ≥ x, y ≥ 4 − x, 1 < x < 3, from a feasible start: y* = 2 at x = 2.
    let b2 = [
        scalar(-1.0, vec![(0, 1.0)]),
        scalar(3.0, vec![(0, -1.0)]),
        scalar(0.0, vec![(0, -1.0), (1, 1.0)]),
        scalar(-4.0, vec![(0, 1.0), (1, 1.0)]),
    ];
    let out = barrier::minimize(&b2, 2, 1, Some(&[2.5, 3.0]), 1e-10).unwrap();
    assert_eq!(out.phase1_iterations, 0);
    assert!((out.objective - 2.0).abs() <= 1e-8, "{}", out.objective);
    assert!((out.x[0] - 2.0).abs() <= 1e-6, "{:?}", out.x);
    // min t s.t. [[t, 1], [1, x]] ≻ 0, 4 − x > 0: t ≥ 1/x ⇒ t* = 1/4 at x = 4.
    let m = AffineLmi {
        constant: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]),
        terms: vec![(0, vec![(0, 0, 1.0)]), (1, vec![(1, 1, 1.0)])],
    };
    let b3 = [m, scalar(4.0, vec![(1, -1.0)])];
    let out = barrier::minimize(&b3, 2, 0, None, 1e-10).unwrap();
    assert!((out.objective - 0.25).abs() <= 1e-9, "{}", out.objective);
    assert!((out.x[1] - 4.0).abs() <= 1e-6);
    // Infeasible: x > 1 and x < 0.5.
    let bi = [scalar(-1.0, vec![(0, 1.0)]), scalar(0.5, vec![(0, -1.0)])];
    assert_eq!(
        barrier::minimize(&bi, 1, 0, None, 1e-9).unwrap_err(),
        BarrierError::Infeasible
    );
    // Unbounded objective: min x s.t. 1 − x > 0.
    let bu = [scalar(1.0, vec![(0, -1.0)])];
    assert!(matches!(
        barrier::minimize(&bu, 1, 0, None, 1e-9).unwrap_err(),
        BarrierError::Stalled(_)
    ));
    // Invalid input and non-finite data are errors, not panics.
    assert!(barrier::minimize(&b, 1, 3, None, 1e-9).is_err());
    assert!(barrier::minimize(&b, 1, 0, None, 0.0).is_err());
    assert!(barrier::minimize(&[], 1, 0, None, 1e-9).is_err());
    assert!(barrier::minimize(&b, 1, 0, Some(&[f64::NAN]), 1e-9).is_err());
    assert!(barrier::minimize(&b, 1, 0, Some(&[1.0, 2.0]), 1e-9).is_err());
    let bn = [scalar(f64::NAN, vec![(0, 1.0)])];
    assert!(barrier::minimize(&bn, 1, 0, None, 1e-9).is_err());
    let bad = [AffineLmi {
        constant: DMatrix::zeros(1, 1),
        terms: vec![(5, vec![(0, 0, 1.0)])],
    }];
    assert!(barrier::minimize(&bad, 1, 0, None, 1e-9).is_err());
    let upper = [AffineLmi {
        constant: DMatrix::identity(2, 2),
        terms: vec![(0, vec![(0, 1, 1.0)])],
    }];
    assert!(barrier::minimize(&upper, 1, 0, None, 1e-9).is_err());
    // A variable that appears nowhere (a free direction, H singular): the
    // regularized Newton system leaves it at its start.
    let bs = [scalar(1.0, vec![(0, 1.0)])];
    let out = barrier::minimize(&bs, 2, 0, Some(&[0.0, 0.0]), 1e-9).unwrap();
    assert!(
        (out.objective + 1.0).abs() <= 1e-8 && out.x[1] == 0.0,
        "{:?}",
        out.x
    );
}

/// The paper's centered gains (`analytic_center` at `t_c = 0.17528870852716996`)
/// as computed by the dense `W B_k W` Hessian assembly before the sparse one:
/// `(F_x F_ζ)` per vertex, column-major (2 × 6).
const REFERENCE_T_C: f64 = 0.17528870852716996;
const REFERENCE_GAINS: [[f64; 12]; 2] = [
    [
        -10290.491591129798,
        -278.76430413407064,
        167.25858248044213,
        -17150.819318549657,
        -200.34752432662407,
        -0.00021103401722848716,
        0.00012662041033722343,
        -333.9125405443735,
        35.23569613896985,
        7.313285869743028e-05,
        -4.387971521813139e-05,
        58.72616023161673,
    ],
    [
        -10290.491591129809,
        278.76430413407024,
        -167.25858248044221,
        -17150.819318549657,
        -200.34752432662415,
        0.00021103401722769678,
        -0.00012662041033516258,
        -333.9125405443733,
        35.235696138969864,
        -7.313285869276741e-05,
        4.38797152186865e-05,
        58.72616023161668,
    ],
];

/// The paper LMIs with `t` fixed and removed, and the map to the reduced vector.
fn fixed_blocks(p: &LmiProblem, blocks: &[AffineLmi], t_c: f64) -> (Vec<AffineLmi>, Vec<usize>) {
    let (n, ti) = (p.n_vars(), p.t_index());
    let free: Vec<usize> = (0..n).filter(|&k| k != ti).collect();
    let mut map = vec![usize::MAX; n];
    for (j, &k) in free.iter().enumerate() {
        map[k] = j;
    }
    let mut fixed = blocks.to_vec();
    for b in &mut fixed {
        b.fix_variable(ti, t_c);
        for (k, _) in &mut b.terms {
            *k = map[*k];
        }
    }
    (fixed, free)
}

fn centered_gains(p: &LmiProblem, free: &[usize], v: &[f64], t_c: f64) -> Vec<DMatrix<f64>> {
    let mut x = vec![0.0; p.n_vars()];
    for (j, &k) in free.iter().enumerate() {
        x[k] = v[j];
    }
    x[p.t_index()] = t_c;
    let c = p.unpack(&x);
    (0..p.s)
        .map(|l| &c.k1[l] * c.g1[l].clone().try_inverse().unwrap())
        .collect()
}

/// The sparse Hessian assembly and exact line search of `analytic_center` land
/// on the reference center to 1e-9 (relative to max |F|), from the barrier's point.
#[test]
fn analytic_center_matches_reference_gains() {
    let p = paper_problem();
    let blocks = blocks_of(&p);
    let (n, ti) = (p.n_vars(), p.t_index());
    let out = barrier::minimize(&blocks, n, ti, None, TOL).unwrap();
    let (fixed, free) = fixed_blocks(&p, &blocks, REFERENCE_T_C);
    // t raised to t_c keeps the barrier's point strictly feasible.
    let start: Vec<f64> = free.iter().map(|&k| out.x[k]).collect();
    let c = analytic_center(&fixed, &start, 1e-9, 200).expect("center");
    assert!(c.decrement < 1e-6);
    let gains = centered_gains(&p, &free, &c.v, REFERENCE_T_C);
    for (l, g) in gains.iter().enumerate() {
        let reference = DMatrix::from_column_slice(2, 6, &REFERENCE_GAINS[l]);
        let d = (g - &reference).abs().max() / reference.abs().max();
        eprintln!(
            "vertex {}: centered gains vs reference: rel. diff {d:.1e} ({} Newton iterations)",
            l + 1,
            c.iterations
        );
        assert!(d <= 1e-9);
    }
}

/// What wiring the fast path into `synthesize` changes: `γ = 1.3·γ_min` from the
/// barrier's (certified) `γ_min` instead of Clarabel's, and the centered gains.
#[test]
fn centered_gains_from_barrier_gamma_min() {
    let p = paper_problem();
    let blocks = blocks_of(&p);
    let (n, ti) = (p.n_vars(), p.t_index());
    let cl = clarabel_min(&p, &blocks);
    let out = barrier::minimize(&blocks, n, ti, None, TOL).unwrap();
    let mut results = Vec::new();
    for (name, t_min, x) in [
        ("Clarabel", cl.x[ti], &cl.x),
        ("barrier", out.objective, &out.x),
    ] {
        let t_c = (1.3 * t_min.sqrt()).powi(2);
        let (fixed, free) = fixed_blocks(&p, &blocks, t_c);
        let start: Vec<f64> = free.iter().map(|&k| x[k]).collect();
        let c = analytic_center(&fixed, &start, 1e-9, 200)
            .unwrap_or_else(|e| panic!("{name}: center failed: {e:?}"));
        results.push((name, t_c.sqrt(), centered_gains(&p, &free, &c.v, t_c)));
    }
    let (_, g_cl, f_cl) = &results[0];
    let (_, g_b, f_b) = &results[1];
    let d: f64 = f_cl
        .iter()
        .zip(f_b)
        .map(|(a, b)| (a - b).abs().max() / a.abs().max())
        .fold(0.0, f64::max);
    eprintln!(
        "centered γ: {g_cl:.6} (Clarabel's γ_min) vs {g_b:.6} (barrier's); centered gains differ by \
         {d:.2e} relative; max |F_x| {:.4e} vs {:.4e}",
        f_cl[0].columns(0, 4).abs().max(),
        f_b[0].columns(0, 4).abs().max()
    );
    assert!(g_b < g_cl);
}

#[test]
fn timing_report() {
    let p = paper_problem();
    let blocks = blocks_of(&p);
    let (n, ti) = (p.n_vars(), p.t_index());
    let runs = 15;
    let (mut tb, mut tc, mut tn) = (vec![], vec![], vec![]);
    let mut last = None;
    let mut cl = None;
    for _ in 0..runs {
        let s = Instant::now();
        let o = barrier::minimize(&blocks, n, ti, None, TOL).unwrap();
        tb.push(s.elapsed().as_secs_f64());
        last = Some(o);
    }
    for _ in 0..runs {
        let s = Instant::now();
        let c = clarabel_min(&p, &blocks);
        tc.push(s.elapsed().as_secs_f64());
        cl = Some(c);
    }
    let (out, cl) = (last.unwrap(), cl.unwrap());
    // The centering step of `synthesize` (t_c from Clarabel's γ_min, started at
    // Clarabel's point).
    let t_c = (1.3 * cl.x[ti].sqrt()).powi(2);
    let (fixed, free) = fixed_blocks(&p, &blocks, t_c);
    let start: Vec<f64> = free.iter().map(|&k| cl.x[k]).collect();
    let mut its = 0;
    for _ in 0..runs {
        let s = Instant::now();
        let c = analytic_center(&fixed, &start, 1e-9, 200).unwrap();
        tn.push(s.elapsed().as_secs_f64());
        its = c.iterations;
    }
    eprintln!(
        "timing (median of {runs}): barrier::minimize {:.2} ms ({} Newton iterations, {} in phase \
         I); conic::solve {:.2} ms ({} iterations); analytic_center {:.2} ms ({its} Newton \
         iterations)",
        median(tb) * 1e3,
        out.iterations,
        out.phase1_iterations,
        median(tc) * 1e3,
        cl.iterations,
        median(tn) * 1e3,
    );
}

/// The primal–dual method (`solver::pd`, `Design::primal_dual`) on the paper's
/// LMI and the random problems above: every answer it gives passes the same
/// independent check of its dual certificate as the barrier's (`check_answer`),
/// and the two certified brackets `[t − gap, t]` overlap. A problem it cannot
/// finish is an error (the synthesis then runs the barrier method), never an
/// answer; the paper's it must finish, in fewer factorizations than the
/// barrier's Newton steps. (On 7 of the 12 random problems the barrier solves,
/// the dual point of the barrier's last step from the primal–dual point has a
/// residual term above `pd::DUAL_SHARE` of the gap, and the method declines.)
#[test]
fn primal_dual_answers_pass_the_barriers_certificate_check() {
    use etfc::synthesis::solver::pd;
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut problems = vec![paper_problem()];
    problems.extend((0..16).map(|_| random_problem(&mut rng, 2, 2, 2)));
    let mut finished = 0;
    for (case, p) in problems.iter().enumerate() {
        let blocks = blocks_of(p);
        let (n, ti) = (p.n_vars(), p.t_index());
        let Ok(b) = barrier::minimize(&blocks, n, ti, None, TOL) else {
            continue;
        };
        let out = match pd::minimize_limited(&blocks, n, ti, TOL, barrier::Limits::default()) {
            Ok(out) => out,
            Err(e) => {
                assert!(case > 0, "the paper's LMI: {e}");
                eprintln!("case {case}: primal–dual stopped ({e}); the barrier takes over");
                continue;
            }
        };
        check_answer(&blocks, n, ti, &out);
        let scale = b.objective.abs().max(1.0);
        assert!(
            (out.objective - b.objective).abs() <= out.gap + b.gap + 1e-12 * scale,
            "case {case}: t {:e} (gap {:e}) vs barrier {:e} (gap {:e})",
            out.objective,
            out.gap,
            b.objective,
            b.gap
        );
        for x in &out.path {
            assert!(
                strictly_feasible(&blocks, x).is_ok(),
                "case {case}: path point"
            );
        }
        eprintln!(
            "case {case}: t primal–dual {:.12e} ({} iterations), barrier {:.12e} ({} Newton \
             steps), rel. diff {:.1e}",
            out.objective,
            out.iterations,
            b.objective,
            b.iterations,
            rel(out.objective, b.objective)
        );
        if case == 0 {
            assert!(
                out.iterations < b.iterations,
                "{} vs {}",
                out.iterations,
                b.iterations
            );
        }
        finished += 1;
    }
    eprintln!(
        "primal–dual finished {finished} of {} problems",
        problems.len()
    );
}

/// The paper's centered synthesis with `Design::primal_dual` against the
/// default: γ within 1e−9 relative and the gains within 1e−9 of each matrix's
/// largest entry (both γ_min end at the barrier path's last τ, within its
/// certified gap), the certified gap below the tolerance, fewer γ_min
/// iterations; the answer passed the independent check (`synthesize` returns
/// nothing else) and passes `recheck_synthesis`.
#[test]
fn primal_dual_synthesis_matches_the_default() {
    use etfc::synthesis::{recheck_synthesis, synthesize, Design};
    let (model, graph) = (paper_model(), paper_graph());
    let plain = synthesize(&model, &graph, &paper_design()).expect("default synthesis");
    let design = Design {
        primal_dual: true,
        ..paper_design()
    };
    let pd = synthesize(&model, &graph, &design).expect("primal–dual synthesis");
    assert!(
        rel(pd.gamma, plain.gamma) <= 1e-9,
        "{} vs {}",
        pd.gamma,
        plain.gamma
    );
    assert_gains_close(&pd.gains, &plain.gains, 1e-9, "primal–dual vs barrier");
    let t = pd.gamma_min.expect("γ_min").powi(2);
    assert!(
        pd.solver.barrier_gap <= TOL * t.max(1.0),
        "{}",
        pd.solver.barrier_gap
    );
    assert!(pd.solver.barrier_iterations < plain.solver.barrier_iterations);
    assert!(
        recheck_synthesis(&model, &graph, &design, &pd)
            .unwrap()
            .passed
    );
    eprintln!(
        "paper: γ {:.12} vs {:.12}; γ_min iterations {} vs {}, center {} vs {}",
        pd.gamma,
        plain.gamma,
        pd.solver.barrier_iterations,
        plain.solver.barrier_iterations,
        pd.solver.newton_iterations,
        plain.solver.newton_iterations
    );
}
