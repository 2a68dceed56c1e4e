"""Every controller on every arm of the open testbed, each scenario derived by ``--model``.

    python scripts/arm_study.py [--duration 20] [--base default] [--bandwidth 20]

Prints, per arm and controller, the RMS tracking error over the evaluation window (largest
joint and mean over joints, mrad), the largest torque relative to its limit, and whether the
run diverged. The arms: the shipped seven-joint arm and the convention files of tests/data/arms.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ioc_mujoco import api
from ioc_mujoco.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
ARMS = {
    "seven_joint_arm (7 hinges, gravity, mesh)": "seven_joint_arm",
    "reacher_gear (gear 200, passive slides)": str(ROOT / "tests/data/arms/reacher_gear.xml"),
    "included (<include>, 3 links)": str(ROOT / "tests/data/arms/included.xml"),
    "vertical (gravity in the plane)": str(ROOT / "tests/data/arms/vertical.xml"),
    "servo (5 servos -> torque)": str(ROOT / "tests/data/arms/servo.xml"),
}
KINDS = (
    "inverse_optimal",
    "pd",
    "pid",
    "computed_torque",
    "slotine_li",
    f"{ROOT / 'examples' / 'sliding_mode.py'}:SlidingMode",
)  # a user's controller


def run(model: str, kind: str, base: str, duration: float, bandwidth: float) -> dict:
    try:
        s = api.resolve(
            base,
            duration=duration,
            overrides=[f'control.kind="{kind}"'],
            model=model,
            bandwidth=bandwidth,
        )
        r = api.simulate(s, keep="none")
    except UserError as exc:
        return {"error": str(exc).split(": ")[-1]}
    rms = np.array([np.nan if v is None else v for v in r.summary["rms_error_rad"]], float)
    return {
        "max": float(np.nanmax(rms)) * 1e3,
        "mean": float(np.nanmean(rms)) * 1e3,
        "diverged": r.summary["diverged"],
        "n": s.n_joints,
    }


def main() -> None:
    from ioc_mujoco.logs.mcap_sink import versions

    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--base", default="default", help="the base scenario (--scenario)")
    ap.add_argument("--bandwidth", type=float, default=20.0, help="the design's w, rad/s")
    args = ap.parse_args()
    print(
        f"RMS error over [5, {args.duration:g}] s, mrad: largest joint / mean of joints; "
        f"base scenario {args.base}, design bandwidth {args.bandwidth:g} rad/s"
    )
    head = "| arm | " + " | ".join(k.rpartition("/")[2] for k in KINDS) + " |"
    print(head)
    print("|---" * (len(KINDS) + 1) + "|")
    for label, model in ARMS.items():
        cells = []
        for kind in KINDS:
            out = run(model, kind, args.base, args.duration, args.bandwidth)
            if "error" in out:
                cells.append("refused")
            elif out["diverged"] or not math.isfinite(out["max"]):
                cells.append("diverged")
            else:
                cells.append(f"{out['max']:.3g} / {out['mean']:.3g}")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
