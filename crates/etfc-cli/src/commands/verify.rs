//! `etfc verify`: check gains from any tool against the paper's guarantees.

use super::{failed, input, load, read_gains, reported, synth, Failure, JsonArg, ScenarioArg};
use crate::output;
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `etfc verify`.
#[derive(Args, Debug)]
pub struct VerifyArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// Gains file (docs/method.md §8 JSON); default: synthesize first.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Seed of the random signals of the ℓ2 simulation test.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of ℓ2 simulation runs (at least 1).
    #[arg(long, default_value_t = 6)]
    pub runs: usize,
    #[command(flatten)]
    pub json: JsonArg,
}

impl VerifyArgs {
    /// Runs `etfc verify`.
    pub fn run(self) -> Result<(), Failure> {
        if self.runs == 0 {
            return Err(input(
                "--runs 0: the ℓ2 simulation test needs at least one run (a check on zero \
                 runs would pass vacuously)",
            ));
        }
        cmd_verify(
            self.scenario.path(),
            self.gains.as_deref(),
            self.seed,
            self.runs,
            self.json.json,
        )
    }
}

fn cmd_verify(
    scenario: Option<&Path>,
    gains_file: Option<&Path>,
    seed: u64,
    runs: usize,
    json: bool,
) -> Result<(), Failure> {
    let sc = load(scenario)?;
    let (gains, cert) = match gains_file {
        Some(p) => {
            let given = read_gains(p, &sc)?;
            (given.gains, given.certificate)
        }
        None => {
            let s = synth(&sc, json)?;
            (s.gains, Some(s.certificate))
        }
    };
    let opts = etfc::verify::VerifyOptions {
        seed,
        l2_runs: runs,
        ..Default::default()
    };
    // The gains-only certificate solves an LMI of the synthesis's size.
    etfc::ops::check_synthesis(&sc.model, &sc.design)?;
    let spinner = output::spinner("verify");
    let report = etfc::verify::verify(
        &sc.model,
        &sc.graph,
        &sc.design,
        &gains,
        cert.as_ref(),
        &opts,
    );
    if let Some(b) = spinner {
        b.finish_and_clear();
    }
    let report = report?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report).expect("json"));
    } else {
        print_report(&sc.name, &report);
    }
    if report.passed {
        Ok(())
    } else {
        Err(reported(failed(
            "verification failed (see the FAIL items above)",
        )))
    }
}

/// The human-readable report of `etfc verify`: the headline, one line per
/// item, the verdict.
fn print_report(name: &str, report: &etfc::verify::VerifyReport) {
    // A certificate that was not found proves nothing: never "proves γ = NaN".
    let proves = if report.gamma_certified.is_finite() {
        format!(
            "the gains-only certificate proves γ = {:.6}",
            report.gamma_certified
        )
    } else {
        "no gains-only certificate was found (no γ is proven)".to_string()
    };
    println!(
        "verify `{}`: gains claim γ = {}; {proves}",
        name,
        claimed(report.gamma_claimed)
    );
    for it in &report.items {
        println!(
            "  {} {:<27} [{}] {}",
            if it.passed { "PASS" } else { "FAIL" },
            it.name,
            it.scope.words(),
            it.detail
        );
    }
    println!(
        "{}",
        if report.passed {
            "all checks passed"
        } else {
            "SOME CHECKS FAILED"
        }
    );
}

/// The claimed γ for the headline: six decimals as before, words for a
/// missing or non-finite claim.
fn claimed(g: f64) -> String {
    if g.is_finite() {
        format!("{g:.6}")
    } else {
        etfc::text::num(g)
    }
}
