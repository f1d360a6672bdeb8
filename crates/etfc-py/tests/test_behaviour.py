"""Pickling, threads, verify, sweeps and plots."""

import pickle
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import etfc

SMALL = dict(simulation={"t_final": 2.0, "reference": [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]]})


def small(sigma=1e-3):
    return etfc.Scenario(etfc.unicycle(), etfc.complete(3), design={"sigma": sigma}, name="small", **SMALL)


def test_pickle_round_trip():
    sc = small()
    s = etfc.synthesize(sc)
    res = etfc.simulate(sc, s)
    for obj in (sc, s.gains, etfc.unicycle(), etfc.ring(5), etfc.random_regular(10, 3)):
        back = pickle.loads(pickle.dumps(obj))
        assert type(back) is type(obj)
    sc2 = pickle.loads(pickle.dumps(sc))
    assert sc2.to_toml() == sc.to_toml() and sc2.name == "small"
    s2 = pickle.loads(pickle.dumps(s))
    assert s2.gains == s.gains and s2.summary == s.summary
    r2 = pickle.loads(pickle.dumps(res))
    for e in res:
        assert r2[e].metrics == res[e].metrics and np.array_equal(r2[e].positions, res[e].positions)
    # The unpickled objects compute the same run.
    again = etfc.simulate(sc2, s2.gains)
    for e in res:
        assert again[e].events == res[e].events and again[e].mean_eta == res[e].mean_eta
    # A scenario read from a file keeps its name (the file stem) through pickle.
    paper = pickle.loads(pickle.dumps(etfc.Scenario.paper()))
    assert paper.name == "paper" and paper.to_toml() == etfc.Scenario.paper().to_toml()


def test_two_threads_at_once_give_the_sequential_results():
    scs = [small(1e-3), small(2e-3)]
    seq = [etfc.simulate_run(sc, record=False) for sc in scs]
    with ThreadPoolExecutor(max_workers=2) as pool:
        par = list(pool.map(lambda sc: etfc.simulate_run(sc, record=False), scs * 2))
    for i, run in enumerate(par):
        ref = seq[i % 2]
        assert run.gains == ref.gains
        for e in ref.results:
            m, r = run.results[e].metrics, ref.results[e].metrics
            assert m["events"] == r["events"] and m["mean_eta"] == r["mean_eta"]


def test_verify_and_sweeps():
    sc = small()
    s = etfc.synthesize(sc)
    v = etfc.verify(sc, s, runs=2)
    assert v["passed"] is True and v["gamma_certified"] <= v["gamma_claimed"] * (1 + 1e-9)
    # λN = 3 on a complete graph of 3: σ = 0.2 has σ·λN² ≥ 1, infeasible.
    pts = etfc.sweep_sigma(sc, [1e-3, 0.2], estimators="zoh")
    assert [p["status"] for p in pts] == ["certified", "infeasible"]
    assert pts[0]["gamma"] == s.gamma and pts[1]["gamma"] is None
    direct = etfc.simulate(sc, s, estimators="zoh", record=False)["zoh"]
    assert pts[0]["results"][0]["events"] == direct.events
    loss = etfc.sweep_loss(sc, [0.0, 0.3], gains=s, estimators=["zoh", "ole"])
    assert [p["drop"] for p in loss] == [0.0, 0.3]
    # No loss and no delay is the plain simulation, bit for bit.
    assert loss[0]["results"][0]["mean_eta"] == direct.mean_eta


def test_plot_figures():
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    run = etfc.simulate_run(small())
    ax = run.results["cle"].plot()
    assert len(ax.lines) >= 1 + 3  # ‖η‖ and one event series per agent
    assert np.array_equal(ax.lines[0].get_ydata(), run.results["cle"].eta_norm)
    fig = run.plot("paths")
    assert len(fig.axes) == 3
    with pytest.raises(etfc.InputError, match="kind `bogus`"):
        run.results["zoh"].plot("bogus")
