"""Peak memory (RSS) of CLI runs of several durations, both logs on, each in its own process,
and of the replay and the plot of each run's log.

    python experiments/peak_rss.py [--durations 60 600 3600] [--scenario default] [--out runs/rss]

Each run is ``ioc-mujoco run --scenario S --duration D --out OUT/D --overwrite``, then
``ioc-mujoco replay OUT/D/run.mcap`` and ``ioc-mujoco plot OUT/D/run.mcap``; a peak resident
set is the child's ``ru_maxrss``. Printed: the peaks, the log sizes and the run's peak relative
to the first.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def peak(cmd: list[str]) -> tuple[float | None, str]:
    """The peak RSS (MB) of one child process, and its stderr when it failed."""
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak, not the max of all
        err.seek(0)
        if os.waitstatus_to_exitcode(status) != 0:
            return None, err.read().strip()
    return usage.ru_maxrss * 1024 / 1e6, ""  # ru_maxrss is in KiB on Linux; MB are 10^6 bytes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 600.0, 3600.0])
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--out", type=Path, default=Path("runs/rss"))
    args = ap.parse_args()
    first = None
    cli = [sys.executable, "-m", "ioc_mujoco"]
    print(
        f"{'duration (s)':>12} {'run RSS (MB)':>13} {'run.mcap (MB)':>14} {'run.rrd (MB)':>13}"
        f" {'RSS / first':>11} {'replay RSS':>11} {'plot RSS':>9}"
    )
    for d in args.durations:
        out = args.out / f"{d:g}"
        rss, why = peak(
            cli
            + [
                "run",
                "--scenario",
                args.scenario,
                "--duration",
                f"{d:g}",
                "--out",
                str(out),
                "--overwrite",
            ]
        )
        if rss is None:
            print(f"run of {d:g} s failed: {why}")
            continue
        first = first or rss
        replay, _ = peak(cli + ["replay", str(out / "run.mcap"), "--rrd", str(out / "replay.rrd")])
        plot, _ = peak(cli + ["plot", str(out / "run.mcap"), "-o", str(out / "fig.png")])

        def size(name, out=out):
            return (out / name).stat().st_size / 1e6

        def mb(x):
            return "failed" if x is None else f"{x:.0f}"

        print(
            f"{d:>12g} {rss:>13.0f} {size('run.mcap'):>14.1f} {size('run.rrd'):>13.1f}"
            f" {rss / first:>11.2f} {mb(replay):>11} {mb(plot):>9}"
        )


if __name__ == "__main__":
    main()
