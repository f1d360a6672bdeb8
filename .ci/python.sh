#!/usr/bin/env bash
# The Python package's CI: a fresh virtual environment, the package built from
# source (maturin, through pip), its pytest suite. Needs the CLI binary for the
# bit-for-bit tests (built here if target/release/etfc is missing).
# Run from anywhere: bash .ci/python.sh
set -euo pipefail
cd "$(dirname "$0")/.."

PY="${PYTHON:-python3}"
VENV=.venv-ci
start=$(date +%s)

# The pyo3 build needs a Python ≥ 3.9 with venv and pip.
"$PY" -c 'import sys; assert sys.version_info >= (3, 9), sys.version' \
  || { echo "python.sh: needs Python >= 3.9"; exit 1; }
if ! "$PY" -m venv --help >/dev/null 2>&1; then
  echo "installing python3-venv"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq && apt-get install -y -qq python3-venv python3-pip >/dev/null
fi

rm -rf "$VENV"
"$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q "maturin>=1.9.4,<2" numpy pytest control "dask[distributed]" matplotlib "mcap>=1.2,<2" "mcap-protobuf-support>=0.5,<1"
echo "python.sh: venv ready after $(( $(date +%s) - start )) s"

# The CLI for the bit-for-bit comparisons (cargo test --workspace builds it too).
[ -x target/release/etfc ] || cargo build --release -p etfc-cli

# The package, built from source into the venv (shares target/ with cargo).
"$VENV/bin/python" -m pip install -q ./crates/etfc-py
echo "python.sh: etfc installed after $(( $(date +%s) - start )) s"

# The tests; run from the tests' directory so that `import etfc` is the
# installed package. pytest's exit 5 (no test collected) is a failure here.
set +e
(cd crates/etfc-py && MPLBACKEND=Agg ETFC_BIN="$PWD/../../target/release/etfc" \
  "../../$VENV/bin/python" -m pytest -q tests)
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "python.sh: pytest collected no test"
  exit 1
fi
echo "python.sh: done in $(( $(date +%s) - start )) s (pytest exit $rc)"
exit "$rc"
