"""A step-wise API following Gymnasium's: ``TrackingEnv``, registered as
``ioc_mujoco/ArmTracking-v0`` (the ``gym`` extra: ``pip install 'ioc-mujoco[gym]'``).

    import gymnasium as gym
    env = gym.make("ioc_mujoco.env:ioc_mujoco/ArmTracking-v0", scenario="default")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Gymnasium 1.x imports the module named before the colon, which registers the id (its plugin
entry points were removed in 1.0; ``pyproject.toml`` declares one for older versions).

- Observation: (q, dq, q_ref, dq_ref), 4n floats: what a controller measures (the scenario's
  sensor noise included) and the reference at the same step.
- Action: the n joint torques, clipped to the scenario's torque limits; held for one control
  period (the scenario's substeps of ``mj_step``), the scenario's disturbance and events
  applied as in ``simulate``.
- Reward: -(sum_i (q_i - q_ref,i)^2 + ``velocity_weight`` sum_i (dq_i - dq_ref,i)^2) on the
  true state after the step.
- Terminated: the state left the scenario's speed bound or is not finite (diverged);
  truncated: the scenario's duration is reached.

With ``out=DIR`` an episode writes DIR/run.mcap and DIR/run.rrd as ``simulate`` does (one
episode per folder: a reset finishes the files, the next episode writes ``DIR/episode-K``).
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import api
from .control.protocol import N_DIAGNOSTICS
from .plants import make_plant
from .run.inputs import StepInputs
from .run.loop import BLOCK, columns, hand_over
from .scenario import with_changes

ENV_ID = "ioc_mujoco/ArmTracking-v0"


class TrackingEnv(gym.Env):
    """Track the scenario's references with torques chosen step by step (see the module)."""

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(self, scenario="default", model: str | None = None, overrides=None,
                 out: str | Path | None = None, mcap: bool = True, rrd: bool = True,
                 velocity_weight: float = 0.01):  # fmt: skip
        self.scenario = api.resolve(scenario, overrides=overrides, model=model)
        self.plant = make_plant(self.scenario)
        n = self.scenario.n_joints
        self.n = n
        self.velocity_weight = float(velocity_weight)
        limit = np.array(self.plant.torque_limit, dtype=np.float64)
        self._limit = limit
        self.action_space = spaces.Box(-limit, limit, shape=(n,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4 * n,), dtype=np.float64)
        self.out = Path(out) if out is not None else None
        self._mcap, self._rrd = mcap, rrd
        self._episode = 0
        self._sinks: list = []
        self._cols = columns(n)
        self._pad = [math.nan] * (N_DIAGNOSTICS * n)
        self._k = 0
        self._feed = None  # the current block's inputs; None until reset()

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._finish_logs()
        s = self.scenario
        if seed is not None and seed != s.seed:  # the sensor noise follows the episode's seed
            s = self.scenario = with_changes(s, seed=int(seed))
        self._inputs = StepInputs(s)
        self._events = dict(s.event_steps())
        self.plant.reset()
        self._k = 0
        self._buf = np.full((BLOCK, len(self._cols)), math.nan)
        self._feed = self._inputs.block(0, min(BLOCK, s.steps + 1))
        self._ended = False
        self._open_logs()
        return self._observe(), {"t": 0.0, "step": 0}

    def step(self, action):
        if self._feed is None:
            raise RuntimeError("TrackingEnv: call reset() before step()")
        s, k = self.scenario, self._k
        u = np.clip(np.asarray(action, dtype=np.float64).reshape(self.n), -self._limit,
                    self._limit)  # fmt: skip
        q, dq = self.plant.state()
        self._row(k, q + dq + self._pad + u.tolist())
        i = k - self._feed.lo
        if self._feed.disturbance is not None:
            self.plant.external_torque(self._feed.disturbance[i].tolist())
        self.plant.step(u.tolist())
        self._k = k = k + 1
        if k in self._events:
            self.plant.apply_event(self._events.pop(k))
        if k >= self._feed.hi and k <= s.steps:
            self._next_block()
        q, dq = (np.array(v) for v in self.plant.state())
        qr, dqr = self._feed.q_ref[k - self._feed.lo], self._feed.dq_ref[k - self._feed.lo]
        err = float(np.sum((q - qr) ** 2) + self.velocity_weight * np.sum((dq - dqr) ** 2))
        diverged = not (np.all(np.isfinite(q)) and np.all(np.abs(dq) <= s.plant.max_speed))
        truncated = k >= s.steps and not diverged
        reward = -err if math.isfinite(err) else -1e12
        if diverged or truncated:  # the final state, with no torque, as the loop logs it
            self._row(k, q.tolist() + dq.tolist() + self._pad + [math.nan] * self.n)
            self._flush(k + 1)
            self._ended = True
        return self._observe(), reward, diverged, truncated, {"t": k * s.control.period,
                                                              "step": k}  # fmt: skip

    def close(self) -> None:
        self._finish_logs()
        super().close()

    # ------------------------------------------------------------------ internals

    def _observe(self) -> np.ndarray:
        q, dq = (np.array(v) for v in self.plant.state())
        i = self._k - self._feed.lo
        if self._feed.noise is not None and i < len(self._feed.noise[0]):
            q, dq = q + self._feed.noise[0][i], dq + self._feed.noise[1][i]
        obs = np.concatenate([q, dq, self._feed.q_ref[i], self._feed.dq_ref[i]])
        return np.nan_to_num(obs, nan=0.0, posinf=1e300, neginf=-1e300)

    def _row(self, k: int, row: list[float]) -> None:
        i = k - self._feed.lo
        if 0 <= i < len(self._buf):
            self._buf[i] = row

    def _next_block(self) -> None:
        lo = self._feed.hi
        self._flush(lo)
        hi = min(lo + BLOCK, self.scenario.steps + 1)
        self._feed = self._inputs.block(lo, max(hi, lo + 1))

    def _flush(self, done: int) -> None:
        if self._sinks and self._feed is not None:
            hand_over(self._sinks, self._buf, self._feed, done)
            self._buf[:] = math.nan

    def _open_logs(self) -> None:
        if self.out is None:
            return
        folder = self.out if self._episode == 0 else self.out / f"episode-{self._episode}"
        self._episode += 1
        s = self.scenario
        api.check_disk(s, folder, self._mcap, self._rrd, None, None)
        self._sinks = api._open_sinks(s, self.plant, folder, self._mcap, self._rrd, False,
                                      None, None, None, [])  # fmt: skip

    def _finish_logs(self) -> None:
        """An episode cut short (reset or close before its end) keeps its complete rows."""
        if self._sinks and self._feed is not None and not self._ended:
            hand_over(self._sinks, self._buf, self._feed, self._k)
        for sink in self._sinks:
            sink.close()
        self._sinks = []
        self._feed = None


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="ioc_mujoco.env:TrackingEnv")


def register_envs() -> None:
    """The entry point of older Gymnasium versions' plugin loader (the id is registered on
    import either way)."""
