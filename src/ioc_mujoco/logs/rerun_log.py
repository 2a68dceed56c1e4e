"""Rerun recordings of a run: a 3D arm, the paper's figures as time series, and a blueprint.

The same ``RerunLogger`` draws a live run block by block and a replay from an MCAP log, so both
give the same entity paths and blueprint. Everything goes through ``send_columns`` (one call per
entity and block); the only ``log`` calls are static geometry and series styles.
"""

from __future__ import annotations

import contextlib
import os
import queue
import socket
import sys
import threading
import uuid
import warnings
from pathlib import Path
from urllib.parse import urlsplit

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..errors import UserError
from .kinematics import ArmKinematics, quat_rotate, wxyz_to_xyzw
from .outdir import LogWriteError, commit, partial
from .topics import steps_per_sample

APP_ID = "ioc_mujoco"
SPAWN_PORT = 9876  # Rerun's default viewer port
CONNECT_TIMEOUT_S = 2.0  # a viewer that does not accept a connection by then is not there
# Rerun 0.41's file sink can wait forever on a writer thread that a full disk has stopped (its
# set_sinks, flush and disconnect all wait for that thread's answer); no call of a healthy
# sink takes more than a second or two, so one that takes this long is taken as that stall
RERUN_WAIT_S = 30.0
VIEWER_SCHEMES = ("rerun", "rerun+http", "rerun+https")
FULL_RATE_S = 600.0  # runs up to 10 min of simulated time are recorded at every step
ENVELOPE_HZ = 10.0  # longer ones as per-bucket min/max envelopes at this rate by default
POSE_HZ = 30.0  # and their 3D arm at most at this rate
POSE_EVERY = 20  # steps between 3D poses of a full-rate recording (50 Hz)
TRAIL_EVERY = 100  # steps between frames of the tip's trace (10 Hz)
TRAIL_SAMPLES = 100  # 3D samples (100 Hz) a trace frame spans: the last 1 s
GHOST_ALPHA = 0.25
# Steps gathered per send (6 s at 1 kHz): a 20 s run's columns go in four sends, three while
# the loop runs, rather than in one after it (docs/vector.md prices one send per 20,000 steps)
FLUSH_STEPS = 6000
CONTACTS_ENTITY = "arm/contact_points"  # world positions of the contacts (logs.contacts)
TRACKING = ("q_ref", "q (plant)", "x̂1 (neural)")  # the columns of tracking/<joint>
TRACKING_COLOURS = [(150, 150, 150), (31, 119, 180), (255, 127, 14)]
PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75)]


def _draw(geom, rgba: np.ndarray) -> list:
    """The Rerun archetypes of one MuJoCo geom, in its body's frame."""
    quat = wxyz_to_xyzw(geom.quat)
    size = geom.size
    if geom.kind == "capsule":  # Rerun's capsule starts at its translation and runs along +Z
        axis = quat_rotate(geom.quat, np.array([0.0, 0.0, size[1]]))
        start = geom.pos - axis
        return [
            rr.Capsules3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                translations=[start],
                quaternions=[quat],
                colors=[rgba],
            )
        ]
    if geom.kind == "cylinder":
        return [
            rr.Cylinders3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                centers=[geom.pos],
                quaternions=[quat],
                colors=[rgba],
                fill_mode="solid",
            )
        ]
    if geom.kind == "box":
        return [
            rr.Boxes3D(
                half_sizes=[size],
                centers=[geom.pos],
                quaternions=[quat],
                colors=[rgba],
                fill_mode="solid",
            )
        ]
    if geom.kind in ("sphere", "ellipsoid"):
        half = [size[0]] * 3 if geom.kind == "sphere" else size
        return [
            rr.Ellipsoids3D(
                half_sizes=[half],
                centers=[geom.pos],
                quaternions=[quat],
                colors=[rgba],
                fill_mode="solid",
            )
        ]
    # a mesh: its own frame, posed by a static transform on the same entity
    return [
        rr.Transform3D(translation=geom.pos, quaternion=quat),
        rr.Mesh3D(vertex_positions=geom.vertices, triangle_indices=geom.faces, albedo_factor=rgba),
    ]


def _series(name: str, origin: str) -> rrb.TimeSeriesView:
    """A time series that shows the whole run, not a window that follows the cursor."""
    whole = rrb.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    return rrb.TimeSeriesView(name=name, origin=origin, axis_x=rrb.TimeAxis(view_range=whole))


def view_of(model: mujoco.MjModel | None) -> tuple[list[float], list[float]]:
    """Where the 3D view's eye stands and where it looks, from MuJoCo's extent and centre of
    the model: from above and in front for an arm in the horizontal plane (every hinge about
    z; for the planar arm this is the view the default blueprint was tuned with), from the
    front and a little above for any other."""
    if model is None:
        return [0.0, -0.65, 0.91], [0.0, 0.0, 0.0]
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    axes = [model.jnt_axis[j] for j in range(model.njnt) if int(model.jnt_type[j]) == hinge]
    planar = bool(axes) and all(abs(abs(float(a[2])) - 1.0) < 1e-9 for a in axes)
    r, c = float(model.stat.extent), [float(x) for x in model.stat.center]
    if planar:
        return [c[0], c[1] - 1.11 * r, c[2] + 1.56 * r], c
    return [c[0] + 0.9 * r, c[1] - 1.3 * r, c[2] + 0.6 * r], c


def blueprint(
    joint_names: tuple[str, ...],
    signals: bool = False,
    eye=((0.0, -0.65, 0.91), (0.0, 0.0, 0.0)),
    neural: bool = True,
) -> rrb.Blueprint:
    """3D arm and torques on the left, Fig. 1 per joint in the middle, the controller's own
    signals on the right: the neural identifier's and Theorem 1's where it ran (``neural``),
    a user's controller's signals."""
    eye = rrb.EyeControls3D(position=list(eye[0]), look_target=list(eye[1]), eye_up=[0, 0, 1])
    title = "q_ref, q, neural x̂ (Fig. 1)" if neural else "q_ref, q"
    right = []
    if neural:
        right = [
            rrb.Tabs(
                _series("identification error", "/identifier/error"),
                _series("weights", "/identifier/weights"),
                *([_series("controller signals", "/controller/signals")] if signals else []),
            ),
            _series("V (control Lyapunov function)", "/controller/V"),
            _series("l(x): (10) holds where ≥ 0", "/controller/l"),
        ]
    elif signals:
        right = [_series("controller signals", "/controller/signals")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="arm (ghost: reference)", origin="/arm", eye_controls=eye),
                _series("torque u (Fig. 2)", "/torque"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                *[_series(f"{j}: {title}", f"/tracking/{j}") for j in joint_names],
                _series("tracking error q - q_ref (rad)", "/tracking_error"),
            ),
            *([rrb.Vertical(*right)] if right else []),
            column_shares=[2, 2, 1.5] if right else [2, 2],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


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


def open_stream(
    recording_id: str | None,
    joint_names: tuple[str, ...],
    rrd: Path | None = None,
    viewers: list | tuple = (),
    signals: bool = False,
    model: mujoco.MjModel | None = None,
    neural: bool = True,
) -> rr.RecordingStream:
    """A recording stream to an .rrd file and/or viewers (``viewer_sinks``), with the default
    blueprint.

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
        view = blueprint(joint_names, signals, view_of(model), neural)
        bounded(lambda: stream.set_sinks(*sinks, default_blueprint=view), rrd)
    return stream


class _Waiter:
    """One daemon thread that makes the calls of ``bounded`` (starting a thread for each call
    cost a millisecond or more on a busy machine, three times a run)."""

    def __init__(self):
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._serve, name="ioc-rerun-wait", daemon=True).start()

    def _serve(self) -> None:
        while True:
            call, box, done = self._calls.get()
            try:
                box["value"] = call()
            except BaseException as exc:  # re-raised in the caller's thread
                box["error"] = exc
            done.set()

    def submit(self, call) -> tuple[dict, threading.Event]:
        box, done = {}, threading.Event()
        self._calls.put((call, box, done))
        return box, done


_waiter: _Waiter | None = None
_waiter_lock = threading.Lock()


def bounded(call, rrd: Path | None, seconds: float | None = None):
    """``call()``, one of Rerun's calls that wait on its sinks, given ``seconds`` to return.

    One that does not is a LogWriteError naming ``rrd``, and Rerun's own shutdown at exit,
    which would wait on the same thread, is dropped. The stalled call keeps its daemon
    thread; the next call gets a new one.
    """
    global _waiter
    seconds = RERUN_WAIT_S if seconds is None else seconds
    with _waiter_lock:
        if _waiter is None:
            _waiter = _Waiter()
        waiter = _waiter
    box, done = waiter.submit(call)
    if not done.wait(seconds):
        with _waiter_lock:
            if _waiter is waiter:
                _waiter = None
        rr.unregister_shutdown()
        what = rrd if rrd is not None else "the Rerun stream"
        raise LogWriteError(
            f"cannot write {what}: Rerun's writer stopped answering for "
            f"{seconds:g} s (is the disk full?)"
        )
    if "error" in box:
        raise box["error"]
    return box.get("value")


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


def envelope_every(s, rate: float | None = None) -> int:
    """Steps per envelope bucket of a run's recording (1: every step, no envelope).

    ``rate`` (Hz, ``--rrd-rate``) sets it; by default a run up to ``FULL_RATE_S`` long keeps
    every step and a longer one gets ``ENVELOPE_HZ`` envelopes, so a recording stays viewable.
    """
    period = s.control.period
    if rate is None and s.steps * period > FULL_RATE_S:
        rate = ENVELOPE_HZ
    return steps_per_sample(rate, period, "rrd_rate")


class RerunLogger:
    """Logs blocks of a run's arrays (the names of a Result's arrays) to one stream."""

    def __init__(
        self,
        stream: rr.RecordingStream,
        model: mujoco.MjModel,
        joints,
        period: float,
        every: int = 1,
        signals: tuple[str, ...] = (),
        neural: bool = True,
    ):
        self.stream = stream
        self.signals = tuple(signals)  # a protocol controller's signal columns
        self.neural = neural  # the neural controller's identifier and cost terms are logged
        self.joints = tuple(joints)
        self.period_ns = int(round(period * 1e9))
        self.every = every  # > 1: per-bucket min/max envelopes of that many steps
        self.pose_every = self.pose_steps(every, period)
        self.kin = ArmKinematics(model, self.joints)
        self._tips = np.empty((0, 3))  # 3D samples of the tip, for the trace
        self._tip_steps = np.empty(0, np.int64)
        self._touching = False  # the last step drawn had contacts (the next one clears them)

    @staticmethod
    def pose_steps(every: int, period: float) -> int:
        """Steps between 3D poses: POSE_EVERY, or at most POSE_HZ with envelopes."""
        return POSE_EVERY if every == 1 else max(POSE_EVERY, int(np.ceil(1.0 / (POSE_HZ * period))))

    def log_static(self) -> None:
        log = self.stream.log
        count: dict[str, int] = {}
        for geom in self.kin.geoms():
            k = count[geom.body] = count.get(geom.body, -1) + 1
            leaf = "geom" if k == 0 else f"geom{k}"
            roots = (
                (("arm", 1.0),)
                if geom.body == "world"
                else (("arm", 1.0), ("arm/ghost", GHOST_ALPHA))
            )
            for root, alpha in roots:
                rgba = (np.array(geom.rgba) * [1, 1, 1, alpha] * 255).astype(np.uint8)
                log(f"{root}/{geom.body}/{leaf}", *_draw(geom, rgba), static=True)
        log(
            "arm/tip_trace",
            rr.LineStrips3D.from_fields(radii=[0.004], colors=[[230, 60, 60]]),
            static=True,
        )
        log(
            CONTACTS_ENTITY,
            rr.Points3D.from_fields(radii=[0.008], colors=[[255, 0, 200]]),
            static=True,
        )
        for entity, names, colors, _, _ in self._series():
            if self.every > 1:  # min and max of each bucket, in the series' colour
                names = [f"{x} {m}" for x in names for m in ("min", "max")]
                colors = None if colors is None else [c for c in colors for _ in (0, 1)]
            log(entity, rr.SeriesLines(names=names, colors=colors), static=True)

    def _series(self):
        """(entity, names, colours, values of a block's arrays, control steps only) per entity.

        A few multi-column entities rather than one per series: every row of an entity carries
        a row id and two time stamps, so this halves the .rrd and Rerun's encoding work.
        """
        joints, colours = self.joints, [PALETTE[i % len(PALETTE)] for i in range(len(self.joints))]
        out = []
        tracked = TRACKING if self.neural else TRACKING[:2]
        for i, j in enumerate(joints):  # Fig. 1: one entity per joint, three series
            if self.neural:
                values = lambda a, i=i: np.stack(  # noqa: E731
                    [a["q_ref"][:, i], a["q"][:, i], a["xhat"][:, i, 0]], axis=1
                )
            else:
                values = lambda a, i=i: np.stack([a["q_ref"][:, i], a["q"][:, i]], axis=1)  # noqa: E731
            out.append(
                (f"tracking/{j}", list(tracked), TRACKING_COLOURS[: len(tracked)], values, False)
            )
        flat = lambda key: lambda a: a[key].reshape(len(a[key]), -1)  # noqa: E731
        out += [
            (
                "tracking_error",
                [f"e {j}" for j in joints],
                colours,
                lambda a: a["q"] - a["q_ref"],
                False,
            ),
            ("torque", [f"u {j}" for j in joints], colours, flat("u"), True),
        ]
        if not self.neural:
            if self.signals:
                out.append(("controller/signals", list(self.signals), None, flat("signals"), True))
            return out
        out += [
            (
                "identifier/error",
                [f"{j} e{k}" for j in joints for k in (1, 2)],
                None,
                flat("ident_error"),
                False,
            ),
            (
                "identifier/weights",
                [f"{j} w{a}{b}" for j in joints for a in (1, 2) for b in (1, 2)],
                None,
                flat("weights"),
                False,
            ),
            ("controller/V", [f"V {j}" for j in joints], colours, flat("V"), True),
            ("controller/l", [f"l {j}" for j in joints], colours, flat("l"), True),
        ]
        if self.signals:
            out.append(("controller/signals", list(self.signals), None, flat("signals"), True))
        return out

    def _times(self, steps: np.ndarray) -> list[rr.TimeColumn]:
        ns = steps.astype(np.int64) * self.period_ns
        return [
            rr.TimeColumn("step", sequence=steps),
            rr.TimeColumn("sim_time", duration=ns.astype("timedelta64[ns]")),
        ]

    def _scalars(self, entity: str, times, values: np.ndarray) -> None:
        self.stream.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values))

    def log_block(self, a: dict[str, np.ndarray], steps: np.ndarray) -> None:
        """Time series (every step, or min/max envelopes of whole buckets of ``every`` steps:
        the caller hands over whole buckets, the run's last one excepted), 3D poses at
        ``pose_every``, the tip's trace at 10 Hz."""
        controlled = ~np.isnan(a["u"][:, 0])  # no torque nor cost on the final state
        if self.every == 1:
            times = self._times(steps)  # built once, shared by every entity of the block
            every_step = controlled.all()  # else the control steps' times, built once too
            control_times = times if every_step else self._times(steps[controlled])
            for entity, _, _, values, control_only in self._series():
                if not control_only or every_step:
                    self._scalars(entity, times, values(a))
                elif controlled.any():
                    self._scalars(entity, control_times, values(a)[controlled])
        else:
            self._envelopes(a, steps, controlled)
        keep = steps % self.pose_every == 0
        if not keep.any():
            return
        s3 = steps[keep]
        for root, key in (("arm", "q"), ("arm/ghost", "q_ref")):
            pos, quat, tip = self.kin.poses(a[key][keep])
            for b, name in enumerate(self.kin.body_names):
                self.stream.send_columns(
                    f"{root}/{name}",
                    indexes=self._times(s3),
                    columns=rr.Transform3D.columns(
                        translation=pos[:, b], quaternion=wxyz_to_xyzw(quat[:, b])
                    ),
                )
            if root == "arm":
                self._trace(s3, tip)

    def log_contacts(self, cp, steps: np.ndarray) -> None:
        """The contact points (``arms.contacts.ContactPoints``) of the steps of a block: at
        every step in contact and at the first step after (an empty set clears them); with
        envelopes, at the 3D poses' steps only."""
        counts = cp.counts(steps)
        touching = counts > 0
        if self.every > 1:
            draw = steps % self.pose_every == 0
        else:
            before = np.r_[self._touching, touching[:-1]]
            draw = touching | before
        if len(steps):
            self._touching = bool(touching[-1])
        if not draw.any():
            return
        rows = np.isin(cp.step, steps[draw])
        self.stream.send_columns(
            CONTACTS_ENTITY,
            indexes=self._times(steps[draw]),
            columns=rr.Points3D.columns(positions=cp.pos[rows]).partition(counts[draw]),
        )

    def _envelopes(self, a: dict, steps: np.ndarray, controlled: np.ndarray) -> None:
        """Per bucket of ``every`` steps, the min and max of each series, at the bucket's start.

        The bound: a recording of any length has ``ENVELOPE_HZ`` rows per second per entity,
        and no excursion, however short, is lost from view.
        """
        bucket = steps // self.every
        starts = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
        first = steps[starts] - steps[starts] % self.every
        for entity, _, _, values, control_only in self._series():
            v = values(a).astype(float)
            if control_only:
                v = np.where(controlled[:, None], v, np.nan)
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN bucket stays NaN
                lo = np.fmin.reduceat(v, starts, axis=0)
                hi = np.fmax.reduceat(v, starts, axis=0)
            env = np.stack([lo, hi], axis=2).reshape(len(starts), -1)  # min, max per series
            ok = ~np.all(np.isnan(env), axis=1)
            if ok.any():
                self.stream.send_columns(
                    entity,
                    indexes=self._times(first[ok]),
                    columns=rr.Scalars.columns(scalars=env[ok]),
                )

    def _trace(self, s3: np.ndarray, tip: np.ndarray) -> None:
        tips = self._tips = np.concatenate([self._tips, tip])
        steps = self._tip_steps = np.concatenate([self._tip_steps, s3])
        frames = np.flatnonzero((steps % TRAIL_EVERY == 0) & (steps >= s3[0]))
        if len(frames):
            strips = [tips[max(0, k - TRAIL_SAMPLES) : k + 1] for k in frames]  # views
            self.stream.send_columns(
                "arm/tip_trace",
                indexes=self._times(steps[frames]),
                columns=rr.LineStrips3D.columns(strips=strips),
            )
        self._tips, self._tip_steps = tips[-TRAIL_SAMPLES:], steps[-TRAIL_SAMPLES:]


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
    ):
        self.rrd = rrd  # the file the stream writes, checked and named by close()
        self._open = lambda: RerunLogger(
            open_stream(), model, joint_names, period, every, signals, neural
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
