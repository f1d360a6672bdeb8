//! Huge and hostile inputs (issue 13): each ends at once, with exit code 1 or
//! 2 and a message that says why. Every input is generated here at test time.

use crate::common::*;
use serde_json::Value;
use std::io::Write;
use std::process::{Command, Stdio};

fn paper() -> String {
    let o = run(["scenario", "--example"]);
    assert_code(&o, 0);
    stdout(&o)
}

fn paper_with(from: &str, to: &str) -> String {
    let p = paper();
    assert!(p.contains(from), "test set-up: {from:?}");
    p.replacen(from, to, 1)
}

/// A unicycle scenario with the given `[graph]` body.
fn graph_scenario(graph: &str) -> String {
    format!("[agent]\nmodel = \"unicycle\"\n[graph]\n{graph}\n")
}

fn run_env<I, S>(args: I, env: &[(&str, &str)], stdin: Option<&[u8]>) -> std::process::Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let mut c = Command::new(BIN);
    c.args(args)
        .env("RUST_BACKTRACE", "0")
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        c.env(k, v);
    }
    let mut child = c.spawn().expect("run etfc");
    if let Some(bytes) = stdin {
        let mut si = child.stdin.take().unwrap();
        // The reader may stop early (a size limit): a broken pipe is fine.
        let _ = si.write_all(bytes);
    }
    child.wait_with_output().expect("wait etfc")
}

#[test]
fn exit_codes_say_who_is_at_fault() {
    let t = Tmp::new("codes");
    // Vacuous checks and unusable gains are bad input.
    assert_bad_input(&run(["verify", "--runs", "0"]), &["--runs 0"]);
    let g = t.path("g.json");
    assert_code(&run(["synthesize", "--out", s(&g)]), 0);
    let gains: Value = serde_json::from_str(&std::fs::read_to_string(&g).unwrap()).unwrap();
    for (key, value) in [("gamma", -1.0), ("sigma", 0.0)] {
        let mut bad = gains.clone();
        bad[key] = serde_json::json!(value);
        let p = t.write(&format!("bad-{key}.json"), &bad.to_string());
        for cmd in ["simulate", "verify"] {
            assert_bad_input(&run([cmd, "--gains", s(&p)]), &[&format!("`{key}`"), "> 0"]);
        }
    }
    // A missing input is the user's; a write that cannot happen is a failure.
    assert_bad_input(&run(["check", s(&t.path("nope.toml"))]), &["nope.toml"]);
    let file = t.write("file", "x");
    let o = run(["synthesize", "--out", s(&file.join("sub").join("g.json"))]);
    assert_code(&o, 1);
    assert!(
        stderr(&o).contains("cannot create directory"),
        "{}",
        stderr(&o)
    );
    // A sweep in which every point fails has failed; lists obey the range limit.
    let o = run(["sweep", "--sigma", "0.5,0.6,0.5"]);
    assert_code(&o, 1);
    assert!(stderr(&o).contains("every σ point"), "{}", stderr(&o));
    assert_eq!(
        stdout(&o).matches("infeasible").count(),
        2,
        "duplicates dropped"
    );
    let list = vec!["1e-3"; 10_001].join(",");
    let o = run(["sweep", "--sigma", &list]);
    assert_bad_input(&o, &["at most 10000"]);
    assert!(stderr(&o).len() < 1_000, "the list is not echoed in full");
}

#[test]
fn json_errors_go_to_stdout_too() {
    let t = Tmp::new("json");
    let o = run(["synthesize", s(&t.path("missing.toml")), "--json"]);
    assert_code(&o, 2);
    let v: Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    assert_eq!(v["exit_code"], 2);
    assert!(v["error"]["message"]
        .as_str()
        .unwrap()
        .contains("missing.toml"));
    // `verify` prints its report; a FAIL adds no second document.
    let g = t.path("g.json");
    assert_code(&run(["synthesize", "--out", s(&g)]), 0);
    let p = t.write("s05.toml", &paper_with("sigma = 1e-3 ", "sigma = 0.05 "));
    let o = run(["verify", s(&p), "--gains", s(&g), "--json"]);
    assert_code(&o, 1);
    let v: Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert!(v.get("items").is_some(), "{v}");
}

#[test]
fn gains_that_do_not_cover_the_scenario_are_refused_without_allow_uncovered() {
    let t = Tmp::new("cover");
    let g = t.path("g.json");
    assert_code(&run(["synthesize", "--out", s(&g)]), 0);
    let p = t.write("s05.toml", &paper_with("sigma = 1e-3 ", "sigma = 0.05 "));
    assert_bad_input(
        &run(["simulate", s(&p), "--gains", s(&g), "--estimator", "zoh"]),
        &["do not cover", "σ = 0.001", "σ = 0.05", "--allow-uncovered"],
    );
    let o = run([
        "simulate",
        s(&p),
        "--gains",
        s(&g),
        "--estimator",
        "zoh",
        "--allow-uncovered",
    ]);
    assert_code(&o, 0);
    assert!(stderr(&o).contains("WARNING"), "{}", stderr(&o));
}

#[test]
fn tiny_lambda2_of_a_connected_graph_is_named() {
    let t = Tmp::new("lambda2");
    let p = t.write(
        "w.toml",
        &graph_scenario("kind = \"ring\"\nagents = 5\nweight = 5e-324"),
    );
    assert_bad_input(
        &run(["synthesize", s(&p)]),
        &[
            "[graph]",
            "connected, but λ2 = ",
            "too small for synthesis with σ = 0.001",
        ],
    );
    let o = run(["check", s(&p)]);
    assert_code(&o, 0);
    assert!(stderr(&o).contains("synthesis would be refused"));
    assert!(!stdout(&o).contains("0.000000"), "{}", stdout(&o));
}

#[test]
fn size_limits_are_checked_before_allocation() {
    let t = Tmp::new("limits");
    // Device and stdin reads are capped.
    assert_bad_input(&run(["check", "/dev/zero"]), &["input limit"]);
    assert_bad_input(&run(["simulate", "--gains", "/dev/zero"]), &["input limit"]);
    let big = vec![b'#'; 3 << 20];
    let o = run_env(["check", "-"], &[("ETFC_MAX_INPUT_MB", "1")], Some(&big));
    assert_bad_input(&o, &["input limit", "ETFC_MAX_INPUT_MB"]);
    // Dense graphs: edges × bytes, before any edge is drawn.
    for graph in [
        "kind = \"k-nearest\"\nagents = 100000\nk = 49999",
        "kind = \"random-regular\"\nagents = 20000\ndegree = 19999",
    ] {
        let p = t.write("g.toml", &graph_scenario(graph));
        assert_bad_input(
            &run(["check", s(&p)]),
            &["[graph]", "edges", "GB of memory"],
        );
    }
    // A 60-state agent: the LMI's estimate, not an abort in the solver.
    let n = 60;
    let rows = |f: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| -> String {
        let rs: Vec<String> = (0..r)
            .map(|i| {
                let v: Vec<String> = (0..c).map(|j| format!("{:?}", f(i, j))).collect();
                format!("[{}]", v.join(", "))
            })
            .collect();
        format!("[{}]", rs.join(", "))
    };
    let a = rows(&|i, j| if i == j { 0.9 } else { 0.0 }, n, n);
    let b = rows(&|i, _| if i == n - 1 { 1.0 } else { 0.0 }, n, 1);
    let c = rows(&|_, j| if j == 0 { 1.0 } else { 0.0 }, 1, n);
    let sch = rows(&|_, j| if j == 1 { 1.0 } else { 0.0 }, 1, n);
    let text = format!(
        "[agent]\nmodel = \"lpv\"\nts = 0.1\ntheta_min = [-1.0]\ntheta_max = [1.0]\nA = {a}\n\
         Bu = {b}\nBw = {b}\nCy = {c}\nscheduling = {sch}\n[graph]\nkind = \"ring\"\nagents = 4\n"
    );
    let p = t.write("a60.toml", &text);
    assert_bad_input(
        &run_env(
            ["synthesize", s(&p)],
            &[("ETFC_MAX_MEMORY_MB", "4096")],
            None,
        ),
        &["[agent]", "nx = 60", "GB of memory", "ETFC_MAX_MEMORY_MB"],
    );
}

/// The TOML parse's memory (docs/scenario.md, "Size limits"): a long inline
/// array that the scan leaves to `toml` (an edge list) is refused when the
/// estimate of its parse is over the memory budget, naming the file, its size,
/// the estimate and the fix; the per-agent rows are taken out by the scan and
/// cost no parse: a wrong count among 10^5 of them is the row-count error,
/// and a right count loads, under the same budget.
#[test]
fn the_toml_parse_is_bounded_by_the_memory_budget() {
    let t = Tmp::new("parse-memory");
    let budget = [("ETFC_MAX_MEMORY_MB", "20")];
    let n = 100_000;
    // A star: agent 1 and each other one.
    let edges: Vec<String> = (2..=n).map(|i| format!("[1, {i}]")).collect();
    let text = graph_scenario(&format!(
        "kind = \"edges\"\nagents = {n}\nedges = [{}]",
        edges.join(", ")
    ));
    let p = t.write("edges.toml", &text);
    let o = run_env(["check", s(&p)], &budget, None);
    assert_bad_input(
        &o,
        &[
            "edges.toml: parsing its 1.",
            "MB of TOML needs about",
            "limit of 21.0 MB (set by ETFC_MAX_MEMORY_MB)",
            "reference_file",
            "edges_file",
        ],
    );
    let json = run_env(["check", s(&p), "--json"], &budget, None);
    assert!(
        stdout(&json).contains("\"over-limit\""),
        "{}",
        stdout(&json)
    );
    // Without the budget it loads: the estimate, not the file, was refused.
    assert_code(&run(["check", s(&p)]), 0);

    let rows: Vec<String> = (0..n).map(|i| format!("[{i}.5, -0.25]")).collect();
    let rows = rows.join(",\n");
    let wrong = format!(
        "{}[simulation]\nreference = [\n{rows}\n]\n",
        graph_scenario("kind = \"ring\"\nagents = 3")
    );
    let p = t.write("wrong.toml", &wrong);
    assert_bad_input(
        &run_env(["check", s(&p)], &budget, None),
        &["[simulation].reference: has 100000 rows, expected one per agent (N = 3)"],
    );
    let right = wrong.replacen("agents = 3", &format!("agents = {n}"), 1);
    let p = t.write("right.toml", &right);
    let o = run_env(["check", s(&p)], &budget, None);
    assert_code(&o, 0);
}

#[test]
fn quoted_input_is_cut_and_escaped() {
    let t = Tmp::new("quote");
    // A syntax error at the end of a 550 kB line.
    let refs = vec!["[1.0, 2.0]"; 50_000].join(",");
    let p = t.write(
        "long.toml",
        &format!(
            "{}[simulation]\nreference = [{refs}, [1.0, x]]\n",
            graph_scenario("kind = \"ring\"\nagents = 4")
        ),
    );
    let o = run(["check", s(&p)]);
    assert_bad_input(&o, &["line 7", "[1.0, x]"]);
    assert!(stderr(&o).len() < 2_000, "{} bytes", stderr(&o).len());
    // Control characters in the name, and a 2 MB name.
    let p = t.write(
        "n.toml",
        &paper_with("name = \"paper\"", "name = \"a\\u001b[31mb\\r\\nc\""),
    );
    let o = run(["check", s(&p)]);
    assert_code(&o, 0);
    assert!(!stdout(&o).contains('\u{1b}') && stdout(&o).contains("\\u{1b}"));
    let long = "x".repeat(2 << 20);
    let p = t.write(
        "big.toml",
        &paper_with("name = \"paper\"", &format!("name = \"{long}\"")),
    );
    let o = run(["check", s(&p)]);
    assert_code(&o, 0);
    assert!(stdout(&o).len() < 2_000, "{} bytes", stdout(&o).len());
    // A list of one vertex matrix for nθ = 1 (issue 11): key and both counts.
    let p = t.write(
        "vl.toml",
        "[agent]\nmodel = \"lpv\"\nts = 0.1\ntheta_min = [-1.0]\ntheta_max = [1.0]\n\
         A = [ [[1.0, 0.1],[0.0, 1.0]] ]\nBu = [[0.0], [0.1]]\nBw = [[0.1], [0.0]]\n\
         Cy = [[1.0, 0.0]]\nscheduling = [[0.0, 1.0]]\n[graph]\nkind = \"ring\"\nagents = 4\n",
    );
    assert_bad_input(
        &run(["check", s(&p)]),
        &["[agent].A", "list of 1 matrix", "expected 2"],
    );
}

#[test]
fn divergence_names_theta_leaving_theta_and_removes_partial_files() {
    let t = Tmp::new("diverge");
    let p = t.write(
        "far.toml",
        &paper_with(
            "reference = [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]]",
            "reference = [[100.0, 0.0], [0.0, 50.0], [50.0, -50.0]]",
        ),
    );
    let out = t.path("out");
    let o = run(["simulate", s(&p), "--estimator", "zoh", "--out", s(&out)]);
    assert_code(&o, 1);
    let err = stderr(&o);
    assert!(err.contains("θ left Θ first at step"), "{err}");
    // `etfc verify` cannot see θ leaving Θ: the message does not point to it.
    assert!(!err.contains("check the gains with"), "{err}");
    assert!(err.contains("controller = \"clamp\""), "{err}");
    assert!(!out.join("zoh.csv").exists(), "the partial CSV is removed");
    assert!(
        err.contains("output files of this run were removed"),
        "{err}"
    );
    // Without --out nothing was written, so nothing is said to be removed.
    let o = run(["simulate", s(&p), "--estimator", "zoh"]);
    assert_code(&o, 1);
    let err = stderr(&o);
    assert!(err.contains("θ left Θ first at step"), "{err}");
    assert!(!err.contains("were removed"), "{err}");
}

#[test]
fn small_items() {
    let t = Tmp::new("small");
    // `-` reads the scenario from stdin.
    let o = run_env(["check", "-"], &[], Some(paper().as_bytes()));
    assert_code(&o, 0);
    assert!(stdout(&o).contains("valid"), "{}", stdout(&o));
    // `agent` takes the scenario as a positional argument (and --scenario).
    let p = t.write("p.toml", &paper());
    assert_bad_input(&run(["agent", s(&p), "--id", "9"]), &["--id 9"]);
    assert_bad_input(
        &run(["agent", "--scenario", s(&p), "--id", "9"]),
        &["--id 9"],
    );
    // A bad endpoint is bad input, without paths inside the cargo registry.
    let o = run(["agent", s(&p), "--id", "1", "--listen", "garbage"]);
    assert_bad_input(&o, &["--listen garbage", "tcp/HOST:PORT"]);
    assert!(!stderr(&o).contains(".cargo"), "{}", stderr(&o));
    // help --help, and a real description.
    assert_code(&run(["help", "--help"]), 0);
    let o = run(["help", "simulate"]);
    assert_code(&o, 0);
    assert!(stdout(&o).contains("--gains"));
    assert!(stdout(&run(["--help"])).contains("Event-triggered"));
}

/// The per-agent rows (references, initial states) are charged to the memory
/// budget before they are built: a ring of 10^6 agents needs about 136 MB of
/// them, refused under a 100 MiB budget, accepted under the default one.
#[test]
fn the_per_agent_rows_are_charged_to_the_memory_budget() {
    let t = Tmp::new("row-memory");
    let p = t.write(
        "ring.toml",
        &graph_scenario("kind = \"ring\"\nagents = 1000000"),
    );
    let o = run_env(["check", s(&p)], &[("ETFC_MAX_MEMORY_MB", "100")], None);
    assert_bad_input(
        &o,
        &[
            "the per-agent rows of 1000000 agents",
            "set by ETFC_MAX_MEMORY_MB",
        ],
    );
    assert_code(&run(["check", s(&p)]), 0);
}
