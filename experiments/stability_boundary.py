"""Where the paper's joint 1 goes unstable: sweep x = w'2^2 Pbar22 around the bound 2.

Setup: the paper scenario (K1 = diag(90, 1), fast EKF), P1 = p [[1, 0.5], [0.5, 1]] so that
x1 = 64 p, no torque limits, 10 s, RMS error over [5, 10] s, on both plants.

    python experiments/stability_boundary.py
"""

from __future__ import annotations

import math

import ioc_mujoco


def main() -> None:
    print("| x1 = w'2^2 Pbar22 | plant | diverged | RMS error joint 1 (mrad) | joint 2 (mrad) |")
    print("|---|---|---|---|---|")
    for x in (1.0, 1.28, 1.6, 1.79, 1.92, 2.05, 2.18, 2.56, 3.2, 6.4, 12.8):
        p = x / 64.0
        for plant in ("euler", "mujoco"):
            over = {
                "plant.kind": plant,
                "duration": 10.0,
                "plant.torque_limit": [math.inf, math.inf],
                "control.P": [[[p, p / 2], [p / 2, p]], [[0.02, 0.01], [0.01, 0.02]]],
            }
            s = ioc_mujoco.simulate("paper", overrides=over).summary
            div = f"yes, step {s['diverged_at_step']}" if s["diverged"] else "no"
            e1, e2 = (f"{v * 1e3:.2f}" if v == v else "—" for v in s["rms_error_rad"])
            print(f"| {x:.2f} | {plant} | {div} | {e1} | {e2} |")


if __name__ == "__main__":
    main()
