//! `etfc._native`: the Python bindings of etfc, thin over [`etfc::ops`].
//!
//! A scenario is held as its TOML text *and* the validated
//! [`etfc::scenario::Scenario`] parsed from it: Python builders produce the
//! tables of a scenario file, which go through the library's own parser, so
//! every check (shapes, finiteness, graph size, estimator names …) is the one
//! `etfc` applies to files, with the same message. The text is also what a
//! scenario pickles to.
//!
//! Synthesis, simulation, verification and sweeps release the GIL.
//!
//! Size: over 800 lines: PyO3 needs every class and function of `etfc._native`
//! registered in one module; each binding is a few lines over an `etfc::ops` call.

use etfc::estimator::EstimatorKind;
use etfc::gains::{to_rows, Gains as LibGains};
use etfc::ops::{self, FailureKind, GainsInput, GainsSource, Recorders};
use etfc::scenario::Scenario as LibScenario;
use etfc::synthesis::{Certificate, Objective};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

create_exception!(
    etfc,
    InputError,
    PyValueError,
    "Bad input: the message names the item and what was expected (exit code 2 of the CLI)."
);
create_exception!(
    etfc,
    ComputationError,
    PyRuntimeError,
    "A computation failed on valid input (exit code 1 of the CLI)."
);
create_exception!(
    etfc,
    InfeasibleError,
    ComputationError,
    "The synthesis LMI is infeasible."
);
create_exception!(
    etfc,
    SolverError,
    ComputationError,
    "The solver failed, or its answer did not pass the independent check."
);
create_exception!(
    etfc,
    DivergedError,
    ComputationError,
    "A simulation diverged."
);

/// The Python exception of a library error, with the library's message.
fn py_err(e: etfc::Error) -> PyErr {
    let msg = e.to_string();
    match FailureKind::of(&e) {
        FailureKind::Infeasible => InfeasibleError::new_err(msg),
        FailureKind::Solver => SolverError::new_err(msg),
        FailureKind::Diverged => DivergedError::new_err(msg),
        _ => InputError::new_err(msg),
    }
}

fn input(msg: impl Into<String>) -> PyErr {
    InputError::new_err(msg.into())
}

// ---------------------------------------------------------------- TOML <-> Python

/// A Python value as a TOML value; `path` names it in errors (`agent.A`).
/// `None` is not a value: tables skip keys set to `None`.
fn to_toml(obj: &Bound<'_, PyAny>, path: &str) -> PyResult<toml::Value> {
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        let v: i64 = obj
            .extract()
            .map_err(|_| input(format!("{path}: integer {obj} is out of range")))?;
        return Ok(toml::Value::Integer(v));
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(obj.extract()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(toml::Value::Table(dict_to_table(d, path)?));
    }
    // numpy arrays and scalars: real dtypes only, then as Python values.
    if obj.hasattr("dtype")? && obj.hasattr("tolist")? {
        let dtype = obj.getattr("dtype")?;
        let kind: String = dtype.getattr("kind")?.extract()?;
        if !matches!(kind.as_str(), "f" | "i" | "u" | "b") {
            return Err(input(format!(
                "{path}: expected real numbers, got an array of dtype {}",
                dtype.str()?
            )));
        }
        return to_toml(&obj.call_method0("tolist")?, path);
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut v = Vec::new();
        for (i, x) in obj.try_iter()?.enumerate() {
            v.push(to_toml(&x?, &format!("{path}[{i}]"))?);
        }
        return Ok(toml::Value::Array(v));
    }
    Err(input(format!(
        "{path}: expected a number, string, list, dict or numpy array, got {}",
        obj.get_type().name()?
    )))
}

fn dict_to_table(d: &Bound<'_, PyDict>, path: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| input(format!("{path}: keys must be strings, got {k}")))?;
        if v.is_none() {
            continue;
        }
        let sub = if path.is_empty() {
            key.clone()
        } else {
            format!("{path}.{key}")
        };
        t.insert(key, to_toml(&v, &sub)?);
    }
    Ok(t)
}

fn from_toml<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => s.as_str().into_pyobject(py)?.into_any(),
        toml::Value::Integer(i) => (*i).into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => (*f).into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => (*b).into_pyobject(py)?.to_owned().into_any(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        toml::Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(from_toml(py, x)?)?;
            }
            l.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, from_toml(py, x)?)?;
            }
            d.into_any()
        }
    })
}

// ---------------------------------------------------------------- numpy helpers

fn array<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data).reshape(shape)?.into_any())
}

/// Matrices of equal shape stacked: `(len, rows, cols)`.
fn stack<'py>(
    py: Python<'py>,
    ms: &[&nalgebra::DMatrix<f64>],
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let mut v = Vec::with_capacity(ms.len() * rows * cols);
    for m in ms {
        for r in to_rows(m) {
            v.extend(r);
        }
    }
    array(py, v, &[ms.len(), rows, cols])
}

fn matrix<'py>(py: Python<'py>, m: &nalgebra::DMatrix<f64>) -> PyResult<Bound<'py, PyAny>> {
    let v: Vec<f64> = to_rows(m).into_iter().flatten().collect();
    array(py, v, &[m.nrows(), m.ncols()])
}

// ---------------------------------------------------------------- Scenario

/// A validated scenario (the library's, parsed from TOML text).
#[pyclass(frozen, module = "etfc._native")]
pub struct Scenario {
    text: String,
    src: String,
    sc: LibScenario,
}

impl Scenario {
    fn parse(text: String, src: String, name: Option<String>) -> PyResult<Self> {
        let mut sc = LibScenario::from_toml_str(&text, &src).map_err(py_err)?;
        if let Some(n) = name {
            if sc.name.is_empty() {
                sc.name = n;
            }
        }
        Ok(Scenario { text, src, sc })
    }
}

#[pymethods]
impl Scenario {
    /// The built-in paper scenario (docs/method.md §7), the text of `scenarios/paper.toml`.
    #[staticmethod]
    fn paper() -> Self {
        Scenario {
            text: etfc::scenario::PAPER_TOML.to_string(),
            src: "scenarios/paper.toml".into(),
            sc: LibScenario::paper(),
        }
    }

    /// Parses and validates scenario text; `src` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, src = "<string>".to_string(), name = None))]
    fn from_toml_text(text: String, src: String, name: Option<String>) -> PyResult<Self> {
        Scenario::parse(text, src, name)
    }

    /// Reads and validates a scenario file (the name defaults to the file stem).
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| input(format!("{}: {e}", path.display())))?;
        let stem = path
            .file_stem()
            .map_or("scenario".into(), |x| x.to_string_lossy().into_owned());
        Scenario::parse(text, path.display().to_string(), Some(stem))
    }

    /// A scenario from the tables of a scenario file (a dict of dicts, lists,
    /// numbers, strings and numpy arrays); `src` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (tables, src = "<python>".to_string()))]
    fn from_tables(tables: &Bound<'_, PyDict>, src: String) -> PyResult<Self> {
        let t = dict_to_table(tables, "")?;
        let text = toml::to_string(&t).map_err(|e| input(format!("{src}: {e}")))?;
        Scenario::parse(text, src, None)
    }

    /// The scenario as TOML text (the file it was read from, verbatim).
    fn to_toml(&self) -> String {
        self.text.clone()
    }

    /// The scenario's tables as a dict (comments dropped).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let t: toml::Table = self
            .text
            .parse()
            .map_err(|e| input(format!("{}: {e}", self.src)))?;
        from_toml(py, &toml::Value::Table(t))
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        self.sc.name.clone()
    }
    /// Number of agents N.
    #[getter]
    fn agents(&self) -> usize {
        self.sc.graph.n()
    }
    /// The estimators the scenario runs (names).
    #[getter]
    fn estimators(&self) -> Vec<&'static str> {
        self.sc.estimators.iter().map(|e| e.name()).collect()
    }
    /// The design σ.
    #[getter]
    fn sigma(&self) -> f64 {
        self.sc.design.sigma
    }
    /// The sampling time Ts [s].
    #[getter]
    fn ts(&self) -> f64 {
        self.sc.model.ts
    }
    /// Samples K of a simulation.
    #[getter]
    fn steps(&self) -> usize {
        self.sc.sim.steps(self.sc.model.ts)
    }
    /// Whether the graph is complete (then CLE can run).
    #[getter]
    fn complete_graph(&self) -> bool {
        self.sc.graph.is_complete()
    }
    /// Sizes `(nx, nu, nw, ny, ntheta)` of the agent model.
    #[getter]
    fn dims(&self) -> (usize, usize, usize, usize, usize) {
        let m = &self.sc.model;
        (m.nx(), m.nu(), m.nw(), m.ny(), m.ntheta())
    }

    /// `(λ2, λN)` of the graph's Laplacian.
    fn lambdas(&self, py: Python<'_>) -> PyResult<(f64, f64)> {
        let g = &self.sc.graph;
        py.detach(|| g.lambda2_lambda_n()).map_err(py_err)
    }

    /// `(σ·λN², ok)`: the necessary condition σ·λN² < 1 of the LMI.
    fn sigma_check(&self, py: Python<'_>) -> PyResult<(f64, bool)> {
        let c = py.detach(|| ops::sigma_check(&self.sc)).map_err(py_err)?;
        Ok((c.sigma_lambda_n_sq, c.ok))
    }

    /// The Laplacian L (N × N, dense).
    fn laplacian<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        matrix(py, &self.sc.graph.laplacian())
    }

    /// The agent model's vertex data as numpy arrays: `A` (S, nx, nx), `Bu`
    /// (S, nx, nu), `Bw` (S, nx, nw), `Cy` (S, ny, nx), `theta` (S, nθ),
    /// `scheduling` (nθ, nx), `theta_min`, `theta_max` (nθ,), `ts`,
    /// `heading_rate` (nx,) or None.
    fn model<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = &self.sc.model;
        let (nx, nu, nw, ny) = (m.nx(), m.nu(), m.nw(), m.ny());
        let d = PyDict::new(py);
        let vs = &m.vertices;
        d.set_item(
            "A",
            stack(py, &vs.iter().map(|v| &v.a).collect::<Vec<_>>(), nx, nx)?,
        )?;
        d.set_item(
            "Bu",
            stack(py, &vs.iter().map(|v| &v.bu).collect::<Vec<_>>(), nx, nu)?,
        )?;
        d.set_item(
            "Bw",
            stack(py, &vs.iter().map(|v| &v.bw).collect::<Vec<_>>(), nx, nw)?,
        )?;
        d.set_item(
            "Cy",
            stack(py, &vs.iter().map(|v| &v.cy).collect::<Vec<_>>(), ny, nx)?,
        )?;
        let theta: Vec<f64> = (0..m.n_vertices())
            .flat_map(|l| m.vertex_theta(l))
            .collect();
        d.set_item("theta", array(py, theta, &[m.n_vertices(), m.ntheta()])?)?;
        d.set_item("scheduling", matrix(py, &m.c_theta)?)?;
        d.set_item("theta_min", m.theta_min.clone())?;
        d.set_item("theta_max", m.theta_max.clone())?;
        d.set_item("ts", m.ts)?;
        d.set_item(
            "heading_rate",
            m.heading_rate
                .as_ref()
                .map(|h| h.iter().copied().collect::<Vec<_>>()),
        )?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let m = &self.sc.model;
        format!(
            "Scenario(name={:?}, agents={}, nx={}, nu={}, ny={}, vertices={}, sigma={}, estimators={:?})",
            self.sc.name,
            self.sc.graph.n(),
            m.nx(),
            m.nu(),
            m.ny(),
            m.n_vertices(),
            self.sc.design.sigma,
            self.estimators()
        )
    }

    /// Pickles as its TOML text.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let me = slf.get();
        let ctor = py.get_type::<Scenario>().getattr("from_toml_text")?;
        let args = (me.text.clone(), me.src.clone(), me.sc.name.clone()).into_pyobject(py)?;
        PyTuple::new(py, [ctor, args.into_any()])
    }
}

// ---------------------------------------------------------------- Gains

/// Vertex gains in the CLI's gains-file format (docs/method.md §8), with the synthesis
/// certificate when there is one.
#[pyclass(frozen, module = "etfc._native")]
pub struct Gains {
    text: String,
    gains: LibGains,
    certificate: Option<Certificate>,
    /// The decay rate the file records for its certificate.
    decay_rate: Option<Option<f64>>,
}

impl Gains {
    fn parse(text: String) -> PyResult<Self> {
        let (gains, certificate) = LibGains::from_json(&text).map_err(py_err)?;
        let decay_rate = LibGains::recorded_decay_rate(&text).map_err(py_err)?;
        Ok(Gains {
            text,
            gains,
            certificate,
            decay_rate,
        })
    }
    fn input(&self) -> GainsInput {
        GainsInput {
            gains: self.gains.clone(),
            certificate: self.certificate.clone(),
            decay_rate: self.decay_rate,
        }
    }
}

#[pymethods]
impl Gains {
    /// Parses gains-file text (any tool's).
    #[staticmethod]
    fn from_json(text: String) -> PyResult<Self> {
        Gains::parse(text)
    }

    /// Reads a gains file.
    #[staticmethod]
    fn read(path: std::path::PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| input(format!("{}: {e}", path.display())))?;
        Gains::parse(text)
            .map_err(|e| Python::attach(|py| input(format!("{}: {}", path.display(), e.value(py)))))
    }

    /// The gains file's text.
    fn to_json(&self) -> String {
        self.text.clone()
    }

    /// Writes the gains file; refuses to replace an existing file unless `overwrite`.
    #[pyo3(signature = (path, overwrite = false))]
    fn write(&self, path: std::path::PathBuf, overwrite: bool) -> PyResult<()> {
        if path.exists() && !overwrite {
            return Err(input(format!(
                "{} exists; not overwriting it (pass overwrite=True to replace it)",
                path.display()
            )));
        }
        std::fs::write(&path, &self.text)
            .map_err(|e| InputError::new_err(format!("cannot write {}: {e}", path.display())))
    }

    /// The certified ℓ2 bound γ (NaN when the file has none).
    #[getter]
    fn gamma(&self) -> f64 {
        self.gains.gamma
    }
    /// The trigger level σ the gains were designed for (NaN when unknown).
    #[getter]
    fn sigma(&self) -> f64 {
        self.gains.sigma
    }
    /// Vertex scheduling vectors, (S, nθ).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.gains.vertices.len();
        let nt = self.gains.vertices[0].theta.len();
        let v = self
            .gains
            .vertices
            .iter()
            .flat_map(|v| v.theta.clone())
            .collect();
        array(py, v, &[s, nt])
    }
    /// `F_x` at every vertex, (S, nu, nx).
    #[getter(Fx)]
    fn fx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m: Vec<_> = self.gains.vertices.iter().map(|v| &v.fx).collect();
        stack(py, &m, m[0].nrows(), m[0].ncols())
    }
    /// `F_ζ` at every vertex, (S, nu, ny).
    #[getter(Fzeta)]
    fn fzeta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m: Vec<_> = self.gains.vertices.iter().map(|v| &v.fzeta).collect();
        stack(py, &m, m[0].nrows(), m[0].ncols())
    }
    /// The certificate `{S, G1, G2, K1, t}` (numpy arrays; G1, G2, K1 stacked
    /// per vertex), or None.
    #[getter]
    fn certificate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(c) = &self.certificate else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("S", matrix(py, &c.s)?)?;
        for (name, ms) in [("G1", &c.g1), ("G2", &c.g2), ("K1", &c.k1)] {
            let refs: Vec<_> = ms.iter().collect();
            d.set_item(name, stack(py, &refs, refs[0].nrows(), refs[0].ncols())?)?;
        }
        d.set_item("t", c.t)?;
        Ok(Some(d))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<Gains>()
            .is_ok_and(|o| o.get().gains == self.gains && o.get().text == self.text)
    }

    fn __repr__(&self) -> String {
        format!(
            "Gains(vertices={}, gamma={}, sigma={})",
            self.gains.vertices.len(),
            self.gains.gamma,
            self.gains.sigma
        )
    }

    /// Pickles as the gains file's text.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let ctor = py.get_type::<Gains>().getattr("from_json")?;
        let args = (slf.get().text.clone(),).into_pyobject(py)?;
        PyTuple::new(py, [ctor, args.into_any()])
    }
}

// ---------------------------------------------------------------- functions

/// The estimators of `spec`: None (the scenario's), "all", "zoh,ole", or a
/// list of names.
fn estimators(spec: Option<&Bound<'_, PyAny>>, sc: &LibScenario) -> PyResult<Vec<EstimatorKind>> {
    let r = match spec {
        None => ops::parse_estimators(None, sc),
        Some(s) if s.is_none() => ops::parse_estimators(None, sc),
        Some(s) => match s.extract::<String>() {
            Ok(text) => ops::parse_estimators(Some(&text), sc),
            Err(_) => {
                let names: Vec<String> = s.extract().map_err(|_| {
                    input("estimators: expected None, \"all\", \"zoh,ole\" or a list of names")
                })?;
                ops::choose_estimators(&names.iter().map(String::as_str).collect::<Vec<_>>(), sc)
            }
        },
    };
    let v = r.map_err(|e| input(format!("estimators: {e}")))?;
    if v.is_empty() {
        return Err(input("estimators: the list is empty"));
    }
    Ok(v)
}

fn objective(o: Option<&str>) -> PyResult<Option<Objective>> {
    o.map(|s| s.parse::<Objective>())
        .transpose()
        .map_err(|e| input(format!("objective: {e}")))
}

/// Synthesizes the gains; returns `(Gains, summary JSON)` where the gains
/// carry the file text `etfc synthesize --out` writes. `max_iterations` and
/// `time_limit` bound the solvers' work (`Design::max_iterations`,
/// `Design::time_limit`); None keeps the scenario's.
#[pyfunction]
#[pyo3(signature = (scenario, objective = None, max_iterations = None, time_limit = None))]
fn synthesize(
    py: Python<'_>,
    scenario: &Bound<'_, Scenario>,
    objective: Option<&str>,
    max_iterations: Option<usize>,
    time_limit: Option<f64>,
) -> PyResult<(Gains, String)> {
    let obj = self::objective(objective)?;
    let base = &scenario.get().sc;
    let bounded;
    let sc = if max_iterations.is_some() || time_limit.is_some() {
        let mut s = base.clone();
        if max_iterations.is_some() {
            s.design.max_iterations = max_iterations;
        }
        if let Some(t) = time_limit {
            s.design.time_limit = t;
        }
        s.design.validate().map_err(|e| input(e.to_string()))?;
        bounded = s;
        &bounded
    } else {
        base
    };
    let s = py.detach(|| ops::synthesize(sc, obj)).map_err(py_err)?;
    let summary = serde_json::to_string(&ops::SynthesisSummary::of(&s)).expect("json");
    let text = ops::gains_file(&s);
    Ok((
        Gains {
            text,
            gains: s.gains,
            certificate: Some(s.certificate),
            decay_rate: Some(s.decay_rate),
        },
        summary,
    ))
}

/// One estimator's record as numpy arrays.
fn record_arrays<'py>(
    py: Python<'py>,
    n: usize,
    ny: usize,
    r: &etfc::metrics::Recorder,
) -> PyResult<Bound<'py, PyDict>> {
    let k = r.t.len();
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_slice(py, &r.t))?;
    d.set_item("eta_norm", PyArray1::from_slice(py, &r.eta_norm))?;
    d.set_item("messages", PyArray1::from_slice(py, &r.messages))?;
    let mut pos = vec![0.0; n * k * ny];
    let mut head = vec![0.0; n * k];
    let mut sent = vec![false; n * k];
    for step in 0..k {
        for i in 0..n {
            for q in 0..ny {
                pos[(i * k + step) * ny + q] = r.positions[step][i * ny + q];
            }
            head[i * k + step] = r.headings[step][i];
            sent[i * k + step] = r.sent[step][i];
        }
    }
    d.set_item("positions", array(py, pos, &[n, k, ny])?)?;
    d.set_item("headings", array(py, head, &[n, k])?)?;
    d.set_item(
        "sent",
        PyArray1::from_vec(py, sent).reshape([n, k])?.into_any(),
    )?;
    Ok(d)
}

/// The pipeline of `etfc simulate` (or `etfc paper` with `paper=True`):
/// returns `(report JSON, warnings, Gains, estimator names in run order,
/// records)`, `records` a list of
/// `(estimator, dict of arrays)` when `record`.
#[pyfunction]
#[pyo3(signature = (scenario, gains = None, estimators = None, record = true, paper = false))]
#[allow(clippy::type_complexity)]
fn run<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, Scenario>,
    gains: Option<&Bound<'py, Gains>>,
    estimators: Option<&Bound<'py, PyAny>>,
    record: bool,
    paper: bool,
) -> PyResult<(
    String,
    Vec<String>,
    Gains,
    Vec<&'static str>,
    Vec<(&'static str, Bound<'py, PyDict>)>,
)> {
    let sc = &scenario.get().sc;
    let est = self::estimators(estimators, sc)?;
    let given = gains.map(|g| g.get().input());
    let source = match given {
        Some(g) => {
            g.gains.validate_for(&sc.model).map_err(py_err)?;
            GainsSource::Given(g)
        }
        None => GainsSource::Synthesize,
    };
    let mut recs = Recorders::new(sc.model.ny());
    let r = py
        .detach(|| {
            if record {
                ops::run(sc, source, &est, &mut recs, paper)
            } else {
                ops::run(sc, source, &est, &mut (), paper)
            }
        })
        .map_err(py_err)?;
    let text = match (&r.synthesis, gains) {
        (Some(s), _) => ops::gains_file(s),
        (None, Some(g)) => g.get().text.clone(),
        (None, None) => unreachable!("gains are given or synthesized"),
    };
    let out_gains = Gains {
        text,
        gains: r.gains.clone(),
        certificate: r
            .synthesis
            .as_ref()
            .map(|s| s.certificate.clone())
            .or_else(|| gains.and_then(|g| g.get().certificate.clone())),
        decay_rate: match (&r.synthesis, gains) {
            (Some(s), _) => Some(s.decay_rate),
            (None, Some(g)) => g.get().decay_rate,
            (None, None) => None,
        },
    };
    let n = sc.graph.n();
    let ny = sc.model.ny();
    let records = recs
        .runs
        .iter()
        .map(|(e, rec)| Ok((e.name(), record_arrays(py, n, ny, rec)?)))
        .collect::<PyResult<Vec<_>>>()?;
    let order = est.iter().map(|e| e.name()).collect();
    Ok((
        r.report.to_json_pretty(),
        r.warnings,
        out_gains,
        order,
        records,
    ))
}

/// `etfc verify`: returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (scenario, gains = None, seed = 1, runs = 6))]
fn verify(
    py: Python<'_>,
    scenario: &Bound<'_, Scenario>,
    gains: Option<&Bound<'_, Gains>>,
    seed: u64,
    runs: usize,
) -> PyResult<String> {
    let sc = &scenario.get().sc;
    let given = gains.map(|g| g.get().input());
    let report = py
        .detach(|| {
            let g = match given {
                Some(g) => g,
                None => {
                    let s = ops::synthesize(sc, None)?;
                    GainsInput {
                        gains: s.gains,
                        certificate: Some(s.certificate),
                        decay_rate: Some(s.decay_rate),
                    }
                }
            };
            let opts = etfc::verify::VerifyOptions {
                seed,
                l2_runs: runs,
                ..Default::default()
            };
            etfc::verify::verify(
                &sc.model,
                &sc.graph,
                &sc.design,
                &g.gains,
                g.certificate.as_ref(),
                &opts,
            )
        })
        .map_err(py_err)?;
    Ok(serde_json::to_string(&report).expect("json"))
}

/// A list of numbers as the `a,b,c` syntax of the CLI's range parser, which
/// then checks them (shortest round-trip formatting: the values are exact).
fn values_spec(v: &[f64]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// `etfc sweep --sigma`: returns the points as JSON.
#[pyfunction]
#[pyo3(signature = (scenario, sigmas, estimators = None))]
fn sweep_sigma(
    py: Python<'_>,
    scenario: &Bound<'_, Scenario>,
    sigmas: Vec<f64>,
    estimators: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let sc = &scenario.get().sc;
    let est = self::estimators(estimators, sc)?;
    let sigmas = etfc::sweep::parse_sigmas(&values_spec(&sigmas))
        .map_err(|e| input(format!("sigmas: {e}")))?;
    let points = py.detach(|| etfc::sweep::sweep(sc, &sigmas, &est, &|| {}));
    Ok(serde_json::to_string(&points).expect("json"))
}

/// `etfc sweep --loss`: returns `(γ, points JSON)`.
#[pyfunction]
#[pyo3(signature = (scenario, drops, gains = None, estimators = None))]
fn sweep_loss(
    py: Python<'_>,
    scenario: &Bound<'_, Scenario>,
    drops: Vec<f64>,
    gains: Option<&Bound<'_, Gains>>,
    estimators: Option<&Bound<'_, PyAny>>,
) -> PyResult<(f64, String)> {
    let sc = &scenario.get().sc;
    let est = self::estimators(estimators, sc)?;
    let drops = etfc::sweep::parse_probabilities(&values_spec(&drops))
        .map_err(|e| input(format!("drops: {e}")))?;
    let source = match gains {
        Some(g) => GainsSource::Given(g.get().input()),
        None => GainsSource::Synthesize,
    };
    let (gamma, points) = py
        .detach(|| {
            let g = ops::gains_for(sc, source)?;
            let points = etfc::sweep::loss_sweep(sc, &g.gains, &drops, &est, &|| {});
            Ok::<_, etfc::Error>((g.gains.gamma, points))
        })
        .map_err(py_err)?;
    Ok((gamma, serde_json::to_string(&points).expect("json")))
}

/// The paper's Table I: `{estimator: (mean_eta, events, rate)}`.
#[pyfunction]
fn paper_table() -> Vec<(&'static str, f64, u64, f64)> {
    EstimatorKind::ALL
        .iter()
        .map(|&e| {
            let p = ops::paper_numbers(e);
            (e.name(), p.mean_eta, p.events, p.rate)
        })
        .collect()
}

/// The native module.
#[pymodule]
#[pyo3(name = "_native")]
fn etfc_native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // OpenBLAS's workers, started when the module's libraries were loaded,
    // would spin idle on every core (docs/python.md).
    etfc::blas::stop_idle_threads();
    let py = m.py();
    m.add_class::<Scenario>()?;
    m.add_class::<Gains>()?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("ComputationError", py.get_type::<ComputationError>())?;
    m.add("InfeasibleError", py.get_type::<InfeasibleError>())?;
    m.add("SolverError", py.get_type::<SolverError>())?;
    m.add("DivergedError", py.get_type::<DivergedError>())?;
    m.add_function(wrap_pyfunction!(synthesize, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(verify, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_sigma, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_loss, m)?)?;
    m.add_function(wrap_pyfunction!(paper_table, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
