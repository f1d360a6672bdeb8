//! The three interchangeable estimators of paper §III-C (docs/method.md §5).
//!
//! Every agent holds, for itself and each neighbor `j`, the same estimate of `j`
//! (it is built only from `j`'s messages). The simulator therefore keeps **one**
//! copy per agent, which is exact, and `O(N)` in memory.
//!
//! | estimator | message `κ^i` | prediction of `p̃^j` for the next step |
//! |---|---|---|
//! | ZOH | world output `p^i` | hold: `p̃ = p̂` |
//! | OLE | `x^i`, `θ^i = C_θ x^i`, heading `φ^i` | open loop, no input: `x̃ = A(θ̂)x̂` |
//! | CLE | `x^i`, `θ^i`, `ζ^i`, `φ^i` | the whole network in closed loop on the estimates (complete graph only) |

use serde::{Deserialize, Serialize};

/// Which estimator the agents run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum EstimatorKind {
    /// Zero-order hold: `κ = p^i`; the estimate holds the last message.
    Zoh,
    /// Open-loop estimation: `κ = (x^i, θ^i, φ^i)`; predicts `x̃ = A(C_θ x̂) x̂`.
    Ole,
    /// Closed-loop estimation: `κ = (x^i, θ^i, ζ^i, φ^i)`; every agent simulates
    /// the network's closed loop on the estimates. Needs a complete graph.
    Cle,
}

impl EstimatorKind {
    /// All three, in the paper's order.
    pub const ALL: [EstimatorKind; 3] =
        [EstimatorKind::Zoh, EstimatorKind::Ole, EstimatorKind::Cle];

    /// The short name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Zoh => "zoh",
            EstimatorKind::Ole => "ole",
            EstimatorKind::Cle => "cle",
        }
    }

    /// The size of one message `κ` in scalars, for a model of the given sizes
    /// (headings count only when a rotating frame exists).
    pub(crate) fn message_len(self, nx: usize, ny: usize, ntheta: usize, frame: bool) -> usize {
        let f = usize::from(frame);
        match self {
            EstimatorKind::Zoh => ny,
            EstimatorKind::Ole => nx + ntheta + f,
            EstimatorKind::Cle => nx + ntheta + ny + f,
        }
    }
}

impl std::str::FromStr for EstimatorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "zoh" => Ok(EstimatorKind::Zoh),
            "ole" => Ok(EstimatorKind::Ole),
            "cle" => Ok(EstimatorKind::Cle),
            _ => Err(format!(
                "unknown estimator `{s}` (expected zoh, ole or cle)"
            )),
        }
    }
}

impl std::fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which heading the CLE uses to rotate the predicted formation error into agent
/// `j`'s frame (docs/method.md §5 step 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum CleHeading {
    /// As published: the heading predicted for step k at step k−1 (not reset by a
    /// message), and `R = 0` at k = 0.
    Published,
    /// The clean variant: the post-message heading estimate `φ̂^j`.
    #[default]
    Estimate,
}
