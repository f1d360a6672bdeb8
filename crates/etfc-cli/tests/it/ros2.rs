//! `--ros2`: the agents of `etfc launch` appear to a ROS 2 system running
//! rmw_zenoh. A Zenoh router opened here stands in for `rmw_zenohd`; a
//! subscriber on it receives what a ROS subscriber would (the data key with the
//! type and type hash, the 33-byte attachment, the CDR payload, the liveliness
//! tokens), decodes the payload with an independent CDR implementation, and
//! finds the poses `simulate` writes to zoh.csv, bit for bit.
#![cfg(feature = "net")]

use crate::common::*;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use zenoh::Wait;

const HASH: &str = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8";

#[derive(serde::Deserialize, Debug)]
struct Time {
    sec: i32,
    nanosec: u32,
}
#[derive(serde::Deserialize, Debug)]
struct Header {
    stamp: Time,
    frame_id: String,
}
#[derive(serde::Deserialize, Debug)]
struct PoseStamped {
    header: Header,
    position: (f64, f64, f64),
    orientation: (f64, f64, f64, f64),
}

/// One received sample: agent, attachment, decoded message.
type Got = (usize, Vec<u8>, PoseStamped);

fn router(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"router\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("connect/endpoints", "[]".to_string()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

#[test]
fn launched_agents_publish_ros2_poses_equal_to_the_simulation() {
    let tmp = Tmp::new("ros2");
    let port = free_port();
    let ros = router(port);
    let got: Arc<Mutex<Vec<Got>>> = Arc::default();
    let g = got.clone();
    let _sub = ros
        .declare_subscriber(format!(
            "0/fleet/etfc/*/pose/geometry_msgs::msg::dds_::PoseStamped_/{HASH}"
        ))
        .callback(move |s| {
            let key = s.key_expr().as_str().to_string();
            let agent: usize = key
                .split('/')
                .nth(3)
                .and_then(|a| a.strip_prefix("agent_"))
                .and_then(|a| a.parse().ok())
                .expect("agent_<i> in the key");
            let att = s
                .attachment()
                .map(|a| a.to_bytes().to_vec())
                .unwrap_or_default();
            let msg: PoseStamped =
                cdr::deserialize(&s.payload().to_bytes()).expect("a PoseStamped in CDR");
            g.lock().unwrap().push((agent, att, msg));
        })
        .wait()
        .unwrap();
    let tokens: Arc<Mutex<Vec<String>>> = Arc::default();
    let t = tokens.clone();
    let _live = ros
        .liveliness()
        .declare_subscriber("@ros2_lv/0/**")
        .callback(move |s| {
            if s.kind() == zenoh::sample::SampleKind::Put {
                t.lock().unwrap().push(s.key_expr().as_str().to_string());
            }
        })
        .wait()
        .unwrap();

    let sim = tmp.path("sim");
    let o = run([
        "simulate",
        "--estimator",
        "zoh",
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run([
        "launch",
        "--estimator",
        "zoh",
        "--ros2",
        "--ros2-namespace",
        "/fleet",
        "--ros2-router",
        &format!("tcp/127.0.0.1:{port}"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Samples still in flight when the agents exit.
    std::thread::sleep(std::time::Duration::from_millis(500));

    let csv = std::fs::read_to_string(sim.join("zoh.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let got = got.lock().unwrap();
    let mut by_agent: BTreeMap<usize, Vec<&Got>> = BTreeMap::new();
    for g in got.iter() {
        by_agent.entry(g.0).or_default().push(g);
    }
    assert_eq!(by_agent.keys().copied().collect::<Vec<_>>(), vec![1, 2, 3]);
    for (i, samples) in &by_agent {
        // One pose per step; the publisher drops rather than waits when
        // congested (a loaded machine), so a few may be missing: the sequence
        // number says which step each sample is.
        assert!(
            samples.len() <= rows.len() && samples.len() * 100 >= rows.len() * 99,
            "agent {i}: {} poses for {} steps",
            samples.len(),
            rows.len()
        );
        let (cx, cy, cphi) = (
            col(&format!("p{i}_1")),
            col(&format!("p{i}_2")),
            col(&format!("phi{i}")),
        );
        let mut stamps = Vec::new();
        let mut last_seq = 0;
        for (_, att, m) in samples.iter() {
            // rmw_zenoh's attachment: seq (from 1), timestamp, 0x10, GID.
            assert_eq!(att.len(), 33, "agent {i}");
            let seq = i64::from_le_bytes(att[..8].try_into().unwrap());
            assert!(seq > last_seq, "agent {i}: sequence numbers in order");
            last_seq = seq;
            let k = usize::try_from(seq - 1).unwrap();
            assert!(i64::from_le_bytes(att[8..16].try_into().unwrap()) > 1_600_000_000_000_000_000);
            assert_eq!(att[16], 16);
            assert_eq!(m.header.frame_id, "map");
            stamps.push((
                seq as i128,
                m.header.stamp.sec as i128 * 1_000_000_000 + m.header.stamp.nanosec as i128,
            ));
            let r = &rows[k];
            assert_eq!(
                m.position.0.to_bits(),
                r[cx].to_bits(),
                "agent {i} step {k} x"
            );
            assert_eq!(
                m.position.1.to_bits(),
                r[cy].to_bits(),
                "agent {i} step {k} y"
            );
            assert_eq!(m.position.2, 0.0);
            let (qx, qy, qz, qw) = m.orientation;
            assert_eq!((qx, qy), (0.0, 0.0));
            let phi = 2.0 * qz.atan2(qw);
            assert!((phi - r[cphi]).abs() < 1e-12, "agent {i} step {k} heading");
        }
        // Stamps advance by Ts = 10 ms (the paper's sampling time) per step.
        for w in stamps.windows(2) {
            let ((s0, t0), (s1, t1)) = (w[0], w[1]);
            let per_step = 10_000_000 * (s1 - s0);
            assert!((t1 - t0 - per_step).abs() <= s1 - s0, "{} ns", t1 - t0);
        }
        let gids: std::collections::BTreeSet<&[u8]> = samples.iter().map(|s| &s.1[17..]).collect();
        assert_eq!(gids.len(), 1, "agent {i}: one GID");
    }
    // The ROS graph: a node and a publisher token per agent.
    let tokens = tokens.lock().unwrap();
    for i in 1..=3 {
        let node = format!("/NN/%/%fleet/etfc_agent_{i}");
        assert!(
            tokens.iter().any(|t| t.ends_with(&node)),
            "no node token for agent {i}: {tokens:?}"
        );
        let pubr = format!(
            "/MP/%/%fleet/etfc_agent_{i}/%fleet%etfc%agent_{i}%pose/\
             geometry_msgs::msg::dds_::PoseStamped_/{HASH}/1:2:1,10:,:,:,,"
        );
        assert!(
            tokens.iter().any(|t| t.ends_with(&pubr)),
            "no publisher token for agent {i}: {tokens:?}"
        );
    }
}

#[test]
fn bad_ros2_options_are_named() {
    for (args, needle) in [
        (vec!["--ros2", "--ros2-domain", "233"], "--ros2-domain 233"),
        (
            vec!["--ros2", "--ros2-namespace", "fleet"],
            "--ros2-namespace",
        ),
        (vec!["--ros2", "--ros2-namespace", "/a//b"], "'//'"),
        // Nothing listens on port 1: the router the launcher would connect to
        // is not running.
        (
            vec!["--ros2", "--ros2-router", "tcp/127.0.0.1:1"],
            "--ros2-router tcp/127.0.0.1:1: no router answers",
        ),
        (
            vec!["--ros2", "--ros2-router", "tcp/999.1.1.1:7447"],
            "--ros2-router tcp/999.1.1.1:7447: cannot resolve it",
        ),
    ] {
        let mut a = vec!["launch"];
        a.extend(args);
        let o = run(a);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{err}");
    }
    // --ros2-domain without --ros2 is a usage error.
    let o = run(["launch", "--ros2-domain", "3"]);
    assert_eq!(o.status.code(), Some(2));
}
