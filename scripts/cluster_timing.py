"""The tiny study's wall time on the local executor and on a Dask cluster of separate processes
on loopback (``dask scheduler`` and N ``dask worker --nthreads 1``), side by side, in one run;
the two reports are compared byte for byte. docs/guide/cluster.md quotes its output.

    python scripts/cluster_timing.py [--workers 2] [--repeat 1]
"""

from __future__ import annotations

import argparse
import filecmp
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = [sys.executable, "-m", "ioc_mujoco", "study", "--model"]
STUDY += [str(ROOT / "tests" / "data" / "arms" / "vertical.xml"), "--set", "duration=6.0"]
STUDY += ["--budget", "tiny", "--kinds", "inverse_optimal", "pd"]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _study(out: Path, *more: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([*STUDY, "--out", str(out), *more], check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each, the fastest kept")
    args = ap.parse_args()
    dask = Path(sys.executable).parent / "dask"
    dask = str(dask) if dask.exists() else shutil.which("dask")
    if dask is None:
        sys.exit("cluster_timing: needs the dask command (pip install 'ioc-mujoco[dask]')")
    from distributed import Client

    port = _port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        try:
            quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
            procs.append(
                subprocess.Popen(
                    [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port)]
                    + ["--no-dashboard"],
                    **quiet,
                )
            )
            for _ in range(args.workers):
                procs.append(
                    subprocess.Popen(
                        [dask, "worker", address, "--nthreads", "1", "--no-nanny"]
                        + ["--no-dashboard"],
                        **quiet,
                    )
                )
            with Client(address, timeout=60) as c:
                c.wait_for_workers(args.workers, timeout=60)
            local = cluster = float("inf")
            for k in range(args.repeat):  # alternated, so that both see the same load
                local = min(local, _study(tmp / f"local{k}"))
                cluster = min(
                    cluster, _study(tmp / f"dask{k}", "--executor", f"dask://{address[6:]}")
                )
            same = all(
                filecmp.cmp(tmp / "local0" / f, tmp / "dask0" / f, shallow=False)
                for f in ("results.csv", "report.md")
            )
        finally:
            for p in procs:
                p.kill()
                p.wait()
    print(f"tiny study (vertical arm, neural and PD), fastest of {args.repeat}:")
    print(f"  local executor:              {local:6.1f} s")
    print(f"  loopback cluster, {args.workers} workers:  {cluster:6.1f} s")
    print(f"  cluster / local:             {cluster / local:6.2f}")
    print(f"  results.csv and report.md byte-identical: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
