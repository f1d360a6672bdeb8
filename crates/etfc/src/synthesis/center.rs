//! The analytic center of a set of LMIs by a damped Newton method (docs/method.md §4, step 4),
//! and the Newton machinery it shares with the barrier method ([`super::barrier`]).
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
//! feasible start; near the center full steps converge quadratically. On a bounded
//! feasible set the barrier is strictly convex: the center is unique, whatever
//! point (or solver) it started from.
//!
//! Implementation (the hot loop of both methods):
//! - the Hessian is assembled from the few non-zeros of each `B_ik`, written as
//!   symmetric rank-2 pieces `e_c aᵀ + a e_cᵀ` (`BlockStructure`): with
//!   `V = W A` and `M = Aᵀ W A` every pair of pieces costs two products, instead
//!   of the dense `W B_k W` per variable;
//! - it is factored by a Jacobi-scaled Cholesky in an order that eliminates the
//!   variables appearing in fewer blocks first, within the block structure of the
//!   factor (`Pattern`): the per-vertex `G`, `K` of the synthesis LMI do not
//!   couple across vertices;
//! - far from the center (`λ > 1/4`) the step is the exact minimizer of `φ` along
//!   the Newton direction (`line_minimize`, from the eigenvalues of
//!   `L⁻¹ ΔF L⁻ᵀ`), which replaces most of the damped `1/(1 + λ)` steps.
//!
//! Size: over 800 lines (about 950 without the unit tests): the block
//! structure, the Hessian's assembly, its structured Cholesky and the step's
//! eigenvalues are one piece of numerics whose layouts (pieces, elimination
//! order, factor pattern) are shared by every function here and by
//! [`super::barrier`]; splitting them would only make those layouts public.

use super::lmi::AffineLmi;
use nalgebra::DMatrix;

/// How the Newton iteration ended.
#[derive(Debug, Clone)]
pub struct NewtonOutcome {
    /// The center (free variables).
    pub v: Vec<f64>,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Final Newton decrement `λ`.
    pub decrement: f64,
    /// Barrier value at the center.
    pub barrier: f64,
}

pub use crate::failure::NewtonError;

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
/// Each `B_k` is written as a sum of symmetric rank-2 *pieces*
/// `e_c aᵀ + a e_cᵀ` with an anchor index `c` and a sparse vector `a`: an entry
/// `(r, c, b)` of the lower triangle is `b (E_rc + E_cr)` (on the diagonal
/// `b E_cc = (b/2)(E_cc + E_cc)`), so it joins the piece anchored at `r` or at `c`
/// (adding `b` or `b/2` to `a`); anchors are chosen
/// greedily (the index shared by most entries first), e.g. one piece for each
/// `G`, `K` variable of the synthesis LMI and two for each `S` variable. For two
/// pieces `π = (c, a)`, `ρ = (c', a')` with `V = W A` (`V_{:π} = W a`) and
/// `M = Aᵀ W A`,
///
/// ```text
/// tr(W (e_c aᵀ + a e_cᵀ) W (e_c' a'ᵀ + a' e_c'ᵀ)) = 2 (V_{c'π} V_{cρ} + M_πρ W_cc'),
/// tr(W (e_c aᵀ + a e_cᵀ)) = 2 V_{cπ},
/// ```
///
/// so `H_kl = Σ_i Σ_{π∈B_ik, ρ∈B_il} 2 (V_{c'π} V_{cρ} + M_πρ W_cc')` costs
/// `O(nnz·m + nnz·P + P²)` per block (`P` pieces) instead of the dense products
/// `W B_k W`.
#[derive(Debug, Clone)]
struct BlockStructure {
    /// Per entry (for `ΔF = Σ_k dx_k B_k`): variable, row, column, value.
    evar: Vec<usize>,
    row: Vec<usize>,
    col: Vec<usize>,
    val: Vec<f64>,
    /// Per piece: variable, anchor, start of its vector in `arow`/`acoef`.
    pvar: Vec<usize>,
    anchor: Vec<usize>,
    pstart: Vec<usize>,
    /// The pieces' sparse vectors `a`.
    arow: Vec<usize>,
    acoef: Vec<f64>,
}

impl BlockStructure {
    /// Splits the entries of one term into pieces (greedy anchor choice).
    fn add_term(&mut self, k: usize, entries: &[(usize, usize, f64)]) {
        let mut left: Vec<(usize, usize, f64)> = entries.to_vec();
        while !left.is_empty() {
            // The index shared by most of the remaining entries (smallest on ties).
            let mut counts: Vec<(usize, usize)> = Vec::new();
            for &(r, c, _) in &left {
                for idx in if r == c { vec![r] } else { vec![r, c] } {
                    match counts.iter_mut().find(|(i, _)| *i == idx) {
                        Some(e) => e.1 += 1,
                        None => counts.push((idx, 1)),
                    }
                }
            }
            let anchor = counts
                .iter()
                .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
                .map(|e| e.0)
                .unwrap_or(0);
            let mut vec_a: Vec<(usize, f64)> = Vec::new();
            let mut rest = Vec::new();
            for (r, c, x) in left {
                let other = if r == anchor {
                    c
                } else if c == anchor {
                    r
                } else {
                    rest.push((r, c, x));
                    continue;
                };
                let u = if r == c { 0.5 * x } else { x };
                match vec_a.iter_mut().find(|(i, _)| *i == other) {
                    Some(e) => e.1 += u,
                    None => vec_a.push((other, u)),
                }
            }
            vec_a.sort_by_key(|e| e.0);
            self.pvar.push(k);
            self.anchor.push(anchor);
            self.pstart.push(self.arow.len());
            for (i, u) in vec_a {
                self.arow.push(i);
                self.acoef.push(u);
            }
            left = rest;
        }
    }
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
    /// Structure of the Hessian's Cholesky factor in that order.
    pattern: std::sync::Arc<Pattern>,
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
    /// `L_i⁻¹` for the lower Cholesky factor of each `F_i(v) = L_i L_iᵀ`.
    pub(crate) linv: Vec<DMatrix<f64>>,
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
    /// Structurally non-zero rows below the diagonal, per column.
    pattern: std::sync::Arc<Pattern>,
}

/// The structure of the Cholesky factor in the elimination order: variables with
/// the same signature (set of blocks they appear in) form contiguous groups; the
/// Hessian couples two groups only if their signatures share a block, plus the
/// fill of the elimination. Column `j` of group `g` is non-zero only in the rest of
/// `g` and in `below[g]`.
#[derive(Debug, Clone)]
pub(crate) struct Pattern {
    /// Group of each position.
    group_of: Vec<usize>,
    /// End (exclusive) of each group's positions.
    group_end: Vec<usize>,
    /// Row ranges of the later groups coupled to each group (sorted, merged).
    below: Vec<Vec<(usize, usize)>>,
    /// Column ranges of the earlier groups coupled to each group (sorted, merged).
    above: Vec<Vec<(usize, usize)>>,
}

impl Pattern {
    fn new(signatures: &[&Vec<usize>]) -> Self {
        // signatures in elimination order
        let n = signatures.len();
        let mut group_of = vec![0; n];
        let mut group_end: Vec<usize> = Vec::new();
        let mut group_sig: Vec<&Vec<usize>> = Vec::new();
        for i in 0..n {
            if i > 0 && signatures[i] == signatures[i - 1] {
                group_of[i] = group_end.len() - 1;
                *group_end.last_mut().unwrap_or(&mut 0) = i + 1;
            } else {
                group_of[i] = group_end.len();
                group_end.push(i + 1);
                group_sig.push(signatures[i]);
            }
        }
        let q = group_end.len();
        let mut adj = vec![vec![false; q]; q];
        for g in 0..q {
            for h in 0..q {
                adj[g][h] = group_sig[g].iter().any(|b| group_sig[h].contains(b));
            }
        }
        // Symbolic elimination: the later neighbors of g become coupled.
        for g in 0..q {
            let nb: Vec<usize> = (g + 1..q).filter(|&h| adj[g][h]).collect();
            for &a in &nb {
                for &b in &nb {
                    adj[a][b] = true;
                }
            }
        }
        let below = (0..q)
            .map(|g| group_ranges(&group_end, (g + 1..q).filter(|&h| adj[g][h])))
            .collect();
        let above = (0..q)
            .map(|g| group_ranges(&group_end, (0..g).filter(|&h| adj[h][g])))
            .collect();
        Pattern {
            group_of,
            group_end,
            below,
            above,
        }
    }

    /// Row ranges of column `j` strictly below the diagonal.
    fn column(&self, j: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        let g = self.group_of[j];
        std::iter::once((j + 1, self.group_end[g])).chain(self.below[g].iter().copied())
    }
}

impl Factor {
    /// Solves `H x = b`.
    pub(crate) fn solve(&self, b: &[f64]) -> Vec<f64> {
        solve_wide(self, b)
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

/// Defines `fn $name(args) -> R` that runs `$body(args)` (an `#[inline(always)]`
/// function) compiled for AVX2 in `$avx2` when the CPU has it, chosen at run
/// time so that the binary still runs without: the same operations in the same
/// order (Rust never contracts `a·b + c` into a fused multiply–add, and AVX2
/// alone enables no FMA), so the same bits, with the element-wise loops four wide
/// instead of SSE2's two. Used for the Hessian's assembly, its Cholesky and the solves.
macro_rules! wide {
    ($(#[$doc:meta])* fn $name:ident / $avx2:ident = $body:ident
        ($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)?) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked on the line above).
                return unsafe { $avx2($($arg),*) };
            }
            $body($($arg),*)
        }

        /// The AVX2 build of the function above.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx2($($arg: $ty),*) $(-> $ret)? {
            $body($($arg),*)
        }
    };
}

/// [`Factor::solve`]'s body.
#[inline(always)]
fn solve_body(f: &Factor, b: &[f64]) -> Vec<f64> {
    let n = f.n;
    let mut y: Vec<f64> = (0..n).map(|i| b[f.order[i]] * f.scale[i]).collect();
    // L z = y
    for j in 0..n {
        let zj = y[j] / f.l[j * n + j];
        y[j] = zj;
        if zj != 0.0 {
            for (r0, r1) in f.pattern.column(j) {
                let col = &f.l[j * n + r0..j * n + r1];
                for (yi, lij) in y[r0..r1].iter_mut().zip(col) {
                    *yi -= lij * zj;
                }
            }
        }
    }
    // Lᵀ x = z
    for j in (0..n).rev() {
        let mut s = 0.0;
        for (r0, r1) in f.pattern.column(j) {
            let col = &f.l[j * n + r0..j * n + r1];
            s += col.iter().zip(&y[r0..r1]).map(|(a, b)| a * b).sum::<f64>();
        }
        y[j] = (y[j] - s) / f.l[j * n + j];
    }
    let mut x = vec![0.0; n];
    for i in 0..n {
        x[f.order[i]] = y[i] * f.scale[i];
    }
    x
}

wide! {
    /// [`Factor::solve`].
    fn solve_wide / solve_avx2 = solve_body(f: &Factor, b: &[f64]) -> Vec<f64>
}

/// The position ranges of the (ascending) `groups`, adjacent ones merged.
fn group_ranges(group_end: &[usize], groups: impl Iterator<Item = usize>) -> Vec<(usize, usize)> {
    let mut ranges: Vec<(usize, usize)> = Vec::new();
    for h in groups {
        let start = if h == 0 { 0 } else { group_end[h - 1] };
        match ranges.last_mut() {
            Some(last) if last.1 == start => last.1 = group_end[h],
            _ => ranges.push((start, group_end[h])),
        }
    }
    ranges
}

wide! {
    /// In-place Cholesky of the lower triangle of the column-major `n × n` matrix `a`
    /// within the structure `pat` (entries outside it are never read or written):
    /// left-looking, column `k` updated by the earlier columns `j` with `L_kj ≠ 0`,
    /// four at a time (one pass over column `k` per four columns).
    fn cholesky_in_place / cholesky_avx2 = cholesky_body(a: &mut [f64], n: usize, pat: &Pattern) -> bool
}

#[inline(always)]
fn cholesky_body(a: &mut [f64], n: usize, pat: &Pattern) -> bool {
    let mut js: Vec<usize> = Vec::new();
    let mut segs: Vec<(usize, usize)> = Vec::new();
    for k in 0..n {
        let g = pat.group_of[k];
        js.clear();
        let gstart = if g == 0 { 0 } else { pat.group_end[g - 1] };
        for (j0, j1) in pat.above[g]
            .iter()
            .copied()
            .chain(std::iter::once((gstart, k)))
        {
            for j in j0..j1 {
                if a[j * n + k] != 0.0 {
                    js.push(j);
                }
            }
        }
        segs.clear();
        segs.push((k, pat.group_end[g]));
        segs.extend(pat.below[g].iter().copied().filter(|r| r.0 < r.1));
        let (left, right) = a.split_at_mut(k * n);
        let colk = &mut right[..n];
        for &(r0, r1) in &segs {
            let x = &mut colk[r0..r1];
            let mut chunks = js.chunks_exact(4);
            for c in &mut chunks {
                let (j0, j1, j2, j3) = (c[0] * n, c[1] * n, c[2] * n, c[3] * n);
                let (l0, l1, l2, l3) = (left[j0 + k], left[j1 + k], left[j2 + k], left[j3 + k]);
                let c0 = &left[j0 + r0..j0 + r1];
                let c1 = &left[j1 + r0..j1 + r1];
                let c2 = &left[j2 + r0..j2 + r1];
                let c3 = &left[j3 + r0..j3 + r1];
                for i in 0..x.len() {
                    x[i] -= l0 * c0[i] + l1 * c1[i] + l2 * c2[i] + l3 * c3[i];
                }
            }
            for &j in chunks.remainder() {
                let l = left[j * n + k];
                for (xi, ci) in x.iter_mut().zip(&left[j * n + r0..j * n + r1]) {
                    *xi -= l * ci;
                }
            }
        }
        let d = colk[k];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        colk[k] = d;
        let inv = 1.0 / d;
        for &(r0, r1) in &segs {
            let r0 = r0.max(k + 1);
            if r0 < r1 {
                for x in &mut colk[r0..r1] {
                    *x *= inv;
                }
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

wide! {
    /// Adds block `st`'s contribution to `∇φ = −tr(W B_k)` and `∇²φ = tr(W B_k W B_l)`
    /// for a symmetric `W` (the piece formulas of [`BlockStructure`]).
    fn assemble / assemble_avx2 = assemble_body(
        st: &BlockStructure,
        winv: &DMatrix<f64>,
        n: usize,
        grad: &mut [f64],
        hess: &mut DMatrix<f64>,
        work: &mut (Vec<f64>, Vec<f64>, Vec<f64>),
    )
}

#[inline(always)]
fn assemble_body(
    st: &BlockStructure,
    winv: &DMatrix<f64>,
    n: usize,
    grad: &mut [f64],
    hess: &mut DMatrix<f64>,
    work: &mut (Vec<f64>, Vec<f64>, Vec<f64>),
) {
    let m = winv.nrows();
    let (vbuf, mrow, vcol) = (&mut work.0, &mut work.1, &mut work.2);
    let w = winv.as_slice();
    let np = st.pvar.len();
    // V = W A column-major (vcol[π·m + i] = V_iπ): column π = Σ u W[:, r], each
    // entry summed in the order of the piece's vector (contiguous in `W`).
    vcol.clear();
    vcol.resize(m * np, 0.0);
    for p in 0..np {
        let vp = &mut vcol[p * m..p * m + m];
        for q in st.pstart[p]..st.pstart[p + 1] {
            let (r, u) = (st.arow[q], st.acoef[q]);
            for (x, wr) in vp.iter_mut().zip(&w[r * m..r * m + m]) {
                *x += u * wr;
            }
        }
        grad[st.pvar[p]] -= 2.0 * vp[st.anchor[p]];
    }
    // The same V row-major (vt[i·P + π] = V_iπ), for the rows of M = Aᵀ W A.
    vbuf.clear();
    vbuf.resize(m * np, 0.0);
    for p in 0..np {
        for i in 0..m {
            vbuf[i * np + p] = vcol[p * m + i];
        }
    }
    let vt = &vbuf;
    mrow.clear();
    mrow.resize(np, 0.0);
    let hs = hess.as_mut_slice();
    for p in 0..np {
        let (cp, kp) = (st.anchor[p], st.pvar[p]);
        // Row p of M = Aᵀ W A from π = p on: Σ u V[r, p..].
        let mr = &mut mrow[p..];
        mr.fill(0.0);
        for q in st.pstart[p]..st.pstart[p + 1] {
            let (r, u) = (st.arow[q], st.acoef[q]);
            for (x, y) in mr.iter_mut().zip(&vt[r * np + p..r * np + np]) {
                *x += u * y;
            }
        }
        let vcp = &vt[cp * np + p..cp * np + np];
        let wc = &w[cp * m..cp * m + m];
        let vp = &vcol[p * m..p * m + m];
        let anchors = &st.anchor[p..];
        let vars = &st.pvar[p..];
        for (j, ((&cr, &kr), (&vc, &mpr))) in anchors
            .iter()
            .zip(vars)
            .zip(vcp.iter().zip(mr.iter()))
            .enumerate()
        {
            // Added even when zero: the sums start at +0 and never become −0
            // (x + (−x) = +0), so adding ±0 leaves every entry's bits as they are.
            let h = 2.0 * (vp[cr] * vc + mpr * wc[cr]);
            // Lower triangle only (pieces are sorted by variable, so kr ≥ kp): two
            // distinct pieces of one variable count twice on its diagonal.
            hs[kr + kp * n] += if j != 0 && kr == kp { 2.0 * h } else { h };
        }
    }
}

/// Copies the lower triangle of a square matrix to the upper one.
fn mirror_lower(h: &mut DMatrix<f64>) {
    let n = h.nrows();
    let hs = h.as_mut_slice();
    for j in 0..n {
        for i in j + 1..n {
            hs[j + i * n] = hs[i + j * n];
        }
    }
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
                evar: Vec::new(),
                row: Vec::new(),
                col: Vec::new(),
                val: Vec::new(),
                pvar: Vec::new(),
                anchor: Vec::new(),
                pstart: Vec::new(),
                arow: Vec::new(),
                acoef: Vec::new(),
            };
            // Pieces sorted by variable (the lower-triangle assembly relies on it).
            let mut terms: Vec<usize> = (0..b.terms.len()).collect();
            terms.sort_by_key(|&t| b.terms[t].0);
            for (k, entries) in terms.into_iter().map(|t| &b.terms[t]) {
                if *k >= n {
                    return Err((bi, format!("variable index {k} ≥ {n}")));
                }
                for &(r, c, x) in entries {
                    if !(c <= r && r < m) {
                        return Err((bi, format!("entry ({r}, {c}) outside the lower triangle")));
                    }
                    if !x.is_finite() {
                        return Err((bi, format!("non-finite coefficient of variable {k}")));
                    }
                    st.evar.push(*k);
                    st.row.push(r);
                    st.col.push(c);
                    st.val.push(x);
                }
                st.add_term(*k, entries);
                if !entries.is_empty() && !signature[*k].contains(&bi) {
                    signature[*k].push(bi);
                }
            }
            st.pstart.push(st.arow.len());
            structs.push(st);
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            (signature[a].len(), &signature[a], a).cmp(&(signature[b].len(), &signature[b], b))
        });
        let sigs: Vec<&Vec<usize>> = order.iter().map(|&k| &signature[k]).collect();
        let pattern = std::sync::Arc::new(Pattern::new(&sigs));
        Ok(Prepared {
            blocks,
            structs,
            n,
            order,
            pattern,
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
        let mut linv = Vec::with_capacity(self.blocks.len());
        let mut work = (Vec::new(), Vec::new(), Vec::new());
        for (bi, (b, st)) in self.blocks.iter().zip(&self.structs).enumerate() {
            let (phi, ch) = chol_logdet(b.eval(v)).ok_or(bi)?;
            barrier += phi;
            let m = b.dim();
            let li = ch
                .l()
                .solve_lower_triangular(&DMatrix::identity(m, m))
                .ok_or(bi)?;
            let winv = li.tr_mul(&li);
            linv.push(li);
            assemble(st, &winv, n, &mut grad, &mut hess, &mut work);
        }
        mirror_lower(&mut hess);
        // A non-finite Hessian entry makes the Cholesky of `factor` fail.
        if !(barrier.is_finite() && grad.iter().all(|g| g.is_finite())) {
            return Err(0);
        }
        Ok(Evaluation {
            barrier,
            grad,
            hess,
            linv,
        })
    }

    /// The Schur complement `M_kl = Σ_i tr(W_i B_ik W_i B_il)` for one symmetric
    /// `W_i` per block (the Hessian's assembly with `W_i` in place of `F_i⁻¹`; the
    /// Nesterov–Todd scaling of [`super::pd`]).
    pub(crate) fn schur(&self, w: &[DMatrix<f64>]) -> DMatrix<f64> {
        let n = self.n;
        let mut grad = vec![0.0; n];
        let mut hess = DMatrix::<f64>::zeros(n, n);
        let mut work = (Vec::new(), Vec::new(), Vec::new());
        for (st, wi) in self.structs.iter().zip(w) {
            assemble(st, wi, n, &mut grad, &mut hess, &mut work);
        }
        mirror_lower(&mut hess);
        hess
    }

    /// `Σ_i ⟨B_ik, Y_i⟩` for every variable `k`, one symmetric `Y_i` per block.
    pub(crate) fn traces(&self, y: &[DMatrix<f64>]) -> Vec<f64> {
        let mut out = vec![0.0; self.n];
        for (st, yi) in self.structs.iter().zip(y) {
            for e in 0..st.row.len() {
                let (r, c) = (st.row[e], st.col[e]);
                let w = if r == c { 1.0 } else { 2.0 };
                out[st.evar[e]] += w * st.val[e] * yi[(r, c)];
            }
        }
        out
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
            l[j * n + j] = hs[cj + self.order[j]] * scale[j] * scale[j] + shift;
            for (r0, r1) in self.pattern.column(j) {
                for i in r0..r1 {
                    l[j * n + i] = hs[cj + self.order[i]] * scale[i] * scale[j];
                }
            }
        }
        // NaN/∞ anywhere in the lower triangle reaches a pivot and fails there.
        if !cholesky_in_place(&mut l, n, &self.pattern) {
            return None;
        }
        Some(Factor {
            n,
            order: self.order.clone(),
            scale,
            l,
            pattern: self.pattern.clone(),
        })
    }

    /// The eigenvalues `μ` of `L_i⁻¹ ΔF_i L_i⁻ᵀ`, `ΔF_i = Σ_k dx_k B_ik`, per block:
    /// along `v + α·dx` the barrier is `φ(v) − Σ log(1 + α μ)`. `None` on
    /// non-finite data or a failed eigen-decomposition.
    pub(crate) fn step_eigenvalues(&self, ev: &Evaluation, dx: &[f64]) -> Option<Vec<Vec<f64>>> {
        let mut out = Vec::with_capacity(self.blocks.len());
        for (df, li) in self.step_matrices(dx).into_iter().zip(&ev.linv) {
            if df.iter().any(|x| !x.is_finite()) {
                return None;
            }
            let mt = li * df * li.transpose();
            let sym = (&mt + mt.transpose()) * 0.5;
            if sym.iter().any(|x| !x.is_finite()) {
                return None;
            }
            // Finite and symmetric: the implicit symmetric QR (Wilkinson shifts)
            // converges; eigenvalues only.
            out.push(sym.symmetric_eigenvalues().iter().copied().collect());
        }
        Some(out)
    }

    /// Whether every `μ` of [`Self::step_eigenvalues`] is below one, decided by a
    /// Cholesky factorization of `(1 − 10⁻⁹) I − L_i⁻¹ ΔF_i L_i⁻ᵀ` per block
    /// instead of an eigen-decomposition: `Some(true)` when every factorization
    /// succeeds (then `μ_max < 1 − 10⁻⁹` up to rounding of order `ε·‖μ‖`, so the
    /// computed eigenvalues are `≤ 1` too whenever `‖μ‖ ≪ 10⁷`), `None` when one
    /// fails or on non-finite data (the caller then computes the eigenvalues,
    /// so the decision is the one they give).
    pub(crate) fn step_below_one(&self, ev: &Evaluation, dx: &[f64]) -> Option<bool> {
        for (df, li) in self.step_matrices(dx).into_iter().zip(&ev.linv) {
            if df.iter().any(|x| !x.is_finite()) {
                return None;
            }
            let mt = li * df * li.transpose();
            let m = mt.nrows();
            let test = DMatrix::<f64>::identity(m, m) * (1.0 - 1e-9) - (&mt + mt.transpose()) * 0.5;
            if test.iter().any(|x| !x.is_finite()) {
                return None;
            }
            nalgebra::Cholesky::new(test)?;
        }
        Some(true)
    }

    /// `ΔF_i = Σ_k dx_k B_ik` for every block (dense, symmetric).
    pub(crate) fn step_matrices(&self, dx: &[f64]) -> Vec<DMatrix<f64>> {
        self.blocks
            .iter()
            .zip(&self.structs)
            .map(|(b, st)| {
                let m = b.dim();
                let mut df = DMatrix::<f64>::zeros(m, m);
                for e in 0..st.row.len() {
                    let x = dx[st.evar[e]] * st.val[e];
                    let (r, c) = (st.row[e], st.col[e]);
                    df[(r, c)] += x;
                    if r != c {
                        df[(c, r)] += x;
                    }
                }
                df
            })
            .collect()
    }

    /// The dual point of a Newton step `dx` at barrier weight `τ`:
    /// `Z_i = (W_i − W_i ΔF_i W_i)/τ = L_i⁻ᵀ (I − L_i⁻¹ ΔF_i L_i⁻ᵀ) L_i⁻¹ / τ`.
    pub(crate) fn dual_matrices(&self, ev: &Evaluation, dx: &[f64], tau: f64) -> Vec<DMatrix<f64>> {
        self.step_matrices(dx)
            .into_iter()
            .zip(&ev.linv)
            .map(|(df, li)| {
                let m = li.nrows();
                let inner = DMatrix::<f64>::identity(m, m) - li * df * li.transpose();
                let z = li.transpose() * inner * li / tau;
                (&z + z.transpose()) * 0.5
            })
            .collect()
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
        if d1.abs() <= 1e-12 * (a.abs() + d0.abs()) || (hi.is_finite() && hi - lo <= 1e-15 * hi) {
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
/// Far from the center (`λ > 1/4`) the step length is the exact minimizer of `φ`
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
    analytic_center_until(blocks, start, tol, max_iter, None)
}

/// [`analytic_center`] that also stops when `deadline` has passed (checked
/// before every Newton step, so a run that finishes in time is the same to the
/// bit as without it): [`NewtonError::TimeLimit`].
///
/// Size: about 85 lines: one damped Newton iteration (step, decrement, the
/// stopping rule with its two polishing steps, the exact line search and the
/// feasibility backtracking), whose stopping rule reads the state of the last
/// iteration.
pub fn analytic_center_until(
    blocks: &[AffineLmi],
    start: &[f64],
    tol: f64,
    max_iter: usize,
    deadline: Option<std::time::Instant>,
) -> Result<NewtonOutcome, NewtonError> {
    let n = start.len();
    let prep =
        Prepared::new(blocks, n).map_err(|(block, _)| NewtonError::InfeasibleStart { block })?;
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
        if deadline.is_some_and(|d| std::time::Instant::now() >= d) {
            return Err(NewtonError::TimeLimit {
                iterations: it,
                decrement: dec,
            });
        }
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

    /// Center of the interval 0 < x < 1 written as two 1×1 LMIs x > 0, 1 − x > 0: x = 1/2.
    #[test]
    fn deadline_stops_the_center_and_changes_nothing_before_it() {
        // The interval 0 < x < 1 as two 1×1 LMIs, from x = 0.01 (not centered).
        let b1 = AffineLmi {
            constant: DMatrix::from_element(1, 1, 0.0),
            terms: vec![(0, vec![(0, 0, 1.0)])],
        };
        let b2 = AffineLmi {
            constant: DMatrix::from_element(1, 1, 1.0),
            terms: vec![(0, vec![(0, 0, -1.0)])],
        };
        let blocks = [b1, b2];
        let plain = analytic_center(&blocks, &[0.01], 1e-12, 100).unwrap();
        let far = std::time::Instant::now() + std::time::Duration::from_secs(3600);
        let late = analytic_center_until(&blocks, &[0.01], 1e-12, 100, Some(far)).unwrap();
        assert_eq!(plain.v, late.v);
        let r = analytic_center_until(
            &blocks,
            &[0.01],
            1e-12,
            100,
            Some(std::time::Instant::now()),
        );
        assert!(
            matches!(r, Err(NewtonError::TimeLimit { iterations: 0, .. })),
            "{r:?}"
        );
    }

    #[test]
    fn interval_center() {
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

    /// Center of {[[1, x], [x, 1]] ≻ 0} is x = 0; of {[[a, x],[x, 1]] ≻ 0, 2 − a > 0}:
    /// maximize log(a − x²) + log(2 − a) ⇒ x = 0, a = 1.
    #[test]
    fn matrix_center() {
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

    /// A deterministic pseudo-random sequence in [−1, 1).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Random sparse blocks (several entries per variable, diagonal and
    /// off-diagonal, a variable repeated in two terms, variables shared by some
    /// blocks only), positive definite at `v = 0` thanks to a large constant.
    fn random_blocks(n: usize, seed: u64) -> Vec<AffineLmi> {
        let mut st = seed;
        let dims = [5usize, 3, 4];
        dims.iter()
            .enumerate()
            .map(|(bi, &m)| {
                let mut terms = Vec::new();
                for k in 0..n {
                    if (k + bi) % 3 == 0 && bi != 0 {
                        continue; // not every variable in every block
                    }
                    let ne = 1 + ((lcg(&mut st) + 1.0) * 2.0) as usize;
                    let mut e = Vec::new();
                    for _ in 0..ne {
                        let r = ((lcg(&mut st) + 1.0) * 0.5 * m as f64) as usize % m;
                        let c = ((lcg(&mut st) + 1.0) * 0.5 * m as f64) as usize % m;
                        e.push((r.max(c), r.min(c), lcg(&mut st)));
                    }
                    terms.push((k, e));
                }
                // a repeated variable
                terms.push((1, vec![(m - 1, 0, 0.7)]));
                AffineLmi {
                    constant: DMatrix::identity(m, m) * 10.0,
                    terms,
                }
            })
            .collect()
    }

    /// The sparse piece-wise assembly equals the dense formulas
    /// `g_k = −Σ tr(W B_k)`, `H_kl = Σ tr(W B_k W B_l)`, and the structured
    /// Cholesky solves `H x = b` like a dense one.
    #[test]
    fn sparse_assembly_and_factor_match_dense() {
        let n = 7;
        let blocks = random_blocks(n, 42);
        let mut st = 7u64;
        let v: Vec<f64> = (0..n).map(|_| 0.3 * lcg(&mut st)).collect();
        let prep = Prepared::new(&blocks, n).unwrap();
        let ev = prep.evaluate(&v).unwrap();
        let mut g = vec![0.0; n];
        let mut h = DMatrix::<f64>::zeros(n, n);
        let dense = |b: &AffineLmi, k: usize| {
            let m = b.dim();
            let mut bk = DMatrix::<f64>::zeros(m, m);
            for (j, e) in &b.terms {
                if *j == k {
                    for &(r, c, x) in e {
                        bk[(r, c)] += x;
                        if r != c {
                            bk[(c, r)] += x;
                        }
                    }
                }
            }
            bk
        };
        for b in &blocks {
            let w = b.eval(&v).try_inverse().unwrap();
            for k in 0..n {
                let bk = dense(b, k);
                g[k] -= (&w * &bk).trace();
                for l in 0..n {
                    h[(k, l)] += (&w * &bk * &w * dense(b, l)).trace();
                }
            }
        }
        for k in 0..n {
            assert!((ev.grad[k] - g[k]).abs() <= 1e-12 * (1.0 + g[k].abs()));
            for l in 0..n {
                assert!(
                    (ev.hess[(k, l)] - h[(k, l)]).abs() <= 1e-12 * (1.0 + h[(k, l)].abs()),
                    "H[{k},{l}]: {} vs {}",
                    ev.hess[(k, l)],
                    h[(k, l)]
                );
            }
        }
        let rhs: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
        let x = prep.factor(&ev.hess).unwrap().solve(&rhs);
        let want = h
            .clone()
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_vec(rhs));
        for i in 0..n {
            assert!((x[i] - want[i]).abs() <= 1e-10 * (1.0 + want[i].abs()));
        }
    }

    /// The AVX2 builds of the assembly, the Cholesky and the solve (chosen at
    /// run time) give the same bits as the baseline builds of the same code, on
    /// random blocks of several sizes (on a CPU without AVX2 both calls run the
    /// baseline build, and the test only checks that it is deterministic).
    #[test]
    fn avx2_kernels_give_the_baseline_bits() {
        for (n, seed) in [(7, 42), (11, 5), (16, 9)] {
            let blocks = random_blocks(n, seed);
            let mut st = seed ^ 0x5555;
            let v: Vec<f64> = (0..n).map(|_| 0.3 * lcg(&mut st)).collect();
            let prep = Prepared::new(&blocks, n).unwrap();
            let (mut g1, mut g2) = (vec![0.0; n], vec![0.0; n]);
            let (mut h1, mut h2) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
            let mut work = (Vec::new(), Vec::new(), Vec::new());
            for (b, sb) in blocks.iter().zip(&prep.structs) {
                let w = b.eval(&v).try_inverse().unwrap();
                let w = (&w + w.transpose()) * 0.5;
                assemble(sb, &w, n, &mut g1, &mut h1, &mut work);
                assemble_body(sb, &w, n, &mut g2, &mut h2, &mut work);
            }
            let bits = |x: &[f64]| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&g1), bits(&g2));
            assert_eq!(bits(h1.as_slice()), bits(h2.as_slice()));
            mirror_lower(&mut h1);
            let fac = prep.factor(&h1).unwrap();
            let mut l = fac.l.clone();
            // The factor again from the same scaled, reordered lower triangle.
            for j in 0..n {
                for i in j..n {
                    l[j * n + i] = h1[(fac.order[i], fac.order[j])] * fac.scale[i] * fac.scale[j];
                }
            }
            assert!(cholesky_body(&mut l, n, &prep.pattern));
            for j in 0..n {
                let rows = std::iter::once((j, j + 1)).chain(prep.pattern.column(j));
                for (r0, r1) in rows {
                    assert_eq!(
                        bits(&l[j * n + r0..j * n + r1]),
                        bits(&fac.l[j * n + r0..j * n + r1])
                    );
                }
            }
            let rhs: Vec<f64> = (0..n).map(|i| 1.0 - 0.1 * i as f64).collect();
            assert_eq!(bits(&fac.solve(&rhs)), bits(&solve_body(&fac, &rhs)));
        }
    }

    /// `h(α) = −log(1 + α) − log(1 − α/2)` is minimal at α = 1/2; with `a < 0`
    /// and every `μ ≥ 0` the line search is unbounded.
    #[test]
    fn exact_line_search() {
        match line_minimize(0.0, &[1.0, -0.5]) {
            LineMin::Step(a) => assert!((a - 0.5).abs() < 1e-12, "{a}"),
            other => panic!("{other:?}"),
        }
        // a·α − log(1 + α): minimum at α = 1/a − 1.
        match line_minimize(0.25, &[1.0]) {
            LineMin::Step(a) => assert!((a - 3.0).abs() < 1e-10, "{a}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(line_minimize(-1.0, &[1.0, 0.0]), LineMin::Unbounded);
    }
}
