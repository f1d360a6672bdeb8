//! The errors of the networked runtime (`etfc agent`, `etfc launch`), as a
//! type: callers decide from [`NetFault`], never from the text of a message.
//! A supervised agent reports its fault to its launcher in the JSON error
//! document on its stdout (`status`, `error.step`).

use serde::{Deserialize, Serialize};

/// What went wrong in a networked run, without the details.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum NetFault {
    /// Another agent left a lockstep run before its end.
    PeerLeft,
    /// No word from other agents (or the coordinator) within `--timeout`.
    Timeout,
    /// Messages of a step did not arrive within `--timeout`.
    Late,
    /// The other agents were not reachable at start-up.
    Unreachable,
    /// Two processes of one run use the same `--id`.
    DuplicateId,
    /// More trigger rounds in one step than there are agents.
    TooManyRounds,
    /// The launcher of a supervised agent went away.
    LauncherGone,
}

impl NetFault {
    /// The word of the JSON error document (`status`).
    pub fn name(self) -> &'static str {
        match self {
            NetFault::PeerLeft => "peer-left",
            NetFault::Timeout => "timeout",
            NetFault::Late => "late",
            NetFault::Unreachable => "unreachable",
            NetFault::DuplicateId => "duplicate-id",
            NetFault::TooManyRounds => "too-many-rounds",
            NetFault::LauncherGone => "launcher-gone",
        }
    }

    /// Whether an agent with this fault stopped because another one did (the
    /// launcher reports the first real cause, not these).
    pub fn is_knock_on(self) -> bool {
        matches!(
            self,
            NetFault::PeerLeft | NetFault::Timeout | NetFault::Late | NetFault::LauncherGone
        )
    }
}

/// An error of the networked runtime, with what the message names.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum NetError {
    /// Another agent left a lockstep run.
    #[error(
        "agent {agent}: agent {peer} left at step {step}; a lockstep run cannot continue \
         without it"
    )]
    PeerLeft {
        /// This agent (1-based).
        agent: usize,
        /// The agent that left (1-based).
        peer: usize,
        /// The step.
        step: u64,
    },
    /// The coordinator heard nothing from some agents.
    #[error(
        "agent {agent} (coordinator): no word from agents {missing} for {seconds:.0} s at step \
         {step}, round {round}: stopped (lockstep)"
    )]
    AgentsSilent {
        /// This agent (1-based).
        agent: usize,
        /// The silent agents, as a list for the message.
        missing: String,
        /// The timeout, seconds.
        seconds: f64,
        /// The step.
        step: u64,
        /// The trigger round.
        round: u32,
    },
    /// An agent heard nothing from the coordinator.
    #[error(
        "agent {agent}: no word from the coordinator (agent 1) for {seconds:.0} s at step \
         {step}, round {round}: stopped (lockstep)"
    )]
    CoordinatorSilent {
        /// This agent (1-based).
        agent: usize,
        /// The timeout, seconds.
        seconds: f64,
        /// The step.
        step: u64,
        /// The trigger round.
        round: u32,
    },
    /// Messages of a step did not arrive.
    #[error(
        "agent {agent}: the messages of agents {missing} (step {step}, round {round}) did not \
         arrive within {seconds:.0} s: stopped (lockstep)"
    )]
    Late {
        /// This agent (1-based).
        agent: usize,
        /// The agents whose messages are missing, as a list for the message.
        missing: String,
        /// The step.
        step: u64,
        /// The trigger round.
        round: u32,
        /// The timeout, seconds.
        seconds: f64,
    },
    /// Two processes use the same id.
    #[error("two agents run with --id {id}: another process on this network uses the same id")]
    DuplicateId {
        /// The id (1-based).
        id: usize,
    },
    /// More trigger rounds than agents in one step.
    #[error("agent {agent}: more than {rounds} trigger rounds at step {step}")]
    TooManyRounds {
        /// This agent (1-based).
        agent: usize,
        /// The bound.
        rounds: usize,
        /// The step.
        step: u64,
    },
    /// The launcher of a supervised agent went away.
    #[error("the launcher went away; agent stopped")]
    LauncherGone,
}

impl NetError {
    /// The kind of this error.
    pub fn fault(&self) -> NetFault {
        match self {
            NetError::PeerLeft { .. } => NetFault::PeerLeft,
            NetError::AgentsSilent { .. } | NetError::CoordinatorSilent { .. } => NetFault::Timeout,
            NetError::Late { .. } => NetFault::Late,
            NetError::DuplicateId { .. } => NetFault::DuplicateId,
            NetError::TooManyRounds { .. } => NetFault::TooManyRounds,
            NetError::LauncherGone => NetFault::LauncherGone,
        }
    }

    /// The step at which the run failed, when there is one.
    pub fn step(&self) -> Option<u64> {
        match self {
            NetError::PeerLeft { step, .. }
            | NetError::AgentsSilent { step, .. }
            | NetError::CoordinatorSilent { step, .. }
            | NetError::Late { step, .. }
            | NetError::TooManyRounds { step, .. } => Some(*step),
            NetError::DuplicateId { .. } | NetError::LauncherGone => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_words_round_trip_through_json() {
        for f in [
            NetFault::PeerLeft,
            NetFault::Timeout,
            NetFault::Late,
            NetFault::Unreachable,
            NetFault::DuplicateId,
            NetFault::TooManyRounds,
            NetFault::LauncherGone,
        ] {
            let s = serde_json::to_string(&f).unwrap();
            assert_eq!(s, format!("\"{}\"", f.name()));
            assert_eq!(serde_json::from_str::<NetFault>(&s).unwrap(), f);
        }
    }

    #[test]
    fn knock_on_faults_are_the_waiting_ones() {
        let e = NetError::PeerLeft {
            agent: 2,
            peer: 3,
            step: 7,
        };
        assert!(e.fault().is_knock_on());
        assert_eq!(e.step(), Some(7));
        assert!(!NetError::DuplicateId { id: 1 }.fault().is_knock_on());
        assert!(!NetFault::TooManyRounds.is_knock_on());
    }
}
