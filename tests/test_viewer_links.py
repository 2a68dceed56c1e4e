"""--spawn and --connect against a real Rerun viewer process, headless: the ``rerun`` binary of
rerun-sdk as a gRPC server on loopback (``--serve-grpc``), saving what it receives (``--save``),
so that ``rerun rrd compare`` can say it got the run's recording. A viewer that is not there is
one warning, and the files are written all the same."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ioc_mujoco.logs.rerun_log import unreachable

rerun_cli = pytest.importorskip("rerun_cli")

RERUN = Path(rerun_cli.__file__).with_name("rerun")  # the binary itself, not a Python wrapper
CLI = [sys.executable, "-m", "ioc_mujoco"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    return unreachable(f"rerun+http://127.0.0.1:{port}/proxy", 0.2) is None


def _stop(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            if os.waitpid(pid, os.WNOHANG)[0]:  # our child: reaped
                return
        except ChildProcessError:  # not ours (spawned detached): poll its existence
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return
        time.sleep(0.1)
    os.kill(pid, signal.SIGKILL)


def _same_recording(a: Path, b: Path, wait: float = 15.0) -> bool:
    """``rerun rrd compare`` says the two hold the same data (the viewer's file may still be
    being written: retried for a while)."""
    deadline = time.monotonic() + wait
    while True:
        done = subprocess.run(
            [str(RERUN), "rrd", "compare", str(a), str(b)], capture_output=True, text=True
        )
        if done.returncode == 0:
            return True
        if time.monotonic() > deadline:
            print(done.stdout[-2000:], done.stderr[-2000:])
            return False
        time.sleep(0.5)


@pytest.fixture
def viewer(tmp_path):
    """A Rerun gRPC server on a free loopback port; yields (port, the .rrd it saves)."""
    port, saved = _free_port(), tmp_path / "viewer.rrd"
    proc = subprocess.Popen(
        [
            str(RERUN),
            "--serve-grpc",
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
            "--save",
            str(saved),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not _listening(port):
            assert proc.poll() is None and time.monotonic() < deadline, "the viewer did not start"
            time.sleep(0.1)
        yield port, saved
    finally:
        _stop(proc.pid)


def _cli(args, cwd, env=None, timeout=120):
    return subprocess.run(
        CLI + args, capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env
    )


def _warnings(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x.startswith("ioc-mujoco: warning:")]


def test_run_connect_streams_the_recording_to_the_viewer(tmp_path, viewer):
    port, saved = viewer
    done = _cli(
        ["run", "--duration", "2", "--out", "o", "--connect", f"127.0.0.1:{port}"], tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert _warnings(done.stderr) == []
    assert _same_recording(tmp_path / "o" / "run.rrd", saved)


@pytest.mark.slow  # the viewer link of test_run_connect_streams_the_recording_to_the_viewer
def test_replay_connect_streams_the_replay_to_the_viewer(tmp_path, viewer):
    port, saved = viewer
    assert _cli(["run", "--duration", "1", "--out", "o", "--no-rrd"], tmp_path).returncode == 0
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    done = _cli(["replay", "o/run.mcap", "--rrd", "r.rrd", "--connect", url], tmp_path)
    assert done.returncode == 0, done.stderr
    assert "replayed 1001 states" in done.stdout
    assert _same_recording(tmp_path / "r.rrd", saved)


def test_connect_to_no_viewer_is_one_warning_and_the_files_are_written(tmp_path):
    from ioc_mujoco.logs import rerun_log

    port = _free_port()  # nothing listens there
    start = time.perf_counter()
    sinks, problems = rerun_log.viewer_sinks(connect=str(port))
    assert sinks == [] and time.perf_counter() - start < 3.0
    assert problems == [
        f"--connect: no Rerun viewer at rerun+http://127.0.0.1:{port}/proxy (Connection refused)"
    ]
    done = _cli(["run", "--duration", "1", "--out", "o", "--connect", str(port)], tmp_path)
    assert done.returncode == 0, done.stderr
    assert _warnings(done.stderr) == [
        f"ioc-mujoco: warning: {problems[0]}; the run goes on, writing its files"
    ]
    assert "gRPC" not in done.stderr and "Traceback" not in done.stderr
    for name in ("run.mcap", "run.rrd", "summary.json"):
        assert (tmp_path / "o" / name).stat().st_size > 0
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(tmp_path / "o" / "run.rrd")], capture_output=True
    )
    assert verify.returncode == 0
    # a replay with nowhere else to go says so in one line; with --rrd it goes on
    alone = _cli(["replay", "o/run.mcap", "--connect", str(port)], tmp_path, timeout=60)
    assert alone.returncode == 2
    assert alone.stderr.strip().splitlines() == [f"ioc-mujoco: {problems[0]}: nothing to replay to"]
    both = _cli(
        ["replay", "o/run.mcap", "--connect", str(port), "--rrd", "r.rrd"], tmp_path, timeout=60
    )
    assert both.returncode == 0 and len(_warnings(both.stderr)) == 1
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(tmp_path / "r.rrd")], capture_output=True
    )
    assert verify.returncode == 0


def test_a_malformed_address_is_refused_before_anything_is_written(tmp_path):
    done = _cli(
        ["run", "--duration", "1", "--out", "o", "--connect", "ftp://127.0.0.1:1"], tmp_path
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith("ioc-mujoco: --connect ftp://")
    assert not (tmp_path / "o").exists()


@pytest.fixture
def rerun_on_path(tmp_path):
    """A ``rerun`` first on PATH, as Rerun's spawn() looks it up: the real binary, headless
    (a gRPC server saving what it gets), with the arguments spawn() gives it."""
    bin_dir, saved, pidfile = tmp_path / "bin", tmp_path / "spawned.rrd", tmp_path / "pid"
    bin_dir.mkdir()
    script = bin_dir / "rerun"
    script.write_text(
        f'#!/bin/sh\necho $$ > "{pidfile}"\nexec "{RERUN}" --serve-grpc --bind '
        f'127.0.0.1 --save "{saved}" "$@"\n'
    )
    script.chmod(0o755)
    # a display for the native viewer spawn() would open; this stand-in needs none
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "DISPLAY": ":0"}
    try:
        yield env, saved
    finally:
        if pidfile.exists():
            _stop(int(pidfile.read_text()))


def test_run_spawn_opens_a_viewer_and_streams_to_it(tmp_path, rerun_on_path):
    env, saved = rerun_on_path
    port = _free_port()
    done = _cli(
        ["run", "--duration", "2", "--out", "o", "--spawn", "--viewer-port", str(port)],
        tmp_path,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert "Rerun is disabled" not in done.stderr and _warnings(done.stderr) == []
    assert _listening(port)  # the viewer stays open after the run
    assert _same_recording(tmp_path / "o" / "run.rrd", saved)


@pytest.mark.slow  # the viewer link of test_run_spawn_opens_a_viewer_and_streams_to_it
def test_replay_spawn_opens_a_viewer_and_returns(tmp_path, rerun_on_path):
    env, saved = rerun_on_path
    assert _cli(["run", "--duration", "1", "--out", "o", "--no-rrd"], tmp_path).returncode == 0
    port = _free_port()
    done = _cli(
        ["replay", "o/run.mcap", "--spawn", "--viewer-port", str(port), "--rrd", "r.rrd"],
        tmp_path,
        env=env,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert _warnings(done.stderr) == []
    assert _same_recording(tmp_path / "r.rrd", saved)


def test_spawn_without_a_display_is_one_warning(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    port = _free_port()
    done = _cli(
        ["run", "--duration", "1", "--out", "o", "--spawn", "--viewer-port", str(port)],
        tmp_path,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert _warnings(done.stderr) == [
        "ioc-mujoco: warning: --spawn: no display (DISPLAY and WAYLAND_DISPLAY are unset), no "
        "viewer opened; the run goes on, writing its files"
    ]
    assert (tmp_path / "o" / "run.rrd").stat().st_size > 0
