//! The independent check of a synthesis answer (docs/method.md §4, "After solving").
//!
//! Everything is recomputed in f64 from the returned `(S, G, K, t)` and gains,
//! without the solver: each LMI's smallest eigenvalue (raw, and after a
//! unit-diagonal Jacobi scaling `D^{-1/2} F D^{-1/2}`, which is what certifies
//! positivity when raw entries span many decades), `S`'s smallest eigenvalue, the
//! spectral radius of every closed loop `A_OL + B_F [F^l 0]` (λ2, λN, every
//! vertex), and the agreement mode `ρ(A^l + B_u^l F_x^l)`, which the LMI does not
//! constrain.
//!
//! When the problem has agreement LMIs (`stabilize_agreement`, beyond the paper;
//! [`super::solver::lmi`]), the agreement mode is required, not only reported: every
//! agreement LMI's smallest Jacobi-scaled eigenvalue, from the returned `Q`, must
//! exceed [`CERT_TOL`] ([`check_with_q`]), and `ρ(A^i + B_u^i F_x^j) < 1` for every
//! vertex pair of the LMIs.

use super::lmi::{Certificate, LmiProblem};
use crate::gains::Gains;
use crate::model::LpvModel;
use nalgebra::DMatrix;
use serde::Serialize;

/// Smallest Jacobi-scaled eigenvalue an LMI must have to count as certified
/// (the scaled matrix is congruent to the LMI, so its positivity is the LMI's;
/// the raw smallest eigenvalue is reported, not required: at extreme model
/// scales its rounding error exceeds it).
///
/// After scaling, the matrix has a unit diagonal and its entries are O(1); f64
/// rounding in assembling and decomposing it is ~1e−14, so 1e−10 leaves four
/// decades of headroom.
pub const CERT_TOL: f64 = 1e-10;

/// Check of one LMI.
#[derive(Debug, Clone, Serialize)]
pub struct LmiCheck {
    /// Vertex (1-based, as in files) of the model matrices.
    pub vertex: usize,
    /// Vertex (1-based) of the gains, when it differs from `vertex` (a cross
    /// pair: `B_u` varies, [`LmiProblem::new`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain_vertex: Option<usize>,
    /// Laplacian eigenvalue of this LMI.
    pub lambda: f64,
    /// Smallest eigenvalue of the LMI as assembled.
    pub min_eigenvalue: f64,
    /// Smallest eigenvalue after unit-diagonal scaling.
    pub min_scaled_eigenvalue: f64,
}

/// Check of one agreement LMI (beyond the paper).
#[derive(Debug, Clone, Serialize)]
pub struct AgreementLmiCheck {
    /// Vertex `i` of the model matrices (1-based).
    pub model_vertex: usize,
    /// Vertex `j` of the gains (1-based).
    pub gain_vertex: usize,
    /// Smallest eigenvalue of the LMI as assembled.
    pub min_eigenvalue: f64,
    /// Smallest eigenvalue after unit-diagonal scaling.
    pub min_scaled_eigenvalue: f64,
}

/// Closed-loop spectral radius at one vertex and `λ`.
#[derive(Debug, Clone, Serialize)]
pub struct LoopCheck {
    /// Vertex (1-based).
    pub vertex: usize,
    /// Vertex (1-based) of the gains, when it differs from `vertex`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain_vertex: Option<usize>,
    /// Laplacian eigenvalue (0 for the agreement mode).
    pub lambda: f64,
    /// Spectral radius.
    pub spectral_radius: f64,
}

/// Everything the check measured.
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    /// Per LMI.
    pub lmis: Vec<LmiCheck>,
    /// Smallest raw eigenvalue over all LMIs.
    pub min_lmi_eigenvalue: f64,
    /// Smallest scaled eigenvalue over all LMIs.
    pub min_lmi_scaled_eigenvalue: f64,
    /// Smallest eigenvalue of `S`.
    pub s_min_eigenvalue: f64,
    /// Per vertex and λ ∈ {λ2, λN}.
    pub loops: Vec<LoopCheck>,
    /// Largest closed-loop spectral radius.
    pub spectral_radius: f64,
    /// `ρ(A^l + B_u^l F_x^l)` per vertex (the agreement mode, λ1 = 0).
    pub agreement: Vec<LoopCheck>,
    /// Largest agreement-mode spectral radius.
    pub agreement_radius: f64,
    /// Per agreement LMI (empty unless `stabilize_agreement` and `Q` was given).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub agreement_lmis: Vec<AgreementLmiCheck>,
    /// Smallest scaled eigenvalue over the agreement LMIs (None if none was checked).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_agreement_lmi_scaled_eigenvalue: Option<f64>,
    /// Whether every item passed.
    pub passed: bool,
    /// What failed, in words.
    pub failures: Vec<String>,
    /// What deserves attention without failing.
    pub warnings: Vec<String>,
}

/// Smallest eigenvalue of a symmetric matrix (raw) and of its Jacobi scaling.
pub fn min_eigenvalues(f: &DMatrix<f64>) -> (f64, f64) {
    let raw = f.clone().symmetric_eigenvalues().min();
    let n = f.nrows();
    let d: Vec<f64> = (0..n).map(|i| f[(i, i)]).collect();
    if d.iter().any(|&x| !(x > 0.0)) {
        // A non-positive diagonal entry already proves indefiniteness.
        return (
            raw,
            d.iter().copied().fold(f64::INFINITY, f64::min).min(raw),
        );
    }
    let mut s = f.clone();
    for i in 0..n {
        for j in 0..n {
            s[(i, j)] /= (d[i] * d[j]).sqrt();
        }
    }
    (raw, s.symmetric_eigenvalues().min())
}

/// Deflation tolerances of the Schur iteration in [`spectral_radius`], tried in
/// turn: nalgebra's test `|h_{i+1,i}| ≤ ε·(|h_ii| + |h_{i+1,i+1}|)` with
/// `ε = f64::EPSILON` can stay unmet by rounding alone (closed loops with
/// `nx = nu = ny = 3` did, and were reported as "spectral radius NaN"); a
/// looser `ε` perturbs the eigenvalues by about `ε·‖A‖`.
pub const SCHUR_TOLERANCES: [f64; 3] = [f64::EPSILON, 1e3 * f64::EPSILON, 1e6 * f64::EPSILON];

/// Spectral radius of a square matrix (NaN for non-finite entries, or if the
/// Schur iteration converges at none of [`SCHUR_TOLERANCES`] within its cap,
/// which every caller treats as a failure).
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    if a.iter().any(|v| !v.is_finite()) {
        return f64::NAN;
    }
    for eps in SCHUR_TOLERANCES {
        if let Some(s) = nalgebra::Schur::try_new(a.clone(), eps, 100_000) {
            let rho = s
                .complex_eigenvalues()
                .iter()
                .map(|z| z.norm())
                .fold(0.0, f64::max);
            if rho.is_finite() {
                return rho;
            }
        }
    }
    f64::NAN
}

/// The closed-loop matrix `A_OL + B_F [F^l 0]` of LMI `i` for given gains.
pub fn closed_loop(p: &LmiProblem, i: usize, gains: &Gains) -> DMatrix<f64> {
    let d = &p.lmis[i];
    let g = &gains.vertices[d.gain_vertex];
    let mut f = DMatrix::zeros(p.nu, p.npsi);
    f.view_mut((0, 0), (p.nu, p.nx)).copy_from(&g.fx);
    f.view_mut((0, p.nx), (p.nu, p.ny)).copy_from(&g.fzeta);
    &d.a_ol + &d.b_f_u * f
}

/// Runs the independent check. `certificate` may be absent (gains from another tool).
/// Without the agreement LMIs' `Q`: see [`check_with_q`].
pub fn check(
    model: &LpvModel,
    p: &LmiProblem,
    certificate: Option<&Certificate>,
    gains: &Gains,
) -> CheckReport {
    check_with_q(model, p, certificate, None, gains)
}

/// [`check`], with the agreement LMIs' `Q` when `p` has agreement LMIs. Then the
/// agreement LMIs are rebuilt from the certificate and `q` and must be certified
/// (a certificate without `q` leaves them unchecked, with a warning), and
/// `ρ(A^i + B_u^i F_x^j) ≥ 1` at a pair is a failure instead of a warning.
pub fn check_with_q(
    model: &LpvModel,
    p: &LmiProblem,
    certificate: Option<&Certificate>,
    q: Option<&DMatrix<f64>>,
    gains: &Gains,
) -> CheckReport {
    let mut failures = Vec::new();
    let mut warnings = Vec::new();
    let cert = match certificate {
        Some(c) => certificate_checks(p, c, &mut failures),
        None => CertificateChecks {
            lmis: Vec::new(),
            min_raw: f64::INFINITY,
            min_scaled: f64::INFINITY,
            s_min: f64::INFINITY,
        },
    };
    let (loops, rho_max) = loop_checks(p, gains, &mut failures);
    let (agreement_lmis, min_agreement) = if p.agreement.is_empty() {
        (Vec::new(), None)
    } else {
        agreement_lmi_checks(
            model,
            p,
            certificate,
            q,
            gains,
            &mut failures,
            &mut warnings,
        )
    };
    let (agreement, agree_max) = agreement_mode(model, gains);
    if !(agree_max < 1.0) && p.agreement.is_empty() {
        warnings.push(format!(
            "WARNING: the agreement mode is not stable: ρ(A + B_u F_x) = {agree_max:.6} ≥ 1. The \
             formation error converges, but the formation's centroid drifts away (the LMI does \
             not constrain λ1 = 0)."
        ));
    }
    let passed = failures.is_empty();
    CheckReport {
        lmis: cert.lmis,
        min_lmi_eigenvalue: cert.min_raw,
        min_lmi_scaled_eigenvalue: cert.min_scaled,
        s_min_eigenvalue: cert.s_min,
        loops,
        spectral_radius: rho_max,
        agreement,
        agreement_radius: agree_max,
        agreement_lmis,
        min_agreement_lmi_scaled_eigenvalue: min_agreement,
        passed,
        failures,
        warnings,
    }
}

/// What the certificate's part of the check found.
struct CertificateChecks {
    lmis: Vec<LmiCheck>,
    min_raw: f64,
    min_scaled: f64,
    s_min: f64,
}

/// The LMIs (M4i1) at every vertex and λ, `S ≻ 0` and `t > 0` from the
/// certificate `c`; what is not certified is pushed to `failures`.
fn certificate_checks(
    p: &LmiProblem,
    c: &Certificate,
    failures: &mut Vec<String>,
) -> CertificateChecks {
    let mut lmis = Vec::new();
    let (mut min_raw, mut min_scaled) = (f64::INFINITY, f64::INFINITY);
    for i in 0..p.lmis.len() {
        let f = p.lmi_matrix(i, c, true);
        let (raw, scaled) = min_eigenvalues(&f);
        min_raw = min_raw.min(raw);
        min_scaled = min_scaled.min(scaled);
        let d = &p.lmis[i];
        if !(scaled > CERT_TOL) {
            failures.push(format!(
                "LMI (M4i1) at {} and λ = {:.6} is not certified: smallest eigenvalue \
                 {raw:.3e} (scaled {scaled:.3e}, needs > {CERT_TOL:e})",
                d.label(),
                d.lambda
            ));
        }
        lmis.push(LmiCheck {
            vertex: d.vertex + 1,
            gain_vertex: (d.gain_vertex != d.vertex).then_some(d.gain_vertex + 1),
            lambda: d.lambda,
            min_eigenvalue: raw,
            min_scaled_eigenvalue: scaled,
        });
    }
    let (raw, scaled) = min_eigenvalues(&c.s);
    // S = D^{1/2} Ŝ D^{1/2} (D = Diag S) gives λ_min(S) ≥ λ_min(Ŝ)·min_i S_ii, a
    // bound that stays accurate when S's entries span many decades (a badly
    // scaled model), where the raw eigenvalue's rounding error, ~ε·‖S‖, can
    // exceed λ_min(S) itself. Report the larger of the two (for a well-scaled
    // S the raw value, unchanged).
    let dmin = (0..c.s.nrows())
        .map(|i| c.s[(i, i)])
        .fold(f64::INFINITY, f64::min);
    let bound = if scaled > 0.0 && dmin > 0.0 {
        scaled * dmin
    } else {
        f64::NEG_INFINITY
    };
    let raw = raw.max(bound);
    if !(scaled > CERT_TOL) {
        failures.push(format!(
            "S is not positive definite: smallest eigenvalue {raw:.3e}"
        ));
    }
    if !(c.t > 0.0) {
        failures.push(format!("t = γ² = {} is not positive", c.t));
    }
    CertificateChecks {
        lmis,
        min_raw,
        min_scaled,
        s_min: raw,
    }
}

/// Schur stability of the closed loop (Theorem 1's `A_cl`) at every vertex and
/// λ of `p`: the loops and the largest spectral radius.
fn loop_checks(p: &LmiProblem, gains: &Gains, failures: &mut Vec<String>) -> (Vec<LoopCheck>, f64) {
    let mut loops = Vec::new();
    let mut rho_max: f64 = 0.0;
    for i in 0..p.lmis.len() {
        let rho = spectral_radius(&closed_loop(p, i, gains));
        let d = &p.lmis[i];
        if !(rho < 1.0) {
            failures.push(format!(
                "the closed loop at {} and λ = {:.6} is not stable: spectral radius {rho:.6}",
                d.label(),
                d.lambda
            ));
        }
        rho_max = rho_max.max(rho);
        loops.push(LoopCheck {
            vertex: d.vertex + 1,
            gain_vertex: (d.gain_vertex != d.vertex).then_some(d.gain_vertex + 1),
            lambda: d.lambda,
            spectral_radius: rho,
        });
    }
    (loops, rho_max)
}

/// The agreement LMIs of `p` (beyond the paper), rebuilt from the certificate
/// and `q`, and `ρ(A + B_u F_x) < 1` at each of their vertex pairs: the checked
/// LMIs and their smallest scaled eigenvalue.
fn agreement_lmi_checks(
    model: &LpvModel,
    p: &LmiProblem,
    certificate: Option<&Certificate>,
    q: Option<&DMatrix<f64>>,
    gains: &Gains,
    failures: &mut Vec<String>,
    warnings: &mut Vec<String>,
) -> (Vec<AgreementLmiCheck>, Option<f64>) {
    let mut agreement_lmis = Vec::new();
    let mut min_agreement: Option<f64> = None;
    let n1 = p.nx + p.ny;
    match (certificate, q) {
        (Some(_), Some(q)) if q.shape() != (n1, n1) => failures.push(format!(
            "the agreement LMIs' Q is {}×{}, expected {n1}×{n1}",
            q.nrows(),
            q.ncols()
        )),
        (Some(c), Some(q)) => {
            for k in 0..p.agreement.len() {
                let (raw, scaled) = min_eigenvalues(&p.agreement_matrix(k, c, q));
                let d = &p.agreement[k];
                if !(scaled > CERT_TOL) {
                    failures.push(format!(
                        "the agreement LMI at model vertex {} and gain vertex {} is not \
                         certified: smallest eigenvalue {raw:.3e} (scaled {scaled:.3e}, needs > \
                         {CERT_TOL:e})",
                        d.model_vertex + 1,
                        d.gain_vertex + 1
                    ));
                }
                min_agreement = Some(min_agreement.map_or(scaled, |m: f64| m.min(scaled)));
                agreement_lmis.push(AgreementLmiCheck {
                    model_vertex: d.model_vertex + 1,
                    gain_vertex: d.gain_vertex + 1,
                    min_eigenvalue: raw,
                    min_scaled_eigenvalue: scaled,
                });
            }
        }
        (Some(_), None) => warnings.push(
            "the agreement LMIs were not rechecked: the certificate has no Q (gains files do \
             not carry it); ρ(A + B_u F_x) < 1 was checked instead"
                .into(),
        ),
        (None, _) => {}
    }
    for d in &p.agreement {
        let g = &gains.vertices[d.gain_vertex];
        let v = &model.vertices[d.model_vertex];
        let rho = spectral_radius(&(&v.a + &v.bu * &g.fx));
        if !(rho < 1.0) {
            failures.push(format!(
                "the agreement mode is not stable although stabilize_agreement is on: \
                 ρ(A + B_u F_x) = {rho:.6} at model vertex {} and gain vertex {}",
                d.model_vertex + 1,
                d.gain_vertex + 1
            ));
        }
    }
    (agreement_lmis, min_agreement)
}

/// The agreement mode `A^l + B_u^l F_x^l` at every vertex (λ1 = 0, which the
/// LMI does not constrain): its loops and the largest spectral radius.
fn agreement_mode(model: &LpvModel, gains: &Gains) -> (Vec<LoopCheck>, f64) {
    let mut agreement = Vec::new();
    let mut agree_max: f64 = 0.0;
    for (l, v) in model.vertices.iter().enumerate() {
        let a = &v.a + &v.bu * &gains.vertices[l].fx;
        let rho = spectral_radius(&a);
        agree_max = agree_max.max(rho);
        agreement.push(LoopCheck {
            vertex: l + 1,
            gain_vertex: None,
            lambda: 0.0,
            spectral_radius: rho,
        });
    }
    (agreement, agree_max)
}
