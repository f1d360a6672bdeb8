//! The `centered` objective's documented fallback chain (docs/synthesis.md).

use super::objectives::feasibility;
use super::report::step_report;
use super::run::{infeasible_message, proof, Outcome, Reached, Run, StepError};
use super::{
    barrier, AffineLmi, Balancing, DecaySearch, DesignStep, LmiProblem, NormBounds, SolverCause,
    Stage, SynthesisFailure, DEFAULT_DECAY_RATE,
};
use crate::model::LpvModel;
use nalgebra::DMatrix;

/// The structural norm bounds of the bounded center: `c = BOUND_FACTOR ×` the
/// norms at the first strictly feasible point (docs/synthesis.md).
pub(crate) const BOUND_FACTOR: f64 = 10.0;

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

/// The `centered` objective with its documented fallbacks (docs/synthesis.md):
/// centered → centered with norm bounds (at a per-problem decay rate if the
/// default one is infeasible) → min-γ with back-off → feasibility.
pub(super) fn centered_chain<'a>(
    run: &mut Run<'a>,
    balanced: Option<(&'a LpvModel, &'a Balancing)>,
) -> Result<Outcome, StepError> {
    let design = run.design;
    let r0 = design.decay_rate.unwrap_or(DEFAULT_DECAY_RATE);
    let mut tried = Vec::new();
    // Step A: the default path, unchanged (the paper scenario takes it).
    let mut reached = Reached::default();
    let mut last_err = match default_path(run, r0, None, &mut reached) {
        Ok(o) => return Ok(o),
        Err(e) => e,
    };
    tried.push(format!("centered (r = {r0}): {}", last_err.1));
    let mut proven_infeasible = matches!(last_err.0, SynthesisFailure::Infeasible(_));
    if proven_infeasible && (design.decay_rate.is_some() || ends_chain(run, &last_err.0)) {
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
            reached = Reached::default();
            let retry = balanced_retry(run, r0, &mut tried, &mut reached, &mut last_err);
            if let Some(o) = retry? {
                return Ok(o);
            }
            proven_infeasible = last_err.0.is_infeasible();
        }
    }
    // The default rate is proven infeasible: choose one per problem (a rate the
    // user set is respected, and its infeasibility reported).
    let a_min = reached.min_point.take();
    let (r, decay_search, mut start_point) = if proven_infeasible {
        let (search, x) = run.decay_search(r0)?;
        (search.chosen, Some(search), Some(x))
    } else {
        (Some(r0), None, a_min.as_ref().map(|(x, _)| x.clone()))
    };
    // Step B: the analytic center of the set bounded by norm bounds on S, G, K.
    let p = run.problem(run.work, r);
    let blocks = p.blocks();
    if start_point.is_none() {
        start_point = bounds_start(run, &p, &blocks, r, &mut tried, &mut last_err)?;
    }
    let r_text = r.map_or("r = 1 (published LMI)".to_string(), |r| format!("r = {r}"));
    let mut rest = Fallback {
        tried,
        first_reason: match &decay_search {
            Some(_) => {
                format!("the default decay rate r = {r0} is proven infeasible; {r_text} chosen")
            }
            None => format!("the default path failed ({})", last_err.0.status()),
        },
        decay_search,
        bounds_used: None,
        bounded_min: None,
    };
    if let Some(o) = match &start_point {
        Some(x0) => rest.centered_bounded(run, &p, &blocks, x0, &r_text)?,
        None => None,
    } {
        return Ok(o);
    }
    // Step C: the (bounded) min-γ point with t raised to ((1 + δ)·γ_min)²
    // (step A's min-t point when step B did not get that far at the same r).
    let step_c = rest.bounded_min.take().or_else(|| {
        a_min
            .filter(|_| rest.decay_search.is_none())
            .map(|(x, t)| (x, t, run.problem(run.work, Some(r0))))
    });
    if let Some(o) = step_c.and_then(|(x, t_c, p)| rest.min_gamma_backoff(run, x, t_c, p)) {
        return Ok(o);
    }
    rest.feasibility(run)
}

/// Step A, the default path at decay rate `r0` in the current coordinates;
/// `after` is what was tried before when this is the retry in balanced ones.
fn default_path(
    run: &mut Run<'_>,
    r0: f64,
    after: Option<&[String]>,
    reached: &mut Reached,
) -> Result<Outcome, StepError> {
    let p = run.problem(run.work, Some(r0));
    let blocks = p.blocks();
    let c = run.centered(&p, &blocks, None, reached)?;
    let a = run.accept(p, &c.x)?;
    let (why, tried) = match after {
        None => (
            format!("the default: decay rate r = {r0}, analytic center at (1 + δ)·γ_min"),
            vec![],
        ),
        Some(tried) => (
            format!(
                "the default (decay rate r = {r0}, analytic center at (1 + δ)·γ_min), in \
                 balanced coordinates"
            ),
            tried.to_vec(),
        ),
    };
    Ok(Outcome {
        accepted: a,
        gamma_min: Some(c.gamma_min),
        margin: 0.0,
        newton: Some(c.newton),
        step: step_report(DesignStep::Centered, why, tried),
    })
}

/// Step A again, in balanced coordinates (a badly scaled model). `Ok(None)`:
/// failed without a proof, or with one at the default rate only (in `tried`,
/// and the reason to report in `last_err`).
fn balanced_retry(
    run: &mut Run<'_>,
    r0: f64,
    tried: &mut Vec<String>,
    reached: &mut Reached,
    last_err: &mut StepError,
) -> Result<Option<Outcome>, StepError> {
    match default_path(run, r0, Some(tried), reached) {
        Ok(o) => Ok(Some(o)),
        Err(e) => {
            tried.push(format!("centered, balanced (r = {r0}): {}", e.1));
            // Proven infeasible at the default rate only: the decay-rate
            // search (r = 1 first) decides, as on the raw path.
            if e.0.is_infeasible() && (run.design.decay_rate.is_some() || proves_published(&e.0)) {
                return Err(e);
            }
            *last_err = e;
            Ok(None)
        }
    }
}

/// The strictly feasible point to scale step B's norm bounds from when step A
/// left none: phase I at decay rate `r`. `Ok(None)`: phase I is undecided (in
/// `tried`, and the reason to report in `last_err`).
fn bounds_start(
    run: &mut Run<'_>,
    p: &LmiProblem,
    blocks: &[AffineLmi],
    r: Option<f64>,
    tried: &mut Vec<String>,
    last_err: &mut StepError,
) -> Result<Option<Vec<f64>>, StepError> {
    if let Err(e) = run.out_of_time(Stage::Bounds) {
        tried.push(e.1.clone());
        return Err(all_failed(e, tried));
    }
    match run.barrier_point(Stage::Bounds, blocks, p.n_vars(), p.t_index()) {
        Ok((x, _)) => Ok(Some(x)),
        Err(barrier::BarrierError::Infeasible) => Err((
            SynthesisFailure::Infeasible(proof(run.design, run.ln, r)),
            infeasible_message(
                run.design,
                run.l2,
                run.ln,
                "phase I proved no strictly feasible point exists",
            ),
        )),
        Err(e) => {
            tried.push(format!("phase I for the norm bounds: {e}"));
            *last_err = (
                SynthesisFailure::Solver {
                    stage: Stage::Bounds,
                    cause: SolverCause::Barrier(e),
                },
                "no strictly feasible point to scale the norm bounds from".into(),
            );
            Ok(None)
        }
    }
}

/// What the fallback steps B–D share once the default path failed.
struct Fallback {
    /// Earlier steps and why each failed.
    tried: Vec<String>,
    /// Why the default path was left (the start of every later step's `why`).
    first_reason: String,
    /// The decay-rate search, if the default rate was proven infeasible.
    decay_search: Option<DecaySearch>,
    /// Step B's norm bounds, once computed.
    bounds_used: Option<NormBounds>,
    /// Step B's min-t point, `t_c` and problem, for step C.
    bounded_min: Option<(Vec<f64>, f64, LmiProblem)>,
}

impl Fallback {
    /// Step B: the analytic center with the norm bounds scaled from `x0`.
    /// `Ok(None)`: failed without a proof, go on (its min-t point is kept for
    /// step C).
    fn centered_bounded(
        &mut self,
        run: &mut Run<'_>,
        p: &LmiProblem,
        blocks: &[AffineLmi],
        x0: &[f64],
        r_text: &str,
    ) -> Result<Option<Outcome>, StepError> {
        let bounds = bounds_from(p, x0);
        self.bounds_used = Some(bounds);
        let mut all = blocks.to_vec();
        all.extend(bound_blocks(p, bounds));
        let mut reached = Reached::default();
        let attempt = run
            .out_of_time(Stage::Center)
            .and_then(|_| run.centered(p, &all, Some(x0), &mut reached));
        match attempt.and_then(|c| run.accept(p.clone(), &c.x).map(|a| (a, c))) {
            Ok((a, c)) => {
                let why = format!(
                    "{}; the norm bounds make the feasible set bounded, so its analytic center \
                     exists",
                    self.first_reason
                );
                let mut st = step_report(DesignStep::CenteredBounded, why, self.tried.clone());
                st.norm_bounds = Some(bounds);
                st.decay_search = self.decay_search.take();
                return Ok(Some(Outcome {
                    accepted: a,
                    gamma_min: Some(c.gamma_min),
                    margin: 0.0,
                    newton: Some(c.newton),
                    step: st,
                }));
            }
            Err(e) => {
                self.tried
                    .push(format!("centered-bounded ({r_text}): {}", e.1));
                if e.0.is_infeasible() {
                    return Err(e);
                }
            }
        }
        self.bounded_min = reached.min_point.map(|(x, t_c)| (x, t_c, p.clone()));
        Ok(None)
    }

    /// Step C: the min-t point `x` of `p` with `t` raised to `t_c`, if it
    /// passes the check.
    fn min_gamma_backoff(
        &mut self,
        run: &mut Run<'_>,
        mut x: Vec<f64>,
        t_c: f64,
        p: LmiProblem,
    ) -> Option<Outcome> {
        let ti = p.t_index();
        x[ti] = x[ti].max(t_c);
        match run.accept(p, &x) {
            Ok(a) => {
                let mut st = step_report(
                    DesignStep::MinGammaBackoff,
                    format!(
                        "{}; the centered steps failed, the min-γ point with t backed off to \
                         ((1 + δ)·γ_min)² passes the check",
                        self.first_reason
                    ),
                    self.tried.clone(),
                );
                st.norm_bounds = self.bounds_used;
                st.decay_search = self.decay_search.clone();
                Some(Outcome {
                    accepted: a,
                    gamma_min: Some(t_c.sqrt() / (1.0 + run.design.backoff)),
                    margin: 0.0,
                    newton: None,
                    step: st,
                })
            }
            Err(e) => {
                self.tried.push(format!("min-gamma-backoff: {}", e.1));
                None
            }
        }
    }

    /// Step D: a strictly feasible point of the published LMI (r = 1), or at
    /// the decay rate the user set (which is respected: its answer must pass
    /// the check of the design's problem).
    fn feasibility(mut self, run: &mut Run<'_>) -> Result<Outcome, StepError> {
        let set = run.design.decay_rate;
        match feasibility(run, set) {
            Ok((a, eps, note)) => {
                let mut st = step_report(
                    DesignStep::Feasibility,
                    format!(
                        "{}; the centered and min-γ steps failed, a point of the {} with a \
                         relative margin passes the check",
                        self.first_reason,
                        set.map_or("published LMI (r = 1)".to_string(), |r| format!(
                            "LMI at the decay rate r = {r} you set"
                        ))
                    ),
                    self.tried,
                );
                st.decay_search = self.decay_search;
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
                self.tried.push(format!("feasibility: {}", e.1));
                if e.0.is_infeasible() {
                    return Err(e);
                }
                // Nothing certified: Clarabel's dual of the published LMI may
                // still prove it infeasible (not tried yet on this path: a
                // decay-rate search that got here found a point at r = 1).
                if set.is_none() && self.decay_search.is_none() {
                    let p = run.problem(run.work, None);
                    match run.farkas(Stage::Feasibility, &p.blocks(), p.n_vars(), None) {
                        Ok(Some(proof)) => return Err(proof),
                        Ok(None) => {}
                        Err(limit) => self.tried.push(format!("Farkas at r = 1: {}", limit.1)),
                    }
                }
                Err(all_failed(e, &self.tried))
            }
        }
    }
}

/// Whether `f` proves the published LMI (`r = 1`) infeasible, hence every
/// decay rate: the chain ends there ([`Run::published_proof`] can find one
/// while the default rate is being tried).
fn proves_published(f: &SynthesisFailure) -> bool {
    use super::InfeasibilityProof as P;
    matches!(
        f,
        SynthesisFailure::Infeasible(
            P::PhaseOne { decay_rate: None }
                | P::Farkas {
                    decay_rate: None,
                    ..
                }
        )
    )
}

/// Whether a proof found by the default path ends the chain: it covers every
/// decay rate (`σ·λN² ≥ 1`, or [`proves_published`]).
fn ends_chain(run: &Run<'_>, f: &SynthesisFailure) -> bool {
    run.design.sigma * run.ln * run.ln >= 1.0 || proves_published(f)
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
