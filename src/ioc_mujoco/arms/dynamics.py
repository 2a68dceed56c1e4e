"""Physical parameters of a serial two-link planar arm, read from its compiled MJCF.

The paper's Euler model (eq. 36) and the Slotine-Li baseline's regressor share this structure;
both take their numbers from a compiled ``mujoco.MjModel`` (the Euler plant from the perturbed
one, the adaptive baseline its initial estimate from the nominal one).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..errors import ScenarioError


def two_link_parameters(model: mujoco.MjModel) -> dict[str, float]:
    """m1, m2, l1, lc1, lc2, I1, I2 (about the centre of mass, joint axis), mu1, mu2."""
    if model.njnt != 2 or model.nbody != 3 or list(model.body_parentid) != [0, 0, 1]:
        raise ScenarioError("plant.kind: 'euler' needs a serial two-link arm (eq. 36)")
    z = np.array([0.0, 0.0, 1.0])
    for j in range(2):
        axis = model.jnt_axis[j]
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or not np.allclose(axis, z):
            raise ScenarioError("plant.kind: 'euler' needs hinge joints about z (eq. 36)")
    inertia_z = []
    for b in (1, 2):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.body_iquat[b])
        rot = rot.reshape(3, 3)
        inertia_z.append(float(z @ rot @ np.diag(model.body_inertia[b]) @ rot.T @ z))
    return {
        "m1": float(model.body_mass[1]),
        "m2": float(model.body_mass[2]),
        "l1": float(np.linalg.norm(model.body_pos[2])),
        "lc1": float(np.linalg.norm(model.body_ipos[1])),
        "lc2": float(np.linalg.norm(model.body_ipos[2])),
        "I1": inertia_z[0],
        "I2": inertia_z[1],
        "mu1": float(model.dof_damping[0]),
        "mu2": float(model.dof_damping[1]),
    }


def regressor_parameters(model: mujoco.MjModel) -> list[float]:
    """theta = [D11 constant, m2 l1 lc2, D22, mu1, mu2, fc1, fc2] of the Slotine-Li regressor.

    D11 = theta1 + 2 theta2 cos q2, D12 = theta3 + theta2 cos q2, D22 = theta3 (eq. 36); viscous
    friction mu; Coulomb friction fc (0 in the nominal model: nothing to read).
    """
    p = two_link_parameters(model)
    t1 = p["m1"] * p["lc1"] ** 2 + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2) + p["I1"] + p["I2"]
    t2 = p["m2"] * p["l1"] * p["lc2"]
    t3 = p["m2"] * p["lc2"] ** 2 + p["I2"]
    fc = model.dof_frictionloss
    return [t1, t2, t3, p["mu1"], p["mu2"], float(fc[0]), float(fc[1])]


def input_gains(model: mujoco.MjModel, qs: np.ndarray, period: float, lay=None) -> np.ndarray:
    """b = T [D(q)^-1]_ii at each row of qs, (m, n): the one-step gain from torque to speed.

    ``lay`` (an ``arms.mjcf.ArmLayout``) says where the n controlled joints are in qpos and
    qvel; without it they are the first n. The other joints stay at qpos0. A testbed-side
    quantity (it reads the plant's mass matrix), for the stability diagnosis and for reports;
    no controller is given it.
    """
    n = qs.shape[1]
    qadr = list(lay.qpos_adr) if lay is not None else list(range(n))
    dadr = list(lay.dof_adr) if lay is not None else list(range(n))
    d = mujoco.MjData(model)
    M = np.zeros((model.nv, model.nv))
    out = np.empty((len(qs), n))
    for k, q in enumerate(qs):
        d.qpos[:] = model.qpos0
        d.qpos[qadr] = q
        mujoco.mj_forward(model, d)
        mujoco.mj_fullM(model, d, M)
        out[k] = period * np.diag(np.linalg.inv(M))[dadr]
    return out
