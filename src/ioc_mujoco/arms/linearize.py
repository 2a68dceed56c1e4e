"""The arm's discrete linearization over one control period, by central differences of MuJoCo.

The state and the torque of the controlled joints are perturbed one at a time and the period
(its m physics steps, the model's own integrator, the torque held) is stepped from each
perturbed state: the maps carry the mass matrix, gravity's stiffness, Coriolis, damping and the
coupling between joints, in the controlled joints' coordinates [q (n), dq (n)] with the joint
torque as input (ctrl = torque / gear). ``mjd_transitionFD`` does the same for one step but
refuses RK4, the plant's integrator. Passive joints start where the file puts them, at rest.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .mjcf import ArmLayout, home_qpos

EPS = 1e-6


def period_maps(
    model: mujoco.MjModel,
    lay: ArmLayout,
    q: np.ndarray,
    dq: np.ndarray,
    substeps: int,
    d: mujoco.MjData | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B): [q, dq]_{k+1} ~ A [q, dq]_k + B u_k about the state (q, dq) with zero torque.
    ``d``: scratch data to reuse between calls (every field a step reads is set afresh)."""
    d = mujoco.MjData(model) if d is None else d
    qadr, dadr, act = list(lay.qpos_adr), list(lay.dof_adr), list(lay.actuators)
    home = np.array(home_qpos(model)[0])
    inv_gear = 1.0 / np.asarray(lay.gear)
    n = len(qadr)

    def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        # what a step reads, set afresh (cheaper than mj_resetData, and as deterministic)
        d.time = 0.0
        d.qvel[:] = 0.0
        d.act[:] = 0.0
        d.ctrl[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.qpos[:] = home
        d.qpos[qadr] = x[:n]
        d.qvel[dadr] = x[n:]
        d.ctrl[act] = u * inv_gear
        mujoco.mj_step(model, d, substeps)
        return np.concatenate([d.qpos[qadr], d.qvel[dadr]])

    x0, u0 = np.concatenate([q, dq]), np.zeros(n)
    A, B = np.empty((2 * n, 2 * n)), np.empty((2 * n, n))
    for k in range(2 * n):
        dx = np.zeros(2 * n)
        dx[k] = EPS
        A[:, k] = (step(x0 + dx, u0) - step(x0 - dx, u0)) / (2 * EPS)
    for k in range(n):
        du = np.zeros(n)
        du[k] = EPS * max(1.0, float(np.max(np.abs(lay.gear))))
        B[:, k] = (step(x0, u0 + du) - step(x0, u0 - du)) / (2 * du[k])
    return A, B


def maps_along(
    model: mujoco.MjModel, lay: ArmLayout, q: np.ndarray, dq: np.ndarray, substeps: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``period_maps`` at each row of (q, dq), on one scratch MjData (a fresh one per pose cost
    a sixth of the diagnosis: 23 against 19.5 ms on the default scenario)."""
    d = mujoco.MjData(model)
    return [period_maps(model, lay, q[k], dq[k], substeps, d) for k in range(len(q))]
