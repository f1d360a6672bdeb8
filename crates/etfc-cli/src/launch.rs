//! `etfc launch`: N agent processes on this machine over loopback, their
//! results collected into the same metrics, table and files as `simulate`.
//!
//! The launcher opens a Zenoh router on a free loopback port (a session in
//! router mode: Zenoh's own router, the one `zenohd` wraps) and every child
//! connects to it in client mode, so the network is a star of N links rather
//! than a mesh of N² ones. The run is authenticated by default: the launcher
//! draws a fresh key from the OS and hands it to its children in the
//! environment (`ETFC_RUN_KEY`, readable only by the same user, unlike the
//! command line). Children run in their own process group (Ctrl-C reaches
//! the launcher only, which then stops them and exits 130) and are killed
//! when the launcher returns, fails or is interrupted (their stdin is a pipe
//! from the launcher: when it closes, a supervised agent exits).

use crate::commands::Failure;
use crate::net::{AgentReport, Mode};
use crate::net_error::NetFault;
use etfc::agent::StepRecord;
use etfc::estimator::EstimatorKind;
use etfc::metrics::{Metrics, Observer};
use etfc::scenario::Scenario;
use etfc::simulation::Assembler;
use serde::Deserialize;
use serde_json::json;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

mod coordinator;

/// How to launch.
#[derive(Debug, Clone)]
pub struct LaunchOpts {
    /// The scenario file the agents read (None: the built-in paper scenario).
    pub scenario: Option<PathBuf>,
    /// Lockstep or real time.
    pub mode: Mode,
    /// Longest wait of an agent for the others (s).
    pub timeout: f64,
    /// Longest run of the whole network (s).
    pub deadline: f64,
    /// Fault options passed on to every agent.
    pub fault_args: Vec<String>,
    /// Security options.
    pub net: LaunchNetArgs,
}

/// Security options of `etfc launch`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LaunchNetArgs {
    /// Run without a run key (frames unsigned: any process on this machine
    /// that reaches the router can inject messages). Default: a fresh key.
    #[arg(long)]
    pub insecure: bool,
    #[command(flatten)]
    pub ros2: crate::ros2::Ros2Args,
    /// A Zenoh router (e.g. rmw_zenoh's `rmw_zenohd`, tcp/127.0.0.1:7447) that the
    /// launcher's router connects to, so that a ROS 2 system sees the agents' poses.
    #[arg(long, value_name = "ENDPOINT", requires = "ros2")]
    pub ros2_router: Option<String>,
}

/// Zenoh's variable for the sizes of its thread pools.
const RUNTIME_ENV: &str = "ZENOH_RUNTIME";
/// The children's Zenoh thread pools (unless ZENOH_RUNTIME is set): one
/// worker thread for everything instead of Zenoh's six, since N agent
/// processes share this machine's few cores (measured in docs/network.md).
const CHILD_RUNTIME: &str = "(rx: (handover: app), acc: (handover: app), tx: (handover: app), \
     net: (handover: app), app: (worker_threads: 1))";

/// Most agent processes `launch` starts on one machine.
pub const MAX_PROCESSES: usize = 256;

/// Set by Ctrl-C / SIGTERM: the launcher stops its agents and cleans up.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Installs the Ctrl-C / SIGTERM handler (once).
fn catch_interrupts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));
    });
}

/// Kills and reaps every child on drop (error, early return, panic).
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn fail(message: impl Into<String>) -> Failure {
    Failure::failed(message)
}

/// `n` distinct free TCP ports on 127.0.0.1.
fn free_ports(n: usize) -> Result<Vec<u16>, Failure> {
    let socks = (0..n)
        .map(|_| std::net::TcpListener::bind("127.0.0.1:0"))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(format!("finding free loopback ports: {e}")))?;
    socks
        .iter()
        .map(|s| s.local_addr().map(|a| a.port()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(format!("finding free loopback ports: {e}")))
}

/// A Zenoh router on `endpoint` (loopback), in this process.
pub fn open_router(endpoint: &str, connect: &[String]) -> Result<zenoh::Session, Failure> {
    use zenoh::Wait;
    let c = crate::net::config(
        "router",
        Some(endpoint),
        connect,
        &crate::net::NetArgs::default(),
        1.0,
    )?;
    zenoh::open(c)
        .wait()
        .map_err(|e| fail(format!("opening the Zenoh router on {endpoint}: {e}")))
}

/// What a failed supervised agent reported on its stdout (the JSON error
/// document of `main`): its fault and the step, when it named them.
#[derive(Debug, Default, Deserialize)]
struct AgentError {
    #[serde(default)]
    error: AgentErrorBody,
}

#[derive(Debug, Default, Deserialize)]
struct AgentErrorBody {
    /// The fault word; `None` for a failure that is not a network fault.
    #[serde(default, deserialize_with = "fault_or_none")]
    status: Option<NetFault>,
    #[serde(default)]
    step: Option<u64>,
}

/// A network fault word, or `None` for any other status (`bad-input`, …).
fn fault_or_none<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<NetFault>, D::Error> {
    let v = serde_json::Value::deserialize(d)?;
    Ok(serde_json::from_value(v).ok())
}

impl AgentError {
    /// Parses an agent's stdout (empty or not JSON: no fault, no step).
    fn of(stdout: &str) -> AgentError {
        serde_json::from_str(stdout).unwrap_or_default()
    }

    /// Whether the agent stopped because another one did.
    fn knock_on(&self) -> bool {
        self.error.status.is_some_and(NetFault::is_knock_on)
    }
}

/// The first real cause among the failed agents (in the order they exited):
/// an agent's own failure before knock-on ones, the earliest step first; its
/// message and the tail of its stderr.
fn first_cause(
    failed: &[usize],
    status: &[Option<std::process::ExitStatus>],
    texts: &[(String, String)],
) -> Failure {
    let last = |i: usize| {
        texts[i]
            .1
            .trim()
            .lines()
            .rev()
            .find(|l| l.starts_with("error: "))
            .or_else(|| texts[i].1.trim().lines().last())
            .unwrap_or("(no message)")
            .trim_start_matches("error: ")
            .to_string()
    };
    let pick = failed
        .iter()
        .enumerate()
        .min_by_key(|&(order, &i)| {
            let reported = AgentError::of(&texts[i].0);
            let killed = status[i].as_ref().is_some_and(|s| s.code().is_none());
            (
                reported.knock_on() && !killed,
                reported.error.step.unwrap_or(u64::MAX),
                order,
            )
        })
        .map(|(_, &i)| i)
        .unwrap_or(failed[0]);
    let tail: Vec<&str> = texts[pick].1.trim().lines().rev().take(5).collect();
    let tail: Vec<&str> = tail.into_iter().rev().collect();
    let others = failed.len() - 1;
    Failure::failed(format!(
        "agent {} failed ({}): {}{}\n  its stderr (last lines):\n    {}",
        pick + 1,
        status[pick].as_ref().expect("exited"),
        last(pick),
        if others > 0 {
            format!(" ({others} other agents stopped after it)")
        } else {
            String::new()
        },
        tail.join("\n    ")
    ))
}

/// What the network reported besides the metrics (message counts).
pub fn network_summary(reports: &[AgentReport]) -> serde_json::Value {
    let sum = |f: &dyn Fn(&AgentReport) -> u64| reports.iter().map(f).sum::<u64>();
    let left: Vec<_> = reports.iter().flat_map(|r| r.left.clone()).collect();
    json!({
        "processes": reports.len(),
        "received": sum(&|r| r.received),
        "rejected": sum(&|r| r.rejected),
        "fault_dropped": sum(&|r| r.fault_dropped),
        "late": sum(&|r| r.late),
        "after_end": sum(&|r| r.after_end),
        "authenticated": reports.iter().all(|r| r.authenticated),
        "start_skew_max": reports.iter().map(|r| r.start_skew).fold(0.0, f64::max),
        "left": left,
        "seconds": reports.iter().map(|r| r.seconds).fold(0.0, f64::max),
    })
}

/// Runs the network of `sc` with estimator `e` as processes; feeds `observer`
/// with every step and returns the metrics and the agents' reports. `live`
/// (the live view, `--foxglove`) sees the steps while the agents run
/// ([`crate::live_launch`]). The steps: check the request, open the router,
/// start the coordinator, spawn the agents, wait for them, then read and
/// assemble their reports.
pub fn run_network(
    sc: &Scenario,
    gains_path: &Path,
    e: EstimatorKind,
    opts: &LaunchOpts,
    observer: &mut dyn Observer,
    live: Option<&mut dyn Observer>,
) -> Result<(Metrics, Vec<AgentReport>), Failure> {
    let n = sc.graph.n();
    let (exe, upstream) = preflight(n, opts)?;
    let (router, router_ep) = open_free_router(&upstream)?;
    let key = if opts.net.insecure {
        None
    } else {
        Some(crate::protocol::new_key().map_err(fail)?)
    };
    let run = run_name();
    let mut tap = match live {
        Some(obs) => {
            let auth = crate::live_launch::auth(&run, key.as_deref());
            Some(crate::live_launch::Tap::open(&router, &run, auth, sc, obs)?)
        }
        None => None,
    };
    // The coordinator lives in the router's session: a status is handled where
    // it arrives and an outcome leaves once (no hop through agent 1).
    let auth = match &key {
        Some(k) => crate::protocol::Auth::from_secret(&run, k.trim().as_bytes()),
        None => crate::protocol::Auth::unauthenticated(&run),
    };
    let coordinator = coordinator::Coordinator::start(&router, &run, auth, sc, e, opts.mode)?;
    let spawn = Spawn {
        exe: &exe,
        gains_path,
        estimator: e,
        run: &run,
        router_ep: &router_ep,
        key: key.as_deref(),
        tap: tap.is_some(),
        opts,
    };
    let (mut children, outs) = spawn.all(n)?;
    let (status, exit_order) = wait_for(&mut children, &coordinator, tap.as_mut(), opts.deadline)?;
    if let Some(t) = tap.take() {
        eprintln!("{}", crate::live_launch::summary(&t.finish()));
    }
    drop(children);
    let waiting = coordinator.waiting_for();
    drop(coordinator);
    drop(router);
    let texts: Vec<(String, String)> = outs
        .into_iter()
        .map(|(o, e)| (o.join().unwrap_or_default(), e.join().unwrap_or_default()))
        .collect();
    if INTERRUPTED.load(Ordering::SeqCst) {
        return Err(Failure::interrupted("interrupted: stopped every agent"));
    }
    let failed: Vec<usize> = exit_order
        .iter()
        .copied()
        .filter(|&i| status[i].as_ref().is_some_and(|s| !s.success()))
        .collect();
    if !failed.is_empty() {
        let mut f = first_cause(&failed, &status, &texts);
        if let Some(w) = waiting {
            f.message.push_str(&format!("\n  {w}"));
        }
        return Err(f);
    }
    let reports = read_reports(&texts, e, sc.sim.steps(sc.model.ts))?;
    Ok((assemble(sc, &reports, e, observer), reports))
}

/// Before anything starts: the number of processes, this executable, the
/// ROS 2 options and the upstream router (checked to answer).
fn preflight(n: usize, opts: &LaunchOpts) -> Result<(PathBuf, Vec<String>), Failure> {
    if n > MAX_PROCESSES {
        return Err(Failure::input(format!(
            "launch starts one process per agent on this machine; {n} agents is more than the \
             {MAX_PROCESSES} it allows (use `etfc simulate` for large networks)"
        )));
    }
    catch_interrupts();
    let exe = std::env::current_exe().map_err(|e| fail(format!("finding etfc itself: {e}")))?;
    opts.net.ros2.validate()?;
    let upstream: Vec<String> = opts.net.ros2_router.iter().cloned().collect();
    for u in &upstream {
        crate::net::check_endpoint("--ros2-router", u)?;
        // The launcher's router retries an unreachable upstream forever and in
        // silence, so a ROS 2 router that is not running would go unnoticed.
        crate::net::reachable(
            "--ros2-router",
            u,
            "start the ROS 2 router first (`ros2 run rmw_zenoh_cpp rmw_zenohd`) or give its address",
        )?;
    }
    Ok((exe, upstream))
}

/// The launcher's router on a free loopback port. The port is free when
/// chosen but may be taken before Zenoh binds it (another process's outgoing
/// connection): then it tries another one (5 tries).
fn open_free_router(upstream: &[String]) -> Result<(zenoh::Session, String), Failure> {
    let mut tries = 0;
    loop {
        let ep = format!("tcp/127.0.0.1:{}", free_ports(1)?[0]);
        match open_router(&ep, upstream) {
            Ok(r) => return Ok((r, ep)),
            Err(_) if tries < 4 => tries += 1,
            Err(e) => return Err(e),
        }
    }
}

/// A run name no other launch on this machine uses (process id and time).
fn run_name() -> String {
    format!(
        "run{}x{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    )
}

/// The readers of one child's stdout and stderr.
type Outputs = (
    std::thread::JoinHandle<String>,
    std::thread::JoinHandle<String>,
);

/// What every agent process is started with.
struct Spawn<'a> {
    exe: &'a Path,
    gains_path: &'a Path,
    estimator: EstimatorKind,
    run: &'a str,
    router_ep: &'a str,
    key: Option<&'a str>,
    /// The live view taps the agents' poses.
    tap: bool,
    opts: &'a LaunchOpts,
}

impl Spawn<'_> {
    /// Agent `i`'s command line and environment.
    fn command(&self, i: usize) -> Command {
        let opts = self.opts;
        let mode = match opts.mode {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        };
        let mut cmd = Command::new(self.exe);
        cmd.arg("agent");
        if let Some(s) = &opts.scenario {
            cmd.arg("--scenario").arg(s);
        }
        cmd.arg("--gains")
            .arg(self.gains_path)
            .args(["--id", &(i + 1).to_string()])
            .args(["--estimator", self.estimator.name()])
            .args(["--run", self.run, "--mode", mode])
            .args(["--timeout", &opts.timeout.to_string()])
            .args(["--client", "--connect", self.router_ep])
            .arg("--external-coordinator")
            .arg("--supervised")
            .args(&opts.fault_args)
            .args(opts.net.ros2.to_args())
            .env_remove("ZENOH_CONFIG")
            .env_remove(crate::net::KEY_ENV)
            .env_remove(crate::live_launch::TAP_ENV);
        if self.tap {
            cmd.env(crate::live_launch::TAP_ENV, "1");
        }
        if std::env::var_os(RUNTIME_ENV).is_none() {
            cmd.env(RUNTIME_ENV, CHILD_RUNTIME);
        }
        if let Some(k) = self.key {
            cmd.env(crate::net::KEY_ENV, k);
        }
        // Its own process group: Ctrl-C in the terminal reaches the launcher only.
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        cmd
    }

    /// Starts the `n` agents, each with readers of its stdout and stderr.
    fn all(&self, n: usize) -> Result<(Children, Vec<Outputs>), Failure> {
        let mut children = Children(Vec::with_capacity(n));
        let mut outs = Vec::with_capacity(n);
        for i in 0..n {
            let mut child = self
                .command(i)
                .spawn()
                .map_err(|err| fail(format!("starting agent {}: {err}", i + 1)))?;
            let mut so = child.stdout.take().expect("piped");
            let mut se = child.stderr.take().expect("piped");
            outs.push((
                std::thread::spawn(move || {
                    let mut s = String::new();
                    let _ = so.read_to_string(&mut s);
                    s
                }),
                std::thread::spawn(move || {
                    let mut s = String::new();
                    let _ = se.read_to_string(&mut s);
                    s
                }),
            ));
            children.0.push(child);
        }
        Ok((children, outs))
    }
}

/// Waits for every child, bounded by `deadline` seconds; the first failure
/// stops the wait 300 ms later (so that the knock-on failures arrive and the
/// first real cause can be told from them). Returns each child's exit status
/// and the order in which they exited.
#[allow(clippy::type_complexity)]
fn wait_for(
    children: &mut Children,
    coordinator: &coordinator::Coordinator,
    mut tap: Option<&mut crate::live_launch::Tap<'_, '_>>,
    deadline: f64,
) -> Result<(Vec<Option<std::process::ExitStatus>>, Vec<usize>), Failure> {
    let n = children.0.len();
    let until = Instant::now() + Duration::from_secs_f64(deadline);
    let mut status = vec![None; n];
    let mut exit_order: Vec<usize> = Vec::new();
    let mut grace: Option<Instant> = None;
    while status.iter().any(|s| s.is_none()) {
        if INTERRUPTED.load(Ordering::SeqCst) {
            return Err(Failure::interrupted("interrupted: stopped every agent"));
        }
        for (i, c) in children.0.iter_mut().enumerate() {
            if status[i].is_none() {
                if let Some(st) = c
                    .try_wait()
                    .map_err(|err| fail(format!("waiting for agent {}: {err}", i + 1)))?
                {
                    status[i] = Some(st);
                    exit_order.push(i);
                }
            }
        }
        if grace.is_none() && status.iter().flatten().any(|s| !s.success()) {
            grace = Some(Instant::now() + Duration::from_millis(300));
        }
        if INTERRUPTED.load(Ordering::SeqCst) {
            return Err(Failure::interrupted("interrupted: stopped every agent"));
        }
        if grace.is_some_and(|g| Instant::now() > g) {
            break;
        }
        if Instant::now() > until {
            return Err(fail(format!(
                "the agents did not finish within {deadline:.0} s (--deadline); stopped them all{}",
                coordinator
                    .waiting_for()
                    .map(|w| format!("\n  {w}"))
                    .unwrap_or_default()
            )));
        }
        match tap.as_mut() {
            Some(t) => t.pump(Duration::from_millis(10)),
            None => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    Ok((status, exit_order))
}

/// The agents' reports from their stdout: each of the agent it was started
/// as, with estimator `e` and all `steps` steps.
fn read_reports(
    texts: &[(String, String)],
    e: EstimatorKind,
    steps: usize,
) -> Result<Vec<AgentReport>, Failure> {
    let mut reports = Vec::with_capacity(texts.len());
    for (i, (out, _)) in texts.iter().enumerate() {
        let r: AgentReport = serde_json::from_str(out)
            .map_err(|err| fail(format!("agent {}: unreadable report: {err}", i + 1)))?;
        if r.id != i + 1 || r.estimator != e {
            return Err(fail(format!(
                "agent {}: report of another agent or run",
                i + 1
            )));
        }
        reports.push(r);
    }
    if let Some(r) = reports.iter().find(|r| r.records.len() != steps) {
        return Err(fail(format!(
            "agent {} recorded {} of {steps} steps",
            r.id,
            r.records.len()
        )));
    }
    Ok(reports)
}

/// The network's metrics from the agents' step records, step by step through
/// `observer`, as `simulate` computes them.
fn assemble(
    sc: &Scenario,
    reports: &[AgentReport],
    e: EstimatorKind,
    observer: &mut dyn Observer,
) -> Metrics {
    let steps = sc.sim.steps(sc.model.ts);
    let mut asm = Assembler::new(&sc.model, &sc.graph, &sc.sim, &sc.design.loop_parameters());
    let mut recs: Vec<StepRecord> = Vec::with_capacity(reports.len());
    for k in 0..steps {
        recs.clear();
        recs.extend(reports.iter().map(|r| r.records[k].clone()));
        asm.step(k, &recs, observer);
    }
    let events = reports.iter().map(|r| r.events).collect();
    let wall = reports.iter().map(|r| r.seconds).fold(0.0, f64::max);
    asm.finish(e, events, wall)
}
