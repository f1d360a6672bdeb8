//! Why a synthesis produced no certified controller, as a type.
//!
//! This module imports nothing of the crate: [`crate::error::Error`] carries a
//! [`SynthesisFailure`] and [`crate::synthesis`] produces one, so both build on it
//! and neither on the other (docs/architecture.md, "Direction"). Its items are
//! public as `etfc::synthesis::{SynthesisFailure, …}` and, for the solvers'
//! errors, `etfc::synthesis::solver::{barrier::BarrierError, center::NewtonError}`.
//!
//! Callers decide from [`SynthesisFailure`] (never from the text of a message):
//! the LMI is infeasible with a proof, a solver failed with its status, a time
//! or iteration limit was hit, or the answer failed the independent check. The
//! plain-language explanation travels next to it in
//! [`crate::Error::Synthesis`]'s `message`.

pub use clarabel::solver::SolverStatus;

/// A synthesis failure (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SynthesisFailure {
    /// The LMI has no solution, and this is proven.
    Infeasible(InfeasibilityProof),
    /// A solver stopped without an answer at some step.
    Solver {
        /// Which step of the synthesis.
        stage: Stage,
        /// What the solver reported.
        cause: SolverCause,
    },
    /// An iteration or time limit was reached.
    Limit {
        /// Which step of the synthesis.
        stage: Stage,
        /// Which limit.
        limit: Limit,
    },
    /// The answer did not pass the independent check; one entry per failed item.
    CheckFailed {
        /// The failed items, in words.
        items: Vec<String>,
    },
}

/// Why the LMI is known to have no solution.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum InfeasibilityProof {
    /// The e→η̂ block `[[I, −λI], [−λI, σ⁻¹I]]` needs `σ·λN² < 1`.
    TriggerBlock {
        /// The value of `σ·λN²` (≥ 1).
        sigma_lambda_n2: f64,
    },
    /// The barrier method's phase I found a dual certificate that the largest
    /// margin is negative (for the LMI with the given decay rate; `None` = the
    /// published LMI, `r = 1`).
    PhaseOne {
        /// The decay rate of the LMI that was proven infeasible.
        decay_rate: Option<f64>,
    },
    /// Clarabel's dual (max-margin solve) is a Farkas certificate that passed
    /// the independent check of [`crate::synthesis::solver::farkas::check`]: no solution with
    /// `‖v‖₂ < radius` (in the coordinates solved, balanced if the model was).
    Farkas {
        /// The decay rate of the LMI that was proven infeasible (`None` = the
        /// published LMI, `r = 1`, hence every `r ≤ 1`).
        decay_rate: Option<f64>,
        /// The radius of the ball without solutions (≥ [`crate::synthesis::solver::farkas::FARKAS_RADIUS`]).
        radius: f64,
        /// The number of the LMI's recession directions whose face the
        /// certificate was restricted to ([`crate::synthesis::solver::farkas::certify_on_face`];
        /// 0: Clarabel's dual, projected, without facial reduction).
        face_directions: usize,
    },
}

impl InfeasibilityProof {
    /// The kind of proof, in words.
    pub fn kind(&self) -> &'static str {
        match self {
            InfeasibilityProof::TriggerBlock { .. } => "σ·λN² ≥ 1",
            InfeasibilityProof::PhaseOne { .. } => "phase-I dual certificate",
            InfeasibilityProof::Farkas { .. } => "Farkas certificate from Clarabel",
        }
    }
}

/// A solver's report.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SolverCause {
    /// Clarabel stopped with this status (neither solved nor a proven infeasibility).
    Clarabel(SolverStatus),
    /// Clarabel rejected its settings or the problem data.
    ClarabelSetup(String),
    /// The barrier method gave up.
    Barrier(BarrierError),
    /// The analytic center's Newton iteration failed.
    Newton(NewtonError),
    /// Clarabel reports primal infeasibility, but neither σ·λN² ≥ 1 nor the
    /// barrier's phase I proves it (e.g. a badly scaled model).
    UnprovenInfeasibility(SolverStatus),
    /// No strictly feasible point at the backed-off `γ` (max-margin solve).
    NoInteriorPoint,
    /// A value that must be finite is not (a gain, the certificate, `γ`).
    NonFinite {
        /// Which value.
        item: &'static str,
    },
    /// `G1` is singular at a vertex (1-based): no gains `K1·G1⁻¹`.
    SingularG1 {
        /// The vertex.
        vertex: usize,
    },
}

/// Which limit was reached.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Limit {
    /// Clarabel's iteration limit.
    ClarabelIterations,
    /// The wall-time budget of the synthesis ([`crate::synthesis::Design::time_limit`],
    /// default [`crate::synthesis::TIME_LIMIT_SECONDS`]).
    Time {
        /// The budget, seconds.
        seconds: f64,
    },
    /// The per-call iteration limit [`crate::synthesis::Design::max_iterations`] (Clarabel's
    /// interior-point iterations, the barrier method's and the center's Newton
    /// iterations).
    Iterations {
        /// The limit.
        max: usize,
    },
    /// The synthesis-wide budget of Clarabel's work
    /// ([`crate::synthesis::Design::work_budget`]): the sum over all
    /// Clarabel iterations of one synthesis of the entries of their KKT
    /// system's dense blocks, `(Σ_j d_j² + n²)·10⁻⁶`
    /// ([`crate::synthesis::solver::conic::kkt_work`]). Deterministic:
    /// it does not depend on the machine or its load.
    Work {
        /// The budget, in the units of [`crate::synthesis::solver::conic::kkt_work`].
        budget: f64,
    },
}

/// The step of the synthesis in which something failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Stage {
    /// The best decay rate (bisection on `r`).
    DecayRate,
    /// `γ_min(r)`: minimize `t`.
    GammaMin,
    /// A strictly feasible point at the backed-off `γ`.
    Interior,
    /// The analytic center.
    Center,
    /// The published feasibility problem.
    Feasibility,
    /// The structural norm bounds of the fallback.
    Bounds,
    /// Reading off the gains.
    Gains,
    /// The gains-only certificate of [`crate::verify`].
    Verification,
}

impl SynthesisFailure {
    /// The machine-readable status word (`infeasible`, `solver-failure`,
    /// `limit-reached`, `check-failed`), as in the CLI's JSON.
    pub fn status(&self) -> &'static str {
        match self {
            SynthesisFailure::Infeasible(_) => "infeasible",
            SynthesisFailure::Solver { .. } => "solver-failure",
            SynthesisFailure::Limit { .. } => "limit-reached",
            SynthesisFailure::CheckFailed { .. } => "check-failed",
        }
    }

    /// Whether the failure is a proof that the LMI has no solution.
    pub fn is_infeasible(&self) -> bool {
        matches!(self, SynthesisFailure::Infeasible(_))
    }

    /// A Clarabel outcome that is neither solved nor (almost) primal infeasible.
    pub(crate) fn from_clarabel(stage: Stage, status: SolverStatus, seconds: f64) -> Self {
        match status {
            SolverStatus::MaxIterations => SynthesisFailure::Limit {
                stage,
                limit: Limit::ClarabelIterations,
            },
            SolverStatus::MaxTime => SynthesisFailure::Limit {
                stage,
                limit: Limit::Time { seconds },
            },
            s => SynthesisFailure::Solver {
                stage,
                cause: SolverCause::Clarabel(s),
            },
        }
    }
}

impl Stage {
    /// A short name for messages and reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::DecayRate => "decay rate",
            Stage::GammaMin => "γ_min(r)",
            Stage::Interior => "interior point at (1 + δ)·γ_min",
            Stage::Center => "analytic center",
            Stage::Feasibility => "feasibility",
            Stage::Bounds => "norm bounds",
            Stage::Gains => "gains",
            Stage::Verification => "gains-only certificate",
        }
    }
}

/// Why the barrier method ([`crate::synthesis::solver::barrier`]) gave up (the
/// caller then falls back to Clarabel).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum BarrierError {
    /// Phase I converged to a margin ≈ 0: no strictly feasible point found, and
    /// infeasibility not proved either.
    NoStrictlyFeasiblePoint,
    /// Phase I proved that the largest margin `max_v min_i λ_min(F_i(v))` is
    /// negative (for every `v` with `v_obj ≤ 10¹²·max(1, |v₀_obj|)`).
    Infeasible,
    /// The iteration stalled (iteration limits, an unbounded barrier, a
    /// diverging iterate, invalid input, non-finite values).
    Stalled(String),
    /// Phase I claimed infeasibility, but its dual point, checked on its own,
    /// excludes solutions only within `‖v‖₂ < radius`, short of the `required`
    /// radius of a proof (the Newton system was solved inexactly): no point of
    /// the blocks lies in that ball, and nothing is said outside it.
    Excluded {
        /// The radius the checked dual excludes.
        radius: f64,
        /// The radius a proof needs (phase I's bound on the objective).
        required: f64,
    },
    /// The Newton system (the Hessian) is numerically singular.
    Singular,
    /// The Newton-iteration limit was reached (the limit and where).
    IterationLimit(String),
    /// The deadline passed (how long it ran and where it was).
    TimeLimit(String),
}

impl std::fmt::Display for BarrierError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BarrierError::NoStrictlyFeasiblePoint => {
                write!(f, "phase I found no strictly feasible point")
            }
            BarrierError::Infeasible => write!(f, "phase I proved the LMIs infeasible"),
            BarrierError::Stalled(m) => write!(f, "the barrier method stalled: {m}"),
            BarrierError::Excluded { radius, required } => write!(
                f,
                "the barrier method stalled: phase I's certificate of infeasibility did not \
                 pass its check: it excludes solutions only within ‖v‖₂ < {radius:.3e}, not \
                 {required:.1e} (the Newton system was solved inexactly)"
            ),
            BarrierError::Singular => write!(f, "the Newton system is singular"),
            BarrierError::IterationLimit(m) => {
                write!(f, "the barrier method reached its iteration limit: {m}")
            }
            BarrierError::TimeLimit(m) => {
                write!(f, "the barrier method reached its time limit: {m}")
            }
        }
    }
}

impl std::error::Error for BarrierError {}

/// Why the analytic center's Newton iteration
/// ([`crate::synthesis::solver::center`]) failed.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum NewtonError {
    /// The starting point is not strictly feasible (`block` is the first failing LMI).
    InfeasibleStart {
        /// Index of the first block that is not positive definite.
        block: usize,
    },
    /// The Hessian is singular: the feasible set is unbounded in some direction.
    SingularHessian,
    /// No convergence within the iteration limit.
    NoConvergence {
        /// Decrement at the last iterate.
        decrement: f64,
    },
    /// The deadline passed before convergence.
    TimeLimit {
        /// Newton iterations done.
        iterations: usize,
        /// Decrement at the last iterate.
        decrement: f64,
    },
}
