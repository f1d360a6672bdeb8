//! `etfc agent --mcap FILE`: one agent's own view of its run.

use super::proto::{self, Pose, PoseInFrame, Timestamp};
use super::{err, mcap_err, nanos, open_writer, McapWriter, ENCODING};
use etfc::estimator::EstimatorKind;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// What `etfc agent --mcap FILE` records of one agent's run: its own view.
pub struct AgentView<'a> {
    /// The agent (0-based).
    pub id: usize,
    /// The estimator it ran.
    pub estimator: EstimatorKind,
    /// Sampling time Ts.
    pub ts: f64,
    /// The scenario's name.
    pub name: &'a str,
    /// The scenario file's text (attached).
    pub scenario_text: &'a str,
    /// Its reference r^i.
    pub reference: &'a [f64],
    /// What it recorded, one entry per step.
    pub records: &'a [etfc::agent::StepRecord],
}

/// The MCAP channel ids of an agent's recording.
struct Channels {
    pose: u16,
    reference: u16,
    step: u16,
    events: u16,
}

/// Adds the schemas and channels of agent `agent` (1-based).
fn channels(w: &mut McapWriter, path: &Path, agent: usize) -> Result<Channels, String> {
    let mut schema = |name: &str, data: &[u8]| {
        w.add_schema(name, ENCODING, data)
            .map_err(|e| mcap_err(path, e))
    };
    let pose_s = schema("foxglove.PoseInFrame", proto::POSE_IN_FRAME_FDS)?;
    let step_s = schema("etfc.AgentStep", &proto::agent_step_schema())?;
    let ev_s = schema("etfc.TriggerEvents", &proto::events_schema())?;
    let no = BTreeMap::new();
    let mut chan = |schema: u16, topic: String| {
        w.add_channel(schema, &topic, ENCODING, &no)
            .map_err(|e| mcap_err(path, e))
    };
    Ok(Channels {
        pose: chan(pose_s, format!("/agent_{agent}/pose"))?,
        reference: chan(pose_s, format!("/agent_{agent}/reference"))?,
        step: chan(step_s, format!("/agent_{agent}/trigger"))?,
        events: chan(ev_s, "/events".to_string())?,
    })
}

/// The agent's pose (x, y of `p`, heading `phi`) at time `ns`.
fn pose_in_frame(ns: u64, p: &[f64], phi: f64) -> PoseInFrame {
    let x = p.first().copied().unwrap_or(0.0);
    let y = p.get(1).copied().unwrap_or(0.0);
    PoseInFrame {
        timestamp: Some(Timestamp::from_nanos(ns)),
        frame_id: "world".into(),
        pose: Some(Pose::planar(x, y, phi)),
    }
}

/// Writes `etfc agent --mcap FILE`: one agent's own view of its run, with log
/// time t_k. Channels (`<i>` 1-based): `/agent_<i>/pose` (`foxglove.PoseInFrame`,
/// per step: its world position and heading), `/agent_<i>/reference`
/// (`foxglove.PoseInFrame`, once), `/agent_<i>/trigger` (`etfc.AgentStep`, per
/// step: `sent`, `error_sq` = e'e, `eta_hat_sq` = η̂'η̂, `outside_theta`) and
/// `/events` (`etfc.TriggerEvents`, one per message it sent), into `file`
/// (created at `path` by [`crate::output::create`]).
pub fn write_agent_recording(
    file: BufWriter<File>,
    path: &Path,
    a: &AgentView<'_>,
) -> Result<(), String> {
    let agent = a.id + 1;
    let mut meta = BTreeMap::new();
    meta.insert("scenario".into(), a.name.to_string());
    meta.insert("agent".into(), agent.to_string());
    meta.insert("estimator".into(), a.estimator.name().to_string());
    meta.insert("ts".into(), a.ts.to_string());
    let mut w = open_writer(file, path, meta, a.scenario_text)?;
    let ch = channels(&mut w, path, agent)?;
    let mut buf = Vec::new();
    let mut put = |w: &mut McapWriter, channel_id: u16, seq: u32, ns: u64, m: &dyn Enc| {
        buf.clear();
        m.enc(&mut buf);
        let h = MessageHeader {
            channel_id,
            sequence: seq,
            log_time: ns,
            publish_time: ns,
        };
        w.write_to_known_channel(&h, &buf)
            .map_err(|e| mcap_err(path, e))
    };
    put(
        &mut w,
        ch.reference,
        0,
        0,
        &pose_in_frame(0, a.reference, 0.0),
    )?;
    let mut events = 0u32;
    for (k, r) in a.records.iter().enumerate() {
        let t = k as f64 * a.ts;
        let ns = nanos(t);
        put(
            &mut w,
            ch.pose,
            k as u32,
            ns,
            &pose_in_frame(ns, &r.p, r.phi),
        )?;
        let step = proto::AgentStep {
            k: k as u32,
            t,
            sent: r.sent,
            error_sq: r.error_sq,
            eta_hat_sq: r.eta_hat_sq,
            outside_theta: r.outside_theta,
        };
        put(&mut w, ch.step, k as u32, ns, &step)?;
        if r.sent {
            let ev = proto::TriggerEvents {
                estimator: a.estimator.name().into(),
                k: k as u32,
                t,
                agents: vec![agent as u32],
            };
            put(&mut w, ch.events, events, ns, &ev)?;
            events += 1;
        }
    }
    w.finish().map_err(|e| mcap_err(path, e))?;
    let mut inner = w.into_inner();
    std::io::Write::flush(&mut inner).map_err(|e| err(path, e))
}

/// A message that appends its protobuf encoding (object safe).
trait Enc {
    fn enc(&self, buf: &mut Vec<u8>);
}

impl<M: prost::Message> Enc for M {
    fn enc(&self, buf: &mut Vec<u8>) {
        self.encode(buf).expect("a Vec grows");
    }
}
