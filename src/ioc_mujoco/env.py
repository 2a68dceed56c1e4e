"""Gymnasium environments: ``TrackingEnv`` (one arm stepped from Python) and
``TrackingVectorEnv`` (B arms stepped in C), both under the id ``ioc_mujoco/ArmTracking-v0``
(the ``gym`` extra: ``pip install 'ioc-mujoco[gym]'``).

    import gymnasium as gym
    import ioc_mujoco  # registers the id (with gymnasium imported before or after it)
    env = gym.make("ioc_mujoco/ArmTracking-v0", scenario="default")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    envs = gym.make_vec("ioc_mujoco/ArmTracking-v0", num_envs=64,
                        vectorization_mode="vector_entry_point")

- Observation: (q, dq, q_ref, dq_ref), 4n floats: what a controller measures (the scenario's
  sensor noise included) and the reference at the same step; clipped to the observation box
  (``observation_bounds``), which only a diverged state or a noise draw can leave.
- Action: with ``actions="normalized"`` (default) n numbers in [-1, 1], each a fraction of its
  joint's torque limit; with ``actions="torque"`` the n joint torques (N m), clipped to the
  limits. Held for one control period (the scenario's substeps of ``mj_step``), the
  scenario's disturbance and events applied as in ``simulate``.
- Reward: -(sum_i (q_i - q_ref,i)^2 + ``velocity_weight`` sum_i (dq_i - dq_ref,i)^2) on the
  true state after the step.
- Terminated: the state left the scenario's speed bound or is not finite, or the torques the
  action asks for are not finite (NaN: the arm is not stepped, the reward is -1e12), all of
  which ``simulate`` calls diverged; truncated: the scenario's duration is reached.

With ``out=DIR`` an episode writes DIR/run.mcap and DIR/run.rrd as ``simulate`` does (one
episode per folder: a reset finishes the files, the next episode writes ``DIR/episode-K``);
the vector env writes env b's episodes under ``DIR/env-b``.
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import ENV_ID, api, register_gymnasium
from .control.protocol import N_DIAGNOSTICS
from .errors import UserError
from .plants import make_plant, make_plants
from .run.inputs import StepInputs
from .run.kernel.arms import NEEDS_BLOCK as NEEDS_BLOCK_STATUS
from .run.kernel.arms import address as _address
from .run.loop import BLOCK, columns, hand_over
from .scenario import with_changes

__all__ = ["ENV_ID", "TrackingEnv", "TrackingVectorEnv", "observation_bounds", "reward"]

ACTIONS = ("normalized", "torque")
FAILED_REWARD = -1e12  # the reward of a state that is not finite
# numpy sums fewer terms than this one after the other, more in pairwise blocks: the vector
# env's rewards come from C (the same order) below it, from numpy above
NUMPY_PAIRWISE_SUM = 8


def observation_bounds(s, limit_margin: float = 6.0) -> np.ndarray:
    """The upper bounds of the observation box, 4n floats (the lower ones are their negatives).

    q: |q0| + max_speed (duration + T), which a run that keeps its speeds under the scenario's
    bound cannot leave; dq: that bound; q_ref, dq_ref: their largest magnitudes over the
    episode. Each measured bound widens by ``limit_margin`` standard deviations of the sensor
    noise.
    """
    p = s.plant
    t = np.arange(s.steps + 1) * s.control.period
    q_ref, dq_ref, _ = s.reference_at(t)
    nq, ndq = (limit_margin * x for x in s.sensor.noise_std)
    q = np.abs(np.array(p.initial_q)) + p.max_speed * (s.duration + s.control.period) + nq
    dq = np.full(s.n_joints, p.max_speed + ndq)
    return np.concatenate([q, dq, np.abs(q_ref).max(0), np.abs(dq_ref).max(0)])


def spaces_of(s, torque_limit, actions: str) -> tuple[spaces.Box, spaces.Box, np.ndarray]:
    """The action and observation spaces of one arm, and the action's scale to N m."""
    if actions not in ACTIONS:
        raise UserError(f"env: actions must be one of {', '.join(ACTIONS)}, not {actions!r}")
    limit = np.array(torque_limit, dtype=np.float64)
    n = s.n_joints
    if actions == "normalized":
        if not np.all(np.isfinite(limit)):
            raise UserError(
                "env: actions='normalized' needs a finite torque limit on every "
                "joint (set plant.torque_limit, or pass actions='torque')"
            )
        action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float64)
    else:
        action_space = spaces.Box(-limit, limit, shape=(n,), dtype=np.float64)
    high = observation_bounds(s)
    return action_space, spaces.Box(-high, high, dtype=np.float64), limit


def torques(actions: np.ndarray, mode: str, limit: np.ndarray) -> np.ndarray:
    """The torques (N m, clipped to the limits) that the actions ask for."""
    if mode == "normalized":
        return np.clip(actions, -1.0, 1.0) * limit
    return np.clip(actions, -limit, limit)


def reward(state: np.ndarray, ref: np.ndarray, velocity_weight: float) -> np.ndarray:
    """The reward of the true state (q, dq) against the reference (q_ref, dq_ref), on the last
    axis (one arm, or B arms)."""
    n = state.shape[-1] // 2
    sq = state - ref
    sq *= sq
    err = sq[..., :n].sum(axis=-1) + velocity_weight * sq[..., n:].sum(axis=-1)
    finite = np.isfinite(err)
    return -err if finite.all() else np.where(finite, -err, FAILED_REWARD)


def clip_observation(obs: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The observation inside its box: NaN as 0, then clipped to ±``high``."""
    if not np.isfinite(obs).all():  # the common case skips a pass (a vector env's hot path)
        obs = np.nan_to_num(obs, nan=0.0, posinf=1e300, neginf=-1e300)
    return np.minimum(np.maximum(obs, -high), high)


class TrackingEnv(gym.Env):
    """Track the scenario's references with torques chosen step by step (see the module)."""

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(
        self,
        scenario="default",
        model: str | None = None,
        overrides=None,
        out: str | Path | None = None,
        mcap: bool = True,
        rrd: bool = True,
        velocity_weight: float = 0.01,
        actions: str = "normalized",
    ):
        self.scenario = api.resolve(scenario, overrides=overrides, model=model)
        self.plant = make_plant(self.scenario)
        n = self.scenario.n_joints
        self.n = n
        self.velocity_weight = float(velocity_weight)
        self.actions = actions
        self.action_space, self.observation_space, self._limit = spaces_of(
            self.scenario, self.plant.torque_limit, actions
        )
        self._high = self.observation_space.high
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
        u = torques(np.asarray(action, dtype=np.float64).reshape(self.n), self.actions, self._limit)
        q, dq = self.plant.state()
        u = u.tolist()
        self._row(k, q + dq + self._pad + u)
        if not all(map(math.isfinite, u)):  # diverged, as in simulate: the arm is not stepped
            self._flush(k + 1)
            self._ended = True
            return (
                self._observe(),
                FAILED_REWARD,
                True,
                False,
                {"t": k * s.control.period, "step": k},
            )
        i = k - self._feed.lo
        if self._feed.disturbance is not None:
            self.plant.external_torque(self._feed.disturbance[i].tolist())
        self.plant.step(u)
        self._k = k = k + 1
        if k in self._events:
            self.plant.apply_event(self._events.pop(k))
        if k >= self._feed.hi and k <= s.steps:
            self._next_block()
        q, dq = (np.array(v) for v in self.plant.state())
        qr, dqr = self._feed.q_ref[k - self._feed.lo], self._feed.dq_ref[k - self._feed.lo]
        r = float(reward(np.concatenate([q, dq]), np.concatenate([qr, dqr]), self.velocity_weight))
        diverged = not (np.all(np.isfinite(q)) and np.all(np.abs(dq) <= s.plant.max_speed))
        truncated = k >= s.steps and not diverged
        if diverged or truncated:  # the final state, with no torque, as the loop logs it
            self._row(k, q.tolist() + dq.tolist() + self._pad + [math.nan] * self.n)
            self._flush(k + 1)
            self._ended = True
        return self._observe(), r, diverged, truncated, {"t": k * s.control.period, "step": k}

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
        return clip_observation(obs, self._high)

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
        self._sinks = api._open_sinks(
            s, self.plant, folder, self._mcap, self._rrd, False, None, None, None, []
        )

    def _finish_logs(self) -> None:
        """An episode cut short (reset or close before its end) keeps its complete rows."""
        if self._sinks and self._feed is not None and not self._ended:
            hand_over(self._sinks, self._buf, self._feed, self._k)
        for sink in self._sinks:
            sink.close()
        self._sinks = []
        self._feed = None


class TrackingVectorEnv(VectorEnv):
    """B copies of ``TrackingEnv`` stepped together in C (``run.kernel.arms``): one call into
    the compiled side per step for all of them, the physics on a pool of threads.

    Autoreset follows Gymnasium's ``AutoresetMode`` (``metadata["autoreset_mode"]``): NEXT_STEP
    by default (the step after an episode ends resets that env, ignoring its action, with
    reward 0), SAME_STEP (reset within the step; ``info["final_obs"]``, ``info["final_info"]``)
    or DISABLED (reset with ``options={"reset_mask": mask}``). ``reset(seed=s)`` seeds env i
    with s + i (a list gives one seed per env); the seed sets the scenario's sensor noise.
    Each env runs the same scenario (``scenario``, ``model=``, ``overrides``) on a plant of its
    own. ``threads``: the C side's pool (default: one per 8 envs, up to the cores).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        scenario="default",
        model: str | None = None,
        overrides=None,
        out: str | Path | None = None,
        mcap: bool = True,
        rrd: bool = True,
        velocity_weight: float = 0.01,
        actions: str = "normalized",
        threads: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ):
        from .run.kernel import load, why_not
        from .run.kernel.arms import Arms

        if not isinstance(num_envs, int) or num_envs < 1:
            raise UserError(f"env: num_envs must be a positive integer, not {num_envs!r}")
        if load() is None:
            raise UserError(f"env: TrackingVectorEnv needs the compiled kernel: {why_not()}")
        s = api.resolve(scenario, overrides=overrides, model=model)
        if s.plant.kind != "mujoco":
            raise UserError("env: TrackingVectorEnv runs the MuJoCo plant only")
        self.scenario, self.num_envs, self.n = s, num_envs, s.n_joints
        plants = make_plants([s] * num_envs)
        self.arms = Arms(plants, [s] * num_envs, threads=threads)
        self.single_action_space, self.single_observation_space, self._limit = spaces_of(
            s, plants[0].torque_limit, actions
        )
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._high = np.ascontiguousarray(self.single_observation_space.high, dtype=np.float64)
        self.actions, self.velocity_weight = actions, float(velocity_weight)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.out = Path(out) if out is not None else None
        self._mcap, self._rrd = mcap, rrd
        self._episodes = [0] * num_envs
        self._sinks: list[list] = [[] for _ in range(num_envs)]
        self._handed = np.zeros(num_envs, bool)  # the episode's last rows handed over
        self._autoreset = np.zeros(num_envs, bool)
        self._resetting = 0  # how many envs _autoreset holds
        self._high_address = _address(self._high)
        self._started = False

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        B = self.num_envs
        if seed is None or isinstance(seed, int):
            if isinstance(seed, int):
                super().reset(seed=seed)
            seeds = [None if seed is None else seed + i for i in range(B)]
        else:
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"TrackingVectorEnv: {len(seeds)} seeds for {B} envs")
        mask = np.ones(B, bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool).reshape(B)
        for b in np.flatnonzero(mask):
            self._restart(int(b), seeds[b])
        self._autoreset[mask] = False
        self._resetting = int(self._autoreset.sum())
        self._started = True
        return self._observations(), self._infos()

    def step(self, actions):
        if not self._started:
            raise RuntimeError("TrackingVectorEnv: call reset() before step()")
        arms, B = self.arms, self.num_envs
        a = np.ascontiguousarray(actions, dtype=np.float64).reshape(B, self.n)
        resetting = self._autoreset  # NEXT_STEP: these envs reset instead of stepping
        if arms.act(a, self.actions == "normalized"):  # torques as env.torques gives them
            self._settle()
        if self._resetting:
            for b in np.flatnonzero(resetting):
                self._restart(int(b))
        rewards = None  # the same sums in C below NUMPY_PAIRWISE_SUM, in the same order
        if self.n >= NUMPY_PAIRWISE_SUM:
            rewards = reward(arms.state, arms.obs[:, 2 * self.n :], self.velocity_weight)
        rewards, obs, terminated, truncated, done, n_done = arms.outputs(
            self._high_address, self.velocity_weight, FAILED_REWARD, _address(resetting), rewards
        )
        infos = self._infos()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and n_done:
            final_obs = obs
            for b in np.flatnonzero(done):
                infos = self._add_info(
                    infos, {"final_obs": final_obs[b], "final_info": self._info(b)}, int(b)
                )
                self._restart(int(b))
            infos.update(self._infos())
            obs = self._observations()
        elif self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset, self._resetting = done, n_done
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        for b in range(self.num_envs):
            self._finish_logs(b)
        self.arms.close()

    # ------------------------------------------------------------------ internals

    def _observations(self) -> np.ndarray:
        return clip_observation(self.arms.obs, self._high)

    def _infos(self) -> dict:
        k, ones = self.arms.k.copy(), np.ones(self.num_envs, bool)
        return {"t": k * self.scenario.control.period, "_t": ones, "step": k, "_step": ones.copy()}

    def _info(self, b: int) -> dict:
        k = int(self.arms.k[b])
        return {"t": k * self.scenario.control.period, "step": k}

    def _restart(self, b: int, seed: int | None = None) -> None:
        """Env b's next episode, from step 0 (``seed``: its new sensor noise seed)."""
        self._finish_logs(b)
        s = self.arms.scenarios[b]
        changed = with_changes(s, seed=int(seed)) if seed is not None and seed != s.seed else None
        self.arms.restart(b, changed)
        self._handed[b] = False
        self._open_logs(b)
        self.arms.observe(b, b + 1)
        if self.arms.status[b] != 0:  # an episode that ends at its start (a zero duration)
            self._settle()

    def _settle(self) -> None:
        """Hand over the rows of envs that ended or used up their block; next blocks."""
        arms = self.arms
        for b in np.flatnonzero((arms.status != 0) & ~self._handed):
            while True:
                if self._sinks[b]:
                    hand_over(self._sinks[b], arms.buf[b], arms.feed[b], arms.rows_done(b))
                    arms.buf[b][:] = math.nan
                if arms.status[b] != NEEDS_BLOCK_STATUS:
                    self._handed[b] = True
                    break
                arms.next_block(b)
                if not arms.observe(b, b + 1):  # its block's first step, observed
                    break

    def _open_logs(self, b: int) -> None:
        if self.out is None:
            return
        folder = self.out / f"env-{b}"
        if self._episodes[b]:
            folder = folder / f"episode-{self._episodes[b]}"
        self._episodes[b] += 1
        s, plant = self.arms.scenarios[b], self.arms.plants[b]
        api.check_disk(s, folder, self._mcap, self._rrd, None, None)
        self._sinks[b] = api._open_sinks(
            s, plant, folder, self._mcap, self._rrd, False, None, None, None, []
        )

    def _finish_logs(self, b: int) -> None:
        """An episode cut short (reset or close before its end) keeps its complete rows."""
        arms = self.arms
        if self._sinks[b] and arms.feed[b] is not None and not self._handed[b]:
            hand_over(self._sinks[b], arms.buf[b], arms.feed[b], arms.rows_done(b))
        for sink in self._sinks[b]:
            sink.close()
        self._sinks[b] = []


register_gymnasium()  # (done by ``import ioc_mujoco`` already, unless it failed there)


def register_envs() -> None:
    """The entry point of older Gymnasium versions' plugin loader."""
    register_gymnasium()
