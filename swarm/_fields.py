"""Field checks of the bus messages (swarm.protocol): each takes (message type, field,
value) and returns the normalised value or raises ProtocolError naming type and field.
Private to swarm.protocol, which re-exports ProtocolError. numpy's scalars and arrays are
accepted (the coordinator builds messages from arrays) without importing numpy
(swarm.errors.numpy_types): an agent process never loads it.
"""

from __future__ import annotations

import math
import re
import reprlib
from typing import Any, Callable, NoReturn

from swarm.errors import FieldError, numpy_types

_INT64 = (-(1 << 63), (1 << 63) - 1)
_MAX_STR = 256
_INDEX = re.compile(r"\[[0-9]+\]")
_REPR = reprlib.Repr()  # bounded, recursion-safe repr of offending values
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxtuple = 3, 60, 60, 6, 6


class ProtocolError(FieldError):
    """Bad bytes or a bad field: ``"{message_type}.{field}: {expected}, got {value!r}"``."""

    @property
    def message_type(self) -> str:
        return self.where

    @property
    def reason(self) -> str:
        """A short, countable reason such as ``"AgentPose.position"`` (indices dropped)."""
        return f"{self.message_type}.{_INDEX.sub('', self.field)}"

    def __str__(self) -> str:
        return f"{self.message_type}.{self.field}: {self.expected}, got {_REPR.repr(self.value)}"


# --------------------------------------------------------------------------- field checks
# A check takes (message type, field, value) and returns the normalised value or raises.
Check = Callable[[str, str, Any], Any]


def _fail(mt: str, field: str, expected: str, value: object) -> NoReturn:
    raise ProtocolError(mt, field, expected, value)


def _is_int(v: object) -> bool:
    if type(v) is int:  # the common case first: every pose and waypoint carries several
        return True
    return (isinstance(v, (int, *numpy_types("integer")))
            and not isinstance(v, (bool, *numpy_types("bool_"))))


def _int(lo: int = _INT64[0]) -> Check:
    def check(mt: str, field: str, v: Any) -> int:
        if not _is_int(v) or not lo <= int(v) <= _INT64[1]:
            _fail(mt, field, f"an int >= {lo}", v)
        return int(v)
    return check


def _real(mt: str, field: str, v: Any, lo: float | None = None, strict: bool = False) -> float:
    if type(v) is float and math.isfinite(v) and (lo is None or (v > lo if strict else v >= lo)):
        return v  # the common case, no conversions
    x = float(v) if isinstance(v, (float, *numpy_types("floating"))) else None
    if _is_int(v) and abs(int(v)) < 2**1023:  # ints are accepted as floats
        x = float(v)
    if x is None or not math.isfinite(x):
        _fail(mt, field, "a finite float", v)
    if lo is not None and (x <= lo if strict else x < lo):
        _fail(mt, field, f"a finite float {'>' if strict else '>='} {lo}", v)
    return x


def _float(lo: float | None = None, strict: bool = False, optional: bool = False) -> Check:
    def check(mt: str, field: str, v: Any) -> float | None:
        if v is None and optional:
            return None
        return _real(mt, field, v, lo, strict)
    return check


def _seq(mt: str, field: str, v: Any) -> tuple:
    if isinstance(v, numpy_types("ndarray")):
        v = v.tolist()
    if not isinstance(v, (tuple, list)):
        _fail(mt, field, "a sequence", v)
    return tuple(v)


def _floats(mt: str, field: str, v: Any, dims: tuple[int, ...] | None = None) -> tuple:
    items = _seq(mt, field, v)
    if dims is not None and len(items) not in dims:
        _fail(mt, field, f"{' or '.join(map(str, dims))} coordinates", v)
    if all(type(x) is float for x in items) and all(map(math.isfinite, items)):
        return items  # plain finite floats: nothing to convert (the per-item path names the bad one)
    return tuple(_real(mt, f"{field}[{i}]", x) for i, x in enumerate(items))


def _position(mt: str, field: str, v: Any) -> tuple[float, ...]:
    return _floats(mt, field, v, dims=(2, 3))


def _rows(mt: str, field: str, v: Any) -> tuple[tuple[float, ...], ...]:
    rows = tuple(_position(mt, f"{field}[{i}]", r) for i, r in enumerate(_seq(mt, field, v)))
    if len({len(r) for r in rows}) > 1:
        _fail(mt, field, "rows all of the same length (2 or 3)", v)
    return rows


def _vectors(*sizes: int) -> Check:
    """Rows of finite floats, every row of one length, that length in `sizes`."""
    def check(mt: str, field: str, v: Any) -> tuple[tuple[float, ...], ...]:
        rows = tuple(_floats(mt, f"{field}[{i}]", r, dims=sizes) for i, r in enumerate(_seq(mt, field, v)))
        if len({len(r) for r in rows}) > 1:
            _fail(mt, field, f"rows all of one length ({' or '.join(map(str, sizes))})", v)
        return rows
    return check


def _optional_floats(lo: float | None = None) -> Check:
    """A sequence of finite floats (>= lo) or None (nil: not defined, e.g. before a first fix)."""
    def check(mt: str, field: str, v: Any) -> tuple[float | None, ...]:
        return tuple(None if x is None else _real(mt, f"{field}[{i}]", x, lo)
                     for i, x in enumerate(_seq(mt, field, v)))
    return check


def _bools(mt: str, field: str, v: Any) -> tuple[bool, ...]:
    return tuple(_bool(mt, f"{field}[{i}]", x) for i, x in enumerate(_seq(mt, field, v)))


def _id_list(mt: str, field: str, v: Any) -> tuple[int, ...]:
    check = _int(0)
    return tuple(check(mt, f"{field}[{i}]", x) for i, x in enumerate(_seq(mt, field, v)))


def _str(mt: str, field: str, v: Any) -> str:
    if not isinstance(v, str) or not 0 < len(v) <= _MAX_STR:
        _fail(mt, field, f"a non-empty str of at most {_MAX_STR} characters", v)
    return v


def _choice(*choices: str) -> Check:
    def check(mt: str, field: str, v: Any) -> str:
        if not isinstance(v, str) or v not in choices:
            _fail(mt, field, f"one of {choices}", v)
        return v
    return check


def _bool(mt: str, field: str, v: Any) -> bool:
    if not isinstance(v, (bool, *numpy_types("bool_"))):
        _fail(mt, field, "a bool", v)
    return bool(v)


def _pairs(value_check: Check) -> Check:
    def check(mt: str, field: str, v: Any) -> tuple[tuple[str, Any], ...]:
        out = []
        for i, pair in enumerate(_seq(mt, field, v)):
            name = f"{field}[{i}]"
            pair = _seq(mt, name, pair)
            if len(pair) != 2:
                _fail(mt, name, "a (name, value) pair", pair)
            out.append((_str(mt, name, pair[0]), value_check(mt, name, pair[1])))
        return tuple(out)
    return check


_ID, _STEP, _T_NS = _int(0), _int(0), _int(0)
