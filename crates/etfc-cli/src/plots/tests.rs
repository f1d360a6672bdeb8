//! Tests of the figures.

use super::*;
use std::time::{SystemTime, UNIX_EPOCH};

/// A fresh directory under the system temp dir.
fn temp_dir(name: &str) -> PathBuf {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let d = std::env::temp_dir().join(format!("etfc-plots-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Removes the directory unless `ETFC_KEEP_PLOTS` is set (then prints it).
fn cleanup(dir: &Path) {
    if std::env::var_os("ETFC_KEEP_PLOTS").is_some() {
        eprintln!("figures kept in {}", dir.display());
    } else {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// A synthetic record: `n` agents, `k` steps of 0.01 s, sinusoid positions.
fn record(n: usize, k: usize, ny: usize, phase: f64, every: usize) -> Recorder {
    let mut r = Recorder::new(ny);
    for s in 0..k {
        let t = s as f64 * 0.01;
        r.t.push(t);
        r.eta_norm
            .push((-t).exp() * (1.0 + 0.2 * (5.0 * t + phase).sin()).abs());
        let sent: Vec<bool> = (0..n).map(|i| (s + i) % every == 0).collect();
        r.messages.push(sent.iter().filter(|b| **b).count() as u32);
        r.sent.push(sent);
        let mut p = Vec::with_capacity(n * ny);
        for i in 0..n {
            for c in 0..ny {
                let a = i as f64 + 0.3 * c as f64;
                p.push(a + (t * (1.0 + 0.5 * c as f64) + phase + a).sin());
            }
        }
        r.positions.push(p);
        r.headings.push(vec![0.0; n]);
    }
    r
}

/// Every column of an `n`-agent record drawn, references on a line, a path graph.
struct Formation {
    agents: Vec<usize>,
    refs: Vec<Vec<f64>>,
    edges: Vec<(usize, usize)>,
}

impl Formation {
    fn new(n: usize) -> Self {
        Formation {
            agents: (0..n).collect(),
            refs: (0..n).map(|i| vec![i as f64, 0.5]).collect(),
            edges: (1..n).map(|i| (i - 1, i)).collect(),
        }
    }
    fn drawn(&self) -> Drawn<'_> {
        Drawn {
            agents: &self.agents,
            total: self.agents.len(),
            references: &self.refs,
            edges: &self.edges,
            theta_min: &[],
            theta_max: &[],
        }
    }
}

fn three_runs(recs: &[Recorder]) -> Vec<Run<'_>> {
    EstimatorKind::ALL
        .iter()
        .zip(recs)
        .map(|(&estimator, record)| Run { estimator, record })
        .collect()
}

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert!(b.len() > 24, "{} too short", path.display());
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} not a PNG",
        path.display()
    );
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    (w, h)
}

fn read_svg(path: &Path) -> String {
    let s = std::fs::read_to_string(path).unwrap();
    let body = s.trim_start();
    let body = if body.starts_with("<?xml") {
        &body[body.find("?>").unwrap() + 2..]
    } else {
        body
    };
    assert!(
        body.trim_start().starts_with("<svg"),
        "{} does not start with <svg",
        path.display()
    );
    assert!(s.contains("<text"), "{} has no text", path.display());
    s
}

fn names(paths: &[PathBuf]) -> Vec<String> {
    paths
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}

/// Checks existence, PNG sizes and SVG text for every returned file.
fn check_files(paths: &[PathBuf], labels: &[&str]) {
    for p in paths {
        assert!(p.exists(), "{} missing", p.display());
        match p.extension().and_then(|e| e.to_str()) {
            Some("png") => {
                let (w, h) = png_size(p);
                assert_eq!(w, WIDTH, "{}", p.display());
                if p.file_stem().unwrap() == "formation_error" {
                    assert!(h >= HEIGHT, "{}", p.display());
                } else {
                    assert_eq!(h, HEIGHT, "{}", p.display());
                }
            }
            Some("svg") => {
                let s = read_svg(p);
                for l in labels {
                    assert!(s.contains(l), "{} lacks {l}", p.display());
                }
            }
            other => panic!("unexpected file type {other:?}"),
        }
    }
}

#[test]
fn theta_figure_shows_the_box_and_counts_the_outside_samples() {
    let dir = temp_dir("theta");
    let mut recs: Vec<Recorder> = (0..2)
        .map(|j| record(3, 201, 2, 0.1 * j as f64, 7 + j))
        .collect();
    // θ of the three columns: sinusoids of amplitude 1.5 (Θ = [−1, 1]).
    for (j, r) in recs.iter_mut().enumerate() {
        for s in 0..r.t.len() {
            let th: Vec<f64> = (0..3)
                .map(|a| 1.5 * (0.05 * s as f64 + a as f64 + j as f64).sin())
                .collect();
            r.outside_theta.push(th.iter().any(|v| v.abs() > 1.0));
            r.theta.push(th);
        }
    }
    let runs: Vec<Run<'_>> = three_runs(&recs);
    let f = Formation::new(3);
    let drawn = Drawn {
        theta_min: &[-1.0],
        theta_max: &[1.0],
        ..f.drawn()
    };
    let paths = write_simulation_figures(&dir, "synthetic", &runs, &drawn).unwrap();
    let got = names(&paths);
    assert!(got.contains(&"theta.png".to_string()), "{got:?}");
    assert!(got.contains(&"theta.svg".to_string()), "{got:?}");
    assert_eq!(png_size(&dir.join("theta.png")), (WIDTH, HEIGHT));
    let svg = read_svg(&dir.join("theta.svg"));
    for (run, rec) in runs.iter().zip(&recs) {
        let out = rec.outside_theta.iter().filter(|o| **o).count();
        assert!(out > 0);
        assert!(
            svg.contains(&format!(
                "{} — {out} samples with θ ∉ Θ",
                label(run.estimator)
            )),
            "{out} outside samples of {}",
            label(run.estimator)
        );
    }
    assert!(svg.contains("θ1"));
    // Without a box (or without θ) there is no θ figure.
    let plain = write_simulation_figures(&dir, "synthetic", &runs, &f.drawn()).unwrap();
    assert!(!names(&plain).iter().any(|n| n.starts_with("theta")));
    cleanup(&dir);
}

#[test]
fn simulation_figures_are_written() {
    let dir = temp_dir("sim");
    let recs: Vec<Recorder> = (0..3)
        .map(|j| record(3, 201, 2, 0.1 * j as f64, 7 + j))
        .collect();
    let runs = three_runs(&recs);
    let paths =
        write_simulation_figures(&dir, "synthetic", &runs, &Formation::new(3).drawn()).unwrap();
    let mut got = names(&paths);
    got.sort();
    assert_eq!(
        got,
        [
            "formation_error.png",
            "formation_error.svg",
            "paths.png",
            "paths.svg",
            "spatial.png",
            "spatial.svg"
        ]
    );
    check_files(&paths, &["ZOH", "OLE", "CLE"]);
    let fe = read_svg(&dir.join("formation_error.svg"));
    let events: u64 = recs[0].messages.iter().map(|&m| u64::from(m)).sum();
    assert!(fe.contains(&format!("{events} trigger events")));
    // The event raster: its axis (one row per drawn agent), in every column.
    assert_eq!(
        fe.matches(">\nagent\n</text>").count(),
        3,
        "no event raster"
    );
    // The paths show the target formation and the graph's edges (in the legend).
    let paths_svg = read_svg(&dir.join("paths.svg"));
    assert!(
        paths_svg.contains(">\ntarget\n</text>"),
        "no target formation"
    );
    assert!(
        paths_svg.contains(">\ngraph edge\n</text>"),
        "no graph edges"
    );
    assert!(read_svg(&dir.join("spatial.svg")).contains("x [m]"));
    assert!(read_svg(&dir.join("spatial.svg")).contains("y [m]"));
    assert_eq!(png_size(&dir.join("formation_error.png")), (WIDTH, 1080));
    cleanup(&dir);
}

#[test]
fn constant_signals_do_not_panic() {
    let dir = temp_dir("const");
    let mut r = record(2, 50, 2, 0.0, 1_000_000);
    for p in &mut r.positions {
        p.iter_mut().for_each(|v| *v = 0.5);
    }
    r.eta_norm.iter_mut().for_each(|v| *v = 0.0);
    r.messages.iter_mut().for_each(|m| *m = 0);
    let single = record(1, 1, 2, 0.0, 1);
    let empty = Recorder::new(2);
    let runs = [
        Run {
            estimator: EstimatorKind::Zoh,
            record: &r,
        },
        Run {
            estimator: EstimatorKind::Ole,
            record: &single,
        },
        Run {
            estimator: EstimatorKind::Cle,
            record: &empty,
        },
    ];
    let paths = write_simulation_figures(&dir, "", &runs, &Formation::new(3).drawn()).unwrap();
    assert_eq!(paths.len(), 6);
    check_files(&paths, &["ZOH", "OLE", "CLE"]);
    // Non-finite samples are skipped, not fatal.
    let mut nan = record(2, 30, 2, 0.0, 3);
    nan.eta_norm[10] = f64::NAN;
    nan.positions[5][0] = f64::INFINITY;
    let runs = [Run {
        estimator: EstimatorKind::Ole,
        record: &nan,
    }];
    let paths =
        write_simulation_figures(&dir.join("nan"), "nan", &runs, &Formation::new(3).drawn())
            .unwrap();
    check_files(&paths, &["OLE"]);
    cleanup(&dir);
}

#[test]
fn single_output_skips_paths() {
    let dir = temp_dir("ny1");
    let recs: Vec<Recorder> = (0..3)
        .map(|j| record(3, 201, 1, 0.2 * j as f64, 5))
        .collect();
    let runs = three_runs(&recs);
    let paths =
        write_simulation_figures(&dir, "ny = 1", &runs, &Formation::new(3).drawn()).unwrap();
    let mut got = names(&paths);
    got.sort();
    assert_eq!(
        got,
        [
            "formation_error.png",
            "formation_error.svg",
            "spatial.png",
            "spatial.svg"
        ]
    );
    check_files(&paths, &["ZOH", "OLE", "CLE"]);
    assert!(read_svg(&dir.join("spatial.svg")).contains("p [m]"));
    cleanup(&dir);
}

#[test]
fn many_agents_and_long_series_are_reduced() {
    let dir = temp_dir("big");
    let rec = record(20, 12_001, 2, 0.0, 9);
    let runs = [Run {
        estimator: EstimatorKind::Cle,
        record: &rec,
    }];
    // 20 recorded columns of a 10,000-agent run, agents 1, 501, 1001, …
    let mut f = Formation::new(20);
    f.agents = (0..20).map(|i| 500 * i).collect();
    let drawn = Drawn {
        total: 10_000,
        ..f.drawn()
    };
    let start = std::time::Instant::now();
    let paths = write_simulation_figures(&dir, "big", &runs, &drawn).unwrap();
    eprintln!("big figures in {:?}", start.elapsed());
    check_files(&paths, &["CLE"]);
    for f in ["spatial.svg", "paths.svg", "formation_error.svg"] {
        assert!(
            read_svg(&dir.join(f)).contains("agents 1, 501, 1001, …, 5501 (12 of 10000)"),
            "{f}"
        );
    }
    let s = read_svg(&dir.join("spatial.svg"));
    assert!(s.contains("agent 5501") && !s.contains("agent 6001"));
    assert!(!s.contains("agent 2<"));
    cleanup(&dir);
}

#[test]
fn mismatched_or_missing_runs_fail() {
    let dir = temp_dir("bad");
    assert!(write_simulation_figures(&dir, "x", &[], &Formation::new(2).drawn()).is_err());
    let a = record(2, 10, 2, 0.0, 3);
    let b = record(2, 10, 1, 0.0, 3);
    let runs = [
        Run {
            estimator: EstimatorKind::Zoh,
            record: &a,
        },
        Run {
            estimator: EstimatorKind::Ole,
            record: &b,
        },
    ];
    assert!(write_simulation_figures(&dir, "x", &runs, &Formation::new(3).drawn()).is_err());
    cleanup(&dir);
}

#[test]
fn sweep_figure_is_written() {
    let dir = temp_dir("sweep");
    let mut points = Vec::new();
    for (j, &e) in EstimatorKind::ALL.iter().enumerate() {
        for i in 0..7 {
            let sigma = 1e-4 * 10f64.powf(i as f64 * 0.5);
            let feasible = !(j == 1 && i == 3 || j == 2 && i == 6);
            points.push(SweepPoint {
                x: sigma,
                estimator: e,
                events: feasible.then(|| (3000.0 / (1.0 + (i + j) as f64)) as u64),
                mean_eta: feasible.then_some(0.3 + 0.05 * i as f64 + 0.01 * j as f64),
                failed: (!feasible).then_some("diverged"),
            });
        }
    }
    let paths = write_sweep_figure(&dir, &points, SweepAxis::SIGMA).unwrap();
    assert_eq!(names(&paths), ["tradeoff.png", "tradeoff.svg"]);
    check_files(
        &paths,
        &[
            "ZOH",
            "OLE",
            "CLE",
            "σ",
            "5 of 7 σ values feasible for every estimator",
            "OLE 1 diverged; CLE 1 diverged",
            "no result",
        ],
    );
    cleanup(&dir);
}

#[test]
fn loss_figure_is_written_on_a_linear_axis() {
    let dir = temp_dir("loss");
    let mut points = Vec::new();
    for (j, &e) in EstimatorKind::ALL.iter().enumerate() {
        for i in 0..6 {
            let drop = 0.1 * i as f64;
            let ran = !(j == 0 && i == 5);
            points.push(SweepPoint {
                x: drop,
                estimator: e,
                events: ran.then(|| 300 + 40 * i as u64 - 100 * j as u64),
                mean_eta: ran.then_some(0.38 + 0.02 * i as f64),
                failed: None,
            });
        }
    }
    let paths = write_sweep_figure(&dir, &points, SweepAxis::LOSS).unwrap();
    assert_eq!(names(&paths), ["loss.png", "loss.svg"]);
    check_files(
        &paths,
        &[
            "ZOH",
            "OLE",
            "CLE",
            "loss probability",
            "5 of 6 points ran for every estimator",
            "ZOH 1 no result",
        ],
    );
    // Linear ticks, x = 0 included (a log axis would drop it).
    let svg = read_svg(&dir.join("loss.svg"));
    let texts: Vec<&str> = svg.lines().map(str::trim).collect();
    assert!(
        texts.contains(&"0.2") && texts.contains(&"0"),
        "no linear ticks"
    );
    assert!(!svg.contains("e-1"), "log-style ticks on a linear axis");
    check_files(
        &write_sweep_figure(&dir, &[], SweepAxis::LOSS).unwrap(),
        &[],
    );
    let one = [SweepPoint {
        x: 0.0,
        estimator: EstimatorKind::Cle,
        events: Some(54),
        mean_eta: Some(0.39),
        failed: None,
    }];
    check_files(
        &write_sweep_figure(&dir, &one, SweepAxis::LOSS).unwrap(),
        &["CLE"],
    );
    cleanup(&dir);
}

#[test]
fn degenerate_sweeps_do_not_panic() {
    let dir = temp_dir("sweep-degenerate");
    let paths = write_sweep_figure(&dir, &[], SweepAxis::SIGMA).unwrap();
    check_files(&paths, &[]);
    let one = [SweepPoint {
        x: 1e-3,
        estimator: EstimatorKind::Zoh,
        events: Some(5),
        mean_eta: Some(0.4),
        failed: None,
    }];
    check_files(
        &write_sweep_figure(&dir, &one, SweepAxis::SIGMA).unwrap(),
        &["ZOH"],
    );
    let infeasible = [
        SweepPoint {
            x: 1e-3,
            estimator: EstimatorKind::Ole,
            events: None,
            mean_eta: None,
            failed: None,
        },
        SweepPoint {
            x: 0.0,
            estimator: EstimatorKind::Ole,
            events: Some(1),
            mean_eta: Some(1.0),
            failed: None,
        },
    ];
    check_files(
        &write_sweep_figure(&dir, &infeasible, SweepAxis::SIGMA).unwrap(),
        &["OLE"],
    );
    cleanup(&dir);
}

#[test]
fn helpers() {
    assert_eq!(fmt_sigma(1e-3), "1e-3");
    assert_eq!(fmt_sigma(2.5e-4), "2.5e-4");
    assert_eq!(fmt_linear(0.0), "0");
    assert_eq!(fmt_linear(0.25), "0.25");
    assert_eq!(fmt_linear(0.30000000000000004), "0.3");
    assert_eq!(fmt_linear(1.0), "1");
    assert_eq!(fmt_linear(1e-4), "1e-4");
    let f = tick_fmt(&(-1.0..1.0));
    assert_eq!(f(&-1e-17), "0");
    assert_eq!(f(&-0.0), "0");
    assert_eq!(f(&0.4), "0.4");
    assert_eq!(tick_fmt(&(0.0..100_000.0))(&100_000.0), "1e5");
    assert_eq!(tick_fmt(&(0.0..10.0))(&10.0), "10");
    // A legend leaves a corner that a line runs through.
    let top = vec![(EstimatorKind::Zoh, vec![vec![(0.0, 0.95), (1.0, 0.95)]])];
    let pos = legend_position(
        &top,
        &SeriesLabelPosition::UpperRight,
        &(0.0..1.0),
        &(0.0..1.0),
        false,
    );
    assert!(matches!(pos, SeriesLabelPosition::LowerRight), "{pos:?}");
    let free = legend_position(
        &top,
        &SeriesLabelPosition::MiddleLeft,
        &(0.0..1.0),
        &(0.0..1.0),
        false,
    );
    assert!(matches!(free, SeriesLabelPosition::MiddleLeft), "{free:?}");
    let mut b = Bounds::new();
    assert_eq!(b.padded(), 0.0..1.0);
    b.add(2.0);
    let r = b.padded();
    assert!(r.start < 2.0 && r.end > 2.0);
    b.add(f64::NAN);
    assert!(!b.is_empty());
    let d = decimate(100_000, 1000, |k| (k as f64, (k as f64 * 0.01).sin()));
    assert!(d.len() <= 1000 && d.len() >= 900);
    assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
    let s = stems_of(&vec![0.0; 20_000], &vec![1; 20_000]);
    assert!(s.len() <= MAX_POINTS);
    assert_eq!(
        segments(&[(0.0, 1.0), (1.0, f64::NAN), (2.0, 1.0)]).len(),
        2
    );
}
