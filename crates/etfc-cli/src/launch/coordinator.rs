//! The lockstep coordinator of `etfc launch`, inside the launcher's own Zenoh
//! router.
//!
//! Hand-started agents are coordinated by agent 1 (`crate::net`). Under
//! `launch` that costs a hop per frame: every status went agent → router →
//! agent 1 and every outcome agent 1 → router → agents. Here the coordinator
//! is a set of subscribers of the router's own session: a status is handled
//! in the router as it arrives (no forwarding, no extra process woken) and an
//! outcome leaves the router once, to every agent. The agents are started
//! with `--external-coordinator`, so agent 1 behaves like the others.
//!
//! The rules are agent 1's (`crate::net`): the go once every agent's hello
//! says it is ready; per round the statuses of the agents that could send
//! (all in round 0, later only those that have not sent in this step and
//! heard a source send in the round before), then the outcome — the bitmap of
//! those that sent; the step ends with a round nobody sent in; the done once
//! every agent is done or gone. Every frame is checked as the agents check
//! theirs: the tag, the sender bound to its key, kind and size, the window
//! of steps and rounds, one status per agent and round.

use crate::commands::Failure;
use crate::net::Mode;
use crate::protocol::{self, Auth, Channel, Frame, Keys, Kind};
use etfc::agent::Agent;
use etfc::estimator::EstimatorKind;
use etfc::scenario::Scenario;
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// The coordinator; it runs as long as this value lives.
pub struct Coordinator {
    state: Arc<Mutex<State>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

/// Where the coordinator's frames go: `c` (to all) and agent by agent
/// (`c/<id>`: a round's outcome goes only to the agents it concerns).
struct Wires {
    auth: Auth,
    out: zenoh::pubsub::Publisher<'static>,
    to: Vec<zenoh::pubsub::Publisher<'static>>,
}

/// What the coordinator knows.
struct State {
    n: usize,
    steps: u64,
    mode: Mode,
    /// Frames to publish: to all (`None`) or to one agent.
    outbox: Vec<(Option<usize>, Frame)>,
    /// Every agent's sources (lockstep).
    sources: Vec<Vec<usize>>,
    hello: Vec<Option<u64>>,
    ready: Vec<bool>,
    go_sent: bool,
    /// The round being collected.
    k: u64,
    round: u32,
    /// Who must report in it; who has sent in this step.
    expected: Vec<bool>,
    sent_by: Vec<bool>,
    statuses: protocol::Statuses,
    done: Vec<bool>,
    gone: Vec<bool>,
    finished: bool,
    /// Frames refused (foreign, malformed, outside the window, duplicates),
    /// named when a run fails.
    rejected: u64,
    /// The first publishing error, if any.
    error: Option<String>,
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

impl State {
    /// A coordinator of `n` agents with these sources, before any frame.
    fn new(n: usize, steps: u64, mode: Mode, sources: Vec<Vec<usize>>) -> State {
        State {
            n,
            steps,
            mode,
            outbox: Vec::new(),
            sources,
            hello: vec![None; n],
            ready: vec![false; n],
            go_sent: false,
            k: 0,
            round: 0,
            expected: vec![true; n],
            sent_by: vec![false; n],
            statuses: protocol::Statuses::new(n),
            done: vec![false; n],
            gone: vec![false; n],
            finished: false,
            rejected: 0,
            error: None,
        }
    }

    fn publish(&mut self, f: Frame) {
        self.outbox.push((None, f));
    }

    /// Publishes the outbox (in order, each frame signed once).
    fn flush(&mut self, w: &Wires) {
        let mut sealed: Option<(Frame, Vec<u8>)> = None;
        for (to, f) in std::mem::take(&mut self.outbox) {
            let bytes = match &sealed {
                Some((g, b)) if *g == f => b.clone(),
                _ => {
                    let b = w.auth.seal(&f);
                    sealed = Some((f, b.clone()));
                    b
                }
            };
            let r = match to {
                None => w.out.put(bytes).wait(),
                Some(i) => w.to[i].put(bytes).wait(),
            };
            if let Err(e) = r {
                self.error.get_or_insert_with(|| e.to_string());
            }
        }
    }

    /// The outcome of a round in which someone sent, to the agents it
    /// concerns: those that sent (they apply their own message) and those
    /// that receive from one of them. For any other agent the round changes
    /// nothing (`Agent::deliver` of nothing), so it waits for the next
    /// outcome that concerns it, or the step's end (an empty outcome, to all).
    fn publish_to_concerned(&mut self, f: Frame, bit: &dyn Fn(usize) -> bool) {
        for i in 0..self.n {
            if bit(i) || self.sources[i].iter().any(|&j| bit(j)) {
                self.outbox.push((Some(i), f.clone()));
            }
        }
    }

    fn on_hello(&mut self, f: &Frame) {
        let j = f.sender;
        match self.hello[j] {
            // A second process with this id: the agents stop themselves.
            Some(h) if h != f.words[0] => return,
            _ => self.hello[j] = Some(f.words[0]),
        }
        self.ready[j] |= f.flag == 1;
        if !self.go_sent && self.ready.iter().all(|r| *r) {
            self.go_sent = true;
            let at = unix_ns().saturating_add(if self.mode == Mode::Realtime {
                // Time for the go to reach everyone before the first tick.
                200_000_000
            } else {
                0
            });
            self.publish(Frame::go(0, at));
        }
    }

    fn on_status(&mut self, f: &Frame) {
        let j = f.sender;
        if f.kind == Kind::Done {
            if f.step == self.steps {
                self.done[j] = true;
                self.maybe_finish();
            } else {
                self.rejected += 1;
            }
            return;
        }
        let in_window = protocol::in_lockstep_window((self.k, self.round), self.n, f.step, f.round);
        if self.mode != Mode::Lockstep || self.k >= self.steps || !in_window {
            self.rejected += 1;
            return;
        }
        if !self.statuses.record(j, f.step, f.round, f.flag == 1) {
            self.rejected += 1;
            return;
        }
        self.advance();
    }

    /// Publishes the outcome of every round that is complete.
    fn advance(&mut self) {
        while self.k < self.steps {
            let (k, round) = (self.k, self.round);
            // Complete when every expected agent reported (at once when
            // nobody can send in this round: its outcome is then empty).
            let Some(o) = self.statuses.complete(k, round, &self.expected) else {
                return;
            };
            // Statuses of agents no source made a candidate are refused.
            self.rejected += o.strays.len() as u64;
            let bits = o.bits;
            let bit = |j: usize| bits[j / 64] >> (j % 64) & 1 == 1;
            let frame = Frame::outcome(0, k, round, bits.clone());
            if bits.iter().all(|w| *w == 0) {
                self.publish(frame);
            } else {
                self.publish_to_concerned(frame, &bit);
            }
            if bits.iter().all(|w| *w == 0) {
                self.k += 1;
                self.round = 0;
                self.expected.fill(true);
                self.sent_by.fill(false);
            } else {
                for (j, s) in self.sent_by.iter_mut().enumerate() {
                    *s |= bit(j);
                }
                for (i, e) in self.expected.iter_mut().enumerate() {
                    *e = !self.sent_by[i] && self.sources[i].iter().any(|&j| bit(j));
                }
                match round.checked_add(1).filter(|r| *r as usize <= self.n) {
                    Some(r) => self.round = r,
                    // The agents stop with "too many rounds" themselves.
                    None => return,
                }
            }
        }
    }

    fn maybe_finish(&mut self) {
        if !self.finished && (0..self.n).all(|j| self.done[j] || self.gone[j]) {
            self.finished = true;
            self.publish(Frame::done(0, self.steps));
        }
    }
}

/// A failure of the coordinator's Zenoh session.
fn zerr(what: &str, err: zenoh::Error) -> Failure {
    Failure::failed(format!("zenoh: the launcher's coordinator: {what}: {err}"))
}

impl Wires {
    /// The publishers on `c` and on each `c/<id>` of the `n` agents.
    fn declare(
        session: &zenoh::Session,
        keys: &Keys,
        n: usize,
        auth: Auth,
    ) -> Result<Wires, Failure> {
        let publisher = |key: String| {
            session
                .declare_publisher(key)
                .congestion_control(CongestionControl::Block)
                .express(true)
                .wait()
                .map_err(|err| zerr("declaring the publisher", err))
        };
        let out = publisher(keys.of(Channel::Coordinator, 0))?;
        let to = (0..n)
            .map(|i| publisher(keys.coordinator_to(i)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Wires { auth, out, to })
    }
}

impl Coordinator {
    /// Starts coordinating run `run` (agents of `sc` with estimator `e`, in
    /// `mode`) on the router's `session`, before any agent starts.
    pub fn start(
        session: &zenoh::Session,
        run: &str,
        auth: Auth,
        sc: &Scenario,
        e: EstimatorKind,
        mode: Mode,
    ) -> Result<Coordinator, Failure> {
        let n = sc.graph.n();
        let keys = Keys::new(run);
        let wires = Arc::new(Wires::declare(session, &keys, n, auth.clone())?);
        let state = Arc::new(Mutex::new(State::new(
            n,
            sc.sim.steps(sc.model.ts) as u64,
            mode,
            (0..n).map(|i| Agent::sources_of(&sc.graph, e, i)).collect(),
        )));
        let id_of = move |key: &str| {
            key.rsplit('/')
                .next()
                .and_then(|s| s.parse::<usize>().ok())
                .filter(|&j| j < n)
        };
        let mut subs = Vec::new();
        for ch in [Channel::Hello, Channel::Status] {
            let (st, auth, w) = (state.clone(), auth.clone(), wires.clone());
            let sub = session
                .declare_subscriber(keys.all(ch))
                .callback(move |s| {
                    let Some(j) = id_of(s.key_expr().as_str()) else {
                        return;
                    };
                    let bytes = s.payload().to_bytes();
                    let mut st = st.lock().expect("coordinator");
                    match auth
                        .open(&bytes, j)
                        .and_then(|f| protocol::admissible(ch, &f, 0, 0).map(|_| f))
                    {
                        Ok(f) if ch == Channel::Hello => st.on_hello(&f),
                        Ok(f) => st.on_status(&f),
                        Err(_) => st.rejected += 1,
                    }
                    st.flush(&w);
                })
                .wait()
                .map_err(|err| zerr("subscribing", err))?;
            subs.push(sub);
        }
        let (st, w) = (state.clone(), wires.clone());
        let alive = session
            .liveliness()
            .declare_subscriber(keys.alive_all())
            .history(true)
            .callback(move |s| {
                if s.kind() == SampleKind::Delete {
                    if let Some(j) = id_of(s.key_expr().as_str()) {
                        let mut st = st.lock().expect("coordinator");
                        st.gone[j] = true;
                        st.maybe_finish();
                        st.flush(&w);
                    }
                }
            })
            .wait()
            .map_err(|err| zerr("subscribing to liveliness", err))?;
        subs.push(alive);
        Ok(Coordinator { state, _subs: subs })
    }

    /// What the coordinator was waiting for, if the run did not finish: the
    /// agents whose status (or hello, or done) it had not received.
    pub fn waiting_for(&self) -> Option<String> {
        let st = self.state.lock().ok()?;
        let what = Self::waiting(&st)?;
        Some(if st.rejected > 0 {
            format!("{what} ({} frames refused by it)", st.rejected)
        } else {
            what
        })
    }

    fn waiting(st: &State) -> Option<String> {
        let list = |v: Vec<usize>| {
            let ids: Vec<String> = v.iter().map(|j| (j + 1).to_string()).collect();
            if ids.len() <= 10 {
                ids.join(", ")
            } else {
                format!("{}, … ({} in all)", ids[..10].join(", "), ids.len())
            }
        };
        if let Some(e) = &st.error {
            return Some(format!("the launcher's coordinator could not publish: {e}"));
        }
        if !st.go_sent {
            let missing: Vec<usize> = (0..st.n).filter(|&j| !st.ready[j]).collect();
            return Some(format!(
                "the launcher's coordinator never heard agents {} ready",
                list(missing)
            ));
        }
        if st.mode == Mode::Lockstep && st.k < st.steps {
            let missing = st.statuses.missing(st.k, st.round, &st.expected);
            return Some(format!(
                "the launcher's coordinator was waiting for the status of agents {} \
                 (step {}, round {})",
                list(missing),
                st.k,
                st.round
            ));
        }
        if !st.finished {
            let missing: Vec<usize> = (0..st.n).filter(|&j| !st.done[j] && !st.gone[j]).collect();
            return Some(format!(
                "the launcher's coordinator was waiting for the done of agents {}",
                list(missing)
            ));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path 1 – 2 – 3 (0-based sources), two steps, every agent ready.
    fn path() -> State {
        let mut st = State::new(3, 2, Mode::Lockstep, vec![vec![1], vec![0, 2], vec![1]]);
        for j in 0..3 {
            st.on_hello(&Frame::hello(j, true, 7 + j as u64));
        }
        let go: Vec<_> = st.outbox.drain(..).collect();
        assert_eq!(go.len(), 1);
        assert!(go[0].0.is_none() && go[0].1.kind == Kind::Go);
        st
    }

    fn status(st: &mut State, j: usize, k: u64, round: u32, sent: bool) {
        st.on_status(&Frame::status(j, k, round, sent));
    }

    #[test]
    fn the_go_waits_for_every_agent_ready() {
        let mut st = State::new(2, 1, Mode::Lockstep, vec![vec![1], vec![0]]);
        st.on_hello(&Frame::hello(0, true, 1));
        st.on_hello(&Frame::hello(1, false, 2));
        assert!(st.outbox.is_empty());
        assert!(Coordinator::waiting(&st)
            .unwrap()
            .contains("agents 2 ready"));
        st.on_hello(&Frame::hello(1, true, 2));
        assert_eq!(st.outbox.len(), 1);
    }

    #[test]
    fn an_outcome_goes_to_the_agents_it_concerns_and_the_end_to_all() {
        let mut st = path();
        status(&mut st, 0, 0, 0, true);
        status(&mut st, 1, 0, 0, false);
        assert!(st.outbox.is_empty(), "agent 3 has not reported round 0");
        status(&mut st, 2, 0, 0, false);
        // Agent 1 sent: it and agent 2 (which receives from it) get the outcome.
        let out: Vec<_> = st.outbox.drain(..).collect();
        let to: Vec<_> = out.iter().map(|(t, _)| *t).collect();
        assert_eq!(to, [Some(0), Some(1)]);
        assert!(out.iter().all(|(_, f)| f.kind == Kind::Outcome
            && (f.step, f.round) == (0, 0)
            && f.words == [1]));
        // Round 1: only agent 2 can fire; agent 3's status is refused.
        status(&mut st, 2, 0, 1, false);
        assert!(st.outbox.is_empty());
        assert!(Coordinator::waiting(&st)
            .unwrap()
            .contains("agents 2 (step 0, round 1)"));
        status(&mut st, 1, 0, 1, false);
        let out: Vec<_> = st.outbox.drain(..).collect();
        assert_eq!(out.len(), 1);
        assert!(out[0].0.is_none());
        assert_eq!((out[0].1.step, out[0].1.round), (0, 1));
        assert_eq!(out[0].1.words, [0]);
        assert_eq!(st.rejected, 1);
        assert_eq!((st.k, st.round), (1, 0));
    }

    #[test]
    fn a_round_nobody_can_send_in_ends_the_step_at_once() {
        let mut st = path();
        // Agents 1 and 2 both send in round 0: agent 3 is the only candidate.
        status(&mut st, 0, 0, 0, true);
        status(&mut st, 1, 0, 0, true);
        status(&mut st, 2, 0, 0, false);
        st.outbox.clear();
        status(&mut st, 2, 0, 1, true);
        // Round 1's outcome to agents 2 and 3; round 2 has no candidate
        // (everyone who hears agent 3 has sent): the end follows at once.
        let out: Vec<_> = st.outbox.drain(..).collect();
        let to: Vec<_> = out.iter().map(|(t, f)| (*t, f.round, f.words[0])).collect();
        assert_eq!(to, [(Some(1), 1, 4), (Some(2), 1, 4), (None, 2, 0)]);
        assert_eq!((st.k, st.round), (1, 0));
    }

    #[test]
    fn duplicates_and_statuses_outside_the_window_are_refused() {
        let mut st = path();
        status(&mut st, 0, 0, 0, false);
        status(&mut st, 0, 0, 0, true);
        status(&mut st, 1, 5, 0, true);
        status(&mut st, 1, u64::MAX, u32::MAX, true);
        assert_eq!(st.rejected, 3);
        assert!(st.outbox.is_empty());
        st.on_status(&Frame::done(1, 1));
        assert_eq!(st.rejected, 4, "a done before the last step");
    }

    #[test]
    fn the_done_goes_out_when_every_agent_is_done_or_gone() {
        let mut st = path();
        st.on_status(&Frame::done(0, 2));
        st.on_status(&Frame::done(1, 2));
        assert!(st.outbox.is_empty());
        st.gone[2] = true;
        st.maybe_finish();
        assert_eq!(st.outbox.len(), 1);
        assert_eq!(st.outbox[0].1.kind, Kind::Done);
    }
}
