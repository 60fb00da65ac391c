"""Messages on the bus: frozen dataclasses, a validating msgpack codec, key expressions.

Every message is a msgpack map ``{"v": PROTOCOL_VERSION, "type": "<ClassName>", <fields>}``.
Times are int nanoseconds, positions tuples of floats (rows are agents or targets).
Constructing a message validates it (so nothing invalid is ever published) and ``decode``
validates whatever bytes arrive: any problem raises ``ProtocolError`` naming the message
type and the field, never another exception.

Imports only the standard library, msgpack, its field checks (swarm._fields, whose error
base is swarm.errors.FieldError), the sensor models' names (swarm.measurement_spec) and, in
``encode_waypoints`` only, the array check (swarm.arrays), pure leaves all; no zenoh, and no
numpy until the coordinator's fan-out needs it: an agent process imports this module and
never loads numpy (issue #17).
"""

from __future__ import annotations

import dataclasses
import re
from functools import partial
from typing import Any, ClassVar, NoReturn, Sequence

import msgpack
from swarm._fields import (  # noqa: F401 - ProtocolError is part of this module's API
    _ID, _STEP, _T_NS, Check, ProtocolError, _bool, _bools, _choice, _fail, _float, _floats, _id_list,
    _int, _is_int, _optional_floats, _pairs, _position, _rows, _str, _vectors,
)
from swarm.measurement_spec import MODELS as MEASUREMENT_MODELS, measurement_size

PROTOCOL_VERSION = 1
RUN_MODES = ("lockstep", "realtime")  # how a run keeps time (DESIGN §2); the one list of them
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB: larger payloads are rejected before unpacking


# --------------------------------------------------------------------------- messages
class _Message:
    """Shared codec behaviour; subclasses are frozen dataclasses with a ``SPEC``."""

    SPEC: ClassVar[dict[str, Check]]

    def __post_init__(self) -> None:
        name = type(self).__name__
        for field, check in self.SPEC.items():
            object.__setattr__(self, field, check(name, field, getattr(self, field)))
        self._check_whole(name)

    def _check_whole(self, name: str) -> None:
        """Cross-field checks; none by default."""

    def _fields(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in self.SPEC}

    def encode(self) -> bytes:
        """The msgpack bytes of this message (raises ProtocolError if over the size limit)."""
        data = msgpack.packb(
            {"v": PROTOCOL_VERSION, "type": type(self).__name__, **self._fields()},
            use_bin_type=True,
        )
        if len(data) > MAX_MESSAGE_BYTES:
            _fail(type(self).__name__, "payload", f"at most {MAX_MESSAGE_BYTES} bytes", len(data))
        return data

    def to_dict(self) -> dict[str, Any]:
        """A plain dict of JSON types (lists, not tuples), with ``v`` and ``type``."""
        return {"v": PROTOCOL_VERSION, "type": type(self).__name__,
                **{k: _jsonable(v) for k, v in self._fields().items()}}


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    return value


@dataclasses.dataclass(frozen=True)
class AgentPose(_Message):
    """An agent's position at the start of step ``step`` (lockstep) or now (realtime)."""

    agent_id: int
    step: int
    t_ns: int
    position: tuple[float, ...]
    waypoint_step: int  # step of the last waypoint applied, -1 for none
    speed: float  # m/s, > 0

    SPEC: ClassVar[dict[str, Check]] = {
        "agent_id": _ID, "step": _STEP, "t_ns": _T_NS, "position": _position,
        "waypoint_step": _int(-1), "speed": _float(0.0, strict=True),
    }


@dataclasses.dataclass(frozen=True)
class Waypoint(_Message):
    """The position agent ``agent_id`` must reach by the end of step ``step``."""

    agent_id: int
    step: int
    t_ns: int
    position: tuple[float, ...]
    hold: bool = False  # the planner fell back to holding this agent

    SPEC: ClassVar[dict[str, Check]] = {
        "agent_id": _ID, "step": _STEP, "t_ns": _T_NS, "position": _position, "hold": _bool,
    }


@dataclasses.dataclass(frozen=True)
class TargetStates(_Message):
    """Target positions at the start of step ``step``; rows are targets."""

    step: int
    t_ns: int
    positions: tuple[tuple[float, ...], ...]

    SPEC: ClassVar[dict[str, Check]] = {"step": _STEP, "t_ns": _T_NS, "positions": _rows}


@dataclasses.dataclass(frozen=True)
class Clock(_Message):
    """World time: step ``step`` starts at ``t_ns``; ``done`` ends the run."""

    step: int
    t_ns: int
    dt_ns: int
    mode: str  # "lockstep" | "realtime"
    done: bool = False

    SPEC: ClassVar[dict[str, Check]] = {
        "step": _STEP, "t_ns": _T_NS, "dt_ns": _int(1),
        "mode": _choice(*RUN_MODES), "done": _bool,
    }


NETWORK_CERTIFICATES = ("", "lambda2", "spanning_tree", "two_edge_connected", "components")
COORDINATOR_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def _name_field(mt: str, field: str, v: Any) -> str:
    """A coordinator's name: 1-64 characters of [A-Za-z0-9_-] (it goes into key names)."""
    if not isinstance(v, str) or not COORDINATOR_NAME.fullmatch(v):
        _fail(mt, field, "a name of 1-64 characters [A-Za-z0-9_-]", v)
    return v


@dataclasses.dataclass(frozen=True)
class StepReport(_Message):
    """What the coordinator planned for step ``step`` and what it measured."""

    step: int
    t_ns: int
    status: str
    objective: float | None = None
    lambda2_visibility: float | None = None
    lambda2_visibility_linear: float | None = None
    lambda2_network: float | None = None
    lambda2_network_linear: float | None = None
    lambda2_targets: tuple[float, ...] = ()
    observers: tuple[int, ...] = ()  # observers per target
    min_distance: float | None = None  # m
    solve_ms: float = 0.0
    backtracks: int = 0
    guarantees: tuple[tuple[str, bool], ...] = ()  # e.g. (("coverage", True), ...)
    agents: tuple[int, ...] = ()  # ids planned for
    lost: tuple[int, ...] = ()
    data_age_ms: float | None = None
    dropped: tuple[tuple[str, int], ...] = ()  # bad messages dropped, by reason
    waypoints: tuple[tuple[float, ...], ...] = ()  # one row per planned agent
    # what showed connectivity at the planned positions: "lambda2" (the network LMI's
    # eigenvalue), "spanning_tree" (the kept tree's links within range), "two_edge_connected"
    # (network.edge_connectivity = 2: the kept links, 2-edge-connected, within range),
    # "components" (the links' components); "" without a network
    network_certificate: str = ""
    # who planned the step (coordinator.leader): the planning coordinator's name (its
    # ``--name``), its leader epoch (1 for the first leader of a run, +1 at every takeover),
    # and on the first step a new leader publishes after taking over, the time from the old
    # leader's loss (as this coordinator saw its leader token vanish) to this step's waypoints
    coordinator: str = "coordinator"
    epoch: int = 1
    takeover_ms: float | None = None

    SPEC: ClassVar[dict[str, Check]] = {
        "step": _STEP, "t_ns": _T_NS, "status": _str,
        "objective": _float(optional=True),
        "lambda2_visibility": _float(optional=True),
        "lambda2_visibility_linear": _float(optional=True),
        "lambda2_network": _float(optional=True),
        "lambda2_network_linear": _float(optional=True),
        "lambda2_targets": _floats, "observers": _id_list,
        "min_distance": _float(0.0, optional=True), "solve_ms": _float(0.0),
        "backtracks": _int(0), "guarantees": _pairs(_bool), "agents": _id_list,
        "lost": _id_list, "data_age_ms": _float(optional=True),
        "dropped": _pairs(_int(0)), "waypoints": _rows,
        "network_certificate": _choice(*NETWORK_CERTIFICATES),
        "coordinator": _name_field, "epoch": _int(1), "takeover_ms": _float(0.0, optional=True),
    }

    def _check_whole(self, name: str) -> None:
        if len(set(self.agents)) != len(self.agents):
            _fail(name, "agents", "distinct agent ids", self.agents)
        if len(self.waypoints) != len(self.agents):
            _fail(name, "waypoints", f"{len(self.agents)} rows (one per agent)",
                  f"{len(self.waypoints)} rows")


@dataclasses.dataclass(frozen=True)
class Measurement(_Message):
    """What agent ``agent_id``'s sensor measured at step ``step`` from ``position`` (the pose it
    measured from): one row of ``values`` per target in ``target_ids`` (swarm.measurement: the
    model's z, angles in radians). An empty measurement says "I looked and saw nothing"."""

    agent_id: int
    step: int
    t_ns: int
    position: tuple[float, ...]
    model: str
    target_ids: tuple[int, ...]
    values: tuple[tuple[float, ...], ...]

    SPEC: ClassVar[dict[str, Check]] = {
        "agent_id": _ID, "step": _STEP, "t_ns": _T_NS, "position": _position,
        "model": _choice(*MEASUREMENT_MODELS), "target_ids": _id_list, "values": _vectors(1, 2, 3),
    }

    def _check_whole(self, name: str) -> None:
        if len(self.values) != len(self.target_ids):
            _fail(name, "values", f"{len(self.target_ids)} rows (one per target id)", f"{len(self.values)} rows")
        if len(set(self.target_ids)) != len(self.target_ids):
            _fail(name, "target_ids", "distinct target ids", self.target_ids)
        size = measurement_size(self.model, len(self.position))
        if self.values and len(self.values[0]) != size:
            _fail(name, "values", f"rows of {size} (a {self.model} measurement in R^{len(self.position)})",
                  f"rows of {len(self.values[0])}")


@dataclasses.dataclass(frozen=True)
class TargetEstimates(_Message):
    """The coordinator's filter after step ``step``'s measurements, one row per target (in the
    scenario's target order): ``tracked`` (False before the first fix: the row is zeros), the
    estimated position and velocity, and the state covariance ([position, velocity], 2d x 2d,
    row-major)."""

    step: int
    t_ns: int
    tracked: tuple[bool, ...]
    positions: tuple[tuple[float, ...], ...]
    velocities: tuple[tuple[float, ...], ...]
    covariances: tuple[tuple[float, ...], ...]

    SPEC: ClassVar[dict[str, Check]] = {
        "step": _STEP, "t_ns": _T_NS, "tracked": _bools, "positions": _rows, "velocities": _rows,
        "covariances": _vectors(16, 36),
    }

    def _check_whole(self, name: str) -> None:
        m = len(self.tracked)
        for f in ("positions", "velocities", "covariances"):
            if len(getattr(self, f)) != m:
                _fail(name, f, f"{m} rows (one per target)", f"{len(getattr(self, f))} rows")
        if m and len(self.covariances[0]) != (2 * len(self.positions[0])) ** 2:
            _fail(name, "covariances", f"rows of {(2 * len(self.positions[0])) ** 2}", len(self.covariances[0]))


@dataclasses.dataclass(frozen=True)
class TruthReport(_Message):
    """What the world-sim measured of step ``step`` on the truth (estimation runs): coverage
    with the coordinator's planned positions (the report's waypoints) and the true targets,
    k included; the observers per target; per target, the distance between the coordinator's
    estimate and the truth, the trace of its position covariance and the position NEES (None
    before the first fix)."""

    step: int
    t_ns: int
    coverage: bool
    observers: tuple[int, ...]
    estimate_error: tuple[float | None, ...]
    trace_covariance: tuple[float | None, ...]
    nees: tuple[float | None, ...]

    SPEC: ClassVar[dict[str, Check]] = {
        "step": _STEP, "t_ns": _T_NS, "coverage": _bool, "observers": _id_list,
        "estimate_error": _optional_floats(0.0), "trace_covariance": _optional_floats(0.0),
        "nees": _optional_floats(0.0),
    }


MESSAGE_TYPES: dict[str, type[_Message]] = {
    cls.__name__: cls for cls in (AgentPose, Waypoint, TargetStates, Clock, StepReport, Measurement,
                                  TargetEstimates, TruthReport)
}
Message = AgentPose | Waypoint | TargetStates | Clock | StepReport | Measurement | TargetEstimates | TruthReport


# --------------------------------------------------------------------------- decoding
def _no_ext(code: int, data: bytes) -> NoReturn:
    raise ValueError(f"msgpack ext type {code} is not allowed")


def decode(data: bytes, expected: type | None = None) -> Message:
    """Validate and decode msgpack bytes; raise ProtocolError for anything wrong.

    With ``expected`` set, a valid message of another type is an error too.
    """
    name = expected.__name__ if expected is not None else "message"
    if not isinstance(data, (bytes, bytearray, memoryview)):
        _fail(name, "payload", "bytes", type(data).__name__)
    if len(data) > MAX_MESSAGE_BYTES:
        _fail(name, "payload", f"at most {MAX_MESSAGE_BYTES} bytes", f"{len(data)} bytes")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=False,
                              ext_hook=_no_ext)
    except Exception as exc:  # noqa: BLE001 - the codec boundary: every unpack failure
        raise ProtocolError(name, "payload", "valid msgpack", f"{type(exc).__name__}: {exc}") \
            from None
    return from_dict(obj, expected)


def from_dict(obj: Any, expected: type | None = None) -> Message:
    """Build a message from a decoded map (as from msgpack or ``to_dict``), validated."""
    name = expected.__name__ if expected is not None else "message"
    if not isinstance(obj, dict):
        _fail(name, "payload", "a map", type(obj).__name__)
    if not all(isinstance(k, str) for k in obj):
        _fail(name, "payload", "str keys only", [k for k in obj if not isinstance(k, str)][:3])
    kind = obj.get("type")
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None or (expected is not None and cls is not expected):
        allowed = repr(name) if expected is not None else f"one of {tuple(MESSAGE_TYPES)}"
        _fail(name, "type", allowed, kind)
    version = obj.get("v")
    if not _is_int(version) or version != PROTOCOL_VERSION:
        _fail(cls.__name__, "v", f"protocol version {PROTOCOL_VERSION}", version)
    fields = {k: v for k, v in obj.items() if k not in ("v", "type")}
    for key in fields:
        if key not in cls.SPEC:
            _fail(cls.__name__, key, "no such field", fields[key])
    for key in cls.SPEC:
        if key not in fields:
            _fail(cls.__name__, key, "a value", "missing")
    return cls(**fields)


def encode_waypoints(step: int, t_ns: int, agent_ids: Sequence[int], positions: Any,
                     hold: bool = False) -> list[bytes]:
    """The bytes of ``Waypoint(i, step, t_ns, row, hold).encode()`` for every agent id and row
    of ``positions`` (n, d), with the checks done once for the whole array (the
    coordinator's fan-out, every step). Raises ProtocolError like the one-by-one path."""
    name = "Waypoint"
    step, t_ns, hold = _STEP(name, "step", step), _T_NS(name, "t_ns", t_ns), _bool(name, "hold", hold)
    ids = _id_list(name, "agent_id", agent_ids)
    from swarm.arrays import as_points  # numpy: the coordinator's side only (an agent never loads it)

    rows = as_points(positions, "position", rows=len(ids), error=partial(ProtocolError, name))
    head = {"v": PROTOCOL_VERSION, "type": name}
    return [msgpack.packb({**head, "agent_id": i, "step": step, "t_ns": t_ns,
                           "position": tuple(row), "hold": hold}, use_bin_type=True)
            for i, row in zip(ids, rows.tolist())]


# --------------------------------------------------------------------------- keys
_NAME = re.compile(r"[A-Za-z0-9_-]+")
_KEY = re.compile(r"swarm/[A-Za-z0-9_-]+/(?:agent/(0|[1-9][0-9]{0,17})/(pose|waypoint|measurement)"
                  r"|alive/agent/(0|[1-9][0-9]{0,17})|(world/targets|world/clock|world/truth"
                  r"|coordinator/report|coordinator/estimates))")
_KEY_TYPES: dict[str, type[_Message]] = {
    "pose": AgentPose, "waypoint": Waypoint, "measurement": Measurement, "world/targets": TargetStates,
    "world/clock": Clock, "world/truth": TruthReport, "coordinator/report": StepReport,
    "coordinator/estimates": TargetEstimates,
}


def _name(kind: str, value: object) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        _fail("key", kind, "a name of [A-Za-z0-9_-]+", value)
    return value


def _member(member_id: object) -> str:
    if isinstance(member_id, str):
        return _name("id", member_id)
    return str(_ID("key", "id", member_id))


def run_prefix(run: str) -> str:
    """``swarm/{run}``, after checking that ``run`` matches ``[A-Za-z0-9_-]+``."""
    return f"swarm/{_name('run', run)}"


def pose_key(run: str, agent_id: int) -> str:
    return f"{run_prefix(run)}/agent/{_member(agent_id)}/pose"


def waypoint_key(run: str, agent_id: int) -> str:
    return f"{run_prefix(run)}/agent/{_member(agent_id)}/waypoint"


def measurement_key(run: str, agent_id: int) -> str:
    """Agent ``agent_id``'s sensor: its Measurement of each step (estimation runs)."""
    return f"{run_prefix(run)}/agent/{_member(agent_id)}/measurement"


def all_agents_key(run: str, kind: str) -> str:
    """``swarm/{run}/agent/*/{kind}``: every agent's pose, waypoint or measurement (a
    subscriber's wildcard)."""
    if kind not in ("pose", "waypoint", "measurement"):
        _fail("key", "kind", "'pose', 'waypoint' or 'measurement'", kind)
    return f"{run_prefix(run)}/agent/*/{kind}"


def all_poses_key(run: str) -> str:
    return all_agents_key(run, "pose")


def targets_key(run: str) -> str:
    return f"{run_prefix(run)}/world/targets"


def clock_key(run: str) -> str:
    return f"{run_prefix(run)}/world/clock"


def report_key(run: str) -> str:
    return f"{run_prefix(run)}/coordinator/report"


def estimates_key(run: str) -> str:
    """The coordinator's TargetEstimates of each step (estimation runs)."""
    return f"{run_prefix(run)}/coordinator/estimates"


def truth_key(run: str) -> str:
    """The world-sim's TruthReport of each step (estimation runs)."""
    return f"{run_prefix(run)}/world/truth"


def run_prefix_key(run: str) -> str:
    return f"{run_prefix(run)}/**"


def alive_key(run: str, role: str, member_id: int | str) -> str:
    return f"{run_prefix(run)}/alive/{_name('role', role)}/{_member(member_id)}"


def run_done_key(run: str) -> str:
    """The run-ended marker: a liveliness token the world-sim declares once the last step is
    done, ``swarm/{run}/alive/worldsim/done`` (under its own liveliness names, so the ACL
    needs no new rule). Agents watch it instead of decoding the clock every step."""
    return alive_key(run, "worldsim", "done")


_START = "start-"
_EPOCH = "epoch-"


def run_epoch_key(run: str, epoch: int) -> str:
    """The world-sim's mark of the highest leader epoch it has taken reports from,
    ``swarm/{run}/alive/worldsim/epoch-{epoch}`` (a liveliness token): a coordinator that
    starts later (a restart after the leader and its standbys are gone) claims the epoch
    above it, so the world-sim's epoch fence takes its reports."""
    return alive_key(run, "worldsim", f"{_EPOCH}{_int(1)('key', 'epoch', epoch)}")


def parse_run_epoch(key: str) -> int | None:
    """The epoch of a world-sim epoch mark key, None for any other key."""
    last = str(key).rsplit("/", 1)[-1]
    digits = last[len(_EPOCH):]
    if not last.startswith(_EPOCH) or not digits.isascii() or not digits.isdigit():
        return None
    return int(digits)


def run_start_key(run: str, start_ns: int) -> str:
    """The run-started marker, ``swarm/{run}/alive/worldsim/start-{start_ns}``: a liveliness
    token the world-sim declares for the whole run. Lockstep time is start_ns + k * dt_ns; an
    agent takes start_ns from it (watched with history, no message per step)."""
    return alive_key(run, "worldsim", f"{_START}{_T_NS('key', 'start_ns', start_ns)}")


def parse_run_start(key: str) -> int | None:
    """start_ns of a run-started marker key, None for any other key."""
    last = str(key).rsplit("/", 1)[-1]
    digits = last[len(_START):]
    if not last.startswith(_START) or not digits.isascii() or not digits.isdigit():
        return None
    return int(digits)


def alive_prefix(run: str, role: str) -> str:
    """Every liveliness token of ``role``: ``swarm/{run}/alive/{role}/*``."""
    return f"{run_prefix(run)}/alive/{_name('role', role)}/*"


def claim_key(run: str, role: str, member_id: int | str, stamp: str) -> str:
    """An id-claim token (membership.claim_id): ``swarm/{run}/claim/{role}/{id}/{stamp}``."""
    role, stamp = _name("role", role), _name("stamp", stamp)
    return f"{run_prefix(run)}/claim/{role}/{_member(member_id)}/{stamp}"


def claim_prefix(run: str, role: str) -> str:
    return f"{run_prefix(run)}/claim/{_name('role', role)}/*/*"


def parse_agent_id(key: str) -> int:
    """The id in ``swarm/{run}/agent/{id}/pose|waypoint`` or ``swarm/{run}/alive/agent/{id}``."""
    match = _KEY.fullmatch(str(key))
    if match is None or match.group(4):
        _fail("key", "agent_id", "swarm/{run}/agent/{id}/... or .../alive/agent/{id}", key)
    return int(match.group(1) or match.group(3))


def message_type_for_key(key: str) -> type[_Message] | None:
    """The message class a bus key carries, or None for keys that carry no message."""
    match = _KEY.fullmatch(str(key))
    return None if match is None else _KEY_TYPES.get(match.group(2) or match.group(4) or "")
