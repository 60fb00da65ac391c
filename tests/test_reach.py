"""The collision rows and pair cones a solve cannot break are left out of its program
(coordinator.step_rows.rows_within_reach / cones_within_reach, issue 13): the rows are made
once a step for the full step bounds, and a solve on a smaller scale (the trust region, the
fallback ladder) reaches fewer of them. Left out means: no step in the cones breaks them, so
the program's optimum is the same.
"""

from dataclasses import replace

import numpy as np
import pytest

from coordinator import step_rows
from coordinator.bench import instance
from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.planner import Planner
from coordinator.solvers.data import PairCones, PairRows
from coordinator.solvers.outcome import OFF
from coordinator.solvers.socp_step import ConicStep
from coordinator.step_rows import REACH_ROOM, cones_within_reach, rows_within_reach


def rows(rhs, i, j, push=None):
    k = len(rhs)
    return PairRows(i=np.asarray(i), j=np.asarray(j), u=np.tile([1.0, 0.0], (k, 1)), rhs=np.asarray(rhs, dtype=float),
                    push=None if push is None else np.asarray(push, dtype=float))


def test_a_row_beyond_the_reach_is_left_out_and_one_inside_kept():
    rho = np.array([0.1, 0.2, 0.0])  # pair (0, 1): reach 0.3
    edge = (0.1 + 0.2) * (1.0 + REACH_ROOM)  # as the rule computes it
    got = rows_within_reach(rows([-0.29, -edge, -np.nextafter(edge, 0.0), -1.0, 0.0], [0] * 5, [1] * 5), rho)
    assert got.rhs.tolist() == [-0.29, -np.nextafter(edge, 0.0), 0.0]
    # no motion at all (rho 0): every row holds at dx = 0, the one at its bound too (rhs 0)
    assert rows_within_reach(rows([0.0, -1e-12], [2, 2], [2, 2]), np.zeros(3)).size == 0


def test_soft_rows_are_kept_and_nothing_left_is_the_same_object():
    rho = np.full(2, 0.01)
    r = rows([-1.0, -1.0], [0, 0], [1, 1], push=[0.005, OFF])
    got = rows_within_reach(r, rho)
    assert got.rhs.tolist() == [-1.0] and got.push.tolist() == [0.005]
    near = rows([-0.001], i=[0], j=[1])
    assert rows_within_reach(near, rho) is near
    assert rows_within_reach(None, rho) is None


def test_cones_beyond_the_reach_are_left_out():
    rho = np.array([0.1, 0.1, 0.1])
    p = np.array([[0.5, 0.0], [0.79, 0.0], [0.8 - 0.2 * (1 + REACH_ROOM), 0.0]])
    cones = PairCones(i=np.array([0, 1, 0]), j=np.array([1, 2, 2]), p=p, cap=np.array([1.0, 0.98, 0.8]),
                      tree=np.array([True, False, True]))
    got = cones_within_reach(cones, rho)
    assert got.i.tolist() == [1] and got.tree.tolist() == [False]  # 0.5 + 0.2 <= 1; 0.79 + 0.2 > 0.98; the edge holds
    assert cones_within_reach(PairCones(cones.i[:1], cones.j[:1], p[:1], cones.cap[:1], cones.tree[:1]), rho) is None
    # inside the room: a cone whose reach is short of its cap by less than REACH_ROOM is kept
    inside = PairCones(i=np.array([0]), j=np.array([1]), p=np.array([[0.8 - 0.2 * (1 + 0.5 * REACH_ROOM), 0.0]]),
                       cap=np.array([0.8]), tree=np.array([True]))
    assert cones_within_reach(inside, rho) is inside


@pytest.mark.parametrize("seed", range(4))
def test_no_step_in_the_cones_breaks_what_was_left_out(seed):
    """Random rows and cones, and steps on and inside the cones' boundaries, the worst ones
    (each agent straight at the other) included."""
    rng = np.random.default_rng(seed)
    n, k = 40, 400
    x = rng.uniform(0, 0.3, (n, 2))
    rho = rng.uniform(0, 0.02, n)
    i, j = rng.integers(0, n, k), rng.integers(0, n, k)
    i, j = i[i != j], j[i != j]
    p = x[i] - x[j]
    dist = np.linalg.norm(p, axis=1)
    u = p / dist[:, None]
    r = PairRows(i=i, j=j, u=u, rhs=np.minimum(0.01, dist) - dist)
    kept = rows_within_reach(r, rho)
    out = ~np.isin(r.rhs, kept.rhs)  # the rhs are distinct floats: they name the rows
    assert out.any()
    cones = PairCones(i=i, j=j, p=p, cap=np.maximum(0.2, dist), tree=np.ones(i.size, dtype=bool))
    kept_cones = cones_within_reach(cones, rho)
    left = ~np.isin(p[:, 0], kept_cones.p[:, 0]) if kept_cones is not None else np.ones(i.size, bool)
    assert left.any()
    for _ in range(200):
        direction = rng.normal(size=(n, 2))
        dx = direction / np.linalg.norm(direction, axis=1, keepdims=True) * (rho * rng.choice([1.0, rng.uniform()]))[:, None]
        assert np.all(np.einsum("pd,pd->p", u[out], dx[i[out]] - dx[j[out]]) - r.rhs[out] >= -1e-15)
        assert np.all(np.linalg.norm(p[left] + dx[i[left]] - dx[j[left]], axis=1) <= cones.cap[left] + 1e-15)
    # the worst step: each agent of a pair straight at the other
    worst = np.einsum("pd,pd->p", u, -u) * (rho[i] + rho[j]) - r.rhs
    assert np.all(worst[out] >= -1e-15)


def config(dim=2):
    return PlannerConfig(
        dim=dim, dt=0.1, speeds=0.2, formulation="socp",
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=0.0),
        network=NetworkConfig(0.1, 0.6, "spanning_tree"), coverage=CoverageConfig(k=2, method="sum_smallest"),
        collision=CollisionConfig(0.01), solver=SolverConfig("auto"), max_backtracks=0)


@pytest.mark.parametrize("dim,n", [(2, 300), (3, 500)])
def test_the_solves_of_a_crowded_run_have_the_whole_programs_optima(monkeypatch, dim, n):
    """A crowded team's run (the bench instance: agents packed at each target's standoff): the
    trust region shrinks the solves' step bounds, and the rows are made for the step's first
    solve (Planner._fixed_rows) and kept where the solve can reach them (rows_within_reach).
    Each solve agrees with the same solve given every row the full step bounds make; its step
    keeps every one of those rows."""
    planner = Planner(config(dim))
    step = planner.problem_for(n, 3)
    assert isinstance(step, ConicStep)
    full, seen = [], []
    fixed_rows = Planner._fixed_rows
    solve = ConicStep.solve

    def spy_fixed(self, x, now, rho, memory):
        every = fixed_rows(self, x, now, self._rho(x.shape[0], None), memory)[0]  # the full bounds'
        out = fixed_rows(self, x, now, rho, memory)
        spy_fixed.every = every
        return out

    def spy_solve(self, data, solver, options):
        seen.append(data)
        full.append(spy_fixed.every)
        return solve(self, data, solver, options)

    monkeypatch.setattr(Planner, "_fixed_rows", spy_fixed)
    monkeypatch.setattr(ConicStep, "solve", spy_solve)
    x, o = instance(n, 3, dim, seed=3)
    for _ in range(6):
        x = planner.step(x, o).waypoints
    monkeypatch.undo()
    assert len(full) == len(seen)
    smaller = 0
    for whole_rows, data in zip(full, seen):
        if whole_rows is None or data.collision is None:
            continue
        smaller += data.collision.size < whole_rows.size
        got = step.solve(data, "CLARABEL", {})
        ref = step.solve(replace(data, collision=whole_rows), "CLARABEL", {})
        assert got.ok and ref.ok
        assert got.t == pytest.approx(ref.t, abs=1e-6 * max(1.0, abs(ref.t)))
        slack = np.einsum("pd,pd->p", whole_rows.u, got.dx[whole_rows.i] - got.dx[whole_rows.j]) - whole_rows.rhs
        assert slack.min() >= -1e-7
    assert smaller >= 2


@pytest.mark.parametrize("dim,n", [(2, 300), (3, 400)])
def test_k2_rows_that_cannot_bind_are_left_out_with_the_same_optimum(monkeypatch, dim, n):
    """The k = 2 rows L_j >= v_ij of agents that cannot be target j's largest weight within the
    step cones are left out (socp_step._all_but_largest): on a crowded run's solves the program
    is smaller, its optimum the same as with every row (BIND_ROOM infinite keeps them all), and
    its step keeps the k = 2 metric: (n - 1) t <= sum_i v_ij - max_i v_ij for every target."""
    import coordinator.solvers.socp_step as socp_step

    planner = Planner(config(dim))
    step = planner.problem_for(n, 3)
    seen = []
    solve = ConicStep.solve
    monkeypatch.setattr(ConicStep, "solve", lambda self, data, solver, options: seen.append(data) or solve(self, data, solver, options))
    x, o = instance(n, 3, dim, seed=7)
    for _ in range(5):
        x = planner.step(x, o).waypoints
    monkeypatch.undo()
    monkeypatch.setattr(socp_step, "FOLD", False)  # every moving agent keeps its rows (test_fold.py folds them)
    heights = {}
    real = socp_step._all_but_largest

    def measured(prog, *args):
        start = prog.height
        real(prog, *args)
        heights.setdefault("rows", []).append(prog.height - start)

    monkeypatch.setattr(socp_step, "_all_but_largest", measured)
    fewer = 0
    for data in seen:
        got = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "BIND_ROOM", float("inf"))
        ref = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "BIND_ROOM", 1e-9)
        pruned, whole = heights["rows"][-2:]
        fewer += pruned < whole
        assert got.ok and ref.ok
        assert got.t == pytest.approx(ref.t, abs=1e-6 * max(1.0, abs(ref.t)))
        v = data.at.f + np.einsum("imk,ik->im", data.at.g, got.dx)
        assert np.all((n - 1) * got.t <= v.sum(axis=0) - v.max(axis=0) + 1e-6)
    assert fewer >= 3


def test_k2_rows_of_a_target_every_agent_sees_and_an_agent_at_the_standoff(monkeypatch):
    """A team that all sees one target (every agent active: no zero weights' row L >= 0) with
    an agent exactly at the standoff (weight 1, gradient exactly 0): the pruned k = 2 rows give
    the cvxpy reference's optimum (StepProblem: every row, its own formulation)."""
    from coordinator.formulation.problem import StepProblem

    cfg = PlannerConfig(
        dim=2, dt=0.1, speeds=0.2, formulation="socp",
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=0.0),
        coverage=CoverageConfig(k=2, method="sum_smallest"), solver=SolverConfig("auto"), max_backtracks=0)
    o = np.zeros((1, 2))
    angle = np.linspace(0.0, 2.0 * np.pi, 10, endpoint=False)
    radius = np.array([0.2, 0.13, 0.27, 0.15, 0.25, 0.18, 0.22, 0.12, 0.28, 0.21])
    x = radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    x[0] = [0.2, 0.0]  # exactly at the standoff: the gradient is exactly 0
    planner = Planner(cfg)
    step = planner.problem_for(10, 1)
    assert isinstance(step, ConicStep)
    seen = []
    solve = ConicStep.solve
    monkeypatch.setattr(ConicStep, "solve", lambda self, data, solver, options: seen.append(data) or solve(self, data, solver, options))
    for _ in range(3):
        x = planner.step(x, o).waypoints
    monkeypatch.undo()
    data = seen[0]
    assert np.all(data.at.f > 0.0) and np.all(data.at.g[0] == 0.0) and data.at.f[0, 0] == 1.0
    ref = StepProblem(step.shape)
    for data in seen:
        got = step.solve(data, "CLARABEL", {})
        want = ref.solve(data, "CLARABEL", {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10})
        assert got.ok and want.ok
        assert got.t == pytest.approx(want.t, abs=1e-6 * max(1.0, abs(want.t)))
