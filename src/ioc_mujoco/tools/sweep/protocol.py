"""A sweep's course: every run is one row of ``DIR/results.csv`` with its overrides and every
summary metric; a failing or diverging run is recorded as such and never stops the sweep. Rows
are appended to ``DIR/partial.jsonl`` as runs finish, so a sweep is resumable: ``--resume``
skips the runs already done (a second sweep into a folder that holds one is refused without
it). At the end results.csv is written in spec order (timings go to ``timings.csv``), so the
same spec gives the same results.csv whatever the executor or the order of completion."""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

from ...errors import UserError
from ...logs import outdir
from .executors import execute
from .report import plot_results, write_results
from .runs import check_runs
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
    ``resume`` (the same spec goes on: the runs done are skipped) or ``overwrite`` (its old
    files are removed first).
    """
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise UserError(f"sweep: workers must be a whole number >= 1, not {workers!r}")
    spec, runs = load_spec(spec_path)
    check_runs(spec_path, runs)
    out = Path(out)
    inputs = [spec_path, *{r.scenario for r in runs}, *{r.model for r in runs}]
    with outdir.claim(out, SWEEP_FILES, "a sweep", overwrite, resume, SWEEP_HINT, "sweep", inputs):
        return _sweep(spec_path, spec, runs, out, executor, workers, logs, progress)


SWEEP_FILES = outdir.FILES["sweep"]
SWEEP_HINT = "--resume goes on with it, --overwrite replaces it"


def _sweep(spec_path, spec, runs, out, executor, workers, logs, progress) -> Path:
    results, partial = out / "results.csv", out / "partial.jsonl"
    done = {r["run_id"]: r for r in _load_partial(partial)}
    done.update({k: v for k, v in _read_done(results).items() if k not in done})
    other = set(done) - {r.run_id for r in runs}
    if other:  # rows of another spec would be dropped from results.csv without a word
        raise outdir.OutputError(
            f"{out}: holds a sweep of another spec ({len(other)} of its {len(done)} runs are "
            f"not in {spec_path}); --overwrite replaces it, or choose another folder"
        )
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
    if not csv_path.exists():
        return {}
    with open(csv_path, newline="") as f:
        return {r["run_id"]: r for r in csv.DictReader(f) if r.get("run_id")}


def _load_partial(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line torn by a kill: that run is redone
            continue
    return rows
