"""The sliding-mode controller of ``sliding_mode.py`` in the batched protocol: one call drives
B arms, with (B, n) arrays, so that ``simulate_batch``, sweeps and ``tune`` step the arms in
lockstep in C and call Python once per control period for all of them.

    ioc-mujoco tune --kinds examples/batched_sliding_mode.py:BatchedSlidingMode
    # a sweep: control.kind = "examples/batched_sliding_mode.py:BatchedSlidingMode"

The law, the signals and the search space are SlidingMode's: its operations are elementwise,
so on (B, n) arrays they give each arm the doubles of its single run. Only ``reset`` differs:
it takes the B arms and keeps their gains as (B, n) arrays, in units of each arm's limits.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # its sibling, sliding_mode.py
from sliding_mode import SlidingMode  # noqa: E402


class BatchedSlidingMode(SlidingMode):
    batched = True  # the batched controller protocol: reset(arms), (B, n) arrays

    def reset(self, arms) -> None:
        limit = np.array([arm.torque_limit for arm in arms], dtype=float)  # (B, n)
        unit = (
            np.where(np.isfinite(limit), limit, 1.0)
            if self.scale == "limit"
            else np.ones(limit.shape)
        )
        self.k_j, self.kd_j = self.k * unit, self.kd * unit
        self.s = np.zeros(limit.shape)
        self.switching = np.zeros(limit.shape)
