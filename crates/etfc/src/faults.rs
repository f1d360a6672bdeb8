//! Communication faults, which the paper ignores: message loss and delay.
//!
//! Every message `κ` from agent `j` to a neighbor `i`, sent at step `k` in
//! trigger round `r`, is lost with probability `drop`, decided by a hash of
//! `(seed, j, i, k, r)` — not by a stream of random numbers — so the decision
//! is the same in the simulator and in the networked runtime, whatever order the
//! messages are handled in. A message that is not lost arrives `delay` steps
//! later (0: within the same step, as in the paper) and is applied on arrival:
//! the receiver replaces its prediction of `j` by the message's content, as it
//! was sent, or — with [`Faults::age_delayed`] — aged through the estimator's
//! prediction over the steps in transit.
//!
//! The sender never learns of a loss: it sets its own estimate (the one its
//! trigger compares with) as if the message had arrived. With faults, the
//! holders of an agent's estimate can therefore disagree, and each agent keeps
//! its own copies ([`crate::agent::Agent`]).

use crate::error::{Error, Result};
use crate::rng::{split_mix, unit_f64};
use serde::{Deserialize, Serialize};

/// Message loss and delay (beyond the paper; off by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Faults {
    /// Probability in `[0, 1)` that one message to one receiver is lost.
    #[serde(default)]
    pub drop: f64,
    /// Delay in steps (each of `Ts` seconds) before a message is applied.
    #[serde(default)]
    pub delay: usize,
    /// Seed of the loss decisions.
    #[serde(default)]
    pub seed: u64,
    /// Age a delayed message before applying it: the receiver's prediction
    /// of the sender is the message's content carried forward through the
    /// estimator's prediction over the steps it spent in transit, as if it
    /// had arrived on time and nothing had come since (scenario key
    /// `[faults] age_delayed`). The ZOH predicts a constant, so it is
    /// unchanged; the OLE runs `x̃ = A(θ̂)x̂`, `φ̃ = φ̂ + c_φᵀx̂` once per
    /// step of age. Not for the CLE, whose prediction needs the receiver's
    /// past estimates of the whole network.
    #[serde(default)]
    pub age_delayed: bool,
}

impl Faults {
    /// Whether any fault is switched on.
    pub fn is_active(&self) -> bool {
        self.drop > 0.0 || self.delay > 0
    }

    /// Checks the ranges; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.drop.is_finite() && (0.0..1.0).contains(&self.drop)) {
            return Err(Error::Simulation(format!(
                "faults.drop must be a probability in [0, 1) (got {})",
                self.drop
            )));
        }
        if self.delay > 1_000_000 {
            return Err(Error::Simulation(format!(
                "faults.delay = {} steps is beyond any run; use at most 1000000",
                self.delay
            )));
        }
        Ok(())
    }

    /// Whether the message of `sender` at `(step, round)` is lost for `receiver`.
    pub fn dropped(&self, sender: usize, receiver: usize, step: u64, round: u32) -> bool {
        if self.drop <= 0.0 {
            return false;
        }
        let mut h = self.seed;
        for v in [sender as u64, receiver as u64, step, u64::from(round)] {
            h = split_mix(h ^ split_mix(v));
        }
        unit_f64(h) < self.drop
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_rate_matches_the_probability_and_the_seed_matters() {
        let f = Faults {
            drop: 0.2,
            delay: 0,
            seed: 7,
            age_delayed: false,
        };
        let n = 100_000u64;
        let lost = (0..n).filter(|&k| f.dropped(1, 2, k, 0)).count() as f64;
        assert!(
            (lost / n as f64 - 0.2).abs() < 0.01,
            "rate {}",
            lost / n as f64
        );
        let g = Faults { seed: 8, ..f };
        let differ = (0..1000).filter(|&k| f.dropped(1, 2, k, 0) != g.dropped(1, 2, k, 0));
        assert!(differ.count() > 100);
        // Direction matters: 1→2 and 2→1 are different links.
        let asym = (0..1000).filter(|&k| f.dropped(1, 2, k, 0) != f.dropped(2, 1, k, 0));
        assert!(asym.count() > 100);
        assert!(!Faults::default().dropped(1, 2, 3, 0));
    }

    #[test]
    fn ranges_are_checked() {
        for bad in [-0.1, 1.0, f64::NAN] {
            let f = Faults {
                drop: bad,
                ..Default::default()
            };
            assert!(f
                .validate()
                .unwrap_err()
                .to_string()
                .contains("faults.drop"));
        }
        assert!(Faults::default().validate().is_ok());
    }
}
