"""Many independent closed-loop runs at once: ``simulate_batch``.

Each run is the compiled loop (``kernel``) on its own MjData; ctypes releases the GIL while a
block runs, so a pool of threads keeps every core stepping physics. Every arm's identifier and
controller run inside the same C loop as its physics, which is what vectorization across the
batch would buy in numpy, without the per-step Python overhead of a lockstep batch. Results are
those of single runs, bit for bit (tests/test_kernel.py).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

from .api import simulate
from .run.result import Result


def simulate_batch(
    scenarios: Iterable,
    threads: int | None = None,
    engine: str = "auto",
    keep_arrays: bool = True,
    on_result: Callable[[int, Result], None] | None = None,
) -> list[Result]:
    """Run every scenario (name, path, dict or Scenario) in closed loop; results in order.

    ``threads`` defaults to the number of cores. ``keep_arrays=False`` drops each run's arrays
    once its summary is computed (a 20 s run holds about 5 MB of them), for large sweeps.
    ``on_result(i, result)`` is called as each run finishes, in the thread that ran it.
    """
    items = list(scenarios)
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
