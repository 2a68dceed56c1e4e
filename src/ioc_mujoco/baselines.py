"""Baseline controllers behind the same interface as the paper's: PD and computed torque.

Both fill the identifier and cost columns of a row with NaN (they have neither) and clip their
torque to the same actuator limits. ``ComputedTorque`` is model-based on the *nominal* MJCF,
compiled without the scenario's perturbations, so that it suffers from them as a real
model-based controller would.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from . import reference
from .scenario import Scenario


def _clip(u: float, lim: float) -> float:
    return -lim if u < -lim else (lim if u > lim else u)


class _Baseline:
    """What the baselines share: torque limits, and NaN in the identifier and cost columns."""

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...]):
        self.n = scenario.n_joints
        self.limit = [float(x) for x in torque_limit]
        self.resets = [0] * (2 * self.n)  # no EKF, so never a covariance reset
        self._pad = [math.nan] * (14 * self.n)

    def reset(self) -> None:
        pass

    def observe(self, q, dq, row) -> None:
        row += self._pad


class PD(_Baseline):
    """u = kp (q_ref - q) + kd (dq_ref - dq), per joint, clipped to the torque limits."""

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...]):
        super().__init__(scenario, torque_limit)
        self.kp = list(scenario.control.kp)
        self.kd = list(scenario.control.kd)

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        rq, rdq = ref_now
        u = [
            _clip(self.kp[i] * (rq[i] - q[i]) + self.kd[i] * (rdq[i] - dq[i]), self.limit[i])
            for i in range(self.n)
        ]
        row += self._pad
        return u


class ComputedTorque(_Baseline):
    """u = M(q) (ddq_ref + kd e' + kp e) + c(q, dq) - passive(dq) on the nominal model.

    kp = w^2 and kd = 2 w for the bandwidth w of each joint (critically damped error dynamics).
    MuJoCo's inverse dynamics (mj_inverse) of the nominal model gives the bracket's torque.
    """

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...]):
        from .plants.mujoco_arm import build_spec

        super().__init__(scenario, torque_limit)
        self.model = build_spec(scenario, perturbed=False).compile()
        self.data = mujoco.MjData(self.model)
        w = np.array(scenario.control.ct_bandwidth)
        self.kp, self.kd = (w * w).tolist(), (2.0 * w).tolist()
        t = np.arange(scenario.steps + 1) * scenario.control.period
        self.ddq_ref = reference.sample_acceleration(list(scenario.reference), t).tolist()
        self.k = 0

    def reset(self) -> None:
        self.k = 0
        mujoco.mj_resetData(self.model, self.data)

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        rq, rdq = ref_now
        acc = self.ddq_ref[self.k]
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = dq
        d.qacc[:] = [
            acc[i] + self.kd[i] * (rdq[i] - dq[i]) + self.kp[i] * (rq[i] - q[i])
            for i in range(self.n)
        ]
        mujoco.mj_inverse(self.model, d)
        u = [_clip(float(v), lim) for v, lim in zip(d.qfrc_inverse, self.limit, strict=True)]
        self.k += 1
        row += self._pad
        return u


def make_controller(scenario: Scenario, torque_limit: tuple[float, ...]):
    """The controller ``control.kind`` names."""
    from .neural_controller import InverseOptimalNeural

    kinds = {"inverse_optimal": InverseOptimalNeural, "pd": PD, "computed_torque": ComputedTorque}
    return kinds[scenario.control.kind](scenario, torque_limit)
