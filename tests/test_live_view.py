"""The live view (issue #16): a real client speaking the Foxglove WebSocket protocol
(subprotocol foxglove.sdk.v1, over the websockets library) sees the recorder's channels advertised
with their schemas, subscribes to all and decodes messages on every one of them; a stalled
viewer never slows the recording, and what the view cannot take is dropped and counted."""

from __future__ import annotations

import asyncio
import json
import struct
import time

import numpy as np
import pytest

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")

from swarm import protocol as P  # noqa: E402
from swarm.transport import free_port  # noqa: E402
from test_recorder import RUN, step_messages, synthetic_step  # noqa: E402
from worldsim import twins  # noqa: E402
from worldsim.live import LiveView, parse_address  # noqa: E402
from worldsim.recorder import Recorder  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"  # foxglove-sdk 0.30: the Foxglove WebSocket protocol v1 under its new name
MESSAGE_DATA = 0x01


def record_steps(rec: Recorder, steps: range) -> None:
    for k in steps:
        agents, targets = synthetic_step(k, 3, 2, 2)
        raw = step_messages(k, agents, targets)
        for key, data, t in raw:
            rec.record_raw(key, data, t)
        rec.record_viewer(k, raw[-1][2], agents, targets, None, None, (0.3, 0.5))
        rec.record_report_json(P.decode(raw[-1][1]).to_dict(), raw[-1][2])
        rec.flush()


async def _advertised(ws, want: int, timeout: float = 10.0) -> dict[int, dict]:
    channels: dict[int, dict] = {}
    deadline = time.monotonic() + timeout
    while len(channels) < want and time.monotonic() < deadline:
        frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "advertise":
                channels.update({c["id"]: c for c in msg["channels"]})
    return channels


def test_a_websocket_client_sees_subscribes_and_decodes_every_channel(tmp_path):
    view = LiveView(port=free_port())
    try:
        with Recorder(tmp_path / "live.mcap", scenario_text="", scenario_name="live", run=RUN,
                      live=view) as rec:
            record_steps(rec, range(1))  # every channel exists (nobody listens yet)

            async def client() -> tuple[dict, dict]:
                async with websockets.connect(view.address, subprotocols=[SUBPROTOCOL], close_timeout=0.5) as ws:
                    channels = await _advertised(ws, 4 + 8)  # viewer + 8 bus keys
                    subs = {i: c for i, c in enumerate(channels.values(), start=1)}
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
                    await asyncio.sleep(0.3)
                    await asyncio.to_thread(record_steps, rec, range(1, 4))
                    got: dict[str, list] = {}
                    deadline = time.monotonic() + 10
                    while len(got) < len(subs) and time.monotonic() < deadline:
                        frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
                        if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                            sub, t = struct.unpack_from("<IQ", frame, 1)
                            got.setdefault(subs[sub]["topic"], []).append((t, frame[13:]))
                    return subs, got

            subs, got = asyncio.run(client())
    finally:
        view.close()
    topics = {c["topic"]: c for c in subs.values()}
    assert {"/scene", "/report", "/agents", "/targets", P.pose_key(RUN, 0),
            P.report_key(RUN)} <= set(topics)
    assert set(got) == set(topics)  # a message on every channel
    for topic, channel in topics.items():
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        schema = json.loads(channel["schema"])
        for t, payload in got[topic]:
            value = json.loads(payload)  # decodes as the log's JSON does
            if topic.startswith("swarm/"):
                kind = P.message_type_for_key(topic)
                assert channel["schemaName"] == f"swarmtrack.{kind.__name__}"
                assert isinstance(P.decode(twins.wire(payload), kind), kind)
                assert value["timestamp"]["sec"] * 10**9 + value["timestamp"]["nsec"] <= t
            else:
                assert schema["title"] == channel["schemaName"]
    assert view.dropped == 0


def test_a_stalled_viewer_never_slows_the_run_and_drops_are_counted(tmp_path):
    view = LiveView(port=free_port(), backlog=50)
    try:
        async def stalled() -> None:  # connects, subscribes to everything, never reads again
            async with websockets.connect(view.address, subprotocols=[SUBPROTOCOL], close_timeout=0.5,
                                          max_queue=1) as ws:
                channels = await _advertised(ws, 4)
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": i, "channelId": c} for i, c in enumerate(channels, start=1)]}))
                view.paused.set()  # and the server stalls too: the view's queue fills
                await asyncio.to_thread(time.sleep, 0.1)
                with Recorder(None, scenario_text="", scenario_name="s", run=RUN, live=view) as rec:
                    start = time.perf_counter()
                    record_steps(rec, range(40))  # 40 x 12 messages
                    elapsed = time.perf_counter() - start
                assert elapsed < 2.0
        with Recorder(None, scenario_text="", scenario_name="s", run=RUN, live=view):
            pass  # the viewer channels exist before the client connects
        asyncio.run(stalled())
    finally:
        view.close()
    assert view.dropped >= 40 * 12 - 50


def test_addresses():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    for bad in ("", "host:", "70000", "x:y"):
        with pytest.raises(ValueError, match="PORT"):
            parse_address(bad)


def test_replay_serves_every_channel_of_the_log(tmp_path):
    import threading

    from test_recorder import write_synthetic_log
    from worldsim.replay import replay

    path = tmp_path / "run.mcap"
    recorded = write_synthetic_log(path, steps=5)
    view = LiveView(port=free_port())
    stop = threading.Event()
    published: list[tuple[str, bytes]] = []
    failed: list[BaseException] = []

    def work() -> None:
        try:
            replay(lambda k, d: published.append((k, d)), path, rate=4.0, loop=True, stop=stop,
                   live=view)
        except BaseException as exc:  # noqa: BLE001 - shown by the test
            failed.append(exc)
    worker = threading.Thread(target=work)
    try:
        async def client() -> dict[str, int]:
            async with websockets.connect(view.address, subprotocols=[SUBPROTOCOL],
                                          close_timeout=0.5) as ws:
                worker.start()
                subs: dict[int, str] = {}
                got: dict[str, int] = {}
                deadline = time.monotonic() + 15
                while (len(subs) < 12 or len(got) < len(subs)) and time.monotonic() < deadline:
                    assert not failed, failed
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 0.5)
                    except TimeoutError:
                        continue
                    op = json.loads(frame) if isinstance(frame, str) else {}
                    if op.get("op") == "advertise":
                        new = op["channels"]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
                        subs.update({c["id"]: c["topic"] for c in new})
                    elif op.get("op") == "status" and "Unknown channel ID" in op["message"]:
                        # foxglove-sdk 0.30 can advertise a channel a moment before it takes
                        # subscriptions to it: ask again, as a patient viewer would
                        channel = int(op["message"].rsplit(":", 1)[1])
                        await asyncio.sleep(0.05)
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": channel, "channelId": channel}]}))
                    elif isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                        (sub,) = struct.unpack_from("<I", frame, 1)
                        json.loads(frame[13:])
                        got[subs[sub]] = got.get(subs[sub], 0) + 1
                return got
        got = asyncio.run(client())
    finally:
        stop.set()
        if worker.is_alive() or worker.ident is not None:
            worker.join(10)
        view.close()
    assert not failed, failed
    assert len(got) == 4 + 8, got
    assert {"/scene", "/report", "/agents", "/targets"} <= set(got)
    assert published[:len(recorded)] == [(k, d) for k, d, _ in recorded]  # the bus: the same bytes


def test_the_layout_plots_fields_the_report_has():
    from pathlib import Path

    from worldsim import foxglove

    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json").read_text())
    panels, stack = [], [layout["content"]]
    while stack:
        node = stack.pop()
        if node.get("type") == "panel":
            panels.append(node)
        stack += [item["content"] for item in node.get("items", [])]
    assert {p["panelType"] for p in panels} == {"ThreeDee", "Plot"}
    fields = foxglove.report_schema()["properties"]
    paths = [s["value"] for p in panels if p["panelType"] == "Plot" for s in p["config"]["paths"]]
    assert {"/report.lambda2_visibility", "/report.lambda2_network", "/report.solve_ms"} <= set(paths)
    for path in paths:
        assert path.split(".")[1].split("[")[0] in fields, path
