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
azimuth = atan2(ry, rx), elevation = atan2(rz, hypot(rx, ry)). R is diagonal:
sigma_range^2 for the range, sigma_bearing^2 for an angle, except the azimuth in R^3: its
standard deviation is sigma_bearing / cos(elevation) = sigma_bearing r / rho_xy (r = |rel|,
rho_xy = hypot(rx, ry)), so the angular error is isotropic on the sphere, as a camera's is
(DESIGN §4): one sigma_bearing in every direction across the line of sight, and the two
angles' information is H^T R^-1 H = (I - u u^T) / (sigma_bearing^2 r^2), u = rel / r, with no
pole on the vertical through the target (one sigma for both angles would make the azimuth's
information grow as 1 / rho_xy^2 there). R in R^3 therefore depends on the offset:
``noise_std(dim, rel)`` / ``noise_cov(dim, rel)``; without rel they give the nominal diagonal
(sigma_bearing for the azimuth). At the pole (rho_xy < POLE r) cos(elevation) is clamped at
POLE, so the azimuth's std is huge but finite there, and ``information`` (the closed form) is
finite. R^2: one azimuth, isotropic already, R constant.
A target inside the sensing band (swarm.visibility.in_band) is measured with probability
``detection``.

Noise is seeded per (scenario seed, agent id, step): ``sensor_rng``; the same step of the same
agent draws the same noise in `swarm sim` and in a process, whatever the message timing.

Pure leaf: numpy, swarm.visibility and swarm.measurement_spec (the models' names and sizes) only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.measurement_spec import MODELS, measurement_size  # noqa: F401 - MODELS: this module's API too
from swarm.visibility import in_band

ANGLE = "angle"
# The smallest cos(elevation) the R^3 azimuth's noise uses (its pole: a target straight above
# or below the sensor, or on it): the azimuth's std is at most sigma_bearing / POLE.
POLE = 1e-9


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
        return measurement_size(self.model, dim)

    def angles(self, dim: int) -> np.ndarray:
        """(size,) bool: which components of z are angles (wrapped in residuals)."""
        size = self.size(dim)
        out = np.zeros(size, dtype=bool)
        if self.model == "range_bearing":
            out[1:] = True
        elif self.model == "bearing":
            out[:] = True
        return out

    def noise_std(self, dim: int, rel: np.ndarray | None = None) -> np.ndarray:
        """The standard deviation of each component of z. Without rel: the nominal (size,)
        (sigma_position, sigma_range, sigma_bearing per component; in R^3 the azimuth's at the
        horizon). With offsets rel (..., d): (..., size) at those offsets, where in R^3 the
        azimuth's is sigma_bearing / cos(elevation), cos(elevation) = rho_xy / r clamped at
        POLE (the module's docstring); every other component is its nominal value."""
        if self.model == "position":
            std = np.full(dim, self.sigma_position)
        else:
            bearings = np.full(dim - 1, self.sigma_bearing)
            std = bearings if self.model == "bearing" else np.concatenate(([self.sigma_range], bearings))
        if rel is None:
            return std
        rel = np.asarray(rel, dtype=float)
        if rel.shape[-1] != dim:
            raise ValueError(f"rel: expected offsets (..., {dim}), got shape {rel.shape}")
        out = np.broadcast_to(std, rel.shape[:-1] + std.shape).copy()
        if dim == 3 and self.model != "position":
            out[..., 0 if self.model == "bearing" else 1] = self.sigma_bearing / cos_elevation(rel)
        return out

    def noise_cov(self, dim: int, rel: np.ndarray | None = None) -> np.ndarray:
        """R, diagonal: (size, size) nominal without rel; (..., size, size) at offsets rel
        (..., d) with rel (see noise_std)."""
        std = self.noise_std(dim, rel)
        if rel is None:
            return np.diag(std ** 2)
        return std[..., :, None] ** 2 * np.eye(std.shape[-1])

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
        target's position, at offsets rel (..., d). In R^3 the angles' part is the closed form
        (I - u u^T) / (sigma_bearing^2 r^2) (finite on the azimuth's pole; r = 0, a target on
        its sensor, is outside every angle model's domain), range_bearing adds
        u u^T / sigma_range^2."""
        rel = np.asarray(rel, dtype=float)
        d = rel.shape[-1]
        if self.model == "position":
            return np.broadcast_to(np.eye(d) / self.sigma_position**2, rel.shape[:-1] + (d, d)).copy()
        if d == 3:
            r2 = np.einsum("...i,...i->...", rel, rel)[..., None, None]
            outer = rel[..., :, None] * rel[..., None, :]
            info = (r2 * np.eye(3) - outer) / (self.sigma_bearing**2 * r2 * r2)
            if self.model == "range_bearing":
                info = info + outer / (self.sigma_range**2 * r2)
            return info
        h = self.jacobian(rel)
        w = 1.0 / self.noise_std(d) ** 2
        return np.einsum("...ki,k,...kj->...ij", h, w, h)

    def sample(self, rel: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy measurement (..., size) of offsets rel (..., d), angles wrapped; the noise
        has the std noise_std(d, rel) at these (the true) offsets."""
        rel = np.asarray(rel, dtype=float)
        d = rel.shape[-1]
        std = self.noise_std(d, rel) if d == 3 else self.noise_std(d)
        z = self.predict(rel) + std * rng.standard_normal(rel.shape[:-1] + (self.size(d),))
        mask = self.angles(d)
        return np.where(mask, wrap(z), z)


def cos_elevation(rel: np.ndarray) -> np.ndarray:
    """(...,) cos(elevation) = rho_xy / r of offsets rel (..., 3), clamped at POLE (also for
    rel = 0)."""
    rel = np.asarray(rel, dtype=float)
    rho_xy = np.hypot(rel[..., 0], rel[..., 1])
    r = np.hypot(rho_xy, rel[..., 2])
    return np.maximum(rho_xy / np.maximum(r, np.finfo(float).tiny), POLE)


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
