"""MCAP and Rerun logs: read back with public readers and checked against the in-memory run."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib

import mujoco
import numpy as np
import pytest
from conftest import rrd_rows
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import ioc_mujoco
from ioc_mujoco import scenario_files as scn
from ioc_mujoco.logs.mcap_read import read_log
from ioc_mujoco.tools.replay import replay

RERUN = shutil.which("rerun") or os.path.join(os.path.dirname(sys.executable), "rerun")
CLI = [sys.executable, "-m", "ioc_mujoco"]


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = ioc_mujoco.simulate("default", out=out)
    return result, out


def _decoded(path):
    """Every message of the file through the public mcap reader and protobuf decoding."""
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            topics.setdefault(channel.topic, []).append((message, decoded))
    return topics


@pytest.fixture(scope="module")
def decoded(logged):
    return _decoded(logged[1] / "run.mcap")


def test_counts_spacing_and_sequence(logged, decoded):
    result, _ = logged
    states = decoded["/arm/joint_state"]
    assert len(states) == 20001  # 20,000 control steps and the final state
    for topic in (
        "/arm/reference",
        "/identifier/prediction",
        "/identifier/error",
        "/identifier/weights",
        "/identifier/covariance",
    ):
        assert len(decoded[topic]) == 20001, topic
    assert len(decoded["/controller/cost"]) == 20000  # no control on the final state
    assert len(decoded["/tf"]) == 3 * 2001  # world->link1->link2->tip at 100 Hz
    log_times = np.array([m.log_time for m, _ in states])
    assert np.all(np.diff(log_times) == 1_000_000)  # 1 ms, integer ns
    assert all(m.publish_time == m.log_time == m.sequence * 1_000_000 for m, _ in states)
    assert [m.sequence for m, _ in states] == list(range(20001))


def test_contents_equal_the_result(logged, decoded):
    r, _ = logged
    st = decoded["/arm/joint_state"]
    assert list(st[0][1].name) == ["joint1", "joint2"]
    np.testing.assert_array_equal([d.position for _, d in st], r.q)
    np.testing.assert_array_equal([d.velocity for _, d in st], r.dq)
    np.testing.assert_array_equal([d.effort for _, d in st], r.u)  # NaN on the final state
    ref = decoded["/arm/reference"]
    np.testing.assert_array_equal([d.position for _, d in ref], r.q_ref)
    np.testing.assert_array_equal([d.velocity for _, d in ref], r.dq_ref)
    pred = decoded["/identifier/prediction"]
    np.testing.assert_array_equal([d.position for _, d in pred], r.xhat[:, :, 0])
    np.testing.assert_array_equal([d.velocity for _, d in pred], r.xhat[:, :, 1])
    err = decoded["/identifier/error"]
    np.testing.assert_array_equal([d.position for _, d in err], r.ident_error[:, :, 0])
    w = decoded["/identifier/weights"]
    np.testing.assert_array_equal([d.w2_1 for _, d in w], r.weights[:, :, 1, 0])
    np.testing.assert_array_equal([d.w1_2 for _, d in w], r.weights[:, :, 0, 1])
    cov = decoded["/identifier/covariance"]
    np.testing.assert_array_equal([d.trace2 for _, d in cov], r.ptrace[:, :, 1])
    cost = decoded["/controller/cost"]
    np.testing.assert_array_equal([d.V for _, d in cost], r.V[:-1])
    np.testing.assert_array_equal([d.l for _, d in cost], r.l[:-1])
    np.testing.assert_array_equal([d.yu for _, d in cost], r.yu[:-1])
    held = np.array([d.condition10_held for _, d in cost])
    np.testing.assert_array_equal(held, r.l[:-1] >= 0)
    assert (~held).any(axis=1).sum() == r.summary["passivity_violations"]


def test_tf_tree_is_the_arm_forward_kinematics(logged, decoded):
    """Compose the logged transforms; compare the tip with the planar two-link formula."""
    r, _ = logged
    tf = decoded["/tf"]
    by_child = {}
    for m, d in tf:
        by_child.setdefault(d.child_frame_id, []).append((m.sequence, d))
    assert [
        d.parent_frame_id
        for _, d in (by_child["link1"][0], by_child["link2"][0], by_child["tip"][0])
    ] == ["world", "link1", "link2"]
    for k in (0, 1000, 12340, 20000):
        i = k // 10
        x, y, yaw = 0.0, 0.0, 0.0
        for child in ("link1", "link2", "tip"):
            seq, d = by_child[child][i]
            assert seq == k and d.timestamp.seconds * 10**9 + d.timestamp.nanos == k * 10**6
            tx, ty = d.translation.x, d.translation.y
            x += np.cos(yaw) * tx - np.sin(yaw) * ty
            y += np.sin(yaw) * tx + np.cos(yaw) * ty
            yaw += 2 * np.arctan2(d.rotation.z, d.rotation.w)
        q1, q2 = r.q[k]
        tip = 0.26 * np.array([np.cos(q1) + np.cos(q1 + q2), np.sin(q1) + np.sin(q1 + q2)])
        np.testing.assert_allclose([x, y], tip, atol=1e-12)


def test_metadata_and_attachment(logged):
    r, out = logged
    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = {a.name: a for a in reader.iter_attachments()}
    s = meta["scenario"]
    assert s["seed"] == str(r.scenario.seed)
    assert s["mujoco"] == mujoco.__version__ and s["numpy"] == np.__version__
    assert s["ioc_mujoco"] == ioc_mujoco.__version__
    assert scn.load(tomllib.loads(s["toml"])) == r.scenario  # the fully resolved scenario
    assert json.loads(meta["summary"]["json"])["steps"] == 20000
    assert atts["model.xml"].media_type == "application/xml"


def test_resimulate_from_attachment_and_logged_torques(logged, decoded):
    """Set each logged state, apply its logged torque for one period: the next state matches."""
    r, out = logged
    with open(out / "run.mcap", "rb") as f:
        xml = next(a for a in make_reader(f).iter_attachments() if a.name == "model.xml").data
    model = mujoco.MjModel.from_xml_string(xml.decode())
    substeps = round(r.scenario.control.period / model.opt.timestep)
    assert model.opt.timestep == r.scenario.plant.timestep
    data = mujoco.MjData(model)
    st = decoded["/arm/joint_state"]
    worst = 0.0
    for k in range(0, 20000, 7):
        _, d = st[k]
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:], data.ctrl[:] = d.position, d.velocity, d.effort
        mujoco.mj_step(model, data, substeps)
        _, nxt = st[k + 1]
        worst = max(
            worst, np.abs(data.qpos - nxt.position).max(), np.abs(data.qvel - nxt.velocity).max()
        )
    assert worst <= 1e-9


def test_cli_checks_pass_on_both_files(logged):
    _, out = logged
    env = dict(os.environ, RERUN_ANALYTICS="0")
    check = subprocess.run(
        [RERUN, "mcap", "check", str(out / "run.mcap")], capture_output=True, text=True, env=env
    )
    assert check.returncode == 0, check.stdout + check.stderr
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(out / "run.rrd")], capture_output=True, text=True, env=env
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr


def _rrd_series(path, entity, column=0):
    """(steps, values) of one column of a scalar entity, read back with RrdReader."""
    rows = rrd_rows(path, entity, "Scalars:scalars")
    steps = [step for step, _ in rows]
    values = [v[column] for _, v in rows]
    order = np.argsort(steps, kind="stable")
    return np.array(steps)[order], np.array(values)[order]


def _entities(path):
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(str(path)).stream()}


def test_rrd_holds_the_positions_exactly(logged):
    r, out = logged
    for i, joint in enumerate(r.joint_names):
        steps, q = _rrd_series(out / "run.rrd", f"/tracking/{joint}", column=1)
        np.testing.assert_array_equal(steps, np.arange(20001))
        np.testing.assert_array_equal(q, r.q[:, i])
        _, q_ref = _rrd_series(out / "run.rrd", f"/tracking/{joint}", column=0)
        np.testing.assert_array_equal(q_ref, r.q_ref[:, i])
        _, xhat = _rrd_series(out / "run.rrd", f"/tracking/{joint}", column=2)
        np.testing.assert_array_equal(xhat, r.xhat[:, i, 0])
    entities = _entities(out / "run.rrd")
    expected = {
        "/arm/link1",
        "/arm/link2",
        "/arm/ghost/link1",
        "/arm/link1/geom",
        "/arm/tip_trace",
        "/torque",
        "/controller/l",
        "/identifier/weights",
    }
    assert expected <= entities


def test_replay_rebuilds_the_same_recording(logged, tmp_path):
    r, out = logged
    rrd = tmp_path / "replay.rrd"
    log, seconds = replay(out / "run.mcap", rrd=rrd)
    assert not log.recovered and seconds > 0
    for i, joint in enumerate(r.joint_names):
        steps, q = _rrd_series(rrd, f"/tracking/{joint}", column=1)
        np.testing.assert_array_equal(q, r.q[:, i])
        _, u = _rrd_series(rrd, "/torque", column=i)
        np.testing.assert_array_equal(u, r.u[:-1, i])
    assert _entities(rrd) == _entities(out / "run.rrd")  # same entity paths and blueprint
    verify = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr


def test_reader_arrays_equal_the_result(logged):
    r, out = logged
    log = read_log(out / "run.mcap")
    for name in ("q", "dq", "u", "q_ref", "xhat", "ident_error", "weights", "ptrace", "V", "l"):
        np.testing.assert_array_equal(log.arrays[name], getattr(r, name), err_msg=name)


def test_logging_changes_no_number(logged):
    r, _ = logged
    bare = ioc_mujoco.simulate("default")
    for name in ("q", "dq", "u", "xhat", "weights", "V", "l"):
        np.testing.assert_array_equal(getattr(bare, name), getattr(r, name), err_msg=name)


def test_plot_writes_the_figure(logged, tmp_path):
    from PIL import Image

    _, out = logged
    png = tmp_path / "fig.png"
    done = subprocess.run(
        CLI + ["plot", str(out / "run.mcap"), "-o", str(png)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    w, h = Image.open(png).size
    assert w > 800 and h > 500


def test_rerun_from_the_log_alone(logged, tmp_path):
    """--scenario RUN.mcap re-runs from the file alone (its scenario and its model.xml)."""
    r, out = logged
    again = ioc_mujoco.simulate(str(out / "run.mcap"), duration=6.0)
    np.testing.assert_array_equal(again.q, r.q[:6001])


# ---------------------------------------------------------------------------- crash safety


def _start_run(tmp_path, duration=300):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        CLI + ["run", "--duration", str(duration), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    mcap = out / "run.mcap.partial"  # its name while it is written
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait for a few blocks on disk
        if mcap.exists() and mcap.stat().st_size > 2_000_000:
            return proc, out
        time.sleep(0.05)
    proc.kill()
    pytest.fail("the run wrote no blocks within 60 s")


# SIGINT's finish is in the fast tier with tests/test_controller_faults.py's sigint test
@pytest.mark.parametrize(
    "sig, code", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow), (signal.SIGTERM, 143)]
)
def test_signal_finishes_the_files(tmp_path, sig, code):
    proc, out = _start_run(tmp_path)
    sent = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    latency = time.monotonic() - sent
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err
    assert latency < 5.0  # the loop looks at the stop flag every step
    with open(out / "run.mcap", "rb") as f:  # a complete, indexed file
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    log = read_log(out / "run.mcap")
    assert not log.recovered and log.summary["interrupted"]
    steps = log.summary["steps"]
    assert 1000 < steps < 300_000 and len(log.steps) == steps + 1
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    check = subprocess.run([RERUN, "mcap", "check", str(out / "run.mcap")], capture_output=True)
    assert check.returncode == 0
    verify = subprocess.run([RERUN, "rrd", "verify", str(out / "run.rrd")], capture_output=True)
    assert verify.returncode == 0


def test_sigkill_is_recovered(tmp_path):
    proc, out = _start_run(tmp_path)
    proc.kill()
    proc.wait(timeout=30)
    assert not (out / "run.mcap").exists()  # a killed writer's file keeps its temporary name
    log = read_log(out / "run.mcap.partial")
    assert log.recovered and len(log.steps) >= 1000
    assert np.array_equal(log.steps, np.arange(len(log.steps)))  # whole blocks, no gaps
    rrd = tmp_path / "recovered.rrd"
    done = subprocess.run(
        CLI + ["replay", str(out / "run.mcap.partial"), "--rrd", str(rrd)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0 and "warning" in done.stderr and "truncated" in done.stderr
    # The recovered states are those of an uninterrupted run.
    ref = ioc_mujoco.simulate(
        "default", duration=len(log.steps) / 1000, overrides=["evaluation.window=[0.0, inf]"]
    )
    np.testing.assert_array_equal(log.arrays["q"], ref.q[: len(log.steps)])


def test_a_log_cut_anywhere_reads_as_truncated(tmp_path):
    """A kill can cut the file anywhere, inside a record's header too: every cut after the
    first block reads as truncated, with its complete blocks."""
    out = tmp_path / "run"
    ioc_mujoco.simulate("default", duration=2.0, out=out, rrd=False)
    data = (out / "run.mcap").read_bytes()
    rng = np.random.default_rng(5)
    cut = tmp_path / "cut.mcap"
    for at in sorted(rng.integers(len(data) // 4, len(data) - 100, size=40)):
        cut.write_bytes(data[:at])
        log = read_log(cut)
        assert log.recovered and log.problem.startswith("truncated"), (at, log.problem)


# ---------------------------------------------------------------------------- bad files


def _non_ioc_mcap(path):
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()


@pytest.mark.parametrize("kind", ["missing", "empty", "garbage", "non_ioc", "folder"])
# plot reads with replay's reader; its one-line refusal is fast in tests/test_faults.py
@pytest.mark.parametrize("command", ["replay", pytest.param("plot", marks=pytest.mark.slow)])
def test_bad_files_exit_2_with_one_line(tmp_path, kind, command):
    path = tmp_path / "bad.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_bytes(os.urandom(4096))
    elif kind == "non_ioc":
        _non_ioc_mcap(path)
    elif kind == "folder":
        path.mkdir()
    done = subprocess.run(CLI + [command, str(path)], capture_output=True, text=True)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    expected = {
        "missing": "no such file",
        "empty": "empty",
        "garbage": "not an MCAP",
        "non_ioc": "not an ioc-mujoco log",
        "folder": "folder",
    }[kind]
    assert expected in lines[0]


def test_measurement_topic_when_the_sensor_is_noisy(tmp_path):
    from ioc_mujoco.run.inputs import StepInputs

    ov = ["sensor.noise_std=[1.0e-3, 1.0e-2]"]
    r = ioc_mujoco.simulate("default", overrides=ov, duration=6.0, out=tmp_path, rrd=False)
    topics = _decoded(tmp_path / "run.mcap")
    assert "/arm/measurement" in topics and len(topics["/arm/measurement"]) == 6001
    # the noise of the whole run in one block equals the run's blocks of 1000 steps
    nq, ndq = StepInputs(r.scenario).block(0, r.steps + 1).noise
    assert np.abs(nq).max() > 0 and np.abs(ndq).max() > 0
    meas = np.array([d.position for _, d in topics["/arm/measurement"]])
    np.testing.assert_array_equal(meas, r.q + nq)
    np.testing.assert_array_equal([d.velocity for _, d in topics["/arm/measurement"]], r.dq + ndq)
    clean = _decoded(_clean_run(tmp_path))
    assert "/arm/measurement" not in clean


def _clean_run(tmp_path):
    out = tmp_path / "clean"
    ioc_mujoco.simulate("default", duration=6.0, out=out, rrd=False)
    return out / "run.mcap"


def test_a_diverging_run_leaves_readable_logs(tmp_path):
    done = subprocess.run(
        CLI + ["run", "--scenario", "paper", "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert done.returncode == 3 and "diverged at step 234" in done.stderr
    log = read_log(tmp_path / "run.mcap")
    assert not log.recovered and len(log.steps) == 235 and log.summary["diverged_at_step"] == 234
    assert np.abs(log.arrays["dq"][-1]).max() > 50.0  # the state that broke the speed bound
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(tmp_path / "run.rrd")], capture_output=True
    )
    assert verify.returncode == 0


@pytest.mark.slow  # tests/test_viewer_links.py::test_connect_to_no_viewer_is_one_warning...
def test_an_unreachable_viewer_is_a_warning_and_the_files_are_complete(tmp_path):
    import socket

    with socket.socket() as s:  # a loopback port with nothing behind it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done = subprocess.run(
        CLI
        + [
            "run",
            "--duration",
            "6",
            "--set",
            "evaluation.window=[0.0, inf]",
            "--out",
            str(tmp_path),
            "--connect",
            f"rerun+http://127.0.0.1:{port}/proxy",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and "Traceback" not in done.stderr
    assert "warning: --connect: no Rerun viewer at" in done.stderr
    assert (tmp_path / "summary.json").exists() and not read_log(tmp_path / "run.mcap").recovered
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(tmp_path / "run.rrd")], capture_output=True
    )
    assert verify.returncode == 0


FOXGLOVE = os.path.join(os.path.dirname(__file__), "foxglove")


@pytest.mark.skipif(shutil.which("node") is None, reason="needs Node.js")
@pytest.mark.skipif(
    not os.path.isdir(os.path.join(FOXGLOVE, "node_modules")),
    reason="run `npm ci --prefix tests/foxglove` (.ci/run does)",
)
def test_foxglove_reader_stack_reads_the_log(logged):
    """Foxglove's own libraries (@mcap/core, protobufjs from the file's descriptors) read it."""
    r, out = logged
    done = subprocess.run(
        ["node", os.path.join(FOXGLOVE, "read_mcap.js"), str(out / "run.mcap")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert got["counts"]["/arm/joint_state"] == 20001 and got["counts"]["/tf"] == 6003
    assert got["counts"]["/controller/cost"] == 20000 and got["ordered"]  # merged in time order
    assert got["joint_state"]["name"] == ["joint1", "joint2"]
    assert got["joint_state"]["position"] == r.q[-1].tolist()  # exact through JSON doubles
    tf = got["tf"]
    assert tf["child_frame_id"] == "tip" and tf["timestamp"] == {"seconds": "20", "nanos": 0}
    assert got["metadata"] == ["scenario", "summary"] and got["attachments"] == ["model.xml"]


def _topics(path) -> set[str]:
    with open(path, "rb") as f:
        return {c.topic for c in make_reader(f).get_summary().channels.values()}


def test_each_controller_logs_its_own_columns(tmp_path):
    """A PD run's MCAP has no neural topics; a user's controller's signals are logged under
    their own names; a run with a signal chain adds what was measured and the torque applied."""
    pd = tmp_path / "pd"
    ioc_mujoco.simulate("tuned_pd", duration=0.5, out=pd, rrd=False)
    topics = _topics(pd / "run.mcap")
    assert "/arm/joint_state" in topics and "/arm/reference" in topics
    assert not {t for t in topics if t.startswith(("/identifier", "/controller"))}
    assert "/arm/applied_torque" not in topics
    user = tmp_path / "user"
    example = os.path.join(os.path.dirname(__file__), "..", "examples", "sliding_mode.py")
    ioc_mujoco.simulate(
        "default",
        duration=0.5,
        out=user,
        rrd=False,
        overrides=[f'control.kind="{example}:SlidingMode"'],
    )
    log = read_log(user / "run.mcap")
    assert set(log.signal_names) >= {"s[0]", "s[1]", "switching_share[0]"}
    assert not {t for t in _topics(user / "run.mcap") if t.startswith("/identifier")}
    lab = tmp_path / "lab"
    ioc_mujoco.simulate("tuned_pd", duration=0.5, out=lab, rrd=False, overrides=['chain="lab"'])
    assert {"/arm/applied_torque", "/arm/measurement"} <= _topics(lab / "run.mcap")
    arrays = read_log(lab / "run.mcap").arrays
    assert np.isfinite(arrays["u_applied"][:-1]).all() and np.isnan(arrays["u_applied"][-1]).all()
