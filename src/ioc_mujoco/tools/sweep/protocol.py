"""A sweep's course: every run is one row of ``DIR/results.csv`` with its overrides and every
summary metric; a failing or diverging run is recorded as such and never stops the sweep. Rows
are appended to ``DIR/partial.jsonl`` as runs finish, so a sweep is resumable: ``--resume``
skips the runs already done (a second sweep into a folder that holds one is refused without
it). At the end results.csv is written in spec order (timings go to ``timings.csv``), so the
same spec gives the same results.csv whatever the executor or the order of completion; last,
``DIR/manifest.json`` records the SHA-256 of every file of the sweep (``logs.digests``)."""

from __future__ import annotations

import csv
import io
import json
import sys
import time
from pathlib import Path

from ...errors import UserError
from ...logs import digests, outdir
from ..inputs import Inputs
from .executors import execute
from .report import META, TIMING, plot_results, write_results
from .runs import check_runs, scenario_of
from .spec import load_spec


def sweep(
    spec_path: str | Path,
    out: str | Path,
    executor: str = "local",
    workers: int | None = None,
    logs: bool = False,
    progress: bool = True,
    overwrite: bool = False,
    resume: bool = False,
) -> Path:
    """Run a sweep; returns DIR/results.csv.

    DIR is locked while the sweep writes it. A DIR that holds a sweep is refused unless
    ``resume`` (the same spec goes on: the runs done are skipped) or ``overwrite`` (the new
    sweep is built beside it and replaces it whole when it ends, ``logs.outdir.claim``).
    """
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise UserError(f"sweep: workers must be a whole number >= 1, not {workers!r}")
    spec, runs = load_spec(spec_path)
    check_runs(spec_path, runs)
    out = Path(out)
    record = Inputs()  # what its rows depend on: a resume with any of it changed is refused
    record.file("spec file", spec_path)
    for run in runs:
        record.scenario(run.scenario, run.overrides, scenario_of(run))
    inputs = [spec_path, *{r.scenario for r in runs}, *{r.model for r in runs}]
    with outdir.claim(
        out, SWEEP_FILES, "a sweep", overwrite, resume, SWEEP_HINT, "sweep", inputs
    ) as c:
        record.check(c.work, out, "sweep", resumed=bool(c.present))
        _sweep(spec_path, spec, runs, c.work, executor, workers, logs, progress)
        digests.write_manifest(c.work)
    return out / "results.csv"


SWEEP_FILES = outdir.FILES["sweep"]
SWEEP_HINT = "--resume goes on with it, --overwrite replaces it"


def _sweep(spec_path, spec, runs, out, executor, workers, logs, progress) -> Path:
    results, partial = out / "results.csv", out / "partial.jsonl"
    done = {r["run_id"]: r for r in _load_partial(partial)}
    finished = _read_done(results)
    for run_id, times in _read_timings(out / "timings.csv").items():  # kept on a resume
        if run_id in finished:
            finished[run_id].update(times)
    done.update({k: v for k, v in finished.items() if k not in done})
    other = set(done) - {r.run_id for r in runs}
    if other:  # rows of another spec would be dropped from results.csv without a word
        raise outdir.OutputError(
            f"{out}: holds a sweep of another spec ({len(other)} of its {len(done)} runs are "
            f"not in {spec_path}); --overwrite replaces it, or choose another folder"
        )
    # stale once the sweep goes on (its folder read and found whole); written again at its end
    digests.drop_manifest(out)
    todo = [r for r in runs if r.run_id not in done]
    logs_dir = str(out / "runs") if logs else None
    start = time.perf_counter()
    tty = sys.stderr.isatty()
    if progress:
        print(
            f"sweep {spec.get('name', Path(spec_path).stem)}: {len(runs)} runs, "
            f"{len(runs) - len(todo)} already done",
            file=sys.stderr,
        )
    with open(partial, "a") as sink:
        for i, row in enumerate(execute(todo, executor, workers, logs_dir), start=1):
            sink.write(json.dumps(row) + "\n")  # appended as it finishes: resumable
            sink.flush()
            done[row["run_id"]] = row
            if progress and (tty or i == len(todo) or i % max(1, len(todo) // 10) == 0):
                rate = i / max(time.perf_counter() - start, 1e-9)
                line = f"  {i}/{len(todo)} runs  ({rate:.1f} runs/s)  last: {row['status']:<8}"
                print(("\r" + line) if tty else line, end="" if tty else "\n", file=sys.stderr)
    if progress and todo and tty:
        print(file=sys.stderr)
    write_results(results, out / "timings.csv", [done[r.run_id] for r in runs])
    partial.unlink(missing_ok=True)  # the journal goes once results.csv holds every row
    try:
        plot_results(results, out / "results.png")
    except Exception as exc:  # a plot is a convenience; the CSV is the result
        print(f"ioc-mujoco: sweep plot skipped: {exc}", file=sys.stderr)
    return results


def _read_done(csv_path: Path) -> dict[str, dict]:
    """The rows of a results.csv a resume goes on from. A torn last row is dropped with a note
    (the file cut back to its last whole row); a file that is not a sweep's results.csv (not
    UTF-8, another header, a row of another width) is refused and left as it is."""
    try:
        data = csv_path.read_bytes()
    except FileNotFoundError:
        return {}

    def refuse(why: str):
        raise outdir.OutputError(
            f"{csv_path}: {why}: not a sweep's results.csv, or a damaged one; it is left as it "
            "is (--overwrite starts anew)"
        )

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        refuse(f"not UTF-8 (byte {exc.start})")
    header = next(csv.reader([text.split("\n", 1)[0]]), [])
    if header[: len(META)] != META:
        refuse("its header is not index, run_id, controller, ...")
    end = len(text) if text.endswith("\n") else text.rfind("\n") + 1
    if end < len(text):  # a row cut by a kill or a full disk: that run is redone
        with open(csv_path, "r+b") as f:
            f.truncate(len(text[:end].encode()))
        print(
            f"ioc-mujoco: note: {csv_path}: dropped its torn last row "
            f"({len(text) - end} characters); that run is redone",
            file=sys.stderr,
        )
    rows = list(csv.reader(io.StringIO(text[:end], newline="")))[1:]
    for k, row in enumerate(rows, start=2):
        if len(row) != len(header):
            refuse(f"row {k} has {len(row)} fields, its header {len(header)}")
    return {r["run_id"]: r for r in (dict(zip(header, row, strict=True)) for row in rows)}


def _read_timings(path: Path) -> dict[str, dict]:
    """timings.csv's wall times by run id (none if it is missing or not one)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}
    if not rows or rows[0] != ["run_id", *TIMING]:
        return {}
    return {
        r[0]: dict(zip(TIMING, r[1:], strict=True)) for r in rows[1:] if len(r) == 1 + len(TIMING)
    }


def _load_partial(path: Path) -> list[dict]:
    """The rows of the sweep's journal (a torn last line dropped, a garbage file refused)."""
    return outdir.complete_records(
        path, "a row of a sweep", lambda r: isinstance(r, dict) and "run_id" in r
    )
