//! `verify`: the four checks pass on certified gains and fail, item by item,
//! on gains that break them.

use etfc::gains::Gains;
use etfc::scenario::Scenario;
use etfc::synthesis::{synthesize, Design, Objective};
use etfc::verify::{hinf_norm, verify, VerifyOptions, BACKOFF_SCHEDULE};
use nalgebra::DMatrix;

fn quick() -> VerifyOptions {
    VerifyOptions {
        hinf_grid: 400,
        l2_runs: 3,
        l2_steps: 1500,
        ..Default::default()
    }
}

fn item<'a>(r: &'a etfc::verify::VerifyReport, name: &str) -> &'a etfc::verify::Item {
    r.items.iter().find(|i| i.name == name).unwrap()
}

#[test]
fn certified_gains_pass_every_item_and_the_bounds_are_ordered() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let r = verify(
        &sc.model,
        &sc.graph,
        &sc.design,
        &s.gains,
        Some(&s.certificate),
        &quick(),
    )
    .unwrap();
    assert!(r.passed, "{:#?}", r.items);
    assert_eq!(r.items.len(), 5);
    // H∞ ≤ certified γ ≤ claimed γ; the ℓ2 ratio of any run is below the H∞ norm's bound.
    let hinf = item(&r, "H-infinity norm").value;
    assert!(
        hinf <= r.gamma_certified + 1e-9,
        "{hinf} vs {}",
        r.gamma_certified
    );
    assert!(r.gamma_certified <= s.gamma + 1e-9);
    assert!(item(&r, "l2 bound in simulation").value <= r.gamma_certified);
    assert!(item(&r, "spectral radius").value < 1.0);
}

#[test]
fn gains_of_every_objective_certify() {
    let sc = Scenario::paper();
    for obj in [Objective::MinGamma, Objective::Feasibility] {
        let d = Design {
            objective: obj,
            ..sc.design.clone()
        };
        let s = synthesize(&sc.model, &sc.graph, &d).unwrap();
        let r = verify(
            &sc.model,
            &sc.graph,
            &d,
            &s.gains,
            Some(&s.certificate),
            &quick(),
        )
        .unwrap();
        assert!(r.passed, "{obj:?}: {:#?}", r.items);
    }
}

#[test]
fn destabilizing_gains_fail_with_named_items() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let mut g: Gains = s.gains.clone();
    for v in &mut g.vertices {
        v.fx = -v.fx.clone();
    }
    let r = verify(&sc.model, &sc.graph, &sc.design, &g, None, &quick()).unwrap();
    assert!(!r.passed);
    assert!(!item(&r, "spectral radius").passed);
    assert!(!item(&r, "gains-only certificate").passed);
    assert!(!item(&r, "H-infinity norm").passed);
    assert!(r.items.iter().all(|i| i.name != "synthesis certificate"));
}

#[test]
fn a_certificate_that_does_not_fit_the_gains_fails() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let mut c = s.certificate.clone();
    c.t *= 0.5; // claims a γ the certificate cannot carry
    let r = verify(
        &sc.model,
        &sc.graph,
        &sc.design,
        &s.gains,
        Some(&c),
        &quick(),
    )
    .unwrap();
    assert!(!item(&r, "synthesis certificate").passed, "{:#?}", r.items);
}

#[test]
fn hinf_norm_of_a_first_order_system() {
    // x⁺ = a x + u, y = x: |1/(e^{jω} − a)| peaks at ω = 0 (a > 0) with 1/(1 − a).
    let a = DMatrix::from_element(1, 1, 0.8);
    let b = DMatrix::from_element(1, 1, 1.0);
    let c = DMatrix::from_element(1, 1, 1.0);
    let (g, w) = hinf_norm(&a, &b, &c, 100);
    assert!((g - 5.0).abs() < 1e-9 && w.abs() < 1e-6, "{g} at {w}");
    // a < 0 peaks at ω = π with 1/(1 + |a|)… i.e. 1/(1 − |a|) as well.
    let a = DMatrix::from_element(1, 1, -0.5);
    let (g, w) = hinf_norm(&a, &b, &c, 100);
    assert!(
        (g - 2.0).abs() < 1e-9 && (w - std::f64::consts::PI).abs() < 1e-6,
        "{g} at {w}"
    );
}

#[test]
fn gains_of_the_wrong_size_are_an_input_error() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let mut g = s.gains.clone();
    g.vertices.pop();
    let e = verify(&sc.model, &sc.graph, &sc.design, &g, None, &quick()).unwrap_err();
    assert!(
        e.is_input_error() && e.to_string().contains("vertices"),
        "{e}"
    );
}

/// Starting below γ_min (back-off −1 %), where no `P` can exist, the recheck must
/// fail; the back-off then grows along `BACKOFF_SCHEDULE` and the γ actually
/// certified (γ_min·1.001, not the first γ tried) is reported.
#[test]
fn the_back_off_grows_until_a_p_passes_and_the_certified_gamma_is_reported() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let base = verify(&sc.model, &sc.graph, &sc.design, &s.gains, None, &quick()).unwrap();
    let low = VerifyOptions {
        backoff: -0.01,
        ..quick()
    };
    let r = verify(&sc.model, &sc.graph, &sc.design, &s.gains, None, &low).unwrap();
    let it = item(&r, "gains-only certificate");
    assert!(it.passed, "{}", it.detail);
    assert!(it.detail.contains("raised from"), "{}", it.detail);
    assert_eq!(BACKOFF_SCHEDULE[0], 1e-3);
    // The first back-off of the schedule above −1 %: 1e-3, the default one.
    assert!(
        (r.gamma_certified - base.gamma_certified).abs() <= 1e-9 * base.gamma_certified,
        "{} vs {}",
        r.gamma_certified,
        base.gamma_certified
    );
    assert!(r.gamma_certified <= s.gamma);
}

/// Stable gains for which the theorem's inequality has no solution at any γ:
/// with σ·λN² > 1 the e → η̂ feedthrough alone breaks it. No back-off may rescue
/// it; the other items do not depend on σ and pass.
#[test]
fn stable_gains_without_a_solution_of_the_inequality_fail_at_every_back_off() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let (_, ln) = sc.graph.lambda2_lambda_n().unwrap();
    let d = Design {
        sigma: 1.2 / (ln * ln),
        ..sc.design.clone()
    };
    let r = verify(&sc.model, &sc.graph, &d, &s.gains, None, &quick()).unwrap();
    let it = item(&r, "gains-only certificate");
    assert!(!it.passed, "{}", it.detail);
    assert!(!r.passed);
    assert!(item(&r, "spectral radius").passed);
}

/// A change of state units is a congruence of the analysis LMI: the certified γ
/// does not change (the solvers work in Gramian-scaled coordinates).
#[test]
fn the_gains_only_certificate_does_not_depend_on_state_units() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let base = verify(&sc.model, &sc.graph, &sc.design, &s.gains, None, &quick()).unwrap();
    for k in [1e-3, 1e3] {
        // x' = k·x: B' = kB, C' = C/k, F_x' = F_x/k.
        let mut v = sc.model.vertices.clone();
        for x in &mut v {
            x.bu *= k;
            x.bw *= k;
            x.cy /= k;
        }
        let m = sc.model.clone();
        let model = etfc::model::LpvModel::from_vertices(
            m.ts,
            m.theta_min.clone(),
            m.theta_max.clone(),
            v,
            &m.c_theta / k,
            m.heading_rate.as_ref().map(|c| c / k),
        )
        .unwrap();
        let mut g = s.gains.clone();
        for v in &mut g.vertices {
            v.fx /= k;
        }
        let r = verify(&model, &sc.graph, &sc.design, &g, None, &quick()).unwrap();
        let it = item(&r, "gains-only certificate");
        assert!(it.passed, "x' = {k:e}·x: {}", it.detail);
        let rel = (r.gamma_certified - base.gamma_certified).abs() / base.gamma_certified;
        assert!(
            rel < 1e-6,
            "x' = {k:e}·x: γ {} vs {}",
            r.gamma_certified,
            base.gamma_certified
        );
    }
}
