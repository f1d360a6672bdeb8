"""The Dask Monte-Carlo example runs on a LocalCluster and equals the local computation."""

import importlib.util
import pathlib

import pytest

import etfc

pytest.importorskip("dask.distributed")

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "montecarlo.py"


def load_example():
    spec = importlib.util.spec_from_file_location("montecarlo", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_montecarlo_on_a_local_cluster(capsys):
    mc = load_example()
    rows = mc.main(["--workers", "2", "--sigmas", "1e-3,0.2", "--drops", "0,0.3",
                    "--seeds", "2", "--t-final", "5"])
    # 2 σ × 2 loss × 2 seeds × 3 estimators, in order; σ = 0.2 is infeasible.
    assert len(rows) == 24
    assert {r["status"] for r in rows if r["sigma"] == 0.2} == {"infeasible"}
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 12
    # What the workers computed is what this process computes, bit for bit.
    sc = etfc.Scenario.paper().replace(simulation={"t_final": 5.0})
    g = mc.synthesize_at(sc, 1e-3)
    for r in ok:
        if r["drop"] == 0.3 and r["seed"] == 2:
            local = mc.one_run(sc, g, 1e-3, 0.3, 2)
            mine = next(x for x in local if x["estimator"] == r["estimator"])
            assert mine == r
    # Without loss the seed does not matter.
    z = {(r["drop"], r["seed"]): r["events"] for r in ok if r["estimator"] == "zoh"}
    assert z[(0.0, 1)] == z[(0.0, 2)]
    out = capsys.readouterr().out
    assert "infeasible" in out and "mean ‖η‖₂" in out
