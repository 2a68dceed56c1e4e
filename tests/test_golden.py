"""The numbers of the tree before the one stepping engine, kept: every case of
``tests/golden_cases.py`` (shipped scenarios on both engines, plant features, arms with
grippers, tendons and gears, Menagerie arms, user controllers single and batched, both envs,
logged runs read back, a tiny study) gives the digests that ``tests/data/golden.json``
recorded on commit 246c674, bit for bit."""

import json
import platform
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import golden_cases  # noqa: E402

GOLDEN = json.loads((Path(__file__).parent / "data" / "golden.json").read_text())
SAME_BUILD = (GOLDEN["versions"]["mujoco"], GOLDEN["versions"]["machine"]) == (
    mujoco.__version__,
    platform.machine(),
)
pytestmark = pytest.mark.skipif(
    not SAME_BUILD,
    reason=f"digests recorded on MuJoCo {GOLDEN['versions']['mujoco']} / "
    f"{GOLDEN['versions']['machine']}: bit-exact only there",
)


# the fast tier's cases: the compiled loop under each kind of controller, and both envs; the
# slow tier (pytest -m slow) compares every other case
FAST = {
    "shipped/default/c",
    "shipped/tuned_pd/c",
    "shipped/tuned_pid_robust/c",
    "shipped/tuned_ct/c",
    "shipped/tuned_sl/c",
    "env/single/normalized",
    "env/single/torque",
    "env/vector/NextStep/torque",
    "env/vector/SameStep/normalized",
}


@pytest.fixture(scope="module")
def plain_cases():
    return golden_cases.cases()


@pytest.fixture(scope="module")
def menagerie_cases():
    """The cases with the Menagerie arms, whose copies take seconds to prepare: made only when
    a menagerie case runs."""
    return golden_cases.cases(golden_cases.menagerie_arms())


def _names():
    return [
        pytest.param(n, marks=() if n in FAST else pytest.mark.slow)
        for n in sorted(GOLDEN["cases"])
    ]


@pytest.mark.parametrize("name", _names())
def test_digests_equal_the_tree_before_the_engine(request, name):
    menagerie = name.startswith("menagerie/")
    all_cases = request.getfixturevalue("menagerie_cases" if menagerie else "plain_cases")
    if name not in all_cases:
        pytest.skip(f"{name}: its arm is not on this machine")
    want = GOLDEN["cases"][name]
    got = all_cases[name]()
    diff = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
    assert not diff, f"{name}: {', '.join(diff)} differ"


def test_the_file_covers_every_stepping_path():
    names = set(GOLDEN["cases"])
    for prefix in (
        "shipped/",
        "feature/",
        "arm/pusher/",
        "menagerie/panda/",
        "user/",
        "batch/user",
        "env/single/",
        "env/vector/",
        "mcap/",
        "study/",
    ):
        assert any(n.startswith(prefix) for n in names), prefix
    assert np.all([not v.get("error") for v in GOLDEN["cases"].values()])
