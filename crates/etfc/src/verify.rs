//! Verify, don't trust: the paper's guarantees checked for gains from any tool.
//!
//! 1. **Gains-only certificate.** With the vertex gains fixed, the closed loop
//!    `H = [A_CL B_e B_f; C_η̂ D_η̂e D_η̂f; C_z 0 0]` (eq. (Dynsmll), diagonalized) is
//!    known, and the inequality of the proof,
//!    `ΔV ≤ −z'z + γ²f'f − σ·η̂'η̂ + e'e` with `V = ψ'Pψ`, is the LMI in `P` and `t = γ²`
//!    ```text
//!    diag(P, I, t·I) − [A_CL B_e B_f]ᵀ P [A_CL B_e B_f] − σ ΨᵀΨ − ΩᵀΩ ≻ 0,   P ≻ 0,
//!    ```
//!    `Ψ = [C_η̂ D_η̂e D_η̂f]`, `Ω = [C_z 0 0]`, at every vertex and `λ ∈ {λ2, λN}`.
//!    As written it is *quadratic* in λ (`Φ`, `Ψ`, `Ω` are affine in λ and appear
//!    in products); its Schur complement form
//!    `[[diag(P, I, t·I) − ΩᵀΩ, ΦᵀP, √σ·Ψᵀ], [PΦ, P, 0], [√σ·Ψ, 0, I]] ≻ 0` is
//!    equivalent for `P ≻ 0` and *affine* in λ for fixed `(P, t)`, so holding at
//!    `λ2` and `λN` proves it for every `λ ∈ [λ2, λN]` (a convex combination of
//!    the two end matrices). This item is proven on the whole interval. We minimize `t` (barrier method, Clarabel as the fallback), back
//!    off `γ` by a factor `1 + 10⁻³`, take candidate `P` there (the barrier's
//!    iterate, Clarabel's max-margin point, the analytic center of the LMI at that
//!    `t`) and recheck them in f64 by eigenvalues after a unit-diagonal (Jacobi)
//!    scaling: raw entries span 10⁻³…10⁵, unscaled eigenvalues mislead. If no
//!    candidate passes, the back-off grows (10⁻², 3·10⁻², 0.1, 0.3, never above the
//!    claimed γ) and the γ actually certified is reported. The solvers work in
//!    state coordinates scaled by the closed loop's output Gramian (and with a
//!    bound on the scaled `P`), so that a change of units does not change the
//!    answer; the recheck uses the original data. A synthesis certificate
//!    `(S, G, K, t)` in the file is rebuilt too.
//! 2. **Spectral radius** of `A_OL(λ) + B_F [F^l 0]` at every vertex (θ frozen)
//!    and every Laplacian eigenvalue `λ2 … λN` up to [`RHO_ALL_LIMIT`] agents
//!    (proven for this network's formation-error modes); above, at
//!    [`RHO_SAMPLES`] points evenly spread over `[λ2, λN]`: the item is then named
//!    "spectral radius (sampled λ)", since ρ is not convex in λ and a sample
//!    proves nothing between its points.
//! 3. **H∞ norm** from `f` to `z` of the frozen-vertex closed loop (`e = 0`), mode
//!    by mode: a certified interval `[lower, upper]` ([`crate::hinf`]), compared
//!    by its upper end. At every eigenvalue of item 2 when there are at most
//!    [`HINF_SAMPLES`], else at that many of them ("H-infinity norm (sampled λ)").
//!    When item 1 passes, `ρ < 1` and `‖T_zf‖∞ ≤ γ_cert` already follow for every
//!    `λ ∈ [λ2, λN]` and vertex (the analysis LMI's `(ψ, ψ)` block is a Lyapunov
//!    inequality, and with `e = 0` the LMI is the bounded real lemma); items 2
//!    and 3 are the independent, direct checks.
//! 4. **ℓ2 bound in simulation**: agents without a rotating frame, homogeneous
//!    scheduling (one random θ sequence for all agents, Assumption 1), fixpoint
//!    trigger, seeded random `r` (and `w` if `f = [r; w]`), zero initial state:
//!    `‖z‖ ≤ γ‖f‖` on every run; the worst ratio is reported (sampled signals:
//!    evidence, not proof).
//!
//! **The eigenvalues at 1.** The network's closed loop in the coordinates of the
//! Laplacian's eigenvectors splits into one mode per eigenvalue. The λ1 = 0 mode
//! has `ny` eigenvalues exactly at 1: `ζ⁺ = ζ + L(r − p̂)` and `1ᵀL = 0`, so the
//! average of ζ over the agents never changes. "Stable" and "ρ < 1" here are
//! about the formation-error modes `λ ≠ 0` (what the paper's theorem covers); the
//! rest of the λ = 0 mode, the group's centroid `A + B_u F_x`, is reported by
//! the synthesis check as the agreement mode.
//!
//! Size: over 800 lines because the four items share the analysis problem, the closed-loop rows
//! and the recheck; each item is one `Verifier` method and item 1's search one `Attempt`, so
//! the file reads in the order of the list above.

use crate::error::{Error, Result};
use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::model::{LpvModel, Scheduling};
use crate::rng::Rng;
use crate::simulation::{simulate, Exogenous, SimConfig};
use crate::synthesis::check::{closed_loop, min_eigenvalues, spectral_radius};
use crate::synthesis::conic::{self, ConicObjective, ConicProblem};
use crate::synthesis::{barrier, center};
use crate::synthesis::{AffineLmi, Certificate, Design, LmiProblem, CERT_TOL};
use crate::trigger::TriggerMode;
use nalgebra::DMatrix;
use serde::Serialize;

use crate::hinf::{hinf_norm, HinfBound};

/// Options of [`verify`].
#[derive(Debug, Clone)]
pub struct VerifyOptions {
    /// Frequency grid points on `[0, π]` that seed the H∞ norm's lower bound (the
    /// certified iteration of [`crate::hinf`] does the rest).
    pub hinf_grid: usize,
    /// Relative width `upper/lower − 1` the certified H∞ interval aims at.
    pub hinf_tol: f64,
    /// Number of random ℓ2 simulation runs.
    pub l2_runs: usize,
    /// Steps of each ℓ2 run (the signals are non-zero in the first half).
    pub l2_steps: usize,
    /// Seed of the random signals.
    pub seed: u64,
    /// Relative back-off of γ over γ_min for the gains-only certificate, the first
    /// one tried: if no `P` passes the recheck there, the larger values of
    /// [`BACKOFF_SCHEDULE`] follow.
    pub backoff: f64,
}

impl Default for VerifyOptions {
    fn default() -> Self {
        VerifyOptions {
            hinf_grid: 64,
            hinf_tol: 1e-10,
            l2_runs: 6,
            l2_steps: 3000,
            seed: 1,
            backoff: 1e-3,
        }
    }
}

/// For which Laplacian eigenvalues an item's claim holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Scope {
    /// Proven for every `λ` in the interval `[λ2, λN]` (an LMI in Schur form,
    /// affine in `λ`, checked at both ends), hence for every graph whose nonzero
    /// Laplacian eigenvalues lie there.
    EveryLambdaInInterval,
    /// Checked at every nonzero Laplacian eigenvalue of this graph: proven for
    /// this network (each formation-error mode is one of them), not for others.
    EveryEigenvalue,
    /// Checked only at some `λ` (a subset of the eigenvalues, or points of
    /// `[λ2, λN]`): evidence, not proof; the item's name says "sampled".
    Sampled,
    /// Simulation runs with seeded random signals: evidence, not proof.
    SampledSignals,
}

impl Scope {
    /// The words printed with the item.
    pub fn words(self) -> &'static str {
        match self {
            Scope::EveryLambdaInInterval => "proven for every λ in [λ2, λN]",
            Scope::EveryEigenvalue => "at every Laplacian eigenvalue λ2 … λN of this graph",
            Scope::Sampled => "SAMPLED λ only, not proven",
            Scope::SampledSignals => "sampled signals, not proven",
        }
    }
}

/// One verified item.
#[derive(Debug, Clone, Serialize)]
pub struct Item {
    /// Short name ("… (sampled λ)" when [`Scope::Sampled`]).
    pub name: String,
    /// What the claim covers.
    pub scope: Scope,
    /// PASS or FAIL.
    pub passed: bool,
    /// The measured value (γ, eigenvalue, radius, norm or ratio).
    pub value: f64,
    /// What was checked, in words.
    pub detail: String,
}

/// Everything `verify` found.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyReport {
    /// The γ the gains claim (NaN if the file has none).
    pub gamma_claimed: f64,
    /// The γ the gains-only certificate proves (NaN if none was found).
    pub gamma_certified: f64,
    /// Items in order.
    pub items: Vec<Item>,
    /// Whether every item passed.
    pub passed: bool,
}

/// `Φ = [A_CL B_e B_f]`, `Ψ = [C_η̂ D_η̂e D_η̂f]`, `Ω = [C_z 0 0]` of one LMI for fixed gains.
#[derive(Debug, Clone)]
struct Rows {
    phi: DMatrix<f64>,
    psi: DMatrix<f64>,
    om: DMatrix<f64>,
}

/// [`Rows`] of LMI `i`.
fn closed_loop_rows(p: &LmiProblem, i: usize, gains: &Gains) -> Rows {
    let d = &p.lmis[i];
    let (npsi, ny, nf) = (p.npsi, p.ny, p.nf);
    let m = npsi + ny + nf;
    let a_cl = closed_loop(p, i, gains);
    let mut phi = DMatrix::zeros(npsi, m);
    phi.view_mut((0, 0), (npsi, npsi)).copy_from(&a_cl);
    phi.view_mut((0, npsi), (npsi, ny)).copy_from(&d.b_e);
    phi.view_mut((0, npsi + ny), (npsi, nf)).copy_from(&d.b_f);
    let mut psi = DMatrix::zeros(ny, m);
    psi.view_mut((0, 0), (ny, npsi)).copy_from(&d.c_eta);
    psi.view_mut((0, npsi), (ny, ny)).copy_from(&d.d_eta_e);
    psi.view_mut((0, npsi + ny), (ny, nf)).copy_from(&d.d_eta_f);
    let mut om = DMatrix::zeros(ny, m);
    om.view_mut((0, 0), (ny, npsi)).copy_from(&d.c_z);
    Rows { phi, psi, om }
}

/// The rows in the state coordinates `ψ̃ = Dψ`, `D = diag(d)`: `Φ̃ = DΦT`, `Ψ̃ = ΨT`,
/// `Ω̃ = ΩT` with `T = diag(D⁻¹, I, I)`, so that the LMI at `P = D P̃ D` is
/// `T·F(P)·T = F̃(P̃)`, a congruence (same inertia, same Jacobi-scaled matrix).
fn scaled_rows(r: &Rows, d: &[f64]) -> Rows {
    let n = d.len();
    let col = |mut m: DMatrix<f64>| {
        for j in 0..n {
            m.column_mut(j).scale_mut(1.0 / d[j]);
        }
        m
    };
    let mut phi = col(r.phi.clone());
    for i in 0..n {
        phi.row_mut(i).scale_mut(d[i]);
    }
    Rows {
        phi,
        psi: col(r.psi.clone()),
        om: col(r.om.clone()),
    }
}

/// The analysis LMI of item 1 at one vertex and λ, as an affine function of the
/// upper triangle of `P` (column by column) and, unless `t_fixed`, `t` (the last
/// variable).
fn analysis_lmi(p: &LmiProblem, r: &Rows, t_fixed: Option<f64>) -> AffineLmi {
    let (npsi, ny, nf) = (p.npsi, p.ny, p.nf);
    let (phi, psi, om) = (&r.phi, &r.psi, &r.om);
    let mut constant = -(psi.transpose() * psi) * p.sigma - om.transpose() * om;
    for j in 0..ny {
        constant[(npsi + j, npsi + j)] += 1.0;
    }
    let mut terms = Vec::new();
    let mut k = 0;
    for jj in 0..npsi {
        for ii in 0..=jj {
            // B = E − Φᵀ E Φ with E = e_ii e_jjᵀ + e_jj e_iiᵀ (E = e_ii e_iiᵀ on the
            // diagonal): Φᵀ E Φ = φ_iᵀφ_j + φ_jᵀφ_i (φ_i the i-th row of Φ; half of it
            // on the diagonal).
            let (ri, rj) = (phi.row(ii), phi.row(jj));
            let mut b = -(ri.transpose() * rj + rj.transpose() * ri);
            if ii == jj {
                b *= 0.5;
                b[(ii, ii)] += 1.0;
            } else {
                b[(ii, jj)] += 1.0;
                b[(jj, ii)] += 1.0;
            }
            terms.push((k, lower(&b)));
            k += 1;
        }
    }
    match t_fixed {
        Some(t) => {
            for j in 0..nf {
                constant[(npsi + ny + j, npsi + ny + j)] += t;
            }
        }
        None => {
            let t_entries = (0..nf)
                .map(|j| (npsi + ny + j, npsi + ny + j, 1.0))
                .collect();
            terms.push((k, t_entries));
        }
    }
    AffineLmi { constant, terms }
}

/// Every analysis LMI, `P ≻ 0` and, with `bound`, `bound·I − P ≻ 0`.
fn analysis_blocks(
    p: &LmiProblem,
    rows: &[Rows],
    t_fixed: Option<f64>,
    bound: Option<f64>,
) -> Vec<AffineLmi> {
    let npsi = p.npsi;
    let mut blocks: Vec<AffineLmi> = rows.iter().map(|r| analysis_lmi(p, r, t_fixed)).collect();
    let mut s_terms = Vec::new();
    let mut k = 0;
    for j in 0..npsi {
        for i in 0..=j {
            s_terms.push((k, vec![(j, i, 1.0)]));
            k += 1;
        }
    }
    if let Some(r) = bound {
        blocks.push(AffineLmi {
            constant: DMatrix::identity(npsi, npsi) * r,
            terms: s_terms
                .iter()
                .map(|(k, e)| (*k, vec![(e[0].0, e[0].1, -1.0)]))
                .collect(),
        });
    }
    blocks.push(AffineLmi {
        constant: DMatrix::zeros(npsi, npsi),
        terms: s_terms,
    });
    blocks
}

fn lower(b: &DMatrix<f64>) -> Vec<(usize, usize, f64)> {
    let mut e = Vec::new();
    for c in 0..b.ncols() {
        for r in c..b.nrows() {
            if b[(r, c)] != 0.0 {
                e.push((r, c, b[(r, c)]));
            }
        }
    }
    e
}

fn p_from(v: &[f64], n: usize) -> DMatrix<f64> {
    let mut p = DMatrix::zeros(n, n);
    let mut k = 0;
    for j in 0..n {
        for i in 0..=j {
            p[(i, j)] = v[k];
            p[(j, i)] = v[k];
            k += 1;
        }
    }
    p
}

/// The state scaling `d` of the analysis LMI: `d_i = √G_ii` with `G` the sum over
/// the LMIs of the output Gramians `Σ_k (A_CLᵀ)ᵏ (σ C_η̂ᵀC_η̂ + C_zᵀC_z) A_CLᵏ`, a lower
/// bound of every feasible `P` (`P − A_CLᵀ P A_CL ⪰ σ C_η̂ᵀC_η̂ + C_zᵀC_z`), so that
/// `P̃ = D⁻¹PD⁻¹` has a diagonal of order one. It follows the states' units
/// (`x' = s·x` gives `d' = d/s`), which is the point: Newton's method and the
/// Jacobi-scaled recheck are invariant under that change of units, the
/// floating-point arithmetic of the solvers is not. `None` if the Gramian does not
/// converge (the closed loop is not Schur) or a state is unobservable.
fn gramian_scaling(p: &LmiProblem, rows: &[Rows]) -> Option<Vec<f64>> {
    let n = p.npsi;
    let mut g = DMatrix::<f64>::zeros(n, n);
    for r in rows {
        let mut ak = r.phi.view((0, 0), (n, n)).into_owned();
        let cp = r.psi.view((0, 0), (p.ny, n));
        let co = r.om.view((0, 0), (p.ny, n));
        let mut gk = cp.transpose() * cp * p.sigma + co.transpose() * co;
        // Doubling: G ← G + A_kᵀ G A_k, A_k ← A_k², after k steps G sums 2ᵏ terms.
        let mut converged = false;
        for _ in 0..64 {
            let step = ak.transpose() * &gk * &ak;
            let big = gk.amax();
            gk += &step;
            if !gk.iter().all(|x| x.is_finite()) {
                return None;
            }
            if step.amax() <= 1e-16 * big {
                converged = true;
                break;
            }
            ak = &ak * &ak;
        }
        if !converged {
            return None;
        }
        g += gk;
    }
    let d: Vec<f64> = (0..n).map(|i| g[(i, i)].sqrt()).collect();
    d.iter().all(|x| x.is_finite() && *x > 0.0).then_some(d)
}

/// Smallest Jacobi-scaled eigenvalue of `P` and of every analysis LMI at `t`,
/// computed from `P` and the original closed-loop rows (not from the affine
/// representation the solvers saw). `−∞` for NaN.
fn recheck(p: &LmiProblem, rows: &[Rows], pm: &DMatrix<f64>, t: f64) -> f64 {
    let (npsi, ny, nf) = (p.npsi, p.ny, p.nf);
    let m = npsi + ny + nf;
    let mut worst = min_eigenvalues(pm).1;
    for r in rows {
        let mut r1 = DMatrix::zeros(m, m);
        r1.view_mut((0, 0), (npsi, npsi)).copy_from(pm);
        for j in 0..ny {
            r1[(npsi + j, npsi + j)] = 1.0;
        }
        for j in 0..nf {
            r1[(npsi + ny + j, npsi + ny + j)] = t;
        }
        let f = r1
            - r.phi.transpose() * pm * &r.phi
            - r.psi.transpose() * &r.psi * p.sigma
            - r.om.transpose() * &r.om;
        worst = worst.min(min_eigenvalues(&f).1);
    }
    if worst.is_nan() {
        f64::NEG_INFINITY
    } else {
        worst
    }
}

/// The back-offs of item 1 after the first ([`VerifyOptions::backoff`]): the larger
/// of these are tried in turn when no candidate `P` passes the recheck.
pub const BACKOFF_SCHEDULE: [f64; 5] = [1e-3, 1e-2, 3e-2, 0.1, 0.3];

/// The bound `P̃ ≺ R·I` of the Gramian-scaled problem (where `P̃ ⪰ D⁻¹GD⁻¹`, a unit
/// diagonal). A slow, weakly reachable closed-loop mode lets `P` grow almost
/// without bound along it at no cost in `t` (decay rate r = 0.9999: eigenvalues of
/// `P̃` ≈ 10⁶…10⁷ on the barrier's path while others of the LMI are ≈ 10⁻¹⁰, and the
/// Newton system is singular in f64); the bound keeps the central path and the
/// analytic center bounded and conditioned. An added constraint: every `P` found
/// under it satisfies the analysis LMI all the same (at worst `γ_min` is larger).
pub(crate) const SCALED_BOUND: f64 = 1e4;

/// Relative duality gap of the barrier's `t_min`: far below the back-off, and
/// loose enough that the iterate stays ~10⁻¹⁰ inside the LMI's boundary.
const BARRIER_TOL: f64 = 1e-8;

/// What item 1 found.
#[derive(Debug, Clone)]
struct GainsCertificate {
    /// The certified γ (or, if the recheck failed, the largest γ tried; NaN if no
    /// `t_min` was found).
    gamma: f64,
    /// `√t_min` (NaN if none was found).
    gamma_min: f64,
    /// `gamma / gamma_min − 1`.
    backoff: f64,
    /// The best recheck (smallest Jacobi-scaled eigenvalue) at `gamma`.
    eig: f64,
    /// Why no `t_min` was found (empty otherwise).
    why: String,
}

/// Item 1: the smallest `t` of the analysis LMI, then, for growing back-offs
/// (`backoff`, then the larger values of [`BACKOFF_SCHEDULE`]; after the first, never
/// above the claimed γ), candidate `P` at `t_c = t_min·(1 + back-off)²`, each
/// rechecked directly; the first back-off with a passing candidate is certified.
/// Candidates: the barrier's iterate (or the previous back-off's best point),
/// Clarabel's max-margin point, and the analytic center of the analysis LMI at
/// `t_c` (damped Newton from the most interior of these). All are computed in the
/// state coordinates of [`gramian_scaling`] with the bound [`SCALED_BOUND`], then,
/// if that certifies nothing, unscaled and unbounded; the recheck maps `P` back
/// (`P = D P̃ D`) and uses the original data.
fn gains_certificate(
    p: &LmiProblem,
    gains: &Gains,
    backoff: f64,
    gamma_claimed: f64,
) -> Result<GainsCertificate> {
    let npsi = p.npsi;
    let rows: Vec<Rows> = (0..p.lmis.len())
        .map(|i| closed_loop_rows(p, i, gains))
        .collect();
    let mut attempts = Vec::new();
    if let Some(d) = gramian_scaling(p, &rows) {
        attempts.push((d, Some(SCALED_BOUND)));
    }
    attempts.push((vec![1.0; npsi], None));
    // A back-off ≤ −1 (or NaN) means none; a negative one starts below γ_min, where
    // no P can pass the recheck (a test of the recheck and of the schedule).
    let first = if backoff > -1.0 { backoff } else { 0.0 };
    let mut backoffs = vec![first];
    backoffs.extend(BACKOFF_SCHEDULE.iter().copied().filter(|&b| b > first));
    let mut best: Option<GainsCertificate> = None;
    let mut failures = Vec::new();
    for (d, bound) in &attempts {
        let srows: Vec<Rows> = rows.iter().map(|r| scaled_rows(r, d)).collect();
        let a = Attempt {
            p,
            rows: &rows,
            d,
            bound: *bound,
            blocks: analysis_blocks(p, &srows, None, *bound),
            srows,
        };
        let Some((start, t_min)) = a.min_t(&mut failures)? else {
            continue;
        };
        let schedule = Schedule {
            backoffs: &backoffs,
            first,
            gamma_claimed,
        };
        if let Some(c) = a.certify(start, t_min, &schedule, &mut best)? {
            return Ok(c);
        }
    }
    Ok(best.unwrap_or(GainsCertificate {
        gamma: f64::NAN,
        gamma_min: f64::NAN,
        backoff: f64::NAN,
        eig: f64::NAN,
        why: failures.join("; "),
    }))
}

/// The back-offs [`gains_certificate`] tries, in order, and the cap: after the
/// first, never above the claimed γ.
struct Schedule<'a> {
    backoffs: &'a [f64],
    first: f64,
    gamma_claimed: f64,
}

/// One coordinate choice of [`gains_certificate`]: state scaling `d` (ones:
/// unscaled) and the bound on the scaled `P`.
struct Attempt<'a> {
    p: &'a LmiProblem,
    /// The closed-loop rows in the original coordinates (for the recheck).
    rows: &'a [Rows],
    d: &'a [f64],
    bound: Option<f64>,
    /// The rows scaled by `d`, and the analysis LMI built from them (t free).
    srows: Vec<Rows>,
    blocks: Vec<AffineLmi>,
}

/// A synthesis error of the verification stage, from a Clarabel set-up failure.
fn verification_solve(p: ConicProblem<'_>) -> Result<conic::ConicOutcome> {
    conic::solve(&p).map_err(|m| Error::Synthesis {
        failure: crate::synthesis::SynthesisFailure::Solver {
            stage: crate::synthesis::Stage::Verification,
            cause: crate::synthesis::SolverCause::ClarabelSetup(m.clone()),
        },
        message: m,
    })
}

impl Attempt<'_> {
    /// `(number of P entries, index of t)`.
    fn sizes(&self) -> (usize, usize) {
        let npsi = self.p.npsi;
        let np = npsi * (npsi + 1) / 2;
        (np, np)
    }

    fn label(&self) -> String {
        match self.bound {
            Some(r) => format!("Gramian-scaled, P̃ ≺ {r:.0e}·I"),
            None => "unscaled".to_string(),
        }
    }

    /// The recheck of the scaled point `v` at `t`, in the original coordinates
    /// (`P = D P̃ D`).
    fn check(&self, v: &[f64], t: f64) -> f64 {
        let (npsi, d) = (self.p.npsi, self.d);
        let mut pm = p_from(v, npsi);
        for j in 0..npsi {
            for i in 0..npsi {
                pm[(i, j)] *= d[i] * d[j];
            }
        }
        recheck(self.p, self.rows, &pm, t)
    }

    /// min t: the barrier method first (certified gap, strictly feasible
    /// iterate), Clarabel as the fallback. `None` (and a line in `failures`)
    /// when neither solved it; else the barrier's iterate (if it solved) and t_min.
    fn min_t(&self, failures: &mut Vec<String>) -> Result<Option<(Option<Vec<f64>>, f64)>> {
        let (np, ti) = self.sizes();
        match barrier::minimize(&self.blocks, np + 1, ti, None, BARRIER_TOL) {
            Ok(b) => Ok(Some((Some(b.x[..np].to_vec()), b.x[ti].max(0.0)))),
            Err(e) => {
                let out = verification_solve(ConicProblem {
                    n_vars: np + 1,
                    blocks: &self.blocks,
                    margin: 0.0,
                    lower_bounds: vec![],
                    equalities: vec![],
                    objective: ConicObjective::Minimize(ti),
                })?;
                if !out.solved {
                    failures.push(format!(
                        "{}: barrier: {e}; Clarabel: {}",
                        self.label(),
                        out.status
                    ));
                    return Ok(None);
                }
                Ok(Some((None, out.x[ti].max(0.0))))
            }
        }
    }

    /// The back-offs in turn: the first certified one, else `best` keeps the
    /// best recheck seen (over all attempts).
    fn certify(
        &self,
        mut start: Option<Vec<f64>>,
        t_min: f64,
        s: &Schedule<'_>,
        best: &mut Option<GainsCertificate>,
    ) -> Result<Option<GainsCertificate>> {
        let mut t_prev = f64::NEG_INFINITY;
        for &b in s.backoffs {
            let mut t_c = t_min * (1.0 + b).powi(2) + 1e-12;
            let capped = b > s.first
                && s.gamma_claimed.is_finite()
                && t_c > s.gamma_claimed * s.gamma_claimed;
            if capped {
                t_c = s.gamma_claimed * s.gamma_claimed;
            }
            if t_c <= t_prev {
                break;
            }
            t_prev = t_c;
            let fixed = analysis_blocks(self.p, &self.srows, Some(t_c), self.bound);
            let cands = self.candidates(start.take(), t_c, &fixed)?;
            let Some((v, eig)) = cands.into_iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
                continue;
            };
            let c = GainsCertificate {
                gamma: t_c.sqrt(),
                gamma_min: t_min.sqrt(),
                backoff: (t_c / t_min).sqrt() - 1.0,
                eig,
                why: String::new(),
            };
            if eig > CERT_TOL {
                return Ok(Some(c));
            }
            if best.as_ref().is_none_or(|b| !(b.eig >= eig)) {
                *best = Some(c);
            }
            // Strictly feasible at every larger t: the next back-off's start.
            if center::strictly_feasible(&fixed, &v).is_ok() {
                start = Some(v);
            }
        }
        Ok(None)
    }

    /// Candidate `P` at `t_c`, each with its recheck: `start`, Clarabel's
    /// max-margin point, and the analytic center of `fixed` (the LMI at `t_c`).
    fn candidates(
        &self,
        start: Option<Vec<f64>>,
        t_c: f64,
        fixed: &[AffineLmi],
    ) -> Result<Vec<(Vec<f64>, f64)>> {
        let (np, ti) = self.sizes();
        let mut cands: Vec<(Vec<f64>, f64)> = Vec::new();
        if let Some(s) = start {
            let e = self.check(&s, t_c);
            cands.push((s, e));
        }
        let mm = verification_solve(ConicProblem {
            n_vars: np + 1,
            blocks: &self.blocks,
            margin: 0.0,
            lower_bounds: vec![],
            equalities: vec![(ti, t_c)],
            objective: ConicObjective::MaxMargin,
        })?;
        if mm.solved {
            let v = mm.x[..np].to_vec();
            let e = self.check(&v, t_c);
            cands.push((v, e));
        }
        // The analytic center at t_c, from the most interior strictly feasible
        // candidate (Newton needs a start well inside: near the boundary the
        // Hessian is singular in f64).
        let from = cands
            .iter()
            .filter(|(v, _)| center::strictly_feasible(fixed, v).is_ok())
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(v, _)| v.clone());
        if let Some(v0) = from {
            if let Ok(c) = center::analytic_center(fixed, &v0, 1e-7, 100) {
                let e = self.check(&c.v, t_c);
                cands.push((c.v, e));
            }
        }
        Ok(cands)
    }
}

/// The largest of `values` and the FIRST index within [`TIE_TOLERANCE`] of it
/// (relative), so that a tie between vertices — equal in exact arithmetic, as
/// for the paper's symmetric unicycle vertices — is reported at the same
/// vertex under every BLAS kernel; the value returned is the exact maximum.
/// None when `values` is empty.
fn first_maximum(values: &[f64]) -> Option<(usize, f64)> {
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let near = if max.is_finite() {
        max - TIE_TOLERANCE * max.abs()
    } else {
        max
    };
    values.iter().position(|&v| v >= near).map(|i| (i, max))
}

/// Relative tolerance under which two vertices' values count as tied in the
/// "at vertex …" of items 2 and 3 (rounding differences are ≈ 1e−15).
const TIE_TOLERANCE: f64 = 1e-9;

/// The Laplacian eigenvalues that item 2 visits, and whether they are all the
/// nonzero eigenvalues of the graph (else: [`RHO_SAMPLES`] points of `[λ2, λN]`).
fn lambdas(graph: &Graph) -> Result<(Vec<f64>, bool)> {
    let (l2, ln) = graph.lambda2_lambda_n()?;
    let all = graph.n() <= RHO_ALL_LIMIT;
    let mut v: Vec<f64> = if all {
        let mut ev: Vec<f64> = graph
            .laplacian()
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        ev.sort_by(|a, b| a.total_cmp(b));
        ev.into_iter().skip(1).collect()
    } else {
        (0..RHO_SAMPLES)
            .map(|k| l2 + (ln - l2) * k as f64 / (RHO_SAMPLES - 1) as f64)
            .collect()
    };
    v.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs().max(1.0));
    Ok((v, all))
}

/// Up to this many agents item 2 visits every Laplacian eigenvalue (a dense
/// eigendecomposition); above, [`RHO_SAMPLES`] evenly spaced points of `[λ2, λN]`.
pub const RHO_ALL_LIMIT: usize = 2000;

/// Points of `[λ2, λN]` item 2 samples above [`RHO_ALL_LIMIT`] agents.
pub const RHO_SAMPLES: usize = 256;

/// Item 3 visits at most this many of item 2's eigenvalues (evenly spread by
/// index, both ends included).
pub const HINF_SAMPLES: usize = 64;

/// Runs all four checks. `certificate` is the synthesis certificate if the gains
/// file carries one. Errors only for input that does not fit; results are items.
pub fn verify(
    model: &LpvModel,
    graph: &Graph,
    design: &Design,
    gains: &Gains,
    certificate: Option<&Certificate>,
    opts: &VerifyOptions,
) -> Result<VerifyReport> {
    gains.validate_for(model)?;
    design.validate()?;
    let (l2, ln) = graph.lambda2_lambda_n()?;
    let v = Verifier {
        model,
        graph,
        design,
        gains,
        opts,
    };
    let p = v.problem(&[l2, ln]);
    let mut items = Vec::new();

    // 1. Gains-only certificate.
    let (gc, from_certificate) = v.gains_only(&p, certificate)?;
    let g_cert = gc.gamma;
    items.push(v.gains_only_item(&p, &gc, from_certificate));
    if let Some(c) = certificate {
        items.push(synthesis_certificate_item(&p, c));
    }
    // 2. Spectral radius over the vertices and the λ of `lambdas`.
    let (lams, all_lams) = lambdas(graph)?;
    items.push(v.spectral_radius_item(&lams, all_lams));
    // 3. Certified H∞ norm of the frozen-vertex closed loop, mode by mode.
    let gamma_ref = if gains.gamma.is_finite() {
        gains.gamma
    } else {
        g_cert
    };
    items.push(v.hinf_item(&lams, all_lams, gamma_ref));
    // 4. ℓ2 bound in simulation (frameless, homogeneous scheduling, fixpoint trigger).
    items.push(v.l2_item(gamma_ref));

    let passed = items.iter().all(|i| i.passed);
    Ok(VerifyReport {
        gamma_claimed: gains.gamma,
        gamma_certified: g_cert,
        items,
        passed,
    })
}

/// What [`verify`] checks, with one method per item.
struct Verifier<'a> {
    model: &'a LpvModel,
    graph: &'a Graph,
    design: &'a Design,
    gains: &'a Gains,
    opts: &'a VerifyOptions,
}

impl Verifier<'_> {
    /// The analysis problem at the Laplacian eigenvalues `lams`.
    fn problem(&self, lams: &[f64]) -> LmiProblem {
        let d = self.design;
        LmiProblem::new(
            self.model,
            lams,
            d.sigma,
            d.alpha_z,
            d.beta_z,
            d.include_disturbance,
            None,
        )
    }

    /// Item 1's certificate, and whether it came from the file's synthesis
    /// certificate. When the solvers found no P that passes the recheck and the
    /// file carries a synthesis certificate, P = S⁻¹ at its t is a candidate too
    /// (the synthesis LMI implies the analysis LMI for it; the recheck is the same
    /// independent one, from the gains and P only).
    fn gains_only(
        &self,
        p: &LmiProblem,
        certificate: Option<&Certificate>,
    ) -> Result<(GainsCertificate, bool)> {
        let gc = gains_certificate(p, self.gains, self.opts.backoff, self.gains.gamma)?;
        if gc.gamma.is_finite() && gc.eig > CERT_TOL {
            return Ok((gc, false));
        }
        let Some(c) = certificate.filter(|c| c.fits(p)) else {
            return Ok((gc, false));
        };
        let Some(pinv) = c.s.clone().try_inverse() else {
            return Ok((gc, false));
        };
        let pm = (&pinv + pinv.transpose()) * 0.5;
        let rows: Vec<Rows> = (0..p.lmis.len())
            .map(|i| closed_loop_rows(p, i, self.gains))
            .collect();
        let e = recheck(p, &rows, &pm, c.t);
        if !(e > CERT_TOL) {
            return Ok((gc, false));
        }
        let from_file = GainsCertificate {
            gamma: c.t.sqrt(),
            gamma_min: gc.gamma_min,
            backoff: if gc.gamma_min.is_finite() {
                c.t.sqrt() / gc.gamma_min - 1.0
            } else {
                f64::NAN
            },
            eig: e,
            why: gc.why,
        };
        Ok((from_file, true))
    }

    /// Item 1 as a report item.
    fn gains_only_item(
        &self,
        p: &LmiProblem,
        gc: &GainsCertificate,
        from_certificate: bool,
    ) -> Item {
        let opts = self.opts;
        let (g_cert, g_min, eig) = (gc.gamma, gc.gamma_min, gc.eig);
        let ok1 = g_cert.is_finite() && eig > CERT_TOL;
        Item {
            name: "gains-only certificate".into(),
            scope: Scope::EveryLambdaInInterval,
            passed: ok1,
            value: g_cert,
            detail: if g_cert.is_finite() {
                let raised = gc.backoff > opts.backoff * (1.0 + 1e-6) + 1e-9;
                format!(
                    "analysis LMI in (P, t) at {} vertex×λ pairs: γ_min = {g_min:.6}, {} γ = \
                     {g_cert:.6} (back-off {:.1e}{}), smallest Jacobi-scaled eigenvalue {eig:.3e} \
                     (needs > {CERT_TOL:e})",
                    p.lmis.len(),
                    if ok1 {
                        "certified"
                    } else {
                        "no P passes the recheck at any back-off tried (never above the claimed γ); \
                         best at"
                    },
                    gc.backoff,
                    if from_certificate {
                        ", with P = S⁻¹ of the file's certificate at its t: the solvers found no P \
                         that passes the recheck"
                            .to_string()
                    } else if ok1 && raised {
                        format!(
                            ", raised from {:.0e}: no P passed the recheck below",
                            opts.backoff
                        )
                    } else {
                        String::new()
                    },
                )
            } else {
                format!(
                    "no solution of the analysis LMI found ({}): these gains are not certified to \
                     satisfy the theorem's inequality at any γ",
                    gc.why
                )
            },
        }
    }

    /// Item 2: the largest spectral radius over the vertices (θ frozen) and `lams`.
    fn spectral_radius_item(&self, lams: &[f64], all_lams: bool) -> Item {
        let full = self.problem(lams);
        let rhos: Vec<f64> = (0..full.lmis.len())
            .map(|i| {
                let rho = spectral_radius(&closed_loop(&full, i, self.gains));
                if rho.is_nan() {
                    f64::INFINITY
                } else {
                    rho
                }
            })
            .collect();
        let worst = match first_maximum(&rhos) {
            Some((i, rho)) => (rho, full.lmis[i].label(), full.lmis[i].lambda),
            None => (0.0, String::new(), 0.0),
        };
        Item {
            name: if all_lams {
                "spectral radius".into()
            } else {
                "spectral radius (sampled λ)".into()
            },
            scope: if all_lams {
                Scope::EveryEigenvalue
            } else {
                Scope::Sampled
            },
            passed: worst.0 < 1.0,
            value: worst.0,
            detail: format!(
                "formation-error modes (λ ≠ 0; the ny eigenvalues at 1 of the λ = 0 mode, the \
                 constant average of ζ, are excluded): max over {} vertices (θ frozen) × {}: {:.6} \
                 at {}, λ = {:.6} (needs < 1)",
                self.model.n_vertices(),
                if all_lams {
                    format!("all {} distinct Laplacian eigenvalues λ2 … λN", lams.len())
                } else {
                    format!(
                        "{} evenly spaced points of [λ2, λN] (N = {} > {RHO_ALL_LIMIT}: sampled)",
                        lams.len(),
                        self.graph.n()
                    )
                },
                worst.0,
                &worst.1,
                worst.2
            ),
        }
    }

    /// The certified H∞ bounds at (at most [`HINF_SAMPLES`] of) `lams`: the
    /// bound with the largest upper end, its vertex and λ, and the largest
    /// lower bound (the norm of the whole set is at least that).
    fn hinf_bounds(&self, hl: &[f64]) -> (HinfBound, String, f64, f64) {
        let hp = self.problem(hl);
        let bounds: Vec<HinfBound> = (0..hp.lmis.len())
            .map(|i| {
                hinf_norm(
                    &closed_loop(&hp, i, self.gains),
                    &hp.lmis[i].b_f,
                    &hp.lmis[i].c_z,
                    self.opts.hinf_grid,
                    self.opts.hinf_tol,
                )
            })
            .collect();
        let lower = bounds.iter().fold(0.0f64, |m, b| m.max(b.lower));
        let uppers: Vec<f64> = bounds
            .iter()
            .map(|b| {
                if b.upper.is_nan() {
                    f64::INFINITY
                } else {
                    b.upper
                }
            })
            .collect();
        let hinf = first_maximum(&uppers).map(|(i, upper)| {
            (
                HinfBound { upper, ..bounds[i] },
                hp.lmis[i].label(),
                hp.lmis[i].lambda,
            )
        });
        let (hb, hv, hlam) = hinf.unwrap_or((
            HinfBound {
                lower: f64::NAN,
                upper: f64::INFINITY,
                omega: f64::NAN,
                tests: 0,
            },
            "vertex 0".to_string(),
            f64::NAN,
        ));
        (hb, hv, hlam, lower)
    }

    /// Item 3: the certified H∞ norm, compared with `gamma_ref` by its upper end.
    fn hinf_item(&self, lams: &[f64], all_lams: bool, gamma_ref: f64) -> Item {
        let hinf_all = all_lams && lams.len() <= HINF_SAMPLES;
        let hl: Vec<f64> = if lams.len() > HINF_SAMPLES {
            (0..HINF_SAMPLES)
                .map(|k| lams[k * (lams.len() - 1) / (HINF_SAMPLES - 1)])
                .collect()
        } else {
            lams.to_vec()
        };
        let (hb, hv, hlam, lower) = self.hinf_bounds(&hl);
        let upper = hb.upper;
        let width = if lower > 0.0 {
            upper / lower - 1.0
        } else {
            f64::INFINITY
        };
        Item {
            name: if hinf_all {
                "H-infinity norm".into()
            } else {
                "H-infinity norm (sampled λ)".into()
            },
            scope: if hinf_all {
                Scope::EveryEigenvalue
            } else {
                Scope::Sampled
            },
            passed: upper <= gamma_ref * (1.0 + 1e-9),
            value: upper,
            detail: if upper.is_finite() {
                format!(
                    "‖T_zf‖∞ of the frozen-vertex closed loop (e = 0) over {} modes: certified in \
                     [{lower:.12}, {upper:.12}] (relative width {width:.1e}; lower = σ_max at \
                     ω = {:.6} rad/sample, upper by the Hamiltonian eigenvalue test), largest at \
                     {hv}, λ = {hlam:.6}{}; needs upper ≤ γ = {gamma_ref:.6}",
                    if hinf_all {
                        format!("{} vertices × all {} λ", self.model.n_vertices(), hl.len())
                    } else {
                        format!(
                            "{} vertices × {} of the {} λ (sampled)",
                            self.model.n_vertices(),
                            hl.len(),
                            lams.len()
                        )
                    },
                    hb.omega,
                    if hb.lower < lower - TIE_TOLERANCE * lower {
                        format!(" (whose own lower bound is {:.12})", hb.lower)
                    } else {
                        String::new()
                    }
                )
            } else {
                format!(
                    "no finite upper bound at {hv}, λ = {hlam:.6}{}: the closed loop is not \
                     Schur there or the eigenvalue test stayed inconclusive; largest lower bound \
                     {lower:.6}; needs ≤ γ = {gamma_ref:.6}",
                    if hinf_all { "" } else { " (sampled λ)" }
                )
            },
        }
    }

    /// Run `run` of item 4 (`kk` steps, the frameless agent): seeded `r` (and
    /// `w`) on the first half, one θ random walk for all agents.
    fn l2_run_config(
        &self,
        frameless: &LpvModel,
        rng: &mut Rng,
        run: usize,
        kk: usize,
    ) -> SimConfig {
        let (model, design) = (self.model, self.design);
        let n = self.graph.n();
        let (ny, nw, nt) = (model.ny(), model.nw(), model.ntheta());
        let mut sym = || 2.0 * rng.unit_f64() - 1.0;
        let mut r = vec![0.0; kk * n * ny];
        let mut w = vec![0.0; kk * n * nw];
        let amp = 0.05 * (1 + run) as f64;
        for k in 0..kk / 2 {
            for q in 0..n * ny {
                r[k * n * ny + q] = amp * sym();
            }
            if design.include_disturbance {
                for q in 0..n * nw {
                    w[k * n * nw + q] = amp * sym();
                }
            }
        }
        let mut theta = vec![0.0; kk * nt];
        let mut th: Vec<f64> = (0..nt)
            .map(|j| 0.5 * (model.theta_min[j] + model.theta_max[j]))
            .collect();
        for k in 0..kk {
            for j in 0..nt {
                let (lo, hi) = (model.theta_min[j], model.theta_max[j]);
                th[j] = (th[j] + 0.05 * (hi - lo) * sym()).clamp(lo, hi);
                theta[k * nt + j] = th[j];
            }
        }
        let mut cfg = SimConfig::new(n, frameless, (kk - 1) as f64 * model.ts);
        cfg.trigger = TriggerMode::Fixpoint;
        cfg.controller = Scheduling::Clamp;
        cfg.exogenous = Some(Exogenous {
            r,
            w,
            theta: Some(theta),
        });
        if cfg.steps(model.ts) != kk {
            cfg.t_final = (kk as f64 - 0.5) * model.ts;
        }
        cfg
    }

    /// Item 4: the worst ‖z‖/‖f‖ over the seeded runs, compared with `gamma_ref`.
    fn l2_item(&self, gamma_ref: f64) -> Item {
        let opts = self.opts;
        let mut frameless = self.model.clone();
        frameless.heading_rate = None;
        let kk = opts.l2_steps.max(10);
        let mut rng = Rng::new(opts.seed);
        let mut worst_ratio: f64 = 0.0;
        let mut runs = 0;
        let estimators: Vec<EstimatorKind> = if self.graph.is_complete() {
            EstimatorKind::ALL.to_vec()
        } else {
            vec![EstimatorKind::Zoh, EstimatorKind::Ole]
        };
        let mut failure = None;
        for run in 0..opts.l2_runs {
            let cfg = self.l2_run_config(&frameless, &mut rng, run, kk);
            let e = estimators[run % estimators.len()];
            match simulate(
                &frameless,
                self.graph,
                self.gains,
                &cfg,
                &self.design.loop_parameters(),
                e,
                &mut (),
            ) {
                Ok(m) => {
                    runs += 1;
                    worst_ratio = worst_ratio.max(m.l2_ratio);
                }
                Err(err) => {
                    failure = Some(err.to_string());
                    worst_ratio = f64::INFINITY;
                    break;
                }
            }
        }
        Item {
            name: "l2 bound in simulation".into(),
            scope: Scope::SampledSignals,
            passed: worst_ratio <= gamma_ref * (1.0 + 1e-9),
            value: worst_ratio,
            detail: match failure {
                Some(f) => format!("a run failed: {f}"),
                None => format!(
                    "{runs} seeded runs (seed {}), {kk} steps, frameless agents, one θ sequence for \
                     all agents, fixpoint trigger: worst ‖z‖/‖f‖ = {worst_ratio:.6}; needs ≤ γ = \
                     {gamma_ref:.6}",
                    opts.seed
                ),
            },
        }
    }
}

/// The file's synthesis certificate rebuilt: the published LMI (r = 1); a
/// decay-rate certificate implies it.
fn synthesis_certificate_item(p: &LmiProblem, c: &Certificate) -> Item {
    let fits = c.fits(p);
    let worst = if fits {
        (0..p.lmis.len())
            .map(|i| min_eigenvalues(&p.lmi_matrix(i, c, true)).1)
            .fold(min_eigenvalues(&c.s).1, f64::min)
    } else {
        f64::NAN
    };
    Item {
        name: "synthesis certificate".into(),
        scope: Scope::EveryLambdaInInterval,
        passed: fits && worst > CERT_TOL,
        value: worst,
        detail: if fits {
            format!(
                "(M4i1) rebuilt from the file's (S, G, K, t): smallest Jacobi-scaled \
                 eigenvalue {worst:.3e} (needs > {CERT_TOL:e})"
            )
        } else {
            "the file's certificate does not have the sizes of this scenario".into()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::first_maximum;

    #[test]
    fn a_tie_within_rounding_is_reported_at_the_first_vertex() {
        // Two values equal up to rounding: the first is named, the maximum kept.
        let (i, max) = first_maximum(&[0.5, 0.989525, 0.989525 + 2e-16]).unwrap();
        assert_eq!(i, 1);
        assert_eq!(max, 0.989525 + 2e-16);
        // A real difference (above 1e−9 relative) names the larger one.
        assert_eq!(first_maximum(&[0.98, 0.99]).unwrap().0, 1);
        // A diverged (infinite) entry wins and is named; no values, no answer.
        assert_eq!(
            first_maximum(&[0.9, f64::INFINITY, 0.95]),
            Some((1, f64::INFINITY))
        );
        assert_eq!(first_maximum(&[]), None);
    }
}
