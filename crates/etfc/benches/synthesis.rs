//! Criterion benchmarks of the kernels: synthesis of the paper scenario (each
//! objective, and a σ sweep's synthesis warm-started and cold), one paper simulation per estimator, and the large networks of
//! `etfc bench` (N = 10,000 agents, 1001 steps: random 6-regular normalized
//! with ZOH and OLE, complete with weights 3/N and CLE).
//!
//! `cargo bench -p etfc --bench synthesis`; Clarabel's share is printed by
//! `etfc bench` (it reports `solver.seconds` next to the total).

use criterion::{criterion_group, criterion_main, Criterion};
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::ops::simulate_one;
use etfc::scenario::Scenario;
use etfc::simulation::{simulate, SimConfig};
use etfc::synthesis::{synthesize, Design, Objective};
use std::hint::black_box;

fn bench_synthesis(c: &mut Criterion) {
    let sc = Scenario::paper();
    let mut g = c.benchmark_group("synthesis");
    g.sample_size(20);
    for obj in [
        Objective::Centered,
        Objective::MinGamma,
        Objective::Feasibility,
    ] {
        let d = Design {
            objective: obj,
            ..sc.design.clone()
        };
        g.bench_function(obj.name(), |b| {
            b.iter(|| synthesize(black_box(&sc.model), &sc.graph, &d).unwrap())
        });
    }
    // A σ sweep's synthesis (no estimators): chains of neighbouring σ,
    // warm-started, against the same σ values solved cold one after another.
    let sigmas = etfc::sweep::parse_sigmas("1e-4:1e-1:7log").unwrap();
    g.bench_function("sweep_7log", |b| {
        b.iter(|| etfc::sweep::sweep(black_box(&sc), &sigmas, &[], &|| {}))
    });
    g.bench_function("sweep_7log_cold", |b| {
        b.iter(|| {
            for &sigma in &sigmas {
                let d = Design {
                    sigma,
                    ..sc.design.clone()
                };
                synthesize(black_box(&sc.model), &sc.graph, &d).unwrap();
            }
        })
    });
    g.finish();
}

fn bench_simulation(c: &mut Criterion) {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let mut g = c.benchmark_group("paper_simulation");
    for e in EstimatorKind::ALL {
        g.bench_function(e.name(), |b| {
            b.iter(|| simulate_one(&sc, &s.gains, e, &mut ()).unwrap())
        });
    }
    g.bench_function("all_three", |b| {
        b.iter(|| {
            for e in EstimatorKind::ALL {
                black_box(simulate_one(&sc, &s.gains, e, &mut ()).unwrap());
            }
        })
    });
    g.finish();
}

/// The configuration of `etfc bench`: references on a circle of radius 0.5,
/// the paper's disturbance pulse, 10 s.
fn network_config(sc: &Scenario, n: usize) -> SimConfig {
    let mut cfg = SimConfig::new(n, &sc.model, 10.0);
    for (i, r) in cfg.references.iter_mut().enumerate() {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        r[0] = 0.5 * a.cos();
        r[1] = 0.5 * a.sin();
    }
    cfg.disturbances = sc.sim.disturbances.clone();
    cfg
}

fn bench_network(c: &mut Criterion) {
    const N: usize = 10_000;
    let sc = Scenario::paper();
    let cfg = network_config(&sc, N);
    let sparse = Graph::random_regular(N, 6, 1).unwrap().normalized();
    let sparse_gains = synthesize(&sc.model, &sparse, &sc.design).unwrap().gains;
    let complete = Graph::complete(N)
        .and_then(|g| g.scaled(3.0 / N as f64))
        .unwrap();
    let paper_gains = synthesize(&sc.model, &sc.graph, &sc.design).unwrap().gains;
    let cases = [
        (
            "random_regular_10k_zoh",
            &sparse,
            &sparse_gains,
            EstimatorKind::Zoh,
        ),
        (
            "random_regular_10k_ole",
            &sparse,
            &sparse_gains,
            EstimatorKind::Ole,
        ),
        (
            "complete_10k_cle",
            &complete,
            &paper_gains,
            EstimatorKind::Cle,
        ),
    ];
    let lp = sc.design.loop_parameters();
    let mut g = c.benchmark_group("network_simulation");
    g.sample_size(10);
    for (name, graph, gains, e) in cases {
        g.bench_function(name, |b| {
            b.iter(|| simulate(&sc.model, black_box(graph), gains, &cfg, &lp, e, &mut ()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench_synthesis, bench_simulation, bench_network);
criterion_main!(benches);
