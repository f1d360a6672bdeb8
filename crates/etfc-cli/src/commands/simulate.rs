//! `etfc simulate` (and the simulation half of `paper` and `launch`): gains,
//! every estimator's run, the table, and the files of `--out` and `--mcap`.
//!
//! Size: over 800 lines: the command's checks (outputs, gains from a file),
//! the run plan ([`Plan`]: one estimator's observers and run, the files), the
//! report and the printed text; the figures and recordings themselves are in
//! `plots`, `mcap` and `live`.

use super::{
    create_failure, failed, input, load, parse_estimators, read_gains, scenario_text, synth,
    synthesize::write_gains, EstimatorArg, EstimatorsArg, Failure, FaultArgs, Io, JsonArg, OutArgs,
    Runner, ScenarioArg,
};
use crate::output::{self, CsvObserver, PlotRecorder, Progress, Tee};
use crate::plots;
use clap::Args;
use etfc::estimator::EstimatorKind;
use etfc::gains::Gains;
use etfc::metrics::{Metrics, Record, SAMPLED_CAP};
use etfc::scenario::Scenario;
use etfc::simulation::simulate;
use etfc::synthesis::Synthesis;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `etfc simulate`.
#[derive(Args, Debug)]
#[command(mut_arg("out", |a| a.help("Write CSV time series, results.json and figures into this directory")))]
pub struct SimulateArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// Gains file (docs/method.md §8 JSON) from any tool; default: synthesize first.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// With --gains: simulate even when the gains do not cover the scenario
    /// (designed for a smaller σ, or failing the recheck at its λ range); a
    /// loud warning instead of a refusal.
    #[arg(long, requires = "gains")]
    pub allow_uncovered: bool,
    #[command(flatten)]
    pub estimator: EstimatorsArg,
    #[command(flatten)]
    pub out: OutArgs,
    #[command(flatten)]
    pub record: RecordArgs,
    #[command(flatten)]
    pub json: JsonArg,
    #[command(flatten)]
    pub faults: FaultArgs,
}

/// What is recorded besides `--out`: an MCAP file, an animated GIF.
#[derive(Args, Debug, Clone)]
pub struct RecordArgs {
    /// Record the run as an MCAP file (Foxglove: poses, references, trigger
    /// events, formation errors; docs/visualize.md).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// With --out: also write formation.gif (the formation moving, trigger
    /// events flashing).
    #[arg(long)]
    pub gif: bool,
    /// Frames per second of formation.gif.
    #[arg(long, value_name = "FPS", default_value_t = 10.0, requires = "gif")]
    pub gif_fps: f64,
    /// Simulation steps per frame of formation.gif (default: real time at --gif-fps).
    #[arg(long, value_name = "STEPS", requires = "gif")]
    pub gif_step: Option<usize>,
    /// With --out: what each estimator's CSV holds, written as the run goes:
    /// `every=K` (every agent at every K-th step), `metrics` (t, ‖η‖ and
    /// messages at every step) or `none` (no CSV).
    #[arg(long, value_name = "WHAT", default_value = "every=1", requires = "out")]
    pub record: Record,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

impl RecordArgs {
    /// `--gif`: frames per second and steps per frame.
    pub fn gif(&self) -> Option<(f64, Option<usize>)> {
        self.gif.then_some((self.gif_fps, self.gif_step))
    }
}

impl SimulateArgs {
    /// Runs `etfc simulate`.
    pub fn run(self) -> Result<(), Failure> {
        let SimulateArgs {
            scenario,
            gains,
            allow_uncovered,
            estimator,
            out: OutArgs { out, force },
            record,
            json: JsonArg { json },
            faults,
        } = self;
        let mut sc = load(scenario.path())?;
        super::apply_faults(&mut sc, &faults)?;
        let io = Io {
            out,
            force,
            json,
            gif: record.gif(),
            record: record.record,
            mcap: record.mcap.map(|p| (p, scenario_text(scenario.path()))),
            live: record.live.opts().map_err(input)?,
            allow_uncovered,
        };
        cmd_simulate(
            sc,
            gains.as_deref(),
            &estimator.estimator,
            io,
            false,
            &Runner::Simulator,
        )
    }
}

/// `etfc simulate` / `etfc paper`: checks, gains, recording, one run per
/// estimator ([`Plan::run`]), files ([`Plan::write_files`]), report
/// ([`write_report`]).
///
/// Size: about 95 lines: the order of the steps is part of the command's
/// behavior (the live view listens before the synthesis, the recording opens
/// before the header is printed, the files follow the runs), so they are listed
/// here one call each; what each does is in the functions below.
pub(crate) fn cmd_simulate(
    sc: Scenario,
    gains_file: Option<&Path>,
    estimator: &[EstimatorArg],
    io: Io,
    paper: bool,
    runner: &Runner,
) -> Result<(), Failure> {
    let started = Instant::now();
    let estimators = parse_estimators(estimator, &sc)?;
    check_outputs(&sc, &io, &estimators, gains_file)?;
    let Io {
        out,
        force,
        json,
        mcap,
        live,
        gif,
        allow_uncovered,
        record,
    } = io;
    // The live view listens before the synthesis: a taken address is bad input.
    let server = match &live {
        Some(o) => Some(crate::live::start(o).map_err(input)?),
        None => None,
    };
    let (gains, synthesis) = gains_of(&sc, gains_file, allow_uncovered, json)?;
    // `launch` shows the agents' steps to the live view while they run (a
    // recording of its own, fed by `launch::run_network`); the file gets the
    // assembled run.
    let live_apart = !matches!(runner, Runner::Simulator);
    let text = mcap.as_ref().map(|(_, t)| t.as_str());
    let file = mcap.as_ref().map(|(p, _)| p.as_path());
    let start = |file, server| {
        start_recording(
            file,
            text,
            server,
            force,
            &sc,
            &gains,
            synthesis.as_ref(),
            &estimators,
        )
    };
    let (mut recording, mut live_recording) = match (server.as_ref(), live_apart) {
        (Some(l), true) => (start(file, None)?, start(None, Some(l))?),
        (l, _) => (start(file, l)?, None),
    };
    if let (Some(s), Some(o)) = (&server, &live) {
        crate::live::wait_for_viewer(s, o);
    }
    if !json {
        print_header(&sc, paper, synthesis.as_ref(), gains_file, &gains);
    }
    #[cfg(feature = "net")]
    let (gains_path, _tmp) = agents_gains_file(runner, gains_file, synthesis.as_ref(), started)?;
    let plan = Plan {
        sc: &sc,
        gains: &gains,
        out: out.as_deref(),
        force,
        record,
        live: live.as_ref(),
        gif,
        // The agents drawn in figures: all of them, or a few spread over the formation.
        drawn: crate::select::spread_agents(&sc.sim.references, output::PLOT_AGENTS),
        gif_agents: crate::select::spread_agents(&sc.sim.references, crate::animation::GIF_AGENTS),
        runner,
        #[cfg(feature = "net")]
        gains_path: &gains_path,
    };
    let mut runs = Runs::default();
    for &e in &estimators {
        if let Err(f) = plan.run(e, recording.as_mut(), live_recording.as_mut(), &mut runs) {
            return Err(abandon_recording(recording, f));
        }
    }
    if let Some(r) = recording {
        runs.written.extend(r.finish().map_err(failed)?);
    }
    if let Some(r) = live_recording {
        r.finish().map_err(failed)?;
    }
    if let Some(s) = &server {
        eprintln!("{}", crate::live::summary(s));
    }
    let title = if paper {
        "paper scenario".to_string()
    } else {
        sc.name.clone()
    };
    plan.write_files(&title, synthesis.as_ref(), &mut runs)?;
    // The report is the library's (`etfc::ops`): results.json is what a Rust
    // caller of `ops::run` gets.
    let report_text = write_report(
        &plan,
        synthesis.as_ref(),
        &mut runs,
        paper,
        started.elapsed().as_secs_f64(),
    )?;
    if json {
        println!("{report_text}");
    } else {
        print_summary(
            &sc,
            &runs.network,
            &runs.results,
            paper,
            &runs.written,
            started,
        );
    }
    Ok(())
}

/// A run failed after the `--mcap` file was opened: the file is closed as a
/// valid MCAP with what was recorded and the error (metadata
/// [`crate::mcap::FAILURE_METADATA`]), and the message says so. The failure
/// stays what it was (its exit code); a write error of the file is added to it.
fn abandon_recording(recording: Option<crate::mcap::Recording<'_>>, mut f: Failure) -> Failure {
    let Some(r) = recording else {
        return f;
    };
    match r.abandon(&f.message) {
        Ok(Some(p)) => f.message.push_str(&format!(
            "\n  {}: kept, with the steps recorded up to the failure and the error (metadata \
             `{}`)",
            p.display(),
            crate::mcap::FAILURE_METADATA
        )),
        Ok(None) => {}
        Err(e) => f.message.push_str(&format!("\n  --mcap: {e}")),
    }
    f
}

/// Agents read the gains from a file: the given one, or the synthesized ones
/// written to a temporary directory (removed when the returned guard drops).
#[cfg(feature = "net")]
fn agents_gains_file(
    runner: &Runner,
    gains_file: Option<&Path>,
    synthesis: Option<&Synthesis>,
    started: Instant,
) -> Result<(PathBuf, Option<super::TempDir>), Failure> {
    Ok(match (runner, gains_file, synthesis) {
        (Runner::Launch(_), None, Some(s)) => {
            let dir = std::env::temp_dir().join(format!(
                "etfc-launch-{}-{}",
                std::process::id(),
                started.elapsed().as_nanos()
            ));
            std::fs::create_dir_all(&dir)
                .map_err(|e| failed(format!("creating {}: {e}", dir.display())))?;
            let tmp = super::TempDir(dir.clone());
            let p = dir.join("gains.json");
            write_gains(&p, s, true)?;
            (p, Some(tmp))
        }
        (_, Some(p), _) => (p.to_path_buf(), None),
        _ => (PathBuf::new(), None),
    })
}

/// What every estimator's run shares: the scenario, the gains, where and
/// what is written, who runs the network.
struct Plan<'a> {
    sc: &'a Scenario,
    gains: &'a Gains,
    out: Option<&'a Path>,
    force: bool,
    record: Record,
    live: Option<&'a crate::live::LiveOpts>,
    gif: Option<(f64, Option<usize>)>,
    /// The agents drawn in the figures.
    drawn: Vec<usize>,
    /// The agents drawn in formation.gif.
    gif_agents: Vec<usize>,
    runner: &'a Runner,
    #[cfg(feature = "net")]
    gains_path: &'a Path,
}

/// What the runs produced so far, in estimator order.
#[derive(Default)]
struct Runs {
    /// The network statistics of each launched run.
    network: Vec<(EstimatorKind, serde_json::Value)>,
    results: Vec<Metrics>,
    /// The figures' samples of each run.
    records: Vec<(EstimatorKind, etfc::metrics::Recorder)>,
    gif_runs: Vec<crate::animation::GifRecorder>,
    /// Every file written, in order (removed if a later run fails).
    written: Vec<PathBuf>,
}

/// One run's observers besides the recording's, in the order they see a
/// step (see [`RunObservers::tee`]).
struct RunObservers {
    prog: Progress,
    watch: output::ThetaWatch,
    /// The figures' samples (used with `--out`).
    rec: PlotRecorder,
    csv_path: Option<PathBuf>,
    csv: Option<CsvObserver>,
    gif: Option<crate::animation::GifRecorder>,
    pacer: Option<crate::live::Pacer>,
}

/// Why a run failed: the simulation (its files are removed, the message
/// names the cause), or the launched network (reported as it is).
enum RunError {
    Simulation(etfc::Error),
    #[cfg_attr(not(feature = "net"), allow(dead_code))]
    Network(Failure),
}

impl Plan<'_> {
    /// One estimator's run: its observers, the run, its results into `runs`.
    /// A failed simulation removes every file written so far.
    fn run(
        &self,
        e: EstimatorKind,
        recording: Option<&mut crate::mcap::Recording<'_>>,
        live_recording: Option<&mut crate::mcap::Recording<'_>>,
        runs: &mut Runs,
    ) -> Result<(), Failure> {
        let mut o = self.observers(e)?;
        let ran = {
            let mut mcap_rec = match recording {
                Some(r) => Some(r.observer(e).map_err(failed)?),
                None => None,
            };
            let mcap_obs = mcap_rec
                .as_mut()
                .map(|r| r as &mut dyn etfc::metrics::Observer);
            let mut live_rec = match live_recording {
                Some(r) => Some(r.observer(e).map_err(failed)?),
                None => None,
            };
            let live_obs = live_rec
                .as_mut()
                .map(|r| r as &mut dyn etfc::metrics::Observer);
            let mut tee = o.tee(self.out.is_some(), mcap_obs);
            self.execute(e, &mut tee, live_obs)
        };
        let (m, network) = match ran {
            Ok(r) => r,
            Err(RunError::Network(f)) => return Err(f),
            Err(RunError::Simulation(err)) => {
                o.prog.finish();
                // No partial results: this run's files go.
                drop(o.csv.take());
                let mut gone: Vec<&PathBuf> = runs.written.iter().collect();
                gone.extend(o.csv_path.as_ref());
                let removed = !gone.is_empty();
                for p in gone {
                    let _ = std::fs::remove_file(p);
                }
                return Err(diverged_failure(err, &o.watch, self.sc, removed));
            }
        };
        o.prog.finish();
        if let Some(c) = o.csv {
            runs.written.push(c.finish().map_err(failed)?);
        }
        runs.network.extend(network.map(|v| (e, v)));
        runs.results.push(m);
        runs.records.push((e, o.rec.into_records()));
        runs.gif_runs.extend(o.gif);
        Ok(())
    }

    /// The observers of estimator `e`'s run (the CSV file is created here).
    fn observers(&self, e: EstimatorKind) -> Result<RunObservers, Failure> {
        let sc = self.sc;
        let ny = sc.model.ny();
        let steps = sc.sim.steps(sc.model.ts);
        let csv_path = self
            .out
            .filter(|_| self.record != Record::None)
            .map(|dir| dir.join(format!("{}.csv", e.name())));
        let csv = match &csv_path {
            Some(p) => Some(CsvObserver::new(p, self.force, self.record).map_err(create_failure)?),
            None => None,
        };
        Ok(RunObservers {
            rec: PlotRecorder::with_agents(ny, self.drawn.clone()),
            prog: Progress::new(e.name(), steps, steps * sc.graph.n()),
            csv_path,
            csv,
            watch: output::ThetaWatch::default(),
            pacer: self
                .live
                // `launch`'s view follows the agents: no pacing.
                .filter(|o| o.speed > 0.0 && matches!(self.runner, Runner::Simulator))
                .map(|o| crate::live::Pacer::new(o.speed)),
            gif: self.gif.map(|(fps, step)| {
                let ts = sc.model.ts;
                let step = step.unwrap_or(((1.0 / (fps * ts)).round() as usize).max(1));
                let flash = ((crate::mcap::FLASH_SECONDS / ts).round() as usize).max(step);
                crate::animation::GifRecorder::new(e, self.gif_agents.clone(), ny, step, flash)
            }),
        })
    }

    /// Runs estimator `e` under `observer`: the simulator, or one process
    /// per agent (then also the network statistics).
    fn execute(
        &self,
        e: EstimatorKind,
        observer: &mut dyn etfc::metrics::Observer,
        #[cfg_attr(not(feature = "net"), allow(unused_variables))] live: Option<
            &mut dyn etfc::metrics::Observer,
        >,
    ) -> Result<(Metrics, Option<serde_json::Value>), RunError> {
        let sc = self.sc;
        match self.runner {
            Runner::Simulator => simulate(
                &sc.model,
                &sc.graph,
                self.gains,
                &sc.sim,
                &sc.design.loop_parameters(),
                e,
                observer,
            )
            .map(|m| (m, None))
            .map_err(RunError::Simulation),
            #[cfg(feature = "net")]
            Runner::Launch(o) => {
                // The agents' steps reach the observers only once they
                // all finished: a spinner names the phase meanwhile.
                let n = sc.graph.n();
                let spinner = output::spinner(&format!("{n} agent processes ({e})"));
                let ran = crate::launch::run_network(sc, self.gains_path, e, o, observer, live);
                if let Some(b) = spinner {
                    b.finish_and_clear();
                }
                let (m, reports) = ran.map_err(RunError::Network)?;
                Ok((m, Some(crate::launch::network_summary(&reports))))
            }
        }
    }

    /// The files of `--out` after the runs: the figures, formation.gif, and
    /// the synthesized gains.
    fn write_files(
        &self,
        title: &str,
        synthesis: Option<&Synthesis>,
        runs: &mut Runs,
    ) -> Result<(), Failure> {
        let Some(dir) = self.out else {
            return Ok(());
        };
        let sc = self.sc;
        let figs = figures(dir, title, &runs.records, sc, &self.drawn)?;
        runs.written.extend(figs);
        if let Some((fps, _)) = self.gif {
            let p = dir.join("formation.gif");
            let refs: Vec<Vec<f64>> = self
                .gif_agents
                .iter()
                .map(|&i| sc.sim.references[i].clone())
                .collect();
            crate::animation::write_gif(&p, &runs.gif_runs, &refs, fps)
                .map_err(|e| failed(format!("formation.gif: {e:#}")))?;
            runs.written.push(p);
        }
        if let Some(s) = synthesis {
            let p = dir.join("gains.json");
            write_gains(&p, s, self.force)?;
            runs.written.push(p);
        }
        Ok(())
    }
}

impl RunObservers {
    /// All observers of one run as one: progress, θ watch, the figures'
    /// samples (`with_samples`), CSV, `mcap`, GIF frames, and last the pacer
    /// (the other observers have the step before the pause).
    fn tee<'a>(
        &'a mut self,
        with_samples: bool,
        mcap: Option<&'a mut dyn etfc::metrics::Observer>,
    ) -> Tee<'a> {
        let mut obs: Vec<&mut dyn etfc::metrics::Observer> = vec![&mut self.prog, &mut self.watch];
        if with_samples {
            obs.push(&mut self.rec);
        }
        if let Some(c) = self.csv.as_mut() {
            obs.push(c);
        }
        if let Some(r) = mcap {
            obs.push(r);
        }
        if let Some(g) = self.gif.as_mut() {
            obs.push(g);
        }
        if let Some(p) = self.pacer.as_mut() {
            obs.push(p);
        }
        Tee(obs)
    }
}

/// The report of the runs (`etfc::ops::report`, with the network statistics
/// of launched runs), written to `--out`/results.json; returns its text.
fn write_report(
    plan: &Plan<'_>,
    synthesis: Option<&Synthesis>,
    runs: &mut Runs,
    paper: bool,
    seconds: f64,
) -> Result<String, Failure> {
    let mut report = etfc::ops::report(
        plan.sc,
        plan.gains,
        synthesis,
        &runs.results,
        paper,
        seconds,
    );
    for (e, v) in &runs.network {
        if let Some(r) = report.estimators.get_mut(e.name()) {
            r.network = Some(v.clone());
        }
    }
    let report_text = report.to_json_pretty();
    if let Some(dir) = plan.out {
        use std::io::Write;
        let p = dir.join("results.json");
        let mut f = output::create(&p, plan.force).map_err(create_failure)?;
        f.write_all(report_text.as_bytes())
            .and_then(|_| f.flush())
            .map_err(|e| failed(format!("writing {}: {e}", p.display())))?;
        runs.written.push(p);
    }
    Ok(report_text)
}

/// The output options, checked before anything runs (exit 2): the `--out`
/// directory and the files it will hold, `--gif`, `--mcap`.
fn check_outputs(
    sc: &Scenario,
    io: &Io,
    estimators: &[EstimatorKind],
    gains_file: Option<&Path>,
) -> Result<(), Failure> {
    if io.out.is_some() {
        check_recording(sc, io.record)?;
    }
    if let Some(dir) = &io.out {
        if dir.exists() && !dir.is_dir() {
            return Err(input(format!(
                "--out {}: exists and is not a directory",
                dir.display()
            )));
        }
        let mut names: Vec<String> = estimators
            .iter()
            .filter(|_| io.record != Record::None)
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
        if io.gif.is_some() {
            names.push("formation.gif".into());
        }
        output::ensure_writable(dir, &names, io.force).map_err(input)?;
    }
    if let Some((fps, step)) = io.gif {
        if io.out.is_none() {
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
    if let Some((p, _)) = &io.mcap {
        if p.exists() && !io.force {
            return Err(input(format!(
                "--mcap: {} exists; not overwriting it (pass --force to replace it)",
                p.display()
            )));
        }
    }
    Ok(())
}

/// Gains: from a file (any tool, checked to cover the scenario unless
/// `allow_uncovered`), or synthesized now.
fn gains_of(
    sc: &Scenario,
    gains_file: Option<&Path>,
    allow_uncovered: bool,
    json: bool,
) -> Result<(Gains, Option<Synthesis>), Failure> {
    Ok(match gains_file {
        Some(p) => {
            let given = read_gains(p, sc)?;
            gains_cover_scenario(p, &given, sc, allow_uncovered)?;
            (given.gains, None)
        }
        None => {
            let s = synth(sc, json)?;
            (s.gains.clone(), Some(s))
        }
    })
}

/// What is printed before the runs: the paper's title, the synthesis or
/// where the gains come from.
fn print_header(
    sc: &Scenario,
    paper: bool,
    synthesis: Option<&Synthesis>,
    gains_file: Option<&Path>,
    gains: &Gains,
) {
    if paper {
        println!(
            "etfc paper — the paper's scenario (docs/method.md §7): {} agents, complete graph, dynamic \
             unicycles, σ = {}, T = {} s",
            sc.graph.n(), sc.design.sigma, sc.sim.t_final
        );
    }
    match synthesis {
        Some(s) => output::print_synthesis(s),
        None => println!(
            "gains from {} (γ = {})",
            gains_file.unwrap().display(),
            gains.gamma
        ),
    }
    println!();
}

/// The text summary after the runs: faults, network statistics, the table,
/// the files written and the time.
fn print_summary(
    sc: &Scenario,
    network: &[(EstimatorKind, serde_json::Value)],
    results: &[Metrics],
    paper: bool,
    written: &[PathBuf],
    started: Instant,
) {
    let f = sc.sim.faults;
    if f.is_active() {
        println!(
            "faults: each message lost with probability {}, delayed {} steps (seed {})",
            f.drop, f.delay, f.seed
        );
    }
    for (e, v) in network {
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
    output::print_table(results, paper);
    if paper {
        println!(
            "\nThe paper's gains came from SDPT3's answer to a feasibility problem that does not \
             define a unique controller;\netfc uses the `centered` objective (docs/method.md §4), so the \
             digits are a target: mean ‖η‖ within 5 %, events within 10 %."
        );
    }
    if !written.is_empty() {
        println!("\nwritten:");
        for p in written {
            println!("  {}", p.display());
        }
    }
    println!("total {:.1} ms", started.elapsed().as_secs_f64() * 1e3);
}

/// The recording of the runs when there is an `--mcap` file (with the
/// scenario's text) and/or a live view, opened and told the estimators.
#[allow(clippy::too_many_arguments)]
fn start_recording<'a>(
    file: Option<&'a Path>,
    text: Option<&'a str>,
    live: Option<&'a crate::live::Server>,
    force: bool,
    sc: &'a Scenario,
    gains: &Gains,
    synthesis: Option<&Synthesis>,
    estimators: &[EstimatorKind],
) -> Result<Option<crate::mcap::Recording<'a>>, Failure> {
    if file.is_none() && live.is_none() {
        return Ok(None);
    }
    let text = text.unwrap_or(etfc::scenario::PAPER_TOML);
    let file = file.map(|p| (p, force));
    let mut r = open_recording(file, live, text, sc, gains, synthesis)?;
    r.declare(estimators).map_err(failed)?;
    Ok(Some(r))
}

/// Opens the `--mcap` recording and/or the live view's (exit 2 when the file
/// exists and `--force` was not given; 1 when it cannot be created or written).
fn open_recording<'a>(
    file: Option<(&Path, bool)>,
    live: Option<&'a crate::live::Server>,
    text: &'a str,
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
        synthesis: synthesis
            .map(|s| serde_json::to_value(etfc::ops::SynthesisSummary::of(s)).expect("json")),
        metadata: vec![
            ("sigma".into(), sc.design.sigma.to_string()),
            ("gamma".into(), gains.gamma.to_string()),
        ],
    };
    crate::mcap::Recording::open(file, live, info).map_err(super::create_failure)
}

/// `--out` keeps the figures' agents in memory (at most [`SAMPLED_CAP`]
/// samples) and streams the CSV that `--record` asks for: the memory is
/// checked against the limit up front, and a CSV over 1 GB is announced.
fn check_recording(sc: &Scenario, record: Record) -> Result<(), Failure> {
    let steps = sc.sim.steps(sc.model.ts).min(SAMPLED_CAP) as f64;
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
    let csv = record.estimated_bytes(sc.sim.steps(sc.model.ts), sc.graph.n(), sc.model.ny());
    if csv > 1e9 {
        eprintln!(
            "note: the CSV time series will take about {} per estimator (--record every=K or \
             metrics writes less)",
            etfc::limits::human_bytes(csv)
        );
    }
    Ok(())
}

/// Checks gains from a file against the scenario before simulating: the σ
/// they were designed for and the recheck of their certificate at the
/// scenario's σ and λ range. What is not covered is refused (exit 2) unless
/// `allow` (`--allow-uncovered`), which turns it into a loud warning.
fn gains_cover_scenario(
    p: &Path,
    given: &etfc::ops::GainsInput,
    sc: &Scenario,
    allow: bool,
) -> Result<(), Failure> {
    let g = &given.gains;
    let mut uncovered = Vec::new();
    if g.sigma.is_finite() && sc.design.sigma > g.sigma * (1.0 + 1e-12) {
        uncovered.push(format!(
            "the gains were designed for σ = {}, but the scenario triggers at σ = {}: a larger σ \
             sends fewer messages than the guarantee allows",
            g.sigma, sc.design.sigma
        ));
    }
    if etfc::ops::check_synthesis(&sc.model, &sc.design).is_ok() {
        let report = given
            .recheck(sc)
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
    if !allow {
        return Err(input(format!(
            "gains from {} do not cover this scenario:{list}\n  synthesize for this scenario, \
             check with `etfc verify`, or pass --allow-uncovered to simulate anyway",
            p.display()
        )));
    }
    eprintln!(
        "WARNING: gains from {} do not cover this scenario (simulating anyway, --allow-uncovered):{list}",
        p.display()
    );
    Ok(())
}

/// A simulation failure, with the first step at which θ left Θ when that
/// happened before the divergence (the usual cause: the gains are certified
/// only inside Θ) and what to change; `removed` says whether output files of
/// this run were deleted (only then does the message say so).
fn diverged_failure(
    mut err: etfc::Error,
    watch: &output::ThetaWatch,
    sc: &Scenario,
    removed: bool,
) -> Failure {
    let etfc::Error::Diverged(d) = &mut err else {
        return Failure::from(err);
    };
    // θ outside Θ is a cause `etfc verify` cannot see: no pointer to it.
    d.check_gains &= watch.first.is_none();
    let mut f = Failure::from(err);
    if removed {
        f.message
            .push_str("; the output files of this run were removed");
    }
    if let Some((k, t, count)) = watch.first {
        f.message.push_str(&format!(
            "\n  cause: θ left Θ first at step {k} (t = {t:.4} s) and was outside Θ at {count} of \
             the {} steps before the divergence; the gains are certified only for θ in Θ, so \
             `etfc verify` cannot see this\n  fix: smaller references or initial states, \
             [simulation].controller = \"clamp\" (the scenario has \"{}\"), or a wider Θ \
             ([agent].theta_range of the unicycle, theta_min/theta_max of an lpv agent)",
            watch.steps,
            sc.sim.controller.name()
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
        theta_min: sc.model.theta_min.as_slice(),
        theta_max: sc.model.theta_max.as_slice(),
    };
    plots::write_simulation_figures(dir, title, &runs, &drawn)
        .map_err(|e| failed(format!("figures: {e:#}")))
}
