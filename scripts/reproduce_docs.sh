#!/usr/bin/env bash
# The docs' commands that take minutes to hours, in the order that makes their figures. The docs
# test (tests/test_docs.py) checks that every block marked "run by scripts/reproduce_docs.sh" is
# here verbatim; run this script to remake the published figures (hours on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
python - <<'PY'
import sys, mujoco, numpy, rerun
print(f"python {sys.version.split()[0]}, mujoco {mujoco.__version__}, numpy {numpy.__version__}, rerun-sdk {rerun.__version__}")
PY

# docs/results/study.md: the fair study on the paper's arm
ioc-mujoco tune --write
ioc-mujoco sweep studies/test_set.toml --out runs/test_set
ioc-mujoco table runs/test_set/results.csv --figure docs/results/test_set.png
ioc-mujoco table --startup runs/test_set/results.csv
