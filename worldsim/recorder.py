"""The run recorder: every bus message plus Foxglove viewer channels, in one MCAP file.

Layout of a swarmtrack log (see DESIGN §5):

- one channel per bus key, topic = the zenoh key itself (``swarm/{run}/agent/0/pose`` ...),
  message encoding ``json``, schema ``swarmtrack.<Type>`` (``swarmtrack.Wire`` for a key that
  carries no message), channel metadata ``{"key": key, "message_type": "AgentPose" | ... |
  "", "wire_encoding": "msgpack"}``. Each message is the bus message's twin
  (``worldsim.twins``): its fields in a form Foxglove decodes and plots, and ``wire``, the
  bytes exactly as received (base64), which ``worldsim.replay`` re-publishes on the same key;
- ``/scene``: JSON, the official schema ``foxglove.SceneUpdate`` (agents, targets, visibility
  and network edges, sensing band; in estimation runs also the estimates, their 2-sigma
  covariance ellipses or ellipsoids and the step's measurements); see ``worldsim.foxglove``;
- ``/agents``, ``/targets``: JSON, the official ``foxglove.PosesInFrame`` (frame ``world``);
- ``/report``: JSON, schema ``swarmtrack.Report`` (the report's twin fields and the agents'
  speeds), one per step;
- a metadata record ``swarmtrack``: scenario name and text, run, recorder format, the run's
  clock (``clock``: ``sim`` for sim and lockstep runs, whose times are ``start_ns`` +
  k * dt; ``wall`` for realtime runs) and ``start_ns``, package versions
  (``version.<package>``) and the caller's extra string pairs.

Zenoh keys never begin with ``/``, so the viewer topics cannot collide with bus keys.

Durability: chunks of ``chunk_size`` bytes (32 KiB, lz4 by default: a quarter of the size
for no more CPU, as less is written; "zstd" and "none" too), and ``flush()`` once per
step ends the open chunk and writes it to the file, so a SIGKILLed recorder loses at most
the step in progress (written data sits in the kernel's page cache, which outlives the
process); ``worldsim.logtools.recover`` rewrites such a file into a valid one. Against a
machine crash the file is also fsynced after each flush: ``fsync="background"`` (default)
does it on a helper thread so a step never waits for the disk, ``"step"`` inside
``flush()``, ``"off"`` never (until close).

Thread-safe: zenoh callbacks call ``record_raw`` from their own threads; one lock guards the
writer. Times are int nanoseconds (``log_time`` = ``publish_time`` = the caller's ``t_ns``).

The file is written by ``McapWriter``, the bytes of mcap's own ``Writer`` (the tests compare
them) at a quarter of its cost; docs/logs.md has the recording-cost benchmark.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import weakref
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from swarm import protocol
from worldsim import foxglove, twins
from worldsim.mcap_writer import COMPRESSIONS, McapWriter

log = logging.getLogger(__name__)

CHUNK_SIZE = 32 * 1024
RAW_ENCODING = twins.WIRE_ENCODING  # the bus messages' bytes (inside each twin's "wire")
TWIN_ENCODING = "json"  # how a raw channel stores them
SCENE_TOPIC = "/scene"
REPORT_TOPIC = "/report"
AGENTS_TOPIC = "/agents"
TARGETS_TOPIC = "/targets"
METADATA_NAME = "swarmtrack"
FORMAT_VERSION = "2"  # 1: raw channels were bare msgpack
VERSIONED_PACKAGES = ("swarmtrack", "eclipse-zenoh", "cvxpy", "clarabel", "numpy", "mcap",
                      "msgpack", "orjson")
_RESERVED = ("scenario_name", "scenario_text", "run", "format", "clock", "start_ns")
CLOCKS = ("sim", "wall")
FSYNC_MODES = ("background", "step", "off")


def package_versions() -> dict[str, str]:
    """``{"version.<package>": version}`` for the packages a run depends on."""
    versions = {}
    for name in VERSIONED_PACKAGES:
        try:
            versions[f"version.{name}"] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[f"version.{name}"] = "not installed"
    return versions


class _Syncer:
    """fsyncs a file descriptor on a helper thread whenever asked (requests coalesce)."""

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._wanted = threading.Event()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="recorder-fsync", daemon=True)
        self._thread.start()

    def request(self) -> None:
        self._wanted.set()

    def _run(self) -> None:
        while True:
            self._wanted.wait()
            self._wanted.clear()
            if self._closing:
                return
            try:
                os.fsync(self._fd)
            except OSError as exc:  # a full or vanished disk: say so, keep recording
                log.warning("fsync of the log failed: %s", exc)

    def close(self) -> None:
        self._closing = True
        self._wanted.set()
        self._thread.join()


class _Discard:
    """The file of a recorder without one (a live view only): writes go nowhere."""

    def write(self, data: bytes) -> int:
        return len(data)

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        raise OSError("a live-only recorder has no file")

    def close(self) -> None:
        pass


def _schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema, separators=(",", ":"), ensure_ascii=False).encode()


def _message_type(key: str) -> str:
    """The protocol message type carried on ``key`` ("" when the key is not ours)."""
    found = protocol.message_type_for_key(key)
    return "" if found is None else found.__name__


def _check_metadata(metadata: dict[str, str]) -> dict[str, str]:
    for key, value in metadata.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f"metadata: expected dict[str, str], got {key!r}: {value!r}")
        if key in _RESERVED or key.startswith("version."):
            raise ValueError(f"metadata: key {key!r} is reserved by the recorder")
    return dict(metadata)


_OPEN: weakref.WeakSet = weakref.WeakSet()  # recorders open in this process (close_all)


def close_all() -> None:
    """Close every open recorder of this process (a run ended by force: the logs stay valid)."""
    for rec in list(_OPEN):
        rec.close()


class Recorder:
    """Writes one run's MCAP log. Lifecycle: ``open()`` (or ``with``), record..., ``flush()``
    after each step, ``close()``. Records made before ``open()`` or after ``close()`` raise
    RuntimeError.
    """

    def __init__(self, path: str | os.PathLike | None, *, scenario_text: str, scenario_name: str,
                 run: str, metadata: dict[str, str] | None = None,
                 chunk_size: int = CHUNK_SIZE, fsync: str = "background",
                 compression: str = "lz4", marker_size: float | None = None,
                 clock: str = "wall", start_ns: int | None = None, live: Any = None) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock: expected one of {CLOCKS}, got {clock!r}")
        if fsync not in FSYNC_MODES:
            raise ValueError(f"fsync: expected one of {FSYNC_MODES}, got {fsync!r}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression: expected one of {tuple(COMPRESSIONS)}, "
                             f"got {compression!r}")
        self._compression = compression
        self.path = Path(path) if path is not None else None  # None: no file (a live view only)
        self._live = live  # a worldsim.live.LiveView (or anything with channel and message)
        self._topics: dict[int, str] = {}  # channel id -> topic, for the live view
        self._info = {"scenario_name": str(scenario_name), "scenario_text": str(scenario_text),
                      "run": str(run), "format": FORMAT_VERSION, "clock": clock}
        if start_ns is not None:
            self._info["start_ns"] = str(int(start_ns))
        self._extra = _check_metadata(metadata or {})
        self._chunk_size = int(chunk_size)
        self._fsync = fsync if path is not None else "off"
        self._syncer: _Syncer | None = None
        self._marker_size = marker_size
        self._lock = threading.Lock()
        self._file: BinaryIO | None = None
        self._writer: McapWriter | None = None
        self._channels: dict[str, int] = {}  # viewer topic -> channel id
        self._raw: dict[str, tuple[int, str]] = {}  # bus key -> channel id, message type
        self._twin_schemas: dict[str, int] = {}  # message type -> schema id
        self._sequence = 0
        self._finished = False
        self.messages = 0

    # -- lifecycle ---------------------------------------------------------------------
    def open(self) -> Recorder:
        """Create the file, write header, schemas, viewer channels and metadata; flush."""
        with self._lock:
            if self._writer is not None or self._finished:
                raise RuntimeError(f"{self.path}: a recorder opens once (already "
                                   f"{'open' if self._writer is not None else 'closed'})")
            self._file = open(self.path, "wb") if self.path is not None else _Discard()
            writer = McapWriter(self._file, self._chunk_size, self._compression)
            writer.start(profile="", library="swarmtrack worldsim.recorder")
            self._writer = writer
            _OPEN.add(self)
            self._register_viewer_channels(writer)
            if self._fsync == "background":
                self._syncer = _Syncer(self._file.fileno())
            writer.add_metadata(METADATA_NAME,
                                {**self._info, **package_versions(), **self._extra})
        self.flush()
        log.info("recording %s (run %s)", self.path, self._info["run"])
        return self

    def _register_viewer_channels(self, writer: McapWriter) -> None:
        poses = None
        for topic, name, schema in (
                (SCENE_TOPIC, foxglove.SCENE_SCHEMA_NAME, foxglove.scene_schema()),
                (REPORT_TOPIC, foxglove.REPORT_SCHEMA_NAME, foxglove.report_schema()),
                (AGENTS_TOPIC, foxglove.POSES_SCHEMA_NAME, foxglove.poses_schema()),
                (TARGETS_TOPIC, foxglove.POSES_SCHEMA_NAME, None)):
            if schema is not None:
                schema_id = writer.register_schema(name=name, encoding="jsonschema",
                                                   data=_schema_bytes(schema))
                poses = schema_id if name == foxglove.POSES_SCHEMA_NAME else poses
            else:
                schema_id = poses
            self._channels[topic] = self._register(writer, topic, schema_id, {}, name,
                                                   foxglove.poses_schema() if schema is None else schema)

    def __enter__(self) -> Recorder:
        return self if self._writer is not None else self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def flush(self) -> None:
        """End the open chunk and write it to the file; fsync as ``fsync`` says."""
        with self._lock:
            writer, stream = self._require_open()
            writer.flush()
            if self._syncer is not None:
                self._syncer.request()
            elif self._fsync == "step":
                os.fsync(stream.fileno())

    def close(self) -> None:
        """Write the summary and footer and close the file. Idempotent."""
        with self._lock:
            if self._writer is None or self._file is None:
                return
            self._writer.finish()
            self._file.flush()
            if self._syncer is not None:
                self._syncer.close()
                self._syncer = None
            if self._fsync != "off":
                os.fsync(self._file.fileno())
            self._file.close()
            self._writer = None
            self._file = None
            self._finished = True
            _OPEN.discard(self)
        log.info("closed %s: %d messages", self.path, self.messages)

    @property
    def closed(self) -> bool:
        return self._writer is None

    # -- records -----------------------------------------------------------------------
    def record_raw(self, key: str, data: bytes, t_ns: int) -> None:
        """One bus message as received: ``data`` (msgpack bytes) on zenoh key ``key``,
        recorded as its twin (worldsim.twins: the fields as JSON and the bytes)."""
        payload = data if type(data) is bytes else bytes(data)
        found = self._raw.get(key)
        kind = found[1] if found is not None else _message_type(key)
        json_data = twins.twin(kind, payload)  # outside the lock: the bus threads overlap
        with self._lock:
            writer, _ = self._require_open()
            found = self._raw.get(key)
            if found is None:
                if not isinstance(key, str) or not key or key.startswith("/"):
                    raise ValueError(f"key: expected a zenoh key like 'swarm/run/...', "
                                     f"got {key!r}")
                schema_id = self._twin_schemas.get(kind)
                if schema_id is None:
                    schema_id = writer.register_schema(
                        name=twins.schema_name(kind), encoding="jsonschema",
                        data=_schema_bytes(twins.schema(kind)))
                    self._twin_schemas[kind] = schema_id
                found = (self._register(writer, key, schema_id, {
                    "key": key, "message_type": kind, "wire_encoding": RAW_ENCODING},
                    twins.schema_name(kind), twins.schema(kind)), kind)
                self._raw[key] = found
            self._add(writer, found[0], json_data, t_ns)

    def record_viewer(self, step: int, t_ns: int, agent_positions: Any,
                      target_positions: Any, visibility_weights: Any = None,
                      network_weights: Any = None,
                      sensing_band: tuple[float, float] | None = None, *,
                      log_time_ns: int | None = None,
                      estimation: foxglove.EstimationScene | None = None) -> None:
        """One ``foxglove.SceneUpdate`` on ``/scene`` and the poses on ``/agents`` and
        ``/targets`` (``foxglove.PosesInFrame``): agents (n, d), targets (m, d) in metres,
        weights (n, m) and (n, n) in [0, 1] or None, band (r_lo, r_hi) or None. The MCAP log
        time is ``log_time_ns`` (default t_ns): pass the clock the raw messages are logged
        with, so that one timeline holds both; the entities and poses are stamped with it
        too (one clock per log). ``estimation``: an estimation run's estimates and
        measurements of the step (worldsim.viewer.ViewerModel.estimation); None for a run
        with known targets."""
        agents = _rows(agent_positions, "agent_positions")
        targets = _rows(target_positions, "target_positions",
                        dim=agents.shape[1] if len(agents) else None)
        if not len(agents):  # every agent lost: take the dimension from the targets
            agents = agents.reshape(0, targets.shape[1])
        if self._marker_size is None:
            self._marker_size = _auto_marker_size(agents, targets, sensing_band)
        stamp = t_ns if log_time_ns is None else log_time_ns
        self._record_json(SCENE_TOPIC, foxglove.scene_json(
            step, stamp, agents, targets, visibility_weights, network_weights, sensing_band,
            self._marker_size, estimation), stamp)
        self._record_json(AGENTS_TOPIC, foxglove.poses_json(stamp, agents), stamp)
        self._record_json(TARGETS_TOPIC, foxglove.poses_json(stamp, targets), stamp)

    def record_report_json(self, report_dict: dict[str, Any], t_ns: int,
                           speeds: Any = None) -> None:
        """A step report (``StepReport.to_dict()``) as JSON on ``/report``, logged at
        ``t_ns``, with the agents' ``speeds`` (m/s, in the report's agent order) if given;
        see ``foxglove.report_json`` for the changes of form."""
        if not isinstance(report_dict, dict):
            raise ValueError(f"report_dict: expected a dict, got {type(report_dict).__name__}")
        self._record_json(REPORT_TOPIC, foxglove.report_json(report_dict, speeds), t_ns)

    def _record_json(self, topic: str, payload: bytes, t_ns: int) -> None:
        with self._lock:
            writer, _ = self._require_open()
            self._add(writer, self._channels[topic], payload, t_ns)

    def _register(self, writer: McapWriter, topic: str, schema_id: int, metadata: dict,
                  schema_name: str, schema: dict) -> int:
        """A JSON channel in the file (and advertised on the live view, if any)."""
        channel = writer.register_channel(topic=topic, message_encoding=TWIN_ENCODING,
                                          schema_id=schema_id, metadata=metadata)
        self._topics[channel] = topic
        if self._live is not None:
            self._live.channel(topic, TWIN_ENCODING, schema_name, "jsonschema",
                               _schema_bytes(schema), metadata)
        return channel

    def _add(self, writer: McapWriter, channel: int, payload: bytes, t_ns: int) -> None:
        t = t_ns if type(t_ns) is int else int(t_ns)
        if t < 0:
            raise ValueError(f"t_ns: expected int nanoseconds >= 0, got {t_ns!r}")
        writer.add_message(channel, t, payload, self._sequence)
        if self._live is not None:
            self._live.message(self._topics[channel], t, payload)
        self._sequence = (self._sequence + 1) & 0xFFFFFFFF
        self.messages += 1

    def _require_open(self) -> tuple[McapWriter, BinaryIO]:
        if self._writer is None or self._file is None:
            raise RuntimeError(f"{self.path}: recorder is not open")
        return self._writer, self._file


def _rows(positions: Any, name: str, dim: int | None = None) -> np.ndarray:
    """An (k, d) float array with d in {2, 3} (and d == dim when given)."""
    arr = np.asarray(positions, dtype=float)
    if arr.size == 0:
        return arr.reshape(0, dim or 2)
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or (dim is not None and arr.shape[1] != dim):
        want = f"(k, {dim})" if dim else "(k, 2) or (k, 3)"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    return arr


def _auto_marker_size(agents: np.ndarray, targets: np.ndarray,
                      band: tuple[float, float] | None) -> float:
    """Marker edge (metres): 2 % of the first scene's extent, at most a quarter of r_hi."""
    points = np.vstack([agents, targets])
    extent = float(np.ptp(points, axis=0).max()) if len(points) > 1 else 0.0
    size = 0.02 * extent if extent > 0 else 0.05
    if band is not None and band[1] > 0:
        size = min(size, 0.25 * float(band[1])) if extent > 0 else 0.25 * float(band[1])
    return size
