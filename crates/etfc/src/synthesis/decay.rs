//! The per-problem decay rate when the default one is proven infeasible.

use super::run::{infeasible_message, proof, Run, StepError};
use super::{barrier, DecaySearch, SolverCause, Stage, SynthesisFailure};

impl Run<'_> {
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
    pub(super) fn decay_search(&mut self, r0: f64) -> Result<(DecaySearch, Vec<f64>), StepError> {
        let at_one = self.published_point(r0)?;
        let (best, runs) = self.bisect(r0);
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

    /// A strictly feasible point of the published LMI (`r = 1`) after `r0` was
    /// proven infeasible; infeasible there is the proof for every rate.
    fn published_point(&mut self, r0: f64) -> Result<Vec<f64>, StepError> {
        match self.feasible_at(None) {
            Ok(Some(x)) => Ok(x),
            Ok(None) => Err((
                SynthesisFailure::Infeasible(proof(self.design, self.ln, None)),
                infeasible_message(
                    self.design,
                    self.l2,
                    self.ln,
                    &format!(
                        "phase I proved no strictly feasible point exists at r = {r0} and for \
                         the published LMI, r = 1"
                    ),
                ),
            )),
            Err(e) => {
                // Phase I is undecided at r = 1: Clarabel's dual there may still be
                // a checked proof, and if not, the message says how far it got.
                let p = self.problem(self.work, None);
                if let Some(proof) = self.farkas(Stage::DecayRate, &p.blocks(), p.n_vars(), None)? {
                    return Err(proof);
                }
                Err((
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
                ))
            }
        }
    }

    /// The bisection on `u = −log10(1 − r)` between `u(r0)` (infeasible) and 6:
    /// the best feasible `u` with its phase-I point (None: not even at
    /// `u = 6`), and the number of phase-I runs including the one at `r = 1`.
    fn bisect(&mut self, r0: f64) -> (Option<(f64, Vec<f64>)>, usize) {
        let mut runs = 1;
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
        (best, runs)
    }
}
