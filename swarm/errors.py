"""Errors of the swarm package's pure leaves, and the field checks that raise them.

ScenarioError is the one error a scenario file can raise (a FieldError, as the bus's
ProtocolError is). Its message is a single line,
``"{file}: {field}: {expected}, got {value!r}"``, so the CLI can print it as is (exit
status 2, no traceback) and a user can find the field to fix.

The check_* functions and Fields (a TOML table being read) are the vocabulary
swarm/scenario.py validates with: each takes the file, the dotted field and the value,
returns the value normalised, or raises ScenarioError saying what was expected.
Pure leaf: the standard library only. numpy's scalars pass the checks as numbers (see
``numpy_types``), without this module importing numpy: an agent process never loads it.
"""

from __future__ import annotations

import math
import re
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import tomllib

_MAX_VALUE_REPR = 160  # characters of the offending value shown; long lists are cut

# The sane range of a scenario's coordinates, lengths, speeds and times (issue #18). Outside
# it the planner's squared distances and Gaussian weights overflow or underflow (a target at
# 1e300 ran into numpy overflow and ended in a NaN in the step report): the file is refused
# instead, naming the field. Coordinates and velocities within +-COORD_MAX; lengths, speeds
# and times in [SCALE_MIN, SCALE_MAX].
COORD_MAX = 1e6
SCALE_MIN, SCALE_MAX = 1e-6, 1e6
COORD_RANGE = f"a number in [-{COORD_MAX:g}, {COORD_MAX:g}] (coordinates are bounded to keep distances finite)"
SCALE_RANGE = f"a number in [{SCALE_MIN:g}, {SCALE_MAX:g}] (lengths, speeds and times are bounded to keep the weights finite)"


def numpy_types(name: str) -> tuple[type, ...]:
    """numpy's scalar (or array) type ``name`` (``"integer"``, ``"floating"``, ``"bool_"``,
    ``"ndarray"``) as a one-tuple for isinstance, or () when numpy is not loaded: then no value
    can be of a numpy type, so the checks need not import it (an agent process stays without
    numpy)."""
    np = sys.modules.get("numpy")
    return (getattr(np, name),) if np is not None else ()


def _one_line(text: str) -> str:
    """Collapse any line breaks so that a message always stays on one line."""
    return " ".join(str(text).split())


class FieldError(ValueError):
    """A value that failed the check of a named field: ``where`` it was (a file, a message
    type), the ``field``, what was ``expected`` and the ``value`` found. Picklable across
    processes despite the custom __init__; each package's error names ``where`` its own way."""

    def __init__(self, where: str, field: str, expected: str, value: object) -> None:
        self.where = str(where)
        self.field = str(field)
        self.expected = str(expected)
        self.value = value
        super().__init__(str(self))

    def __reduce__(self):
        return (type(self), (self.where, self.field, self.expected, self.value))


class ScenarioError(FieldError):
    """A scenario file is unreadable, not TOML, or holds a value out of range.

    Attributes:
        file      the scenario's path, or "<string>" when parsed from text (``where``).
        field     the dotted field, e.g. ``targets[2].position``, ``agents.speed[1]``.
        expected  what the field must be, e.g. "a number > 0".
        value     the offending value as found (or the unknown key's name).
    """

    @property
    def file(self) -> str:
        return self.where

    def __str__(self) -> str:
        shown = repr(self.value)
        if len(shown) > _MAX_VALUE_REPR:
            shown = shown[: _MAX_VALUE_REPR - 3] + "..."
        return _one_line(f"{self.file}: {self.field}: {self.expected}, got {shown}")


class _Missing:
    """The value of a key that is absent; shown as 'nothing' in messages."""

    def __repr__(self) -> str:
        return "nothing (the key is required)"

    def __reduce__(self) -> str:
        return "MISSING"


MISSING = _Missing()


def check_number(src: str, fld: str, v: object, positive: bool = False, lo: float | None = None,
                 hi: float | None = None, scale: bool = False, coord: bool = False) -> float:
    """A finite number (bools are not numbers), optionally > 0 or within [lo, hi]; scale: a
    length, speed or time in [SCALE_MIN, SCALE_MAX]; coord: a coordinate within +-COORD_MAX."""
    if scale:
        positive, lo, hi = False, SCALE_MIN, SCALE_MAX
    elif coord:
        lo, hi = -COORD_MAX, COORD_MAX
    want = (SCALE_RANGE if scale else COORD_RANGE if coord else "a finite number > 0" if positive else
            f"a number in [{lo}, {hi}]" if lo is not None and hi is not None else "a finite number")
    if isinstance(v, bool) or not isinstance(v, (int, float, *numpy_types("integer"), *numpy_types("floating"))):
        raise ScenarioError(src, fld, want, v)
    x = float(v)
    out_of_range = (positive and x <= 0) or (lo is not None and x < lo) or (hi is not None and x > hi)
    if not math.isfinite(x) or out_of_range:
        raise ScenarioError(src, fld, want, v)
    return x


def check_integer(src: str, fld: str, v: object, lo: int) -> int:
    """An integer >= lo (not a bool, not a float such as 3.0)."""
    if isinstance(v, bool) or not isinstance(v, (int, *numpy_types("integer"))) or v < lo:
        raise ScenarioError(src, fld, f"an integer >= {lo}", v)
    return int(v)


def check_choice(src: str, fld: str, v: object, choices: tuple) -> object:
    """One of `choices`, of the same type (2.0 is not the dim 2, true is not 1)."""
    if isinstance(v, bool) or not any(type(v) is type(c) and v == c for c in choices):
        raise ScenarioError(src, fld, "one of " + ", ".join(repr(c) for c in choices), v)
    return v


def check_vector(src: str, fld: str, v: object, dim: int) -> tuple[float, ...]:
    """A list of `dim` numbers within +-COORD_MAX; a bad entry is named fld[i]."""
    if not isinstance(v, list) or len(v) != dim:
        raise ScenarioError(src, fld, f"a list of {dim} numbers", v)
    return tuple(check_number(src, f"{fld}[{i}]", x, coord=True) for i, x in enumerate(v))


def check_points(src: str, fld: str, v: object, dim: int) -> tuple[tuple[float, ...], ...]:
    """A non-empty list of points of length `dim`; a bad one is named fld[i] or fld[i][c]."""
    if not isinstance(v, list) or not v:
        raise ScenarioError(src, fld, f"a non-empty list of points (lists of {dim} numbers)", v)
    return tuple(check_vector(src, f"{fld}[{i}]", p, dim) for i, p in enumerate(v))


def check_string(src: str, fld: str, v: object, nonempty: bool = True) -> str:
    if not isinstance(v, str) or (nonempty and not v.strip()):
        raise ScenarioError(src, fld, "a non-empty string" if nonempty else "a string", v)
    return v


def check_bool(src: str, fld: str, v: object) -> bool:
    if not isinstance(v, bool):
        raise ScenarioError(src, fld, "true or false", v)
    return v


class Fields:
    """A TOML table being read: dotted field names, defaults, unknown-key checks.

    Each getter returns `default` when the key is absent and a default is given; otherwise
    it checks the value (a missing required key fails the check with value MISSING).
    """

    def __init__(self, src: str, prefix: str, data: dict) -> None:
        self.src, self.prefix, self.data = src, prefix, data

    def fld(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def only(self, allowed: tuple[str, ...]) -> None:
        for key in self.data:
            if key not in allowed:
                allowed_keys = "a known key (allowed: " + ", ".join(allowed) + ")"
                raise ScenarioError(self.src, self.fld(key), allowed_keys, key)

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: object, check, *args, **kw):
        if key not in self.data and default is not MISSING:
            return default
        return check(self.src, self.fld(key), self.data.get(key, MISSING), *args, **kw)

    def num(self, key: str, default: object = MISSING, **kw) -> float:
        return self.get(key, default, check_number, **kw)

    def integer(self, key: str, lo: int, default: object = MISSING) -> int:
        return self.get(key, default, check_integer, lo)

    def choice(self, key: str, choices: tuple, default: object = MISSING) -> object:
        return self.get(key, default, check_choice, choices)

    def string(self, key: str, default: object = MISSING, nonempty: bool = True) -> str:
        return self.get(key, default, check_string, nonempty)

    def boolean(self, key: str, default: bool) -> bool:
        return self.get(key, default, check_bool)

    def vec(self, key: str, dim: int) -> tuple[float, ...]:
        return self.get(key, MISSING, check_vector, dim)

    def table(self, key: str, allowed: tuple[str, ...], required: bool = False) -> Fields | None:
        if key not in self.data and not required:
            return None
        v = self.data.get(key, MISSING)
        if not isinstance(v, dict):
            raise ScenarioError(self.src, self.fld(key), f"a table [{self.fld(key)}]", v)
        sub = Fields(self.src, self.fld(key), v)
        sub.only(allowed)
        return sub


def toml_error(src: str, text: str, exc: tomllib.TOMLDecodeError) -> ScenarioError:
    """Name the line of a TOML syntax error and show its text."""
    msg = str(exc)
    m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
    if not m:
        where = "end of file" if "end of document" in msg else "TOML"
        return ScenarioError(src, where, f"valid TOML ({msg})", text[-40:])
    line, col = int(m.group(1)), int(m.group(2))
    lines = text.splitlines()
    shown = lines[line - 1] if 0 < line <= len(lines) else ""
    what = f"valid TOML ({msg[:m.start()].strip()} at column {col})"
    return ScenarioError(src, f"line {line}", what, shown)
