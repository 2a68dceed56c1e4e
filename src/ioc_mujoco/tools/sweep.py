"""``ioc-mujoco sweep SPEC.toml --out DIR``: many runs over scenario fields x controllers x seeds.

A spec names a base scenario, the controllers (each a scenario plus overrides), and a design:
a list of named ``[[case]]`` override sets, a ``[grid]`` (cartesian product of field values), or
a ``[random]`` design (``samples`` draws from uniform ranges, seeded). Every run is one row of
``DIR/results.csv`` with its overrides and every summary metric; a failing or diverging run is
recorded as such and never stops the sweep. Rows are appended to ``DIR/partial.jsonl`` as runs
finish, so a sweep is resumable: ``--resume`` skips the runs already done (a second sweep into
a folder that holds one is refused without it). At the end results.csv is written in spec
order (timings go to ``timings.csv``), so the same spec gives the same results.csv whatever the
executor or the order of completion.

Executors: ``local`` (default) is a pool of processes, one per core; ``dask`` hands the runs to
a Dask distributed cluster (``--executor dask`` starts a local one on loopback,
``--executor dask://HOST:PORT`` uses a running scheduler).
"""

from __future__ import annotations

import csv
import functools
import hashlib
import itertools
import json
import os
import signal
import sys
import threading
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..logs import outdir

META = ["index", "run_id", "controller", "case", "seed", "overrides", "status", "error"]
TIMING = ["wall_time_s", "real_time_factor"]


@dataclass(frozen=True)
class RunSpec:
    index: int
    run_id: str
    controller: str
    case: str
    seed: int
    scenario: str
    overrides: tuple[str, ...]
    duration: float | None
    model: str | None = None  # an MJCF arm: the scenario is derived for it (run --model)


def _fail(path: Path, msg: str):
    raise UserError(f"sweep {path}: {msg}")


def load_spec(path: str | Path) -> tuple[dict, list[RunSpec]]:
    """The spec as data and the list of runs it asks for, in a fixed order."""
    path = Path(path)
    try:
        spec = tomllib.loads(path.read_text())
    except FileNotFoundError:
        _fail(path, "no such file")
    except tomllib.TOMLDecodeError as exc:
        _fail(path, f"not valid TOML: {exc}")
    allowed = {
        "name",
        "description",
        "scenario",
        "model",
        "duration",
        "seeds",
        "controllers",
        "case",
        "grid",
        "random",
    }
    unknown = sorted(set(spec) - allowed)
    if unknown:
        _fail(path, f"{unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")
    _check_fields(path, spec)
    base = spec.get("scenario", "default")
    seeds = spec.get("seeds", [0])
    controllers = spec.get("controllers", {"default": {}})
    designs = [k for k in ("case", "grid", "random") if k in spec]
    if len(designs) > 1:
        _fail(path, f"use one design, not {' and '.join(designs)}")
    cases: list[tuple[str, list[str]]] = [("base", [])]
    if "case" in spec:
        cases = []
        for c in spec["case"]:
            cases.append((str(c["name"]), [str(v) for v in c.get("set", [])]))
    elif "grid" in spec:
        fields = list(spec["grid"])
        values = [spec["grid"][f] for f in fields]
        if not all(isinstance(v, list) and v for v in values):
            _fail(path, "grid: every field needs a non-empty list of values")
        cases = [
            (
                ", ".join(f"{f}={_toml(v)}" for f, v in zip(fields, combo, strict=True)),
                [f"{f}={_toml(v)}" for f, v in zip(fields, combo, strict=True)],
            )
            for combo in itertools.product(*values)
        ]
    elif "random" in spec:
        rnd = dict(spec["random"])
        samples, seed = rnd.pop("samples", 10), rnd.pop("seed", 0)
        rng = np.random.default_rng(seed)
        cases = []
        for k in range(int(samples)):
            sets = [f"{f}={float(rng.uniform(r['low'], r['high'])):.6g}" for f, r in rnd.items()]
            cases.append((f"sample {k}", sets))
    runs = []
    for (cname, ctl), (case, sets), seed in itertools.product(controllers.items(), cases, seeds):
        overrides = tuple([str(v) for v in ctl.get("set", [])] + sets)
        scenario = str(ctl.get("scenario", base))
        model = ctl.get("model", spec.get("model"))
        model = _resolve_model(path, model) if model is not None else None
        key = [cname, case, seed, scenario, overrides, spec.get("duration")]
        key = json.dumps(key + ([model] if model else []))
        run_id = hashlib.sha1(key.encode()).hexdigest()[:12]
        runs.append(
            RunSpec(
                len(runs),
                run_id,
                cname,
                case,
                seed,
                scenario,
                overrides,
                spec.get("duration"),
                model,
            )
        )
    return spec, runs


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_strings(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def _check_fields(path: Path, spec: dict) -> None:
    """Each field of a spec has the type and range it needs (one line naming the first that
    does not), before any run is made of it."""
    for key in ("name", "description", "scenario", "model"):
        if key in spec and not isinstance(spec[key], str):
            _fail(path, f"{key}: must be a string, not {spec[key]!r}")
    if "duration" in spec and not (_is_number(spec["duration"]) and spec["duration"] > 0):
        _fail(path, f"duration: must be a number of seconds > 0, not {spec['duration']!r}")
    seeds = spec.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(_is_int(s) and s >= 0 for s in seeds):
        _fail(path, f"seeds: must be a non-empty list of integers >= 0, not {seeds!r}")
    controllers = spec.get("controllers", {"default": {}})
    if not isinstance(controllers, dict) or not controllers:
        _fail(path, "controllers: must be a table of name = {scenario = ..., set = [...]}")
    for name, ctl in controllers.items():
        where = f"controllers.{name}"
        if not isinstance(ctl, dict):
            _fail(path, f"{where}: must be a table {{scenario = ..., set = [...], model = ...}}")
        extra = sorted(set(ctl) - {"scenario", "set", "model"})
        if extra:
            _fail(path, f"{where}.{extra[0]}: unknown key (allowed: model, scenario, set)")
        for key in ("scenario", "model"):
            if key in ctl and not isinstance(ctl[key], str):
                _fail(path, f"{where}.{key}: must be a string, not {ctl[key]!r}")
        if not _is_strings(ctl.get("set", [])):
            _fail(path, f'{where}.set: must be a list of "PATH=VALUE" strings')
    if "case" in spec:
        if not isinstance(spec["case"], list) or not spec["case"]:
            _fail(path, "case: must be one or more [[case]] tables")
        for i, c in enumerate(spec["case"]):
            if not isinstance(c, dict) or not isinstance(c.get("name"), str):
                _fail(path, f"case[{i}]: needs a name and a set = [...] list")
            extra = sorted(set(c) - {"name", "set"})
            if extra:
                _fail(path, f"case[{i}].{extra[0]}: unknown key (allowed: name, set)")
            if not _is_strings(c.get("set", [])):
                _fail(path, f'case[{i}].set: must be a list of "PATH=VALUE" strings')
    if "grid" in spec:
        grid = spec["grid"]
        if not isinstance(grid, dict) or not grid:
            _fail(path, "grid: must be a table of field = [values]")
        for f, v in grid.items():
            if not isinstance(v, list) or not v:
                _fail(path, f"grid.{f}: needs a non-empty list of values")
    if "random" in spec:
        rnd = spec["random"]
        if not isinstance(rnd, dict):
            _fail(path, "random: must be a table (samples, seed, field = {low, high})")
        samples, seed = rnd.get("samples", 10), rnd.get("seed", 0)
        if not (_is_int(samples) and samples > 0):
            _fail(path, f"random.samples: must be an integer > 0, not {samples!r}")
        if not (_is_int(seed) and seed >= 0):
            _fail(path, f"random.seed: must be an integer >= 0, not {seed!r}")
        for f, r in rnd.items():
            if f in ("samples", "seed"):
                continue
            if not (
                isinstance(r, dict)
                and set(r) == {"low", "high"}
                and _is_number(r["low"])
                and _is_number(r["high"])
                and r["low"] <= r["high"]
            ):
                _fail(path, f"random.{f}: must be {{low = ..., high = ...}}, numbers, low <= high")


def check_runs(path: str | Path, runs: list[RunSpec]) -> None:
    """Every run's scenario resolves and its controller class loads, before any run: a bad
    field is one line naming the controller, the case and the field."""
    from ..control.registry import check_params, is_builtin
    from ..scenario_files import load_class

    for run in runs:
        try:
            s = _resolve(run)
            if not is_builtin(s.control.kind):
                check_params(load_class(s.control.kind), s)
        except UserError as exc:
            _fail(Path(path), f"controllers.{run.controller}, case '{run.case}': {exc}")


def _resolve_model(spec_path: Path, model) -> str:
    """A shipped model name as it is; a path relative to the spec file."""
    from ..resources import shipped_models

    if not isinstance(model, str):
        _fail(spec_path, "model: must be a shipped model name or an MJCF path")
    if model in shipped_models() or Path(model).is_absolute():
        return model
    return str((spec_path.parent / model).resolve())


def _toml(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and not np.isfinite(v):
        return "inf" if v > 0 else "-inf"
    return json.dumps(v)


def run_one(run: RunSpec, logs: str | None = None, observers: tuple = ()) -> dict:
    """One run of a sweep, never raising an Exception: a row of metrics, or the error as a row.

    ``observers`` see the loop's blocks (a tuner prunes a trial by raising a BaseException
    from one, which is not caught here).
    """
    from .. import api

    try:
        s = _resolve(run)
        out = Path(logs) / run.run_id if logs else None
        # the sweep keeps a row of figures, not the run's arrays
        # overwrite: the sweep holds DIR's lock, and a run redone replaces its own torn logs
        result = api.simulate(s, out=out, observers=observers, keep="none", overwrite=True)
    except Exception as exc:  # a failing run is a result, not the end of the sweep
        return row_of(run, exc)
    return row_of(run, result)


def row_of(run: RunSpec, result) -> dict:
    """A sweep's row of a run's Result, or of the Exception it failed with."""
    from ..run.metrics import json_safe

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


def _columns(rows: list[dict]) -> list[str]:
    cols = list(META)
    for row in rows:
        for k in row:
            if k not in cols and k not in TIMING:
                cols.append(k)
    return cols


def _read_done(csv_path: Path) -> dict[str, dict]:
    if not csv_path.exists():
        return {}
    with open(csv_path, newline="") as f:
        return {r["run_id"]: r for r in csv.DictReader(f) if r.get("run_id")}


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
    spec, runs = load_spec(spec_path)
    check_runs(spec_path, runs)
    out = Path(out)
    with outdir.claim(out, SWEEP_FILES, "a sweep", overwrite, resume, flags=SWEEP_HINT):
        return _sweep(spec_path, spec, runs, out, executor, workers, logs, progress)


SWEEP_FILES = ("results.csv", "partial.jsonl", "timings.csv", "results.png", "runs")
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
        for i, row in enumerate(_execute(todo, executor, workers, logs_dir), start=1):
            sink.write(json.dumps(row) + "\n")  # appended as it finishes: resumable
            sink.flush()
            done[row["run_id"]] = row
            if progress and (tty or i == len(todo) or i % max(1, len(todo) // 10) == 0):
                rate = i / max(time.perf_counter() - start, 1e-9)
                line = f"  {i}/{len(todo)} runs  ({rate:.1f} runs/s)  last: {row['status']:<8}"
                print(("\r" + line) if tty else line, end="" if tty else "\n", file=sys.stderr)
    if progress and todo and tty:
        print(file=sys.stderr)
    ordered = [done[r.run_id] for r in runs]
    cols = _columns(ordered)
    with open(outdir.partial(results), "w", newline="") as f:  # renamed once whole
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for row in ordered:
            w.writerow({k: _cell(row.get(k)) for k in cols})
    timings = out / "timings.csv"
    with open(outdir.partial(timings), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run_id", *TIMING])
        for row in ordered:
            w.writerow([row["run_id"], *(row.get(k, "") for k in TIMING)])
    outdir.commit(timings)
    outdir.commit(results)
    partial.unlink(missing_ok=True)  # the journal goes once results.csv holds every row
    try:
        plot_results(results, out / "results.png")
    except Exception as exc:  # a plot is a convenience; the CSV is the result
        print(f"ioc-mujoco: sweep plot skipped: {exc}", file=sys.stderr)
    return results


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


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


def _execute(todo: list[RunSpec], executor: str, workers: int | None, logs: str | None):
    if not todo:
        return
    workers = workers or os.cpu_count() or 1
    if executor == "local":
        if workers == 1:
            for run in todo:
                yield run_one(run, logs)
            return
        # The batched loop where it applies: runs of the compiled loop share one process on a
        # pool of threads (ctypes releases the GIL), as in simulate_batch; the rest (baselines,
        # the Euler plant, runs that keep logs) go to a pool of processes.
        lockstep = [r for r in todo if logs is None and _lockstep(r)]
        if lockstep:  # batched controllers: one object per class and params, arms in lockstep
            from ..batch import simulate_many

            results = simulate_many([_resolve(r) for r in lockstep], workers)
            yield from (row_of(r, res) for r, res in zip(lockstep, results, strict=True))
        batched = [r for r in todo if logs is None and r not in lockstep and _compiled(r)]
        rest = [r for r in todo if r not in batched and r not in lockstep]
        for pool_cls, runs in ((ThreadPoolExecutor, batched), (ProcessPoolExecutor, rest)):
            if not runs:
                continue
            extra = (
                {}
                if pool_cls is ThreadPoolExecutor
                else {"initializer": die_with_parent, "initargs": (os.getpid(),)}
            )
            with pool_cls(max_workers=workers, **extra) as pool:
                futures = [pool.submit(run_one, run, logs) for run in runs]
                for fut in as_completed(futures):
                    yield fut.result()
        return
    if executor == "dask" or executor.startswith("dask://") or executor.startswith("tcp://"):
        yield from _execute_dask(todo, executor, workers, logs)
        return
    raise UserError(f"sweep: --executor must be local, dask or dask://HOST:PORT, not {executor}")


def _resolve(run: RunSpec):
    """The run's scenario (``check_runs``, ``_compiled`` and ``run_one`` need it): resolved
    once per scenario, overrides, duration and model; the seed set on it."""
    from ..scenario import with_changes

    return with_changes(
        _resolve_once(run.scenario, run.overrides, run.duration, run.model), seed=int(run.seed)
    )


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int) -> None:
    """Run in each worker process as it starts: it ends when the sweep's process does, even
    by SIGKILL, which leaves the pool no chance to stop it. On Linux the kernel sends it
    SIGKILL (prctl PR_SET_PDEATHSIG); elsewhere a thread looks at its parent twice a second."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
        except (OSError, AttributeError):
            _watch_parent(parent)
    else:
        _watch_parent(parent)
    if os.getppid() != parent:  # it died before the request was made
        os._exit(1)


def _watch_parent(parent: int) -> None:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="ioc-mujoco-parent-watch", daemon=True).start()


@functools.lru_cache(maxsize=4096)
def _resolve_once(scenario: str, overrides: tuple[str, ...], duration, model):
    from .. import api

    return api.resolve(scenario, duration, None, list(overrides), model)


def _compiled(run: RunSpec) -> bool:
    """Whether the run goes through the compiled loop (and may share a process on threads)."""
    from ..run import kernel

    try:
        s = _resolve(run)
    except Exception:  # a bad run: run_one will record why, in a process of its own
        return False
    from ..control.registry import is_builtin

    return s.plant.kind == "mujoco" and is_builtin(s.control.kind) and kernel.load() is not None


def _lockstep(run: RunSpec) -> bool:
    """Whether the run's controller is a batched user's class (run in lockstep)."""
    from ..batch import batched_class
    from ..run import kernel

    try:
        return kernel.load() is not None and batched_class(_resolve(run)) is not None
    except Exception:  # a bad run: run_one will record why
        return False


def _execute_dask(todo, executor, workers, logs):
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError:
        raise UserError(
            "sweep: --executor dask needs dask distributed (pip install 'ioc-mujoco[dask]')"
        ) from None
    cluster = None
    if executor == "dask":
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        client = Client(executor.replace("dask://", "tcp://"))
    try:
        futures = client.map(run_one, todo, logs=logs, pure=False)
        for fut in dask_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def plot_results(results: Path, png: Path) -> Path:
    """RMS error per joint for each case and controller (log scale); diverged runs marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(results, newline="") as f:
        rows = list(csv.DictReader(f))
    joints = sorted({k for r in rows for k in r if k.startswith("rms_error_rad_")})
    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    size = (max(8, 0.55 * len(cases) * len(ctls)), 3.2 * len(joints))
    fig, axes = plt.subplots(len(joints), 1, figsize=size, squeeze=False)
    width = 0.8 / max(len(ctls), 1)
    for ax, col in zip(axes[:, 0], joints, strict=True):
        for j, ctl in enumerate(ctls):
            ys, xs, bad = [], [], []
            for i, case in enumerate(cases):
                vals = [
                    float(r[col])
                    for r in rows
                    if r["case"] == case
                    and r["controller"] == ctl
                    and r["status"] == "ok"
                    and r[col] not in ("", None)
                ]
                failed = any(
                    r["status"] != "ok"
                    for r in rows
                    if r["case"] == case and r["controller"] == ctl
                )
                xs.append(i + (j - (len(ctls) - 1) / 2) * width)
                ys.append(np.median(vals) if vals else np.nan)
                bad.append(failed)
            ax.bar(xs, ys, width=width, label=ctl)
            for x, failed in zip(xs, bad, strict=True):
                if failed:
                    ax.text(
                        x,
                        ax.get_ylim()[0] if ax.get_yscale() == "log" else 0,
                        "x",
                        ha="center",
                        va="bottom",
                        color="red",
                    )
        ax.set_yscale("log")
        ax.set_ylabel(f"RMS error joint {col.rsplit('_', 1)[1]} (rad)")
        ax.set_xticks(range(len(cases)))
        ax.set_xticklabels(cases, rotation=20, ha="right", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(f"{results.parent.name}: median over seeds; x = a run diverged/failed")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png
