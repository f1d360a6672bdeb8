//! Why a synthesis produced no certified controller, as a type.
//!
//! The types are defined in a module below both `error` and `synthesis` (so that
//! [`crate::Error::Synthesis`] can carry one without a module cycle); this is
//! their public home.

pub use crate::failure::{
    InfeasibilityProof, Limit, SolverCause, SolverStatus, Stage, SynthesisFailure,
};
