"""Where a sweep's runs go. ``local`` (default): threads for the runs of the C engine, a pool
of processes, one per core, for the rest; ``dask`` hands the runs to a Dask distributed cluster
(``--executor dask`` starts a local one on loopback, ``--executor dask://HOST:PORT`` uses a
running scheduler)."""

from __future__ import annotations

import logging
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
    cluster = DaskCluster(executor, workers, "sweep")
    try:
        yield from cluster.completed(run_one, [(run, logs) for run in todo])
    finally:
        cluster.close()


RESUBMITS = 3  # times a task whose workers all died under it is handed out again


class ClusterLost(UserError):
    """The Dask scheduler went away mid-run: what is done is kept, ``--resume`` goes on."""


class DaskCluster:
    """A Dask distributed cluster the runs go to: ``dask`` starts a ``LocalCluster`` of
    ``workers`` processes on loopback, ``dask://HOST:PORT`` (or ``tcp://HOST:PORT``) joins a
    running scheduler. ``sweep``, ``tune`` and ``study`` hand their runs out through it.

    A worker that dies takes no result with it: the scheduler hands its tasks to the others,
    and a task that killed every worker it ran on (Dask's ``KilledWorker``) is submitted
    again, up to RESUBMITS times. A scheduler that goes away ends the command with one line
    (ClusterLost, exit 2) instead of Dask's reconnection attempts and tracebacks."""

    def __init__(self, executor: str, workers: int | None, what: str = "sweep"):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UserError(
                f"{what}: --executor dask needs dask distributed (pip install 'ioc-mujoco[dask]')"
            ) from None
        self.what, self.cluster, self.gone = what, None, False
        if executor == "dask":
            self.address = "a local cluster"
            self.cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            )
            self.client = Client(self.cluster)
            return
        self.address = "tcp://" + executor.removeprefix("dask://").removeprefix("tcp://")
        try:
            self.client = Client(self.address)
        except (OSError, TimeoutError) as exc:
            raise UserError(
                f"{what}: no Dask scheduler answers at {self.address} ({_first_line(exc)})"
            ) from None
        if not self.client.scheduler_info(n_workers=-1).get("workers"):
            # the tasks wait for a worker to join; say why nothing moves
            print(
                f"{what}: note: no Dask worker at {self.address} yet; the runs wait for one "
                f"(dask worker {self.address})",
                file=sys.stderr,
            )

    def map(self, fn, items: list[tuple]) -> list:
        """``fn(*item)`` of every item, in the order of ``items`` whatever order they end in."""
        out: list = [None] * len(items)
        for i, result in self._results(fn, items):
            out[i] = result
        return out

    def completed(self, fn, items: list[tuple]):
        """``fn(*item)`` of every item, as each ends."""
        for _, result in self._results(fn, items):
            yield result

    def _results(self, fn, items: list[tuple]):
        from distributed import as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        # pure=False: every run is a task of its own, even two with the same arguments
        index = {}
        for i, item in enumerate(items):
            index[self._submit(fn, item)] = i
        attempts = dict.fromkeys(range(len(items)), 0)
        pending = as_completed(list(index))
        for fut in pending:
            i = index.pop(fut)
            try:
                result = fut.result()
            except KilledWorker:
                attempts[i] += 1
                if attempts[i] > RESUBMITS:
                    raise
                again = self._submit(fn, items[i])
                index[again] = i
                pending.add(again)
                continue
            except FutureCancelledError as exc:
                if exc.reason == "scheduler-connection-lost":
                    raise self._lost() from None
                raise
            except OSError as exc:  # the connection failed while the result came back
                raise self._lost() from exc
            yield i, result

    def _submit(self, fn, item: tuple):
        try:
            return self.client.submit(fn, *item, pure=False)
        except (OSError, RuntimeError) as exc:  # a client that lost its scheduler refuses
            raise self._lost() from exc

    def _lost(self) -> ClusterLost:
        self.gone = True
        return ClusterLost(
            f"{self.what}: lost the Dask scheduler at {self.address}; what was finished is kept: "
            "start a scheduler and workers again and rerun the command with --resume"
        )

    def close(self) -> None:
        """Leave the cluster (and stop the local one); quietly if the scheduler is gone."""
        if self.gone:
            # Dask's client goes on trying to reconnect on its own thread, and logs the
            # cancelled attempt's traceback as it closes: the command's one line says it all
            for name in list(logging.root.manager.loggerDict):
                if name == "distributed" or name.startswith("distributed."):
                    logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        try:
            self.client.close(timeout=5)
        except Exception:  # a client whose scheduler went away may not close cleanly
            if not self.gone:
                raise
        if self.cluster is not None:
            self.cluster.close()


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]
