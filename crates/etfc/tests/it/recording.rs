//! Streaming output (`--out`, `--record`): the CSV writer hands every step to
//! its writer as it comes (the bytes it holds stay bounded however long the
//! run), `--record` selects rows and columns of the same numbers, the figures'
//! recorder holds a bounded number of samples, and `Observer::begin` announces
//! the run before its first step.

use crate::common::*;
use etfc::estimator::EstimatorKind;
use etfc::metrics::{CsvWriter, Observer, Record, RunInfo, SampledRecorder, StepView};
use etfc::ops::simulate_one;
use std::io::{BufWriter, Write};

/// A writer that keeps nothing: it counts the bytes and the newlines it is given.
#[derive(Default)]
struct Sink {
    bytes: u64,
    lines: u64,
}

impl Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.bytes += buf.len() as u64;
        self.lines += buf.iter().filter(|&&b| b == b'\n').count() as u64;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The paper scenario run for `t_final` seconds.
fn paper_run(t_final: f64, obs: &mut dyn Observer) -> etfc::metrics::Metrics {
    let mut sc = paper_scenario();
    sc.sim.t_final = t_final;
    simulate_one(&sc, &paper_synthesis().gains, EstimatorKind::Ole, obs)
        .expect("the paper scenario simulates")
}

/// Checks, after every step, how many bytes the CSV writer still holds.
struct Watch {
    csv: CsvWriter<BufWriter<Sink>>,
    capacity: usize,
    most_held: u64,
    steps: usize,
}

impl Observer for Watch {
    fn step(&mut self, v: &StepView<'_>) {
        self.csv.step(v);
        self.steps += 1;
        let delivered = self.csv.get_ref().get_ref().bytes;
        let held = self.csv.bytes_written() - delivered;
        assert_eq!(held, self.csv.get_ref().buffer().len() as u64);
        assert_eq!(self.csv.get_ref().capacity(), self.capacity);
        self.most_held = self.most_held.max(held);
    }
}

#[test]
fn csv_memory_does_not_grow_with_steps() {
    let run = |t_final: f64| {
        let capacity = 4096;
        let mut w = Watch {
            csv: CsvWriter::new(
                BufWriter::with_capacity(capacity, Sink::default()),
                Record::Every(1),
            ),
            capacity,
            most_held: 0,
            steps: 0,
        };
        paper_run(t_final, &mut w);
        let steps = w.steps as u64;
        let written = w.csv.bytes_written();
        let most_held = w.most_held;
        let sink = w
            .csv
            .finish()
            .expect("no write error")
            .into_inner()
            .ok()
            .unwrap();
        assert_eq!(sink.bytes, written, "everything arrives at the writer");
        assert_eq!(sink.lines, steps + 1, "a header and one row per step");
        (written, most_held, steps)
    };
    let (short, held_short, k_short) = run(10.0);
    let (long, held_long, k_long) = run(100.0);
    assert!(k_long > 9 * k_short);
    // Ten times the steps, ten times the bytes written, the same bytes held.
    assert!(long > 9 * short, "{long} vs {short}");
    assert!(
        held_short <= 4096 && held_long <= 4096,
        "{held_short} {held_long}"
    );
}

/// The data rows of a CSV text (the header dropped), split into fields.
fn rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn csv_text(record: Record) -> (String, etfc::metrics::Metrics) {
    let mut w = CsvWriter::new(Vec::new(), record);
    let m = paper_run(10.0, &mut w);
    (
        String::from_utf8(w.finish().expect("in memory")).expect("utf-8"),
        m,
    )
}

#[test]
fn record_selects_rows_and_columns_of_the_same_numbers() {
    let (all, m) = csv_text(Record::default());
    let header: Vec<&str> = all.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header.len(),
        3 + 3 * (2 + 2),
        "t, eta_norm, messages, then p1_1 p1_2 phi1 sent1 …"
    );
    assert_eq!(&header[..5], &["t", "eta_norm", "messages", "p1_1", "p1_2"]);
    let full = rows(&all);
    assert_eq!(full.len(), m.steps);
    let msgs: u64 = full.iter().map(|r| r[2].parse::<u64>().unwrap()).sum();
    assert_eq!(msgs, m.events, "the messages column adds up to the events");

    let (every, _) = csv_text(Record::Every(7));
    assert_eq!(every.lines().next(), all.lines().next(), "same header");
    let kept: Vec<Vec<String>> = full.iter().step_by(7).cloned().collect();
    assert_eq!(rows(&every), kept);

    let (metrics, _) = csv_text(Record::Metrics);
    assert_eq!(metrics.lines().next(), Some("t,eta_norm,messages"));
    let first3: Vec<Vec<String>> = full.iter().map(|r| r[..3].to_vec()).collect();
    assert_eq!(rows(&metrics), first3);

    let (none, _) = csv_text(Record::None);
    assert!(none.is_empty());
}

#[test]
fn record_parses_and_refuses_with_the_value_named() {
    assert_eq!("none".parse::<Record>(), Ok(Record::None));
    assert_eq!("metrics".parse::<Record>(), Ok(Record::Metrics));
    assert_eq!("every=25".parse::<Record>(), Ok(Record::Every(25)));
    assert_eq!("every=1".parse::<Record>(), Ok(Record::default()));
    for bad in ["every=0", "every=-1", "every=x", "all", ""] {
        let e = bad.parse::<Record>().unwrap_err();
        assert!(
            e.contains("--record") && e.contains("every=K"),
            "{bad}: {e}"
        );
    }
    assert!(
        Record::Every(10).estimated_bytes(1001, 1000, 2)
            < Record::default().estimated_bytes(1001, 1000, 2) / 9.0
    );
    assert_eq!(Record::None.estimated_bytes(1001, 1000, 2), 0.0);
}

#[test]
fn sampled_recorder_is_bounded_and_keeps_the_event_count() {
    let agents = vec![0, 2];
    // Room for every step: the records are those of every step.
    let mut whole = SampledRecorder::new(2, agents.clone(), 4096);
    let m = paper_run(10.0, &mut whole);
    assert_eq!(whole.stride(), 1);
    assert_eq!(whole.rec.t.len(), m.steps);
    // Room for 64 samples of 1001 steps: pairs merge until the stride is 16.
    let mut small = SampledRecorder::new(2, agents.clone(), 64);
    paper_run(10.0, &mut small);
    let r = &small.rec;
    assert!(r.t.len() <= 64 && r.t.len() > 32, "{}", r.t.len());
    assert_eq!(small.stride(), 16);
    for v in [
        r.eta_norm.len(),
        r.messages.len(),
        r.sent.len(),
        r.positions.len(),
        r.headings.len(),
    ] {
        assert_eq!(v, r.t.len());
    }
    let msgs: u64 = r.messages.iter().map(|&x| u64::from(x)).sum();
    assert_eq!(msgs, m.events, "merged samples add their messages");
    for (s, row) in r.t.iter().enumerate() {
        let k = s * 16;
        assert_eq!(*row, whole.rec.t[k], "sample {s} is step {k}");
        assert_eq!(r.positions[s], whole.rec.positions[k]);
        for (a, &sent) in r.sent[s].iter().enumerate() {
            let any = (k..(k + 16).min(m.steps)).any(|j| whole.rec.sent[j][a]);
            assert_eq!(sent, any, "sample {s}, agent {a}: sent at some merged step");
        }
    }
}

#[derive(Default)]
struct Announced {
    begun: Vec<RunInfo>,
    steps_before_begin: usize,
    steps: usize,
}

impl Observer for Announced {
    fn begin(&mut self, run: &RunInfo) {
        self.steps_before_begin += self.steps;
        self.begun.push(*run);
    }
    fn step(&mut self, _: &StepView<'_>) {
        self.steps += 1;
    }
}

#[test]
fn begin_announces_the_run_once_before_its_steps() {
    let mut a = Announced::default();
    let m = paper_run(10.0, &mut a);
    assert_eq!(a.steps_before_begin, 0);
    assert_eq!(
        a.begun,
        vec![RunInfo {
            estimator: EstimatorKind::Ole,
            agents: 3,
            steps: m.steps,
            ny: 2
        }]
    );
    assert_eq!(a.steps, m.steps);
    // The agent-by-agent runtime (faults) announces the same.
    let mut sc = paper_scenario();
    sc.sim.faults.drop = 0.1;
    let mut b = Announced::default();
    simulate_one(&sc, &paper_synthesis().gains, EstimatorKind::Zoh, &mut b)
        .expect("simulates with faults");
    assert_eq!(b.begun.len(), 1);
    assert_eq!(b.begun[0].steps, b.steps);
}

/// Checks every step's θ against the state it belongs to and the run's Θ.
struct ThetaCheck {
    /// `(θ_min, θ_max)` of the model simulated.
    theta_box: (f64, f64),
    /// `c_φ` entry of the scheduling state (φ⁺ = φ + c·θ for the unicycle).
    c: f64,
    last: Option<(Vec<f64>, Vec<f64>)>,
    checked: usize,
    outside_steps: usize,
    inside_steps: usize,
}

impl Observer for ThetaCheck {
    fn wants_details(&self) -> bool {
        false
    }

    fn wants_theta(&self) -> bool {
        true
    }

    fn step(&mut self, v: &StepView<'_>) {
        let n = v.headings.len();
        assert_eq!(v.theta.len(), n, "nθ = 1: one θ per agent");
        // The unicycle's heading moves by c_φᵀx = (Ts/d)·x₄ = c·θ: the heading
        // step the simulator took from this state equals c·θ up to rounding.
        if let Some((phi, th)) = &self.last {
            for i in 0..n {
                let step = v.headings[i] - phi[i];
                let tol = 8.0 * f64::EPSILON * (1.0 + phi[i].abs() + v.headings[i].abs());
                assert!(
                    (step - self.c * th[i]).abs() <= tol,
                    "k = {}, agent {i}: heading step {step} vs c_φ·θ = {}",
                    v.k,
                    self.c * th[i]
                );
            }
            self.checked += 1;
        }
        let (lo, hi) = self.theta_box;
        let outside = v.theta.iter().any(|t| !(lo..=hi).contains(t));
        assert_eq!(outside, v.outside_theta, "k = {}: θ = {:?}", v.k, v.theta);
        if outside {
            self.outside_steps += 1;
        } else {
            self.inside_steps += 1;
        }
        self.last = Some((v.headings.to_vec(), v.theta.to_vec()));
    }
}

/// `StepView::theta` is the scheduling map of the state the step measured (the
/// heading the state moves is `c_φᵀx = c·θ`), it decides `outside_theta`, and the
/// figures' recorder keeps it per drawn agent.
#[test]
fn recorded_theta_is_the_scheduling_map_of_the_state() {
    let model = paper_model();
    let c = model.heading_rate.as_ref().expect("a heading")[3];
    assert_eq!(model.c_theta[(0, 3)], 1.0, "θ = x₄");
    let mut cfg = paper_sim_config(&model);
    cfg.t_final = 2.0;
    // Instead of the paper's push at t = 4 s, one on agent 2's v_t (B_w = Ts·I: +5 m/s over 10 steps) drives its θ
    // out of Θ = [−1, 1] for a while.
    cfg.disturbances = vec![etfc::simulation::Disturbance {
        agent: 1,
        channel: 3,
        value: 500.0,
        from: 1.0,
        to: 1.01,
    }];
    let mut check = ThetaCheck {
        theta_box: (model.theta_min[0], model.theta_max[0]),
        c,
        last: None,
        checked: 0,
        outside_steps: 0,
        inside_steps: 0,
    };
    let sc = scenario(model.clone(), paper_graph(), cfg);
    let m = simulate_one(
        &sc,
        &paper_synthesis().gains,
        EstimatorKind::Zoh,
        &mut check,
    )
    .expect("simulates");
    assert_eq!(check.checked + 1, m.steps);
    assert_eq!(check.outside_steps, m.steps_outside_theta);
    assert!(check.outside_steps > 0 && check.inside_steps > 0);

    // The sampled recorder keeps the drawn agents' θ and the outside flags.
    let mut rec = SampledRecorder::new(2, vec![2, 0], 64);
    let mut all = etfc::metrics::Recorder::new(2);
    let mut tee = Both(&mut rec, &mut all);
    simulate_one(&sc, &paper_synthesis().gains, EstimatorKind::Zoh, &mut tee).unwrap();
    let stride = rec.stride();
    assert!(stride > 1, "the cap merged samples");
    for (s, th) in rec.rec.theta.iter().enumerate() {
        let k = s * stride;
        assert_eq!(th, &vec![all.theta[k][2], all.theta[k][0]], "sample {s}");
        let any = (k..(k + stride).min(all.t.len())).any(|q| all.outside_theta[q]);
        assert_eq!(rec.rec.outside_theta[s], any, "sample {s}");
    }
}

/// Hands every step to two observers.
struct Both<'a>(&'a mut dyn Observer, &'a mut dyn Observer);

impl Observer for Both<'_> {
    fn step(&mut self, v: &StepView<'_>) {
        self.0.step(v);
        self.1.step(v);
    }
    fn wants_theta(&self) -> bool {
        self.0.wants_theta() || self.1.wants_theta()
    }
}
