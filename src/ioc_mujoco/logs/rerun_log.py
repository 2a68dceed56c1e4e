"""Rerun recordings of a run: a 3D arm, the paper's figures as time series, and a blueprint.

The same ``RerunLogger`` draws a live run block by block and a replay from an MCAP log, so both
give the same entity paths and blueprint. Everything goes through ``send_columns`` (one call per
entity and block); the only ``log`` calls are static geometry and series styles.
"""

from __future__ import annotations

import sys
import uuid
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..result import block_arrays
from .kinematics import ArmKinematics, wxyz_to_xyzw
from .topics import TF_EVERY

APP_ID = "ioc_mujoco"
TRAIL_EVERY = 100  # steps between frames of the tip's trace (10 Hz)
TRAIL_SAMPLES = 100  # 3D samples (100 Hz) a trace frame spans: the last 1 s
GHOST_ALPHA = 0.25
TRACKING = ("q_ref", "q (plant)", "x̂1 (neural)")  # the columns of tracking/<joint>
TRACKING_COLOURS = [(150, 150, 150), (31, 119, 180), (255, 127, 14)]
PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75)]


def _z_to(direction: np.ndarray) -> np.ndarray:
    """xyzw quaternion turning +Z onto ``direction`` (Rerun capsules lie along +Z)."""
    d = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.array([1.0, 0, 0, 0]) if d[2] < 0 else np.array([0.0, 0, 0, 1])
    angle = np.arctan2(s, float(z @ d))
    axis = axis / s * np.sin(angle / 2)
    return np.array([axis[0], axis[1], axis[2], np.cos(angle / 2)])


def _series(name: str, origin: str) -> rrb.TimeSeriesView:
    """A time series that shows the whole run, not a window that follows the cursor."""
    whole = rrb.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    return rrb.TimeSeriesView(name=name, origin=origin, axis_x=rrb.TimeAxis(view_range=whole))


def blueprint(joint_names: tuple[str, ...], reach: float = 0.52) -> rrb.Blueprint:
    """3D arm and torques on the left, Fig. 1 per joint in the middle, identifier on the right."""
    eye = rrb.EyeControls3D(
        position=[0.0, -1.25 * reach, 1.75 * reach], look_target=[0.0, 0.0, 0.0], eye_up=[0, 0, 1]
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="arm (ghost: reference)", origin="/arm", eye_controls=eye),
                _series("torque u (Fig. 2)", "/torque"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                *[
                    _series(f"{j}: q_ref, q, neural x̂ (Fig. 1)", f"/tracking/{j}")
                    for j in joint_names
                ]
            ),
            rrb.Vertical(
                rrb.Tabs(
                    _series("identification error", "/identifier/error"),
                    _series("weights", "/identifier/weights"),
                ),
                _series("V (control Lyapunov function)", "/controller/V"),
                _series("l(x): (10) holds where ≥ 0", "/controller/l"),
            ),
            column_shares=[2, 2, 1.5],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


def open_stream(
    recording_id: str | None,
    joint_names: tuple[str, ...],
    rrd: Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
) -> rr.RecordingStream:
    """A recording stream to an .rrd file and/or a viewer, with the default blueprint."""
    stream = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()))
    stream.set_log_time_enabled(False)
    sinks = []
    if rrd is not None:
        rrd.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd)))
    if spawn:
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    if connect is not None:
        sinks.append(rr.GrpcSink(connect))
    if sinks:
        stream.set_sinks(*sinks, default_blueprint=blueprint(joint_names))
    return stream


def finish(stream: rr.RecordingStream) -> None:
    """Flush and close a stream; an unreachable viewer (``--connect``, ``--spawn``) is a
    warning, not an error: the .rrd file is complete either way."""
    try:
        stream.flush()
    except RuntimeError as exc:
        print(f"ioc-mujoco: warning: Rerun viewer: {str(exc).splitlines()[0]}", file=sys.stderr)
    finally:
        stream.disconnect()


class RerunLogger:
    """Logs blocks of a run's arrays (the names of a Result's arrays) to one stream."""

    def __init__(self, stream: rr.RecordingStream, model: mujoco.MjModel, joints, period: float):
        self.stream = stream
        self.joints = tuple(joints)
        self.period_ns = int(round(period * 1e9))
        self.kin = ArmKinematics(model)
        self._tips: list[np.ndarray] = []  # 3D samples of the tip, for the trace
        self._tip_steps: list[int] = []

    def log_static(self) -> None:
        log = self.stream.log
        for cap in self.kin.capsules():
            for root, alpha in (("arm", 1.0), ("arm/ghost", GHOST_ALPHA)):
                rgba = (np.array(cap.rgba) * [1, 1, 1, alpha] * 255).astype(np.uint8)
                log(
                    f"{root}/{cap.body}/geom",
                    rr.Capsules3D(
                        lengths=[float(np.linalg.norm(cap.b - cap.a))],
                        radii=[cap.radius],
                        translations=[cap.a],
                        quaternions=[_z_to(cap.b - cap.a)],
                        colors=[rgba],
                    ),
                    static=True,
                )
        log("arm/tip_trace", rr.LineStrips3D.from_fields(radii=[0.004], colors=[[230, 60, 60]]),
            static=True)  # fmt: skip
        joints, colours = self.joints, [PALETTE[i % len(PALETTE)] for i in range(len(self.joints))]
        for j in joints:  # Fig. 1: one entity per joint, three series
            log(f"tracking/{j}", rr.SeriesLines(names=list(TRACKING), colors=TRACKING_COLOURS),
                static=True)  # fmt: skip
        log("torque", rr.SeriesLines(names=[f"u {j}" for j in joints], colors=colours),
            static=True)  # fmt: skip
        log("identifier/error", rr.SeriesLines(names=[f"{j} e{k}" for j in joints for k in (1, 2)]),
            static=True)  # fmt: skip
        log(
            "identifier/weights",
            rr.SeriesLines(names=[f"{j} w{a}{b}" for j in joints for a in (1, 2) for b in (1, 2)]),
            static=True,
        )
        log("controller/V", rr.SeriesLines(names=[f"V {j}" for j in joints], colors=colours),
            static=True)  # fmt: skip
        log("controller/l", rr.SeriesLines(names=[f"l {j}" for j in joints], colors=colours),
            static=True)  # fmt: skip

    def _times(self, steps: np.ndarray) -> list[rr.TimeColumn]:
        ns = steps.astype(np.int64) * self.period_ns
        return [
            rr.TimeColumn("step", sequence=steps),
            rr.TimeColumn("sim_time", duration=ns.astype("timedelta64[ns]")),
        ]

    def _scalars(self, entity: str, times, values: np.ndarray, keep=None) -> None:
        if keep is not None:
            if not keep.any():
                return
            values, times = values[keep], self._times(times[keep])
        self.stream.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values))

    def log_block(self, a: dict[str, np.ndarray], steps: np.ndarray) -> None:
        """Time series for every step, 3D poses at 100 Hz, the tip's trace at 10 Hz."""
        times = self._times(steps)  # built once, shared by every entity of the block
        controlled = ~np.isnan(a["u"][:, 0])  # no torque nor cost on the final state
        count = len(steps)
        # A few multi-column entities rather than one per series: every row of an entity carries
        # a row id and two time stamps, so this halves the .rrd and Rerun's encoding work.
        for i, j in enumerate(self.joints):
            fig1 = np.stack([a["q_ref"][:, i], a["q"][:, i], a["xhat"][:, i, 0]], axis=1)
            self._scalars(f"tracking/{j}", times, fig1)
        self._scalars("identifier/error", times, a["ident_error"].reshape(count, -1))
        self._scalars("identifier/weights", times, a["weights"].reshape(count, -1))
        for entity, key in (("torque", "u"), ("controller/V", "V"), ("controller/l", "l")):
            self._scalars(entity, steps, a[key], keep=controlled)
        keep = steps % TF_EVERY == 0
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

    def _trace(self, s3: np.ndarray, tip: np.ndarray) -> None:
        self._tips.extend(tip)
        self._tip_steps.extend(s3.tolist())
        frames = [k for k, s in enumerate(self._tip_steps) if s % TRAIL_EVERY == 0 and s >= s3[0]]
        if not frames:
            return
        strips = [np.array(self._tips[max(0, k - TRAIL_SAMPLES) : k + 1]) for k in frames]
        self.stream.send_columns(
            "arm/tip_trace",
            indexes=self._times(np.array([self._tip_steps[k] for k in frames])),
            columns=rr.LineStrips3D.columns(strips=strips),
        )
        del self._tips[: max(0, len(self._tips) - TRAIL_SAMPLES)]
        del self._tip_steps[: max(0, len(self._tip_steps) - TRAIL_SAMPLES)]


class RerunSink:
    """The live Rerun sink: a passive loop observer around ``RerunLogger``.

    The stream is opened by ``open_stream()`` on first use, so that on a writer thread its setup
    (about 10 ms: the blueprint, the file sink) overlaps the first block of simulation. Blocks
    are gathered and sent every ``flush_steps`` steps: each ``send_columns`` call costs about
    0.1 ms however many rows it carries, so fewer, longer columns are cheaper per step.
    """

    def __init__(self, open_stream, model, joint_names, period, q_ref, dq_ref, flush_steps=5000):
        self._open = lambda: RerunLogger(open_stream(), model, joint_names, period)
        self.logger: RerunLogger | None = None
        self.n = len(joint_names)
        self.q_ref, self.dq_ref = q_ref, dq_ref
        self.flush_steps = flush_steps
        self._rows = None
        self._lo = self._hi = 0
        self._closed = False

    def _started(self) -> RerunLogger:
        if self.logger is None:
            self.logger = self._open()
            self.logger.log_static()
        return self.logger

    def __call__(self, rows: np.ndarray, lo: int, hi: int) -> None:
        self._started()
        if self._rows is None:
            self._rows, self._lo = rows, lo
        self._hi = hi
        if self._hi - self._lo >= self.flush_steps:
            self.flush()

    def flush(self) -> None:
        if self._rows is None or self._hi <= self._lo:
            return
        lo, hi = self._lo, self._hi
        arrays = block_arrays(self._rows, lo, hi, self.n, self.q_ref, self.dq_ref)
        self._started().log_block(arrays, np.arange(lo, hi))
        self._lo = hi

    def close(self) -> None:
        if self._closed:
            return
        logger = self._started()
        self.flush()
        finish(logger.stream)
        self._closed = True
