"""``RerunSink``: the live run's Rerun sink, a passive loop observer around ``RerunLogger``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .outdir import LogWriteError, commit, partial
from .rerun_logger import RerunLogger
from .rerun_stream import finish

# Steps gathered per send (6 s at 1 kHz): a 20 s run's columns go in four sends, three while
# the loop runs, rather than in one after it (docs/vector.md prices one send per 20,000 steps)
FLUSH_STEPS = 6000


class RerunSink:
    """The live Rerun sink: a passive loop observer around ``RerunLogger``.

    The stream is opened by ``open_stream()`` on first use, so that on a writer thread its setup
    (about 10 ms: the blueprint, the file sink) overlaps the first block of simulation. Blocks
    are gathered and sent every ``flush_steps`` steps (``FLUSH_STEPS``): each ``send_columns``
    call costs about 0.1 ms however many rows it carries, so long columns are cheap per step,
    and sends made while the loop runs are not left to its end. With
    envelopes (``every`` > 1) only whole buckets are sent; the rest waits for the next flush.
    """

    def __init__(
        self,
        open_stream,
        model,
        joint_names,
        period,
        every=1,
        flush_steps: int | None = None,
        signals: tuple[str, ...] = (),
        rrd: Path | None = None,
        neural: bool = True,
        chain: bool = False,
    ):
        self.rrd = rrd  # the file the stream writes, checked and named by close()
        self._open = lambda: RerunLogger(
            open_stream(), model, joint_names, period, every, signals, neural, chain
        )
        self.logger: RerunLogger | None = None
        self._failed: LogWriteError | None = None  # an open that failed is not tried again
        self.every = every
        self.flush_steps = FLUSH_STEPS if flush_steps is None else flush_steps
        self._blocks: list = []  # (arrays, steps) gathered since the last flush
        self._pending = 0
        self._closed = False

    def _started(self) -> RerunLogger:
        if self._failed is not None:
            raise self._failed
        if self.logger is None:
            try:
                self.logger = self._open()
                self.logger.log_static()
            except RuntimeError as exc:
                # opening writes the blueprint at once: a disk already full fails here, where
                # later writes only warn
                if self.rrd is None or "write" not in str(exc).lower():
                    raise
                self._failed = LogWriteError(f"cannot write {self.rrd}: {str(exc).splitlines()[0]}")
                raise self._failed from None
            except LogWriteError as exc:
                self._failed = exc
                raise
        return self.logger

    def __call__(self, block) -> None:
        logger = self._started()
        if block.contacts is not None:  # independent of the series' buckets: sent at once
            logger.log_contacts(block.contacts, block.steps)
        self._blocks.append((block.arrays(), block.steps))
        self._pending += block.hi - block.lo
        if self._pending >= self.flush_steps:
            self.flush()

    def flush(self, final: bool = False) -> None:
        if not self._blocks:
            return
        keys = self._blocks[0][0].keys()
        arrays = {k: np.concatenate([a[k] for a, _ in self._blocks]) for k in keys}
        steps = np.concatenate([st for _, st in self._blocks])
        cut = len(steps)
        if self.every > 1 and not final:  # whole buckets only
            cut = int(np.searchsorted(steps, steps[-1] + 1 - (steps[-1] + 1) % self.every))
        if cut:
            self._started().log_block({k: v[:cut] for k, v in arrays.items()}, steps[:cut])
        rest = ({k: v[cut:] for k, v in arrays.items()}, steps[cut:])
        self._blocks = [rest] if len(rest[1]) else []
        self._pending = len(rest[1])

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._failed is not None:
            if self.rrd is not None and partial(self.rrd).exists():
                commit(self.rrd)
            return
        logger = self._started()
        try:
            self.flush(final=True)
        finally:
            finish(logger.stream, self.rrd)
