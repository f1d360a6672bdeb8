//! Controller synthesis: the paper's LMI (M4i1)/(M4i3), of the size of ONE agent,
//! solved with Clarabel and checked independently (paper §IV, SPEC §4).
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
//! 4. the analytic centre of `{LMI_i ≻ 0, S ≻ 0}` at that `t`, by damped Newton
//!    ([`center`]): unique, so the same gains from every solver and start.
//!
//! With `r = 0.997`, `δ = 0.3` this reproduces the paper's table (see README).
//!
//! # Beyond the paper: stabilizing the agreement mode
//!
//! (M4i1) holds at λ2 and λN only; the agreement mode (λ1 = 0, the formation's
//! centroid) is governed by `A(θ) + B_u(θ) F_x(θ)`, which it does not constrain
//! (the check reports its spectral radius and warns when it is ≥ 1). With
//! [`Design::stabilize_agreement`] every solve (barrier, Clarabel, analytic
//! centre) also gets the agreement LMIs of [`lmi`] in the same `G1`, `K1` and one
//! new `Q`, and the check verifies them. Off by default and for the paper scenario.

pub mod barrier;
pub mod center;
pub mod check;
pub mod conic;
pub mod lmi;

pub use check::{CheckReport, CERT_TOL};
pub use lmi::{AffineLmi, Certificate, LmiProblem};

use crate::error::{Error, Result};
use crate::gains::{Gains, VertexGains};
use crate::graph::Graph;
use crate::model::LpvModel;
use conic::{ConicObjective, ConicOutcome, ConicProblem};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The synthesis objective (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// Decay rate, γ_min(r), back-off δ, analytic centre: unique (the default).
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
    /// the agreement LMIs of [`lmi`] (beyond the paper; false as published).
    pub stabilize_agreement: bool,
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
        }
    }
}

/// Relative accuracy of γ_min(r)'s certified duality gap in the barrier method.
pub const BARRIER_TOL: f64 = 1e-9;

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
    /// Status of the last Clarabel solve.
    pub status: String,
    /// Interior-point iterations over all Clarabel solves.
    pub iterations: u32,
    /// Number of Clarabel solves (back-offs and phase-I included).
    pub solves: usize,
    /// Wall time inside Clarabel (set-up and solve), seconds.
    pub seconds: f64,
    /// Newton iterations of the centring step (0 for other objectives).
    pub newton_iterations: usize,
    /// Final Newton decrement (NaN for other objectives).
    pub newton_decrement: f64,
    /// The margin ε of the accepted solve (0 for `centered`).
    pub margin: f64,
    /// Which method found the minimum of t: `barrier` (centred objective, with
    /// a certified duality gap), or `clarabel`.
    pub method: String,
    /// Newton iterations of the barrier method (0 when Clarabel was used).
    pub barrier_iterations: usize,
    /// Wall time of the barrier method, seconds.
    pub barrier_seconds: f64,
    /// Certified duality gap of γ_min² from the barrier method (NaN otherwise).
    pub barrier_gap: f64,
}

/// A certified controller.
#[derive(Debug, Clone)]
pub struct Synthesis {
    /// The objective that produced it.
    pub objective: Objective,
    /// The certified ℓ2 bound `γ = √t`.
    pub gamma: f64,
    /// `γ_min(r)` of the centred objective.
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

fn gains_from(p: &LmiProblem, model: &LpvModel, c: &Certificate, sigma: f64) -> Result<Gains> {
    let mut vertices = Vec::with_capacity(p.s);
    for l in 0..p.s {
        let g1inv = c.g1[l]
            .clone()
            .try_inverse()
            .ok_or_else(|| Error::Synthesis {
                status: "check-failed".into(),
                message: format!("G1 at vertex {} is singular: no gains K1·G1⁻¹", l + 1),
            })?;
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

/// Clarabel says "infeasible": report it as proven only when it is — σ·λN² ≥ 1
/// (the e→η̂ block), or the barrier method's phase I proves it with a dual
/// certificate; otherwise it is a solver failure (badly scaled models can make
/// Clarabel claim infeasibility of a feasible problem).
fn clarabel_infeasible(
    blocks: &[AffineLmi],
    n: usize,
    ti: usize,
    design: &Design,
    l2: f64,
    ln: f64,
    status: &str,
) -> Error {
    let proven = design.sigma * ln * ln >= 1.0
        || matches!(
            barrier::minimize(blocks, n, ti, None, BARRIER_TOL),
            Err(barrier::BarrierError::Infeasible)
        );
    if proven {
        Error::Synthesis {
            status: "infeasible".into(),
            message: infeasible_message(design, l2, ln, status),
        }
    } else {
        Error::Synthesis {
            status: "solver-failure".into(),
            message: format!(
                "Clarabel reports the LMI (M4i1) infeasible ({status}), but this is not proven: \
                 the barrier method's phase I found no certificate of infeasibility. The model \
                 may be badly scaled (entries spanning many decades): try rescaling states, \
                 inputs or outputs to O(1) units"
            ),
        }
    }
}

struct Solves {
    iterations: u32,
    solves: usize,
    seconds: f64,
    last_status: String,
}

impl Solves {
    fn run(&mut self, p: &ConicProblem<'_>) -> Result<ConicOutcome> {
        let out = conic::solve(p).map_err(|m| Error::Synthesis {
            status: "solver-failure".into(),
            message: m,
        })?;
        self.iterations += out.iterations;
        self.solves += 1;
        self.seconds += out.seconds;
        self.last_status = out.status.clone();
        Ok(out)
    }
}

/// Synthesizes gain-scheduled vertex gains for `model` on `graph` (paper §IV).
///
/// Returns a controller only if it passes the independent check; infeasibility,
/// solver trouble and failed checks are [`Error::Synthesis`] with a status and a
/// plain-language message.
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
    let decay = design.effective_decay_rate();
    let p = design.problem(model, l2, ln);
    let n = p.n_vars();
    let ti = p.t_index();
    // (M4i1) at every vertex and λ, the agreement LMIs (if any), S ≻ 0.
    let blocks = p.blocks();
    // The independent check of a packed solution (certificate and Q).
    let passes = |x: &[f64]| {
        let c = p.unpack(x);
        gains_from(&p, model, &c, design.sigma)
            .map(|g| check::check_with_q(model, &p, Some(&c), p.unpack_q(x).as_ref(), &g).passed)
            .unwrap_or(false)
    };
    let mut barrier_report: Option<(usize, f64, f64)> = None;
    let mut solves = Solves {
        iterations: 0,
        solves: 0,
        seconds: 0.0,
        last_status: String::new(),
    };

    let (x, gamma_min, margin, newton) = match design.objective {
        Objective::Centered => {
            // Step 2: γ_min(r), by the path-following barrier method (a certified
            // duality gap), with Clarabel as the fallback when it reports trouble.
            let out = match barrier::minimize(&blocks, n, ti, None, BARRIER_TOL) {
                Ok(b) => {
                    barrier_report = Some((b.iterations, b.seconds, b.gap));
                    ConicOutcome {
                        status: "barrier".into(),
                        solved: true,
                        infeasible: false,
                        iterations: 0,
                        seconds: 0.0,
                        x: b.x,
                        margin_value: 0.0,
                    }
                }
                Err(barrier::BarrierError::Infeasible) => {
                    return Err(Error::Synthesis {
                        status: "infeasible".into(),
                        message: infeasible_message(
                            design,
                            l2,
                            ln,
                            "phase I proved no strictly feasible point exists",
                        ),
                    })
                }
                Err(_) => solves.run(&ConicProblem {
                    n_vars: n,
                    blocks: &blocks,
                    margin: 0.0,
                    lower_bounds: vec![],
                    equalities: vec![],
                    objective: ConicObjective::Minimize(ti),
                })?,
            };
            if out.infeasible {
                return Err(clarabel_infeasible(
                    &blocks,
                    n,
                    ti,
                    design,
                    l2,
                    ln,
                    &out.status,
                ));
            }
            if !out.solved {
                return Err(Error::Synthesis {
                    status: "solver-failure".into(),
                    message: format!(
                        "Clarabel stopped with status {} while computing γ_min(r) for r = {}; \
                         try a decay rate closer to 1 or rescale the model",
                        out.status,
                        decay.unwrap_or(1.0)
                    ),
                });
            }
            let t_min = out.x[ti].max(0.0);
            let gmin = t_min.sqrt();
            let t_c = ((1.0 + design.backoff) * gmin).powi(2);
            // Step 4: the analytic centre at fixed t, started at the γ_min point
            // with t raised (strictly feasible when δ > 0), or at a max-margin point.
            let mut fixed = blocks.clone();
            for b in &mut fixed {
                b.fix_variable(ti, t_c);
            }
            let free: Vec<usize> = (0..n).filter(|&k| k != ti).collect();
            let reduce = |x: &[f64]| -> Vec<f64> { free.iter().map(|&k| x[k]).collect() };
            let mut start = reduce(&out.x);
            if center::strictly_feasible(&fixed, &start).is_err() {
                let mm = solves.run(&ConicProblem {
                    n_vars: n,
                    blocks: &blocks,
                    margin: 0.0,
                    lower_bounds: vec![],
                    equalities: vec![(ti, t_c)],
                    objective: ConicObjective::MaxMargin,
                })?;
                if !mm.solved || !(mm.margin_value > 0.0) {
                    return Err(Error::Synthesis {
                        status: "solver-failure".into(),
                        message: format!(
                            "no strictly feasible point at γ = (1 + δ)·γ_min = {:.6} (Clarabel: \
                             {}, margin {:.3e}); try a larger backoff δ",
                            t_c.sqrt(),
                            mm.status,
                            mm.margin_value
                        ),
                    });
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
            let nw = match center::analytic_center(&fixed, &start, 1e-9, 200) {
                Ok(nw) => nw,
                // Started next to the boundary the Hessian can be numerically
                // singular: restart from Clarabel's max-margin point at the same t.
                Err(first) => {
                    let mm = solves.run(&ConicProblem {
                        n_vars: n,
                        blocks: &blocks,
                        margin: 0.0,
                        lower_bounds: vec![],
                        equalities: vec![(ti, t_c)],
                        objective: ConicObjective::MaxMargin,
                    })?;
                    let retry = if mm.solved && mm.margin_value > 0.0 {
                        center::analytic_center(&fixed, &reduce(&mm.x), 1e-9, 200)
                    } else {
                        Err(first.clone())
                    };
                    retry.map_err(|e| Error::Synthesis {
                        status: "solver-failure".into(),
                        message: format!(
                            "the analytic centre (Newton) did not converge: {first:?}, then \
                             {e:?} from a max-margin start; with a decay rate r the feasible \
                             set is bounded, so try r further from 1 or a larger backoff δ"
                        ),
                    })?
                }
            };
            let mut x = vec![0.0; n];
            for (j, &k) in free.iter().enumerate() {
                x[k] = nw.v[j];
            }
            x[ti] = t_c;
            (x, Some(gmin), 0.0, Some(nw))
        }
        Objective::Feasibility | Objective::MinGamma => {
            let default_margin = if design.objective == Objective::Feasibility {
                1e-10
            } else {
                1e-9
            };
            let mut margin = design.margin.unwrap_or(default_margin);
            let mut tried = Vec::new();
            // min-γ: the barrier method first (strictly feasible iterates, a
            // certified gap); Clarabel with margin back-off when it reports trouble
            // (e.g. without a decay rate the feasible set is unbounded).
            let fast = if design.objective == Objective::MinGamma {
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
                barrier::minimize(&shifted, n, ti, None, BARRIER_TOL)
                    .ok()
                    .map(|b| {
                        barrier_report = Some((b.iterations, b.seconds, b.gap));
                        b.x
                    })
                    .filter(|x| passes(x))
            } else {
                None
            };
            if fast.is_none() {
                barrier_report = None;
            }
            if let Some(x) = fast {
                (x, None, margin, None)
            } else {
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
                    let out = solves.run(&ConicProblem {
                        n_vars: n,
                        blocks: &blocks,
                        margin,
                        lower_bounds: lower,
                        equalities: vec![],
                        objective,
                    })?;
                    if out.infeasible {
                        return Err(clarabel_infeasible(
                            &blocks,
                            n,
                            ti,
                            design,
                            l2,
                            ln,
                            &out.status,
                        ));
                    }
                    let ok = out.solved && passes(&out.x);
                    tried.push(format!("ε = {margin:e}: {}", out.status));
                    if ok {
                        break (out.x, None, margin, None);
                    }
                    // Back off: the answer violates ⪰ εI by the solver's tolerance.
                    margin = if margin < 1e-8 { 1e-8 } else { margin * 100.0 };
                    if margin > 1e-3 {
                        return Err(Error::Synthesis {
                            status: "check-failed".into(),
                            message: format!(
                            "no answer passed the independent check ({}); the margins are below \
                             what the solver can certify. Try the `centered` objective",
                            tried.join("; ")
                        ),
                        });
                    }
                }
            }
        }
    };
    let cert = p.unpack(&x);
    let agreement_q = p.unpack_q(&x);
    let gains = gains_from(&p, model, &cert, design.sigma)?;
    let report = check::check_with_q(model, &p, Some(&cert), agreement_q.as_ref(), &gains);
    if !report.passed {
        return Err(Error::Synthesis {
            status: "check-failed".into(),
            message: format!(
                "the answer failed the independent check: {}",
                report.failures.join("; ")
            ),
        });
    }
    Ok(Synthesis {
        objective: design.objective,
        gamma: cert.t.sqrt(),
        gamma_min,
        decay_rate: decay,
        gains,
        lambda2: l2,
        lambda_n: ln,
        solver: SolverReport {
            status: solves.last_status,
            iterations: solves.iterations,
            solves: solves.solves,
            seconds: solves.seconds,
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
        agreement_q,
        check: report,
        solve_seconds: started.elapsed().as_secs_f64(),
        problem: p,
    })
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
    gains.validate_for(model)?;
    let (l2, ln) = graph.lambda2_lambda_n()?;
    let p = design.problem(model, l2, ln);
    if let Some(c) = certificate {
        let ok = c.fits(&p);
        if !ok {
            return Err(Error::Gains(
                "the certificate's matrix sizes do not fit the scenario".into(),
            ));
        }
    }
    Ok(check::check(model, &p, certificate, gains))
}

/// Dense matrix helper shared with tests: `diag(a, b)`.
pub fn block_diag(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols() + b.ncols());
    m.view_mut((0, 0), a.shape()).copy_from(a);
    m.view_mut(a.shape(), b.shape()).copy_from(b);
    m
}
