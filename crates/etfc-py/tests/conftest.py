"""Shared fixtures: the `etfc` binary (built if missing) and JSON helpers."""

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]


def _masked(v):
    """`v` with every key ending in "seconds" (a wall time) set to None."""
    if isinstance(v, dict):
        return {k: (None if k.endswith("seconds") else _masked(x)) for k, x in v.items()}
    if isinstance(v, list):
        return [_masked(x) for x in v]
    return v


@pytest.fixture(scope="session")
def masked():
    return _masked


@pytest.fixture(scope="session")
def etfc_bin():
    """The CLI binary: $ETFC_BIN, else target/release/etfc (built if missing)."""
    p = os.environ.get("ETFC_BIN")
    if p:
        return p
    b = REPO / "target" / "release" / "etfc"
    if not b.exists():
        subprocess.run(
            ["cargo", "build", "--release", "-p", "etfc-cli"], cwd=REPO, check=True
        )
    return str(b)


@pytest.fixture(scope="session")
def cli(etfc_bin):
    """Runs the CLI; returns the CompletedProcess (text)."""

    def run(*args, check=True):
        r = subprocess.run([etfc_bin, *map(str, args)], capture_output=True, text=True)
        if check and r.returncode != 0:
            raise AssertionError(f"etfc {' '.join(map(str, args))}: exit {r.returncode}\n{r.stderr}")
        return r

    return run
