"""Models and graphs from numpy and python-control go through the library's checks."""

import numpy as np
import pytest

import etfc


def numpy_unicycle(mass=1.0, inertia=1.0, d=0.6, ts=0.01):
    """The paper's unicycle (docs/method.md §2) written with numpy, in the affine form."""
    A0 = np.eye(4)
    A0[0, 2] = ts
    A0[1, 3] = ts
    A1 = np.zeros((4, 4))
    A1[0, 1] = ts / d
    A1[1, 0] = -ts / d
    Bu = np.zeros((4, 2))
    Bu[2, 0] = ts / mass
    Bu[3, 1] = ts * d / inertia
    Cy = np.zeros((2, 4))
    Cy[0, 0] = Cy[1, 1] = 1.0
    scheduling = np.zeros((1, 4))
    scheduling[0, 3] = 1.0
    return etfc.LpvModel(
        A=np.stack([A0, A1]),
        Bu=np.stack([Bu, np.zeros((4, 2))]),
        Bw=np.stack([np.eye(4) * ts, np.zeros((4, 4))]),
        Cy=np.stack([Cy, np.zeros((2, 4))]),
        theta_min=[-1.0],
        theta_max=[1.0],
        scheduling=scheduling,
        ts=ts,
        form="affine",
        heading_rate=[0.0, 0.0, 0.0, ts / d],
    )


SIM = {"t_final": 3.0, "reference": [[1.0, 0.0], [0.0, 0.5], [0.5, -0.5]]}


def test_numpy_unicycle_equals_builtin():
    builtin = etfc.Scenario(etfc.unicycle(), etfc.complete(3), simulation=SIM)
    mine = etfc.Scenario(numpy_unicycle(), etfc.complete(3), simulation=SIM)
    a, b = builtin.model(), mine.model()
    for k in ("A", "Bu", "Bw", "Cy", "theta", "scheduling"):
        assert a[k].shape == b[k].shape and np.array_equal(a[k], b[k]), k
    assert a["heading_rate"] == b["heading_rate"] and a["ts"] == b["ts"]
    sa, sb = etfc.synthesize(builtin), etfc.synthesize(mine)
    assert sa.gamma == sb.gamma
    assert np.array_equal(sa.Fx, sb.Fx) and np.array_equal(sa.Fzeta, sb.Fzeta)
    ra, rb = etfc.simulate(builtin, sa), etfc.simulate(mine, sb)
    for e in ra:
        assert ra[e].metrics == {**rb[e].metrics, "wall_seconds": ra[e].metrics["wall_seconds"]}
        assert np.array_equal(ra[e].positions, rb[e].positions)


def test_python_control_statespace_agent():
    control = pytest.importorskip("control")
    # A damped double integrator, Euler-discretized, as a discrete-time StateSpace.
    sysd = control.ss([[1.0, 0.1], [0.0, 0.9]], [[0.0], [0.1]], [[1.0, 0.0]], [[0.0]], dt=0.1)
    agent = etfc.lti(sysd)
    sc = etfc.Scenario(
        agent,
        etfc.ring(4),
        simulation={"t_final": 30.0, "reference": np.array([[0.0], [1.0], [2.0], [3.0]])},
        disturbances=[{"agent": 2, "channel": 1, "value": 1.0, "from_": 1.0, "to": 1.5}],
        name="statespace",
    )
    s = etfc.synthesize(sc)
    assert s.status == "certified" and np.isfinite(s.gamma) and s.gamma > 0
    assert s.Fx.shape == (2, 1, 2) and s.Fzeta.shape == (2, 1, 1)
    res = etfc.simulate(sc, s)
    assert list(res) == ["zoh", "ole"]
    K = sc.steps
    for r in res.values():
        assert r.positions.shape == (4, K, 1) and r.sent.shape == (4, K)
        assert r.sent.dtype == bool and r.t[-1] == pytest.approx(30.0)
        # The certified loop settles: the formation error after the push decays.
        assert r.eta_norm[-1] < 0.1 * r.eta_norm.max()
    m = sc.model()
    assert np.array_equal(m["A"][0], np.asarray(sysd.A)) and np.array_equal(m["A"][1], m["A"][0])
    assert np.array_equal(m["Bu"][0], np.asarray(sysd.B))


def test_continuous_time_system_is_rejected():
    control = pytest.importorskip("control")
    sysc = control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(etfc.InputError, match="sys.dt"):
        etfc.lti(sysc)


def test_graph_builders_and_laplacian():
    ring = etfc.Scenario(etfc.unicycle(), etfc.ring(6))
    L = ring.laplacian()
    assert L.shape == (6, 6) and np.array_equal(L, L.T) and np.all(L.sum(axis=1) == 0)
    again = etfc.Scenario(etfc.unicycle(), etfc.from_laplacian(L))
    assert np.array_equal(again.laplacian(), L)
    l2, ln = ring.lambdas()
    ev = np.linalg.eigvalsh(L)
    assert l2 == pytest.approx(ev[1], rel=1e-12) and ln == pytest.approx(ev[-1], rel=1e-12)
    el = etfc.edges(4, [(1, 2), (2, 3), (3, 4)], weights=[1.0, 2.0, 3.0])
    Le = etfc.Scenario(etfc.unicycle(), el).laplacian()
    assert Le[1, 2] == -2.0 and Le[2, 2] == 5.0
    rr = etfc.Scenario(etfc.unicycle(), etfc.random_regular(20, 3, seed=5)).laplacian()
    assert np.all(np.diag(rr) == 3.0)
    assert etfc.random_regular(20, 3, seed=5) == etfc.random_regular(20, 3, seed=5)
    for g, n in [(etfc.complete(5), 5), (etfc.path(4), 4), (etfc.star(5), 5), (etfc.torus(3, 4), 12),
                 (etfc.grid(2, 3), 6), (etfc.k_nearest(10, 2, extra=1), 10)]:
        assert g.agents == n
        assert etfc.Scenario(etfc.unicycle(), g).agents == n


def test_replace_merges_sections():
    sc = etfc.Scenario.paper()
    s2 = sc.replace(design={"sigma": 2e-3}, faults={"drop": 0.1, "seed": 4})
    assert s2.sigma == 2e-3 and s2.name == "paper" and sc.sigma == 1e-3
    assert s2.to_dict()["faults"] == {"drop": 0.1, "seed": 4}
    assert s2.to_dict()["simulation"] == sc.to_dict()["simulation"]
