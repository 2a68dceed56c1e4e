"""Per controller kind: the C engine's cost per step, and the sweep's throughput.

    python experiments/sweep_throughput.py [--runs 192] [--duration 20]

First, one run of each kind's tuned scenario without logs (median of 3), in us per step and as
a ratio to the neural controller's. Then, for each kind, the same runs (the kind's tuned
scenario from different initial joint-1 angles) go once through ``simulate_batch`` and once
through ``ioc-mujoco sweep``'s machinery (spec
parsing, per-run resolution, CSV, final ordering and plot included), in one process, one after
the other. Printed: env-steps/s of each and their ratio.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import ioc_mujoco
from ioc_mujoco.tools.sweep import sweep

KINDS = {
    "inverse_optimal": "tuned",
    "pd": "tuned_pd",
    "pid": "tuned_pid",
    "computed_torque": "tuned_ct",
    "slotine_li": "tuned_sl",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=192)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    q1 = np.linspace(0.6, 1.0, args.runs)
    ioc_mujoco.simulate("default", duration=1.0, overrides=["evaluation.window=[0, inf]"])  # build
    with tempfile.TemporaryDirectory() as tmp:  # warm up: imports and the first plot happen once
        spec = Path(tmp) / "spec.toml"
        spec.write_text(
            'scenario = "default"\nduration = 1.0\n[[case]]\nname = "a"\n'
            '[[case]]\nname = "b"\nset = ["plant.initial_q=[0.9, -1.0]"]\n'
        )
        sweep(spec, Path(tmp) / "out", progress=False)
    single = {}
    for kind, name in KINDS.items():
        times = []
        for _ in range(3):
            r = ioc_mujoco.simulate(name, duration=args.duration, engine="c")
            times.append(r.wall_time_s / r.steps * 1e6)
        single[kind] = sorted(times)[1]
    print("one run, no logs: us per step (ratio to inverse_optimal)")
    for kind, us in single.items():
        print(f"  {kind:<18}{us:8.2f}  ({us / single['inverse_optimal']:.2f})")
    print(f"\n{args.runs} runs of {args.duration:g} s per kind, 2 threads\n")
    print(f"{'kind':<18}{'simulate_batch':>18}{'sweep':>18}{'ratio':>8}")
    for kind, name in KINDS.items():
        sets = [[f"plant.initial_q=[{q:.6f}, -1.0]"] for q in q1]
        scenarios = [ioc_mujoco.load(name, ov + [f"duration={args.duration}"]) for ov in sets]
        steps = sum(s.steps for s in scenarios)
        t0 = time.perf_counter()
        ioc_mujoco.simulate_batch(scenarios, keep_arrays=False)
        batch = steps / (time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            spec = Path(tmp) / "spec.toml"
            cases = "".join(
                f'[[case]]\nname = "q1 {q:.6f}"\nset = ["{ov[0]}"]\n\n'
                for q, ov in zip(q1, sets, strict=True)
            )
            spec.write_text(
                f'name = "throughput"\nscenario = "{name}"\nduration = '
                f'{args.duration}\n[controllers]\n"{kind}" = {{ scenario = '
                f'"{name}" }}\n\n{cases}'
            )
            t0 = time.perf_counter()
            sweep(spec, Path(tmp) / "out", progress=False)
            swept = steps / (time.perf_counter() - t0)
        print(f"{kind:<18}{batch:>14,.0f} /s{swept:>14,.0f} /s{swept / batch:>8.2f}")


if __name__ == "__main__":
    main()
