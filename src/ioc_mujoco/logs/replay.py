"""Replay: a Rerun recording rebuilt from an MCAP log alone, as the live run drew it."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco

from ..errors import LogError
from . import rerun_log
from .mcap_read import RunLog, read_log
from .topics import TOPICS


def compile_model(log: RunLog) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(log.model_xml)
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
        log.metadata.get("rerun_recording_id") or None, log.joint_names, rrd, spawn, connect
    )
    logger = rerun_log.RerunLogger(stream, model, log.joint_names, log.period)
    logger.log_static()
    for lo in range(0, len(log.steps), block):
        part = {k: v[lo : lo + block] for k, v in log.arrays.items()}
        logger.log_block(part, log.steps[lo : lo + block])
    rerun_log.finish(stream)
    return log, time.perf_counter() - start
