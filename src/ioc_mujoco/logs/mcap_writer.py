"""An MCAP writer that takes whole blocks of fixed-layout messages as numpy arrays.

The ``mcap`` package's Writer costs microseconds per message, more than the physics step it
logs (measured). Here a block of one channel's messages is a numpy structured array whose items
are complete MCAP Message records, so a block becomes one Chunk (plus its MessageIndex) with a
handful of numpy calls. Everything else (header, schemas, channels, metadata, attachments and
the summary section) is written with the ``mcap`` package's own record classes.

Crash safety: every chunk is written and flushed as soon as its block is complete, so a killed
writer loses at most the block in progress; ``finish`` writes the summary and footer.

Integrity: every CRC the format has is filled: each chunk's (of its uncompressed records), each
attachment's, the data section's (in DataEnd: every byte before it) and the summary's (in the
footer). Metadata records have none in the format, so each map carries its own ``crc32`` entry
(``metadata_crc``): a changed digit in a run's scenario is found even in a torn file.
"""

from __future__ import annotations

import json
import tempfile
import zlib
from collections import defaultdict
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, RecordBuilder

MESSAGE_HEADER = [
    ("opcode", "u1"),
    ("length", "<u8"),
    ("channel_id", "<u2"),
    ("sequence", "<u4"),
    ("log_time", "<u8"),
    ("publish_time", "<u8"),
]
_MESSAGE_FIXED = 2 + 4 + 8 + 8  # record content before the payload
METADATA_CRC = "crc32"  # the entry of a metadata map that holds the CRC of the others


def metadata_crc(data: dict[str, str]) -> str:
    """The CRC-32 (8 hex digits) of a metadata map's entries other than ``METADATA_CRC``."""
    items = sorted((k, v) for k, v in data.items() if k != METADATA_CRC)
    return f"{zlib.crc32(json.dumps(items, ensure_ascii=False).encode()):08x}"


def message_dtype(payload: np.dtype | list[np.dtype], count: int = 1) -> np.dtype:
    """A packed dtype of ``count`` consecutive Message records whose payloads have ``payload``.

    With count > 1 the fields are suffixed ``_0``, ``_1``...: several messages of one instant
    (the transforms of one /tf sample) then share one array item, in time order.
    """
    if count == 1:
        return np.dtype(MESSAGE_HEADER + [("data", payload)])
    fields = []
    for i in range(count):
        fields += [(f"{name}_{i}", t) for name, t in MESSAGE_HEADER] + [(f"data_{i}", payload[i])]
    return np.dtype(fields)


class BlockMcapWriter:
    """Writes an indexed, chunked MCAP file whose messages arrive as blocks of records."""

    def __init__(self, stream: BinaryIO, compression_level: int = 1, profile: str = ""):
        self._out = stream
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self._channels: dict[int, Channel] = {}
        self._schemas: dict[int, Schema] = {}
        # Chunk indexes (one per topic and block) go to a spill file as they are made, so that a
        # run of any length keeps none of them in memory; finish copies them into the summary.
        self._chunk_index_spill = tempfile.SpooledTemporaryFile(max_size=1 << 20)  # noqa: SIM115 - closed in finish()
        self._chunk_count = 0
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._start_time: int | None = None
        self._end_time = 0
        self._metadata_count = 0
        self._finished = False
        self._data_crc = 0  # of every byte of the data section written so far
        self._put(MCAP0_MAGIC)
        self._record(Header(profile=profile, library="ioc_mujoco"))

    def _put(self, data: bytes) -> None:
        """Write bytes of the data section (the DataEnd record's CRC covers them)."""
        self._out.write(data)
        self._data_crc = zlib.crc32(data, self._data_crc)

    # -- small records, written with the mcap package's classes
    def _record(self, record) -> int:
        """Write one record; returns its length in bytes."""
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self._put(data)
        return len(data)

    def register_schema(
        self, name: str, data: bytes, encoding: str = SchemaEncoding.Protobuf
    ) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._record(schema)
        return schema.id

    def register_channel(
        self, topic: str, schema_id: int, encoding: str = MessageEncoding.Protobuf
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=encoding,
            schema_id=schema_id,
            metadata={},
        )
        self._channels[channel.id] = channel
        self._record(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record; its map gets a ``crc32`` entry over the others."""
        offset = self._out.tell()
        data = {**data, METADATA_CRC: metadata_crc(data)}
        length = self._record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._metadata_count += 1
        self._out.flush()

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        offset = self._out.tell()
        att = Attachment(
            create_time=0, log_time=log_time, name=name, media_type=media_type, data=data
        )
        length = self._record(att)
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=0,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )
        self._out.flush()

    # -- the hot part
    def write_block(
        self,
        channel_id: int,
        records: np.ndarray,
        log_times: np.ndarray,
        per_item: int = 1,
        flush: bool = True,
    ) -> None:
        """One chunk from ``records`` (a message_dtype array, headers filled by the caller).

        ``log_times`` holds every message's log time in record order (``per_item`` messages per
        array item); they must be non-decreasing. With ``flush=False`` the caller flushes (once
        for several chunks of one block).
        """
        if len(records) == 0:
            return
        raw = np.ascontiguousarray(records).view(np.uint8)  # no copy: compress reads the buffer
        count = len(records) * per_item
        if per_item == 1:
            offsets = np.arange(count, dtype=np.uint64) * np.uint64(records.dtype.itemsize)
        else:
            each = [
                9 + _MESSAGE_FIXED + records.dtype.fields[f"data_{i}"][0].itemsize
                for i in range(per_item)
            ]
            sizes = np.tile(np.array(each, np.uint64), len(records))
            offsets = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.uint64)
        compressed = self._compressor.compress(raw)
        start, end = int(log_times[0]), int(log_times[-1])
        chunk_start = self._out.tell()
        head = RecordBuilder()
        head.start_record(Opcode.CHUNK)
        head.write8(start)
        head.write8(end)
        head.write8(raw.nbytes)
        head.write4(zlib.crc32(raw))
        head.write_prefixed_string("zstd")
        head.write8(len(compressed))
        # finish_record would copy the payload; the length is patched by hand instead.
        prefix = bytearray(head.end())
        content_length = len(prefix) - 9 + len(compressed)
        prefix[1:9] = content_length.to_bytes(8, "little")
        chunk_length = len(prefix) + len(compressed)
        index_offset = chunk_start + chunk_length
        entries = np.empty((count, 2), "<u8")
        entries[:, 0] = log_times
        entries[:, 1] = offsets
        index_head = (
            bytes([Opcode.MESSAGE_INDEX])
            + (2 + 4 + entries.nbytes).to_bytes(8, "little")
            + channel_id.to_bytes(2, "little")
            + entries.nbytes.to_bytes(4, "little")
        )
        self._put(b"".join((prefix, compressed, index_head, entries.data)))
        if flush:
            self._out.flush()
        record = RecordBuilder()
        ChunkIndex(
            message_start_time=start,
            message_end_time=end,
            chunk_start_offset=chunk_start,
            chunk_length=chunk_length,
            message_index_offsets={channel_id: index_offset},
            message_index_length=len(index_head) + entries.nbytes,
            compression="zstd",
            compressed_size=len(compressed),
            uncompressed_size=raw.nbytes,
        ).write(record)
        self._chunk_index_spill.write(record.end())
        self._chunk_count += 1
        self._counts[channel_id] += count
        self._start_time = start if self._start_time is None else min(self._start_time, start)
        self._end_time = max(self._end_time, end)

    def flush(self) -> None:
        self._out.flush()

    def finish(self) -> None:
        """Data end, summary section (schemas, channels, statistics, indexes) and footer."""
        if self._finished:
            return
        self._finished = True
        data_end = RecordBuilder()
        DataEnd(data_section_crc=self._data_crc).write(data_end)
        self._out.write(data_end.end())
        summary_start = self._out.tell()
        written = 0  # bytes of the summary section so far
        crc = 0
        offsets: list[SummaryOffset] = []

        def emit(data: bytes) -> None:
            nonlocal written, crc
            self._out.write(data)
            crc = zlib.crc32(data, crc)
            written += len(data)

        def group(opcode: int, records) -> None:
            part = RecordBuilder()
            for record in records:
                record.write(part)
            data = part.end()
            if data:
                offsets.append(
                    SummaryOffset(
                        group_opcode=opcode,
                        group_start=summary_start + written,
                        group_length=len(data),
                    )
                )
                emit(data)

        def spilled_group(opcode: int, spill) -> None:
            length = spill.tell()
            if not length:
                return
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode, group_start=summary_start + written, group_length=length
                )
            )
            spill.seek(0)
            while piece := spill.read(1 << 20):
                emit(piece)
            spill.close()

        stats = Statistics(
            message_count=sum(self._counts.values()),
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=len(self._attachment_indexes),
            metadata_count=self._metadata_count,
            chunk_count=self._chunk_count,
            message_start_time=self._start_time or 0,
            message_end_time=self._end_time,
            channel_message_counts=dict(self._counts),
        )
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [stats])
        spilled_group(Opcode.CHUNK_INDEX, self._chunk_index_spill)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + written
        tail = RecordBuilder()
        for offset in offsets:
            offset.write(tail)
        emit(tail.end())
        footer_crc = crc
        footer_head = (
            bytes([Opcode.FOOTER])
            + (8 + 8 + 4).to_bytes(8, "little")
            + summary_start.to_bytes(8, "little")
            + offset_start.to_bytes(8, "little")
        )
        footer_crc = zlib.crc32(footer_head, footer_crc)
        self._record(
            Footer(
                summary_start=summary_start,
                summary_offset_start=offset_start,
                summary_crc=footer_crc,
            )
        )
        self._out.write(MCAP0_MAGIC)
        self._out.flush()


def fill_headers(
    records: np.ndarray,
    channel_id: int,
    steps: np.ndarray,
    period_ns: int,
    suffix: str = "",
) -> np.ndarray:
    """Fill the Message headers of a block: sequence = step, log = publish time = step * T.

    Returns the log times (ns) of the filled records.
    """
    data = records.dtype.fields[f"data{suffix}"][0]
    records[f"opcode{suffix}"] = Opcode.MESSAGE
    records[f"length{suffix}"] = _MESSAGE_FIXED + data.itemsize
    records[f"channel_id{suffix}"] = channel_id
    records[f"sequence{suffix}"] = steps
    times = steps.astype(np.uint64) * np.uint64(period_ns)
    records[f"log_time{suffix}"] = times
    records[f"publish_time{suffix}"] = times
    return times
