"""swarm.arrays.as_points: the one (n, d) check, raising each caller's own error type."""

from functools import partial

import numpy as np
import pytest

from swarm.arrays import as_points
from swarm.errors import ScenarioError
from swarm.protocol import ProtocolError


def test_converts_lists_and_keeps_float_arrays():
    assert as_points([[1, 2], [3, 4]], "x").dtype == np.float64
    a = np.zeros((3, 3))
    assert as_points(a, "x") is a
    assert as_points(a, "x", copy=True) is not a


@pytest.mark.parametrize("value,kw,expected", [
    (np.zeros((3, 4)), {}, r"^x: expected shape \(n, 2 or 3\), got \(3, 4\)$"),
    (np.zeros(3), {}, r"^x: expected shape \(n, 2 or 3\), got \(3,\)$"),
    (np.zeros((3, 2)), {"rows": 4}, r"^x: expected shape \(4, 2 or 3\), got \(3, 2\)$"),
    (np.zeros((0, 2)), {"min_rows": 1, "dims": (2,)}, r"^x: expected shape \(n >= 1, 2\), got \(0, 2\)$"),
    (np.zeros((2, 0)), {"dims": None}, r"^x: expected shape \(n, d\), got \(2, 0\)$"),
    ([[1.0, 2.0], [3.0]], {}, r"^x: expected an \(n, d\) array of numbers, got \[\[1.0, 2.0\], \[3.0\]\]$"),
    ([[1.0, "a"]], {}, r"^x: expected an \(n, d\) array of numbers"),
])
def test_bad_shapes_and_values_name_the_argument(value, kw, expected):
    with pytest.raises(ValueError, match=expected):
        as_points(value, "x", **kw)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_names_the_row(bad):
    a = np.ones((5, 2))
    a[3, 1] = bad
    with pytest.raises(ValueError, match=rf"^x: expected finite values \(row 3\), got \(1.0, {bad}\)$"):
        as_points(a, "x")


def test_overflowing_sum_of_finite_values_is_finite():
    big = np.full((4, 2), np.finfo(float).max)
    assert as_points(big, "x") is big


def test_empty_is_zero_rows_of_the_first_dim_when_asked():
    assert as_points([], "x", dims=(3,), empty=True).shape == (0, 3)
    assert as_points(np.zeros((0, 7)), "x", dims=(2,), empty=True).shape == (0, 2)
    assert as_points(np.zeros((0, 2)), "x").shape == (0, 2)
    with pytest.raises(ValueError):
        as_points([], "x")


class InputError(ValueError):
    pass


def test_the_callers_error_type():
    with pytest.raises(InputError, match="^x: expected"):
        as_points(np.zeros((1, 4)), "x", error=InputError)
    with pytest.raises(ProtocolError) as info:
        as_points(np.zeros((1, 4)), "position", error=partial(ProtocolError, "Waypoint"))
    assert info.value.reason == "Waypoint.position" and info.value.value == (1, 4)
    with pytest.raises(ScenarioError) as info:
        as_points([[np.nan, 0.0]], "agents.positions", error=partial(ScenarioError, "s.toml"))
    assert str(info.value) == "s.toml: agents.positions: finite values (row 0), got (nan, 0.0)"
