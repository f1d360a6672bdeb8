//! The paper's metrics (docs/method.md §6) and per-step records.
//!
//! Samples `k = 0 … K−1`, `K = T/Ts + 1`. Mean formation error
//! `(1/K) Σ_k ‖η_k‖₂` over the whole network (true positions); trigger events =
//! all messages of all agents; trigger rate = events/(N·K); steps with some true
//! `θ` outside `Θ`; ℓ2 ratio `‖z‖/‖f‖` with `f` as in the synthesis.

use crate::estimator::EstimatorKind;
use serde::Serialize;

/// Results of one simulation run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// The estimator that ran.
    pub estimator: EstimatorKind,
    /// Number of agents `N`.
    pub agents: usize,
    /// Number of samples `K`.
    pub steps: usize,
    /// `(1/K) Σ_k ‖η_k‖₂`.
    pub mean_eta: f64,
    /// Total trigger events (messages).
    pub events: u64,
    /// Events per agent (agent 1 first).
    pub events_per_agent: Vec<u64>,
    /// `events / (N·K)`.
    pub rate: f64,
    /// Steps where some agent's true θ lies outside Θ.
    pub steps_outside_theta: usize,
    /// `‖z‖_ℓ2 / ‖f‖_ℓ2` over the run (NaN when `f ≡ 0`).
    pub l2_ratio: f64,
    /// Wall time of the run, seconds (not part of the deterministic output).
    pub wall_seconds: f64,
}

/// What the simulator exposes at every step (borrowed; copy what you keep).
#[derive(Debug)]
pub struct StepView<'a> {
    /// Step index `k`.
    pub k: usize,
    /// Time `t_k = k·Ts`.
    pub t: f64,
    /// `‖η_k‖₂` of the whole network (true positions).
    pub eta_norm: f64,
    /// Which agents sent a message at this step.
    pub sent: &'a [bool],
    /// World positions `p^i` (N × ny, agent-major).
    pub positions: &'a [f64],
    /// Headings `φ^i` (zeros without a rotating frame).
    pub headings: &'a [f64],
    /// Whether some agent's θ lies outside Θ.
    pub outside_theta: bool,
    /// Post-message estimates `p̂^i` as every holder has them (N × ny).
    pub estimates: &'a [f64],
    /// `e^iᵀe^i` with the post-message estimates (`e = p̂ − p`).
    pub error_sq: &'a [f64],
    /// `η̂^iᵀη̂^i` of the formation error actually used by the controller.
    pub eta_hat_sq: &'a [f64],
    /// True integrator states `ζ^i` (N × ny), before the update of this step.
    pub zeta: &'a [f64],
    /// The shared estimates `ζ̂^i` (CLE; equal to the predictions otherwise unused).
    pub zeta_hat: &'a [f64],
}

/// Receives every step of a simulation (streaming output, recorders).
pub trait Observer {
    /// Called once per step, after the trigger and before the plant update.
    fn step(&mut self, view: &StepView<'_>);

    /// Whether the per-agent trigger terms (`error_sq`, `eta_hat_sq`) are read;
    /// `false` saves their computation.
    fn wants_details(&self) -> bool {
        true
    }
}

/// An observer that ignores everything.
impl Observer for () {
    fn step(&mut self, _: &StepView<'_>) {}
    fn wants_details(&self) -> bool {
        false
    }
}

/// Keeps the whole time series in memory (for figures and CSV files).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Recorder {
    /// Output dimension (positions per agent).
    pub ny: usize,
    /// Times.
    pub t: Vec<f64>,
    /// `‖η_k‖₂`.
    pub eta_norm: Vec<f64>,
    /// Messages per step (all agents).
    pub messages: Vec<u32>,
    /// Per step, per agent: sent or not.
    pub sent: Vec<Vec<bool>>,
    /// Per step: world positions (N × ny, agent-major).
    pub positions: Vec<Vec<f64>>,
    /// Per step: headings.
    pub headings: Vec<Vec<f64>>,
}

impl Recorder {
    /// A recorder for outputs of dimension `ny`.
    pub fn new(ny: usize) -> Self {
        Recorder {
            ny,
            ..Default::default()
        }
    }
}

impl Observer for Recorder {
    fn step(&mut self, v: &StepView<'_>) {
        self.t.push(v.t);
        self.eta_norm.push(v.eta_norm);
        self.messages
            .push(v.sent.iter().filter(|s| **s).count() as u32);
        self.sent.push(v.sent.to_vec());
        self.positions.push(v.positions.to_vec());
        self.headings.push(v.headings.to_vec());
    }
}
