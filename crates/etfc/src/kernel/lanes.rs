//! Packed lanes: the compiled kernels of [`super::fixed`] run on several
//! agents side by side.
//!
//! IEEE-754 addition, subtraction, multiplication and division are correctly
//! rounded lane by lane, and negation, comparisons and `clamp` are exact, so
//! four agents computed in the lanes of an [`F4`], each lane doing the
//! operation sequence of the scalar kernel (no fused multiply-add, no
//! reassociation, the same order), give the bits of four scalar runs. The
//! kernels are written once, generic over [`Lane`]: `f64` is one agent, `F4`
//! four. `sin_cos` stays libm's scalar call, once per lane.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A number of one agent (`f64`) or of several agents at once ([`F4`]): the
/// arithmetic of the kernels, lane by lane, and the tests their branches need
/// (true when they hold in every lane).
pub(crate) trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// `v` in every lane.
    fn splat(v: f64) -> Self;
    /// [`f64::clamp`] lane by lane.
    fn clamp_to(self, lo: f64, hi: f64) -> Self;
    /// Whether `lo ≤ v ≤ hi` in every lane (false for NaN).
    fn within(self, lo: f64, hi: f64) -> bool;
    /// Whether `|v| ≤ 10^150` in every lane (false for NaN).
    fn bounded(self) -> bool;
    /// Whether every lane is finite.
    fn finite(self) -> bool;
    /// `(cos φ, sin φ)` lane by lane ([`super::trig_of`]).
    fn trig(self) -> (Self, Self);
    /// [`super::trig_known`] lane by lane.
    fn trig_known(self, known: Option<(Self, (Self, Self))>) -> (Self, Self);
}

impl Lane for f64 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn clamp_to(self, lo: f64, hi: f64) -> Self {
        self.clamp(lo, hi)
    }
    #[inline(always)]
    fn within(self, lo: f64, hi: f64) -> bool {
        self >= lo && self <= hi
    }
    #[inline(always)]
    fn bounded(self) -> bool {
        self.abs() <= 1e150
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
    #[inline(always)]
    fn trig(self) -> (Self, Self) {
        super::trig_of(self)
    }
    #[inline(always)]
    fn trig_known(self, known: Option<(Self, (Self, Self))>) -> (Self, Self) {
        super::trig_known(self, known)
    }
}

/// Agents per group of [`F4`] lanes.
pub(crate) const LANES: usize = 4;

/// Four agents' values of one quantity, side by side (structure of arrays).
#[derive(Clone, Copy, Debug)]
pub(crate) struct F4(pub(crate) [f64; LANES]);

impl F4 {
    /// The lanes `f(0), …, f(3)`.
    #[inline(always)]
    pub(crate) fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        F4(std::array::from_fn(f))
    }

    #[inline(always)]
    fn map2(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let (a, b) = (self.0, o.0);
        F4([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
    }

    #[inline(always)]
    fn all(self, f: impl Fn(f64) -> bool) -> bool {
        let a = self.0;
        // Without short-circuit: one vector comparison.
        f(a[0]) & f(a[1]) & f(a[2]) & f(a[3])
    }
}

impl Add for F4 {
    type Output = F4;
    #[inline(always)]
    fn add(self, o: F4) -> F4 {
        self.map2(o, |a, b| a + b)
    }
}

impl Sub for F4 {
    type Output = F4;
    #[inline(always)]
    fn sub(self, o: F4) -> F4 {
        self.map2(o, |a, b| a - b)
    }
}

impl Mul for F4 {
    type Output = F4;
    #[inline(always)]
    fn mul(self, o: F4) -> F4 {
        self.map2(o, |a, b| a * b)
    }
}

impl Div for F4 {
    type Output = F4;
    #[inline(always)]
    fn div(self, o: F4) -> F4 {
        self.map2(o, |a, b| a / b)
    }
}

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        let a = self.0;
        F4([-a[0], -a[1], -a[2], -a[3]])
    }
}

impl Lane for F4 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        F4([v; LANES])
    }
    #[inline(always)]
    fn clamp_to(self, lo: f64, hi: f64) -> Self {
        let a = self.0;
        F4([
            a[0].clamp(lo, hi),
            a[1].clamp(lo, hi),
            a[2].clamp(lo, hi),
            a[3].clamp(lo, hi),
        ])
    }
    #[inline(always)]
    fn within(self, lo: f64, hi: f64) -> bool {
        self.all(|v| v >= lo && v <= hi)
    }
    #[inline(always)]
    fn bounded(self) -> bool {
        self.all(|v| v.abs() <= 1e150)
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.all(f64::is_finite)
    }
    #[inline(always)]
    fn trig(self) -> (Self, Self) {
        let t = self.0.map(super::trig_of);
        (F4(t.map(|p| p.0)), F4(t.map(|p| p.1)))
    }
    #[inline(always)]
    fn trig_known(self, known: Option<(Self, (Self, Self))>) -> (Self, Self) {
        let Some((a, (c, s))) = known else {
            return self.trig();
        };
        let t: [(f64, f64); LANES] =
            std::array::from_fn(|l| super::trig_known(self.0[l], Some((a.0[l], (c.0[l], s.0[l])))));
        (F4(t.map(|p| p.0)), F4(t.map(|p| p.1)))
    }
}

/// A lane type of four agents that converts from and to [`F4`], its form in
/// memory: `F4` itself, or [`A4`] (one AVX register) in code compiled for AVX.
pub(crate) trait Pack: Lane {
    /// The lanes of `v`.
    fn from_f4(v: F4) -> Self;
    /// The lanes as an [`F4`].
    fn to_f4(self) -> F4;
}

impl Pack for F4 {
    #[inline(always)]
    fn from_f4(v: F4) -> Self {
        v
    }
    #[inline(always)]
    fn to_f4(self) -> F4 {
        self
    }
}

/// The `W` quantities of lane group rows `i0 .. i0 + 4` of an agent-major
/// array of width `W`: lane `l` of entry `q` is `v[(i0 + l)·W + q]`.
#[inline(always)]
pub(crate) fn gather<const W: usize>(v: &[f64], i0: usize) -> [F4; W] {
    let v = &v[i0 * W..(i0 + LANES) * W];
    std::array::from_fn(|q| F4::from_fn(|l| v[l * W + q]))
}

/// [`gather`]'s inverse: writes the lanes back to the rows `i0 .. i0 + 4`.
#[inline(always)]
pub(crate) fn scatter<const W: usize>(src: &[F4; W], v: &mut [f64], i0: usize) {
    let v = &mut v[i0 * W..(i0 + LANES) * W];
    for (q, s) in src.iter().enumerate() {
        for l in 0..LANES {
            v[l * W + q] = s.0[l];
        }
    }
}

/// How lane groups are read from and written to agent-major arrays:
/// [`gather`] and [`scatter`] element by element ([`Portable`]), or with
/// vector loads, stores and shuffles ([`Avx`]). Both move the same values.
pub(crate) trait Rows: Copy {
    /// [`gather`].
    fn gather<const W: usize>(self, v: &[f64], i0: usize) -> [F4; W];
    /// [`scatter`].
    fn scatter<const W: usize>(self, src: &[F4; W], v: &mut [f64], i0: usize);
}

/// Element by element, on any CPU.
#[derive(Clone, Copy)]
pub(crate) struct Portable;

impl Rows for Portable {
    #[inline(always)]
    fn gather<const W: usize>(self, v: &[f64], i0: usize) -> [F4; W] {
        gather(v, i0)
    }
    #[inline(always)]
    fn scatter<const W: usize>(self, src: &[F4; W], v: &mut [f64], i0: usize) {
        scatter(src, v, i0)
    }
}

/// With AVX loads, stores and transposes (widths 2, 4 and 8; others as
/// [`Portable`]). Only code compiled for AVX2 holds one ([`Avx::new`]).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct Avx(());

/// Four agents' values of one quantity in one AVX register: [`F4`]'s
/// arithmetic as single vector instructions (IEEE-754 lane by lane, no FMA),
/// so that the compiler keeps the lanes in registers instead of rebuilding
/// them from their scalar parts. Only code compiled for AVX2 and reached
/// through an [`Avx`] (the advance pass's `advance_avx`) uses one.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct A4(std::arch::x86_64::__m256d);

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::{Avx, Lane, Pack, Rows, A4, F4, LANES};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    // SAFETY (every `unsafe` block of `A4`): an `A4` is made and used only in
    // code reached through an `Avx`, which exists only on a CPU with AVX2.
    macro_rules! a4_op {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for A4 {
                type Output = A4;
                #[inline(always)]
                fn $f(self, o: A4) -> A4 {
                    // SAFETY: see above.
                    A4(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    a4_op!(Add, add, _mm256_add_pd);
    a4_op!(Sub, sub, _mm256_sub_pd);
    a4_op!(Mul, mul, _mm256_mul_pd);
    a4_op!(Div, div, _mm256_div_pd);

    impl Neg for A4 {
        type Output = A4;
        #[inline(always)]
        fn neg(self) -> A4 {
            // SAFETY: see above. Flipping the sign bit is `-x` (NaN too).
            A4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    /// Whether the comparison mask `m` holds in every lane.
    #[inline(always)]
    fn all(m: __m256d) -> bool {
        // SAFETY: see above.
        unsafe { _mm256_movemask_pd(m) == 0b1111 }
    }

    /// `|v|` (the sign bit cleared).
    #[inline(always)]
    fn abs(v: __m256d) -> __m256d {
        // SAFETY: see above.
        unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), v) }
    }

    impl Lane for A4 {
        #[inline(always)]
        fn splat(v: f64) -> Self {
            // SAFETY: see above.
            A4(unsafe { _mm256_set1_pd(v) })
        }
        #[inline(always)]
        fn clamp_to(self, lo: f64, hi: f64) -> Self {
            // `f64::clamp`: `lo` where `v < lo`, then `hi` where `v > hi`
            // (NaN compares false and stays NaN; −0 < +0 is false).
            // SAFETY: see above.
            unsafe {
                let (l, h) = (_mm256_set1_pd(lo), _mm256_set1_pd(hi));
                let v = _mm256_blendv_pd(self.0, l, _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, l));
                A4(_mm256_blendv_pd(v, h, _mm256_cmp_pd::<_CMP_GT_OQ>(v, h)))
            }
        }
        #[inline(always)]
        fn within(self, lo: f64, hi: f64) -> bool {
            // SAFETY: see above.
            unsafe {
                let ge = _mm256_cmp_pd::<_CMP_GE_OQ>(self.0, _mm256_set1_pd(lo));
                let le = _mm256_cmp_pd::<_CMP_LE_OQ>(self.0, _mm256_set1_pd(hi));
                all(_mm256_and_pd(ge, le))
            }
        }
        #[inline(always)]
        fn bounded(self) -> bool {
            // SAFETY: see above.
            all(unsafe { _mm256_cmp_pd::<_CMP_LE_OQ>(abs(self.0), _mm256_set1_pd(1e150)) })
        }
        #[inline(always)]
        fn finite(self) -> bool {
            // SAFETY: see above.
            all(unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(abs(self.0), _mm256_set1_pd(f64::INFINITY)) })
        }
        #[inline(always)]
        fn trig(self) -> (Self, Self) {
            let (c, s) = self.to_f4().trig();
            (A4::from_f4(c), A4::from_f4(s))
        }
        #[inline(always)]
        fn trig_known(self, known: Option<(Self, (Self, Self))>) -> (Self, Self) {
            let known = known.map(|(a, (c, s))| (a.to_f4(), (c.to_f4(), s.to_f4())));
            let (c, s) = self.to_f4().trig_known(known);
            (A4::from_f4(c), A4::from_f4(s))
        }
    }

    impl Pack for A4 {
        #[inline(always)]
        fn from_f4(v: F4) -> Self {
            // SAFETY: see above; `v` holds 4 f64.
            A4(unsafe { _mm256_loadu_pd(v.0.as_ptr()) })
        }
        #[inline(always)]
        fn to_f4(self) -> F4 {
            let mut a = [0.0; LANES];
            // SAFETY: see above; `a` holds 4 f64.
            unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
            F4(a)
        }
    }

    impl Avx {
        /// # Safety
        /// The CPU must support AVX and AVX2.
        pub(crate) unsafe fn new() -> Self {
            Avx(())
        }
    }

    #[inline(always)]
    fn f4(v: __m256d) -> F4 {
        let mut a = [0.0; LANES];
        // SAFETY: an `Avx` exists only on a CPU with AVX; `a` holds 4 f64.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        F4(a)
    }

    #[inline(always)]
    fn m(v: F4) -> __m256d {
        // SAFETY: as in `f4`.
        unsafe { _mm256_loadu_pd(v.0.as_ptr()) }
    }

    /// The 4 × 4 transpose of the rows `r` (its own inverse).
    #[inline(always)]
    fn transpose(r: [__m256d; 4]) -> [__m256d; 4] {
        // SAFETY: as in `f4`.
        unsafe {
            let t0 = _mm256_unpacklo_pd(r[0], r[1]);
            let t1 = _mm256_unpackhi_pd(r[0], r[1]);
            let t2 = _mm256_unpacklo_pd(r[2], r[3]);
            let t3 = _mm256_unpackhi_pd(r[2], r[3]);
            [
                _mm256_permute2f128_pd(t0, t2, 0x20),
                _mm256_permute2f128_pd(t1, t3, 0x20),
                _mm256_permute2f128_pd(t0, t2, 0x31),
                _mm256_permute2f128_pd(t1, t3, 0x31),
            ]
        }
    }

    impl Rows for Avx {
        #[inline(always)]
        fn gather<const W: usize>(self, v: &[f64], i0: usize) -> [F4; W] {
            let v = &v[i0 * W..(i0 + LANES) * W];
            let p = v.as_ptr();
            // SAFETY: `v` holds 4·W values; the CPU has AVX (`self`).
            unsafe {
                match W {
                    2 => {
                        let (a, b) = (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4)));
                        let lo = _mm256_permute2f128_pd(a, b, 0x20);
                        let hi = _mm256_permute2f128_pd(a, b, 0x31);
                        let q = [_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi)];
                        std::array::from_fn(|j| f4(q[j]))
                    }
                    4 => {
                        let q = transpose(std::array::from_fn(|r| _mm256_loadu_pd(p.add(4 * r))));
                        std::array::from_fn(|j| f4(q[j]))
                    }
                    _ => super::gather(v, 0),
                }
            }
        }

        #[inline(always)]
        fn scatter<const W: usize>(self, src: &[F4; W], v: &mut [f64], i0: usize) {
            let v = &mut v[i0 * W..(i0 + LANES) * W];
            let p = v.as_mut_ptr();
            // SAFETY: `v` holds 4·W values; the CPU has AVX (`self`).
            unsafe {
                match W {
                    2 => {
                        let (q0, q1) = (m(src[0]), m(src[1]));
                        let lo = _mm256_unpacklo_pd(q0, q1);
                        let hi = _mm256_unpackhi_pd(q0, q1);
                        _mm256_storeu_pd(p, _mm256_permute2f128_pd(lo, hi, 0x20));
                        _mm256_storeu_pd(p.add(4), _mm256_permute2f128_pd(lo, hi, 0x31));
                    }
                    4 | 8 => {
                        for h in 0..W / 4 {
                            let r = transpose(std::array::from_fn(|j| m(src[4 * h + j])));
                            for (l, row) in r.iter().enumerate() {
                                _mm256_storeu_pd(p.add(l * W + 4 * h), *row);
                            }
                        }
                    }
                    _ => super::scatter(src, v, 0),
                }
            }
        }
    }
}

/// The grouped layout ("structure of arrays of four"): agents in groups of
/// `g`, each group the `w` quantities of its agents one after another, each
/// quantity `g` lanes wide; entry `q` of agent `i` is at
/// `(i / g)·g·w + q·g + i mod g`. With `g = 1` it is the agent-major layout;
/// with `g = LANES` a group of [`F4`] lanes is `w` plain loads ([`load`]).
#[inline(always)]
pub(crate) const fn grouped(i: usize, q: usize, w: usize, g: usize) -> usize {
    (i / g) * g * w + q * g + i % g
}

/// The length of a grouped array of `n` agents of width `w`: whole groups.
#[inline(always)]
pub(crate) const fn grouped_len(n: usize, w: usize, g: usize) -> usize {
    n.div_ceil(g) * g * w
}

/// The agent-major rows `v` (width `w`) in the grouped layout of `g`, the
/// last group padded with zeros (in huge pages, [`crate::hugepage`]).
pub(crate) fn to_grouped(v: &[f64], w: usize, g: usize) -> Vec<f64> {
    let n = v.len() / w;
    let mut out = crate::hugepage::filled(grouped_len(n, w, g), 0.0);
    for (i, row) in v.chunks_exact(w).enumerate() {
        for (q, x) in row.iter().enumerate() {
            out[grouped(i, q, w, g)] = *x;
        }
    }
    out
}

/// Agent `i`'s row (width `out.len()`) of a grouped array of `g`.
#[inline(always)]
pub(crate) fn row_of(v: &[f64], i: usize, g: usize, out: &mut [f64]) {
    let w = out.len();
    for (q, o) in out.iter_mut().enumerate() {
        *o = v[grouped(i, q, w, g)];
    }
}

/// [`row_of`]'s inverse: writes agent `i`'s row into a grouped array of `g`.
#[inline(always)]
pub(crate) fn set_row(v: &mut [f64], i: usize, g: usize, row: &[f64]) {
    let w = row.len();
    for (q, x) in row.iter().enumerate() {
        v[grouped(i, q, w, g)] = *x;
    }
}

/// The `W` quantities of the group that starts at agent `i0` (a multiple of
/// [`LANES`]) of a grouped array of [`LANES`]: `W` plain loads.
#[inline(always)]
pub(crate) fn load<const W: usize>(v: &[f64], i0: usize) -> [F4; W] {
    let v = &v[i0 * W..(i0 + LANES) * W];
    std::array::from_fn(|q| F4(v[q * LANES..(q + 1) * LANES].try_into().unwrap()))
}

/// [`load`]'s inverse: `W` plain stores.
#[inline(always)]
pub(crate) fn store<const W: usize>(src: &[F4; W], v: &mut [f64], i0: usize) {
    let v = &mut v[i0 * W..(i0 + LANES) * W];
    for (q, s) in src.iter().enumerate() {
        v[q * LANES..(q + 1) * LANES].copy_from_slice(&s.0);
    }
}

#[cfg(test)]
mod tests {
    //! The grouped layout's helpers, and [`A4`]'s arithmetic and tests against
    //! [`F4`]'s (the scalar operations lane by lane), bit for bit.
    use super::*;

    /// The kernels' special values, and the bounds of `bounded` and a few
    /// ordinary values.
    fn special() -> Vec<f64> {
        let more = [1e150, -1e150, -1.5, 0.3];
        crate::kernel::fixed::tests::SPECIAL
            .iter()
            .chain(&more)
            .copied()
            .collect()
    }

    #[test]
    fn grouped_rows_round_trip_and_groups_load_plainly() {
        for (n, w, g) in [(9, 4, 4), (8, 2, 4), (5, 3, 1), (1, 2, 4)] {
            let v: Vec<f64> = (0..n * w).map(|k| k as f64).collect();
            let gv = to_grouped(&v, w, g);
            assert_eq!(gv.len(), grouped_len(n, w, g));
            assert!(gv.len() >= n * w && gv.len().is_multiple_of(g * w));
            let mut row = vec![0.0; w];
            let mut back = vec![0.0; gv.len()];
            for i in 0..n {
                row_of(&gv, i, g, &mut row);
                assert_eq!(
                    row,
                    v[i * w..(i + 1) * w],
                    "agent {i} of {n}, w = {w}, g = {g}"
                );
                set_row(&mut back, i, g, &row);
            }
            assert_eq!(back, gv);
            if g == LANES && w == 4 {
                let lanes = load::<4>(&gv, 4);
                for (q, l) in lanes.iter().enumerate() {
                    assert_eq!(l.0, std::array::from_fn(|a| v[(4 + a) * w + q]));
                }
                let mut again = gv.clone();
                store(&lanes, &mut again, 4);
                assert_eq!(again, gv);
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn a4_is_f4_bit_for_bit() {
        if !(std::arch::is_x86_feature_detected!("avx")
            && std::arch::is_x86_feature_detected!("avx2"))
        {
            return;
        }
        // SAFETY: the CPU has AVX2 (checked above).
        unsafe { a4_cases() }
    }

    /// Every pair of special values in every lane position.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,avx2")]
    unsafe fn a4_cases() {
        let same = |a: F4, b: F4| {
            (0..LANES)
                .all(|l| a.0[l].to_bits() == b.0[l].to_bits() || a.0[l].is_nan() && b.0[l].is_nan())
        };
        let special = special();
        let k = special.len();
        for s in 0..k * k {
            let x = F4::from_fn(|l| special[(s + 3 * l) % k]);
            let y = F4::from_fn(|l| special[(s / k + 5 * l) % k]);
            let (a, b) = (A4::from_f4(x), A4::from_f4(y));
            assert!(same((a + b).to_f4(), x + y), "{x:?} + {y:?}");
            assert!(same((a - b).to_f4(), x - y), "{x:?} - {y:?}");
            assert!(same((a * b).to_f4(), x * y), "{x:?} * {y:?}");
            assert!(same((a / b).to_f4(), x / y), "{x:?} / {y:?}");
            assert!(same((-a).to_f4(), -x), "-{x:?}");
            assert!(same(A4::splat(x.0[1]).to_f4(), F4::splat(x.0[1])));
            for (lo, hi) in [(-1.0, 1.5), (0.0, 0.0), (-0.0, 1e150)] {
                assert!(
                    same(a.clamp_to(lo, hi).to_f4(), x.clamp_to(lo, hi)),
                    "clamp {x:?}"
                );
                assert_eq!(a.within(lo, hi), x.within(lo, hi), "within {x:?}");
            }
            assert_eq!(a.bounded(), x.bounded(), "bounded {x:?}");
            assert_eq!(a.finite(), x.finite(), "finite {x:?}");
            let (c, sn) = a.trig();
            let (fc, fs) = x.trig();
            assert!(same(c.to_f4(), fc) && same(sn.to_f4(), fs), "trig {x:?}");
        }
    }
}
