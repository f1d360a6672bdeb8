//! What a run needs besides model, graph and gains: [`LoopParameters`] (trigger
//! level, filter) and [`SimConfig`] (horizon, references, initial states, disturbances, faults),
//! shared by the vectorized simulator ([`crate::simulation`]) and the agent
//! runtime ([`crate::agent`]). Re-exported as `etfc::simulation::SimConfig`.

use crate::error::{Error, Result};
use crate::estimator::{CleHeading, EstimatorKind};
use crate::faults::Faults;
use crate::graph::Graph;
use crate::model::{LpvModel, Scheduling};
use crate::trigger::TriggerMode;
use serde::{Deserialize, Serialize};

/// A rectangular disturbance pulse on one channel of one agent's `w`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Agent (0-based here; 1-based in files).
    pub agent: usize,
    /// Channel of `w` (0-based here; 1-based in files).
    pub channel: usize,
    /// Value while active.
    pub value: f64,
    /// Start time in seconds (inclusive).
    pub from: f64,
    /// End time in seconds (inclusive).
    pub to: f64,
}

/// The parameters that a synthesis and the simulation of its loop share: the
/// trigger level `σ` of (ETC) and the filter `W_z(z) = β_z/(z + α_z)` of the
/// performance output, and whether `f = [r; w]` or `f = r`.
///
/// A [`crate::scenario::Scenario`] holds them once, in its
/// [`crate::synthesis::Design`] (scenario section `[design]`);
/// [`crate::synthesis::Design::loop_parameters`] gives them to the simulation,
/// which takes them next to its [`SimConfig`]. Running gains at another `σ`
/// than they were synthesized for (`etfc simulate --gains FILE`) is then an
/// explicit `LoopParameters { sigma, ..lp }`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopParameters {
    /// Trigger level `σ > 0` of (ETC); `σ_x = 1/σ` in the LMI.
    pub sigma: f64,
    /// Filter pole parameter `α_z` of `W_z(z) = β_z/(z + α_z)`.
    pub alpha_z: f64,
    /// Filter gain `β_z`.
    pub beta_z: f64,
    /// `f = [r; w]` (true: the ℓ2 ratio counts the disturbance) or `f = r`
    /// (false, as published).
    pub include_disturbance: bool,
}

impl Default for LoopParameters {
    /// The paper's: σ = 1e−3, α_z = 0.01, β_z = 0.1, f = r.
    fn default() -> Self {
        LoopParameters {
            sigma: 1e-3,
            alpha_z: 0.01,
            beta_z: 0.1,
            include_disturbance: false,
        }
    }
}

impl LoopParameters {
    /// The paper's filter and `f = r` at trigger level `sigma`.
    pub fn with_sigma(sigma: f64) -> Self {
        LoopParameters {
            sigma,
            ..LoopParameters::default()
        }
    }

    /// Checks every field: `σ`, `α_z`, `β_z` finite, `σ > 0`, `|α_z| < 1`
    /// (the filter pole `−α_z` inside the unit circle) and `β_z ≠ 0`. The one
    /// place of these checks: [`crate::synthesis::Design::validate`] delegates
    /// here, and every run ([`crate::simulation::simulate`],
    /// [`crate::simulation::simulate_agents`], [`crate::agent::Agent::new`])
    /// calls it. The error is [`Error::Design`] naming the field.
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
        Ok(())
    }
}

/// Everything a run needs besides model, graph, gains and the
/// [`LoopParameters`].
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Final time `T` in seconds; `K = T/Ts + 1` samples.
    pub t_final: f64,
    /// Trigger iteration.
    pub trigger: TriggerMode,
    /// CLE heading variant.
    pub cle_heading: CleHeading,
    /// Controller scheduling outside Θ.
    pub controller: Scheduling,
    /// Constant world-frame references, one row of `ny` per agent.
    pub references: Vec<Vec<f64>>,
    /// Reference changes: from time `t` (s) on, the rows given (N × ny).
    pub reference_changes: Vec<(f64, Vec<Vec<f64>>)>,
    /// Initial states, one row of `nx` per agent.
    pub initial_state: Vec<Vec<f64>>,
    /// Initial headings (rad), one per agent (ignored without a rotating frame).
    pub initial_heading: Vec<f64>,
    /// Disturbance pulses.
    pub disturbances: Vec<Disturbance>,
    /// Exogenous signals per step, replacing references, pulses and the
    /// scheduling map (used by `verify` for the ℓ2 test of Theorem 1).
    pub exogenous: Option<Exogenous>,
    /// Message loss and delay (beyond the paper; none by default).
    pub faults: Faults,
}

/// Per-step exogenous signals (`K` steps): references, disturbances and,
/// optionally, a scheduling sequence common to all agents (homogeneous
/// scheduling, Assumption 1) that replaces `θ = C_θ x` in plant and controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Exogenous {
    /// `r_k`, `K × (N·ny)`, agent-major within a step.
    pub r: Vec<f64>,
    /// `w_k`, `K × (N·nw)`.
    pub w: Vec<f64>,
    /// `θ_k`, `K × nθ`, common to all agents (None: `θ = C_θ x`).
    pub theta: Option<Vec<f64>>,
}

impl SimConfig {
    /// A configuration with zero references, states and no disturbances, the clean
    /// semantics (fixpoint trigger, CLE heading estimate, clamped controller).
    pub fn new(n: usize, model: &LpvModel, t_final: f64) -> Self {
        SimConfig {
            t_final,
            trigger: TriggerMode::Fixpoint,
            cle_heading: CleHeading::Estimate,
            controller: Scheduling::Clamp,
            references: vec![vec![0.0; model.ny()]; n],
            reference_changes: vec![],
            initial_state: vec![vec![0.0; model.nx()]; n],
            initial_heading: vec![0.0; n],
            disturbances: vec![],
            exogenous: None,
            faults: Faults::default(),
        }
    }

    /// Number of samples `K = T/Ts + 1`.
    pub fn steps(&self, ts: f64) -> usize {
        (self.t_final / ts + 1e-9).floor() as usize + 1
    }

    /// Checks sizes and ranges against model and graph; errors name the item.
    // Size: about 115 lines, one check per field, each with its own message.
    pub fn validate(&self, model: &LpvModel, graph: &Graph, est: EstimatorKind) -> Result<()> {
        let n = graph.n();
        let e = |m: String| Err(Error::Simulation(m));
        if !(self.t_final.is_finite() && self.t_final > 0.0) {
            return e(format!("t_final must be > 0 (got {})", self.t_final));
        }
        if est == EstimatorKind::Cle && !graph.is_complete() {
            return e(format!(
                "the closed-loop estimator (cle) needs a complete graph: every agent simulates \
                 the whole network, but this {:?} graph on {n} agents is not complete; use zoh \
                 or ole",
                graph.kind()
            ));
        }
        let rows = |what: &str, r: &[Vec<f64>], width: usize| -> Result<()> {
            if r.len() != n {
                return Err(Error::Simulation(format!(
                    "{what} has {} rows, expected one per agent (N = {n})",
                    r.len()
                )));
            }
            for (i, row) in r.iter().enumerate() {
                if row.len() != width {
                    return Err(Error::Simulation(format!(
                        "{what}: row of agent {} has {} values, expected {width}",
                        i + 1,
                        row.len()
                    )));
                }
                if row.iter().any(|v| !v.is_finite()) {
                    return Err(Error::Simulation(format!(
                        "{what}: row of agent {} has a non-finite value",
                        i + 1
                    )));
                }
            }
            Ok(())
        };
        rows("reference", &self.references, model.ny())?;
        for (t, r) in &self.reference_changes {
            if !(t.is_finite() && *t >= 0.0 && *t <= self.t_final) {
                return e(format!(
                    "a reference change at t = {t} lies outside the run [0, {}]",
                    self.t_final
                ));
            }
            rows(&format!("reference change at t = {t}"), r, model.ny())?;
        }
        rows("initial_state", &self.initial_state, model.nx())?;
        if self.initial_heading.len() != n || self.initial_heading.iter().any(|v| !v.is_finite()) {
            return e(format!(
                "initial_heading needs {n} finite values, got {}",
                self.initial_heading.len()
            ));
        }
        for (k, d) in self.disturbances.iter().enumerate() {
            let k = k + 1;
            if d.agent >= n {
                return e(format!(
                    "disturbance {k}: agent {} does not exist (agents are 1..{n})",
                    d.agent + 1
                ));
            }
            if d.channel >= model.nw() {
                return e(format!(
                    "disturbance {k}: channel {} does not exist (w has channels 1..{})",
                    d.channel + 1,
                    model.nw()
                ));
            }
            if !(d.value.is_finite() && d.from.is_finite() && d.to.is_finite()) {
                return e(format!("disturbance {k}: value and window must be finite"));
            }
            if d.from > d.to {
                return e(format!(
                    "disturbance {k}: window from = {} is after to = {}",
                    d.from, d.to
                ));
            }
            if d.from < 0.0 || d.to > self.t_final {
                return e(format!(
                    "disturbance {k}: window [{}, {}] lies outside the run [0, {}]",
                    d.from, d.to, self.t_final
                ));
            }
        }
        self.faults.validate()?;
        if self.faults.is_active() && self.exogenous.is_some() {
            return e("faults and exogenous signals cannot be combined".into());
        }
        if let Some(x) = &self.exogenous {
            let kk = self.steps(model.ts);
            if x.r.len() != kk * n * model.ny() || x.w.len() != kk * n * model.nw() {
                return e(format!(
                    "exogenous signals need {kk} steps of N·ny = {} references and N·nw = {} \
                     disturbances",
                    n * model.ny(),
                    n * model.nw()
                ));
            }
            if let Some(th) = &x.theta {
                if th.len() != kk * model.ntheta() {
                    return e(format!("exogenous θ needs {kk} × nθ values"));
                }
            }
            if x.r.iter().chain(&x.w).any(|v| !v.is_finite()) {
                return e("exogenous signals must be finite".into());
            }
        }
        Ok(())
    }

    /// The sample windows `[a, b]` of the disturbance pulses (inclusive).
    pub(crate) fn disturbance_windows(&self, ts: f64) -> Vec<(usize, usize)> {
        self.disturbances
            .iter()
            .map(|d| {
                let a = (d.from / ts - 1e-9).ceil().max(0.0) as usize;
                let b = (d.to / ts + 1e-9).floor() as usize;
                (a, b)
            })
            .collect()
    }
}
