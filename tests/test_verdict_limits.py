"""A loop that its torque limits hold: the summary's share of commands at the limits, counted
against the kept arrays, and the verdict's rule for a start that ends at them."""

import json

import numpy as np
import pytest
from conftest import grid_config

from ioc_mujoco import api
from ioc_mujoco.verdict import START_LONG_S, decide, verdict

VERTICAL = "tests/data/arms/vertical.xml"
# A configuration of the vertical arm's validation grid (experiments/stability_grid.py --arm
# vertical --seed 3 --twins, index 17): w'2 lies below b on joint 1, the linear model grows,
# and the run's commands sit at the torque limit in about 70 % of the periods of [5, 20] s
HELD = grid_config("vertical_held_at_limits")


def _held(duration: float, *extra: str):
    sets = [f"{k}={json.dumps(v)}" for k, v in HELD.items()]
    return api.resolve("default", duration=duration, model=VERTICAL, overrides=[*sets, *extra])


def _share(res, s, lo: float, hi: float) -> np.ndarray:
    """The share of the periods in [lo, hi] s whose command is at its limit, from the arrays."""
    at = (res.t >= lo - 1e-9) & (res.t <= hi + 1e-9)
    return (np.abs(res.u[at]) >= np.array(s.plant.torque_limit)).mean(axis=0)


def test_the_summary_counts_the_commands_at_their_limits():
    # the default start saturates both motors in its first steps (Table I's state)
    s = api.resolve("default", duration=2.0, overrides=["evaluation.window=[0.0, 1.0]"])
    res = api.simulate(s, keep="all")
    want = _share(res, s, 0.0, 1.0)
    assert res.summary["torque_at_limit_share"] == pytest.approx(want.tolist(), abs=0, rel=0)
    assert want.min() > 0.0 and want.max() < 0.5
    # over a window where the loop tracks, none is at its limit
    calm = api.simulate(
        api.resolve("default", duration=8.0, overrides=["evaluation.window=[5.0, inf]"]),
        keep="none",
    )
    assert calm.summary["torque_at_limit_share"] == [0.0, 0.0]


def test_a_start_that_ends_at_the_limits_is_held_there_and_unstable():
    s = _held(20.0)
    v = verdict(s)
    assert v.verdict == "unstable", v.reason
    assert "sit at the torque limits" in v.reason and "> 1" in v.reason
    # its start ran on to 4 s, and still ended at the limits
    assert v.start["duration_s"] == START_LONG_S and max(v.start["end_at_limit"]) > 0.3
    # the run itself: held at the limits well after the start, without diverging
    run = _held(8.0, "evaluation.window=[5.0, inf]")
    res = api.simulate(run, keep="none")
    assert not res.summary["diverged"]
    assert max(res.summary["torque_at_limit_share"]) > 0.3


def _linear(radius: float) -> dict:
    return {
        "radius": radius,
        "radius_unlearned": radius,
        "radius_learned": radius,
        "slope": 1.0,
        "w2_below_b": True,
        "alternating": True,
        "span": 19_000,
    }


def _start(at_limit: float, error: float = 1e-3) -> dict:
    return {
        "duration_s": 4.0,
        "diverged_at_step": None,
        "peak_speed": 1.0,
        "end_error": [error, error],
        "end_speed_error": [error, error],
        "end_at_limit": [at_limit, 0.0],
    }


@pytest.mark.parametrize(
    ("radius", "at_limit", "error", "want"),
    [
        (1.2, 0.4, 1e-3, "unstable"),  # the growing mode has reached the limits
        (0.99, 0.4, 1e-3, "unknown"),  # stable in the model, yet held outside it
        (1.2, 0.0, 1e-3, "stable"),  # off the limits: the sign-alternation rule decides
        (0.99, 0.0, 1e-3, "stable"),
        (1.2, 0.4, 0.9, "unknown"),  # unsettled first: outside the model's reach
        (1.2, 0.008, 1e-3, "stable"),  # passing its limits, not held there (HELD_SHARE)
    ],
)
def test_the_limits_rule_of_the_decision(radius, at_limit, error, want):
    s = api.resolve("default")
    got, why = decide(_linear(radius), _start(at_limit, error), s)
    assert got == want, why
    if at_limit > 0.01 and error < 0.5:
        assert f"{100 * at_limit:.3g} %" in why
