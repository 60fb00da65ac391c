"""The agents' sensor models (issue #15): what an agent measures of a target, and the maths
the coordinator's filter and the planner's information objective need of it.

One model is one frozen ``MeasurementModel`` (the scenario's ``[measurement]`` table is this
record). Everything is vectorised over leading axes: ``rel`` is target - sensor, an array
(..., d) with d = 2 or 3; a measurement z is (..., size).

Models (angles in radians, wrapped to [-pi, pi)):
- ``position``: z = rel (the target's offset from the sensor; the filter adds the sensor's
  reported pose back), R = sigma_position^2 I;
- ``range_bearing``: z = [range, azimuth] in R^2, [range, azimuth, elevation] in R^3;
- ``bearing``: z = [azimuth] in R^2, [azimuth, elevation] in R^3 (a camera);
azimuth = atan2(ry, rx), elevation = atan2(rz, hypot(rx, ry)); R = diag(sigma_range^2,
sigma_bearing^2, ...). A target inside the sensing band (swarm.visibility.in_band) is
measured with probability ``detection``.

Noise is seeded per (scenario seed, agent id, step): ``sensor_rng``; the same step of the same
agent draws the same noise in `swarm sim` and in a process, whatever the message timing.

Pure leaf: numpy and swarm.visibility only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.visibility import in_band

MODELS = ("position", "range_bearing", "bearing")
ANGLE = "angle"


@dataclass(frozen=True)
class MeasurementModel:
    """A sensor model (the scenario's [measurement] table); lengths in the scenario's unit."""

    model: str = "position"
    sigma_position: float = 0.01
    sigma_range: float = 0.01
    sigma_bearing: float = 0.02
    detection: float = 1.0

    def size(self, dim: int) -> int:
        """The length of one measurement z in R^dim."""
        return {"position": dim, "range_bearing": dim, "bearing": dim - 1}[self.model]

    def angles(self, dim: int) -> np.ndarray:
        """(size,) bool: which components of z are angles (wrapped in residuals)."""
        size = self.size(dim)
        out = np.zeros(size, dtype=bool)
        if self.model == "range_bearing":
            out[1:] = True
        elif self.model == "bearing":
            out[:] = True
        return out

    def noise_std(self, dim: int) -> np.ndarray:
        """(size,) the standard deviation of each component of z."""
        if self.model == "position":
            return np.full(dim, self.sigma_position)
        bearings = np.full(dim - 1, self.sigma_bearing)
        return bearings if self.model == "bearing" else np.concatenate(([self.sigma_range], bearings))

    def noise_cov(self, dim: int) -> np.ndarray:
        """R (size, size), diagonal."""
        return np.diag(self.noise_std(dim) ** 2)

    def predict(self, rel: np.ndarray) -> np.ndarray:
        """h(rel) (..., size): the noiseless measurement of offsets rel (..., d)."""
        rel = np.asarray(rel, dtype=float)
        if self.model == "position":
            return rel.copy()
        parts = [] if self.model == "bearing" else [np.linalg.norm(rel, axis=-1)]
        parts.append(np.arctan2(rel[..., 1], rel[..., 0]))
        if rel.shape[-1] == 3:
            parts.append(np.arctan2(rel[..., 2], np.hypot(rel[..., 0], rel[..., 1])))
        return np.stack(parts, axis=-1)

    def jacobian(self, rel: np.ndarray) -> np.ndarray:
        """H = dh/d(target position) (..., size, d) at offsets rel (..., d); the derivative with
        respect to the sensor's position is -H."""
        rel = np.asarray(rel, dtype=float)
        d = rel.shape[-1]
        if self.model == "position":
            return np.broadcast_to(np.eye(d), rel.shape[:-1] + (d, d)).copy()
        x, y = rel[..., 0], rel[..., 1]
        rho_xy2 = x * x + y * y
        rows = []
        if self.model == "range_bearing":
            rows.append(rel / np.linalg.norm(rel, axis=-1)[..., None])
        az = np.stack([-y / rho_xy2, x / rho_xy2] + ([np.zeros_like(x)] if d == 3 else []), axis=-1)
        rows.append(az)
        if d == 3:
            z = rel[..., 2]
            rho2 = rho_xy2 + z * z
            rho_xy = np.sqrt(rho_xy2)
            rows.append(np.stack([-x * z / (rho2 * rho_xy), -y * z / (rho2 * rho_xy), rho_xy / rho2], axis=-1))
        return np.stack(rows, axis=-2)

    def residual(self, z: np.ndarray, zhat: np.ndarray) -> np.ndarray:
        """z - zhat with angle components wrapped to [-pi, pi)."""
        r = np.asarray(z, dtype=float) - np.asarray(zhat, dtype=float)
        mask = self.angles(r.shape[-1] if self.model != "bearing" else r.shape[-1] + 1)
        return np.where(mask, wrap(r), r)

    def information(self, rel: np.ndarray) -> np.ndarray:
        """H^T R^-1 H (..., d, d): the Fisher information one measurement gives about the
        target's position, at offsets rel (..., d)."""
        rel = np.asarray(rel, dtype=float)
        d = rel.shape[-1]
        if self.model == "position":
            return np.broadcast_to(np.eye(d) / self.sigma_position**2, rel.shape[:-1] + (d, d)).copy()
        h = self.jacobian(rel)
        w = 1.0 / self.noise_std(d) ** 2
        return np.einsum("...ki,k,...kj->...ij", h, w, h)

    def sample(self, rel: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy measurement (..., size) of offsets rel (..., d), angles wrapped."""
        rel = np.asarray(rel, dtype=float)
        d = rel.shape[-1]
        z = self.predict(rel) + self.noise_std(d) * rng.standard_normal(rel.shape[:-1] + (self.size(d),))
        mask = self.angles(d)
        return np.where(mask, wrap(z), z)


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def sensor_rng(seed: int, agent_id: int, step: int) -> np.random.Generator:
    """The noise of agent `agent_id`'s measurements at step `step` of a run with `seed`."""
    return np.random.default_rng((int(seed), int(agent_id), int(step), 0x5E05))


def observe(model: MeasurementModel, pose: np.ndarray, targets: np.ndarray, band: tuple[float, float, float],
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """What a sensor at `pose` (d,) measures of `targets` (m, d) (the truth, read from the
    world-sim in simulation): the indices of the targets measured (inside the band
    (standoff, tolerance_low, tolerance_high) and detected) and their measurements (k, size).
    The draws are made for every target, in order, so one target's detection does not shift
    another's noise."""
    targets = np.asarray(targets, dtype=float).reshape(-1, len(pose))
    rel = targets - np.asarray(pose, dtype=float)[None, :]
    detected = rng.random(len(targets)) < model.detection
    z = model.sample(rel, rng)
    seen = in_band(np.linalg.norm(rel, axis=1), *band) & detected
    idx = np.flatnonzero(seen)
    return idx, z[idx]
