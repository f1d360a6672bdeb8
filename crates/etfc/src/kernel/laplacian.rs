//! The Laplacian product of eq. (4), `out_i = Σ_j L_ij v_j`, for all agents at
//! once ([`Laplacian::apply`]) or row by row ([`Laplacian::row`]) with the same
//! arithmetic in the same order.

use super::prefetch;
use crate::graph::Graph;
use rayon::prelude::*;

/// The Laplacian product `out_i = Σ_j L_ij v_j` on blocks of width `w`
/// (eq. (4)): `O(N + E)` on sparse graphs, `O(N)` on a complete graph with one
/// common weight `c`, where `Σ_j L_ij v_j = c·(N·v_i − Σ_j v_j)`.
pub(crate) struct Laplacian<'a> {
    g: &'a Graph,
    pub(crate) complete: Option<f64>,
    w: usize,
}

impl<'a> Laplacian<'a> {
    pub(crate) fn new(g: &'a Graph, w: usize) -> Self {
        Laplacian {
            g,
            complete: g.uniform_complete_weight(),
            w,
        }
    }

    pub(crate) fn apply(&self, v: &[f64], out: &mut [f64]) {
        let (n, w) = (self.g.n(), self.w);
        if let Some(c) = self.complete {
            let mut sum = [0.0f64; 8];
            let mut big = Vec::new();
            let sum: &mut [f64] = if w <= 8 {
                &mut sum[..w]
            } else {
                big.resize(w, 0.0);
                &mut big
            };
            for vi in v.chunks_exact(w) {
                for (s, x) in sum.iter_mut().zip(vi) {
                    *s += x;
                }
            }
            let nf = n as f64;
            for (oi, vi) in out.chunks_exact_mut(w).zip(v.chunks_exact(w)) {
                for q in 0..w {
                    oi[q] = c * (nf * vi[q] - sum[q]);
                }
            }
            return;
        }
        match w {
            1 => self.apply_sparse::<1>(v, out),
            2 => self.apply_sparse::<2>(v, out),
            3 => self.apply_sparse::<3>(v, out),
            4 => self.apply_sparse::<4>(v, out),
            _ => {
                for i in 0..n {
                    let d = self.g.degree(i);
                    let oi = &mut out[i * w..(i + 1) * w];
                    for q in 0..w {
                        oi[q] = d * v[i * w + q];
                    }
                    for &(j, wij) in self.g.stored_neighbors(i) {
                        let vj = &v[j * w..(j + 1) * w];
                        for q in 0..w {
                            oi[q] -= wij * vj[q];
                        }
                    }
                }
            }
        }
    }

    /// Rows `i` of [`Laplacian::apply`] for several vectors at once: `v` holds
    /// per agent a block of stride `bs` whose first `acc.len()` entries are the
    /// vectors' blocks side by side, and `acc = Σ_j L_ij v_j` on those entries,
    /// each with the arithmetic of `apply`, in the same order. `sum` must be
    /// `Σ_j v_j` (in agent order) on a complete graph with one weight.
    #[inline(always)]
    pub(crate) fn rows_of(&self, i: usize, v: &[f64], bs: usize, sum: &[f64], acc: &mut [f64]) {
        let m = acc.len();
        let vi = &v[i * bs..i * bs + m];
        if let Some(c) = self.complete {
            let nf = self.g.n() as f64;
            let sum = &sum[..m];
            for q in 0..m {
                acc[q] = c * (nf * vi[q] - sum[q]);
            }
            return;
        }
        let d = self.g.degree(i);
        for q in 0..m {
            acc[q] = d * vi[q];
        }
        for &(j, wij) in self.g.stored_neighbors(i) {
            let vj = &v[j * bs..j * bs + m];
            for q in 0..m {
                acc[q] -= wij * vj[q];
            }
        }
    }

    /// Row `j` of [`Laplacian::add_delta`] for the senders `sent` (all of them
    /// in one round), with `Δv_s` at offset `off` of the blocks of stride `bs`
    /// in `dv` and, on a complete graph, `sum = Σ_s Δv_s` over the senders in
    /// ascending order. The same arithmetic in the same order as `add_delta`,
    /// which needs symmetric stored weights on a sparse graph
    /// ([`Laplacian::symmetric`]). Returns whether a neighbor of `j` sent.
    /// Starts loading the blocks `v[j·bs ..]` of row `i`'s stored neighbors
    /// `j` (only of those for which `sent` holds), for a gathering loop that
    /// reaches row `i` a few rows later ([`super::PREFETCH_AHEAD`]); nothing
    /// for a complete graph or `i ≥ n`. Changes no result.
    #[inline(always)]
    pub(crate) fn prefetch_row(
        &self,
        i: usize,
        v: &[f64],
        bs: usize,
        sent: impl Fn(usize) -> bool,
    ) {
        if self.complete.is_some() || i >= self.g.n() {
            return;
        }
        for &(j, _) in self.g.stored_neighbors(i) {
            if sent(j) {
                prefetch(v, j * bs);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn row_delta(
        &self,
        j: usize,
        sent: impl Fn(usize) -> bool,
        dv: &[f64],
        bs: usize,
        off: usize,
        sum: &[f64],
        out: &mut [f64],
    ) -> bool {
        let w = out.len();
        let dvj = &dv[j * bs + off..j * bs + off + w];
        if let Some(c) = self.complete {
            let nf = self.g.n() as f64;
            let sum = &sum[..w];
            for q in 0..w {
                out[q] -= c * sum[q];
            }
            if sent(j) {
                for q in 0..w {
                    out[q] += c * nf * dvj[q];
                }
            }
            return true;
        }
        // Senders in ascending order: j itself at its place among the neighbors.
        let mut own = !sent(j);
        let mut touched = false;
        for &(s, wsj) in self.g.stored_neighbors(j) {
            if !own && s > j {
                let dj = self.g.degree(j);
                for q in 0..w {
                    out[q] += dj * dvj[q];
                }
                own = true;
            }
            if sent(s) {
                touched = true;
                let ds = &dv[s * bs + off..s * bs + off + w];
                for q in 0..w {
                    out[q] -= wsj * ds[q];
                }
            }
        }
        if !own {
            let dj = self.g.degree(j);
            for q in 0..w {
                out[q] += dj * dvj[q];
            }
        }
        touched
    }

    /// Whether the stored neighbor lists are sorted and every stored weight
    /// `w_ij` equals `w_ji` bit for bit (so that row `j` of `add_delta` can be
    /// gathered from `j`'s own neighbor list, see [`Laplacian::row_delta`]).
    pub(crate) fn symmetric(&self) -> bool {
        // Each row's test is independent: a parallel `all` gives the same
        // answer, and at 10^6 agents the binary searches in random rows
        // (memory latency) cost about 0.7 s a run on one core.
        (0..self.g.n()).into_par_iter().with_min_len(4096).all(|i| {
            let ni = self.g.stored_neighbors(i);
            ni.windows(2).all(|p| p[0].0 < p[1].0)
                && ni.iter().all(|&(j, w)| {
                    let nj = self.g.stored_neighbors(j);
                    nj.binary_search_by(|e| e.0.cmp(&i))
                        .is_ok_and(|p| nj[p].1.to_bits() == w.to_bits())
                })
        })
    }

    /// The sparse product with a block width known at compile time.
    fn apply_sparse<const W: usize>(&self, v: &[f64], out: &mut [f64]) {
        let blocks: &[[f64; W]] = as_blocks(v);
        let outb: &mut [[f64; W]] = as_blocks_mut(out);
        for (i, oi) in outb.iter_mut().enumerate() {
            let d = self.g.degree(i);
            let mut acc = [0.0; W];
            for q in 0..W {
                acc[q] = d * blocks[i][q];
            }
            for &(j, wij) in self.g.stored_neighbors(i) {
                let vj = &blocks[j];
                for q in 0..W {
                    acc[q] -= wij * vj[q];
                }
            }
            *oi = acc;
        }
    }

    /// `out += L·Δv` where `Δv` is non-zero only at the agents `idx` (values
    /// `dv`, `w` per agent): `O(Σ deg)` on sparse graphs, `O(N)` on a complete one.
    pub(crate) fn add_delta(&self, idx: &[usize], dv: &[f64], out: &mut [f64]) {
        let w = self.w;
        if let Some(c) = self.complete {
            let nf = self.g.n() as f64;
            let mut sum = vec![0.0; w];
            for d in dv.chunks_exact(w) {
                for q in 0..w {
                    sum[q] += d[q];
                }
            }
            for o in out.chunks_exact_mut(w) {
                for q in 0..w {
                    o[q] -= c * sum[q];
                }
            }
            for (&i, d) in idx.iter().zip(dv.chunks_exact(w)) {
                for q in 0..w {
                    out[i * w + q] += c * nf * d[q];
                }
            }
            return;
        }
        match w {
            1 => self.add_delta_sparse::<1>(idx, dv, out),
            2 => self.add_delta_sparse::<2>(idx, dv, out),
            3 => self.add_delta_sparse::<3>(idx, dv, out),
            4 => self.add_delta_sparse::<4>(idx, dv, out),
            _ => {
                for (&i, d) in idx.iter().zip(dv.chunks_exact(w)) {
                    let di = self.g.degree(i);
                    for q in 0..w {
                        out[i * w + q] += di * d[q];
                    }
                    for &(j, wij) in self.g.stored_neighbors(i) {
                        for q in 0..w {
                            out[j * w + q] -= wij * d[q];
                        }
                    }
                }
            }
        }
    }

    /// The sparse `add_delta` with a block width known at compile time.
    fn add_delta_sparse<const W: usize>(&self, idx: &[usize], dv: &[f64], out: &mut [f64]) {
        let outb: &mut [[f64; W]] = as_blocks_mut(out);
        for (&i, d) in idx.iter().zip(as_blocks::<W>(dv)) {
            let di = self.g.degree(i);
            for q in 0..W {
                outb[i][q] += di * d[q];
            }
            for &(j, wij) in self.g.stored_neighbors(i) {
                for q in 0..W {
                    outb[j][q] -= wij * d[q];
                }
            }
        }
    }
}

/// `&[f64]` (length a multiple of `W`) as `&[[f64; W]]`.
fn as_blocks<const W: usize>(v: &[f64]) -> &[[f64; W]] {
    let (blocks, rest) = v.as_chunks::<W>();
    debug_assert!(rest.is_empty());
    blocks
}

/// `&mut [f64]` as `&mut [[f64; W]]`.
fn as_blocks_mut<const W: usize>(v: &mut [f64]) -> &mut [[f64; W]] {
    let (blocks, rest) = v.as_chunks_mut::<W>();
    debug_assert!(rest.is_empty());
    blocks
}

impl Laplacian<'_> {
    /// Row `i` of the product, `out = Σ_j L_ij v_j`, with `v_j` looked up by
    /// `v(j)`; `sum` must be `Σ_j v_j` (in agent order) on a complete graph with
    /// one weight. The same arithmetic, in the same order, as [`Laplacian::apply`].
    pub(crate) fn row<'v>(
        &self,
        i: usize,
        v: impl Fn(usize) -> &'v [f64],
        sum: &[f64],
        out: &mut [f64],
    ) {
        let vi = v(i);
        if let Some(c) = self.complete {
            let nf = self.g.n() as f64;
            for q in 0..self.w {
                out[q] = c * (nf * vi[q] - sum[q]);
            }
            return;
        }
        let d = self.g.degree(i);
        for q in 0..self.w {
            out[q] = d * vi[q];
        }
        for &(j, wij) in self.g.stored_neighbors(i) {
            let vj = v(j);
            for q in 0..self.w {
                out[q] -= wij * vj[q];
            }
        }
    }

    /// `Σ_j v_j` over the blocks given in agent order (the complete-graph sum of
    /// [`Laplacian::apply`]).
    pub(crate) fn block_sum<'v>(&self, blocks: impl Iterator<Item = &'v [f64]>, sum: &mut [f64]) {
        sum.fill(0.0);
        for vi in blocks {
            for (s, x) in sum.iter_mut().zip(vi) {
                *s += x;
            }
        }
    }

    /// Row `i` of `out += L·Δv` for the senders `idx` (ascending) with changes
    /// `dv`: the same arithmetic, in the same order, as [`Laplacian::add_delta`].
    pub(crate) fn row_add_delta(&self, i: usize, idx: &[usize], dv: &[f64], out: &mut [f64]) {
        let w = self.w;
        if let Some(c) = self.complete {
            let nf = self.g.n() as f64;
            let mut sum = [0.0f64; 8];
            let mut big = Vec::new();
            let sum: &mut [f64] = if w <= 8 {
                &mut sum[..w]
            } else {
                big.resize(w, 0.0);
                &mut big
            };
            for d in dv.chunks_exact(w) {
                for q in 0..w {
                    sum[q] += d[q];
                }
            }
            for q in 0..w {
                out[q] -= c * sum[q];
            }
            for (&s, d) in idx.iter().zip(dv.chunks_exact(w)) {
                if s == i {
                    for q in 0..w {
                        out[q] += c * nf * d[q];
                    }
                }
            }
            return;
        }
        for (&s, d) in idx.iter().zip(dv.chunks_exact(w)) {
            if s == i {
                let di = self.g.degree(i);
                for q in 0..w {
                    out[q] += di * d[q];
                }
            } else if let Some(&(_, wsi)) = self.g.stored_neighbors(s).iter().find(|e| e.0 == i) {
                for q in 0..w {
                    out[q] -= wsi * d[q];
                }
            }
        }
    }
}
