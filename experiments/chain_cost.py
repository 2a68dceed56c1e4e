"""What the lab chain costs a step of the C engine, against the ideal chain, side by side.

    python experiments/chain_cost.py [--duration 20] [--repeats 7]

Per controller kind (a shipped tuned scenario of each): one run without logs or arrays
(``simulate(keep="none")``) with the ideal chain and one with ``--chain lab``, interleaved
over the repeats so that the machine's drifts hit both alike; printed: µs per step of the
fastest of each, and their ratio. The lab chain runs all its stages but the motor: the
encoder, the filtered difference, one period of command delay and the first-order drive.
"""

from __future__ import annotations

import argparse
import time

from ioc_mujoco import api

# a tuned scenario of each kind that runs its 20 s under the lab chain (tuned_pd diverges there)
TUNED = ("tuned", "tuned_pd_robust", "tuned_pid", "tuned_ct", "tuned_sl")


def measure(name: str, duration: float, repeats: int) -> tuple[float, float]:
    ideal = api.resolve(name, duration=duration)
    lab = api.resolve(name, duration=duration, overrides=['chain="lab"'])
    times: dict[str, list[float]] = {"ideal": [], "lab": []}
    for _ in range(repeats):
        for label, s in (("ideal", ideal), ("lab", lab)):
            start = time.perf_counter()
            r = api.simulate(s, keep="none", engine="c")
            times[label].append(time.perf_counter() - start)
            if r.steps != s.steps:
                raise SystemExit(f"chain_cost: {name} ({label}) stopped at step {r.steps}")
    return 1e6 * min(times["ideal"]) / ideal.steps, 1e6 * min(times["lab"]) / lab.steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--repeats", type=int, default=7)
    a = p.parse_args()
    print("| scenario | ideal (µs/step) | lab (µs/step) | lab / ideal |")
    print("|---|---|---|---|")
    for name in TUNED:
        ideal, lab = measure(name, a.duration, a.repeats)
        print(f"| {name} | {ideal:.2f} | {lab:.2f} | {lab / ideal:.3f} |")


if __name__ == "__main__":
    main()
