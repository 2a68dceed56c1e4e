"""Baseline controllers behind the same interface as the paper's.

- ``PD``: u = kp e + kd e', model-free.
- ``PID``: PD plus ki times the integral of e, with anti-windup by conditional integration.
- ``ComputedTorque``: MuJoCo's inverse dynamics of the *nominal* MJCF with critically damped
  error dynamics of bandwidth w per joint.
- ``SlotineLi``: adaptive computed torque (Slotine and Li, 1987) with the two-link planar arm's
  analytic regressor; its parameter estimates start at the nominal model's values and adapt
  on-line.

None of them writes columns of its own into a run's rows (``columns()`` is empty); all clip
their torque to the actuator limits. Model-based baselines receive their nominal model when built
(``nominal``, a compiled ``mujoco.MjModel`` without the scenario's perturbations), so that they
suffer from the perturbations as a real model-based controller would. ``kernel/controllers.c``
transcribes each ``step`` operation by operation (the tests compare them bit for bit).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..arms.dynamics import regressor_parameters
from ..arms.mjcf import home_qpos, layout
from ..errors import ScenarioError
from ..scenario import Scenario
from ..scenario.kinds import KINDS as BUILTIN
from .protocol import Builtin

N_THETA = 7  # Slotine-Li parameters: D11 constant, m2 l1 lc2, D22, mu1, mu2, fc1, fc2


def _clip(u: float, lim: float) -> float:
    return -lim if u < -lim else (lim if u > lim else u)


class _Baseline(Builtin):
    """What the baselines share: torque limits, and no columns of their own."""

    needs_nominal = False

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...]):
        self.n = scenario.n_joints
        self.period = scenario.control.period
        self.limit = [float(x) for x in torque_limit]
        self.resets = [0] * (2 * self.n)  # no EKF, so never a covariance reset
        self.kp = list(scenario.control.kp)
        self.kd = list(scenario.control.kd)

    def _restart(self) -> None:
        pass

    def observe(self, q, dq, row) -> None:
        """The last state of a run: nothing to learn from it, no columns of its own."""


class PD(_Baseline):
    """u = kp (q_ref - q) + kd (dq_ref - dq), per joint, clipped to the torque limits."""

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        rq, rdq = ref_now[0], ref_now[1]
        u = [
            _clip(self.kp[i] * (rq[i] - q[i]) + self.kd[i] * (rdq[i] - dq[i]), self.limit[i])
            for i in range(self.n)
        ]
        return u


class PID(_Baseline):
    """u = kp e + kd e' + ki sum(T e), clipped; the integral stops while it would wind up.

    Conditional integration: the integral is not advanced while the output saturates and the
    error drives it further into saturation.
    """

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...]):
        super().__init__(scenario, torque_limit)
        self.ki = list(scenario.control.ki)
        self.reset()

    def _restart(self) -> None:
        self.integ = [0.0] * self.n

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        rq, rdq = ref_now[0], ref_now[1]
        u = []
        for i in range(self.n):
            e = rq[i] - q[i]
            raw = self.kp[i] * e + self.kd[i] * (rdq[i] - dq[i]) + self.ki[i] * self.integ[i]
            v = _clip(raw, self.limit[i])
            if raw == v or (raw > v and e < 0.0) or (raw < v and e > 0.0):
                self.integ[i] = self.integ[i] + self.period * e
            u.append(v)
        return u


class ComputedTorque(_Baseline):
    """u = M(q) (ddq_ref + kd e' + kp e) + c(q, dq) - passive(dq) on the nominal model.

    kp = w^2 and kd = 2 w for the bandwidth w of each joint (critically damped error dynamics).
    MuJoCo's inverse dynamics (mj_inverse) of the nominal model gives the bracket's torque.
    """

    needs_nominal = True

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...], nominal):
        super().__init__(scenario, torque_limit)
        self.model = nominal
        self.data = mujoco.MjData(self.model)
        self.layout = layout(nominal, joints=scenario.plant.joints)
        # Joints it does not control are not measured: the model holds them at their start
        # pose, at rest.
        self._home, _ = home_qpos(nominal)
        w = np.array(scenario.control.ct_bandwidth)
        self.kp, self.kd = (w * w).tolist(), (2.0 * w).tolist()

    def _restart(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._home

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        rq, rdq, acc = ref_now
        d = self.data
        qacc = [
            acc[i] + self.kd[i] * (rdq[i] - dq[i]) + self.kp[i] * (rq[i] - q[i])
            for i in range(self.n)
        ]
        if self.layout.simple:
            d.qpos[:] = q
            d.qvel[:] = dq
            d.qacc[:] = qacc
            mujoco.mj_inverse(self.model, d)
            tau = d.qfrc_inverse
        else:
            lay = self.layout
            d.qpos[list(lay.qpos_adr)] = q
            d.qvel[list(lay.dof_adr)] = dq
            d.qacc[list(lay.dof_adr)] = qacc
            mujoco.mj_inverse(self.model, d)
            tau = d.qfrc_inverse[list(lay.dof_adr)]
        u = [_clip(float(v), lim) for v, lim in zip(tau, self.limit, strict=True)]
        return u


class SlotineLi(_Baseline):
    """Adaptive computed torque of Slotine and Li on the two-link planar arm.

    With e = q - q_ref, v = dq_ref - L e, a = ddq_ref - L e', s = e' + L e (L = ``sl_lambda``):
    u = Y(q, dq, v, a) theta - Kd s and theta <- theta - T Gamma Y' s. Y is the analytic regressor
    of M(q) a + C(q, dq) v + F v + Fc tanh(dq / ``sl_fc_width``) for
    theta = [D11 constant, m2 l1 lc2, D22, mu1, mu2, fc1, fc2].

    What it needs from the model: the structure (two revolute joints in a horizontal plane, so
    that the regressor above is exact) and an initial estimate, read from the nominal MJCF.
    It is never told the perturbations; the estimates adapt to them.
    """

    needs_nominal = True

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...], nominal):
        super().__init__(scenario, torque_limit)
        if self.n != 2:
            raise ScenarioError("control.kind: slotine_li needs the two-link planar arm")
        c = scenario.control
        self.lam, self.kd = list(c.sl_lambda), list(c.sl_kd)
        self.gain = list(c.sl_gain)
        self.fc_width = c.sl_fc_width
        self.theta0 = regressor_parameters(nominal)
        self.reset()

    def _restart(self) -> None:
        self.theta = list(self.theta0)

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        rq, rdq, acc = ref_now
        th, lam, fcw = self.theta, self.lam, self.fc_width
        e1, e2 = q[0] - rq[0], q[1] - rq[1]
        de1, de2 = dq[0] - rdq[0], dq[1] - rdq[1]
        v1, v2 = rdq[0] - lam[0] * e1, rdq[1] - lam[1] * e2
        a1, a2 = acc[0] - lam[0] * de1, acc[1] - lam[1] * de2
        s1, s2 = de1 + lam[0] * e1, de2 + lam[1] * e2
        cq, sq = math.cos(q[1]), math.sin(q[1])
        y1 = (
            a1,
            2.0 * cq * a1 + cq * a2 - sq * (dq[1] * v1 + (dq[0] + dq[1]) * v2),
            a2,
            v1,
            0.0,
            math.tanh(dq[0] / fcw),
            0.0,
        )
        y2 = (0.0, cq * a1 + sq * dq[0] * v1, a1 + a2, 0.0, v2, 0.0, math.tanh(dq[1] / fcw))
        t1 = t2 = 0.0
        for j in range(N_THETA):
            t1 = t1 + y1[j] * th[j]
            t2 = t2 + y2[j] * th[j]
        t1 = t1 - self.kd[0] * s1
        t2 = t2 - self.kd[1] * s2
        T, g = self.period, self.gain
        self.theta = [th[j] - T * g[j] * (y1[j] * s1 + y2[j] * s2) for j in range(N_THETA)]
        return [_clip(t1, self.limit[0]), _clip(t2, self.limit[1])]


_CLASSES = {c.__name__: c for c in (PD, PID, ComputedTorque, SlotineLi)}
# the baselines by control.kind (the neural controller is control.neural's)
KINDS = {k.name: _CLASSES[k.class_name] for k in BUILTIN if k.class_name in _CLASSES}
