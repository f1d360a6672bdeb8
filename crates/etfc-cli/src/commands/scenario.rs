//! `etfc scenario --example`: the annotated example scenario.

use super::{input, Failure};
use clap::Args;

/// Arguments of `etfc scenario`.
#[derive(Args, Debug)]
pub struct ScenarioArgs {
    /// Print the annotated example scenario (the paper's) on stdout.
    #[arg(long)]
    pub example: bool,
}

impl ScenarioArgs {
    /// Runs `etfc scenario`.
    pub fn run(self) -> Result<(), Failure> {
        if !self.example {
            return Err(input(
                "nothing to do: `etfc scenario --example` prints the annotated example",
            ));
        }
        print!("{}", etfc::scenario::PAPER_TOML);
        Ok(())
    }
}
