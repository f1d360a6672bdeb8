//! A certified H∞ norm of a stable discrete-time system `G(z) = C (zI − A)⁻¹ B`.
//!
//! [`hinf_norm`] returns an interval `[lower, upper]` that contains `‖G‖∞ =
//! max_ω σ_max(G(e^{jω}))`, with its relative width `upper/lower − 1` below a
//! requested tolerance (or, if rounding forbids that, the width actually reached).
//!
//! # Why the interval is proven
//!
//! **Lower bound.** `lower` is `σ_max(G(e^{jω}))` evaluated at one frequency `ω`
//! (reported), so `lower ≤ ‖G‖∞` (up to the rounding of one complex LU solve and
//! one SVD).
//!
//! **Upper bound.** Pick a frequency `ω∞` (below) and let `φ = ω∞ − π`. With
//! `A' = e^{−jφ}A`, `B' = e^{−jφ}B`, `G(e^{jφ}w) = C (wI − A')⁻¹ B'`, and the Cayley
//! map `w = (1 + s)/(1 − s)` sends the imaginary axis `s = jν` onto the unit
//! circle minus `w = −1` (`ω = φ + 2·atan ν`, every frequency but `ω∞`) and the
//! open left half-plane into the open unit disc. With `A` Schur (`ρ(A) < 1`,
//! checked first) `−1` is not an eigenvalue of `A'`, so `I + A'` is invertible and
//!
//! ```text
//! A_c = (I + A')⁻¹ (A' − I),  B_c = √2 (I + A')⁻¹ B',  C_c = √2 C (I + A')⁻¹,  D_c = −C (I + A')⁻¹ B'
//! ```
//!
//! is a (complex) continuous-time realization with `G_c(s) = G(e^{jφ}(1 + s)/(1 − s))`:
//! the same values on the boundary (`D_c = G(e^{jω∞})`), hence the same H∞ norm,
//! and `A_c` is Hurwitz (its eigenvalues are `(a − 1)/(a + 1)` for the eigenvalues
//! `a` of `A'`). For `γ > σ_max(D_c)` let `R = γ²I − D_cᴴD_c` and
//!
//! ```text
//! H(γ) = ⎡ A_c + B_c R⁻¹ D_cᴴ C_c              B_c R⁻¹ B_cᴴ             ⎤
//!        ⎣ −C_cᴴ (I + D_c R⁻¹ D_cᴴ) C_c        −(A_c + B_c R⁻¹ D_cᴴ C_c)ᴴ ⎦
//! ```
//!
//! (Boyd, Balakrishnan & Kabamba 1989): for real `ν`, `jν` is an eigenvalue of
//! `H(γ)` if and only if `γ` is a singular value of `G_c(jν)`. Since `σ_max(G_c(jν))`
//! is continuous in `ν`, tends to `σ_max(D_c) < γ` as `ν → ±∞` and is below `γ`
//! there, `‖G‖∞ ≥ γ` would make `σ_max = γ` at some finite `ν`: an imaginary
//! eigenvalue. So **no eigenvalue of `H(γ)` on the imaginary axis proves
//! `‖G‖∞ < γ`**, and `upper` is such a `γ`.
//!
//! `ω∞` is the grid frequency farthest from `A`'s spectrum (largest
//! `σ_min(e^{jω}I − A)`) among those with gain ≤ 0.9·`lower`: `R` is then well
//! conditioned and `(I + A')⁻¹` small. (The plain map, `ω∞ = π`, made `‖H‖` ≈ 4·10¹²
//! on the paper's closed loop, whose peak is at ω = 3.134, and no test decisive
//! below a relative width of 10⁻¹.)
//!
//! # Eigenvalues near the axis
//!
//! The eigenvalues are computed in floating point (Francis QR on the Hessenberg
//! form via nalgebra's real Schur decomposition, a backward-stable method: the
//! computed values are exact for some `H + E` with `‖E‖ ≲ p(n)·u·‖H‖`, `u` the unit
//! round-off). A simple exact eigenvalue `μ` moves by at most `κ(μ)·‖E‖` to first
//! order, `κ(μ) = 1/|yᴴx|` with unit left and right eigenvectors. So a computed
//! eigenvalue counts as "off the axis" only if `|Re μ| > δ(μ)` with the margin
//!
//! ```text
//! δ(μ) = MARGIN_FACTOR · 2n · u · ‖H‖_F · κ(μ),     MARGIN_FACTOR = 10,
//! ```
//!
//! (`2n` the size of `H`, which is first balanced by a diagonal similarity of
//! powers of two: the same eigenvalues exactly, a smaller `‖H‖`), `κ(μ)` estimated from the smallest singular triplet of `H − μI` (its left and
//! right singular vectors are the eigenvectors of the nearby matrix that has `μ`
//! exactly). Every eigenvalue within its margin is treated as if it were on the
//! axis: it is never taken as evidence for an upper bound, only as a candidate
//! frequency for the lower bound. The conservative side of a doubtful call is
//! thus always a wider interval, never a false claim; when the candidates do not
//! raise the lower bound, the tested `γ` is moved up (the relative gap ×10 per
//! round, up to [`MAX_WIDTH`]) until the test is decisive. The state of `(A, B, C)`
//! is balanced the same way first (exact, same transfer function). The margin is
//! a first-order bound: it makes a false "no crossing" require a backward error
//! ten times the usual `2n·u·‖H‖` or a second-order effect beyond `κ·‖E‖`; it is
//! not an interval-arithmetic proof. Measured: the paper gains' interval has a
//! relative width ≤ 10⁻⁹ (`cargo test --release -p etfc --test it verify::
//! the_paper_gains`); a pole pair at radius 1 − 10⁻⁶ gets ≈ 1 %.
//!
//! # The iteration (Bruinsma–Steinbuch)
//!
//! Start with the largest `σ_max` over a frequency grid, `ω = 0`, `ω = π` and the
//! angles of `A`'s eigenvalues (a lightly damped pole's peak lies near its angle).
//! Then repeat: test `γ = lower·(1 + width)`; if no eigenvalue is near the axis,
//! stop with `upper = γ`; otherwise evaluate `σ_max` at the candidate frequencies
//! and at the midpoints between consecutive ones (between two crossings of level
//! `γ` lies a frequency where `σ_max > γ`), and raise `lower` to the best value. The
//! lower bound converges quadratically to the norm.

use nalgebra::{Complex, DMatrix};

/// Safety factor of the eigenvalue margin (module documentation).
pub(crate) const MARGIN_FACTOR: f64 = 10.0;

/// The largest relative width tried before giving up (then `upper = ∞`).
pub const MAX_WIDTH: f64 = 1.0;

/// A certified enclosure of the H∞ norm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfBound {
    /// `σ_max(G(e^{jω}))` at `omega`: a lower bound of the norm.
    pub lower: f64,
    /// A `γ` at which the Hamiltonian test found no eigenvalue on the imaginary
    /// axis (with the margin of the module documentation): an upper bound. `∞` if
    /// `A` is not Schur or no width up to [`MAX_WIDTH`] was decisive.
    pub upper: f64,
    /// The frequency (rad/sample, in `[0, π]`) of `lower`.
    pub omega: f64,
    /// Hamiltonian eigenvalue tests performed.
    pub tests: usize,
}

impl HinfBound {
    /// `upper/lower − 1` (`∞` without an upper bound, `0` for a zero system).
    pub fn rel_width(&self) -> f64 {
        if self.upper == 0.0 {
            0.0
        } else {
            self.upper / self.lower - 1.0
        }
    }
}

/// `σ_max(C (e^{jω} I − A)⁻¹ B)` (`∞` where `e^{jω}I − A` is singular).
pub fn sigma_max_at(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, w: f64) -> f64 {
    let n = a.nrows();
    let z = Complex::new(w.cos(), w.sin());
    let m = DMatrix::from_fn(n, n, |i, j| {
        let d = if i == j { z } else { Complex::new(0.0, 0.0) };
        d - Complex::new(a[(i, j)], 0.0)
    });
    let bc = b.map(|x| Complex::new(x, 0.0));
    let Some(x) = m.lu().solve(&bc) else {
        return f64::INFINITY;
    };
    let g = c.map(|x| Complex::new(x, 0.0)) * x;
    g.svd(false, false)
        .singular_values
        .iter()
        .copied()
        .fold(0.0, f64::max)
}

fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    crate::synthesis::check::spectral_radius(a)
}

/// Diagonal `d` (powers of two) such that `D⁻¹ A D` has rows and columns of
/// comparable norms (Parlett–Reinsch balancing, off-diagonal 1-norms).
fn balance(a: &DMatrix<f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut d = vec![1.0f64; n];
    let mut m = a.clone();
    for _ in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            let s = c + r;
            let (mut c2, mut r2) = (c, r);
            while c2 < r2 / 2.0 {
                c2 *= 2.0;
                r2 /= 2.0;
                f *= 2.0;
            }
            while c2 >= r2 * 2.0 {
                c2 /= 2.0;
                r2 *= 2.0;
                f /= 2.0;
            }
            if (c2 + r2) < 0.95 * s {
                done = false;
                d[i] *= f;
                // Column i times f, row i divided by f: D⁻¹ A D with D_ii = f.
                for j in 0..n {
                    m[(j, i)] *= f;
                    m[(i, j)] /= f;
                }
            }
        }
        if done {
            break;
        }
    }
    d
}

type C64 = Complex<f64>;

/// The Cayley-transformed realization `(A_c, B_c, C_c, D_c)` (complex).
type Realization = (DMatrix<C64>, DMatrix<C64>, DMatrix<C64>, DMatrix<C64>);

/// The realization of `G(e^{jφ}·(1 + s)/(1 − s))`: with `A' = e^{−jφ}A`,
/// `B' = e^{−jφ}B`, `G(e^{jφ}w) = C (wI − A')⁻¹ B'`, then the plain Cayley map
/// `w = (1 + s)/(1 − s)`. `None` if `I + A'` is singular in floating point.
fn cayley(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, phi: f64) -> Option<Realization> {
    let n = a.nrows();
    let rot = Complex::new(phi.cos(), -phi.sin());
    let ar = a.map(|x| rot * x);
    let br = b.map(|x| rot * x);
    let cr = c.map(|x| Complex::new(x, 0.0));
    let id = DMatrix::<C64>::identity(n, n);
    let inv = (&id + &ar).lu().try_inverse()?;
    if inv.iter().any(|x| !x.re.is_finite() || !x.im.is_finite()) {
        return None;
    }
    let s2 = Complex::new(std::f64::consts::SQRT_2, 0.0);
    let ac = &inv * (&ar - &id);
    let bc = &inv * &br * s2;
    let cc = &cr * &inv * s2;
    let dc = -(&cr * &inv * &br);
    Some((ac, bc, cc, dc))
}

/// The Hamiltonian `H(γ)`, `None` if `γ²I − D_cᴴD_c` is not positive definite.
fn hamiltonian(r: &Realization, gamma: f64) -> Option<DMatrix<C64>> {
    let (ac, bc, cc, dc) = r;
    let n = ac.nrows();
    let m = bc.ncols();
    let p = cc.nrows();
    let g2 = Complex::new(gamma * gamma, 0.0);
    let rr = DMatrix::<C64>::identity(m, m) * g2 - dc.adjoint() * dc;
    let chol = rr.cholesky()?;
    let rinv = chol.inverse();
    let f = ac + bc * &rinv * dc.adjoint() * cc;
    let g = bc * &rinv * bc.adjoint();
    let q = -(cc.adjoint() * (DMatrix::<C64>::identity(p, p) + dc * &rinv * dc.adjoint()) * cc);
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(&f);
    h.view_mut((0, n), (n, n)).copy_from(&g);
    h.view_mut((n, 0), (n, n)).copy_from(&q);
    h.view_mut((n, n), (n, n)).copy_from(&(-f.adjoint()));
    h.iter()
        .all(|x| x.re.is_finite() && x.im.is_finite())
        .then_some(h)
}

/// The frequencies `ν` (signed) of the eigenvalues of `h` that are on the
/// imaginary axis or within their margin of it; `None` if the eigenvalues could
/// not be computed (then nothing is proven).
fn near_axis(h: &DMatrix<C64>) -> Option<Vec<f64>> {
    let n2 = h.nrows();
    // Balance H itself (powers of two: the same eigenvalues, exactly), so that
    // ‖H‖ in the margin is not inflated by badly scaled states.
    let d = balance(&h.map(|z| z.norm()));
    let h = &DMatrix::from_fn(n2, n2, |i, j| h[(i, j)] * (d[j] / d[i]));
    let schur = nalgebra::Schur::try_new(h.clone(), f64::EPSILON, 100_000)?;
    let eig = schur.eigenvalues()?;
    let hn = h.norm();
    let e = (n2 as f64) * f64::EPSILON * hn;
    let mut out = Vec::new();
    for mu in eig.iter() {
        if !mu.re.is_finite() || !mu.im.is_finite() {
            return None;
        }
        let mut shifted = h.clone();
        for i in 0..n2 {
            shifted[(i, i)] -= mu;
        }
        let svd = shifted.svd(true, true);
        let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
            out.push(mu.im);
            continue;
        };
        let k = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)?;
        let y = u.column(k);
        // The right singular vector is the k-th row of Vᴴ, conjugated.
        let x = vt.row(k).map(|z| z.conj()).transpose();
        let yx = y.dotc(&x).norm();
        let kappa = if yx > 0.0 { 1.0 / yx } else { f64::INFINITY };
        if !(mu.re.abs() > MARGIN_FACTOR * e * kappa) {
            out.push(mu.im);
        }
    }
    Some(out)
}

/// A certified enclosure of `‖C (zI − A)⁻¹ B‖∞` on the unit circle, with relative
/// width at most `tol` where rounding allows (module documentation). `grid`
/// frequencies on `[0, π]` seed the lower bound. If `A` is not Schur the norm is
/// not finite: `upper = ∞`.
///
/// Size: about 130 lines: the lower bound (grid, pole angles), the balancing and
/// Cayley transform, then the bisection on the Hamiltonian test, in the order of
/// the module documentation; each stage feeds the next one's bracket.
pub fn hinf_norm(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    grid: usize,
    tol: f64,
) -> HinfBound {
    let pi = std::f64::consts::PI;
    let mut best = (0.0f64, 0.0f64);
    let try_w = |w: f64, best: &mut (f64, f64)| {
        let w = w.clamp(0.0, pi);
        let g = sigma_max_at(a, b, c, w);
        if g > best.0 || g.is_nan() {
            *best = (if g.is_nan() { f64::INFINITY } else { g }, w);
        }
    };
    try_w(0.0, &mut best);
    try_w(pi, &mut best);
    let grid = grid.max(1);
    for k in 1..grid {
        try_w(pi * k as f64 / grid as f64, &mut best);
    }
    let rho = spectral_radius(a);
    let unbounded = |best: (f64, f64), tests| HinfBound {
        lower: best.0,
        upper: f64::INFINITY,
        omega: best.1,
        tests,
    };
    if !(rho < 1.0) {
        return unbounded(best, 0);
    }
    if let Some(s) = nalgebra::Schur::try_new(a.clone(), f64::EPSILON, 100_000) {
        for z in s.complex_eigenvalues().iter() {
            try_w(z.im.atan2(z.re).abs(), &mut best);
        }
    }
    if best.0 == 0.0 {
        // G(1) = G(−1) = 0 and zero at every pole angle and grid point: test a
        // tiny γ all the same (the Hamiltonian needs γ > 0).
        best.0 = f64::MIN_POSITIVE;
    }
    if !best.0.is_finite() {
        return unbounded(best, 0);
    }
    // Balance the state (exact: powers of two), then the Cayley transform.
    let d = balance(a);
    let n = a.nrows();
    let ab = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * d[j] / d[i]);
    let bb = DMatrix::from_fn(n, b.ncols(), |i, j| b[(i, j)] / d[i]);
    let cb = DMatrix::from_fn(c.nrows(), n, |i, j| c[(i, j)] * d[j]);
    // The point at infinity of the Cayley map, ω∞, goes where the gain is low:
    // `D_c = G(e^{jω∞})` is then small and `γ²I − D_cᴴD_c` well conditioned (with
    // ω∞ = π and a peak near π, `H` would have entries ~ 1/(γ − σ(π))).
    // Among the grid points where the gain is at most 0.9·lower, the one farthest
    // from A's spectrum (largest σ_min(e^{jω}I − A)): `(I + A')⁻¹` is then small too.
    let dist = |w: f64| {
        let z = Complex::new(w.cos(), w.sin());
        let m = DMatrix::from_fn(n, n, |i, j| {
            let d = if i == j { z } else { Complex::new(0.0, 0.0) };
            d - Complex::new(a[(i, j)], 0.0)
        });
        m.singular_values()
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
    };
    let w_inf = (0..=grid)
        .map(|k| pi * k as f64 / grid as f64)
        .filter(|&w| sigma_max_at(a, b, c, w) <= 0.9 * best.0)
        .map(|w| (dist(w), w))
        .max_by(|x, y| x.0.total_cmp(&y.0))
        .map(|x| x.1)
        .unwrap_or_else(|| {
            (0..=grid)
                .map(|k| pi * k as f64 / grid as f64)
                .map(|w| (sigma_max_at(a, b, c, w), w))
                .min_by(|x, y| x.0.total_cmp(&y.0))
                .map(|x| x.1)
                .unwrap_or(pi)
        });
    let phi = w_inf - pi;
    let Some(real) = cayley(&ab, &bb, &cb, phi) else {
        return unbounded(best, 0);
    };
    let tol = if tol > 0.0 { tol } else { 1e-10 };
    let mut width = tol;
    let mut tests = 0;
    while width <= MAX_WIDTH && tests < 200 {
        let gamma = best.0 * (1.0 + width);
        tests += 1;
        let nus = match hamiltonian(&real, gamma).and_then(|h| near_axis(&h)) {
            Some(v) => v,
            None => {
                width *= 10.0;
                continue;
            }
        };
        if nus.is_empty() {
            return HinfBound {
                lower: best.0,
                upper: gamma,
                omega: best.1,
                tests,
            };
        }
        // ω = φ + 2·atan ν, folded into [0, π] (G is real: σ(G(e^{−jω})) = σ(G(e^{jω}))).
        let fold = |w: f64| {
            let w = w.rem_euclid(2.0 * pi);
            if w > pi {
                2.0 * pi - w
            } else {
                w
            }
        };
        let mut ws: Vec<f64> = nus.iter().map(|nu| phi + 2.0 * nu.atan()).collect();
        ws.sort_by(|x, y| x.total_cmp(y));
        let before = best.0;
        for k in 0..ws.len() {
            try_w(fold(ws[k]), &mut best);
            if k + 1 < ws.len() {
                try_w(fold(0.5 * (ws[k] + ws[k + 1])), &mut best);
            }
        }
        if !(best.0 > before * (1.0 + 0.5 * width)) {
            // The candidates did not rise above the tested level (near-axis
            // eigenvalues that are not crossings, or rounding): test higher.
            width *= 10.0;
        }
    }
    unbounded(best, tests)
}
