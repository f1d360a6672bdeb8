//! `etfc launch --foxglove`: the live view of the agent processes while they
//! run.
//!
//! With a live view, the launcher sets [`TAP_ENV`] in its children's
//! environment. Each agent then publishes, after every step, one compact
//! *pose frame* on `etfc/<run>/v/<i>` (`i` 0-based, as the run's other keys):
//! an etfc frame ([`crate::protocol`], signed with the run's key like every
//! other frame of the run) of kind `Status` with round [`TAP_ROUND`], flag bit
//! 0 = sent at this step, bit 1 = θ outside Θ, and the payload words the f64
//! bits of its world position `p` (ny values) and heading φ. The publisher drops
//! rather than waits when congested and has a lower priority than the run's
//! own frames, so the agents never wait for the launcher or its viewers.
//!
//! The launcher (whose process hosts the run's Zenoh router) subscribes to
//! `etfc/<run>/v/*`; its callback only queues the bytes (dropping them when
//! the queue is full). Between its checks of the children it verifies the
//! frames ([`crate::protocol::Auth::open`]: tag, run, sender = key), gathers
//! them per step and, once every agent's frame of a step is in, shows that
//! step to the live view's observer (the same [`crate::mcap::RunRecorder`]
//! that `simulate --foxglove` feeds, through the same
//! [`etfc::simulation::Assembler`] that assembles the finished run), so the
//! viewer gets the same `SceneUpdate`, metrics and events as the recording.
//! Steps are shown in order; a step still incomplete when a later one is
//! complete (a dropped frame) is skipped.

use crate::commands::Failure;
use crate::protocol::{Auth, Frame, Kind};
use etfc::agent::StepRecord;
use etfc::metrics::Observer;
use etfc::scenario::Scenario;
use etfc::simulation::Assembler;
use std::collections::BTreeMap;
use std::sync::mpsc::{self, Receiver, TrySendError};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The environment variable that asks an agent for pose frames (`1`).
pub const TAP_ENV: &str = "ETFC_LIVE_TAP";

/// The round field of a pose frame (no round of the run reaches it).
pub const TAP_ROUND: u32 = u32::MAX;

/// Pose frames queued in the launcher before new ones are dropped.
const QUEUE: usize = 1 << 14;

/// Incomplete steps kept waiting for their last frames.
const PENDING: usize = 256;

/// The key that checks run `run`'s frames: its secret, or none
/// (unauthenticated: integrity only), as the agents read it.
pub fn auth(run: &str, secret: Option<&str>) -> Auth {
    match secret {
        Some(k) => Auth::from_secret(run, k.trim().as_bytes()),
        None => Auth::unauthenticated(run),
    }
}

/// Agent `id`'s (0-based) key of pose frames in run `run`.
pub fn key(run: &str, id: usize) -> String {
    format!("etfc/{run}/v/{id}")
}

/// Every agent's key of pose frames (a wildcard).
fn all_keys(run: &str) -> String {
    format!("etfc/{run}/v/*")
}

/// The pose frame of agent `id` at step `k`.
pub fn pose_frame(id: usize, k: u64, rec: &StepRecord) -> Frame {
    let mut words: Vec<u64> = rec.p.iter().map(|x| x.to_bits()).collect();
    words.push(rec.phi.to_bits());
    Frame {
        kind: Kind::Status,
        flag: u8::from(rec.sent) | (u8::from(rec.outside_theta) << 1),
        sender: id,
        step: k,
        round: TAP_ROUND,
        words,
    }
}

/// An agent's publisher of pose frames (declared only under [`TAP_ENV`]).
pub struct AgentTap<'s> {
    publisher: zenoh::pubsub::Publisher<'s>,
    auth: Auth,
    id: usize,
}

impl<'s> AgentTap<'s> {
    /// The tap of agent `id` (0-based) when the launcher asked for one.
    pub fn declare(
        session: &'s zenoh::Session,
        run: &str,
        id: usize,
        auth: &Auth,
    ) -> Result<Option<Self>, Failure> {
        if std::env::var_os(TAP_ENV).is_none_or(|v| v != "1") {
            return Ok(None);
        }
        let publisher = session
            .declare_publisher(key(run, id))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::DataLow)
            .wait()
            .map_err(|e| Failure::failed(format!("declaring the live view's publisher: {e}")))?;
        Ok(Some(AgentTap {
            publisher,
            auth: auth.clone(),
            id,
        }))
    }

    /// Publishes step `k`'s pose. A failure is ignored: the view is not
    /// worth stopping the run for.
    pub fn publish(&self, k: u64, rec: &StepRecord) {
        let _ = self
            .publisher
            .put(self.auth.seal(&pose_frame(self.id, k, rec)))
            .wait();
    }
}

/// One agent's pose at one step, as the launcher received it.
#[derive(Clone)]
struct Pose {
    sent: bool,
    outside: bool,
    /// World position (ny values).
    p: Vec<f64>,
    phi: f64,
}

/// A step whose frames are arriving.
struct Pending {
    poses: Vec<Option<Pose>>,
    have: usize,
}

/// Counters of the launcher's side of the live view.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct TapStats {
    /// Steps shown to the viewers while the agents ran.
    pub shown: u64,
    /// Steps skipped (a frame was dropped or came too late).
    pub skipped: u64,
    /// Frames refused (bad tag, run, sender, shape or step).
    pub refused: u64,
    /// Frames dropped because the launcher's queue was full.
    pub dropped: u64,
}

/// The launcher's side: subscribes to the pose frames of a run and shows each
/// complete step to an observer.
pub struct Tap<'a, 'o> {
    _sub: zenoh::pubsub::Subscriber<()>,
    rx: Receiver<(usize, Vec<u8>)>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    auth: Auth,
    n: usize,
    ny: usize,
    steps: u64,
    asm: Assembler<'a>,
    observer: &'o mut dyn Observer,
    pending: BTreeMap<u64, Pending>,
    /// The next step that may still be shown.
    next: u64,
    recs: Vec<StepRecord>,
    stats: TapStats,
}

impl<'a, 'o> Tap<'a, 'o> {
    /// Subscribes on `session` (the launcher's router) to run `run`'s pose
    /// frames, checked with `auth`.
    pub fn open(
        session: &zenoh::Session,
        run: &str,
        auth: Auth,
        sc: &'a Scenario,
        observer: &'o mut dyn Observer,
    ) -> Result<Self, Failure> {
        let n = sc.graph.n();
        let (tx, rx) = mpsc::sync_channel::<(usize, Vec<u8>)>(QUEUE);
        let dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let d = dropped.clone();
        let sub = session
            .declare_subscriber(all_keys(run))
            .callback(move |s| {
                let Some(id) = s
                    .key_expr()
                    .as_str()
                    .rsplit('/')
                    .next()
                    .and_then(|t| t.parse::<usize>().ok())
                    .filter(|&j| j < n)
                else {
                    return;
                };
                // Zenoh's thread only queues: never waits for the launcher.
                if let Err(TrySendError::Full(_)) =
                    tx.try_send((id, s.payload().to_bytes().into_owned()))
                {
                    d.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| Failure::failed(format!("subscribing to the agents' poses: {e}")))?;
        let ny = sc.model.ny();
        let zeros = vec![0.0; ny];
        let blank = StepRecord {
            sent: false,
            p: zeros.clone(),
            phi: 0.0,
            ztil: zeros.clone(),
            zeta: zeros.clone(),
            p_hat: zeros.clone(),
            zeta_hat: zeros,
            error_sq: 0.0,
            eta_hat_sq: 0.0,
            outside_theta: false,
        };
        Ok(Tap {
            _sub: sub,
            rx,
            dropped,
            auth,
            n,
            ny,
            steps: sc.sim.steps(sc.model.ts) as u64,
            asm: Assembler::new(&sc.model, &sc.graph, &sc.sim, &sc.design.loop_parameters()),
            observer,
            pending: BTreeMap::new(),
            next: 0,
            recs: vec![blank; n],
            stats: TapStats::default(),
        })
    }

    /// Handles the frames that arrive within `wait` and shows the steps
    /// they complete (in place of the launcher's pause between its checks of
    /// the children).
    pub fn pump(&mut self, wait: Duration) {
        let end = Instant::now() + wait;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(f) => self.take(f),
                Err(_) => return,
            }
        }
    }

    /// Handles whatever is still queued (the agents finished), unsubscribes
    /// and returns the counters.
    pub fn finish(mut self) -> TapStats {
        while let Ok(f) = self.rx.try_recv() {
            self.take(f);
        }
        TapStats {
            dropped: self.dropped.load(std::sync::atomic::Ordering::Relaxed),
            ..self.stats
        }
    }

    fn take(&mut self, (id, bytes): (usize, Vec<u8>)) {
        let Some((k, pose)) = decode(&self.auth, id, &bytes, self.ny, self.steps) else {
            self.stats.refused += 1;
            return;
        };
        if k < self.next {
            return;
        }
        let n = self.n;
        let step = self.pending.entry(k).or_insert_with(|| Pending {
            poses: vec![None; n],
            have: 0,
        });
        if step.poses[id].replace(pose).is_none() {
            step.have += 1;
        }
        if step.have == n {
            self.show_through(k);
        } else if self.pending.len() > PENDING {
            // Give up on the oldest incomplete step.
            if let Some((&old, _)) = self.pending.iter().next() {
                self.pending.remove(&old);
                self.stats.skipped += 1;
                self.next = self.next.max(old + 1);
            }
        }
    }

    /// Shows complete step `k`, skipping the incomplete ones before it.
    fn show_through(&mut self, k: u64) {
        let earlier: Vec<u64> = self.pending.range(..k).map(|(&s, _)| s).collect();
        for s in earlier {
            self.pending.remove(&s);
            self.stats.skipped += 1;
        }
        let Some(step) = self.pending.remove(&k) else {
            return;
        };
        for (rec, pose) in self.recs.iter_mut().zip(step.poses) {
            // Complete: every agent's pose is in.
            let Some(pose) = pose else { return };
            rec.sent = pose.sent;
            rec.outside_theta = pose.outside;
            rec.p = pose.p;
            rec.phi = pose.phi;
        }
        self.asm.step(k as usize, &self.recs, self.observer);
        self.stats.shown += 1;
        self.next = k + 1;
    }
}

/// Checks a pose frame that arrived on agent `id`'s key (a run of `steps`
/// steps, `ny` outputs): its step and the pose.
fn decode(auth: &Auth, id: usize, bytes: &[u8], ny: usize, steps: u64) -> Option<(u64, Pose)> {
    let f = auth.open(bytes, id).ok()?;
    if f.kind != Kind::Status
        || f.round != TAP_ROUND
        || f.flag > 3
        || f.step >= steps
        || f.words.len() != ny + 1
    {
        return None;
    }
    let p: Vec<f64> = f.words[..ny].iter().map(|w| f64::from_bits(*w)).collect();
    let phi = f64::from_bits(f.words[ny]);
    if !(p.iter().all(|x| x.is_finite()) && phi.is_finite()) {
        return None;
    }
    Some((
        f.step,
        Pose {
            sent: f.flag & 1 == 1,
            outside: f.flag & 2 == 2,
            p,
            phi,
        },
    ))
}

/// The note printed after a launch with a live view.
pub fn summary(s: &TapStats) -> String {
    format!(
        "live view: {} steps shown while the agents ran ({} skipped, {} frames refused, {} \
         dropped)",
        s.shown, s.skipped, s.refused, s.dropped
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(p: &[f64], phi: f64, sent: bool) -> StepRecord {
        StepRecord {
            sent,
            p: p.to_vec(),
            phi,
            ztil: vec![0.0; 2],
            zeta: vec![0.0; 2],
            p_hat: vec![0.0; 2],
            zeta_hat: vec![0.0; 2],
            error_sq: 0.0,
            eta_hat_sq: 0.0,
            outside_theta: false,
        }
    }

    #[test]
    fn a_pose_frame_round_trips_and_others_are_refused() {
        let a = auth("run1", Some("a run key of 16 bytes or more"));
        let f = a.seal(&pose_frame(2, 7, &record(&[1.5, -2.0], 0.25, true)));
        let (k, pose) = decode(&a, 2, &f, 2, 100).expect("a pose");
        assert_eq!(k, 7);
        assert_eq!(pose.p, vec![1.5, -2.0]);
        assert_eq!(pose.phi, 0.25);
        assert!(pose.sent && !pose.outside);
        // Signed with another key, on another agent's key, past the last
        // step, of another size.
        let other = auth("run1", Some("another key, also long enough"));
        assert!(decode(&other, 2, &f, 2, 100).is_none());
        assert!(decode(&auth("run1", None), 2, &f, 2, 100).is_none());
        assert!(decode(&a, 1, &f, 2, 100).is_none());
        assert!(decode(&a, 2, &f, 2, 7).is_none());
        assert!(decode(&a, 2, &f, 3, 100).is_none());
        // The run's own status frame of that step is no pose.
        let st = a.seal(&Frame::status(2, 7, 0, true));
        assert!(decode(&a, 2, &st, 2, 100).is_none());
        // A non-finite pose is refused.
        let nan = a.seal(&pose_frame(2, 7, &record(&[f64::NAN, 0.0], 0.0, false)));
        assert!(decode(&a, 2, &nan, 2, 100).is_none());
    }
}
