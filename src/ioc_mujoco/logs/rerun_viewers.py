"""Rerun viewers for a run or a replay: addresses, whether one answers, the gRPC sinks to them
(a viewer spawned on this machine where asked)."""

from __future__ import annotations

import contextlib
import os
import socket
import sys
import threading
from urllib.parse import urlsplit

import rerun as rr

from ..errors import UserError
from .rerun_stream import APP_ID

SPAWN_PORT = 9876  # Rerun's default viewer port
CONNECT_TIMEOUT_S = 2.0  # a viewer that does not accept a connection by then is not there
VIEWER_SCHEMES = ("rerun", "rerun+http", "rerun+https")


def viewer_url(text: str) -> str:
    """A Rerun viewer's gRPC address from ``--connect``: a URL (``rerun+http://HOST:PORT/proxy``,
    ``rerun://``, ``rerun+https://``), or HOST:PORT, or a port on this machine, as Rerun's own
    ``--connect`` takes them."""
    text = text.strip()
    if text.isdigit():
        text = f"127.0.0.1:{text}"
    if "://" not in text:
        text = f"rerun+http://{text}/proxy"
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = -1
    if parts.scheme not in VIEWER_SCHEMES or not parts.hostname or port == -1:
        raise UserError(
            f"--connect {text}: not a Rerun viewer address (rerun+http://HOST:PORT"
            "/proxy, HOST:PORT or PORT)"
        )
    return text


def unreachable(url: str, timeout: float = CONNECT_TIMEOUT_S) -> str | None:
    """Why nothing answers at a viewer's address (None: something listens there)."""
    parts = urlsplit(url)
    port = parts.port or (80 if parts.scheme == "rerun+http" else 443)
    answer: list[str | None] = []

    def probe() -> None:  # on a thread: the name lookup has no timeout of its own
        try:
            socket.create_connection((parts.hostname, port), timeout=timeout).close()
            answer.append(None)
        except OSError as exc:
            answer.append(
                f"no answer in {timeout:g} s"
                if isinstance(exc, TimeoutError)
                else str(exc.strerror or exc)
            )

    thread = threading.Thread(target=probe, name="ioc-mujoco-viewer-probe", daemon=True)
    thread.start()
    thread.join(timeout + 0.5)
    return answer[0] if answer else f"no answer in {timeout:g} s"


def _no_display() -> bool:
    """A native viewer needs a display: on Linux and the BSDs, X11 or Wayland."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@contextlib.contextmanager
def _children_quiet():
    """Processes started meanwhile get /dev/null as their stdout and stderr, not ours: a viewer
    outlives the run, and holding our pipes it would keep a ``| tee`` (or any caller reading
    them to the end) waiting until it is closed."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def viewer_sinks(spawn: bool | int = False, connect: str | None = None) -> tuple[list, list[str]]:
    """The gRPC sinks to the viewers asked for, and a line for each that is not there.

    ``spawn`` (True, or a port: ``SPAWN_PORT`` by default) opens a Rerun viewer on this
    machine unless one already listens on that port; ``connect`` is a viewer's address
    (``viewer_url``). A viewer that does not answer within ``CONNECT_TIMEOUT_S`` is left out,
    so that the run or replay goes on with its files: gRPC would otherwise retry for seconds
    at every flush.
    """
    sinks, problems = [], []
    if spawn is not False and spawn is not None:
        port = SPAWN_PORT if spawn is True else int(spawn)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        if unreachable(url, 0.2) is None:  # a viewer is already there: use it
            sinks.append(rr.GrpcSink(url))
        elif _no_display():
            problems.append(
                "--spawn: no display (DISPLAY and WAYLAND_DISPLAY are unset), no viewer opened"
            )
        else:
            try:
                with _children_quiet():  # Rerun spawns only for an enabled recording
                    rr.spawn(port=port, connect=False, recording=rr.RecordingStream(APP_ID))
                why = unreachable(url)  # spawn() waits until it listens, or gives up
            except Exception as exc:  # no rerun executable, or it failed to start
                why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if why is None:
                sinks.append(rr.GrpcSink(url))
            else:
                problems.append(f"--spawn: the Rerun viewer did not start on port {port} ({why})")
    if connect is not None:
        url = viewer_url(connect)
        why = unreachable(url)
        if why is None:
            sinks.append(rr.GrpcSink(url))
        else:
            problems.append(f"--connect: no Rerun viewer at {url} ({why})")
    return sinks, problems


def warn_viewers(problems: list[str], rest: str) -> None:
    """One warning line per viewer that is not there; ``rest`` says what goes on without it."""
    for problem in problems:
        print(f"ioc-mujoco: warning: {problem}; {rest}", file=sys.stderr)
