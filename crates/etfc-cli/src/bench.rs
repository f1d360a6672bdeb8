//! `etfc bench`: wall-clock timings of the kernels on this machine.
//!
//! Synthesis of the paper scenario (median of 7), the whole `paper` pipeline
//! without figures (median of 5), and one 1001-step simulation per estimator at
//! N = 3, 100, 1,000, 10,000 on a sparse family (random 6-regular, normalized;
//! the ring for N = 3) and on the complete graph with weights 3/N (λ = 3: the
//! paper's LMI, so the paper's gains are certified for every N).

use crate::commands::Failure;
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::scenario::Scenario;
use etfc::simulation::{simulate, SimConfig};
use etfc::synthesis::synthesize;
use serde_json::json;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn io_fail(message: String) -> Failure {
    Failure::failed(message)
}

fn fail(e: etfc::Error) -> Failure {
    Failure::from(e)
}

/// Runs the benchmark and prints a table or JSON.
pub fn run(quick: bool, json: bool) -> Result<(), Failure> {
    let sc = Scenario::paper();
    let mut synth_t = Vec::new();
    let mut clarabel_t = Vec::new();
    for _ in 0..7 {
        let s = synthesize(&sc.model, &sc.graph, &sc.design).map_err(fail)?;
        synth_t.push(s.solve_seconds);
        clarabel_t.push(s.solver.seconds);
    }
    let gains = synthesize(&sc.model, &sc.graph, &sc.design)
        .map_err(fail)?
        .gains;
    let mut paper_t = Vec::new();
    for _ in 0..5 {
        let t0 = Instant::now();
        let s = synthesize(&sc.model, &sc.graph, &sc.design).map_err(fail)?;
        for &e in &sc.estimators {
            simulate(&sc.model, &sc.graph, &s.gains, &sc.sim, e, &mut ()).map_err(fail)?;
        }
        paper_t.push(t0.elapsed().as_secs_f64());
    }
    let sizes: &[usize] = if quick {
        &[3, 100]
    } else {
        &[3, 100, 1000, 10_000]
    };
    let mut rows = Vec::new();
    for &n in sizes {
        for family in ["sparse", "complete"] {
            let (graph, name) = if family == "complete" {
                (
                    Graph::complete(n)
                        .and_then(|g| g.scaled(3.0 / n as f64))
                        .map_err(fail)?,
                    "complete-normalized",
                )
            } else if n == 3 {
                (Graph::ring(3).map_err(fail)?, "ring")
            } else {
                (
                    Graph::random_regular(n, 6, 1).map_err(fail)?.normalized(),
                    "random-6-regular-normalized",
                )
            };
            let g = if family == "complete" {
                gains.clone()
            } else {
                match synthesize(&sc.model, &graph, &sc.design) {
                    Ok(s) => s.gains,
                    Err(e) => {
                        eprintln!("bench: {name} N = {n}: {e}");
                        continue;
                    }
                }
            };
            let mut cfg = SimConfig::new(n, &sc.model, 10.0, sc.design.sigma);
            for (i, r) in cfg.references.iter_mut().enumerate() {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                r[0] = 0.5 * a.cos();
                r[1] = 0.5 * a.sin();
            }
            cfg.disturbances = sc.sim.disturbances.clone();
            let ests: Vec<EstimatorKind> = if graph.is_complete() {
                EstimatorKind::ALL.to_vec()
            } else {
                vec![EstimatorKind::Zoh, EstimatorKind::Ole]
            };
            for e in ests {
                let m = simulate(&sc.model, &graph, &g, &cfg, e, &mut ()).map_err(fail)?;
                rows.push(json!({
                    "graph": name,
                    "n": n,
                    "estimator": e.name(),
                    "steps": m.steps,
                    "seconds": m.wall_seconds,
                    "agent_steps_per_second": (n * m.steps) as f64 / m.wall_seconds,
                    "events": m.events,
                    "mean_eta": m.mean_eta,
                }));
            }
        }
    }
    let out = json!({
        "synthesis_seconds": median(synth_t),
        "synthesis_clarabel_seconds": median(clarabel_t),
        "paper_seconds": median(paper_t),
        "simulate": rows,
    });
    if json {
        println!("{}", serde_json::to_string_pretty(&out).expect("json"));
        return Ok(());
    }
    println!(
        "synthesis (paper, centered): {:.1} ms (Clarabel {:.1} ms), median of 7",
        out["synthesis_seconds"].as_f64().unwrap() * 1e3,
        out["synthesis_clarabel_seconds"].as_f64().unwrap() * 1e3
    );
    println!(
        "paper pipeline without figures: {:.1} ms, median of 5",
        out["paper_seconds"].as_f64().unwrap() * 1e3
    );
    println!(
        "{:<28} {:>7} {:>4} {:>6} {:>10} {:>16}",
        "graph", "N", "est", "steps", "seconds", "agent-steps/s"
    );
    for r in out["simulate"].as_array().unwrap() {
        println!(
            "{:<28} {:>7} {:>4} {:>6} {:>10.4} {:>16.3e}",
            r["graph"].as_str().unwrap(),
            r["n"],
            r["estimator"].as_str().unwrap(),
            r["steps"],
            r["seconds"].as_f64().unwrap(),
            r["agent_steps_per_second"].as_f64().unwrap()
        );
    }
    Ok(())
}

/// `etfc bench --recording`: the cost of `--mcap` at N = 10,000 (random
/// 6-regular graph, normalized, references on a circle, 1001 steps): per
/// estimator (ZOH, OLE), the median of 3 simulations without an observer and
/// of 3 with the MCAP recorder writing to a temporary file, and their ratio.
pub fn recording(json: bool) -> Result<(), Failure> {
    let sc = Scenario::paper();
    let n = 10_000;
    let graph = Graph::random_regular(n, 6, 1).map_err(fail)?.normalized();
    let gains = synthesize(&sc.model, &graph, &sc.design)
        .map_err(fail)?
        .gains;
    let mut cfg = SimConfig::new(n, &sc.model, 10.0, sc.design.sigma);
    for (i, r) in cfg.references.iter_mut().enumerate() {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        r[0] = 0.5 * a.cos();
        r[1] = 0.5 * a.sin();
    }
    cfg.disturbances = sc.sim.disturbances.clone();
    let dir = std::env::temp_dir().join(format!("etfc-bench-recording-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| io_fail(format!("{}: {e}", dir.display())))?;
    let path = dir.join("bench.mcap");
    let mut rows = Vec::new();
    for e in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        let (mut plain, mut rec, mut bytes) = (Vec::new(), Vec::new(), 0u64);
        for _ in 0..3 {
            let m = simulate(&sc.model, &graph, &gains, &cfg, e, &mut ()).map_err(fail)?;
            plain.push(m.wall_seconds);
            let t0 = Instant::now();
            let info = crate::mcap::RecordingInfo {
                graph: &graph,
                sim: &cfg,
                ts: sc.model.ts,
                ny: sc.model.ny(),
                name: "bench",
                scenario_text: "",
                synthesis: None,
                metadata: vec![],
            };
            let mut r = crate::mcap::Recording::create(&path, true, info).map_err(io_fail)?;
            {
                let mut o = r.observer(e).map_err(io_fail)?;
                simulate(&sc.model, &graph, &gains, &cfg, e, &mut o).map_err(fail)?;
            }
            r.finish().map_err(io_fail)?;
            rec.push(t0.elapsed().as_secs_f64());
            bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        }
        let (p, r) = (median(plain), median(rec));
        rows.push(json!({
            "estimator": e.name(),
            "n": n,
            "simulate_seconds": p,
            "with_recording_seconds": r,
            "ratio": r / p,
            "file_bytes": bytes,
        }));
    }
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({"recording": rows})).expect("json")
        );
        return Ok(());
    }
    println!("--mcap recording at N = {n} (random 6-regular, 1001 steps), median of 3:");
    println!(
        "{:<4} {:>12} {:>16} {:>7} {:>10}",
        "est", "simulate [s]", "+ recording [s]", "ratio", "file [MB]"
    );
    for r in &rows {
        println!(
            "{:<4} {:>12.3} {:>16.3} {:>7.2} {:>10.1}",
            r["estimator"].as_str().unwrap(),
            r["simulate_seconds"].as_f64().unwrap(),
            r["with_recording_seconds"].as_f64().unwrap(),
            r["ratio"].as_f64().unwrap(),
            r["file_bytes"].as_f64().unwrap() / 1e6
        );
    }
    Ok(())
}
