"""Single-integrator agent kinematics: x' = u, |u| <= v (the paper's eq. 1).

Ideal kinematics: an agent whose waypoint lies within its reach for the step (v * dt,
length) lands on it exactly, bit for bit, so a lockstep distributed run reproduces the
in-process run. Farther waypoints are approached along the straight line by exactly the
reach. Positions are arrays of shape (d,) or, rows being agents, (n, d).

Pure leaf: numpy and swarm.point (one agent's step in plain floats, what an agent process
runs without numpy) only.
"""

from __future__ import annotations

import numpy as np

from swarm.point import finite_point, step_toward_point


def _finite(name: str, value: object, ndim: int) -> np.ndarray:
    """`value` as a float array with `ndim` dimensions and only finite entries."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a finite numeric array, got {value!r}") from None
    if arr.ndim != ndim:
        shape = "(d,)" if ndim == 1 else "(n, d)"
        raise ValueError(f"{name}: expected an array of shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {value!r}")
    return arr


def _max_steps(name: str, value: object, n: int) -> np.ndarray:
    """One non-negative finite reach (length) per row: a scalar or an (n,) array."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number >= 0 or one per row, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name}: expected a finite number >= 0 or {n} of them (one per row), got {value!r}")
    return arr


def step_toward_all(positions: object, waypoints: object, max_steps: object) -> np.ndarray:
    """Move each row of `positions` (n, d) toward the same row of `waypoints` (n, d).

    max_steps: the reach (length) of this step, a number or one per row, >= 0. A row whose
    waypoint is within reach gets an exact copy of the waypoint; any other moves by exactly
    its reach along the straight line. Returns a new (n, d) array; inputs are not modified.
    """
    p = _finite("positions", positions, 2)
    w = _finite("waypoints", waypoints, 2)
    if w.shape != p.shape:
        raise ValueError(f"waypoints: expected shape {p.shape} (as positions), got shape {w.shape}")
    reach = _max_steps("max_steps", max_steps, p.shape[0])
    delta = w - p
    dist = np.sqrt(np.sum(delta * delta, axis=1))
    arrived = dist <= reach
    scale = np.where(arrived, 1.0, reach / np.where(arrived, 1.0, dist))
    out = p + delta * scale[:, None]
    out[arrived] = w[arrived]
    return out


def step_toward(position: object, waypoint: object, max_step: float) -> np.ndarray:
    """Move one agent at `position` (d,) toward `waypoint` (d,) by at most `max_step` (length).

    Within reach the result is an exact copy of the waypoint. The same IEEE operations as a
    row of step_toward_all, in plain float arithmetic: swarm.point.step_toward_point (what an
    agent process calls, without numpy) on any array-like input, so a row moved alone and in
    a team ends at the same bits.
    """
    p = _finite_point("position", position)
    w = _finite_point("waypoint", waypoint)
    return np.array(step_toward_point(p, w, max_step), dtype=float)


def _finite_point(name: str, value: object) -> list[float]:
    """`value` as a list of finite floats (one point), or the same errors as _finite."""
    if isinstance(value, (tuple, list)) and all(type(v) is float for v in value):
        return finite_point(name, value)
    return [float(v) for v in _finite(name, value, 1)]


def reach(speed: object, elapsed_s: float) -> np.ndarray | float:
    """How far (length) an agent of `speed` (length/s, scalar or per row) goes in `elapsed_s`."""
    try:
        v = np.asarray(speed, dtype=float)
        t = float(elapsed_s)
    except (TypeError, ValueError):
        raise ValueError(f"speed/elapsed_s: expected numbers, got {speed!r}, {elapsed_s!r}") from None
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"speed: expected finite values >= 0 (length/s), got {speed!r}")
    if not np.isfinite(t) or t < 0:
        raise ValueError(f"elapsed_s: expected a finite number >= 0 (seconds), got {elapsed_s!r}")
    out = v * t
    return float(out) if out.ndim == 0 else out


def advance(position: object, waypoint: object, speed: object, elapsed_s: float) -> np.ndarray:
    """Realtime motion: where an agent (d,) or a team (n, d) is after `elapsed_s` seconds.

    speed in length/s (a number, or one per agent for a team). The agent heads straight for
    its waypoint at full speed and stops on it.
    """
    dist = reach(speed, elapsed_s)
    if np.ndim(position) == 1:
        if np.ndim(dist) != 0:
            raise ValueError(f"speed: expected one number for a single agent, got {speed!r}")
        return step_toward(position, waypoint, dist)
    return step_toward_all(position, waypoint, dist)
