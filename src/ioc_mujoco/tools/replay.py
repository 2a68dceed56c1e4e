"""Replay: a Rerun recording rebuilt from an MCAP log alone, as the live run drew it."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np

from ..errors import LogError
from ..logs import rerun_log
from ..logs.mcap_read import RunLog, read_log
from ..logs.topics import TOPICS


def compile_model(log: RunLog) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(log.model_xml, log.assets)
    except Exception as exc:
        raise LogError(
            f"{log.path}: its model.xml does not compile: {exc}".splitlines()[0]
        ) from None


def replay(
    path: str | Path,
    rrd: Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    block: int = 1000,
) -> tuple[RunLog, float]:
    """Log a recording from ``path``; returns the log and the seconds it took."""
    start = time.perf_counter()
    log = read_log(path)
    missing = [t.name for t in TOPICS if t.name not in log.counts]
    if missing:
        raise LogError(f"{log.path}: ioc-mujoco log without topics {', '.join(missing)}")
    model = compile_model(log)
    stream = rerun_log.open_stream(
        log.metadata.get("rerun_recording_id") or None,
        log.joint_names,
        rrd,
        spawn,
        connect,
        signals=bool(log.signal_names),
        model=model,
    )
    # as the live run drew it: every step up to FULL_RATE_S, min/max envelopes beyond
    last = int(log.steps[-1]) if len(log.steps) else 0
    every = 1
    if last * log.period > rerun_log.FULL_RATE_S:
        every = max(1, int(round(1.0 / (rerun_log.ENVELOPE_HZ * log.period))))
    logger = rerun_log.RerunLogger(stream, model, log.joint_names, log.period, every,
                                   log.signal_names)  # fmt: skip
    logger.log_static()
    span = every * max(1, block // every)  # whole envelope buckets per call
    edges = np.searchsorted(log.steps, np.arange(0, last + span + 1, span))
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if hi > lo:
            part = {k: v[lo:hi] for k, v in log.arrays.items()}
            logger.log_block(part, log.steps[lo:hi])
    rerun_log.finish(stream)
    return log, time.perf_counter() - start
