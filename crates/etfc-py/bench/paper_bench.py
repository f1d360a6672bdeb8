"""The paper pipeline from Python against the CLI, side by side.

    python crates/etfc-py/bench/paper_bench.py [--repeat 15] [--bin target/release/etfc]

Times `etfc paper --json` (a process: start-up, synthesis, three simulations,
JSON on stdout) and `etfc.paper(record=False)` in this interpreter (the same
pipeline, report parsed into a dict), alternating the two, and prints the
median and best of each and their ratio (Python / CLI). The Python call does
not pay the process start-up; `--record` adds the numpy time series.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import subprocess
import time

import etfc

REPO = pathlib.Path(__file__).resolve().parents[3]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeat", type=int, default=15)
    p.add_argument("--bin", default=str(REPO / "target" / "release" / "etfc"))
    p.add_argument("--record", action="store_true", help="also record the time series as numpy arrays")
    a = p.parse_args()
    etfc.paper(record=False)  # warm-up (page cache, BLAS threads)
    subprocess.run([a.bin, "paper", "--json"], check=True, capture_output=True)
    cli, py = [], []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        subprocess.run([a.bin, "paper", "--json"], check=True, capture_output=True)
        cli.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        etfc.paper(record=a.record)
        py.append(time.perf_counter() - t0)
    mc, mp = statistics.median(cli), statistics.median(py)
    print(f"etfc paper --json (process): median {mc * 1e3:8.1f} ms, best {min(cli) * 1e3:8.1f} ms")
    print(f"etfc.paper({'record=True' if a.record else 'record=False'}):      "
          f"median {mp * 1e3:8.1f} ms, best {min(py) * 1e3:8.1f} ms")
    print(f"ratio Python / CLI: median {mp / mc:.3f}, best {min(py) / min(cli):.3f} "
          f"({a.repeat} alternating runs)")


if __name__ == "__main__":
    main()
