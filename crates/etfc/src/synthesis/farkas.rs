//! Proofs of infeasibility from Clarabel's dual (a Farkas certificate),
//! checked independently in f64 with explicit rounding-error bounds.
//!
//! For blocks `F_j(v) = C_j + Σ_k v_k B_jk` a certificate is one matrix
//! `Z_j ⪰ 0` per block. For every `v` with all `F_j(v) ⪰ 0`,
//!
//! ```text
//! 0 ≤ Σ_j ⟨F_j(v), Z_j⟩ = c + Σ_k v_k r_k,   c = Σ_j ⟨C_j, Z_j⟩,   r_k = Σ_j ⟨B_jk, Z_j⟩,
//! ```
//!
//! so `−c ≤ ‖v‖₂·‖r‖₂`: if `c < 0`, no `v` with `‖v‖₂ < R = −c/‖r‖₂` satisfies
//! the LMIs (not even with `⪰`). An exact certificate has `r = 0` (then `R = ∞`);
//! a solver's has a small residual `r`, which this bound makes explicit instead
//! of ignoring, as [`super::barrier`]'s phase-I recheck does.
//!
//! The check ([`check`]) does not trust the solver's `Z_j`: it takes each one's
//! eigen-decomposition and keeps `Z'_j = Σ_i max(μ_i, 0)·u_i u_iᵀ` with the
//! computed `μ_i`, `u_i` — a sum of rank-one PSD terms, so `Z'_j ⪰ 0` holds
//! exactly, whether or not the computed `u_i` are orthonormal. Then `c` and
//! `r_k` are recomputed from the block data as `Σ_i μ_i·u_iᵀ M u_i`, together with
//! a bound on their rounding errors (`γ_N·Σ|terms|`, `N` the number of terms
//! summed, `γ_N = N·ε/(1 − N·ε)`, doubled). The radius uses the worst case of
//! both: `R = (−c − e_c)/(‖r‖₂ + e_r)`. The certificate passes when
//! `R ≥ FARKAS_RADIUS·max(1, scale)` (`scale`: the caller's typical size of a
//! solution, 1 for the synthesis LMI).
//!
//! Where the dual comes from: Clarabel's max-margin solve (`max m` s.t. every
//! `F_j(v) ⪰ m·I`, `m ≤ 1`) has the dual `Σ_j tr Z_j + z_m = 1`,
//! `Σ_j ⟨B_jk, Z_j⟩ = 0`, `Σ_j ⟨C_j, Z_j⟩ + z_m = m*`; a negative optimal margin
//! `m*` therefore comes with `c = m* − z_m < 0`. When Clarabel reports primal
//! infeasibility its `z` is the infeasibility ray, with the same structure.

use super::conic::{self, ConicObjective, ConicOutcome, ConicProblem};
use super::lmi::AffineLmi;
use nalgebra::DMatrix;

/// A Farkas certificate passes when it excludes every solution with
/// `‖v‖₂ < FARKAS_RADIUS·max(1, scale)`.
///
/// `10⁸`: a certificate `(S, G, K, t)` of that size would mean `γ = √t` up to
/// `10⁴` and matrices eight decades beyond the model's (balanced) units, which
/// no design step produces. Measured on the campaign's models with a negative
/// max-margin (`cargo test --release -p etfc --test it -- --ignored
/// campaign::farkas_radii --nocapture`), Clarabel's duals do not reach it: their blocks
/// have eigenvalues down to `−10⁻⁶` (trace 1), and the PSD part leaves
/// residuals `‖r‖` of `10⁻⁷ … 10⁻³` against `|c|` of `10⁻⁴ … 10⁻²`, radii
/// `0.3 … 3·10³`; tighter Clarabel tolerances end at the same point
/// (`AlmostSolved`). Such a certificate is refused, not counted as a proof.
pub const FARKAS_RADIUS: f64 = 1e8;

/// The outcome of the independent check of a Farkas certificate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FarkasCheck {
    /// `c = Σ_j ⟨C_j, Z'_j⟩` (must be < 0), for `Z'` normalized to `Σ_j tr Z'_j = 1`.
    pub dual_value: f64,
    /// Bound on the rounding error of `c`.
    pub dual_value_error: f64,
    /// `‖r‖₂`, `r_k = Σ_j ⟨B_jk, Z'_j⟩` (0 for an exact certificate), same normalization.
    pub residual: f64,
    /// Bound on the rounding error of `‖r‖₂`.
    pub residual_error: f64,
    /// No `v` with `‖v‖₂ < radius` satisfies every `F_j(v) ⪰ 0` (0: nothing proven).
    pub radius: f64,
    /// The radius required ([`FARKAS_RADIUS`]`·max(1, scale)`).
    pub required: f64,
    /// Whether `radius ≥ required`.
    pub passed: bool,
}

impl FarkasCheck {
    /// What was checked, in words (for messages).
    pub fn describe(&self) -> String {
        format!(
            "Σ⟨C_j, Z_j⟩ = {:.3e} ± {:.1e} < 0 with Σ tr Z_j = 1, Z_j ⪰ 0 by eigen-decomposition, \
             residual ‖Σ⟨B_jk, Z_j⟩‖₂ = {:.3e} ± {:.1e}: no solution with ‖v‖₂ < {:.3e} (required \
             {:.1e})",
            self.dual_value,
            self.dual_value_error,
            self.residual,
            self.residual_error,
            self.radius,
            self.required
        )
    }
}

/// `γ_N`, doubled (a generous bound on the relative rounding error of a sum of
/// `N` products of a few factors each).
fn gamma(n: usize) -> f64 {
    let nu = (n as f64 + 8.0) * f64::EPSILON;
    if nu >= 0.5 {
        f64::INFINITY
    } else {
        2.0 * nu / (1.0 - nu)
    }
}

/// The independent check (module documentation) of the certificate `duals`
/// (one symmetric `Z_j` per block, in order) for `blocks` in `n_vars`
/// variables. A certificate of the wrong shape or with non-finite entries
/// passes nothing (radius 0).
pub fn check(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    scale: f64,
) -> FarkasCheck {
    let required = FARKAS_RADIUS * scale.abs().max(1.0);
    let nothing = FarkasCheck {
        dual_value: f64::NAN,
        dual_value_error: f64::NAN,
        residual: f64::NAN,
        residual_error: f64::NAN,
        radius: 0.0,
        required,
        passed: false,
    };
    if duals.len() != blocks.len()
        || blocks
            .iter()
            .zip(duals)
            .any(|(b, z)| z.shape() != (b.dim(), b.dim()) || z.iter().any(|x| !x.is_finite()))
    {
        return nothing;
    }
    // Normalize to Σ tr Z = 1 (the radius does not depend on it; the printed
    // numbers then compare across solvers).
    let trace: f64 = duals.iter().map(|z| z.trace()).sum();
    if !(trace > 0.0 && trace.is_finite()) {
        return nothing;
    }
    let (mut c, mut c_abs, mut c_terms) = (0.0f64, 0.0f64, 0usize);
    let mut r = vec![0.0f64; n_vars];
    let mut r_abs = vec![0.0f64; n_vars];
    let mut r_terms = vec![0usize; n_vars];
    for (b, z) in blocks.iter().zip(duals) {
        let m = b.dim();
        if m == 0 {
            continue;
        }
        let zs = (z + z.transpose()) * (0.5 / trace);
        let eig = nalgebra::SymmetricEigen::new(zs);
        for (i, &mu) in eig.eigenvalues.iter().enumerate() {
            if !(mu > 0.0) {
                continue;
            }
            let u = eig.eigenvectors.column(i);
            for p in 0..m {
                for q in 0..m {
                    let x = b.constant[(p, q)];
                    if x != 0.0 {
                        let t = mu * x * u[p] * u[q];
                        c += t;
                        c_abs += t.abs();
                        c_terms += 1;
                    }
                }
            }
            for (k, entries) in &b.terms {
                if *k >= n_vars {
                    return nothing;
                }
                for &(p, q, x) in entries {
                    let w = if p == q { 1.0 } else { 2.0 };
                    let t = mu * w * x * u[p] * u[q];
                    r[*k] += t;
                    r_abs[*k] += t.abs();
                    r_terms[*k] += 1;
                }
            }
        }
    }
    let e_c = gamma(c_terms) * c_abs;
    let rho = r.iter().map(|x| x * x).sum::<f64>().sqrt();
    let e_r = r_abs
        .iter()
        .zip(&r_terms)
        .map(|(a, &n)| (gamma(n) * a).powi(2))
        .sum::<f64>()
        .sqrt()
        + gamma(n_vars) * rho;
    let radius = if -c - e_c > 0.0 && (rho + e_r).is_finite() {
        (-c - e_c) / (rho + e_r)
    } else {
        0.0
    };
    let radius = if radius.is_nan() { 0.0 } else { radius };
    FarkasCheck {
        dual_value: c,
        dual_value_error: e_c,
        residual: rho,
        residual_error: e_r,
        radius,
        required,
        passed: radius >= required,
    }
}

/// The dual matrices of the PSD blocks of Clarabel's answer to `p` (in the
/// row layout of [`conic::solve_limited`]: equalities, linear rows, then one
/// svec per block).
pub fn block_duals(p: &ConicProblem<'_>, out: &ConicOutcome) -> Vec<DMatrix<f64>> {
    let extra = usize::from(p.objective == ConicObjective::MaxMargin);
    let mut row = p.equalities.len() + p.lower_bounds.len() + extra;
    let mut duals = Vec::with_capacity(p.blocks.len());
    for b in p.blocks {
        let m = b.dim();
        let len = m * (m + 1) / 2;
        if row + len > out.z.len() {
            return Vec::new();
        }
        duals.push(conic::smat(&out.z[row..row + len], m));
        row += len;
    }
    duals
}

/// The check of Clarabel's max-margin answer `out` for `blocks` as a Farkas
/// certificate. `None` when Clarabel found a positive margin (no certificate
/// to check) or gave no dual of the right size.
pub fn from_max_margin(
    blocks: &[AffineLmi],
    n_vars: usize,
    out: &ConicOutcome,
) -> Option<FarkasCheck> {
    if !(out.infeasible || (out.solved && out.margin_value < 0.0)) {
        return None;
    }
    let p = max_margin_problem(blocks, n_vars);
    let duals = block_duals(&p, out);
    if duals.len() != blocks.len() {
        return None;
    }
    Some(check(blocks, n_vars, &duals, 1.0))
}

/// The max-margin problem whose dual [`from_max_margin`] reads.
pub fn max_margin_problem(blocks: &[AffineLmi], n_vars: usize) -> ConicProblem<'_> {
    ConicProblem {
        n_vars,
        blocks,
        margin: 0.0,
        lower_bounds: vec![],
        equalities: vec![],
        objective: ConicObjective::MaxMargin,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `F1(v) = −1 + v ⪰ 0` and `F2(v) = −v ⪰ 0` (1×1): infeasible; `Z = (1, 1)`
    /// gives `c = −1`, `r = 0` exactly.
    fn pair() -> Vec<AffineLmi> {
        vec![
            AffineLmi {
                constant: DMatrix::from_element(1, 1, -1.0),
                terms: vec![(0, vec![(0, 0, 1.0)])],
            },
            AffineLmi {
                constant: DMatrix::from_element(1, 1, 0.0),
                terms: vec![(0, vec![(0, 0, -1.0)])],
            },
        ]
    }

    #[test]
    fn exact_certificate_passes_and_corrupted_fails() {
        let b = pair();
        let z = vec![
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
        ];
        let ok = check(&b, 1, &z, 1.0);
        assert!(
            ok.passed && ok.dual_value < 0.0 && ok.radius > 1e12,
            "{ok:?}"
        );
        // Unequal weights leave a residual: R = 0.5/0.5·… finite and small.
        let bad = vec![
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 0.5),
        ];
        let c = check(&b, 1, &bad, 1.0);
        assert!(!c.passed && c.radius < 10.0, "{c:?}");
        // A negative multiplier is dropped by the eigen-decomposition (Z ⪰ 0).
        let neg = vec![
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, -1.0),
        ];
        assert!(!check(&b, 1, &neg, 1.0).passed);
        // Wrong shapes prove nothing.
        assert!(!check(&b, 1, &z[..1], 1.0).passed);
    }

    #[test]
    fn feasible_blocks_have_no_certificate() {
        // F1 = −1 + v, F2 = 3 − v: feasible at v = 2; no Z ⪰ 0 has c < 0, r = 0.
        let mut b = pair();
        b[1].constant[(0, 0)] = 3.0;
        let blocks = b;
        let out = conic::solve(&max_margin_problem(&blocks, 1)).unwrap();
        assert!(out.solved && out.margin_value > 0.0);
        assert!(from_max_margin(&blocks, 1, &out).is_none());
        let z = vec![
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
        ];
        assert!(!check(&blocks, 1, &z, 1.0).passed);
    }

    #[test]
    fn clarabel_dual_of_an_infeasible_pair_passes() {
        let blocks = pair();
        let out = conic::solve(&max_margin_problem(&blocks, 1)).unwrap();
        let c = from_max_margin(&blocks, 1, &out).expect("a certificate");
        assert!(c.passed, "{c:?}");
    }
}
