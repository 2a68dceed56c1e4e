"""Where the logged run's time goes: ``ioc-mujoco bench``'s (a), (c) and (d) beside variants of
(d), side by side in one process, and the MCAP compressors on the run's own chunks.

    python experiments/bench_logging.py [--repeats 9]
    python experiments/bench_logging.py --five   # a/d of five `ioc-mujoco bench` invocations

Variants of (d), each the default 20 s run to a temporary folder: MCAP only, Rerun only, no
/tf (to price it: the real sinks always write it), zstd level 1 instead of -3, the poses
computed by the Python loop of mj_kinematics instead of kernel/kinematics.c, both of these,
the Rerun columns sent once per 20,000 steps instead of every 6000 (``rerun_sink.FLUSH_STEPS``),
and the sinks on the loop's thread instead of a writer thread. The
machine's load average is printed with the figures: on a shared machine, the ratios taken side
by side are what count.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import zstandard
from mujoco import rollout

from ioc_mujoco import api
from ioc_mujoco.logs import kinematics, mcap_sink, mcap_writer, rerun_sink
from ioc_mujoco.plants.mujoco_arm import MujocoArm
from ioc_mujoco.tools.bench import WINDOW


def _patched(obj, name, value, fn):
    def run():
        old = getattr(obj, name)
        setattr(obj, name, value)
        try:
            fn()
        finally:
            setattr(obj, name, old)

    return run


def breakdown(repeats: int) -> None:
    s = api.resolve("default", overrides=WINDOW)
    arm = MujocoArm(s)
    m, d = arm.model, arm.data
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)
    ctrl = np.full((1, s.steps * arm.n_substeps, m.nu), 0.1)
    out_state = np.empty((1, s.steps * arm.n_substeps, state0.size))
    tmp = Path(tempfile.mkdtemp(prefix="ioc-logging-"))
    api.simulate(s, keep="none")  # the kernel is built on first use

    folders: list[Path] = []  # each logged run to a new folder, cleared between timed calls

    def logged(name, **kw):
        def run():
            folders.append(tmp / f"{name}-{len(folders)}")
            api.simulate(s, out=folders[-1], keep="none", **kw)

        return run

    cases = {
        "(a) mujoco.rollout": lambda: rollout.rollout(m, d, state0[None], ctrl, state=out_state),
        "(c) closed loop, no logs": lambda: api.simulate(s, keep="none"),
        "(d) MCAP + Rerun": logged("d"),
        "(d) MCAP only": logged("m", rrd=False),
        "(d) Rerun only": logged("r", mcap=False),
        "(d) without /tf": _patched(mcap_sink.McapSink, "_write_tf", lambda *a: None, logged("t")),
        "(d) zstd level 1": _patched(mcap_sink, "ZSTD_LEVEL", 1, logged("z")),
        "(d) poses in Python": _patched(kinematics, "compiled", lambda: None, logged("p")),
        "(d) both: zstd 1, Python": _patched(
            mcap_sink, "ZSTD_LEVEL", 1, _patched(kinematics, "compiled", lambda: None, logged("b"))
        ),
        "(d) Rerun sent every 20,000 steps": _patched(
            rerun_sink, "FLUSH_STEPS", 20000, logged("f")
        ),
        "(d) sinks inline": logged("i", background_sinks=False),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    load = [os.getloadavg()[0]]
    for _ in range(repeats):  # interleaved: drifts of the machine hit every case alike
        for key, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
            for folder in folders:
                shutil.rmtree(folder, ignore_errors=True)
        load.append(os.getloadavg()[0])
    med = {k: statistics.median(v) for k, v in times.items()}
    a, c = med["(a) mujoco.rollout"], med["(c) closed loop, no logs"]
    print(
        f"default scenario, {s.steps} steps; median of {repeats}; load average "
        f"{min(load):.1f}-{max(load):.1f} on {os.cpu_count()} cores"
    )
    print(f"{'case':<34} {'ms':>8} {'a/x':>6} {'x - c, ms':>10}")
    for key, t in med.items():
        print(f"{key:<34} {t * 1e3:8.1f} {a / t:6.2f} {(t - c) * 1e3:10.1f}")
    compressors(s, tmp)


def compressors(s, tmp: Path) -> None:
    """zstd levels and lz4 on the MCAP chunks of the run (captured as the sink writes them)."""
    chunks: list[bytes] = []
    real = mcap_writer.BlockMcapWriter.__init__

    def capture(self, *args, **kwargs):
        real(self, *args, **kwargs)
        inner = self._compressor

        class Recorder:
            def compress(self, data):
                chunks.append(bytes(data))
                return inner.compress(data)

        self._compressor = Recorder()

    _patched(
        mcap_writer.BlockMcapWriter,
        "__init__",
        capture,
        lambda: api.simulate(s, out=tmp / "c", rrd=False, keep="none"),
    )()
    raw = sum(map(len, chunks))
    print(f"\nMCAP chunks of the run: {len(chunks)}, {raw / 1e6:.2f} MB uncompressed")
    coders = {
        f"zstd level {lv}": zstandard.ZstdCompressor(level=lv).compress for lv in (1, -1, -3, -5)
    }
    try:
        import lz4.frame

        coders["lz4 (frame)"] = lz4.frame.compress
    except ImportError:
        pass
    for name, fn in coders.items():
        t0 = time.perf_counter()
        size = sum(len(fn(c)) for c in chunks)
        print(f"  {name:<14} {(time.perf_counter() - t0) * 1e3:6.1f} ms  {size / 1e6:5.2f} MB")


def five() -> None:
    """a/d of five invocations of `ioc-mujoco bench --batch 0`, one after the other."""
    cli = [sys.executable, "-m", "ioc_mujoco", "bench", "--batch", "0", "--json"]
    ratios = []
    for i in range(5):
        before = os.getloadavg()[0]
        done = subprocess.run(cli, capture_output=True, text=True, check=True)
        ratios.append(json.loads(done.stdout)["ratios"]["a/d"])
        print(
            f"invocation {i + 1}: a/d {ratios[-1]:.2f} (load average {before:.1f} "
            f"-> {os.getloadavg()[0]:.1f})"
        )
    print(f"median a/d {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--five", action="store_true")
    args = parser.parse_args()
    five() if args.five else breakdown(args.repeats)
