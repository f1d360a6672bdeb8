//! Timing of one large simulation: `cargo run --release -p etfc --example scale -- N`.
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::scenario::Scenario;
use etfc::simulation::simulate;
use etfc::synthesis::synthesize;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map_or(10_000, |s| s.parse().unwrap());
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let g = Graph::complete(n).unwrap().scaled(3.0 / n as f64).unwrap();
    let mut cfg = sc.sim.clone();
    cfg.references = (0..n)
        .map(|i| vec![(i as f64 * 0.37).sin(), (i as f64 * 0.91).cos()])
        .collect();
    cfg.initial_state = (0..n)
        .map(|i| vec![0.1 * (i as f64).sin(), 0.0, 0.0, 0.01])
        .collect();
    cfg.initial_heading = vec![0.0; n];
    cfg.controller = etfc::model::Scheduling::Clamp;
    let mut lp = sc.design.loop_parameters();
    if let Ok(s) = std::env::var("SIGMA") {
        // The gains of the design's σ, run at another trigger level.
        lp = etfc::simulation::LoopParameters {
            sigma: s.parse().unwrap(),
            ..lp
        };
    }
    if std::env::var("SMALLREF").is_ok() {
        for (i, r) in cfg.references.iter_mut().enumerate() {
            r[0] = 0.3 * (i as f64 * 0.37).sin();
            r[1] = 0.3 * (i as f64 * 0.91).cos();
        }
        for x in cfg.initial_state.iter_mut() {
            x.fill(0.0);
        }
    }
    cfg.trigger = etfc::trigger::TriggerMode::Fixpoint;
    for e in EstimatorKind::ALL {
        let m = simulate(&sc.model, &g, &s.gains, &cfg, &lp, e, &mut ()).unwrap();
        println!(
            "{e}: N={n} wall {:.3}s ({:.0} ns/agent-step) events {} mean_eta {:.4}",
            m.wall_seconds,
            m.wall_seconds * 1e9 / (n * m.steps) as f64,
            m.events,
            m.mean_eta
        );
    }
}
