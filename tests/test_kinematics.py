"""swarm/kinematics.py: exact arrival, the speed limit |u| <= v (eq. 1), input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm.kinematics import advance, reach, step_toward, step_toward_all

coord = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
step = st.floats(min_value=0.0, max_value=1e3, allow_nan=False, allow_infinity=False)
dims = st.sampled_from([2, 3])


@st.composite
def team(draw):
    n, d = draw(st.integers(1, 8)), draw(dims)
    p = draw(hnp.arrays(float, (n, d), elements=coord))
    w = draw(hnp.arrays(float, (n, d), elements=coord))
    s = draw(hnp.arrays(float, (n,), elements=step))
    return p, w, s


@settings(max_examples=200, deadline=None)
@given(team())
def test_speed_limit_and_exact_arrival(data) -> None:
    p, w, s = data
    out = step_toward_all(p, w, s)
    moved = np.linalg.norm(out - p, axis=1)
    assert np.all(moved <= s * (1 + 1e-12) + 1e-12)
    dist = np.linalg.norm(w - p, axis=1)
    for i in range(len(p)):
        if dist[i] <= s[i] * (1 - 1e-9):
            assert np.array_equal(out[i], w[i])  # bit-exact copy of the waypoint
        elif dist[i] > s[i] * (1 + 1e-9):
            assert math.isclose(moved[i], s[i], rel_tol=1e-9, abs_tol=1e-12)  # full speed


@pytest.mark.parametrize("over", [0.0, 1e-15, 1e-12, 1e-9, 1e-7, 1e-6, 1e-3])
def test_speed_limit_at_its_edge(over) -> None:
    """A waypoint (1 + over) s away: reached exactly at over = 0, else the agent moves s and no
    more (to rounding): a snap to the waypoint within (1 + 1e-6) s, or a step of (1 + 1e-7) s,
    passes the random tests above (issue #18's tolerance sweep), not this one."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = rng.uniform(-10, 10, (4, 3))
        u = rng.normal(size=(4, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        s = rng.uniform(0.01, 2.0, 4)
        w = p + u * (s * (1.0 + over))[:, None]
        dist = np.linalg.norm(w - p, axis=1)  # what the module measures (w - p rounds)
        for out in (step_toward_all(p, w, s), np.array([step_toward(p[i], w[i], s[i]) for i in range(4)])):
            moved = np.linalg.norm(out - p, axis=1)
            assert np.all(moved <= s + 1e-14), (over, (moved - s).max())
            for i in range(4):
                if dist[i] <= s[i]:
                    assert np.array_equal(out[i], w[i])
                else:
                    assert moved[i] == pytest.approx(s[i], rel=1e-13, abs=0)  # full speed, no more


@settings(max_examples=100, deadline=None)
@given(team())
def test_moves_along_the_straight_line_toward_the_waypoint(data) -> None:
    p, w, s = data
    out = step_toward_all(p, w, s)
    before = np.linalg.norm(w - p, axis=1)
    after = np.linalg.norm(w - out, axis=1)
    assert np.all(after <= before * (1 + 1e-12) + 1e-9)
    expected = np.maximum(before - s, 0.0)
    np.testing.assert_allclose(after, expected, rtol=1e-9, atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(team())
def test_single_agent_and_team_agree_bit_for_bit(data) -> None:
    p, w, s = data
    out = step_toward_all(p, w, s)
    for i in range(len(p)):
        assert np.array_equal(step_toward(p[i], w[i], s[i]), out[i])


def test_exact_waypoint_copy_and_inputs_untouched() -> None:
    p = np.array([0.1, 0.2])
    w = np.array([0.1 + 1e-17, 0.3])
    out = step_toward(p, w, 0.5)
    assert np.array_equal(out, w) and out is not w
    assert np.array_equal(p, [0.1, 0.2])
    out[0] = 9.0
    assert w[0] != 9.0


def test_far_waypoint_moves_by_exactly_the_reach() -> None:
    out = step_toward([0.0, 0.0], [3.0, 4.0], 1.0)
    np.testing.assert_allclose(out, [0.6, 0.8], rtol=0, atol=1e-15)


def test_zero_step_holds_position() -> None:
    np.testing.assert_array_equal(step_toward([1.0, 2.0, 3.0], [4.0, 5.0, 6.0], 0.0), [1.0, 2.0, 3.0])


def test_advance_uses_speed_times_elapsed() -> None:
    np.testing.assert_allclose(advance([0.0, 0.0], [10.0, 0.0], 2.0, 1.5), [3.0, 0.0])
    team_out = advance([[0.0, 0.0], [0.0, 0.0]], [[10.0, 0.0], [0.0, 1.0]], [1.0, 4.0], 0.5)
    np.testing.assert_allclose(team_out, [[0.5, 0.0], [0.0, 1.0]])
    assert reach(2.0, 0.25) == 0.5
    np.testing.assert_array_equal(reach([1.0, 2.0], 2.0), [2.0, 4.0])


@pytest.mark.parametrize("call, name", [
    (lambda: step_toward([np.nan, 0.0], [0.0, 0.0], 1.0), "position"),
    (lambda: step_toward([0.0, 0.0], [np.inf, 0.0], 1.0), "waypoint"),
    (lambda: step_toward([0.0, 0.0], [0.0, 0.0, 0.0], 1.0), "waypoint"),
    (lambda: step_toward([0.0, 0.0], [1.0, 0.0], -1.0), "max_step"),
    (lambda: step_toward([0.0, 0.0], [1.0, 0.0], np.nan), "max_step"),
    (lambda: step_toward(["a", 0.0], [1.0, 0.0], 1.0), "position"),
    (lambda: step_toward_all(np.zeros(2), np.zeros((1, 2)), 1.0), "positions"),
    (lambda: step_toward_all(np.zeros((2, 2)), np.zeros((2, 2)), [1.0, 2.0, 3.0]), "max_steps"),
    (lambda: step_toward_all(np.zeros((2, 2)), np.full((2, 2), np.nan), 1.0), "waypoints"),
    (lambda: advance([0.0, 0.0], [1.0, 0.0], -2.0, 1.0), "speed"),
    (lambda: advance([0.0, 0.0], [1.0, 0.0], 2.0, np.inf), "elapsed_s"),
    (lambda: advance([0.0, 0.0], [1.0, 0.0], 2.0, -0.1), "elapsed_s"),
    (lambda: advance([0.0, 0.0], [1.0, 0.0], [1.0, 2.0], 1.0), "speed"),
])
def test_bad_input_is_a_value_error_naming_the_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}: "):
        call()
