//! A campaign of seeded random LPV agents (issue 18): the default `synthesize`
//! must certify whenever the paper's LMI is feasible, and say why not otherwise.
//!
//! The generator draws `nx ≤ 6`, `nu, ny ≤ 3`, `nθ ≤ 2`, vertex and affine form,
//! `A(θ) = I + Ts·(random)`, some models badly scaled (states × 1e−6, or
//! `C_y` × 1e6), on ring, complete and random-regular graphs. For each model an
//! independent feasibility decision is made on the plain LMI (r = 1): the
//! barrier method's phase I (a strictly feasible point, or a dual proof) and
//! Clarabel's max-margin solve; they must not contradict each other. Then:
//! - where the LMI is feasible, the default `synthesize` certifies ≥ 99 % and
//!   every design passes `etfc::verify::verify` (fewer ℓ2 runs than the CLI);
//! - where it is infeasible, the error carries the proof (a typed
//!   `SynthesisFailure::Infeasible`, or the PBH input error naming the vertex).
//!
//! Run with `cargo test --release -p etfc --test it -- campaign:: --nocapture` to
//! see the success rate (200 models in parallel, `nx = 2` and every tenth with
//! `nx ≤ 6`, the independent decision only where the design fails); `-- --ignored --nocapture
//! campaign::random_agents_larger_campaign` runs the sequential variant (1000
//! models, every one decided independently) that prints the median, 95th
//! percentile and maximum time per model (`ETFC_CAMPAIGN_N`,
//! `ETFC_CAMPAIGN_FIRST` select the seeds, `ETFC_CAMPAIGN_VERBOSE` prints each,
//! `ETFC_CAMPAIGN_TIME_LIMIT` sets `Design::time_limit` in seconds,
//! `ETFC_CAMPAIGN_WORK_BUDGET` sets `Design::work_budget`).

use etfc::gains::Gains;
use etfc::graph::Graph;
use etfc::model::{LpvModel, VertexMatrices};
use etfc::synthesis::solver::conic::{self, ConicObjective, ConicProblem};
use etfc::synthesis::solver::farkas;
use etfc::synthesis::solver::{barrier, BARRIER_TOL};
use etfc::synthesis::{
    recheck_at, recheck_synthesis, synthesize, Design, InfeasibilityProof, Limit, LmiProblem,
    Synthesis, SynthesisFailure,
};
use etfc::verify::{verify, VerifyOptions};
use etfc::Error;
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::time::Instant;

/// SplitMix64: a tiny seeded generator (the test's own, so that the models do
/// not change when the library's generators do).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [−1, 1).
    fn sym(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn mat(&mut self, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| scale * self.sym())
    }
}

/// How a model is (badly) scaled.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scale {
    Plain,
    /// `x' = 1e−6·x`: `B_u × 1e−6`, `C_y × 1e6`.
    States,
    /// `C_y × 1e6` (outputs in other units).
    Outputs,
}

struct Case {
    name: String,
    model: LpvModel,
    graph: Graph,
    /// The LMI's (model vertex, gain vertex) pairs: `2^nθ`, or `4^nθ` when
    /// `B_u` varies (docs/synthesis.md §1b); each is imposed at λ2 and λN.
    vertex_pairs: usize,
}

fn scale_vertex(v: &mut VertexMatrices, s: Scale) {
    match s {
        Scale::Plain => {}
        Scale::States => {
            v.bu *= 1e-6;
            v.bw *= 1e-6;
            v.cy *= 1e6;
        }
        Scale::Outputs => v.cy *= 1e6,
    }
}

/// The sampling time of every generated agent.
fn ts_const() -> f64 {
    0.05
}

fn case(seed: u64) -> Case {
    case_sized(seed, 6)
}

/// The model of `seed` with `2 ≤ nx ≤ max_nx` (`max_nx = 6`: [`case`]).
fn case_sized(seed: u64, max_nx: u64) -> Case {
    let mut g = Rng(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5EED);
    let nx = 2 + g.below(max_nx - 1) as usize;
    let nu = 1 + g.below(3) as usize;
    // Mostly what a user brings: no more outputs than inputs (else the PBH test
    // of the integral action rejects the model), and one B_u for every vertex
    // (as in the paper); some of each other kind stay in.
    let ny = if g.below(6) == 0 {
        1 + g.below(3) as usize
    } else {
        1 + g.below(nu as u64) as usize
    };
    let nth = 1 + g.below(2) as usize;
    let affine = g.below(2) == 0;
    let varying_bu = g.below(3) == 0;
    let bu_var = if varying_bu { 0.2 * ts_const() } else { 0.0 };
    let scale = match g.below(6) {
        0 => Scale::States,
        1 => Scale::Outputs,
        _ => Scale::Plain,
    };
    let ts = ts_const();
    let theta_min = vec![-1.0; nth];
    let theta_max = vec![1.0; nth];
    let c_theta = DMatrix::from_fn(nth, nx, |i, j| if i == j { 1.0 } else { 0.0 });
    let a0 = DMatrix::identity(nx, nx) + g.mat(nx, nx, ts);
    let b0 = g.mat(nx, nu, ts);
    let c0 = g.mat(ny, nx, 1.0);
    let model = if affine {
        let mut terms = vec![VertexMatrices {
            a: a0,
            bu: b0,
            bw: DMatrix::identity(nx, nx) * ts,
            cy: c0,
        }];
        for _ in 0..nth {
            terms.push(VertexMatrices {
                a: g.mat(nx, nx, 0.3 * ts),
                bu: g.mat(nx, nu, bu_var),
                bw: DMatrix::zeros(nx, nx),
                cy: g.mat(ny, nx, 0.1),
            });
        }
        for t in &mut terms {
            scale_vertex(t, scale);
        }
        LpvModel::from_affine(ts, theta_min, theta_max, terms, c_theta, None)
    } else {
        let verts = (0..1usize << nth)
            .map(|_| {
                let mut v = VertexMatrices {
                    a: &a0 + g.mat(nx, nx, 0.3 * ts),
                    bu: &b0 + g.mat(nx, nu, bu_var),
                    bw: DMatrix::identity(nx, nx) * ts,
                    cy: &c0 + g.mat(ny, nx, 0.1),
                };
                scale_vertex(&mut v, scale);
                v
            })
            .collect();
        LpvModel::from_vertices(ts, theta_min, theta_max, verts, c_theta, None)
    }
    .expect("a valid random model");
    let (graph, gname) = match g.below(3) {
        0 => {
            let n = 4 + g.below(3) as usize;
            (Graph::ring(n), format!("ring({n})"))
        }
        1 => {
            let n = 3 + g.below(3) as usize;
            (Graph::complete(n), format!("complete({n})"))
        }
        _ => (
            Graph::random_regular(8, 3, seed),
            "random-regular(8, 3)".into(),
        ),
    };
    Case {
        name: format!(
            "seed {seed}: nx {nx} nu {nu} ny {ny} nθ {nth} {}{} {scale:?} on {gname}",
            if affine { "affine" } else { "vertex" },
            if varying_bu { " varying-B_u" } else { "" }
        ),
        model,
        graph: graph.expect("a valid graph"),
        vertex_pairs: if varying_bu { 1 << (2 * nth) } else { 1 << nth },
    }
}

/// The independent decision on the plain LMI (r = 1): `Some(true)` feasible,
/// `Some(false)` proven infeasible, `None` undecided.
fn decide(c: &Case, d: &Design) -> (Option<bool>, String) {
    let (l2, ln) = c.graph.lambda2_lambda_n().unwrap();
    if d.sigma * ln * ln >= 1.0 {
        return (Some(false), "σ·λN² ≥ 1".into());
    }
    // The PBH tests are a proof: not stabilizable from B_u, or the integral
    // action cannot settle the outputs, means no gains satisfy the LMI.
    if let Err(e) = c.model.check_stabilizable() {
        return (Some(false), format!("PBH: {e}"));
    }
    // Feasibility does not change under the state and output scaling of
    // `Balancing` (a congruence of every block), and the solvers need O(1) data.
    let balanced = etfc::synthesis::Balancing::of(&c.model).map(|b| b.apply(&c.model));
    let p = LmiProblem::new(
        balanced.as_ref().unwrap_or(&c.model),
        &[l2, ln],
        d.sigma,
        d.alpha_z,
        d.beta_z,
        d.include_disturbance,
        None,
    );
    let blocks = p.blocks();
    let phase1 = match barrier::feasible_point(&blocks, p.n_vars(), p.t_index(), BARRIER_TOL) {
        // Unbounded directions: the variable-box retry (a point only).
        Err(
            barrier::BarrierError::Singular
            | barrier::BarrierError::Stalled(_)
            | barrier::BarrierError::Excluded { .. },
        ) => barrier::feasible_point_in_box(
            &blocks,
            p.n_vars(),
            p.t_index(),
            BARRIER_TOL,
            barrier::MAX_NEWTON,
            barrier::BOX_BOUND,
        ),
        r => r,
    };
    let cl = conic::solve(&ConicProblem {
        n_vars: p.n_vars(),
        blocks: &blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::MaxMargin,
    })
    .expect("Clarabel accepts the data");
    let cl_feasible = cl.solved
        && cl.margin_value > 0.0
        && etfc::synthesis::solver::center::strictly_feasible(&blocks, &cl.x).is_ok();
    // Clarabel's dual as a Farkas certificate (projected onto the dual
    // equalities where needed), checked independently.
    let t_farkas = Instant::now();
    let directions = p.recession_directions();
    let farkas = farkas::from_max_margin_on_face(&blocks, p.n_vars(), &cl, &directions);
    let farkas_seconds = t_farkas.elapsed().as_secs_f64();
    let farkas_proof = farkas.is_some_and(|f| f.passed);
    if phase1.is_ok() || cl_feasible {
        // A strictly feasible point exists: no certificate may pass, whatever
        // Clarabel's margin (the mathematics forbids it).
        let p_mm = farkas::max_margin_problem(&blocks, p.n_vars());
        let duals = farkas::block_duals(&p_mm, &cl);
        let chk = farkas::certify_on_face(&blocks, p.n_vars(), &duals, &directions, 1.0);
        assert!(
            !chk.passed,
            "{}: a Farkas certificate passed on a feasible LMI: {}",
            c.name,
            chk.describe()
        );
    }
    let what = format!(
        "phase I {:?}, Clarabel {} (margin {:.2e}){}",
        phase1.as_ref().map(|_| "point").map_err(|e| e.to_string()),
        cl.status,
        cl.margin_value,
        farkas.map_or(String::new(), |f| format!(
            ", Farkas radius {:.2e}{} in {:.3} s",
            f.radius,
            if f.passed { " (proof)" } else { "" },
            farkas_seconds
        ))
    );
    if farkas_proof {
        assert!(
            phase1.is_err() && !cl_feasible,
            "{}: Clarabel's dual proves infeasibility, but a strictly feasible point exists",
            c.name
        );
        return (Some(false), what);
    }
    match phase1 {
        Ok(_) => (Some(true), what),
        Err(barrier::BarrierError::Infeasible) => {
            assert!(
                !cl_feasible,
                "{}: phase I proves infeasibility but Clarabel has a strictly feasible point",
                c.name
            );
            (Some(false), what)
        }
        Err(_) if cl_feasible => (Some(true), what),
        Err(_) => (None, what),
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[k]
}

/// The seeds of a campaign of `n` models: `0..n`, or what the environment says
/// (`ETFC_CAMPAIGN_N` models from `ETFC_CAMPAIGN_FIRST`, both optional), to
/// rerun a part of it.
fn seeds(n: u64) -> std::ops::Range<u64> {
    let var = |k: &str| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.trim().parse::<u64>().ok())
    };
    let first = var("ETFC_CAMPAIGN_FIRST").unwrap_or(0);
    first..first + var("ETFC_CAMPAIGN_N").unwrap_or(n)
}

/// What one model of a campaign gave.
struct CaseOutcome {
    name: String,
    /// The independent decision (None: undecided, or not made because the
    /// design certified, which proves feasibility).
    decision: Option<bool>,
    /// Whether the decision was made.
    decided: bool,
    /// Whether the decision "infeasible" is the design's proof (the
    /// independent decision left the model undecided).
    by_design_proof: bool,
    certified: Option<&'static str>,
    /// Whether the design was certified at another decay rate than the design's
    /// (a fallback step's), so that its gains file's re-check needed the
    /// recorded rate.
    other_rate: bool,
    seconds: f64,
    problems: Vec<String>,
    /// For failures: the error, and whether it carries a proof.
    error: Option<(String, bool)>,
    /// The limit that ended the synthesis, if one did ([`limit_of`]).
    limit: Option<Limit>,
}

/// Synthesizes one model and checks the answer: a design must pass its own
/// `recheck_synthesis` and `verify`; a failure on a proven-infeasible model
/// must carry its proof. With `always_decide` the independent decision is made
/// for every model (a certified design on a proven-infeasible model is a
/// problem); otherwise only for the failures (a certified design is its own
/// proof of feasibility: the check passed).
fn run_case(c: Case, d: &Design, opts: &VerifyOptions, always_decide: bool) -> CaseOutcome {
    let early = always_decide.then(|| decide(&c, d));
    let t0 = Instant::now();
    let out = synthesize(&c.model, &c.graph, d);
    let seconds = t0.elapsed().as_secs_f64();
    let mut problems = Vec::new();
    let (mut decision, mut what) = match (&early, &out) {
        (Some(e), _) => e.clone(),
        (None, Ok(_)) => (Some(true), "certified (not decided independently)".into()),
        (None, Err(_)) => decide(&c, d),
    };
    // The design's own proof where the independent decision has none (seed 100:
    // the design's phase I certificate passed its check, the decision's, in
    // other coordinates, fell short of its radius). A proof contradicting a
    // strictly feasible point is reported below.
    let mut by_design_proof = false;
    if decision.is_none() {
        if let Some(kind) = out.as_ref().err().and_then(proof_of_plain_lmi) {
            decision = Some(false);
            by_design_proof = true;
            what.push_str(&format!("; proven infeasible by the design's {kind}"));
        }
    }
    let decided = early.is_some() || out.is_err();
    if std::env::var_os("ETFC_CAMPAIGN_VERBOSE").is_some() {
        eprintln!(
            "{} [{what}] {:.0} ms: {}",
            c.name,
            1e3 * seconds,
            match &out {
                Ok(s) => format!(
                    "certified by {}, γ = {:.4} (Clarabel: {} solves, {} iterations, {:.0} ms; \
                     barrier {:.0} ms; center {} Newton steps)",
                    s.step.step.name(),
                    s.gamma,
                    s.solver.solves,
                    s.solver.iterations,
                    1e3 * s.solver.seconds,
                    1e3 * s.solver.barrier_seconds,
                    s.solver.newton_iterations
                ),
                Err(e) => format!("{e}"),
            }
        );
    }
    let mut certified = None;
    let mut error = None;
    let mut other_rate = false;
    match &out {
        Ok(s) => {
            if decided && decision == Some(false) {
                problems.push(format!("{}: certified although proven infeasible", c.name));
            }
            certified = Some(s.step.step.name());
            assert!(s.check.passed && s.gamma.is_finite());
            match recheck_synthesis(&c.model, &c.graph, d, s) {
                Ok(rc) if rc.passed => {}
                Ok(rc) => problems.push(format!(
                    "{}: recheck_synthesis refuses the answer: {:?}",
                    c.name, rc.failures
                )),
                Err(e) => problems.push(format!("{}: recheck_synthesis: {e}", c.name)),
            }
            // The gains file records the answer's decay rate, and a file read back
            // is re-checked at it (not at the design's rate, where a fallback
            // step's certificate need not hold).
            if s.decay_rate != d.effective_decay_rate() {
                other_rate = true;
            }
            let problem = gains_file_recheck(&c, d, s);
            problems.extend(problem);
            let rep = verify(&c.model, &c.graph, d, &s.gains, Some(&s.certificate), opts)
                .expect("verify runs");
            if !rep.passed {
                let failed: Vec<String> = rep
                    .items
                    .iter()
                    .filter(|i| !i.passed)
                    .map(|i| format!("{}: {}", i.name, i.detail))
                    .collect();
                problems.push(format!("{}: verify fails: {}", c.name, failed.join("; ")));
            }
        }
        Err(e) => {
            let proven = match e {
                Error::Synthesis { failure, .. } => {
                    matches!(failure, SynthesisFailure::Infeasible(_))
                }
                Error::Model(m) => m.contains("PBH") && m.contains("vertex"),
                _ => false,
            };
            if decision == Some(false) && !proven {
                problems.push(format!(
                    "{}: infeasible, but the error has no proof: {e}",
                    c.name
                ));
            }
            if proven && decision == Some(true) {
                problems.push(format!(
                    "{}: the error claims a proof of infeasibility, but the model is feasible \
                     ({what}): {e}",
                    c.name
                ));
            }
            error = Some((format!("{e} ({what})"), proven));
        }
    }
    CaseOutcome {
        name: c.name,
        decision,
        decided,
        by_design_proof,
        certified,
        other_rate,
        seconds,
        problems,
        error,
        limit: limit_of(&out),
    }
}

/// The kind of proof when `e` proves the plain LMI (`r = 1`, hence every
/// `r ≤ 1`) infeasible: a typed [`SynthesisFailure::Infeasible`] whose proof is
/// not tied to a decay rate below 1 (an LMI infeasible at `r < 1` may be
/// feasible at `r = 1`).
fn proof_of_plain_lmi(e: &Error) -> Option<&'static str> {
    let Error::Synthesis {
        failure: SynthesisFailure::Infeasible(p),
        ..
    } = e
    else {
        return None;
    };
    match p {
        InfeasibilityProof::TriggerBlock { .. }
        | InfeasibilityProof::PhaseOne { decay_rate: None }
        | InfeasibilityProof::Farkas {
            decay_rate: None, ..
        } => Some(p.kind()),
        _ => None,
    }
}

/// Writes the answer's gains file, reads it back as `--gains` does and re-checks
/// it at the decay rate the file records: it must be the answer's, and the
/// re-check must pass. `None` when it does; otherwise the problem.
fn gains_file_recheck(c: &Case, d: &Design, s: &Synthesis) -> Option<String> {
    let text = etfc::ops::gains_file(s);
    let (gains, cert) = match Gains::from_json(&text) {
        Ok(g) => g,
        Err(e) => {
            return Some(format!(
                "{}: the gains file does not read back: {e}",
                c.name
            ))
        }
    };
    let recorded = match Gains::recorded_decay_rate(&text) {
        Ok(Some(r)) => r,
        Ok(None) => return Some(format!("{}: the gains file records no decay rate", c.name)),
        Err(e) => return Some(format!("{}: the gains file's decay rate: {e}", c.name)),
    };
    if recorded != s.decay_rate {
        return Some(format!(
            "{}: the gains file records decay rate {recorded:?}, the answer {:?}",
            c.name, s.decay_rate
        ));
    }
    match recheck_at(&c.model, &c.graph, d, recorded, &gains, cert.as_ref(), None) {
        Ok(rc) if rc.passed => None,
        Ok(rc) => Some(format!(
            "{}: the gains file's re-check at r = {recorded:?} refuses it: {:?}",
            c.name, rc.failures
        )),
        Err(e) => Some(format!("{}: the gains file's re-check: {e}", c.name)),
    }
}

/// The campaign's totals, printed and asserted.
struct Totals {
    n: usize,
    feasible: usize,
    certified_feasible: usize,
    infeasible: usize,
    /// Of `infeasible`: those the design's own proof decided.
    infeasible_by_design: usize,
    undecided: usize,
}

fn summarize(outcomes: &[CaseOutcome], wall: f64) -> Totals {
    let n = outcomes.len();
    let mut t = Totals {
        n,
        feasible: 0,
        certified_feasible: 0,
        infeasible: 0,
        infeasible_by_design: 0,
        undecided: 0,
    };
    let mut steps = std::collections::BTreeMap::<&'static str, usize>::new();
    let mut problems = Vec::new();
    for o in outcomes {
        problems.extend(o.problems.iter().cloned());
        if let Some(step) = o.certified {
            *steps.entry(step).or_default() += 1;
        }
        match (o.decision, o.certified) {
            (Some(true), Some(_)) => {
                t.feasible += 1;
                t.certified_feasible += 1;
            }
            (Some(true), None) => {
                t.feasible += 1;
                eprintln!(
                    "NOT CERTIFIED {}: {}",
                    o.name,
                    o.error.as_ref().map_or("", |e| &e.0)
                );
            }
            (Some(false), _) => {
                t.infeasible += 1;
                t.infeasible_by_design += usize::from(o.by_design_proof);
            }
            (None, _) => {
                t.undecided += 1;
                eprintln!(
                    "undecided {}: {}",
                    o.name,
                    o.error.as_ref().map_or("", |e| &e.0)
                );
            }
        }
    }
    let mut times: Vec<f64> = outcomes.iter().map(|o| o.seconds).collect();
    times.sort_by(f64::total_cmp);
    let decided_all = outcomes.iter().all(|o| o.decided);
    let limits = |f: fn(&Limit) -> bool| {
        outcomes
            .iter()
            .filter(|o| o.limit.as_ref().is_some_and(f))
            .count()
    };
    println!(
        "limits that ended a synthesis: work budget {}, time {}, iterations {}",
        limits(|l| matches!(l, Limit::Work { .. })),
        limits(|l| matches!(l, Limit::Time { .. })),
        limits(|l| matches!(l, Limit::Iterations { .. } | Limit::ClarabelIterations)),
    );
    println!(
        "campaign: {n} models, {} feasible ({}), {} certified ({:.1} % of the feasible), {} proven \
         infeasible ({} by the design's own proof), {} undecided; synthesize time per model: median {:.1} ms, p95 {:.1} ms, max \
         {:.1} ms; wall {wall:.1} s; steps used: {steps:?}",
        t.feasible,
        if decided_all {
            "independent decision"
        } else {
            "certified, or decided independently when not"
        },
        t.certified_feasible,
        100.0 * t.certified_feasible as f64 / t.feasible.max(1) as f64,
        t.infeasible,
        t.infeasible_by_design,
        t.undecided,
        1e3 * percentile(&times, 0.5),
        1e3 * percentile(&times, 0.95),
        1e3 * times.last().copied().unwrap_or(f64::NAN),
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    t
}

/// The sequential campaign (times per model are not disturbed by other
/// models), with the independent decision for every model.
fn campaign(n: u64) {
    // `ETFC_CAMPAIGN_TIME_LIMIT` (seconds) replaces the default time budget.
    let d = Design {
        time_limit: std::env::var("ETFC_CAMPAIGN_TIME_LIMIT")
            .ok()
            .and_then(|v| v.trim().parse::<f64>().ok())
            .unwrap_or(etfc::synthesis::TIME_LIMIT_SECONDS),
        work_budget: work_budget(),
        ..Design::default()
    };
    let opts = verify_options();
    let t0 = Instant::now();
    let outcomes: Vec<CaseOutcome> = seeds(n)
        .map(|seed| run_case(case(seed), &d, &opts, true))
        .collect();
    let t = summarize(&outcomes, t0.elapsed().as_secs_f64());
    assert!(
        t.feasible >= t.n / 4,
        "too few feasible models to judge: {}",
        t.feasible
    );
    assert!(
        t.certified_feasible as f64 >= 0.99 * t.feasible as f64,
        "certified only {} of {} feasible models",
        t.certified_feasible,
        t.feasible
    );
}

fn verify_options() -> VerifyOptions {
    VerifyOptions {
        hinf_grid: 400,
        l2_runs: 1,
        l2_steps: 600,
        ..VerifyOptions::default()
    }
}

/// Radii of Clarabel's Farkas certificates on the plain LMI of seeds
/// `0..ETFC_CAMPAIGN_N` (diagnostic; prints only).
#[test]
#[ignore = "diagnostic: prints the Farkas radius per seed"]
fn farkas_radii() {
    for seed in seeds(40) {
        let c = case(seed);
        let d = Design::default();
        let (l2, ln) = c.graph.lambda2_lambda_n().unwrap();
        let balanced = etfc::synthesis::Balancing::of(&c.model).map(|b| b.apply(&c.model));
        let p = LmiProblem::new(
            balanced.as_ref().unwrap_or(&c.model),
            &[l2, ln],
            d.sigma,
            d.alpha_z,
            d.beta_z,
            false,
            None,
        );
        let blocks = p.blocks();
        let n = p.n_vars();
        let t0 = Instant::now();
        let out = conic::solve(&farkas::max_margin_problem(&blocks, n)).unwrap();
        let solve = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let chk = farkas::from_max_margin_on_face(&blocks, n, &out, &p.recession_directions());
        let proof = t1.elapsed().as_secs_f64();
        eprintln!(
            "{}: {} margin {:.2e}, solve {solve:.2}s, certificate {proof:.3}s: {}",
            c.name,
            out.status,
            out.margin_value,
            chk.map_or("no certificate (margin ≥ 0)".into(), |c| format!(
                "radius {:.2e}{} (c {:.2e}, ‖r‖ {:.2e}, floor {:?}, face {})",
                c.radius,
                if c.passed { " PROOF" } else { "" },
                c.dual_value,
                c.residual,
                c.range_floor,
                c.face_directions
            ))
        );
        if chk.is_some() && std::env::var("ETFC_FARKAS_FLOORS").is_ok() {
            let duals = farkas::block_duals(&farkas::max_margin_problem(&blocks, n), &out);
            let raw = farkas::check(&blocks, n, &duals, 1.0);
            eprintln!("    as given: radius {:.2e}", raw.radius);
            for floor in farkas::RANGE_FLOORS {
                let t = Instant::now();
                let z = farkas::project(&blocks, n, &duals, floor);
                let r = z.map_or("left the PSD cone".into(), |z| {
                    format!("{:.2e}", farkas::check(&blocks, n, &z, 1.0).radius)
                });
                eprintln!(
                    "    floor {floor:.0e}: radius {r} ({:.3}s)",
                    t.elapsed().as_secs_f64()
                );
            }
        }
    }
}

/// The undecided models of the CI generator (`nx = 2`, seeds from `seeds(200)`),
/// characterized: Clarabel's max-margin `m*` on the plain LMI (r = 1) with its
/// status, iterations and duality gap, the size of its primal point, and the
/// checked Farkas certificate (face, `c`, residual, radius against the bar).
/// With `ETFC_CAMPAIGN_EXPORT=<dir>` each one's blocks are written to
/// `<dir>/seed-<n>.json` (`{"n_vars", "blocks": [{"constant", "terms": [[k,
/// [[i, j, v], …]], …]}]}`, lower triangles) for an independent solver.
#[test]
#[ignore = "diagnostic: prints why each undecided model of the CI generator is undecided"]
fn undecided_characterized() {
    let d = Design::default();
    let export = std::env::var_os("ETFC_CAMPAIGN_EXPORT").map(std::path::PathBuf::from);
    for seed in seeds(CI_MODELS) {
        let c = ci_case(seed);
        if c.model.check_stabilizable().is_err() {
            continue;
        }
        let (_, ln) = c.graph.lambda2_lambda_n().unwrap();
        if d.sigma * ln * ln >= 1.0 || synthesize(&c.model, &c.graph, &d).is_ok() {
            continue;
        }
        let (decision, what) = decide(&c, &d);
        if decision.is_some() {
            continue;
        }
        let (_, blocks, n, directions) = plain_lmi_of(ci_case(seed));
        let out = conic::solve(&farkas::max_margin_problem(&blocks, n)).unwrap();
        let chk = farkas::from_max_margin_on_face(&blocks, n, &out, &directions);
        let xmax = out.x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!(
            "{}: m* = {:.3e} ({}, {} it, gap {:.1e}), max|x| = {:.1e}; {}",
            c.name,
            out.margin_value,
            out.status,
            out.iterations,
            (out.primal_objective - out.dual_objective).abs(),
            xmax,
            chk.map_or("no certificate".into(), |f| f.describe())
        );
        eprintln!("    decision: {what}");
        // Tighter Clarabel tolerances: a dual closer to the equalities.
        for tol in [1e-10, 1e-12] {
            let out = conic::solve_tol(
                &farkas::max_margin_problem(&blocks, n),
                f64::INFINITY,
                conic::MAX_ITERATIONS,
                Some(tol),
            )
            .unwrap();
            let chk = farkas::from_max_margin_on_face(&blocks, n, &out, &directions);
            eprintln!(
                "    tol {tol:.0e}: m* = {:.4e} ({}, {} it, gap {:.1e}): {}",
                out.margin_value,
                out.status,
                out.iterations,
                (out.primal_objective - out.dual_objective).abs(),
                chk.map_or("no certificate".into(), |f| format!(
                    "radius {:.2e}{} (c {:.2e}, ‖r‖ {:.2e})",
                    f.radius,
                    if f.passed { " PROOF" } else { "" },
                    f.dual_value,
                    f.residual
                ))
            );
        }
        if let Some(dir) = &export {
            let json = serde_json::json!({
                "name": c.name,
                "n_vars": n,
                "blocks": blocks.iter().map(|b| serde_json::json!({
                    "constant": etfc::gains::to_rows(&b.constant),
                    "terms": b.terms,
                })).collect::<Vec<_>>(),
            });
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(format!("seed-{seed}.json")), json.to_string()).unwrap();
        }
    }
}

/// The CI campaign: 200 models ([`ci_case`]: `nx = 2`, every tenth `nx ≤ 6`),
/// in parallel (rayon), without a time limit (so that the outcome does not
/// depend on the machine's load; the iteration limits still bound every solve),
/// the independent decision only where the design fails. Every design passes `recheck_synthesis` and
/// `verify`, every failure on a proven-infeasible model carries its proof; the
/// rates are asserted below (see the constants).
#[test]
fn random_agents_certify_whenever_the_lmi_is_feasible() {
    let d = Design {
        time_limit: f64::INFINITY,
        work_budget: work_budget(),
        ..Design::default()
    };
    let opts = verify_options();
    let t0 = Instant::now();
    let outcomes: Vec<CaseOutcome> = seeds(CI_MODELS)
        .collect::<Vec<u64>>()
        .into_par_iter()
        .map(|seed| run_case(ci_case(seed), &d, &opts, false))
        .collect();
    let t = summarize(&outcomes, t0.elapsed().as_secs_f64());
    // The gains-file round trip at a rate other than the design's was exercised.
    let other_rate = outcomes.iter().filter(|o| o.other_rate).count();
    println!("designs at another decay rate than the design's, rechecked from their gains file: {other_rate}");
    assert!(
        other_rate > 0 || seeds(CI_MODELS).end - seeds(CI_MODELS).start < CI_MODELS,
        "no design at another decay rate: the gains-file re-check at the recorded rate is untested"
    );
    assert!(
        t.feasible >= t.n / 4,
        "too few feasible models to judge: {}",
        t.feasible
    );
    assert!(
        t.certified_feasible as f64 >= CI_CERTIFIED * t.feasible as f64,
        "certified only {} of {} feasible models (needs {:.0} %)",
        t.certified_feasible,
        t.feasible,
        100.0 * CI_CERTIFIED
    );
    assert!(
        t.undecided as f64 <= CI_UNDECIDED * t.n as f64,
        "{} of {} models undecided (at most {:.0} % allowed)",
        t.undecided,
        t.n,
        100.0 * CI_UNDECIDED
    );
}

/// Seed 100 of the CI generator: phase I proves its LMI infeasible at the
/// default decay rate `r = 0.997` (in balanced coordinates), which says nothing
/// about the published LMI (`r = 1`). `synthesize` used to end there with a
/// typed `Infeasible(PhaseOne { decay_rate: Some(0.997) })` and the message "the
/// LMI has no solution"; it now runs the decay-rate search, as on the raw path,
/// and reports `r = 1` as undecided (phase I singular, Clarabel's dual short of
/// the proof radius). The campaign counts a design's proof as deciding a model
/// only when it covers `r = 1` ([`proof_of_plain_lmi`]). The independent
/// decision now proves `r = 1` infeasible (the interior Farkas certificate), so
/// seed 100 counts as proven infeasible by that route, not by the design's
/// `r = 0.997` proof.
#[test]
fn a_proof_at_the_default_rate_only_does_not_decide_the_plain_lmi() {
    let d = Design::default();
    let c = case_sized(100, CI_MAX_NX);
    // The interior Farkas certificate (farkas::interior_face_dual) now proves
    // the published LMI infeasible independently: what must not happen is that
    // the r = 0.997 proof alone is taken as that answer.
    assert_eq!(
        decide(&c, &d).0,
        Some(false),
        "{}: no longer proven infeasible at r = 1 independently",
        c.name
    );
    match synthesize(&c.model, &c.graph, &d) {
        Err(Error::Synthesis { failure, message }) => assert!(
            !matches!(
                failure,
                SynthesisFailure::Infeasible(InfeasibilityProof::PhaseOne {
                    decay_rate: Some(_)
                })
            ),
            "{}: infeasibility at r < 1 reported as the answer: {message}",
            c.name
        ),
        Err(e) => panic!("{}: {e}", c.name),
        Ok(s) => assert!(s.check.passed, "{}", c.name),
    }
    let o = run_case(c, &d, &verify_options(), false);
    assert!(o.problems.is_empty(), "{:?}", o.problems);
    assert!(!o.by_design_proof, "{}", o.name);
    // The rule: proofs for r = 1 (or independent of r) decide, others do not.
    let err = |p| Error::Synthesis {
        failure: SynthesisFailure::Infeasible(p),
        message: String::new(),
    };
    for (p, decides) in [
        (InfeasibilityProof::PhaseOne { decay_rate: None }, true),
        (
            InfeasibilityProof::PhaseOne {
                decay_rate: Some(0.997),
            },
            false,
        ),
        (
            InfeasibilityProof::TriggerBlock {
                sigma_lambda_n2: 1.5,
            },
            true,
        ),
        (
            InfeasibilityProof::Farkas {
                decay_rate: None,
                radius: 1e9,
                face_directions: 0,
            },
            true,
        ),
        (
            InfeasibilityProof::Farkas {
                decay_rate: Some(0.999),
                radius: 1e9,
                face_directions: 0,
            },
            false,
        ),
    ] {
        assert_eq!(proof_of_plain_lmi(&err(p)).is_some(), decides, "{p:?}");
    }
}

/// Closed loops of `nx = nu = ny = 3` models whose Schur iteration does not
/// converge at `ε = f64::EPSILON` were reported as "spectral radius NaN" and
/// refused (seeds 171 and 175 of the `nx ≤ 3` generator, both feasible by
/// phase I): the spectral radius is finite now and they certify.
#[test]
fn closed_loops_of_nx_nu_ny_3_have_a_finite_spectral_radius() {
    let d = Design::default();
    let opts = verify_options();
    for seed in [171, 175] {
        let o = run_case(case_sized(seed, 3), &d, &opts, false);
        assert!(o.problems.is_empty(), "{:?}", o.problems);
        assert!(
            o.certified.is_some(),
            "{}: {}",
            o.name,
            o.error.map_or(String::new(), |e| e.0)
        );
    }
}

/// The work budget of [`a_limited_outcome_does_not_depend_on_the_time_limit`]:
/// CI seed 39 reaches it in its `feasibility` step after a few seconds of CPU
/// (its raw γ_min solve uses 1.5, the feasibility step's iterations 1.5 each),
/// so the default 20-s time limit does not end the timed run first even on a
/// loaded machine. (With the former default of 60 it did, once, under a load
/// of 12 with four campaign tests at once: the chain now skips the γ_min solve
/// that used 30 of it, so reaching 60 takes longer.)
const LIMITED_BUDGET: f64 = 20.0;

/// The regression that calibrated the default work budget on the larger
/// campaign: its seed 99 (`nx 5 nu 3 ny 3 nθ 2`, varying `B_u`, 17 blocks, 455
/// variables) is feasible, and under the former default budget of 60 Clarabel's
/// γ_min fallback at r = 0.997 used it up before the `feasibility` step, whose
/// one solve (117.5 units) certifies. Now that fallback is not started (phase
/// I's checked dual excludes ‖v‖₂ < 2.6e8 there) and the default budget leaves
/// room for the certificate: it passes the campaign's checks (recheck, the
/// gains file read back, `verify`).
#[test]
fn the_default_budget_certifies_larger_seed_99() {
    let d = Design {
        time_limit: f64::INFINITY,
        ..Design::default()
    };
    let o = run_case(case(99), &d, &verify_options(), false);
    assert!(o.problems.is_empty(), "{:?}", o.problems);
    assert_eq!(
        o.certified,
        Some("feasibility"),
        "{}: {}",
        o.name,
        o.error.map_or(String::new(), |e| e.0)
    );
}

/// `Design::work_budget` of the campaigns: `ETFC_CAMPAIGN_WORK_BUDGET`, or the
/// default.
fn work_budget() -> f64 {
    std::env::var("ETFC_CAMPAIGN_WORK_BUDGET")
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .unwrap_or(conic::CLARABEL_WORK_BUDGET)
}

/// The work budget (`Design::work_budget`) is deterministic and reported: seed
/// 1 of the CI campaign needs Clarabel (the barrier method's γ_min fails, its
/// default answer uses two Clarabel solves), and with no budget every
/// Clarabel solve is refused, so the synthesis ends in `Limit::Work` naming
/// it; the paper scenario, which never calls Clarabel, certifies the same
/// controller with or without a budget.
#[test]
fn the_work_budget_is_a_reported_limit() {
    let c = ci_case(1);
    let none = Design {
        work_budget: 0.0,
        ..Design::default()
    };
    let full = synthesize(&c.model, &c.graph, &Design::default()).expect("seed 1 certifies");
    assert!(full.solver.solves > 0, "seed 1 no longer uses Clarabel");
    match synthesize(&c.model, &c.graph, &none) {
        Err(Error::Synthesis {
            failure:
                SynthesisFailure::Limit {
                    limit: Limit::Work { budget },
                    ..
                },
            message,
        }) => {
            assert_eq!(budget, 0.0);
            assert!(message.contains("work_budget = 0"), "{message}");
        }
        Ok(s) => assert_eq!(
            s.solver.solves, 0,
            "certified with Clarabel although its budget is 0"
        ),
        Err(e) => panic!("not a work limit: {e}"),
    }
    let sc = etfc::scenario::Scenario::paper();
    let a = synthesize(&sc.model, &sc.graph, &sc.design).expect("the paper certifies");
    let b = synthesize(
        &sc.model,
        &sc.graph,
        &Design {
            work_budget: 0.0,
            ..sc.design.clone()
        },
    )
    .expect("the paper certifies without Clarabel");
    assert_eq!(a.solver.solves, 0);
    assert_eq!(a.gamma.to_bits(), b.gamma.to_bits());
    assert_eq!(a.gains, b.gains);
    let bad = Design {
        work_budget: f64::NAN,
        ..Design::default()
    };
    assert!(
        matches!(bad.validate(), Err(Error::Design { name, .. }) if name == "work_budget"),
        "a NaN work budget is refused, naming it"
    );
}

/// The limit that ends a synthesis, if one did: the typed failure's
/// [`Limit`] (a work budget, iteration or time limit reached by a solver and
/// no later step certified a controller).
fn limit_of(r: &Result<Synthesis, Error>) -> Option<Limit> {
    match r {
        Err(Error::Synthesis {
            failure: SynthesisFailure::Limit { limit, .. },
            ..
        }) => Some(*limit),
        _ => None,
    }
}

/// The outcome of a synthesis as a comparable text: the error in full, or
/// the certified step, γ and gains to the bit (no timings: the answer only).
fn outcome_text(r: &Result<Synthesis, Error>) -> String {
    match r {
        Ok(s) => format!(
            "{} γ {:x} {:?} solves {} iterations {}",
            s.step.step.name(),
            s.gamma.to_bits(),
            s.gains,
            s.solver.solves,
            s.solver.iterations
        ),
        Err(e) => format!("{e}"),
    }
}

/// The deterministic limit binds, not the clock: CI seed 39 (`nx = 6`, 9 LMIs;
/// undecided, the slowest model of the campaign) ends in `Limit::Work` with a
/// work budget of [`LIMITED_BUDGET`], and with the wall-clock limit removed
/// (`time_limit = ∞`) its outcome is the same, message included; seed 1's
/// certified default answer is the same with or without the time limit. (The
/// default budget stops no CI model: their whole chains fit in it,
/// docs/synthesis.md §3.)
#[test]
fn a_limited_outcome_does_not_depend_on_the_time_limit() {
    let untimed = |d: &Design| Design {
        time_limit: f64::INFINITY,
        ..d.clone()
    };
    let c = ci_case(39);
    let d = Design {
        work_budget: LIMITED_BUDGET,
        ..Design::default()
    };
    let timed = synthesize(&c.model, &c.graph, &d);
    assert!(
        matches!(limit_of(&timed), Some(Limit::Work { budget }) if budget == LIMITED_BUDGET),
        "{}: not ended by the work budget: {}",
        c.name,
        outcome_text(&timed)
    );
    let free = synthesize(&c.model, &c.graph, &untimed(&d));
    assert_eq!(outcome_text(&timed), outcome_text(&free), "{}", c.name);
    let c = ci_case(1);
    let d = Design::default();
    let timed = synthesize(&c.model, &c.graph, &d);
    assert!(timed.is_ok(), "{}: {}", c.name, outcome_text(&timed));
    let free = synthesize(&c.model, &c.graph, &untimed(&d));
    assert_eq!(outcome_text(&timed), outcome_text(&free), "{}", c.name);
}

/// γ_min's phase I at the default rate can stop short of a proof with a
/// checked dual that excludes every solution within a radius beyond
/// `farkas::FARKAS_RADIUS`; then the Clarabel minimization that used to follow
/// (on CI seeds 3 and 27 it ended in `NumericalError`) and the box retry of
/// phase I (the box lies inside that ball) are not started. CI seed 27
/// (undecided) says so in its message; CI seed 3 still gets its proof of the
/// published LMI (Clarabel's Farkas certificate at r = 1).
#[test]
fn a_minimization_inside_an_excluded_ball_is_not_started() {
    let c = ci_case(27);
    let out = synthesize(&c.model, &c.graph, &Design::default());
    let Err(Error::Synthesis { message, .. }) = &out else {
        panic!("{}: {}", c.name, outcome_text(&out));
    };
    assert!(
        message.contains("phase I's checked dual excludes every solution within")
            && message.contains("so Clarabel was not started"),
        "{}: the γ_min fallback was not skipped: {message}",
        c.name
    );
    let c = ci_case(3);
    let out = synthesize(&c.model, &c.graph, &Design::default());
    assert!(
        proves_published_by_farkas(&out),
        "{}: {}",
        c.name,
        outcome_text(&out)
    );
}

/// Whether `out` is a checked Farkas proof that the published LMI (r = 1),
/// hence every decay rate, is infeasible.
fn proves_published_by_farkas(out: &Result<Synthesis, Error>) -> bool {
    matches!(
        out,
        Err(Error::Synthesis {
            failure: SynthesisFailure::Infeasible(InfeasibilityProof::Farkas {
                decay_rate: None,
                ..
            }),
            ..
        })
    )
}

/// Models of the CI campaign.
const CI_MODELS: u64 = 200;
/// The largest state dimension of most of the CI campaign's models (every
/// [`CI_LARGE_EVERY`]-th has `nx ≤ 6`; the sequential campaign draws up to 6
/// for all). With `nx ≤ 3` for all, the 200 models took 260 s of wall time on
/// the 2-core machine under load (one Clarabel solve of a larger model takes
/// seconds); with `nx = 2`, 51 s of CPU time, and with the mix 68 s (122 s and
/// 170 s wall under a load of 10).
const CI_MAX_NX: u64 = 2;
/// Every `CI_LARGE_EVERY`-th model of the CI campaign (seeds `≡ −1`) is drawn
/// with `nx ≤ 6`, the others with `nx ≤` [`CI_MAX_NX`]: a mix weighted toward
/// the small models, which keeps the test's time within a CI budget.
const CI_LARGE_EVERY: u64 = 10;

/// The largest state dimension of the CI campaign's model `seed`.
fn ci_max_nx(seed: u64) -> u64 {
    if seed % CI_LARGE_EVERY == CI_LARGE_EVERY - 1 {
        6
    } else {
        CI_MAX_NX
    }
}

/// The CI campaign's model `seed`: [`case_sized`] with [`ci_max_nx`], except
/// that a larger model with more than [`CI_MAX_PAIRS`] vertex pairs is replaced
/// by the `nx ≤` [`CI_MAX_NX`] model of the same seed.
fn ci_case(seed: u64) -> Case {
    let c = case_sized(seed, ci_max_nx(seed));
    if c.vertex_pairs > CI_MAX_PAIRS {
        case_sized(seed, CI_MAX_NX)
    } else {
        c
    }
}

/// The barrier's reported gap on a model whose Newton systems are ill
/// conditioned (seed 169: nx = 6, nu = ny = 3, the design's γ_min(r) at r =
/// 0.997, where the dual residual term `Σ_k v_k r_k` is thousands of times the
/// path's gap formula): the plain dual objective `D = −Σ_i tr(C_i Z_i)` of the
/// returned `Z_i` lies within the reported gap of the objective on either side,
/// so the gap claims no more than the dual point supports.
#[test]
fn the_barrier_gap_covers_the_dual_residual() {
    let c = ci_case(169);
    let d = Design::default();
    let (l2, ln) = c.graph.lambda2_lambda_n().unwrap();
    let p = LmiProblem::new(
        &c.model,
        &[l2, ln],
        d.sigma,
        d.alpha_z,
        d.beta_z,
        d.include_disturbance,
        Some(etfc::synthesis::DEFAULT_DECAY_RATE),
    );
    let blocks = p.blocks();
    let out = barrier::minimize(&blocks, p.n_vars(), p.t_index(), None, BARRIER_TOL)
        .expect("seed 169's γ_min(r) by the barrier");
    let (mut dual_objective, mut magnitude) = (0.0, 0.0);
    for (b, z) in blocks.iter().zip(&out.dual) {
        dual_objective -= b.constant.dot(z);
        magnitude += b.constant.dot(z).abs();
    }
    let scale = out.objective.abs().max(1.0);
    let slack = (out.objective - dual_objective).abs();
    eprintln!(
        "seed 169: objective {:.12e}, |objective − D| {slack:.3e}, reported gap {:.3e}",
        out.objective, out.gap
    );
    assert!(
        slack <= 10.0 * out.gap + 1e-12 * (scale + magnitude),
        "|objective − D| = {slack:e} against the reported gap {:e}",
        out.gap
    );
}

/// The most vertex pairs of a larger (`nx ≤ 6`) model in the CI campaign. The
/// 16-pair models (`B_u` varying, `nθ = 2`: 32 LMIs) take Clarabel 7–44 s each
/// (seeds 99, 129, 179, 189 of [`ci_max_nx`]'s seeds, loaded 2-core machine;
/// faer's LDLᵀ of the KKT system with a dense block per PSD cone is half of
/// it, docs/synthesis.md §6): the sequential campaign covers them.
const CI_MAX_PAIRS: usize = 4;

/// Fraction of the feasible models the CI campaign must certify.
const CI_CERTIFIED: f64 = 0.99;
/// Fraction of undecided models the CI campaign allows. Measured: 10 of the
/// 200 (5 %) are undecided since the interior Farkas certificate
/// (`farkas::interior_face_dual`; 33 before it): Clarabel's max-margin is
/// negative, but its checked dual reaches a radius below the bar of a proof
/// ([`undecided_characterized`]: models on the boundary, where no certificate
/// may exist; see docs/synthesis.md §3, "What the undecided are").
const CI_UNDECIDED: f64 = 0.1;

#[test]
#[ignore = "about five times the CI campaign; run with --ignored"]
fn random_agents_larger_campaign() {
    campaign(1000);
}

/// The LMI of `seed` from the generator with `nx ≤ max_nx`, as [`decide`]
/// poses it (balanced, `r = 1`), with its packed-variable count and recession
/// directions.
fn plain_lmi(
    seed: u64,
    max_nx: u64,
) -> (Case, Vec<etfc::synthesis::AffineLmi>, usize, Vec<Vec<f64>>) {
    plain_lmi_of(case_sized(seed, max_nx))
}

/// [`plain_lmi`] of the model `c`.
fn plain_lmi_of(c: Case) -> (Case, Vec<etfc::synthesis::AffineLmi>, usize, Vec<Vec<f64>>) {
    let d = Design::default();
    let (l2, ln) = c.graph.lambda2_lambda_n().unwrap();
    let balanced = etfc::synthesis::Balancing::of(&c.model).map(|b| b.apply(&c.model));
    let p = LmiProblem::new(
        balanced.as_ref().unwrap_or(&c.model),
        &[l2, ln],
        d.sigma,
        d.alpha_z,
        d.beta_z,
        d.include_disturbance,
        None,
    );
    let (blocks, n, dirs) = (p.blocks(), p.n_vars(), p.recession_directions());
    (c, blocks, n, dirs)
}

/// Facial reduction of Clarabel's Farkas certificates (diagnostic; prints
/// only): for seeds `0..ETFC_CAMPAIGN_N` of the generator with `nx ≤
/// ETFC_CAMPAIGN_MAX_NX` (default 2, the CI campaign's), the radius without and
/// with the face of [`LmiProblem::recession_directions`], and the time of each.
#[test]
#[ignore = "diagnostic: prints the Farkas radius per seed, with facial reduction"]
fn farkas_faces() {
    let max_nx = std::env::var("ETFC_CAMPAIGN_MAX_NX")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CI_MAX_NX);
    for seed in seeds(40) {
        let (c, blocks, n, dirs) = plain_lmi(seed, max_nx);
        let out = conic::solve(&farkas::max_margin_problem(&blocks, n)).unwrap();
        if !(out.infeasible || out.margin_value < 0.0) {
            continue;
        }
        let duals = farkas::block_duals(&farkas::max_margin_problem(&blocks, n), &out);
        let t = Instant::now();
        let old = farkas::certify(&blocks, n, &duals, 1.0);
        let t_old = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let new = farkas::certify_on_face(&blocks, n, &duals, &dirs, 1.0);
        let t_new = t.elapsed().as_secs_f64();
        eprintln!(
            "{}: {} margin {:.2e}: radius {:.2e} ({t_old:.3}s) → {:.2e}{} (c {:.2e}, ‖r‖ {:.2e}, \
             floor {:?}, face {}) ({t_new:.3}s)",
            c.name,
            out.status,
            out.margin_value,
            old.radius,
            new.radius,
            if new.passed { " PROOF" } else { "" },
            new.dual_value,
            new.residual,
            new.range_floor,
            new.face_directions,
        );
    }
}

/// Seed 22 of the CI generator (`nx = 2`, `ny = 3`, a negative max-margin of
/// −3.08): Clarabel's dual projected without facial reduction reaches a radius
/// of 5·10⁶ only; restricted to the face of the LMI's two recession directions
/// (`t` and the integrators) it passes. (The campaign decides this seed by
/// PBH already, `ny > nu`: no seed that the campaign leaves undecided passes
/// yet.) A corrupted copy of that certificate is refused, and on feasible seeds
/// no certificate passes, with or without the face.
#[test]
#[ignore = "8 s of CPU (Clarabel on seed 22's 16 LMIs), beyond a CI test's budget; the unit test \
            synthesis::farkas::tests::face_of_a_recession_direction_holds_the_certificate \
            covers the mechanism in CI"]
fn farkas_face_passes_where_the_projection_alone_does_not() {
    let (c, blocks, n, dirs) = plain_lmi(22, CI_MAX_NX);
    let mm = farkas::max_margin_problem(&blocks, n);
    let out = conic::solve(&mm).unwrap();
    assert!(
        out.margin_value < 0.0,
        "{}: margin {}",
        c.name,
        out.margin_value
    );
    let duals = farkas::block_duals(&mm, &out);
    let plain = farkas::certify(&blocks, n, &duals, 1.0);
    assert!(!plain.passed, "{}: {}", c.name, plain.describe());
    let chk = farkas::from_max_margin_on_face(&blocks, n, &out, &dirs).expect("a certificate");
    assert!(
        chk.passed && chk.face_directions == 2,
        "{}: {}",
        c.name,
        chk.describe()
    );
    assert!(chk.dual_value < 0.0 && chk.radius >= farkas::FARKAS_RADIUS);
    // The certificate itself (as certify_in_face builds it), then corrupted.
    let (bases, used) = farkas::face(&blocks, n, &dirs, farkas::FACE_TOL);
    assert_eq!(used, 2);
    let reduced = farkas::restrict(&blocks, &bases);
    let w: Vec<DMatrix<f64>> = duals
        .iter()
        .zip(&bases)
        .map(|(z, b)| b.transpose() * z * b)
        .collect();
    let lift = |ws: &[DMatrix<f64>]| -> Vec<DMatrix<f64>> {
        ws.iter()
            .zip(&bases)
            .map(|(w, b)| b * w * b.transpose())
            .collect()
    };
    let floor = chk.range_floor.expect("a projection");
    let z = lift(&farkas::project(&reduced, n, &w, floor).expect("PSD"));
    assert!(farkas::check(&blocks, n, &z, 1.0).passed);
    // One entry of one block moved by 10⁻⁶ (the blocks have trace ~1/17 each).
    let mut bad = z.clone();
    bad[0][(1, 0)] += 1e-6;
    bad[0][(0, 1)] += 1e-6;
    assert!(!farkas::check(&blocks, n, &bad, 1.0).passed);
    // A block dropped.
    let mut bad = z.clone();
    bad[3].fill(0.0);
    assert!(!farkas::check(&blocks, n, &bad, 1.0).passed);
    // The blocks of another seed's LMI (same sizes, other data).
    let (_, other, n_other, _) = plain_lmi(4, CI_MAX_NX);
    if n_other == n && other.len() == blocks.len() {
        assert!(!farkas::check(&other, n, &z, 1.0).passed);
    }
    // Feasible seeds: no certificate, whatever the face.
    for seed in [0, 1] {
        let (c, blocks, n, dirs) = plain_lmi(seed, CI_MAX_NX);
        let mm = farkas::max_margin_problem(&blocks, n);
        let out = conic::solve(&mm).unwrap();
        assert!(
            out.solved && out.margin_value > 0.0,
            "{}: {}",
            c.name,
            out.status
        );
        assert!(farkas::from_max_margin_on_face(&blocks, n, &out, &dirs).is_none());
        let duals = farkas::block_duals(&mm, &out);
        let chk = farkas::certify_on_face(&blocks, n, &duals, &dirs, 1.0);
        assert!(!chk.passed, "{}: {}", c.name, chk.describe());
    }
}

/// `Gains::recorded_decay_rate` reads what `ops::gains_file` writes: a rate,
/// `null` (the published LMI, r = 1) or nothing (another tool's file), and
/// refuses a rate outside `(0, 1]` naming the key.
#[test]
fn gains_file_decay_rate_is_read_and_checked() {
    let base = r#"{"vertices": [{"theta": [0.0], "Fx": [[1.0]], "Fzeta": [[0.5]]}], "gamma": 2.0, "sigma": 0.001"#;
    let with = |synthesis: &str| format!("{base}{synthesis}}}");
    assert_eq!(Gains::recorded_decay_rate(&with("")).unwrap(), None);
    assert_eq!(
        Gains::recorded_decay_rate(&with(r#", "synthesis": {"objective": "x"}"#)).unwrap(),
        None
    );
    assert_eq!(
        Gains::recorded_decay_rate(&with(r#", "synthesis": {"decay_rate": null}"#)).unwrap(),
        Some(None)
    );
    assert_eq!(
        Gains::recorded_decay_rate(&with(r#", "synthesis": {"decay_rate": 0.9995}"#)).unwrap(),
        Some(Some(0.9995))
    );
    for bad in ["1.5", "0", "-0.3", "\"fast\""] {
        let e = Gains::recorded_decay_rate(&with(&format!(
            r#", "synthesis": {{"decay_rate": {bad}}}"#
        )))
        .unwrap_err()
        .to_string();
        assert!(e.contains("synthesis.decay_rate"), "{bad}: {e}");
    }
}

/// Seed 754 of the larger campaign (`nx 6 nu 1 ny 1`, `C_y` × 1e6) was refused
/// by the campaign's PBH test of the integral action at vertex 4 (2.2e−12 after
/// one pass of column then row scaling, in the model's units) and accepted by
/// `synthesize`'s (on the balanced model), which then proved the LMI infeasible
/// at r = 1. One pass of scaling does not remove the units: equilibrated to
/// convergence, the ratio is 6.4e−6 in both coordinates (far above `PBH_TOL`),
/// so the model is regulable, and `synthesize`'s proof is the honest answer.
/// Now one test, unit-independent, runs on the model as given in both places.
#[test]
fn the_pbh_tests_do_not_depend_on_the_units() {
    let c = case(754);
    assert!(
        c.model.check_stabilizable().is_ok(),
        "{}: {:?}",
        c.name,
        c.model.check_stabilizable()
    );
    let b = etfc::synthesis::Balancing::of(&c.model).expect("seed 754 is balanced");
    assert!(b.apply(&c.model).check_stabilizable().is_ok(), "{}", c.name);
}

/// Larger-campaign seed 255 (`nx 3 nu 3 ny 3 nθ 2`, varying `B_u`, 33
/// blocks): Clarabel's γ_min claims r = 0.997 infeasible, and the published
/// LMI's Farkas certificate is asked first (`Run::published_proof`): a proof
/// for every decay rate, within 322.5 units of Clarabel work. Before, the
/// check at r = 0.997 (231 units, short of a proof) and the feasibility step
/// (119) came first and the proof needed 673, so a budget of 400 would have
/// ended it in `Limit::Work`.
#[test]
#[ignore = "about a minute of CPU (two Clarabel solves on 33 blocks); the sequential campaign covers it"]
fn the_published_proof_is_asked_first_when_clarabel_claims_infeasibility() {
    let c = case(255);
    let d = Design {
        time_limit: f64::INFINITY,
        work_budget: 400.0,
        ..Design::default()
    };
    let out = synthesize(&c.model, &c.graph, &d);
    assert!(
        proves_published_by_farkas(&out),
        "{}: {}",
        c.name,
        outcome_text(&out)
    );
}
