//! Agents as processes over Zenoh (`etfc agent`, `etfc launch`).
//!
//! Every agent is one process running [`etfc::agent::Agent`] with only local
//! information; its trigger messages `κ` travel over Zenoh on the key
//! `etfc/<run>/k/<id>`, to which only its neighbours subscribe.
//!
//! **Lockstep** (default): a step barrier on `etfc/<run>/s/<id>`. After each
//! trigger round every agent publishes a status (step, round, sent or not);
//! an agent moves on once it holds every agent's status of the round and the
//! messages of its neighbours that sent. Rounds end when nobody sent, so the
//! fixpoint trigger runs exactly as in the simulator, and the run equals
//! `etfc simulate` bit for bit. The statuses are synchronization only: they
//! carry no state, and no agent learns anything about a non-neighbour's plant.
//!
//! **Real time**: every agent ticks on its own clock at `Ts`, applies whatever
//! messages have arrived (late ones counted), and never waits; the trigger
//! is tested once per step.
//!
//! Start-up: subscribers first, then a liveliness token and a hello with a
//! random nonce; an agent starts when every agent has reported that it sees
//! everyone (so no message is sent before its receivers exist). Two processes
//! with the same id see each other's nonce and stop with an error; an agent
//! that leaves is seen by its liveliness token.

use crate::commands::Failure;
use etfc::agent::{Agent, Message, StepRecord};
use etfc::estimator::EstimatorKind;
use etfc::faults::Faults;
use etfc::gains::Gains;
use etfc::scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// Version of the status format and of the agent report.
const STATUS_VERSION: u8 = 1;
const STATUS_MAGIC: &[u8; 4] = b"ETFS";
const STATUS_LEN: usize = 32;

/// How the agents keep time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// A step barrier: all agents advance step k together (equals `simulate`).
    Lockstep,
    /// Every agent ticks at Ts on its own clock; nothing waits.
    Realtime,
}

/// What `etfc agent` needs.
#[derive(Debug, Clone)]
pub struct AgentArgs {
    /// The scenario (already loaded).
    pub scenario: Scenario,
    /// The gains.
    pub gains: Gains,
    /// Agent index (0-based).
    pub id: usize,
    /// Estimator.
    pub estimator: EstimatorKind,
    /// Where it listens and whom it connects to.
    pub endpoints: Endpoints,
    /// Lockstep or real time.
    pub mode: Mode,
    /// Longest wait for other agents (start-up, each barrier), seconds.
    pub timeout: f64,
}

/// The agent's place on the network.
#[derive(Debug, Clone)]
pub struct Endpoints {
    /// Endpoint to listen on.
    pub listen: Option<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Run name (isolates concurrent runs on the same network).
    pub run: String,
}

/// A status on the barrier key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Status {
    /// "I am here" with the process nonce; `ready`: I see every agent.
    Hello { nonce: u64, ready: bool },
    /// Round `round` of step `step` is done here; `sent`: I sent in it.
    Round { step: u64, round: u32, sent: bool },
    /// Finished every step.
    Done,
}

fn encode_status(id: usize, s: Status) -> Vec<u8> {
    let (kind, step, round, value) = match s {
        Status::Hello { nonce, ready } => (u8::from(ready), 0, 0, nonce),
        Status::Round { step, round, sent } => (2, step, round, u64::from(sent)),
        Status::Done => (3, 0, 0, 0),
    };
    let mut b = Vec::with_capacity(STATUS_LEN);
    b.extend_from_slice(STATUS_MAGIC);
    b.push(STATUS_VERSION);
    b.push(kind);
    b.extend_from_slice(&[0, 0]);
    b.extend_from_slice(&(id as u32).to_le_bytes());
    b.extend_from_slice(&step.to_le_bytes());
    b.extend_from_slice(&round.to_le_bytes());
    b.extend_from_slice(&value.to_le_bytes());
    b
}

fn decode_status(b: &[u8]) -> Option<(usize, Status)> {
    if b.len() != STATUS_LEN || &b[..4] != STATUS_MAGIC || b[4] != STATUS_VERSION {
        return None;
    }
    let id = u32::from_le_bytes(b[8..12].try_into().ok()?) as usize;
    let step = u64::from_le_bytes(b[12..20].try_into().ok()?);
    let round = u32::from_le_bytes(b[20..24].try_into().ok()?);
    let value = u64::from_le_bytes(b[24..32].try_into().ok()?);
    let s = match b[5] {
        0 | 1 => Status::Hello {
            nonce: value,
            ready: b[5] == 1,
        },
        2 if value <= 1 => Status::Round {
            step,
            round,
            sent: value == 1,
        },
        3 => Status::Done,
        _ => return None,
    };
    Some((id, s))
}

/// What arrives from the network (pushed by Zenoh's callbacks).
enum Event {
    Kappa(Vec<u8>),
    Status(Vec<u8>),
    Alive(usize, bool),
}

/// The agent's result, printed as JSON on stdout for `etfc launch`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AgentReport {
    /// Report format version.
    pub version: u8,
    /// Agent (1-based).
    pub id: usize,
    /// Estimator.
    pub estimator: EstimatorKind,
    /// Mode.
    pub mode: Mode,
    /// Messages sent.
    pub events: u64,
    /// Messages received and applied.
    pub received: u64,
    /// Invalid messages dropped (bad format, not a neighbour, sizes, NaN).
    pub rejected: u64,
    /// The first few reasons for rejections.
    pub rejections: Vec<String>,
    /// Messages lost by the seeded fault model.
    pub fault_dropped: u64,
    /// Real time: messages applied later than the step after they were sent.
    pub late: u64,
    /// Real time: agents (1-based) that left before the end, with the step.
    pub left: Vec<(usize, u64)>,
    /// Wall time of the steps, seconds.
    pub seconds: f64,
    /// What the agent recorded, one entry per step.
    pub records: Vec<StepRecord>,
}

fn fail(message: impl Into<String>) -> Failure {
    Failure {
        status: None,
        code: 1,
        message: message.into(),
    }
}

fn zerr(what: &str, e: zenoh::Error) -> Failure {
    fail(format!(
        "zenoh: {what}: {}",
        clean_zenoh_error(&e.to_string())
    ))
}

/// A Zenoh error without the source locations it carries (paths inside the
/// cargo registry mean nothing to a user).
fn clean_zenoh_error(e: &str) -> String {
    let mut out = String::new();
    for part in e.split(" at ") {
        let location = part.contains(".rs:") || part.contains("/.cargo/") || part.contains("/src/");
        if out.is_empty() {
            out.push_str(part);
        } else if !location {
            out.push_str(" at ");
            out.push_str(part);
        }
    }
    etfc::text::escape(out.trim())
}

/// Checks a `--listen`/`--connect` endpoint: this build speaks TCP only,
/// `tcp/HOST:PORT`. Bad input (exit 2) before Zenoh sees it.
pub fn check_endpoint(option: &str, ep: &str) -> Result<(), Failure> {
    let ok = ep
        .strip_prefix("tcp/")
        .and_then(|a| a.rsplit_once(':'))
        .is_some_and(|(h, p)| !h.is_empty() && !h.contains('/') && p.parse::<u16>().is_ok());
    if ok {
        return Ok(());
    }
    Err(Failure {
        status: None,
        code: 2,
        message: format!(
            "{option} {}: expected a TCP endpoint tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447",
            etfc::text::escape(ep)
        ),
    })
}

/// The Zenoh configuration: peer mode, explicit endpoints, no multicast scouting.
fn config(listen: Option<&str>, connect: &[String]) -> Result<zenoh::Config, Failure> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| {
            fail(format!(
                "zenoh configuration {k} = {}: {}",
                etfc::text::escape(&v),
                clean_zenoh_error(&e.to_string())
            ))
        })
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    let listen: Vec<String> = listen.map(|l| vec![l.to_string()]).unwrap_or_default();
    set(
        &mut c,
        "listen/endpoints",
        serde_json::to_string(&listen).unwrap(),
    )?;
    set(
        &mut c,
        "connect/endpoints",
        serde_json::to_string(connect).unwrap(),
    )?;
    // Connect in the background and retry (an agent may start before the
    // ones it connects to listen); the start-up handshake bounds the wait.
    set(&mut c, "connect/timeout_ms", "-1".into())?;
    set(&mut c, "connect/exit_on_failure", "false".into())?;
    Ok(c)
}

fn nonce(id: usize) -> u64 {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let mut h = t ^ (u64::from(std::process::id()) << 32) ^ id as u64;
    h = (h ^ (h >> 33)).wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^ (h >> 33)
}

fn last_segment_id(key: &str) -> Option<usize> {
    key.rsplit('/').next()?.parse().ok()
}

/// Runs one agent to the end; returns its report.
pub fn run_agent(a: &AgentArgs) -> Result<AgentReport, Failure> {
    let sc = &a.scenario;
    let n = sc.graph.n();
    if a.id >= n {
        return Err(Failure {
            status: None,
            code: 2,
            message: format!("--id {}: the scenario has agents 1..{n}", a.id + 1),
        });
    }
    let cfg = &sc.sim;
    let mut agent = Agent::new(a.id, &sc.model, &sc.graph, &a.gains, cfg, a.estimator)?;
    let sources = agent.sources();
    let steps = cfg.steps(sc.model.ts) as u64;
    let faults: Faults = cfg.faults;
    let timeout = Duration::from_secs_f64(a.timeout);

    let ep = &a.endpoints;
    if ep.run.is_empty()
        || !ep
            .run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(Failure {
            status: None,
            code: 2,
            message: format!("--run {:?}: use letters, digits, - and _ only", ep.run),
        });
    }
    if let Some(l) = &ep.listen {
        check_endpoint("--listen", l)?;
    }
    for c in &ep.connect {
        check_endpoint("--connect", c)?;
    }
    let session = zenoh::open(config(ep.listen.as_deref(), &ep.connect)?)
        .wait()
        .map_err(|e| zerr("opening the session", e))?;
    let (tx, rx) = mpsc::channel::<Event>();
    let base = format!("etfc/{}", ep.run);
    // Subscribers first: one per neighbour for κ, all statuses, liveliness.
    let mut subs = Vec::new();
    for &j in &sources {
        let tx = tx.clone();
        let s = session
            .declare_subscriber(format!("{base}/k/{j}"))
            .callback(move |s| {
                let _ = tx.send(Event::Kappa(s.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(|e| zerr("subscribing", e))?;
        subs.push(s);
    }
    let txs = tx.clone();
    let status_sub = session
        .declare_subscriber(format!("{base}/s/*"))
        .callback(move |s| {
            let _ = txs.send(Event::Status(s.payload().to_bytes().into_owned()));
        })
        .wait()
        .map_err(|e| zerr("subscribing", e))?;
    let txl = tx.clone();
    let alive_sub = session
        .liveliness()
        .declare_subscriber(format!("{base}/alive/*"))
        .history(true)
        .callback(move |s| {
            if let Some(j) = last_segment_id(s.key_expr().as_str()) {
                let _ = txl.send(Event::Alive(j, s.kind() == SampleKind::Put));
            }
        })
        .wait()
        .map_err(|e| zerr("subscribing to liveliness", e))?;
    drop(tx);
    let kappa_pub = session
        .declare_publisher(format!("{base}/k/{}", a.id))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| zerr("declaring the publisher", e))?;
    let status_pub = session
        .declare_publisher(format!("{base}/s/{}", a.id))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| zerr("declaring the publisher", e))?;
    let _token = session
        .liveliness()
        .declare_token(format!("{base}/alive/{}", a.id))
        .wait()
        .map_err(|e| zerr("declaring the liveliness token", e))?;

    let mut net = Net {
        id: a.id,
        n,
        rx,
        alive: vec![false; n],
        was_alive: vec![false; n],
        statuses: HashMap::new(),
        kappas: HashMap::new(),
        done: vec![false; n],
        report: AgentReport {
            version: STATUS_VERSION,
            id: a.id + 1,
            estimator: a.estimator,
            mode: a.mode,
            events: 0,
            received: 0,
            rejected: 0,
            rejections: Vec::new(),
            fault_dropped: 0,
            late: 0,
            left: Vec::new(),
            seconds: 0.0,
            records: Vec::with_capacity(steps as usize),
        },
        step: 0,
        realtime_inbox: Vec::new(),
    };
    let put = |p: &zenoh::pubsub::Publisher<'_>, bytes: Vec<u8>| -> Result<(), Failure> {
        p.put(bytes).wait().map_err(|e| zerr("publishing", e))
    };

    // Start-up handshake.
    let me_nonce = nonce(a.id);
    let mut hello: Vec<Option<u64>> = vec![None; n];
    let mut ready = vec![false; n];
    let deadline = Instant::now() + timeout;
    let say_hello = |ready: bool| {
        let hello = Status::Hello {
            nonce: me_nonce,
            ready,
        };
        put(&status_pub, encode_status(a.id, hello))
    };
    loop {
        let me_ready = hello.iter().all(|h| h.is_some());
        say_hello(me_ready)?;
        let tick = Instant::now() + Duration::from_millis(50);
        while let Some(ev) = net.next_until(tick) {
            if let Some((j, Status::Hello { nonce, ready: r })) = net.handle(ev, &agent)? {
                if j == a.id && nonce != me_nonce {
                    // Make sure the other process sees this one too, then stop.
                    for _ in 0..4 {
                        say_hello(false)?;
                        std::thread::sleep(Duration::from_millis(50));
                    }
                    return Err(Failure {
                        status: None,
                        code: 2,
                        message: format!(
                            "two agents run with --id {}: another process on this network uses \
                             the same id",
                            a.id + 1
                        ),
                    });
                }
                if let Some(h) = hello[j] {
                    if h != nonce {
                        return Err(Failure {
                            status: None,
                            code: 2,
                            message: format!("two agents claim id {} on this network", j + 1),
                        });
                    }
                }
                hello[j] = Some(nonce);
                ready[j] |= r;
            }
        }
        if ready.iter().enumerate().all(|(j, r)| *r || j == a.id) && me_ready {
            // Tell the others once more that this agent is ready, then start.
            say_hello(true)?;
            break;
        }
        if Instant::now() > deadline {
            let missing: Vec<String> = (0..n)
                .filter(|&j| hello[j].is_none() || (!ready[j] && j != a.id))
                .map(|j| (j + 1).to_string())
                .collect();
            return Err(fail(format!(
                "agent {}: agents {} not reachable after {:.0} s (listen {:?}, connect {:?}): \
                 check the endpoints and that every agent was started",
                a.id + 1,
                missing.join(", "),
                a.timeout,
                ep.listen,
                ep.connect
            )));
        }
    }

    let started = Instant::now();
    let mut delayed: BTreeMap<u64, Vec<Message>> = BTreeMap::new();
    for k in 0..steps {
        net.step = k;
        match a.mode {
            Mode::Lockstep => {
                let due = delayed.remove(&k).unwrap_or_default();
                net.report.received += due.len() as u64;
                let mut msg = agent.begin_step(k, &due);
                let mut round = 0u32;
                loop {
                    let sent = msg.is_some();
                    if let Some(m) = msg.take() {
                        put(&kappa_pub, m.encode())?;
                    }
                    put(
                        &status_pub,
                        encode_status(
                            a.id,
                            Status::Round {
                                step: k,
                                round,
                                sent,
                            },
                        ),
                    )?;
                    let any = net.barrier(k, round, &sources, timeout, &agent)?;
                    if !any {
                        break;
                    }
                    let mut inbox = Vec::new();
                    let mut arrived = net.kappas.remove(&(k, round)).unwrap_or_default();
                    arrived.sort_by_key(|m| m.sender);
                    for m in arrived {
                        if faults.dropped(m.sender, a.id, k, round) {
                            net.report.fault_dropped += 1;
                        } else if faults.delay > 0 {
                            delayed.entry(k + faults.delay as u64).or_default().push(m);
                        } else {
                            inbox.push(m);
                        }
                    }
                    net.report.received += inbox.len() as u64;
                    msg = agent.deliver(&inbox);
                    round += 1;
                }
                net.statuses.retain(|key, _| key.0 > k);
            }
            Mode::Realtime => {
                let at = started + Duration::from_secs_f64(k as f64 * sc.model.ts);
                while let Some(ev) = net.next_until(at) {
                    net.handle(ev, &agent)?;
                }
                for m in std::mem::take(&mut net.realtime_inbox) {
                    if faults.dropped(m.sender, a.id, m.step, m.round) {
                        net.report.fault_dropped += 1;
                        continue;
                    }
                    let due_at = m.step + faults.delay.max(1) as u64;
                    delayed.entry(due_at.max(k)).or_default().push(m);
                }
                let mut due = delayed.remove(&k).unwrap_or_default();
                // Anything still queued for earlier steps is applied now.
                while let Some((&s, _)) = delayed.first_key_value() {
                    if s > k {
                        break;
                    }
                    due.extend(delayed.pop_first().unwrap().1);
                }
                for m in &due {
                    if k > m.step + faults.delay.max(1) as u64 {
                        net.report.late += 1;
                    }
                }
                due.sort_by_key(|m| (m.step, m.round, m.sender));
                net.report.received += due.len() as u64;
                if let Some(m) = agent.begin_step(k, &due) {
                    put(&kappa_pub, m.encode())?;
                }
                agent.deliver(&[]);
            }
        }
        let rec = agent.end_step()?;
        net.report.records.push(rec);
    }
    net.report.events = agent.events();
    net.report.seconds = started.elapsed().as_secs_f64();
    // Say goodbye and wait (bounded) for the others, so that nobody mistakes a
    // finished agent for a dead one and every last message is delivered.
    put(&status_pub, encode_status(a.id, Status::Done))?;
    net.done[a.id] = true;
    let deadline = Instant::now() + timeout.min(Duration::from_secs(10));
    while !net.done.iter().all(|d| *d) && Instant::now() < deadline {
        match net.next_until(deadline) {
            Some(ev) => {
                if let Err(e) = net.handle(ev, &agent) {
                    // Lockstep: a peer leaving after its last step is not a failure.
                    if a.mode == Mode::Lockstep && !e.message.contains("left") {
                        return Err(e);
                    }
                }
            }
            None => break,
        }
    }
    drop((subs, status_sub, alive_sub, kappa_pub, status_pub));
    let _ = session.close().wait();
    Ok(net.report)
}

/// The agent's view of the network: what arrived, who is alive.
struct Net {
    id: usize,
    n: usize,
    rx: mpsc::Receiver<Event>,
    alive: Vec<bool>,
    was_alive: Vec<bool>,
    /// (step, round) → per agent: None (not yet) or Some(sent).
    statuses: HashMap<(u64, u32), Vec<Option<bool>>>,
    /// (step, round) → checked messages from neighbours.
    kappas: HashMap<(u64, u32), Vec<Message>>,
    done: Vec<bool>,
    report: AgentReport,
    step: u64,
    realtime_inbox: Vec<Message>,
}

impl Net {
    fn next_until(&self, t: Instant) -> Option<Event> {
        let now = Instant::now();
        if t <= now {
            return self.rx.try_recv().ok();
        }
        self.rx.recv_timeout(t - now).ok()
    }

    fn reject(&mut self, why: String) {
        self.report.rejected += 1;
        if self.report.rejections.len() < 10 {
            self.report.rejections.push(why);
        }
    }

    /// Files one event; returns a hello for the start-up handshake. An agent
    /// leaving is an error in lockstep and a note in real time.
    fn handle(&mut self, ev: Event, agent: &Agent<'_>) -> Result<Option<(usize, Status)>, Failure> {
        match ev {
            Event::Kappa(b) => match Message::decode(&b).and_then(|m| agent.check(&m).map(|_| m)) {
                Ok(m) => {
                    if self.report.mode == Mode::Realtime {
                        self.realtime_inbox.push(m);
                    } else {
                        self.kappas.entry((m.step, m.round)).or_default().push(m);
                    }
                }
                Err(e) => self.reject(e.to_string()),
            },
            Event::Status(b) => match decode_status(&b) {
                Some((j, _)) if j >= self.n => self.reject(format!("status from agent {}", j + 1)),
                Some((j, s)) => match s {
                    Status::Round { step, round, sent } => {
                        let n = self.n;
                        self.statuses
                            .entry((step, round))
                            .or_insert_with(|| vec![None; n])[j] = Some(sent);
                    }
                    Status::Done => self.done[j] = true,
                    Status::Hello { .. } => return Ok(Some((j, s))),
                },
                None => self.reject("malformed status".into()),
            },
            Event::Alive(j, up) if j < self.n => {
                if up {
                    self.alive[j] = true;
                    self.was_alive[j] = true;
                } else if self.alive[j] {
                    self.alive[j] = false;
                    if !self.done[j] && j != self.id {
                        self.report.left.push((j + 1, self.step));
                        if self.report.mode == Mode::Lockstep {
                            return Err(fail(format!(
                                "agent {}: agent {} left at step {}; a lockstep run cannot \
                                 continue without it",
                                self.id + 1,
                                j + 1,
                                self.step
                            )));
                        }
                    }
                }
            }
            Event::Alive(..) => {}
        }
        Ok(None)
    }

    /// Waits until every agent's status of `(k, round)` and the messages of
    /// the neighbours that sent have arrived; returns whether anybody sent.
    fn barrier(
        &mut self,
        k: u64,
        round: u32,
        sources: &[usize],
        timeout: Duration,
        agent: &Agent<'_>,
    ) -> Result<bool, Failure> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(st) = self.statuses.get(&(k, round)) {
                if st.iter().all(|s| s.is_some()) {
                    let have = self.kappas.get(&(k, round));
                    let complete = sources.iter().all(|&j| {
                        st[j] != Some(true) || have.is_some_and(|v| v.iter().any(|m| m.sender == j))
                    });
                    if complete {
                        return Ok(st.contains(&Some(true)));
                    }
                }
            }
            match self.next_until(deadline) {
                Some(ev) => {
                    self.handle(ev, agent)?;
                }
                None => {
                    let st = self.statuses.get(&(k, round));
                    let missing: Vec<String> = (0..self.n)
                        .filter(|&j| st.is_none_or(|s| s[j].is_none()))
                        .map(|j| (j + 1).to_string())
                        .collect();
                    return Err(fail(format!(
                        "agent {}: no word from agents {} for {:.0} s at step {k}, round \
                         {round}: stopped (lockstep)",
                        self.id + 1,
                        if missing.is_empty() {
                            "(messages)".to_string()
                        } else {
                            missing.join(", ")
                        },
                        timeout.as_secs_f64()
                    )));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_round_trip_and_garbage_is_refused() {
        for s in [
            Status::Hello {
                nonce: 0xdead_beef,
                ready: true,
            },
            Status::Hello {
                nonce: 1,
                ready: false,
            },
            Status::Round {
                step: 99,
                round: 2,
                sent: true,
            },
            Status::Done,
        ] {
            assert_eq!(decode_status(&encode_status(7, s)), Some((7, s)));
        }
        assert_eq!(decode_status(b"ETFS"), None);
        let mut b = encode_status(1, Status::Done);
        b[4] = 9;
        assert_eq!(decode_status(&b), None);
        let mut b = encode_status(1, Status::Done);
        b[5] = 77;
        assert_eq!(decode_status(&b), None);
    }
}
