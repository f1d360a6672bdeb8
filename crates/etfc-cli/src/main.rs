//! `etfc`: event-triggered formation control from the command line.
//!
//! A thin layer over the `etfc` library: argument parsing, files, tables,
//! figures and progress bars. Exit codes: 0 success, 1 a computation failed
//! (infeasible LMI, solver failure, failed check, a failing write), 2 bad input
//! (including a missing or unreadable input file and input over a documented
//! size limit), 130 interrupted (Ctrl-C).

mod animation;
mod bench;
mod commands;
#[cfg(feature = "net")]
mod launch;
mod mcap;
#[cfg(feature = "net")]
mod net;
mod output;
mod plots;
#[cfg(feature = "net")]
mod protocol;
mod select;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Event-triggered ℓ2-optimal formation control of polytopic LPV agents
/// (Gebhardt, Saadabadi & Werner, CDC 2022).
#[derive(Parser, Debug)]
#[command(
    name = "etfc",
    version,
    about = "Event-triggered ℓ2-optimal formation control of polytopic LPV agents \
             (Gebhardt, Saadabadi & Werner, CDC 2022): synthesize gain-scheduled gains \
             with a certified ℓ2 bound, simulate the network with event-triggered \
             communication, verify any tool's gains, sweep σ or message loss",
    long_about = None,
    after_help = "Scenario and gains arguments take `-` for standard input. Exit codes: 0 \
                  success, 1 a computation failed, 2 bad input (or input over a size \
                  limit; ETFC_MAX_INPUT_MB and ETFC_MAX_MEMORY_MB raise the limits), 130 \
                  interrupted. With --json, errors are printed on stdout too, as \
                  {\"error\": {...}, \"exit_code\": N}.",
    disable_help_subcommand = true
)]
pub struct Cli {
    /// No progress bars or spinners (they are drawn only when stderr is a terminal).
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Synthesize gain-scheduled vertex gains and the ℓ2 bound γ (paper §IV).
    Synthesize {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Objective: centered (default), feasibility (as published) or min-gamma.
        #[arg(long)]
        objective: Option<String>,
        /// Write the gains (docs/method.md §8 JSON, with the certificate) to this file.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite an existing output file.
        #[arg(long)]
        force: bool,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Simulate the closed-loop network with event-triggered communication.
    Simulate {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Gains file (docs/method.md §8 JSON) from any tool; default: synthesize first.
        #[arg(long)]
        gains: Option<PathBuf>,
        /// zoh, ole, cle or all (default: the scenario's list).
        #[arg(long)]
        estimator: Option<String>,
        /// Write CSV time series, results.json and figures into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Record the run as an MCAP file (Foxglove: poses, references, trigger
        /// events, formation errors; docs/visualize.md).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
        /// With --out: also write formation.gif (the formation moving, trigger
        /// events flashing).
        #[arg(long)]
        gif: bool,
        /// Frames per second of formation.gif.
        #[arg(long, value_name = "FPS", default_value_t = 10.0, requires = "gif")]
        gif_fps: f64,
        /// Simulation steps per frame of formation.gif (default: real time at --gif-fps).
        #[arg(long, value_name = "STEPS", requires = "gif")]
        gif_step: Option<usize>,
        /// Overwrite existing files in the output directory.
        #[arg(long)]
        force: bool,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        faults: FaultArgs,
    },
    /// Reproduce the paper end to end: synthesis, the three estimators, Table I.
    Paper {
        /// Write CSV time series, results.json, gains.json and figures here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Record the run as an MCAP file (Foxglove: poses, references, trigger
        /// events, formation errors; docs/visualize.md).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
        /// With --out: also write formation.gif (the formation moving, trigger
        /// events flashing).
        #[arg(long)]
        gif: bool,
        /// Frames per second of formation.gif.
        #[arg(long, value_name = "FPS", default_value_t = 10.0, requires = "gif")]
        gif_fps: f64,
        /// Simulation steps per frame of formation.gif (default: real time at --gif-fps).
        #[arg(long, value_name = "STEPS", requires = "gif")]
        gif_step: Option<usize>,
        /// Overwrite existing files in the output directory.
        #[arg(long)]
        force: bool,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Validate a scenario and print the derived problem without solving.
    Check {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Check, don't trust: verify gains from any tool against the paper's guarantees.
    Verify {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Gains file (docs/method.md §8 JSON); default: synthesize first.
        #[arg(long)]
        gains: Option<PathBuf>,
        /// Seed of the random signals of the ℓ2 simulation test.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Number of ℓ2 simulation runs (at least 1).
        #[arg(long, default_value_t = 6)]
        runs: usize,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Sweep the trigger level σ (synthesis and every estimator per σ) or the
    /// message-loss probability (one synthesis, every estimator per probability),
    /// in parallel over the points.
    #[command(group(clap::ArgGroup::new("axis").required(true).args(["sigma", "loss"])))]
    Sweep {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// σ values: `a,b,c`, `START:STOP:COUNT` or `START:STOP:COUNTlog`.
        #[arg(long, allow_hyphen_values = true)]
        sigma: Option<String>,
        /// Loss probabilities in [0, 1), same syntax as --sigma; the gains are
        /// synthesized once at the scenario's σ, --delay and --fault-seed apply
        /// to every point.
        #[arg(
            long,
            value_name = "LIST",
            conflicts_with = "drop",
            allow_hyphen_values = true
        )]
        loss: Option<String>,
        /// With --loss: gains file (docs/method.md §8 JSON) instead of synthesizing.
        #[arg(long, requires = "loss")]
        gains: Option<PathBuf>,
        /// zoh, ole, cle or all (default: the scenario's list).
        #[arg(long)]
        estimator: Option<String>,
        /// Write sweep.csv, sweep.json and tradeoff.{png,svg} (σ), or loss.csv,
        /// loss.json and loss.{png,svg} (loss) here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite existing files in the output directory.
        #[arg(long)]
        force: bool,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        faults: FaultArgs,
    },
    /// Run one agent as a process: its plant, estimates, trigger and controller,
    /// exchanging its messages with its neighbours over Zenoh.
    #[cfg(feature = "net")]
    Agent {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// The scenario file, as an option (same as the positional argument).
        #[arg(
            long = "scenario",
            value_name = "SCENARIO",
            conflicts_with = "scenario"
        )]
        scenario_opt: Option<PathBuf>,
        /// Gains file (docs/method.md §8 JSON); default: synthesize (deterministic, so every
        /// agent gets the same gains).
        #[arg(long)]
        gains: Option<PathBuf>,
        /// This agent's number, 1..N.
        #[arg(long)]
        id: usize,
        /// zoh, ole or cle (default: the scenario's first estimator).
        #[arg(long)]
        estimator: Option<String>,
        /// Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447.
        #[arg(long)]
        listen: Option<String>,
        /// Zenoh endpoints of other agents to connect to (repeatable).
        #[arg(long)]
        connect: Vec<String>,
        /// Name of the run (agents of one network must share it).
        #[arg(long, default_value = "etfc")]
        run: String,
        /// lockstep (a step barrier; equals `simulate`) or realtime (ticks at Ts).
        #[arg(long, value_enum, default_value = "lockstep")]
        mode: net::Mode,
        /// Longest wait for the other agents, seconds (start-up and each barrier).
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
        /// Write the report (JSON) here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite an existing report file.
        #[arg(long)]
        force: bool,
        /// Exit when stdin closes (set by `etfc launch`).
        #[arg(long, hide = true)]
        supervised: bool,
        #[command(flatten)]
        faults: FaultArgs,
        #[command(flatten)]
        net: net::NetArgs,
    },
    /// Start one process per agent on this machine (Zenoh over loopback), collect
    /// their results and report as `simulate` does.
    #[cfg(feature = "net")]
    Launch {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Gains file (docs/method.md §8 JSON); default: synthesize first.
        #[arg(long)]
        gains: Option<PathBuf>,
        /// zoh, ole, cle or all (default: the scenario's list).
        #[arg(long)]
        estimator: Option<String>,
        /// lockstep (equals `simulate` bit for bit) or realtime.
        #[arg(long, value_enum, default_value = "lockstep")]
        mode: net::Mode,
        /// Longest wait of an agent for the others, seconds.
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
        /// Longest run of the whole network, seconds.
        #[arg(long, default_value_t = 600.0)]
        deadline: f64,
        /// Write CSV time series, results.json and figures into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Record the run as an MCAP file (Foxglove: poses, references, trigger
        /// events, formation errors; docs/visualize.md).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
        /// Overwrite existing files in the output directory.
        #[arg(long)]
        force: bool,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        faults: FaultArgs,
        #[command(flatten)]
        net: launch::LaunchNetArgs,
    },
    /// A Zenoh router (Zenoh's own, as in `zenohd`) for agents on several
    /// machines (`etfc agent --client --connect tcp/ROUTER:PORT`).
    #[cfg(feature = "net")]
    Router {
        /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447.
        #[arg(long, default_value = "tcp/127.0.0.1:7447")]
        listen: String,
        #[command(flatten)]
        net: net::NetArgs,
    },
    /// Time synthesis, the paper pipeline and simulations up to N = 10,000.
    Bench {
        /// Only N = 3 and 100 (a quick smoke run).
        #[arg(long)]
        quick: bool,
        /// Only the cost of `--mcap` recording at N = 10,000 (simulation alone
        /// vs simulation with the recording written to a temporary file).
        #[arg(long, conflicts_with = "quick")]
        recording: bool,
        /// Print machine-readable JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Scenario files: print the annotated example.
    Scenario {
        /// Print the annotated example scenario (the paper's) on stdout.
        #[arg(long)]
        example: bool,
    },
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
            Command::Synthesize { json, .. }
            | Command::Simulate { json, .. }
            | Command::Paper { json, .. }
            | Command::Check { json, .. }
            | Command::Verify { json, .. }
            | Command::Sweep { json, .. }
            | Command::Bench { json, .. } => *json,
            #[cfg(feature = "net")]
            Command::Launch { json, .. } => *json,
            _ => false,
        }
    }
}

/// Message loss and delay (beyond the paper), overriding the scenario's `[faults]`.
#[derive(Args, Debug, Clone, Default)]
pub struct FaultArgs {
    /// Probability that one message to one neighbour is lost, in [0, 1).
    #[arg(long = "drop", value_name = "P")]
    pub drop: Option<f64>,
    /// Delay of every message, in steps of Ts.
    #[arg(long = "delay", value_name = "STEPS")]
    pub delay: Option<usize>,
    /// Seed of the loss decisions.
    #[arg(long = "fault-seed", value_name = "SEED")]
    pub seed: Option<u64>,
}

/// Restores the default SIGPIPE action so that `etfc … | head` ends quietly
/// instead of panicking on a closed pipe (Rust ignores SIGPIPE by default).
#[cfg(unix)]
fn default_sigpipe() {
    extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    // SAFETY: SIGPIPE = 13 and SIG_DFL = 0 on Linux and the BSDs; called
    // before any thread is started.
    unsafe {
        signal(13, 0);
    }
}

/// `etfc help [COMMAND]` (and `etfc help --help`).
fn print_help(command: Option<&str>) -> ExitCode {
    use clap::CommandFactory;
    let mut cli = Cli::command();
    let shown = match command {
        None => cli.print_help(),
        Some(name) => match cli.find_subcommand_mut(name) {
            Some(sub) => sub.print_help(),
            None => {
                let names: Vec<String> = Cli::command()
                    .get_subcommands()
                    .map(|c| c.get_name().to_string())
                    .collect();
                eprintln!(
                    "error: `{}` is not a command (commands: {})",
                    etfc::text::escape(name),
                    names.join(", ")
                );
                return ExitCode::from(2);
            }
        },
    };
    let _ = shown;
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    #[cfg(unix)]
    default_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    if cli.quiet {
        // SAFETY (edition 2021: safe fn): no other thread runs yet.
        std::env::set_var("ETFC_QUIET", "1");
    }
    if let Command::Help { command } = &cli.command {
        return print_help(command.as_deref());
    }
    commands::catch_interrupt(&cli.command);
    let json = cli.command.json();
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", e.message);
            if json && e.status.as_deref() != Some(commands::REPORTED) {
                let status = e
                    .status
                    .clone()
                    .unwrap_or_else(|| if e.code == 2 { "bad-input" } else { "failed" }.into());
                let v = serde_json::json!({
                    "status": status,
                    "error": {"message": e.message, "status": status},
                    "exit_code": e.code,
                });
                println!("{}", serde_json::to_string_pretty(&v).expect("json"));
            }
            ExitCode::from(e.code)
        }
    }
}
