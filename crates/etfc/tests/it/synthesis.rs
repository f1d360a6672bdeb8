//! Integration tests of the synthesis (paper §IV, docs/method.md §4): the LMI assembly
//! against hand-computed matrices, the PSD-cone vectorization on problems with
//! known answers, the paper scenario for every objective, the uniqueness of the
//! centered answer, an independent H∞ check of the certified bound, and errors.

use crate::common::*;
use etfc::gains::{Gains, VertexGains};
use etfc::graph::Graph;
use etfc::model::{LpvModel, VertexMatrices};
use etfc::synthesis::solver::center::{analytic_center, strictly_feasible};
use etfc::synthesis::solver::conic::{self, ConicObjective, ConicProblem};
use etfc::synthesis::{
    recheck, synthesize, AffineLmi, Certificate, Design, LmiProblem, Objective, Synthesis, CERT_TOL,
};
use etfc::Error;
use nalgebra::{Complex, DMatrix};

// ---------------------------------------------------------------------------
// 1. LMI assembly against hand-computed matrices
// ---------------------------------------------------------------------------

/// Scalar data of one vertex of the tiny model (nx = nu = ny = nw = 1).
#[derive(Clone, Copy)]
struct Scalars {
    a: f64,
    bu: f64,
    bw: f64,
    cy: f64,
}

const TINY: [Scalars; 2] = [
    Scalars {
        a: 0.9,
        bu: 0.5,
        bw: 0.3,
        cy: 1.2,
    },
    Scalars {
        a: 1.1,
        bu: 0.7,
        bw: -0.2,
        cy: 0.8,
    },
];

fn tiny_model() -> LpvModel {
    let m = |v: f64| DMatrix::from_element(1, 1, v);
    let vertices = TINY
        .iter()
        .map(|s| VertexMatrices {
            a: m(s.a),
            bu: m(s.bu),
            bw: m(s.bw),
            cy: m(s.cy),
        })
        .collect();
    LpvModel::from_vertices(0.1, vec![-2.0], vec![3.0], vertices, m(1.0), None).unwrap()
}

/// A hand-picked certificate: S symmetric but not diagonal, G1 not symmetric.
fn tiny_certificate() -> Certificate {
    let s = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, -0.1, 0.3, 1.5, 0.2, -0.1, 0.2, 1.1]);
    Certificate {
        s,
        g1: vec![
            DMatrix::from_row_slice(2, 2, &[1.3, 0.4, -0.25, 0.9]),
            DMatrix::from_row_slice(2, 2, &[0.7, -0.6, 0.35, 1.6]),
        ],
        g2: vec![
            DMatrix::from_element(1, 1, 0.8),
            DMatrix::from_element(1, 1, -1.7),
        ],
        k1: vec![
            DMatrix::from_row_slice(1, 2, &[-2.5, 0.45]),
            DMatrix::from_row_slice(1, 2, &[1.25, -3.0]),
        ],
        t: 0.7,
    }
}

/// (M4i1) with the data (M4i3) for nx = nu = ny = nw = 1, written out entry by
/// entry. Block order [ψ (3) | e (1) | f (nf) | ψ⁺ (3) | η̂ (1) | z (1)].
#[allow(clippy::too_many_arguments)]
fn hand_lmi(
    v: Scalars,
    lam: f64,
    c: &Certificate,
    l: usize,
    sigma: f64,
    alpha: f64,
    beta: f64,
    r2: f64,
    nf: usize,
) -> DMatrix<f64> {
    let s = &c.s;
    let (g11, g12, g21, g22) = (
        c.g1[l][(0, 0)],
        c.g1[l][(0, 1)],
        c.g1[l][(1, 0)],
        c.g1[l][(1, 1)],
    );
    let h = c.g2[l][(0, 0)];
    let (k1, k2) = (c.k1[l][(0, 0)], c.k1[l][(0, 1)]);
    let Scalars {
        a,
        bu: b,
        bw: w,
        cy,
    } = v;
    let m = 9 + nf;
    let (e, f0) = (3, 4);
    let p = 4 + nf; // ψ⁺ rows p, p+1, p+2
    let eta = p + 3;
    let z = eta + 1;
    let mut f = DMatrix::<f64>::zeros(m, m);
    let mut set = |i: usize, j: usize, x: f64| {
        f[(i, j)] = x;
        f[(j, i)] = x;
    };
    // (1,1): G + Gᵀ − S/r², G = diag([[g11, g12], [g21, g22]], h).
    set(0, 0, 2.0 * g11 - s[(0, 0)] / r2);
    set(1, 0, g12 + g21 - s[(1, 0)] / r2);
    set(1, 1, 2.0 * g22 - s[(1, 1)] / r2);
    set(2, 0, -s[(2, 0)] / r2);
    set(2, 1, -s[(2, 1)] / r2);
    set(2, 2, 2.0 * h - s[(2, 2)] / r2);
    // e and f diagonals.
    set(e, e, 1.0);
    for j in 0..nf {
        set(f0 + j, f0 + j, c.t);
    }
    // ψ⁺ rows: A_OL G + B_F K | B_e | B_f | S.
    // A_OL = [[a, 0, 0], [−λ cy, 1, 0], [−β cy, 0, −α]], B_F = [b; 0; 0], K = [k1 k2 0].
    set(p, 0, a * g11 + b * k1);
    set(p, 1, a * g12 + b * k2);
    set(p, 2, 0.0);
    set(p + 1, 0, -lam * cy * g11 + g21);
    set(p + 1, 1, -lam * cy * g12 + g22);
    set(p + 1, 2, 0.0);
    set(p + 2, 0, -beta * cy * g11);
    set(p + 2, 1, -beta * cy * g12);
    set(p + 2, 2, -alpha * h);
    // B_e = [0; −λ; 0]; B_f = [[0, bw], [λ, 0], [β, 0]] (second column only with w).
    set(p + 1, e, -lam);
    set(p + 1, f0, lam);
    set(p + 2, f0, beta);
    if nf == 2 {
        set(p, f0 + 1, w);
    }
    for i in 0..3 {
        for j in 0..=i {
            set(p + i, p + j, s[(i, j)]);
        }
    }
    // η̂ row: C_η̂ G = [−λ cy g11, −λ cy g12, 0], D_η̂e = −λ, D_η̂f = [λ, 0], σ⁻¹.
    set(eta, 0, -lam * cy * g11);
    set(eta, 1, -lam * cy * g12);
    set(eta, e, -lam);
    set(eta, f0, lam);
    set(eta, eta, 1.0 / sigma);
    // z row: C_z G = [0, 0, λ h], D_ze = D_zf = 0, I.
    set(z, 2, lam * h);
    set(z, z, 1.0);
    f
}

/// Entry-by-entry comparison with a relative tolerance.
fn assert_mat_close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64, what: &str) {
    assert_eq!(a.shape(), b.shape(), "{what}: shape");
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            let (x, y) = (a[(i, j)], b[(i, j)]);
            assert!(
                (x - y).abs() <= tol * (1.0 + y.abs()),
                "{what}: entry ({i}, {j}) is {x}, expected {y}"
            );
        }
    }
}

#[test]
fn lmi_assembly_matches_hand_computation() {
    let model = tiny_model();
    let (sigma, alpha, beta) = (0.04, 0.2, 0.3);
    let lambdas = [1.5, 2.5, 1.5]; // the duplicate must be dropped
    let cert = tiny_certificate();
    for include_w in [false, true] {
        for decay in [None, Some(0.9)] {
            let p = LmiProblem::new(&model, &lambdas, sigma, alpha, beta, include_w, decay);
            let nf = if include_w { 2 } else { 1 };
            assert_eq!((p.nx, p.nu, p.ny, p.npsi, p.nf, p.s), (1, 1, 1, 3, nf, 2));
            assert_eq!(p.lmi_dim(), 9 + nf);
            // B_u differs between the vertices: one LMI per vertex pair (model
            // vertex i, gains of vertex j).
            assert_eq!(p.lmis.len(), 8, "2 × 2 vertex pairs × 2 distinct λ");
            let mut seen = Vec::new();
            let r2 = decay.map_or(1.0, |r: f64| r * r);
            let zero = p.unpack(&vec![0.0; p.n_vars()]);
            for i in 0..p.lmis.len() {
                let (l, j, lam) = (p.lmis[i].vertex, p.lmis[i].gain_vertex, p.lmis[i].lambda);
                seen.push((l, j, lam));
                let want = hand_lmi(TINY[l], lam, &cert, j, sigma, alpha, beta, r2, nf);
                let got = p.lmi_matrix(i, &cert, true);
                let what =
                    format!("LMI {i} (vertex {l}, gains {j}, λ {lam}, w {include_w}, r {decay:?})");
                assert_mat_close(&got, &want, 1e-14, &what);
                // The linear part plus the constant part is the whole matrix.
                let lin = p.lmi_matrix(i, &cert, false);
                let cst = p.lmi_matrix(i, &zero, true);
                assert_mat_close(&(lin + cst), &want, 1e-14, &format!("{what}, split"));
                // The affine form used by the solvers is the same function.
                let aff = p.affine_lmi(i);
                assert_eq!(aff.dim(), p.lmi_dim());
                assert_mat_close(
                    &aff.eval(&p.pack(&cert)),
                    &got,
                    1e-13,
                    &format!("{what}, affine"),
                );
            }
            seen.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let mut want = Vec::new();
            for i in 0..2 {
                for j in 0..2 {
                    want.extend([(i, j, 1.5), (i, j, 2.5)]);
                }
            }
            assert_eq!(seen, want);
            assert_mat_close(&p.affine_s().eval(&p.pack(&cert)), &cert.s, 0.0, "affine S");
        }
    }
}

#[test]
fn pack_unpack_round_trip() {
    let model = tiny_model();
    let p = LmiProblem::new(&model, &[1.5, 2.5], 0.04, 0.2, 0.3, false, None);
    // S: 6 entries; per vertex G1 (4) + G2 (1) + K1 (2); then t.
    assert_eq!(p.n_vars(), 6 + 2 * 7 + 1);
    assert_eq!(p.t_index(), p.n_vars() - 1);
    assert_eq!((p.vertex_offset(0), p.vertex_offset(1)), (6, 13));
    let cert = tiny_certificate();
    let v = p.pack(&cert);
    assert_eq!(v.len(), p.n_vars());
    assert_eq!(v[p.t_index()], cert.t);
    // S upper triangle column by column: (0,0), (0,1), (1,1), (0,2), (1,2), (2,2).
    assert_eq!(&v[..6], &[2.0, 0.3, 1.5, -0.1, 0.2, 1.1]);
    // G1 column-major, then G2, then K1 column-major.
    assert_eq!(&v[6..13], &[1.3, -0.25, 0.4, 0.9, 0.8, -2.5, 0.45]);
    assert_eq!(p.unpack(&v), cert);
    let w: Vec<f64> = (0..p.n_vars()).map(|k| k as f64 * 0.37 - 2.0).collect();
    assert_eq!(p.pack(&p.unpack(&w)), w);
    // Fixing a variable moves its term into the constant and keeps the value.
    let mut aff = p.affine_lmi(0);
    let full = aff.eval(&v);
    aff.fix_variable(p.t_index(), cert.t);
    assert!(aff.terms.iter().all(|(k, _)| *k != p.t_index()));
    let mut v0 = v.clone();
    v0[p.t_index()] = 12345.0; // must be ignored now
    assert_mat_close(&aff.eval(&v0), &full, 1e-15, "fixed t");
}

// ---------------------------------------------------------------------------
// 2. PSD-cone vectorization on problems with known answers
// ---------------------------------------------------------------------------

/// `B` stored as the lower-triangle non-zeros of a symmetric matrix.
fn lower(b: &DMatrix<f64>) -> Vec<(usize, usize, f64)> {
    let mut e = Vec::new();
    for c in 0..b.ncols() {
        for r in c..b.nrows() {
            if b[(r, c)] != 0.0 {
                e.push((r, c, b[(r, c)]));
            }
        }
    }
    e
}

#[test]
fn svec_is_an_isometry() {
    // ⟨svec A, svec B⟩ = tr(AB) is what the √2 scaling is for.
    let a = DMatrix::from_row_slice(3, 3, &[1.0, -2.0, 0.5, -2.0, 3.0, 4.0, 0.5, 4.0, -1.0]);
    let b = DMatrix::from_row_slice(3, 3, &[0.3, 1.1, -0.7, 1.1, 2.0, 0.2, -0.7, 0.2, 5.0]);
    let (sa, sb) = (conic::svec(&a), conic::svec(&b));
    let dot: f64 = sa.iter().zip(&sb).map(|(x, y)| x * y).sum();
    assert!((dot - (&a * &b).trace()).abs() < 1e-13, "{dot}");
    assert!((conic::smat(&sa, 3) - &a).abs().max() < 1e-15);
    assert_eq!(conic::svec_index(1, 2), 4);
}

#[test]
fn off_diagonal_scaling_min_t() {
    // min t s.t. [[t, x], [x, 1]] ⪰ 0 with x = 3: t = x² = 9. With a wrong
    // off-diagonal scaling the solver would see x/√2 or x√2 (t = 4.5 or 18).
    let blk = AffineLmi {
        constant: DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]),
        terms: vec![(0, vec![(0, 0, 1.0)]), (1, vec![(1, 0, 1.0)])],
    };
    let out = conic::solve(&ConicProblem {
        n_vars: 2,
        blocks: &[blk],
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![(1, 3.0)],
        objective: ConicObjective::Minimize(0),
    })
    .unwrap();
    assert!(out.solved, "{}", out.status);
    assert!((out.x[1] - 3.0).abs() < 1e-7, "{:?}", out.x);
    assert!((out.x[0] - 9.0).abs() < 1e-6, "{:?}", out.x);
}

#[test]
fn off_diagonal_scaling_max_margin_and_lower_bound() {
    // max m s.t. [[1.5, x], [x, 1.5]] ⪰ m I, x = 1: eigenvalues 0.5 and 2.5, m = 0.5.
    let blk = AffineLmi {
        constant: DMatrix::from_row_slice(2, 2, &[1.5, 0.0, 0.0, 1.5]),
        terms: vec![(0, vec![(1, 0, 1.0)])],
    };
    let out = conic::solve(&ConicProblem {
        n_vars: 1,
        blocks: std::slice::from_ref(&blk),
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![(0, 1.0)],
        objective: ConicObjective::MaxMargin,
    })
    .unwrap();
    assert!(out.solved, "{}", out.status);
    assert!(
        (out.margin_value - 0.5).abs() < 1e-6,
        "{}",
        out.margin_value
    );
    // Free x: the margin is capped at 1 (x = 0 gives 1.5 > 1).
    let out = conic::solve(&ConicProblem {
        n_vars: 1,
        blocks: std::slice::from_ref(&blk),
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::MaxMargin,
    })
    .unwrap();
    assert!(
        (out.margin_value - 1.0).abs() < 1e-6,
        "{}",
        out.margin_value
    );
    // min x s.t. block ⪰ 0.2 I and x ≥ −0.5: the block allows x ≥ −1.3, the bound wins.
    let out = conic::solve(&ConicProblem {
        n_vars: 1,
        blocks: std::slice::from_ref(&blk),
        margin: 0.2,
        lower_bounds: vec![(0, -0.5)],
        equalities: vec![],
        objective: ConicObjective::Minimize(0),
    })
    .unwrap();
    assert!((out.x[0] + 0.5).abs() < 1e-6, "{:?}", out.x);
    // Without the bound the margin decides: 1.5 − |x| ≥ 0.2.
    let out = conic::solve(&ConicProblem {
        n_vars: 1,
        blocks: std::slice::from_ref(&blk),
        margin: 0.2,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::Minimize(0),
    })
    .unwrap();
    assert!((out.x[0] + 1.3).abs() < 1e-6, "{:?}", out.x);
}

/// Solves `P − AᵀPA = Q` by the Kronecker formulation (I − Aᵀ⊗Aᵀ) vec P = vec Q.
fn lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let at = a.transpose();
    let m = DMatrix::<f64>::identity(n * n, n * n) - at.kronecker(&at);
    let vq = DMatrix::from_column_slice(n * n, 1, q.as_slice());
    let vp = m.lu().solve(&vq).unwrap();
    DMatrix::from_column_slice(n, n, vp.as_slice())
}

#[test]
fn lyapunov_3x3_whole_matrix() {
    // P − AᵀPA ⪰ Q, P ⪰ 0, minimize τ ≥ tr P. Every feasible P satisfies
    // P = P* + Σ (Aᵀ)^k X A^k ⪰ P* (P* the equation's solution, X ⪰ 0), so
    // tr P is minimal only at P = P*: the whole matrix is determined.
    let a = DMatrix::from_row_slice(3, 3, &[0.5, 0.4, -0.2, -0.3, 0.6, 0.25, 0.1, -0.2, 0.7]);
    let q = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.0, 0.5, 1.0, -0.3, 0.0, -0.3, 1.5]);
    let p_star = lyapunov(&a, &q);
    assert!((&p_star - a.transpose() * &p_star * &a - &q).abs().max() < 1e-12);
    assert!(
        p_star[(0, 1)].abs() > 0.1 && p_star[(1, 2)].abs() > 0.1,
        "{p_star}"
    );
    // Variables 0..6: P(i, j), i ≤ j, in this (arbitrary) order; 6: τ.
    let idx = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
    let (mut lyap_terms, mut pos_terms, mut tr_terms) = (Vec::new(), Vec::new(), Vec::new());
    for (k, &(i, j)) in idx.iter().enumerate() {
        let mut e = DMatrix::<f64>::zeros(3, 3);
        e[(i, j)] = 1.0;
        e[(j, i)] = 1.0;
        lyap_terms.push((k, lower(&(&e - a.transpose() * &e * &a))));
        pos_terms.push((k, lower(&e)));
        if i == j {
            tr_terms.push((k, vec![(0, 0, -1.0)]));
        }
    }
    tr_terms.push((6, vec![(0, 0, 1.0)]));
    let blocks = [
        AffineLmi {
            constant: -q.clone(),
            terms: lyap_terms,
        },
        AffineLmi {
            constant: DMatrix::zeros(3, 3),
            terms: pos_terms,
        },
        AffineLmi {
            constant: DMatrix::zeros(1, 1),
            terms: tr_terms,
        },
    ];
    let out = conic::solve(&ConicProblem {
        n_vars: 7,
        blocks: &blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::Minimize(6),
    })
    .unwrap();
    assert!(out.solved, "{}", out.status);
    for (k, &(i, j)) in idx.iter().enumerate() {
        assert!(
            (out.x[k] - p_star[(i, j)]).abs() < 1e-6,
            "P({i}, {j}) = {} but the Lyapunov equation gives {}",
            out.x[k],
            p_star[(i, j)]
        );
    }
    assert!((out.x[6] - p_star.trace()).abs() < 1e-6);
}

// ---------------------------------------------------------------------------
// 3.–4. The paper scenario for every objective
// ---------------------------------------------------------------------------

fn synth_paper(objective: Objective) -> Synthesis {
    let d = Design {
        objective,
        ..paper_design()
    };
    synthesize(&paper_model(), &paper_graph(), &d).unwrap_or_else(|e| panic!("{objective:?}: {e}"))
}

/// Checks a synthesis result independently of `check::check`.
fn assert_certified(s: &Synthesis, what: &str) {
    let c = &s.check;
    assert!(c.passed, "{what}: {:?}", c.failures);
    assert!(c.failures.is_empty());
    assert!(
        c.min_lmi_scaled_eigenvalue > CERT_TOL,
        "{what}: {}",
        c.min_lmi_scaled_eigenvalue
    );
    assert!(
        c.min_lmi_eigenvalue > 0.0 && c.s_min_eigenvalue > 0.0,
        "{what}"
    );
    assert!(c.spectral_radius < 1.0, "{what}: ρ = {}", c.spectral_radius);
    assert_eq!((s.lambda2, s.lambda_n), (3.0, 3.0));
    assert_eq!(c.lmis.len(), 2, "{what}: 2 vertices × one distinct λ");
    assert_eq!(c.loops.len(), 2);
    assert!(s.gamma.is_finite() && s.gamma > 0.0);
    assert!((s.gamma * s.gamma - s.certificate.t).abs() <= 1e-12 * s.certificate.t);
    assert_eq!(s.gains.gamma, s.gamma);
    assert_eq!(s.gains.sigma, 1e-3);
    // Every LMI from the returned certificate admits a Cholesky factorization.
    let p = &s.problem;
    for i in 0..p.lmis.len() {
        let f = p.lmi_matrix(i, &s.certificate, true);
        assert!(
            f.cholesky().is_some(),
            "{what}: LMI {i} not positive definite"
        );
    }
    assert!(s.certificate.s.clone().cholesky().is_some());
    // Gains are K1·G1⁻¹ at each vertex, in the model's vertex order.
    for (l, v) in s.gains.vertices.iter().enumerate() {
        assert_eq!(v.theta, paper_model().vertex_theta(l));
        let f = &s.certificate.k1[l] * s.certificate.g1[l].clone().try_inverse().unwrap();
        let mut got = DMatrix::zeros(2, 6);
        got.view_mut((0, 0), (2, 4)).copy_from(&v.fx);
        got.view_mut((0, 4), (2, 2)).copy_from(&v.fzeta);
        assert!(
            max_abs(&(&got - &f)) <= 1e-9 * max_abs(&f),
            "{what}: vertex {l}"
        );
    }
}

#[test]
fn paper_scenario_every_objective_is_certified() {
    for obj in [
        Objective::Centered,
        Objective::MinGamma,
        Objective::Feasibility,
    ] {
        let s = synth_paper(obj);
        assert_eq!(s.objective, obj);
        assert_certified(&s, obj.name());
        match obj {
            Objective::Centered => {
                // The decay-rate LMI certifies a spectral radius ≤ r.
                assert_eq!(s.decay_rate, Some(0.997));
                assert!(
                    s.check.spectral_radius <= 0.997,
                    "{}",
                    s.check.spectral_radius
                );
                assert!(s.gamma_min.is_some());
                assert!(s.solver.newton_decrement < 1e-6);
            }
            Objective::MinGamma => assert_eq!(s.decay_rate, None),
            Objective::Feasibility => {
                assert_eq!(s.decay_rate, None);
                assert!(s.solver.margin >= 1e-10);
            }
            other => panic!("no expectation written for the objective {other:?}"),
        }
    }
}

#[test]
fn min_gamma_below_centered_and_backoff_exact() {
    let cen = paper_synthesis();
    let gmin = cen.gamma_min.expect("centered reports γ_min(r)");
    let delta = paper_design().backoff;
    assert!(
        (cen.gamma - (1.0 + delta) * gmin).abs() <= 1e-9 * cen.gamma,
        "γ = {} vs (1+δ)γ_min = {}",
        cen.gamma,
        (1.0 + delta) * gmin
    );
    let mg = synth_paper(Objective::MinGamma);
    assert!(mg.gamma <= cen.gamma, "{} > {}", mg.gamma, cen.gamma);
    assert!(mg.gamma_min.is_none());
    // Without the decay rate the feasible set is larger: γ_mg ≤ γ_min(r) in exact
    // arithmetic; Clarabel's min-γ (no decay rate: unbounded set, so no barrier)
    // stops ~0.4 % above the optimum, while γ_min(r) is certified to 1e−9.
    assert!(mg.gamma <= gmin * 1.01, "{} vs {gmin}", mg.gamma);
    // With the same decay rate, min-γ solves the same problem as step 2 (up to its margin).
    let d = Design {
        objective: Objective::MinGamma,
        decay_rate: Some(0.997),
        ..paper_design()
    };
    let mgr = synthesize(&paper_model(), &paper_graph(), &d).unwrap();
    assert_eq!(mgr.decay_rate, Some(0.997));
    assert!(
        (mgr.gamma - gmin).abs() <= 1e-4 * gmin,
        "{} vs {gmin}",
        mgr.gamma
    );
    assert!(mgr.check.spectral_radius <= 0.997);
}

// ---------------------------------------------------------------------------
// 5. The analytic center does not depend on its starting point
// ---------------------------------------------------------------------------

fn gains_of(p: &LmiProblem, model: &LpvModel, c: &Certificate) -> Gains {
    Gains {
        vertices: (0..p.s)
            .map(|l| {
                let f = &c.k1[l] * c.g1[l].clone().try_inverse().unwrap();
                VertexGains {
                    theta: model.vertex_theta(l),
                    fx: f.columns(0, p.nx).into_owned(),
                    fzeta: f.columns(p.nx, p.ny).into_owned(),
                }
            })
            .collect(),
        gamma: c.t.sqrt(),
        sigma: p.sigma,
    }
}

#[test]
fn centered_answer_is_independent_of_the_start() {
    // Run the library's pipeline first: it sets OpenBLAS (inside Clarabel) to one
    // thread, which the hand-built pipeline below must share to see the same γ_min.
    let s = paper_synthesis();
    let model = paper_model();
    let design = paper_design();
    let p = LmiProblem::new(
        &model,
        &[3.0, 3.0],
        design.sigma,
        design.alpha_z,
        design.beta_z,
        false,
        Some(0.997),
    );
    let n = p.n_vars();
    let ti = p.t_index();
    let mut blocks: Vec<AffineLmi> = (0..p.lmis.len()).map(|i| p.affine_lmi(i)).collect();
    blocks.push(p.affine_s());
    // γ_min(r) as the library computes it: the barrier method (certified gap).
    let out = etfc::synthesis::solver::barrier::minimize(&blocks, n, ti, None, 1e-9).unwrap();
    let gmin = out.x[ti].max(0.0).sqrt();
    // Clarabel's min-t point: another solver's answer, used as a fourth start.
    let clar = conic::solve(&ConicProblem {
        n_vars: n,
        blocks: &blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::Minimize(ti),
    })
    .unwrap();
    assert!(clar.solved, "{}", clar.status);
    // Clarabel's t is an upper bound of the certified minimum.
    assert!(
        clar.x[ti] >= out.x[ti] - out.gap,
        "{} vs {}",
        clar.x[ti],
        out.x[ti]
    );
    let t_c = ((1.0 + design.backoff) * gmin).powi(2);

    // Fix t and renumber the remaining variables 0..n−1.
    let free: Vec<usize> = (0..n).filter(|&k| k != ti).collect();
    let mut map = vec![usize::MAX; n];
    for (j, &k) in free.iter().enumerate() {
        map[k] = j;
    }
    let mut fixed = blocks.clone();
    for b in &mut fixed {
        b.fix_variable(ti, t_c);
        for (k, _) in &mut b.terms {
            *k = map[*k];
        }
    }
    let reduce = |x: &[f64]| -> Vec<f64> { free.iter().map(|&k| x[k]).collect() };

    // (a) the min-t point with t raised to t_c.
    let start_a = reduce(&out.x);
    // (b) a max-margin point at t = t_c.
    let mm = conic::solve(&ConicProblem {
        n_vars: n,
        blocks: &blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![(ti, t_c)],
        objective: ConicObjective::MaxMargin,
    })
    .unwrap();
    assert!(
        mm.solved && mm.margin_value > 0.0,
        "{} {}",
        mm.status,
        mm.margin_value
    );
    assert!((mm.x[ti] - t_c).abs() <= 1e-6 * t_c);
    let start_b = reduce(&mm.x);
    assert!(strictly_feasible(&fixed, &start_b).is_ok());
    // Raising t above its minimum makes the min-t point strictly feasible (δ > 0):
    // `synthesize` starts there too, with a max-margin fallback.
    assert!(
        strictly_feasible(&fixed, &start_a).is_ok(),
        "the min-t point with t raised is not strictly feasible"
    );
    // (c) a convex combination of two strictly feasible points.
    let start_c: Vec<f64> = start_a
        .iter()
        .zip(&start_b)
        .map(|(a, b)| 0.3 * a + 0.7 * b)
        .collect();
    // The starts are genuinely different points.
    let dist = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
    };
    let size = start_b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(
        dist(&start_a, &start_b) > 1e-3 * size,
        "starts (a) and (b) coincide"
    );
    let start_d = reduce(&clar.x);
    assert!(strictly_feasible(&fixed, &start_d).is_ok());
    let starts = [
        ("min-t", start_a),
        ("max-margin", start_b),
        ("0.3·min-t + 0.7·max-margin", start_c),
        ("Clarabel's min-t point", start_d),
    ];

    let mut results = Vec::new();
    for (name, start) in &starts {
        let nw = analytic_center(&fixed, start, 1e-9, 200)
            .unwrap_or_else(|e| panic!("{name}: Newton failed: {e:?}"));
        assert!(nw.decrement < 1e-6, "{name}: decrement {}", nw.decrement);
        let mut x = vec![0.0; n];
        for (j, &k) in free.iter().enumerate() {
            x[k] = nw.v[j];
        }
        x[ti] = t_c;
        let c = p.unpack(&x);
        results.push((name.to_string(), gains_of(&p, &model, &c), nw.barrier));
    }
    let (ref_name, ref_gains, ref_barrier) = &results[0];
    for (name, g, barrier) in &results[1..] {
        assert_gains_close(g, ref_gains, 1e-9, &format!("{name} vs {ref_name}"));
        assert!((barrier - ref_barrier).abs() <= 1e-9 * ref_barrier.abs().max(1.0));
    }
    // And the library's pipeline lands on the same center.
    eprintln!("γ: library {:e}, here {:e}", s.gamma, t_c.sqrt());
    assert!((s.gamma - t_c.sqrt()).abs() <= 1e-12 * s.gamma);
    assert_gains_close(
        &s.gains,
        ref_gains,
        1e-9,
        "synthesize vs hand-built pipeline",
    );
    assert!((s.gamma - t_c.sqrt()).abs() <= 1e-9 * s.gamma);
}

// ---------------------------------------------------------------------------
// 6. H∞ check of the certified bound on the explicit N-agent closed loop
// ---------------------------------------------------------------------------

/// A real state-space system `x⁺ = A x + B f`, `z = C x`.
struct Lti {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
}

fn place(m: &mut DMatrix<f64>, r: usize, c: usize, b: &DMatrix<f64>) {
    m.view_mut((r, c), b.shape()).copy_from(b);
}

/// Paper eq. (Dynbig) with `e = 0` at a frozen vertex `l`: state `[x; ζ; z̃]`
/// stacked over agents, input `f = r` or `[r; w]`, output `z = L_(ny) z̃`.
fn network(model: &LpvModel, l_mat: &DMatrix<f64>, s: &Synthesis, l: usize, with_w: bool) -> Lti {
    let v = &model.vertices[l];
    let g = &s.gains.vertices[l];
    let (nx, ny, nw) = (model.nx(), model.ny(), model.nw());
    let n = l_mat.nrows();
    let (alpha, beta) = (0.01, 0.1);
    let i_n = DMatrix::<f64>::identity(n, n);
    let i_y = DMatrix::<f64>::identity(ny, ny);
    let (nxs, nys) = (n * nx, n * ny);
    let dim = nxs + 2 * nys;
    let nf = if with_w { nys + n * nw } else { nys };
    let mut a = DMatrix::zeros(dim, dim);
    place(&mut a, 0, 0, &i_n.kronecker(&(&v.a + &v.bu * &g.fx)));
    place(&mut a, 0, nxs, &i_n.kronecker(&(&v.bu * &g.fzeta)));
    place(&mut a, nxs, 0, &(-l_mat.kronecker(&v.cy)));
    place(&mut a, nxs, nxs, &DMatrix::identity(nys, nys));
    place(&mut a, nxs + nys, 0, &(i_n.kronecker(&v.cy) * -beta));
    place(
        &mut a,
        nxs + nys,
        nxs + nys,
        &(DMatrix::identity(nys, nys) * -alpha),
    );
    let mut b = DMatrix::zeros(dim, nf);
    place(&mut b, nxs, 0, &l_mat.kronecker(&i_y));
    place(&mut b, nxs + nys, 0, &(DMatrix::identity(nys, nys) * beta));
    if with_w {
        place(&mut b, 0, nys, &i_n.kronecker(&v.bw));
    }
    let mut c = DMatrix::zeros(nys, dim);
    place(&mut c, 0, nxs + nys, &l_mat.kronecker(&i_y));
    Lti { a, b, c }
}

/// Restriction to the disagreement subspace: `T = diag(U₂ᵀ⊗I)` with `U₂` an
/// orthonormal basis of `1_N^⊥`. Every block of the network is `I⊗X` or `L⊗X`,
/// so `TᵀT` commutes with `A`, and `C TᵀT = C` (`L 1 = 0`): the transfer function
/// is unchanged while the agreement integrators (eigenvalue 1) disappear.
fn disagreement(sys: &Lti, l_mat: &DMatrix<f64>, nx: usize, ny: usize) -> Lti {
    let n = l_mat.nrows();
    let eig = l_mat.clone().symmetric_eigen();
    let cols: Vec<usize> = (0..n).filter(|&i| eig.eigenvalues[i] > 1e-9).collect();
    assert_eq!(cols.len(), n - 1, "connected graph: one zero eigenvalue");
    let u2 = DMatrix::from_fn(n, n - 1, |i, j| eig.eigenvectors[(i, cols[j])]);
    let u2t = u2.transpose();
    let (tx, ty) = (
        u2t.kronecker(&DMatrix::<f64>::identity(nx, nx)),
        u2t.kronecker(&DMatrix::<f64>::identity(ny, ny)),
    );
    let d = (n - 1) * (nx + 2 * ny);
    let mut t = DMatrix::zeros(d, n * (nx + 2 * ny));
    place(&mut t, 0, 0, &tx);
    place(&mut t, (n - 1) * nx, n * nx, &ty);
    place(&mut t, (n - 1) * (nx + ny), n * (nx + ny), &ty);
    Lti {
        a: &t * &sys.a * t.transpose(),
        b: &t * &sys.b,
        c: &sys.c * t.transpose(),
    }
}

fn complexify(m: &DMatrix<f64>) -> DMatrix<Complex<f64>> {
    m.map(|v| Complex::new(v, 0.0))
}

/// Largest singular value of `C (e^{jω} I − A)⁻¹ B`.
fn sigma_max(
    sys: &Lti,
    ca: &DMatrix<Complex<f64>>,
    cb: &DMatrix<Complex<f64>>,
    cc: &DMatrix<Complex<f64>>,
    w: f64,
) -> f64 {
    let n = sys.a.nrows();
    let z = Complex::new(w.cos(), w.sin());
    let mut m = -ca.clone();
    for i in 0..n {
        m[(i, i)] += z;
    }
    let x = m.lu().solve(cb).expect("e^{jω} is not an eigenvalue");
    let g = cc * x;
    g.svd(false, false)
        .singular_values
        .iter()
        .fold(0.0, |a: f64, s| a.max(*s))
}

/// Peak of the largest singular value over ω ∈ [0, π], on a dense grid
/// (log-spaced near 0, linear elsewhere) refined around the best point.
fn hinf_peak(sys: &Lti) -> (f64, f64) {
    let (ca, cb, cc) = (complexify(&sys.a), complexify(&sys.b), complexify(&sys.c));
    let pi = std::f64::consts::PI;
    let mut grid: Vec<f64> = vec![0.0];
    grid.extend((0..2000).map(|k| 10f64.powf(-6.0 + 6.5 * k as f64 / 1999.0)));
    grid.extend((1..=2000).map(|k| pi * k as f64 / 2000.0));
    grid.retain(|w| *w <= pi);
    grid.sort_by(|a, b| a.total_cmp(b));
    let vals: Vec<f64> = grid
        .iter()
        .map(|&w| sigma_max(sys, &ca, &cb, &cc, w))
        .collect();
    let (mut kbest, mut best) = (0, vals[0]);
    for (k, v) in vals.iter().enumerate() {
        if *v > best {
            best = *v;
            kbest = k;
        }
    }
    let (mut lo, mut hi) = (
        grid[kbest.saturating_sub(1)],
        grid[(kbest + 1).min(grid.len() - 1)],
    );
    let mut w_best = grid[kbest];
    for _ in 0..3 {
        for k in 0..=200 {
            let w = lo + (hi - lo) * k as f64 / 200.0;
            let v = sigma_max(sys, &ca, &cb, &cc, w);
            if v > best {
                best = v;
                w_best = w;
            }
        }
        let half = (hi - lo) / 100.0;
        lo = (w_best - half).max(0.0);
        hi = (w_best + half).min(pi);
    }
    (best, w_best)
}

/// Spectral radius via a Schur decomposition with an iteration cap.
///
/// `DMatrix::complex_eigenvalues` iterates without limit at tolerance f64::EPSILON
/// and does not terminate on the 16×16 disagreement matrix of the paper scenario
/// (its spectrum is doubled, λ2 = λ3); a slightly looser deflation tolerance converges.
fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    for eps in [1e-15, 1e-14, 1e-13, 1e-12] {
        if let Some(s) = nalgebra::Schur::try_new(a.clone(), eps, 20_000) {
            return s
                .complex_eigenvalues()
                .iter()
                .fold(0.0, |m: f64, z| m.max(z.norm()));
        }
    }
    panic!("the Schur iteration did not converge");
}

/// Checks `‖T_zf‖∞ ≤ γ` at both vertices and returns the peaks.
fn assert_hinf_below_gamma(graph: &Graph, s: &Synthesis, with_w: bool, what: &str) -> Vec<f64> {
    let model = paper_model();
    let l_mat = graph.laplacian();
    let mut peaks = Vec::new();
    for l in 0..model.n_vertices() {
        let full = network(&model, &l_mat, s, l, with_w);
        let sys = disagreement(&full, &l_mat, model.nx(), model.ny());
        // The disagreement dynamics are the library's per-λ closed loops.
        let rho = spectral_radius(&sys.a);
        let rho_lib = s
            .check
            .loops
            .iter()
            .filter(|c| c.vertex == l + 1)
            .fold(0.0, |m: f64, c| m.max(c.spectral_radius));
        assert!(rho < 1.0, "{what}: vertex {l}: ρ = {rho}");
        assert!(
            (rho - rho_lib).abs() < 1e-6,
            "{what}: ρ {rho} vs check {rho_lib}"
        );
        // The full system has the agreement integrators on the unit circle.
        assert!((spectral_radius(&full.a) - 1.0).abs() < 1e-9);
        // Away from ω = 0 the full transfer function is finite and equals the projected one.
        let (fa, fb, fc) = (
            complexify(&full.a),
            complexify(&full.b),
            complexify(&full.c),
        );
        let (pa, pb, pc) = (complexify(&sys.a), complexify(&sys.b), complexify(&sys.c));
        for w in [0.05, 0.7, 2.9] {
            let (x, y) = (
                sigma_max(&full, &fa, &fb, &fc, w),
                sigma_max(&sys, &pa, &pb, &pc, w),
            );
            assert!(
                (x - y).abs() <= 1e-8 * y.max(1.0),
                "{what}: ω = {w}: {x} vs {y}"
            );
        }
        let (peak, w) = hinf_peak(&sys);
        eprintln!(
            "{what}: vertex {l}: peak {peak:.6} at ω = {w:.6}, γ = {:.6}",
            s.gamma
        );
        assert!(peak.is_finite() && peak > 0.0);
        assert!(
            peak <= s.gamma,
            "{what}: vertex {l}: ‖T_zf‖∞ = {peak} > γ = {}",
            s.gamma
        );
        peaks.push(peak);
    }
    peaks
}

#[test]
fn hinf_norm_below_gamma_paper_scenario() {
    let s = paper_synthesis();
    let peaks = assert_hinf_below_gamma(&paper_graph(), s, false, "complete(3), f = r");
    // The filter's direct path r → z̃ → z alone has gain λ·β_z/|e^{jω} + α_z|,
    // ≥ 3·0.1/1.01 ≈ 0.297 at every ω (docs/method.md §4: γ ≥ ≈ 0.297 for any controller),
    // so a correct evaluation cannot give a tiny peak.
    for p in peaks {
        assert!(p > 0.25, "{p}");
    }
}

#[test]
fn hinf_norm_below_gamma_ring_and_disturbance() {
    let model = paper_model();
    let ring = Graph::ring(4).unwrap();
    let s = synthesize(&model, &ring, &paper_design()).expect("ring(4) with σ = 1e−3");
    assert!((s.lambda2 - 2.0).abs() < 1e-12 && (s.lambda_n - 4.0).abs() < 1e-12);
    assert_hinf_below_gamma(&ring, &s, false, "ring(4), f = r");

    let d = Design {
        include_disturbance: true,
        ..paper_design()
    };
    let s = synthesize(&model, &paper_graph(), &d).expect("f = [r; w]");
    assert_eq!(s.problem.nf, 2 + 4);
    assert_hinf_below_gamma(&paper_graph(), &s, true, "complete(3), f = [r; w]");
}

// ---------------------------------------------------------------------------
// 7. Infeasible problems and bad design parameters
// ---------------------------------------------------------------------------

#[test]
fn sigma_lambda_squared_above_one_is_infeasible() {
    // The e→η̂ block [[I, −λI], [−λI, σ⁻¹I]] is positive definite only if σλ² < 1;
    // σ = 0.2, λ = 3 gives σλ² = 1.8.
    for obj in [
        Objective::Centered,
        Objective::MinGamma,
        Objective::Feasibility,
    ] {
        let d = Design {
            sigma: 0.2,
            objective: obj,
            ..paper_design()
        };
        match synthesize(&paper_model(), &paper_graph(), &d) {
            Err(Error::Synthesis { failure, message }) => {
                let status = failure.status();
                assert_eq!(status, "infeasible", "{obj:?}: {message}");
                assert_contains(&message, "σ·λN²");
                assert_contains(&message, "1.8");
            }
            other => panic!("{obj:?}: expected an infeasibility error, got {other:?}"),
        }
    }
}

fn design_error(d: Design) -> (&'static str, String) {
    match synthesize(&paper_model(), &paper_graph(), &d) {
        Err(e @ Error::Design { .. }) => {
            assert!(e.is_input_error());
            let text = e.to_string();
            match e {
                Error::Design { name, .. } => (name, text),
                _ => unreachable!(),
            }
        }
        other => panic!("expected a design error, got {other:?}"),
    }
}

#[test]
fn bad_design_parameters_name_the_parameter() {
    let base = paper_design;
    let cases: Vec<(Design, &str)> = vec![
        (
            Design {
                sigma: 0.0,
                ..base()
            },
            "sigma",
        ),
        (
            Design {
                sigma: -1e-3,
                ..base()
            },
            "sigma",
        ),
        (
            Design {
                sigma: f64::NAN,
                ..base()
            },
            "sigma",
        ),
        (
            Design {
                alpha_z: f64::NAN,
                ..base()
            },
            "alpha_z",
        ),
        (
            Design {
                alpha_z: 1.0,
                ..base()
            },
            "alpha_z",
        ),
        (
            Design {
                beta_z: f64::INFINITY,
                ..base()
            },
            "beta_z",
        ),
        (
            Design {
                beta_z: 0.0,
                ..base()
            },
            "beta_z",
        ),
        (
            Design {
                decay_rate: Some(1.0),
                ..base()
            },
            "decay_rate",
        ),
        (
            Design {
                decay_rate: Some(1.5),
                ..base()
            },
            "decay_rate",
        ),
        (
            Design {
                decay_rate: Some(0.0),
                ..base()
            },
            "decay_rate",
        ),
        (
            Design {
                decay_rate: Some(f64::NAN),
                ..base()
            },
            "decay_rate",
        ),
        (
            Design {
                backoff: -0.1,
                ..base()
            },
            "backoff",
        ),
        (
            Design {
                margin: Some(-1e-9),
                objective: Objective::Feasibility,
                ..base()
            },
            "margin",
        ),
    ];
    for (d, want) in cases {
        let (name, text) = design_error(d.clone());
        assert_eq!(name, want, "{d:?}: {text}");
        assert_contains(&text, &format!("`{want}`"));
    }
}

// ---------------------------------------------------------------------------
// 8. Bad input
// ---------------------------------------------------------------------------

fn model_err(v: Vec<VertexMatrices>, c_theta: DMatrix<f64>, lo: f64, hi: f64) -> String {
    match LpvModel::from_vertices(0.01, vec![lo], vec![hi], v, c_theta, None) {
        Err(e @ Error::Model(_)) => e.to_string(),
        other => panic!("expected a model error, got {other:?}"),
    }
}

#[test]
fn malformed_models_and_graphs_are_named() {
    let m = paper_model();
    let ct = m.c_theta.clone();
    let mut v = m.vertices.clone();
    v[1].bu = DMatrix::zeros(4, 3);
    let e = model_err(v, ct.clone(), -1.0, 1.0);
    assert_contains(&e, "Bu at vertex 2");
    assert_contains(&e, "4×3");
    let mut v = m.vertices.clone();
    v[1].cy = DMatrix::zeros(3, 4);
    assert_contains(&model_err(v, ct.clone(), -1.0, 1.0), "Cy at vertex 2");
    let mut v = m.vertices.clone();
    v[0].a = DMatrix::zeros(4, 3);
    assert_contains(&model_err(v, ct.clone(), -1.0, 1.0), "A at vertex 1");
    let mut v = m.vertices.clone();
    v[0].bw[(1, 0)] = f64::NAN;
    let e = model_err(v, ct.clone(), -1.0, 1.0);
    assert_contains(&e, "Bw at vertex 1");
    assert_contains(&e, "row 2, column 1");
    assert_contains(&model_err(vec![], ct.clone(), -1.0, 1.0), "empty");
    let three = vec![m.vertices[0].clone(); 3];
    assert_contains(&model_err(three, ct.clone(), -1.0, 1.0), "2^1 = 2");
    assert_contains(
        &model_err(m.vertices.clone(), ct.clone(), 1.0, 1.0),
        "theta_min",
    );
    assert_contains(
        &model_err(m.vertices.clone(), ct.clone(), 2.0, -1.0),
        "theta_min",
    );
    assert_contains(
        &model_err(m.vertices.clone(), ct.clone(), f64::NAN, 1.0),
        "non-finite bound",
    );
    assert_contains(
        &model_err(m.vertices.clone(), DMatrix::zeros(1, 3), -1.0, 1.0),
        "C_theta",
    );
    let e = LpvModel::from_vertices(
        0.01,
        vec![-1.0],
        vec![1.0],
        m.vertices.clone(),
        ct,
        Some(nalgebra::DVector::zeros(3)),
    )
    .unwrap_err()
    .to_string();
    assert_contains(&e, "heading_rate");

    match Graph::from_edges(5, &[(0, 1), (1, 2), (3, 4)]) {
        Err(e @ Error::Graph(_)) => {
            let t = e.to_string();
            assert_contains(&t, "disconnected");
            assert_contains(&t, "agent 4");
        }
        other => panic!("expected a graph error, got {other:?}"),
    }
    assert!(matches!(
        Graph::from_edges(3, &[(0, 1), (1, 3)]),
        Err(Error::Graph(_))
    ));
    assert!(matches!(
        Graph::from_weighted_edges(3, &[(0, 1, 1.0), (1, 2, f64::NAN)]),
        Err(Error::Graph(_))
    ));
}

/// `LpvModel`'s fields are public, so a model can be made inconsistent after
/// validation; the synthesis entry point should reject it with a named error
/// instead of panicking inside the LMI assembly.
fn synthesize_tampered(m: LpvModel) -> std::thread::Result<etfc::Result<()>> {
    std::panic::catch_unwind(move || synthesize(&m, &paper_graph(), &paper_design()).map(|_| ()))
}

#[test]
fn synthesize_rejects_tampered_model_sizes() {
    let mut m = paper_model();
    m.vertices[1].bu = DMatrix::zeros(4, 3);
    match synthesize_tampered(m) {
        Ok(Err(Error::Model(msg))) => assert_contains(&msg, "Bu at vertex 2"),
        Ok(other) => panic!("expected Error::Model, got {other:?}"),
        Err(_) => panic!("synthesize panicked instead of returning Error::Model"),
    }
}

#[test]
fn synthesize_rejects_tampered_model_nan() {
    let mut m = paper_model();
    m.vertices[0].a[(2, 2)] = f64::NAN;
    match synthesize_tampered(m) {
        Ok(Err(Error::Model(msg))) => assert_contains(&msg, "A at vertex 1"),
        Ok(other) => panic!("expected Error::Model, got {other:?}"),
        Err(_) => panic!("synthesize panicked instead of returning Error::Model"),
    }
}

fn paper_gains() -> Gains {
    paper_synthesis().gains.clone()
}

fn gains_error(r: etfc::Result<()>) -> String {
    match r {
        Err(e @ Error::Gains(_)) => e.to_string(),
        other => panic!("expected a gains error, got {other:?}"),
    }
}

#[test]
fn gains_of_the_wrong_size_are_named() {
    let model = paper_model();
    let ok = paper_gains();
    ok.validate_for(&model).unwrap();

    let mut g = ok.clone();
    g.vertices.pop();
    assert_contains(
        &gains_error(g.validate_for(&model)),
        "1 vertices in the gains",
    );
    let mut g = ok.clone();
    g.vertices.swap(0, 1);
    let e = gains_error(g.validate_for(&model));
    assert_contains(&e, "vertex 1");
    assert_contains(&e, "theta");
    let mut g = ok.clone();
    g.vertices[1].fx = DMatrix::zeros(1, 4);
    let e = gains_error(g.validate_for(&model));
    assert_contains(&e, "vertex 2: Fx is 1×4");
    let mut g = ok.clone();
    g.vertices[0].fzeta = DMatrix::zeros(2, 3);
    assert_contains(
        &gains_error(g.validate_for(&model)),
        "vertex 1: Fzeta is 2×3",
    );

    // The same through the file format.
    let mut g = ok.clone();
    g.vertices[1].fx = DMatrix::zeros(2, 3);
    let (back, _) = Gains::from_json(&g.to_json(None, None)).unwrap();
    assert_contains(
        &gains_error(back.validate_for(&model)),
        "vertex 2: Fx is 2×3",
    );
    // Gains for another model with the same Θ (the tiny 1-state one, rebuilt on [−1, 1]).
    let t = tiny_model();
    let tiny =
        LpvModel::from_vertices(t.ts, vec![-1.0], vec![1.0], t.vertices, t.c_theta, None).unwrap();
    assert_contains(&gains_error(ok.validate_for(&tiny)), "vertex 1: Fx is 2×4");
    // ... and with another Θ: the vertex's theta is named first.
    let e = gains_error(ok.validate_for(&tiny_model()));
    assert_contains(&e, "theta [-1.0] does not match the model's vertex [-2.0]");

    // recheck() validates both gains and certificate sizes.
    let s = paper_synthesis();
    let mut bad = ok.clone();
    bad.vertices[0].fx = DMatrix::zeros(2, 5);
    assert!(matches!(
        recheck(&model, &paper_graph(), &paper_design(), &bad, None),
        Err(Error::Gains(_))
    ));
    let mut cert = s.certificate.clone();
    cert.g1[1] = DMatrix::zeros(5, 5);
    assert!(matches!(
        recheck(&model, &paper_graph(), &paper_design(), &ok, Some(&cert)),
        Err(Error::Gains(_))
    ));
    // And a correct re-check of the synthesis' own answer passes.
    let rep = recheck(
        &model,
        &paper_graph(),
        &paper_design(),
        &ok,
        Some(&s.certificate),
    )
    .unwrap();
    assert!(rep.passed, "{:?}", rep.failures);
}

#[test]
fn gains_files_with_bad_shapes_are_named() {
    let ragged = r#"{"vertices": [{"theta": [-1.0], "Fx": [[1, 2, 3, 4], [1, 2, 3]],
        "Fzeta": [[1, 2], [3, 4]]}], "gamma": 1.0, "sigma": 0.001}"#;
    let e = Gains::from_json(ragged).unwrap_err();
    assert!(matches!(e, Error::Gains(_)));
    let t = e.to_string();
    assert_contains(&t, "vertex 1 Fx");
    assert_contains(&t, "row 2 has 3 entries");
    let empty = r#"{"vertices": [], "gamma": 1.0, "sigma": 0.001}"#;
    assert_contains(&Gains::from_json(empty).unwrap_err().to_string(), "empty");
    let no_vertices = r#"{"gamma": 1.0}"#;
    assert_contains(
        &Gains::from_json(no_vertices).unwrap_err().to_string(),
        "vertices",
    );
    let cert = r#"{"vertices": [{"theta": [-1.0], "Fx": [[1]], "Fzeta": [[1]]}],
        "certificate": {"S": [[1, 0], [0]], "G1": [], "G2": [], "K1": [], "t": 1.0}}"#;
    let t = Gains::from_json(cert).unwrap_err().to_string();
    assert_contains(&t, "certificate S");
}

/// With `B_u` varying between the vertices, the synthesis must certify the
/// scheduled loop between them, not only at them (issue 18, campaign seed 13:
/// a design certified by the vertex LMIs alone diverged in simulation). The
/// LMI set has every vertex pair, and the frozen closed loop at interpolated θ,
/// `A(θ) + B_u(θ) F(θ)` with `F(θ) = Σ α_l F^l`, is Schur on a grid of θ.
#[test]
fn varying_input_matrix_certifies_between_the_vertices() {
    let m = |r: usize, c: usize, v: &[f64]| DMatrix::from_row_slice(r, c, v);
    let vertex = |bu: f64, a12: f64| VertexMatrices {
        a: m(2, 2, &[1.0, 0.1, a12, 1.0]),
        bu: m(2, 1, &[0.0, bu]),
        bw: m(2, 2, &[0.1, 0.0, 0.0, 0.1]),
        cy: m(1, 2, &[1.0, 0.0]),
    };
    let model = LpvModel::from_vertices(
        0.1,
        vec![-1.0],
        vec![1.0],
        vec![vertex(0.02, -0.05), vertex(0.2, 0.05)],
        m(1, 2, &[1.0, 0.0]),
        None,
    )
    .unwrap();
    let graph = Graph::ring(4).unwrap();
    let s = synthesize(&model, &graph, &Design::default()).unwrap();
    assert_eq!(s.problem.lmis.len(), 2 * 2 * 2, "vertex pairs × {{λ2, λN}}");
    assert!(s.problem.lmis.iter().any(|d| d.vertex != d.gain_vertex));
    assert!(s.check.passed, "{:?}", s.check.failures);
    let (l2, ln) = graph.lambda2_lambda_n().unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..=20 {
        let a1 = k as f64 / 20.0;
        let mix = |x: &DMatrix<f64>, y: &DMatrix<f64>| x * (1.0 - a1) + y * a1;
        let (v0, v1) = (&model.vertices[0], &model.vertices[1]);
        let vm = VertexMatrices {
            a: mix(&v0.a, &v1.a),
            bu: mix(&v0.bu, &v1.bu),
            bw: mix(&v0.bw, &v1.bw),
            cy: mix(&v0.cy, &v1.cy),
        };
        // θ frozen: both vertices of this model are the interpolated agent.
        let frozen = LpvModel::from_vertices(
            0.1,
            vec![-1.0],
            vec![1.0],
            vec![vm.clone(), vm],
            m(1, 2, &[1.0, 0.0]),
            None,
        )
        .unwrap();
        let (g0, g1) = (&s.gains.vertices[0], &s.gains.vertices[1]);
        let vg = VertexGains {
            theta: vec![0.0],
            fx: mix(&g0.fx, &g1.fx),
            fzeta: mix(&g0.fzeta, &g1.fzeta),
        };
        let gains = Gains {
            vertices: vec![vg.clone(), vg],
            gamma: s.gamma,
            sigma: s.gains.sigma,
        };
        let d = Design::default();
        let p = LmiProblem::new(
            &frozen,
            &[l2, ln],
            d.sigma,
            d.alpha_z,
            d.beta_z,
            false,
            None,
        );
        for i in 0..p.lmis.len() {
            let rho = etfc::synthesis::check::spectral_radius(
                &etfc::synthesis::check::closed_loop(&p, i, &gains),
            );
            worst = worst.max(rho);
        }
    }
    assert!(
        worst < 1.0,
        "a frozen θ between the vertices is unstable: ρ = {worst}"
    );
}

/// The design's solver limits (issue 18; used by the Python package): a tiny
/// iteration limit or a zero time budget ends in `SynthesisFailure::Limit`,
/// deterministically, and names the limit; the default limits do not change the
/// paper's answer.
#[test]
fn design_limits_end_in_a_limit_failure() {
    let sc = etfc::scenario::Scenario::paper();
    for (d, what) in [
        (
            Design {
                max_iterations: Some(1),
                ..sc.design.clone()
            },
            "max_iterations = 1",
        ),
        (
            Design {
                time_limit: 0.0,
                ..sc.design.clone()
            },
            "time_limit",
        ),
    ] {
        match synthesize(&sc.model, &sc.graph, &d) {
            Err(Error::Synthesis { failure, message }) => {
                assert!(
                    matches!(failure, etfc::synthesis::SynthesisFailure::Limit { .. }),
                    "{what}: {failure:?}: {message}"
                );
                assert!(message.contains(what), "{what}: {message}");
            }
            other => panic!(
                "{what}: expected a limit failure, got {:?}",
                other.map(|s| s.gamma)
            ),
        }
    }
    let bad = Design {
        max_iterations: Some(0),
        ..sc.design.clone()
    };
    assert!(matches!(bad.validate(), Err(Error::Design { name, .. }) if name == "max_iterations"));
    let bad = Design {
        time_limit: f64::NAN,
        ..sc.design.clone()
    };
    assert!(matches!(bad.validate(), Err(Error::Design { name, .. }) if name == "time_limit"));
}
