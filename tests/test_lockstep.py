"""Batched controllers in lockstep (``simulate_batch(..., controller=obj)``): each arm's results
equal its single run bit for bit, and a numpy PD equals the compiled built-in PD."""

import math
from pathlib import Path

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco import api
from ioc_mujoco.control.protocol import ControllerError
from ioc_mujoco.errors import UserError
from ioc_mujoco.run import kernel

pytestmark = pytest.mark.skipif(kernel.load() is None, reason=f"no kernel: {kernel.why_not()}")

ARRAYS = ("q", "dq", "u", "q_ref", "dq_ref", "t", "signals")


class BatchPD:
    """PD on (B, n) arrays, the built-in PD's formula (baselines.PD, kernel/controllers.c);
    optional signals."""

    batched = True

    def __init__(self, kp, kd, with_signals=False, nan_after=None):
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.with_signals, self.nan_after = with_signals, nan_after
        self.calls = 0

    def reset(self, arms):
        self.arms, self.calls = arms, 0
        self._e = np.zeros((len(arms), arms[0].n_joints))

    def __call__(self, t, q, dq, q_ref, dq_ref):
        self.calls += 1
        self._e = q_ref - q
        u = self.kp * (q_ref - q) + self.kd * (dq_ref - dq)
        if self.nan_after is not None and t >= self.nan_after[1]:
            u[self.nan_after[0]] = math.nan
        return u

    def __getattr__(self, name):
        if name == "signals" and self.__dict__.get("with_signals"):
            return lambda: {"calls": np.full(len(self.arms), float(self.calls)), "e": self._e}
        raise AttributeError(name)


def _same(a, b):
    assert (a.steps, a.diverged_at, a.interrupted) == (b.steps, b.diverged_at, b.interrupted)
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
    skip = ("wall_time_s", "real_time_factor", "controller")
    from ioc_mujoco.run.metrics import json_safe

    sa = json_safe({k: v for k, v in a.summary.items() if k not in skip})
    sb = json_safe({k: v for k, v in b.summary.items() if k not in skip})
    assert sa == sb


def _scenarios():
    """Arms that differ in seed, noise, disturbance and duration (they end at different steps)."""
    base = ["control.kind=pd", "evaluation.window=[0.0, inf]"]
    return [
        api.resolve("default", duration=0.8, seed=1, overrides=base),
        api.resolve(
            "default", duration=1.2, seed=2, overrides=[*base, "sensor.noise_std=[1e-4, 1e-3]"]
        ),
        api.resolve(
            "default",
            duration=1.0,
            seed=3,
            overrides=[
                *base,
                "disturbance.kind=step",
                "disturbance.t0=0.3",
                "disturbance.duration=0.2",
                "disturbance.torque=[5.0, 0.5]",
            ],
        ),
        api.resolve(
            "default", duration=0.5, seed=4, overrides=[*base, "sensor.noise_std=[1e-3, 1e-2]"]
        ),
    ]


@pytest.mark.parametrize("threads", [1, 2])
def test_batched_pd_equals_single_runs_and_the_builtin_pd(threads):
    ss = _scenarios()
    pd = BatchPD(ss[0].control.kp, ss[0].control.kd)
    batch = ioc_mujoco.simulate_batch(ss, controller=pd, threads=threads)
    assert [r.steps for r in batch] == [s.steps for s in ss]
    for s, r in zip(ss, batch, strict=True):
        _same(r, ioc_mujoco.simulate(s, controller=pd))  # the same object, on one arm
        builtin = ioc_mujoco.simulate(s, engine="c")  # controllers.c's PD: an independent one
        for name in ("q", "dq", "u"):
            np.testing.assert_array_equal(getattr(r, name), getattr(builtin, name), err_msg=name)
        assert r.summary["controller"].endswith(":BatchPD")
        assert r.summary["rms_error_rad"] == builtin.summary["rms_error_rad"]


def test_block_boundaries_change_nothing(monkeypatch):
    """Blocks of 7 steps: every arm crosses many block ends, where it is observed after its
    next block is given, and its rows still equal its single run."""
    import functools

    from ioc_mujoco import batch

    monkeypatch.setattr(batch, "make_engine", functools.partial(batch.make_engine, block=7))
    ss = _scenarios()
    pd = BatchPD(ss[0].control.kp, ss[0].control.kd)
    for s, r in zip(ss, ioc_mujoco.simulate_batch(ss, controller=pd, threads=2), strict=True):
        one = ioc_mujoco.simulate(s, controller=pd)
        assert (r.steps, r.diverged_at) == (one.steps, one.diverged_at)
        for name in ARRAYS:
            if getattr(one, name) is not None:
                np.testing.assert_array_equal(getattr(r, name), getattr(one, name), name)
        # the summary's sums run block by block: other blocks, other rounding
        np.testing.assert_allclose(
            r.summary["rms_error_rad"], one.summary["rms_error_rad"], rtol=1e-13
        )


def test_signals_per_arm_and_a_model_arm():
    ss = [
        api.resolve(
            "default", model="seven_joint_arm", duration=0.3, seed=i, overrides=["control.kind=pd"]
        )
        for i in range(3)
    ]
    pd = BatchPD(ss[0].control.kp, ss[0].control.kd, with_signals=True)
    batch = ioc_mujoco.simulate_batch(ss, controller=pd, threads=2)
    assert batch[0].signal_names == ("calls", *(f"e[{j}]" for j in range(7)))
    np.testing.assert_array_equal(batch[1].signals[:-1, 0], np.arange(1, ss[1].steps + 1))
    np.testing.assert_array_equal(batch[2].signals[:-1, 1:], (batch[2].q_ref - batch[2].q)[:-1])
    for s, r in zip(ss, batch, strict=True):
        _same(r, ioc_mujoco.simulate(s, controller=pd))


def test_divergence_ends_that_arm_only():
    ss = _scenarios()[:3]
    # arm 1 leaves a tight speed bound; the controller's torques stay finite
    ss[1] = api.resolve(ss[1], overrides=["plant.max_speed=0.5"])
    pd = BatchPD(ss[0].control.kp, ss[0].control.kd)
    batch = ioc_mujoco.simulate_batch(ss, controller=pd)
    single = ioc_mujoco.simulate(ss[1], controller=BatchPD(ss[0].control.kp, ss[0].control.kd))
    assert batch[1].diverged_at == single.diverged_at is not None and batch[1].diverged_at < 100
    _same(batch[1], single)
    assert batch[2].diverged_at is None and batch[2].steps == ss[2].steps
    assert batch[0].diverged_at is None and batch[0].steps == ss[0].steps
    _same(
        batch[0], ioc_mujoco.simulate(ss[0], controller=BatchPD(ss[0].control.kp, ss[0].control.kd))
    )


def test_bad_batched_controllers_say_so_in_one_line():
    ss = _scenarios()[:2]

    class Wrong(BatchPD):
        def __call__(self, t, q, dq, q_ref, dq_ref):
            return np.zeros(q.shape[1])

    with pytest.raises(ControllerError, match=r"Wrong: returned torques of shape \(2,\) at step 0"):
        ioc_mujoco.simulate_batch(ss, controller=Wrong(1.0, 1.0))

    class Single:
        def reset(self, arm): ...

        def __call__(self, t, q, dq, q_ref, dq_ref):
            return q

    with pytest.raises(UserError, match="Single is not batched"):
        ioc_mujoco.simulate_batch(ss, controller=Single())
    other = api.resolve(ss[0], overrides=["control.period=0.002", "plant.timestep=0.001"])
    with pytest.raises(UserError, match="must share both"):
        ioc_mujoco.simulate_batch([ss[0], other], controller=BatchPD(1.0, 1.0))


EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BATCHED = f"{EXAMPLES / 'batched_sliding_mode.py'}:BatchedSlidingMode"
SINGLE = f"{EXAMPLES / 'sliding_mode.py'}:SlidingMode"


def test_the_batched_example_equals_the_single_one_row_by_row():
    kind = lambda k: [f'control.kind="{k}"', "sensor.noise_std=[1e-4, 1e-3]"]  # noqa: E731
    ss = [api.resolve("default", duration=0.5, seed=i, overrides=kind(BATCHED)) for i in range(3)]
    from ioc_mujoco.scenario_files import load_class

    batch = ioc_mujoco.simulate_batch(ss, controller=load_class(BATCHED)())
    for s, r in zip(ss, batch, strict=True):
        one = ioc_mujoco.simulate(api.resolve(s, overrides=kind(SINGLE)))
        for name in ("q", "dq", "u", "signals"):
            np.testing.assert_array_equal(getattr(r, name), getattr(one, name), err_msg=name)


@pytest.mark.slow
def test_sweeps_and_tune_run_a_batched_class_in_lockstep(tmp_path, monkeypatch):
    import csv

    from ioc_mujoco import batch
    from ioc_mujoco.tools.sweep import sweep

    calls = []
    real = batch.run_batched
    monkeypatch.setattr(batch, "run_batched", lambda *a, **k: calls.append(a[0].B) or real(*a, **k))
    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
duration = 1.0
seeds = [1, 2, 3]
[controllers.smc]
set = ['control.kind="{BATCHED}"', "sensor.noise_std=[1e-4, 1e-3]"]
[controllers.stiff]
set = ['control.kind="{BATCHED}"', "control.params={{lam = 40.0}}"]
""")
    with open(sweep(spec, tmp_path / "out", workers=2, progress=False)) as f:
        rows = list(csv.DictReader(f))
    assert sorted(calls) == [3, 3]  # one lockstep batch per controller's params
    for row in rows:
        over = [o for o in row["overrides"].split("; ") if o]
        single = api.simulate(
            api.resolve("default", duration=1.0, seed=int(row["seed"]), overrides=[*over]),
            keep="none",
        )
        assert float(row["rms_error_rad_1"]) == single.summary["rms_error_rad"][0], row

    pytest.importorskip("optuna")
    pytest.importorskip("cmaes")
    from ioc_mujoco.tools import tuning

    calls.clear()
    study = tuning.tune(BATCHED, robust=True, trials=2, batch=2, progress=False)
    assert calls == [len(tuning.TRAINING)] * 2  # each trial's plants in lockstep
    proto = tuning.protocol()
    plants = [[f'control.kind="{BATCHED}"', *p] for p in tuning.TRAINING.values()]
    first = tuning.Evaluator()(proto.base, plants, python=True)
    assert study.trials[0].value == sum(tuning.score(r) for r in first) / len(first)
