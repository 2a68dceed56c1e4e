"""What both engines keep of B arms (``run.engine`` and ``run.kernel.engine`` share it), and
the blocks their rows are handed over in.

Each arm has its plant, its step k and status, its block of inputs (references, noise,
disturbance: ``run.inputs``) and of rows (``run.rows``), and the (B, .) arrays a caller reads
and writes between periods: ``obs`` (measured q, dq, then q_ref, dq_ref), ``state`` (the true
q, dq), ``u`` (the caller's torques) and ``extra`` (its signals).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .chain import chain_states
from .inputs import BlockInputs, StepInputs
from .rows import RowLayout

BLOCK = 1000  # steps between observer calls: 1 s of simulated time at 1 kHz
RUNNING, ENDED, DIVERGED, NEEDS_BLOCK = 0, 1, 2, 3  # an arm's status (kernel/engine.h)
INF = math.inf


@dataclass
class Block:
    """Rows of steps lo .. hi-1 (row i is step lo + i; ``layout`` names the columns) and their
    inputs."""

    lo: int
    hi: int
    rows: np.ndarray  # (hi - lo, layout.width), owned by the block
    inputs: BlockInputs
    layout: RowLayout
    contacts: object = None  # the states' contact points (logs.contacts.ContactScanner sets it)

    def arrays(self) -> dict[str, np.ndarray]:
        """The named arrays of a Result for these steps (``layout.arrays``), references and
        what the controller measured (the chain's columns, or the state with its sensor
        noise) included."""
        out = self.layout.arrays(self.rows)
        count = self.hi - self.lo
        out["q_ref"], out["dq_ref"] = self.inputs.q_ref[:count], self.inputs.dq_ref[:count]
        if self.inputs.noise is not None and "q_meas" not in out:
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
    layout: RowLayout
    diverged_at: int | None  # step whose state broke the bound, its row is the last one
    interrupted: bool
    wall_time_s: float

    @property
    def columns(self) -> list[str]:
        return self.layout.names


class StopFlag:
    """Set by a signal handler to end a run at the next step, keeping what was computed.

    A flag rather than an exception: an exception raised inside a signal handler can land in
    the middle of a sink's write; the flag is looked at only between steps.
    """

    __slots__ = ("set",)

    def __init__(self) -> None:
        self.set = False


def block_ranges(steps: int, block: int, events=()):
    """(lo, hi) of each block of a run of ``steps`` periods (steps + 1 rows), split at events."""
    cuts = sorted({k for k, _ in events if 0 < k <= steps})
    lo = 0
    while lo < steps + 1:
        hi = min(lo + block, steps + 1, *(k for k in cuts if k > lo))
        yield lo, hi
        lo = hi


def hand_over(observers, buf: np.ndarray, feed: BlockInputs, done: int, layout) -> None:
    """Give the rows of ``feed``'s block written so far (up to step ``done``) to every observer.

    The rows are copied: the buffer is reused for the next block while writer threads may still
    be reading this one.
    """
    hi = min(feed.hi, done)
    if hi > feed.lo and observers:
        blk = Block(feed.lo, hi, buf[: hi - feed.lo].copy(), feed, layout)
        for obs in observers:
            obs(blk)


class Arms:
    """B arms (same joint count and control period) and what both engines keep of them.

    ``controllers``: one per arm, run inside the engine, or None: every arm's torques come
    from the caller through ``u`` (and its signals through ``extra``). ``layout`` names the
    rows' columns (``run.rows.RowLayout``); the controller's own group is what it declares.
    """

    def __init__(
        self,
        plants: list,
        scenarios: list,
        controllers: list | None,
        layout: RowLayout,
        block: int = BLOCK,
    ):
        B, n = len(plants), len(plants[0].joint_names)
        self.plants, self.scenarios, self.controllers = plants, scenarios, controllers
        self.B, self.n, self.block, self.layout = B, n, block, layout
        group = layout.controller
        self.n_ctrl = len(group.names) if group is not None else 0
        self.k = np.zeros(B, np.int64)
        self.status = np.full(B, ENDED, np.int64)
        self.obs = np.zeros((B, 4 * n))  # measured q, dq; q_ref, dq_ref at each arm's step
        self.state = np.zeros((B, 2 * n))  # the true q, dq there
        self.u = np.zeros((B, n))  # the caller's torques
        self.extra = np.zeros((B, max(self.n_ctrl, 1)))  # the caller's signals
        self.buf = [np.full((block, layout.width), math.nan) for _ in range(B)]
        self.inputs = [StepInputs(s) for s in scenarios]
        self.chains = chain_states(plants, scenarios, layout)  # None each: no chain columns
        self.feed: list = [None] * B
        self._blocks: list = [None] * B
        self._events: list[dict] = [{} for _ in range(B)]

    # ------------------------------------------------------------------ one arm

    def restart(self, b: int, scenario=None) -> None:
        """Arm b back to step 0 (with ``scenario``: its new seed, same plant), its controller
        reset, its first block set; then ``sense(b, b + 1)`` observes its start."""
        if scenario is not None:
            self.scenarios[b] = scenario
            self.inputs[b] = StepInputs(scenario)
        s = self.scenarios[b]
        self.plants[b].reset()
        if self.controllers is not None:
            self.controllers[b].reset()
            self._bind_controller(b)
        self.inputs[b].restart()
        if self.chains[b] is not None:
            self.chains[b].reset()
            self._bind_chain(b)
        self._events[b] = dict(s.event_steps())
        self._blocks[b] = block_ranges(s.steps, self.block, tuple(s.event_steps()))
        self.k[b] = 0
        self.next_block(b)

    def next_block(self, b: int) -> None:
        """Arm b's next block of inputs (its step is the block's first); events apply before
        their step runs."""
        lo, hi = next(self._blocks[b])
        if lo in self._events[b]:
            self.plants[b].apply_event(self._events[b].pop(lo))
        self.feed[b] = feed = self.inputs[b].block(lo, hi)
        self._bind_block(b, feed)
        self.status[b] = RUNNING

    def rows_done(self, b: int) -> int:
        """Rows written by arm b (steps 0 .. k, its current step included once it ended)."""
        return int(self.k[b]) + (1 if self.status[b] in (ENDED, DIVERGED) else 0)

    def record(self, b: int, interrupted: bool, wall: float) -> Record:
        diverged = int(self.k[b]) if self.status[b] == DIVERGED else None
        ended = self.status[b] in (ENDED, DIVERGED)
        return Record(self.rows_done(b), self.layout, diverged, interrupted and not ended, wall)

    # ------------------------------------------------------------------ the backend's part

    def _bind_controller(self, b: int) -> None:
        """A reset controller's state, where the backend keeps its own copy."""

    def _bind_block(self, b: int, feed: BlockInputs) -> None:
        raise NotImplementedError

    def _bind_chain(self, b: int) -> None:
        """A reset chain's state, where the backend keeps its own copy."""

    def finish(self, b: int) -> None:
        """Hand a built-in controller's final state back to it (the C engine keeps a copy)."""

    def sense(self, b0: int = 0, b1: int | None = None) -> int:
        """Sense the running arms b0..b1-1 at their step; returns how many ended there."""
        raise NotImplementedError

    def run_block(self, b: int, stop: StopFlag | None = None) -> int:
        """Arm b, with its own controller, from its sensed step through its block; returns its
        status (RUNNING: stopped by ``stop`` between two steps)."""
        raise NotImplementedError

    def period(self) -> int:
        """One period of every running arm with the caller's torques ``u``, each sensed at its
        next step; returns how many ended or used up their block (``NEEDS_BLOCK``)."""
        raise NotImplementedError

    def close(self) -> None:
        pass
