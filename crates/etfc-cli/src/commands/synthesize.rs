//! `etfc synthesize`: the gains of one scenario, printed and optionally written.

use super::{
    create_failure, failed, input, load, parse_objective, pretty, synth, Failure, JsonArg,
    ObjectiveArg, OutArgs, ScenarioArg,
};
use crate::output;
use clap::Args;
use etfc::synthesis::Synthesis;
use std::path::{Path, PathBuf};

/// Arguments of `etfc synthesize`.
#[derive(Args, Debug)]
#[command(
    mut_arg("out", |a| a.help("Write the gains (docs/method.md §8 JSON, with the certificate) to this file")),
    mut_arg("force", |a| a.help("Overwrite an existing output file"))
)]
pub struct SynthesizeArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// Objective: centered (default), feasibility (as published) or min-gamma.
    #[arg(long, value_parser = parse_objective)]
    pub objective: Option<ObjectiveArg>,
    #[command(flatten)]
    pub out: OutArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

impl SynthesizeArgs {
    /// Runs `etfc synthesize`.
    pub fn run(self) -> Result<(), Failure> {
        let SynthesizeArgs {
            scenario,
            objective,
            out: OutArgs { out, force },
            json: JsonArg { json },
        } = self;
        cmd_synthesize(scenario.path(), objective, out, force, json)
    }
}

fn cmd_synthesize(
    scenario: Option<&Path>,
    objective: Option<ObjectiveArg>,
    out: Option<PathBuf>,
    force: bool,
    json: bool,
) -> Result<(), Failure> {
    let mut sc = load(scenario)?;
    if let Some(o) = objective {
        sc.design.objective = o.into();
    }
    if let Some(p) = &out {
        if p.exists() && !force {
            return Err(input(format!(
                "{} exists; not overwriting it (pass --force to replace it)",
                p.display()
            )));
        }
    }
    let s = synth(&sc, json)?;
    if let Some(p) = &out {
        write_gains(p, &s, force)?;
    }
    if json {
        let mut summary = etfc::ops::SynthesisSummary::of(&s);
        summary.gains_file = out.as_ref().map(|p| p.display().to_string());
        println!("{}", pretty(&summary));
    } else {
        output::print_synthesis(&s);
        if let Some(p) = &out {
            println!("gains written to {}", p.display());
        }
    }
    Ok(())
}

pub(crate) fn write_gains(p: &Path, s: &Synthesis, force: bool) -> Result<(), Failure> {
    use std::io::Write;
    // The library writes the file, so that a Rust caller writes the same one.
    let text = etfc::ops::gains_file(s);
    let mut f = output::create(p, force).map_err(create_failure)?;
    f.write_all(text.as_bytes())
        .and_then(|_| f.flush())
        .map_err(|e| failed(format!("writing {}: {e}", p.display())))
}
