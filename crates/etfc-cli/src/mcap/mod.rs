//! MCAP recordings of simulations (`--mcap FILE`), for Foxglove and any MCAP reader.
//!
//! Every message is protobuf (`protobuf` message encoding) with its schema as a
//! `FileDescriptorSet` (`protobuf` schema encoding), as Foxglove's own SDK
//! writes them ([`proto`]); Foxglove decodes them without configuration. The
//! log time of a message is the simulated time `t_k` in nanoseconds. Channels,
//! per estimator `E` (`zoh`, `ole`, `cle`; the runs of several estimators share
//! one file and one time axis, their messages interleaved so that log times
//! never decrease in file order, see [`writer`]):
//!
//! * `/E/scene` — `foxglove.SceneUpdate`, one per step: entity `agents` (an arrow
//!   per drawn agent at its world position, pointing along its heading φ),
//!   `events` (a disc on every drawn agent that sent within the last
//!   [`FLASH_SECONDS`]), `references` (the references r^i) and `targets` (the
//!   target formation: the references moved to the agents' centroid, where the
//!   formation converges to).
//! * `/E/agents` — `foxglove.PointCloud`, one per step, of **all** agents: packed
//!   little-endian fields `x`, `y`, `heading`, `formation_error` (f32), `agent`
//!   (u32, 1-based) and `sent` (u8).
//! * `/E/metrics` — `etfc.Metrics`: `k`, `t`, `eta_norm` (‖η_k‖₂), `messages`,
//!   `outside_theta`.
//! * `/E/formation_error` — `etfc.FormationError`: `t`, `max`, `mean` and
//!   `a<i>` = ‖η^i_k‖₂ of every drawn agent (`η^i = Σ_j L_ij (r^j − p^j)`,
//!   rotation invariant, so the world frame serves).
//! * `/events` — `etfc.TriggerEvents`, one message per step with events (of
//!   each estimator's run): `estimator`, `k`, `t` and `agents`, the senders of
//!   the step's messages κ (1-based, ascending).
//!
//! The scenario (`scenario.toml`) and, when synthesized, the synthesis summary
//! (`synthesis.json`, the keys of `etfc synthesize --json`) are attachments; a
//! metadata record `etfc` holds the run's parameters and which agents are drawn.
//! A command that fails after the file was opened closes it as a valid MCAP
//! with what was recorded and a metadata record [`FAILURE_METADATA`] holding
//! the error ([`Recording::abandon`]); a recording dropped on any other early
//! return is closed too ([`Drop`] waits for the writer thread).
//!
//! Cost: the per-step scene and per-agent error hold at most [`SCENE_AGENTS`]
//! agents (picked spread over the formation, see [`crate::select`]); only the
//! point cloud grows with N, at 24 raw bytes per agent, and the events with the
//! messages sent. Messages are encoded on the run's thread, straight into the
//! step's batch, and written to the file by a writer thread ([`writer`]).
//!
//! The same channels go to a live view ([`crate::live`]) when one is given;
//! messages no viewer subscribed to are not encoded when there is no file.
//! [`AgentRecording`] writes `etfc agent --mcap`: one agent's own view, step by step.

mod agent;
pub mod proto;
mod scene;
mod writer;

pub use agent::{record_agent_step, AgentRecording, AgentView, AGENT_RECORDING};

use crate::commands;
use crate::output::CreateError;
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::metrics::{Observer, StepView};
use etfc::simulation::SimConfig;
use prost::Message as _;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use writer::{Batch, McapWriter, WriterThread};

/// At most this many agents are drawn in the scene and get a formation-error value.
pub const SCENE_AGENTS: usize = 200;

/// How long a disc marks an agent after it sent a message (seconds).
pub const FLASH_SECONDS: f64 = 0.2;

/// Bytes per agent in the point cloud.
const POINT_STRIDE: usize = 24;

/// The name of the metadata record that marks the recording of a command
/// that failed after the file was opened ([`Recording::abandon`]); its key
/// `error` holds the command's error message.
pub const FAILURE_METADATA: &str = "etfc.failure";

/// The MCAP schema and message encoding of every channel.
pub const ENCODING: &str = "protobuf";

/// What a recording needs to know about the run.
pub struct RecordingInfo<'a> {
    /// The graph (for the per-agent formation error).
    pub graph: &'a Graph,
    /// The simulation settings (references and their changes).
    pub sim: &'a SimConfig,
    /// Sampling time Ts.
    pub ts: f64,
    /// Output dimension ny.
    pub ny: usize,
    /// The scenario's name.
    pub name: &'a str,
    /// The scenario file's text.
    pub scenario_text: &'a str,
    /// The synthesis summary, when the gains were synthesized.
    pub synthesis: Option<serde_json::Value>,
    /// More metadata (key, value).
    pub metadata: Vec<(String, String)>,
}

/// An open recording: an MCAP file and/or a live view ([`crate::live`]), any
/// number of estimator runs, the same channels in both.
pub struct Recording<'a> {
    /// The file's writer, on this thread until the first message is written.
    writer: Option<McapWriter>,
    /// Then on its own thread, which takes one batch of messages per step.
    thread: Option<WriterThread>,
    /// The messages of the current step, for the writer thread.
    batch: Batch,
    live: Option<&'a crate::live::Server>,
    path: PathBuf,
    info: RecordingInfo<'a>,
    schemas: Schemas,
    /// The MCAP channel id of each channel (index: channel id − 1).
    mcap_ids: Vec<u16>,
    events: u32,
    /// The channels of each estimator's run.
    declared: Vec<(EstimatorKind, [u32; 4])>,
    shown: Vec<usize>,
    /// Runs started so far, and whether the current one is spooled (see
    /// [`writer`]: a later declared run follows it).
    runs: (usize, bool),
    error: Option<String>,
    /// Whether this recording is counted in [`commands::OPEN_RECORDINGS`]
    /// (it has a file, not yet closed).
    counted: bool,
}

/// A schema: its name (the message's full name), its descriptor set, and its
/// MCAP id when writing a file.
#[derive(Clone)]
struct Schema {
    name: &'static str,
    data: Cow<'static, [u8]>,
    id: u16,
}

impl Schema {
    fn new(name: &'static str, data: impl Into<Cow<'static, [u8]>>) -> Self {
        Schema {
            name,
            data: data.into(),
            id: 0,
        }
    }
}

struct Schemas {
    scene: Schema,
    points: Schema,
    metrics: Schema,
    formation_error: Schema,
}

fn err(path: &Path, e: impl std::fmt::Display) -> String {
    format!("writing {}: {e}", path.display())
}

/// [`err`] for the MCAP writer's own errors: an I/O error is shown by the
/// operating system's message ("No space left on device"), which the writer's
/// wrapper ("I/O error from writing, …") does not include.
pub(super) fn mcap_err(path: &Path, e: mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => err(path, io),
        other => err(path, other),
    }
}

impl<'a> Recording<'a> {
    /// Creates `path` (refusing to overwrite it unless `force`) and writes the
    /// schemas, the metadata and the attachments. Errors name `--mcap`.
    pub fn create(path: &Path, force: bool, info: RecordingInfo<'a>) -> Result<Self, CreateError> {
        Self::open(Some((path, force)), None, info)
    }

    /// A recording into an MCAP file (`file`: path and `--force`), a live view,
    /// or both. Errors name `--mcap`: an existing file without `--force` is
    /// [`CreateError::Exists`] (the user decides), anything that fails to be
    /// created or written (a full disk, a bad directory) [`CreateError::Io`].
    pub fn open(
        file: Option<(&Path, bool)>,
        live: Option<&'a crate::live::Server>,
        info: RecordingInfo<'a>,
    ) -> Result<Self, CreateError> {
        let shown = crate::select::spread_agents(&info.sim.references, SCENE_AGENTS);
        let mut schemas = Schemas {
            scene: Schema::new("foxglove.SceneUpdate", proto::SCENE_UPDATE_FDS),
            points: Schema::new("foxglove.PointCloud", proto::POINT_CLOUD_FDS),
            metrics: Schema::new("etfc.Metrics", proto::metrics_schema()),
            formation_error: Schema::new(
                "etfc.FormationError",
                proto::formation_error_schema(&shown),
            ),
        };
        let mut event_schema = Schema::new("etfc.TriggerEvents", proto::events_schema());
        let writer = match file {
            Some((path, force)) => {
                let mut w = Self::start_file(path, force, &info, &shown)?;
                for sc in [
                    &mut schemas.scene,
                    &mut schemas.points,
                    &mut schemas.metrics,
                    &mut schemas.formation_error,
                    &mut event_schema,
                ] {
                    sc.id = w
                        .add_schema(sc.name, ENCODING, &sc.data)
                        .map_err(|e| CreateError::Io(mcap_err(path, e)))?;
                }
                Some(w)
            }
            None => None,
        };
        let mut rec = Recording {
            writer,
            thread: None,
            batch: Batch::default(),
            live,
            path: file.map(|(p, _)| p.to_path_buf()).unwrap_or_default(),
            info,
            schemas,
            mcap_ids: Vec::new(),
            events: 0,
            declared: Vec::new(),
            shown,
            runs: (0, false),
            error: None,
            counted: file.is_some(),
        };
        if rec.counted {
            commands::OPEN_RECORDINGS.fetch_add(1, Ordering::SeqCst);
        }
        rec.events = rec
            .add_channel(&event_schema, "/events")
            .map_err(CreateError::Io)?;
        Ok(rec)
    }

    /// Creates the file and writes the metadata and the attachments.
    fn start_file(
        path: &Path,
        force: bool,
        info: &RecordingInfo<'_>,
        shown: &[usize],
    ) -> Result<McapWriter, CreateError> {
        let file = crate::output::create(path, force).map_err(|e| match e {
            CreateError::Exists(m) => CreateError::Exists(format!("--mcap: {m}")),
            CreateError::Io(m) => CreateError::Io(format!("--mcap: {m}")),
        })?;
        let n = info.graph.n();
        let mut meta = BTreeMap::new();
        meta.insert("scenario".into(), info.name.to_string());
        meta.insert("agents".into(), n.to_string());
        meta.insert("ts".into(), info.ts.to_string());
        meta.insert("drawn_agents".into(), crate::select::describe(shown, n));
        for (k, v) in &info.metadata {
            meta.insert(k.clone(), v.clone());
        }
        let mut w = open_writer(file, path, meta, info.scenario_text).map_err(CreateError::Io)?;
        if let Some(s) = &info.synthesis {
            let text = serde_json::to_string_pretty(s).expect("json");
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: "synthesis.json".into(),
                media_type: "application/json".into(),
                data: Cow::Owned(text.into_bytes()),
            })
            .map_err(|e| CreateError::Io(mcap_err(path, e)))?;
        }
        Ok(w)
    }

    /// Adds a channel to the file and advertises it to the live view; its id
    /// (1-based, in the order added).
    fn add_channel(&mut self, schema: &Schema, topic: &str) -> Result<u32, String> {
        let id = if let Some(w) = self.writer.as_mut() {
            w.add_channel(schema.id, topic, ENCODING, &BTreeMap::new())
                .map_err(|e| mcap_err(&self.path, e))?
        } else if let Some(t) = &self.thread {
            t.add_channel(schema.id, topic, &self.path)?
        } else {
            0
        };
        self.mcap_ids.push(id);
        let id = self.mcap_ids.len() as u32;
        if let Some(l) = self.live {
            l.advertise(&[crate::live::Channel {
                id,
                topic: topic.to_string(),
                schema_name: schema.name.to_string(),
                schema: schema.data.to_vec(),
            }]);
        }
        Ok(id)
    }

    /// Whether a message on channel `ch` goes anywhere (the file, or a viewer
    /// subscribed to it).
    fn wanted(&self, ch: u32) -> bool {
        self.error.is_none() && (self.has_file() || self.live.is_some_and(|l| l.wants(ch)))
    }

    fn has_file(&self) -> bool {
        self.writer.is_some() || self.thread.is_some()
    }

    /// Hands the step's messages to the writer thread (started on the first
    /// call); waits only when it is [`writer::BATCHES`] steps behind.
    fn flush_batch(&mut self) {
        if self.batch.msgs.is_empty() || !self.has_file() {
            return;
        }
        if self.thread.is_none() {
            let Some(w) = self.writer.take() else {
                return;
            };
            match WriterThread::start(w, self.path.clone()) {
                Ok(t) => self.thread = Some(t),
                Err(e) => {
                    self.error = Some(e);
                    return;
                }
            }
        }
        let t = self.thread.as_mut().expect("started");
        let mut full = std::mem::take(&mut self.batch);
        (full.run, full.spool) = (self.runs.0, self.runs.1);
        match t.send(full) {
            Ok(next) => self.batch = next,
            Err(()) => self.error = Some(err(&self.path, "the writer thread ended")),
        }
    }

    /// Appends one message of channel `ch` built by `build` (which appends its
    /// bytes to the buffer it is given): into the step's batch when there is a
    /// file (built in place, not copied), and to the live view. `spare` is the
    /// buffer used when there is no file.
    fn emit(&mut self, ch: u32, ns: u64, spare: &mut Vec<u8>, build: impl FnOnce(&mut Vec<u8>)) {
        if self.error.is_some() {
            return;
        }
        if self.has_file() {
            let start = self.batch.data.len();
            build(&mut self.batch.data);
            self.batch
                .msgs
                .push((self.mcap_ids[ch as usize - 1], ns, self.batch.data.len()));
            if let Some(l) = self.live {
                l.publish(ch, ns, &self.batch.data[start..]);
            }
        } else if let Some(l) = self.live {
            spare.clear();
            build(spare);
            l.publish(ch, ns, spare);
        }
    }

    /// Adds the channels of the runs of `estimators` now (a live viewer can
    /// subscribe to them before the first run starts).
    pub fn declare(&mut self, estimators: &[EstimatorKind]) -> Result<(), String> {
        for &e in estimators {
            self.channels_of(e)?;
        }
        Ok(())
    }

    /// The channels of estimator `e`'s run (scene, agents, metrics,
    /// formation_error), added on first use.
    fn channels_of(&mut self, e: EstimatorKind) -> Result<[u32; 4], String> {
        if let Some((_, ch)) = self.declared.iter().find(|(k, _)| *k == e) {
            return Ok(*ch);
        }
        let name = e.name();
        let s = [
            self.schemas.scene.clone(),
            self.schemas.points.clone(),
            self.schemas.metrics.clone(),
            self.schemas.formation_error.clone(),
        ];
        let ch = [
            self.add_channel(&s[0], &format!("/{name}/scene"))?,
            self.add_channel(&s[1], &format!("/{name}/agents"))?,
            self.add_channel(&s[2], &format!("/{name}/metrics"))?,
            self.add_channel(&s[3], &format!("/{name}/formation_error"))?,
        ];
        self.declared.push((e, ch));
        Ok(ch)
    }

    /// The observer that records one run of estimator `e`. Runs go in the
    /// order [declared](Self::declare); every run but the last declared one
    /// is spooled and written interleaved with the last, so that log times
    /// never decrease in the file. A run after the last declared one is
    /// refused (its times would go back).
    pub fn observer(&mut self, e: EstimatorKind) -> Result<RunRecorder<'_, 'a>, String> {
        let ch = self.channels_of(e)?;
        let (started, spooled) = self.runs;
        if started > 0 && !spooled && self.has_file() {
            return Err(err(
                &self.path,
                format!("the run of {} comes after the last declared run", e.name()),
            ));
        }
        self.runs = (started + 1, started + 1 < self.declared.len());
        let n = self.info.graph.n();
        let ny = self.info.ny;
        let mut changes = self.info.sim.reference_changes.clone();
        changes.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(RunRecorder {
            rec: self,
            estimator: e,
            channels: ch,
            refs: self_refs(n, ny, &[]),
            changes,
            next_change: 0,
            started: false,
            last_sent: vec![None; n],
            err: vec![0.0; n],
            spare: Vec::new(),
            shown_err: Vec::new(),
            marks: (0.0, (0.0, 0.0)),
        })
    }

    /// Writes the summary and index and closes the file; returns its path
    /// (none for a live view only) or the first write error.
    pub fn finish(mut self) -> Result<Option<PathBuf>, String> {
        self.close(None)
    }

    /// Closes the file of a command that failed after it was opened: what was
    /// recorded up to the failure (the runs before it, the failed run's steps),
    /// a metadata record [`FAILURE_METADATA`] whose key `error` is `why`, then
    /// the summary and index, as [`Self::finish`]: a valid, finished MCAP that
    /// says it is not a complete run. Returns its path (none without a file).
    pub fn abandon(mut self, why: &str) -> Result<Option<PathBuf>, String> {
        self.close(Some(why))
    }

    /// [`Self::finish`] and [`Self::abandon`] (and [`Drop`], ignoring errors):
    /// hands the last batch over, waits for the writer thread (which writes
    /// what is left of the spooled runs), writes the failure record when there
    /// is one, the summary and index.
    fn close(&mut self, failure: Option<&str>) -> Result<Option<PathBuf>, String> {
        let out = self.close_file(failure);
        if std::mem::take(&mut self.counted) {
            commands::OPEN_RECORDINGS.fetch_sub(1, Ordering::SeqCst);
        }
        out
    }

    /// [`Self::close`] without the bookkeeping of open recordings.
    fn close_file(&mut self, failure: Option<&str>) -> Result<Option<PathBuf>, String> {
        self.flush_batch();
        let w = match (self.writer.take(), self.thread.take()) {
            (Some(w), _) => Some(Ok(w)),
            (None, Some(t)) => Some(t.join(&self.path)),
            (None, None) => None,
        }
        .transpose();
        // A write error is the answer (the writer's own `Drop` still closes
        // what it can).
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let Some(mut w) = w? else {
            return Ok(None);
        };
        if let Some(why) = failure {
            w.write_metadata(&mcap::records::Metadata {
                name: FAILURE_METADATA.into(),
                metadata: BTreeMap::from([("error".to_string(), why.to_string())]),
            })
            .map_err(|e| mcap_err(&self.path, e))?;
        }
        w.finish().map_err(|e| mcap_err(&self.path, e))?;
        let mut inner = w.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| err(&self.path, e))?;
        Ok(Some(std::mem::take(&mut self.path)))
    }
}

impl Drop for Recording<'_> {
    /// A recording dropped without [`Recording::finish`] (an early return on
    /// an error) is still closed here, before the process goes on: the writer
    /// thread is waited for, so that the file is never left half-written by
    /// the process exiting while the thread writes.
    fn drop(&mut self) {
        let _ = self.close(None);
    }
}

fn self_refs(n: usize, ny: usize, rows: &[Vec<f64>]) -> Vec<f64> {
    let mut r = vec![0.0; n * ny];
    for (i, row) in rows.iter().enumerate().take(n) {
        for (q, v) in row.iter().enumerate().take(ny) {
            r[i * ny + q] = *v;
        }
    }
    r
}

/// Records one estimator's run into a [`Recording`] (an [`Observer`]).
pub struct RunRecorder<'r, 'a> {
    rec: &'r mut Recording<'a>,
    estimator: EstimatorKind,
    /// scene, agents, metrics, formation_error
    channels: [u32; 4],
    refs: Vec<f64>,
    changes: Vec<(f64, Vec<Vec<f64>>)>,
    next_change: usize,
    started: bool,
    last_sent: Vec<Option<usize>>,
    err: Vec<f64>,
    /// The buffer of a message when there is no file.
    spare: Vec<u8>,
    /// The drawn agents' formation errors, in the order drawn.
    shown_err: Vec<f64>,
    /// The scene's mark size and the sum of the references (x, y), for the
    /// current references.
    marks: (f64, (f64, f64)),
}

/// Nanoseconds of `t` seconds (t ≥ 0).
pub fn nanos(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

impl RunRecorder<'_, '_> {
    /// Builds and ends one message on channel `which` (0 scene, 1 agents,
    /// 2 metrics, 3 formation_error).
    fn write(&mut self, which: usize, ns: u64, build: impl FnOnce(&mut Vec<u8>)) {
        self.rec
            .emit(self.channels[which], ns, &mut self.spare, build);
    }

    /// Whether channel `which` goes anywhere (encoding is skipped otherwise).
    fn wanted(&self, which: usize) -> bool {
        self.rec.wanted(self.channels[which])
    }

    /// The references of step `k` (and what the scene derives from them).
    fn update_refs(&mut self, k: usize, n: usize, ny: usize) {
        let ts = self.rec.info.ts;
        let mut changed = false;
        if !self.started {
            self.refs = self_refs(n, ny, &self.rec.info.sim.references);
            self.started = true;
            changed = true;
        }
        while self.next_change < self.changes.len()
            && self.changes[self.next_change].0 <= k as f64 * ts + 1e-9 * ts
        {
            self.refs = self_refs(n, ny, &self.changes[self.next_change].1);
            self.next_change += 1;
            changed = true;
        }
        if changed {
            self.marks = (self.mark_size(n, ny), self.reference_sum(n, ny));
        }
    }

    /// ‖η^i‖ of every agent, from the simulator's `η^i = Σ_j L_ij (r^j − p^j)`.
    fn formation_errors(&mut self, v: &StepView<'_>, n: usize, ny: usize) {
        if v.eta.len() != n * ny {
            self.err.fill(0.0);
            return;
        }
        for (e, eta) in self.err.iter_mut().zip(v.eta.chunks_exact(ny)) {
            *e = eta.iter().map(|x| x * x).sum::<f64>().sqrt();
        }
    }

    fn xy(v: &StepView<'_>, i: usize, ny: usize) -> (f64, f64) {
        let x = v.positions[i * ny];
        let y = if ny > 1 { v.positions[i * ny + 1] } else { 0.0 };
        (x, y)
    }

    /// `foxglove.PointCloud` of every agent: the head, then the rows written
    /// in place into the message buffer.
    fn points(&mut self, v: &StepView<'_>, ns: u64, n: usize, ny: usize) {
        let head = proto::PointCloudHead {
            timestamp: Some(proto::Timestamp::from_nanos(ns)),
            frame_id: "world".into(),
            pose: Some(proto::Pose::planar(0.0, 0.0, 0.0)),
            point_stride: POINT_STRIDE as u32,
            fields: [
                ("x", 0, 7),
                ("y", 4, 7),
                ("heading", 8, 7),
                ("formation_error", 12, 7),
                ("agent", 16, 5),
                ("sent", 20, 1),
            ]
            .into_iter()
            .map(|(name, offset, r#type)| proto::PackedElementField {
                name: name.into(),
                offset,
                r#type,
            })
            .collect(),
        };
        let err = std::mem::take(&mut self.err);
        self.write(1, ns, |buf| {
            head.encode(buf).expect("a Vec grows");
            proto::point_cloud_data_header(n * POINT_STRIDE, buf);
            let start = buf.len();
            buf.resize(start + n * POINT_STRIDE, 0);
            for (i, row) in buf[start..].chunks_exact_mut(POINT_STRIDE).enumerate() {
                let (x, y) = Self::xy(v, i, ny);
                row[0..4].copy_from_slice(&(x as f32).to_le_bytes());
                row[4..8].copy_from_slice(&(y as f32).to_le_bytes());
                row[8..12].copy_from_slice(&(v.headings[i] as f32).to_le_bytes());
                row[12..16].copy_from_slice(&(err[i] as f32).to_le_bytes());
                row[16..20].copy_from_slice(&(i as u32 + 1).to_le_bytes());
                row[20] = u8::from(v.sent[i]);
            }
        });
        self.err = err;
    }

    /// `etfc.Metrics` and `etfc.FormationError` of the step.
    fn metrics(&mut self, v: &StepView<'_>, ns: u64) {
        let m = proto::Metrics {
            k: v.k as u32,
            t: v.t,
            eta_norm: v.eta_norm,
            messages: v.sent.iter().filter(|s| **s).count() as u32,
            outside_theta: v.outside_theta,
        };
        self.write(2, ns, |buf| m.encode(buf).expect("a Vec grows"));
        let n = self.err.len();
        let max = self.err.iter().copied().fold(0.0, f64::max);
        let mean = self.err.iter().sum::<f64>() / n.max(1) as f64;
        let mut shown = std::mem::take(&mut self.shown_err);
        shown.clear();
        shown.extend(self.rec.shown.iter().map(|&i| self.err[i]));
        self.write(3, ns, |buf| {
            proto::encode_formation_error(v.t, max, mean, &shown, buf)
        });
        self.shown_err = shown;
    }

    /// The step's trigger events as one message (none without events).
    fn events(&mut self, v: &StepView<'_>, ns: u64) {
        let mut agents = Vec::new();
        for (i, &sent) in v.sent.iter().enumerate() {
            if sent {
                self.last_sent[i] = Some(v.k);
                agents.push(i as u32 + 1);
            }
        }
        if agents.is_empty() || !self.rec.wanted(self.rec.events) {
            return;
        }
        let m = proto::TriggerEvents {
            estimator: self.estimator.name().into(),
            k: v.k as u32,
            t: v.t,
            agents,
        };
        let ch = self.rec.events;
        self.rec.emit(ch, ns, &mut self.spare, |buf| {
            m.encode(buf).expect("a Vec grows")
        });
    }
}

impl Observer for RunRecorder<'_, '_> {
    fn step(&mut self, v: &StepView<'_>) {
        // Ctrl-C while a file is open (`commands::catch_interrupt`): the file
        // is finished here, on the thread that owns it, as a recording of a
        // failed run ([`FAILURE_METADATA`]), and the process ends with 130.
        if commands::INTERRUPTED.load(Ordering::SeqCst) {
            let _ = self.rec.close(Some(commands::INTERRUPTED_WHY));
            eprintln!("\ninterrupted");
            std::process::exit(i32::from(commands::EXIT_INTERRUPTED));
        }
        if self.rec.error.is_some() {
            return;
        }
        let n = v.sent.len();
        let ny = self.rec.info.ny;
        if n == 0 || v.positions.len() != n * ny {
            return;
        }
        let ns = nanos(v.t);
        self.update_refs(v.k, n, ny);
        self.formation_errors(v, n, ny);
        self.events(v, ns);
        if self.wanted(0) {
            let scene = self.scene(v, ns, n, ny);
            self.write(0, ns, |buf| scene.encode(buf).expect("a Vec grows"));
        }
        if self.wanted(1) {
            self.points(v, ns, n, ny);
        }
        self.metrics(v, ns);
        self.rec.flush_batch();
    }

    fn wants_details(&self) -> bool {
        false
    }
}

/// An MCAP writer on `file` (uncompressed, no profile) whose first records are
/// the metadata `meta` (plus `log_time` and `version`) and the scenario text
/// as the `scenario.toml` attachment: the header every etfc recording shares.
fn open_writer(
    file: BufWriter<File>,
    path: &Path,
    mut meta: BTreeMap<String, String>,
    scenario_text: &str,
) -> Result<McapWriter, String> {
    let opts = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(format!("etfc {}", env!("CARGO_PKG_VERSION")));
    let mut w = opts.create(file).map_err(|e| mcap_err(path, e))?;
    meta.insert("log_time".into(), "simulated time t_k = k·Ts".into());
    meta.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    w.write_metadata(&mcap::records::Metadata {
        name: "etfc".into(),
        metadata: meta,
    })
    .map_err(|e| mcap_err(path, e))?;
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: "scenario.toml".into(),
        media_type: "application/toml".into(),
        data: Cow::Borrowed(scenario_text.as_bytes()),
    })
    .map_err(|e| mcap_err(path, e))?;
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanos_round_to_the_nearest() {
        assert_eq!(nanos(0.01 * 7.0), 70_000_000);
        assert_eq!(nanos(-1.0), 0);
    }
}
