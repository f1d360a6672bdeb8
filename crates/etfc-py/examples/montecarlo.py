"""A Monte-Carlo study over a Dask cluster: σ × message-loss probability × seed.

For each σ one synthesis (a task); for each (σ, loss, seed) one simulation of
every estimator with those gains (a task). The tasks ship etfc objects to the
workers by pickling (a scenario pickles as its TOML text, gains as the gains
file), and the results are gathered into one table.

Run it on this machine (a LocalCluster of worker processes):

    python examples/montecarlo.py

On a real multi-machine cluster: start `dask scheduler` on one machine and
`dask worker tcp://SCHEDULER:8786` on each of the others (each with etfc
installed: `pip install ./crates/etfc-py`), then

    python examples/montecarlo.py --scheduler tcp://SCHEDULER:8786

The code is the same; only the Client's address changes.
"""

from __future__ import annotations

import argparse
import itertools
from typing import Any, Dict, List, Sequence

import etfc


def synthesize_at(scenario: etfc.Scenario, sigma: float) -> etfc.Gains:
    """The gains at σ (None when the LMI is infeasible)."""
    try:
        return etfc.synthesize(scenario.replace(design={"sigma": sigma})).gains
    except etfc.InfeasibleError:
        return None


def one_run(scenario: etfc.Scenario, gains: etfc.Gains, sigma: float, drop: float, seed: int) -> List[Dict[str, Any]]:
    """Every estimator at one (σ, loss, seed): one table row per estimator."""
    base = {"sigma": sigma, "drop": drop, "seed": seed}
    if gains is None:
        return [{**base, "estimator": e, "status": "infeasible"} for e in scenario.estimators]
    sc = scenario.replace(design={"sigma": sigma}, faults={"drop": drop, "seed": seed})
    rows = []
    for name, r in etfc.simulate(sc, gains, record=False).items():
        rows.append({**base, "estimator": name, "status": "ok", "mean_eta": r.mean_eta,
                     "events": r.events, "rate": r.rate})
    return rows


def study(client: Any, scenario: etfc.Scenario, sigmas: Sequence[float], drops: Sequence[float],
          seeds: Sequence[int]) -> List[Dict[str, Any]]:
    """Runs the study on `client` (a dask.distributed Client); returns the rows
    sorted by σ, loss, seed and estimator."""
    sc = client.scatter(scenario, broadcast=True)
    gains = {s: client.submit(synthesize_at, sc, s, pure=False) for s in sigmas}
    futures = [
        client.submit(one_run, sc, gains[s], s, d, k, pure=False)
        for s, d, k in itertools.product(sigmas, drops, seeds)
    ]
    rows = [row for rs in client.gather(futures) for row in rs]
    order = {e: i for i, e in enumerate(["zoh", "ole", "cle"])}
    return sorted(rows, key=lambda r: (r["sigma"], r["drop"], r["seed"], order[r["estimator"]]))


def table(rows: List[Dict[str, Any]]) -> str:
    """The rows as a text table."""
    out = [f"{'σ':>8} {'loss':>5} {'seed':>4} {'est':>4} {'status':>10} {'mean ‖η‖₂':>10} {'events':>6}"]
    for r in rows:
        if r["status"] == "ok":
            out.append(f"{r['sigma']:>8.1e} {r['drop']:>5.2f} {r['seed']:>4d} {r['estimator']:>4} "
                       f"{r['status']:>10} {r['mean_eta']:>10.4f} {r['events']:>6d}")
        else:
            out.append(f"{r['sigma']:>8.1e} {r['drop']:>5.2f} {r['seed']:>4d} {r['estimator']:>4} "
                       f"{r['status']:>10} {'—':>10} {'—':>6}")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> List[Dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scheduler", help="address of a running Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    p.add_argument("--sigmas", default="1e-3,5e-3")
    p.add_argument("--drops", default="0,0.1,0.3")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--t-final", type=float, default=10.0, help="simulated time per run [s]")
    a = p.parse_args(argv)
    from dask.distributed import Client, LocalCluster

    scenario = etfc.Scenario.paper().replace(simulation={"t_final": a.t_final})
    sigmas = [float(x) for x in a.sigmas.split(",")]
    drops = [float(x) for x in a.drops.split(",")]
    seeds = list(range(1, a.seeds + 1))
    if a.scheduler:
        with Client(a.scheduler) as client:
            rows = study(client, scenario, sigmas, drops, seeds)
    else:
        with LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            rows = study(client, scenario, sigmas, drops, seeds)
    print(table(rows))
    return rows


if __name__ == "__main__":
    main()
