"""The controller protocol: the built-ins implement it, and a user's controller from a file
outside the package runs through the CLI, a sweep and ``simulate``, its signals logged."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from ioc_mujoco import api
from ioc_mujoco.control.protocol import Arm, Controller
from ioc_mujoco.errors import UserError
from ioc_mujoco.logs.mcap_read import read_log

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "sliding_mode.py"
KIND = f'control.kind="{EXAMPLE}:SlidingMode"'
CLI = [sys.executable, "-m", "ioc_mujoco"]


@pytest.mark.parametrize("kind", ["inverse_optimal", "pid", "computed_torque", "slotine_li"])
def test_builtins_follow_the_protocol_and_match_the_loop(kind):
    """Driven through reset(arm) / __call__ step by step, a built-in controller gives the
    torques the loop logged, bit for bit."""
    s = api.resolve("default", duration=0.3, overrides=[f"control.kind={kind}"])
    r = api.simulate(s, engine="python")
    from ioc_mujoco.control.registry import arm_of
    from ioc_mujoco.plants import make_plant

    plant = make_plant(s)
    ctl = api.build_controller(s, plant)
    assert isinstance(ctl, Controller)
    ctl.reset(arm_of(s, plant.joint_names, plant.torque_limit))
    for k in range(len(r.t) - 1):
        u = ctl(r.t[k], r.q[k], r.dq[k], r.q_ref[k], r.dq_ref[k])
        assert u == r.u[k].tolist(), k


class Recorder:
    """A protocol controller defined here: PD, counting its calls, with signals."""

    def __init__(self, kp=400.0, kd=40.0, fail_at=None, size=None):
        self.kp, self.kd, self.fail_at, self.size = kp, kd, fail_at, size

    def reset(self, arm: Arm) -> None:
        self.arm, self.calls, self.times = arm, 0, []

    def __call__(self, t, q, dq, q_ref, dq_ref):
        if self.fail_at is not None and self.calls == self.fail_at:
            raise RuntimeError("boom")
        self.calls += 1
        self.times.append(t)
        self.e = q_ref - q
        u = self.kp * self.e + self.kd * (dq_ref - dq)
        return u[: self.size] if self.size else u

    def signals(self):
        return {"calls": float(self.calls), "error": self.e if self.calls else np.zeros(2)}


def test_simulate_takes_a_controller_object(tmp_path):
    ctl = Recorder()
    r = api.simulate("default", duration=0.5, controller=ctl, out=tmp_path)
    assert ctl.arm.n_joints == 2 and ctl.arm.joint_names == ("joint1", "joint2")
    assert ctl.arm.period == 0.001 and ctl.arm.torque_limit == (150.0, 15.0)
    assert ctl.calls == 500 and ctl.times[:3] == [0.0, 0.001, 0.002]
    e = r.q_ref[:-1] - r.q[:-1]
    expected = np.clip(400.0 * e + 40.0 * (r.dq_ref[:-1] - r.dq[:-1]), [-150, -15], [150, 15])
    np.testing.assert_array_equal(r.u[:-1], expected)
    assert r.signal_names == ("calls", "error[0]", "error[1]")
    np.testing.assert_array_equal(r.signals[:-1, 0], np.arange(1, 501))
    np.testing.assert_array_equal(r.signals[:-1, 1:], e)
    with open(tmp_path / "run.mcap", "rb") as f:  # decoded by the schema the file carries
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = [
            (m.log_time, d)
            for _, _, m, d in reader.iter_decoded_messages(topics=["/controller/signals"])
        ]
    assert len(msgs) == 500
    assert list(msgs[10][1].calls) == [11.0]
    np.testing.assert_array_equal(list(msgs[10][1].error), e[10])
    log = read_log(tmp_path / "run.mcap")  # and the project's own reader agrees
    assert log.signal_names == r.signal_names
    np.testing.assert_array_equal(log.arrays["signals"], r.signals)


def test_a_file_controller_runs_through_the_cli(tmp_path):
    proc = subprocess.run(
        CLI + ["run", "--duration", "1", "--out", "o", "--set", KIND],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    log = read_log(tmp_path / "o" / "run.mcap")
    assert log.counts["/controller/signals"] == 1000
    done = subprocess.run(
        [
            str(Path(sys.executable).with_name("rerun")),
            "mcap",
            "check",
            str(tmp_path / "o" / "run.mcap"),
        ],
        capture_output=True,
    )
    assert done.returncode == 0


def test_a_file_controller_runs_in_a_sweep_with_its_params(tmp_path):
    from ioc_mujoco.tools.sweep import sweep

    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
duration = 6.0
[controllers.smc]
set = ['{KIND}']
[controllers.smc_stiff]
set = ['{KIND}', 'control.params={{lam = 40.0}}']
[controllers.pd]
set = ["control.kind=pd"]
""")
    results = sweep(spec, tmp_path / "out", workers=2)
    import csv

    with open(results) as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["ok", "ok", "ok"], rows
    rms = {r["controller"]: float(r["rms_error_rad_1"]) for r in rows}
    assert rms["smc"] != rms["smc_stiff"]  # the params reached the constructor


def test_a_failing_controller_stops_cleanly_with_its_logs(tmp_path):
    path = tmp_path / "bad.py"
    path.write_text("""
import numpy as np
class Bad:
    def reset(self, arm):
        self.k = 0
    def __call__(self, t, q, dq, q_ref, dq_ref):
        self.k += 1
        if self.k > 1500:
            raise ZeroDivisionError("division by zero in my law")
        return np.zeros(2)
""")
    cmd = CLI + ["run", "--duration", "3", "--out", "o", "--set", f'control.kind="{path}:Bad"']
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("ioc-mujoco: controller Bad: raised ZeroDivisionError at step 1500")
    assert "Traceback" not in proc.stderr
    log = read_log(tmp_path / "o" / "run.mcap")  # readable up to that step
    assert log.recovered is False and log.steps[-1] == 1499
    rrd = subprocess.run(
        [
            str(Path(sys.executable).with_name("rerun")),
            "rrd",
            "verify",
            str(tmp_path / "o" / "run.rrd"),
        ],
        capture_output=True,
    )
    assert rrd.returncode == 0
    debug = subprocess.run(
        CLI[:3] + ["--debug"] + cmd[3:] + ["--overwrite"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert debug.returncode != 0 and "Traceback" in debug.stderr and "my law" in debug.stderr


@pytest.mark.parametrize(
    ("kind", "params", "expected"),
    [
        ("no_such_module_xyz:Ctl", {}, "cannot import no_such_module_xyz"),
        ("examples/sliding_mode.py:Nope", {}, "has no Nope"),
        ("examples/sliding_mode.py:SlidingMode", {"gain": 1}, "does not take them"),
    ],
)
def test_bad_controller_classes_are_refused_in_one_line(kind, params, expected, monkeypatch):
    monkeypatch.chdir(ROOT)
    with pytest.raises(UserError, match=expected):
        api.simulate(
            "default", duration=0.1, overrides={"control.kind": kind, "control.params": params}
        )


def test_wrong_torque_count_is_an_error_at_its_step():
    with pytest.raises(UserError, match="returned 1 torques at step 0, not 2"):
        api.simulate("default", duration=0.1, controller=Recorder(size=1))


@pytest.mark.slow  # tests/test_study.py::test_tune_a_users_class_on_any_arm_writes_its_winner
def test_a_user_controller_is_tunable(tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    pytest.importorskip("cmaes")
    from ioc_mujoco.tools import tuning

    monkeypatch.chdir(tmp_path)
    kind = f"{EXAMPLE}:SlidingMode"
    study = tuning.tune(kind, robust=False, trials=3, batch=3, progress=False)
    assert len(study.trials) == 3
    assert study.trials[0].params == {"lam": 20.0, "k": 0.2, "kd": 0.02, "width": 0.5}
    path = tuning.write_scenario(kind, False, study, 3, 0, "cmaes")
    assert path.parent == tmp_path and path.name == "tuned_slidingmode.toml"
    assert api.resolve(path).control.params.keys() == {"lam", "k", "kd", "width"}
