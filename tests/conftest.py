import json
import os
import subprocess
from pathlib import Path

import pytest

# Rerun prints a first-run analytics banner otherwise; tests must not talk to the network.
os.environ.setdefault("RERUN_ANALYTICS", "0")

DATA = os.path.join(os.path.dirname(__file__), "data")
REPO = Path(__file__).resolve().parents[1]
# what installs and tools make in a checkout (the C engine's cache is in ~/.cache)
LEFT_ALONE = (".venv", ".ci-venv", "__pycache__", ".pytest_cache", ".ruff_cache", "node_modules")


def _tree_files() -> set[str] | None:
    """The checkout's changed, untracked and ignored files, one `git status` entry each (those in
    untracked and ignored folders one by one), or None outside a git checkout."""
    git = ["git", "--no-optional-locks", "-C", str(REPO)]
    try:
        top = subprocess.run([*git, "rev-parse", "--show-toplevel"], capture_output=True, text=True)
    except OSError:
        return None
    if top.returncode or Path(top.stdout.strip()).resolve() != REPO:
        return None
    skip = [f":(exclude,glob)**/{name}/**" for name in LEFT_ALONE]
    status = [*git, "status", "--porcelain", "-z", "--ignored", "-uall", "--", ".", *skip]
    done = subprocess.run(status, capture_output=True, text=True)
    return set(done.stdout.split("\0")) - {""} if done.returncode == 0 else None


@pytest.fixture(scope="session", autouse=True)
def no_test_writes_into_the_repository():
    """Tests write under pytest's tmp_path: a file that a session leaves in the checkout (a run
    folder of a command run without --out, a log, a figure) fails the session."""
    before = _tree_files()
    yield
    after = _tree_files() if before is not None else None
    if after is None:
        return
    left = sorted(after - before)
    if left:
        pytest.fail(
            f"the tests left {len(left)} file(s) in {REPO} (write under tmp_path, or run with "
            f"cwd=tmp_path): " + ", ".join(left[:20]),
            pytrace=False,
        )


@pytest.fixture
def data_dir():
    return DATA


def rerun_checks(out) -> None:
    """``rerun mcap check`` and ``rerun rrd verify`` pass on a run folder's two logs."""
    import subprocess
    import sys
    from pathlib import Path

    rerun = str(Path(sys.executable).with_name("rerun"))
    for check in (
        ["mcap", "check", str(Path(out) / "run.mcap")],
        ["rrd", "verify", str(Path(out) / "run.rrd")],
    ):
        done = subprocess.run([rerun, *check], capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr


def rrd_rows(path, entity: str, column: str) -> list[tuple[int, object]]:
    """(step, value) of one component column for every row of an entity in an .rrd, read back
    with RrdReader."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != entity:
            continue
        rb = chunk.to_record_batch()
        if "step" not in rb.schema.names:
            continue
        rows += zip(rb.column("step").to_pylist(), rb.column(column).to_pylist(), strict=True)
    return rows


def grid_config(name: str) -> dict:
    """A configuration of a stability validation grid (tests/data/grid_configs.json): the
    ``--set`` overrides of one run, kept where a test needs that run's behaviour."""
    return json.loads((Path(DATA) / "grid_configs.json").read_text())[name]
