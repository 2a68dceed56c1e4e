"""The cost of the Python engine's per-step look at the stop flag, as a ratio of two runs taken
side by side in one process: ``PyEngine.run_block`` as shipped, and the same source with the
look compiled out.

    python experiments/stop_check_cost.py
    python experiments/stop_check_cost.py [--kind pd] [--duration 2] [--repeats 9]

A built-in controller in the Python engine (``engine="python"``) is the cheapest step there is,
so the look's share of it is the largest. Printed: µs per step with and without, and the ratio
of the fastest of each.
"""

from __future__ import annotations

import argparse
import inspect
import textwrap
import time


def loops():
    """``PyEngine`` subclasses whose ``run_block`` is compiled from its source with, and
    without, the per-step look."""
    from ioc_mujoco.run import engine

    src = textwrap.dedent(inspect.getsource(engine.PyEngine.run_block))
    if "if flag.set:" not in src:
        raise RuntimeError("PyEngine.run_block has no per-step look at the stop flag")
    out = []
    for text in (src, src.replace("if flag.set:", "if False:")):
        ns = dict(vars(engine))
        exec(compile(text, engine.__file__, "exec"), ns)
        out.append(type("Engine", (engine.PyEngine,), {"run_block": ns["run_block"]}))
    return out


def measure(kind: str = "pd", duration: float = 2.0, repeats: int = 9) -> dict:
    from ioc_mujoco import api
    from ioc_mujoco.plants import make_plant
    from ioc_mujoco.run.engine import run_arm
    from ioc_mujoco.run.rows import RowLayout

    s = api.resolve("default", duration=duration, overrides=[f"control.kind={kind}"])

    def once(engine) -> float:
        plant = make_plant(s)
        ctl = api.build_controller(s, plant)
        arms = engine([plant], [s], [ctl], RowLayout.of(s.n_joints, ctl.columns()))
        t = time.perf_counter()
        run_arm(arms, 0)
        return time.perf_counter() - t

    flagged, bare = loops()
    with_look, without = [], []
    for _ in range(repeats):  # interleaved: both see the same load of the machine
        with_look.append(once(flagged))
        without.append(once(bare))
    return {
        "kind": kind,
        "steps": s.steps,
        "us_with": 1e6 * min(with_look) / s.steps,
        "us_without": 1e6 * min(without) / s.steps,
        "ratio": min(with_look) / min(without),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", default="pd")
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--repeats", type=int, default=9)
    a = p.parse_args()
    m = measure(a.kind, a.duration, a.repeats)
    print(
        f"{m['kind']}: {m['us_with']:.2f} µs a step with the look, {m['us_without']:.2f} "
        f"without; ratio {m['ratio']:.3f} ({m['steps']} steps, fastest of {a.repeats})"
    )


if __name__ == "__main__":
    main()
