//! The analytic centre of a set of LMIs by a damped Newton method (SPEC §4, step 4).
//!
//! Minimizes the barrier `φ(v) = −Σ_i log det F_i(v)` over the free variables
//! `v`, with `F_i(v) = C_i + Σ_k v_k B_{ik}`. With `W_i = F_i⁻¹`:
//!
//! ```text
//! ∂φ/∂v_k      = −Σ_i tr(W_i B_ik)
//! ∂²φ/∂v_k∂v_l =  Σ_i tr(W_i B_ik W_i B_il)
//! ```
//!
//! The barrier is self-concordant, so the damped step `1/(1 + λ)` with the Newton
//! decrement `λ = √(gᵀH⁻¹g)` stays strictly feasible and converges from any strictly
//! feasible start; near the centre full steps converge quadratically. On a bounded
//! feasible set the barrier is strictly convex: the centre is unique, whatever
//! point (or solver) it started from.

use super::lmi::AffineLmi;
use nalgebra::DMatrix;

/// How the Newton iteration ended.
#[derive(Debug, Clone)]
pub struct NewtonOutcome {
    /// The centre (free variables).
    pub v: Vec<f64>,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Final Newton decrement `λ`.
    pub decrement: f64,
    /// Barrier value at the centre.
    pub barrier: f64,
}

/// Why the Newton iteration failed.
#[derive(Debug, Clone, PartialEq)]
pub enum NewtonError {
    /// The starting point is not strictly feasible (`block` is the first failing LMI).
    InfeasibleStart {
        /// Index of the first block that is not positive definite.
        block: usize,
    },
    /// The Hessian is singular: the feasible set is unbounded in some direction.
    SingularHessian,
    /// No convergence within the iteration limit.
    NoConvergence {
        /// Decrement at the last iterate.
        decrement: f64,
    },
}

/// Whether every block is positive definite at `v` (first failing block otherwise).
pub fn strictly_feasible(blocks: &[AffineLmi], v: &[f64]) -> Result<f64, usize> {
    let mut phi = 0.0;
    for (i, b) in blocks.iter().enumerate() {
        match nalgebra::Cholesky::new(b.eval(v)) {
            Some(ch) => {
                let l = ch.l_dirty();
                for j in 0..l.nrows() {
                    let d = l[(j, j)];
                    if !(d > 0.0 && d.is_finite()) {
                        return Err(i);
                    }
                    phi -= 2.0 * d.ln();
                }
            }
            None => return Err(i),
        }
    }
    Ok(phi)
}

/// The sparse structure of one block, prepared for the Hessian assembly.
///
/// Each lower-triangle entry `(r, c, b)` of `B_k` is stored as the symmetric pair
/// `u·(E_rc + E_cr)` with `u = b` off the diagonal and `u = b/2` on it, so that
/// for two entries `e = (r, c, u)`, `f = (r', c', u')`
///
/// ```text
/// tr(W (E_rc + E_cr) W (E_r'c' + E_c'r')) = 2 (W_rc' W_cr' + W_rr' W_cc')
/// ```
///
/// and `H_kl = Σ_{e∈B_k} Σ_{f∈B_l} 2 u u' (W_rc' W_cr' + W_rr' W_cc')`,
/// `g_k = −Σ_{e∈B_k} 2 u W_rc`: a handful of scalar products per pair of entries
/// instead of the dense products `W B_k W` (each `B_k` here has ≈ 2–3 non-zeros).
#[derive(Debug, Clone)]
struct BlockStructure {
    /// Per entry: index of its term, row, column, `u`, original value `b`.
    term: Vec<usize>,
    row: Vec<usize>,
    col: Vec<usize>,
    u: Vec<f64>,
    val: Vec<f64>,
    /// Per term: the variable, and the start of its entries (`start[terms] = entries`).
    var: Vec<usize>,
    start: Vec<usize>,
}

/// A set of blocks prepared for Newton's method on `φ(v) = −Σ_i log det F_i(v)`:
/// the sparse entries of every block and an elimination order for the Hessian.
///
/// The Hessian is factored with a Jacobi-scaled Cholesky in an order that puts the
/// variables appearing in fewer blocks first (grouped by the set of blocks they
/// appear in): for the synthesis LMI the per-vertex `G`, `K` come before the shared
/// `S`, `t`, and the zero blocks between vertices are skipped instead of filled.
#[derive(Debug, Clone)]
pub(crate) struct Prepared<'a> {
    /// The blocks.
    pub(crate) blocks: &'a [AffineLmi],
    structs: Vec<BlockStructure>,
    /// Number of variables.
    pub(crate) n: usize,
    /// Elimination order: position `i` holds variable `order[i]`.
    order: Vec<usize>,
    /// `m = Σ_i dim F_i`: the barrier parameter of `φ`.
    pub(crate) total_dim: usize,
}

/// `φ`, its gradient and Hessian, and the Cholesky factors of every block, at one point.
#[derive(Debug, Clone)]
pub(crate) struct Evaluation {
    /// `φ(v)`.
    pub(crate) barrier: f64,
    /// `∇φ(v)`.
    pub(crate) grad: Vec<f64>,
    /// `∇²φ(v)` (dense, symmetric).
    pub(crate) hess: DMatrix<f64>,
    /// Lower Cholesky factor `L_i` of each `F_i(v) = L_i L_iᵀ`.
    pub(crate) chol: Vec<DMatrix<f64>>,
}

/// The Jacobi-scaled, reordered Cholesky factor of a Hessian.
#[derive(Debug, Clone)]
pub(crate) struct Factor {
    n: usize,
    /// Position `i` holds variable `order[i]`.
    order: Vec<usize>,
    /// `1/√H_jj` per position.
    scale: Vec<f64>,
    /// Lower factor of `D Pᵀ H P D`, column-major `n × n`.
    l: Vec<f64>,
}

impl Factor {
    /// Solves `H x = b`.
    pub(crate) fn solve(&self, b: &[f64]) -> Vec<f64> {
        let n = self.n;
        let mut y: Vec<f64> = (0..n).map(|i| b[self.order[i]] * self.scale[i]).collect();
        // L z = y
        for j in 0..n {
            let zj = y[j] / self.l[j * n + j];
            y[j] = zj;
            if zj != 0.0 {
                let col = &self.l[j * n + j + 1..j * n + n];
                for (yi, lij) in y[j + 1..].iter_mut().zip(col) {
                    *yi -= lij * zj;
                }
            }
        }
        // Lᵀ x = z
        for j in (0..n).rev() {
            let col = &self.l[j * n + j + 1..j * n + n];
            let s: f64 = col.iter().zip(&y[j + 1..]).map(|(a, b)| a * b).sum();
            y[j] = (y[j] - s) / self.l[j * n + j];
        }
        let mut x = vec![0.0; n];
        for i in 0..n {
            x[self.order[i]] = y[i] * self.scale[i];
        }
        x
    }

    /// Solves `H x = b` with one step of iterative refinement against `h`.
    pub(crate) fn solve_refined(&self, h: &DMatrix<f64>, b: &[f64]) -> Vec<f64> {
        let mut x = self.solve(b);
        let n = self.n;
        let hs = h.as_slice();
        let mut r = b.to_vec();
        for (j, &xj) in x.iter().enumerate() {
            if xj != 0.0 {
                for (ri, hij) in r.iter_mut().zip(&hs[j * n..j * n + n]) {
                    *ri -= hij * xj;
                }
            }
        }
        let dx = self.solve(&r);
        for (a, b) in x.iter_mut().zip(dx) {
            *a += b;
        }
        x
    }
}

/// In-place Cholesky of the lower triangle of the column-major `n × n` matrix `a`,
/// skipping the updates by exactly-zero multipliers (structural zeros stay zero).
fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let d = a[j * n + j];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        let inv = 1.0 / d;
        for x in &mut a[j * n + j + 1..j * n + n] {
            *x *= inv;
        }
        for k in j + 1..n {
            let lkj = a[j * n + k];
            if lkj == 0.0 {
                continue;
            }
            let (left, right) = a.split_at_mut(k * n);
            let colj = &left[j * n + k..j * n + n];
            let colk = &mut right[k..n];
            for (x, y) in colk.iter_mut().zip(colj) {
                *x -= y * lkj;
            }
        }
    }
    true
}

/// `Some((−log det F, L))` when `F = L Lᵀ ≻ 0`.
fn chol_logdet(f: DMatrix<f64>) -> Option<(f64, nalgebra::Cholesky<f64, nalgebra::Dyn>)> {
    let ch = nalgebra::Cholesky::new(f)?;
    let l = ch.l_dirty();
    let mut logdet = 0.0;
    for i in 0..l.nrows() {
        let d = l[(i, i)];
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        logdet += 2.0 * d.ln();
    }
    if !logdet.is_finite() {
        return None;
    }
    Some((-logdet, ch))
}

impl<'a> Prepared<'a> {
    /// Prepares `blocks` over `n` variables. `Err((block, reason))` when a block is
    /// malformed (not square, non-finite data, an entry outside the lower triangle,
    /// a variable index `≥ n`).
    pub(crate) fn new(blocks: &'a [AffineLmi], n: usize) -> Result<Self, (usize, String)> {
        let mut structs = Vec::with_capacity(blocks.len());
        let mut signature: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut total_dim = 0;
        for (bi, b) in blocks.iter().enumerate() {
            let m = b.constant.nrows();
            if b.constant.ncols() != m {
                return Err((bi, format!("constant is {}×{}", m, b.constant.ncols())));
            }
            if b.constant.iter().any(|x| !x.is_finite()) {
                return Err((bi, "non-finite constant".into()));
            }
            total_dim += m;
            let mut st = BlockStructure {
                term: Vec::new(),
                row: Vec::new(),
                col: Vec::new(),
                u: Vec::new(),
                val: Vec::new(),
                var: Vec::new(),
                start: Vec::new(),
            };
            for (k, entries) in &b.terms {
                if *k >= n {
                    return Err((bi, format!("variable index {k} ≥ {n}")));
                }
                let t = st.var.len();
                st.var.push(*k);
                st.start.push(st.row.len());
                for &(r, c, x) in entries {
                    if !(c <= r && r < m) {
                        return Err((bi, format!("entry ({r}, {c}) outside the lower triangle")));
                    }
                    if !x.is_finite() {
                        return Err((bi, format!("non-finite coefficient of variable {k}")));
                    }
                    st.term.push(t);
                    st.row.push(r);
                    st.col.push(c);
                    st.u.push(if r == c { 0.5 * x } else { x });
                    st.val.push(x);
                }
                if signature[*k].last() != Some(&bi) {
                    signature[*k].push(bi);
                }
            }
            st.start.push(st.row.len());
            structs.push(st);
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            (signature[a].len(), &signature[a], a).cmp(&(signature[b].len(), &signature[b], b))
        });
        Ok(Prepared {
            blocks,
            structs,
            n,
            order,
            total_dim,
        })
    }

    /// `φ`, `∇φ`, `∇²φ` at `v`; `Err(block)` for the first block that is not
    /// positive definite there.
    pub(crate) fn evaluate(&self, v: &[f64]) -> Result<Evaluation, usize> {
        let n = self.n;
        let mut grad = vec![0.0; n];
        let mut hess = DMatrix::<f64>::zeros(n, n);
        let mut barrier = 0.0;
        let mut chol = Vec::with_capacity(self.blocks.len());
        let mut acc: Vec<f64> = Vec::new();
        for (bi, (b, st)) in self.blocks.iter().zip(&self.structs).enumerate() {
            let (phi, ch) = chol_logdet(b.eval(v)).ok_or(bi)?;
            barrier += phi;
            let winv = ch.inverse();
            chol.push(ch.unpack());
            let m = winv.nrows();
            let w = winv.as_slice();
            let nt = st.var.len();
            acc.clear();
            acc.resize(nt, 0.0);
            let hs = hess.as_mut_slice();
            for ta in 0..nt {
                let (e0, e1) = (st.start[ta], st.start[ta + 1]);
                let ka = st.var[ta];
                let mut g = 0.0;
                for e in e0..e1 {
                    let (re, ce, ue) = (st.row[e], st.col[e], st.u[e]);
                    let wr = &w[re * m..re * m + m];
                    let wc = &w[ce * m..ce * m + m];
                    g += ue * wr[ce];
                    for f in e0..st.row.len() {
                        let (rf, cf) = (st.row[f], st.col[f]);
                        acc[st.term[f]] += ue * st.u[f] * (wr[cf] * wc[rf] + wr[rf] * wc[cf]);
                    }
                }
                grad[ka] -= 2.0 * g;
                for tb in ta..nt {
                    let h = 2.0 * acc[tb];
                    acc[tb] = 0.0;
                    if h == 0.0 {
                        continue;
                    }
                    let kb = st.var[tb];
                    hs[ka + kb * n] += h;
                    if tb != ta {
                        hs[kb + ka * n] += h;
                    }
                }
            }
        }
        if !(barrier.is_finite() && grad.iter().all(|g| g.is_finite())) {
            return Err(0);
        }
        Ok(Evaluation {
            barrier,
            grad,
            hess,
            chol,
        })
    }

    /// Factors the Hessian `h` (Jacobi-scaled, reordered Cholesky); `None` if it is
    /// not numerically positive definite.
    pub(crate) fn factor(&self, h: &DMatrix<f64>) -> Option<Factor> {
        self.factor_shifted(h, 0.0)
    }

    /// As [`Self::factor`], retrying with the scaled diagonal (all ones) raised by
    /// `10⁻¹⁴, 10⁻¹², …` up to `max_shift` when the Cholesky breaks down (the
    /// Hessian of a barrier near the boundary has a condition number ≈ 1/ε);
    /// solve with [`Factor::solve_refined`] against the exact `h`.
    pub(crate) fn factor_regularized(&self, h: &DMatrix<f64>, max_shift: f64) -> Option<Factor> {
        if let Some(f) = self.factor_shifted(h, 0.0) {
            return Some(f);
        }
        let mut shift = 1e-14;
        while shift <= max_shift {
            if let Some(f) = self.factor_shifted(h, shift) {
                return Some(f);
            }
            shift *= 100.0;
        }
        None
    }

    fn factor_shifted(&self, h: &DMatrix<f64>, shift: f64) -> Option<Factor> {
        let n = self.n;
        let scale: Vec<f64> = self
            .order
            .iter()
            .map(|&k| {
                let d = h[(k, k)];
                if d > 0.0 {
                    1.0 / d.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        let mut l = vec![0.0; n * n];
        let hs = h.as_slice();
        for j in 0..n {
            let cj = self.order[j] * n;
            for i in j..n {
                l[j * n + i] = hs[cj + self.order[i]] * scale[i] * scale[j];
            }
            l[j * n + j] += shift;
        }
        if l.iter().any(|x| !x.is_finite()) || !cholesky_in_place(&mut l, n) {
            return None;
        }
        Some(Factor {
            n,
            order: self.order.clone(),
            scale,
            l,
        })
    }

    /// The eigenvalues `μ` of `L_i⁻¹ ΔF_i L_i⁻ᵀ`, `ΔF_i = Σ_k dx_k B_ik`, per block:
    /// along `v + α·dx` the barrier is `φ(v) − Σ log(1 + α μ)`. `None` on
    /// non-finite data or a failed eigen-decomposition.
    pub(crate) fn step_eigenvalues(&self, ev: &Evaluation, dx: &[f64]) -> Option<Vec<Vec<f64>>> {
        let mut out = Vec::with_capacity(self.blocks.len());
        for (st, l) in self.structs.iter().zip(&ev.chol) {
            let m = l.nrows();
            let mut df = DMatrix::<f64>::zeros(m, m);
            for e in 0..st.row.len() {
                let x = dx[st.var[st.term[e]]] * st.val[e];
                let (r, c) = (st.row[e], st.col[e]);
                df[(r, c)] += x;
                if r != c {
                    df[(c, r)] += x;
                }
            }
            if df.iter().any(|x| !x.is_finite()) {
                return None;
            }
            let x = l.solve_lower_triangular(&df)?;
            let mt = l.solve_lower_triangular(&x.transpose())?;
            let sym = (&mt + mt.transpose()) * 0.5;
            if sym.iter().any(|x| !x.is_finite()) {
                return None;
            }
            let eig = nalgebra::SymmetricEigen::try_new(sym, f64::EPSILON, 10_000)?;
            out.push(eig.eigenvalues.iter().copied().collect());
        }
        Some(out)
    }
}

/// Result of the exact line search along a Newton direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum LineMin {
    /// The minimizing step `α ∈ (0, α_max)`.
    Step(f64),
    /// `h(α) → −∞` as `α → ∞` (every `μ ≥ 0` and `a ≤ 0`).
    Unbounded,
}

/// Minimizes `h(α) = a·α − Σ_j log(1 + α μ_j)` over the feasible `α ≥ 0`
/// (`1 + α μ_j > 0`): the exact line search of `τ·cᵀv + φ(v)` along `dx`, with
/// `a = τ·cᵀdx` and `μ` from [`Prepared::step_eigenvalues`]. `h` is convex and
/// `h'(0) = a − Σ μ < 0` for a Newton direction; safeguarded Newton on `h'`.
pub(crate) fn line_minimize(a: f64, mu: &[f64]) -> LineMin {
    let mut alpha_max = f64::INFINITY;
    let mut sq = 0.0;
    for &x in mu {
        if x < 0.0 {
            alpha_max = alpha_max.min(-1.0 / x);
        }
        sq += x * x;
    }
    let d = |al: f64| -> (f64, f64) {
        let (mut d1, mut d2) = (a, 0.0);
        for &x in mu {
            let q = x / (1.0 + al * x);
            d1 -= q;
            d2 += q * q;
        }
        (d1, d2)
    };
    let (d0, _) = d(0.0);
    if !(d0 < 0.0) {
        return LineMin::Step(0.0);
    }
    if alpha_max == f64::INFINITY && a <= 0.0 {
        return LineMin::Unbounded;
    }
    let (mut lo, mut hi) = (0.0f64, alpha_max);
    // The damped Newton step 1/(1 + ‖μ‖) is always feasible.
    let mut al = 1.0 / (1.0 + sq.sqrt());
    for _ in 0..100 {
        let (d1, d2) = d(al);
        if d1 < 0.0 {
            lo = al;
        } else {
            hi = al;
        }
        if d1.abs() <= 1e-12 * (a.abs() + d0.abs()) || (hi - lo) <= 1e-15 * hi {
            break;
        }
        let mut next = al - d1 / d2;
        if !(next > lo && next < hi && next.is_finite()) {
            next = if hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                2.0 * lo.max(al)
            };
        }
        al = next;
    }
    LineMin::Step(lo.max(al.min(hi)))
}

/// Runs damped Newton from the strictly feasible point `start` until the
/// decrement falls below `tol` (then takes one more full step) or `max_iter`.
///
/// Far from the centre (`λ > 1/4`) the step length is the exact minimizer of `φ`
/// along the Newton direction (from the eigenvalues of `L⁻¹ ΔF L⁻ᵀ` per block,
/// always inside the feasible set), falling back to the damped step `1/(1 + λ)`;
/// near it, full steps. A malformed block (not square, non-finite data, an index
/// out of range) is reported as `InfeasibleStart` for that block.
pub fn analytic_center(
    blocks: &[AffineLmi],
    start: &[f64],
    tol: f64,
    max_iter: usize,
) -> Result<NewtonOutcome, NewtonError> {
    let n = start.len();
    let prep = Prepared::new(blocks, n).map_err(|(block, _)| NewtonError::InfeasibleStart { block })?;
    let mut v = start.to_vec();
    if let Err(block) = strictly_feasible(blocks, &v) {
        return Err(NewtonError::InfeasibleStart { block });
    }
    let mut polish = 0;
    let mut last_dec = f64::INFINITY;
    for it in 0..max_iter {
        let e = prep
            .evaluate(&v)
            .map_err(|block| NewtonError::InfeasibleStart { block })?;
        let fac = prep.factor(&e.hess).ok_or(NewtonError::SingularHessian)?;
        let rhs: Vec<f64> = e.grad.iter().map(|g| -g).collect();
        let dx = fac.solve(&rhs);
        let dec2: f64 = -(0..n).map(|i| e.grad[i] * dx[i]).sum::<f64>();
        let dec = dec2.max(0.0).sqrt();
        if !dec.is_finite() {
            return Err(NewtonError::SingularHessian);
        }
        if dec < tol {
            polish += 1;
        }
        // Stop after two full steps below tolerance, or when rounding stalls it.
        if polish > 2 || (dec < tol && dec >= last_dec) {
            return Ok(NewtonOutcome {
                v,
                iterations: it,
                decrement: dec,
                barrier: e.barrier,
            });
        }
        last_dec = dec;
        let mut alpha = if dec > 0.25 {
            let damped = 1.0 / (1.0 + dec);
            match prep.step_eigenvalues(&e, &dx) {
                Some(mu) => {
                    let all: Vec<f64> = mu.into_iter().flatten().collect();
                    match line_minimize(0.0, &all) {
                        LineMin::Step(a) if a > 0.0 => a,
                        _ => damped,
                    }
                }
                None => damped,
            }
        } else {
            1.0
        };
        loop {
            let trial: Vec<f64> = v.iter().zip(&dx).map(|(a, b)| a + alpha * b).collect();
            match strictly_feasible(blocks, &trial) {
                Ok(phi) if phi <= e.barrier + 1e-12 * e.barrier.abs().max(1.0) || alpha < 1.0 => {
                    v = trial;
                    break;
                }
                _ => {
                    alpha *= 0.5;
                    if alpha < 1e-12 {
                        return Err(NewtonError::NoConvergence { decrement: dec });
                    }
                }
            }
        }
    }
    let e = prep
        .evaluate(&v)
        .map_err(|block| NewtonError::InfeasibleStart { block })?;
    let dec = e.grad.iter().map(|g| g * g).sum::<f64>().sqrt();
    Err(NewtonError::NoConvergence { decrement: dec })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Centre of the interval 0 < x < 1 written as two 1×1 LMIs x > 0, 1 − x > 0: x = 1/2.
    #[test]
    fn interval_centre() {
        let b1 = AffineLmi {
            constant: DMatrix::zeros(1, 1),
            terms: vec![(0, vec![(0, 0, 1.0)])],
        };
        let b2 = AffineLmi {
            constant: DMatrix::from_element(1, 1, 1.0),
            terms: vec![(0, vec![(0, 0, -1.0)])],
        };
        let out = analytic_center(&[b1, b2], &[0.01], 1e-12, 100).unwrap();
        assert!((out.v[0] - 0.5).abs() < 1e-12);
    }

    /// Centre of {[[1, x], [x, 1]] ≻ 0} is x = 0; of {[[a, x],[x, 1]] ≻ 0, 2 − a > 0}:
    /// maximize log(a − x²) + log(2 − a) ⇒ x = 0, a = 1.
    #[test]
    fn matrix_centre() {
        let b1 = AffineLmi {
            constant: DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]),
            terms: vec![(0, vec![(0, 0, 1.0)]), (1, vec![(1, 0, 1.0)])],
        };
        let b2 = AffineLmi {
            constant: DMatrix::from_element(1, 1, 2.0),
            terms: vec![(0, vec![(0, 0, -1.0)])],
        };
        let out = analytic_center(&[b1, b2], &[1.9, 0.5], 1e-12, 100).unwrap();
        assert!(
            (out.v[0] - 1.0).abs() < 1e-10 && out.v[1].abs() < 1e-10,
            "{:?}",
            out.v
        );
        assert_eq!(
            analytic_center(
                &[AffineLmi {
                    constant: DMatrix::zeros(1, 1),
                    terms: vec![(0, vec![(0, 0, 1.0)])]
                }],
                &[-1.0],
                1e-9,
                10
            )
            .unwrap_err(),
            NewtonError::InfeasibleStart { block: 0 }
        );
    }
}
