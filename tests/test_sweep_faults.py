"""A sweep's spec is checked field by field before any run, and its worker processes end with
it, even when it is killed by SIGKILL."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "ioc_mujoco"]
MINE = f'control.kind="{ROOT / "examples" / "my_controller.py"}:MyController"'


def _sweep(tmp_path, text: str, *extra: str, timeout=120):
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    return subprocess.run(
        CLI + ["sweep", str(spec), "--out", str(tmp_path / "out"), *extra],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ('duration = "long"\n', "duration: must be a number of seconds > 0, not 'long'"),
        ("duration = -1.0\n", "duration: must be a number of seconds > 0, not -1.0"),
        ("seeds = [0, -1]\n", "seeds: must be a non-empty list of integers >= 0"),
        ("seeds = []\n", "seeds: must be a non-empty list of integers >= 0"),
        (
            '[controllers.pd]\nset = "control.kind=pd"\n',
            'controllers.pd.set: must be a list of "PATH=VALUE" strings',
        ),
        ("[controllers.pd]\nsett = []\n", "controllers.pd.sett: unknown key"),
        ('[[case]]\nset = ["plant.payload_mass=1.0"]\n', "case[0]: needs a name"),
        (
            '[random]\nsamples = 3\n"plant.payload_mass" = {low = 2.0, high = 1.0}\n',
            "random.plant.payload_mass: must be {low = ..., high = ...}, numbers, low <= high",
        ),
        ("[random]\nsamples = 0\n", "random.samples: must be an integer > 0, not 0"),
        (
            'duration = 1.0\n[[case]]\nname = "light"\n[[case]]\nname = "broken"\n'
            'set = ["plant.payload_mass=-1.0"]\n',
            "controllers.default, case 'broken': scenario default.toml: plant.payload_mass",
        ),
        (
            'duration = 1.0\n[grid]\n"control.kind" = ["pd", "no_such_module_xyz:Ctl"]\n',
            "case 'control.kind=no_such_module_xyz:Ctl': control.kind: cannot import",
        ),
        (
            f"duration = 1.0\n[controllers.mine]\n"
            f"set = ['{MINE}', 'control.params={{gain = 1}}']\n",
            "controllers.mine, case 'base': control.params: ",
        ),
    ],
    ids=[
        "duration_word",
        "duration_negative",
        "seed_negative",
        "no_seeds",
        "set_not_list",
        "controller_key",
        "case_name",
        "random_range",
        "random_samples",
        "scenario_field",
        "controller_import",
        "controller_params",
    ],
)
def test_a_bad_field_is_one_line_before_any_run(tmp_path, text, says):
    done = _sweep(tmp_path, text)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith(f"ioc-mujoco: sweep {tmp_path / 'spec.toml'}: ")
    assert says in lines[0], lines[0]
    out = tmp_path / "out"
    assert not out.exists() or not any(out.iterdir())  # no run was made


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
@pytest.mark.parametrize("executor", ["local", "dask"])
def test_a_sigkilled_sweeps_workers_are_gone(tmp_path, executor):
    """Runs of a user's controller go to a pool of processes (or a local Dask cluster's
    workers); each would take minutes."""
    if executor == "dask":
        pytest.importorskip("distributed")
    spec = tmp_path / "spec.toml"
    spec.write_text(f"duration = 600.0\nseeds = [0, 1]\n[controllers.mine]\nset = ['{MINE}']\n")
    proc = subprocess.Popen(
        CLI
        + [
            "sweep",
            str(spec),
            "--out",
            str(tmp_path / "out"),
            "--workers",
            "2",
            "--executor",
            executor,
        ],
        stderr=subprocess.PIPE,
    )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline:  # (and perhaps a helper)
            time.sleep(0.2)
            workers = [p for p in _children(proc.pid) if _alive(p)]
        assert len(workers) >= 2, proc.stderr.read1().decode() if proc.poll() else workers
        time.sleep(1.0)  # they are running their first steps
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), workers
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in workers:  # only if the test failed: never leave them running
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
