"""The stability diagnosis: its closed-form limits, and its verdicts against real runs."""

import subprocess
import sys

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco import api
from ioc_mujoco.control.stability import loop_model, spectral_radius
from ioc_mujoco.plants import make_plant

CLI = [sys.executable, "-m", "ioc_mujoco"]
FINDING_4 = ["identifier.w_fixed=[[0.001, 0.003], [0.001, 0.09]]", "control.law=hamiltonian_min",
             "control.P=[[[1e4, 9e3], [9e3, 1e4]], [[1e4, 9e3], [9e3, 1e4]]]",
             "control.K=[[[100, 0], [0, 1]], [[100, 0], [0, 1]]]"]  # fmt: skip


@pytest.mark.parametrize("gain", [1.0, 0.5])
@pytest.mark.parametrize("x", [0.5, 1.9, 2.1, 12.8])
def test_bias_mode_is_gamma_x_over_one_plus_half_x_for_w2_far_above_b(x, gain):
    """w'2 >> b, a full-absorption EKF (lam = 1), no position coupling: the one mode that is
    not ~1 is gamma x / (1 + x/2), the closed form of DOMAIN's finding 1 (eq9: x < 2)."""
    w2 = 8.0
    F, B, c = loop_model(1e-3, 1e-9, 0.0, 1e-3, w2, 0.0, x / w2**2, gain, 1.0, 1.0)
    eig = np.sort(np.abs(np.linalg.eigvals(F + np.outer(B, c))))
    assert eig[-1] == pytest.approx(max(1.0, gain * x / (1 + x / 2)), rel=1e-6)
    assert (spectral_radius(F, B, c) > 1.0 + 1e-6) == (gain * x / (1 + x / 2) > 1.0)


def test_matched_input_weight():
    """w'2 = b. Before the sigmoid slope is learned (slope 0) eq. (9) needs x < 2 and the
    minimizer is stable at any x; once learned (slope 1) the model is exact and both are."""
    b = 0.05
    for x in (0.5, 1.5, 3.0, 80.0):
        for gain, slope, stable in ((1.0, 0.0, x < 2), (0.5, 0.0, True), (1.0, 1.0, True),
                                    (0.5, 1.0, True)):  # fmt: skip
            F, B, c = loop_model(1e-3, b, 0.0, 1e-3, b, 0.0, x / b**2, gain, 1.0, 1.0, slope)
            r = spectral_radius(F, B, c)
            assert (r < 1.0 + 1e-9) == stable, (x, gain, slope, r)


@pytest.mark.parametrize(
    "scenario, overrides, stable",
    [("paper", [], False), ("default", [], True), ("paper", ["control.law=hamiltonian_min"], True),
     ("default", FINDING_4, True)],
)  # fmt: skip
def test_verdicts_match_the_runs(scenario, overrides, stable):
    s = api.resolve(scenario, overrides=overrides)
    diagnosis = api.diagnose(s, make_plant(s))
    assert all(d["holds"] for d in diagnosis) == stable
    run = ioc_mujoco.simulate(s)
    assert run.summary["diverged"] == (not stable)
    assert run.summary["stability_condition_holds"] == [d["holds"] for d in diagnosis]


def test_check_exit_codes():
    done = subprocess.run(CLI + ["check", "paper"], capture_output=True, text=True)
    assert done.returncode == 3 and "VIOLATED" in done.stdout
    ok = subprocess.run(CLI + ["check", "default"], capture_output=True, text=True)
    assert ok.returncode == 0 and "VIOLATED" not in ok.stdout
    # the old x < 2 rule called finding 4's joint 2 (x = 81) unstable; the model does not
    f4 = subprocess.run(CLI + ["check", "default"] + sum((["--set", o] for o in FINDING_4), []),
                        capture_output=True, text=True)  # fmt: skip
    assert f4.returncode == 0 and "x = w'2^2 Pbar22 = 81" in f4.stdout


def test_transient_recursion_is_the_start_model():
    """transient_peak's scalar recursion (plain floats, for speed) is loop_model with slope 0
    under the torque limit: one step from a random state, both ways."""
    from ioc_mujoco.control.stability import transient_peak

    T, b, mu, w1, w2, b12, b22, gain, l1, l2, lim = (1e-3, 0.003, 2.3, 1e-3, 0.01, 40.0, 2e3,
                                                     1.0, 0.4, 0.5, 150.0)  # fmt: skip
    rng = np.random.default_rng(1)
    for _ in range(20):
        z0 = rng.normal(size=4) * [0.5, 2.0, 1.0, 0.5]
        F, B, c = loop_model(T, b, mu, w1, w2, b12, b22, gain, l1, l2, slope=0.0)
        z1 = F @ z0 + B * np.clip(c @ z0, -lim, lim)
        ref = np.zeros(2)
        peak = transient_peak(T, b, mu, w1, w2, b12, b22, gain, [l1], [l2], z0, ref, lim)
        assert peak == pytest.approx(max(abs(z0[1]), abs(z1[1])), rel=1e-12)
