//! Property tests over random small models, random connected graphs and random σ
//! (docs/method.md §1, §5, §8), and never-panic properties of the two file parsers.
//!
//! (a) the fixpoint trigger keeps `e'e ≤ σ·η̂'η̂ + ε_trig` for the η̂ actually used,
//!     for every agent and step, seen through a custom [`Observer`];
//! (b) the three estimators are interchangeable for fixed gains: each runs without
//!     error and keeps (a), CLE is a clear error off complete graphs, and when every
//!     agent sends at every step (σ = 1e−14 and a persistent disturbance) all
//!     estimators give the same positions to 1e−12;
//! (c) `Gains::from_json` never panics (arbitrary strings, random JSON values,
//!     gains-shaped JSON, mutations of a real gains file) and every error is
//!     `Error::Gains`; a file that parses is validated against two models without
//!     panicking;
//! (d) `Scenario::from_toml_str` never panics on structural mutations of
//!     `PAPER_TOML` (values swapped between keys, extreme numbers, sections deleted
//!     or duplicated, values re-typed, key lines moved to another section); every
//!     error is `Error::Scenario` naming the file, and every accepted scenario
//!     passes the simulator's and the design's own validation.
//!
//! Case counts are modest (128 per simulation property and 256 per parser property
//! by default, under a second in release mode; `PROPTEST_CASES` overrides) and the
//! seed is fixed (`PROPTEST_RNG_SEED` overrides), so a failure reproduces.

use crate::common;

use crate::common::{paper_model, paper_synthesis, simple_agent};
use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::gains::{Gains, VertexGains};
use etfc::graph::Graph;
use etfc::metrics::{Observer, Recorder, StepView};
use etfc::model::{LpvModel, Scheduling, VertexMatrices};
use etfc::scenario::{Scenario, PAPER_TOML};
use etfc::simulation::{simulate, Disturbance, LoopParameters, SimConfig};
use etfc::trigger::{TriggerMode, EPS_TRIG};
use etfc::Error;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::RngSeed;
use serde_json::Value;

/// `cases` per property unless `PROPTEST_CASES` is set; a fixed seed unless
/// `PROPTEST_RNG_SEED` is set; no regression files next to the sources.
fn config(cases: u32) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var("PROPTEST_CASES").is_err() {
        c.cases = cases;
    }
    if std::env::var("PROPTEST_RNG_SEED").is_err() {
        c.rng_seed = RngSeed::Fixed(0x00E7_FC00_5EED);
    }
    c.failure_persistence = None;
    c
}

// ───────────────────────── random models, gains and graphs ─────────────────────────

/// Sizes and a pool of uniform numbers in [−1, 1] from which a model, its
/// gains and the run's signals are drawn.
#[derive(Debug, Clone)]
struct Spec {
    nx: usize,
    nu: usize,
    ny: usize,
    /// A rotating output frame (used only when ny = 2).
    frame: bool,
    clamp: bool,
    pool: Vec<f64>,
}

fn spec() -> impl Strategy<Value = Spec> {
    (
        2usize..=3,
        1usize..=2,
        1usize..=2,
        any::<bool>(),
        any::<bool>(),
        prop::collection::vec(-1.0f64..1.0, 128),
    )
        .prop_map(|(nx, nu, ny, frame, clamp, pool)| Spec {
            nx,
            nu,
            ny,
            frame,
            clamp,
            pool,
        })
}

/// Draws from the pool, cycling.
struct Draw<'a> {
    v: &'a [f64],
    i: usize,
}

impl Draw<'_> {
    fn u(&mut self) -> f64 {
        let x = self.v[self.i % self.v.len()];
        self.i += 1;
        x
    }
    fn mat(&mut self, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| scale * self.u())
    }
}

/// A stable-ish polytopic model with nθ = 1 and its fixed vertex gains.
///
/// `‖A^l‖∞ ≤ 0.6`, vertices 0.05 apart per entry, `‖B_u F_x‖∞ ≤ 0.18`, and an
/// integral action of random sign scaled by `1/λN` (so that no Laplacian mode can
/// grow by more than a few percent per step): over the short runs below nothing
/// diverges, even when θ leaves Θ and the plant (and, with `extrapolate`, the
/// controller) use the affine extension. `C_y = [I + small | small]` and `B_w ≈ 0.1·I` (nw = nx) so
/// that a disturbance on every channel moves every output within one step.
fn build(spec: &Spec, lambda_n: f64) -> (LpvModel, Gains) {
    let (nx, nu, ny) = (spec.nx, spec.nu, spec.ny);
    let mut d = Draw {
        v: &spec.pool,
        i: 0,
    };
    let a0 = d.mat(nx, nx, 0.2);
    let a1 = &a0 + d.mat(nx, nx, 0.05);
    let bu0 = d.mat(nx, nu, 0.3);
    let bu1 = &bu0 + d.mat(nx, nu, 0.05);
    let bw_base = DMatrix::<f64>::identity(nx, nx) * 0.1;
    let bw0 = &bw_base + d.mat(nx, nx, 0.01);
    let bw1 = &bw_base + d.mat(nx, nx, 0.01);
    let mut cys = Vec::new();
    for _ in 0..2 {
        let mut cy = DMatrix::<f64>::zeros(ny, nx);
        for i in 0..ny {
            for j in 0..nx {
                cy[(i, j)] = if j < ny {
                    f64::from(u8::from(i == j)) + 0.05 * d.u()
                } else {
                    0.2 * d.u()
                };
            }
        }
        cys.push(cy);
    }
    let c_theta = d.mat(1, nx, 0.3);
    let lo = -0.6 + 0.3 * d.u();
    let hi = lo + 0.6 + 0.4 * d.u().abs();
    let heading = (spec.frame && ny == 2).then(|| DVector::from_fn(nx, |_, _| 0.1 * d.u()));
    let vertices = vec![
        VertexMatrices {
            a: a0,
            bu: bu0,
            bw: bw0,
            cy: cys[0].clone(),
        },
        VertexMatrices {
            a: a1,
            bu: bu1,
            bw: bw1,
            cy: cys[1].clone(),
        },
    ];
    let model = LpvModel::from_vertices(0.1, vec![lo], vec![hi], vertices, c_theta, heading)
        .expect("a valid random model");
    let gains = Gains {
        vertices: (0..2)
            .map(|l| VertexGains {
                theta: model.vertex_theta(l),
                fx: d.mat(nu, nx, 0.1),
                fzeta: d.mat(nu, ny, 0.02 / lambda_n.max(1.0)),
            })
            .collect(),
        gamma: f64::NAN,
        sigma: f64::NAN,
    };
    gains.validate_for(&model).expect("gains fit the model");
    (model, gains)
}

/// How edge weights are chosen.
#[derive(Debug, Clone, Copy)]
enum Weights {
    Unit,
    /// One common weight (the O(N) complete-graph product stays in use).
    Common(f64),
    /// Independent weights per edge.
    Random,
}

#[derive(Debug, Clone)]
struct GraphSpec {
    n: usize,
    parents: Vec<usize>,
    extra: Vec<(usize, usize)>,
    complete: bool,
    weights: Weights,
    wpool: Vec<f64>,
}

fn graph_spec() -> impl Strategy<Value = GraphSpec> {
    (
        3usize..=7,
        prop::collection::vec(0usize..1000, 6),
        prop::collection::vec((0usize..7, 0usize..7), 0..8),
        proptest::bool::weighted(0.35),
        prop_oneof![
            Just(Weights::Unit),
            (0.3f64..2.0).prop_map(Weights::Common),
            Just(Weights::Random),
        ],
        prop::collection::vec(0.2f64..2.0, 21),
    )
        .prop_map(|(n, parents, extra, complete, weights, wpool)| GraphSpec {
            n,
            parents,
            extra,
            complete,
            weights,
            wpool,
        })
}

/// A connected graph: a random spanning tree (`parent(i) < i`) plus extra edges,
/// or the complete graph.
fn build_graph(g: &GraphSpec) -> Graph {
    let n = g.n;
    let mut edges: Vec<(usize, usize)> = Vec::new();
    if g.complete {
        for i in 0..n {
            for j in i + 1..n {
                edges.push((i, j));
            }
        }
    } else {
        edges.extend((1..n).map(|i| (g.parents[i - 1] % i, i)));
        for &(a, b) in &g.extra {
            let (a, b) = (a % n, b % n);
            let e = (a.min(b), a.max(b));
            if a != b && !edges.iter().any(|&(x, y)| (x.min(y), x.max(y)) == e) {
                edges.push(e);
            }
        }
    }
    match g.weights {
        Weights::Unit if g.complete => Graph::complete(n),
        Weights::Unit => Graph::from_edges(n, &edges),
        Weights::Common(w) if g.complete => Graph::complete(n).and_then(|x| x.scaled(w)),
        Weights::Common(w) => Graph::from_edges(n, &edges).and_then(|x| x.scaled(w)),
        Weights::Random => {
            let we: Vec<_> = edges
                .iter()
                .enumerate()
                .map(|(k, &(a, b))| (a, b, g.wpool[k % g.wpool.len()]))
                .collect();
            Graph::from_weighted_edges(n, &we)
        }
    }
    .expect("a connected graph")
}

/// A run of ~60 steps at Ts = 0.1 s with random initial states, headings and
/// references and one disturbance pulse.
fn sim_config(model: &LpvModel, n: usize, spec: &Spec, seed: usize) -> SimConfig {
    let mut d = Draw {
        v: &spec.pool,
        i: 7 * seed + 3,
    };
    let mut cfg = SimConfig::new(n, model, 5.9);
    cfg.trigger = TriggerMode::Fixpoint;
    cfg.controller = if spec.clamp {
        Scheduling::Clamp
    } else {
        Scheduling::Extrapolate
    };
    cfg.cle_heading = if seed.is_multiple_of(2) {
        CleHeading::Estimate
    } else {
        CleHeading::Published
    };
    cfg.initial_state = (0..n)
        .map(|_| (0..model.nx()).map(|_| d.u()).collect())
        .collect();
    cfg.references = (0..n)
        .map(|_| (0..model.ny()).map(|_| 1.5 * d.u()).collect())
        .collect();
    cfg.initial_heading = (0..n).map(|_| 3.0 * d.u()).collect();
    cfg.disturbances = vec![Disturbance {
        agent: seed % n,
        channel: seed % model.nw(),
        value: 3.0 * d.u(),
        from: 1.0,
        to: 2.0,
    }];
    cfg
}

/// Alternating pulses on every channel of every agent at every step but the
/// last: every prediction is wrong by ≈ 0.05 at every step k ≥ 1.
fn persistent(n: usize, model: &LpvModel, steps: usize) -> Vec<Disturbance> {
    let ts = model.ts;
    let mut out = Vec::new();
    for k in 0..steps - 1 {
        for i in 0..n {
            for c in 0..model.nw() {
                let sign = if (k + i + c) % 2 == 0 { 1.0 } else { -1.0 };
                out.push(Disturbance {
                    agent: i,
                    channel: c,
                    value: 0.5 * sign,
                    from: k as f64 * ts,
                    to: k as f64 * ts,
                });
            }
        }
    }
    out
}

// ───────────────────────────── (a) the trigger invariant ─────────────────────────────

/// Checks `e'e ≤ σ·η̂'η̂ + ε_trig` (+1e−12 relative slack) at every agent and step,
/// and that a sender's error is exactly zero.
struct Invariant {
    sigma: f64,
    steps: usize,
    messages: u64,
    worst: f64,
    failures: Vec<String>,
}

impl Invariant {
    fn new(sigma: f64) -> Self {
        Invariant {
            sigma,
            steps: 0,
            messages: 0,
            worst: f64::NEG_INFINITY,
            failures: Vec::new(),
        }
    }
}

impl Observer for Invariant {
    fn step(&mut self, v: &StepView<'_>) {
        self.steps += 1;
        for i in 0..v.sent.len() {
            let (e2, h2) = (v.error_sq[i], v.eta_hat_sq[i]);
            let rhs = self.sigma * h2 + EPS_TRIG;
            let slack = 1e-12 * (e2.abs() + rhs.abs());
            if !(e2.is_finite() && h2.is_finite()) {
                self.failures
                    .push(format!("k = {}, agent {i}: e'e = {e2}, η̂'η̂ = {h2}", v.k));
                continue;
            }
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
        }
    }
}

/// Runs `est` with the invariant observer; returns the error message on failure.
fn run_checked(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
    est: EstimatorKind,
) -> Result<(), TestCaseError> {
    let mut obs = Invariant::new(lp.sigma);
    let m = simulate(model, graph, gains, cfg, lp, est, &mut obs)
        .map_err(|e| TestCaseError::fail(format!("{est}: {e}")))?;
    prop_assert_eq!(obs.steps, m.steps);
    prop_assert_eq!(obs.messages, m.events, "{}: messages", est);
    prop_assert_eq!(m.events_per_agent.iter().sum::<u64>(), m.events);
    prop_assert!(m.mean_eta.is_finite(), "{}: mean ‖η‖ = {}", est, m.mean_eta);
    prop_assert!(
        obs.failures.is_empty(),
        "{}: {} violations, first: {:?} (worst e'e − rhs = {:e})",
        est,
        obs.failures.len(),
        obs.failures.first(),
        obs.worst
    );
    Ok(())
}

/// The estimators that apply to `graph`.
fn estimators_for(graph: &Graph) -> Vec<EstimatorKind> {
    EstimatorKind::ALL
        .into_iter()
        .filter(|&e| e != EstimatorKind::Cle || graph.is_complete())
        .collect()
}

proptest! {
    #![proptest_config(config(128))]

    /// (a) and (b, first half): every estimator that applies runs without error on
    /// the same gains and keeps the fixpoint invariant; CLE off complete graphs is
    /// an `Error::Simulation`.
    #[test]
    fn fixpoint_invariant_for_every_estimator(
        s in spec(),
        g in graph_spec(),
        log_sigma in -4.0f64..=-1.0,
        seed in 0usize..1000,
    ) {
        let graph = build_graph(&g);
        let (model, gains) = build(&s, graph.lambda2_lambda_n().unwrap().1);
        let sigma = 10f64.powf(log_sigma);
        let cfg = sim_config(&model, graph.n(), &s, seed);
        let lp = LoopParameters::with_sigma(sigma);
        for est in estimators_for(&graph) {
            run_checked(&model, &graph, &gains, &cfg, &lp, est)?;
        }
        if !graph.is_complete() {
            let r = simulate(&model, &graph, &gains, &cfg, &lp, EstimatorKind::Cle, &mut ());
            prop_assert!(matches!(r, Err(Error::Simulation(_))), "CLE on an incomplete graph: {:?}", r.map(|m| m.events));
        }
    }

    /// (b, second half): while every agent sends at every step k ≥ 1, the estimates
    /// the controllers use are the truth, so all estimators give the same
    /// positions (up to the rounding of the incremental Laplacian updates).
    ///
    /// The persistent disturbance makes every prediction wrong at every step, but
    /// for OLE/CLE the error is `C_y(B_u·Δu + B_w·w)`, which can pass through
    /// (almost) zero at some agent and step; the comparison runs up to and including
    /// the first step at which some agent of some run did not send (positions of a
    /// step depend only on earlier messages); a case where that comes before a
    /// quarter of the run is skipped.
    #[test]
    fn estimators_agree_when_everyone_sends(
        s in spec(),
        g in graph_spec(),
        seed in 0usize..1000,
    ) {
        let graph = build_graph(&g);
        let (model, gains) = build(&s, graph.lambda2_lambda_n().unwrap().1);
        let n = graph.n();
        let mut cfg = sim_config(&model, n, &s, seed);
        let lp = LoopParameters::with_sigma(1e-14);
        let kk = cfg.steps(model.ts);
        cfg.disturbances = persistent(n, &model, kk);
        let mut runs = Vec::new();
        let mut upto = kk - 1;
        for est in estimators_for(&graph) {
            let mut rec = Recorder::new(model.ny());
            simulate(&model, &graph, &gains, &cfg, &lp, est, &mut rec)
                .map_err(|e| TestCaseError::fail(format!("{est}: {e}")))?;
            prop_assert_eq!(rec.messages[0], 0, "{}: nobody sends at k = 0 (predictions are the truth)", est);
            if let Some(k) = (1..kk).find(|&k| rec.sent[k].iter().any(|&b| !b)) {
                upto = upto.min(k);
            }
            runs.push((est, rec));
        }
        // A prediction that is almost exact early (rare: ~1 case in 4000) leaves
        // too short a prefix to compare: skip that case.
        prop_assume!(upto >= kk / 4, "a prediction was almost exact at step {}", upto);
        if upto < kk - 1 {
            eprintln!("(b): compared steps 0..={upto} of {kk} (a prediction was almost exact)");
        }
        let (_, base) = &runs[0];
        let scale = base.positions.iter().flatten().fold(1.0f64, |a, v| a.max(v.abs()));
        for (est, rec) in &runs[1..] {
            let mut worst = 0.0f64;
            for (a, b) in rec.positions[..=upto].iter().zip(&base.positions) {
                for (x, y) in a.iter().zip(b) {
                    worst = worst.max((x - y).abs());
                }
            }
            prop_assert!(worst <= 1e-12 * scale, "{} vs zoh: max |Δp| = {:e} (scale {})", est, worst, scale);
        }
    }
}

// ─────────────────────────────── (c) the gains file ───────────────────────────────

/// The outcome of `Gains::from_json`: Ok (then validated against two models and,
/// when it fits the paper's model, simulated for 11 steps), or `Error::Gains`.
fn gains_outcome(text: &str) -> Result<bool, TestCaseError> {
    match Gains::from_json(text) {
        Ok((g, cert)) => {
            prop_assert!(!g.vertices.is_empty());
            if let Some(c) = &cert {
                prop_assert!(c.s.iter().all(|v| v.is_finite()));
            }
            let paper = paper_model();
            for model in [&paper, &simple_agent()] {
                match g.validate_for(model) {
                    Ok(()) | Err(Error::Gains(_)) => {}
                    Err(e) => return Err(TestCaseError::fail(format!("validate_for: {e:?}"))),
                }
            }
            if g.validate_for(&paper).is_ok() {
                let mut sc = common::paper_scenario();
                sc.sim.t_final = 0.1;
                sc.sim.disturbances.clear();
                match etfc::ops::simulate_one(&sc, &g, EstimatorKind::Zoh, &mut ()) {
                    Ok(_) | Err(Error::Diverged(_)) => {}
                    Err(e) => return Err(TestCaseError::fail(format!("simulate: {e:?}"))),
                }
            }
            Ok(true)
        }
        Err(Error::Gains(m)) => {
            prop_assert!(!m.is_empty());
            Ok(false)
        }
        Err(e) => Err(TestCaseError::fail(format!("not an Error::Gains: {e:?}"))),
    }
}

/// The keys a gains file knows, plus one it does not.
const KEYS: &[&str] = &[
    "vertices",
    "theta",
    "Fx",
    "Fzeta",
    "gamma",
    "sigma",
    "certificate",
    "S",
    "G1",
    "G2",
    "K1",
    "t",
    "synthesis",
    "other",
];

/// Numbers that stress a reader: extremes, signed zero, subnormals, huge integers.
const EXTREME_F64: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e308,
    -1e308,
    f64::MAX,
    f64::MIN,
    1e-308,
    5e-324,
    -5e-324,
    2.2250738585072014e-308,
    1e15,
    9007199254740993.0,
];

fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        prop::sample::select(EXTREME_F64).prop_map(|f| serde_json::json!(f)),
        any::<f64>().prop_map(|f| serde_json::json!(f)),
        any::<i64>().prop_map(|i| serde_json::json!(i)),
        any::<u64>().prop_map(|i| serde_json::json!(i)),
        (-3.0f64..3.0).prop_map(|f| serde_json::json!(f)),
    ]
}

fn leaf() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        number(),
        number(),
        "[a-zA-Z0-9 ]{0,6}".prop_map(Value::String),
        prop::sample::select(KEYS).prop_map(|k| Value::String(k.into())),
    ]
}

fn json_value() -> impl Strategy<Value = Value> {
    leaf().prop_recursive(5, 96, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::vec((prop::sample::select(KEYS), inner), 0..6).prop_map(|kv| {
                Value::Object(kv.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
            }),
        ]
    })
}

/// A matrix-like value: rows of numbers, sometimes ragged or empty.
fn rows() -> impl Strategy<Value = Value> {
    prop::collection::vec(prop::collection::vec(number(), 0..5), 0..4)
        .prop_map(|r| Value::Array(r.into_iter().map(Value::Array).collect()))
}

/// JSON shaped like a gains file (vertices with theta/Fx/Fzeta, optional γ, σ and
/// certificate) with random sizes and values: reaches the size checks.
fn gains_like() -> impl Strategy<Value = Value> {
    let vertex = (
        prop::collection::vec(number(), 0..3),
        rows(),
        rows(),
        any::<bool>(),
    )
        .prop_map(|(theta, fx, fz, extra)| {
            let mut v = serde_json::json!({"theta": theta, "Fx": fx, "Fzeta": fz});
            if extra {
                v["note"] = Value::String("ignored".into());
            }
            v
        });
    let cert = (
        rows(),
        prop::collection::vec(rows(), 0..3),
        prop::collection::vec(rows(), 0..3),
        prop::collection::vec(rows(), 0..3),
        number(),
    )
        .prop_map(
            |(s, g1, g2, k1, t)| serde_json::json!({"S": s, "G1": g1, "G2": g2, "K1": k1, "t": t}),
        );
    (
        prop::collection::vec(vertex, 0..4),
        prop::option::of(number()),
        prop::option::of(number()),
        prop::option::of(cert),
        prop::option::of(json_value()),
    )
        .prop_map(|(vs, gamma, sigma, cert, synth)| {
            let mut o = serde_json::Map::new();
            o.insert("vertices".into(), Value::Array(vs));
            if let Some(g) = gamma {
                o.insert("gamma".into(), g);
            }
            if let Some(s) = sigma {
                o.insert("sigma".into(), s);
            }
            if let Some(c) = cert {
                o.insert("certificate".into(), c);
            }
            if let Some(s) = synth {
                o.insert("synthesis".into(), s);
            }
            Value::Object(o)
        })
}

/// A real gains file: the paper synthesis with its certificate.
fn paper_gains_json() -> String {
    let s = paper_synthesis();
    s.gains.to_json(
        Some(&s.certificate),
        Some(serde_json::json!({"objective": "centered"})),
    )
}

/// Paths (object keys / array indices) to every node of a JSON tree.
#[derive(Debug, Clone)]
enum Seg {
    Key(String),
    Idx(usize),
}

fn paths(v: &Value, prefix: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    out.push(prefix.clone());
    match v {
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(Seg::Idx(i));
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                prefix.push(Seg::Key(k.clone()));
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn node_ref<'a>(v: &'a Value, path: &[Seg]) -> &'a Value {
    let mut cur = v;
    for s in path {
        cur = match s {
            Seg::Key(k) => &cur[k.as_str()],
            Seg::Idx(i) => &cur[*i],
        };
    }
    cur
}

fn node_mut<'a>(v: &'a mut Value, path: &[Seg]) -> &'a mut Value {
    let mut cur = v;
    for s in path {
        cur = match s {
            Seg::Key(k) => cur.get_mut(k.as_str()).expect("path exists"),
            Seg::Idx(i) => cur.get_mut(*i).expect("path exists"),
        };
    }
    cur
}

/// Mutations of a JSON tree.
#[derive(Debug, Clone)]
enum JsonMut {
    /// Replace a node by a random value.
    Replace(Index, Value),
    /// Replace a number by an extreme one.
    Extreme(Index, f64),
    /// Delete a node (object entry or array element).
    Delete(Index),
    /// Duplicate an array element in place.
    Duplicate(Index),
    /// Swap two subtrees (by value).
    Swap(Index, Index),
    /// Empty an array or object.
    Empty(Index),
}

fn json_mut() -> impl Strategy<Value = JsonMut> {
    prop_oneof![
        (any::<Index>(), leaf()).prop_map(|(i, v)| JsonMut::Replace(i, v)),
        (any::<Index>(), json_value()).prop_map(|(i, v)| JsonMut::Replace(i, v)),
        (any::<Index>(), prop::sample::select(EXTREME_F64))
            .prop_map(|(i, f)| JsonMut::Extreme(i, f)),
        (any::<Index>(), prop::sample::select(EXTREME_F64))
            .prop_map(|(i, f)| JsonMut::Extreme(i, f)),
        any::<Index>().prop_map(JsonMut::Delete),
        any::<Index>().prop_map(JsonMut::Duplicate),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| JsonMut::Swap(a, b)),
        any::<Index>().prop_map(JsonMut::Empty),
    ]
}

fn apply_json(v: &mut Value, m: &JsonMut) {
    let mut all = Vec::new();
    paths(v, &mut Vec::new(), &mut all);
    let pick = |i: &Index| all[i.index(all.len())].clone();
    match m {
        JsonMut::Replace(i, x) => *node_mut(v, &pick(i)) = x.clone(),
        JsonMut::Extreme(i, f) => {
            let nums: Vec<_> = all
                .iter()
                .filter(|p| node_ref(v, p).is_number())
                .cloned()
                .collect();
            if !nums.is_empty() {
                *node_mut(v, &nums[i.index(nums.len())]) = serde_json::json!(f);
            }
        }
        JsonMut::Delete(i) => {
            let p = pick(i);
            if let Some((last, parent)) = p.split_last() {
                match (node_mut(v, parent), last) {
                    (Value::Object(o), Seg::Key(k)) => {
                        o.remove(k);
                    }
                    (Value::Array(a), Seg::Idx(j)) => {
                        a.remove(*j);
                    }
                    _ => {}
                }
            }
        }
        JsonMut::Duplicate(i) => {
            let p = pick(i);
            if let Some((Seg::Idx(j), parent)) = p.split_last() {
                if let Value::Array(a) = node_mut(v, parent) {
                    let x = a[*j].clone();
                    a.insert(*j, x);
                }
            }
        }
        JsonMut::Swap(a, b) => {
            let (pa, pb) = (pick(a), pick(b));
            let (xa, xb) = (node_mut(v, &pa).clone(), node_mut(v, &pb).clone());
            // Paths stay valid only if neither contains the other: write b first
            // when a is a prefix of b is not needed, skip nested pairs instead.
            let nested = |x: &[Seg], y: &[Seg]| {
                x.len() <= y.len()
                    && x.iter().zip(y).all(|(s, t)| match (s, t) {
                        (Seg::Key(k), Seg::Key(l)) => k == l,
                        (Seg::Idx(k), Seg::Idx(l)) => k == l,
                        _ => false,
                    })
            };
            if !nested(&pa, &pb) && !nested(&pb, &pa) {
                *node_mut(v, &pa) = xb;
                *node_mut(v, &pb) = xa;
            }
        }
        JsonMut::Empty(i) => match node_mut(v, &pick(i)) {
            Value::Array(a) => a.clear(),
            Value::Object(o) => o.clear(),
            _ => {}
        },
    }
}

/// Mutations of the text itself.
#[derive(Debug, Clone)]
enum TextMut {
    /// Delete a byte range (at char boundaries).
    Delete(Index, usize),
    /// Insert a token.
    Insert(Index, &'static str),
    /// Truncate.
    Truncate(Index),
    /// Replace a number by raw text (out-of-range and non-JSON numbers).
    Number(Index, &'static str),
}

const RAW_TOKENS: &[&str] = &[
    "1e400",
    "-1e400",
    "1e-400",
    "-0",
    "NaN",
    "Infinity",
    "-Infinity",
    "18446744073709551616",
    "-9223372036854775809",
    "123456789012345678901234567890",
    "0.0000000000000000000000000000001e-300",
    "1.7976931348623157e308",
    "1.7976931348623159e308",
    "null",
    "\"1.0\"",
    "[]",
    "{}",
    "[[1.0]]",
    ",",
    "]",
    "}",
    "\"",
    "\\u0000",
    "\u{feff}",
    "é",
];

fn text_mut() -> impl Strategy<Value = TextMut> {
    prop_oneof![
        (any::<Index>(), 1usize..40).prop_map(|(i, n)| TextMut::Delete(i, n)),
        (any::<Index>(), prop::sample::select(RAW_TOKENS)).prop_map(|(i, t)| TextMut::Insert(i, t)),
        any::<Index>().prop_map(TextMut::Truncate),
        (any::<Index>(), prop::sample::select(RAW_TOKENS)).prop_map(|(i, t)| TextMut::Number(i, t)),
    ]
}

fn boundary(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Byte spans of the numbers in `text` (an optional '-', digits, '.', exponent).
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphabetic()) {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut j = i;
            while j < b.len()
                && (b[j].is_ascii_digit()
                    || b[j] == b'.'
                    || b[j] == b'e'
                    || b[j] == b'E'
                    || ((b[j] == b'-' || b[j] == b'+') && matches!(b[j - 1], b'e' | b'E')))
            {
                j += 1;
            }
            spans.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    spans
}

fn apply_text(text: &str, m: &TextMut) -> String {
    match m {
        TextMut::Delete(i, n) => {
            let a = boundary(text, i.index(text.len() + 1));
            let b = boundary(text, a + n);
            format!("{}{}", &text[..a], &text[b..])
        }
        TextMut::Insert(i, t) => {
            let a = boundary(text, i.index(text.len() + 1));
            format!("{}{}{}", &text[..a], t, &text[a..])
        }
        TextMut::Truncate(i) => text[..boundary(text, i.index(text.len() + 1))].to_string(),
        TextMut::Number(i, t) => {
            let spans = number_spans(text);
            if spans.is_empty() {
                return text.to_string();
            }
            let (a, b) = spans[i.index(spans.len())];
            format!("{}{}{}", &text[..a], t, &text[b..])
        }
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn gains_from_json_never_panics_on_arbitrary_strings(s in any::<String>()) {
        gains_outcome(&s)?;
    }

    #[test]
    fn gains_from_json_never_panics_on_random_json(v in json_value()) {
        gains_outcome(&v.to_string())?;
    }

    #[test]
    fn gains_from_json_never_panics_on_gains_shaped_json(v in gains_like(), pretty in any::<bool>()) {
        let text = if pretty { serde_json::to_string_pretty(&v).unwrap() } else { v.to_string() };
        gains_outcome(&text)?;
    }

    #[test]
    fn gains_from_json_never_panics_on_tree_mutations_of_a_real_file(
        ms in prop::collection::vec(json_mut(), 1..5),
    ) {
        let mut v: Value = serde_json::from_str(&paper_gains_json()).unwrap();
        for m in &ms {
            apply_json(&mut v, m);
        }
        gains_outcome(&serde_json::to_string_pretty(&v).unwrap())?;
    }

    #[test]
    fn gains_from_json_never_panics_on_text_mutations_of_a_real_file(
        ms in prop::collection::vec(text_mut(), 1..5),
    ) {
        let mut text = paper_gains_json();
        for m in &ms {
            text = apply_text(&text, m);
        }
        gains_outcome(&text)?;
    }
}

#[test]
fn the_real_gains_file_parses_and_fits() {
    assert!(gains_outcome(&paper_gains_json()).unwrap());
}

/// A gains file without `gamma`/`sigma` reads as NaN; writing it back must give a
/// file the reader accepts (the interchange format of docs/method.md §8).
#[test]
fn gains_without_gamma_round_trip_through_to_json() {
    let minimal = r#"{"vertices": [
        {"theta": [-1.0], "Fx": [[-1, 0, -2, 0], [0, -1, 0, -2]], "Fzeta": [[0.1, 0], [0, 0.1]]},
        {"theta": [1.0],  "Fx": [[-1, 0, -2, 0], [0, -1, 0, -2]], "Fzeta": [[0.1, 0], [0, 0.1]]}]}"#;
    let (g, _) = Gains::from_json(minimal).unwrap();
    assert!(g.gamma.is_nan() && g.sigma.is_nan());
    let text = g.to_json(None, None);
    let back = Gains::from_json(&text);
    assert!(
        back.is_ok(),
        "to_json wrote a file from_json rejects: {:?}\n{text}",
        back.err()
    );
}

// ───────────────────────────── (d) the scenario file ─────────────────────────────

/// Extreme replacements for numbers (complementary to tests/scenario.rs, whose
/// tokens are mostly small values and wrong types).
const EXTREMES: &[&str] = &[
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "-0.0",
    "-0",
    "+0.0",
    "1e-308",
    "-1e-308",
    "5e-324",
    "2.2250738585072014e-308",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "18446744073709551615",
    "340282366920938463463374607431768211456",
    "1e400",
    "4294967297",
    "10000001",
    "1_000",
    "0x10",
    "0o17",
    "0b101",
    "1e15",
    "0.999999999999999999999",
    "+inf",
    "-nan",
];

/// `(line, value start, value end)` of every `key = value` line (comments and
/// section headers excluded; the value ends before a trailing comment).
fn key_lines(lines: &[String]) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    for (k, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        if t.starts_with('#') || t.starts_with('[') {
            continue;
        }
        let Some(eq) = l.find('=') else { continue };
        if !l[..eq]
            .trim()
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            continue;
        }
        let mut a = eq + 1;
        while l[a..].starts_with(' ') {
            a += 1;
        }
        let b = l[a..].find(" #").map_or(l.len(), |p| a + p).max(a);
        let b = a + l[a..b].trim_end().len();
        out.push((k, a, b));
    }
    out
}

/// Section spans `[start, end)` in lines, each starting at a `[…]` header.
fn sections(lines: &[String]) -> Vec<(usize, usize)> {
    let heads: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with('['))
        .map(|(k, _)| k)
        .collect();
    heads
        .iter()
        .enumerate()
        .map(|(i, &a)| (a, heads.get(i + 1).copied().unwrap_or(lines.len())))
        .collect()
}

#[derive(Debug, Clone)]
enum TomlMut {
    /// Swap the values of two `key = value` lines of the same kind (number,
    /// integer, string, array, bool), so that the file usually still deserializes
    /// and the semantic checks are reached.
    SwapSame(Index, Index),
    /// Swap the values of any two `key = value` lines.
    SwapValues(Index, Index),
    /// Replace a number by an extreme one.
    Extreme(Index, &'static str),
    /// Delete a whole section.
    DeleteSection(Index),
    /// Duplicate a whole section (a TOML error, or a second `[[disturbance]]`).
    DuplicateSection(Index),
    /// Change a value's type: wrap in an array, quote it, make it a table, ….
    Retype(Index, u8),
    /// Move a `key = value` line to after another line (often another section).
    MoveLine(Index, Index),
}

fn toml_mut() -> impl Strategy<Value = TomlMut> {
    prop_oneof![
        4 => (any::<Index>(), any::<Index>()).prop_map(|(a, b)| TomlMut::SwapSame(a, b)),
        1 => (any::<Index>(), any::<Index>()).prop_map(|(a, b)| TomlMut::SwapValues(a, b)),
        3 => (any::<Index>(), prop::sample::select(EXTREMES)).prop_map(|(i, t)| TomlMut::Extreme(i, t)),
        1 => any::<Index>().prop_map(TomlMut::DeleteSection),
        1 => any::<Index>().prop_map(TomlMut::DuplicateSection),
        2 => (any::<Index>(), 0u8..6).prop_map(|(i, k)| TomlMut::Retype(i, k)),
        1 => (any::<Index>(), any::<Index>()).prop_map(|(a, b)| TomlMut::MoveLine(a, b)),
    ]
}

/// The kind of a TOML value, from its text (arrays by nesting depth).
fn value_kind(v: &str) -> usize {
    match v.as_bytes().first() {
        Some(b'"') => 0,
        Some(b't' | b'f') => 1,
        Some(b'[') => 10 + v.bytes().take_while(|&b| b == b'[').count(),
        _ if v.contains(['.', 'e', 'E']) => 2,
        _ => 3,
    }
}

fn swap_values(lines: &mut [String], x: (usize, usize, usize), y: (usize, usize, usize)) {
    let ((la, a0, a1), (lb, b0, b1)) = (x, y);
    if la != lb {
        let va = lines[la][a0..a1].to_string();
        let vb = lines[lb][b0..b1].to_string();
        lines[la].replace_range(a0..a1, &vb);
        lines[lb].replace_range(b0..b1, &va);
    }
}

fn apply_toml(text: &str, m: &TomlMut) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let keys = key_lines(&lines);
    let secs = sections(&lines);
    match m {
        TomlMut::SwapValues(a, b) if !keys.is_empty() => {
            let (x, y) = (keys[a.index(keys.len())], keys[b.index(keys.len())]);
            swap_values(&mut lines, x, y);
        }
        TomlMut::SwapSame(a, b) if !keys.is_empty() => {
            let x = keys[a.index(keys.len())];
            let kind = value_kind(&lines[x.0][x.1..x.2]);
            let same: Vec<_> = keys
                .iter()
                .copied()
                .filter(|&(l, p, q)| value_kind(&lines[l][p..q]) == kind)
                .collect();
            let y = same[b.index(same.len())];
            swap_values(&mut lines, x, y);
        }
        TomlMut::Extreme(i, tok) => {
            // Only in key lines: numbers in comments do not matter.
            let spans: Vec<(usize, usize, usize)> = keys
                .iter()
                .flat_map(|&(l, a, b)| {
                    number_spans(&lines[l][a..b])
                        .into_iter()
                        .map(move |(x, y)| (l, a + x, a + y))
                })
                .collect();
            if !spans.is_empty() {
                let (l, x, y) = spans[i.index(spans.len())];
                lines[l].replace_range(x..y, tok);
            }
        }
        TomlMut::DeleteSection(i) if !secs.is_empty() => {
            let (a, b) = secs[i.index(secs.len())];
            lines.drain(a..b);
        }
        TomlMut::DuplicateSection(i) if !secs.is_empty() => {
            let (a, b) = secs[i.index(secs.len())];
            let copy: Vec<String> = lines[a..b].to_vec();
            lines.splice(b..b, copy);
        }
        TomlMut::Retype(i, kind) if !keys.is_empty() => {
            let (l, a, b) = keys[i.index(keys.len())];
            let v = lines[l][a..b].to_string();
            let new = match kind {
                0 => format!("[{v}]"),
                1 => format!("\"{}\"", v.replace('"', "")),
                2 => format!("{{ x = {v} }}"),
                3 => String::new(),
                4 => format!("[{v}, {v}]"),
                _ => format!("[[{v}]]"),
            };
            lines[l].replace_range(a..b, &new);
        }
        TomlMut::MoveLine(a, b) if !keys.is_empty() => {
            let (la, _, _) = keys[a.index(keys.len())];
            let line = lines.remove(la);
            let to = b.index(lines.len() + 1);
            lines.insert(to, line);
        }
        _ => {}
    }
    lines.join("\n")
}

/// Ok (and then consistent with the simulator's and the design's own checks), or an
/// `Error::Scenario` that names the file.
fn scenario_outcome(text: &str) -> Result<bool, TestCaseError> {
    match Scenario::from_toml_str(text, "fuzz.toml") {
        Ok(s) => {
            prop_assert!(s.design.validate().is_ok(), "accepted an invalid design");
            prop_assert!(!s.estimators.is_empty());
            for &e in &s.estimators {
                let r = s.sim.validate(&s.model, &s.graph, e);
                prop_assert!(
                    r.is_ok(),
                    "accepted, but the simulator rejects it ({}): {:?}",
                    e,
                    r.err()
                );
            }
            prop_assert!(s.model.validate().is_ok());
            Ok(true)
        }
        Err(Error::Scenario(m)) => {
            prop_assert!(
                m.starts_with("fuzz.toml: "),
                "error without the file name: {}",
                m
            );
            Ok(false)
        }
        Err(e) => Err(TestCaseError::fail(format!(
            "not an Error::Scenario: {e:?}"
        ))),
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn scenario_never_panics_on_structural_mutations_of_the_paper(
        ms in prop::collection::vec(toml_mut(), 1..4),
    ) {
        let mut text = PAPER_TOML.to_string();
        for m in &ms {
            text = apply_toml(&text, m);
        }
        scenario_outcome(&text)?;
    }

    /// The same operators on the paper scenario rewritten as a general LPV agent on
    /// an explicit weighted edge list (more keys, matrices and sections to mutate).
    #[test]
    fn scenario_never_panics_on_structural_mutations_of_an_lpv_scenario(
        ms in prop::collection::vec(toml_mut(), 1..4),
    ) {
        let mut text = LPV_TOML.to_string();
        for m in &ms {
            text = apply_toml(&text, m);
        }
        scenario_outcome(&text)?;
    }
}

/// A valid LPV scenario with every section the format has.
const LPV_TOML: &str = include_str!("../fixtures/lpv_every_section.toml");

#[test]
fn the_unmutated_scenarios_are_valid() {
    assert!(scenario_outcome(PAPER_TOML).unwrap());
    assert!(scenario_outcome(LPV_TOML).unwrap());
    // The mutation helpers find what they should.
    let lines: Vec<String> = PAPER_TOML.lines().map(String::from).collect();
    assert!(key_lines(&lines).len() >= 20);
    assert!(sections(&lines).len() >= 5);
}

/// Finite positive weights whose weighted degree overflows to +∞ (or a common
/// factor that does) should be rejected like non-finite weights: otherwise λ2, λN
/// are NaN or ∞ and every later message is misleading.
#[test]
fn graph_weights_whose_degree_overflows_are_rejected() {
    let e = [(0, 1, 1e308), (1, 2, 1e308), (0, 2, 1e308)];
    let g = Graph::from_weighted_edges(3, &e);
    assert!(
        g.is_err(),
        "accepted; λ2, λN = {:?}",
        g.as_ref().unwrap().lambda2_lambda_n()
    );
    let g = Graph::complete(3).unwrap().scaled(1e308);
    assert!(
        g.is_err(),
        "accepted; λ2, λN = {:?}",
        g.as_ref().unwrap().lambda2_lambda_n()
    );
    let text = PAPER_TOML.replace("agents = 3 ", "agents = 3\nweight = 1e308 ");
    assert!(
        Scenario::from_toml_str(&text, "w.toml").is_err(),
        "a scenario with weight = 1e308 is accepted"
    );
}
