"""swarm.protocol: round trips, rejections naming the field, keys, and a bad-bytes fuzz."""

from __future__ import annotations

import collections
import json
import math
import random
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm import protocol
from swarm.protocol import (MAX_MESSAGE_BYTES, MESSAGE_TYPES, PROTOCOL_VERSION, AgentPose,
                            Clock, Measurement, ProtocolError, StepReport, TargetEstimates, TargetStates,
                            TruthReport, Waypoint, decode)

POSE = AgentPose(agent_id=3, step=7, t_ns=1_700_000_000_123_456_789,
                 position=(0.1, -2.5e-17), waypoint_step=6, speed=0.35)
EXAMPLES = [
    POSE,
    AgentPose(0, 0, 0, (1.0, 2.0, 3.0), -1, 1e-3),
    Waypoint(agent_id=3, step=7, t_ns=5, position=(0.30000000000000004, 1e300), hold=True),
    Waypoint(0, 0, 0, (0.0, 0.0, -0.0)),
    TargetStates(step=2, t_ns=9, positions=((0.0, 1.0), (2.0, 3.0), (4.5, -6.0))),
    TargetStates(step=0, t_ns=0, positions=()),
    Clock(step=4, t_ns=400_000_000, dt_ns=100_000_000, mode="realtime", done=True),
    Clock(0, 0, 1, "lockstep"),
    StepReport(step=1, t_ns=2, status="optimal"),
    StepReport(
        step=5, t_ns=6, status="optimal_inaccurate", objective=-0.93,
        lambda2_visibility=0.91, lambda2_visibility_linear=0.9, lambda2_network=0.2,
        lambda2_network_linear=0.21, lambda2_targets=(0.5, 0.7), observers=(2, 3),
        min_distance=0.12, solve_ms=12.5, backtracks=1,
        guarantees=(("coverage", True), ("connectivity", False), ("separation", True)),
        agents=(0, 2, 5), lost=(1,), data_age_ms=3.25, dropped=(("AgentPose.position", 4),),
        waypoints=((0.0, 0.0, 1.0), (1.0, 1.0, 1.0), (2.0, 0.5, 0.25)),
        coordinator="standby-2", epoch=3, takeover_ms=61.5),
]


def _bits(values) -> list[bytes]:
    return [struct.pack("<d", v) for v in values]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_is_exact(msg):
    data = msg.encode()
    assert isinstance(data, bytes)
    assert decode(data) == msg
    assert decode(data, type(msg)) == msg
    raw = msgpack.unpackb(data)
    assert raw["v"] == PROTOCOL_VERSION and raw["type"] == type(msg).__name__


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_to_dict_is_plain_json_and_round_trips(msg):
    d = msg.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert protocol.from_dict(d) == msg


def test_floats_keep_their_bits():
    back = decode(EXAMPLES[2].encode())
    assert _bits(back.position) == _bits(EXAMPLES[2].position)


def test_construction_normalises_numbers_and_sequences():
    import numpy as np
    pose = AgentPose(np.int64(1), 2, 3, np.array([1, 2.5]), -1, 2)
    assert pose.position == (1.0, 2.5) and type(pose.position[0]) is float
    assert type(pose.agent_id) is int and type(pose.speed) is float
    assert decode(pose.encode()) == pose


def _fields(msg) -> dict:
    return {k: v for k, v in msgpack.unpackb(msg.encode()).items()}


def _error(payload: dict, expected=None) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        decode(msgpack.packb(payload, use_bin_type=True), expected)
    return info.value


@pytest.mark.parametrize("field, value", [
    ("position", [math.nan, 0.0]), ("position", [0.0, math.inf]), ("position", [-math.inf, 1.0]),
    ("position", [1.0]), ("position", [1.0, 2.0, 3.0, 4.0]), ("position", "1,2"),
    ("position", [True, 1.0]), ("position", [[1.0], 2.0]), ("speed", 0.0), ("speed", -1.0),
    ("speed", math.nan), ("agent_id", True), ("agent_id", -1), ("agent_id", 1.0),
    ("step", False), ("step", "3"), ("t_ns", None), ("waypoint_step", -2),
])
def test_bad_pose_field_is_named(field, value):
    payload = _fields(POSE)
    payload[field] = value
    err = _error(payload)
    assert err.message_type == "AgentPose"
    assert err.field.split("[")[0] == field
    assert f"AgentPose.{field}" in str(err)


@pytest.mark.parametrize("msg, field, value", [
    (EXAMPLES[4], "positions", [[0.0, 1.0], [2.0, 3.0, 4.0]]),
    (EXAMPLES[4], "positions", [[0.0, math.nan]]),
    (EXAMPLES[4], "positions", [0.0, 1.0]),
    (EXAMPLES[2], "hold", 1),
    (EXAMPLES[6], "dt_ns", 0),
    (EXAMPLES[6], "mode", "fast"),
    (EXAMPLES[6], "done", None),
    (EXAMPLES[9], "waypoints", [[0.0, 0.0, 1.0]]),
    (EXAMPLES[9], "agents", [0, 0, 5]),
    (EXAMPLES[9], "objective", math.inf),
    (EXAMPLES[9], "guarantees", [["coverage", 1]]),
    (EXAMPLES[9], "guarantees", [["coverage"]]),
    (EXAMPLES[9], "dropped", [["x", -1]]),
    (EXAMPLES[9], "status", ""),
    (EXAMPLES[9], "backtracks", True),
    (EXAMPLES[9], "min_distance", -0.5),
    (EXAMPLES[9], "coordinator", ""), (EXAMPLES[9], "coordinator", "a b"), (EXAMPLES[9], "coordinator", "x" * 65),
    (EXAMPLES[9], "coordinator", 7), (EXAMPLES[9], "epoch", 0), (EXAMPLES[9], "epoch", 1.0),
    (EXAMPLES[9], "epoch", True), (EXAMPLES[9], "takeover_ms", -1.0), (EXAMPLES[9], "takeover_ms", math.nan),
])
def test_bad_field_is_named(msg, field, value):
    payload = _fields(msg)
    payload[field] = value
    err = _error(payload)
    assert err.message_type == type(msg).__name__
    assert err.field.split("[")[0] == field


@pytest.mark.parametrize("version", [0, 2, True, 1.0, "1", None])
def test_wrong_version_is_rejected(version):
    payload = _fields(POSE)
    payload["v"] = version
    err = _error(payload)
    assert (err.message_type, err.field) == ("AgentPose", "v")


def test_missing_unknown_and_wrong_type_fields():
    payload = _fields(POSE)
    del payload["speed"]
    assert _error(payload).field == "speed"
    payload = {**_fields(POSE), "extra": 1}
    assert _error(payload).field == "extra"
    assert _error({**_fields(POSE), "type": "Bogus"}).field == "type"
    err = _error(_fields(POSE), expected=Waypoint)
    assert (err.message_type, err.field) == ("Waypoint", "type")


@pytest.mark.parametrize("data", [
    b"", b"\xc1", b"\x91" * 5000 + b"\xc0", POSE.encode() + b"\x00", POSE.encode()[:-1],
    msgpack.packb([1, 2, 3]), msgpack.packb({1: 2}), msgpack.packb({b"v": 1}),
    msgpack.packb(msgpack.ExtType(5, b"xyz")), b"\xd6\xff\x00\x00\x00\x01",
    msgpack.packb({"v": 1, "type": "AgentPose", "position": msgpack.ExtType(1, b"")}),
    b"\xa2\xff\xfe",
])
def test_malformed_bytes_raise_protocol_error(data):
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.field in {"payload", "type"}


def test_oversized_payload_rejected_before_unpacking():
    data = msgpack.packb({"v": 1, "type": "StepReport", "status": "x" * MAX_MESSAGE_BYTES})
    with pytest.raises(ProtocolError, match="payload"):
        decode(data)
    with pytest.raises(ProtocolError, match="payload"):
        StepReport(0, 0, "ok", lambda2_targets=(0.5,) * (MAX_MESSAGE_BYTES // 8)).encode()


def test_non_bytes_input_is_a_protocol_error():
    with pytest.raises(ProtocolError):
        decode("not bytes")  # type: ignore[arg-type]


def test_error_reason_drops_indices_and_pickles():
    import pickle
    err = _error({**_fields(POSE), "position": [0.0, math.nan]})
    assert err.reason == "AgentPose.position"
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) and again.reason == err.reason


# --------------------------------------------------------------------------- keys
def test_keys():
    assert protocol.pose_key("r1", 4) == "swarm/r1/agent/4/pose"
    assert protocol.waypoint_key("r1", 4) == "swarm/r1/agent/4/waypoint"
    assert protocol.targets_key("r1") == "swarm/r1/world/targets"
    assert protocol.clock_key("r1") == "swarm/r1/world/clock"
    assert protocol.report_key("r1") == "swarm/r1/coordinator/report"
    assert protocol.run_done_key("r1") == "swarm/r1/alive/worldsim/done"
    assert protocol.alive_key("r1", "agent", 4) == "swarm/r1/alive/agent/4"
    assert protocol.alive_key("r1", "coordinator", "main") == "swarm/r1/alive/coordinator/main"
    assert protocol.alive_prefix("r1", "agent") == "swarm/r1/alive/agent/*"
    assert protocol.all_poses_key("r1") == "swarm/r1/agent/*/pose"
    assert protocol.run_prefix_key("r-1_B") == "swarm/r-1_B/**"


@pytest.mark.parametrize("run", ["", "a/b", "a*", "a b", "ü", "**", None, 3])
def test_bad_run_names_rejected(run):
    with pytest.raises(ProtocolError):
        protocol.pose_key(run, 0)


@pytest.mark.parametrize("agent_id", [-1, True, 1.5, "a/b"])
def test_bad_ids_rejected(agent_id):
    with pytest.raises(ProtocolError):
        protocol.pose_key("r", agent_id)


def test_parse_agent_id_and_message_types():
    assert protocol.parse_agent_id("swarm/r/agent/12/pose") == 12
    assert protocol.parse_agent_id("swarm/r/agent/0/waypoint") == 0
    assert protocol.parse_agent_id("swarm/r/alive/agent/7") == 7
    for bad in ["swarm/r/agent/01/pose", "swarm/r/agent/x/pose", "swarm/r/world/clock",
                "swarm/r/agent/1/pose/x", "swarm/r/agent/-1/pose"]:
        with pytest.raises(ProtocolError):
            protocol.parse_agent_id(bad)
    cases = {protocol.pose_key("r", 1): AgentPose, protocol.waypoint_key("r", 2): Waypoint,
             protocol.targets_key("r"): TargetStates, protocol.clock_key("r"): Clock,
             protocol.report_key("r"): StepReport, protocol.alive_key("r", "agent", 1): None,
             "swarm/r/viewer/scene": None, "elsewhere": None}
    for key, cls in cases.items():
        assert protocol.message_type_for_key(key) is cls, key


# --------------------------------------------------------------------------- fuzz
# Hypothesis drives one example per (seed, noise); each example builds one payload for
# EVERY message type from a seeded generator (random bytes, a mutated valid encoding, the
# right keys with wrong values, or a valid message), so 10,000 examples make 10,000 payloads
# per type while keeping hypothesis's per-example overhead (~1-2 ms here) paid only once.
EDGE_FLOATS = [0.0, -0.0, 1.0, -1.5, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf]
EDGE_INTS = [0, 1, -1, 2, 2**31, 2**63 - 1, -(2**63), 2**64 - 1]


FINITE_EDGE_FLOATS = [x for x in EDGE_FLOATS if math.isfinite(x)]
SCALES = [10.0**k for k in range(-3, 7)]


def _float(rng: random.Random, finite: bool = True) -> float:
    if rng.random() < 0.3:
        pool = FINITE_EDGE_FLOATS if finite else EDGE_FLOATS
        return pool[int(rng.random() * len(pool))]
    return rng.gauss(0.0, SCALES[int(rng.random() * len(SCALES))])


def _junk(rng: random.Random, depth: int = 0):
    pick = rng.randrange(10 if depth < 3 else 7)
    if pick == 0:
        return None
    if pick == 1:
        return rng.random() < 0.5
    if pick == 2:
        return rng.choice(EDGE_INTS) if rng.random() < 0.5 else rng.randint(-1000, 1000)
    if pick == 3:
        return _float(rng, finite=False)
    if pick == 4:
        return "".join(chr(rng.randint(0, 0x2FF)) for _ in range(rng.randint(0, 6)))
    if pick == 5:
        return rng.randbytes(rng.randint(0, 6))
    if pick == 6:
        return [_float(rng, finite=False) for _ in range(rng.randint(0, 4))]
    if pick in (7, 8):
        return [_junk(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    return {str(_junk(rng, 3)): _junk(rng, depth + 1) for _ in range(rng.randint(0, 3))}


def _point(rng: random.Random, d: int) -> tuple[float, ...]:
    return tuple(_float(rng) for _ in range(d))


def _message(cls, rng: random.Random):
    """A random valid message of ``cls``."""
    ints = lambda lo=0: rng.choice([lo, lo + 1, 2**31, 2**63 - 1, rng.randint(lo, 10**6)])  # noqa: E731
    d = rng.choice([2, 3])
    if cls is AgentPose:
        return AgentPose(ints(), ints(), ints(), _point(rng, d), ints(-1), abs(_float(rng)) + 1e-9)
    if cls is Waypoint:
        return Waypoint(ints(), ints(), ints(), _point(rng, d), rng.random() < 0.5)
    if cls is TargetStates:
        return TargetStates(ints(), ints(), tuple(_point(rng, d) for _ in range(rng.randint(0, 5))))
    if cls is Clock:
        return Clock(ints(), ints(), ints(1), rng.choice(["lockstep", "realtime"]),
                     rng.random() < 0.5)
    n = rng.randint(0, 4)
    if cls is Measurement:
        model = rng.choice(["position", "range_bearing", "bearing"])
        size = d - 1 if model == "bearing" else d
        return Measurement(ints(), ints(), ints(), _point(rng, d), model, tuple(rng.sample(range(100), n)),
                           tuple(_point(rng, size) for _ in range(n)))
    if cls is TargetEstimates:
        return TargetEstimates(ints(), ints(), tuple(rng.random() < 0.5 for _ in range(n)),
                               tuple(_point(rng, d) for _ in range(n)), tuple(_point(rng, d) for _ in range(n)),
                               tuple(_point(rng, 4 * d * d) for _ in range(n)))
    if cls is TruthReport:
        opt0 = lambda: None if rng.random() < 0.3 else abs(_float(rng))  # noqa: E731
        return TruthReport(ints(), ints(), rng.random() < 0.5, tuple(ints() for _ in range(n)),
                           tuple(opt0() for _ in range(n)), tuple(opt0() for _ in range(n)),
                           tuple(opt0() for _ in range(n)))
    if cls is not StepReport:
        raise AssertionError(f"no generator for {cls.__name__}")
    opt = lambda: None if rng.random() < 0.3 else _float(rng)  # noqa: E731
    return StepReport(
        ints(), ints(), rng.choice(["optimal", "infeasible", "hold", "x" * 256]), opt(), opt(),
        opt(), opt(), opt(), tuple(_float(rng) for _ in range(n)), tuple(range(n)),
        None if rng.random() < 0.3 else abs(_float(rng)), abs(_float(rng)), rng.randint(0, 9),
        (("coverage", rng.random() < 0.5),), tuple(rng.sample(range(100), n)), (ints(),),
        opt(), (("AgentPose.position", ints()),), tuple(_point(rng, d) for _ in range(n)),
        rng.choice(["", "lambda2"]), rng.choice(["coordinator", "standby", "a-b_9" * 12]), ints(1),
        None if rng.random() < 0.5 else abs(_float(rng)))


def _mutated(cls, rng: random.Random) -> bytes:
    data = bytearray(_message(cls, rng).encode())
    for _ in range(rng.randint(1, 4)):
        op, at = rng.randrange(5), rng.randrange(len(data)) if data else 0
        if op == 0 and data:
            data[at] ^= 1 << rng.randrange(8)
        elif op == 1 and data:
            data[at] = rng.randrange(256)
        elif op == 2:
            data[at:at] = rng.randbytes(rng.randint(1, 3))
        elif op == 3 and data:
            del data[at]
        else:
            del data[at:]
    return bytes(data)


def _wrong_values(cls, rng: random.Random) -> bytes:
    payload = msgpack.unpackb(_message(cls, rng).encode())
    for key in list(payload):
        if rng.random() < (0.1 if key in ("v", "type") else 0.4):
            payload[key] = _junk(rng)
    if rng.random() < 0.1:
        payload[str(_junk(rng, 3))] = _junk(rng)
    if rng.random() < 0.1:
        del payload[rng.choice(list(payload))]
    return msgpack.packb(payload, use_bin_type=True)


def _payload(cls, rng: random.Random, noise: bytes) -> tuple[str, bytes]:
    kind = rng.choice(["bytes", "mutated", "mutated", "wrong", "wrong", "wrong", "valid"])
    if kind == "bytes":
        return kind, noise if rng.random() < 0.5 else rng.randbytes(rng.randint(0, 200))
    if kind == "mutated":
        return kind, _mutated(cls, rng)
    if kind == "wrong":
        return kind, _wrong_values(cls, rng)
    return kind, _message(cls, rng).encode()


FUZZ_COUNTS: collections.Counter = collections.Counter()


@settings(max_examples=10_000, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**64 - 1), noise=st.binary(max_size=120))
def _fuzz_all_types(seed: int, noise: bytes) -> None:
    rng = random.Random(seed)
    for cls in MESSAGE_TYPES.values():
        kind, data = _payload(cls, rng, noise)
        strict = rng.random() < 0.5
        try:
            msg = decode(data, cls if strict else None)
        except ProtocolError:
            FUZZ_COUNTS[cls.__name__, kind, "rejected"] += 1
            continue
        assert type(msg) in MESSAGE_TYPES.values()
        assert not strict or type(msg) is cls
        assert decode(msg.encode()) == msg  # whatever decodes is valid and re-encodes
        FUZZ_COUNTS[cls.__name__, kind, "decoded"] += 1


def test_fuzz_every_type_10000_payloads_only_protocol_errors():
    FUZZ_COUNTS.clear()
    _fuzz_all_types()
    for cls in MESSAGE_TYPES:
        per_type = sum(n for (name, _, _), n in FUZZ_COUNTS.items() if name == cls)
        assert per_type >= 10_000, (cls, per_type)
        for kind in ("mutated", "wrong"):  # the fuzz reaches both outcomes for each type
            assert FUZZ_COUNTS[cls, kind, "rejected"] > 0, (cls, kind)
        assert FUZZ_COUNTS[cls, "valid", "decoded"] > 0, cls


# Structured exploration with hypothesis's own strategies (fewer examples: slower to draw).
finite = st.floats(allow_nan=False, allow_infinity=False)
ids = st.integers(0, 2**31)
dims = st.sampled_from([2, 3])
position = dims.flatmap(lambda d: st.tuples(*[finite] * d))
rows = dims.flatmap(lambda d: st.lists(st.tuples(*[finite] * d), max_size=6).map(tuple))

VALID = {
    AgentPose: st.builds(AgentPose, ids, ids, ids, position, st.integers(-1, 2**31),
                         st.floats(min_value=1e-9, max_value=1e9)),
    Waypoint: st.builds(Waypoint, ids, ids, ids, position, st.booleans()),
    TargetStates: st.builds(TargetStates, ids, ids, rows),
    Clock: st.builds(Clock, ids, ids, st.integers(1, 2**40),
                     st.sampled_from(["lockstep", "realtime"]), st.booleans()),
    StepReport: st.builds(
        lambda step, status, objective, wps, ok, who, epoch, took: StepReport(
            step, step, status, objective, guarantees=(("coverage", ok),),
            agents=tuple(range(len(wps))), waypoints=wps, coordinator=who, epoch=epoch, takeover_ms=took),
        ids, st.text(min_size=1, max_size=12), st.none() | finite,
        st.lists(st.tuples(finite, finite), max_size=4).map(tuple), st.booleans(),
        st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True), st.integers(1, 2**40),
        st.none() | st.floats(min_value=0, max_value=1e9)),
    Measurement: st.builds(
        lambda i, pos, zs: Measurement(i, i, i, pos, "bearing", tuple(range(len(zs))),
                                       tuple(z[:len(pos) - 1] for z in zs)),
        ids, position, st.lists(st.tuples(finite, finite), max_size=4).map(tuple)),
    TargetEstimates: st.builds(
        lambda i, ps: TargetEstimates(i, i, tuple(True for _ in ps), ps, ps,
                                      tuple(tuple(float(v) for v in range(4 * len(p) ** 2)) for p in ps)),
        ids, rows),
    TruthReport: st.builds(
        lambda i, ok, es: TruthReport(i, i, ok, tuple(range(len(es))), es, es, es),
        ids, st.booleans(), st.lists(st.none() | st.floats(min_value=0, max_value=1e9), max_size=4).map(tuple)),
}
junk = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=8) | st.binary(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner,
                                                              max_size=3),
    max_leaves=10)


@pytest.mark.parametrize("cls", list(MESSAGE_TYPES.values()), ids=lambda c: c.__name__)
@settings(max_examples=60, deadline=None, database=None)
@given(data=st.data())
def test_structured_valid_round_trip_and_wrong_values(cls, data):
    msg = data.draw(VALID[cls])
    assert decode(msg.encode(), cls) == msg
    payload = msgpack.unpackb(msg.encode())
    key = data.draw(st.sampled_from(sorted(payload)))
    payload[key] = data.draw(junk)
    try:
        back = decode(msgpack.packb(payload, use_bin_type=True), cls)
    except ProtocolError as err:  # agents and waypoints are checked together
        together = [{"agents", "waypoints"}, {"target_ids", "values", "position", "model"},
                    {"tracked", "positions", "velocities", "covariances"}]
        paired = set().union(*(g for g in together if key in g))
        assert err.field.split("[")[0] in {key, "payload"} | paired
    else:
        assert decode(back.encode()) == back


def test_specs_match_dataclass_fields():
    import dataclasses
    for cls in MESSAGE_TYPES.values():
        assert list(cls.SPEC) == [f.name for f in dataclasses.fields(cls)], cls


def test_protocol_imports_no_zenoh_and_nothing_else_of_ours():  # but its field and array checks and their errors
    import subprocess
    import sys
    code = ("import sys, swarm.protocol; bad = [m for m in sys.modules if m == 'zenoh' or "
            "(m.split('.')[0] in ('swarm', 'coordinator', 'worldsim') and "
            "m not in ('swarm', 'swarm.protocol', 'swarm._fields', 'swarm.arrays', 'swarm.errors', "
            "'swarm.measurement', 'swarm.measurement_spec', 'swarm.visibility'))]; sys.exit(str(bad) if bad else 0)")
    from conftest import REPO, python_env
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=python_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_encode_waypoints_gives_the_bytes_of_one_by_one_encoding():
    rng = np.random.default_rng(5)
    for d in (2, 3):
        rows = rng.normal(size=(40, d)) * rng.choice([1e-9, 1.0, 1e6], size=(40, 1))
        ids = list(range(3, 43))
        fast = protocol.encode_waypoints(7, 123456789, ids, rows, hold=True)
        one = [Waypoint(agent_id=i, step=7, t_ns=123456789, position=tuple(float(v) for v in r),
                        hold=True).encode() for i, r in zip(ids, rows)]
        assert fast == one
    rows[5, 1] = np.nan
    with pytest.raises(ProtocolError, match="Waypoint.position"):
        protocol.encode_waypoints(0, 0, ids, rows)
    with pytest.raises(ProtocolError, match="Waypoint.position"):
        protocol.encode_waypoints(0, 0, ids[:-1], rows)
    with pytest.raises(ProtocolError, match="Waypoint.agent_id"):
        protocol.encode_waypoints(0, 0, [-1] * len(rows), np.zeros_like(rows))


def test_all_agents_key_is_the_wildcard_of_each_agent_key():
    assert protocol.all_agents_key("r1", "waypoint") == protocol.waypoint_key("r1", 3).replace("/3/", "/*/")
    assert protocol.all_poses_key("r1") == "swarm/r1/agent/*/pose"
    with pytest.raises(ProtocolError, match="key.kind"):
        protocol.all_agents_key("r1", "clock")
