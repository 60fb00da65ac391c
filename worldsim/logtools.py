"""Reading swarmtrack MCAP logs: message iteration, ``swarm log info``, ``swarm log recover``.

Every reader here scans the file record by record with mcap's ``StreamReader`` (file order,
which is the order the recorder received the messages), so one code path serves complete
files and truncated ones. ``LogError`` (a ValueError) carries a one-line message that names
the file; the CLI prints it and exits with status 2.

- ``iter_messages(path)``: messages of a *complete* log (a file without footer raises
  LogError telling the user to run ``swarm log recover``);
- ``log_info(path)``: channels with message counts and the protocol message type each raw
  channel carries (its metadata ``message_type``), messages per type, start/end/duration,
  scenario, metadata; works on truncated files too (``complete`` is then False);
- ``recover(in_path, out_path)``: copies every record up to the first truncated or corrupt
  one (chunks are CRC-checked) into a new, valid MCAP file.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from struct import error as StructError
from typing import IO, Any, Callable, Iterator

import msgpack
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from worldsim import twins

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
METADATA_NAME = "swarmtrack"  # the recorder's metadata record
ESTIMATION_TYPES = ("Measurement", "TargetEstimates", "TruthReport")  # issue #15's messages
_CHUNK_SIZE = 32 * 1024


class LogError(ValueError):
    """A log file is missing, not MCAP, truncated or corrupt. One line, names the file."""

    def __init__(self, path: str | os.PathLike, problem: str) -> None:
        self.path = str(path)
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{self.path}: {self.problem}")


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One message of a log; times are int nanoseconds."""

    topic: str
    message_encoding: str
    schema_name: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    wire: bytes | None = None  # a bus message: the bytes that went over the wire
    channel: Channel | None = None  # the channel record (topic, metadata)
    schema: Schema | None = None  # its schema record (None: schemaless)


@dataclass(frozen=True, slots=True)
class RecoverResult:
    """What ``recover`` kept: message count, highest step seen (None if none), and why the
    input stopped being readable ("" when it was a complete file)."""

    messages: int
    last_step: int | None
    stopped: str = ""


class _ExactReader:
    """A read-only stream whose ``read(n)`` returns n bytes or raises EndOfFile, so that a
    record cut short by a kill is an error rather than a silently short field."""

    def __init__(self, raw: IO[bytes]) -> None:
        self._raw = raw

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        if size > 0 and len(data) != size:
            raise EndOfFile()
        return data


def _open(path: str | os.PathLike) -> IO[bytes]:
    p = Path(path)
    if not p.exists():
        raise LogError(p, "no such file")
    if p.is_dir():
        raise LogError(p, "is a directory, not an MCAP file")
    try:
        stream = open(p, "rb")
    except OSError as exc:
        raise LogError(p, f"cannot open: {exc.strerror}") from exc
    if stream.read(len(MAGIC)) != MAGIC:
        stream.close()
        raise LogError(p, "not an MCAP file (bad magic)")
    stream.seek(0)
    return stream


# What reading a cut or corrupt record raises: mcap's and struct's errors, bad text, and a
# compressed chunk that does not decompress (lz4 raises RuntimeError, zstandard ZstdError).
_BAD_RECORD = (McapError, ValueError, StructError, UnicodeDecodeError, RuntimeError,
               zstandard.ZstdError)


class _Scan:
    """Records of one file in order, chunks broken up; stops at the first bad record and
    keeps the reason in ``stopped`` ("" when the footer was reached)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.stopped = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._footer_seen = False
        self.on_chunk: Callable[[Chunk, list], None] | None = None  # (chunk, its records)

    def records(self) -> Iterator[Any]:
        with _open(self.path) as stream:
            size = os.fstat(stream.fileno()).st_size
            reader = StreamReader(_ExactReader(stream), emit_chunks=True, validate_crcs=True,
                                  record_size_limit=size)
            try:
                yield from self._expand(reader)
            except _BAD_RECORD as exc:
                self.stopped = f"{type(exc).__name__} {exc}".strip()
                return
        if not self._footer_seen:
            self.stopped = "no footer"

    def _expand(self, reader: StreamReader) -> Iterator[Any]:
        for record in reader.records:
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) \
                else [record]
            if self.on_chunk is not None and isinstance(record, Chunk):
                self.on_chunk(record, inner)
            for item in inner:
                if isinstance(item, Schema):
                    self.schemas.setdefault(item.id, item)
                elif isinstance(item, Channel):
                    self.channels.setdefault(item.id, item)
                elif isinstance(item, Footer):
                    self._footer_seen = True
                yield item

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) pairs; a message on an unknown channel is skipped."""
        for record in self.records():
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is not None:
                    yield channel, record

    def schema_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""


def is_wire_channel(channel: Channel) -> bool:
    """A raw channel of a format-2 log: bus messages as twins (JSON with the wire's bytes)."""
    return channel.message_encoding == "json" and \
        channel.metadata.get("wire_encoding") == twins.WIRE_ENCODING


def iter_messages(path: str | os.PathLike, topics: set[str] | None = None, *,
                  as_stored: bool = False) -> Iterator[LogMessage]:
    """Messages of a complete log in file (= recording) order, optionally only ``topics``.

    A bus message comes as it went over the wire: encoding ``msgpack``, ``data`` the bytes
    received (a format-2 log stores them inside each JSON twin, worldsim.twins; a format-1
    log as they are). ``as_stored``: every message as the file holds it (the twin's JSON).
    Raises LogError if the file is missing, not MCAP, truncated (no footer) or corrupt.
    """
    require_complete(path)
    scan = _Scan(path)
    for channel, message in scan.messages():
        if topics is None or channel.topic in topics:
            encoding, data, wire = channel.message_encoding, message.data, None
            if is_wire_channel(channel):
                try:
                    wire = twins.wire(data)
                except ValueError as exc:
                    raise LogError(path, f"{channel.topic}: {exc}") from None
                if not as_stored:
                    encoding, data = twins.WIRE_ENCODING, wire
            elif encoding == twins.WIRE_ENCODING:  # a format-1 log: the bytes as they are
                wire = data
            yield LogMessage(channel.topic, encoding, scan.schema_name(channel),
                             message.log_time, message.publish_time, message.sequence, data,
                             wire, channel, scan.schemas.get(channel.schema_id))
    if scan.stopped:
        raise LogError(path, f"corrupt MCAP ({scan.stopped}); `swarm log recover` can "
                             "salvage the readable part")


def require_complete(path: str | os.PathLike) -> None:
    """Cheap check that the file ends with an MCAP footer magic (LogError otherwise)."""
    with _open(path) as stream:
        size = os.fstat(stream.fileno()).st_size
        if size < 2 * len(MAGIC) + 29:
            raise LogError(path, "truncated MCAP (too short); try `swarm log recover`")
        stream.seek(size - len(MAGIC))
        if stream.read(len(MAGIC)) != MAGIC:
            raise LogError(path, "truncated MCAP (no footer, the recorder was probably "
                                 "killed); `swarm log recover IN OUT` makes it valid")


def log_metadata(path: str | os.PathLike) -> dict[str, str]:
    """The recorder's ``swarmtrack`` metadata record ({} when there is none)."""
    for record in _Scan(path).records():
        if isinstance(record, Metadata) and record.name == METADATA_NAME:
            return dict(record.metadata)
        if isinstance(record, Message):  # the recorder writes metadata before any message
            break
    return {}


def log_info(path: str | os.PathLike) -> dict[str, Any]:
    """Channels (topic, encoding, schema, count), message count, start/end ns, duration s,
    scenario name, run, the ``swarmtrack`` metadata, and whether the file is complete."""
    scan = _Scan(path)
    counts: dict[int, int] = {}
    start = end = None
    metadata: dict[str, str] = {}
    for record in scan.records():
        if isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            metadata = dict(record.metadata)
    channels = [{"topic": c.topic, "message_encoding": c.message_encoding,
                 "schema": scan.schema_name(c), "message_type": c.metadata.get("message_type", ""),
                 "messages": counts.get(c.id, 0)}
                for c in scan.channels.values()]
    by_type: dict[str, int] = {}
    for channel in channels:
        if channel["message_type"]:
            by_type[channel["message_type"]] = by_type.get(channel["message_type"], 0) + channel["messages"]
    return {"path": str(path), "complete": not scan.stopped, "stopped": scan.stopped,
            "channels": channels, "messages": sum(counts.values()), "message_types": by_type,
            "start_ns": start, "end_ns": end,
            "duration_s": (end - start) / 1e9 if start is not None else 0.0,
            "scenario_name": metadata.get("scenario_name", ""),
            "run": metadata.get("run", ""), "metadata": metadata}


def step_of(message_encoding: str, data: bytes) -> int | None:
    """The ``step`` field of a msgpack or JSON map message, if it has one."""
    try:
        if message_encoding == "msgpack":
            value = msgpack.unpackb(data, raw=False, strict_map_key=False)
        elif message_encoding == "json":
            value = json.loads(data)
        else:
            return None
    except ValueError:  # msgpack and json errors are ValueErrors
        return None
    step = value.get("step") if isinstance(value, dict) else None
    return step if isinstance(step, int) and not isinstance(step, bool) else None


def recover(in_path: str | os.PathLike, out_path: str | os.PathLike) -> RecoverResult:
    """Rewrite the readable prefix of ``in_path`` (e.g. a killed recorder's file) as a
    valid MCAP at ``out_path``: every complete message, channel, schema and metadata."""
    if Path(in_path).resolve() == Path(out_path).resolve():
        raise LogError(out_path, "recover needs an output path different from its input")
    _open(in_path).close()  # missing or not MCAP: LogError before creating the output
    scan = _Scan(in_path)
    try:
        out = open(out_path, "wb")
    except OSError as exc:
        raise LogError(out_path, f"cannot write: {exc.strerror}") from exc
    with out:
        writer = Writer(out, chunk_size=_CHUNK_SIZE, compression=CompressionType.NONE)
        writer.start(profile="", library="swarmtrack worldsim.logtools.recover")
        copied, last_step = _copy_records(scan, writer)
        writer.finish()
    if scan.stopped:
        log.warning("%s: stopped reading at %s; kept %d messages", in_path, scan.stopped,
                    copied)
    return RecoverResult(messages=copied, last_step=last_step, stopped=scan.stopped)


def _copy_records(scan: _Scan, writer: Writer) -> tuple[int, int | None]:
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    copied, last_step = 0, None
    for record in scan.records():
        if isinstance(record, Schema) and record.id not in schema_ids:
            schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                           record.data)
        elif isinstance(record, Channel) and record.id not in channel_ids:
            channel_ids[record.id] = writer.register_channel(
                record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                dict(record.metadata))
        elif isinstance(record, Message) and record.channel_id in channel_ids:
            writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                               record.publish_time, record.sequence)
            copied += 1
            step = step_of(scan.channels[record.channel_id].message_encoding, record.data)
            if step is not None and (last_step is None or step > last_step):
                last_step = step
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            writer.add_attachment(record.create_time, record.log_time, record.name,
                                  record.media_type, record.data)
    return copied, last_step


# --------------------------------------------------------------------------- CLI
def _clock_note(metadata: dict[str, str]) -> str:
    """How the log keeps time: simulated (sim, lockstep: start + k * dt) or the wall clock."""
    clock = metadata.get("clock")
    if clock == "sim":
        return f" of simulated time (step k at start_ns {metadata.get('start_ns', '?')} + k * dt)"
    return " of wall-clock time" if clock == "wall" else ""


def _measurement_model(scenario_text: str) -> str:
    """The [measurement] model of the logged scenario text ("" if none or unreadable)."""
    try:
        table = tomllib.loads(scenario_text).get("measurement")
    except tomllib.TOMLDecodeError:
        return ""
    model = table.get("model") if isinstance(table, dict) else None
    return model if isinstance(model, str) else ""


def format_info(info: dict[str, Any]) -> str:
    """``log_info`` as the text ``swarm log info`` prints."""
    state = "complete" if info["complete"] else f"TRUNCATED ({info['stopped']})"
    lines = [f"{info['path']}: {state}",
             f"scenario {info['scenario_name'] or '?'}, run {info['run'] or '?'}",
             f"{info['messages']} messages over {info['duration_s']:.3f} s"
             f"{_clock_note(info['metadata'])}"]
    types = info.get("message_types") or {}
    if types:
        lines.append("by message type: " + ", ".join(f"{k} {v}" for k, v in sorted(types.items())))
    estimation = [k for k in ESTIMATION_TYPES if k in types]
    if estimation:
        model = _measurement_model(info["metadata"].get("scenario_text", ""))
        lines.append(f"estimation run ({model + ' sensors' if model else 'sensor model unknown'}): "
                     + ", ".join(f"{types[k]} {k}" for k in estimation))
    for channel in info["channels"]:
        schema = f" [{channel['schema']}]" if channel["schema"] else ""
        kind = f" {channel['message_type']}" if channel.get("message_type") else ""
        lines.append(f"  {channel['messages']:8d}  {channel['topic']}  "
                     f"({channel['message_encoding']}){schema}{kind}")
    versions = {k[len("version."):]: v for k, v in info["metadata"].items()
                if k.startswith("version.")}
    if versions:
        lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``swarm log info LOG [--json]``, ``swarm log recover IN OUT`` and ``swarm log check
    LOG`` (worldsim.logcheck: exit 1 when it finds a problem); exit 2 on LogError."""
    parser = argparse.ArgumentParser(prog="swarm log", description="Inspect or repair logs.")
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="channels, message counts, duration, scenario")
    info.add_argument("log", metavar="LOG")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    fix = sub.add_parser("recover", help="rewrite a truncated log into a valid one")
    fix.add_argument("input", metavar="IN")
    fix.add_argument("output", metavar="OUT")
    check = sub.add_parser("check", help="is every record and message one Foxglove reads?")
    check.add_argument("log", metavar="LOG")
    ns = parser.parse_args(argv)
    if ns.command == "check":
        from worldsim.logcheck import main_check

        return main_check(ns.log)
    try:
        if ns.command == "info":
            found = log_info(ns.log)
            print(json.dumps(found, indent=2) if ns.json else format_info(found))
            return 0
        result = recover(ns.input, ns.output)
    except LogError as exc:
        print(f"swarm log: {exc}", file=sys.stderr)
        return 2
    tail = f"; the input stopped at: {result.stopped}" if result.stopped else ""
    print(f"{ns.output}: {result.messages} messages, last step {result.last_step}{tail}")
    return 0
