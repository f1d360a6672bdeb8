//! Proofs of infeasibility from Clarabel's dual (a Farkas certificate),
//! checked independently in f64 with explicit rounding-error bounds.
//!
//! Size: over 800 lines (about 930 without the unit tests): one certificate
//! chain — the check, the projection onto the dual equalities, the facial
//! reduction and the reading of Clarabel's dual — whose steps share the
//! normalization (`Σ tr Z_j = 1`) and the svec layout; split across files,
//! each part would re-derive them, and the module documentation below
//! (what a passing certificate proves) covers them as one.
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
//!
//! # Project and round
//!
//! A solver's dual satisfies `Σ_j ⟨B_jk, Z_j⟩ = 0` only to its tolerance, and
//! its small eigenvalues have both signs, so dropping the negative ones leaves
//! a residual. [`certify`] therefore checks the dual as given and, if that does
//! not pass, its [`project`]ions (the standard post-processing of Peyrl &
//! Parrilo 2008 and Löfberg 2009): each `Z_j` is cut to its numerical range
//! (eigenvalues above a floor, [`RANGE_FLOORS`]), `Z_j ≈ V_j V_jᵀ`, and the
//! candidate `Z'_j = V_j (I + Δ_j) V_jᵀ` takes the least-norm `Δ` that solves
//! the dual equalities exactly (keeping `c`). If every `I + Δ_j ≻ 0`, `Z'_j ⪰ 0`
//! and its residual is rounding. The projection is only a proposal: [`check`]
//! decides, on `Z'` exactly as on a solver's `Z`.
//!
//! **What a passing certificate proves.** No `v` with `‖v‖₂ < R` satisfies every
//! `F_j(v) ⪰ 0`, where `v` is the variable vector of the blocks as given (for
//! `synthesize`: the LMI's packed variables `(S, G, K, t)` in the balanced
//! coordinates) and `R ≥ FARKAS_RADIUS` is the radius printed. It says nothing
//! about solutions outside that ball; an exact certificate (`r = 0`) would
//! exclude all.
//!
//! # Facial reduction with the LMI's structure
//!
//! If `d` is a recession direction of the blocks (`D_j(d) = Σ_k d_k B_jk ⪰ 0`
//! for every `j`), every exact certificate has `Σ_j ⟨D_j(d), Z_j⟩ = Σ_k d_k r_k
//! = 0`, a sum of non-negative terms: each `Z_j` vanishes on the range of
//! `D_j(d)`. A solver's `Z_j` has small eigenvalues of both signs there, and a
//! projection within its numerical range cannot remove them while staying PSD
//! (`⟨V_jᵀ D_j V_j, I + Δ_j⟩ = 0` with `V_jᵀ D_j V_j ⪰ 0`, `≠ 0` forces `I + Δ_j`
//! singular). [`certify_on_face`] therefore also restricts every block to the
//! null space `N_j` of `Σ_d D_j(d)` ([`face`], [`restrict`]), compresses the
//! solver's dual to `W_j = N_jᵀ Z_j N_j` and projects there ([`certify_in_face`]);
//! the candidate `N_j W'_j N_jᵀ` is [`check`]ed on the original blocks. The
//! directions come exactly from the LMI's structure
//! ([`super::lmi::LmiProblem::recession_directions`]: `t`, and the integrators
//! `S_ζζ = G1^l_ζζ = I`, whose `D_j` have entries 0 and 1), so the face is exact
//! up to rounding; a direction that is not one of these blocks' recession
//! directions is skipped.
//!
//! **Where it reaches (measured).** On the CI generator's models (`nx = 2`),
//! seeds 0–59 (`ETFC_CAMPAIGN_N=60 cargo test --release -p etfc --test it --
//! --ignored campaign::farkas_faces --nocapture`), 17 have a negative
//! max-margin; the face proves 2 of them (seeds 22 and 36: radii 5.2·10⁶ →
//! 6.3·10⁸ and 5.0·10⁶ → 1.9·10⁸), none passed before. On the others the
//! radius stays `3·10² … 10⁷`. Clarabel's auxiliary problem below finds more
//! recession directions there than the structural two (faces of 9 instead of
//! 10 rows per LMI on seed 3 after a second round); presumably the models'
//! zero dynamics (a `G1^l` with `C_y^l G1^l_x = 0` and `A + B_u F`
//! non-expanding on it, not verified), which depend on the model's numbers.
//! Tried and not kept: finding them with Clarabel (the auxiliary problem of
//! facial reduction, `max m` s.t. `Σ_k d_k B_jk ⪰ m·I`, normalized) gives
//! clean spectra (`10⁻²` against `10⁻⁹`) but faces that no longer hold a
//! certificate with `c < 0` (the optimum's `c` in the face was `≥ 0` on seeds
//! 3 and 20 of that list), and solving the dual itself with Clarabel in the
//! structural face (`min c` s.t. the equalities, `W_j ⪰ ε·I`) reached radii
//! `4·10⁴ … 7·10⁶`, below the bar.
//!
//! Before the facial reduction, on the campaign's LMIs with a negative
//! max-margin (`ETFC_CAMPAIGN_N=40 cargo test --release -p etfc --test it --
//! --ignored campaign::farkas_radii --nocapture`) the projection did not
//! pass: within the numerical range the equalities have rank about half the
//! number of variables (e.g. 120 of 146 on seed 3, 122 of 225 on seed 2, for any
//! floor from `10⁻³` to 0), and the residual lies in the directions the range
//! cannot reach (largest on the `ζζ` entries of `S` and every `G1^l`, the
//! integrator directions along which the feasible set at `r = 1` is unbounded);
//! the correction that would remove it leaves the PSD cone (`‖Δ‖ ≈ 4`).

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
/// campaign::farkas_radii --nocapture`), Clarabel's duals do not reach it, not
/// even after [`project`] (module documentation): their blocks have eigenvalues
/// down to `−10⁻⁶` (trace 1), and the PSD part leaves residuals `‖r‖` of
/// `10⁻⁸ … 10⁻²` against `|c|` of `10⁻⁴ … 3`, radii `0.3 … 5·10⁶` (22 of seeds
/// 0–39, none passes; the largest, `5·10⁶` and `1.4·10⁶` on seeds 22 and 20,
/// after projection); tighter
/// Clarabel tolerances end at the same point (`AlmostSolved`). Such a
/// certificate is refused, not counted as a proof. A planted exact certificate
/// with noise `10⁻⁶` (the unit tests) passes after projection.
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
    /// `Some(floor)`: the checked `Z'_j` is the solver's dual [`project`]ed
    /// within its numerical range (eigenvalues above `floor`·the largest);
    /// `None`: the solver's dual as given.
    pub range_floor: Option<f64>,
    /// The number of recession directions whose face the certificate was
    /// restricted to ([`certify_on_face`]; 0: none).
    pub face_directions: usize,
    /// Whether the checked `Z_j` come from [`interior_face_dual`] (an interior
    /// point of the dual's face) rather than the solver's dual optimum.
    pub interior: bool,
}

impl FarkasCheck {
    /// What was checked, in words (for messages).
    pub fn describe(&self) -> String {
        let face = if self.face_directions > 0 {
            format!(
                " on the face of the LMI's {} recession direction(s) (Z_j restricted to the \
                 null space of Σ_k d_k B_jk)",
                self.face_directions
            )
        } else {
            String::new()
        };
        let origin = if self.interior {
            "an interior point of the dual (max δ with Z_j ⪰ δ·I and Σ⟨C_j, Z_j⟩ ≤ m*/2)"
        } else {
            "Z_j as the solver gave them"
        };
        let source = match self.range_floor {
            None => format!("{origin}{face}"),
            Some(f) => format!(
                "{}Z_j{face} projected onto Σ_j⟨B_jk, Z_j⟩ = 0 within the solver's numerical \
                 range (eigenvalues > {f:.0e}·the largest)",
                if self.interior {
                    "from an interior point of the dual (max δ with Z_j ⪰ δ·I, Σ⟨C_j, Z_j⟩ ≤ \
                     m*/2): "
                } else {
                    ""
                }
            ),
        };
        format!(
            "{source}: Σ⟨C_j, Z_j⟩ = {:.3e} ± {:.1e} < 0 with Σ tr Z_j = 1, Z_j ⪰ 0 by \
             eigen-decomposition, residual ‖Σ⟨B_jk, Z_j⟩‖₂ = {:.3e} ± {:.1e}: no solution with \
             ‖v‖₂ < {:.3e} (required {:.1e})",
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
        range_floor: None,
        face_directions: 0,
        interior: false,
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
    let Some(sums) = certificate_sums(blocks, n_vars, duals, trace) else {
        return nothing;
    };
    let CertificateSums {
        c,
        c_abs,
        c_terms,
        r,
        r_abs,
        r_terms,
    } = sums;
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
        range_floor: None,
        face_directions: 0,
        interior: false,
    }
}

/// The sums of [`check`] with their rounding-error inputs: `c = Σ_j ⟨C_j, Z'_j⟩`
/// and `r_k = Σ_j ⟨B_jk, Z'_j⟩` for `Z'_j` the PSD part of `duals[j] / trace`
/// (by eigen-decomposition), each with the sum of its terms' magnitudes and
/// their number. `None` when a term names a variable `≥ n_vars`.
struct CertificateSums {
    c: f64,
    c_abs: f64,
    c_terms: usize,
    r: Vec<f64>,
    r_abs: Vec<f64>,
    r_terms: Vec<usize>,
}

/// See [`CertificateSums`].
fn certificate_sums(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    trace: f64,
) -> Option<CertificateSums> {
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
                    return None;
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
    Some(CertificateSums {
        c,
        c_abs,
        c_terms,
        r,
        r_abs,
        r_terms,
    })
}

/// Thresholds (relative to the largest eigenvalue over all blocks, after
/// `Σ tr Z_j = 1`) that define the numerical range `U_j` of a solver's `Z_j`
/// for [`project`], tried in this order by [`certify`]. Only three: one
/// projection of the campaign's largest LMIs takes up to a few seconds (six
/// floors took 5.8 s on seed 35 and 14.7 s on seed 26 on the loaded 2-core
/// machine, `campaign::farkas_radii`).
pub const RANGE_FLOORS: [f64; 3] = [1e-9, 1e-6, 1e-3];

/// "Project and round" (Peyrl & Parrilo 2008; Löfberg 2009): from a solver's
/// approximate dual `duals` (one symmetric `Z_j` per block), a certificate
/// whose residual `Σ_j ⟨B_jk, Z'_j⟩` is zero up to rounding, or `None` when the
/// projection leaves the PSD cone or the data does not fit.
///
/// Each `Z_j` (normalized to `Σ tr Z_j = 1`) is reduced to its numerical range:
/// the eigenpairs `(μ_i, u_i)` with `μ_i > floor·μ_max` (`μ_max` the largest over
/// all blocks), `V_j = [√μ_i u_i]`, so that `Z_j ≈ V_j V_jᵀ`. The candidate is
/// `Z'_j = V_j (I + Δ_j) V_jᵀ`, with `Δ = (Δ_j)_j` the least-norm (Frobenius)
/// solution of the linear equations
///
/// ```text
/// Σ_j ⟨V_jᵀ B_jk V_j, I + Δ_j⟩ = 0  for every variable k,
/// Σ_j ⟨V_jᵀ C_j V_j, Δ_j⟩ = 0       (c stays what the solver found),
/// ```
///
/// computed from the normal equations with an eigen-decomposition (pseudo-
/// inverse) and two steps of iterative refinement. In these scaled coordinates
/// the solver's point is `Δ = 0`, and `Z'_j ⪰ 0` whenever `I + Δ_j ⪰ 0`
/// (`‖Δ_j‖₂ < 1` suffices): the projection moves the small eigen-directions
/// only a little. `None` when some `I + Δ_j` has an eigenvalue ≤ 0. Nothing
/// here is trusted: [`check`] decides.
pub fn project(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    floor: f64,
) -> Option<Vec<DMatrix<f64>>> {
    if duals.len() != blocks.len()
        || blocks
            .iter()
            .zip(duals)
            .any(|(b, z)| z.shape() != (b.dim(), b.dim()) || z.iter().any(|x| !x.is_finite()))
        || blocks
            .iter()
            .any(|b| b.terms.iter().any(|(k, _)| *k >= n_vars))
    {
        return None;
    }
    let trace: f64 = duals.iter().map(|z| z.trace()).sum();
    if !(trace > 0.0 && trace.is_finite()) {
        return None;
    }
    // (0 × 0 blocks, which a face can leave, get an empty decomposition.)
    let eigs: Vec<_> = duals
        .iter()
        .map(|z| {
            if z.nrows() == 0 {
                nalgebra::SymmetricEigen {
                    eigenvectors: DMatrix::zeros(0, 0),
                    eigenvalues: nalgebra::DVector::zeros(0),
                }
            } else {
                nalgebra::SymmetricEigen::new((z + z.transpose()) * (0.5 / trace))
            }
        })
        .collect();
    let mu_max = eigs
        .iter()
        .flat_map(|e| e.eigenvalues.iter().copied())
        .fold(0.0f64, f64::max);
    if !(mu_max > 0.0) {
        return None;
    }
    // V_j: the scaled range of each block.
    let ranges: Vec<DMatrix<f64>> = eigs
        .iter()
        .map(|e| {
            let keep: Vec<usize> = (0..e.eigenvalues.len())
                .filter(|&i| e.eigenvalues[i] > floor * mu_max && e.eigenvalues[i] > 0.0)
                .collect();
            DMatrix::from_fn(e.eigenvectors.nrows(), keep.len(), |p, a| {
                e.eigenvectors[(p, keep[a])] * e.eigenvalues[keep[a]].sqrt()
            })
        })
        .collect();
    let ws = solve_in_range(blocks, n_vars, &ranges)?;
    Some(
        ranges
            .iter()
            .zip(&ws)
            .zip(blocks)
            .map(|((v, w), b)| {
                if v.ncols() == 0 {
                    DMatrix::zeros(b.dim(), b.dim())
                } else {
                    v * w * v.transpose()
                }
            })
            .collect(),
    )
}

/// The least-norm correction of [`project`] for the scaled ranges `ranges`:
/// the matrices `I + Δ_j`, or `None` when one is not positive definite. Steps:
/// the equations ([`range_equations`]), their least-norm solution
/// ([`least_norm`]), and the corrected blocks ([`corrected`]).
fn solve_in_range(
    blocks: &[AffineLmi],
    n_vars: usize,
    ranges: &[DMatrix<f64>],
) -> Option<Vec<DMatrix<f64>>> {
    // Unknowns: svec(Δ_j) per block (diagonal, then √2-weighted off-diagonal
    // pairs a < b), so that ⟨M, Δ⟩ = Σ_a M_aa δ_aa + Σ_{a<b} √2 M_ab δ_ab.
    let offsets: Vec<usize> = ranges
        .iter()
        .scan(0usize, |acc, v| {
            let o = *acc;
            *acc += v.ncols() * (v.ncols() + 1) / 2;
            Some(o)
        })
        .collect();
    let n_unknowns: usize = ranges.iter().map(|v| v.ncols() * (v.ncols() + 1) / 2).sum();
    if n_unknowns == 0 {
        return None;
    }
    let a = range_equations(blocks, n_vars, ranges, &offsets, n_unknowns);
    // The solver's point Δ = 0 gives the residual A·svec(I); find the
    // least-norm δ with A δ = −(A svec(I)) except in the c row (0).
    let mut ident = nalgebra::DVector::<f64>::zeros(n_unknowns);
    for (v, &off) in ranges.iter().zip(&offsets) {
        let r = v.ncols();
        let mut col = off;
        for i in 0..r {
            ident[col] = 1.0;
            col += r - i;
        }
    }
    let mut target = -(&a * &ident);
    target[n_vars] = 0.0;
    let delta = least_norm(&a, &target)?;
    corrected(ranges, &offsets, &delta)
}

/// The `(n_vars + 1) × n_unknowns` matrix of [`project`]'s equations in the
/// unknowns `svec(Δ_j)` (block `j` from column `offsets[j]`): row `k` holds
/// `V_jᵀ B_jk V_j`, row `n_vars` holds `V_jᵀ C_j V_j`.
fn range_equations(
    blocks: &[AffineLmi],
    n_vars: usize,
    ranges: &[DMatrix<f64>],
    offsets: &[usize],
    n_unknowns: usize,
) -> DMatrix<f64> {
    let rows = n_vars + 1;
    let mut a = DMatrix::<f64>::zeros(rows, n_unknowns);
    let put = |a: &mut DMatrix<f64>, row: usize, off: usize, m: &DMatrix<f64>| {
        let r = m.nrows();
        let mut col = off;
        for i in 0..r {
            for j in i..r {
                let s = if i == j {
                    1.0
                } else {
                    std::f64::consts::SQRT_2
                };
                a[(row, col)] += s * 0.5 * (m[(i, j)] + m[(j, i)]);
                col += 1;
            }
        }
    };
    for ((b, v), &off) in blocks.iter().zip(ranges).zip(offsets) {
        let r = v.ncols();
        if r == 0 {
            continue;
        }
        put(&mut a, n_vars, off, &(v.transpose() * &b.constant * v));
        for (k, entries) in &b.terms {
            let mut m = DMatrix::<f64>::zeros(r, r);
            for &(p, q, x) in entries {
                for i in 0..r {
                    let (vpi, vqi) = (v[(p, i)], v[(q, i)]);
                    for j in 0..r {
                        m[(i, j)] += if p == q {
                            x * vpi * v[(p, j)]
                        } else {
                            x * (vpi * v[(q, j)] + vqi * v[(p, j)])
                        };
                    }
                }
            }
            put(&mut a, *k, off, &m);
        }
    }
    a
}

/// The least-norm `δ` with `A δ = target`, from the normal equations by an
/// eigen-decomposition (pseudo-inverse, eigenvalues below `10⁻¹⁴·rows·λ_max`
/// dropped) and two steps of iterative refinement; `None` when `A` is zero or
/// not finite, or `δ` is not finite.
fn least_norm(a: &DMatrix<f64>, target: &nalgebra::DVector<f64>) -> Option<nalgebra::DVector<f64>> {
    let rows = a.nrows();
    let gram = a * a.transpose();
    let eg = nalgebra::SymmetricEigen::new(gram);
    let lmax = eg.eigenvalues.iter().copied().fold(0.0f64, f64::max);
    if !(lmax > 0.0 && lmax.is_finite()) {
        return None;
    }
    let cut = lmax * 1e-14 * rows as f64;
    let pinv = |rhs: &nalgebra::DVector<f64>| -> nalgebra::DVector<f64> {
        let mut y = eg.eigenvectors.transpose() * rhs;
        for (yi, &l) in y.iter_mut().zip(eg.eigenvalues.iter()) {
            *yi = if l > cut { *yi / l } else { 0.0 };
        }
        a.transpose() * (&eg.eigenvectors * y)
    };
    let mut delta = pinv(target);
    for _ in 0..2 {
        let res = target - a * &delta;
        delta += pinv(&res);
    }
    if delta.iter().any(|x| !x.is_finite()) {
        return None;
    }
    Some(delta)
}

/// The blocks `I + Δ_j` of the correction `delta` (block `j`'s `svec` from
/// `offsets[j]`), or `None` when one is not positive definite.
fn corrected(
    ranges: &[DMatrix<f64>],
    offsets: &[usize],
    delta: &nalgebra::DVector<f64>,
) -> Option<Vec<DMatrix<f64>>> {
    let mut out = Vec::with_capacity(ranges.len());
    for (v, &off) in ranges.iter().zip(offsets) {
        let r = v.ncols();
        let mut w = DMatrix::<f64>::identity(r, r);
        let mut col = off;
        for i in 0..r {
            for j in i..r {
                if i == j {
                    w[(i, i)] += delta[col];
                } else {
                    let x = delta[col] * std::f64::consts::FRAC_1_SQRT_2;
                    w[(i, j)] += x;
                    w[(j, i)] += x;
                }
                col += 1;
            }
        }
        if r > 0 {
            let lmin = nalgebra::SymmetricEigen::new(w.clone())
                .eigenvalues
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
            if !(lmin > 0.0) {
                return None;
            }
        }
        out.push(w);
    }
    Some(out)
}

/// The certificate check of `duals` as given, and if that does not pass, of
/// its [`project`]ions for each of [`RANGE_FLOORS`]: the first that passes, or
/// the one with the largest radius (with the floor used, `None` for the
/// solver's dual as given, in [`FarkasCheck::range_floor`]).
pub fn certify(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    scale: f64,
) -> FarkasCheck {
    let mut best = check(blocks, n_vars, duals, scale);
    if best.passed {
        return best;
    }
    for floor in RANGE_FLOORS {
        if let Some(z) = project(blocks, n_vars, duals, floor) {
            let c = FarkasCheck {
                range_floor: Some(floor),
                ..check(blocks, n_vars, &z, scale)
            };
            if c.passed || c.radius > best.radius {
                best = c;
            }
            if c.passed {
                break;
            }
        }
    }
    best
}

/// `Σ_k d_k B_jk` for every block `j`: the change of `F_j` along the
/// direction `d` of the variables (`None` when `d` has the wrong length).
pub fn along(blocks: &[AffineLmi], n_vars: usize, d: &[f64]) -> Option<Vec<DMatrix<f64>>> {
    if d.len() != n_vars {
        return None;
    }
    let mut out = Vec::with_capacity(blocks.len());
    for b in blocks {
        let m = b.dim();
        let mut f = DMatrix::<f64>::zeros(m, m);
        for (k, entries) in &b.terms {
            let x = *d.get(*k)?;
            if x == 0.0 {
                continue;
            }
            for &(p, q, val) in entries {
                f[(p, q)] += x * val;
                if p != q {
                    f[(q, p)] += x * val;
                }
            }
        }
        out.push(f);
    }
    Some(out)
}

/// A face of the dual cone from recession directions: for every block `j`, an
/// orthonormal basis `N_j` (columns) of the null space of `Σ_d D_j(d)`, where
/// `D_j(d) = Σ_k d_k B_jk` ([`along`]) for each direction `d` of `directions`
/// that is one (every `D_j(d) ⪰ 0` up to rounding; the others are skipped).
///
/// Why: if `d` is a recession direction, every exact certificate has
/// `0 = Σ_k d_k r_k = Σ_j ⟨D_j(d), Z_j⟩`, a sum of non-negative terms, so each
/// `Z_j` vanishes on the range of `D_j(d)`: `Z_j = N_j W_j N_jᵀ`. A solver's `Z_j`
/// has small eigenvalues of both signs there, which no projection within its
/// numerical range can remove while staying PSD (module documentation).
/// Returns the bases and the number of directions used.
pub fn face(
    blocks: &[AffineLmi],
    n_vars: usize,
    directions: &[Vec<f64>],
    tol: f64,
) -> (Vec<DMatrix<f64>>, usize) {
    let mut sum: Vec<DMatrix<f64>> = blocks
        .iter()
        .map(|b| DMatrix::zeros(b.dim(), b.dim()))
        .collect();
    let mut used = 0;
    for d in directions {
        let Some(ds) = along(blocks, n_vars, d) else {
            continue;
        };
        let norm = ds.iter().map(|m| m.norm_squared()).sum::<f64>().sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            continue;
        }
        let psd = ds.iter().all(|m| {
            m.nrows() == 0
                || nalgebra::SymmetricEigen::new(m.clone())
                    .eigenvalues
                    .iter()
                    .all(|&l| l >= -tol * norm)
        });
        if !psd {
            continue;
        }
        for (s, m) in sum.iter_mut().zip(&ds) {
            *s += m / norm;
        }
        used += 1;
    }
    let bases = sum
        .into_iter()
        .map(|m| {
            let dim = m.nrows();
            if used == 0 || dim == 0 {
                return DMatrix::identity(dim, dim);
            }
            let e = nalgebra::SymmetricEigen::new(m);
            let keep: Vec<usize> = (0..dim).filter(|&i| e.eigenvalues[i] <= tol).collect();
            DMatrix::from_fn(dim, keep.len(), |p, a| e.eigenvectors[(p, keep[a])])
        })
        .collect();
    (bases, used)
}

/// The blocks restricted to a face: `N_jᵀ F_j(v) N_j` for the bases of [`face`].
pub fn restrict(blocks: &[AffineLmi], bases: &[DMatrix<f64>]) -> Vec<AffineLmi> {
    blocks
        .iter()
        .zip(bases)
        .map(|(b, n)| {
            let r = n.ncols();
            let constant = n.transpose() * &b.constant * n;
            let terms = b
                .terms
                .iter()
                .map(|(k, entries)| {
                    let mut m = DMatrix::<f64>::zeros(r, r);
                    for &(p, q, x) in entries {
                        for i in 0..r {
                            let (npi, nqi) = (n[(p, i)], n[(q, i)]);
                            for j in 0..=i {
                                m[(i, j)] += if p == q {
                                    x * npi * n[(p, j)]
                                } else {
                                    x * (npi * n[(q, j)] + nqi * n[(p, j)])
                                };
                            }
                        }
                    }
                    let mut e = Vec::new();
                    for j in 0..r {
                        for i in j..r {
                            if m[(i, j)] != 0.0 {
                                e.push((i, j, m[(i, j)]));
                            }
                        }
                    }
                    (*k, e)
                })
                .filter(|(_, e)| !e.is_empty())
                .collect();
            AffineLmi { constant, terms }
        })
        .collect()
}

/// [`certify`] within a face given by its `bases` (from [`face`]): the solver's `Z_j` compressed to `W_j = N_jᵀ Z_j
/// N_j`, [`project`]ed on the restricted blocks for each of [`RANGE_FLOORS`],
/// lifted back to `N_j W'_j N_jᵀ` and [`check`]ed on the original blocks. The
/// first that passes, or the largest radius.
pub fn certify_in_face(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    bases: &[DMatrix<f64>],
    scale: f64,
) -> FarkasCheck {
    let floors: Vec<f64> = std::iter::once(1e-12).chain(RANGE_FLOORS).collect();
    certify_in_face_floors(blocks, n_vars, duals, bases, scale, &floors)
}

/// [`certify_in_face`] with the projection's range floors `floors`.
fn certify_in_face_floors(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    bases: &[DMatrix<f64>],
    scale: f64,
    floors: &[f64],
) -> FarkasCheck {
    let mut best = check(blocks, n_vars, &[], scale);
    if duals.len() != blocks.len()
        || bases.len() != blocks.len()
        || duals
            .iter()
            .zip(bases)
            .any(|(z, n)| z.nrows() != n.nrows() || z.ncols() != n.nrows())
    {
        return best;
    }
    let reduced = restrict(blocks, bases);
    let w: Vec<DMatrix<f64>> = duals
        .iter()
        .zip(bases)
        .map(|(z, n)| n.transpose() * z * n)
        .collect();
    let lift = |ws: &[DMatrix<f64>]| -> Vec<DMatrix<f64>> {
        ws.iter()
            .zip(bases)
            .map(|(w, n)| n * w * n.transpose())
            .collect()
    };
    let c = check(blocks, n_vars, &lift(&w), scale);
    if c.passed || c.radius > best.radius {
        best = c;
    }
    for &floor in floors {
        if best.passed {
            break;
        }
        if let Some(wp) = project(&reduced, n_vars, &w, floor) {
            let c = FarkasCheck {
                range_floor: Some(floor),
                ..check(blocks, n_vars, &lift(&wp), scale)
            };
            if c.passed || c.radius > best.radius {
                best = c;
            }
        }
    }
    best
}

/// [`certify`], and if that does not pass, [`certify_in_face`] on the face of
/// `directions` ([`face`], with the rounding tolerance [`FACE_TOL`]): the
/// first check that passes, or the one with the largest radius.
/// [`FarkasCheck::face_directions`] says whether (and with how many
/// directions) the face was used.
pub fn certify_on_face(
    blocks: &[AffineLmi],
    n_vars: usize,
    duals: &[DMatrix<f64>],
    directions: &[Vec<f64>],
    scale: f64,
) -> FarkasCheck {
    let best = certify(blocks, n_vars, duals, scale);
    if best.passed || directions.is_empty() {
        return best;
    }
    let (bases, used) = face(blocks, n_vars, directions, FACE_TOL);
    if used == 0 {
        return best;
    }
    let c = FarkasCheck {
        face_directions: used,
        ..certify_in_face(blocks, n_vars, duals, &bases, scale)
    };
    if c.passed || c.radius > best.radius {
        c
    } else {
        best
    }
}

/// The tolerance of [`face`] for the structural directions of
/// [`super::lmi::LmiProblem::recession_directions`]: their `D_j(d)` have
/// entries 0, 1 (and sums of them), so their eigenvalues are exact up to
/// rounding.
pub const FACE_TOL: f64 = 1e-10;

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
    Some(certify(blocks, n_vars, &duals, 1.0))
}

/// [`from_max_margin`] with the facial reduction of [`certify_on_face`] by
/// `directions` (the LMI's recession directions).
pub fn from_max_margin_on_face(
    blocks: &[AffineLmi],
    n_vars: usize,
    out: &ConicOutcome,
    directions: &[Vec<f64>],
) -> Option<FarkasCheck> {
    from_max_margin_with(blocks, n_vars, out, directions, true)
}

/// [`from_max_margin_on_face`], with the interior certificate
/// ([`interior_face_dual`], one more Clarabel solve of about the size of the
/// max-margin one) only when `interior`.
pub fn from_max_margin_with(
    blocks: &[AffineLmi],
    n_vars: usize,
    out: &ConicOutcome,
    directions: &[Vec<f64>],
    interior: bool,
) -> Option<FarkasCheck> {
    let budget = if interior { f64::INFINITY } else { 0.0 };
    from_max_margin_within(blocks, n_vars, out, directions, budget).0
}

/// [`from_max_margin_with`] with the interior solve held to the work
/// `budget` (units of [`conic::kkt_work`]; `0`: no interior solve): at most
/// [`INTERIOR_MAX_ITERATIONS`] iterations and at most those whose
/// [`InteriorDual::work_per_iteration`] fit in `budget`, none when not one
/// does. Returns the check and what the interior solve did (None: not run).
pub fn from_max_margin_within(
    blocks: &[AffineLmi],
    n_vars: usize,
    out: &ConicOutcome,
    directions: &[Vec<f64>],
    budget: f64,
) -> (Option<FarkasCheck>, Option<InteriorDual>) {
    if !(out.infeasible || (out.solved && out.margin_value < 0.0)) {
        return (None, None);
    }
    let p = max_margin_problem(blocks, n_vars);
    let duals = block_duals(&p, out);
    if duals.len() != blocks.len() {
        return (None, None);
    }
    let best = certify_on_face(blocks, n_vars, &duals, directions, 1.0);
    if best.passed || !(budget > 0.0) || !(out.solved && out.margin_value < 0.0) {
        return (Some(best), None);
    }
    // An interior certificate on the structural face, projected and checked.
    let (bases, used) = face(blocks, n_vars, directions, FACE_TOL);
    let solve = interior_face_dual_within(blocks, n_vars, &bases, 0.5 * out.margin_value, budget);
    let Some(z) = solve.duals.as_ref() else {
        return (Some(best), Some(solve));
    };
    let c = FarkasCheck {
        face_directions: used,
        interior: true,
        // Full rank on the face (W_j ⪰ δ·I): one projection, on all of it.
        ..certify_in_face_floors(blocks, n_vars, z, &bases, 1.0, &[1e-12])
    };
    let chosen = if c.passed || c.radius > best.radius {
        c
    } else {
        best
    };
    (Some(chosen), Some(solve))
}

/// What the interior solve of [`interior_face_dual_within`] did.
#[derive(Debug, Clone)]
pub struct InteriorDual {
    /// The certificate `Z_j` (None: not solved with `δ > 0`, or not started).
    pub duals: Option<Vec<DMatrix<f64>>>,
    /// Clarabel's status (None: not started, the budget fits no iteration).
    pub status: Option<clarabel::solver::SolverStatus>,
    /// Clarabel's interior-point iterations.
    pub iterations: u32,
    /// The work of one iteration, `2·(Σ_j d_j² + n_eq²)·10⁻⁶` with `d_j` the
    /// svec length of the face-restricted block `j` and `n_eq` the equality
    /// rows: the dense blocks of its KKT system, as [`conic::kkt_work`] counts
    /// them for the primal, twice (its equality rows couple every block: an
    /// iteration took 1.8–1.9 times the primal max-margin one on CI seeds 39
    /// and 96).
    pub work_per_iteration: f64,
    /// Wall time of the solve, seconds (for the trace; nothing depends on it).
    pub seconds: f64,
}

/// Clarabel's iteration limit for [`interior_face_dual`]: where an interior
/// point exists it converges in a few dozen iterations; where the best `δ` is
/// 0 (a face that is not the minimal one) it would run on to the default limit,
/// which on the largest CI models took most of a minute.
pub const INTERIOR_MAX_ITERATIONS: u32 = 60;

/// An interior certificate on the face of `bases` ([`face`]): `Z_j = N_j W_j
/// N_jᵀ` with the `W_j` of Clarabel's solve of
///
/// ```text
/// max δ  s.t.  W_j ⪰ δ·I,  Σ_j ⟨N_jᵀ B_jk N_j, W_j⟩ = 0 (every k),
///              Σ_j tr W_j = 1,  Σ_j ⟨N_jᵀ C_j N_j, W_j⟩ ≤ c_target,  δ ≤ 1,
/// ```
///
/// or `None` when Clarabel does not solve it with `δ > 0`. A solver's dual
/// optimum lies on the boundary of the cone (complementarity), so its small
/// eigenvalues have both signs and a projection onto the equalities leaves it
/// (module documentation); a point with `W_j ⪰ δ·I`, `δ` well above the
/// solver's residual, survives the projection of [`certify_in_face`] with every
/// eigenvalue positive, and the check then sees a residual of rounding size.
/// Such a point exists when `c_target` lies above the optimal `c` (e.g. half
/// the negative max-margin) and the face is the minimal one. Nothing here is
/// trusted: [`check`] decides.
pub fn interior_face_dual(
    blocks: &[AffineLmi],
    n_vars: usize,
    bases: &[DMatrix<f64>],
    c_target: f64,
) -> Option<Vec<DMatrix<f64>>> {
    interior_face_dual_within(blocks, n_vars, bases, c_target, f64::INFINITY).duals
}

/// [`interior_face_dual`] within the work `budget` (units of
/// [`conic::kkt_work`]; see [`from_max_margin_within`]).
///
/// Size: over 80 lines: one Clarabel problem assembled in place, its three
/// kinds of rows (equalities, the two bounds, the PSD cones) written in
/// Clarabel's row order into the same columns with the same svec offsets, then
/// its budget; split, each part would take all of them as arguments.
pub fn interior_face_dual_within(
    blocks: &[AffineLmi],
    n_vars: usize,
    bases: &[DMatrix<f64>],
    c_target: f64,
    budget: f64,
) -> InteriorDual {
    use clarabel::solver::SupportedConeT;
    let mut report = InteriorDual {
        duals: None,
        status: None,
        iterations: 0,
        work_per_iteration: 0.0,
        seconds: 0.0,
    };
    if bases.len() != blocks.len() || !(c_target.is_finite()) {
        return report;
    }
    let reduced = restrict(blocks, bases);
    let dims: Vec<usize> = reduced.iter().map(|b| b.dim()).collect();
    let mut offsets = Vec::with_capacity(dims.len());
    let mut nw = 0;
    for &p in &dims {
        offsets.push(nw);
        nw += p * (p + 1) / 2;
    }
    let delta = nw;
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nw + 1];
    let mut b = Vec::new();
    let svec_coef = |i: usize, j: usize| {
        if i == j {
            1.0
        } else {
            std::f64::consts::SQRT_2
        }
    };
    // Zero cone: Σ_j ⟨B̃_jk, W_j⟩ = 0 for every variable that appears, Σ tr W = 1.
    let mut row_of = vec![usize::MAX; n_vars];
    let mut rows = 0;
    for (blk, &off) in reduced.iter().zip(&offsets) {
        for (k, entries) in &blk.terms {
            if *k >= n_vars {
                return report;
            }
            if row_of[*k] == usize::MAX {
                row_of[*k] = rows;
                rows += 1;
            }
            for &(i, j, x) in entries {
                // (i, j) lower, i ≥ j: svec entry (j, i) of the upper triangle.
                cols[off + conic::svec_index(j, i)].push((row_of[*k], svec_coef(i, j) * x));
            }
        }
    }
    b.resize(rows, 0.0);
    for (&p, &off) in dims.iter().zip(&offsets) {
        for i in 0..p {
            cols[off + conic::svec_index(i, i)].push((rows, 1.0));
        }
    }
    b.push(1.0);
    rows += 1;
    let n_zero = rows;
    // Non-negative cone: c_target − Σ_j ⟨C̃_j, W_j⟩ ≥ 0 and 1 − δ ≥ 0.
    for (blk, &off) in reduced.iter().zip(&offsets) {
        let p = blk.dim();
        for j in 0..p {
            for i in 0..=j {
                let x = blk.constant[(i, j)];
                if x != 0.0 {
                    cols[off + conic::svec_index(i, j)].push((rows, svec_coef(i, j) * x));
                }
            }
        }
    }
    b.push(c_target);
    cols[delta].push((rows + 1, 1.0));
    b.push(1.0);
    rows += 2;
    let mut cones = vec![
        SupportedConeT::ZeroConeT(n_zero),
        SupportedConeT::NonnegativeConeT(2),
    ];
    // PSD cones: svec(W_j) − δ·svec(I).
    for (&p, &off) in dims.iter().zip(&offsets) {
        if p == 0 {
            continue;
        }
        for j in 0..p {
            for i in 0..=j {
                let e = conic::svec_index(i, j);
                cols[off + e].push((rows + e, -1.0));
                if i == j {
                    cols[delta].push((rows + e, 1.0));
                }
            }
        }
        b.extend(std::iter::repeat_n(0.0, p * (p + 1) / 2));
        rows += p * (p + 1) / 2;
        cones.push(SupportedConeT::PSDTriangleConeT(p));
    }
    let mut q = vec![0.0; nw + 1];
    q[delta] = -1.0;
    let square = |d: usize| (d as f64).powi(2);
    report.work_per_iteration =
        2.0 * (dims.iter().map(|&p| square(p * (p + 1) / 2)).sum::<f64>() + square(n_zero)) * 1e-6;
    let fit = (budget / report.work_per_iteration).floor();
    let max_iter = if fit < f64::from(INTERIOR_MAX_ITERATIONS) {
        fit as u32
    } else {
        INTERIOR_MAX_ITERATIONS
    };
    if max_iter == 0 {
        return report;
    }
    let started = std::time::Instant::now();
    let solve = conic::solve_raw(conic::RawConic { q, cols, b, cones }, max_iter);
    report.seconds = started.elapsed().as_secs_f64();
    let Ok((status, x, iterations)) = solve else {
        return report;
    };
    report.status = Some(status);
    report.iterations = iterations;
    let solved = matches!(
        status,
        clarabel::solver::SolverStatus::Solved | clarabel::solver::SolverStatus::AlmostSolved
    );
    if !solved || !(x[delta] > 0.0) || x.iter().any(|v| !v.is_finite()) {
        return report;
    }
    report.duals = Some(
        dims.iter()
            .zip(&offsets)
            .zip(bases)
            .map(|((&p, &off), n)| {
                let w = conic::smat(&x[off..off + p * (p + 1) / 2], p);
                n * w * n.transpose()
            })
            .collect(),
    );
    report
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

    /// A deterministic generator in `[−1, 1)` (the test's own).
    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
        fn sym(&mut self, m: usize) -> DMatrix<f64> {
            let a = DMatrix::from_fn(m, m, |_, _| self.next());
            (&a + a.transpose()) * 0.5
        }
    }

    fn to_entries(m: &DMatrix<f64>) -> Vec<(usize, usize, f64)> {
        let mut e = Vec::new();
        for c in 0..m.ncols() {
            for r in c..m.nrows() {
                e.push((r, c, m[(r, c)]));
            }
        }
        e
    }

    /// Blocks of sizes 4, 3, 5 in 6 variables with a planted exact Farkas
    /// certificate `Z*` (rank 3, 2, 3): every `B_jk` is made orthogonal to
    /// `Z*` and `Σ⟨C_j, Z*_j⟩ = −1`, so `Σ⟨F_j(v), Z*_j⟩ = −1` for every `v`
    /// (infeasible). With `feasible`, `C_j = I − Σ_k v0_k B_jk` instead, so
    /// that `F_j(v0) = I`. Returns the blocks and `Z*`.
    fn planted(feasible: bool) -> (Vec<AffineLmi>, Vec<DMatrix<f64>>) {
        let mut g = Lcg(18);
        let (dims, ranks, n) = ([4usize, 3, 5], [3usize, 2, 3], 6usize);
        let zs: Vec<DMatrix<f64>> = dims
            .iter()
            .zip(ranks)
            .map(|(&m, r)| {
                let u = DMatrix::from_fn(m, r, |_, _| g.next());
                &u * u.transpose()
            })
            .collect();
        let zz: f64 = zs.iter().map(|z| z.norm_squared()).sum();
        let mut b: Vec<Vec<DMatrix<f64>>> = dims
            .iter()
            .map(|&m| (0..n).map(|_| g.sym(m)).collect())
            .collect();
        for k in 0..n {
            let alpha = b.iter().zip(&zs).map(|(bj, z)| bj[k].dot(z)).sum::<f64>() / zz;
            for (bj, z) in b.iter_mut().zip(&zs) {
                bj[k] -= z * alpha;
            }
        }
        let v0: Vec<f64> = (0..n).map(|_| g.next()).collect();
        let mut cs: Vec<DMatrix<f64>> = dims.iter().map(|&m| g.sym(m)).collect();
        if feasible {
            for (c, bj) in cs.iter_mut().zip(&b) {
                *c = DMatrix::identity(c.nrows(), c.nrows());
                for (k, bk) in bj.iter().enumerate() {
                    *c -= bk * v0[k];
                }
            }
        } else {
            let beta: f64 = cs.iter().zip(&zs).map(|(c, z)| c.dot(z)).sum();
            for (c, z) in cs.iter_mut().zip(&zs) {
                *c -= z * ((beta + 1.0) / zz);
            }
        }
        let blocks = cs
            .into_iter()
            .zip(&b)
            .map(|(constant, bj)| AffineLmi {
                constant,
                terms: bj
                    .iter()
                    .enumerate()
                    .map(|(k, m)| (k, to_entries(m)))
                    .collect(),
            })
            .collect();
        (blocks, zs)
    }

    /// `Z*` plus symmetric noise of size `eps` (full rank: the null directions
    /// get eigenvalues of both signs, as a solver's dual has).
    fn noisy(zs: &[DMatrix<f64>], eps: f64) -> Vec<DMatrix<f64>> {
        let mut g = Lcg(7);
        zs.iter().map(|z| z + g.sym(z.nrows()) * eps).collect()
    }

    #[test]
    fn projection_repairs_an_inexact_certificate() {
        let (blocks, zs) = planted(false);
        // The planted certificate itself passes (residual at rounding level).
        assert!(check(&blocks, 6, &zs, 1.0).passed);
        let z = noisy(&zs, 1e-6);
        let raw = check(&blocks, 6, &z, 1.0);
        assert!(!raw.passed && raw.radius > 0.0, "{raw:?}");
        let fixed = certify(&blocks, 6, &z, 1.0);
        assert!(fixed.passed, "{fixed:?}");
        assert!(fixed.range_floor.is_some(), "{fixed:?}");
        assert!(fixed.dual_value < 0.0 && fixed.radius > 1e3 * raw.radius);
        assert!(
            fixed.describe().contains("projected"),
            "{}",
            fixed.describe()
        );
    }

    #[test]
    fn corrupted_projection_is_refused() {
        let (blocks, zs) = planted(false);
        let z = noisy(&zs, 1e-6);
        let floor = certify(&blocks, 6, &z, 1.0)
            .range_floor
            .expect("a projection");
        let good = project(&blocks, 6, &z, floor).expect("PSD");
        assert!(check(&blocks, 6, &good, 1.0).passed);
        // A sign: the negated block is dropped by the eigen-decomposition.
        let mut bad = good.clone();
        bad[1] = -&bad[1];
        assert!(!check(&blocks, 6, &bad, 1.0).passed);
        // A block removed.
        let mut bad = good.clone();
        bad[2].fill(0.0);
        assert!(!check(&blocks, 6, &bad, 1.0).passed);
        // One entry moved by 1e−6 (relative to trace 1).
        let mut bad = good.clone();
        bad[0][(1, 0)] += 1e-6;
        bad[0][(0, 1)] += 1e-6;
        assert!(!check(&blocks, 6, &bad, 1.0).passed);
        // Blocks in the wrong order (sizes 4, 3, 5 do not fit).
        let swapped = vec![good[1].clone(), good[0].clone(), good[2].clone()];
        assert!(!check(&blocks, 6, &swapped, 1.0).passed);
        assert!(project(&blocks, 6, &swapped, floor).is_none());
    }

    #[test]
    fn feasible_planted_lmi_has_no_certificate() {
        let (blocks, zs) = planted(true);
        // F_j(v0) = I: no certificate can pass, projected or not.
        for z in [zs.clone(), noisy(&zs, 1e-6), noisy(&zs, 1e-2)] {
            let c = certify(&blocks, 6, &z, 1.0);
            assert!(!c.passed, "{c:?}");
        }
        let out = conic::solve(&max_margin_problem(&blocks, 6)).unwrap();
        assert!(out.solved && out.margin_value > 0.0, "{}", out.status);
        assert!(from_max_margin(&blocks, 6, &out).is_none());
        let duals = block_duals(&max_margin_problem(&blocks, 6), &out);
        assert!(!certify(&blocks, 6, &duals, 1.0).passed);
    }

    #[test]
    fn clarabel_dual_of_a_planted_infeasible_lmi_passes() {
        let (blocks, _) = planted(false);
        let out = conic::solve(&max_margin_problem(&blocks, 6)).unwrap();
        let c = from_max_margin(&blocks, 6, &out).expect("a certificate");
        assert!(c.passed, "{c:?}");
    }

    /// [`planted`] with a seventh variable whose `B_j = u_j u_jᵀ`, `u_j` in the
    /// null space of `Z*_j`: a recession direction (every `D_j ⪰ 0`) that the
    /// exact certificate is orthogonal to.
    fn planted_with_recession() -> (Vec<AffineLmi>, Vec<DMatrix<f64>>, Vec<f64>) {
        let (mut blocks, zs) = planted(false);
        for (b, z) in blocks.iter_mut().zip(&zs) {
            let e = nalgebra::SymmetricEigen::new(z.clone());
            let i = (0..z.nrows())
                .min_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]))
                .unwrap();
            let u = e.eigenvectors.column(i).into_owned();
            b.terms.push((6, to_entries(&(&u * u.transpose()))));
        }
        let mut d = vec![0.0; 7];
        d[6] = 1.0;
        (blocks, zs, d)
    }

    #[test]
    fn face_of_a_recession_direction_holds_the_certificate() {
        let (blocks, zs, d) = planted_with_recession();
        // The direction is one (used), and the planted certificate lies on its face.
        let (bases, used) = face(&blocks, 7, std::slice::from_ref(&d), FACE_TOL);
        assert_eq!(used, 1);
        assert!(bases
            .iter()
            .zip(&blocks)
            .all(|(n, b)| n.ncols() == b.dim() - 1));
        assert!(check(&blocks, 7, &zs, 1.0).passed);
        // A noisy dual (mass of both signs on the direction's range) passes
        // within the face, lifted and checked on the original blocks.
        let z = noisy(&zs, 1e-6);
        let c = certify_on_face(&blocks, 7, &z, std::slice::from_ref(&d), 1.0);
        assert!(c.passed, "{c:?}");
        assert!(c.describe().contains("face") == (c.face_directions > 0));
        // A direction that is not a recession direction (an indefinite D_j) is
        // skipped: no face.
        let mut bad = vec![0.0; 7];
        bad[0] = 1.0;
        let (_, used) = face(&blocks, 7, &[bad], FACE_TOL);
        assert_eq!(used, 0);
        // A feasible LMI gets no certificate with the face either.
        let (fblocks, fz) = planted(true);
        let mut e = vec![0.0; 6];
        e[5] = 1.0;
        for z in [fz.clone(), noisy(&fz, 1e-6)] {
            assert!(!certify_on_face(&fblocks, 6, &z, std::slice::from_ref(&e), 1.0).passed);
        }
    }

    #[test]
    fn clarabel_dual_of_an_infeasible_pair_passes() {
        let blocks = pair();
        let out = conic::solve(&max_margin_problem(&blocks, 1)).unwrap();
        let c = from_max_margin(&blocks, 1, &out).expect("a certificate");
        assert!(c.passed, "{c:?}");
    }
}
