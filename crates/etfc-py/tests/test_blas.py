"""OpenBLAS's idle worker threads (docs/python.md): importing etfc stops the
ones its OpenBLAS started when the extension module was loaded."""

import os
import subprocess
import sys

import pytest

# The threads of this process, counted before and after `import etfc` in a
# fresh interpreter (numpy, which etfc imports, starts its own BLAS's
# workers first: they are counted in both).
COUNT = """
import os, numpy
before = len(os.listdir('/proc/self/task'))
import etfc
after = len(os.listdir('/proc/self/task'))
print(before, after)
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="Linux only")
def test_import_leaves_no_idle_blas_workers():
    env = dict(os.environ)
    # OpenBLAS starts one worker per core (fewer with these set).
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "GOTO_NUM_THREADS"):
        env.pop(var, None)
    out = subprocess.run(
        [sys.executable, "-c", COUNT], env=env, capture_output=True, text=True, check=True
    )
    before, after = map(int, out.stdout.split())
    assert after <= before, (
        f"{after - before} more threads after `import etfc` ({before} -> {after}): "
        "OpenBLAS's workers were not stopped"
    )
