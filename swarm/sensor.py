"""The agent's onboard sensor (issue #15): a MeasurementModel (swarm.measurement) mounted on
an agent, with the sensing band it sees in and the run's seed.

In simulation the sensor reads the world-sim's truth (TargetStates), standing in for a sensor
driver; nothing else in the agent reads it. ``measure`` turns the truth and the pose it was
measured from into the step's ``Measurement``: the targets inside the band (eq. 8), each
detected with the model's probability, with seeded noise (swarm.measurement.sensor_rng:
the same (seed, agent, step) draws the same noise in `swarm sim` and in a process). Targets
carry their id, the row of the truth message. Pure: no bus.

numpy (the seeded noise is numpy's Generator, which `swarm sim` draws from too): only an
agent with a sensor imports this module (swarm.agent_main, when the scenario has a
[measurement] table); a plain agent process never loads numpy (issue #17).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarm.measurement import MeasurementModel, observe, sensor_rng
from swarm.protocol import Measurement, TargetStates

if TYPE_CHECKING:
    from swarm.scenario import Scenario


@dataclass(frozen=True)
class Sensor:
    model: MeasurementModel
    band: tuple[float, float, float]  # standoff, tolerance_low, tolerance_high
    seed: int

    @classmethod
    def of(cls, scenario: Scenario) -> Sensor | None:
        """The scenario's sensor, None when the targets are known (no [measurement] table)."""
        if scenario.measurement is None:
            return None
        s = scenario.sensing
        return cls(scenario.measurement, (s.standoff, s.tolerance_low, s.tolerance_high), scenario.seed)

    def measure(self, agent_id: int, step: int, t_ns: int, position: tuple[float, ...],
                truth: TargetStates) -> Measurement:
        """What agent ``agent_id`` at ``position`` measures of ``truth`` at step ``step``."""
        rows = np.asarray(truth.positions, dtype=float).reshape(len(truth.positions), len(position))
        idx, z = observe(self.model, np.asarray(position, dtype=float), rows, self.band,
                         sensor_rng(self.seed, agent_id, step))
        return Measurement(agent_id=agent_id, step=step, t_ns=t_ns, position=tuple(position),
                           model=self.model.model, target_ids=tuple(int(j) for j in idx),
                           values=tuple(tuple(float(v) for v in row) for row in z))
