"""Rerun recordings of a run: a 3D arm, the paper's figures as time series, and a blueprint.

The parts live in modules named by their job: ``rerun_blueprint`` (the default blueprint),
``rerun_geoms`` (a geom's archetypes), ``rerun_stream`` (a stream to a file and viewers,
opened and closed), ``rerun_viewers`` (viewer addresses and sinks), ``rerun_wait`` (a time limit
on Rerun's waiting calls), ``rerun_envelopes`` (min/max envelopes of long runs),
``rerun_logger`` (blocks of arrays drawn into a stream) and ``rerun_sink`` (the live sink).
This module gathers the names the rest of the package imports; a setting read when it is used
(``rerun_wait.RERUN_WAIT_S``, ``rerun_sink.FLUSH_STEPS``) is changed in its own module.
"""

from .rerun_envelopes import ENVELOPE_HZ, FULL_RATE_S, envelope_every
from .rerun_logger import RerunLogger
from .rerun_sink import RerunSink
from .rerun_stream import finish, open_stream, rrd_problem
from .rerun_viewers import unreachable, viewer_sinks, viewer_url, warn_viewers
from .rerun_wait import bounded

__all__ = [
    "ENVELOPE_HZ",
    "FULL_RATE_S",
    "RerunLogger",
    "RerunSink",
    "bounded",
    "envelope_every",
    "finish",
    "open_stream",
    "rrd_problem",
    "unreachable",
    "viewer_sinks",
    "viewer_url",
    "warn_viewers",
]
