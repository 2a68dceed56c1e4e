"""Replay: a Rerun recording rebuilt from an MCAP log alone, as the live run drew it."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..arms.contacts import ContactPoints, ContactProbe
from ..errors import LogError, UserError
from ..logs import outdir, rerun_log
from ..logs.mcap_read import RunLog, iter_log, log_header, require_topics


def compile_model(log: RunLog) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(log.model_xml, log.assets)
    except Exception as exc:
        raise LogError(
            f"{log.path}: its model.xml does not compile: {exc}".splitlines()[0]
        ) from None


def contacts(part: RunLog, lo: int, hi: int, probe: ContactProbe) -> ContactPoints:
    """The contact points of rows lo..hi of a piece of a log: those it logged, else found again
    from its positions."""
    steps = part.steps[lo:hi]
    if part.contacts is None:
        return probe.at(part.arrays["q"][lo:hi], steps)
    cp = part.contacts
    keep = (cp.step >= steps[0]) & (cp.step <= steps[-1])
    return ContactPoints(cp.step[keep], cp.geom[keep], cp.pos[keep], cp.dist[keep])


@dataclass
class Replayed:
    """What a replay read: how many states, up to which step, and whether the log was torn."""

    path: Path
    states: int
    last_step: int
    recovered: bool
    problem: str | None
    summary: dict | None


def _steady(scenario: dict) -> float | None:
    """Where the blueprint's diagnostic panels open for the log's scenario, as the live run's
    (``api.steady_start``); None (the whole run) for a scenario that no longer validates."""
    from .. import api
    from ..errors import ScenarioError
    from ..scenario_files import load

    try:
        return api.steady_start(load(scenario))
    except ScenarioError:
        return None


def replay(
    path: str | Path,
    rrd: Path | None = None,
    spawn: bool | int = False,
    connect: str | None = None,
    block: int = 1000,
) -> tuple[Replayed, float]:
    """Log a recording from ``path``; returns what was read and the seconds it took.

    The log is read piece by piece (``iter_log``), so a replay of any length runs in constant
    memory, as the live recording did.
    """
    start = time.perf_counter()
    path = Path(path)
    head = log_header(path)
    viewers, problems = rerun_log.viewer_sinks(spawn, connect)
    if problems and rrd is None and not viewers:
        raise UserError(f"{problems[0]}: nothing to replay to")
    rerun_log.warn_viewers(problems, "the replay goes on" + (f" into {rrd}" if rrd else ""))
    # as the live run drew it: every step up to FULL_RATE_S, min/max envelopes beyond
    every = 1
    if float(head["scenario"].get("duration", 0.0)) > rerun_log.FULL_RATE_S:
        every = max(1, int(round(1.0 / (rerun_log.ENVELOPE_HZ * head["period"]))))
    span = every * max(1, block // every)  # whole envelope buckets per call
    stream = logger = last = None
    states = 0
    try:
        for part in iter_log(path, align=span):
            if logger is None:
                require_topics(part)
                model = compile_model(part)
                neural = "xhat" in part.arrays  # the log of a neural controller's run
                stream = rerun_log.open_stream(
                    part.metadata.get("rerun_recording_id") or None,
                    part.joint_names,
                    rrd,
                    viewers,
                    signals=bool(part.signal_names),
                    model=model,
                    neural=neural,
                    steady=_steady(part.scenario),
                )
                logger = rerun_log.RerunLogger(
                    stream,
                    model,
                    part.joint_names,
                    part.period,
                    every,
                    part.signal_names,
                    neural,
                    chain="u_applied" in part.arrays,  # the log of a run with a signal chain
                )
                logger.log_static()
                probe = ContactProbe(model, part.joint_names)  # for a log without contacts
            steps = part.steps
            edges = np.searchsorted(
                steps, np.arange(steps[0] - steps[0] % span, steps[-1] + span + 1, span)
            )
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                if hi > lo:
                    logger.log_block({k: v[lo:hi] for k, v in part.arrays.items()}, steps[lo:hi])
                    logger.log_contacts(contacts(part, lo, hi, probe), steps[lo:hi])
            states += len(steps)
            last = part
    except BaseException:
        if stream is not None:  # no half replay is left under the recording's name
            rerun_log.finish(stream)
            if rrd is not None:
                outdir.partial(rrd).unlink(missing_ok=True)
        raise
    if stream is not None:
        rerun_log.finish(stream, rrd)
    done = Replayed(path, states, int(last.steps[-1]), last.recovered, last.problem, last.summary)
    return done, time.perf_counter() - start
