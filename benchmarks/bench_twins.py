"""How to make a log's bus channels decodable in Foxglove (issue #16): three ways, measured.

One 100-agent, 3-target R^2 step's 203 bus messages (as bench_recorder.py makes them), written
with the recorder's MCAP writer (lz4 chunks) into memory:

- ``twin+wire`` (what the recorder does): one JSON message per bus message, the twin's fields
  and ``wire``, the msgpack bytes in base64 (worldsim.twins.twin);
- ``twin|raw``: two messages per bus message, the twin's fields as JSON on one channel and the
  msgpack bytes on another in an encoding Foxglove decodes (ros1 ``uint8[] data``: a 4-byte
  length, then the bytes);
- ``json-only``: the twin's fields alone, replay re-encoding msgpack from them; what that
  costs when recording, when the recorder checks that the re-encoding gives the bytes back
  (it must: garbage and other encoders' bytes cannot be rebuilt), and whether it does.

    python benchmarks/bench_twins.py [--steps 50] [--log LOG ...]

``--log``: also count, over real logs, how many bus messages re-encode byte-identically.
"""

from __future__ import annotations

import argparse
import io
import statistics
import struct
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import orjson

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm import protocol as P  # noqa: E402
from worldsim import logtools, twins  # noqa: E402
from worldsim.mcap_writer import McapWriter  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_recorder import step_payload  # noqa: E402


def unfields(kind: str, twin: dict) -> dict:
    """The msgpack map a twin's fields came from (json-only's replay): the inverse of
    worldsim.twins.fields, in wire order."""
    out = {"v": P.PROTOCOL_VERSION, "type": kind}
    for field, k in twins.FIELDS[kind]:
        name = "timestamp" if field == "t_ns" else field
        v = twin.get(name)
        if k == "time":
            v = v["sec"] * 1_000_000_000 + v["nsec"]
        elif k == "rows":
            v = [[r["x"], r["y"]] + ([r["z"]] if "z" in r else []) for r in v]
        elif k == "vectors":
            v = [r["data"] for r in v]
        elif k == "optnums":
            v = [r.get("value") for r in v]
        elif k == "guarantees":
            v = [[n, b] for n, b in v.items()]
        elif k == "dropped":
            v = [[d["reason"], d["count"]] for d in v]
        out[field] = v
    return out


def reencodes(kind: str, data: bytes) -> bool:
    value = msgpack.unpackb(data, raw=False, strict_map_key=False)
    fields = twins.fields(kind, value)
    if fields is None:
        return False
    back = orjson.loads(orjson.dumps(fields))  # as the log would hold it
    return msgpack.packb(unfields(kind, back), use_bin_type=True) == data


def _writer() -> tuple[io.BytesIO, McapWriter, dict]:
    out = io.BytesIO()
    writer = McapWriter(out, 32 * 1024, "lz4")
    writer.start(profile="", library="bench")
    return out, writer, {}


def _channel(writer: McapWriter, channels: dict, topic: str, encoding: str) -> int:
    if topic not in channels:
        channels[topic] = writer.register_channel(topic, encoding, 0, {})
    return channels[topic]


def run(steps: int) -> dict[str, tuple[list[float], int]]:
    rng = np.random.default_rng(0)
    targets = np.array([[-0.2, 0.0], [0.2, 0.1], [0.0, -0.25]])
    payloads = [step_payload(k, rng.normal(0.0, 0.3, size=(100, 2)), targets)[0]
                for k in range(steps)]
    kinds = {key: P.message_type_for_key(key).__name__ for key, _ in payloads[0]}
    results = {}

    def twin_wire(w, ch, key, data, t):
        w.add_message(_channel(w, ch, key, "json"), t, twins.twin(kinds[key], data), 0)

    def twin_raw(w, ch, key, data, t):
        fields = twins.fields(kinds[key], msgpack.unpackb(data, raw=False, strict_map_key=False))
        w.add_message(_channel(w, ch, key, "json"), t, orjson.dumps(fields), 0)
        w.add_message(_channel(w, ch, "/raw/" + key, "ros1"), t,
                      struct.pack("<I", len(data)) + data, 0)

    def json_only(w, ch, key, data, t):
        kind = kinds[key]
        value = msgpack.unpackb(data, raw=False, strict_map_key=False)
        fields = twins.fields(kind, value)
        ok = msgpack.packb(unfields(kind, orjson.loads(orjson.dumps(fields))), use_bin_type=True) == data
        w.add_message(_channel(w, ch, key, "json"), t, orjson.dumps(fields if ok else {"wire": ""}), 0)

    for name, record in (("twin+wire", twin_wire), ("twin|raw", twin_raw), ("json-only", json_only)):
        out, writer, channels = _writer()
        laps = []
        for k, raw in enumerate(payloads):
            t = k * 100_000_000
            start = time.thread_time()
            for key, data in raw:
                record(writer, channels, key, data, t)
            writer.flush()
            laps.append((time.thread_time() - start) * 1e3)
        writer.finish()
        results[name] = (laps, len(out.getvalue()))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--log", nargs="*", default=[], help="logs to test re-encoding on")
    ns = parser.parse_args()
    for name, (laps, size) in run(ns.steps).items():
        print(f"{name:10s} cpu median {statistics.median(laps):.2f} ms/step (p90 "
              f"{np.percentile(laps, 90):.2f}), {size / ns.steps / 1024:.1f} KiB/step (lz4)")
    for log in ns.log:
        same = total = 0
        for message in logtools.iter_messages(log):
            if message.message_encoding == twins.WIRE_ENCODING:
                kind = P.message_type_for_key(message.topic)
                total += 1
                same += kind is not None and reencodes(kind.__name__, message.data)
        print(f"{log}: {same} of {total} bus messages re-encode byte-identically from JSON")


if __name__ == "__main__":
    main()
