//! Thread-count independence: above the parallel threshold every per-step pass
//! runs in chunks on rayon's pool, and the results must not depend on how many
//! threads there are. 1, 2 and 4 threads must give the same metrics and the
//! same step-by-step outputs, bit for bit, for every estimator, on a sparse
//! and on a complete graph, with both trigger modes.

use crate::common::*;
use etfc::estimator::EstimatorKind;
use etfc::gains::Gains;
use etfc::graph::Graph;
use etfc::metrics::{Metrics, Observer, StepView};
use etfc::ops::simulate_one;
use etfc::simulation::{Disturbance, SimConfig, PARALLEL_MIN_AGENTS};
use etfc::synthesis::synthesize;
use etfc::trigger::TriggerMode;
use std::hash::{DefaultHasher, Hasher};

/// Folds the bits of everything a step shows into one hash.
struct Digest(DefaultHasher);

impl Observer for Digest {
    fn step(&mut self, v: &StepView<'_>) {
        let h = &mut self.0;
        h.write_usize(v.k);
        h.write_u64(v.eta_norm.to_bits());
        for s in [
            v.positions,
            v.headings,
            v.estimates,
            v.error_sq,
            v.eta_hat_sq,
            v.zeta_hat,
        ] {
            for x in s {
                h.write_u64(x.to_bits());
            }
        }
        for &s in v.sent {
            h.write_u8(u8::from(s));
        }
        h.write_u8(u8::from(v.outside_theta));
    }
}

fn run(
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    e: EstimatorKind,
    threads: usize,
) -> (Metrics, u64) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut d = Digest(DefaultHasher::new());
        let sc = scenario(paper_model(), graph.clone(), cfg.clone());
        let mut m = simulate_one(&sc, gains, e, &mut d).expect("simulates");
        m.wall_seconds = 0.0;
        (m, d.0.finish())
    })
}

fn config(n: usize, trigger: TriggerMode) -> SimConfig {
    let model = paper_model();
    let mut cfg = SimConfig::new(n, &model, 3.0);
    cfg.trigger = trigger;
    for (i, r) in cfg.references.iter_mut().enumerate() {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        r[0] = 0.5 * a.cos();
        r[1] = 0.5 * a.sin();
    }
    cfg.disturbances = vec![Disturbance {
        agent: 0,
        channel: 0,
        value: 10.0,
        from: 1.0,
        to: 1.5,
    }];
    cfg
}

fn assert_thread_independent(graph: &Graph, gains: &Gains, estimators: &[EstimatorKind]) {
    let n = graph.n();
    assert!(
        n >= PARALLEL_MIN_AGENTS,
        "N = {n} must run the parallel passes"
    );
    for trigger in [TriggerMode::Fixpoint, TriggerMode::SinglePass] {
        let cfg = config(n, trigger);
        for &e in estimators {
            let one = run(graph, gains, &cfg, e, 1);
            assert!(
                one.0.events > 0,
                "{e:?} {trigger:?}: no events, a vacuous comparison"
            );
            for threads in [2, 4] {
                let many = run(graph, gains, &cfg, e, threads);
                assert_eq!(
                    one, many,
                    "{e:?}, {trigger:?}, N = {n}: {threads} threads differ from 1"
                );
            }
        }
    }
}

#[test]
fn sparse_graph_results_do_not_depend_on_threads() {
    let n = PARALLEL_MIN_AGENTS.max(1200);
    let graph = Graph::random_regular(n, 6, 1).unwrap().normalized();
    let gains = synthesize(&paper_model(), &graph, &paper_design())
        .expect("feasible on the normalized 6-regular graph")
        .gains;
    assert_thread_independent(&graph, &gains, &[EstimatorKind::Zoh, EstimatorKind::Ole]);
}

#[test]
fn complete_graph_results_do_not_depend_on_threads() {
    let n = PARALLEL_MIN_AGENTS.max(1200);
    // λ2 = λN = 3 as in the paper: the paper's gains are certified for it.
    let graph = Graph::complete(n).unwrap().scaled(3.0 / n as f64).unwrap();
    let gains = &paper_synthesis().gains;
    assert_thread_independent(&graph, gains, &EstimatorKind::ALL);
}
