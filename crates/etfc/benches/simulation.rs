//! Criterion benchmarks of the simulation at N = 10,000 (random 6-regular
//! graph, normalized; references on a circle; 101 steps): ZOH and OLE without
//! an observer, and ZOH streaming every 10th step's CSV rows to a sink
//! (`--record every=10`), so that a regression of the kernels or of the
//! streaming writer shows. `cargo bench -p etfc --bench simulation`.

use criterion::{criterion_group, criterion_main, Criterion};
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::metrics::{CsvWriter, Record};
use etfc::scenario::Scenario;
use etfc::simulation::{simulate, SimConfig};
use etfc::synthesis::synthesize;
use std::hint::black_box;

fn bench_simulation(c: &mut Criterion) {
    let sc = Scenario::paper();
    let n = 10_000;
    let graph = Graph::random_regular(n, 6, 1).unwrap().normalized();
    let gains = synthesize(&sc.model, &graph, &sc.design).unwrap().gains;
    let mut cfg = SimConfig::new(n, &sc.model, 1.0);
    let lp = sc.design.loop_parameters();
    for (i, r) in cfg.references.iter_mut().enumerate() {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        r[0] = 0.5 * a.cos();
        r[1] = 0.5 * a.sin();
    }
    let mut g = c.benchmark_group("simulate_regular_10k_101_steps");
    g.sample_size(10);
    for e in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        g.bench_function(e.name(), |b| {
            b.iter(|| {
                simulate(&sc.model, black_box(&graph), &gains, &cfg, &lp, e, &mut ()).unwrap()
            })
        });
    }
    g.bench_function("zoh_csv_every_10", |b| {
        b.iter(|| {
            let mut w = CsvWriter::new(std::io::BufWriter::new(std::io::sink()), Record::Every(10));
            simulate(
                &sc.model,
                black_box(&graph),
                &gains,
                &cfg,
                &lp,
                EstimatorKind::Zoh,
                &mut w,
            )
            .unwrap();
            w.bytes_written()
        })
    });
    g.finish();
}

criterion_group!(benches, bench_simulation);
criterion_main!(benches);
