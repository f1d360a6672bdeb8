//! End-to-end tests of the live view (`--foxglove ADDR`): a WebSocket client
//! speaks the Foxglove WebSocket protocol to a running `etfc simulate`,
//! subscribes, decodes pose messages with the advertised protobuf schemas
//! (byte for byte the messages of the MCAP recording of the same run), disconnects mid-run; the run's results equal
//! the run without a live view. Bad addresses exit 2 naming the option.

use crate::common::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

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

/// A test viewer: a WebSocket client of the Foxglove protocol, and the
/// channels the server advertised (by topic: the advertise entry).
struct Viewer {
    ws: WebSocket<TcpStream>,
    channels: BTreeMap<String, Value>,
    saw_info: bool,
}

impl Viewer {
    /// Connects to the live view on `port`, offering the Foxglove subprotocol
    /// (retrying until the server listens), and reads `serverInfo` and
    /// `advertise` until every topic of `topics` is advertised.
    fn connect(port: u16, topics: &[&str]) -> Self {
        let end = Instant::now() + Duration::from_secs(60);
        let ws = loop {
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
                break ws;
            }
            assert!(Instant::now() < end, "the live view never listened");
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut v = Viewer {
            ws,
            channels: BTreeMap::new(),
            saw_info: false,
        };
        while !topics.iter().all(|t| v.channels.contains_key(*t)) {
            let Message::Text(t) = v.ws.read().expect("a server message") else {
                panic!("a binary message before subscribing");
            };
            let m: Value = serde_json::from_str(&t).unwrap();
            match m["op"].as_str() {
                Some("serverInfo") => v.saw_info = true,
                Some("advertise") => {
                    for c in m["channels"].as_array().unwrap() {
                        let topic = c["topic"].as_str().unwrap().to_string();
                        v.channels.insert(topic, c.clone());
                    }
                }
                other => panic!("unexpected op {other:?}"),
            }
        }
        v
    }

    /// Subscribes: (subscription id, topic) each.
    fn subscribe(&mut self, subs: &[(u32, &str)]) {
        let subs: Vec<Value> = subs
            .iter()
            .map(|(id, t)| serde_json::json!({"id": id, "channelId": self.channels[*t]["id"]}))
            .collect();
        let m = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        self.ws.send(Message::text(m.to_string())).unwrap();
    }

    /// The next binary `messageData`: opcode 1, then subscription id (u32
    /// LE), log time (u64 LE, ns) and the message.
    fn next_data(&mut self) -> (u32, u64, Vec<u8>) {
        loop {
            let Message::Binary(b) = self.ws.read().expect("messageData") else {
                continue;
            };
            assert_eq!(b[0], 1, "opcode");
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
            return (sub, t, b[13..].to_vec());
        }
    }

    /// A message of `topic` decoded with the schema the server advertised.
    fn decode(&self, topic: &str, payload: &[u8]) -> Value {
        use base64::Engine as _;
        let c = &self.channels[topic];
        let fds = base64::engine::general_purpose::STANDARD
            .decode(c["schema"].as_str().unwrap())
            .unwrap();
        crate::mcap::proto_json(&fds, c["schemaName"].as_str().unwrap(), payload)
    }
}

/// Every message of an MCAP recording by (topic, log time).
fn recorded_messages(path: &std::path::Path) -> BTreeMap<(String, u64), Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let mut recorded = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        recorded.insert((m.channel.topic.clone(), m.log_time), m.data.to_vec());
    }
    recorded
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
    let recorded = recorded_messages(&rec);
    crate::mcap::assert_time_ordered(&std::fs::read(&rec).unwrap());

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
    // serverInfo, then the channels (advertise; possibly in several parts).
    let all = [
        "/events",
        "/zoh/scene",
        "/zoh/agents",
        "/zoh/metrics",
        "/zoh/formation_error",
    ];
    let mut viewer = Viewer::connect(port, &all);
    assert!(viewer.saw_info);
    assert_eq!(viewer.channels.len(), all.len());
    for c in viewer.channels.values() {
        assert_eq!(c["encoding"], "protobuf");
        assert_eq!(c["schemaEncoding"], "protobuf");
    }
    assert_eq!(
        viewer.channels["/zoh/scene"]["schemaName"],
        "foxglove.SceneUpdate"
    );
    viewer.subscribe(&[(7, "/zoh/scene"), (9, "/zoh/metrics")]);

    let (mut scenes, mut metrics) = (0, 0);
    while scenes < 5 || metrics < 5 {
        let (sub, t, payload) = viewer.next_data();
        let topic = match sub {
            7 => "/zoh/scene",
            9 => "/zoh/metrics",
            other => panic!("subscription {other} was never asked for"),
        };
        // The same message as in the recording of the same run.
        let want_bytes = &recorded[&(topic.to_string(), t)];
        assert_eq!(&payload, want_bytes, "{topic} at {t} ns");
        // Decoded with the advertised schema.
        let v = viewer.decode(topic, &payload);
        if sub == 7 {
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
                assert!((z * z + w * w - 1.0).abs() < 1e-12, "a unit quaternion");
                assert!(a["pose"]["position"]["x"].as_f64().unwrap().is_finite());
            }
            scenes += 1;
        } else {
            assert_eq!(v["t"].as_f64().unwrap() * 1e9, t as f64);
            metrics += 1;
        }
    }
    // Leave mid-run without a goodbye: the run goes on.
    drop(viewer);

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
    let port = free_port();
    let _taken = std::net::TcpListener::bind(("127.0.0.1", port)).unwrap();
    let addr = format!("127.0.0.1:{port}");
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
fn arrows(viewer: &Viewer, scene: &[u8]) -> Value {
    let v = viewer.decode("/zoh/scene", scene);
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
    let recorded = recorded_messages(&rec);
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
    let mut viewer = Viewer::connect(port, &["/zoh/scene", "/zoh/metrics"]);
    viewer.subscribe(&[(1, "/zoh/scene"), (2, "/zoh/metrics")]);

    let (mut scenes, mut metrics, mut during) = (0, 0, 0);
    while scenes < 20 || metrics < 20 {
        let (sub, t, payload) = viewer.next_data();
        // Live: the agent processes (the launcher's children) still run, and
        // the message is of a step before the last.
        let agents = children_of(pid);
        let running = child.0.as_mut().unwrap().try_wait().unwrap().is_none();
        if running && agents == 3 && t < last_ns {
            during += 1;
        }
        // The poses and metrics of the simulated run's recording.
        if sub == 1 {
            let want = &recorded[&("/zoh/scene".to_string(), t)];
            let got = arrows(&viewer, &payload);
            assert_eq!(got.as_array().unwrap().len(), 3);
            assert_eq!(got, arrows(&viewer, want), "scene at {t} ns");
            scenes += 1;
        } else {
            assert_eq!(sub, 2);
            let want = &recorded[&("/zoh/metrics".to_string(), t)];
            assert_eq!(&payload, want, "metrics at {t} ns");
            metrics += 1;
        }
    }
    assert!(during > 0, "no message arrived while the agents ran");
    // Leave mid-run without a goodbye: the run goes on, its results unchanged.
    drop(viewer);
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
