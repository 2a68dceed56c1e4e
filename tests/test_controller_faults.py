"""A user's controller that fails: each failure is one line naming the controller, exit 2, and
the logs readable up to it; a stop request is honoured between steps of the Python engine."""

import importlib.util
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ioc_mujoco import api
from ioc_mujoco.control.protocol import MAX_SIGNALS, ControllerError
from ioc_mujoco.logs.mcap_read import read_log

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "ioc_mujoco"]

FAULTS = """
import time
import numpy as np

class Ctl:
    def __init__(self, fail="", at=0, size=1):
        if fail == "init":
            raise ValueError("bad gain in my constructor")
        self.fail, self.at, self.size = fail, at, size
    def reset(self, arm):
        if self.fail == "reset":
            raise KeyError("no such joint in my reset")
        self.k = 0
    def __call__(self, t, q, dq, q_ref, dq_ref):
        self.k += 1
        if self.fail == "sleep":
            time.sleep(0.05)
        if self.fail == "nan" and self.k > self.at:
            return np.array([np.nan, 0.0])
        if self.fail == "inf" and self.k > self.at:
            return np.array([0.0, -np.inf])
        return 400.0 * (q_ref - q) + 40.0 * (dq_ref - dq)
    def signals(self):
        if self.fail == "signals" and self.k > self.at:
            raise ZeroDivisionError("my signal")
        return {"big": np.zeros(self.size)}
"""


def _run(tmp_path, params: str, duration="1", extra=()):
    (tmp_path / "faults.py").write_text(FAULTS)
    cmd = CLI + [
        "run",
        "--duration",
        duration,
        "--out",
        "o",
        "--no-rrd",
        "--set",
        'control.kind="faults.py:Ctl"',
        "--set",
        f"control.params={params}",
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=120)


@pytest.mark.parametrize(
    ("params", "line"),
    [
        (
            '{fail = "init"}',
            "controller Ctl: its constructor raised ValueError: bad gain in my constructor",
        ),
        ('{fail = "reset"}', "controller Ctl: reset raised KeyError: 'no such joint in my reset'"),
        (
            '{fail = "signals", at = 300}',
            "controller Ctl: signals() raised ZeroDivisionError at step 300 (t = 0.3 s): my signal",
        ),
        (
            '{fail = "nan", at = 200}',
            "controller Ctl: returned non-finite torques [nan, 0.0] at step 200 (t = 0.2 s)",
        ),
        (
            '{fail = "inf", at = 0}',
            "controller Ctl: returned non-finite torques [0.0, -inf] at step 0 (t = 0 s)",
        ),
        (
            "{size = 1000000}",
            "controller Ctl: signals() returned 1,000,000 floats, more than the "
            f"{MAX_SIGNALS} a step can log (step 0)",
        ),
    ],
    ids=["constructor", "reset", "signals", "nan", "inf", "signals_too_big"],
)
def test_each_controller_failure_is_one_line_exit_2(tmp_path, params, line):
    proc = _run(tmp_path, params)
    assert proc.returncode == 2, proc.stderr
    said = [x for x in proc.stderr.splitlines() if not x.startswith("ioc-mujoco: note:")]
    assert said == [f"ioc-mujoco: {line}"]
    assert "diverged" not in proc.stdout + proc.stderr  # the controller's fault, not the arm's


def test_a_forgotten_return_is_said_as_such():
    class NoReturn:
        def reset(self, arm):
            pass

        def __call__(self, t, q, dq, q_ref, dq_ref):
            self.u = -q

    with pytest.raises(
        ControllerError,
        match=r"^controller NoReturn: returned None at step 0, "
        r"not 2 torques$",
    ):
        api.simulate("default", duration=0.05, controller=NoReturn())


def test_signals_that_change_their_sizes_are_refused_at_that_step():
    class Growing(Sized):
        def signals(self):
            return {"v": self.last[: 1 + int(self.last[0] >= 0.005)]}  # 2 floats from step 5

    with pytest.raises(
        ControllerError,
        match=r"^controller Growing: signals\(\) changed its names "
        r"or sizes at step 5$",
    ):
        api.simulate("default", duration=0.05, controller=Growing(3))


def test_non_finite_torques_keep_the_log_up_to_their_step(tmp_path):
    proc = _run(tmp_path, '{fail = "nan", at = 200}')
    assert proc.returncode == 2
    log = read_log(tmp_path / "o" / "run.mcap")
    assert not log.recovered and log.steps[-1] == 199
    assert np.isfinite(log.arrays["u"]).all()


def test_the_signal_limit_is_a_limit_not_a_memory_error():
    ok = api.simulate("default", duration=0.05, controller=Sized(MAX_SIGNALS))
    assert ok.signals.shape == (51, MAX_SIGNALS)
    with pytest.raises(ControllerError, match=f"{MAX_SIGNALS + 1} floats, more than"):
        api.simulate("default", duration=0.05, controller=Sized(MAX_SIGNALS + 1))


class Sized:
    def __init__(self, size):
        self.size = size

    def reset(self, arm):
        pass

    def __call__(self, t, q, dq, q_ref, dq_ref):
        self.last = np.full(self.size, t)
        return np.zeros(2)

    def signals(self):
        return {"v": self.last}


def test_the_readme_controller_runs_as_written():
    """signals() reads state that only __call__ sets: it is read after the first call."""
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        from my_controller import MyController
    finally:
        sys.path.pop(0)
    ctl = MyController()
    r = api.simulate("default", duration=0.5, controller=ctl)
    assert r.signal_names == ("s[0]", "s[1]")
    s = (r.dq - r.dq_ref) + 20.0 * (r.q - r.q_ref)  # what its signals() returned, row by row
    np.testing.assert_allclose(r.signals[:-1], s[:-1], rtol=0, atol=1e-12)
    assert np.isnan(r.signals[-1]).all()  # the final state has no call
    u = np.clip(-50.0 * s[:-1], [-150.0, -15.0], [150.0, 15.0])
    np.testing.assert_array_equal(r.u[:-1], u)
    # a reset starts it afresh: the call that learns the signals changes no number
    again = api.simulate("default", duration=0.5, controller=MyController())
    np.testing.assert_array_equal(again.q, r.q)


def test_the_example_file_runs_from_the_command_line(tmp_path):
    kind = f'control.kind="{ROOT / "examples" / "my_controller.py"}:MyController"'
    proc = subprocess.run(
        CLI + ["run", "--duration", "0.5", "--out", "o", "--no-rrd", "--set", kind],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    log = read_log(tmp_path / "o" / "run.mcap")
    assert log.signal_names == ("s[0]", "s[1]") and len(log.steps) == 501


def test_one_sigint_stops_a_slow_controller_between_steps(tmp_path):
    """50 ms a call: the 1000-step block would take 50 s; the stop comes at the next step."""
    (tmp_path / "faults.py").write_text(FAULTS)
    cmd = CLI + [
        "run",
        "--duration",
        "20",
        "--out",
        "o",
        "--no-rrd",
        "--set",
        'control.kind="faults.py:Ctl"',
        "--set",
        'control.params={fail = "sleep"}',
    ]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60  # start-up (imports, a loaded machine): the log opens
        # (under a temporary name while it is written)
        while not list((tmp_path / "o").glob("run.mcap*")) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)  # some 50 ms steps
        sent = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        latency = time.perf_counter() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert latency < 2.0, latency  # a step is 50 ms; the writer closes the files meanwhile
    assert "Traceback" not in err
    log = read_log(tmp_path / "o" / "run.mcap")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < log.steps[-1] < 400  # ~20 calls of 50 ms
    assert summary["steps"] == log.steps[-1]  # the last state logged is the one it stopped at


def test_the_per_step_stop_check_costs_little():
    """The Python engine with its per-step look at the flag against the same engine without it,
    side by side in this process (experiments/stop_check_cost.py)."""
    spec = importlib.util.spec_from_file_location(
        "stop_check_cost", ROOT / "experiments" / "stop_check_cost.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    # about 1.00 measured; the load of a shared machine only adds to a ratio, a real cost stays
    # in every attempt: the best of three is taken
    tries = []
    for _ in range(3):
        m = script.measure("pd", duration=1.0, repeats=7)
        assert m["steps"] == 1000 and m["us_without"] > 0
        tries.append(m["ratio"])
        if m["ratio"] < 1.10:
            break
    assert min(tries) < 1.10, tries
