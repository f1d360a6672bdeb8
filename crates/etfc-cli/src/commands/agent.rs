//! `etfc agent`: one agent as a process, over Zenoh (glue to `crate::net`).

use super::{
    create_failure, failed, input, load, parse_one_estimator, read_gains, synth, Failure,
    FaultArgs, ScenarioArg,
};
use crate::output;
use clap::Args;
use etfc::scenario::Scenario;
use std::path::{Path, PathBuf};

/// Arguments of `etfc agent`.
#[derive(Args, Debug)]
#[command(
    mut_arg("out", |a| a.help("Write the report (JSON) here instead of stdout")),
    mut_arg("force", |a| a.help("Overwrite an existing report file"))
)]
pub struct AgentArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// The scenario file, as an option (same as the positional argument).
    #[arg(
        long = "scenario",
        value_name = "SCENARIO",
        conflicts_with = "scenario"
    )]
    pub scenario_opt: Option<PathBuf>,
    /// Gains file (docs/method.md §8 JSON); default: synthesize (deterministic, so every
    /// agent gets the same gains).
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// This agent's number, 1..N.
    #[arg(long)]
    pub id: usize,
    /// zoh, ole or cle (default: the scenario's first estimator).
    #[arg(long, value_parser = parse_one_estimator)]
    pub estimator: Option<etfc::estimator::EstimatorKind>,
    /// Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub listen: Option<String>,
    /// Zenoh endpoints of other agents to connect to (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Name of the run (agents of one network must share it).
    #[arg(long, default_value = "etfc")]
    pub run: String,
    /// lockstep (a step barrier; equals `simulate`) or realtime (ticks at Ts).
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: crate::net::Mode,
    /// Longest wait for the other agents, seconds (start-up and each barrier).
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub out: super::OutArgs,
    /// Exit when stdin closes (set by `etfc launch`).
    #[arg(long, hide = true)]
    pub supervised: bool,
    #[command(flatten)]
    pub faults: FaultArgs,
    /// Record this agent's own view as an MCAP file (its pose, reference,
    /// trigger terms and the messages it sent; docs/visualize.md).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    #[command(flatten)]
    pub net: crate::net::NetArgs,
    #[command(flatten)]
    pub ros2: crate::ros2::Ros2Args,
}

impl AgentArgs {
    /// Runs `etfc agent`.
    pub fn run(self) -> Result<(), Failure> {
        if self.supervised {
            exit_when_stdin_closes();
        }
        let scenario = self.scenario.scenario.or(self.scenario_opt);
        let mut sc = load(scenario.as_deref())?;
        super::apply_faults(&mut sc, &self.faults)?;
        cmd_agent(
            sc,
            self.gains.as_deref(),
            self.id,
            self.estimator,
            crate::net::Endpoints {
                listen: self.listen,
                connect: self.connect,
                run: self.run,
                net: self.net,
                ros2: self.ros2,
            },
            self.mode,
            self.timeout,
            self.out.out,
            self.out.force,
            self.mcap
                .map(|p| (p, super::scenario_text(scenario.as_deref()))),
        )
    }
}

/// This process's open agent recording ([`crate::mcap::AGENT_RECORDING`]).
fn recording() -> std::sync::MutexGuard<'static, Option<crate::mcap::AgentRecording>> {
    crate::mcap::AGENT_RECORDING
        .lock()
        .unwrap_or_else(|p| p.into_inner())
}

/// A supervised agent exits as soon as its launcher goes away (stdin closes).
fn exit_when_stdin_closes() {
    std::thread::spawn(|| {
        use std::io::Read;
        let mut buf = [0u8; 64];
        let mut stdin = std::io::stdin();
        while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
        // Nobody reads this agent's output any more: it was stopped from
        // outside, as by a signal.
        eprintln!("error: {}", crate::net_error::NetError::LauncherGone);
        std::process::exit(i32::from(super::EXIT_INTERRUPTED));
    });
}

/// Size: about 85 lines: arguments to `AgentArgs`, the run, the report (one block each).
#[allow(clippy::too_many_arguments)]
fn cmd_agent(
    sc: Scenario,
    gains_file: Option<&Path>,
    id: usize,
    estimator: Option<etfc::estimator::EstimatorKind>,
    ep: crate::net::Endpoints,
    mode: crate::net::Mode,
    timeout: f64,
    out: Option<PathBuf>,
    force: bool,
    mcap: Option<(PathBuf, String)>,
) -> Result<(), Failure> {
    if id == 0 || id > sc.graph.n() {
        return Err(input(format!(
            "--id {id}: agents are numbered 1..{}",
            sc.graph.n()
        )));
    }
    if !(timeout.is_finite() && timeout > 0.0) {
        return Err(input("--timeout must be positive seconds"));
    }
    let est = estimator.unwrap_or(sc.estimators[0]);
    if let Some(p) = &out {
        if p.exists() && !force {
            return Err(input(format!(
                "{} exists; pass --force to overwrite it",
                p.display()
            )));
        }
    }
    // The recording's file is created before the run: a bad path is bad input.
    let mcap_file = match &mcap {
        Some((p, _)) => {
            if p.exists() && !force {
                return Err(input(format!(
                    "--mcap: {} exists; not overwriting it (pass --force to replace it)",
                    p.display()
                )));
            }
            Some(output::create(p, force).map_err(|e| input(format!("--mcap: {e}")))?)
        }
        None => None,
    };
    let gains = match gains_file {
        Some(p) => read_gains(p, &sc)?.gains,
        None => synth(&sc, false)?.gains,
    };
    if let (Some((p, text)), Some(file)) = (&mcap, mcap_file) {
        // The agent's own view, written step by step (docs/visualize.md).
        let view = crate::mcap::AgentView {
            id: id - 1,
            estimator: est,
            ts: sc.model.ts,
            name: &sc.name,
            scenario_text: text,
            reference: &sc.sim.references[id - 1],
        };
        let rec = crate::mcap::AgentRecording::open(file, p, &view).map_err(failed)?;
        *recording() = Some(rec);
    }
    let args = crate::net::AgentArgs {
        scenario: sc,
        gains,
        id: id - 1,
        estimator: est,
        endpoints: ep,
        mode,
        timeout,
    };
    let run = crate::net::run_agent(&args);
    if let Some(rec) = recording().take() {
        match &run {
            Ok(_) => rec.finish().map_err(failed)?,
            Err(_) if super::INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) => {
                let _ = rec.abandon(super::INTERRUPTED_WHY);
                eprintln!("\ninterrupted");
                std::process::exit(i32::from(super::EXIT_INTERRUPTED));
            }
            Err(f) => rec.abandon(&f.message).map_err(failed)?,
        }
    }
    let report = run?;
    let text = serde_json::to_string(&report).expect("json");
    match out {
        Some(p) => {
            use std::io::Write;
            let mut f = output::create(&p, force).map_err(create_failure)?;
            f.write_all(text.as_bytes())
                .and_then(|_| f.flush())
                .map_err(|e| failed(format!("writing {}: {e}", p.display())))?;
        }
        None => println!("{text}"),
    }
    Ok(())
}
