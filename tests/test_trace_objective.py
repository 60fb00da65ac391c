"""The objective min_trace_covariance (issue #15): the expected information and its derivatives
(coordinator/information.py), the SDP's trace LMIs and the SOCP's linearised trace in every
backend, the ladder judging the exact sum_j tr(P+_j), every combination a scenario allows, and
the errors. Real solvers throughout."""

import itertools
import warnings
import zlib

import cvxpy as cp
import numpy as np
import pytest

from coordinator import information
from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.errors import ConfigError, InputError
from coordinator.formulation.problem import StepProblem
from coordinator.planner import Planner
from coordinator.solvers.data import Linear, StepData
from coordinator.solvers.outcome import OFF
from coordinator.solvers.socp_step import ConicStep
from coordinator.weights import target_band
from swarm.measurement import MeasurementModel
from test_fast_paths_agree import instance  # the same two-target instance

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

TRACE = "min_trace_covariance"
TIGHT = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
SENSING = dict(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free")
BEARING = MeasurementModel(model="bearing", sigma_bearing=0.02)


def config(formulation="sdp", collision=None, network=None, coverage=None, dim=2, objective=TRACE,
           measurement=BEARING, **kw):
    return PlannerConfig(
        dim=dim, dt=0.1, speeds=0.2, formulation=formulation, objective=objective,
        sensing=SensingConfig(**SENSING, agent_agent=1.0 if coverage is None else 0.0),
        network=None if network is None else NetworkConfig(0.05, 0.42, network),
        coverage=None if coverage is None else CoverageConfig(k=2, method=coverage),
        collision=None if collision is None else CollisionConfig(collision), measurement=measurement, **kw)


def two_targets(rng, dim, n=6):
    """Two targets 0.3 apart; agents in arcs at about the standoff (every target seen twice):
    test_fast_paths_agree's instance."""
    return instance(rng, dim, n)


def prior(m, dim, sigma=0.02):
    return np.stack([np.eye(dim) * sigma**2] * m)


def exact(cfg, x, o, cov):
    """sum_j tr(P+_j) at x, from the public pieces (band weights, prior, sensor model)."""
    band = target_band(x, o, cfg.sensing, gradient=False)[0]
    return information.exact_trace(x, o, band.f, information.prior_information(cov, o.shape[0], x.shape[1]),
                                   cfg.measurement)


# -- the maths ----------------------------------------------------------------------------------

MODELS = [MeasurementModel(model="position", sigma_position=0.01),
          MeasurementModel(model="range_bearing", sigma_range=0.02, sigma_bearing=0.05, detection=0.9),
          MeasurementModel(model="bearing", sigma_bearing=0.05, detection=0.8)]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.model)
@pytest.mark.parametrize("dim", [2, 3])
def test_derivatives_match_finite_differences(model, dim):
    """dI/drel, the gradient of the exact trace, the linearised information and the
    Gauss-Newton blocks against central differences (every model, R^2 and R^3)."""
    rng = np.random.default_rng(zlib.crc32(f"{model.model}{dim}".encode()))
    rel = rng.normal(size=(7, dim))
    info, dinfo = information.measurement_derivatives(model, rel)
    np.testing.assert_allclose(info, model.information(rel), rtol=1e-12)
    h = 1e-6
    for k in range(dim):
        e = np.zeros(dim)
        e[k] = h
        num = (model.information(rel + e) - model.information(rel - e)) / (2 * h)
        np.testing.assert_allclose(dinfo[:, k], num, rtol=1e-5, atol=1e-6 * np.abs(info).max())
    sensing = SensingConfig(standoff=0.3, tolerance_low=0.2, tolerance_high=0.2, gamma="scale_free")
    o = rng.normal(0.0, 0.2, (2, dim))
    x = o[rng.integers(0, 2, 6)] + rng.normal(0.0, 0.2, (6, dim))
    cov = np.stack([np.eye(dim) * 0.01, np.diag(np.arange(1.0, dim + 1)) * 0.005])
    p_inv = information.prior_information(cov, 2, dim)

    def trace_at(y):
        return information.exact_trace(y, o, target_band(y, o, sensing, gradient=False)[0].f, p_inv, model)

    ex = information.expand(x, o, target_band(x, o, sensing)[0], p_inv, model)
    assert ex.agent.size >= 3  # the instance has pairs inside the band
    assert ex.value == pytest.approx(trace_at(x), rel=1e-12)
    num = np.zeros_like(x)
    for i, k in itertools.product(range(x.shape[0]), range(dim)):
        e = np.zeros_like(x)
        e[i, k] = 1e-7
        num[i, k] = (trace_at(x + e) - trace_at(x - e)) / 2e-7
    np.testing.assert_allclose(ex.grad, num, rtol=1e-5, atol=1e-6 * np.abs(num).max())
    # J_j(dx) = J_j + sum D dx is first-order exact: its error is O(|dx|^2)
    for scale in (1e-4, 1e-5):
        dx = rng.normal(size=x.shape) * scale
        moved = information.expand(x + dx, o, target_band(x + dx, o, sensing)[0], p_inv, model).j0
        err = np.abs(ex.linear_j(dx) - moved).max() / np.abs(moved - ex.j0).max()
        assert err < 2e3 * scale, (scale, err)
    # C_i is the SDP model's curvature along agent i's own moves
    for i in np.unique(ex.agent):
        v = np.zeros_like(x)
        v[i] = rng.normal(size=dim)
        def second(t):
            return (ex.model_value(t * v, "sdp") - 2 * ex.value + ex.model_value(-t * v, "sdp")) / t**2

        richardson = (4.0 * second(1e-4) - second(2e-4)) / 3.0  # O(t^4)
        assert richardson == pytest.approx(v[i] @ ex.curv[i] @ v[i], rel=1e-5)


@pytest.mark.parametrize("model", MODELS[1:], ids=lambda m: m.model)
def test_r3_derivatives_on_and_near_the_pole_match_finite_differences(model):
    """R^3 angle models: the closed form (I - u u^T)/(sigma^2 r^2) [+ u u^T/sigma_r^2] and its
    derivative have no pole on the target's vertical: on it, next to it and at elevations up
    to 89.9 degrees they are finite and agree with central differences of model.information."""
    rng = np.random.default_rng(7)
    rel = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, -1.3], [1e-12, 0.0, 0.5], [1e-7, -2e-7, -0.2]])
    tilt = np.radians(rng.uniform(80.0, 89.9, 6)) * rng.choice([-1.0, 1.0], 6)
    az = rng.uniform(-np.pi, np.pi, 6)
    rel = np.concatenate([rel, 0.3 * np.c_[np.cos(tilt) * np.cos(az), np.cos(tilt) * np.sin(az), np.sin(tilt)]])
    info, dinfo = information.measurement_derivatives(model, rel)
    assert np.isfinite(info).all() and np.isfinite(dinfo).all()
    np.testing.assert_allclose(info, model.information(rel), rtol=1e-12, atol=1e-12 * np.abs(info).max())
    np.testing.assert_allclose(information.measurement_information(model, rel), info, rtol=1e-12,
                               atol=1e-12 * np.abs(info).max())
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        num = (model.information(rel + e) - model.information(rel - e)) / (2 * h)
        np.testing.assert_allclose(dinfo[:, k], num, rtol=1e-5, atol=1e-6 * np.abs(info).max())


def test_exact_trace_is_the_definition():
    """exact_trace against a plain loop over targets and agents."""
    rng = np.random.default_rng(5)
    cfg = config(measurement=MeasurementModel(model="range_bearing", detection=0.7))
    x, o = two_targets(rng, 2, n=6)
    cov = np.stack([np.diag([4e-4, 1e-4]), np.diag([1e-4, 9e-4])])
    f = target_band(x, o, cfg.sensing, gradient=False)[0].f
    want = 0.0
    for j in range(2):
        info = np.linalg.inv(cov[j])
        for i in range(6):
            if f[i, j] > 0:
                h = cfg.measurement.jacobian(o[j] - x[i])
                info = info + 0.7 * f[i, j] * h.T @ np.linalg.inv(cfg.measurement.noise_cov(2)) @ h
        want += np.trace(np.linalg.inv(info))
    assert exact(cfg, x, o, cov) == pytest.approx(want, rel=1e-12)
    assert exact(cfg, x, o, cov) < np.trace(cov, axis1=1, axis2=2).sum()  # the measurements inform


# -- the backends -------------------------------------------------------------------------------

def recorded(monkeypatch, cfg, x, o, cov, steps=3):
    """(backend class, [(backend, StepData)]) of every solve of `steps` planner steps."""
    planner = Planner(cfg)
    cls = type(planner.problem_for(x.shape[0], o.shape[0]))
    seen = []
    solve = cls.solve

    def spy(self, data, solver, options):
        seen.append((self, data))
        return solve(self, data, solver, options)

    monkeypatch.setattr(cls, "solve", spy)
    for _ in range(steps):
        x = planner.step(x, o, covariances=cov).waypoints
    monkeypatch.undo()
    return cls, seen


def model_cost(data, dx):
    """The normalised cost of the step dx under data.trace, evaluated from StepData alone."""
    tr = data.trace
    if not tr.lmi:
        return float(np.sum(tr.grad * dx) + 0.5 * np.einsum("ik,ikl,il->", dx, tr.curv, dx))
    j = tr.j0.copy()
    np.add.at(j, tr.target, np.einsum("pkab,pk->pab", tr.dj, dx[tr.agent]))
    return float(np.sum(tr.weight * np.trace(np.linalg.inv(j), axis1=1, axis2=2)))


@pytest.mark.parametrize("formulation", ["socp", "sdp"])
@pytest.mark.parametrize("collision,network", [(None, None), (0.06, "spanning_tree")])
@pytest.mark.parametrize("dim", [2, 3])
def test_cone_program_agrees_with_the_cvxpy_reference(monkeypatch, formulation, collision, network, dim):
    """The sparse cone program (the SOCP's linearised trace; the SDP's trace LMIs as PSD cones,
    k-coverage by sum_smallest) and the cvxpy StepProblem of the same model reach the same
    optimum to 1e-6 on the planner's own solves, and the cone's step keeps the step cones."""
    rng = np.random.default_rng(zlib.crc32(repr((formulation, collision, network, dim)).encode()))
    cfg = config(formulation, collision, network, "sum_smallest", dim)
    x, o = two_targets(rng, dim)
    cls, solves = recorded(monkeypatch, cfg, x, o, prior(2, dim))
    assert cls is ConicStep
    compared = 0
    for step, data in solves:
        assert data.trace is not None and data.trace.lmi == (formulation == "sdp")
        fast = step.solve(data, "CLARABEL", {})
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        assert fast.ok and ref.ok, (fast.status, ref.status)
        a, b = model_cost(data, fast.dx), model_cost(data, ref.dx)
        assert a == pytest.approx(b, abs=1e-6), (a, b)
        assert a < model_cost(data, np.zeros_like(fast.dx)) - 1e-3  # the solve moves: it is not the trivial optimum
        assert np.all(np.linalg.norm(fast.dx, axis=1) <= data.rho + 1e-9)
        compared += 1
    assert compared >= 3


@pytest.mark.parametrize("formulation,network,dim", [("sdp", None, 2), ("sdp", "lmi", 3), ("socp", "lmi", 2)])
def test_the_interior_point_agrees_with_the_cvxpy_reference_on_the_planners_solves(monkeypatch, formulation,
                                                                                    network, dim):
    """14 agents with an LMI (the SDP's visibility LMI, the network LMI): the planner's backend is
    the structured interior point, whose trace model (the SDP's trace LMIs as DenseLmi blocks, the
    SOCP's linearised trace as its quadratic cost) reaches the cvxpy StepProblem's optimum to 1e-6
    on the planner's own solves, without a fallback, and moves for it."""
    from coordinator.solvers.sdp_step import SdpStep

    rng = np.random.default_rng(zlib.crc32(repr((formulation, network, dim)).encode()))
    cfg = config(formulation, 0.06, network, None, dim)
    x, o = two_targets(rng, dim, n=14)
    cls, solves = recorded(monkeypatch, cfg, x, o, prior(2, dim), steps=2)
    assert cls is SdpStep
    for step, data in solves:
        assert data.trace is not None and data.trace.lmi == (formulation == "sdp")
        ours = SdpStep(step.shape)
        fast = ours.solve(data, "auto", {})
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        assert fast.ok and ref.ok and ours.fallbacks == 0, (fast.status, ref.status)
        a, b = model_cost(data, fast.dx), model_cost(data, ref.dx)
        assert a == pytest.approx(b, abs=1e-6), (a, b)
        assert a < model_cost(data, np.zeros_like(fast.dx)) - 1e-3
    assert len(solves) >= 2


@pytest.mark.parametrize("dim", [2, 3])
def test_schur_lmi_optimum_is_tr_inv_and_decreases_the_exact_trace(dim):
    """The SDP's trace LMIs (cvxpy StepProblem, per-target scaled) against an independent
    cvxpy tr_inv of the unscaled linearised information with the same step cones; the step
    decreases the exact sum tr P+."""
    rng = np.random.default_rng(11 + dim)
    cfg = config(dim=dim)
    o = np.zeros((1, dim))
    angle = np.array([0.0, 0.25, 0.5])
    x = np.zeros((3, dim))
    x[:, 0], x[:, 1] = 0.2 * np.cos(angle), 0.2 * np.sin(angle)
    if dim == 3:
        x[:, 2] = rng.normal(0.0, 0.03, 3)
    cov = prior(1, dim)
    band = target_band(x, o, cfg.sensing)[0]
    ex = information.expand(x, o, band, information.prior_information(cov, 1, dim), cfg.measurement)
    rho = np.full(3, 0.02)
    data = StepData(rho=rho, at=Linear(band.f, band.g), b_cov=OFF, trace=ex.terms("sdp"))
    planner = Planner(cfg)
    out = StepProblem(planner._shape(3, 1)).solve(data, "CLARABEL", TIGHT)
    assert out.ok, out.status
    # the independent formulation: min sum_j tr_inv(J_j(dx)), ||dx_i|| <= rho_i (one global scale s)
    s = np.trace(ex.j0[0]) / dim
    dx = cp.Variable((3, dim))
    lin = ex.j0[0] / s + sum(ex.dj[p, k] / s * dx[ex.agent[p], k] for p in range(ex.agent.size) for k in range(dim))
    ref = cp.Problem(cp.Minimize(cp.tr_inv(0.5 * (lin + lin.T))), [cp.norm(dx, 2, axis=1) <= rho])
    ref.solve(solver="CLARABEL", **TIGHT)
    assert ref.status == "optimal"
    assert ex.model_value(out.dx, "sdp") == pytest.approx(ref.value / s, rel=1e-6)
    assert ex.model_value(out.dx, "sdp") < 0.9 * ex.value  # the model promises a real decrease
    after = exact(cfg, x + out.dx, o, cov)
    assert after < ex.value, (after, ex.value)


# -- the planner --------------------------------------------------------------------------------

def anisotropy(x, o):
    """|mean_i exp(2i theta_i)| of the agents' bearings to the target: 1 when every bearing is
    parallel (one direction unobserved), 0 when they are spread (e.g. two at 90 degrees)."""
    rel = x - o[0]
    theta = np.arctan2(rel[:, 1], rel[:, 0])
    return float(np.abs(np.exp(2j * theta).mean()))


def run(planner, x, o, cov, steps):
    """Step with static targets and a fixed prior; check every promise, once held, is kept and
    every promise made is held; return (x, reports)."""
    held, reports = set(), []
    for _ in range(steps):
        plan = planner.step(x, o, covariances=cov)
        rep = plan.report
        assert np.all(np.isfinite(plan.waypoints))
        assert all(rep.guarantees[k] for k in rep.promised), rep
        assert all(rep.guarantees[k] for k in held), rep
        held |= {k for k, v in rep.guarantees.items() if v}
        reports.append(rep)
        x = plan.waypoints
    return x, reports


@pytest.mark.parametrize("formulation,method", [("sdp", "combinations"), ("sdp", "sum_smallest"),
                                                ("socp", "sum_smallest")])
def test_bearings_spread_and_beat_lambda2(formulation, method):
    """Bearing-only sensors, k = 2: from an arc of 36 degrees the trace objective spreads the
    viewing angles (the unobserved direction closes) and ends with a sum tr P+ well below the
    one max_lambda2_visibility reaches from the same start; every guarantee holds every step,
    the reported objective is the exact sum tr P+ at the waypoints and never rises."""
    o = np.zeros((1, 2))
    angle = np.radians([0.0, 12.0, 24.0, 36.0])
    x0 = 0.2 * np.c_[np.cos(angle), np.sin(angle)]
    cov = prior(1, 2)
    trace_cfg = config(formulation, coverage=method)
    x, reports = run(Planner(trace_cfg), x0, o, cov, 20)
    assert all(r.mode == "track" and r.guarantees["coverage"] for r in reports)
    values = [r.objective for r in reports]
    assert values[-1] == pytest.approx(exact(trace_cfg, x, o, cov), rel=1e-12)
    assert all(b <= a * (1 + 1e-12) for a, b in zip(values, values[1:])), values
    lam_cfg = config(formulation, coverage=method, objective="max_lambda2_visibility")
    x_lam, _ = run(Planner(lam_cfg), x0, o, cov, 20)
    ours, theirs = exact(trace_cfg, x, o, cov), exact(trace_cfg, x_lam, o, cov)
    assert ours <= 0.6 * theirs, (ours, theirs)
    assert anisotropy(x0, o) > 0.8 and anisotropy(x, o) < 0.3 < anisotropy(x_lam, o), (
        anisotropy(x0, o), anisotropy(x, o), anisotropy(x_lam, o))


def test_range_bearing_stays_at_the_standoff_and_the_ladder_rejects_bad_candidates(monkeypatch):
    """Range-bearing sensors: the trace objective keeps the agents inside the band (the band
    weight pulls them to the standoff) and a candidate whose exact trace rises is never
    taken: the ladder judges the exact objective (its model of the step is optimistic near the
    optimum, so some candidates are rejected and the trust region shrinks)."""
    cfg = config("socp", coverage="sum_smallest", measurement=MeasurementModel(model="range_bearing"))
    rng = np.random.default_rng(2)
    x, o = two_targets(rng, 2, n=6)
    cov = prior(2, 2, 0.05)
    planner = Planner(cfg)
    x, reports = run(planner, x, o, cov, 25)
    assert any("backtracked" in r.status or r.status.startswith("hold") for r in reports)
    values = [r.objective for r in reports]
    assert all(b <= a * (1 + 1e-12) for a, b in zip(values, values[1:]))
    dist = np.linalg.norm(x[:, None] - o[None], axis=2).min(axis=1)
    assert np.all(np.abs(dist - 0.2) < 0.1)


COMBOS = list(itertools.product(("sdp", "socp"), (None, 0.06), (None, "lmi", "spanning_tree"),
                                (None, "combinations", "sum_smallest"), (2, 3)))


@pytest.mark.parametrize("formulation,collision,network,coverage,dim", COMBOS)
def test_every_combination_solves_a_step(formulation, collision, network, coverage, dim):
    """Every combination a scenario allows with min_trace_covariance: the planner's backend
    exists (the sparse cone program where it applies, else cvxpy), two steps hold every
    promise with finite waypoints, and the reported objective is the exact sum tr P+ there,
    no larger than before the step."""
    rng = np.random.default_rng(zlib.crc32(repr((formulation, collision, network, coverage, dim)).encode()))
    cfg = config(formulation, collision, network, coverage, dim, max_backtracks=2)
    x, o = two_targets(rng, dim)
    cov = prior(2, dim)
    planner = Planner(cfg)
    cone = network != "lmi" and (coverage is not None or formulation == "socp")  # combinations: k = 2, cones
    assert planner.backend(6, 2) == ("cone" if cone else "cvxpy")
    before = exact(cfg, x, o, cov)
    for _ in range(2):
        plan = planner.step(x, o, covariances=cov)
        rep = plan.report
        assert np.all(np.isfinite(plan.waypoints))
        assert rep.mode == "track" and rep.promised and all(rep.guarantees[k] for k in rep.promised), rep
        assert rep.objective == pytest.approx(exact(cfg, plan.waypoints, o, cov), rel=1e-12)
        assert rep.objective <= before * (1 + 1e-12)
        before, x = rep.objective, plan.waypoints
    assert rep.status.startswith("optimal") or rep.status == "converged", rep.status


def test_large_socp_team_with_every_constraint():
    """150 agents, the large-full constraints (collision, spanning tree, k = 2): the cone
    program, every guarantee every step."""
    from coordinator.bench import instance

    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.2, formulation="socp", objective=TRACE,
                        sensing=SensingConfig(**SENSING, agent_agent=1.0),
                        network=NetworkConfig(0.1, 0.6, "spanning_tree"), coverage=CoverageConfig(2, "sum_smallest"),
                        collision=CollisionConfig(0.01), measurement=BEARING)
    x, o = instance(150, 3, 2, 0)
    planner = Planner(cfg)
    assert planner.backend(150, 3) == "cone"
    x, reports = run(planner, x, o, prior(3, 2), 4)
    assert reports[-1].objective < reports[0].objective


def test_no_exception_and_finite_plans_on_hard_instances():
    """Random small teams in every model, dimension and combination, with coincident agents,
    agents on a target's vertical (the azimuth's pole in R^3), detection down to 0.05 and priors
    from 1e-8 to 1e2: the planner never raises and every plan and objective is finite."""
    rng = np.random.default_rng(123)
    for _ in range(60):
        dim, n, m = int(rng.choice([2, 3])), int(rng.integers(2, 7)), int(rng.integers(1, 3))
        network, coverage = rng.choice([None, "lmi", "spanning_tree"]), rng.choice([None, "combinations", "sum_smallest"])
        cfg = config(str(rng.choice(["sdp", "socp"])), rng.choice([None, 0.02]), network, coverage, dim,
                     measurement=MeasurementModel(model=str(rng.choice(["position", "range_bearing", "bearing"])),
                                                  detection=float(rng.uniform(0.05, 1.0))))
        o = rng.normal(0.0, 0.2, (m, dim))
        x = o[rng.integers(0, m, n)] + rng.normal(0.0, 0.2, (n, dim)) * rng.choice([0.0, 0.01, 1.0], size=(n, 1))
        if dim == 3 and rng.random() < 0.3:
            x[0] = o[0] + np.array([0.0, 0.0, 0.2])
        if rng.random() < 0.2:
            x[1] = x[0]
        cov = np.stack([np.eye(dim) * 10.0 ** rng.uniform(-8, 2) for _ in range(m)])
        planner = Planner(cfg)
        for _ in range(2):
            plan = planner.step(x, o, covariances=cov)
            assert np.all(np.isfinite(plan.waypoints)) and np.isfinite(plan.report.objective), plan.report
            x = plan.waypoints


def test_a_bearing_sensor_on_the_vertical_of_its_target_is_finite():
    """R^3 bearing: an agent straight above its target (azimuth undefined; the angular noise is
    isotropic, so its information is (I - u u^T)/(sigma^2 r^2), the horizontal plane) keeps the
    exact trace and the step finite."""
    cfg = config(dim=3)
    o = np.zeros((1, 3))
    x = np.array([[0.0, 0.0, 0.2], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]])
    cov = prior(1, 3)
    assert np.isfinite(exact(cfg, x, o, cov)) and exact(cfg, x, o, cov) < np.trace(cov[0])
    plan = Planner(cfg).step(x, o, covariances=cov)
    assert np.all(np.isfinite(plan.waypoints)) and np.isfinite(plan.report.objective)


# -- errors and plumbing ------------------------------------------------------------------------

@pytest.mark.parametrize("cov,detail", [
    (None, "got None"), (np.zeros((2, 2)), "shape"), (np.stack([np.eye(2)] * 3), "shape"),
    (np.stack([np.eye(2), np.diag([1.0, np.nan])]), "non-finite"),
    (np.stack([np.eye(2), np.array([[1.0, 0.5], [0.0, 1.0]])]), "non-symmetric"),
    (np.stack([np.eye(2), np.diag([1.0, -1e-6])]), "not positive definite"), ("abc", "got")])
def test_bad_covariances_are_a_named_input_error(cov, detail):
    x, o = two_targets(np.random.default_rng(0), 2)
    with pytest.raises(InputError, match=r"^covariances: .*" + detail):
        Planner(config()).step(x, o, covariances=cov)


def test_other_objectives_ignore_covariances():
    x, o = two_targets(np.random.default_rng(0), 2)
    plan = Planner(config(objective="max_lambda2_visibility", measurement=None)).step(x, o, covariances="ignored")
    assert np.all(np.isfinite(plan.waypoints))


def test_objective_without_a_measurement_model_is_a_one_line_config_error():
    with pytest.raises(ConfigError) as err:
        config(measurement=None)
    assert str(err.value).startswith("measurement: objective min_trace_covariance") and "\n" not in str(err.value)


def test_fast_solver_is_refused_for_the_trace():
    with pytest.raises(ConfigError, match="FAST"):
        Planner(config("socp", solver=SolverConfig("FAST")))


SCENARIO = """
name = "trace"
dim = 2
dt = 0.1
steps = 3
formulation = "socp"
objective = "min_trace_covariance"
[sensing]
standoff = 0.2
tolerance = 0.1
gamma = "scale_free"
[measurement]
model = "bearing"
sigma_bearing = 0.03
detection = 0.9
[coverage]
k = 2
method = "sum_smallest"
[agents]
speed = 0.2
positions = [[0.2, 0.0], [0.19, 0.06], [-0.2, 0.0], [-0.19, 0.06]]
[[targets]]
position = [0.0, 0.0]
"""


def test_run_planner_passes_the_scenario_model_and_the_covariances():
    """from_scenario carries [measurement] into PlannerConfig; RunPlanner.plan hands the
    covariances to the planner (required: missing is the planner's InputError)."""
    from coordinator.stepper import RunPlanner
    from swarm.scenario import parse_scenario

    sc = parse_scenario(SCENARIO)
    run_planner = RunPlanner(sc)
    assert run_planner.config.measurement == sc.measurement and sc.measurement.detection == 0.9
    x, o = sc.initial_agent_positions(), sc.initial_target_positions()
    with pytest.raises(InputError, match="covariances"):
        run_planner.plan(0, 0, (0, 1, 2, 3), x, o)
    res = run_planner.plan(0, 0, (0, 1, 2, 3), x, o, covariances=prior(1, 2))
    assert res.report.objective == pytest.approx(exact(run_planner.config, res.waypoints, o, prior(1, 2)), rel=1e-9)
    assert res.report.objective < np.trace(prior(1, 2)[0])


def test_size_guard_counts_the_trace_sdp_on_the_interior_point():
    """The trace SDP with the visibility LMI runs on the structured interior point (its trace
    LMIs as sdp_blocks.DenseLmi blocks) from 12 agents, on cvxpy + Clarabel below; a team past
    what fits in the time limit is refused in one line that names the faster settings; the same
    team with k-coverage by sum_smallest (the cone program) is accepted."""
    big = config(dim=2)
    assert Planner(big).backend(150, 3) == "sdp_ipm" and Planner(big).backend(8, 3) == "cvxpy"
    Planner(big).check_size(150, 3)
    with pytest.raises(ConfigError) as err:
        Planner(big).check_size(1000, 3)
    line = str(err.value)
    assert "\n" not in line and "objective = 'min_trace_covariance'" in line and "at most" in line
    assert "sum_smallest" in line
    Planner(config(coverage="sum_smallest")).check_size(1000, 3)
    Planner(big).check_size(20, 3)
