//! A dense, plainly written reference of one simulation step (docs/method.md §3, §5) against
//! `etfc::simulation::simulate`, which uses sparse products, an `O(N)` shortcut on
//! complete graphs with one common weight, incremental Laplacian updates for
//! messages, and retests only the senders' neighbors in fixpoint mode.
//!
//! The reference recomputes `L(r − p̂)` from the dense Laplacian (`graph.laplacian()`)
//! after every round of messages, evaluates the model with `LpvModel::matrices_at`
//! and the controller with `LpvModel::convex_coordinates`, and implements the
//! published single-pass trigger, the fixpoint variant, ZOH, OLE and CLE (published
//! and estimated heading), the rotating frame, and clamped or extrapolated gains.
//!
//! Graphs: complete N = 3 and 5, complete N = 5 with the common weight 3/N, a
//! complete graph with unequal weights (no `O(N)` shortcut), rings N = 4 and 6;
//! the unicycle with synthesized gains (the paper's on the graphs with λ = 3,
//! synthesized for the others, or the paper's if that synthesis fails), and the
//! frame-less plain agent of `common`. Each run is 300 steps with a disturbance
//! pulse and one agent starting outside Θ.
//! Positions and ‖η‖ agree to 1e−12 (relative to the run's largest value), and
//! every trigger decision and the events per agent agree exactly — unless a
//! decision is borderline (its relative margin below 1e−9), which is reported and
//! then the runs are compared up to that step.
//!
//! The set-up keeps θ mostly inside Θ on purpose: with references twice as far
//! apart and larger headings, some agent's θ was outside Θ at ~210 of the 300
//! steps (the guarantee then does not hold) and the ring-4 loop amplified the
//! 1e−16 rounding differences between the two implementations by ~10 per 10 steps
//! (1e−14 at k = 130, 1e−5 at k = 210, bounded states): the runs still agreed
//! while the differences were at rounding level, but a position tolerance of
//! 1e−12 over 300 steps is then not meaningful.

use crate::common;

use crate::common::{paper_model, paper_synthesis, simple_agent, simple_gains};
use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::gains::Gains;
use etfc::graph::Graph;
use etfc::metrics::Recorder;
use etfc::model::{LpvModel, Scheduling};
use etfc::simulation::{simulate, Disturbance, LoopParameters, SimConfig};
use etfc::synthesis::{synthesize, Design};
use etfc::trigger::{TriggerMode, EPS_TRIG};
use nalgebra::{DMatrix, DVector};

/// `R(φ)·v` on consecutive pairs: `[[cos, sin], [−sin, cos]]`.
/// The loop of every run here: σ = 1e−3 (the paper's), f = r.
const LOOP: LoopParameters = LoopParameters {
    sigma: 1e-3,
    alpha_z: 0.01,
    beta_z: 0.1,
    include_disturbance: false,
};

fn rot(phi: f64, v: &DVector<f64>) -> DVector<f64> {
    let (s, c) = phi.sin_cos();
    let mut out = v.clone();
    for j in (0..v.len()).step_by(2) {
        out[j] = c * v[j] + s * v[j + 1];
        out[j + 1] = -s * v[j] + c * v[j + 1];
    }
    out
}

/// What the reference recorded.
struct DenseRun {
    positions: Vec<Vec<f64>>,
    eta_norm: Vec<f64>,
    sent: Vec<Vec<bool>>,
    /// Per step and agent: the smallest relative margin `|lhs − rhs|/rhs` of the
    /// trigger tests made for that agent.
    margins: Vec<Vec<f64>>,
    events: Vec<u64>,
    outside: usize,
    mean_eta: f64,
    /// Steps at which the fixpoint needed a second round of messages.
    extra_rounds: usize,
}

/// `F(θ)[x; ζ]` with the controller's clamp/extrapolate setting.
fn control(
    model: &LpvModel,
    gains: &Gains,
    clamp: bool,
    theta: &[f64],
    x: &DVector<f64>,
    zeta: &DVector<f64>,
) -> DVector<f64> {
    let alpha = model.convex_coordinates(theta, clamp);
    let mut u = DVector::zeros(model.nu());
    for (a, g) in alpha.iter().zip(&gains.vertices) {
        u += (&g.fx * x + &g.fzeta * zeta) * *a;
    }
    u
}

fn theta_of(model: &LpvModel, x: &DVector<f64>) -> Vec<f64> {
    (&model.c_theta * x).iter().copied().collect()
}

/// The world output `p = R(φ)ᵀ C_y(θ(x)) x`.
fn world_output(model: &LpvModel, x: &DVector<f64>, phi: f64) -> DVector<f64> {
    let y = &model.matrices_at(&theta_of(model, x)).cy * x;
    if model.has_frame() {
        rot(-phi, &y)
    } else {
        y
    }
}

/// docs/method.md §5, densely.
fn dense_simulate(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    est: EstimatorKind,
) -> DenseRun {
    let n = graph.n();
    let (nx, ny, nw) = (model.nx(), model.ny(), model.nw());
    let frame = model.has_frame();
    let c_phi = model
        .heading_rate
        .clone()
        .unwrap_or_else(|| DVector::zeros(nx));
    let clamp = cfg.controller == Scheduling::Clamp;
    let l: DMatrix<f64> = graph.laplacian();
    let kk = cfg.steps(model.ts);
    let ts = model.ts;
    let r: Vec<DVector<f64>> = cfg
        .references
        .iter()
        .map(|v| DVector::from_column_slice(v))
        .collect();
    let mut x: Vec<DVector<f64>> = cfg
        .initial_state
        .iter()
        .map(|v| DVector::from_column_slice(v))
        .collect();
    let mut phi: Vec<f64> = if frame {
        cfg.initial_heading.clone()
    } else {
        vec![0.0; n]
    };
    let mut zeta = vec![DVector::<f64>::zeros(ny); n];
    // Predictions for step 0: the true initial state, known to all.
    let (mut x_til, mut phi_til, mut zeta_til) = (x.clone(), phi.clone(), zeta.clone());
    let mut p_til: Vec<DVector<f64>> = (0..n).map(|j| world_output(model, &x[j], phi[j])).collect();
    // Σ_j L_ij (r^j − q^j) for all i (world frame).
    let lap = |q: &[DVector<f64>]| -> Vec<DVector<f64>> {
        (0..n)
            .map(|i| {
                let mut s = DVector::<f64>::zeros(ny);
                for j in 0..n {
                    if l[(i, j)] != 0.0 {
                        s += (&r[j] - &q[j]) * l[(i, j)];
                    }
                }
                s
            })
            .collect()
    };
    let mut out = DenseRun {
        positions: Vec::new(),
        eta_norm: Vec::new(),
        sent: Vec::new(),
        margins: Vec::new(),
        events: vec![0; n],
        outside: 0,
        mean_eta: 0.0,
        extra_rounds: 0,
    };
    let mut sum_eta = 0.0;
    for k in 0..kk {
        let t = k as f64 * ts;
        let mut w = vec![DVector::<f64>::zeros(nw); n];
        for d in &cfg.disturbances {
            if t >= d.from - 1e-9 && t <= d.to + 1e-9 {
                w[d.agent][d.channel] += d.value;
            }
        }
        // 1. True outputs and inputs.
        let theta: Vec<Vec<f64>> = x.iter().map(|xi| theta_of(model, xi)).collect();
        if theta.iter().any(|th| !model.contains(th)) {
            out.outside += 1;
        }
        let mats: Vec<_> = theta.iter().map(|th| model.matrices_at(th)).collect();
        let y: Vec<DVector<f64>> = (0..n).map(|i| &mats[i].cy * &x[i]).collect();
        let p: Vec<DVector<f64>> = (0..n)
            .map(|i| {
                if frame {
                    rot(-phi[i], &y[i])
                } else {
                    y[i].clone()
                }
            })
            .collect();
        let u: Vec<DVector<f64>> = (0..n)
            .map(|i| control(model, gains, clamp, &theta[i], &x[i], &zeta[i]))
            .collect();
        // 2. Trigger: the published single pass on the predictions; the fixpoint
        //    repeats the test on the updated estimates until nobody new violates.
        let mut p_hat = p_til.clone();
        let mut sent = vec![false; n];
        let mut margin = vec![f64::INFINITY; n];
        let mut round = 0;
        loop {
            let eta = lap(&p_hat);
            let mut new = Vec::new();
            for i in 0..n {
                if sent[i] {
                    continue;
                }
                let e2 = (&p_hat[i] - &p[i]).norm_squared();
                let rhs = EPS_TRIG + LOOP.sigma * eta[i].norm_squared();
                margin[i] = margin[i].min(((e2 - rhs) / rhs).abs());
                if e2 > rhs {
                    new.push(i);
                }
            }
            for &i in &new {
                sent[i] = true;
                p_hat[i] = p[i].clone();
            }
            if new.is_empty() || cfg.trigger == TriggerMode::SinglePass {
                break;
            }
            round += 1;
            if round == 2 {
                out.extra_rounds += 1;
            }
        }
        for (ev, &s) in out.events.iter_mut().zip(&sent) {
            *ev += u64::from(s);
        }
        // Post-message estimator states.
        let x_hat: Vec<DVector<f64>> = (0..n)
            .map(|i| {
                if sent[i] {
                    x[i].clone()
                } else {
                    x_til[i].clone()
                }
            })
            .collect();
        let phi_hat: Vec<f64> = (0..n)
            .map(|i| if sent[i] { phi[i] } else { phi_til[i] })
            .collect();
        let zeta_hat: Vec<DVector<f64>> = (0..n)
            .map(|i| {
                if sent[i] {
                    zeta[i].clone()
                } else {
                    zeta_til[i].clone()
                }
            })
            .collect();
        // 3. η̂ from the post-message estimates; the true ‖η‖.
        let eta_hat_world = lap(&p_hat);
        let eta_true = lap(&p);
        let eta_norm = eta_true
            .iter()
            .map(|v| v.norm_squared())
            .sum::<f64>()
            .sqrt();
        sum_eta += eta_norm;
        out.positions
            .push(p.iter().flat_map(|v| v.iter().copied()).collect());
        out.eta_norm.push(eta_norm);
        out.sent.push(sent.clone());
        out.margins.push(margin);
        // 5. Predictions for k + 1.
        match est {
            EstimatorKind::Zoh => p_til = p_hat.clone(),
            EstimatorKind::Ole | EstimatorKind::Cle => {
                let cle = est == EstimatorKind::Cle;
                for j in 0..n {
                    let th = theta_of(model, &x_hat[j]);
                    let m = model.matrices_at(&th);
                    let u_hat = if cle {
                        control(model, gains, clamp, &th, &x_hat[j], &zeta_hat[j])
                    } else {
                        DVector::zeros(model.nu())
                    };
                    let xt = &m.a * &x_hat[j] + &m.bu * u_hat;
                    if cle {
                        let d = &eta_hat_world[j];
                        let rotated = if !frame {
                            d.clone()
                        } else {
                            match cfg.cle_heading {
                                CleHeading::Published if k == 0 => DVector::zeros(ny),
                                // The heading predicted for step k (before messages).
                                CleHeading::Published => rot(phi_til[j], d),
                                CleHeading::Estimate => rot(phi_hat[j], d),
                                other => panic!("the dense reference has no {other:?} heading"),
                            }
                        };
                        zeta_til[j] = &zeta_hat[j] + rotated;
                    }
                    phi_til[j] = phi_hat[j] + c_phi.dot(&x_hat[j]);
                    p_til[j] = world_output(model, &xt, phi_til[j]);
                    x_til[j] = xt;
                }
            }
            other => panic!("the dense reference has no {other:?} estimator"),
        }
        // 4. Plant, integrator and heading.
        for i in 0..n {
            let eta_i = if frame {
                rot(phi[i], &eta_hat_world[i])
            } else {
                eta_hat_world[i].clone()
            };
            let xn = &mats[i].a * &x[i] + &mats[i].bu * &u[i] + &mats[i].bw * &w[i];
            zeta[i] += eta_i;
            phi[i] += c_phi.dot(&x[i]);
            x[i] = xn;
        }
    }
    out.mean_eta = sum_eta / kk as f64;
    out
}

/// What a set of comparisons met.
#[derive(Debug, Default, Clone, Copy)]
struct Stats {
    runs: usize,
    borderline: usize,
    messages: u64,
    extra_rounds: usize,
    steps_outside: usize,
}

impl std::ops::AddAssign for Stats {
    fn add_assign(&mut self, o: Stats) {
        self.runs += o.runs;
        self.borderline += o.borderline;
        self.messages += o.messages;
        self.extra_rounds += o.extra_rounds;
        self.steps_outside += o.steps_outside;
    }
}

/// One comparison.
fn compare(
    what: &str,
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    est: EstimatorKind,
) -> Stats {
    let mut rec = Recorder::new(model.ny());
    let m = simulate(model, graph, gains, cfg, &LOOP, est, &mut rec)
        .unwrap_or_else(|e| panic!("{what}: simulate failed: {e}"));
    let d = dense_simulate(model, graph, gains, cfg, est);
    let kk = cfg.steps(model.ts);
    assert_eq!(rec.positions.len(), kk, "{what}");
    assert_eq!(d.positions.len(), kk, "{what}");
    // The first step whose decisions differ, if any.
    let first_diff = (0..kk).find(|&k| rec.sent[k] != d.sent[k]);
    let upto = match first_diff {
        None => kk - 1,
        Some(k) => {
            let agents: Vec<usize> = (0..graph.n())
                .filter(|&i| rec.sent[k][i] != d.sent[k][i])
                .collect();
            for &i in &agents {
                let mgn = d.margins[k][i];
                eprintln!(
                    "{what}: BORDERLINE decision at k = {k}, agent {}: library sent = {}, dense \
                     sent = {}, relative margin {mgn:.3e}; comparing steps 0..={k}",
                    i + 1,
                    rec.sent[k][i],
                    d.sent[k][i]
                );
                assert!(
                    mgn < 1e-9,
                    "{what}: decision of agent {} at k = {k} differs (library {}, dense {}) with a \
                     relative margin of {mgn:e}: not a rounding effect",
                    i + 1,
                    rec.sent[k][i],
                    d.sent[k][i]
                );
            }
            k
        }
    };
    let scale = d
        .positions
        .iter()
        .flatten()
        .fold(1.0f64, |a, v| a.max(v.abs()));
    let eta_scale = d.eta_norm.iter().fold(1e-300f64, |a, v| a.max(*v));
    let (mut worst_p, mut worst_eta) = (0.0f64, 0.0f64);
    for k in 0..=upto {
        for (a, b) in rec.positions[k].iter().zip(&d.positions[k]) {
            worst_p = worst_p.max((a - b).abs());
        }
        worst_eta = worst_eta.max((rec.eta_norm[k] - d.eta_norm[k]).abs());
    }
    assert!(
        worst_p <= 1e-12 * scale,
        "{what}: positions differ by {worst_p:e} (scale {scale:e}) within steps 0..={upto}"
    );
    assert!(
        worst_eta <= 1e-12 * eta_scale,
        "{what}: ‖η‖ differs by {worst_eta:e} (scale {eta_scale:e})"
    );
    let stats = Stats {
        runs: 1,
        borderline: usize::from(first_diff.is_some()),
        messages: m.events,
        extra_rounds: d.extra_rounds,
        steps_outside: m.steps_outside_theta,
    };
    if first_diff.is_none() {
        assert_eq!(m.events_per_agent, d.events, "{what}: events per agent");
        assert_eq!(m.steps_outside_theta, d.outside, "{what}: steps outside Θ");
        assert!(
            (m.mean_eta - d.mean_eta).abs() <= 1e-12 * d.mean_eta.abs(),
            "{what}: mean ‖η‖ {} vs {}",
            m.mean_eta,
            d.mean_eta
        );
    }
    stats
}

/// All semantics variants that apply to `graph`, compared with the reference.
fn compare_all(
    what: &str,
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    base: &SimConfig,
) -> Stats {
    let mut total = Stats::default();
    for trigger in [TriggerMode::SinglePass, TriggerMode::Fixpoint] {
        for controller in [Scheduling::Clamp, Scheduling::Extrapolate] {
            let mut variants = vec![
                (EstimatorKind::Zoh, CleHeading::Estimate),
                (EstimatorKind::Ole, CleHeading::Estimate),
            ];
            if graph.is_complete() {
                variants.push((EstimatorKind::Cle, CleHeading::Published));
                variants.push((EstimatorKind::Cle, CleHeading::Estimate));
            }
            for (est, heading) in variants {
                let mut cfg = base.clone();
                cfg.trigger = trigger;
                cfg.controller = controller;
                cfg.cle_heading = heading;
                let name =
                    format!("{what}, {est}, {trigger:?}, {controller:?}, heading {heading:?}");
                total += compare(&name, model, graph, gains, &cfg, est);
            }
        }
    }
    total
}

/// 300 steps of the unicycle on `graph`: references on a circle (the paper's for
/// N = 3), non-zero headings and states, agent 2 starting with v_t = 1.5 outside
/// Θ = [−1, 1], and the paper's pulse on agent 1 moved to t ∈ [1, 1.5] s.
fn unicycle_config(model: &LpvModel, n: usize) -> SimConfig {
    let mut cfg = SimConfig::new(n, model, 2.99);
    assert_eq!(cfg.steps(model.ts), 300);
    cfg.references = if n == 3 {
        common::PAPER_REFERENCES
            .iter()
            .map(|r| r.to_vec())
            .collect()
    } else {
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                vec![0.5 * a.cos(), 0.5 * a.sin()]
            })
            .collect()
    };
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
            from: 1.0,
            to: 1.5,
        },
        Disturbance {
            agent: n - 1,
            channel: 3,
            value: 2.0,
            from: 2.0,
            to: 2.2,
        },
    ];
    cfg
}

/// Gains synthesized for `graph`; if the synthesis fails (not what this file
/// tests), the paper's gains, which are fine for a 3 s run on these small graphs.
fn synthesized(model: &LpvModel, graph: &Graph) -> Gains {
    match synthesize(model, graph, &Design::default()) {
        Ok(s) => s.gains,
        Err(e) => {
            eprintln!(
                "NOTE: synthesis on {:?} ({} agents) failed ({e}); using the paper's gains",
                graph.kind(),
                graph.n()
            );
            paper_synthesis().gains.clone()
        }
    }
}

fn report(what: &str, t: &Stats) {
    eprintln!(
        "{what}: {} runs compared over 300 steps each, {} messages, {} steps with a second \
         fixpoint round, {} steps with θ outside Θ, {} borderline decision(s)",
        t.runs, t.messages, t.extra_rounds, t.steps_outside, t.borderline
    );
}

#[test]
fn dense_reference_unicycle_complete_graphs() {
    let model = paper_model();
    let paper = &paper_synthesis().gains;
    let five = Graph::complete(5).unwrap();
    let unequal = Graph::from_weighted_edges(
        4,
        &[
            (0, 1, 1.0),
            (0, 2, 0.5),
            (0, 3, 0.8),
            (1, 2, 1.2),
            (1, 3, 0.7),
            (2, 3, 1.0),
        ],
    )
    .unwrap();
    assert!(unequal.is_complete() && unequal.uniform_complete_weight().is_none());
    let cases: Vec<(&str, Graph, Gains)> = vec![
        (
            "complete 3 (paper gains)",
            Graph::complete(3).unwrap(),
            paper.clone(),
        ),
        ("complete 5", five.clone(), synthesized(&model, &five)),
        (
            "complete 5, weight 3/5 (paper gains)",
            five.clone().scaled(3.0 / 5.0).unwrap(),
            paper.clone(),
        ),
        (
            "complete 4, unequal weights",
            unequal.clone(),
            synthesized(&model, &unequal),
        ),
    ];
    let mut total = Stats::default();
    for (what, graph, gains) in &cases {
        let cfg = unicycle_config(&model, graph.n());
        let t = compare_all(what, &model, graph, gains, &cfg);
        report(what, &t);
        total += t;
    }
    assert_eq!(total.runs, 4 * 2 * 2 * 4);
    assert!(total.extra_rounds > 0, "no fixpoint retest sent anything");
    assert!(
        total.steps_outside > 0,
        "θ never left Θ: clamp = extrapolate"
    );
}

#[test]
fn dense_reference_unicycle_rings() {
    let model = paper_model();
    let mut total = Stats::default();
    for n in [4, 6] {
        let graph = Graph::ring(n).unwrap();
        let gains = synthesized(&model, &graph);
        let cfg = unicycle_config(&model, n);
        let what = format!("ring {n}");
        let t = compare_all(&what, &model, &graph, &gains, &cfg);
        report(&what, &t);
        total += t;
    }
    assert_eq!(total.runs, 2 * 2 * 2 * 2);
    assert!(total.extra_rounds > 0, "no fixpoint retest sent anything");
}

/// The frame-less plain agent (ny = 1, B_u independent of θ) with fixed gains,
/// starting with velocities outside Θ: no rotation, the ny = 1 code path.
#[test]
fn dense_reference_plain_agent() {
    let model = simple_agent();
    let gains = simple_gains(&model);
    let mut total = Stats::default();
    for graph in [Graph::complete(4).unwrap(), Graph::ring(5).unwrap()] {
        let n = graph.n();
        let mut cfg = SimConfig::new(n, &model, 29.9);
        assert_eq!(cfg.steps(model.ts), 300);
        cfg.references = (0..n).map(|i| vec![i as f64 - 1.0]).collect();
        cfg.initial_state = (0..n)
            .map(|i| vec![0.3 * i as f64, if i % 2 == 0 { 1.4 } else { -0.3 }])
            .collect();
        cfg.disturbances = vec![Disturbance {
            agent: 1,
            channel: 0,
            value: 2.0,
            from: 10.0,
            to: 15.0,
        }];
        let what = format!("plain agent, {:?} {n}", graph.kind());
        let t = compare_all(&what, &model, &graph, &gains, &cfg);
        report(&what, &t);
        total += t;
    }
    assert_eq!(total.runs, 2 * 2 * 4 + 2 * 2 * 2);
    assert!(total.steps_outside > 0);
}
