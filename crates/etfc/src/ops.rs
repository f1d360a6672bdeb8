//! One call per job: the pipeline the CLI, the Python package and any Rust
//! caller share.
//!
//! The steps run in the order data flows:
//! scenario → model + graph → synthesis ([`synthesize`]) → gains
//! ([`gains_for`], [`gains_file`], [`read_gains`]) → simulation
//! ([`simulate_one`]) → metrics → report ([`report`]). [`run`] chains them;
//! [`RunReport`] *is* the `results.json` / `etfc simulate --json` schema, so a
//! caller of this module writes the same files as `etfc` does.
//!
//! Serialize a report with [`RunReport::to_json_pretty`]: like the CLI, it
//! sorts the keys (serde_json's map order), which makes the text independent of
//! the field order here.

use crate::error::{Error, Result};
use crate::estimator::EstimatorKind;
use crate::faults::Faults;
use crate::gains::{to_rows, Gains};
use crate::metrics::{Metrics, Observer, Recorder};
use crate::model::LpvModel;
use crate::scenario::Scenario;
use crate::simulation::simulate;
use crate::synthesis::check::CheckReport;
use crate::synthesis::{self, Certificate, Objective, SolverReport, StepReport, Synthesis};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// The synthesis LMI's size for `model` and `design`, from the dimensions
/// alone (nothing is built): `(variables, LMIs, LMI size, estimated bytes)`.
/// The LMIs are counted at two Laplacian eigenvalues (λ2 and λN) per vertex.
pub fn synthesis_estimate(
    model: &LpvModel,
    design: &synthesis::Design,
) -> (usize, usize, usize, f64) {
    let (nx, nu, nw, ny, s) = (
        model.nx(),
        model.nu(),
        model.nw(),
        model.ny(),
        model.n_vertices(),
    );
    let npsi = nx + 2 * ny;
    let nf = if design.include_disturbance {
        ny + nw
    } else {
        ny
    };
    let lmi_dim = 2 * npsi + 3 * ny + nf;
    let n1 = nx + ny;
    let q = if design.stabilize_agreement {
        n1 * (n1 + 1) / 2
    } else {
        0
    };
    let n_vars = npsi * (npsi + 1) / 2 + s * (n1 * n1 + ny * ny + nu * n1) + q + 1;
    // One LMI per vertex (B_u constant) or per vertex pair (B_u varies), at λ2
    // and λN (synthesis::lmi::LmiProblem::new).
    let n_lmis = if synthesis::lmi::same_input_matrix(model) {
        2 * s
    } else {
        2 * s * s
    };
    (
        n_vars,
        n_lmis,
        lmi_dim,
        crate::limits::synthesis_bytes(n_vars, n_lmis, lmi_dim),
    )
}

/// Refuses, before anything is built, a synthesis whose estimated memory
/// exceeds [`crate::limits::memory_budget`] (an [`Error::Limit`] naming the sizes).
pub fn check_synthesis(model: &LpvModel, design: &synthesis::Design) -> Result<()> {
    let (n_vars, n_lmis, lmi_dim, bytes) = synthesis_estimate(model, design);
    crate::limits::check_memory(
        &format!(
            "[agent]: the synthesis LMI for nx = {}, nu = {}, ny = {}, nθ = {} ({n_lmis} LMIs \
             of size {lmi_dim} in {n_vars} variables)",
            model.nx(),
            model.nu(),
            model.ny(),
            model.ntheta()
        ),
        bytes,
        "reduce the state dimension nx (the LMI grows like nx² variables) or synthesize \
         elsewhere and pass the gains with --gains",
    )
}

/// One row of the paper's Table I (§VI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperNumbers {
    /// Mean formation error `(1/K) Σ_k ‖η_k‖₂`.
    pub mean_eta: f64,
    /// Trigger events of the whole network.
    pub events: u64,
    /// Trigger rate `events/(N·K)`.
    pub rate: f64,
}

/// The paper's Table I: the numbers published for each estimator.
pub fn paper_numbers(e: EstimatorKind) -> PaperNumbers {
    let (mean_eta, events, rate) = match e {
        EstimatorKind::Zoh => (0.3852, 362, 0.1205),
        EstimatorKind::Ole => (0.3995, 131, 0.0436),
        EstimatorKind::Cle => (0.3923, 54, 0.0180),
    };
    PaperNumbers {
        mean_eta,
        events,
        rate,
    }
}

/// Why a list of estimators does not fit a scenario.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EstimatorChoiceError {
    /// A name that is not `zoh`, `ole` or `cle`.
    #[error("unknown estimator `{0}` (expected zoh, ole or cle)")]
    Unknown(String),
    /// CLE asked for on a graph that is not complete.
    #[error(
        "cle needs a complete graph (every agent simulates the whole network); this \
         scenario's graph is not complete"
    )]
    CleNeedsCompleteGraph,
}

/// The "all estimators" rule: all three on a complete graph, ZOH and OLE
/// otherwise (CLE needs a complete graph).
pub fn all_estimators(sc: &Scenario) -> Vec<EstimatorKind> {
    if sc.graph.is_complete() {
        EstimatorKind::ALL.to_vec()
    } else {
        vec![EstimatorKind::Zoh, EstimatorKind::Ole]
    }
}

/// The estimators of a comma-separated list (`"zoh,ole"`), `"all"` (see
/// [`all_estimators`]) or, for `None`, the scenario's own list. Duplicates are
/// dropped, the order kept.
pub fn parse_estimators(
    spec: Option<&str>,
    sc: &Scenario,
) -> std::result::Result<Vec<EstimatorKind>, EstimatorChoiceError> {
    match spec {
        None => Ok(sc.estimators.clone()),
        Some("all") => Ok(all_estimators(sc)),
        Some(list) => {
            let names: Vec<&str> = list.split(',').map(str::trim).collect();
            choose_estimators(&names, sc)
        }
    }
}

/// The estimators named in `names` (each `zoh`, `ole` or `cle`), checked against
/// the scenario's graph; duplicates dropped, order kept.
pub fn choose_estimators(
    names: &[&str],
    sc: &Scenario,
) -> std::result::Result<Vec<EstimatorKind>, EstimatorChoiceError> {
    let mut v = Vec::new();
    for s in names {
        let e: EstimatorKind = s
            .parse()
            .map_err(|_| EstimatorChoiceError::Unknown((*s).to_string()))?;
        if e == EstimatorKind::Cle && !sc.graph.is_complete() {
            return Err(EstimatorChoiceError::CleNeedsCompleteGraph);
        }
        if !v.contains(&e) {
            v.push(e);
        }
    }
    Ok(v)
}

/// The necessary condition `σ·λN² < 1` of the LMI (its `e → η̂` block).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SigmaCheck {
    /// `σ·λN²`.
    pub sigma_lambda_n_sq: f64,
    /// Whether `σ·λN² < 1` (necessary, not sufficient, for feasibility).
    pub ok: bool,
}

/// Evaluates `σ·λN²` for the scenario's design σ and graph.
pub fn sigma_check(sc: &Scenario) -> Result<SigmaCheck> {
    let (_, ln) = sc.graph.lambda2_lambda_n()?;
    let v = sc.design.sigma * ln * ln;
    Ok(SigmaCheck {
        sigma_lambda_n_sq: v,
        ok: v < 1.0,
    })
}

/// What kind of failure an [`Error`] is: the exception a binding raises or the
/// exit code a command returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FailureKind {
    /// The input must change (exit code 2).
    Input,
    /// The LMI is infeasible (exit code 1).
    Infeasible,
    /// The solver failed, or its answer did not pass the check (exit code 1).
    Solver,
    /// A simulation diverged (exit code 1).
    Diverged,
}

impl FailureKind {
    /// Classifies an error.
    pub fn of(e: &Error) -> FailureKind {
        match e {
            Error::Synthesis {
                failure: synthesis::SynthesisFailure::Infeasible(_),
                ..
            } => FailureKind::Infeasible,
            Error::Synthesis { .. } => FailureKind::Solver,
            Error::Diverged(_) => FailureKind::Diverged,
            e if e.is_input_error() => FailureKind::Input,
            _ => FailureKind::Solver,
        }
    }

    /// The process exit code of this failure: 2 for bad input, 1 otherwise.
    pub fn exit_code(self) -> u8 {
        match self {
            FailureKind::Input => 2,
            _ => 1,
        }
    }
}

/// Synthesizes the scenario's gains, with `objective` instead of the
/// scenario's when given.
pub fn synthesize(sc: &Scenario, objective: Option<Objective>) -> Result<Synthesis> {
    let mut design = sc.design.clone();
    if let Some(o) = objective {
        design.objective = o;
    }
    synthesis::synthesize(&sc.model, &sc.graph, &design)
}

/// One vertex of the synthesis summary: `theta`, `Fx`, `Fzeta` (row-major).
#[derive(Debug, Clone, Serialize)]
pub struct VertexSummary {
    /// The vertex's scheduling vector.
    pub theta: Vec<f64>,
    /// `F_x` rows.
    #[serde(rename = "Fx")]
    pub fx: Vec<Vec<f64>>,
    /// `F_ζ` rows.
    #[serde(rename = "Fzeta")]
    pub fzeta: Vec<Vec<f64>>,
}

/// The synthesis summary: the keys of `etfc synthesize --json` and of the
/// `synthesis` entry of `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SynthesisSummary {
    /// Always `certified` (a failed synthesis is an error, not a summary).
    pub status: &'static str,
    /// The objective's name.
    pub objective: &'static str,
    /// The certified ℓ2 bound γ.
    pub gamma: f64,
    /// `γ_min(r)` of the centered objective.
    pub gamma_min: Option<f64>,
    /// The decay rate r used.
    pub decay_rate: Option<f64>,
    /// The trigger level σ the gains were designed for.
    pub sigma: f64,
    /// λ2 of the graph.
    pub lambda2: f64,
    /// λN of the graph.
    pub lambda_n: f64,
    /// Smallest raw LMI eigenvalue.
    pub min_lmi_eigenvalue: f64,
    /// Smallest Jacobi-scaled LMI eigenvalue.
    pub min_lmi_scaled_eigenvalue: f64,
    /// Smallest eigenvalue of S.
    pub s_min_eigenvalue: f64,
    /// Largest closed-loop spectral radius.
    pub spectral_radius: f64,
    /// Largest agreement-mode spectral radius.
    pub agreement_radius: f64,
    /// Wall time of the synthesis, seconds.
    pub solve_seconds: f64,
    /// Solver bookkeeping.
    pub solver: SolverReport,
    /// Which design step produced the answer, and why.
    pub step: StepReport,
    /// The independent check.
    pub check: CheckReport,
    /// The check's warnings.
    pub warnings: Vec<String>,
    /// The vertex gains.
    pub vertices: Vec<VertexSummary>,
    /// The gains file written (only `etfc synthesize --out --json` sets it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gains_file: Option<String>,
}

impl SynthesisSummary {
    /// The summary of a synthesis.
    pub fn of(s: &Synthesis) -> Self {
        SynthesisSummary {
            status: "certified",
            objective: s.objective.name(),
            gamma: s.gamma,
            gamma_min: s.gamma_min,
            decay_rate: s.decay_rate,
            sigma: s.gains.sigma,
            lambda2: s.lambda2,
            lambda_n: s.lambda_n,
            min_lmi_eigenvalue: s.check.min_lmi_eigenvalue,
            min_lmi_scaled_eigenvalue: s.check.min_lmi_scaled_eigenvalue,
            s_min_eigenvalue: s.check.s_min_eigenvalue,
            spectral_radius: s.check.spectral_radius,
            agreement_radius: s.check.agreement_radius,
            solve_seconds: s.solve_seconds,
            solver: s.solver.clone(),
            step: s.step.clone(),
            check: s.check.clone(),
            warnings: s.check.warnings.clone(),
            vertices: s
                .gains
                .vertices
                .iter()
                .map(|v| VertexSummary {
                    theta: v.theta.clone(),
                    fx: to_rows(&v.fx),
                    fzeta: to_rows(&v.fzeta),
                })
                .collect(),
            gains_file: None,
        }
    }
}

/// The `synthesis` entry of a gains file written by etfc.
#[derive(Debug, Clone, Serialize)]
struct GainsFileSummary {
    objective: &'static str,
    decay_rate: Option<f64>,
    gamma_min: Option<f64>,
    lambda2: f64,
    lambda_n: f64,
    min_lmi_scaled_eigenvalue: f64,
    spectral_radius: f64,
    agreement_radius: f64,
}

/// The gains file (docs/method.md §8 JSON, with the certificate and a synthesis summary)
/// exactly as `etfc synthesize --out` writes it.
pub fn gains_file(s: &Synthesis) -> String {
    let summary = GainsFileSummary {
        objective: s.objective.name(),
        decay_rate: s.decay_rate,
        gamma_min: s.gamma_min,
        lambda2: s.lambda2,
        lambda_n: s.lambda_n,
        min_lmi_scaled_eigenvalue: s.check.min_lmi_scaled_eigenvalue,
        spectral_radius: s.check.spectral_radius,
        agreement_radius: s.check.agreement_radius,
    };
    let summary = serde_json::to_value(summary).expect("summary serializes");
    s.gains.to_json(Some(&s.certificate), Some(summary))
}

/// Gains read from a file (any tool's), checked against the scenario's model.
#[derive(Debug, Clone)]
pub struct GainsInput {
    /// The gains.
    pub gains: Gains,
    /// The certificate, if the file carries one.
    pub certificate: Option<Certificate>,
    /// The decay rate the file records for its certificate
    /// ([`Gains::recorded_decay_rate`]; `None`: none recorded, re-check at the
    /// design's rate).
    pub decay_rate: Option<Option<f64>>,
}

impl GainsInput {
    /// Re-checks the gains (and certificate) against the scenario at the decay rate
    /// the file records, or the design's when it records none.
    pub fn recheck(&self, sc: &Scenario) -> Result<synthesis::CheckReport> {
        synthesis::recheck_at(
            &sc.model,
            &sc.graph,
            &sc.design,
            self.decay_rate
                .unwrap_or_else(|| sc.design.effective_decay_rate()),
            &self.gains,
            self.certificate.as_ref(),
            None,
        )
    }
}

/// Parses gains-file text and checks that it fits the scenario's model.
pub fn read_gains(text: &str, sc: &Scenario) -> Result<GainsInput> {
    let (gains, certificate) = Gains::from_json(text)?;
    gains.validate_for(&sc.model)?;
    let decay_rate = Gains::recorded_decay_rate(text)?;
    Ok(GainsInput {
        gains,
        certificate,
        decay_rate,
    })
}

/// Where the gains of a run come from.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum GainsSource {
    /// Synthesize them from the scenario.
    Synthesize,
    /// Given (e.g. read with [`read_gains`]); they are re-checked against the
    /// scenario and what the check finds is reported as warnings.
    Given(GainsInput),
}

/// The gains of a run, with the synthesis that made them (if any) and the
/// findings of the re-check of given gains.
#[derive(Debug, Clone)]
pub struct RunGains {
    /// The gains to simulate with.
    pub gains: Gains,
    /// The synthesis, when the gains were synthesized.
    pub synthesis: Option<Synthesis>,
    /// Failures and warnings of the re-check of given gains (they do not stop
    /// the run: the simulation shows what the gains do).
    pub warnings: Vec<String>,
}

/// Synthesizes the gains, or re-checks the given ones.
pub fn gains_for(sc: &Scenario, source: GainsSource) -> Result<RunGains> {
    match source {
        GainsSource::Synthesize => {
            let s = synthesize(sc, None)?;
            Ok(RunGains {
                gains: s.gains.clone(),
                synthesis: Some(s),
                warnings: Vec::new(),
            })
        }
        GainsSource::Given(g) => {
            let report = g.recheck(sc)?;
            let warnings = report
                .failures
                .iter()
                .chain(&report.warnings)
                .cloned()
                .collect();
            Ok(RunGains {
                gains: g.gains,
                synthesis: None,
                warnings,
            })
        }
    }
}

/// Simulates the scenario with one estimator: [`simulate`] of `sc.model`,
/// `sc.graph` and `sc.sim` at the design's loop parameters
/// (`sc.design.loop_parameters()`). The one call for a run of a [`Scenario`];
/// a run at another σ than the design's takes [`simulate`] and an explicit
/// [`crate::config::LoopParameters`].
pub fn simulate_one(
    sc: &Scenario,
    gains: &Gains,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    simulate(
        &sc.model,
        &sc.graph,
        gains,
        &sc.sim,
        &sc.design.loop_parameters(),
        estimator,
        observer,
    )
}

/// One estimator's entry in [`RunReport::estimators`].
#[derive(Debug, Clone, Serialize)]
pub struct EstimatorReport {
    /// Mean formation error.
    pub mean_eta: f64,
    /// Trigger events.
    pub events: u64,
    /// Trigger rate.
    pub rate: f64,
    /// Steps where some true θ lies outside Θ.
    pub steps_outside_theta: usize,
    /// `‖z‖/‖f‖` (null when `f ≡ 0`).
    pub l2_ratio: f64,
    /// Samples K.
    pub steps: usize,
    /// Agents N.
    pub agents: usize,
    /// Events per agent.
    pub events_per_agent: Vec<u64>,
    /// Wall time, seconds.
    pub wall_seconds: f64,
    /// Table I's numbers (the paper run only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper: Option<PaperNumbers>,
    /// What the networked runtime reports (`etfc launch` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub network: Option<serde_json::Value>,
}

impl EstimatorReport {
    /// The entry of one run's metrics, with Table I's numbers when `paper`.
    pub fn of(m: &Metrics, paper: bool) -> Self {
        EstimatorReport {
            mean_eta: m.mean_eta,
            events: m.events,
            rate: m.rate,
            steps_outside_theta: m.steps_outside_theta,
            l2_ratio: m.l2_ratio,
            steps: m.steps,
            agents: m.agents,
            events_per_agent: m.events_per_agent.clone(),
            wall_seconds: m.wall_seconds,
            paper: paper.then(|| paper_numbers(m.estimator)),
            network: None,
        }
    }
}

/// The report of a run: the `results.json` / `--json` schema of
/// `etfc simulate` and `etfc paper`.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The scenario's name.
    pub scenario: String,
    /// Agents N.
    pub agents: usize,
    /// The γ of the gains (null when unknown).
    pub gamma: f64,
    /// The design σ.
    pub sigma: f64,
    /// The synthesis summary (null for given gains).
    pub synthesis: Option<SynthesisSummary>,
    /// Per estimator, by name.
    pub estimators: BTreeMap<String, EstimatorReport>,
    /// Wall time of the whole run, seconds.
    pub total_seconds: f64,
    /// The faults, when any is active.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults: Option<Faults>,
}

impl RunReport {
    /// Pretty JSON with sorted keys, as `etfc` prints and writes it.
    pub fn to_json_pretty(&self) -> String {
        let v = serde_json::to_value(self).expect("report serializes");
        serde_json::to_string_pretty(&v).expect("report serializes")
    }
}

/// Builds the report of a run; `paper` adds Table I's numbers, `seconds` is
/// the wall time of the whole run.
pub fn report(
    sc: &Scenario,
    gains: &Gains,
    synthesis: Option<&Synthesis>,
    results: &[Metrics],
    paper: bool,
    seconds: f64,
) -> RunReport {
    RunReport {
        scenario: sc.name.clone(),
        agents: sc.graph.n(),
        gamma: gains.gamma,
        sigma: sc.design.sigma,
        synthesis: synthesis.map(SynthesisSummary::of),
        estimators: results
            .iter()
            .map(|m| {
                (
                    m.estimator.name().to_string(),
                    EstimatorReport::of(m, paper),
                )
            })
            .collect(),
        total_seconds: seconds,
        faults: sc.sim.faults.is_active().then_some(sc.sim.faults),
    }
}

/// Hands [`run`] an observer for each estimator's simulation.
pub trait Observers {
    /// The observer of the run of `estimator`.
    fn observer(&mut self, estimator: EstimatorKind) -> &mut dyn Observer;
}

/// No observation.
impl Observers for () {
    fn observer(&mut self, _: EstimatorKind) -> &mut dyn Observer {
        self
    }
}

/// Keeps every step of every estimator's run in a [`Recorder`].
#[derive(Debug, Clone, Default)]
pub struct Recorders {
    /// Output dimension ny.
    pub ny: usize,
    /// One recorder per estimator, in run order.
    pub runs: Vec<(EstimatorKind, Recorder)>,
}

impl Recorders {
    /// Recorders for outputs of dimension `ny`.
    pub fn new(ny: usize) -> Self {
        Recorders {
            ny,
            runs: Vec::new(),
        }
    }
}

impl Observers for Recorders {
    fn observer(&mut self, estimator: EstimatorKind) -> &mut dyn Observer {
        self.runs.push((estimator, Recorder::new(self.ny)));
        &mut self.runs.last_mut().expect("just pushed").1
    }
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct Run {
    /// The report (`results.json`).
    pub report: RunReport,
    /// The gains simulated with.
    pub gains: Gains,
    /// The synthesis, when the gains were synthesized.
    pub synthesis: Option<Synthesis>,
    /// The metrics, in the order of the estimators.
    pub metrics: Vec<Metrics>,
    /// Findings of the re-check of given gains.
    pub warnings: Vec<String>,
}

/// The whole pipeline: gains (synthesized or given), every estimator in order,
/// the report. `paper` adds Table I's numbers to the report.
pub fn run(
    sc: &Scenario,
    source: GainsSource,
    estimators: &[EstimatorKind],
    observers: &mut dyn Observers,
    paper: bool,
) -> Result<Run> {
    let started = Instant::now();
    let RunGains {
        gains,
        synthesis,
        warnings,
    } = gains_for(sc, source)?;
    let mut metrics = Vec::with_capacity(estimators.len());
    for &e in estimators {
        metrics.push(simulate_one(sc, &gains, e, observers.observer(e))?);
    }
    let report = report(
        sc,
        &gains,
        synthesis.as_ref(),
        &metrics,
        paper,
        started.elapsed().as_secs_f64(),
    );
    Ok(Run {
        report,
        gains,
        synthesis,
        metrics,
        warnings,
    })
}

/// `etfc paper`: the paper's scenario, synthesized, every estimator, Table I.
pub fn paper(observers: &mut dyn Observers) -> Result<Run> {
    let sc = Scenario::paper();
    run(
        &sc,
        GainsSource::Synthesize,
        &sc.estimators.clone(),
        observers,
        true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_matches_the_built_problem() {
        let sc = crate::scenario::Scenario::paper();
        let size = crate::synthesis::problem_size(&sc.model, &sc.graph, &sc.design).unwrap();
        let (n_vars, n_lmis, lmi_dim, _) = synthesis_estimate(&sc.model, &sc.design);
        assert_eq!(n_vars, size.n_vars);
        assert_eq!(lmi_dim, size.lmi_dim);
        assert!(n_lmis >= size.n_lmis);
    }
}
