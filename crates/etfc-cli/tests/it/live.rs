//! End-to-end tests of the live view (`--foxglove ADDR`): a WebSocket client
//! speaks the Foxglove WebSocket protocol to a running `etfc simulate`,
//! subscribes, decodes pose messages (byte for byte the messages of the MCAP
//! recording of the same run), disconnects mid-run; the run's results equal
//! the run without a live view. Bad addresses exit 2 naming the option.

use crate::common::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Kills the child when the test fails before waiting for it.
struct Kill(Option<Child>);

impl Drop for Kill {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The paper scenario shortened to `t_final` seconds.
fn short_paper(tmp: &Tmp, t_final: f64) -> std::path::PathBuf {
    let text = stdout(&run(["scenario", "--example"]));
    let text = text
        .replacen("t_final = 10.0", &format!("t_final = {t_final:?}"), 1)
        .replacen("from = 4.0", "from = 0.1", 1)
        .replacen("to = 4.5", "to = 0.3", 1);
    assert!(text.contains(&format!("t_final = {t_final:?}")));
    tmp.write("short.toml", &text)
}

/// Connects to the live view, offering the Foxglove subprotocol, retrying
/// until the server listens.
fn connect(port: u16) -> WebSocket<TcpStream> {
    let end = Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(stream) = TcpStream::connect(("127.0.0.1", port)) {
            let mut req = format!("ws://127.0.0.1:{port}/")
                .into_client_request()
                .unwrap();
            req.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                "foxglove.websocket.v1".parse().unwrap(),
            );
            stream
                .set_read_timeout(Some(Duration::from_secs(30)))
                .unwrap();
            let (ws, resp) = tungstenite::client(req, stream).expect("WebSocket handshake");
            assert_eq!(
                resp.headers()
                    .get("Sec-WebSocket-Protocol")
                    .and_then(|v| v.to_str().ok()),
                Some("foxglove.websocket.v1")
            );
            return ws;
        }
        assert!(Instant::now() < end, "the live view never listened");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_viewer_decodes_poses_and_the_run_is_unchanged() {
    let tmp = Tmp::new("live");
    let scen = short_paper(&tmp, 2.0);
    // The reference: the same run without a live view, recorded to MCAP.
    let rec = tmp.path("ref.mcap");
    let want = ok_json(&run([
        "simulate",
        s(&scen),
        "--estimator",
        "zoh",
        "--json",
        "--mcap",
        s(&rec),
    ]));
    let bytes = std::fs::read(&rec).unwrap();
    let mut recorded: BTreeMap<(String, u64), Vec<u8>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        recorded.insert((m.channel.topic.clone(), m.log_time), m.data.to_vec());
    }

    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let child = Command::new(BIN)
        .args(["simulate", s(&scen), "--estimator", "zoh", "--json"])
        .args(["--foxglove", &addr, "--foxglove-wait", "60"])
        .args(["--foxglove-speed", "2"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = Kill(Some(child));
    let mut ws = connect(port);

    // serverInfo, then the channels (advertise; possibly in several parts).
    let mut topics: BTreeMap<String, (u64, Value)> = BTreeMap::new();
    let mut saw_info = false;
    let all = [
        "/events",
        "/zoh/scene",
        "/zoh/agents",
        "/zoh/metrics",
        "/zoh/formation_error",
    ];
    while !all.iter().all(|t| topics.contains_key(*t)) {
        match ws.read().expect("a server message") {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                match v["op"].as_str() {
                    Some("serverInfo") => saw_info = true,
                    Some("advertise") => {
                        for c in v["channels"].as_array().unwrap() {
                            assert_eq!(c["encoding"], "json");
                            assert_eq!(c["schemaEncoding"], "jsonschema");
                            let schema: Value =
                                serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
                            assert!(schema.is_object());
                            topics.insert(
                                c["topic"].as_str().unwrap().to_string(),
                                (c["id"].as_u64().unwrap(), c.clone()),
                            );
                        }
                    }
                    other => panic!("unexpected op {other:?}"),
                }
            }
            other => panic!("unexpected message before subscribing: {other:?}"),
        }
    }
    assert!(saw_info);
    assert_eq!(topics["/zoh/scene"].1["schemaName"], "foxglove.SceneUpdate");
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 7, "channelId": topics["/zoh/scene"].0},
        {"id": 9, "channelId": topics["/zoh/metrics"].0},
    ]});
    ws.send(Message::text(sub.to_string())).unwrap();

    // Binary messageData: opcode 1, subscription id, log time, the JSON.
    let (mut scenes, mut metrics) = (0, 0);
    while scenes < 5 || metrics < 5 {
        let Message::Binary(b) = ws.read().expect("messageData") else {
            continue;
        };
        assert_eq!(b[0], 1, "opcode");
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
        let payload = &b[13..];
        let topic = match sub {
            7 => "/zoh/scene",
            9 => "/zoh/metrics",
            other => panic!("subscription {other} was never asked for"),
        };
        // The same message as in the recording of the same run.
        let want_bytes = &recorded[&(topic.to_string(), t)];
        assert_eq!(payload, &want_bytes[..], "{topic} at {t} ns");
        if sub == 7 {
            let v: Value = serde_json::from_slice(payload).unwrap();
            let agents = v["entities"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e["id"] == "agents")
                .unwrap();
            let arrows = agents["arrows"].as_array().unwrap();
            assert_eq!(arrows.len(), 3);
            for a in arrows {
                let q = &a["pose"]["orientation"];
                let (z, w) = (q["z"].as_f64().unwrap(), q["w"].as_f64().unwrap());
                assert!((z * z + w * w - 1.0).abs() < 1e-5, "a unit quaternion");
                assert!(a["pose"]["position"]["x"].as_f64().unwrap().is_finite());
            }
            scenes += 1;
        } else {
            metrics += 1;
        }
    }
    // Leave mid-run without a goodbye: the run goes on.
    drop(ws);

    let c = child.0.take().unwrap();
    let out = c.wait_with_output().unwrap();
    let got = ok_json(&out);
    assert_eq!(strip_times(&got), strip_times(&want));
    let err = stderr(&out);
    assert!(err.contains(&format!("live view: ws://{addr}")), "{err}");
    assert!(err.contains("1 viewer(s)"), "{err}");
}

#[test]
fn bad_live_addresses_exit_2_naming_the_option() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let o = run(["simulate", "--estimator", "zoh", "--foxglove", &addr]);
    assert_bad_input(&o, &["--foxglove", &addr, "cannot listen"]);
    let o = run(["paper", "--foxglove", "no-such-host-or-port"]);
    assert_bad_input(&o, &["--foxglove", "HOST:PORT"]);
    let o = run(["paper", "--foxglove", "--foxglove-speed=-1"]);
    assert_bad_input(&o, &["--foxglove-speed"]);
    let o = run(["paper", "--foxglove-speed", "2"]);
    assert_code(&o, 2);
    // launch's view follows the agents: no pacing to ask for; a taken address
    // is refused before any agent starts.
    let o = run(["launch", "--foxglove", "--foxglove-speed", "0.5"]);
    assert_bad_input(&o, &["--foxglove-speed", "launch"]);
    let o = run(["launch", "--estimator", "zoh", "--foxglove", &addr]);
    assert_bad_input(&o, &["--foxglove", &addr, "cannot listen"]);
}

/// How many processes have `pid` as their parent (Linux: `/proc/*/stat`).
fn children_of(pid: u32) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        // `pid (comm) state ppid …`; comm may hold spaces and parentheses.
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
            continue;
        };
        let ppid = rest
            .split_whitespace()
            .nth(1)
            .and_then(|p| p.parse::<u32>().ok());
        n += usize::from(ppid == Some(pid));
    }
    n
}

/// The `agents` entity (one arrow per drawn agent) of a scene message.
fn arrows(scene: &[u8]) -> Value {
    let v: Value = serde_json::from_slice(scene).unwrap();
    v["entities"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["id"] == "agents")
        .unwrap()["arrows"]
        .clone()
}

#[test]
fn launch_shows_the_agents_poses_while_they_run() {
    let tmp = Tmp::new("live-launch");
    // The reference: the same (lockstep = bit for bit) run simulated and recorded.
    let rec = tmp.path("ref.mcap");
    let want = ok_json(&run([
        "simulate",
        "--estimator",
        "zoh",
        "--json",
        "--mcap",
        s(&rec),
    ]));
    let bytes = std::fs::read(&rec).unwrap();
    let mut recorded: BTreeMap<(String, u64), Vec<u8>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        recorded.insert((m.channel.topic.clone(), m.log_time), m.data.to_vec());
    }
    let last_ns = recorded
        .keys()
        .filter(|(t, _)| t == "/zoh/metrics")
        .map(|(_, ns)| *ns)
        .max()
        .unwrap();

    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let child = Command::new(BIN)
        .args(["launch", "--estimator", "zoh", "--json"])
        .args(["--foxglove", &addr, "--foxglove-wait", "60"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut child = Kill(Some(child));
    let mut ws = connect(port);
    let mut ids: BTreeMap<String, u64> = BTreeMap::new();
    while !(ids.contains_key("/zoh/scene") && ids.contains_key("/zoh/metrics")) {
        if let Message::Text(t) = ws.read().expect("a server message") {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    let topic = c["topic"].as_str().unwrap().to_string();
                    ids.insert(topic, c["id"].as_u64().unwrap());
                }
            }
        }
    }
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": ids["/zoh/scene"]},
        {"id": 2, "channelId": ids["/zoh/metrics"]},
    ]});
    ws.send(Message::text(sub.to_string())).unwrap();

    let (mut scenes, mut metrics, mut during) = (0, 0, 0);
    while scenes < 20 || metrics < 20 {
        let Message::Binary(b) = ws.read().expect("messageData") else {
            continue;
        };
        // Live: the agent processes (the launcher's children) still run, and
        // the message is of a step before the last.
        let agents = children_of(pid);
        let running = child.0.as_mut().unwrap().try_wait().unwrap().is_none();
        assert_eq!(b[0], 1, "opcode");
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
        let payload = &b[13..];
        if running && agents == 3 && t < last_ns {
            during += 1;
        }
        // The poses and metrics of the simulated run's recording.
        if sub == 1 {
            let want = &recorded[&("/zoh/scene".to_string(), t)];
            let got = arrows(payload);
            assert_eq!(got.as_array().unwrap().len(), 3);
            assert_eq!(got, arrows(want), "scene at {t} ns");
            scenes += 1;
        } else {
            assert_eq!(sub, 2);
            let want = &recorded[&("/zoh/metrics".to_string(), t)];
            assert_eq!(payload, &want[..], "metrics at {t} ns");
            metrics += 1;
        }
    }
    assert!(during > 0, "no message arrived while the agents ran");
    // Leave mid-run without a goodbye: the run goes on, its results unchanged.
    drop(ws);
    let c = child.0.take().unwrap();
    let out = c.wait_with_output().unwrap();
    let got = ok_json(&out);
    for k in [
        "mean_eta",
        "events",
        "events_per_agent",
        "l2_ratio",
        "steps",
    ] {
        assert_eq!(
            got["estimators"]["zoh"][k], want["estimators"]["zoh"][k],
            "{k}"
        );
    }
    let err = stderr(&out);
    assert!(err.contains("steps shown while the agents ran"), "{err}");
}
