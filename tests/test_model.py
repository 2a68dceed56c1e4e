"""The MJCF plant and the Euler plant against the paper's eq. (36), written out independently."""

import mujoco
import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco.plants import make_plant

# Pelican parameters (docs/reference/paper_reading.md), typed in again here rather than read from
# the model.
M1, M2, L1, LC1, LC2, I1, I2, MU1, MU2 = (
    6.5225,
    2.0458,
    0.26,
    0.0983,
    0.0229,
    0.1213,
    0.0116,
    2.288,
    0.175,
)


def D(q):
    c2 = np.cos(q[1])
    d11 = M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2) + I1 + I2
    d12 = M2 * LC2**2 + M2 * L1 * LC2 * c2 + I2
    d22 = M2 * LC2**2 + I2
    return np.array([[d11, d12], [d12, d22]])


def V(q, dq):
    s2 = np.sin(q[1])
    v1 = -M2 * L1 * LC2 * s2 * (dq[0] + dq[1]) * dq[1] - M2 * L1 * LC2 * dq[0] * dq[1] * s2
    v2 = M2 * L1 * LC2 * s2 * dq[0] ** 2
    return np.array([v1, v2])


def F(dq):
    return np.array([MU1 * dq[0], MU2 * dq[1]])


@pytest.fixture(scope="module")
def arm():
    return make_plant(ioc_mujoco.load("default"))


def test_mass_matrix_and_forces_equal_eq36(arm):
    m, d = arm.model, arm.data
    rng = np.random.default_rng(1)
    full = np.zeros((2, 2))
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-5, 5, 2)
        d.qpos[:], d.qvel[:] = q, dq
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(full, D(q), rtol=1e-9, atol=0)
        np.testing.assert_allclose(d.qfrc_bias - d.qfrc_passive, V(q, dq) + F(dq), rtol=1e-9)


def test_gravity_exerts_no_joint_torque(arm):
    m, d = arm.model, arm.data
    d.qpos[:], d.qvel[:] = [0.4, -1.1], [0.0, 0.0]
    mujoco.mj_forward(m, d)
    assert np.linalg.norm(m.opt.gravity) > 9  # gravity is on, along the joint axes
    np.testing.assert_allclose(d.qfrc_bias, 0.0, atol=1e-12)


def test_torque_goes_through_actuators_with_limits(arm):
    m, d = arm.model, arm.data
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-150, 150], [-15, 15]])
    assert m.ngeom == 3 and np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    d.qpos[:], d.qvel[:] = [0.2, 0.3], [0.0, 0.0]
    d.ctrl[:] = [7.0, -2.0]
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_actuator, [7.0, -2.0])
    np.testing.assert_allclose(d.qfrc_applied, 0.0)


def test_euler_plant_is_eq36_step_by_step():
    s = ioc_mujoco.load("default", {"plant.kind": "euler"})
    plant = make_plant(s)
    T = s.control.period
    rng = np.random.default_rng(2)
    q, dq = np.array(s.plant.initial_q), np.array(s.plant.initial_dq)
    for _ in range(500):
        u = rng.uniform(-20, 20, 2)
        plant.step(list(u))
        acc = np.linalg.solve(D(q), u - V(q, dq) - F(dq))
        q, dq = q + T * dq, dq + T * acc
        pq, pdq = plant.state()
        np.testing.assert_allclose(pq, q, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(pdq, dq, rtol=1e-10, atol=1e-12)


def test_mujoco_plant_tracks_euler_plant_closely_over_one_second():
    """Same robot, two discretizations: they agree to the Euler method's O(T) error."""
    a = make_plant(ioc_mujoco.load("default"))
    b = make_plant(ioc_mujoco.load("default", {"plant.kind": "euler"}))
    for k in range(1000):
        u = [10.0 * np.sin(0.01 * k), 1.0 * np.cos(0.007 * k)]
        a.step(u)
        b.step(u)
    np.testing.assert_allclose(a.state()[0], b.state()[0], atol=5e-3)
