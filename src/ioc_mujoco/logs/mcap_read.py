"""Read a run back from its MCAP file alone: scenario, model, and every topic as arrays.

The file is read sequentially with the ``mcap`` package's StreamReader, so a file whose writer
was killed (no summary, no footer, a torn last chunk) still yields every complete chunk; the
caller is told that it was recovered. Chunks written by ioc-mujoco hold one channel's
fixed-size messages and are decoded with numpy in one go; any other chunk falls back to the
record-by-record path and protobuf decoding.

Every CRC is checked (``mcap_writer`` fills them all). What can be recovered is, with a
``problem`` to warn of: a torn file, a chunk that fails its CRC (the chunks before it), a summary
section that fails its CRC (the data section does not need it). What cannot is a LogError: a
metadata map or an attachment that fails its CRC, or a data section that fails the DataEnd CRC
(the file was altered after it was written, and no record says where).
"""

from __future__ import annotations

import dataclasses
import json
import struct
import tomllib
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata
from mcap.stream_reader import (
    CRCValidationError,
    StreamReader,
    breakup_chunk,
    get_chunk_data_stream,
)
from mcap.writer import RecordBuilder

from ..errors import LogError
from . import schema
from .mcap_sink import (
    ASSET_PREFIX,
    MODEL_ATTACHMENT,
    SCENARIO_METADATA,
    SIGNALS_TOPIC,
    SUMMARY_METADATA,
)
from .mcap_writer import METADATA_CRC, message_dtype, metadata_crc
from .topics import (
    APPLIED,
    ARM_TOPICS,
    CONTACTS_TOPIC,
    MEASUREMENT,
    NEURAL_TOPICS,
    TF_TOPIC,
    TOPICS,
    Topic,
)

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class RunLog:
    """A run as its log tells it. ``arrays`` has the names and shapes of a Result's arrays."""

    path: Path
    scenario: dict
    scenario_toml: str
    metadata: dict[str, str]
    model_xml: str
    joint_names: tuple[str, ...]
    period: float
    steps: np.ndarray  # the step of each row
    arrays: dict[str, np.ndarray]
    summary: dict | None
    recovered: bool
    problem: str | None = None  # what was wrong with a recovered file
    counts: dict[str, int] = field(default_factory=dict)
    assets: dict[str, bytes] = field(default_factory=dict)  # the model's mesh/texture files
    signal_names: tuple[str, ...] = ()  # columns of arrays["signals"], a controller's signals()
    contacts: object = None  # arms.contacts.ContactPoints of /arm/contacts (None: no topic)

    @property
    def t(self) -> np.ndarray:
        return self.steps * self.period


class _Channels:
    """Messages gathered per topic: sequences and raw payloads, in file order."""

    def __init__(self):
        self.topic: dict[int, str] = {}
        self.seq: dict[str, list[np.ndarray]] = defaultdict(list)
        self.payload: dict[str, list] = defaultdict(list)  # np (m, size) arrays or bytes lists
        self.reached: dict[str, int] = {}  # per topic: one past the last step read so far

    def add_chunk(self, chunk: Chunk) -> bool:
        """The vectorized path; False when the chunk is not one channel of fixed-size records."""
        if chunk.compression == "zstd":
            raw = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        elif chunk.compression == "":
            raw = chunk.data
        else:
            return False
        if chunk.uncompressed_crc and zlib.crc32(raw) != chunk.uncompressed_crc:
            raise _ChunkDamaged
        if len(raw) < 9 or raw[0] != 0x05:
            return False
        size = 9 + int.from_bytes(raw[1:9], "little")
        if len(raw) % size:
            return False
        payload = size - 9 - 22
        recs = np.frombuffer(raw, message_dtype(np.dtype((np.void, payload))))
        if not (
            np.all(recs["opcode"] == 5) and np.all(recs["channel_id"] == recs["channel_id"][0])
        ):
            return False
        topic = self.topic.get(int(recs["channel_id"][0]))
        if topic is None:
            return False
        data = np.frombuffer(raw, np.uint8).reshape(len(recs), size)[:, size - payload :]
        self.seq[topic].append(recs["sequence"].astype(np.int64))
        self.payload[topic].append(data)
        self.reached[topic] = int(self.seq[topic][-1][-1]) + 1
        return True

    def add_message(self, msg: Message) -> None:
        topic = self.topic.get(msg.channel_id)
        if topic is not None:
            self.seq[topic].append(np.array([msg.sequence], np.int64))
            self.payload[topic].append([msg.data])
            self.reached[topic] = msg.sequence + 1

    def rows(self, topic: str) -> int:
        return sum(len(s) for s in self.seq.get(topic, ()))

    def frontier(self) -> int:
        """The first step some topic has not reached yet: every message of a step before it
        has been read (each topic is written in step order)."""
        topics = set(self.topic.values()) - {TF_TOPIC, CONTACTS_TOPIC}  # sparse ones
        return min((self.reached.get(t, 0) for t in topics), default=0)

    def take(self, cut: int) -> _Channels:
        """Move the messages of steps before ``cut`` into a new set of channels."""
        out = _Channels()
        out.topic, out.reached = self.topic, self.reached
        for topic in list(self.seq):
            seqs, pays = self.seq[topic], self.payload[topic]
            keep_s, keep_p = [], []
            for seq, pay in zip(seqs, pays, strict=True):
                k = int(np.searchsorted(seq, cut))
                if k:
                    out.seq[topic].append(seq[:k])
                    out.payload[topic].append(pay[:k])
                if k < len(seq):
                    keep_s.append(seq[k:])
                    keep_p.append(pay[k:])
            self.seq[topic], self.payload[topic] = keep_s, keep_p
        return out


class _ChunkDamaged(McapError):
    """A chunk whose records fail its CRC."""


class _CheckedReader(StreamReader):
    """The mcap StreamReader, checking attachment CRCs too (it reads past them)."""

    def _read_record(self, opcode: int, length: int):
        if opcode != Opcode.ATTACHMENT:
            return super()._read_record(opcode, length)
        s = self._stream
        log_time, create_time = s.read8(), s.read8()
        name, media_type = s.read_prefixed_string(), s.read_prefixed_string()
        data = s.read(s.read8())
        crc = s.read4()
        att = Attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
        )
        if crc:
            again = RecordBuilder()
            att.write(again)  # the mcap package's own serialization ends with the CRC
            if int.from_bytes(again.end()[-4:], "little") != crc:
                raise _Altered(f"attachment '{name}' fails its CRC")
        return att


class _Altered(McapError):
    """A record that fails its CRC and cannot be read around."""


ALTERED = "the file was altered after it was written"


class _Scan:
    """What the records read so far hold: metadata, attachments, messages, completeness."""

    def __init__(self):
        self.metadata, self.attachments = {}, {}
        self.channels = _Channels()
        self.complete, self.problem = False, None
        self.footer: Footer | None = None

    def records(self, path: Path):
        """Feed every record of the file; yields after each chunk or message (a torn record
        ends the file: what came before it is kept). Raises LogError for a record altered
        where no reading around it is possible."""
        with open(path, "rb") as f:
            reader = _CheckedReader(f, emit_chunks=True, validate_crcs=True)
            try:
                for record in reader.records:
                    if self._feed(record):
                        yield
            except _Altered as exc:
                raise LogError(f"{path}: {exc}: {ALTERED}") from None
            except CRCValidationError as exc:
                if isinstance(exc.record, DataEnd):
                    raise LogError(f"{path}: the data section fails its CRC: {ALTERED}") from None
                self.problem = "damaged: a chunk fails its CRC"
            except _ChunkDamaged:
                self.problem = "damaged: a chunk fails its CRC"
            except (EndOfFile, struct.error):  # struct: the file ends inside a record's header
                self.problem = "truncated: the file ends before its footer"
            except Exception as exc:
                self.problem = f"damaged: {str(exc).splitlines()[0] if str(exc) else exc!r}"
        if self.complete and not _summary_crc_holds(path, self.footer):
            self.complete = False  # the data are whole, the index is not: say so
            self.problem = "damaged: the summary section (the index) fails its CRC"

    def _feed(self, record) -> bool:
        channels = self.channels
        if isinstance(record, Channel):
            channels.topic[record.id] = record.topic
        elif isinstance(record, Chunk):
            if not channels.add_chunk(record):
                for inner in breakup_chunk(record, validate_crc=True):
                    if isinstance(inner, Channel):
                        channels.topic[inner.id] = inner.topic
                    elif isinstance(inner, Message):
                        channels.add_message(inner)
            return True
        elif isinstance(record, Message):
            channels.add_message(record)
            return True
        elif isinstance(record, Metadata):
            data = dict(record.metadata)
            if METADATA_CRC in data and data[METADATA_CRC] != metadata_crc(data):
                raise _Altered(f"metadata '{record.name}' fails its CRC")
            data.pop(METADATA_CRC, None)
            self.metadata[record.name] = data
        elif isinstance(record, Attachment):
            self.attachments[record.name] = record.data
        elif isinstance(record, Footer):
            self.complete, self.footer = True, record
        return False


def _summary_crc_holds(path: Path, footer: Footer) -> bool:
    """The footer's CRC of the summary section: its bytes and the footer's up to the CRC."""
    if not footer.summary_crc or not footer.summary_start:
        return True
    crc = 0
    with open(path, "rb") as f:
        end = f.seek(0, 2) - len(MAGIC) - 4
        f.seek(footer.summary_start)
        left = end - footer.summary_start
        while left > 0:
            piece = f.read(min(left, 1 << 20))
            if not piece:
                return False
            crc = zlib.crc32(piece, crc)
            left -= len(piece)
    return crc == footer.summary_crc


def _scan(path: Path) -> tuple[dict, dict, _Channels, bool, str | None]:
    """All records of the file; returns metadata, attachments, messages, complete?, problem."""
    scan = _Scan()
    for _ in scan.records(path):
        pass
    return scan.metadata, scan.attachments, scan.channels, scan.complete, scan.problem


def _decode(topic: Topic, n: int, names: tuple[str, ...], payloads: list) -> dict[str, np.ndarray]:
    """Field arrays (m, n) of one topic from its payloads (fixed layout, else protobuf)."""
    layout = schema.TopicLayout(topic.message, n, names)
    ref = np.zeros(1, layout.dtype)  # the constant bytes every message of this layout has
    layout.fill_constants(ref)
    blocks = []
    for part in payloads:
        if isinstance(part, np.ndarray) and part.shape[1] == layout.size:
            arr = np.ascontiguousarray(part).reshape(-1).view(layout.dtype)
            if all(
                np.array_equal(arr[k], np.broadcast_to(ref[k], arr[k].shape))
                for k in layout.dtype.names
                if k.startswith("_")
            ):
                blocks.append({f: arr[f].astype(float) for f in topic.fields})
                continue
        blocks.append(_decode_protobuf(topic, n, part))
    return {f: np.concatenate([b[f] for b in blocks]) for f in topic.fields}


def _decode_protobuf(topic: Topic, n: int, part) -> dict[str, np.ndarray]:
    cls = schema.message_class(topic.message)
    rows = [bytes(r) for r in part] if isinstance(part, np.ndarray) else part
    out = {f: np.full((len(rows), n), np.nan) for f in topic.fields}
    for i, data in enumerate(rows):
        msg = cls.FromString(data)
        for f in topic.fields:
            values = list(getattr(msg, f))
            if len(values) != n:
                raise LogError(f"{topic.name}: field {f} has {len(values)} values, not {n}")
            out[f][i] = values
    return out


def _check_file(path: Path) -> None:
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a folder, not an MCAP file")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None
    if not head:
        raise LogError(f"{path}: empty file")
    if head != MAGIC:
        raise LogError(f"{path}: not an MCAP file (bad magic bytes)")


def _header(path: Path, metadata: dict, attachments: dict) -> dict:
    """The RunLog fields that the file's first records give: scenario, names, model."""
    meta = metadata.get(SCENARIO_METADATA)
    if meta is None or "toml" not in meta:
        raise LogError(f"{path}: an MCAP file, but not an ioc-mujoco log (no 'scenario' metadata)")
    if MODEL_ATTACHMENT not in attachments:
        raise LogError(f"{path}: ioc-mujoco log without its '{MODEL_ATTACHMENT}' attachment")
    try:
        scenario = tomllib.loads(meta["toml"])
        names = tuple(json.loads(meta["joint_names"]))
        period = int(meta["control_period_ns"]) * 1e-9
    except (KeyError, ValueError) as exc:
        raise LogError(f"{path}: corrupt 'scenario' metadata: {exc}") from None
    assets = {
        k[len(ASSET_PREFIX) :]: v for k, v in attachments.items() if k.startswith(ASSET_PREFIX)
    }
    return dict(
        path=path,
        scenario=scenario,
        scenario_toml=meta["toml"],
        metadata=meta,
        model_xml=attachments[MODEL_ATTACHMENT].decode(),
        joint_names=names,
        period=period,
        assets=assets,
    )


def _assemble(meta: dict, names: tuple, channels: _Channels, path: Path):
    """steps, arrays, message counts and signal names of the messages in ``channels``."""
    n = len(names)
    state_topic = TOPICS[0].name
    if not channels.seq.get(state_topic):
        raise LogError(f"{path}: holds no complete block of {state_topic} messages")
    steps = np.concatenate(channels.seq[state_topic])
    order = np.argsort(steps, kind="stable")
    steps = steps[order]
    arrays: dict[str, np.ndarray] = {}
    counts = {}
    registered = set(channels.topic.values())
    for topic in TOPICS + (MEASUREMENT, APPLIED):
        if not channels.seq.get(topic.name):
            if topic.name in registered:  # none in this piece (the final state has no cost)
                for name, _ in topic.fields.values():
                    shape = (len(steps), n) + tuple(_TRAILING.get(name, ()))
                    arrays.setdefault(name, np.full(shape, np.nan))
            continue
        seq = np.concatenate(channels.seq[topic.name])
        counts[topic.name] = len(seq)
        values = _decode(
            topic, n, names if topic.message == "JointState" else (), channels.payload[topic.name]
        )
        rows = np.minimum(np.searchsorted(steps, seq), len(steps) - 1)  # steps is sorted
        ok = steps[rows] == seq  # a message whose state was lost in a torn file is dropped
        for fname, (name, idx) in topic.fields.items():
            shape = (len(steps), n) + tuple(_TRAILING.get(name, ()))
            arr = arrays.setdefault(name, np.full(shape, np.nan))
            arr[(rows[ok], slice(None)) + idx] = values[fname][ok]
    signal_names = _signals(meta, channels, steps, arrays, counts)
    if channels.seq.get(TF_TOPIC):
        counts[TF_TOPIC] = sum(len(s) for s in channels.seq[TF_TOPIC])
    if "held" in arrays:
        arrays["held"] = arrays["held"] > 0.5
    return steps, arrays, counts, signal_names


def _summary(metadata: dict) -> dict | None:
    if SUMMARY_METADATA in metadata:
        try:
            return json.loads(metadata[SUMMARY_METADATA]["json"])
        except (KeyError, ValueError):
            return None
    return None


def read_log(path: str | Path) -> RunLog:
    """Read an ioc-mujoco MCAP log; raises LogError (one line) for a file that is not one.

    It holds every step in memory; ``iter_log`` reads a log of any length piece by piece.
    """
    path = Path(path)
    _check_file(path)
    metadata, attachments, channels, complete, problem = _scan(path)
    head = _header(path, metadata, attachments)
    steps, arrays, counts, signal_names = _assemble(
        head["metadata"], head["joint_names"], channels, path
    )
    return RunLog(
        **head,
        steps=steps,
        arrays=arrays,
        summary=_summary(metadata),
        recovered=not complete,
        problem=problem if not complete else None,
        counts=counts,
        signal_names=signal_names,
        contacts=_contacts(channels),
    )


def _contacts(channels: _Channels):
    if CONTACTS_TOPIC not in channels.topic.values():
        return None
    from .contacts import decode_contacts

    return decode_contacts(
        channels.seq.get(CONTACTS_TOPIC, []), channels.payload.get(CONTACTS_TOPIC, [])
    )


def read_log_thinned(path: str | Path, max_rows: int = 200_000) -> RunLog:
    """A log read in constant memory, keeping at most about ``max_rows`` evenly spaced states
    (every one, for a log that short) and the last: what a figure of a long run needs."""
    head = log_header(path)
    every = int(head["metadata"].get("mcap_every", "1") or 1)
    total = float(head["scenario"].get("duration", 0.0)) / head["period"] / every
    stride = max(1, int(np.ceil(total / max_rows))) * every
    kept, last, parts = {}, None, []
    for part in iter_log(path):
        pick = part.steps % stride == 0
        parts.append((part.steps[pick], {k: v[pick] for k, v in part.arrays.items()}))
        last = part
        for topic, count in part.counts.items():  # messages read, over every piece
            kept[topic] = kept.get(topic, 0) + count
    if len(last.steps) and (not parts[-1][0].size or parts[-1][0][-1] != last.steps[-1]):
        parts.append((last.steps[-1:], {k: v[-1:] for k, v in last.arrays.items()}))
    steps = np.concatenate([p[0] for p in parts])
    arrays = {k: np.concatenate([p[1][k] for p in parts]) for k in parts[0][1]}
    return dataclasses.replace(last, steps=steps, arrays=arrays, counts=kept)


class _CrcScan(_Scan):
    """A _Scan that checks every chunk's CRC and keeps no message: a file's integrity in
    constant memory, whatever its size."""

    def _feed(self, record) -> bool:
        if isinstance(record, Chunk):
            get_chunk_data_stream(record, validate_crc=True)  # raises CRCValidationError
            return True
        if isinstance(record, Message):
            return True
        return super()._feed(record)


def check_log(path: str | Path) -> str | None:
    """What is wrong with an MCAP file by its own CRCs (those ``read_log`` checks), or None.

    The file is read once, piece by piece. A damage that ``read_log`` recovers from (a torn
    file, a chunk or the summary section failing its CRC) is returned as its ``problem``; one
    it refuses (bad magic bytes, a metadata map, an attachment or the data section failing its
    CRC) as the LogError's message.
    """
    path = Path(path)
    try:
        _check_file(path)
        scan = _CrcScan()
        for _ in scan.records(path):
            pass
    except LogError as exc:
        return str(exc).removeprefix(f"{path}: ")
    if not scan.complete:
        return scan.problem or "truncated: the file ends before its footer"
    return None


def log_header(path: str | Path) -> dict:
    """The scenario, joint names, period and model of a log, from its first records."""
    path = Path(path)
    _check_file(path)
    scan = _Scan()
    for _ in scan.records(path):
        break  # the first message: every header record comes before it
    return _header(path, scan.metadata, scan.attachments)


def iter_log(path: str | Path, rows: int = 20_000, align: int = 1):
    """A log read piece by piece, in constant memory: RunLogs of consecutive steps, about
    ``rows`` states each, every piece but the last ending on a multiple of ``align`` steps.

    The last piece carries the summary, ``recovered`` and ``problem``; ``counts`` are each
    piece's own.
    """
    path = Path(path)
    _check_file(path)
    scan = _Scan()
    head = None
    done = 0  # pieces handed out

    def piece(chans: _Channels, final: bool) -> RunLog:
        steps, arrays, counts, signal_names = _assemble(
            head["metadata"], head["joint_names"], chans, path
        )
        return RunLog(
            **head,
            steps=steps,
            arrays=arrays,
            summary=_summary(scan.metadata) if final else None,
            recovered=final and not scan.complete,
            problem=scan.problem if final and not scan.complete else None,
            counts=counts,
            signal_names=signal_names,
            contacts=_contacts(chans),
        )

    state = TOPICS[0].name
    for _ in scan.records(path):
        if head is None:
            head = _header(path, scan.metadata, scan.attachments)
        if scan.channels.rows(state) < rows + 1:
            continue
        cut = scan.channels.frontier()
        cut -= cut % align
        if cut <= 0:
            continue
        chans = scan.channels.take(cut)
        if chans.rows(state):
            done += 1
            yield piece(chans, final=False)
    if head is None:
        head = _header(path, scan.metadata, scan.attachments)
    if scan.channels.rows(state) or not done:
        yield piece(scan.channels, final=True)


_TRAILING = {"xhat": (2,), "ident_error": (2,), "ptrace": (2,), "weights": (2, 2)}


def _signals(meta: dict, channels, steps: np.ndarray, arrays: dict, counts: dict) -> tuple:
    """A protocol controller's signals: arrays["signals"] (S, columns), NaN where none."""
    from ..control.protocol import signal_columns

    layout = [(str(a), int(b)) for a, b in json.loads(meta.get("signals", "[]"))]
    if not layout:
        return ()
    width = sum(size for _, size in layout)
    arrays["signals"] = np.full((len(steps), width), np.nan)
    if not channels.seq.get(SIGNALS_TOPIC):
        return tuple(signal_columns(layout))
    sig = schema.SignalsLayout(layout)
    seq = np.concatenate(channels.seq[SIGNALS_TOPIC])
    counts[SIGNALS_TOPIC] = len(seq)
    blobs = [
        p if isinstance(p, np.ndarray) else np.frombuffer(b"".join(p), np.uint8)
        for p in channels.payload[SIGNALS_TOPIC]
    ]
    records = np.frombuffer(np.concatenate([b.ravel() for b in blobs]).tobytes(), sig.dtype)
    values = np.concatenate([records[f].reshape(len(records), -1) for f in sig.field_names], axis=1)
    rows = np.minimum(np.searchsorted(steps, seq), len(steps) - 1)
    ok = steps[rows] == seq
    arrays["signals"][rows[ok]] = values[ok]
    return tuple(signal_columns(layout))


def require_topics(log: RunLog) -> RunLog:
    """The log, if it has every topic a replay or a figure draws; a LogError otherwise: the
    arm's, and the neural controller's all or none (a run of another controller has none).

    A topic registered without messages (a file torn after its first chunks) reads as NaN
    rows and passes: replay and plot recover such a file alike.
    """

    def absent(topics):
        return [
            t.name for t in topics if any(name not in log.arrays for name, _ in t.fields.values())
        ]

    neural = absent(NEURAL_TOPICS)
    missing = absent(ARM_TOPICS) + (neural if len(neural) < len(NEURAL_TOPICS) else [])
    if missing:
        raise LogError(f"{log.path}: ioc-mujoco log without topics {', '.join(missing)}")
    return log


def scenario_from_log(path: str | Path) -> dict:
    """The scenario a log was run with, its plant model pointing at the attached MJCF.

    The mass, inertia and damping scales read 1 there: the attached model is already scaled.

    The MJCF goes to a temporary folder that lives as long as the process.
    """
    import atexit
    import shutil
    import tempfile

    log = read_log(path)
    folder = Path(tempfile.mkdtemp(prefix="ioc_mujoco-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    model = folder / MODEL_ATTACHMENT
    model.write_text(log.model_xml)
    for name, blob in log.assets.items():  # the XML names them bare, next to itself
        (folder / Path(name).name).write_bytes(blob)
    data = dict(log.scenario)
    # The attached MJCF already carries the run's perturbations: the multiplicative ones must
    # not be applied a second time (payload and friction are set, not scaled: they may stay).
    neutral = {"mass_scale": 1.0, "inertia_scale": 1.0, "damping_scale": 1.0}
    data["plant"] = {**data["plant"], **neutral, "model": str(model)}
    return data
