"""Where a sweep's runs go. ``local`` (default): threads for the runs of the C engine, a pool
of processes, one per core, for the rest; ``dask`` hands the runs to a Dask distributed cluster
(``--executor dask`` starts a local one on loopback, ``--executor dask://HOST:PORT`` uses a
running scheduler)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed

from ...errors import UserError
from .runs import row_of, run_one, scenario_of
from .spec import RunSpec


def execute(todo: list[RunSpec], executor: str, workers: int | None, logs: str | None):
    if not todo:
        return
    workers = workers or os.cpu_count() or 1
    if executor == "local":
        if workers == 1:
            for run in todo:
                yield run_one(run, logs)
            return
        # Runs of the C engine share one process on a pool of threads (ctypes releases the
        # GIL), as in simulate_batch; the rest (a user's Python class, the Euler plant, runs
        # that keep logs) go to a pool of processes.
        lockstep = [r for r in todo if logs is None and _lockstep(r)]
        if lockstep:  # batched controllers: one object per class and params, arms in lockstep
            from ...batch import simulate_many

            results = simulate_many([scenario_of(r) for r in lockstep], workers)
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


def _compiled(run: RunSpec) -> bool:
    """Whether the run goes through the C engine (and may share a process on threads)."""
    from ...run import kernel

    try:
        s = scenario_of(run)
    except Exception:  # a bad run: run_one will record why, in a process of its own
        return False
    from ...control.registry import is_builtin

    return s.plant.kind == "mujoco" and is_builtin(s.control.kind) and kernel.load() is not None


def _lockstep(run: RunSpec) -> bool:
    """Whether the run's controller is a batched user's class (run in lockstep)."""
    from ...batch import batched_class
    from ...run import kernel

    try:
        return kernel.load() is not None and batched_class(scenario_of(run)) is not None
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
