//! The model and controller evaluated per agent without allocation per step
//! (generic dimensions): step 1, the estimators' predictions, the plant update.
//! For the unicycle's dimensions these dispatch to [`super::fixed`].

use crate::estimator::CleHeading;
use crate::gains::Gains;
use crate::model::{LpvModel, Scheduling};
use nalgebra::DMatrix;

use super::{rot_into, rot_world, trig_known, trig_of, Heading};

/// The model evaluated for simulation, without allocation per step.
///
/// The vertex matrices are stacked row-major, `[A^1 … A^s]` and
/// `[F^1 … F^s]` with `F^l = [F_x^l F_ζ^l]`, so that `Σ_l α_l M^l v` is one
/// dot product per row with the stacked vector `α ⊗ v`; matrices that do not
/// depend on θ are applied once instead of once per vertex.
#[derive(Clone)]
pub(crate) struct Eval<'a> {
    pub(super) model: &'a LpvModel,
    pub(super) clamp: bool,
    pub(super) nx: usize,
    pub(super) s: usize,
    pub(super) a_rows: Vec<f64>,
    pub(super) bu_rows: Vec<f64>,
    pub(super) bw_rows: Vec<f64>,
    pub(super) cy_rows: Vec<f64>,
    pub(super) f_rows: Vec<f64>,
    pub(super) cy_const: bool,
    pub(super) bu_const: bool,
    pub(super) bw_const: bool,
    pub(super) c_phi: Vec<f64>,
    pub(super) theta: Vec<f64>,
    pub(crate) fixed_theta: bool,
    pub(crate) fixed_buf: Vec<f64>,
    pub(super) zbuf: Vec<f64>,
    /// Which compiled kernel [`Eval::measure`], [`Eval::predict`] and
    /// [`Eval::plant`] dispatch to.
    pub(crate) shape: Shape,
    /// Whether the masked unicycle kernels apply ([`Eval::unicycle_pattern`]).
    pub(crate) sparse: bool,
    /// `C_θ` row-major (nθ × nx), and the box `Θ` with `θ_max − θ_min`.
    pub(super) c_theta_rows: Vec<f64>,
    pub(super) theta_lo: Vec<f64>,
    pub(super) theta_hi: Vec<f64>,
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
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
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

/// Scratch space of the per-agent kernels (no allocation per step).
#[derive(Clone)]
pub(crate) struct Scratch {
    pub(super) alpha: Vec<f64>,
    pub(super) alpha_c: Vec<f64>,
    pub(super) u: Vec<f64>,
    pub(super) x_next: Vec<f64>,
    pub(super) y: Vec<f64>,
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
        self.measure_known(x, zeta, (phi, None), frame, alpha, sc, u, y, p)
    }

    /// [`Eval::measure`] with `phi = (φ, known)`: the heading pair is copied
    /// from `known = (φ', (cos φ', sin φ'))` when `φ'` has the bits of `φ`
    /// ([`super::trig_known`]; the same pair `sin_cos` would return).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn measure_known(
        &mut self,
        x: &[f64],
        zeta: &[f64],
        phi: Heading,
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
        (phi, known): Heading,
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
        let tr = if frame {
            trig_known(phi, known)
        } else {
            (1.0, 0.0)
        };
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
