//! `etfc sweep`: the trigger level σ or the message-loss probability, every
//! estimator per point, in parallel over the points.

use super::{
    create_failure, failed, input, load, parse_estimators, read_gains, reported, synth,
    synthesis_preflight, EstimatorArg, EstimatorsArg, Failure, FaultArgs, Io, JsonArg, OutArgs,
    ScenarioArg,
};
use crate::output;
use crate::plots;
use clap::Args;
use etfc::scenario::Scenario;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `etfc sweep`.
#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("axis").required(true).args(["sigma", "loss"])))]
#[command(mut_arg("out", |a| a.help("Write sweep.csv, sweep.json and tradeoff.{png,svg} (σ), or loss.csv, \
    loss.json and loss.{png,svg} (loss) here")))]
pub struct SweepArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// σ values: `a,b,c`, `START:STOP:COUNT` or `START:STOP:COUNTlog`.
    #[arg(long, allow_hyphen_values = true)]
    pub sigma: Option<String>,
    /// Loss probabilities in [0, 1), same syntax as --sigma; the gains are
    /// synthesized once at the scenario's σ, --delay and --fault-seed apply
    /// to every point.
    #[arg(
        long,
        value_name = "LIST",
        conflicts_with = "drop",
        allow_hyphen_values = true
    )]
    pub loss: Option<String>,
    /// With --loss: gains file (docs/method.md §8 JSON) instead of synthesizing.
    #[arg(long, requires = "loss")]
    pub gains: Option<PathBuf>,
    #[command(flatten)]
    pub estimator: EstimatorsArg,
    #[command(flatten)]
    pub out: OutArgs,
    #[command(flatten)]
    pub json: JsonArg,
    #[command(flatten)]
    pub faults: FaultArgs,
}

impl SweepArgs {
    /// Runs `etfc sweep`.
    pub fn run(self) -> Result<(), Failure> {
        let SweepArgs {
            scenario,
            sigma,
            loss,
            gains,
            estimator,
            out: OutArgs { out, force },
            json: JsonArg { json },
            faults,
        } = self;
        // clap enforces these too; the messages here cover any other caller.
        if loss.is_some() && faults.drop.is_some() {
            return Err(input(
                "--drop and --loss both set the loss probability: a loss sweep takes it \
                 from --loss",
            ));
        }
        if gains.is_some() && loss.is_none() {
            return Err(input(
                "--gains needs --loss: a σ sweep synthesizes the gains for every σ",
            ));
        }
        let mut sc = load(scenario.path())?;
        super::apply_faults(&mut sc, &faults)?;
        let estimator = &estimator.estimator;
        match (sigma, loss) {
            (Some(sigma), None) => cmd_sweep(sc, &sigma, estimator, out, force, json),
            (None, Some(loss)) => {
                let io = Io {
                    out,
                    force,
                    json,
                    mcap: None,
                    live: None,
                    gif: None,
                    allow_uncovered: false,
                    record: Default::default(),
                };
                cmd_loss_sweep(sc, &loss, gains.as_deref(), estimator, io)
            }
            _ => Err(input(
                "give exactly one of --sigma (a σ sweep) and --loss (a loss sweep)",
            )),
        }
    }
}

/// Size: about 110 lines: argument checks, the sweep, its table, figure and files, in the order
/// they happen.
fn cmd_sweep(
    sc: Scenario,
    spec: &str,
    estimator: &[EstimatorArg],
    out: Option<PathBuf>,
    force: bool,
    json: bool,
) -> Result<(), Failure> {
    let sigmas = etfc::sweep::parse_sigmas(spec).map_err(input)?;
    let estimators = parse_estimators(estimator, &sc)?;
    synthesis_preflight(&sc)?;
    check_sweep_out(out.as_deref(), "sweep", plots::SweepAxis::SIGMA, force)?;
    let started = Instant::now();
    let bar = output::count_bar("sweep", sigmas.len());
    let points = etfc::sweep::sweep(&sc, &sigmas, &estimators, &|| {
        if let Some(b) = &bar {
            b.inc(1)
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mut csv = String::from("sigma,status,gamma");
    for e in &estimators {
        csv.push_str(&format!(",{0}_mean_eta,{0}_events,{0}_rate", e.name()));
    }
    csv.push('\n');
    for p in &points {
        csv.push_str(&format!(
            "{},{},{}",
            p.sigma,
            p.status,
            p.gamma.map_or(String::new(), |g| g.to_string())
        ));
        for e in &estimators {
            match p.results.iter().find(|m| m.estimator == *e) {
                Some(m) => csv.push_str(&format!(",{},{},{}", m.mean_eta, m.events, m.rate)),
                None => csv.push_str(",,,"),
            }
        }
        csv.push('\n');
    }
    let summary = json!({
        "scenario": sc.name,
        "estimators": estimators.iter().map(|e| e.name()).collect::<Vec<_>>(),
        "points": points,
        "total_seconds": started.elapsed().as_secs_f64(),
    });
    let mut written = Vec::new();
    if let Some(dir) = &out {
        written = write_sweep_files(dir, "sweep", &csv, &summary, force)?;
        let pts: Vec<plots::SweepPoint> = points
            .iter()
            .flat_map(|p| {
                estimators.iter().map(move |e| {
                    let m = p.results.iter().find(|m| m.estimator == *e);
                    plots::SweepPoint {
                        x: p.sigma,
                        estimator: *e,
                        events: m.map(|m| m.events),
                        mean_eta: m.map(|m| m.mean_eta),
                        failed: match m {
                            Some(_) => None,
                            None => Some(plots::failure_kind(p.status)),
                        },
                    }
                })
            })
            .collect();
        written.extend(
            plots::write_sweep_figure(dir, &pts, plots::SweepAxis::SIGMA)
                .map_err(|e| failed(format!("figure: {e:#}")))?,
        );
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&summary).expect("json"));
    } else {
        print!("{:>10} {:>12} {:>10}", "σ", "status", "γ");
        for e in &estimators {
            print!(
                " {:>9} {:>8}",
                format!("{} ‖η‖", e.name().to_uppercase()),
                "events"
            );
        }
        println!();
        for p in &points {
            print!(
                "{:>10.3e} {:>12} {:>10}",
                p.sigma,
                p.status,
                p.gamma.map_or("—".into(), |g| format!("{g:.5}"))
            );
            for e in &estimators {
                match p.results.iter().find(|m| m.estimator == *e) {
                    Some(m) => print!(" {:>9.4} {:>8}", m.mean_eta, m.events),
                    None => print!(" {:>9} {:>8}", "—", "—"),
                }
            }
            println!();
        }
        for p in written {
            println!("written {}", p.display());
        }
        println!("total {:.1} ms", started.elapsed().as_secs_f64() * 1e3);
    }
    every_point_failed(points.iter().map(|p| p.results.is_empty()), "σ")
}

/// A sweep in which no point produced a result has failed (exit 1), though
/// its table and files are written.
fn every_point_failed(
    mut failed_points: impl Iterator<Item = bool>,
    axis: &str,
) -> Result<(), Failure> {
    if failed_points.all(|f| f) {
        return Err(reported(failed(format!(
            "every {axis} point of the sweep failed (see the status column); nothing was \
             simulated"
        ))));
    }
    Ok(())
}

/// Checks `--out` of a sweep up front: a directory (or nothing yet) without
/// `{stem}.csv`, `{stem}.json` and the figure, unless `force`.
fn check_sweep_out(
    out: Option<&Path>,
    stem: &str,
    axis: plots::SweepAxis,
    force: bool,
) -> Result<(), Failure> {
    let Some(dir) = out else {
        return Ok(());
    };
    if dir.exists() && !dir.is_dir() {
        return Err(input(format!(
            "--out {}: exists and is not a directory",
            dir.display()
        )));
    }
    let names = [
        format!("{stem}.csv"),
        format!("{stem}.json"),
        format!("{}.png", axis.stem),
        format!("{}.svg", axis.stem),
    ];
    output::ensure_writable(dir, &names, force).map_err(input)
}

/// Writes `{stem}.csv` and `{stem}.json` of a sweep into `dir`; returns the paths.
fn write_sweep_files(
    dir: &Path,
    stem: &str,
    csv: &str,
    summary: &serde_json::Value,
    force: bool,
) -> Result<Vec<PathBuf>, Failure> {
    use std::io::Write;
    let mut written = Vec::new();
    for (name, text) in [
        (format!("{stem}.csv"), csv.to_string()),
        (
            format!("{stem}.json"),
            serde_json::to_string_pretty(summary).expect("json"),
        ),
    ] {
        let p = dir.join(name);
        let mut f = output::create(&p, force).map_err(create_failure)?;
        f.write_all(text.as_bytes())
            .and_then(|_| f.flush())
            .map_err(|e| failed(format!("writing {}: {e}", p.display())))?;
        written.push(p);
    }
    Ok(written)
}

/// A loss probability for the table: 4 decimals, scientific below 1e-3.
fn fmt_probability(p: f64) -> String {
    if p != 0.0 && p.abs() < 1e-3 {
        format!("{p:.2e}")
    } else {
        format!("{p:.4}")
    }
}

/// `etfc sweep --loss`: one set of gains (synthesized at the scenario's σ, or
/// `--gains`), then every estimator at every loss probability, with the
/// scenario's (or `--delay`/`--fault-seed`'s) delay and seed.
///
/// Size: about 150 lines: argument checks, the sweep, its table, figure and files, in the order
/// they happen (as in `cmd_sweep`).
fn cmd_loss_sweep(
    sc: Scenario,
    spec: &str,
    gains_file: Option<&Path>,
    estimator: &[EstimatorArg],
    io: Io,
) -> Result<(), Failure> {
    let Io {
        out, force, json, ..
    } = io;
    let drops = etfc::sweep::parse_probabilities(spec).map_err(input)?;
    let estimators = parse_estimators(estimator, &sc)?;
    check_sweep_out(out.as_deref(), "loss", plots::SweepAxis::LOSS, force)?;
    let started = Instant::now();
    let gains = match gains_file {
        Some(p) => {
            let given = read_gains(p, &sc)?;
            let report = given
                .recheck(&sc)
                .map_err(|e| input(format!("{}: {e}", p.display())))?;
            for f in report.failures.iter().chain(&report.warnings) {
                eprintln!("warning: gains from {}: {f}", p.display());
            }
            given.gains
        }
        None => synth(&sc, json)?.gains,
    };
    let bar = output::count_bar("loss", drops.len());
    let points = etfc::sweep::loss_sweep(&sc, &gains, &drops, &estimators, &|| {
        if let Some(b) = &bar {
            b.inc(1)
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let faults = sc.sim.faults;
    let mut csv = String::from("drop,status");
    for e in &estimators {
        csv.push_str(&format!(
            ",{0}_mean_eta,{0}_events,{0}_rate,{0}_l2_ratio",
            e.name()
        ));
    }
    csv.push('\n');
    for p in &points {
        csv.push_str(&format!("{},{}", p.drop, p.status));
        for e in &estimators {
            match p.result(*e) {
                Some(m) => csv.push_str(&format!(
                    ",{},{},{},{}",
                    m.mean_eta, m.events, m.rate, m.l2_ratio
                )),
                None => csv.push_str(",,,,"),
            }
        }
        csv.push('\n');
    }
    let summary = json!({
        "scenario": sc.name,
        "estimators": estimators.iter().map(|e| e.name()).collect::<Vec<_>>(),
        "sigma": sc.design.sigma,
        "gamma": gains.gamma,
        "gains_file": gains_file.map(|p| p.display().to_string()),
        "delay": faults.delay,
        "fault_seed": faults.seed,
        "points": points,
        "total_seconds": started.elapsed().as_secs_f64(),
    });
    let mut written = Vec::new();
    if let Some(dir) = &out {
        written = write_sweep_files(dir, "loss", &csv, &summary, force)?;
        let pts: Vec<plots::SweepPoint> = points
            .iter()
            .flat_map(|p| {
                estimators.iter().map(move |e| {
                    let m = p.result(*e);
                    plots::SweepPoint {
                        x: p.drop,
                        estimator: *e,
                        events: m.map(|m| m.events),
                        mean_eta: m.map(|m| m.mean_eta),
                        failed: match m {
                            Some(_) => None,
                            None => Some(plots::failure_kind(
                                p.failure(*e).map_or(p.status, |f| f.status),
                            )),
                        },
                    }
                })
            })
            .collect();
        written.extend(
            plots::write_sweep_figure(dir, &pts, plots::SweepAxis::LOSS)
                .map_err(|e| failed(format!("figure: {e:#}")))?,
        );
    }
    let all_failed = every_point_failed(points.iter().map(|p| p.results.is_empty()), "loss");
    if json {
        println!("{}", serde_json::to_string_pretty(&summary).expect("json"));
        return all_failed;
    }
    let source = match gains_file {
        Some(p) => format!("gains from {}", p.display()),
        None => format!("gains synthesized at σ = {}", sc.design.sigma),
    };
    println!(
        "loss sweep of {}: {source} (γ = {:.5}); messages delayed {} steps, fault seed {}",
        sc.name, gains.gamma, faults.delay, faults.seed
    );
    println!(
        "{:>8} {:<9} {:>8} {:>10} {:>8} {:>8} {:>9}",
        "loss", "estimator", "status", "mean ‖η‖₂", "events", "rate", "‖z‖/‖f‖"
    );
    for p in &points {
        for e in &estimators {
            let name = e.name().to_uppercase();
            let loss = fmt_probability(p.drop);
            match (p.result(*e), p.failure(*e)) {
                (Some(m), _) => println!(
                    "{loss:>8} {name:<9} {:>8} {:>10.4} {:>8} {:>8.4} {:>9.4}",
                    "ok", m.mean_eta, m.events, m.rate, m.l2_ratio
                ),
                (None, f) => {
                    let status = f.map_or("—", |f| f.status.name());
                    println!(
                        "{loss:>8} {name:<9} {status:>8} {:>10} {:>8} {:>8} {:>9}",
                        "—", "—", "—", "—"
                    );
                }
            }
        }
    }
    for p in &points {
        for f in &p.failures {
            eprintln!(
                "note: loss {}, {}: {}",
                fmt_probability(p.drop),
                f.estimator.name(),
                f.message
            );
        }
    }
    for p in written {
        println!("written {}", p.display());
    }
    println!("total {:.1} ms", started.elapsed().as_secs_f64() * 1e3);
    all_failed
}
