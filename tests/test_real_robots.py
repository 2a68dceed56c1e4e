"""Real robots: grippers left to the physics, the controlled joints chosen, contacts reported
(summary, MCAP, Rerun, a note), references free of self-collision, unlimited torque said once.
Each situation has an arm file of its own in tests/data/arms; the values are checked against
MuJoCo's own computations on the running plant or on fresh MjData."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import rerun_checks, rrd_rows

from ioc_mujoco import api
from ioc_mujoco.arms.contacts import ContactProbe, can_collide, geom_label
from ioc_mujoco.arms.mjcf import coupled_joints, layout
from ioc_mujoco.errors import ScenarioError
from ioc_mujoco.logs.mcap_read import read_log
from ioc_mujoco.plants import make_plant

DATA = Path(__file__).parent / "data" / "arms"
CLI = [sys.executable, "-m", "ioc_mujoco"]
GRIPPER = str(DATA / "tendon_gripper.xml")
FINGER = str(DATA / "finger_slide.xml")
BASE = str(DATA / "overlapping_base.xml")
UNLIMITED = str(DATA / "no_force_limits.xml")
COLLIDING = str(DATA / "colliding_reference.xml")


def _cli(*args, cwd):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, cwd=cwd)


# ------------------------------------------------------------------ grippers and joints


def test_a_tendon_gripper_is_left_to_the_physics_at_its_keyframe_ctrl(tmp_path):
    s = api.resolve(model=GRIPPER, duration=1.0, overrides=["control.kind=pd"])
    plant = make_plant(s)
    lay = plant.layout
    assert lay.joint_names == ("j1", "j2", "j3")
    assert lay.passive_actuators == ("gripper",) and lay.passive_ctrl == (200.0,)
    why = dict(lay.left_out)
    assert why["finger_left"].startswith("coupled to 'finger_right' by equality constraint")
    assert "no actuator" in why["finger_left"]
    assert plant.data.ctrl[3] == 200.0  # the keyframe's ctrl, set at reset
    r = api.simulate(s, out=tmp_path, rrd=False)
    assert not r.summary["diverged"]
    assert r.summary["passive_ctrl"] == {"gripper": 200.0}
    assert r.summary["passive_joints"] == ["finger_left", "finger_right"]
    meta = json.loads(read_log(tmp_path / "run.mcap").metadata["passive"])
    assert meta["ctrl"] == {"gripper": 200.0} and set(meta["why"]) == {
        "finger_left",
        "finger_right",
    }
    # the fingers moved under the physics alone, held together by the equality constraint
    plant.reset()
    for _ in range(500):
        plant.step([0.0, 0.0, 0.0])
    d = plant.data
    fl, fr = (
        d.qpos[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_JOINT, j)]
        for j in ("finger_left", "finger_right")
    )
    assert abs(fl - fr) < 1e-3
    assert d.ctrl[3] == 200.0 and d.actuator_force[3] != 0.0  # the servo works on the tendon


def test_a_finger_slide_stays_a_servo_while_the_arm_joints_become_motors():
    s = api.resolve(model=FINGER, duration=1.0, overrides=["control.kind=pd"])
    assert s.plant.actuation == "torque"
    plant = make_plant(s)
    m = plant.model
    assert plant.layout.joint_names == ("waist", "shoulder", "elbow")
    grip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")
    assert m.actuator_biastype[grip] == mujoco.mjtBias.mjBIAS_AFFINE  # still a position servo
    assert all(m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE for a in plant.layout.actuators)
    plant.reset()
    for _ in range(500):
        plant.step([0.0, 0.0, 0.0])
    left = plant.data.qpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "left_finger")]
    assert left == pytest.approx(0.02, abs=2e-3)  # it holds the keyframe's target


def test_coupled_joints_are_found_by_equality_tendon_and_closed_loop():
    m = mujoco.MjModel.from_xml_path(GRIPPER)
    names = {
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): why
        for j, why in coupled_joints(m).items()
    }
    assert set(names) == {"finger_left", "finger_right"}
    loop = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
        <body name="a"><joint name="h1"/><geom size=".1"/>
          <body name="b" pos="1 0 0"><joint name="h2"/><geom size=".1"/></body></body>
        <body name="c" pos="2 0 0"><joint name="h3"/><geom size=".1"/></body></worldbody>
        <equality><connect body1="b" body2="c" anchor="1 0 0"/></equality>
        <actuator><motor joint="h1"/><motor joint="h2"/><motor joint="h3"/></actuator>
        </mujoco>""")
    assert set(coupled_joints(loop)) == {0, 1, 2}  # a, b and c close one loop
    with pytest.raises(ScenarioError, match="joint 'h1': in a closed loop"):
        layout(loop)
    assert layout(loop, joints=["h1"]).joint_names == ("h1",)  # chosen: controlled


def test_plant_joints_chooses_by_name_glob_or_regex(tmp_path):
    s = api.resolve(model=FINGER, duration=1.0, overrides=['plant.joints=["waist", "re:elb.*"]'])
    plant = make_plant(s)
    assert plant.layout.joint_names == ("waist", "elbow")
    assert dict(plant.layout.left_out)["shoulder"] == "not in plant.joints"
    # a coupled finger can be chosen explicitly: it becomes a controlled slide joint
    with pytest.raises(ScenarioError, match="right_finger' cannot be controlled: coupled"):
        api.resolve(model=FINGER, duration=1.0, overrides=['plant.joints=["*"]'])
    s4 = api.resolve(
        model=FINGER,
        duration=1.0,
        overrides=['plant.joints=["waist", "shoulder", "elbow", "left_finger"]'],
    )
    assert make_plant(s4).layout.joint_kinds == ("hinge", "hinge", "hinge", "slide")
    r = api.simulate(s4, overrides=["control.kind=pd"])
    assert not r.summary["diverged"]


@pytest.mark.parametrize(
    "value,message",
    [
        ('["nope"]', "plant.joints[0]: 'nope' matches no joint"),
        ('["waist", 3]', "plant.joints[1]: must be a non-empty string, got 3"),
        ('"waist"', "plant.joints: must be an array"),
        ('["re:("]', "plant.joints[0]: bad regular expression"),
    ],
)
def test_bad_joint_choices_get_one_line_with_the_field_path(value, message, tmp_path):
    proc = _cli(
        "run",
        "--model",
        FINGER,
        "--duration",
        "0.1",
        "--set",
        f"plant.joints={value}",
        "--out",
        str(tmp_path / "r"),
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert message in proc.stderr


def test_refused_only_when_no_controllable_joint_remains(tmp_path):
    xml = tmp_path / "hand.xml"
    xml.write_text("""<mujoco><worldbody><body><joint name="f1" type="slide"/><geom size=".1"/>
        </body><body pos="1 0 0"><joint name="f2" type="slide"/><geom size=".1"/></body>
        </worldbody><equality><joint joint1="f1" joint2="f2"/></equality>
        <actuator><motor joint="f1"/></actuator></mujoco>""")
    proc = _cli("run", "--model", str(xml), "--duration", "0.1", cwd=tmp_path)
    assert proc.returncode == 2
    assert "no controllable joint remains (joint 'f1': coupled to 'f2'" in proc.stderr


# ------------------------------------------------------------------------------- contacts


def _plant_contacts(s, r) -> tuple[dict[tuple[str, str], int], int]:
    """Steps in contact per geom pair as the running plant's own mj_step finds them: the run's
    torques replayed open loop (one substep a period: the contacts of mj_step are those of the
    state it starts from), and mj_forward on the final state."""
    plant = make_plant(s)
    assert plant.n_substeps == 1
    plant.reset()
    m, d = plant.model, plant.data
    counts: dict[tuple[str, str], int] = {}
    touching = []

    def fold():
        pairs = {tuple(sorted(map(int, g))) for g in d.contact.geom[: d.ncon]}
        touching.append(bool(pairs))
        for a, b in pairs:
            key = (geom_label(m, a), geom_label(m, b))
            counts[key] = counts.get(key, 0) + 1

    for k in range(r.steps):
        np.testing.assert_array_equal(plant.state()[0], r.q[k])  # the same run, replayed
        plant.step(r.u[k].tolist())
        fold()
    mujoco.mj_forward(m, d)
    fold()
    return counts, sum(touching)


@pytest.mark.parametrize(
    "model,overrides",
    [
        (BASE, []),
        (COLLIDING, ["reference.1.amplitude=0.72"]),  # the elbow's reference before the check
    ],
)
def test_contacts_per_pair_match_the_running_plants_own(model, overrides):
    s = api.resolve(model=model, duration=3.0, overrides=["control.kind=pd", *overrides])
    r = api.simulate(s)
    found = {tuple(c["geoms"]): c["steps"] for c in r.summary["contacts"]}
    counts, steps = _plant_contacts(s, r)
    assert found and found == counts
    assert r.summary["contact_steps"] == steps


def test_start_contacts_are_reported_and_excluded_only_when_asked(tmp_path):
    notes: list[str] = []
    s = api.resolve(model=BASE, duration=0.5, notes=notes)
    assert any(
        "already in contact at the start pose: base_box | shoulder_capsule" in n for n in notes
    )
    r = api.simulate(s)
    (pair,) = r.summary["contacts"]
    assert pair["geoms"] == ["base_box", "shoulder_capsule"]
    assert pair["bodies"] == ["base", "shoulder"] and pair["kind"] == "world"
    assert pair["at_start"] and pair["first_step"] == 0 and pair["steps"] == r.steps + 1
    asked = api.resolve(
        model=BASE, duration=0.5, overrides=['plant.exclude_contacts=[["base", "shoulder"]]']
    )
    plant = make_plant(asked)
    assert plant.model.nexclude == 1
    assert api.simulate(asked).summary["contacts"] == []
    with pytest.raises(ScenarioError, match="plant.exclude_contacts\\[0\\]: no body 'nope'"):
        make_plant(api.resolve(asked, overrides=['plant.exclude_contacts=[["nope", "base"]]']))


def _rrd_points(path, entity):
    return {
        step: np.array(pts or [], dtype=float).reshape(-1, 3)
        for step, pts in rrd_rows(path, entity, "Points3D:positions")
    }


def test_contacts_reach_the_mcap_topic_the_rerun_points_and_a_note(tmp_path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = tmp_path / "run"
    proc = _cli(
        "run",
        "--model",
        COLLIDING,
        "--duration",
        "3",
        "--out",
        str(out),
        "--set",
        "reference.1.amplitude=0.72",
        "--set",
        "control.kind=pd",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    (pair,) = summary["contacts"]
    share = 100 * pair["steps"] / (summary["steps"] + 1)
    notes = [line for line in proc.stderr.splitlines() if "the arm touched" in line]
    assert notes == [
        f"ioc-mujoco: note: the arm touched itself or the world: world/fore "
        f"(post | fore) {share:.0f} % of the steps (summary: contacts)"
    ]
    assert f"steps in contact, per geom pair  post | fore: {pair['steps']}" in proc.stdout
    rerun_checks(out)
    log = read_log(out / "run.mcap")
    names = json.loads(log.metadata["contact_geoms"])
    with open(out / "run.mcap", "rb") as f:
        msgs = [
            (m.sequence, p)
            for _, _, m, p in make_reader(
                f, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages(topics=["/arm/contacts"])
        ]
    assert len(msgs) == summary["contact_steps"] > 0
    pairs = {(names[a], names[b]) for _, p in msgs for a, b in zip(p.geom1, p.geom2, strict=True)}
    assert pairs == {tuple(c["geoms"]) for c in summary["contacts"]}
    # the points are those MuJoCo finds at the logged positions, on the plant's model
    s = api.resolve(
        model=COLLIDING, duration=3.0, overrides=["reference.1.amplitude=0.72", "control.kind=pd"]
    )
    probe = ContactProbe(make_plant(s).model, log.joint_names)
    steps = np.array([k for k, _ in msgs])
    rows = np.searchsorted(log.steps, steps)
    cp = probe.at(log.arrays["q"][rows], steps)
    got = np.concatenate([np.reshape(p.position, (-1, 3)) for _, p in msgs])
    np.testing.assert_array_equal(got, cp.pos)
    drawn = _rrd_points(out / "run.rrd", "/arm/contact_points")
    for k, p in msgs:
        np.testing.assert_allclose(drawn[k], np.reshape(p.position, (-1, 3)), rtol=1e-6)
    after = [k for k in drawn if len(drawn[k]) == 0]  # the steps that clear the points
    assert after and all(k - 1 in drawn and len(drawn[k - 1]) for k in after)
    replayed = tmp_path / "replay.rrd"
    done = _cli("replay", str(out / "run.mcap"), "--rrd", str(replayed), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    again = _rrd_points(replayed, "/arm/contact_points")
    assert set(again) == set(drawn)


def test_contacts_are_the_same_in_both_engines_and_logs_change_no_number(tmp_path):
    s = api.resolve(
        model=COLLIDING, duration=3.0, overrides=["reference.1.amplitude=0.72", "control.kind=pd"]
    )
    plant = make_plant(s)
    assert plant.layout.simple  # the C kernel's case
    c = api.simulate(s, engine="c", out=tmp_path / "c")
    py = api.simulate(s, engine="python")
    assert c.summary["contacts"] and c.summary["contacts"] == py.summary["contacts"]
    np.testing.assert_array_equal(c.q, py.q)
    np.testing.assert_array_equal(c.u, py.u)


# ------------------------------------------------------------- references and force limits


def test_derived_references_are_shrunk_until_free_of_collision():
    notes: list[str] = []
    s = api.resolve(model=COLLIDING, duration=20.0, notes=notes)
    shrunk = [n for n in notes if "reference of elbow: amplitude 0.72 ->" in n]
    assert len(shrunk) == 1 and not any("shoulder: amplitude" in n for n in notes)
    plant = make_plant(s)
    m, d = plant.model, mujoco.MjData(plant.model)
    t = np.arange(s.steps + 1) * s.control.period
    q_ref = s.reference_at(t)[0]
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    assert np.all((q_ref >= lo) & (q_ref <= hi))
    touching = 0
    for q in q_ref[::5]:  # every 5 ms, on a fresh MjData with MuJoCo's whole forward pass
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        touching += d.ncon > 0
    assert touching == 0
    before = api.resolve(s, overrides=["reference.1.amplitude=0.72"])
    q_before = before.reference_at(t[::5])[0]
    hits = 0
    for q in q_before:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        hits += d.ncon > 0
    assert hits > 0  # what the check avoided


def test_no_force_limits_one_note_and_the_summary_says_unlimited(tmp_path):
    m = mujoco.MjModel.from_xml_path(UNLIMITED)
    assert not m.actuator_ctrllimited.any() and not m.actuator_forcelimited.any()
    out = tmp_path / "r"
    proc = _cli(
        "run",
        "--model",
        UNLIMITED,
        "--duration",
        "0.5",
        "--out",
        str(out),
        "--no-rrd",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("the torque there is unlimited") == 1
    assert "no force limit on a1, a2" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["torque_unlimited"] == ["a1", "a2"]
    assert "torque unlimited (no force limit)  a1, a2" in proc.stdout
    assert all(math.isfinite(x) for x in summary["max_abs_torque_nm"])


@pytest.mark.parametrize(
    "path",
    [
        GRIPPER,
        FINGER,
        BASE,
        UNLIMITED,
        COLLIDING,
        str(DATA / "servo.xml"),
        str(DATA / "reacher_gear.xml"),
    ],
)
def test_can_collide_agrees_with_mujoco(path):
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    wide = ~m.jnt_limited.astype(bool)
    found = 0
    for _ in range(300):
        d.qpos[:] = np.where(wide, rng.uniform(-3, 3, m.nq), rng.uniform(lo, hi))
        mujoco.mj_forward(m, d)
        found += d.ncon > 0
    if not can_collide(m):
        assert found == 0
    assert can_collide(m) == (path in (GRIPPER, BASE, COLLIDING))


FOXGLOVE = Path(__file__).parent / "foxglove"


@pytest.mark.skipif(
    not (FOXGLOVE / "node_modules").is_dir() or shutil.which("node") is None,
    reason="run `npm ci --prefix tests/foxglove` (.ci/run does)",
)
def test_foxglove_reads_the_contacts_topic(tmp_path):
    s = api.resolve(model=BASE, duration=0.5)
    api.simulate(s, out=tmp_path, rrd=False)
    done = subprocess.run(
        ["node", str(FOXGLOVE / "read_mcap.js"), str(tmp_path / "run.mcap")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert got["counts"]["/arm/contacts"] == 501 and got["ordered"]
