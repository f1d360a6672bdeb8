//! End-to-end tests of `etfc sweep --loss`: the loss-free point equals
//! `etfc simulate`, loss changes the run, `--out` writes the files (and does not
//! overwrite them without `--force`), and bad input exits with code 2.

use crate::common::*;
use serde_json::Value;

#[test]
fn loss_free_point_equals_simulate_and_loss_changes_the_run() {
    let sweep = ok_json(&run([
        "sweep",
        "--loss",
        "0,0.3",
        "--estimator",
        "zoh",
        "--json",
    ]));
    let sim = ok_json(&run(["simulate", "--estimator", "zoh", "--json"]));
    let zoh = &sim["estimators"]["zoh"];
    assert_eq!(sweep["estimators"], serde_json::json!(["zoh"]));
    assert_eq!(sweep["gamma"], sim["gamma"]);
    let pts = sweep["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    assert_eq!(pts[0]["drop"].as_f64(), Some(0.0));
    assert_eq!(pts[1]["drop"].as_f64(), Some(0.3));
    for p in pts {
        assert_eq!(p["status"], "ok", "{p}");
        assert_eq!(p["failures"], serde_json::json!([]));
        assert_eq!(p["results"].as_array().unwrap().len(), 1);
        assert_eq!(p["results"][0]["estimator"], "zoh");
    }
    let p0 = &pts[0]["results"][0];
    assert_eq!(p0["mean_eta"].as_f64(), zoh["mean_eta"].as_f64());
    assert_eq!(p0["events"].as_u64(), zoh["events"].as_u64());
    assert!(zoh["events"].as_u64().unwrap() > 0);
    let p1 = &pts[1]["results"][0];
    assert_ne!(
        (p1["mean_eta"].as_f64(), p1["events"].as_u64()),
        (zoh["mean_eta"].as_f64(), zoh["events"].as_u64()),
        "30 % loss changed nothing"
    );
    assert_ne!(p1["mean_eta"].as_f64(), zoh["mean_eta"].as_f64());
    for k in ["rate", "l2_ratio"] {
        assert!(p1[k].as_f64().is_some(), "{k} missing in {p1}");
    }
    // The loss sweep is deterministic and --fault-seed changes the lossy point only.
    let again = ok_json(&run([
        "sweep",
        "--loss",
        "0,0.3",
        "--estimator",
        "zoh",
        "--json",
    ]));
    assert_eq!(again["points"][1]["results"][0]["mean_eta"], p1["mean_eta"]);
    let seeded = ok_json(&run([
        "sweep",
        "--loss",
        "0,0.3",
        "--estimator",
        "zoh",
        "--fault-seed",
        "5",
        "--json",
    ]));
    assert_eq!(seeded["fault_seed"], 5);
    assert_eq!(
        seeded["points"][0]["results"][0]["mean_eta"],
        p0["mean_eta"]
    );
    assert_ne!(
        seeded["points"][1]["results"][0]["mean_eta"],
        p1["mean_eta"]
    );
}

#[test]
fn loss_sweep_table_lists_every_point_and_estimator() {
    let o = run(["sweep", "--loss", "0:0.5:3", "--estimator", "zoh,ole"]);
    assert_code(&o, 0);
    let out = stdout(&o);
    assert!(out.contains("loss sweep of paper"), "{out}");
    for row in [
        "0.0000 ZOH",
        "0.0000 OLE",
        "0.2500 ZOH",
        "0.2500 OLE",
        "0.5000 ZOH",
        "0.5000 OLE",
    ] {
        assert!(out.contains(row), "`{row}` not in\n{out}");
    }
}

#[test]
fn loss_sweep_writes_its_files_and_refuses_to_overwrite_them() {
    let t = Tmp::new("out");
    let dir = t.0.join("loss");
    let d = dir.to_str().unwrap();
    let o = run([
        "sweep",
        "--loss",
        "0,0.2",
        "--estimator",
        "zoh,ole",
        "--delay",
        "1",
        "--out",
        d,
    ]);
    assert_code(&o, 0);
    for f in ["loss.csv", "loss.json", "loss.png", "loss.svg"] {
        let p = dir.join(f);
        assert!(p.exists(), "{f} missing");
        assert!(
            stdout(&o).contains(&p.display().to_string()),
            "{f} not listed"
        );
    }
    let csv = std::fs::read_to_string(dir.join("loss.csv")).unwrap();
    assert!(
        csv.starts_with(
            "drop,status,zoh_mean_eta,zoh_events,zoh_rate,zoh_l2_ratio,\
             ole_mean_eta,ole_events,ole_rate,ole_l2_ratio\n"
        ),
        "{csv}"
    );
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(csv.lines().nth(2).unwrap().starts_with("0.2,ok,"), "{csv}");
    let j: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("loss.json")).unwrap())
        .expect("loss.json");
    assert_eq!(j["delay"], 1);
    assert_eq!(j["points"].as_array().unwrap().len(), 2);
    let svg = std::fs::read_to_string(dir.join("loss.svg")).unwrap();
    assert!(svg.contains("loss probability"), "no axis label");
    let png = std::fs::read(dir.join("loss.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    let again = ["sweep", "--loss", "0,0.2", "--estimator", "zoh", "--out", d];
    assert_bad_input(&run(again), &["loss.csv exists", "--force"]);
    let mut forced = again.to_vec();
    forced.push("--force");
    assert_code(&run(forced), 0);
}

#[test]
fn bad_loss_input_exits_2() {
    for (spec, needle) in [
        ("1.0", "[0, 1)"),
        ("-0.1", "[0, 1)"),
        ("NaN", "[0, 1)"),
        ("0:1:3", "[0, 1)"),
        ("0.1,x", "is not a number"),
        ("0:0.5", "START:STOP:COUNT"),
    ] {
        assert_bad_input(&run(["sweep", "--loss", spec]), &["--loss", needle]);
    }
    // Exactly one of --sigma and --loss.
    assert_bad_input(&run(["sweep"]), &["--sigma", "--loss"]);
    assert_bad_input(
        &run(["sweep", "--sigma", "1e-3", "--loss", "0.1"]),
        &["--sigma", "--loss"],
    );
    // --drop is what --loss sweeps; --gains only makes sense for a loss sweep.
    assert_bad_input(
        &run(["sweep", "--loss", "0.1", "--drop", "0.2"]),
        &["--drop", "--loss"],
    );
    assert_bad_input(
        &run(["sweep", "--sigma", "1e-3", "--gains", "g.json"]),
        &["--gains", "--loss"],
    );
    assert_bad_input(
        &run(["sweep", "--loss", "0.1", "--gains", "/nonexistent/g.json"]),
        &["/nonexistent/g.json"],
    );
}
