//! The network run agent by agent ([`crate::agent::Agent`]) over an in-process
//! message bus: the simulator's path when messages can be lost or delayed
//! ([`crate::faults`]), and the reference the networked runtime must match.
//!
//! The bus runs the lockstep protocol of the runtime: every agent begins the
//! step, messages are routed to the sender's neighbors round by round (each
//! link's loss decided by [`Faults::dropped`](crate::faults::Faults::dropped),
//! delayed messages queued for their step) until a round carries no message,
//! then every agent ends the step. [`Assembler`] turns the agents' step records
//! into the network's metrics exactly as [`super::simulate`] computes them.

use super::{LoopParameters, SimConfig};
use crate::agent::{Agent, Message, StepRecord};
use crate::error::{Error, Result};
use crate::estimator::EstimatorKind;
use crate::gains::Gains;
use crate::graph::Graph;
use crate::kernel::{sq, Laplacian};
use crate::metrics::{Metrics, Observer, RunInfo, StepView};
use crate::model::LpvModel;
use std::collections::BTreeMap;
use std::time::Instant;

/// Largest network the CLE runs agent by agent (each agent holds the whole
/// network: memory grows like N²).
pub(crate) const CLE_AGENTS_MAX: usize = 2000;

/// Simulates the network agent by agent, with the faults of `cfg.faults`.
///
/// Without faults the result equals [`super::simulate`]'s bit for bit.
pub fn simulate_agents(
    model: &LpvModel,
    graph: &Graph,
    gains: &Gains,
    cfg: &SimConfig,
    lp: &LoopParameters,
    estimator: EstimatorKind,
    observer: &mut dyn Observer,
) -> Result<Metrics> {
    let started = Instant::now();
    let n = graph.n();
    if estimator == EstimatorKind::Cle && n > CLE_AGENTS_MAX {
        return Err(Error::Simulation(format!(
            "the closed-loop estimator with faults keeps one copy of the network per agent; \
             N = {n} exceeds {CLE_AGENTS_MAX} (N² memory)"
        )));
    }
    let mut agents = (0..n)
        .map(|i| Agent::new(i, model, graph, gains, cfg, lp, estimator))
        .collect::<Result<Vec<_>>>()?;
    let faults = cfg.faults;
    let kk = cfg.steps(model.ts);
    let mut asm = Assembler::new(model, graph, cfg, lp);
    observer.begin(&RunInfo {
        estimator,
        agents: n,
        steps: kk,
        ny: model.ny(),
    });
    let mut delayed: BTreeMap<u64, Vec<Vec<Message>>> = BTreeMap::new();
    let mut inbox: Vec<Vec<Message>> = vec![Vec::new(); n];
    let mut records = Vec::with_capacity(n);
    for k in 0..kk as u64 {
        let due = delayed.remove(&k).unwrap_or_else(|| vec![Vec::new(); n]);
        let mut round: Vec<Message> = agents
            .iter_mut()
            .zip(&due)
            .filter_map(|(a, d)| a.begin_step(k, d))
            .collect();
        while !round.is_empty() {
            for b in inbox.iter_mut() {
                b.clear();
            }
            for m in &round {
                for (j, _) in graph.neighbors(m.sender) {
                    if faults.dropped(m.sender, j, k, m.round) {
                        continue;
                    }
                    if faults.delay > 0 {
                        delayed
                            .entry(k + faults.delay as u64)
                            .or_insert_with(|| vec![Vec::new(); n])[j]
                            .push(m.clone());
                    } else {
                        inbox[j].push(m.clone());
                    }
                }
            }
            round = agents
                .iter_mut()
                .zip(&inbox)
                .filter_map(|(a, b)| a.deliver(b))
                .collect();
        }
        records.clear();
        for a in agents.iter_mut() {
            records.push(a.end_step()?);
        }
        asm.step(k as usize, &records, observer);
    }
    let events: Vec<u64> = agents.iter().map(|a| a.events()).collect();
    Ok(asm.finish(estimator, events, started.elapsed().as_secs_f64()))
}

/// The network's metrics (docs/method.md §6) from every agent's [`StepRecord`]s, with
/// the arithmetic of [`super::simulate`]: `‖η_k‖ = ‖L(r − p)‖`, `z = L z̃`.
pub struct Assembler<'a> {
    lap: Laplacian<'a>,
    cfg: &'a SimConfig,
    include_disturbance: bool,
    n: usize,
    ny: usize,
    nw: usize,
    ts: f64,
    r: Vec<f64>,
    r_sq: f64,
    changes: Vec<(f64, Vec<Vec<f64>>)>,
    next_change: usize,
    windows: Vec<(usize, usize)>,
    w: Vec<f64>,
    buf: Bufs,
    sum_eta: f64,
    z2: f64,
    f2: f64,
    outside: usize,
    steps: usize,
}

#[derive(Default)]
struct Bufs {
    p: Vec<f64>,
    v: Vec<f64>,
    lap: Vec<f64>,
    lap_z: Vec<f64>,
    ztil: Vec<f64>,
    sent: Vec<bool>,
    phi: Vec<f64>,
    p_hat: Vec<f64>,
    err: Vec<f64>,
    eta: Vec<f64>,
    zeta: Vec<f64>,
    zeta_hat: Vec<f64>,
}

impl<'a> Assembler<'a> {
    /// An assembler for the network of `graph` under `cfg` and `lp`.
    pub fn new(
        model: &LpvModel,
        graph: &'a Graph,
        cfg: &'a SimConfig,
        lp: &LoopParameters,
    ) -> Self {
        let mut changes = cfg.reference_changes.clone();
        changes.sort_by(|a, b| a.0.total_cmp(&b.0));
        let r = cfg.references.concat();
        Assembler {
            lap: Laplacian::new(graph, model.ny()),
            cfg,
            include_disturbance: lp.include_disturbance,
            n: graph.n(),
            ny: model.ny(),
            nw: model.nw(),
            ts: model.ts,
            r_sq: sq(&r),
            r,
            changes,
            next_change: 0,
            windows: cfg.disturbance_windows(model.ts),
            w: vec![0.0; graph.n() * model.nw()],
            buf: Bufs::default(),
            sum_eta: 0.0,
            z2: 0.0,
            f2: 0.0,
            outside: 0,
            steps: 0,
        }
    }

    /// Adds step `k` (records of agents 1..N in order) and shows it to `observer`.
    ///
    /// Size: about 80 lines: the step's disturbance energy, the records
    /// concatenated into the network's arrays, the formation error and the
    /// observer's view, each read by the next.
    pub fn step(&mut self, k: usize, recs: &[StepRecord], observer: &mut dyn Observer) {
        let (n, ny, nw) = (self.n, self.ny, self.nw);
        let t = k as f64 * self.ts;
        while self.next_change < self.changes.len()
            && self.changes[self.next_change].0 <= t + 1e-9 * self.ts
        {
            self.r = self.changes[self.next_change].1.concat();
            self.r_sq = sq(&self.r);
            self.next_change += 1;
        }
        if !self.windows.is_empty() {
            self.w.fill(0.0);
            for (d, &(a, b)) in self.cfg.disturbances.iter().zip(&self.windows) {
                if k >= a && k <= b {
                    self.w[d.agent * nw + d.channel] += d.value;
                }
            }
        }
        let b = &mut self.buf;
        let cat = |dst: &mut Vec<f64>, f: &dyn Fn(&StepRecord) -> &[f64]| {
            dst.clear();
            for r in recs {
                dst.extend_from_slice(f(r));
            }
        };
        cat(&mut b.p, &|r| &r.p);
        cat(&mut b.ztil, &|r| &r.ztil);
        cat(&mut b.p_hat, &|r| &r.p_hat);
        cat(&mut b.zeta, &|r| &r.zeta);
        cat(&mut b.zeta_hat, &|r| &r.zeta_hat);
        b.sent.clear();
        b.sent.extend(recs.iter().map(|r| r.sent));
        b.phi.clear();
        b.phi.extend(recs.iter().map(|r| r.phi));
        let details = observer.wants_details();
        b.err.clear();
        b.eta.clear();
        b.err
            .extend(recs.iter().map(|r| if details { r.error_sq } else { 0.0 }));
        b.eta.extend(
            recs.iter()
                .map(|r| if details { r.eta_hat_sq } else { 0.0 }),
        );
        let any_outside = recs.iter().any(|r| r.outside_theta);
        if any_outside {
            self.outside += 1;
        }
        b.v.resize(n * ny, 0.0);
        b.lap.resize(n * ny, 0.0);
        b.lap_z.resize(n * ny, 0.0);
        for q in 0..n * ny {
            b.v[q] = self.r[q] - b.p[q];
        }
        self.lap.apply(&b.v, &mut b.lap);
        let eta_norm = sq(&b.lap).sqrt();
        self.sum_eta += eta_norm;
        self.lap.apply(&b.ztil, &mut b.lap_z);
        self.z2 += sq(&b.lap_z);
        self.f2 += self.r_sq
            + if self.include_disturbance {
                sq(&self.w)
            } else {
                0.0
            };
        self.steps += 1;
        observer.step(&StepView {
            k,
            t,
            eta_norm,
            eta: &b.lap,
            sent: &b.sent,
            positions: &b.p,
            headings: &b.phi,
            outside_theta: any_outside,
            theta: &[],
            estimates: &b.p_hat,
            error_sq: &b.err,
            eta_hat_sq: &b.eta,
            zeta: &b.zeta,
            zeta_hat: &b.zeta_hat,
        });
    }

    /// The metrics of the steps added, with every agent's event count.
    pub fn finish(
        self,
        estimator: EstimatorKind,
        events_per_agent: Vec<u64>,
        wall: f64,
    ) -> Metrics {
        let events: u64 = events_per_agent.iter().sum();
        let kk = self.steps.max(1);
        Metrics {
            estimator,
            agents: self.n,
            steps: self.steps,
            mean_eta: self.sum_eta / kk as f64,
            events,
            events_per_agent,
            rate: events as f64 / (self.n * kk) as f64,
            steps_outside_theta: self.outside,
            l2_ratio: if self.f2 > 0.0 {
                (self.z2 / self.f2).sqrt()
            } else {
                f64::NAN
            },
            wall_seconds: wall,
        }
    }
}
