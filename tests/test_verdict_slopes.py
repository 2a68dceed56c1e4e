"""The verdict's linear model between its two slope ends: where both ends grow, the slopes
between them, checked against the run itself."""

import json

import numpy as np
import pytest
from conftest import grid_config

from ioc_mujoco import api
from ioc_mujoco.control.stability import BETWEEN
from ioc_mujoco.verdict import linear_model, verdict

VERTICAL = "tests/data/arms/vertical.xml"
# A configuration of the vertical arm's validation grid with the lab chain
# (experiments/stability_grid.py --arm vertical --seed 3 --twins --chain lab, index 64): w'2
# lies below b on both joints, the model grows at both slope ends, and the run tracks
BOTH_ENDS_GROW = grid_config("vertical_lab_both_ends_grow")


def _scenario():
    sets = [f"{k}={json.dumps(v)}" for k, v in BOTH_ENDS_GROW.items()]
    return api.resolve("default", duration=20.0, model=VERTICAL, overrides=sets)


def test_where_both_ends_grow_the_slopes_between_decide_and_predict_the_run():
    s = _scenario()
    linear = linear_model(s)[2]
    assert linear["radius_unlearned"] > 1.0 and linear["radius_learned"] > 1.0
    assert linear["w2_below_b"]
    # the slope taken is the one between the ends with the smallest radius, and it is stable
    inner = {k: linear["radius_by_slope"][k] for k in BETWEEN}
    assert linear["slope"] == min(inner, key=inner.get) and linear["radius"] < 1.0
    v = verdict(s)
    assert v.verdict == "stable" and f"at the slope s = {linear['slope']:g}" in v.reason
    # the run tracks, with the error the model at that slope predicts (within 15 %)
    res = api.simulate(s, keep="none")
    assert not res.summary["diverged"]
    measured = np.array(res.summary["rms_error_rad"])
    assert measured.max() < 0.01
    np.testing.assert_allclose(v.predicted_rms, measured, rtol=0.15)


def test_where_an_end_is_stable_the_slopes_between_are_not_modelled():
    s = api.resolve("default", duration=20.0)
    linear = linear_model(s)[2]
    assert linear["slope"] in (0.0, 1.0) and linear["radius"] < 1.0
    assert set(linear["radius_by_slope"]) == {0.0, 1.0}


@pytest.mark.parametrize("slope", [0.0, 1.0])
def test_the_verdicts_model_at_an_end_is_the_one_without_the_slopes_between(slope):
    """Asking for more slopes changes nothing at the ends: the same radius, bit for bit."""
    s = _scenario()
    plain = linear_model(s)[2]
    more = linear_model(s, (0.0, 0.25, 1.0))[2]
    assert more["radius_by_slope"][slope] == plain["radius_by_slope"][slope]
