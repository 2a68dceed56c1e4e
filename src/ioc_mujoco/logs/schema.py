"""Protobuf schemas of the MCAP topics, built at run time (no protoc), and a vectorized encoder.

Every ioc message is a set of per-joint arrays: packed ``repeated double`` (or ``bool``) fields,
plus the constant joint names of JointState. For a fixed number of joints each message therefore
has a fixed byte layout, so a whole block of steps is encoded with numpy in one go
(``TopicLayout``). The protobuf runtime decodes what it writes; tests check the bytes against
``SerializeToString`` of the message classes built from the same descriptors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "ioc_mujoco"

# message name -> [(field name, type)], type: "double" | "bool" | "string"; all repeated.
MESSAGES: dict[str, list[tuple[str, str]]] = {
    "JointState": [
        ("name", "string"),
        ("position", "double"),
        ("velocity", "double"),
        ("effort", "double"),
    ],
    "JointPair": [("position", "double"), ("velocity", "double")],
    "NeuronWeights": [
        ("w1_1", "double"),
        ("w1_2", "double"),
        ("w2_1", "double"),
        ("w2_2", "double"),
    ],
    "Covariance": [("trace1", "double"), ("trace2", "double")],
    "JointEffort": [("effort", "double")],
    "CostTerms": [
        ("V", "double"),
        ("dV", "double"),
        ("yu", "double"),
        ("l", "double"),
        ("condition10_held", "bool"),
    ],
    # the contact points of one step: geom ids (names: the log's contact_geoms metadata),
    # world positions (x, y, z per contact) and signed distances (< 0: penetration)
    "Contacts": [
        ("geom1", "fixed32"),
        ("geom2", "fixed32"),
        ("position", "double"),
        ("distance", "double"),
    ],
}

_TYPES = {
    "double": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
    "bool": descriptor_pb2.FieldDescriptorProto.TYPE_BOOL,
    "string": descriptor_pb2.FieldDescriptorProto.TYPE_STRING,
    "fixed32": descriptor_pb2.FieldDescriptorProto.TYPE_FIXED32,
}
_WIRE = {"double": (8, "<f8"), "bool": (1, "u1"), "fixed32": (4, "<u4")}  # bytes, dtype


# written only by runs with a signal chain (the applied torque), so that a run without one
# writes the same file as before the chain existed
CHAIN_MESSAGES = ("JointEffort",)


def messages(chain: bool = False) -> tuple[str, ...]:
    """The message types a run's file registers."""
    return tuple(m for m in MESSAGES if chain or m not in CHAIN_MESSAGES)


def _file_descriptor(chain: bool = True) -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(
        name="ioc_mujoco.proto", package=PACKAGE, syntax="proto3"
    )
    for name in messages(chain):
        flds = MESSAGES[name]
        msg = fd.message_type.add(name=name)
        for number, (fname, ftype) in enumerate(flds, start=1):
            msg.field.add(
                name=fname,
                number=number,
                type=_TYPES[ftype],
                label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
            )
    return fd


_POOL = descriptor_pool.DescriptorPool()
_FILE = _POOL.Add(_file_descriptor())


def message_class(name: str):
    """The generated protobuf class of ``ioc_mujoco.<name>``."""
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}"))


def file_descriptor_set(chain: bool = False) -> bytes:
    """The serialized FileDescriptorSet that the MCAP Schema records of ioc messages carry
    (``chain``: with the chain's messages)."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(_file_descriptor(chain))
    return fds.SerializeToString()


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _packed(number: int, fname: str, ftype: str, count: int) -> tuple[list, dict]:
    """The dtype entries and constant header bytes of one packed repeated field of ``count``
    values: its tag and length are constants, its values a slot named after the field."""
    width, dtype = _WIRE[ftype]
    head = _varint((number << 3) | 2) + _varint(width * count)  # wire type 2: packed
    entries = [(f"_{fname}", "u1", (len(head),)), (fname, dtype, (count,))]
    return entries, {f"_{fname}": np.frombuffer(head, np.uint8)}


class _FixedLayout:
    """A message whose every instance has the same bytes but for its value slots."""

    _consts: dict[str, np.ndarray]

    def fill_constants(self, arr: np.ndarray) -> None:
        for key, value in self._consts.items():
            arr[key] = value


@dataclass
class TopicLayout(_FixedLayout):
    """Fixed byte layout of one message type for n joints: constant headers, value slots.

    ``dtype`` is a packed numpy structured dtype whose itemsize is the message length; value
    fields are named after the protobuf fields, constant header fields start with '_'.
    """

    message: str
    n: int
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        fields, consts = [], {}
        for number, (fname, ftype) in enumerate(MESSAGES[self.message], start=1):
            tag = _varint((number << 3) | 2)  # wire type 2: length-delimited (packed or string)
            if ftype == "string":
                blob = b"".join(tag + _varint(len(s.encode())) + s.encode() for s in self.names)
                fields.append((f"_{fname}", "u1", (len(blob),)))
                consts[f"_{fname}"] = np.frombuffer(blob, np.uint8)
                continue
            entries, const = _packed(number, fname, ftype, self.n)
            fields += entries
            consts.update(const)
        self.dtype = np.dtype(fields)
        self.size = self.dtype.itemsize
        self._consts = consts

    def encode(self, **values: np.ndarray) -> np.ndarray:
        """Messages for a block: each value (B, n); returns a (B,) array of this dtype."""
        count = len(next(iter(values.values())))
        arr = np.zeros(count, self.dtype)
        self.fill_constants(arr)
        for key, value in values.items():
            arr[key] = value
        return arr


@dataclass
class ContactsLayout(_FixedLayout):
    """Fixed byte layout of an ``ioc_mujoco.Contacts`` message of ``count`` contact points.

    Messages of one count share it: a block's contacts are written as runs of equal counts.
    """

    count: int

    def __post_init__(self) -> None:
        sizes = {"geom1": 1, "geom2": 1, "position": 3, "distance": 1}
        fields, consts = [], {}
        for number, (fname, ftype) in enumerate(MESSAGES["Contacts"], start=1):
            entries, const = _packed(number, fname, ftype, sizes[fname] * self.count)
            fields += entries
            consts.update(const)
        self.dtype = np.dtype(fields)
        self._consts = consts


def padded_varint(values: np.ndarray, width: int = 5) -> np.ndarray:
    """Non-negative integers as fixed-width protobuf varints, (len, width) uint8.

    Protobuf decoders accept redundant continuation bytes, so a fixed width keeps a message's
    layout fixed while its timestamp grows. Five bytes hold 35 bits.
    """
    v = np.asarray(values, np.uint64)
    out = np.empty((len(v), width), np.uint8)
    for i in range(width):
        byte = (v >> np.uint64(7 * i)) & np.uint64(0x7F)
        out[:, i] = byte | (np.uint64(0x80) if i < width - 1 else np.uint64(0))
    return out


@dataclass
class FrameTransformLayout:
    """Fixed byte layout of a ``foxglove.FrameTransform`` between two named frames.

    Every field is written, zeros included, so all messages of one frame pair have one length.
    """

    parent: str
    child: str

    def __post_init__(self) -> None:
        def const(name: str, blob: bytes):
            self._consts[name] = np.frombuffer(blob, np.uint8)
            return (name, "u1", (len(blob),))

        self._consts: dict[str, np.ndarray] = {}
        p, c = self.parent.encode(), self.child.encode()
        fields = [
            const("_ts", bytes([0x0A, 12, 0x08])),  # timestamp {seconds (5 bytes), nanos (5)}
            ("seconds", "u1", (5,)),
            const("_nanos", bytes([0x10])),
            ("nanos", "u1", (5,)),
            const("_frames", b"\x12" + _varint(len(p)) + p + b"\x1a" + _varint(len(c)) + c),
            const("_translation", bytes([0x22, 27, 0x09])),
            ("tx", "<f8"),
            const("_ty", bytes([0x11])),
            ("ty", "<f8"),
            const("_tz", bytes([0x19])),
            ("tz", "<f8"),
            const("_rotation", bytes([0x2A, 36, 0x09])),
            ("qx", "<f8"),
            const("_qy", bytes([0x11])),
            ("qy", "<f8"),
            const("_qz", bytes([0x19])),
            ("qz", "<f8"),
            const("_qw", bytes([0x21])),
            ("qw", "<f8"),
        ]
        self.dtype = np.dtype(fields)

    @staticmethod
    def stamp(time_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The timestamps' encoded seconds and nanoseconds, for ``fill`` (one per block: every
        frame of a block has the same)."""
        t = np.asarray(time_ns, np.uint64)
        return padded_varint(t // np.uint64(1_000_000_000)), padded_varint(
            t % np.uint64(1_000_000_000)
        )

    def fill(
        self,
        arr: np.ndarray,
        stamp: tuple[np.ndarray, np.ndarray],
        translation: np.ndarray,
        quat_xyzw: np.ndarray,
    ) -> None:
        for key, value in self._consts.items():
            arr[key] = value
        arr["seconds"], arr["nanos"] = stamp
        for i, axis in enumerate("xyz"):
            arr[f"t{axis}"] = translation[:, i]
        for i, axis in enumerate("xyzw"):
            arr[f"q{axis}"] = quat_xyzw[:, i]


def frame_transform_descriptor_set() -> bytes:
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from mcap_protobuf.schema import build_file_descriptor_set

    return build_file_descriptor_set(FrameTransform).SerializeToString()


def _field_names(names: list[str]) -> list[str]:
    """Protobuf field names for signal names: identifiers, unique, in order."""
    out, seen = [], set()
    for name in names:
        base = "".join(c if c.isalnum() or c == "_" else "_" for c in name) or "signal"
        if base[0].isdigit():
            base = "s_" + base
        field_name, k = base, 1
        while field_name in seen:
            k += 1
            field_name = f"{base}_{k}"
        seen.add(field_name)
        out.append(field_name)
    return out


@dataclass
class SignalsLayout(_FixedLayout):
    """The generated schema and fixed byte layout of a controller's ``signals()``.

    One packed ``repeated double`` field per signal, of its size (a float: size 1); message
    ``ioc_mujoco.ControllerSignals`` in a file of its own, since every controller has its own.
    """

    layout: list[tuple[str, int]]  # (signal name, size), as control.protocol.signal_layout

    MESSAGE = "ControllerSignals"

    def __post_init__(self) -> None:
        self.field_names = _field_names([name for name, _ in self.layout])
        fields, consts = [], {}
        for number, (fname, (_, size)) in enumerate(
            zip(self.field_names, self.layout, strict=True), start=1
        ):
            entries, const = _packed(number, fname, "double", size)
            fields += entries
            consts.update(const)
        self.dtype = np.dtype(fields)
        self._consts = consts

    def descriptor_set(self) -> bytes:
        fd = descriptor_pb2.FileDescriptorProto(
            name="ioc_mujoco_signals.proto", package=PACKAGE, syntax="proto3"
        )
        msg = fd.message_type.add(name=self.MESSAGE)
        for number, fname in enumerate(self.field_names, start=1):
            msg.field.add(
                name=fname,
                number=number,
                type=_TYPES["double"],
                label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
            )
        fds = descriptor_pb2.FileDescriptorSet()
        fds.file.append(fd)
        return fds.SerializeToString()

    def columns(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """A block's signal columns (B, total) split per field."""
        out, at = {}, 0
        for fname, (_, size) in zip(self.field_names, self.layout, strict=True):
            out[fname] = values[:, at : at + size]
            at += size
        return out
