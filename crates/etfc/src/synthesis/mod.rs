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
pub mod check;
pub(crate) mod conic;
pub mod failure;
pub(crate) mod farkas;
pub(crate) mod lmi;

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
pub use failure::{InfeasibilityProof, Limit, SolverCause, Stage, SynthesisFailure};
pub use lmi::{AffineLmi, Certificate, LmiProblem};

use crate::error::{Error, Result};
use crate::gains::{Gains, VertexGains};
use crate::graph::Graph;
use crate::model::LpvModel;
use conic::{ConicObjective, ConicOutcome, ConicProblem};
use failure::SolverStatus;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use solver::BARRIER_TOL;
use std::time::Instant;

/// The synthesis objective (docs/method.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Objective {
    /// Decay rate, γ_min(r), back-off δ, analytic center: unique (the default).
    #[default]
    Centered,
    /// As published: margins ε, no objective (solver-dependent answer).
    Feasibility,
    /// Minimize `t = γ²` (optionally with the decay rate; solver-dependent gains).
    MinGamma,
}

impl Objective {
    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Centered => "centered",
            Objective::Feasibility => "feasibility",
            Objective::MinGamma => "min-gamma",
        }
    }
}

impl std::str::FromStr for Objective {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "centered" => Ok(Objective::Centered),
            "feasibility" => Ok(Objective::Feasibility),
            "min-gamma" => Ok(Objective::MinGamma),
            _ => Err(format!(
                "unknown objective `{s}` (expected centered, feasibility or min-gamma)"
            )),
        }
    }
}

/// Design parameters of the synthesis (scenario section `[design]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// Trigger level `σ > 0` of (ETC); `σ_x = 1/σ` in the LMI.
    pub sigma: f64,
    /// Filter pole parameter `α_z` of `W_z(z) = β_z/(z + α_z)`.
    pub alpha_z: f64,
    /// Filter gain `β_z`.
    pub beta_z: f64,
    /// The objective.
    pub objective: Objective,
    /// Decay rate `r ∈ (0, 1)`: always used by `centered` (None = 0.997), by
    /// `min-gamma` only when given, never by `feasibility` (as published).
    pub decay_rate: Option<f64>,
    /// Back-off `δ ≥ 0` of `centered`: `γ = (1 + δ)·γ_min(r)`.
    pub backoff: f64,
    /// Margin `ε ≥ 0` of `feasibility`/`min-gamma` (`LMI ⪰ εI`); None = default
    /// (1e−10 as published for feasibility, 1e−9 for min-gamma).
    pub margin: Option<f64>,
    /// `f = [r; w]` (true) or `f = r` (false, as published).
    pub include_disturbance: bool,
    /// Also certify that the agreement mode `A(θ) + B_u(θ) F_x(θ)` is Schur, by
    /// the agreement LMIs of [`solver::lmi`] (beyond the paper; false as published).
    pub stabilize_agreement: bool,
    /// Wall-time budget of one synthesis, seconds (default
    /// [`TIME_LIMIT_SECONDS`]; `0` stops before the first solve,
    /// `f64::INFINITY` means none). Clarabel gets what is left of it as its time
    /// limit and no step starts after it; reaching it is
    /// [`SynthesisFailure::Limit`] with [`Limit::Time`]. Depends on the machine's
    /// speed: for a deterministic bound use [`Self::max_iterations`].
    pub time_limit: f64,
    /// Iteration limit of every solver call (None: Clarabel
    /// [`conic::MAX_ITERATIONS`] interior-point iterations per solve, the
    /// barrier method [`barrier::MAX_NEWTON`] Newton iterations per call, the
    /// analytic center 200). When a limit stops a call and no later step
    /// certifies a controller, the synthesis fails with
    /// [`SynthesisFailure::Limit`] naming it. Deterministic: the same limit gives
    /// the same answer on every machine.
    pub max_iterations: Option<usize>,
}

impl Default for Design {
    /// The paper's design: σ = 1e−3, α_z = 0.01, β_z = 0.1, centered, r = 0.997, δ = 0.3, f = r,
    /// agreement mode not constrained.
    fn default() -> Self {
        Design {
            sigma: 1e-3,
            alpha_z: 0.01,
            beta_z: 0.1,
            objective: Objective::Centered,
            decay_rate: None,
            backoff: 0.3,
            margin: None,
            include_disturbance: false,
            stabilize_agreement: false,
            time_limit: TIME_LIMIT_SECONDS,
            max_iterations: None,
        }
    }
}

/// Default decay rate of the `centered` objective.
pub const DEFAULT_DECAY_RATE: f64 = 0.997;

impl Design {
    /// Validates ranges; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        let fin = |name: &'static str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(Error::design(name, format!("must be finite (got {v})")))
            }
        };
        fin("sigma", self.sigma)?;
        fin("alpha_z", self.alpha_z)?;
        fin("beta_z", self.beta_z)?;
        fin("backoff", self.backoff)?;
        if self.sigma <= 0.0 {
            return Err(Error::design(
                "sigma",
                format!("must be > 0 (got {:e})", self.sigma),
            ));
        }
        if self.alpha_z.abs() >= 1.0 {
            return Err(Error::design(
                "alpha_z",
                format!(
                    "the filter pole −α_z must lie inside the unit circle: |α_z| < 1 (got {})",
                    self.alpha_z
                ),
            ));
        }
        if self.beta_z == 0.0 {
            return Err(Error::design("beta_z", "must be non-zero (got 0)"));
        }
        if let Some(r) = self.decay_rate {
            if !(r.is_finite() && r > 0.0 && r < 1.0) {
                return Err(Error::design(
                    "decay_rate",
                    format!("must lie in (0, 1) (got {r})"),
                ));
            }
        }
        if !(0.0..=100.0).contains(&self.backoff) {
            return Err(Error::design(
                "backoff",
                format!("must lie in [0, 100] (got {:e})", self.backoff),
            ));
        }
        if let Some(e) = self.margin {
            if !(e.is_finite() && e >= 0.0) {
                return Err(Error::design("margin", format!("must be ≥ 0 (got {e})")));
            }
        }
        if !(self.time_limit >= 0.0) {
            return Err(Error::design(
                "time_limit",
                format!("must be ≥ 0 seconds (got {})", self.time_limit),
            ));
        }
        if self.max_iterations == Some(0) {
            return Err(Error::design("max_iterations", "must be ≥ 1 (got 0)"));
        }
        Ok(())
    }

    /// The synthesis problem for `model` and the Laplacian eigenvalues `λ2`, `λN`:
    /// (M4i1) at both, plus the agreement LMIs if [`Self::stabilize_agreement`].
    pub fn problem(&self, model: &LpvModel, l2: f64, ln: f64) -> LmiProblem {
        let p = LmiProblem::new(
            model,
            &[l2, ln],
            self.sigma,
            self.alpha_z,
            self.beta_z,
            self.include_disturbance,
            self.effective_decay_rate(),
        );
        if self.stabilize_agreement {
            p.with_agreement(model)
        } else {
            p
        }
    }

    /// The decay rate actually used by the objective.
    pub fn effective_decay_rate(&self) -> Option<f64> {
        match self.objective {
            Objective::Centered => Some(self.decay_rate.unwrap_or(DEFAULT_DECAY_RATE)),
            Objective::MinGamma => self.decay_rate,
            Objective::Feasibility => None,
        }
    }
}

/// Solver bookkeeping.
#[derive(Debug, Clone, Serialize)]
pub struct SolverReport {
    /// Status of the last Clarabel solve (None: no Clarabel solve; written
    /// as its name, or `""` for none).
    #[serde(serialize_with = "status_name")]
    pub status: Option<SolverStatus>,
    /// Interior-point iterations over all Clarabel solves.
    pub iterations: u32,
    /// Number of Clarabel solves (back-offs and phase-I included).
    pub solves: usize,
    /// Wall time inside Clarabel (set-up and solve), seconds.
    pub seconds: f64,
    /// Newton iterations of the centering step (0 for other objectives).
    pub newton_iterations: usize,
    /// Final Newton decrement (NaN for other objectives).
    pub newton_decrement: f64,
    /// The margin ε of the accepted solve (0 for `centered`).
    pub margin: f64,
    /// Which method found the minimum of t: `barrier` (centered objective, with
    /// a certified duality gap), or `clarabel`.
    pub method: String,
    /// Newton iterations of the barrier method (0 when Clarabel was used).
    pub barrier_iterations: usize,
    /// Wall time of the barrier method, seconds.
    pub barrier_seconds: f64,
    /// Certified duality gap of γ_min² from the barrier method (NaN otherwise).
    pub barrier_gap: f64,
}

fn status_name<S: serde::Serializer>(
    s: &Option<SolverStatus>,
    ser: S,
) -> std::result::Result<S::Ok, S::Error> {
    ser.serialize_str(&s.map_or(String::new(), |s| s.to_string()))
}

/// A certified controller.
#[derive(Debug, Clone)]
pub struct Synthesis {
    /// The objective that produced it.
    pub objective: Objective,
    /// The certified ℓ2 bound `γ = √t`.
    pub gamma: f64,
    /// `γ_min(r)` of the centered objective.
    pub gamma_min: Option<f64>,
    /// Decay rate used (None: the published LMI).
    pub decay_rate: Option<f64>,
    /// The vertex gains.
    pub gains: Gains,
    /// The certificate `(S, G, K, t)`.
    pub certificate: Certificate,
    /// `Q` of the agreement LMIs (None unless `stabilize_agreement`).
    pub agreement_q: Option<DMatrix<f64>>,
    /// `λ2` and `λN` of the graph.
    pub lambda2: f64,
    /// See `lambda2`.
    pub lambda_n: f64,
    /// Solver bookkeeping.
    pub solver: SolverReport,
    /// The independent check.
    pub check: CheckReport,
    /// Which design step produced it, and why (docs/synthesis.md).
    pub step: StepReport,
    /// Total wall time of the synthesis, seconds.
    pub solve_seconds: f64,
    /// The problem that was solved (for re-checks and H∞ analysis).
    pub problem: LmiProblem,
}

/// `S = Sᵀ`-sized description of the LMI set-up, for `etfc check`.
#[derive(Debug, Clone, Serialize)]
pub struct ProblemSize {
    /// Number of LMIs (vertices × distinct λ).
    pub n_lmis: usize,
    /// Size of each LMI block.
    pub lmi_dim: usize,
    /// Size of `S`.
    pub npsi: usize,
    /// Number of scalar decision variables (including t, and Q if any).
    pub n_vars: usize,
    /// Number of agreement LMIs (0 unless `stabilize_agreement`).
    pub n_agreement_lmis: usize,
    /// Size of each agreement LMI, `2 (nx + ny)` (0 without them).
    pub agreement_lmi_dim: usize,
}

/// Sizes of the synthesis problem without solving it.
pub fn problem_size(model: &LpvModel, graph: &Graph, design: &Design) -> Result<ProblemSize> {
    let (l2, ln) = graph.lambda2_lambda_n()?;
    let p = design.problem(model, l2, ln);
    Ok(ProblemSize {
        n_lmis: p.lmis.len(),
        lmi_dim: p.lmi_dim(),
        npsi: p.npsi,
        n_vars: p.n_vars(),
        n_agreement_lmis: p.agreement.len(),
        agreement_lmi_dim: if p.agreement.is_empty() {
            0
        } else {
            p.agreement_dim()
        },
    })
}

/// Wall-time budget of one synthesis, seconds: Clarabel gets what is left of it
/// as its time limit, and no fallback step starts after it
/// ([`Limit::Time`]). Iterations are bounded as well (Clarabel 200 per solve,
/// [`barrier::MAX_NEWTON`], 200 Newton steps for the center).
pub const TIME_LIMIT_SECONDS: f64 = 20.0;

/// The structural norm bounds of the bounded center: `c = BOUND_FACTOR ×` the
/// norms at the first strictly feasible point (docs/synthesis.md).
pub(crate) const BOUND_FACTOR: f64 = 10.0;

/// Relative margins `ε` of the feasibility objective after the published
/// absolute one: every LMI must satisfy `F − ε·Diag(F) ⪰ 0`, i.e. its
/// Jacobi-scaled smallest eigenvalue `≥ ε`, which is what the independent check
/// certifies (it needs `>` [`CERT_TOL`]).
pub(crate) const RELATIVE_MARGINS: [f64; 4] = [1e-8, 1e-6, 1e-4, 1e-2];

/// Which step of the synthesis produced the controller (docs/synthesis.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum DesignStep {
    /// The default: decay rate, γ_min(r), back-off δ, analytic center.
    Centered,
    /// The same with structural norm bounds on `S`, `G`, `K` (the center of a
    /// bounded set always exists), at a per-problem decay rate if needed.
    CenteredBounded,
    /// The bounded min-γ point with `t` backed off to `((1 + δ)·γ_min)²`.
    MinGammaBackoff,
    /// A strictly feasible point of the published LMI (relative margins).
    Feasibility,
    /// The `min-gamma` objective as requested.
    MinGamma,
}

impl DesignStep {
    /// The name used in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            DesignStep::Centered => "centered",
            DesignStep::CenteredBounded => "centered-bounded",
            DesignStep::MinGammaBackoff => "min-gamma-backoff",
            DesignStep::Feasibility => "feasibility",
            DesignStep::MinGamma => "min-gamma",
        }
    }
}

/// The norm bounds `‖S‖, ‖G1^l‖, ‖G2^l‖ < c_sg`, `‖K1^l‖ < c_k` of the bounded steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NormBounds {
    /// Bound on the spectral norms of `S`, `G1^l` and `G2^l`.
    pub c_sg: f64,
    /// Bound on the spectral norms of `K1^l`.
    pub c_k: f64,
}

/// The per-problem decay rate (when the default `r` is proven infeasible).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DecaySearch {
    /// The decay rate proven infeasible by phase I.
    pub infeasible_at: f64,
    /// The best decay rate found feasible by bisection (None: only `r = 1`).
    pub best: Option<f64>,
    /// The decay rate used (None: `r = 1`, the published LMI).
    pub chosen: Option<f64>,
    /// Phase-I runs of the search.
    pub phase1_runs: usize,
}

/// How the controller was obtained: the step, why, and what was tried before.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepReport {
    /// The step that produced the certified controller.
    pub step: DesignStep,
    /// Why this step was used.
    pub why: String,
    /// Earlier steps and why each failed (empty for the first).
    pub tried: Vec<String>,
    /// The norm bounds, for the bounded steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub norm_bounds: Option<NormBounds>,
    /// The decay-rate search, if the default rate was infeasible.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decay_search: Option<DecaySearch>,
    /// The balancing of the model, if it was applied.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub balancing: Option<Balancing>,
    /// What the margin of the accepted solve means.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub margin: Option<String>,
}

fn synthesis_error(failure: SynthesisFailure, message: impl Into<String>) -> Error {
    Error::Synthesis {
        failure,
        message: message.into(),
    }
}

/// A failure with its message (not yet an [`Error`]).
type StepError = (SynthesisFailure, String);

fn into_error(e: StepError) -> Error {
    synthesis_error(e.0, e.1)
}

fn gains_from(
    p: &LmiProblem,
    model: &LpvModel,
    c: &Certificate,
    sigma: f64,
) -> Result<Gains, StepError> {
    let mut vertices = Vec::with_capacity(p.s);
    for l in 0..p.s {
        let Some(g1inv) = c.g1[l].clone().try_inverse() else {
            let m = format!("G1 at vertex {} is singular: no gains K1·G1⁻¹", l + 1);
            return Err((
                SynthesisFailure::CheckFailed {
                    items: vec![m.clone()],
                },
                m,
            ));
        };
        let f = &c.k1[l] * g1inv;
        vertices.push(VertexGains {
            theta: model.vertex_theta(l),
            fx: f.columns(0, p.nx).into_owned(),
            fzeta: f.columns(p.nx, p.ny).into_owned(),
        });
    }
    Ok(Gains {
        vertices,
        gamma: c.t.sqrt(),
        sigma,
    })
}

fn infeasible_message(design: &Design, l2: f64, ln: f64, what: &str) -> String {
    let mut msg = format!(
        "the LMI (M4i1) has no solution ({what}) for σ = {}, α_z = {}, β_z = {}, λ2 = {l2:.6}, \
         λN = {ln:.6} (λN/λ2 = {:.3})",
        design.sigma,
        design.alpha_z,
        design.beta_z,
        ln / l2
    );
    if design.sigma * ln * ln >= 1.0 {
        msg.push_str(&format!(
            ". The e→η̂ block [[I, −λI], [−λI, σ⁻¹I]] needs σ·λN² < 1, but σ·λN² = {:.4}: use \
             σ < {:.3e}, or scale the graph's weights down",
            design.sigma * ln * ln,
            1.0 / (ln * ln)
        ));
    } else {
        msg.push_str(
            ". Try a smaller σ, another α_z/β_z, a larger decay rate r (closer to 1), or a graph \
             with a smaller λN/λ2 (the LMI must hold at λ2 and λN at once)",
        );
    }
    if design.stabilize_agreement {
        msg.push_str(
            "; stabilize_agreement is on: the agreement LMIs (A + B_u F_x Schur) must hold as \
             well, so the problem may be feasible without them",
        );
    }
    msg
}

/// The proof that goes with an infeasibility at decay rate `r`.
fn proof(design: &Design, ln: f64, r: Option<f64>) -> InfeasibilityProof {
    let v = design.sigma * ln * ln;
    if v >= 1.0 {
        InfeasibilityProof::TriggerBlock { sigma_lambda_n2: v }
    } else {
        InfeasibilityProof::PhaseOne { decay_rate: r }
    }
}

/// Bookkeeping of one synthesis: the model (original and balanced), the design,
/// the graph's eigenvalues, the Clarabel solves and the time budget.
/// Why a negative max-margin of Clarabel is not a proof of infeasibility, in
/// words: the margin and the duality gap it stopped at, and the radius within
/// which its checked dual excludes solutions (below the bar of a proof).
fn unproven_reason(
    out: &conic::ConicOutcome,
    chk: &farkas::FarkasCheck,
    r: Option<f64>,
    balanced: bool,
) -> String {
    format!(
        "Clarabel's best margin of the LMI{} is m* = {:.3e} ({}, {} iterations, duality gap \
         {:.1e}): it found no strictly feasible point; but its dual, checked, \
         excludes solutions only within ‖v‖₂ < {:.2e}{} (a proof of infeasibility needs \
         {:.0e}), so infeasibility is not proven",
        r.map_or(" (r = 1)".to_string(), |r| format!(" at r = {r}")),
        out.margin_value,
        out.status,
        out.iterations,
        (out.primal_objective - out.dual_objective).abs(),
        chk.radius,
        if balanced {
            " in balanced coordinates"
        } else {
            ""
        },
        chk.required
    )
}

struct Run<'a> {
    model: &'a LpvModel,
    work: &'a LpvModel,
    balance: Option<&'a Balancing>,
    design: &'a Design,
    l2: f64,
    ln: f64,
    started: Instant,
    iterations: u32,
    solves: usize,
    seconds: f64,
    last_status: Option<SolverStatus>,
    barrier_report: Option<(usize, f64, f64)>,
    /// The first limit that stopped a solver call (reported if nothing certifies).
    limit_hit: Option<(Stage, Limit)>,
    /// Why the last negative max-margin of Clarabel proved nothing (its margin,
    /// duality gap and the checked radius of its dual), for the failure message.
    unproven: Option<String>,
}

/// An answer that passed the independent check in the original coordinates.
struct Accepted {
    cert: Certificate,
    q: Option<DMatrix<f64>>,
    gains: Gains,
    report: CheckReport,
    problem: LmiProblem,
}

/// What one centered attempt produced (also on failure: the min-t point).
#[derive(Default)]
struct Reached {
    /// The min-t point and `t_c`.
    min_point: Option<(Vec<f64>, f64)>,
}

struct Centered {
    x: Vec<f64>,
    gamma_min: f64,
    newton: center::NewtonOutcome,
}

impl Run<'_> {
    fn remaining(&self) -> f64 {
        self.design.time_limit - self.started.elapsed().as_secs_f64()
    }

    fn out_of_time(&self, stage: Stage) -> Result<(), StepError> {
        if self.remaining() <= 0.0 {
            let seconds = self.design.time_limit;
            return Err((
                SynthesisFailure::Limit {
                    stage,
                    limit: Limit::Time { seconds },
                },
                format!(
                    "the synthesis used its time budget of {seconds} s (time_limit) before \
                     {} finished",
                    stage.name()
                ),
            ));
        }
        Ok(())
    }

    /// When the time budget runs out (None: no budget).
    fn deadline(&self) -> Option<Instant> {
        std::time::Duration::try_from_secs_f64(self.design.time_limit)
            .ok()
            .and_then(|d| self.started.checked_add(d))
    }

    /// Newton iterations allowed per barrier call.
    fn newton_cap(&self) -> usize {
        self.design.max_iterations.unwrap_or(barrier::MAX_NEWTON)
    }

    /// The design's limits for one barrier call.
    fn limits(&self) -> barrier::Limits {
        barrier::Limits {
            max_newton: self.newton_cap(),
            deadline: self.deadline(),
        }
    }

    /// Records a barrier error that is an iteration or time limit.
    fn note_barrier(&mut self, stage: Stage, e: &barrier::BarrierError) {
        if let (barrier::BarrierError::IterationLimit(_), Some(max)) =
            (e, self.design.max_iterations)
        {
            self.limit_hit
                .get_or_insert((stage, Limit::Iterations { max }));
        }
        if let barrier::BarrierError::TimeLimit(_) = e {
            let seconds = self.design.time_limit;
            self.limit_hit
                .get_or_insert((stage, Limit::Time { seconds }));
        }
    }

    /// The barrier method's minimize with the design's iteration limit.
    fn barrier_min(
        &mut self,
        stage: Stage,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
        start: Option<&[f64]>,
    ) -> Result<barrier::BarrierOutcome, barrier::BarrierError> {
        let out = barrier::minimize_limited(blocks, n, ti, start, BARRIER_TOL, self.limits());
        if let Err(e) = &out {
            self.note_barrier(stage, e);
        }
        out
    }

    /// Phase I with the design's iteration limit.
    fn barrier_point(
        &mut self,
        stage: Stage,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
    ) -> Result<(Vec<f64>, usize), barrier::BarrierError> {
        let out = barrier::feasible_point_limited(blocks, n, ti, BARRIER_TOL, self.limits());
        // Unbounded directions (a singular Newton system, a stall): retry with
        // the variables boxed (a point only, never a proof); the default path
        // never gets here. Its answers are checked at the decay rate they were
        // found at, which `recheck_synthesis` rebuilds from the answer.
        let out = match out {
            Err(barrier::BarrierError::Singular | barrier::BarrierError::Stalled(_))
                if self.remaining() > 0.0 =>
            {
                match barrier::feasible_point_in_box_limited(
                    blocks,
                    n,
                    ti,
                    BARRIER_TOL,
                    barrier::BOX_BOUND,
                    self.limits(),
                ) {
                    Ok(x) => Ok(x),
                    Err(_) => out,
                }
            }
            o => o,
        };
        if let Err(e) = &out {
            self.note_barrier(stage, e);
        }
        out
    }

    fn problem(&self, model: &LpvModel, r: Option<f64>) -> LmiProblem {
        checked_problem(model, self.l2, self.ln, self.design, r)
    }

    fn clarabel(&mut self, stage: Stage, p: &ConicProblem<'_>) -> Result<ConicOutcome, StepError> {
        self.out_of_time(stage)?;
        let max_iter = self
            .design
            .max_iterations
            .map_or(conic::MAX_ITERATIONS, |m| m.min(u32::MAX as usize) as u32);
        let out = conic::solve_limited(p, self.remaining(), max_iter).map_err(|m| {
            (
                SynthesisFailure::Solver {
                    stage,
                    cause: SolverCause::ClarabelSetup(m.clone()),
                },
                m,
            )
        })?;
        self.iterations += out.iterations;
        self.solves += 1;
        self.seconds += out.seconds;
        self.last_status = Some(out.status);
        match out.status {
            SolverStatus::MaxIterations => {
                let max = self.design.max_iterations.unwrap_or(max_iter as usize);
                self.limit_hit
                    .get_or_insert((stage, Limit::Iterations { max }));
            }
            SolverStatus::MaxTime => {
                let seconds = self.design.time_limit;
                self.limit_hit
                    .get_or_insert((stage, Limit::Time { seconds }));
            }
            _ => {}
        }
        Ok(out)
    }

    /// Clarabel says "infeasible": proven only when σ·λN² ≥ 1 or the barrier
    /// method's phase I proves it with a dual certificate; otherwise a solver
    /// failure (badly scaled models can make Clarabel claim infeasibility of a
    /// feasible problem).
    fn clarabel_infeasible(
        &mut self,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
        r: Option<f64>,
        status: SolverStatus,
    ) -> StepError {
        let d = self.design;
        let proven = d.sigma * self.ln * self.ln >= 1.0
            || matches!(
                self.barrier_min(Stage::GammaMin, blocks, n, ti, None),
                Err(barrier::BarrierError::Infeasible)
            );
        if !proven {
            match self.farkas(Stage::GammaMin, blocks, n, r) {
                Ok(Some(e)) | Err(e) => return e,
                Ok(None) => {}
            }
        }
        if proven {
            (
                SynthesisFailure::Infeasible(proof(d, self.ln, r)),
                infeasible_message(d, self.l2, self.ln, &status.to_string()),
            )
        } else {
            (
                SynthesisFailure::Solver {
                    stage: Stage::GammaMin,
                    cause: SolverCause::UnprovenInfeasibility(status),
                },
                format!(
                    "Clarabel reports the LMI (M4i1) infeasible ({status}), but this is not \
                     proven: the barrier method's phase I found no certificate of \
                     infeasibility{}. The model may be badly scaled (entries spanning many \
                     decades): try rescaling states, inputs or outputs to O(1) units",
                    self.unproven
                        .as_ref()
                        .map_or(String::new(), |u| format!("; {u}"))
                ),
            )
        }
    }

    /// One max-margin Clarabel solve on `blocks` (the LMI at decay rate `r`;
    /// `None` = the published one); when its margin is negative (or Clarabel
    /// reports infeasibility) and its dual passes [`farkas::check`], the proof.
    /// `Err` only for a time limit; `Ok(None)` when nothing is proven.
    fn farkas(
        &mut self,
        stage: Stage,
        blocks: &[AffineLmi],
        n: usize,
        r: Option<f64>,
    ) -> Result<Option<StepError>, StepError> {
        let out = self.clarabel(stage, &farkas::max_margin_problem(blocks, n))?;
        // The LMI's recession directions (from its structure) locate the face
        // the exact certificates lie on; `farkas::face` uses only those that are
        // recession directions of these blocks, and the check decides.
        let directions = self.problem(self.work, r).recession_directions();
        let Some(chk) = farkas::from_max_margin_on_face(blocks, n, &out, &directions) else {
            return Ok(None);
        };
        if !chk.passed {
            self.unproven = Some(unproven_reason(&out, &chk, r, self.balance.is_some()));
            return Ok(None);
        }
        let d = self.design;
        let rate = r.map_or(
            "the published LMI (r = 1), hence for every decay rate".to_string(),
            |r| format!("the LMI at decay rate r = {r}"),
        );
        Ok(Some((
            SynthesisFailure::Infeasible(InfeasibilityProof::Farkas {
                decay_rate: r,
                radius: chk.radius,
                face_directions: chk.face_directions,
            }),
            infeasible_message(
                d,
                self.l2,
                self.ln,
                &format!(
                    "Farkas certificate from Clarabel for {rate}, checked: {}{}",
                    chk.describe(),
                    if self.balance.is_some() {
                        "; ‖v‖₂ in balanced coordinates"
                    } else {
                        ""
                    }
                ),
            ),
        )))
    }

    /// Unscales, reads off the gains and runs the independent check in the
    /// original coordinates. Non-finite values are a solver failure, never
    /// passed to the check.
    fn accept(&self, p_work: LmiProblem, x: &[f64]) -> Result<Accepted, StepError> {
        let nonfinite = |item: &'static str| {
            (
                SynthesisFailure::Solver {
                    stage: Stage::Gains,
                    cause: SolverCause::NonFinite { item },
                },
                format!("the solver returned a non-finite {item}"),
            )
        };
        let ti = p_work.t_index();
        if !x[ti].is_finite() {
            return Err(nonfinite("γ"));
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(nonfinite("certificate"));
        }
        let cert = p_work.unpack(x);
        let q = p_work.unpack_q(x);
        let (cert, q) = match self.balance {
            None => (cert, q),
            Some(b) => b.unscale(p_work.ny, &cert, q.as_ref()),
        };
        // The check runs on the problem rebuilt from the original model, the
        // graph's λ and the design at the decay rate of this step: exactly what
        // [`recheck_synthesis`] rebuilds from the answer's `decay_rate`.
        let problem = checked_problem(self.model, self.l2, self.ln, self.design, p_work.decay_rate);
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        if !(finite(&cert.s)
            && cert.g1.iter().all(finite)
            && cert.g2.iter().all(finite)
            && cert.k1.iter().all(finite)
            && q.as_ref().is_none_or(finite))
        {
            return Err(nonfinite("certificate"));
        }
        let gains = gains_from(&problem, self.model, &cert, self.design.sigma)?;
        if gains
            .vertices
            .iter()
            .any(|v| !(finite(&v.fx) && finite(&v.fzeta)))
        {
            return Err(nonfinite("gain"));
        }
        let report = check::check_with_q(self.model, &problem, Some(&cert), q.as_ref(), &gains);
        if !report.passed {
            let msg = format!(
                "the answer failed the independent check: {}",
                report.failures.join("; ")
            );
            return Err((
                SynthesisFailure::CheckFailed {
                    items: report.failures.clone(),
                },
                msg,
            ));
        }
        Ok(Accepted {
            cert,
            q,
            gains,
            report,
            problem,
        })
    }

    /// The centered design at the problem `p` (steps 2–4 of the module docs).
    /// With `bounds` (extra blocks on `S`, `G`, `K`) and `start` (strictly
    /// feasible for every block) it is the bounded variant; without, it is the
    /// published default path, unchanged.
    fn centered(
        &mut self,
        p: &LmiProblem,
        blocks: &[AffineLmi],
        start: Option<&[f64]>,
        reached: &mut Reached,
    ) -> Result<Centered, StepError> {
        let n = p.n_vars();
        let ti = p.t_index();
        let r = p.decay_rate;
        let design = self.design;
        // Step 2: γ_min(r), by the path-following barrier method (a certified
        // duality gap), with Clarabel as the fallback when it reports trouble.
        self.out_of_time(Stage::GammaMin)?;
        let mut path = Vec::new();
        let (x_min, barrier_used) = match self.barrier_min(Stage::GammaMin, blocks, n, ti, start) {
            Ok(mut b) => {
                self.barrier_report = Some((b.iterations, b.seconds, b.gap));
                path = std::mem::take(&mut b.path);
                (b.x, true)
            }
            Err(barrier::BarrierError::Infeasible) => {
                return Err((
                    SynthesisFailure::Infeasible(proof(design, self.ln, r)),
                    infeasible_message(
                        design,
                        self.l2,
                        self.ln,
                        "phase I proved no strictly feasible point exists",
                    ),
                ))
            }
            Err(_) => {
                let out = self.clarabel(
                    Stage::GammaMin,
                    &ConicProblem {
                        n_vars: n,
                        blocks,
                        margin: 0.0,
                        lower_bounds: vec![],
                        equalities: vec![],
                        objective: ConicObjective::Minimize(ti),
                    },
                )?;
                if out.infeasible {
                    return Err(self.clarabel_infeasible(blocks, n, ti, r, out.status));
                }
                if !out.solved {
                    return Err((
                        SynthesisFailure::from_clarabel(
                            Stage::GammaMin,
                            out.status,
                            design.time_limit,
                        ),
                        format!(
                            "Clarabel stopped with status {} while computing γ_min(r) for r = {}; \
                             try a decay rate closer to 1 or rescale the model",
                            out.status,
                            r.unwrap_or(1.0)
                        ),
                    ));
                }
                (out.x, false)
            }
        };
        let _ = barrier_used;
        let t_min = x_min[ti].max(0.0);
        let gmin = t_min.sqrt();
        let t_c = ((1.0 + design.backoff) * gmin).powi(2);
        if !(t_c.is_finite()) {
            return Err((
                SynthesisFailure::Solver {
                    stage: Stage::GammaMin,
                    cause: SolverCause::NonFinite { item: "γ" },
                },
                format!("γ_min(r) is not finite ({gmin})"),
            ));
        }
        reached.min_point = Some((x_min.clone(), t_c));
        // Step 4: the analytic center at fixed t, started at the γ_min point
        // with t raised (strictly feasible when δ > 0), or at a max-margin point.
        let mut fixed = blocks.to_vec();
        for b in &mut fixed {
            b.fix_variable(ti, t_c);
        }
        let free: Vec<usize> = (0..n).filter(|&k| k != ti).collect();
        let reduce = |x: &[f64]| -> Vec<f64> { free.iter().map(|&k| x[k]).collect() };
        // The warm start: the centered iterate of the γ_min path with the largest
        // t ≤ t_c (the center of its slice; raising t keeps it strictly feasible),
        // else the γ_min point.
        let warm = path
            .iter()
            .filter(|x| x[ti] <= t_c)
            .max_by(|a, b| a[ti].total_cmp(&b[ti]))
            .map(|x| reduce(x))
            .filter(|x| center::strictly_feasible(&fixed, x).is_ok());
        let mut start = warm.unwrap_or_else(|| reduce(&x_min));
        let max_margin = ConicProblem {
            n_vars: n,
            blocks,
            margin: 0.0,
            lower_bounds: vec![],
            equalities: vec![(ti, t_c)],
            objective: ConicObjective::MaxMargin,
        };
        if center::strictly_feasible(&fixed, &start).is_err() {
            let mm = self.clarabel(Stage::Interior, &max_margin)?;
            if !mm.solved || !(mm.margin_value > 0.0) {
                return Err((
                    SynthesisFailure::Solver {
                        stage: Stage::Interior,
                        cause: if mm.solved {
                            SolverCause::NoInteriorPoint
                        } else {
                            SolverCause::Clarabel(mm.status)
                        },
                    },
                    format!(
                        "no strictly feasible point at γ = (1 + δ)·γ_min = {:.6} (Clarabel: \
                         {}, margin {:.3e}); try a larger backoff δ",
                        t_c.sqrt(),
                        mm.status,
                        mm.margin_value
                    ),
                ));
            }
            start = reduce(&mm.x);
        }
        // Renumber variables of the fixed blocks to the reduced vector.
        let mut map = vec![usize::MAX; n];
        for (j, &k) in free.iter().enumerate() {
            map[k] = j;
        }
        for b in &mut fixed {
            for (k, _) in &mut b.terms {
                *k = map[*k];
            }
        }
        let center_cap = design.max_iterations.unwrap_or(200).min(200);
        let deadline = self.deadline();
        let nw = match center::analytic_center_until(&fixed, &start, 1e-9, center_cap, deadline) {
            Ok(nw) => nw,
            // Started next to the boundary the Hessian can be numerically
            // singular: restart from Clarabel's max-margin point at the same t.
            Err(first) => {
                let mm = self.clarabel(Stage::Center, &max_margin)?;
                let retry = if mm.solved && mm.margin_value > 0.0 {
                    center::analytic_center_until(
                        &fixed,
                        &reduce(&mm.x),
                        1e-9,
                        center_cap,
                        deadline,
                    )
                } else {
                    Err(first.clone())
                };
                retry.map_err(|e| {
                    (
                        SynthesisFailure::Solver {
                            stage: Stage::Center,
                            cause: SolverCause::Newton(e.clone()),
                        },
                        format!(
                            "the analytic center (Newton) did not converge: {first:?}, then \
                             {e:?} from a max-margin start; with a decay rate r the feasible \
                             set is bounded, so try r further from 1 or a larger backoff δ"
                        ),
                    )
                })?
            }
        };
        let mut x = vec![0.0; n];
        for (j, &k) in free.iter().enumerate() {
            x[k] = nw.v[j];
        }
        x[ti] = t_c;
        Ok(Centered {
            x,
            gamma_min: gmin,
            newton: nw,
        })
    }

    /// Whether the LMI at decay rate `r` has a strictly feasible point (phase I):
    /// `Ok(Some(point))`, `Ok(None)` (proven infeasible), or undecided.
    fn feasible_at(&mut self, r: Option<f64>) -> Result<Option<Vec<f64>>, barrier::BarrierError> {
        let p = self.problem(self.work, r);
        match self.barrier_point(Stage::DecayRate, &p.blocks(), p.n_vars(), p.t_index()) {
            Ok((x, _)) => Ok(Some(x)),
            Err(barrier::BarrierError::Infeasible) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The per-problem decay rate after `r0` was proven infeasible: the published
    /// LMI (`r = 1`) first (infeasible there is the proof), then a bisection on
    /// `−log10(1 − r)` for the best `r*`, backed off to `1 − (1 − r*)/2`.
    fn decay_search(&mut self, r0: f64) -> Result<(DecaySearch, Vec<f64>), StepError> {
        let mut runs = 1;
        let at_one = match self.feasible_at(None) {
            Ok(Some(x)) => x,
            Ok(None) => {
                return Err((
                    SynthesisFailure::Infeasible(proof(self.design, self.ln, None)),
                    infeasible_message(
                        self.design,
                        self.l2,
                        self.ln,
                        &format!(
                            "phase I proved no strictly feasible point exists at r = {r0} and \
                             for the published LMI, r = 1"
                        ),
                    ),
                ))
            }
            Err(e) => {
                // Phase I is undecided at r = 1: Clarabel's dual there may still be
                // a checked proof, and if not, the message says how far it got.
                let p = self.problem(self.work, None);
                if let Some(proof) = self.farkas(Stage::DecayRate, &p.blocks(), p.n_vars(), None)? {
                    return Err(proof);
                }
                return Err((
                    SynthesisFailure::Solver {
                        stage: Stage::DecayRate,
                        cause: SolverCause::Barrier(e.clone()),
                    },
                    format!(
                        "the decay rate r = {r0} is proven infeasible, and the published LMI \
                         (r = 1) is undecided: phase I stopped ({e}){}. Try a smaller σ, another \
                         α_z/β_z, or a graph with a smaller λN/λ2 (the LMI must hold at λ2 and \
                         λN at once)",
                        self.unproven
                            .as_ref()
                            .map_or(String::new(), |u| format!("; {u}"))
                    ),
                ));
            }
        };
        let u = |r: f64| -(1.0 - r).log10();
        let (mut lo, mut hi) = (u(r0), 6.0);
        let mut best: Option<(f64, Vec<f64>)> = None;
        runs += 1;
        if let Ok(Some(x)) = self.feasible_at(Some(1.0 - 10f64.powf(-hi))) {
            best = Some((hi, x));
            for _ in 0..5 {
                if self.remaining() <= 0.0 {
                    break;
                }
                let mid = 0.5 * (lo + hi);
                runs += 1;
                match self.feasible_at(Some(1.0 - 10f64.powf(-mid))) {
                    Ok(Some(x)) => {
                        hi = mid;
                        best = Some((mid, x));
                    }
                    _ => lo = mid,
                }
            }
        }
        Ok(match best {
            Some((h, x)) => {
                let r_best = 1.0 - 10f64.powf(-h);
                let chosen = 1.0 - 0.5 * (1.0 - r_best);
                (
                    DecaySearch {
                        infeasible_at: r0,
                        best: Some(r_best),
                        chosen: Some(chosen),
                        phase1_runs: runs,
                    },
                    x,
                )
            }
            None => (
                DecaySearch {
                    infeasible_at: r0,
                    best: None,
                    chosen: None,
                    phase1_runs: runs,
                },
                at_one,
            ),
        })
    }
}

/// Spectral norm of a matrix (largest singular value).
fn norm2(m: &DMatrix<f64>) -> f64 {
    if m.is_empty() {
        return 0.0;
    }
    m.clone().singular_values().max()
}

/// The norm-bound blocks `c_sg·I − S ≻ 0`, `[[c I, M], [Mᵀ, c I]] ≻ 0` for
/// `M = G1^l, G2^l` (`c_sg`) and `K1^l` (`c_k`), in `p`'s variable layout.
fn bound_blocks(p: &LmiProblem, b: NormBounds) -> Vec<AffineLmi> {
    let mut out = Vec::new();
    let n = p.npsi;
    let mut terms = Vec::new();
    let mut k = 0;
    for j in 0..n {
        for i in 0..=j {
            terms.push((k, vec![(j, i, -1.0)]));
            k += 1;
        }
    }
    out.push(AffineLmi {
        constant: DMatrix::identity(n, n) * b.c_sg,
        terms,
    });
    let n1 = p.nx + p.ny;
    let matrix_bound = |off: usize, rows: usize, cols: usize, c: f64| {
        let mut terms = Vec::new();
        for cc in 0..cols {
            for r in 0..rows {
                terms.push((off + cc * rows + r, vec![(rows + cc, r, 1.0)]));
            }
        }
        AffineLmi {
            constant: DMatrix::identity(rows + cols, rows + cols) * c,
            terms,
        }
    };
    for l in 0..p.s {
        let off = p.vertex_offset(l);
        out.push(matrix_bound(off, n1, n1, b.c_sg));
        out.push(matrix_bound(off + n1 * n1, p.ny, p.ny, b.c_sg));
        out.push(matrix_bound(off + n1 * n1 + p.ny * p.ny, p.nu, n1, b.c_k));
    }
    out
}

/// The bounds `BOUND_FACTOR ×` the norms of `S`, `G`, `K` at the point `x`.
fn bounds_from(p: &LmiProblem, x: &[f64]) -> NormBounds {
    let c = p.unpack(x);
    let mut sg = norm2(&c.s);
    let mut k = 0.0f64;
    for l in 0..p.s {
        sg = sg.max(norm2(&c.g1[l])).max(norm2(&c.g2[l]));
        k = k.max(norm2(&c.k1[l]));
    }
    let c_sg = BOUND_FACTOR * sg;
    let c_k = if k > 1e-12 * sg {
        BOUND_FACTOR * k
    } else {
        c_sg
    };
    NormBounds { c_sg, c_k }
}

/// `F − ε·Diag(F)` for every block: `⪰ 0` iff the Jacobi-scaled smallest
/// eigenvalue is `≥ ε` (a relative margin; affine in the variables).
fn relative_margin(blocks: &[AffineLmi], eps: f64) -> Vec<AffineLmi> {
    blocks
        .iter()
        .map(|b| {
            let mut b = b.clone();
            for i in 0..b.dim() {
                b.constant[(i, i)] *= 1.0 - eps;
            }
            for (_, entries) in &mut b.terms {
                for e in entries.iter_mut() {
                    if e.0 == e.1 {
                        e.2 *= 1.0 - eps;
                    }
                }
            }
            b
        })
        .collect()
}

/// The outcome of the objective-specific part: the accepted answer and how.
struct Outcome {
    accepted: Accepted,
    gamma_min: Option<f64>,
    margin: f64,
    newton: Option<center::NewtonOutcome>,
    step: StepReport,
}

fn step_report(step: DesignStep, why: impl Into<String>, tried: Vec<String>) -> StepReport {
    StepReport {
        step,
        why: why.into(),
        tried,
        norm_bounds: None,
        decay_search: None,
        balancing: None,
        margin: None,
    }
}

/// The `centered` objective with its documented fallbacks (docs/synthesis.md):
/// centered → centered with norm bounds (at a per-problem decay rate if the
/// default one is infeasible) → min-γ with back-off → feasibility.
fn centered_chain<'a>(
    run: &mut Run<'a>,
    balanced: Option<(&'a LpvModel, &'a Balancing)>,
) -> Result<Outcome, StepError> {
    let design = run.design;
    let r0 = design.decay_rate.unwrap_or(DEFAULT_DECAY_RATE);
    let mut tried = Vec::new();
    // Step A: the default path, unchanged (the paper scenario takes it).
    let p = run.problem(run.work, Some(r0));
    let blocks = p.blocks();
    let mut reached = Reached::default();
    let first = run.centered(&p, &blocks, None, &mut reached);
    let mut last_err = match first {
        Ok(c) => match run.accept(p, &c.x) {
            Ok(a) => {
                return Ok(Outcome {
                    accepted: a,
                    gamma_min: Some(c.gamma_min),
                    margin: 0.0,
                    newton: Some(c.newton),
                    step: step_report(
                        DesignStep::Centered,
                        format!(
                            "the default: decay rate r = {r0}, analytic center at (1 + δ)·γ_min"
                        ),
                        vec![],
                    ),
                })
            }
            Err(e) => e,
        },
        Err(e) => e,
    };
    tried.push(format!("centered (r = {r0}): {}", last_err.1));
    let mut proven_infeasible = matches!(last_err.0, SynthesisFailure::Infeasible(_));
    if proven_infeasible && (design.decay_rate.is_some() || design.sigma * run.ln * run.ln >= 1.0) {
        return Err(last_err);
    }
    // A badly scaled model: from here on in balanced coordinates (balance.rs),
    // the default path first. (Not from the start: the deadband of
    // `Balancing::of` lets some well-scaled models through, the paper's among
    // them, whose answer must stay bit for bit the raw one.)
    if let Some((m, b)) = balanced {
        run.work = m;
        run.balance = Some(b);
        if !proven_infeasible {
            let p = run.problem(run.work, Some(r0));
            let blocks = p.blocks();
            reached = Reached::default();
            let again = run.centered(&p, &blocks, None, &mut reached);
            match again.and_then(|c| run.accept(p, &c.x).map(|a| (a, c))) {
                Ok((a, c)) => {
                    return Ok(Outcome {
                        accepted: a,
                        gamma_min: Some(c.gamma_min),
                        margin: 0.0,
                        newton: Some(c.newton),
                        step: step_report(
                            DesignStep::Centered,
                            format!(
                                "the default (decay rate r = {r0}, analytic center at (1 + δ)·\
                                 γ_min), in balanced coordinates"
                            ),
                            tried,
                        ),
                    })
                }
                Err(e) => {
                    tried.push(format!("centered, balanced (r = {r0}): {}", e.1));
                    // Proven infeasible at the default rate only: the decay-rate
                    // search below (r = 1 first) decides, as on the raw path.
                    if e.0.is_infeasible() {
                        if design.decay_rate.is_some() {
                            return Err(e);
                        }
                        proven_infeasible = true;
                    }
                    last_err = e;
                }
            }
        }
    }
    // The default rate is proven infeasible: choose one per problem (a rate the
    // user set is respected, and its infeasibility reported).
    let mut decay_search = None;
    let a_min = reached.min_point.take();
    let mut start_point: Option<Vec<f64>> = a_min.as_ref().map(|(x, _)| x.clone());
    let mut r = Some(r0);
    if proven_infeasible {
        let (search, x) = run.decay_search(r0)?;
        r = search.chosen;
        decay_search = Some(search);
        start_point = Some(x);
    }
    // Step B: the analytic center of the set bounded by norm bounds on S, G, K.
    let p = run.problem(run.work, r);
    let blocks = p.blocks();
    if start_point.is_none() {
        if let Err(e) = run.out_of_time(Stage::Bounds) {
            tried.push(e.1.clone());
            return Err(all_failed(e, &tried));
        }
        match run.barrier_point(Stage::Bounds, &blocks, p.n_vars(), p.t_index()) {
            Ok((x, _)) => start_point = Some(x),
            Err(barrier::BarrierError::Infeasible) => {
                return Err((
                    SynthesisFailure::Infeasible(proof(design, run.ln, r)),
                    infeasible_message(
                        design,
                        run.l2,
                        run.ln,
                        "phase I proved no strictly feasible point exists",
                    ),
                ))
            }
            Err(e) => {
                tried.push(format!("phase I for the norm bounds: {e}"));
                last_err = (
                    SynthesisFailure::Solver {
                        stage: Stage::Bounds,
                        cause: SolverCause::Barrier(e),
                    },
                    "no strictly feasible point to scale the norm bounds from".into(),
                );
            }
        }
    }
    let r_text = r.map_or("r = 1 (published LMI)".to_string(), |r| format!("r = {r}"));
    let why_b = |first: &str| {
        format!(
            "{first}; the norm bounds make the feasible set bounded, so its analytic center exists"
        )
    };
    let first_reason = match &decay_search {
        Some(_) => format!("the default decay rate r = {r0} is proven infeasible; {r_text} chosen"),
        None => format!("the default path failed ({})", last_err.0.status()),
    };
    let mut bounded_min: Option<(Vec<f64>, f64, LmiProblem)> = None;
    let mut bounds_used = None;
    if let Some(x0) = &start_point {
        let bounds = bounds_from(&p, x0);
        bounds_used = Some(bounds);
        let mut all = blocks.clone();
        all.extend(bound_blocks(&p, bounds));
        let mut reached = Reached::default();
        let attempt = run
            .out_of_time(Stage::Center)
            .and_then(|_| run.centered(&p, &all, Some(x0), &mut reached));
        match attempt.and_then(|c| run.accept(p.clone(), &c.x).map(|a| (a, c))) {
            Ok((a, c)) => {
                let mut st = step_report(
                    DesignStep::CenteredBounded,
                    why_b(&first_reason),
                    tried.clone(),
                );
                st.norm_bounds = Some(bounds);
                st.decay_search = decay_search;
                return Ok(Outcome {
                    accepted: a,
                    gamma_min: Some(c.gamma_min),
                    margin: 0.0,
                    newton: Some(c.newton),
                    step: st,
                });
            }
            Err(e) => {
                tried.push(format!("centered-bounded ({r_text}): {}", e.1));
                if e.0.is_infeasible() {
                    return Err(e);
                }
                last_err = e;
            }
        }
        if let Some((x, t_c)) = reached.min_point {
            bounded_min = Some((x, t_c, p.clone()));
        }
    }
    // Step C: the (bounded) min-γ point with t raised to ((1 + δ)·γ_min)²
    // (step A's min-t point when step B did not get that far at the same r).
    let step_c = bounded_min.or_else(|| {
        a_min
            .filter(|_| decay_search.is_none())
            .map(|(x, t)| (x, t, run.problem(run.work, Some(r0))))
    });
    if let Some((mut x, t_c, p)) = step_c {
        let ti = p.t_index();
        x[ti] = x[ti].max(t_c);
        match run.accept(p, &x) {
            Ok(a) => {
                let mut st = step_report(
                    DesignStep::MinGammaBackoff,
                    format!(
                        "{first_reason}; the centered steps failed, the min-γ point with t backed \
                         off to ((1 + δ)·γ_min)² passes the check"
                    ),
                    tried.clone(),
                );
                st.norm_bounds = bounds_used;
                st.decay_search = decay_search.clone();
                return Ok(Outcome {
                    accepted: a,
                    gamma_min: Some(t_c.sqrt() / (1.0 + design.backoff)),
                    margin: 0.0,
                    newton: None,
                    step: st,
                });
            }
            Err(e) => {
                tried.push(format!("min-gamma-backoff: {}", e.1));
                last_err = e;
            }
        }
    }
    // Step D: a strictly feasible point of the published LMI (r = 1), or at
    // the decay rate the user set (which is respected: its answer must pass
    // the check of the design's problem).
    match feasibility(run, design.decay_rate) {
        Ok((a, eps, note)) => {
            let mut st = step_report(
                DesignStep::Feasibility,
                format!(
                    "{first_reason}; the centered and min-γ steps failed, a point of the {} \
                     with a relative margin passes the check",
                    design
                        .decay_rate
                        .map_or("published LMI (r = 1)".to_string(), |r| format!(
                            "LMI at the decay rate r = {r} you set"
                        ))
                ),
                tried,
            );
            st.decay_search = decay_search;
            st.margin = Some(note);
            Ok(Outcome {
                accepted: a,
                gamma_min: None,
                margin: eps,
                newton: None,
                step: st,
            })
        }
        Err(e) => {
            tried.push(format!("feasibility: {}", e.1));
            if e.0.is_infeasible() {
                return Err(e);
            }
            let _ = last_err;
            Err(all_failed(e, &tried))
        }
    }
}

fn all_failed(last: StepError, tried: &[String]) -> StepError {
    (
        last.0,
        format!(
            "no step produced a certified controller: {}",
            tried.join("; ")
        ),
    )
}

/// A strictly feasible point of the LMI at decay rate `r` that passes the
/// check: the relative margins [`RELATIVE_MARGINS`] in turn (Clarabel, no
/// objective). Returns the answer, `ε` and what the margin means.
fn feasibility(run: &mut Run<'_>, r: Option<f64>) -> Result<(Accepted, f64, String), StepError> {
    let p = run.problem(run.work, r);
    let blocks = p.blocks();
    let (n, ti) = (p.n_vars(), p.t_index());
    let mut tried = Vec::new();
    for eps in RELATIVE_MARGINS {
        let rel = relative_margin(&blocks, eps);
        let out = run.clarabel(
            Stage::Feasibility,
            &ConicProblem {
                n_vars: n,
                blocks: &rel,
                margin: 0.0,
                lower_bounds: vec![(ti, 0.0)],
                equalities: vec![],
                objective: ConicObjective::Feasibility,
            },
        )?;
        if out.infeasible {
            let e = run.clarabel_infeasible(&blocks, n, ti, r, out.status);
            if e.0.is_infeasible() {
                return Err(e);
            }
            // Infeasible at ε is infeasible at every larger ε.
            tried.push(format!(
                "ε = {eps:e}: {} (larger margins not tried)",
                out.status
            ));
            break;
        }
        if !out.solved {
            // A larger ε only shrinks the feasible set: it helps an answer
            // the check refused, not a solve that failed (every larger margin
            // failed the same way on the campaign's models, at the cost of a
            // Clarabel solve each).
            tried.push(format!(
                "ε = {eps:e}: {} (larger margins not tried)",
                out.status
            ));
            break;
        }
        match run.accept(p.clone(), &out.x) {
            Ok(a) => {
                let note = format!(
                    "relative margin ε = {eps:e}: every LMI was solved as F − ε·Diag(F) ⪰ 0, \
                     i.e. Jacobi-scaled smallest eigenvalue ≥ ε; the check certifies {:.3e} > \
                     {CERT_TOL:e}",
                    a.report.min_lmi_scaled_eigenvalue
                );
                return Ok((a, eps, note));
            }
            Err(e) => tried.push(format!("ε = {eps:e}: {} ({})", out.status, e.0.status())),
        }
    }
    Err((
        SynthesisFailure::CheckFailed {
            items: tried.clone(),
        },
        format!(
            "no answer passed the independent check ({}); the margins are below what the \
             solver can certify. Try the `centered` objective",
            tried.join("; ")
        ),
    ))
}

/// The `feasibility` and `min-gamma` objectives (as requested by the design).
fn other_objective(run: &mut Run<'_>) -> Result<Outcome, StepError> {
    let design = run.design;
    let decay = design.effective_decay_rate();
    let p = run.problem(run.work, decay);
    let n = p.n_vars();
    let ti = p.t_index();
    let blocks = p.blocks();
    let default_margin = if design.objective == Objective::Feasibility {
        1e-10
    } else {
        1e-9
    };
    let mut margin = design.margin.unwrap_or(default_margin);
    let mut tried = Vec::new();
    let step = if design.objective == Objective::Feasibility {
        DesignStep::Feasibility
    } else {
        DesignStep::MinGamma
    };
    let absolute = |m: f64| {
        format!(
            "absolute margin ε = {m:e}: every LMI was solved as F ⪰ εI; the check certifies the \
             Jacobi-scaled smallest eigenvalue > {CERT_TOL:e}"
        )
    };
    // min-γ: the barrier method first (strictly feasible iterates, a
    // certified gap); Clarabel with margin back-off when it reports trouble
    // (e.g. without a decay rate the feasible set is unbounded).
    if design.objective == Objective::MinGamma {
        let shifted: Vec<AffineLmi> = blocks
            .iter()
            .map(|b| {
                let mut b = b.clone();
                for i in 0..b.dim() {
                    b.constant[(i, i)] -= margin;
                }
                b
            })
            .collect();
        if let Ok(b) = run.barrier_min(Stage::Feasibility, &shifted, n, ti, None) {
            if let Ok(a) = run.accept(p.clone(), &b.x) {
                run.barrier_report = Some((b.iterations, b.seconds, b.gap));
                let mut st = step_report(step, "the requested objective", vec![]);
                st.margin = Some(absolute(margin));
                return Ok(Outcome {
                    accepted: a,
                    gamma_min: None,
                    margin,
                    newton: None,
                    step: st,
                });
            }
        }
    }
    loop {
        let objective = if design.objective == Objective::Feasibility {
            ConicObjective::Feasibility
        } else {
            ConicObjective::Minimize(ti)
        };
        let lower = if design.objective == Objective::Feasibility {
            vec![(ti, margin)]
        } else {
            vec![]
        };
        let out = run.clarabel(
            Stage::Feasibility,
            &ConicProblem {
                n_vars: n,
                blocks: &blocks,
                margin,
                lower_bounds: lower,
                equalities: vec![],
                objective,
            },
        )?;
        if out.infeasible {
            return Err(run.clarabel_infeasible(&blocks, n, ti, decay, out.status));
        }
        let accepted = if out.solved {
            run.accept(p.clone(), &out.x).ok()
        } else {
            None
        };
        tried.push(format!("ε = {margin:e}: {}", out.status));
        if let Some(a) = accepted {
            let mut st = step_report(step, "the requested objective", vec![]);
            st.margin = Some(absolute(margin));
            return Ok(Outcome {
                accepted: a,
                gamma_min: None,
                margin,
                newton: None,
                step: st,
            });
        }
        if design.objective == Objective::Feasibility {
            // The published absolute margin failed: relative margins, which are
            // what the check certifies.
            return match feasibility(run, decay) {
                Ok((a, eps, note)) => {
                    let mut st = step_report(
                        step,
                        format!(
                            "the requested objective; the published absolute margin ε = \
                             {margin:e} did not pass the check, a relative one did"
                        ),
                        tried,
                    );
                    st.margin = Some(note);
                    Ok(Outcome {
                        accepted: a,
                        gamma_min: None,
                        margin: eps,
                        newton: None,
                        step: st,
                    })
                }
                Err((f, m)) => Err((f, format!("{m}; before: {}", tried.join("; ")))),
            };
        }
        // Back off: the answer violates ⪰ εI by the solver's tolerance.
        margin = if margin < 1e-8 { 1e-8 } else { margin * 100.0 };
        if margin > 1e-3 {
            return Err((
                SynthesisFailure::CheckFailed {
                    items: tried.clone(),
                },
                format!(
                    "no answer passed the independent check ({}); the margins are below what \
                     the solver can certify. Try the `centered` objective",
                    tried.join("; ")
                ),
            ));
        }
    }
}

/// Synthesizes gain-scheduled vertex gains for `model` on `graph` (paper §IV).
///
/// Returns a controller only if it passes the independent check (in the
/// model's own coordinates); infeasibility, solver trouble, limits and failed
/// checks are [`Error::Synthesis`] with a typed [`SynthesisFailure`] and a
/// plain-language message. A model that fails the PBH tests of
/// [`LpvModel::check_stabilizable`] is an input error ([`Error::Model`]) before
/// any LMI is solved. See docs/synthesis.md for the steps and fallbacks.
pub fn synthesize(model: &LpvModel, graph: &Graph, design: &Design) -> Result<Synthesis> {
    model.validate()?;
    design.validate()?;
    let started = Instant::now();
    let (l2, ln) = graph.lambda2_lambda_n()?;
    if !(l2 > 1e-12) {
        return Err(Error::Graph(format!(
            "λ2 = {l2:e}: the graph is not connected"
        )));
    }
    let balance = Balancing::of(model);
    let balanced = balance.as_ref().map(|b| b.apply(model));
    balanced.as_ref().unwrap_or(model).check_stabilizable()?;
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
    };
    let out = match design.objective {
        Objective::Centered => centered_chain(&mut run, balanced.as_ref().zip(balance.as_ref())),
        // As requested, in the given coordinates; a badly scaled model that
        // fails there is solved again in balanced coordinates.
        Objective::Feasibility | Objective::MinGamma => match other_objective(&mut run) {
            Err(e) if !e.0.is_infeasible() && balanced.is_some() => {
                run.work = balanced.as_ref().unwrap_or(model);
                run.balance = balance.as_ref();
                other_objective(&mut run).map_err(|(f, m)| {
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
    .map_err(|(f, m)| match (&f, run.limit_hit) {
        // Nothing certified and a limit stopped a solver on the way: that limit
        // is the reason to report (a proof of infeasibility stays one).
        (f0, Some((stage, limit))) if !f0.is_infeasible() => {
            let what = match limit {
                Limit::Iterations { max } => format!("max_iterations = {max}"),
                Limit::Time { seconds } => format!("time_limit = {seconds} s"),
                Limit::ClarabelIterations => "Clarabel's iteration limit".to_string(),
            };
            into_error((
                SynthesisFailure::Limit { stage, limit },
                format!("{m} [limit reached: {what}, first in {}]", stage.name()),
            ))
        }
        _ => into_error((f, m)),
    })?;
    let used_balance = run.balance.is_some();
    let Outcome {
        accepted,
        gamma_min,
        margin,
        newton,
        mut step,
    } = out;
    step.balancing = if used_balance { balance.clone() } else { None };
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
    Ok(Synthesis {
        objective: design.objective,
        gamma: cert.t.sqrt(),
        gamma_min,
        decay_rate: problem.decay_rate,
        gains,
        lambda2: l2,
        lambda_n: ln,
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
        solve_seconds: started.elapsed().as_secs_f64(),
        problem,
    })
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
