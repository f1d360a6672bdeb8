//! `etfc launch`: one process per agent on this machine, reported as `simulate` does.

use super::simulate::cmd_simulate;
use super::{
    input, load, scenario_text, EstimatorsArg, Failure, FaultArgs, Io, JsonArg, OutArgs, Runner,
    ScenarioArg,
};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `etfc launch`.
#[derive(Args, Debug)]
#[command(mut_arg("out", |a| a.help("Write CSV time series, results.json and figures into this directory")))]
pub struct LaunchArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// Gains file (docs/method.md §8 JSON); default: synthesize first.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// With --gains: simulate even when the gains do not cover the scenario
    /// (designed for a smaller σ, or failing the recheck at its λ range); a
    /// loud warning instead of a refusal.
    #[arg(long, requires = "gains")]
    pub allow_uncovered: bool,
    #[command(flatten)]
    pub estimator: EstimatorsArg,
    /// lockstep (equals `simulate` bit for bit) or realtime.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: crate::net::Mode,
    /// Longest wait of an agent for the others, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Longest run of the whole network, seconds.
    #[arg(long, default_value_t = 600.0)]
    pub deadline: f64,
    #[command(flatten)]
    pub out: OutArgs,
    /// Record the run as an MCAP file (Foxglove: poses, references, trigger
    /// events, formation errors; docs/visualize.md).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
    #[command(flatten)]
    pub json: JsonArg,
    #[command(flatten)]
    pub faults: FaultArgs,
    #[command(flatten)]
    pub net: crate::launch::LaunchNetArgs,
}

impl LaunchArgs {
    /// Runs `etfc launch`.
    pub fn run(self) -> Result<(), Failure> {
        let LaunchArgs {
            scenario,
            gains,
            allow_uncovered,
            estimator,
            mode,
            timeout,
            deadline,
            out: OutArgs { out, force },
            mcap,
            live,
            json: JsonArg { json },
            faults,
            net,
        } = self;
        let mut sc = load(scenario.path())?;
        super::apply_faults(&mut sc, &faults)?;
        if !(timeout.is_finite() && timeout > 0.0 && deadline.is_finite() && deadline > 0.0) {
            return Err(input("--timeout and --deadline must be positive seconds"));
        }
        let f = sc.sim.faults;
        let mcap = mcap.map(|p| (p, scenario_text(scenario.path())));
        let opts = crate::launch::LaunchOpts {
            scenario: scenario.scenario,
            mode,
            timeout,
            deadline,
            fault_args: vec![
                "--drop".into(),
                f.drop.to_string(),
                "--delay".into(),
                f.delay.to_string(),
                "--fault-seed".into(),
                f.seed.to_string(),
            ],
            net,
        };
        let io = Io {
            out,
            force,
            json,
            mcap,
            live: live.launch_opts().map_err(input)?,
            gif: None,
            allow_uncovered,
            record: Default::default(),
        };
        cmd_simulate(
            sc,
            gains.as_deref(),
            &estimator.estimator,
            io,
            false,
            &Runner::Launch(opts),
        )
    }
}
