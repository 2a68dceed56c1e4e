"""One run of a sweep: its scenario, and the row of results.csv it gives."""

from __future__ import annotations

import functools
from pathlib import Path

from ...errors import UserError
from .spec import RunSpec, fail


def check_runs(path: str | Path, runs: list[RunSpec]) -> None:
    """Every run's scenario resolves and its controller class loads, before any run: a bad
    field is one line naming the controller, the case and the field."""
    from ...control.registry import check_params, is_builtin
    from ...scenario_files import load_class

    for run in runs:
        try:
            s = scenario_of(run)
            if not is_builtin(s.control.kind):
                check_params(load_class(s.control.kind), s)
        except UserError as exc:
            fail(Path(path), f"controllers.{run.controller}, case '{run.case}': {exc}")


def run_one(run: RunSpec, logs: str | None = None, observers: tuple = ()) -> dict:
    """One run of a sweep, never raising an Exception: a row of metrics, or the error as a row.

    ``observers`` see the loop's blocks (a tuner prunes a trial by raising a BaseException
    from one, which is not caught here).
    """
    from ... import api

    try:
        s = scenario_of(run)
        out = Path(logs) / run.run_id if logs else None
        # the sweep keeps a row of figures, not the run's arrays
        # overwrite: the sweep holds DIR's lock, and a run redone replaces its own torn logs
        result = api.simulate(s, out=out, observers=observers, keep="none", overwrite=True)
    except Exception as exc:  # a failing run is a result, not the end of the sweep
        return row_of(run, exc)
    return row_of(run, result)


def row_of(run: RunSpec, result) -> dict:
    """A sweep's row of a run's Result, or of the Exception it failed with."""
    from ...run.metrics import json_safe

    row = {
        "index": run.index,
        "run_id": run.run_id,
        "controller": run.controller,
        "case": run.case,
        "seed": run.seed,
        "overrides": "; ".join(run.overrides),
    }
    try:
        if isinstance(result, Exception):
            raise result
        summ = json_safe(result.summary)
        holds = summ["stability_condition_holds"]
        row["predicted_stable"] = None if None in holds else all(holds)
        row["status"] = "diverged" if summ["diverged"] else "ok"
        row["error"] = ""
        for key, value in summ.items():
            if key in (
                "scenario",
                "plant",
                "controller",
                "joint_names",
                "seed",
                "rms_error_window_s",
                "contacts",
            ) or isinstance(value, dict):
                continue  # per-pair contacts and name tables: summary.json, not a CSV row
            if isinstance(value, list):
                for i, v in enumerate(value):
                    row[f"{key}_{i + 1}"] = v
            else:
                row[key] = value
    except Exception as exc:  # a failing run is a result, not the end of the sweep
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
    return row


def scenario_of(run: RunSpec):
    """The run's scenario (``check_runs``, ``_compiled`` and ``run_one`` need it): resolved
    once per scenario, overrides, duration and model; the seed set on it."""
    from ...scenario import with_changes

    return with_changes(
        _resolve_once(run.scenario, run.overrides, run.duration, run.model), seed=int(run.seed)
    )


@functools.lru_cache(maxsize=4096)
def _resolve_once(scenario: str, overrides: tuple[str, ...], duration, model):
    from ... import api

    return api.resolve(scenario, duration, None, list(overrides), model)
