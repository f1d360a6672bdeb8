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
    /// Print speed-ups against a saved `etfc bench --json` (e.g. of an older build).
    #[arg(long, value_name = "OLD.json")]
    pub compare: Option<std::path::PathBuf>,
    /// Also the million-agent rows (random 6-regular, normalized: graph,
    /// λ2/λN, synthesis, ZOH and OLE for 1001 steps, peak memory).
    #[arg(long, conflicts_with = "quick")]
    pub million: bool,
    #[command(flatten)]
    pub json: JsonArg,
}

impl BenchArgs {
    /// Runs `etfc bench`.
    pub fn run(self) -> Result<(), Failure> {
        if self.recording {
            crate::bench::recording(self.json.json)
        } else {
            crate::bench::run(&crate::bench::Options {
                quick: self.quick,
                json: self.json.json,
                compare: self.compare,
                million: self.million,
            })
        }
    }
}
