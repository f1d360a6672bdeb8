"""A vectorized numpy simulation of etfc's network, against `etfc simulate`, side by side.

    python crates/etfc-py/bench/numpy_reference.py compare [--agents 10000] [--estimator zoh]
        [--repeat 3] [--bin target/release/etfc] [--dir DIR]
    python crates/etfc-py/bench/numpy_reference.py run SCENARIO.toml GAINS.json EDGES.csv
        [--estimator zoh]

`compare` draws a random 6-regular graph (seeded, numpy), writes it as an edge list with the
normalized weights 1/6 (L = I − A/6, as `normalized = true`), a scenario that is
scenarios/regular-10000.toml with `kind = "edges"` in place of `kind = "random-regular"`, and
the gains `etfc synthesize` designs for it. Then it alternates, whole process against whole
process, `etfc simulate SCENARIO --gains GAINS --estimator E --json` and `python
numpy_reference.py run …` (interpreter start-up, numpy and scipy imports, reading the files,
the simulation), prints the median and best wall time of each and their ratio, and checks that
the two agree: mean ‖η‖ to a relative 1e-6 and trigger events to 0.01 % (the two round
differently, and an agent whose test sits at the threshold can fire in one and not the other).

`run` is the simulator alone: docs/method.md §5 with the unicycle of §2, `trigger =
"fixpoint"`, `controller = "clamp"`, the ZOH or OLE estimator, on a sparse Laplacian
(scipy.sparse CSR); every per-agent operation is one numpy expression over all agents. It
prints `{"mean_eta": …, "events": …, "seconds": …}` as JSON.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[3]
EPS_TRIG = 1e-10


def random_regular(n: int, d: int, seed: int):
    """Edges (i < j, 0-based) of a random simple connected d-regular graph: a random pairing
    of the stubs, then degree-preserving double-edge swaps until no loop or repeated edge is
    left."""
    import numpy as np
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(seed)
    while True:
        stubs = rng.permutation(np.repeat(np.arange(n), d)).reshape(-1, 2)
        edges = [tuple(sorted(map(int, e))) for e in stubs]
        count: dict[tuple[int, int], int] = {}
        for e in edges:
            count[e] = count.get(e, 0) + 1
        for _ in range(100 * n):
            bad = [k for k, e in enumerate(edges) if e[0] == e[1] or count[e] > 1]
            if not bad:
                break
            k = bad[0]
            m = int(rng.integers(len(edges)))
            (a, b), (c, e2) = edges[k], edges[m]
            new1, new2 = tuple(sorted((a, c))), tuple(sorted((b, e2)))
            if new1[0] == new1[1] or new2[0] == new2[1] or new1 in count or new2 in count:
                continue
            for old in (edges[k], edges[m]):
                count[old] -= 1
                if count[old] == 0:
                    del count[old]
            edges[k], edges[m] = new1, new2
            count[new1] = count.get(new1, 0) + 1
            count[new2] = count.get(new2, 0) + 1
        else:
            continue
        e = np.array(edges)
        adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        if connected_components(adj, directed=False)[0] == 1:
            return e


def write_inputs(directory: pathlib.Path, n: int, d: int, seed: int, estimator: str) -> None:
    import numpy as np

    e = random_regular(n, d, seed)
    rows = np.column_stack([e[:, 0] + 1, e[:, 1] + 1, np.full(len(e), 1.0 / d)])
    np.savetxt(directory / "edges.csv", rows, fmt=["%d", "%d", "%.17g"], delimiter=",")
    (directory / "scenario.toml").write_text(
        f"""# scenarios/regular-10000.toml with the graph as an edge list (numpy_reference.py)
name = "regular-{n}-edges"

[agent]
model = "unicycle"

[graph]
kind = "edges"
agents = {n}
edges_file = "edges.csv"

[design]
sigma = 1e-3

[simulation]
t_final = 10.0
estimators = ["{estimator}"]
reference_circle = 0.5

[[disturbance]]
agent = 1
channel = 1
value = 10.0
from = 4.0
to = 4.5
"""
    )


def simulate(scenario: pathlib.Path, gains_file: pathlib.Path, edges_file: pathlib.Path,
             estimator: str) -> dict:
    """The simulation of docs/method.md §5 for the scenarios `write_inputs` writes."""
    import tomllib

    import numpy as np
    from scipy.sparse import csr_matrix, identity

    started = time.perf_counter()
    sc = tomllib.loads(scenario.read_text())
    sim, design = sc["simulation"], sc["design"]
    n = sc["graph"]["agents"]
    ts, mass, inertia, d = 0.01, 1.0, 1.0, 0.6  # unicycle defaults (docs/scenario.md)
    th_min, th_max = -1.0, 1.0
    alpha_z, beta_z, sigma = 0.01, 0.1, design["sigma"]
    kk = int(np.floor(sim["t_final"] / ts)) + 1

    e = np.loadtxt(edges_file, delimiter=",", ndmin=2)
    i, j, wgt = e[:, 0].astype(int) - 1, e[:, 1].astype(int) - 1, e[:, 2]
    adj = csr_matrix((np.concatenate([wgt, wgt]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                     shape=(n, n))
    lap = (identity(n, format="csr").multiply(np.asarray(adj.sum(axis=1))) - adj).tocsr()

    g = json.loads(gains_file.read_text())
    verts = sorted(g["vertices"], key=lambda v: v["theta"][0])  # θ_min first, then θ_max
    fx = np.array([v["Fx"] for v in verts])  # (2, nu, nx)
    fz = np.array([v["Fzeta"] for v in verts])  # (2, nu, ny)

    ang = 2 * np.pi * np.arange(n) / n
    r = sim["reference_circle"] * np.column_stack([np.cos(ang), np.sin(ang)])
    dist = sc["disturbance"][0]
    k_from = max(int(np.ceil(dist["from"] / ts - 1e-9)), 0)
    k_to = int(np.floor(dist["to"] / ts + 1e-9))

    def world(phi, v):  # p = R(φ)ᵀ v
        c, s = np.cos(phi), np.sin(phi)
        return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])

    def own(phi, v):  # R(φ) v
        c, s = np.cos(phi), np.sin(phi)
        return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])

    def free(x):  # A(θ) x with θ = v_t, the plant's affine extension (no clamp)
        th = x[:, 3]
        return np.column_stack([
            x[:, 0] + ts * (th / d * x[:, 1] + x[:, 2]),
            x[:, 1] + ts * (-th / d * x[:, 0] + x[:, 3]),
            x[:, 2],
            x[:, 3],
        ])

    x = np.zeros((n, 4))
    phi = np.zeros(n)
    zeta = np.zeros((n, 2))
    ztil = np.zeros((n, 2))
    x_til, phi_til = x.copy(), phi.copy()
    p_til = world(phi_til, x_til[:, :2])
    events = 0
    sum_eta = 0.0
    for k in range(kk):
        # 1. Outputs and the input u = F_x(θ)x + F_ζ(θ)ζ, θ clamped to Θ.
        p = world(phi, x[:, :2])
        th = np.clip(x[:, 3], th_min, th_max)
        a0 = (th_max - th) / (th_max - th_min)
        f_x = a0[:, None, None] * fx[0] + (1.0 - a0)[:, None, None] * fx[1]
        f_z = a0[:, None, None] * fz[0] + (1.0 - a0)[:, None, None] * fz[1]
        u = np.einsum("nij,nj->ni", f_x, x) + np.einsum("nij,nj->ni", f_z, zeta)
        # 2. Trigger on the predictions, then rounds until nobody new violates (fixpoint).
        p_hat = p_til.copy()
        sent = np.zeros(n, dtype=bool)
        lap_hat = lap @ (r - p_hat)
        while True:
            e2 = np.sum((p_hat - p) ** 2, axis=1)
            fire = ~sent & (e2 > EPS_TRIG + sigma * np.sum(lap_hat**2, axis=1))
            if not fire.any():
                break
            sent |= fire
            p_hat[fire] = p[fire]
            lap_hat = lap @ (r - p_hat)
        events += int(sent.sum())
        # 3. The true formation error.
        sum_eta += float(np.linalg.norm(lap @ (r - p)))
        # 5. Predictions for k + 1.
        if estimator == "zoh":
            p_til = p_hat
        else:
            x_hat = np.where(sent[:, None], x, x_til)
            phi_hat = np.where(sent, phi, phi_til)
            x_til = free(x_hat)
            phi_til = phi_hat + ts / d * x_hat[:, 3]
            p_til = world(phi_til, x_til[:, :2])
        # 4. Plant, integrator, filter, heading.
        ztil = -alpha_z * ztil + beta_z * (own(phi, r) - x[:, :2])
        zeta = zeta + own(phi, lap_hat)
        x_next = free(x)
        x_next[:, 2] += ts * u[:, 0] / mass
        x_next[:, 3] += ts * d / inertia * u[:, 1]
        if k_from <= k <= k_to:
            x_next[dist["agent"] - 1, dist["channel"] - 1] += ts * dist["value"]
        phi = phi + ts / d * x[:, 3]
        x = x_next
    return {"mean_eta": sum_eta / kk, "events": events,
            "seconds": time.perf_counter() - started}


def timed(cmd: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t0, out


def compare(a: argparse.Namespace) -> None:
    directory = pathlib.Path(a.dir or tempfile.mkdtemp(prefix="etfc-numpy-"))
    directory.mkdir(parents=True, exist_ok=True)
    write_inputs(directory, a.agents, 6, a.seed, a.estimator)
    scen, gains, edges = directory / "scenario.toml", directory / "gains.json", directory / "edges.csv"
    subprocess.run([a.bin, "synthesize", str(scen), "--out", str(gains), "--force", "--quiet"],
                   check=True, capture_output=True)
    rust_cmd = [a.bin, "simulate", str(scen), "--gains", str(gains), "--estimator", a.estimator,
                "--json", "--quiet"]
    py_cmd = [sys.executable, __file__, "run", str(scen), str(gains), str(edges),
              "--estimator", a.estimator]
    rust_t, py_t = [], []
    for _ in range(a.repeat):
        t, out = timed(rust_cmd)
        rust_t.append(t)
        rust = json.loads(out)
        t, out = timed(py_cmd)
        py_t.append(t)
        py = json.loads(out)
    run = rust["estimators"][a.estimator]
    rel = abs(run["mean_eta"] - py["mean_eta"]) / abs(run["mean_eta"])
    dev = abs(run["events"] - py["events"]) / max(run["events"], 1)
    print(f"graph: random 6-regular (numpy seed {a.seed}), N = {a.agents}, {a.estimator}, "
          f"files in {directory}")
    print(f"etfc simulate (process): median {statistics.median(rust_t):7.3f} s, "
          f"best {min(rust_t):7.3f} s")
    print(f"numpy reference (process): median {statistics.median(py_t):7.3f} s, "
          f"best {min(py_t):7.3f} s")
    print(f"ratio numpy / etfc: median {statistics.median(py_t) / statistics.median(rust_t):.2f}, "
          f"best {min(py_t) / min(rust_t):.2f} ({a.repeat} alternating runs)")
    print(f"mean ‖η‖: etfc {run['mean_eta']:.12g}, numpy {py['mean_eta']:.12g} (relative {rel:.1e})")
    print(f"events: etfc {run['events']}, numpy {py['events']} (relative {dev:.1e})")
    if rel > 1e-6 or dev > 1e-4:
        sys.exit("numpy_reference.py: the two simulations disagree")


def main() -> None:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("compare")
    c.add_argument("--agents", type=int, default=10000)
    c.add_argument("--seed", type=int, default=1)
    c.add_argument("--estimator", choices=["zoh", "ole"], default="zoh")
    c.add_argument("--repeat", type=int, default=3)
    c.add_argument("--bin", default=str(REPO / "target" / "release" / "etfc"))
    c.add_argument("--dir", help="where to write the graph, scenario and gains (default: a temp dir)")
    r = sub.add_parser("run")
    r.add_argument("scenario", type=pathlib.Path)
    r.add_argument("gains", type=pathlib.Path)
    r.add_argument("edges", type=pathlib.Path)
    r.add_argument("--estimator", choices=["zoh", "ole"], default="zoh")
    a = p.parse_args()
    if a.cmd == "compare":
        compare(a)
    else:
        print(json.dumps(simulate(a.scenario, a.gains, a.edges, a.estimator)))


if __name__ == "__main__":
    main()
