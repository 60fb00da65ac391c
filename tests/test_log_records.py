"""`swarm log recover` keeps every record type, and the replay's topic filter matches keys
exactly (issue #18: behaviour, not golden files).

recover: a file written with the plain mcap Writer holding two metadata records, schemas
(one shared by two channels, one unused), channels with their own metadata, a schemaless
channel, messages interleaved across channels in several chunks, and an attachment; the
recovered file holds the same records by content (ids may be renumbered), whole and when the
input is cut after the k-th chunk.

key_matches / topic_filter: an exact key matches itself only (not its prefixes or
extensions), ``*`` is one whole chunk, ``**`` any number of chunks.
"""

from __future__ import annotations

import pytest
from mcap.reader import make_reader
from mcap.records import Attachment, Metadata
from mcap.writer import CompressionType, Writer

from swarm.bus import key_matches
from worldsim import logtools
from worldsim.replay import topic_filter

METADATA = [("swarmtrack", {"scenario_name": "rec", "run": "r1", "seed": "7"}),
            ("extra", {"note": "second metadata record", "empty": ""})]


def _write(path, chunk_size=512):
    """The test log; returns what it holds: (metadata, schemas, channels, messages, attachments)."""
    buf = open(path, "wb")
    w = Writer(buf, chunk_size=chunk_size, compression=CompressionType.LZ4)
    w.start(profile="", library="test")
    pose = w.register_schema("swarm.Pose", "jsonschema", b'{"type": "object"}')
    w.register_schema("unused.Schema", "jsonschema", b'{"type": "array"}')
    report = w.register_schema("swarm.Report", "jsonschema", b'{"type": "object", "x": 1}')
    chans = {
        "swarm/r1/agent/0/pose": w.register_channel("swarm/r1/agent/0/pose", "json", pose, {"message_type": "AgentPose"}),
        "swarm/r1/agent/1/pose": w.register_channel("swarm/r1/agent/1/pose", "json", pose, {"message_type": "AgentPose"}),
        "/report": w.register_channel("/report", "json", report, {}),
        "raw": w.register_channel("raw", "msgpack", 0, {"k": "v"}),
    }
    for name, data in METADATA[:1]:
        w.add_metadata(name, data)
    messages = []
    for k in range(60):
        for topic, ch in chans.items():
            data = f'{{"step": {k}, "topic": "{topic}"}}'.encode() if topic != "raw" else bytes([k % 256]) * (k + 1)
            w.add_message(ch, log_time=1000 * k + len(messages), data=data, publish_time=1000 * k, sequence=k)
            messages.append((topic, 1000 * k + len(messages), data))
        if k == 30:
            w.add_metadata(*METADATA[1])  # a metadata record in the middle of the messages
            w.add_attachment(5, 6, "scenario.toml", "text/plain", b"[run]\nname = 'rec'\n")
    w.finish()
    buf.close()
    return messages


def _contents(path):
    """Everything a reader sees, ids replaced by what they point to."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {(s.name, s.encoding, s.data) for s in summary.schemas.values()}
        channels = set()
        for c in summary.channels.values():
            schema = summary.schemas.get(c.schema_id)
            channels.add((c.topic, c.message_encoding, schema.name if schema else "",
                          tuple(sorted(c.metadata.items()))))
        messages = [(c.topic, m.log_time, m.data, m.publish_time, m.sequence)
                    for _, c, m in reader.iter_messages(log_time_order=False)]
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        attachments = [(a.name, a.media_type, a.data, a.log_time, a.create_time) for a in reader.iter_attachments()]
    return schemas, channels, messages, metadata, attachments


def _stream_records(path, kind):
    """Records of one type read in file order without the summary (what a cut file has)."""
    return [r for r in logtools._Scan(path).records() if isinstance(r, kind)]


def test_recover_keeps_every_record_type(tmp_path):
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    sent = _write(src)
    result = logtools.recover(src, out)
    assert result.stopped == "" and result.messages == len(sent)
    schemas, channels, messages, metadata, attachments = _contents(out)
    want = _contents(src)
    assert metadata == METADATA  # both metadata records, in order, every key and value
    assert want[3] == METADATA
    # schemas used by a channel are kept (the unused one may be dropped, since no channel needs it)
    assert {s for s in want[0] if s[0] != "unused.Schema"} <= schemas <= want[0]
    assert channels == want[1] and len(channels) == 4
    assert messages == want[2] and len(messages) == len(sent)
    assert attachments == want[4] and len(attachments) == 1
    assert logtools.log_metadata(out) == METADATA[0][1]
    info = logtools.log_info(out)
    assert info["complete"] and info["metadata"] == METADATA[0][1] and info["messages"] == len(sent)


def test_recover_of_a_cut_file_keeps_the_metadata_before_the_cut(tmp_path):
    src = tmp_path / "in.mcap"
    _write(src, chunk_size=256)
    data = src.read_bytes()
    seen_second = False
    for cut in range(len(data) // 10, len(data), len(data) // 10):
        cut_path, out = tmp_path / "cut.mcap", tmp_path / f"out-{cut}.mcap"
        cut_path.write_bytes(data[:cut])
        result = logtools.recover(cut_path, out)
        before = [(m.name, dict(m.metadata)) for m in _stream_records(cut_path, Metadata)]
        after = _contents(out)
        assert after[3] == before  # every metadata record read before the cut, and no other
        assert METADATA[0] in after[3]  # the first one is written before any message
        seen_second |= METADATA[1] in after[3]
        assert len(after[2]) == result.messages
        assert [a[0] for a in after[4]] == [a.name for a in _stream_records(cut_path, Attachment)]
    assert seen_second


# ----------------------------------------------------------------------------- key matching

@pytest.mark.parametrize("pattern,key,match", [
    ("swarm/r/agent/1/pose", "swarm/r/agent/1/pose", True),
    ("swarm/r/agent/1/pose", "swarm/r/agent/1/pose/x", False),  # a longer key
    ("swarm/r/agent/1/pose", "swarm/r/agent/1", False),  # a prefix of the pattern
    ("swarm/r/agent/1", "swarm/r/agent/1/pose", False),  # the pattern a prefix of the key
    ("swarm/r/agent/1", "swarm/r/agent/10", False),  # a string prefix inside a chunk
    ("swarm/r/agent/10", "swarm/r/agent/1", False),
    ("swarm/r/world", "swarm/r/world/clock", False),
    ("swarm/r", "swarm/rr", False),
    ("a", "a", True),
    ("a", "b", False),
    ("a", "", False),
    ("", "a", False),
    ("swarm/r/agent/*/pose", "swarm/r/agent/12/pose", True),
    ("swarm/r/agent/*/pose", "swarm/r/agent/12/pose/x", False),
    ("swarm/r/agent/*/pose", "swarm/r/agent/1/2/pose", False),  # * is one chunk
    ("swarm/r/agent/*/pose", "swarm/r/agent/pose", False),  # ... and not zero
    ("swarm/r/agent/*", "swarm/r/agent/3", True),
    ("swarm/r/agent/*", "swarm/r/agent/3/pose", False),
    ("swarm/r/*/clock", "swarm/r/world/clock", True),
    ("swarm/r/**", "swarm/r/world/clock", True),
    ("swarm/r/**", "swarm/r", True),  # ** is zero chunks too
    ("swarm/r/**", "swarm/rr/world", False),
    ("swarm/**/pose", "swarm/r/agent/1/pose", True),
    ("swarm/**/pose", "swarm/pose", True),
    ("swarm/**/pose", "swarm/r/agent/1/pose/x", False),
    ("swarm/**/pose", "swarm/r/agent/1/poses", False),
    ("**", "a/b/c", True),
    ("**/c", "a/b/c", True),
    ("**/c", "a/b/cd", False),
    ("a/**/b/**/c", "a/x/b/y/z/c", True),
    ("a/**/b/**/c", "a/x/y/z/c", False),
    ("*", "a", True),
    ("*", "a/b", False),
])
def test_key_matches_exact_and_wildcards(pattern, key, match):
    assert key_matches(pattern, key) is match


def test_replay_topic_filter_is_exact():
    wanted = topic_filter(["swarm/r/agent/1/pose", "swarm/r/world/*"])
    assert wanted("swarm/r/agent/1/pose") and wanted("swarm/r/world/clock")
    for key in ("swarm/r/agent/1/pose/extra", "swarm/r/agent/10/pose", "swarm/r/agent/1",
                "swarm/r/world", "swarm/r/world/clock/x", "swarm/r/agent/1/posex"):
        assert not wanted(key), key
    assert topic_filter(None)("anything/at/all")
    with pytest.raises(ValueError, match="topics"):
        topic_filter([])


# ----------------------------------------------------------------------------- mutation survivors

def test_recover_reports_the_largest_step_and_an_unwritable_output(tmp_path):
    """last_step is the largest step read, not the last one; an output it cannot create is a
    LogError naming it (and the input is left alone)."""
    import json

    src = tmp_path / "steps.mcap"
    with open(src, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile="", library="test")
        ch = w.register_channel("/report", "json", 0, {})
        for i, step in enumerate([0, 1, 5, 2, 3]):
            w.add_message(ch, log_time=i, data=json.dumps({"step": step}).encode(), publish_time=i)
        w.finish()
    result = logtools.recover(src, tmp_path / "out.mcap")
    assert result.last_step == 5 and result.messages == 5
    with pytest.raises(logtools.LogError, match="cannot write"):
        logtools.recover(src, tmp_path / "no-such-dir" / "out.mcap")


def test_recover_warns_only_when_it_stopped_early(tmp_path, caplog):
    src = tmp_path / "in.mcap"
    _write(src)
    with caplog.at_level("WARNING", logger="worldsim.logtools"):
        logtools.recover(src, tmp_path / "whole.mcap")
    assert not [r for r in caplog.records if "stopped reading" in r.getMessage()]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[: len(src.read_bytes()) // 2])
    with caplog.at_level("WARNING", logger="worldsim.logtools"):
        logtools.recover(cut, tmp_path / "half.mcap")
    assert [r for r in caplog.records if "stopped reading" in r.getMessage()]


def test_recover_keeps_a_channel_whose_schema_is_missing_as_schemaless(tmp_path):
    """A channel naming a schema the file never held (a writer's bug, or a cut before it) is
    kept without a schema, its messages with it."""
    src = tmp_path / "orphan.mcap"
    with open(src, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile="", library="test")
        real = w.register_schema("S", "jsonschema", b"{}")
        ok = w.register_channel("/ok", "json", real, {})
        orphan = w.register_channel("/orphan", "json", real + 41, {})
        w.add_message(ok, log_time=1, data=b"{}", publish_time=1)
        w.add_message(orphan, log_time=2, data=b"{}", publish_time=2)
        w.finish()
    out = tmp_path / "out.mcap"
    assert logtools.recover(src, out).messages == 2
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {c.topic: c.schema_id for c in summary.channels.values()}
    assert by_topic["/orphan"] == 0 and summary.schemas[by_topic["/ok"]].name == "S"
