"""A time limit on Rerun's calls that wait on its sinks, made on one daemon thread."""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import rerun as rr

from .outdir import LogWriteError

# Rerun 0.41's file sink can wait forever on a writer thread that a full disk has stopped (its
# set_sinks, flush and disconnect all wait for that thread's answer); no call of a healthy
# sink takes more than a second or two, so one that takes this long is taken as that stall
RERUN_WAIT_S = 30.0


class _Waiter:
    """One daemon thread that makes the calls of ``bounded`` (starting a thread for each call
    cost a millisecond or more on a busy machine, three times a run)."""

    def __init__(self):
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._serve, name="ioc-rerun-wait", daemon=True).start()

    def _serve(self) -> None:
        while True:
            call, box, done = self._calls.get()
            try:
                box["value"] = call()
            except BaseException as exc:  # re-raised in the caller's thread
                box["error"] = exc
            done.set()

    def submit(self, call) -> tuple[dict, threading.Event]:
        box, done = {}, threading.Event()
        self._calls.put((call, box, done))
        return box, done


_waiter: _Waiter | None = None
_waiter_lock = threading.Lock()


def bounded(call, rrd: Path | None, seconds: float | None = None):
    """``call()``, one of Rerun's calls that wait on its sinks, given ``seconds`` to return.

    One that does not is a LogWriteError naming ``rrd``, and Rerun's own shutdown at exit,
    which would wait on the same thread, is dropped. The stalled call keeps its daemon
    thread; the next call gets a new one.
    """
    global _waiter
    seconds = RERUN_WAIT_S if seconds is None else seconds
    with _waiter_lock:
        if _waiter is None:
            _waiter = _Waiter()
        waiter = _waiter
    box, done = waiter.submit(call)
    if not done.wait(seconds):
        with _waiter_lock:
            if _waiter is waiter:
                _waiter = None
        rr.unregister_shutdown()
        what = rrd if rrd is not None else "the Rerun stream"
        raise LogWriteError(
            f"cannot write {what}: Rerun's writer stopped answering for "
            f"{seconds:g} s (is the disk full?)"
        )
    if "error" in box:
        raise box["error"]
    return box.get("value")
