//! The design parameters of a synthesis (scenario section `[design]`) and the
//! objective, with their ranges and the LMI problem they define.

use super::LmiProblem;
#[cfg(doc)]
use super::{barrier, conic, solver, Limit, SynthesisFailure};
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::model::LpvModel;
use serde::{Deserialize, Serialize};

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
    /// speed and load, so it is only the safety net for pathological inputs:
    /// the deterministic [`Self::work_budget`] and the iteration limits end
    /// every model of the campaign first (docs/synthesis.md §3, "Bounded time").
    pub time_limit: f64,
    /// Iteration limit of every solver call (None: Clarabel
    /// [`conic::MAX_ITERATIONS`] interior-point iterations per solve, the
    /// barrier method [`barrier::MAX_NEWTON`] Newton iterations per call, the
    /// analytic center 200). When a limit stops a call and no later step
    /// certifies a controller, the synthesis fails with
    /// [`SynthesisFailure::Limit`] naming it. Deterministic: the same limit gives
    /// the same answer on every machine.
    pub max_iterations: Option<usize>,
    /// Budget of one synthesis for Clarabel's work (default
    /// [`conic::CLARABEL_WORK_BUDGET`]; `f64::INFINITY`: none): the sum over
    /// all its Clarabel iterations (the interior Farkas certificate's
    /// included) of [`conic::kkt_work`], the entries of their KKT system's
    /// dense blocks in units of 10⁶. A solve gets only the iterations that
    /// fit in what is left, and one that would not get any is not started;
    /// reaching it is [`SynthesisFailure::Limit`] with [`Limit::Work`] when no
    /// step certifies. Deterministic: the same budget gives the same answer on
    /// every machine, under any load; the barrier method's and the center's
    /// Newton steps are bounded by their per-call iteration limits instead.
    pub work_budget: f64,
    /// γ_min(r) of the `centered` default path by the primal–dual method
    /// ([`solver::pd`], certified by the barrier method's last step) instead
    /// of the barrier path (false: measured 1.04–2.16× faster than b369218 on
    /// the paper, short of issue 16's 2.5×; docs/performance.md).
    pub primal_dual: bool,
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
            work_budget: super::conic::CLARABEL_WORK_BUDGET,
            primal_dual: false,
        }
    }
}

/// Default decay rate of the `centered` objective.
pub const DEFAULT_DECAY_RATE: f64 = 0.997;

impl Design {
    /// The trigger level and filter of this design, for the simulation of its
    /// loop: a scenario's one home of them.
    pub fn loop_parameters(&self) -> crate::config::LoopParameters {
        crate::config::LoopParameters {
            sigma: self.sigma,
            alpha_z: self.alpha_z,
            beta_z: self.beta_z,
            include_disturbance: self.include_disturbance,
        }
    }

    /// Validates ranges; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        // σ and the filter: checked where the simulation checks them too.
        self.loop_parameters().validate()?;
        if !self.backoff.is_finite() {
            return Err(Error::design(
                "backoff",
                format!("must be finite (got {})", self.backoff),
            ));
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
        if !(self.work_budget >= 0.0) {
            return Err(Error::design(
                "work_budget",
                format!("must be ≥ 0 (got {})", self.work_budget),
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
/// ([`Limit::Time`]). A safety net: the deterministic limits bind first on
/// every CI campaign model (Clarabel's work, [`conic::CLARABEL_WORK_BUDGET`];
/// iterations, Clarabel 200 per solve, [`barrier::MAX_NEWTON`], 200 Newton
/// steps for the center).
pub const TIME_LIMIT_SECONDS: f64 = 20.0;
