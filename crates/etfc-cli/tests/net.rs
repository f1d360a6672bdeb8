//! Agents as processes over Zenoh: `etfc launch` against `etfc simulate` (bit
//! for bit in lockstep, with and without faults), real-time mode, and the
//! failures: an unreachable endpoint, two agents with one id, an agent dying.
//!
//! Every test uses fresh loopback ports and its own run name, and kills what
//! it started when it ends.
#![cfg(feature = "net")]

mod common;

use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Children killed on drop.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The deterministic part of one estimator's results.
fn key_results(v: &Value) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (e, m) in v["estimators"].as_object().expect("estimators") {
        for k in [
            "mean_eta",
            "events",
            "events_per_agent",
            "l2_ratio",
            "rate",
            "steps_outside_theta",
            "steps",
        ] {
            out.push((format!("{e}.{k}"), m[k].to_string()));
        }
    }
    out
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The paper scenario with another final time.
fn paper_with_t_final(tmp: &Tmp, t_final: f64) -> PathBuf {
    let text = run(["scenario", "--example"]).stdout;
    let text = String::from_utf8(text).unwrap();
    let text = text
        .replacen("t_final = 10.0", &format!("t_final = {t_final:?}"), 1)
        .replacen("from = 4.0", "from = 0.1", 1)
        .replacen("to = 4.5", "to = 0.3", 1);
    assert!(text.contains(&format!("t_final = {t_final:?}")));
    let p = tmp.path("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn lockstep_launch_equals_simulate_bit_for_bit_with_the_same_files() {
    let tmp = Tmp::new("lockstep");
    let (a, b) = (tmp.path("sim"), tmp.path("net"));
    let sim = ok_json(&run(["simulate", "--json", "--out", a.to_str().unwrap()]));
    let net = ok_json(&run(["launch", "--json", "--out", b.to_str().unwrap()]));
    assert_eq!(key_results(&sim), key_results(&net));
    assert_eq!(sim["estimators"]["zoh"]["events"], 353);
    for e in ["zoh", "ole", "cle"] {
        let n = &net["estimators"][e]["network"];
        assert_eq!(n["processes"], 3, "{e}");
        assert_eq!(n["rejected"], 0, "{e}");
        // Every message reaches both neighbours (complete graph on 3).
        let events = net["estimators"][e]["events"].as_u64().unwrap();
        assert_eq!(n["received"].as_u64().unwrap(), 2 * events, "{e}");
        // The per-step series (positions, headings, events) are the same file.
        let f = format!("{e}.csv");
        let (x, y) = (
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
        );
        assert!(x == y, "{f} differs between simulate and launch");
    }
}

#[test]
fn lockstep_launch_equals_simulate_under_message_loss_and_delay() {
    let faults = ["--drop", "0.25", "--delay", "1", "--fault-seed", "17"];
    let mut args = vec!["simulate", "--json"];
    args.extend(faults);
    let sim = ok_json(&run(&args));
    args[0] = "launch";
    let net = ok_json(&run(&args));
    assert_eq!(key_results(&sim), key_results(&net));
    assert_eq!(sim["faults"]["drop"], 0.25);
    let clean = ok_json(&run(["simulate", "--json"]));
    assert_ne!(key_results(&sim), key_results(&clean), "faults must matter");
    for e in ["zoh", "ole", "cle"] {
        let n = &net["estimators"][e]["network"];
        let events = net["estimators"][e]["events"].as_u64().unwrap();
        let lost = n["fault_dropped"].as_u64().unwrap();
        assert!(lost > 0, "{e}: 25 % loss must drop some messages");
        // Every message reaches or is lost for both neighbours, except those
        // still in flight (delay 1) when the run ends: at most one per agent.
        let accounted = n["received"].as_u64().unwrap() + lost;
        assert!(
            accounted <= 2 * events && accounted + 6 >= 2 * events,
            "{e}: {n}"
        );
    }
}

#[test]
fn realtime_mode_runs_on_the_clock_and_reports() {
    let tmp = Tmp::new("realtime");
    let sc = paper_with_t_final(&tmp, 0.5);
    let started = Instant::now();
    let net = ok_json(&run([
        "launch",
        sc.to_str().unwrap(),
        "--mode",
        "realtime",
        "--estimator",
        "ole",
        "--json",
    ]));
    let m = &net["estimators"]["ole"];
    assert_eq!(m["steps"], 51);
    assert!(m["mean_eta"].as_f64().unwrap().is_finite());
    assert!(m["events"].as_u64().unwrap() > 0);
    assert_eq!(m["network"]["processes"], 3);
    // 51 ticks of 10 ms: at least half a second of wall time per agent.
    assert!(m["network"]["seconds"].as_f64().unwrap() >= 0.49);
    assert!(started.elapsed() < Duration::from_secs(60));
}

fn spawn_agent(args: &[String]) -> Child {
    Command::new(BIN)
        .arg("agent")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn agent")
}

fn agent_args(id: usize, run: &str, listen: u16, connect: &[u16], extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "--id".into(),
        id.to_string(),
        "--run".into(),
        run.into(),
        "--listen".into(),
        format!("tcp/127.0.0.1:{listen}"),
    ];
    for p in connect {
        v.push("--connect".into());
        v.push(format!("tcp/127.0.0.1:{p}"));
    }
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

/// Waits for a child, at most `limit`; the output, or None on timeout.
fn wait_output(mut c: Child, limit: Duration) -> Option<Output> {
    let end = Instant::now() + limit;
    loop {
        if c.try_wait().unwrap().is_some() {
            return Some(c.wait_with_output().unwrap());
        }
        if Instant::now() > end {
            let _ = c.kill();
            let _ = c.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn an_unreachable_endpoint_is_a_clear_error_after_a_bounded_wait() {
    let started = Instant::now();
    let dead = free_port();
    let c = spawn_agent(&agent_args(
        1,
        "unreach",
        free_port(),
        &[dead],
        &["--timeout", "2"],
    ));
    let o = wait_output(c, Duration::from_secs(30)).expect("the agent must give up");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("not reachable"), "{err}");
    assert!(err.contains(&format!("127.0.0.1:{dead}")), "{err}");
    assert!(started.elapsed() < Duration::from_secs(30));
}

#[test]
fn two_agents_with_the_same_id_are_detected() {
    let (p1, p2) = (free_port(), free_port());
    let a = spawn_agent(&agent_args(2, "dup", p1, &[], &["--timeout", "10"]));
    let b = spawn_agent(&agent_args(2, "dup", p2, &[p1], &["--timeout", "10"]));
    for o in [a, b].map(|c| wait_output(c, Duration::from_secs(40)).expect("must stop")) {
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("same id"), "{err}");
    }
}

/// Starts agents 1..3 of the paper scenario (file `sc`) in a full mesh.
fn start_three(
    run: &str,
    sc: &Path,
    extra: &[&str],
    out: Option<&dyn Fn(usize) -> PathBuf>,
) -> Procs {
    let ports = [free_port(), free_port(), free_port()];
    let mut procs = Procs(Vec::new());
    for i in 0..3 {
        let mut e = vec!["--scenario", sc.to_str().unwrap(), "--estimator", "zoh"];
        e.extend(extra);
        let file = out.map(|f| f(i + 1).to_str().unwrap().to_string());
        if let Some(f) = &file {
            e.extend(["--out", f.as_str()]);
        }
        procs.0.push(spawn_agent(&agent_args(
            i + 1,
            run,
            ports[i],
            &ports[..i],
            &e,
        )));
    }
    procs
}

/// Kills agent 3 once all three are running (after `after`), then collects 1 and 2.
fn kill_third(mut procs: Procs, after: Duration) -> Vec<Output> {
    std::thread::sleep(after);
    let mut third = procs.0.pop().unwrap();
    assert!(
        third.try_wait().unwrap().is_none(),
        "agent 3 must still be running when it is killed"
    );
    third.kill().unwrap();
    third.wait().unwrap();
    let rest: Vec<Child> = procs.0.drain(..).collect();
    rest.into_iter()
        .map(|c| wait_output(c, Duration::from_secs(40)).expect("agents 1, 2 must not hang"))
        .collect()
}

#[test]
fn a_dying_agent_stops_a_lockstep_run_with_a_clear_error() {
    let tmp = Tmp::new("die-lockstep");
    let sc = paper_with_t_final(&tmp, 2000.0);
    let procs = start_three("dielock", &sc, &["--timeout", "10"], None);
    for o in kill_third(procs, Duration::from_millis(2500)) {
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        // Agent 1 or 2 may see the other stop first: either way, a clear error.
        assert!(
            err.contains(" left at step") || err.contains("no word from agents"),
            "{err}"
        );
    }
}

#[test]
fn a_dying_agent_is_reported_in_real_time_and_the_others_finish() {
    let tmp = Tmp::new("die-realtime");
    let sc = paper_with_t_final(&tmp, 4.0);
    let out = |i: usize| tmp.path(&format!("agent{i}.json"));
    let procs = start_three("dierealtime", &sc, &["--mode", "realtime"], Some(&out));
    for (i, o) in kill_third(procs, Duration::from_millis(2500))
        .iter()
        .enumerate()
    {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        let r: Value = serde_json::from_slice(&std::fs::read(out(i + 1)).unwrap()).expect("report");
        let left = r["left"].as_array().expect("left");
        assert_eq!(left.len(), 1, "{r}");
        assert_eq!(left[0][0], 3);
        assert_eq!(r["records"].as_array().unwrap().len(), 401);
    }
}

/// Garbage on a neighbour's key is rejected and counted, and the run is still
/// the simulation's.
#[test]
fn invalid_messages_are_dropped_counted_and_change_nothing() {
    use zenoh::Wait;
    let tmp = Tmp::new("garbage");
    let sc = paper_with_t_final(&tmp, 30.0);
    let out = |i: usize| tmp.path(&format!("agent{i}.json"));
    let ports = [free_port(), free_port(), free_port()];
    // An intruder that connects to every agent and floods agent 1's κ key.
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", "[]".to_string()),
        (
            "connect/endpoints",
            serde_json::to_string(
                &ports
                    .iter()
                    .map(|p| format!("tcp/127.0.0.1:{p}"))
                    .collect::<Vec<_>>(),
            )
            .unwrap(),
        ),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    let session = zenoh::open(c).wait().unwrap();
    let mut procs = Procs(Vec::new());
    for i in 0..3 {
        let file = out(i + 1).to_str().unwrap().to_string();
        let e = [
            "--scenario",
            sc.to_str().unwrap(),
            "--estimator",
            "zoh",
            "--out",
            file.as_str(),
        ];
        procs.0.push(spawn_agent(&agent_args(
            i + 1,
            "garbage",
            ports[i],
            &ports[..i],
            &e,
        )));
    }
    let mut bad_size = etfc::agent::Message {
        sender: 0,
        step: 0,
        round: 0,
        estimator: etfc::estimator::EstimatorKind::Zoh,
        payload: vec![1.0; 5],
    }
    .encode();
    let nan = etfc::agent::Message {
        payload: vec![f64::NAN, 0.0],
        ..etfc::agent::Message::decode(&bad_size).unwrap()
    }
    .encode();
    let end = Instant::now() + Duration::from_secs(60);
    while procs.0.iter_mut().any(|c| c.try_wait().unwrap().is_none()) {
        assert!(Instant::now() < end, "agents must finish");
        for b in [b"not a message".to_vec(), bad_size.clone(), nan.clone()] {
            session.put("etfc/garbage/k/0", b).wait().unwrap();
        }
        bad_size[4] = 99; // also a wrong version from now on
        std::thread::sleep(Duration::from_millis(5));
    }
    for c in procs.0.iter_mut() {
        assert!(c.wait().unwrap().success());
    }
    let sim = ok_json(&run([
        "simulate",
        sc.to_str().unwrap(),
        "--estimator",
        "zoh",
        "--json",
    ]));
    let per_agent = &sim["estimators"]["zoh"]["events_per_agent"];
    let mut rejected = 0;
    for i in 0..3 {
        let r: Value = serde_json::from_slice(&std::fs::read(out(i + 1)).unwrap()).unwrap();
        assert_eq!(r["events"], per_agent[i], "agent {}", i + 1);
        rejected += r["rejected"].as_u64().unwrap();
        if i > 0 {
            assert!(r["rejected"].as_u64().unwrap() > 0, "agent {}: {r}", i + 1);
            assert!(!r["rejections"].as_array().unwrap().is_empty());
        }
    }
    assert!(rejected > 0);
}
