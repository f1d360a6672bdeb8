//! One agent with only local information (paper §III): its own plant, its copies
//! of its neighbors' estimates (of the whole network for the CLE), its trigger
//! (eq. (ETC)) and its controller (eq. (7)).
//!
//! This is the unit the networked runtime runs as a process, and the one the
//! simulator runs when messages can be lost or delayed ([`crate::faults`]). It
//! calls the same per-agent arithmetic as the vectorized simulator, in the same
//! order, so that without faults an agent-by-agent run equals
//! [`crate::simulation::simulate`] bit for bit (tested).
//!
//! Size: just over 800 lines: one agent's state machine (steps, messages, κ,
//! the faults' delays) is one concept; the wire format lives in `protocol`.
//!
//! A step `k` in lockstep:
//! 1. [`Agent::begin_step`]: apply delayed messages due now, measure, test the
//!    trigger on the predictions; maybe return a message `κ`;
//! 2. [`Agent::deliver`], once per trigger round, with the round's messages
//!    from neighbors: update the estimates and `η̂`, and (fixpoint mode) retest;
//!    maybe return a message for the next round. Rounds continue while any agent
//!    of the network sent in the last one;
//! 3. [`Agent::end_step`]: the estimator's predictions for `k + 1` and the plant
//!    update; returns what the agent records of step `k`.

use crate::config::{LoopParameters, SimConfig};
use crate::error::{Divergence, Error, Result};
use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::kernel::{
    err2, sq, trig_of, Eval, Laplacian, PlantInput, PlantState, PredictInput, PredictOutput,
    Scratch,
};
use crate::model::LpvModel;
use crate::trigger::{violated, TriggerMode};
use serde::{Deserialize, Serialize};

/// A trigger message `κ^j` (paper §III-C): what agent `j` sends when its trigger fires.
/// (Its wire format is the networked runtime's, in the CLI's `protocol` module.)
///
/// Payload by estimator: ZOH `p^j` (world output); OLE `x^j, θ^j, φ^j`; CLE
/// `x^j, θ^j, ζ^j, φ^j` (`φ` only with a rotating frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Sending agent (0-based).
    pub sender: usize,
    /// Step `k` at which it was sent.
    pub step: u64,
    /// Trigger round within the step (0: the first test).
    pub round: u32,
    /// The estimator the sender runs.
    pub estimator: EstimatorKind,
    /// The payload, in the order above.
    pub payload: Vec<f64>,
}

/// Why a message was refused (it is then dropped and counted, never applied).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Reject {
    /// The sender is not a neighbor of the receiver.
    #[error("agent {sender} is not a neighbor of agent {receiver}")]
    NotNeighbor {
        /// Sender (1-based).
        sender: usize,
        /// Receiver (1-based).
        receiver: usize,
    },
    /// The sender runs another estimator.
    #[error("message of the {got} estimator, but this network runs {expected}")]
    Estimator {
        /// What the message says.
        got: EstimatorKind,
        /// What the receiver runs.
        expected: EstimatorKind,
    },
    /// Wrong payload length.
    #[error("payload of {got} values, expected {expected}")]
    Size {
        /// Received length.
        got: usize,
        /// Expected length.
        expected: usize,
    },
    /// NaN or infinity in the payload.
    #[error("non-finite value in the payload")]
    NonFinite,
}

/// What one agent records of one step (before its plant update).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Whether the agent sent at this step.
    pub sent: bool,
    /// World output `p^i`.
    pub p: Vec<f64>,
    /// Heading `φ^i`.
    pub phi: f64,
    /// Filter state `z̃^i`.
    pub ztil: Vec<f64>,
    /// Integrator `ζ^i`.
    pub zeta: Vec<f64>,
    /// The agent's own post-message estimate `p̂^i` (what it believes others hold).
    pub p_hat: Vec<f64>,
    /// Its own `ζ̂^i`.
    pub zeta_hat: Vec<f64>,
    /// `e'e` with the post-message estimate.
    pub error_sq: f64,
    /// `η̂'η̂`.
    pub eta_hat_sq: f64,
    /// Whether `θ^i ∉ Θ`.
    pub outside_theta: bool,
}

/// One agent's state and its copies of what it knows of others.
pub struct Agent<'a> {
    id: usize,
    cfg: &'a SimConfig,
    lp: LoopParameters,
    estimator: EstimatorKind,
    ev: Eval<'a>,
    lap: Laplacian<'a>,
    sc: Scratch,
    dims: (usize, usize, usize, usize, usize),
    frame: bool,
    /// Agents it holds estimates of (sorted): itself and its neighbors (CLE: all).
    known: Vec<usize>,
    /// Position of agent `j` in `known` (usize::MAX: not known); length N.
    pos: Vec<usize>,
    me: usize,
    /// Whether it keeps every row of `L(r − p̂)` (CLE) or only its own.
    all_rows: bool,
    // True state and this step's measurements.
    x: Vec<f64>,
    phi: f64,
    zeta: Vec<f64>,
    ztil: Vec<f64>,
    alpha: Vec<f64>,
    u: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
    trig: (f64, f64),
    outside: bool,
    w: Vec<f64>,
    w_active: bool,
    windows: Vec<(usize, usize)>,
    changes: Vec<(f64, Vec<Vec<f64>>)>,
    next_change: usize,
    /// References of the known agents (world frame).
    r: Vec<f64>,
    // Estimates of the known agents.
    p_hat: Vec<f64>,
    x_hat: Vec<f64>,
    phi_hat: Vec<f64>,
    zeta_hat: Vec<f64>,
    /// The predictions `·̃` of the known agents for the current step.
    til: Predicted,
    got: Vec<bool>,
    got_trig: Vec<(f64, f64)>,
    /// Rows of `Σ_j L_ij (r^j − p̂^j)` (world frame): all known (CLE) or own only.
    lap_hat: Vec<f64>,
    v: Vec<f64>,
    sent: bool,
    own_pending: bool,
    step: u64,
    events: u64,
}

impl<'a> Agent<'a> {
    /// Agent `id` (0-based) of the network, at its initial state.
    ///
    /// The model, gains and configuration are validated as by `simulate`;
    /// exogenous signals (the `verify` ℓ2 test) are not supported here.
    // Size: about 140 lines, one assignment per field of the state (the initial predictions
    // included); cutting it would scatter the fields over helpers that each need most of them.
    pub fn new(
        id: usize,
        model: &'a LpvModel,
        graph: &'a Graph,
        gains: &'a Gains,
        cfg: &'a SimConfig,
        lp: &LoopParameters,
        estimator: EstimatorKind,
    ) -> Result<Self> {
        model.validate()?;
        gains.validate_for(model)?;
        cfg.validate(model, graph, estimator)?;
        lp.validate()?;
        let n = graph.n();
        if id >= n {
            return Err(Error::Simulation(format!(
                "agent {} does not exist (agents are 1..{n})",
                id + 1
            )));
        }
        if cfg.faults.age_delayed && estimator == EstimatorKind::Cle {
            return Err(Error::Simulation(
                "faults.age_delayed: the closed-loop estimator's prediction of an agent needs \
                 the receiver's past estimates of the whole network, which an agent does not \
                 keep; ageing is for the zoh and ole estimators"
                    .into(),
            ));
        }
        if cfg.exogenous.is_some() {
            return Err(Error::Simulation(
                "exogenous signals are for the network simulator only, not for agents".into(),
            ));
        }
        let (nx, ny, nu, nw, ns) = (
            model.nx(),
            model.ny(),
            model.nu(),
            model.nw(),
            model.n_vertices(),
        );
        let all_rows = estimator == EstimatorKind::Cle;
        let mut known: Vec<usize> = if all_rows {
            (0..n).collect()
        } else {
            graph.neighbors(id).map(|(j, _)| j).collect()
        };
        known.push(id);
        known.sort_unstable();
        known.dedup();
        let mut pos = vec![usize::MAX; n];
        for (q, &j) in known.iter().enumerate() {
            pos[j] = q;
        }
        let m = known.len();
        let frame = model.has_frame();
        let gather = |rows: &[Vec<f64>]| -> Vec<f64> {
            known
                .iter()
                .flat_map(|&j| rows[j].iter().copied())
                .collect()
        };
        let x_known = gather(&cfg.initial_state);
        let phi_known: Vec<f64> = known
            .iter()
            .map(|&j| if frame { cfg.initial_heading[j] } else { 0.0 })
            .collect();
        let mut ev = Eval::new(model, gains, cfg.controller);
        let mut sc = Scratch::new(model);
        let mut alpha = vec![0.0; ns];
        // Initial predictions equal the true initial states (known to all; no message).
        let mut p_til = vec![0.0; m * ny];
        let mut trig_til = vec![(1.0, 0.0); m];
        for q in 0..m {
            let xq = &x_known[q * nx..(q + 1) * nx];
            let mut y = vec![0.0; ny];
            let mut u = vec![0.0; nu];
            let (tr, _) = ev.measure(
                xq,
                &vec![0.0; ny],
                phi_known[q],
                frame,
                &mut alpha,
                &mut sc,
                &mut u,
                &mut y,
                &mut p_til[q * ny..(q + 1) * ny],
            );
            trig_til[q] = tr;
        }
        let mut changes = cfg.reference_changes.clone();
        changes.sort_by(|a, b| a.0.total_cmp(&b.0));
        let me = pos[id];
        Ok(Agent {
            id,
            cfg,
            lp: *lp,
            estimator,
            lap: Laplacian::new(graph, ny),
            sc,
            dims: (nx, ny, nu, nw, ns),
            frame,
            pos,
            me,
            all_rows,
            x: cfg.initial_state[id].clone(),
            phi: phi_known[me],
            zeta: vec![0.0; ny],
            ztil: vec![0.0; ny],
            alpha,
            u: vec![0.0; nu],
            y: vec![0.0; ny],
            p: vec![0.0; ny],
            trig: (1.0, 0.0),
            outside: false,
            w: vec![0.0; nw],
            w_active: false,
            windows: cfg.disturbance_windows(model.ts),
            changes,
            next_change: 0,
            r: gather(&cfg.references),
            p_hat: p_til.clone(),
            x_hat: x_known.clone(),
            phi_hat: phi_known.clone(),
            zeta_hat: vec![0.0; m * ny],
            til: Predicted {
                p: p_til,
                x: x_known,
                phi: phi_known,
                zeta: vec![0.0; m * ny],
                trig: trig_til,
            },
            got: vec![false; m],
            got_trig: vec![(1.0, 0.0); m],
            lap_hat: vec![0.0; if all_rows { m * ny } else { ny }],
            v: vec![0.0; m * ny],
            sent: false,
            own_pending: false,
            step: 0,
            events: 0,
            known,
            ev,
        })
    }

    /// This agent's index (0-based).
    pub fn id(&self) -> usize {
        self.id
    }

    /// The agents whose messages it needs (sorted, without itself).
    pub fn sources(&self) -> Vec<usize> {
        self.known
            .iter()
            .copied()
            .filter(|&j| j != self.id)
            .collect()
    }

    /// The agents whose messages agent `id` needs with `estimator` (sorted,
    /// without `id`): what [`Agent::sources`] returns for that agent, known
    /// from the graph alone (the networked coordinator uses it to tell which
    /// agents can send in a trigger round).
    pub fn sources_of(graph: &Graph, estimator: EstimatorKind, id: usize) -> Vec<usize> {
        let mut known: Vec<usize> = if estimator == EstimatorKind::Cle {
            (0..graph.n()).collect()
        } else {
            graph.neighbors(id).map(|(j, _)| j).collect()
        };
        known.sort_unstable();
        known.dedup();
        known.retain(|&j| j != id);
        known
    }

    /// Messages sent so far.
    pub fn events(&self) -> u64 {
        self.events
    }

    /// The step the agent is at.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// The payload length of this network's messages.
    pub fn payload_len(&self) -> usize {
        let (nx, ny, ..) = self.dims;
        let nt = self.ev.ntheta();
        self.estimator.message_len(nx, ny, nt, self.frame)
    }

    /// Checks a received message: format already parsed; sender a neighbor,
    /// same estimator, payload size. Invalid messages must be dropped.
    pub fn check(&self, m: &Message) -> std::result::Result<(), Reject> {
        if m.sender >= self.pos.len() || m.sender == self.id || self.pos[m.sender] == usize::MAX {
            return Err(Reject::NotNeighbor {
                sender: m.sender + 1,
                receiver: self.id + 1,
            });
        }
        if m.estimator != self.estimator {
            return Err(Reject::Estimator {
                got: m.estimator,
                expected: self.estimator,
            });
        }
        if m.payload.len() != self.payload_len() {
            return Err(Reject::Size {
                got: m.payload.len(),
                expected: self.payload_len(),
            });
        }
        if m.payload.iter().any(|v| !v.is_finite()) {
            return Err(Reject::NonFinite);
        }
        Ok(())
    }

    /// Starts step `k`: applies the delayed messages `due` (already checked),
    /// measures, and tests the trigger on the predictions. Returns the message
    /// to send when the trigger fires.
    pub fn begin_step(&mut self, k: u64, due: &[Message]) -> Option<Message> {
        let ny = self.dims.1;
        self.step = k;
        let t = k as f64 * self.ev.ts();
        let ts = self.ev.ts();
        while self.next_change < self.changes.len()
            && self.changes[self.next_change].0 <= t + 1e-9 * ts
        {
            let rows = &self.changes[self.next_change].1;
            for (q, &j) in self.known.iter().enumerate() {
                self.r[q * ny..(q + 1) * ny].copy_from_slice(&rows[j]);
            }
            self.next_change += 1;
        }
        self.w.fill(0.0);
        self.w_active = false;
        for (d, &(a, b)) in self.cfg.disturbances.iter().zip(&self.windows) {
            if d.agent == self.id && k as usize >= a && k as usize <= b {
                self.w[d.channel] += d.value;
                self.w_active = true;
            }
        }
        // Measurements from the true state (u depends on step k only).
        let (tr, out) = self.ev.measure(
            &self.x,
            &self.zeta,
            self.phi,
            self.frame,
            &mut self.alpha,
            &mut self.sc,
            &mut self.u,
            &mut self.y,
            &mut self.p,
        );
        self.trig = tr;
        self.outside = out;
        // Delayed messages replace the predictions of their senders (aged
        // over the steps in transit with `faults.age_delayed`).
        for m in due {
            let q = self.pos[m.sender];
            self.overwrite(q, &m.payload, true);
            if self.cfg.faults.age_delayed && self.estimator == EstimatorKind::Ole {
                self.age_prediction(q, k.saturating_sub(m.step));
            }
        }
        // The trigger test on the predictions, η̃ = L(r − p̃).
        for q in 0..self.v.len() {
            self.v[q] = self.r[q] - self.til.p[q];
        }
        self.p_hat.copy_from_slice(&self.til.p);
        if self.all_rows {
            self.lap.apply(&self.v, &mut self.lap_hat);
        } else {
            let mut sum = vec![0.0; ny];
            if self.lap.complete.is_some() {
                self.lap.block_sum(self.v.chunks_exact(ny), &mut sum);
            }
            let (v, pos) = (&self.v, &self.pos);
            self.lap.row(
                self.id,
                |j| &v[pos[j] * ny..(pos[j] + 1) * ny],
                &sum,
                &mut self.lap_hat,
            );
        }
        self.got.fill(false);
        let me = self.me;
        self.sent = violated(
            err2(&self.til.p[me * ny..(me + 1) * ny], &self.p),
            sq(self.own_lap()),
            self.lp.sigma,
        );
        self.own_pending = self.sent;
        self.sent.then(|| self.message(0))
    }

    /// One trigger round: applies this round's messages from neighbors
    /// (`inbox`, checked, any order) together with its own message if it sent
    /// in this round, then (fixpoint mode) retests. Returns the message for the
    /// next round when the trigger now fires.
    pub fn deliver(&mut self, inbox: &[Message]) -> Option<Message> {
        let ny = self.dims.1;
        if inbox.is_empty() && !self.own_pending {
            return None;
        }
        // Senders in ascending order, as the simulator applies them.
        let mut order: Vec<(usize, Option<&Message>)> =
            inbox.iter().map(|m| (m.sender, Some(m))).collect();
        if self.own_pending {
            order.push((self.id, None));
        }
        order.sort_by_key(|e| e.0);
        let round = inbox.first().map(|m| m.round);
        let mut idx = Vec::with_capacity(order.len());
        let mut dv = Vec::with_capacity(order.len() * ny);
        for &(s, m) in &order {
            let q = self.pos[s];
            let old: Vec<f64> = self.p_hat[q * ny..(q + 1) * ny].to_vec();
            match m {
                Some(m) => self.overwrite(q, &m.payload, false),
                None => {
                    let p = self.p.clone();
                    self.p_hat[q * ny..(q + 1) * ny].copy_from_slice(&p);
                }
            }
            self.got[q] = true;
            for c in 0..ny {
                dv.push(old[c] - self.p_hat[q * ny + c]);
            }
            idx.push(s);
        }
        if self.all_rows {
            self.lap.add_delta(&idx, &dv, &mut self.lap_hat);
        } else {
            self.lap
                .row_add_delta(self.id, &idx, &dv, &mut self.lap_hat);
        }
        let own_was_pending = self.own_pending;
        self.own_pending = false;
        if self.cfg.trigger != TriggerMode::Fixpoint || self.sent {
            return None;
        }
        // Retest only when a neighbor's message changed η̂ (the simulator's candidates).
        if inbox.is_empty() && own_was_pending {
            return None;
        }
        let me = self.me;
        let fire = violated(
            err2(&self.p_hat[me * ny..(me + 1) * ny], &self.p),
            sq(self.own_lap()),
            self.lp.sigma,
        );
        if fire {
            self.sent = true;
            self.own_pending = true;
            let r = round.map_or(1, |r| r + 1);
            Some(self.message(r))
        } else {
            None
        }
    }

    /// Ends the step: post-message estimates, the estimator's predictions for
    /// `k + 1`, and the plant update. Returns what the agent records of step `k`.
    // Size: about 110 lines: post-message estimates, predictions, plant update in the
    // simulator's order, which the bit-for-bit test (`agents::`) depends on; kept in one body
    // so the order reads as in `simulation/`.
    pub fn end_step(&mut self) -> Result<StepRecord> {
        let (nx, ny, ..) = self.dims;
        let me = self.me;
        if self.sent {
            self.events += 1;
        }
        let predicts_state = self.estimator != EstimatorKind::Zoh;
        if predicts_state {
            for q in 0..self.known.len() {
                if q == me && self.sent {
                    self.x_hat[q * nx..(q + 1) * nx].copy_from_slice(&self.x);
                    self.phi_hat[q] = self.phi;
                    self.zeta_hat[q * ny..(q + 1) * ny].copy_from_slice(&self.zeta);
                } else if !self.got[q] || q == me {
                    self.x_hat[q * nx..(q + 1) * nx]
                        .copy_from_slice(&self.til.x[q * nx..(q + 1) * nx]);
                    self.phi_hat[q] = self.til.phi[q];
                    self.zeta_hat[q * ny..(q + 1) * ny]
                        .copy_from_slice(&self.til.zeta[q * ny..(q + 1) * ny]);
                }
            }
        }
        let rec = StepRecord {
            sent: self.sent,
            p: self.p.clone(),
            phi: self.phi,
            ztil: self.ztil.clone(),
            zeta: self.zeta.clone(),
            p_hat: self.p_hat[me * ny..(me + 1) * ny].to_vec(),
            zeta_hat: self.zeta_hat[me * ny..(me + 1) * ny].to_vec(),
            error_sq: err2(&self.p_hat[me * ny..(me + 1) * ny], &self.p),
            eta_hat_sq: sq(self.own_lap()),
            outside_theta: self.outside,
        };
        // Predictions for k + 1 from the estimates of step k.
        match self.estimator {
            EstimatorKind::Zoh => self.til.p.copy_from_slice(&self.p_hat),
            EstimatorKind::Ole | EstimatorKind::Cle => {
                let cle = self.estimator == EstimatorKind::Cle;
                for q in 0..self.known.len() {
                    let sent_trig = if q == me {
                        self.sent.then_some(self.trig)
                    } else {
                        self.got[q].then_some(self.got_trig[q])
                    };
                    let lq = if self.all_rows { q } else { 0 };
                    let inp = PredictInput {
                        x_hat: &self.x_hat[q * nx..(q + 1) * nx],
                        zeta_hat: &self.zeta_hat[q * ny..(q + 1) * ny],
                        phi_hat: self.phi_hat[q],
                        lap_hat: &self.lap_hat[lq * ny..(lq + 1) * ny],
                        sent_trig,
                        k: self.step as usize,
                    };
                    let out = self.til.slot(q, nx, ny);
                    self.ev.predict(
                        cle,
                        self.cfg.cle_heading,
                        self.frame,
                        &inp,
                        out,
                        &mut self.sc,
                    );
                }
            }
        }
        // Plant, integrator, filter and heading.
        let own_lap = if self.all_rows {
            &self.lap_hat[me * ny..(me + 1) * ny]
        } else {
            &self.lap_hat[..ny]
        };
        let r_own = &self.r[me * ny..(me + 1) * ny];
        let inp = PlantInput {
            r: r_own,
            trig: self.trig,
            y: &self.y,
            lap_hat: own_lap,
            alpha: &self.alpha,
            u: &self.u,
            w: self.w_active.then_some(&self.w[..]),
        };
        let st = PlantState {
            x: &mut self.x,
            zeta: &mut self.zeta,
            ztil: &mut self.ztil,
            phi: &mut self.phi,
        };
        self.ev.plant(
            self.lp.alpha_z,
            self.lp.beta_z,
            self.frame,
            &inp,
            st,
            &mut self.sc,
        );
        self.sent = false;
        if !self.x.iter().all(|v| v.is_finite()) {
            return Err(Error::Diverged(Divergence {
                agent: Some(self.id),
                t: self.step as f64 * self.ev.ts(),
                estimator: self.estimator,
                check_gains: false,
            }));
        }
        Ok(rec)
    }

    /// Its own row of `L(r − p̂)`.
    fn own_lap(&self) -> &[f64] {
        let ny = self.dims.1;
        if self.all_rows {
            &self.lap_hat[self.me * ny..(self.me + 1) * ny]
        } else {
            &self.lap_hat[..ny]
        }
    }

    /// Its message κ: ZOH `p`; OLE `x, θ, φ`; CLE `x, θ, ζ, φ`.
    fn message(&self, round: u32) -> Message {
        let mut payload = Vec::with_capacity(self.payload_len());
        match self.estimator {
            EstimatorKind::Zoh => payload.extend_from_slice(&self.p),
            EstimatorKind::Ole | EstimatorKind::Cle => {
                payload.extend_from_slice(&self.x);
                payload.extend_from_slice(&self.ev.theta_of(&self.x));
                if self.estimator == EstimatorKind::Cle {
                    payload.extend_from_slice(&self.zeta);
                }
                if self.frame {
                    payload.push(self.phi);
                }
            }
        }
        Message {
            sender: self.id,
            step: self.step,
            round,
            estimator: self.estimator,
            payload,
        }
    }

    /// Carries the prediction of known agent `q` (just set from a message of
    /// `age` steps ago) forward `age` steps through the OLE's prediction, as
    /// [`Agent::end_step`] would have without any later message. The OLE's
    /// prediction uses `x̂` and `φ̂` only.
    fn age_prediction(&mut self, q: usize, age: u64) {
        let (nx, ny, ..) = self.dims;
        let mut x = vec![0.0; nx];
        let mut zeta = vec![0.0; ny];
        let lap = vec![0.0; ny];
        for _ in 0..age {
            x.copy_from_slice(&self.til.x[q * nx..(q + 1) * nx]);
            zeta.copy_from_slice(&self.til.zeta[q * ny..(q + 1) * ny]);
            let inp = PredictInput {
                x_hat: &x,
                zeta_hat: &zeta,
                phi_hat: self.til.phi[q],
                lap_hat: &lap,
                sent_trig: None,
                k: self.step as usize,
            };
            let out = self.til.slot(q, nx, ny);
            self.ev.predict(
                false,
                self.cfg.cle_heading,
                self.frame,
                &inp,
                out,
                &mut self.sc,
            );
        }
    }

    /// Sets the copy of known agent `q` from a message payload: the
    /// post-message estimate (`prediction = false`) or, for a delayed message,
    /// the prediction for the current step (`prediction = true`).
    fn overwrite(&mut self, q: usize, payload: &[f64], prediction: bool) {
        let (nx, ny, ..) = self.dims;
        let nt = self.ev.ntheta();
        if self.estimator == EstimatorKind::Zoh {
            let dst = if prediction {
                &mut self.til.p
            } else {
                &mut self.p_hat
            };
            dst[q * ny..(q + 1) * ny].copy_from_slice(payload);
            return;
        }
        let x = &payload[..nx];
        let mut o = nx + nt;
        let zeta = if self.estimator == EstimatorKind::Cle {
            o += ny;
            Some(&payload[nx + nt..nx + nt + ny])
        } else {
            None
        };
        let phi = if self.frame { payload[o] } else { 0.0 };
        let tr = if self.frame { trig_of(phi) } else { (1.0, 0.0) };
        // p = R(φ)ᵀ C_y(θ) x, computed as the sender measured it.
        let mut alpha = vec![0.0; self.dims.4];
        let mut y = vec![0.0; ny];
        let mut u = vec![0.0; self.dims.2];
        let mut p = vec![0.0; ny];
        self.ev.measure(
            x,
            &vec![0.0; ny],
            phi,
            self.frame,
            &mut alpha,
            &mut self.sc,
            &mut u,
            &mut y,
            &mut p,
        );
        let (xs, ph, zs, ps) = if prediction {
            self.til.trig[q] = tr;
            (
                &mut self.til.x,
                &mut self.til.phi,
                &mut self.til.zeta,
                &mut self.til.p,
            )
        } else {
            self.got_trig[q] = tr;
            (
                &mut self.x_hat,
                &mut self.phi_hat,
                &mut self.zeta_hat,
                &mut self.p_hat,
            )
        };
        xs[q * nx..(q + 1) * nx].copy_from_slice(x);
        ph[q] = phi;
        if let Some(z) = zeta {
            zs[q * ny..(q + 1) * ny].copy_from_slice(z);
        }
        ps[q * ny..(q + 1) * ny].copy_from_slice(&p);
    }
}

/// The predictions `x̃, ζ̃, φ̃, (cos, sin) φ̃, p̃` of the known agents, by
/// position in `known`.
struct Predicted {
    x: Vec<f64>,
    zeta: Vec<f64>,
    phi: Vec<f64>,
    trig: Vec<(f64, f64)>,
    p: Vec<f64>,
}

impl Predicted {
    /// Where the estimator's prediction of known agent `q` goes.
    fn slot(&mut self, q: usize, nx: usize, ny: usize) -> PredictOutput<'_> {
        PredictOutput {
            x_til: &mut self.x[q * nx..(q + 1) * nx],
            zeta_til: &mut self.zeta[q * ny..(q + 1) * ny],
            phi_til: &mut self.phi[q],
            trig_til: &mut self.trig[q],
            p_til: &mut self.p[q * ny..(q + 1) * ny],
        }
    }
}
