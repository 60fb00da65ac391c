"""The coordinator's filter per target (issue #15): one EKF per target, batched across targets.

Model. State x = [position (d), velocity (d)], constant velocity driven by continuous white
acceleration of spectral density q = EstimationSpec.process_noise: over dt,
F = [[I, dt I], [0, I]], Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]; dt = 0: no predict.
The measurements are swarm.measurement's (z = h(target - sensor), R diagonal, H = [H_pos, 0]).
The update stacks ALL of a target's measurements of the step into one vector (block-diagonal
R), linearised at the predicted state, angles wrapped in the residual. R is evaluated there
too: in R^3 the azimuth's std is sigma_bearing / cos(elevation) of the predicted offset
(MeasurementModel.noise_std(dim, rel): isotropic angular noise), the standard EKF with a
state-dependent R; every other R is constant. Done for every target
at once from the information sums (one bincount over all measurements):
    Y = sum H^T R^-1 H,  y = sum H^T R^-1 r                 (per target, position block)
    G = P[:, :d] (I + Y P_pp)^-1     (K = G H^T R^-1; a d x d inverse per target, no P^-1)
    x+ = x- + G y,  P+ = A P- A^T + G Y G^T,  A = I - G Y E^T,  E = [I; 0]
i.e. the stacked EKF gain K = P H^T S^-1 (K H = G Y E^T, K R K^T = G Y G^T) in Joseph form,
then symmetrised. A measurement whose linearisation is not finite (a predicted target on its
sensor, or straight above it for an angle) is skipped and counted in ``skipped``.

Initialisation ("it starts from the first fix"), prior P0 = initial_sigma^2 I (velocity:
initial_sigma per second), velocity 0:
- position / range_bearing: the target's first measurement of the step (in the given order)
  inverted to a position (sensor + z; sensor + range * unit(azimuth, elevation)); the rest
  of the step's measurements of that target then update it.
- bearing: the bearings (sensor pose + z) of an untracked target are kept pending, across
  steps, until two of them make a usable pair: the lines' angle is more than PARALLEL_DEG =
  5 degrees away from parallel (|sin| > sin 5 deg) and the closest points lie in front of
  both sensors (ray parameters > 0). The pair taken is the first to exist: the earliest
  second bearing j with a usable partner, and its earliest partner i. The target starts at
  the least-squares intersection (the midpoint of the two lines' closest points; in R^2 the
  crossing); the step's bearings other than the pair then update it, and its other pending
  bearings are dropped. A pending bearing older than ``pending_s`` seconds (default 1 s) is
  dropped (it saw the target where it no longer is).

Untracked rows of mean and cov are zeros (placeholders, never used: read ``tracked``).
Deterministic: the same calls give the same bytes. Bad input raises ValueError naming the
argument; the state is changed only after every check passed. Pure: numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.measurement import MeasurementModel
from swarm.scenario import EstimationSpec

PARALLEL_DEG = 5.0
_SIN2_PARALLEL = math.sin(math.radians(PARALLEL_DEG)) ** 2
_TWO_PI = 2.0 * math.pi


def _fail(name: str, expected: str, got: object) -> None:
    raise ValueError(f"{name}: expected {expected}, got {got}")


def unit(bearing: np.ndarray) -> np.ndarray:
    """(k, d) unit lines of sight of bearings (k, d - 1): azimuth [, elevation]."""
    az, el = bearing[:, 0], bearing[:, 1] if bearing.shape[1] == 2 else None
    c = 1.0 if el is None else np.cos(el)
    return np.stack([c * np.cos(az), c * np.sin(az)] + ([] if el is None else [np.sin(el)]), axis=1)


class TargetFilter:
    """One EKF per target, constant-velocity model, state [position (d), velocity (d)].

    tracked (m,) bool; mean (m, 2d); cov (m, 2d, 2d); t_s: the time of the estimate (None
    before the first step); skipped: measurements of the last step not linearisable."""

    def __init__(self, model: MeasurementModel, spec: EstimationSpec, dim: int, n_targets: int,
                 pending_s: float = 1.0):
        if dim not in (2, 3):
            _fail("dim", "2 or 3", dim)
        if not isinstance(n_targets, (int, np.integer)) or isinstance(n_targets, bool) or n_targets < 0:
            _fail("n_targets", "an integer >= 0", n_targets)
        if not (math.isfinite(spec.process_noise) and spec.process_noise >= 0):
            _fail("spec.process_noise", "a finite number >= 0", spec.process_noise)
        if not (math.isfinite(spec.initial_sigma) and spec.initial_sigma > 0):
            _fail("spec.initial_sigma", "a finite number > 0", spec.initial_sigma)
        if not (math.isfinite(pending_s) and pending_s >= 0):
            _fail("pending_s", "a finite number of seconds >= 0", pending_s)
        self.model, self.spec, self.dim, self.pending_s = model, spec, dim, float(pending_s)
        m, n = int(n_targets), 2 * dim
        self.size = model.size(dim)
        self.tracked = np.zeros(m, dtype=bool)
        self._all_tracked = m == 0
        self.mean = np.zeros((m, n))
        self.cov = np.zeros((m, n, n))
        self.t_s: float | None = None
        self.skipped = 0
        self._prior = spec.initial_sigma**2 * np.eye(n)
        self._w = 1.0 / model.noise_std(dim)      # whitening: rows / sigma (nominal; the R^3 azimuth's in _rows)
        self._rot = np.eye(dim, k=1) - np.eye(dim, k=-1)              # rel @ rot = (-y, x, 0)
        if dim == 3:
            self._rot[1:, 2] = self._rot[2, 1:] = 0.0
        self._eye_d, self._eye_n = np.eye(dim), np.eye(n)
        self._f_basis = np.stack([self._eye_n, np.eye(n, k=dim)]).reshape(2, n * n)      # F = I + dt S
        self._q_basis = np.stack([np.kron(b, self._eye_d) for b in (np.diag([1.0, 0.0]), 1.0 - np.eye(2),
                                                                    np.diag([0.0, 1.0]))]).reshape(3, n * n)
        self._entry = m * np.arange(dim * (dim + 1))[:, None]          # bincount bins: entry * m + target
        self._joseph = np.broadcast_to(self._eye_n, (m, n, n)).copy()  # its right columns stay I
        # pending bearings of untracked targets: sensor (p, d), z (p, size), target (p,), time (p,)
        self._pend = (np.zeros((0, dim)), np.zeros((0, self.size)), np.zeros(0, dtype=np.intp), np.zeros(0))

    # -- public reads -------------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """(m, d) the position estimates (zeros where untracked)."""
        return self.mean[:, :self.dim].copy()

    def position_cov(self) -> np.ndarray:
        """(m, d, d) the position block of the covariance (zeros where untracked)."""
        return self.cov[:, :self.dim, :self.dim].copy()

    def predicted_position_cov(self, dt: float) -> np.ndarray:
        """(m, d, d) the position block of F P F^T + Q after dt seconds (zeros where untracked)."""
        if not (isinstance(dt, (int, float, np.floating, np.integer)) and math.isfinite(dt) and dt >= 0):
            _fail("dt", "a finite number of seconds >= 0", dt)
        d, p = self.dim, self.cov
        out = p[:, :d, :d] + dt * (p[:, :d, d:] + p[:, d:, :d]) + dt * dt * p[:, d:, d:]
        out += (self.spec.process_noise * dt**3 / 3) * self._eye_d
        out[~self.tracked] = 0.0
        return out

    # -- the step -----------------------------------------------------------------------------
    def step(self, t_s: float, sensors: np.ndarray, targets: np.ndarray, z: np.ndarray) -> None:
        """Predict every tracked target to time t_s (seconds), then update with this step's
        measurements: sensors (k, d) the poses measured from, targets (k,) target indices,
        z (k, size) the measurements, in the order given. Targets not yet tracked are
        initialised here (see the module's docstring)."""
        t_s, sensors, targets, z = self._check(t_s, sensors, targets, z)
        if self.t_s is not None and t_s > self.t_s:
            self._predict(t_s - self.t_s)
        self.t_s = t_s
        if len(self._pend[2]) or not (self._all_tracked or self.tracked[targets].all()):
            use = self._initialise(t_s, sensors, targets, z)
            sensors, targets, z = sensors[use], targets[use], z[use]
        self.skipped = 0
        if len(targets):
            self._update(sensors, targets, z)                         # ends symmetrised
        else:
            self.cov = 0.5 * (self.cov + self.cov.transpose(0, 2, 1))

    def _check(self, t_s, sensors, targets, z):
        if isinstance(t_s, bool) or not isinstance(t_s, (int, float, np.floating, np.integer)) \
                or not math.isfinite(t_s):
            _fail("t_s", "a finite number of seconds", repr(t_s))
        t_s = float(t_s)
        if self.t_s is not None and t_s < self.t_s:
            _fail("t_s", f"a time >= the filter's time {self.t_s!r}", t_s)
        d, s, m = self.dim, self.size, len(self.tracked)
        try:
            sensors = np.asarray(sensors, dtype=float)
            z = np.asarray(z, dtype=float)
        except (TypeError, ValueError):
            _fail("sensors, z", "arrays of numbers", "something else")
        targets = np.asarray(targets)
        k = targets.shape[0] if targets.ndim == 1 else -1
        if k == 0:
            targets, sensors, z = np.zeros(0, np.intp), sensors.reshape(0, d), z.reshape(0, s)
        if targets.ndim != 1 or targets.dtype.kind not in "iu":
            _fail("targets", "a (k,) array of integer target indices", f"shape {targets.shape} dtype {targets.dtype}")
        if sensors.shape != (k, d):
            _fail("sensors", f"shape ({k}, {d})", sensors.shape)
        if z.shape != (k, s):
            _fail("z", f"shape ({k}, {s}) for the {self.model.model} model", z.shape)
        for name, a in (("sensors", sensors), ("z", z)):
            if not np.isfinite(a).all():
                _fail(name, "finite values", f"a non-finite entry in row {np.argwhere(~np.isfinite(a))[0, 0]}")
        if k and (targets.min() < 0 or targets.max() >= m):
            _fail("targets", f"indices in [0, {m})", f"{targets.min()}..{targets.max()}")
        return t_s, sensors, targets, z

    def _predict(self, dt: float) -> None:
        """x = F x, P = F P F^T + Q; untracked rows stay zero."""
        coef = np.array([1.0, dt, dt**3 / 3, dt**2 / 2, dt])
        n = 2 * self.dim
        f = (coef[:2] @ self._f_basis).reshape(n, n)                  # I + dt [[0, I], [0, 0]]
        q = ((self.spec.process_noise * coef[2:]) @ self._q_basis).reshape(n, n)  # q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
        ft = f.T.copy()
        self.mean, p = self.mean @ ft, f @ self.cov @ ft + q
        if not self._all_tracked:
            p[~self.tracked] = 0.0
        self.cov = p

    def _start(self, idx: np.ndarray, pos: np.ndarray) -> None:
        self.tracked[idx] = True
        self._all_tracked = bool(self.tracked.all())
        self.mean[idx] = np.concatenate([pos, np.zeros_like(pos)], axis=1)
        self.cov[idx] = self._prior

    def _initialise(self, t_s, sensors, targets, z) -> np.ndarray:
        """Start what can be started; return the mask of measurements left for the update."""
        new = ~self.tracked[targets]
        use = ~new
        if self.model.model != "bearing":
            idx = np.flatnonzero(new)
            tg, first = np.unique(targets[idx], return_index=True)
            first = idx[first]
            zf = z[first]
            rel = zf if self.model.model == "position" else zf[:, :1] * unit(zf[:, 1:])
            self._start(tg, sensors[first] + rel)
            use[idx] = True
            use[first] = False
            return use
        # bearing: pending (fresh, older first) + this step's bearings of untracked targets
        ps, pz, pt, ptime = self._pend
        keep = ptime >= t_s - self.pending_s
        idx = np.flatnonzero(new)
        ps = np.concatenate([ps[keep], sensors[idx]])
        pz = np.concatenate([pz[keep], z[idx]])
        pt = np.concatenate([pt[keep], targets[idx]])
        ptime = np.concatenate([ptime[keep], np.full(len(idx), t_s)])
        step_ix = np.concatenate([np.full(int(keep.sum()), -1), idx])
        i, j, pos = self._pairs(ps, pz, pt)
        tg = pt[j]
        self._start(tg, pos)
        started = np.zeros(len(self.tracked), dtype=bool)
        started[tg] = True
        use |= new & started[targets]
        for a in (i, j):
            use[step_ix[a][step_ix[a] >= 0]] = False
        stay = ~started[pt]
        self._pend = (ps[stay], pz[stay], pt[stay], ptime[stay])
        return use

    def _pairs(self, ps, pz, pt):
        """The first usable pair (i, j) of pending bearings per target and the intersections."""
        order = np.argsort(pt, kind="stable")
        _, start, count = np.unique(pt[order], return_index=True, return_counts=True)
        group = np.repeat(np.arange(len(start)), count)            # group of each sorted row
        rep = count[group]
        a = np.repeat(np.arange(len(order)), rep)                  # sorted row of the first
        first_of = np.cumsum(rep) - rep
        b = start[group[a]] + np.arange(len(a)) - np.repeat(first_of, rep)
        keep = b > a
        a, b = order[a[keep]], order[b[keep]]                      # pairs i < j within targets
        u = unit(pz)
        ua, ub, w0 = u[a], u[b], ps[a] - ps[b]
        c = np.einsum("ij,ij->i", ua, ub)
        da, db = np.einsum("ij,ij->i", ua, w0), np.einsum("ij,ij->i", ub, w0)
        den = 1.0 - c * c
        ok = den > _SIN2_PARALLEL
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (c * db - da) / den, (db - c * da) / den
        ok &= (ta > 0) & (tb > 0)
        a, b, ta, tb = a[ok], b[ok], ta[ok], tb[ok]
        sel = np.lexsort((a, b))                                   # by second, then first
        _, first = np.unique(pt[b[sel]], return_index=True)
        sel = sel[first]
        a, b = a[sel], b[sel]
        pos = 0.5 * (ps[a] + ta[sel, None] * u[a] + ps[b] + tb[sel, None] * u[b])
        return a, b, pos

    def _information(self, rel: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(d, d + 1, k) [H^T R^-1 H | H^T R^-1 r] of each measurement, linearised at the
        offsets rel (d, k). Measurements run along the last axis: every per-measurement number
        is one contiguous row, so each numpy call works on k numbers at once."""
        d, k, w = *rel.shape, self._w
        z = z.T                                                       # (size, k)
        if self.model.model == "position":
            out = np.zeros((d, d + 1, k))
            out[range(d), range(d)] = w[0] ** 2
            np.multiply(z - rel, w[0] ** 2, out=out[:, d])
            return out
        x, y = rel[0], rel[1]
        q2 = x * x + y * y
        if q2.min() > 0.0:
            hr = self._rows(rel, z, q2)
        else:                                                         # a target on its sensor
            with np.errstate(divide="ignore", invalid="ignore"):
                hr = self._rows(rel, z, q2)
        return np.einsum("sik,sjk->ijk", hr[:, :d], hr)              # sum over the rows of z

    def _rows(self, rel, z, q2) -> np.ndarray:
        """(size, d + 1, k) the whitened rows [H | r] / sigma of each measurement."""
        d, w = self.dim, self._w
        hr = np.empty((self.size, d + 1, rel.shape[1]))
        x, y = rel[0], rel[1]
        rho2 = q2 + rel[2] * rel[2] if d == 3 else q2
        row = 0
        if d == 3 or self.model.model == "range_bearing":
            rho = np.sqrt(rho2)
        if self.model.model == "range_bearing":
            np.multiply(rel, w[0] / rho, out=hr[0, :d])              # rel / rho
            np.multiply(z[0] - rho, w[0], out=hr[0, d])
            row = 1
        if d == 2:
            g = w[row] / q2                                          # azimuth: (-y, x) / q2
        else:                                                         # R at the linearisation point:
            rxy = np.sqrt(q2)                                         # the azimuth's 1/std is
            wa = w[row] * rxy / rho                                   # cos(elevation) / sigma
            g = w[row] / (rho * rxy)                                  # = wa / q2
        np.multiply(y, -g, out=hr[row, 0])
        np.multiply(x, g, out=hr[row, 1])
        r = hr[row:, d]                                               # the angle residuals
        np.arctan2(y, x, out=r[0])
        if d == 3:
            hr[row, 2] = 0.0
            c = w[row + 1] / rho2                                     # elevation
            e = -c * rel[2] / rxy
            np.multiply(x, e, out=hr[row + 1, 0])
            np.multiply(y, e, out=hr[row + 1, 1])
            np.multiply(rxy, c, out=hr[row + 1, 2])
            np.arctan2(rel[2], rxy, out=r[1])
        np.subtract(z[row:], r, out=r)
        r -= _TWO_PI * np.rint(r * (1 / _TWO_PI))                     # wrapped to [-pi, pi]
        if d == 2:
            r *= w[row:, None]
        else:
            r[0] *= wa
            r[1] *= w[row + 1]
        return hr

    def _update(self, sensors, targets, z) -> None:
        d, m = self.dim, len(self.tracked)
        rel = np.subtract(self.mean[targets, :d].T, sensors.T, out=np.empty((d, len(targets))))
        vals = self._information(rel, z)
        if not math.isfinite(vals.sum()):                             # a target on its sensor
            bad = ~np.isfinite(vals).all(axis=(0, 1))
            self.skipped = int(bad.sum())
            vals[:, :, bad] = 0.0
        # the sums per target: one bincount over (entry, measurement) -> (entry, target)
        acc = np.bincount((targets + self._entry).ravel(), vals.ravel(), self._entry.size * m)
        acc = acc.reshape(d, d + 1, m).transpose(2, 0, 1)
        info, y = acc[:, :, :d], acc[:, :, d:]
        p = self.cov
        b = p[:, :, :d]                                               # P E (m, 2d, d)
        g = b @ np.linalg.inv(self._eye_d + info @ p[:, :d, :d])     # the gain on y
        gi = g @ info
        a = self._joseph                                              # A = I - G Y E^T
        np.subtract(self._eye_n[:, :d], gi, out=a[:, :, :d])
        self.mean = self.mean + (g @ y)[:, :, 0]
        p = a @ p @ a.transpose(0, 2, 1) + gi @ g.transpose(0, 2, 1)  # Joseph: A P A^T + G Y G^T
        self.cov = 0.5 * (p + p.transpose(0, 2, 1))


def nees(est: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(m,) the normalised estimation error squared e^T P^-1 e, e = est - truth (m, d),
    P = cov (m, d, d) positive definite (pass tracked rows only)."""
    est, truth, cov = (np.asarray(a, dtype=float) for a in (est, truth, cov))
    if est.ndim != 2:
        _fail("est", "shape (m, d)", est.shape)
    if truth.shape != est.shape:
        _fail("truth", f"shape {est.shape}", truth.shape)
    if cov.shape != est.shape + est.shape[1:]:
        _fail("cov", f"shape {est.shape + est.shape[1:]}", cov.shape)
    for name, a in (("est", est), ("cov", cov), ("truth", truth)):
        if not np.isfinite(a).all():
            _fail(name, "finite values", "a non-finite entry")
    e = est - truth
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        _fail("cov", "positive-definite matrices", "a matrix that is not")
    return np.einsum("mi,mi->m", e, np.linalg.solve(cov, e[:, :, None])[:, :, 0])
