"""The paper's own plant: the explicit-Euler two-link model of eq. (36).

Its physical parameters are read from the same compiled MJCF as the MuJoCo plant, so both plants
always describe the same robot (and the same perturbations).
"""

from __future__ import annotations

import math

from ..arms.dynamics import two_link_parameters
from ..errors import ScenarioError
from ..scenario import Scenario
from .mujoco_arm import MujocoArm


class EulerArm:
    """q_{k+1} = q_k + T dq_k;  dq_{k+1} = dq_k + T D(q_k)^-1 (u_k - V(q_k, dq_k) - F(dq_k))."""

    def __init__(self, scenario: Scenario, arm: MujocoArm):
        self.params = two_link_parameters(arm.model)
        self.xml = arm.xml
        self.model = arm.model  # for drawing only: the log's poses come from its kinematics
        self.joint_names = arm.joint_names
        self.layout, self.assets, self.notes = arm.layout, arm.assets, arm.notes
        if not arm.layout.simple:
            raise ScenarioError(
                "plant.kind: euler is eq. (36)'s two-link arm: its model must "
                "be two hinges with gear-1 motors and nothing else"
            )
        self.torque_limit = arm.torque_limit
        self.T = scenario.control.period
        self._x0 = (*scenario.plant.initial_q, *scenario.plant.initial_dq)
        p = self.params
        # Constant parts of D(q), eq. (36).
        self._a = p["m1"] * p["lc1"] ** 2 + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2)
        self._a += p["I1"] + p["I2"]
        self._b = p["m2"] * p["l1"] * p["lc2"]
        self._d22 = p["m2"] * p["lc2"] ** 2 + p["I2"]
        self.reset()

    def reset(self) -> None:
        self._q1, self._q2, self._dq1, self._dq2 = self._x0
        self._tau = (0.0, 0.0)

    def external_torque(self, tau: list[float]) -> None:
        """A disturbance torque per joint, added to u until changed."""
        self._tau = (float(tau[0]), float(tau[1]))

    def state(self) -> tuple[list[float], list[float]]:
        return [self._q1, self._q2], [self._dq1, self._dq2]

    def step(self, u: list[float]) -> None:
        q1, q2, dq1, dq2, T = self._q1, self._q2, self._dq1, self._dq2, self.T
        c2, s2, b, d22 = math.cos(q2), math.sin(q2), self._b, self._d22
        d11 = self._a + 2.0 * b * c2
        d12 = d22 + b * c2
        v1 = -b * s2 * (2.0 * dq1 * dq2 + dq2 * dq2)
        v2 = b * s2 * dq1 * dq1
        r1 = u[0] + self._tau[0] - v1 - self.params["mu1"] * dq1
        r2 = u[1] + self._tau[1] - v2 - self.params["mu2"] * dq2
        det = d11 * d22 - d12 * d12
        self._q1 = q1 + T * dq1
        self._q2 = q2 + T * dq2
        self._dq1 = dq1 + T * (d22 * r1 - d12 * r2) / det
        self._dq2 = dq2 + T * (-d12 * r1 + d11 * r2) / det
