"""Estimation views (issue #15): the 2σ covariance ellipses (R²) and ellipsoids (R³), the
estimates and the measurements in /scene; `swarm plot`'s estimation panels; `swarm log info`
and replay on the new channels.

The logs are written by the real WorldNode (its StepLog and Recorder), the real agents and
their sensors on the in-process bus; the coordinator's part is played by ``Scripted``,
which publishes waypoints, a report and TargetEstimates of known covariance each step (the
filter itself, coordinator/estimation.py, comes from another branch; the end-to-end
`swarm sim` test at the end runs once it can be imported).
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import subprocess
import sys
import threading
from collections import defaultdict
from pathlib import Path

import jsonschema
import matplotlib.image as mpimg
import numpy as np
import pytest

from swarm import protocol as P
from swarm.agent import AgentLink, AgentNode
from swarm.bus import LocalBus, close_all
from swarm.scenario import Scenario, parse_scenario
from swarm.sensor import Sensor
from worldsim import foxglove, logtools
from worldsim.node import WorldNode
from worldsim.plots import build_figure, plot_log, series_from_log
from worldsim.recorder import SCENE_TOPIC, Recorder
from worldsim.replay import replay
from worldsim.viewer import measurement_segments

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = foxglove.official_schema("foxglove.SceneUpdate")
T0 = 1_800_000_000_000_000_000
RUN = "est"
STEPS = 15
PLAIN_IDS = ["agents", "targets", "visibility", "network", "sensing_band"]
ESTIMATION_IDS = PLAIN_IDS + ["estimates", "covariance", "measurements"]
TRACKED_FROM = (1, 3, 1, 3, 6)  # the step each target's first fix comes (scripted filter)


def scenario(dim: int, model: str | None, steps: int = STEPS) -> Scenario:
    """fig6 (R²) or fig3 (R³) cut to ``steps``, with sensors of ``model`` (None: plain)."""
    text = (ROOT / "scenarios" / ("fig6.toml" if dim == 2 else "fig3.toml")).read_text()
    text = re.sub(r"^steps = \d+", f"steps = {steps}", text, flags=re.M)
    if model is not None:
        text += (f'\n[measurement]\nmodel = "{model}"\n\n'
                 "[estimation]\nprocess_noise = 0.0001\ninitial_sigma = 0.05\n")
    return parse_scenario(text, f"est-{dim}d-{model}")


def rotation(dim: int, angle: float, tilt: float = 0.0) -> np.ndarray:
    """A rotation by ``angle`` about z (R³: then by ``tilt`` about x)."""
    c, s = math.cos(angle), math.sin(angle)
    if dim == 2:
        return np.array([[c, -s], [s, c]])
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    ct, st = math.cos(tilt), math.sin(tilt)
    return np.array([[1.0, 0.0, 0.0], [0.0, ct, -st], [0.0, st, ct]]) @ rz


def scripted_covariance(k: int, j: int, dim: int) -> np.ndarray:
    """The scripted filter's position covariance of target j at step k: distinct axes."""
    sigma = np.array([0.012, 0.004, 0.007][:dim]) / (1.0 + 0.1 * k)
    r = rotation(dim, 0.4 + 0.3 * j + 0.05 * k, 0.5 + 0.1 * j)
    return r @ np.diag(sigma**2) @ r.T


class Scripted:
    """The coordinator's part on the bus: step k's waypoints (a small circle about each
    agent's pose), report, and (estimating) TargetEstimates = truth + a known offset, with
    ``scripted_covariance``; target j is tracked from step TRACKED_FROM[j]. It reads the truth
    (TargetStates) only to make estimates of known error."""

    def __init__(self, bus: LocalBus, sc: Scenario, run: str) -> None:
        self.bus, self.sc, self.run = bus, sc, run
        self.poses: dict[tuple[int, int], tuple[float, ...]] = {}
        self.truth: dict[int, np.ndarray] = {}
        self.subs = [bus.subscribe(P.all_poses_key(run), self._pose),
                     bus.subscribe(P.targets_key(run), self._targets)]
        self.pubs = {i: bus.publisher(P.waypoint_key(run, i)) for i in range(sc.n_agents)}
        self.report_pub = bus.publisher(P.report_key(run))
        self.estimates_pub = bus.publisher(P.estimates_key(run))
        self.estimates: dict[int, P.TargetEstimates] = {}

    def _pose(self, _key: str, data: bytes) -> None:
        pose = P.decode(data, P.AgentPose)
        self.poses[pose.step, pose.agent_id] = pose.position

    def _targets(self, _key: str, data: bytes) -> None:
        msg = P.decode(data, P.TargetStates)
        self.truth[msg.step] = np.asarray(msg.positions, dtype=float)

    def step(self, k: int) -> None:
        sc, d = self.sc, self.sc.dim
        t_ns = T0 + k * int(round(sc.dt * 1e9))
        ids = tuple(range(sc.n_agents))
        wps = np.array([self.poses[k, i] for i in ids])
        wps[:, 0] += 0.003 * np.cos(0.5 * k + np.arange(len(ids)))
        wps[:, 1] += 0.003 * np.sin(0.5 * k + np.arange(len(ids)))
        for i, row in zip(ids, wps):
            self.pubs[i].put(P.Waypoint(i, k, t_ns, tuple(row)).encode())
        if sc.estimating:
            truth = self.truth[k]
            m = len(truth)
            tracked = tuple(k >= TRACKED_FROM[j] for j in range(m))
            offset = 0.002 * np.stack([np.cos(np.arange(m) + k), np.sin(np.arange(m) - k)]
                                      + ([np.full(m, 0.5)] if d == 3 else []), axis=1)
            positions = np.where(np.array(tracked)[:, None], truth + offset, 0.0)
            covs = []
            for j in range(m):
                full = np.zeros((2 * d, 2 * d))
                if tracked[j]:
                    full[:d, :d] = scripted_covariance(k, j, d)
                    full[d:, d:] = 0.02**2 * np.eye(d)
                covs.append(tuple(full.ravel()))
            est = P.TargetEstimates(k, t_ns, tracked, positions, np.zeros((m, d)), tuple(covs))
            self.estimates[k] = est
            self.estimates_pub.put(est.encode())
        report = P.StepReport(k, t_ns, "optimal", lambda2_visibility=0.3, solve_ms=1.0,
                              guarantees=(("coverage", k % 5 != 4),), agents=ids, waypoints=wps)
        self.report_pub.put(report.encode())

    def close(self) -> None:
        close_all(self.subs)


def record_run(path: Path, sc: Scenario) -> tuple[Scripted, WorldNode]:
    """A lockstep run on the in-process bus, recorded by the world-sim to ``path``."""
    bus = LocalBus()
    rec = Recorder(path, scenario_text=sc.text, scenario_name=sc.name, run=RUN, clock="sim",
                   start_ns=T0).open()
    world = WorldNode(bus, sc, RUN, "lockstep", threading.Event(), rec, T0)
    coordinator = Scripted(bus, sc, RUN)
    sensor = Sensor.of(sc)
    links = [AgentLink(AgentNode(i, tuple(float(v) for v in p), float(speed), sc.dt, sensor=sensor), bus, RUN)
             for i, (p, speed) in enumerate(zip(sc.initial_agent_positions(), sc.agent_speeds()))]
    try:
        world.publish_state()
        bus.drain()
        for k in range(sc.steps):
            coordinator.step(k)
            bus.drain()
            assert world.poll(k), f"step {k} did not end"
            bus.drain()
        world.finish()
        bus.drain()
    finally:
        for link in links:
            link.close()
        coordinator.close()
        world.close()
        rec.close()
    return coordinator, world


@pytest.fixture(scope="module", params=[(2, "bearing"), (3, "range_bearing"), (2, "position")],
                ids=["R2-bearing", "R3-range_bearing", "R2-position"])
def est_log(request, tmp_path_factory):
    dim, model = request.param
    sc = scenario(dim, model)
    path = tmp_path_factory.mktemp(f"est{dim}{model}") / "run.mcap"
    coordinator, world = record_run(path, sc)
    return path, sc, coordinator.estimates, world.truths


@pytest.fixture(scope="module")
def plain_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("plain") / "run.mcap"
    record_run(path, scenario(2, None))
    return path


def raw_messages(path: Path) -> dict[type, list]:
    """The log's decoded bus messages by type, in log order."""
    out: dict[type, list] = defaultdict(list)
    for msg in logtools.iter_messages(path):
        if msg.message_encoding == "msgpack":
            decoded = P.decode(msg.data)
            out[type(decoded)].append(decoded)
    return out


def scenes(path: Path) -> list[dict]:
    return [json.loads(m.data) for m in logtools.iter_messages(path, {SCENE_TOPIC})]


def quaternion_matrix(q) -> np.ndarray:
    """The rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def xyz(point: dict) -> np.ndarray:
    return np.array([point["x"], point["y"], point["z"]])


# --------------------------------------------------------------------------- ellipse maths
def test_2d_ellipse_of_a_known_covariance():
    angle = math.radians(30.0)
    r = rotation(2, angle)
    cov = r @ np.diag([0.03**2, 0.01**2]) @ r.T
    semi, axes = foxglove.covariance_axes(cov[None])
    np.testing.assert_allclose(semi[0], [0.06, 0.02], rtol=1e-9)  # 2σ: twice the std devs
    major = axes[0][:, 0] * np.sign(axes[0][0, 0])
    np.testing.assert_allclose(major, [math.cos(angle), math.sin(angle)], atol=1e-12)
    assert np.linalg.det(axes[0]) == pytest.approx(1.0)
    q = foxglove.rotation_quaternions(axes)[0]
    assert q[0] == q[1] == 0.0  # a rotation about z
    assert math.degrees(2 * math.atan2(q[2], q[3])) % 180.0 == pytest.approx(30.0)
    centre = np.array([0.4, -0.2])
    pts = foxglove.ellipse_points(centre[None], cov[None])[0]
    rel = pts - centre
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", rel, np.linalg.inv(cov), rel), 4.0, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1).max(), 0.06, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1).min(), 0.02, rtol=1e-2)


def test_3d_ellipsoid_of_a_known_covariance():
    r = rotation(3, 0.7, 1.1)
    sigma = np.array([0.02, 0.05, 0.01])
    cov = r @ np.diag(sigma**2) @ r.T
    semi, axes = foxglove.covariance_axes(np.stack([cov, np.diag([1.0, 9.0, 4.0])]))
    np.testing.assert_allclose(semi, [[0.10, 0.04, 0.02], [6.0, 4.0, 2.0]], rtol=1e-9)
    order = [1, 0, 2]  # largest first
    for i, column in enumerate(order):
        assert abs(axes[0][:, i] @ r[:, column]) == pytest.approx(1.0)
    quats = foxglove.rotation_quaternions(axes)
    for q, s, c in zip(quats, semi, (cov, np.diag([1.0, 9.0, 4.0]))):
        assert np.linalg.norm(q) == pytest.approx(1.0) and q[3] >= 0
        rq = quaternion_matrix(q)
        # the ellipsoid Foxglove draws (pose orientation q, diameters 2 semi) is {x: x^T (4P)^-1 x <= 1}
        np.testing.assert_allclose(rq @ np.diag(s**2) @ rq.T, 4.0 * c, atol=1e-12)


def test_quaternions_of_any_rotation_including_half_turns():
    rng = np.random.default_rng(3)
    rots = []
    for _ in range(200):
        qr, _r = np.linalg.qr(rng.standard_normal((3, 3)))
        rots.append(qr * np.sign(np.linalg.det(qr)))
    for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -1, 0], [0, 1, -1], [1, -1, 1]):
        u = np.array(axis, dtype=float) / np.linalg.norm(axis)
        rots.append(2 * np.outer(u, u) - np.eye(3))  # a half turn about u: w = 0
    rots += [np.eye(3), np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=float)]
    rots = np.array(rots)
    quats = foxglove.rotation_quaternions(rots)
    for q, r in zip(quats, rots):
        np.testing.assert_allclose(quaternion_matrix(q), r, atol=1e-12)


def test_a_flat_covariance_gives_a_flat_ellipse_and_bad_ones_raise():
    u = np.array([0.6, 0.8])
    flat = 1e-4 * np.outer(u, u) - 1e-20 * np.eye(2)  # one bearing's information: rank one (round-off < 0)
    semi, axes = foxglove.covariance_axes(flat[None])
    np.testing.assert_allclose(semi[0], [0.02, 0.0], atol=1e-12)
    assert abs(axes[0][:, 0] @ u) == pytest.approx(1.0)
    kind, prims = foxglove.covariance_primitives(np.zeros((1, 2)), flat[None], 0.001)
    assert kind == "lines" and "nan" not in prims[0].lower()
    with pytest.raises(ValueError, match="finite"):
        foxglove.covariance_axes(np.full((1, 2, 2), np.nan))
    with pytest.raises(ValueError, match="shape"):
        foxglove.covariance_axes(np.eye(4))


# --------------------------------------------------------------------------- the scene
def test_scene_shows_ellipses_of_tracked_targets_estimates_and_measurements(est_log):
    path, sc, estimates, _ = est_log
    d = sc.dim
    validator = jsonschema.validators.validator_for(SCHEMA)(SCHEMA)
    raw = raw_messages(path)
    readings: dict[int, list[P.Measurement]] = defaultdict(list)
    for msg in raw[P.Measurement]:
        readings[msg.step].append(msg)
    truth = {msg.step: np.asarray(msg.positions) for msg in raw[P.TargetStates]}
    logged = {msg.step: msg for msg in raw[P.TargetEstimates]}
    assert sorted(logged) == list(range(STEPS)) and logged == estimates
    seen = scenes(path)
    assert len(seen) == STEPS
    r_hi = sc.sensing.standoff + sc.sensing.tolerance_high
    rays = 0
    for scene in seen:
        validator.validate(scene)
        entities = {e["id"]: e for e in scene["entities"]}
        assert [e["id"] for e in scene["entities"]] == ESTIMATION_IDS
        k = int(entities["estimates"]["metadata"][0]["value"])
        est = logged[k]
        tracked = np.flatnonzero(est.tracked)
        assert len(tracked) == sum(k >= f for f in TRACKED_FROM[:sc.n_targets])
        positions = np.asarray(est.positions)
        covs = np.asarray(est.covariances).reshape(-1, 2 * d, 2 * d)[:, :d, :d]
        marks = entities["estimates"]["spheres"]
        assert len(marks) == len(tracked)
        for mark, j in zip(marks, tracked):
            np.testing.assert_allclose(xyz(mark["pose"]["position"])[:d], positions[j], atol=1e-6)
        error_lines = entities["estimates"]["lines"]
        if len(tracked):
            ends = np.array([xyz(p)[:d] for p in error_lines[0]["points"]]).reshape(-1, 2, d)
            np.testing.assert_allclose(ends[:, 0], positions[tracked], atol=1e-6)
            np.testing.assert_allclose(ends[:, 1], truth[k][tracked], atol=1e-6)
        else:
            assert error_lines == []
        if d == 2:
            loops = entities["covariance"]["lines"]
            assert not entities["covariance"]["spheres"] and len(loops) == len(tracked)
            for loop, j in zip(loops, tracked):
                assert loop["type"] == 1 and len(loop["points"]) == foxglove.ELLIPSE_POINTS
                rel = np.array([xyz(p)[:2] for p in loop["points"]]) - positions[j]
                maha = np.einsum("ni,ij,nj->n", rel, np.linalg.inv(covs[j]), rel)
                np.testing.assert_allclose(maha, 4.0, rtol=1e-3)  # on the 2σ ellipse
        else:
            shells = entities["covariance"]["spheres"]
            assert not entities["covariance"]["lines"] and len(shells) == len(tracked)
            for shell, j in zip(shells, tracked):
                np.testing.assert_allclose(xyz(shell["pose"]["position"]), positions[j], atol=1e-6)
                o = shell["pose"]["orientation"]
                rq = quaternion_matrix([o["x"], o["y"], o["z"], o["w"]])
                semi = xyz(shell["size"]) / 2.0
                np.testing.assert_allclose(rq @ np.diag(semi**2) @ rq.T, 4.0 * covs[j], atol=1e-9)
                assert shell["color"]["a"] < 1.0  # translucent: the estimate shows through
        # measurements: one segment per reading, from where the agent measured
        mine = sorted(readings[k], key=lambda m: m.agent_id)
        count = sum(len(m.values) for m in mine)
        rays += count
        lines = entities["measurements"]["lines"]
        segs = (np.array([xyz(p)[:d] for p in lines[0]["points"]]).reshape(-1, 2, d) if lines
                else np.zeros((0, 2, d)))
        assert len(segs) == count
        starts = [m.position for m in mine for _ in m.values]
        np.testing.assert_allclose(segs[:, 0], np.reshape(starts, (-1, d)), atol=1e-6)
        lengths = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
        points = entities["measurements"]["spheres"]
        if sc.measurement.model == "bearing":
            np.testing.assert_allclose(lengths, r_hi, rtol=1e-5)
            assert points == []
        else:
            if sc.measurement.model == "range_bearing":
                ranges = [z[0] for m in mine for z in m.values]
            else:
                ranges = [np.linalg.norm(z) for m in mine for z in m.values]
            np.testing.assert_allclose(lengths, ranges, rtol=1e-4)
            assert len(points) == count
    assert rays > 0  # the agents saw the targets: the test checked segments


def test_measurement_rays_point_along_the_bearing():
    origin = (0.1, 0.2)
    meas = [P.Measurement(0, 3, 0, origin, "bearing", (0, 1), ((math.pi / 2,), (-math.pi,)))]
    starts, ends, points = measurement_segments(meas, 2, 0.5)
    np.testing.assert_allclose(starts, [origin, origin])
    np.testing.assert_allclose(ends, [[0.1, 0.7], [-0.4, 0.2]], atol=1e-12)
    assert points.shape == (0, 2)
    origin3 = (0.0, 0.0, 1.0)
    meas3 = [P.Measurement(1, 3, 0, origin3, "range_bearing", (0,), ((2.0, 0.0, math.pi / 6),))]
    starts, ends, points = measurement_segments(meas3, 3, 0.5)
    np.testing.assert_allclose(ends, [[2.0 * math.cos(math.pi / 6), 0.0, 1.0 + 1.0]], atol=1e-12)
    np.testing.assert_allclose(points, ends)


def test_plain_run_scene_is_the_five_entities(plain_log):
    validator = jsonschema.validators.validator_for(SCHEMA)(SCHEMA)
    seen = scenes(plain_log)
    assert len(seen) == STEPS
    for scene in seen:
        validator.validate(scene)
        assert [e["id"] for e in scene["entities"]] == PLAIN_IDS
    raw = raw_messages(plain_log)
    assert not raw[P.Measurement] and not raw[P.TargetEstimates] and not raw[P.TruthReport]


def test_an_estimation_step_without_estimates_empties_the_entities():
    agents, targets = np.zeros((2, 2)), np.ones((1, 2))
    scene = foxglove.scene_update(2, 5, agents, targets, None, None, None, 0.01,
                                  foxglove.EstimationScene.empty(2))
    jsonschema.validators.validator_for(SCHEMA)(SCHEMA).validate(scene)
    entities = {e["id"]: e for e in scene["entities"]}
    assert [e["id"] for e in scene["entities"]] == ESTIMATION_IDS
    assert entities["estimates"]["spheres"] == [] and entities["covariance"]["lines"] == []
    assert entities["measurements"]["lines"] == [] and entities["measurements"]["spheres"] == []
    plain = foxglove.scene_update(2, 5, agents, targets, None, None, None, 0.01)
    assert [e["id"] for e in plain["entities"]] == PLAIN_IDS


# --------------------------------------------------------------------------- swarm plot
def _lines(ax) -> dict[str, np.ndarray]:
    return {line.get_label(): np.asarray(line.get_ydata(), dtype=float) for line in ax.lines}


def test_plot_of_an_estimation_log_has_the_estimation_panels(tmp_path, est_log):
    path, sc, _, truths = est_log
    series = series_from_log(path)
    assert series.estimating
    fig = build_figure(series)
    axes = {ax.get_title(): ax for ax in fig.axes}
    err = next(ax for t, ax in axes.items() if t.startswith("estimation error"))
    trace = axes["tr P_pos per target"]
    nees = axes[f"position NEES (dof {sc.dim})"]
    cover = next(ax for t, ax in axes.items() if t.startswith("coverage held"))
    assert "trajectories" in axes and "algebraic connectivity per step" in axes
    steps = sorted(truths)
    first = min(TRACKED_FROM[:sc.n_targets])
    assert list(err.lines[0].get_xdata()) == list(range(first, STEPS))  # from the first fix on

    def truth_series(field, j):
        return np.array([np.nan if getattr(truths[k], field)[j] is None else getattr(truths[k], field)[j]
                         for k in steps if k >= first])
    solid = [ln for ln in err.lines if ln.get_linestyle() == "-"]
    dashed = [ln for ln in err.lines if ln.get_linestyle() == "--"]
    assert len(solid) == len(dashed) == sc.n_targets
    for j in range(sc.n_targets):
        # the error the plot computes from TargetEstimates and TargetStates is the world-sim's
        np.testing.assert_allclose(solid[j].get_ydata(), truth_series("estimate_error", j), rtol=1e-9)
        np.testing.assert_allclose(dashed[j].get_ydata(), 2 * np.sqrt(truth_series("trace_covariance", j)),
                                   rtol=1e-9)
        np.testing.assert_allclose(trace.lines[j].get_ydata(), truth_series("trace_covariance", j), rtol=1e-9)
        np.testing.assert_allclose(_lines(nees)[f"target {j}"], truth_series("nees", j), rtol=1e-6)
    assert err.get_yscale() == trace.get_yscale() == nees.get_yscale() == "log"
    held_truth = sum(t.coverage for t in truths.values())
    assert cover.get_title() == (f"coverage held: coordinator {sum(k % 5 != 4 for k in range(STEPS))}/{STEPS}, "
                                 f"truth {held_truth}/{STEPS}")
    labels = {line.get_label() for line in fig.axes[0].lines}
    assert "estimates" in labels  # the estimated tracks on the trajectories
    out = tmp_path / "est.png"
    plot_log(path, out, width_px=1200, height_px=900, dpi=100)
    assert mpimg.imread(out).shape[:2] == (900, 1200)


def test_plot_of_a_plain_log_is_the_figure_it_was(plain_log):
    series = series_from_log(plain_log)
    assert not series.estimating
    fig = build_figure(series)
    assert [ax.get_title() for ax in fig.axes] == ["trajectories", "algebraic connectivity per step", ""]
    assert fig.axes[2].get_ylabel() == "solve time (ms)"
    assert "estimates" not in {line.get_label() for line in fig.axes[0].lines}


# --------------------------------------------------------------------------- swarm log, replay
def test_log_info_lists_and_decodes_the_estimation_channels(est_log, capsys):
    path, sc, _, _ = est_log
    info = logtools.log_info(path)
    kinds = {c["topic"]: c["message_type"] for c in info["channels"]}
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert kinds[P.estimates_key(RUN)] == "TargetEstimates" and counts[P.estimates_key(RUN)] == STEPS
    assert kinds[P.truth_key(RUN)] == "TruthReport" and counts[P.truth_key(RUN)] == STEPS
    for i in range(sc.n_agents):
        assert kinds[P.measurement_key(RUN, i)] == "Measurement"
        # one per agent and step, and one from the final poses (targets(STEPS) came too)
        assert counts[P.measurement_key(RUN, i)] == STEPS + 1
    assert kinds[SCENE_TOPIC] == ""
    readings = (STEPS + 1) * sc.n_agents
    assert info["message_types"]["Measurement"] == readings
    text = logtools.format_info(info)
    assert f"estimation run ({sc.measurement.model} sensors): {readings} Measurement, " \
           f"{STEPS} TargetEstimates, {STEPS} TruthReport" in text
    assert re.search(rf"\b{STEPS + 1}\s+{re.escape(P.measurement_key(RUN, 0))}\s+\(json\) \[swarmtrack\.Measurement\] Measurement$", text, re.M)
    assert logtools.main(["info", "--json", str(path)]) == 0
    assert json.loads(capsys.readouterr().out)["message_types"]["TruthReport"] == STEPS
    decoded = 0
    for msg in logtools.iter_messages(path):
        if msg.message_encoding == "msgpack":
            assert type(P.decode(msg.data)).__name__ == kinds[msg.topic]
            decoded += 1
    assert decoded == sum(info["message_types"].values())


def test_log_info_of_a_plain_log_names_no_estimation(plain_log):
    text = logtools.format_info(logtools.log_info(plain_log))
    assert "estimation run" not in text and "by message type: AgentPose" in text


def test_replay_republishes_the_estimation_channels_byte_for_byte(est_log):
    path = est_log[0]
    now = [0.0]
    got = []
    replay(lambda k, d: got.append((k, d)), path, rate=1000.0, clock=lambda: now[0],
           sleep=lambda s: now.__setitem__(0, now[0] + s))
    recorded = [(m.topic, m.data) for m in logtools.iter_messages(path) if m.message_encoding == "msgpack"]
    assert got == recorded
    assert {k for k, _ in got} >= {P.estimates_key(RUN), P.truth_key(RUN), P.measurement_key(RUN, 0)}


# --------------------------------------------------------------------------- end to end
def _has_filter() -> bool:
    """coordinator.estimation imports from this repository (an editable install elsewhere
    may resolve a module this checkout lacks to another tree's copy: that does not count)."""
    spec = importlib.util.find_spec("coordinator.estimation")
    return spec is not None and spec.origin is not None and Path(spec.origin).resolve().is_relative_to(ROOT)


HAS_FILTER = _has_filter()


@pytest.mark.skipif(not HAS_FILTER, reason="the coordinator's filter (coordinator/estimation.py, branch "
                                           "i15-ekf) is not on this branch: no estimation run to record")
def test_swarm_sim_of_an_estimation_scenario_is_viewed_and_plotted(tmp_path):
    sc_file = tmp_path / "est-fig6.toml"
    sc_file.write_text(scenario(2, "bearing", steps=10).text)
    log = tmp_path / "run.mcap"
    cli = [sys.executable, "-m", "swarm.run.cli"]
    res = subprocess.run([*cli, "sim", str(sc_file), "--log", str(log)], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    seen = scenes(log)
    assert len(seen) == 10
    validator = jsonschema.validators.validator_for(SCHEMA)(SCHEMA)
    tracked_somewhere = 0
    for scene in seen:
        validator.validate(scene)
        assert [e["id"] for e in scene["entities"]] == ESTIMATION_IDS
        tracked_somewhere += len({e["id"]: e for e in scene["entities"]}["covariance"]["lines"])
    assert tracked_somewhere > 0
    fig = build_figure(series_from_log(log))
    assert any(ax.get_title().startswith("estimation error") for ax in fig.axes)
    out = tmp_path / "fig.png"
    res = subprocess.run([*cli, "plot", str(log), "-o", str(out)], capture_output=True, text=True, timeout=120,
                         cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert mpimg.imread(out).shape[:2] == (1000, 1600)
    res = subprocess.run([*cli, "log", "info", str(log)], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert res.returncode == 0 and "estimation run (bearing sensors)" in res.stdout
