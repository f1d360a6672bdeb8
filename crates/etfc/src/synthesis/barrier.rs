//! A primal barrier (path-following) method for small dense LMI problems
//!
//! ```text
//! minimize  v_obj   subject to   F_i(v) = C_i + Σ_k v_k B_ik ≻ 0,   i = 1 … p,
//! ```
//!
//! the classical interior-point method for small dense LMIs (Nesterov–Nemirovskii;
//! the "Schur complement" matrix `H_kl = Σ_i tr(W_i B_ik W_i B_il)` is the Hessian
//! of the barrier, as in SDPT3/SDPA), used as the fast path for `γ_min(r)` of the
//! synthesis (SPEC §4, step 2); Clarabel ([`super::conic`]) stays the reference
//! and the fallback.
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
//! the point `v*(τ)` minimizing `f_τ(v) = τ·v_obj + φ(v)` tends to the optimum as
//! `τ → ∞`, with `v*_obj(τ) − p* ≤ m/τ`. Each `τ` is followed by damped Newton
//! steps on `f_τ` (gradient and Hessian assembled as in [`super::center`], from
//! the few non-zeros of each `B_ik`), then `τ ← μ·τ` (a long-step method, `μ =`
//! [`TAU_FACTOR`]) once the Newton decrement `λ = √(Δvᵀ H Δv)` is at most
//! [`CENTRED`]. The first `τ` is the one for which the start is most central,
//! `τ₀ = argmin_τ ‖τ e_obj + ∇φ‖_{H⁻¹} = −(e_objᵀ H⁻¹ ∇φ)/(e_objᵀ H⁻¹ e_obj)`.
//!
//! Step length: for `λ > 1/4` the exact minimizer of `f_τ` along the Newton
//! direction `Δv`, from the eigenvalues `μ_ij` of `L_i⁻¹ ΔF_i L_i⁻ᵀ`
//! (`F_i = L_i L_iᵀ`, `ΔF_i = Σ_k Δv_k B_ik`): `f_τ(v + αΔv) = f_τ(v) + α τ Δv_obj −
//! Σ log(1 + α μ_ij)`, convex on `1 + α μ_ij > 0`, so the step stays strictly
//! feasible; for `λ ≤ 1/4`, full steps (quadratic convergence).
//!
//! # Stopping rule: a certified duality gap
//!
//! At any `v` with Newton step `Δv` (`H Δv = −(τ e_obj + ∇φ)`),
//! `Z_i = (W_i − W_i ΔF_i W_i)/τ` satisfies the dual equalities
//! `Σ_i tr(B_ik Z_i) = [k = obj]` exactly (that is the Newton equation), and
//! `Z_i = L_i⁻ᵀ (I − L_i⁻¹ ΔF_i L_i⁻ᵀ) L_i⁻¹ / τ ⪰ 0` whenever every `μ_ij ≤ 1`
//! (in particular when `λ < 1`, since `λ² = Σ μ_ij²`). Then by weak duality
//!
//! ```text
//! gap = Σ_i tr(F_i(v) Z_i) = (m + ∇φᵀ Δv)/τ   ≥   v_obj − p*,
//! ```
//!
//! and the method stops at the first such `v` with `gap ≤ tol·max(1, |v_obj|)`
//! (the returned point is that `v`, certified). `τ` is capped at
//! `1.1·(m + √m)/(tol·max(1, |v_obj|))`, enough for the gap at a centred point.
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
//! iterate with `s < 0` whose blocks are strictly positive definite (then `s` is
//! dropped). The bound block `U = v₀_obj + R` (`R = 10³·max(1, |v₀_obj|)` at first)
//! keeps the phase-I barrier bounded below when the feasible set is unbounded
//! along a direction that does not decrease `v_obj` (e.g. `t → ∞` in the synthesis
//! LMI). If a certified lower bound `D = s − gap > 0` is reached, the dual point
//! `(Z_i, z_U)` proves `v_obj > U + D/z_U` for every `v` with all `F_i(v) ⪰ 0`:
//! if that bound exceeds `10¹²·max(1, |v₀_obj|)` (or `z_U = 0`) the problem is
//! reported [`BarrierError::Infeasible`], otherwise `R` grows by 10³ and phase I
//! continues from the current point.
//!
//! Deterministic (no threads, no randomness); non-finite data or iterates end in
//! an error, never a panic.

use super::center::{self, LineMin, Prepared};
use super::lmi::AffineLmi;
use std::time::Instant;

/// Long-step factor: `τ ← TAU_FACTOR·τ` after each centring.
pub const TAU_FACTOR: f64 = 20.0;
/// A point counts as centred when its Newton decrement is at most this.
pub const CENTRED: f64 = 0.5;
/// Newton steps allowed in total (phase I and II).
pub const MAX_NEWTON: usize = 400;
/// Newton steps allowed for one value of `τ`.
pub const MAX_CENTRING: usize = 60;

/// Outcome of the fast path.
#[derive(Debug, Clone)]
pub struct BarrierOutcome {
    /// The final iterate (strictly feasible).
    pub x: Vec<f64>,
    /// `x[obj]`.
    pub objective: f64,
    /// Newton steps, phase I included.
    pub iterations: usize,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Certified duality gap at `x`: `objective − gap ≤ optimum ≤ objective`.
    pub gap: f64,
    /// Newton steps of phase I (0 when the start was strictly feasible).
    pub phase1_iterations: usize,
}

/// Why it gave up (the caller then falls back to Clarabel).
#[derive(Debug, Clone, PartialEq)]
pub enum BarrierError {
    /// Phase I converged to a margin ≈ 0: no strictly feasible point found, and
    /// infeasibility not proved either.
    NoStrictlyFeasiblePoint,
    /// Phase I proved that the largest margin `max_v min_i λ_min(F_i(v))` is
    /// negative (for every `v` with `v_obj ≤ 10¹²·max(1, |v₀_obj|)`).
    Infeasible,
    /// The iteration stalled (iteration limits, an unbounded barrier, a
    /// diverging iterate, invalid input, non-finite values).
    Stalled(String),
    /// The Newton system (the Hessian) is numerically singular.
    Singular,
}

impl std::fmt::Display for BarrierError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BarrierError::NoStrictlyFeasiblePoint => {
                write!(f, "phase I found no strictly feasible point")
            }
            BarrierError::Infeasible => write!(f, "phase I proved the LMIs infeasible"),
            BarrierError::Stalled(m) => write!(f, "the barrier method stalled: {m}"),
            BarrierError::Singular => write!(f, "the Newton system is singular"),
        }
    }
}

impl std::error::Error for BarrierError {}

/// How one path-following run ended.
enum PathEnd {
    /// Certified gap below the tolerance.
    Converged { v: Vec<f64>, gap: f64 },
    /// Phase I: an iterate with `v_obj < 0` and strictly feasible original blocks.
    Reached { v: Vec<f64> },
    /// Phase I: a certified lower bound `lower > 0` on `s`, with the bound
    /// block's dual multiplier `z_bound`.
    ProvedPositive { v: Vec<f64>, lower: f64, z_bound: f64 },
}

/// Phase-I bookkeeping for [`follow`].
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

/// Minimize `v[obj]` subject to every block `F_i(v) ≻ 0` (blocks as `AffineLmi`,
/// `n_vars` variables), to relative accuracy `tol` on the certified duality gap
/// (`gap ≤ tol·max(1, |v_obj|)`, e.g. `tol = 1e-9`), with phase I from `v = 0`
/// (or from `start` if it is not strictly feasible). See the module documentation
/// for the method.
pub fn minimize(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    start: Option<&[f64]>,
    tol: f64,
) -> Result<BarrierOutcome, BarrierError> {
    let started = Instant::now();
    if obj >= n_vars {
        return Err(invalid(format!("objective index {obj} ≥ n_vars = {n_vars}")));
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
        let v = phase_one(blocks, n_vars, obj, &v0, tol, &mut iterations)?;
        (v, iterations)
    };
    match follow(&prep, obj, v1, tol, None, &mut iterations)? {
        PathEnd::Converged { v, gap } => Ok(BarrierOutcome {
            objective: v[obj],
            x: v,
            iterations,
            seconds: started.elapsed().as_secs_f64(),
            gap,
            phase1_iterations: phase1,
        }),
        _ => Err(BarrierError::Stalled("unexpected end of phase II".into())),
    }
}

fn invalid(m: String) -> BarrierError {
    BarrierError::Stalled(format!("invalid input: {m}"))
}

/// Smallest eigenvalue over all blocks at `v` (`None` on non-finite data).
fn min_eigenvalue(blocks: &[AffineLmi], v: &[f64]) -> Option<f64> {
    let mut lo = f64::INFINITY;
    for b in blocks {
        let f = b.eval(v);
        if f.iter().any(|x| !x.is_finite()) {
            return None;
        }
        if f.nrows() == 0 {
            continue;
        }
        let e = nalgebra::SymmetricEigen::try_new(f, f64::EPSILON, 10_000)?;
        lo = lo.min(e.eigenvalues.min());
    }
    Some(lo)
}

/// Phase I (module documentation): a strictly feasible point, or why there is none.
fn phase_one(
    blocks: &[AffineLmi],
    n: usize,
    obj: usize,
    v0: &[f64],
    tol: f64,
    iterations: &mut usize,
) -> Result<Vec<f64>, BarrierError> {
    let lmin = min_eigenvalue(blocks, v0)
        .ok_or_else(|| BarrierError::Stalled("non-finite block values at the start".into()))?;
    let scale = v0[obj].abs().max(1.0);
    let u_max = 1e12 * scale;
    let mut radius = radius0() * scale;
    let mut w: Vec<f64> = v0.to_vec();
    w.push(1.0 - lmin);
    // F_i(v) + s·I for every block, then the bound U − v_obj + s.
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
        constant: nalgebra::DMatrix::from_element(1, 1, 0.0),
        terms: vec![(obj, vec![(0, 0, -1.0)]), (n, vec![(0, 0, 1.0)])],
    });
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
        match follow(&prep, n, w, tol, Some(&ph), iterations)? {
            PathEnd::Reached { v } => return Ok(v),
            PathEnd::Converged { .. } => return Err(BarrierError::NoStrictlyFeasiblePoint),
            PathEnd::ProvedPositive { v, lower, z_bound } => {
                // Every v with F(v) ⪰ 0 has v_obj ≥ U + lower / z_bound.
                let implied = if z_bound > 0.0 {
                    u + lower / z_bound
                } else {
                    f64::INFINITY
                };
                if !(implied < u_max) {
                    return Err(BarrierError::Infeasible);
                }
                radius = (radius * 1e3).max(10.0 * (implied - v0[obj]));
                w = v;
            }
        }
    }
}

/// Follows the central path of `min v_obj` over `prep`'s blocks from the strictly
/// feasible `v`. With `phase1`, `obj` is the margin variable `s`: stops as soon
/// as `s < 0` (and the original blocks are strictly feasible) or `s > 0` is proved.
fn follow(
    prep: &Prepared<'_>,
    obj: usize,
    mut v: Vec<f64>,
    tol: f64,
    phase1: Option<&PhaseOne<'_>>,
    iterations: &mut usize,
) -> Result<PathEnd, BarrierError> {
    let n = prep.n;
    let m = prep.total_dim as f64;
    let mut tau: f64 = f64::NAN;
    let mut in_centring = 0;
    let vmax = v.iter().fold(1.0f64, |a, x| a.max(x.abs())) * 1e15;
    loop {
        let ev = prep.evaluate(&v).map_err(|b| {
            BarrierError::Stalled(format!("iterate not strictly feasible (block {b})"))
        })?;
        let fac = prep
            .factor_regularized(&ev.hess, 1e-8)
            .ok_or(BarrierError::Singular);
        if trace() {
            eprintln!(
                "[barrier] {} it {} τ {:.3e} obj {:.6e} φ {:.4e} fac {}",
                if phase1.is_some() { "I " } else { "II" },
                iterations,
                tau,
                v[obj],
                ev.barrier,
                fac.is_ok()
            );
        }
        let fac = fac?;
        let target = tol * v[obj].abs().max(1.0);
        let tau_stop = 1.1 * (m + m.sqrt()) / target;
        if tau.is_nan() {
            let mut e = vec![0.0; n];
            e[obj] = 1.0;
            let hc = fac.solve_refined(&ev.hess, &e);
            let hg = fac.solve_refined(&ev.hess, &ev.grad);
            let t0 = -hg[obj] / hc[obj];
            let fallback = m / v[obj].abs().max(1.0);
            tau = if t0.is_finite() && t0 > 1e-3 * fallback {
                t0
            } else {
                fallback
            };
            if phase1.is_some() {
                tau *= p1_boost();
            }
            tau = tau.min(tau_stop);
        }
        let rhs: Vec<f64> = ev
            .grad
            .iter()
            .enumerate()
            .map(|(k, g)| -(g + if k == obj { tau } else { 0.0 }))
            .collect();
        let dx = fac.solve_refined(&ev.hess, &rhs);
        let lam2: f64 = rhs.iter().zip(&dx).map(|(a, b)| a * b).sum();
        if !(lam2.is_finite() && dx.iter().all(|x| x.is_finite())) {
            return Err(BarrierError::Stalled("non-finite Newton step".into()));
        }
        let lam = lam2.max(0.0).sqrt();
        let mu = if lam > 0.25 {
            Some(
                prep.step_eigenvalues(&ev, &dx)
                    .ok_or_else(|| BarrierError::Stalled("eigenvalues of the step".into()))?,
            )
        } else {
            None
        };
        let certified = match &mu {
            Some(mu) => mu.iter().flatten().all(|&x| x <= 1.0),
            None => true,
        };
        if certified {
            let gdx: f64 = ev.grad.iter().zip(&dx).map(|(a, b)| a * b).sum();
            let gap = ((m + gdx) / tau).max(0.0);
            let lower = v[obj] - gap;
            if let Some(ph) = phase1 {
                if lower > 0.0 {
                    // Dual multiplier of the 1×1 bound block: (1 − μ_U)/(τ f_U).
                    let fu = ph.bound_value(&v);
                    let dfu = dx[obj] - dx[ph.obj];
                    let z = (1.0 - dfu / fu) / (tau * fu);
                    return Ok(PathEnd::ProvedPositive {
                        v,
                        lower,
                        z_bound: z.max(0.0),
                    });
                }
            }
            if gap <= target {
                return Ok(PathEnd::Converged { v, gap });
            }
        }
        if *iterations >= MAX_NEWTON {
            return Err(BarrierError::Stalled(format!(
                "{MAX_NEWTON} Newton steps (τ = {tau:.3e}, λ = {lam:.3e})"
            )));
        }
        if in_centring >= MAX_CENTRING {
            return Err(BarrierError::Stalled(format!(
                "{MAX_CENTRING} Newton steps at τ = {tau:.3e} without centring (λ = {lam:.3e})"
            )));
        }
        if lam <= centred() && tau < tau_stop {
            // Centred: predictor along the tangent of the central path. With
            // σ = 1/τ, dv/dσ = τ² H⁻¹ e_obj, so lowering σ by the fraction θ moves v
            // by θ·d, d = −τ H⁻¹ e_obj, and τ ← τ/(1 − θ); θ is a fraction of the
            // largest feasible step along d, from the Newton-corrected point.
            let mut e = vec![0.0; n];
            e[obj] = 1.0;
            let d: Vec<f64> = fac
                .solve_refined(&ev.hess, &e)
                .iter()
                .map(|x| -tau * x)
                .collect();
            let mu_d = prep
                .step_eigenvalues(&ev, &d)
                .ok_or_else(|| BarrierError::Stalled("eigenvalues of the predictor".into()))?;
            let theta_max = mu_d
                .iter()
                .flatten()
                .filter(|&&x| x < 0.0)
                .map(|&x| -1.0 / x)
                .fold(f64::INFINITY, f64::min);
            let mut theta = (pred_fraction() * theta_max)
                .min(1.0 - 1.0 / max_factor())
                .min(1.0 - tau / tau_stop);
            let base: Vec<f64> = v.iter().zip(&dx).map(|(a, b)| a + b).collect();
            let mut next = None;
            while theta > 1e-3 {
                let trial: Vec<f64> = base.iter().zip(&d).map(|(a, b)| a + theta * b).collect();
                if center::strictly_feasible(prep.blocks, &trial).is_ok() {
                    next = Some(trial);
                    break;
                }
                theta *= 0.8;
            }
            match next {
                Some(trial) => {
                    v = trial;
                    tau /= 1.0 - theta;
                }
                None => {
                    v = base;
                    tau = (tau * TAU_FACTOR).min(tau_stop);
                }
            }
            if trace() {
                eprintln!("[barrier]    predictor θ {theta:.3e} (max {theta_max:.3e}) → τ {tau:.3e}");
            }
            *iterations += 1;
            in_centring = 0;
            if let Some(ph) = phase1 {
                if v[obj] < 0.0 && center::strictly_feasible(ph.original, &v[..ph.n]).is_ok() {
                    return Ok(PathEnd::Reached {
                        v: v[..ph.n].to_vec(),
                    });
                }
            }
            continue;
        }
        let mut alpha = match &mu {
            None => 1.0,
            Some(mu) => {
                let all: Vec<f64> = mu.iter().flatten().copied().collect();
                match center::line_minimize(tau * dx[obj], &all) {
                    LineMin::Step(a) if a > 0.0 => a,
                    LineMin::Step(_) => 1.0 / (1.0 + lam),
                    LineMin::Unbounded => match phase1 {
                        // A direction of unbounded margin: step past s = 0.
                        Some(_) if dx[obj] < 0.0 => (2.0 * v[obj] / -dx[obj]).max(1.0),
                        _ => {
                            return Err(BarrierError::Stalled(format!(
                                "the barrier is unbounded below along the Newton direction at \
                                 τ = {tau:.3e}: the feasible set is unbounded (e.g. no decay rate)"
                            )))
                        }
                    },
                }
            }
        };
        if trace() {
            eprintln!("[barrier]    λ {lam:.3e} α {alpha:.3e} certified {certified}");
        }
        let mut trial;
        loop {
            trial = v
                .iter()
                .zip(&dx)
                .map(|(a, b)| a + alpha * b)
                .collect::<Vec<f64>>();
            if center::strictly_feasible(prep.blocks, &trial).is_ok() {
                break;
            }
            alpha *= 0.5;
            if alpha < 1e-14 {
                return Err(BarrierError::Stalled(
                    "no strictly feasible step along the Newton direction".into(),
                ));
            }
        }
        v = trial;
        *iterations += 1;
        in_centring += 1;
        if v.iter().any(|x| !(x.abs() <= vmax)) {
            return Err(BarrierError::Stalled(format!(
                "the iterate diverges (|v| > {vmax:.1e}): the feasible set is unbounded"
            )));
        }
        if let Some(ph) = phase1 {
            if v[obj] < 0.0 && center::strictly_feasible(ph.original, &v[..ph.n]).is_ok() {
                return Ok(PathEnd::Reached {
                    v: v[..ph.n].to_vec(),
                });
            }
        }
    }
}

impl PhaseOne<'_> {
    /// Value `U − v_obj + s` of the bound block at the phase-I point `w`.
    fn bound_value(&self, w: &[f64]) -> f64 {
        self.u - w[self.obj] + w[self.n]
    }
}

fn trace() -> bool {
    std::env::var_os("ETFC_BARRIER_TRACE").is_some()
}

fn pred_fraction() -> f64 {
    std::env::var("ETFC_PF").ok().and_then(|x| x.parse().ok()).unwrap_or(0.9)
}
fn max_factor() -> f64 {
    std::env::var("ETFC_MF").ok().and_then(|x| x.parse().ok()).unwrap_or(100.0)
}
fn centred() -> f64 {
    std::env::var("ETFC_CE").ok().and_then(|x| x.parse().ok()).unwrap_or(CENTRED)
}
fn radius0() -> f64 {
    std::env::var("ETFC_R").ok().and_then(|x| x.parse().ok()).unwrap_or(1e3)
}
fn p1_boost() -> f64 {
    std::env::var("ETFC_P1").ok().and_then(|x| x.parse().ok()).unwrap_or(1.0)
}
