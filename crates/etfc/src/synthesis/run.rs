//! The bookkeeping of one synthesis ([`Run`]): its solver calls under the
//! design's limits, the proofs and messages of failures, and the acceptance of
//! an answer by the independent check.
//!
//! Size: over 800 lines: every solver call of a synthesis goes through here
//! (limits, the work budget, the memo of phase I, the skips a checked dual
//! allows), so that the limits are kept in one place.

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
    /// Phase-I and γ_min results already computed in this run, so that a step
    /// that needs the same deterministic call again reuses it ([`Memo`]).
    pub(super) memo: Memo,
    /// Whether the model has a balancing (the chain's later steps then work in
    /// balanced coordinates).
    pub(super) balanceable: bool,
}

/// The deterministic barrier results of one run, by the fingerprint of their
/// blocks ([`fingerprint`]): phase I from `v = 0` (γ_min's own phase I, which
/// the norm bounds' start and the decay-rate search repeat) and the failures of
/// γ_min from phase I (which [`Run::clarabel_infeasible`] repeats). Results of
/// a time limit are not kept: they depend on the machine.
#[derive(Default)]
pub(super) struct Memo {
    phase_one: Vec<(u64, PhaseOneResult)>,
    min_failed: Vec<(u64, barrier::BarrierError)>,
    /// The Farkas attempts on the published LMI (`r = 1`): the proof, or none
    /// with the reason it left in [`Run::unproven`] ([`Run::published_proof`]
    /// asks before the chain's last step does).
    farkas_published: Vec<(u64, FarkasMemo)>,
}

/// One Farkas attempt's answer: the proof, or none and why.
type FarkasMemo = (Option<StepError>, Option<String>);

/// Phase I's answer: the strictly feasible point and its Newton steps, or why
/// there is none.
type PhaseOneResult = Result<(Vec<f64>, usize), barrier::BarrierError>;

/// A fingerprint of the barrier call's data: every block's constant and
/// terms, bit by bit, with `n` and `ti` (equal data, equal fingerprint; a
/// collision of different data would need a 64-bit hash collision).
fn fingerprint(blocks: &[AffineLmi], n: usize, ti: usize) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (n, ti, blocks.len()).hash(&mut h);
    for b in blocks {
        b.constant.nrows().hash(&mut h);
        for v in b.constant.iter() {
            v.to_bits().hash(&mut h);
        }
        for (k, entries) in &b.terms {
            (k, entries.len()).hash(&mut h);
            for &(r, c, v) in entries {
                (r, c, v.to_bits()).hash(&mut h);
            }
        }
    }
    h.finish()
}

/// Whether `ETFC_TRACE_SYNTHESIS` is set: then every solver call of a
/// synthesis prints one line to stderr (stage, solver, outcome, iterations,
/// milliseconds). A diagnostic for the campaign's `--nocapture` runs
/// (docs/synthesis.md §6, where the time goes), not an interface.
pub(super) fn tracing() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("ETFC_TRACE_SYNTHESIS").is_some())
}

/// One line of the trace ([`tracing`]): `what` took the time since `t0`.
pub(super) fn trace(stage: Stage, what: std::fmt::Arguments<'_>, t0: Instant) {
    if tracing() {
        eprintln!(
            "  trace {:?} {}: {what} ({:.0} ms)",
            std::thread::current().id(),
            stage.name(),
            1e3 * t0.elapsed().as_secs_f64()
        );
    }
}

/// The radius `R` of the ball `‖v‖₂ < R` that phase I's dual excludes when it
/// claimed infeasibility but fell short of the radius of a proof
/// ([`barrier::BarrierError::Excluded`]); `None` for every other outcome (then
/// nothing is skipped). `barrier::farkas_radius` checks that dual point on its
/// own (PSD parts, recomputed from the block data), so no point of the blocks
/// lies in the ball.
pub(super) fn excluded_radius(e: &barrier::BarrierError) -> Option<f64> {
    match *e {
        barrier::BarrierError::Excluded { radius, .. } if radius.is_finite() && radius > 0.0 => {
            Some(radius)
        }
        _ => None,
    }
}

/// Whether a barrier result may be reused: everything but a time limit.
fn reusable<T>(r: &Result<T, barrier::BarrierError>) -> bool {
    !matches!(r, Err(barrier::BarrierError::TimeLimit(_)))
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
        let t0 = Instant::now();
        let out = match start {
            Some(_) => barrier::minimize_limited(blocks, n, ti, start, BARRIER_TOL, self.limits()),
            None => self.minimize_from_zero(blocks, n, ti),
        };
        if let Err(e) = &out {
            self.note_barrier(stage, e);
        }
        trace(
            stage,
            format_args!(
                "barrier min-t{}: {}",
                if start.is_some() { " (started)" } else { "" },
                match &out {
                    Ok(b) => format!("{} Newton steps", b.iterations),
                    Err(e) => e.to_string(),
                }
            ),
            t0,
        );
        out
    }

    /// [`barrier::minimize_limited`] from `v = 0`, in two calls: phase I
    /// ([`Self::phase_one`], kept for the steps that need it again), then the
    /// path from its point with what is left of the Newton limit. The same
    /// iterations as one call (`minimize_limited` runs that same phase I from
    /// `v = 0` and counts its Newton steps against the same limit), so the
    /// same answer to the bit; its outcome counts phase I's steps too.
    fn minimize_from_zero(
        &mut self,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
    ) -> Result<barrier::BarrierOutcome, barrier::BarrierError> {
        let key = fingerprint(blocks, n, ti);
        if let Some((_, e)) = self.memo.min_failed.iter().find(|(k, _)| *k == key) {
            return Err(e.clone());
        }
        let (x1, it1) = self.phase_one(blocks, n, ti, key)?;
        let strict = center::strictly_feasible(blocks, &x1).is_ok();
        let out = if strict && it1 > 0 {
            let mut limits = self.limits();
            limits.max_newton = limits.max_newton.saturating_sub(it1);
            barrier::minimize_limited(blocks, n, ti, Some(&x1), BARRIER_TOL, limits).map(|mut b| {
                b.iterations += it1;
                b.phase1_iterations = it1;
                b
            })
        } else {
            // v = 0 is strictly feasible (no phase I), or phase I's point is
            // not by the path's own test: the one call, as before.
            barrier::minimize_limited(blocks, n, ti, None, BARRIER_TOL, self.limits())
        };
        if let Err(e) = &out {
            if reusable(&out) {
                self.memo.min_failed.push((key, e.clone()));
            }
        }
        out
    }

    /// Phase I from `v = 0` ([`barrier::feasible_point_limited`]) on the
    /// blocks of fingerprint `key`, computed once per run.
    fn phase_one(&mut self, blocks: &[AffineLmi], n: usize, ti: usize, key: u64) -> PhaseOneResult {
        if let Some((_, r)) = self.memo.phase_one.iter().find(|(k, _)| *k == key) {
            return r.clone();
        }
        let out = barrier::feasible_point_limited(blocks, n, ti, BARRIER_TOL, self.limits());
        if reusable(&out) {
            self.memo.phase_one.push((key, out.clone()));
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
    ) -> PhaseOneResult {
        let t0 = Instant::now();
        let out = self.phase_one(blocks, n, ti, fingerprint(blocks, n, ti));
        // Unbounded directions (a singular Newton system, a stall): retry with
        // the variables boxed (a point only, never a proof); the default path
        // never gets here. Its answers are checked at the decay rate they were
        // found at, which `recheck_synthesis` rebuilds from the answer. Not
        // when phase I's checked dual already excludes the whole box
        // (`|v_k| < BOX_BOUND` lies in `‖v‖₂ < BOX_BOUND·√n`): it cannot find
        // a point there.
        let box_excluded = |e: &barrier::BarrierError| {
            excluded_radius(e).is_some_and(|r| r >= barrier::BOX_BOUND * (n as f64).sqrt())
        };
        let out = match out {
            Err(e @ barrier::BarrierError::Excluded { .. }) if box_excluded(&e) => Err(e),
            Err(
                barrier::BarrierError::Singular
                | barrier::BarrierError::Stalled(_)
                | barrier::BarrierError::Excluded { .. },
            ) if self.remaining() > 0.0 => {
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
        trace(
            stage,
            format_args!(
                "phase I: {}",
                match &out {
                    Ok((_, it)) => format!("{it} Newton steps"),
                    Err(e) => e.to_string(),
                }
            ),
            t0,
        );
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
        self.excluded_minimize(stage, p).map_or(Ok(()), Err)?;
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
        trace(
            stage,
            format_args!(
                "Clarabel {:?}: {}, {} iterations, work {:.2} ({} blocks, n {})",
                p.objective,
                out.status,
                out.iterations,
                f64::from(out.iterations) * per_iteration,
                p.blocks.len(),
                p.n_vars
            ),
            Instant::now() - std::time::Duration::from_secs_f64(out.seconds),
        );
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

    /// A Clarabel minimization (γ_min's fallback) on blocks whose phase I, in
    /// this run, stalled with a checked dual that excludes every point within
    /// `‖v‖₂ < R`, `R ≥` [`farkas::FARKAS_RADIUS`]: the radius from which etfc
    /// calls an LMI infeasible (docs/synthesis.md §3), so the solve is not
    /// started (its answer could only lie outside that ball). The failure says
    /// why; the steps after it run as after a failed solve. Max-margin solves,
    /// whose duals are the Farkas certificates, are never skipped.
    fn excluded_minimize(&self, stage: Stage, p: &ConicProblem<'_>) -> Option<StepError> {
        let conic::ConicObjective::Minimize(ti) = p.objective else {
            return None;
        };
        let key = fingerprint(p.blocks, p.n_vars, ti);
        let (_, Err(e)) = self.memo.phase_one.iter().find(|(k, _)| *k == key)? else {
            return None;
        };
        let r = excluded_radius(e).filter(|&r| r >= farkas::FARKAS_RADIUS)?;
        trace(
            stage,
            format_args!(
                "Clarabel {:?}: not started, phase I excludes ‖v‖₂ < {r:.2e}",
                p.objective
            ),
            Instant::now(),
        );
        Some((
            SynthesisFailure::Solver {
                stage,
                cause: SolverCause::Barrier(e.clone()),
            },
            format!(
                "no {}: phase I's checked dual excludes every solution within ‖v‖₂ < \
                 {r:.3e} (short of its own proof; from {:.0e} on etfc calls an LMI \
                 infeasible), so Clarabel was not started",
                stage.name(),
                farkas::FARKAS_RADIUS
            ),
        ))
    }

    /// Books the interior solve of a Farkas certificate
    /// ([`farkas::interior_face_dual_within`]) against the work budget, as a
    /// Clarabel solve of [`Self::clarabel`]; one that did not fit is the work
    /// limit.
    fn charge_interior(&mut self, stage: Stage, i: &farkas::InteriorDual) {
        let budget = self.design.work_budget;
        let stopped_by_budget = match i.status {
            None => true,
            Some(s) => {
                s == SolverStatus::MaxIterations && i.iterations < farkas::INTERIOR_MAX_ITERATIONS
            }
        };
        if stopped_by_budget {
            self.limit_hit
                .get_or_insert((stage, Limit::Work { budget }));
        }
        self.work_used += f64::from(i.iterations) * i.work_per_iteration;
        self.iterations += i.iterations;
        if let Some(s) = i.status {
            self.solves += 1;
            self.last_status = Some(s);
        }
        trace(
            stage,
            format_args!(
                "Clarabel interior dual: {:?}, {} iterations, work {:.2}",
                i.status,
                i.iterations,
                f64::from(i.iterations) * i.work_per_iteration
            ),
            Instant::now() - std::time::Duration::from_secs_f64(i.seconds),
        );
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
        if !proven && r.is_some_and(|r| r < 1.0) {
            match self.published_proof(Stage::GammaMin) {
                Ok(Some(e)) | Err(e) => return e,
                Ok(None) => {}
            }
        }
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
        if r.is_some() {
            return self.farkas_solve(stage, blocks, n, r);
        }
        // The published LMI's attempt is deterministic: asked again on the
        // same blocks (after `published_proof`), the same answer and reason.
        let key = fingerprint(blocks, n, usize::MAX);
        if let Some((_, (proof, why))) = self.memo.farkas_published.iter().find(|(k, _)| *k == key)
        {
            if why.is_some() {
                self.unproven.clone_from(why);
            }
            return Ok(proof.clone());
        }
        let before = self.unproven.take();
        let out = self.farkas_solve(stage, blocks, n, None);
        let why = self.unproven.clone();
        if why.is_none() {
            self.unproven = before;
        }
        let proof = out?;
        self.memo.farkas_published.push((key, (proof.clone(), why)));
        Ok(proof)
    }

    /// The published LMI's Farkas proof (`r = 1`, hence every decay rate),
    /// asked early: when Clarabel's γ_min reports the default rate `r < 1`
    /// infeasible, before the Farkas check at that rate and the steps after it
    /// spend Clarabel work that a proof at `r = 1` makes moot (every `r < 1`
    /// is at least as infeasible: `G + Gᵀ − S/r²` only tightens as `r`
    /// decreases, `S ≻ 0`). Not asked when only phase I's checked dual
    /// excludes a ball there: on the CI campaign that cost the certified models
    /// more than it saved the proven ones (docs/synthesis.md §3). Only for the
    /// `centered` chain without a decay rate you set, in the coordinates its
    /// last step works in (balanced, for a model that has a balancing), where
    /// its own attempt would ask the same (memoized) question. `Ok(None)`: no
    /// proof, the chain goes on as before.
    fn published_proof(&mut self, stage: Stage) -> Result<Option<StepError>, StepError> {
        let d = self.design;
        if d.objective != super::Objective::Centered
            || d.decay_rate.is_some()
            || (self.balance.is_none() && self.balanceable)
        {
            return Ok(None);
        }
        let p = self.problem(self.work, None);
        self.farkas(stage, &p.blocks(), p.n_vars(), None)
    }

    /// [`Self::farkas`] without the memo.
    fn farkas_solve(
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
        let t0 = Instant::now();
        // The interior certificate (one more solve) only for the published
        // LMI, whose proof covers every decay rate.
        let budget = if r.is_none() {
            self.design.work_budget - self.work_used
        } else {
            0.0
        };
        let (chk, interior) = farkas::from_max_margin_within(blocks, n, &out, &directions, budget);
        if let Some(i) = &interior {
            self.charge_interior(stage, i);
        }
        let Some(chk) = chk else {
            return Ok(None);
        };
        trace(
            stage,
            format_args!(
                "Farkas check{}: radius {:.2e}, passed {}",
                if chk.interior { " (interior)" } else { "" },
                chk.radius,
                chk.passed
            ),
            t0,
        );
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
