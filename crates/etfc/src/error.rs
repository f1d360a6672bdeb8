//! Typed errors of the library.
//!
//! Every error names the item at fault (a matrix, a key, an agent) so that the
//! CLI can print it as-is. [`Error::is_input_error`] separates bad input
//! (exit code 2) from a computation that failed (exit code 1).

use crate::estimator::EstimatorKind;
use thiserror::Error;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in etfc.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// The agent model is malformed (sizes, NaN, empty vertex list, ...).
    #[error("invalid agent model: {0}")]
    Model(String),
    /// The communication graph is malformed or disconnected.
    #[error("invalid graph: {0}")]
    Graph(String),
    /// A design parameter is out of range.
    #[error("invalid design parameter `{name}`: {message}")]
    Design {
        /// The parameter's name as in the scenario file.
        name: &'static str,
        /// What is wrong and what was expected.
        message: String,
    },
    /// The synthesis did not produce a certified controller.
    #[error("synthesis failed ({}): {message}", failure.status())]
    Synthesis {
        /// What failed, as a type (decide from this, never from `message`).
        failure: crate::failure::SynthesisFailure,
        /// Plain-language explanation and what to try.
        message: String,
    },
    /// A gains file does not parse or does not fit the model.
    #[error("gains: {0}")]
    Gains(String),
    /// A scenario file is malformed.
    #[error("{0}")]
    Scenario(String),
    /// A simulation set-up is inconsistent (agent or channel out of range, CLE on an incomplete graph, ...).
    #[error("simulation set-up: {0}")]
    Simulation(String),
    /// A simulation diverged (a failed computation, not bad input).
    #[error("simulation diverged: {0}")]
    Diverged(Divergence),
    /// The input is valid but larger than a documented limit (input bytes,
    /// estimated memory); the message has the estimate and how to raise it.
    #[error("{0}")]
    Limit(String),
    /// A numerical computation on valid input failed (an eigensolver that did not
    /// converge, ...): exit code 1, not bad input.
    #[error("{0}")]
    Computation(String),
    /// Reading or writing a file failed. A missing, unreadable or malformed file
    /// is bad input (exit 2); any other I/O failure (a device error, a full
    /// disk) is a failed computation (exit 1).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying I/O error.
        source: std::io::Error,
    },
}

impl Error {
    /// `true` when the user's input is at fault (exit code 2), `false` when a
    /// computation failed on valid input (exit code 1).
    pub fn is_input_error(&self) -> bool {
        // Every variant is named: a new one must be classified here.
        match self {
            Error::Model(_)
            | Error::Graph(_)
            | Error::Design { .. }
            | Error::Gains(_)
            | Error::Scenario(_)
            | Error::Simulation(_)
            | Error::Limit(_) => true,
            Error::Synthesis { .. } | Error::Diverged(_) | Error::Computation(_) => false,
            Error::Io { source, .. } => io_is_input(source),
        }
    }

    pub(crate) fn design(name: &'static str, message: impl Into<String>) -> Self {
        Error::Design {
            name,
            message: message.into(),
        }
    }
}

/// Where a closed loop diverged: the first step at which a state became
/// non-finite. Its `Display` is the message of [`Error::Diverged`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Divergence {
    /// The agent (0-based) whose state became non-finite, when one agent's
    /// runtime noticed it; `None` when the vectorized simulator did (all agents
    /// at once).
    pub agent: Option<usize>,
    /// Time of the step (s).
    pub t: f64,
    /// The estimator of the run.
    pub estimator: EstimatorKind,
    /// Whether the message points to `etfc verify` as the next step (the gains
    /// are the first suspect). A caller that knows a cause `verify` cannot see
    /// (θ left Θ) clears it.
    pub check_gains: bool,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.agent {
            Some(i) => write!(f, "the state of agent {} became non-finite", i + 1)?,
            None => f.write_str("the state became non-finite")?,
        }
        write!(
            f,
            " at t = {:.4} s with the {} estimator: the closed loop diverged",
            self.t,
            self.estimator.name()
        )?;
        if self.check_gains {
            f.write_str(" (check the gains with `etfc verify`)")?;
        }
        Ok(())
    }
}

/// Whether an I/O error is the user's to fix (the path, its permissions, its
/// contents) rather than a failure of the machine.
pub(crate) fn io_is_input(e: &std::io::Error) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        e.kind(),
        K::NotFound
            | K::PermissionDenied
            | K::AlreadyExists
            | K::InvalidInput
            | K::InvalidData
            | K::IsADirectory
            | K::NotADirectory
            | K::FileTooLarge
            | K::InvalidFilename
            | K::ReadOnlyFilesystem
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn divergence_points_to_verify_only_when_asked() {
        let mut d = Divergence {
            agent: None,
            t: 1.25,
            estimator: EstimatorKind::Ole,
            check_gains: true,
        };
        let with = Error::Diverged(d.clone()).to_string();
        assert!(
            with.starts_with("simulation diverged: the state became non-finite at t = 1.2500 s")
        );
        assert!(
            with.ends_with(" (check the gains with `etfc verify`)"),
            "{with}"
        );
        d.check_gains = false;
        d.agent = Some(2);
        let without = Error::Diverged(d).to_string();
        assert!(
            without.contains("the state of agent 3 became non-finite"),
            "{without}"
        );
        assert!(!without.contains("etfc verify"), "{without}");
        assert!(!Error::Diverged(Divergence {
            agent: None,
            t: 0.0,
            estimator: EstimatorKind::Zoh,
            check_gains: true,
        })
        .is_input_error());
    }
}
