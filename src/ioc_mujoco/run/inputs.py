"""The per-step inputs of a run, made block by block: references, sensor noise, disturbance.

A run of any length needs them only a block at a time, so nothing here grows with the duration.
The noise is drawn from two seeded generators (one for q, one for dq) in step order, so a block
boundary never changes a number: any partition of the run into blocks gives the same inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario

CHUNK = 10_000  # steps of inputs made at once


@dataclass
class BlockInputs:
    """Inputs of steps lo .. hi-1 (row i is step lo + i); the references carry one more row,
    step hi, because the paper's law looks one step ahead."""

    lo: int
    hi: int
    q_ref: np.ndarray  # (hi - lo + 1, n)
    dq_ref: np.ndarray  # (hi - lo + 1, n)
    ddq_ref: np.ndarray  # (hi - lo + 1, n)
    noise: tuple[np.ndarray, np.ndarray] | None  # (hi - lo, n) each: q and dq offsets
    disturbance: np.ndarray | None  # (hi - lo, n) N m over each period


class StepInputs:
    """Makes ``BlockInputs`` for consecutive blocks of one run (``block(lo, hi)`` in order)."""

    def __init__(self, s: Scenario):
        self.s = s
        self.n = s.n_joints
        self.period = s.control.period
        self.steps = s.steps
        std = s.sensor.noise_std
        self.noise_std = None if std[0] == 0 and std[1] == 0 else std
        self._next = 0
        self.restart()

    def restart(self) -> None:
        """Back to step 0 with fresh generators (a run is reset)."""
        self._rng = (
            np.random.default_rng([self.s.seed, 0]),
            np.random.default_rng([self.s.seed, 1]),
        )
        self._next = 0
        self._drawn = 0  # noise rows drawn so far
        self._c_lo = self._c_hi = 0
        self._chunk = None

    def block(self, lo: int, hi: int) -> BlockInputs:
        if lo != self._next:
            raise ValueError(f"inputs: blocks must come in order (expected step {self._next})")
        self._next = hi
        if not (self._c_lo <= lo and hi + 1 <= self._c_hi):
            self._fill(lo, max(hi + 1, lo + CHUNK))
        a, b = lo - self._c_lo, hi - self._c_lo
        q, dq, ddq, nq, ndq, dist = self._chunk
        noise = None if nq is None else (nq[a:b], ndq[a:b])
        return BlockInputs(
            lo,
            hi,
            q[a : b + 1],
            dq[a : b + 1],
            ddq[a : b + 1],
            noise,
            None if dist is None else dist[a:b],
        )

    def _fill(self, lo: int, hi: int) -> None:
        """Inputs of steps lo .. hi-1 at once (a chunk of several blocks: fewer numpy calls
        between blocks). Noise is drawn for the steps not drawn yet, in order."""
        hi = min(hi, self.steps + 2)
        t = np.arange(lo, hi) * self.period
        q, dq, ddq = self.s.reference_at(t)
        nq = ndq = None
        if self.noise_std is not None:
            fresh = (hi - max(lo, self._drawn), self.n)
            new = (
                self.noise_std[0] * self._rng[0].standard_normal(fresh),
                self.noise_std[1] * self._rng[1].standard_normal(fresh),
            )
            keep = self._drawn - lo  # rows already drawn (the previous chunk's tail)
            if keep > 0:
                old_q, old_dq = self._chunk[3], self._chunk[4]
                nq = np.concatenate([old_q[-keep:], new[0]])
                ndq = np.concatenate([old_dq[-keep:], new[1]])
            else:
                nq, ndq = new
            self._drawn = hi
        self._chunk = (q, dq, ddq, nq, ndq, self._disturbance(t))
        self._c_lo, self._c_hi = lo, hi

    def _disturbance(self, t: np.ndarray) -> np.ndarray | None:
        d = self.s.disturbance
        if d.kind == "none":
            return None
        on = (t >= d.t0 - 1e-12) & (t < d.t0 + d.duration - 1e-12)
        return on[:, None] * np.array(d.torque)[None, :]
