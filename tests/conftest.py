import os

import pytest

# Rerun prints a first-run analytics banner otherwise; tests must not talk to the network.
os.environ.setdefault("RERUN_ANALYTICS", "0")

DATA = os.path.join(os.path.dirname(__file__), "data")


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
