"""The 1 kHz closed loop: measure -> identify -> control -> hold u for n physics substeps.

This is the hot path. It does no I/O and keeps nothing that grows with the duration: the steps
of a block write their rows into one reusable buffer, and between blocks the observers (sinks,
the running summary, a progress bar) are handed a ``Block``: a copy of those rows with the
block's references. Sinks are passive: they read blocks, never the plant or the controller.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..control.protocol import ControllerError
from .inputs import BlockInputs, StepInputs

BLOCK = 1000  # steps between observer calls: 1 s of simulated time at 1 kHz


@dataclass
class Block:
    """Rows of steps lo .. hi-1 (row i is step lo + i; see ``columns``) and their inputs."""

    lo: int
    hi: int
    rows: np.ndarray  # (hi - lo, columns), owned by the block
    inputs: BlockInputs
    contacts: object = None  # the states' contact points (logs.contacts.ContactScanner sets it)

    def arrays(self) -> dict[str, np.ndarray]:
        """The named arrays of a Result for these steps (``result.split_rows``), references and
        (with sensor noise) what the controller measured included."""
        from .result import split_rows

        n = self.inputs.q_ref.shape[1]
        out = split_rows(self.rows, n)
        count = self.hi - self.lo
        out["q_ref"], out["dq_ref"] = self.inputs.q_ref[:count], self.inputs.dq_ref[:count]
        if self.inputs.noise is not None:
            out["q_meas"] = out["q"] + self.inputs.noise[0][:count]
            out["dq_meas"] = out["dq"] + self.inputs.noise[1][:count]
        return out

    @property
    def steps(self) -> np.ndarray:
        return np.arange(self.lo, self.hi)


Observer = Callable[[Block], None]


@dataclass
class Record:
    steps_done: int  # rows written: completed control periods plus the final (or last) state
    columns: list[str]
    diverged_at: int | None  # step whose state broke the bound, its row is the last one
    interrupted: bool
    wall_time_s: float


class StopFlag:
    """Set by a signal handler to end a run at the next step, keeping what was computed.

    A flag rather than an exception: an exception raised inside a signal handler can land in
    the middle of a sink's write; the flag is looked at only between steps.
    """

    __slots__ = ("set",)

    def __init__(self) -> None:
        self.set = False


def columns(n: int) -> list[str]:
    """Names of a row's columns: q, dq, the controller's diagnostics, u."""
    from ..control.neural import column_names

    return (
        [f"q[{i}]" for i in range(n)]
        + [f"dq[{i}]" for i in range(n)]
        + column_names(n)
        + [f"u[{i}]" for i in range(n)]
    )


def block_ranges(steps: int, block: int, events=()):
    """(lo, hi) of each block of a run of ``steps`` periods (steps + 1 rows), split at events."""
    cuts = sorted({k for k, _ in events if 0 < k <= steps})
    lo = 0
    while lo < steps + 1:
        hi = min(lo + block, steps + 1, *(k for k in cuts if k > lo))
        yield lo, hi
        lo = hi


def run(
    plant,
    controller,
    inputs: StepInputs,
    steps: int,
    max_speed: float,
    observers: tuple[Observer, ...] = (),
    block: int = BLOCK,
    stop: StopFlag | None = None,
    events: tuple = (),
) -> Record:
    """Run ``steps`` control periods; row k holds the state at step k and what was done in it.

    ``inputs`` gives each block's references, the sensor noise added to what the controller
    measures (the rows keep the true state) and the external disturbance torque. ``events``
    ((step, event) pairs) change the running plant (``plant.apply_event``) before that step.

    Row layout: q (n), dq (n), the controller's diagnostics, u (n). Row ``steps`` is the final
    state, with no control (NaN). A state whose speed leaves [-max_speed, max_speed] or is not
    finite ends the run at that step: its row is written (with NaN controls) and kept.
    """
    n = len(plant.joint_names)
    plant.reset()
    controller.reset()
    inputs.restart()
    # A user's controller (control.protocol.Adapter) may log signals: columns after u.
    extra = list(getattr(controller, "extra_columns", ()))
    cols = columns(n) + extra
    buf = np.full((block, len(cols)), math.nan)
    nan_u = [math.nan] * n
    nan_extra = [math.nan] * len(extra)
    inf = math.inf
    pending = dict(events)
    diverged_at = None
    flag = stop if stop is not None else StopFlag()

    def run_block(feed: BlockInputs, progress: Progress) -> bool:
        nonlocal diverged_at
        lo, hi = feed.lo, feed.hi
        rq, rdq, rddq = feed.q_ref.tolist(), feed.dq_ref.tolist(), feed.ddq_ref.tolist()
        nq, ndq = (feed.noise[0].tolist(), feed.noise[1].tolist()) if feed.noise else (0, 0)
        dist = feed.disturbance.tolist() if feed.disturbance is not None else None
        done = progress.done
        try:
            for k in range(lo, hi):
                if flag.set:  # a stop request is honoured between steps (drive says so)
                    return False
                i = k - lo
                if k in pending:
                    plant.apply_event(pending.pop(k))
                q, dq = plant.state()
                row = q + dq
                bad = any(not abs(v) <= max_speed for v in dq) or any(not abs(v) < inf for v in q)
                if feed.noise is not None:  # the controller measures; the row keeps the truth
                    q = [a + b for a, b in zip(q, nq[i], strict=True)]
                    dq = [a + b for a, b in zip(dq, ndq[i], strict=True)]
                if bad or k == steps:
                    controller.observe(q, dq, row)
                    buf[i] = row + nan_u + nan_extra
                    done = k + 1
                    diverged_at = k if bad else None
                    return True
                u = controller.step(q, dq, (rq[i], rdq[i], rddq[i]), (rq[i + 1], rdq[i + 1]), row)
                buf[i] = row + u + controller.extra if extra else row + u
                done = k + 1
                if any(not abs(v) < inf for v in u):
                    diverged_at = k
                    return True
                if dist is not None:
                    plant.external_torque(dist[i])
                plant.step(u)
            return False
        finally:
            progress.done = done  # also when a step is interrupted or a controller fails

    done, interrupted, wall = drive(inputs, steps, block, events, flag, observers, buf, run_block)
    return Record(done, cols, diverged_at, interrupted, wall)


class Progress:
    """Rows written so far by a block runner (read when the block ends or is cut short)."""

    __slots__ = ("done",)

    def __init__(self) -> None:
        self.done = 0


def drive(
    inputs: StepInputs,
    steps: int,
    block: int,
    events,
    stop: StopFlag | None,
    observers,
    buf: np.ndarray,
    run_block,
) -> tuple[int, bool, float]:
    """The blocks of a run in order, shared by both engines: ``run_block(feed, progress)`` runs
    one block's steps into ``buf`` (True: the run ended), then its rows are handed over.

    A stop flag ends the run between blocks, or inside one where ``run_block`` looks at it
    (the Python loop does, at every step: it returns False early); Ctrl-C or a failing user's
    controller inside a block hands over the rows written so far. Returns (rows written,
    interrupted, seconds).
    """
    progress = Progress()
    flag = stop if stop is not None else StopFlag()
    interrupted, ended, feed = False, False, None
    start = time.perf_counter()
    try:
        for lo, hi in block_ranges(steps, block, events):
            if flag.set:
                break
            feed = inputs.block(lo, hi)
            ended = run_block(feed, progress)
            hand_over(observers, buf, feed, progress.done)
            feed = None
            if ended:
                break
        interrupted = flag.set and not ended
    except KeyboardInterrupt:
        interrupted = True
    except ControllerError:  # the user's controller failed: the rows up to it are kept
        if feed is not None:
            hand_over(observers, buf, feed, progress.done)
        raise
    wall = time.perf_counter() - start
    if feed is not None:  # interrupted inside a block: hand over its rows written so far
        hand_over(observers, buf, feed, progress.done)
    return progress.done, interrupted, wall


def hand_over(observers, buf: np.ndarray, feed: BlockInputs, done: int) -> None:
    """Give the rows of ``feed``'s block written so far (up to step ``done``) to every observer.

    The rows are copied: the buffer is reused for the next block while writer threads may still
    be reading this one.
    """
    hi = min(feed.hi, done)
    if hi > feed.lo and observers:
        blk = Block(feed.lo, hi, buf[: hi - feed.lo].copy(), feed)
        for obs in observers:
            obs(blk)
