//! MCAP recordings of simulations (`--mcap FILE`), for Foxglove and any MCAP reader.
//!
//! Every message is JSON with a JSON Schema (`jsonschema` encoding), so no
//! protobuf build is needed and Foxglove decodes it without configuration. The
//! log time of a message is the simulated time `t_k` in nanoseconds. Channels,
//! per estimator `E` (`zoh`, `ole`, `cle`; the runs of several estimators share
//! one file and one time axis):
//!
//! * `/E/scene` — `foxglove.SceneUpdate`, one per step: entity `agents` (an arrow
//!   per drawn agent at its world position, pointing along its heading φ),
//!   `events` (a sphere on every drawn agent that sent within the last
//!   [`FLASH_SECONDS`]), `references` (the references r^i) and `targets` (the
//!   target formation: the references moved to the agents' centroid, where the
//!   formation converges to).
//! * `/E/agents` — `foxglove.PointCloud`, one per step, of **all** agents: packed
//!   little-endian fields `x`, `y`, `heading`, `formation_error` (f32), `agent`
//!   (u32, 1-based) and `sent` (u8).
//! * `/E/metrics` — `etfc.Metrics`: `eta_norm` (‖η_k‖₂), `messages`,
//!   `outside_theta`.
//! * `/E/formation_error` — `etfc.FormationError`: `max`, `mean` and `a<i>` =
//!   ‖η^i_k‖₂ of every drawn agent (`η^i = Σ_j L_ij (r^j − p^j)`, rotation
//!   invariant, so the world frame serves).
//! * `/events` — `etfc.TriggerEvents`, one message per step with events (of
//!   each estimator's run): `estimator`, `k`, `t` and `agents`, the senders of
//!   the step's messages κ (1-based, ascending).
//!
//! The scenario (`scenario.toml`) and, when synthesized, the synthesis summary
//! (`synthesis.json`, the keys of `etfc synthesize --json`) are attachments; a
//! metadata record `etfc` holds the run's parameters and which agents are drawn.
//!
//! Cost: the per-step scene and per-agent error hold at most [`SCENE_AGENTS`]
//! agents (picked spread over the formation, see [`crate::select`]); only the
//! point cloud grows with N, at 24 bytes per agent (base64 in JSON), and the
//! events with the messages sent. Messages are encoded on the run's thread and
//! written to the file by a writer thread, one batch per step.
//!
//! The same channels go to a live view ([`crate::live`]) when one is given;
//! messages no viewer subscribed to are not encoded when there is no file.
//! [`write_agent_recording`] writes `etfc agent --mcap`: one agent's own view.

use base64::Engine as _;
use etfc::estimator::EstimatorKind;
use etfc::graph::Graph;
use etfc::metrics::{Observer, StepView};
use etfc::simulation::SimConfig;
use mcap::records::MessageHeader;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

/// At most this many agents are drawn in the scene and get a formation-error value.
pub const SCENE_AGENTS: usize = 200;

/// How long a sphere marks an agent after it sent a message (seconds).
pub const FLASH_SECONDS: f64 = 0.2;

/// Bytes per agent in the point cloud.
const POINT_STRIDE: usize = 24;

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
    events_seq: u32,
    /// The channels of each estimator's run.
    declared: Vec<(EstimatorKind, [u32; 4])>,
    shown: Vec<usize>,
    error: Option<String>,
}

/// A schema: its name, its JSON Schema, and its MCAP id when writing a file.
#[derive(Clone, Copy)]
struct Schema {
    name: &'static str,
    text: &'static str,
    id: u16,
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

impl<'a> Recording<'a> {
    /// Creates `path` (refusing to overwrite it unless `force`) and writes the
    /// schemas, the metadata and the attachments. Errors name `--mcap`.
    pub fn create(path: &Path, force: bool, info: RecordingInfo<'a>) -> Result<Self, String> {
        Self::open(Some((path, force)), None, info)
    }

    /// A recording into an MCAP file (`file`: path and `--force`), a live view,
    /// or both. Errors name `--mcap`.
    pub fn open(
        file: Option<(&Path, bool)>,
        live: Option<&'a crate::live::Server>,
        info: RecordingInfo<'a>,
    ) -> Result<Self, String> {
        let mut schemas = Schemas {
            scene: Schema {
                name: "foxglove.SceneUpdate",
                text: SCENE_SCHEMA,
                id: 0,
            },
            points: Schema {
                name: "foxglove.PointCloud",
                text: POINT_CLOUD_SCHEMA,
                id: 0,
            },
            metrics: Schema {
                name: "etfc.Metrics",
                text: METRICS_SCHEMA,
                id: 0,
            },
            formation_error: Schema {
                name: "etfc.FormationError",
                text: FORMATION_ERROR_SCHEMA,
                id: 0,
            },
        };
        let mut event_schema = Schema {
            name: "etfc.TriggerEvents",
            text: EVENT_SCHEMA,
            id: 0,
        };
        let shown = crate::select::spread_agents(&info.sim.references, SCENE_AGENTS);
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
                        .add_schema(sc.name, "jsonschema", sc.text.as_bytes())
                        .map_err(|e| err(path, e))?;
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
            events_seq: 0,
            declared: Vec::new(),
            shown,
            error: None,
        };
        rec.events = rec.add_channel(event_schema, "/events")?;
        Ok(rec)
    }

    /// Creates the file and writes the metadata and the attachments.
    fn start_file(
        path: &Path,
        force: bool,
        info: &RecordingInfo<'_>,
        shown: &[usize],
    ) -> Result<McapWriter, String> {
        let file = crate::output::create(path, force).map_err(|e| format!("--mcap: {e}"))?;
        let n = info.graph.n();
        let mut meta = BTreeMap::new();
        meta.insert("scenario".into(), info.name.to_string());
        meta.insert("agents".into(), n.to_string());
        meta.insert("ts".into(), info.ts.to_string());
        meta.insert("drawn_agents".into(), crate::select::describe(shown, n));
        for (k, v) in &info.metadata {
            meta.insert(k.clone(), v.clone());
        }
        let mut w = open_writer(file, path, meta, info.scenario_text)?;
        if let Some(s) = &info.synthesis {
            let text = serde_json::to_string_pretty(s).expect("json");
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: "synthesis.json".into(),
                media_type: "application/json".into(),
                data: Cow::Owned(text.into_bytes()),
            })
            .map_err(|e| err(path, e))?;
        }
        Ok(w)
    }

    /// Adds a channel to the file and advertises it to the live view; its id
    /// (1-based, in the order added).
    fn add_channel(&mut self, schema: Schema, topic: &str) -> Result<u32, String> {
        if let Some(w) = self.writer.as_mut() {
            let id = w
                .add_channel(schema.id, topic, "json", &BTreeMap::new())
                .map_err(|e| err(&self.path, e))?;
            self.mcap_ids.push(id);
        } else if let Some(t) = &self.thread {
            let (reply, answer) = mpsc::channel();
            t.tx.send(Cmd::Channel(schema.id, topic.to_string(), reply))
                .map_err(|_| err(&self.path, "the writer thread ended"))?;
            let id = answer
                .recv()
                .map_err(|_| err(&self.path, "the writer thread ended"))??;
            self.mcap_ids.push(id);
        } else {
            self.mcap_ids.push(0);
        }
        let id = self.mcap_ids.len() as u32;
        if let Some(l) = self.live {
            l.advertise(&[crate::live::Channel {
                id,
                topic: topic.to_string(),
                schema_name: schema.name.to_string(),
                schema: schema.text.to_string(),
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
    /// call); waits only when it is [`BATCHES`] steps behind.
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
        let t = self.thread.as_ref().expect("started");
        let next = t.back.try_recv().unwrap_or_default();
        let full = std::mem::replace(&mut self.batch, next);
        if t.tx.send(Cmd::Batch(full)).is_err() {
            self.error = Some(err(&self.path, "the writer thread ended"));
        }
    }

    /// The buffer to build a message in, and where the message starts: the
    /// step's batch itself when there is a file (the message is appended, not
    /// copied), else `spare`, cleared.
    fn take_buf(&mut self, spare: &mut String) -> (String, usize) {
        if self.has_file() && self.error.is_none() {
            let b = std::mem::take(&mut self.batch.data);
            let start = b.len();
            (b, start)
        } else {
            let mut b = std::mem::take(spare);
            b.clear();
            (b, 0)
        }
    }

    /// Returns a buffer from [`Recording::take_buf`] holding no new message.
    fn give_back(&mut self, buf: String, spare: &mut String) {
        if self.has_file() && self.error.is_none() {
            self.batch.data = buf;
        } else {
            *spare = buf;
        }
    }

    /// Ends the message built from `start` in `buf` ([`Recording::take_buf`]):
    /// into the file's batch, and to the live view; `spare` gets its buffer
    /// back when it lent it.
    fn emit_built(
        &mut self,
        ch: u32,
        (sequence, ns): (u32, u64),
        (buf, start): (String, usize),
        spare: &mut String,
    ) {
        if self.has_file() && self.error.is_none() {
            self.batch.data = buf;
            self.batch.msgs.push((
                self.mcap_ids[ch as usize - 1],
                sequence,
                ns,
                self.batch.data.len(),
            ));
            if let Some(l) = self.live {
                l.publish(ch, ns, &self.batch.data.as_bytes()[start..]);
            }
        } else {
            if self.error.is_none() {
                if let Some(l) = self.live {
                    l.publish(ch, ns, buf.as_bytes());
                }
            }
            *spare = buf;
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
        let ch = [
            self.add_channel(self.schemas.scene, &format!("/{name}/scene"))?,
            self.add_channel(self.schemas.points, &format!("/{name}/agents"))?,
            self.add_channel(self.schemas.metrics, &format!("/{name}/metrics"))?,
            self.add_channel(
                self.schemas.formation_error,
                &format!("/{name}/formation_error"),
            )?,
        ];
        self.declared.push((e, ch));
        Ok(ch)
    }

    /// The observer that records one run of estimator `e`.
    pub fn observer(&mut self, e: EstimatorKind) -> Result<RunRecorder<'_, 'a>, String> {
        let ch = self.channels_of(e)?;
        let n = self.info.graph.n();
        let ny = self.info.ny;
        let mut changes = self.info.sim.reference_changes.clone();
        changes.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(RunRecorder {
            rec: self,
            estimator: e,
            channels: ch,
            seq: [0; 4],
            refs: self_refs(n, ny, &[]),
            changes,
            next_change: 0,
            started: false,
            last_sent: vec![None; n],
            d: vec![vec![0.0; n]; ny],
            ld: vec![vec![0.0; n]; ny],
            err: vec![0.0; n],
            json: String::new(),
            bytes: Vec::new(),
            refs_cache: None,
            tails: None,
        })
    }

    /// Writes the summary and index and closes the file; returns its path
    /// (none for a live view only) or the first write error.
    pub fn finish(mut self) -> Result<Option<PathBuf>, String> {
        self.flush_batch();
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let mut w = match (self.writer.take(), self.thread.take()) {
            (Some(w), _) => w,
            (None, Some(t)) => t.join(&self.path)?,
            (None, None) => return Ok(None),
        };
        w.finish().map_err(|e| err(&self.path, e))?;
        let mut inner = w.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| err(&self.path, e))?;
        Ok(Some(self.path))
    }
}

type McapWriter = mcap::Writer<BufWriter<File>>;

/// Steps of messages the writer thread may be behind before a step waits.
const BATCHES: usize = 4;

/// One step's messages: their bytes back to back, and per message its MCAP
/// channel, sequence number, log time and end offset in `data`.
#[derive(Default)]
struct Batch {
    data: String,
    msgs: Vec<(u16, u32, u64, usize)>,
}

enum Cmd {
    Batch(Batch),
    /// Adds a channel (schema id, topic) and answers its MCAP id.
    Channel(u16, String, mpsc::Sender<Result<u16, String>>),
}

/// The thread that writes the file: encoding stays with the run, the writing
/// (MCAP records, indexes, CRCs, the file system) overlaps with it.
struct WriterThread {
    tx: mpsc::SyncSender<Cmd>,
    /// Emptied batches coming back, so a step allocates nothing.
    back: mpsc::Receiver<Batch>,
    handle: std::thread::JoinHandle<(McapWriter, Option<String>)>,
}

impl WriterThread {
    fn start(mut w: McapWriter, path: PathBuf) -> Result<Self, String> {
        let (tx, rx) = mpsc::sync_channel::<Cmd>(BATCHES);
        let (back_tx, back) = mpsc::channel::<Batch>();
        let shown = path.clone();
        let handle = std::thread::Builder::new()
            .name("etfc-mcap".into())
            .spawn(move || {
                let mut error = None;
                for cmd in rx {
                    match cmd {
                        Cmd::Batch(mut b) => {
                            let mut start = 0;
                            for &(channel_id, sequence, ns, end) in &b.msgs {
                                if error.is_some() {
                                    break;
                                }
                                let h = MessageHeader {
                                    channel_id,
                                    sequence,
                                    log_time: ns,
                                    publish_time: ns,
                                };
                                if let Err(e) =
                                    w.write_to_known_channel(&h, &b.data.as_bytes()[start..end])
                                {
                                    error = Some(err(&path, e));
                                }
                                start = end;
                            }
                            b.data.clear();
                            b.msgs.clear();
                            let _ = back_tx.send(b);
                        }
                        Cmd::Channel(schema, topic, reply) => {
                            let r = w
                                .add_channel(schema, &topic, "json", &BTreeMap::new())
                                .map_err(|e| err(&path, e));
                            let _ = reply.send(r);
                        }
                    }
                }
                (w, error)
            })
            .map_err(|e| err(&shown, format!("starting the writer thread: {e}")))?;
        Ok(WriterThread { tx, back, handle })
    }

    /// Waits for the thread to write what it was given; the writer back.
    fn join(self, path: &Path) -> Result<McapWriter, String> {
        drop(self.tx);
        let (w, error) = self
            .handle
            .join()
            .map_err(|_| err(path, "the writer thread panicked"))?;
        match error {
            Some(e) => Err(e),
            None => Ok(w),
        }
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
    seq: [u32; 4],
    refs: Vec<f64>,
    changes: Vec<(f64, Vec<Vec<f64>>)>,
    next_change: usize,
    started: bool,
    last_sent: Vec<Option<usize>>,
    d: Vec<Vec<f64>>,
    ld: Vec<Vec<f64>>,
    err: Vec<f64>,
    json: String,
    bytes: Vec<u8>,
    /// The references' spheres, and after how many reference changes.
    refs_cache: Option<(usize, String)>,
    /// The constant parts of the scene's marks.
    tails: Option<Tails>,
}

/// The JSON after the pose of each drawn agent's arrow, reference sphere and
/// target sphere (sizes and color), for one mark size.
struct Tails {
    key: (u64, usize),
    arrows: Vec<String>,
    references: Vec<String>,
    targets: Vec<String>,
}

impl Tails {
    fn new(key: (u64, usize), size: f64, shown: &[usize]) -> Self {
        let arrow = |i: usize| {
            let mut s = String::from(",\"shaft_length\":");
            num32(&mut s, size);
            s.push_str(",\"shaft_diameter\":");
            num32(&mut s, 0.25 * size);
            s.push_str(",\"head_length\":");
            num32(&mut s, 0.6 * size);
            s.push_str(",\"head_diameter\":");
            num32(&mut s, 0.6 * size);
            s.push_str(",\"color\":");
            color(&mut s, agent_rgb(i), 1.0);
            s.push('}');
            s
        };
        let sphere = |i: usize, alpha: f32| {
            let mut s = String::from(",\"size\":{\"x\":");
            num32(&mut s, 0.5 * size);
            s.push_str(",\"y\":");
            num32(&mut s, 0.5 * size);
            s.push_str(",\"z\":");
            num32(&mut s, 0.5 * size);
            s.push_str("},\"color\":");
            color(&mut s, agent_rgb(i), alpha);
            s.push('}');
            s
        };
        Tails {
            key,
            arrows: shown.iter().map(|&i| arrow(i)).collect(),
            references: shown.iter().map(|&i| sphere(i, 0.35)).collect(),
            targets: shown.iter().map(|&i| sphere(i, 0.6)).collect(),
        }
    }
}

/// A JSON number (null when not finite).
fn num(s: &mut String, v: f64) {
    if v.is_finite() {
        s.push_str(ryu::Buffer::new().format_finite(v));
    } else {
        s.push_str("null");
    }
}

/// A JSON number in single precision (geometry), null when not finite.
fn num32(s: &mut String, v: f64) {
    let f = v as f32;
    if f.is_finite() {
        s.push_str(ryu::Buffer::new().format_finite(f));
    } else {
        s.push_str("null");
    }
}

fn stamp(s: &mut String, ns: u64) {
    use std::fmt::Write as _;
    let _ = write!(
        s,
        "{{\"sec\":{},\"nsec\":{}}}",
        ns / 1_000_000_000,
        ns % 1_000_000_000
    );
}

/// The agent palette (matches the figures), as RGB in [0, 1].
fn agent_rgb(i: usize) -> (f32, f32, f32) {
    let (r, g, b) = crate::plots::agent_rgb(i);
    (r as f32 / 255.0, g as f32 / 255.0, b as f32 / 255.0)
}

fn color(s: &mut String, (r, g, b): (f32, f32, f32), a: f32) {
    s.push_str("{\"r\":");
    num32(s, r as f64);
    s.push_str(",\"g\":");
    num32(s, g as f64);
    s.push_str(",\"b\":");
    num32(s, b as f64);
    s.push_str(",\"a\":");
    num32(s, a as f64);
    s.push('}');
}

/// A pose at (x, y, 0) rotated by `phi` about z.
fn pose(s: &mut String, x: f64, y: f64, phi: f64) {
    s.push_str("{\"position\":{\"x\":");
    num32(s, x);
    s.push_str(",\"y\":");
    num32(s, y);
    s.push_str(",\"z\":0},\"orientation\":{\"x\":0,\"y\":0,\"z\":");
    if phi == 0.0 {
        // sin 0 and cos 0 as num32 writes them, without computing them.
        s.push_str("0.0,\"w\":1.0}}");
        return;
    }
    let (sin, cos) = (0.5 * phi).sin_cos();
    num32(s, sin);
    s.push_str(",\"w\":");
    num32(s, cos);
    s.push_str("}}");
}

impl RunRecorder<'_, '_> {
    /// A buffer to build a message of this step in ([`Recording::take_buf`]).
    fn buf(&mut self) -> (String, usize) {
        self.rec.take_buf(&mut self.json)
    }

    /// Ends the message built in `buf` on channel `which`.
    fn write(&mut self, which: usize, ns: u64, buf: (String, usize)) {
        let seq = self.seq[which];
        self.seq[which] = seq.wrapping_add(1);
        self.rec
            .emit_built(self.channels[which], (seq, ns), buf, &mut self.json);
    }

    /// Whether channel `which` goes anywhere (encoding is skipped otherwise).
    fn wanted(&self, which: usize) -> bool {
        self.rec.wanted(self.channels[which])
    }

    fn update_refs(&mut self, k: usize, n: usize, ny: usize) {
        let ts = self.rec.info.ts;
        if !self.started {
            self.refs = self_refs(n, ny, &self.rec.info.sim.references);
            self.started = true;
        }
        while self.next_change < self.changes.len()
            && self.changes[self.next_change].0 <= k as f64 * ts + 1e-9 * ts
        {
            self.refs = self_refs(n, ny, &self.changes[self.next_change].1);
            self.next_change += 1;
        }
    }

    /// ‖η^i‖ of every agent: `η^i = Σ_j L_ij (r^j − p^j)` per component.
    fn formation_errors(&mut self, v: &StepView<'_>, n: usize, ny: usize) {
        for q in 0..ny {
            for i in 0..n {
                self.d[q][i] = self.refs[i * ny + q] - v.positions[i * ny + q];
            }
            self.rec
                .info
                .graph
                .laplacian_mul(&self.d[q], &mut self.ld[q]);
        }
        for i in 0..n {
            self.err[i] = (0..ny)
                .map(|q| self.ld[q][i] * self.ld[q][i])
                .sum::<f64>()
                .sqrt();
        }
    }

    fn xy(v: &StepView<'_>, i: usize, ny: usize) -> (f64, f64) {
        let x = v.positions[i * ny];
        let y = if ny > 1 { v.positions[i * ny + 1] } else { 0.0 };
        (x, y)
    }

    fn scene(&mut self, v: &StepView<'_>, ns: u64, n: usize, ny: usize) {
        let flash = ((FLASH_SECONDS / self.rec.info.ts).round() as usize).max(1);
        let shown = std::mem::take(&mut self.rec.shown);
        let (mut s, start) = self.buf();
        // Size of the marks: a fraction of the formation's extent.
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for i in 0..n {
            let rx = self.refs[i * ny];
            let ry = if ny > 1 { self.refs[i * ny + 1] } else { 0.0 };
            lo = [lo[0].min(rx), lo[1].min(ry)];
            hi = [hi[0].max(rx), hi[1].max(ry)];
        }
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let spacing = if n > 1 {
            extent / (n as f64).sqrt()
        } else {
            extent
        };
        let size = if spacing.is_finite() && spacing > 0.0 {
            (0.3 * spacing).min(0.15)
        } else {
            0.15
        };
        // What follows each mark's pose depends only on the mark size and the
        // agent: formatted once per size.
        let key = (size.to_bits(), shown.len());
        let tails = match self.tails.take() {
            Some(t) if t.key == key => t,
            _ => Tails::new(key, size, &shown),
        };
        let entity = |s: &mut String, id: &str, first: bool| {
            if !first {
                s.push(',');
            }
            s.push_str("{\"timestamp\":");
            stamp(s, ns);
            s.push_str(",\"frame_id\":\"world\",\"id\":\"");
            s.push_str(id);
            s.push_str("\",\"lifetime\":{\"sec\":0,\"nsec\":0},\"frame_locked\":false,");
        };
        s.push_str("{\"deletions\":[],\"entities\":[");
        // Agents: arrows along the heading.
        entity(&mut s, "agents", true);
        s.push_str("\"arrows\":[");
        for (c, &i) in shown.iter().enumerate() {
            if c > 0 {
                s.push(',');
            }
            let (x, y) = Self::xy(v, i, ny);
            s.push_str("{\"pose\":");
            pose(&mut s, x, y, v.headings[i]);
            s.push_str(&tails.arrows[c]);
        }
        s.push_str("]}");
        // Events: a fading sphere on every drawn agent that sent recently.
        entity(&mut s, "events", false);
        s.push_str("\"spheres\":[");
        let mut first = true;
        for &i in &shown {
            let Some(last) = self.last_sent[i] else {
                continue;
            };
            let age = v.k - last;
            if age >= flash {
                continue;
            }
            if !first {
                s.push(',');
            }
            first = false;
            let (x, y) = Self::xy(v, i, ny);
            s.push_str("{\"pose\":");
            pose(&mut s, x, y, 0.0);
            s.push_str(",\"size\":{\"x\":");
            num32(&mut s, 1.6 * size);
            s.push_str(",\"y\":");
            num32(&mut s, 1.6 * size);
            s.push_str(",\"z\":");
            num32(&mut s, 0.2 * size);
            s.push_str("},\"color\":");
            let a = 0.8 * (1.0 - age as f32 / flash as f32);
            color(&mut s, (0.85, 0.1, 0.1), a.max(0.1));
            s.push('}');
        }
        s.push_str("]}");
        // References r^i and the target formation (references moved to the centroid).
        let (mut cx, mut cy, mut rx, mut ry) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let (x, y) = Self::xy(v, i, ny);
            cx += x;
            cy += y;
            rx += self.refs[i * ny];
            ry += if ny > 1 { self.refs[i * ny + 1] } else { 0.0 };
        }
        let nf = n.max(1) as f64;
        let (sx, sy) = ((cx - rx) / nf, (cy - ry) / nf);
        for (id, (ox, oy)) in [("references", (0.0, 0.0)), ("targets", (sx, sy))] {
            entity(&mut s, id, false);
            // The references' spheres change only with the references.
            let cached = id == "references";
            if cached {
                if let Some((at, text)) = &self.refs_cache {
                    if *at == self.next_change {
                        s.push_str(text);
                        continue;
                    }
                }
            }
            let from = s.len();
            s.push_str("\"spheres\":[");
            for (c, &i) in shown.iter().enumerate() {
                if c > 0 {
                    s.push(',');
                }
                let x = self.refs[i * ny] + ox;
                let y = if ny > 1 { self.refs[i * ny + 1] } else { 0.0 } + oy;
                s.push_str("{\"pose\":");
                pose(&mut s, x, y, 0.0);
                s.push_str(if cached {
                    &tails.references[c]
                } else {
                    &tails.targets[c]
                });
            }
            s.push_str("]}");
            if cached {
                self.refs_cache = Some((self.next_change, s[from..].to_string()));
            }
        }
        s.push_str("]}");
        self.rec.shown = shown;
        self.tails = Some(tails);
        self.write(0, ns, (s, start));
    }

    fn points(&mut self, v: &StepView<'_>, ns: u64, n: usize, ny: usize) {
        // Rows of fixed width, written in place (the padding stays zero).
        self.bytes.resize(n * POINT_STRIDE, 0);
        for (i, row) in self.bytes.chunks_exact_mut(POINT_STRIDE).enumerate() {
            let (x, y) = Self::xy(v, i, ny);
            row[0..4].copy_from_slice(&(x as f32).to_le_bytes());
            row[4..8].copy_from_slice(&(y as f32).to_le_bytes());
            row[8..12].copy_from_slice(&(v.headings[i] as f32).to_le_bytes());
            row[12..16].copy_from_slice(&(self.err[i] as f32).to_le_bytes());
            row[16..20].copy_from_slice(&(i as u32 + 1).to_le_bytes());
            row[20] = u8::from(v.sent[i]);
        }
        let (mut buf, start) = self.buf();
        let s = &mut buf;
        s.push_str("{\"timestamp\":");
        stamp(s, ns);
        s.push_str(
            ",\"frame_id\":\"world\",\"pose\":{\"position\":{\"x\":0,\"y\":0,\"z\":0},\
             \"orientation\":{\"x\":0,\"y\":0,\"z\":0,\"w\":1}},\"point_stride\":24,\"fields\":[\
             {\"name\":\"x\",\"offset\":0,\"type\":7},{\"name\":\"y\",\"offset\":4,\"type\":7},\
             {\"name\":\"heading\",\"offset\":8,\"type\":7},\
             {\"name\":\"formation_error\",\"offset\":12,\"type\":7},\
             {\"name\":\"agent\",\"offset\":16,\"type\":5},\
             {\"name\":\"sent\",\"offset\":20,\"type\":1}],\"data\":\"",
        );
        base64::engine::general_purpose::STANDARD.encode_string(&self.bytes, s);
        s.push_str("\"}");
        self.write(1, ns, (buf, start));
    }

    fn metrics(&mut self, v: &StepView<'_>, ns: u64) {
        use std::fmt::Write as _;
        let msgs = v.sent.iter().filter(|s| **s).count();
        let (mut buf, start) = self.buf();
        let s = &mut buf;
        let _ = write!(s, "{{\"k\":{},\"t\":", v.k);
        num(s, v.t);
        s.push_str(",\"eta_norm\":");
        num(s, v.eta_norm);
        let _ = write!(
            s,
            ",\"messages\":{msgs},\"outside_theta\":{}}}",
            v.outside_theta
        );
        self.write(2, ns, (buf, start));
        // Per-agent formation error of the drawn agents.
        let (mut buf, start) = self.buf();
        let s = &mut buf;
        let n = self.err.len();
        let max = self.err.iter().copied().fold(0.0, f64::max);
        let mean = self.err.iter().sum::<f64>() / n.max(1) as f64;
        s.push_str("{\"t\":");
        num(s, v.t);
        s.push_str(",\"max\":");
        num(s, max);
        s.push_str(",\"mean\":");
        num(s, mean);
        for &i in &self.rec.shown {
            let _ = write!(s, ",\"a{}\":", i + 1);
            num(s, self.err[i]);
        }
        s.push('}');
        self.write(3, ns, (buf, start));
    }

    /// The step's trigger events as one message (none without events):
    /// `{"estimator", "k", "t", "agents": [senders, 1-based]}`.
    fn events(&mut self, v: &StepView<'_>, ns: u64) {
        use std::fmt::Write as _;
        let wanted = self.rec.wanted(self.rec.events);
        let (mut buf, start) = self.buf();
        let s = &mut buf;
        for (i, &sent) in v.sent.iter().enumerate() {
            if !sent {
                continue;
            }
            self.last_sent[i] = Some(v.k);
            if !wanted {
                continue;
            }
            if s.len() == start {
                let _ = write!(
                    s,
                    "{{\"estimator\":\"{}\",\"k\":{},\"t\":",
                    self.estimator.name(),
                    v.k
                );
                num(s, v.t);
                s.push_str(",\"agents\":[");
            } else {
                s.push(',');
            }
            s.push_str(itoa::Buffer::new().format(i + 1));
        }
        if s.len() == start {
            // Nothing to send: the buffer goes back as it was.
            self.rec.give_back(buf, &mut self.json);
            return;
        }
        s.push_str("]}");
        let seq = self.rec.events_seq;
        self.rec.events_seq = seq.wrapping_add(1);
        let ch = self.rec.events;
        self.rec
            .emit_built(ch, (seq, ns), (buf, start), &mut self.json);
    }
}

/// Nanoseconds of `t` seconds (t ≥ 0).
pub fn nanos(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

impl Observer for RunRecorder<'_, '_> {
    fn step(&mut self, v: &StepView<'_>) {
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
            self.scene(v, ns, n, ny);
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

/// An MCAP writer on `file` (uncompressed, no profile) whose first records are
/// the metadata `meta` (plus `log_time` and `version`) and the scenario text
/// as the `scenario.toml` attachment: the header every etfc recording shares.
fn open_writer(
    file: BufWriter<File>,
    path: &Path,
    mut meta: BTreeMap<String, String>,
    scenario_text: &str,
) -> Result<mcap::Writer<BufWriter<File>>, String> {
    let opts = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(format!("etfc {}", env!("CARGO_PKG_VERSION")));
    let mut w = opts.create(file).map_err(|e| err(path, e))?;
    meta.insert("log_time".into(), "simulated time t_k = k·Ts".into());
    meta.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    w.write_metadata(&mcap::records::Metadata {
        name: "etfc".into(),
        metadata: meta,
    })
    .map_err(|e| err(path, e))?;
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: "scenario.toml".into(),
        media_type: "application/toml".into(),
        data: Cow::Borrowed(scenario_text.as_bytes()),
    })
    .map_err(|e| err(path, e))?;
    Ok(w)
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
    use std::fmt::Write as _;
    let agent = a.id + 1;
    let mut meta = BTreeMap::new();
    meta.insert("scenario".into(), a.name.to_string());
    meta.insert("agent".into(), agent.to_string());
    meta.insert("estimator".into(), a.estimator.name().to_string());
    meta.insert("ts".into(), a.ts.to_string());
    let mut w = open_writer(file, path, meta, a.scenario_text)?;
    let js = "jsonschema";
    let no = BTreeMap::new();
    let pose_s = w
        .add_schema("foxglove.PoseInFrame", js, POSE_SCHEMA.as_bytes())
        .map_err(|e| err(path, e))?;
    let step_s = w
        .add_schema("etfc.AgentStep", js, AGENT_STEP_SCHEMA.as_bytes())
        .map_err(|e| err(path, e))?;
    let ev_s = w
        .add_schema("etfc.TriggerEvents", js, EVENT_SCHEMA.as_bytes())
        .map_err(|e| err(path, e))?;
    let mut chan = |schema: u16, topic: String| {
        w.add_channel(schema, &topic, "json", &no)
            .map_err(|e| err(path, e))
    };
    let pose_c = chan(pose_s, format!("/agent_{agent}/pose"))?;
    let ref_c = chan(pose_s, format!("/agent_{agent}/reference"))?;
    let step_c = chan(step_s, format!("/agent_{agent}/trigger"))?;
    let ev_c = chan(ev_s, "/events".to_string())?;
    let mut s = String::new();
    let pose_msg = |s: &mut String, ns: u64, p: &[f64], phi: f64| {
        s.clear();
        s.push_str("{\"timestamp\":");
        stamp(s, ns);
        s.push_str(",\"frame_id\":\"world\",\"pose\":");
        let x = p.first().copied().unwrap_or(0.0);
        let y = p.get(1).copied().unwrap_or(0.0);
        pose(s, x, y, phi);
        s.push('}');
    };
    let put = |w: &mut McapWriter, ch: u16, seq: u32, ns: u64, s: &str| {
        let h = MessageHeader {
            channel_id: ch,
            sequence: seq,
            log_time: ns,
            publish_time: ns,
        };
        w.write_to_known_channel(&h, s.as_bytes())
            .map_err(|e| err(path, e))
    };
    pose_msg(&mut s, 0, a.reference, 0.0);
    put(&mut w, ref_c, 0, 0, &s)?;
    let mut events = 0u32;
    for (k, r) in a.records.iter().enumerate() {
        let t = k as f64 * a.ts;
        let ns = nanos(t);
        pose_msg(&mut s, ns, &r.p, r.phi);
        put(&mut w, pose_c, k as u32, ns, &s)?;
        s.clear();
        let _ = write!(s, "{{\"k\":{k},\"t\":");
        num(&mut s, t);
        let _ = write!(s, ",\"sent\":{},\"error_sq\":", r.sent);
        num(&mut s, r.error_sq);
        s.push_str(",\"eta_hat_sq\":");
        num(&mut s, r.eta_hat_sq);
        let _ = write!(s, ",\"outside_theta\":{}}}", r.outside_theta);
        put(&mut w, step_c, k as u32, ns, &s)?;
        if r.sent {
            s.clear();
            let _ = write!(
                s,
                "{{\"estimator\":\"{}\",\"k\":{k},\"t\":",
                a.estimator.name()
            );
            num(&mut s, t);
            let _ = write!(s, ",\"agents\":[{agent}]}}");
            put(&mut w, ev_c, events, ns, &s)?;
            events += 1;
        }
    }
    w.finish().map_err(|e| err(path, e))?;
    let mut inner = w.into_inner();
    std::io::Write::flush(&mut inner).map_err(|e| err(path, e))
}

// JSON Schemas (draft 2020-12 subset) of the messages written here. The
// foxglove.* ones describe the fields of Foxglove's well-known schemas that are
// used; Foxglove recognizes them by name.

const SCENE_SCHEMA: &str = concat!(
    r##"{"title":"foxglove.SceneUpdate","type":"object","$defs":{"##,
    r##""vec3":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"##,
    r##""quat":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}},"##,
    r##""pose":{"type":"object","properties":{"position":{"$ref":"#/$defs/vec3"},"orientation":{"$ref":"#/$defs/quat"}}},"##,
    r##""color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"##,
    r##"},"properties":{"deletions":{"type":"array"},"entities":{"type":"array","items":{"type":"object","properties":{"##,
    r##""timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"##,
    r##""frame_id":{"type":"string"},"id":{"type":"string"},"##,
    r##""lifetime":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"##,
    r##""frame_locked":{"type":"boolean"},"##,
    r##""arrows":{"type":"array","items":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"shaft_length":{"type":"number"},"shaft_diameter":{"type":"number"},"head_length":{"type":"number"},"head_diameter":{"type":"number"},"color":{"$ref":"#/$defs/color"}}}},"##,
    r##""spheres":{"type":"array","items":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"size":{"$ref":"#/$defs/vec3"},"color":{"$ref":"#/$defs/color"}}}}"##,
    r##"}}}}}"##
);

const POINT_CLOUD_SCHEMA: &str = concat!(
    r##"{"title":"foxglove.PointCloud","type":"object","properties":{"##,
    r##""timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"##,
    r##""frame_id":{"type":"string"},"##,
    r##""pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}},"##,
    r##""point_stride":{"type":"integer","minimum":0},"##,
    r##""fields":{"type":"array","items":{"type":"object","properties":{"name":{"type":"string"},"offset":{"type":"integer"},"type":{"type":"integer"}}}},"##,
    r##""data":{"type":"string","contentEncoding":"base64"}}}"##
);

const METRICS_SCHEMA: &str = r##"{"title":"etfc.Metrics","type":"object","properties":{"k":{"type":"integer","description":"step"},"t":{"type":"number","description":"simulated time [s]"},"eta_norm":{"type":["number","null"],"description":"‖η_k‖₂ of the network"},"messages":{"type":"integer","description":"messages sent at this step"},"outside_theta":{"type":"boolean","description":"some θ outside Θ"}}}"##;

const FORMATION_ERROR_SCHEMA: &str = r##"{"title":"etfc.FormationError","type":"object","description":"‖η^i_k‖₂ per drawn agent (a<i>, 1-based), their max and mean over all agents","properties":{"t":{"type":"number"},"max":{"type":["number","null"]},"mean":{"type":["number","null"]}},"additionalProperties":{"type":["number","null"]}}"##;

const EVENT_SCHEMA: &str = r##"{"title":"etfc.TriggerEvents","type":"object","description":"the messages κ sent at one step (one message per step with events)","properties":{"estimator":{"type":"string"},"k":{"type":"integer","description":"step"},"t":{"type":"number","description":"simulated time [s]"},"agents":{"type":"array","items":{"type":"integer"},"description":"the senders, 1-based, ascending"}}}"##;

const POSE_SCHEMA: &str = concat!(
    r##"{"title":"foxglove.PoseInFrame","type":"object","properties":{"##,
    r##""timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"##,
    r##""frame_id":{"type":"string"},"##,
    r##""pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"##,
    r##""orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"##
);

const AGENT_STEP_SCHEMA: &str = r##"{"title":"etfc.AgentStep","type":"object","description":"one step of one agent's trigger","properties":{"k":{"type":"integer"},"t":{"type":"number"},"sent":{"type":"boolean"},"error_sq":{"type":["number","null"],"description":"e'e with the post-message estimate"},"eta_hat_sq":{"type":["number","null"],"description":"η̂'η̂ of the formation error the controller used"},"outside_theta":{"type":"boolean"}}}"##;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json() {
        for s in [
            SCENE_SCHEMA,
            POINT_CLOUD_SCHEMA,
            METRICS_SCHEMA,
            FORMATION_ERROR_SCHEMA,
            EVENT_SCHEMA,
            POSE_SCHEMA,
            AGENT_STEP_SCHEMA,
        ] {
            let v: serde_json::Value = serde_json::from_str(s).expect(s);
            assert!(v["title"].is_string() || v["type"] == "object");
        }
    }

    #[test]
    fn numbers_are_json() {
        let mut s = String::new();
        for v in [0.0, -0.0, 1e-300, 1e300, 0.1, f64::NAN, f64::INFINITY] {
            s.clear();
            num(&mut s, v);
            let p: serde_json::Value = serde_json::from_str(&s).expect(&s);
            if v.is_finite() {
                assert_eq!(p.as_f64(), Some(v));
            } else {
                assert!(p.is_null());
            }
            s.clear();
            num32(&mut s, v);
            let _: serde_json::Value = serde_json::from_str(&s).expect(&s);
        }
        assert_eq!(nanos(0.01 * 7.0), 70_000_000);
    }
}
