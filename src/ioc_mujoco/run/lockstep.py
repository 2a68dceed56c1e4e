"""B arms in lockstep under one batched controller: ``simulate_batch(scenarios, controller=obj)``.

Each control period the C side (``kernel.arms``) reads every arm's state, Python calls the
controller once with (B, n) arrays, and the C side holds the torques over the period on every
arm, on a pool of threads. Each arm has its own plant, inputs, blocks and observers, exactly as
in ``loop.run``, so its Record and rows equal its single run's (``simulate(s, controller=obj)``)
bit for bit. An arm that ends (its last step, or divergence) stops; the others go on.
"""

from __future__ import annotations

import time

import numpy as np

from ..control.protocol import BatchAdapter, ControllerError
from .kernel.arms import DIVERGED, ENDED, NEEDS_BLOCK, Arms
from .loop import Record, StopFlag, hand_over


def run(
    plants: list,
    scenarios: list,
    controller: BatchAdapter,
    observers: list[tuple],
    threads: int | None = None,
    stop: StopFlag | None = None,
) -> list[Record]:
    """Run every arm to its end; ``observers[b]`` are arm b's (``loop.Observer``)."""
    controller.reset()
    arms = Arms(plants, scenarios, n_extra=len(controller.extra_columns), threads=threads)
    B = arms.B
    cols = arms.columns[: len(arms.columns) - arms.n_extra] + controller.extra_columns
    period = scenarios[0].control.period
    flag = stop if stop is not None else StopFlag()
    finished = np.zeros(B, bool)
    interrupted = False

    def hand(b: int) -> None:
        hand_over(observers[b], arms.buf[b], arms.feed[b], arms.rows_done(b))

    def settle() -> None:
        """Hand over the rows of arms that ended or used up their block; start next blocks."""
        for b in np.flatnonzero((arms.status != 0) & ~finished):
            hand(b)
            while arms.status[b] == NEEDS_BLOCK:
                arms.next_block(b)
                if not arms.observe(b, b + 1):  # its block's first step, observed
                    break
                hand(b)  # it ended there
            if arms.status[b] != 0:
                finished[b] = True
                if not np.isfinite(arms.obs[b]).all():  # a diverged arm: its torques are
                    arms.obs[b, : 2 * arms.n] = arms.obs[b, 2 * arms.n :]  # ignored anyway

    start = time.perf_counter()
    try:
        for b in range(B):
            arms.restart(b)
        k = 0
        if arms.observe():
            settle()
        while not finished.all():
            if flag.set:
                interrupted = True
                break
            controller(k, k * period, arms.obs, arms.u, arms.extra)
            if arms.step():  # and the next step observed
                settle()
            k += 1
    except KeyboardInterrupt:
        interrupted = True
    except ControllerError:  # the rows up to the failing call are kept
        for b in np.flatnonzero(~finished):
            hand(b)
        arms.close()
        raise
    finally:
        arms.close()
    wall = time.perf_counter() - start
    if interrupted:
        for b in np.flatnonzero(~finished):
            hand(b)
    return [
        Record(
            arms.rows_done(b),
            cols,
            int(arms.k[b]) if arms.status[b] == DIVERGED else None,
            interrupted and arms.status[b] not in (ENDED, DIVERGED),
            wall,
        )
        for b in range(B)
    ]
