"""``RerunLogger``: blocks of a run's arrays drawn into one stream, the same for a live run and
a replay from an MCAP log, so both give the same entity paths. Everything goes through
``send_columns`` (one call per entity and block); the only ``log`` calls are static geometry
and series styles."""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr

from .kinematics import ArmKinematics, wxyz_to_xyzw
from .rerun_envelopes import buckets, envelope
from .rerun_geoms import draw_geom

POSE_HZ = 30.0  # and their 3D arm at most at this rate
POSE_EVERY = 20  # steps between 3D poses of a full-rate recording (50 Hz)
TRAIL_EVERY = 100  # steps between frames of the tip's trace (10 Hz)
TRAIL_SAMPLES = 100  # 3D samples (100 Hz) a trace frame spans: the last 1 s
GHOST_ALPHA = 0.25
CONTACTS_ENTITY = "arm/contact_points"  # world positions of the contacts (logs.contacts)
TRACKING = ("q_ref", "q (plant)", "x̂1 (neural)")  # the columns of tracking/<joint>
TRACKING_COLOURS = [(150, 150, 150), (31, 119, 180), (255, 127, 14)]
MEASURED_COLOUR = (44, 160, 44)  # what the controller read, with a signal chain
PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75)]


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
        chain: bool = False,
    ):
        self.stream = stream
        self.signals = tuple(signals)  # a protocol controller's signal columns
        self.neural = neural  # the neural controller's identifier and cost terms are logged
        self.chain = chain  # a signal chain: what was measured, the torque applied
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
                log(f"{root}/{geom.body}/{leaf}", *draw_geom(geom, rgba), static=True)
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
        if self.chain:  # measured beside true, applied beside commanded, in the same panels
            for i, j in enumerate(joints):
                out.append(
                    (
                        f"tracking/{j}/measured",
                        ["q (measured)"],
                        [MEASURED_COLOUR],
                        lambda a, i=i: a["q_meas"][:, i : i + 1],
                        False,
                    )
                )
            out.append(
                ("torque/applied", [f"applied {j}" for j in joints], None, flat("u_applied"), True)
            )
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
        starts, first = buckets(steps, self.every)
        for entity, _, _, values, control_only in self._series():
            v = values(a).astype(float)
            if control_only:
                v = np.where(controlled[:, None], v, np.nan)
            ok, env = envelope(v, starts)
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
