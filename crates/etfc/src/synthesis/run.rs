//! The bookkeeping of one synthesis ([`Run`]): its solver calls under the
//! design's limits, the proofs and messages of failures, and the acceptance of
//! an answer by the independent check.

use super::conic::{self, ConicOutcome, ConicProblem};
use super::failure::SolverStatus;
use super::solver::BARRIER_TOL;
use super::{
    barrier, center, check, checked_problem, farkas, AffineLmi, Balancing, Certificate,
    CheckReport, Design, InfeasibilityProof, Limit, LmiProblem, SolverCause, Stage, StepReport,
    SynthesisFailure,
};
use crate::error::Error;
use crate::gains::{Gains, VertexGains};
use crate::model::LpvModel;
use nalgebra::DMatrix;
use std::time::Instant;

pub(super) fn synthesis_error(failure: SynthesisFailure, message: impl Into<String>) -> Error {
    Error::Synthesis {
        failure,
        message: message.into(),
    }
}

/// A failure with its message (not yet an [`Error`]).
pub(super) type StepError = (SynthesisFailure, String);

pub(super) fn into_error(e: StepError) -> Error {
    synthesis_error(e.0, e.1)
}

pub(super) fn gains_from(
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

pub(super) fn infeasible_message(design: &Design, l2: f64, ln: f64, what: &str) -> String {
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
pub(super) fn proof(design: &Design, ln: f64, r: Option<f64>) -> InfeasibilityProof {
    let v = design.sigma * ln * ln;
    if v >= 1.0 {
        InfeasibilityProof::TriggerBlock { sigma_lambda_n2: v }
    } else {
        InfeasibilityProof::PhaseOne { decay_rate: r }
    }
}

/// Why a negative max-margin of Clarabel is not a proof of infeasibility, in
/// words: the margin and the duality gap it stopped at, and the radius within
/// which its checked dual excludes solutions (below the bar of a proof).
pub(super) fn unproven_reason(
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

/// Bookkeeping of one synthesis: the model (original and balanced), the design,
/// the graph's eigenvalues, the Clarabel solves and the time budget.
pub(super) struct Run<'a> {
    pub(super) model: &'a LpvModel,
    pub(super) work: &'a LpvModel,
    pub(super) balance: Option<&'a Balancing>,
    pub(super) design: &'a Design,
    pub(super) l2: f64,
    pub(super) ln: f64,
    pub(super) started: Instant,
    pub(super) iterations: u32,
    pub(super) solves: usize,
    pub(super) seconds: f64,
    pub(super) last_status: Option<SolverStatus>,
    pub(super) barrier_report: Option<(usize, f64, f64)>,
    /// The first limit that stopped a solver call (reported if nothing certifies).
    pub(super) limit_hit: Option<(Stage, Limit)>,
    /// Why the last negative max-margin of Clarabel proved nothing (its margin,
    /// duality gap and the checked radius of its dual), for the failure message.
    pub(super) unproven: Option<String>,
    /// A warm start for γ_min(r) of the default path (packed variables of the
    /// same problem layout, e.g. the answer at a neighbouring σ of a sweep):
    /// used in place of phase I when it is strictly feasible for the blocks,
    /// ignored otherwise. Any strictly feasible start reaches the same γ_min
    /// (to the certified gap) and the same analytic center (to Newton's
    /// tolerance), so it changes the answer only by rounding at that level.
    pub(super) warm: Option<&'a [f64]>,
    /// Clarabel's work so far ([`conic::kkt_work`] per iteration), against
    /// [`Design::work_budget`].
    pub(super) work_used: f64,
}

/// An answer that passed the independent check in the original coordinates.
pub(super) struct Accepted {
    pub(super) cert: Certificate,
    pub(super) q: Option<DMatrix<f64>>,
    pub(super) gains: Gains,
    pub(super) report: CheckReport,
    pub(super) problem: LmiProblem,
}

/// What one centered attempt produced (also on failure: the min-t point).
#[derive(Default)]
pub(super) struct Reached {
    /// The min-t point and `t_c`.
    pub(super) min_point: Option<(Vec<f64>, f64)>,
}

pub(super) struct Centered {
    pub(super) x: Vec<f64>,
    pub(super) gamma_min: f64,
    pub(super) newton: center::NewtonOutcome,
}

impl Run<'_> {
    pub(super) fn remaining(&self) -> f64 {
        self.design.time_limit - self.started.elapsed().as_secs_f64()
    }

    pub(super) fn out_of_time(&self, stage: Stage) -> Result<(), StepError> {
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
    pub(super) fn deadline(&self) -> Option<Instant> {
        std::time::Duration::try_from_secs_f64(self.design.time_limit)
            .ok()
            .and_then(|d| self.started.checked_add(d))
    }

    /// Newton iterations allowed per barrier call.
    pub(super) fn newton_cap(&self) -> usize {
        self.design.max_iterations.unwrap_or(barrier::MAX_NEWTON)
    }

    /// The design's limits for one barrier call.
    pub(super) fn limits(&self) -> barrier::Limits {
        barrier::Limits {
            max_newton: self.newton_cap(),
            deadline: self.deadline(),
        }
    }

    /// Records a barrier error that is an iteration or time limit.
    pub(super) fn note_barrier(&mut self, stage: Stage, e: &barrier::BarrierError) {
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
    pub(super) fn barrier_min(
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
    pub(super) fn barrier_point(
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

    pub(super) fn problem(&self, model: &LpvModel, r: Option<f64>) -> LmiProblem {
        checked_problem(model, self.l2, self.ln, self.design, r)
    }

    pub(super) fn clarabel(
        &mut self,
        stage: Stage,
        p: &ConicProblem<'_>,
    ) -> Result<ConicOutcome, StepError> {
        self.out_of_time(stage)?;
        let max_iter = self
            .design
            .max_iterations
            .map_or(conic::MAX_ITERATIONS, |m| m.min(u32::MAX as usize) as u32);
        // The synthesis-wide work budget (deterministic): the iterations
        // that fit in what is left of it.
        let per_iteration = conic::kkt_work(p);
        let budget = self.design.work_budget;
        let fit = ((budget - self.work_used) / per_iteration).floor();
        let by_budget = fit < f64::from(max_iter);
        if fit < 1.0 {
            self.limit_hit
                .get_or_insert((stage, Limit::Work { budget }));
            return Err((
                SynthesisFailure::Limit {
                    stage,
                    limit: Limit::Work { budget },
                },
                format!(
                    "Clarabel's work budget of {budget} (work_budget) is used up ({:.1}) \
                     before {}",
                    self.work_used,
                    stage.name()
                ),
            ));
        }
        let max_iter = if by_budget { fit as u32 } else { max_iter };
        let out = conic::solve_limited(p, self.remaining(), max_iter).map_err(|m| {
            (
                SynthesisFailure::Solver {
                    stage,
                    cause: SolverCause::ClarabelSetup(m.clone()),
                },
                m,
            )
        })?;
        self.work_used += f64::from(out.iterations) * per_iteration;
        self.iterations += out.iterations;
        self.solves += 1;
        self.seconds += out.seconds;
        self.last_status = Some(out.status);
        match out.status {
            SolverStatus::MaxIterations if by_budget => {
                self.limit_hit
                    .get_or_insert((stage, Limit::Work { budget }));
            }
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
    pub(super) fn clarabel_infeasible(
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
    pub(super) fn farkas(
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
        // The interior certificate (one more solve) only for the published
        // LMI, whose proof covers every decay rate.
        let Some(chk) = farkas::from_max_margin_with(blocks, n, &out, &directions, r.is_none())
        else {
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
    pub(super) fn accept(&self, p_work: LmiProblem, x: &[f64]) -> Result<Accepted, StepError> {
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
}

/// The outcome of the objective-specific part: the accepted answer and how.
pub(super) struct Outcome {
    pub(super) accepted: Accepted,
    pub(super) gamma_min: Option<f64>,
    pub(super) margin: f64,
    pub(super) newton: Option<center::NewtonOutcome>,
    pub(super) step: StepReport,
}
