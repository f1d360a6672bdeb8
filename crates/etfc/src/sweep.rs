//! Sweeps, in parallel over the points:
//!
//! * [`sweep`] over the trigger level σ: for each σ, synthesize and simulate
//!   every estimator (communication vs. performance). An infeasible σ is a
//!   point with a status, not an error.
//! * [`loss_sweep`] over the message-loss probability (`faults.drop`, beyond
//!   the paper): one set of gains, and for each probability every estimator
//!   simulated with that loss. A run that diverges is a point with a status, not
//!   an error.
//!
//! A σ sweep runs chains of neighbouring σ values on rayon's thread pool, each
//! σ warm-started from its neighbour ([`sweep`]); a loss sweep runs every point
//! independently. Both collect the points in the order given: the result does
//! not depend on the number of threads.

use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::metrics::Metrics;
use crate::scenario::Scenario;
use crate::simulation::simulate;
use crate::synthesis::{synthesize_warm, DesignStep};
use crate::Error;
use rayon::prelude::*;
use serde::Serialize;

/// The outcome of one point of a sweep (or of one estimator's run at a loss
/// point). Serialized as the words of the JSON and CSV files: `certified`,
/// `ok`, `infeasible`, `solver-failure`, `limit-reached`, `check-failed`,
/// `diverged`, `error`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum PointStatus {
    /// σ sweep: the synthesis certified gains and every estimator ran.
    Certified,
    /// Loss sweep: every estimator ran.
    Ok,
    /// The LMI is infeasible at this σ (a proof, not a failure of the solver).
    Infeasible,
    /// The solver failed.
    SolverFailure,
    /// The solver reached a limit (iterations, time).
    LimitReached,
    /// The solver's answer did not pass the independent check.
    CheckFailed,
    /// A simulation diverged.
    Diverged,
    /// Any other failure (the message says which).
    Error,
}

impl PointStatus {
    /// The word of the JSON and CSV files.
    pub fn name(self) -> &'static str {
        match self {
            PointStatus::Certified => "certified",
            PointStatus::Ok => "ok",
            PointStatus::Infeasible => "infeasible",
            PointStatus::SolverFailure => "solver-failure",
            PointStatus::LimitReached => "limit-reached",
            PointStatus::CheckFailed => "check-failed",
            PointStatus::Diverged => "diverged",
            PointStatus::Error => "error",
        }
    }

    /// The status of a point whose synthesis or simulation failed with `e`.
    pub(crate) fn of_error(e: &Error) -> PointStatus {
        use crate::synthesis::SynthesisFailure as F;
        match e {
            Error::Synthesis { failure, .. } => match failure {
                F::Infeasible(_) => PointStatus::Infeasible,
                F::Solver { .. } => PointStatus::SolverFailure,
                F::Limit { .. } => PointStatus::LimitReached,
                F::CheckFailed { .. } => PointStatus::CheckFailed,
                #[allow(unreachable_patterns)]
                _ => PointStatus::Error,
            },
            Error::Diverged(_) => PointStatus::Diverged,
            _ => PointStatus::Error,
        }
    }

    /// Whether the point (or run) produced a result.
    pub fn ran(self) -> bool {
        matches!(self, PointStatus::Certified | PointStatus::Ok)
    }
}

impl std::fmt::Display for PointStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// One σ of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    /// The trigger level.
    pub sigma: f64,
    /// [`PointStatus::Certified`], the synthesis's failure
    /// ([`PointStatus::Infeasible`], …), or [`PointStatus::Diverged`].
    pub status: PointStatus,
    /// The certified γ (None when the synthesis failed).
    pub gamma: Option<f64>,
    /// What went wrong, in words.
    pub message: Option<String>,
    /// One entry per estimator that ran (empty when the synthesis failed).
    pub results: Vec<Metrics>,
}

/// Parses the σ list of `--sigma`: `a,b,c`, `START:STOP:COUNT` (linear) or
/// `START:STOP:COUNTlog` (log-spaced); every σ must be finite and > 0.
pub fn parse_sigmas(spec: &str) -> Result<Vec<f64>, String> {
    parse_values(
        spec,
        "--sigma",
        |x| x.is_finite() && x > 0.0,
        "σ must be finite and > 0",
    )
}

/// Parses the loss probabilities of `--loss`, in the syntax of
/// [`parse_sigmas`]; every probability must lie in `[0, 1)` (a message lost
/// for sure is no network).
pub fn parse_probabilities(spec: &str) -> Result<Vec<f64>, String> {
    parse_values(
        spec,
        "--loss",
        |x| x.is_finite() && (0.0..1.0).contains(&x),
        "a loss probability must be in [0, 1)",
    )
}

/// Most points of one sweep, for ranges and lists alike.
pub const MAX_POINTS: usize = 10_000;

/// Parses `a,b,c`, `START:STOP:COUNT` (linear, both ends included) or
/// `START:STOP:COUNTlog` (log-spaced, needs START, STOP > 0) for the option
/// `option` (named in every error), and checks every value with `valid`
/// (`rule` says what it requires).
fn parse_values(
    spec: &str,
    option: &str,
    valid: impl Fn(f64) -> bool,
    rule: &str,
) -> Result<Vec<f64>, String> {
    let shown = crate::text::escape(spec);
    let bad = |m: &str| format!("{option} `{shown}`: {m}");
    let v: Vec<f64> = if spec.contains(':') {
        let parts: Vec<&str> = spec.split(':').collect();
        if parts.len() != 3 {
            return Err(bad("expected START:STOP:COUNT or START:STOP:COUNTlog"));
        }
        let start: f64 = parts[0]
            .trim()
            .parse()
            .map_err(|_| bad("START is not a number"))?;
        let stop: f64 = parts[1]
            .trim()
            .parse()
            .map_err(|_| bad("STOP is not a number"))?;
        let (count, log) = match parts[2].trim().strip_suffix("log") {
            Some(c) => (c, true),
            None => (parts[2].trim(), false),
        };
        let count: usize = count
            .parse()
            .map_err(|_| bad("COUNT is not a whole number"))?;
        if !(1..=MAX_POINTS).contains(&count) {
            return Err(bad(&format!("COUNT must be between 1 and {MAX_POINTS}")));
        }
        if log && !(start > 0.0 && stop > 0.0) {
            return Err(bad("a log-spaced range needs START > 0 and STOP > 0"));
        }
        (0..count)
            .map(|i| {
                let f = if count == 1 {
                    0.0
                } else {
                    i as f64 / (count - 1) as f64
                };
                if log {
                    (start.ln() + f * (stop.ln() - start.ln())).exp()
                } else {
                    start + f * (stop - start)
                }
            })
            .collect()
    } else {
        let n = spec.split(',').count();
        if n > MAX_POINTS {
            return Err(bad(&format!(
                "{n} values: a list, like a range, has at most {MAX_POINTS}"
            )));
        }
        spec.split(',')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| bad(&format!("`{}` is not a number", crate::text::escape(x))))
            })
            .collect::<Result<_, _>>()?
    };
    if v.is_empty() {
        return Err(bad("no values"));
    }
    if let Some(x) = v.iter().find(|x| !valid(**x)) {
        return Err(bad(&format!("{rule} (got {x})")));
    }
    // Each value once, in the order given (a repeated point is repeated work).
    let mut seen = std::collections::HashSet::with_capacity(v.len());
    Ok(v.into_iter().filter(|x| seen.insert(x.to_bits())).collect())
}

/// Points per warm-start chain of [`sweep`]: a constant, so that the chains,
/// and with them every result, do not depend on the number of threads.
pub const CHAIN_POINTS: usize = 4;

/// Runs the sweep; `tick` is called once per finished σ (for progress bars).
///
/// **Reuse across σ.** Only the trigger block's constant `1/σ` depends on σ,
/// and it grows as σ falls: a point strictly feasible at σ is strictly
/// feasible at every smaller σ. So the σ values are sorted in decreasing
/// order and cut into chains of [`CHAIN_POINTS`]; the chains run in
/// parallel, and within a chain each σ's γ_min(r) starts from the answer at
/// the previous (larger) σ instead of phase I. What does not depend on σ is
/// shared as well: the graph's λ2, λN are computed once (cached by the graph).
/// A warm start changes the answer only within the solver's tolerance (the
/// same γ_min to the certified gap, the same analytic center to Newton's
/// tolerance); the points come back in the order given, and depend on the
/// *set* of σ values, not on their order nor on the number of threads.
pub fn sweep(
    sc: &Scenario,
    sigmas: &[f64],
    estimators: &[EstimatorKind],
    tick: &(dyn Fn() + Sync),
) -> Vec<SweepPoint> {
    let mut order: Vec<usize> = (0..sigmas.len()).collect();
    order.sort_by(|&a, &b| sigmas[b].total_cmp(&sigmas[a]).then(a.cmp(&b)));
    let chains: Vec<Vec<(usize, SweepPoint)>> = order
        .par_chunks(CHAIN_POINTS)
        .map(|chain| {
            let mut warm: Option<Vec<f64>> = None;
            chain
                .iter()
                .map(|&i| {
                    let (point, next) = sweep_point(sc, sigmas[i], estimators, warm.as_deref());
                    if next.is_some() {
                        warm = next;
                    }
                    tick();
                    (i, point)
                })
                .collect()
        })
        .collect();
    let mut points: Vec<Option<SweepPoint>> = vec![None; sigmas.len()];
    for (i, p) in chains.into_iter().flatten() {
        points[i] = Some(p);
    }
    points.into_iter().flatten().collect()
}

/// One σ of [`sweep`], warm-started from `warm` (packed variables); returns
/// the point and the warm start it offers to a smaller σ (the certified answer
/// of the default path in the model's coordinates, else None).
fn sweep_point(
    sc: &Scenario,
    sigma: f64,
    estimators: &[EstimatorKind],
    warm: Option<&[f64]>,
) -> (SweepPoint, Option<Vec<f64>>) {
    let mut design = sc.design.clone();
    design.sigma = sigma;
    let s = match synthesize_warm(&sc.model, &sc.graph, &design, warm) {
        Err(e) => {
            let point = SweepPoint {
                sigma,
                status: PointStatus::of_error(&e),
                gamma: None,
                message: Some(e.to_string()),
                results: vec![],
            };
            return (point, None);
        }
        Ok(s) => s,
    };
    let next = (s.step.step == DesignStep::Centered && s.step.balancing.is_none()).then(|| {
        s.problem
            .pack_with_q(&s.certificate, s.agreement_q.as_ref())
    });
    let mut results = Vec::new();
    let mut failure = None;
    for &e in estimators {
        match simulate(
            &sc.model,
            &sc.graph,
            &s.gains,
            &sc.sim,
            &design.loop_parameters(),
            e,
            &mut (),
        ) {
            Ok(m) => results.push(m),
            Err(err) => {
                failure = Some(err);
                break;
            }
        }
    }
    let point = SweepPoint {
        sigma,
        // A simulation that fails on certified gains has diverged.
        status: match failure {
            Some(_) => PointStatus::Diverged,
            None => PointStatus::Certified,
        },
        gamma: Some(s.gamma),
        message: failure.map(|e| e.to_string()),
        results,
    };
    (point, next)
}

/// One loss probability of a [`loss_sweep`].
#[derive(Debug, Clone, Serialize)]
pub struct LossPoint {
    /// The probability that one message to one neighbor is lost.
    pub drop: f64,
    /// [`PointStatus::Ok`] when every estimator ran, [`PointStatus::Diverged`]
    /// when one diverged, [`PointStatus::Error`] when one failed otherwise (and
    /// none diverged).
    pub status: PointStatus,
    /// One entry per estimator that ran, in the order given.
    pub results: Vec<Metrics>,
    /// One entry per estimator that did not finish, in the order given.
    pub failures: Vec<LossFailure>,
}

/// An estimator whose run at one loss probability did not finish.
#[derive(Debug, Clone, Serialize)]
pub struct LossFailure {
    /// The estimator.
    pub estimator: EstimatorKind,
    /// [`PointStatus::Diverged`] (the closed loop blew up) or
    /// [`PointStatus::Error`] (any other failure).
    pub status: PointStatus,
    /// What went wrong, in words.
    pub message: String,
}

impl LossPoint {
    /// The metrics of `estimator`, when it ran.
    pub fn result(&self, estimator: EstimatorKind) -> Option<&Metrics> {
        self.results.iter().find(|m| m.estimator == estimator)
    }

    /// The failure of `estimator`, when it did not finish.
    pub fn failure(&self, estimator: EstimatorKind) -> Option<&LossFailure> {
        self.failures.iter().find(|f| f.estimator == estimator)
    }
}

/// Sweeps the message-loss probability: for each `drops[i]`, simulates every
/// estimator with `gains` and the scenario's faults with `drop = drops[i]` (its
/// `delay` and `seed` apply to every point). The gains are not synthesized
/// here: a loss sweep keeps one controller and varies the network.
///
/// Points run in parallel and come back in the order of `drops`; `tick` is
/// called once per finished point (for progress bars). A point with
/// `drop = 0` and no delay runs without faults and equals [`simulate`] on the
/// scenario bit for bit. An estimator that diverges (or fails otherwise) is
/// recorded in [`LossPoint::failures`]; the others still run.
pub fn loss_sweep(
    sc: &Scenario,
    gains: &Gains,
    drops: &[f64],
    estimators: &[EstimatorKind],
    tick: &(dyn Fn() + Sync),
) -> Vec<LossPoint> {
    drops
        .par_iter()
        .map(|&drop| {
            let mut cfg = sc.sim.clone();
            cfg.faults.drop = drop;
            let mut results = Vec::new();
            let mut failures = Vec::new();
            for &e in estimators {
                match simulate(
                    &sc.model,
                    &sc.graph,
                    gains,
                    &cfg,
                    &sc.design.loop_parameters(),
                    e,
                    &mut (),
                ) {
                    Ok(m) => results.push(m),
                    Err(err) => failures.push(LossFailure {
                        estimator: e,
                        status: match err {
                            Error::Diverged(_) => PointStatus::Diverged,
                            _ => PointStatus::Error,
                        },
                        message: err.to_string(),
                    }),
                }
            }
            let status = if failures.is_empty() {
                PointStatus::Ok
            } else if failures.iter().any(|f| f.status == PointStatus::Diverged) {
                PointStatus::Diverged
            } else {
                PointStatus::Error
            };
            let point = LossPoint {
                drop,
                status,
                results,
                failures,
            };
            tick();
            point
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthesis::synthesize;

    /// Largest entry difference of two matrices relative to `a`'s largest entry.
    fn rel(a: &nalgebra::DMatrix<f64>, b: &nalgebra::DMatrix<f64>) -> f64 {
        (a - b).amax() / a.amax()
    }

    #[test]
    fn warm_started_sigma_equals_the_cold_solve_with_fewer_newton_steps() {
        let sc = Scenario::paper();
        let sigmas = [1e-2, 3e-3, 1e-3, 1e-4];
        let mut warm: Option<Vec<f64>> = None;
        let mut worst = 0.0f64;
        for (k, &sigma) in sigmas.iter().enumerate() {
            let mut design = sc.design.clone();
            design.sigma = sigma;
            let cold = synthesize(&sc.model, &sc.graph, &design).unwrap();
            let hot = synthesize_warm(&sc.model, &sc.graph, &design, warm.as_deref()).unwrap();
            let (c, h) = (&cold.solver, &hot.solver);
            if k == 0 {
                assert_eq!(h.barrier_iterations, c.barrier_iterations);
                assert_eq!(hot.gains.vertices[0].fx, cold.gains.vertices[0].fx);
            } else {
                // The neighbour's answer replaces phase I.
                assert!(
                    h.barrier_iterations < c.barrier_iterations,
                    "σ = {sigma}: {} vs {}",
                    h.barrier_iterations,
                    c.barrier_iterations
                );
            }
            assert!(hot.check.passed, "σ = {sigma}");
            assert!(
                (hot.gamma - cold.gamma).abs() <= 1e-9 * cold.gamma,
                "σ = {sigma}"
            );
            for (a, b) in cold.gains.vertices.iter().zip(&hot.gains.vertices) {
                worst = worst.max(rel(&a.fx, &b.fx)).max(rel(&a.fzeta, &b.fzeta));
            }
            eprintln!(
                "σ = {sigma}: barrier Newton steps cold {}, warm {}",
                c.barrier_iterations, h.barrier_iterations
            );
            warm = Some(hot.problem.pack(&hot.certificate));
        }
        assert!(worst <= 1e-9, "gains differ by {worst:e} relative");
        eprintln!("gains: largest relative difference {worst:.1e}");
    }

    #[test]
    fn sigma_lists() {
        assert_eq!(parse_sigmas("1e-3, 2e-3").unwrap(), vec![1e-3, 2e-3]);
        let v = parse_sigmas("1e-4:1e-2:3log").unwrap();
        assert!((v[1] - 1e-3).abs() < 1e-15 && v.len() == 3);
        assert_eq!(parse_sigmas("0.1:0.3:3").unwrap().len(), 3);
        assert!(parse_sigmas("0:1:3log").unwrap_err().contains("START > 0"));
        assert!(parse_sigmas("a,b").is_err());
        assert!(parse_sigmas("-1").is_err());
        assert!(parse_sigmas("1:2").is_err());
        // Lists obey the range's limit, and repeated values are dropped.
        assert_eq!(parse_sigmas("1e-3,2e-3,1e-3").unwrap(), vec![1e-3, 2e-3]);
        assert_eq!(parse_sigmas("0.1:0.1:5").unwrap(), vec![0.1]);
        let long = vec!["1e-3"; MAX_POINTS + 1].join(",");
        let e = parse_sigmas(&long).unwrap_err();
        assert!(e.contains("at most 10000") && e.len() < 400, "{}", e.len());
    }

    #[test]
    fn infeasible_sigma_is_a_point_not_a_crash() {
        let sc = Scenario::paper();
        let pts = sweep(&sc, &[1e-3, 0.2], &[EstimatorKind::Zoh], &|| {});
        assert_eq!(pts[0].status, PointStatus::Certified);
        assert_eq!(pts[0].results.len(), 1);
        assert_eq!(pts[1].status, PointStatus::Infeasible);
        assert!(pts[1].gamma.is_none() && pts[1].results.is_empty());
    }

    #[test]
    fn sigma_sweep_is_independent_of_order_and_threads_and_equals_cold_gamma() {
        let sc = Scenario::paper();
        let sigmas = [1e-4, 3e-2, 1e-3, 3e-4, 1e-2, 3e-3];
        let est = [EstimatorKind::Zoh];
        let key = |pts: &[SweepPoint]| -> Vec<(u64, u64, u64, u64)> {
            let mut v: Vec<_> = pts
                .iter()
                .map(|p| {
                    let m = &p.results[0];
                    (
                        p.sigma.to_bits(),
                        p.gamma.unwrap().to_bits(),
                        m.mean_eta.to_bits(),
                        m.events,
                    )
                })
                .collect();
            v.sort();
            v
        };
        let pts = sweep(&sc, &sigmas, &est, &|| {});
        // In the order given.
        assert!(pts.iter().zip(&sigmas).all(|(p, &s)| p.sigma == s));
        let mut rev = sigmas;
        rev.reverse();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| sweep(&sc, &rev, &est, &|| {}));
        assert_eq!(key(&pts), key(&one));
        // Chains of CHAIN_POINTS in decreasing σ: the first of each (3e-2, 3e-4) is cold.
        for p in &pts {
            let mut design = sc.design.clone();
            design.sigma = p.sigma;
            let cold = synthesize(&sc.model, &sc.graph, &design).unwrap();
            let g = p.gamma.unwrap();
            assert!(
                (g - cold.gamma).abs() <= 1e-9 * cold.gamma,
                "σ = {}",
                p.sigma
            );
            if p.sigma == 3e-2 || p.sigma == 3e-4 {
                assert_eq!(g.to_bits(), cold.gamma.to_bits(), "σ = {}", p.sigma);
            }
        }
    }

    #[test]
    fn probability_lists() {
        assert_eq!(parse_probabilities("0, 0.3").unwrap(), vec![0.0, 0.3]);
        let v = parse_probabilities("0:0.5:6").unwrap();
        assert_eq!(v.len(), 6);
        assert_eq!((v[0], v[5]), (0.0, 0.5));
        assert!((v[1] - 0.1).abs() < 1e-15);
        assert_eq!(parse_probabilities("1e-3:1e-1:3log").unwrap().len(), 3);
        assert_eq!(parse_probabilities("0.999").unwrap(), vec![0.999]);
        for bad in [
            "1.0",
            "1",
            "-0.1",
            "NaN",
            "nan",
            "0,inf",
            "0:1:3",
            "-0.5:0.5:3",
        ] {
            let e = parse_probabilities(bad).unwrap_err();
            assert!(e.starts_with("--loss `"), "{bad}: {e}");
            assert!(e.contains("[0, 1)"), "{bad}: {e}");
        }
        for bad in [
            "",
            "a",
            "0.1;0.2",
            "0:1",
            "0:0.5:x",
            "0:0.5:0",
            "0:0.5:3log",
        ] {
            let e = parse_probabilities(bad).unwrap_err();
            assert!(e.starts_with("--loss `"), "{bad}: {e}");
        }
        // The shared parser names the option it parses for.
        assert!(parse_sigmas("0.5:a:3")
            .unwrap_err()
            .starts_with("--sigma `"));
        assert!(parse_sigmas("0")
            .unwrap_err()
            .contains("σ must be finite and > 0"));
    }

    #[test]
    fn loss_sweep_at_zero_equals_simulate_and_loss_changes_the_run() {
        let sc = Scenario::paper();
        let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
        let est = [EstimatorKind::Zoh, EstimatorKind::Ole];
        let pts = loss_sweep(&sc, &s.gains, &[0.0, 0.3], &est, &|| {});
        assert_eq!(pts.len(), 2);
        for (k, &e) in est.iter().enumerate() {
            let m = simulate(
                &sc.model,
                &sc.graph,
                &s.gains,
                &sc.sim,
                &sc.design.loop_parameters(),
                e,
                &mut (),
            )
            .unwrap();
            let p0 = pts[0].result(e).unwrap();
            assert_eq!((p0.mean_eta, p0.events), (m.mean_eta, m.events), "{e}");
            assert_eq!(pts[0].results[k].estimator, e);
            let p1 = pts[1].result(e).unwrap();
            assert_ne!((p1.mean_eta, p1.events), (m.mean_eta, m.events), "{e}");
        }
        assert_eq!((pts[0].drop, pts[1].drop), (0.0, 0.3));
        assert!(pts
            .iter()
            .all(|p| p.status == PointStatus::Ok && p.failures.is_empty()));
    }

    #[test]
    fn a_diverged_run_is_a_point_not_a_crash() {
        let sc = Scenario::paper();
        let mut s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
        for v in &mut s.gains.vertices {
            v.fx *= -1.0;
        }
        let pts = loss_sweep(&sc, &s.gains, &[0.0, 0.2], &[EstimatorKind::Zoh], &|| {});
        for p in &pts {
            assert_eq!(p.status, PointStatus::Diverged, "{p:?}");
            assert!(p.results.is_empty());
            let f = p.failure(EstimatorKind::Zoh).unwrap();
            assert_eq!(f.status, PointStatus::Diverged);
            assert!(f.message.contains("diverged"), "{}", f.message);
        }
    }
}
