"""Sinks on a writer thread, so that logging overlaps the simulation instead of adding to it.

The C engine releases the GIL while it runs a block, so the sinks' numpy, zstd and Rerun
work proceeds on the other core. One thread serves every sink in turn: on two cores, a thread
per sink made them and the engine contend for the GIL and the cores (measured: 11.8 against 8.6 µs
a step). The queue holds at most ``max_pending`` blocks: the engine waits only when the writer is
that far behind, so a SIGKILL loses at most that many blocks of the MCAP file plus the one being
simulated, while the Rerun sink's bursts (a batch every 6 s of simulated time) do not stall the
engine. Each block owns its rows (copied out of the engine's reusable buffer), so a lagging
writer never reads rows being rewritten.
"""

from __future__ import annotations

import queue
import threading


class SinkWorker:
    """A loop observer that forwards each block to ``sinks`` on one background thread."""

    def __init__(self, sinks: list, max_pending: int = 8):
        self.sinks = sinks
        self._queue: queue.Queue = queue.Queue(maxsize=max_pending)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="ioc-sinks", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self._error is not None:
                    continue  # keep draining so that the loop never blocks on a dead writer
                try:
                    if callable(item):  # a last task, such as closing the sink
                        item()
                        continue
                    for sink in self.sinks:
                        sink(item)
                except BaseException as exc:  # re-raised in the loop's thread
                    self._error = exc
            finally:
                self._queue.task_done()

    def __call__(self, block) -> None:
        if self._error is not None:
            raise self._error
        self._queue.put(block)  # waits while max_pending blocks are not written yet

    def run_later(self, task) -> None:
        """Run ``task()`` on the writer thread after the blocks already handed over."""
        self._queue.put(task)

    def drain(self) -> None:
        """Wait until every submitted block is written; re-raise a sink's error."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._error is not None:
            error, self._error = self._error, None
            raise error
