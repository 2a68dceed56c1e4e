"""What the SHA-256 digests of a run's logs cost, against the run itself, in one process.

    python experiments/digest_cost.py --duration 20

Runs the default scenario once with both logs (its wall time includes the digests that
summary.json records), then times, best of 5:
- the digests of run.mcap and run.rrd as the run computes them (``logs.digests``, read in
  1 MiB pieces; the files were just written, so they are read from the page cache, as in
  the run);
- ``ioc-mujoco verify`` of the folder (the digests again, the MCAP CRCs, ``rerun rrd verify``).
Prints each as seconds and as a fraction of the run's wall time. Then flips one random bit of
run.rrd, ``--flips`` times (seeded), and counts the copies that ``rerun rrd verify`` passes and
those whose digest still matches.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from pathlib import Path

import ioc_mujoco
from ioc_mujoco.logs import digests
from ioc_mujoco.tools.verify import rerun_command, rrd_problem, verify


def best(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--flips", type=int, default=40, help="flipped copies of run.rrd (0: none)")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="ioc-digest-"))
    start = time.perf_counter()
    ioc_mujoco.simulate("default", duration=args.duration, out=out, keep="none")
    run = time.perf_counter() - start
    names = digests.run_files(out)
    size = sum((out / n).stat().st_size for n in names)
    digest = best(lambda: digests.digests(out, names))
    check = best(lambda: verify(out))
    print(f"run ({args.duration:g} s simulated, both logs, digests included): {run:.3f} s")
    print(
        f"SHA-256 of {' and '.join(names)} ({size / 1e6:.1f} MB): {digest * 1e3:.1f} ms "
        f"({100 * digest / run:.2f} % of the run)"
    )
    print(f"ioc-mujoco verify of the folder: {check * 1e3:.1f} ms ({100 * check / run:.2f} %)")
    rerun = rerun_command()
    if not args.flips or rerun is None:
        return
    original, flipped = (out / "run.rrd").read_bytes(), out / "flipped.rrd"
    recorded = digests.digests(out, ["run.rrd"])["run.rrd"]["sha256"]
    rng = random.Random(0)
    passed = same = 0
    for _ in range(args.flips):
        data = bytearray(original)
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        flipped.write_bytes(data)
        passed += rrd_problem(flipped, rerun) is None
        same += digests.sha256(flipped)[0] == recorded
    print(
        f"{args.flips} copies of run.rrd with one bit flipped: {passed} pass rerun rrd verify, "
        f"{same} match the recorded digest"
    )


if __name__ == "__main__":
    main()
