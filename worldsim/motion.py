"""Target motion models, one class per model, in the dict registry MOTIONS.

A model is built from a swarm.scenario.TargetSpec and advanced one step at a time:

    model = make_motion(spec)
    new_position = model.step(position, StepContext(j, k, dt, targets, agents, rng))

Every model is deterministic given its Generator: only random_walk draws from it, and any
model with ``acceleration_noise`` q > 0 (a white-noise acceleration added to its motion: a
perturbation [p, v] that evolves as the constant-velocity model, F = [[I, dt I], [0, I]],
with the increment drawn from N(0, Q), Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]] --
exactly the process model of the coordinator's filter, coordinator/estimation.py). A model
may keep state (the waypoint it is heading for, a velocity flipped by a wall), so build one
per target per run. Targets with `bounds` reflect at the box (specular: a velocity component
that hits a wall changes sign). Units: lengths, seconds, length/s; rows are agents/targets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.scenario import TargetSpec


@dataclass(frozen=True)
class StepContext:
    """What a model may look at while moving target `index` from step k to k + 1.

    targets (m, d) and agents (n, d) are the positions at step k (all targets move from
    the same snapshot); dt in seconds; rng is this target's own Generator.
    """

    index: int
    k: int
    dt: float
    targets: np.ndarray
    agents: np.ndarray
    rng: np.random.Generator


def reflect(position: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fold `position` (d,) back into the box [lo, hi] as a ball bouncing off its walls.

    Returns (folded position, mask of coordinates whose direction ends up reversed, i.e. an
    odd number of bounces). Coordinates already inside are returned bit for bit.
    """
    width = hi - lo
    outside = (position < lo) | (position > hi)
    offset = position - lo
    bounces = np.floor(offset / width)
    y = np.mod(offset, 2.0 * width)
    folded = lo + np.where(y > width, 2.0 * width - y, y)
    flipped = outside & (np.mod(bounces, 2.0) == 1.0)
    return np.where(outside, np.clip(folded, lo, hi), position), flipped


class MotionModel:
    """Base: static. Subclasses override `_move`; bounds are applied here."""

    def __init__(self, spec: TargetSpec) -> None:
        self.spec = spec
        self._bounds = None if spec.bounds is None else tuple(np.asarray(b, dtype=float) for b in spec.bounds)
        self._drift = np.zeros(len(spec.position))  # acceleration_noise: the perturbation's velocity

    def step(self, position: np.ndarray, ctx: StepContext) -> np.ndarray:
        """The target's position at step k + 1 (a new (d,) array)."""
        moved = self._move(np.asarray(position, dtype=float), ctx)
        if self.spec.acceleration_noise > 0.0:
            moved = moved + self._perturb(ctx)
        if self._bounds is None:
            return moved
        folded, flipped = reflect(moved, *self._bounds)
        if np.any(flipped):
            self._on_bounce(flipped)
        return folded

    def _move(self, position: np.ndarray, ctx: StepContext) -> np.ndarray:
        return position.copy()

    def _perturb(self, ctx: StepContext) -> np.ndarray:
        """The white-noise acceleration's share of this step's displacement: dt * v + w_p, and
        v += w_v, with (w_p, w_v) per axis drawn from N(0, q [[dt^3/3, dt^2/2], [dt^2/2, dt]])."""
        q, dt = self.spec.acceleration_noise, ctx.dt
        chol = np.linalg.cholesky(q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]))
        w = ctx.rng.standard_normal((2, len(self._drift)))
        wp, wv = chol @ w
        step = dt * self._drift + wp
        self._drift = self._drift + wv
        return step

    def _on_bounce(self, flipped: np.ndarray) -> None:
        """Called with the coordinates whose direction a wall reversed."""


class Static(MotionModel):
    """Stays where it is."""


class ConstantVelocity(MotionModel):
    """Moves by velocity * dt each step (velocity in length/s; reversed by walls)."""

    def __init__(self, spec: TargetSpec) -> None:
        super().__init__(spec)
        self.velocity = np.asarray(spec.velocity, dtype=float)

    def _move(self, position: np.ndarray, ctx: StepContext) -> np.ndarray:
        return position + self.velocity * ctx.dt

    def _on_bounce(self, flipped: np.ndarray) -> None:
        self.velocity = np.where(flipped, -self.velocity, self.velocity)


class Diverging(ConstantVelocity):
    """Moves apart from the other targets: a constant velocity given in the file, or (given a
    speed) resolved by swarm.scenario to point away from the targets' initial centroid."""


class Waypoints(MotionModel):
    """Visits the waypoints in order at constant speed (length/s), then stops or loops.

    Distance left over on reaching a waypoint is spent toward the next one within the step.
    With loop, after the last waypoint it heads back to the first.
    """

    def __init__(self, spec: TargetSpec) -> None:
        super().__init__(spec)
        self.waypoints = np.asarray(spec.waypoints, dtype=float)
        self.speed = float(spec.speed)
        self.loop = bool(spec.loop)
        self.next = 0  # index of the waypoint being headed for; len(waypoints) = done
        cycle = np.linalg.norm(np.diff(np.vstack([self.waypoints, self.waypoints[:1]]), axis=0), axis=1)
        self._cycle_length = float(cycle.sum())

    @property
    def done(self) -> bool:
        return self.next >= len(self.waypoints)

    def _move(self, position: np.ndarray, ctx: StepContext) -> np.ndarray:
        p, budget = position.copy(), self.speed * ctx.dt
        while budget > 0.0 and not self.done:
            w = self.waypoints[self.next]
            dist = float(np.linalg.norm(w - p))
            if dist > budget:
                return p + (w - p) * (budget / dist)
            p, budget = w.copy(), budget - dist
            self._advance()
        return p

    def _advance(self) -> None:
        self.next += 1
        if self.done and self.loop and self._cycle_length > 0.0:
            self.next = 0


class Evasive(MotionModel):
    """Flees the nearest agent at its speed (length/s) while that agent is within flee_radius.

    Direction: from the nearest agent to the target. With no agents, none within the radius,
    or the nearest agent exactly on the target (no direction), it holds position.
    """

    def __init__(self, spec: TargetSpec) -> None:
        super().__init__(spec)
        self.speed = float(spec.speed)
        self.flee_radius = float(spec.flee_radius)

    def _move(self, position: np.ndarray, ctx: StepContext) -> np.ndarray:
        agents = np.asarray(ctx.agents, dtype=float)
        if agents.size == 0:
            return position.copy()
        away = position - agents
        dists = np.sqrt(np.sum(away * away, axis=1))
        i = int(np.argmin(dists))
        if dists[i] == 0.0 or dists[i] > self.flee_radius:
            return position.copy()
        return position + away[i] * (self.speed * ctx.dt / dists[i])


class RandomWalk(MotionModel):
    """Gaussian increments sigma * sqrt(dt) * N(0, I) (sigma in length/sqrt(s))."""

    def __init__(self, spec: TargetSpec) -> None:
        super().__init__(spec)
        self.sigma = float(spec.sigma)

    def _move(self, position: np.ndarray, ctx: StepContext) -> np.ndarray:
        return position + self.sigma * math.sqrt(ctx.dt) * ctx.rng.standard_normal(position.shape[0])


MOTIONS: dict[str, type[MotionModel]] = {
    "static": Static,
    "constant_velocity": ConstantVelocity,
    "waypoints": Waypoints,
    "diverging": Diverging,
    "evasive": Evasive,
    "random_walk": RandomWalk,
}


def make_motion(spec: TargetSpec) -> MotionModel:
    """A fresh model for one target; ValueError naming the motion if it is not registered."""
    try:
        cls = MOTIONS[spec.motion]
    except KeyError:
        raise ValueError(f"motion: expected one of {sorted(MOTIONS)}, got {spec.motion!r}") from None
    return cls(spec)
