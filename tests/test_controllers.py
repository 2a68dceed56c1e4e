"""Baselines, events and the blended start, each against an independent computation."""

import math

import mujoco
import numpy as np
import pytest
from test_kernel import _same

import ioc_mujoco
from ioc_mujoco.arms.dynamics import regressor_parameters
from ioc_mujoco.control.baselines import PID, SlotineLi
from ioc_mujoco.plants import nominal_model
from ioc_mujoco.plants.mujoco_arm import MujocoArm
from ioc_mujoco.run import kernel

needs_kernel = pytest.mark.skipif(kernel.load() is None, reason=f"no kernel: {kernel.why_not()}")
PAYLOAD_EVENT = 'event=[{kind = "payload", t = 3.0, mass = 2.0}]'

KINDS = {
    "pd": ["control.kind=pd", "control.kp=[8000, 800]", "control.kd=[60, 20]"],
    "pid": [
        "control.kind=pid",
        "control.kp=[8000, 800]",
        "control.kd=[60, 20]",
        "control.ki=[2e4, 2e3]",
    ],
    "computed_torque": ["control.kind=computed_torque"],
    "slotine_li": [
        "control.kind=slotine_li",
        "control.sl_gain=[0.5, 0.1, 0.05, 1, 0.1, 5, 1]",
        "control.sl_kd=[300, 20]",
    ],
}


@needs_kernel
@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["plant.coulomb_friction=[7.17, 1.734]", "sensor.noise_std=[1e-4, 1e-2]"],
        [PAYLOAD_EVENT, "reference_blend=1.0"],
    ],
)
def test_every_kind_in_c_equals_the_python_loop(kind, extra):
    ov = KINDS[kind] + extra + ["duration=6.0"]
    _same(
        ioc_mujoco.simulate("default", overrides=ov, engine="python"),
        ioc_mujoco.simulate("default", overrides=ov, engine="c"),
    )


@needs_kernel
def test_neural_per_joint_ekf_and_beta_in_c_equal_python():
    ov = [
        "identifier.beta=[0.5, 2.0]",
        "identifier.P0=[10.0, 1e4]",
        "identifier.Q=[0.0, 5e3]",
        "identifier.R=[1e3, 1e4]",
        PAYLOAD_EVENT,
        "duration=6.0",
    ]
    _same(
        ioc_mujoco.simulate("default", overrides=ov, engine="python"),
        ioc_mujoco.simulate("default", overrides=ov, engine="c"),
    )


def test_slotine_li_regressor_is_the_inverse_dynamics():
    """Y(q, dq, dq, ddq) theta equals MuJoCo's mj_inverse of the nominal arm (no friction)."""
    s = ioc_mujoco.load("default", ["control.kind=slotine_li"])
    m = nominal_model(s)
    d = mujoco.MjData(m)
    ctl = SlotineLi(s, (math.inf, math.inf), m)
    ctl.lam, ctl.kd, ctl.gain = [1e-300, 1e-300], [0.0, 0.0], [0.0] * 7
    rng = np.random.default_rng(0)
    for _ in range(50):
        q, dq, ddq = rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2)
        # With e = 0 (the reference is the state itself), v = dq and a = ddq.
        ctl.fc_width = 1.0
        u = ctl.step(q.tolist(), dq.tolist(), (q.tolist(), dq.tolist(), ddq.tolist()), None, [])
        d.qpos[:], d.qvel[:], d.qacc[:] = q, dq, ddq
        mujoco.mj_inverse(m, d)
        np.testing.assert_allclose(u, d.qfrc_inverse, rtol=1e-10, atol=1e-10)
    theta = regressor_parameters(m)
    assert theta[5:] == [0.0, 0.0]  # the nominal arm has no Coulomb friction to read


def test_slotine_li_learns_the_coulomb_friction_it_was_not_told():
    """The nominal model has no Coulomb friction; the estimates converge to the plant's."""
    from ioc_mujoco import api
    from ioc_mujoco.plants import make_plant
    from ioc_mujoco.run.engine import run_one

    friction = [
        "plant.coulomb_friction=[7.17, 1.734]",
        "control.kind=slotine_li",
        "control.sl_kd=[300, 20]",
    ]
    s = ioc_mujoco.load("default", friction + ["control.sl_gain=[0, 0, 0, 0, 0, 5000, 1000]"])
    plant = make_plant(s)
    ctl = api.build_controller(s, plant)
    run_one(plant, s, ctl, engine="python")
    np.testing.assert_allclose(ctl.theta[5:], [7.17, 1.734], rtol=0.01)
    frozen = ioc_mujoco.simulate(s, overrides=["control.sl_gain=0.0"])
    adaptive = ioc_mujoco.simulate(s)
    for j in (0, 1):
        assert adaptive.summary["rms_error_rad"][j] < 0.1 * frozen.summary["rms_error_rad"][j]


def test_pid_integral_stops_while_saturated():
    s = ioc_mujoco.load(
        "default", ["control.kind=pid", "control.kp=1.0", "control.kd=0.0", "control.ki=1.0"]
    )
    ctl = PID(s, (1.0, 1.0))
    ctl.reset()
    for _ in range(100):  # error 10 rad: raw torque 10 > limit 1, so the integral must not grow
        u = ctl.step([0.0, 0.0], [0.0, 0.0], ([10.0, 10.0], [0.0, 0.0], [0.0, 0.0]), None, [])
    assert u == [1.0, 1.0] and ctl.integ == [0.0, 0.0]
    for _ in range(10):  # unsaturated: the integral accumulates T e exactly
        ctl.step([0.0, 0.0], [0.0, 0.0], ([0.1, 0.1], [0.0, 0.0], [0.0, 0.0]), None, [])
    np.testing.assert_allclose(ctl.integ, [10 * 0.001 * 0.1] * 2, rtol=1e-12)


def test_pid_removes_a_constant_disturbance_that_pd_cannot():
    hold = [
        'reference=[{kind = "constant", value = 0.2}, {kind = "constant", value = -0.2}]',
        "disturbance.kind=step",
        "disturbance.torque=[20.0, 2.0]",
        "disturbance.t0=0.0",
        "evaluation.window=[10.0, inf]",
    ]
    pd = ioc_mujoco.simulate("default", overrides=KINDS["pd"] + hold)
    pid = ioc_mujoco.simulate("default", overrides=KINDS["pid"] + hold)
    # PD settles at the offset e = 20 N m / kp; the integral removes it
    assert pd.summary["rms_error_rad"][0] == pytest.approx(20.0 / 8000.0, rel=0.05)
    assert pid.summary["rms_error_rad"][0] < 0.01 * pd.summary["rms_error_rad"][0]


def test_payload_event_changes_the_running_model_to_the_loaded_one():
    s = ioc_mujoco.load("default", [PAYLOAD_EVENT, "duration=6.0"])
    arm = MujocoArm(s)
    loaded = MujocoArm(ioc_mujoco.load("default", ["plant.payload_mass=2.0"]))

    def mass_matrix(a, q):
        d = mujoco.MjData(a.model)
        d.qpos[:] = q
        mujoco.mj_forward(a.model, d)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(a.model, d, M)
        return M

    q = [0.3, -0.7]
    before = mass_matrix(arm, q)
    ((k, event),) = s.event_steps()
    assert k == 3000
    arm.apply_event(event)
    # rtol: the static payload carries a 1e-9 kg m^2 placeholder inertia
    np.testing.assert_allclose(mass_matrix(arm, q), mass_matrix(loaded, q), rtol=1e-7)
    assert mass_matrix(arm, q)[1, 1] - before[1, 1] == pytest.approx(2.0 * 0.26**2, rel=1e-9)


def test_payload_event_shows_in_the_run_at_its_time():
    still = ioc_mujoco.simulate("default", overrides=["duration=6.0", "control.kind=pd"])
    ev = ioc_mujoco.simulate(
        "default", overrides=["duration=6.0", "control.kind=pd", PAYLOAD_EVENT]
    )
    np.testing.assert_array_equal(still.q[:3001], ev.q[:3001])  # the same until t = 3 s
    assert np.abs(still.q[3002:] - ev.q[3002:]).max() > 1e-6


def test_event_validation():
    from ioc_mujoco.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"event\[0\].t: 30.0 s is not before the run ends"):
        ioc_mujoco.load("default", ['event=[{kind = "payload", t = 30.0, mass = 2.0}]'])
    with pytest.raises(ScenarioError, match=r"event\[0\].kind: must be one of payload"):
        ioc_mujoco.load("default", ['event=[{kind = "gust", t = 3.0, mass = 2.0}]'])


def test_blended_reference_starts_at_rest_and_joins_the_sine():
    s = ioc_mujoco.load("default", ["reference_blend=2.0"])
    t = np.arange(s.steps + 1) * s.control.period
    q, dq, ddq = s.reference_at(t)
    q0, dq0, ddq0 = ioc_mujoco.load("default").reference_at(t)
    np.testing.assert_allclose(q[0], s.plant.initial_q)
    np.testing.assert_allclose(dq[0], 0.0, atol=1e-15)
    after = t >= 2.0
    np.testing.assert_allclose(q[after], q0[after], atol=1e-15)
    np.testing.assert_allclose(dq[after], dq0[after], atol=1e-15)
    # the derivatives are those of the position: central differences
    T = s.control.period
    np.testing.assert_allclose((q[2:] - q[:-2]) / (2 * T), dq[1:-1], atol=1e-5)
    smooth = np.abs(t[1:-1] - 2.0) > 1.5 * T  # the quintic is C2: its jerk jumps at the join
    np.testing.assert_allclose(((dq[2:] - dq[:-2]) / (2 * T))[smooth], ddq[1:-1][smooth], atol=1e-4)


def test_a_logged_event_run_reruns_from_its_log(tmp_path):
    ov = [
        "control.kind=pid",
        PAYLOAD_EVENT,
        "duration=6.0",
        "reference_blend=1.0",
        "plant.payload_mass=0.5",
        "plant.mass_scale=1.3",
        "plant.damping_scale=0.5",
    ]
    first = ioc_mujoco.simulate("default", overrides=ov, out=tmp_path, rrd=False)
    again = ioc_mujoco.simulate(str(tmp_path / "run.mcap"))
    assert again.scenario.event == first.scenario.event
    np.testing.assert_array_equal(first.q, again.q)
