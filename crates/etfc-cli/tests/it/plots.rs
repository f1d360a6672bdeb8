//! Which agents `etfc simulate --out` draws when the run has more than the
//! figures hold (`plots::MAX_AGENTS` = 12): agents spread over the formation,
//! not the first twelve.

use crate::common::*;
use std::collections::BTreeSet;

/// The agent numbers of the legend entries `agent K` of an SVG figure.
fn legend_agents(svg: &str) -> BTreeSet<usize> {
    svg.match_indices("agent ")
        .filter_map(|(i, m)| {
            let digits: String = svg[i + m.len()..]
                .chars()
                .take_while(|c| c.is_ascii_digit())
                .collect();
            digits.parse().ok()
        })
        .collect()
}

#[test]
fn simulate_draws_agents_spread_over_the_formation() {
    let tmp = Tmp::new("spread");
    let out = tmp.path("out");
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/regular-64.toml"
    );
    let o = run(["simulate", scenario, "--out", s(&out)]);
    assert_code(&o, 0);
    let svg = std::fs::read_to_string(out.join("spatial.svg")).expect("spatial.svg");
    let drawn = legend_agents(&svg);
    assert_eq!(drawn.len(), 12, "twelve agents drawn: {drawn:?}");
    // The 64 references lie on a circle: farthest-point sampling from agent 1
    // takes its antipode, agent 33, next; the first twelve agents are one arc.
    assert!(drawn.contains(&1) && drawn.contains(&33), "{drawn:?}");
    assert_ne!(drawn, (1..=12).collect::<BTreeSet<_>>());
    assert!(drawn.iter().all(|a| (1..=64).contains(a)), "{drawn:?}");
    // The caption names them and says how many of how many.
    assert!(svg.contains("(12 of 64)"), "caption");
    assert!(!svg.contains("agents 1–12"), "caption");
}
