"""The sliding-mode controller of ``sliding_mode.py`` in the batched protocol: one call drives
B arms, with (B, n) arrays, so that ``simulate_batch``, sweeps and ``tune`` step the arms in
lockstep in C and call Python once per control period for all of them.

    ioc-mujoco tune --kinds examples/batched_sliding_mode.py:BatchedSlidingMode
    # a sweep: control.kind = "examples/batched_sliding_mode.py:BatchedSlidingMode"

The law is the same, row by row (numpy's elementwise operations give each arm the doubles of
its single run): with s = (dq - dq_ref) + lam (q - q_ref), u = -kd s - k sat(s / width), the
gains in units of each arm's torque limits.
"""

from __future__ import annotations

import numpy as np


class BatchedSlidingMode:
    batched = True  # the batched controller protocol: reset(arms), (B, n) arrays

    def __init__(self, lam: float = 20.0, k: float = 0.2, kd: float = 0.02, width: float = 0.5):
        self.lam, self.k, self.kd, self.width = lam, k, kd, width

    def reset(self, arms) -> None:
        limit = np.array([arm.torque_limit for arm in arms], dtype=float)  # (B, n)
        unit = np.where(np.isfinite(limit), limit, 1.0)
        self.k_j, self.kd_j = self.k * unit, self.kd * unit
        self.s = np.zeros(limit.shape)
        self.switching = np.zeros(limit.shape)

    def __call__(self, t, q, dq, q_ref, dq_ref):
        self.s = (dq - dq_ref) + self.lam * (q - q_ref)
        switch = -self.k_j * np.clip(self.s / self.width, -1.0, 1.0)
        u = -self.kd_j * self.s + switch
        self.switching = np.abs(switch) / np.maximum(np.abs(u), 1e-12)
        return u

    def signals(self) -> dict:  # one row per arm
        return {"s": self.s, "switching_share": self.switching}

    search_space = {  # noqa: RUF012
        "lam": (1.0, 200.0, "log"),
        "k": (1e-3, 1.0, "log"),
        "kd": (1e-4, 1.0, "log"),
        "width": (1e-3, 10.0, "log"),
    }
