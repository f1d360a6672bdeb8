//! # etfc — event-triggered formation control of polytopic LPV agents
//!
//! An implementation of Gebhardt, Saadabadi & Werner, *Event-Triggered ℓ2-Optimal
//! Formation Control with State-Estimation for Agents Modeled as LPV Systems*
//! (CDC 2022), with the gaps the paper leaves closed by `docs/method.md`.
//!
//! Data flows one way: [`model`] + [`graph`] → [`synthesis`] → [`gains`] (which
//! stores the synthesis [`certificate`]) → a run ([`config`]; the per-agent
//! kernels, used by both the [`agent`] state machine and the vectorized
//! [`simulation`]) → [`metrics`]; [`ops`] chains the steps, one call per job.
//! No module imports one that is downstream of it (docs/architecture.md).

#![warn(missing_docs)]
// `!(x > 0.0)` is how this crate rejects NaN together with non-positive values:
// the negated comparison is the point, not an accident.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Per-agent loops index several parallel arrays by the agent number.
#![allow(clippy::needless_range_loop)]

pub mod agent;
pub(crate) mod arrays;
pub mod blas;
pub mod certificate;
pub mod config;
pub mod error;
pub mod estimator;
pub(crate) mod failure;
pub mod faults;
pub mod gains;
pub mod graph;
pub mod hinf;
pub(crate) mod hugepage;
pub(crate) mod kernel;
pub mod limits;
pub mod metrics;
pub mod model;
pub mod ops;
pub(crate) mod prefetch;
pub(crate) mod prescan;
pub(crate) mod rng;
pub mod scenario;
pub mod simulation;
pub mod sweep;
pub mod synthesis;
pub mod text;
pub mod trigger;
pub mod verify;

pub use error::{Error, Result};
