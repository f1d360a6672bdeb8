//! Files, tables and JSON of the CLI: nothing here computes anything.

use etfc::estimator::EstimatorKind;
use etfc::metrics::{
    CsvWriter, Metrics, Observer, Record, Recorder, RunInfo, SampledRecorder, StepView, SAMPLED_CAP,
};
use etfc::synthesis::Synthesis;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::fs::File;
use std::io::{BufWriter, IsTerminal};
use std::path::{Path, PathBuf};

/// At most this many agents are kept for figures (all of them go to the CSV).
pub const PLOT_AGENTS: usize = 12;

/// Why [`create`] refused.
#[derive(Debug)]
pub enum CreateError {
    /// The file exists and `force` was not given (the user decides: exit 2).
    Exists(String),
    /// The directory or the file could not be created (a failed write: exit 1).
    Io(String),
}

impl std::fmt::Display for CreateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CreateError::Exists(m) | CreateError::Io(m) => f.write_str(m),
        }
    }
}

/// Creates `path` for writing; refuses to overwrite unless `force`.
pub fn create(path: &Path, force: bool) -> Result<BufWriter<File>, CreateError> {
    if path.exists() && !force {
        return Err(CreateError::Exists(format!(
            "{} exists; not overwriting it (pass --force to replace it)",
            path.display()
        )));
    }
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| {
                CreateError::Io(format!("cannot create directory {}: {e}", dir.display()))
            })?;
        }
    }
    File::create(path)
        .map(BufWriter::new)
        .map_err(|e| CreateError::Io(format!("cannot write {}: {e}", path.display())))
}

/// Checks up front that none of `names` exists in `dir` (unless `force`).
pub fn ensure_writable(dir: &Path, names: &[String], force: bool) -> Result<(), String> {
    if force {
        return Ok(());
    }
    for n in names {
        let p = dir.join(n);
        if p.exists() {
            return Err(format!(
                "{} exists; not overwriting it (pass --force to replace the files in {})",
                p.display(),
                dir.display()
            ));
        }
    }
    Ok(())
}

/// Human-readable synthesis summary.
// Size: about 90 lines of printing, one block per line group of the output.
pub fn print_synthesis(s: &Synthesis) {
    let obj = match (s.objective, s.decay_rate, s.gamma_min) {
        (etfc::synthesis::Objective::Centered, Some(r), Some(g)) => {
            format!("centered, r = {r}, γ_min(r) = {g:.6}")
        }
        (o, Some(r), _) => format!("{}, r = {r}", o.name()),
        (o, None, _) => o.name().to_string(),
    };
    println!(
        "synthesis ({obj}): γ = {}, certified",
        etfc::text::num(s.gamma)
    );
    println!("  step: {} ({})", s.step.step.name(), s.step.why);
    for t in &s.step.tried {
        println!("    tried first: {t}");
    }
    if let Some(b) = &s.step.norm_bounds {
        println!(
            "  norm bounds: ‖S‖, ‖G‖ < {:.3e}, ‖K‖ < {:.3e}",
            b.c_sg, b.c_k
        );
    }
    if let Some(b) = &s.step.balancing {
        println!(
            "  balanced: states × {:?}, outputs × {:e} (rechecked in the model's coordinates)",
            b.state, b.output
        );
    }
    if let Some(m) = &s.step.margin {
        println!("  margin: {m}");
    }
    println!(
        "  λ2 = {}, λN = {}; {} LMIs of size {}, {} variables",
        etfc::text::num(s.lambda2),
        etfc::text::num(s.lambda_n),
        s.problem.lmis.len(),
        s.problem.lmi_dim(),
        s.problem.n_vars()
    );
    if !s.problem.agreement.is_empty() {
        println!(
            "  agreement mode stabilized: {} more LMIs (one common Q), ρ(A + B_u F_x) = {:.6}",
            s.problem.agreement.len(),
            s.check.agreement_radius
        );
    }
    println!(
        "  check: smallest LMI eigenvalue {:.3e} (Jacobi-scaled {:.3e} > {:e}), S ≻ 0 ({:.3e}), \
         spectral radius {:.6}, agreement mode ρ(A + B_u F_x) = {:.6}",
        s.check.min_lmi_eigenvalue,
        s.check.min_lmi_scaled_eigenvalue,
        etfc::synthesis::CERT_TOL,
        s.check.s_min_eigenvalue,
        s.check.spectral_radius,
        s.check.agreement_radius
    );
    let newton = if s.solver.newton_iterations > 0 {
        format!(
            "; Newton {} iterations, decrement {:.1e}",
            s.solver.newton_iterations, s.solver.newton_decrement
        )
    } else {
        String::new()
    };
    if s.solver.method == "barrier" {
        println!(
            "  solved in {:.1} ms (γ_min by the barrier method: {} Newton steps, {:.1} ms, certified \
             gap {:.1e}{newton})",
            s.solve_seconds * 1e3,
            s.solver.barrier_iterations,
            s.solver.barrier_seconds * 1e3,
            s.solver.barrier_gap
        );
    } else {
        println!(
            "  solved in {:.1} ms (Clarabel {:.1} ms, {} solve(s), {} IPM iterations, {}{newton})",
            s.solve_seconds * 1e3,
            s.solver.seconds * 1e3,
            s.solver.solves,
            s.solver.iterations,
            s.solver.status.map_or(String::new(), |st| st.to_string())
        );
    }
    for w in &s.check.warnings {
        eprintln!("{w}");
    }
}

/// Keeps the records of a few agents (at most [`PLOT_AGENTS`], spread over the
/// formation) for figures, in bounded memory ([`SampledRecorder`]: every step
/// of runs up to [`SAMPLED_CAP`] steps, merged samples beyond).
pub struct PlotRecorder {
    inner: SampledRecorder,
}

impl PlotRecorder {
    /// A recorder of `agents` (0-based) with outputs of dimension `ny`.
    pub fn with_agents(ny: usize, agents: Vec<usize>) -> Self {
        PlotRecorder {
            inner: SampledRecorder::new(ny, agents, SAMPLED_CAP),
        }
    }

    /// The records (columns in the order of the agents given).
    pub fn into_records(self) -> Recorder {
        self.inner.rec
    }
}

impl Observer for PlotRecorder {
    fn step(&mut self, v: &StepView<'_>) {
        self.inner.step(v);
    }

    fn wants_details(&self) -> bool {
        false
    }

    fn wants_theta(&self) -> bool {
        true
    }
}

/// Streams per-step records to a CSV file as the run goes ([`CsvWriter`]):
/// `t, eta_norm, messages`, then per agent `p<i>_<q>` (world output),
/// `phi<i>`, `sent<i>`, as `--record` selects.
pub struct CsvObserver {
    csv: CsvWriter<BufWriter<File>>,
    path: PathBuf,
}

impl CsvObserver {
    /// Streams `record` into `path`.
    pub fn new(path: &Path, force: bool, record: Record) -> Result<Self, CreateError> {
        Ok(CsvObserver {
            csv: CsvWriter::new(create(path, force)?, record),
            path: path.to_path_buf(),
        })
    }

    /// Flushes; returns the first error.
    pub fn finish(self) -> Result<PathBuf, String> {
        match self.csv.finish() {
            Ok(_) => Ok(self.path),
            Err(e) => Err(format!("writing {}: {e}", self.path.display())),
        }
    }
}

impl Observer for CsvObserver {
    fn step(&mut self, v: &StepView<'_>) {
        self.csv.step(v);
    }

    fn wants_details(&self) -> bool {
        false
    }
}

/// A progress bar over simulation steps, drawn only when stderr is a terminal.
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A bar for `steps` steps of `label`, shown when `agent_steps` is large
    /// enough to take about a second.
    pub fn new(label: &str, steps: usize, agent_steps: usize) -> Self {
        let bar = if agent_steps > 20_000_000 {
            count_bar(label, steps)
        } else {
            None
        };
        Progress { bar }
    }
    /// Ends the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

impl Observer for Progress {
    fn step(&mut self, v: &StepView<'_>) {
        if let Some(b) = &self.bar {
            if v.k.is_multiple_of(64) {
                b.set_position(v.k as u64);
            }
        }
    }

    fn wants_details(&self) -> bool {
        false
    }
}

/// Records the first step at which some agent's θ lay outside Θ, and how many
/// steps did.
#[derive(Debug, Default)]
pub struct ThetaWatch {
    /// `(step, time, steps outside so far)` once θ has left Θ.
    pub first: Option<(usize, f64, usize)>,
    /// Steps seen.
    pub steps: usize,
}

impl Observer for ThetaWatch {
    fn wants_details(&self) -> bool {
        false
    }

    fn step(&mut self, v: &StepView<'_>) {
        self.steps = v.k + 1;
        if v.outside_theta {
            match &mut self.first {
                None => self.first = Some((v.k, v.t, 1)),
                Some((_, _, c)) => *c += 1,
            }
        }
    }
}

/// Fans one step out to several observers.
pub struct Tee<'a>(pub Vec<&'a mut dyn Observer>);

impl Observer for Tee<'_> {
    fn begin(&mut self, run: &RunInfo) {
        for o in self.0.iter_mut() {
            o.begin(run);
        }
    }

    fn step(&mut self, v: &StepView<'_>) {
        for o in self.0.iter_mut() {
            o.step(v);
        }
    }

    /// The per-agent trigger terms are computed only if some observer reads them.
    fn wants_details(&self) -> bool {
        self.0.iter().any(|o| o.wants_details())
    }

    /// θ is computed only if some observer reads it.
    fn wants_theta(&self) -> bool {
        self.0.iter().any(|o| o.wants_theta())
    }
}

/// The paper's Table I (kept in the library: `etfc::ops::paper_numbers`).
pub fn paper_numbers(e: EstimatorKind) -> (f64, u64, f64) {
    let p = etfc::ops::paper_numbers(e);
    (p.mean_eta, p.events, p.rate)
}

/// Prints the metrics table, with the paper's numbers beside ours when `paper`.
pub fn print_table(results: &[Metrics], paper: bool) {
    if paper {
        println!(
            "{:<9} {:>17} {:>15} {:>17} {:>10} {:>9}",
            "estimator",
            "mean ‖η‖₂ (paper)",
            "events (paper)",
            "rate (paper)",
            "θ∉Θ steps",
            "‖z‖/‖f‖"
        );
    } else {
        println!(
            "{:<9} {:>10} {:>8} {:>8} {:>10} {:>9} {:>9}",
            "estimator", "mean ‖η‖₂", "events", "rate", "θ∉Θ steps", "‖z‖/‖f‖", "wall [ms]"
        );
    }
    for m in results {
        let name = m.estimator.name().to_uppercase();
        if paper {
            let (pe, pv, pr) = paper_numbers(m.estimator);
            println!(
                "{:<9} {:>8.4} ({:.4}) {:>6} ({:>5}) {:>7.4} ({:.4}) {:>10} {:>9.4}",
                name, m.mean_eta, pe, m.events, pv, m.rate, pr, m.steps_outside_theta, m.l2_ratio
            );
        } else {
            println!(
                "{:<9} {:>10.4} {:>8} {:>8.4} {:>10} {:>9.4} {:>9.2}",
                name,
                m.mean_eta,
                m.events,
                m.rate,
                m.steps_outside_theta,
                m.l2_ratio,
                m.wall_seconds * 1e3
            );
        }
    }
}

/// Whether progress is drawn: stderr is a terminal and `ETFC_QUIET` is unset
/// (`--quiet` sets it).
pub fn progress_enabled() -> bool {
    std::io::stderr().is_terminal() && std::env::var_os("ETFC_QUIET").is_none()
}

/// A spinner naming the phase (`synthesis`, `verify`, …), drawn only when
/// progress is enabled; it appears after about a second.
pub fn spinner(phase: &str) -> Option<ProgressBar> {
    if !progress_enabled() {
        return None;
    }
    let b = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    b.set_style(ProgressStyle::with_template("{spinner} {msg} ({elapsed})").expect("template"));
    b.set_message(phase.to_string());
    b.enable_steady_tick(std::time::Duration::from_millis(200));
    Some(b)
}

/// A bar over `len` items, drawn only when stderr is a terminal.
pub fn count_bar(label: &str, len: usize) -> Option<ProgressBar> {
    if !progress_enabled() || len < 2 {
        return None;
    }
    let b = ProgressBar::with_draw_target(Some(len as u64), ProgressDrawTarget::stderr());
    b.set_style(
        ProgressStyle::with_template("{msg:>6} [{bar:40}] {pos}/{len} ({eta})")
            .expect("template")
            .progress_chars("=> "),
    );
    b.set_message(label.to_string());
    Some(b)
}
