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
ioc-mujoco table --matrix "(nominal)" runs/test_set/results.csv
ioc-mujoco table --matrix "(robust)" runs/test_set/results.csv
ioc-mujoco study --budget small --out /tmp/study-pelican-small --overwrite

# docs/guide/study.md: a study of two seeds on the test arm
ioc-mujoco study --model tests/data/arms/vertical.xml --set duration=6.0 --budget small --seeds 2 --out /tmp/study-vertical-small --overwrite

# docs/guide/chain.md: the signal chain
python experiments/mujoco_delay.py
python experiments/chain_cost.py
ioc-mujoco margins --scenario tuned --scenario tuned_robust --scenario tuned_pd --scenario tuned_pd_robust --scenario tuned_pid --scenario tuned_pid_robust --scenario tuned_ct --scenario tuned_ct_robust --scenario tuned_sl --scenario tuned_sl_robust
ioc-mujoco margins --model seven_joint_arm
ioc-mujoco margins --chain lab
