"""The [[targets]] tables of a scenario -> TargetSpec: the motion model and its parameters.

Part of swarm.scenario (which re-exports TargetSpec, MOTIONS and MOTION_PARAMS); the same
rules: unknown keys are errors, every error a one-line ScenarioError naming the file, the
dotted field and what was expected. Pure leaf: the standard library, numpy, swarm.errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from swarm.errors import MISSING, Fields, ScenarioError, check_points, check_vector

Point = tuple[float, ...]
MOTION_PARAMS: dict[str, tuple[str, ...]] = {  # motion model -> its own keys in [[targets]]
    "static": (),
    "constant_velocity": ("velocity",),
    "waypoints": ("waypoints", "speed", "loop"),
    "diverging": ("velocity", "speed"),
    "evasive": ("speed", "flee_radius"),
    "random_walk": ("sigma",),
}
MOTIONS = tuple(MOTION_PARAMS)


@dataclass(frozen=True)
class TargetSpec:
    """One target: initial position, motion model name and that model's parameters.

    velocity (length/s): constant_velocity and diverging (for diverging given `speed`, the
    resolved velocity pointing away from the targets' initial centroid); speed (length/s):
    waypoints, evasive, diverging; waypoints and loop: waypoints; flee_radius (length, inf =
    always flee): evasive; sigma (length/sqrt(s)): random_walk; bounds ((lo...), (hi...)):
    any model, the target reflects at the box; acceleration_noise (length^2/s^3, default 0):
    any model, a white-noise acceleration of that spectral density added to the model's
    motion (the constant-velocity filter's own process model: with [estimation]
    process_noise equal to it, the filter's model is the truth's, issue #15).
    """

    position: Point
    motion: str = "static"
    velocity: Point | None = None
    speed: float | None = None
    waypoints: tuple[Point, ...] | None = None
    loop: bool = False
    flee_radius: float = math.inf
    sigma: float | None = None
    bounds: tuple[Point, Point] | None = None
    acceleration_noise: float = 0.0


def parse_targets(top: Fields, dim: int) -> tuple[TargetSpec, ...]:
    raw = top.data.get("targets", MISSING)
    if not isinstance(raw, list) or not raw or not all(isinstance(d, dict) for d in raw):
        raise ScenarioError(top.src, "targets", "one or more [[targets]] tables", raw)
    specs = [_target(Fields(top.src, f"targets[{j}]", d), dim) for j, d in enumerate(raw)]
    centroid = np.mean([s.position for s in specs], axis=0)
    return tuple(_resolve_diverging(top.src, j, s, centroid) for j, s in enumerate(specs))


def _target(t: Fields, dim: int) -> TargetSpec:
    motion = t.choice("motion", MOTIONS, "static")
    t.only(("position", "motion", "bounds", "acceleration_noise") + MOTION_PARAMS[motion])
    position, bounds = t.vec("position", dim), _bounds(t, dim)
    kw: dict[str, object] = {}
    if motion == "constant_velocity":
        kw["velocity"] = t.vec("velocity", dim)
    elif motion == "diverging":
        if ("velocity" in t) == ("speed" in t):
            raise ScenarioError(t.src, t.fld("velocity"), "exactly one of velocity or speed (diverging)",
                                t.data.get("velocity", MISSING))
        if "velocity" in t:
            kw["velocity"] = t.vec("velocity", dim)
        else:
            kw["speed"] = t.num("speed", scale=True)
    elif motion in ("waypoints", "evasive"):
        kw["speed"] = t.num("speed", scale=True)
    if motion == "waypoints":
        kw["waypoints"] = check_points(t.src, t.fld("waypoints"), t.data.get("waypoints", MISSING), dim)
        kw["loop"] = t.boolean("loop", False)
    if motion == "evasive" and "flee_radius" in t:
        kw["flee_radius"] = t.num("flee_radius", scale=True)
    if motion == "random_walk":
        kw["sigma"] = t.num("sigma", scale=True)
    if "acceleration_noise" in t:
        kw["acceleration_noise"] = t.num("acceleration_noise", lo=0.0)
    if bounds is not None:
        _inside(t, "position", position, bounds)
        for i, w in enumerate(kw.get("waypoints", ())):
            _inside(t, f"waypoints[{i}]", w, bounds)
    return TargetSpec(position=position, motion=motion, bounds=bounds, **kw)


def _inside(t: Fields, key: str, p: Point, bounds: tuple[Point, Point]) -> None:
    if any(not lo <= x <= hi for x, lo, hi in zip(p, *bounds)):
        raise ScenarioError(t.src, t.fld(key), f"a point inside {t.fld('bounds')}", list(p))


def _bounds(t: Fields, dim: int) -> tuple[Point, Point] | None:
    if "bounds" not in t:
        return None
    v = t.data["bounds"]
    if not isinstance(v, list) or len(v) != 2:
        raise ScenarioError(t.src, t.fld("bounds"), f"[[lo...], [hi...]] (two lists of {dim} numbers)", v)
    lo, hi = (check_vector(t.src, f"{t.fld('bounds')}[{i}]", p, dim) for i, p in enumerate(v))
    if any(a >= b for a, b in zip(lo, hi)):
        raise ScenarioError(t.src, t.fld("bounds"), "lo < hi in every coordinate", v)
    return lo, hi


def _resolve_diverging(src: str, j: int, spec: TargetSpec, centroid: np.ndarray) -> TargetSpec:
    """A diverging target given only a speed moves away from the targets' initial centroid."""
    if spec.motion != "diverging" or spec.velocity is not None:
        return spec
    away = np.asarray(spec.position) - centroid
    norm = float(np.linalg.norm(away))
    if norm <= 1e-12 * max(1.0, float(np.abs(centroid).max())):
        want = "a diverging target away from the targets' centroid (else give velocity)"
        raise ScenarioError(src, f"targets[{j}].speed", want, spec.speed)
    return replace(spec, velocity=tuple(float(x) for x in away * (spec.speed / norm)))
