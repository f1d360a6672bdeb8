//! λ2 and λN of a large sparse Laplacian by the Lanczos iteration.
//!
//! # Method
//!
//! One symmetric Lanczos run on `L` restricted to `1⊥` (the start vector and every
//! new Lanczos vector are projected onto `1⊥`, i.e. the constant vector `1/√N`,
//! `L·1 = 0`, is deflated explicitly at each step). Both ends of the spectrum of
//! `L|1⊥` are `λ2` and `λN`, and Lanczos approximates both extremes at once.
//!
//! No reorthogonalization is done against the earlier Lanczos vectors (memory stays
//! at a few vectors of length `N`, each step costs one sparse product and `O(N)`):
//! loss of orthogonality only produces duplicate ("ghost") copies of converged
//! Ritz values, which does not disturb the extreme ones (Paige). The deflation of
//! `1` is the one reorthogonalization that matters — without it rounding errors
//! along `1` grow like the Lanczos polynomial at 0 and a spurious Ritz value near
//! 0 would appear.
//!
//! Convergence is judged on the residual `‖L v − λ v‖` of unit Ritz vectors:
//! 1. The recurrence runs and, every step at first and then every `max(4, k/64)`
//!    steps, the extreme eigenvalues `θ` of the tridiagonal `T_k` are found by
//!    bisection on Sturm counts (warm-started from the previous check: by
//!    interlacing the smallest Ritz value only decreases, the largest only
//!    increases) and their eigenvectors `s` by inverse iteration. The residual
//!    estimate is `β_k·|s_k| + ‖T_k s − θ s‖`; in exact arithmetic `β_k·|s_k|` is
//!    exactly `‖L V s − θ V s‖`, and in floating point it stays within `O(ε‖L‖)`
//!    of it (Paige) — the criterion used by ARPACK and most Lanczos codes. By
//!    default the run stops when both estimates are `≤ tol·λN` and returns the
//!    Ritz values.
//! 2. With `verify`, the run continues to `tol·λN / 2`, then a second pass
//!    regenerates the same Lanczos vectors (the recurrence is deterministic, so
//!    bit-identical), forms the Ritz vectors `v = V s`, and returns their Rayleigh
//!    quotients and true residuals `‖L v − ρ v‖ / ‖v‖`. An end whose true residual
//!    exceeds `tol·λN` has its target lowered tenfold and the first pass resumes
//!    (at most four times). This doubles the work.
//!
//! A residual `r` guarantees an eigenvalue within `r` of the Ritz value (and, with a
//! gap `δ` to the next eigenvalue, within `r²/δ`; in practice the Ritz values are
//! exact to a few ulps well before the residual criterion is met). The iteration is
//! bounded by `max_iter` steps; running out is an error. If the Krylov space is
//! exhausted (`β_k ≈ 0`, e.g. a graph with few distinct eigenvalues) the Ritz
//! values are exact and the run stops.
//!
//! Cost per step: one sparse product (`u32` column indices; no weights stored
//! when all weights are equal), its rows in parallel chunks on rayon's pool for
//! large `N` (the random gathers of `x` are most of the time), and two passes
//! over `O(N)` vectors on the calling thread. Sums use four interleaved
//! accumulators in a fixed order, so results are deterministic and do not
//! depend on the number of threads.

use crate::prefetch::{prefetch, PREFETCH_AHEAD};

/// Sum of `f(i)` for `i < len` with four interleaved accumulators (fixed order).
#[inline]
fn lane_sum(len: usize, mut f: impl FnMut(usize) -> f64) -> f64 {
    let mut acc = [0.0f64; 4];
    for i in 0..len {
        acc[i & 3] += f(i);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// The Laplacian in compact CSR form, `y = D x − W x`.
pub(super) struct Laplacian {
    /// Row starts into `col` / `val` (length `n + 1`).
    start: Vec<usize>,
    /// Column indices (`u32` to shrink the memory traffic of the product).
    col: Vec<u32>,
    /// Edge weights, or empty when every edge has weight `uniform`.
    val: Vec<f64>,
    /// The common edge weight when `val` is empty.
    uniform: f64,
    /// Weighted degrees (the diagonal).
    diag: Vec<f64>,
}

impl Laplacian {
    /// From a graph's CSR adjacency (`adj[start[i]..start[i+1]]` = neighbors of `i`).
    pub(super) fn new(
        start: &[usize],
        adj: &[(usize, f64)],
        degree: &[f64],
        uniform: Option<f64>,
    ) -> Self {
        // In huge pages (crate::hugepage): the product gathers `x[col]` at random.
        let mut col = Vec::with_capacity(adj.len());
        let mut val = Vec::with_capacity(if uniform.is_some() { 0 } else { adj.len() });
        crate::hugepage::advise(&mut col);
        crate::hugepage::advise(&mut val);
        for &(j, w) in adj {
            col.push(j as u32);
            if uniform.is_none() {
                val.push(w);
            }
        }
        Laplacian {
            start: crate::hugepage::copied(start),
            col,
            val,
            uniform: uniform.unwrap_or(0.0),
            diag: crate::hugepage::copied(degree),
        }
    }

    fn n(&self) -> usize {
        self.diag.len()
    }

    /// `y = L x`; returns `xᵀ L x`.
    ///
    /// Above [`PARALLEL_MIN_ROWS`] rows the rows are computed on rayon's pool in
    /// fixed chunks; every row is the same sum either way and `xᵀLx` is summed
    /// afterwards in row order, so the result does not depend on the threads.
    fn apply(&self, x: &[f64], y: &mut [f64]) -> f64 {
        use rayon::prelude::*;
        let n = self.n();
        if n >= PARALLEL_MIN_ROWS && rayon::current_num_threads() > 1 {
            y.par_chunks_mut(ROW_CHUNK)
                .enumerate()
                .for_each(|(c, yc)| self.rows(c * ROW_CHUNK, x, yc));
        } else {
            self.rows(0, x, y);
        }
        let mut acc = [0.0f64; 4];
        for (k, (&yk, &xk)) in y.iter().zip(x).enumerate() {
            acc[k & 3] += yk * xk;
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3])
    }

    /// The rows `i0 .. i0 + y.len()` of `y = L x`.
    #[inline]
    fn rows(&self, i0: usize, x: &[f64], y: &mut [f64]) {
        let m = y.len();
        let rows = self.start[i0..=i0 + m].windows(2);
        let diag = &self.diag[i0..i0 + m];
        let xs = &x[i0..i0 + m];
        // The entries of x that row k + PREFETCH_AHEAD reads, requested
        // while row k is summed (random columns: memory latency at 10^6).
        let ahead = |k: usize| {
            if let Some(r) = self.start.get(k + PREFETCH_AHEAD..=k + PREFETCH_AHEAD + 1) {
                for &j in &self.col[r[0]..r[1]] {
                    prefetch(x, j as usize);
                }
            }
        };
        if self.val.is_empty() {
            let w = self.uniform;
            for (k, (((yk, r), &d), &xk)) in y.iter_mut().zip(rows).zip(diag).zip(xs).enumerate() {
                ahead(i0 + k);
                let s: f64 = self.col[r[0]..r[1]].iter().map(|&j| x[j as usize]).sum();
                *yk = d * xk - w * s;
            }
        } else {
            for (k, (((yk, r), &d), &xk)) in y.iter_mut().zip(rows).zip(diag).zip(xs).enumerate() {
                ahead(i0 + k);
                let s: f64 = self.col[r[0]..r[1]]
                    .iter()
                    .zip(&self.val[r[0]..r[1]])
                    .map(|(&j, &w)| w * x[j as usize])
                    .sum();
                *yk = d * xk - s;
            }
        }
    }
}

/// From this many rows on, [`Laplacian::apply`] runs in parallel chunks.
const PARALLEL_MIN_ROWS: usize = 32_768;

/// Rows per parallel chunk of [`Laplacian::apply`].
const ROW_CHUNK: usize = 8192;

/// What [`extremes`] found.
pub(super) struct Extremes {
    pub lambda2: f64,
    pub lambda_n: f64,
    pub residual2: f64,
    pub residual_n: f64,
    pub iterations: usize,
    pub matvecs: usize,
    pub verified: bool,
}

/// Subtracts the mean (projects onto `1⊥`); returns the squared norm afterwards.
fn deflate(x: &mut [f64]) -> f64 {
    let mean = lane_sum(x.len(), |i| x[i]) / x.len() as f64;
    for xi in x.iter_mut() {
        *xi -= mean;
    }
    lane_sum(x.len(), |i| x[i] * x[i])
}

/// A deterministic start vector in `1⊥` (xoshiro256** values in `[−1, 1)`), unit norm.
fn start_vector(n: usize) -> Vec<f64> {
    let mut rng = crate::rng::Rng::new(0x5EED_1A2C_705F_0001);
    let mut v: Vec<f64> = crate::hugepage::collect(n, (0..n).map(|_| 2.0 * rng.unit_f64() - 1.0));
    let nrm = deflate(&mut v).sqrt();
    for x in &mut v {
        *x /= nrm;
    }
    v
}

/// The three-term recurrence `β_k v_{k+1} = L v_k − α_k v_k − β_{k−1} v_{k−1}` on `1⊥`.
struct Recurrence<'a> {
    op: &'a Laplacian,
    v_prev: Vec<f64>,
    v: Vec<f64>,
    w: Vec<f64>,
    beta_prev: f64,
    alpha: Vec<f64>,
    beta: Vec<f64>,
}

impl<'a> Recurrence<'a> {
    fn new(op: &'a Laplacian) -> Self {
        let n = op.n();
        Recurrence {
            op,
            v_prev: crate::hugepage::filled(n, 0.0),
            v: start_vector(n),
            w: crate::hugepage::filled(n, 0.0),
            beta_prev: 0.0,
            alpha: Vec::new(),
            beta: Vec::new(),
        }
    }

    /// One step; afterwards `v` is the next Lanczos vector (unless `β = 0`).
    ///
    /// `w = L v − α v − β_{k−1} v_{k−1}`, then `w − mean(w)·1` (the deflation of
    /// `1`), `β = ‖w − mean·1‖ = √(Σw² − N·mean²)`, `v ← (w − mean·1)/β`.
    fn step(&mut self) {
        let n = self.op.n();
        let a = self.op.apply(&self.v, &mut self.w);
        let bp = self.beta_prev;
        let mut acc = [[0.0f64; 2]; 4];
        for (k, ((wk, &vk), &vpk)) in self.w.iter_mut().zip(&self.v).zip(&self.v_prev).enumerate() {
            let x = *wk - (a * vk + bp * vpk);
            *wk = x;
            acc[k & 3][0] += x;
            acc[k & 3][1] += x * x;
        }
        let sum = (acc[0][0] + acc[1][0]) + (acc[2][0] + acc[3][0]);
        let sumsq = (acc[0][1] + acc[1][1]) + (acc[2][1] + acc[3][1]);
        let mean = sum / n as f64;
        let b = (sumsq - n as f64 * mean * mean).max(0.0).sqrt();
        self.alpha.push(a);
        self.beta.push(b);
        let inv = if b > 0.0 { 1.0 / b } else { 1.0 };
        for x in &mut self.w {
            *x = (*x - mean) * inv;
        }
        std::mem::swap(&mut self.v_prev, &mut self.v);
        std::mem::swap(&mut self.v, &mut self.w);
        self.beta_prev = b;
    }
}

/// Number of eigenvalues of the tridiagonal `(a, b)` below `x` (Sturm sequence).
fn sturm_count(a: &[f64], b: &[f64], x: f64, pivmin: f64) -> usize {
    let mut cnt = 0;
    let mut q = a[0] - x;
    for i in 0..a.len() {
        if i > 0 {
            q = a[i] - x - b[i - 1] * b[i - 1] / q;
        }
        if q.abs() < pivmin {
            q = -pivmin;
        }
        if q < 0.0 {
            cnt += 1;
        }
    }
    cnt
}

/// The smallest (`top = false`) or largest eigenvalue of the tridiagonal `(a, b)`,
/// by bisection on Sturm counts to full precision.
///
/// `hint = (θ, δ)` is the same end's eigenvalue of a leading submatrix and its
/// residual: by interlacing the new smallest eigenvalue is `≤ θ` (the largest
/// `≥ θ`), and it usually moved by less than `δ`, so the bracket starts there.
fn extreme_eigenvalue(a: &[f64], b: &[f64], top: bool, hint: Option<(f64, f64)>) -> f64 {
    let k = a.len();
    let mut glo = f64::INFINITY;
    let mut ghi = f64::NEG_INFINITY;
    let mut bmax: f64 = 0.0;
    for i in 0..k {
        let r = if i > 0 { b[i - 1].abs() } else { 0.0 } + if i + 1 < k { b[i].abs() } else { 0.0 };
        glo = glo.min(a[i] - r);
        ghi = ghi.max(a[i] + r);
        if i + 1 < k {
            bmax = bmax.max(b[i] * b[i]);
        }
    }
    let scale = glo.abs().max(ghi.abs()).max(f64::MIN_POSITIVE);
    let pivmin = f64::MIN_POSITIVE.max(bmax * f64::MIN_POSITIVE) * 1e3;
    let margin = 4.0 * f64::EPSILON * scale;
    let (mut lo, mut hi) = (glo - margin, ghi + margin);
    // `inside(x)`: x is on the spectrum's side of the wanted end.
    let inside = |x: f64| {
        let c = sturm_count(a, b, x, pivmin);
        if top {
            c < k
        } else {
            c >= 1
        }
    };
    if let Some((p, delta)) = hint {
        let mut d = delta.max(margin);
        if top {
            let start = p - margin;
            if start > lo && inside(start) {
                lo = start;
                while lo + d < hi {
                    if !inside(lo + d) {
                        hi = lo + d;
                        break;
                    }
                    d *= 4.0;
                }
            }
        } else {
            let start = p + margin;
            if start < hi && inside(start) {
                hi = start;
                while hi - d > lo {
                    if !inside(hi - d) {
                        lo = hi - d;
                        break;
                    }
                    d *= 4.0;
                }
            }
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi || hi - lo <= 2.0 * f64::EPSILON * scale {
            break;
        }
        // Invariant: lo is outside (beyond the end), hi inside — or mirrored for top.
        if inside(mid) != top {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The unit eigenvector of the tridiagonal `(a, b)` for the eigenvalue `theta`, by
/// inverse iteration (LU with partial pivoting, as LAPACK's `dgttrf`/`dgtts2`).
fn tridiagonal_eigenvector(a: &[f64], b: &[f64], theta: f64) -> Vec<f64> {
    let k = a.len();
    if k == 1 {
        return vec![1.0];
    }
    let scale = a
        .iter()
        .chain(b.iter())
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(f64::MIN_POSITIVE);
    let tiny = f64::EPSILON * scale;
    let mut d: Vec<f64> = a.iter().map(|&x| x - theta).collect();
    let mut dl: Vec<f64> = b[..k - 1].to_vec();
    let mut du: Vec<f64> = b[..k - 1].to_vec();
    let mut du2 = vec![0.0; k.saturating_sub(2)];
    let mut swap = vec![false; k - 1];
    for i in 0..k - 1 {
        if d[i].abs() >= dl[i].abs() {
            if d[i] == 0.0 {
                d[i] = tiny;
            }
            let f = dl[i] / d[i];
            dl[i] = f;
            d[i + 1] -= f * du[i];
        } else {
            let f = d[i] / dl[i];
            d[i] = dl[i];
            dl[i] = f;
            let t = du[i];
            du[i] = d[i + 1];
            d[i + 1] = t - f * d[i + 1];
            if i + 2 < k {
                du2[i] = du[i + 1];
                du[i + 1] *= -f;
            }
            swap[i] = true;
        }
    }
    for x in &mut d {
        if x.abs() < tiny {
            *x = if *x < 0.0 { -tiny } else { tiny };
        }
    }
    let solve = |z: &mut [f64]| {
        for i in 0..k - 1 {
            if swap[i] {
                let t = z[i];
                z[i] = z[i + 1];
                z[i + 1] = t - dl[i] * z[i];
            } else {
                z[i + 1] -= dl[i] * z[i];
            }
        }
        z[k - 1] /= d[k - 1];
        z[k - 2] = (z[k - 2] - du[k - 2] * z[k - 1]) / d[k - 2];
        for i in (0..k.saturating_sub(2)).rev() {
            z[i] = (z[i] - du[i] * z[i + 1] - du2[i] * z[i + 2]) / d[i];
        }
    };
    // A start with components of both signs and no symmetry.
    let mut z: Vec<f64> = (0..k)
        .map(|i| 1.0 + 0.5 * ((i as f64) * 0.618_033_988_749_895).fract())
        .collect();
    for _ in 0..3 {
        solve(&mut z);
        let nrm = z.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(nrm.is_finite() && nrm > 0.0) {
            break;
        }
        for x in &mut z {
            *x /= nrm;
        }
    }
    z
}

/// Ritz value, vector and residual estimate at one end of `T_k`.
#[derive(Clone)]
struct Ritz {
    theta: f64,
    s: Vec<f64>,
    estimate: f64,
}

fn ritz(alpha: &[f64], beta: &[f64], top: bool, hint: Option<&Ritz>) -> Ritz {
    let k = alpha.len();
    let off = &beta[..k - 1];
    let theta = extreme_eigenvalue(alpha, off, top, hint.map(|r| (r.theta, r.estimate)));
    let s = tridiagonal_eigenvector(alpha, off, theta);
    // ‖T s − θ s‖: inverse iteration error, added to the Lanczos estimate β_k |s_k|.
    let mut r2 = 0.0;
    for i in 0..k {
        let mut t = (alpha[i] - theta) * s[i];
        if i > 0 {
            t += off[i - 1] * s[i - 1];
        }
        if i + 1 < k {
            t += off[i] * s[i + 1];
        }
        r2 += t * t;
    }
    Ritz {
        theta,
        estimate: beta[k - 1].abs() * s[k - 1].abs() + r2.sqrt(),
        s,
    }
}

/// λ2 and λN of `op` (a connected graph's Laplacian) to a residual `≤ tol·λN`,
/// With `verify`,
/// the Ritz vectors are formed in a second pass and the true residuals checked.
///
/// Size: about 150 lines: one Lanczos run with its two passes (the recurrence
/// until both ends meet their targets, then the Ritz vectors' true residuals) and
/// the restart when a residual fails; the passes share the recurrence, the
/// targets and the bisection hints, which are the loop's state.
pub(super) fn extremes(
    op: &Laplacian,
    tol: f64,
    max_iter: usize,
    verify: bool,
) -> Result<Extremes, String> {
    let n = op.n();
    if n == 2 {
        // 1⊥ is spanned by (1, −1)/√2: λ2 = λN is its Rayleigh quotient.
        let mut y = vec![0.0; 2];
        let x = [
            std::f64::consts::FRAC_1_SQRT_2,
            -std::f64::consts::FRAC_1_SQRT_2,
        ];
        let q = op.apply(&x, &mut y);
        return Ok(Extremes {
            lambda2: q,
            lambda_n: q,
            residual2: 0.0,
            residual_n: 0.0,
            iterations: 1,
            matvecs: 1,
            verified: true,
        });
    }
    let mut rec = Recurrence::new(op);
    // Targets for the residual estimates, as fractions of tol·λN: with the second
    // pass a margin of 2, so that the true residuals pass at the first try.
    let mut target = if verify { [0.5f64, 0.5] } else { [1.0f64, 1.0] };
    let mut done: [Option<(usize, Ritz)>; 2] = [None, None];
    let mut matvecs = 0usize;
    let mut rounds = 0;
    let mut stalled = false;
    let mut amax = 0.0f64;
    // The latest Ritz pairs at both ends (bisection hints) and the next check.
    let mut last: [Option<Ritz>; 2] = [None, None];
    let mut next_check = 1;
    loop {
        // Pass 1: run until both ends meet their targets.
        while done.iter().any(|d| d.is_none()) {
            if rec.alpha.len() >= max_iter {
                let k = rec.alpha.len();
                let (lo, hi) = (
                    ritz(&rec.alpha, &rec.beta, false, None),
                    ritz(&rec.alpha, &rec.beta, true, None),
                );
                return Err(format!(
                    "the Lanczos iteration for λ2/λN did not converge in {k} steps \
                     (N = {n}; residual estimates {:.1e} for λ2 ≈ {:.6e} and {:.1e} for \
                     λN ≈ {:.6e}, tolerance {:.1e}·λN): the spectrum is too clustered at \
                     its ends, as for long paths, rings and grids, whose λ2 → 0",
                    lo.estimate, lo.theta, hi.estimate, hi.theta, tol
                ));
            }
            rec.step();
            matvecs += 1;
            let k = rec.alpha.len();
            amax = amax.max(rec.alpha[k - 1].abs());
            let exhausted = rec.beta[k - 1] <= 1e-13 * amax;
            if !(exhausted || k >= next_check || k >= max_iter) {
                continue;
            }
            // Check every step at first, then every ~1.5 % of the steps taken.
            next_check = k + (k / 64).max(if k < 8 { 1 } else { 4 });
            let hi = ritz(&rec.alpha, &rec.beta, true, last[1].as_ref());
            let scale = hi.theta.abs().max(f64::MIN_POSITIVE);
            if done[0].is_none() {
                let lo = ritz(&rec.alpha, &rec.beta, false, last[0].as_ref());
                if exhausted || lo.estimate <= target[0] * tol * scale {
                    done[0] = Some((k, lo.clone()));
                }
                last[0] = Some(lo);
            }
            if done[1].is_none() && (exhausted || hi.estimate <= target[1] * tol * scale) {
                done[1] = Some((k, hi.clone()));
            }
            last[1] = Some(hi);
            stalled = exhausted;
        }
        let (k2, r2) = done[0].as_ref().expect("set above");
        let (kn, rn) = done[1].as_ref().expect("set above");
        if !verify {
            return Ok(Extremes {
                lambda2: r2.theta,
                lambda_n: rn.theta,
                residual2: r2.estimate,
                residual_n: rn.estimate,
                iterations: rec.alpha.len(),
                matvecs,
                verified: false,
            });
        }
        // Pass 2: regenerate the Lanczos vectors and form the two Ritz vectors.
        let kmax = (*k2).max(*kn);
        let mut rep = Recurrence::new(op);
        let mut x2 = crate::hugepage::filled(n, 0.0);
        let mut xn = crate::hugepage::filled(n, 0.0);
        for j in 0..kmax {
            if j > 0 {
                rep.step();
                matvecs += 1;
            }
            let c2 = if j < *k2 { r2.s[j] } else { 0.0 };
            let cn = if j < *kn { rn.s[j] } else { 0.0 };
            for ((a, z), &v) in x2.iter_mut().zip(xn.iter_mut()).zip(&rep.v) {
                *a += c2 * v;
                *z += cn * v;
            }
        }
        let mut y = crate::hugepage::filled(n, 0.0);
        let mut check = |x: &mut Vec<f64>| {
            let nrm2 = deflate(x);
            let q = op.apply(x, &mut y);
            matvecs += 1;
            let rho = q / nrm2;
            let res2 = lane_sum(n, |i| (y[i] - rho * x[i]).powi(2));
            (rho, (res2 / nrm2).sqrt())
        };
        let (l2, res2) = check(&mut x2);
        let (ln, resn) = check(&mut xn);
        let bound = tol * ln.abs();
        let ok = [
            res2 <= bound && res2.is_finite(),
            resn <= bound && resn.is_finite(),
        ];
        if ok[0] && ok[1] {
            return Ok(Extremes {
                lambda2: l2,
                lambda_n: ln,
                residual2: res2,
                residual_n: resn,
                iterations: rec.alpha.len(),
                matvecs,
                verified: true,
            });
        }
        rounds += 1;
        if rounds > 4 || stalled {
            return Err(format!(
                "the Lanczos Ritz vectors for λ2/λN did not reach the residual tolerance \
                 (N = {n}; residuals {res2:.1e} and {resn:.1e}, tolerance {bound:.1e})"
            ));
        }
        for end in 0..2 {
            if !ok[end] {
                target[end] *= 0.1;
                done[end] = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tridiagonal_extremes_match_dense() {
        let a = [2.0, -1.0, 3.5, 0.25, 1.0, 4.0];
        let b = [0.5, 1.5, -0.7, 2.0, 0.3];
        let mut t = nalgebra::DMatrix::zeros(6, 6);
        for i in 0..6 {
            t[(i, i)] = a[i];
            if i < 5 {
                t[(i, i + 1)] = b[i];
                t[(i + 1, i)] = b[i];
            }
        }
        let ev = t.clone().symmetric_eigenvalues();
        let lo = ev.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ev.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (l, h) = (
            extreme_eigenvalue(&a, &b, false, None),
            extreme_eigenvalue(&a, &b, true, None),
        );
        assert!(
            (l - lo).abs() < 1e-13 && (h - hi).abs() < 1e-13,
            "{l} {lo} {h} {hi}"
        );
        for th in [l, h] {
            let s = nalgebra::DVector::from_vec(tridiagonal_eigenvector(&a, &b, th));
            let r = &t * &s - &s * th;
            assert!(r.norm() < 1e-12, "{}", r.norm());
        }
    }
}
