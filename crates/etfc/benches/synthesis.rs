//! Criterion benchmarks of the kernels: synthesis of the paper scenario (each
//! objective) and one paper simulation per estimator.
//!
//! `cargo bench -p etfc --bench synthesis`; Clarabel's share is printed by
//! `etfc bench` (it reports `solver.seconds` next to the total).

use criterion::{criterion_group, criterion_main, Criterion};
use etfc::estimator::EstimatorKind;
use etfc::scenario::Scenario;
use etfc::simulation::simulate;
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
    g.finish();
}

fn bench_simulation(c: &mut Criterion) {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let mut g = c.benchmark_group("paper_simulation");
    for e in EstimatorKind::ALL {
        g.bench_function(e.name(), |b| {
            b.iter(|| simulate(&sc.model, &sc.graph, &s.gains, &sc.sim, e, &mut ()).unwrap())
        });
    }
    g.bench_function("all_three", |b| {
        b.iter(|| {
            for e in EstimatorKind::ALL {
                black_box(simulate(&sc.model, &sc.graph, &s.gains, &sc.sim, e, &mut ()).unwrap());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench_synthesis, bench_simulation);
criterion_main!(benches);
