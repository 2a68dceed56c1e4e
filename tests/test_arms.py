"""Any MuJoCo arm: the MJCF conventions, each checked against MuJoCo's own numbers, and the arm
files of tests/data/arms run end to end through ``ioc-mujoco run --model``."""

import json
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import rerun_checks

from ioc_mujoco import api
from ioc_mujoco.arms.mjcf import layout, to_torque
from ioc_mujoco.derive import SEARCHED, identify
from ioc_mujoco.errors import ScenarioError
from ioc_mujoco.logs.mcap_read import read_log
from ioc_mujoco.plants import make_plant
from ioc_mujoco.tools.replay import compile_model

DATA = Path(__file__).parent / "data" / "arms"
ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "ioc_mujoco"]
RERUN = str(Path(sys.executable).with_name("rerun"))
ARMS = {
    "gear": DATA / "reacher_gear.xml",  # gear 200 motors, two passive slide joints
    "include": DATA / "included.xml",  # bodies from an <include>
    "gravity": DATA / "vertical.xml",  # gravity in the arm's plane
    "seven": ROOT / "models" / "seven_joint_arm.xml",  # 7 joints, a mesh
    "servo": DATA / "servo.xml",  # position and velocity servos
}


def _model(xml: str, tmp_path: Path) -> str:
    path = tmp_path / "arm.xml"
    path.write_text(xml)
    return str(path)


# each arm once in the fast tier, the two kinds in turn; the other half in the slow one
FAST_RUNS = {
    ("pd", "gear"),
    ("inverse_optimal", "include"),
    ("pd", "gravity"),
    ("inverse_optimal", "seven"),
    ("pd", "servo"),
}


@pytest.mark.parametrize(
    "kind, name",
    [
        pytest.param(k, n, marks=() if (k, n) in FAST_RUNS else pytest.mark.slow)
        for n in ARMS
        for k in ("pd", "inverse_optimal")
    ],
)
def test_every_arm_runs_from_the_cli_with_logs_that_check(name, kind, tmp_path):
    out = tmp_path / "run"
    cmd = CLI + [
        "run",
        "--model",
        str(ARMS[name]),
        "--duration",
        "2",
        "--out",
        str(out),
        "--set",
        f"control.kind={kind}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["diverged"]
    assert all(math.isfinite(v) for v in summary["rms_error_rad"])
    rerun_checks(out)
    log = read_log(out / "run.mcap")
    assert (
        len(log.joint_names)
        == {"gear": 2, "include": 3, "gravity": 2, "seven": 7, "servo": 5}[name]
    )
    compile_model(log)  # the attached MJCF (and its meshes) compile from the log alone


def test_gear_and_limits_follow_the_model():
    """torque = gear x ctrl, and the limit is the smallest of ctrlrange x gear, forcerange and
    actuatorfrcrange: MuJoCo's qfrc_actuator says what reached the joint."""
    s = api.resolve(model=str(DATA / "included.xml"))
    plant = make_plant(s)
    assert plant.layout.gear == (10.0, 1.0, 2.0)
    assert s.plant.torque_limit == (50.0, 20.0, math.inf)  # 10 x 5; forcerange 20; none
    u = [3.0, -7.0, 1.5]
    plant.step(u)
    np.testing.assert_allclose(plant.data.qfrc_actuator, u, rtol=1e-12)
    plant.step([80.0, 30.0, 0.0])  # beyond the limits: MuJoCo clips ctrl and force
    np.testing.assert_allclose(plant.data.qfrc_actuator[:2], [50.0, 20.0], rtol=1e-12)
    seven = api.resolve(model="seven_joint_arm")
    assert seven.plant.torque_limit == (80.0, 80.0, 80.0, 40.0, 12.0, 12.0, 12.0)


def test_passive_joints_are_left_to_the_physics_and_listed(tmp_path):
    s = api.resolve(model=str(DATA / "reacher_gear.xml"), duration=1.0)
    plant = make_plant(s)
    assert plant.layout.joint_names == ("joint0", "joint1")
    assert plant.layout.passive_joints == ("target_x", "target_y")
    assert plant.layout.qpos_adr == (0, 1)
    r = api.simulate(s, out=tmp_path, rrd=False)
    assert r.summary["passive_joints"] == ["target_x", "target_y"]
    meta = read_log(tmp_path / "run.mcap").metadata
    assert json.loads(meta["passive"])["joints"] == ["target_x", "target_y"]
    plant.step([20.0, -10.0])
    np.testing.assert_allclose(plant.data.ctrl, [0.1, -0.05])  # ctrl = torque / gear (200)
    np.testing.assert_allclose(plant.data.qfrc_actuator[:2], [20.0, -10.0], rtol=1e-12)
    assert np.all(plant.data.qfrc_actuator[2:] == 0)  # nothing drives the target


def test_identification_experiment_measures_the_inverse_mass_matrix():
    """b_i from two torque pulses on the plant = T [D(q0)^-1]_ii from MuJoCo's mass matrix,
    up to the damping's and armature's share in one implicit step."""
    s = api.resolve(model="seven_joint_arm")
    b = identify(s.to_dict())
    plant = make_plant(s)
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:] = s.plant.initial_q
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    expected = s.control.period * np.diag(np.linalg.inv(M))
    np.testing.assert_allclose(b, expected, rtol=0.05)
    # the neural controller's w'2: the searched design's margin times b (derive.SEARCHED)
    assert s.identifier.w_fixed[3][1] == pytest.approx(SEARCHED["margin"] * b[3])
    banded = api.resolve(model="seven_joint_arm", bandwidth=20.0)  # the bandwidth design: b
    assert banded.identifier.w_fixed[3][1] == pytest.approx(b[3])


def test_position_servos_become_torque_motors():
    spec = mujoco.MjSpec.from_file(str(DATA / "servo.xml"))
    changed = to_torque(spec)
    assert len(changed) == 5
    m = spec.compile()
    lay = layout(m)
    assert lay.n_joints == 5 and lay.gear == (1.0,) * 5
    assert lay.model_limit == (40.0, 80.0, 40.0, 10.0, 5.0)  # the servos' force ranges
    d = mujoco.MjData(m)
    d.ctrl[:] = [1.0, -2.0, 3.0, 0.5, 0.25]
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.actuator_force, d.ctrl, rtol=1e-12)  # no bias: a torque


BAD = {
    "floating base": (
        """<mujoco><worldbody><body><freejoint/><geom size=".1"/>
        <body><joint name="h"/><geom size=".1"/></body></body></worldbody>
        <actuator><motor joint="h"/></actuator></mujoco>""",
        "free joint",
    ),
    "tendon actuator": (
        """<mujoco><worldbody><body><joint name="h"/><geom size=".1"/>
        <site name="a"/></body><site name="b" pos="1 0 0"/></worldbody>
        <tendon><spatial name="t"><site site="a"/><site site="b"/></spatial></tendon>
        <actuator><motor name="pull" tendon="t"/></actuator></mujoco>""",
        "no controllable joint remains (joint 'h': no actuator; actuator 'pull' acts on a tendon)",
    ),
    "no actuator": (
        """<mujoco><worldbody><body><joint name="h"/><geom size=".1"/></body>
        </worldbody></mujoco>""",
        "no controllable joint remains (joint 'h': no actuator)",
    ),
    "two motors": (
        """<mujoco><worldbody><body><joint name="h"/><geom size=".1"/></body>
        </worldbody><actuator><motor name="a" joint="h"/><motor name="b" joint="h"/>
        </actuator></mujoco>""",
        "has two motors",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_unsupported_models_get_one_line_naming_the_element(case, tmp_path):
    xml, expected = BAD[case]
    proc = subprocess.run(
        CLI + ["run", "--model", _model(xml, tmp_path), "--duration", "1"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert expected in proc.stderr


def test_servo_models_in_a_scenario_must_ask_for_torque_actuation(tmp_path):
    model = str(DATA / "servo.xml")
    s = api.resolve(model=model)  # derived: the servos become motors, with a note
    assert s.plant.actuation == "torque"
    as_motors = api.resolve(s, overrides=["plant.actuation=motor"])
    with pytest.raises(ScenarioError, match='set plant.actuation = "torque"'):
        make_plant(as_motors)


def test_the_timestep_note_and_composition_with_a_scenario(tmp_path):
    proc = subprocess.run(
        CLI
        + [
            "run",
            "--model",
            str(DATA / "reacher_gear.xml"),
            "--scenario",
            "tuned",
            "--duration",
            "1",
            "--no-rrd",
            "--out",
            "o",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "timestep 0.01 s replaced by the scenario's 0.001 s" in proc.stderr
    log = read_log(tmp_path / "o" / "run.mcap")
    assert log.scenario["control"]["law"] == "hamiltonian_min"  # tuned's, not default's
    assert log.scenario["plant"]["model"].endswith("reacher_gear.xml")


def test_meshes_travel_with_the_log_and_are_drawn(tmp_path):
    r = api.simulate(model="seven_joint_arm", duration=0.5, out=tmp_path)
    assert not r.summary["diverged"]
    log = read_log(tmp_path / "run.mcap")
    assert "hex_link.obj" in log.assets
    m = compile_model(log)  # from the log's bytes, not the repository's file
    assert m.nmesh == 1 and m.nbody == 8
    from ioc_mujoco.logs.kinematics import ArmKinematics

    kinds = [g.kind for g in ArmKinematics(m, log.joint_names).geoms()]
    assert "mesh" in kinds and "ellipsoid" in kinds and "box" in kinds
    # /tf covers every body of the chain
    assert log.counts["/tf"] > 0
    rerun_scenario = api.resolve(tmp_path / "run.mcap")  # a re-run from the log alone
    assert rerun_scenario.n_joints == 7


def test_derived_references_stay_inside_the_joint_ranges_and_sets_win():
    s = api.resolve(model="seven_joint_arm", overrides=["control.kp=7.0", "duration=3"])
    m = make_plant(s).model
    t = np.linspace(0.0, 60.0, 6001)
    q = s.reference_at(t)[0]
    for i, name in enumerate(make_plant(s).joint_names):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        lo, hi = m.jnt_range[j]
        assert lo < q[:, i].min() and q[:, i].max() < hi, name
    np.testing.assert_array_equal(q[0], s.plant.initial_q)  # blended in from the start pose
    assert s.control.kp == (7.0,) * 7  # a --set wins over the design
    assert s.duration == 3.0 and s.name == "default-seven_joint_arm"


def test_a_sweep_runs_on_a_model(tmp_path):
    import csv

    from ioc_mujoco.tools.sweep import sweep

    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
model = "{DATA / "vertical.xml"}"
duration = 1.0
[controllers.pd]
set = ["control.kind=pd"]
[controllers.pid]
set = ["control.kind=pid"]
""")
    with open(sweep(spec, tmp_path / "out", workers=1)) as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert "rms_error_rad_2" in rows[0] and "rms_error_rad_3" not in rows[0]  # the arm's 2 joints
    pd, pid = (float(r["max_abs_error_rad_1"]) for r in rows)
    assert pid < pd  # gravity: the integral helps


@pytest.mark.parametrize("bandwidth", [20.0, 60.0])
def test_under_gravity_the_neural_law_is_the_pd_times_one_minus_2wt(bandwidth):
    """docs/results/bandwidth_design.md: with the derived design, the law cancels only the fraction
    phi = 2 w T of the drift its identifier predicts, so under gravity its error is the PD's
    times 1 - phi (0.96 at 20 rad/s, 0.88 at 60)."""
    rms = {}
    for kind in ("inverse_optimal", "pd"):
        s = api.resolve(
            model=str(DATA / "vertical.xml"),
            bandwidth=bandwidth,
            overrides=[f"control.kind={kind}"],
        )
        rms[kind] = max(api.simulate(s, keep="none").summary["rms_error_rad"])
    phi = 2.0 * bandwidth * 0.001
    assert rms["inverse_optimal"] / rms["pd"] == pytest.approx(1.0 - phi, abs=0.01)
