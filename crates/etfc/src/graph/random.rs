//! The stub-pairing generator behind
//! [`Graph::random_regular`](super::Graph::random_regular) and
//! [`Graph::k_nearest`](super::Graph::k_nearest), drawing from the crate's
//! seeded [`Rng`] (integer arithmetic only; no floating point is involved in
//! drawing a graph, so a seed gives the same graph on every platform).

use crate::rng::Rng;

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
