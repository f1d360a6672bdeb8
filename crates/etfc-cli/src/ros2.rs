//! ROS 2 topics (`--ros2`): every agent publishes its pose as a
//! `geometry_msgs/msg/PoseStamped` that a ROS 2 system running `rmw_zenoh`
//! sees as an ordinary topic (`ros2 topic list`, `ros2 topic echo`), with no
//! ROS installation on our side.
//!
//! What goes on the wire (docs/visualize.md "ROS 2" gives the sources):
//! * the data key `<domain>/<namespace>/etfc/agent_<i>/pose/<type>/<hash>`, with
//!   the type `geometry_msgs::msg::dds_::PoseStamped_` and its ROS type hash
//!   [`POSE_STAMPED_HASH`] (rmw_zenoh `liveliness_utils.cpp`, `TopicInfo`);
//! * the payload in classic little-endian CDR (XCDR1): the 4-byte encapsulation
//!   header `00 01 00 00`, then the fields in declaration order, each aligned
//!   to its size counted from the end of the header ([`pose_stamped_cdr`]);
//! * the 33-byte attachment rmw_zenoh ≥ 0.2.4 requires on every sample:
//!   sequence number (i64 LE, from 1), source timestamp (i64 LE, ns since the
//!   UNIX epoch), `0x10`, then the publisher's 16-byte GID ([`attachment`]);
//!   a sample without it is dropped by a ROS subscriber;
//! * two liveliness tokens that put the node and its publisher in the ROS
//!   graph: `@ros2_lv/<domain>/<zid>/0/0/NN/%/<ns>/<node>` and
//!   `@ros2_lv/<domain>/<zid>/0/1/MP/%/<ns>/<node>/<topic>/<type>/<hash>/<qos>`,
//!   every `/` inside a name written as `%` ([`node_token`], [`publisher_token`]).
//!
//! Agents are numbered from 1 as in `--id` (node `etfc_agent_<i>`). The pose is
//! the agent's world output `p` (x, y and, for ny ≥ 3, z; missing ones 0) and
//! its heading φ as the quaternion (0, 0, sin φ/2, cos φ/2), in frame `map`. The
//! stamp is the run's common start instant plus the simulated time `k·Ts`.
//! The publisher is reliable but drops rather than blocks when congested, so a
//! slow or vanished viewer never stops or slows the run.

use crate::commands::Failure;
use sha2::{Digest, Sha256};
use zenoh::Wait;

/// The ROS type name of `geometry_msgs/msg/PoseStamped` as rmw_zenoh writes it.
pub const POSE_STAMPED_TYPE: &str = "geometry_msgs::msg::dds_::PoseStamped_";
/// The ROS 2 type hash (RIHS01, SHA-256 of the type description) of
/// `geometry_msgs/msg/PoseStamped`, unchanged since ROS 2 Iron.
pub const POSE_STAMPED_HASH: &str =
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8";
/// The QoS announced in the publisher token: reliable (1), volatile (2),
/// keep-last (1) with depth 10, other policies at their defaults. Written
/// explicitly so that every rmw_zenoh version reads the same durability.
pub const QOS: &str = "1:2:1,10:,:,:,,";
/// The frame the poses are given in.
pub const FRAME_ID: &str = "map";
/// Largest ROS domain id.
pub const MAX_DOMAIN: u32 = 232;

/// ROS 2 options of `etfc agent` and `etfc launch`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Ros2Args {
    /// Also publish every agent's pose as a ROS 2 topic
    /// (`geometry_msgs/msg/PoseStamped` on `<ns>/etfc/agent_<i>/pose`, for rmw_zenoh).
    #[arg(long)]
    pub ros2: bool,
    /// The ROS domain id (ROS_DOMAIN_ID), 0–232.
    #[arg(long, default_value_t = 0, requires = "ros2")]
    pub ros2_domain: u32,
    /// The ROS namespace of the agents' nodes and topics, e.g. `/fleet`
    /// (default: the root namespace).
    #[arg(long, default_value = "", requires = "ros2")]
    pub ros2_namespace: String,
}

impl Ros2Args {
    /// Checks the domain and the namespace (exit 2 naming the option).
    pub fn validate(&self) -> Result<(), Failure> {
        if !self.ros2 {
            return Ok(());
        }
        if self.ros2_domain > MAX_DOMAIN {
            return Err(input(format!(
                "--ros2-domain {}: a ROS domain id is 0–{MAX_DOMAIN}",
                self.ros2_domain
            )));
        }
        let ns = &self.ros2_namespace;
        // A hostile namespace is quoted in part only.
        let shown = if ns.chars().count() > 60 {
            format!("{:?}…", ns.chars().take(40).collect::<String>())
        } else {
            format!("{ns:?}")
        };
        check_namespace(ns).map_err(|why| input(format!("--ros2-namespace {shown}: {why}")))
    }

    /// The same options as command-line words (for `launch`'s children).
    pub fn to_args(&self) -> Vec<String> {
        if !self.ros2 {
            return Vec::new();
        }
        vec![
            "--ros2".into(),
            "--ros2-domain".into(),
            self.ros2_domain.to_string(),
            format!("--ros2-namespace={}", self.ros2_namespace),
        ]
    }
}

fn input(message: String) -> Failure {
    Failure::input(message)
}

fn fail(message: String) -> Failure {
    Failure::failed(message)
}

/// A ROS 2 namespace as rcl validates it: empty or `/` (the root), or `/`
/// followed by tokens of letters, digits and `_` that do not start with a
/// digit, separated by single `/`, with no trailing `/`.
pub fn check_namespace(ns: &str) -> Result<(), String> {
    if ns.is_empty() || ns == "/" {
        return Ok(());
    }
    if ns.len() > 200 {
        return Err(format!("{} characters; at most 200", ns.len()));
    }
    let Some(rest) = ns.strip_prefix('/') else {
        return Err("a namespace starts with '/'".into());
    };
    for (i, token) in rest.split('/').enumerate() {
        if token.is_empty() {
            return Err(if i == 0 || rest.ends_with('/') {
                "a namespace does not end with '/'".into()
            } else {
                "'//' is not allowed".into()
            });
        }
        if let Some(c) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(format!(
                "{c:?} is not allowed (letters, digits, '_' and '/' only)"
            ));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(format!("the token {token:?} starts with a digit"));
        }
    }
    Ok(())
}

/// The namespace without a trailing `/` (the root is "").
fn ns_prefix(ns: &str) -> &str {
    ns.trim_end_matches('/')
}

/// The fully qualified topic of agent `i` (1-based): `<ns>/etfc/agent_<i>/pose`.
pub fn topic(ns: &str, i: usize) -> String {
    format!("{}/etfc/agent_{i}/pose", ns_prefix(ns))
}

/// The node name of agent `i` (1-based).
pub fn node_name(i: usize) -> String {
    format!("etfc_agent_{i}")
}

/// The Zenoh key the samples are put on: the topic without its leading `/`.
pub fn data_key(domain: u32, ns: &str, i: usize) -> String {
    format!(
        "{domain}/{}/{POSE_STAMPED_TYPE}/{POSE_STAMPED_HASH}",
        topic(ns, i).trim_start_matches('/')
    )
}

/// A name inside a liveliness token: every `/` as `%`; empty as `%`.
fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// The node's liveliness token (kind `NN`, node id 0, default enclave).
pub fn node_token(domain: u32, zid: &str, ns: &str, i: usize) -> String {
    format!(
        "@ros2_lv/{domain}/{zid}/0/0/NN/%/{}/{}",
        mangle(ns_prefix(ns)),
        node_name(i)
    )
}

/// The publisher's liveliness token (kind `MP`, entity id 1).
pub fn publisher_token(domain: u32, zid: &str, ns: &str, i: usize) -> String {
    format!(
        "@ros2_lv/{domain}/{zid}/0/1/MP/%/{}/{}/{}/{POSE_STAMPED_TYPE}/{POSE_STAMPED_HASH}/{QOS}",
        mangle(ns_prefix(ns)),
        node_name(i),
        mangle(&topic(ns, i)),
    )
}

/// The 33-byte rmw_zenoh attachment: sequence number and source timestamp
/// (both i64 little-endian), the GID's length 16 as one LEB128 byte, the GID.
pub fn attachment(seq: i64, timestamp_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut a = [0u8; 33];
    a[..8].copy_from_slice(&seq.to_le_bytes());
    a[8..16].copy_from_slice(&timestamp_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

/// A pose: position and orientation quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position (m, or the model's output units).
    pub position: [f64; 3],
    /// Orientation quaternion (x, y, z, w).
    pub orientation: [f64; 4],
}

impl Pose {
    /// The pose of an agent with world output `p` and heading `phi` (rad):
    /// `p` padded with zeros to three entries (extra entries ignored), and the
    /// rotation by `phi` about z.
    pub fn planar(p: &[f64], phi: f64) -> Pose {
        let mut position = [0.0; 3];
        for (d, s) in position.iter_mut().zip(p) {
            *d = *s;
        }
        let (s, c) = (0.5 * phi).sin_cos();
        Pose {
            position,
            orientation: [0.0, 0.0, s, c],
        }
    }
}

/// `geometry_msgs/msg/PoseStamped` in little-endian classic CDR: header
/// `00 01 00 00`; `stamp.sec` (i32), `stamp.nanosec` (u32), `frame_id` (u32
/// length including the NUL, the bytes, NUL), padding to 8 counted from the end
/// of the header, then position x, y, z and orientation x, y, z, w (f64).
pub fn pose_stamped_cdr(sec: i32, nanosec: u32, frame_id: &str, pose: &Pose) -> Vec<u8> {
    let mut b = Vec::with_capacity(4 + 12 + frame_id.len() + 8 + 56);
    b.extend_from_slice(&[0, 1, 0, 0]);
    b.extend_from_slice(&sec.to_le_bytes());
    b.extend_from_slice(&nanosec.to_le_bytes());
    let len = u32::try_from(frame_id.len() + 1).expect("a short frame id");
    b.extend_from_slice(&len.to_le_bytes());
    b.extend_from_slice(frame_id.as_bytes());
    b.push(0);
    while (b.len() - 4) % 8 != 0 {
        b.push(0);
    }
    for v in pose.position.iter().chain(&pose.orientation) {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

/// A ROS 2 time from nanoseconds since the UNIX epoch.
pub fn stamp(ns: u64) -> (i32, u32) {
    let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
    (sec, (ns % 1_000_000_000) as u32)
}

/// One agent's ROS 2 presence: its tokens and its pose publisher.
pub struct PosePublisher<'s> {
    publisher: zenoh::pubsub::Publisher<'s>,
    _node: zenoh::liveliness::LivelinessToken,
    _endpoint: zenoh::liveliness::LivelinessToken,
    gid: [u8; 16],
    seq: i64,
}

impl<'s> PosePublisher<'s> {
    /// Declares agent `i`'s (1-based) node and publisher on `session`.
    pub fn declare(
        session: &'s zenoh::Session,
        opts: &Ros2Args,
        i: usize,
    ) -> Result<Self, Failure> {
        let zid = session.zid().to_string();
        let (d, ns) = (opts.ros2_domain, opts.ros2_namespace.as_str());
        let zerr = |what: &str, e: zenoh::Error| fail(format!("ROS 2: {what}: {e}"));
        let token = |key: String| {
            session
                .liveliness()
                .declare_token(key)
                .wait()
                .map_err(|e| zerr("declaring the liveliness token", e))
        };
        let node = token(node_token(d, &zid, ns, i))?;
        let endpoint = token(publisher_token(d, &zid, ns, i))?;
        let publisher = session
            .declare_publisher(data_key(d, ns, i))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .wait()
            .map_err(|e| zerr("declaring the pose publisher", e))?;
        // A GID unique to this session and agent (ROS does not check it).
        let mut h = Sha256::new();
        h.update(zid.as_bytes());
        h.update((i as u64).to_le_bytes());
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&h.finalize()[..16]);
        Ok(PosePublisher {
            publisher,
            _node: node,
            _endpoint: endpoint,
            gid,
            seq: 0,
        })
    }

    /// Publishes one pose stamped `stamp_ns` (ns since the UNIX epoch).
    pub fn publish(&mut self, stamp_ns: u64, pose: &Pose) -> Result<(), Failure> {
        self.seq += 1;
        let (sec, nanosec) = stamp(stamp_ns);
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
            .unwrap_or(0);
        self.publisher
            .put(pose_stamped_cdr(sec, nanosec, FRAME_ID, pose))
            .attachment(attachment(self.seq, now, &self.gid).to_vec())
            .wait()
            .map_err(|e| fail(format!("ROS 2: publishing a pose: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn attachment_matches_the_rmw_zenoh_layout() {
        let gid: [u8; 16] = std::array::from_fn(|k| k as u8);
        assert_eq!(
            hex(&attachment(1, 1000, &gid)),
            "0100000000000000e80300000000000010000102030405060708090a0b0c0d0e0f"
        );
    }

    #[test]
    fn cdr_of_a_pose_matches_the_worked_example() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let pose = Pose {
            position: [1.0, 2.0, 0.0],
            orientation: [0.0, 0.0, h, h],
        };
        let b = pose_stamped_cdr(1, 500_000_000, "map", &pose);
        assert_eq!(
            hex(&b),
            "00010000010000000065cd1d040000006d617000000000000000f03f000000000000004000000000\
             0000000000000000000000000000000000000000cd3b7f669ea0e63fcd3b7f669ea0e63f"
        );
        // "world": two bytes of padding before the first f64.
        let w = pose_stamped_cdr(1, 500_000_000, "world", &pose);
        assert_eq!(w.len(), 84);
        assert_eq!(&w[4 + 18..4 + 24], &[0, 0, 0, 0, 0, 0][..]);
        assert_eq!(&w[4 + 24..4 + 32], &1.0f64.to_le_bytes()[..]);
    }

    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct Time {
        sec: i32,
        nanosec: u32,
    }
    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct Header {
        stamp: Time,
        frame_id: String,
    }
    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct PoseStamped {
        header: Header,
        position: (f64, f64, f64),
        orientation: (f64, f64, f64, f64),
    }

    #[test]
    fn an_independent_cdr_decoder_reads_our_pose() {
        for (frame, phi) in [("map", 0.3), ("world", -2.0), ("x", 3.0)] {
            let pose = Pose::planar(&[1.5, -2.25], phi);
            let b = pose_stamped_cdr(17, 999_999_999, frame, &pose);
            let m: PoseStamped = cdr::deserialize(&b).expect("valid CDR");
            assert_eq!(
                m.header.stamp,
                Time {
                    sec: 17,
                    nanosec: 999_999_999
                }
            );
            assert_eq!(m.header.frame_id, frame);
            assert_eq!(m.position, (1.5, -2.25, 0.0));
            let (x, y, z, w) = m.orientation;
            assert_eq!((x, y), (0.0, 0.0));
            // The quaternion is a unit rotation by phi about z.
            assert!((z * z + w * w - 1.0).abs() < 1e-15);
            assert!((2.0 * z.atan2(w) - phi).abs() < 1e-12);
        }
    }

    #[test]
    fn keys_and_tokens_follow_rmw_zenoh() {
        assert_eq!(
            data_key(0, "", 3),
            format!("0/etfc/agent_3/pose/{POSE_STAMPED_TYPE}/{POSE_STAMPED_HASH}")
        );
        assert_eq!(
            data_key(7, "/fleet/a", 12),
            format!("7/fleet/a/etfc/agent_12/pose/{POSE_STAMPED_TYPE}/{POSE_STAMPED_HASH}")
        );
        assert_eq!(data_key(0, "/", 1), data_key(0, "", 1));
        assert_eq!(
            node_token(0, "1a2b", "", 3),
            "@ros2_lv/0/1a2b/0/0/NN/%/%/etfc_agent_3"
        );
        assert_eq!(
            publisher_token(0, "1a2b", "", 3),
            format!(
                "@ros2_lv/0/1a2b/0/1/MP/%/%/etfc_agent_3/%etfc%agent_3%pose/\
                 {POSE_STAMPED_TYPE}/{POSE_STAMPED_HASH}/1:2:1,10:,:,:,,"
            )
        );
        assert_eq!(
            publisher_token(0, "z", "/fleet", 1)
                .split('/')
                .nth(7)
                .expect("namespace field"),
            "%fleet"
        );
        // Every token is a valid Zenoh key expression with 13 parts for the publisher.
        for k in [
            node_token(0, "1a2b", "/fleet", 3),
            publisher_token(0, "1a2b", "/fleet", 3),
            data_key(0, "/fleet", 3),
        ] {
            zenoh::key_expr::KeyExpr::try_from(k.clone()).expect("a key expression");
        }
        assert_eq!(
            publisher_token(0, "1a2b", "/fleet", 3).split('/').count(),
            13
        );
    }

    #[test]
    fn namespaces_are_checked_like_ros() {
        for ok in ["", "/", "/fleet", "/a/b_2", "/_x"] {
            assert!(check_namespace(ok).is_ok(), "{ok}");
        }
        for (bad, why) in [
            ("fleet", "starts with '/'"),
            ("/fleet/", "does not end with '/'"),
            ("/a//b", "'//'"),
            ("/2fast", "starts with a digit"),
            ("/a-b", "'-' is not allowed"),
            ("/a b", "' ' is not allowed"),
        ] {
            let e = check_namespace(bad).expect_err(bad);
            assert!(e.contains(why), "{bad}: {e}");
        }
        let a = Ros2Args {
            ros2: true,
            ros2_domain: 233,
            ros2_namespace: String::new(),
        };
        let e = a.validate().expect_err("domain 233");
        assert_eq!(e.exit_code(), 2);
        assert!(e.message.contains("--ros2-domain 233"), "{}", e.message);
        let a = Ros2Args {
            ros2: true,
            ros2_domain: 0,
            ros2_namespace: "bad ns".into(),
        };
        let e = a.validate().expect_err("namespace");
        assert!(e.message.starts_with("--ros2-namespace"), "{}", e.message);
    }

    #[test]
    fn stamps_split_into_seconds_and_nanoseconds() {
        assert_eq!(stamp(1_500_000_000), (1, 500_000_000));
        assert_eq!(stamp(0), (0, 0));
    }
}
