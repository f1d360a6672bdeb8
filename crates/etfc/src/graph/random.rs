//! Seeded pseudo-random numbers and the stub-pairing generator behind
//! [`Graph::random_regular`](super::Graph::random_regular) and
//! [`Graph::k_nearest`](super::Graph::k_nearest).
//!
//! The generator is xoshiro256** (Blackman & Vigna) seeded through SplitMix64,
//! written out here so that a seed gives the same graph bit for bit on every
//! platform and with every dependency version (integer arithmetic only; no
//! floating point is involved in drawing a graph). Bounded integers use
//! Lemire's multiply-and-reject method, which is unbiased.

/// xoshiro256** seeded by SplitMix64 (any `u64` seed, zero included).
pub(crate) struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator whose state is four SplitMix64 outputs of `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut split_mix = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Rng {
            s: [split_mix(), split_mix(), split_mix(), split_mix()],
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
    pub(super) fn below(&mut self, bound: u64) -> u64 {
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
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniformly random permutation of `v` (Fisher–Yates).
    pub(super) fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i as u64 + 1) as usize;
            v.swap(i, j);
        }
    }
}

const NONE: u32 = u32::MAX;

/// Stubs of a configuration-model pairing: node `u` owns stubs `u·d .. u·d + d`.
struct Pairing {
    d: u32,
    /// `mate[s]`: the stub paired with stub `s` (`NONE` for the one unpaired stub when `n·d` is odd).
    mate: Vec<u32>,
}

impl Pairing {
    fn node(&self, s: u32) -> u32 {
        s / self.d
    }

    /// How many edges join `u` and `v` (a self-loop at `u` counts twice).
    fn multiplicity(&self, u: u32, v: u32) -> usize {
        let b = (u * self.d) as usize;
        self.mate[b..b + self.d as usize]
            .iter()
            .filter(|&&m| m != NONE && self.node(m) == v)
            .count()
    }
}

/// A random simple graph in which every node has `d` edges (one node `d − 1` when
/// `n·d` is odd) and no edge joins a pair with `forbidden(u, v)`.
///
/// Draws a uniform pairing of the `n·d` stubs (configuration model), then repairs
/// every self-loop, repeated or forbidden edge `(u, v)` by a random switch with
/// another edge `(x, y)`: `{u v, x y} → {u x, v y}`, accepted only when both new
/// edges are new, simple and allowed, so no repair creates a defect. `None` when
/// the switch budget runs out (then the caller draws a new pairing).
pub(super) fn pair_stubs(
    n: usize,
    d: usize,
    rng: &mut Rng,
    forbidden: &dyn Fn(u32, u32) -> bool,
) -> Option<Vec<(usize, usize)>> {
    let m = n * d;
    let mut stubs: Vec<u32> = (0..m as u32).collect();
    rng.shuffle(&mut stubs);
    let mut pairs: Vec<(u32, u32)> = stubs.chunks_exact(2).map(|c| (c[0], c[1])).collect();
    let mut p = Pairing {
        d: d as u32,
        mate: vec![NONE; m],
    };
    for &(a, b) in &pairs {
        p.mate[a as usize] = b;
        p.mate[b as usize] = a;
    }
    drop(stubs);
    let n_pairs = pairs.len();
    let bad = |p: &Pairing, a: u32, b: u32| {
        let (u, v) = (p.node(a), p.node(b));
        u == v || forbidden(u, v) || p.multiplicity(u, v) > 1
    };
    let mut budget = 50 * n_pairs + 1000;
    for i in 0..n_pairs {
        while bad(&p, pairs[i].0, pairs[i].1) {
            if budget == 0 || n_pairs < 2 {
                return None;
            }
            budget -= 1;
            let j = rng.below(n_pairs as u64) as usize;
            if j == i {
                continue;
            }
            let (a, b) = pairs[i];
            let (mut c, mut e) = pairs[j];
            if rng.next_u64() & 1 == 1 {
                std::mem::swap(&mut c, &mut e);
            }
            let (u, v, x, y) = (p.node(a), p.node(b), p.node(c), p.node(e));
            let same = (u == v && x == y) || (u == y && v == x);
            if u == x
                || v == y
                || same
                || forbidden(u, x)
                || forbidden(v, y)
                || p.multiplicity(u, x) > 0
                || p.multiplicity(v, y) > 0
            {
                continue;
            }
            p.mate[a as usize] = c;
            p.mate[c as usize] = a;
            p.mate[b as usize] = e;
            p.mate[e as usize] = b;
            pairs[i] = (a, c);
            pairs[j] = (b, e);
        }
    }
    Some(
        pairs
            .iter()
            .map(|&(a, b)| (p.node(a) as usize, p.node(b) as usize))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_reference_values() {
        // SplitMix64 of seed 0, first output (published reference value).
        let mut x: u64 = 0;
        x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        assert_eq!(z ^ (z >> 31), 0xE220_A839_7B1D_CDAF);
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

    #[test]
    fn pairing_is_simple_and_regular() {
        let mut r = Rng::new(3);
        let e = pair_stubs(200, 5, &mut r, &|_, _| false).unwrap();
        assert_eq!(e.len(), 500);
        let mut deg = [0usize; 200];
        let mut seen = std::collections::BTreeSet::new();
        for &(u, v) in &e {
            assert_ne!(u, v);
            assert!(seen.insert((u.min(v), u.max(v))));
            deg[u] += 1;
            deg[v] += 1;
        }
        assert!(deg.iter().all(|&d| d == 5));
    }
}
