//! `etfc paper`: the paper's scenario end to end, with Table I.

use super::simulate::{cmd_simulate, RecordArgs};
use super::{Failure, Io, JsonArg, OutArgs, Runner};
use clap::Args;
use etfc::scenario::Scenario;

/// Arguments of `etfc paper`.
#[derive(Args, Debug)]
#[command(mut_arg("out", |a| a.help("Write CSV time series, results.json, gains.json and figures here")))]
pub struct PaperArgs {
    #[command(flatten)]
    pub out: OutArgs,
    #[command(flatten)]
    pub record: RecordArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

impl PaperArgs {
    /// Runs `etfc paper`.
    pub fn run(self) -> Result<(), Failure> {
        let io = Io {
            out: self.out.out,
            force: self.out.force,
            json: self.json.json,
            gif: self.record.gif(),
            record: self.record.record,
            mcap: self
                .record
                .mcap
                .map(|p| (p, etfc::scenario::PAPER_TOML.to_string())),
            live: self.record.live.opts().map_err(super::input)?,
            allow_uncovered: false,
        };
        cmd_simulate(Scenario::paper(), None, &[], io, true, &Runner::Simulator)
    }
}
