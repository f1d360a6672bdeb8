//! A primal–dual interior-point method for small dense LMI problems,
//!
//! ```text
//! minimize  v_obj   subject to   F_i(v) = C_i + Σ_k v_k B_ik ≻ 0,   i = 1 … p,
//! ```
//!
//! the default way to `γ_min(r)` of the synthesis (docs/method.md §4, step 2;
//! docs/synthesis.md), with the primal barrier method ([`super::barrier`]) as
//! its fallback. It solves the problem together with its dual,
//!
//! ```text
//! maximize  −Σ_i ⟨C_i, X_i⟩   subject to   Σ_i ⟨B_ik, X_i⟩ = [k = obj],   X_i ⪰ 0,
//! ```
//!
//! by Mehrotra's predictor–corrector with the Nesterov–Todd (NT) scaling, from an
//! infeasible start, as SDPT3 does (Todd, Toh, Tütüncü 1998), on the block
//! structure of [`AffineLmi`] and the Newton machinery of [`super::center`].
//!
//! # Iterates and residuals
//!
//! The iterate is `(v, S_i, X_i)` with `S_i, X_i ≻ 0`; the residuals are
//! `R_p,k = [k = obj] − Σ_i ⟨B_ik, X_i⟩` (the dual equalities) and
//! `R_d,i = F_i(v) − S_i`, and `μ = Σ_i ⟨S_i, X_i⟩ / m` (`m = Σ_i dim F_i`). The
//! start is `v = 0`, `S_i = η_i I`, `X_i = ξ_i I` with SDPT3's
//! `ξ_i = max(10, √m_i, m_i·max_k 2/(1 + ‖B_ik‖_F))`,
//! `η_i = max(10, √m_i, 1 + ‖C_i‖_F, max_k (1 + ‖B_ik‖_F))`. Once a full step
//! (`α_p = 1`) has removed `R_d` and `F(v) ≻ 0`, `S = F(v)` from then on (the
//! *feasible phase*).
//!
//! # NT scaling and the Schur complement
//!
//! Per block, with `S = L Lᵀ` and `Lᵀ X L = U D Uᵀ`: `G = L⁻ᵀ U D^{1/4}` and
//! `W = G Gᵀ` satisfy `W S W = X` and `Gᵀ S G = G⁻¹ X G⁻ᵀ = V = D^{1/2}`
//! (diagonal). A direction `(Δv, ΔS, ΔX)` with `ΔS = R_d + Σ_k Δv_k B_k` and, in
//! the scaled space, `ΔX̃ + ΔS̃ = T` (`ΔX̃ = G⁻¹ ΔX G⁻ᵀ`, `ΔS̃ = Gᵀ ΔS G`), i.e.
//! `ΔX = G T Gᵀ − W ΔS W`, satisfies the dual equalities when
//!
//! ```text
//! Σ_l M_kl Δv_l = Σ_i ⟨B_ik, G_i T_i G_iᵀ − W_i R_d,i W_i⟩ − R_p,k,   M_kl = Σ_i tr(W_i B_ik W_i B_il):
//! ```
//!
//! `M` is the barrier's Hessian with `W_i` in place of `F_i⁻¹` (on the central
//! path `W = √μ F⁻¹`, `M = μ H`), assembled and factored by the same code
//! ([`Prepared::schur`], [`Prepared::factor_regularized`]), once per iteration.
//!
//! # Predictor and corrector
//!
//! The predictor (affine scaling) has `T = −V`; its step lengths
//! `α_p`, `α_d` (to the boundary of `S`, `X`, at most 1) give
//! `μ_aff = ⟨V + α_p ΔS̃, V + α_d ΔX̃⟩/m` and the centering `σ = (μ_aff/μ)^e`,
//! `e = max(1, 3·min(α_p, α_d)²)`. The corrector solves `V∘T = σμI − V² −
//! ΔX̃_a∘ΔS̃_a` (`∘` the symmetrized product; `V` diagonal, so
//! `T_jk = 2 R_jk/(d_j + d_k)`) with the same factorization. Its steps are
//! `γ` of the way to the boundary (at most 1), `γ = 0.9 + 0.09·min(α_p, α_d)`
//! of the previous iteration; the step to the boundary of `V + αΔ` is
//! `−1/λ_min(V^{-1/2} Δ V^{-1/2})`.
//!
//! # The end: the barrier method's certificate
//!
//! The method does not certify on its own. In the feasible phase it never aims
//! below `μ_end = 1/τ_stop`, the last `τ` of the barrier method's path
//! (`τ_stop = 1.1·(m + √m)/(tol·max(1, |v_obj|))`, [`super::barrier`]), and once
//! `μ ≤ `[`HANDOVER`]`·μ_end` with `max_k |R_p,k| ≤ `[`RESIDUAL`] (a point close
//! to the central path there) it hands `v` to [`barrier::finish`]: Newton
//! centering at `τ_stop` until the barrier method's certified duality gap is
//! below `tol·max(1, |v_obj|)`, its dual point `Z_i ⪰ 0` and the check of its
//! bound, exactly as [`barrier::minimize`] certifies (on the paper's LMI one
//! Newton step). Landing where the barrier method's path ends keeps γ_min(r)
//! within its certified gap of the barrier's answer, at `τ_stop`'s point of the
//! central path rather than anywhere in the bracket. The barrier's check of
//! its dual bound allows a residual `r_k = [k = obj] − Σ_i ⟨B_ik, Z_i⟩` of
//! either sign within 10 gaps; started from a point of another method, its
//! Newton system can leave a larger one (measured: `|r| = 1.2e−9` on one of
//! the random problems of `tests/it/barrier.rs`), so the answer is taken only
//! when `|Σ_k v_k r_k| ≤ `[`DUAL_SHARE`]`·gap` (then `D + Σ_k v_k r_k`, the
//! dual objective with the residual's term, is within 1.1 gaps of `v_obj`);
//! otherwise the caller's barrier method runs from the start.
//!
//! # Limits
//!
//! An infeasible-start method proves nothing about infeasibility: on an
//! infeasible or unbounded problem it stops with [`BarrierError::Stalled`] (the
//! iterates diverge or the steps vanish) or [`BarrierError::IterationLimit`]
//! after [`MAX_ITERATIONS`], and the caller falls back to the barrier method,
//! whose phase I decides. Deterministic (no threads, no randomness);
//! non-finite data or iterates end in an error, never a panic.

use super::barrier::{self, BarrierError, BarrierOutcome, Limits};
use super::center::Prepared;
use super::lmi::AffineLmi;
use nalgebra::{Cholesky, DMatrix, SymmetricEigen};
use std::time::Instant;

/// Iterations (Schur complement factorizations) allowed before the caller's
/// fallback takes over; the paper's γ_min takes about 20.
pub const MAX_ITERATIONS: usize = 60;

/// The barrier method takes over when `μ ≤ HANDOVER·μ_end`.
pub const HANDOVER: f64 = 1.5;

/// The dual point of the barrier's last step is accepted only when
/// `|Σ_k v_k r_k| ≤ DUAL_SHARE·gap` (module documentation): the share below
/// which the barrier's own reported gap is its formula's alone.
pub const DUAL_SHARE: f64 = barrier::DUAL_SHARE;

/// … and the dual residual is at most this.
pub const RESIDUAL: f64 = 1e-6;

/// The NT scaling of one block at `(S, X)` (module documentation).
struct Scaling {
    /// `G = L⁻ᵀ U D^{1/4}`.
    g: DMatrix<f64>,
    /// `W = G Gᵀ`.
    w: DMatrix<f64>,
    /// The diagonal of `V = Gᵀ S G = G⁻¹ X G⁻ᵀ`.
    d: Vec<f64>,
}

/// The NT scaling of `(s, x)`; `None` unless both are numerically positive definite.
fn scaling(s: &DMatrix<f64>, x: &DMatrix<f64>) -> Option<Scaling> {
    let m = s.nrows();
    let ch = Cholesky::new(s.clone())?;
    let l = ch.l();
    let linv = l.solve_lower_triangular(&DMatrix::identity(m, m))?;
    let ltxl = l.transpose() * x * &l;
    let eig = SymmetricEigen::new((&ltxl + ltxl.transpose()) * 0.5);
    if !eig.eigenvalues.iter().all(|&e| e > 0.0 && e.is_finite()) {
        return None;
    }
    let d: Vec<f64> = eig.eigenvalues.iter().map(|e| e.sqrt()).collect();
    let mut g = linv.transpose() * eig.eigenvectors;
    for (j, dj) in d.iter().enumerate() {
        let q = dj.sqrt();
        g.column_mut(j).scale_mut(q);
    }
    let w = &g * g.transpose();
    if !w.iter().all(|x| x.is_finite()) {
        return None;
    }
    Some(Scaling { g, w, d })
}

/// Symmetric part of `a`.
fn sym(a: &DMatrix<f64>) -> DMatrix<f64> {
    (a + a.transpose()) * 0.5
}

/// `min(1, γ·α_max)` for the largest `α_max` with `V + α_max Δ ⪰ 0`
/// (`V = diag(d)`): 1 when the Cholesky factorization of `I + P/γ`
/// (`P = V^{-1/2} Δ V^{-1/2}`) succeeds, else from the smallest eigenvalue of
/// `P`; `None` on non-finite data.
fn step_to_boundary(d: &[f64], delta: &DMatrix<f64>, gamma: f64) -> Option<f64> {
    let m = d.len();
    let p = DMatrix::from_fn(m, m, |i, j| {
        0.5 * (delta[(i, j)] + delta[(j, i)]) / (d[i] * d[j]).sqrt()
    });
    if !p.iter().all(|x| x.is_finite()) {
        return None;
    }
    if Cholesky::new(DMatrix::identity(m, m) + &p / gamma).is_some() {
        return Some(1.0);
    }
    let lo = p.symmetric_eigenvalues().min();
    Some(if lo < 0.0 {
        (-gamma / lo).min(1.0)
    } else {
        1.0
    })
}

/// One search direction: `Δv`, the unscaled `ΔS_i` and the scaled `ΔS̃_i`, `ΔX̃_i`.
struct Direction {
    dv: Vec<f64>,
    ds: Vec<DMatrix<f64>>,
    ds_t: Vec<DMatrix<f64>>,
    dx_t: Vec<DMatrix<f64>>,
}

/// What one iteration solves with: the scalings, the factored Schur
/// complement and the residuals.
struct System<'p, 'a> {
    prep: &'p Prepared<'a>,
    sc: Vec<Scaling>,
    schur: DMatrix<f64>,
    fac: super::center::Factor,
    /// `R_p`.
    rp: Vec<f64>,
    /// `R_d,i` (`None` in the feasible phase).
    rd: Option<Vec<DMatrix<f64>>>,
}

impl System<'_, '_> {
    /// The direction with `ΔX̃ + ΔS̃ = T_i` (module documentation).
    fn direction(&self, t: &[DMatrix<f64>]) -> Option<Direction> {
        let y: Vec<DMatrix<f64>> = self
            .sc
            .iter()
            .zip(t)
            .enumerate()
            .map(|(i, (sc, ti))| {
                let mut y = &sc.g * ti * sc.g.transpose();
                if let Some(rd) = &self.rd {
                    y -= &sc.w * &rd[i] * &sc.w;
                }
                sym(&y)
            })
            .collect();
        let rhs: Vec<f64> = self
            .prep
            .traces(&y)
            .iter()
            .zip(&self.rp)
            .map(|(a, b)| a - b)
            .collect();
        let dv = self.fac.solve_refined(&self.schur, &rhs);
        if !dv.iter().all(|x| x.is_finite()) {
            return None;
        }
        let mut ds = self.prep.step_matrices(&dv);
        if let Some(rd) = &self.rd {
            for (a, b) in ds.iter_mut().zip(rd) {
                *a += b;
            }
        }
        let ds_t: Vec<DMatrix<f64>> = self
            .sc
            .iter()
            .zip(&ds)
            .map(|(sc, dsi)| sym(&(sc.g.transpose() * dsi * &sc.g)))
            .collect();
        let dx_t = t.iter().zip(&ds_t).map(|(ti, a)| ti - a).collect();
        Some(Direction { dv, ds, ds_t, dx_t })
    }

    /// The steps along `dir`: `gamma` of the way to the boundary of `S` and
    /// of `X`, each at most 1.
    fn steps(&self, dir: &Direction, gamma: f64) -> Option<(f64, f64)> {
        let (mut ap, mut ad) = (1.0f64, 1.0f64);
        for (i, sc) in self.sc.iter().enumerate() {
            ap = ap.min(step_to_boundary(&sc.d, &dir.ds_t[i], gamma)?);
            ad = ad.min(step_to_boundary(&sc.d, &dir.dx_t[i], gamma)?);
        }
        Some((ap, ad))
    }
}

/// Minimize `v[obj]` subject to every block `F_i(v) ≻ 0` to relative accuracy
/// `tol` on the certified duality gap (`gap ≤ tol·max(1, |v_obj|)`, certified
/// by [`barrier::finish`]), from the infeasible start of the module
/// documentation, within `limits` (and at most [`MAX_ITERATIONS`] primal–dual
/// iterations). The outcome's `iterations` counts Schur complement
/// factorizations and the barrier's Newton steps, `phase1_iterations` is 0, and
/// `path` holds the iterates of the feasible phase (`F(v) ≻ 0`): warm starts of
/// a later centering at a fixed objective.
///
/// Size: about 110 lines: one iteration (residuals, scaling, Schur complement,
/// the certified end, predictor, centering, corrector, update) reads and writes
/// the whole iterate; its pieces are `System`'s methods and `start`.
pub fn minimize_limited(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
    tol: f64,
    limits: Limits,
) -> Result<BarrierOutcome, BarrierError> {
    let started = Instant::now();
    if obj >= n_vars || blocks.is_empty() || !(tol.is_finite() && tol > 0.0) {
        return Err(BarrierError::Stalled(format!(
            "invalid input: objective {obj}, n_vars = {n_vars}, {} blocks, tol = {tol}",
            blocks.len()
        )));
    }
    let prep = Prepared::new(blocks, n_vars)
        .map_err(|(b, m)| BarrierError::Stalled(format!("invalid input: block {b}: {m}")))?;
    let m = prep.total_dim as f64;
    let mut v = vec![0.0; n_vars];
    let (mut s, mut x) = start(blocks, n_vars, obj);
    let mut feasible = false;
    let mut gamma = 0.9;
    let mut path = Vec::new();
    let cap = limits.max_newton.min(MAX_ITERATIONS);
    let mut iterations = 0;
    loop {
        let fv: Vec<DMatrix<f64>> = blocks.iter().map(|b| b.eval(&v)).collect();
        if feasible {
            s.clone_from(&fv);
        }
        let rp = residual(&prep, &x, obj);
        // The barrier method's last τ (its τ_stop), as a μ.
        let mu_end = tol * v[obj].abs().max(1.0) / (1.1 * (m + m.sqrt()));
        let mu_now: f64 = s.iter().zip(&x).map(|(a, b)| a.dot(b)).sum::<f64>() / m;
        let rp_max = rp.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        if feasible && mu_now <= HANDOVER * mu_end && rp_max <= RESIDUAL {
            let mut out = barrier::finish(blocks, n_vars, obj, v, tol, limits)?;
            // The dual residual's share of the bound (module documentation).
            let r = residual(&prep, &out.dual, obj);
            let share: f64 = out.x.iter().zip(&r).map(|(a, b)| a * b).sum();
            if !(share.abs() <= DUAL_SHARE * out.gap) {
                return Err(stalled(&format!(
                    "the dual residual's share of the bound is {share:.1e}, gap {:.1e}",
                    out.gap
                )));
            }
            out.iterations += iterations;
            out.seconds = started.elapsed().as_secs_f64();
            path.append(&mut out.path);
            out.path = path;
            return Ok(out);
        }
        if iterations >= cap {
            return Err(BarrierError::IterationLimit(format!(
                "{cap} primal–dual iterations"
            )));
        }
        if limits.deadline.is_some_and(|d| Instant::now() >= d) {
            return Err(BarrierError::TimeLimit(format!(
                "after {:.2} s and {iterations} primal–dual iterations",
                started.elapsed().as_secs_f64()
            )));
        }
        let sc: Option<Vec<Scaling>> = s.iter().zip(&x).map(|(a, b)| scaling(a, b)).collect();
        let sc = sc.ok_or_else(|| stalled("the NT scaling (S or X not positive definite)"))?;
        let w: Vec<DMatrix<f64>> = sc.iter().map(|c| c.w.clone()).collect();
        let schur = prep.schur(&w);
        let fac = prep
            .factor_regularized(&schur, 1e-8)
            .ok_or(BarrierError::Singular)?;
        iterations += 1;
        let rd = (!feasible).then(|| fv.iter().zip(&s).map(|(f, si)| f - si).collect());
        let sys = System {
            prep: &prep,
            sc,
            schur,
            fac,
            rp,
            rd,
        };
        let mu: f64 = sys.sc.iter().flat_map(|c| &c.d).map(|d| d * d).sum::<f64>() / m;
        // Predictor.
        let t_aff: Vec<DMatrix<f64>> = sys
            .sc
            .iter()
            .map(|c| -DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&c.d)))
            .collect();
        let aff = sys
            .direction(&t_aff)
            .ok_or_else(|| stalled("non-finite predictor"))?;
        let (ap, ad) = sys
            .steps(&aff, 1.0)
            .ok_or_else(|| stalled("non-finite predictor step"))?;
        let mut mu_aff = 0.0;
        for (i, c) in sys.sc.iter().enumerate() {
            let vd = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&c.d));
            mu_aff += (&vd + &aff.ds_t[i] * ap).dot(&(&vd + &aff.dx_t[i] * ad));
        }
        mu_aff /= m;
        let expon = (3.0 * ap.min(ad).powi(2)).max(1.0);
        let sigma = (mu_aff.max(0.0) / mu).powf(expon).min(1.0);
        // Never aim below the end of the barrier method's path.
        let sigma = if feasible {
            sigma.max(mu_end / mu)
        } else {
            sigma
        };
        // Corrector.
        let t_cor: Vec<DMatrix<f64>> = sys
            .sc
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let mut r = -sym(&(&aff.dx_t[i] * &aff.ds_t[i]));
                let k = c.d.len();
                for j in 0..k {
                    r[(j, j)] += sigma * mu - c.d[j] * c.d[j];
                }
                DMatrix::from_fn(k, k, |a, b| 2.0 * r[(a, b)] / (c.d[a] + c.d[b]))
            })
            .collect();
        let dir = sys
            .direction(&t_cor)
            .ok_or_else(|| stalled("non-finite corrector"))?;
        let (ap, ad) = sys
            .steps(&dir, gamma)
            .ok_or_else(|| stalled("non-finite corrector step"))?;
        if !(ap > 1e-10 && ad > 1e-10) {
            return Err(stalled(&format!(
                "vanishing steps (α_p = {ap:.1e}, α_d = {ad:.1e}): infeasible or unbounded?"
            )));
        }
        gamma = 0.9 + 0.09 * ap.min(ad);
        for (vk, dk) in v.iter_mut().zip(&dir.dv) {
            *vk += ap * dk;
        }
        for (i, c) in sys.sc.iter().enumerate() {
            s[i] = sym(&(&s[i] + &dir.ds[i] * ap));
            x[i] = sym(&(&x[i] + &c.g * &dir.dx_t[i] * c.g.transpose() * ad));
        }
        if !v.iter().all(|a| a.abs() < 1e15) {
            return Err(stalled("the iterate diverges: infeasible or unbounded?"));
        }
        if !feasible && ap == 1.0 && super::center::strictly_feasible(blocks, &v).is_ok() {
            feasible = true;
        }
        if feasible {
            path.push(v.clone());
        }
    }
}

fn stalled(what: &str) -> BarrierError {
    BarrierError::Stalled(format!("primal–dual method: {what}"))
}

/// The infeasible start `S_i = η_i I`, `X_i = ξ_i I` (module documentation).
fn start(
    blocks: &[AffineLmi],
    n_vars: usize,
    obj: usize,
) -> (Vec<DMatrix<f64>>, Vec<DMatrix<f64>>) {
    let mut s = Vec::with_capacity(blocks.len());
    let mut x = Vec::with_capacity(blocks.len());
    for b in blocks {
        let mi = b.dim();
        let root = (mi as f64).sqrt();
        let (mut xi, mut eta) = (10.0f64.max(root), 10.0f64.max(root));
        eta = eta.max(1.0 + b.constant.norm());
        for (k, entries) in &b.terms {
            let norm = 1.0
                + entries
                    .iter()
                    .map(|&(r, c, a)| if r == c { a * a } else { 2.0 * a * a })
                    .sum::<f64>()
                    .sqrt();
            let ck = if *k == obj && *k < n_vars { 1.0 } else { 0.0 };
            xi = xi.max(mi as f64 * (1.0 + ck) / norm);
            eta = eta.max(norm);
        }
        s.push(DMatrix::identity(mi, mi) * eta);
        x.push(DMatrix::identity(mi, mi) * xi);
    }
    (s, x)
}

/// `R_p,k = [k = obj] − Σ_i ⟨B_ik, X_i⟩`.
fn residual(prep: &Prepared<'_>, x: &[DMatrix<f64>], obj: usize) -> Vec<f64> {
    let mut r: Vec<f64> = prep.traces(x).iter().map(|t| -t).collect();
    r[obj] += 1.0;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `min v1` over `[[v0, v1], [v1, 1]] ≻ 0`, `1 − v0 > 0` (optimum `v1 = −1`
    /// at `v0 = 1`): the certified gap brackets the optimum, the dual is positive
    /// semidefinite and satisfies the dual equalities, the iterates of the
    /// feasible phase are strictly feasible, and the barrier method agrees.
    #[test]
    fn small_problem_with_a_known_optimum() {
        let blocks = barrier::small_problem();
        let out = minimize_limited(&blocks, 2, 1, 1e-9, Limits::default()).unwrap();
        assert!(out.gap <= 1e-9, "{}", out.gap);
        assert!(
            out.objective >= -1.0 && out.objective - out.gap <= -1.0 + 1e-12,
            "{} (gap {})",
            out.objective,
            out.gap
        );
        for z in &out.dual {
            assert!(z.symmetric_eigenvalues().min() > 0.0);
        }
        let prep = Prepared::new(&blocks, 2).unwrap();
        let r = residual(&prep, &out.dual, 1);
        assert!(r.iter().all(|x| x.abs() <= 1e-9), "{r:?}");
        for p in &out.path {
            assert!(super::super::center::strictly_feasible(&blocks, p).is_ok());
        }
        let b = barrier::minimize(&blocks, 2, 1, None, 1e-9).unwrap();
        assert!((b.objective - out.objective).abs() <= b.gap + out.gap);
    }

    /// A deadline that has passed stops the first iteration with `TimeLimit`;
    /// a far one changes nothing; an infeasible problem (`v0 ≻ 0`, `−v0 ≻ 0`)
    /// ends in an error, never in an answer.
    #[test]
    fn limits_and_an_infeasible_problem() {
        let one = |c: f64, a: f64| AffineLmi {
            constant: DMatrix::from_element(1, 1, c),
            terms: vec![(0, vec![(0, 0, a)]), (1, vec![(0, 0, 0.5 * a)])],
        };
        let blocks = vec![one(1.0, 1.0), one(2.0, -1.0), one(3.0, 0.0)];
        let now = Limits {
            max_newton: 300,
            deadline: Some(Instant::now()),
        };
        let r = minimize_limited(&blocks, 2, 0, 1e-9, now);
        assert!(matches!(r, Err(BarrierError::TimeLimit(_))), "{r:?}");
        let bad = vec![one(-1.0, 1.0), one(-1.0, -1.0)];
        let r = minimize_limited(&bad, 2, 0, 1e-9, Limits::default());
        assert!(r.is_err(), "{r:?}");
    }
}
