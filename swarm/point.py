"""One agent's motion in plain floats: the single-integrator step (x' = u, |u| <= v, the
paper's eq. 1) of swarm.kinematics for one point, without numpy.

An agent process moves itself with ``step_toward_point`` every waypoint (and every tick in
realtime); it imports nothing heavier than this (issue #17: hundreds of agent processes on
one machine). swarm.kinematics.step_toward is this function on numpy input, and
step_toward_all (the team, numpy) does the same IEEE operations row by row, so a row moved
alone and in a team ends at the same bits (tests/test_kinematics.py).

Pure leaf: the standard library only.
"""

from __future__ import annotations

import math
from typing import Sequence


def finite_point(name: str, value: object) -> list[float]:
    """``value`` (a tuple or list of 2-3 real numbers, not bools) as a list of finite floats;
    a ValueError naming ``name`` otherwise."""
    if isinstance(value, (tuple, list)):
        if all(type(v) is float for v in value):
            items = list(value)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            items = [float(v) for v in value]
        else:
            raise ValueError(f"{name}: expected a finite numeric array, got {value!r}")
        if not items:
            raise ValueError(f"{name}: expected an array of shape (d,), got shape (0,)")
        if all(math.isfinite(v) for v in items):
            return items
        raise ValueError(f"{name}: expected finite values, got {value!r}")
    raise ValueError(f"{name}: expected a finite numeric array, got {value!r}")


def step_toward_point(position: Sequence[float], waypoint: Sequence[float],
                      max_step: float) -> tuple[float, ...]:
    """Move one agent at ``position`` (d floats) toward ``waypoint`` (d floats) by at most
    ``max_step`` (length, >= 0). Within reach the result is an exact copy of the waypoint;
    farther, the agent moves by exactly the reach along the straight line."""
    p = finite_point("position", position)
    w = finite_point("waypoint", waypoint)
    if len(w) != len(p):
        raise ValueError(f"waypoint: expected shape ({len(p)},) (as position), got shape ({len(w)},)")
    try:
        step = float(max_step)
    except (TypeError, ValueError):
        raise ValueError(f"max_step: expected a finite number >= 0, got {max_step!r}") from None
    if not math.isfinite(step) or step < 0:
        raise ValueError(f"max_step: expected a finite number >= 0, got {max_step!r}")
    delta = [b - a for a, b in zip(p, w)]
    sq = 0.0
    for x in delta:  # left to right, as numpy sums a row of 2 or 3
        sq = sq + x * x
    dist = math.sqrt(sq)
    if dist <= step:
        return tuple(w)
    scale = step / dist
    return tuple(a + x * scale for a, x in zip(p, delta))
