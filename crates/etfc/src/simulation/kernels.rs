//! The per-agent arithmetic shared by the network simulator ([`super::simulate`])
//! and the agent runtime ([`crate::agent`]): the model and controller evaluation,
//! the estimators' predictions, the plant update and the Laplacian rows of eq. (4).
//!
//! Both callers run exactly these functions in the same order, which is why an
//! agent-by-agent run reproduces the vectorized simulator bit for bit.

use crate::estimator::CleHeading;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::model::{LpvModel, Scheduling};
use nalgebra::DMatrix;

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
    /// ([`Laplacian::symmetric`]). Returns whether a neighbour of `j` sent.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn row_delta(
        &self,
        j: usize,
        sent: &[bool],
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
            if sent[j] {
                for q in 0..w {
                    out[q] += c * nf * dvj[q];
                }
            }
            return true;
        }
        // Senders in ascending order: j itself at its place among the neighbours.
        let mut own = !sent[j];
        let mut touched = false;
        for &(s, wsj) in self.g.stored_neighbors(j) {
            if !own && s > j {
                let dj = self.g.degree(j);
                for q in 0..w {
                    out[q] += dj * dvj[q];
                }
                own = true;
            }
            if sent[s] {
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

    /// Whether the stored neighbour lists are sorted and every stored weight
    /// `w_ij` equals `w_ji` bit for bit (so that row `j` of `add_delta` can be
    /// gathered from `j`'s own neighbour list, see [`Laplacian::row_delta`]).
    pub(crate) fn symmetric(&self) -> bool {
        (0..self.g.n()).all(|i| {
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

#[inline]
pub(crate) fn sq(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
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

/// Agents per parallel task.
pub(crate) const CHUNK: usize = 256;
/// Below this many agents the per-agent loops run on the calling thread.
pub const PARALLEL_MIN_AGENTS: usize = 1024;

/// `v ← R(φ)·v` on pairs with precomputed `(cos φ, sin φ)`.
#[inline]
pub(crate) fn rot_into(cs: (f64, f64), v: &mut [f64]) {
    let (c, s) = cs;
    for pair in v.chunks_exact_mut(2) {
        let (a, b) = (pair[0], pair[1]);
        pair[0] = c * a + s * b;
        pair[1] = -s * a + c * b;
    }
}

/// `v ← R(φ)ᵀ·v` on pairs with precomputed `(cos φ, sin φ)`.
#[inline]
pub(crate) fn rot_world(cs: (f64, f64), v: &mut [f64]) {
    rot_into((cs.0, -cs.1), v);
}

/// The model evaluated for simulation, without allocation per step.
///
/// The vertex matrices are stacked row-major, `[A^1 … A^s]` and
/// `[F^1 … F^s]` with `F^l = [F_x^l F_ζ^l]`, so that `Σ_l α_l M^l v` is one
/// dot product per row with the stacked vector `α ⊗ v`; matrices that do not
/// depend on θ are applied once instead of once per vertex.
#[derive(Clone)]
pub(crate) struct Eval<'a> {
    model: &'a LpvModel,
    clamp: bool,
    nx: usize,
    s: usize,
    a_rows: Vec<f64>,
    bu_rows: Vec<f64>,
    bw_rows: Vec<f64>,
    cy_rows: Vec<f64>,
    f_rows: Vec<f64>,
    cy_const: bool,
    bu_const: bool,
    bw_const: bool,
    c_phi: Vec<f64>,
    theta: Vec<f64>,
    pub(crate) fixed_theta: bool,
    pub(crate) fixed_buf: Vec<f64>,
    zbuf: Vec<f64>,
    /// Which compiled kernel [`Eval::measure`], [`Eval::predict`] and
    /// [`Eval::plant`] dispatch to.
    pub(crate) shape: Shape,
    /// Whether the masked unicycle kernels apply ([`Eval::unicycle_pattern`]).
    pub(crate) sparse: bool,
    /// `C_θ` row-major (nθ × nx), and the box `Θ` with `θ_max − θ_min`.
    c_theta_rows: Vec<f64>,
    theta_lo: Vec<f64>,
    theta_hi: Vec<f64>,
}

/// The model dimensions with kernels compiled for them (loops over constant
/// bounds, no scratch buffers); any other shape runs the generic kernels. Both
/// perform the same floating-point operations in the same order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Shape {
    /// Runtime dimensions.
    Generic,
    /// `nx = 4, nu = 2, ny = 2, nw = 4, nθ = 1` (the unicycle).
    U4x2x2x4x1,
}

impl Shape {
    fn of(nx: usize, nu: usize, ny: usize, nw: usize, nt: usize) -> Self {
        match (nx, nu, ny, nw, nt) {
            (4, 2, 2, 4, 1) => Shape::U4x2x2x4x1,
            _ => Shape::Generic,
        }
    }
}

/// Row-major `[M^1 … M^s]` (or just `M^1` when `single`).
fn stack_rows(ms: &[&DMatrix<f64>], single: bool) -> Vec<f64> {
    let ms = if single { &ms[..1] } else { ms };
    let (r, c) = ms[0].shape();
    let mut out = Vec::with_capacity(r * c * ms.len());
    for i in 0..r {
        for m in ms {
            for j in 0..c {
                out.push(m[(i, j)]);
            }
        }
    }
    out
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for q in 0..4 {
            acc[q] += x[q] * y[q];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `out[r] = rows[r]·z` (add when `add`).
#[inline]
fn rows_times(rows: &[f64], z: &[f64], out: &mut [f64], add: bool) {
    let w = z.len();
    for (o, row) in out.iter_mut().zip(rows.chunks_exact(w)) {
        let v = dot(row, z);
        if add {
            *o += v;
        } else {
            *o = v;
        }
    }
}

/// `buf = α ⊗ v` (vertex-major).
#[inline]
fn kron_into(alpha: &[f64], v: &[f64], buf: &mut [f64]) {
    let n = v.len();
    for (l, a) in alpha.iter().enumerate() {
        for (b, x) in buf[l * n..(l + 1) * n].iter_mut().zip(v) {
            *b = a * x;
        }
    }
}

impl<'a> Eval<'a> {
    pub(crate) fn new(model: &'a LpvModel, gains: &'a Gains, controller: Scheduling) -> Self {
        let v = &model.vertices;
        let all = |f: &dyn Fn(&crate::model::VertexMatrices) -> &DMatrix<f64>| {
            v.iter().all(|m| f(m) == f(&v[0]))
        };
        let (cy_const, bu_const, bw_const) = (all(&|m| &m.cy), all(&|m| &m.bu), all(&|m| &m.bw));
        let pick =
            |f: &dyn Fn(&crate::model::VertexMatrices) -> &DMatrix<f64>| -> Vec<&DMatrix<f64>> {
                v.iter().map(f).collect()
            };
        let f_full: Vec<DMatrix<f64>> = gains
            .vertices
            .iter()
            .map(|g| {
                let mut f = DMatrix::zeros(g.fx.nrows(), g.fx.ncols() + g.fzeta.ncols());
                f.columns_mut(0, g.fx.ncols()).copy_from(&g.fx);
                f.columns_mut(g.fx.ncols(), g.fzeta.ncols())
                    .copy_from(&g.fzeta);
                f
            })
            .collect();
        let f_refs: Vec<&DMatrix<f64>> = f_full.iter().collect();
        let (nx, nu, nw, ny, s) = (model.nx(), model.nu(), model.nw(), model.ny(), v.len());
        let mut ev = Eval {
            model,
            clamp: controller == Scheduling::Clamp,
            nx,
            s,
            a_rows: stack_rows(&pick(&|m| &m.a), false),
            bu_rows: stack_rows(&pick(&|m| &m.bu), bu_const),
            bw_rows: stack_rows(&pick(&|m| &m.bw), bw_const),
            cy_rows: stack_rows(&pick(&|m| &m.cy), cy_const),
            f_rows: stack_rows(&f_refs, false),
            cy_const,
            bu_const,
            bw_const,
            c_phi: model
                .heading_rate
                .as_ref()
                .map_or(vec![0.0; nx], |c| c.iter().copied().collect()),
            theta: vec![0.0; model.ntheta()],
            fixed_theta: false,
            fixed_buf: vec![0.0; model.ntheta()],
            zbuf: vec![0.0; s * (nx + ny).max(nu).max(nw)],
            shape: Shape::of(nx, nu, ny, nw, model.ntheta()),
            c_theta_rows: (0..model.ntheta())
                .flat_map(|j| (0..nx).map(move |k| model.c_theta[(j, k)]))
                .collect(),
            theta_lo: model.theta_min.clone(),
            theta_hi: model.theta_max.clone(),
            sparse: false,
        };
        ev.sparse = ev.unicycle_pattern();
        ev
    }

    /// Plant convex coordinates at `θ = C_θ x` (or the common exogenous θ)
    /// into `alpha`; `true` when θ ∈ Θ.
    pub(crate) fn coords(&mut self, x: &[f64], alpha: &mut [f64]) -> bool {
        if self.fixed_theta {
            self.theta.copy_from_slice(&self.fixed_buf);
        } else {
            self.model.scheduling_into(x, &mut self.theta);
        }
        self.model
            .convex_coordinates_into(&self.theta, false, alpha);
        self.model.contains(&self.theta)
    }

    /// Controller coordinates (clamped or extrapolated) for the last `coords` call.
    pub(crate) fn control_coords(&self, alpha_plant: &[f64], alpha_c: &mut [f64]) {
        if self.clamp && !self.model.contains(&self.theta) {
            self.model
                .convex_coordinates_into(&self.theta, true, alpha_c);
        } else {
            alpha_c.copy_from_slice(alpha_plant);
        }
    }

    /// `out = C_y(α) x`.
    pub(crate) fn output(&mut self, alpha: &[f64], x: &[f64], out: &mut [f64]) {
        if self.cy_const {
            rows_times(&self.cy_rows, x, out, false);
        } else {
            let z = &mut self.zbuf[..self.s * self.nx];
            kron_into(alpha, x, z);
            rows_times(&self.cy_rows, z, out, false);
        }
    }

    /// `u = Σ_l α_l (F_x^l x + F_ζ^l ζ)` (eq. (7)–(8)).
    pub(crate) fn control(&mut self, alpha_c: &[f64], x: &[f64], zeta: &[f64], u: &mut [f64]) {
        let (nx, ny) = (x.len(), zeta.len());
        let w = nx + ny;
        let z = &mut self.zbuf[..self.s * w];
        for (l, a) in alpha_c.iter().enumerate() {
            let zl = &mut z[l * w..(l + 1) * w];
            for (b, v) in zl[..nx].iter_mut().zip(x) {
                *b = a * v;
            }
            for (b, v) in zl[nx..].iter_mut().zip(zeta) {
                *b = a * v;
            }
        }
        rows_times(&self.f_rows, z, u, false);
    }

    /// `out = A(α)x + B_u(α)u + B_w(α)w`.
    pub(crate) fn advance(
        &mut self,
        alpha: &[f64],
        x: &[f64],
        u: &[f64],
        w: Option<&[f64]>,
        out: &mut [f64],
    ) {
        let z = &mut self.zbuf[..self.s * self.nx];
        kron_into(alpha, x, z);
        rows_times(&self.a_rows, z, out, false);
        if self.bu_const {
            rows_times(&self.bu_rows, u, out, true);
        } else {
            let z = &mut self.zbuf[..self.s * u.len()];
            kron_into(alpha, u, z);
            rows_times(&self.bu_rows, z, out, true);
        }
        if let Some(w) = w {
            if self.bw_const {
                rows_times(&self.bw_rows, w, out, true);
            } else {
                let z = &mut self.zbuf[..self.s * w.len()];
                kron_into(alpha, w, z);
                rows_times(&self.bw_rows, z, out, true);
            }
        }
    }

    pub(crate) fn heading_step(&self, x: &[f64]) -> f64 {
        dot(&self.c_phi, x)
    }
}

/// `(cos φ, sin φ)`, the trigonometric pair every rotation uses.
#[inline]
pub(crate) fn trig_of(phi: f64) -> (f64, f64) {
    let (s, c) = phi.sin_cos();
    (c, s)
}

/// `Σ_q (a_q − b_q)²`, the trigger's `e'e` for `e = a − b`.
#[inline]
pub(crate) fn err2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Scratch space of the per-agent kernels (no allocation per step).
#[derive(Clone)]
pub(crate) struct Scratch {
    alpha: Vec<f64>,
    alpha_c: Vec<f64>,
    u: Vec<f64>,
    x_next: Vec<f64>,
    y: Vec<f64>,
}

impl Scratch {
    pub(crate) fn new(model: &LpvModel) -> Self {
        Scratch {
            alpha: vec![0.0; model.n_vertices()],
            alpha_c: vec![0.0; model.n_vertices()],
            u: vec![0.0; model.nu()],
            x_next: vec![0.0; model.nx()],
            y: vec![0.0; model.ny()],
        }
    }
}

/// What the estimator of one agent `j` is predicting from (step 5 of a step).
pub(crate) struct PredictInput<'b> {
    /// Post-message estimate `x̂^j`.
    pub x_hat: &'b [f64],
    /// Post-message estimate `ζ̂^j` (CLE).
    pub zeta_hat: &'b [f64],
    /// Post-message heading estimate `φ̂^j`.
    pub phi_hat: f64,
    /// `Σ_l L_jl (r^l − p̂^l)` in the world frame (CLE).
    pub lap_hat: &'b [f64],
    /// `(cos, sin)` of the true heading when `j` sent at this step.
    pub sent_trig: Option<(f64, f64)>,
    /// Step index `k`.
    pub k: usize,
}

/// The predictions for `k + 1` of one agent (outputs of [`Eval::predict`]).
pub(crate) struct PredictOutput<'b> {
    /// `x̃^j`.
    pub x_til: &'b mut [f64],
    /// `ζ̃^j` (CLE only; untouched otherwise).
    pub zeta_til: &'b mut [f64],
    /// `φ̃^j`.
    pub phi_til: &'b mut f64,
    /// `(cos, sin)` of `φ̃^j`: on entry that of the previous prediction.
    pub trig_til: &'b mut (f64, f64),
    /// World output `p̃^j`.
    pub p_til: &'b mut [f64],
}

/// The true state of one agent that the plant step (eq. (6), (10)) advances.
pub(crate) struct PlantState<'b> {
    /// `x^i`.
    pub x: &'b mut [f64],
    /// `ζ^i`.
    pub zeta: &'b mut [f64],
    /// `z̃^i`.
    pub ztil: &'b mut [f64],
    /// `φ^i`.
    pub phi: &'b mut f64,
}

/// What the plant step of one agent reads (all from step `k`).
pub(crate) struct PlantInput<'b> {
    /// World reference `r^i`.
    pub r: &'b [f64],
    /// `(cos, sin)` of `φ^i`.
    pub trig: (f64, f64),
    /// Own-frame output `y^i`.
    pub y: &'b [f64],
    /// `Σ_j L_ij (r^j − p̂^j)`, world frame.
    pub lap_hat: &'b [f64],
    /// Plant convex coordinates at `θ^i`.
    pub alpha: &'b [f64],
    /// Input `u^i`.
    pub u: &'b [f64],
    /// Disturbance `w^i` (None: zero).
    pub w: Option<&'b [f64]>,
}

impl Eval<'_> {
    /// Sampling time `Ts` (s).
    pub(crate) fn ts(&self) -> f64 {
        self.model.ts
    }

    /// Scheduling dimension `nθ`.
    pub(crate) fn ntheta(&self) -> usize {
        self.model.ntheta()
    }

    /// `θ = C_θ x` (the scheduling map).
    pub(crate) fn theta_of(&self, x: &[f64]) -> Vec<f64> {
        let mut th = vec![0.0; self.model.ntheta()];
        self.model.scheduling_into(x, &mut th);
        th
    }

    /// Step 1 for one agent: convex coordinates at `θ = C_θ x` into `alpha`, the
    /// input `u` (eq. (7)), the heading pair, the own-frame output `y` and the
    /// world output `p = R(φ)ᵀ y`. Returns the heading pair and whether θ ∉ Θ.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn measure(
        &mut self,
        x: &[f64],
        zeta: &[f64],
        phi: f64,
        frame: bool,
        alpha: &mut [f64],
        sc: &mut Scratch,
        u: &mut [f64],
        y: &mut [f64],
        p: &mut [f64],
    ) -> ((f64, f64), bool) {
        match self.shape {
            Shape::U4x2x2x4x1 if self.sparse => {
                self.measure_fixed::<4, 2, 2, 4, 1, 2, true>(x, zeta, phi, frame, alpha, u, y, p)
            }
            Shape::U4x2x2x4x1 => {
                self.measure_fixed::<4, 2, 2, 4, 1, 2, false>(x, zeta, phi, frame, alpha, u, y, p)
            }
            Shape::Generic => self.measure_generic(x, zeta, phi, frame, alpha, sc, u, y, p),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn measure_generic(
        &mut self,
        x: &[f64],
        zeta: &[f64],
        phi: f64,
        frame: bool,
        alpha: &mut [f64],
        sc: &mut Scratch,
        u: &mut [f64],
        y: &mut [f64],
        p: &mut [f64],
    ) -> ((f64, f64), bool) {
        let outside = !self.coords(x, alpha);
        self.control_coords(alpha, &mut sc.alpha_c);
        self.control(&sc.alpha_c, x, zeta, u);
        let tr = if frame { trig_of(phi) } else { (1.0, 0.0) };
        self.output(alpha, x, y);
        p.copy_from_slice(y);
        rot_world(tr, p);
        (tr, outside)
    }

    /// Step 5 for one agent `j`: the OLE (`cle = false`: `x̃ = A(θ̂)x̂`) or CLE
    /// (`x̃ = A(θ̂)x̂ + B_u u(x̂, ζ̂)`, `ζ̃ = ζ̂ + R(φ̄) Σ_l L_jl (r^l − p̂^l)`)
    /// prediction for `k + 1`, with `φ̃ = φ̂ + c_φᵀx̂` and `p̃ = R(φ̃)ᵀ C_y x̃`.
    #[inline(always)]
    pub(crate) fn predict(
        &mut self,
        cle: bool,
        heading: CleHeading,
        frame: bool,
        inp: &PredictInput<'_>,
        out: PredictOutput<'_>,
        sc: &mut Scratch,
    ) {
        match self.shape {
            Shape::U4x2x2x4x1 if self.sparse => {
                self.predict_fixed::<4, 2, 2, 4, 1, 2, true>(cle, heading, frame, inp, out)
            }
            Shape::U4x2x2x4x1 => {
                self.predict_fixed::<4, 2, 2, 4, 1, 2, false>(cle, heading, frame, inp, out)
            }
            Shape::Generic => self.predict_generic(cle, heading, frame, inp, out, sc),
        }
    }

    fn predict_generic(
        &mut self,
        cle: bool,
        heading: CleHeading,
        frame: bool,
        inp: &PredictInput<'_>,
        out: PredictOutput<'_>,
        sc: &mut Scratch,
    ) {
        let xh = inp.x_hat;
        self.coords(xh, &mut sc.alpha);
        if cle {
            self.control_coords(&sc.alpha, &mut sc.alpha_c);
            self.control(&sc.alpha_c, xh, inp.zeta_hat, &mut sc.u);
        } else {
            sc.u.fill(0.0);
        }
        self.advance(&sc.alpha, xh, &sc.u, None, &mut sc.x_next);
        if cle {
            sc.y.copy_from_slice(inp.lap_hat);
            let mut scale = 1.0;
            if frame {
                match heading {
                    CleHeading::Published if inp.k == 0 => scale = 0.0,
                    CleHeading::Published => rot_into(*out.trig_til, &mut sc.y),
                    CleHeading::Estimate => {
                        let cs = inp.sent_trig.unwrap_or(*out.trig_til);
                        rot_into(cs, &mut sc.y)
                    }
                }
            }
            for q in 0..sc.y.len() {
                out.zeta_til[q] = inp.zeta_hat[q] + scale * sc.y[q];
            }
        }
        *out.phi_til = inp.phi_hat + self.heading_step(xh);
        out.x_til.copy_from_slice(&sc.x_next);
        self.coords(&sc.x_next, &mut sc.alpha);
        self.output(&sc.alpha, &sc.x_next, out.p_til);
        if frame {
            *out.trig_til = trig_of(*out.phi_til);
            rot_world(*out.trig_til, out.p_til);
        }
    }

    /// Step 4 for one agent: `z̃⁺ = −α_z z̃ + β_z (R(φ)r − y)` (eq. (10)),
    /// `ζ⁺ = ζ + η̂` with `η̂ = R(φ) Σ_j L_ij (r^j − p̂^j)` (eq. (4), (6)),
    /// `x⁺ = A x + B_u u + B_w w` and `φ⁺ = φ + c_φᵀx`.
    #[inline(always)]
    pub(crate) fn plant(
        &mut self,
        alpha_z: f64,
        beta_z: f64,
        frame: bool,
        inp: &PlantInput<'_>,
        st: PlantState<'_>,
        sc: &mut Scratch,
    ) {
        match self.shape {
            Shape::U4x2x2x4x1 if self.sparse => {
                self.plant_fixed::<4, 2, 2, 4, 1, 2, true>(alpha_z, beta_z, frame, inp, st)
            }
            Shape::U4x2x2x4x1 => {
                self.plant_fixed::<4, 2, 2, 4, 1, 2, false>(alpha_z, beta_z, frame, inp, st)
            }
            Shape::Generic => self.plant_generic(alpha_z, beta_z, frame, inp, st, sc),
        }
    }

    fn plant_generic(
        &mut self,
        alpha_z: f64,
        beta_z: f64,
        frame: bool,
        inp: &PlantInput<'_>,
        st: PlantState<'_>,
        sc: &mut Scratch,
    ) {
        let ny = sc.y.len();
        sc.y.copy_from_slice(inp.r);
        rot_into(inp.trig, &mut sc.y);
        for q in 0..ny {
            st.ztil[q] = -alpha_z * st.ztil[q] + beta_z * (sc.y[q] - inp.y[q]);
        }
        sc.y.copy_from_slice(inp.lap_hat);
        rot_into(inp.trig, &mut sc.y);
        for q in 0..ny {
            st.zeta[q] += sc.y[q];
        }
        self.advance(inp.alpha, st.x, inp.u, inp.w, &mut sc.x_next);
        if frame {
            *st.phi += self.heading_step(st.x);
        }
        st.x.copy_from_slice(&sc.x_next);
    }
}

/// `Σ_{i<len} row_i·z(i)` with the accumulation order of [`dot`] (four
/// partial sums over the chunks of four, then the remainder), over the terms
/// with `mask[i]` only: after inlining with a constant `len` and mask, the
/// loops unroll and the masked terms vanish.
///
/// Leaving out terms `row_i·z(i)` with `row_i = 0` and finite `z(i)` does
/// not change a bit: such a term is ±0, every partial sum starts at +0 and so
/// is never −0 (a sum is −0 only when both operands are), and adding ±0 to
/// anything but −0 returns it unchanged.
#[inline(always)]
fn dot_by(len: usize, row: &[f64], mask: &[bool], z: impl Fn(usize) -> f64) -> f64 {
    let (row, mask) = (&row[..len], &mask[..len]);
    let full = len - len % 4;
    let mut acc = [0.0f64; 4];
    let mut c = 0;
    while c < full {
        for q in 0..4 {
            if mask[c + q] {
                acc[q] += row[c + q] * z(c + q);
            }
        }
        c += 4;
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for i in full..len {
        if mask[i] {
            s += row[i] * z(i);
        }
    }
    s
}

/// Every term kept (the dense kernels).
const DENSE: [bool; 64] = [true; 64];

/// The entries of the unicycle's matrices (docs/method.md §2) that may be non-zero, in
/// the stacked row-major layout of [`Eval`] (`A` over its two vertices; `C_y`,
/// `B_u`, `B_w` constant; `c_φ`, `C_θ`).
struct Pattern {
    a: [bool; 32],
    cy: [bool; 8],
    bu: [bool; 8],
    bw: [bool; 16],
    c_phi: [bool; 4],
    c_theta: [bool; 4],
}

const T: bool = true;
const F: bool = false;

const UNICYCLE: Pattern = Pattern {
    #[rustfmt::skip]
    a: [
        T, T, T, F, T, T, T, F,
        T, T, F, T, T, T, F, T,
        F, F, T, F, F, F, T, F,
        F, F, F, T, F, F, F, T,
    ],
    cy: [T, F, F, F, F, T, F, F],
    bu: [F, F, F, F, T, F, F, T],
    bw: [T, F, F, F, F, T, F, F, F, F, T, F, F, F, F, T],
    c_phi: [F, F, F, T],
    c_theta: [F, F, F, T],
};

/// Whether every entry of `v` is finite with `|v_i| ≤ 10^150` (so that a
/// product of two such entries is finite); false for NaN.
#[inline(always)]
fn bounded(v: &[f64]) -> bool {
    v.iter().all(|a| a.abs() <= 1e150)
}

/// Whether every entry of `v` is finite.
#[inline(always)]
fn finite(v: &[f64]) -> bool {
    v.iter().all(|a| a.is_finite())
}

impl Eval<'_> {
    /// Whether the model's entries outside [`UNICYCLE`] are all zero (and
    /// `C_y`, `B_u`, `B_w` do not depend on θ), so that the masked kernels
    /// compute the same bits as the dense ones on finite data.
    fn unicycle_pattern(&self) -> bool {
        let fits = |v: &[f64], m: &[bool]| {
            v.len() == m.len() && v.iter().zip(m).all(|(x, &keep)| keep || *x == 0.0)
        };
        self.shape == Shape::U4x2x2x4x1
            && self.cy_const
            && self.bu_const
            && self.bw_const
            && fits(&self.a_rows, &UNICYCLE.a)
            && fits(&self.cy_rows, &UNICYCLE.cy)
            && fits(&self.bu_rows, &UNICYCLE.bu)
            && fits(&self.bw_rows, &UNICYCLE.bw)
            && fits(&self.c_phi, &UNICYCLE.c_phi)
            && fits(&self.c_theta_rows, &UNICYCLE.c_theta)
    }
}

/// The kernels for dimensions known at compile time (`S = 2^NT` vertices):
/// the arithmetic of the generic kernels, operation for operation, without
/// scratch buffers and with the stacked vectors `α ⊗ v` formed on the fly.
/// With `SP` (only for the unicycle's dimensions, see [`Eval::unicycle_pattern`])
/// the terms with structurally zero coefficients are left out ([`dot_by`]),
/// after checking that the vectors they multiply are finite; otherwise the
/// dense kernel runs.
impl Eval<'_> {
    /// `θ = C_θ x` (or the common exogenous θ).
    #[inline(always)]
    fn theta_fixed<const NX: usize, const NT: usize, const SP: bool>(
        &self,
        x: &[f64],
    ) -> [f64; NT] {
        let mut th = [0.0; NT];
        if self.fixed_theta {
            th.copy_from_slice(&self.fixed_buf[..NT]);
        } else {
            let m: &[bool] = if SP { &UNICYCLE.c_theta } else { &DENSE };
            let c = &self.c_theta_rows[..NT * NX];
            let x = &x[..NX];
            for (j, t) in th.iter_mut().enumerate() {
                let mut s = 0.0;
                for k in 0..NX {
                    if m[j * NX + k] {
                        s += c[j * NX + k] * x[k];
                    }
                }
                *t = s;
            }
        }
        th
    }

    /// Whether `θ ∈ Θ` ([`LpvModel::contains`]).
    #[inline(always)]
    fn contains_fixed<const NT: usize>(&self, th: &[f64; NT]) -> bool {
        let (lo, hi) = (&self.theta_lo[..NT], &self.theta_hi[..NT]);
        (0..NT).all(|j| th[j] >= lo[j] && th[j] <= hi[j])
    }

    /// The multilinear coordinates ([`LpvModel::convex_coordinates_into`]).
    #[inline(always)]
    fn convex_fixed<const NT: usize, const S: usize>(
        &self,
        th: &[f64; NT],
        clamp: bool,
    ) -> [f64; S] {
        let (lo, hi) = (&self.theta_lo[..NT], &self.theta_hi[..NT]);
        let mut up = [0.0; NT];
        for j in 0..NT {
            let mut t = th[j];
            if clamp {
                t = t.clamp(lo[j], hi[j]);
            }
            up[j] = (t - lo[j]) / (hi[j] - lo[j]);
        }
        let mut alpha = [0.0; S];
        for (l, a) in alpha.iter_mut().enumerate() {
            let mut prod = 1.0;
            for (j, u) in up.iter().enumerate() {
                prod *= if l >> j & 1 == 1 { *u } else { 1.0 - *u };
            }
            *a = prod;
        }
        alpha
    }

    /// Plant coordinates at θ and whether θ ∈ Θ ([`Eval::coords`]).
    #[inline(always)]
    fn coords_fixed<const NX: usize, const NT: usize, const S: usize, const SP: bool>(
        &self,
        x: &[f64],
    ) -> ([f64; NT], [f64; S], bool) {
        let th = self.theta_fixed::<NX, NT, SP>(x);
        let a = self.convex_fixed::<NT, S>(&th, false);
        let inside = self.contains_fixed(&th);
        (th, a, inside)
    }

    /// Controller coordinates ([`Eval::control_coords`]).
    #[inline(always)]
    fn control_coords_fixed<const NT: usize, const S: usize>(
        &self,
        th: &[f64; NT],
        inside: bool,
        alpha: &[f64; S],
    ) -> [f64; S] {
        if self.clamp && !inside {
            self.convex_fixed::<NT, S>(th, true)
        } else {
            *alpha
        }
    }

    /// `u = Σ_l α_l (F_x^l x + F_ζ^l ζ)` ([`Eval::control`]; the gains are dense).
    #[inline(always)]
    fn control_fixed<const NX: usize, const NU: usize, const NY: usize, const S: usize>(
        &self,
        ac: &[f64; S],
        x: &[f64],
        zeta: &[f64],
    ) -> [f64; NU] {
        let (x, zeta) = (&x[..NX], &zeta[..NY]);
        let w = NX + NY;
        let len = S * w;
        let f = &self.f_rows[..NU * len];
        let mut u = [0.0; NU];
        for (r, ur) in u.iter_mut().enumerate() {
            *ur = dot_by(len, &f[r * len..], &DENSE, |i| {
                let (l, q) = (i / w, i % w);
                ac[l] * if q < NX { x[q] } else { zeta[q - NX] }
            });
        }
        u
    }

    /// `out = C_y(α) x` ([`Eval::output`]).
    #[inline(always)]
    fn output_fixed<const NX: usize, const NY: usize, const S: usize, const SP: bool>(
        &self,
        alpha: &[f64; S],
        x: &[f64; NX],
    ) -> [f64; NY] {
        let mut y = [0.0; NY];
        if self.cy_const {
            let m: &[bool] = if SP { &UNICYCLE.cy } else { &DENSE };
            let c = &self.cy_rows[..NY * NX];
            for (r, yr) in y.iter_mut().enumerate() {
                *yr = dot_by(NX, &c[r * NX..], &m[r * NX..], |i| x[i]);
            }
        } else {
            let len = S * NX;
            let c = &self.cy_rows[..NY * len];
            for (r, yr) in y.iter_mut().enumerate() {
                *yr = dot_by(len, &c[r * len..], &DENSE, |i| alpha[i / NX] * x[i % NX]);
            }
        }
        y
    }

    /// `A(α)x + B_u(α)u + B_w(α)w` ([`Eval::advance`]); `u = None` stands for
    /// `u = 0`: with a constant (finite) `B_u` its product is +0 in every row
    /// and leaves the sum (never −0) unchanged, so it is skipped.
    #[inline(always)]
    fn advance_fixed<
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        alpha: &[f64; S],
        x: &[f64; NX],
        u: Option<&[f64; NU]>,
        w: Option<&[f64]>,
    ) -> [f64; NX] {
        let mut out = [0.0; NX];
        let len = S * NX;
        let a = &self.a_rows[..NX * len];
        let m: &[bool] = if SP { &UNICYCLE.a } else { &DENSE };
        for (r, o) in out.iter_mut().enumerate() {
            *o = dot_by(len, &a[r * len..], &m[r * len..], |i| {
                alpha[i / NX] * x[i % NX]
            });
        }
        let zero = [0.0; NU];
        let u = match u {
            None if self.bu_const => None,
            None => Some(&zero),
            u => u,
        };
        if let Some(u) = u {
            if self.bu_const {
                let m: &[bool] = if SP { &UNICYCLE.bu } else { &DENSE };
                let b = &self.bu_rows[..NX * NU];
                for (r, o) in out.iter_mut().enumerate() {
                    *o += dot_by(NU, &b[r * NU..], &m[r * NU..], |i| u[i]);
                }
            } else {
                let len = S * NU;
                let b = &self.bu_rows[..NX * len];
                for (r, o) in out.iter_mut().enumerate() {
                    *o += dot_by(len, &b[r * len..], &DENSE, |i| alpha[i / NU] * u[i % NU]);
                }
            }
        }
        if let Some(w) = w {
            let w = &w[..NW];
            if self.bw_const {
                let m: &[bool] = if SP { &UNICYCLE.bw } else { &DENSE };
                let b = &self.bw_rows[..NX * NW];
                for (r, o) in out.iter_mut().enumerate() {
                    *o += dot_by(NW, &b[r * NW..], &m[r * NW..], |i| w[i]);
                }
            } else {
                let len = S * NW;
                let b = &self.bw_rows[..NX * len];
                for (r, o) in out.iter_mut().enumerate() {
                    *o += dot_by(len, &b[r * len..], &DENSE, |i| alpha[i / NW] * w[i % NW]);
                }
            }
        }
        out
    }

    /// `c_φᵀx` ([`Eval::heading_step`]).
    #[inline(always)]
    fn heading_fixed<const NX: usize, const SP: bool>(&self, x: &[f64; NX]) -> f64 {
        let m: &[bool] = if SP { &UNICYCLE.c_phi } else { &DENSE };
        dot_by(NX, &self.c_phi, m, |i| x[i])
    }

    /// [`Eval::measure`] for compile-time dimensions.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn measure_fixed<
        const NX: usize,
        const NU: usize,
        const NY: usize,
        const NW: usize,
        const NT: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        x: &[f64],
        zeta: &[f64],
        phi: f64,
        frame: bool,
        alpha: &mut [f64],
        u: &mut [f64],
        y: &mut [f64],
        p: &mut [f64],
    ) -> ((f64, f64), bool) {
        debug_assert_eq!(S, 1 << NT);
        let x: &[f64; NX] = x[..NX].try_into().unwrap();
        if SP && !finite(x) {
            // The masked C_θ x and C_y x need a finite x.
            return self.measure_fixed::<NX, NU, NY, NW, NT, S, false>(
                x, zeta, phi, frame, alpha, u, y, p,
            );
        }
        let (th, a, inside) = self.coords_fixed::<NX, NT, S, SP>(x);
        alpha[..S].copy_from_slice(&a);
        let ac = self.control_coords_fixed(&th, inside, &a);
        u[..NU].copy_from_slice(&self.control_fixed::<NX, NU, NY, S>(&ac, x, zeta));
        let tr = if frame { trig_of(phi) } else { (1.0, 0.0) };
        let mut yv = self.output_fixed::<NX, NY, S, SP>(&a, x);
        y[..NY].copy_from_slice(&yv);
        rot_world(tr, &mut yv);
        p[..NY].copy_from_slice(&yv);
        (tr, !inside)
    }

    /// [`Eval::predict`] for compile-time dimensions. The coordinates at the
    /// predicted state are evaluated only when the output matrix depends on θ
    /// (otherwise nothing reads them).
    #[inline(always)]
    fn predict_fixed<
        const NX: usize,
        const NU: usize,
        const NY: usize,
        const NW: usize,
        const NT: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        cle: bool,
        heading: CleHeading,
        frame: bool,
        inp: &PredictInput<'_>,
        out: PredictOutput<'_>,
    ) {
        debug_assert_eq!(S, 1 << NT);
        let dense =
            |out| self.predict_fixed::<NX, NU, NY, NW, NT, S, false>(cle, heading, frame, inp, out);
        let xh: &[f64; NX] = inp.x_hat[..NX].try_into().unwrap();
        if SP && !bounded(xh) {
            return dense(out);
        }
        let (th, a, inside) = self.coords_fixed::<NX, NT, S, SP>(xh);
        let u = if cle {
            let ac = self.control_coords_fixed(&th, inside, &a);
            Some(self.control_fixed::<NX, NU, NY, S>(&ac, xh, inp.zeta_hat))
        } else {
            None
        };
        if SP && !(bounded(&a) && u.as_ref().is_none_or(|u| finite(u))) {
            return dense(out);
        }
        let xn = self.advance_fixed::<NX, NU, NW, S, SP>(&a, xh, u.as_ref(), None);
        if SP && !finite(&xn) {
            return dense(out);
        }
        if cle {
            let mut y: [f64; NY] = inp.lap_hat[..NY].try_into().unwrap();
            let mut scale = 1.0;
            if frame {
                match heading {
                    CleHeading::Published if inp.k == 0 => scale = 0.0,
                    CleHeading::Published => rot_into(*out.trig_til, &mut y),
                    CleHeading::Estimate => {
                        let cs = inp.sent_trig.unwrap_or(*out.trig_til);
                        rot_into(cs, &mut y)
                    }
                }
            }
            let zh = &inp.zeta_hat[..NY];
            for (q, z) in out.zeta_til[..NY].iter_mut().enumerate() {
                *z = zh[q] + scale * y[q];
            }
        }
        *out.phi_til = inp.phi_hat + self.heading_fixed::<NX, SP>(xh);
        out.x_til[..NX].copy_from_slice(&xn);
        let an = if self.cy_const {
            a
        } else {
            self.coords_fixed::<NX, NT, S, SP>(&xn).1
        };
        let mut pt = self.output_fixed::<NX, NY, S, SP>(&an, &xn);
        if frame {
            *out.trig_til = trig_of(*out.phi_til);
            rot_world(*out.trig_til, &mut pt);
        }
        out.p_til[..NY].copy_from_slice(&pt);
    }

    /// [`Eval::plant`] for compile-time dimensions.
    #[inline(always)]
    fn plant_fixed<
        const NX: usize,
        const NU: usize,
        const NY: usize,
        const NW: usize,
        const NT: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        alpha_z: f64,
        beta_z: f64,
        frame: bool,
        inp: &PlantInput<'_>,
        st: PlantState<'_>,
    ) {
        debug_assert_eq!(S, 1 << NT);
        let alpha: &[f64; S] = inp.alpha[..S].try_into().unwrap();
        let u: &[f64; NU] = inp.u[..NU].try_into().unwrap();
        if SP
            && !(bounded(&st.x[..NX])
                && bounded(alpha)
                && finite(u)
                && inp.w.is_none_or(|w| finite(&w[..NW])))
        {
            return self
                .plant_fixed::<NX, NU, NY, NW, NT, S, false>(alpha_z, beta_z, frame, inp, st);
        }
        let mut y: [f64; NY] = inp.r[..NY].try_into().unwrap();
        rot_into(inp.trig, &mut y);
        let (yi, zt) = (&inp.y[..NY], &mut st.ztil[..NY]);
        for q in 0..NY {
            zt[q] = -alpha_z * zt[q] + beta_z * (y[q] - yi[q]);
        }
        let mut e: [f64; NY] = inp.lap_hat[..NY].try_into().unwrap();
        rot_into(inp.trig, &mut e);
        for (z, v) in st.zeta[..NY].iter_mut().zip(&e) {
            *z += v;
        }
        let x: &mut [f64; NX] = (&mut st.x[..NX]).try_into().unwrap();
        let xn = self.advance_fixed::<NX, NU, NW, S, SP>(alpha, x, Some(u), inp.w);
        if frame {
            *st.phi += self.heading_fixed::<NX, SP>(x);
        }
        *x = xn;
    }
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

#[cfg(test)]
mod tests {
    //! The compiled kernels (dense and masked) against the generic ones, bit
    //! for bit, on random data with signed zeros, subnormals, huge values,
    //! infinities and NaN (NaN = NaN; its payload is not compared).
    use super::*;
    use crate::gains::VertexGains;
    use crate::model::{UnicycleParams, VertexMatrices};
    use nalgebra::DVector;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
        /// Mostly ordinary values, sometimes special ones.
        fn value(&mut self) -> f64 {
            const SPECIAL: [f64; 10] = [
                0.0,
                -0.0,
                1e-310,
                -1e-310,
                1e200,
                -1e200,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NAN,
                1.0,
            ];
            match self.next() % 40 {
                k @ 0..=9 => SPECIAL[k as usize],
                10 => self.unit() * 1e150,
                11 => self.unit() * 3.0,
                _ => self.unit(),
            }
        }
        fn vec(&mut self, n: usize, special: bool) -> Vec<f64> {
            (0..n)
                .map(|_| if special { self.value() } else { self.unit() })
                .collect()
        }
    }

    fn same(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
    }

    fn random_model(rng: &mut Rng) -> LpvModel {
        let m = |rng: &mut Rng, r, c| DMatrix::from_fn(r, c, |_, _| rng.unit());
        let vertices = (0..2)
            .map(|_| VertexMatrices {
                a: m(rng, 4, 4),
                bu: m(rng, 4, 2),
                bw: m(rng, 4, 4),
                cy: m(rng, 2, 4),
            })
            .collect();
        LpvModel::from_vertices(
            0.01,
            vec![-1.0],
            vec![1.5],
            vertices,
            m(rng, 1, 4),
            Some(DVector::from_fn(4, |_, _| rng.unit())),
        )
        .unwrap()
    }

    fn random_gains(rng: &mut Rng, model: &LpvModel) -> Gains {
        Gains {
            vertices: (0..2)
                .map(|l| VertexGains {
                    theta: model.vertex_theta(l),
                    fx: DMatrix::from_fn(2, 4, |_, _| rng.unit()),
                    fzeta: DMatrix::from_fn(2, 2, |_, _| rng.unit()),
                })
                .collect(),
            gamma: f64::NAN,
            sigma: 1e-3,
        }
    }

    /// Runs measure, predict (OLE, CLE with both headings) and plant with the
    /// compiled evaluator `fast` and the generic `slow` on the same inputs.
    fn compare<'a>(fast: &mut Eval<'a>, slow: &mut Eval<'a>, rng: &mut Rng, cases: usize) {
        let model = fast.model;
        let mut sc = Scratch::new(model);
        for case in 0..cases {
            let special = case % 3 == 0;
            let x = rng.vec(4, special);
            let zeta = rng.vec(2, special);
            let phi = rng.value();
            let frame = case % 5 != 0;
            let mut out: [_; 2] = std::array::from_fn(|_| {
                (
                    vec![0.0; 2],
                    vec![0.0; 2],
                    vec![0.0; 2],
                    vec![0.0; 2],
                    (0.0, false),
                )
            });
            for (o, ev) in out.iter_mut().zip([&mut *fast, &mut *slow]) {
                let (tr, outside) = ev.measure(
                    &x, &zeta, phi, frame, &mut o.0, &mut sc, &mut o.1, &mut o.2, &mut o.3,
                );
                o.4 = (tr.0 + tr.1, outside);
            }
            assert!(
                same(&out[0].0, &out[1].0) && same(&out[0].1, &out[1].1),
                "measure α, u"
            );
            assert!(
                same(&out[0].2, &out[1].2) && same(&out[0].3, &out[1].3),
                "measure y, p"
            );
            assert!(same(&[out[0].4 .0], &[out[1].4 .0]) && out[0].4 .1 == out[1].4 .1);

            let lap = rng.vec(2, special);
            let sent_trig = (case % 2 == 0).then(|| (rng.value(), rng.value()));
            for (cle, heading) in [
                (false, CleHeading::Estimate),
                (true, CleHeading::Estimate),
                (true, CleHeading::Published),
            ] {
                let inp = PredictInput {
                    x_hat: &x,
                    zeta_hat: &zeta,
                    phi_hat: phi,
                    lap_hat: &lap,
                    sent_trig,
                    k: case % 2,
                };
                let trig0 = (rng.value(), rng.value());
                let mut res: [_; 2] =
                    std::array::from_fn(|_| (vec![0.0; 4], vec![7.0; 2], 0.0, trig0, vec![0.0; 2]));
                for (r, ev) in res.iter_mut().zip([&mut *fast, &mut *slow]) {
                    let o = PredictOutput {
                        x_til: &mut r.0,
                        zeta_til: &mut r.1,
                        phi_til: &mut r.2,
                        trig_til: &mut r.3,
                        p_til: &mut r.4,
                    };
                    ev.predict(cle, heading, frame, &inp, o, &mut sc);
                }
                let (a, b) = (&res[0], &res[1]);
                assert!(
                    same(&a.0, &b.0) && same(&a.1, &b.1) && same(&a.4, &b.4),
                    "predict"
                );
                assert!(
                    same(&[a.2, a.3 .0, a.3 .1], &[b.2, b.3 .0, b.3 .1]),
                    "predict φ̃"
                );
            }

            let (r, y, alpha, u, w) = (
                rng.vec(2, special),
                rng.vec(2, special),
                rng.vec(2, special),
                rng.vec(2, special),
                rng.vec(4, special),
            );
            let trig = (rng.value(), rng.value());
            let ztil = rng.vec(2, special);
            let mut st: [_; 2] =
                std::array::from_fn(|_| (x.clone(), zeta.clone(), ztil.clone(), phi));
            for (s, ev) in st.iter_mut().zip([&mut *fast, &mut *slow]) {
                let inp = PlantInput {
                    r: &r,
                    trig,
                    y: &y,
                    lap_hat: &lap,
                    alpha: &alpha,
                    u: &u,
                    w: (case % 4 == 0).then_some(&w[..]),
                };
                let state = PlantState {
                    x: &mut s.0,
                    zeta: &mut s.1,
                    ztil: &mut s.2,
                    phi: &mut s.3,
                };
                ev.plant(0.01, 0.1, frame, &inp, state, &mut sc);
            }
            let (a, b) = (&st[0], &st[1]);
            assert!(
                same(&a.0, &b.0) && same(&a.1, &b.1) && same(&a.2, &b.2),
                "plant"
            );
            assert!(same(&[a.3], &[b.3]), "plant φ");
        }
    }

    #[test]
    fn compiled_kernels_match_generic_bit_for_bit() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        // The unicycle: masked kernels.
        let uni = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        let g = random_gains(&mut rng, &uni);
        for sched in [Scheduling::Clamp, Scheduling::Extrapolate] {
            let mut fast = Eval::new(&uni, &g, sched);
            assert!(fast.shape == Shape::U4x2x2x4x1 && fast.sparse);
            let mut slow = fast.clone();
            slow.shape = Shape::Generic;
            compare(&mut fast, &mut slow, &mut rng, 3000);
            // The dense compiled kernels on the same model.
            fast.sparse = false;
            compare(&mut fast, &mut slow, &mut rng, 1000);
        }
        // Dense random models (θ-dependent C_y, B_u, B_w): dense kernels.
        for _ in 0..5 {
            let m = random_model(&mut rng);
            let g = random_gains(&mut rng, &m);
            let mut fast = Eval::new(&m, &g, Scheduling::Clamp);
            assert!(fast.shape == Shape::U4x2x2x4x1 && !fast.sparse);
            let mut slow = fast.clone();
            slow.shape = Shape::Generic;
            compare(&mut fast, &mut slow, &mut rng, 1000);
            fast.fixed_theta = true;
            slow.fixed_theta = true;
            fast.fixed_buf[0] = 0.3;
            slow.fixed_buf[0] = 0.3;
            compare(&mut fast, &mut slow, &mut rng, 200);
        }
    }
}
