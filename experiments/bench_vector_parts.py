"""Where a period of ``TrackingVectorEnv`` goes: its C step (physics, observation) against the
rest (numpy on the caller's thread), beside Gymnasium's ``SyncVectorEnv`` over ``TrackingEnv``,
the cases of ``ioc-mujoco bench --vector`` (docs/results/vector_speed.md).

    python experiments/bench_vector_parts.py [--arms 64] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

from gymnasium.vector import SyncVectorEnv

from ioc_mujoco import api
from ioc_mujoco.env import TrackingEnv, TrackingVectorEnv
from ioc_mujoco.tools.bench_vector import PD_OVERRIDES, NumpyPD, _drive, _policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    s = api.resolve("default", duration=5.0, overrides=PD_OVERRIDES)
    act = _policy(NumpyPD(s.control.kp, s.control.kd), s.n_joints)
    B = args.arms
    vec = TrackingVectorEnv(num_envs=B, scenario=s, actions="torque")
    sync = SyncVectorEnv([lambda: TrackingEnv(s, actions="torque") for _ in range(B)])
    arms, in_c = vec.arms, [0.0]
    into_c = arms.act  # the env's one call into C a period: torques, physics, observation

    def timed(*args):
        t0 = time.perf_counter()
        try:
            return into_c(*args)
        finally:
            in_c[0] += time.perf_counter() - t0

    arms.act = timed
    sync_steps = s.steps // 10
    for _ in range(args.repeats):
        in_c[0] = 0.0
        t0 = time.perf_counter()
        _drive(vec, act, s.steps)
        tv = time.perf_counter() - t0
        t0 = time.perf_counter()
        _drive(sync, act, sync_steps)
        ts = time.perf_counter() - t0
        rv, rs = B * s.steps / tv, B * sync_steps / ts
        print(
            f"TrackingVectorEnv {rv:,.0f}/s: C step {in_c[0] / s.steps * 1e6:.0f} us a period, "
            f"the rest {(tv - in_c[0]) / s.steps * 1e6:.0f} us; SyncVectorEnv {rs:,.0f}/s "
            f"({1e6 / rs:.1f} us an env-step); ratio {rv / rs:.2f}"
        )
    vec.close()
    sync.close()


if __name__ == "__main__":
    main()
