"""Every fast path of the step agrees with the cvxpy reference (StepProblem + Clarabel) on the
planner's own solves, for every combination a scenario allows: {SDP, SOCP} x collision x
network (LMI, spanning tree) x k-coverage (combinations, sum_smallest) x R^2 / R^3.

The solves are recorded from real planner steps (so the rows are the ones the planner makes:
collision pairs that can meet, link caps, spanning-tree links at risk, band caps, seen rows),
then the same StepData is solved by the reference. Both optima must agree to 1e-6, and the
fast path's step must satisfy every row of the program to 1e-6, checked here from StepData
alone (an independent evaluation, not either solver's own report).
"""

import itertools
import zlib

import numpy as np
import pytest

from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.formulation.problem import StepProblem
from coordinator.graph import combination_matrix, star_laplacian
from coordinator.planner import Planner

TIGHT = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
FORMULATIONS = ("sdp", "socp")
COLLISION = (None, 0.06)
NETWORK = (None, "lmi", "spanning_tree")
COVERAGE = (None, "combinations", "sum_smallest")


def config(formulation, collision, network, coverage, dim, objective="max_lambda2_visibility"):
    return PlannerConfig(
        dim=dim, dt=0.1, speeds=0.2, formulation=formulation, objective=objective,
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free",
                              agent_agent=1.0 if coverage is None else 0.0),
        network=None if network is None else NetworkConfig(0.05, 0.42, network),
        coverage=None if coverage is None else CoverageConfig(k=2, method=coverage),
        collision=None if collision is None else CollisionConfig(collision),
        solver=SolverConfig("auto"), max_backtracks=1)


def instance(rng, dim, n=8):
    """Two targets 0.3 apart; agents in tight arcs at about the standoff (pairs that can meet,
    links near q_max)."""
    o = np.zeros((2, dim))
    o[1, 0] = 0.3
    angle = rng.uniform(-0.6, 0.6, n) + np.where(np.arange(n) % 2 == 0, np.pi, 0.0)
    x = o[np.arange(n) % 2].copy()
    x[:, 0] += 0.2 * np.cos(angle) * rng.uniform(0.9, 1.1, n)
    x[:, 1] += 0.2 * np.sin(angle)
    if dim == 3:
        x[:, 2] = rng.normal(0.0, 0.02, n)
    return x, o


def recorded(monkeypatch, cfg, x, o, steps=2):
    """(backend, data) of every solve of `steps` planner steps from (x, o)."""
    planner = Planner(cfg)
    seen = []
    backend = type(planner.problem_for(x.shape[0], o.shape[0]))
    solve = backend.solve

    def spy(self, data, solver, options):
        seen.append((self, data))
        return solve(self, data, solver, options)

    monkeypatch.setattr(backend, "solve", spy)
    for _ in range(steps):
        x = planner.step(x, o).waypoints
    monkeypatch.undo()
    return backend, seen


def violation(data, shape, dx, t) -> float:
    """The largest violation of the program's rows at (dx, t), evaluated from StepData alone."""
    worst = [float(np.max(np.linalg.norm(dx, axis=1) - data.rho))]
    w = data.at.f + np.einsum("imk,ik->im", data.at.g, dx)
    if shape.coverage_ks is not None and shape.coverage_method == "sum_smallest":
        for j, k in enumerate(shape.coverage_ks):
            size = data.n - k + 1
            worst.append(t - np.sort(w[:, j])[:size].mean())
    elif shape.coverage_ks is not None:  # combinations: lambda2 of each star, in the shift form's terms
        for j, k in enumerate(shape.coverage_ks):
            leaves = combination_matrix(data.n, k) @ w[:, j]
            worst.append(t - float(np.linalg.eigvalsh(star_laplacian(leaves) + 2.0)[0]))
    elif shape.formulation == "socp":
        worst.append(t - float(w.mean(axis=0).min()))
    if data.coverage_on:
        worst.append(data.b_cov - t)
    if data.links is not None and data.links.size:
        li = data.links
        worst.append(float(np.max(np.linalg.norm(li.p + dx[li.i] - dx[li.j], axis=1) - li.cap)))
    if data.collision is not None and data.collision.size:
        c = data.collision
        worst.append(float(np.max(c.rhs - np.einsum("pk,pk->p", c.u, dx[c.i] - dx[c.j]))))
    rows = data.seen_rows()
    if rows.size:
        seen = data.seen.f[:, rows].sum(axis=0) + np.einsum("imk,ik->m", data.seen.g[:, rows], dx)
        worst.append(float(np.max(data.b_seen[rows] - seen)))
    return max(worst)


COMBOS = list(itertools.product(FORMULATIONS, COLLISION, NETWORK, COVERAGE, (2, 3)))


@pytest.mark.parametrize("formulation,collision,network,coverage,dim", COMBOS)
def test_fast_path_agrees_with_cvxpy(monkeypatch, formulation, collision, network, coverage, dim):
    rng = np.random.default_rng(zlib.crc32(repr((formulation, collision, network, coverage, dim)).encode()))
    cfg = config(formulation, collision, network, coverage, dim)
    lmi = formulation == "sdp" or network == "lmi" or coverage == "combinations"
    x, o = instance(rng, dim, n=14 if lmi else 8)  # the SDP interior point (every LMI) from 12 agents
    backend, solves = recorded(monkeypatch, cfg, x, o)
    assert backend is not StepProblem, f"no fast path for ({formulation}, {network}, {coverage})"
    assert solves
    refs = {}
    compared = 0
    for step, data in solves:
        fast = step.solve(data, "CLARABEL", {})
        ref = refs.setdefault(step.shape, StepProblem(step.shape)).solve(data, "CLARABEL", TIGHT)
        assert fast.ok == ref.ok, (fast.status, ref.status)
        if not fast.ok:
            continue
        compared += 1
        assert fast.t == pytest.approx(ref.t, abs=1e-6 * max(1.0, abs(ref.t))), (fast.t, ref.t)
        assert violation(data, step.shape, fast.dx, fast.t) <= 1e-6
    assert compared >= 1


def test_violation_check_can_fail():
    """The independent row check sees a step that breaks a collision row and a pair cone."""
    from coordinator.solvers.data import Linear, PairCones, PairRows, StepData
    from coordinator.shape import ProblemShape

    data = StepData(rho=np.full(2, 1.0), at=Linear(np.zeros((2, 1)), np.zeros((2, 1, 2))),
                    links=PairCones(np.array([0]), np.array([1]), np.array([[0.1, 0.0]]), np.array([0.1]),
                                    np.array([True])),
                    collision=PairRows(np.array([0]), np.array([1]), np.array([[1.0, 0.0]]), np.array([0.0])))
    shape = ProblemShape(2, 1, 2, "socp", "max_lambda2_visibility", 0.0, False, None, "", True, link_cones=True)
    assert violation(data, shape, np.zeros((2, 2)), -1.0) <= 0.0
    assert violation(data, shape, np.array([[0.05, 0.0], [0.0, 0.0]]), -1.0) == pytest.approx(0.05)
    assert violation(data, shape, np.array([[-0.05, 0.0], [0.0, 0.0]]), -1.0) == pytest.approx(0.05)


def test_every_constraint_has_a_fast_path_on_the_socp():
    """The SOCP with collision, spanning-tree connectivity and sum_smallest k-coverage, in
    R^2 and R^3, never falls back to cvxpy (the combination of issue 13)."""
    from coordinator.solvers.socp_step import ConicStep

    for dim in (2, 3):
        planner = Planner(config("socp", 0.05, "spanning_tree", "sum_smallest", dim))
        assert isinstance(planner.problem_for(150, 3), ConicStep)
