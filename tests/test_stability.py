"""The stability verdict: its model's closed forms, its parts against independent computations,
and its calls against real runs."""

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import grid_config

import ioc_mujoco
from ioc_mujoco import api
from ioc_mujoco.arms.linearize import period_maps
from ioc_mujoco.control.stability import (
    ekf_gain_path,
    euler_joint,
    neural_loop,
    pd_loop,
    spectral_radius,
)
from ioc_mujoco.paper.ekf import bound_trace, ekf_update
from ioc_mujoco.paper.rhonn import sigmoid
from ioc_mujoco.plants import make_plant
from ioc_mujoco.verdict import verdict

CLI = [sys.executable, "-m", "ioc_mujoco"]
SCENARIOS = Path(ioc_mujoco.__file__).parent / "scenarios"
ONE = np.ones(1)


def _joint(b, w2, x, gain, lam, slope, b12=0.0):
    A, B = euler_joint(1e-3, b, 0.0)
    return neural_loop(
        A,
        B,
        1e-3,
        1e-3 * ONE,
        w2 * ONE,
        b12 * ONE,
        x / w2**2 * ONE,
        gain,
        lam * ONE,
        lam * ONE,
        slope * ONE,
        slope * ONE,
    )


@pytest.mark.parametrize("gain", [1.0, 0.5])
@pytest.mark.parametrize("x", [0.5, 1.9, 2.1, 12.8])
def test_bias_mode_is_gamma_x_over_one_plus_half_x_for_w2_far_above_b(x, gain):
    """w'2 >> b, a full-absorption EKF (lam = 1), no position coupling: the one mode that is
    not ~1 is gamma x / (1 + x/2), the closed form of DOMAIN's finding 1 (eq9: x < 2)."""
    eig = np.sort(np.abs(np.linalg.eigvals(_joint(1e-9, 8.0, x, gain, 1.0, 1.0))))
    assert eig[-1] == pytest.approx(max(1.0, gain * x / (1 + x / 2)), rel=1e-6)


def test_matched_input_weight():
    """w'2 = b. Before the sigmoid slope is learned (s = 0) eq. (9) needs x < 2 and the
    minimizer is stable at any x; once learned (s = 1) the model is exact and both are."""
    for x in (0.5, 1.5, 3.0, 80.0):
        for gain, slope, stable in (
            (1.0, 0.0, x < 2),
            (0.5, 0.0, True),
            (1.0, 1.0, True),
            (0.5, 1.0, True),
        ):
            r = spectral_radius(_joint(0.05, 0.05, x, gain, 1.0, slope))
            assert (r < 1.0 + 1e-9) == stable, (x, gain, slope, r)


def test_ekf_gain_path_is_the_papers_recursion():
    """The inlined recursion against ekf_update and bound_trace, resets included."""
    chi = (1.4 * np.sin(np.linspace(0.0, 20.0, 5001))).tolist()
    lam, resets = ekf_gain_path(chi, 1e4, 5e3, 1e4, 0.8, 1.0, 1.0, 0.0, 1e5)
    p, want, count = (1e4, 0.0, 1e4), [], 0
    for c in chi:
        h = float(sigmoid(c, 1.0, 1.0, 0.0))
        *_, p11, p12, p22, k1, k2 = ekf_update(0.0, 0.0, *p, h, 1.0, 0.0, 0.8, 5e3, 1e4)
        want.append(0.8 * (h * k1 + k2))
        p11, p12, p22, reset = bound_trace(p11, p12, p22, 1e4, 1e5)
        count += bool(reset)
        p = (p11, p12, p22)
    assert resets == count > 10
    np.testing.assert_allclose(lam, want, rtol=1e-12)
    from ioc_mujoco.run.kernel import ekf_gain_path as compiled

    fast, fast_resets = ekf_gain_path(chi, 1e4, 5e3, 1e4, 0.8, 1.0, 1.0, 0.0, 1e5, compiled)
    assert fast_resets == resets
    np.testing.assert_array_equal(fast, lam)  # the same operations in the same order
    for engine in (None, compiled):  # in two pieces, P carried between them
        state = [1e4, 0.0, 1e4]
        a, ra = ekf_gain_path(chi[:1234], 1e4, 5e3, 1e4, 0.8, 1.0, 1.0, 0.0, 1e5, engine, state)
        b, rb = ekf_gain_path(chi[1234:], 1e4, 5e3, 1e4, 0.8, 1.0, 1.0, 0.0, 1e5, engine, state)
        assert ra + rb == resets
        np.testing.assert_array_equal(np.concatenate([a, b]), lam)


def test_period_maps_carry_the_mass_matrix_and_gravity():
    """B's speed block is T D(q)^-1 (mj_fullM) and A's speed-from-position block is
    T d(qacc)/dq (mj_forward's accelerations, central differences) to O(T): the mass matrix,
    and on the seven-joint arm gravity's stiffness, which the two-link (horizontal) lacks."""
    from ioc_mujoco.arms.mjcf import home_qpos

    for scen, model in (("default", None), ("default", "models/seven_joint_arm.xml")):
        s = api.resolve(scen, model=model)
        plant = make_plant(s)
        m, lay = plant.model, plant.layout
        n, T = s.n_joints, s.control.period
        q = np.array(s.plant.initial_q)
        A, B = period_maps(m, lay, q, np.zeros(n), int(round(T / s.plant.timestep)))
        d = mujoco.MjData(m)
        qadr, dof = list(lay.qpos_adr), list(lay.dof_adr)

        def qacc(qq, m=m, d=d, qadr=qadr, dof=dof):
            d.qpos[:] = home_qpos(m)[0]
            d.qpos[qadr] = qq
            d.qvel[:] = 0.0
            d.ctrl[:] = 0.0
            mujoco.mj_forward(m, d)
            return d.qacc[dof].copy()

        qacc(q)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        Dinv = np.linalg.inv(M)[np.ix_(dof, dof)]
        np.testing.assert_allclose(B[n:], T * Dinv, rtol=0.05, atol=1e-3 * np.abs(T * Dinv).max())
        J = np.column_stack([(qacc(q + 1e-6 * e) - qacc(q - 1e-6 * e)) / 2e-6 for e in np.eye(n)])
        scale = np.abs(T * J).max()
        np.testing.assert_allclose(A[n:, :n], T * J, rtol=0.05, atol=0.02 * max(scale, 1e-12))
        assert (scale > 1e-3) == (model is not None)  # gravity: only the seven-joint arm


def test_pd_loop_is_the_linear_arm_under_pd():
    """One step of pd_loop from a random error against u = -kp e1 - kd e2 through (A, B)."""
    rng = np.random.default_rng(3)
    A, B = euler_joint(1e-3, 0.09, 0.175)
    kp, kd, ki = np.array([300.0]), np.array([5.0]), np.array([100.0])
    z = rng.normal(size=3)
    want_x = A @ z[:2] + B @ (-kp * z[:1] - kd * z[1:2] - ki * z[2:])
    got = pd_loop(A, B, kp, kd, ki, 1e-3) @ z
    np.testing.assert_allclose(got[:2], want_x, rtol=1e-12)
    assert got[2] == pytest.approx(z[2] + 1e-3 * z[0])


@pytest.mark.parametrize(
    "scenario, overrides, want, diverges",
    [
        ("paper", [], "unstable", True),
        ("default", [], "stable", False),
        ("paper", ["control.law=hamiltonian_min"], "stable", False),
        (
            "tuned_pd",
            ["control.kd=[59.0, 25.0]", "plant.torque_limit=[inf, inf]"],
            "unstable",
            True,
        ),
        ("tuned_pd_robust", [], "stable", False),
    ],
)
def test_verdicts_match_the_runs(scenario, overrides, want, diverges):
    s = api.resolve(scenario, overrides=overrides, duration=10.0)
    assert verdict(s).verdict == want
    assert ioc_mujoco.simulate(s).summary["diverged"] == diverges


def test_the_start_transient_is_part_of_the_verdict():
    """Literal Table II diverges within 0.25 s: the start run on the nominal arm catches it."""
    v = verdict(api.resolve("paper"))
    assert v.verdict == "unstable" and "start transient" in v.reason
    assert v.start["duration_s"] == 1.0 and v.start["diverged_at_step"] < 1000


def test_no_shipped_tuned_scenario_that_tracks_is_called_unstable():
    for path in sorted(SCENARIOS.glob("tuned*.toml")):
        s = api.resolve(path.stem)
        v = verdict(s)
        summ = ioc_mujoco.simulate(s, keep="none").summary
        tracks = not summ["diverged"] and max(summ["rms_error_rad"]) < 0.01
        if tracks:
            assert v.verdict != "unstable", (path.stem, v.reason)
            assert False not in summ["stability_condition_holds"], path.stem


@pytest.mark.slow  # six CLI start-ups; test_check_exit_codes_in_process is the fast sibling
def test_check_exit_codes_and_run_notes(tmp_path):
    done = subprocess.run(CLI + ["check", "paper"], capture_output=True, text=True)
    assert done.returncode == 3 and "UNSTABLE" in done.stdout
    ok = subprocess.run(CLI + ["check", "default"], capture_output=True, text=True)
    assert ok.returncode == 0 and "STABLE" in ok.stdout
    ct = subprocess.run(CLI + ["check", "tuned_ct"], capture_output=True, text=True)
    assert ct.returncode == 4 and "no diagnosis for controller kind computed_torque" in ct.stdout
    assert len(ct.stdout.splitlines()) == 1
    bad = subprocess.run(CLI + ["check", "no_such_scenario"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    helped = subprocess.run(CLI + ["check", "--help"], capture_output=True, text=True)
    assert "exit codes: 0 stable; 3 unstable; 4 unknown" in " ".join(helped.stdout.split())
    args = ["run", "--scenario", "tuned_robust", "--duration", "2", "--no-mcap", "--no-rrd"]
    run = subprocess.run(CLI + args, capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 0 and "warning" not in run.stderr and "VIOLATED" not in run.stdout


def test_check_exit_codes_in_process(capsys):
    """The slow test's exit codes through cli.main in this process."""
    from ioc_mujoco import cli

    assert cli.main(["check", "paper"]) == 3 and "UNSTABLE" in capsys.readouterr().out
    assert cli.main(["check", "default"]) == 0 and "STABLE" in capsys.readouterr().out
    assert cli.main(["check", "tuned_ct"]) == 4
    out = capsys.readouterr().out
    assert "no diagnosis for controller kind computed_torque" in out
    assert len(out.splitlines()) == 1
    assert cli.main(["check", "no_such_scenario"]) == 2
    assert "Traceback" not in capsys.readouterr().err


# A configuration of the two-link arm's validation grid (experiments/stability_grid.py --arm
# two_link --seed 3 --twins, index 212): its linear model is stable, and its start still sits at
# the torque limits at 4 s, which the model does not hold
HELD_STABLE_MODEL = grid_config("two_link_held_stable_model")


def test_an_unknown_configuration_gets_one_note_from_run(tmp_path):
    """A start held at its limits where the linear model is stable: unknown, one note, no
    warning, and the same from check."""
    sets = [a for k, v in HELD_STABLE_MODEL.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    args = ["run", "--scenario", "default", "--duration", "5", "--no-mcap", "--no-rrd", *sets]
    run = subprocess.run(CLI + args, capture_output=True, text=True, cwd=tmp_path)
    notes = [line for line in run.stderr.splitlines() if "stability" in line]
    assert len(notes) == 1 and notes[0].startswith("ioc-mujoco: note: stability unknown")
    assert "sit at the torque limits" in notes[0] and "< 1" in notes[0]
    assert "warning" not in run.stderr and "VIOLATED" not in run.stdout
    check = subprocess.run(CLI + ["check", "default", *sets], capture_output=True, text=True)
    assert check.returncode == 4 and "UNKNOWN: linear model" in check.stdout


def test_a_start_that_never_settles_runs_to_the_end_and_is_unstable():
    """A slow EKF (P(0) = 1, Q = 0): the start is unsettled at 1 s and at 4 s; the rest of the
    run is simulated too, and the arm is still radians off the reference at its end."""
    slow = ["identifier.P0=1.0", "identifier.Q=0.0"]
    for duration in (6.0, 20.0):
        s = api.resolve("default", duration=duration, overrides=slow)
        v = verdict(s)
        assert v.verdict == "unstable" and "the whole run simulated" in v.reason, v.reason
        assert v.start["duration_s"] == duration and v.start["diverged_at_step"] is None
        assert max(v.start["end_error"]) > 1.0
        # the start run is the run: its end error is the run's own
        res = ioc_mujoco.simulate(s, keep="all")
        tail = slice(len(res.t) * 3 // 4, None)
        got = np.abs(res.q[tail] - res.q_ref[tail]).max(axis=0)
        assert got.tolist() == v.start["end_error"]
