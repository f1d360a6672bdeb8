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
mod live;
#[cfg(feature = "net")]
mod live_launch;
mod mcap;
#[cfg(feature = "net")]
mod net;
mod net_error;
mod output;
mod plots;
#[cfg(feature = "net")]
mod protocol;
#[cfg(feature = "net")]
mod ros2;
mod select;

use clap::Parser;
use commands::Command;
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
    // OpenBLAS's idle workers spin until stopped (`etfc::blas`).
    etfc::blas::stop_idle_threads();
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
            if json && !e.reported {
                println!("{}", error_json(&e));
            }
            ExitCode::from(e.exit_code())
        }
    }
}

/// The JSON document of a failure (`--json`, and a supervised agent's stdout):
/// `{"status", "error": {"message", "status"[, "step"]}, "exit_code"}`.
fn error_json(e: &commands::Failure) -> String {
    let mut error = serde_json::json!({"message": e.message, "status": e.status()});
    if let Some(k) = e.step {
        error["step"] = k.into();
    }
    let v = serde_json::json!({
        "status": e.status(),
        "error": error,
        "exit_code": e.exit_code(),
    });
    serde_json::to_string_pretty(&v).expect("json")
}
