"""``ioc-mujoco bench``: the closed loop against MuJoCo itself, side by side in one process.

On the same compiled model and the same number of physics steps:
(a) ``mujoco.rollout`` open loop with constant controls (MuJoCo's own C loop);
(b) a Python loop of ``mj_step``;
(c) the full closed loop (identifier + controller + physics), no logging;
(d) the same with MCAP + Rerun logging, each repeat to a new temporary folder (as a run into a
    new ``--out``: clearing an earlier run's files is not part of a run's cost);
(c) and (d) as ``ioc-mujoco run`` runs them: the summary streamed, no per-step arrays kept;
plus the Python reference engine and inline (same-thread) sinks for comparison, and a batched
section: ``simulate_batch`` of B arms against a batched ``mujoco.rollout`` of the same B x steps
on all cores. Times are per 1 ms control step, median and range over repeats; the ratios are
what to compare across machines.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from .. import api
from ..batch import simulate_batch
from ..errors import UserError
from ..plants.mujoco_arm import MujocoArm

WINDOW = ["evaluation.window=[0.0, inf]"]  # any duration, even a short quick one


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _stats(times: list[float], steps: int, sim_s: float) -> dict:
    per = [t / steps * 1e6 for t in times]
    return {
        "us_per_step": statistics.median(per),
        "us_min": min(per),
        "us_max": max(per),
        "real_time_factor": sim_s / statistics.median(times),
        "repeats": len(times),
    }


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def run_bench(
    scenario: str = "default",
    duration: float | None = None,
    repeats: int = 5,
    batch: int = 256,
    batch_duration: float | None = None,
    batch_repeats: int = 3,
    threads: int | None = None,
) -> dict:
    s = api.resolve(scenario, duration=duration, overrides=WINDOW)
    steps = s.steps
    probe = api.simulate(s)  # also warms up: the C engine is built on first use
    if probe.steps != steps:
        raise UserError(
            f"bench: scenario {s.name} stops at step {probe.steps} of {steps} "
            f"({'diverged' if probe.diverged_at is not None else 'ended early'}); "
            "benchmark a scenario that runs to its end"
        )
    arm = MujocoArm(s)
    m, d = arm.model, arm.data
    sub = arm.n_substeps
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)
    ctrl = np.full((1, steps * sub, m.nu), 0.1)
    out_state = np.empty((1, steps * sub, state0.size))

    def a():
        rollout.rollout(m, d, state0[None], ctrl, state=out_state)

    def b():
        arm.reset()
        d.ctrl[:] = 0.1
        for _ in range(steps):
            mujoco.mj_step(m, d, sub)

    tmp = Path(tempfile.mkdtemp(prefix="ioc-bench-"))
    folders: list[Path] = []

    def logged(**kw):
        def run():
            folders.append(tmp / f"run-{len(folders)}")
            api.simulate(s, out=folders[-1], keep="none", **kw)

        return run

    cases = {
        "a_rollout": a,
        "b_python_mj_step": b,
        # as `ioc-mujoco run` does them: no per-step arrays kept (the logs hold them)
        "c_closed_loop": lambda: api.simulate(s, keep="none"),
        "d_closed_loop_logged": logged(),
        "d_inline_sinks": logged(background_sinks=False),
        "c_python_engine": lambda: api.simulate(s, engine="python", keep="none"),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    sizes = {}
    try:
        for _ in range(repeats):  # interleaved, so that drifts of the machine hit every case alike
            for key, fn in cases.items():
                times[key].append(_timed(fn))
                if key == "d_closed_loop_logged":
                    sizes = {f: (folders[-1] / f).stat().st_size for f in ("run.mcap", "run.rrd")}
                for folder in folders:  # between the timed calls
                    shutil.rmtree(folder, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    sim_s = steps * s.control.period
    res = {k: _stats(v, steps, sim_s) for k, v in times.items()}
    med = {k: v["us_per_step"] for k, v in res.items()}
    ratios = {
        "a/b": med["a_rollout"] / med["b_python_mj_step"],
        "a/c": med["a_rollout"] / med["c_closed_loop"],
        "a/d": med["a_rollout"] / med["d_closed_loop_logged"],
        "a/d_inline": med["a_rollout"] / med["d_inline_sinks"],
        "d/c (logging overhead)": med["d_closed_loop_logged"] / med["c_closed_loop"],
        "c_python/c": med["c_python_engine"] / med["c_closed_loop"],
    }
    report = {
        "scenario": s.name,
        "integrator": s.plant.integrator,
        "timestep_s": s.plant.timestep,
        "substeps": sub,
        "steps": steps,
        "single": res,
        "ratios": ratios,
        "log_sizes_bytes": sizes,
    }
    if batch:
        report["batch"] = _bench_batch(s, m, batch, batch_duration, batch_repeats, threads)
    report["machine"] = {
        "cpu": _cpu_name(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }
    return report


def _bench_batch(s, m, batch, batch_duration, repeats, threads) -> dict:
    threads = threads or os.cpu_count() or 1
    sb = api.resolve(s, duration=batch_duration) if batch_duration else s
    steps = sb.steps
    sub = round(sb.control.period / sb.plant.timestep)
    arm = MujocoArm(sb)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(arm.model, arm.data, state0, spec)
    datas = [mujoco.MjData(arm.model) for _ in range(threads)]
    ctrl = np.full((1, steps * sub, m.nu), 0.1)
    out_state = np.empty((batch, steps * sub, state0.size))
    scenarios = [sb] * batch

    def roll():
        rollout.rollout(arm.model, datas, np.tile(state0, (batch, 1)), ctrl, state=out_state)

    def ours():
        simulate_batch(scenarios, threads=threads, keep_arrays=False)

    t_roll, t_ours = [], []
    for _ in range(repeats):
        t_roll.append(_timed(roll))
        t_ours.append(_timed(ours))
    env_steps = batch * steps
    rate = lambda ts: env_steps / statistics.median(ts)  # noqa: E731
    return {
        "arms": batch,
        "steps_per_arm": steps,
        "threads": threads,
        "rollout_env_steps_per_s": rate(t_roll),
        "closed_loop_env_steps_per_s": rate(t_ours),
        "rollout_s": [min(t_roll), statistics.median(t_roll), max(t_roll)],
        "closed_loop_s": [min(t_ours), statistics.median(t_ours), max(t_ours)],
        "ratio": rate(t_ours) / rate(t_roll),
    }


def format_report(r: dict) -> str:
    labels = {
        "a_rollout": "(a) mujoco.rollout, open loop",
        "b_python_mj_step": "(b) Python loop of mj_step",
        "c_closed_loop": "(c) closed loop, no logging",
        "d_closed_loop_logged": "(d) closed loop + MCAP + Rerun",
        "d_inline_sinks": "    (d) with sinks inline",
        "c_python_engine": "    (c) Python reference engine",
    }
    lines = [
        f"scenario {r['scenario']}: {r['steps']} control steps of 1 ms, "
        f"{r['integrator']} at {r['timestep_s'] * 1e3:g} ms ({r['substeps']} substep(s))",
        f"machine: {r['machine']['cpu']}, {r['machine']['cores']} cores; "
        f"mujoco {r['machine']['mujoco']}, Python {r['machine']['python']}",
        "",
        f"{'case':<34} {'us/step':>9} {'range':>15} {'RTF':>8}",
    ]
    for key, label in labels.items():
        v = r["single"][key]
        rng = f"{v['us_min']:.2f}-{v['us_max']:.2f}"
        lines.append(
            f"{label:<34} {v['us_per_step']:>9.2f} {rng:>15} {v['real_time_factor']:>8.0f}"
        )
    lines.append("")
    for key, value in r["ratios"].items():
        lines.append(f"  {key:<24} {value:6.2f}")
    sizes = r["log_sizes_bytes"]
    lines.append(
        f"  logs of one run: run.mcap {sizes['run.mcap'] / 1e6:.1f} MB, "
        f"run.rrd {sizes['run.rrd'] / 1e6:.1f} MB"
    )
    if "batch" in r:
        b = r["batch"]
        lines += [
            "",
            f"batched: {b['arms']} arms x {b['steps_per_arm']} steps on {b['threads']} threads",
            f"  mujoco.rollout (open loop)   {b['rollout_env_steps_per_s']:>12,.0f} env-steps/s",
            f"  simulate_batch (closed loop) {b['closed_loop_env_steps_per_s']:>12,.0f} "
            "env-steps/s",
            f"  ratio closed/open            {b['ratio']:>12.2f}",
        ]
    return "\n".join(lines)


def main_bench(args) -> int:
    if getattr(args, "vector", False):
        from .bench_vector import format_vector_report, run_vector_bench

        if args.arms < 1:
            raise UserError("bench: --arms must be >= 1")
        report = run_vector_bench(
            scenario=args.scenario,
            arms=args.arms,
            duration=args.duration or 5.0,
            repeats=args.repeats,
        )
        print(json.dumps(report, indent=2) if args.json else format_vector_report(report))
        return 0
    report = run_bench(
        scenario=args.scenario,
        duration=args.duration,
        repeats=args.repeats,
        batch=args.batch,
        batch_duration=args.batch_duration,
        batch_repeats=args.batch_repeats,
    )
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0
