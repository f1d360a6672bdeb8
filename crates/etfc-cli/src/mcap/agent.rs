//! `etfc agent --mcap FILE`: one agent's own view of its run.

use super::proto::{self, Pose, PoseInFrame, Timestamp};
use super::{err, mcap_err, nanos, open_writer, McapWriter, ENCODING};
use crate::commands;
use etfc::agent::StepRecord;
use etfc::estimator::EstimatorKind;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Mutex;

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

/// `etfc agent --mcap FILE`: one agent's own view of its run, written step by
/// step while it runs, with log time t_k. Channels (`<i>` 1-based):
/// `/agent_<i>/pose` (`foxglove.PoseInFrame`, per step: its world position
/// and heading), `/agent_<i>/reference` (`foxglove.PoseInFrame`, once),
/// `/agent_<i>/trigger` (`etfc.AgentStep`, per step: `sent`, `error_sq` =
/// e'e, `eta_hat_sq` = η̂'η̂, `outside_theta`) and `/events`
/// (`etfc.TriggerEvents`, one per message it sent).
///
/// Counted in [`commands::OPEN_RECORDINGS`] while open: on Ctrl-C or SIGTERM
/// ([`commands::catch_interrupt`]) the next step finishes the file as a
/// recording of a failed run ([`super::FAILURE_METADATA`] =
/// [`commands::INTERRUPTED_WHY`]) and ends the process with 130, as
/// `simulate --mcap` does; a run that fails is finished with its error
/// ([`AgentRecording::abandon`]).
pub struct AgentRecording {
    w: Option<McapWriter>,
    path: PathBuf,
    ch: Channels,
    agent: usize,
    estimator: EstimatorKind,
    ts: f64,
    /// Steps and events written so far.
    k: u32,
    events: u32,
    buf: Vec<u8>,
    error: Option<String>,
}

impl AgentRecording {
    /// Writes the header of `a`'s recording (metadata, the scenario attached,
    /// schemas, channels, the reference) into `file` (created at `path` by
    /// [`crate::output::create`]).
    pub fn open(file: BufWriter<File>, path: &Path, a: &AgentView<'_>) -> Result<Self, String> {
        let agent = a.id + 1;
        let mut meta = BTreeMap::new();
        meta.insert("scenario".into(), a.name.to_string());
        meta.insert("agent".into(), agent.to_string());
        meta.insert("estimator".into(), a.estimator.name().to_string());
        meta.insert("ts".into(), a.ts.to_string());
        let mut w = open_writer(file, path, meta, a.scenario_text)?;
        let ch = channels(&mut w, path, agent)?;
        let mut rec = AgentRecording {
            w: Some(w),
            path: path.to_path_buf(),
            ch,
            agent,
            estimator: a.estimator,
            ts: a.ts,
            k: 0,
            events: 0,
            buf: Vec::new(),
            error: None,
        };
        commands::OPEN_RECORDINGS.fetch_add(1, Ordering::SeqCst);
        let reference = pose_in_frame(0, a.reference, 0.0);
        rec.put(rec.ch.reference, 0, 0, &reference);
        Ok(rec)
    }

    fn put(&mut self, channel_id: u16, seq: u32, ns: u64, m: &dyn Enc) {
        let Some(w) = self.w.as_mut().filter(|_| self.error.is_none()) else {
            return;
        };
        self.buf.clear();
        m.enc(&mut self.buf);
        let h = MessageHeader {
            channel_id,
            sequence: seq,
            log_time: ns,
            publish_time: ns,
        };
        if let Err(e) = w.write_to_known_channel(&h, &self.buf) {
            self.error = Some(mcap_err(&self.path, e));
        }
    }

    /// Writes the agent's next step; first, after Ctrl-C or SIGTERM, finishes
    /// the file as interrupted and ends the process with 130.
    pub fn step(&mut self, r: &StepRecord) {
        if commands::INTERRUPTED.load(Ordering::SeqCst) {
            let _ = self.close(Some(commands::INTERRUPTED_WHY));
            eprintln!("\ninterrupted");
            std::process::exit(i32::from(commands::EXIT_INTERRUPTED));
        }
        let k = self.k;
        self.k += 1;
        let t = f64::from(k) * self.ts;
        let ns = nanos(t);
        self.put(self.ch.pose, k, ns, &pose_in_frame(ns, &r.p, r.phi));
        let step = proto::AgentStep {
            k,
            t,
            sent: r.sent,
            error_sq: r.error_sq,
            eta_hat_sq: r.eta_hat_sq,
            outside_theta: r.outside_theta,
        };
        self.put(self.ch.step, k, ns, &step);
        if r.sent {
            let ev = proto::TriggerEvents {
                estimator: self.estimator.name().into(),
                k,
                t,
                agents: vec![self.agent as u32],
            };
            self.put(self.ch.events, self.events, ns, &ev);
            self.events += 1;
        }
    }

    /// Writes the summary and index and closes the file; the first write
    /// error, if any.
    pub fn finish(mut self) -> Result<(), String> {
        self.close(None)
    }

    /// Closes the file of a run that failed: the steps up to the failure, a
    /// metadata record [`super::FAILURE_METADATA`] whose `error` is `why`, the
    /// summary and index.
    pub fn abandon(mut self, why: &str) -> Result<(), String> {
        self.close(Some(why))
    }

    fn close(&mut self, failure: Option<&str>) -> Result<(), String> {
        let Some(w) = self.w.take() else {
            return Ok(());
        };
        let out = self.close_file(w, failure);
        // Counted down only once the file is finished: the Ctrl-C handler
        // waits for it.
        commands::OPEN_RECORDINGS.fetch_sub(1, Ordering::SeqCst);
        out
    }

    fn close_file(&mut self, mut w: McapWriter, failure: Option<&str>) -> Result<(), String> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        if let Some(why) = failure {
            w.write_metadata(&mcap::records::Metadata {
                name: super::FAILURE_METADATA.into(),
                metadata: BTreeMap::from([("error".to_string(), why.to_string())]),
            })
            .map_err(|e| mcap_err(&self.path, e))?;
        }
        w.finish().map_err(|e| mcap_err(&self.path, e))?;
        let mut inner = w.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| err(&self.path, e))
    }
}

impl Drop for AgentRecording {
    /// A recording dropped without [`AgentRecording::finish`] is closed here.
    fn drop(&mut self) {
        let _ = self.close(None);
    }
}

/// The recording of this process's `etfc agent --mcap`, if one is open: the
/// run's steps reach it through [`record_agent_step`] (the networked runtime
/// does not know about files).
pub static AGENT_RECORDING: Mutex<Option<AgentRecording>> = Mutex::new(None);

/// Writes one step of the agent's run into [`AGENT_RECORDING`], if open.
pub fn record_agent_step(r: &StepRecord) {
    let mut g = AGENT_RECORDING.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(rec) = g.as_mut() {
        rec.step(r);
    }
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
