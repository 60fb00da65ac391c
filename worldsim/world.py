"""The world: the targets and the clock, stepped by a plain method.

    world = World(scenario)
    world.targets()               # (m, d) positions at step world.step
    world.advance(agent_positions)  # every target moves by dt; world.step += 1

Deterministic: the same scenario and seed give the same arrays bit for bit. Target j draws
from its own Generator, numpy.random.default_rng([seed, 1, j]): the world never shares the
stream the scenario draws random agent starts from (default_rng(seed)), and adding or
removing one target does not change another's random walk. Times are int nanoseconds.
"""

from __future__ import annotations

import numpy as np

from swarm.arrays import as_points
from swarm.scenario import Scenario
from worldsim.motion import MotionModel, StepContext, make_motion

WORLD_STREAM = 1  # the second word of every target Generator's seed


class World:
    """Targets and clock of one run. Step k is at time k * dt_ns nanoseconds."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.dim = scenario.dim
        self.dt = scenario.dt
        self.dt_ns = int(round(scenario.dt * 1e9))
        self._targets = scenario.initial_target_positions()
        self._models: list[MotionModel] = [make_motion(t) for t in scenario.targets]
        self._rngs = [np.random.default_rng([scenario.seed, WORLD_STREAM, j])
                      for j in range(scenario.n_targets)]
        self._k = 0

    @property
    def step(self) -> int:
        """The current step index k (0 before the first advance)."""
        return self._k

    @property
    def time_ns(self) -> int:
        """Simulated time of step k: k * dt in int nanoseconds."""
        return self._k * self.dt_ns

    @property
    def n_targets(self) -> int:
        return len(self._models)

    def targets(self) -> np.ndarray:
        """Target positions at step k: a fresh (m, dim) float array."""
        return self._targets.copy()

    def advance(self, agent_positions: object) -> np.ndarray:
        """Move every target from step k to k + 1 (dt seconds); return the new positions.

        agent_positions: the agents' (n, dim) positions at step k (evasive targets flee
        them; n may be 0). Raises ValueError naming `agent_positions` for a bad shape or a
        non-finite value.
        """
        agents = as_points(agent_positions, "agent_positions", dims=(self.dim,), empty=True, copy=True)
        snapshot = self._targets.copy()
        snapshot.setflags(write=False)
        agents.setflags(write=False)
        moved = np.empty_like(self._targets)
        for j, model in enumerate(self._models):
            ctx = StepContext(index=j, k=self._k, dt=self.dt, targets=snapshot, agents=agents,
                              rng=self._rngs[j])
            moved[j] = model.step(snapshot[j], ctx)
        self._targets = moved
        self._k += 1
        return moved.copy()
