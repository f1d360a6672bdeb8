//! Criterion benchmarks of the large-graph kernels: construction of the seeded
//! random families and λ2/λN by the sparse Lanczos iteration.
//!
//! `cargo bench -p etfc --bench graph`; the Lanczos step counts and residuals
//! are printed once before the measurements. The plain rows are the default
//! solve of `lambda2_lambda_n` (one pass, Lanczos residual estimate; called
//! uncached); `_verified` adds the second pass that
//! forms the Ritz vectors and checks the true residuals.

use criterion::{criterion_group, criterion_main, Criterion};
use etfc::graph::{Graph, LanczosOptions};
use std::hint::black_box;

const N: usize = 100_000;

fn bench_construction(c: &mut Criterion) {
    let mut g = c.benchmark_group("graph_construction");
    g.sample_size(10);
    g.bench_function("random_regular_100k_d6", |b| {
        b.iter(|| Graph::random_regular(black_box(N), 6, 1).unwrap())
    });
    g.bench_function("k_nearest_100k_k3_extra2", |b| {
        b.iter(|| Graph::k_nearest(black_box(N), 3, 2, 1).unwrap())
    });
    g.bench_function("torus_316x316", |b| {
        b.iter(|| Graph::torus(black_box(316), 316).unwrap())
    });
    g.bench_function("ring_1m", |b| {
        b.iter(|| Graph::ring(black_box(1_000_000)).unwrap())
    });
    g.finish();
}

fn bench_eigenvalues(c: &mut Criterion) {
    let cases = [
        (
            "random_regular_100k_d6",
            Graph::random_regular(N, 6, 1).unwrap(),
        ),
        (
            "k_nearest_100k_k3_extra2",
            Graph::k_nearest(N, 3, 2, 1).unwrap(),
        ),
    ];
    for (name, graph) in &cases {
        let e = graph
            .lambda2_lambda_n_lanczos(&LanczosOptions::default())
            .unwrap();
        println!(
            "{name}: λ2 = {:.12} λN = {:.12} (residuals {:.1e}, {:.1e}; {} steps, {} products)",
            e.lambda2, e.lambda_n, e.residual2, e.residual_n, e.iterations, e.matvecs
        );
    }
    let mut g = c.benchmark_group("graph_lambda2_lambda_n");
    g.sample_size(10);
    for (name, graph) in &cases {
        // Not `lambda2_lambda_n`: it caches the result in the graph.
        g.bench_function(*name, |b| {
            b.iter(|| {
                black_box(graph)
                    .lambda2_lambda_n_lanczos(&LanczosOptions::default())
                    .unwrap()
            })
        });
    }
    let verified = LanczosOptions {
        verify: true,
        ..Default::default()
    };
    for (name, graph) in &cases {
        g.bench_function(format!("{name}_verified"), |b| {
            b.iter(|| {
                black_box(graph)
                    .lambda2_lambda_n_lanczos(&verified)
                    .unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_construction, bench_eigenvalues);
criterion_main!(benches);
