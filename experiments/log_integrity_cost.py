"""What the integrity checks of a run's files cost, against the run itself, in one process.

    python experiments/log_integrity_cost.py --duration 60

Runs the default scenario once with both logs, then times (best of 5):
- the CRC-32 of every byte of run.mcap: the data-section CRC (DataEnd) hashes each byte the
  writer writes once, on its writer thread, so this is its cost (the chunk CRCs, over the
  uncompressed records, are older than it);
- the check of run.rrd at close (``rerun_log.rrd_problem``: Rerun's reader finds the footer).
Prints each as seconds and as a fraction of the run's wall time.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import zlib
from pathlib import Path

import ioc_mujoco
from ioc_mujoco.logs.rerun_log import rrd_problem


def best(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="ioc-integrity-"))
    start = time.perf_counter()
    ioc_mujoco.simulate("default", duration=args.duration, out=out, keep="none")
    run = time.perf_counter() - start
    mcap, rrd = (out / "run.mcap").read_bytes(), out / "run.rrd"
    crc = best(lambda: zlib.crc32(mcap))
    check = best(lambda: rrd_problem(rrd))
    print(f"run ({args.duration:g} s simulated, both logs): {run:.3f} s")
    print(
        f"CRC-32 of run.mcap ({len(mcap) / 1e6:.1f} MB): {crc * 1e3:.2f} ms "
        f"({100 * crc / run:.2f} % of the run)"
    )
    print(
        f"check of run.rrd ({rrd.stat().st_size / 1e6:.1f} MB): {check * 1e3:.2f} ms "
        f"({100 * check / run:.3f} % of the run)"
    )


if __name__ == "__main__":
    main()
