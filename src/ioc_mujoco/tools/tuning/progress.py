"""A tune's progress on stderr, counted in runs."""

from __future__ import annotations

import math
import sys
import time


class Progress:
    """One line on stderr per batch: the search's trials, its trials/s, the best so far, and
    the time left for the whole tune, counted in runs (a robust trial runs every plant)."""

    def __init__(self, total_runs: int, enabled: bool = True):
        self.total, self.enabled = total_runs, enabled
        self.done = self.first = 0
        self.start = time.perf_counter()

    def skip(self, runs: int) -> None:
        """Runs a resumed search had done already: counted, but not in the rate."""
        self.done += runs
        self.first += runs

    def runs(self, label: str, runs: int) -> None:
        """Runs that are not trials (a study's test set)."""
        self.done += runs
        if self.enabled:
            print(f"  {label}; {100 * self.done / max(self.total, 1):.0f} % done", file=sys.stderr)

    def __call__(
        self, label: str, done_here: int, of: int, best: float, runs: int, per_trial: int
    ) -> None:
        self.done += runs
        if not self.enabled:
            return
        rate = (self.done - self.first) / max(time.perf_counter() - self.start, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        tty = sys.stderr.isatty()
        line = (
            f"  {label}: {done_here}/{of} trials, {rate / per_trial:.2f} trials/s, best "
            f"{10**best * 1e3:.4g} mrad; {100 * self.done / max(self.total, 1):.0f} % "
            f"done, {_clock(left)} left"
        )
        print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", file=sys.stderr)
        if tty and done_here >= of:
            print(file=sys.stderr)


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}h{m % 60:02d}m" if m >= 60 else f"{m}m{s:02d}s"
