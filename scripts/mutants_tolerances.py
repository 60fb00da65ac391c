"""A pytest plugin for the tolerance sweep (docs/testing.md): records every `pytest.approx` and
`np.testing.assert_allclose` call per call site in tests/ -- how many calls, the smallest
nonzero expected value, the largest tolerance in effect and the largest tolerance / value --
and writes them as JSON, loosest first, when the session ends.

    PYTHONPATH=.:scripts python -m pytest -q -p mutants_tolerances tests/test_x.py ...
    MUTANTS_TOLERANCES_OUT=tolerances.json   (the default)

pytest.approx with `rel` alone keeps its default `abs=1e-12`: a value below that cannot fail
at any relative tolerance, and shows here as a ratio far above 1.
"""

from __future__ import annotations

import json
import os
import traceback

import numpy as np
import pytest

_approx = pytest.approx
_allclose = np.testing.assert_allclose
SITES: dict[str, dict] = {}


def _site() -> str:
    for frame in reversed(traceback.extract_stack()):
        if f"{os.sep}tests{os.sep}" in frame.filename:
            return f"{os.path.basename(frame.filename)}:{frame.lineno}"
    return "?"


def _note(expected, rel: float, abs_: float) -> None:
    try:
        e = np.abs(np.asarray(expected, dtype=float)).ravel()
    except (TypeError, ValueError):
        return
    if e.size == 0:
        return
    tol = np.maximum(rel * e, abs_)
    s = SITES.setdefault(_site(), {"calls": 0, "max_ratio": 0.0, "min_expected": None, "max_tol": 0.0})
    s["calls"] += 1
    nonzero = e > 0
    if nonzero.any():
        s["max_ratio"] = max(s["max_ratio"], float((tol[nonzero] / e[nonzero]).max()))
        low = float(e[nonzero].min())
        s["min_expected"] = low if s["min_expected"] is None else min(s["min_expected"], low)
    s["max_tol"] = max(s["max_tol"], float(tol.max()))


def approx(expected, rel=None, abs=None, nan_ok=False):  # noqa: A002 - pytest's own names
    values = list(expected.values()) if isinstance(expected, dict) else expected
    if rel is None and abs is None:
        _note(values, 1e-6, 1e-12)
    else:
        _note(values, 0.0 if rel is None else rel, 1e-12 if abs is None else abs)
    return _approx(expected, rel=rel, abs=abs, nan_ok=nan_ok)


def assert_allclose(actual, desired, rtol=1e-7, atol=0, *args, **kwargs):
    _note(desired, rtol, atol)
    return _allclose(actual, desired, rtol, atol, *args, **kwargs)


pytest.approx = approx
np.testing.assert_allclose = assert_allclose


def pytest_sessionfinish(session) -> None:
    out = os.environ.get("MUTANTS_TOLERANCES_OUT", "tolerances.json")
    rows = sorted(SITES.items(), key=lambda kv: -kv[1]["max_ratio"])
    with open(out, "w") as f:
        json.dump(dict(rows), f, indent=1)
