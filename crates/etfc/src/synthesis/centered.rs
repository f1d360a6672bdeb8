//! The centered design (steps 2–4 of the module docs of [`super`]): γ_min(r),
//! the back-off and the analytic center at fixed `t`.

use super::conic::{ConicObjective, ConicProblem};
use super::run::{infeasible_message, proof, Centered, Reached, Run, StepError};
use super::{barrier, center, AffineLmi, LmiProblem, SolverCause, Stage, SynthesisFailure};

/// The entries of `x` at the indices `free` (the variables left when `t` is fixed).
fn reduce(free: &[usize], x: &[f64]) -> Vec<f64> {
    free.iter().map(|&k| x[k]).collect()
}

impl Run<'_> {
    /// The centered design at the problem `p` (steps 2–4 of the module docs).
    /// With `bounds` (extra blocks on `S`, `G`, `K`) and `start` (strictly
    /// feasible for every block) it is the bounded variant; without, it is the
    /// published default path, unchanged.
    pub(super) fn centered(
        &mut self,
        p: &LmiProblem,
        blocks: &[AffineLmi],
        start: Option<&[f64]>,
        reached: &mut Reached,
    ) -> Result<Centered, StepError> {
        let n = p.n_vars();
        let ti = p.t_index();
        self.out_of_time(Stage::GammaMin)?;
        let (x_min, path) = self.gamma_min(blocks, n, ti, p.decay_rate, start)?;
        // Step 3: back off, t_c = ((1 + δ)·γ_min)².
        let t_min = x_min[ti].max(0.0);
        let gmin = t_min.sqrt();
        let t_c = ((1.0 + self.design.backoff) * gmin).powi(2);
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
        let (x, newton) = self.center_at(blocks, n, ti, t_c, &x_min, &path)?;
        Ok(Centered {
            x,
            gamma_min: gmin,
            newton,
        })
    }

    /// Step 2: γ_min(r), by the path-following barrier method (a certified
    /// duality gap), with Clarabel as the fallback when it reports trouble.
    /// Returns the min-t point and the barrier method's centered iterates
    /// (empty after Clarabel).
    fn gamma_min(
        &mut self,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
        r: Option<f64>,
        start: Option<&[f64]>,
    ) -> Result<(Vec<f64>, Vec<Vec<f64>>), StepError> {
        let design = self.design;
        // A warm start replaces phase I only on the default path (no `start`)
        // in the model's coordinates, and only when strictly feasible (else
        // phase I would start from it and the cold path would change).
        let warm = match (start, self.warm) {
            (None, Some(w)) if self.balance.is_none() && w.len() == n => {
                Some(w).filter(|w| center::strictly_feasible(blocks, w).is_ok())
            }
            _ => None,
        };
        let solved = match start.or(warm) {
            // With `Design::primal_dual`, the primal–dual method from its
            // infeasible start; without a certified answer, the barrier method
            // (whose phase I decides infeasibility) as without it.
            None if design.primal_dual => self
                .pd_min(blocks, n, ti)
                .or_else(|_| self.barrier_min(Stage::GammaMin, blocks, n, ti, None)),
            x0 => self.barrier_min(Stage::GammaMin, blocks, n, ti, x0),
        };
        match solved {
            Ok(mut b) => {
                self.barrier_report = Some((b.iterations, b.seconds, b.gap));
                let path = std::mem::take(&mut b.path);
                Ok((b.x, path))
            }
            Err(barrier::BarrierError::Infeasible) => Err((
                SynthesisFailure::Infeasible(proof(design, self.ln, r)),
                infeasible_message(
                    design,
                    self.l2,
                    self.ln,
                    "phase I proved no strictly feasible point exists",
                ),
            )),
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
                Ok((out.x, vec![]))
            }
        }
    }

    /// γ_min(r) by the primal–dual method ([`super::pd`]) within the design's limits;
    /// its errors are not recorded as limits (the barrier method runs next).
    fn pd_min(
        &mut self,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
    ) -> Result<barrier::BarrierOutcome, barrier::BarrierError> {
        let tol = super::solver::BARRIER_TOL;
        super::pd::minimize_limited(blocks, n, ti, tol, self.limits())
    }

    /// Step 4: the analytic center of the LMI at fixed `t = t_c`, started at
    /// the γ_min point with t raised (strictly feasible when δ > 0), or at a
    /// max-margin point. Returns the full variable vector and Newton's outcome.
    fn center_at(
        &mut self,
        blocks: &[AffineLmi],
        n: usize,
        ti: usize,
        t_c: f64,
        x_min: &[f64],
        path: &[Vec<f64>],
    ) -> Result<(Vec<f64>, center::NewtonOutcome), StepError> {
        let mut fixed = blocks.to_vec();
        for b in &mut fixed {
            b.fix_variable(ti, t_c);
        }
        let free: Vec<usize> = (0..n).filter(|&k| k != ti).collect();
        // The warm start: the centered iterate of the γ_min path with the largest
        // t ≤ t_c (the center of its slice; raising t keeps it strictly feasible),
        // else the γ_min point.
        let warm = path
            .iter()
            .filter(|x| x[ti] <= t_c)
            .max_by(|a, b| a[ti].total_cmp(&b[ti]))
            .map(|x| reduce(&free, x))
            .filter(|x| center::strictly_feasible(&fixed, x).is_ok());
        let mut start = warm.unwrap_or_else(|| reduce(&free, x_min));
        let max_margin = ConicProblem {
            n_vars: n,
            blocks,
            margin: 0.0,
            lower_bounds: vec![],
            equalities: vec![(ti, t_c)],
            objective: ConicObjective::MaxMargin,
        };
        if center::strictly_feasible(&fixed, &start).is_err() {
            start = reduce(&free, &self.interior_point(&max_margin, t_c)?);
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
        let nw = self.newton_center(&fixed, &start, &max_margin, &free)?;
        let mut x = vec![0.0; n];
        for (j, &k) in free.iter().enumerate() {
            x[k] = nw.v[j];
        }
        x[ti] = t_c;
        Ok((x, nw))
    }

    /// A strictly feasible point at `t = t_c` from Clarabel's max-margin solve
    /// (when the γ_min point with t raised is not one).
    fn interior_point(
        &mut self,
        max_margin: &ConicProblem<'_>,
        t_c: f64,
    ) -> Result<Vec<f64>, StepError> {
        let mm = self.clarabel(Stage::Interior, max_margin)?;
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
                    "no strictly feasible point at γ = (1 + δ)·γ_min = {:.6} (Clarabel: {}, \
                     margin {:.3e}); try a larger backoff δ",
                    t_c.sqrt(),
                    mm.status,
                    mm.margin_value
                ),
            ));
        }
        Ok(mm.x)
    }

    /// Damped Newton for the analytic center of the `fixed` blocks (in the
    /// reduced variables `free`) from `start`; started next to the boundary the
    /// Hessian can be numerically singular, so on failure once more from
    /// Clarabel's max-margin point at the same t.
    fn newton_center(
        &mut self,
        fixed: &[AffineLmi],
        start: &[f64],
        max_margin: &ConicProblem<'_>,
        free: &[usize],
    ) -> Result<center::NewtonOutcome, StepError> {
        let center_cap = self.design.max_iterations.unwrap_or(200).min(200);
        let deadline = self.deadline();
        let first = match center::analytic_center_until(fixed, start, 1e-9, center_cap, deadline) {
            Ok(nw) => return Ok(nw),
            Err(first) => first,
        };
        let mm = self.clarabel(Stage::Center, max_margin)?;
        let retry = if mm.solved && mm.margin_value > 0.0 {
            center::analytic_center_until(fixed, &reduce(free, &mm.x), 1e-9, center_cap, deadline)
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
                    "the analytic center (Newton) did not converge: {first:?}, then {e:?} from a \
                     max-margin start; with a decay rate r the feasible set is bounded, so try r \
                     further from 1 or a larger backoff δ"
                ),
            )
        })
    }
}
