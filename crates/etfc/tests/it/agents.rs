//! The agent-by-agent run (`simulate_agents`, the runtime's reference) against
//! the vectorized simulator, bit for bit; faults; and the message format.

use crate::common::{
    paper_model, paper_scenario, paper_sim_config, paper_synthesis, simple_agent, simple_gains,
};
use etfc::agent::{Agent, Message, Reject};
use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::faults::Faults;
use etfc::gains::Gains;
use etfc::graph::Graph;
use etfc::metrics::{Metrics, Recorder};
use etfc::model::{LpvModel, Scheduling};
use etfc::ops::simulate_one;
use etfc::simulation::{simulate, simulate_agents, Disturbance, LoopParameters, SimConfig};
use etfc::trigger::TriggerMode;

/// `simulate` or `simulate_agents`.
type Simulator = fn(
    &LpvModel,
    &Graph,
    &Gains,
    &SimConfig,
    &LoopParameters,
    EstimatorKind,
    &mut dyn etfc::metrics::Observer,
) -> etfc::Result<Metrics>;

fn run(
    f: Simulator,
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
    est: EstimatorKind,
) -> (Metrics, Recorder) {
    let mut rec = Recorder::new(model.ny());
    let mut m = f(model, graph, gains, cfg, lp, est, &mut rec).expect("simulation");
    m.wall_seconds = 0.0;
    (m, rec)
}

/// Asserts equal metrics (to the bit, NaN = NaN) and equal recorded series.
fn assert_same(what: &str, a: &(Metrics, Recorder), b: &(Metrics, Recorder)) {
    let bits = |m: &Metrics| {
        (
            m.mean_eta.to_bits(),
            m.l2_ratio.to_bits(),
            m.events_per_agent.clone(),
            m.steps_outside_theta,
            m.steps,
        )
    };
    assert_eq!(bits(&a.0), bits(&b.0), "{what}: metrics differ");
    assert_eq!(a.1.sent, b.1.sent, "{what}: trigger events differ");
    let pos_bits = |r: &Recorder| -> Vec<u64> {
        r.positions
            .iter()
            .chain(&r.headings)
            .flatten()
            .map(|v| v.to_bits())
            .collect()
    };
    assert!(
        pos_bits(&a.1) == pos_bits(&b.1),
        "{what}: trajectories differ"
    );
}

fn compare(
    what: &str,
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
) -> u64 {
    let mut events = 0;
    for est in EstimatorKind::ALL {
        if est == EstimatorKind::Cle && !graph.is_complete() {
            continue;
        }
        let a = run(simulate, model, graph, gains, cfg, lp, est);
        let b = run(simulate_agents, model, graph, gains, cfg, lp, est);
        assert_same(&format!("{what}, {est}"), &a, &b);
        events += a.0.events;
    }
    events
}

/// The loop of [`unicycle_config`]'s runs: the paper's σ and filter, `f = [r; w]`.
const UNICYCLE_LOOP: LoopParameters = LoopParameters {
    sigma: 1e-3,
    alpha_z: 0.01,
    beta_z: 0.1,
    include_disturbance: true,
};

/// The unicycle on `n` agents with states, headings, a pulse and a reference change
/// (run it at [`UNICYCLE_LOOP`]).
fn unicycle_config(model: &LpvModel, n: usize, t: f64) -> SimConfig {
    let mut cfg = SimConfig::new(n, model, t);
    cfg.references = (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            vec![0.5 * a.cos(), 0.5 * a.sin()]
        })
        .collect();
    cfg.reference_changes = vec![(
        t / 2.0,
        (0..n).map(|i| vec![0.3 * i as f64, -0.1]).collect(),
    )];
    cfg.initial_heading = (0..n).map(|i| 0.2 * i as f64 - 0.3).collect();
    cfg.initial_state = (0..n)
        .map(|i| {
            let f = i as f64;
            vec![
                0.1 * f.sin(),
                -0.05 * f,
                0.1 * f.cos(),
                if i == 1 { 1.2 } else { -0.2 * f.sin() },
            ]
        })
        .collect();
    cfg.disturbances = vec![
        Disturbance {
            agent: 0,
            channel: 0,
            value: 10.0,
            from: 0.2,
            to: 0.5,
        },
        Disturbance {
            agent: n - 1,
            channel: 3,
            value: 2.0,
            from: 0.4,
            to: 0.6,
        },
    ];
    cfg
}

#[test]
fn paper_scenario_agent_by_agent_equals_the_simulator_bit_for_bit() {
    let model = paper_model();
    let graph = Graph::complete(3).unwrap();
    let gains = &paper_synthesis().gains;
    let published = paper_sim_config(&model);
    let events = compare(
        "published",
        &model,
        &graph,
        gains,
        &published,
        &LoopParameters::default(),
    );
    assert!(events > 100, "the run must exercise the trigger ({events})");
    for trigger in [TriggerMode::SinglePass, TriggerMode::Fixpoint] {
        for heading in [CleHeading::Published, CleHeading::Estimate] {
            for controller in [Scheduling::Clamp, Scheduling::Extrapolate] {
                let mut cfg = paper_sim_config(&model);
                cfg.trigger = trigger;
                cfg.cle_heading = heading;
                cfg.controller = controller;
                let what = format!("{trigger:?}, {heading:?}, {controller:?}");
                compare(
                    &what,
                    &model,
                    &graph,
                    gains,
                    &cfg,
                    &LoopParameters::default(),
                );
            }
        }
    }
}

#[test]
fn sparse_and_weighted_graphs_agent_by_agent_equal_the_simulator() {
    let model = paper_model();
    let gains = &paper_synthesis().gains;
    let graphs = [
        ("ring 8", Graph::ring(8).unwrap()),
        ("path 5", Graph::path(5).unwrap()),
        (
            "random 4-regular normalized",
            Graph::random_regular(20, 4, 3).unwrap().normalized(),
        ),
        (
            "complete 6 weighted 0.5",
            Graph::complete(6).unwrap().scaled(0.5).unwrap(),
        ),
    ];
    for (what, g) in &graphs {
        let cfg = unicycle_config(&model, g.n(), 1.5);
        let events = compare(what, &model, g, gains, &cfg, &UNICYCLE_LOOP);
        assert!(events > 0, "{what}: no message at all");
    }
}

#[test]
fn implicit_complete_graph_agent_by_agent_equals_the_simulator() {
    // Above 512 agents a complete graph is stored implicitly (O(N) shortcut).
    let model = paper_model();
    let n = 520;
    let g = Graph::complete(n).unwrap().scaled(3.0 / n as f64).unwrap();
    let mut cfg = unicycle_config(&model, n, 0.6);
    // Bounded initial states (the generic ones grow with the agent index).
    cfg.initial_state = (0..n)
        .map(|i| {
            let f = (i % 7) as f64;
            vec![0.1 * f.sin(), -0.05 * f, 0.1 * f.cos(), -0.2 * f.sin()]
        })
        .collect();
    cfg.initial_heading = (0..n).map(|i| 0.2 * (i % 5) as f64).collect();
    cfg.reference_changes[0].1 = (0..n).map(|i| vec![0.1 * (i % 7) as f64, -0.1]).collect();
    let gains = &paper_synthesis().gains;
    for est in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        let a = run(simulate, &model, &g, gains, &cfg, &UNICYCLE_LOOP, est);
        let b = run(
            simulate_agents,
            &model,
            &g,
            gains,
            &cfg,
            &UNICYCLE_LOOP,
            est,
        );
        assert_same(&format!("complete {n}, {est}"), &a, &b);
        assert!(a.0.events > 0);
    }
}

#[test]
fn frameless_plain_agent_agent_by_agent_equals_the_simulator() {
    let model = simple_agent();
    let gains = simple_gains(&model);
    let g = Graph::ring(5).unwrap();
    let mut cfg = SimConfig::new(5, &model, 3.0);
    cfg.references = (0..5).map(|i| vec![i as f64]).collect();
    cfg.initial_state = (0..5).map(|i| vec![0.1 * i as f64, 0.0]).collect();
    cfg.disturbances = vec![Disturbance {
        agent: 2,
        channel: 0,
        value: 1.0,
        from: 0.5,
        to: 1.0,
    }];
    compare(
        "simple agent ring 5",
        &model,
        &g,
        &gains,
        &cfg,
        &LoopParameters::default(),
    );
    let gc = Graph::complete(4).unwrap();
    let mut cfg = SimConfig::new(4, &model, 3.0);
    cfg.references = (0..4).map(|i| vec![i as f64]).collect();
    compare(
        "simple agent complete 4",
        &model,
        &gc,
        &gains,
        &cfg,
        &LoopParameters::default(),
    );
}

fn paper_with_faults(faults: Faults, est: EstimatorKind) -> Metrics {
    let mut sc = paper_scenario();
    sc.sim.faults = faults;
    let mut m = simulate_one(&sc, &paper_synthesis().gains, est, &mut ()).unwrap();
    m.wall_seconds = 0.0;
    m
}

#[test]
fn message_loss_is_seeded_and_changes_the_run() {
    for est in EstimatorKind::ALL {
        let clean = paper_with_faults(Faults::default(), est);
        let lossy = Faults {
            drop: 0.3,
            delay: 0,
            seed: 11,
            ..Faults::default()
        };
        let a = paper_with_faults(lossy, est);
        let b = paper_with_faults(lossy, est);
        assert_eq!(
            a.mean_eta.to_bits(),
            b.mean_eta.to_bits(),
            "{est}: same seed"
        );
        assert_eq!(a.events_per_agent, b.events_per_agent);
        assert_ne!(
            (a.mean_eta.to_bits(), a.events),
            (clean.mean_eta.to_bits(), clean.events),
            "{est}: 30 % loss must change the run"
        );
        let c = paper_with_faults(Faults { seed: 12, ..lossy }, est);
        assert_ne!(a.mean_eta.to_bits(), c.mean_eta.to_bits(), "{est}: seed");
        assert!(a.mean_eta.is_finite() && a.mean_eta < 10.0, "{est}: {a:?}");
    }
}

#[test]
fn delay_changes_the_run_and_is_deterministic() {
    for est in EstimatorKind::ALL {
        let clean = paper_with_faults(Faults::default(), est);
        let late = Faults {
            drop: 0.0,
            delay: 2,
            seed: 0,
            ..Faults::default()
        };
        let a = paper_with_faults(late, est);
        assert_eq!(a, paper_with_faults(late, est));
        assert_ne!(a.mean_eta.to_bits(), clean.mean_eta.to_bits(), "{est}");
    }
}

#[test]
fn bad_fault_settings_are_refused_by_name() {
    let mut sc = paper_scenario();
    sc.sim.faults.drop = 1.5;
    let e = simulate_one(&sc, &paper_synthesis().gains, EstimatorKind::Zoh, &mut ()).unwrap_err();
    assert!(e.to_string().contains("faults.drop"), "{e}");
}

#[test]
fn bad_messages_are_rejected() {
    // Agent-level checks: neighbor set, estimator, size.
    let model = paper_model();
    let graph = Graph::ring(5).unwrap();
    let cfg = unicycle_config(&model, 5, 1.0);
    let gains = &paper_synthesis().gains;
    let a = Agent::new(
        0,
        &model,
        &graph,
        gains,
        &cfg,
        &UNICYCLE_LOOP,
        EstimatorKind::Ole,
    )
    .unwrap();
    assert_eq!(a.sources(), vec![1, 4]);
    let ok = Message {
        sender: 1,
        step: 0,
        round: 0,
        estimator: EstimatorKind::Ole,
        payload: vec![0.0; a.payload_len()],
    };
    assert_eq!(a.check(&ok), Ok(()));
    let far = Message {
        sender: 2,
        ..ok.clone()
    };
    assert!(matches!(a.check(&far), Err(Reject::NotNeighbor { .. })));
    let own = Message {
        sender: 0,
        ..ok.clone()
    };
    assert!(matches!(a.check(&own), Err(Reject::NotNeighbor { .. })));
    let zoh = Message {
        estimator: EstimatorKind::Zoh,
        ..ok.clone()
    };
    assert!(matches!(a.check(&zoh), Err(Reject::Estimator { .. })));
    let short = Message {
        payload: vec![0.0; 2],
        ..ok
    };
    assert!(matches!(a.check(&short), Err(Reject::Size { .. })));
    assert!(Agent::new(
        5,
        &model,
        &graph,
        gains,
        &cfg,
        &UNICYCLE_LOOP,
        EstimatorKind::Ole
    )
    .is_err());
}

#[test]
fn ageing_delayed_messages_changes_only_what_it_should() {
    let late = Faults {
        delay: 2,
        ..Faults::default()
    };
    let aged = Faults {
        age_delayed: true,
        ..late
    };
    let on_time_aged = Faults {
        age_delayed: true,
        ..Faults::default()
    };
    for est in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        // Without delay nothing is in transit: ageing is the identity.
        assert_eq!(
            paper_with_faults(on_time_aged, est),
            paper_with_faults(Faults::default(), est),
            "{est}: ageing with delay 0"
        );
        let a = paper_with_faults(aged, est);
        assert_eq!(a, paper_with_faults(aged, est), "{est}: deterministic");
        let plain = paper_with_faults(late, est);
        if est == EstimatorKind::Zoh {
            // The ZOH predicts a constant: an aged message is the message.
            assert_eq!(a, plain, "zoh: ageing must not change the run");
        } else {
            assert_ne!(a.mean_eta.to_bits(), plain.mean_eta.to_bits(), "{est}");
            assert!(a.mean_eta.is_finite(), "{est}: {a:?}");
        }
    }
    // The CLE's prediction needs the whole network's past: refused by name.
    let mut sc = paper_scenario();
    sc.sim.faults = aged;
    let e = simulate_one(&sc, &paper_synthesis().gains, EstimatorKind::Cle, &mut ()).unwrap_err();
    assert!(e.to_string().contains("faults.age_delayed"), "{e}");
}
