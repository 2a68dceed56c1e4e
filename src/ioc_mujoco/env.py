"""Gymnasium environments: ``TrackingEnv`` (one arm) and ``TrackingVectorEnv`` (B arms stepped
together), both on the stepping engine (``run.engine``, in C where it builds) and both under the
id ``ioc_mujoco/ArmTracking-v0`` (the ``gym`` extra: ``pip install 'ioc-mujoco[gym]'``).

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
the vector env writes env b's episodes under ``DIR/env-b``. A DIR that holds a run, an env's
episodes or another command's results is refused (``OutputError``) unless ``overwrite=True``
(its old files are removed first).

``step`` after an episode ended (terminated or truncated), or before the first ``reset``,
raises ``ResetNeeded``; the vector env resets its envs itself (its ``autoreset_mode``), except
in DISABLED mode, where a step with an env that has ended and was not reset raises it too.
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded as _GymResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import ENV_ID, api, register_gymnasium
from .errors import UserError
from .logs import outdir
from .plants import make_plant, make_plants
from .run.chain import has_chain
from .run.engine import DIVERGED, ENDED, NEEDS_BLOCK, RUNNING, make_engine
from .run.engine import hand_over as _hand_over
from .run.kernel.engine import CEngine, address
from .run.rows import RowLayout
from .scenario import with_changes

__all__ = [
    "ENV_ID",
    "ResetNeeded",
    "TrackingEnv",
    "TrackingVectorEnv",
    "observation_bounds",
    "reward",
]


class ResetNeeded(_GymResetNeeded, RuntimeError):
    """``step`` called when the episode has ended (terminated or truncated), before the first
    ``reset``, or in a vector env without autoreset while an env has ended: Gymnasium leaves
    that undefined; here it is refused."""


def claim_out(out: Path | None, overwrite: bool, inputs=()) -> Path | None:
    """The env's log folder, checked as ``simulate`` checks its own (``logs.outdir``): one
    that holds a run, an env's episodes or another command's results is refused unless
    ``overwrite`` (they are removed first); marked as an env's."""
    if out is None:
        return None
    out = Path(out)
    with outdir.claim(
        out,
        outdir.files_of(out, "env"),
        "a run or an env's episodes",
        overwrite,
        flags="overwrite=True replaces them",
        command="env",
        inputs=inputs,
    ):
        pass
    return out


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


class _Period:
    """The envs' side of a period on the engine's arms: the actions made torques and stepped,
    then every arm's reward, bounded observation and flags. On the C engine one call each
    (``kernel/env.c``, the same operations as the numpy code here, bit for bit); on the
    Python engine, the numpy code itself."""

    def __init__(self, arms, actions: str, limit: np.ndarray, high: np.ndarray, weight: float):
        self.arms, self.normalized, self.limit = arms, actions == "normalized", limit
        self.mode, self.weight = actions, weight
        self.high = np.ascontiguousarray(high, dtype=np.float64)
        self._high_address = address(self.high)
        self.compiled = isinstance(arms, CEngine)

    def act(self, actions: np.ndarray) -> int:
        """Hold the actions' torques over one period on every running arm; returns how many
        ended or used up their block."""
        if self.compiled:
            return self.arms.act(actions, self.normalized)
        self.arms.u[:] = torques(actions, self.mode, self.limit)
        return self.arms.period()

    def outputs(self, resetting: np.ndarray) -> tuple:
        """reward (B), observation (B, 4n), terminated, truncated, done (B bools), number done;
        an arm in ``resetting`` gets reward 0 and no flags (it resets instead of stepping)."""
        arms, n = self.arms, self.arms.n
        rewards = None  # the same sums in C below NUMPY_PAIRWISE_SUM, in the same order
        if not self.compiled or n >= NUMPY_PAIRWISE_SUM:
            rewards = reward(arms.state, arms.obs[:, 2 * n :], self.weight)
        if self.compiled:
            return arms.outputs(
                self._high_address, self.weight, FAILED_REWARD, address(resetting), rewards
            )
        terminated = ~resetting & (arms.status == DIVERGED)
        truncated = ~resetting & (arms.status == ENDED)
        done = terminated | truncated
        rewards = np.where(resetting, 0.0, rewards)
        failed = terminated & ~np.isfinite(arms.u).all(axis=1)
        rewards = np.where(failed, FAILED_REWARD, rewards)
        obs = clip_observation(arms.obs, self.high)
        return rewards, obs, terminated, truncated, done, int(done.sum())


class _Episodes:
    """What both envs do around the engine: its arms driven by the caller (``controllers``
    None), their blocks, and each arm's logs (one folder per episode)."""

    def __init__(self, arms, out, mcap: bool, rrd: bool, folder):
        self.arms, self.out, self._mcap, self._rrd, self._folder = arms, out, mcap, rrd, folder
        B = arms.B
        self._episodes = [0] * B
        self._sinks: list[list] = [[] for _ in range(B)]
        self._handed = np.zeros(B, bool)  # the episode's last rows handed over

    def restart(self, b: int, seed: int | None = None) -> None:
        """Arm b's next episode, from step 0 (``seed``: its new sensor noise seed)."""
        self.finish_logs(b)
        s = self.arms.scenarios[b]
        changed = with_changes(s, seed=int(seed)) if seed is not None and seed != s.seed else None
        self.arms.restart(b, changed)
        self._handed[b] = False
        self._open_logs(b)
        self.arms.sense(b, b + 1)
        if self.arms.status[b] != RUNNING:  # an episode that ends at its start (a zero duration)
            self.settle()

    def settle(self) -> None:
        """Hand over the rows of arms that ended or used up their block; next blocks."""
        arms = self.arms
        for b in np.flatnonzero((arms.status != RUNNING) & ~self._handed):
            while True:
                if self._sinks[b]:
                    _hand_over(
                        self._sinks[b], arms.buf[b], arms.feed[b], arms.rows_done(b), arms.layout
                    )
                    arms.buf[b][:] = math.nan
                if arms.status[b] != NEEDS_BLOCK:
                    self._handed[b] = True
                    break
                arms.next_block(b)
                if not arms.sense(b, b + 1):  # its block's first step, observed
                    break

    def _open_logs(self, b: int) -> None:
        if self.out is None:
            return
        folder = self._folder(b, self._episodes[b])
        self._episodes[b] += 1
        s, plant = self.arms.scenarios[b], self.arms.plants[b]
        api.check_disk(s, folder, self._mcap, self._rrd, None, None)
        logs = api.LogOptions(out=folder, mcap=self._mcap, rrd=self._rrd)
        self._sinks[b] = api.open_sinks(s, plant, logs, self.arms.layout)

    def finish_logs(self, b: int) -> None:
        """An episode cut short (reset or close before its end) keeps its complete rows."""
        arms = self.arms
        if self._sinks[b] and arms.feed[b] is not None and not self._handed[b]:
            _hand_over(self._sinks[b], arms.buf[b], arms.feed[b], arms.rows_done(b), arms.layout)
        for sink in self._sinks[b]:
            sink.close()
        self._sinks[b] = []


def _engine(scenario, plants: list, threads: int | None = None):
    """The engine of an env's arms: the C one where it builds, else the Python one."""
    layout = RowLayout.of(scenario.n_joints, chain=has_chain([scenario]))
    return make_engine(plants, [scenario] * len(plants), None, layout, threads=threads)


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
        overwrite: bool = False,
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
        self.out = claim_out(out, overwrite, (self.scenario.source, model))
        self.arms = _engine(self.scenario, [self.plant], threads=1)
        self._period = _Period(
            self.arms, actions, self._limit, self.observation_space.high, self.velocity_weight
        )
        folder = lambda b, e: self.out if e == 0 else self.out / f"episode-{e}"  # noqa: E731
        self._episodes = _Episodes(self.arms, self.out, mcap, rrd, folder)
        self._not_resetting = np.zeros(1, bool)
        self._started = False

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._episodes.restart(0, seed)
        self.scenario = self.arms.scenarios[0]
        self._started = True
        obs = clip_observation(self.arms.obs, self._period.high)[0]
        return obs, {"t": 0.0, "step": 0}

    def step(self, action):
        if not self._started:
            raise ResetNeeded("TrackingEnv: call reset() before step()")
        arms = self.arms
        if arms.status[0] != RUNNING:
            raise ResetNeeded(
                "TrackingEnv: the episode has ended (terminated or truncated); "
                "call reset() before step()"
            )
        a = np.ascontiguousarray(action, dtype=np.float64).reshape(1, self.n)
        if self._period.act(a):
            self._episodes.settle()
        r, obs, terminated, truncated, _, _ = self._period.outputs(self._not_resetting)
        k = int(arms.k[0])
        info = {"t": k * self.scenario.control.period, "step": k}
        return obs[0], float(r[0]), bool(terminated[0]), bool(truncated[0]), info

    def close(self) -> None:
        self._episodes.finish_logs(0)
        self.arms.close()
        super().close()


def autoreset_of(mode) -> AutoresetMode:
    """An ``AutoresetMode`` from itself, its value ("SameStep") or its name in any case
    ("same_step", "SAME_STEP"); UserError for anything else."""
    if isinstance(mode, AutoresetMode):
        return mode
    for m in AutoresetMode:
        if isinstance(mode, str) and mode.replace("-", "_").lower() in (
            m.name.lower(),
            m.value.lower(),
        ):
            return m
    names = ", ".join(m.name.lower() for m in AutoresetMode)
    raise UserError(f"env: autoreset_mode must be one of {names}, not {mode!r}")


class TrackingVectorEnv(VectorEnv):
    """B copies of ``TrackingEnv`` stepped together by the engine (in C where it builds): one
    call into the compiled side per step for all of them, the physics on a pool of threads.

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
        overwrite: bool = False,
    ):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise UserError(f"env: num_envs must be a positive integer, not {num_envs!r}")
        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise UserError(f"env: threads must be a positive integer or None, not {threads!r}")
        s = api.resolve(scenario, overrides=overrides, model=model)
        if s.plant.kind != "mujoco":
            raise UserError("env: TrackingVectorEnv runs the MuJoCo plant only")
        self.out = claim_out(out, overwrite, (s.source, model))
        self.scenario, self.num_envs, self.n = s, num_envs, s.n_joints
        plants = make_plants([s] * num_envs)
        self.arms = _engine(s, plants, threads)
        self.single_action_space, self.single_observation_space, self._limit = spaces_of(
            s, plants[0].torque_limit, actions
        )
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.actions, self.velocity_weight = actions, float(velocity_weight)
        self._period = _Period(
            self.arms,
            actions,
            self._limit,
            self.single_observation_space.high,
            self.velocity_weight,
        )
        self.autoreset_mode = autoreset_of(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        folder = lambda b, e: self.out / f"env-{b}" / (f"episode-{e}" if e else "")  # noqa: E731
        self._episodes = _Episodes(self.arms, self.out, mcap, rrd, folder)
        self._autoreset = np.zeros(num_envs, bool)
        self._resetting = 0  # how many envs _autoreset holds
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
            self._episodes.restart(int(b), seeds[b])
        self._autoreset[mask] = False
        self._resetting = int(self._autoreset.sum())
        self._started = True
        return self._observations(), self._infos()

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("TrackingVectorEnv: call reset() before step()")
        B = self.num_envs
        if self.autoreset_mode == AutoresetMode.DISABLED:  # resets are the caller's: as
            ended = np.flatnonzero(np.isin(self.arms.status, (ENDED, DIVERGED)))  # TrackingEnv
            if ended.size:
                raise ResetNeeded(
                    f"TrackingVectorEnv: env(s) {', '.join(map(str, ended))} have ended; reset "
                    "them (reset(options={'reset_mask': mask})) before step()"
                )
        a = np.ascontiguousarray(actions, dtype=np.float64).reshape(B, self.n)
        resetting = self._autoreset  # NEXT_STEP: these envs reset instead of stepping
        if self._period.act(a):  # torques as env.torques gives them
            self._episodes.settle()
        if self._resetting:
            for b in np.flatnonzero(resetting):
                self._episodes.restart(int(b))
        rewards, obs, terminated, truncated, done, n_done = self._period.outputs(resetting)
        infos = self._infos()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and n_done:
            final_obs = obs
            for b in np.flatnonzero(done):
                infos = self._add_info(
                    infos, {"final_obs": final_obs[b], "final_info": self._info(b)}, int(b)
                )
                self._episodes.restart(int(b))
            infos.update(self._infos())
            obs = self._observations()
        elif self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset, self._resetting = done, n_done
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        for b in range(self.num_envs):
            self._episodes.finish_logs(b)
        self.arms.close()

    # ------------------------------------------------------------------ internals

    def _observations(self) -> np.ndarray:
        return clip_observation(self.arms.obs, self._period.high)

    def _infos(self) -> dict:
        k, ones = self.arms.k.copy(), np.ones(self.num_envs, bool)
        return {"t": k * self.scenario.control.period, "_t": ones, "step": k, "_step": ones.copy()}

    def _info(self, b: int) -> dict:
        k = int(self.arms.k[b])
        return {"t": k * self.scenario.control.period, "step": k}


register_gymnasium()  # (done by ``import ioc_mujoco`` already, unless it failed there)


def register_envs() -> None:
    """The entry point of older Gymnasium versions' plugin loader."""
    register_gymnasium()
