//! The paper scenario built with the library API, step by step (the CLI reads
//! scenarios/paper.toml instead): `cargo run --release -p etfc --example paper`.
use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::graph::Graph;
use etfc::model::{LpvModel, Scheduling, UnicycleParams};
use etfc::ops::simulate_one;
use etfc::scenario::Scenario;
use etfc::simulation::{Disturbance, SimConfig};
use etfc::synthesis::{synthesize, Design};
use etfc::trigger::TriggerMode;
fn main() {
    let m = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
    let g = Graph::complete(3).unwrap();
    let design = Design::default();
    let s = synthesize(&m, &g, &design).unwrap();
    let mut cfg = SimConfig::new(3, &m, 10.0);
    cfg.trigger = TriggerMode::SinglePass;
    cfg.cle_heading = CleHeading::Published;
    cfg.controller = Scheduling::Extrapolate;
    cfg.references = vec![vec![1.0, 0.0], vec![0.0, 0.5], vec![0.5, -0.5]];
    cfg.disturbances = vec![Disturbance {
        agent: 0,
        channel: 0,
        value: 10.0,
        from: 4.0,
        to: 4.5,
    }];
    // The pieces as a scenario: it runs at its design's σ and filter.
    let sc = Scenario {
        name: "paper".into(),
        model: m,
        graph: g,
        design,
        sim: cfg,
        estimators: EstimatorKind::ALL.to_vec(),
    };
    for e in EstimatorKind::ALL {
        let r = simulate_one(&sc, &s.gains, e, &mut ()).unwrap();
        println!(
            "{e}: mean_eta {:.4} events {} rate {:.4} outside {} l2 {:.4} wall {:.2e}",
            r.mean_eta, r.events, r.rate, r.steps_outside_theta, r.l2_ratio, r.wall_seconds
        );
    }
}
