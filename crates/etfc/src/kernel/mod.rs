//! The per-agent arithmetic shared by the network simulator
//! ([`crate::simulation::simulate`]) and the agent runtime ([`crate::agent`]):
//!
//! - [`laplacian`]: the Laplacian rows `Σ_j L_ij v_j` of eq. (4);
//! - [`eval`]: the model and controller evaluated per agent (step 1, the
//!   estimators' predictions, the plant update) for any dimensions;
//! - [`fixed`]: the same kernels compiled for the unicycle's dimensions,
//!   operation for operation, dispatched to by [`Eval`];
//! - [`lanes`]: the number type those kernels are generic over, one agent
//!   (`f64`) or four side by side (`F4`), bit for bit the same per agent;
//! - here: the small helpers (rotations, squared norms) all of them use.
//!
//! Both callers run exactly these functions in the same order, which is why an
//! agent-by-agent run reproduces the vectorized simulator bit for bit.

pub(crate) mod eval;
pub(crate) mod fixed;
pub(crate) mod lanes;
pub(crate) mod laplacian;

pub(crate) use eval::{Eval, PlantInput, PlantState, PredictInput, PredictOutput, Scratch};
pub(crate) use lanes::Lane;
pub(crate) use laplacian::Laplacian;

pub(crate) use crate::prefetch::{prefetch, PREFETCH_AHEAD};

#[inline]
pub(crate) fn sq(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

/// `v ← R(φ)·v` on pairs with precomputed `(cos φ, sin φ)`.
#[inline]
pub(crate) fn rot_into<V: Lane>(cs: (V, V), v: &mut [V]) {
    let (c, s) = cs;
    for pair in v.chunks_exact_mut(2) {
        let (a, b) = (pair[0], pair[1]);
        pair[0] = c * a + s * b;
        pair[1] = -s * a + c * b;
    }
}

/// `v ← R(φ)ᵀ·v` on pairs with precomputed `(cos φ, sin φ)`.
#[inline]
pub(crate) fn rot_world<V: Lane>(cs: (V, V), v: &mut [V]) {
    rot_into((cs.0, -cs.1), v);
}

/// `(cos φ, sin φ)`, the trigonometric pair every rotation uses.
#[inline]
pub(crate) fn trig_of(phi: f64) -> (f64, f64) {
    let (s, c) = phi.sin_cos();
    (c, s)
}

/// A heading `φ` (of one agent, or `V`: of a group of lanes) and, when known,
/// an angle with its pair `(φ', (cos φ', sin φ'))` that [`trig_known`] reuses
/// if `φ'` is `φ` to the bit.
pub(crate) type Heading<V = f64> = (V, Option<(V, (V, V))>);

/// `(cos φ, sin φ)`, copied from `known = (φ', (cos φ', sin φ'))` when `φ'`
/// has the bits of `φ` (the same angle, so the same pair: no `sin_cos` call),
/// else computed.
#[inline(always)]
pub(crate) fn trig_known(phi: f64, known: Option<(f64, (f64, f64))>) -> (f64, f64) {
    match known {
        Some((a, t)) if a.to_bits() == phi.to_bits() => t,
        _ => trig_of(phi),
    }
}

/// `Σ_q (a_q − b_q)²`, the trigger's `e'e` for `e = a − b`.
#[inline]
pub(crate) fn err2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}
