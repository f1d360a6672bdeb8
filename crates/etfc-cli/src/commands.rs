//! The commands: each reads its inputs, calls the library, and reports.

use crate::output::{self, CsvObserver, PlotRecorder, Progress, Tee};
use crate::plots;
use crate::Command;
use etfc::estimator::EstimatorKind;
use etfc::gains::Gains;
use etfc::metrics::Metrics;
use etfc::scenario::Scenario;
use etfc::simulation::simulate;
use etfc::synthesis::{self, Objective, Synthesis};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A failed command: exit code and message.
#[derive(Debug)]
pub struct Failure {
    /// 1: a computation failed; 2: bad input.
    pub code: u8,
    /// What to print.
    pub message: String,
}

impl From<etfc::Error> for Failure {
    fn from(e: etfc::Error) -> Self {
        Failure {
            code: if e.is_input_error() { 2 } else { 1 },
            message: e.to_string(),
        }
    }
}

fn input(message: impl Into<String>) -> Failure {
    Failure {
        code: 2,
        message: message.into(),
    }
}

fn failed(message: impl Into<String>) -> Failure {
    Failure {
        code: 1,
        message: message.into(),
    }
}

/// Runs one command.
pub fn run(cmd: Command) -> Result<(), Failure> {
    match cmd {
        Command::Synthesize {
            scenario,
            objective,
            out,
            force,
            json,
        } => cmd_synthesize(scenario.as_deref(), objective, out, force, json),
        Command::Simulate {
            scenario,
            gains,
            estimator,
            out,
            mcap,
            gif,
            gif_fps,
            gif_step,
            force,
            json,
            faults,
        } => {
            let mut sc = load(scenario.as_deref())?;
            apply_faults(&mut sc, &faults)?;
            let io = Io {
                out,
                force,
                json,
                gif: gif.then_some((gif_fps, gif_step)),
                mcap: mcap.map(|p| (p, scenario_text(scenario.as_deref()))),
            };
            cmd_simulate(
                sc,
                gains.as_deref(),
                estimator,
                io,
                false,
                &Runner::Simulator,
            )
        }
        Command::Paper {
            out,
            mcap,
            gif,
            gif_fps,
            gif_step,
            force,
            json,
        } => {
            let io = Io {
                out,
                force,
                json,
                gif: gif.then_some((gif_fps, gif_step)),
                mcap: mcap.map(|p| (p, etfc::scenario::PAPER_TOML.to_string())),
            };
            cmd_simulate(Scenario::paper(), None, None, io, true, &Runner::Simulator)
        }
        Command::Check { scenario, json } => cmd_check(scenario.as_deref(), json),
        Command::Sweep {
            scenario,
            sigma,
            loss,
            gains,
            estimator,
            out,
            force,
            json,
            faults,
        } => {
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
            let mut sc = load(scenario.as_deref())?;
            apply_faults(&mut sc, &faults)?;
            match (sigma, loss) {
                (Some(sigma), None) => cmd_sweep(sc, &sigma, estimator, out, force, json),
                (None, Some(loss)) => {
                    let io = Io {
                        out,
                        force,
                        json,
                        mcap: None,
                        gif: None,
                    };
                    cmd_loss_sweep(sc, &loss, gains.as_deref(), estimator, io)
                }
                _ => Err(input(
                    "give exactly one of --sigma (a σ sweep) and --loss (a loss sweep)",
                )),
            }
        }
        #[cfg(feature = "net")]
        Command::Agent {
            scenario,
            gains,
            id,
            estimator,
            listen,
            connect,
            run,
            mode,
            timeout,
            out,
            force,
            supervised,
            faults,
        } => {
            if supervised {
                exit_when_stdin_closes();
            }
            let mut sc = load(scenario.as_deref())?;
            apply_faults(&mut sc, &faults)?;
            cmd_agent(
                sc,
                gains.as_deref(),
                id,
                estimator,
                crate::net::Endpoints {
                    listen,
                    connect,
                    run,
                },
                mode,
                timeout,
                out,
                force,
            )
        }
        #[cfg(feature = "net")]
        Command::Launch {
            scenario,
            gains,
            estimator,
            mode,
            timeout,
            deadline,
            out,
            mcap,
            force,
            json,
            faults,
        } => {
            let mut sc = load(scenario.as_deref())?;
            apply_faults(&mut sc, &faults)?;
            if !(timeout.is_finite() && timeout > 0.0 && deadline.is_finite() && deadline > 0.0) {
                return Err(input("--timeout and --deadline must be positive seconds"));
            }
            let f = sc.sim.faults;
            let mcap = mcap.map(|p| (p, scenario_text(scenario.as_deref())));
            let opts = crate::launch::LaunchOpts {
                scenario,
                mode,
                timeout,
                deadline,
                fault_args: vec![
                    "--drop".into(),
                    f.drop.to_string(),
                    "--delay".into(),
                    f.delay.to_string(),
                    "--fault-seed".into(),
                    f.seed.to_string(),
                ],
            };
            let io = Io {
                out,
                force,
                json,
                mcap,
                gif: None,
            };
            cmd_simulate(
                sc,
                gains.as_deref(),
                estimator,
                io,
                false,
                &Runner::Launch(opts),
            )
        }
        Command::Bench {
            quick,
            recording,
            json,
        } => {
            if recording {
                crate::bench::recording(json)
            } else {
                crate::bench::run(quick, json)
            }
        }
        Command::Verify {
            scenario,
            gains,
            seed,
            runs,
            json,
        } => cmd_verify(scenario.as_deref(), gains.as_deref(), seed, runs, json),
        Command::Scenario { example } => {
            if !example {
                return Err(input(
                    "nothing to do: `etfc scenario --example` prints the annotated example",
                ));
            }
            print!("{}", etfc::scenario::PAPER_TOML);
            Ok(())
        }
    }
}

/// Where results go.
struct Io {
    out: Option<PathBuf>,
    force: bool,
    json: bool,
    /// `--mcap FILE` and the scenario's text (attached to the recording).
    mcap: Option<(PathBuf, String)>,
    /// `--gif`: frames per second and steps per frame.
    gif: Option<(f64, Option<usize>)>,
}

/// The text of the scenario file (the built-in paper scenario without one).
fn scenario_text(path: Option<&Path>) -> String {
    match path {
        Some(p) => std::fs::read_to_string(p).unwrap_or_default(),
        None => etfc::scenario::PAPER_TOML.to_string(),
    }
}

/// Who runs the network: the simulator, or one process per agent.
enum Runner {
    Simulator,
    #[cfg(feature = "net")]
    Launch(crate::launch::LaunchOpts),
}

/// Applies `--drop/--delay/--fault-seed` over the scenario's `[faults]`.
fn apply_faults(sc: &mut Scenario, f: &crate::FaultArgs) -> Result<(), Failure> {
    let fs = &mut sc.sim.faults;
    if let Some(p) = f.drop {
        fs.drop = p;
    }
    if let Some(d) = f.delay {
        fs.delay = d;
    }
    if let Some(s) = f.seed {
        fs.seed = s;
    }
    fs.validate()
        .map_err(|e| input(e.to_string().replace("faults.drop", "--drop / faults.drop")))
}

/// A supervised agent exits as soon as its launcher goes away (stdin closes).
#[cfg(feature = "net")]
fn exit_when_stdin_closes() {
    std::thread::spawn(|| {
        use std::io::Read;
        let mut buf = [0u8; 64];
        let mut stdin = std::io::stdin();
        while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
        eprintln!("error: the launcher went away; agent stopped");
        std::process::exit(3);
    });
}

#[cfg(feature = "net")]
#[allow(clippy::too_many_arguments)]
fn cmd_agent(
    sc: Scenario,
    gains_file: Option<&Path>,
    id: usize,
    estimator: Option<String>,
    ep: crate::net::Endpoints,
    mode: crate::net::Mode,
    timeout: f64,
    out: Option<PathBuf>,
    force: bool,
) -> Result<(), Failure> {
    if id == 0 || id > sc.graph.n() {
        return Err(input(format!(
            "--id {id}: agents are numbered 1..{}",
            sc.graph.n()
        )));
    }
    if !(timeout.is_finite() && timeout > 0.0) {
        return Err(input("--timeout must be positive seconds"));
    }
    let est = match estimator {
        Some(e) => e.parse::<EstimatorKind>().map_err(input)?,
        None => sc.estimators[0],
    };
    if let Some(p) = &out {
        if p.exists() && !force {
            return Err(input(format!(
                "{} exists; pass --force to overwrite it",
                p.display()
            )));
        }
    }
    let gains = match gains_file {
        Some(p) => read_gains(p, &sc)?.0,
        None => synth(&sc, false)?.gains,
    };
    let args = crate::net::AgentArgs {
        scenario: sc,
        gains,
        id: id - 1,
        estimator: est,
        endpoints: ep,
        mode,
        timeout,
    };
    let report = crate::net::run_agent(&args)?;
    let text = serde_json::to_string(&report).expect("json");
    match out {
        Some(p) => {
            use std::io::Write;
            let mut f = output::create(&p, force).map_err(input)?;
            f.write_all(text.as_bytes())
                .and_then(|_| f.flush())
                .map_err(|e| failed(format!("writing {}: {e}", p.display())))?;
        }
        None => println!("{text}"),
    }
    Ok(())
}

/// A temporary directory removed on drop.
#[cfg(feature = "net")]
struct TempDir(PathBuf);

#[cfg(feature = "net")]
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn load(path: Option<&Path>) -> Result<Scenario, Failure> {
    match path {
        None => Ok(Scenario::paper()),
        Some(p) => Ok(Scenario::from_file(p)?),
    }
}

fn synth(sc: &Scenario, json: bool) -> Result<Synthesis, Failure> {
    synthesis::synthesize(&sc.model, &sc.graph, &sc.design).map_err(|e| {
        if json {
            let status = match &e {
                etfc::Error::Synthesis { status, .. } => status.clone(),
                _ => "bad-input".into(),
            };
            println!(
                "{}",
                serde_json::to_string_pretty(&json!({"status": status, "error": e.to_string()}))
                    .expect("json")
            );
        }
        Failure::from(e)
    })
}

fn cmd_synthesize(
    scenario: Option<&Path>,
    objective: Option<String>,
    out: Option<PathBuf>,
    force: bool,
    json: bool,
) -> Result<(), Failure> {
    let mut sc = load(scenario)?;
    if let Some(o) = objective {
        sc.design.objective = o.parse::<Objective>().map_err(input)?;
    }
    if let Some(p) = &out {
        if p.exists() && !force {
            return Err(input(format!(
                "{} exists; not overwriting it (pass --force to replace it)",
                p.display()
            )));
        }
    }
    let s = synth(&sc, json)?;
    if let Some(p) = &out {
        write_gains(p, &s, force)?;
    }
    if json {
        let mut v = output::synthesis_json(&s);
        if let Some(p) = &out {
            v["gains_file"] = json!(p.display().to_string());
        }
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        output::print_synthesis(&s);
        if let Some(p) = &out {
            println!("gains written to {}", p.display());
        }
    }
    Ok(())
}

fn write_gains(p: &Path, s: &Synthesis, force: bool) -> Result<(), Failure> {
    use std::io::Write;
    let summary = json!({
        "objective": s.objective.name(),
        "decay_rate": s.decay_rate,
        "gamma_min": s.gamma_min,
        "lambda2": s.lambda2,
        "lambda_n": s.lambda_n,
        "min_lmi_scaled_eigenvalue": s.check.min_lmi_scaled_eigenvalue,
        "spectral_radius": s.check.spectral_radius,
        "agreement_radius": s.check.agreement_radius,
    });
    let text = s.gains.to_json(Some(&s.certificate), Some(summary));
    let mut f = output::create(p, force).map_err(input)?;
    f.write_all(text.as_bytes())
        .and_then(|_| f.flush())
        .map_err(|e| failed(format!("writing {}: {e}", p.display())))
}

fn cmd_check(scenario: Option<&Path>, json: bool) -> Result<(), Failure> {
    let sc = load(scenario)?;
    let (l2, ln) = sc.graph.lambda2_lambda_n()?;
    let size = synthesis::problem_size(&sc.model, &sc.graph, &sc.design)?;
    let m = &sc.model;
    let sigma_ok = sc.design.sigma * ln * ln < 1.0;
    if json {
        let v = json!({
            "name": sc.name,
            "agents": sc.graph.n(),
            "edges": sc.graph.n_edges(),
            "graph": format!("{:?}", sc.graph.kind()).to_lowercase(),
            "nx": m.nx(), "nu": m.nu(), "nw": m.nw(), "ny": m.ny(), "ntheta": m.ntheta(),
            "vertices": m.n_vertices(),
            "lambda2": l2, "lambda_n": ln, "lambda_ratio": ln / l2,
            "sigma_lambda_n_sq": sc.design.sigma * ln * ln,
            "lmis": size.n_lmis, "lmi_dim": size.lmi_dim, "npsi": size.npsi, "variables": size.n_vars,
            "estimators": sc.estimators.iter().map(|e| e.name()).collect::<Vec<_>>(),
            "steps": sc.sim.steps(m.ts),
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(());
    }
    println!("scenario `{}`: valid", sc.name);
    println!(
        "  agents N = {} ({:?} graph, {} edges); nx = {}, nu = {}, nw = {}, ny = {}, nθ = {} ({} vertices)",
        sc.graph.n(),
        sc.graph.kind(),
        sc.graph.n_edges(),
        m.nx(),
        m.nu(),
        m.nw(),
        m.ny(),
        m.ntheta(),
        m.n_vertices()
    );
    println!("  λ2 = {l2:.6}, λN = {ln:.6}, λN/λ2 = {:.4}", ln / l2);
    println!(
        "  synthesis: {} LMIs of size {} (S is {}×{}), {} scalar variables — independent of N",
        size.n_lmis, size.lmi_dim, size.npsi, size.npsi, size.n_vars
    );
    if size.n_agreement_lmis > 0 {
        println!(
            "  agreement mode (stabilize_agreement): {} more LMIs of size {} in one common Q",
            size.n_agreement_lmis, size.agreement_lmi_dim
        );
    }
    println!(
        "  σ·λN² = {:.4e} {}",
        sc.design.sigma * ln * ln,
        if sigma_ok {
            "< 1 (necessary for feasibility)"
        } else {
            "≥ 1: the LMI is infeasible (the e→η̂ block needs σ·λN² < 1)"
        }
    );
    println!(
        "  simulation: {} steps of {} s; estimators {}",
        sc.sim.steps(m.ts),
        m.ts,
        sc.estimators
            .iter()
            .map(|e| e.name())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

fn parse_estimators(arg: Option<String>, sc: &Scenario) -> Result<Vec<EstimatorKind>, Failure> {
    match arg.as_deref() {
        None => Ok(sc.estimators.clone()),
        Some("all") => Ok(if sc.graph.is_complete() {
            EstimatorKind::ALL.to_vec()
        } else {
            vec![EstimatorKind::Zoh, EstimatorKind::Ole]
        }),
        Some(list) => {
            let mut v = Vec::new();
            for s in list.split(',') {
                let e: EstimatorKind = s
                    .trim()
                    .parse()
                    .map_err(|m: String| input(format!("--estimator: {m}")))?;
                if e == EstimatorKind::Cle && !sc.graph.is_complete() {
                    return Err(input(
                        "--estimator cle needs a complete graph (every agent simulates the \
                         whole network); this scenario's graph is not complete",
                    ));
                }
                if !v.contains(&e) {
                    v.push(e);
                }
            }
            Ok(v)
        }
    }
}

fn cmd_simulate(
    sc: Scenario,
    gains_file: Option<&Path>,
    estimator: Option<String>,
    io: Io,
    paper: bool,
    runner: &Runner,
) -> Result<(), Failure> {
    let Io {
        out,
        force,
        json,
        mcap,
        gif,
    } = io;
    let started = Instant::now();
    let estimators = parse_estimators(estimator, &sc)?;
    let n = sc.graph.n();
    let ny = sc.model.ny();
    if let Some(dir) = &out {
        if dir.exists() && !dir.is_dir() {
            return Err(input(format!(
                "--out {}: exists and is not a directory",
                dir.display()
            )));
        }
        let mut names: Vec<String> = estimators
            .iter()
            .map(|e| format!("{}.csv", e.name()))
            .collect();
        names.push("results.json".into());
        for f in ["spatial", "formation_error", "paths"] {
            names.push(format!("{f}.png"));
            names.push(format!("{f}.svg"));
        }
        if gains_file.is_none() {
            names.push("gains.json".into());
        }
        if gif.is_some() {
            names.push("formation.gif".into());
        }
        output::ensure_writable(dir, &names, force).map_err(input)?;
    }
    if let Some((fps, step)) = gif {
        if out.is_none() {
            return Err(input(
                "--gif needs --out DIR (formation.gif is written there)",
            ));
        }
        if !(fps.is_finite() && fps > 0.0 && fps <= 100.0) {
            return Err(input(format!(
                "--gif-fps {fps}: give frames per second in (0, 100]"
            )));
        }
        if step == Some(0) {
            return Err(input("--gif-step 0: give at least 1 step per frame"));
        }
    }
    if let Some((p, _)) = &mcap {
        if p.exists() && !force {
            return Err(input(format!(
                "--mcap: {} exists; not overwriting it (pass --force to replace it)",
                p.display()
            )));
        }
    }
    // Gains: from a file (any tool), or synthesized now.
    let (gains, synthesis) = match gains_file {
        Some(p) => {
            let (g, cert) = read_gains(p, &sc)?;
            let report = synthesis::recheck(&sc.model, &sc.graph, &sc.design, &g, cert.as_ref())
                .map_err(|e| input(format!("{}: {e}", p.display())))?;
            for f in report.failures.iter().chain(&report.warnings) {
                eprintln!("warning: gains from {}: {f}", p.display());
            }
            (g, None)
        }
        None => {
            let s = synth(&sc, json)?;
            (s.gains.clone(), Some(s))
        }
    };
    let mut recording = match &mcap {
        Some((p, text)) => Some(open_recording(
            p,
            text,
            force,
            &sc,
            &gains,
            synthesis.as_ref(),
        )?),
        None => None,
    };
    if !json {
        if paper {
            println!(
                "etfc paper — the paper's scenario (SPEC §7): {} agents, complete graph, dynamic \
                 unicycles, σ = {}, T = {} s",
                n, sc.design.sigma, sc.sim.t_final
            );
        }
        match &synthesis {
            Some(s) => output::print_synthesis(s),
            None => println!(
                "gains from {} (γ = {})",
                gains_file.unwrap().display(),
                gains.gamma
            ),
        }
        println!();
    }
    // Agents read the gains from a file: the given one, or the synthesized ones
    // written to a temporary directory.
    #[cfg(feature = "net")]
    let _tmp;
    #[cfg(feature = "net")]
    let gains_path: PathBuf = match (runner, gains_file, &synthesis) {
        (Runner::Launch(_), None, Some(s)) => {
            let dir = std::env::temp_dir().join(format!(
                "etfc-launch-{}-{}",
                std::process::id(),
                started.elapsed().as_nanos()
            ));
            std::fs::create_dir_all(&dir)
                .map_err(|e| failed(format!("creating {}: {e}", dir.display())))?;
            _tmp = TempDir(dir.clone());
            let p = dir.join("gains.json");
            write_gains(&p, s, true)?;
            p
        }
        (_, Some(p), _) => p.to_path_buf(),
        _ => PathBuf::new(),
    };
    #[cfg_attr(not(feature = "net"), allow(unused_mut))]
    let mut network: Vec<(EstimatorKind, serde_json::Value)> = Vec::new();
    let mut results: Vec<Metrics> = Vec::new();
    let mut records = Vec::new();
    let mut written: Vec<PathBuf> = Vec::new();
    // The agents drawn in figures: all of them, or a few spread over the formation.
    let drawn = crate::select::spread_agents(&sc.sim.references, output::PLOT_AGENTS);
    let gif_agents = crate::select::spread_agents(&sc.sim.references, crate::animation::GIF_AGENTS);
    let mut gif_runs = Vec::new();
    for &e in &estimators {
        let steps = sc.sim.steps(sc.model.ts);
        let mut rec = PlotRecorder::with_agents(ny, drawn.clone());
        let mut prog = Progress::new(e.name(), steps, steps * n);
        let mut csv = match &out {
            Some(dir) => Some(
                CsvObserver::new(&dir.join(format!("{}.csv", e.name())), force).map_err(input)?,
            ),
            None => None,
        };
        let mut gif_rec = gif.map(|(fps, step)| {
            let ts = sc.model.ts;
            let step = step.unwrap_or(((1.0 / (fps * ts)).round() as usize).max(1));
            let flash = ((crate::mcap::FLASH_SECONDS / ts).round() as usize).max(step);
            crate::animation::GifRecorder::new(e, gif_agents.clone(), ny, step, flash)
        });
        let m = {
            let mut obs: Vec<&mut dyn etfc::metrics::Observer> = vec![&mut prog];
            if out.is_some() {
                obs.push(&mut rec);
            }
            if let Some(c) = csv.as_mut() {
                obs.push(c);
            }
            let mut mcap_rec = match recording.as_mut() {
                Some(r) => Some(r.observer(e).map_err(failed)?),
                None => None,
            };
            if let Some(r) = mcap_rec.as_mut() {
                obs.push(r);
            }
            if let Some(g) = gif_rec.as_mut() {
                obs.push(g);
            }
            let mut tee = Tee(obs);
            match runner {
                Runner::Simulator => simulate(&sc.model, &sc.graph, &gains, &sc.sim, e, &mut tee)?,
                #[cfg(feature = "net")]
                Runner::Launch(o) => {
                    let (m, reports) =
                        crate::launch::run_network(&sc, &gains_path, e, o, &mut tee)?;
                    network.push((e, crate::launch::network_summary(&reports)));
                    m
                }
            }
        };
        prog.finish();
        if let Some(c) = csv {
            written.push(c.finish().map_err(failed)?);
        }
        results.push(m);
        records.push((e, rec.rec));
        gif_runs.extend(gif_rec);
    }
    if let Some(r) = recording {
        written.push(r.finish().map_err(failed)?);
    }
    if let Some(dir) = &out {
        let title = if paper {
            "paper scenario".to_string()
        } else {
            sc.name.clone()
        };
        let figs = figures(dir, &title, &records, &sc, &drawn)?;
        written.extend(figs);
        if let Some((fps, _)) = gif {
            let p = dir.join("formation.gif");
            let refs: Vec<Vec<f64>> = gif_agents
                .iter()
                .map(|&i| sc.sim.references[i].clone())
                .collect();
            crate::animation::write_gif(&p, &gif_runs, &refs, fps)
                .map_err(|e| failed(format!("formation.gif: {e:#}")))?;
            written.push(p);
        }
        if let Some(s) = &synthesis {
            let p = dir.join("gains.json");
            write_gains(&p, s, force)?;
            written.push(p);
        }
    }
    let mut summary = results_json(&sc, &gains, synthesis.as_ref(), &results, paper, started);
    if sc.sim.faults.is_active() {
        summary["faults"] = serde_json::to_value(sc.sim.faults).expect("json");
    }
    for (e, v) in &network {
        summary["estimators"][e.name()]["network"] = v.clone();
    }
    if let Some(dir) = &out {
        use std::io::Write;
        let p = dir.join("results.json");
        let mut f = output::create(&p, force).map_err(input)?;
        f.write_all(
            serde_json::to_string_pretty(&summary)
                .expect("json")
                .as_bytes(),
        )
        .and_then(|_| f.flush())
        .map_err(|e| failed(format!("writing {}: {e}", p.display())))?;
        written.push(p);
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&summary).expect("json"));
    } else {
        let f = sc.sim.faults;
        if f.is_active() {
            println!(
                "faults: each message lost with probability {}, delayed {} steps (seed {})",
                f.drop, f.delay, f.seed
            );
        }
        for (e, v) in &network {
            println!(
                "network ({e}): {} processes over Zenoh, {} messages received, {} rejected, {} \
                 lost by the fault model, {} late, {:.2} s",
                v["processes"],
                v["received"],
                v["rejected"],
                v["fault_dropped"],
                v["late"],
                v["seconds"].as_f64().unwrap_or(0.0)
            );
        }
        output::print_table(&results, paper);
        if paper {
            println!(
                "\nThe paper's gains came from SDPT3's answer to a feasibility problem that does not \
                 define a unique controller;\netfc uses the `centered` objective (SPEC §4), so the \
                 digits are a target: mean ‖η‖ within 5 %, events within 10 %."
            );
        }
        if !written.is_empty() {
            println!("\nwritten:");
            for p in &written {
                println!("  {}", p.display());
            }
        }
        println!("total {:.1} ms", started.elapsed().as_secs_f64() * 1e3);
    }
    Ok(())
}

/// Opens the `--mcap` recording (exit 2 when the file cannot be created).
fn open_recording<'a>(
    path: &Path,
    text: &'a str,
    force: bool,
    sc: &'a Scenario,
    gains: &Gains,
    synthesis: Option<&Synthesis>,
) -> Result<crate::mcap::Recording<'a>, Failure> {
    let info = crate::mcap::RecordingInfo {
        graph: &sc.graph,
        sim: &sc.sim,
        ts: sc.model.ts,
        ny: sc.model.ny(),
        name: &sc.name,
        scenario_text: text,
        synthesis: synthesis.map(output::synthesis_json),
        metadata: vec![
            ("sigma".into(), sc.design.sigma.to_string()),
            ("gamma".into(), gains.gamma.to_string()),
        ],
    };
    crate::mcap::Recording::create(path, force, info).map_err(input)
}

fn results_json(
    sc: &Scenario,
    gains: &Gains,
    synthesis: Option<&Synthesis>,
    results: &[Metrics],
    paper: bool,
    started: Instant,
) -> serde_json::Value {
    let mut est = serde_json::Map::new();
    for m in results {
        let mut v = output::metrics_json(m);
        if paper {
            let (pe, pv, pr) = output::paper_numbers(m.estimator);
            v["paper"] = json!({"mean_eta": pe, "events": pv, "rate": pr});
        }
        est.insert(m.estimator.name().into(), v);
    }
    json!({
        "scenario": sc.name,
        "agents": sc.graph.n(),
        "gamma": gains.gamma,
        "sigma": sc.design.sigma,
        "synthesis": synthesis.map(output::synthesis_json),
        "estimators": est,
        "total_seconds": started.elapsed().as_secs_f64(),
    })
}

/// Figures of the runs (PNG + SVG): spatial response, formation error with
/// trigger events, and paths in the plane with the target formation.
fn figures(
    dir: &Path,
    title: &str,
    records: &[(EstimatorKind, etfc::metrics::Recorder)],
    sc: &Scenario,
    agents: &[usize],
) -> Result<Vec<PathBuf>, Failure> {
    let runs: Vec<plots::Run<'_>> = records
        .iter()
        .map(|(e, r)| plots::Run {
            estimator: *e,
            record: r,
        })
        .collect();
    let references: Vec<Vec<f64>> = agents
        .iter()
        .map(|&i| sc.sim.references[i].clone())
        .collect();
    let mut edges = Vec::new();
    for (a, &i) in agents.iter().enumerate() {
        for (j, _) in sc.graph.neighbors(i) {
            if let Some(b) = agents.iter().position(|&x| x == j) {
                if a < b {
                    edges.push((a, b));
                }
            }
        }
    }
    let drawn = plots::Drawn {
        agents,
        total: sc.graph.n(),
        references: &references,
        edges: &edges,
    };
    plots::write_simulation_figures(dir, title, &runs, &drawn)
        .map_err(|e| failed(format!("figures: {e:#}")))
}

fn read_gains(
    p: &Path,
    sc: &Scenario,
) -> Result<(Gains, Option<etfc::synthesis::Certificate>), Failure> {
    let text = std::fs::read_to_string(p).map_err(|e| input(format!("{}: {e}", p.display())))?;
    let (g, cert) = Gains::from_json(&text).map_err(|e| input(format!("{}: {e}", p.display())))?;
    g.validate_for(&sc.model)
        .map_err(|e| input(format!("{}: {e}", p.display())))?;
    Ok((g, cert))
}

fn cmd_verify(
    scenario: Option<&Path>,
    gains_file: Option<&Path>,
    seed: u64,
    runs: usize,
    json: bool,
) -> Result<(), Failure> {
    let sc = load(scenario)?;
    let (gains, cert) = match gains_file {
        Some(p) => read_gains(p, &sc)?,
        None => {
            let s = synth(&sc, json)?;
            (s.gains, Some(s.certificate))
        }
    };
    let opts = etfc::verify::VerifyOptions {
        seed,
        l2_runs: runs,
        ..Default::default()
    };
    let report = etfc::verify::verify(
        &sc.model,
        &sc.graph,
        &sc.design,
        &gains,
        cert.as_ref(),
        &opts,
    )?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report).expect("json"));
    } else {
        println!(
            "verify `{}`: gains claim γ = {:.6}; the gains-only certificate proves γ = {:.6}",
            sc.name, report.gamma_claimed, report.gamma_certified
        );
        for it in &report.items {
            println!(
                "  {} {:<24} {}",
                if it.passed { "PASS" } else { "FAIL" },
                it.name,
                it.detail
            );
        }
        println!(
            "{}",
            if report.passed {
                "all checks passed"
            } else {
                "SOME CHECKS FAILED"
            }
        );
    }
    if report.passed {
        Ok(())
    } else {
        Err(failed("verification failed (see the FAIL items above)"))
    }
}

fn cmd_sweep(
    sc: Scenario,
    spec: &str,
    estimator: Option<String>,
    out: Option<PathBuf>,
    force: bool,
    json: bool,
) -> Result<(), Failure> {
    let sigmas = etfc::sweep::parse_sigmas(spec).map_err(input)?;
    let estimators = parse_estimators(estimator, &sc)?;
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
                            None => Some(plots::failure_kind(&p.status)),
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
        let mut f = output::create(&p, force).map_err(input)?;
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
fn cmd_loss_sweep(
    sc: Scenario,
    spec: &str,
    gains_file: Option<&Path>,
    estimator: Option<String>,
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
            let (g, cert) = read_gains(p, &sc)?;
            let report = synthesis::recheck(&sc.model, &sc.graph, &sc.design, &g, cert.as_ref())
                .map_err(|e| input(format!("{}: {e}", p.display())))?;
            for f in report.failures.iter().chain(&report.warnings) {
                eprintln!("warning: gains from {}: {f}", p.display());
            }
            g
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
        "sigma": sc.sim.sigma,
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
                                p.failure(*e)
                                    .map_or(p.status.as_str(), |f| f.status.as_str()),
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
    if json {
        println!("{}", serde_json::to_string_pretty(&summary).expect("json"));
        return Ok(());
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
                    let status = f.map_or("—", |f| f.status.as_str());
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
    Ok(())
}
