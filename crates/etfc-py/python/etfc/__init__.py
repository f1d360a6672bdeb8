"""etfc: event-triggered ℓ2-optimal formation control of polytopic LPV agents.

An implementation of Gebhardt, Saadabadi & Werner, *Event-Triggered ℓ2-Optimal
Formation Control with State-Estimation for Agents Modeled as LPV Systems*
(CDC 2022), from Python. The computations are the Rust library's (the same
code as the ``etfc`` command line), so the results are the CLI's, bit for bit.

Quick start::

    import etfc
    run = etfc.paper()                 # synthesis, ZOH/OLE/CLE, Table I
    print(run.table())
    run.results["cle"].plot()          # Fig. 5: ‖η‖ and the trigger events

A scenario is built from an agent, a graph and the optional sections of a
scenario file (``docs/scenario.md``), with the same keys::

    sc = etfc.Scenario(etfc.unicycle(), etfc.complete(3),
                       design={"sigma": 1e-3},
                       simulation={"t_final": 10.0})

Array shapes: ``N`` agents, ``K`` samples, ``S = 2^nθ`` vertices. Times in
seconds, angles in radians, other units those of the model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._native import (
    ComputationError,
    DivergedError,
    Gains,
    InfeasibleError,
    InputError,
    SolverError,
)

__version__ = _native.__version__

__all__ = [
    "Agent",
    "ComputationError",
    "DivergedError",
    "Gains",
    "Graph",
    "InfeasibleError",
    "InputError",
    "LpvModel",
    "PAPER_TABLE",
    "Result",
    "Run",
    "Scenario",
    "SolverError",
    "Synthesis",
    "complete",
    "edges",
    "from_laplacian",
    "grid",
    "k_nearest",
    "lti",
    "paper",
    "path",
    "random_regular",
    "ring",
    "simulate",
    "star",
    "sweep_loss",
    "sweep_sigma",
    "synthesize",
    "torus",
    "unicycle",
    "verify",
]

#: The paper's Table I: ``{estimator: {"mean_eta", "events", "rate"}}``.
PAPER_TABLE: Dict[str, Dict[str, float]] = {
    name: {"mean_eta": m, "events": ev, "rate": r}
    for name, m, ev, r in _native.paper_table()
}


def _drop_none(d: Mapping[str, Any]) -> Dict[str, Any]:
    return {k: v for k, v in d.items() if v is not None}


# --------------------------------------------------------------------- agents


class Agent:
    """An agent model: the ``[agent]`` table of a scenario file.

    Build one with :func:`unicycle`, :class:`LpvModel` or :func:`lti`. It is
    checked on construction by the library's scenario parser (as if it were a
    file), so a bad argument raises :class:`InputError` naming it.
    """

    def __init__(self, table: Mapping[str, Any], what: str = "etfc.Agent"):
        self.table: Dict[str, Any] = _drop_none(table)
        # Validate with the library's own parser, on a graph of two agents.
        Scenario._from_tables({"agent": self.table, "graph": {"kind": "complete", "agents": 2}}, what)

    def __repr__(self) -> str:
        return f"Agent({self.table.get('model')!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Agent) and _tables_equal(self.table, other.table)

    def __reduce__(self):
        return (Agent, (self.table,))


def _tables_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_tables_equal(a[k], b[k]) for k in a)
    return bool(np.array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object)))


def unicycle(
    mass: float = 1.0,
    inertia: float = 1.0,
    handle: float = 0.6,
    theta_range: Sequence[float] = (-1.0, 1.0),
    ts: float = 0.01,
) -> Agent:
    """The paper's dynamic unicycle with handle point (§V), Euler-discretized.

    State ``x = (x̃ᵈ, ỹᵈ, v_n, v_t)``, ``θ = v_t ∈ theta_range`` [m/s], input
    ``u = (force [N], torque [N·m])``, ``w`` on every state (nw = 4), output the
    handle-point position (ny = 2) in a rotating frame. ``mass`` [kg],
    ``inertia`` [kg·m²], ``handle`` [m], ``ts`` [s].
    """
    return Agent(
        {
            "model": "unicycle",
            "mass": mass,
            "inertia": inertia,
            "handle": handle,
            "theta_range": list(theta_range),
            "ts": ts,
        },
        "etfc.unicycle",
    )


def LpvModel(
    A: Any,
    Bu: Any,
    Bw: Any,
    Cy: Any,
    theta_min: Sequence[float],
    theta_max: Sequence[float],
    scheduling: Any,
    ts: float,
    form: str = "vertex",
    heading_rate: Optional[Sequence[float]] = None,
) -> Agent:
    """A polytopic LPV agent ``x⁺ = A(θ)x + B_u(θ)u + B_w(θ)w``, ``y = C_y(θ)x``,
    ``θ = C_θ x`` over the box ``Θ = [theta_min, theta_max]``.

    Each of ``A`` (nx × nx), ``Bu`` (nx × nu), ``Bw`` (nx × nw), ``Cy``
    (ny × nx) is one matrix (the same at every vertex) or a stack of matrices:
    ``(2^nθ, rows, cols)`` in the vertex order (the first scheduling variable
    varies fastest, min before max) for ``form="vertex"``, or ``(nθ + 1, rows,
    cols)`` = ``[M0, M1, …]`` with ``M(θ) = M0 + Σ θ_j M_j`` for
    ``form="affine"``. ``scheduling`` is ``C_θ`` (nθ × nx); ``ts`` [s];
    ``heading_rate`` ``c_φ`` (nx,) adds a rotating output frame.
    """
    table = {
        "model": "lpv",
        "ts": ts,
        "theta_min": _vector(theta_min),
        "theta_max": _vector(theta_max),
        "form": form,
        "A": A,
        "Bu": Bu,
        "Bw": Bw,
        "Cy": Cy,
        "scheduling": scheduling,
    }
    if heading_rate is not None:
        table["frame"] = {"heading_rate": heading_rate}
    return Agent(table, "etfc.LpvModel")


def _vector(v: Any) -> Any:
    a = np.asarray(v)
    return v if a.ndim != 0 else [v]


def lti(sys: Any, Bw: Any = None) -> Agent:
    """An LTI agent from any object with ``.A .B .C .dt`` (a discrete-time
    python-control ``StateSpace``): ``x⁺ = A x + B u + B_w w``, ``y = C x``.

    ``Bw`` defaults to ``B`` (the disturbance enters like the input). The
    feedthrough ``D`` must be zero. The model is an LPV model with one
    scheduling variable that is always 0 (``C_θ = 0``, ``Θ = [−1, 1]``).
    """
    for attr in ("A", "B", "C", "dt"):
        if not hasattr(sys, attr):
            raise InputError(f"etfc.lti: sys has no attribute `{attr}` (expected .A .B .C .dt)")
    dt = sys.dt
    if dt is None or isinstance(dt, bool) or not np.isscalar(dt) or not dt > 0:
        raise InputError(
            f"etfc.lti: sys.dt = {dt!r}: expected a discrete-time system with a sampling time > 0"
        )
    D = getattr(sys, "D", None)
    if D is not None and np.size(D) and np.any(np.asarray(D) != 0):
        raise InputError("etfc.lti: sys.D must be zero (etfc's agents have no feedthrough)")
    A = np.asarray(sys.A)
    nx = A.shape[0] if A.ndim == 2 else 0
    return Agent(
        {
            "model": "lpv",
            "ts": float(dt),
            "theta_min": [-1.0],
            "theta_max": [1.0],
            "A": A,
            "Bu": np.asarray(sys.B),
            "Bw": np.asarray(sys.B if Bw is None else Bw),
            "Cy": np.asarray(sys.C),
            "scheduling": np.zeros((1, nx)),
        },
        "etfc.lti",
    )


# --------------------------------------------------------------------- graphs


class Graph:
    """A communication graph: the ``[graph]`` table of a scenario file.

    Build one with :func:`complete`, :func:`ring`, :func:`path`, :func:`star`,
    :func:`random_regular`, :func:`k_nearest`, :func:`torus`, :func:`grid`,
    :func:`edges` or :func:`from_laplacian`; checked on construction by the
    library (connected, sizes, weights).
    """

    def __init__(self, table: Mapping[str, Any], what: str = "etfc.Graph"):
        self.table: Dict[str, Any] = _drop_none(table)
        Scenario._from_tables({"agent": {"model": "unicycle"}, "graph": self.table}, what)

    @property
    def agents(self) -> int:
        """Number of agents N."""
        return int(self.table["agents"])

    def __repr__(self) -> str:
        return f"Graph({self.table.get('kind')!r}, agents={self.table.get('agents')})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Graph) and _tables_equal(self.table, other.table)

    def __reduce__(self):
        return (Graph, (self.table,))


def _graph(kind: str, n: int, weight: Optional[float], normalized: bool, **kw: Any) -> Graph:
    t = {"kind": kind, "agents": n, "weight": weight, **kw}
    if normalized:
        t["normalized"] = True
    return Graph(t, f"etfc.{kind.replace('-', '_')}")


def complete(n: int, weight: Optional[float] = None, normalized: bool = False) -> Graph:
    """Every pair of the ``n`` agents connected (weight 1, times ``weight``)."""
    return _graph("complete", n, weight, normalized)


def ring(n: int, weight: Optional[float] = None, normalized: bool = False) -> Graph:
    """The cycle 1–2–…–n–1 (n ≥ 3)."""
    return _graph("ring", n, weight, normalized)


def path(n: int, weight: Optional[float] = None, normalized: bool = False) -> Graph:
    """The path 1–2–…–n."""
    return _graph("path", n, weight, normalized)


def star(n: int, weight: Optional[float] = None, normalized: bool = False) -> Graph:
    """Agent 1 linked to every other agent."""
    return _graph("star", n, weight, normalized)


def random_regular(
    n: int, degree: int, seed: int = 1, weight: Optional[float] = None, normalized: bool = False
) -> Graph:
    """A seeded random connected ``degree``-regular graph (same seed, same graph everywhere)."""
    return _graph("random-regular", n, weight, normalized, degree=degree, seed=seed)


def k_nearest(
    n: int, k: int, extra: int = 0, seed: int = 1, weight: Optional[float] = None,
    normalized: bool = False,
) -> Graph:
    """A ring lattice (each agent to its ``k`` nearest on each side) plus
    ``extra`` seeded random long-range edges per agent."""
    return _graph("k-nearest", n, weight, normalized, k=k, extra=extra, seed=seed)


def torus(rows: int, cols: int, weight: Optional[float] = None, normalized: bool = False) -> Graph:
    """A ``rows × cols`` lattice with wrap-around."""
    return _graph("torus", rows * cols, weight, normalized, rows=rows, cols=cols)


def grid(rows: int, cols: int, weight: Optional[float] = None, normalized: bool = False) -> Graph:
    """A ``rows × cols`` lattice without wrap-around."""
    return _graph("grid", rows * cols, weight, normalized, rows=rows, cols=cols)


def edges(
    n: int,
    edge_list: Iterable[Sequence[int]],
    weights: Optional[Sequence[float]] = None,
    weight: Optional[float] = None,
    normalized: bool = False,
) -> Graph:
    """An explicit undirected graph on agents ``1..n``: ``edge_list`` of pairs
    ``(i, j)`` (1-based), optional positive ``weights``, one per edge."""
    e = edge_list if isinstance(edge_list, np.ndarray) else list(edge_list)
    return _graph("edges", n, weight, normalized, edges=e, weights=weights)


def from_laplacian(L: Any, tol: float = 0.0) -> Graph:
    """The graph of a weighted Laplacian ``L = D − W`` (N × N numpy array):
    symmetric, off-diagonal entries ≤ 0, rows summing to 0 (within ``tol``
    times the largest entry). Edge ``(i, j)`` gets weight ``−L[i, j]``."""
    a = np.asarray(L)
    if a.dtype.kind not in "fiu":
        raise InputError(f"etfc.from_laplacian: L: expected real numbers, got dtype {a.dtype}")
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
        raise InputError(f"etfc.from_laplacian: L: expected an N × N matrix (N ≥ 2), got shape {a.shape}")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        i, j = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"etfc.from_laplacian: L[{i}, {j}] is not finite")
    scale = max(float(np.max(np.abs(a))), 1.0) * tol
    if np.any(np.abs(a - a.T) > scale):
        i, j = np.argwhere(np.abs(a - a.T) > scale)[0]
        raise InputError(f"etfc.from_laplacian: L is not symmetric (L[{i}, {j}] ≠ L[{j}, {i}])")
    off = a - np.diag(np.diag(a))
    if np.any(off > scale):
        i, j = np.argwhere(off > scale)[0]
        raise InputError(f"etfc.from_laplacian: L[{i}, {j}] = {a[i, j]} > 0: off-diagonal entries must be ≤ 0")
    rows = np.abs(a.sum(axis=1))
    if np.any(rows > scale * a.shape[0] + 0.0):
        i = int(np.argmax(rows))
        raise InputError(f"etfc.from_laplacian: row {i} of L sums to {a[i].sum()}, not 0")
    n = a.shape[0]
    pairs, ws = [], []
    for i in range(n):
        for j in range(i + 1, n):
            if a[i, j] < 0:
                pairs.append([i + 1, j + 1])
                ws.append(float(-a[i, j]))
    return Graph({"kind": "edges", "agents": n, "edges": pairs, "weights": ws}, "etfc.from_laplacian")


# --------------------------------------------------------------------- scenario


class Scenario:
    """A validated scenario: agent, graph, design, simulation, disturbances, faults.

    ``Scenario(agent, graph, design=None, simulation=None, disturbances=(),
    faults=None, name=None)`` takes an :class:`Agent`, a :class:`Graph` and
    dicts with the keys of the scenario file's sections (``docs/scenario.md``;
    numpy arrays are accepted for matrices). It is validated by the library's
    parser, the same code as for TOML files. Scenarios pickle (as TOML text).
    """

    __slots__ = ("_native",)

    def __init__(
        self,
        agent: Agent,
        graph: Graph,
        design: Optional[Mapping[str, Any]] = None,
        simulation: Optional[Mapping[str, Any]] = None,
        disturbances: Sequence[Mapping[str, Any]] = (),
        faults: Optional[Mapping[str, Any]] = None,
        name: Optional[str] = None,
    ):
        if not isinstance(agent, Agent):
            raise InputError(f"etfc.Scenario: agent: expected an etfc.Agent, got {type(agent).__name__}")
        if not isinstance(graph, Graph):
            raise InputError(f"etfc.Scenario: graph: expected an etfc.Graph, got {type(graph).__name__}")
        tables: Dict[str, Any] = {"name": name, "agent": agent.table, "graph": graph.table}
        if design:
            tables["design"] = dict(design)
        if simulation:
            tables["simulation"] = _simulation_table(simulation)
        if disturbances:
            tables["disturbance"] = [_disturbance_table(d) for d in disturbances]
        if faults:
            tables["faults"] = dict(faults)
        self._native = _native.Scenario.from_tables(tables, "etfc.Scenario")

    @classmethod
    def _wrap(cls, native: "_native.Scenario") -> "Scenario":
        s = cls.__new__(cls)
        s._native = native
        return s

    @classmethod
    def _from_tables(cls, tables: Mapping[str, Any], src: str) -> "Scenario":
        return cls._wrap(_native.Scenario.from_tables(dict(tables), src))

    @classmethod
    def paper(cls) -> "Scenario":
        """The paper's scenario (docs/method.md §7; ``scenarios/paper.toml``)."""
        return cls._wrap(_native.Scenario.paper())

    @classmethod
    def from_toml(cls, path_or_text: Union[str, "os.PathLike[str]"]) -> "Scenario":
        """A scenario from a TOML file (a path) or from TOML text (a string
        containing a newline or ``=``)."""
        s = str(path_or_text) if not isinstance(path_or_text, str) else path_or_text
        if isinstance(path_or_text, str) and ("\n" in s or "=" in s):
            return cls._wrap(_native.Scenario.from_toml_text(s))
        return cls._wrap(_native.Scenario.from_file(s))

    def to_toml(self) -> str:
        """The scenario as TOML text (for a file: its text, comments kept)."""
        return self._native.to_toml()

    def to_dict(self) -> Dict[str, Any]:
        """The scenario's tables as nested dicts and lists."""
        return self._native.to_dict()

    def replace(self, **sections: Any) -> "Scenario":
        """A copy with keys of sections replaced, e.g.
        ``sc.replace(design={"sigma": 2e-3}, faults={"drop": 0.1, "seed": 3})``;
        ``name="…"`` renames. Each section dict is merged into the existing one."""
        t = self.to_dict()
        for sec, val in sections.items():
            if sec == "name":
                t["name"] = val
            elif sec in ("disturbance", "disturbances"):
                t["disturbance"] = [_disturbance_table(d) for d in val]
            elif isinstance(val, Mapping):
                cur = dict(t.get(sec, {}))
                if sec == "simulation":
                    val = _simulation_table(val)
                cur.update(val)
                t[sec] = cur
            else:
                raise InputError(f"Scenario.replace: {sec}: expected a dict of keys of [{sec}]")
        if "name" not in t or t["name"] is None:
            t["name"] = self.name
        return Scenario._from_tables(t, "Scenario.replace")

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self._native.name

    @property
    def agents(self) -> int:
        """Number of agents N."""
        return self._native.agents

    @property
    def estimators(self) -> List[str]:
        """The estimators the scenario runs."""
        return list(self._native.estimators)

    @property
    def sigma(self) -> float:
        """The trigger level σ of the design."""
        return self._native.sigma

    @property
    def ts(self) -> float:
        """Sampling time Ts [s]."""
        return self._native.ts

    @property
    def steps(self) -> int:
        """Samples K of a run (T/Ts + 1)."""
        return self._native.steps

    @property
    def dims(self) -> Tuple[int, int, int, int, int]:
        """``(nx, nu, nw, ny, nθ)`` of the agent."""
        return tuple(self._native.dims)

    def lambdas(self) -> Tuple[float, float]:
        """``(λ2, λN)`` of the Laplacian."""
        return self._native.lambdas()

    def sigma_check(self) -> Tuple[float, bool]:
        """``(σ·λN², σ·λN² < 1)``: the LMI's necessary condition."""
        return self._native.sigma_check()

    def laplacian(self) -> np.ndarray:
        """The Laplacian, N × N."""
        return self._native.laplacian()

    def model(self) -> Dict[str, Any]:
        """The agent's vertex data: ``A`` (S, nx, nx), ``Bu`` (S, nx, nu), ``Bw``
        (S, nx, nw), ``Cy`` (S, ny, nx), ``theta`` (S, nθ), ``scheduling``
        (nθ, nx), ``theta_min``, ``theta_max``, ``ts``, ``heading_rate``."""
        return self._native.model()

    def __repr__(self) -> str:
        return repr(self._native)

    def __reduce__(self):
        return (Scenario._wrap, (self._native,))


def _simulation_table(sim: Mapping[str, Any]) -> Dict[str, Any]:
    t = dict(sim)
    if "reference_change" in t:
        t["reference_change"] = [dict(c) for c in t["reference_change"]]
    return t


def _disturbance_table(d: Mapping[str, Any]) -> Dict[str, Any]:
    t = dict(d)
    if "from_" in t:  # `from` is a Python keyword
        t["from"] = t.pop("from_")
    return t


def _native_of(scenario: Any, what: str) -> "_native.Scenario":
    if isinstance(scenario, Scenario):
        return scenario._native
    raise InputError(f"{what}: scenario: expected an etfc.Scenario, got {type(scenario).__name__}")


def _gains_of(gains: Any, what: str) -> Optional[Gains]:
    if gains is None or isinstance(gains, Gains):
        return gains
    if isinstance(gains, Synthesis):
        return gains.gains
    raise InputError(f"{what}: gains: expected etfc.Gains, etfc.Synthesis or None, got {type(gains).__name__}")


# --------------------------------------------------------------------- synthesis


@dataclass
class Synthesis:
    """A certified controller (paper Theorem 1).

    ``gains`` (:class:`Gains`: ``Fx`` (S, nu, nx), ``Fzeta`` (S, nu, ny),
    ``theta`` (S, nθ), ``certificate``), ``gamma`` (the certified ℓ2 bound),
    ``status`` (``"certified"``) and ``summary``: the keys of
    ``etfc synthesize --json`` (λ2, λN, the check, the solver report).
    """

    gains: Gains
    summary: Dict[str, Any]

    @property
    def gamma(self) -> float:
        """The certified ℓ2 bound γ."""
        return self.summary["gamma"]

    @property
    def status(self) -> str:
        """``"certified"`` (a failed synthesis raises instead)."""
        return self.summary["status"]

    @property
    def certificate(self) -> Optional[Dict[str, Any]]:
        """``{S, G1, G2, K1, t}`` as numpy arrays (t = γ²)."""
        return self.gains.certificate

    @property
    def Fx(self) -> np.ndarray:
        """``F_x`` at every vertex, (S, nu, nx)."""
        return self.gains.Fx

    @property
    def Fzeta(self) -> np.ndarray:
        """``F_ζ`` at every vertex, (S, nu, ny)."""
        return self.gains.Fzeta

    @property
    def check(self) -> Dict[str, Any]:
        """The independent check of the LMIs and the closed loops."""
        return self.summary["check"]

    def write(self, path: Union[str, "os.PathLike[str]"], overwrite: bool = False) -> None:
        """Writes the gains file exactly as ``etfc synthesize --out`` does."""
        self.gains.write(path, overwrite)


def synthesize(
    scenario: Scenario,
    objective: Optional[str] = None,
    max_iterations: Optional[int] = None,
    time_limit: Optional[float] = None,
) -> Synthesis:
    """Synthesizes gain-scheduled vertex gains and the ℓ2 bound γ (paper §IV).

    ``objective``: ``"centered"`` (the default of scenarios), ``"feasibility"``
    (as published) or ``"min-gamma"``; None keeps the scenario's.
    ``max_iterations`` (≥ 1) bounds every solver call's iterations, the same
    answer on every machine; ``time_limit`` (seconds, > 0) bounds the wall time
    of the whole synthesis; None keeps the scenario's (docs/synthesis.md).
    Raises :class:`InfeasibleError` when the LMI is proven infeasible and
    :class:`SolverError` when a solver fails or a limit is reached before a
    certified controller comes out. The GIL is released while it runs.
    """
    g, summary = _native.synthesize(
        _native_of(scenario, "etfc.synthesize"), objective, max_iterations, time_limit
    )
    return Synthesis(g, json.loads(summary))


# --------------------------------------------------------------------- simulation


@dataclass
class Result:
    """One estimator's run.

    Arrays (N agents, K samples, ny outputs; agent 1 first):

    - ``t`` (K,): sample times [s];
    - ``eta_norm`` (K,): ‖η_k‖₂ of the whole network (true positions);
    - ``messages`` (K,): messages sent at each step (all agents);
    - ``sent`` (N, K) bool: agent i sent at step k;
    - ``positions`` (N, K, ny): world positions p^i (units of the model);
    - ``headings`` (N, K): headings φ^i [rad] (zeros without a rotating frame).

    ``metrics``: ``mean_eta``, ``events``, ``rate``, ``steps_outside_theta``,
    ``l2_ratio``, ``steps``, ``agents``, ``events_per_agent``, ``wall_seconds``
    (and ``paper``, Table I, for the paper run): the CLI's ``results.json`` entry.
    """

    estimator: str
    metrics: Dict[str, Any]
    t: Optional[np.ndarray] = None
    eta_norm: Optional[np.ndarray] = None
    messages: Optional[np.ndarray] = None
    sent: Optional[np.ndarray] = None
    positions: Optional[np.ndarray] = None
    headings: Optional[np.ndarray] = None

    @property
    def mean_eta(self) -> float:
        """Mean formation error (1/K) Σ ‖η_k‖₂."""
        return self.metrics["mean_eta"]

    @property
    def events(self) -> int:
        """Trigger events (messages) of the whole network."""
        return self.metrics["events"]

    @property
    def rate(self) -> float:
        """Trigger rate events/(N·K)."""
        return self.metrics["rate"]

    def plot(self, kind: str = "error", ax: Any = None):
        """A matplotlib figure of the run: ``kind="error"`` the formation error
        ‖η‖₂ with each agent's trigger events (the paper's Fig. 5),
        ``"paths"`` the agents' paths in the plane (Fig. 4). Needs matplotlib
        (``pip install matplotlib``) and a recorded run. Returns the Axes."""
        return _plot.plot_result(self, kind, ax)


@dataclass
class Run:
    """A whole run: ``results`` (``{estimator: Result}``), ``report`` (the
    CLI's ``results.json`` as a dict), ``gains`` and, when they were
    synthesized, ``synthesis``; ``warnings`` of the re-check of given gains."""

    results: Dict[str, Result]
    report: Dict[str, Any]
    gains: Gains
    synthesis: Optional[Synthesis] = None
    warnings: List[str] = field(default_factory=list)

    def table(self) -> str:
        """The metrics table as text (with the paper's numbers for the paper run)."""
        lines = [f"{'estimator':<9} {'mean ‖η‖₂':>10} {'events':>7} {'rate':>8}"
                 + ("   paper: mean ‖η‖₂  events    rate" if self._paper() else "")]
        for name, r in self.results.items():
            line = f"{name.upper():<9} {r.mean_eta:>10.4f} {r.events:>7d} {r.rate:>8.4f}"
            p = r.metrics.get("paper")
            if p:
                line += f"   {p['mean_eta']:>16.4f} {p['events']:>7d} {p['rate']:>7.4f}"
            lines.append(line)
        return "\n".join(lines)

    def _paper(self) -> bool:
        return any("paper" in r.metrics for r in self.results.values())

    def plot(self, kind: str = "error"):
        """The paper's Fig. 5 (``"error"``: ‖η‖₂ and events, one panel per
        estimator) or Fig. 4 (``"paths"``). Returns the matplotlib Figure."""
        return _plot.plot_run(self, kind)


def _run(scenario: Any, gains: Any, estimators: Any, record: bool, paper: bool, what: str) -> Run:
    native = _native_of(scenario, what)
    g = _gains_of(gains, what)
    report_json, warnings, out_gains, order, records = _native.run(
        native, g, estimators, record, paper
    )
    report = json.loads(report_json)
    arrays = dict(records)
    results = {
        name: Result(name, report["estimators"][name], **arrays.get(name, {})) for name in order
    }
    synthesis = None
    if report.get("synthesis") is not None:
        synthesis = Synthesis(out_gains, report["synthesis"])
    return Run(results, report, out_gains, synthesis, list(warnings))


def simulate(
    scenario: Scenario,
    gains: Union[Gains, Synthesis, None] = None,
    estimators: Union[str, Sequence[str], None] = None,
    record: bool = True,
) -> Dict[str, Result]:
    """Simulates the closed-loop network with event-triggered communication.

    ``gains``: None synthesizes first (as ``etfc simulate`` does), else
    :class:`Gains` (e.g. ``Gains.read(path)``) or a :class:`Synthesis`.
    ``estimators``: None (the scenario's list), ``"all"`` (all three on a
    complete graph, ZOH and OLE otherwise), ``"zoh,ole"`` or a list of names.
    ``record=False`` keeps only the metrics (no arrays). Returns
    ``{estimator: Result}`` in run order; :func:`simulate_run` gives the whole
    :class:`Run`. The GIL is released while it runs.
    """
    return _run(scenario, gains, estimators, record, False, "etfc.simulate").results


def simulate_run(
    scenario: Scenario,
    gains: Union[Gains, Synthesis, None] = None,
    estimators: Union[str, Sequence[str], None] = None,
    record: bool = True,
) -> Run:
    """Like :func:`simulate`, returning the whole :class:`Run` (report, gains, synthesis)."""
    return _run(scenario, gains, estimators, record, False, "etfc.simulate_run")


def paper(record: bool = True) -> Run:
    """``etfc paper``: the paper's scenario, the synthesis, ZOH, OLE and CLE,
    with Table I's numbers in the report (``run.report`` equals
    ``etfc paper --json``)."""
    return _run(Scenario.paper(), None, None, record, True, "etfc.paper")


def verify(
    scenario: Scenario, gains: Union[Gains, Synthesis, None] = None, seed: int = 1, runs: int = 6
) -> Dict[str, Any]:
    """``etfc verify``: checks gains from any tool against the paper's
    guarantees (certificate, H∞, closed loops, ℓ2 simulation runs with
    ``seed``). Returns the report: ``gamma_claimed``, ``gamma_certified``,
    ``items`` (name, passed, value, detail) and ``passed``."""
    return json.loads(
        _native.verify(_native_of(scenario, "etfc.verify"), _gains_of(gains, "etfc.verify"), seed, runs)
    )


def sweep_sigma(
    scenario: Scenario, sigmas: Iterable[float], estimators: Union[str, Sequence[str], None] = None
) -> List[Dict[str, Any]]:
    """``etfc sweep --sigma``: for each σ a synthesis and every estimator, in
    parallel. Returns one dict per σ: ``sigma``, ``status``, ``gamma``,
    ``message``, ``results`` (metrics per estimator)."""
    return json.loads(
        _native.sweep_sigma(_native_of(scenario, "etfc.sweep_sigma"), [float(s) for s in sigmas], estimators)
    )


def sweep_loss(
    scenario: Scenario,
    drops: Iterable[float],
    gains: Union[Gains, Synthesis, None] = None,
    estimators: Union[str, Sequence[str], None] = None,
) -> List[Dict[str, Any]]:
    """``etfc sweep --loss``: one set of gains (given, or synthesized at the
    scenario's σ), every estimator at every message-loss probability in
    ``drops`` (in [0, 1)), with the scenario's fault delay and seed. Returns one
    dict per probability: ``drop``, ``status``, ``results``, ``failures``."""
    _gamma, points = _native.sweep_loss(
        _native_of(scenario, "etfc.sweep_loss"),
        [float(p) for p in drops],
        _gains_of(gains, "etfc.sweep_loss"),
        estimators,
    )
    return json.loads(points)


from . import _plot  # noqa: E402  (needs Result and Run defined)
