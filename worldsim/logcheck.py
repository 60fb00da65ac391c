"""``swarm log check LOG``: is the file one the Foxglove app reads without an error?

The container: every record readable in file order with its CRCs checked (chunks; the
summary's CRC in the footer), the summary there and true to the data (statistics: message,
channel, chunk counts and times; every chunk index pointing at a chunk whose messages span
its times; the indexed read finding every message), and the log times never going back in
file order (a streaming reader plays the file as it is).

Every channel: an encoding Foxglove decodes (``ENCODINGS``), a JSON schema its parser takes
(``parser_problems``: one type name per field, arrays of one item type, no arrays of
arrays, objects with properties, enums as a oneOf of numeric consts with titles), and every
message valid JSON, valid against its schema: the official Foxglove schema for a
``foxglove.*`` channel (the embedded one must be it), the strict form of a twin's schema
(worldsim.twins: every field of a decoded message) and a twin true to its wire bytes.

``problems(path)`` yields one line per problem; the CLI prints them and exits 1 if any.
Lines that repeat on a channel are cut after ``MAX_PER_CHANNEL``, with a count.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections import Counter
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterator

import jsonschema
import msgpack
from mcap.records import Chunk, Message

from worldsim import foxglove, twins
from worldsim.logtools import MAGIC, LogError, _open, _Scan, is_wire_channel

# message encoding -> the schema encodings Foxglove reads it with ("" = no schema)
ENCODINGS = {"json": {"jsonschema", ""}, "protobuf": {"protobuf"}, "flatbuffer": {"flatbuffer"},
             "ros1": {"ros1msg"}, "cdr": {"ros2msg", "ros2idl", "omgidl"}}
MAX_PER_CHANNEL = 10
_SCALARS = ("boolean", "string", "number", "integer")
_OPCODE_CHUNK = 0x06


def parser_problems(schema: Any, name: str = "") -> list[str]:
    """Why Foxglove's JSON-schema parser (its ``parseJsonSchema``) would refuse ``schema``:
    the root and every nested object need ``"type": "object"`` and ``properties``; a field
    is one of boolean, string (``contentEncoding`` none or base64), number, integer, object,
    array, or an enum (``oneOf`` of numeric ``const`` alternatives, each with a ``title``);
    an array's items are a scalar (a string without ``contentEncoding``) or an object."""
    out: list[str] = []

    def visit(node: Any, path: str) -> None:
        if not isinstance(node, dict) or node.get("type") != "object":
            kind = node.get("type") if isinstance(node, dict) else node
            out.append(f'{path or "schema"}: expected "type": "object", got {json.dumps(kind)}')
            return
        props = node.get("properties")
        if not isinstance(props, dict):
            out.append(f"{path or 'schema'}: an object without properties")
            return
        for field, sub in props.items():
            where = f"{path}.{field}" if path else field
            if not isinstance(sub, dict):
                out.append(f"{where}: not a schema")
            elif "oneOf" in sub:
                alts = sub["oneOf"]
                if not (isinstance(alts, list) and alts and all(
                        isinstance(a, dict) and isinstance(a.get("const"), (int, float))
                        and not isinstance(a.get("const"), bool) for a in alts)):
                    out.append(f"{where}: unsupported oneOf (only numeric consts)")
                elif not all(isinstance(a.get("title"), str) and a["title"] for a in alts):
                    out.append(f"{where}: an enum alternative without a title")
            elif sub.get("type") == "string":
                if sub.get("contentEncoding") not in (None, "base64"):
                    out.append(f"{where}: unsupported contentEncoding "
                               f"{json.dumps(sub['contentEncoding'])}")
            elif sub.get("type") in ("boolean", "number", "integer"):
                pass
            elif sub.get("type") == "object":
                visit(sub, where)
            elif sub.get("type") == "array":
                items = sub.get("items")
                kind = items.get("type") if isinstance(items, dict) else None
                if kind == "object":
                    visit(items, where)
                elif kind == "string" and items.get("contentEncoding") is not None:
                    out.append(f"{where}: unsupported contentEncoding for an array item")
                elif kind not in _SCALARS:
                    out.append(f"{where}: unsupported array item type {json.dumps(kind)}")
            else:
                out.append(f"{where}: unsupported type {json.dumps(sub.get('type'))}")

    visit(schema, "")
    return [f"{name}: {p}" if name else p for p in out]


@lru_cache(maxsize=64)
def _validator(schema_text: str) -> jsonschema.protocols.Validator:
    schema = json.loads(schema_text)
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    return cls(schema)


def _errors(schema: dict, value: Any) -> list[str]:
    """The validation errors of ``value`` against ``schema`` (at most 3, with their paths)."""
    found = sorted(_validator(json.dumps(schema, sort_keys=True)).iter_errors(value),
                   key=lambda e: list(map(str, e.absolute_path)))
    return [f"{'/'.join(map(str, e.absolute_path)) or '(root)'}: {e.message[:160]}"
            for e in found[:3]]


def _twin_problem(kind: str, value: dict) -> list[str]:
    """A twin against its strict schema and its wire bytes (the twin of those bytes)."""
    try:
        data = twins.wire(json.dumps(value).encode())
    except ValueError as exc:
        return [str(exc)]
    if set(value) == {twins.WIRE}:
        try:
            decoded = msgpack.unpackb(data, raw=False, strict_map_key=False)
        except Exception:  # noqa: BLE001 - garbage: nothing else to hold it to
            return []
        return ["wire only, but the bytes are a message of the channel's type"] \
            if twins.fields(kind, decoded) is not None else []
    errors = _errors(twins.strict_schema(kind), value)
    if errors:
        return errors
    decoded = msgpack.unpackb(data, raw=False, strict_map_key=False)
    expected = twins.fields(kind, decoded)
    rest = {k: v for k, v in value.items() if k != twins.WIRE}
    return [] if expected == rest else ["the fields differ from the twin of its wire bytes"]


class _Report:
    """Problems, at most MAX_PER_CHANNEL lines per channel (the rest counted)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines: list[str] = []
        self._per: Counter[str] = Counter()

    def add(self, where: str, problem: str) -> None:
        self._per[where] += 1
        if self._per[where] <= MAX_PER_CHANNEL:
            self.lines.append(f"{self.path}: {where}: {problem}")

    def finish(self) -> list[str]:
        for where, count in self._per.items():
            if count > MAX_PER_CHANNEL:
                self.lines.append(f"{self.path}: {where}: ... {count - MAX_PER_CHANNEL} more")
        return self.lines


def problems(path: str | os.PathLike) -> list[str]:
    """Every problem of the log at ``path`` (module doc), one line each; [] for a good log.
    Raises LogError when the file is missing or not MCAP."""
    p = Path(path)
    _open(p).close()
    report = _Report(p)
    scan = _Scan(p)
    counts: Counter[int] = Counter()
    times: dict[int, list[int]] = {}
    chunks: list = []  # per chunk: its (start, end) times, and its messages' (or None)
    last_time, back = None, 0
    checked_schemas: set[int] = set()
    def on_chunk(chunk: Chunk, items: list) -> None:
        stamps = [m.log_time for m in items if isinstance(m, Message)]
        chunks.append((chunk.message_start_time, chunk.message_end_time,
                       (min(stamps), max(stamps)) if stamps else None))
    scan.on_chunk = on_chunk
    for record in scan.records():
        if not isinstance(record, Message):
            continue
        channel = scan.channels.get(record.channel_id)
        if channel is None:
            report.add("file", f"a message on channel {record.channel_id}, never defined")
            continue
        counts[record.channel_id] += 1
        span = times.setdefault(record.channel_id, [record.log_time, record.log_time])
        span[0], span[1] = min(span[0], record.log_time), max(span[1], record.log_time)
        if last_time is not None and record.log_time < last_time:
            back += 1
            report.add("order", f"{channel.topic}: log time {record.log_time} before the "
                                f"previous message's {last_time}")
        last_time = record.log_time if last_time is None else max(last_time, record.log_time)
        if channel.id not in checked_schemas:
            checked_schemas.add(channel.id)
            for line in _channel_problems(scan, channel):
                report.add(channel.topic, line)
        for line in _message_problems(scan, channel, record.data):
            report.add(channel.topic, f"message {counts[record.channel_id] - 1} "
                                      f"(log time {record.log_time}): {line}")
    if scan.stopped:
        report.add("file", f"unreadable from here on ({scan.stopped}); "
                           "`swarm log recover IN OUT` keeps what comes before")
    else:
        for line in _summary_problems(p, counts, times, chunks):
            report.add("summary", line)
    return report.finish()


def _channel_problems(scan: _Scan, channel: Any) -> list[str]:
    schema = scan.schemas.get(channel.schema_id)
    schema_encoding = schema.encoding if schema is not None else ""
    allowed = ENCODINGS.get(channel.message_encoding)
    if allowed is None:
        return [f"message encoding {channel.message_encoding!r}, which Foxglove does not decode"]
    if schema_encoding not in allowed:
        return [f"schema encoding {schema_encoding!r} with message encoding "
                f"{channel.message_encoding!r}, which Foxglove does not decode"]
    if channel.message_encoding != "json" or schema is None:
        return []
    try:
        embedded = json.loads(schema.data)
    except ValueError as exc:
        return [f"schema {schema.name}: not JSON ({exc})"]
    out = parser_problems(embedded, f"schema {schema.name}")
    if schema.name.startswith("foxglove."):
        try:
            official = foxglove.official_schema(schema.name)
        except ValueError as exc:
            return out + [str(exc)]
        if embedded != official:
            out.append(f"schema {schema.name}: not the official schema as published")
    return out


def _message_problems(scan: _Scan, channel: Any, data: bytes) -> list[str]:
    if channel.message_encoding != "json":
        return []
    try:
        value = json.loads(data)
    except ValueError as exc:
        return [f"not JSON ({exc})"]
    schema = scan.schemas.get(channel.schema_id)
    if schema is None:
        return []
    if is_wire_channel(channel):
        if not isinstance(value, dict):
            return ["a twin that is not an object"]
        return _twin_problem(channel.metadata.get("message_type", ""), value)
    if schema.name.startswith("foxglove."):
        try:
            return _errors(foxglove.official_schema(schema.name), value)
        except ValueError as exc:
            return [str(exc)]
    if schema.name == foxglove.REPORT_SCHEMA_NAME:
        return _errors(foxglove.report_schema(), value)
    return _errors(json.loads(schema.data), value)


def _summary_problems(path: Path, counts: Counter, times: dict, chunks: list) -> list[str]:
    """The summary against what the data section holds (a complete, readable file)."""
    from mcap.reader import make_reader

    out: list[str] = []
    with open(path, "rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        stream.seek(size - len(MAGIC) - 29)
        footer = stream.read(29)
        opcode, _length, summary_start, offsets_start, crc = struct.unpack("<BQQQI", footer)
        if summary_start == 0:
            return ["no summary section (an indexed reader cannot seek)"]
        if crc:
            stream.seek(summary_start)
            body = stream.read(size - len(MAGIC) - 29 - summary_start)
            if zlib.crc32(footer[:-4], zlib.crc32(body)) != crc:
                out.append("the summary's CRC (in the footer) does not match")
        stream.seek(0)
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return out + ["no summary statistics"]
        st = summary.statistics
        total = sum(counts.values())
        if st.message_count != total:
            out.append(f"statistics: {st.message_count} messages, the file holds {total}")
        if st.channel_message_counts != dict(counts):
            out.append("statistics: the message counts per channel differ from the file's")
        if times and (st.message_start_time != min(t[0] for t in times.values())
                      or st.message_end_time != max(t[1] for t in times.values())):
            out.append("statistics: the message start/end times differ from the file's")
        if st.chunk_count != len(chunks) or len(summary.chunk_indexes) != len(chunks):
            out.append(f"{len(chunks)} chunks, statistics say {st.chunk_count}, "
                       f"{len(summary.chunk_indexes)} chunk indexes")
        for start, end, found in chunks:
            if found is not None and found != (start, end):
                out.append(f"a chunk says its messages span {start}..{end}, they span "
                           f"{found[0]}..{found[1]}")
        for index in summary.chunk_indexes:
            stream.seek(index.chunk_start_offset)
            if stream.read(1) != bytes([_OPCODE_CHUNK]):
                out.append(f"a chunk index points at offset {index.chunk_start_offset}, "
                           "which is not a chunk")
        stream.seek(0)
        try:
            indexed = sum(1 for _ in make_reader(stream).iter_messages())
        except Exception as exc:  # noqa: BLE001 - a broken index is a problem to report
            return out + [f"the indexed read fails: {type(exc).__name__} {exc}"]
        if indexed != total:
            out.append(f"the indexed read finds {indexed} messages, the file holds {total}")
    return out


def main_check(log: str) -> int:
    """``swarm log check LOG``: print the problems; 0 when none, 1 otherwise (2: no log)."""
    try:
        found = problems(log)
    except LogError as exc:
        print(f"swarm log: {exc}", file=__import__("sys").stderr)
        return 2
    for line in found:
        print(line)
    if not found:
        print(f"{log}: ok")
    return 1 if found else 0
