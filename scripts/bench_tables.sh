#!/usr/bin/env bash
# The figures of docs/results/vector_speed.md (many arms per call), then those of the logged run's
# margin in docs/results/performance.md.
# Each takes minutes; run on a machine as quiet as can be had (the load average is printed).
set -euo pipefail
cd "$(dirname "$0")/.."
ioc-mujoco bench --vector --arms 64 --duration 5 --repeats 3
python experiments/bench_vector_parts.py --repeats 3
python experiments/bench_vector_parts.py --repeats 3
python experiments/bench_logging.py --repeats 9
python experiments/bench_logging.py --five
