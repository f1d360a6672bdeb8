//! The live view (`--foxglove [ADDR]`): a server of the Foxglove WebSocket
//! protocol (`foxglove.websocket.v1`, <https://github.com/foxglove/ws-protocol>)
//! that serves the channels of an MCAP recording ([`crate::mcap`]) while the
//! run goes, on loopback by default.
//!
//! What is implemented of the protocol: the server sends `serverInfo` and
//! `advertise` (every channel, `protobuf` encoding, with its descriptor set in
//! base64) to each viewer, and `messageData` (binary opcode 1: subscription id
//! u32, log time u64 ns, the protobuf message) for the channels it subscribed to; it reads `subscribe` and
//! `unsubscribe` and ignores the rest (no client publishing, parameters or
//! services). The WebSocket layer is `tungstenite`.
//!
//! A viewer never stops or slows the run: the run hands each message to every
//! subscribed viewer's bounded queue ([`QUEUE`] messages) without waiting and
//! drops it when that queue is full (counted, [`Server::stats`]); each viewer
//! is served by its own thread, and a viewer that disconnects only ends that
//! thread.

use base64::Engine as _;
use std::collections::HashMap;
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{Request, Response};
use tungstenite::{Message, WebSocket};

/// The default address: Foxglove's default connection `ws://localhost:8765`.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// The WebSocket subprotocol of the Foxglove WebSocket protocol.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// Messages queued per viewer before new ones are dropped.
pub const QUEUE: usize = 4096;

/// Bytes queued per viewer before new messages are dropped (a stalled viewer
/// of 10,000 agents' point clouds must not hold gigabytes).
pub const QUEUE_BYTES: usize = 64 << 20;

/// At most this many channels (the recording has 1 + 4 per estimator).
const MAX_CHANNELS: usize = 64;

/// A channel as advertised: id, topic, schema name and its protobuf
/// descriptor set (messages are protobuf, as in the MCAP recording).
#[derive(Clone, Debug)]
pub struct Channel {
    /// The channel id (1-based, as the recording numbers them).
    pub id: u32,
    /// The topic, e.g. `/zoh/scene`.
    pub topic: String,
    /// The schema name, e.g. `foxglove.SceneUpdate`.
    pub schema_name: String,
    /// The schema: a protobuf `FileDescriptorSet` (sent base64-encoded).
    pub schema: Vec<u8>,
}

impl Channel {
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "id": self.id,
            "topic": self.topic,
            "encoding": "protobuf",
            "schemaName": self.schema_name,
            "schema": base64::engine::general_purpose::STANDARD.encode(&self.schema),
            "schemaEncoding": "protobuf",
        })
    }
}

struct Data {
    channel: u32,
    log_time: u64,
    payload: Arc<[u8]>,
}

struct Viewer {
    data: SyncSender<Data>,
    control: Sender<String>,
    /// Which channel ids the viewer subscribed to.
    subscribed: Arc<[AtomicBool; MAX_CHANNELS]>,
    /// Payload bytes in its queue.
    bytes: Arc<AtomicUsize>,
}

#[derive(Default)]
struct State {
    channels: Vec<Channel>,
    viewers: Vec<Viewer>,
}

/// Counters of a live view.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Stats {
    /// Viewers that connected.
    pub viewers: u64,
    /// Messages queued for a viewer.
    pub queued: u64,
    /// Messages dropped because a viewer's queue was full.
    pub dropped: u64,
}

/// A running live-view server (the accept loop runs on its own thread until
/// the server is dropped).
pub struct Server {
    addr: SocketAddr,
    state: Arc<Mutex<State>>,
    /// Number of viewers subscribed to each channel id.
    wanted: Arc<[AtomicU64; MAX_CHANNELS]>,
    viewers: Arc<AtomicU64>,
    queued: AtomicU64,
    dropped: AtomicU64,
    stop: Arc<AtomicBool>,
}

/// Parses `--foxglove ADDR` (`HOST:PORT`). Errors name the option.
pub fn parse_addr(addr: &str) -> Result<SocketAddr, String> {
    addr.to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| {
            format!(
                "--foxglove {}: not an address HOST:PORT (e.g. 127.0.0.1:8765); to give the \
                 scenario after the option, write --foxglove={DEFAULT_ADDR}",
                quote(addr)
            )
        })
}

/// `s` as a Rust string literal, cut at 40 characters (a hostile argument is
/// quoted in part only).
fn quote(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{:?}…", s.chars().take(40).collect::<String>())
    } else {
        format!("{s:?}")
    }
}

impl Server {
    /// Listens on `addr` (`--foxglove ADDR`); the error names the option.
    pub fn bind(addr: &str) -> Result<Self, String> {
        let sa = parse_addr(addr)?;
        let listener = TcpListener::bind(sa)
            .map_err(|e| format!("--foxglove {sa}: cannot listen there: {e}"))?;
        let addr = listener
            .local_addr()
            .map_err(|e| format!("--foxglove {sa}: {e}"))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| format!("--foxglove {sa}: {e}"))?;
        let state = Arc::new(Mutex::new(State::default()));
        let wanted: Arc<[AtomicU64; MAX_CHANNELS]> =
            Arc::new(std::array::from_fn(|_| AtomicU64::new(0)));
        let stop = Arc::new(AtomicBool::new(false));
        let viewers = Arc::new(AtomicU64::new(0));
        {
            let (state, wanted, stop, viewers) =
                (state.clone(), wanted.clone(), stop.clone(), viewers.clone());
            std::thread::Builder::new()
                .name("etfc-live-accept".into())
                .spawn(move || accept_loop(listener, state, wanted, stop, viewers))
                .map_err(|e| format!("--foxglove {addr}: starting the server: {e}"))?;
        }
        Ok(Server {
            addr,
            state,
            wanted,
            viewers,
            queued: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            stop,
        })
    }

    /// The address listened on (the port is resolved when `:0` was given).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Advertises more channels (to the viewers connected now and later).
    pub fn advertise(&self, channels: &[Channel]) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.channels.extend(channels.iter().cloned());
        let text = advertise_text(channels);
        for v in &st.viewers {
            let _ = v.control.send(text.clone());
        }
    }

    /// Whether some viewer subscribed to channel `id` (skip encoding otherwise).
    pub fn wants(&self, id: u32) -> bool {
        (id as usize) < MAX_CHANNELS && self.wanted[id as usize].load(Ordering::Relaxed) > 0
    }

    /// Whether some viewer subscribed to any channel.
    pub fn has_subscriber(&self) -> bool {
        self.wanted.iter().any(|w| w.load(Ordering::Relaxed) > 0)
    }

    /// Hands a message to every viewer subscribed to channel `id`, never
    /// waiting: a full queue drops it (counted).
    pub fn publish(&self, id: u32, log_time: u64, payload: &[u8]) {
        if !self.wants(id) {
            return;
        }
        let payload: Arc<[u8]> = Arc::from(payload);
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.viewers.retain(|v| {
            if !v.subscribed[id as usize].load(Ordering::Relaxed) {
                return true;
            }
            let len = payload.len();
            if v.bytes.load(Ordering::Relaxed) + len > QUEUE_BYTES {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return true;
            }
            let d = Data {
                channel: id,
                log_time,
                payload: payload.clone(),
            };
            // Counted before it can be taken off the queue (and subtracted).
            v.bytes.fetch_add(len, Ordering::Relaxed);
            match v.data.try_send(d) {
                Ok(()) => {
                    self.queued.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Full(_)) => {
                    v.bytes.fetch_sub(len, Ordering::Relaxed);
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            }
        });
    }

    /// Waits until some viewer subscribed to a channel, at most `limit`;
    /// whether one did.
    pub fn wait_for_subscriber(&self, limit: Duration) -> bool {
        let end = Instant::now() + limit;
        while Instant::now() < end {
            if self.has_subscriber() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.has_subscriber()
    }

    /// The counters so far.
    pub fn stats(&self) -> Stats {
        Stats {
            viewers: self.viewers.load(Ordering::Relaxed),
            queued: self.queued.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn advertise_text(channels: &[Channel]) -> String {
    serde_json::json!({
        "op": "advertise",
        "channels": channels.iter().map(Channel::json).collect::<Vec<_>>(),
    })
    .to_string()
}

fn accept_loop(
    listener: TcpListener,
    state: Arc<Mutex<State>>,
    wanted: Arc<[AtomicU64; MAX_CHANNELS]>,
    stop: Arc<AtomicBool>,
    viewers: Arc<AtomicU64>,
) {
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                let (state, wanted, stop, viewers) =
                    (state.clone(), wanted.clone(), stop.clone(), viewers.clone());
                let _ = std::thread::Builder::new()
                    .name("etfc-live-viewer".into())
                    .spawn(move || {
                        if let Some(ws) = handshake(stream) {
                            viewers.fetch_add(1, Ordering::Relaxed);
                            serve(ws, &state, &wanted, &stop);
                        }
                    });
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// The WebSocket handshake, answering with the Foxglove subprotocol when the
/// viewer offers it.
fn handshake(stream: TcpStream) -> Option<WebSocket<TcpStream>> {
    stream.set_nonblocking(false).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    stream
        .set_write_timeout(Some(Duration::from_secs(5)))
        .ok()?;
    let _ = stream.set_nodelay(true);
    let cb = |req: &Request, mut resp: Response| {
        let offered = req
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .any(|p| p.trim() == SUBPROTOCOL);
        if offered {
            resp.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
            );
        }
        Ok(resp)
    };
    tungstenite::accept_hdr(stream, cb).ok()
}

/// One viewer: greets it, then alternates between sending what is queued and
/// reading its requests, until it leaves or the server stops.
fn serve(
    mut ws: WebSocket<TcpStream>,
    state: &Mutex<State>,
    wanted: &[AtomicU64; MAX_CHANNELS],
    stop: &AtomicBool,
) {
    let (data_tx, data_rx) = mpsc::sync_channel::<Data>(QUEUE);
    let (ctrl_tx, ctrl_rx) = mpsc::channel::<String>();
    let subscribed: Arc<[AtomicBool; MAX_CHANNELS]> =
        Arc::new(std::array::from_fn(|_| AtomicBool::new(false)));
    let bytes = Arc::new(AtomicUsize::new(0));
    let info = serde_json::json!({
        "op": "serverInfo",
        "name": format!("etfc {}", env!("CARGO_PKG_VERSION")),
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": format!("{}", std::process::id()),
    })
    .to_string();
    let _ = ctrl_tx.send(info);
    {
        let mut st = state.lock().unwrap_or_else(|p| p.into_inner());
        if !st.channels.is_empty() {
            let _ = ctrl_tx.send(advertise_text(&st.channels));
        }
        st.viewers.push(Viewer {
            data: data_tx,
            control: ctrl_tx,
            subscribed: subscribed.clone(),
            bytes: bytes.clone(),
        });
    }
    let _ = ws
        .get_ref()
        .set_read_timeout(Some(Duration::from_millis(5)));
    // subscription id → channel id, and back.
    let mut subs: HashMap<u32, u32> = HashMap::new();
    let mut by_channel: HashMap<u32, u32> = HashMap::new();
    let ended = 'run: loop {
        if stop.load(Ordering::Relaxed) {
            break 'run true;
        }
        while let Ok(text) = ctrl_rx.try_recv() {
            if ws.send(Message::text(text)).is_err() {
                break 'run false;
            }
        }
        let mut sent = 0;
        while let Ok(d) = data_rx.try_recv() {
            bytes.fetch_sub(d.payload.len(), Ordering::Relaxed);
            let Some(&sub) = by_channel.get(&d.channel) else {
                continue;
            };
            let mut frame = Vec::with_capacity(13 + d.payload.len());
            frame.push(1u8);
            frame.extend_from_slice(&sub.to_le_bytes());
            frame.extend_from_slice(&d.log_time.to_le_bytes());
            frame.extend_from_slice(&d.payload);
            if ws.write(Message::binary(frame)).is_err() {
                break 'run false;
            }
            sent += 1;
            if sent >= 256 {
                break;
            }
        }
        if sent > 0 && ws.flush().is_err() {
            break 'run false;
        }
        match ws.read() {
            Ok(Message::Text(t)) => {
                handle_request(&t, &mut subs, &mut by_channel, &subscribed, wanted);
            }
            Ok(Message::Close(_)) => break 'run false,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(_) => break 'run false,
        }
    };
    // Leaving: the viewer's subscriptions no longer count.
    for ch in by_channel.keys() {
        if (*ch as usize) < MAX_CHANNELS {
            wanted[*ch as usize].fetch_sub(1, Ordering::Relaxed);
        }
    }
    for s in subscribed.iter() {
        s.store(false, Ordering::Relaxed);
    }
    if ended {
        let _ = ws.close(None);
        let _ = ws.flush();
    }
}

/// `subscribe` / `unsubscribe`; anything else is ignored.
fn handle_request(
    text: &str,
    subs: &mut HashMap<u32, u32>,
    by_channel: &mut HashMap<u32, u32>,
    subscribed: &[AtomicBool; MAX_CHANNELS],
    wanted: &[AtomicU64; MAX_CHANNELS],
) {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(text) else {
        return;
    };
    match v["op"].as_str() {
        Some("subscribe") => {
            for s in v["subscriptions"].as_array().into_iter().flatten() {
                let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                    continue;
                };
                let (id, ch) = (id as u32, ch as u32);
                if ch as usize >= MAX_CHANNELS || by_channel.contains_key(&ch) {
                    continue;
                }
                subs.insert(id, ch);
                by_channel.insert(ch, id);
                subscribed[ch as usize].store(true, Ordering::Relaxed);
                wanted[ch as usize].fetch_add(1, Ordering::Relaxed);
            }
        }
        Some("unsubscribe") => {
            for id in v["subscriptionIds"].as_array().into_iter().flatten() {
                let Some(id) = id.as_u64() else { continue };
                if let Some(ch) = subs.remove(&(id as u32)) {
                    by_channel.remove(&ch);
                    subscribed[ch as usize].store(false, Ordering::Relaxed);
                    wanted[ch as usize].fetch_sub(1, Ordering::Relaxed);
                }
            }
        }
        _ => {}
    }
}

/// Paces a run in simulated time: step k is let through no earlier than
/// `start + t_k / speed` of wall-clock time (an [`etfc::metrics::Observer`]).
pub struct Pacer {
    speed: f64,
    start: Option<(Instant, f64)>,
}

impl Pacer {
    /// `speed` simulated seconds per wall-clock second (1 = real time).
    pub fn new(speed: f64) -> Self {
        Pacer { speed, start: None }
    }
}

impl etfc::metrics::Observer for Pacer {
    fn step(&mut self, v: &etfc::metrics::StepView<'_>) {
        let (t0, s0) = *self.start.get_or_insert((Instant::now(), v.t));
        let due = (v.t - s0) / self.speed;
        if due.is_finite() && due > 0.0 {
            let wait = Duration::from_secs_f64(due).saturating_sub(t0.elapsed());
            if !wait.is_zero() {
                std::thread::sleep(wait);
            }
        }
    }

    fn wants_details(&self) -> bool {
        false
    }
}

/// `--foxglove [ADDR]` and its pacing (flattened into `simulate`, `paper`, `launch`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct LiveArgs {
    /// Serve a live view over the Foxglove WebSocket protocol at ADDR (default
    /// 127.0.0.1:8765, Foxglove's default connection), the channels of --mcap;
    /// the run is paced in simulated time (--foxglove-speed). docs/visualize.md.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// With --foxglove: simulated seconds per wall-clock second (default 1 =
    /// real time; 0 = unpaced, as fast as the run goes). Not for `launch`,
    /// whose view follows the agents as they run.
    #[arg(long, value_name = "X", requires = "foxglove")]
    pub foxglove_speed: Option<f64>,
    /// With --foxglove: wait up to SECONDS for a viewer to subscribe before the
    /// run starts (then run anyway).
    #[arg(long, value_name = "SECONDS", requires = "foxglove")]
    pub foxglove_wait: Option<f64>,
}

impl LiveArgs {
    /// The checked options of `etfc launch`: unpaced, since the view follows
    /// the agent processes as they run (`--foxglove-speed` is refused).
    pub fn launch_opts(&self) -> Result<Option<LiveOpts>, String> {
        if let Some(x) = self.foxglove_speed {
            return Err(format!(
                "--foxglove-speed {x}: `launch --foxglove` shows the agents as they run, unpaced \
                 (lockstep as fast as the agents go; --mode realtime in real time); pace a \
                 replay with `etfc simulate --foxglove --foxglove-speed X` instead"
            ));
        }
        Ok(self.opts()?.map(|o| LiveOpts { speed: 0.0, ..o }))
    }
}

/// A checked live-view request: address, speed (0 = unpaced), wait.
#[derive(Debug, Clone)]
pub struct LiveOpts {
    /// The address to listen on.
    pub addr: String,
    /// Simulated seconds per wall-clock second; 0 = unpaced.
    pub speed: f64,
    /// How long to wait for a first subscriber.
    pub wait: Option<Duration>,
}

impl LiveArgs {
    /// The checked options; `None` without `--foxglove`. Errors name the option.
    pub fn opts(&self) -> Result<Option<LiveOpts>, String> {
        let Some(addr) = &self.foxglove else {
            return Ok(None);
        };
        parse_addr(addr)?;
        let speed = self.foxglove_speed.unwrap_or(1.0);
        if !(speed.is_finite() && speed >= 0.0) {
            return Err(format!(
                "--foxglove-speed {speed}: give simulated seconds per second, ≥ 0 (0 = unpaced)"
            ));
        }
        let wait = match self.foxglove_wait {
            None => None,
            Some(w) if w.is_finite() && (0.0..=3600.0).contains(&w) => {
                Some(Duration::from_secs_f64(w))
            }
            Some(w) => return Err(format!("--foxglove-wait {w}: give seconds in [0, 3600]")),
        };
        Ok(Some(LiveOpts {
            addr: addr.clone(),
            speed,
            wait,
        }))
    }
}

/// Starts the live view of `opts`: listens (the error names the option when
/// the address cannot be bound) and tells where on stderr.
pub fn start(opts: &LiveOpts) -> Result<Server, String> {
    let server = Server::bind(&opts.addr)?;
    eprintln!(
        "live view: ws://{} (Foxglove: Open connection → Foxglove WebSocket)",
        server.addr()
    );
    Ok(server)
}

/// Waits for a first subscriber when `--foxglove-wait` asks (call once the
/// channels are advertised).
pub fn wait_for_viewer(server: &Server, opts: &LiveOpts) {
    if let Some(w) = opts.wait {
        if !server.wait_for_subscriber(w) {
            eprintln!(
                "live view: no viewer subscribed within {:.0} s; running anyway",
                w.as_secs_f64()
            );
        }
    }
}

/// The note printed after a run with a live view.
pub fn summary(s: &Server) -> String {
    let st = s.stats();
    format!(
        "live view: {} viewer(s), {} messages queued, {} dropped (a viewer's queue of {QUEUE} \
         messages or {} MB was full)",
        st.viewers,
        st.queued,
        st.dropped,
        QUEUE_BYTES >> 20
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_taken_port_is_refused_naming_the_option() {
        let a = Server::bind("127.0.0.1:0").expect("a free port");
        let e = Server::bind(&a.addr().to_string())
            .err()
            .expect("second bind");
        assert!(e.starts_with("--foxglove 127.0.0.1:"), "{e}");
        let e = parse_addr("not an address").unwrap_err();
        assert!(e.starts_with("--foxglove"), "{e}");
    }

    #[test]
    fn a_stalled_viewer_gets_at_most_the_byte_bound_and_the_rest_is_dropped() {
        use tungstenite::client::IntoClientRequest;
        let s = Server::bind("127.0.0.1:0").expect("a free port");
        s.advertise(&[Channel {
            id: 1,
            topic: "/big".into(),
            schema_name: "x".into(),
            schema: vec![1, 2, 3],
        }]);
        let stream = TcpStream::connect(s.addr()).unwrap();
        let req = format!("ws://{}/", s.addr()).into_client_request().unwrap();
        let (mut ws, _) = tungstenite::client(req, stream).expect("handshake");
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":3,"channelId":1}]}"#;
        ws.send(Message::text(sub)).unwrap();
        assert!(s.wait_for_subscriber(Duration::from_secs(30)));
        // The viewer reads nothing more: 256 MB offered, at most the bound
        // (and what the socket buffers took) is queued.
        let payload = vec![7u8; 1 << 20];
        for k in 0..256 {
            s.publish(1, k, &payload);
        }
        let st = s.stats();
        assert_eq!(st.queued + st.dropped, 256);
        assert!(
            st.dropped >= 256 - (QUEUE_BYTES >> 20) as u64 - 64,
            "{st:?}"
        );
        drop(ws);
    }

    #[test]
    fn nothing_is_queued_without_a_subscriber() {
        let s = Server::bind("127.0.0.1:0").expect("a free port");
        s.advertise(&[Channel {
            id: 1,
            topic: "/t".into(),
            schema_name: "x".into(),
            schema: vec![1, 2, 3],
        }]);
        assert!(!s.wants(1));
        s.publish(1, 0, b"{}");
        assert_eq!(s.stats().queued, 0);
    }
}
