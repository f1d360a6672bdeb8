//! What a synthesis returns besides the gains: the solver bookkeeping, the
//! design step that produced the controller and why.

use super::failure::SolverStatus;
use super::{Balancing, Certificate, CheckReport, LmiProblem, Objective};
use crate::gains::Gains;
use nalgebra::DMatrix;
use serde::Serialize;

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

pub(super) fn step_report(
    step: DesignStep,
    why: impl Into<String>,
    tried: Vec<String>,
) -> StepReport {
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
