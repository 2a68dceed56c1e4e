"""What a Slotine-Li regressor from MuJoCo's inverse dynamics would cost per control period.

    python experiments/sl_regressor.py [--model seven_joint_arm] [--repeats 2000]

MuJoCo's inverse dynamics are linear in each moving body's ten inertial parameters (m, m c, and
the inertia about the body's origin), tau = Y(q, dq, ddq) theta + tau_0. MuJoCo exposes no Y:
built from ``mj_inverse`` by that linearity, one column per parameter, it takes
10 n_bodies + 1 evaluations per control period. This times one ``mj_inverse`` and one plant
step of the arm, side by side in one process, and prints that cost relative to the plant's.
"""

from __future__ import annotations

import argparse
import time

import mujoco

from ioc_mujoco import api
from ioc_mujoco.plants.mujoco_arm import MujocoArm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="seven_joint_arm")
    ap.add_argument("--repeats", type=int, default=2000)
    args = ap.parse_args()
    arm = MujocoArm(api.resolve("default", model=args.model))
    m, d = arm.model, arm.data
    bodies = [b for b in range(1, m.nbody) if m.body_weldid[b] != 0 and m.body_mass[b] > 0]
    calls = 10 * len(bodies) + 1
    times = {"inverse": [], "step": []}
    for _ in range(5):  # interleaved rounds, the median of each: a fair ratio on a busy machine
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            mujoco.mj_inverse(m, d)
        times["inverse"].append((time.perf_counter() - t0) / args.repeats)
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            mujoco.mj_step(m, d, arm.n_substeps)
        times["step"].append((time.perf_counter() - t0) / args.repeats)
    inv, step = (sorted(v)[2] for v in times.values())
    print(
        f"{args.model}: {len(bodies)} moving bodies, {10 * len(bodies)} inertial parameters; "
        f"mj_inverse {inv * 1e6:.2f} us, plant period {step * 1e6:.2f} us: a regressor of "
        f"{calls} mj_inverse calls costs {calls * inv / step:.0f} plant periods per period"
    )


if __name__ == "__main__":
    main()
