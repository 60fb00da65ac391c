"""A lean MCAP writer: byte for byte the file mcap's own ``Writer`` writes (tests/
test_recorder.py compares them over random schemas, channels, messages, metadata, flushes,
chunk sizes and compressions) at about 1.7 us a message instead of ~10 us, which is what
made recording a 100-agent step cost 6 % of its Δt. worldsim.recorder uses it.
"""

from __future__ import annotations

import struct
import zlib
from functools import lru_cache
from typing import Any, BinaryIO, Callable

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)


MAGIC = b"\x89MCAP0\r\n"

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_CHUNK_HEAD = struct.Struct("<BQQQQII")  # ... crc, compression length; then its name and
_RECORDS_LEN = struct.Struct("<Q")  # the (compressed) records' length
# Chunk compressions, with the calls mcap's Writer makes (so the bytes are the same).
COMPRESSIONS: dict[str, Callable[[bytes], bytes] | None] = {
    "none": None, "lz4": lz4.frame.compress, "zstd": zstandard.compress}


@lru_cache(maxsize=64)
def _index_struct(values: int) -> struct.Struct:
    """A MessageIndex record of ``values // 2`` (log_time, offset) pairs."""
    return struct.Struct(f"<BQHI{values}Q")


def _record(record: Any) -> bytes:
    """One mcap.records record as bytes."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapWriter:
    """A lean MCAP writer: byte for byte the file mcap's ``Writer`` writes with the same
    ``compression`` and its other defaults (chunks, CRCs, message/chunk/metadata
    indexes, summary with schemas, channels, statistics and offsets), with the per-message
    work cut to one ``struct.pack`` (mcap's Writer spends ~10 µs in seven, plus objects).
    The tests check the bytes against mcap's Writer. Not thread-safe: the caller locks.
    """

    def __init__(self, stream: BinaryIO, chunk_size: int, compression: str = "none") -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression: expected one of {tuple(COMPRESSIONS)}, "
                             f"got {compression!r}")
        self._stream, self._chunk_size, self._offset = stream, int(chunk_size), 0
        self._compress = COMPRESSIONS[compression]
        self._compression = "" if compression == "none" else compression
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk: list[bytes] = []
        self._chunk_len = 0
        self._chunk_times: list[int] = []  # [start, end] of the open chunk's messages
        self._index: dict[int, list[int]] = {}  # channel -> [log_time, offset, ...]
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._times: list[int] = []  # [start, end] of the written chunks' messages
        self._messages = self._metadata = 0

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def _to_chunk(self, data: bytes) -> None:
        self._chunk.append(data)
        self._chunk_len += len(data)
        if self._chunk_len > self._chunk_size:
            self._finish_chunk()

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC + _record(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._to_chunk(_record(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, schema_id=schema_id,
                          message_encoding=message_encoding, metadata=dict(metadata))
        self._channels.append(channel)
        self._to_chunk(_record(channel))
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, sequence: int) -> None:
        """A message with publish_time = log_time (the recorder's convention)."""
        times = self._chunk_times
        if not times:
            self._chunk_times = [log_time, log_time]
        elif log_time < times[0]:
            times[0] = log_time
        elif log_time > times[1]:
            times[1] = log_time
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index += (log_time, self._chunk_len)
        self._chunk.append(_MESSAGE.pack(5, 22 + len(data), channel_id, sequence, log_time,
                                         log_time))
        self._chunk.append(data)
        self._chunk_len += 31 + len(data)
        if self._chunk_len > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Write the open chunk and its message indexes; statistics count it."""
        if not self._chunk_times:
            return  # no message yet: schemas and channels wait for the next chunk
        data = b"".join(self._chunk)
        start, end = self._chunk_times
        size, name = len(data), self._compression
        stored = data if self._compress is None else self._compress(data)
        head = _CHUNK_HEAD.pack(6, 40 + len(name) + len(stored), start, end, size,
                                zlib.crc32(data), len(name)) + name.encode() + \
            _RECORDS_LEN.pack(len(stored))
        chunk_offset = self._offset
        self._write(head)
        self._write(stored)
        offsets, parts, at = {}, [], self._offset
        for channel, flat in self._index.items():  # one message index per channel
            offsets[channel] = at
            parts.append(_index_struct(len(flat)).pack(7, 6 + 8 * len(flat), channel,
                                                       8 * len(flat), *flat))
            at += 15 + 8 * len(flat)
            self._counts[channel] = self._counts.get(channel, 0) + len(flat) // 2
            self._messages += len(flat) // 2
        indexes = b"".join(parts)
        self._write(indexes)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=len(head) + len(stored), message_index_offsets=offsets,
            message_index_length=len(indexes), compression=name,
            compressed_size=len(stored), uncompressed_size=size))
        self._times = [min(self._times[0], start), max(self._times[1], end)] \
            if self._times else [start, end]
        self._chunk, self._chunk_len, self._chunk_times, self._index = [], 0, [], {}

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        record = _record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=self._offset, length=len(record),
                                                    name=name))
        self._metadata += 1
        self._write(record)

    def flush(self) -> None:
        """End the open chunk (if it holds a message) and flush the stream."""
        self._finish_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Write the last chunk, data end, summary, summary offsets, footer and magic."""
        self._finish_chunk()
        self._write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._offset
        start, end = self._times if self._messages else (0, 0)
        stats = Statistics(message_count=self._messages, schema_count=len(self._schemas),
                           channel_count=len(self._channels), attachment_count=0,
                           metadata_count=self._metadata,
                           chunk_count=len(self._chunk_indexes),
                           message_start_time=start, message_end_time=end,
                           channel_message_counts=dict(self._counts))
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [stats]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, []), (Opcode.METADATA_INDEX,
                                                  self._metadata_indexes)]
        summary, offsets = b"", []
        for opcode, records in groups:
            group = b"".join(_record(r) for r in records)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + len(summary),
                                         group_length=len(group)))
            summary += group
        offsets_start = summary_start + len(summary)
        summary += b"".join(_record(o) for o in offsets)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start),
                         zlib.crc32(summary))
        self._write(summary + _record(Footer(summary_start=summary_start,
                                             summary_offset_start=offsets_start,
                                             summary_crc=crc)) + MAGIC)
        self._stream.flush()
