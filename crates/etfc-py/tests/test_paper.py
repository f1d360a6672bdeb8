"""The paper pipeline from Python is the CLI's, bit for bit."""

import csv
import json
import math

import numpy as np

import etfc


def test_paper_report_equals_cli_json(cli, masked):
    cli_report = json.loads(cli("paper", "--json").stdout)
    run = etfc.paper()
    # Every number equal (floats compare exactly); wall times masked.
    assert masked(run.report) == masked(cli_report)
    assert list(run.results) == ["zoh", "ole", "cle"]
    for name, r in run.results.items():
        assert r.metrics["paper"] == etfc.PAPER_TABLE[name]
        assert r.events == cli_report["estimators"][name]["events"]
        assert r.mean_eta == cli_report["estimators"][name]["mean_eta"]
    table = run.table()
    assert "CLE" in table and str(run.results["cle"].events) in table


def test_paper_time_series_equal_cli_csv(cli, tmp_path):
    cli("paper", "--out", tmp_path)
    run = etfc.paper()
    for name, r in run.results.items():
        with open(tmp_path / f"{name}.csv") as f:
            rows = list(csv.DictReader(f))
        K = len(rows)
        assert r.t.shape == (K,) and r.eta_norm.shape == (K,)
        n = r.sent.shape[0]
        assert r.positions.shape == (n, K, 2) and r.headings.shape == (n, K)
        assert np.array_equal(r.t, [float(x["t"]) for x in rows])
        assert np.array_equal(r.eta_norm, [float(x["eta_norm"]) for x in rows])
        assert np.array_equal(r.messages, [int(x["messages"]) for x in rows])
        for i in range(n):
            for q in range(2):
                col = [float(x[f"p{i + 1}_{q + 1}"]) for x in rows]
                assert np.array_equal(r.positions[i, :, q], col), (name, i, q)
            assert np.array_equal(r.headings[i], [float(x[f"phi{i + 1}"]) for x in rows])
            assert np.array_equal(r.sent[i], [x[f"sent{i + 1}"] == "1" for x in rows])
        assert int(r.sent.sum()) == r.events
        # mean ‖η‖ is the mean of the recorded series.
        assert math.isclose(r.mean_eta, float(np.mean(r.eta_norm)), rel_tol=1e-12)


def test_gains_file_equals_cli_synthesize_out(cli, tmp_path):
    out = tmp_path / "gains.json"
    cli("synthesize", "--out", out)
    s = etfc.synthesize(etfc.Scenario.paper())
    assert s.gains.to_json() == out.read_text()
    assert s.status == "certified" and s.gamma == s.gains.gamma > 0
    assert s.Fx.shape == (2, 2, 4) and s.Fzeta.shape == (2, 2, 2)
    assert s.certificate["t"] == s.gamma ** 2 or math.isclose(s.certificate["t"], s.gamma**2)
    # Written by Python, read by the CLI: the same simulation.
    mine = tmp_path / "mine.json"
    s.write(mine)
    assert mine.read_text() == out.read_text()
    back = etfc.Gains.read(mine)
    assert back == s.gains and np.array_equal(back.Fx, s.Fx)
    via_cli = json.loads(cli("simulate", "--gains", mine, "--json").stdout)
    run = etfc.simulate_run(etfc.Scenario.paper(), gains=back, record=False)
    for name, r in run.results.items():
        assert r.metrics["events"] == via_cli["estimators"][name]["events"]
        assert r.metrics["mean_eta"] == via_cli["estimators"][name]["mean_eta"]
    assert run.synthesis is None and run.report["synthesis"] is None


def test_scenario_toml_round_trip(tmp_path):
    sc = etfc.Scenario.paper()
    assert sc.to_toml().startswith("# etfc scenario file")
    p = tmp_path / "p.toml"
    p.write_text(sc.to_toml())
    again = etfc.Scenario.from_toml(p)
    assert again.name == "paper" and again.agents == 3 and again.estimators == ["zoh", "ole", "cle"]
    text = etfc.Scenario.from_toml(sc.to_toml())
    assert text.to_dict() == sc.to_dict()
    # A scenario built in Python round-trips through its TOML text.
    built = etfc.Scenario(etfc.unicycle(), etfc.ring(4), design={"sigma": 2e-3}, name="r4")
    assert etfc.Scenario.from_toml(built.to_toml()).to_dict() == built.to_dict()
    assert built.sigma == 2e-3 and built.estimators == ["zoh", "ole"]
