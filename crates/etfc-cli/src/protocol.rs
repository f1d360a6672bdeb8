//! Every message the networked runtime puts on the wire, in one place.
//!
//! One frame format carries the trigger messages `κ` and the synchronization
//! messages (hello, round status, round outcome, go, done). Little endian:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | `"ETFC"` |
//! | 4 | format version ([`VERSION`]) |
//! | 5 | kind ([`Kind`]) |
//! | 6 | κ: estimator (0 ZOH, 1 OLE, 2 CLE); hello: ready; status: sent; else 0 |
//! | 7 | 0 |
//! | 8..16 | run id: the first 8 bytes of SHA-256 of the run name |
//! | 16..20 | sender (u32, 0-based agent index) |
//! | 20..28 | step (u64) |
//! | 28..32 | round (u32) |
//! | 32..36 | number of 8-byte payload words (u32) |
//! | 36.. | payload: κ the f64 values; hello the nonce; outcome the senders' bitmap; go the start instant |
//! | last 32 | HMAC-SHA256 tag of everything before it |
//!
//! The tag is keyed with the run's secret ([`Auth::from_secret`]) in an
//! authenticated run; without a secret the key is the public constant
//! [`UNAUTHENTICATED_KEY`], so the tag then only detects corruption, not
//! forgery. Every received frame is checked here: format, version, tag, run
//! id, and that the sender field names the agent whose key the frame arrived
//! on (`open`). What the frame says is checked by the runtime against the
//! agent's window and the scenario's bounds.

use etfc::agent::Message;
use etfc::estimator::EstimatorKind;
use etfc::scenario::Scenario;
use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};

/// Version of the frame format.
pub const VERSION: u8 = 2;
const MAGIC: &[u8; 4] = b"ETFC";
const HEADER: usize = 36;
const TAG: usize = 32;
/// Largest payload a frame may carry (words); larger frames are refused
/// before any parsing (a CLE κ of 2000 agents' worth is far below it).
pub const MAX_WORDS: usize = 1 << 16;
/// The public HMAC key of an unauthenticated run (integrity only).
pub const UNAUTHENTICATED_KEY: &[u8] = b"etfc unauthenticated run";

type HmacSha256 = Hmac<Sha256>;

/// What a frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A trigger message κ (agent → its neighbors, key `k/<id>`).
    Kappa = 0,
    /// "I am here" with a process nonce (key `h/<id>`).
    Hello = 1,
    /// Round `(step, round)` done here, with whether this agent sent (key `s/<id>`).
    Status = 2,
    /// The coordinator's outcome of a round: who sent (key `c`).
    Outcome = 3,
    /// The coordinator's start signal with the common start instant (key `c`).
    Go = 4,
    /// This agent finished every step (key `s/<id>`).
    Done = 5,
}

impl Kind {
    fn from_code(c: u8) -> Option<Kind> {
        Some(match c {
            0 => Kind::Kappa,
            1 => Kind::Hello,
            2 => Kind::Status,
            3 => Kind::Outcome,
            4 => Kind::Go,
            5 => Kind::Done,
            _ => return None,
        })
    }
}

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// What it is.
    pub kind: Kind,
    /// Byte 6 (estimator code, ready or sent flag).
    pub flag: u8,
    /// Sender (0-based).
    pub sender: usize,
    /// Step.
    pub step: u64,
    /// Round.
    pub round: u32,
    /// Payload words.
    pub words: Vec<u64>,
}

/// Why a frame was refused. Each class is counted separately in the agent's
/// report (`rejected_by`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Reject {
    /// Not an etfc frame, or cut short, or too large.
    #[error("malformed frame: {0}")]
    Malformed(String),
    /// Another version of the format.
    #[error("frame format version {0}, expected {VERSION}")]
    Version(u8),
    /// The tag does not verify with this run's key.
    #[error("authentication failed (not signed with this run's key)")]
    Auth,
    /// Signed for another run.
    #[error("frame of another run")]
    Run,
    /// The sender field is not the agent whose key the frame arrived on.
    #[error("sender {claimed} on the key of agent {key}")]
    Sender {
        /// What the frame claims (1-based).
        claimed: usize,
        /// The key's agent (1-based).
        key: usize,
    },
    /// Well formed but not acceptable here: not a neighbor, wrong estimator or size.
    #[error("{0}")]
    Content(String),
    /// A value beyond the run's payload bound.
    #[error("payload value {value:e} beyond the bound {bound:e}")]
    Bound {
        /// The offending value.
        value: f64,
        /// The bound.
        bound: f64,
    },
    /// Outside the window of steps and rounds the agent accepts now.
    #[error("step {step}, round {round} outside the window")]
    Window {
        /// Step of the frame.
        step: u64,
        /// Round of the frame.
        round: u32,
    },
    /// A second frame for the same sender, step and round.
    #[error("duplicate from agent {sender} for step {step}, round {round}")]
    Duplicate {
        /// Sender (1-based).
        sender: usize,
        /// Step.
        step: u64,
        /// Round.
        round: u32,
    },
}

impl Reject {
    /// The class name used in the report's `rejected_by`.
    pub fn class(&self) -> &'static str {
        match self {
            Reject::Malformed(_) => "malformed",
            Reject::Version(_) => "version",
            Reject::Auth => "auth",
            Reject::Run => "run",
            Reject::Sender { .. } => "sender",
            Reject::Content(_) => "content",
            Reject::Bound { .. } => "bound",
            Reject::Window { .. } => "window",
            Reject::Duplicate { .. } => "duplicate",
        }
    }
}

/// The run's identity and key.
#[derive(Clone)]
pub struct Auth {
    run_id: u64,
    mac: HmacSha256,
    authenticated: bool,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Auth")
            .field("run_id", &self.run_id)
            .field("authenticated", &self.authenticated)
            .finish_non_exhaustive()
    }
}

/// The run id of a run name.
pub fn run_id(run: &str) -> u64 {
    let d = Sha256::digest(run.as_bytes());
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes"))
}

impl Auth {
    /// An authenticated run: frames are signed with `secret`.
    pub fn from_secret(run: &str, secret: &[u8]) -> Auth {
        Auth {
            run_id: run_id(run),
            mac: HmacSha256::new_from_slice(secret).expect("HMAC takes any key length"),
            authenticated: true,
        }
    }

    /// An unauthenticated run (the public key; integrity only).
    pub fn unauthenticated(run: &str) -> Auth {
        Auth {
            authenticated: false,
            ..Auth::from_secret(run, UNAUTHENTICATED_KEY)
        }
    }

    /// Whether frames are signed with a secret.
    pub fn authenticated(&self) -> bool {
        self.authenticated
    }

    /// The frame's bytes, signed.
    pub fn seal(&self, f: &Frame) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER + 8 * f.words.len() + TAG);
        b.extend_from_slice(MAGIC);
        b.push(VERSION);
        b.push(f.kind as u8);
        b.push(f.flag);
        b.push(0);
        b.extend_from_slice(&self.run_id.to_le_bytes());
        b.extend_from_slice(&(f.sender as u32).to_le_bytes());
        b.extend_from_slice(&f.step.to_le_bytes());
        b.extend_from_slice(&f.round.to_le_bytes());
        b.extend_from_slice(&(f.words.len() as u32).to_le_bytes());
        for w in &f.words {
            b.extend_from_slice(&w.to_le_bytes());
        }
        let mut mac = self.mac.clone();
        mac.update(&b);
        b.extend_from_slice(&mac.finalize().into_bytes());
        b
    }

    /// Checks and decodes a frame that arrived on the key of agent `key_id`
    /// (`None`: the coordinator's key, whose sender is agent 0).
    pub fn open(&self, b: &[u8], key_id: usize) -> Result<Frame, Reject> {
        if b.len() < HEADER + TAG || &b[..4] != MAGIC {
            return Err(Reject::Malformed(format!(
                "{} bytes without the etfc header",
                b.len()
            )));
        }
        if b[4] != VERSION {
            return Err(Reject::Version(b[4]));
        }
        let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
        let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
        let words = u32_at(32) as usize;
        if words > MAX_WORDS || b.len() != HEADER + 8 * words + TAG {
            return Err(Reject::Malformed(format!(
                "{} bytes for a payload of {words} words",
                b.len()
            )));
        }
        let body = b.len() - TAG;
        let mut mac = self.mac.clone();
        mac.update(&b[..body]);
        mac.verify_slice(&b[body..]).map_err(|_| Reject::Auth)?;
        if u64_at(8) != self.run_id {
            return Err(Reject::Run);
        }
        let kind = Kind::from_code(b[5])
            .ok_or_else(|| Reject::Malformed(format!("unknown kind {}", b[5])))?;
        let sender = u32_at(16) as usize;
        if sender != key_id {
            return Err(Reject::Sender {
                claimed: sender.saturating_add(1),
                key: key_id + 1,
            });
        }
        Ok(Frame {
            kind,
            flag: b[6],
            sender,
            step: u64_at(20),
            round: u32_at(28),
            words: (0..words).map(|i| u64_at(HEADER + 8 * i)).collect(),
        })
    }
}

/// The synchronization frames, one constructor per kind (the payload of
/// each is in the table at the top).
impl Frame {
    fn sync(kind: Kind, flag: u8, sender: usize, step: u64, round: u32, words: Vec<u64>) -> Frame {
        Frame {
            kind,
            flag,
            sender,
            step,
            round,
            words,
        }
    }

    /// "I am here" with the process nonce, and whether `sender` has heard
    /// every agent it receives from.
    pub fn hello(sender: usize, ready: bool, nonce: u64) -> Frame {
        Frame::sync(Kind::Hello, u8::from(ready), sender, 0, 0, vec![nonce])
    }

    /// Round `(step, round)` done at `sender`, with whether it sent.
    pub fn status(sender: usize, step: u64, round: u32, sent: bool) -> Frame {
        Frame::sync(
            Kind::Status,
            u8::from(sent),
            sender,
            step,
            round,
            Vec::new(),
        )
    }

    /// The coordinator's outcome of a round: the bitmap of the agents that sent.
    pub fn outcome(sender: usize, step: u64, round: u32, senders: Vec<u64>) -> Frame {
        Frame::sync(Kind::Outcome, 0, sender, step, round, senders)
    }

    /// The coordinator's start signal: the common start instant (ns since the epoch).
    pub fn go(sender: usize, at: u64) -> Frame {
        Frame::sync(Kind::Go, 0, sender, 0, 0, vec![at])
    }

    /// `sender` finished all `steps` (an agent's status; the coordinator's: everyone did).
    pub fn done(sender: usize, steps: u64) -> Frame {
        Frame::sync(Kind::Done, 0, sender, steps, 0, Vec::new())
    }
}

/// Where a frame arrived: each key carries its own kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `k/<id>`: κ.
    Kappa,
    /// `h/<id>`: hello.
    Hello,
    /// `s/<id>`: status and done.
    Status,
    /// `c`: outcome, go and done.
    Coordinator,
}

/// The key expressions of one run, under `etfc/<run>/` (ids 0-based).
#[derive(Debug, Clone)]
pub struct Keys {
    base: String,
}

impl Keys {
    /// The keys of run `run`.
    pub fn new(run: &str) -> Keys {
        Keys {
            base: format!("etfc/{run}"),
        }
    }

    /// Agent `id`'s key on `ch` (the coordinator's key has no id).
    pub fn of(&self, ch: Channel, id: usize) -> String {
        match ch {
            Channel::Kappa => format!("{}/k/{id}", self.base),
            Channel::Hello => format!("{}/h/{id}", self.base),
            Channel::Status => format!("{}/s/{id}", self.base),
            Channel::Coordinator => format!("{}/c", self.base),
        }
    }

    /// Every agent's key on `ch` (a wildcard).
    pub fn all(&self, ch: Channel) -> String {
        match ch {
            Channel::Kappa => format!("{}/k/*", self.base),
            Channel::Hello => format!("{}/h/*", self.base),
            Channel::Status => format!("{}/s/*", self.base),
            Channel::Coordinator => format!("{}/c", self.base),
        }
    }

    /// The coordinator's key for agent `id` alone (`c/<id>`: the outcomes of
    /// the rounds that concern it, from the launcher's coordinator).
    pub fn coordinator_to(&self, id: usize) -> String {
        format!("{}/c/{id}", self.base)
    }

    /// Agent `id`'s liveliness token.
    pub fn alive(&self, id: usize) -> String {
        format!("{}/alive/{id}", self.base)
    }

    /// Every agent's liveliness token (a wildcard).
    pub fn alive_all(&self) -> String {
        format!("{}/alive/*", self.base)
    }
}

/// The kinds each channel may carry and their payload sizes: κ of
/// `kappa_len` values, an outcome of `bitmap` words.
pub fn admissible(ch: Channel, f: &Frame, kappa_len: usize, bitmap: usize) -> Result<(), Reject> {
    let ok = match (ch, f.kind) {
        (Channel::Kappa, Kind::Kappa) => f.words.len() == kappa_len,
        (Channel::Hello, Kind::Hello) => f.words.len() == 1 && f.flag <= 1,
        (Channel::Status, Kind::Status) => f.words.is_empty() && f.flag <= 1,
        (Channel::Status, Kind::Done) => f.words.is_empty(),
        (Channel::Coordinator, Kind::Outcome) => f.words.len() == bitmap,
        (Channel::Coordinator, Kind::Go) => f.words.len() == 1,
        (Channel::Coordinator, Kind::Done) => f.words.is_empty(),
        _ => {
            return Err(Reject::Content(format!(
                "a {:?} frame on a {:?} key",
                f.kind, ch
            )))
        }
    };
    if ok {
        Ok(())
    } else {
        Err(Reject::Content(format!(
            "{:?} frame with {} payload words",
            f.kind,
            f.words.len()
        )))
    }
}

/// Whether a lockstep frame of `(step, round)` belongs to the current step
/// while an agent (or a coordinator) of `n` agents is at `at = (k, r)`: step `k`,
/// round `r` or later, at most round `n` (a step has at most `n + 1` rounds).
pub fn in_current_step(at: (u64, u32), n: usize, step: u64, round: u32) -> bool {
    let (k, r) = at;
    step == k && round >= r && u64::from(round) <= n as u64
}

/// Whether a lockstep κ or status of `(step, round)` is acceptable at
/// `at = (k, r)`: the current step ([`in_current_step`]) or round 0 of the next.
pub fn in_lockstep_window(at: (u64, u32), n: usize, step: u64, round: u32) -> bool {
    in_current_step(at, n, step, round) || (Some(step) == at.0.checked_add(1) && round == 0)
}

/// The round statuses a lockstep coordinator collects — agent 1 of a hand-started
/// network (`crate::net`) and the launcher's (`crate::launch`) apply the same
/// rules: one status per agent and round; a round is complete when every
/// expected agent reported; its outcome is the bitmap of those that sent.
#[derive(Debug, Default)]
pub struct Statuses {
    n: usize,
    /// (step, round) → per agent: `None` (not yet) or `Some(sent)`.
    by_round: std::collections::BTreeMap<(u64, u32), Vec<Option<bool>>>,
}

/// A complete round: the outcome's bitmap, and the agents that reported
/// although they were not expected (no source of theirs sent in the round
/// before, so they cannot have sent: their status is refused).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoundOutcome {
    /// Bit `j` (word `j / 64`, bit `j % 64`): agent `j` (0-based) sent.
    pub bits: Vec<u64>,
    /// Statuses from agents not expected in this round (0-based ids).
    pub strays: Vec<usize>,
}

impl Statuses {
    /// No status yet, for `n` agents.
    pub fn new(n: usize) -> Statuses {
        Statuses {
            n,
            by_round: std::collections::BTreeMap::new(),
        }
    }

    /// Notes agent `j`'s status of `(k, round)`; `false` if it already sent
    /// one (a duplicate, refused).
    pub fn record(&mut self, j: usize, k: u64, round: u32, sent: bool) -> bool {
        let n = self.n;
        let st = self
            .by_round
            .entry((k, round))
            .or_insert_with(|| vec![None; n]);
        if st[j].is_some() {
            return false;
        }
        st[j] = Some(sent);
        true
    }

    /// The outcome of `(k, round)` once every agent in `expected` reported
    /// (`None`: not yet); the statuses of this round and earlier are then
    /// forgotten.
    pub fn complete(&mut self, k: u64, round: u32, expected: &[bool]) -> Option<RoundOutcome> {
        let n = self.n;
        let st = self
            .by_round
            .entry((k, round))
            .or_insert_with(|| vec![None; n]);
        if !st.iter().zip(expected).all(|(s, e)| s.is_some() || !e) {
            return None;
        }
        let mut bits = vec![0u64; n.div_ceil(64)];
        let mut strays = Vec::new();
        for (j, s) in st.iter().enumerate() {
            if !expected[j] {
                if s.is_some() {
                    strays.push(j);
                }
            } else if *s == Some(true) {
                bits[j / 64] |= 1 << (j % 64);
            }
        }
        self.by_round.retain(|key, _| *key > (k, round));
        Some(RoundOutcome { bits, strays })
    }

    /// The expected agents (0-based) whose status of `(k, round)` has not arrived.
    pub fn missing(&self, k: u64, round: u32, expected: &[bool]) -> Vec<usize> {
        let st = self.by_round.get(&(k, round));
        (0..self.n)
            .filter(|&j| expected[j] && st.is_none_or(|s| s[j].is_none()))
            .collect()
    }
}

/// The κ frame of a message (`None`: the wire format has no code for its
/// estimator, see [`estimator_code`]).
pub fn kappa_frame(m: &Message) -> Option<Frame> {
    Some(Frame {
        kind: Kind::Kappa,
        flag: estimator_code(m.estimator)?,
        sender: m.sender,
        step: m.step,
        round: m.round,
        words: m.payload.iter().map(|v| v.to_bits()).collect(),
    })
}

/// The message of a κ frame; refuses non-finite values and values beyond `bound`.
pub fn kappa_message(f: &Frame, bound: f64) -> Result<Message, Reject> {
    let estimator = match f.flag {
        0 => EstimatorKind::Zoh,
        1 => EstimatorKind::Ole,
        2 => EstimatorKind::Cle,
        c => return Err(Reject::Malformed(format!("unknown estimator code {c}"))),
    };
    let payload: Vec<f64> = f.words.iter().map(|w| f64::from_bits(*w)).collect();
    if let Some(v) = payload.iter().find(|v| !v.is_finite()) {
        return Err(Reject::Content(format!(
            "non-finite value {v} in the payload"
        )));
    }
    if let Some(v) = payload.iter().find(|v| v.abs() > bound) {
        return Err(Reject::Bound { value: *v, bound });
    }
    Ok(Message {
        sender: f.sender,
        step: f.step,
        round: f.round,
        estimator,
        payload,
    })
}

/// The estimator's code in a κ frame's flag (`None`: an estimator the library
/// added after this wire format, which cannot run over the network).
pub fn estimator_code(e: EstimatorKind) -> Option<u8> {
    match e {
        EstimatorKind::Zoh => Some(0),
        EstimatorKind::Ole => Some(1),
        EstimatorKind::Cle => Some(2),
        _ => None,
    }
}

/// The largest magnitude a κ value may have in this scenario:
/// `1e6 · max(1, |initial states|, |initial headings|, |references, also after
/// changes|, |disturbance values|)`. A closed loop that reaches it has diverged
/// by six orders of magnitude; a value beyond it is refused, never applied.
pub fn payload_bound(sc: &Scenario) -> f64 {
    let s = &sc.sim;
    let mut m: f64 = 1.0;
    let mut see = |v: f64| {
        if v.is_finite() {
            m = m.max(v.abs());
        }
    };
    s.initial_state.iter().flatten().for_each(|v| see(*v));
    s.initial_heading.iter().for_each(|v| see(*v));
    s.references.iter().flatten().for_each(|v| see(*v));
    s.reference_changes
        .iter()
        .flat_map(|(_, r)| r.iter().flatten())
        .for_each(|v| see(*v));
    s.disturbances.iter().for_each(|d| see(d.value));
    1e6 * m
}

/// Reads a run key file: its bytes without surrounding whitespace, at least 16.
pub fn read_key_file(path: &std::path::Path) -> Result<Vec<u8>, String> {
    let raw = std::fs::read(path)
        .map_err(|e| format!("--key-file {}: cannot read it: {e}", path.display()))?;
    let key = raw.trim_ascii().to_vec();
    if key.len() < 16 {
        return Err(format!(
            "--key-file {}: {} bytes; a run key needs at least 16 (e.g. `openssl rand -hex 32 > \
             run.key`)",
            path.display(),
            key.len()
        ));
    }
    Ok(key)
}

/// A fresh random run key (32 bytes from the OS, as 64 hex digits).
pub fn new_key() -> Result<String, String> {
    let mut k = [0u8; 32];
    getrandom::getrandom(&mut k).map_err(|e| format!("no randomness from the OS: {e}"))?;
    Ok(hex::encode(k))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame {
        Frame {
            kind: Kind::Status,
            flag: 1,
            sender: 4,
            step: 77,
            round: 2,
            words: vec![1, u64::MAX],
        }
    }

    #[test]
    fn frames_round_trip_and_every_field_is_bound() {
        let a = Auth::from_secret("r", b"0123456789abcdef");
        let b = a.seal(&frame());
        assert_eq!(a.open(&b, 4), Ok(frame()));
        // The wrong key, run, sender key or any flipped bit is refused.
        let other = Auth::from_secret("r", b"0123456789abcdeX");
        assert_eq!(other.open(&b, 4), Err(Reject::Auth));
        let other_run = Auth::from_secret("r2", b"0123456789abcdef");
        assert_eq!(other_run.open(&other_run.seal(&frame()), 4), Ok(frame()));
        assert_eq!(a.open(&other_run.seal(&frame()), 4), Err(Reject::Run));
        assert!(matches!(a.open(&b, 3), Err(Reject::Sender { .. })));
        for i in 0..b.len() {
            let mut c = b.clone();
            c[i] ^= 1;
            assert!(a.open(&c, 4).is_err(), "bit flip at byte {i} accepted");
        }
        assert!(matches!(a.open(b"ETFC", 0), Err(Reject::Malformed(_))));
        let mut v = b.clone();
        v[4] = 1;
        assert_eq!(a.open(&v, 4), Err(Reject::Version(1)));
        // The unauthenticated key is not the secret key.
        let u = Auth::unauthenticated("r");
        assert_eq!(u.open(&b, 4), Err(Reject::Auth));
        assert!(!u.authenticated() && a.authenticated());
    }

    #[test]
    fn kappa_values_are_bounded_and_finite() {
        let m = Message {
            sender: 1,
            step: 3,
            round: 0,
            estimator: EstimatorKind::Ole,
            payload: vec![0.5, -2.0],
        };
        assert_eq!(
            kappa_message(&kappa_frame(&m).unwrap(), 10.0),
            Ok(m.clone())
        );
        let big = Message {
            payload: vec![1e300, 0.0],
            ..m.clone()
        };
        assert!(matches!(
            kappa_message(&kappa_frame(&big).unwrap(), 10.0),
            Err(Reject::Bound { .. })
        ));
        let nan = Message {
            payload: vec![f64::NAN, 0.0],
            ..m
        };
        assert!(matches!(
            kappa_message(&kappa_frame(&nan).unwrap(), 10.0),
            Err(Reject::Content(_))
        ));
    }

    #[test]
    fn the_paper_bound_is_scenario_derived() {
        let sc = Scenario::paper();
        let b = payload_bound(&sc);
        assert!((1e6..1e9).contains(&b), "{b}");
    }

    #[test]
    fn lockstep_windows_take_this_step_from_its_round_and_round_0_of_the_next() {
        let at = (5, 2);
        assert!(in_lockstep_window(at, 3, 5, 2));
        assert!(in_lockstep_window(at, 3, 5, 3));
        assert!(
            !in_lockstep_window(at, 3, 5, 4),
            "a step has at most n + 1 rounds"
        );
        assert!(!in_lockstep_window(at, 3, 5, 1), "an earlier round");
        assert!(in_lockstep_window(at, 3, 6, 0));
        assert!(!in_lockstep_window(at, 3, 6, 1));
        assert!(!in_lockstep_window(at, 3, 4, 2));
        assert!(!in_current_step(at, 3, 6, 0));
        assert!(
            !in_lockstep_window((u64::MAX, 0), 3, 0, 0),
            "no wrap-around"
        );
    }

    #[test]
    fn statuses_complete_a_round_once_every_expected_agent_reported() {
        let mut s = Statuses::new(3);
        let expected = [true, false, true];
        assert!(s.record(0, 7, 1, true));
        assert!(!s.record(0, 7, 1, false), "one status per agent and round");
        assert!(
            s.record(1, 7, 1, true),
            "a stray is kept until the round completes"
        );
        assert_eq!(s.complete(7, 1, &expected), None);
        assert_eq!(s.missing(7, 1, &expected), vec![2]);
        assert!(s.record(2, 7, 1, false));
        assert!(s.record(0, 7, 2, true), "a later round waits");
        let o = s.complete(7, 1, &expected).expect("complete");
        assert_eq!(o.bits, vec![0b001]);
        assert_eq!(o.strays, vec![1]);
        assert!(s.record(0, 7, 1, true), "a completed round is forgotten");
        assert_eq!(s.missing(7, 2, &[true, false, false]), Vec::<usize>::new());
        // Nobody expected: the outcome is empty at once.
        let o = s.complete(8, 0, &[false; 3]).expect("complete");
        assert_eq!(o.bits, vec![0]);
    }
}
