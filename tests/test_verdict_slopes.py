"""The verdict's linear model between its two slope ends: where both ends grow, the slopes
between them, checked against the run itself."""

import json

import numpy as np
import pytest

from ioc_mujoco import api
from ioc_mujoco.control.stability import BETWEEN
from ioc_mujoco.verdict import linear_model, verdict

VERTICAL = "tests/data/arms/vertical.xml"
# A configuration of the vertical arm's validation grid with the lab chain
# (experiments/stability_grid.py --arm vertical --seed 3 --twins --chain lab, index 64): w'2
# lies below b on both joints, the model grows at both slope ends, and the run tracks
BOTH_ENDS_GROW = {
    "identifier.w_fixed": [[0.001, 0.003357912595710231], [0.001, 0.02679218046479781]],
    "control.P": [
        [[34659.58126168688, 17329.79063084344], [17329.79063084344, 34659.58126168688]],
        [[329.08436755782964, 164.54218377891482], [164.54218377891482, 329.08436755782964]],
    ],
    "control.K": [[[33.90420691262164, 0.0], [0.0, 1.0]], [[63.181729912275685, 0.0], [0.0, 1.0]]],
    "control.law": "eq9",
    "identifier.eta": [
        [0.9825991045509628, 0.3912922850696283],
        [0.5841164376995563, 0.7739722169300467],
    ],
    "identifier.P0": [81146.9529383858, 318495.1967275041],
    "identifier.Q": [0.016238832150162395, 0.026204195902063653],
    "identifier.R": [0.025429965475921176, 0.22390744263921303],
    "identifier.beta": [1.5418522500967549, 1.5940041671620169],
    "chain": "lab",
}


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
