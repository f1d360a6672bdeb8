//! Scenario files: every documented validation error, with a malformed file.
//!
//! Each test feeds `Scenario::from_toml_str(text, "bad.toml")` a file with one
//! thing wrong and checks that the error is `Error::Scenario`, names the file,
//! the key (and the line, where the TOML parser knows it) and what was expected.
//! The positive tests check the paper scenario, defaults, the vertex/affine forms
//! and the vertex order; the property tests check that no input panics.

use etfc::estimator::{CleHeading, EstimatorKind};
use etfc::model::Scheduling;
use etfc::scenario::{Scenario, PAPER_TOML};
use etfc::synthesis::Objective;
use etfc::trigger::TriggerMode;
use etfc::Error;
use proptest::prelude::*;

/// A small valid LPV scenario: 2 states, 1 input, 1 disturbance, 1 output,
/// one scheduling variable, a ring of 4 agents, 20 s at Ts = 0.1 s.
const BASE: &str = include_str!("../fixtures/ring_lpv.toml");

const A_LINE: &str = "A = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1], [0.0, 0.7]]]";
const GRAPH: &str = "kind = \"ring\"\nagents = 4";
const REF: &str = "reference = [[0.0], [1.0], [2.0], [3.0]]";

fn parse(text: &str) -> Result<Scenario, Error> {
    Scenario::from_toml_str(text, "bad.toml")
}

/// `text` with the first `from` replaced by `to` (which must be there).
fn with(text: &str, from: &str, to: &str) -> String {
    assert!(
        text.contains(from),
        "test set-up: {from:?} is not in the text"
    );
    text.replacen(from, to, 1)
}

/// BASE with `from` replaced by `to`.
fn base_with(from: &str, to: &str) -> String {
    with(BASE, from, to)
}

/// BASE with a `[design]` section holding `body`.
fn design(body: &str) -> String {
    format!("{BASE}\n[design]\n{body}\n")
}

/// BASE with one `[[disturbance]]`.
fn disturbance(agent: &str, channel: &str, value: &str, from: &str, to: &str) -> String {
    format!(
        "{BASE}\n[[disturbance]]\nagent = {agent}\nchannel = {channel}\nvalue = {value}\nfrom = {from}\nto = {to}\n"
    )
}

/// The 1-based line of the first line of `text` that starts with `prefix`.
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines()
        .position(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("test set-up: no line starts with {prefix:?}"))
        + 1
}

/// Asserts that `text` is rejected with `Error::Scenario` whose message starts
/// with the file name and contains every one of `parts`; returns the message.
#[track_caller]
fn rejected(text: &str, parts: &[&str]) -> String {
    let msg = match parse(text) {
        Ok(_) => panic!("a malformed scenario was accepted:\n{text}"),
        Err(Error::Scenario(m)) => m,
        Err(e) => panic!("expected Error::Scenario, got {e:?}"),
    };
    assert!(
        msg.starts_with("bad.toml: "),
        "the error does not start with the file name: {msg}"
    );
    for p in parts {
        assert!(msg.contains(p), "the error lacks {p:?}: {msg}");
    }
    msg
}

/// As [`rejected`], and the message carries `line N` of the line starting with `prefix`.
#[track_caller]
fn rejected_at(text: &str, prefix: &str, parts: &[&str]) -> String {
    let msg = rejected(text, parts);
    let line = format!("line {}", line_of(text, prefix));
    assert!(msg.contains(&line), "the error lacks {line:?}: {msg}");
    msg
}

// ───────────────────────────── positive: the base files ─────────────────────────────

#[test]
fn base_scenario_is_valid() {
    let s = parse(BASE).expect("BASE is valid");
    assert_eq!(s.graph.n(), 4);
    assert_eq!(
        (s.model.nx(), s.model.nu(), s.model.nw(), s.model.ny()),
        (2, 1, 1, 1)
    );
    assert_eq!(s.model.n_vertices(), 2);
    assert_eq!(
        s.sim.references,
        vec![vec![0.0], vec![1.0], vec![2.0], vec![3.0]]
    );
}

#[test]
fn paper_scenario_parses_with_the_published_semantics() {
    let s = Scenario::from_toml_str(PAPER_TOML, "scenarios/paper.toml").expect("paper.toml");
    assert_eq!(s.name, "paper");
    assert_eq!(s.graph.n(), 3);
    assert!(s.graph.is_complete());
    assert_eq!(
        (s.model.nx(), s.model.nu(), s.model.nw(), s.model.ny()),
        (4, 2, 4, 2)
    );
    assert_eq!(s.model.ts, 0.01);
    assert!(s.model.has_frame());
    assert_eq!(s.design.sigma, 1e-3);
    assert_eq!(s.design.objective, Objective::Centered);
    assert_eq!(s.design.decay_rate, Some(0.997));
    assert_eq!(s.design.backoff, 0.3);
    assert!(!s.design.include_disturbance);
    assert_eq!(s.sim.trigger, TriggerMode::SinglePass);
    assert_eq!(s.sim.cle_heading, CleHeading::Published);
    assert_eq!(s.sim.controller, Scheduling::Extrapolate);
    assert_eq!(s.sim.steps(s.model.ts), 1001);
    assert_eq!(
        s.sim.references,
        vec![vec![1.0, 0.0], vec![0.0, 0.5], vec![0.5, -0.5]]
    );
    assert_eq!(s.sim.disturbances.len(), 1);
    let d = &s.sim.disturbances[0];
    assert_eq!(
        (d.agent, d.channel, d.value, d.from, d.to),
        (0, 0, 10.0, 4.0, 4.5)
    );
    assert_eq!(s.estimators, EstimatorKind::ALL.to_vec());
    // Scenario::paper() is the same file.
    assert_eq!(Scenario::paper().model, s.model);
}

#[test]
fn user_scenarios_default_to_the_clean_semantics() {
    let s = parse(BASE).unwrap();
    assert_eq!(s.sim.trigger, TriggerMode::Fixpoint);
    assert_eq!(s.sim.cle_heading, CleHeading::Estimate);
    assert_eq!(s.sim.controller, Scheduling::Clamp);
    assert_eq!(s.design.sigma, 1e-3);
    assert_eq!(s.design.alpha_z, 0.01);
    assert_eq!(s.design.beta_z, 0.1);
    assert_eq!(s.design.objective, Objective::Centered);
    assert_eq!(s.design.decay_rate, None);
    assert_eq!(s.design.backoff, 0.3);
    assert_eq!(s.design.margin, None);
    assert!(!s.design.include_disturbance);
    // A ring is not complete: no cle by default.
    assert_eq!(s.estimators, vec![EstimatorKind::Zoh, EstimatorKind::Ole]);
    assert_eq!(s.name, "");
    // t_final defaults to 10 s; references and states to zero.
    let s = parse(&base_with("t_final = 20.0\n", "")).unwrap();
    assert_eq!(s.sim.t_final, 10.0);
    assert_eq!(s.sim.steps(s.model.ts), 101);
    let s = parse(&base_with(REF, "")).unwrap();
    assert_eq!(s.sim.references, vec![vec![0.0]; 4]);
    assert_eq!(s.sim.initial_state, vec![vec![0.0, 0.0]; 4]);
    assert_eq!(s.sim.initial_heading, vec![0.0; 4]);
    // A complete graph runs all three estimators by default.
    let s = parse(&base_with(GRAPH, "kind = \"complete\"\nagents = 4")).unwrap();
    assert_eq!(s.estimators, EstimatorKind::ALL.to_vec());
    // Without [simulation] at all.
    let only = BASE.split("[simulation]").next().unwrap();
    let s = parse(only).unwrap();
    assert_eq!(s.sim.t_final, 10.0);
}

#[test]
fn a_minimal_unicycle_scenario_uses_the_paper_parameters() {
    let s =
        parse("[agent]\nmodel = \"unicycle\"\n[graph]\nkind = \"complete\"\nagents = 3\n").unwrap();
    assert_eq!(s.model, Scenario::paper().model);
    // ...but the clean semantics, unlike the paper file.
    assert_eq!(s.sim.trigger, TriggerMode::Fixpoint);
    assert_eq!(s.sim.controller, Scheduling::Clamp);
    assert_eq!(s.sim.cle_heading, CleHeading::Estimate);
    assert_eq!(s.design.decay_rate, None);
}

#[test]
fn integers_are_accepted_where_numbers_are_expected() {
    let s = parse(&base_with("t_final = 20.0", "t_final = 20")).unwrap();
    assert_eq!(s.sim.t_final, 20.0);
    let s = parse(&base_with(
        A_LINE,
        "A = [[[1, 0.1], [0, 0.9]], [[1, 0.1], [0, 0.7]]]",
    ))
    .unwrap();
    assert_eq!(s.model.vertices[0].a[(0, 0)], 1.0);
}

#[test]
fn every_option_value_is_accepted() {
    for (k, v) in [
        ("trigger", "single-pass"),
        ("trigger", "fixpoint"),
        ("cle_heading", "published"),
        ("cle_heading", "estimate"),
        ("controller", "clamp"),
        ("controller", "extrapolate"),
    ] {
        let text = base_with("t_final = 20.0", &format!("t_final = 20.0\n{k} = \"{v}\""));
        parse(&text).unwrap_or_else(|e| panic!("{k} = {v}: {e}"));
    }
    for o in ["centered", "feasibility", "min-gamma"] {
        let s = parse(&design(&format!("objective = \"{o}\""))).unwrap();
        assert_eq!(s.design.objective.name(), o);
    }
    for kind in ["complete", "ring", "path", "star"] {
        let text = base_with(GRAPH, &format!("kind = \"{kind}\"\nagents = 4"));
        let s = parse(&text).unwrap_or_else(|e| panic!("{kind}: {e}"));
        assert_eq!(s.graph.n(), 4);
    }
    let s = parse(&base_with(
        "t_final = 20.0",
        "t_final = 20.0\nestimators = [\"ole\", \"zoh\", \"ole\"]",
    ))
    .unwrap();
    assert_eq!(s.estimators, vec![EstimatorKind::Ole, EstimatorKind::Zoh]);
}

#[test]
fn design_values_are_copied_into_the_simulation() {
    let s = parse(&design(
        "sigma = 2e-3\nalpha_z = 0.2\nbeta_z = 0.5\ninclude_disturbance = true\nobjective = \"min-gamma\"\ndecay_rate = 0.99\nmargin = 1e-8\nbackoff = 0.0",
    ))
    .unwrap();
    assert_eq!(s.design.sigma, 2e-3);
    let lp = s.design.loop_parameters();
    assert_eq!(lp.sigma, 2e-3);
    assert_eq!(lp.alpha_z, 0.2);
    assert_eq!(lp.beta_z, 0.5);
    assert!(lp.include_disturbance);
    assert_eq!(s.design.decay_rate, Some(0.99));
    assert_eq!(s.design.margin, Some(1e-8));
    assert_eq!(s.design.backoff, 0.0);
}

#[test]
fn explicit_edges_weights_and_a_common_weight() {
    let text = base_with(
        GRAPH,
        "kind = \"edges\"\nagents = 4\nedges = [[1, 2], [2, 3], [3, 4]]\nweights = [1.0, 2.0, 0.5]\nweight = 2.0",
    );
    let s = parse(&text).unwrap();
    let l = s.graph.laplacian();
    assert_eq!(l[(0, 1)], -2.0);
    assert_eq!(l[(1, 2)], -4.0);
    assert_eq!(l[(2, 3)], -1.0);
    assert_eq!(l[(1, 1)], 6.0);
    assert_eq!(s.graph.n_edges(), 3);
}

#[test]
fn a_common_weight_scales_the_eigenvalues() {
    let s = parse(&base_with(
        GRAPH,
        "kind = \"ring\"\nagents = 4\nweight = 2.0",
    ))
    .unwrap();
    let (l2, ln) = s.graph.lambda2_lambda_n().unwrap();
    assert!(
        (l2 - 4.0).abs() < 1e-9 && (ln - 8.0).abs() < 1e-9,
        "({l2}, {ln})"
    );
    let s = parse(&base_with(
        GRAPH,
        "kind = \"complete\"\nagents = 4\nweight = 0.75",
    ))
    .unwrap();
    let (l2, ln) = s.graph.lambda2_lambda_n().unwrap();
    assert!(
        (l2 - 3.0).abs() < 1e-9 && (ln - 3.0).abs() < 1e-9,
        "({l2}, {ln})"
    );
}

#[test]
fn initial_state_heading_reference_changes_and_disturbances_are_read() {
    let text = format!(
        "{}\n[[simulation.reference_change]]\nat = 5.0\nreference = [[1.0], [1.0], [1.0], [1.0]]\n\
         [[simulation.reference_change]]\nat = 20.0\nreference = [[0.0], [0.0], [0.0], [0.0]]\n\
         [[disturbance]]\nagent = 4\nchannel = 1\nvalue = -2.0\nfrom = 0.0\nto = 20.0\n",
        base_with(
            REF,
            &format!("{REF}\ninitial_state = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [2.0, 0.0]]\ninitial_heading = [0.0, 0.1, 0.2, 0.3]"),
        )
    );
    let s = parse(&text).unwrap();
    assert_eq!(s.sim.initial_state[3], vec![2.0, 0.0]);
    assert_eq!(s.sim.initial_heading, vec![0.0, 0.1, 0.2, 0.3]);
    assert_eq!(s.sim.reference_changes.len(), 2);
    assert_eq!(s.sim.reference_changes[0].0, 5.0);
    assert_eq!(s.sim.reference_changes[1].0, 20.0);
    let d = &s.sim.disturbances[0];
    assert_eq!(
        (d.agent, d.channel, d.value, d.from, d.to),
        (3, 0, -2.0, 0.0, 20.0)
    );
    // The library's own check agrees with the parser.
    s.sim
        .validate(&s.model, &s.graph, EstimatorKind::Ole)
        .expect("SimConfig::validate accepts what the parser accepted");
}

#[test]
fn from_file_names_the_scenario_after_the_file_and_reports_missing_files() {
    let dir = std::env::temp_dir().join(format!("etfc-scenario-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("my-ring.toml");
    std::fs::write(&p, BASE).unwrap();
    let s = Scenario::from_file(&p).unwrap();
    assert_eq!(s.name, "my-ring");
    let named = format!("name = \"custom\"\n{BASE}");
    std::fs::write(&p, named).unwrap();
    assert_eq!(Scenario::from_file(&p).unwrap().name, "custom");
    // Errors from a file name the file's path.
    std::fs::write(&p, base_with("agents = 4", "agents = 1")).unwrap();
    match Scenario::from_file(&p) {
        Err(Error::Scenario(m)) => assert!(
            m.contains("my-ring.toml") && m.contains("[graph].agents"),
            "{m}"
        ),
        other => panic!("{other:?}"),
    }
    let missing = dir.join("missing.toml");
    match Scenario::from_file(&missing) {
        Err(e @ Error::Io { .. }) => assert!(e.to_string().contains("missing.toml"), "{e}"),
        other => panic!("expected Error::Io, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

// ───────────────────────────── positive: vertex and affine forms ─────────────────────────────

#[test]
fn vertex_and_affine_forms_give_the_same_vertex_matrices() {
    // A(θ) = A0 + θ·A1 with A0 = [[1, 0.1], [0, 0.8]], A1 = [[0, 0], [0, -0.1]]:
    // A(−1) = [[1, 0.1], [0, 0.9]], A(+1) = [[1, 0.1], [0, 0.7]] (BASE's vertices).
    let affine = base_with(
        A_LINE,
        "form = \"affine\"\nA = [[[1.0, 0.1], [0.0, 0.8]], [[0.0, 0.0], [0.0, -0.1]]]\n\
         Bu = [[[0.0], [0.1]], [[0.0], [0.05]]]",
    )
    .replacen("Bu = [[0.0], [0.1]]\n", "", 1);
    let vertex = base_with(
        A_LINE,
        "form = \"vertex\"\nA = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1], [0.0, 0.7]]]\n\
         Bu = [[[0.0], [0.05]], [[0.0], [0.15]]]",
    )
    .replacen("Bu = [[0.0], [0.1]]\n", "", 1);
    let a = parse(&affine).unwrap();
    let v = parse(&vertex).unwrap();
    let implicit = parse(BASE).unwrap(); // no `form`: vertex form
    for l in 0..2 {
        let (ma, mv) = (&a.model.vertices[l], &v.model.vertices[l]);
        assert!((&ma.a - &mv.a).abs().max() < 1e-15, "A at vertex {}", l + 1);
        assert!(
            (&ma.bu - &mv.bu).abs().max() < 1e-15,
            "Bu at vertex {}",
            l + 1
        );
        assert_eq!(ma.bw, mv.bw);
        assert_eq!(ma.cy, mv.cy);
        assert!((&implicit.model.vertices[l].a - &mv.a).abs().max() < 1e-15);
    }
    // Vertex 1 is θ_min, vertex 2 θ_max.
    assert_eq!(v.model.vertex_theta(0), vec![-1.0]);
    assert_eq!(v.model.vertex_theta(1), vec![1.0]);
    assert!((v.model.vertices[0].a[(1, 1)] - 0.9).abs() < 1e-15);
}

#[test]
fn a_single_matrix_is_independent_of_theta_in_both_forms() {
    for form in ["vertex", "affine"] {
        let a = if form == "affine" {
            "A = [[[1.0, 0.1], [0.0, 0.8]], [[0.0, 0.0], [0.0, -0.1]]]"
        } else {
            A_LINE
        };
        let text = base_with(A_LINE, &format!("form = \"{form}\"\n{a}"));
        let s = parse(&text).unwrap();
        for l in 0..2 {
            let m = &s.model.vertices[l];
            assert_eq!(
                m.bu.as_slice(),
                &[0.0, 0.1],
                "{form}: Bu at vertex {}",
                l + 1
            );
            assert_eq!(
                m.bw.as_slice(),
                &[0.1, 0.0],
                "{form}: Bw at vertex {}",
                l + 1
            );
            assert_eq!(
                m.cy.as_slice(),
                &[1.0, 0.0],
                "{form}: Cy at vertex {}",
                l + 1
            );
        }
    }
}

/// Two scheduling variables θ = (v, q) ∈ [−1, 1] × [0, 5]: 4 vertices.
/// `A(θ) = A0 + θ1·A1 + θ2·A2`, A0 = [[1, 0.1], [0, 0.8]], A1 = [[0, 0], [0, −0.1]],
/// A2 = [[0, 0], [−0.01, 0]].
const TWO_AFFINE: &str = include_str!("../fixtures/two_affine.toml");

/// The same in vertex form; vertex order: the first variable varies fastest,
/// (min, min), (max, min), (min, max), (max, max).
const TWO_VERTEX: &str = include_str!("../fixtures/two_vertex.toml");

#[test]
fn two_scheduling_variables_vertex_order_first_varies_fastest() {
    let v = parse(TWO_VERTEX).unwrap();
    let a = parse(TWO_AFFINE).unwrap();
    assert_eq!(v.model.ntheta(), 2);
    assert_eq!(v.model.n_vertices(), 4);
    let thetas: Vec<Vec<f64>> = (0..4).map(|l| v.model.vertex_theta(l)).collect();
    assert_eq!(
        thetas,
        vec![
            vec![-1.0, 0.0],
            vec![1.0, 0.0],
            vec![-1.0, 5.0],
            vec![1.0, 5.0]
        ]
    );
    for l in 0..4 {
        let d = (&v.model.vertices[l].a - &a.model.vertices[l].a)
            .abs()
            .max();
        assert!(d < 1e-15, "vertex {}: A differs by {d}", l + 1);
    }
    assert_eq!(v.model.c_theta.nrows(), 2);
}

#[test]
fn two_scheduling_variables_synthesize_or_fail_cleanly() {
    let s = parse(TWO_VERTEX).unwrap();
    match etfc::synthesis::synthesize(&s.model, &s.graph, &s.design) {
        Ok(syn) => {
            assert_eq!(syn.gains.vertices.len(), 4);
            assert!(syn.gamma.is_finite() && syn.gamma > 0.0);
            assert!(syn.check.passed);
            // Gains are listed in the model's vertex order.
            assert_eq!(syn.gains.vertices[1].theta, vec![1.0, 0.0]);
            assert_eq!(syn.gains.vertices[2].theta, vec![-1.0, 5.0]);
        }
        Err(Error::Synthesis { failure, .. }) => {
            let status = failure.status();
            assert!(!status.is_empty());
        }
        Err(e) => panic!("expected a certified controller or Error::Synthesis, got {e:?}"),
    }
}

#[test]
fn rotating_frame_with_even_ny_is_accepted() {
    let text = base_with("Cy = [[1.0, 0.0]]", "Cy = [[1.0, 0.0], [0.0, 1.0]]").replacen(
        REF,
        "reference = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]",
        1,
    ) + "\n[agent.frame]\nheading_rate = [0.0, 0.05]\n";
    // [agent.frame] after [simulation] is still the agent's table in TOML.
    let s = parse(&text).unwrap();
    assert!(s.model.has_frame());
    assert_eq!(s.model.ny(), 2);
}

// ───────────────────────────── unknown keys, types, missing sections ─────────────────────────────

#[test]
fn unknown_top_level_key() {
    let text = format!("colour = \"red\"\n{BASE}");
    rejected_at(
        &text,
        "colour",
        &["unknown field `colour`", "expected one of", "`agent`"],
    );
}

#[test]
fn unknown_key_in_agent() {
    let text = base_with("ts = 0.1", "ts = 0.1\ncolour = 1");
    rejected_at(&text, "colour", &["unknown field `colour`", "`theta_min`"]);
}

#[test]
fn unknown_key_in_agent_frame() {
    let text = format!("{BASE}\n[agent.frame]\nheading_rate = [0.0, 0.0]\nrate = 1.0\n");
    rejected_at(&text, "rate =", &["unknown field `rate`", "`heading_rate`"]);
}

#[test]
fn unknown_key_in_graph() {
    let text = base_with(GRAPH, "kind = \"ring\"\nagents = 4\ndirected = true");
    rejected_at(&text, "directed", &["unknown field `directed`", "`agents`"]);
}

#[test]
fn unknown_key_in_design() {
    let text = design("sigma = 1e-3\ngamma = 2.0");
    rejected_at(&text, "gamma", &["unknown field `gamma`", "`sigma`"]);
}

#[test]
fn unknown_key_in_simulation() {
    let text = base_with("t_final = 20.0", "t_final = 20.0\nseed = 3");
    rejected_at(&text, "seed", &["unknown field `seed`", "`t_final`"]);
}

#[test]
fn unknown_key_in_disturbance() {
    let text = disturbance("1", "1", "1.0", "1.0", "2.0") + "shape = \"pulse\"\n";
    rejected_at(&text, "shape", &["unknown field `shape`", "`channel`"]);
}

#[test]
fn unknown_key_in_reference_change() {
    let text = format!(
        "{BASE}\n[[simulation.reference_change]]\nat = 1.0\nreference = [[0.0], [0.0], [0.0], [0.0]]\nramp = 2.0\n"
    );
    rejected_at(&text, "ramp", &["unknown field `ramp`", "`at`"]);
}

#[test]
fn wrong_type_string_for_sigma() {
    let text = design("sigma = \"small\"");
    rejected_at(
        &text,
        "sigma",
        &["sigma", "invalid type: string", "expected a number"],
    );
}

#[test]
fn wrong_type_float_for_agents() {
    let text = base_with("agents = 4", "agents = 4.0");
    rejected_at(
        &text,
        "agents",
        &[
            "agents",
            "invalid type: floating point",
            "expected an integer",
        ],
    );
}

#[test]
fn wrong_type_for_include_disturbance_and_name() {
    let text = design("include_disturbance = 1");
    rejected_at(
        &text,
        "include_disturbance",
        &["include_disturbance", "expected a boolean"],
    );
    let text = format!("name = 3\n{BASE}");
    rejected_at(&text, "name", &["name", "expected a string"]);
}

#[test]
fn missing_agent_section() {
    let text = BASE
        .split("[graph]")
        .nth(1)
        .map(|g| format!("[graph]{g}"))
        .unwrap();
    rejected(&text, &["missing field `agent`", "line 1"]);
}

#[test]
fn missing_graph_section() {
    let text = BASE.split("[graph]").next().unwrap();
    rejected(text, &["missing field `graph`"]);
}

#[test]
fn missing_required_keys() {
    rejected(
        &base_with("model = \"lpv\"\n", ""),
        &["missing field `model`", "line 1"],
    );
    rejected(
        &base_with("kind = \"ring\"\n", ""),
        &["missing field `kind`"],
    );
    rejected(&base_with("agents = 4\n", ""), &["missing field `agents`"]);
    let text = disturbance("1", "1", "1.0", "1.0", "2.0").replacen("to = 2.0\n", "", 1);
    rejected_at(&text, "[[disturbance]]", &["missing field `to`"]);
    let text = format!(
        "{BASE}\n[[simulation.reference_change]]\nreference = [[0.0], [0.0], [0.0], [0.0]]\n"
    );
    rejected(&text, &["missing field `at`"]);
}

#[test]
fn empty_file_and_syntax_errors() {
    rejected("", &["missing field `agent`"]);
    let text = base_with("ts = 0.1", "ts = = 0.1");
    rejected_at(&text, "ts = =", &["TOML parse error"]);
    let text = base_with("ts = 0.1", "ts = 0.1\nts = 0.2");
    rejected_at(&text, "ts = 0.2", &["duplicate key"]);
    // The pre-scan blanks the per-agent arrays before `toml` parses the rest;
    // an error on such a line still quotes the line as the user wrote it.
    let text = base_with(REF, &format!("{REF}\n{REF}"));
    let msg = rejected(&text, &["duplicate key", &format!(" | {REF}")]);
    assert!(!msg.contains("[     "), "the blanked line is quoted: {msg}");
}

// ───────────────────────────── unknown names ─────────────────────────────

#[test]
fn unknown_model() {
    rejected(
        &base_with("model = \"lpv\"", "model = \"linear\""),
        &["[agent].model", "`linear`", "expected unicycle or lpv"],
    );
}

#[test]
fn unknown_graph_kind() {
    rejected(
        &base_with("kind = \"ring\"", "kind = \"wheel\""),
        &[
            "[graph].kind",
            "`wheel`",
            "complete, ring, path, star, edges, random-regular, k-nearest, torus or grid",
        ],
    );
}

#[test]
fn unknown_objective() {
    rejected(
        &design("objective = \"fastest\""),
        &[
            "[design].objective",
            "`fastest`",
            "centered, feasibility or min-gamma",
        ],
    );
}

#[test]
fn unknown_estimator_and_empty_list() {
    rejected(
        &base_with(
            "t_final = 20.0",
            "t_final = 20.0\nestimators = [\"zoh\", \"kalman\"]",
        ),
        &["[simulation].estimators", "`kalman`", "zoh, ole or cle"],
    );
    rejected(
        &base_with("t_final = 20.0", "t_final = 20.0\nestimators = []"),
        &["[simulation].estimators", "empty"],
    );
}

#[test]
fn unknown_trigger() {
    rejected(
        &base_with("t_final = 20.0", "t_final = 20.0\ntrigger = \"twice\""),
        &["[simulation].trigger", "`twice`", "single-pass or fixpoint"],
    );
}

#[test]
fn unknown_cle_heading() {
    rejected(
        &base_with("t_final = 20.0", "t_final = 20.0\ncle_heading = \"true\""),
        &[
            "[simulation].cle_heading",
            "`true`",
            "published or estimate",
        ],
    );
}

#[test]
fn unknown_controller() {
    rejected(
        &base_with(
            "t_final = 20.0",
            "t_final = 20.0\ncontroller = \"saturate\"",
        ),
        &[
            "[simulation].controller",
            "`saturate`",
            "clamp or extrapolate",
        ],
    );
}

#[test]
fn unknown_form() {
    rejected(
        &base_with("ts = 0.1", "ts = 0.1\nform = \"polytope\""),
        &["[agent].form", "`polytope`", "vertex or affine"],
    );
}

// ───────────────────────────── lpv agents ─────────────────────────────

#[test]
fn lpv_wrong_a_shape() {
    let text = base_with(
        A_LINE,
        "A = [[[1.0, 0.1, 0.0], [0.0, 0.9, 0.0]], [[1.0, 0.1, 0.0], [0.0, 0.7, 0.0]]]",
    );
    rejected(&text, &["[agent].A", "matrix 1", "2×3", "must be square"]);
    // The second vertex alone.
    let text = base_with(A_LINE, "A = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1]]]");
    rejected(&text, &["[agent].A", "matrix 2", "1×2", "nx = 2"]);
}

#[test]
fn lpv_non_square_a_is_blamed_on_a() {
    // A is 3×2: not square. The error should name A, not the scheduling map.
    let text = base_with(
        A_LINE,
        "A = [[[1.0, 0.1], [0.0, 0.9], [0.0, 0.0]], [[1.0, 0.1], [0.0, 0.7], [0.0, 0.0]]]",
    );
    let msg = rejected(&text, &["[agent]"]);
    assert!(
        msg.contains("A at vertex 1") || msg.contains("[agent].A"),
        "{msg}"
    );
    assert!(!msg.contains("scheduling"), "{msg}");
}

#[test]
fn lpv_affine_terms_of_different_sizes() {
    let text = base_with(
        A_LINE,
        "form = \"affine\"\nA = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1, 0.0], [0.0, 0.7, 0.0]]]",
    );
    rejected(&text, &["[agent].A", "matrix 2", "2×3", "must be square"]);
}

#[test]
fn lpv_wrong_bu_bw_cy_shapes() {
    rejected(
        &base_with("Bu = [[0.0], [0.1]]", "Bu = [[0.0], [0.1], [0.2]]"),
        &["[agent]", "Bu at vertex 1", "3×1", "expected 2×1"],
    );
    rejected(
        &base_with("Bw = [[0.1], [0.0]]", "Bw = [[0.1]]"),
        &["[agent]", "Bw at vertex 1", "1×1", "expected 2×1"],
    );
    rejected(
        &base_with("Cy = [[1.0, 0.0]]", "Cy = [[1.0, 0.0, 0.0]]"),
        &["[agent]", "Cy at vertex 1", "1×3", "expected 1×2"],
    );
}

#[test]
fn lpv_wrong_number_of_vertex_matrices() {
    let text = base_with(
        A_LINE,
        "A = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1], [0.0, 0.8]], [[1.0, 0.1], [0.0, 0.7]]]",
    );
    rejected(
        &text,
        &[
            "[agent].A",
            "list of 3 matrices",
            "expected 2 matrices",
            "one per vertex",
        ],
    );
    let text = base_with(
        "Bu = [[0.0], [0.1]]",
        "Bu = [[[0.0], [0.1]], [[0.0], [0.1]], [[0.0], [0.1]]]",
    );
    rejected(
        &text,
        &["[agent].Bu", "list of 3 matrices", "expected 2 matrices"],
    );
}

#[test]
fn lpv_vertex_count_must_be_two_to_the_ntheta() {
    let text = base_with("theta_min = [-1.0]", "theta_min = [-1.0, -1.0]")
        .replacen("theta_max = [1.0]", "theta_max = [1.0, 1.0]", 1)
        .replacen(
            "scheduling = [[0.0, 1.0]]",
            "scheduling = [[0.0, 1.0], [1.0, 0.0]]",
            1,
        );
    rejected(
        &text,
        &[
            "[agent].A",
            "list of 2 matrices",
            "expected 4 matrices",
            "nθ = 2",
        ],
    );
}

#[test]
fn lpv_affine_form_needs_ntheta_plus_one_terms() {
    let text = base_with(
        A_LINE,
        "form = \"affine\"\nA = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1], [0.0, 0.8]], [[1.0, 0.1], [0.0, 0.7]]]",
    );
    rejected(
        &text,
        &[
            "[agent].A",
            "list of 3 matrices",
            "expected 2 matrices",
            "affine form",
        ],
    );
}

#[test]
fn lpv_ragged_rows() {
    rejected(
        &base_with("Cy = [[1.0, 0.0]]", "Cy = [[1.0, 0.0], [1.0]]"),
        &["[agent].Cy", "row 2 has 1 entries, row 1 has 2"],
    );
    rejected(
        &base_with(
            A_LINE,
            "A = [[[1.0, 0.1], [0.0]], [[1.0, 0.1], [0.0, 0.7]]]",
        ),
        &["[agent].A[1]", "row 2 has 1 entries, row 1 has 2"],
    );
}

#[test]
fn lpv_nan_and_inf_entries() {
    rejected(
        &base_with("Bu = [[0.0], [0.1]]", "Bu = [[0.0], [nan]]"),
        &["[agent].Bu", "entry (2, 1)", "not finite"],
    );
    rejected(
        &base_with("Bw = [[0.1], [0.0]]", "Bw = [[inf], [0.0]]"),
        &["[agent].Bw", "entry (1, 1)", "not finite"],
    );
    rejected(
        &base_with(
            A_LINE,
            "A = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, -inf], [0.0, 0.7]]]",
        ),
        &["[agent].A[2]", "entry (1, 2)", "not finite"],
    );
    rejected(
        &base_with("scheduling = [[0.0, 1.0]]", "scheduling = [[0.0, nan]]"),
        &["[agent].scheduling", "row 1, entry 2", "not finite"],
    );
}

#[test]
fn lpv_matrix_entries_must_be_numbers_in_rows() {
    rejected(
        &base_with("Cy = [[1.0, 0.0]]", "Cy = [[1.0, \"x\"]]"),
        &["[agent].Cy", "entry (1, 2) is not a number"],
    );
    rejected(
        &base_with("Cy = [[1.0, 0.0]]", "Cy = [1.0, 0.0]"),
        &["[agent].Cy", "row 1 is not an array"],
    );
    rejected(
        &base_with("Cy = [[1.0, 0.0]]", "Cy = 1.0"),
        &["[agent].Cy", "expected a matrix"],
    );
    rejected(
        &base_with("Cy = [[1.0, 0.0]]", "Cy = []"),
        &["[agent].Cy", "no rows"],
    );
}

#[test]
fn lpv_missing_matrices_and_keys() {
    rejected(
        &base_with(&format!("{A_LINE}\n"), ""),
        &["[agent].A", "missing"],
    );
    rejected(
        &base_with("Bw = [[0.1], [0.0]]\n", ""),
        &["[agent].Bw", "missing"],
    );
    rejected(
        &base_with("ts = 0.1\n", ""),
        &["[agent].ts", "missing", "sampling time"],
    );
    rejected(
        &base_with("theta_min = [-1.0]\n", ""),
        &["[agent].theta_min", "missing"],
    );
    rejected(
        &base_with("theta_max = [1.0]\n", ""),
        &["[agent].theta_max", "missing"],
    );
}

#[test]
fn lpv_theta_min_not_below_theta_max() {
    rejected(
        &base_with("theta_max = [1.0]", "theta_max = [-1.0]"),
        &["[agent].theta_min", "entry 1", "must be < theta_max"],
    );
    rejected(
        &base_with("theta_max = [1.0]", "theta_max = [-2.0]"),
        &[
            "[agent].theta_min",
            "theta_min (-1) must be < theta_max (-2)",
        ],
    );
    rejected(
        &base_with("theta_max = [1.0]", "theta_max = [nan]"),
        &["[agent].theta_min", "must be < theta_max"],
    );
}

#[test]
fn lpv_infinite_theta_bound() {
    // Names the agent and the bound, though not the key `theta_max` itself.
    rejected(
        &base_with("theta_max = [1.0]", "theta_max = [inf]"),
        &["[agent]", "scheduling variable 1", "non-finite bound"],
    );
}

#[test]
fn lpv_theta_min_max_length_mismatch_and_empty() {
    rejected(
        &base_with("theta_max = [1.0]", "theta_max = [1.0, 2.0]"),
        &["[agent].theta_max", "has 2 entries, theta_min has 1"],
    );
    let text = base_with("theta_min = [-1.0]", "theta_min = []").replacen(
        "theta_max = [1.0]",
        "theta_max = []",
        1,
    );
    rejected(&text, &["[agent].theta_min", "at least one entry"]);
}

#[test]
fn lpv_missing_scheduling() {
    rejected(
        &base_with("scheduling = [[0.0, 1.0]]\n", ""),
        &["[agent].scheduling", "missing", "C_θ"],
    );
}

#[test]
fn lpv_scheduling_wrong_size() {
    rejected(
        &base_with(
            "scheduling = [[0.0, 1.0]]",
            "scheduling = [[0.0, 1.0, 0.0]]",
        ),
        &["[agent].scheduling", "expected 1 row(s) of nx = 2 numbers"],
    );
    rejected(
        &base_with(
            "scheduling = [[0.0, 1.0]]",
            "scheduling = [[0.0, 1.0], [1.0, 0.0]]",
        ),
        &["[agent].scheduling", "expected 1 row(s) of nx = 2 numbers"],
    );
}

#[test]
fn lpv_heading_rate_needs_even_ny_and_nx_entries() {
    let text = format!("{BASE}\n[agent.frame]\nheading_rate = [0.0, 0.1]\n");
    rejected(&text, &["[agent]", "rotating frame", "ny = 1 is odd"]);
    let even = base_with("Cy = [[1.0, 0.0]]", "Cy = [[1.0, 0.0], [0.0, 1.0]]").replacen(REF, "", 1);
    rejected(
        &format!("{even}\n[agent.frame]\nheading_rate = [0.0]\n"),
        &[
            "[agent]",
            "frame.heading_rate has 1 entries, expected nx = 2",
        ],
    );
    rejected(
        &format!("{even}\n[agent.frame]\nheading_rate = [0.0, nan]\n"),
        &["[agent]", "frame.heading_rate", "non-finite"],
    );
}

#[test]
fn lpv_ts_must_be_positive() {
    for ts in ["0.0", "-0.1", "nan", "inf"] {
        rejected(
            &base_with("ts = 0.1", &format!("ts = {ts}")),
            &["[agent].ts", "must be > 0"],
        );
    }
}

#[test]
fn lpv_with_a_unicycle_key() {
    rejected(
        &base_with("ts = 0.1", "ts = 0.1\nmass = 2.0"),
        &["[agent].mass", "model = \"unicycle\"", "an lpv agent takes"],
    );
    rejected(
        &base_with("ts = 0.1", "ts = 0.1\ntheta_range = [-1.0, 1.0]"),
        &["[agent].theta_range", "model = \"unicycle\""],
    );
}

// ───────────────────────────── unicycle agents ─────────────────────────────

/// The paper file with `from` replaced by `to`.
fn paper_with(from: &str, to: &str) -> String {
    with(PAPER_TOML, from, to)
}

#[test]
fn unicycle_mass_inertia_handle_must_be_positive() {
    rejected(
        &paper_with("mass = 1.0", "mass = 0.0"),
        &["[agent]", "unicycle mass must be > 0 (got 0)"],
    );
    rejected(
        &paper_with("mass = 1.0", "mass = -1.0"),
        &["[agent]", "mass must be > 0"],
    );
    rejected(
        &paper_with("inertia = 1.0", "inertia = 0.0"),
        &["[agent]", "inertia must be > 0"],
    );
    rejected(
        &paper_with("handle = 0.6", "handle = -0.6"),
        &["[agent]", "handle must be > 0"],
    );
}

#[test]
fn unicycle_theta_range_wrong_length() {
    rejected(
        &paper_with(
            "theta_range = [-1.0, 1.0]",
            "theta_range = [-1.0, 0.0, 1.0]",
        ),
        &[
            "[agent].theta_range",
            "expected [min, max] (2 numbers), got 3",
        ],
    );
    rejected(
        &paper_with("theta_range = [-1.0, 1.0]", "theta_range = [1.0]"),
        &["[agent].theta_range", "got 1"],
    );
}

#[test]
fn unicycle_theta_range_reversed() {
    rejected(
        &paper_with("theta_range = [-1.0, 1.0]", "theta_range = [1.0, -1.0]"),
        &["[agent].theta_range", "min (1) must be < max (-1)"],
    );
    rejected(
        &paper_with("theta_range = [-1.0, 1.0]", "theta_range = [0.5, 0.5]"),
        &["[agent].theta_range", "must be < max"],
    );
}

#[test]
fn unicycle_ts_must_be_positive() {
    rejected(
        &paper_with("ts = 0.01 ", "ts = -0.01 "),
        &["[agent].ts", "must be > 0 (got -0.01)"],
    );
}

#[test]
fn unicycle_with_lpv_keys() {
    rejected(
        &paper_with("ts = 0.01 ", "ts = 0.01\nA = [[1.0]]\n"),
        &["[agent].A", "model = \"lpv\"", "the unicycle takes"],
    );
    rejected(
        &paper_with("ts = 0.01 ", "ts = 0.01\ntheta_min = [-1.0]\n"),
        &["[agent].theta_min", "model = \"lpv\""],
    );
    rejected(
        &format!("{PAPER_TOML}\n[agent.frame]\nheading_rate = [0.0, 0.0, 0.0, 1.0]\n"),
        &["[agent].frame", "model = \"lpv\""],
    );
}

// ───────────────────────────── graphs ─────────────────────────────

#[test]
fn fewer_than_two_agents() {
    for n in ["1", "0", "-3"] {
        rejected(
            &base_with(GRAPH, &format!("kind = \"path\"\nagents = {n}")),
            &["[graph].agents", "N ≥ 2", &format!("got {n}")],
        );
    }
}

#[test]
fn ring_of_two_agents() {
    rejected(
        &base_with(GRAPH, "kind = \"ring\"\nagents = 2").replacen(REF, "", 1),
        &["[graph]", "ring needs at least 3 agents (got 2)"],
    );
}

#[test]
fn absurdly_many_agents() {
    rejected(
        &base_with(GRAPH, "kind = \"ring\"\nagents = 100000000000").replacen(REF, "", 1),
        &["[graph].agents", "too many"],
    );
}

const EDGES: &str = "kind = \"edges\"\nagents = 4\nedges = ";

#[test]
fn edge_naming_agent_zero() {
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[0, 1], [1, 2], [2, 3], [3, 4]]")),
        &["[graph].edges", "edge 1 names agent 0", "agents are 1..4"],
    );
}

#[test]
fn edge_naming_agent_n_plus_one() {
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[1, 2], [2, 3], [3, 5]]")),
        &["[graph].edges", "edge 3 names agent 5", "agents are 1..4"],
    );
}

#[test]
fn edge_self_loop() {
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[1, 2], [2, 3], [3, 4], [4, 4]]")),
        &["[graph]", "edge 4 is a self-loop at agent 4"],
    );
}

#[test]
fn duplicate_edge_in_either_direction() {
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[1, 2], [2, 3], [3, 4], [2, 1]]")),
        &["[graph]", "edge 4 (2, 1) is listed twice"],
    );
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[1, 2], [2, 3], [2, 3], [3, 4]]")),
        &["[graph]", "edge 3 (2, 3) is listed twice"],
    );
}

#[test]
fn disconnected_edge_list() {
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[1, 2], [3, 4]]")),
        &[
            "[graph]",
            "disconnected",
            "agent 3 cannot be reached from agent 1",
        ],
    );
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[]")),
        &["[graph]", "disconnected"],
    );
}

#[test]
fn edge_that_is_not_a_pair() {
    rejected(
        &base_with(GRAPH, &format!("{EDGES}[[1, 2, 3], [3, 4]]")),
        &["[graph].edges", "edge 1 has 3 entries, expected a pair"],
    );
}

#[test]
fn edges_missing_for_kind_edges() {
    rejected(
        &base_with(GRAPH, "kind = \"edges\"\nagents = 4"),
        &["[graph].edges", "missing for kind = \"edges\""],
    );
}

#[test]
fn edges_on_a_named_family() {
    rejected(
        &base_with(GRAPH, "kind = \"ring\"\nagents = 4\nedges = [[1, 2]]"),
        &[
            "[graph].edges",
            "only for kind = \"edges\"",
            "kind is \"ring\"",
        ],
    );
    rejected(
        &base_with(GRAPH, "kind = \"star\"\nagents = 4\nweights = [1.0]"),
        &["only for kind = \"edges\"", "kind is \"star\""],
    );
}

#[test]
fn weights_on_a_named_family_names_weights() {
    let msg = rejected(
        &base_with(GRAPH, "kind = \"star\"\nagents = 4\nweights = [1.0]"),
        &["only for kind = \"edges\""],
    );
    assert!(msg.contains("[graph].weights"), "{msg}");
}

#[test]
fn weights_length_mismatch() {
    rejected(
        &base_with(
            GRAPH,
            &format!("{EDGES}[[1, 2], [2, 3], [3, 4]]\nweights = [1.0, 2.0]"),
        ),
        &["[graph].weights", "has 2 entries but there are 3 edges"],
    );
}

#[test]
fn negative_zero_or_nan_edge_weight() {
    for (w, shown) in [("-2.0", "-2"), ("0.0", "0"), ("nan", "NaN")] {
        rejected(
            &base_with(
                GRAPH,
                &format!("{EDGES}[[1, 2], [2, 3], [3, 4]]\nweights = [1.0, {w}, 1.0]"),
            ),
            &[
                "[graph]",
                &format!("edge 2 (2, 3) has weight {shown}"),
                "finite and > 0",
            ],
        );
    }
}

#[test]
fn common_weight_must_be_positive() {
    for w in ["0.0", "-1.0", "inf"] {
        rejected(
            &base_with(GRAPH, &format!("kind = \"ring\"\nagents = 4\nweight = {w}")),
            &["[graph].weight", "must be > 0"],
        );
    }
}

#[test]
fn cle_on_a_ring() {
    rejected(
        &base_with(
            "t_final = 20.0",
            "t_final = 20.0\nestimators = [\"zoh\", \"cle\"]",
        ),
        &["[simulation].estimators", "cle", "complete"],
    );
}

#[test]
fn cle_is_accepted_on_graphs_that_are_complete() {
    // A ring of 3 and an explicit triangle are complete graphs.
    let text = base_with(GRAPH, "kind = \"ring\"\nagents = 3").replacen(
        REF,
        "reference = [[0.0], [1.0], [2.0]]\nestimators = [\"cle\"]",
        1,
    );
    assert_eq!(parse(&text).unwrap().estimators, vec![EstimatorKind::Cle]);
    let text = base_with(
        GRAPH,
        "kind = \"edges\"\nagents = 3\nedges = [[1, 2], [2, 3], [3, 1]]",
    )
    .replacen(
        REF,
        "reference = [[0.0], [1.0], [2.0]]\nestimators = [\"cle\"]",
        1,
    );
    assert_eq!(parse(&text).unwrap().estimators, vec![EstimatorKind::Cle]);
}

// ───────────────────────────── simulation ─────────────────────────────

#[test]
fn reference_rows_not_n() {
    rejected(
        &base_with(REF, "reference = [[0.0], [1.0], [2.0]]"),
        &[
            "[simulation].reference",
            "has 3 rows",
            "one per agent (N = 4)",
        ],
    );
}

#[test]
fn reference_row_length_not_ny() {
    rejected(
        &base_with(REF, "reference = [[0.0], [1.0], [2.0], [3.0, 1.0]]"),
        &[
            "[simulation].reference",
            "row of agent 4 has 2 values",
            "expected ny = 1",
        ],
    );
}

#[test]
fn reference_not_finite() {
    rejected(
        &base_with(REF, "reference = [[0.0], [1.0], [nan], [3.0]]"),
        &["[simulation].reference", "row 3, entry 1 is not finite"],
    );
}

#[test]
fn initial_state_wrong_width_or_rows() {
    rejected(
        &base_with(
            REF,
            &format!("{REF}\ninitial_state = [[0.0], [0.0], [0.0], [0.0]]"),
        ),
        &[
            "[simulation].initial_state",
            "row of agent 1 has 1 values",
            "expected nx = 2",
        ],
    );
    rejected(
        &base_with(REF, &format!("{REF}\ninitial_state = [[0.0, 0.0]]")),
        &["[simulation].initial_state", "has 1 rows", "N = 4"],
    );
}

#[test]
fn initial_heading_wrong_length_or_not_finite() {
    rejected(
        &base_with(REF, &format!("{REF}\ninitial_heading = [0.0]")),
        &[
            "[simulation].initial_heading",
            "expected 4 finite numbers",
            "got 1",
        ],
    );
    rejected(
        &base_with(
            REF,
            &format!("{REF}\ninitial_heading = [0.0, nan, 0.0, 0.0]"),
        ),
        &["[simulation].initial_heading", "expected 4 finite numbers"],
    );
}

#[test]
fn t_final_must_be_positive() {
    for t in ["0.0", "-1.0", "nan", "inf"] {
        rejected(
            &base_with("t_final = 20.0", &format!("t_final = {t}")),
            &["[simulation].t_final", "must be > 0"],
        );
    }
}

#[test]
fn t_final_with_too_many_steps() {
    rejected(
        &base_with("t_final = 20.0", "t_final = 1e12"),
        &["[simulation].t_final", "more than 1e8 steps"],
    );
}

#[test]
fn reference_change_outside_the_run() {
    for at in ["25.0", "-1.0", "nan"] {
        let text = format!(
            "{BASE}\n[[simulation.reference_change]]\nat = {at}\nreference = [[0.0], [0.0], [0.0], [0.0]]\n"
        );
        rejected(
            &text,
            &[
                "[[simulation.reference_change]] 1",
                "lies outside the run [0, 20]",
            ],
        );
    }
}

#[test]
fn reference_change_with_wrong_rows() {
    let text = format!(
        "{BASE}\n[[simulation.reference_change]]\nat = 1.0\nreference = [[0.0], [0.0], [0.0], [0.0]]\n\
         [[simulation.reference_change]]\nat = 2.0\nreference = [[0.0], [0.0]]\n"
    );
    rejected(
        &text,
        &[
            "[[simulation.reference_change]] 2.reference",
            "has 2 rows",
            "N = 4",
        ],
    );
}

// ───────────────────────────── disturbances ─────────────────────────────

#[test]
fn disturbance_agent_zero() {
    rejected(
        &disturbance("0", "1", "1.0", "1.0", "2.0"),
        &[
            "[[disturbance]] 1.agent",
            "agent 0 does not exist",
            "agents are 1..4",
        ],
    );
}

#[test]
fn disturbance_agent_n_plus_one() {
    rejected(
        &disturbance("5", "1", "1.0", "1.0", "2.0"),
        &["[[disturbance]] 1.agent", "agent 5 does not exist", "1..4"],
    );
}

#[test]
fn disturbance_channel_out_of_range() {
    for c in ["0", "2", "-1"] {
        rejected(
            &disturbance("1", c, "1.0", "1.0", "2.0"),
            &[
                "[[disturbance]] 1.channel",
                &format!("channel {c} does not exist"),
                "w has channels 1..1",
            ],
        );
    }
}

#[test]
fn disturbance_from_after_to() {
    rejected(
        &disturbance("1", "1", "1.0", "3.0", "2.0"),
        &["[[disturbance]] 1.from", "from = 3 is after to = 2"],
    );
}

#[test]
fn disturbance_window_outside_the_run() {
    rejected(
        &disturbance("1", "1", "1.0", "-1.0", "2.0"),
        &[
            "[[disturbance]] 1",
            "window [-1, 2] lies outside the run [0, 20]",
        ],
    );
    rejected(
        &disturbance("1", "1", "1.0", "1.0", "20.5"),
        &[
            "[[disturbance]] 1",
            "window [1, 20.5] lies outside the run [0, 20]",
        ],
    );
    // The boundaries are inside.
    parse(&disturbance("1", "1", "1.0", "0.0", "20.0")).unwrap();
}

#[test]
fn disturbance_not_finite() {
    rejected(
        &disturbance("1", "1", "nan", "1.0", "2.0"),
        &["[[disturbance]] 1", "must be finite"],
    );
}

#[test]
fn second_disturbance_is_numbered() {
    let text = disturbance("1", "1", "1.0", "1.0", "2.0")
        + "\n[[disturbance]]\nagent = 2\nchannel = 1\nvalue = 1.0\nfrom = 1.0\nto = 30.0\n";
    rejected(&text, &["[[disturbance]] 2", "outside the run"]);
}

// ───────────────────────────── design ─────────────────────────────

#[test]
fn sigma_must_be_positive() {
    for s in ["0.0", "-1e-3"] {
        rejected(
            &design(&format!("sigma = {s}")),
            &["[design].sigma", "must be > 0"],
        );
    }
    rejected(
        &design("sigma = nan"),
        &["[design].sigma", "must be finite"],
    );
}

#[test]
fn alpha_z_must_be_inside_the_unit_circle() {
    for a in ["1.0", "1.5", "-1.0"] {
        rejected(
            &design(&format!("alpha_z = {a}")),
            &["[design].alpha_z", "|α_z| < 1"],
        );
    }
}

#[test]
fn beta_z_must_be_non_zero() {
    rejected(&design("beta_z = 0.0"), &["[design].beta_z", "non-zero"]);
}

#[test]
fn decay_rate_must_lie_in_zero_one() {
    for r in ["1.0", "1.5", "0.0", "-0.5"] {
        rejected(
            &design(&format!("decay_rate = {r}")),
            &["[design].decay_rate", "must lie in (0, 1)"],
        );
    }
}

#[test]
fn backoff_must_be_non_negative() {
    rejected(
        &design("backoff = -0.1"),
        &["[design].backoff", "must lie in [0, 100]"],
    );
}

#[test]
fn margin_must_be_non_negative() {
    rejected(
        &design("margin = -1e-9"),
        &["[design].margin", "must be ≥ 0"],
    );
}

// ───────────────────────────── the documentation's examples ─────────────────────────────

/// The complete scenario files (```toml blocks) of docs/scenario.md.
fn doc_examples() -> Vec<String> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/scenario.md");
    let text = std::fs::read_to_string(path).expect("docs/scenario.md");
    let mut out = Vec::new();
    let mut cur: Option<String> = None;
    for line in text.lines() {
        match (&mut cur, line.trim_end()) {
            (None, "```toml") => cur = Some(String::new()),
            (Some(_), "```") => out.push(cur.take().unwrap()),
            (Some(c), l) => {
                c.push_str(l);
                c.push('\n');
            }
            _ => {}
        }
    }
    out
}

#[test]
fn every_toml_example_of_the_docs_parses() {
    let ex = doc_examples();
    assert!(
        ex.len() >= 2,
        "docs/scenario.md has {} toml examples",
        ex.len()
    );
    for (k, e) in ex.iter().enumerate() {
        Scenario::from_toml_str(e, &format!("docs example {}", k + 1))
            .unwrap_or_else(|err| panic!("docs/scenario.md example {}: {err}\n{e}", k + 1));
    }
}

#[test]
fn the_docs_unicycle_as_lpv_is_the_unicycle() {
    let ex = doc_examples();
    let text = ex
        .iter()
        .find(|e| e.contains("name = \"unicycle-as-lpv\""))
        .expect("the unicycle-as-lpv example");
    let s = Scenario::from_toml_str(text, "docs").unwrap();
    let p = Scenario::paper().model;
    assert_eq!(s.model.ts, p.ts);
    assert_eq!(s.model.c_theta, p.c_theta);
    for l in 0..2 {
        let (a, b) = (&s.model.vertices[l], &p.vertices[l]);
        assert!((&a.a - &b.a).abs().max() < 1e-15, "A at vertex {}", l + 1);
        assert!(
            (&a.bu - &b.bu).abs().max() < 1e-15,
            "Bu at vertex {}",
            l + 1
        );
        assert!(
            (&a.bw - &b.bw).abs().max() < 1e-15,
            "Bw at vertex {}",
            l + 1
        );
        assert_eq!(a.cy, b.cy);
    }
    let (h, hp) = (s.model.heading_rate.unwrap(), p.heading_rate.unwrap());
    assert!((h - hp).abs().max() < 1e-15);
}

#[test]
fn the_docs_examples_match_the_tests() {
    // The two-variable example of the docs is TWO_VERTEX (same model, graph, references).
    let ex = doc_examples();
    let text = ex
        .iter()
        .find(|e| e.contains("name = \"two-scheduling-variables\""))
        .expect("the two-variable example");
    let d = Scenario::from_toml_str(text, "docs").unwrap();
    let t = parse(TWO_VERTEX).unwrap();
    assert_eq!(d.model, t.model);
    assert_eq!(d.graph, t.graph);
    assert_eq!(d.sim.references, t.sim.references);
    // The affine ring example equals the annotated vertex one.
    let ring = Scenario::from_toml_str(&ex[0], "docs").unwrap();
    let affine = ex
        .iter()
        .find(|e| e.contains("name = \"ring-lpv-affine\""))
        .expect("the affine example");
    let affine = Scenario::from_toml_str(affine, "docs").unwrap();
    for l in 0..2 {
        let d = (&ring.model.vertices[l].a - &affine.model.vertices[l].a)
            .abs()
            .max();
        assert!(d < 1e-15, "vertex {}: {d}", l + 1);
    }
}

/// Regression: duplicate edges used to be found by scanning adjacency lists,
/// O(N³) for a complete graph (4000 agents: 16 s; 20000: an aborted 6 GB allocation).
#[test]
fn a_large_complete_graph_validates_quickly() {
    let text = with(PAPER_TOML, "agents = 3 ", "agents = 3000 ").replacen(
        "reference = [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]]",
        "",
        1,
    );
    let started = std::time::Instant::now();
    let s = parse(&text).unwrap();
    assert_eq!(s.graph.n(), 3000);
    let secs = started.elapsed().as_secs_f64();
    assert!(secs < 3.0, "validating 3000 agents took {secs:.1} s");
}

// ───────────────────────────── never a panic ─────────────────────────────

/// Replacement tokens for numbers: values out of range, of the wrong type, or
/// special. Integers stay small: a complete graph on N agents costs O(N³) to
/// build (see the report), which a property test should not wait for.
const TOKENS: &[&str] = &[
    "0",
    "1",
    "2",
    "-1",
    "7",
    "64",
    "0.0",
    "-0.0",
    "1.5",
    "-2.5",
    "1e-300",
    "1e300",
    "-1e300",
    "nan",
    "inf",
    "-inf",
    "true",
    "\"x\"",
    "[]",
    "[[]]",
    "[1.0]",
    "[[1.0, 2.0]]",
    "{}",
    "",
    "9223372036854775807",
    "-9223372036854775808",
];

/// Byte spans of the numbers in `text` (an optional '-', digits, '.', 'e').
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut j = i;
            while j < b.len()
                && (b[j].is_ascii_digit()
                    || b[j] == b'.'
                    || b[j] == b'e'
                    || (b[j] == b'-' && b[j - 1] == b'e'))
            {
                j += 1;
            }
            spans.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    spans
}

#[derive(Debug, Clone)]
enum Mutation {
    DeleteLine(prop::sample::Index),
    DuplicateLine(prop::sample::Index),
    ReplaceNumber(prop::sample::Index, &'static str),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<prop::sample::Index>().prop_map(Mutation::DeleteLine),
        any::<prop::sample::Index>().prop_map(Mutation::DuplicateLine),
        (any::<prop::sample::Index>(), prop::sample::select(TOKENS))
            .prop_map(|(i, t)| Mutation::ReplaceNumber(i, t)),
    ]
}

fn apply(text: &str, m: &Mutation) -> String {
    let lines: Vec<&str> = text.lines().collect();
    match m {
        Mutation::DeleteLine(i) => {
            let k = i.index(lines.len());
            let mut v = lines.clone();
            v.remove(k);
            v.join("\n")
        }
        Mutation::DuplicateLine(i) => {
            let k = i.index(lines.len());
            let mut v = lines.clone();
            v.insert(k, lines[k]);
            v.join("\n")
        }
        Mutation::ReplaceNumber(i, tok) => {
            let spans = number_spans(text);
            if spans.is_empty() {
                return text.to_string();
            }
            let (a, b) = spans[i.index(spans.len())];
            format!("{}{}{}", &text[..a], tok, &text[b..])
        }
    }
}

/// The outcome of parsing `text`: Ok, or an `Error::Scenario` that names the file.
fn parses_or_names_the_file(text: &str) -> Result<(), TestCaseError> {
    match Scenario::from_toml_str(text, "fuzz.toml") {
        Ok(_) => Ok(()),
        Err(Error::Scenario(m)) => {
            prop_assert!(
                m.starts_with("fuzz.toml: "),
                "error without file name: {}",
                m
            );
            Ok(())
        }
        Err(e) => Err(TestCaseError::fail(format!(
            "not an Error::Scenario: {e:?}"
        ))),
    }
}

/// 1024 cases per property (`PROPTEST_CASES` overrides); no regression files.
fn fuzz_config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1024);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(fuzz_config())]

    #[test]
    fn never_panics_on_arbitrary_strings(s in any::<String>()) {
        parses_or_names_the_file(&s)?;
    }

    #[test]
    fn never_panics_on_toml_like_strings(s in "(\\[{1,2}(agent|graph|design|simulation|disturbance|agent\\.frame)\\]{1,2}\n|[a-zA-Z_]{1,12} = (-?[0-9]{1,3}(\\.[0-9])?|\"[a-z-]{0,12}\"|\\[\\[?[0-9., -]{0,12}\\]?\\]|nan|inf|true)\n){0,24}") {
        parses_or_names_the_file(&s)?;
    }

    #[test]
    fn never_panics_on_mutations_of_the_paper_scenario(ms in prop::collection::vec(mutation(), 1..5)) {
        let mut text = PAPER_TOML.to_string();
        for m in &ms {
            text = apply(&text, m);
        }
        parses_or_names_the_file(&text)?;
    }

    #[test]
    fn never_panics_on_mutations_of_an_lpv_scenario(ms in prop::collection::vec(mutation(), 1..5)) {
        let mut text = TWO_VERTEX.to_string();
        for m in &ms {
            text = apply(&text, m);
        }
        parses_or_names_the_file(&text)?;
    }
}

#[test]
fn faults_section_is_read_and_checked() {
    let sc = parse(&format!(
        "{BASE}\n[faults]\ndrop = 0.25\ndelay = 2\nseed = 9\n"
    ))
    .unwrap();
    assert_eq!(sc.sim.faults.drop, 0.25);
    assert_eq!(sc.sim.faults.delay, 2);
    assert_eq!(sc.sim.faults.seed, 9);
    assert!(!parse(BASE).unwrap().sim.faults.is_active());
    for (body, needle) in [
        ("drop = 1.0", "[faults]"),
        ("drop = -0.5", "probability"),
        ("delay = -1", "delay"),
        ("loss = 0.1", "unknown field"),
        ("drop = \"high\"", "drop"),
    ] {
        let e = parse(&format!("{BASE}\n[faults]\n{body}\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{body}: {e}");
        assert!(e.contains("bad.toml"), "{body}: {e}");
    }
}

/// Extreme numbers in an error are in scientific notation, never as the
/// hundreds of digits `{}` prints for 1e300 or 1e−300.
#[test]
fn extreme_numbers_in_errors_are_short() {
    for (to, key, shown) in [
        ("t_final = 1e300", "[simulation].t_final", "1.000e300"),
        ("t_final = -1e300", "[simulation].t_final", "-1.000e300"),
    ] {
        let m = rejected(&base_with("t_final = 20.0", to), &[key, shown]);
        assert!(m.len() < 300, "{} characters: {m}", m.len());
    }
    let m = rejected(
        &base_with("ts = 0.1", "ts = 1e-300"),
        &["[simulation].t_final", "1.000e-300", "1e8 steps"],
    );
    assert!(m.len() < 300, "{} characters: {m}", m.len());
    let m = rejected(
        &base_with("ts = 0.1", "ts = -1e300"),
        &["[agent].ts", "-1.000e300"],
    );
    assert!(m.len() < 300, "{} characters: {m}", m.len());
}

/// Inline per-agent rows are counted against `[graph].agents` before the graph
/// is built: with a graph that cannot be built (a missing edge file) the row
/// count is the error, so a 10^7-agent scenario with three reference rows
/// allocates nothing of size N before it fails.
#[test]
fn inline_row_counts_are_checked_before_the_graph_is_built() {
    let graph = "kind = \"edges\"\nagents = 10000000\nedges_file = \"no-such-edges.csv\"";
    for (line, key, got) in [
        (
            "reference = [[0.0], [1.0], [2.0]]",
            "[simulation].reference",
            "has 3 rows",
        ),
        (
            "initial_state = [[0.0, 0.0]]",
            "[simulation].initial_state",
            "has 1 rows",
        ),
        (
            "initial_heading = [0.0, 1.0]",
            "[simulation].initial_heading",
            "got 2",
        ),
    ] {
        let text = with(&with(BASE, GRAPH, graph), REF, line);
        rejected(&text, &[key, got, "10000000"]);
    }
    let text = format!(
        "{}\n[[simulation.reference_change]]\nat = 1.0\nreference = [[1.0]]\n",
        with(&with(BASE, GRAPH, graph), REF, "")
    );
    rejected(
        &text,
        &["[[simulation.reference_change]] 1.reference", "has 1 rows"],
    );
    // Without the wrong rows the graph is built, and its error is the one given.
    match parse(&with(&with(BASE, GRAPH, graph), REF, "")) {
        Err(Error::Io { path, .. }) => assert!(path.contains("no-such-edges.csv"), "{path}"),
        other => panic!("expected the edge file's error, got {other:?}"),
    }
}

/// `reference_file` and `initial_state_file` rows are counted before the
/// graph is built too, with the message of the inline rows: a wrong count in
/// a 10^7-agent scenario is an error before its graph (here an edge file that
/// does not exist, which would be the error if the graph came first).
#[test]
fn row_files_are_counted_before_the_graph_is_built() {
    let dir = std::env::temp_dir().join(format!("etfc-row-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rows = dir.join("rows.csv");
    std::fs::write(&rows, "x\n0.0\n1.0\n2.0\n").unwrap();
    let graph = "kind = \"edges\"\nagents = 10000000\nedges_file = \"no-such-edges.csv\"";
    for key in ["reference", "initial_state"] {
        let line = format!("{key}_file = \"rows.csv\"");
        let text = with(&with(BASE, GRAPH, graph), REF, &line);
        let p = dir.join(format!("{key}.toml"));
        std::fs::write(&p, &text).unwrap();
        match Scenario::from_file(&p) {
            Err(Error::Scenario(m)) => {
                let want = format!(
                    "[simulation].{key}: has 3 rows, expected one per agent (N = 10000000)"
                );
                assert!(m.contains(&want), "{m}");
            }
            other => panic!("expected the row count of {key}_file, got {other:?}"),
        }
    }
    // A right count: the graph is built next, and its error is the one given.
    let text = with(
        &with(BASE, GRAPH, graph),
        REF,
        "reference_file = \"rows.csv\"",
    )
    .replace("agents = 10000000", "agents = 3");
    let p = dir.join("three.toml");
    std::fs::write(&p, text).unwrap();
    match Scenario::from_file(&p) {
        Err(Error::Io { path, .. }) => assert!(path.contains("no-such-edges.csv"), "{path}"),
        other => panic!("expected the edge file's error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Long inline per-agent arrays are read by the scan before the TOML parse
/// (docs/scenario.md, "Size limits"): the scenario is the same, to the bit,
/// as when `toml` parses them (here forced by a form the scan leaves alone:
/// dotted keys at the top level), for every number form TOML has.
#[test]
fn scanned_rows_are_the_rows_toml_parses() {
    let refs = "[[1.5], [-0.25e-3], [+1_000], [0x1F]]";
    let x0 = "[[-0.0, 5e300], [1e-320, 0o17], [7, -8], [9.0, 0b101]]";
    let heading = "[0.5, 1, 2e-3, -3]";
    let head = BASE.split("[graph]").next().unwrap();
    let scanned = format!(
        "{head}[graph]\n{GRAPH}\n[simulation]\n# rows\nreference = [\n  {}, # c\n]\n\
         initial_state = {x0}\ninitial_heading = {heading}\n",
        &refs[1..refs.len() - 1]
    );
    let parsed = format!(
        "simulation.reference = {refs}\nsimulation.initial_state = {x0}\n\
         simulation.initial_heading = {heading}\n{head}[graph]\n{GRAPH}\n"
    );
    let (a, b) = (parse(&scanned).unwrap(), parse(&parsed).unwrap());
    let bits =
        |rows: &[Vec<f64>]| -> Vec<u64> { rows.iter().flatten().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(&a.sim.references), bits(&b.sim.references));
    assert_eq!(bits(&a.sim.initial_state), bits(&b.sim.initial_state));
    assert_eq!(
        a.sim
            .initial_heading
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>(),
        b.sim
            .initial_heading
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    );
    assert_eq!(a.sim.references[3], vec![31.0]);
    assert_eq!(a.sim.initial_state[1], vec![1e-320, 15.0]);
    // A wrong count in scanned rows has the message of parsed ones.
    let short = |t: &str| {
        parse(&t.replacen(", [0x1F]", "", 1))
            .unwrap_err()
            .to_string()
    };
    let (ea, eb) = (short(&scanned), short(&parsed));
    assert!(
        ea.contains("[simulation].reference: has 3 rows, expected one per agent (N = 4)"),
        "{ea}"
    );
    assert_eq!(ea, eb);
}
