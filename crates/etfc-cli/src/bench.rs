//! `etfc bench`: wall-clock timings of the kernels on this machine.
//!
//! Synthesis of the paper scenario (median of 7; min-gamma and feasibility,
//! which go through Clarabel, median of 5 each), the whole `paper` pipeline
//! without figures (median of 5), and one 1001-step simulation per estimator at
//! N = 3, 100, 1,000, 10,000 on a sparse family (random 6-regular, normalized;
//! the ring for N = 3) and on the complete graph with weights 3/N (λ = 3: the
//! paper's LMI, so the paper's gains are certified for every N). Each row
//! reports agent-steps/s, the arithmetic floor ([`floor_flop`]) and the
//! fraction of it achieved, and from N = 1024 on the parallel efficiency
//! (the same run on one thread). `--million` adds the N = 10^6 rows,
//! `--compare OLD.json` the speed-ups against a saved `--json` run.

use crate::commands::Failure;
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::scenario::Scenario;
use etfc::simulation::{simulate, SimConfig};
use etfc::synthesis::{synthesize, Design, Objective};
use serde_json::json;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn io_fail(message: String) -> Failure {
    Failure::failed(message)
}

fn input_fail(message: String) -> Failure {
    Failure::input(message)
}

fn fail(e: etfc::Error) -> Failure {
    Failure::from(e)
}

/// Arithmetic floor of one agent-step, in flop (a multiply-add counts 2):
/// what any implementation of the same semantics computes per agent and step,
/// for a model with `nx` states, `nu` inputs, `ny` outputs, `nt` scheduling
/// parameters and `ns` vertices, on a graph of mean degree `degree` (`None`:
/// the complete graph with one weight, an `O(1)` Laplacian row).
///
/// Per agent-step: θ = C_θx and y = C_y x (`2·nx·(nt + ny)`), the rotation to
/// the world frame (`4·ny`); three Laplacian rows of width `ny` (`r − p̃`,
/// `r − p`, `z̃`: `3·2·ny·(d + 1)`, or `3·4·ny` on the complete graph); the
/// trigger test (`4·ny`); the controller `u = Σ_l α_l (F_x^l x + F_ζ^l ζ)`
/// (`ns·2·nu·(nx + ny) + 2·ns·nu`); the plant `Σ_l α_l A_l x + B_u u`
/// (`ns·2·nx² + 2·ns·nx + 2·nx·nu`) and the `ζ, z̃, φ` updates (`4·ny + 2·nx`).
/// The OLE and CLE repeat measurement, controller and plant for the prediction.
/// Sines, cosines, comparisons and memory traffic are not counted. The
/// unicycle (4, 2, 2, 1, 2) on a 6-regular graph: ZOH 292, OLE 492 flop.
pub fn floor_flop(
    (nx, nu, ny, nt, ns): (usize, usize, usize, usize, usize),
    degree: Option<f64>,
    estimator: EstimatorKind,
) -> f64 {
    let (nx, nu, ny, nt, ns) = (nx as f64, nu as f64, ny as f64, nt as f64, ns as f64);
    let measure = 2.0 * nx * (nt + ny) + 4.0 * ny;
    let laplacian = match degree {
        Some(d) => 3.0 * 2.0 * ny * (d + 1.0),
        None => 3.0 * 4.0 * ny,
    };
    let trigger = 4.0 * ny;
    let controller = ns * 2.0 * nu * (nx + ny) + 2.0 * ns * nu;
    let plant = ns * 2.0 * nx * nx + 2.0 * ns * nx + 2.0 * nx * nu + 4.0 * ny + 2.0 * nx;
    let own = measure + laplacian + trigger + controller + plant;
    match estimator {
        EstimatorKind::Zoh => own,
        EstimatorKind::Ole | EstimatorKind::Cle => own + measure + controller + plant,
        // An estimator the library added later has no floor written here:
        // not a number (`null` in the JSON), never a guess.
        _ => f64::NAN,
    }
}

/// The flop rate per core behind "fraction of the floor": two scalar
/// double-precision multiply-adds per cycle at 2.5 GHz.
pub const FLOOR_FLOPS_PER_CORE: f64 = 10e9;

/// What `etfc bench` runs.
pub struct Options {
    /// Only N = 3 and 100.
    pub quick: bool,
    /// JSON on stdout.
    pub json: bool,
    /// A saved `etfc bench --json` to print ratios against.
    pub compare: Option<std::path::PathBuf>,
    /// Also the million-agent rows (scenarios/regular-1000000.toml's graph).
    pub million: bool,
}

/// Peak resident memory of this process so far (Linux `VmHWM`), bytes.
fn peak_rss() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// One simulation row: times on the global pool and, when `efficiency`, on
/// one thread (parallel efficiency `T1 / (p·Tp)`).
#[allow(clippy::too_many_arguments)]
fn sim_row(
    sc: &Scenario,
    graph: &Graph,
    name: &str,
    gains: &etfc::gains::Gains,
    cfg: &SimConfig,
    e: EstimatorKind,
    efficiency: bool,
) -> Result<serde_json::Value, Failure> {
    let n = graph.n();
    let lp = sc.design.loop_parameters();
    let m = simulate(&sc.model, graph, gains, cfg, &lp, e, &mut ()).map_err(fail)?;
    let agent_steps = (n * m.steps) as f64;
    let model = &sc.model;
    let degree = (!graph.is_complete()).then(|| 2.0 * graph.n_edges() as f64 / n as f64);
    let flop = floor_flop(
        (
            model.nx(),
            model.nu(),
            model.ny(),
            model.ntheta(),
            model.n_vertices(),
        ),
        degree,
        e,
    );
    let threads = rayon::current_num_threads();
    let floor_seconds = flop * agent_steps / (threads as f64 * FLOOR_FLOPS_PER_CORE);
    let mut row = json!({
        "graph": name,
        "n": n,
        "estimator": e.name(),
        "steps": m.steps,
        "seconds": m.wall_seconds,
        "agent_steps_per_second": agent_steps / m.wall_seconds,
        "events": m.events,
        "mean_eta": m.mean_eta,
        "threads": threads,
        "floor_flop_per_agent_step": flop,
        "gflops": flop * agent_steps / m.wall_seconds / 1e9,
        "fraction_of_floor": floor_seconds / m.wall_seconds,
    });
    if efficiency && threads > 1 {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map_err(|e| io_fail(format!("a one-thread pool: {e}")))?;
        let one = pool.install(|| simulate(&sc.model, graph, gains, cfg, &lp, e, &mut ()));
        let one = one.map_err(fail)?;
        if one.events != m.events || one.mean_eta.to_bits() != m.mean_eta.to_bits() {
            return Err(io_fail(format!(
                "bench: {name} N = {n} {}: one thread gave different results",
                e.name()
            )));
        }
        row["seconds_one_thread"] = json!(one.wall_seconds);
        row["parallel_efficiency"] = json!(one.wall_seconds / (threads as f64 * m.wall_seconds));
    }
    Ok(row)
}

/// References on a circle of radius 0.5 and the paper's disturbance pulse.
fn bench_config(sc: &Scenario, n: usize) -> SimConfig {
    let mut cfg = SimConfig::new(n, &sc.model, 10.0);
    for (i, r) in cfg.references.iter_mut().enumerate() {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        r[0] = 0.5 * a.cos();
        r[1] = 0.5 * a.sin();
    }
    cfg.disturbances = sc.sim.disturbances.clone();
    cfg
}

/// The million-agent rows: graph build, λ2/λN by Lanczos, synthesis, ZOH and
/// OLE for 1001 steps, the peak RSS and bytes per agent, and the time ratio
/// to the N = 10,000 rows of the same run.
fn million(sc: &Scenario, rows: &[serde_json::Value]) -> Result<serde_json::Value, Failure> {
    let n = 1_000_000;
    let t0 = Instant::now();
    let graph = Graph::random_regular(n, 6, 1).map_err(fail)?.normalized();
    let build = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let (l2, ln) = graph.lambda2_lambda_n().map_err(fail)?;
    let eig = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let gains = synthesize(&sc.model, &graph, &sc.design)
        .map_err(fail)?
        .gains;
    let synth = t0.elapsed().as_secs_f64();
    let rss_graph = peak_rss();
    let cfg = bench_config(sc, n);
    let mut sims = Vec::new();
    for e in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        let mut r = sim_row(
            sc,
            &graph,
            "random-6-regular-normalized",
            &gains,
            &cfg,
            e,
            false,
        )?;
        let base = rows
            .iter()
            .find(|x| x["n"] == 10_000 && x["estimator"] == e.name() && x["graph"] == r["graph"]);
        if let Some(b) = base.and_then(|b| b["seconds"].as_f64()) {
            r["ratio_to_n10000"] = json!(r["seconds"].as_f64().unwrap_or(0.0) / b);
        }
        sims.push(r);
    }
    let rss = peak_rss();
    Ok(json!({
        "n": n,
        "graph_build_seconds": build,
        "lambda_seconds": eig,
        "lambda2": l2,
        "lambda_n": ln,
        "synthesis_seconds": synth,
        "peak_rss_bytes_after_graph": rss_graph,
        "peak_rss_bytes": rss,
        "peak_rss_bytes_per_agent": rss.map(|b| b / n as f64),
        "simulate": sims,
    }))
}

/// Runs the benchmark and prints a table or JSON.
///
/// Size: about 105 lines: the `--compare` file, then one block per measured job
/// in the order of the JSON document (synthesis, the paper pipeline, the
/// simulations per graph family and N, `--million`), then the output.
pub fn run(opts: &Options) -> Result<(), Failure> {
    let old = match &opts.compare {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| input_fail(format!("--compare {}: {e}", p.display())))?;
            let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
                input_fail(format!(
                    "--compare {}: not the JSON of `etfc bench --json`: {e}",
                    p.display()
                ))
            })?;
            if !v["simulate"].is_array() {
                return Err(input_fail(format!(
                    "--compare {}: no \"simulate\" rows; give the output of `etfc bench --json`",
                    p.display()
                )));
            }
            Some(v)
        }
        None => None,
    };
    let sc = Scenario::paper();
    let mut synth_t = Vec::new();
    let mut clarabel_t = Vec::new();
    for _ in 0..7 {
        let s = synthesize(&sc.model, &sc.graph, &sc.design).map_err(fail)?;
        synth_t.push(s.solve_seconds);
        clarabel_t.push(s.solver.seconds);
    }
    // The other objectives of the paper scenario: min-gamma and feasibility
    // go through Clarabel (its KKT factorization is their cost).
    let mut objective_t = serde_json::Map::new();
    for obj in [Objective::MinGamma, Objective::Feasibility] {
        let d = Design {
            objective: obj,
            ..sc.design.clone()
        };
        let mut t = Vec::new();
        for _ in 0..5 {
            let t0 = Instant::now();
            synthesize(&sc.model, &sc.graph, &d).map_err(fail)?;
            t.push(t0.elapsed().as_secs_f64());
        }
        objective_t.insert(
            format!("synthesis_{}_seconds", obj.name().replace('-', "_")),
            json!(median(t)),
        );
    }
    let (sweep_t, sweep_cold_t) = sweep_rows(&sc)?;
    let gains = synthesize(&sc.model, &sc.graph, &sc.design)
        .map_err(fail)?
        .gains;
    let mut paper_t = Vec::new();
    let lp = sc.design.loop_parameters();
    for _ in 0..5 {
        let t0 = Instant::now();
        let s = synthesize(&sc.model, &sc.graph, &sc.design).map_err(fail)?;
        for &e in &sc.estimators {
            simulate(&sc.model, &sc.graph, &s.gains, &sc.sim, &lp, e, &mut ()).map_err(fail)?;
        }
        paper_t.push(t0.elapsed().as_secs_f64());
    }
    let sizes: &[usize] = if opts.quick {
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
            let cfg = bench_config(&sc, n);
            let ests: Vec<EstimatorKind> = if graph.is_complete() {
                EstimatorKind::ALL.to_vec()
            } else {
                vec![EstimatorKind::Zoh, EstimatorKind::Ole]
            };
            for e in ests {
                let eff = n >= etfc::simulation::PARALLEL_MIN_AGENTS;
                rows.push(sim_row(&sc, &graph, name, &g, &cfg, e, eff)?);
            }
        }
    }
    let mut out = json!({
        "synthesis_seconds": median(synth_t),
        "synthesis_clarabel_seconds": median(clarabel_t),
        "synthesis_min_gamma_seconds": objective_t["synthesis_min_gamma_seconds"],
        "synthesis_feasibility_seconds": objective_t["synthesis_feasibility_seconds"],
        "synthesis_sweep_seconds": sweep_t,
        "synthesis_sweep_cold_seconds": sweep_cold_t,
        "paper_seconds": median(paper_t),
        "threads": rayon::current_num_threads(),
        "simulate": rows,
    });
    if opts.million {
        out["million"] = million(&sc, out["simulate"].as_array().expect("rows"))?;
    }
    if let Some(old) = &old {
        out["compare"] = compare(old, &out);
    }
    if opts.json {
        println!("{}", serde_json::to_string_pretty(&out).expect("json"));
        return Ok(());
    }
    print_table(&out);
    Ok(())
}

/// The σ grid of the sweep rows (`etfc sweep --sigma` syntax).
const SWEEP_SIGMAS: &str = "1e-4:1e-1:7log";

/// The sweep rows, medians of 3 wall times: the paper's synthesis over
/// [`SWEEP_SIGMAS`] by [`etfc::sweep::sweep`] without estimators (chains of
/// neighbouring σ, warm-started), and the same σ values synthesized cold, in
/// parallel over the points as well.
fn sweep_rows(sc: &Scenario) -> Result<(f64, f64), Failure> {
    use rayon::prelude::*;
    let sigmas = etfc::sweep::parse_sigmas(SWEEP_SIGMAS).map_err(input_fail)?;
    let (mut warm, mut cold) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        let t0 = Instant::now();
        let pts = etfc::sweep::sweep(sc, &sigmas, &[], &|| {});
        warm.push(t0.elapsed().as_secs_f64());
        if let Some(p) = pts.iter().find(|p| !p.status.ran()) {
            return Err(fail(etfc::Error::Computation(format!(
                "sweep row at σ = {}: {}",
                p.sigma,
                p.message.as_deref().unwrap_or("failed")
            ))));
        }
        let t0 = Instant::now();
        sigmas
            .par_iter()
            .map(|&sigma| {
                let d = Design {
                    sigma,
                    ..sc.design.clone()
                };
                synthesize(&sc.model, &sc.graph, &d).map(|_| ())
            })
            .collect::<Result<Vec<()>, _>>()
            .map_err(fail)?;
        cold.push(t0.elapsed().as_secs_f64());
    }
    Ok((median(warm), median(cold)))
}

/// Speed-ups `old / new` of the matching rows (graph, N, estimator) and of
/// synthesis and the paper pipeline.
fn compare(old: &serde_json::Value, new: &serde_json::Value) -> serde_json::Value {
    let ratio = |key: &str| match (old[key].as_f64(), new[key].as_f64()) {
        (Some(a), Some(b)) if b > 0.0 => json!(a / b),
        _ => serde_json::Value::Null,
    };
    let mut rows = Vec::new();
    for r in new["simulate"].as_array().into_iter().flatten() {
        let o = old["simulate"].as_array().into_iter().flatten().find(|o| {
            o["graph"] == r["graph"] && o["n"] == r["n"] && o["estimator"] == r["estimator"]
        });
        if let Some(o) = o {
            let (a, b) = (o["seconds"].as_f64(), r["seconds"].as_f64());
            if let (Some(a), Some(b)) = (a, b) {
                rows.push(json!({
                    "graph": r["graph"],
                    "n": r["n"],
                    "estimator": r["estimator"],
                    "old_seconds": a,
                    "seconds": b,
                    "speedup": a / b,
                    "same_events": o["events"] == r["events"],
                }));
            }
        }
    }
    json!({
        "synthesis_speedup": ratio("synthesis_seconds"),
        "synthesis_min_gamma_speedup": ratio("synthesis_min_gamma_seconds"),
        "synthesis_feasibility_speedup": ratio("synthesis_feasibility_seconds"),
        "synthesis_sweep_speedup": ratio("synthesis_sweep_seconds"),
        "paper_speedup": ratio("paper_seconds"),
        "simulate": rows,
    })
}

/// The text table of a bench document.
///
/// Size: about 90 lines of printing, one block per row group of the table.
fn print_table(out: &serde_json::Value) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "synthesis (paper, centered): {:.1} ms (Clarabel {:.1} ms), median of 7",
        f(&out["synthesis_seconds"]) * 1e3,
        f(&out["synthesis_clarabel_seconds"]) * 1e3
    );
    println!(
        "synthesis (paper, min-gamma): {:.1} ms; (paper, feasibility): {:.1} ms, medians of 5",
        f(&out["synthesis_min_gamma_seconds"]) * 1e3,
        f(&out["synthesis_feasibility_seconds"]) * 1e3
    );
    println!(
        "synthesis sweep (paper, σ = {SWEEP_SIGMAS}): {:.1} ms, cold point by point {:.1} ms, \
         medians of 3",
        f(&out["synthesis_sweep_seconds"]) * 1e3,
        f(&out["synthesis_sweep_cold_seconds"]) * 1e3
    );
    println!(
        "paper pipeline without figures: {:.1} ms, median of 5",
        f(&out["paper_seconds"]) * 1e3
    );
    println!(
        "{} threads; floor = the flop per agent-step of bench::floor_flop at {} Gflop/s per core",
        out["threads"].as_u64().unwrap_or(0),
        FLOOR_FLOPS_PER_CORE / 1e9
    );
    println!(
        "{:<28} {:>7} {:>4} {:>6} {:>10} {:>14} {:>5} {:>7} {:>6}",
        "graph", "N", "est", "steps", "seconds", "agent-steps/s", "flop", "floor", "eff"
    );
    let print_row = |r: &serde_json::Value| {
        let eff = r["parallel_efficiency"]
            .as_f64()
            .map_or("-".to_string(), |e| format!("{:.0} %", 100.0 * e));
        println!(
            "{:<28} {:>7} {:>4} {:>6} {:>10.4} {:>14.3e} {:>5.0} {:>6.1}% {:>6}",
            r["graph"].as_str().unwrap_or(""),
            r["n"].as_u64().unwrap_or(0),
            r["estimator"].as_str().unwrap_or(""),
            r["steps"].as_u64().unwrap_or(0),
            f(&r["seconds"]),
            f(&r["agent_steps_per_second"]),
            f(&r["floor_flop_per_agent_step"]),
            100.0 * f(&r["fraction_of_floor"]),
            eff
        );
    };
    for r in out["simulate"].as_array().into_iter().flatten() {
        print_row(r);
    }
    let m = &out["million"];
    if m.is_object() {
        println!(
            "\nN = 1,000,000 (random 6-regular, normalized): graph {:.2} s, λ2/λN {:.2} s \
             (λ2 = {:.6}, λN = {:.6}), synthesis {:.2} s",
            f(&m["graph_build_seconds"]),
            f(&m["lambda_seconds"]),
            f(&m["lambda2"]),
            f(&m["lambda_n"]),
            f(&m["synthesis_seconds"])
        );
        for r in m["simulate"].as_array().into_iter().flatten() {
            print_row(r);
            println!("  {:.1}× the N = 10,000 row", f(&r["ratio_to_n10000"]));
        }
        println!(
            "peak RSS {:.0} MiB ({:.0} bytes per agent)",
            f(&m["peak_rss_bytes"]) / (1u64 << 20) as f64,
            f(&m["peak_rss_bytes_per_agent"])
        );
    }
    let c = &out["compare"];
    if c.is_object() {
        println!(
            "\nagainst the saved run (old seconds / new seconds): synthesis {:.2}× (min-gamma \
             {:.2}×, feasibility {:.2}×), paper {:.2}×",
            f(&c["synthesis_speedup"]),
            f(&c["synthesis_min_gamma_speedup"]),
            f(&c["synthesis_feasibility_speedup"]),
            f(&c["paper_speedup"])
        );
        println!(
            "{:<28} {:>7} {:>4} {:>10} {:>10} {:>8} {:>7}",
            "graph", "N", "est", "old [s]", "new [s]", "speedup", "events"
        );
        for r in c["simulate"].as_array().into_iter().flatten() {
            println!(
                "{:<28} {:>7} {:>4} {:>10.4} {:>10.4} {:>7.2}× {:>7}",
                r["graph"].as_str().unwrap_or(""),
                r["n"].as_u64().unwrap_or(0),
                r["estimator"].as_str().unwrap_or(""),
                f(&r["old_seconds"]),
                f(&r["seconds"]),
                f(&r["speedup"]),
                if r["same_events"] == true {
                    "same"
                } else {
                    "differ"
                }
            );
        }
    }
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
    let cfg = bench_config(&sc, n);
    let lp = sc.design.loop_parameters();
    let dir = std::env::temp_dir().join(format!("etfc-bench-recording-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| io_fail(format!("{}: {e}", dir.display())))?;
    let path = dir.join("bench.mcap");
    let mut rows = Vec::new();
    for e in [EstimatorKind::Zoh, EstimatorKind::Ole] {
        let (mut plain, mut rec, mut bytes) = (Vec::new(), Vec::new(), 0u64);
        for _ in 0..3 {
            let m = simulate(&sc.model, &graph, &gains, &cfg, &lp, e, &mut ()).map_err(fail)?;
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
            let mut r = crate::mcap::Recording::create(&path, true, info)
                .map_err(|e| io_fail(e.to_string()))?;
            {
                let mut o = r.observer(e).map_err(io_fail)?;
                simulate(&sc.model, &graph, &gains, &cfg, &lp, e, &mut o).map_err(fail)?;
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
