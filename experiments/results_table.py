"""The results table of docs/results/reproduction.md: paper vs default scenario, on both plants.

    python experiments/results_table.py

Each row is also one CLI command, printed in the last column.
"""

from __future__ import annotations

import ioc_mujoco


def fmt(values, scale=1e3):
    return " / ".join("—" if v != v else f"{v * scale:.2f}" for v in values)


def main() -> None:
    from ioc_mujoco.logs.mcap_sink import versions

    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    print(
        "| scenario | plant | RMS error joint 1 / 2 (mrad), [5, 20] s | max abs torque (N m) "
        "| steps where (10) fails | diverged | command |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in ("paper", "default"):
        for plant in ("mujoco", "euler"):
            s = ioc_mujoco.simulate(name, overrides={"plant.kind": plant}).summary
            div = f"yes, step {s['diverged_at_step']}" if s["diverged"] else "no"
            cmd = f"`ioc-mujoco run --scenario {name} --set plant.kind={plant}`"
            print(
                f"| {name} | {plant} | {fmt(s['rms_error_rad'])} "
                f"| {fmt(s['max_abs_torque_nm'], 1)} "
                f"| {s['passivity_violations']} of {s['steps']} | {div} | {cmd} |"
            )


if __name__ == "__main__":
    main()
