//! Agents as processes over Zenoh: `etfc launch` against `etfc simulate` (bit
//! for bit in lockstep, with and without faults), real-time mode, and the
//! failures: an unreachable endpoint, two agents with one id, an agent dying.
//! Attacks are injected by a separate Zenoh session opened here (not an
//! agent), which builds its frames from the documented format
//! (docs/network.md) with its own HMAC code.
//!
//! Every test uses fresh loopback ports and its own run name, and kills what
//! it started when it ends.
#![cfg(feature = "net")]

use crate::common::*;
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
        // Every message reaches both neighbors (complete graph on 3).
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
        // Every message reaches or is lost for both neighbors, except those
        // still in flight (delay 1) when the run ends: at most one per agent.
        let accounted = n["received"].as_u64().unwrap() + lost;
        assert!(
            accounted <= 2 * events && accounted + 6 >= 2 * events,
            "{e}: {n}"
        );
    }
}

/// `[faults] age_delayed`: the agents' lockstep run with a delay ages the
/// delayed κ exactly as `simulate` does, and ageing changes the OLE's run.
#[test]
fn lockstep_ageing_of_delayed_messages_equals_simulate() {
    let tmp = Tmp::new("ageing");
    let base = std::fs::read_to_string(paper_with_t_final(&tmp, 1.0)).unwrap();
    let with = |age: bool| {
        let p = tmp.path(&format!("aged-{age}.toml"));
        std::fs::write(
            &p,
            format!("{base}\n[faults]\ndelay = 2\nage_delayed = {age}\n"),
        )
        .unwrap();
        p
    };
    let (aged, plain) = (with(true), with(false));
    let sc = aged.to_str().unwrap();
    let sim = ok_json(&run(["simulate", sc, "--json", "--estimator", "ole"]));
    let net = ok_json(&run(["launch", sc, "--json", "--estimator", "ole"]));
    assert_eq!(key_results(&sim), key_results(&net));
    assert_eq!(sim["faults"]["age_delayed"], true, "{}", sim["faults"]);
    let not_aged = ok_json(&run([
        "simulate",
        plain.to_str().unwrap(),
        "--json",
        "--estimator",
        "ole",
    ]));
    assert_ne!(
        key_results(&sim),
        key_results(&not_aged),
        "ageing must matter"
    );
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

/// The frame format of docs/network.md, built independently of the binary.
#[allow(clippy::too_many_arguments)]
fn seal(
    key: &[u8],
    run: &str,
    kind: u8,
    flag: u8,
    sender: u32,
    step: u64,
    round: u32,
    words: &[u64],
) -> Vec<u8> {
    use hmac::{Hmac, Mac};
    use sha2::{Digest, Sha256};
    let run_id = &Sha256::digest(run.as_bytes())[..8];
    let mut b = b"ETFC".to_vec();
    b.extend_from_slice(&[2, kind, flag, 0]);
    b.extend_from_slice(run_id);
    b.extend_from_slice(&sender.to_le_bytes());
    b.extend_from_slice(&step.to_le_bytes());
    b.extend_from_slice(&round.to_le_bytes());
    b.extend_from_slice(&(words.len() as u32).to_le_bytes());
    for w in words {
        b.extend_from_slice(&w.to_le_bytes());
    }
    let mut mac = Hmac::<Sha256>::new_from_slice(key).unwrap();
    mac.update(&b);
    b.extend_from_slice(&mac.finalize().into_bytes());
    b
}

/// The public key of unauthenticated runs (docs/network.md).
const PUBLIC_KEY: &[u8] = b"etfc unauthenticated run";

/// A Zenoh session that is not an agent, connected to `ports`.
fn intruder(ports: &[u16]) -> zenoh::Session {
    use zenoh::Wait;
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
    zenoh::open(c).wait().unwrap()
}

/// Runs agents 1..3 (ZOH, paper scenario over 30 s) in a mesh while `attack`
/// publishes through a foreign session every 5 ms; returns their reports,
/// the simulation's results and the agents' peak resident memory (kB).
fn attacked_run(
    tag: &str,
    key: Option<&Path>,
    attack: &dyn Fn(&zenoh::Session, &str, u64),
) -> (Vec<Value>, Value, u64) {
    let tmp = Tmp::new(tag);
    let sc = paper_with_t_final(&tmp, 30.0);
    let out = |i: usize| tmp.path(&format!("agent{i}.json"));
    let ports = [free_port(), free_port(), free_port()];
    let session = intruder(&ports);
    let mut procs = Procs(Vec::new());
    for i in 0..3 {
        let file = out(i + 1).to_str().unwrap().to_string();
        let mut e = vec![
            "--scenario".to_string(),
            sc.to_str().unwrap().to_string(),
            "--estimator".into(),
            "zoh".into(),
            "--out".into(),
            file,
        ];
        if let Some(k) = key {
            e.extend(["--key-file".into(), k.to_str().unwrap().to_string()]);
        }
        let e: Vec<&str> = e.iter().map(|s| s.as_str()).collect();
        procs.0.push(spawn_agent(&agent_args(
            i + 1,
            tag,
            ports[i],
            &ports[..i],
            &e,
        )));
    }
    let end = Instant::now() + Duration::from_secs(90);
    let mut i = 0u64;
    let mut peak_kb = 0u64;
    while procs.0.iter_mut().any(|c| c.try_wait().unwrap().is_none()) {
        assert!(Instant::now() < end, "agents must finish");
        attack(&session, tag, i);
        i += 1;
        for c in &procs.0 {
            let status = std::fs::read_to_string(format!("/proc/{}/status", c.id()));
            if let Some(kb) = status.ok().and_then(|t| {
                t.lines()
                    .find(|l| l.starts_with("VmRSS:"))
                    .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
            }) {
                peak_kb = peak_kb.max(kb);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut failed = String::new();
    for (i, c) in procs.0.iter_mut().enumerate() {
        let st = c.wait().unwrap();
        if !st.success() {
            let mut err = String::new();
            if let Some(mut e) = c.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut e, &mut err);
            }
            failed.push_str(&format!("agent {} under attack: {st}: {err}\n", i + 1));
        }
    }
    assert!(failed.is_empty(), "{failed}");
    let sim = ok_json(&run([
        "simulate",
        sc.to_str().unwrap(),
        "--estimator",
        "zoh",
        "--json",
    ]));
    let reports = (1..=3)
        .map(|i| serde_json::from_slice(&std::fs::read(out(i)).unwrap()).unwrap())
        .collect();
    (reports, sim, peak_kb)
}

fn rejected(reports: &[Value], class: &str) -> u64 {
    reports
        .iter()
        .map(|r| r["rejected_by"][class].as_u64().unwrap_or(0))
        .sum()
}

/// Every agent's events are the simulation's.
fn assert_as_simulated(reports: &[Value], sim: &Value) {
    let per_agent = &sim["estimators"]["zoh"]["events_per_agent"];
    for (i, r) in reports.iter().enumerate() {
        assert_eq!(r["events"], per_agent[i], "agent {}: {r}", i + 1);
        assert_eq!(
            r["records"].as_array().unwrap().len(),
            sim["estimators"]["zoh"]["steps"].as_u64().unwrap() as usize
        );
    }
}

/// Well-formed forgeries of every kind, signed with a key that is not the
/// run's: a κ claiming a neighbor, a cross-key κ, round statuses, outcomes,
/// go and done, hellos with another nonce, a 1e300 payload and a flood of
/// future steps. All are refused by the tag; the run is the simulation's.
#[test]
fn forgeries_cannot_change_an_authenticated_run() {
    let tmp = Tmp::new("authkey");
    let key = tmp.write("run.key", "0123456789abcdef0123456789abcdef\n");
    let attack = |s: &zenoh::Session, run: &str, i: u64| {
        use zenoh::Wait;
        let k = |suffix: &str| format!("etfc/{run}/{suffix}");
        let sign = |kind, flag, sender, step, round, words: &[u64]| {
            seal(PUBLIC_KEY, run, kind, flag, sender, step, round, words)
        };
        let p = [0.5f64.to_bits(), (-0.25f64).to_bits()];
        let big = [1e300f64.to_bits(), 0];
        for (key, b) in [
            (k("k/0"), sign(0, 0, 0, i / 4, 0, &p)),
            (k("k/1"), sign(0, 0, 2, i / 4, 0, &p)),
            (k("k/2"), sign(0, 0, 2, i / 4, 0, &big)),
            (k("k/0"), sign(0, 0, 0, i + 1_000_000, 0, &p)),
            (k("k/0"), sign(0, 0, 0, u64::MAX, u32::MAX, &p)),
            (k("s/1"), sign(2, 1, 1, i / 4, 0, &[])),
            (k("s/2"), sign(5, 0, 2, 0, 0, &[])),
            (k("c"), sign(3, 0, 0, i / 4, 0, &[0])),
            (k("c"), sign(4, 0, 0, 0, 0, &[0])),
            (k("c"), sign(5, 0, 0, 0, 0, &[])),
            (k("h/2"), sign(1, 1, 2, 0, 0, &[i])),
            (k("h/0"), sign(1, 1, 0, 0, 0, &[i])),
        ] {
            s.put(key, b).wait().unwrap();
        }
    };
    let (reports, sim, _) = attacked_run("authrun", Some(&key), &attack);
    assert_as_simulated(&reports, &sim);
    for r in &reports {
        assert_eq!(r["authenticated"], true);
        // Nothing but the tag was needed to refuse them.
        let by = r["rejected_by"].as_object().unwrap();
        assert!(by.keys().all(|c| c == "auth"), "{r}");
    }
    assert!(rejected(&reports, "auth") > 0);
}

/// Without a run key (public tag), the bindings still hold: a κ or hello
/// claiming another agent on a key is refused (sender), a 1e300 payload
/// is refused (bound), and κ and statuses for far-future steps are refused
/// (window) — the run is still the simulation's.
#[test]
fn an_unauthenticated_run_binds_senders_and_bounds_payloads_and_steps() {
    let attack = |s: &zenoh::Session, run: &str, i: u64| {
        use zenoh::Wait;
        let k = |suffix: &str| format!("etfc/{run}/{suffix}");
        let sign = |kind, flag, sender, step, round, words: &[u64]| {
            seal(PUBLIC_KEY, run, kind, flag, sender, step, round, words)
        };
        let p = [0.5f64.to_bits(), (-0.25f64).to_bits()];
        let big = [1e300f64.to_bits(), 0];
        for (key, b) in [
            // Cross-key: agent 3's claim on agent 2's key.
            (k("k/1"), sign(0, 0, 2, i / 4, 0, &p)),
            (k("h/1"), sign(1, 1, 2, 0, 0, &[i])),
            (k("s/1"), sign(2, 1, 0, i / 4, 0, &[])),
            // A 1e300 payload on a neighbor's own key.
            (k("k/0"), sign(0, 0, 0, i / 4, 0, &big)),
            // Future steps (a flood) and the largest step.
            (k("k/0"), sign(0, 0, 0, i + 1_000_000, 0, &p)),
            (k("k/2"), sign(0, 0, 2, u64::MAX, u32::MAX, &p)),
            (k("s/2"), sign(2, 1, 2, u64::MAX - i, 0, &[])),
            // Garbage.
            (k("k/0"), b"not a message".to_vec()),
        ] {
            s.put(key, b).wait().unwrap();
        }
        // A flood of well-formed κ for future steps.
        for d in 0..200u64 {
            let b = sign(0, 0, 0, 1_000 + i * 200 + d, 0, &p);
            s.put(k("k/0"), b).wait().unwrap();
        }
    };
    let (reports, sim, peak_kb) = attacked_run("unauthrun", None, &attack);
    // Memory stays bounded under the flood (measured: docs/network.md).
    eprintln!("peak agent RSS under the flood: {peak_kb} kB");
    assert!(peak_kb < 200_000, "{peak_kb} kB");
    assert_as_simulated(&reports, &sim);
    for r in &reports {
        assert_eq!(r["authenticated"], false);
    }
    for class in ["sender", "bound", "window", "malformed"] {
        assert!(rejected(&reports, class) > 0, "{class}: {reports:?}");
    }
    assert_eq!(rejected(&reports, "auth"), 0);
}

/// Agents in client mode through `etfc router` (a Zenoh router session, the
/// implementation zenohd wraps) equal the simulation.
#[test]
fn agents_through_a_router_equal_simulate() {
    let tmp = Tmp::new("router");
    let sc = paper_with_t_final(&tmp, 2.0);
    let key = tmp.write("run.key", "router-test-key-0123456789");
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut procs = Procs(vec![Command::new(BIN)
        .args(["router", "--listen", &ep])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()]);
    let out = |i: usize| tmp.path(&format!("agent{i}.json"));
    let mut agents = Vec::new();
    for i in 1..=3 {
        agents.push(
            Command::new(BIN)
                .arg("agent")
                .args(["--id", &i.to_string(), "--run", "viarouter"])
                .args(["--client", "--connect", &ep])
                .args(["--key-file", key.to_str().unwrap()])
                .args(["--scenario", sc.to_str().unwrap(), "--estimator", "ole"])
                .args(["--out", out(i).to_str().unwrap(), "--timeout", "30"])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        );
    }
    for c in agents {
        let o = wait_output(c, Duration::from_secs(60)).expect("agents must finish");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    drop(procs.0.pop());
    let sim = ok_json(&run([
        "simulate",
        sc.to_str().unwrap(),
        "--estimator",
        "ole",
        "--json",
    ]));
    let per_agent = &sim["estimators"]["ole"]["events_per_agent"];
    for i in 1..=3 {
        let r: Value = serde_json::from_slice(&std::fs::read(out(i)).unwrap()).unwrap();
        assert_eq!(r["events"], per_agent[i - 1], "agent {i}: {r}");
        assert_eq!(r["rejected"], 0);
    }
}

/// 64 processes in lockstep (random 6-regular, 0.5 s) equal the simulation.
#[test]
fn sixty_four_agents_in_lockstep_equal_simulate() {
    let tmp = Tmp::new("sixtyfour");
    let sc = regular_scenario(64, 0.5);
    let p = tmp.write("regular64.toml", &sc);
    let sim = ok_json(&run([
        "simulate",
        p.to_str().unwrap(),
        "--json",
        "--estimator",
        "ole",
    ]));
    let net = ok_json(&run([
        "launch",
        p.to_str().unwrap(),
        "--json",
        "--estimator",
        "ole",
    ]));
    assert_eq!(key_results(&sim), key_results(&net));
    let n = &net["estimators"]["ole"]["network"];
    assert_eq!(n["processes"], 64);
    assert_eq!(n["rejected"], 0);
    assert_eq!(n["authenticated"], true);
}

/// `n` unicycles on a random 6-regular graph (normalized weights), a circle
/// of references and a pulse.
fn regular_scenario(n: usize, t_final: f64) -> String {
    format!(
        "name = \"regular-{n}\"\n[agent]\nmodel = \"unicycle\"\n[graph]\n\
         kind = \"random-regular\"\nagents = {n}\ndegree = 6\nseed = 1\nnormalized = true\n\
         [design]\nsigma = 1e-3\n[simulation]\nt_final = {t_final:?}\n\
         estimators = [\"ole\"]\nreference_circle = 0.5\n[[disturbance]]\nagent = 1\n\
         channel = 1\nvalue = 10.0\nfrom = 0.1\nto = 0.2\n"
    )
}

/// Real time from a common start instant: on a clean loopback run almost no
/// message is late, and the first ticks are within a few ms of the instant.
#[test]
fn realtime_agents_share_a_start_instant() {
    let tmp = Tmp::new("clock");
    let sc = paper_with_t_final(&tmp, 1.0);
    let net = ok_json(&run([
        "launch",
        sc.to_str().unwrap(),
        "--mode",
        "realtime",
        "--estimator",
        "zoh",
        "--json",
    ]));
    let n = &net["estimators"]["zoh"]["network"];
    let received = n["received"].as_u64().unwrap();
    let late = n["late"].as_u64().unwrap();
    assert!(received > 20, "{n}");
    let skew = n["start_skew_max"].as_f64().unwrap();
    // Lateness and skew measure the OS scheduler as much as etfc: on a machine
    // busier than its cores (other test binaries, other jobs) the agents'
    // processes wait for a core, so only the loose bound is asserted there.
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get()) as f64;
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .unwrap_or(0.0);
    if load > cores {
        eprintln!("load {load} > {cores} cores: asserting only skew < 1 s ({n})");
        assert!(skew < 1.0, "{n}");
        return;
    }
    assert!(late * 20 <= received, "more than 5 % late: {n}");
    assert!(skew < 0.1, "{n}");
}

#[test]
fn bad_network_input_is_named() {
    let tmp = Tmp::new("badnet");
    let cfg = tmp.write("zenoh.json5", "{ mode: ");
    let o = run([
        "agent",
        "--id",
        "1",
        "--zenoh-config",
        cfg.to_str().unwrap(),
    ]);
    assert_bad_input(&o, &["zenoh.json5"]);
    let missing = tmp.path("nokey");
    let o = run([
        "agent",
        "--id",
        "1",
        "--key-file",
        missing.to_str().unwrap(),
    ]);
    assert_bad_input(&o, &["--key-file", "nokey"]);
    let short = tmp.write("short.key", "abc");
    let o = run(["agent", "--id", "1", "--key-file", short.to_str().unwrap()]);
    assert_bad_input(&o, &["short.key", "16"]);
    let o = run(["agent", "--id", "1", "--listen", "tcp/0.0.0.0:7447"]);
    assert_bad_input(&o, &["tcp/0.0.0.0:7447", "--allow-remote"]);
    let o = run(["router", "--listen", "tcp/0.0.0.0:7447"]);
    assert_bad_input(&o, &["--allow-remote"]);
    // A router nobody runs is input the user must change: exit 2 naming the
    // option and the address, without waiting for --timeout (default 30 s).
    let dead = format!("tcp/127.0.0.1:{}", free_port());
    let o = run(["agent", "--id", "1", "--client", "--connect", &dead]);
    assert_bad_input(&o, &["--connect", &dead, "no router answers"]);
    assert!(
        !stderr(&o).contains(".rs:"),
        "no source paths: {}",
        stderr(&o)
    );
    // A name that does not resolve, the same.
    let o = run([
        "agent",
        "--id",
        "1",
        "--client",
        "--connect",
        "tcp/999.1.1.1:7447",
    ]);
    assert_bad_input(&o, &["--connect tcp/999.1.1.1:7447", "cannot resolve"]);
}
