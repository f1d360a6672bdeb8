//! End-to-end tests of the `etfc` binary: exit codes, JSON keys, files written,
//! the paper's table, determinism, and that bad input never panics.
//!
//! Exit codes (main.rs): 0 success, 1 a failed computation, 2 bad input.

use crate::common::*;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};

/// A small LPV scenario on a ring of 4 agents (not complete: no cle).
const RING: &str = crate::ring_lpv!();

#[track_caller]
fn num(v: &Value, path: &str) -> f64 {
    let mut cur = v;
    for k in path.split('.') {
        cur = cur
            .get(k)
            .unwrap_or_else(|| panic!("JSON lacks `{path}` (at `{k}`):\n{v:#}"));
    }
    cur.as_f64()
        .unwrap_or_else(|| panic!("`{path}` is not a number: {cur}"))
}

fn paper_toml() -> &'static str {
    etfc::scenario::PAPER_TOML
}

/// The paper scenario with `from` replaced by `to`.
fn paper_with(from: &str, to: &str) -> String {
    assert!(paper_toml().contains(from), "test set-up: {from:?}");
    paper_toml().replacen(from, to, 1)
}

// ───────────────────────────── etfc paper ─────────────────────────────

#[test]
fn paper_json_reproduces_table_one() {
    let v = ok_json(&run(["paper", "--json"]));
    let gamma = num(&v, "gamma");
    assert!(gamma.is_finite() && gamma > 0.0, "gamma = {gamma}");
    // (mean ‖η‖, events) of the paper's Table I (docs/method.md §7).
    for (e, mean, events) in [
        ("zoh", 0.3852, 362.0),
        ("ole", 0.3995, 131.0),
        ("cle", 0.3923, 54.0),
    ] {
        for key in [
            "mean_eta",
            "events",
            "rate",
            "steps_outside_theta",
            "l2_ratio",
        ] {
            num(&v, &format!("estimators.{e}.{key}"));
        }
        let m = num(&v, &format!("estimators.{e}.mean_eta"));
        let n = num(&v, &format!("estimators.{e}.events"));
        assert!(
            (m - mean).abs() <= 0.05 * mean,
            "{e}: mean ‖η‖ = {m}, paper {mean} (±5 %)"
        );
        assert!(
            (n - events).abs() <= 0.10 * events,
            "{e}: events = {n}, paper {events} (±10 %)"
        );
        let rate = num(&v, &format!("estimators.{e}.rate"));
        assert!(
            (rate - n / (3.0 * 1001.0)).abs() < 1e-12,
            "{e}: rate = events/(N·K)"
        );
        assert_eq!(num(&v, &format!("estimators.{e}.steps")), 1001.0);
        // The paper's numbers ride along.
        assert_eq!(num(&v, &format!("estimators.{e}.paper.mean_eta")), mean);
        assert_eq!(num(&v, &format!("estimators.{e}.paper.events")), events);
    }
    assert_eq!(v["synthesis"]["status"], "certified");
    assert_eq!(num(&v, "agents"), 3.0);
}

#[test]
fn paper_text_prints_the_table() {
    let o = run(["paper"]);
    assert_code(&o, 0);
    let out = stdout(&o);
    for s in ["ZOH", "OLE", "CLE", "(0.3852)", "(  362)", "certified"] {
        assert!(out.contains(s), "stdout lacks {s:?}:\n{out}");
    }
}

#[test]
fn paper_json_is_deterministic() {
    let a = ok_json(&run(["paper", "--json"]));
    let b = ok_json(&run(["paper", "--json"]));
    assert_eq!(strip_times(&a), strip_times(&b));
}

#[test]
fn paper_out_writes_csv_json_and_gains() {
    let t = Tmp::new("paper-out");
    let dir = t.path("out");
    let o = run(["paper", "--out", s(&dir)]);
    assert_code(&o, 0);
    for f in [
        "zoh.csv",
        "ole.csv",
        "cle.csv",
        "results.json",
        "gains.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    assert!(r["estimators"]["cle"]["paper"].is_object());
    let g: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("gains.json")).unwrap()).unwrap();
    assert_eq!(g["vertices"].as_array().unwrap().len(), 2);
}

fn assert_png(p: &Path) {
    let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(
        b.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{} is not a PNG",
        p.display()
    );
}

fn assert_svg(p: &Path) {
    let s = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let s = s.trim_start();
    let body = if s.starts_with("<?xml") {
        &s[s.find("?>").map_or(0, |i| i + 2)..]
    } else {
        s
    };
    assert!(
        body.trim_start().starts_with("<svg"),
        "{} is not an SVG",
        p.display()
    );
}

#[test]
fn paper_out_writes_the_figures() {
    let t = Tmp::new("paper-figures");
    let dir = t.path("out");
    let o = run(["paper", "--out", s(&dir)]);
    assert_code(&o, 0);
    for f in ["spatial", "formation_error", "paths", "theta"] {
        assert_png(&dir.join(format!("{f}.png")));
        assert_svg(&dir.join(format!("{f}.svg")));
    }
}

// ───────────────────────────── etfc synthesize ─────────────────────────────

#[test]
fn synthesize_json_has_the_documented_keys() {
    let v = ok_json(&run(["synthesize", "--json"]));
    assert_eq!(v["status"], "certified");
    assert_eq!(v["objective"], "centered");
    let gamma = num(&v, "gamma");
    assert!(gamma > 0.0 && gamma.is_finite());
    assert!(num(&v, "min_lmi_eigenvalue") > 0.0);
    let rho = num(&v, "spectral_radius");
    assert!(rho > 0.0 && rho < 1.0, "spectral radius {rho}");
    assert!(num(&v, "solve_seconds") >= 0.0);
    let vs = v["vertices"].as_array().expect("vertices");
    assert_eq!(vs.len(), 2);
    assert_eq!(vs[0]["theta"], serde_json::json!([-1.0]));
    assert_eq!(vs[1]["theta"], serde_json::json!([1.0]));
    for vx in vs {
        let fx = vx["Fx"].as_array().unwrap();
        let fz = vx["Fzeta"].as_array().unwrap();
        assert_eq!(fx.len(), 2, "Fx has nu = 2 rows");
        assert_eq!(fx[0].as_array().unwrap().len(), 4, "Fx has nx = 4 columns");
        assert_eq!(fz.len(), 2);
        assert_eq!(
            fz[0].as_array().unwrap().len(),
            2,
            "Fzeta has ny = 2 columns"
        );
    }
}

#[test]
fn synthesize_objective_flag() {
    let v = ok_json(&run(["synthesize", "--objective", "feasibility", "--json"]));
    assert_eq!(v["objective"], "feasibility");
    assert_eq!(v["status"], "certified");
    let o = run(["synthesize", "--objective", "fastest"]);
    assert_bad_input(
        &o,
        &[
            "unknown objective `fastest`",
            "centered, feasibility or min-gamma",
        ],
    );
}

#[test]
fn synthesize_text_mentions_gamma_and_certified() {
    let o = run(["synthesize"]);
    assert_code(&o, 0);
    let out = stdout(&o);
    assert!(out.contains("γ =") && out.contains("certified"), "{out}");
}

// ───────────────────────────── gains files ─────────────────────────────

#[test]
fn gains_file_round_trip_gives_the_same_numbers() {
    let t = Tmp::new("gains");
    let g = t.path("gains.json");
    let o = run(["synthesize", "--out", s(&g), "--json"]);
    let syn = ok_json(&o);
    assert_eq!(syn["gains_file"], g.display().to_string());
    let from_file = ok_json(&run(["simulate", "--gains", s(&g), "--json"]));
    let fresh = ok_json(&run(["simulate", "--json"]));
    assert_eq!(
        strip_times(&from_file["estimators"]),
        strip_times(&fresh["estimators"])
    );
    assert_eq!(from_file["gamma"], fresh["gamma"]);
    assert_eq!(from_file["gamma"], syn["gamma"]);
    assert!(from_file["synthesis"].is_null());
}

#[test]
fn out_refuses_to_overwrite_without_force() {
    let t = Tmp::new("force");
    let g = t.write("gains.json", "precious");
    let o = run(["synthesize", "--out", s(&g)]);
    assert_bad_input(&o, &["exists", "--force", "gains.json"]);
    assert_eq!(std::fs::read_to_string(&g).unwrap(), "precious");
    let o = run(["synthesize", "--out", s(&g), "--force"]);
    assert_code(&o, 0);
    let text = std::fs::read_to_string(&g).unwrap();
    let v: Value = serde_json::from_str(&text).expect("the overwritten file is a gains file");
    assert_eq!(v["vertices"].as_array().unwrap().len(), 2);
}

#[test]
fn gains_file_with_wrong_sizes() {
    let t = Tmp::new("gains-size");
    let ring = t.write("ring.toml", RING);
    let g = t.path("ring-gains.json");
    assert_code(&run(["synthesize", s(&ring), "--out", s(&g)]), 0);
    // Gains of a 2-state agent for the paper's 4-state unicycle.
    let o = run(["simulate", "--gains", s(&g)]);
    assert_bad_input(&o, &["ring-gains.json", "Fx is 1×2", "2×4"]);
    // One vertex for a model with two.
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&g).unwrap()).unwrap();
    v["vertices"].as_array_mut().unwrap().truncate(1);
    v.as_object_mut().unwrap().remove("certificate");
    let one = t.write("one-vertex.json", &v.to_string());
    let o = run(["simulate", s(&ring), "--gains", s(&one)]);
    assert_bad_input(&o, &["one-vertex.json", "1 vertices", "2"]);
}

#[test]
fn gains_file_that_is_not_json() {
    let t = Tmp::new("gains-json");
    let g = t.write("notes.json", "gamma = 1\n");
    let o = run(["simulate", "--gains", s(&g)]);
    assert_bad_input(&o, &["notes.json", "not a gains file"]);
    let g = t.write("empty.json", "{}");
    let o = run(["simulate", "--gains", s(&g)]);
    assert_bad_input(&o, &["empty.json", "vertices"]);
    let missing = t.path("missing.json");
    let o = run(["simulate", "--gains", s(&missing)]);
    assert_bad_input(&o, &["missing.json"]);
}

#[test]
fn gains_that_destabilize_the_loop_are_not_bad_input() {
    let t = Tmp::new("gains-unstable");
    let g = t.path("gains.json");
    assert_code(&run(["synthesize", "--out", s(&g)]), 0);
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&g).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("certificate");
    let x = v["vertices"][0]["Fx"][0][0].as_f64().unwrap();
    v["vertices"][0]["Fx"][0][0] = Value::from(-x);
    let bad = t.write("flipped.json", &v.to_string());
    // The recheck sees the unstable loop: refused (the user's to change) ...
    let o = run(["simulate", "--gains", s(&bad), "--json"]);
    assert_code(&o, 2);
    assert!(stderr(&o).contains("do not cover"), "{}", stderr(&o));
    // ... and with --allow-uncovered, simulated: the divergence is a failed computation.
    let o = run([
        "simulate",
        "--gains",
        s(&bad),
        "--json",
        "--allow-uncovered",
    ]);
    assert_code(&o, 1);
    assert!(!stderr(&o).contains("set-up"), "{}", stderr(&o));
}

// ───────────────────────────── etfc simulate ─────────────────────────────

#[test]
fn simulate_out_writes_csv_and_results() {
    let t = Tmp::new("sim-out");
    let dir = t.path("run");
    let o = run(["simulate", "--out", s(&dir)]);
    assert_code(&o, 0);
    for e in ["zoh", "ole", "cle"] {
        let text = std::fs::read_to_string(dir.join(format!("{e}.csv"))).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with("t,eta_norm,messages"), "{e}: {header}");
        let cols = header.split(',').count();
        // t, eta_norm, messages + per agent p_1, p_2, phi, sent.
        assert_eq!(cols, 3 + 3 * 4, "{e}: {header}");
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len(), 1001, "{e}: data rows");
        for r in [rows[0], rows[1000]] {
            assert_eq!(r.split(',').count(), cols);
            for x in r.split(',') {
                x.parse::<f64>()
                    .unwrap_or_else(|_| panic!("{e}: {x:?} is not a number"));
            }
        }
        assert!(
            rows[1000].starts_with("10,"),
            "{e}: last row {}",
            rows[1000]
        );
    }
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    let j = ok_json(&run(["simulate", "--json"]));
    assert_eq!(strip_times(&r["estimators"]), strip_times(&j["estimators"]));
    assert!(dir.join("gains.json").is_file());
    // The message counts in the CSV add up to the events.
    let text = std::fs::read_to_string(dir.join("zoh.csv")).unwrap();
    let total: u64 = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse::<u64>().unwrap())
        .sum();
    assert_eq!(total as f64, num(&r, "estimators.zoh.events"));
    // A second run refuses, --force overwrites.
    let o = run(["simulate", "--out", s(&dir)]);
    assert_bad_input(&o, &["exists", "--force"]);
    let o = run(["simulate", "--out", s(&dir), "--force"]);
    assert_code(&o, 0);
}

#[test]
fn simulate_out_for_a_one_output_lpv_scenario() {
    let t = Tmp::new("sim-out-ring");
    let ring = t.write("ring.toml", RING);
    let dir = t.path("run");
    let o = run(["simulate", s(&ring), "--out", s(&dir)]);
    assert_code(&o, 0);
    assert!(!dir.join("cle.csv").exists(), "no cle on a ring");
    for e in ["zoh", "ole"] {
        let text = std::fs::read_to_string(dir.join(format!("{e}.csv"))).unwrap();
        let header = text.lines().next().unwrap();
        // t, eta_norm, messages + per agent p<i>_1, phi<i>, sent<i>.
        assert_eq!(
            header,
            "t,eta_norm,messages,p1_1,phi1,sent1,p2_1,phi2,sent2,p3_1,phi3,sent3,p4_1,phi4,sent4"
        );
        assert_eq!(text.lines().count(), 1 + 201, "{e}: header + K = 201 rows");
    }
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["scenario"], "ring");
    assert_eq!(r["synthesis"]["status"], "certified");
}

#[test]
fn simulate_out_onto_a_file_is_bad_input() {
    let t = Tmp::new("sim-out-file");
    let f = t.write("file", "x");
    let o = run(["simulate", "--out", s(&f), "--estimator", "zoh"]);
    assert_bad_input(&o, &["file"]);
}

#[test]
fn simulate_estimator_selection() {
    let v = ok_json(&run(["simulate", "--estimator", "zoh,cle", "--json"]));
    let est = v["estimators"].as_object().unwrap();
    assert_eq!(est.len(), 2);
    assert!(est.contains_key("zoh") && est.contains_key("cle"));
    let t = Tmp::new("sim-est");
    let ring = t.write("ring.toml", RING);
    let v = ok_json(&run(["simulate", s(&ring), "--estimator", "all", "--json"]));
    let est = v["estimators"].as_object().unwrap();
    assert_eq!(est.keys().collect::<Vec<_>>(), vec!["ole", "zoh"]);
}

#[test]
fn unknown_estimator() {
    let o = run(["simulate", "--estimator", "foo"]);
    assert_bad_input(
        &o,
        &["--estimator", "unknown estimator `foo`", "zoh, ole or cle"],
    );
}

#[test]
fn cle_on_a_ring_scenario() {
    let t = Tmp::new("cle-ring");
    let ring = t.write("ring.toml", RING);
    let o = run(["simulate", s(&ring), "--estimator", "cle"]);
    assert_bad_input(&o, &["--estimator cle", "complete graph"]);
    // Asking for it in the file is caught when the file is read.
    let f = t.write(
        "ring-cle.toml",
        &RING.replace("t_final = 20.0", "t_final = 20.0\nestimators = [\"cle\"]"),
    );
    let o = run(["check", s(&f)]);
    assert_bad_input(
        &o,
        &["ring-cle.toml", "[simulation].estimators", "complete"],
    );
}

// ───────────────────────────── etfc check / scenario ─────────────────────────────

#[test]
fn check_paper_prints_the_derived_problem() {
    let o = run(["check"]);
    assert_code(&o, 0);
    let out = stdout(&o);
    for s in [
        "valid",
        "N = 3",
        "nx = 4",
        "nu = 2",
        "ny = 2",
        "nθ = 1",
        "2 vertices",
        "λ2 = 3.000000",
        "λN = 3.000000",
        "LMIs of size 24",
    ] {
        assert!(out.contains(s), "stdout lacks {s:?}:\n{out}");
    }
    let v = ok_json(&run(["check", "--json"]));
    assert_eq!(num(&v, "lmi_dim"), 24.0);
    assert_eq!(num(&v, "lambda2"), 3.0);
    assert_eq!(num(&v, "lambda_n"), 3.0);
    assert_eq!(num(&v, "vertices"), 2.0);
    assert_eq!(num(&v, "ntheta"), 1.0);
    assert_eq!(num(&v, "agents"), 3.0);
    assert_eq!(num(&v, "steps"), 1001.0);
}

#[test]
fn check_a_ring_scenario() {
    let t = Tmp::new("check-ring");
    let ring = t.write("ring.toml", RING);
    let v = ok_json(&run(["check", s(&ring), "--json"]));
    assert_eq!(v["name"], "ring");
    assert_eq!(num(&v, "agents"), 4.0);
    assert_eq!(num(&v, "edges"), 4.0);
    assert!((num(&v, "lambda2") - 2.0).abs() < 1e-12);
    assert!((num(&v, "lambda_n") - 4.0).abs() < 1e-12);
    // ψ = (x, ζ, z̃): nψ = nx + 2 ny = 4; the LMI block is 12 here.
    assert_eq!(num(&v, "npsi"), 4.0);
    assert_eq!(num(&v, "lmi_dim"), 12.0);
    assert_eq!(num(&v, "lmis"), 4.0);
    assert_eq!(v["estimators"], serde_json::json!(["zoh", "ole"]));
}

#[test]
fn scenario_example_parses_and_checks() {
    let o = run(["scenario", "--example"]);
    assert_code(&o, 0);
    let text = stdout(&o);
    assert_eq!(text, paper_toml());
    let t = Tmp::new("example");
    let f = t.write("example.toml", &text);
    let o = run(["check", s(&f)]);
    assert_code(&o, 0);
    assert!(
        stdout(&o).contains("scenario `paper`: valid"),
        "{}",
        stdout(&o)
    );
    // The example runs, and gives the same numbers as the built-in scenario.
    let a = ok_json(&run(["simulate", s(&f), "--json"]));
    let b = ok_json(&run(["simulate", "--json"]));
    assert_eq!(strip_times(&a["estimators"]), strip_times(&b["estimators"]));
}

#[test]
fn scenario_without_example_is_bad_input() {
    assert_bad_input(&run(["scenario"]), &["--example"]);
}

#[test]
fn unknown_subcommand_and_flags_are_bad_input() {
    assert_code(&run(["frobnicate"]), 2);
    assert_code(&run(["paper", "--frobnicate"]), 2);
    assert_code(&run(Vec::<&str>::new()), 2);
    let o = run(["--help"]);
    assert_code(&o, 0);
    assert!(stdout(&o).contains("synthesize"));
}

// ───────────────────────────── bad scenario files ─────────────────────────────

#[test]
fn missing_scenario_file() {
    let t = Tmp::new("missing");
    let p = t.path("nowhere.toml");
    for cmd in ["check", "synthesize", "simulate"] {
        let o = run([cmd, s(&p)]);
        assert_bad_input(&o, &["nowhere.toml"]);
    }
}

#[test]
fn malformed_toml() {
    let t = Tmp::new("malformed");
    let p = t.write("broken.toml", &RING.replace("ts = 0.1", "ts = = 0.1"));
    let o = run(["check", s(&p)]);
    assert_bad_input(&o, &["broken.toml", "line 3"]);
    let p = t.write(
        "unknown-key.toml",
        &RING.replace("agents = 4", "agents = 4\ncolour = \"red\""),
    );
    let o = run(["simulate", s(&p)]);
    assert_bad_input(
        &o,
        &["unknown-key.toml", "line 15", "unknown field `colour`"],
    );
}

#[test]
fn invalid_scenario_values_name_the_key() {
    let t = Tmp::new("invalid");
    for (name, text, key) in [
        (
            "n1.toml",
            RING.replace("agents = 4", "agents = 1"),
            "[graph].agents",
        ),
        (
            "sigma.toml",
            format!("{RING}\n[design]\nsigma = -1.0\n"),
            "[design].sigma",
        ),
        (
            "ref.toml",
            RING.replace("[3.0]]", "[3.0], [4.0]]"),
            "[simulation].reference",
        ),
        (
            "est.toml",
            RING.replace(
                "t_final = 20.0",
                "t_final = 20.0\nestimators = [\"kalman\"]",
            ),
            "[simulation].estimators",
        ),
        (
            "obj.toml",
            format!("{RING}\n[design]\nobjective = \"best\"\n"),
            "[design].objective",
        ),
    ] {
        let p = t.write(name, &text);
        for cmd in ["check", "synthesize", "simulate"] {
            let o = run([cmd, s(&p)]);
            assert_bad_input(&o, &[name, key]);
        }
    }
}

// ───────────────────────────── failed computations ─────────────────────────────

#[test]
fn infeasible_scenario_exits_one() {
    // σ·λN² = 0.2·9 = 1.8 ≥ 1: the e→η̂ block of the LMI cannot be positive.
    let t = Tmp::new("infeasible");
    let p = t.write(
        "infeasible.toml",
        &paper_with("sigma = 1e-3 ", "sigma = 0.2 "),
    );
    let o = run(["synthesize", s(&p)]);
    assert_code(&o, 1);
    assert!(stderr(&o).contains("infeasible"), "{}", stderr(&o));
    assert!(stderr(&o).contains("σ·λN²"), "{}", stderr(&o));
    for cmd in ["synthesize", "simulate"] {
        let o = run([cmd, s(&p), "--json"]);
        assert_code(&o, 1);
        let v: Value = serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("{cmd} --json: stdout is not JSON ({e}): {}", stdout(&o)));
        assert_eq!(v["status"], "infeasible", "{cmd}: {v}");
        assert!(v["error"]["message"].as_str().unwrap().contains("σ"));
        assert_eq!(v["exit_code"], 1, "{cmd}: {v}");
    }
    // `check` does not solve; it says why the LMI must fail.
    let o = run(["check", s(&p)]);
    assert_code(&o, 0);
    assert!(stdout(&o).contains("≥ 1"), "{}", stdout(&o));
}

#[test]
fn a_sigma_just_below_the_bound_on_the_paper_graph_is_still_checked() {
    // σ·λN² = 0.1·9 = 0.9 < 1: the necessary condition holds; whatever the
    // solver decides, the answer is certified (0) or a failed computation (1).
    let t = Tmp::new("sigma09");
    let p = t.write("s.toml", &paper_with("sigma = 1e-3 ", "sigma = 0.1 "));
    let o = run(["synthesize", s(&p), "--json"]);
    assert!(!stderr(&o).contains("panicked"));
    match o.status.code() {
        Some(0) => assert_eq!(ok_json(&o)["status"], "certified"),
        Some(1) => {
            let v: Value = serde_json::from_slice(&o.stdout).expect("JSON on failure");
            assert!(v["status"].is_string());
        }
        c => panic!("exit code {c:?}: {}", stderr(&o)),
    }
}

// ───────────────────────────── the LPV example of docs/scenario.md ─────────────────────────────

/// The ```toml blocks of docs/scenario.md; the first is the annotated LPV example.
fn doc_examples() -> Vec<String> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/scenario.md");
    let text = std::fs::read_to_string(path).expect("docs/scenario.md");
    let mut out = Vec::new();
    let mut rest = text.as_str();
    while let Some(i) = rest.find("```toml\n") {
        let body = &rest[i + 8..];
        let end = body.find("\n```").expect("end of a ```toml block");
        out.push(body[..=end].to_string());
        rest = &body[end..];
    }
    out
}

#[test]
fn docs_lpv_example_checks_and_simulates() {
    let ex = doc_examples();
    assert!(ex.len() >= 2, "{} examples", ex.len());
    let t = Tmp::new("docs");
    let p = t.write("ring-lpv.toml", &ex[0]);
    let o = run(["check", s(&p)]);
    assert_code(&o, 0);
    assert!(
        stdout(&o).contains("scenario `ring-lpv`: valid"),
        "{}",
        stdout(&o)
    );
    let v = ok_json(&run(["check", s(&p), "--json"]));
    assert_eq!(v["graph"], "ring");
    assert_eq!(num(&v, "nx"), 2.0);
    assert_eq!(num(&v, "agents"), 5.0);
    let v = ok_json(&run(["simulate", s(&p), "--json"]));
    assert_eq!(v["synthesis"]["status"], "certified");
    let est = v["estimators"].as_object().unwrap();
    assert_eq!(est.keys().collect::<Vec<_>>(), vec!["ole", "zoh"]);
    for (_, m) in est {
        assert!(m["mean_eta"].as_f64().unwrap().is_finite());
        assert_eq!(m["steps"], 201);
    }
}

#[test]
fn every_docs_example_checks_and_simulates() {
    let t = Tmp::new("docs-all");
    for (k, e) in doc_examples().iter().enumerate() {
        let p = t.write(&format!("example-{}.toml", k + 1), e);
        assert_code(&run(["check", s(&p)]), 0);
        let v = ok_json(&run(["simulate", s(&p), "--json"]));
        assert!(
            v["estimators"].as_object().is_some_and(|m| !m.is_empty()),
            "example {}",
            k + 1
        );
    }
}

// ───────────────────────────── never a panic ─────────────────────────────

#[test]
fn closed_stdout_does_not_panic() {
    let mut child = Command::new(BIN)
        .arg("paper")
        .env("RUST_BACKTRACE", "0")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn etfc");
    // Close the read end before etfc writes anything (synthesis takes ~0.1 s).
    drop(child.stdout.take());
    let o = child.wait_with_output().expect("wait");
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    assert_ne!(o.status.code(), Some(101));
}

// ───────────────────────────── etfc verify / sweep / bench ─────────────────────────────

#[test]
fn verify_passes_on_synthesized_gains_and_fails_on_flipped_ones() {
    let o = run(["verify", "--runs", "2"]);
    assert_code(&o, 0);
    assert!(stdout(&o).contains("all checks passed"), "{}", stdout(&o));
    assert_eq!(stdout(&o).matches("PASS").count(), 5, "{}", stdout(&o));

    let t = Tmp::new("verify-flipped");
    let g = t.path("gains.json");
    assert_code(&run(["synthesize", "--out", s(&g)]), 0);
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&g).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("certificate");
    for l in 0..2 {
        for r in 0..2 {
            for c in 0..4 {
                let x = v["vertices"][l]["Fx"][r][c].as_f64().unwrap();
                v["vertices"][l]["Fx"][r][c] = Value::from(-x);
            }
        }
    }
    let bad = t.write("flipped.json", &v.to_string());
    let o = run(["verify", "--gains", s(&bad), "--json", "--runs", "2"]);
    assert_code(&o, 1);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["passed"], Value::Bool(false));
    let failed: Vec<&str> = j["items"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["passed"] == Value::Bool(false))
        .map(|i| i["name"].as_str().unwrap())
        .collect();
    assert!(failed.contains(&"spectral radius"), "{failed:?}");
}

#[test]
fn sweep_reports_infeasible_sigma_and_writes_files() {
    let t = Tmp::new("sweep");
    let dir = t.path("sw");
    let o = run([
        "sweep",
        "--sigma",
        "1e-3,0.2",
        "--estimator",
        "zoh",
        "--out",
        s(&dir),
        "--json",
    ]);
    assert_code(&o, 0);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let pts = j["points"].as_array().unwrap();
    assert_eq!(pts[0]["status"], "certified");
    assert_eq!(pts[1]["status"], "infeasible");
    assert!(pts[1]["gamma"].is_null());
    for f in ["sweep.csv", "sweep.json", "tradeoff.png", "tradeoff.svg"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert!(
        csv.starts_with("sigma,status,gamma,zoh_mean_eta,zoh_events,zoh_rate"),
        "{csv}"
    );
    assert_eq!(csv.lines().count(), 3);
    assert_bad_input(
        &run(["sweep", "--sigma", "1:2"]),
        &["--sigma", "START:STOP:COUNT"],
    );
}

#[test]
fn bench_quick_json_has_the_documented_keys() {
    let o = run(["bench", "--quick", "--json"]);
    assert_code(&o, 0);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    // Keys and signs only: two wall times measured apart say nothing about each
    // other on a loaded machine (the paper pipeline includes a synthesis, but
    // its median can still come out below the synthesis row's).
    for k in [
        "synthesis_seconds",
        "paper_seconds",
        "synthesis_min_gamma_seconds",
        "synthesis_feasibility_seconds",
    ] {
        assert!(j[k].as_f64().is_some_and(|s| s > 0.0), "{k}: {}", j[k]);
    }
    let sims = j["simulate"].as_array().unwrap();
    assert!(sims
        .iter()
        .any(|r| r["graph"] == "complete-normalized" && r["n"] == 100 && r["estimator"] == "cle"));
    for r in sims {
        for k in ["graph", "n", "estimator", "steps", "seconds"] {
            assert!(!r[k].is_null(), "{k} missing in {r}");
        }
        assert_eq!(r["steps"], 1001);
    }
}
