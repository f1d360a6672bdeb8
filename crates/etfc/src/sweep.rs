//! Trade-off sweeps over the trigger level σ: for each σ, synthesize and simulate
//! every estimator (communication vs. performance), in parallel over σ.
//!
//! Each σ is independent, so the sweep runs them on rayon's thread pool and
//! collects the points in the order given: the result does not depend on the
//! number of threads. An infeasible σ is a point with a status, not an error.

use crate::estimator::EstimatorKind;
use crate::metrics::Metrics;
use crate::scenario::Scenario;
use crate::simulation::simulate;
use crate::synthesis::synthesize;
use crate::Error;
use rayon::prelude::*;
use serde::Serialize;

/// One σ of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    /// The trigger level.
    pub sigma: f64,
    /// `certified`, or the synthesis status (`infeasible`, `solver-failure`, …),
    /// or `diverged`.
    pub status: String,
    /// The certified γ (None when the synthesis failed).
    pub gamma: Option<f64>,
    /// What went wrong, in words.
    pub message: Option<String>,
    /// One entry per estimator that ran (empty when the synthesis failed).
    pub results: Vec<Metrics>,
}

/// Parses `a,b,c` or `start:stop:count` (linear) or `start:stop:countlog` (log-spaced).
pub fn parse_sigmas(spec: &str) -> Result<Vec<f64>, String> {
    let bad = |m: &str| format!("--sigma `{spec}`: {m}");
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
        if !(1..=10_000).contains(&count) {
            return Err(bad("COUNT must be between 1 and 10000"));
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
        spec.split(',')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| bad(&format!("`{x}` is not a number")))
            })
            .collect::<Result<_, _>>()?
    };
    if v.is_empty() {
        return Err(bad("no values"));
    }
    if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
        return Err(bad(&format!("σ must be finite and > 0 (got {x})")));
    }
    Ok(v)
}

/// Runs the sweep; `tick` is called once per finished σ (for progress bars).
pub fn sweep(
    sc: &Scenario,
    sigmas: &[f64],
    estimators: &[EstimatorKind],
    tick: &(dyn Fn() + Sync),
) -> Vec<SweepPoint> {
    sigmas
        .par_iter()
        .map(|&sigma| {
            let mut design = sc.design.clone();
            design.sigma = sigma;
            let mut cfg = sc.sim.clone();
            cfg.sigma = sigma;
            let point = match synthesize(&sc.model, &sc.graph, &design) {
                Err(e) => {
                    let status = match &e {
                        Error::Synthesis { status, .. } => status.clone(),
                        _ => "error".into(),
                    };
                    SweepPoint {
                        sigma,
                        status,
                        gamma: None,
                        message: Some(e.to_string()),
                        results: vec![],
                    }
                }
                Ok(s) => {
                    let mut results = Vec::new();
                    let mut failure = None;
                    for &e in estimators {
                        match simulate(&sc.model, &sc.graph, &s.gains, &cfg, e, &mut ()) {
                            Ok(m) => results.push(m),
                            Err(err) => {
                                failure = Some(err.to_string());
                                break;
                            }
                        }
                    }
                    SweepPoint {
                        sigma,
                        status: if failure.is_some() {
                            "diverged"
                        } else {
                            "certified"
                        }
                        .into(),
                        gamma: Some(s.gamma),
                        message: failure,
                        results,
                    }
                }
            };
            tick();
            point
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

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
    }

    #[test]
    fn infeasible_sigma_is_a_point_not_a_crash() {
        let sc = Scenario::paper();
        let pts = sweep(&sc, &[1e-3, 0.2], &[EstimatorKind::Zoh], &|| {});
        assert_eq!(pts[0].status, "certified");
        assert_eq!(pts[0].results.len(), 1);
        assert_eq!(pts[1].status, "infeasible");
        assert!(pts[1].gamma.is_none() && pts[1].results.is_empty());
    }
}
