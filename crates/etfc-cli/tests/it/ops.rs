//! The library's ops layer (`etfc::ops`) gives what the binary prints and
//! writes, to the bit (wall times aside): the JSON of `etfc paper --json` and
//! `etfc simulate --json` (synthesized and given gains, with faults), and the
//! gains file of `etfc synthesize --out`. This is what lets the CLI call the
//! ops layer instead of its own pipeline without changing any output.

use crate::common::*;
use etfc::ops::{self, GainsSource};
use etfc::scenario::Scenario;
use serde_json::Value;

/// A small LPV scenario on a ring of 4 agents (not complete: no cle).
const RING: &str = concat!(
    "name = \"ring-ops\"\n\n",
    crate::ring_lpv!(),
    r#"
[[disturbance]]
agent = 2
channel = 1
value = 1.0
from = 5.0
to = 5.5
"#
);

/// `v` with every key that ends in "seconds" (a wall time) set to null.
fn mask_times(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .map(|(k, x)| {
                    let x = if k.ends_with("seconds") {
                        Value::Null
                    } else {
                        mask_times(x)
                    };
                    (k.clone(), x)
                })
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(mask_times).collect()),
        x => x.clone(),
    }
}

/// The same JSON text once the wall times are masked.
#[track_caller]
fn assert_same_json(cli: &Value, lib: &str) {
    let lib: Value = serde_json::from_str(lib).expect("library JSON parses");
    let (a, b) = (mask_times(cli), mask_times(&lib));
    assert_eq!(
        serde_json::to_string_pretty(&a).unwrap(),
        serde_json::to_string_pretty(&b).unwrap(),
        "CLI and ops layer differ"
    );
}

#[test]
fn paper_json_is_the_ops_report() {
    let cli = ok_json(&run(["paper", "--json"]));
    let lib = ops::paper(&mut ()).expect("paper run");
    assert_same_json(&cli, &lib.report.to_json_pretty());
    // The paper numbers are there, for each of the three estimators.
    for e in ["zoh", "ole", "cle"] {
        assert!(cli["estimators"][e]["paper"]["events"].is_u64(), "{e}");
    }
}

#[test]
fn simulate_json_synthesized_and_given_gains_and_faults() {
    let t = Tmp::new("ops");
    let scen = t.write("ring.toml", RING);
    let sc = Scenario::from_file(&scen).unwrap();

    // Synthesized gains, the scenario's estimators.
    let cli = ok_json(&run(["simulate", s(&scen), "--json"]));
    let lib = ops::run(
        &sc,
        GainsSource::Synthesize,
        &ops::parse_estimators(None, &sc).unwrap(),
        &mut (),
        false,
    )
    .unwrap();
    assert_same_json(&cli, &lib.report.to_json_pretty());

    // The gains file of `synthesize --out` is the ops layer's, byte for byte.
    let gains = t.path("gains.json");
    assert_code(&run(["synthesize", s(&scen), "--out", s(&gains)]), 0);
    let file = std::fs::read_to_string(&gains).unwrap();
    assert_eq!(file, ops::gains_file(lib.synthesis.as_ref().unwrap()));

    // Given gains, `--estimator all` on a ring (zoh, ole), with faults.
    let cli = ok_json(&run([
        "simulate",
        s(&scen),
        "--gains",
        s(&gains),
        "--estimator",
        "all",
        "--drop",
        "0.2",
        "--fault-seed",
        "7",
        "--json",
    ]));
    let mut sc = sc;
    sc.sim.faults.drop = 0.2;
    sc.sim.faults.seed = 7;
    let given = ops::read_gains(&file, &sc).unwrap();
    let lib = ops::run(
        &sc,
        GainsSource::Given(given),
        &ops::parse_estimators(Some("all"), &sc).unwrap(),
        &mut (),
        false,
    )
    .unwrap();
    assert!(cli["synthesis"].is_null() && cli["faults"]["drop"] == 0.2);
    assert_same_json(&cli, &lib.report.to_json_pretty());
}

#[test]
fn estimator_choice_matches_the_cli_rules() {
    let sc = Scenario::from_toml_str(RING, "ring").unwrap();
    assert_eq!(
        ops::parse_estimators(Some("all"), &sc).unwrap(),
        ops::all_estimators(&sc)
    );
    assert_eq!(ops::all_estimators(&sc).len(), 2);
    assert_eq!(ops::all_estimators(&Scenario::paper()).len(), 3);
    let e = ops::parse_estimators(Some("zoh,cle"), &sc).unwrap_err();
    assert_eq!(e, ops::EstimatorChoiceError::CleNeedsCompleteGraph);
    let e = ops::parse_estimators(Some("zoh,foo"), &sc).unwrap_err();
    assert!(e.to_string().contains("unknown estimator `foo`"), "{e}");
    // The CLI says the same, behind its flag name.
    let t = Tmp::new("ops-est");
    let scen = t.write("ring.toml", RING);
    assert_bad_input(
        &run(["simulate", s(&scen), "--estimator", "zoh,foo"]),
        &["unknown estimator `foo`"],
    );
    assert_bad_input(
        &run(["simulate", s(&scen), "--estimator", "cle"]),
        &["cle needs a complete graph"],
    );
    // σ·λN² of the ring of 4 (λN = 4) at σ = 1e-3.
    let c = ops::sigma_check(&sc).unwrap();
    assert!((c.sigma_lambda_n_sq - 16e-3).abs() < 1e-12 && c.ok);
}
