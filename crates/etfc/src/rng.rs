//! Seeded pseudo-random numbers, written out here so that a seed gives the same
//! stream bit for bit on every platform and with every dependency version
//! (integer arithmetic only, except the final scaling of [`Rng::unit_f64`]).
//!
//! - [`split_mix`]: the SplitMix64 step (Steele, Lea & Flood), a bijective 64-bit
//!   mix; the message-loss hash of [`crate::faults`] and the seeding of [`Rng`].
//! - [`Rng`]: xoshiro256** (Blackman & Vigna), the stream behind random graphs
//!   ([`crate::graph`]), the Lanczos start vector and the verification's
//!   random directions. Bounded integers use Lemire's multiply-and-reject
//!   method, which is unbiased.

/// The SplitMix64 increment (the golden ratio in 64-bit fixed point).
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// One SplitMix64 step from state `x`: the output for state `x + GOLDEN`
/// (a bijective 64-bit mix of `x`).
pub(crate) fn split_mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(GOLDEN);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// xoshiro256** seeded by SplitMix64 (any `u64` seed, zero included).
pub(crate) struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator whose state is the first four SplitMix64 outputs of `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            let z = split_mix(x);
            x = x.wrapping_add(GOLDEN);
            z
        };
        Rng {
            s: [next(), next(), next(), next()],
        }
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in `0..bound` (`bound ≥ 1`), without modulo bias.
    pub(crate) fn below(&mut self, bound: u64) -> u64 {
        debug_assert!(bound > 0);
        let mut m = u128::from(self.next_u64()) * u128::from(bound);
        if (m as u64) < bound {
            let threshold = bound.wrapping_neg() % bound;
            while (m as u64) < threshold {
                m = u128::from(self.next_u64()) * u128::from(bound);
            }
        }
        (m >> 64) as u64
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub(crate) fn unit_f64(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// A uniformly random permutation of `v` (Fisher–Yates).
    pub(crate) fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i as u64 + 1) as usize;
            v.swap(i, j);
        }
    }
}

/// The top 53 bits of `bits` as a number in `[0, 1)`.
pub(crate) fn unit_f64(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_values() {
        // SplitMix64 of seed 0, first output (published reference value).
        assert_eq!(split_mix(0), 0xE220_A839_7B1D_CDAF);
        // xoshiro256** state: the first four SplitMix64 outputs of the seed.
        let r = Rng::new(0);
        assert_eq!(r.s[0], 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.s[1], split_mix(GOLDEN));
        assert_eq!(r.s[3], split_mix(GOLDEN.wrapping_mul(3)));
        // Same seed, same stream; different seeds, different streams.
        let (mut a, mut b, mut c) = (Rng::new(7), Rng::new(7), Rng::new(8));
        for _ in 0..100 {
            let x = a.next_u64();
            assert_eq!(x, b.next_u64());
            assert_ne!(x, c.next_u64());
        }
    }

    #[test]
    fn bounded_draws_are_in_range_and_spread() {
        let mut r = Rng::new(0);
        let mut hist = [0usize; 7];
        for _ in 0..70_000 {
            let k = r.below(7) as usize;
            hist[k] += 1;
        }
        assert!(
            hist.iter().all(|&h| (9_000..11_000).contains(&h)),
            "{hist:?}"
        );
        for _ in 0..1000 {
            let u = r.unit_f64();
            assert!((0.0..1.0).contains(&u));
        }
        assert_eq!(r.below(1), 0);
    }
}
