"""The one check of arrays of points (DESIGN §7: rows are points, shape (n, d)).

``as_points`` converts a value to a float array (n, d) and checks its shape and that every
entry is finite; a failure raises the caller's own error type (ProtocolError, ScenarioError,
InputError, ValueError) with a one-line message naming the argument and what was expected.
Pure leaf: the standard library and numpy only.
"""

from __future__ import annotations

import math
import reprlib
from typing import Callable, NoReturn, Union

import numpy as np

# An exception class taking one message, or a factory (name, expected, value) -> exception
# such as functools.partial(ProtocolError, "Waypoint") or functools.partial(ScenarioError, file).
ErrorType = Union[type, Callable[[str, str, object], BaseException]]

_REPR = reprlib.Repr()  # bounded repr of an offending value
_REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxtuple, _REPR.maxlevel = 60, 60, 6, 6, 3


def fail(error: ErrorType, name: str, expected: str, value: object) -> NoReturn:
    """Raise ``error``: a class gets ``"{name}: expected {expected}, got {value!r}"``, a
    factory gets (name, expected, value)."""
    if isinstance(error, type) and issubclass(error, BaseException):
        raise error(f"{name}: expected {expected}, got {_REPR.repr(value)}")
    raise error(name, expected, value)


def _shape(dims: tuple[int, ...] | None, rows: int | None, min_rows: int) -> str:
    n = str(rows) if rows is not None else (f"n >= {min_rows}" if min_rows else "n")
    d = "d" if dims is None else " or ".join(map(str, dims))
    return f"shape ({n}, {d})"


def as_points(value: object, name: str, *, dims: tuple[int, ...] | None = (2, 3), rows: int | None = None,
              min_rows: int = 0, empty: bool = False, copy: bool = False,
              error: ErrorType = ValueError) -> np.ndarray:
    """``value`` as a float array (n, d) of finite numbers.

    dims      the allowed d (None: any d >= 1).
    rows      the exact n (None: any n >= min_rows).
    empty     an empty value (``[]``, size 0) is an array (0, dims[0]) whatever its shape.
    copy      always a new array (else the input itself when it already is a float array).
    error     the error raised (see ``fail``); for a non-finite entry the message names its
              row and shows it.
    """
    try:
        arr = np.array(value, dtype=float) if copy else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        fail(error, name, "an (n, d) array of numbers", value)
    if empty and arr.size == 0:
        return np.zeros((0, dims[0] if dims else 0))
    n_ok = arr.ndim == 2 and (arr.shape[0] == rows if rows is not None else arr.shape[0] >= min_rows)
    if not n_ok or (arr.shape[1] not in dims if dims is not None else arr.shape[1] < 1):
        fail(error, name, _shape(dims, rows, min_rows), arr.shape)
    with np.errstate(over="ignore"):
        total = arr.sum()  # one sum first; inf from overflow alone takes the full check
    if not math.isfinite(total) and not np.isfinite(arr).all():
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        fail(error, name, f"finite values (row {bad})", tuple(arr[bad].tolist()))
    return arr
