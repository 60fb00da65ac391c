"""Recorder + logtools: round trip, Foxglove schema, metadata, SIGKILL + recover, errors.

``write_synthetic_log`` (also used by test_replay and test_plots) records a small run made of
real protocol messages and returns what it recorded, so tests compare bytes exactly.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from swarm import protocol as P
from worldsim import foxglove, logcheck, logtools, twins
from worldsim.logtools import LogError
from worldsim.recorder import (AGENTS_TOPIC, REPORT_TOPIC, SCENE_TOPIC, TARGETS_TOPIC, McapWriter,
                               Recorder)

RUN = "t1"
DT_NS = 50_000_000  # 50 ms between steps
T0_NS = 1_700_000_000_000_000_000


def synthetic_step(step: int, n: int, m: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Agents circling two targets drifting along x (metres)."""
    angle = 0.3 * step + np.arange(n) * 2 * math.pi / n
    targets = np.zeros((m, dim))
    targets[:, 0] = 0.02 * step + np.arange(m)
    agents = np.zeros((n, dim))
    agents[:, 0], agents[:, 1] = 0.5 + 0.4 * np.cos(angle), 0.4 * np.sin(angle)
    if dim == 3:
        agents[:, 2], targets[:, 2] = 0.1 * np.sin(angle), 0.05 * step
    return agents, targets


def step_messages(step: int, agents: np.ndarray, targets: np.ndarray
                  ) -> list[tuple[str, bytes, int]]:
    """(key, bytes, t_ns) of one lockstep step, in publication order."""
    t = T0_NS + step * DT_NS
    out = [(P.targets_key(RUN), P.TargetStates(step, t, targets).encode(), t)]
    out += [(P.pose_key(RUN, i), P.AgentPose(i, step, t, p, step - 1, 1.0).encode(), t + 1000 + i)
            for i, p in enumerate(agents)]
    n = len(agents)
    report = P.StepReport(step, t, "optimal", objective=-0.4 - 0.01 * step,
                          lambda2_visibility=0.4 + 0.01 * step, lambda2_network=0.2,
                          solve_ms=3.0 + step % 3, agents=tuple(range(n)), waypoints=agents)
    out += [(P.waypoint_key(RUN, i), P.Waypoint(i, step, t, p).encode(), t + 2_000_000 + i)
            for i, p in enumerate(agents)]
    out.append((P.report_key(RUN), report.encode(), t + 3_000_000))
    return out


def write_synthetic_log(path: Path, n: int = 3, m: int = 2, steps: int = 20, dim: int = 2,
                        compression: str = "lz4") -> list[tuple[str, bytes, int]]:
    """Record ``steps`` steps (raw + viewer + report JSON, flush per step); return raw."""
    recorded: list[tuple[str, bytes, int]] = []
    with Recorder(path, scenario_text="[run]\nname = 'synthetic'\n", scenario_name="synthetic",
                  run=RUN, metadata={"seed": "7"}, compression=compression) as rec:
        for k in range(steps):
            agents, targets = synthetic_step(k, n, m, dim)
            raw = step_messages(k, agents, targets)
            for key, data, t in raw:
                rec.record_raw(key, data, t)
            vis = np.exp(-np.linalg.norm(agents[:, None] - targets[None], axis=2))
            net = np.exp(-np.linalg.norm(agents[:, None] - agents[None], axis=2))
            rec.record_viewer(k, raw[-1][2], agents, targets, vis, net, (0.3, 0.5))
            rec.record_report_json(P.decode(raw[-1][1]).to_dict(), raw[-1][2])
            rec.flush()
            recorded += raw
    return recorded


def read_all(path: Path) -> list:
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return list(reader.iter_messages(log_time_order=False))


@pytest.fixture(scope="module")
def log2d(tmp_path_factory) -> tuple[Path, list]:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    return path, write_synthetic_log(path)


def test_every_raw_message_present_byte_identical_in_order(log2d):
    path, recorded = log2d
    messages = read_all(path)
    twinned = [(ch.topic, msg, s, ch) for s, ch, msg in messages if ch.metadata.get("wire_encoding")]
    assert [(topic, twins.wire(msg.data), msg.log_time) for topic, msg, _, _ in twinned] == recorded
    assert len(recorded) == 20 * (1 + 3 + 3 + 1)
    for topic, msg, schema, ch in twinned:
        kind = P.message_type_for_key(topic)
        assert ch.message_encoding == "json" and ch.metadata["wire_encoding"] == "msgpack"
        assert ch.metadata["message_type"] == kind.__name__
        assert schema.name == f"swarmtrack.{kind.__name__}" and schema.encoding == "jsonschema"
        twin = json.loads(msg.data)
        jsonschema.validate(twin, twins.strict_schema(kind.__name__))
        decoded = P.decode(twins.wire(msg.data), expected=kind)
        assert twin["step"] == decoded.step
        assert twin["timestamp"]["sec"] * 10**9 + twin["timestamp"]["nsec"] == decoded.t_ns
    # what every reader gets: the bus messages as they went over the wire
    assert [(m.topic, m.data, m.log_time) for m in logtools.iter_messages(path)
            if m.message_encoding == "msgpack"] == recorded


def test_twins_are_foxglove_parsable_and_plot_ready():
    for kind in (*twins.FIELDS, ""):
        assert logcheck.parser_problems(twins.schema(kind)) == []
        jsonschema.Draft202012Validator.check_schema(twins.strict_schema(kind))
    assert logcheck.parser_problems(foxglove.report_schema()) == []
    report = P.StepReport(3, 2**62 + 5, "optimal", objective=None, lambda2_visibility=0.5,
                          guarantees=(("coverage", True), ("separation", False)),
                          dropped=(("bad_AgentPose", 2), ("stale_step", 1)), agents=(0, 1),
                          waypoints=((0.0, 1.0), (2.0, 3.0)))
    twin = json.loads(twins.twin("StepReport", report.encode()))
    assert "objective" not in twin and twin["lambda2_visibility"] == 0.5
    assert twin["timestamp"] == {"sec": (2**62 + 5) // 10**9, "nsec": (2**62 + 5) % 10**9}
    assert twin["guarantees"] == {"coverage": True, "separation": False}
    assert twin["dropped"] == [{"reason": "bad_AgentPose", "count": 2},
                               {"reason": "stale_step", "count": 1}] and twin["dropped_total"] == 3
    assert twin["waypoints"] == [{"x": 0.0, "y": 1.0}, {"x": 2.0, "y": 3.0}]
    truth = P.TruthReport(1, 5, True, (2, 1), (None, 0.5), (None, 0.25), (None, 1.5))
    twin = json.loads(twins.twin("TruthReport", truth.encode()))
    assert twin["estimate_error"] == [{}, {"value": 0.5}]
    jsonschema.validate(twin, twins.strict_schema("TruthReport"))
    # garbage and a type that does not match: the bytes alone, still recoverable
    for kind, data in (("AgentPose", b"\xc1garbage"), ("Clock", report.encode()), ("", b"x")):
        assert json.loads(twins.twin(kind, data)).keys() == {"wire"}
        assert twins.wire(twins.twin(kind, data)) == data
    nan = P.AgentPose(1, 2, 3, (0.0, 1.0), 1, 1.0).to_dict() | {"position": [float("nan"), 1.0]}
    assert json.loads(twins.twin("AgentPose", msgpack.packb(nan))).keys() == {"wire"}


def test_viewer_channels_validate_against_the_official_schemas(log2d):
    path, _ = log2d
    scene_schema = foxglove.official_schema("foxglove.SceneUpdate")
    poses_schema = foxglove.official_schema("foxglove.PosesInFrame")
    validator = jsonschema.validators.validator_for(scene_schema)(scene_schema)
    validator.check_schema(scene_schema)
    scenes = [(s, ch, msg) for s, ch, msg in read_all(path) if ch.topic == SCENE_TOPIC]
    assert len(scenes) == 20
    for schema, channel, message in scenes:
        assert schema.name == "foxglove.SceneUpdate" and schema.encoding == "jsonschema"
        assert json.loads(schema.data) == scene_schema  # the official schema, embedded
        assert channel.message_encoding == "json"
        scene = json.loads(message.data)
        validator.validate(scene)
        ids = [e["id"] for e in scene["entities"]]
        assert ids == ["agents", "targets", "visibility", "network", "sensing_band"]
        stamps = {(e["timestamp"]["sec"] * 10**9 + e["timestamp"]["nsec"]) for e in scene["entities"]}
        assert stamps == {message.log_time}  # one clock per log
    entities = {e["id"]: e for e in json.loads(scenes[0][2].data)["entities"]}
    assert len(entities["agents"]["spheres"]) == 3 and len(entities["targets"]["cubes"]) == 2
    assert len(entities["sensing_band"]["lines"]) == 4  # 2 rings x 2 targets
    assert all(line["type"] == 1 for line in entities["sensing_band"]["lines"])
    assert sum(len(ln["indices"]) for ln in entities["visibility"]["lines"]) == 2 * 3 * 2
    poses = [(s, msg) for s, ch, msg in read_all(path) if ch.topic in (AGENTS_TOPIC, TARGETS_TOPIC)]
    assert len(poses) == 40
    for schema, message in poses:
        assert schema.name == "foxglove.PosesInFrame"
        value = json.loads(message.data)
        jsonschema.validate(value, poses_schema)
        assert value["frame_id"] == "world" and len(value["poses"]) in (2, 3)


def test_report_channel_is_plottable_json(log2d):
    path, _ = log2d
    reports = [(s, msg) for s, ch, msg in read_all(path) if ch.topic == REPORT_TOPIC]
    assert len(reports) == 20
    schema = json.loads(reports[0][0].data)
    assert reports[0][0].name == "swarmtrack.Report" and logcheck.parser_problems(schema) == []
    for _, message in reports:
        report = json.loads(message.data)
        jsonschema.validate(report, foxglove.report_schema())
        for key in ("lambda2_visibility", "lambda2_network", "objective", "solve_ms"):
            assert isinstance(report[key], float)


def test_a_good_log_checks_clean_and_a_bad_one_does_not(tmp_path, log2d, capsys):
    path, _ = log2d
    assert logcheck.problems(path) == []
    assert logtools.main(["check", str(path)]) == 0
    # a scene missing required arrays, a report schema Foxglove's parser refuses
    bad = tmp_path / "bad.mcap"
    with Recorder(bad, scenario_text="", scenario_name="bad", run=RUN) as rec:
        rec.record_raw(P.pose_key(RUN, 0), P.AgentPose(0, 0, 5, (0.0, 0.0), -1, 1.0).encode(), 5)
        rec._record_json(SCENE_TOPIC, b'{"deletions":[],"entities":[{"id":"x"}]}', 6)
        rec._record_json(REPORT_TOPIC, b'{"step":1}', 4)  # also back in time
    found = logcheck.problems(bad)
    assert any("/scene: message 0" in line and "required" in line for line in found)
    assert any("order" in line for line in found)
    assert any("/report: message 0" in line for line in found)
    capsys.readouterr()
    assert logtools.main(["check", str(bad)]) == 1
    assert len(capsys.readouterr().out.strip().splitlines()) == len(found)


def test_metadata_and_log_info(log2d):
    path, _ = log2d
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    record = meta["swarmtrack"]
    assert record["scenario_name"] == "synthetic" and record["run"] == RUN
    assert record["scenario_text"].startswith("[run]") and record["seed"] == "7"
    for package in ("eclipse-zenoh", "numpy", "mcap", "msgpack", "cvxpy", "clarabel",
                    "swarmtrack"):
        assert record[f"version.{package}"]
    info = logtools.log_info(path)
    assert info["complete"] and info["scenario_name"] == "synthetic"
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert counts[P.pose_key(RUN, 0)] == 20 and counts[SCENE_TOPIC] == 20
    assert info["messages"] == 20 * 8 + 20 * 4  # + /scene, /report, /agents, /targets
    assert info["duration_s"] == pytest.approx(19 * DT_NS / 1e9 + 0.003, abs=1e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_scene_variants_validate(dim):
    upstream = foxglove.official_schema("foxglove.SceneUpdate")
    validator = jsonschema.validators.validator_for(upstream)(upstream)
    agents, targets = synthetic_step(4, 5, 3, dim)
    for vis, net, band, m in [(None, None, None, 3), (np.ones((5, 3)), np.ones((5, 5)),
                                                      (0.1, 0.2), 3),
                              (None, None, (0.1, 0.2), 0)]:
        scene = foxglove.scene_update(4, 1_500_000_001, agents, targets[:m],
                                      None if vis is None else vis[:, :m], net, band, 0.02)
        validator.validate(scene)
        entities = {e["id"]: e for e in scene["entities"]}
        assert entities["agents"]["timestamp"] == {"sec": 1, "nsec": 500_000_001}
        assert len(entities["targets"]["cubes"]) == m
        assert all(set(foxglove.PRIMITIVE_KINDS) <= set(e) for e in scene["entities"])
        zs = {p["pose"]["position"]["z"] for p in entities["agents"]["spheres"]}
        assert (zs == {0.0}) == (dim == 2)
        if net is not None:  # all 10 pairs, one shade (weight 1)
            assert [len(ln["indices"]) for ln in entities["network"]["lines"]] == [20]
    with pytest.raises(ValueError, match="finite"):
        foxglove.scene_json(0, 0, np.full((2, 2), np.nan), targets, None, None, None, 0.1)


def test_report_json_handles_numpy_nan_and_pairs():
    report = {"step": np.int64(3), "t_ns": 5, "status": "optimal", "objective": float("nan"),
              "lambda2_visibility": np.float64(0.25), "lambda2_targets": np.array([0.1, 0.2]),
              "guarantees": [["coverage", True]], "dropped": [["AgentPose.position", 2]]}
    report = P.StepReport(0, 0, "x").to_dict() | report
    view = json.loads(foxglove.report_json(report, speeds=np.array([0.5])))
    jsonschema.validate(view, foxglove.report_schema())
    assert "objective" not in view and view["lambda2_visibility"] == 0.25  # NaN: left out
    assert view["guarantees"] == {"coverage": True} and view["dropped_total"] == 2
    assert view["speeds"] == [0.5]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_lean_writer_writes_the_bytes_of_mcaps_writer(seed, compression):
    """Random schemas, channels, messages, metadata, flushes and chunk sizes: the same file."""
    import io
    import random

    rnd = random.Random(seed)
    chunk_size = rnd.choice([64, 1000, 4096, 32 * 1024])
    ours, theirs = io.BytesIO(), io.BytesIO()
    lean = McapWriter(ours, chunk_size, compression)
    ref = Writer(theirs, chunk_size=chunk_size, compression=getattr(CompressionType,
                                                                    compression.upper()))
    lean.start("", "lib")
    ref.start(profile="", library="lib")
    assert lean.register_schema("s", "jsonschema", b"{}") == ref.register_schema(
        name="s", encoding="jsonschema", data=b"{}")
    channels = 0
    for op in range(rnd.randint(1, 600)):
        r = rnd.random()
        if r < 0.04 or channels == 0:
            channels += 1
            meta = {"key": f"k{channels}"} if r < 0.02 else {}
            schema = rnd.choice([0, 1])
            assert lean.register_channel(f"t{channels}", "msgpack", schema, meta) == \
                ref.register_channel(topic=f"t{channels}", message_encoding="msgpack",
                                     schema_id=schema, metadata=meta)
        elif r < 0.1:
            lean.flush()
            ref.flush()
        elif r < 0.11:
            lean.add_metadata(f"m{op}", {"a": str(op)})
            ref.add_metadata(f"m{op}", {"a": str(op)})
        else:
            channel, t = rnd.randint(1, channels), rnd.randint(0, 10 ** 12)
            data = rnd.randbytes(rnd.randint(0, 3000 if r > 0.98 else 300))
            lean.add_message(channel, t, data, op)
            ref.add_message(channel_id=channel, log_time=t, data=data, publish_time=t,
                            sequence=op)
    lean.finish()
    ref.finish()
    assert ours.getvalue() == theirs.getvalue()


@pytest.mark.parametrize("mode", ["background", "step", "off"])
def test_every_fsync_mode_writes_a_valid_log(tmp_path, mode):
    path = tmp_path / f"{mode}.mcap"
    with Recorder(path, scenario_text="", scenario_name="s", run="r", fsync=mode) as rec:
        for k in range(5):
            rec.record_raw("swarm/r/world/clock", P.Clock(k, k, 1, "lockstep").encode(), k)
            rec.flush()
    assert len(read_all(path)) == 5
    with pytest.raises(ValueError, match="fsync"):
        Recorder(path, scenario_text="", scenario_name="s", run="r", fsync="always")


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_every_compression_keeps_the_bytes(tmp_path, compression):
    path = tmp_path / f"{compression}.mcap"
    sent = [(P.pose_key("r", i % 3), P.AgentPose(i % 3, i, i, (0.1 * i, 1.0), -1, 1.0).encode(),
             i) for i in range(60)]
    with Recorder(path, scenario_text="", scenario_name="s", run="r",
                  compression=compression, chunk_size=512) as rec:
        for key, data, t in sent:
            rec.record_raw(key, data, t)
            if t % 10 == 9:
                rec.flush()
    got = [(ch.topic, twins.wire(msg.data), msg.log_time) for _, ch, msg in read_all(path)]
    assert got == sent
    assert [(m.topic, m.data, m.log_time) for m in logtools.iter_messages(path)] == sent
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert chunks and {c.compression for c in chunks} == {"" if compression == "none"
                                                          else compression}
    with pytest.raises(ValueError, match="compression"):
        Recorder(path, scenario_text="", scenario_name="s", run="r", compression="gzip")


def test_scene_log_time_can_follow_the_raw_clock(tmp_path):
    path = tmp_path / "clock.mcap"
    agents, targets = synthetic_step(0, 3, 1, 2)
    with Recorder(path, scenario_text="", scenario_name="s", run="r") as rec:
        rec.record_viewer(0, 100, agents, targets, log_time_ns=T0_NS)
    messages = read_all(path)
    assert [ch.topic for _, ch, _ in messages] == [SCENE_TOPIC, AGENTS_TOPIC, TARGETS_TOPIC]
    sec, nsec = divmod(T0_NS, 10**9)
    for _, _, message in messages:  # the entities and poses on the log's clock too
        assert message.log_time == T0_NS
        value = json.loads(message.data)
        stamp = value["entities"][0]["timestamp"] if "entities" in value else value["timestamp"]
        assert stamp == {"sec": sec, "nsec": nsec}


def test_lifecycle_errors(tmp_path):
    rec = Recorder(tmp_path / "x.mcap", scenario_text="", scenario_name="s", run="r")
    with pytest.raises(RuntimeError, match="not open"):
        rec.record_raw("swarm/r/world/clock", b"\x80", 0)
    with rec:
        with pytest.raises(ValueError, match="key"):
            rec.record_raw("/scene", b"", 0)
        with pytest.raises(ValueError, match="agent_positions"):
            rec.record_viewer(0, 0, np.zeros((3, 4)), np.zeros((1, 4)))
        with pytest.raises(ValueError, match="visibility_weights"):
            rec.record_viewer(0, 0, np.zeros((3, 2)), np.zeros((1, 2)), np.zeros((2, 2)))
        rec.record_viewer(0, 0, [], np.zeros((2, 3)))  # every agent lost
        rec.record_viewer(1, 1, np.zeros((2, 3)), [])  # no targets
    rec.close()  # idempotent
    assert rec.closed
    with pytest.raises(RuntimeError, match="opens once"):
        rec.open()  # would truncate the finished log
    with pytest.raises(ValueError, match="reserved"):
        Recorder(tmp_path / "y.mcap", scenario_text="", scenario_name="s", run="r",
                 metadata={"run": "other"})


def test_recorder_is_thread_safe(tmp_path):
    import threading

    path = tmp_path / "threads.mcap"
    with Recorder(path, scenario_text="", scenario_name="s", run="r") as rec:
        def pump(i: int) -> None:
            for k in range(200):
                rec.record_raw(P.pose_key("r", i), P.AgentPose(i, k, k, (0.0, 1.0), -1,
                                                                1.0).encode(), k)
        threads = [threading.Thread(target=pump, args=(i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    info = logtools.log_info(path)
    assert info["messages"] == 1600 and info["complete"]


# ----------------------------------------------------------------------------- SIGKILL
CHILD = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{root!r}, {tests!r}]
    import numpy as np
    from test_recorder import synthetic_step, step_messages
    from worldsim.recorder import Recorder
    # chunks larger than the whole run (a step is ~6 KB): only flush() ends one (issue #18)
    with Recorder(sys.argv[1], scenario_text="", scenario_name="kill", run="t1",
                  chunk_size=1 << 26) as rec:
        for k in range(100000):
            agents, targets = synthetic_step(k, 20, 3, 2)
            for key, data, t in step_messages(k, agents, targets):
                rec.record_raw(key, data, t)
                time.sleep(0.0002)
            rec.record_viewer(k, t, agents, targets)
            rec.flush()
            print(k, flush=True)
""")


def test_sigkilled_recorder_is_recovered_with_all_but_the_last_step(tmp_path):
    path, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    root = str(Path(__file__).resolve().parents[1])
    code = CHILD.format(root=root, tests=str(Path(__file__).resolve().parent))
    child = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE,
                             text=True)
    try:
        flushed = -1
        while flushed < 8:
            line = child.stdout.readline()
            assert line, "recorder child exited early"
            flushed = int(line)
        time.sleep(0.013)  # land the kill somewhere inside a later step
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    with pytest.raises(LogError, match="truncated"):
        list(logtools.iter_messages(path))
    assert not logtools.log_info(path)["complete"]

    result = logtools.recover(path, fixed)
    assert result.last_step is not None and result.last_step >= flushed
    steps: dict[int, int] = {}
    for _, channel, message in read_all(fixed):  # valid file: summary present
        if channel.metadata.get("wire_encoding") == "msgpack":
            step = P.decode(twins.wire(message.data)).step
            steps[step] = steps.get(step, 0) + 1
    per_step = 1 + 20 + 20 + 1
    complete = [k for k, count in steps.items() if count == per_step]
    assert sorted(steps) == list(range(len(steps)))  # no gaps
    assert set(range(flushed + 1)) <= set(complete)  # every flushed step whole
    assert len(steps) - len(complete) <= 1  # at most the last one partial
    assert logcheck.problems(fixed) == []  # and Foxglove reads the recovered file
    assert steps[max(steps)] <= per_step and result.messages >= per_step * (flushed + 1)


def test_recover_on_every_truncation_point_yields_a_valid_prefix(tmp_path, log2d):
    data = log2d[0].read_bytes()
    previous = -1
    for cut in range(0, len(data), max(1, len(data) // 150)):
        cut_path = tmp_path / "cut.mcap"
        cut_path.write_bytes(data[:cut])
        try:
            result = logtools.recover(cut_path, tmp_path / "out.mcap")
        except LogError:
            assert cut < 8  # only a file without the magic is refused
            continue
        assert len(read_all(tmp_path / "out.mcap")) == result.messages >= previous
        previous = result.messages
    assert logtools.recover(log2d[0], tmp_path / "whole.mcap").messages == 240
    assert logtools.recover(log2d[0], tmp_path / "whole.mcap").stopped == ""


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_corrupted_chunk_stops_recovery_there(tmp_path, compression):
    whole = tmp_path / "whole.mcap"
    write_synthetic_log(whole, compression=compression)
    for eighth in range(2, 7):  # bytes overwritten inside some chunk of the data section
        data = bytearray(whole.read_bytes())
        with open(whole, "rb") as f:
            chunks = make_reader(f).get_summary().chunk_indexes
        chunk = chunks[len(chunks) * eighth // 8]
        at = chunk.chunk_start_offset + chunk.chunk_length // 2
        data[at:at + 16] = b"\xff" * 16
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(bytes(data))
        result = logtools.recover(bad, tmp_path / "out.mcap")
        assert 0 < result.messages < 240 and result.stopped, (eighth, result)
        assert len(read_all(tmp_path / "out.mcap")) == result.messages
        with pytest.raises(LogError, match="corrupt"):
            list(logtools.iter_messages(bad))
        assert not logtools.log_info(bad)["complete"]


@pytest.mark.parametrize("content, problem", [
    (None, "no such file"), (b"", "not an MCAP"), (b"hello, not a log at all", "not an MCAP")])
def test_bad_files_give_one_line_log_errors(tmp_path, content, problem):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    for call in (lambda: logtools.log_info(path), lambda: list(logtools.iter_messages(path)),
                 lambda: logtools.recover(path, tmp_path / "o.mcap")):
        with pytest.raises(LogError) as err:
            call()
        assert problem in str(err.value) and str(path) in str(err.value)
        assert "\n" not in str(err.value) and isinstance(err.value, ValueError)


def test_log_cli_info_and_recover(tmp_path, log2d, capsys):
    assert logtools.main(["info", str(log2d[0])]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "foxglove.SceneUpdate" in out and "synthetic" in out
    assert logtools.main(["info", "--json", str(log2d[0])]) == 0
    assert json.loads(capsys.readouterr().out)["messages"] == 240
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log2d[0].read_bytes()[:20000])
    assert logtools.main(["recover", str(cut), str(tmp_path / "ok.mcap")]) == 0
    assert "last step" in capsys.readouterr().out
    assert logtools.main(["info", str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err
