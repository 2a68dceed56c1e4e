"""The MCAP sink: a passive observer of the loop that writes ``run.mcap`` block by block."""

from __future__ import annotations

import json
import platform
from pathlib import Path

import mujoco
import numpy as np
import tomli_w

from ..arms.contacts import geom_label
from . import schema
from .kinematics import ArmKinematics, wxyz_to_xyzw
from .mcap_writer import BlockMcapWriter, fill_headers, message_dtype
from .outdir import LogWriteError, commit, partial
from .topics import (
    APPLIED,
    ARM_TOPICS,
    CONTACTS_TOPIC,
    MEASUREMENT,
    NEURAL_TOPICS,
    TF_EVERY,
    TF_TOPIC,
    Topic,
    field_values,
    steps_per_sample,
)

PROFILE = ""  # no well-known profile fits; the `scenario` metadata marks an ioc log
SCENARIO_METADATA = "scenario"
SUMMARY_METADATA = "summary"
VERDICT_METADATA = "verdict"  # the run's stability verdict (verdict.Verdict.record), as JSON
MODEL_ATTACHMENT = "model.xml"
SIGNALS_TOPIC = "/controller/signals"
ASSET_PREFIX = "asset/"  # the model's mesh and texture files, by the names its XML uses
# zstd's fast levels: on the 20 s default run's 12.3 MB of chunks, level 1 took 85 ms for
# 7.33 MB, level -3 31 ms for 7.86 MB, lz4 35 ms for 8.94 MB (docs/vector.md); every MCAP
# reader decodes any level.
ZSTD_LEVEL = -3


def versions() -> dict[str, str]:
    from ..resources import version

    return {
        "ioc_mujoco": version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


class McapSink:
    """Writes the run's topics (``topics.ARM_TOPICS``; the neural controller's
    ``NEURAL_TOPICS`` where it ran, ``neural``), /tf, the scenario and the simulated MJCF.

    Called with each block of steps (``run.arms.Block``); ``close`` writes the summary metadata
    and the file's index. The plant is never touched: poses come from a private MjData.
    ``rate`` (Hz) keeps every k-th step only (k = 1 / (rate T), rounded), for long runs; the
    ``scenario`` metadata records k as ``mcap_every``.
    """

    def __init__(
        self,
        path: Path,
        scenario,
        joint_names: tuple[str, ...],
        model: mujoco.MjModel,
        model_xml: str,
        measured: bool = False,
        recording_id: str = "",
        rate: float | None = None,
        assets: dict[str, bytes] | None = None,
        passive: dict[str, list[str]] | None = None,
        signals: list[tuple[str, int]] | None = None,
        neural: bool = True,
        chain: bool = False,
        verdict: dict | None = None,
    ):
        self.path = Path(path)
        self.neural = neural
        self.verdict = verdict  # the run's stability verdict, known before its first step
        self.chain = chain  # a signal chain: what was measured and the applied torque
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # written as run.mcap.partial, renamed by close(): the name appears once it is whole
        self._file = open(partial(self.path), "wb")  # noqa: SIM115 - closed in close()
        try:
            self._open(
                scenario,
                joint_names,
                model,
                model_xml,
                measured,
                recording_id,
                rate,
                assets,
                passive,
                signals,
            )
        except OSError as exc:
            self._file.close()
            partial(self.path).unlink(missing_ok=True)  # nothing of the run was in it yet
            raise self._failed(exc) from exc

    def _failed(self, exc: OSError) -> LogWriteError:
        return LogWriteError(f"cannot write {self.path}: {exc.strerror or exc}")

    def _open(
        self,
        scenario,
        joint_names,
        model,
        model_xml,
        measured,
        recording_id,
        rate,
        assets,
        passive,
        signals,
    ) -> None:
        self.w = BlockMcapWriter(self._file, compression_level=ZSTD_LEVEL, profile=PROFILE)
        self.n = len(joint_names)
        self.period_ns = int(round(scenario.control.period * 1e9))
        self.every = steps_per_sample(rate, scenario.control.period, "mcap_rate")
        self.tf_every = max(TF_EVERY, self.every)
        self.kin = ArmKinematics(model, joint_names)
        self._templates: dict[tuple[int, int], np.ndarray] = {}
        ioc_schema = schema.file_descriptor_set(self.chain)
        ids = {
            m: self.w.register_schema(f"{schema.PACKAGE}.{m}", ioc_schema)
            for m in schema.messages(self.chain)
        }
        self.topics: list[tuple[Topic, int, schema.TopicLayout]] = []
        topics = ARM_TOPICS + (NEURAL_TOPICS if self.neural else ())
        topics += (MEASUREMENT,) if measured or self.chain else ()
        for topic in topics + ((APPLIED,) if self.chain else ()):
            names = joint_names if topic.message == "JointState" else ()
            layout = schema.TopicLayout(topic.message, self.n, names)
            self.topics.append(
                (topic, self.w.register_channel(topic.name, ids[topic.message]), layout)
            )
        tf_schema = self.w.register_schema(
            "foxglove.FrameTransform", schema.frame_transform_descriptor_set()
        )
        self.tf_channel = self.w.register_channel(TF_TOPIC, tf_schema)
        self.contacts_channel = self.w.register_channel(CONTACTS_TOPIC, ids["Contacts"])
        self._contact_layouts: dict[int, schema.ContactsLayout] = {}
        self.signals = None
        if signals:  # a protocol controller's signals(), under a schema generated for them
            self.signals = schema.SignalsLayout(list(signals))
            sig_schema = self.w.register_schema(
                f"{schema.PACKAGE}.{schema.SignalsLayout.MESSAGE}", self.signals.descriptor_set()
            )
            self.signals_channel = self.w.register_channel(SIGNALS_TOPIC, sig_schema)
        pairs, _, _ = self.kin.frame_tree(np.zeros((1, len(joint_names))))
        self.tf_layouts = [schema.FrameTransformLayout(p, c) for p, c in pairs]
        self.tf_dtype = message_dtype([lay.dtype for lay in self.tf_layouts], len(pairs))
        self.w.add_metadata(
            SCENARIO_METADATA,
            {
                "toml": tomli_w.dumps(scenario.to_dict()),
                "seed": str(scenario.seed),
                "joint_names": json.dumps(list(joint_names)),
                "control_period_ns": str(self.period_ns),
                "tf_every": str(self.tf_every),
                "mcap_every": str(self.every),
                "rerun_recording_id": recording_id,
                "passive": json.dumps(passive or {}),
                "signals": json.dumps([list(x) for x in signals or []]),
                "contact_geoms": json.dumps([geom_label(model, g) for g in range(model.ngeom)]),
                **versions(),
            },
        )
        if self.verdict is not None:  # at the start: a torn log keeps it too
            self.w.add_metadata(VERDICT_METADATA, {"json": json.dumps(self.verdict)})
        self.w.add_attachment(MODEL_ATTACHMENT, "application/xml", model_xml.encode())
        for name, data in (assets or {}).items():  # meshes and textures the model reads
            self.w.add_attachment(ASSET_PREFIX + name, "application/octet-stream", data)

    def __call__(self, block) -> None:
        try:
            self._block(block)
        except OSError as exc:  # a full disk: the chunks written so far stay readable
            raise self._failed(exc) from exc

    def _block(self, block) -> None:
        arrays = block.arrays()
        steps = block.steps
        if self.every > 1:  # keep every k-th step (the final state is added by close)
            pick = steps % self.every == 0
            self._last = {k: v[-1:] for k, v in arrays.items()}, steps[-1:]
            arrays = {k: v[pick] for k, v in arrays.items()}
            steps = steps[pick]
            if not len(steps):
                return
        if block.contacts is not None:
            self._write_contacts(block.contacts, steps)
        self._write(arrays, steps)

    def _write_contacts(self, cp, steps: np.ndarray) -> None:
        """The contacts of the kept steps, one message per step in contact, as runs of steps
        with equal counts (one message layout per run)."""
        cp_steps = cp.step
        keep = np.isin(cp_steps, steps)
        if not keep.any():
            return
        cp_steps = cp_steps[keep]
        geom, pos, dist = cp.geom[keep], cp.pos[keep], cp.dist[keep]
        seq, first, counts = np.unique(cp_steps, return_index=True, return_counts=True)
        cuts = np.flatnonzero(np.diff(counts)) + 1  # where the count changes
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(seq)], strict=True):
            c = int(counts[lo])
            rows = (first[lo:hi, None] + np.arange(c)).ravel()  # contacts of these steps
            m = hi - lo
            values = {
                "geom1": geom[rows, 0].reshape(m, c),
                "geom2": geom[rows, 1].reshape(m, c),
                "position": pos[rows].reshape(m, 3 * c),
                "distance": dist[rows].reshape(m, c),
            }
            layout = self._contact_layouts.setdefault(c, schema.ContactsLayout(c))
            records = np.zeros(m, message_dtype(layout.dtype))  # the template cache is per
            layout.fill_constants(records["data"])  # channel and length, not per layout
            for fname, column in values.items():
                records["data"][fname] = column
            times = fill_headers(records, self.contacts_channel, seq[lo:hi], self.period_ns)
            self.w.write_block(self.contacts_channel, records, times, flush=False)

    def _write(self, arrays: dict, steps: np.ndarray) -> None:
        if self.neural:
            arrays["held"] = arrays["l"] >= 0
        controlled = ~np.isnan(arrays["u"][:, 0])
        for topic, channel, layout in self.topics:
            mask = controlled if topic.controlled_only else slice(None)
            values = {f: field_values(arrays, spec)[mask] for f, spec in topic.fields.items()}
            self._emit(channel, layout, steps[mask], values)
        if self.signals is not None and "signals" in arrays:
            values = self.signals.columns(arrays["signals"][controlled])
            self._emit(self.signals_channel, self.signals, steps[controlled], values)
        self._write_tf(arrays["q"], steps)
        self.w.flush()  # once per block: the block is on disk before the next one starts

    def _emit(self, channel: int, layout, seq: np.ndarray, values: dict) -> None:
        """One block of one channel's messages: the steps ``seq`` and each field's values."""
        records = self._template(channel, layout, len(seq))
        for fname, column in values.items():
            records["data"][fname] = column
        times = fill_headers(records, channel, seq, self.period_ns)
        self.w.write_block(channel, records, times, flush=False)

    def _template(self, channel: int, layout, count: int) -> np.ndarray:
        """A block of records with the protobuf constants in place, reused from block to block
        of a channel: every other byte is rewritten by the caller, and the writer has
        compressed the last one before it returns."""
        key = (channel, count)
        cached = self._templates.get(key)
        if cached is None:
            cached = np.zeros(count, message_dtype(layout.dtype))
            layout.fill_constants(cached["data"])
            self._templates = {k: v for k, v in self._templates.items() if k[1] == count}
            self._templates[key] = cached
        return cached

    def _write_tf(self, q: np.ndarray, steps: np.ndarray) -> None:
        keep = steps % self.tf_every == 0
        if not keep.any():
            return
        seq = steps[keep]
        _, trans, rots = self.kin.frame_tree(q[keep])
        records = np.zeros(len(seq), self.tf_dtype)
        per = len(self.tf_layouts)
        times, stamp = None, None
        for i, layout in enumerate(self.tf_layouts):
            times = fill_headers(records, self.tf_channel, seq, self.period_ns, suffix=f"_{i}")
            stamp = stamp or layout.stamp(times)
            layout.fill(records[f"data_{i}"], stamp, trans[:, i], wxyz_to_xyzw(rots[:, i]))
        self.w.write_block(
            self.tf_channel, records, np.repeat(times, per), per_item=per, flush=False
        )

    def close(self, summary: dict | None = None) -> None:
        """Write the last state, the summary and the index, and give the file its name.

        After a failed write (a full disk) the file is still closed and named: a reader
        recovers every chunk before the failure.
        """
        if self._file.closed:
            return
        error = None
        try:
            last = getattr(self, "_last", None)
            if last is not None and last[1][0] % self.every != 0:  # the run's last state too
                self._write(*last)
            if summary is not None:
                from ..run.metrics import json_safe

                self.w.add_metadata(SUMMARY_METADATA, {"json": json.dumps(json_safe(summary))})
            self.w.finish()
        except OSError as exc:
            error = exc
        try:
            self._file.close()  # flushes what is buffered: it may fail on a full disk too
        except OSError as exc:
            error = error or exc
        commit(self.path)
        if error is not None:
            raise self._failed(error) from error
