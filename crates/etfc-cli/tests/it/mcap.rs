//! End-to-end tests of `--mcap FILE`: the recording is complete and indexed,
//! every channel holds what docs/visualize.md says (checked against the run's
//! own results), the official Python reader accepts it when it is installed,
//! and bad paths exit with code 2 naming the option.

use crate::common::*;
use base64::Engine as _;
use serde_json::Value;
use std::collections::BTreeMap;

/// A protobuf message as JSON (protobuf's JSON mapping with the `.proto`
/// field names, defaults included; bytes in base64), decoded by an
/// independent implementation (`prost-reflect`) from the schema `name` in the
/// descriptor set `fds`.
pub fn proto_json(fds: &[u8], name: &str, bytes: &[u8]) -> Value {
    let pool = prost_reflect::DescriptorPool::decode(fds).expect("a FileDescriptorSet");
    let desc = pool
        .get_message_by_name(name)
        .expect("the schema's message");
    let m = prost_reflect::DynamicMessage::decode(desc, bytes).expect("a protobuf message");
    assert_eq!(
        m.unknown_fields().count(),
        0,
        "{name}: fields outside the schema"
    );
    let opts = prost_reflect::SerializeOptions::new()
        .use_proto_field_name(true)
        .skip_default_fields(false);
    m.serialize_with_options(serde_json::value::Serializer, &opts)
        .expect("JSON")
}

/// Every message of a recording by topic: (log time, the message as JSON).
/// Every channel is protobuf with a protobuf schema.
fn messages(bytes: &[u8]) -> BTreeMap<String, Vec<(u64, Value)>> {
    let mut by_topic: BTreeMap<String, Vec<(u64, Value)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).expect("MCAP stream") {
        let m = m.expect("a valid message");
        assert_eq!(m.channel.message_encoding, "protobuf");
        let schema = m.channel.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "protobuf");
        let v = proto_json(&schema.data, &schema.name, &m.data);
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, v));
    }
    by_topic
}

/// Log times never decrease in file order (what `mcap doctor` checks), and
/// every channel's sequence numbers count 0, 1, 2, … in file order. Read with
/// the `mcap` crate; needs no other program.
pub fn assert_time_ordered(bytes: &[u8]) {
    let mut last = 0u64;
    let mut next_seq: BTreeMap<u16, u32> = BTreeMap::new();
    let mut n = 0usize;
    for m in mcap::MessageStream::new(bytes).expect("MCAP stream") {
        let m = m.expect("a valid message");
        assert!(
            m.log_time >= last,
            "message {n} on {}: log time {} after {last}",
            m.channel.topic,
            m.log_time
        );
        last = m.log_time;
        let seq = next_seq.entry(m.channel.id).or_insert(0);
        assert_eq!(
            m.sequence, *seq,
            "{}: sequence in file order",
            m.channel.topic
        );
        *seq += 1;
        n += 1;
    }
    assert!(n > 0, "no message");
}

/// The official `mcap` CLI: `ETFC_MCAP_CLI`, else the build of it on the
/// development machine; none when neither exists.
fn mcap_cli() -> Option<std::path::PathBuf> {
    let p = std::env::var_os("ETFC_MCAP_CLI")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| "/work/mcap-src/rust/cli/target/release/mcap".into());
    p.is_file().then_some(p)
}

/// `mcap doctor --strict-message-order FILE` exits 0 and prints no warning
/// or error, when the CLI exists (a printed note otherwise).
pub fn assert_doctor_clean(path: &std::path::Path) {
    let Some(cli) = mcap_cli() else {
        eprintln!(
            "note: no mcap CLI (set ETFC_MCAP_CLI); `mcap doctor` did not check {}",
            path.display()
        );
        return;
    };
    let o = std::process::Command::new(&cli)
        .args(["doctor", "--color", "never", "--strict-message-order"])
        .arg(path)
        .output()
        .expect("running the mcap CLI");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "mcap doctor {}: {text}", path.display());
    let lower = text.to_lowercase();
    assert!(
        !lower.contains("warning") && !lower.contains("error"),
        "mcap doctor {}: {text}",
        path.display()
    );
}

#[test]
fn paper_recording_holds_the_run() {
    let tmp = Tmp::new("mcap-paper");
    let f = tmp.path("paper.mcap");
    let res = ok_json(&run(["paper", "--json", "--mcap", s(&f)]));
    let bytes = std::fs::read(&f).expect("the recording");
    // Three runs, each from t = 0, in one file: still in log-time order.
    assert_time_ordered(&bytes);
    assert_doctor_clean(&f);

    // Complete and indexed: a summary with statistics, chunk indexes,
    // attachment and metadata indexes.
    let summary = mcap::Summary::read(&bytes)
        .expect("readable summary")
        .expect("a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    assert!(!summary.chunk_indexes.is_empty());
    assert_eq!(summary.attachment_indexes.len(), 2);
    assert_eq!(summary.metadata_indexes.len(), 1);
    let names: BTreeMap<&str, &str> = summary
        .schemas
        .values()
        .map(|s| (s.name.as_str(), s.encoding.as_str()))
        .collect();
    for n in ["foxglove.SceneUpdate", "foxglove.PointCloud"] {
        assert_eq!(names.get(n), Some(&"protobuf"), "{names:?}");
    }

    let by_topic = messages(&bytes);
    let total: usize = by_topic.values().map(Vec::len).sum();
    assert_eq!(stats.message_count as usize, total);
    let steps = res["estimators"]["zoh"]["steps"].as_u64().unwrap() as usize;
    let n = res["agents"].as_u64().unwrap() as usize;
    let ts = 0.01;
    let mut events_total = 0;
    for e in ["zoh", "ole", "cle"] {
        let r = &res["estimators"][e];
        for topic in ["scene", "agents", "metrics", "formation_error"] {
            let msgs = &by_topic[&format!("/{e}/{topic}")];
            assert_eq!(msgs.len(), steps, "/{e}/{topic}");
            // Log time = simulated time t_k = k·Ts.
            for (k, (t, _)) in msgs.iter().enumerate() {
                assert_eq!(*t, (k as f64 * ts * 1e9).round() as u64);
            }
        }
        // ‖η‖ per step: its mean is the reported mean ‖η‖₂.
        let metrics = &by_topic[&format!("/{e}/metrics")];
        let eta: Vec<f64> = metrics
            .iter()
            .map(|(_, v)| v["eta_norm"].as_f64().unwrap())
            .collect();
        let mean = eta.iter().sum::<f64>() / eta.len() as f64;
        let want = r["mean_eta"].as_f64().unwrap();
        assert!((mean - want).abs() <= 1e-12 * want, "{e}: {mean} vs {want}");
        let sent: u64 = metrics
            .iter()
            .map(|(_, v)| v["messages"].as_u64().unwrap())
            .sum();
        assert_eq!(sent, r["events"].as_u64().unwrap());
        // Per-agent formation errors: Σ_i ‖η^i‖² = ‖η‖² (η stacks the η^i,
        // and the rotation into an agent's frame keeps the norm).
        let fe = &by_topic[&format!("/{e}/formation_error")];
        for ((_, v), want) in fe.iter().zip(&eta) {
            let sq: f64 = (1..=n)
                .map(|i| v[format!("a{i}")].as_f64().unwrap().powi(2))
                .sum();
            assert!(
                (sq.sqrt() - want).abs() <= 1e-9 * (1.0 + want),
                "{e}: {} vs {want}",
                sq.sqrt()
            );
        }
        // The scene draws every agent (N = 3), with the point cloud's positions.
        let scene = &by_topic[&format!("/{e}/scene")];
        let cloud = &by_topic[&format!("/{e}/agents")];
        for ((_, sv), (_, cv)) in scene.iter().zip(cloud).step_by(97) {
            let ents = sv["entities"].as_array().unwrap();
            let agents = ents.iter().find(|x| x["id"] == "agents").unwrap();
            let arrows = agents["arrows"].as_array().unwrap();
            assert_eq!(arrows.len(), n);
            assert_eq!(cv["point_stride"], 24);
            let fields: Vec<(&str, &str)> = cv["fields"]
                .as_array()
                .unwrap()
                .iter()
                .map(|f| (f["name"].as_str().unwrap(), f["type"].as_str().unwrap()))
                .collect();
            assert_eq!(
                fields,
                [
                    ("x", "FLOAT32"),
                    ("y", "FLOAT32"),
                    ("heading", "FLOAT32"),
                    ("formation_error", "FLOAT32"),
                    ("agent", "UINT32"),
                    ("sent", "UINT8")
                ]
            );
            let data = base64::engine::general_purpose::STANDARD
                .decode(cv["data"].as_str().unwrap())
                .unwrap();
            assert_eq!(data.len(), 24 * n);
            for (i, a) in arrows.iter().enumerate() {
                let row = &data[24 * i..24 * (i + 1)];
                let x = f32::from_le_bytes(row[0..4].try_into().unwrap());
                let id = u32::from_le_bytes(row[16..20].try_into().unwrap());
                assert_eq!(id as usize, i + 1);
                let ax = a["pose"]["position"]["x"].as_f64().unwrap();
                assert_eq!(ax as f32, x);
            }
        }
        // One event message per step with events, listing its senders.
        let ev: Vec<&(u64, Value)> = by_topic["/events"]
            .iter()
            .filter(|(_, v)| v["estimator"] == e)
            .collect();
        let metrics_of = |k: usize| &metrics[k].1;
        let mut per_agent_got = vec![0u64; n];
        let mut last_k = None;
        for (t, v) in &ev {
            let k = v["k"].as_u64().unwrap() as usize;
            assert!(last_k < Some(k), "{e}: steps ascend, one message each");
            last_k = Some(k);
            assert_eq!(*t, (k as f64 * ts * 1e9).round() as u64);
            let agents: Vec<u64> = v["agents"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_u64().unwrap())
                .collect();
            assert!(agents.windows(2).all(|w| w[0] < w[1]), "{agents:?}");
            assert_eq!(
                agents.len() as u64,
                metrics_of(k)["messages"].as_u64().unwrap(),
                "{e} step {k}"
            );
            for a in agents {
                per_agent_got[a as usize - 1] += 1;
            }
        }
        let steps_with_events = metrics
            .iter()
            .filter(|(_, v)| v["messages"].as_u64().unwrap() > 0)
            .count();
        assert_eq!(ev.len(), steps_with_events);
        let per_agent = r["events_per_agent"].as_array().unwrap();
        for (i, want) in per_agent.iter().enumerate() {
            assert_eq!(
                per_agent_got[i],
                want.as_u64().unwrap(),
                "{e} agent {}",
                i + 1
            );
        }
        events_total += ev.len();
    }
    assert_eq!(by_topic["/events"].len(), events_total);

    // The scenario and the synthesis summary are attached.
    for idx in &summary.attachment_indexes {
        let a = mcap::read::attachment(&bytes, idx).expect("attachment");
        match a.name.as_str() {
            "scenario.toml" => {
                let example = stdout(&run(["scenario", "--example"]));
                assert_eq!(std::str::from_utf8(&a.data).unwrap(), example);
            }
            "synthesis.json" => {
                let v: Value = serde_json::from_slice(&a.data).unwrap();
                assert_eq!(v["gamma"], res["synthesis"]["gamma"]);
            }
            other => panic!("unexpected attachment {other}"),
        }
    }
    let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(meta.name, "etfc");
    assert_eq!(meta.metadata["agents"], "3");

    // The official Python reader, when installed (python3 with `pip install mcap`,
    // or the interpreter named by ETFC_TEST_PYTHON).
    let py = std::env::var("ETFC_TEST_PYTHON").unwrap_or_else(|_| "python3".into());
    // With `mcap-protobuf-support` installed it also decodes every message.
    let script = concat!(
        "import sys, json\n",
        "from mcap.reader import make_reader\n",
        "try:\n",
        "    from mcap_protobuf.decoder import DecoderFactory\n",
        "    dec = [DecoderFactory()]\n",
        "except ImportError:\n",
        "    dec = []\n",
        "r = make_reader(open(sys.argv[1], 'rb'), decoder_factories=dec)\n",
        "s = r.get_summary()\n",
        "eta = []\n",
        "if dec:\n",
        "    n = 0\n",
        "    for _, c, _, m in r.iter_decoded_messages(log_time_order=True):\n",
        "        n += 1\n",
        "        if c.topic == '/zoh/metrics':\n",
        "            eta.append(m.eta_norm)\n",
        "else:\n",
        "    n = sum(1 for _ in r.iter_messages(log_time_order=True))\n",
        "print(json.dumps({'messages': n, 'stats': s.statistics.message_count, ",
        "'attachments': sorted(a.name for a in r.iter_attachments()), ",
        "'decoded': bool(dec), 'zoh_eta': eta}))\n",
    );
    let has = std::process::Command::new(&py)
        .args(["-c", "import mcap.reader"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if has {
        let o = std::process::Command::new(&py)
            .args(["-c", script, s(&f)])
            .output()
            .expect("python");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["messages"].as_u64(), Some(total as u64));
        assert_eq!(v["stats"].as_u64(), Some(total as u64));
        assert_eq!(
            v["attachments"],
            serde_json::json!(["scenario.toml", "synthesis.json"])
        );
        if v["decoded"] == true {
            // The same ‖η‖ per step (JSON text in between: to the last bits).
            let got = v["zoh_eta"].as_array().unwrap();
            let want = &by_topic["/zoh/metrics"];
            assert_eq!(got.len(), want.len());
            for (g, (_, w)) in got.iter().zip(want) {
                let (g, w) = (g.as_f64().unwrap(), w["eta_norm"].as_f64().unwrap());
                assert!((g - w).abs() <= 4.0 * f64::EPSILON * w.abs(), "{g} vs {w}");
            }
        } else {
            eprintln!("note: {py} has no `mcap_protobuf`; the Python decoding check did not run");
        }
    } else {
        eprintln!("note: {py} has no `mcap` module; the Python reader check did not run");
    }
}

/// As for `--out`: an existing path without `--force` is the user's to
/// resolve (exit 2); a file that cannot be created or written is a failed
/// write (exit 1), with the operating system's reason.
#[test]
fn bad_mcap_paths_name_the_option_and_the_reason() {
    let tmp = Tmp::new("mcap-bad");
    let f = tmp.write("taken.mcap", "x");
    let o = run(["simulate", "--estimator", "zoh", "--mcap", s(&f)]);
    assert_bad_input(&o, &["--mcap", "--force"]);
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "x");
    // A directory where a file is expected: it exists.
    let o = run(["paper", "--mcap", s(&tmp.0)]);
    assert_bad_input(&o, &["--mcap"]);
    // A parent that is a file: the file cannot be created.
    let under_file = f.join("x.mcap");
    let o = run(["paper", "--mcap", s(&under_file), "--force"]);
    assert_code(&o, 1);
    assert!(
        stderr(&o).contains("--mcap: cannot create directory"),
        "{}",
        stderr(&o)
    );
    // A full disk: the writes fail, and the message gives the reason (ENOSPC).
    let full = std::path::Path::new("/dev/full");
    if full.exists() {
        let o = run([
            "simulate",
            "--estimator",
            "zoh",
            "--mcap",
            s(full),
            "--force",
        ]);
        assert_code(&o, 1);
        assert!(
            stderr(&o).contains("(os error 28)"),
            "ENOSPC: {}",
            stderr(&o)
        );
    }
}

#[test]
fn paper_animation_is_a_small_gif_with_a_frame_per_tenth_of_a_second() {
    let tmp = Tmp::new("gif");
    let dir = tmp.path("out");
    assert_code(&run(["paper", "--out", s(&dir), "--gif"]), 0);
    let b = std::fs::read(dir.join("formation.gif")).expect("formation.gif");
    assert_eq!(&b[..6], b"GIF89a");
    assert!(b.len() < 5_000_000, "{} bytes", b.len());
    // One graphic control extension per frame: T = 10 s at 10 fps, t = 0 included.
    let frames = b.windows(3).filter(|w| w == &[0x21, 0xf9, 0x04]).count();
    assert_eq!(frames, 101);
    // --gif needs --out; bad rates are refused.
    assert_bad_input(&run(["paper", "--gif"]), &["--gif", "--out"]);
    let d2 = tmp.path("out2");
    assert_bad_input(
        &run(["paper", "--out", s(&d2), "--gif", "--gif-fps", "0"]),
        &["--gif-fps"],
    );
}

/// `etfc launch --mcap FILE` with every estimator: the three runs (agent
/// processes, one run after another) are in one file, in log-time order, each
/// complete.
#[cfg(feature = "net")]
#[test]
fn launch_records_every_estimator_in_time_order() {
    let tmp = Tmp::new("mcap-launch");
    let text = stdout(&run(["scenario", "--example"]))
        .replacen("t_final = 10.0", "t_final = 0.5", 1)
        .replacen("from = 4.0", "from = 0.1", 1)
        .replacen("to = 4.5", "to = 0.3", 1);
    let sc = tmp.write("short.toml", &text);
    let f = tmp.path("launch.mcap");
    let res = ok_json(&run([
        "launch",
        s(&sc),
        "--estimator",
        "all",
        "--json",
        "--mcap",
        s(&f),
    ]));
    let bytes = std::fs::read(&f).expect("the recording");
    assert_time_ordered(&bytes);
    assert_doctor_clean(&f);
    let by_topic = messages(&bytes);
    for e in ["zoh", "ole", "cle"] {
        let metrics = &by_topic[&format!("/{e}/metrics")];
        assert_eq!(metrics.len(), 51, "/{e}/metrics");
        let sent: u64 = metrics
            .iter()
            .map(|(_, v)| v["messages"].as_u64().unwrap())
            .sum();
        assert_eq!(
            sent,
            res["estimators"][e]["events"].as_u64().unwrap(),
            "{e}"
        );
    }
}

/// `n` agent processes of `sc` in lockstep (run `run`), each connected to
/// the ones before it; agent 2 records its own view into `f`.
fn agent_network(
    sc: &std::path::Path,
    n: usize,
    estimator: &str,
    run: &str,
    f: &std::path::Path,
) -> Vec<std::process::Child> {
    use std::process::{Command, Stdio};
    let ports: Vec<u16> = (0..n).map(|_| free_port()).collect();
    (0..n)
        .map(|i| {
            let mut c = Command::new(BIN);
            c.arg("agent")
                .args(["--scenario", s(sc), "--estimator", estimator])
                .args(["--id", &(i + 1).to_string(), "--run", run])
                .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[i])])
                .args(["--timeout", "60"]);
            for p in &ports[..i] {
                c.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
            }
            if i == 1 {
                c.args(["--mcap", s(f)]);
            }
            c.stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect()
}

/// Waits until `f` exists and is not empty (its recording is open), lets
/// `ms` milliseconds of the run pass, then sends SIGINT to `child`.
#[cfg(unix)]
fn interrupt_once_recording(child: &std::process::Child, f: &std::path::Path, ms: u64) {
    let t0 = std::time::Instant::now();
    while std::fs::metadata(f).map_or(true, |m| m.len() == 0) {
        assert!(t0.elapsed().as_secs() < 60, "the recording never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(ms));
    let killed = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(killed.success());
}

/// `etfc agent --mcap FILE`: three agent processes; agent 2 records its own
/// view, which holds its recorded poses, trigger terms and events.
#[test]
fn an_agent_records_its_own_view() {
    let tmp = Tmp::new("mcap-agent");
    let text = stdout(&run(["scenario", "--example"]))
        .replacen("t_final = 10.0", "t_final = 0.5", 1)
        .replacen("from = 4.0", "from = 0.1", 1)
        .replacen("to = 4.5", "to = 0.3", 1);
    let sc = tmp.write("short.toml", &text);
    let f = tmp.path("agent2.mcap");
    let children = agent_network(&sc, 3, "ole", "mcapagent", &f);
    let outs: Vec<_> = children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect();
    let report: Value = ok_json(&outs[1]);
    let bytes = std::fs::read(&f).expect("agent 2's recording");
    assert_time_ordered(&bytes);
    assert_doctor_clean(&f);
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.attachment_indexes.len(), 1);
    let by_topic = messages(&bytes);
    let recs = report["records"].as_array().unwrap();
    assert_eq!(recs.len(), 51);
    let poses = &by_topic["/agent_2/pose"];
    let steps = &by_topic["/agent_2/trigger"];
    assert_eq!(poses.len(), recs.len());
    assert_eq!(steps.len(), recs.len());
    for (k, r) in recs.iter().enumerate() {
        let (t, p) = &poses[k];
        assert_eq!(*t, (k as f64 * 0.01 * 1e9).round() as u64);
        // Positions in double precision, exactly the agent's.
        let x = p["pose"]["position"]["x"].as_f64().unwrap();
        assert_eq!(x, r["p"][0].as_f64().unwrap(), "step {k}");
        let y = p["pose"]["position"]["y"].as_f64().unwrap();
        assert_eq!(y, r["p"][1].as_f64().unwrap(), "step {k}");
        let st = &steps[k].1;
        assert_eq!(st["sent"], r["sent"]);
        assert_eq!(st["error_sq"].as_f64(), r["error_sq"].as_f64());
    }
    let ev = &by_topic["/events"];
    assert_eq!(ev.len() as u64, report["events"].as_u64().unwrap());
    assert!(ev
        .iter()
        .all(|(_, v)| v["agents"] == serde_json::json!([2])));
    assert_eq!(by_topic["/agent_2/reference"].len(), 1);
    // A taken path is refused before the run.
    let o = run(["agent", s(&sc), "--id", "1", "--mcap", s(&f)]);
    assert_bad_input(&o, &["--mcap", "--force"]);
}

/// A run that fails after the file was opened (the paper scenario with
/// references so far that θ leaves Θ and the ZOH run diverges, while its
/// messages are still spooled for the OLE and CLE runs that follow): the
/// command exits 1 with the error, and the file is a valid, finished MCAP with
/// the steps up to the failure and the error in metadata `etfc.failure`. An
/// existing file is replaced only with `--force`.
#[test]
fn a_failed_run_leaves_a_finished_recording_that_says_so() {
    let tmp = Tmp::new("mcap-failed");
    let example = stdout(&run(["scenario", "--example"]));
    let near = "reference = [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]]";
    assert!(example.contains(near), "test set-up");
    let far = tmp.write(
        "far.toml",
        &example.replacen(
            near,
            "reference = [[100.0, 0.0], [0.0, 50.0], [50.0, -50.0]]",
            1,
        ),
    );
    let f = tmp.write("run.mcap", "mine");
    let o = run(["simulate", s(&far), "--mcap", s(&f)]);
    assert_bad_input(&o, &["--mcap", "--force"]);
    assert_eq!(
        std::fs::read_to_string(&f).unwrap(),
        "mine",
        "not overwritten"
    );

    let o = run(["simulate", s(&far), "--mcap", s(&f), "--force"]);
    assert_code(&o, 1);
    let err = stderr(&o);
    assert!(err.contains("simulation diverged"), "{err}");
    assert!(err.contains("etfc.failure"), "{err}");
    // The time of the divergence, from "… non-finite at t = 0.1600 s …".
    let t_fail: f64 = err
        .split("at t = ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no divergence time in: {err}"));

    let bytes = std::fs::read(&f).expect("the recording");
    assert_time_ordered(&bytes);
    assert_doctor_clean(&f);
    let why = failure_record(&bytes);
    assert!(
        why.contains("simulation diverged") && why.contains("zoh"),
        "{why}"
    );
    // The ZOH run's steps up to the failure, none of the runs that did not start.
    let msgs = messages(&bytes);
    let zoh = &msgs["/zoh/metrics"];
    assert!(!zoh.is_empty());
    let last = zoh.last().unwrap().0 as f64 * 1e-9;
    assert!(
        last > 0.0 && last <= t_fail + 1e-9,
        "last step {last} s, failed at {t_fail} s"
    );
    assert!(!msgs.contains_key("/ole/metrics") && !msgs.contains_key("/cle/metrics"));
}

/// The `error` of a finished recording whose metadata records are `etfc` and
/// `etfc.failure` (asserted).
fn failure_record(bytes: &[u8]) -> String {
    let summary = mcap::Summary::read(bytes)
        .expect("readable summary")
        .expect("a summary section: the file is finished");
    let metas: Vec<mcap::records::Metadata> = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(bytes, i).unwrap())
        .collect();
    let names: Vec<&str> = metas.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["etfc", "etfc.failure"]);
    metas[1].metadata["error"].clone()
}

/// Ctrl-C (SIGINT) during a recorded run: the process ends with 130 and the
/// file is a valid, finished MCAP (summary, index, closing magic) whose
/// metadata `etfc.failure` says it was interrupted.
#[cfg(unix)]
#[test]
fn an_interrupted_run_leaves_a_finished_recording() {
    let tmp = Tmp::new("mcap-interrupted");
    let example = stdout(&run(["scenario", "--example"]));
    let line = example
        .lines()
        .find(|l| l.starts_with("t_final"))
        .expect("test set-up: the example has t_final");
    // Long enough that the signal lands during the run (a few seconds of steps).
    let long = tmp.write("long.toml", &example.replacen(line, "t_final = 20000.0", 1));
    let f = tmp.path("run.mcap");
    let child = std::process::Command::new(BIN)
        .args(["simulate", s(&long), "--mcap", s(&f)])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("etfc starts");
    // The file exists once the recording is open; then let some steps run.
    interrupt_once_recording(&child, &f, 500);
    let o = child.wait_with_output().expect("etfc ends");
    assert_interrupted(&o, &f);
}

/// `o` ended with 130 and its recording `f` is a finished MCAP whose
/// `etfc.failure` says it was interrupted; the file's bytes.
fn assert_interrupted(o: &std::process::Output, f: &std::path::Path) -> Vec<u8> {
    assert_eq!(o.status.code(), Some(130), "{}", stderr(o));
    let bytes = std::fs::read(f).expect("the recording");
    assert!(
        bytes.ends_with(b"\x89MCAP0\r\n"),
        "the file is not finished"
    );
    assert_time_ordered(&bytes);
    assert_eq!(failure_record(&bytes), "interrupted (Ctrl-C or SIGTERM)");
    bytes
}

/// Ctrl-C (SIGINT) to an `etfc agent --mcap` of a two-agent network, during
/// the run or while it waits for its peer: exit 130, and its own recording is
/// a valid, finished MCAP with `etfc.failure` = interrupted, holding the
/// steps it ran, numbered from 0 without gaps.
#[cfg(unix)]
#[test]
fn an_interrupted_agent_leaves_a_finished_recording() {
    let tmp = Tmp::new("mcap-agent-interrupted");
    let example = stdout(&run(["scenario", "--example"]));
    let text = example
        .replacen("t_final = 10.0", "t_final = 20000.0", 1)
        .replacen("agents = 3", "agents = 2", 1)
        .replacen(
            "reference = [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]]",
            "reference = [[1.0, 0.0], [0.0, 0.5]]",
            1,
        );
    assert!(text.contains("agents = 2") && text.contains("20000.0"));
    let sc = tmp.write("long.toml", &text);
    let f = tmp.path("agent2.mcap");
    let mut children = agent_network(&sc, 2, "zoh", "mcapint", &f).into_iter();
    let mut first = children.next().unwrap();
    let second = children.next().unwrap();
    // The file exists once the recording is open (before the handshake);
    // then let the network start and run some steps.
    interrupt_once_recording(&second, &f, 2000);
    let o = second.wait_with_output().unwrap();
    let _ = first.kill();
    let _ = first.wait();
    let bytes = assert_interrupted(&o, &f);
    assert_doctor_clean(&f);
    let by_topic = messages(&bytes);
    assert_eq!(by_topic["/agent_2/reference"].len(), 1);
    let poses = by_topic.get("/agent_2/pose").map_or(&[][..], Vec::as_slice);
    let steps = by_topic
        .get("/agent_2/trigger")
        .map_or(&[][..], Vec::as_slice);
    assert_eq!(poses.len(), steps.len());
    for (k, (t, st)) in steps.iter().enumerate() {
        // (proto3 JSON leaves out a zero `k`)
        assert_eq!(st["k"].as_u64().unwrap_or(0), k as u64, "step {k}");
        assert_eq!(*t, (k as f64 * 0.01 * 1e9).round() as u64);
    }
}
