"""Where a tune's runs go: a batch of override lists on one base scenario, on every core."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ... import api
from ...errors import UserError


def _summary(base, overrides: list[str]) -> dict:
    try:
        r = api.simulate(api.resolve(base, overrides=overrides), out=None, keep="none")
        return r.summary
    except Exception as exc:  # a trial's invalid combination is a bad score, not a crash
        return {"error": str(exc).splitlines()[0]}


def _many(base, overrides: list[list[str]], threads: int) -> list[dict]:
    """Summaries of a batch on threads in this process; runs of one batched user's class run in
    lockstep under one object of it (``batch.simulate_many``)."""
    from ...batch import simulate_many

    out: list = [None] * len(overrides)
    items = []
    for i, ov in enumerate(overrides):
        try:
            items.append((i, api.resolve(base, overrides=ov)))
        except Exception as exc:  # a trial's invalid combination is a bad score, not a crash
            out[i] = {"error": str(exc).splitlines()[0]}
    results = simulate_many([sc for _, sc in items], threads)
    for (i, _), r in zip(items, results, strict=True):
        failed = isinstance(r, Exception)
        out[i] = {"error": (str(r).splitlines() or [type(r).__name__])[0]} if failed else r.summary
    return out


def _batched(base, overrides: list[list[str]]) -> bool:
    """Whether the batch's controller is a batched user's class (then lockstep beats processes)."""
    from ...batch import batched_class

    try:
        return (
            bool(overrides) and batched_class(api.resolve(base, overrides=overrides[0])) is not None
        )
    except Exception:
        return False


def _portable(data: dict) -> dict:
    """A scenario's data for a worker in another directory: a relative MJCF path made
    absolute (a worker on another machine needs the file at the same path)."""
    model = data.get("plant", {}).get("model")
    if model and Path(model).is_file() and not Path(model).is_absolute():
        data = {**data, "plant": {**data["plant"], "model": str(Path(model).resolve())}}
    return data


def _summaries(base, overrides: list[list[str]]) -> list[dict]:
    """One process's share of a batch (runs in a worker process: base is plain data)."""
    return [_summary(base, ov) for ov in overrides]


class Evaluator:
    """Runs a batch of override lists on one base scenario, on every core: threads for the
    C engine (it releases the GIL), processes for a user's Python class, or a Dask cluster
    (``sweep.executors.DaskCluster``, the path sweeps take): each batch's summaries come back
    in the order of its override lists."""

    def __init__(self, executor: str = "local", workers: int | None = None, what: str = "tune"):
        if workers is not None and not (isinstance(workers, int) and workers >= 1):
            raise UserError(f"workers must be a whole number >= 1, not {workers!r}")
        self.executor, self.workers, self.what = executor, workers or os.cpu_count() or 1, what
        self._client = self._procs = None
        if executor not in ("local", "dask") and not executor.startswith(("dask://", "tcp://")):
            raise UserError(
                f"{what}: --executor must be local, dask or dask://HOST:PORT, not {executor}"
            )

    def __call__(self, base, overrides: list[list[str]], python: bool = False) -> list[dict]:
        if self.executor != "local":
            return self._dask(base, overrides)
        if not python or self.workers == 1 or _batched(base, overrides):
            return _many(base, overrides, self.workers)
        if self._procs is None:
            self._procs = ProcessPoolExecutor(max_workers=self.workers)
        chunks = [overrides[i :: self.workers] for i in range(self.workers)]
        data = base.to_dict()
        parts = list(self._procs.map(_summaries, [data] * len(chunks), chunks))
        out = [None] * len(overrides)
        for i, part in enumerate(parts):
            out[i :: self.workers] = part
        return out

    def _dask(self, base, overrides):
        if self._client is None:
            from ..sweep.executors import DaskCluster

            self._client = DaskCluster(self.executor, self.workers, self.what)
        data = _portable(base.to_dict())
        # in the order of the trials, whichever worker ran each and whenever it ended
        return self._client.map(_summary, [(data, ov) for ov in overrides])

    def close(self) -> None:
        if self._procs is not None:
            self._procs.shutdown()
        if self._client is not None:
            self._client.close()
        self._client = self._procs = None
