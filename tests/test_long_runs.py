"""Runs of any length: streaming in constant memory, decimated logs, sizes known in advance."""

import importlib.util
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco.api import build_controller
from ioc_mujoco.errors import UserError
from ioc_mujoco.logs.mcap_read import read_log
from ioc_mujoco.plants import make_plant
from ioc_mujoco.run import result
from ioc_mujoco.run.engine import run_one

CLI = [sys.executable, "-m", "ioc_mujoco"]
RERUN = str(Path(sys.executable).with_name("rerun"))
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "screenshot.py"


def _rows(s, block: int, engine: str) -> np.ndarray:
    plant = make_plant(s)
    ctl = build_controller(s, plant)
    parts = []
    run_one(plant, s, ctl, engine, observers=(lambda b: parts.append(b.rows),), block=block)
    return np.concatenate(parts)


@pytest.mark.parametrize("engine", ["python", "c"])
def test_any_block_partition_gives_the_same_run(engine):
    from ioc_mujoco.run import kernel

    if engine == "c" and kernel.load() is None:
        pytest.skip(kernel.why_not())
    s = ioc_mujoco.load(
        "default",
        [
            "duration=3.0",
            "sensor.noise_std=[1e-4, 1e-2]",
            'event=[{kind = "payload", t = 1.5, mass = 2.0}]',
        ],
    )
    a, b = _rows(s, 1000, engine), _rows(s, 337, engine)
    assert a.shape == (3001, 34)
    np.testing.assert_array_equal(a, b)


def test_streamed_summary_equals_the_arrays():
    """The running summary against the same figures computed from the whole arrays."""
    r = ioc_mujoco.simulate(
        "default",
        duration=8.0,
        overrides=["control.kind=pid", "control.kp=[8000, 800]", "control.kd=[60, 20]"],
    )
    s, summ = r.scenario, r.summary
    win = r.t >= 5.0 - 1e-12
    err = r.q - r.q_ref
    np.testing.assert_allclose(
        summ["rms_error_rad"], np.sqrt(np.mean(err[win] ** 2, 0)), rtol=1e-12
    )
    np.testing.assert_allclose(summ["max_abs_error_rad"], np.abs(err[win]).max(0), rtol=0)
    ctl = ~np.isnan(r.u[:, 0])
    np.testing.assert_allclose(summ["max_abs_torque_nm"], np.abs(r.u[ctl]).max(0), rtol=0)
    for j in range(2):
        outside = np.flatnonzero(np.abs(err[:, j]) > 1e-3)
        expected = r.t[outside[-1] + 1] if len(outside) else 0.0
        assert summ["settling_time_s"][j] == pytest.approx(expected, abs=1e-12)
    assert summ["steps"] == s.steps == len(r.t) - 1


def test_keep_every_k_and_none():
    full = ioc_mujoco.simulate("default", duration=3.0)
    tenth = ioc_mujoco.simulate("default", duration=3.0, keep=7)
    assert tenth.kept == "every 7"
    steps = np.r_[np.arange(0, 3001, 7), 3000]
    np.testing.assert_array_equal(tenth.step_index, steps)
    np.testing.assert_array_equal(tenth.q, full.q[steps])
    none = ioc_mujoco.simulate("default", duration=3.0, keep="none")
    assert none.q is None and none.summary == {
        **full.summary,
        **{k: none.summary[k] for k in ("wall_time_s", "real_time_factor")},
    }
    with pytest.raises(UserError, match="keep must be"):
        ioc_mujoco.simulate("default", duration=1.0, keep=0)


def test_default_keep_refuses_beyond_its_limit(monkeypatch):
    monkeypatch.setattr(result, "KEEP_LIMIT_BYTES", 1_000_000)
    with pytest.raises(UserError, match="pass keep='none'"):
        ioc_mujoco.simulate("default", duration=10.0)
    assert ioc_mujoco.simulate("default", duration=10.0, keep="none").summary["steps"] == 10000


@pytest.mark.slow  # 240 s of logged runs: a bound on memory needs long ones (no fast sibling)
def test_memory_does_not_grow_with_the_duration(tmp_path):
    """Python-side peak allocations (numpy included) of a logged run, 40 s against 200 s (both
    beyond the Rerun sink's 20 s of gathered blocks)."""
    peaks = []
    for d in (40.0, 200.0):
        tracemalloc.start()
        ioc_mujoco.simulate("default", duration=d, out=tmp_path / f"{d}", keep="none")
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < 1.2 * peaks[0], peaks


def test_mcap_rate_decimates_and_says_so(tmp_path):
    ioc_mujoco.simulate("default", duration=3.0, out=tmp_path, rrd=False, mcap_rate=100.0)
    log = read_log(tmp_path / "run.mcap")
    np.testing.assert_array_equal(log.steps, np.arange(0, 3001, 10))
    assert log.metadata["mcap_every"] == "10"
    check = subprocess.run(
        [RERUN, "mcap", "check", str(tmp_path / "run.mcap")], capture_output=True
    )
    assert check.returncode == 0


def test_envelopes_hold_each_buckets_min_and_max(monkeypatch):
    import rerun as rr

    from ioc_mujoco.logs import rerun_log

    sent = {}  # what would be sent, as plain arrays
    monkeypatch.setattr(rr.Scalars, "columns", lambda scalars: np.asarray(scalars))
    monkeypatch.setattr(rr, "TimeColumn", lambda name, **kw: (name, next(iter(kw.values()))))

    class Stream:
        def send_columns(self, entity, indexes, columns):
            sent.setdefault(entity, []).append((indexes, columns))

        def log(self, *a, **k):
            pass

    s = ioc_mujoco.load("default", ["duration=1.0"])
    plant = make_plant(s)
    logger = rerun_log.RerunLogger(Stream(), plant.model, plant.joint_names, 1e-3, every=100)
    steps = np.arange(0, 1000)
    rng = np.random.default_rng(0)
    q = rng.standard_normal((1000, 2))
    a = {
        "q": q,
        "q_ref": np.zeros((1000, 2)),
        "xhat": np.zeros((1000, 2, 2)),
        "u": np.ones((1000, 2)),
        "ident_error": np.zeros((1000, 2, 2)),
        "weights": np.zeros((1000, 2, 2, 2)),
        "V": np.zeros((1000, 2)),
        "l": np.zeros((1000, 2)),
        "dq": np.zeros((1000, 2)),
    }
    logger.log_block(a, steps)
    ((idx, cols),) = sent["tracking_error"]
    values = cols  # per bucket: e1 min, e1 max, e2 min, e2 max
    buckets = q.reshape(10, 100, 2)
    np.testing.assert_allclose(values[:, 0], buckets[:, :, 0].min(1))
    np.testing.assert_allclose(values[:, 1], buckets[:, :, 0].max(1))
    np.testing.assert_allclose(values[:, 3], buckets[:, :, 1].max(1))
    np.testing.assert_array_equal(idx[0][1], np.arange(0, 1000, 100))  # at each bucket's start
    pose_steps = next(v for k, v in sent.items() if k.startswith("arm/"))[0][0][0][1]
    assert np.all(np.diff(pose_steps) >= 1000 / 30)  # the 3D arm at <= 30 Hz


@pytest.mark.slow  # four CLI start-ups; the fast sibling below runs cli.main in this process
def test_cli_durations_that_cannot_run_are_one_line_errors(tmp_path):
    for duration, says in (("1e12", "more than the"), ("1e300", "control periods a run can")):
        done = subprocess.run(
            CLI + ["run", "--duration", duration, "--out", str(tmp_path)],
            capture_output=True,
            text=True,
        )
        assert done.returncode == 2 and says in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    bad = subprocess.run(
        CLI + ["run", "--duration", "1", "--mcap-rate", "-5", "--out", str(tmp_path / "bad")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and bad.stderr.strip() == (
        "ioc-mujoco: mcap_rate: must be a positive number of Hz, not -5"
    )
    with pytest.raises(UserError, match="rrd_rate: must be a positive"):
        ioc_mujoco.simulate("default", duration=1.0, rrd_rate=0.0, out=tmp_path / "api")
    done = subprocess.run(
        CLI + ["run", "--duration", "1", "--out", str(tmp_path / "short")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "errors are taken over [0, 1] s" in done.stderr
    summary = (tmp_path / "short" / "summary.json").read_text()
    assert '"rms_error_window_s": [\n    0.0,\n    1.0\n  ]' in summary


def test_durations_that_cannot_run_are_one_line_errors_in_process(tmp_path, capsys):
    """The slow test's checks through cli.main in this process; 1e12 s (the free-space estimate,
    seconds long) is left to it and to tests/test_faults.py's full disk."""
    from ioc_mujoco import cli

    assert cli.main(["run", "--duration", "1e300", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "control periods a run can" in err and len(err.strip().splitlines()) == 1
    argv = ["run", "--duration", "1", "--mcap-rate", "-5", "--out", str(tmp_path / "bad")]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err.strip() == (
        "ioc-mujoco: mcap_rate: must be a positive number of Hz, not -5"
    )
    with pytest.raises(UserError, match="rrd_rate: must be a positive"):
        ioc_mujoco.simulate("default", duration=1.0, rrd_rate=0.0, out=tmp_path / "api")
    assert cli.main(["run", "--duration", "1", "--out", str(tmp_path / "short")]) == 0
    assert "errors are taken over [0, 1] s" in capsys.readouterr().err
    summary = (tmp_path / "short" / "summary.json").read_text()
    assert '"rms_error_window_s": [\n    0.0,\n    1.0\n  ]' in summary


@pytest.mark.slow  # an hour of simulated time and a browser
@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
@pytest.mark.skipif(importlib.util.find_spec("playwright") is None, reason="needs playwright")
def test_a_one_hour_recording_is_small_and_renders(tmp_path):
    ioc_mujoco.simulate("default", duration=3600.0, out=tmp_path, mcap=False, keep="none")
    rrd = tmp_path / "run.rrd"
    assert rrd.stat().st_size < 80e6  # at every step it would be about 1.3 GB
    png = tmp_path / "shot.png"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(rrd), "-o", str(png)],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow  # 700 s of simulated time; the sibling below takes the same path in 30 s
def test_a_long_decimated_log_replays_as_envelopes(tmp_path):
    from ioc_mujoco.tools.replay import replay

    ioc_mujoco.simulate(
        "default", duration=700.0, out=tmp_path, rrd=False, mcap_rate=50.0, keep="none"
    )
    done, _ = replay(tmp_path / "run.mcap", rrd=tmp_path / "replay.rrd")
    assert done.last_step == 700_000 and done.states == 35_001
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(tmp_path / "replay.rrd")], capture_output=True
    )
    assert verify.returncode == 0
    assert (tmp_path / "replay.rrd").stat().st_size < 20e6


def test_a_decimated_log_beyond_the_full_rate_replays_as_envelopes(tmp_path, monkeypatch):
    """The long replay's path at a test's length: envelopes from 10 s on instead of 600 s."""
    from ioc_mujoco.logs import rerun_log
    from ioc_mujoco.tools.replay import replay

    monkeypatch.setattr(rerun_log, "FULL_RATE_S", 10.0)
    ioc_mujoco.simulate(
        "default", duration=30.0, out=tmp_path, rrd=False, mcap_rate=50.0, keep="none"
    )
    done, _ = replay(tmp_path / "run.mcap", rrd=tmp_path / "replay.rrd")
    assert done.last_step == 30_000 and done.states == 1_501
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(tmp_path / "replay.rrd")], capture_output=True
    )
    assert verify.returncode == 0


def test_a_log_read_piece_by_piece_equals_the_whole(tmp_path):
    """iter_log's pieces (what replay and plot read, in constant memory) put together are
    read_log's arrays, with sensor noise, a controller's signals and a torn end."""
    from test_protocol import Recorder

    from ioc_mujoco.logs.mcap_read import iter_log

    ioc_mujoco.simulate(
        "default",
        duration=3.0,
        out=tmp_path,
        rrd=False,
        controller=Recorder(),
        overrides=["sensor.noise_std=[1e-4, 1e-3]"],
        keep="none",
    )
    path = tmp_path / "run.mcap"
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    for f in (path, torn):
        whole = read_log(f)
        pieces = list(iter_log(f, rows=700, align=7))
        assert len(pieces) >= 2
        assert all((p.steps[-1] + 1) % 7 == 0 for p in pieces[:-1])
        np.testing.assert_array_equal(np.concatenate([p.steps for p in pieces]), whole.steps)
        assert set(pieces[0].arrays) == set(whole.arrays) >= {"q_meas", "signals"}
        for key, arr in whole.arrays.items():
            got = np.concatenate([p.arrays[key] for p in pieces])
            np.testing.assert_array_equal(got, arr, err_msg=key)
        assert pieces[-1].recovered == whole.recovered == (f == torn)
