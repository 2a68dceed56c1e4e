"""The stepping engine: one control period of B arms, stated once.

    sense    the true state into the row; what the controller measures (the state plus the
             scenario's sensor noise, through the signal chain's encoder, velocity source and
             delay: ``run.chain``) and the reference; the speed bound and the run's last
             step end the arm
    control  the controller's torques (a built-in law, a user's controller, a batched
             controller or a Gymnasium agent) and its own columns
    actuate  torques that are not finite end the arm unstepped (diverged); the chain's
             command delay, rate limit, drive and motor make the applied torque; the
             disturbance
    advance  the torques held over the period's physics substeps
    record   each stage's columns in the step's row (``run.rows``)

``PyEngine`` below is the readable reference, and the engine of Euler plants and of a single
Python controller; ``run.kernel.engine.CEngine`` is the same period in C (``kernel/engine.c``),
bit for bit, for every MuJoCo arm. Both share ``Arms``: each arm's plant, step, block of inputs
and of rows, and the (B, .) arrays a caller reads and writes between periods.

Two ways to drive it:
- an arm whose controller runs inside the engine (``controllers[b]`` given) runs a whole block
  per call (``run_block``); ``run_arm`` runs one such arm to its end, block by block;
- arms whose torques come from the caller (``controllers`` None: a batched controller, an
  agent) run one period per call for all of them (``period``), the caller writing ``u``
  (and its signals into ``extra``) from ``obs`` in between; ``run_batched`` runs a batched
  controller so.

Nothing here does I/O: between blocks, observers (sinks, the summary) are handed a ``Block``
(a copy of its rows) by the drivers.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..control.protocol import ControllerError
from ..errors import UserError
from .arms import (
    BLOCK,
    DIVERGED,
    ENDED,
    INF,
    NEEDS_BLOCK,
    RUNNING,
    Arms,
    Block,
    Observer,
    Record,
    StopFlag,
    block_ranges,
    hand_over,
)
from .chain import has_chain
from .rows import RowLayout

__all__ = [
    "BLOCK",
    "DIVERGED",
    "ENDED",
    "NEEDS_BLOCK",
    "RUNNING",
    "Arms",
    "Block",
    "Observer",
    "PyEngine",
    "Record",
    "StopFlag",
    "block_ranges",
    "hand_over",
    "make_engine",
    "run_arm",
    "run_batched",
    "run_one",
]


class PyEngine(Arms):
    """The period in Python, on Python floats (the reference of ``kernel/engine.c``)."""

    def __init__(self, plants, scenarios, controllers, layout, block=BLOCK):
        super().__init__(plants, scenarios, controllers, layout, block)
        self._lists: list = [None] * self.B  # the block's inputs as lists
        self._meas: list = [None] * self.B  # (q, dq) measured at the arm's step
        self._true: list = [None] * self.B  # q + dq there
        self._limit = [list(p.torque_limit) for p in plants]
        self._max_speed = [s.plant.max_speed for s in scenarios]
        self._nan_u = [math.nan] * self.n
        self._nan_ctrl = [math.nan] * self.n_ctrl

    def _bind_block(self, b, feed):
        noise = (feed.noise[0].tolist(), feed.noise[1].tolist()) if feed.noise else None
        dist = feed.disturbance.tolist() if feed.disturbance is not None else None
        self._lists[b] = (
            feed.lo,
            feed.q_ref.tolist(),
            feed.dq_ref.tolist(),
            feed.ddq_ref.tolist(),
            noise,
            dist,
        )

    def _sense(self, b: int) -> bool:
        """sense: arm b at its step. True when it ended there (its row then complete)."""
        k = int(self.k[b])
        lo, rq, rdq, _, noise, _ = self._lists[b]
        i = k - lo
        q, dq = self.plants[b].state()
        true = q + dq
        limit = self._max_speed[b]
        bad = any(not abs(v) <= limit for v in dq) or any(not abs(v) < INF for v in q)
        if noise is not None:  # the controller measures; the row keeps the truth
            q = [a + c for a, c in zip(q, noise[0][i], strict=True)]
            dq = [a + c for a, c in zip(dq, noise[1][i], strict=True)]
        chain = self.chains[b]
        if chain is not None:  # the encoder, the velocity source, the delay
            q, dq = chain.sense(k, q, dq)
        self._meas[b], self._true[b] = (q, dq), true
        if self.controllers is None:
            self.obs[b] = q + dq + rq[i] + rdq[i]
            self.state[b] = true
        if bad or k == self.scenarios[b].steps:  # its final row, with no torque
            cols = []
            if self.controllers is not None:
                self.controllers[b].observe(q, dq, cols)
            else:
                cols = self._nan_ctrl
            read = self._nan_u + q + dq if chain is not None else []
            self.buf[b][i] = true + self._nan_u + read + cols
            self.status[b] = DIVERGED if bad else ENDED
            return True
        return False

    def _period(self, b: int) -> bool:
        """control, actuate, advance from arm b's sensed step, then sense the next one. True
        when it ended or used up its block."""
        k = int(self.k[b])
        lo, rq, rdq, rddq, _, dist = self._lists[b]
        i = k - lo
        q, dq = self._meas[b]
        if self.controllers is not None:
            cols: list[float] = []
            u = self.controllers[b].step(
                q, dq, (rq[i], rdq[i], rddq[i]), (rq[i + 1], rdq[i + 1]), cols
            )
        else:  # the caller's torques, clipped to the limits, and its signals
            u = [
                -lim if v < -lim else (lim if v > lim else v)
                for v, lim in zip(self.u[b].tolist(), self._limit[b], strict=True)
            ]
            cols = self.extra[b, : self.n_ctrl].tolist()
        finite = all(abs(v) < INF for v in u)
        chain, applied = self.chains[b], u
        if chain is None:
            self.buf[b][i] = self._true[b] + u + cols
        else:  # the command delay, rate limit, drive and motor
            applied = chain.actuate(k, u, self._true[b][self.n :]) if finite else self._nan_u
            self.buf[b][i] = self._true[b] + u + applied + q + dq + cols
        if not finite:  # diverged: the arm is not stepped
            self.status[b] = DIVERGED
            return True
        plant = self.plants[b]
        if dist is not None:
            plant.external_torque(dist[i])
        plant.step(applied)
        self.k[b] = k + 1
        if k + 1 == self.feed[b].hi:
            self.status[b] = NEEDS_BLOCK
            return True
        return self._sense(b)

    def sense(self, b0=0, b1=None):
        ended = 0
        for b in range(b0, self.B if b1 is None else b1):
            if self.status[b] == RUNNING:
                ended += self._sense(b)
        return ended

    def run_block(self, b, stop=None):
        flag = stop if stop is not None else StopFlag()
        while self.status[b] == RUNNING:
            if flag.set:  # a stop request is honoured between steps
                break
            self._period(b)
        return int(self.status[b])

    def period(self):
        changed = 0
        for b in range(self.B):
            if self.status[b] == RUNNING:
                changed += self._period(b)
        return changed


def make_engine(
    plants: list,
    scenarios: list,
    controllers: list | None,
    layout: RowLayout,
    engine: str = "auto",
    block: int = BLOCK,
    threads: int | None = None,
) -> Arms:
    """The C engine where it runs these arms (``kernel.engine.why_not``), else the Python one;
    ``engine`` "c" or "python" asks for one ("c" that cannot run: ``EngineUnavailable``)."""
    from .kernel import engine as c_engine

    if engine not in ("auto", "c", "python"):
        raise UserError(f"engine: must be auto, c or python, not {engine!r}")
    if engine == "python":
        return PyEngine(plants, scenarios, controllers, layout, block)
    why = c_engine.why_not(plants, controllers)
    if why is None:
        return c_engine.CEngine(plants, scenarios, controllers, layout, block, threads)
    if engine == "c":
        raise c_engine.EngineUnavailable(f"engine 'c' unavailable: {why}")
    return PyEngine(plants, scenarios, controllers, layout, block)


# ---------------------------------------------------------------------------- drivers


def run_one(
    plant,
    scenario,
    controller,
    engine: str = "auto",
    observers: tuple = (),
    block: int = BLOCK,
    stop: StopFlag | None = None,
) -> Record:
    """One arm under a controller in the loop's interface (``step``/``observe``), from step 0
    to its end: the engine ``engine`` names, ``run_arm``'s blocks. The controller is left in
    its final state."""
    layout = RowLayout.of(scenario.n_joints, controller.columns(), has_chain([scenario]))
    arms = make_engine([plant], [scenario], [controller], layout, engine, block)
    return run_arm(arms, 0, observers, stop)


def run_arm(arms: Arms, b: int, observers: tuple = (), stop: StopFlag | None = None) -> Record:
    """Arm b, with its own controller, from step 0 to its end, block by block; each block's
    rows handed to ``observers`` once, as it ends.

    A stop flag ends the run between blocks, or inside one where the engine looks at it (the
    Python engine does, at every step); Ctrl-C or a failing user's controller inside a block
    hands over the rows written so far.
    """
    flag = stop if stop is not None else StopFlag()
    interrupted, handed = False, True

    def hand() -> None:
        nonlocal handed
        if not handed:  # a block's rows reach the observers once, even when cut short
            handed = True
            hand_over(observers, arms.buf[b], arms.feed[b], arms.rows_done(b), arms.layout)

    start = time.perf_counter()
    try:
        arms.restart(b)
        handed = False
        arms.sense(b, b + 1)
        while True:
            if flag.set:
                interrupted = True
                break
            status = arms.run_block(b, flag)
            if status == RUNNING:  # stopped inside the block
                interrupted = True
                break
            hand()
            if status != NEEDS_BLOCK:
                break
            arms.next_block(b)
            handed = False
            if arms.sense(b, b + 1):  # the block's first step ended the run
                hand()
                break
    except KeyboardInterrupt:
        interrupted = True
    except ControllerError:  # the user's controller failed: the rows up to it are kept
        hand()
        raise
    finally:
        arms.finish(b)
    wall = time.perf_counter() - start
    if interrupted:
        hand()
    return arms.record(b, interrupted, wall)


def run_batched(
    arms: Arms, controller, observers: list[tuple], stop: StopFlag | None = None
) -> list[Record]:
    """Every arm to its end under one batched controller (``protocol.BatchAdapter``, reset by
    the caller, which learns its signals so), one call per period for all of them;
    ``observers[b]`` are arm b's. An arm that ends stops; the others go on."""
    B, period = arms.B, arms.scenarios[0].control.period
    flag = stop if stop is not None else StopFlag()
    finished = np.zeros(B, bool)
    interrupted = False

    def hand(b: int) -> None:
        hand_over(observers[b], arms.buf[b], arms.feed[b], arms.rows_done(b), arms.layout)

    def settle() -> None:
        """Hand over the rows of arms that ended or used up their block; start next blocks."""
        for b in np.flatnonzero((arms.status != RUNNING) & ~finished):
            hand(b)
            while arms.status[b] == NEEDS_BLOCK:
                arms.next_block(b)
                if not arms.sense(b, b + 1):  # its block's first step, observed
                    break
                hand(b)  # it ended there
            if arms.status[b] != RUNNING:
                finished[b] = True
                if not np.isfinite(arms.obs[b]).all():  # a diverged arm: its torques are
                    arms.obs[b, : 2 * arms.n] = arms.obs[b, 2 * arms.n :]  # ignored anyway

    start = time.perf_counter()
    try:
        for b in range(B):
            arms.restart(b)
        k = 0
        if arms.sense():
            settle()
        while not finished.all():
            if flag.set:
                interrupted = True
                break
            controller(k, k * period, arms.obs, arms.u, arms.extra, ~finished)
            if arms.period():
                settle()
            k += 1
    except KeyboardInterrupt:
        interrupted = True
    except ControllerError:  # the rows up to the failing call are kept
        for b in np.flatnonzero(~finished):
            hand(b)
        raise
    finally:
        arms.close()
    wall = time.perf_counter() - start
    if interrupted:
        for b in np.flatnonzero(~finished):
            hand(b)
    return [arms.record(b, interrupted, wall) for b in range(B)]
