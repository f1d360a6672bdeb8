"""Figures of runs with matplotlib (optional): the paper's Fig. 4 and Fig. 5."""

from __future__ import annotations

from typing import Any

import numpy as np


def _plt():
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "etfc plots need matplotlib: pip install matplotlib (or etfc[plot])"
        ) from e
    return plt


def _need_record(result: Any) -> None:
    if result.t is None:
        raise ValueError(
            f"{result.estimator}: the run was not recorded (simulate(..., record=True))"
        )


def _error_axes(ax: Any, result: Any) -> None:
    """‖η‖₂ over t, and a tick per trigger event of each agent below it (Fig. 5)."""
    _need_record(result)
    t, eta = result.t, result.eta_norm
    ax.plot(t, eta, color="C0", lw=1.2, label="‖η‖₂")
    top = float(np.max(eta)) if eta.size else 1.0
    n = result.sent.shape[0]
    for i in range(n):
        k = np.nonzero(result.sent[i])[0]
        y = -top * 0.06 * (i + 1)
        ax.plot(t[k], np.full(k.shape, y), "|", ms=4, color=f"C{(i % 9) + 1}",
                label=f"events agent {i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖η‖₂")
    ax.set_title(
        f"{result.estimator.upper()}: mean ‖η‖₂ = {result.mean_eta:.4f}, "
        f"{result.events} events"
    )
    ax.grid(True, alpha=0.3)


def _paths_axes(ax: Any, result: Any) -> None:
    """World paths of every agent (the first two outputs), Fig. 4."""
    _need_record(result)
    p = result.positions
    if p.shape[2] < 2:
        for i in range(p.shape[0]):
            ax.plot(result.t, p[i, :, 0], label=f"agent {i + 1}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("p")
    else:
        for i in range(p.shape[0]):
            ax.plot(p[i, :, 0], p[i, :, 1], label=f"agent {i + 1}")
            ax.plot(p[i, -1, 0], p[i, -1, 1], "o", color=ax.lines[-1].get_color())
        ax.set_xlabel("p₁")
        ax.set_ylabel("p₂")
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{result.estimator.upper()}: paths")
    ax.grid(True, alpha=0.3)


_KINDS = {"error": _error_axes, "paths": _paths_axes}


def _kind(kind: str):
    try:
        return _KINDS[kind]
    except KeyError:
        from . import InputError

        raise InputError(f"plot: kind `{kind}`: expected one of {', '.join(_KINDS)}") from None


def plot_result(result: Any, kind: str, ax: Any) -> Any:
    draw = _kind(kind)
    if ax is None:
        _fig, ax = _plt().subplots(figsize=(7, 3.5))
    draw(ax, result)
    ax.legend(fontsize="small", loc="upper right")
    return ax


def plot_run(run: Any, kind: str) -> Any:
    draw = _kind(kind)
    results = list(run.results.values())
    fig, axes = _plt().subplots(len(results), 1, figsize=(7, 2.6 * len(results)), squeeze=False,
                                sharex=(kind == "error"))
    for ax, r in zip(axes[:, 0], results):
        draw(ax, r)
    axes[0, 0].legend(fontsize="small", loc="upper right")
    fig.tight_layout()
    return fig
