//! Scenario files (TOML): agents, graph, design, simulation and disturbances in
//! one place. The format is documented in `docs/scenario.md`; the paper's
//! scenario ships as `scenarios/paper.toml` and is embedded as [`PAPER_TOML`].
//!
//! Unknown keys are rejected; every error names the file, the key (with the line
//! where the TOML parser knows it) and what was expected. Agents, channels and
//! vertices are 1-based in files, 0-based in the library.
//!
//! Size: over 800 lines because every key of the format is checked here, in
//! one step per section (`parse_model`, `parse_graph`, `parse_design`,
//! `parse_run`, `set_references`, …), so that all the messages a user can get
//! are in one file next to the raw types they describe.

use crate::error::{Error, Result};
use crate::estimator::{CleHeading, EstimatorKind};
use crate::graph::Graph;
use crate::model::{LpvModel, Scheduling, UnicycleParams, VertexMatrices};
use crate::prescan;
use crate::simulation::{Disturbance, SimConfig};
use crate::synthesis::{Design, Objective};
use crate::text::given;
use crate::trigger::TriggerMode;
use nalgebra::{DMatrix, DVector};
use serde::Deserialize;

/// The paper's scenario (docs/method.md §7), annotated; also the example of `etfc scenario --example`.
pub const PAPER_TOML: &str = include_str!("../../../scenarios/paper.toml");

/// A validated scenario: everything the pipeline needs.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// A short name for reports (`name` key, else the file stem).
    pub name: String,
    /// The agent model.
    pub model: LpvModel,
    /// The communication graph.
    pub graph: Graph,
    /// Synthesis parameters, with the scenario's one copy of the trigger level
    /// and filter ([`Design::loop_parameters`]).
    pub design: Design,
    /// Simulation set-up; the simulation takes σ and the filter from
    /// [`Design::loop_parameters`].
    pub sim: SimConfig,
    /// The estimators to run.
    pub estimators: Vec<EstimatorKind>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    agent: RawAgent,
    graph: RawGraph,
    #[serde(default)]
    design: RawDesign,
    #[serde(default)]
    simulation: RawSimulation,
    #[serde(default)]
    disturbance: Vec<RawDisturbance>,
    /// Message loss and delay (beyond the paper).
    #[serde(default)]
    faults: Option<crate::faults::Faults>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    model: String,
    mass: Option<f64>,
    inertia: Option<f64>,
    handle: Option<f64>,
    theta_range: Option<Vec<f64>>,
    ts: Option<f64>,
    theta_min: Option<Vec<f64>>,
    theta_max: Option<Vec<f64>>,
    form: Option<String>,
    #[serde(rename = "A")]
    a: Option<toml::Value>,
    #[serde(rename = "Bu")]
    bu: Option<toml::Value>,
    #[serde(rename = "Bw")]
    bw: Option<toml::Value>,
    #[serde(rename = "Cy")]
    cy: Option<toml::Value>,
    scheduling: Option<Vec<Vec<f64>>>,
    frame: Option<RawFrame>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrame {
    heading_rate: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGraph {
    kind: String,
    agents: i64,
    edges: Option<Vec<Vec<i64>>>,
    /// The edge list as a CSV or `.npy` file: rows `i, j` or `i, j, weight`.
    edges_file: Option<String>,
    weights: Option<Vec<f64>>,
    weight: Option<f64>,
    degree: Option<i64>,
    k: Option<i64>,
    extra: Option<i64>,
    seed: Option<u64>,
    rows: Option<i64>,
    cols: Option<i64>,
    #[serde(default)]
    normalized: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDesign {
    #[serde(default = "d_sigma")]
    sigma: f64,
    #[serde(default = "d_alpha")]
    alpha_z: f64,
    #[serde(default = "d_beta")]
    beta_z: f64,
    #[serde(default)]
    objective: Option<String>,
    decay_rate: Option<f64>,
    #[serde(default = "d_backoff")]
    backoff: f64,
    margin: Option<f64>,
    #[serde(default)]
    include_disturbance: bool,
    #[serde(default)]
    stabilize_agreement: bool,
}

fn d_sigma() -> f64 {
    1e-3
}
fn d_alpha() -> f64 {
    0.01
}
fn d_beta() -> f64 {
    0.1
}
fn d_backoff() -> f64 {
    0.3
}
fn d_tfinal() -> f64 {
    10.0
}

impl Default for RawDesign {
    fn default() -> Self {
        RawDesign {
            sigma: d_sigma(),
            alpha_z: d_alpha(),
            beta_z: d_beta(),
            objective: None,
            decay_rate: None,
            backoff: d_backoff(),
            margin: None,
            include_disturbance: false,
            stabilize_agreement: false,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSimulation {
    #[serde(default = "d_tfinal")]
    t_final: f64,
    estimators: Option<Vec<String>>,
    trigger: Option<String>,
    cle_heading: Option<String>,
    controller: Option<String>,
    reference: Option<Vec<Vec<f64>>>,
    /// `reference` as a CSV or `.npy` file (one row per agent).
    reference_file: Option<String>,
    reference_circle: Option<f64>,
    initial_state: Option<Vec<Vec<f64>>>,
    /// `initial_state` as a CSV or `.npy` file (one row per agent).
    initial_state_file: Option<String>,
    initial_heading: Option<Vec<f64>>,
    #[serde(default)]
    reference_change: Vec<RawReferenceChange>,
    /// `reference_file`, read before the graph is built (its rows counted).
    #[serde(skip)]
    reference_read: Option<crate::arrays::Array>,
    /// `initial_state_file`, read before the graph is built.
    #[serde(skip)]
    initial_state_read: Option<crate::arrays::Array>,
}

impl Default for RawSimulation {
    fn default() -> Self {
        RawSimulation {
            t_final: d_tfinal(),
            estimators: None,
            trigger: None,
            cle_heading: None,
            controller: None,
            reference: None,
            reference_file: None,
            reference_circle: None,
            initial_state: None,
            initial_state_file: None,
            initial_heading: None,
            reference_change: vec![],
            reference_read: None,
            initial_state_read: None,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReferenceChange {
    at: f64,
    reference: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDisturbance {
    agent: i64,
    channel: i64,
    value: f64,
    from: f64,
    to: f64,
}

struct Ctx<'a> {
    src: &'a str,
    /// The directory that relative array-file paths start from (the
    /// scenario file's; `None`: the working directory).
    base: Option<&'a std::path::Path>,
}

impl Ctx<'_> {
    fn err(&self, key: &str, msg: impl std::fmt::Display) -> Error {
        Error::Scenario(format!("{}: {key}: {msg}", self.src))
    }

    /// Reads the array file `file` of `key` (relative to [`Ctx::base`]).
    fn array(&self, key: &str, file: &str) -> Result<crate::arrays::Array> {
        let p = std::path::Path::new(file);
        let p = match self.base {
            Some(b) if p.is_relative() => b.join(p),
            _ => p.to_path_buf(),
        };
        crate::arrays::read_array(&p, key).map_err(|e| match e {
            Error::Scenario(m) => Error::Scenario(format!("{}: {m}", self.src)),
            Error::Io { path, source } => Error::Io {
                path: format!("{}: {key}: {path}", self.src),
                source,
            },
            other => other,
        })
    }

    /// Rows of a key given inline (taken) or as a file (not both); `read`
    /// is the file if it was read already (by [`read_row_files`]).
    fn rows_of(
        &self,
        key: &str,
        inline: &mut Option<Vec<Vec<f64>>>,
        file: &Option<String>,
        read: Option<crate::arrays::Array>,
    ) -> Result<Option<Vec<Vec<f64>>>> {
        match (inline.take(), file) {
            (Some(_), Some(_)) => Err(self.err(
                &format!("{key}_file"),
                format!("give either {key} or {key}_file, not both"),
            )),
            (Some(r), None) => Ok(Some(r)),
            (None, Some(f)) => {
                let a = match read {
                    Some(a) => a,
                    None => self.array(&format!("{key}_file"), f)?,
                };
                Ok(Some(a.into_rows()))
            }
            (None, None) => Ok(None),
        }
    }
}

/// A TOML error as a message: the parser's text with long quoted lines cut
/// around the error's column, and serde's Rust type names in plain words.
fn toml_error(text: &str, src: &str, e: &toml::de::Error) -> Error {
    let column = e.span().map(|sp| {
        let at = sp.start.min(text.len());
        let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
        text.get(line_start..at).map_or(0, |l| l.chars().count()) + 1
    });
    let msg = e.to_string();
    let msg = msg
        .trim_end()
        .replace("expected i64", "expected an integer")
        .replace("expected u64", "expected a non-negative integer")
        .replace("expected f64", "expected a number");
    Error::Scenario(format!(
        "{src}: {}",
        crate::text::cut_long_lines(&msg, column)
    ))
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// A matrix from rows of numbers.
fn parse_matrix(ctx: &Ctx<'_>, key: &str, v: &toml::Value) -> Result<DMatrix<f64>> {
    let rows = v
        .as_array()
        .ok_or_else(|| ctx.err(key, "expected a matrix: an array of rows of numbers"))?;
    if rows.is_empty() {
        return Err(ctx.err(key, "the matrix has no rows"));
    }
    let mut data: Vec<Vec<f64>> = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let r = r
            .as_array()
            .ok_or_else(|| ctx.err(key, format!("row {} is not an array of numbers", i + 1)))?;
        let mut row = Vec::new();
        for (j, x) in r.iter().enumerate() {
            let x = number(x).ok_or_else(|| {
                ctx.err(key, format!("entry ({}, {}) is not a number", i + 1, j + 1))
            })?;
            if !x.is_finite() {
                return Err(ctx.err(key, format!("entry ({}, {}) is not finite", i + 1, j + 1)));
            }
            row.push(x);
        }
        if let Some(first) = data.first() {
            if first.len() != row.len() {
                return Err(ctx.err(
                    key,
                    format!(
                        "row {} has {} entries, row 1 has {}",
                        i + 1,
                        row.len(),
                        first.len()
                    ),
                ));
            }
        }
        data.push(row);
    }
    let (nr, nc) = (data.len(), data[0].len());
    Ok(DMatrix::from_fn(nr, nc, |i, j| data[i][j]))
}

/// One matrix (the same everywhere) or a list of matrices; the flag says
/// which was written (a list of one matrix is a list, not a single matrix).
fn parse_matrices(ctx: &Ctx<'_>, key: &str, v: &toml::Value) -> Result<(Vec<DMatrix<f64>>, bool)> {
    let is_list = v
        .as_array()
        .and_then(|a| a.first())
        .and_then(|r| r.as_array())
        .and_then(|r| r.first())
        .is_some_and(|x| x.is_array());
    if is_list {
        let list = v.as_array().expect("checked");
        let ms = list
            .iter()
            .enumerate()
            .map(|(l, m)| parse_matrix(ctx, &format!("{key}[{}]", l + 1), m))
            .collect::<Result<Vec<_>>>()?;
        Ok((ms, true))
    } else {
        Ok((vec![parse_matrix(ctx, key, v)?], false))
    }
}

fn rows_f64(ctx: &Ctx<'_>, key: &str, rows: &[Vec<f64>]) -> Result<()> {
    for (i, r) in rows.iter().enumerate() {
        if let Some(j) = r.iter().position(|x| !x.is_finite()) {
            return Err(ctx.err(key, format!("row {}, entry {} is not finite", i + 1, j + 1)));
        }
    }
    Ok(())
}

/// Maps a model-construction error to one that names `[agent]`.
fn agent_error(ctx: &Ctx<'_>, e: Error) -> Error {
    match e {
        Error::Model(m) => ctx.err("[agent]", m),
        other => other,
    }
}

fn parse_model(ctx: &Ctx<'_>, a: &RawAgent) -> Result<LpvModel> {
    match a.model.as_str() {
        "unicycle" => parse_unicycle(ctx, a),
        "lpv" => parse_lpv(ctx, a),
        other => Err(ctx.err(
            "[agent].model",
            format!("unknown model `{other}` (expected unicycle or lpv)"),
        )),
    }
}

/// `model = "unicycle"`: the paper's agent with the given (or default) parameters.
fn parse_unicycle(ctx: &Ctx<'_>, a: &RawAgent) -> Result<LpvModel> {
    let lpv_keys = [
        ("theta_min", a.theta_min.is_some()),
        ("theta_max", a.theta_max.is_some()),
        ("form", a.form.is_some()),
        ("A", a.a.is_some()),
        ("Bu", a.bu.is_some()),
        ("Bw", a.bw.is_some()),
        ("Cy", a.cy.is_some()),
        ("scheduling", a.scheduling.is_some()),
        ("frame", a.frame.is_some()),
    ];
    if let Some((k, _)) = lpv_keys.iter().find(|(_, set)| *set) {
        return Err(ctx.err(
            &format!("[agent].{k}"),
            "is a key of model = \"lpv\"; the unicycle takes mass, inertia, handle, \
             theta_range, ts",
        ));
    }
    let d = UnicycleParams::default();
    let range = match &a.theta_range {
        None => d.theta_range,
        Some(r) if r.len() == 2 => [r[0], r[1]],
        Some(r) => {
            return Err(ctx.err(
                "[agent].theta_range",
                format!("expected [min, max] (2 numbers), got {} numbers", r.len()),
            ))
        }
    };
    if !(range[0] < range[1]) {
        return Err(ctx.err(
            "[agent].theta_range",
            format!("min ({}) must be < max ({})", range[0], range[1]),
        ));
    }
    let p = UnicycleParams {
        mass: a.mass.unwrap_or(d.mass),
        inertia: a.inertia.unwrap_or(d.inertia),
        handle: a.handle.unwrap_or(d.handle),
        theta_range: range,
        ts: a.ts.unwrap_or(d.ts),
    };
    if !(p.ts > 0.0 && p.ts.is_finite()) {
        return Err(ctx.err("[agent].ts", format!("must be > 0 (got {})", given(p.ts))));
    }
    LpvModel::unicycle(&p).map_err(|e| agent_error(ctx, e))
}

/// `model = "lpv"`: matrices given per vertex or in affine form.
fn parse_lpv(ctx: &Ctx<'_>, a: &RawAgent) -> Result<LpvModel> {
    let unicycle_keys = [
        ("mass", a.mass.is_some()),
        ("inertia", a.inertia.is_some()),
        ("handle", a.handle.is_some()),
        ("theta_range", a.theta_range.is_some()),
    ];
    if let Some((k, _)) = unicycle_keys.iter().find(|(_, set)| *set) {
        return Err(ctx.err(
            &format!("[agent].{k}"),
            "is a key of model = \"unicycle\"; an lpv agent takes ts, theta_min, \
             theta_max, form, A, Bu, Bw, Cy, scheduling, frame",
        ));
    }
    let ts =
        a.ts.ok_or_else(|| ctx.err("[agent].ts", "missing (sampling time [s])"))?;
    if !(ts > 0.0 && ts.is_finite()) {
        return Err(ctx.err("[agent].ts", format!("must be > 0 (got {})", given(ts))));
    }
    let (tmin, tmax) = theta_box(ctx, a)?;
    let nth = tmin.len();
    let affine = match a.form.as_deref() {
        None | Some("vertex") => false,
        Some("affine") => true,
        Some(f) => {
            return Err(ctx.err(
                "[agent].form",
                format!("unknown form `{f}` (expected vertex or affine)"),
            ))
        }
    };
    let terms = LpvTerms { nth, affine };
    let (am, bum, bwm, cym) = (
        terms.get(ctx, "A", &a.a)?,
        terms.get(ctx, "Bu", &a.bu)?,
        terms.get(ctx, "Bw", &a.bw)?,
        terms.get(ctx, "Cy", &a.cy)?,
    );
    let nx = am[0].nrows();
    for (l, m) in am.iter().enumerate() {
        if m.nrows() != m.ncols() || m.nrows() != nx {
            return Err(ctx.err(
                "[agent].A",
                format!(
                    "matrix {} is {}×{}: A must be square nx × nx (nx = {nx} from the first)",
                    l + 1,
                    m.nrows(),
                    m.ncols()
                ),
            ));
        }
    }
    let c_theta = scheduling_matrix(ctx, a, nth, nx)?;
    let frame = a
        .frame
        .as_ref()
        .map(|f| DVector::from_vec(f.heading_rate.clone()));
    let terms: Vec<VertexMatrices> = (0..terms.count())
        .map(|l| VertexMatrices {
            a: am[l].clone(),
            bu: bum[l].clone(),
            bw: bwm[l].clone(),
            cy: cym[l].clone(),
        })
        .collect();
    let model = if affine {
        LpvModel::from_affine(ts, tmin, tmax, terms, c_theta, frame)
    } else {
        LpvModel::from_vertices(ts, tmin, tmax, terms, c_theta, frame)
    };
    model.map_err(|e| agent_error(ctx, e))
}

/// `theta_min`, `theta_max`: present, as long as each other, min < max, at most 8 entries.
fn theta_box(ctx: &Ctx<'_>, a: &RawAgent) -> Result<(Vec<f64>, Vec<f64>)> {
    let tmin = a
        .theta_min
        .clone()
        .ok_or_else(|| ctx.err("[agent].theta_min", "missing"))?;
    let tmax = a
        .theta_max
        .clone()
        .ok_or_else(|| ctx.err("[agent].theta_max", "missing"))?;
    if tmin.is_empty() {
        return Err(ctx.err("[agent].theta_min", "needs at least one entry"));
    }
    if tmin.len() != tmax.len() {
        return Err(ctx.err(
            "[agent].theta_max",
            format!("has {} entries, theta_min has {}", tmax.len(), tmin.len()),
        ));
    }
    for j in 0..tmin.len() {
        if !(tmin[j] < tmax[j]) {
            return Err(ctx.err(
                "[agent].theta_min",
                format!(
                    "entry {}: theta_min ({}) must be < theta_max ({})",
                    j + 1,
                    tmin[j],
                    tmax[j]
                ),
            ));
        }
    }
    if tmin.len() > 8 {
        return Err(ctx.err(
            "[agent].theta_min",
            format!(
                "{} scheduling variables: at most 8 are supported",
                tmin.len()
            ),
        ));
    }
    Ok((tmin, tmax))
}

/// How many matrices an lpv agent's `A`, `Bu`, `Bw`, `Cy` each take.
struct LpvTerms {
    /// nθ, the number of scheduling variables.
    nth: usize,
    /// `form = "affine"` (M0 + Σ θ_j M_j) rather than one matrix per vertex.
    affine: bool,
}

impl LpvTerms {
    fn count(&self) -> usize {
        if self.affine {
            self.nth + 1
        } else {
            1 << self.nth
        }
    }

    /// The matrices of `[agent].key`: a list of [`LpvTerms::count`], or one
    /// matrix that does not depend on θ.
    fn get(&self, ctx: &Ctx<'_>, key: &str, v: &Option<toml::Value>) -> Result<Vec<DMatrix<f64>>> {
        let count = self.count();
        let v = v
            .as_ref()
            .ok_or_else(|| ctx.err(&format!("[agent].{key}"), "missing"))?;
        let (ms, is_list) = parse_matrices(ctx, &format!("[agent].{key}"), v)?;
        if !is_list {
            // Independent of θ: the same at every vertex (zero affine terms).
            let m = ms[0].clone();
            return Ok((0..count)
                .map(|l| {
                    if self.affine && l > 0 {
                        DMatrix::zeros(m.nrows(), m.ncols())
                    } else {
                        m.clone()
                    }
                })
                .collect());
        }
        if ms.len() != count {
            let nth = self.nth;
            let what = if self.affine {
                format!("{count} matrices [M0, M1, …] (affine form, nθ = {nth})")
            } else {
                format!("{count} matrices (one per vertex, nθ = {nth})")
            };
            return Err(ctx.err(
                &format!("[agent].{key}"),
                format!(
                    "is a list of {} {}, expected {what} (or one matrix, \
                     written without the outer list, when it does not depend on θ)",
                    ms.len(),
                    if ms.len() == 1 { "matrix" } else { "matrices" }
                ),
            ));
        }
        Ok(ms)
    }
}

/// `scheduling`: the nθ × nx matrix C_θ of θ = C_θ x.
fn scheduling_matrix(ctx: &Ctx<'_>, a: &RawAgent, nth: usize, nx: usize) -> Result<DMatrix<f64>> {
    let sched = a
        .scheduling
        .clone()
        .ok_or_else(|| ctx.err("[agent].scheduling", "missing (rows of C_θ, θ = C_θ x)"))?;
    rows_f64(ctx, "[agent].scheduling", &sched)?;
    if sched.len() != nth || sched.iter().any(|r| r.len() != nx) {
        return Err(ctx.err(
            "[agent].scheduling",
            format!("expected {nth} row(s) of nx = {nx} numbers (C_θ is nθ × nx)"),
        ));
    }
    Ok(DMatrix::from_fn(nth, nx, |i, j| sched[i][j]))
}

fn parse_graph(ctx: &Ctx<'_>, g: &RawGraph) -> Result<Graph> {
    let n = check_graph_keys(ctx, g)?;
    let wrap = |e: Error| match e {
        Error::Graph(m) => ctx.err("[graph]", m),
        Error::Limit(m) => Error::Limit(format!("{}: [graph]: {m}", ctx.src)),
        other => other,
    };
    let graph = build_graph(ctx, g, n, wrap)?;
    let graph = if g.normalized {
        graph.normalized()
    } else {
        graph
    };
    match g.weight {
        Some(w) => graph.scaled(w).map_err(|e| match e {
            Error::Graph(m) => ctx.err("[graph].weight", m),
            o => o,
        }),
        None => Ok(graph),
    }
}

/// The number of agents, and that every key given belongs to the graph's kind.
fn check_graph_keys(ctx: &Ctx<'_>, g: &RawGraph) -> Result<usize> {
    if g.agents < 2 {
        return Err(ctx.err(
            "[graph].agents",
            format!("a formation needs N ≥ 2 agents (got {})", g.agents),
        ));
    }
    if g.agents > 10_000_000 {
        return Err(ctx.err("[graph].agents", format!("{} agents is too many", g.agents)));
    }
    if g.kind != "edges" && (g.edges.is_some() || g.edges_file.is_some() || g.weights.is_some()) {
        return Err(ctx.err(
            if g.edges.is_some() {
                "[graph].edges"
            } else if g.edges_file.is_some() {
                "[graph].edges_file"
            } else {
                "[graph].weights"
            },
            format!(
                "edges/weights are only for kind = \"edges\" (kind is \"{}\")",
                g.kind
            ),
        ));
    }
    let family_keys = [
        ("degree", g.degree.is_some(), &["random-regular"][..]),
        ("k", g.k.is_some(), &["k-nearest"][..]),
        ("extra", g.extra.is_some(), &["k-nearest"][..]),
        (
            "seed",
            g.seed.is_some(),
            &["random-regular", "k-nearest"][..],
        ),
        ("rows", g.rows.is_some(), &["torus", "grid"][..]),
        ("cols", g.cols.is_some(), &["torus", "grid"][..]),
    ];
    for (key, set, kinds) in family_keys {
        if set && !kinds.contains(&g.kind.as_str()) {
            return Err(ctx.err(
                &format!("[graph].{key}"),
                format!(
                    "is only for kind = {} (kind is \"{}\")",
                    kinds.join(" or "),
                    g.kind
                ),
            ));
        }
    }
    Ok(g.agents as usize)
}

/// A positive count key that the graph's kind needs.
fn need_count(ctx: &Ctx<'_>, g: &RawGraph, v: Option<i64>, key: &str, what: &str) -> Result<usize> {
    match v {
        None => Err(ctx.err(
            &format!("[graph].{key}"),
            format!("missing for kind = \"{}\" ({what})", g.kind),
        )),
        Some(x) if x >= 1 => Ok(x as usize),
        Some(x) => Err(ctx.err(&format!("[graph].{key}"), format!("must be ≥ 1 (got {x})"))),
    }
}

/// The graph of `kind`; errors of the graph constructors go through `wrap`,
/// errors in the keys are returned as they are.
fn build_graph(
    ctx: &Ctx<'_>,
    g: &RawGraph,
    n: usize,
    wrap: impl Fn(Error) -> Error,
) -> Result<Graph> {
    let graph = match g.kind.as_str() {
        "complete" => Graph::complete(n),
        "ring" => Graph::ring(n),
        "path" => Graph::path(n),
        "star" => Graph::star(n),
        "random-regular" => {
            let d = need_count(ctx, g, g.degree, "degree", "the degree d of every agent")?;
            Graph::random_regular(n, d, g.seed.unwrap_or(1))
        }
        "k-nearest" => {
            let k = need_count(ctx, g, g.k, "k", "neighbors on each side of the ring")?;
            let extra = match g.extra {
                None => 0,
                Some(e) if e >= 0 => e as usize,
                Some(e) => {
                    return Err(ctx.err("[graph].extra", format!("must be ≥ 0 (got {e})")))
                }
            };
            Graph::k_nearest(n, k, extra, g.seed.unwrap_or(1))
        }
        "torus" | "grid" => {
            let rows = need_count(ctx, g, g.rows, "rows", "rows of the 2-D lattice")?;
            let cols = need_count(ctx, g, g.cols, "cols", "columns of the 2-D lattice")?;
            if rows.checked_mul(cols) != Some(n) {
                return Err(ctx.err(
                    "[graph].agents",
                    format!("a {rows}×{cols} {} has {} agents, but agents = {n}", g.kind, rows.saturating_mul(cols)),
                ));
            }
            if g.kind == "torus" {
                Graph::torus(rows, cols)
            } else {
                Graph::grid(rows, cols)
            }
        }
        "edges" if g.edges_file.is_some() => {
            let list = edges_from_file(ctx, g, n)?;
            Graph::from_weighted_edges(n, &list)
        }
        "edges" => {
            let list = edges_inline(ctx, g, n)?;
            Graph::from_weighted_edges(n, &list)
        }
        other => {
            return Err(ctx.err(
                "[graph].kind",
                format!("unknown kind `{other}` (expected complete, ring, path, star, edges, random-regular, k-nearest, torus or grid)"),
            ))
        }
    };
    graph.map_err(wrap)
}

/// `edges_file`: rows `i, j` or `i, j, weight`, agents 1-based; the array is
/// freed before the graph is built.
fn edges_from_file(ctx: &Ctx<'_>, g: &RawGraph, n: usize) -> Result<Vec<(usize, usize, f64)>> {
    if g.edges.is_some() || g.weights.is_some() {
        return Err(ctx.err(
            "[graph].edges_file",
            "give either edges (and weights) or edges_file, not both",
        ));
    }
    let key = "[graph].edges_file";
    let a = ctx.array(key, g.edges_file.as_deref().expect("checked"))?;
    if a.rows > 0 && !(a.cols == 2 || a.cols == 3) {
        return Err(ctx.err(
            key,
            format!(
                "has {} columns, expected i, j or i, j, weight (agents 1..N)",
                a.cols
            ),
        ));
    }
    let mut list = Vec::with_capacity(a.rows);
    for k in 0..a.rows {
        let r = a.row(k);
        for &v in &r[..2] {
            if !(v.fract() == 0.0 && v >= 1.0 && v <= g.agents as f64) {
                return Err(ctx.err(
                    key,
                    format!("edge {} names agent {v}; agents are 1..{n}", k + 1),
                ));
            }
        }
        let w = if a.cols == 3 { r[2] } else { 1.0 };
        list.push((r[0] as usize - 1, r[1] as usize - 1, w));
    }
    Ok(list)
}

/// `edges` (pairs, 1-based) and their optional `weights`.
fn edges_inline(ctx: &Ctx<'_>, g: &RawGraph, n: usize) -> Result<Vec<(usize, usize, f64)>> {
    let edges = g.edges.as_ref().ok_or_else(|| {
        ctx.err(
            "[graph].edges",
            "missing for kind = \"edges\" (or give edges_file)",
        )
    })?;
    let weights = match &g.weights {
        Some(w) if w.len() != edges.len() => {
            return Err(ctx.err(
                "[graph].weights",
                format!(
                    "has {} entries but there are {} edges",
                    w.len(),
                    edges.len()
                ),
            ))
        }
        Some(w) => w.clone(),
        None => vec![1.0; edges.len()],
    };
    let mut list = Vec::with_capacity(edges.len());
    for (k, e) in edges.iter().enumerate() {
        if e.len() != 2 {
            return Err(ctx.err(
                "[graph].edges",
                format!(
                    "edge {} has {} entries, expected a pair [i, j]",
                    k + 1,
                    e.len()
                ),
            ));
        }
        for &a in e {
            if a < 1 || a > g.agents {
                return Err(ctx.err(
                    "[graph].edges",
                    format!("edge {} names agent {a}; agents are 1..{n}", k + 1),
                ));
            }
        }
        list.push(((e[0] - 1) as usize, (e[1] - 1) as usize, weights[k]));
    }
    Ok(list)
}

fn parse_enum<T: std::str::FromStr>(
    ctx: &Ctx<'_>,
    key: &str,
    v: &Option<String>,
    allowed: &str,
) -> Result<Option<T>> {
    match v {
        None => Ok(None),
        Some(s) => s
            .parse::<T>()
            .map(Some)
            .map_err(|_| ctx.err(key, format!("unknown value `{s}` (expected {allowed})"))),
    }
}

struct Named<T>(T);
macro_rules! named_enum {
    ($t:ty, $($name:literal => $v:expr),*) => {
        impl std::str::FromStr for Named<$t> {
            type Err = ();
            fn from_str(s: &str) -> std::result::Result<Self, ()> {
                match s { $($name => Ok(Named($v)),)* _ => Err(()) }
            }
        }
    };
}
named_enum!(TriggerMode, "single-pass" => TriggerMode::SinglePass, "fixpoint" => TriggerMode::Fixpoint);
named_enum!(CleHeading, "published" => CleHeading::Published, "estimate" => CleHeading::Estimate);
named_enum!(Scheduling, "clamp" => Scheduling::Clamp, "extrapolate" => Scheduling::Extrapolate);

impl Scenario {
    /// The built-in paper scenario (docs/method.md §7).
    pub fn paper() -> Scenario {
        Scenario::from_toml_str(PAPER_TOML, "scenarios/paper.toml")
            .expect("the embedded paper scenario is valid")
    }

    /// Reads and validates a scenario file (`-` reads standard input), at most
    /// [`crate::limits::max_input_bytes`] bytes.
    pub fn from_file(path: &std::path::Path) -> Result<Scenario> {
        let text = crate::limits::read_input(path, "scenario file")?;
        let base = path.parent().filter(|_| path.as_os_str() != "-");
        let mut s = Scenario::parse(&text, &path.display().to_string(), base)?;
        if s.name.is_empty() && path.as_os_str() == "-" {
            s.name = "stdin".into();
        } else if s.name.is_empty() {
            s.name = path
                .file_stem()
                .map_or("scenario".into(), |x| x.to_string_lossy().into_owned());
        }
        Ok(s)
    }

    /// Parses and validates scenario text; `src` names it in errors. Array
    /// files it references (`reference_file`, …) are read relative to the
    /// working directory.
    pub fn from_toml_str(text: &str, src: &str) -> Result<Scenario> {
        Scenario::parse(text, src, None)
    }

    /// [`Scenario::from_toml_str`] with array files relative to `base`.
    /// The sections are read in file order; each step names the keys it checks.
    fn parse(text: &str, src: &str, base: Option<&std::path::Path>) -> Result<Scenario> {
        let ctx = Ctx { src, base };
        let (mut raw, taken) = parse_toml(text, src)?;
        let model = parse_model(&ctx, &raw.agent)?;
        // Per-agent rows, inline or in files, are counted against
        // `[graph].agents` before anything of size N (graph, default rows) is
        // built: a wrong count in a 10^7-agent scenario is an error in
        // milliseconds, not gigabytes.
        if let Ok(n) = check_graph_keys(&ctx, &raw.graph) {
            count_inline_rows(&ctx, &raw.simulation, &taken, n)?;
            read_row_files(&ctx, &mut raw.simulation, n)?;
        }
        taken.fill(&mut raw.simulation);
        let graph = parse_graph(&ctx, &raw.graph)?;
        let design = parse_design(&ctx, &raw.design)?;
        let s = &mut raw.simulation;
        let estimators = parse_estimators(&ctx, s, &graph)?;
        let n = graph.n();
        let mut sim = parse_run(&ctx, s, &model, n)?;
        set_references(&ctx, s, &model, n, &mut sim)?;
        set_initial_state(&ctx, s, &model, n, &mut sim)?;
        set_reference_changes(&ctx, s, &model, n, &mut sim)?;
        set_disturbances(&ctx, &raw.disturbance, s.t_final, &model, n, &mut sim)?;
        if let Some(f) = raw.faults {
            f.validate().map_err(|e| {
                let m = e.to_string();
                let m = m.split_once(": ").map_or(m.as_str(), |x| x.1).to_string();
                ctx.err("[faults]", m)
            })?;
            sim.faults = f;
        }
        Ok(Scenario {
            // Control characters escaped and long names cut: the name is
            // printed on terminals and written into SVG titles.
            name: raw
                .name
                .as_deref()
                .map(crate::text::escape)
                .unwrap_or_default(),
            model,
            graph,
            design,
            sim,
            estimators,
        })
    }
}

/// The per-agent arrays the scan took out of the text (empty when it took
/// nothing).
struct Taken(prescan::Prescan);

impl Taken {
    /// Puts the taken rows where `toml` parsed their empty placeholders.
    fn fill(self, s: &mut RawSimulation) {
        let t = self.0;
        if let Some(r) = t.reference {
            s.reference = Some(r.into_rows());
        }
        if let Some(r) = t.initial_state {
            s.initial_state = Some(r.into_rows());
        }
        if let Some(h) = t.initial_heading {
            s.initial_heading = Some(h);
        }
        for (rc, rows) in s.reference_change.iter_mut().zip(t.changes) {
            if let Some(r) = rows {
                rc.reference = r.into_rows();
            }
        }
    }

    /// Whether every taken array has its placeholder, an empty array, in
    /// what `toml` parsed (a layout the scan misread has not).
    fn placed(&self, s: &RawSimulation) -> bool {
        let t = &self.0;
        let empty = |v: &Option<Vec<Vec<f64>>>| v.as_ref().is_some_and(Vec::is_empty);
        (t.reference.is_none() || empty(&s.reference))
            && (t.initial_state.is_none() || empty(&s.initial_state))
            && (t.initial_heading.is_none()
                || s.initial_heading.as_ref().is_some_and(Vec::is_empty))
            && (t.changes.iter().all(Option::is_none)
                || (t.changes.len() == s.reference_change.len()
                    && t.changes
                        .iter()
                        .zip(&s.reference_change)
                        .all(|(c, rc)| c.is_none() || rc.reference.is_empty())))
    }
}

/// `toml`'s message `msg` quotes the line of byte `at` of the text it parsed,
/// `parsed`; where the scan blanked an array on that line, the user's line of
/// `original` is quoted instead (blanking keeps every byte offset).
fn unblank(msg: String, parsed: &str, original: &str, at: usize) -> String {
    match (line_at(parsed, at), line_at(original, at)) {
        (Some(p), Some(o)) if p != o && !p.trim().is_empty() => {
            msg.replacen(&format!(" | {p}"), &format!(" | {o}"), 1)
        }
        _ => msg,
    }
}

/// The line of `t` that holds byte `at` (without its newline).
fn line_at(t: &str, at: usize) -> Option<&str> {
    let at = at.min(t.len());
    let b = t.as_bytes();
    let start = b[..at]
        .iter()
        .rposition(|&c| c == b'\n')
        .map_or(0, |i| i + 1);
    let end = b[at..]
        .iter()
        .position(|&c| c == b'\n')
        .map_or(t.len(), |i| at + i);
    t.get(start..end)
}

/// The TOML parse: the scan of [`prescan`] first (the per-agent arrays taken
/// out in memory proportional to their numbers), then the estimate of what
/// parsing the rest takes checked against [`crate::limits::memory_budget`],
/// then `toml` on the rest.
fn parse_toml(text: &str, src: &str) -> Result<(RawScenario, Taken)> {
    let mut pre = prescan::scan(text);
    crate::limits::check_memory(
        &format!(
            "{src}: parsing its {} of TOML",
            crate::limits::human_bytes(text.len() as f64)
        ),
        pre.parse_bytes,
        "per-agent rows belong in reference_file / initial_state_file (CSV or .npy, read in \
         memory proportional to the data), long edge lists in [graph].edges_file",
    )?;
    let Some(rest) = pre.text.take() else {
        let raw = toml::from_str(text).map_err(|e| toml_error(text, src, &e))?;
        return Ok((raw, Taken(pre)));
    };
    let raw: RawScenario = toml::from_str(&rest).map_err(|e| {
        let Error::Scenario(m) = toml_error(&rest, src, &e) else {
            unreachable!("toml_error gives Error::Scenario")
        };
        Error::Scenario(unblank(m, &rest, text, e.span().map_or(0, |sp| sp.start)))
    })?;
    drop(rest);
    let taken = Taken(pre);
    if taken.placed(&raw.simulation) {
        return Ok((raw, taken));
    }
    // Not where the scan thought: `toml` reads the whole text.
    let raw = toml::from_str(text).map_err(|e| toml_error(text, src, &e))?;
    Ok((raw, Taken(prescan::Prescan::default())))
}

/// `[design]`, validated.
fn parse_design(ctx: &Ctx<'_>, d: &RawDesign) -> Result<Design> {
    let objective = parse_enum::<Objective>(
        ctx,
        "[design].objective",
        &d.objective,
        "centered, feasibility or min-gamma",
    )?
    .unwrap_or_default();
    let design = Design {
        sigma: d.sigma,
        alpha_z: d.alpha_z,
        beta_z: d.beta_z,
        objective,
        decay_rate: d.decay_rate,
        backoff: d.backoff,
        margin: d.margin,
        include_disturbance: d.include_disturbance,
        stabilize_agreement: d.stabilize_agreement,
        ..Design::default()
    };
    design.validate().map_err(|e| match e {
        Error::Design { name, message } => ctx.err(&format!("[design].{name}"), message),
        o => o,
    })?;
    Ok(design)
}

/// `[simulation].estimators` (duplicates dropped), or the default for the graph:
/// all three on a complete graph, ZOH and OLE otherwise.
fn parse_estimators(ctx: &Ctx<'_>, s: &RawSimulation, graph: &Graph) -> Result<Vec<EstimatorKind>> {
    let estimators = match &s.estimators {
        Some(list) => {
            if list.is_empty() {
                return Err(ctx.err("[simulation].estimators", "the list is empty"));
            }
            let mut out = Vec::new();
            for e in list {
                let k: EstimatorKind = e
                    .parse()
                    .map_err(|m: String| ctx.err("[simulation].estimators", m))?;
                if !out.contains(&k) {
                    out.push(k);
                }
            }
            out
        }
        None if graph.is_complete() => EstimatorKind::ALL.to_vec(),
        None => vec![EstimatorKind::Zoh, EstimatorKind::Ole],
    };
    if estimators.contains(&EstimatorKind::Cle) && !graph.is_complete() {
        return Err(ctx.err(
            "[simulation].estimators",
            "cle (closed-loop estimation) needs kind = \"complete\": every agent simulates \
             the whole network; remove cle or use a complete graph",
        ));
    }
    Ok(estimators)
}

/// The run itself: trigger, CLE heading, controller scheduling and `t_final`
/// (σ and the filter stay in the design).
fn parse_run(ctx: &Ctx<'_>, s: &RawSimulation, model: &LpvModel, n: usize) -> Result<SimConfig> {
    let trigger = parse_enum::<Named<TriggerMode>>(
        ctx,
        "[simulation].trigger",
        &s.trigger,
        "single-pass or fixpoint",
    )?
    .map_or(TriggerMode::Fixpoint, |n| n.0);
    let cle_heading = parse_enum::<Named<CleHeading>>(
        ctx,
        "[simulation].cle_heading",
        &s.cle_heading,
        "published or estimate",
    )?
    .map_or(CleHeading::Estimate, |n| n.0);
    let controller = parse_enum::<Named<Scheduling>>(
        ctx,
        "[simulation].controller",
        &s.controller,
        "clamp or extrapolate",
    )?
    .map_or(Scheduling::Clamp, |n| n.0);
    if !(s.t_final.is_finite() && s.t_final > 0.0) {
        return Err(ctx.err(
            "[simulation].t_final",
            format!("must be > 0 (got {})", given(s.t_final)),
        ));
    }
    if s.t_final / model.ts > 1e8 {
        return Err(ctx.err(
            "[simulation].t_final",
            format!(
                "{} s at Ts = {} s is more than 1e8 steps",
                given(s.t_final),
                given(model.ts)
            ),
        ));
    }
    // The per-agent rows (references, initial states, headings), before they
    // are built: two row vectors per agent (24 B each, one allocation of at
    // least 16 B of overhead each) and their numbers.
    let row_bytes = 2.0 * (24.0 + 16.0) + 8.0 * (model.nx() + model.ny() + 1) as f64;
    crate::limits::check_memory(
        &format!("[simulation]: the per-agent rows of {n} agents"),
        n as f64 * row_bytes,
        "use fewer agents",
    )?;
    let mut sim = SimConfig::new(n, model, s.t_final);
    sim.trigger = trigger;
    sim.cle_heading = cle_heading;
    sim.controller = controller;
    Ok(sim)
}

/// The inline per-agent arrays of `[simulation]` (parsed, or `taken` out of
/// the text by the scan) have one row (or number) per agent (`n`); their
/// values are checked later, by [`check_rows`].
fn count_inline_rows(ctx: &Ctx<'_>, s: &RawSimulation, taken: &Taken, n: usize) -> Result<()> {
    let t = &taken.0;
    let changes = s.reference_change.iter().enumerate().map(|(c, rc)| {
        let rows = t.changes.get(c).and_then(Option::as_ref);
        (
            format!("[[simulation.reference_change]] {}.reference", c + 1),
            Some(rows.map_or(rc.reference.len(), prescan::Rows::len)),
        )
    });
    let counts = [
        (
            "[simulation].reference".to_string(),
            (t.reference.as_ref().map(prescan::Rows::len)).or(s.reference.as_ref().map(Vec::len)),
        ),
        (
            "[simulation].initial_state".to_string(),
            (t.initial_state.as_ref().map(prescan::Rows::len))
                .or(s.initial_state.as_ref().map(Vec::len)),
        ),
    ]
    .into_iter()
    .chain(changes);
    for (key, rows) in counts {
        if let Some(r) = rows.filter(|&r| r != n) {
            return Err(row_count_error(ctx, &key, r, n));
        }
    }
    let heading = t.initial_heading.as_ref().or(s.initial_heading.as_ref());
    match heading {
        Some(h) if h.len() != n => Err(heading_error(ctx, h.len(), n)),
        _ => Ok(()),
    }
}

/// `reference_file` and `initial_state_file` (when given alone), read and
/// their rows counted against `n` before the graph is built, with the
/// message of the inline rows; the arrays are kept for [`set_references`]
/// and [`set_initial_state`]. The input limit caps each read.
fn read_row_files(ctx: &Ctx<'_>, s: &mut RawSimulation, n: usize) -> Result<()> {
    let files = [
        (
            "[simulation].reference",
            s.reference.is_none(),
            &s.reference_file,
            &mut s.reference_read,
        ),
        (
            "[simulation].initial_state",
            s.initial_state.is_none(),
            &s.initial_state_file,
            &mut s.initial_state_read,
        ),
    ];
    for (key, alone, file, read) in files {
        let Some(f) = file.as_deref().filter(|_| alone) else {
            continue;
        };
        let a = ctx.array(&format!("{key}_file"), f)?;
        if a.rows != n {
            return Err(row_count_error(ctx, key, a.rows, n));
        }
        *read = Some(a);
    }
    Ok(())
}

/// `key` has `rows` rows where one per agent (`n`) is expected.
fn row_count_error(ctx: &Ctx<'_>, key: &str, rows: usize, n: usize) -> Error {
    ctx.err(
        key,
        format!("has {rows} rows, expected one per agent (N = {n})"),
    )
}

/// `initial_heading` is not `n` finite numbers (it has `len`).
fn heading_error(ctx: &Ctx<'_>, len: usize, n: usize) -> Error {
    ctx.err(
        "[simulation].initial_heading",
        format!("expected {n} finite numbers (one per agent), got {len}"),
    )
}

/// Rows of `key`: finite, one per agent (`n`), each `width` (`what`) long.
fn check_rows(
    ctx: &Ctx<'_>,
    key: &str,
    rows: &[Vec<f64>],
    n: usize,
    width: usize,
    what: &str,
) -> Result<()> {
    rows_f64(ctx, key, rows)?;
    if rows.len() != n {
        return Err(row_count_error(ctx, key, rows.len(), n));
    }
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != width) {
        return Err(ctx.err(
            key,
            format!(
                "row of agent {} has {} values, expected {what} = {width}",
                i + 1,
                r.len()
            ),
        ));
    }
    Ok(())
}

/// `reference` / `reference_file`, or `reference_circle`.
fn set_references(
    ctx: &Ctx<'_>,
    s: &mut RawSimulation,
    model: &LpvModel,
    n: usize,
    sim: &mut SimConfig,
) -> Result<()> {
    // Given rows replace the default rows: free them first, so that the peak
    // memory is the given rows, not both.
    let rows_given = s.reference.is_some() || s.reference_file.is_some();
    if rows_given {
        sim.references = Vec::new();
    }
    let read = s.reference_read.take();
    let reference = ctx.rows_of(
        "[simulation].reference",
        &mut s.reference,
        &s.reference_file,
        read,
    )?;
    if let Some(r) = reference {
        check_rows(ctx, "[simulation].reference", &r, n, model.ny(), "ny")?;
        sim.references = r;
    }
    if let Some(radius) = s.reference_circle {
        if rows_given {
            return Err(ctx.err(
                "[simulation].reference_circle",
                "give either reference or reference_circle, not both",
            ));
        }
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(ctx.err(
                "[simulation].reference_circle",
                format!("the radius must be finite and ≥ 0 (got {})", given(radius)),
            ));
        }
        if model.ny() < 2 {
            return Err(ctx.err(
                "[simulation].reference_circle",
                format!(
                    "places agents on a circle in the first two outputs, but ny = {}",
                    model.ny()
                ),
            ));
        }
        for (i, row) in sim.references.iter_mut().enumerate() {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            row[0] = radius * a.cos();
            row[1] = radius * a.sin();
        }
    }
    Ok(())
}

/// `initial_state` / `initial_state_file` and `initial_heading`.
fn set_initial_state(
    ctx: &Ctx<'_>,
    s: &mut RawSimulation,
    model: &LpvModel,
    n: usize,
    sim: &mut SimConfig,
) -> Result<()> {
    // As for the references: the default rows are freed before given ones
    // are kept.
    if s.initial_state.is_some() || s.initial_state_file.is_some() {
        sim.initial_state = Vec::new();
    }
    let read = s.initial_state_read.take();
    let initial = ctx.rows_of(
        "[simulation].initial_state",
        &mut s.initial_state,
        &s.initial_state_file,
        read,
    )?;
    if let Some(x0) = initial {
        check_rows(ctx, "[simulation].initial_state", &x0, n, model.nx(), "nx")?;
        sim.initial_state = x0;
    }
    if let Some(h) = &s.initial_heading {
        if h.len() != n || h.iter().any(|v| !v.is_finite()) {
            return Err(heading_error(ctx, h.len(), n));
        }
        sim.initial_heading = h.clone();
    }
    Ok(())
}

/// `[[simulation.reference_change]]`: new references from time `at` on.
fn set_reference_changes(
    ctx: &Ctx<'_>,
    s: &mut RawSimulation,
    model: &LpvModel,
    n: usize,
    sim: &mut SimConfig,
) -> Result<()> {
    for (c, rc) in s.reference_change.iter_mut().enumerate() {
        let key = format!("[[simulation.reference_change]] {}", c + 1);
        if !(rc.at.is_finite() && rc.at >= 0.0 && rc.at <= s.t_final) {
            return Err(ctx.err(
                &key,
                format!("at = {} lies outside the run [0, {}]", rc.at, s.t_final),
            ));
        }
        check_rows(
            ctx,
            &format!("{key}.reference"),
            &rc.reference,
            n,
            model.ny(),
            "ny",
        )?;
        sim.reference_changes
            .push((rc.at, std::mem::take(&mut rc.reference)));
    }
    Ok(())
}

/// `[[disturbance]]`: pulses on one agent's channel, 1-based in the file.
fn set_disturbances(
    ctx: &Ctx<'_>,
    list: &[RawDisturbance],
    t_final: f64,
    model: &LpvModel,
    n: usize,
    sim: &mut SimConfig,
) -> Result<()> {
    for (k, d) in list.iter().enumerate() {
        let key = format!("[[disturbance]] {}", k + 1);
        if d.agent < 1 || d.agent > n as i64 {
            return Err(ctx.err(
                &format!("{key}.agent"),
                format!("agent {} does not exist (agents are 1..{n})", d.agent),
            ));
        }
        if d.channel < 1 || d.channel > model.nw() as i64 {
            return Err(ctx.err(
                &format!("{key}.channel"),
                format!(
                    "channel {} does not exist (w has channels 1..{})",
                    d.channel,
                    model.nw()
                ),
            ));
        }
        if !(d.value.is_finite() && d.from.is_finite() && d.to.is_finite()) {
            return Err(ctx.err(&key, "value, from and to must be finite numbers"));
        }
        if d.from > d.to {
            return Err(ctx.err(
                &format!("{key}.from"),
                format!("from = {} is after to = {}", d.from, d.to),
            ));
        }
        if d.from < 0.0 || d.to > t_final {
            return Err(ctx.err(
                &key,
                format!(
                    "window [{}, {}] lies outside the run [0, {}]",
                    d.from, d.to, t_final
                ),
            ));
        }
        sim.disturbances.push(Disturbance {
            agent: (d.agent - 1) as usize,
            channel: (d.channel - 1) as usize,
            value: d.value,
            from: d.from,
            to: d.to,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_scenario_matches_spec() {
        let s = Scenario::paper();
        assert_eq!(s.name, "paper");
        assert_eq!(s.graph.n(), 3);
        assert_eq!(s.model.nx(), 4);
        assert_eq!(
            s.design,
            Design {
                decay_rate: Some(0.997),
                ..Design::default()
            }
        );
        assert_eq!(s.sim.trigger, TriggerMode::SinglePass);
        assert_eq!(s.sim.cle_heading, CleHeading::Published);
        assert_eq!(s.sim.controller, Scheduling::Extrapolate);
        assert_eq!(s.sim.steps(s.model.ts), 1001);
        assert_eq!(s.sim.references[2], vec![0.5, -0.5]);
        assert_eq!(s.sim.disturbances.len(), 1);
        assert_eq!(s.estimators, EstimatorKind::ALL.to_vec());
    }

    #[test]
    fn lpv_vertex_and_affine_forms_agree() {
        let v = r#"
[agent]
model = "lpv"
ts = 0.1
theta_min = [-1.0]
theta_max = [1.0]
A = [[[1.0, 0.1], [0.0, 0.8]], [[1.0, 0.1], [0.0, 0.6]]]
Bu = [[0.0], [0.1]]
Bw = [[0.1], [0.0]]
Cy = [[1.0, 0.0]]
scheduling = [[0.0, 1.0]]
[graph]
kind = "ring"
agents = 4
"#;
        let a = r#"
[agent]
model = "lpv"
ts = 0.1
theta_min = [-1.0]
theta_max = [1.0]
form = "affine"
A = [[[1.0, 0.1], [0.0, 0.7]], [[0.0, 0.0], [0.0, -0.1]]]
Bu = [[0.0], [0.1]]
Bw = [[0.1], [0.0]]
Cy = [[1.0, 0.0]]
scheduling = [[0.0, 1.0]]
[graph]
kind = "ring"
agents = 4
"#;
        let sv = Scenario::from_toml_str(v, "v.toml").unwrap();
        let sa = Scenario::from_toml_str(a, "a.toml").unwrap();
        for l in 0..2 {
            assert!(
                (&sv.model.vertices[l].a - &sa.model.vertices[l].a)
                    .abs()
                    .max()
                    < 1e-15
            );
        }
        assert_eq!(sv.estimators, vec![EstimatorKind::Zoh, EstimatorKind::Ole]);
        assert_eq!(sv.sim.trigger, TriggerMode::Fixpoint);
    }
}
