"""Every error class, with the library's message (the CLI's for the same input)."""

import json

import numpy as np
import pytest

import etfc

LPV = dict(
    A=[[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1], [0.0, 0.7]]],
    Bu=[[0.0], [0.1]],
    Bw=[[0.1], [0.0]],
    Cy=[[1.0, 0.0]],
    theta_min=[-1.0],
    theta_max=[1.0],
    scheduling=[[0.0, 1.0]],
    ts=0.1,
)


def cli_message(cli, tmp_path, toml):
    p = tmp_path / "bad.toml"
    p.write_text(toml)
    r = cli("check", p, check=False)
    assert r.returncode == 2, r.stderr
    return r.stderr.strip().removeprefix("error: ").replace(str(p), "<src>")


def test_input_error_is_a_value_error_with_the_cli_message(cli, tmp_path):
    bad = dict(LPV, A=np.array([[[1.0, 0.1], [0.0, np.nan]], [[1.0, 0.1], [0.0, 0.7]]]))
    with pytest.raises(etfc.InputError) as e:
        etfc.LpvModel(**bad)
    assert isinstance(e.value, ValueError)
    sc = etfc.Scenario(etfc.LpvModel(**LPV), etfc.ring(4))
    toml = sc.to_toml().replace("0.9]", "nan]", 1)
    assert "nan" in toml
    assert str(e.value).replace("etfc.LpvModel", "<src>") == cli_message(cli, tmp_path, toml)


@pytest.mark.parametrize(
    "make, parts",
    [
        (lambda: etfc.LpvModel(**dict(LPV, Bu=np.zeros((3, 1)))), ["Bu", "3"]),
        (lambda: etfc.LpvModel(**dict(LPV, A=np.ones((2, 2, 2), dtype=complex))), ["agent.A", "complex128"]),
        (lambda: etfc.LpvModel(**dict(LPV, ts=float("inf"))), ["ts"]),
        (lambda: etfc.LpvModel(**dict(LPV, scheduling="x")), ["scheduling"]),
        (lambda: etfc.ring(2), ["ring"]),
        (lambda: etfc.edges(3, [(1, 2)]), ["connected"]),
        (lambda: etfc.from_laplacian(np.array([[1.0, -1.0], [-2.0, 2.0]])), ["symmetric"]),
        (lambda: etfc.unicycle(mass=-1.0), ["mass"]),
        (
            lambda: etfc.Scenario(etfc.unicycle(), etfc.complete(3), simulation={"reference": np.zeros((4, 2))}),
            ["reference", "4"],
        ),
        (lambda: etfc.Scenario(etfc.unicycle(), etfc.complete(3), design={"sigmaa": 1.0}), ["sigmaa"]),
        (lambda: etfc.simulate(etfc.Scenario.paper(), estimators="foo"), ["estimators", "unknown estimator `foo`"]),
        (
            lambda: etfc.simulate(etfc.Scenario(etfc.unicycle(), etfc.ring(4)), estimators=["cle"]),
            ["estimators", "cle needs a complete graph"],
        ),
        (lambda: etfc.synthesize(etfc.Scenario.paper(), objective="fastest"), ["objective", "fastest"]),
        (lambda: etfc.sweep_sigma(etfc.Scenario.paper(), [-1.0]), ["sigmas", "σ must be finite and > 0"]),
        (lambda: etfc.Gains.from_json("{}"), ["gains", "vertices"]),
        (lambda: etfc.simulate("paper"), ["scenario", "etfc.Scenario"]),
    ],
)
def test_bad_input_raises_input_error_naming_the_item(make, parts):
    with pytest.raises(etfc.InputError) as e:
        make()
    for p in parts:
        assert p in str(e.value), (p, str(e.value))


def test_gains_that_do_not_fit_the_model():
    g = etfc.synthesize(etfc.Scenario(etfc.LpvModel(**LPV), etfc.ring(4))).gains
    with pytest.raises(etfc.InputError, match="vertex 1: Fx is 1×2, the model needs nu × nx = 2×4"):
        etfc.simulate(etfc.Scenario.paper(), gains=g)


def test_infeasible_error():
    # λN = 3 on a complete graph of three: σ·λN² = 1.8 ≥ 1.
    sc = etfc.Scenario(etfc.unicycle(), etfc.complete(3), design={"sigma": 0.2})
    assert sc.sigma_check() == (pytest.approx(1.8), False)
    with pytest.raises(etfc.InfeasibleError, match="σ·λN²") as e:
        etfc.synthesize(sc)
    assert isinstance(e.value, etfc.ComputationError) and not isinstance(e.value, ValueError)
    assert str(e.value).startswith("synthesis failed (infeasible)")


def test_diverged_error():
    sc = etfc.Scenario(
        etfc.LpvModel(**LPV), etfc.ring(4),
        simulation={"t_final": 200.0, "reference": [[0.0], [1.0], [2.0], [3.0]]},
    )
    good = json.loads(etfc.synthesize(sc).gains.to_json())
    for v in good["vertices"]:
        v["Fx"] = [[1e3 * x for x in row] for row in v["Fx"]]
    del good["certificate"]
    bad = etfc.Gains.from_json(json.dumps(good))
    with pytest.raises(etfc.DivergedError, match="diverged") as e:
        etfc.simulate(sc, gains=bad, estimators="zoh")
    assert isinstance(e.value, etfc.ComputationError)


def test_a_formerly_failing_model_is_now_certified():
    # The exact (zero-order-hold) discretization of a damped double integrator
    # used to end in a SolverError (the analytic center's Newton system was
    # singular). The synthesis' fallback chain (docs/synthesis.md) now
    # certifies it; the design step says which step was used.
    control = pytest.importorskip("control")
    sysc = control.ss([[0.0, 1.0], [0.0, -0.5]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    sc = etfc.Scenario(etfc.lti(control.c2d(sysc, 0.1)), etfc.ring(4))
    s = etfc.synthesize(sc)
    assert s.gamma > 0 and s.gamma < float("inf")
    assert issubclass(etfc.SolverError, etfc.ComputationError)
    assert not issubclass(etfc.SolverError, etfc.InfeasibleError)


def test_a_solver_limit_raises_solver_error():
    # One iteration per solver call cannot certify the paper's design: the
    # iteration limit is deterministic, so this is a SolverError on every
    # machine, and it names the limit.
    sc = etfc.Scenario.paper()
    with pytest.raises(etfc.SolverError, match="iteration") as e:
        etfc.synthesize(sc, max_iterations=1)
    assert isinstance(e.value, etfc.ComputationError)
    assert not isinstance(e.value, etfc.InfeasibleError)
    # A zero time budget stops before the first solve.
    with pytest.raises(etfc.SolverError, match="time"):
        etfc.synthesize(sc, time_limit=0.0)
    # The same scenario without limits certifies.
    assert etfc.synthesize(sc).gamma > 0


@pytest.mark.parametrize(
    "kwargs, needle",
    [({"max_iterations": 0}, "max_iterations"), ({"time_limit": float("nan")}, "time_limit")],
)
def test_bad_solver_limits_are_input_errors(kwargs, needle):
    with pytest.raises(etfc.InputError, match=needle):
        etfc.synthesize(etfc.Scenario.paper(), **kwargs)


@pytest.mark.parametrize(
    "field, value, says",
    [
        ("sigma", 0.0, "must be > 0"),
        ("sigma", -1e-3, "must be > 0"),
        ("sigma", float("nan"), "must be finite"),
        ("alpha_z", 1.0, "|α_z| < 1"),
        ("alpha_z", float("nan"), "must be finite"),
        ("beta_z", 0.0, "must be non-zero"),
        ("beta_z", float("inf"), "must be finite"),
    ],
)
def test_bad_loop_parameters_are_refused_by_every_constructor(field, value, says):
    # σ and the filter reach a run only through a scenario's design: both ways
    # of making one refuse a bad value, naming the field.
    makers = [
        lambda: etfc.Scenario(etfc.unicycle(), etfc.complete(3), design={field: value}),
        lambda: etfc.Scenario.paper().replace(design={field: value}),
    ]
    for make in makers:
        with pytest.raises(etfc.InputError) as e:
            make()
        assert f"[design].{field}" in str(e.value), str(e.value)
        assert says in str(e.value), str(e.value)
