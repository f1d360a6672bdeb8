//! `etfc synthesize`: the gains of one scenario, printed and optionally written.

use super::{
    create_failure, failed, input, load, parse_objective, synth, Failure, JsonArg, ObjectiveArg,
    OutArgs, ScenarioArg,
};
use crate::output;
use clap::Args;
use etfc::synthesis::Synthesis;
use serde_json::json;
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
        let mut v = output::synthesis_json(&s);
        if let Some(p) = &out {
            v["gains_file"] = json!(p.display().to_string());
        }
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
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
    let summary = json!({
        "objective": s.objective.name(),
        "decay_rate": s.decay_rate,
        "gamma_min": s.gamma_min,
        "lambda2": s.lambda2,
        "lambda_n": s.lambda_n,
        "min_lmi_scaled_eigenvalue": s.check.min_lmi_scaled_eigenvalue,
        "spectral_radius": s.check.spectral_radius,
        "agreement_radius": s.check.agreement_radius,
    });
    let text = s.gains.to_json(Some(&s.certificate), Some(summary));
    let mut f = output::create(p, force).map_err(create_failure)?;
    f.write_all(text.as_bytes())
        .and_then(|_| f.flush())
        .map_err(|e| failed(format!("writing {}: {e}", p.display())))
}
