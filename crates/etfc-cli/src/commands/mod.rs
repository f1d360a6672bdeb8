//! The commands, one file each: every command reads its inputs, calls the
//! library, and reports. This module holds what they share: the clap
//! arguments common to several commands ([`ScenarioArg`], [`OutArgs`],
//! [`JsonArg`], [`FaultArgs`], [`EstimatorArg`], [`ObjectiveArg`]), the
//! failure type with its exit code, and the small steps every command takes
//! (load the scenario, read or synthesize the gains).

#[cfg(feature = "net")]
mod agent;
mod bench;
mod check;
#[cfg(feature = "net")]
mod launch;
mod paper;
#[cfg(feature = "net")]
mod router;
mod scenario;
mod simulate;
mod sweep;
mod synthesize;
mod verify;

use crate::net_error::{NetError, NetFault};
use crate::output;
use clap::{Args, Subcommand, ValueEnum};
use etfc::estimator::EstimatorKind;
use etfc::gains::Gains;
use etfc::scenario::Scenario;
use etfc::synthesis::{self, Objective, Synthesis};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Synthesize gain-scheduled vertex gains and the ℓ2 bound γ (paper §IV).
    Synthesize(synthesize::SynthesizeArgs),
    /// Simulate the closed-loop network with event-triggered communication.
    Simulate(simulate::SimulateArgs),
    /// Reproduce the paper end to end: synthesis, the three estimators, Table I.
    Paper(paper::PaperArgs),
    /// Validate a scenario and print the derived problem without solving.
    Check(check::CheckArgs),
    /// Check, don't trust: verify gains from any tool against the paper's guarantees.
    Verify(verify::VerifyArgs),
    /// Sweep the trigger level σ (synthesis and every estimator per σ) or the
    /// message-loss probability (one synthesis, every estimator per probability),
    /// in parallel over the points.
    Sweep(sweep::SweepArgs),
    /// Run one agent as a process: its plant, estimates, trigger and controller,
    /// exchanging its messages with its neighbors over Zenoh.
    #[cfg(feature = "net")]
    Agent(agent::AgentArgs),
    /// Start one process per agent on this machine (Zenoh over loopback), collect
    /// their results and report as `simulate` does.
    #[cfg(feature = "net")]
    Launch(launch::LaunchArgs),
    /// A Zenoh router (Zenoh's own, as in `zenohd`) for agents on several
    /// machines (`etfc agent --client --connect tcp/ROUTER:PORT`).
    #[cfg(feature = "net")]
    Router(router::RouterArgs),
    /// Time synthesis, the paper pipeline and simulations up to N = 10,000.
    Bench(bench::BenchArgs),
    /// Scenario files: print the annotated example.
    Scenario(scenario::ScenarioArgs),
    /// Print the help of etfc or of one command.
    Help {
        /// The command (default: the overview).
        command: Option<String>,
    },
}

impl Command {
    /// Whether `--json` was given (errors then also go to stdout as JSON).
    pub fn json(&self) -> bool {
        match self {
            Command::Synthesize(a) => a.json.json,
            Command::Simulate(a) => a.json.json,
            Command::Paper(a) => a.json.json,
            Command::Check(a) => a.json.json,
            Command::Verify(a) => a.json.json,
            Command::Sweep(a) => a.json.json,
            Command::Bench(a) => a.json.json,
            #[cfg(feature = "net")]
            Command::Launch(a) => a.json.json,
            // A supervised agent tells its launcher what failed on stdout.
            #[cfg(feature = "net")]
            Command::Agent(a) => a.supervised,
            _ => false,
        }
    }
}

/// Runs one command.
pub fn run(cmd: Command) -> Result<(), Failure> {
    match cmd {
        Command::Synthesize(a) => a.run(),
        Command::Simulate(a) => a.run(),
        Command::Paper(a) => a.run(),
        Command::Check(a) => a.run(),
        Command::Verify(a) => a.run(),
        Command::Sweep(a) => a.run(),
        #[cfg(feature = "net")]
        Command::Agent(a) => a.run(),
        #[cfg(feature = "net")]
        Command::Launch(a) => a.run(),
        #[cfg(feature = "net")]
        Command::Router(a) => a.run(),
        Command::Bench(a) => a.run(),
        Command::Scenario(a) => a.run(),
        Command::Help { .. } => Ok(()),
    }
}

/// The scenario argument of the commands that read one.
#[derive(Args, Debug, Clone, Default)]
pub struct ScenarioArg {
    /// Scenario file (TOML); default: the built-in paper scenario.
    pub scenario: Option<PathBuf>,
}

impl ScenarioArg {
    /// The scenario file's path, if one was given.
    pub fn path(&self) -> Option<&Path> {
        self.scenario.as_deref()
    }
}

/// `--out` and `--force` (each command words the help of `--out` itself).
#[derive(Args, Debug, Clone, Default)]
pub struct OutArgs {
    /// Write the results into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite existing files in the output directory.
    #[arg(long)]
    pub force: bool,
}

/// `--json`.
#[derive(Args, Debug, Clone, Default)]
pub struct JsonArg {
    /// Print machine-readable JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Message loss and delay (beyond the paper), overriding the scenario's `[faults]`.
#[derive(Args, Debug, Clone, Default)]
pub struct FaultArgs {
    /// Probability that one message to one neighbor is lost, in [0, 1).
    #[arg(long = "drop", value_name = "P")]
    pub drop: Option<f64>,
    /// Delay of every message, in steps of Ts.
    #[arg(long = "delay", value_name = "STEPS")]
    pub delay: Option<usize>,
    /// Seed of the loss decisions.
    #[arg(long = "fault-seed", value_name = "SEED")]
    pub seed: Option<u64>,
}

/// A value of `--objective`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ObjectiveArg {
    /// Decay rate, γ_min(r), back-off, analytic center: a unique answer.
    Centered,
    /// As published: margins, no objective.
    Feasibility,
    /// Minimize γ².
    MinGamma,
}

impl From<ObjectiveArg> for Objective {
    fn from(o: ObjectiveArg) -> Objective {
        match o {
            ObjectiveArg::Centered => Objective::Centered,
            ObjectiveArg::Feasibility => Objective::Feasibility,
            ObjectiveArg::MinGamma => Objective::MinGamma,
        }
    }
}

/// Parses `--objective` (the library's message for an unknown name).
pub fn parse_objective(s: &str) -> Result<ObjectiveArg, String> {
    ObjectiveArg::from_str(s, false).map_err(|_| {
        s.parse::<Objective>()
            .err()
            .unwrap_or_else(|| format!("unknown objective `{s}`"))
    })
}

/// A value of `--estimator` (a comma-separated list of them, or `all`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EstimatorArg {
    /// Zero-order hold.
    Zoh,
    /// Open-loop estimator.
    Ole,
    /// Closed-loop estimator (complete graphs only).
    Cle,
    /// Every estimator the graph allows (CLE only on a complete graph).
    All,
}

/// Parses one name of `--estimator` (the library's message for an unknown one).
pub fn parse_estimator(s: &str) -> Result<EstimatorArg, String> {
    let s = s.trim();
    EstimatorArg::from_str(s, false).map_err(|_| {
        s.parse::<EstimatorKind>()
            .err()
            .unwrap_or_else(|| format!("unknown estimator `{s}`"))
    })
}

/// Parses the single estimator of `etfc agent --estimator` (no `all`).
pub fn parse_one_estimator(s: &str) -> Result<EstimatorKind, String> {
    match parse_estimator(s)? {
        EstimatorArg::All => Err(
            "unknown estimator `all` (an agent runs one estimator: zoh, ole or cle)".to_string(),
        ),
        e => Ok(e.kind().expect("not all")),
    }
}

impl EstimatorArg {
    /// The estimator, `None` for `all`.
    pub fn kind(self) -> Option<EstimatorKind> {
        match self {
            EstimatorArg::Zoh => Some(EstimatorKind::Zoh),
            EstimatorArg::Ole => Some(EstimatorKind::Ole),
            EstimatorArg::Cle => Some(EstimatorKind::Cle),
            EstimatorArg::All => None,
        }
    }
}

/// `--estimator`: `zoh`, `ole`, `cle`, a comma-separated list of them, or `all`.
#[derive(Args, Debug, Clone, Default)]
pub struct EstimatorsArg {
    /// zoh, ole, cle or all (default: the scenario's list).
    #[arg(long, value_delimiter = ',', value_parser = parse_estimator)]
    pub estimator: Vec<EstimatorArg>,
}

/// Who is at fault when a command fails, which decides its exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Input the user must change (exit code 2): a malformed or missing file,
    /// a bad option, input over a documented size limit, an existing output.
    Input,
    /// A computation failed on valid input (exit code 1): an infeasible LMI, a
    /// solver failure, a failed check, a diverged run, a failing write.
    Failed,
    /// Stopped by Ctrl-C or SIGTERM (exit code 130, the shell's convention).
    Interrupted,
}

/// The exit code of an interrupted command (Ctrl-C, SIGTERM).
pub const EXIT_INTERRUPTED: u8 = 130;

/// A failed command: who is at fault, a machine-readable status and the
/// message. The one place that maps failures to exit codes is
/// [`Failure::exit_code`].
#[derive(Debug)]
pub struct Failure {
    /// Who is at fault.
    pub kind: Kind,
    /// A machine-readable status for `--json` (`infeasible`, `diverged`,
    /// `peer-left`, …); `None`: `bad-input`, `failed` or `interrupted` from
    /// the kind.
    pub status: Option<&'static str>,
    /// The step of the run at which it failed, when there is one (the
    /// networked runtime).
    pub step: Option<u64>,
    /// What to print.
    pub message: String,
    /// The command already printed its result (a table, a report): with
    /// `--json`, `main` prints no second JSON document.
    pub reported: bool,
    /// What went wrong in a networked run (`agent`, `launch`).
    pub net: Option<NetFault>,
}

impl Failure {
    fn new(kind: Kind, message: impl Into<String>) -> Failure {
        Failure {
            kind,
            status: None,
            step: None,
            message: message.into(),
            reported: false,
            net: None,
        }
    }

    /// Bad input (exit code 2).
    pub fn input(message: impl Into<String>) -> Failure {
        Failure::new(Kind::Input, message)
    }

    /// A failed computation (exit code 1).
    pub fn failed(message: impl Into<String>) -> Failure {
        Failure::new(Kind::Failed, message)
    }

    /// An interrupted command (exit code 130).
    pub fn interrupted(message: impl Into<String>) -> Failure {
        Failure::new(Kind::Interrupted, message)
    }

    /// This failure as a fault of the networked runtime (its status is the
    /// fault's word).
    pub fn with_net(mut self, fault: NetFault) -> Failure {
        self.net = Some(fault);
        self.status = Some(fault.name());
        self
    }

    /// The process exit code: 0 is success (no `Failure`), 1 a failed
    /// computation, 2 bad input, 130 interrupted (README, "Exit codes").
    pub fn exit_code(&self) -> u8 {
        match self.kind {
            Kind::Input => 2,
            Kind::Failed => 1,
            Kind::Interrupted => EXIT_INTERRUPTED,
        }
    }

    /// The machine-readable status (`--json`'s `status`).
    pub fn status(&self) -> &'static str {
        self.status.unwrap_or(match self.kind {
            Kind::Input => "bad-input",
            Kind::Failed => "failed",
            Kind::Interrupted => "interrupted",
        })
    }
}

impl From<NetError> for Failure {
    fn from(e: NetError) -> Self {
        let kind = match e.fault() {
            NetFault::DuplicateId => Kind::Input,
            _ => Kind::Failed,
        };
        Failure {
            step: e.step(),
            ..Failure::new(kind, e.to_string()).with_net(e.fault())
        }
    }
}

impl From<etfc::Error> for Failure {
    fn from(e: etfc::Error) -> Self {
        let status = match &e {
            etfc::Error::Synthesis { failure, .. } => Some(failure.status()),
            etfc::Error::Limit(_) => Some("over-limit"),
            etfc::Error::Diverged(_) => Some("diverged"),
            _ => None,
        };
        let kind = if e.is_input_error() {
            Kind::Input
        } else {
            Kind::Failed
        };
        Failure {
            status,
            ..Failure::new(kind, e.to_string())
        }
    }
}

/// A failure of `output::create`: an existing file is the user's to resolve
/// (exit 2), a directory or file that cannot be created is a failed write (1).
pub(crate) fn create_failure(e: output::CreateError) -> Failure {
    match e {
        output::CreateError::Exists(m) => input(m),
        output::CreateError::Io(m) => failed(m),
    }
}

/// Ctrl-C (and SIGTERM) end the process with exit code 130, the shell's
/// convention for SIGINT; progress bars are cleared first. An open `--mcap`
/// file (`simulate`'s `mcap::Recording`, `agent`'s `mcap::AgentRecording`) is
/// finished first, as interrupted ([`INTERRUPTED_WHY`]). `launch` and `router`
/// install their own handlers (they stop their processes or sessions first).
pub fn catch_interrupt(cmd: &Command) {
    #[cfg(feature = "net")]
    if matches!(cmd, Command::Launch { .. } | Command::Router { .. }) {
        return;
    }
    let _ = cmd;
    let _ = ctrlc::set_handler(|| {
        // An open `--mcap` file is finished by its recorder at the next step
        // (it owns the file); the grace period covers a run that is between
        // steps (synthesis, another estimator's set-up), then the process
        // ends regardless.
        INTERRUPTED.store(true, Ordering::SeqCst);
        let until = std::time::Instant::now() + INTERRUPT_GRACE;
        while OPEN_RECORDINGS.load(Ordering::SeqCst) > 0 && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        eprintln!("\ninterrupted");
        std::process::exit(i32::from(EXIT_INTERRUPTED));
    });
}

/// The `error` of the `etfc.failure` record of a recording finished on
/// Ctrl-C or SIGTERM.
pub(crate) const INTERRUPTED_WHY: &str = "interrupted (Ctrl-C or SIGTERM)";

/// Set by Ctrl-C / SIGTERM (see [`catch_interrupt`]).
pub(crate) static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// `--mcap` files open and not yet finished (`mcap::Recording`).
pub(crate) static OPEN_RECORDINGS: AtomicUsize = AtomicUsize::new(0);

/// How long Ctrl-C waits for the open `--mcap` files to be finished.
const INTERRUPT_GRACE: std::time::Duration = std::time::Duration::from_secs(5);

pub(crate) fn input(message: impl Into<String>) -> Failure {
    Failure::input(message)
}

/// Marks a failure whose command already printed its result (with `--json`,
/// main then prints no second JSON document).
pub(crate) fn reported(mut f: Failure) -> Failure {
    f.reported = true;
    f
}

pub(crate) fn failed(message: impl Into<String>) -> Failure {
    Failure::failed(message)
}

/// The scenario file's word for a graph kind (`[graph].kind`).
fn kind_word(k: etfc::graph::GraphKind) -> String {
    use etfc::graph::GraphKind as K;
    match k {
        K::RandomRegular => "random-regular".into(),
        K::KNearest => "k-nearest".into(),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// Pretty JSON with sorted keys (serde_json's map order), as every command
/// prints and writes it.
pub(crate) fn pretty<T: serde::Serialize>(v: &T) -> String {
    let v = serde_json::to_value(v).expect("serializable");
    serde_json::to_string_pretty(&v).expect("serializable")
}

/// Where results go.
pub(crate) struct Io {
    pub out: Option<PathBuf>,
    pub force: bool,
    pub json: bool,
    /// `--mcap FILE` and the scenario's text (attached to the recording).
    pub mcap: Option<(PathBuf, String)>,
    /// `--foxglove [ADDR]`: the live view.
    pub live: Option<crate::live::LiveOpts>,
    /// `--gif`: frames per second and steps per frame.
    pub gif: Option<(f64, Option<usize>)>,
    /// `--allow-uncovered`: simulate gains that do not cover the scenario.
    pub allow_uncovered: bool,
    /// `--record`: what each estimator's CSV under `--out` holds.
    pub record: etfc::metrics::Record,
}

/// The text of the scenario file (the built-in paper scenario without one).
pub(crate) fn scenario_text(path: Option<&Path>) -> String {
    match path {
        Some(p) => std::fs::read_to_string(p).unwrap_or_default(),
        None => etfc::scenario::PAPER_TOML.to_string(),
    }
}

/// Who runs the network: the simulator, or one process per agent.
pub(crate) enum Runner {
    Simulator,
    #[cfg(feature = "net")]
    Launch(crate::launch::LaunchOpts),
}

/// Applies `--drop/--delay/--fault-seed` over the scenario's `[faults]`.
pub(crate) fn apply_faults(sc: &mut Scenario, f: &FaultArgs) -> Result<(), Failure> {
    let fs = &mut sc.sim.faults;
    if let Some(p) = f.drop {
        if !(p.is_finite() && (0.0..1.0).contains(&p)) {
            return Err(input(format!(
                "simulation set-up: --drop / faults.drop must be a probability in [0, 1) (got {p})"
            )));
        }
        fs.drop = p;
    }
    if let Some(d) = f.delay {
        fs.delay = d;
    }
    if let Some(s) = f.seed {
        fs.seed = s;
    }
    Ok(fs.validate()?)
}

pub(crate) fn load(path: Option<&Path>) -> Result<Scenario, Failure> {
    match path {
        None => Ok(Scenario::paper()),
        Some(p) => Ok(Scenario::from_file(p)?),
    }
}

/// Refuses up front what the synthesis cannot do: a model whose LMI would not
/// fit in memory, a connected graph whose λ2 is numerically 0.
pub(crate) fn synthesis_preflight(sc: &Scenario) -> Result<(), Failure> {
    etfc::ops::check_synthesis(&sc.model, &sc.design)?;
    sc.graph
        .lambda2_lambda_n_for_synthesis(sc.design.sigma)
        .map_err(|e| match e {
            // Name the keys that decide λ2: the graph's kind and size.
            etfc::Error::Graph(m) => input(format!(
                "[graph] (kind = \"{}\", agents = {}): {m}",
                kind_word(sc.graph.kind()),
                sc.graph.n()
            )),
            o => Failure::from(o),
        })?;
    Ok(())
}

pub(crate) fn synth(sc: &Scenario, _json: bool) -> Result<Synthesis, Failure> {
    synthesis_preflight(sc)?;
    let spinner = output::spinner("synthesis");
    let r = synthesis::synthesize(&sc.model, &sc.graph, &sc.design);
    if let Some(b) = spinner {
        b.finish_and_clear();
    }
    Ok(r?)
}

/// A temporary directory removed on drop.
#[cfg(feature = "net")]
pub(crate) struct TempDir(pub PathBuf);

#[cfg(feature = "net")]
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The estimators of `--estimator` (none given: the scenario's list; `all`:
/// every estimator the graph allows), checked against the graph, duplicates
/// dropped, order kept.
pub(crate) fn parse_estimators(
    arg: &[EstimatorArg],
    sc: &Scenario,
) -> Result<Vec<EstimatorKind>, Failure> {
    if arg.is_empty() {
        return Ok(sc.estimators.clone());
    }
    let mut v = Vec::new();
    for a in arg {
        let kinds = match a.kind() {
            Some(e) => vec![e],
            None => etfc::ops::all_estimators(sc),
        };
        for e in kinds {
            if e == EstimatorKind::Cle && !sc.graph.is_complete() {
                return Err(input(
                    "--estimator cle needs a complete graph (every agent simulates the \
                     whole network); this scenario's graph is not complete",
                ));
            }
            if !v.contains(&e) {
                v.push(e);
            }
        }
    }
    Ok(v)
}

pub(crate) fn read_gains(p: &Path, sc: &Scenario) -> Result<etfc::ops::GainsInput, Failure> {
    let text = etfc::limits::read_input(p, "gains file")?;
    let not_a_file = |e: etfc::Error| {
        input(format!(
            "{}: {}",
            p.display(),
            etfc::text::cut_long_lines(&e.to_string(), None)
        ))
    };
    let (g, cert) = Gains::from_json(&text).map_err(not_a_file)?;
    let decay_rate = Gains::recorded_decay_rate(&text).map_err(not_a_file)?;
    g.validate_for(&sc.model)
        .map_err(|e| input(format!("{}: {e}", p.display())))?;
    Ok(etfc::ops::GainsInput {
        gains: g,
        certificate: cert,
        decay_rate,
    })
}
