//! The kernels of [`Eval`] compiled for dimensions known at compile time (the
//! unicycle's), operation for operation the generic ones, and their masked
//! variants that skip the structurally zero terms.
//!
//! Size: over 800 lines (about 660 without the unit tests): the kernels and
//! the two tests that hold them to the generic ones bit for bit, one agent
//! and four in lanes, on the same random inputs.

use super::eval::{Eval, PlantInput, PlantState, PredictInput, PredictOutput, Shape};
use super::lanes::Lane;
use super::{rot_into, rot_world, Heading};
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
fn dot_by<V: Lane>(len: usize, row: &[f64], mask: &[bool], z: impl Fn(usize) -> V) -> V {
    let (row, mask) = (&row[..len], &mask[..len]);
    let full = len - len % 4;
    let mut acc = [V::splat(0.0); 4];
    let mut c = 0;
    while c < full {
        for q in 0..4 {
            if mask[c + q] {
                acc[q] = acc[q] + V::splat(row[c + q]) * z(c + q);
            }
        }
        c += 4;
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for i in full..len {
        if mask[i] {
            s = s + V::splat(row[i]) * z(i);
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
/// product of two such entries is finite), in every lane; false for NaN.
/// (Plain loops, here and in [`finite`]: an iterator adapter may stay a call,
/// compiled without the caller's AVX, and so may the comparisons in it.)
#[inline(always)]
fn bounded<V: Lane>(v: &[V]) -> bool {
    let mut ok = true;
    for a in v {
        ok &= a.bounded();
    }
    ok
}

/// Whether every entry of `v` is finite, in every lane.
#[inline(always)]
pub(crate) fn finite<V: Lane>(v: &[V]) -> bool {
    let mut ok = true;
    for a in v {
        ok &= a.finite();
    }
    ok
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

/// What [`Eval::predict_core`] computes for `k + 1`: `x̃`, `ζ̃` (CLE only),
/// `φ̃`, its pair `(cos, sin) φ̃` (the entry's pair without a frame) and `p̃`.
pub(crate) struct Predicted<V, const NX: usize, const NY: usize> {
    pub(crate) x_til: [V; NX],
    pub(crate) zeta_til: Option<[V; NY]>,
    pub(crate) phi_til: V,
    pub(crate) trig_til: (V, V),
    pub(crate) p_til: [V; NY],
}

/// What [`Eval::predict_core`] reads ([`PredictInput`] as arrays): `x̂, ζ̂, φ̂`,
/// `L(r − p̂)`, the pair of the CLE's estimated heading (the sender's true
/// one, else that of the previous prediction), that previous pair, and `k`.
pub(crate) struct PredictFrom<'b, V, const NX: usize, const NY: usize> {
    pub(crate) x_hat: &'b [V; NX],
    pub(crate) zeta_hat: &'b [V; NY],
    pub(crate) phi_hat: V,
    pub(crate) lap_hat: &'b [V; NY],
    pub(crate) est_trig: (V, V),
    pub(crate) trig_til: (V, V),
    pub(crate) k: usize,
}

/// What [`Eval::measure_core`] computes (step 1): plant coordinates `α`,
/// input `u`, heading pair, own-frame `y`, world `p`, and whether θ ∉ Θ (in
/// some lane).
pub(crate) type Measured<V, const S: usize, const NU: usize, const NY: usize> =
    ([V; S], [V; NU], (V, V), [V; NY], [V; NY], bool);

/// What [`Eval::plant_core`] reads ([`PlantInput`] as arrays): `r`, the heading
/// pair, `y`, `L(r − p̂)`, `α`, `u` and `w` (None: zero).
pub(crate) struct PlantFrom<
    'b,
    V,
    const NX: usize,
    const NY: usize,
    const NU: usize,
    const NW: usize,
    const S: usize,
> {
    pub(crate) r: &'b [V; NY],
    pub(crate) trig: (V, V),
    pub(crate) y: &'b [V; NY],
    pub(crate) lap_hat: &'b [V; NY],
    pub(crate) alpha: &'b [V; S],
    pub(crate) u: &'b [V; NU],
    pub(crate) w: Option<&'b [V; NW]>,
}

/// The kernels for dimensions known at compile time (`S = 2^NT` vertices):
/// the arithmetic of the generic kernels, operation for operation, without
/// scratch buffers and with the stacked vectors `α ⊗ v` formed on the fly.
/// With `SP` (only for the unicycle's dimensions, see [`Eval::unicycle_pattern`])
/// the terms with structurally zero coefficients are left out ([`dot_by`]),
/// after checking that the vectors they multiply are finite; otherwise the
/// dense kernel runs. Generic over [`Lane`]: one agent (`f64`) or four side
/// by side, the same operations lane by lane.
impl Eval<'_> {
    /// `θ = C_θ x` (or the common exogenous θ).
    #[inline(always)]
    fn theta_fixed<V: Lane, const NX: usize, const NT: usize, const SP: bool>(
        &self,
        x: &[V; NX],
    ) -> [V; NT] {
        let mut th = [V::splat(0.0); NT];
        if self.fixed_theta {
            for (t, v) in th.iter_mut().zip(&self.fixed_buf[..NT]) {
                *t = V::splat(*v);
            }
        } else {
            let m: &[bool] = if SP { &UNICYCLE.c_theta } else { &DENSE };
            let c = &self.c_theta_rows[..NT * NX];
            for (j, t) in th.iter_mut().enumerate() {
                let mut s = V::splat(0.0);
                for k in 0..NX {
                    if m[j * NX + k] {
                        s = s + V::splat(c[j * NX + k]) * x[k];
                    }
                }
                *t = s;
            }
        }
        th
    }

    /// Whether `θ ∈ Θ` ([`LpvModel::contains`]) in every lane.
    #[inline(always)]
    fn contains_fixed<V: Lane, const NT: usize>(&self, th: &[V; NT]) -> bool {
        let (lo, hi) = (&self.theta_lo[..NT], &self.theta_hi[..NT]);
        let mut inside = true;
        for j in 0..NT {
            inside &= th[j].within(lo[j], hi[j]);
        }
        inside
    }

    /// The multilinear coordinates ([`LpvModel::convex_coordinates_into`]).
    #[inline(always)]
    fn convex_fixed<V: Lane, const NT: usize, const S: usize>(
        &self,
        th: &[V; NT],
        clamp: bool,
    ) -> [V; S] {
        let (lo, hi) = (&self.theta_lo[..NT], &self.theta_hi[..NT]);
        let mut up = [V::splat(0.0); NT];
        for j in 0..NT {
            let mut t = th[j];
            if clamp {
                t = t.clamp_to(lo[j], hi[j]);
            }
            up[j] = (t - V::splat(lo[j])) / V::splat(hi[j] - lo[j]);
        }
        let mut alpha = [V::splat(0.0); S];
        for (l, a) in alpha.iter_mut().enumerate() {
            let mut prod = V::splat(1.0);
            for (j, u) in up.iter().enumerate() {
                prod = prod
                    * if l >> j & 1 == 1 {
                        *u
                    } else {
                        V::splat(1.0) - *u
                    };
            }
            *a = prod;
        }
        alpha
    }

    /// Plant coordinates at θ and whether θ ∈ Θ ([`Eval::coords`]).
    #[inline(always)]
    fn coords_fixed<V: Lane, const NX: usize, const NT: usize, const S: usize, const SP: bool>(
        &self,
        x: &[V; NX],
    ) -> ([V; NT], [V; S], bool) {
        let th = self.theta_fixed::<V, NX, NT, SP>(x);
        let a = self.convex_fixed::<V, NT, S>(&th, false);
        let inside = self.contains_fixed(&th);
        (th, a, inside)
    }

    /// Controller coordinates ([`Eval::control_coords`]). With lanes,
    /// `inside` is every lane's: when one lane is outside, every lane is
    /// clamped, which leaves a lane inside Θ unchanged to the bit (clamping
    /// `lo ≤ t ≤ hi` returns `t`).
    #[inline(always)]
    fn control_coords_fixed<V: Lane, const NT: usize, const S: usize>(
        &self,
        th: &[V; NT],
        inside: bool,
        alpha: &[V; S],
    ) -> [V; S] {
        if self.clamp && !inside {
            self.convex_fixed::<V, NT, S>(th, true)
        } else {
            *alpha
        }
    }

    /// `u = Σ_l α_l (F_x^l x + F_ζ^l ζ)` ([`Eval::control`]; the gains are dense).
    #[inline(always)]
    fn control_fixed<V: Lane, const NX: usize, const NU: usize, const NY: usize, const S: usize>(
        &self,
        ac: &[V; S],
        x: &[V; NX],
        zeta: &[V; NY],
    ) -> [V; NU] {
        let w = NX + NY;
        let len = S * w;
        let f = &self.f_rows[..NU * len];
        let mut u = [V::splat(0.0); NU];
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
    fn output_fixed<V: Lane, const NX: usize, const NY: usize, const S: usize, const SP: bool>(
        &self,
        alpha: &[V; S],
        x: &[V; NX],
    ) -> [V; NY] {
        let mut y = [V::splat(0.0); NY];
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
        V: Lane,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        alpha: &[V; S],
        x: &[V; NX],
        u: Option<&[V; NU]>,
        w: Option<&[V; NW]>,
    ) -> [V; NX] {
        let mut out = [V::splat(0.0); NX];
        let len = S * NX;
        let a = &self.a_rows[..NX * len];
        let m: &[bool] = if SP { &UNICYCLE.a } else { &DENSE };
        for (r, o) in out.iter_mut().enumerate() {
            *o = dot_by(len, &a[r * len..], &m[r * len..], |i| {
                alpha[i / NX] * x[i % NX]
            });
        }
        let zero = [V::splat(0.0); NU];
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
                    *o = *o + dot_by(NU, &b[r * NU..], &m[r * NU..], |i| u[i]);
                }
            } else {
                let len = S * NU;
                let b = &self.bu_rows[..NX * len];
                for (r, o) in out.iter_mut().enumerate() {
                    *o = *o + dot_by(len, &b[r * len..], &DENSE, |i| alpha[i / NU] * u[i % NU]);
                }
            }
        }
        if let Some(w) = w {
            if self.bw_const {
                let m: &[bool] = if SP { &UNICYCLE.bw } else { &DENSE };
                let b = &self.bw_rows[..NX * NW];
                for (r, o) in out.iter_mut().enumerate() {
                    *o = *o + dot_by(NW, &b[r * NW..], &m[r * NW..], |i| w[i]);
                }
            } else {
                let len = S * NW;
                let b = &self.bw_rows[..NX * len];
                for (r, o) in out.iter_mut().enumerate() {
                    *o = *o + dot_by(len, &b[r * len..], &DENSE, |i| alpha[i / NW] * w[i % NW]);
                }
            }
        }
        out
    }

    /// `c_φᵀx` ([`Eval::heading_step`]).
    #[inline(always)]
    fn heading_fixed<V: Lane, const NX: usize, const SP: bool>(&self, x: &[V; NX]) -> V {
        let m: &[bool] = if SP { &UNICYCLE.c_phi } else { &DENSE };
        dot_by(NX, &self.c_phi, m, |i| x[i])
    }

    /// Step 1 ([`Eval::measure`]) on arrays; `None` when `SP` and some entry
    /// of `x` is not finite (the masked `C_θ x` and `C_y x` need a finite `x`;
    /// the dense kernel, `SP = false`, always answers).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn measure_core<
        V: Lane,
        const NX: usize,
        const NU: usize,
        const NY: usize,
        const NT: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        x: &[V; NX],
        zeta: &[V; NY],
        (phi, known): Heading<V>,
        frame: bool,
    ) -> Option<Measured<V, S, NU, NY>> {
        debug_assert_eq!(S, 1 << NT);
        if SP && !finite(x) {
            return None;
        }
        let (th, a, inside) = self.coords_fixed::<V, NX, NT, S, SP>(x);
        let ac = self.control_coords_fixed(&th, inside, &a);
        let u = self.control_fixed::<V, NX, NU, NY, S>(&ac, x, zeta);
        let tr = if frame {
            phi.trig_known(known)
        } else {
            (V::splat(1.0), V::splat(0.0))
        };
        let y = self.output_fixed::<V, NX, NY, S, SP>(&a, x);
        let mut p = y;
        rot_world(tr, &mut p);
        Some((a, u, tr, y, p, !inside))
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
        phi: Heading,
        frame: bool,
        alpha: &mut [f64],
        u: &mut [f64],
        y: &mut [f64],
        p: &mut [f64],
    ) -> ((f64, f64), bool) {
        let x: &[f64; NX] = x[..NX].try_into().unwrap();
        let zeta: &[f64; NY] = zeta[..NY].try_into().unwrap();
        let (a, uv, tr, yv, pv, outside) =
            match self.measure_core::<f64, NX, NU, NY, NT, S, SP>(x, zeta, phi, frame) {
                Some(m) => m,
                None => self
                    .measure_core::<f64, NX, NU, NY, NT, S, false>(x, zeta, phi, frame)
                    .expect("the dense kernel always answers"),
            };
        alpha[..S].copy_from_slice(&a);
        u[..NU].copy_from_slice(&uv);
        y[..NY].copy_from_slice(&yv);
        p[..NY].copy_from_slice(&pv);
        (tr, outside)
    }

    /// Step 5 ([`Eval::predict`]) on arrays. The coordinates at the predicted
    /// state are evaluated only when the output matrix depends on θ (otherwise
    /// nothing reads them). `None` when `SP` and a vector the masked terms
    /// multiply is not finite (the dense kernel, `SP = false`, always answers).
    #[inline(always)]
    pub(crate) fn predict_core<
        V: Lane,
        const NX: usize,
        const NU: usize,
        const NY: usize,
        const NT: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        cle: bool,
        heading: CleHeading,
        frame: bool,
        inp: &PredictFrom<'_, V, NX, NY>,
    ) -> Option<Predicted<V, NX, NY>> {
        debug_assert_eq!(S, 1 << NT);
        let xh = inp.x_hat;
        if SP && !bounded(xh) {
            return None;
        }
        let (th, a, inside) = self.coords_fixed::<V, NX, NT, S, SP>(xh);
        let u = if cle {
            let ac = self.control_coords_fixed(&th, inside, &a);
            Some(self.control_fixed::<V, NX, NU, NY, S>(&ac, xh, inp.zeta_hat))
        } else {
            None
        };
        if SP && !(bounded(&a) && u.as_ref().is_none_or(|u| finite(u))) {
            return None;
        }
        let xn = self.advance_fixed::<V, NX, NU, 0, S, SP>(&a, xh, u.as_ref(), None);
        if SP && !finite(&xn) {
            return None;
        }
        let zeta_til = cle.then(|| {
            let mut y = *inp.lap_hat;
            let mut scale = 1.0;
            if frame {
                match heading {
                    CleHeading::Published if inp.k == 0 => scale = 0.0,
                    CleHeading::Published => rot_into(inp.trig_til, &mut y),
                    CleHeading::Estimate => rot_into(inp.est_trig, &mut y),
                }
            }
            let zh = inp.zeta_hat;
            std::array::from_fn(|q| zh[q] + V::splat(scale) * y[q])
        });
        let phi_til = inp.phi_hat + self.heading_fixed::<V, NX, SP>(xh);
        let an = if self.cy_const {
            a
        } else {
            self.coords_fixed::<V, NX, NT, S, SP>(&xn).1
        };
        let mut p_til = self.output_fixed::<V, NX, NY, S, SP>(&an, &xn);
        let mut trig_til = inp.trig_til;
        if frame {
            trig_til = phi_til.trig();
            rot_world(trig_til, &mut p_til);
        }
        Some(Predicted {
            x_til: xn,
            zeta_til,
            phi_til,
            trig_til,
            p_til,
        })
    }

    /// [`Eval::predict`] for compile-time dimensions.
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
        let from = PredictFrom::<f64, NX, NY> {
            x_hat: inp.x_hat[..NX].try_into().unwrap(),
            zeta_hat: inp.zeta_hat[..NY].try_into().unwrap(),
            phi_hat: inp.phi_hat,
            lap_hat: inp.lap_hat[..NY].try_into().unwrap(),
            est_trig: inp.sent_trig.unwrap_or(*out.trig_til),
            trig_til: *out.trig_til,
            k: inp.k,
        };
        let r = match self.predict_core::<f64, NX, NU, NY, NT, S, SP>(cle, heading, frame, &from) {
            Some(r) => r,
            None => self
                .predict_core::<f64, NX, NU, NY, NT, S, false>(cle, heading, frame, &from)
                .expect("the dense kernel always answers"),
        };
        if let Some(z) = r.zeta_til {
            out.zeta_til[..NY].copy_from_slice(&z);
        }
        *out.phi_til = r.phi_til;
        out.x_til[..NX].copy_from_slice(&r.x_til);
        *out.trig_til = r.trig_til;
        out.p_til[..NY].copy_from_slice(&r.p_til);
    }

    /// Step 4 ([`Eval::plant`]) on arrays, in place: `false` (and nothing
    /// changed) when `SP` and a vector the masked terms multiply is not
    /// finite (the dense kernel, `SP = false`, always runs).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn plant_core<
        V: Lane,
        const NX: usize,
        const NU: usize,
        const NY: usize,
        const NW: usize,
        const S: usize,
        const SP: bool,
    >(
        &self,
        alpha_z: f64,
        beta_z: f64,
        frame: bool,
        inp: &PlantFrom<'_, V, NX, NY, NU, NW, S>,
        (x, zeta, ztil, phi): (&mut [V; NX], &mut [V; NY], &mut [V; NY], &mut V),
    ) -> bool {
        if SP
            && !(bounded(x)
                && bounded(inp.alpha)
                && finite(inp.u)
                && inp.w.is_none_or(|w| finite(w)))
        {
            return false;
        }
        let mut y = *inp.r;
        rot_into(inp.trig, &mut y);
        let yi = inp.y;
        for q in 0..NY {
            ztil[q] = V::splat(-alpha_z) * ztil[q] + V::splat(beta_z) * (y[q] - yi[q]);
        }
        let mut e = *inp.lap_hat;
        rot_into(inp.trig, &mut e);
        for (z, v) in zeta.iter_mut().zip(&e) {
            *z = *z + *v;
        }
        let xn = self.advance_fixed::<V, NX, NU, NW, S, SP>(inp.alpha, x, Some(inp.u), inp.w);
        if frame {
            *phi = *phi + self.heading_fixed::<V, NX, SP>(x);
        }
        *x = xn;
        true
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
        let from = PlantFrom::<f64, NX, NY, NU, NW, S> {
            r: inp.r[..NY].try_into().unwrap(),
            trig: inp.trig,
            y: inp.y[..NY].try_into().unwrap(),
            lap_hat: inp.lap_hat[..NY].try_into().unwrap(),
            alpha: inp.alpha[..S].try_into().unwrap(),
            u: inp.u[..NU].try_into().unwrap(),
            w: inp.w.map(|w| w[..NW].try_into().unwrap()),
        };
        let x: &mut [f64; NX] = (&mut st.x[..NX]).try_into().unwrap();
        let zeta: &mut [f64; NY] = (&mut st.zeta[..NY]).try_into().unwrap();
        let ztil: &mut [f64; NY] = (&mut st.ztil[..NY]).try_into().unwrap();
        let phi = st.phi;
        let masked = (&mut *x, &mut *zeta, &mut *ztil, &mut *phi);
        if !self.plant_core::<f64, NX, NU, NY, NW, S, SP>(alpha_z, beta_z, frame, &from, masked) {
            let dense = (x, zeta, ztil, phi);
            self.plant_core::<f64, NX, NU, NY, NW, S, false>(alpha_z, beta_z, frame, &from, dense);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    //! The compiled kernels (dense and masked) against the generic ones, bit
    //! for bit, on random data with signed zeros, subnormals, huge values,
    //! infinities and NaN (NaN = NaN; its payload is not compared).
    use super::*;
    use crate::gains::Gains;
    use crate::gains::VertexGains;
    use crate::kernel::lanes::{F4, LANES};
    use crate::kernel::Scratch;
    use crate::model::{LpvModel, Scheduling};
    use crate::model::{UnicycleParams, VertexMatrices};
    use nalgebra::DMatrix;
    use nalgebra::DVector;

    /// Signed zeros, subnormals, huge values, infinities, NaN and one.
    pub(crate) const SPECIAL: [f64; 10] = [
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

    /// One lane of an `F4`.
    fn lane(v: &[F4], l: usize) -> Vec<f64> {
        v.iter().map(|x| x.0[l]).collect()
    }

    /// Lanes from per-lane vectors: entry `q` of lane `l` is `v[l][q]`.
    fn lanes<const W: usize>(v: &[Vec<f64>; LANES]) -> [F4; W] {
        std::array::from_fn(|q| F4::from_fn(|l| v[l][q]))
    }

    /// The lane kernels (`predict_core`, `plant_core`, `measure_core` on
    /// [`F4`]) against the generic kernels run lane by lane on `slow`: every
    /// lane bit for bit when the group answers, and a group that declines
    /// (`None`, `false`) only when some lane's scalar masked kernel declines
    /// too. Lanes are ordinary or special independently, so groups mix
    /// branches (θ in and out of Θ, senders and not, non-finite lanes);
    /// returns how many groups (answered, declined).
    ///
    /// Size: about 150 lines (a test): the three kernels in the order of a
    /// step, each with its inputs, the lane run and the per-lane comparison.
    fn compare_lanes<'a, const SP: bool>(
        fast: &Eval<'a>,
        slow: &mut Eval<'a>,
        rng: &mut Rng,
        cases: usize,
    ) -> (usize, usize) {
        let mut sc = Scratch::new(fast.model);
        let (mut answered, mut declined) = (0, 0);
        let mut tally = |ok: bool| {
            if ok {
                answered += 1
            } else {
                declined += 1
            }
        };
        for case in 0..cases {
            let special: [bool; LANES] = std::array::from_fn(|_| rng.next().is_multiple_of(8));
            let v = |rng: &mut Rng, n| -> [Vec<f64>; LANES] {
                std::array::from_fn(|l| {
                    // Ordinary lanes scaled so that θ = x₄ is often outside Θ.
                    let mut x = rng.vec(n, special[l]);
                    x.iter_mut().for_each(|a| *a *= 2.0);
                    x
                })
            };
            let (x, zeta, lap) = (v(rng, 4), v(rng, 2), v(rng, 2));
            let phi: [f64; LANES] = std::array::from_fn(|l| {
                if special[l] {
                    rng.value()
                } else {
                    rng.unit() * 4.0
                }
            });
            let frame = case % 5 != 0;
            let sent: [bool; LANES] = std::array::from_fn(|_| rng.next().is_multiple_of(2));
            let trig_now: [(f64, f64); LANES] = std::array::from_fn(|l| (phi[l] * 0.5).sin_cos());
            let trig_old: [(f64, f64); LANES] = std::array::from_fn(|l| (phi[l] * 0.3).sin_cos());
            let pairs =
                |t: &[(f64, f64); LANES]| (F4::from_fn(|l| t[l].0), F4::from_fn(|l| t[l].1));
            let est: [(f64, f64); LANES] =
                std::array::from_fn(|l| if sent[l] { trig_now[l] } else { trig_old[l] });
            let (xl, zl, ll) = (lanes::<4>(&x), lanes::<2>(&zeta), lanes::<2>(&lap));
            let phil = F4::from_fn(|l| phi[l]);
            for (cle, heading) in [
                (false, CleHeading::Estimate),
                (true, CleHeading::Estimate),
                (true, CleHeading::Published),
            ] {
                let from = PredictFrom {
                    x_hat: &xl,
                    zeta_hat: &zl,
                    phi_hat: phil,
                    lap_hat: &ll,
                    est_trig: pairs(&est),
                    trig_til: pairs(&trig_old),
                    k: case % 2,
                };
                let got = fast.predict_core::<F4, 4, 2, 2, 1, 2, SP>(cle, heading, frame, &from);
                let masked_declines = (0..LANES).any(|l| {
                    let from = PredictFrom::<f64, 4, 2> {
                        x_hat: x[l][..].try_into().unwrap(),
                        zeta_hat: zeta[l][..].try_into().unwrap(),
                        phi_hat: phi[l],
                        lap_hat: lap[l][..].try_into().unwrap(),
                        est_trig: est[l],
                        trig_til: trig_old[l],
                        k: case % 2,
                    };
                    let r = fast.predict_core::<f64, 4, 2, 2, 1, 2, SP>(cle, heading, frame, &from);
                    r.is_none()
                });
                tally(got.is_some());
                let Some(got) = got else {
                    assert!(masked_declines, "predict declined with every lane masked");
                    continue;
                };
                for l in 0..LANES {
                    let (mut xt, mut zt, mut pht, mut tt, mut pt) =
                        (vec![0.0; 4], vec![7.0; 2], 0.0, trig_old[l], vec![0.0; 2]);
                    let inp = PredictInput {
                        x_hat: &x[l],
                        zeta_hat: &zeta[l],
                        phi_hat: phi[l],
                        lap_hat: &lap[l],
                        sent_trig: sent[l].then_some(trig_now[l]),
                        k: case % 2,
                    };
                    let out = PredictOutput {
                        x_til: &mut xt,
                        zeta_til: &mut zt,
                        phi_til: &mut pht,
                        trig_til: &mut tt,
                        p_til: &mut pt,
                    };
                    slow.predict(cle, heading, frame, &inp, out, &mut sc);
                    let zg = got.zeta_til.map_or(vec![7.0; 2], |z| lane(&z, l));
                    assert!(same(&lane(&got.x_til, l), &xt), "lane predict x̃");
                    assert!(same(&zg, &zt), "lane predict ζ̃");
                    assert!(same(&lane(&got.p_til, l), &pt), "lane predict p̃");
                    let gt = [got.phi_til.0[l], got.trig_til.0 .0[l], got.trig_til.1 .0[l]];
                    assert!(same(&gt, &[pht, tt.0, tt.1]), "lane predict φ̃");
                }
            }

            let (r, y, alpha, u) = (v(rng, 2), v(rng, 2), v(rng, 2), v(rng, 2));
            let ztil = v(rng, 2);
            let (rl, yl, al, ul) = (lanes(&r), lanes(&y), lanes(&alpha), lanes(&u));
            let inp = PlantFrom::<F4, 4, 2, 2, 4, 2> {
                r: &rl,
                trig: pairs(&trig_now),
                y: &yl,
                lap_hat: &ll,
                alpha: &al,
                u: &ul,
                w: None,
            };
            let (mut xs, mut zs, mut zts, mut ps) = (xl, zl, lanes::<2>(&ztil), phil);
            let st = (&mut xs, &mut zs, &mut zts, &mut ps);
            let ok = fast.plant_core::<F4, 4, 2, 2, 4, 2, SP>(0.01, 0.1, frame, &inp, st);
            tally(ok);
            let mut new_x = x.clone();
            for l in 0..LANES {
                let (mut xa, mut za, mut zta, mut pa) =
                    (x[l].clone(), zeta[l].clone(), ztil[l].clone(), phi[l]);
                let inp = PlantInput {
                    r: &r[l],
                    trig: trig_now[l],
                    y: &y[l],
                    lap_hat: &lap[l],
                    alpha: &alpha[l],
                    u: &u[l],
                    w: None,
                };
                let state = PlantState {
                    x: &mut xa,
                    zeta: &mut za,
                    ztil: &mut zta,
                    phi: &mut pa,
                };
                slow.plant(0.01, 0.1, frame, &inp, state, &mut sc);
                if ok {
                    assert!(
                        same(&lane(&xs, l), &xa) && same(&lane(&zs, l), &za),
                        "lane plant"
                    );
                    assert!(
                        same(&lane(&zts, l), &zta) && same(&[ps.0[l]], &[pa]),
                        "lane plant"
                    );
                }
                new_x[l] = xa;
            }
            if !ok {
                let masked_declines =
                    (0..LANES).any(|l| !(bounded(&x[l]) && bounded(&alpha[l]) && finite(&u[l])));
                assert!(
                    SP && masked_declines,
                    "plant declined with every lane masked"
                );
                assert!(
                    same(&lane(&xs, 0), &x[0]),
                    "a declined plant changes nothing"
                );
            }

            // Step 1 at the new states, with and without a known heading.
            let xn = lanes::<4>(&new_x);
            let known = (case % 3 == 0).then(|| (phil, pairs(&trig_now)));
            let got = fast.measure_core::<F4, 4, 2, 2, 1, 2, SP>(&xn, &zl, (phil, known), frame);
            tally(got.is_some());
            let Some((a, uv, tr, yv, pv, outside)) = got else {
                assert!(SP && new_x.iter().any(|x| !finite(x)), "measure declined");
                continue;
            };
            let mut any_out = false;
            for l in 0..LANES {
                let (mut aa, mut ua, mut ya, mut pa) =
                    (vec![0.0; 2], vec![0.0; 2], vec![0.0; 2], vec![0.0; 2]);
                let phi_l = (phi[l], known.map(|_| (phi[l], trig_now[l])));
                let (tra, out) = slow.measure_known(
                    &new_x[l], &zeta[l], phi_l, frame, &mut aa, &mut sc, &mut ua, &mut ya, &mut pa,
                );
                any_out |= out;
                assert!(
                    same(&lane(&a, l), &aa) && same(&lane(&uv, l), &ua),
                    "lane α, u"
                );
                assert!(
                    same(&lane(&yv, l), &ya) && same(&lane(&pv, l), &pa),
                    "lane y, p"
                );
                assert!(
                    same(&[tr.0 .0[l], tr.1 .0[l]], &[tra.0, tra.1]),
                    "lane heading"
                );
            }
            assert_eq!(outside, any_out, "lane θ ∉ Θ");
        }
        (answered, declined)
    }

    #[test]
    fn lane_kernels_match_generic_bit_for_bit() {
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        let uni = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
        let g = random_gains(&mut rng, &uni);
        for sched in [Scheduling::Clamp, Scheduling::Extrapolate] {
            let fast = Eval::new(&uni, &g, sched);
            assert!(fast.shape == Shape::U4x2x2x4x1 && fast.sparse);
            let mut slow = fast.clone();
            slow.shape = Shape::Generic;
            let (yes, no) = compare_lanes::<true>(&fast, &mut slow, &mut rng, 3000);
            assert!(
                yes > 1000 && no > 500,
                "both branches: {yes} answered, {no} declined"
            );
            let (_, no) = compare_lanes::<false>(&fast, &mut slow, &mut rng, 500);
            assert_eq!(no, 0, "the dense lanes always answer");
        }
        for _ in 0..3 {
            let m = random_model(&mut rng);
            let g = random_gains(&mut rng, &m);
            let fast = Eval::new(&m, &g, Scheduling::Clamp);
            let mut slow = fast.clone();
            slow.shape = Shape::Generic;
            let (_, no) = compare_lanes::<false>(&fast, &mut slow, &mut rng, 500);
            assert_eq!(no, 0, "the dense lanes always answer");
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
