//! `etfc router`: Zenoh's router for agents on several machines.

use super::Failure;
use clap::Args;

/// Arguments of `etfc router`.
#[derive(Args, Debug)]
pub struct RouterArgs {
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub listen: String,
    #[command(flatten)]
    pub net: crate::net::NetArgs,
}

impl RouterArgs {
    /// Runs `etfc router`.
    pub fn run(self) -> Result<(), Failure> {
        crate::net::run_router(&self.listen, &self.net)
    }
}
