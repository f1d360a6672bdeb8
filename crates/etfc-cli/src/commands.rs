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
    /// A machine-readable status for `--json` (`infeasible`, …); `None`:
    /// `bad-input` or `failed` from the code.
    pub status: Option<String>,
    /// 1: a computation failed; 2: bad input.
    pub code: u8,
    /// What to print.
    pub message: String,
}

impl From<etfc::Error> for Failure {
    fn from(e: etfc::Error) -> Self {
        let status = match &e {
            etfc::Error::Synthesis { failure, .. } => Some(failure.status().to_string()),
            etfc::Error::Limit(_) => Some("over-limit".into()),
            etfc::Error::Diverged(_) => Some("diverged".into()),
            _ => None,
        };
        Failure {
            status,
            code: if e.is_input_error() { 2 } else { 1 },
            message: e.to_string(),
        }
    }
}

/// A failure of `output::create`: an existing file is the user's to resolve
/// (exit 2), a directory or file that cannot be created is a failed write (1).
fn create_failure(e: output::CreateError) -> Failure {
    match e {
        output::CreateError::Exists(m) => input(m),
        output::CreateError::Io(m) => failed(m),
    }
}

/// Ctrl-C (and SIGTERM) end the process with exit code 130, the shell's
/// convention for SIGINT; progress bars are cleared first. `launch` and
/// `agent` and `router` install their own handlers (they stop their processes
/// or sessions first).
pub fn catch_interrupt(cmd: &Command) {
    #[cfg(feature = "net")]
    if matches!(
        cmd,
        Command::Launch { .. } | Command::Agent { .. } | Command::Router { .. }
    ) {
        return;
    }
    let _ = cmd;
    let _ = ctrlc::set_handler(|| {
        eprintln!("\ninterrupted");
        std::process::exit(130);
    });
}

fn input(message: impl Into<String>) -> Failure {
    Failure {
        status: None,
        code: 2,
        message: message.into(),
    }
}

/// Marks a failure whose command already printed its result (with `--json`,
/// main then prints no second JSON document).
fn reported(mut f: Failure) -> Failure {
    f.status = Some(REPORTED.into());
    f
}

/// The status of [`reported`] failures.
pub const REPORTED: &str = "reported";

fn failed(message: impl Into<String>) -> Failure {
    Failure {
        status: None,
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
            scenario_opt,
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
            net,
        } => {
            if supervised {
                exit_when_stdin_closes();
            }
            let scenario = scenario.or(scenario_opt);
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
                    net,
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
            net,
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
                net,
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
        #[cfg(feature = "net")]
        Command::Router { listen, net } => crate::net::run_router(&listen, &net),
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
        } => {
            if runs == 0 {
                return Err(input(
                    "--runs 0: the ℓ2 simulation test needs at least one run (a check on zero \
                     runs would pass vacuously)",
                ));
            }
            cmd_verify(scenario.as_deref(), gains.as_deref(), seed, runs, json)
        }
        Command::Scenario { example } => {
            if !example {
                return Err(input(
                    "nothing to do: `etfc scenario --example` prints the annotated example",
                ));
            }
            print!("{}", etfc::scenario::PAPER_TOML);
            Ok(())
        }
        Command::Help { .. } => Ok(()),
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
            let mut f = output::create(&p, force).map_err(create_failure)?;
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

/// Refuses up front what the synthesis cannot do: a model whose LMI would not
/// fit in memory, a connected graph whose λ2 is numerically 0.
fn synthesis_preflight(sc: &Scenario) -> Result<(), Failure> {
    etfc::limits::check_synthesis(&sc.model, &sc.design)?;
    sc.graph
        .lambda2_lambda_n_for_synthesis(sc.design.sigma)
        .map_err(|e| match e {
            etfc::Error::Graph(m) => input(format!("[graph]: {m}")),
            o => Failure::from(o),
        })?;
    Ok(())
}

fn synth(sc: &Scenario, _json: bool) -> Result<Synthesis, Failure> {
    synthesis_preflight(sc)?;
    let spinner = output::spinner("synthesis");
    let r = synthesis::synthesize(&sc.model, &sc.graph, &sc.design);
    if let Some(b) = spinner {
        b.finish_and_clear();
    }
    Ok(r?)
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
    let mut f = output::create(p, force).map_err(create_failure)?;
    f.write_all(text.as_bytes())
        .and_then(|_| f.flush())
        .map_err(|e| failed(format!("writing {}: {e}", p.display())))
}

fn cmd_check(scenario: Option<&Path>, json: bool) -> Result<(), Failure> {
    let sc = load(scenario)?;
    let (l2, ln) = sc.graph.lambda2_lambda_n()?;
    // A valid scenario can still be out of the synthesis's reach: say so
    // (simulate and verify with --gains still work), without building the LMI.
    if let Err(f) = synthesis_preflight(&sc) {
        eprintln!(
            "warning: the scenario is valid, but synthesis would be refused: {}",
            f.message
        );
        if json {
            let (n_vars, n_lmis, lmi_dim, bytes) =
                etfc::limits::synthesis_estimate(&sc.model, &sc.design);
            let v = json!({
                "name": sc.name, "agents": sc.graph.n(), "lambda2": l2, "lambda_n": ln,
                "synthesis_refused": f.message, "lmis": n_lmis, "lmi_dim": lmi_dim,
                "variables": n_vars, "synthesis_bytes_estimate": bytes,
            });
            println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        } else {
            println!(
                "scenario `{}`: valid; N = {}, λ2 = {}, λN = {}",
                sc.name,
                sc.graph.n(),
                etfc::text::num(l2),
                etfc::text::num(ln)
            );
        }
        return Ok(());
    }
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
        "  stability refers to the formation-error modes λ2 … λN: the λ = 0 mode keeps {} \
         eigenvalues exactly at 1 (1ᵀL = 0: the average of ζ never changes)",
        m.ny()
    );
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
    if out.is_some() {
        check_recording(&sc)?;
    }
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
            gains_cover_scenario(p, &g, cert.as_ref(), &sc, force)?;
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
                "etfc paper — the paper's scenario (docs/method.md §7): {} agents, complete graph, dynamic \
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
        let csv_path = out
            .as_ref()
            .map(|dir| dir.join(format!("{}.csv", e.name())));
        let mut csv = match &csv_path {
            Some(p) => Some(CsvObserver::new(p, force).map_err(create_failure)?),
            None => None,
        };
        let mut watch = output::ThetaWatch::default();
        let mut gif_rec = gif.map(|(fps, step)| {
            let ts = sc.model.ts;
            let step = step.unwrap_or(((1.0 / (fps * ts)).round() as usize).max(1));
            let flash = ((crate::mcap::FLASH_SECONDS / ts).round() as usize).max(step);
            crate::animation::GifRecorder::new(e, gif_agents.clone(), ny, step, flash)
        });
        let m = {
            let mut obs: Vec<&mut dyn etfc::metrics::Observer> = vec![&mut prog, &mut watch];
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
                Runner::Simulator => {
                    match simulate(&sc.model, &sc.graph, &gains, &sc.sim, e, &mut tee) {
                        Ok(m) => m,
                        Err(err) => {
                            drop(tee);
                            prog.finish();
                            // No partial results: this run's files go.
                            drop(csv);
                            let mut gone: Vec<&PathBuf> = written.iter().collect();
                            gone.extend(csv_path.as_ref());
                            for p in gone {
                                let _ = std::fs::remove_file(p);
                            }
                            return Err(diverged_failure(err, &watch, &sc));
                        }
                    }
                }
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
        let mut f = output::create(&p, force).map_err(create_failure)?;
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
                 define a unique controller;\netfc uses the `centered` objective (docs/method.md §4), so the \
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

/// `--out` keeps the figures' agents in memory for every step and writes every
/// agent's outputs per step to CSV: the memory is checked against the limit
/// up front, and a CSV over 1 GB is announced.
fn check_recording(sc: &Scenario) -> Result<(), Failure> {
    let steps = sc.sim.steps(sc.model.ts) as f64;
    let n = sc.graph.n() as f64;
    let ny = sc.model.ny() as f64;
    let keep = n.min(output::PLOT_AGENTS as f64);
    // t, ‖η‖, messages, then three vectors (24 B headers) of the kept agents.
    let per_step = 20.0 + 72.0 + keep * (1.0 + 8.0 * ny + 8.0);
    etfc::limits::check_memory(
        &format!(
            "--out: recording {steps} steps of {} agents for the figures",
            keep as usize
        ),
        steps * per_step,
        "shorten [simulation].t_final or simulate without --out",
    )?;
    // About 12 bytes per number: t, ‖η‖, messages, then ny + 2 per agent.
    let csv = steps * (3.0 + n * (ny + 2.0)) * 12.0;
    if csv > 1e9 {
        eprintln!(
            "note: the CSV time series will take about {} per estimator",
            etfc::limits::human_bytes(csv)
        );
    }
    Ok(())
}

/// Checks gains from a file against the scenario before simulating: the σ
/// they were designed for and the recheck of their certificate at the
/// scenario's σ and λ range. What is not covered is refused (exit 2) unless
/// `force`, which turns it into a loud warning.
fn gains_cover_scenario(
    p: &Path,
    g: &Gains,
    cert: Option<&etfc::synthesis::Certificate>,
    sc: &Scenario,
    force: bool,
) -> Result<(), Failure> {
    let mut uncovered = Vec::new();
    if g.sigma.is_finite() && sc.design.sigma > g.sigma * (1.0 + 1e-12) {
        uncovered.push(format!(
            "the gains were designed for σ = {}, but the scenario triggers at σ = {}: a larger σ \
             sends fewer messages than the guarantee allows",
            g.sigma, sc.design.sigma
        ));
    }
    if etfc::limits::check_synthesis(&sc.model, &sc.design).is_ok() {
        let report = synthesis::recheck(&sc.model, &sc.graph, &sc.design, g, cert)
            .map_err(|e| input(format!("{}: {e}", p.display())))?;
        uncovered.extend(report.failures.iter().cloned());
        for w in &report.warnings {
            eprintln!("warning: gains from {}: {w}", p.display());
        }
    } else {
        eprintln!(
            "warning: gains from {}: not rechecked (the model's LMI is over the memory limit)",
            p.display()
        );
    }
    if uncovered.is_empty() {
        return Ok(());
    }
    let list = uncovered
        .iter()
        .map(|u| format!("\n  - {u}"))
        .collect::<String>();
    if !force {
        return Err(input(format!(
            "gains from {} do not cover this scenario:{list}\n  synthesize for this scenario, \
             check with `etfc verify`, or pass --force to simulate anyway",
            p.display()
        )));
    }
    eprintln!(
        "WARNING: gains from {} do not cover this scenario (simulating anyway, --force):{list}",
        p.display()
    );
    Ok(())
}

/// A simulation failure, with the first step at which θ left Θ when that
/// happened before the divergence (the usual cause: the gains are certified
/// only inside Θ) and what to change.
fn diverged_failure(err: etfc::Error, watch: &output::ThetaWatch, sc: &Scenario) -> Failure {
    let mut f = Failure::from(err);
    if f.status.as_deref() != Some("diverged") {
        return f;
    }
    f.message
        .push_str("; the output files of this run were removed");
    if let Some((k, t, count)) = watch.first {
        f.message = f
            .message
            .replace(" (check the gains with `etfc verify`)", "");
        f.message.push_str(&format!(
            "\n  cause: θ left Θ first at step {k} (t = {t:.4} s) and was outside Θ at {count} of \
             the {} steps before the divergence; the gains are certified only for θ in Θ, so \
             `etfc verify` cannot see this\n  fix: smaller references or initial states, \
             [simulation].controller = \"clamp\" (the scenario has \"{}\"), or a wider Θ \
             ([agent].theta_range of the unicycle, theta_min/theta_max of an lpv agent)",
            watch.steps,
            match sc.sim.controller {
                etfc::model::Scheduling::Clamp => "clamp",
                etfc::model::Scheduling::Extrapolate => "extrapolate",
            }
        ));
    }
    f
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
    let text = etfc::limits::read_input(p, "gains file")?;
    let (g, cert) = Gains::from_json(&text).map_err(|e| {
        input(format!(
            "{}: {}",
            p.display(),
            etfc::text::cut_long_lines(&e.to_string(), None)
        ))
    })?;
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
    // The gains-only certificate solves an LMI of the synthesis's size.
    etfc::limits::check_synthesis(&sc.model, &sc.design)?;
    let spinner = output::spinner("verify");
    let report = etfc::verify::verify(
        &sc.model,
        &sc.graph,
        &sc.design,
        &gains,
        cert.as_ref(),
        &opts,
    );
    if let Some(b) = spinner {
        b.finish_and_clear();
    }
    let report = report?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report).expect("json"));
    } else {
        println!(
            "verify `{}`: gains claim γ = {:.6}; the gains-only certificate proves γ = {:.6}",
            sc.name, report.gamma_claimed, report.gamma_certified
        );
        for it in &report.items {
            println!(
                "  {} {:<27} [{}] {}",
                if it.passed { "PASS" } else { "FAIL" },
                it.name,
                it.scope.words(),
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
        Err(reported(failed(
            "verification failed (see the FAIL items above)",
        )))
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
    all_failed
}
