//! Controller synthesis: the paper's LMI (M4i1)/(M4i3), of the size of ONE agent,
//! solved with Clarabel and checked independently (paper §IV, docs/method.md §4).
//!
//! # Why the default objective is not the published one
//!
//! The paper states a *feasibility* problem (margins `ε = 1e−10`, no objective).
//! That problem does not define a controller: from any feasible point, adding
//! `s·Q` to the integrator (ζ) block of both `S` and `G1`, with `K` unchanged,
//! keeps every LMI feasible for all `s ≥ 0` while `F_ζ → 0` and the spectral radius
//! tends to 1. The feasible set is unbounded towards "no integral action" at every
//! `γ`, and the filter's pole at `−α_z = −0.01` makes the performance weight almost
//! flat in frequency, so the ℓ2 bound does not reward tracking speed. Each solver
//! stops somewhere else along that ray: measured independently, Clarabel, SCS and
//! CVXOPT give γ ≈ 7–8.5, |F_x| ≈ 3·10³ and ≈ 1800 ZOH events instead of the
//! paper's 362. Plain min-γ is degenerate in the same way.
//!
//! The default, [`Objective::Centered`], makes the problem well-posed:
//! 1. a decay rate `r < 1` replaces `G + Gᵀ − S` by `G + Gᵀ − S/r²` (certifies
//!    `V(ψ⁺) ≤ r² V(ψ) + …`, i.e. spectral radius ≤ r, and bounds the feasible set);
//! 2. `γ_min(r)`: minimize `t` under the decay-rate LMIs (Clarabel);
//! 3. back off: fix `t = ((1 + δ)·γ_min(r))²`;
//! 4. the analytic center of `{LMI_i ≻ 0, S ≻ 0}` at that `t`, by damped Newton
//!    ([`solver::center`]): unique, so the same gains from every solver and start.
//!
//! With `r = 0.997`, `δ = 0.3` this reproduces the paper's table (see README).
//!
//! # Beyond the paper: stabilizing the agreement mode
//!
//! (M4i1) holds at λ2 and λN only; the agreement mode (λ1 = 0, the formation's
//! centroid) is governed by `A(θ) + B_u(θ) F_x(θ)`, which it does not constrain
//! (the check reports its spectral radius and warns when it is ≥ 1). With
//! [`Design::stabilize_agreement`] every solve (barrier, Clarabel, analytic
//! center) also gets the agreement LMIs of [`solver::lmi`] in the same `G1`, `K1` and one
//! new `Q`, and the check verifies them. Off by default and for the paper scenario.

pub mod balance;
pub(crate) mod barrier;
pub(crate) mod center;
mod centered;
mod chain;
pub mod check;
pub(crate) mod conic;
mod decay;
mod design;
pub mod failure;
pub(crate) mod farkas;
pub(crate) mod lmi;
mod objectives;
pub(crate) mod pd;
mod report;
mod run;

/// The solver internals (the barrier method, the analytic center, the
/// Clarabel formulation, the Farkas certificates, the LMI's blocks).
///
/// **Unstable, for tests and experts**: these modules change with the solver
/// and follow no compatibility promise; [`synthesize`] and the items at the top
/// of [`crate::synthesis`] are the interface.
pub mod solver {
    /// The barrier method (docs/synthesis.md).
    pub mod barrier {
        pub use super::super::barrier::*;
    }
    /// The analytic center by damped Newton.
    pub mod center {
        pub use super::super::center::*;
    }
    /// The primal–dual method for γ_min(r) ([`super::Design::primal_dual`]).
    pub mod pd {
        pub use super::super::pd::*;
    }
    /// The Clarabel formulation of the LMIs.
    pub mod conic {
        pub use super::super::conic::*;
    }
    /// Farkas certificates of infeasibility and their independent check.
    pub mod farkas {
        pub use super::super::farkas::*;
    }
    /// The LMI's affine blocks.
    pub mod lmi {
        pub use super::super::lmi::*;
    }
    /// Relative accuracy of γ_min(r)'s certified duality gap in the barrier method.
    pub const BARRIER_TOL: f64 = 1e-9;
}

pub use balance::Balancing;
pub use check::{CheckReport, CERT_TOL};
pub use design::{
    problem_size, Design, Objective, ProblemSize, DEFAULT_DECAY_RATE, TIME_LIMIT_SECONDS,
};
pub use failure::{InfeasibilityProof, Limit, SolverCause, Stage, SynthesisFailure};
pub use lmi::{AffineLmi, Certificate, LmiProblem};
pub use report::{DecaySearch, DesignStep, NormBounds, SolverReport, StepReport, Synthesis};

use crate::error::{Error, Result};
use crate::gains::Gains;
use crate::graph::Graph;
use crate::model::LpvModel;
use chain::centered_chain;
use nalgebra::DMatrix;
use objectives::other_objective;
use run::{infeasible_message, into_error, proof, synthesis_error, Accepted, Outcome, Run};
use std::time::Instant;

/// Synthesizes gain-scheduled vertex gains for `model` on `graph` (paper §IV).
///
/// Returns a controller only if it passes the independent check (in the
/// model's own coordinates); infeasibility, solver trouble, limits and failed
/// checks are [`Error::Synthesis`] with a typed [`SynthesisFailure`] and a
/// plain-language message. A model that fails the PBH tests of
/// [`LpvModel::check_stabilizable`] is an input error ([`Error::Model`]) before
/// any LMI is solved. See docs/synthesis.md for the steps and fallbacks.
pub fn synthesize(model: &LpvModel, graph: &Graph, design: &Design) -> Result<Synthesis> {
    synthesize_warm(model, graph, design, None)
}

/// [`synthesize`] with a warm start for γ_min(r) of the default path (see
/// [`run::Run::warm`]); the answer equals the cold one to the solver's tolerance.
pub(crate) fn synthesize_warm(
    model: &LpvModel,
    graph: &Graph,
    design: &Design,
    warm: Option<&[f64]>,
) -> Result<Synthesis> {
    model.validate()?;
    design.validate()?;
    let started = Instant::now();
    let (l2, ln) = graph.lambda2_lambda_n()?;
    if !(l2 > 1e-12) {
        return Err(Error::Graph(format!(
            "λ2 = {l2:e}: the graph is not connected"
        )));
    }
    // The PBH tests on the model as given: their equilibration makes them
    // independent of the units (so of the balancing), and the message names
    // the user's vertex in the user's numbers.
    model.check_stabilizable()?;
    let balance = Balancing::of(model);
    let balanced = balance.as_ref().map(|b| b.apply(model));
    if design.sigma * ln * ln >= 1.0 {
        return Err(synthesis_error(
            SynthesisFailure::Infeasible(proof(design, ln, design.effective_decay_rate())),
            infeasible_message(design, l2, ln, "σ·λN² ≥ 1"),
        ));
    }
    let mut run = Run {
        model,
        work: model,
        balance: None,
        design,
        l2,
        ln,
        started,
        iterations: 0,
        solves: 0,
        seconds: 0.0,
        last_status: None,
        barrier_report: None,
        limit_hit: None,
        unproven: None,
        warm,
        work_used: 0.0,
        memo: Default::default(),
        balanceable: balance.is_some(),
    };
    let out = solve(&mut run, balanced.as_ref(), balance.as_ref())
        .map_err(|(f, m)| limit_error(run.limit_hit, f, m))?;
    let used_balance = run.balance.is_some();
    Ok(into_synthesis(
        &run,
        out,
        if used_balance { balance.clone() } else { None },
    ))
}

/// The objective's steps: the `centered` chain, or the requested objective in
/// the given coordinates and, if a badly scaled model fails there, again in
/// balanced ones.
fn solve<'a>(
    run: &mut Run<'a>,
    balanced: Option<&'a LpvModel>,
    balance: Option<&'a Balancing>,
) -> std::result::Result<Outcome, run::StepError> {
    match run.design.objective {
        Objective::Centered => centered_chain(run, balanced.zip(balance)),
        Objective::Feasibility | Objective::MinGamma => match other_objective(run) {
            Err(e) if !e.0.is_infeasible() && balanced.is_some() => {
                run.work = balanced.unwrap_or(run.model);
                run.balance = balance;
                other_objective(run).map_err(|(f, m)| {
                    (
                        f,
                        format!(
                            "{m} (in balanced coordinates; before, in the model's: {})",
                            e.1
                        ),
                    )
                })
            }
            r => r,
        },
    }
}

/// The error of a synthesis that certified nothing: when a limit stopped a
/// solver on the way (`limit_hit`), that limit is the reason to report (a proof
/// of infeasibility stays one).
fn limit_error(limit_hit: Option<(Stage, Limit)>, f: SynthesisFailure, m: String) -> Error {
    match (&f, limit_hit) {
        (f0, Some((stage, limit))) if !f0.is_infeasible() => {
            let what = match limit {
                Limit::Iterations { max } => format!("max_iterations = {max}"),
                Limit::Time { seconds } => format!("time_limit = {seconds} s"),
                Limit::ClarabelIterations => "Clarabel's iteration limit".to_string(),
                Limit::Work { budget } => format!(
                    "work_budget = {budget} (Clarabel iterations weighted by their KKT size)"
                ),
            };
            into_error((
                SynthesisFailure::Limit { stage, limit },
                format!("{m} [limit reached: {what}, first in {}]", stage.name()),
            ))
        }
        _ => into_error((f, m)),
    }
}

/// The certified controller of `out` with the run's bookkeeping; `balancing`
/// is the model's balancing if the answer was found in balanced coordinates.
fn into_synthesis(run: &Run<'_>, out: Outcome, balancing: Option<Balancing>) -> Synthesis {
    let Outcome {
        accepted,
        gamma_min,
        margin,
        newton,
        mut step,
    } = out;
    step.balancing = balancing;
    let Accepted {
        cert,
        q,
        gains,
        report,
        problem,
    } = accepted;
    let barrier_report = if matches!(
        step.step,
        DesignStep::Centered | DesignStep::CenteredBounded
    ) || (step.step == DesignStep::MinGamma && run.solves == 0)
    {
        run.barrier_report
    } else {
        None
    };
    Synthesis {
        objective: run.design.objective,
        gamma: cert.t.sqrt(),
        gamma_min,
        decay_rate: problem.decay_rate,
        gains,
        lambda2: run.l2,
        lambda_n: run.ln,
        solver: SolverReport {
            status: run.last_status,
            iterations: run.iterations,
            solves: run.solves,
            seconds: run.seconds,
            newton_iterations: newton.as_ref().map_or(0, |n| n.iterations),
            newton_decrement: newton.as_ref().map_or(f64::NAN, |n| n.decrement),
            margin,
            method: if barrier_report.is_some() {
                "barrier".into()
            } else {
                "clarabel".into()
            },
            barrier_iterations: barrier_report.map_or(0, |b| b.0),
            barrier_seconds: barrier_report.map_or(0.0, |b| b.1),
            barrier_gap: barrier_report.map_or(f64::NAN, |b| b.2),
        },
        certificate: cert,
        agreement_q: q,
        check: report,
        step,
        solve_seconds: run.started.elapsed().as_secs_f64(),
        problem,
    }
}

/// The synthesis problem of `design` for `model` at `λ2 = l2`, `λN = ln` and the
/// decay rate `r` (None: the published LMI), with the agreement LMIs if
/// [`Design::stabilize_agreement`]: what every answer is checked against.
fn checked_problem(
    model: &LpvModel,
    l2: f64,
    ln: f64,
    design: &Design,
    r: Option<f64>,
) -> LmiProblem {
    let p = LmiProblem::new(
        model,
        &[l2, ln],
        design.sigma,
        design.alpha_z,
        design.beta_z,
        design.include_disturbance,
        r,
    );
    if design.stabilize_agreement {
        p.with_agreement(model)
    } else {
        p
    }
}

/// Re-checks a synthesis answer exactly as [`synthesize`] checked it: the
/// problem is rebuilt from `model`, `graph` and `design` at the decay rate the
/// answer records ([`Synthesis::decay_rate`]: a fallback step may use another
/// rate than the design's, or the published LMI), and the certificate, the
/// agreement `Q` and the gains are checked by [`check::check_with_q`]. Passes
/// whenever `synthesize` returned `s` for these inputs; differs from
/// [`recheck`], which knows only the design and so checks at
/// [`Design::effective_decay_rate`] without `Q`.
pub fn recheck_synthesis(
    model: &LpvModel,
    graph: &Graph,
    design: &Design,
    s: &Synthesis,
) -> Result<CheckReport> {
    recheck_at(
        model,
        graph,
        design,
        s.decay_rate,
        &s.gains,
        Some(&s.certificate),
        s.agreement_q.as_ref(),
    )
}

/// [`recheck`] at the decay rate `decay_rate` (None: the published LMI, r = 1)
/// instead of the design's, with the agreement LMIs' `Q` when known.
pub fn recheck_at(
    model: &LpvModel,
    graph: &Graph,
    design: &Design,
    decay_rate: Option<f64>,
    gains: &Gains,
    certificate: Option<&Certificate>,
    q: Option<&DMatrix<f64>>,
) -> Result<CheckReport> {
    gains.validate_for(model)?;
    if let Some(r) = decay_rate {
        if !(r.is_finite() && r > 0.0 && r <= 1.0) {
            return Err(Error::design(
                "decay_rate",
                format!("must lie in (0, 1] (got {r})"),
            ));
        }
    }
    let (l2, ln) = graph.lambda2_lambda_n()?;
    let p = checked_problem(model, l2, ln, design, decay_rate);
    if let Some(c) = certificate {
        if !c.fits(&p) {
            return Err(Error::Gains(
                "the certificate's matrix sizes do not fit the scenario".into(),
            ));
        }
    }
    Ok(check::check_with_q(model, &p, certificate, q, gains))
}

/// Re-checks gains (and, if given, a certificate) against a model, graph and design.
/// With `stabilize_agreement` the agreement mode must be stable; the agreement
/// LMIs themselves need `Q`, which a certificate from a gains file does not carry
/// (then they are reported as not rechecked).
pub fn recheck(
    model: &LpvModel,
    graph: &Graph,
    design: &Design,
    gains: &Gains,
    certificate: Option<&Certificate>,
) -> Result<CheckReport> {
    recheck_at(
        model,
        graph,
        design,
        design.effective_decay_rate(),
        gains,
        certificate,
        None,
    )
}
