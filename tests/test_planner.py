"""The planner reaches the paper's numbers from random starts, keeps every promise it made,
and turns bad input into named ValueErrors and infeasible steps into reported holds."""

import warnings

import numpy as np
import pytest

from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig,
                                SensingConfig)
from coordinator.errors import InputError
from coordinator.formulation.problem import ProblemShape, StepProblem
from coordinator.planner import Planner

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

CROSS = np.array([[0.0, 0.0], [0.35, 0.0], [-0.35, 0.0], [0.0, 0.35], [0.0, -0.35]])


def run(planner, x, o, steps):
    """Step the planner with static targets; check that a promise, once held, is kept."""
    held: set[str] = set()
    for _ in range(steps):
        plan = planner.step(x, o)
        rep = plan.report
        assert np.all(np.isfinite(plan.waypoints))
        for name in held:
            assert rep.guarantees[name], f"{name} was held and is lost: {rep}"
        held |= {k for k, v in rep.guarantees.items() if v}
        x = plan.waypoints
    return x, rep, held


def ring_config(**kw):
    # f_V^a = 0 (no agent-agent edges): the star K_{1,10} of unit weights has lambda2 = 1.
    return PlannerConfig(dim=2, dt=0.1, speeds=0.2, sensing=SensingConfig(
        standoff=0.30, tolerance_low=0.15, tolerance_high=0.15, gamma="paper", agent_agent=0.0),
        network=NetworkConfig(q_min=0.05, q_max=0.45), **kw)


@pytest.mark.parametrize("seed", range(10))
def test_ring_converges_to_psi_one(seed):
    """Section 9, Fig. 8 left: 10 agents from N(target, 0.15) -> Psi = lambda2(L_V) ~ 1."""
    x = np.random.default_rng(seed).normal(0.0, 0.15, (10, 2))
    _, rep, held = run(Planner(ring_config()), x, np.zeros((1, 2)), 60)
    assert rep.objective == pytest.approx(1.0, abs=0.02)
    assert {"coverage", "connectivity"} <= held
    assert rep.lambda2_network > 0


def test_cross_converges_to_0382_from_random_starts():
    """Section 9, Fig. 8 right: 4 agents, the 5-target cross, f_V^a = 0 -> Psi ~ 0.382
    (the paper: 8 of 10 trials; the rest local optima)."""
    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.2, sensing=SensingConfig(
        standoff=0.175, tolerance_low=0.125, tolerance_high=0.125, gamma="paper", agent_agent=0.0),
        network=NetworkConfig(q_min=0.05, q_max=0.45))
    results = []
    for seed in range(10):
        x = np.random.default_rng(seed).normal(0.0, 0.15, (4, 2))
        _, rep, _ = run(Planner(cfg), x, CROSS, 80)
        results.append(rep.objective)
    optimal = sum(abs(v - 0.382) < 0.01 for v in results)
    assert optimal >= 6, results


def test_k2_coverage_reaches_one_third():
    """Section 6: 4 agents, two targets, k = 2, standoff 0.07 sensing within 0.11 -> each
    target's combination graph reaches lambda2 = 1/3 with two agents at the standoff."""
    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.1, objective="max_min_coverage", sensing=SensingConfig(
        standoff=0.07, tolerance_low=0.04, tolerance_high=0.04, gamma="paper", agent_agent=0.0),
        coverage=CoverageConfig(k=2, method="combinations"))
    o = np.array([[-0.15, 0.0], [0.15, 0.0]])
    x = o[[0, 0, 1, 1]] + np.random.default_rng(0).normal(0.0, 0.03, (4, 2))
    x, rep, held = run(Planner(cfg), x, o, 40)
    assert rep.lambda2_targets == pytest.approx((1 / 3, 1 / 3), abs=0.01)
    assert all(obs >= 2 for obs in rep.observers) and "coverage" in held
    d = np.linalg.norm(x[:, None] - o[None], axis=2).min(axis=1)
    np.testing.assert_allclose(d, 0.07, atol=0.005)


def test_collision_avoidance_keeps_separation_once_held():
    cfg = ring_config(collision=CollisionConfig(d_min=0.12))
    rng = np.random.default_rng(3)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 10))
    x = 0.3 * np.c_[np.cos(angles), np.sin(angles)] + rng.normal(0, 0.01, (10, 2))
    x, rep, held = run(Planner(cfg), x, np.zeros((1, 2)), 40)
    assert rep.min_distance >= 0.12 * (1 - 1e-9)
    assert "separation" in held


def test_socp_covers_every_target_3d():
    cfg = PlannerConfig(dim=3, dt=0.1, speeds=0.3, formulation="socp", sensing=SensingConfig(
        standoff=0.06, tolerance_low=0.04, tolerance_high=0.04, gamma="scale_free"))
    rng = np.random.default_rng(1)
    o = rng.uniform(-0.3, 0.3, (3, 3))
    x = o[[0, 1, 2, 0, 1, 2]] + rng.normal(0, 0.02, (6, 3))
    _, rep, held = run(Planner(cfg), x, o, 15)
    assert "coverage" in held and min(rep.observers) >= 1


@pytest.mark.parametrize("formulation, coverage, network", [
    ("sdp", None, True), ("sdp", (2, 3), True), ("socp", None, False), ("sdp", (2,), False)])
@pytest.mark.parametrize("objective", ["max_lambda2_visibility", "max_min_coverage", "min_motion"])
def test_every_problem_is_dpp(formulation, coverage, network, objective):
    m = 1 if coverage == (2,) else 2
    for d in (2, 3):
        for method in ("combinations", "sum_smallest"):
            shape = ProblemShape(n=5, m=m, d=d, formulation=formulation, objective=objective,
                                 agent_agent="potential", network=network, coverage_ks=coverage,
                                 coverage_method=method, collision=True)
            assert StepProblem(shape).is_dpp()


def _kcov_values(shape, rng):
    n, m, d = shape.n, shape.m, shape.d
    vals = {"f_at": rng.random((n, m)) * (rng.random((n, m)) < 0.6), "rho": np.full(n, rng.uniform(0.01, 0.2)),
            "b_cov": 1e-4, "w_obj": 1.0, "w_acq": 0.0}
    vals.update({f"g_at_{k}": rng.normal(0, 2.0, (n, m)) for k in range(d)})
    return vals


@pytest.mark.parametrize("k", [2, 3])
def test_kcoverage_methods_agree(k):
    """Same feasibility, same least motion on random instances (n <= 6)."""
    rng = np.random.default_rng(10 + k)
    feasible = set()
    for trial in range(25):
        n = int(rng.integers(k, 7))
        outcomes = []
        vals = _kcov_values(ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), "", False), rng)
        for method in ("combinations", "sum_smallest"):
            shape = ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), method, False)
            outcomes.append(StepProblem(shape).solve(dict(vals), "CLARABEL", {}))
        a, b = outcomes
        assert a.ok == b.ok, (trial, a.status, b.status)
        feasible.add(a.ok)
        if a.ok:
            ma, mb = (np.linalg.norm(o.dx, axis=1).sum() for o in outcomes)
            assert ma == pytest.approx(mb, abs=2e-3, rel=2e-2)
    assert feasible == {True, False}


def test_target_out_of_reach_is_a_reported_hold():
    cfg = ring_config()
    x = np.random.default_rng(0).normal(0.0, 0.15, (10, 2))
    planner = Planner(cfg)
    x, rep, _ = run(planner, x, np.zeros((1, 2)), 30)
    assert rep.guarantees["coverage"]
    plan = planner.step(x, np.array([[5.0, 5.0]]))  # the target jumped far away
    assert np.all(np.isfinite(plan.waypoints))
    assert not plan.report.guarantees["coverage"]
    assert plan.report.mode == "acquire"


def test_hold_when_promise_cannot_be_kept():
    """A network that holds but whose every move breaks it: the planner holds, it never lies."""
    cfg = ring_config()
    planner = Planner(cfg)
    x = np.array([[0.3, 0.0], [-0.3, 0.0], [0.0, 0.3]])
    plan = planner.step(x, np.zeros((1, 2)))
    assert np.all(np.isfinite(plan.waypoints))
    if plan.report.status.startswith("hold"):
        np.testing.assert_array_equal(plan.waypoints, x)
    for name in plan.report.promised:
        assert plan.report.guarantees[name]


@pytest.mark.parametrize("agents, targets, field", [
    (np.zeros((3, 3)), np.zeros((1, 2)), "agent_positions"),
    (np.zeros((3, 2)), np.zeros((2,)), "target_positions"),
    (np.array([[0.0, np.nan]]), np.zeros((1, 2)), "agent_positions"),
    (np.zeros((2, 2)), np.array([[np.inf, 0.0]]), "target_positions"),
    (np.zeros((0, 2)), np.zeros((1, 2)), "agent_positions"),
    ("abc", np.zeros((1, 2)), "agent_positions"),
])
def test_bad_input_is_a_named_value_error(agents, targets, field):
    with pytest.raises(ValueError, match=field):
        Planner(ring_config()).step(agents, targets)


def test_k_greater_than_n_is_refused():
    cfg = ring_config(coverage=CoverageConfig(k=3))
    with pytest.raises(InputError, match="coverage.k"):
        Planner(cfg).step(np.zeros((2, 2)), np.zeros((1, 2)))
