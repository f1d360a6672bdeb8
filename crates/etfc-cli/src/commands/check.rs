//! `etfc check`: validate a scenario and print the derived problem, without solving.

use super::{load, synthesis_preflight, Failure, JsonArg, ScenarioArg};
use clap::Args;
use etfc::synthesis;
use serde_json::json;
use std::path::Path;

/// Arguments of `etfc check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    #[command(flatten)]
    pub json: JsonArg,
}

impl CheckArgs {
    /// Runs `etfc check`.
    pub fn run(self) -> Result<(), Failure> {
        cmd_check(self.scenario.path(), self.json.json)
    }
}

/// Size: about 120 lines, mostly the printed report: one block per check, in the order printed.
fn cmd_check(scenario: Option<&Path>, json: bool) -> Result<(), Failure> {
    let sc = load(scenario)?;
    let (l2, ln) = sc.graph.lambda2_lambda_n()?;
    // A valid scenario can still be out of the synthesis's reach: say so
    // (simulate and verify with --gains still work), without building the LMI.
    if let Err(f) = synthesis_preflight(&sc) {
        eprintln!(
            "warning: the scenario is valid, but synthesis would be refused: {}",
            f.message
        );
        if json {
            let (n_vars, n_lmis, lmi_dim, bytes) =
                etfc::ops::synthesis_estimate(&sc.model, &sc.design);
            let v = json!({
                "name": sc.name, "agents": sc.graph.n(), "lambda2": l2, "lambda_n": ln,
                "synthesis_refused": f.message, "lmis": n_lmis, "lmi_dim": lmi_dim,
                "variables": n_vars, "synthesis_bytes_estimate": bytes,
            });
            println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        } else {
            println!(
                "scenario `{}`: valid; N = {}, λ2 = {}, λN = {}",
                sc.name,
                sc.graph.n(),
                etfc::text::num(l2),
                etfc::text::num(ln)
            );
        }
        return Ok(());
    }
    let size = synthesis::problem_size(&sc.model, &sc.graph, &sc.design)?;
    let m = &sc.model;
    let sigma_ok = sc.design.sigma * ln * ln < 1.0;
    if json {
        let v = json!({
            "name": sc.name,
            "agents": sc.graph.n(),
            "edges": sc.graph.n_edges(),
            "graph": sc.graph.kind().name(),
            "spectrum": sc.graph.spectrum_method(),
            "nx": m.nx(), "nu": m.nu(), "nw": m.nw(), "ny": m.ny(), "ntheta": m.ntheta(),
            "vertices": m.n_vertices(),
            "lambda2": l2, "lambda_n": ln, "lambda_ratio": ln / l2,
            "sigma_lambda_n_sq": sc.design.sigma * ln * ln,
            "lmis": size.n_lmis, "lmi_dim": size.lmi_dim, "npsi": size.npsi, "variables": size.n_vars,
            "estimators": sc.estimators.iter().map(|e| e.name()).collect::<Vec<_>>(),
            "steps": sc.sim.steps(m.ts),
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(());
    }
    println!("scenario `{}`: valid", sc.name);
    println!(
        "  agents N = {} ({} graph, {} edges); nx = {}, nu = {}, nw = {}, ny = {}, nθ = {} ({} vertices)",
        sc.graph.n(),
        sc.graph.kind().name(),
        sc.graph.n_edges(),
        m.nx(),
        m.nu(),
        m.nw(),
        m.ny(),
        m.ntheta(),
        m.n_vertices()
    );
    // Sensible precision: a ring of 10⁶ agents has λ2 ≈ 4e-11, not "0.000000".
    let ratio = ln / l2;
    println!(
        "  λ2 = {}, λN = {}, λN/λ2 = {}",
        etfc::text::num(l2),
        etfc::text::num(ln),
        if ratio.is_finite() && ratio < 1e6 {
            format!("{ratio:.4}")
        } else {
            etfc::text::sci(ratio)
        }
    );
    if sc.graph.spectrum_method() == etfc::graph::SpectrumMethod::LanczosBracket {
        println!(
            "  λ2 and λN are a bracket (N > {}): the Lanczos Ritz values widened outward by \
             their residuals, so the synthesis is conservative (docs/scenario.md, graphs)",
            etfc::graph::LANCZOS_BRACKET_MIN
        );
    }
    println!(
        "  stability refers to the formation-error modes λ2 … λN: the λ = 0 mode keeps {} \
         eigenvalues exactly at 1 (1ᵀL = 0: the average of ζ never changes)",
        m.ny()
    );
    println!(
        "  synthesis: {} LMIs of size {} (S is {}×{}), {} scalar variables — independent of N",
        size.n_lmis, size.lmi_dim, size.npsi, size.npsi, size.n_vars
    );
    if size.n_agreement_lmis > 0 {
        println!(
            "  agreement mode (stabilize_agreement): {} more LMIs of size {} in one common Q",
            size.n_agreement_lmis, size.agreement_lmi_dim
        );
    }
    println!(
        "  σ·λN² = {:.4e} {}",
        sc.design.sigma * ln * ln,
        if sigma_ok {
            "< 1 (necessary for feasibility)"
        } else {
            "≥ 1: the LMI is infeasible (the e→η̂ block needs σ·λN² < 1)"
        }
    );
    println!(
        "  simulation: {} steps of {} s; estimators {}",
        sc.sim.steps(m.ts),
        m.ts,
        sc.estimators
            .iter()
            .map(|e| e.name())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
