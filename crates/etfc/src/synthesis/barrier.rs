//! A primal barrier (path-following) method for small dense LMI problems,
//!
//! ```text
//! minimize  v_obj   subject to   F_i(v) = C_i + Σ_k v_k B_ik ≻ 0,   i = 1 … p,
//! ```
//!
//! the fast path for `γ_min(r)` of the synthesis (docs/method.md §4, step 2). The Newton
//! matrix `H_kl = Σ_i tr(W_i B_ik W_i B_il)` is the "Schur complement" matrix of
//! SDPA/SDPT3 for this primal form; it is assembled and factored by the same code
//! as the analytic center ([`super::center`]). Clarabel ([`super::conic`]) stays
//! the reference and the fallback.
//!
//! Size: over 800 lines (about 950 without the unit tests, a tenth of it this
//! documentation): phase I, the path, its predictor and corrector, its end from
//! another method's point (`finish`) and the two certificates (the duality gap,
//! phase I's infeasibility) read each other's state; the Newton machinery itself
//! is in [`super::center`].
//!
//! # Central path
//!
//! With the self-concordant barrier `φ(v) = −Σ_i log det F_i(v)` (parameter
//! `m = Σ_i dim F_i`) and `W_i = F_i⁻¹`,
//!
//! ```text
//! ∂φ/∂v_k = −Σ_i tr(W_i B_ik),     ∂²φ/∂v_k∂v_l = Σ_i tr(W_i B_ik W_i B_il),
//! ```
//!
//! the minimizer `v*(τ)` of `f_τ(v) = τ·v_obj + φ(v)` tends to the optimum as
//! `τ → ∞`, with `v*_obj(τ) − p* ≤ m/τ`. For each `τ`, Newton steps on `f_τ`
//! (`H Δv = −(τ e_obj + ∇φ)`, decrement `λ = √(Δvᵀ H Δv)`) until `λ ≤`
//! [`CENTERED`]; then `τ` grows. The first `τ` is the one for which the start is
//! most central, `τ₀ = argmin_τ ‖τ e_obj + ∇φ‖_{H⁻¹} = −(e_objᵀ H⁻¹ ∇φ)/(e_objᵀ H⁻¹ e_obj)`.
//!
//! **Step length.** For `λ > 1/4` the exact minimizer of `f_τ` along `Δv`, from
//! the eigenvalues `μ_ij` of `L_i⁻¹ ΔF_i L_i⁻ᵀ` (`F_i = L_i L_iᵀ`,
//! `ΔF_i = Σ_k Δv_k B_ik`): `f_τ(v + αΔv) = f_τ(v) + α τ Δv_obj − Σ log(1 + α μ_ij)`
//! is convex on `1 + α μ_ij > 0`, so the step stays strictly feasible; for
//! `λ ≤ 1/4`, full steps (quadratic convergence).
//!
//! **τ schedule: long steps along the tangent.** At a centered point the central
//! path's tangent is known from the same factorization: with `σ = 1/τ`,
//! `dv/dσ = τ² H⁻¹ e_obj`, so lowering `σ` by the fraction `θ` moves `v` by `θ·d`,
//! `d = −τ H⁻¹ e_obj`, and sets `τ ← τ/(1 − θ)`. `θ` is [`PREDICTOR_FRACTION`] of
//! the largest feasible step along `d` (again from the `μ` of `d`), at most
//! `1 − 1/`[`MAX_TAU_FACTOR`] (so `τ` grows by at most that factor per step); the
//! predictor starts from the Newton-corrected point when `λ < 0.9`. If no
//! feasible predictor step is found, `τ ← `[`TAU_FACTOR`]`·τ` (the plain long-step
//! rule). `τ` is capped at `τ_stop = 1.1·(m + √m)/(tol·max(1, |v_obj|))`, enough
//! for the certified gap below at a centered point.
//!
//! # Stopping rule: a certified duality gap
//!
//! At any `v` with Newton step `Δv`, `Z_i = (W_i − W_i ΔF_i W_i)/τ` satisfies the
//! dual equalities `Σ_i tr(B_ik Z_i) = [k = obj]` (that is the Newton equation,
//! up to the residual of the linear solve), and
//! `Z_i = L_i⁻ᵀ (I − L_i⁻¹ ΔF_i L_i⁻ᵀ) L_i⁻¹ / τ ⪰ 0` whenever every `μ_ij ≤ 1`
//! (in particular when `λ < 1`, since `λ² = Σ μ_ij²`). Then by weak duality
//!
//! ```text
//! gap = Σ_i tr(F_i(v) Z_i) = (m + ∇φᵀ Δv)/τ   ≥   v_obj − p*,
//! ```
//!
//! and the method returns the first such `v` with `gap ≤ tol·max(1, |v_obj|)`,
//! together with the `Z_i` ([`BarrierOutcome::dual`]) so that the bound can be
//! checked independently.
//!
//! # Phase I
//!
//! Without a strictly feasible start, from `v₀` (the given start, or 0):
//!
//! ```text
//! minimize s   subject to   F_i(v) + s·I ≻ 0,    U − v_obj + s > 0,
//! ```
//!
//! started at `s₀ = 1 − λ_min(F(v₀))` by the same method, stopped at the first
//! iterate with `s < 0` whose original blocks are strictly positive definite
//! (then `s` is dropped). The bound block (`U = v₀_obj + R`,
//! `R = 10·max(1, |v₀_obj|)` at first) keeps the phase-I barrier bounded below
//! when the feasible set is unbounded along a direction that does not decrease
//! `v_obj` (`t → ∞` in the synthesis LMI). If a certified lower bound
//! `D = s − gap > 0` is reached, the dual point `(Z_i, z_U)` proves
//! `v_obj ≥ U + D/z_U` for every `v` with all `F_i(v) ⪰ 0`: if that bound exceeds
//! `10¹²·max(1, |v₀_obj|)` (or `z_U = 0`), [`BarrierError::Infeasible`];
//! otherwise `R` grows (×10³) and phase I goes on from the current point.
//!
//! # Limits
//!
//! The central path exists only if the sublevel sets `{F ≻ 0, v_obj ≤ α}` are
//! bounded (true for the synthesis LMI *with* a decay rate, docs/method.md §4). Along an
//! unbounded direction the barrier decreases without bound: the method stops with
//! [`BarrierError::Stalled`] (an unbounded line search, a diverging iterate, or
//! the iteration limits) instead of looping. Deterministic (no threads, no
//! randomness); non-finite data or iterates end in an error, never a panic.

use super::center::{self, Evaluation, LineMin, Prepared};
use super::lmi::AffineLmi;
use nalgebra::DMatrix;
use std::time::Instant;

/// A point counts as centered (the predictor may follow) when its Newton
/// decrement is at most this.
pub const CENTERED: f64 = 1.0;
/// The predictor goes this fraction of the way to the boundary along the tangent.
pub const PREDICTOR_FRACTION: f64 = 0.9;
/// `τ` grows by at most this factor per predictor step.
pub const MAX_TAU_FACTOR: f64 = 10.0;
/// `τ ← TAU_FACTOR·τ` when the predictor finds no feasible step.
pub const TAU_FACTOR: f64 = 10.0;
/// Hessian factorizations (Newton iterations) allowed in total, phase I included.
pub const MAX_NEWTON: usize = 300;
/// Newton iterations allowed for one value of `τ`.
pub const MAX_CENTERING: usize = 60;
/// A path end's gap is the formula's alone while the dual residual term
/// `|Σ_k v_k r_k|` is at most this fraction of it ([`BarrierOutcome::gap`]).
pub const DUAL_SHARE: f64 = 0.1;

/// Outcome of the fast path.
#[derive(Debug, Clone)]
pub struct BarrierOutcome {
    /// The final iterate (strictly feasible).
    pub x: Vec<f64>,
    /// `x[obj]`.
    pub objective: f64,
    /// Newton iterations (Hessian assemblies and factorizations), phase I included.
    pub iterations: usize,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Certified duality gap at `x`: `objective − gap ≤ optimum ≤ objective`.
    /// The path's gap formula `(m + ∇φᵀΔv)/τ`, plus the dual residual term
    /// `|Σ_k v_k r_k|` of the returned [`dual`](Self::dual) when that exceeds
    /// [`DUAL_SHARE`] of the formula's gap (an ill-conditioned Newton system).
    pub gap: f64,
    /// Newton iterations of phase I (0 when the start was strictly feasible).
    pub phase1_iterations: usize,
    /// The dual certificate `Z_i ⪰ 0`, one per block: `Σ_i tr(B_ik Z_i) = [k = obj]`
    /// (up to rounding) and `objective − Σ_i tr(F_i(x) Z_i) = −Σ_i tr(C_i Z_i)`
    /// is a lower bound on the optimum.
    pub dual: Vec<DMatrix<f64>>,
    /// The centered iterates of phase II (the points the predictor started
    /// from, within a Newton decrement of 0.9 of the central path), in path
    /// order (`x[obj]` decreasing): the analytic centers of the slices
    /// `{x_obj = const}` to that accuracy (on the central path `∇φ` is
    /// `−τ e_obj`), hence warm starts of a later centering at a fixed objective.
    pub path: Vec<Vec<f64>>,
}

pub use crate::failure::BarrierError;

/// The iteration and time limits of one call; [`Limits::default`] is
/// [`MAX_NEWTON`] Newton iterations and no deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Newton iterations allowed (phase I included); reaching it is
    /// [`BarrierError::IterationLimit`].
    pub max_newton: usize,
    /// Stop when this has passed ([`BarrierError::TimeLimit`]), checked before
    /// every Newton iteration, so a run that finishes in time is the same to the
    /// bit as without it.
    pub deadline: Option<Instant>,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_newton: MAX_NEWTON,
            deadline: None,
        }
    }
}

/// Minimize `v[obj]` subject to every block `F_i(v) ≻ 0` (blocks as `AffineLmi`,
/// `n_vars` variables), to relative accuracy `tol` on the certified duality gap
/// (`gap ≤ tol·max(1, |v_obj|)`, e.g. `tol = 1e-9`), with phase I from `v = 0`
/// (or from `start` if it is not strictly feasible), within the default
/// [`Limits`]. See the module documentation for the method.
pub fn minimize(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    start: Option<&[f64]>,
    tol: f64,
) -> Result<BarrierOutcome, BarrierError> {
    minimize_limited(blocks, n_vars, obj, start, tol, Limits::default())
}

/// [`minimize`] within `limits`.
pub fn minimize_limited(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    start: Option<&[f64]>,
    tol: f64,
    limits: Limits,
) -> Result<BarrierOutcome, BarrierError> {
    let started = Instant::now();
    let limits = Budget { limits, started };
    if obj >= n_vars {
        return Err(invalid(format!(
            "objective index {obj} ≥ n_vars = {n_vars}"
        )));
    }
    if blocks.is_empty() {
        return Err(invalid("no blocks".into()));
    }
    if !(tol.is_finite() && tol > 0.0) {
        return Err(invalid(format!("tolerance must be > 0 (got {tol})")));
    }
    let prep =
        Prepared::new(blocks, n_vars).map_err(|(b, m)| invalid(format!("block {b}: {m}")))?;
    let v0: Vec<f64> = match start {
        Some(s) if s.len() != n_vars => {
            return Err(invalid(format!(
                "start has {} entries, n_vars = {n_vars}",
                s.len()
            )))
        }
        Some(s) if s.iter().any(|x| !x.is_finite()) => {
            return Err(invalid("non-finite start".into()))
        }
        Some(s) => s.to_vec(),
        None => vec![0.0; n_vars],
    };
    let mut iterations = 0;
    let (v1, phase1) = if center::strictly_feasible(blocks, &v0).is_ok() {
        (v0, 0)
    } else {
        let v = phase_one(blocks, n_vars, obj, &v0, tol, &limits, &mut iterations)?;
        (v, iterations)
    };
    let mut path = Vec::new();
    let end = follow(
        &prep,
        obj,
        v1,
        tol,
        None,
        &limits,
        &mut iterations,
        &mut path,
        None,
    )?;
    outcome(end, obj, path, iterations, phase1, started)
}

/// The outcome of a path that ended with a certified gap.
fn outcome(
    end: PathEnd,
    obj: usize,
    path: Vec<Vec<f64>>,
    iterations: usize,
    phase1_iterations: usize,
    started: Instant,
) -> Result<BarrierOutcome, BarrierError> {
    match end {
        PathEnd::Converged { v, gap, dual } => Ok(BarrierOutcome {
            path,
            objective: v[obj],
            x: v,
            iterations,
            seconds: started.elapsed().as_secs_f64(),
            gap,
            phase1_iterations,
            dual,
        }),
        _ => Err(BarrierError::Stalled("unexpected end of the path".into())),
    }
}

/// The end of the central path from a strictly feasible point `v` close to it
/// near its end (the primal–dual method's, [`crate::synthesis::solver::pd`]): Newton centering at
/// `τ = τ_stop` until the certified duality gap of the module documentation is
/// at most `tol·max(1, |v_obj|)`, the same stopping rule and certificate as
/// [`minimize`]. `path` is empty unless a predictor step was taken.
pub fn finish(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    v: Vec<f64>,
    tol: f64,
    limits: Limits,
) -> Result<BarrierOutcome, BarrierError> {
    let started = Instant::now();
    let budget = Budget { limits, started };
    let prep =
        Prepared::new(blocks, n_vars).map_err(|(b, m)| invalid(format!("block {b}: {m}")))?;
    if obj >= n_vars || v.len() != n_vars || center::strictly_feasible(blocks, &v).is_err() {
        return Err(invalid(
            "the end of the path from an infeasible point".into(),
        ));
    }
    let mut iterations = 0;
    let mut path = Vec::new();
    let end = follow(
        &prep,
        obj,
        v,
        tol,
        None,
        &budget,
        &mut iterations,
        &mut path,
        Some(f64::INFINITY),
    )?;
    outcome(end, obj, path, iterations, 0, started)
}

/// Phase I only (module documentation): a strictly feasible point of every
/// block, from `v = 0`, or why there is none ([`BarrierError::Infeasible`] is a
/// proof). `obj` is the variable of the bound block (the objective of a later
/// [`minimize`]); returns the point and the Newton iterations used.
pub fn feasible_point(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    tol: f64,
) -> Result<(Vec<f64>, usize), BarrierError> {
    feasible_point_limited(blocks, n_vars, obj, tol, Limits::default())
}

/// [`feasible_point`] within `limits`.
pub fn feasible_point_limited(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    tol: f64,
    limits: Limits,
) -> Result<(Vec<f64>, usize), BarrierError> {
    let limits = Budget {
        limits,
        started: Instant::now(),
    };
    if obj >= n_vars || blocks.is_empty() || !(tol.is_finite() && tol > 0.0) {
        return Err(invalid(format!(
            "phase I with obj = {obj}, n_vars = {n_vars}, {} blocks, tol = {tol}",
            blocks.len()
        )));
    }
    Prepared::new(blocks, n_vars).map_err(|(b, m)| invalid(format!("block {b}: {m}")))?;
    let v0 = vec![0.0; n_vars];
    if center::strictly_feasible(blocks, &v0).is_ok() {
        return Ok((v0, 0));
    }
    let mut iterations = 0;
    let v = phase_one(blocks, n_vars, obj, &v0, tol, &limits, &mut iterations)?;
    Ok((v, iterations))
}

/// The box of [`feasible_point_in_box`]: `|v_k| < BOX_BOUND` for every variable.
pub const BOX_BOUND: f64 = 1e4;

/// Phase I again with every variable boxed, `|v_k| < bound` (two 1×1 blocks
/// each): the retry when [`feasible_point`] stalls or meets a singular
/// Newton system because the feasible set is unbounded in some direction
/// (`t → ∞`, the integrator directions of `S` and `G1` at `r = 1`). In the box
/// the barrier is bounded and its Hessian positive definite. A point it
/// returns is strictly feasible for the original blocks (checked); an
/// infeasibility in the box proves nothing outside it, so it is reported as
/// [`BarrierError::NoStrictlyFeasiblePoint`], never as
/// [`BarrierError::Infeasible`].
pub fn feasible_point_in_box(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    tol: f64,
    max_newton: usize,
    bound: f64,
) -> Result<(Vec<f64>, usize), BarrierError> {
    let limits = Limits {
        max_newton,
        deadline: None,
    };
    feasible_point_in_box_limited(blocks, n_vars, obj, tol, bound, limits)
}

/// [`feasible_point_in_box`] within `limits`.
pub fn feasible_point_in_box_limited(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    tol: f64,
    bound: f64,
    limits: Limits,
) -> Result<(Vec<f64>, usize), BarrierError> {
    if !(bound.is_finite() && bound > 0.0) {
        return Err(invalid(format!("box bound {bound}")));
    }
    let mut boxed = blocks.to_vec();
    for k in 0..n_vars {
        for sign in [1.0, -1.0] {
            boxed.push(AffineLmi {
                constant: DMatrix::from_element(1, 1, bound),
                terms: vec![(k, vec![(0, 0, -sign)])],
            });
        }
    }
    match feasible_point_limited(&boxed, n_vars, obj, tol, limits) {
        Ok((v, it)) if center::strictly_feasible(blocks, &v).is_ok() => Ok((v, it)),
        Ok(_) | Err(BarrierError::Infeasible) => Err(BarrierError::NoStrictlyFeasiblePoint),
        Err(e) => Err(e),
    }
}

/// The limits of one call and when it started.
struct Budget {
    limits: Limits,
    started: Instant,
}

fn invalid(m: String) -> BarrierError {
    BarrierError::Stalled(format!("invalid input: {m}"))
}

/// How one path-following run ended.
enum PathEnd {
    /// Certified gap below the tolerance.
    Converged {
        v: Vec<f64>,
        gap: f64,
        dual: Vec<DMatrix<f64>>,
    },
    /// Phase I: an iterate with `s < 0` whose original blocks are strictly feasible.
    Reached { v: Vec<f64> },
    /// Phase I: a certified lower bound `lower > 0` on `s`, with the bound
    /// block's dual multiplier `z_bound`.
    ProvedPositive {
        v: Vec<f64>,
        lower: f64,
        z_bound: f64,
        dual: Vec<DMatrix<f64>>,
    },
}

/// Phase-I bookkeeping for [`follow`] (the margin variable `s` is index `n`).
struct PhaseOne<'a> {
    /// The original blocks (strict feasibility of the result).
    original: &'a [AffineLmi],
    /// Number of original variables.
    n: usize,
    /// Index of the original objective.
    obj: usize,
    /// The bound `U` of the bound block `U − v_obj + s > 0`.
    u: f64,
}

impl PhaseOne<'_> {
    /// Value `U − v_obj + s` of the bound block at the phase-I point `w`.
    fn bound_value(&self, w: &[f64]) -> f64 {
        self.u - w[self.obj] + w[self.n]
    }

    /// `Some(v)` if the phase-I point `w` has `s < 0` and strictly feasible blocks.
    fn reached(&self, w: &[f64]) -> Option<Vec<f64>> {
        (w[self.n] < 0.0 && center::strictly_feasible(self.original, &w[..self.n]).is_ok())
            .then(|| w[..self.n].to_vec())
    }
}

/// Smallest eigenvalue over all blocks at `v` (`None` on non-finite data).
fn min_eigenvalue(blocks: &[AffineLmi], v: &[f64]) -> Option<f64> {
    let mut lo = f64::INFINITY;
    for b in blocks {
        let f = b.eval(v);
        if f.iter().any(|x| !x.is_finite()) {
            return None;
        }
        if f.nrows() > 0 {
            lo = lo.min(f.symmetric_eigenvalues().min());
        }
    }
    Some(lo)
}

/// The blocks of phase I over `n + 1` variables (the margin `s` is variable
/// `n`): `F_i(v) + s·I` for every block, then the 1×1 bound block
/// `U − v_obj + s` with `U = 0` (the caller sets the constant).
fn phase_one_blocks(blocks: &[AffineLmi], n: usize, obj: usize) -> Vec<AffineLmi> {
    let mut ext: Vec<AffineLmi> = blocks
        .iter()
        .map(|b| {
            let mut e = b.clone();
            e.terms
                .push((n, (0..b.dim()).map(|j| (j, j, 1.0)).collect()));
            e
        })
        .collect();
    ext.push(AffineLmi {
        constant: DMatrix::from_element(1, 1, 0.0),
        terms: vec![(obj, vec![(0, 0, -1.0)]), (n, vec![(0, 0, 1.0)])],
    });
    ext
}

/// Phase I (module documentation): a strictly feasible point, or why there is none.
fn phase_one(
    blocks: &[AffineLmi],
    n: usize,
    obj: usize,
    v0: &[f64],
    tol: f64,
    limits: &Budget,
    iterations: &mut usize,
) -> Result<Vec<f64>, BarrierError> {
    let lmin = min_eigenvalue(blocks, v0)
        .ok_or_else(|| BarrierError::Stalled("non-finite block values at the start".into()))?;
    let scale = v0[obj].abs().max(1.0);
    let u_max = 1e12 * scale;
    let mut radius = 10.0 * scale;
    let mut w: Vec<f64> = v0.to_vec();
    w.push(1.0 - lmin);
    let mut ext = phase_one_blocks(blocks, n, obj);
    let bound_block = blocks.len();
    loop {
        let u = v0[obj] + radius;
        ext[bound_block].constant[(0, 0)] = u;
        let prep = Prepared::new(&ext, n + 1)
            .map_err(|(b, m)| invalid(format!("phase-I block {b}: {m}")))?;
        let ph = PhaseOne {
            original: blocks,
            n,
            obj,
            u,
        };
        match follow(
            &prep,
            n,
            w,
            tol,
            Some(&ph),
            limits,
            iterations,
            &mut Vec::new(),
            None,
        )? {
            PathEnd::Reached { v } => return Ok(v),
            PathEnd::Converged { .. } => return Err(BarrierError::NoStrictlyFeasiblePoint),
            PathEnd::ProvedPositive {
                v,
                lower,
                z_bound,
                dual,
            } => {
                // Every v with F(v) ⪰ 0 has v_obj ≥ U + lower / z_bound.
                let implied = if z_bound > 0.0 {
                    u + lower / z_bound
                } else {
                    f64::INFINITY
                };
                if !(implied < u_max) {
                    // Claimed; proven only if the dual point passes its own check.
                    let radius = farkas_radius(blocks, n, obj, &dual);
                    if radius >= u_max {
                        return Err(BarrierError::Infeasible);
                    }
                    return Err(BarrierError::Excluded {
                        radius,
                        required: u_max,
                    });
                }
                radius = (radius * 1e3).max(10.0 * (implied - v0[obj]));
                w = v;
            }
        }
    }
}

/// The independent check of phase I's certificate of infeasibility: from the
/// dual matrices of the phase-I blocks (`F_i + s·I`, then the 1×1 bound block
/// last), the radius `R` such that no `v` with `‖v‖₂ < R` has every `F_i(v) ⪰ 0`.
///
/// Each `Z_i` is replaced by `Σ_j max(μ_j, 0)·u_j u_jᵀ` from its eigen-
/// decomposition, PSD by construction. For every `v` with all `F_i(v) ⪰ 0`,
/// `0 ≤ Σ_i ⟨F_i(v), Z_i⟩ = c + Σ_k v_k r_k` with `c = Σ_i ⟨C_i, Z_i⟩` and
/// `r_k = Σ_i ⟨B_ik, Z_i⟩`, all recomputed here from the block data. Phase I's
/// dual equalities say `r ≈ z_U·e_obj` (`z_U ≥ 0` the bound block's multiplier);
/// with `ρ = r − z_U·e_obj` the residual, `−c ≤ v_obj·z_U + vᵀρ ≤ ‖v‖₂(z_U + ‖ρ‖₂)`,
/// so `R = −c/(z_U + ‖ρ‖₂)` (0 if `c ≥ 0`: nothing is proven).
pub(crate) fn farkas_radius(
    blocks: &[AffineLmi],
    n: usize,
    obj: usize,
    dual: &[DMatrix<f64>],
) -> f64 {
    if dual.len() != blocks.len() + 1 {
        return 0.0;
    }
    let mut c = 0.0;
    let mut r = vec![0.0; n];
    for (b, z) in blocks.iter().zip(dual) {
        if z.nrows() != b.dim() || z.iter().any(|x| !x.is_finite()) {
            return 0.0;
        }
        let eig = nalgebra::SymmetricEigen::new(z.clone());
        for (j, &mu) in eig.eigenvalues.iter().enumerate() {
            if !(mu > 0.0) {
                continue;
            }
            let u = eig.eigenvectors.column(j);
            // uᵀ M u from the lower-triangle entries (off-diagonal ones twice).
            let quad = |entries: &[(usize, usize, f64)]| -> f64 {
                entries
                    .iter()
                    .map(|&(i, k, x)| {
                        let w = if i == k { 1.0 } else { 2.0 };
                        w * x * u[i] * u[k]
                    })
                    .sum()
            };
            c += mu * (u.transpose() * &b.constant * u)[(0, 0)];
            for (k, entries) in &b.terms {
                if *k < n {
                    r[*k] += mu * quad(entries);
                }
            }
        }
    }
    let z_u = dual[blocks.len()][(0, 0)].max(0.0);
    r[obj] -= z_u;
    let rho = r.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(c < 0.0) || !rho.is_finite() {
        return 0.0;
    }
    -c / (z_u + rho)
}

/// The first `τ`: the one for which `v` is most central,
/// `−(e_objᵀ H⁻¹ ∇φ)/(e_objᵀ H⁻¹ e_obj)` (or `m/max(1, |v_obj|)` if that is not
/// a sensible positive number), at most `tau_stop`.
fn initial_tau(
    fac: &center::Factor,
    ev: &Evaluation,
    obj: usize,
    v_obj: f64,
    m: f64,
    tau_stop: f64,
) -> f64 {
    let mut e = vec![0.0; ev.grad.len()];
    e[obj] = 1.0;
    let hc = fac.solve(&e);
    let hg = fac.solve(&ev.grad);
    let t0 = -hg[obj] / hc[obj];
    let fallback = m / v_obj.abs().max(1.0);
    let tau = if t0.is_finite() && t0 > 1e-3 * fallback {
        t0
    } else {
        fallback
    };
    tau.min(tau_stop)
}

/// Follows the central path of `min v_obj` over `prep`'s blocks from the strictly
/// feasible `v`. With `phase1`, `obj` is the margin variable `s`: stops as soon
/// as `s < 0` (and the original blocks are strictly feasible) or `s > 0` is proved.
/// The first `τ` is `tau0` (at most `τ_stop`) when given, else [`initial_tau`].
///
/// Size: about 90 lines: one Newton iteration of the path (evaluation,
/// factorization, step, certification), then the certified end, the limits, the
/// predictor or the corrector, each its own function. Every centered point a
/// predictor starts from is appended to `path`.
#[allow(clippy::too_many_arguments)]
fn follow(
    prep: &Prepared<'_>,
    obj: usize,
    mut v: Vec<f64>,
    tol: f64,
    phase1: Option<&PhaseOne<'_>>,
    limits: &Budget,
    iterations: &mut usize,
    path: &mut Vec<Vec<f64>>,
    mut tau0: Option<f64>,
) -> Result<PathEnd, BarrierError> {
    let n = prep.n;
    let m = prep.total_dim as f64;
    let mut tau = f64::NAN;
    let mut in_centering = 0;
    let vmax = v.iter().fold(1.0f64, |a, x| a.max(x.abs())) * 1e15;
    let mut e_obj = vec![0.0; n];
    e_obj[obj] = 1.0;
    loop {
        let ev = prep.evaluate(&v).map_err(|b| {
            BarrierError::Stalled(format!("iterate not strictly feasible (block {b})"))
        })?;
        let fac = prep
            .factor_regularized(&ev.hess, 1e-8)
            .ok_or(BarrierError::Singular)?;
        *iterations += 1;
        let target = tol * v[obj].abs().max(1.0);
        let tau_stop = 1.1 * (m + m.sqrt()) / target;
        if tau.is_nan() {
            tau = match tau0.take() {
                Some(t) => t.min(tau_stop),
                None => initial_tau(&fac, &ev, obj, v[obj], m, tau_stop),
            };
        }
        // Newton step for f_τ.
        let rhs: Vec<f64> = ev
            .grad
            .iter()
            .zip(&e_obj)
            .map(|(g, c)| -(g + tau * c))
            .collect();
        let dx = fac.solve_refined(&ev.hess, &rhs);
        let lam2: f64 = rhs.iter().zip(&dx).map(|(a, b)| a * b).sum();
        if !(lam2.is_finite() && dx.iter().all(|x| x.is_finite())) {
            return Err(BarrierError::Stalled("non-finite Newton step".into()));
        }
        let lam = lam2.max(0.0).sqrt();
        // Where the predictor follows (λ ≤ CENTERED, τ < τ_stop) the μ only decide
        // `certified`; a Cholesky test decides it without the eigenvalues
        // (falling back to them when it fails), with the same outcome.
        let predictor = lam <= CENTERED && tau < tau_stop;
        let mu = if lam > 0.25 && !(predictor && prep.step_below_one(&ev, &dx) == Some(true)) {
            Some(
                prep.step_eigenvalues(&ev, &dx)
                    .ok_or_else(|| BarrierError::Stalled("eigenvalues of the step".into()))?,
            )
        } else {
            None
        };
        // The dual point Z = (W − W ΔF W)/τ is ⪰ 0 iff every μ ≤ 1 (λ ≤ 1/4 < 1
        // implies it).
        let certified = match &mu {
            Some(mu) => mu.iter().flatten().all(|&x| x <= 1.0),
            None => true,
        };
        if certified {
            if let Some(end) = certified_end(prep, &ev, &v, &dx, tau, target, obj, phase1) {
                return Ok(end);
            }
        }
        check_limits(
            limits,
            *iterations,
            in_centering,
            tau,
            lam,
            phase1.is_some(),
        )?;
        if predictor {
            (v, tau) = predict(prep, &fac, &ev, v, &dx, lam, tau, tau_stop, obj, path)?;
            in_centering = 0;
        } else {
            v = correct(prep, &v, &dx, mu.as_ref(), lam, tau, obj, phase1.is_some())?;
            in_centering += 1;
        }
        if v.iter().any(|x| !(x.abs() <= vmax)) {
            return Err(BarrierError::Stalled(format!(
                "the iterate diverges (|v| > {vmax:.1e}): the feasible set is unbounded"
            )));
        }
        if let Some(ph) = phase1 {
            if let Some(x) = ph.reached(&v) {
                return Ok(PathEnd::Reached { v: x });
            }
        }
    }
}

/// Where the path ends at a certified Newton step `dx` (its dual point
/// `Z = (W − W ΔF W)/τ` is ⪰ 0): in phase I, the proof that `s > 0`
/// ([`PathEnd::ProvedPositive`]); else the certified gap `≤ target`
/// ([`PathEnd::Converged`]) if the dual point's own bound agrees. `None`: the
/// path goes on.
#[allow(clippy::too_many_arguments)]
fn certified_end(
    prep: &Prepared<'_>,
    ev: &Evaluation,
    v: &[f64],
    dx: &[f64],
    tau: f64,
    target: f64,
    obj: usize,
    phase1: Option<&PhaseOne<'_>>,
) -> Option<PathEnd> {
    let m = prep.total_dim as f64;
    let gdx: f64 = ev.grad.iter().zip(dx).map(|(a, b)| a * b).sum();
    let gap = ((m + gdx) / tau).max(0.0);
    let lower = v[obj] - gap;
    if let Some(ph) = phase1 {
        if lower > 0.0 {
            // Dual multiplier of the 1×1 bound block: (1 − μ_U)/(τ f_U).
            let fu = ph.bound_value(v);
            let dfu = dx[obj] - dx[ph.obj];
            let z = (1.0 - dfu / fu) / (tau * fu);
            let dual = prep.dual_matrices(ev, dx, tau);
            return Some(PathEnd::ProvedPositive {
                v: v.to_vec(),
                lower,
                z_bound: z.max(0.0),
                dual,
            });
        }
    }
    if gap > target {
        return None;
    }
    // The gap formula assumes the Newton equation holds exactly; an
    // ill-conditioned Newton system can leave dual residuals
    // r_k = [k = obj] − Σ_i ⟨B_ik, Z_i⟩ that make it wrong by decades. With
    // D = −Σ_i ⟨C_i, Z_i⟩ the identity is
    // v_obj = D + Σ_k v_k r_k + Σ_i ⟨F_i(v), Z_i⟩, and the lower bound that Z
    // gives is D + Σ_k x_k r_k at the (unknown) optimum x, not at v: the
    // residual term Σ_k v_k r_k is the size of what the formula's gap leaves
    // out. Acceptance: Σ⟨F, Z⟩ + 2·Σ v_k r_k ≤ 10·gap (`v_obj − bound` below,
    // with `bound` = D − Σ v_k r_k), which rejects a large positive residual
    // term and lets the path go on; a large negative one (D above v_obj, so D
    // is no bound) is accepted, as every certified answer of the default rests
    // on this rule, but the gap reported is then the formula's plus
    // |Σ v_k r_k| (`honest_gap`), so the claim stays what Z supports.
    let dual = prep.dual_matrices(ev, dx, tau);
    let mut bound = 0.0;
    let mut r = vec![0.0; prep.n];
    r[obj] = 1.0;
    for (b, z) in prep.blocks.iter().zip(&dual) {
        bound -= b.constant.dot(z);
        for (k, entries) in &b.terms {
            r[*k] -= entries
                .iter()
                .map(|&(i, j, x)| {
                    if i == j {
                        x * z[(i, j)]
                    } else {
                        2.0 * x * z[(i, j)]
                    }
                })
                .sum::<f64>();
        }
    }
    let share = v.iter().zip(&r).map(|(a, b)| a * b).sum::<f64>();
    bound -= share;
    (v[obj] - bound <= (10.0 * gap).max(10.0 * target)).then(|| PathEnd::Converged {
        v: v.to_vec(),
        gap: honest_gap(gap, share),
        dual,
    })
}

/// The gap a path end reports: the formula's `(m + ∇φᵀΔv)/τ`, plus the dual
/// residual term `|Σ_k v_k r_k|` when that exceeds [`DUAL_SHARE`] of it (then
/// the formula's gap alone would claim more than the dual point supports).
fn honest_gap(gap: f64, share: f64) -> f64 {
    if share.abs() <= DUAL_SHARE * gap {
        gap
    } else {
        gap + share.abs()
    }
}

/// The iteration limit, the deadline and the centering limit of [`follow`].
fn check_limits(
    limits: &Budget,
    iterations: usize,
    in_centering: usize,
    tau: f64,
    lam: f64,
    phase1: bool,
) -> Result<(), BarrierError> {
    if iterations >= limits.limits.max_newton {
        return Err(BarrierError::IterationLimit(format!(
            "{} Newton iterations (τ = {tau:.3e}, λ = {lam:.3e})",
            limits.limits.max_newton
        )));
    }
    if limits.limits.deadline.is_some_and(|d| Instant::now() >= d) {
        return Err(BarrierError::TimeLimit(format!(
            "after {:.2} s and {} Newton iterations{} (τ = {tau:.3e}, λ = {lam:.3e})",
            limits.started.elapsed().as_secs_f64(),
            iterations,
            if phase1 { " in phase I" } else { "" }
        )));
    }
    if in_centering >= MAX_CENTERING {
        return Err(BarrierError::Stalled(format!(
            "{MAX_CENTERING} Newton iterations at τ = {tau:.3e} without centering (λ = {lam:.3e})"
        )));
    }
    Ok(())
}

/// The predictor from a centered point `v` (module documentation): along the
/// tangent `d = −τ H⁻¹ e_obj`, from the Newton-corrected point `v + dx` when
/// `λ < 0.9` (and it is strictly feasible), [`PREDICTOR_FRACTION`] of the way to
/// the boundary (shortened until strictly feasible), with `τ ← τ/(1 − θ)`;
/// without a feasible step, the base point and `τ ← TAU_FACTOR·τ`. Returns the
/// new point and `τ`; the base point joins `path` when `λ < 0.9`.
#[allow(clippy::too_many_arguments)]
fn predict(
    prep: &Prepared<'_>,
    fac: &center::Factor,
    ev: &Evaluation,
    v: Vec<f64>,
    dx: &[f64],
    lam: f64,
    tau: f64,
    tau_stop: f64,
    obj: usize,
    path: &mut Vec<Vec<f64>>,
) -> Result<(Vec<f64>, f64), BarrierError> {
    let mut e_obj = vec![0.0; prep.n];
    e_obj[obj] = 1.0;
    let d: Vec<f64> = fac.solve(&e_obj).iter().map(|x| -tau * x).collect();
    let mu_d = prep
        .step_eigenvalues(ev, &d)
        .ok_or_else(|| BarrierError::Stalled("eigenvalues of the predictor".into()))?;
    let theta_max = mu_d
        .iter()
        .flatten()
        .filter(|&&x| x < 0.0)
        .map(|&x| -1.0 / x)
        .fold(f64::INFINITY, f64::min);
    let mut theta = (PREDICTOR_FRACTION * theta_max)
        .min(1.0 - 1.0 / MAX_TAU_FACTOR)
        .min(1.0 - tau / tau_stop);
    let corrected: Vec<f64> = v.iter().zip(dx).map(|(a, b)| a + b).collect();
    let base = if lam < 0.9 && center::strictly_feasible(prep.blocks, &corrected).is_ok() {
        corrected
    } else {
        v
    };
    if lam < 0.9 {
        path.push(base.clone());
    }
    while theta > 1e-3 {
        let trial: Vec<f64> = base.iter().zip(&d).map(|(a, b)| a + theta * b).collect();
        if center::strictly_feasible(prep.blocks, &trial).is_ok() {
            return Ok((trial, tau / (1.0 - theta)));
        }
        theta *= 0.8;
    }
    Ok((base, (tau * TAU_FACTOR).min(tau_stop)))
}

/// The corrector: a damped Newton step along `dx` with the exact line search
/// of `f_τ` (from the step's `μ`; a full step without them, `λ ≤ 1/4`), halved
/// until strictly feasible.
#[allow(clippy::too_many_arguments)]
fn correct(
    prep: &Prepared<'_>,
    v: &[f64],
    dx: &[f64],
    mu: Option<&Vec<Vec<f64>>>,
    lam: f64,
    tau: f64,
    obj: usize,
    phase1: bool,
) -> Result<Vec<f64>, BarrierError> {
    let mut alpha = match mu {
        None => 1.0,
        Some(mu) => {
            let all: Vec<f64> = mu.iter().flatten().copied().collect();
            match center::line_minimize(tau * dx[obj], &all) {
                LineMin::Step(a) if a > 0.0 => a,
                LineMin::Step(_) => 1.0 / (1.0 + lam),
                // Phase I, a direction of unbounded margin: step past s = 0.
                LineMin::Unbounded if phase1 && dx[obj] < 0.0 => (2.0 * v[obj] / -dx[obj]).max(1.0),
                LineMin::Unbounded => {
                    return Err(BarrierError::Stalled(format!(
                        "the barrier is unbounded below along the Newton direction at τ = \
                         {tau:.3e}: the feasible set is unbounded (e.g. no decay rate)"
                    )))
                }
            }
        }
    };
    loop {
        let trial: Vec<f64> = v.iter().zip(dx).map(|(a, b)| a + alpha * b).collect();
        if center::strictly_feasible(prep.blocks, &trial).is_ok() {
            return Ok(trial);
        }
        alpha *= 0.5;
        if alpha < 1e-14 {
            return Err(BarrierError::Stalled(
                "no strictly feasible step along the Newton direction".into(),
            ));
        }
    }
}

/// `min v1` over `[[v0, v1], [v1, 1]] ≻ 0`, `1 − v0 > 0` (optimum `v1 = −1`,
/// at `v0 = 1`): the unit tests' small problem (here and in [`super::pd`]).
#[cfg(test)]
pub(crate) fn small_problem() -> Vec<AffineLmi> {
    vec![
        AffineLmi {
            constant: DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]),
            terms: vec![(0, vec![(0, 0, 1.0)]), (1, vec![(1, 0, 1.0)])],
        },
        AffineLmi {
            constant: DMatrix::from_element(1, 1, 1.0),
            terms: vec![(0, vec![(0, 0, -1.0)])],
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `min v1` over `[[v0, v1], [v1, 1]] ≻ 0`, `1 − v0 > 0` (optimum `v1 = −1`,
    /// at `v0 = 1`): a deadline that has passed stops the first Newton
    /// iteration with `TimeLimit`; without a deadline, and with one far away,
    /// the answer is the same to the bit.
    #[test]
    fn deadline_stops_the_path_and_changes_nothing_before_it() {
        let blocks = small_problem();
        let start = [0.5, 0.0];
        let plain = minimize(&blocks, 2, 1, Some(&start), 1e-9).unwrap();
        assert!((plain.objective + 1.0).abs() < 1e-6, "{}", plain.objective);
        let far = Instant::now() + std::time::Duration::from_secs(3600);
        let until = |deadline| Limits {
            max_newton: MAX_NEWTON,
            deadline: Some(deadline),
        };
        let late = minimize_limited(&blocks, 2, 1, Some(&start), 1e-9, until(far)).unwrap();
        assert_eq!(plain.x, late.x);
        assert_eq!(plain.iterations, late.iterations);
        let r = minimize_limited(&blocks, 2, 1, Some(&start), 1e-9, until(Instant::now()));
        assert!(matches!(r, Err(BarrierError::TimeLimit(_))), "{r:?}");
        let r = feasible_point_limited(&blocks, 2, 1, 1e-9, until(Instant::now()));
        // v = 0 is not strictly feasible (v0 > 0 needed): phase I runs and stops.
        assert!(matches!(r, Err(BarrierError::TimeLimit(_))), "{r:?}");
    }

    /// `v0 − 1 ≻ 0` with a second variable that appears in no block (a
    /// direction the blocks leave unbounded): the boxed phase I finds a point
    /// strictly feasible for the original block, and the box never proves
    /// infeasibility.
    #[test]
    fn box_phase_one_finds_points_and_never_proves_infeasibility() {
        let blocks = vec![AffineLmi {
            constant: DMatrix::from_element(1, 1, -1.0),
            terms: vec![(0, vec![(0, 0, 1.0)])],
        }];
        let (v, _) = feasible_point_in_box(&blocks, 2, 0, 1e-9, MAX_NEWTON, BOX_BOUND).unwrap();
        assert!(v[0] > 1.0 && v.iter().all(|x| x.abs() < BOX_BOUND), "{v:?}");
        // Infeasible in the box (v0 > 2·BOX_BOUND needed): no proof, no point.
        let far = vec![AffineLmi {
            constant: DMatrix::from_element(1, 1, -2.0 * BOX_BOUND),
            terms: vec![(0, vec![(0, 0, 1.0)])],
        }];
        let r = feasible_point_in_box(&far, 2, 0, 1e-9, MAX_NEWTON, BOX_BOUND);
        assert!(!matches!(r, Ok(_) | Err(BarrierError::Infeasible)), "{r:?}");
    }
}
