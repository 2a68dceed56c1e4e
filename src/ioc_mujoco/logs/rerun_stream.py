"""A recording stream to an .rrd file and viewers: opened with the blueprint, closed, its file
checked and named."""

from __future__ import annotations

import sys
import uuid
import warnings
from pathlib import Path

import mujoco
import rerun as rr

from .outdir import LogWriteError, commit, partial
from .rerun_blueprint import blueprint, view_of
from .rerun_wait import bounded

APP_ID = "ioc_mujoco"


def open_stream(
    recording_id: str | None,
    joint_names: tuple[str, ...],
    rrd: Path | None = None,
    viewers: list | tuple = (),
    signals: bool = False,
    model: mujoco.MjModel | None = None,
    neural: bool = True,
    steady: float | None = None,
) -> rr.RecordingStream:
    """A recording stream to an .rrd file and/or viewers (``viewer_sinks``), with the default
    blueprint (``steady``: where its diagnostic panels open, in s).

    The file is written as RUN.rrd.partial; ``finish(stream, rrd)`` checks it and names it.
    """
    stream = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()))
    stream.set_log_time_enabled(False)
    sinks = list(viewers)
    if rrd is not None:
        try:  # Rerun's sink would only log a warning on a folder it cannot write
            rrd.parent.mkdir(parents=True, exist_ok=True)
            partial(rrd).open("wb").close()
        except OSError as exc:
            raise LogWriteError(f"cannot write {rrd}: {exc.strerror or exc}") from None
        sinks.insert(0, rr.FileSink(str(partial(rrd))))
    if sinks:
        view = blueprint(joint_names, signals, view_of(model), neural, steady)
        bounded(lambda: stream.set_sinks(*sinks, default_blueprint=view), rrd)
    return stream


def finish(stream: rr.RecordingStream, rrd: Path | None = None) -> None:
    """Flush and close a stream; an unreachable viewer (``--connect``, ``--spawn``) is a
    warning, not an error. The stream's file ``rrd`` is then checked and given its name: one
    that Rerun could not write whole (a full disk: Rerun itself only warns) is a
    LogWriteError, kept under its name for what it holds."""
    viewer_error = None
    try:
        try:
            bounded(stream.flush, rrd)
        except RuntimeError as exc:
            viewer_error = str(exc).splitlines()[0]
        bounded(stream.disconnect, rrd)
    except LogWriteError:
        if rrd is not None:
            commit(rrd)  # what it holds, under its name
        raise
    if rrd is not None:
        problem = rrd_problem(partial(rrd))
        commit(rrd)
        if problem:  # the flush failed for the file, not for a viewer
            raise LogWriteError(f"cannot write {rrd}: {problem}")
    if viewer_error:
        print(f"ioc-mujoco: warning: Rerun viewer: {viewer_error}", file=sys.stderr)


def rrd_problem(path: Path) -> str | None:
    """What is wrong with a recording file (None: it is whole, its footer in place).

    Rerun writes a footer with the recording's manifest when the stream closes; a file cut
    short by a full disk has none, and Rerun's reader says so with a warning.
    """
    from rerun.chunk import RrdReader

    try:
        if path.stat().st_size == 0:
            return "the recording is empty"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            RrdReader(path).recordings()
    except (OSError, RuntimeError) as exc:
        return f"the recording is truncated ({str(exc).splitlines()[0]})"
    if any("footer" in str(w.message) for w in caught):
        return "the recording is truncated (it has no footer: was the disk full?)"
    return None
