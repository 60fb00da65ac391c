"""The recorder's flush on its own (issue #18): after McapWriter.flush / Recorder.flush every
message recorded so far is in the file, in a closed chunk a reader of the bytes written so far
can read (a SIGKILL after a flush loses nothing before it); before the flush, with a chunk
larger than what was recorded, nothing of the open chunk is; the chunk closes by itself only
past chunk_size. What `scripts/mutants.sh worldsim/mcap_writer.py` / `worldsim/recorder.py`
are aimed at (the SIGKILL test in test_recorder.py is the end-to-end one).
"""

from __future__ import annotations

import io
import os

import pytest
from mcap.exceptions import McapError
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader

from swarm import protocol as P
from worldsim.mcap_writer import McapWriter
from worldsim.recorder import Recorder


class Stream(io.BytesIO):
    """A BytesIO that counts its flushes."""

    flushes = 0

    def flush(self) -> None:
        self.flushes += 1
        super().flush()


def records(data: bytes) -> list:
    """Every record of a (possibly unfinished) MCAP byte string, chunks opened, up to where it ends."""
    out = []
    try:
        for record in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            out.append(record)
    except (McapError, EOFError, ValueError, AssertionError):
        pass
    return out


def messages(data: bytes) -> list[bytes]:
    return [r.data for r in records(data) if isinstance(r, Message)]


def writer(chunk_size: int = 1 << 20, compression: str = "none") -> tuple[McapWriter, Stream]:
    stream = Stream()
    w = McapWriter(stream, chunk_size, compression)
    w.start("", "test")
    sid = w.register_schema("s", "jsonschema", b"{}")
    assert w.register_channel("t", "json", sid, {}) == 1
    return w, stream


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_flush_ends_the_chunk_with_every_message(compression):
    w, stream = writer(compression=compression)
    for k in range(5):
        w.add_message(1, 100 + k, b"m%d" % k, k)
    assert messages(stream.getvalue()) == []  # the chunk is open: nothing readable yet
    before = stream.flushes
    w.flush()
    assert stream.flushes == before + 1
    assert messages(stream.getvalue()) == [b"m0", b"m1", b"m2", b"m3", b"m4"]
    kinds = [type(r) for r in records(stream.getvalue())]
    assert kinds.count(MessageIndex) == 1  # the chunk's message index written with it
    w.add_message(1, 200, b"late", 5)
    assert messages(stream.getvalue()) == [b"m0", b"m1", b"m2", b"m3", b"m4"]
    w.flush()
    assert messages(stream.getvalue())[-1] == b"late"


def test_flush_without_a_message_writes_no_chunk():
    w, stream = writer()
    size = len(stream.getvalue())
    w.flush()
    w.flush()
    assert len(stream.getvalue()) == size and stream.flushes >= 2
    w.add_message(1, 1, b"x", 0)
    w.flush()
    w.flush()  # a second flush: no empty chunk
    recs = records(stream.getvalue())
    assert [r.data for r in recs if isinstance(r, Message)] == [b"x"]
    with_chunks = records_with_chunks(stream.getvalue())
    assert sum(isinstance(r, Chunk) for r in with_chunks) == 1


def records_with_chunks(data: bytes) -> list:
    out = []
    try:
        for record in StreamReader(io.BytesIO(data), emit_chunks=True).records:
            out.append(record)
    except (McapError, EOFError, ValueError, AssertionError):
        pass
    return out


def test_the_chunk_closes_by_itself_only_past_chunk_size():
    """A message record is 31 bytes + data; the open chunk already holds the schema and channel."""
    w, stream = writer(chunk_size=10_000)
    held = w._chunk_len  # the schema's and channel's records
    w.add_message(1, 1, b"a" * (10_000 - held - 31), 0)  # exactly chunk_size: still open
    assert messages(stream.getvalue()) == []
    w.add_message(1, 2, b"", 1)  # one byte past: closed
    assert len(messages(stream.getvalue())) == 2
    w2, stream2 = writer(chunk_size=0)
    w2.add_message(1, 1, b"", 0)
    assert messages(stream2.getvalue()) == [b""]


def test_schemas_and_channels_alone_wait_for_a_message():
    """Records past chunk_size without a message do not make a chunk: the next message's does."""
    stream = Stream()
    w = McapWriter(stream, 16, "none")
    w.start("", "test")
    sid = w.register_schema("s" * 40, "jsonschema", b"{}")
    w.register_channel("t" * 40, "json", sid, {})
    assert not any(isinstance(r, Chunk) for r in records_with_chunks(stream.getvalue()))
    w.add_message(1, 5, b"x", 0)
    chunks = [r for r in records_with_chunks(stream.getvalue()) if isinstance(r, Chunk)]
    assert len(chunks) == 1 and chunks[0].message_start_time == 5 == chunks[0].message_end_time


def pose(step: int, agent: int) -> bytes:
    return P.AgentPose(step=step, t_ns=step * 10**8, agent_id=agent, position=(float(step), 0.0),
                       waypoint_step=-1, speed=0.5).encode()


@pytest.mark.parametrize("fsync", ["step", "background", "off"])
def test_recorder_flush_puts_every_step_in_the_file(tmp_path, fsync):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, scenario_text="", scenario_name="t", run="r1", fsync=fsync,
                   chunk_size=1 << 24).open()
    try:
        for step in range(3):
            for agent in range(4):
                rec.record_raw(P.pose_key("r1", agent), pose(step, agent), step * 10**8)
            assert len(messages(path.read_bytes())) == 4 * step  # this step's chunk is open
            rec.flush()
            assert len(messages(path.read_bytes())) == 4 * (step + 1)  # on disk, readable
    finally:
        rec.close()
    rec2 = Recorder(path, scenario_text="", scenario_name="t", run="r1", fsync=fsync)
    with pytest.raises(RuntimeError):
        rec2.flush()  # not open
    rec.close()
    with pytest.raises(RuntimeError):
        rec.flush()  # closed


def test_recorder_flush_fsyncs_per_step_when_asked(tmp_path, monkeypatch):
    """fsync = "step": flush ends in os.fsync of the log's descriptor; "off": never."""
    calls: list[int] = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    for fsync, want in (("step", True), ("off", False)):
        calls.clear()
        rec = Recorder(tmp_path / f"{fsync}.mcap", scenario_text="", scenario_name="t", run="r1",
                       fsync=fsync).open()
        calls.clear()
        rec.record_raw(P.pose_key("r1", 0), pose(0, 0), 0)
        rec.flush()
        assert (rec._file.fileno() in calls) is want
        rec.close()


def test_a_channel_record_at_exactly_chunk_size_keeps_the_chunk_open():
    """A message, then a channel whose record brings the open chunk to exactly chunk_size:
    still open (the chunk closes only past chunk_size); one byte more closes it."""
    probe, _ = writer()
    probe.add_message(1, 1, b"x", 0)
    before = probe._chunk_len
    probe.register_channel("u", "json", 1, {})
    size = probe._chunk_len  # the open chunk with the message and the new channel
    for chunk_size, closed in ((size, False), (size - 1, True)):
        w, stream = writer(chunk_size=chunk_size)
        w.add_message(1, 1, b"x", 0)
        assert w._chunk_len == before
        w.register_channel("u", "json", 1, {})
        assert (messages(stream.getvalue()) == [b"x"]) is closed
