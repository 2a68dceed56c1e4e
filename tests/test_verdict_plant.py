"""The verdict judges the plant that runs: the chain's linear stages against the chain the
engine runs, the perturbed and event plants, the predicted error against real runs, one verdict
per run in summary.json and the MCAP, and a stop at any moment of the verdict."""

import json

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco import api, cli
from ioc_mujoco.control.stability import (
    actuate_blocks,
    neural_loop,
    neural_map,
    sense_blocks,
)
from ioc_mujoco.run.arms import StopFlag
from ioc_mujoco.run.chain import ChainParams, ChainState
from ioc_mujoco.verdict import verdict

T = 1e-3


def _frozen_reference_loop(A, B, T, w1, w2, b12, b22, gain, lam1, lam2, s1, s2):
    """The neural loop's map written out by hand from its derivation (control/stability.py's
    docstring), about a frozen reference without a chain: the independent computation that
    ``neural_map`` must reproduce."""
    n = len(w2)
    eye, zero = np.eye(n), np.zeros((n, n))
    G = gain * w2 / (1.0 + 0.5 * w2 * w2 * b22)
    C = np.hstack(
        [np.diag(-G * b12), np.diag(-G * (b12 * T + b22)), np.diag(G * b22), np.diag(G * b12)]
    )
    X = np.hstack([np.eye(2 * n), np.zeros((2 * n, 2 * n))])
    Xn = A @ X + B @ C
    dq_, dv, e2 = Xn[:n] - X[:n], Xn[n:] - X[n:], X[n:]
    eps = dq_ - T * e2
    d2 = np.hstack([zero, zero, eye, zero])
    d1 = np.hstack([zero, zero, zero, eye])
    col = lambda v: v[:, None]  # noqa: E731
    d2n = col(1 - lam2) * d2 + col(1 - s2 - lam2) * dv + col(lam2 * w2) * C
    d1n = col(1 - lam1) * d1 + col((1 - s1) * T) * e2 + col(1 - s1 - lam1) * eps + col(T - w1) * dv
    return np.vstack([Xn, d2n, d1n])


def _params(n, **kw):
    base = dict(
        n=n,
        period=T,
        play=None,
        quantum=None,
        sensor_delay=0,
        velocity=0,
        velocity_alpha=0.3,
        gain=None,
        command_delay=0,
        rate_step=None,
        drive_beta=None,
        motor=None,
    )
    return ChainParams(**{**base, **kw})


@pytest.mark.parametrize("velocity", [0, 1, 2])
@pytest.mark.parametrize("delay", [0, 1, 3])
def test_the_sense_blocks_are_the_chain_the_engine_runs(velocity, delay):
    """y = C s + D x, s' = A s + B x against run/chain.py's ChainState.sense on random states
    (after its first steps, which start its difference from rest)."""
    n, rng = 2, np.random.default_rng(velocity * 10 + delay)
    chain = ChainState(_params(n, velocity=velocity, sensor_delay=delay))
    A, B, C, D = sense_blocks(n, T, velocity, 0.3, delay)
    s, worst = np.zeros(A.shape[0]), 0.0
    for k, x in enumerate(rng.normal(size=(200, 2 * n))):
        q, dq = chain.sense(k, list(x[:n]), list(x[n:]))
        y = C @ s + D @ x
        s = A @ s + B @ x
        if k > 100:
            worst = max(worst, float(np.abs(np.array(q + dq) - y).max()))
    assert worst < 1e-9


@pytest.mark.parametrize("delay", [0, 1, 2])
@pytest.mark.parametrize("beta", [None, (0.4, 0.9)])
def test_the_actuation_blocks_are_the_chain_the_engine_runs(delay, beta):
    n, rng = 2, np.random.default_rng(delay)
    gain = (1.2, 0.8)
    chain = ChainState(_params(n, gain=gain, command_delay=delay, drive_beta=beta))
    A, B, C, D = actuate_blocks(np.array(gain), delay, None if beta is None else np.array(beta))
    t = np.zeros(A.shape[0])
    for k, u in enumerate(rng.normal(size=(50, n))):
        got = chain.actuate(k, list(u), [0.0] * n)
        np.testing.assert_allclose(got, C @ t + D @ u, rtol=0, atol=1e-12)
        t = A @ t + B @ u


def test_without_a_chain_the_map_is_the_frozen_reference_model():
    rng = np.random.default_rng(4)
    n = 3
    A = np.eye(2 * n) + rng.normal(size=(2 * n, 2 * n)) * 1e-2
    B = rng.normal(size=(2 * n, n)) * 1e-3
    args = [T, *(rng.random(n) for _ in range(4)), 0.5, *(rng.random(n) for _ in range(4))]
    got = neural_map(A, B, *args)
    want = _frozen_reference_loop(A, B, *args)
    np.testing.assert_allclose(got["M"], want, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(neural_loop(A, B, *args), got["M"])
    assert got["F"].shape == (got["M"].shape[0], 6 * n)


def test_a_delay_adds_its_periods_as_states():
    """A command delay of d periods on n joints: d n more states, and the loop's map has them."""
    n = 2
    A, B = np.eye(2 * n), np.vstack([np.zeros((n, n)), np.eye(n) * 1e-3])
    args = [T, np.full(n, 1e-3), np.full(n, 1e-3), np.zeros(n), np.full(n, 1e3), 1.0]
    args += [np.full(n, 0.5)] * 2 + [np.ones(n)] * 2
    plain = neural_map(A, B, *args)["M"].shape[0]
    act = actuate_blocks(np.ones(n), 2, None)
    assert neural_map(A, B, *args, actuate=act)["M"].shape[0] == plain + 2 * n


@pytest.mark.parametrize(
    "scenario, model, overrides",
    [
        ("default", None, []),
        pytest.param("tuned_robust", None, [], marks=pytest.mark.slow),
        pytest.param("default", None, ['chain="lab"'], marks=pytest.mark.slow),
        pytest.param(
            "default", None, ["plant.coulomb_friction=[2.0, 0.5]"], marks=pytest.mark.slow
        ),
    ],
)
def test_the_predicted_error_is_near_the_measured_one(scenario, model, overrides):
    """The linear model driven by the reference predicts the RMS error of the window within a
    factor of 1.5 on these shipped configurations (each joint)."""
    s = api.resolve(scenario, model=model, overrides=overrides)
    v = verdict(s)
    assert v.verdict == "stable", v.reason
    measured = np.array(ioc_mujoco.simulate(s, keep="none").summary["rms_error_rad"])
    ratio = measured / np.array(v.predicted_rms)
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    assert v.linear["window_s"] == [5.0, 20.0]


@pytest.mark.parametrize(
    "overrides",
    [
        ["plant.mass_scale=[0.3, 0.3]", "plant.inertia_scale=[0.3, 0.3]"],
        ["plant.damping_scale=[0.15, 0.15]"],
    ],
)
def test_the_verdict_judges_the_perturbed_plant(overrides):
    """The nominal arm is stable, the perturbed one diverges: so says the verdict, and the run."""
    s = api.resolve("default", overrides=overrides)
    assert verdict(s, nominal_arm=True).verdict == "stable"
    v = verdict(s)
    assert v.verdict == "unstable" and v.plant == "scenario"
    assert ioc_mujoco.simulate(s, keep="none").summary["diverged"]


def test_an_event_is_judged_on_both_plants():
    """A payload added at 10 s: two plants, two sets of samples, the reason says so."""
    s = api.resolve("default", overrides=['event=[{kind = "payload", t = 10.0, mass = 1.0}]'])
    v = verdict(s)
    assert v.verdict == "stable" and "2 plants" in v.reason


def test_a_run_records_its_one_verdict(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "--duration", "6", "--no-rrd", "--out", str(out)]
    assert cli.main([*args, "--set", "plant.payload_mass=0.5"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    rec = summary["verdict"]
    assert rec["verdict"] == "stable" and rec["plant"] == "scenario"
    assert summary["stability_condition_holds"] == [True, True]
    assert len(rec["predicted_rms_error_rad"]) == 2 and rec["window_s"] == [5.0, 6.0]
    from ioc_mujoco.logs.mcap_read import read_log

    assert read_log(out / "run.mcap").summary["verdict"] == rec
    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as f:  # and at the start, where a torn log keeps it
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert json.loads(meta["verdict"]["json"]) == rec
    capsys.readouterr()
    assert cli.main(["check", "--log", str(out)]) == 0
    report = capsys.readouterr().out
    assert "measured" in report and "predicted RMS error over [5, 6] s" in report
    held = "commands at the torque limit in joint1 0 %, joint2 0 % of the window's periods"
    assert held in report and summary["torque_at_limit_share"] == [0.0, 0.0]


@pytest.mark.parametrize("at", [0, 1, 2, 5, 40, 200, 600, 999])
def test_a_stop_during_the_start_run_gives_no_verdict(at, monkeypatch):
    """A stop flag set at step ``at`` of the start run: KeyboardInterrupt, never a verdict."""
    flag = StopFlag()
    real = api.simulate

    def stopped(*a, observers=(), **kw):
        def watch(block):
            if block.hi > at:
                flag.set = True

        return real(*a, observers=(*observers, watch), **kw)

    monkeypatch.setattr(api, "simulate", stopped)
    with pytest.raises(KeyboardInterrupt):
        verdict(api.resolve("default"), stop=flag)
