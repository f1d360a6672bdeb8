//! `etfc`: event-triggered formation control from the command line.
//!
//! A thin layer over the `etfc` library: argument parsing, files, tables,
//! figures and progress bars. Exit codes: 0 success, 1 a computation failed
//! (infeasible LMI, solver failure, failed check), 2 bad input.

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
mod select;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Event-triggered ℓ2-optimal formation control of polytopic LPV agents
/// (Gebhardt, Saadabadi & Werner, CDC 2022).
#[derive(Parser, Debug)]
#[command(name = "etfc", version, about, long_about = None)]
pub struct Cli {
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
        /// Write the gains (SPEC §8 JSON, with the certificate) to this file.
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
        /// Gains file (SPEC §8 JSON) from any tool; default: synthesize first.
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
        /// Gains file (SPEC §8 JSON); default: synthesize first.
        #[arg(long)]
        gains: Option<PathBuf>,
        /// Seed of the random signals of the ℓ2 simulation test.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Number of ℓ2 simulation runs.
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
        /// With --loss: gains file (SPEC §8 JSON) instead of synthesizing.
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
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Gains file (SPEC §8 JSON); default: synthesize (deterministic, so every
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
    },
    /// Start one process per agent on this machine (Zenoh over loopback), collect
    /// their results and report as `simulate` does.
    #[cfg(feature = "net")]
    Launch {
        /// Scenario file (TOML); default: the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Gains file (SPEC §8 JSON); default: synthesize first.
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
}

/// Message loss and delay (beyond the paper), overriding the scenario's [faults].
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
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", e.message);
            ExitCode::from(e.code)
        }
    }
}
