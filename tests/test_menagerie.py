"""The MuJoCo Menagerie arms of ``../shared/menagerie`` (prepared copies), when that folder is
there (CI has it): every arm runs with the neural, PD and PID controllers, its gripper left to
the physics, its contacts reported, lite6's and sawyer's references free of self-collision."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ioc_mujoco import api
from ioc_mujoco.plants import make_plant

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "menagerie_table", ROOT / "scripts" / "menagerie_table.py"
)
table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(table)

pytestmark = pytest.mark.skipif(
    table.menagerie_dir() is None, reason="no ../shared/menagerie beside the repository"
)
DURATION = 1.5


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    return table.prepare(tmp_path_factory.mktemp("menagerie"))


def test_all_eleven_arms_are_prepared(arms):
    assert len(arms) == 11 and all(p.is_file() for p in arms.values())


# the neural controller in the fast tier; the others on every arm in the slow one (and on
# tests/data/arms in tests/test_arms.py)
@pytest.mark.parametrize(
    "kind",
    [k if k == "inverse_optimal" else pytest.param(k, marks=pytest.mark.slow) for k in table.KINDS],
)
def test_every_arm_runs_with_every_controller(arms, kind):
    for label, path in arms.items():
        s = api.resolve(model=str(path), duration=DURATION, overrides=[f"control.kind={kind}"])
        r = api.simulate(s, keep="none")
        assert not r.summary["diverged"], (label, kind)
        assert np.all(np.isfinite(r.summary["rms_error_rad"])), (label, kind)
        for c in r.summary["contacts"]:  # named, counted
            assert c["steps"] > 0 and all(c["geoms"]) and all(c["bodies"])


def test_grippers_are_left_to_the_physics(arms):
    expect = {
        "panda": ("actuator8", ["finger_joint1", "finger_joint2"]),
        "xarm7": ("gripper", None),
        "wx250s": ("gripper", ["left_finger", "right_finger"]),
    }
    for label, (actuator, fingers) in expect.items():
        plant = make_plant(api.resolve(model=str(arms[label]), duration=DURATION))
        lay = plant.layout
        assert lay.n_joints == (6 if label == "wx250s" else 7)
        assert lay.passive_actuators == (actuator,)
        home = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        a = lay.passive_actuator_ids[0]
        assert lay.passive_ctrl == (float(plant.model.key_ctrl[home][a]),)
        if fingers:
            assert list(lay.passive_joints) == fingers


def test_iiwa_runs_unlimited_and_says_so(arms):
    s = api.resolve(model=str(arms["iiwa14"]), duration=DURATION)
    r = api.simulate(s, keep="none")
    assert len(r.summary["torque_unlimited"]) == 7


@pytest.mark.parametrize("label", ["lite6", "sawyer"])
def test_derived_references_are_free_of_self_collision(arms, label):
    duration = 20.0  # the default scenario's length
    s = api.resolve(model=str(arms[label]), duration=duration)
    plant = make_plant(s)
    m, d = plant.model, mujoco.MjData(plant.model)
    t = np.arange(0.0, duration, 0.005)
    q_ref = s.reference_at(t)[0]
    adr = list(plant.layout.qpos_adr)
    hits = 0
    for q in q_ref:
        d.qpos[adr] = q
        mujoco.mj_forward(m, d)
        hits += d.ncon > 0
    assert hits == 0


@pytest.mark.slow  # tests/test_real_robots.py's overlapping_base.xml is the fast one
def test_gen3s_overlapping_base_is_reported_and_excluded_when_asked(arms, tmp_path):
    out = tmp_path / "gen3"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ioc_mujoco",
            "run",
            "--model",
            str(arms["gen3"]),
            "--duration",
            "1",
            "--out",
            str(out),
            "--no-rrd",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "already in contact at the start pose" in proc.stderr
    assert "the arm touched itself or the world: base_link/shoulder_link" in proc.stderr
    (pair,) = json.loads((out / "summary.json").read_text())["contacts"]
    assert pair["bodies"] == ["base_link", "shoulder_link"] and pair["at_start"]
    s = api.resolve(
        model=str(arms["gen3"]),
        duration=1.0,
        overrides=['plant.exclude_contacts=[["base_link", "shoulder_link"]]'],
    )
    assert api.simulate(s, keep="none").summary["contacts"] == []
