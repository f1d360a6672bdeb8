//! Agents as processes over Zenoh (`etfc agent`, `etfc launch`, `etfc router`).
//!
//! Every agent is one process running [`etfc::agent::Agent`] with only local
//! information; its trigger messages `κ` travel over Zenoh on the key
//! `etfc/<run>/k/<id>` (ids 0-based), to which only its neighbors subscribe.
//! Every frame is in the format of [`crate::protocol`]: signed (HMAC-SHA256
//! with the run's key, or a public key in an unauthenticated run), bound to
//! the run and to the key it arrives on.
//!
//! **Lockstep** (default): an O(N) barrier. After each trigger round every
//! agent that could send in it sends a status (step, round, sent or not) to
//! the coordinator (agent 0, key `s/<id>`; under `etfc launch` the launcher's
//! router, `crate::launch`'s coordinator, with `--external-coordinator`),
//! which publishes the round's outcome — the set of agents that sent — on `c`
//! (the launcher's: on `c/<id>` to the agents the round concerns, the step's
//! end on `c`; an agent takes the next outcome that reaches it). In round 0 every agent
//! reports; in a later round only those that have not sent in this step and
//! heard a source send in the last round (no other can fire, so the
//! coordinator knows their answer). An agent then waits for the κ of each neighbor in
//! that set and runs the next round; rounds end when nobody sent, so the
//! fixpoint trigger runs exactly as in the simulator, and the run equals
//! `etfc simulate` bit for bit. The statuses carry no plant state.
//!
//! **Real time**: every agent ticks at `Ts` from a common start instant the
//! coordinator announces, applies whatever messages have arrived (late ones
//! counted), and never waits; the trigger is tested once per step.
//!
//! Start-up: subscribers first, then a liveliness token and a hello (with a
//! random nonce) every 50 ms (every 50·⌈N/16⌉ ms for N > 16) on `h/<id>`. An agent is ready when it has heard
//! the hello of every agent it receives from and of the coordinator (so their
//! sessions route to its subscriptions); the coordinator says go when every
//! agent is ready. Two processes with the same id hear each other's nonce on
//! their own key and stop with an error.
//!
//! Size: over 1500 lines: one agent process, from its arguments to its report, with the network
//! state (`Net`) its steps share; the wire format is in `protocol`, the errors in `net_error`,
//! the launcher in `launch`. `run_agent` is a list of named steps.

use crate::commands::Failure;
use crate::net_error::{NetError, NetFault};
use crate::protocol::{self, Auth, Channel, Frame, Kind, Reject};
use etfc::agent::{Agent, Message, StepRecord};
use etfc::estimator::EstimatorKind;
use etfc::faults::Faults;
use etfc::gains::Gains;
use etfc::scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::Ordering as AtomicOrdering;
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// Version of the agent report.
const REPORT_VERSION: u8 = 2;
/// Real time: how many steps after its due step a message is still applied
/// (counted late); older ones are refused as outside the window.
pub const LATE_WINDOW: u64 = 50;
/// Frames queued between Zenoh's callbacks and the agent; when full, the
/// callbacks wait (back-pressure), so a flood cannot grow the queue.
const QUEUE: usize = 1024;
/// The environment variable that carries the run key to `launch`'s children.
pub const KEY_ENV: &str = "ETFC_RUN_KEY";

/// How the agents keep time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// A step barrier: all agents advance step k together (equals `simulate`).
    Lockstep,
    /// Every agent ticks at Ts from a common start instant; nothing waits.
    Realtime,
}

/// Network and security options of `etfc agent` (and `etfc router`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct NetArgs {
    /// The run key (at least 16 bytes; e.g. `openssl rand -hex 32 > run.key`):
    /// every frame is signed and checked with it. Without it (and without
    /// ETFC_RUN_KEY) the run is unauthenticated.
    #[arg(long)]
    pub key_file: Option<PathBuf>,
    /// A Zenoh configuration file (Zenoh's JSON5: TLS, authentication, access
    /// control); default: $ZENOH_CONFIG, else peer mode with explicit endpoints.
    /// --listen / --connect / --client override its endpoints and mode.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh client mode: connect through the router(s) given by --connect.
    #[arg(long)]
    pub client: bool,
    /// Allow listening on an address outside loopback (127.0.0.0/8, ::1).
    #[arg(long)]
    pub allow_remote: bool,
    /// The lockstep coordinator is not agent 1 but another session (set by
    /// `etfc launch`, whose router coordinates): agent 1 reports its status
    /// and waits for the outcome like every other agent.
    #[arg(long, hide = true)]
    pub external_coordinator: bool,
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
    /// Key, Zenoh configuration, client mode, remote listening.
    pub net: NetArgs,
    /// ROS 2 topics (`--ros2`).
    pub ros2: crate::ros2::Ros2Args,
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
    /// Whether the run was authenticated (frames signed with a secret key).
    pub authenticated: bool,
    /// Messages sent.
    pub events: u64,
    /// Messages received and applied.
    pub received: u64,
    /// Frames refused (any reason).
    pub rejected: u64,
    /// Refused frames by class (malformed, version, auth, run, sender, content,
    /// bound, window, duplicate).
    pub rejected_by: BTreeMap<String, u64>,
    /// The first few reasons for rejections.
    pub rejections: Vec<String>,
    /// Messages lost by the seeded fault model.
    pub fault_dropped: u64,
    /// Real time: messages applied later than the step they were due.
    pub late: u64,
    /// Messages that arrived after this agent's last step (not applied).
    pub after_end: u64,
    /// Real time: how far this agent's first tick was from the common start
    /// instant, seconds (0 in lockstep).
    pub start_skew: f64,
    /// Real time: agents (1-based) that left before the end, with the step.
    pub left: Vec<(usize, u64)>,
    /// Wall time of the steps, seconds.
    pub seconds: f64,
    /// What the agent recorded, one entry per step.
    pub records: Vec<StepRecord>,
}

fn fail(message: impl Into<String>) -> Failure {
    Failure::failed(message)
}

fn input(message: impl Into<String>) -> Failure {
    Failure::input(message)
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
    Err(Failure::input(format!(
        "{option} {}: expected a TCP endpoint tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447",
        etfc::text::escape(ep)
    )))
}

/// How long [`reachable`] waits for a named router to accept a connection.
pub const REACH_SECONDS: u64 = 2;

/// Whether the TCP endpoint `ep` (checked by [`check_endpoint`]) that the user
/// named with `option` accepts a connection within [`REACH_SECONDS`]: a router
/// that is not running, or a wrong address, is input the user must change
/// (exit 2, naming the option, the address and `hint`), found before Zenoh
/// would retry it until a timeout.
pub fn reachable(option: &str, ep: &str, hint: &str) -> Result<(), Failure> {
    use std::net::ToSocketAddrs;
    let named = |why: String| {
        Failure::input(format!(
            "{option} {}: {why}; {hint}",
            etfc::text::escape(ep)
        ))
    };
    let addr = ep.strip_prefix("tcp/").unwrap_or(ep);
    let addrs = addr
        .to_socket_addrs()
        .map_err(|e| named(format!("cannot resolve it ({e})")))?;
    let mut last = "it resolves to no address".to_string();
    for a in addrs {
        match std::net::TcpStream::connect_timeout(&a, Duration::from_secs(REACH_SECONDS)) {
            Ok(_) => return Ok(()),
            Err(e) => last = format!("no router answers at {a} within {REACH_SECONDS} s ({e})"),
        }
    }
    Err(named(last))
}

/// Whether an endpoint's address is on loopback (`tcp/127.x.y.z:p`,
/// `tcp/[::1]:p`, `tcp/localhost:p`, any protocol).
pub fn is_loopback(endpoint: &str) -> bool {
    let addr = endpoint.split('#').next().unwrap_or("");
    let addr = addr.split_once('/').map(|(_, a)| a).unwrap_or(addr);
    let host = match addr.rsplit_once(':') {
        Some((h, _)) => h,
        None => addr,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.eq_ignore_ascii_case("localhost") {
        return true;
    }
    host.parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.is_loopback())
}

fn strings_in(v: &serde_json::Value, out: &mut Vec<String>) {
    match v {
        serde_json::Value::String(s) => out.push(s.clone()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| strings_in(x, out)),
        serde_json::Value::Object(o) => o.values().for_each(|x| strings_in(x, out)),
        _ => {}
    }
}

/// The Zenoh configuration of an agent or router: `--zenoh-config FILE`, else
/// `$ZENOH_CONFIG`, else peer mode without multicast scouting; then the
/// command line's mode and endpoints. Refuses listening outside loopback
/// without `allow_remote`.
pub fn config(
    mode: &str,
    listen: Option<&str>,
    connect: &[String],
    net: &NetArgs,
    timeout: f64,
) -> Result<zenoh::Config, Failure> {
    let from_env = std::env::var_os("ZENOH_CONFIG").map(PathBuf::from);
    let file = net.zenoh_config.clone().or(from_env);
    let mut c = match &file {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| {
            input(format!(
                "zenoh configuration {}: {e} (a Zenoh JSON5 configuration file is expected)",
                p.display()
            ))
        })?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| {
            input(format!(
                "zenoh configuration {k} = {}: {}",
                etfc::text::escape(&v),
                clean_zenoh_error(&e.to_string())
            ))
        })
    };
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
    if file.is_none() || net.client || mode != "peer" {
        set(&mut c, "mode", format!("\"{mode}\""))?;
    }
    if file.is_none() {
        set(&mut c, "scouting/multicast/enabled", "false".into())?;
        // Connect in the background and retry (an agent may start before the
        // ones it connects to listen); the start-up handshake bounds the wait.
        set(&mut c, "connect/timeout_ms", "-1".into())?;
        set(&mut c, "connect/exit_on_failure", "false".into())?;
        if mode == "client" {
            // A client needs its router now: fail after --timeout, not never.
            set(
                &mut c,
                "connect/timeout_ms",
                format!("{}", (timeout * 1000.0).ceil() as i64),
            )?;
            set(&mut c, "connect/exit_on_failure", "true".into())?;
        }
    }
    if let Some(l) = listen {
        set(&mut c, "listen/endpoints", json(&[l.to_string()]))?;
    } else if file.is_none() {
        set(&mut c, "listen/endpoints", "[]".into())?;
    }
    if !connect.is_empty() || file.is_none() {
        set(&mut c, "connect/endpoints", json(connect))?;
    }
    if !net.allow_remote {
        let mut eps = Vec::new();
        if let Ok(v) = c.get_json("listen/endpoints") {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&v) {
                strings_in(&v, &mut eps);
            }
        }
        if let Some(e) = eps.iter().find(|e| !is_loopback(e)) {
            return Err(input(format!(
                "listen endpoint {e} is outside loopback{}: pass --allow-remote to accept \
                 connections from other machines (and use a run key)",
                file.as_ref()
                    .map(|p| format!(" (from {})", p.display()))
                    .unwrap_or_default()
            )));
        }
    }
    Ok(c)
}

/// The run's key: `--key-file`, else `$ETFC_RUN_KEY`, else none (unauthenticated).
pub fn auth(run: &str, net: &NetArgs) -> Result<Auth, Failure> {
    if let Some(p) = &net.key_file {
        let k = protocol::read_key_file(p).map_err(input)?;
        return Ok(Auth::from_secret(run, &k));
    }
    match std::env::var(KEY_ENV) {
        Ok(k) if k.trim().len() >= 16 => Ok(Auth::from_secret(run, k.trim().as_bytes())),
        Ok(_) => Err(input(format!(
            "{KEY_ENV}: a run key needs at least 16 bytes"
        ))),
        Err(_) => Ok(Auth::unauthenticated(run)),
    }
}

fn nonce() -> u64 {
    let mut b = [0u8; 8];
    if getrandom::getrandom(&mut b).is_err() {
        let t = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        return t ^ (u64::from(std::process::id()) << 32);
    }
    u64::from_le_bytes(b)
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// At most 10 ids, then how many in all.
fn ids_list(ids: &[String]) -> String {
    if ids.len() <= 10 {
        ids.join(", ")
    } else {
        format!("{}, … ({} in all)", ids[..10].join(", "), ids.len())
    }
}

/// Whether agent `a.id` coordinates the run: agent 1 (0-based 0), unless the
/// coordinator is external (`etfc launch`).
fn coordinates(a: &AgentArgs) -> bool {
    a.id == 0 && !a.endpoints.net.external_coordinator
}

fn last_segment_id(key: &str) -> Option<usize> {
    key.rsplit('/').next()?.parse().ok()
}

/// What arrives from the network (pushed by Zenoh's callbacks, already
/// authenticated and bound to the key's agent).
enum Event {
    Frame(Channel, Frame),
    Alive(usize, bool),
}

/// The queue between Zenoh's callbacks and the agent, in arrival order. A κ
/// does not wake the agent unless it is waiting for κ (`wake_on_kappa`):
/// in a lockstep round the κ arrive before the outcome that says whom to wait
/// for, and a real-time agent reads them at its tick, so waking it for each
/// would cost a context switch for nothing. At most `QUEUE` events wait;
/// then the callbacks wait (back-pressure).
#[derive(Default)]
struct Inbox {
    state: Mutex<InboxState>,
    arrived: Condvar,
    room: Condvar,
}

#[derive(Default)]
struct InboxState {
    events: VecDeque<Event>,
    wake_on_kappa: bool,
    /// The agent is waiting for an event; callbacks waiting for room.
    reader_waits: bool,
    writers_wait: usize,
}

impl Inbox {
    fn push(&self, ev: Event) {
        let mut s = self.state.lock().expect("inbox");
        while s.events.len() >= QUEUE {
            self.arrived.notify_one();
            s.writers_wait += 1;
            s = self.room.wait(s).expect("inbox");
            s.writers_wait -= 1;
        }
        let wake = s.wake_on_kappa || !matches!(ev, Event::Frame(Channel::Kappa, _));
        s.events.push_back(ev);
        if wake && s.reader_waits {
            self.arrived.notify_one();
        }
    }

    /// The next event, waiting until `t` at most.
    fn next_until(&self, t: Instant) -> Option<Event> {
        let mut s = self.state.lock().expect("inbox");
        loop {
            if let Some(ev) = s.events.pop_front() {
                if s.writers_wait > 0 {
                    self.room.notify_one();
                }
                return Some(ev);
            }
            let now = Instant::now();
            // Ctrl-C or SIGTERM ends every wait within 0.1 s (the agent's
            // recording is then finished as interrupted, `commands/agent.rs`).
            if t <= now || crate::commands::INTERRUPTED.load(AtomicOrdering::SeqCst) {
                return None;
            }
            s.reader_waits = true;
            let slice = (t - now).min(Duration::from_millis(100));
            s = self.arrived.wait_timeout(s, slice).expect("inbox").0;
            s.reader_waits = false;
        }
    }

    fn wake_on_kappa(&self, on: bool) {
        self.state.lock().expect("inbox").wake_on_kappa = on;
    }
}

/// Refusals counted by the callbacks and by the agent.
#[derive(Default)]
struct Tally {
    rejected: u64,
    by: BTreeMap<String, u64>,
    reasons: Vec<String>,
}

impl Tally {
    fn add(&mut self, r: &Reject) {
        self.rejected += 1;
        *self.by.entry(r.class().to_string()).or_default() += 1;
        if self.reasons.len() < 10 {
            self.reasons.push(r.to_string());
        }
    }
}

/// Runs one agent to the end; returns its report. The steps: check the
/// arguments, open the session, subscribe and declare the publishers
/// ([`Wire`]), the start-up handshake, the steps (lockstep or real time,
/// [`Stepper`]), and the goodbye.
///
/// Size: over 80 lines (88): the agent's life in order, each step a call; what
/// the steps share (session, `Net`, `Wire`, the agent) is local here.
pub fn run_agent(a: &AgentArgs) -> Result<AgentReport, Failure> {
    let sc = &a.scenario;
    let n = sc.graph.n();
    check_agent(a)?;
    let cfg = &sc.sim;
    let mut agent = Agent::new(
        a.id,
        &sc.model,
        &sc.graph,
        &a.gains,
        cfg,
        &sc.design.loop_parameters(),
        a.estimator,
    )?;
    let sources = agent.sources();
    let steps = cfg.steps(sc.model.ts) as u64;
    let auth = check_endpoints(&a.endpoints)?;
    let session = open_session(a)?;
    let inbox = Arc::new(Inbox::default());
    let tally = Arc::new(Mutex::new(Tally::default()));
    let keys = protocol::Keys::new(&a.endpoints.run);
    let shape = (agent.payload_len(), n.div_ceil(64));
    let subs = subscribe(&session, &keys, a, &sources, &inbox, &tally, &auth, shape)?;
    let wire = Wire::declare(&session, &keys, a.id, coordinates(a), auth.clone())?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive(a.id))
        .wait()
        .map_err(|e| zerr("declaring the liveliness token", e))?;
    let mut ros2 = if a.endpoints.ros2.ros2 {
        Some(crate::ros2::PosePublisher::declare(
            &session,
            &a.endpoints.ros2,
            a.id + 1,
        )?)
    } else {
        None
    };
    // `launch --foxglove`: the step's pose for the launcher's live view.
    let tap = crate::live_launch::AgentTap::declare(&session, &a.endpoints.run, a.id, &auth)?;
    let mut net = Net::new(
        a,
        n,
        inbox,
        tally.clone(),
        protocol::payload_bound(sc),
        steps,
    );
    net.report.authenticated = auth.authenticated();

    let start_ns = handshake(a, &mut net, &wire, &agent, &sources)?;
    let started = monotonic(start_ns);
    let mut stepper = Stepper::new(a, sources);
    for k in 0..steps {
        net.step = k;
        net.round = 0;
        match a.mode {
            Mode::Lockstep => stepper.lockstep(k, &mut net, &mut agent, &wire)?,
            Mode::Realtime => stepper.realtime(k, started, &mut net, &mut agent, &wire)?,
        }
        let rec = agent.end_step()?;
        if let Some(t) = &tap {
            t.publish(k, &rec);
        }
        if let Some(r) = ros2.as_mut() {
            // Stamped with the run's start instant plus the simulated time.
            let t = Duration::from_secs_f64(k as f64 * sc.model.ts).as_nanos() as u64;
            r.publish(
                start_ns.saturating_add(t),
                &crate::ros2::Pose::planar(&rec.p, rec.phi),
            )?;
        }
        crate::mcap::record_agent_step(&rec);
        net.report.records.push(rec);
    }
    net.report.events = agent.events();
    net.report.seconds = started.elapsed().as_secs_f64();
    // Messages still queued for later steps arrived but were never applied.
    net.report.after_end += stepper
        .delayed
        .values()
        .map(|v| v.len() as u64)
        .sum::<u64>();
    net.step = steps;
    goodbye(a, &mut net, &wire, &agent)?;
    drop((subs, wire));
    let _ = session.close().wait();
    Ok(net.into_report())
}

/// The agent's id is in the scenario and its estimator has a wire code.
fn check_agent(a: &AgentArgs) -> Result<(), Failure> {
    let n = a.scenario.graph.n();
    if a.id >= n {
        return Err(input(format!(
            "--id {}: the scenario has agents 1..{n}",
            a.id + 1
        )));
    }
    if protocol::estimator_code(a.estimator).is_none() {
        return Err(input(format!(
            "--estimator {}: the wire format has no code for it, so it cannot run over the network",
            a.estimator
        )));
    }
    Ok(())
}

/// The run name, the endpoints and the ROS 2 options; the run's key.
fn check_endpoints(ep: &Endpoints) -> Result<Auth, Failure> {
    if ep.run.is_empty()
        || !ep
            .run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(input(format!(
            "--run {:?}: use letters, digits, - and _ only",
            ep.run
        )));
    }
    if let Some(l) = &ep.listen {
        check_endpoint("--listen", l)?;
    }
    for c in &ep.connect {
        check_endpoint("--connect", c)?;
    }
    ep.ros2.validate()?;
    auth(&ep.run, &ep.net)
}

/// The agent's Zenoh session (peer, or client of a router).
fn open_session(a: &AgentArgs) -> Result<zenoh::Session, Failure> {
    let ep = &a.endpoints;
    let zmode = if ep.net.client { "client" } else { "peer" };
    if ep.net.client && ep.connect.is_empty() && ep.net.zenoh_config.is_none() {
        return Err(input(
            "--client needs --connect tcp/ROUTER:PORT (a Zenoh router)",
        ));
    }
    if ep.net.client && !ep.net.external_coordinator {
        // A client needs its router now (a peer may start before the peers it
        // connects to; under `launch`, `--external-coordinator`, the router is
        // the launcher's own, open before its agents start).
        for c in &ep.connect {
            reachable(
                "--connect",
                c,
                "start the router first (`etfc router --listen ...`) or give its address",
            )?;
        }
    }
    let zc = config(zmode, ep.listen.as_deref(), &ep.connect, &ep.net, a.timeout)?;
    zenoh::open(zc).wait().map_err(|e| {
        fail(format!(
            "agent {}: zenoh: opening the session (listen {:?}, connect {:?}): {e}{}",
            a.id + 1,
            ep.listen,
            ep.connect,
            if ep.net.client {
                ": is the router running and reachable?"
            } else {
                ""
            }
        ))
    })
}

/// The subscribers, declared before anything is published: κ of the
/// sources; the coordinator hears every hello and status, the others the
/// hellos of their sources, of the coordinator and of their own id (to find
/// a duplicate), and the coordinator's key; and everyone's liveliness. Each
/// callback authenticates the frame, binds its sender to the key, checks
/// kind and size (`shape`: κ length, outcome words), and only then queues it.
#[allow(clippy::too_many_arguments)]
fn subscribe(
    session: &zenoh::Session,
    keys: &protocol::Keys,
    a: &AgentArgs,
    sources: &[usize],
    inbox: &Arc<Inbox>,
    tally: &Arc<Mutex<Tally>>,
    auth: &Auth,
    shape: (usize, usize),
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>, Failure> {
    let n = a.scenario.graph.n();
    let (kappa_len, bitmap) = shape;
    let subscribe = |key: String, ch: Channel, key_id: Option<usize>| {
        let tx = inbox.clone();
        let tally = tally.clone();
        let auth = auth.clone();
        session
            .declare_subscriber(key)
            .callback(move |s| {
                let id = match key_id {
                    Some(j) => j,
                    None => match last_segment_id(s.key_expr().as_str()) {
                        Some(j) if j < n => j,
                        _ => return,
                    },
                };
                let bytes = s.payload().to_bytes();
                let r = auth
                    .open(&bytes, id)
                    .and_then(|f| protocol::admissible(ch, &f, kappa_len, bitmap).map(|_| f));
                match r {
                    Ok(f) => {
                        tx.push(Event::Frame(ch, f));
                    }
                    Err(e) => tally.lock().expect("tally").add(&e),
                }
            })
            .wait()
            .map_err(|e| zerr("subscribing", e))
    };
    let mut subs = Vec::new();
    for &j in sources {
        subs.push(subscribe(
            keys.of(Channel::Kappa, j),
            Channel::Kappa,
            Some(j),
        )?);
    }
    if coordinates(a) {
        subs.push(subscribe(keys.all(Channel::Hello), Channel::Hello, None)?);
        subs.push(subscribe(keys.all(Channel::Status), Channel::Status, None)?);
    } else {
        for j in hellos_heard(a, sources) {
            subs.push(subscribe(
                keys.of(Channel::Hello, j),
                Channel::Hello,
                Some(j),
            )?);
        }
        subs.push(subscribe(
            keys.of(Channel::Coordinator, 0),
            Channel::Coordinator,
            Some(0),
        )?);
        // The outcomes the launcher's coordinator sends to this agent alone.
        subs.push(subscribe(
            keys.coordinator_to(a.id),
            Channel::Coordinator,
            Some(0),
        )?);
    }
    subs.push(subscribe_alive(session, keys, inbox)?);
    Ok(subs)
}

/// Whose hellos an agent that does not coordinate hears: its sources', the
/// coordinator's (agent 1, unless external) and its own id's (a duplicate).
fn hellos_heard(a: &AgentArgs, sources: &[usize]) -> Vec<usize> {
    let mut heard: Vec<usize> = sources.to_vec();
    if !a.endpoints.net.external_coordinator {
        heard.push(0);
    }
    heard.push(a.id);
    heard.sort_unstable();
    heard.dedup();
    heard
}

/// Every agent's liveliness, with the tokens already declared (history).
fn subscribe_alive(
    session: &zenoh::Session,
    keys: &protocol::Keys,
    inbox: &Arc<Inbox>,
) -> Result<zenoh::pubsub::Subscriber<()>, Failure> {
    let txl = inbox.clone();
    session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            if let Some(j) = last_segment_id(s.key_expr().as_str()) {
                txl.push(Event::Alive(j, s.kind() == SampleKind::Put));
            }
        })
        .wait()
        .map_err(|e| zerr("subscribing to liveliness", e))
}

/// This agent's end of the wire: its publishers and the run's key.
struct Wire<'a> {
    id: usize,
    auth: Auth,
    kappa: zenoh::pubsub::Publisher<'a>,
    hello: zenoh::pubsub::Publisher<'a>,
    status: zenoh::pubsub::Publisher<'a>,
    /// The coordinator's (agent 0's) key `c`.
    coord: Option<zenoh::pubsub::Publisher<'a>>,
}

impl<'a> Wire<'a> {
    fn declare(
        session: &'a zenoh::Session,
        keys: &protocol::Keys,
        id: usize,
        coordinator: bool,
        auth: Auth,
    ) -> Result<Wire<'a>, Failure> {
        let publisher = |key: String| {
            session
                .declare_publisher(key)
                .congestion_control(CongestionControl::Block)
                // Not batched: every frame of a round is on the critical path.
                .express(true)
                .wait()
                .map_err(|e| zerr("declaring the publisher", e))
        };
        Ok(Wire {
            id,
            auth,
            kappa: publisher(keys.of(Channel::Kappa, id))?,
            hello: publisher(keys.of(Channel::Hello, id))?,
            status: publisher(keys.of(Channel::Status, id))?,
            coord: if coordinator {
                Some(publisher(keys.of(Channel::Coordinator, 0))?)
            } else {
                None
            },
        })
    }

    fn put(&self, p: &zenoh::pubsub::Publisher<'_>, f: Frame) -> Result<(), Failure> {
        p.put(self.auth.seal(&f))
            .wait()
            .map_err(|e| zerr("publishing", e))
    }

    fn kappa(&self, m: &Message) -> Result<(), Failure> {
        let frame = protocol::kappa_frame(m).ok_or_else(|| {
            Failure::input(format!(
                "--estimator: `{}` has no code in the wire format and cannot run over the network",
                m.estimator
            ))
        })?;
        self.put(&self.kappa, frame)
    }

    fn hello(&self, ready: bool, nonce: u64) -> Result<(), Failure> {
        self.put(&self.hello, Frame::hello(self.id, ready, nonce))
    }

    fn status(&self, step: u64, round: u32, sent: bool) -> Result<(), Failure> {
        self.put(&self.status, Frame::status(self.id, step, round, sent))
    }

    /// On the coordinator's key (agent 0 only).
    fn coordinator(&self, f: Frame) -> Result<(), Failure> {
        self.put(self.coord.as_ref().expect("coordinator"), f)
    }

    /// An agent's done, on its status key.
    fn done(&self, steps: u64) -> Result<(), Failure> {
        self.put(&self.status, Frame::done(self.id, steps))
    }
}

/// The start-up handshake: hellos until everyone this agent receives from
/// (and the coordinator) is heard, then the coordinator's go. Returns the
/// common start instant (ns since the epoch).
fn handshake(
    a: &AgentArgs,
    net: &mut Net,
    wire: &Wire<'_>,
    agent: &Agent<'_>,
    sources: &[usize],
) -> Result<u64, Failure> {
    let n = net.n;
    let coordinator = coordinates(a);
    let me_nonce = nonce();
    let mut hello: Vec<Option<u64>> = vec![None; n];
    let mut ready = vec![false; n];
    hello[a.id] = Some(me_nonce);
    let deadline = Instant::now() + Duration::from_secs_f64(a.timeout);
    let mut heard_from: Vec<usize> = sources.to_vec();
    if !coordinator && !a.endpoints.net.external_coordinator {
        heard_from.push(0);
    }
    // Every 50 ms for up to 16 agents, slower for more: the coordinator
    // hears every hello, and 256 agents at 20 Hz flooded the router.
    let hello_every = Duration::from_millis(50 * n.div_ceil(16).max(1) as u64);
    loop {
        let me_ready = heard_from.iter().all(|&j| hello[j].is_some());
        ready[a.id] = me_ready;
        wire.hello(me_ready, me_nonce)?;
        let tick = Instant::now() + hello_every;
        while let Some(ev) = net.next_until(tick) {
            if let Some((j, nonce, r)) = net.handle(ev, agent)? {
                if j == a.id {
                    if nonce != me_nonce {
                        // Make sure the other process sees this one too, then stop.
                        for _ in 0..4 {
                            wire.hello(false, me_nonce)?;
                            std::thread::sleep(Duration::from_millis(50));
                        }
                        return Err(NetError::DuplicateId { id: a.id + 1 }.into());
                    }
                    continue;
                }
                if hello[j].is_some_and(|h| h != nonce) {
                    // A restarted or duplicated agent j: it stops itself
                    // (it hears the other nonce); keep the first one seen.
                    continue;
                }
                hello[j] = Some(nonce);
                ready[j] |= r;
            }
        }
        if coordinator && me_ready && ready.iter().all(|r| *r) {
            let at = unix_ns().saturating_add(if a.mode == Mode::Realtime {
                // Time for the go to reach everyone before the first tick.
                200_000_000
            } else {
                0
            });
            wire.coordinator(Frame::go(a.id, at))?;
            return Ok(at);
        }
        if let Some(at) = net.go {
            return Ok(at);
        }
        // Ctrl-C ends the start-up too (`next_until` no longer waits).
        if Instant::now() > deadline || crate::commands::INTERRUPTED.load(AtomicOrdering::SeqCst) {
            let missing: Vec<String> = (0..n)
                .filter(|&j| {
                    if coordinator {
                        !ready[j]
                    } else {
                        heard_from.contains(&j) && hello[j].is_none()
                    }
                })
                .map(|j| (j + 1).to_string())
                .collect();
            return Err(unreachable(a, &ids_list(&missing)));
        }
    }
}

/// The start-up timed out: who was not heard.
fn unreachable(a: &AgentArgs, missing: &str) -> Failure {
    let ep = &a.endpoints;
    fail(format!(
        "agent {}: {} not reachable after {:.0} s (listen {:?}, connect {:?}): check the \
         endpoints, the run key and that every agent was started",
        a.id + 1,
        if missing.is_empty() {
            format!(
                "the coordinator ({}) never started the run: another agent was",
                if ep.net.external_coordinator {
                    "the launcher"
                } else {
                    "agent 1"
                }
            )
        } else {
            format!("agents {missing} were")
        },
        a.timeout,
        ep.listen,
        ep.connect
    ))
    .with_net(NetFault::Unreachable)
}

/// The common start instant `start_ns` (ns since the epoch) on this
/// machine's monotonic clock.
fn monotonic(start_ns: u64) -> Instant {
    let now_ns = unix_ns();
    if start_ns > now_ns {
        Instant::now() + Duration::from_nanos(start_ns - now_ns)
    } else {
        Instant::now()
            .checked_sub(Duration::from_nanos(now_ns - start_ns))
            .unwrap_or_else(Instant::now)
    }
}

/// The steps of a run, and what they keep from one step to the next.
struct Stepper {
    id: usize,
    n: usize,
    coordinator: bool,
    sources: Vec<usize>,
    faults: Faults,
    timeout: Duration,
    ts: f64,
    /// Messages held back by `faults.delay`, by the step they are due.
    delayed: BTreeMap<u64, Vec<Message>>,
    /// Coordinator, lockstep: every agent's sources, who is expected to
    /// report in the current round, who has sent in the current step.
    all_sources: Vec<Vec<usize>>,
    expected: Vec<bool>,
    sent_by: Vec<bool>,
}

impl Stepper {
    fn new(a: &AgentArgs, sources: Vec<usize>) -> Stepper {
        let sc = &a.scenario;
        let n = sc.graph.n();
        let coordinator = coordinates(a);
        Stepper {
            id: a.id,
            n,
            coordinator,
            sources,
            faults: sc.sim.faults,
            timeout: Duration::from_secs_f64(a.timeout),
            ts: sc.model.ts,
            delayed: BTreeMap::new(),
            all_sources: if coordinator && a.mode == Mode::Lockstep {
                (0..n)
                    .map(|i| Agent::sources_of(&sc.graph, a.estimator, i))
                    .collect()
            } else {
                Vec::new()
            },
            expected: vec![true; n],
            sent_by: vec![false; n],
        }
    }

    /// Lockstep step `k`: trigger rounds until a round in which nobody sent.
    /// Round 0: every agent may send. Later rounds: only an agent that has
    /// not sent in this step and one of whose sources sent in the last round
    /// (`Agent::deliver` cannot fire otherwise); only those report a status.
    fn lockstep(
        &mut self,
        k: u64,
        net: &mut Net,
        agent: &mut Agent<'_>,
        wire: &Wire<'_>,
    ) -> Result<(), Failure> {
        let due = self.delayed.remove(&k).unwrap_or_default();
        net.report.received += due.len() as u64;
        let mut msg = agent.begin_step(k, &due);
        let mut round = 0u32;
        let mut candidate = true;
        let mut sent_in_step = false;
        if self.coordinator {
            self.expected.fill(true);
            self.sent_by.fill(false);
        }
        loop {
            net.round = round;
            let sent = msg.is_some();
            if sent && !candidate {
                return Err(fail(format!(
                    "agent {}: internal error: it fired in step {k}, round {round} \
                     without a message from a source",
                    self.id + 1
                )));
            }
            sent_in_step |= sent;
            if let Some(m) = msg.take() {
                wire.kappa(&m)?;
            }
            // The next outcome this agent gets: of this round, or of a later
            // one when nothing concerned it in between (the launcher's
            // coordinator sends a round's outcome only to its senders and their
            // receivers; for any other agent that round is a no-op).
            let (round_now, senders) = self.outcome(k, round, sent, candidate, net, agent, wire)?;
            round = round_now;
            net.round = round;
            if senders.iter().all(|w| *w == 0) {
                return Ok(());
            }
            let bit = |j: usize| senders[j / 64] >> (j % 64) & 1 == 1;
            candidate = !sent_in_step && self.sources.iter().any(|&j| bit(j));
            if self.coordinator {
                for (j, s) in self.sent_by.iter_mut().enumerate() {
                    *s |= bit(j);
                }
                for (i, e) in self.expected.iter_mut().enumerate() {
                    *e = !self.sent_by[i] && self.all_sources[i].iter().any(|&j| bit(j));
                }
            }
            let arrived =
                net.await_kappas(k, round, &senders, &self.sources, self.timeout, agent)?;
            let inbox = self.inbox(k, round, arrived, net);
            net.report.received += inbox.len() as u64;
            msg = agent.deliver(&inbox);
            round = round
                .checked_add(1)
                .filter(|r| *r as usize <= self.n)
                .ok_or_else(|| NetError::TooManyRounds {
                    agent: self.id + 1,
                    rounds: self.n,
                    step: k,
                })?;
        }
    }

    /// The outcome of round `(k, round)` (or of the first later round whose
    /// outcome reaches this agent), with the bitmap of who sent: the
    /// coordinator collects the statuses and publishes it; another agent
    /// reports its status (if it is a candidate) and waits for it.
    #[allow(clippy::too_many_arguments)]
    fn outcome(
        &self,
        k: u64,
        round: u32,
        sent: bool,
        candidate: bool,
        net: &mut Net,
        agent: &Agent<'_>,
        wire: &Wire<'_>,
    ) -> Result<(u32, Vec<u64>), Failure> {
        if self.coordinator {
            if candidate {
                net.record_status(self.id, k, round, sent);
            }
            let bits = net.collect(k, round, &self.expected, self.timeout, agent)?;
            wire.coordinator(Frame::outcome(self.id, k, round, bits.clone()))?;
            Ok((round, bits))
        } else {
            if candidate {
                wire.status(k, round, sent)?;
            }
            net.await_outcome(k, round, self.timeout, agent)
        }
    }

    /// The round's arrived messages after the faults: dropped (counted),
    /// held back for `faults.delay` steps, or delivered now (returned).
    fn inbox(&mut self, k: u64, round: u32, arrived: Vec<Message>, net: &mut Net) -> Vec<Message> {
        let faults = self.faults;
        let mut inbox = Vec::new();
        for m in arrived {
            if faults.dropped(m.sender, self.id, k, round) {
                net.report.fault_dropped += 1;
            } else if faults.delay > 0 {
                let at = k.saturating_add(faults.delay as u64);
                self.delayed.entry(at).or_default().push(m);
            } else {
                inbox.push(m);
            }
        }
        inbox
    }

    /// Real-time step `k`: wait for its tick, apply what has arrived (late
    /// ones counted), test the trigger once, never wait for others.
    fn realtime(
        &mut self,
        k: u64,
        started: Instant,
        net: &mut Net,
        agent: &mut Agent<'_>,
        wire: &Wire<'_>,
    ) -> Result<(), Failure> {
        let at = started + Duration::from_secs_f64(k as f64 * self.ts);
        if k == 0 {
            let now = Instant::now();
            while let Some(ev) = net.next_until(at) {
                net.handle(ev, agent)?;
            }
            net.report.start_skew = if now > at {
                (now - at).as_secs_f64()
            } else {
                Instant::now().saturating_duration_since(at).as_secs_f64()
            };
        } else {
            while let Some(ev) = net.next_until(at) {
                net.handle(ev, agent)?;
            }
        }
        let faults = self.faults;
        let lag = faults.delay.max(1) as u64;
        for m in std::mem::take(&mut net.realtime_inbox) {
            if faults.dropped(m.sender, self.id, m.step, m.round) {
                net.report.fault_dropped += 1;
                continue;
            }
            let due_at = m.step.saturating_add(lag);
            self.delayed.entry(due_at.max(k)).or_default().push(m);
        }
        let mut due = self.delayed.remove(&k).unwrap_or_default();
        // Anything still queued for earlier steps is applied now.
        while let Some((&s, _)) = self.delayed.first_key_value() {
            if s > k {
                break;
            }
            due.extend(self.delayed.pop_first().map(|e| e.1).unwrap_or_default());
        }
        for m in &due {
            if k > m.step.saturating_add(lag) {
                net.report.late += 1;
            }
        }
        due.sort_by_key(|m| (m.step, m.round, m.sender));
        net.report.received += due.len() as u64;
        if let Some(m) = agent.begin_step(k, &due) {
            wire.kappa(&m)?;
        }
        agent.deliver(&[]);
        Ok(())
    }
}

/// Say goodbye; the coordinator waits (bounded) for everyone's done and
/// tells them to finish, so nobody mistakes a finished agent for a dead
/// one and the last messages are delivered and counted.
fn goodbye(
    a: &AgentArgs,
    net: &mut Net,
    wire: &Wire<'_>,
    agent: &Agent<'_>,
) -> Result<(), Failure> {
    let (n, steps) = (net.n, net.steps);
    let timeout = Duration::from_secs_f64(a.timeout);
    if coordinates(a) {
        net.done[0] = true;
        let deadline = Instant::now() + timeout.min(Duration::from_secs(10));
        while !(0..n).all(|j| net.done[j] || !net.alive[j]) && Instant::now() < deadline {
            match net.next_until(deadline) {
                Some(ev) => {
                    net.finishing(ev, agent, a.mode)?;
                }
                None => break,
            }
        }
        wire.coordinator(Frame::done(a.id, steps))?;
        // Stay until the others have gone (they leave once they hear it).
        let deadline = Instant::now() + Duration::from_secs(2);
        while (1..n).any(|j| net.alive[j]) && Instant::now() < deadline {
            if let Some(ev) = net.next_until(deadline) {
                net.finishing(ev, agent, a.mode)?;
            }
        }
    } else {
        wire.done(steps)?;
        let deadline = Instant::now() + timeout.min(Duration::from_secs(10));
        while !net.finished && net.alive[0] && Instant::now() < deadline {
            match net.next_until(deadline) {
                Some(ev) => {
                    net.finishing(ev, agent, a.mode)?;
                }
                None => break,
            }
        }
    }
    // Drain what is already queued.
    while let Some(ev) = net.next_until(Instant::now()) {
        let _ = net.finishing(ev, agent, a.mode);
    }
    Ok(())
}

/// The agent's view of the network: what arrived, who is alive.
struct Net {
    id: usize,
    n: usize,
    rx: Arc<Inbox>,
    tally: Arc<Mutex<Tally>>,
    alive: Vec<bool>,
    done: Vec<bool>,
    /// Per sender: the (step, round) of the last κ accepted (they only grow).
    last_kappa: Vec<Option<(u64, u32)>>,
    /// (step, round) → checked messages from neighbors (within the window).
    kappas: BTreeMap<(u64, u32), Vec<Message>>,
    /// Coordinator: the statuses of the rounds being collected.
    statuses: protocol::Statuses,
    /// The outcome of the round being waited for.
    /// Outcomes of this step's rounds from the one awaited on: an agent that
    /// does not report in a round can get its outcome while still in the
    /// round before (at most N + 1 per step).
    outcomes: BTreeMap<(u64, u32), Vec<u64>>,
    /// The common start instant (ns since the epoch), once the go arrived.
    go: Option<u64>,
    /// The coordinator said every agent is done.
    finished: bool,
    bound: f64,
    steps: u64,
    delay: u64,
    report: AgentReport,
    step: u64,
    round: u32,
    realtime_inbox: Vec<Message>,
}

impl Net {
    /// Agent `a.id`'s view at the start, with an empty report.
    fn new(
        a: &AgentArgs,
        n: usize,
        rx: Arc<Inbox>,
        tally: Arc<Mutex<Tally>>,
        bound: f64,
        steps: u64,
    ) -> Net {
        Net {
            id: a.id,
            n,
            rx,
            tally,
            alive: vec![false; n],
            done: vec![false; n],
            last_kappa: vec![None; n],
            kappas: BTreeMap::new(),
            statuses: protocol::Statuses::new(n),
            outcomes: BTreeMap::new(),
            go: None,
            finished: false,
            bound,
            steps,
            delay: a.scenario.sim.faults.delay as u64,
            report: AgentReport {
                version: REPORT_VERSION,
                id: a.id + 1,
                estimator: a.estimator,
                mode: a.mode,
                authenticated: false,
                events: 0,
                received: 0,
                rejected: 0,
                rejected_by: BTreeMap::new(),
                rejections: Vec::new(),
                fault_dropped: 0,
                late: 0,
                after_end: 0,
                start_skew: 0.0,
                left: Vec::new(),
                seconds: 0.0,
                records: Vec::with_capacity(usize::try_from(steps).unwrap_or(0)),
            },
            step: 0,
            round: 0,
            realtime_inbox: Vec::new(),
        }
    }

    fn next_until(&self, t: Instant) -> Option<Event> {
        self.rx.next_until(t)
    }

    /// The report, with the refusals the callbacks and the agent counted.
    fn into_report(mut self) -> AgentReport {
        let t = self.tally.lock().expect("tally");
        self.report.rejected = t.rejected;
        self.report.rejected_by = t.by.clone();
        self.report.rejections = t.reasons.clone();
        drop(t);
        self.report
    }

    fn reject(&mut self, r: Reject) {
        self.tally.lock().expect("tally").add(&r);
    }

    /// Whether a κ of (step, round) is acceptable now: lockstep the current
    /// step (this or a later round) or round 0 of the next; real time from
    /// `LATE_WINDOW` steps past due up to the next step.
    fn in_window(&self, step: u64, round: u32) -> bool {
        let k = self.step;
        match self.report.mode {
            Mode::Lockstep => protocol::in_lockstep_window((k, self.round), self.n, step, round),
            Mode::Realtime => {
                round == 0
                    && step <= k.saturating_add(1)
                    && step
                        .saturating_add(self.delay.max(1))
                        .saturating_add(LATE_WINDOW)
                        >= k
            }
        }
    }

    /// A κ frame: checked (content, window, duplicate), then queued for its
    /// round (lockstep) or for the next tick (real time); else counted.
    fn file_kappa(&mut self, f: &Frame, agent: &Agent<'_>) {
        if self.step >= self.steps {
            self.report.after_end += 1;
            return;
        }
        let m = match protocol::kappa_message(f, self.bound).and_then(|m| {
            agent
                .check(&m)
                .map(|_| m)
                .map_err(|e| Reject::Content(e.to_string()))
        }) {
            Ok(m) => m,
            Err(e) => {
                self.reject(e);
                return;
            }
        };
        if !self.in_window(m.step, m.round) {
            self.reject(Reject::Window {
                step: m.step,
                round: m.round,
            });
            return;
        }
        if self.last_kappa[m.sender].is_some_and(|l| l >= (m.step, m.round)) {
            self.reject(Reject::Duplicate {
                sender: m.sender + 1,
                step: m.step,
                round: m.round,
            });
            return;
        }
        self.last_kappa[m.sender] = Some((m.step, m.round));
        if self.report.mode == Mode::Realtime {
            self.realtime_inbox.push(m);
        } else {
            self.kappas.entry((m.step, m.round)).or_default().push(m);
        }
    }

    /// Files one event; returns a hello (sender, nonce, ready) for the
    /// start-up handshake. An agent leaving is an error in lockstep and a
    /// note in real time.
    fn handle(
        &mut self,
        ev: Event,
        agent: &Agent<'_>,
    ) -> Result<Option<(usize, u64, bool)>, Failure> {
        match ev {
            Event::Frame(Channel::Kappa, f) => self.file_kappa(&f, agent),
            Event::Frame(Channel::Hello, f) => {
                return Ok(Some((f.sender, f.words[0], f.flag == 1)));
            }
            Event::Frame(Channel::Status, f) => match f.kind {
                Kind::Done => self.done[f.sender] = true,
                _ => {
                    let at = (self.step, self.round);
                    if !protocol::in_lockstep_window(at, self.n, f.step, f.round) {
                        self.reject(Reject::Window {
                            step: f.step,
                            round: f.round,
                        });
                    } else {
                        self.record_status(f.sender, f.step, f.round, f.flag == 1);
                    }
                }
            },
            Event::Frame(Channel::Coordinator, f) => match f.kind {
                Kind::Go => {
                    if self.go.is_none() {
                        self.go = Some(f.words[0]);
                    }
                }
                Kind::Done => self.finished = true,
                _ => {
                    let at = (self.step, self.round);
                    if protocol::in_current_step(at, self.n, f.step, f.round)
                        && !self.outcomes.contains_key(&(f.step, f.round))
                    {
                        self.outcomes.insert((f.step, f.round), f.words);
                    } else {
                        self.reject(Reject::Window {
                            step: f.step,
                            round: f.round,
                        });
                    }
                }
            },
            Event::Alive(j, up) if j < self.n => {
                if up {
                    self.alive[j] = true;
                } else if self.alive[j] {
                    self.alive[j] = false;
                    // After this agent's last step, every other agent has
                    // finished its steps too (lockstep) or no longer matters
                    // to this one (real time): a departure is not a loss.
                    if !self.done[j] && !self.finished && j != self.id && self.step < self.steps {
                        self.report.left.push((j + 1, self.step));
                        if self.report.mode == Mode::Lockstep && self.step < self.steps {
                            return Err(NetError::PeerLeft {
                                agent: self.id + 1,
                                peer: j + 1,
                                step: self.step,
                            }
                            .into());
                        }
                        self.done[j] = true;
                    }
                }
            }
            Event::Alive(..) => {}
        }
        Ok(None)
    }

    /// After the last step: departures are no longer errors.
    fn finishing(&mut self, ev: Event, agent: &Agent<'_>, mode: Mode) -> Result<(), Failure> {
        match self.handle(ev, agent) {
            Err(e) if mode == Mode::Lockstep && e.net == Some(NetFault::PeerLeft) => Ok(()),
            Err(e) => Err(e),
            Ok(_) => Ok(()),
        }
    }

    /// Coordinator: notes agent `j`'s status of `(k, round)` (once).
    fn record_status(&mut self, j: usize, k: u64, round: u32, sent: bool) {
        if !self.statuses.record(j, k, round, sent) {
            self.reject(Reject::Duplicate {
                sender: j + 1,
                step: k,
                round,
            });
        }
    }

    /// Coordinator: waits for the status of `(k, round)` of every agent in
    /// `expected`; returns the bitmap of the agents that sent. A status of an
    /// agent that was not expected (it cannot have sent) is refused.
    fn collect(
        &mut self,
        k: u64,
        round: u32,
        expected: &[bool],
        timeout: Duration,
        agent: &Agent<'_>,
    ) -> Result<Vec<u64>, Failure> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(o) = self.statuses.complete(k, round, expected) {
                for j in o.strays {
                    self.reject(Reject::Content(format!(
                        "a status of agent {} for step {k}, round {round}, which no source \
                         of it made a candidate",
                        j + 1
                    )));
                }
                return Ok(o.bits);
            }
            match self.next_until(deadline) {
                Some(ev) => {
                    self.handle(ev, agent)?;
                }
                None => {
                    let missing: Vec<String> = (self.statuses.missing(k, round, expected))
                        .iter()
                        .map(|j| (j + 1).to_string())
                        .collect();
                    return Err(NetError::AgentsSilent {
                        agent: self.id + 1,
                        missing: ids_list(&missing),
                        seconds: timeout.as_secs_f64(),
                        step: k,
                        round,
                    }
                    .into());
                }
            }
        }
    }

    /// Waits for the coordinator's next outcome of step `k` from round
    /// `round` on (outcomes arrive in the order of their rounds); returns
    /// its round and bitmap.
    fn await_outcome(
        &mut self,
        k: u64,
        round: u32,
        timeout: Duration,
        agent: &Agent<'_>,
    ) -> Result<(u32, Vec<u64>), Failure> {
        let deadline = Instant::now() + timeout;
        loop {
            let first = self.outcomes.range((k, round)..=(k, u32::MAX)).next();
            if let Some(&key) = first.map(|(key, _)| key) {
                let o = self.outcomes.remove(&key).unwrap_or_default();
                self.outcomes.retain(|k2, _| *k2 > key);
                return Ok((key.1, o));
            }
            match self.next_until(deadline) {
                Some(ev) => {
                    self.handle(ev, agent)?;
                }
                None => {
                    return Err(NetError::CoordinatorSilent {
                        agent: self.id + 1,
                        seconds: timeout.as_secs_f64(),
                        step: k,
                        round,
                    }
                    .into())
                }
            }
        }
    }

    /// Waits for the κ of every source in `senders`; returns them by sender.
    /// κ of `(k, round)` from agents that did not send are dropped and counted.
    fn await_kappas(
        &mut self,
        k: u64,
        round: u32,
        senders: &[u64],
        sources: &[usize],
        timeout: Duration,
        agent: &Agent<'_>,
    ) -> Result<Vec<Message>, Failure> {
        let sent = |j: usize| senders[j / 64] >> (j % 64) & 1 == 1;
        let want: Vec<usize> = sources.iter().copied().filter(|&j| sent(j)).collect();
        // The κ waited for now wake this agent; otherwise they queue quietly.
        self.rx.wake_on_kappa(true);
        let waited = self.await_want(k, round, &want, timeout, agent);
        self.rx.wake_on_kappa(false);
        waited?;
        let mut arrived = self.kappas.remove(&(k, round)).unwrap_or_default();
        self.kappas.retain(|key, _| *key > (k, round));
        let (mut keep, extra): (Vec<Message>, Vec<Message>) =
            arrived.drain(..).partition(|m| sent(m.sender));
        for m in extra {
            self.reject(Reject::Content(format!(
                "κ of agent {} for step {}, round {} although it did not send",
                m.sender + 1,
                m.step,
                m.round
            )));
        }
        keep.sort_by_key(|m| m.sender);
        Ok(keep)
    }

    /// Until the κ of `(k, round)` of every agent in `want` has arrived.
    fn await_want(
        &mut self,
        k: u64,
        round: u32,
        want: &[usize],
        timeout: Duration,
        agent: &Agent<'_>,
    ) -> Result<(), Failure> {
        let deadline = Instant::now() + timeout;
        loop {
            let have = self.kappas.get(&(k, round));
            let missing: Vec<usize> = want
                .iter()
                .copied()
                .filter(|&j| !have.is_some_and(|v| v.iter().any(|m| m.sender == j)))
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            match self.next_until(deadline) {
                Some(ev) => {
                    self.handle(ev, agent)?;
                }
                None => {
                    let missing: Vec<String> =
                        missing.iter().map(|j| (j + 1).to_string()).collect();
                    return Err(NetError::Late {
                        agent: self.id + 1,
                        missing: missing.join(", "),
                        step: k,
                        round,
                        seconds: timeout.as_secs_f64(),
                    }
                    .into());
                }
            }
        }
    }
}

/// `etfc router`: a Zenoh router (Zenoh's own implementation, as in
/// `zenohd`) on `listen`, until Ctrl-C or SIGTERM.
pub fn run_router(listen: &str, net: &NetArgs) -> Result<(), Failure> {
    let c = config("router", Some(listen), &[], net, 1.0)?;
    let session = zenoh::open(c)
        .wait()
        .map_err(|e| fail(format!("opening the Zenoh router on {listen}: {e}")))?;
    let (tx, rx) = mpsc::channel::<()>();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })
    .map_err(|e| fail(format!("installing the Ctrl-C handler: {e}")))?;
    eprintln!("etfc router: listening on {listen} (Ctrl-C stops it)");
    let _ = rx.recv();
    let _ = session.close().wait();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_endpoints_are_recognized() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.3.4.5:1",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tls/127.0.0.1:7447#iface=lo",
        ] {
            assert!(is_loopback(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:0",
            "tcp/192.168.1.2:7447",
            "tcp/example.org:7447",
            "garbage",
        ] {
            assert!(!is_loopback(e), "{e}");
        }
    }

    #[test]
    fn a_remote_listen_needs_allow_remote() {
        let net = NetArgs::default();
        let e = config("peer", Some("tcp/0.0.0.0:7447"), &[], &net, 1.0).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.message.contains("tcp/0.0.0.0:7447"), "{}", e.message);
        let ok = NetArgs {
            allow_remote: true,
            ..NetArgs::default()
        };
        assert!(config("peer", Some("tcp/0.0.0.0:7447"), &[], &ok, 1.0).is_ok());
        assert!(config("peer", Some("tcp/127.0.0.1:7447"), &[], &net, 1.0).is_ok());
    }
}
