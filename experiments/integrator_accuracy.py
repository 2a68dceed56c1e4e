"""How much each MuJoCo integrator at the 1 ms control period departs from a fine reference.

The arm is driven open loop by the torque history of the default closed-loop run (so the
excitation is the one that matters), from Table I's initial state, for the run's 20 s. The
reference is RK4 at 10 us (100 substeps per period, torque held). Prints a markdown table:
max and RMS joint-angle error over the run, and the cost per 1 ms step relative to RK4.

    python experiments/integrator_accuracy.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

import ioc_mujoco
from ioc_mujoco.plants import make_plant


def rollout(scenario, u: np.ndarray) -> tuple[np.ndarray, float]:
    plant = make_plant(scenario)
    q = np.empty((len(u) + 1, 2))
    q[0] = plant.state()[0]
    start = time.perf_counter()
    for k, uk in enumerate(u.tolist()):
        plant.step(uk)
        q[k + 1] = plant.state()[0]
    return q, (time.perf_counter() - start) / len(u)


def main() -> None:
    run = ioc_mujoco.simulate("default")
    u = run.u[:-1]
    base = run.scenario
    fine = ioc_mujoco.load(base.to_dict(), {"plant.timestep": 1e-5, "plant.integrator": "RK4"})
    q_ref, _ = rollout(fine, u)
    print(f"MuJoCo {mujoco.__version__}; {len(u)} steps of 1 ms; reference: RK4 at 10 us\n")
    print("| plant / integrator at 1 ms | max abs error (rad) | RMS error (rad) | cost vs RK4 |")
    print("|---|---|---|---|")
    rows, t_rk4 = [], None
    for name in ("RK4", "implicitfast", "implicit", "Euler", "eq36"):
        over = {"plant.kind": "euler"} if name == "eq36" else {"plant.integrator": name}
        q, dt = rollout(ioc_mujoco.load(base.to_dict(), over), u)
        t_rk4 = dt if name == "RK4" else t_rk4
        err = q - q_ref
        rows.append((name, np.abs(err).max(), np.sqrt(np.mean(err**2)), dt))
    for name, mx, rms, dt in rows:
        label = "paper's explicit Euler, eq. (36)" if name == "eq36" else f"MuJoCo {name}"
        print(f"| {label} | {mx:.2e} | {rms:.2e} | {dt / t_rk4:.2f} |")


if __name__ == "__main__":
    main()
