//! Graph families, closed forms and the sparse Lanczos eigenvalues against
//! nalgebra's dense symmetric eigenvalues.

use etfc::graph::{Graph, GraphKind, LanczosOptions, DENSE_MAX};
use etfc::Error;
use proptest::prelude::*;
use std::collections::BTreeSet;

/// `(λ2, λN)` from nalgebra's dense symmetric eigenvalues.
fn dense(g: &Graph) -> (f64, f64) {
    let mut ev: Vec<f64> = g
        .laplacian()
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .collect();
    ev.sort_by(|a, b| a.total_cmp(b));
    (ev[1], ev[g.n() - 1])
}

fn assert_rel(a: f64, b: f64, tol: f64, what: &str) {
    assert!(
        (a - b).abs() <= tol * b.abs(),
        "{what}: {a} vs {b} (relative error {:.2e})",
        ((a - b) / b).abs()
    );
}

/// Lanczos (estimate-only and verified) against dense, both to 1e-8 relative.
fn check_lanczos(g: &Graph, what: &str) {
    let (l2, ln) = dense(g);
    for verify in [false, true] {
        let e = g
            .lambda2_lambda_n_lanczos(&LanczosOptions {
                verify,
                ..Default::default()
            })
            .unwrap_or_else(|err| panic!("{what}: {err}"));
        assert_eq!(e.verified, verify, "{what}");
        assert_rel(
            e.lambda2,
            l2,
            1e-8,
            &format!("{what} λ2 (verify = {verify})"),
        );
        assert_rel(
            e.lambda_n,
            ln,
            1e-8,
            &format!("{what} λN (verify = {verify})"),
        );
        assert!(
            e.residual2 <= 1e-10 * e.lambda_n && e.residual_n <= 1e-10 * e.lambda_n,
            "{what}: residuals {e:?}"
        );
    }
}

/// A test-local SplitMix64, independent of the library's generator.
struct Mix(u64);
impl Mix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A random connected weighted graph: a random spanning tree plus `extra` random
/// edges, weights uniform in `[wmin, wmax)`.
fn random_weighted(n: usize, extra: usize, wmin: f64, wmax: f64, seed: u64) -> Graph {
    let mut r = Mix(seed);
    let mut seen = BTreeSet::new();
    let mut e = Vec::new();
    for i in 1..n {
        let j = r.below(i);
        seen.insert((j, i));
        e.push((j, i, wmin + (wmax - wmin) * r.unit()));
    }
    let mut tries = 0;
    while e.len() < n - 1 + extra && tries < 100 * (extra + 1) {
        tries += 1;
        let (a, b) = (r.below(n), r.below(n));
        let (a, b) = (a.min(b), a.max(b));
        if a != b && seen.insert((a, b)) {
            e.push((a, b, wmin + (wmax - wmin) * r.unit()));
        }
    }
    Graph::from_weighted_edges(n, &e).unwrap()
}

/// Checks simplicity (no self-loops, no repeated edges) and returns the degrees.
fn simple_degrees(g: &Graph) -> Vec<usize> {
    let mut seen = BTreeSet::new();
    let mut deg = vec![0; g.n()];
    for (i, j, w) in g.edges() {
        assert!(i < j && j < g.n());
        assert_eq!(w, 1.0);
        assert!(seen.insert((i, j)), "edge ({i}, {j}) repeated");
        deg[i] += 1;
        deg[j] += 1;
    }
    for (i, &d) in deg.iter().enumerate() {
        assert_eq!(g.neighbors(i).len(), d);
        assert!(g.neighbors(i).all(|(j, _)| j != i));
    }
    assert_eq!(seen.len(), g.n_edges());
    deg
}

fn graph_error(r: etfc::Result<Graph>) -> String {
    match r {
        Err(Error::Graph(m)) => m,
        Err(e) => panic!("expected Error::Graph, got {e:?}"),
        Ok(g) => panic!("expected an error, got a graph with {} agents", g.n()),
    }
}

#[test]
fn lanczos_matches_dense_on_random_regular_graphs() {
    for (n, d) in [(50, 3), (64, 4), (100, 6), (200, 3), (250, 8), (400, 6)] {
        for seed in [0, 7] {
            let g = Graph::random_regular(n, d, seed).unwrap();
            check_lanczos(&g, &format!("random_regular({n}, {d}, {seed})"));
        }
    }
}

#[test]
fn lanczos_matches_dense_on_k_nearest_graphs() {
    for (n, k, extra) in [
        (50, 1, 1),
        (80, 2, 2),
        (150, 3, 1),
        (300, 2, 3),
        (400, 3, 2),
    ] {
        let g = Graph::k_nearest(n, k, extra, 11).unwrap();
        check_lanczos(&g, &format!("k_nearest({n}, {k}, {extra})"));
    }
    // Without long-range edges (a slow, clustered spectrum) on a small ring lattice.
    check_lanczos(
        &Graph::k_nearest(60, 2, 0, 0).unwrap(),
        "k_nearest(60, 2, 0)",
    );
}

#[test]
fn lanczos_matches_dense_on_random_weighted_graphs() {
    for (n, extra, seed) in [(50, 100, 1), (120, 300, 2), (200, 600, 3), (400, 1600, 4)] {
        let g = random_weighted(n, extra, 0.2, 5.0, seed);
        check_lanczos(&g, &format!("weighted(n = {n}, seed = {seed})"));
    }
}

#[test]
fn lanczos_on_uniformly_scaled_and_normalized_graphs() {
    let g = Graph::random_regular(300, 5, 3).unwrap();
    check_lanczos(&g.clone().scaled(0.37).unwrap(), "scaled random_regular");
    check_lanczos(&g.normalized(), "normalized random_regular");
    check_lanczos(&Graph::torus(12, 17).unwrap(), "torus(12, 17)");
}

#[test]
fn automatic_method_above_the_dense_threshold_agrees_with_dense() {
    let g = Graph::random_regular(600, 4, 5).unwrap();
    assert!(g.n() > DENSE_MAX);
    let (a, b) = g.lambda2_lambda_n().unwrap();
    let (c, d) = dense(&g);
    assert_rel(a, c, 1e-8, "λ2");
    assert_rel(b, d, 1e-8, "λN");
    let g = random_weighted(700, 2000, 0.5, 2.0, 9);
    let (a, b) = g.lambda2_lambda_n().unwrap();
    let (c, d) = dense(&g);
    assert_rel(a, c, 1e-8, "weighted λ2");
    assert_rel(b, d, 1e-8, "weighted λN");
}

#[test]
fn lanczos_is_deterministic_and_within_gershgorin() {
    let g = Graph::random_regular(20_000, 5, 2).unwrap();
    let run = || {
        g.lambda2_lambda_n_lanczos(&LanczosOptions::default())
            .unwrap()
    };
    let one = run();
    assert_eq!(one, run());
    assert!(one.lambda2 > 0.0 && one.lambda_n <= 2.0 * g.max_degree());
    // Alon–Boppana / Friedman: λ2 ≈ d − 2√(d − 1) for a random d-regular graph.
    assert!((one.lambda2 - (5.0 - 4.0)).abs() < 0.1, "{one:?}");
}

#[test]
fn lanczos_failures_are_computation_errors_and_bad_options_graph_errors() {
    let g = Graph::random_regular(500, 4, 1).unwrap();
    let e = g
        .lambda2_lambda_n_lanczos(&LanczosOptions {
            max_iter: 5,
            ..Default::default()
        })
        .unwrap_err();
    assert!(
        matches!(&e, Error::Computation(m) if m.contains("did not converge in 5 steps")),
        "{e}"
    );
    // A long weighted path (no closed form, too large for the dense solver).
    let n = 10_000;
    let e: Vec<_> = (0..n - 1)
        .map(|i| (i, i + 1, 1.0 + (i % 3) as f64 * 0.5))
        .collect();
    let e = Graph::from_weighted_edges(n, &e)
        .unwrap()
        .lambda2_lambda_n()
        .unwrap_err();
    assert!(
        matches!(&e, Error::Computation(m) if m.contains("did not converge in 5000 steps")),
        "{e}"
    );
    // A solver that did not converge is a failed computation (exit 1), not bad input.
    assert!(!e.is_input_error());
    for (tol, max_iter) in [(0.0, 10), (f64::NAN, 10), (1e-10, 0)] {
        let e = g
            .lambda2_lambda_n_lanczos(&LanczosOptions {
                tol,
                max_iter,
                ..Default::default()
            })
            .unwrap_err();
        assert!(matches!(e, Error::Graph(_)), "{e}");
    }
}

#[test]
fn random_regular_graphs_are_simple_connected_and_regular() {
    // Sparse (pairing + switches), d = 2 (Hamiltonian cycle), dense (complement).
    for (n, d) in [
        (2, 1),
        (4, 3),
        (5, 4),
        (6, 3),
        (7, 2),
        (8, 3),
        (10, 4),
        (10, 7),
        (11, 6),
        (50, 2),
        (100, 3),
        (101, 4),
        (300, 7),
        (1000, 6),
    ] {
        for seed in [0, 1, u64::MAX] {
            let g = Graph::random_regular(n, d, seed).unwrap();
            assert_eq!(g.kind(), GraphKind::RandomRegular);
            assert_eq!(g.n(), n);
            assert_eq!(g.n_edges(), n * d / 2);
            let deg = simple_degrees(&g);
            assert!(deg.iter().all(|&x| x == d), "n = {n}, d = {d}: {deg:?}");
            // Connected: the constructor checks; λ2 > 0 confirms.
            if n <= DENSE_MAX {
                assert!(dense(&g).0 > 1e-9, "n = {n}, d = {d}");
            }
        }
    }
}

#[test]
fn k_nearest_graphs_contain_the_lattice_and_have_the_promised_degrees() {
    for (n, k, extra) in [
        (3, 1, 0),
        (5, 2, 0),
        (10, 2, 3),
        (11, 2, 3),
        (30, 3, 1),
        (31, 3, 1),
        (100, 1, 2),
        (500, 4, 4),
    ] {
        for seed in [0, 5] {
            let g = Graph::k_nearest(n, k, extra, seed).unwrap();
            assert_eq!(g.kind(), GraphKind::KNearest);
            let deg = simple_degrees(&g);
            let full = deg.iter().filter(|&&x| x == 2 * k + extra).count();
            let short = deg.iter().filter(|&&x| x + 1 == 2 * k + extra).count();
            if n * extra % 2 == 0 {
                assert_eq!(full, n, "n = {n}, k = {k}, extra = {extra}: {deg:?}");
            } else {
                assert_eq!((full, short), (n - 1, 1), "{deg:?}");
            }
            let edges: BTreeSet<(usize, usize)> =
                g.edges().iter().map(|&(i, j, _)| (i, j)).collect();
            for i in 0..n {
                for s in 1..=k {
                    let j = (i + s) % n;
                    assert!(
                        edges.contains(&(i.min(j), i.max(j))),
                        "lattice edge {i}–{j}"
                    );
                }
            }
        }
    }
}

#[test]
fn random_families_are_deterministic_in_the_seed() {
    let a = Graph::random_regular(500, 5, 42).unwrap();
    let b = Graph::random_regular(500, 5, 42).unwrap();
    let c = Graph::random_regular(500, 5, 43).unwrap();
    assert_eq!(a.edges(), b.edges());
    assert_eq!(a, b);
    assert_ne!(a.edges(), c.edges());
    let z = Graph::random_regular(500, 5, 0).unwrap();
    assert_ne!(z.edges(), a.edges());
    for (n, d) in [(30, 2), (12, 8)] {
        assert_eq!(
            Graph::random_regular(n, d, 9).unwrap().edges(),
            Graph::random_regular(n, d, 9).unwrap().edges()
        );
        assert_ne!(
            Graph::random_regular(n, d, 9).unwrap().edges(),
            Graph::random_regular(n, d, 10).unwrap().edges()
        );
    }
    let a = Graph::k_nearest(400, 2, 2, 7).unwrap();
    assert_eq!(a.edges(), Graph::k_nearest(400, 2, 2, 7).unwrap().edges());
    assert_ne!(a.edges(), Graph::k_nearest(400, 2, 2, 8).unwrap().edges());
    // Without long-range edges the seed is irrelevant.
    assert_eq!(
        Graph::k_nearest(40, 3, 0, 1).unwrap(),
        Graph::k_nearest(40, 3, 0, 2).unwrap()
    );
}

fn pairs(g: &Graph) -> Vec<(usize, usize)> {
    g.edges().iter().map(|&(i, j, _)| (i, j)).collect()
}

#[test]
fn seeded_graphs_match_pinned_reference_output() {
    // Pinned on x86-64: the generator uses integer arithmetic only, so these hold
    // on every platform. A change here means old seeds no longer reproduce graphs.
    assert_eq!(
        pairs(&Graph::random_regular(8, 3, 2024).unwrap()),
        [
            (0, 2),
            (0, 4),
            (0, 7),
            (1, 3),
            (1, 5),
            (1, 7),
            (2, 3),
            (2, 6),
            (3, 4),
            (4, 6),
            (5, 6),
            (5, 7)
        ]
    );
    let long: Vec<(usize, usize)> = pairs(&Graph::k_nearest(10, 1, 1, 2024).unwrap())
        .into_iter()
        .filter(|&(i, j)| j - i != 1 && j - i != 9)
        .collect();
    assert_eq!(long, [(0, 7), (1, 3), (2, 9), (4, 6), (5, 8)]);
    let hash = pairs(&Graph::random_regular(1000, 6, 1).unwrap())
        .iter()
        .fold(0u64, |h, &(i, j)| {
            h.wrapping_mul(1_000_003)
                .wrapping_add((i * 1000 + j) as u64)
        });
    assert_eq!(hash, 2136336091655921524);
}

#[test]
fn torus_and_grid_closed_forms_match_dense() {
    for (r, c) in [
        (1, 2),
        (2, 1),
        (1, 5),
        (2, 2),
        (2, 3),
        (3, 3),
        (3, 4),
        (4, 4),
        (5, 7),
        (8, 2),
        (6, 9),
        (10, 10),
    ] {
        for g in [Graph::torus(r, c).unwrap(), Graph::grid(r, c).unwrap()] {
            let what = format!("{:?}({r}, {c})", g.kind());
            assert_eq!(g.n(), r * c);
            simple_degrees(&g);
            let (a, b) = g.lambda2_lambda_n().unwrap();
            let (x, y) = dense(&g);
            assert!(
                (a - x).abs() < 1e-12 && (b - y).abs() < 1e-12,
                "{what}: {a} {b} vs {x} {y}"
            );
            // Uniform scaling keeps the closed form valid.
            let (a, b) = g.clone().scaled(0.25).unwrap().lambda2_lambda_n().unwrap();
            assert!(
                (a - x / 4.0).abs() < 1e-12 && (b - y / 4.0).abs() < 1e-12,
                "{what}"
            );
        }
    }
    // Degrees: a torus with both dimensions ≥ 3 is 4-regular; a grid has corners of degree 2.
    let t = Graph::torus(5, 6).unwrap();
    assert!((0..30).all(|i| t.degree(i) == 4.0));
    assert_eq!(t.n_edges(), 60);
    let g = Graph::grid(5, 6).unwrap();
    assert_eq!(g.n_edges(), 5 * 5 + 4 * 6);
    assert_eq!((g.degree(0), g.degree(7)), (2.0, 4.0));
    // Large sizes need no eigendecomposition.
    let (a, b) = Graph::torus(1000, 1000)
        .unwrap()
        .lambda2_lambda_n()
        .unwrap();
    let want = 4.0 * (std::f64::consts::PI / 1000.0).sin().powi(2);
    assert_rel(a, want, 1e-14, "torus λ2");
    assert_eq!(b, 8.0);
}

#[test]
fn ring_lattice_closed_form_matches_dense() {
    for (n, k) in [(3, 1), (7, 3), (8, 3), (20, 2), (31, 5), (64, 7), (101, 50)] {
        let g = Graph::k_nearest(n, k, 0, 0).unwrap();
        let (a, b) = g.lambda2_lambda_n().unwrap();
        let (x, y) = dense(&g);
        assert!(
            (a - x).abs() < 1e-11 && (b - y).abs() < 1e-11,
            "n = {n}, k = {k}"
        );
    }
}

#[test]
fn existing_closed_forms_still_scale() {
    for g in [
        Graph::complete(6).unwrap(),
        Graph::ring(9).unwrap(),
        Graph::path(7).unwrap(),
        Graph::star(5).unwrap(),
    ] {
        let (x, y) = dense(&g);
        let (a, b) = g.clone().scaled(1.7).unwrap().lambda2_lambda_n().unwrap();
        assert!(
            (a - 1.7 * x).abs() < 1e-12 && (b - 1.7 * y).abs() < 1e-12,
            "{:?}",
            g.kind()
        );
    }
}

#[test]
fn normalized_regular_graph_is_identity_minus_a_over_d() {
    let g = Graph::random_regular(60, 4, 8).unwrap();
    let l = g.laplacian();
    let h = g.clone().normalized();
    assert_eq!(h.uniform_weight(), Some(0.25));
    assert!((0..60).all(|i| h.degree(i) == 1.0));
    let ln = h.laplacian();
    for i in 0..60 {
        for j in 0..60 {
            let a = if i == j { 0.0 } else { -l[(i, j)] };
            let want = if i == j { 1.0 } else { -a / 4.0 };
            assert_eq!(ln[(i, j)], want);
        }
    }
    let (a, b) = h.lambda2_lambda_n().unwrap();
    let (x, y) = dense(&g);
    assert!((a - x / 4.0).abs() < 1e-12 && (b - y / 4.0).abs() < 1e-12);
    assert!(b <= 2.0);
    // The torus is regular too: normalized in closed form.
    let (a, b) = Graph::torus(4, 5)
        .unwrap()
        .normalized()
        .lambda2_lambda_n()
        .unwrap();
    let (x, y) = dense(&Graph::torus(4, 5).unwrap());
    assert!((a - x / 4.0).abs() < 1e-12 && (b - y / 4.0).abs() < 1e-12);
}

#[test]
fn normalized_irregular_graph_divides_by_the_largest_degree() {
    let g = random_weighted(40, 60, 0.5, 3.0, 12);
    let dmax = g.max_degree();
    let (x, y) = dense(&g);
    let h = g.normalized();
    assert!((h.max_degree() - 1.0).abs() < 1e-15);
    let (a, b) = h.lambda2_lambda_n().unwrap();
    assert!((a - x / dmax).abs() < 1e-12 && (b - y / dmax).abs() < 1e-12);
    assert!(b <= 2.0 + 1e-12);
    let (a, b) = Graph::star(9)
        .unwrap()
        .normalized()
        .lambda2_lambda_n()
        .unwrap();
    assert!((a - 1.0 / 8.0).abs() < 1e-15 && (b - 9.0 / 8.0).abs() < 1e-15);
}

#[test]
fn bad_inputs_are_graph_errors_naming_the_parameter() {
    let cases: Vec<(etfc::Result<Graph>, &[&str])> = vec![
        (Graph::random_regular(5, 3, 0), &["n·d", "even"]),
        (Graph::random_regular(7, 1, 0), &["d must be ≥ 2"]),
        (Graph::random_regular(6, 6, 0), &["d must be < n"]),
        (Graph::random_regular(6, 9, 0), &["d must be < n"]),
        (Graph::random_regular(6, 0, 0), &["d must be ≥ 2"]),
        (Graph::random_regular(6, 1, 0), &["d must be ≥ 2"]),
        (Graph::random_regular(1, 0, 0), &["n must be ≥ 2"]),
        (Graph::random_regular(0, 0, 0), &["n must be ≥ 2"]),
        (Graph::k_nearest(10, 5, 0, 0), &["k is too large"]),
        (Graph::k_nearest(10, 7, 0, 0), &["k is too large"]),
        (Graph::k_nearest(10, 0, 2, 0), &["k must be ≥ 1"]),
        (Graph::k_nearest(10, 2, 6, 0), &["extra is too large"]),
        (Graph::k_nearest(2, 1, 0, 0), &["n must be ≥ 3"]),
        (Graph::torus(0, 5), &["rows", "cols"]),
        (Graph::torus(1, 1), &["rows·cols"]),
        (Graph::grid(1, 1), &["rows·cols"]),
        (Graph::grid(4, 0), &["rows", "cols"]),
        (Graph::grid(usize::MAX, 3), &["overflows"]),
    ];
    for (r, words) in cases {
        let m = graph_error(r);
        for w in words {
            assert!(m.contains(w), "`{m}` should mention `{w}`");
        }
    }
    // Zero is a valid seed.
    assert!(Graph::random_regular(10, 3, 0).is_ok());
    assert!(Graph::k_nearest(10, 2, 2, 0).is_ok());
}

#[test]
fn bounded_condition_number_for_the_random_families() {
    // λN/λ2 of random regular graphs stays bounded as N grows (Alon–Boppana:
    // λ2 → d − 2√(d−1)), unlike the ring or the torus.
    let mut ratios = Vec::new();
    for n in [200, 2_000, 20_000] {
        let (a, b) = Graph::random_regular(n, 6, 3)
            .unwrap()
            .lambda2_lambda_n()
            .unwrap();
        ratios.push(b / a);
        let (a, b) = Graph::k_nearest(n, 3, 2, 3)
            .unwrap()
            .lambda2_lambda_n()
            .unwrap();
        ratios.push(b / a);
    }
    assert!(ratios.iter().all(|&r| r < 20.0), "{ratios:?}");
    let (a, b) = Graph::torus(100, 200).unwrap().lambda2_lambda_n().unwrap();
    assert!(b / a > 1000.0);
}

/// A small random connected weighted graph: `parents[i] < i` for a spanning tree,
/// then extra pairs and weights from the strategy.
fn small_graph() -> impl Strategy<Value = Graph> {
    (2usize..=14)
        .prop_flat_map(|n| {
            (
                Just(n),
                proptest::collection::vec(any::<u64>(), n - 1),
                proptest::collection::vec((0..n, 0..n), 0..2 * n),
                proptest::collection::vec(0.05f64..20.0, 3 * n),
            )
        })
        .prop_map(|(n, parents, extra, weights)| {
            let mut seen = BTreeSet::new();
            let mut e = Vec::new();
            let mut w = weights.into_iter().cycle();
            for (i, p) in parents.into_iter().enumerate() {
                let (a, b) = ((p % (i as u64 + 1)) as usize, i + 1);
                seen.insert((a, b));
                e.push((a, b, w.next().unwrap()));
            }
            for (a, b) in extra {
                let (a, b) = (a.min(b), a.max(b));
                if a != b && seen.insert((a, b)) {
                    e.push((a, b, w.next().unwrap()));
                }
            }
            Graph::from_weighted_edges(n, &e).unwrap()
        })
}

proptest! {
    #[test]
    fn small_connected_graphs_have_sane_spectra(g in small_graph()) {
        let (l2, ln) = dense(&g);
        prop_assert!(l2 > 0.0, "λ2 = {l2}");
        prop_assert!(ln <= 2.0 * g.max_degree() * (1.0 + 1e-12), "λN = {ln}");
        let (a, b) = g.lambda2_lambda_n().unwrap();
        prop_assert!((a - l2).abs() <= 1e-12 * ln && (b - ln).abs() <= 1e-12 * ln);
        let e = g.lambda2_lambda_n_lanczos(&LanczosOptions::default()).unwrap();
        prop_assert!((e.lambda2 - l2).abs() <= 1e-8 * l2, "λ2 {} vs {l2}", e.lambda2);
        prop_assert!((e.lambda_n - ln).abs() <= 1e-8 * ln, "λN {} vs {ln}", e.lambda_n);
    }
}

/// Above `LANCZOS_BRACKET_MIN` agents `lambda2_lambda_n` gives a bracket: it must
/// contain the fully converged values and stay within 10 % of them.
#[test]
fn large_graphs_get_a_conservative_bracket_that_contains_the_converged_values() {
    use etfc::graph::{SpectrumMethod, LANCZOS_BRACKET_MIN};
    let g = Graph::random_regular(LANCZOS_BRACKET_MIN + 2, 6, 3)
        .unwrap()
        .normalized();
    assert_eq!(g.spectrum_method(), SpectrumMethod::LanczosBracket);
    let (lo, hi) = g.lambda2_lambda_n().unwrap();
    let full = g
        .lambda2_lambda_n_lanczos(&LanczosOptions::default())
        .unwrap();
    // The converged Ritz values are exact to far better than the bracket's width.
    let slack = full.residual2.max(full.residual_n);
    assert!(
        lo <= full.lambda2 + slack && full.lambda_n - slack <= hi,
        "bracket ({lo}, {hi}) misses ({}, {})",
        full.lambda2,
        full.lambda_n
    );
    assert!(
        lo >= 0.9 * full.lambda2,
        "λ2 bracket {lo} vs {}",
        full.lambda2
    );
    assert!(
        hi <= 1.1 * full.lambda_n,
        "λN bracket {hi} vs {}",
        full.lambda_n
    );
    // Below the threshold nothing changes: the converged Lanczos values.
    let small = Graph::random_regular(1000, 6, 3).unwrap();
    assert_eq!(small.spectrum_method(), SpectrumMethod::Lanczos);
    let e = small
        .lambda2_lambda_n_lanczos(&LanczosOptions::default())
        .unwrap();
    assert_eq!(small.lambda2_lambda_n().unwrap(), (e.lambda2, e.lambda_n));
    assert_eq!(
        Graph::ring(LANCZOS_BRACKET_MIN + 2)
            .unwrap()
            .spectrum_method(),
        SpectrumMethod::ClosedForm
    );
}
