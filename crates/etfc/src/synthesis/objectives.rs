//! The `feasibility` and `min-gamma` objectives, and the relative-margin
//! feasibility step that the `centered` chain ends with.

use super::conic::{ConicObjective, ConicProblem};
use super::report::step_report;
use super::run::{Accepted, Outcome, Run, StepError};
use super::{AffineLmi, DesignStep, LmiProblem, Objective, Stage, SynthesisFailure, CERT_TOL};

/// Relative margins `ε` of the feasibility objective after the published
/// absolute one: every LMI must satisfy `F − ε·Diag(F) ⪰ 0`, i.e. its
/// Jacobi-scaled smallest eigenvalue `≥ ε`, which is what the independent check
/// certifies (it needs `>` [`CERT_TOL`]).
pub(crate) const RELATIVE_MARGINS: [f64; 4] = [1e-8, 1e-6, 1e-4, 1e-2];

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

/// A strictly feasible point of the LMI at decay rate `r` that passes the
/// check: the relative margins [`RELATIVE_MARGINS`] in turn (Clarabel, no
/// objective). Returns the answer, `ε` and what the margin means.
pub(super) fn feasibility(
    run: &mut Run<'_>,
    r: Option<f64>,
) -> Result<(Accepted, f64, String), StepError> {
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
pub(super) fn other_objective(run: &mut Run<'_>) -> Result<Outcome, StepError> {
    let design = run.design;
    let p = run.problem(run.work, design.effective_decay_rate());
    let blocks = p.blocks();
    let default_margin = if design.objective == Objective::Feasibility {
        1e-10
    } else {
        1e-9
    };
    let margin = design.margin.unwrap_or(default_margin);
    // min-γ: the barrier method first (strictly feasible iterates, a
    // certified gap); Clarabel with margin back-off when it reports trouble
    // (e.g. without a decay rate the feasible set is unbounded).
    if design.objective == Objective::MinGamma {
        if let Some(o) = min_gamma_barrier(run, &p, &blocks, margin) {
            return Ok(o);
        }
    }
    clarabel_margins(run, &p, &blocks, margin)
}

/// The step of the requested objective.
fn requested_step(objective: Objective) -> DesignStep {
    if objective == Objective::Feasibility {
        DesignStep::Feasibility
    } else {
        DesignStep::MinGamma
    }
}

/// What the absolute margin `m` of the accepted solve means.
fn absolute(m: f64) -> String {
    format!(
        "absolute margin ε = {m:e}: every LMI was solved as F ⪰ εI; the check certifies the \
         Jacobi-scaled smallest eigenvalue > {CERT_TOL:e}"
    )
}

/// The outcome of the requested objective accepted at the absolute margin `margin`.
fn requested(run: &Run<'_>, a: Accepted, margin: f64) -> Outcome {
    let mut st = step_report(
        requested_step(run.design.objective),
        "the requested objective",
        vec![],
    );
    st.margin = Some(absolute(margin));
    Outcome {
        accepted: a,
        gamma_min: None,
        margin,
        newton: None,
        step: st,
    }
}

/// min-γ by the barrier method on the LMI shifted by `margin·I`, if its
/// answer passes the check.
fn min_gamma_barrier(
    run: &mut Run<'_>,
    p: &LmiProblem,
    blocks: &[AffineLmi],
    margin: f64,
) -> Option<Outcome> {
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
    let b = run
        .barrier_min(Stage::Feasibility, &shifted, p.n_vars(), p.t_index(), None)
        .ok()?;
    let a = run.accept(p.clone(), &b.x).ok()?;
    run.barrier_report = Some((b.iterations, b.seconds, b.gap));
    Some(requested(run, a, margin))
}

/// Clarabel at the absolute margin `margin`, backed off (min-γ: ×100 up to
/// 1e−3) or followed by the relative margins (feasibility) until an answer
/// passes the check.
fn clarabel_margins(
    run: &mut Run<'_>,
    p: &LmiProblem,
    blocks: &[AffineLmi],
    mut margin: f64,
) -> Result<Outcome, StepError> {
    let design = run.design;
    let (n, ti) = (p.n_vars(), p.t_index());
    let feasibility_objective = design.objective == Objective::Feasibility;
    let mut tried = Vec::new();
    loop {
        let out = run.clarabel(
            Stage::Feasibility,
            &ConicProblem {
                n_vars: n,
                blocks,
                margin,
                lower_bounds: if feasibility_objective {
                    vec![(ti, margin)]
                } else {
                    vec![]
                },
                equalities: vec![],
                objective: if feasibility_objective {
                    ConicObjective::Feasibility
                } else {
                    ConicObjective::Minimize(ti)
                },
            },
        )?;
        if out.infeasible {
            return Err(run.clarabel_infeasible(blocks, n, ti, p.decay_rate, out.status));
        }
        let accepted = if out.solved {
            run.accept(p.clone(), &out.x).ok()
        } else {
            None
        };
        tried.push(format!("ε = {margin:e}: {}", out.status));
        if let Some(a) = accepted {
            return Ok(requested(run, a, margin));
        }
        if feasibility_objective {
            return relative_after_absolute(run, p.decay_rate, margin, tried);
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

/// The published absolute margin `margin` failed: the relative margins, which
/// are what the check certifies.
fn relative_after_absolute(
    run: &mut Run<'_>,
    decay: Option<f64>,
    margin: f64,
    tried: Vec<String>,
) -> Result<Outcome, StepError> {
    match feasibility(run, decay) {
        Ok((a, eps, note)) => {
            let mut st = step_report(
                DesignStep::Feasibility,
                format!(
                    "the requested objective; the published absolute margin ε = {margin:e} did \
                     not pass the check, a relative one did"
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
    }
}
