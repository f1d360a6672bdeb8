//! Shared set-up of the integration tests: the paper scenario (docs/method.md §7), a
//! frame-less copy of the unicycle, and a small plain LPV agent.
//!
//! Each test binary compiles this module separately and uses a subset of it.
#![allow(dead_code)]

use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::gains::{Gains, VertexGains};
use etfc::graph::Graph;
use etfc::model::{LpvModel, Scheduling, UnicycleParams, VertexMatrices};
use etfc::scenario::Scenario;
use etfc::simulation::{Disturbance, SimConfig};
use etfc::synthesis::{synthesize, Design, Synthesis};
use etfc::trigger::TriggerMode;
use nalgebra::DMatrix;
use std::sync::OnceLock;

/// The paper's references (docs/method.md §7), one row per agent.
pub const PAPER_REFERENCES: [[f64; 2]; 3] = [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]];

/// The paper's table (docs/method.md §7): (mean ‖η‖, trigger events) for ZOH, OLE, CLE,
/// read from the library's Table I ([`etfc::ops::paper_numbers`], what `etfc paper`
/// prints): the one place the published numbers are written.
pub fn paper_table() -> [(f64, u64); 3] {
    etfc::estimator::EstimatorKind::ALL.map(|e| {
        let p = etfc::ops::paper_numbers(e);
        (p.mean_eta, p.events)
    })
}

/// The paper's agent: the dynamic unicycle with the default parameters.
pub fn paper_model() -> LpvModel {
    LpvModel::unicycle(&UnicycleParams::default()).expect("unicycle model")
}

/// The paper's graph: complete on 3 agents, L = 3I − 11ᵀ.
pub fn paper_graph() -> Graph {
    Graph::complete(3).expect("complete graph")
}

/// The paper's design (centered objective, σ = 1e−3, α_z = 0.01, β_z = 0.1, f = r).
pub fn paper_design() -> Design {
    Design::default()
}

/// The paper scenario's simulation set-up with the published semantics (docs/method.md §5, §7);
/// run it at the paper design's loop, `LoopParameters::default()`.
pub fn paper_sim_config(model: &LpvModel) -> SimConfig {
    let mut cfg = SimConfig::new(3, model, 10.0);
    cfg.trigger = TriggerMode::SinglePass;
    cfg.cle_heading = CleHeading::Published;
    cfg.controller = Scheduling::Extrapolate;
    cfg.references = PAPER_REFERENCES.iter().map(|r| r.to_vec()).collect();
    cfg.disturbances = vec![Disturbance {
        agent: 0,
        channel: 0,
        value: 10.0,
        from: 4.0,
        to: 4.5,
    }];
    cfg
}

/// A scenario of `model` on `graph` with the set-up `sim` and the paper's design
/// (σ = 1e−3, α_z = 0.01, β_z = 0.1, f = r): what a test runs with
/// [`etfc::ops::simulate_one`], at the design's loop parameters.
pub fn scenario(model: LpvModel, graph: Graph, sim: SimConfig) -> Scenario {
    Scenario {
        name: "test".into(),
        model,
        graph,
        design: paper_design(),
        sim,
        estimators: EstimatorKind::ALL.to_vec(),
    }
}

/// The paper scenario from the pieces above (`paper_model`, `paper_graph`,
/// `paper_design`, `paper_sim_config`); a test changes `sim` as it needs.
pub fn paper_scenario() -> Scenario {
    let model = paper_model();
    let sim = paper_sim_config(&model);
    scenario(model, paper_graph(), sim)
}

/// The default (centered) synthesis of the paper scenario, computed once per test binary.
pub fn paper_synthesis() -> &'static Synthesis {
    static S: OnceLock<Synthesis> = OnceLock::new();
    S.get_or_init(|| {
        synthesize(&paper_model(), &paper_graph(), &paper_design())
            .expect("the paper scenario must be feasible")
    })
}

/// The unicycle's matrices without its rotating output frame (`heading_rate = None`).
pub fn frameless_unicycle() -> LpvModel {
    let m = paper_model();
    LpvModel::from_vertices(
        m.ts,
        m.theta_min.clone(),
        m.theta_max.clone(),
        m.vertices.clone(),
        m.c_theta.clone(),
        None,
    )
    .expect("frame-less unicycle")
}

/// A small plain LPV agent without a frame: `x = (position, velocity)`,
/// `θ = velocity ∈ [−1, 1]`, a velocity-dependent damping `0.95 − 0.01θ`,
/// `y = position`, and a disturbance acting on both states (so that it moves the
/// output within one step).
///
/// The plant uses the affine extension outside Θ, so `θ = v` makes it quadratic
/// in `v`; the weak dependence keeps it benign (with the gains below, a runaway
/// needs |v| > 50), and `B_u` does not depend on θ, so that it cannot change sign
/// outside Θ.
pub fn simple_agent() -> LpvModel {
    let ts = 0.1;
    let a0 = DMatrix::from_row_slice(2, 2, &[1.0, ts, 0.0, 0.95]);
    let a1 = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, -0.01]);
    let bu0 = DMatrix::from_row_slice(2, 1, &[0.0, ts]);
    let bw = DMatrix::from_row_slice(2, 1, &[0.5 * ts, ts]);
    let cy = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let z = |r, c| DMatrix::<f64>::zeros(r, c);
    LpvModel::from_affine(
        ts,
        vec![-1.0],
        vec![1.0],
        vec![
            VertexMatrices {
                a: a0,
                bu: bu0,
                bw,
                cy,
            },
            VertexMatrices {
                a: a1,
                bu: z(2, 1),
                bw: z(2, 1),
                cy: z(1, 2),
            },
        ],
        DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
        None,
    )
    .expect("simple agent")
}

/// Fixed (not synthesized) vertex gains for [`simple_agent`]: a damped position
/// loop with a little integral action, slightly different at the two vertices.
/// At frozen θ = ±1 the per-mode closed loop `(p, v, ζ)` has spectral radius
/// < 0.998 for every Laplacian eigenvalue λ ∈ [0.1, 10].
pub fn simple_gains(model: &LpvModel) -> Gains {
    let fx = [[-2.0, -5.0], [-1.75, -4.375]];
    let fz = [0.04, 0.035];
    Gains {
        vertices: (0..model.n_vertices())
            .map(|l| VertexGains {
                theta: model.vertex_theta(l),
                fx: DMatrix::from_row_slice(1, 2, &fx[l]),
                fzeta: DMatrix::from_row_slice(1, 1, &[fz[l]]),
            })
            .collect(),
        gamma: f64::NAN,
        sigma: 1e-3,
    }
}

/// Largest absolute entry.
pub fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0, |a, v| a.max(v.abs()))
}

/// `[F_x^l F_ζ^l]` of every vertex, side by side (nu × (nx+ny) each).
pub fn gain_blocks(g: &Gains) -> Vec<DMatrix<f64>> {
    g.vertices
        .iter()
        .map(|v| {
            let (nu, nx, ny) = (v.fx.nrows(), v.fx.ncols(), v.fzeta.ncols());
            let mut f = DMatrix::zeros(nu, nx + ny);
            f.view_mut((0, 0), (nu, nx)).copy_from(&v.fx);
            f.view_mut((0, nx), (nu, ny)).copy_from(&v.fzeta);
            f
        })
        .collect()
}

/// Asserts that two gain sets agree to `rel` relative to the largest |entry| of `b`, per vertex.
pub fn assert_gains_close(a: &Gains, b: &Gains, rel: f64, what: &str) {
    let (ga, gb) = (gain_blocks(a), gain_blocks(b));
    assert_eq!(ga.len(), gb.len(), "{what}: vertex count");
    for (l, (x, y)) in ga.iter().zip(&gb).enumerate() {
        assert_eq!(x.shape(), y.shape(), "{what}: vertex {l} shape");
        let scale = max_abs(y).max(1e-300);
        let diff = max_abs(&(x - y));
        assert!(
            diff <= rel * scale,
            "{what}: vertex {l}: max |ΔF| = {diff:e} > {rel:e} · {scale:e}"
        );
    }
}

/// Whether `text` contains `needle`, with a readable failure message.
pub fn assert_contains(text: &str, needle: &str) {
    assert!(
        text.contains(needle),
        "expected `{needle}` in the message: {text}"
    );
}
