//! The synthesis certificate `(S, G1, G2, K1, t)`: the decision variables of the
//! LMI (M4i1) that [`crate::synthesis`] solves for and [`crate::gains`] stores in
//! the gains file so that anyone can re-check the gains.
//!
//! It lives here, below both, so that `gains` does not depend on `synthesis`.
//! What the matrices must satisfy, and [`Certificate::fits`] (their sizes for one
//! problem), belong to the synthesis: [`crate::synthesis::solver::lmi`].

use nalgebra::DMatrix;

/// The decision variables of the LMI: the synthesis certificate `(S, G, K, t)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    /// `S = Sᵀ ≻ 0` (nψ × nψ), the inverse Lyapunov matrix.
    pub s: DMatrix<f64>,
    /// `G1^l` ((nx+ny) × (nx+ny)) per vertex.
    pub g1: Vec<DMatrix<f64>>,
    /// `G2^l` (ny × ny) per vertex.
    pub g2: Vec<DMatrix<f64>>,
    /// `K1^l` (nu × (nx+ny)) per vertex.
    pub k1: Vec<DMatrix<f64>>,
    /// `t = γ²`.
    pub t: f64,
}
