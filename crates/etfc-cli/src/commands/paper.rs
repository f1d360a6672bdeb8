//! `etfc paper`: the paper's scenario end to end, with Table I.

use super::simulate::{cmd_simulate, RecordArgs};
use super::{Failure, Io, JsonArg, Runner};
use clap::Args;
use etfc::scenario::Scenario;
use std::path::PathBuf;

/// Arguments of `etfc paper`.
#[derive(Args, Debug)]
pub struct PaperArgs {
    /// Write CSV time series, results.json, gains.json and figures here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub record: RecordArgs,
    /// Overwrite existing files in the output directory.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub json: JsonArg,
}

impl PaperArgs {
    /// Runs `etfc paper`.
    pub fn run(self) -> Result<(), Failure> {
        let io = Io {
            out: self.out,
            force: self.force,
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
