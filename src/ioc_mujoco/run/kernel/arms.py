"""B MuJoCo arms stepped in lockstep by ``lockstep.c``: the C side of ``run.lockstep`` and of
``env.TrackingVectorEnv``.

``Arms`` owns each arm's plant, inputs, row buffer and block, and the (B, .) arrays that the C
functions read and write: ``obs`` (measured q, dq, then q_ref, dq_ref, per arm), ``state`` (the
true q, dq) and ``u`` (the torques to hold). A run starts with ``observe()`` (the state at
each arm's step); a period is the caller's controller filling ``u``, then ``step()`` (clip,
log, mj_step substeps and the next observation, on a pool of threads). The vector env's
period is ``act()`` (its actions made torques, then ``step()``) and ``outputs()``.
Each arm keeps its own step count, so arms can restart independently (autoreset).
"""

from __future__ import annotations

import ctypes
import math
import os

import numpy as np

from ...control.protocol import N_DIAGNOSTICS
from ..inputs import StepInputs
from ..loop import BLOCK, block_ranges, columns
from . import load

RUNNING, ENDED, DIVERGED, NEEDS_BLOCK = 0, 1, 2, 3
# A thread per this many arms at most: a period of a few arms' physics (about 6 us an arm on
# the two-link arm with RK4) is no longer than a worker's wake-up.
MIN_ARMS_PER_THREAD = 8

_P = ctypes.c_void_p


class Lock(ctypes.Structure):
    _fields_ = [
        ("B", ctypes.c_int64),
        ("n", ctypes.c_int64),
        ("cols", ctypes.c_int64),
        ("substeps", ctypes.c_int64),
        ("n_extra", ctypes.c_int64),
        ("mj_step", _P),
        ("model", _P),
        ("data", _P),
        ("qpos", _P),
        ("qvel", _P),
        ("ctrl", _P),
        ("qfrc_applied", _P),
        ("simple", _P),
        ("qadr", _P),
        ("dadr", _P),
        ("act", _P),
        ("inv_gear", _P),
        ("limit", _P),
        ("max_speed", _P),
        ("steps", _P),
        ("k", _P),
        ("status", _P),
        ("lo", _P),
        ("hi", _P),
        ("rows", _P),
        ("q_ref", _P),
        ("dq_ref", _P),
        ("noise_q", _P),
        ("noise_dq", _P),
        ("dist", _P),
        ("obs", _P),
        ("state", _P),
        ("u", _P),
        ("extra", _P),
    ]


def address(a: np.ndarray) -> int:
    """Where a's data starts (for the C functions, which take addresses)."""
    return a.ctypes.data


def default_threads(arms: int) -> int:
    return max(1, min(os.cpu_count() or 1, arms // MIN_ARMS_PER_THREAD))


class Arms:
    """B arms (MuJoCo plants, same joint count and control period) and their C context."""

    def __init__(
        self,
        plants: list,
        scenarios: list,
        n_extra: int = 0,
        threads: int | None = None,
        block: int = BLOCK,
    ):
        lib = load()
        if lib is None:
            raise RuntimeError("the compiled kernel is not available")
        self.lib, self.plants, self.scenarios = lib, plants, scenarios
        B, n = len(plants), len(plants[0].joint_names)
        self.B, self.n, self.block, self.n_extra = B, n, block, n_extra
        self.columns = columns(n) + [f"extra[{j}]" for j in range(n_extra)]
        cols = 2 * n + N_DIAGNOSTICS * n + n + n_extra
        i64 = lambda v: np.ascontiguousarray(v, dtype=np.int64)  # noqa: E731
        f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
        lay = [p.layout for p in plants]
        self._a = a = {  # the arrays the context points into (kept alive here)
            "model": np.array([p.model._address for p in plants], np.uintp),
            "data": np.array([p.data._address for p in plants], np.uintp),
            "qpos": np.array([address(p.data.qpos) for p in plants], np.uintp),
            "qvel": np.array([address(p.data.qvel) for p in plants], np.uintp),
            "ctrl": np.array([address(p.data.ctrl) for p in plants], np.uintp),
            "qfrc_applied": np.array([address(p.data.qfrc_applied) for p in plants], np.uintp),
            "simple": i64([x.simple for x in lay]),
            "qadr": i64([x.qpos_adr for x in lay]),
            "dadr": i64([x.dof_adr for x in lay]),
            "act": i64([x.actuators for x in lay]),
            "inv_gear": f64([[1.0 / g for g in x.gear] for x in lay]),
            "limit": f64([p.torque_limit for p in plants]),
            "max_speed": f64([s.plant.max_speed for s in scenarios]),
            "steps": i64([s.steps for s in scenarios]),
            "k": np.zeros(B, np.int64),
            "status": np.full(B, ENDED, np.int64),
            "lo": np.zeros(B, np.int64),
            "hi": np.zeros(B, np.int64),
            **{
                name: np.zeros(B, np.uintp)
                for name in ("rows", "q_ref", "dq_ref", "noise_q", "noise_dq", "dist")
            },
            "obs": np.zeros((B, 4 * n)),
            "state": np.zeros((B, 2 * n)),
            "u": np.zeros((B, n)),
            "extra": np.zeros((B, max(n_extra, 1))),
        }
        self.k, self.status, self.obs, self.u = a["k"], a["status"], a["obs"], a["u"]
        self.state = a["state"]
        self.extra = a["extra"]
        self.ctx = Lock(
            B=B,
            n=n,
            cols=cols,
            substeps=plants[0].n_substeps,
            n_extra=n_extra,
            mj_step=lib.mj_step_address,
            **{name: address(v) for name, v in a.items()},
        )
        self._ref = ctypes.addressof(self.ctx)
        self.buf = [np.full((block, cols), math.nan) for _ in range(B)]
        self.inputs = [StepInputs(s) for s in scenarios]
        self.feed: list = [None] * B
        self._blocks: list = [None] * B
        self._events: list[dict] = [{} for _ in range(B)]
        self._keep: list = [None] * B  # the current block's arrays, for the context's pointers
        t = default_threads(B) if threads is None else max(1, int(threads))
        self.threads = t
        self._pool = lib.ioc_pool_new(t) if t > 1 else None

    # ------------------------------------------------------------------ one arm

    def restart(self, b: int, scenario=None) -> None:
        """Arm b back to step 0 (with ``scenario``: its new seed, same plant), first block set."""
        if scenario is not None:
            self.scenarios[b] = scenario
            self.inputs[b] = StepInputs(scenario)
        s = self.scenarios[b]
        self.plants[b].reset()
        self.inputs[b].restart()
        self._events[b] = dict(s.event_steps())
        self._blocks[b] = block_ranges(s.steps, self.block, tuple(s.event_steps()))
        self.k[b] = 0
        self.next_block(b)

    def next_block(self, b: int) -> None:
        """Arm b's next block of inputs (its step is the block's first)."""
        lo, hi = next(self._blocks[b])
        if lo in self._events[b]:  # events apply before their step runs
            self.plants[b].apply_event(self._events[b].pop(lo))
        feed = self.inputs[b].block(lo, hi)
        f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
        keep = {"rows": self.buf[b], "q_ref": f64(feed.q_ref), "dq_ref": f64(feed.dq_ref)}
        if feed.noise is not None:
            keep.update(noise_q=f64(feed.noise[0]), noise_dq=f64(feed.noise[1]))
        if feed.disturbance is not None:
            keep["dist"] = f64(feed.disturbance)
        a = self._a
        for name in ("rows", "q_ref", "dq_ref", "noise_q", "noise_dq", "dist"):
            a[name][b] = address(keep[name]) if name in keep else 0
        a["lo"][b], a["hi"][b] = lo, hi
        self._keep[b], self.feed[b] = keep, feed
        self.status[b] = RUNNING

    def rows_done(self, b: int) -> int:
        """Rows written by arm b (steps 0 .. k, its current step included once it ended)."""
        return int(self.k[b]) + (1 if self.status[b] in (ENDED, DIVERGED) else 0)

    # ------------------------------------------------------------------ all arms

    def observe(self, b0: int = 0, b1: int | None = None) -> int:
        """The state of the running arms at their step into their rows and ``obs``; returns
        how many ended (last step, or divergence)."""
        return self.lib.ioc_lock_observe(self._ref, b0, self.B if b1 is None else b1)

    def step(self) -> int:
        """Hold ``u`` over one period on every running arm, then observe (``observe()``) the
        arms still running on the same threads; returns how many ended (torques not finite,
        last step or divergence) or used up their block (``NEEDS_BLOCK``). An arm given its
        next block is observed by the caller."""
        return self.lib.ioc_lock_step_all(self._ref, self._pool)

    def act(self, actions: np.ndarray, normalized: bool) -> int:
        """``u`` from the vector env's actions (B, n), as ``env.torques`` gives it, then
        ``step()``; returns what ``step()`` returns."""
        return self.lib.ioc_lock_act(self._ref, self._pool, address(actions), int(normalized))

    def outputs(
        self,
        high: int,
        velocity_weight: float,
        failed: float,
        resetting: int,
        rewards: np.ndarray | None = None,
    ) -> tuple:
        """The vector env's outputs of a period (``lockstep.c``), in new arrays: every arm's
        reward (B) as ``env.reward`` gives it (or ``rewards``), 0 for the arms in
        ``resetting`` and ``failed`` for torques that are not finite; its bounded observation
        (B, 4n) as ``env.clip_observation`` gives it; the terminated, truncated and done flags
        of the arms not resetting, and the number done. ``high`` (4n) and ``resetting`` (B
        bools) are addresses: the caller keeps those arrays."""
        B, m = self.B, 4 * self.n
        buf, flags = np.empty(B * (m + 1)), np.empty(3 * B, bool)  # one allocation each
        fa, ba = address(buf), address(flags)
        reward = buf[B * m :]
        if rewards is not None:
            reward[:] = rewards
        n_done = self.lib.ioc_lock_outputs(
            self._ref,
            high,
            velocity_weight,
            failed,
            resetting,
            rewards is None,
            fa + 8 * B * m,
            fa,
            ba,
            ba + B,
            ba + 2 * B,
        )
        obs, (terminated, truncated, done) = buf[: B * m].reshape(B, m), flags.reshape(3, B)
        return reward, obs, terminated, truncated, done, n_done

    def close(self) -> None:
        if self._pool:
            self.lib.ioc_pool_free(self._pool)
            self._pool = None

    def __del__(self):
        self.close()
