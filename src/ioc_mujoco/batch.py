"""Many independent closed-loop runs at once: ``simulate_batch``.

Each run is the engine (``run.engine``) on its own MjData; the C engine releases the GIL while a
block runs, so a pool of threads keeps every core stepping physics. Every arm's identifier and
controller run inside the same C period as its physics, which is what vectorization across the
batch would buy in numpy, without the per-step Python overhead of a lockstep batch. Results are
those of single runs, bit for bit (tests/test_kernel.py).

With ``controller=obj``, a batched controller (``control.protocol``: ``batched = True``), the B
arms run in lockstep instead (``run.engine.run_batched``): the engine steps every arm one
period (in C, on a pool of threads), then Python calls the controller once for all of them.
Each result equals ``simulate(scenario, controller=obj)`` bit for bit (tests/test_lockstep.py).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

from . import api
from .api import simulate
from .control.protocol import BatchAdapter, is_batched
from .control.registry import arm_of, instantiate, is_builtin
from .errors import UserError
from .logs.contacts import ContactScanner
from .plants import make_plants
from .run.chain import has_chain
from .run.engine import make_engine, run_batched
from .run.metrics import RunningSummary
from .run.result import Keeper, Result, keep_rule
from .run.rows import RowLayout
from .scenario import with_changes


def simulate_batch(
    scenarios: Iterable,
    threads: int | None = None,
    engine: str = "auto",
    keep_arrays: bool = True,
    on_result: Callable[[int, Result], None] | None = None,
    controller=None,
) -> list[Result]:
    """Run every scenario (name, path, dict or Scenario) in closed loop; results in order.

    ``threads`` defaults to the number of cores. ``keep_arrays=False`` drops each run's arrays
    once its summary is computed (a 20 s run holds about 5 MB of them), for large sweeps.
    ``on_result(i, result)`` is called as each run finishes, in the thread that ran it.
    ``controller``: a batched controller object driving all the arms in lockstep (their
    scenarios must share the joint count and the control period); ``threads`` then sets the
    C side's pool (default: one per 8 arms, up to the number of cores).
    """
    check_threads(threads)
    items = list(scenarios)
    if controller is not None:
        return _lockstep(items, controller, threads, keep_arrays, on_result)
    threads = threads or os.cpu_count() or 1

    def one(i: int) -> Result:
        result = simulate(items[i], engine=engine)
        if not keep_arrays:
            result.drop_arrays()
        if on_result is not None:
            on_result(i, result)
        return result

    if threads == 1:
        return [one(i) for i in range(len(items))]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(one, range(len(items))))


def check_threads(threads) -> None:
    """None (the default pool) or a whole number >= 1; UserError for anything else."""
    if threads is not None and not (
        isinstance(threads, int) and not isinstance(threads, bool) and threads >= 1
    ):
        raise UserError(f"threads: must be a whole number >= 1 (or None), not {threads!r}")


def _lockstep(items: list, controller, threads, keep_arrays, on_result) -> list[Result]:
    if not is_batched(controller):
        raise UserError(
            f"simulate_batch: controller {type(controller).__name__} is not batched "
            "(set batched = True and take (B, n) arrays); run a single one with "
            "simulate(scenario, controller=obj)"
        )
    if not items:
        return []
    ss = [api.resolve(x) for x in items]
    for s in ss:
        if s.plant.kind != "mujoco":
            raise UserError(
                f"simulate_batch: scenario {s.name}: a batched controller runs the "
                "MuJoCo plant only"
            )
        if (s.n_joints, s.control.period) != (ss[0].n_joints, ss[0].control.period):
            raise UserError(
                f"simulate_batch: scenario {s.name} has {s.n_joints} joints at "
                f"{s.control.period:g} s, the first {ss[0].n_joints} at "
                f"{ss[0].control.period:g} s; arms in lockstep must share both"
            )
    plants = make_plants(ss)
    arms = [arm_of(s, p.joint_names, p.torque_limit) for s, p in zip(ss, plants, strict=True)]
    adapter = BatchAdapter(controller, arms)
    adapter.reset()  # its signals' names and sizes: the rows' columns
    layout = RowLayout.of(ss[0].n_joints, adapter.columns(), has_chain(ss))
    width = layout.width + 2 * layout.n
    every = [keep_rule(None if keep_arrays else "none", s.steps + 1, width) for s in ss]
    running = [RunningSummary(s) for s in ss]
    keepers = [Keeper(e) for e in every]
    contacts = [ContactScanner(p.model, p.joint_names) for p in plants]
    observers = [(c, r, k) for c, r, k in zip(contacts, running, keepers, strict=True)]
    engine = make_engine(plants, ss, None, layout, threads=threads)
    records = run_batched(engine, adapter, observers)
    cls = type(controller)
    out, diagnoses = [], []  # the diagnosis depends on the scenario, not on its seed
    for i, (s, plant, rec) in enumerate(zip(ss, plants, records, strict=True)):
        key = with_changes(s, seed=0)
        diagnosis = next((d for k, d in diagnoses if k == key), None)
        if diagnosis is None:
            diagnosis = api.diagnose(s, plant)
            diagnoses.append((key, diagnosis))
        result = api.finish_run(
            s,
            plant,
            rec,
            running[i],
            keepers[i],
            every[i],
            [0] * (2 * s.n_joints),
            diagnosis,
            cls,
            contacts[i],
        )
        if on_result is not None:
            on_result(i, result)
        out.append(result)
    return out


def batched_class(s) -> type | None:
    """The batched user's class a scenario's ``control.kind`` names (None: any other)."""
    from .scenario_files import load_class

    if is_builtin(s.control.kind) or s.plant.kind != "mujoco":
        return None
    cls = load_class(s.control.kind)
    return cls if is_batched(cls) else None


def simulate_many(
    items: list, threads: int | None = None, keep_arrays: bool = False
) -> list[Result | Exception]:
    """Like ``simulate_batch``, each run's failure given back in its place, not raised. Runs
    whose scenarios name the same batched class with the same ``control.params`` (and share the
    joint count and period) run in lockstep under one object of it (sweeps, ``tune``)."""
    check_threads(threads)
    out: list = [None] * len(items)
    groups: dict[tuple, list[tuple[int, object]]] = {}
    single = []
    for i, item in enumerate(items):
        try:
            s = api.resolve(item)
            cls = batched_class(s)
        except Exception as exc:
            out[i] = exc
            continue
        if cls is None:
            single.append((i, s))
            continue
        key = (
            s.control.kind,
            json.dumps(s.control.params, sort_keys=True, default=str),
            s.n_joints,
            s.control.period,
        )
        groups.setdefault(key, []).append((i, s))
    for members in groups.values():
        ss = [s for _, s in members]
        try:
            results = _lockstep(
                ss, instantiate(batched_class(ss[0]), ss[0]), threads, keep_arrays, None
            )
        except Exception as exc:  # the group's object failed: every run of it did
            results = [exc] * len(members)
        for (i, _), r in zip(members, results, strict=True):
            out[i] = r

    def one(pair) -> None:
        i, s = pair
        try:
            out[i] = simulate(s, keep=None if keep_arrays else "none")
        except Exception as exc:
            out[i] = exc

    with ThreadPoolExecutor(max_workers=threads or os.cpu_count() or 1) as pool:
        list(pool.map(one, single))
    return out
