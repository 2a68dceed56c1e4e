"""A controller from outside the package: model-free sliding-mode control with a boundary layer.

    ioc-mujoco run --model seven_joint_arm \
        --set 'control.kind="examples/sliding_mode.py:SlidingMode"'
    ioc-mujoco run --set 'control.kind="examples/sliding_mode.py:SlidingMode"' \
        --set 'control.params={lam = 40.0, k = 0.3, width = 0.2}'

It follows ioc-mujoco's controller protocol (``ioc_mujoco.control.protocol``) and imports
nothing from ioc-mujoco: with s = (dq - dq_ref) + lam (q - q_ref) per joint,

    u = -kd s - k sat(s / width),

the PD-like term plus a switching term, smoothed inside a boundary layer of the given width,
that rejects bounded unmodelled torques (gravity, friction) up to k. The gains are in units of
each joint's torque limit where one is given (``scale="limit"``), so that one set of numbers
suits arms of any size. It logs s and the switching term's share of the torque as signals.
"""

from __future__ import annotations

import numpy as np


class SlidingMode:
    def __init__(
        self,
        lam: float = 20.0,
        k: float = 0.2,
        kd: float = 0.02,
        width: float = 0.5,
        scale: str = "limit",
    ):
        if scale not in ("limit", "absolute"):
            raise ValueError("scale must be 'limit' or 'absolute'")
        self.lam, self.k, self.kd, self.width, self.scale = lam, k, kd, width, scale

    def reset(self, arm) -> None:
        n = arm.n_joints
        limit = np.asarray(arm.torque_limit, dtype=float)
        unit = np.where(np.isfinite(limit), limit, 1.0) if self.scale == "limit" else np.ones(n)
        self.k_j, self.kd_j = self.k * unit, self.kd * unit
        self.s = np.zeros(n)
        self.switching = np.zeros(n)

    def __call__(self, t, q, dq, q_ref, dq_ref):
        self.s = (dq - dq_ref) + self.lam * (q - q_ref)
        switch = -self.k_j * np.clip(self.s / self.width, -1.0, 1.0)
        u = -self.kd_j * self.s + switch
        self.switching = np.abs(switch) / np.maximum(np.abs(u), 1e-12)
        return u

    def signals(self) -> dict:
        return {"s": self.s, "switching_share": self.switching}

    # For `ioc-mujoco tune --kinds examples/sliding_mode.py:SlidingMode`: (low, high, scale)
    search_space = {  # noqa: RUF012
        "lam": (1.0, 200.0, "log"),
        "k": (1e-3, 1.0, "log"),
        "kd": (1e-4, 1.0, "log"),
        "width": (1e-3, 10.0, "log"),
    }
