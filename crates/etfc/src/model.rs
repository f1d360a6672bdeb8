//! Polytopic LPV agent models (paper §III-A, eq. (1)–(3); docs/method.md §1–§2).
//!
//! An agent is `x⁺ = A(θ)x + B_w(θ)w + B_u(θ)u`, `y = C_y(θ)x`, with the matrices
//! given at the `s = 2^nθ` corners of a box `Θ = [θ_min, θ_max]`, or in affine form
//! `M(θ) = M_0 + Σ_j θ_j M_j` (converted to the corners on construction).
//!
//! **Vertex order.** Vertex `l` (0-based) is the corner whose coordinate `j` is
//! `θ_max[j]` when bit `j` of `l` is set and `θ_min[j]` otherwise: the first
//! scheduling variable varies fastest. For one variable: `[θ_min, θ_max]`.
//! Gains files list vertices in this order.
//!
//! **Convex coordinates** are multilinear over the box (eq. (3)); for one variable
//! `α_min(θ) = (θ_max − θ)/(θ_max − θ_min)`. The plant always uses its model at the
//! true `θ`, i.e. the multilinear (affine for `nθ = 1`) extension outside `Θ`: that
//! is the physics. The controller may clamp instead (see [`Scheduling`]).
//!
//! **Rotating output frame** (optional, needed by the unicycle): a heading `φ` with
//! `φ⁺ = φ + c_φᵀx`; the output `y` lives in the agent's rotated frame and its world
//! position is `p = R(φ)ᵀ y`, with `R(φ) = [[cos φ, sin φ], [−sin φ, cos φ]]` acting on
//! consecutive output pairs.

use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The model matrices at one vertex of `Θ` (eq. (3)).
#[derive(Debug, Clone, PartialEq)]
pub struct VertexMatrices {
    /// State matrix `A^l` (nx × nx).
    pub a: DMatrix<f64>,
    /// Input matrix `B_u^l` (nx × nu).
    pub bu: DMatrix<f64>,
    /// Disturbance matrix `B_w^l` (nx × nw).
    pub bw: DMatrix<f64>,
    /// Output matrix `C_y^l` (ny × nx).
    pub cy: DMatrix<f64>,
}

/// How the controller evaluates `F(θ) = Σ α_l(θ) F^l` when `θ` leaves `Θ` (docs/method.md §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Scheduling {
    /// Clamp `θ` to `Θ` first (default; the gains stay inside their convex hull).
    #[default]
    Clamp,
    /// Use the multilinear formula with unclipped coordinates (as the published code).
    Extrapolate,
}

impl Scheduling {
    /// The name a scenario file uses (`[simulation].controller`).
    pub fn name(self) -> &'static str {
        match self {
            Scheduling::Clamp => "clamp",
            Scheduling::Extrapolate => "extrapolate",
        }
    }
}

/// Parameters of the paper's dynamic unicycle with handle point (paper §V, docs/method.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnicycleParams {
    /// Mass `m` in kg.
    pub mass: f64,
    /// Moment of inertia `I` in kg·m².
    pub inertia: f64,
    /// Handle distance `d` in m.
    pub handle: f64,
    /// Scheduling range `[min, max]` of the lateral velocity `v_t` in m/s.
    pub theta_range: [f64; 2],
    /// Sampling time `T_s` in s (Euler discretization).
    pub ts: f64,
}

impl Default for UnicycleParams {
    /// The paper's values: m = 1, I = 1, d = 0.6, Θ = [−1, 1], Ts = 0.01 s.
    fn default() -> Self {
        UnicycleParams {
            mass: 1.0,
            inertia: 1.0,
            handle: 0.6,
            theta_range: [-1.0, 1.0],
            ts: 0.01,
        }
    }
}

/// A polytopic LPV agent model over a box scheduling set.
#[derive(Debug, Clone, PartialEq)]
pub struct LpvModel {
    /// Sampling time in seconds.
    pub ts: f64,
    /// Lower corner of `Θ` (one entry per scheduling variable).
    pub theta_min: Vec<f64>,
    /// Upper corner of `Θ`.
    pub theta_max: Vec<f64>,
    /// Matrices at the `2^nθ` vertices, in the vertex order of the module docs.
    pub vertices: Vec<VertexMatrices>,
    /// Scheduling map `θ = C_θ x` (nθ × nx).
    pub c_theta: DMatrix<f64>,
    /// Heading rate `c_φ` of the rotating output frame (`φ⁺ = φ + c_φᵀx`), if any.
    pub heading_rate: Option<DVector<f64>>,
}

/// Relative tolerance of the PBH rank tests of [`LpvModel::check_stabilizable`]:
/// after equilibrating the test matrix `M` (Sinkhorn–Knopp: every row, and
/// every column, to one common norm), it counts as rank deficient when its
/// smallest singular value is at most `PBH_TOL` times its largest.
///
/// Why a relative test after equilibration: the smallest singular value of
/// `M = [A − μI, B_u]` is the distance (in the 2-norm) from `M` to the nearest
/// matrix of lower rank, so `σ_min ≤ PBH_TOL·σ_max` says that a relative change
/// of the data by `PBH_TOL` makes the mode `μ` exactly uncontrollable. But that
/// distance depends on the units of states, inputs and outputs (a state
/// scaling `T A T⁻¹`, `T B_u` scales the rows and columns of `M` by diagonals);
/// the converged equilibration removes them: `D₁ M D₂` has the same equilibrated
/// form for every positive diagonal `D₁`, `D₂` (Sinkhorn–Knopp's fixed point is
/// unique for a matrix with total support, as the test matrices of a generic
/// model have), so the test gives the same answer for a model and its balanced
/// copy, or the model in other units. One pass of column then row scaling (the
/// test before) does not: on larger-campaign seed 754 (`C_y` × 1e6) it gave
/// 2.2e−12 in the model's units and passed in balanced ones; converged, both
/// give 6.4e−6 (`campaign::the_pbh_tests_do_not_depend_on_the_units`).
/// `1e−10` is far above f64 rounding (~1e−16 relative, times the SVD's small
/// dimension factor) and far below any mode that a controller could use: a
/// mode this close to uncontrollable needs gains of the order of `1/PBH_TOL`
/// times the data, beyond the radius `10⁸` of a Farkas proof
/// (docs/synthesis.md §1).
pub const PBH_TOL: f64 = 1e-10;

/// Sweeps of [`equilibrate`] at most (it converges in a few on the campaign's
/// models; a pattern without total support need not converge, and the test
/// then uses the scaling the sweeps reached).
const EQUILIBRATION_SWEEPS: usize = 100;

/// Scales the rows and columns of `m` by positive factors until every nonzero
/// row has unit norm and the nonzero columns' norms agree within 0.1 %
/// (Sinkhorn–Knopp on `|m_ij|²`; at most [`EQUILIBRATION_SWEEPS`] sweeps). The
/// fixed point does not depend on a prior diagonal scaling of rows or columns,
/// so neither does a rank decision taken on it. Zero rows and columns stay zero.
fn equilibrate(m: &mut DMatrix<nalgebra::Complex<f64>>) {
    for _ in 0..EQUILIBRATION_SWEEPS {
        for mut c in m.column_iter_mut() {
            let n = c.norm();
            if n > 0.0 {
                c /= nalgebra::Complex::new(n, 0.0);
            }
        }
        for mut r in m.row_iter_mut() {
            let n = r.norm();
            if n > 0.0 {
                r /= nalgebra::Complex::new(n, 0.0);
            }
        }
        let (lo, hi) = m
            .column_iter()
            .map(|c| c.norm())
            .filter(|&n| n > 0.0)
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), n| {
                (lo.min(n), hi.max(n))
            });
        if !(hi > lo * (1.0 + 1e-3)) {
            return;
        }
    }
}

/// The PBH rank decision: `Some((σ_min, σ_max))` when `m` (rows ≥ `rank`)
/// does not have rank `rank` within [`PBH_TOL`], after [`equilibrate`] (the
/// `rank`-th largest singular value against the largest).
fn rank_deficiency(mut m: DMatrix<nalgebra::Complex<f64>>, rank: usize) -> Option<(f64, f64)> {
    equilibrate(&mut m);
    let sv = m.singular_values();
    let hi = sv.iter().copied().fold(0.0, f64::max);
    if sv.len() < rank {
        return Some((0.0, hi));
    }
    let mut sorted: Vec<f64> = sv.iter().copied().collect();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let lo = sorted[rank - 1];
    (!(lo > PBH_TOL * hi)).then_some((lo, hi))
}

fn check_finite(name: &str, m: &DMatrix<f64>) -> Result<()> {
    if let Some(pos) = m.iter().position(|v| !v.is_finite()) {
        let (r, c) = (pos % m.nrows(), pos / m.nrows());
        return Err(Error::Model(format!(
            "{name} has a non-finite entry at row {}, column {}",
            r + 1,
            c + 1
        )));
    }
    Ok(())
}

fn check_shape(name: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(Error::Model(format!(
            "{name} is {}×{}, expected {rows}×{cols}",
            m.nrows(),
            m.ncols()
        )));
    }
    check_finite(name, m)
}

impl LpvModel {
    /// Builds a model from vertex matrices, validating every size and entry.
    ///
    /// Size: about 100 lines: one check per argument (ts, Θ, the vertex count,
    /// each vertex's shapes and entries, C_θ, the heading rate), in argument
    /// order, each with its own message.
    pub fn from_vertices(
        ts: f64,
        theta_min: Vec<f64>,
        theta_max: Vec<f64>,
        vertices: Vec<VertexMatrices>,
        c_theta: DMatrix<f64>,
        heading_rate: Option<DVector<f64>>,
    ) -> Result<Self> {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(Error::Model(format!("ts must be > 0 (got {ts})")));
        }
        let nth = theta_min.len();
        if nth == 0 {
            return Err(Error::Model(
                "theta_min is empty: at least one scheduling variable is needed".into(),
            ));
        }
        if theta_max.len() != nth {
            return Err(Error::Model(format!(
                "theta_min has {nth} entries but theta_max has {}",
                theta_max.len()
            )));
        }
        for j in 0..nth {
            let (lo, hi) = (theta_min[j], theta_max[j]);
            if !(lo.is_finite() && hi.is_finite()) {
                return Err(Error::Model(format!(
                    "scheduling variable {} has a non-finite bound",
                    j + 1
                )));
            }
            if lo >= hi {
                return Err(Error::Model(format!(
                    "scheduling variable {}: theta_min ({lo}) must be < theta_max ({hi})",
                    j + 1
                )));
            }
        }
        if nth > 16 {
            return Err(Error::Model(format!(
                "{nth} scheduling variables give 2^{nth} vertices: at most 16 are supported"
            )));
        }
        let s = 1usize << nth;
        if vertices.is_empty() {
            return Err(Error::Model("the vertex list is empty".into()));
        }
        if vertices.len() != s {
            return Err(Error::Model(format!(
                "{} vertices given, but {nth} scheduling variable(s) need 2^{nth} = {s}",
                vertices.len()
            )));
        }
        let v0 = &vertices[0];
        let nx = v0.a.nrows();
        let nu = v0.bu.ncols();
        let nw = v0.bw.ncols();
        let ny = v0.cy.nrows();
        if nx == 0 || nu == 0 || ny == 0 {
            return Err(Error::Model(format!(
                "empty dimensions: nx = {nx}, nu = {nu}, ny = {ny} (each must be ≥ 1)"
            )));
        }
        for (l, v) in vertices.iter().enumerate() {
            let l = l + 1;
            check_shape(&format!("A at vertex {l}"), &v.a, nx, nx)?;
            check_shape(&format!("Bu at vertex {l}"), &v.bu, nx, nu)?;
            check_shape(&format!("Bw at vertex {l}"), &v.bw, nx, nw)?;
            check_shape(&format!("Cy at vertex {l}"), &v.cy, ny, nx)?;
        }
        check_shape("scheduling map C_theta", &c_theta, nth, nx)?;
        if let Some(c) = &heading_rate {
            if c.len() != nx {
                return Err(Error::Model(format!(
                    "frame.heading_rate has {} entries, expected nx = {nx}",
                    c.len()
                )));
            }
            if c.iter().any(|v| !v.is_finite()) {
                return Err(Error::Model(
                    "frame.heading_rate has a non-finite entry".into(),
                ));
            }
            if !ny.is_multiple_of(2) {
                return Err(Error::Model(format!(
                    "a rotating frame acts on output pairs, but ny = {ny} is odd"
                )));
            }
        }
        Ok(LpvModel {
            ts,
            theta_min,
            theta_max,
            vertices,
            c_theta,
            heading_rate,
        })
    }

    /// Builds a model from the affine form `M(θ) = M_0 + Σ_j θ_j M_j`.
    ///
    /// `terms[0]` holds `M_0`, `terms[j]` the coefficient matrices of `θ_j`.
    pub fn from_affine(
        ts: f64,
        theta_min: Vec<f64>,
        theta_max: Vec<f64>,
        terms: Vec<VertexMatrices>,
        c_theta: DMatrix<f64>,
        heading_rate: Option<DVector<f64>>,
    ) -> Result<Self> {
        let nth = theta_min.len();
        if terms.len() != nth + 1 {
            return Err(Error::Model(format!(
                "the affine form needs {} terms (M0 and one per scheduling variable), got {}",
                nth + 1,
                terms.len()
            )));
        }
        let t0 = &terms[0];
        for (j, t) in terms.iter().enumerate() {
            let ok = t.a.shape() == t0.a.shape()
                && t.bu.shape() == t0.bu.shape()
                && t.bw.shape() == t0.bw.shape()
                && t.cy.shape() == t0.cy.shape();
            if !ok {
                return Err(Error::Model(format!(
                    "affine term {j} has matrix sizes different from term 0"
                )));
            }
        }
        if theta_max.len() != nth {
            return Err(Error::Model(format!(
                "theta_min has {nth} entries but theta_max has {}",
                theta_max.len()
            )));
        }
        let s = 1usize << nth.min(16);
        let mut vertices = Vec::with_capacity(s);
        for l in 0..s {
            let mut v = t0.clone();
            for j in 0..nth {
                let th = if l >> j & 1 == 1 {
                    theta_max[j]
                } else {
                    theta_min[j]
                };
                let t = &terms[j + 1];
                v.a += &t.a * th;
                v.bu += &t.bu * th;
                v.bw += &t.bw * th;
                v.cy += &t.cy * th;
            }
            vertices.push(v);
        }
        Self::from_vertices(ts, theta_min, theta_max, vertices, c_theta, heading_rate)
    }

    /// The paper's dynamic unicycle with handle point, Euler-discretized (docs/method.md §2).
    ///
    /// `x = (x̃^d, ỹ^d, v_n, v_t)`, `θ = v_t`, `c_φ = (0, 0, 0, Ts/d)`,
    /// `A(θ) = I + Ts·[[0, θ/d, 1, 0], [−θ/d, 0, 0, 1], 0, 0]`,
    /// `B_u = Ts·[[0,0],[0,0],[1/m,0],[0,d/I]]`, `B_w = Ts·I₄`, `C_y = [I₂ 0]`.
    pub fn unicycle(p: &UnicycleParams) -> Result<Self> {
        for (name, v) in [
            ("mass", p.mass),
            ("inertia", p.inertia),
            ("handle", p.handle),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Model(format!(
                    "unicycle {name} must be > 0 (got {v})"
                )));
            }
        }
        let ts = p.ts;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(Error::Model(format!("ts must be > 0 (got {ts})")));
        }
        let d = p.handle;
        let mut a0 = DMatrix::<f64>::identity(4, 4);
        a0[(0, 2)] = ts;
        a0[(1, 3)] = ts;
        let mut a1 = DMatrix::<f64>::zeros(4, 4);
        a1[(0, 1)] = ts / d;
        a1[(1, 0)] = -ts / d;
        let mut bu = DMatrix::<f64>::zeros(4, 2);
        bu[(2, 0)] = ts / p.mass;
        bu[(3, 1)] = ts * d / p.inertia;
        let bw = DMatrix::<f64>::identity(4, 4) * ts;
        let mut cy = DMatrix::<f64>::zeros(2, 4);
        cy[(0, 0)] = 1.0;
        cy[(1, 1)] = 1.0;
        let zero = |r, c| DMatrix::<f64>::zeros(r, c);
        let terms = vec![
            VertexMatrices { a: a0, bu, bw, cy },
            VertexMatrices {
                a: a1,
                bu: zero(4, 2),
                bw: zero(4, 4),
                cy: zero(2, 4),
            },
        ];
        let mut c_theta = DMatrix::<f64>::zeros(1, 4);
        c_theta[(0, 3)] = 1.0;
        let heading = DVector::from_vec(vec![0.0, 0.0, 0.0, ts / d]);
        Self::from_affine(
            ts,
            vec![p.theta_range[0]],
            vec![p.theta_range[1]],
            terms,
            c_theta,
            Some(heading),
        )
    }

    /// Re-validates a model whose public fields may have been changed after
    /// construction (sizes, finiteness, Θ).
    pub fn validate(&self) -> Result<()> {
        Self::from_vertices(
            self.ts,
            self.theta_min.clone(),
            self.theta_max.clone(),
            self.vertices.clone(),
            self.c_theta.clone(),
            self.heading_rate.clone(),
        )
        .map(|_| ())
    }

    /// The necessary conditions of the synthesis LMI, by PBH rank tests at every
    /// vertex `l` (see [`PBH_TOL`]): `(A^l, B_u^l)` is stabilizable
    /// (`rank [A^l − μI, B_u^l] = nx` for every eigenvalue `|μ| ≥ 1` of `A^l`), and
    /// the integral action can settle the outputs (`rank [[A^l − I, B_u^l],
    /// [C_y^l, 0]] = nx + ny`: no transmission zero at `z = 1`, so `nu ≥ ny`).
    ///
    /// Both are necessary: the LMI (M4i1) at vertex `l` certifies that the
    /// closed loop `[[A + B_u F_x, B_u F_ζ], [−λ C_y, I]]` (with the filter) is
    /// Schur, and at the eigenvalue `μ = 1` of the integrator the PBH test of that
    /// augmented pair is the second rank condition; at `μ ≠ 1` it is the first.
    /// Detectability of `(A, C_y)` is *not* necessary (the design is state
    /// feedback) and is not required.
    ///
    /// Errors ([`Error::Model`], bad input) name the vertex, the test, the
    /// eigenvalue and the numbers (smallest/largest singular value after
    /// equilibrating rows and columns, which does not change the rank).
    pub fn check_stabilizable(&self) -> Result<()> {
        use nalgebra::Complex;
        let (nx, nu, ny) = (self.nx(), self.nu(), self.ny());
        for (l, v) in self.vertices.iter().enumerate() {
            let vertex = l + 1;
            for mu in v.a.complex_eigenvalues().iter() {
                if mu.norm() < 1.0 {
                    continue;
                }
                let mut m = DMatrix::<Complex<f64>>::zeros(nx, nx + nu);
                for i in 0..nx {
                    for j in 0..nx {
                        m[(i, j)] = Complex::new(v.a[(i, j)], 0.0);
                    }
                    m[(i, i)] -= mu;
                    for j in 0..nu {
                        m[(i, nx + j)] = Complex::new(v.bu[(i, j)], 0.0);
                    }
                }
                if let Some((lo, hi)) = rank_deficiency(m, nx) {
                    return Err(Error::Model(format!(
                        "not stabilizable at vertex {vertex} (θ = {:?}): the PBH test \
                         rank [A − μI, B_u] = nx = {nx} fails at the eigenvalue μ = {:.6}{:+.6}i \
                         (|μ| = {:.6} ≥ 1): smallest/largest singular value {lo:.3e}/{hi:.3e} \
                         ≤ {PBH_TOL:e} after equilibrating rows and columns. No gains can make this \
                         mode decay, so the LMI has no solution: check B_u at that vertex",
                        self.vertex_theta(l),
                        mu.re,
                        mu.im,
                        mu.norm()
                    )));
                }
            }
            let mut m = DMatrix::<Complex<f64>>::zeros(nx + ny, nx + nu);
            for i in 0..nx {
                for j in 0..nx {
                    let d = if i == j { 1.0 } else { 0.0 };
                    m[(i, j)] = Complex::new(v.a[(i, j)] - d, 0.0);
                }
                for j in 0..nu {
                    m[(i, nx + j)] = Complex::new(v.bu[(i, j)], 0.0);
                }
            }
            for i in 0..ny {
                for j in 0..nx {
                    m[(nx + i, j)] = Complex::new(v.cy[(i, j)], 0.0);
                }
            }
            if let Some((lo, hi)) = rank_deficiency(m, nx + ny) {
                let why = if nu < ny {
                    format!(": nu = {nu} inputs cannot steer ny = {ny} outputs independently")
                } else {
                    String::new()
                };
                return Err(Error::Model(format!(
                    "the outputs cannot be regulated at vertex {vertex} (θ = {:?}): the PBH test \
                     rank [[A − I, B_u], [C_y, 0]] = nx + ny = {} of the integral action (μ = 1) \
                     fails{why}: smallest/largest singular value {lo:.3e}/{hi:.3e} ≤ {PBH_TOL:e} \
                     after equilibrating rows and columns. The integrator states ζ cannot be \
                     stabilized, so the LMI has no solution: check B_u and C_y at that vertex",
                    self.vertex_theta(l),
                    nx + ny
                )));
            }
        }
        Ok(())
    }

    /// State dimension `nx`.
    pub fn nx(&self) -> usize {
        self.vertices[0].a.nrows()
    }
    /// Input dimension `nu`.
    pub fn nu(&self) -> usize {
        self.vertices[0].bu.ncols()
    }
    /// Disturbance dimension `nw`.
    pub fn nw(&self) -> usize {
        self.vertices[0].bw.ncols()
    }
    /// Output dimension `ny`.
    pub fn ny(&self) -> usize {
        self.vertices[0].cy.nrows()
    }
    /// Number of scheduling variables `nθ`.
    pub fn ntheta(&self) -> usize {
        self.theta_min.len()
    }
    /// Number of vertices `s = 2^nθ`.
    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }
    /// Whether the model has a rotating output frame.
    pub fn has_frame(&self) -> bool {
        self.heading_rate.is_some()
    }

    /// The scheduling vector of vertex `l` (vertex order of the module docs).
    pub fn vertex_theta(&self, l: usize) -> Vec<f64> {
        (0..self.ntheta())
            .map(|j| {
                if l >> j & 1 == 1 {
                    self.theta_max[j]
                } else {
                    self.theta_min[j]
                }
            })
            .collect()
    }

    /// `θ = C_θ x` (docs/method.md §1), written into `theta`.
    pub(crate) fn scheduling_into(&self, x: &[f64], theta: &mut [f64]) {
        let c = &self.c_theta;
        for (j, th) in theta.iter_mut().enumerate() {
            let mut s = 0.0;
            for (k, xk) in x.iter().enumerate() {
                s += c[(j, k)] * xk;
            }
            *th = s;
        }
    }

    /// Whether `θ` lies in `Θ` (the boundary is inside).
    pub fn contains(&self, theta: &[f64]) -> bool {
        theta
            .iter()
            .zip(self.theta_min.iter().zip(&self.theta_max))
            .all(|(t, (lo, hi))| *t >= *lo && *t <= *hi)
    }

    /// Multilinear convex coordinates `α_l(θ)` (eq. (3)), written into `alpha`
    /// (length `s`). With `clamp`, `θ` is first clipped to `Θ`; without, the
    /// coordinates extrapolate (they still sum to one but may be negative).
    pub fn convex_coordinates_into(&self, theta: &[f64], clamp: bool, alpha: &mut [f64]) {
        let nth = self.ntheta();
        for (l, a) in alpha.iter_mut().enumerate() {
            let mut prod = 1.0;
            for j in 0..nth {
                let (lo, hi) = (self.theta_min[j], self.theta_max[j]);
                let mut th = theta[j];
                if clamp {
                    th = th.clamp(lo, hi);
                }
                let up = (th - lo) / (hi - lo);
                prod *= if l >> j & 1 == 1 { up } else { 1.0 - up };
            }
            *a = prod;
        }
    }

    /// Convenience wrapper of [`Self::convex_coordinates_into`].
    pub fn convex_coordinates(&self, theta: &[f64], clamp: bool) -> Vec<f64> {
        let mut a = vec![0.0; self.n_vertices()];
        self.convex_coordinates_into(theta, clamp, &mut a);
        a
    }

    /// The model matrices at `θ` (extension outside `Θ`, as the plant uses them).
    pub fn matrices_at(&self, theta: &[f64]) -> VertexMatrices {
        let alpha = self.convex_coordinates(theta, false);
        let v0 = &self.vertices[0];
        let mut m = VertexMatrices {
            a: DMatrix::zeros(v0.a.nrows(), v0.a.ncols()),
            bu: DMatrix::zeros(v0.bu.nrows(), v0.bu.ncols()),
            bw: DMatrix::zeros(v0.bw.nrows(), v0.bw.ncols()),
            cy: DMatrix::zeros(v0.cy.nrows(), v0.cy.ncols()),
        };
        for (al, v) in alpha.iter().zip(&self.vertices) {
            m.a += &v.a * *al;
            m.bu += &v.bu * *al;
            m.bw += &v.bw * *al;
            m.cy += &v.cy * *al;
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unicycle_matches_spec_matrices() {
        let m = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        assert_eq!(
            (m.nx(), m.nu(), m.nw(), m.ny(), m.n_vertices()),
            (4, 2, 4, 2, 2)
        );
        let a = m.matrices_at(&[0.3]).a;
        assert!((a[(0, 1)] - 0.01 * 0.3 / 0.6).abs() < 1e-15);
        assert!((a[(1, 0)] + 0.01 * 0.3 / 0.6).abs() < 1e-15);
        assert!((a[(0, 2)] - 0.01).abs() < 1e-15);
        assert_eq!(m.vertices[1].bu[(3, 1)], 0.01 * 0.6);
        assert_eq!(m.vertex_theta(0), vec![-1.0]);
        assert_eq!(m.vertex_theta(1), vec![1.0]);
    }

    #[test]
    fn convex_coordinates_clamp_and_extrapolate() {
        let m = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        assert_eq!(m.convex_coordinates(&[0.5], true), vec![0.25, 0.75]);
        assert_eq!(m.convex_coordinates(&[3.0], true), vec![0.0, 1.0]);
        assert_eq!(m.convex_coordinates(&[3.0], false), vec![-1.0, 2.0]);
        // The affine extension reproduces A(θ) exactly outside Θ.
        let a = m.matrices_at(&[3.0]).a;
        assert!((a[(0, 1)] - 0.01 * 3.0 / 0.6).abs() < 1e-15);
    }

    #[test]
    fn multilinear_coordinates_sum_to_one() {
        let z = |r, c| DMatrix::<f64>::zeros(r, c);
        let v = VertexMatrices {
            a: z(1, 1),
            bu: z(1, 1),
            bw: z(1, 1),
            cy: z(1, 1),
        };
        let m = LpvModel::from_vertices(
            1.0,
            vec![0.0, -1.0],
            vec![1.0, 1.0],
            vec![v.clone(), v.clone(), v.clone(), v],
            z(2, 1),
            None,
        )
        .unwrap();
        let a = m.convex_coordinates(&[0.25, 0.5], true);
        assert!((a.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        // vertex 3 = (max, max): 0.25 * 0.75
        assert!((a[3] - 0.25 * 0.75).abs() < 1e-15);
        assert_eq!(m.vertex_theta(2), vec![0.0, 1.0]);
    }

    #[test]
    fn bad_models_are_rejected_with_names() {
        let p = UnicycleParams {
            theta_range: [1.0, -1.0],
            ..Default::default()
        };
        let e = LpvModel::unicycle(&p).unwrap_err().to_string();
        assert!(e.contains("theta_min"), "{e}");
        let mut m = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        m.vertices[1].a[(2, 2)] = f64::NAN;
        let e = LpvModel::from_vertices(
            m.ts,
            m.theta_min.clone(),
            m.theta_max.clone(),
            m.vertices.clone(),
            m.c_theta.clone(),
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("A at vertex 2") && e.contains("row 3"), "{e}");
        let e = LpvModel::from_vertices(
            m.ts,
            m.theta_min.clone(),
            m.theta_max.clone(),
            vec![],
            m.c_theta.clone(),
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("empty"), "{e}");
    }
}
