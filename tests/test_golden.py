"""The numbers of the tree before the one stepping engine, kept: every case of
``tests/golden_cases.py`` (shipped scenarios on both engines, plant features, arms with
grippers, tendons and gears, Menagerie arms, user controllers single and batched, both envs,
logged runs read back, a tiny study) gives the digests of commit 246c674, bit for bit.

Digests are bit-exact only on one MuJoCo build and one set of CPU instructions
(``golden_cases.cpu_features``). Where this machine matches ``tests/data/golden.json`` the test
reads the file; elsewhere it computes 246c674's digests on this machine first, from the commit
in this checkout's history (``git archive``, the cases run against its ``src``), which is what
the file holds for its own machine."""

import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import golden_cases  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE = "246c674"
GOLDEN = json.loads((Path(__file__).parent / "data" / "golden.json").read_text())
SAME_MACHINE = GOLDEN["versions"] == golden_cases.versions()


def _record_on_this_machine(tmp: Path, names: list[str]) -> dict:
    """246c674's digests of these cases here: its tree from git, this file's cases run on its
    ``src``."""
    tree = tmp / "base"
    tree.mkdir()
    try:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", BASE],
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"golden digests recorded on another machine, and no {BASE} here: {exc}")
    (tmp / "base.tar").write_bytes(archive)
    with tarfile.open(tmp / "base.tar") as tar:
        tar.extractall(tree, filter="data")
    script = tree / "tests" / "golden_cases.py"
    script.write_text((Path(__file__).parent / "golden_cases.py").read_text())
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    here = golden_cases.menagerie_source()
    if here is not None:  # the extracted tree is not beside ../shared/menagerie
        env[golden_cases.MENAGERIE_ENV] = str(here)
    out = tmp / "golden.json"
    subprocess.run(
        [sys.executable, str(script), "write", str(out), *names], cwd=tree, env=env, check=True
    )
    recorded = json.loads(out.read_text())
    assert recorded["versions"] == golden_cases.versions()
    return recorded["cases"]


@pytest.fixture(scope="module")
def golden(request, tmp_path_factory) -> dict:
    if SAME_MACHINE:
        return GOLDEN["cases"]
    names = [  # the cases this session compares (the fast tier's, or all)
        item.callspec.params["name"]
        for item in request.session.items
        if item.originalname == "test_digests_equal_the_tree_before_the_engine"
    ]
    return _record_on_this_machine(tmp_path_factory.mktemp("golden"), names)


# the fast tier's cases: the C engine under each kind of controller, and both envs; the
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
def test_digests_equal_the_tree_before_the_engine(request, golden, name):
    menagerie = name.startswith("menagerie/")
    all_cases = request.getfixturevalue("menagerie_cases" if menagerie else "plain_cases")
    if name not in all_cases or name not in golden:
        pytest.skip(f"{name}: its arm is not on this machine")
    want = golden[name]
    got = all_cases[name]()
    diff = golden_cases.differing(want, got)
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
