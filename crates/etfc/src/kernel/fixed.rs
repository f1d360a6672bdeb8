//! The kernels of [`Eval`] compiled for dimensions known at compile time (the
//! unicycle's), operation for operation the generic ones, and their masked
//! variants that skip the structurally zero terms.

use super::eval::{Eval, PlantInput, PlantState, PredictInput, PredictOutput, Shape};
use super::{rot_into, rot_world, trig_known, trig_of, Heading};
use crate::estimator::CleHeading;

/// `Σ_{i<len} row_i·z(i)` with the accumulation order of [`dot`](super::eval::dot) (four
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
    pub(super) fn unicycle_pattern(&self) -> bool {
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
    pub(super) fn measure_fixed<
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
        (phi, known): Heading,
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
                x,
                zeta,
                (phi, known),
                frame,
                alpha,
                u,
                y,
                p,
            );
        }
        let (th, a, inside) = self.coords_fixed::<NX, NT, S, SP>(x);
        alpha[..S].copy_from_slice(&a);
        let ac = self.control_coords_fixed(&th, inside, &a);
        u[..NU].copy_from_slice(&self.control_fixed::<NX, NU, NY, S>(&ac, x, zeta));
        let tr = if frame {
            trig_known(phi, known)
        } else {
            (1.0, 0.0)
        };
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
    pub(super) fn predict_fixed<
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
    pub(super) fn plant_fixed<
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

#[cfg(test)]
mod tests {
    //! The compiled kernels (dense and masked) against the generic ones, bit
    //! for bit, on random data with signed zeros, subnormals, huge values,
    //! infinities and NaN (NaN = NaN; its payload is not compared).
    use super::*;
    use crate::gains::Gains;
    use crate::gains::VertexGains;
    use crate::kernel::Scratch;
    use crate::model::{LpvModel, Scheduling};
    use crate::model::{UnicycleParams, VertexMatrices};
    use nalgebra::DMatrix;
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
    ///
    /// Size: about 110 lines (a test): one comparison per kernel, in the order a
    /// step calls them, on the same random inputs.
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
