"""coordinator/estimation.py: the filter per target against filterpy, its initialisation rules,
its consistency (NEES), its errors. Real code throughout: the sequences are drawn with
swarm.measurement's models and a seeded rng; the reference is one filterpy
ExtendedKalmanFilter per target with its own predict and update (R evaluated at the predicted
state, as the R^3 angles' R depends on the offset), started by an independent
re-implementation (plain loops) of the module's initialisation rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import block_diag

from coordinator.estimation import PARALLEL_DEG, TargetFilter, nees
from swarm.measurement import MeasurementModel
from swarm.scenario import EstimationSpec

filterpy = pytest.importorskip("filterpy")
from filterpy.common import Q_continuous_white_noise  # noqa: E402
from filterpy.kalman import ExtendedKalmanFilter  # noqa: E402

CASES = [(model, dim) for model in ("position", "range_bearing", "bearing") for dim in (2, 3)]
SPEC = EstimationSpec(process_noise=0.05, initial_sigma=0.3)
TIMES = np.cumsum([0.0, 0.1, 0.1, 0.0, 0.25, 0.1, 0.1, 0.1, 0.5, 0.1, 0.1, 0.1, 0.1, 1.5, 0.1, 0.1])


# -- an independent reference -------------------------------------------------------------------
def line_of_sight(b: np.ndarray) -> np.ndarray:
    """Unit vector of a bearing [az] or [az, el] (spherical angles written out)."""
    if len(b) == 1:
        return np.array([math.cos(b[0]), math.sin(b[0])])
    az, el = b
    return np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])


def fix(model: str, sensor: np.ndarray, z: np.ndarray) -> np.ndarray:
    return sensor + (z if model == "position" else z[0] * line_of_sight(z[1:]))


def crossing(p1, b1, p2, b2):
    """The least-squares point of two bearing lines, or None when the pair is not usable
    (lines within PARALLEL_DEG of parallel, or the point behind either sensor)."""
    u1, u2 = line_of_sight(b1), line_of_sight(b2)
    angle = math.degrees(math.acos(min(1.0, abs(float(u1 @ u2)))))
    if angle <= PARALLEL_DEG:
        return None
    (t1, t2), *_ = np.linalg.lstsq(np.stack([u1, -u2], axis=1), p2 - p1, rcond=None)
    if t1 <= 0 or t2 <= 0:
        return None
    return 0.5 * (p1 + t1 * u1 + p2 + t2 * u2)


def wrapped(model: MeasurementModel, dim: int):
    angles = model.angles(dim)

    def residual(a, b):
        r = (np.asarray(a) - np.asarray(b)).reshape(-1, len(angles))
        r[:, angles] = np.arctan2(np.sin(r[:, angles]), np.cos(r[:, angles]))
        return r.reshape(-1, 1)
    return residual


class Reference:
    """One filterpy EKF per target; the init rules written as loops."""

    def __init__(self, model: MeasurementModel, spec: EstimationSpec, dim: int, m: int, pending_s: float = 1.0):
        self.model, self.spec, self.dim, self.pending_s = model, spec, dim, pending_s
        self.ekfs: list[ExtendedKalmanFilter | None] = [None] * m
        self.pending: list[list] = [[] for _ in range(m)]
        self.t = None
        self.k = 0  # the step count: a pending bearing is (time, sensor, z, (step, row))

    def start(self, j, pos):
        d = self.dim
        ekf = ExtendedKalmanFilter(dim_x=2 * d, dim_z=self.model.size(d))
        ekf.x = np.concatenate([pos, np.zeros(d)]).reshape(-1, 1)
        ekf.P = self.spec.initial_sigma**2 * np.eye(2 * d)
        self.ekfs[j] = ekf

    def step(self, t, sensors, targets, z):
        d, mdl = self.dim, self.model
        if self.t is not None and t > self.t:
            dt = t - self.t
            for ekf in filter(None, self.ekfs):
                ekf.F = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
                ekf.Q = Q_continuous_white_noise(2, dt, self.spec.process_noise, block_size=d, order_by_dim=False)
                ekf.predict()
        self.t = t
        self.k += 1
        for j in range(len(self.ekfs)):
            rows = [i for i in range(len(targets)) if targets[i] == j]
            if self.ekfs[j] is None:
                if mdl.model != "bearing":
                    if not rows:
                        continue
                    self.start(j, fix(mdl.model, sensors[rows[0]], z[rows[0]]))
                    rows = rows[1:]
                else:
                    pend = [p for p in self.pending[j] if p[0] >= t - self.pending_s]
                    pend += [(t, sensors[i], z[i], (self.k, i)) for i in rows]
                    self.pending[j] = pend
                    found = None
                    for b in range(len(pend)):
                        for a in range(b):
                            pos = crossing(pend[a][1], pend[a][2], pend[b][1], pend[b][2])
                            if pos is not None:
                                found = (a, b, pos)
                                break
                        if found:
                            break
                    if not found:
                        continue
                    a, b, pos = found
                    self.start(j, pos)
                    self.pending[j] = []
                    rows = [i for i in rows if (self.k, i) not in (pend[a][3], pend[b][3])]
            if not rows:
                continue
            s_rows = sensors[rows]

            def jac(x, s_rows=s_rows):
                h = mdl.jacobian(x[:d, 0] - s_rows).reshape(-1, d)
                return np.hstack([h, np.zeros_like(h)])

            def hx(x, s_rows=s_rows):
                return mdl.predict(x[:d, 0] - s_rows).reshape(-1, 1)

            # R at the predicted state (in R^3 the azimuth's std depends on the offset), block-diagonal
            r = block_diag(*mdl.noise_cov(d, self.ekfs[j].x[:d, 0] - s_rows))
            self.ekfs[j].update(z[rows].reshape(-1, 1), jac, hx, R=r, residual=wrapped(mdl, d))


def record(model: MeasurementModel, dim: int, seed: int, m: int = 4, n: int = 5, times=TIMES):
    """Measurement steps (t, sensors, targets, z) of moving targets by moving sensors, in
    agent-id order; each target is missed at random, the last one is first seen at step 4."""
    rng = np.random.default_rng(seed)
    o0, vel = rng.uniform(-1, 1, (m, dim)), 0.3 * rng.standard_normal((m, dim))
    ring = np.zeros((n, dim))
    ring[:, :2] = 3 * np.stack([np.cos(2 * np.pi * np.arange(n) / n), np.sin(2 * np.pi * np.arange(n) / n)], 1)
    if dim == 3:
        ring[:, 2] = rng.uniform(-1, 1, n)
    steps = []
    for k, t in enumerate(times):
        agents = ring + 0.2 * t * rng.standard_normal((n, dim))
        truth = o0 + t * vel
        rows = [(a, j) for a in range(n) for j in range(m) if rng.random() < 0.6 and (j < m - 1 or k >= 4)]
        a_ix = np.array([a for a, _ in rows], dtype=int)
        targets = np.array([j for _, j in rows], dtype=int)
        sensors = agents[a_ix].reshape(-1, dim)
        z = model.sample(truth[targets] - sensors, rng).reshape(len(rows), model.size(dim))
        steps.append((float(t), sensors, targets, z))
    return steps


# -- the sensor model: isotropic angular noise in R^3 ------------------------------------------------
def offsets_3d(rng, n=200):
    """Random R^3 offsets at every elevation, and some at or next to the azimuth's pole
    (rho_xy / r from 0 to 1e-3), straight above and below."""
    rel = rng.normal(size=(n, 3)) * rng.uniform(0.05, 3.0, (n, 1))
    near = rng.normal(size=(40, 3))
    near[:, :2] *= np.logspace(-16, -3, 40)[:, None] * rng.choice([0.0, 1.0], (40, 1), p=[0.25, 0.75])
    return np.concatenate([rel, near, [[0.0, 0.0, 0.3], [0.0, 0.0, -2.0]]])


@pytest.mark.parametrize("name", ["bearing", "range_bearing"])
def test_r3_angle_information_is_isotropic_on_the_sphere(name):
    """(a) In R^3 the two angles' information is (I - u u^T) / (sigma^2 r^2) at every offset,
    the pole included (finite there, of rank 2 for the angles), the planner's the same; it is
    H^T R^-1 H with R = noise_cov(3, rel) (the azimuth's std sigma / cos(elevation)) wherever
    the azimuth is defined; no NaN from noise_std, noise_cov, information, sample."""
    from coordinator.information import measurement_derivatives, measurement_information

    sb, sr = 0.03, 0.05
    mdl = MeasurementModel(model=name, sigma_bearing=sb, sigma_range=sr)
    rng = np.random.default_rng(15)
    rel = offsets_3d(rng)
    r = np.linalg.norm(rel, axis=1)
    u = rel / r[:, None]
    uu = u[:, :, None] * u[:, None, :]
    want = (np.eye(3) - uu) / (sb * r)[:, None, None] ** 2
    if name == "range_bearing":
        want = want + uu / sr**2
    scale = np.abs(want).max(axis=(1, 2))[:, None, None]
    for got in (mdl.information(rel), measurement_information(mdl, rel), measurement_derivatives(mdl, rel)[0]):
        assert np.isfinite(got).all()
        np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-12)
    assert np.isfinite(measurement_derivatives(mdl, rel)[1]).all()
    std, cov = mdl.noise_std(3, rel), mdl.noise_cov(3, rel)
    assert std.shape == (len(rel), 3 if name == "range_bearing" else 2) and cov.shape == std.shape + std.shape[-1:]
    assert np.isfinite(std).all() and np.isfinite(cov).all() and np.isfinite(mdl.sample(rel, rng)).all()
    np.testing.assert_array_equal(cov, np.stack([np.diag(s * s) for s in std]))
    az = 0 if name == "bearing" else 1
    cos_el = np.hypot(rel[:, 0], rel[:, 1]) / r
    np.testing.assert_allclose(std[:, az], sb / np.maximum(cos_el, 1e-9), rtol=1e-12)
    np.testing.assert_array_equal(np.delete(std, az, axis=1), np.broadcast_to(np.delete(mdl.noise_std(3), az),
                                                                                (len(rel), std.shape[1] - 1)))
    off = cos_el > 1e-6                                       # the azimuth defined: H^T R^-1 H
    h = mdl.jacobian(rel[off])
    fisher = np.einsum("pki,pkl,plj->pij", h, np.linalg.inv(cov[off]), h)
    np.testing.assert_allclose(fisher / scale[off], want[off] / scale[off], rtol=0, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(mdl.information(rel[-2:]))[:, 1:] > 0)   # on the pole: both angles inform


@pytest.mark.parametrize("name", ["bearing", "range_bearing"])
@pytest.mark.parametrize("elevation_deg", [0.0, 60.0, 80.0, -84.0])
def test_r3_sampled_azimuth_noise_has_std_sigma_over_cos_elevation(name, elevation_deg):
    """(b) The truth's azimuth noise at elevation el has the std sigma / cos(el) (the R the
    filter assumes), the elevation's sigma, the range's sigma_range: 40000 draws, each std
    within 3 % (its standard error is 0.35 %; a factor 2, or the old constant sigma at 60
    degrees and up, is far outside)."""
    sb, sr = 0.02, 0.01
    mdl = MeasurementModel(model=name, sigma_bearing=sb, sigma_range=sr)
    el, az = math.radians(elevation_deg), 0.7
    rel = 0.4 * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    n = 40000
    z = mdl.sample(np.broadcast_to(rel, (n, 3)), np.random.default_rng(3))
    err = mdl.residual(z, np.broadcast_to(mdl.predict(rel), z.shape))
    want = ([sr] if name == "range_bearing" else []) + [sb / math.cos(el), sb]
    np.testing.assert_allclose(err.std(axis=0), want, rtol=0.03)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * np.array(want) / math.sqrt(n)), err.mean(axis=0)
    np.testing.assert_allclose(mdl.noise_std(3, rel), want, rtol=1e-12)


@pytest.mark.parametrize("name", ["position", "range_bearing", "bearing"])
def test_r2_sensor_model_is_unchanged(name):
    """(c) R^2 keeps its constant diagonal R (its one azimuth is isotropic already): noise_std
    and noise_cov at any offsets are the nominal ones, the information is H^T R^-1 H with the
    nominal R, and a sample is h(rel) + nominal std x the same standard normals, bit for bit."""
    mdl = MeasurementModel(model=name, sigma_position=0.05, sigma_range=0.04, sigma_bearing=0.03)
    rng = np.random.default_rng(4)
    rel = rng.normal(size=(50, 2))
    nominal = {"position": [0.05, 0.05], "range_bearing": [0.04, 0.03], "bearing": [0.03]}[name]
    np.testing.assert_array_equal(mdl.noise_std(2), nominal)
    np.testing.assert_array_equal(mdl.noise_cov(2), np.diag(np.square(nominal)))
    np.testing.assert_array_equal(mdl.noise_std(2, rel), np.broadcast_to(nominal, (50, len(nominal))))
    np.testing.assert_array_equal(mdl.noise_cov(2, rel), np.broadcast_to(np.diag(np.square(nominal)),
                                                                         (50, len(nominal), len(nominal))))
    h = mdl.jacobian(rel)
    np.testing.assert_array_equal(mdl.information(rel),
                                  np.einsum("pki,k,pkj->pij", h, 1.0 / np.square(nominal), h))
    noise = np.random.default_rng(5).standard_normal((50, len(nominal)))
    z = mdl.predict(rel) + np.array(nominal) * noise
    z = np.where(mdl.angles(2), (z + np.pi) % (2 * np.pi) - np.pi, z)
    np.testing.assert_array_equal(mdl.sample(rel, np.random.default_rng(5)), z)


# -- against filterpy ------------------------------------------------------------------------------
@pytest.mark.parametrize("name,dim", CASES)
@pytest.mark.parametrize("seed", [1, 2])
def test_agrees_with_filterpy_at_every_step(name, dim, seed):
    mdl = MeasurementModel(model=name, sigma_position=0.05, sigma_range=0.05, sigma_bearing=0.03)
    m = 4
    ours, ref = TargetFilter(mdl, SPEC, dim, m), Reference(mdl, SPEC, dim, m)
    updated = 0
    for t, sensors, targets, z in record(mdl, dim, seed, m):
        ours.step(t, sensors, targets, z)
        ref.step(t, sensors, targets, z)
        assert ours.t_s == t
        np.testing.assert_array_equal(ours.cov, ours.cov.transpose(0, 2, 1))    # symmetrised
        assert ours.tracked.tolist() == [e is not None for e in ref.ekfs]
        for j, ekf in enumerate(ref.ekfs):
            if ekf is None:
                assert not ours.mean[j].any() and not ours.cov[j].any()
                continue
            np.testing.assert_allclose(ours.mean[j], ekf.x[:, 0], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(ours.cov[j], ekf.P, rtol=1e-9, atol=1e-12 * SPEC.initial_sigma**2)
            updated += 1
    assert ours.tracked.all() and updated > 30
    np.testing.assert_array_equal(ours.positions(), ours.mean[:, :dim])
    np.testing.assert_array_equal(ours.position_cov(), ours.cov[:, :dim, :dim])


def test_same_inputs_same_bytes():
    mdl = MeasurementModel(model="bearing")
    runs = []
    for _ in range(2):
        f = TargetFilter(mdl, SPEC, 3, 4)
        for step in record(mdl, 3, 7):
            f.step(*step)
        runs.append(f.mean.tobytes() + f.cov.tobytes() + f.tracked.tobytes())
    assert runs[0] == runs[1]


@pytest.mark.parametrize("dim", [2, 3])
def test_predicted_position_cov_is_the_next_prior(dim):
    mdl = MeasurementModel(model="range_bearing")
    f = TargetFilter(mdl, SPEC, dim, 4)
    for step in record(mdl, dim, 3)[:6]:
        f.step(*step)
    dt = 0.37
    pred = f.predicted_position_cov(dt)
    fm = np.block([[np.eye(dim), dt * np.eye(dim)], [np.zeros((dim, dim)), np.eye(dim)]])
    q = Q_continuous_white_noise(2, dt, SPEC.process_noise, block_size=dim, order_by_dim=False)
    for j in range(4):
        want = (fm @ f.cov[j] @ fm.T + q)[:dim, :dim] if f.tracked[j] else np.zeros((dim, dim))
        np.testing.assert_allclose(pred[j], want, rtol=1e-12, atol=1e-15)
    f.step(f.t_s + dt, np.zeros((0, dim)), np.zeros(0, dtype=int), np.zeros((0, dim)))
    np.testing.assert_allclose(f.position_cov(), pred, rtol=1e-12, atol=1e-15)


# -- initialisation --------------------------------------------------------------------------------
def test_position_fix_then_the_rest_update_it():
    s, sig = SPEC.initial_sigma, 0.1
    mdl = MeasurementModel(model="position", sigma_position=sig)
    f = TargetFilter(mdl, SPEC, 2, 2)
    sensors = np.array([[0.0, 0.0], [1.0, 1.0], [5.0, 5.0]])
    z = np.array([[1.0, 2.0], [0.5, 0.5], [-1.0, 0.0]])
    f.step(0.0, sensors, np.array([0, 0, 1]), z)
    p1, p2 = sensors[0] + z[0], sensors[1] + z[1]          # the first fix starts it, the second updates it
    w = s * s / (s * s + sig * sig)
    np.testing.assert_allclose(f.mean[0], np.concatenate([p1 + w * (p2 - p1), [0, 0]]), rtol=1e-12)
    np.testing.assert_allclose(f.cov[0], np.diag([w * sig * sig] * 2 + [s * s] * 2), rtol=1e-12)
    np.testing.assert_array_equal(f.mean[1], [4.0, 5.0, 0.0, 0.0])  # one fix: exactly the fix
    np.testing.assert_array_equal(f.cov[1], s * s * np.eye(4))
    g = TargetFilter(mdl, SPEC, 2, 2)                        # the order given decides the fix
    g.step(0.0, sensors[[1, 0, 2]], np.array([0, 0, 1]), z[[1, 0, 2]])
    np.testing.assert_allclose(g.mean[0, :2], p2 + w * (p1 - p2), rtol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_range_bearing_fix(dim):
    mdl = MeasurementModel(model="range_bearing")
    f = TargetFilter(mdl, SPEC, dim, 3)
    sensor = np.array([1.0, -2.0, 0.5][:dim])
    target = np.array([-0.5, 1.5, 2.0][:dim])
    z = mdl.predict(target - sensor)[None]
    f.step(2.0, sensor[None], np.array([1]), z)
    assert f.tracked.tolist() == [False, True, False]
    np.testing.assert_allclose(f.positions()[1], target, rtol=1e-12)
    assert not f.mean[1, dim:].any()
    np.testing.assert_array_equal(f.cov[1], SPEC.initial_sigma**2 * np.eye(2 * dim))
    assert not f.mean[[0, 2]].any() and not f.cov[[0, 2]].any()


def bearings_of(target, sensors, dim):
    return MeasurementModel(model="bearing").predict(target - np.asarray(sensors, dtype=float))


@pytest.mark.parametrize("dim", [2, 3])
def test_two_bearings_cross_at_the_target_and_the_third_updates(dim):
    mdl = MeasurementModel(model="bearing")
    target = np.array([1.0, 1.0, 0.7][:dim])
    sensors = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 3.0, 1.0]])[:, :dim]
    z = bearings_of(target, sensors, dim)
    z[2] += 0.05                                              # the third disagrees a little
    f = TargetFilter(mdl, SPEC, dim, 1)
    f.step(0.0, sensors, np.zeros(3, dtype=int), z)
    assert f.tracked[0]
    ref = Reference(mdl, SPEC, dim, 1)
    ref.step(0.0, sensors, np.zeros(3, dtype=int), z)
    np.testing.assert_allclose(f.mean[0], ref.ekfs[0].x[:, 0], rtol=1e-10)
    np.testing.assert_allclose(f.cov[0], ref.ekfs[0].P, rtol=1e-10, atol=1e-15)
    g = TargetFilter(mdl, SPEC, dim, 1)                      # the pair alone: the crossing itself
    g.step(0.0, sensors[:2], np.zeros(2, dtype=int), z[:2])
    np.testing.assert_allclose(g.positions()[0], target, atol=1e-12)
    assert not np.allclose(f.positions()[0], target, atol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_near_parallel_bearings_wait_for_a_better_one(dim):
    mdl = MeasurementModel(model="bearing")
    target = np.array([0.0, 10.0, 1.0][:dim])
    close = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])[:, :dim]    # about 1.7 degrees apart
    f = TargetFilter(mdl, SPEC, dim, 2)
    z = bearings_of(target, close, dim) + np.array([0.0, 0.004])[:, None]
    f.step(0.0, close, np.array([1, 1]), z)
    assert not f.tracked.any() and not f.mean.any()
    far = np.array([[6.0, 9.0, 1.5][:dim]])
    f.step(0.1, far, np.array([1]), bearings_of(target, far, dim))
    assert f.tracked.tolist() == [False, True]
    want = crossing(close[0], z[0], far[0], bearings_of(target, far, dim)[0])    # the earliest partner
    np.testing.assert_allclose(f.positions()[1], want, atol=1e-12)
    other = crossing(close[1], z[1], far[0], bearings_of(target, far, dim)[0])
    assert np.linalg.norm(want - other) > 1e-3


@pytest.mark.parametrize("az, starts", [
    ((np.pi / 4, 3 * np.pi / 4), True),           # they cross at (1, 1), in front of both
    ((-3 * np.pi / 4, -np.pi / 4), False),        # the lines cross at (1, 1), behind both
    ((np.pi / 4, -np.pi / 4), False),             # at (1, 1), behind the second sensor only
])
def test_rays_must_cross_in_front_of_both_sensors(az, starts):
    f = TargetFilter(MeasurementModel(model="bearing"), SPEC, 2, 1)
    f.step(0.0, np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([0, 0]), np.array(az)[:, None])
    assert f.tracked[0] == starts
    if starts:
        np.testing.assert_allclose(f.positions()[0], [1.0, 1.0], atol=1e-12)


def test_stale_pending_bearings_are_dropped():
    mdl = MeasurementModel(model="bearing")
    target = np.array([1.0, 1.0])
    a, b = np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]])
    f = TargetFilter(mdl, SPEC, 2, 1, pending_s=1.0)
    f.step(0.0, a, np.array([0]), bearings_of(target, a, 2))
    f.step(1.5, b, np.array([0]), bearings_of(target, b, 2))  # the first is 1.5 s old: gone
    assert not f.tracked[0]
    f.step(2.0, a, np.array([0]), bearings_of(target, a, 2))  # the second is 0.5 s old: a pair
    assert f.tracked[0]
    np.testing.assert_allclose(f.positions()[0], target, atol=1e-12)
    g = TargetFilter(mdl, SPEC, 2, 1, pending_s=1.0)
    g.step(0.0, a, np.array([0]), bearings_of(target, a, 2))
    g.step(1.0, b, np.array([0]), bearings_of(target, b, 2))  # exactly pending_s old: kept
    assert g.tracked[0]


def test_untracked_targets_keep_zeros_through_predicts():
    mdl = MeasurementModel(model="position")
    f = TargetFilter(mdl, SPEC, 2, 3)
    f.step(0.0, np.zeros((1, 2)), np.array([1]), np.ones((1, 2)))
    f.step(0.5, np.zeros((0, 2)), np.zeros(0, dtype=int), np.zeros((0, 2)))
    assert f.tracked.tolist() == [False, True, False]
    assert not f.cov[[0, 2]].any() and not f.mean[[0, 2]].any()
    assert not f.predicted_position_cov(0.2)[[0, 2]].any()
    assert f.cov[1, 0, 0] > SPEC.initial_sigma**2            # predicted: grew


def test_a_target_on_its_sensor_is_skipped_not_nan():
    mdl = MeasurementModel(model="bearing")
    f = TargetFilter(mdl, SPEC, 3, 1)
    target = np.array([1.0, 1.0, 0.5])
    sensors = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    f.step(0.0, sensors, np.array([0, 0]), bearings_of(target, sensors, 3))
    at = f.positions()[:1]
    above = at + np.array([[0.0, 0.0, 1.0]])                  # straight above: azimuth undefined
    f.step(0.0, np.vstack([at, above, sensors[:1]]), np.array([0, 0, 0]), np.zeros((3, 2)) + 0.3)
    assert f.skipped == 2 and np.isfinite(f.mean).all() and np.isfinite(f.cov).all()


# -- consistency -------------------------------------------------------------------------------------
Q_TRUE, SIGMA, SIGMA_BEARING = 0.01, 0.1, 0.03


def mean_nees(name, dim, wrong=None, seeds=range(20), steps=80, burn_in=30, dt=0.1):
    """The average NEES over its degrees of freedom, of the position (d) and of the whole
    state (2d), over seeds and the steps after burn_in, for targets that truly move as the
    filter's model says (white acceleration of density Q_TRUE), each seen by 4 sensors every
    step. wrong: "q/10", "q*10", "R/10", "R*10" gives the filter that much of a wrong model."""
    k = 1.0 if wrong is None else (math.sqrt(10) if wrong[1] == "*" else 1 / math.sqrt(10))
    kq, kr = (k, 1.0) if wrong and wrong[0] == "q" else (1.0, k)
    truth_model = MeasurementModel(model=name, sigma_position=SIGMA, sigma_range=SIGMA, sigma_bearing=SIGMA_BEARING)
    spec = EstimationSpec(process_noise=Q_TRUE, initial_sigma=0.1)
    mdl = MeasurementModel(model=name, sigma_position=SIGMA * kr, sigma_range=SIGMA * kr,
                           sigma_bearing=SIGMA_BEARING * kr)
    m, d = 3, dim
    fm = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
    qc = np.linalg.cholesky(Q_continuous_white_noise(2, dt, Q_TRUE, block_size=d, order_by_dim=False))
    sensors = 4 * np.array([[1, 0, 0.5], [0, 1, -0.5], [-1, 0, 0.25], [0, -1, 0]])[:, :d]
    rows_s, rows_t = np.repeat(sensors, m, 0), np.tile(np.arange(m), len(sensors))
    pos, state, count = 0.0, 0.0, 0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        x = np.concatenate([rng.uniform(-0.5, 0.5, (m, d)), spec.initial_sigma * rng.standard_normal((m, d))], 1)
        f = TargetFilter(mdl, EstimationSpec(Q_TRUE * kq * kq, spec.initial_sigma), d, m)
        for step in range(steps):
            if step:
                x = x @ fm.T + rng.standard_normal((m, 2 * d)) @ qc.T
            f.step(step * dt, rows_s, rows_t, truth_model.sample(x[rows_t, :d] - rows_s, rng))
            if step >= burn_in:
                pos += nees(f.positions(), f.position_cov(), x[:, :d]).sum()
                state += nees(f.mean, f.cov, x).sum()
                count += m
    return pos / count / d, state / count / (2 * d)


NEES_BAND = (0.75, 1.33)  # the average NEES over its degrees of freedom


@pytest.mark.parametrize("name,dim", CASES)
def test_nees_is_near_its_degrees_of_freedom(name, dim):
    pos, state = mean_nees(name, dim)
    assert NEES_BAND[0] < pos < NEES_BAND[1] and NEES_BAND[0] < state < NEES_BAND[1], (pos, state)


@pytest.mark.parametrize("name,dim", [("position", 2), ("range_bearing", 3), ("bearing", 2)])
@pytest.mark.parametrize("wrong", ["q/10", "q*10", "R/10", "R*10"])
def test_the_nees_band_catches_a_filter_off_by_ten(name, dim, wrong):
    pos, state = mean_nees(name, dim, wrong)
    assert not NEES_BAND[0] < state < NEES_BAND[1], (pos, state)


# -- bad input --------------------------------------------------------------------------------------
def tracked_filter():
    mdl = MeasurementModel(model="range_bearing")
    f = TargetFilter(mdl, SPEC, 2, 3)
    f.step(0.0, np.zeros((2, 2)), np.array([0, 1]), np.array([[1.0, 0.1], [2.0, 0.2]]))
    return f


GOOD = (np.zeros((2, 2)), np.array([0, 2]), np.array([[1.0, 0.1], [2.0, 0.2]]))


@pytest.mark.parametrize("t_s,sensors,targets,z,match", [
    (1.0, np.zeros((2, 3)), GOOD[1], GOOD[2], r"^sensors: expected shape \(2, 2\)"),
    (1.0, np.zeros(2), GOOD[1], GOOD[2], r"^sensors: expected shape"),
    (1.0, GOOD[0], GOOD[1], np.zeros((2, 3)), r"^z: expected shape \(2, 2\) for the range_bearing"),
    (1.0, GOOD[0], GOOD[1], np.zeros((3, 2)), r"^z: expected shape"),
    (1.0, GOOD[0], np.array([[0, 2]]), GOOD[2], r"^targets: expected a \(k,\) array of integer"),
    (1.0, GOOD[0], np.array([0.0, 2.0]), GOOD[2], r"^targets: expected a \(k,\) array of integer"),
    (1.0, GOOD[0], np.array([0, 3]), GOOD[2], r"^targets: expected indices in \[0, 3\)"),
    (1.0, GOOD[0], np.array([-1, 0]), GOOD[2], r"^targets: expected indices in \[0, 3\)"),
    (1.0, np.array([[0.0, np.nan], [0, 0]]), GOOD[1], GOOD[2], r"^sensors: expected finite values.*row 0"),
    (1.0, GOOD[0], GOOD[1], np.array([[1.0, 0.1], [np.inf, 0.2]]), r"^z: expected finite values.*row 1"),
    (1.0, GOOD[0], GOOD[1], [["a", "b"], ["c", "d"]], r"^sensors, z: expected arrays of numbers"),
    (float("nan"), *GOOD, r"^t_s: expected a finite number"),
    ("1.0", *GOOD, r"^t_s: expected a finite number"),
    (-0.5, *GOOD, r"^t_s: expected a time >= the filter's time 0.0"),
])
def test_bad_input_raises_naming_the_argument_and_changes_nothing(t_s, sensors, targets, z, match):
    f = tracked_filter()
    before = (f.mean.tobytes(), f.cov.tobytes(), f.tracked.tobytes(), f.t_s)
    with pytest.raises(ValueError, match=match):
        f.step(t_s, sensors, targets, z)
    assert (f.mean.tobytes(), f.cov.tobytes(), f.tracked.tobytes(), f.t_s) == before
    f.step(1.0, *GOOD)                                       # and it still works
    assert f.tracked.all() and np.isfinite(f.cov).all()


def test_bad_construction_and_nees_inputs():
    mdl = MeasurementModel()
    with pytest.raises(ValueError, match="^dim: expected 2 or 3"):
        TargetFilter(mdl, SPEC, 4, 1)
    with pytest.raises(ValueError, match="^n_targets: expected an integer >= 0"):
        TargetFilter(mdl, SPEC, 2, -1)
    with pytest.raises(ValueError, match="^spec.initial_sigma: expected a finite number > 0"):
        TargetFilter(mdl, EstimationSpec(initial_sigma=0.0), 2, 1)
    with pytest.raises(ValueError, match="^dt: expected a finite number of seconds >= 0"):
        TargetFilter(mdl, SPEC, 2, 1).predicted_position_cov(-1.0)
    e, c = np.zeros((2, 2)), np.stack([np.eye(2)] * 2)
    assert nees(e + [[1.0, 0.0], [0.0, 2.0]], 0.5 * c, e).tolist() == [2.0, 8.0]
    with pytest.raises(ValueError, match="^truth: expected shape"):
        nees(e, c, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="^cov: expected shape"):
        nees(e, c[:, :1], e)
    with pytest.raises(ValueError, match="^cov: expected positive-definite"):
        nees(e, np.zeros((2, 2, 2)), e)
    with pytest.raises(ValueError, match="^est: expected finite"):
        nees(e + np.nan, c, e)
