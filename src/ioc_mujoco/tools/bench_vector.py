"""``ioc-mujoco bench --vector``: many arms per call, side by side in one process.

On B copies of the scenario with the PD law (``control.kind = pd``), in env-steps per second
(arms x control steps / wall time):
- ``batched_numpy_pd``: a three-line numpy PD in the batched protocol, ``simulate_batch``
  stepping the arms in lockstep (``run.engine.run_batched``);
- ``builtin_pd``: the built-in PD inside the C engine, ``simulate_batch`` of single runs
  on a pool of threads;
- ``vector_env``: ``TrackingVectorEnv`` with the same numpy PD as its policy;
- ``sync_vector_env``: Gymnasium's ``SyncVectorEnv`` over ``TrackingEnv``, same policy, timed
  over a tenth of the steps (it is the slow one).
The cases are interleaved over the repeats, so that drifts of the machine hit each alike; the
ratios are what to compare across machines. The load average is reported with them.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from .. import api
from ..batch import simulate_batch

PD_OVERRIDES = ["control.kind=pd", "evaluation.window=[0.0, inf]"]


class NumpyPD:
    """The PD law on (B, n) arrays: the batched controller protocol."""

    batched = True

    def __init__(self, kp, kd):
        self.kp, self.kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)

    def reset(self, arms) -> None:
        pass

    def __call__(self, t, q, dq, q_ref, dq_ref):
        return self.kp * (q_ref - q) + self.kd * (dq_ref - dq)


def _policy(pd: NumpyPD, n: int):
    def act(obs: np.ndarray) -> np.ndarray:  # obs (B, 4n): q, dq, q_ref, dq_ref
        q, dq, qr, dqr = (obs[:, i * n : (i + 1) * n] for i in range(4))
        return pd(0.0, q, dq, qr, dqr)

    return act


def _drive(env, act, steps: int) -> None:
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs = env.step(act(obs))[0]


def run_vector_bench(
    scenario: str = "default",
    arms: int = 64,
    duration: float = 5.0,
    repeats: int = 3,
    threads: int | None = None,
) -> dict:
    from gymnasium.vector import SyncVectorEnv

    from ..env import TrackingEnv, TrackingVectorEnv

    s = api.resolve(scenario, duration=duration, overrides=PD_OVERRIDES)
    steps, n = s.steps, s.n_joints
    pd = NumpyPD(s.control.kp, s.control.kd)
    act = _policy(pd, n)
    vec = TrackingVectorEnv(num_envs=arms, scenario=s, actions="torque", threads=threads)
    sync = SyncVectorEnv([lambda: TrackingEnv(s, actions="torque") for _ in range(arms)])
    sync_steps = max(steps // 10, 1)
    cases = {
        "batched_numpy_pd": (
            lambda: simulate_batch([s] * arms, controller=pd, threads=threads, keep_arrays=False),
            steps,
        ),
        "builtin_pd": (
            lambda: simulate_batch([s] * arms, threads=threads, keep_arrays=False),
            steps,
        ),
        "vector_env": (lambda: _drive(vec, act, steps), steps),
        "sync_vector_env": (lambda: _drive(sync, act, sync_steps), sync_steps),
    }
    cases["batched_numpy_pd"][0]()  # warm up: the kernel is built on first use
    times: dict[str, list[float]] = {k: [] for k in cases}
    load = [os.getloadavg()[0]]
    for _ in range(repeats):
        for key, (fn, _) in cases.items():
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
        load.append(os.getloadavg()[0])
    vec.close()
    sync.close()
    rate = {k: arms * cases[k][1] / statistics.median(v) for k, v in times.items()}
    return {
        "scenario": s.name,
        "arms": arms,
        "steps_per_arm": steps,
        "sync_steps_per_arm": sync_steps,
        "threads": vec.arms.threads,
        "repeats": repeats,
        "env_steps_per_s": rate,
        "seconds": {k: [min(v), statistics.median(v), max(v)] for k, v in times.items()},
        "ratios": {
            "batched_numpy_pd / builtin_pd": rate["batched_numpy_pd"] / rate["builtin_pd"],
            "vector_env / sync_vector_env": rate["vector_env"] / rate["sync_vector_env"],
        },
        "load_average_1min": [min(load), max(load)],
        "cores": os.cpu_count(),
    }


def format_vector_report(r: dict) -> str:
    labels = {
        "batched_numpy_pd": "numpy PD, batched protocol",
        "builtin_pd": "built-in PD, simulate_batch",
        "vector_env": "TrackingVectorEnv, numpy policy",
        "sync_vector_env": "SyncVectorEnv(TrackingEnv)",
    }
    lines = [
        f"scenario {r['scenario']} with PD: {r['arms']} arms x {r['steps_per_arm']} steps "
        f"(SyncVectorEnv: {r['sync_steps_per_arm']}), {r['threads']} thread(s) in C, "
        f"median of {r['repeats']}",
        f"load average (1 min) {r['load_average_1min'][0]:.1f}-{r['load_average_1min'][1]:.1f} "
        f"on {r['cores']} cores",
        "",
        f"{'case':<34} {'env-steps/s':>12}",
    ]
    for key, label in labels.items():
        lines.append(f"{label:<34} {r['env_steps_per_s'][key]:>12,.0f}")
    lines.append("")
    for key, value in r["ratios"].items():
        lines.append(f"  {key:<32} {value:7.2f}")
    return "\n".join(lines)
