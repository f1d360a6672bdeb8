//! `verify`: the four checks pass on certified gains and fail, item by item,
//! on gains that break them.

use etfc::gains::Gains;
use etfc::hinf::{hinf_norm, sigma_max_at};
use etfc::scenario::Scenario;
use etfc::synthesis::{synthesize, Design, Objective};
use etfc::verify::{verify, Scope, VerifyOptions, BACKOFF_SCHEDULE};
use nalgebra::DMatrix;

fn quick() -> VerifyOptions {
    VerifyOptions {
        hinf_grid: 400,
        l2_runs: 3,
        l2_steps: 1500,
        ..Default::default()
    }
}

/// The item whose name is `name` or `name (sampled λ)`.
fn item<'a>(r: &'a etfc::verify::VerifyReport, name: &str) -> &'a etfc::verify::Item {
    r.items
        .iter()
        .find(|i| i.name == name || i.name == format!("{name} (sampled λ)"))
        .unwrap()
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
    let h = hinf_norm(&a, &b, &c, 100, 1e-10);
    assert!(h.lower <= 5.0 * (1.0 + 1e-14) && h.upper >= 5.0, "{h:?}");
    assert!(h.rel_width() <= 1e-9 && h.omega.abs() < 1e-6, "{h:?}");
    // a < 0 peaks at ω = π with 1/(1 − |a|).
    let a = DMatrix::from_element(1, 1, -0.5);
    let h = hinf_norm(&a, &b, &c, 100, 1e-10);
    assert!(h.lower <= 2.0 * (1.0 + 1e-14) && h.upper >= 2.0, "{h:?}");
    assert!(
        h.rel_width() <= 1e-9 && (h.omega - std::f64::consts::PI).abs() < 1e-6,
        "{h:?}"
    );
    // Not Schur: no finite bound.
    let a = DMatrix::from_element(1, 1, 1.0);
    assert!(hinf_norm(&a, &b, &c, 100, 1e-10).upper.is_infinite());
}

/// The old method: the best of a uniform grid on [0, π], refined by golden section
/// around the best grid point (what `verify` did before the certified norm).
fn grid_and_golden(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, grid: usize) -> f64 {
    let pi = std::f64::consts::PI;
    let h = pi / grid as f64;
    let (mut best, mut kb) = (0.0, 0);
    for k in 0..=grid {
        let g = sigma_max_at(a, b, c, k as f64 * h);
        if g > best {
            (best, kb) = (g, k);
        }
    }
    let (mut lo, mut hi) = (
        (kb as f64 - 1.0).max(0.0) * h,
        ((kb + 1) as f64 * h).min(pi),
    );
    let gr = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let (m1, m2) = (hi - gr * (hi - lo), lo + gr * (hi - lo));
        let (g1, g2) = (sigma_max_at(a, b, c, m1), sigma_max_at(a, b, c, m2));
        best = f64::max(best, g1.max(g2));
        if g1 >= g2 {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    best
}

/// A low-pass (gain 10⁴ at ω = 0) plus a pole pair at radius 1 − 10⁻⁶ and angle
/// 1 rad: a peak of ≈ 5·10⁵ about 10⁻⁶ rad wide, between the points of a
/// 2000-point grid (≈ 800 there). Grid + golden section refines at ω = 0 (10⁴);
/// the certified interval contains the true peak (checked on a fine local grid).
/// Its width is what the eigenvalue margin allows for so sharp a peak (the
/// near-axis eigenvalues have condition numbers ~10⁶): ≈ 1 % here, measured.
#[test]
fn a_lightly_damped_peak_that_a_grid_misses_is_found_and_enclosed() {
    let (r, w0) = (1.0 - 1e-6, 1.0f64);
    let mut a = DMatrix::zeros(3, 3);
    a[(0, 0)] = 0.9999;
    a[(1, 1)] = r * w0.cos();
    a[(1, 2)] = -r * w0.sin();
    a[(2, 1)] = r * w0.sin();
    a[(2, 2)] = r * w0.cos();
    let b = DMatrix::from_column_slice(3, 1, &[1.0, 1.0, 0.0]);
    let c = DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 1.0]);
    let old = grid_and_golden(&a, &b, &c, 2000);
    let h = hinf_norm(&a, &b, &c, 2000, 1e-10);
    // The true peak, to the resolution of a local grid 10⁻⁹ rad apart.
    let local = (0..=4000)
        .map(|k| sigma_max_at(&a, &b, &c, w0 - 2e-6 + k as f64 * 1e-9))
        .fold(0.0, f64::max);
    assert!(local > 1e5, "{local}");
    assert!(old < 2e4, "the grid found the peak after all: {old}");
    assert!(h.upper.is_finite(), "{h:?}");
    assert!(h.upper >= local, "{h:?} vs local max {local}");
    assert!(
        h.lower >= local * (1.0 - 1e-6),
        "{h:?} vs local max {local}"
    );
    assert!(h.rel_width() <= 2e-2, "{h:?}");
    assert!(old < h.lower / 20.0, "{old} vs {h:?}");
    assert!((h.omega - w0).abs() < 1e-5, "{h:?}");
}

/// Random stable systems: every value of a dense grid lies below the certified
/// upper bound, and the interval is as narrow as asked.
#[test]
fn the_certified_upper_bound_is_above_every_sampled_gain() {
    let mut seed = 0x9e3779b97f4a7c15u64;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for case in 0..40 {
        let (n, m, p) = (2 + case % 6, 1 + case % 3, 1 + (case / 3) % 3);
        let mut a = DMatrix::from_fn(n, n, |_, _| rnd());
        let rho = etfc::synthesis::check::spectral_radius(&a);
        let target = 0.3 + 0.69 * (0.5 + 0.5 * rnd());
        a *= target / rho;
        let b = DMatrix::from_fn(n, m, |_, _| rnd());
        let c = DMatrix::from_fn(p, n, |_, _| rnd());
        let h = hinf_norm(&a, &b, &c, 16, 1e-10);
        assert!(h.upper.is_finite(), "case {case}: {h:?}");
        assert!(h.rel_width() <= 1e-9, "case {case}: {h:?}");
        let grid = (0..=20000)
            .map(|k| sigma_max_at(&a, &b, &c, std::f64::consts::PI * k as f64 / 20000.0))
            .fold(0.0, f64::max);
        assert!(h.upper >= grid, "case {case}: {h:?} below grid max {grid}");
        assert!(
            h.lower >= grid * (1.0 - 1e-9),
            "case {case}: {h:?} vs grid max {grid}"
        );
    }
}

/// The paper gains' H∞ norm, checked independently (SciPy / python-control):
/// 0.304604418122. The certified interval holds it and is within 10⁻⁹ of it.
#[test]
fn the_paper_gains_h_infinity_norm_matches_an_independent_value() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let opts = VerifyOptions {
        l2_runs: 1,
        l2_steps: 200,
        ..Default::default()
    };
    let r = verify(&sc.model, &sc.graph, &sc.design, &s.gains, None, &opts).unwrap();
    let it = item(&r, "H-infinity norm");
    assert_eq!(it.name, "H-infinity norm");
    assert_eq!(it.scope, Scope::EveryEigenvalue);
    let reference = 0.304604418122;
    assert!((it.value - reference).abs() <= 1e-9, "{}", it.detail);
    assert!(it.detail.contains("certified in ["), "{}", it.detail);
    // Its lower bound, as printed with 12 decimals.
    let lo: f64 = it.detail.split("certified in [").nth(1).unwrap()[..14]
        .parse()
        .unwrap();
    assert!(
        (lo - reference).abs() <= 1e-9 && lo <= it.value,
        "{}",
        it.detail
    );
    assert_eq!(
        item(&r, "gains-only certificate").scope,
        Scope::EveryLambdaInInterval
    );
    assert_eq!(
        item(&r, "l2 bound in simulation").scope,
        Scope::SampledSignals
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

/// A ring of 200 agents has 100 distinct nonzero Laplacian eigenvalues, more than
/// the 64 the H∞ item visits: it says "sampled" in its name, scope and detail,
/// while the spectral radius visits them all.
#[test]
fn sampled_items_say_so() {
    let sc = Scenario::paper();
    let s = synthesize(&sc.model, &sc.graph, &sc.design).unwrap();
    let g = etfc::graph::Graph::ring(200).unwrap();
    let opts = VerifyOptions {
        l2_runs: 1,
        l2_steps: 20,
        ..quick()
    };
    let r = verify(&sc.model, &g, &sc.design, &s.gains, None, &opts).unwrap();
    let h = item(&r, "H-infinity norm");
    assert_eq!(h.name, "H-infinity norm (sampled λ)");
    assert_eq!(h.scope, Scope::Sampled);
    assert!(h.detail.contains("sampled"), "{}", h.detail);
    let rho = item(&r, "spectral radius");
    assert_eq!(rho.name, "spectral radius");
    assert_eq!(rho.scope, Scope::EveryEigenvalue);
    assert!(rho.detail.contains("λ ≠ 0"), "{}", rho.detail);
}
