"""The JSON form of a bus message in the log: what Foxglove decodes and plots, with the wire's
bytes inside (issue #16).

A raw channel (topic = the bus key) holds, per bus message, one JSON object: the message's
fields in a form Foxglove's JSON-schema parser takes (one type name per field, no arrays of
arrays, no nulls) and ``wire``, the msgpack bytes exactly as received, base64
(``contentEncoding: base64``, which Foxglove decodes to bytes). ``swarm replay`` publishes
``wire``; Foxglove plots the rest. Bytes that are not a message of the key's type (garbage on
the bus, a key that carries no message) are recorded as ``{"wire": ...}`` alone.

The changes of form, the same for every type (``SCHEMAS`` says it field by field):

- ``v`` and ``type`` are left out (the channel's schema, ``swarmtrack.<Type>``, names the type);
- ``t_ns`` becomes ``timestamp`` ``{"sec", "nsec"}`` (Foxglove's time: t_ns > 2^53 in a
  realtime run, which a JSON reader that uses doubles would round);
- an optional number that is None is left out;
- rows (positions, velocities, waypoints) become ``[{"x", "y"(, "z")}]``; other vectors
  (covariance rows, measurement values) ``[{"data": [...]}]``; a list of optional numbers
  (a TruthReport's errors) ``[{"value": v}]``, ``{}`` for a None;
- the (name, value) pairs: ``guarantees`` an object ``{"coverage": true, ...}``, ``dropped`` a
  list ``[{"reason", "count"}]`` plus ``dropped_total``.

Pure: msgpack, orjson, base64, the standard library. ``twin`` checks what it converts (JSON
kinds, finiteness: JSON has no NaN) but not the protocol's cross-field rules, so a message
that fits its schema gets a twin even if ``swarm.protocol.decode`` would refuse it.
"""

from __future__ import annotations

import base64
import math
from typing import Any, Callable

import msgpack
import orjson

WIRE = "wire"  # the field holding the wire's bytes (base64)
WIRE_ENCODING = "msgpack"  # what those bytes are (channel metadata "wire_encoding")
SCHEMA_PREFIX = "swarmtrack."
WIRE_SCHEMA_NAME = SCHEMA_PREFIX + "Wire"  # a key that carries no protocol message
GUARANTEES = ("coverage", "connectivity", "separation")  # coordinator.graph.Assessment
_NS = 1_000_000_000


class _Bad(Exception):
    """The value is not of the kind the field needs (no twin, wire only)."""


def _int(v: Any) -> int:
    if type(v) is not int:
        raise _Bad
    return v


def _num(v: Any) -> float:
    if type(v) is float:
        if v - v != 0.0:  # inf or NaN
            raise _Bad
        return v
    if type(v) is int:
        return v
    raise _Bad


def _bool(v: Any) -> bool:
    if type(v) is not bool:
        raise _Bad
    return v


def _str(v: Any) -> str:
    if type(v) is not str:
        raise _Bad
    return v


def _time(v: Any) -> dict[str, int]:
    if type(v) is not int or v < 0:
        raise _Bad
    sec, nsec = divmod(v, _NS)
    return {"sec": sec, "nsec": nsec}


def _nums(v: Any) -> list:
    if type(v) is not list:
        raise _Bad
    for x in v:
        if type(x) is not float and (type(x) is not int):
            raise _Bad
    if not math.isfinite(sum(v)):
        raise _Bad
    return v


def _ints(v: Any) -> list:
    if type(v) is not list or not all(type(x) is int for x in v):
        raise _Bad
    return v


def _bools(v: Any) -> list:
    if type(v) is not list or not all(type(x) is bool for x in v):
        raise _Bad
    return v


def _rows(v: Any) -> list:
    if type(v) is not list:
        raise _Bad
    out = []
    for row in v:
        _nums(row)
        if len(row) == 2:
            out.append({"x": row[0], "y": row[1]})
        elif len(row) == 3:
            out.append({"x": row[0], "y": row[1], "z": row[2]})
        else:
            raise _Bad
    return out


def _vectors(v: Any) -> list:
    if type(v) is not list:
        raise _Bad
    return [{"data": _nums(row)} for row in v]


def _optnums(v: Any) -> list:
    if type(v) is not list:
        raise _Bad
    return [{} if x is None else {"value": _num(x)} for x in v]


def _pairs(v: Any, check: Callable[[Any], Any]) -> list[tuple[str, Any]]:
    if type(v) is not list:
        raise _Bad
    out = []
    for pair in v:
        if type(pair) is not list or len(pair) != 2:
            raise _Bad
        out.append((_str(pair[0]), check(pair[1])))
    return out


def _guarantees(v: Any) -> dict[str, bool]:
    return dict(_pairs(v, _bool))


def _dropped(v: Any) -> list[dict[str, Any]]:
    return [{"reason": name, "count": count} for name, count in _pairs(v, _int)]


# kind -> (converter, JSON schema of the converted value)
_NUMBER = {"type": "number"}
_INTEGER = {"type": "integer"}
TIME_SCHEMA = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
    "required": ["sec", "nsec"]}
_ROW = {"type": "object", "title": "swarmtrack.Point", "properties": {
    "x": _NUMBER, "y": _NUMBER, "z": _NUMBER}, "required": ["x", "y"]}
_KINDS: dict[str, tuple[Callable[[Any], Any], dict]] = {
    "int": (_int, _INTEGER),
    "num": (_num, _NUMBER),
    "optnum": (_num, _NUMBER),  # None: left out
    "bool": (_bool, {"type": "boolean"}),
    "str": (_str, {"type": "string"}),
    "time": (_time, TIME_SCHEMA),
    "nums": (_nums, {"type": "array", "items": _NUMBER}),
    "ints": (_ints, {"type": "array", "items": _INTEGER}),
    "bools": (_bools, {"type": "array", "items": {"type": "boolean"}}),
    "rows": (_rows, {"type": "array", "items": _ROW}),
    "vectors": (_vectors, {"type": "array", "items": {
        "type": "object", "properties": {"data": {"type": "array", "items": _NUMBER}},
        "required": ["data"]}}),
    "optnums": (_optnums, {"type": "array", "items": {
        "type": "object", "properties": {"value": _NUMBER}}}),
    "guarantees": (_guarantees, {"type": "object", "properties": {
        name: {"type": "boolean"} for name in GUARANTEES}}),
    "dropped": (_dropped, {"type": "array", "items": {"type": "object", "properties": {
        "reason": {"type": "string"}, "count": _INTEGER}, "required": ["reason", "count"]}}),
}

# The fields of every protocol message (swarm.protocol), in wire order, with their kinds.
FIELDS: dict[str, tuple[tuple[str, str], ...]] = {
    "AgentPose": (("agent_id", "int"), ("step", "int"), ("t_ns", "time"), ("position", "nums"),
                  ("waypoint_step", "int"), ("speed", "num")),
    "Waypoint": (("agent_id", "int"), ("step", "int"), ("t_ns", "time"), ("position", "nums"),
                 ("hold", "bool")),
    "TargetStates": (("step", "int"), ("t_ns", "time"), ("positions", "rows")),
    "Clock": (("step", "int"), ("t_ns", "time"), ("dt_ns", "int"), ("mode", "str"),
              ("done", "bool")),
    "StepReport": (("step", "int"), ("t_ns", "time"), ("status", "str"),
                   ("objective", "optnum"), ("lambda2_visibility", "optnum"),
                   ("lambda2_visibility_linear", "optnum"), ("lambda2_network", "optnum"),
                   ("lambda2_network_linear", "optnum"), ("lambda2_targets", "nums"),
                   ("observers", "ints"), ("min_distance", "optnum"), ("solve_ms", "num"),
                   ("backtracks", "int"), ("guarantees", "guarantees"), ("agents", "ints"),
                   ("lost", "ints"), ("data_age_ms", "optnum"), ("dropped", "dropped"),
                   ("waypoints", "rows"), ("network_certificate", "str"), ("coordinator", "str"),
                   ("epoch", "int"), ("takeover_ms", "optnum")),
    "Measurement": (("agent_id", "int"), ("step", "int"), ("t_ns", "time"),
                    ("position", "nums"), ("model", "str"), ("target_ids", "ints"),
                    ("values", "vectors")),
    "TargetEstimates": (("step", "int"), ("t_ns", "time"), ("tracked", "bools"),
                        ("positions", "rows"), ("velocities", "rows"),
                        ("covariances", "vectors")),
    "TruthReport": (("step", "int"), ("t_ns", "time"), ("coverage", "bool"),
                    ("observers", "ints"), ("estimate_error", "optnums"),
                    ("trace_covariance", "optnums"), ("nees", "optnums")),
}
_RENAME = {"t_ns": "timestamp"}
_PLAN = {name: tuple((field, _RENAME.get(field, field), kind == "optnum", _KINDS[kind][0])
                     for field, kind in fields) for name, fields in FIELDS.items()}


def schema_name(message_type: str) -> str:
    """The channel schema of a message type's twins ("" or unknown: the wire only)."""
    return SCHEMA_PREFIX + message_type if message_type in FIELDS else WIRE_SCHEMA_NAME


def schema(message_type: str) -> dict:
    """The JSON schema of the twins of ``message_type`` ("" or unknown: ``{"wire"}`` only).
    Only ``wire`` is required (garbage has nothing else); ``twin`` writes every other field
    of a message except an optional number that is None."""
    props: dict[str, Any] = {}
    for field, kind in FIELDS.get(message_type, ()):
        props[_RENAME.get(field, field)] = _KINDS[kind][1]
        if field == "dropped":
            props["dropped_total"] = _INTEGER
    props[WIRE] = {"type": "string", "contentEncoding": "base64",
                   "description": f"the bus message's bytes as received ({WIRE_ENCODING})"}
    return {"title": schema_name(message_type), "type": "object", "properties": props,
            "required": [WIRE]}


def strict_schema(message_type: str) -> dict:
    """``schema`` with every field of a decoded twin required (what ``swarm log check``
    holds a twin with more than ``wire`` to)."""
    out = schema(message_type)
    out["required"] = [_RENAME.get(f, f) for f, kind in FIELDS.get(message_type, ())
                       if kind != "optnum"] + (["dropped_total"] if message_type == "StepReport"
                                               else []) + [WIRE]
    return out


def fields(message_type: str, value: Any) -> dict[str, Any] | None:
    """The twin's fields (without ``wire``) of a decoded msgpack map, or None when it is not
    a ``message_type`` message of the right kinds."""
    plan = _PLAN.get(message_type)
    if plan is None or type(value) is not dict or value.get("type") != message_type:
        return None
    if len(value) != len(plan) + 2:
        return None
    out: dict[str, Any] = {}
    try:
        for field, name, optional, convert in plan:
            v = value[field]
            if v is None and optional:
                continue
            out[name] = convert(v)
    except (_Bad, KeyError, TypeError):
        return None
    if "dropped" in out:
        out["dropped_total"] = sum(d["count"] for d in out["dropped"])
    return out


def twin(message_type: str, data: bytes) -> bytes:
    """The JSON a raw channel records for bus bytes ``data`` on a key carrying
    ``message_type`` ("" for none): the twin's fields and ``wire``."""
    try:
        value = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - garbage on the bus is recorded as its bytes
        value = None
    out = fields(message_type, value) if value is not None else None
    if out is None:
        out = {}
    out[WIRE] = base64.b64encode(data).decode("ascii")
    return orjson.dumps(out)


def wire(json_data: bytes) -> bytes:
    """The bus bytes inside a raw channel's JSON message (ValueError if it has none)."""
    try:
        value = orjson.loads(json_data)
        return base64.b64decode(value[WIRE], validate=True)
    except (orjson.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"no {WIRE!r} bytes in the message: {exc}") from None


def report_fields(report: dict[str, Any]) -> dict[str, Any]:
    """A ``StepReport.to_dict()`` as the twin's fields (the ``/report`` channel), numpy
    values as plain numbers; raises ValueError if a field is not of its kind."""
    value = orjson.loads(orjson.dumps(report, option=orjson.OPT_SERIALIZE_NUMPY))
    out = fields("StepReport", value)
    if out is None:
        raise ValueError("report: expected the fields of a StepReport (finite numbers)")
    return out
