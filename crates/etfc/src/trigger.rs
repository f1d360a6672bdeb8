//! The event trigger (ETC): agent `i` sends when `e^iᵀe^i > ε + σ·η̂^iᵀη̂^i`
//! (paper eq. (ETC), docs/method.md §5), using only what agent `i` knows: its own true
//! output, the shared estimates, and its neighbors' estimates.

use serde::{Deserialize, Serialize};

/// The tolerance `ε_trig` added to the right-hand side (docs/method.md §5).
pub const EPS_TRIG: f64 = 1e-10;

/// How the trigger test is iterated within a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum TriggerMode {
    /// As published: one test, all agents at once, on the predictions.
    SinglePass,
    /// Clean: repeat the test with the updated estimates until no agent has a new
    /// violation (each agent sends at most once per step), so that
    /// `e'e ≤ ε + σ·η̂'η̂` holds for the `η̂` actually used, as the proof assumes.
    #[default]
    Fixpoint,
}

/// Whether the trigger condition is violated: `e'e > ε + σ·η̂'η̂`.
#[inline]
pub fn violated(e_sq: f64, eta_sq: f64, sigma: f64) -> bool {
    e_sq > EPS_TRIG + sigma * eta_sq
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn threshold() {
        assert!(!violated(1e-3, 1.0, 1e-3));
        assert!(violated(1e-3 + 1e-9, 1.0, 1e-3));
        assert!(!violated(0.0, 0.0, 1e-3));
    }
}
