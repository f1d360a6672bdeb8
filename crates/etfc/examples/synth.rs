use etfc::graph::Graph;
use etfc::model::{LpvModel, UnicycleParams};
use etfc::synthesis::{synthesize, Design, Objective};
fn main() {
    let m = LpvModel::unicycle(&UnicycleParams::default()).unwrap();
    let g = Graph::complete(3).unwrap();
    for obj in [
        Objective::Centered,
        Objective::MinGamma,
        Objective::Feasibility,
    ] {
        let d = Design {
            objective: obj,
            ..Design::default()
        };
        match synthesize(&m, &g, &d) {
            Ok(s) => {
                let fx = s
                    .gains
                    .vertices
                    .iter()
                    .map(|v| v.fx.abs().max())
                    .fold(0.0, f64::max);
                let fz = s
                    .gains
                    .vertices
                    .iter()
                    .map(|v| v.fzeta.abs().max())
                    .fold(0.0, f64::max);
                println!("{:?}: gamma {:.6} gmin {:?} rho {:.6} agree {:.6} |Fx| {:.4e} |Fz| {:.4} minscaled {:.3e} raw {:.3e} solver {:?} total {:.3}s",
                    obj, s.gamma, s.gamma_min, s.check.spectral_radius, s.check.agreement_radius, fx, fz,
                    s.check.min_lmi_scaled_eigenvalue, s.check.min_lmi_eigenvalue, s.solver, s.solve_seconds);
            }
            Err(e) => println!("{obj:?}: {e}"),
        }
    }
}
