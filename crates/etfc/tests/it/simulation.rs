//! Integration tests of the event-triggered simulation (paper §III, docs/method.md §3, §5–§7):
//! the trigger invariant of the fixpoint mode, the CLE's integrator estimate, the
//! limit of a trigger that always fires (against a time-triggered loop written
//! here), the paper's table, determinism, the gains file, and set-up errors.

use crate::common::*;
use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::gains::Gains;
use etfc::graph::Graph;
use etfc::metrics::{Metrics, Observer, Recorder, StepView};
use etfc::model::{LpvModel, Scheduling};
use etfc::ops::simulate_one;
use etfc::simulation::{simulate, Disturbance, LoopParameters, SimConfig};
use etfc::synthesis::synthesize;
use etfc::trigger::{TriggerMode, EPS_TRIG};
use etfc::Error;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

// ---------------------------------------------------------------------------
// a. The fixpoint trigger keeps e'e ≤ σ·η̂'η̂ + ε for the η̂ actually used
// ---------------------------------------------------------------------------

/// Checks the trigger invariant and the consistency of the step view at every step.
struct InvariantObserver {
    sigma: f64,
    laplacian: DMatrix<f64>,
    references: Vec<f64>,
    ny: usize,
    /// Only without a rotating frame is η̂ = L(r − p̂) in the world frame (the
    /// invariant itself is frame-independent: rotations keep norms).
    frameless: bool,
    steps: usize,
    messages: usize,
    worst: f64,
    failures: Vec<String>,
    /// Agent-steps skipped because the run was diverging (σ·λN² ≥ 1 only).
    non_finite: usize,
}

impl InvariantObserver {
    fn new(sigma: f64, graph: &Graph, cfg: &SimConfig, ny: usize, frameless: bool) -> Self {
        InvariantObserver {
            sigma,
            laplacian: graph.laplacian(),
            references: cfg.references.concat(),
            ny,
            frameless,
            steps: 0,
            messages: 0,
            worst: f64::NEG_INFINITY,
            failures: Vec::new(),
            non_finite: 0,
        }
    }
}

impl Observer for InvariantObserver {
    fn step(&mut self, v: &StepView<'_>) {
        self.steps += 1;
        let n = v.sent.len();
        let ny = self.ny;
        for i in 0..n {
            let (e2, h2) = (v.error_sq[i], v.eta_hat_sq[i]);
            if !(e2.is_finite() && h2.is_finite()) {
                self.non_finite += 1;
                continue;
            }
            let rhs = self.sigma * h2 + EPS_TRIG;
            // 1e−12 relative slack for the rounding of the two sums.
            let slack = 1e-12 * (e2.abs() + rhs.abs());
            self.worst = self.worst.max(e2 - rhs);
            if e2 > rhs + slack {
                self.failures.push(format!(
                    "k = {}, agent {i}: e'e = {e2:e} > σ·η̂'η̂ + ε = {rhs:e}",
                    v.k
                ));
            }
            if v.sent[i] {
                self.messages += 1;
                if e2 != 0.0 {
                    self.failures
                        .push(format!("k = {}, agent {i} sent but e'e = {e2:e}", v.k));
                }
            }
            // error_sq is ‖p̂ − p‖² of the estimates and positions shown.
            let s = i * ny..(i + 1) * ny;
            let e2_here: f64 = v.estimates[s.clone()]
                .iter()
                .zip(&v.positions[s.clone()])
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            if (e2_here - e2).abs() > 1e-12 * (1.0 + e2) {
                self.failures
                    .push(format!("k = {}: error_sq {e2} vs {e2_here}", v.k));
            }
        }
        if self.frameless && self.non_finite == 0 {
            // η̂ = L(r − p̂), computed densely.
            let d = DMatrix::from_fn(n, ny, |i, q| {
                self.references[i * ny + q] - v.estimates[i * ny + q]
            });
            let eta = &self.laplacian * d;
            for i in 0..n {
                let h2: f64 = eta.row(i).iter().map(|x| x * x).sum();
                if (h2 - v.eta_hat_sq[i]).abs() > 1e-10 * (1.0 + h2) {
                    let big = v
                        .estimates
                        .iter()
                        .chain(v.positions)
                        .fold(0.0f64, |m, x| m.max(x.abs()));
                    self.failures.push(format!(
                        "k = {}, agent {i}: η̂'η̂ {} vs {h2}, max |p|, |p̂| = {big:e}",
                        v.k, v.eta_hat_sq[i]
                    ));
                }
            }
        }
    }
}

/// A connected graph from a random spanning tree (`parents[i − 1] < i`) plus extra edges.
fn random_graph(n: usize, parents: &[usize], extra: &[(usize, usize)]) -> Graph {
    let mut edges: Vec<(usize, usize)> = (1..n).map(|i| (parents[i - 1] % i, i)).collect();
    for &(a, b) in extra {
        let (a, b) = (a % n, b % n);
        if a == b {
            continue;
        }
        let (a, b) = (a.min(b), a.max(b));
        if !edges.iter().any(|&(x, y)| (x.min(y), x.max(y)) == (a, b)) {
            edges.push((a, b));
        }
    }
    Graph::from_edges(n, &edges).expect("a spanning tree is connected")
}

/// Runs `est` and checks the invariant at every step. With `may_diverge` (σ·λN² ≥ 1)
/// a diverging run is accepted and the invariant checked on its finite steps: then
/// the estimation error can inflate its own η̂ (gain λ ≥ 1/√σ) faster than the
/// trigger threshold grows, no agent sends, and no gains can help (docs/method.md §4).
fn check_invariant(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
    est: EstimatorKind,
    may_diverge: bool,
) -> Result<(), TestCaseError> {
    let mut obs = InvariantObserver::new(lp.sigma, graph, cfg, model.ny(), !model.has_frame());
    match simulate(model, graph, gains, cfg, lp, est, &mut obs) {
        Ok(m) => {
            prop_assert_eq!(obs.steps, m.steps);
            prop_assert_eq!(obs.messages as u64, m.events);
            prop_assert_eq!(obs.non_finite, 0);
        }
        Err(Error::Diverged(msg)) if may_diverge => {
            prop_assert!(obs.steps > 1, "{}", msg);
        }
        Err(e) => return Err(TestCaseError::fail(format!("{est}: {e}"))),
    }
    prop_assert!(
        obs.failures.is_empty(),
        "{}: {} failures, first: {:?}",
        est,
        obs.failures.len(),
        obs.failures.first()
    );
    Ok(())
}

proptest! {
    // 16 cases by default (PROPTEST_CASES=n for a deeper run); no regression files
    // next to the sources: a failure prints its minimal input.
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(16),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn fixpoint_trigger_invariant_holds(
        n in 3usize..=8,
        parents in prop::collection::vec(0usize..1000, 7),
        extra in prop::collection::vec((0usize..8, 0usize..8), 0..8),
        log_sigma in -4.0f64..-1.0,
        x0 in prop::collection::vec(-1.0f64..1.0, 16),
        refs in prop::collection::vec(-2.0f64..2.0, 8),
        dist_agent in 0usize..8,
        dist_value in -5.0f64..5.0,
        complete in proptest::bool::weighted(0.25),
    ) {
        let model = simple_agent();
        let gains = simple_gains(&model);
        let graph = if complete { Graph::complete(n).unwrap() } else { random_graph(n, &parents, &extra) };
        let sigma = 10f64.powf(log_sigma);
        // 51 steps: long enough for many trigger decisions; short enough that the
        // fixed gains (not designed for this σ) cannot diverge.
        let mut cfg = SimConfig::new(n, &model, 5.0);
        let lp = LoopParameters::with_sigma(sigma);
        assert_eq!(cfg.trigger, TriggerMode::Fixpoint, "the default is the clean semantics");
        cfg.initial_state = (0..n).map(|i| vec![x0[2 * i], x0[2 * i + 1]]).collect();
        cfg.references = (0..n).map(|i| vec![refs[i]]).collect();
        cfg.disturbances = vec![Disturbance {
            agent: dist_agent % n,
            channel: 0,
            value: dist_value,
            from: 2.0,
            to: 3.0,
        }];
        for est in EstimatorKind::ALL {
            if est == EstimatorKind::Cle && !graph.is_complete() {
                continue;
            }
            let (_, lambda_n) = graph.lambda2_lambda_n().unwrap();
            check_invariant(&model, &graph, &gains, &cfg, &lp, est, sigma * lambda_n * lambda_n >= 1.0)?;
        }
    }
}

#[test]
fn fixpoint_trigger_invariant_paper_scenario() {
    // The unicycle with its rotating frame and the synthesized gains.
    let model = paper_model();
    let graph = paper_graph();
    let mut cfg = paper_sim_config(&model);
    cfg.trigger = TriggerMode::Fixpoint;
    cfg.cle_heading = CleHeading::Estimate;
    for est in EstimatorKind::ALL {
        check_invariant(
            &model,
            &graph,
            &paper_synthesis().gains,
            &cfg,
            &LoopParameters::default(),
            est,
            false,
        )
        .unwrap();
    }
    // The published single pass tests the predictions only, so an agent whose η̂
    // shrinks through another agent's message in the same step is not re-tested:
    // the invariant is not guaranteed, and this observer does see the difference
    // (in the paper scenario with ZOH, at a few steps around the disturbance).
    let cfg = paper_sim_config(&model);
    assert_eq!(cfg.trigger, TriggerMode::SinglePass);
    let lp = LoopParameters::default();
    let mut obs = InvariantObserver::new(lp.sigma, &graph, &cfg, 2, false);
    simulate(
        &model,
        &graph,
        &paper_synthesis().gains,
        &cfg,
        &lp,
        EstimatorKind::Zoh,
        &mut obs,
    )
    .unwrap();
    assert!(
        !obs.failures.is_empty(),
        "single pass kept the invariant: worst {:e}",
        obs.worst
    );
}

// ---------------------------------------------------------------------------
// b. CLE (heading estimate): the shared ζ̂ equals the true ζ at every step
// ---------------------------------------------------------------------------

#[derive(Default)]
struct ZetaObserver {
    worst: f64,
    max_zeta: f64,
    steps: usize,
    /// Steps on which some estimate was wrong without a message (e'e > 0 after the trigger).
    steps_with_estimate_error: usize,
}

impl Observer for ZetaObserver {
    fn step(&mut self, v: &StepView<'_>) {
        self.steps += 1;
        if v.error_sq.iter().any(|&e| e > 0.0) {
            self.steps_with_estimate_error += 1;
        }
        for (a, b) in v.zeta_hat.iter().zip(v.zeta) {
            self.worst = self.worst.max((a - b).abs() / (1.0 + b.abs()));
            self.max_zeta = self.max_zeta.max(b.abs());
        }
    }
}

/// The CLE's prediction of ζ^j is ζ̂^j + R(φ̄^j) Σ_l L_jl (r^l − p̂^l): the very
/// formation error agent j integrates, but rotated with the heading the CLE
/// *estimates*. The true update rotates with the true heading R(φ^j), which the
/// estimate only knows at messages, so with a rotating frame ζ̂ and ζ part
/// between messages. Without a frame (R ≡ I) the update is the same sum and ζ̂ = ζ
/// must hold at every step, whatever the trigger does.
#[test]
fn cle_zeta_estimate_is_exact_without_frame() {
    // The paper scenario plus a small, long disturbance whose prediction errors stay
    // below the trigger level, so that the CLE runs on wrong states between messages
    // (without it, its closed-loop prediction is exact and nothing is tested).
    let setup = |model: &LpvModel, trigger| {
        let mut cfg = paper_sim_config(model);
        cfg.trigger = trigger;
        cfg.cle_heading = CleHeading::Estimate;
        cfg.disturbances.push(Disturbance {
            agent: 1,
            channel: 1,
            value: 0.05,
            from: 1.0,
            to: 7.0,
        });
        cfg
    };
    let graph = paper_graph();
    // The LMI does not involve the frame: the paper's gains fit the frame-less model.
    let gains = &paper_synthesis().gains;
    let model = frameless_unicycle();
    for trigger in [TriggerMode::SinglePass, TriggerMode::Fixpoint] {
        let cfg = setup(&model, trigger);
        let mut obs = ZetaObserver::default();
        let m = simulate(
            &model,
            &graph,
            gains,
            &cfg,
            &LoopParameters::default(),
            EstimatorKind::Cle,
            &mut obs,
        )
        .unwrap();
        assert_eq!(obs.steps, 1001);
        assert!(
            m.events > 0 && m.events < 3 * 1001,
            "{trigger:?}: {} events",
            m.events
        );
        assert!(
            obs.steps_with_estimate_error > 100,
            "{trigger:?}: {}",
            obs.steps_with_estimate_error
        );
        assert!(obs.max_zeta > 1e-2, "ζ stays trivial: {}", obs.max_zeta);
        assert!(
            obs.worst <= 1e-12,
            "{trigger:?}: max |ζ̂ − ζ| / (1 + |ζ|) = {:e}",
            obs.worst
        );
    }
    // With the frame, the same run does not keep ζ̂ = ζ (the reason for the frame-less model).
    let model = paper_model();
    let mut obs = ZetaObserver::default();
    let cfg = setup(&model, TriggerMode::Fixpoint);
    simulate(
        &model,
        &graph,
        gains,
        &cfg,
        &LoopParameters::default(),
        EstimatorKind::Cle,
        &mut obs,
    )
    .unwrap();
    assert!(obs.steps_with_estimate_error > 100);
    assert!(obs.worst > 1e-9, "with a frame: {:e}", obs.worst);
}

// ---------------------------------------------------------------------------
// c. A trigger that fires at every step reproduces the time-triggered loop
// ---------------------------------------------------------------------------

/// Alternating pulses, one per step and agent, on `channels` (k = 0 … K−2), so
/// that every prediction is wrong at every step k ≥ 1.
fn persistent_disturbances(
    n: usize,
    ts: f64,
    steps: usize,
    channels: &[usize],
    amp: f64,
) -> Vec<Disturbance> {
    let mut d = Vec::new();
    for k in 0..steps - 1 {
        for i in 0..n {
            for (c, &ch) in channels.iter().enumerate() {
                let sign = if (k + i + c) % 2 == 0 { 1.0 } else { -1.0 };
                d.push(Disturbance {
                    agent: i,
                    channel: ch,
                    value: sign * amp * (1.0 + 0.3 * i as f64 + 0.1 * c as f64),
                    from: k as f64 * ts,
                    to: k as f64 * ts,
                });
            }
        }
    }
    d
}

/// The rotation `R(φ) = [[cos, sin], [−sin, cos]]` on consecutive pairs.
fn rot(phi: f64, v: &DVector<f64>) -> DVector<f64> {
    let (s, c) = phi.sin_cos();
    let mut out = v.clone();
    for j in (0..v.len()).step_by(2) {
        out[j] = c * v[j] + s * v[j + 1];
        out[j + 1] = -s * v[j] + c * v[j + 1];
    }
    out
}

/// The time-triggered closed loop, written plainly: dense L, η = L(r − p) with the
/// true outputs, no estimates. Returns the world positions of every step.
fn time_triggered(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
) -> (Vec<Vec<f64>>, f64) {
    let n = graph.n();
    let (ny, nw) = (model.ny(), model.nw());
    let l = graph.laplacian();
    let kk = cfg.steps(model.ts);
    let mut x: Vec<DVector<f64>> = cfg
        .initial_state
        .iter()
        .map(|r| DVector::from_column_slice(r))
        .collect();
    let mut zeta = vec![DVector::<f64>::zeros(ny); n];
    let mut phi: Vec<f64> = if model.has_frame() {
        cfg.initial_heading.clone()
    } else {
        vec![0.0; n]
    };
    let r: Vec<DVector<f64>> = cfg
        .references
        .iter()
        .map(|r| DVector::from_column_slice(r))
        .collect();
    let mut out = Vec::new();
    let mut sum_eta = 0.0;
    for k in 0..kk {
        let mut w = vec![DVector::<f64>::zeros(nw); n];
        for d in &cfg.disturbances {
            let t = k as f64 * model.ts;
            if t >= d.from - 1e-9 && t <= d.to + 1e-9 {
                w[d.agent][d.channel] += d.value;
            }
        }
        let theta: Vec<Vec<f64>> = x
            .iter()
            .map(|xi| (&model.c_theta * xi).iter().copied().collect())
            .collect();
        let mats: Vec<_> = theta.iter().map(|th| model.matrices_at(th)).collect();
        let p: Vec<DVector<f64>> = (0..n)
            .map(|i| {
                let y = &mats[i].cy * &x[i];
                if model.has_frame() {
                    rot(-phi[i], &y)
                } else {
                    y
                }
            })
            .collect();
        out.push(p.iter().flat_map(|v| v.iter().copied()).collect());
        let mut eta_sq = 0.0;
        let mut eta = Vec::new();
        for i in 0..n {
            let mut e = DVector::<f64>::zeros(ny);
            for j in 0..n {
                e += (&r[j] - &p[j]) * l[(i, j)];
            }
            eta_sq += e.norm_squared();
            eta.push(if model.has_frame() {
                rot(phi[i], &e)
            } else {
                e
            });
        }
        sum_eta += eta_sq.sqrt();
        for i in 0..n {
            let alpha = model.convex_coordinates(&theta[i], cfg.controller == Scheduling::Clamp);
            let mut u = DVector::<f64>::zeros(model.nu());
            for (a, g) in alpha.iter().zip(&gains.vertices) {
                u += (&g.fx * &x[i] + &g.fzeta * &zeta[i]) * *a;
            }
            let dphi = model.heading_rate.as_ref().map_or(0.0, |c| c.dot(&x[i]));
            let xn = &mats[i].a * &x[i] + &mats[i].bu * u + &mats[i].bw * &w[i];
            zeta[i] += &eta[i];
            phi[i] += dphi;
            x[i] = xn;
        }
    }
    (out, sum_eta / kk as f64)
}

fn assert_always_sending_matches_time_triggered(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
    what: &str,
) {
    let n = graph.n();
    let kk = cfg.steps(model.ts);
    let (tt, tt_mean) = time_triggered(model, graph, gains, cfg);
    let scale = tt.iter().flatten().fold(1.0f64, |m, v| m.max(v.abs()));
    for est in EstimatorKind::ALL {
        if est == EstimatorKind::Cle && !graph.is_complete() {
            continue;
        }
        let mut rec = Recorder::new(model.ny());
        let m = simulate(model, graph, gains, cfg, lp, est, &mut rec).unwrap();
        // Step 0: the predictions are the (shared) truth, nobody sends; from then on
        // every prediction is off by more than √ε_trig, and σ·η̂'η̂ is negligible.
        assert_eq!(rec.messages[0], 0, "{what}, {est}: step 0");
        assert!(
            rec.sent[1..].iter().all(|s| s.iter().all(|&b| b)),
            "{what}, {est}: someone skipped a step"
        );
        assert_eq!(m.events, (n * (kk - 1)) as u64, "{what}, {est}");
        assert_eq!(rec.positions.len(), tt.len());
        let mut worst = 0.0f64;
        for (a, b) in rec.positions.iter().zip(&tt) {
            for (x, y) in a.iter().zip(b) {
                worst = worst.max((x - y).abs());
            }
        }
        assert!(
            worst <= 1e-12 * scale,
            "{what}, {est}: max |Δp| = {worst:e} (scale {scale})"
        );
        assert!(
            (m.mean_eta - tt_mean).abs() <= 1e-12 * tt_mean,
            "{what}, {est}: mean ‖η‖"
        );
    }
}

#[test]
fn always_sending_equals_time_triggered_plain_agent() {
    let model = simple_agent();
    let gains = simple_gains(&model);
    for graph in [Graph::complete(4).unwrap(), Graph::ring(5).unwrap()] {
        let n = graph.n();
        let mut cfg = SimConfig::new(n, &model, 20.0);
        let lp = LoopParameters::with_sigma(1e-12);
        cfg.controller = Scheduling::Clamp;
        cfg.initial_state = (0..n)
            .map(|i| vec![0.4 * i as f64 - 0.5, 0.3 - 0.2 * i as f64])
            .collect();
        cfg.references = (0..n).map(|i| vec![(i as f64).sin() * 2.0]).collect();
        let kk = cfg.steps(model.ts);
        cfg.disturbances = persistent_disturbances(n, model.ts, kk, &[0], 2.0);
        for trigger in [TriggerMode::SinglePass, TriggerMode::Fixpoint] {
            cfg.trigger = trigger;
            let what = format!("{:?}, {trigger:?}", graph.kind());
            assert_always_sending_matches_time_triggered(&model, &graph, &gains, &cfg, &lp, &what);
        }
    }
}

#[test]
fn always_sending_equals_time_triggered_unicycle_with_frame() {
    let model = paper_model();
    let graph = paper_graph();
    let mut cfg = paper_sim_config(&model);
    cfg.t_final = 2.0;
    cfg.initial_heading = vec![0.3, -1.0, 2.0];
    cfg.initial_state = vec![
        vec![0.1, 0.0, 0.2, 0.1],
        vec![0.0, -0.3, 0.0, -0.2],
        vec![0.2, 0.2, -0.1, 0.3],
    ];
    let kk = cfg.steps(model.ts);
    cfg.disturbances = persistent_disturbances(3, model.ts, kk, &[0, 1], 0.05);
    for controller in [Scheduling::Extrapolate, Scheduling::Clamp] {
        cfg.controller = controller;
        let what = format!("unicycle, {controller:?}");
        assert_always_sending_matches_time_triggered(
            &model,
            &graph,
            &paper_synthesis().gains,
            &cfg,
            &LoopParameters::with_sigma(1e-12),
            &what,
        );
    }
}

// ---------------------------------------------------------------------------
// d. The paper's table (docs/method.md §7)
// ---------------------------------------------------------------------------

#[test]
fn paper_table_is_reproduced() {
    let sc = paper_scenario();
    assert_eq!(sc.sim.steps(sc.model.ts), 1001);
    for (est, (eta_paper, events_paper)) in EstimatorKind::ALL.iter().zip(paper_table()) {
        let m = simulate_one(&sc, &paper_synthesis().gains, *est, &mut ()).unwrap();
        eprintln!(
            "{est}: mean ‖η‖ {:.4} (paper {eta_paper}), events {} (paper {events_paper})",
            m.mean_eta, m.events
        );
        assert_eq!((m.agents, m.steps), (3, 1001));
        assert!(
            (m.mean_eta - eta_paper).abs() <= 0.05 * eta_paper,
            "{est}: mean ‖η‖ {} vs paper {eta_paper}",
            m.mean_eta
        );
        let ev = m.events as f64;
        assert!(
            (ev - events_paper as f64).abs() <= 0.10 * events_paper as f64,
            "{est}: {} events vs paper {events_paper}",
            m.events
        );
        assert_eq!(m.events_per_agent.iter().sum::<u64>(), m.events);
        assert!((m.rate - ev / 3003.0).abs() < 1e-15);
    }
}

// ---------------------------------------------------------------------------
// e. Determinism
// ---------------------------------------------------------------------------

fn without_wall(mut m: Metrics) -> Metrics {
    m.wall_seconds = 0.0;
    m
}

fn bits(m: &DMatrix<f64>) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn runs_and_syntheses_are_deterministic() {
    let sc = paper_scenario();
    let gains = &paper_synthesis().gains;
    for est in EstimatorKind::ALL {
        let (mut r1, mut r2) = (Recorder::new(2), Recorder::new(2));
        let m1 = simulate_one(&sc, gains, est, &mut r1).unwrap();
        let m2 = simulate_one(&sc, gains, est, &mut r2).unwrap();
        assert_eq!(m1.mean_eta.to_bits(), m2.mean_eta.to_bits());
        assert_eq!(m1.l2_ratio.to_bits(), m2.l2_ratio.to_bits());
        assert_eq!(without_wall(m1), without_wall(m2), "{est}");
        assert_eq!(r1, r2, "{est}: recorders differ");
        let pos_bits = |r: &Recorder| -> Vec<u64> {
            r.positions.iter().flatten().map(|v| v.to_bits()).collect()
        };
        assert_eq!(pos_bits(&r1), pos_bits(&r2));
        assert_eq!(r1.t.len(), 1001);
    }
    let s1 = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let s2 = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    assert_eq!(s1.gamma.to_bits(), s2.gamma.to_bits());
    for (a, b) in s1.gains.vertices.iter().zip(&s2.gains.vertices) {
        assert_eq!(bits(&a.fx), bits(&b.fx));
        assert_eq!(bits(&a.fzeta), bits(&b.fzeta));
    }
    assert_eq!(s1.certificate, s2.certificate);
    // ... and the same as the shared one computed earlier in this process.
    assert_eq!(s1.gains, paper_synthesis().gains);
}

// ---------------------------------------------------------------------------
// f. The gains file
// ---------------------------------------------------------------------------

#[test]
fn gains_file_round_trips_bit_for_bit() {
    let sc = paper_scenario();
    let s = paper_synthesis();
    let text = s.gains.to_json(
        Some(&s.certificate),
        Some(serde_json::json!({"objective": "centered"})),
    );
    let (back, cert) = Gains::from_json(&text).unwrap();
    for (a, b) in back.vertices.iter().zip(&s.gains.vertices) {
        assert_eq!(a.theta, b.theta);
        assert_eq!(bits(&a.fx), bits(&b.fx), "Fx changed in the round trip");
        assert_eq!(
            bits(&a.fzeta),
            bits(&b.fzeta),
            "Fzeta changed in the round trip"
        );
    }
    assert_eq!(back.gamma.to_bits(), s.gains.gamma.to_bits());
    assert_eq!(back.sigma.to_bits(), s.gains.sigma.to_bits());
    assert_eq!(cert.as_ref(), Some(&s.certificate));
    for est in EstimatorKind::ALL {
        let m1 = simulate_one(&sc, &s.gains, est, &mut ()).unwrap();
        let m2 = simulate_one(&sc, &back, est, &mut ()).unwrap();
        assert_eq!(m1.mean_eta.to_bits(), m2.mean_eta.to_bits(), "{est}");
        assert_eq!(without_wall(m1), without_wall(m2), "{est}");
    }
    // A minimal file from another tool (no certificate, no γ/σ) is accepted.
    let minimal = r#"{"vertices": [
        {"theta": [-1.0], "Fx": [[-1, 0, -2, 0], [0, -1, 0, -2]], "Fzeta": [[0.1, 0], [0, 0.1]]},
        {"theta": [1.0],  "Fx": [[-1, 0, -2, 0], [0, -1, 0, -2]], "Fzeta": [[0.1, 0], [0, 0.1]]}]}"#;
    let (g, c) = Gains::from_json(minimal).unwrap();
    assert!(c.is_none() && g.gamma.is_nan() && g.sigma.is_nan());
    assert_eq!(g.vertices[1].fx[(1, 3)], -2.0);
    g.validate_for(&sc.model).unwrap();
}

fn gains_err(r: etfc::Result<impl std::fmt::Debug>) -> String {
    match r {
        Err(e @ Error::Gains(_)) => {
            assert!(e.is_input_error());
            e.to_string()
        }
        other => panic!("expected Error::Gains, got {other:?}"),
    }
}

#[test]
fn malformed_gains_files_are_named() {
    let e = gains_err(Gains::from_json("this is not json"));
    assert_contains(&e, "not a gains file");
    assert_contains(&e, "line 1");
    let e = gains_err(Gains::from_json(
        r#"{"vertices": [{"theta": [-1.0], "Fx": [[1]]}]}"#,
    ));
    assert_contains(&e, "Fzeta");
    let e = gains_err(Gains::from_json(
        r#"{"vertices": [{"theta": [-1.0], "Fx": "x", "Fzeta": [[1]]}]}"#,
    ));
    assert_contains(&e, "not a gains file");
    // Sizes that do not fit the model: caught when simulating, naming vertex and matrix.
    let model = paper_model();
    let text = r#"{"vertices": [
        {"theta": [-1.0], "Fx": [[-1, 0, -2, 0], [0, -1, 0, -2]], "Fzeta": [[0.1, 0], [0, 0.1]]},
        {"theta": [1.0],  "Fx": [[-1, 0, -2], [0, -1, 0]], "Fzeta": [[0.1, 0], [0, 0.1]]}]}"#;
    let (g, _) = Gains::from_json(text).unwrap();
    let cfg = paper_sim_config(&model);
    let e = gains_err(simulate(
        &model,
        &paper_graph(),
        &g,
        &cfg,
        &LoopParameters::default(),
        EstimatorKind::Zoh,
        &mut (),
    ));
    assert_contains(&e, "vertex 2: Fx is 2×3");
    // One vertex only.
    let text = r#"{"vertices": [
        {"theta": [-1.0], "Fx": [[-1, 0, -2, 0], [0, -1, 0, -2]], "Fzeta": [[0.1, 0], [0, 0.1]]}]}"#;
    let (g, _) = Gains::from_json(text).unwrap();
    let e = gains_err(simulate(
        &model,
        &paper_graph(),
        &g,
        &cfg,
        &LoopParameters::default(),
        EstimatorKind::Zoh,
        &mut (),
    ));
    assert_contains(&e, "1 vertices in the gains, but the model has 2");
    // Ragged rows.
    let text = r#"{"vertices": [{"theta": [-1.0], "Fx": [[1, 2], [3]], "Fzeta": [[1], [2]]}]}"#;
    assert_contains(
        &gains_err(Gains::from_json(text)),
        "vertex 1 Fx: row 2 has 1 entries",
    );
}

// ---------------------------------------------------------------------------
// g. Set-up errors
// ---------------------------------------------------------------------------

fn sim_err(model: &LpvModel, graph: &Graph, cfg: &SimConfig, est: EstimatorKind) -> String {
    sim_err_at(model, graph, cfg, &LoopParameters::default(), est)
}

fn sim_err_at(
    model: &LpvModel,
    graph: &Graph,
    cfg: &SimConfig,
    lp: &LoopParameters,
    est: EstimatorKind,
) -> String {
    let gains = simple_gains(model);
    match simulate(model, graph, &gains, cfg, lp, est, &mut ()) {
        Err(e @ Error::Simulation(_)) => {
            assert!(e.is_input_error());
            e.to_string()
        }
        other => panic!("expected Error::Simulation, got {other:?}"),
    }
}

/// Every field of the loop parameters is checked by every run, with the error
/// of the design's check (one place): `Error::Design` naming the field, bad
/// input, never a panic or a silent run.
#[test]
fn bad_loop_parameters_are_rejected_by_every_run() {
    use etfc::agent::Agent;
    use etfc::faults::Faults;
    use etfc::simulation::simulate_agents;
    use etfc::synthesis::Design;
    let model = simple_agent();
    let ring = Graph::ring(4).unwrap();
    let gains = simple_gains(&model);
    let cfg = SimConfig::new(4, &model, 1.0);
    let faulty = SimConfig {
        faults: Faults {
            drop: 0.1,
            ..Faults::default()
        },
        ..cfg.clone()
    };
    let ok = LoopParameters::default();
    let bad: Vec<(LoopParameters, &str)> = vec![
        (LoopParameters { sigma: 0.0, ..ok }, "sigma"),
        (LoopParameters { sigma: -1e-3, ..ok }, "sigma"),
        (
            LoopParameters {
                sigma: f64::NAN,
                ..ok
            },
            "sigma",
        ),
        (
            LoopParameters {
                sigma: f64::INFINITY,
                ..ok
            },
            "sigma",
        ),
        (
            LoopParameters {
                alpha_z: f64::NAN,
                ..ok
            },
            "alpha_z",
        ),
        (LoopParameters { alpha_z: 1.0, ..ok }, "alpha_z"),
        (
            LoopParameters {
                alpha_z: -1.5,
                ..ok
            },
            "alpha_z",
        ),
        (LoopParameters { beta_z: 0.0, ..ok }, "beta_z"),
        (
            LoopParameters {
                beta_z: f64::NAN,
                ..ok
            },
            "beta_z",
        ),
        (
            LoopParameters {
                beta_z: f64::NEG_INFINITY,
                ..ok
            },
            "beta_z",
        ),
    ];
    let named = |what: &str, r: std::result::Result<(), Error>, field: &str| -> String {
        match r {
            Err(e @ Error::Design { name, .. }) => {
                assert_eq!(name, field, "{what}: {e}");
                assert!(e.is_input_error(), "{what}: {e}");
                e.to_string()
            }
            other => panic!("{what}: expected Error::Design naming `{field}`, got {other:?}"),
        }
    };
    assert!(ok.validate().is_ok());
    for (lp, field) in bad {
        let what = format!("{lp:?}");
        let own = named(&what, lp.validate(), field);
        let design = Design {
            sigma: lp.sigma,
            alpha_z: lp.alpha_z,
            beta_z: lp.beta_z,
            include_disturbance: lp.include_disturbance,
            ..Design::default()
        };
        assert_eq!(named(&what, design.validate(), field), own, "one message");
        for est in [EstimatorKind::Zoh, EstimatorKind::Ole] {
            for c in [&cfg, &faulty] {
                let r = simulate(&model, &ring, &gains, c, &lp, est, &mut ()).map(|_| ());
                assert_eq!(named(&what, r, field), own);
            }
            let r = simulate_agents(&model, &ring, &gains, &cfg, &lp, est, &mut ()).map(|_| ());
            assert_eq!(named(&what, r, field), own);
            let r = Agent::new(0, &model, &ring, &gains, &cfg, &lp, est).map(|_| ());
            assert_eq!(named(&what, r, field), own);
        }
    }
    // The same parameters with the disturbance counted are as valid.
    let with_w = LoopParameters {
        include_disturbance: true,
        ..ok
    };
    simulate(
        &model,
        &ring,
        &gains,
        &cfg,
        &with_w,
        EstimatorKind::Zoh,
        &mut (),
    )
    .unwrap();
}

#[test]
fn simulation_setup_errors_are_named() {
    let model = simple_agent();
    let ring = Graph::ring(4).unwrap();
    let base = SimConfig::new(4, &model, 5.0);
    // The CLE needs a complete graph; ZOH and OLE run on the ring.
    let e = sim_err(&model, &ring, &base, EstimatorKind::Cle);
    assert_contains(&e, "complete");
    assert_contains(&e, "cle");
    let gains = simple_gains(&model);
    for est in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        simulate(
            &model,
            &ring,
            &gains,
            &base,
            &LoopParameters::default(),
            est,
            &mut (),
        )
        .unwrap();
    }

    let mut cfg = base.clone();
    cfg.references.pop();
    let e = sim_err(&model, &ring, &cfg, EstimatorKind::Zoh);
    assert_contains(&e, "reference has 3 rows");
    assert_contains(&e, "N = 4");
    let mut cfg = base.clone();
    cfg.references[2] = vec![0.0, 1.0];
    assert_contains(
        &sim_err(&model, &ring, &cfg, EstimatorKind::Zoh),
        "row of agent 3 has 2 values",
    );
    let mut cfg = base.clone();
    cfg.initial_state.push(vec![0.0, 0.0]);
    assert_contains(
        &sim_err(&model, &ring, &cfg, EstimatorKind::Ole),
        "initial_state has 5 rows",
    );

    let pulse = |agent, channel, from, to| Disturbance {
        agent,
        channel,
        value: 1.0,
        from,
        to,
    };
    let mut cfg = base.clone();
    cfg.disturbances = vec![pulse(0, 0, 1.0, 2.0), pulse(4, 0, 1.0, 2.0)];
    let e = sim_err(&model, &ring, &cfg, EstimatorKind::Zoh);
    assert_contains(&e, "disturbance 2");
    assert_contains(&e, "agent 5 does not exist");
    let mut cfg = base.clone();
    cfg.disturbances = vec![pulse(1, 1, 1.0, 2.0)];
    let e = sim_err(&model, &ring, &cfg, EstimatorKind::Zoh);
    assert_contains(&e, "channel 2 does not exist");
    let mut cfg = base.clone();
    cfg.disturbances = vec![pulse(1, 0, 4.0, 6.0)];
    assert_contains(
        &sim_err(&model, &ring, &cfg, EstimatorKind::Zoh),
        "outside the run [0, 5]",
    );
    let mut cfg = base.clone();
    cfg.disturbances = vec![pulse(1, 0, -0.5, 1.0)];
    assert_contains(
        &sim_err(&model, &ring, &cfg, EstimatorKind::Zoh),
        "outside the run",
    );
    let mut cfg = base.clone();
    cfg.disturbances = vec![pulse(1, 0, 3.0, 2.0)];
    assert_contains(
        &sim_err(&model, &ring, &cfg, EstimatorKind::Zoh),
        "is after",
    );
    let mut cfg = base.clone();
    cfg.reference_changes = vec![(7.0, vec![vec![1.0]; 4])];
    assert_contains(
        &sim_err(&model, &ring, &cfg, EstimatorKind::Zoh),
        "outside the run",
    );
    let mut cfg = base.clone();
    cfg.t_final = f64::NAN;
    assert_contains(&sim_err(&model, &ring, &cfg, EstimatorKind::Zoh), "t_final");
}
