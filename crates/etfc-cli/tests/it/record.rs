//! `--record` (what `--out` writes per step) and `etfc bench --compare` (speed-ups
//! against a saved run) end to end.

use crate::common::*;
use serde_json::Value;

#[test]
fn record_selects_what_the_csv_holds() {
    let t = Tmp::new("record");
    let every = t.path("every");
    let o = run(["paper", "--out", s(&every), "--record", "every=10"]);
    assert_code(&o, 0);
    let text = std::fs::read_to_string(every.join("zoh.csv")).unwrap();
    // A header and the steps 0, 10, …, 1000.
    assert_eq!(text.lines().count(), 1 + 101);
    assert!(text.lines().nth(2).unwrap().starts_with("0.1,"));
    let none = t.path("none");
    let o = run(["paper", "--out", s(&none), "--record", "none"]);
    assert_code(&o, 0);
    assert!(!none.join("zoh.csv").exists() && none.join("results.json").exists());
    let metrics = t.path("metrics");
    let o = run(["paper", "--out", s(&metrics), "--record", "metrics"]);
    assert_code(&o, 0);
    let text = std::fs::read_to_string(metrics.join("ole.csv")).unwrap();
    assert_eq!(text.lines().next(), Some("t,eta_norm,messages"));
    assert_eq!(text.lines().count(), 1 + 1001);
    let o = run(["paper", "--out", s(&t.path("bad")), "--record", "every=0"]);
    assert_code(&o, 2);
    assert!(stderr(&o).contains("every=K"), "{}", stderr(&o));
}

#[test]
fn bench_compare_prints_speedups_and_the_floor() {
    let t = Tmp::new("bench-compare");
    let o = run(["bench", "--quick", "--json"]);
    assert_code(&o, 0);
    let old = t.path("old.json");
    std::fs::write(&old, stdout(&o)).unwrap();
    let o = run(["bench", "--quick", "--json", "--compare", s(&old)]);
    assert_code(&o, 0);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = j["compare"]["simulate"].as_array().unwrap();
    assert_eq!(rows.len(), j["simulate"].as_array().unwrap().len());
    for r in rows {
        assert!(r["speedup"].as_f64().unwrap() > 0.0, "{r}");
        assert_eq!(r["same_events"], true, "{r}");
    }
    let sparse_zoh = j["simulate"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["graph"] == "random-6-regular-normalized" && r["estimator"] == "zoh")
        .unwrap();
    assert_eq!(sparse_zoh["floor_flop_per_agent_step"], 292.0);
    assert!(sparse_zoh["fraction_of_floor"].as_f64().unwrap() > 0.0);
    let o = run(["bench", "--quick", "--compare", s(&t.path("missing.json"))]);
    assert_code(&o, 2);
}
