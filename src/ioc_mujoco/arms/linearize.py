"""The arm's discrete linearization over one control period, by central differences of MuJoCo.

The state and the torque of the controlled joints are perturbed one at a time and the period
(its m physics steps, the model's own integrator, the torque held) is stepped from each
perturbed state: the maps carry the mass matrix, gravity's stiffness, Coriolis, damping and the
coupling between joints, in the controlled joints' coordinates [q (n), dq (n)] with the joint
torque as input (ctrl = torque / gear). ``mjd_transitionFD`` does the same for one step but
refuses RK4, the plant's integrator. Passive joints start where the file puts them, at rest.
Every perturbed period of every pose is stepped in one ``mujoco.rollout`` call: the same
``mj_step`` calls from the same states, without a Python round trip each (the default
scenario's 24 poses: 2.5 against 5.7 ms for a Python loop of ``mj_step``).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout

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
    ``d``: scratch data to reuse between calls."""
    return maps_along(model, lay, np.atleast_2d(q), np.atleast_2d(dq), substeps, d)[0]


def _state_offsets(model: mujoco.MjModel, d: mujoco.MjData) -> tuple[int, int]:
    """Where qpos and qvel start in a full physics state (``mj_getState``)."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    probe = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_resetData(model, d)
    d.qpos[0], d.qvel[0] = 7.25, 9.5  # values a reset state never holds
    mujoco.mj_getState(model, d, probe, spec)
    return int(np.flatnonzero(probe == 7.25)[0]), int(np.flatnonzero(probe == 9.5)[0])


def _rest(model: mujoco.MjModel, lay: ArmLayout, d: mujoco.MjData) -> tuple:
    """What every rollout of this module starts from: the state addresses of the controlled
    joints, the offsets of qpos and qvel in a full physics state, and the rest state (time,
    act, ctrl and warmstart zero, passive joints at the file's pose)."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    oq, ov = _state_offsets(model, d)
    mujoco.mj_resetData(model, d)
    d.qpos[:] = home_qpos(model)[0]
    rest = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, rest, spec)
    return list(lay.qpos_adr), list(lay.dof_adr), oq, ov, rest


def maps_along(
    model: mujoco.MjModel,
    lay: ArmLayout,
    q: np.ndarray,
    dq: np.ndarray,
    substeps: int,
    d: mujoco.MjData | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``period_maps`` at each row of (q, dq): 2 (3n) perturbed periods a pose, all stepped in
    one rollout (each from rest elsewhere: time, act, ctrl and warmstart zero, passive joints
    at the file's pose)."""
    d = mujoco.MjData(model) if d is None else d
    qadr, dadr, oq, ov, rest = _rest(model, lay, d)
    act = list(lay.actuators)
    n, poses = len(qadr), len(q)
    # perturbations per pose: +-EPS on each of the 2n state entries, then +-du on each torque
    du = EPS * max(1.0, float(np.max(np.abs(lay.gear))))
    dx = np.zeros((6 * n, 2 * n))
    dx[0 : 4 * n : 2, :] = np.eye(2 * n) * EPS
    dx[1 : 4 * n : 2, :] = -np.eye(2 * n) * EPS
    dtau = np.zeros((6 * n, n))
    dtau[4 * n :: 2, :] = np.eye(n) * du
    dtau[4 * n + 1 :: 2, :] = -np.eye(n) * du
    x = np.concatenate([q, dq], axis=1)[:, None, :] + dx[None]  # (poses, 6n, 2n)
    states = np.tile(rest, (poses * 6 * n, 1))
    states[:, [oq + a for a in qadr]] = x[..., :n].reshape(-1, n)
    states[:, [ov + a for a in dadr]] = x[..., n:].reshape(-1, n)
    control = np.zeros((poses * 6 * n, 1, model.nu))
    control[:, 0, act] = np.tile(dtau / np.asarray(lay.gear), (poses, 1))
    out, _ = rollout.rollout(
        model, d, states, control, nstep=substeps, initial_warmstart=np.zeros((1, model.nv))
    )
    end = out[:, -1, :]
    after = np.concatenate(
        [end[:, [oq + a for a in qadr]], end[:, [ov + a for a in dadr]]], axis=1
    ).reshape(poses, 6 * n, 2 * n)
    diff = after[:, 0::2, :] - after[:, 1::2, :]  # (poses, 3n, 2n): + minus -
    maps = []
    for k in range(poses):
        A = (diff[k, : 2 * n] / (2 * EPS)).T
        B = (diff[k, 2 * n :] / (2 * du)).T
        maps.append((A, B))
    return maps


def free_next(
    model: mujoco.MjModel,
    lay: ArmLayout,
    q: np.ndarray,
    dq: np.ndarray,
    substeps: int,
    d: mujoco.MjData | None = None,
) -> np.ndarray:
    """Where the arm goes over one period from each row of (q, dq) with no torque: [q, dq] at
    the period's end, (rows, 2n), every row stepped in one rollout (as ``maps_along``'s)."""
    d = mujoco.MjData(model) if d is None else d
    qadr, dadr, oq, ov, rest = _rest(model, lay, d)
    states = np.tile(rest, (len(q), 1))
    states[:, [oq + a for a in qadr]] = q
    states[:, [ov + a for a in dadr]] = dq
    control = np.zeros((len(q), 1, model.nu))
    # grippers and other actuators no controller drives hold their stated ctrl, as in a run
    control[:, 0, list(lay.passive_actuator_ids)] = list(lay.passive_ctrl)
    out, _ = rollout.rollout(
        model, d, states, control, nstep=substeps, initial_warmstart=np.zeros((1, model.nv))
    )
    end = out[:, -1, :]
    return np.concatenate([end[:, [oq + a for a in qadr]], end[:, [ov + a for a in dadr]]], axis=1)
