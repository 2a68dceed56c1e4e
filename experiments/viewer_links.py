"""A run streamed to a real Rerun viewer process, headless, and the viewer's copy checked
against the run's own recording; then the same run with the viewer gone.

    python experiments/viewer_links.py

In a temporary folder it runs, in order (the viewer in the background):

    rerun --serve-grpc --bind 127.0.0.1 --port 9877 --save viewer.rrd
    ioc-mujoco run --duration 2 --out linked --connect 127.0.0.1:9877
    rerun rrd compare linked/run.rrd viewer.rrd

and, the viewer stopped:

    ioc-mujoco run --duration 2 --out unlinked --connect 127.0.0.1:9877

Printed: each command's exit code, how long the second run took to say the viewer is not
there, and that warning.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time

VIEWER = "rerun --serve-grpc --bind 127.0.0.1 --port 9877 --save viewer.rrd"
LINKED = "ioc-mujoco run --duration 2 --out linked --connect 127.0.0.1:9877"
COMPARE = "rerun rrd compare linked/run.rrd viewer.rrd"
UNLINKED = "ioc-mujoco run --duration 2 --out unlinked --connect 127.0.0.1:9877"


def _listening(port: int) -> bool:
    from ioc_mujoco.logs.rerun_log import unreachable

    return unreachable(f"rerun+http://127.0.0.1:{port}/proxy", 0.2) is None


def _stop(viewer: subprocess.Popen) -> None:
    """The viewer's whole process group (its session's), then waits until its port is free."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(viewer.pid, sig)
        except ProcessLookupError:
            break
        deadline = time.monotonic() + 10
        while _listening(9877) and time.monotonic() < deadline:
            time.sleep(0.1)
        if not _listening(9877):
            break
    viewer.wait()


def main() -> int:
    if _listening(9877):
        print("port 9877 is taken: stop what listens there first", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        # its own session: `rerun` may be a launcher whose child is the server
        viewer = subprocess.Popen(
            shlex.split(VIEWER),
            cwd=tmp,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 30
            while not _listening(9877):
                if viewer.poll() is not None or time.monotonic() > deadline:
                    print("the viewer did not start", file=sys.stderr)
                    return 1
                time.sleep(0.1)
            linked = subprocess.run(shlex.split(LINKED), cwd=tmp, capture_output=True)
            print(f"{LINKED}\n  exit {linked.returncode}")
            for _ in range(30):  # the viewer may still be writing its file
                same = subprocess.run(shlex.split(COMPARE), cwd=tmp, capture_output=True)
                if same.returncode == 0:
                    break
                time.sleep(0.5)
            print(f"{COMPARE}\n  exit {same.returncode}")
        finally:
            _stop(viewer)
        start = time.perf_counter()
        gone = subprocess.Popen(
            shlex.split(UNLINKED),
            cwd=tmp,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        warning = next((line for line in gone.stderr if "warning" in line), "").strip()
        said = time.perf_counter() - start
        gone.wait()
        print(
            f"{UNLINKED}\n  exit {gone.returncode}; the warning {said:.1f} s after the command "
            f"started (imports included):\n  {warning}"
        )
        ok = linked.returncode == 0 and same.returncode == 0 and gone.returncode == 0
    return 0 if ok and warning else 1


if __name__ == "__main__":
    sys.exit(main())
