//! `etfc bench`: timings (the measurements live in `crate::bench`).

use super::{Failure, JsonArg};
use clap::Args;

/// Arguments of `etfc bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Only N = 3 and 100 (a quick smoke run).
    #[arg(long)]
    pub quick: bool,
    /// Only the cost of `--mcap` recording at N = 10,000 (simulation alone
    /// vs simulation with the recording written to a temporary file).
    #[arg(long, conflicts_with = "quick")]
    pub recording: bool,
    #[command(flatten)]
    pub json: JsonArg,
}

impl BenchArgs {
    /// Runs `etfc bench`.
    pub fn run(self) -> Result<(), Failure> {
        if self.recording {
            crate::bench::recording(self.json.json)
        } else {
            crate::bench::run(self.quick, self.json.json)
        }
    }
}
