//! Numerical honesty of the synthesis (docs/method.md §4): on ill-conditioned models, at the
//! feasibility limit `σ·λN² = 1` and at extreme decay rates, `synthesize` either
//! returns a controller that really is certified, or a `Error::Synthesis` with a
//! status and a plain-language message — never a panic, never `Ok` with a failing
//! check.
//!
//! For every `Ok`: `check.passed`; an independent `synthesis::recheck` of the
//! returned gains and certificate passes (the smallest Jacobi-scaled LMI
//! eigenvalue exceeds `CERT_TOL`, `S ≻ 0`, every closed-loop spectral radius < 1); the same after a
//! round trip through the gains file; and `verify::verify` passes its gains-only
//! certificate (which knows nothing of the synthesis). Run with `--nocapture` for
//! the table of case → status, γ and margins.
//!
//! A state-coordinate change `x' = s·x` (s = 1e−6, 1e6) of the plain agent must
//! not change the answer: the LMI is transformed by a congruence, the analytic
//! center is equivariant, so γ is the same and `F_x' = F_x / s`, `F_ζ' = F_ζ`.
// `!(x > tol)` is meant: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::common::{paper_model, simple_agent};
use etfc::gains::Gains;
use etfc::graph::Graph;
use etfc::model::{LpvModel, UnicycleParams};
use etfc::synthesis::check::min_eigenvalues;
use etfc::synthesis::{
    recheck, recheck_at, recheck_synthesis, synthesize, Certificate, Design, Synthesis, CERT_TOL,
};
use etfc::verify::{verify, VerifyOptions};
use etfc::Error;
use nalgebra::{DMatrix, DVector};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

/// One row of the report.
struct Row {
    case: String,
    outcome: String,
    gamma: f64,
    gamma_min: f64,
    lmi_eig: f64,
    s_eig: f64,
    rho: f64,
    agree: f64,
    verify: String,
    seconds: f64,
}

fn unicycle(f: impl FnOnce(&mut UnicycleParams)) -> LpvModel {
    let mut p = UnicycleParams::default();
    f(&mut p);
    LpvModel::unicycle(&p).expect("a valid unicycle")
}

/// The model with every `B_u` multiplied by `s`.
fn scale_input(m: &LpvModel, s: f64) -> LpvModel {
    let mut v = m.vertices.clone();
    for x in &mut v {
        x.bu *= s;
    }
    LpvModel::from_vertices(
        m.ts,
        m.theta_min.clone(),
        m.theta_max.clone(),
        v,
        m.c_theta.clone(),
        m.heading_rate.clone(),
    )
    .unwrap()
}

/// The model with every `C_y` multiplied by `s` (outputs in other units).
fn scale_output(m: &LpvModel, s: f64) -> LpvModel {
    let mut v = m.vertices.clone();
    for x in &mut v {
        x.cy *= s;
    }
    LpvModel::from_vertices(
        m.ts,
        m.theta_min.clone(),
        m.theta_max.clone(),
        v,
        m.c_theta.clone(),
        m.heading_rate.clone(),
    )
    .unwrap()
}

/// The same agent in state coordinates `x' = s·x`: `A' = A`, `B' = sB`,
/// `C_y' = C_y/s`, `C_θ' = C_θ/s`, `c_φ' = c_φ/s`.
fn scale_state(m: &LpvModel, s: f64) -> LpvModel {
    let mut v = m.vertices.clone();
    for x in &mut v {
        x.bu *= s;
        x.bw *= s;
        x.cy /= s;
    }
    LpvModel::from_vertices(
        m.ts,
        m.theta_min.clone(),
        m.theta_max.clone(),
        v,
        &m.c_theta / s,
        m.heading_rate.as_ref().map(|c| c / s),
    )
    .unwrap()
}

fn design(f: impl FnOnce(&mut Design)) -> Design {
    let mut d = Design::default();
    f(&mut d);
    d
}

/// What a case is expected to do.
#[derive(Clone, Copy, PartialEq)]
enum Expect {
    /// Either outcome is honest.
    Either,
    /// Must be refused (theory says infeasible).
    Err,
}

/// The result of `verify`'s gains-only certificate item.
#[derive(Clone)]
struct VerifyItem {
    passed: bool,
    gamma: f64,
    detail: String,
}

/// Checks one `Ok` answer thoroughly (everything but `verify`'s gains-only item,
/// which is returned): a list of problems, empty when honest.
fn check_ok(
    case: &str,
    model: &LpvModel,
    graph: &Graph,
    d: &Design,
    s: &Synthesis,
) -> (Vec<String>, Option<VerifyItem>) {
    let mut p = Vec::new();
    let mut fail = |m: String| p.push(format!("{case}: {m}"));
    if !s.check.passed {
        fail(format!("Ok with a failing check: {:?}", s.check.failures));
    }
    if !(s.gamma.is_finite() && s.gamma > 0.0) {
        fail(format!("γ = {}", s.gamma));
    }
    if (s.gains.gamma - s.gamma).abs() > 1e-12 * s.gamma || s.gains.sigma != d.sigma {
        fail(format!(
            "the gains carry γ = {}, σ = {} (synthesis γ = {}, σ = {})",
            s.gains.gamma, s.gains.sigma, s.gamma, d.sigma
        ));
    }
    // `recheck_synthesis` rebuilds the problem the answer was checked against
    // (at the decay rate it records); the design-only `recheck` must agree
    // whenever that rate is the design's.
    if s.decay_rate == d.effective_decay_rate() {
        match recheck(model, graph, d, &s.gains, Some(&s.certificate)) {
            Err(e) => fail(format!("recheck refused its own answer: {e}")),
            Ok(rc) if !rc.passed => fail(format!("recheck fails: {:?}", rc.failures)),
            Ok(_) => {}
        }
    }
    match recheck_synthesis(model, graph, d, s) {
        Err(e) => fail(format!("recheck_synthesis refused its own answer: {e}")),
        Ok(rc) => {
            if !rc.passed {
                fail(format!("recheck fails: {:?}", rc.failures));
            }
            if !(rc.min_lmi_scaled_eigenvalue > CERT_TOL) {
                fail(format!(
                    "smallest scaled LMI eigenvalue {:e} ≤ CERT_TOL",
                    rc.min_lmi_scaled_eigenvalue
                ));
            }
            if !(rc.s_min_eigenvalue > 0.0) {
                fail(format!(
                    "S is not positive definite: {:e}",
                    rc.s_min_eigenvalue
                ));
            }
            if !(rc.spectral_radius < 1.0) {
                fail(format!("spectral radius {}", rc.spectral_radius));
            }
            if let Some(r) = s.decay_rate {
                // The decay-rate LMI certifies ρ ≤ r.
                if rc.spectral_radius > r * (1.0 + 1e-9) {
                    fail(format!(
                        "spectral radius {} above the certified decay rate {r}",
                        rc.spectral_radius
                    ));
                }
            }
        }
    }
    // The gains file carries the same, re-checkable certificate.
    let text = s.gains.to_json(Some(&s.certificate), None);
    match Gains::from_json(&text) {
        Err(e) => fail(format!("its own gains file does not parse: {e}")),
        Ok((g2, c2)) => match recheck_at(
            model,
            graph,
            d,
            s.decay_rate,
            &g2,
            c2.as_ref(),
            s.agreement_q.as_ref(),
        ) {
            Ok(rc) if rc.passed => {}
            Ok(rc) => fail(format!(
                "recheck after the file round trip: {:?}",
                rc.failures
            )),
            Err(e) => fail(format!("recheck after the file round trip: {e}")),
        },
    }
    // verify knows nothing of the synthesis.
    let opts = VerifyOptions {
        hinf_grid: 256,
        l2_runs: 1,
        l2_steps: 400,
        ..VerifyOptions::default()
    };
    let mut item = None;
    match verify(model, graph, d, &s.gains, Some(&s.certificate), &opts) {
        Err(e) => fail(format!("verify refused the answer: {e}")),
        Ok(v) => {
            if let Some(c) = v.items.iter().find(|i| i.name == "synthesis certificate") {
                if !c.passed {
                    fail(format!("verify: synthesis certificate fails: {}", c.detail));
                }
            }
            match v.items.iter().find(|i| i.name == "gains-only certificate") {
                None => fail("verify has no gains-only certificate item".into()),
                Some(i) => {
                    if i.passed && i.value > s.gamma * (1.0 + 1e-6) {
                        fail(format!(
                            "verify certifies γ = {} above the synthesis' γ = {}",
                            i.value, s.gamma
                        ));
                    }
                    item = Some(VerifyItem {
                        passed: i.passed,
                        gamma: i.value,
                        detail: i.detail.clone(),
                    });
                }
            }
        }
    }
    (p, item)
}

/// One case's outcome.
struct Outcome {
    row: Row,
    problems: Vec<String>,
    synth: Option<Synthesis>,
    /// `Some((status, message))` for an `Error::Synthesis`.
    error: Option<(String, String)>,
    verify: Option<VerifyItem>,
}

/// Runs one case (panics caught) and checks it.
fn run_case(case: &str, model: &LpvModel, graph: &Graph, d: &Design, expect: Expect) -> Outcome {
    let started = Instant::now();
    let out = catch_unwind(AssertUnwindSafe(|| synthesize(model, graph, d)));
    let mut o = Outcome {
        row: Row {
            case: case.into(),
            outcome: String::new(),
            gamma: f64::NAN,
            gamma_min: f64::NAN,
            lmi_eig: f64::NAN,
            s_eig: f64::NAN,
            rho: f64::NAN,
            agree: f64::NAN,
            verify: String::new(),
            seconds: 0.0,
        },
        problems: Vec::new(),
        synth: None,
        error: None,
        verify: None,
    };
    match out {
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            o.row.outcome = "PANIC".into();
            o.problems
                .push(format!("{case}: synthesize panicked: {msg}"));
        }
        Ok(Ok(s)) => {
            o.row.outcome = "ok".into();
            o.row.gamma = s.gamma;
            o.row.gamma_min = s.gamma_min.unwrap_or(f64::NAN);
            o.row.lmi_eig = s.check.min_lmi_scaled_eigenvalue;
            o.row.s_eig = s.check.s_min_eigenvalue;
            o.row.rho = s.check.spectral_radius;
            o.row.agree = s.check.agreement_radius;
            match catch_unwind(AssertUnwindSafe(|| check_ok(case, model, graph, d, &s))) {
                Ok((p, v)) => {
                    o.problems.extend(p);
                    if let Some(v) = &v {
                        o.row.verify =
                            format!("{} {:.5}", if v.passed { "PASS" } else { "FAIL" }, v.gamma);
                    }
                    o.verify = v;
                }
                Err(_) => o
                    .problems
                    .push(format!("{case}: checking the answer panicked")),
            }
            if expect == Expect::Err {
                o.problems.push(format!(
                    "{case}: returned a controller (γ = {}) where theory says infeasible",
                    s.gamma
                ));
            }
            o.synth = Some(s);
        }
        Ok(Err(Error::Synthesis { failure, message })) => {
            let status = failure.status().to_string();
            o.row.outcome = format!("Err({status})");
            if status.trim().is_empty() || message.trim().len() < 20 {
                o.problems.push(format!(
                    "{case}: an uninformative error: status `{status}`, message `{message}`"
                ));
            }
            eprintln!("  {case}: {status}: {message}");
            o.error = Some((status, message));
        }
        Ok(Err(e)) => {
            o.row.outcome = "wrong error".into();
            o.problems
                .push(format!("{case}: not an Error::Synthesis: {e:?}"));
        }
    }
    o.row.seconds = started.elapsed().as_secs_f64();
    o
}

fn print_table(title: &str, rows: &[&Row]) {
    eprintln!("\n{title}");
    eprintln!(
        "{:<34} {:<22} {:>8} {:>8} {:>9} {:>9} {:>8} {:>8} {:<14} {:>5}",
        "case", "outcome", "γ", "γ_min", "LMI eig", "S eig", "ρ", "ρ agree", "verify γ", "s"
    );
    for r in rows {
        eprintln!(
            "{:<34} {:<22} {:>8.5} {:>8.5} {:>9.2e} {:>9.2e} {:>8.6} {:>8.6} {:<14} {:>5.2}",
            r.case,
            r.outcome,
            r.gamma,
            r.gamma_min,
            r.lmi_eig,
            r.s_eig,
            r.rho,
            r.agree,
            r.verify,
            r.seconds
        );
    }
}

fn finish(title: &str, outcomes: &[Outcome]) {
    print_table(title, &outcomes.iter().map(|o| &o.row).collect::<Vec<_>>());
    let problems: Vec<&String> = outcomes.iter().flat_map(|o| &o.problems).collect();
    assert!(
        problems.is_empty(),
        "{} problem(s):\n{}",
        problems.len(),
        problems
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
}

// ───────────────────────────────── the cases ─────────────────────────────────

fn ill_conditioned_cases() -> Vec<(&'static str, LpvModel)> {
    let plain = simple_agent();
    vec![
        ("paper unicycle", paper_model()),
        ("unicycle, handle d = 1e-3", unicycle(|p| p.handle = 1e-3)),
        ("unicycle, mass m = 1e4", unicycle(|p| p.mass = 1e4)),
        ("unicycle, inertia I = 1e-4", unicycle(|p| p.inertia = 1e-4)),
        ("unicycle, C_y × 1e-6", scale_output(&paper_model(), 1e-6)),
        ("unicycle, C_y × 1e6", scale_output(&paper_model(), 1e6)),
        ("plain agent", plain.clone()),
        ("plain agent, B_u × 1e-6", scale_input(&plain, 1e-6)),
        ("plain agent, B_u × 1e6", scale_input(&plain, 1e6)),
        ("plain agent, x' = 1e-6·x", scale_state(&plain, 1e-6)),
        ("plain agent, x' = 1e-3·x", scale_state(&plain, 1e-3)),
        ("plain agent, x' = 1e3·x", scale_state(&plain, 1e3)),
        ("plain agent, x' = 1e6·x", scale_state(&plain, 1e6)),
    ]
}

fn limit_cases() -> Vec<(&'static str, Design, Expect)> {
    vec![
        (
            "σ = 0.999/λN² = 0.999/9",
            design(|d| d.sigma = 0.999 / 9.0),
            Expect::Either,
        ),
        (
            "σ = 1.001/λN² = 1.001/9",
            design(|d| d.sigma = 1.001 / 9.0),
            Expect::Err,
        ),
        (
            "σ = 1/λN² exactly",
            design(|d| d.sigma = 1.0 / 9.0),
            Expect::Err,
        ),
        ("σ = 0.9/9", design(|d| d.sigma = 0.9 / 9.0), Expect::Either),
        (
            "decay rate r = 0.9999",
            design(|d| d.decay_rate = Some(0.9999)),
            Expect::Either,
        ),
        (
            "decay rate r = 0.5",
            design(|d| d.decay_rate = Some(0.5)),
            Expect::Either,
        ),
        (
            "σ = 0.999/9, r = 0.9999",
            design(|d| {
                d.sigma = 0.999 / 9.0;
                d.decay_rate = Some(0.9999)
            }),
            Expect::Either,
        ),
        ("backoff δ = 0", design(|d| d.backoff = 0.0), Expect::Either),
    ]
}

fn run_ill_conditioned() -> Vec<Outcome> {
    let graph = Graph::complete(3).unwrap();
    let d = Design::default();
    ill_conditioned_cases()
        .iter()
        .map(|(case, model)| run_case(case, model, &graph, &d, Expect::Either))
        .collect()
}

fn run_limits() -> Vec<Outcome> {
    let graph = Graph::complete(3).unwrap();
    assert_eq!(graph.lambda2_lambda_n().unwrap(), (3.0, 3.0));
    let model = paper_model();
    limit_cases()
        .iter()
        .map(|(case, d, expect)| run_case(case, &model, &graph, d, *expect))
        .collect()
}

#[test]
fn ill_conditioned_models_are_certified_or_refused() {
    finish(
        "ill-conditioned models (paper design, complete graph N = 3)",
        &run_ill_conditioned(),
    );
}

#[test]
fn sigma_at_the_feasibility_limit_and_extreme_decay_rates() {
    finish(
        "σ at 1/λN², decay rates (paper unicycle, complete graph N = 3)",
        &run_limits(),
    );
}

// ──────────────── equivalent models: a certificate maps exactly ────────────────

/// Maps a synthesis of agent (A, B_u, C_y) to the same agent in coordinates
/// `x' = sx·x`, `u' = su·u`: with `T = diag(sx·I, I, I)` on ψ = (x, ζ, z̃) and
/// `T1 = diag(sx·I, I)`, `S' = T S T`, `G1' = T1 G1 T1`, `G2' = G2`,
/// `K1' = su·K1 T1`, so every LMI becomes `diag(T, I, I, T, I, I)·LMI·(…)`, a
/// congruence, and the Jacobi-scaled eigenvalues of the check are unchanged.
/// Gains: `F_x' = su·F_x/sx`, `F_ζ' = su·F_ζ`.
fn map_solution(s: &Synthesis, nx: usize, ny: usize, sx: f64, su: f64) -> (Gains, Certificate) {
    let t = DMatrix::from_diagonal(&DVector::from_fn(nx + 2 * ny, |i, _| {
        if i < nx {
            sx
        } else {
            1.0
        }
    }));
    let t1 = t.view((0, 0), (nx + ny, nx + ny)).into_owned();
    let c = &s.certificate;
    let cert = Certificate {
        s: &t * &c.s * &t,
        g1: c.g1.iter().map(|g| &t1 * g * &t1).collect(),
        g2: c.g2.clone(),
        k1: c.k1.iter().map(|k| k * &t1 * su).collect(),
        t: c.t,
    };
    let mut gains = s.gains.clone();
    for v in &mut gains.vertices {
        v.fx *= su / sx;
        v.fzeta *= su;
    }
    (gains, cert)
}

/// The scaled models of `ill_conditioned_cases` that are equivalent to an
/// unscaled one: (case, scaled model, unscaled model, sx, su).
fn equivalent_cases() -> Vec<(String, LpvModel, LpvModel, f64, f64)> {
    let plain = simple_agent();
    let paper = paper_model();
    let mut v = Vec::new();
    for s in [1e-6, 1e-3, 1e3, 1e6] {
        v.push((
            format!("plain agent, x' = {s:e}·x"),
            scale_state(&plain, s),
            plain.clone(),
            s,
            1.0,
        ));
    }
    for s in [1e-6, 1e6] {
        // B_u' = s·B_u: u' = u/s.
        v.push((
            format!("plain agent, B_u × {s:e}"),
            scale_input(&plain, s),
            plain.clone(),
            1.0,
            1.0 / s,
        ));
        // C_y' = s·C_y: x' = x/s, u' = u/s (B_w and C_θ do not enter the LMI
        // with f = r; the heading does not either).
        v.push((
            format!("unicycle, C_y × {s:e}"),
            scale_output(&paper, s),
            paper.clone(),
            1.0 / s,
            1.0 / s,
        ));
    }
    v
}

/// The mapped certificate of the unscaled answer proves every scaled model here
/// feasible: its Jacobi-scaled LMI eigenvalues (invariant under the congruence)
/// and S's are > CERT_TOL, and the closed loops are stable. By Sylvester's law of
/// inertia a positive scaled eigenvalue proves the raw matrix positive definite.
#[test]
fn equivalent_models_have_the_mapped_certificate() {
    let graph = Graph::complete(3).unwrap();
    let d = Design::default();
    for (case, scaled, base, sx, su) in equivalent_cases() {
        let s = synthesize(&base, &graph, &d).unwrap();
        let (gains, cert) = map_solution(&s, base.nx(), base.ny(), sx, su);
        let rc = recheck(&scaled, &graph, &d, &gains, Some(&cert)).unwrap();
        let s_scaled = min_eigenvalues(&cert.s).1;
        eprintln!(
            "{case}: mapped certificate: smallest scaled LMI eigenvalue {:.3e} (unscaled model \
             {:.3e}), raw {:.3e}, S scaled {s_scaled:.3e}, ρ = {:.6}, check {}",
            rc.min_lmi_scaled_eigenvalue,
            s.check.min_lmi_scaled_eigenvalue,
            rc.min_lmi_eigenvalue,
            rc.spectral_radius,
            if rc.passed { "passed" } else { "FAILED" }
        );
        assert!(
            rc.min_lmi_scaled_eigenvalue > CERT_TOL,
            "{case}: {:?}",
            rc.failures
        );
        assert!(s_scaled > CERT_TOL, "{case}: S");
        assert!(
            rc.spectral_radius < 1.0,
            "{case}: ρ = {}",
            rc.spectral_radius
        );
        let rel = (rc.min_lmi_scaled_eigenvalue - s.check.min_lmi_scaled_eigenvalue).abs()
            / s.check.min_lmi_scaled_eigenvalue;
        assert!(rel < 1e-3, "{case}: scaled eigenvalue changed by {rel:e}");
    }
}

// ─────────────────────────── formerly known bugs ───────────────────────────

/// `synthesize` must not claim "the LMI has no solution" for a model that is
/// feasible (shown by the mapped certificate above).
#[test]
fn no_false_infeasibility_claims_on_equivalent_models() {
    let graph = Graph::complete(3).unwrap();
    let d = Design::default();
    let mut wrong = Vec::new();
    for (case, scaled, _, _, _) in equivalent_cases() {
        if let Err(Error::Synthesis { failure, message }) = synthesize(&scaled, &graph, &d) {
            let status = failure.status();
            eprintln!("{case}: {status}: {message}");
            if status == "infeasible" {
                wrong.push(format!("{case}: {message}"));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "false infeasibility claims:\n{}",
        wrong.join("\n")
    );
}

/// σ·λN² ≥ 1 makes the LMI infeasible for any gains (the library says so in
/// `etfc check` and in its infeasibility message); the error must say so.
/// (Before commit ca49c1d this returned `solver-failure`, "Clarabel stopped with
/// status NumericalError … try a decay rate closer to 1 or rescale the model".)
#[test]
fn sigma_above_the_limit_is_reported_as_infeasible() {
    let graph = Graph::complete(3).unwrap();
    for sigma in [1.001 / 9.0, 1.0 / 9.0, 0.2, 1.0] {
        let d = design(|d| d.sigma = sigma);
        match synthesize(&paper_model(), &graph, &d) {
            Err(Error::Synthesis { failure, message }) => {
                let status = failure.status();
                assert_eq!(status, "infeasible", "σ = {sigma}: {message}");
                assert!(message.contains("σ·λN²"), "σ = {sigma}: {message}");
            }
            other => panic!("σ = {sigma}: {:?}", other.map(|s| s.gamma)),
        }
    }
}

/// Gains that `synthesize` certified (and whose certificate `verify` itself
/// re-checks as passing) must pass `verify`'s gains-only certificate. (This failed
/// when `gains_certificate` trusted one Clarabel solve at one fixed back-off, in
/// raw coordinates: for decay rate r = 0.9999 the barrier's Newton system was
/// singular — a slow (ρ = 0.99963), weakly reachable closed-loop mode lets `P`
/// grow to ~4·10⁶ along it at no cost in t (its smallest eigenvalues are ~4·10⁻⁶)
/// while LMI eigenvalues near the optimum are ~10⁻¹³ — and Clarabel stopped with
/// `InsufficientProgress`, reported as "the analysis LMI has no solution"; for the
/// plain agent with x' = 1e−3·x the barrier's iterate sat on the boundary (scaled
/// eigenvalue ~10⁻¹¹) and Clarabel's max-margin point, its margin absolute in
/// units spanning 10⁻⁶…10⁶, violated the LMI. Now the solvers work in
/// Gramian-scaled coordinates with a bound on the scaled `P`, the analytic center
/// is a further candidate, and the back-off grows if nothing passes.)
#[test]
fn verify_passes_the_gains_only_certificate_of_every_certified_answer() {
    let mut outcomes = run_ill_conditioned();
    outcomes.extend(run_limits());
    let mut fails = Vec::new();
    for o in &outcomes {
        if let Some(v) = &o.verify {
            if !v.passed {
                fails.push(format!("{}: {}", o.row.case, v.detail));
            }
        }
    }
    print_table(
        "all cases",
        &outcomes.iter().map(|o| &o.row).collect::<Vec<_>>(),
    );
    assert!(fails.is_empty(), "{}", fails.join("\n"));
}

/// A change of units (states or inputs) is a congruence of the LMI: when both
/// the scaled and the unscaled model are solved, γ and the (mapped) gains agree.
/// (Refusals are honest and checked above; false infeasibility claims are the
/// ignored test above.) With Clarabel's γ_min(r) before commit ca49c1d, B_u × 1e-6
/// gave γ 3.5 % and x' = 1e3·x 10 % higher than the unscaled model.
#[test]
fn the_centered_answer_does_not_depend_on_units() {
    let graph = Graph::complete(3).unwrap();
    let d = Design::default();
    let (mut diffs, mut compared) = (Vec::new(), 0);
    for (case, scaled, base, sx, su) in equivalent_cases() {
        let b = synthesize(&base, &graph, &d).unwrap();
        let Ok(s) = synthesize(&scaled, &graph, &d) else {
            eprintln!("{case}: refused (not compared)");
            continue;
        };
        // The equivariance is the analytic center's at the same decay rate: a
        // fallback step (another rate, bounds, another objective) is another
        // design, honest when its check passes (tested above), not comparable.
        if s.step.step != b.step.step || s.decay_rate != b.decay_rate {
            eprintln!(
                "{case}: answered by step {} at r = {:?}, the base by {} at r = {:?} (not \
                 compared)",
                s.step.step.name(),
                s.decay_rate,
                b.step.step.name(),
                b.decay_rate
            );
            continue;
        }
        compared += 1;
        let (mapped, _) = map_solution(&b, base.nx(), base.ny(), sx, su);
        let rel = (s.gamma - b.gamma).abs() / b.gamma;
        let mut worst = 0.0f64;
        for (x, y) in s.gains.vertices.iter().zip(&mapped.vertices) {
            let scale = y.fx.amax().max(y.fzeta.amax());
            worst = worst
                .max((&x.fx - &y.fx).amax() / scale)
                .max((&x.fzeta - &y.fzeta).amax() / scale);
        }
        eprintln!(
            "{case}: γ {} vs {} (relative {rel:.1e}), gains {worst:.1e}",
            s.gamma, b.gamma
        );
        if rel > 1e-6 || worst > 1e-6 {
            diffs.push(format!(
                "{case}: γ relative {rel:.1e}, gains relative {worst:.1e}"
            ));
        }
    }
    assert!(compared >= 3, "only {compared} scaled models were solved");
    assert!(diffs.is_empty(), "{}", diffs.join("\n"));
}

/// The independent check should accept a valid certificate however the model is
/// scaled: the Jacobi-scaled eigenvalue is what certifies positivity (check.rs).
#[test]
fn check_accepts_a_valid_certificate_at_any_scale() {
    let graph = Graph::complete(3).unwrap();
    let d = Design::default();
    let mut rejected = Vec::new();
    for (case, scaled, base, sx, su) in equivalent_cases() {
        let s = synthesize(&base, &graph, &d).unwrap();
        let (gains, cert) = map_solution(&s, base.nx(), base.ny(), sx, su);
        let rc = recheck(&scaled, &graph, &d, &gains, Some(&cert)).unwrap();
        if !rc.passed {
            rejected.push(format!("{case}: {:?}", rc.failures));
        }
    }
    assert!(rejected.is_empty(), "{}", rejected.join("\n"));
}
