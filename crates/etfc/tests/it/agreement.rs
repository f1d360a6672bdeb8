//! Beyond the paper: the optional design constraint that also stabilizes the
//! agreement mode (`[design].stabilize_agreement`, issue 5).
//!
//! (M4i1) holds at λ2 and λN only; the agreement mode (λ1 = 0, the centroid)
//! evolves with `A(θ) + B_u(θ) F_x(θ)`. The agreement LMIs
//! `[[G1 + G1ᵀ − Q, (Ā G1 + B̄ K1)ᵀ], [Ā G1 + B̄ K1, Q]] ≻ 0` (`synthesis::lmi`)
//! certify that it is Schur, in the paper's variables `G1`, `K1` and one new `Q`.
//!
//! The issue reports ρ ≥ 1 for the paper's LMI (complete graph, weights 3/N,
//! λ2 = λN = 3); with this code that design has ρ = 0.170, so the drifting case
//! here is another one: the same unicycle, σ and β_z on a complete graph of
//! N = 300 with weights 0.6/N (λ = 0.6) and a faster design (decay rate 0.75,
//! filter pole −α_z = 0.5), where the plain centered design has ρ = 1.0126.

use crate::common::{assert_contains, paper_design, paper_graph, paper_model};
use etfc::graph::Graph;
use etfc::model::{LpvModel, VertexMatrices};
use etfc::scenario::Scenario;
use etfc::synthesis::check::{check_with_q, min_eigenvalues, spectral_radius};
use etfc::synthesis::solver::conic::{self, ConicObjective, ConicProblem};
use etfc::synthesis::solver::lmi::AGREEMENT_ZETA_POLE;
use etfc::synthesis::solver::{barrier, center, BARRIER_TOL};
use etfc::synthesis::{recheck, synthesize, Design, Objective, Synthesis, CERT_TOL};
use nalgebra::DMatrix;

/// γ and γ_min(r) of the paper scenario, measured before the option existed.
const PAPER_GAMMA: f64 = 0.4156831613298497;
const PAPER_GAMMA_MIN: f64 = 0.3197562779460382;
/// γ, γ_min(r) and ρ(A + B_u F_x) of the plain design of [`drifting`], measured
/// before the option existed.
const DRIFTING_GAMMA: f64 = 0.7077422915383447;
const DRIFTING_GAMMA_MIN: f64 = 0.5444171473371882;
const DRIFTING_RADIUS: f64 = 1.0126174795975926;

/// The unicycle of the paper (σ = 1e−3, β_z = 0.1) on a complete graph of 300
/// agents with weights 0.6/N, decay rate 0.75 and filter pole −α_z = 0.5;
/// `extra` goes into `[design]`.
fn drifting(extra: &str) -> Scenario {
    let text = format!(
        r#"
name = "drifting"
[agent]
model = "unicycle"
[graph]
kind = "complete"
agents = 300
weight = 0.002
[design]
sigma = 1e-3
beta_z = 0.1
decay_rate = 0.75
alpha_z = -0.5
{extra}
"#
    );
    Scenario::from_toml_str(&text, "drifting.toml").expect("valid scenario")
}

fn solve(sc: &Scenario, objective: Objective) -> Synthesis {
    let d = Design {
        objective,
        ..sc.design.clone()
    };
    synthesize(&sc.model, &sc.graph, &d).unwrap_or_else(|e| panic!("{objective:?}: {e}"))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// `M = [[A + B_u F_x, B_u F_ζ], [0, c·I]]` for the model at `θ` and the gains
/// interpolated at `θ` (the augmented agreement matrix of the LMI).
fn augmented(s: &Synthesis, model: &LpvModel, theta: f64) -> DMatrix<f64> {
    let (nx, ny) = (model.nx(), model.ny());
    let alpha = model.convex_coordinates(&[theta], true);
    let m = model.matrices_at(&[theta]);
    let (mut fx, mut fz) = (
        DMatrix::zeros(model.nu(), nx),
        DMatrix::zeros(model.nu(), ny),
    );
    s.gains.interpolate_into(&alpha, &mut fx, &mut fz);
    let mut out = DMatrix::zeros(nx + ny, nx + ny);
    out.view_mut((0, 0), (nx, nx))
        .copy_from(&(&m.a + &m.bu * &fx));
    out.view_mut((0, nx), (nx, ny)).copy_from(&(&m.bu * &fz));
    for k in 0..ny {
        out[(nx + k, nx + k)] = AGREEMENT_ZETA_POLE;
    }
    out
}

/// (a) The plain design lets the centroid drift (ρ ≥ 1, a warning); the
/// constrained one does not (ρ < 1, the agreement LMIs certified), at a price in γ.
#[test]
fn constrained_design_stabilizes_the_drifting_centroid() {
    let plain = drifting("");
    assert!(!plain.design.stabilize_agreement);
    let off = solve(&plain, Objective::Centered);
    assert!(off.check.passed, "{:?}", off.check.failures);
    assert!(
        off.check.agreement_radius >= 1.0,
        "the plain design must reproduce the drift: ρ = {}",
        off.check.agreement_radius
    );
    assert!(rel(off.check.agreement_radius, DRIFTING_RADIUS) < 1e-9);
    assert_eq!(off.check.warnings.len(), 1, "{:?}", off.check.warnings);
    assert_contains(&off.check.warnings[0], "agreement mode is not stable");
    assert!(off.agreement_q.is_none() && off.check.agreement_lmis.is_empty());

    let sc = drifting("stabilize_agreement = true");
    assert!(sc.design.stabilize_agreement);
    let on = solve(&sc, Objective::Centered);
    assert!(on.check.passed, "{:?}", on.check.failures);
    assert!(on.check.warnings.is_empty(), "{:?}", on.check.warnings);
    let rho = on.check.agreement_radius;
    assert!(rho < 0.95, "ρ(A + B_u F_x) = {rho}");
    // B_u is the same at both vertices: the pairs (1, 1) and (2, 2).
    assert_eq!(on.problem.agreement.len(), 2);
    assert_eq!(on.check.agreement_lmis.len(), 2);
    let lmi_min = on.check.min_agreement_lmi_scaled_eigenvalue.unwrap();
    assert!(lmi_min > CERT_TOL, "{lmi_min}");
    // The (M4i1) part is still certified and the ψ loops keep the decay rate.
    assert!(on.check.min_lmi_scaled_eigenvalue > CERT_TOL);
    assert!(on.check.spectral_radius <= 0.75 + 1e-9);
    // The constraint is active here: γ_min(r) and γ go up.
    let (g0, g1) = (off.gamma_min.unwrap(), on.gamma_min.unwrap());
    assert!(g1 > g0 * (1.0 + 1e-3), "γ_min {g0} → {g1}");
    assert!(on.gamma > off.gamma, "γ {} → {}", off.gamma, on.gamma);
    assert!(rel(on.gamma, 1.3 * g1) < 1e-12);

    // Independently of the check: Q ≻ 0 and Q − M Q Mᵀ ≻ 0 with the gains
    // interpolated at every θ of a grid over Θ (a common Lyapunov function of
    // the centroid, so it is stable for time-varying θ too), and the centroid's
    // own matrix A(θ) + B_u F_x(θ) is Schur there.
    let q = on.agreement_q.as_ref().expect("Q");
    assert!(q.clone().symmetric_eigenvalues().min() > 0.0);
    let model = &sc.model;
    let nx = model.nx();
    let mut worst_off: f64 = 0.0;
    for k in 0..=20 {
        let theta = -1.0 + 0.1 * k as f64;
        let m = augmented(&on, model, theta);
        let dec = q - &m * q * m.transpose();
        let (raw, scaled) = min_eigenvalues(&dec);
        assert!(
            scaled > 0.0 && raw > 0.0,
            "θ = {theta}: {raw:e} / {scaled:e}"
        );
        let r = spectral_radius(&m.view((0, 0), (nx, nx)).into_owned());
        assert!(r < 1.0, "θ = {theta}: ρ = {r}");
        let plain_m = augmented(&off, model, theta);
        worst_off = worst_off.max(spectral_radius(
            &plain_m.view((0, 0), (nx, nx)).into_owned(),
        ));
    }
    assert!(worst_off >= 1.0, "plain design: ρ ≤ {worst_off} on Θ");
}

/// (a, every path) The barrier method (γ_min), Clarabel (min t and max margin),
/// the analytic center, and the min-γ and feasibility objectives all get and keep
/// the agreement LMIs.
#[test]
fn every_solver_path_keeps_the_agreement_lmis() {
    let sc = drifting("stabilize_agreement = true");
    let (l2, ln) = sc.graph.lambda2_lambda_n().unwrap();
    let p = sc.design.problem(&sc.model, l2, ln);
    assert_eq!(p.agreement.len(), 2);
    let blocks = p.blocks();
    assert_eq!(blocks.len(), p.lmis.len() + p.agreement.len() + 1);
    let (n, ti) = (p.n_vars(), p.t_index());
    let n1 = p.nx + p.ny;
    assert_eq!(n, 141 + n1 * (n1 + 1) / 2);
    assert_eq!(ti, n - 1);
    let agreement_ok = |x: &[f64], what: &str| {
        let c = p.unpack(x);
        let q = p.unpack_q(x).unwrap();
        for k in 0..p.agreement.len() {
            let f = p.agreement_matrix(k, &c, &q);
            let lo = f.symmetric_eigenvalues().min();
            assert!(lo > 0.0, "{what}: agreement LMI {k}: {lo:e}");
        }
    };

    // Barrier: γ_min(r), strictly feasible, the same as the centered synthesis uses.
    let b = barrier::minimize(&blocks, n, ti, None, BARRIER_TOL).expect("barrier");
    assert!(center::strictly_feasible(&blocks, &b.x).is_ok());
    agreement_ok(&b.x, "barrier");
    let centered = solve(&sc, Objective::Centered);
    assert!(rel(b.objective.sqrt(), centered.gamma_min.unwrap()) < 1e-12);

    // Clarabel: min t respects the barrier's certified lower bound (it stops
    // early on this problem, with or without the agreement LMIs: t ≈ 1.2·t_min),
    // and its point satisfies the agreement LMIs to its tolerance.
    let cl = conic::solve(&ConicProblem {
        n_vars: n,
        blocks: &blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::Minimize(ti),
    })
    .unwrap();
    assert!(cl.solved, "{}", cl.status);
    assert!(
        cl.x[ti] >= (b.objective - b.gap) * (1.0 - 1e-6),
        "{} vs {}",
        cl.x[ti],
        b.objective
    );
    let (c, q) = (p.unpack(&cl.x), p.unpack_q(&cl.x).unwrap());
    for k in 0..p.agreement.len() {
        let lo = p.agreement_matrix(k, &c, &q).symmetric_eigenvalues().min();
        assert!(lo > -1e-7, "Clarabel: agreement LMI {k}: {lo:e}");
    }

    // Clarabel: max margin at the centered t, then the analytic center from there:
    // the same (unique) center as `synthesize`, and it passes the full check.
    let t_c = centered.certificate.t;
    let mm = conic::solve(&ConicProblem {
        n_vars: n,
        blocks: &blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![(ti, t_c)],
        objective: ConicObjective::MaxMargin,
    })
    .unwrap();
    assert!(mm.solved && mm.margin_value > 0.0, "{}", mm.status);
    agreement_ok(&mm.x, "max margin");
    let mut fixed = blocks.clone();
    for blk in &mut fixed {
        blk.fix_variable(ti, t_c);
    }
    let nw = center::analytic_center(&fixed, &mm.x[..ti], 1e-9, 200).expect("center");
    let mut x = nw.v.clone();
    x.push(t_c);
    agreement_ok(&x, "center");
    let c = p.unpack(&x);
    let q = p.unpack_q(&x).unwrap();
    let want = &centered.certificate;
    for l in 0..p.s {
        let f_here = &c.k1[l] * c.g1[l].clone().try_inverse().unwrap();
        let f_there = &want.k1[l] * want.g1[l].clone().try_inverse().unwrap();
        let d = (&f_here - &f_there).abs().max() / f_there.abs().max();
        assert!(d < 1e-6, "vertex {l}: gains differ by {d:e}");
    }
    let dq = (&q - centered.agreement_q.as_ref().unwrap()).abs().max() / q.abs().max();
    assert!(dq < 1e-6, "Q differs by {dq:e}");

    // The other objectives (the barrier's min-γ fast path or Clarabel with margins).
    for obj in [Objective::MinGamma, Objective::Feasibility] {
        let s = solve(&sc, obj);
        assert!(s.check.passed, "{obj:?}: {:?}", s.check.failures);
        assert_eq!(s.check.agreement_lmis.len(), 2, "{obj:?}");
        assert!(s.check.agreement_radius < 1.0, "{obj:?}");
        assert!(s.agreement_q.is_some());
    }
}

/// (b) Off (the default, and the paper scenario): the problem, the solver input
/// and the numbers are those from before the option existed.
#[test]
fn option_off_leaves_the_design_unchanged() {
    assert!(!Design::default().stabilize_agreement);
    let paper = Scenario::paper();
    assert!(!paper.design.stabilize_agreement);

    let (model, graph, design) = (paper_model(), paper_graph(), paper_design());
    let (l2, ln) = graph.lambda2_lambda_n().unwrap();
    let p = design.problem(&model, l2, ln);
    assert!(p.agreement.is_empty());
    assert_eq!((p.n_vars(), p.t_index()), (141, 140));
    // The solver input is the published (M4i1) blocks and S, nothing else.
    let blocks = p.blocks();
    assert_eq!(blocks.len(), p.lmis.len() + 1);
    let mut old: Vec<_> = (0..p.lmis.len()).map(|i| p.affine_lmi(i)).collect();
    old.push(p.affine_s());
    for (a, b) in blocks.iter().zip(&old) {
        assert_eq!(a.constant, b.constant);
        assert_eq!(a.terms, b.terms);
    }

    let s = synthesize(&model, &graph, &design).unwrap();
    assert_eq!(s.gamma.to_bits(), PAPER_GAMMA.to_bits(), "γ = {}", s.gamma);
    assert_eq!(s.gamma_min.unwrap().to_bits(), PAPER_GAMMA_MIN.to_bits());
    assert!(s.agreement_q.is_none());
    assert!(s.check.agreement_lmis.is_empty());
    assert!(s.check.min_agreement_lmi_scaled_eigenvalue.is_none());

    // Where the option matters, off still gives the old design.
    let off = solve(
        &drifting("stabilize_agreement = false"),
        Objective::Centered,
    );
    assert_eq!(
        off.gamma.to_bits(),
        DRIFTING_GAMMA.to_bits(),
        "γ = {}",
        off.gamma
    );
    assert_eq!(
        off.gamma_min.unwrap().to_bits(),
        DRIFTING_GAMMA_MIN.to_bits()
    );
    let on = solve(&drifting("stabilize_agreement = true"), Objective::Centered);
    assert_ne!(on.gamma.to_bits(), off.gamma.to_bits());

    // On for the paper: the agreement mode is stable anyway, γ_min(r) is unchanged
    // to the barrier's tolerance, and the gains move.
    let d_on = Design {
        stabilize_agreement: true,
        ..design.clone()
    };
    let s_on = synthesize(&model, &graph, &d_on).unwrap();
    assert!(s_on.check.passed && s_on.check.agreement_radius < 1.0);
    assert!(rel(s_on.gamma_min.unwrap(), PAPER_GAMMA_MIN) < 1e-8);
    assert_ne!(s_on.gains.vertices[0].fx, s.gains.vertices[0].fx);

    // The key's type is checked like the others.
    let bad = r#"
[agent]
model = "unicycle"
[graph]
kind = "complete"
agents = 3
[design]
stabilize_agreement = 1
"#;
    let e = Scenario::from_toml_str(bad, "bad.toml")
        .unwrap_err()
        .to_string();
    assert_contains(&e, "stabilize_agreement");
}

/// Vertex pairs: `(l, l)` when `B_u` is the same at every vertex (the pairing of
/// (M4i1)), all `(i, j)` when it is not (`B_u(θ) F_x(θ)` mixes the vertices).
#[test]
fn vertex_pairs_follow_the_input_matrix() {
    let vertex = |a: f64, b: f64| VertexMatrices {
        a: DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, a]),
        bu: DMatrix::from_row_slice(2, 1, &[0.0, b]),
        bw: DMatrix::identity(2, 2),
        cy: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
    };
    let model = |b2: f64| {
        LpvModel::from_vertices(
            0.1,
            vec![-1.0],
            vec![1.0],
            vec![vertex(0.95, 0.1), vertex(0.9, b2)],
            DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
            None,
        )
        .unwrap()
    };
    let graph = Graph::ring(4).unwrap();
    let (l2, ln) = graph.lambda2_lambda_n().unwrap();
    let d = Design {
        stabilize_agreement: true,
        ..Design::default()
    };
    let same = d.problem(&model(0.1), l2, ln);
    let pairs: Vec<_> = same
        .agreement
        .iter()
        .map(|a| (a.model_vertex, a.gain_vertex))
        .collect();
    assert_eq!(pairs, vec![(0, 0), (1, 1)]);
    let m = model(0.15);
    let mixed = d.problem(&m, l2, ln);
    let pairs: Vec<_> = mixed
        .agreement
        .iter()
        .map(|a| (a.model_vertex, a.gain_vertex))
        .collect();
    assert_eq!(pairs, vec![(0, 0), (0, 1), (1, 0), (1, 1)]);
    // …and the cross pairs are certified too.
    let s = synthesize(&m, &graph, &d).expect("feasible");
    assert!(s.check.passed, "{:?}", s.check.failures);
    assert_eq!(s.check.agreement_lmis.len(), 4);
    for a in &mixed.agreement {
        let v = &m.vertices[a.model_vertex];
        let fx = &s.gains.vertices[a.gain_vertex].fx;
        assert!(spectral_radius(&(&v.a + &v.bu * fx)) < 1.0);
    }
}

/// (c) The check verifies the agreement LMIs itself: a tampered `Q` fails even
/// though the gains, (M4i1) and the spectral radii are untouched; an unstable
/// agreement mode is a failure (not a warning) when the option is on.
#[test]
fn check_rejects_a_tampered_agreement_certificate() {
    let sc = drifting("stabilize_agreement = true");
    let s = solve(&sc, Objective::Centered);
    let (p, c) = (&s.problem, &s.certificate);
    let q = s.agreement_q.clone().unwrap();
    let run = |q: Option<&DMatrix<f64>>| check_with_q(&sc.model, p, Some(c), q, &s.gains);
    let honest = run(Some(&q));
    assert!(honest.passed, "{:?}", honest.failures);

    let n1 = p.nx + p.ny;
    // Q + μI with μ just above λ_min(G1 + G1ᵀ − Q) at a gain vertex: the LMI's
    // (1,1) block becomes indefinite; everything else is as before.
    let j = p.agreement[0].gain_vertex;
    let g1 = &c.g1[j];
    let mu = (g1 + g1.transpose() - &q).symmetric_eigenvalues().min();
    assert!(mu > 0.0);
    let tampered: Vec<DMatrix<f64>> = vec![
        &q + DMatrix::<f64>::identity(n1, n1) * (mu * 1.001),
        -&q,
        &q * 1e3,
    ];
    for (k, t) in tampered.iter().enumerate() {
        let r = run(Some(t));
        assert!(!r.passed, "tampered Q {k} passed");
        assert!(
            r.failures.iter().all(|f| f.contains("agreement LMI")),
            "{k}: {:?}",
            r.failures
        );
        assert!(
            r.agreement_lmis
                .iter()
                .any(|a| a.min_scaled_eigenvalue <= CERT_TOL),
            "{k}"
        );
        // What the LMI does not see is unchanged: (M4i1), S, the radii.
        assert!(r.min_lmi_scaled_eigenvalue > CERT_TOL);
        assert!(r.agreement_radius < 1.0 && r.spectral_radius < 1.0);
    }
    // Q of the wrong size.
    let r = run(Some(&DMatrix::identity(n1 - 1, n1 - 1)));
    assert!(!r.passed);
    assert_contains(&r.failures.join("; "), "expected");

    // A certificate without Q (as from a gains file): not rechecked, said so; the
    // radius requirement still holds.
    let r = recheck(&sc.model, &sc.graph, &sc.design, &s.gains, Some(c)).unwrap();
    assert!(r.passed, "{:?}", r.failures);
    assert!(r.agreement_lmis.is_empty());
    assert_contains(&r.warnings.join("; "), "not rechecked");

    // The plain design's gains, checked against the constrained design: fail.
    let plain = solve(&drifting(""), Objective::Centered);
    assert!(plain.check.passed);
    let r = recheck(&sc.model, &sc.graph, &sc.design, &plain.gains, None).unwrap();
    assert!(!r.passed);
    assert_contains(
        &r.failures.join("; "),
        "agreement mode is not stable although stabilize_agreement is on",
    );
    // …also with its own certificate, whose (M4i1) part is certified.
    let r = recheck(
        &sc.model,
        &sc.graph,
        &sc.design,
        &plain.gains,
        Some(&plain.certificate),
    )
    .unwrap();
    assert!(r.min_lmi_scaled_eigenvalue > CERT_TOL);
    assert!(!r.passed);
    assert_contains(&r.failures.join("; "), "agreement mode is not stable");
}
