"""The C engine against the Python reference engine: the same doubles, bit for bit."""

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco.run import kernel

ARRAYS = ("q", "dq", "u", "xhat", "ident_error", "weights", "ptrace", "V", "dV", "yu", "l")

pytestmark = pytest.mark.skipif(kernel.load() is None, reason=f"no kernel: {kernel.why_not()}")


def _same(a, b):
    assert a.steps == b.steps and a.diverged_at == b.diverged_at
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.ekf_resets, b.ekf_resets)
    from ioc_mujoco.run.metrics import json_safe  # NaN (no identifier) compares as None

    skip = ("wall_time_s", "real_time_factor")
    sa = json_safe({k: v for k, v in a.summary.items() if k not in skip})
    sb = json_safe({k: v for k, v in b.summary.items() if k not in skip})
    assert sa == sb


@pytest.mark.parametrize(
    "scenario, overrides",
    [
        ("default", []),
        ("paper", []),  # diverges at step 234: the kernel must stop on the same step
        ("paper", ["plant.torque_limit=[inf, inf]"]),
        ("default", ["identifier.trace_max=50.0", "duration=6.0"]),  # EKF trace resets
        ("default", ["plant.integrator=implicitfast", "plant.timestep=0.0005", "duration=6.0"]),
        ("default", ["control.law=hamiltonian_min", "duration=6.0"]),
    ],
)
def test_kernel_equals_python_loop(scenario, overrides):
    py = ioc_mujoco.simulate(scenario, overrides=overrides, engine="python")
    c = ioc_mujoco.simulate(scenario, overrides=overrides, engine="c")
    _same(py, c)


def test_kernel_three_link_arm(data_dir):
    path, model = f"{data_dir}/three_link.toml", {"plant.model": f"{data_dir}/three_link.xml"}
    _same(
        ioc_mujoco.simulate(path, overrides=model, engine="python"),
        ioc_mujoco.simulate(path, overrides=model, engine="c"),
    )


def test_batch_equals_single_runs():
    scenarios = [
        ioc_mujoco.load("default", [f"plant.initial_q=[{q}, -1.0]", "duration=6.0"])
        for q in (1.0, 0.5, -0.3, 0.0)
    ]
    batch = ioc_mujoco.simulate_batch(scenarios, threads=2)
    for s, b in zip(scenarios, batch, strict=True):
        _same(ioc_mujoco.simulate(s, engine="python"), b)


def test_engine_c_refuses_the_euler_plant():
    from ioc_mujoco.errors import UserError

    with pytest.raises(UserError, match="engine 'c'"):
        ioc_mujoco.simulate("default", overrides=["plant.kind=euler"], engine="c", duration=6.0)


def test_bench_quick_mode_runs():
    from ioc_mujoco.tools.bench import format_report, run_bench

    report = run_bench(duration=0.5, repeats=1, batch=2, batch_duration=0.5, batch_repeats=1)
    assert set(report["ratios"]) >= {"a/c", "a/d"} and report["batch"]["arms"] == 2
    assert all(v["us_per_step"] > 0 for v in report["single"].values())
    assert "env-steps/s" in format_report(report)


def test_bench_refuses_a_diverging_scenario():
    from ioc_mujoco.errors import UserError
    from ioc_mujoco.tools.bench import run_bench

    with pytest.raises(UserError, match="stops at step 234"):
        run_bench(scenario="paper", duration=0.5, repeats=1, batch=0)


def test_poses_in_c_equal_the_python_loop(monkeypatch):
    """logs.kinematics computes many poses per call in C (kernel/kinematics.c)."""
    import mujoco

    from ioc_mujoco.logs.kinematics import ArmKinematics
    from ioc_mujoco.plants.mujoco_arm import model_file

    for name, joints in (
        ("two_link_planar", None),
        ("seven_joint_arm", ["shoulder_pitch", "elbow"]),
    ):
        m = mujoco.MjModel.from_xml_path(str(model_file(name)))
        kin = ArmKinematics(m, joints)
        q = np.random.default_rng(0).standard_normal((40, len(joints) if joints else m.nq))
        fast = kin.poses(q)
        with monkeypatch.context() as patch:
            patch.setattr(kernel, "load", lambda: None)
            slow = kin.poses(q)
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)
        assert np.ptp(fast[0], axis=0).max() > 0.01  # the poses move with q


@pytest.mark.slow
def test_a_truncated_cached_kernel_is_rebuilt_not_a_sigbus(tmp_path):
    """Half a cached .so (a full disk, a copy cut short) is found by its checksum and rebuilt;
    the run goes on in the C engine, with the same numbers."""
    import os
    import subprocess
    import sys

    code = (
        "import ioc_mujoco; from ioc_mujoco.run import kernel; "
        "r = ioc_mujoco.simulate('default', duration=0.3, engine='c'); "
        "print(kernel.load() is not None, r.q[-1].tolist())"
    )
    env = {**os.environ, "IOC_MUJOCO_CACHE": str(tmp_path)}

    def run():
        return subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
        )

    first = run()
    assert first.returncode == 0, first.stderr
    (lib,) = tmp_path.glob("ioc_loop-*.so")
    check = kernel.checksum_path(lib)
    assert check.read_text().strip() == __import__("hashlib").sha256(lib.read_bytes()).hexdigest()
    whole = lib.read_bytes()
    lib.write_bytes(whole[: len(whole) // 2])
    second = run()
    assert second.returncode == 0, (second.returncode, second.stderr)  # -7 was SIGBUS
    assert second.stdout == first.stdout
    assert "does not match its checksum; rebuilding it" in second.stderr
    assert lib.read_bytes() == whole  # rebuilt, and the same build
