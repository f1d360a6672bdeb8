//! `etfc launch`: N agent processes on this machine over loopback, their
//! results collected into the same metrics, table and files as `simulate`.
//!
//! Every child gets its own free port (bound on `127.0.0.1:0`, then released),
//! listens there and connects to the agents before it; children are killed
//! when the launcher returns, fails or is interrupted (their stdin is a pipe
//! from the launcher: when it closes, a supervised agent exits).

use crate::commands::Failure;
use crate::net::{AgentReport, Mode};
use etfc::agent::StepRecord;
use etfc::estimator::EstimatorKind;
use etfc::metrics::{Metrics, Observer};
use etfc::scenario::Scenario;
use etfc::simulation::Assembler;
use serde_json::json;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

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
}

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
    Failure {
        status: None,
        code: 1,
        message: message.into(),
    }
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
        "left": left,
        "seconds": reports.iter().map(|r| r.seconds).fold(0.0, f64::max),
    })
}

/// Runs the network of `sc` with estimator `e` as processes; feeds `observer`
/// with every step and returns the metrics and the agents' reports.
pub fn run_network(
    sc: &Scenario,
    gains_path: &Path,
    e: EstimatorKind,
    opts: &LaunchOpts,
    observer: &mut dyn Observer,
) -> Result<(Metrics, Vec<AgentReport>), Failure> {
    let n = sc.graph.n();
    if n > 64 {
        return Err(Failure {
            status: None,
            code: 2,
            message: format!(
                "launch starts one process per agent on this machine; {n} agents is more than \
                 the 64 it allows (use `etfc simulate` for large networks)"
            ),
        });
    }
    catch_interrupts();
    let exe = std::env::current_exe().map_err(|e| fail(format!("finding etfc itself: {e}")))?;
    let ports = free_ports(n)?;
    let run = format!(
        "run{}x{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    );
    let mode = match opts.mode {
        Mode::Lockstep => "lockstep",
        Mode::Realtime => "realtime",
    };
    let mut children = Children(Vec::with_capacity(n));
    let mut outs = Vec::with_capacity(n);
    for i in 0..n {
        let mut cmd = Command::new(&exe);
        cmd.arg("agent");
        if let Some(s) = &opts.scenario {
            cmd.arg("--scenario").arg(s);
        }
        cmd.arg("--gains")
            .arg(gains_path)
            .args(["--id", &(i + 1).to_string()])
            .args(["--estimator", e.name()])
            .args(["--run", &run, "--mode", mode])
            .args(["--timeout", &opts.timeout.to_string()])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[i])])
            .arg("--supervised")
            .args(&opts.fault_args);
        for p in &ports[..i] {
            cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
        }
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd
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
    // Wait for every child, bounded; the first failure stops the others.
    let deadline = Instant::now() + Duration::from_secs_f64(opts.deadline);
    let mut status = vec![None; n];
    while status.iter().any(|s| s.is_none()) {
        for (i, c) in children.0.iter_mut().enumerate() {
            if status[i].is_none() {
                if let Some(st) = c
                    .try_wait()
                    .map_err(|err| fail(format!("waiting for agent {}: {err}", i + 1)))?
                {
                    status[i] = Some(st);
                }
            }
        }
        if status.iter().flatten().any(|s| !s.success()) {
            break;
        }
        if INTERRUPTED.load(Ordering::SeqCst) {
            return Err(Failure {
                status: None,
                code: 130,
                message: "interrupted: stopped every agent".into(),
            });
        }
        if Instant::now() > deadline {
            return Err(fail(format!(
                "the agents did not finish within {:.0} s (--deadline); stopped them all",
                opts.deadline
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(children);
    let texts: Vec<(String, String)> = outs
        .into_iter()
        .map(|(o, e)| (o.join().unwrap_or_default(), e.join().unwrap_or_default()))
        .collect();
    if let Some(i) = status
        .iter()
        .position(|s| s.as_ref().is_some_and(|s| !s.success()))
    {
        let err = texts[i].1.trim();
        let last = err.lines().last().unwrap_or("(no message)");
        return Err(fail(format!(
            "agent {} failed ({}): {}",
            i + 1,
            status[i].as_ref().unwrap(),
            last.trim_start_matches("error: ")
        )));
    }
    let mut reports = Vec::with_capacity(n);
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
    let steps = sc.sim.steps(sc.model.ts);
    if let Some(r) = reports.iter().find(|r| r.records.len() != steps) {
        return Err(fail(format!(
            "agent {} recorded {} of {steps} steps",
            r.id,
            r.records.len()
        )));
    }
    let mut asm = Assembler::new(&sc.model, &sc.graph, &sc.sim);
    let mut recs: Vec<StepRecord> = Vec::with_capacity(n);
    for k in 0..steps {
        recs.clear();
        recs.extend(reports.iter().map(|r| r.records[k].clone()));
        asm.step(k, &recs, observer);
    }
    let events = reports.iter().map(|r| r.events).collect();
    let wall = reports.iter().map(|r| r.seconds).fold(0.0, f64::max);
    Ok((asm.finish(e, events, wall), reports))
}
