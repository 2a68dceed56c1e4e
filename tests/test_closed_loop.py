"""The closed loop: determinism, the paper's and the default scenario's behaviour, the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco.paper.rhonn import sigmoid

ARRAYS = (
    "t",
    "q",
    "dq",
    "q_ref",
    "dq_ref",
    "u",
    "xhat",
    "ident_error",
    "weights",
    "ptrace",
    "V",
    "dV",
    "yu",
    "l",
)


@pytest.fixture(scope="module")
def default_run():
    return ioc_mujoco.simulate("default")


def test_default_tracks_within_bar(default_run):
    s = default_run.summary
    assert not s["diverged"] and s["steps"] == 20000
    assert s["rms_error_window_s"] == [5.0, 20.0]
    assert max(s["rms_error_rad"]) <= 2.0e-3
    assert s["max_abs_torque_nm"][0] <= 150.0 and s["max_abs_torque_nm"][1] <= 15.0
    # Independent recomputation of the headline figure from the arrays.
    r = default_run
    win = r.t >= 5.0
    rms = np.sqrt(
        np.mean((r.q[win] - 1.4 * np.sin(np.array([0.25, 0.34]) * r.t[win, None])) ** 2, 0)
    )
    np.testing.assert_allclose(rms, s["rms_error_rad"], rtol=1e-12)


def test_determinism():
    a = ioc_mujoco.simulate("default", duration=6.0, seed=3)
    b = ioc_mujoco.simulate("default", duration=6.0, seed=3)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_identifier_sees_applied_torque_and_predicts_eq37(default_run):
    r, s = default_run, default_run.scenario
    a, b, g = s.identifier.alpha, np.array(s.identifier.beta), s.identifier.gamma
    wf = np.array(s.identifier.w_fixed)
    k = np.arange(0, 19999)
    w = r.weights[k]  # weights used at step k
    S1, S2 = sigmoid(r.q[k], a, b, g), sigmoid(r.dq[k], a, b, g)
    x1 = w[:, :, 0, 0] * S1 + w[:, :, 0, 1] + wf[:, 0] * r.dq[k]
    x2 = w[:, :, 1, 0] * S2 + w[:, :, 1, 1] + wf[:, 1] * r.u[k]
    np.testing.assert_allclose(r.xhat[k + 1, :, 0], x1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.xhat[k + 1, :, 1], x2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.ident_error[:, :, 0], r.q - r.xhat[:, :, 0], atol=1e-15)
    saturated = np.abs(r.u[:-1, 0]) == 150.0
    assert saturated.sum() > 0  # the early transient saturates joint 1


def test_cost_terms_are_consistent(default_run):
    r = default_run
    c = ~np.isnan(r.u[:, 0])
    np.testing.assert_allclose(r.dV[c], r.yu[c] - r.l[c] / 2, rtol=1e-6, atol=1e-9)
    assert r.summary["passivity_violations"] == int(np.any(r.l[c] < 0, axis=1).sum())


@pytest.mark.parametrize("plant", ["mujoco", "euler"])
def test_paper_scenario_diverges_on_joint_1(plant):
    r = ioc_mujoco.simulate("paper", overrides={"plant.kind": plant})
    s = r.summary
    assert s["diverged"]
    # Pinned: joint 1's speed leaves the 50 rad/s bound within the first half second.
    assert 100 < s["diverged_at_step"] < 500
    last = r.dq[-1]
    assert abs(last[0]) > 50.0 and abs(last[1]) <= 50.0
    assert len(r.t) == s["diverged_at_step"] + 1


def test_paper_joint1_condition_explains_divergence():
    # x = w'2^2 Pbar22: 12.8 for the paper's joint 1, 1.62 for joint 2, 1.0 default.
    from ioc_mujoco.paper.inverse_optimal import pbar

    for name, expect in (("paper", (12.8, 1.62)), ("default", (1.0, 1.62))):
        s = ioc_mujoco.load(name)
        triples = zip(s.identifier.w_fixed, s.control.P, s.control.K, strict=True)
        x = [wf[1] ** 2 * pbar(np.array(P), np.array(K))[1, 1] for wf, P, K in triples]
        np.testing.assert_allclose(x, expect)


def test_three_link_arm(data_dir):
    r = ioc_mujoco.simulate(
        f"{data_dir}/three_link.toml", overrides={"plant.model": f"{data_dir}/three_link.xml"}
    )
    assert r.q.shape == (10001, 3) and r.weights.shape == (10001, 3, 2, 2)
    assert not r.summary["diverged"]
    assert max(r.summary["rms_error_rad"]) < 0.02


def test_substeps_zero_order_hold():
    """Ten 0.1 ms physics steps per 1 ms period: the loop still runs at 1 kHz."""
    r = ioc_mujoco.simulate("default", duration=6.0, overrides={"plant.timestep": 0.0001})
    assert r.steps == 6000 and not r.summary["diverged"]


def cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "ioc_mujoco", *args], capture_output=True, text=True, cwd=cwd
    )


def test_cli_run_writes_summary(tmp_path):
    p = cli("run", "--duration", "6", "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    for key in (
        "scenario",
        "plant",
        "steps",
        "duration_s",
        "rms_error_rad",
        "rms_error_window_s",
        "max_abs_error_rad",
        "max_abs_torque_nm",
        "rms_identification_error",
        "passivity_violations",
        "diverged",
        "diverged_at_step",
        "wall_time_s",
        "real_time_factor",
    ):
        assert key in s
    assert s["steps"] == 6000 and "RMS error" in p.stdout


def test_cli_paper_exits_3_with_readable_summary(tmp_path):
    p = cli("run", "--scenario", "paper", "--out", str(tmp_path / "p"))
    assert p.returncode == 3
    s = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert s["diverged"] is True and s["rms_error_rad"] == [None, None]


@pytest.mark.parametrize(
    "args",
    [
        ("run", "--scenario", "no_such"),
        ("run", "--set", "control.P.0=[[1,2],[2,1]]"),
        ("run", "--set", "plant.timestep=0.0003"),
        ("run", "--duration", "abc"),
        ("run", "--set", "nonsense"),
        ("bogus",),
    ],
)
def test_cli_bad_input_one_line_exit_2(args, tmp_path):
    p = cli(*args, "--out", str(tmp_path)) if args[0] == "run" else cli(*args)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_unwritable_output_is_one_line_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    done = subprocess.run(
        [sys.executable, "-m", "ioc_mujoco", "run", "--duration", "6", "--out", str(blocker / "x")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
