"""Long recordings as per-bucket min/max envelopes: how many steps a bucket holds, and each
bucket's min and max."""

from __future__ import annotations

import warnings

import numpy as np

from .topics import steps_per_sample

FULL_RATE_S = 600.0  # runs up to 10 min of simulated time are recorded at every step
ENVELOPE_HZ = 10.0  # longer ones as per-bucket min/max envelopes at this rate by default


def envelope_every(s, rate: float | None = None) -> int:
    """Steps per envelope bucket of a run's recording (1: every step, no envelope).

    ``rate`` (Hz, ``--rrd-rate``) sets it; by default a run up to ``FULL_RATE_S`` long keeps
    every step and a longer one gets ``ENVELOPE_HZ`` envelopes, so a recording stays viewable.
    """
    period = s.control.period
    if rate is None and s.steps * period > FULL_RATE_S:
        rate = ENVELOPE_HZ
    return steps_per_sample(rate, period, "rrd_rate")


def buckets(steps: np.ndarray, every: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each bucket of ``every`` steps starts among ``steps`` (indices), and the bucket's
    first step (where its envelope is drawn)."""
    bucket = steps // every
    starts = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
    return starts, steps[starts] - steps[starts] % every


def envelope(v: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per bucket, the min and max of each column of ``v``, side by side (min, max per
    column); and which buckets hold any value."""
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN bucket stays NaN
        lo = np.fmin.reduceat(v, starts, axis=0)
        hi = np.fmax.reduceat(v, starts, axis=0)
    env = np.stack([lo, hi], axis=2).reshape(len(starts), -1)  # min, max per series
    return ~np.all(np.isnan(env), axis=1), env
