"""Folded agents (coordinator/solvers/socp_step.py `_Layout`): under the cost -t, an agent whose
step is in no row but one target's coverage row takes rho_i g_ij / ||g_ij|| outside the program.

On the planner's own solves of spread-out teams (several targets, so most agents see one), for
the SOCP and the SDP's sum_smallest program, with and without collision rows and spanning-tree
links, k = 1, 2 (the target row and L_j >= v_ij rows) and 3 (sum_smallest's own rows), in R^2
and R^3: the folded program's optimum is the unfolded one's and the cvxpy reference's to 1e-6,
its step keeps every row (checked from StepData alone), some agents were folded, and each
folded agent's step is its full step along its one gradient.
"""

import itertools
import zlib

import numpy as np
import pytest

import coordinator.solvers.socp_step as socp_step
from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.formulation.problem import StepProblem
from coordinator.planner import Planner
from coordinator.solvers.data import Linear, PairRows, StepData
from coordinator.solvers.socp_step import ConicStep
from test_fast_paths_agree import TIGHT, recorded, violation

COMBOS = [c for c in itertools.product(("socp", "sdp"), (None, 0.06), (None, "spanning_tree"), (None, 2, 3), (2, 3))
          if (c[0] == "socp" and c[1:4] != (None, None, None))  # the plain SOCP: the dual Newton (it folds too)
          or (c[0] == "sdp" and c[2] is None and c[3] is not None)]  # the SDP's cone program: k, no network LMI


def config(formulation, collision, network, k, dim, objective="max_lambda2_visibility", method="sum_smallest", **kw):
    return PlannerConfig(**kw,
        dim=dim, dt=0.1, speeds=0.2, formulation=formulation, objective=objective,
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free",
                              agent_agent=0.0),
        network=None if network is None else NetworkConfig(0.05, 0.9, network),
        coverage=None if k is None else CoverageConfig(k=k, method=method),
        collision=None if collision is None else CollisionConfig(collision),
        solver=SolverConfig("auto"), max_backtracks=1)


def spread(rng, dim, m=4, per=5):
    """m targets 0.6 apart on a line, per agents on an arc about each near its standoff (two
    of them close, so some pairs can meet)."""
    o = np.zeros((m, dim))
    o[:, 0] = 0.6 * np.arange(m)
    angle = rng.uniform(0.0, 2.0 * np.pi, (m, per))
    angle[:, 1] = angle[:, 0] + 0.2
    radius = rng.uniform(0.12, 0.28, (m, per))
    x = np.repeat(o, per, axis=0)
    x[:, 0] += (radius * np.cos(angle)).reshape(-1)
    x[:, 1] += (radius * np.sin(angle)).reshape(-1)
    if dim == 3:
        x[:, 2] = rng.normal(0.0, 0.03, m * per)
    return x, o


def folded_steps(layout, data):
    """The folded agents' steps as the module defines them: rho_i g_ij / ||g_ij||."""
    f = layout.folded
    g = data.at.g[f, layout.target[f]]
    return g * (np.asarray(data.rho)[f] / np.linalg.norm(g, axis=1))[:, None]


@pytest.mark.parametrize("formulation,collision,network,k,dim", COMBOS)
def test_folded_program_has_the_same_optimum(monkeypatch, formulation, collision, network, k, dim):
    rng = np.random.default_rng(zlib.crc32(repr((formulation, collision, network, k, dim)).encode()))
    cfg = config(formulation, collision, network, k, dim)
    x, o = spread(rng, dim)
    backend, solves = recorded(monkeypatch, cfg, x, o, steps=3)
    assert backend is ConicStep
    folded = compared = 0
    for step, data in solves:
        layout = socp_step._Layout(data, step.shape)
        folded += layout.folded.size
        fast = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "FOLD", False)
        whole = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "FOLD", True)
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        assert fast.ok == whole.ok == ref.ok, (fast.status, whole.status, ref.status)
        if not fast.ok:
            continue
        compared += 1
        scale = 1e-6 * max(1.0, abs(ref.t))
        assert fast.t == pytest.approx(whole.t, abs=scale) and fast.t == pytest.approx(ref.t, abs=scale)
        assert violation(data, step.shape, fast.dx, fast.t) <= 1e-6
        if layout.folded.size:
            assert np.allclose(fast.dx[layout.folded], folded_steps(layout, data), rtol=0, atol=1e-12)
            assert np.all(layout.col[layout.folded] == -1)
    assert compared >= 1
    assert folded > 0, "no agent was folded: the test's teams do not reach the fold"


def acquiring_solves(monkeypatch, objective, network, k, seed):
    """(backend, data) of every solve of 3 planner steps of the SOCP with collision rows (and
    `network`, k) under `objective`, from a spread team whose target 0 no agent sees: acquiring,
    then tracking (a bearing sensor and a prior for min_trace_covariance)."""
    from swarm.measurement import MeasurementModel

    model = MeasurementModel(model="bearing", sigma_bearing=0.02) if objective == "min_trace_covariance" else None
    cfg = config("socp", 0.06, network, k, 2, objective=objective, measurement=model)
    x, o = spread(np.random.default_rng(seed), 2)
    x[:5] = o[0] + 0.31 * (x[:5] - o[0]) / np.linalg.norm(x[:5] - o[0], axis=1)[:, None]  # target 0 unseen
    solves, solve = [], ConicStep.solve
    monkeypatch.setattr(ConicStep, "solve", lambda self, data, solver, options: solves.append((self, data))
                        or solve(self, data, solver, options))
    planner, prior = Planner(cfg), np.tile(0.01 * np.eye(2), (o.shape[0], 1, 1))
    for _ in range(3):
        x = planner.step(x, o, covariances=prior).waypoints
    monkeypatch.undo()
    return solves


@pytest.mark.parametrize("objective", ["max_min_coverage", "min_motion", "min_trace_covariance"])
@pytest.mark.parametrize("k", [None, 2])
def test_every_objective_folds_only_under_the_cost_t(monkeypatch, objective, k):
    """The other objectives on the SOCP with collision rows and spanning-tree links, from a start
    where target 0 is unseen (acquiring, then tracking): the same optimum as unfolded under the
    cost -t, every row kept; while tracking max_min_coverage (cost -t) folds, min_motion and
    min_trace_covariance (their own costs) do not. (Acquiring, the weights' Gaussian tails pull
    every agent toward several targets: nothing folds there.)"""
    solves = acquiring_solves(monkeypatch, objective, "spanning_tree", k, zlib.crc32(repr((objective, k)).encode()))
    folded = {True: 0, False: 0}
    for step, data in solves:
        layout = socp_step._Layout(data, step.shape)
        folded[data.acquire] += layout.folded.size
        fast = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "FOLD", False)
        whole = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "FOLD", True)
        assert fast.ok and whole.ok
        if data.acquire or objective == "max_min_coverage":
            assert fast.t == pytest.approx(whole.t, abs=1e-6 * max(1.0, abs(whole.t)))
        assert violation(data, step.shape, fast.dx, fast.t if fast.t is not None else -np.inf) <= 1e-6
    if objective == "max_min_coverage":
        assert folded[False] > 0
    else:
        assert folded[False] == 0
    assert any(d.acquire for _, d in solves) and any(not d.acquire for _, d in solves)


def one_target_each(n=4, d=2, g=None):
    """n agents, two targets: agents 0, 1 pull on target 0, agents 2, 3 on target 1."""
    f = np.zeros((n, 2))
    f[:2, 0], f[2:, 1] = 0.5, 0.4
    grad = np.zeros((n, 2, d))
    grad[:2, 0, 0] = 1.0
    grad[2:, 1, 1] = -2.0
    if g is not None:
        grad = g
    return StepData(rho=np.full(n, 0.1), at=Linear(f, grad))


def shape_of(n=4, m=2, d=2, objective="max_lambda2_visibility", k=None, collision=False):
    planner = Planner(PlannerConfig(
        dim=d, dt=0.1, speeds=1.0, formulation="socp", objective=objective,
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free",
                              agent_agent=0.0),
        coverage=None if k is None else CoverageConfig(k=k, method="sum_smallest"),
        collision=CollisionConfig(0.01) if collision else None, solver=SolverConfig("auto")))
    return planner._shape(n, m)


def test_every_single_target_agent_is_folded_and_moves_along_its_gradient():
    data = one_target_each()
    shape = shape_of()
    layout = socp_step._Layout(data, shape)
    assert layout.folded.tolist() == [0, 1, 2, 3] and layout.agents.size == 0
    assert layout.target.tolist() == [0, 0, 1, 1]
    assert layout.gain == pytest.approx([0.1, 0.1, 0.2, 0.2])
    out = ConicStep(shape).solve(data, "CLARABEL", {})
    assert out.ok
    assert out.dx == pytest.approx(np.array([[0.1, 0.0], [0.1, 0.0], [0.0, -0.1], [0.0, -0.1]]), abs=1e-12)
    # t <= mean_j (f + g . dx): target 0: (2 * 0.5 + 2 * 0.1) / 4 = 0.3, target 1: (0.8 + 0.4) / 4 = 0.3
    assert out.t == pytest.approx(0.3, abs=1e-7)


def test_an_agent_on_two_targets_or_in_a_pair_row_keeps_its_columns():
    grad = np.zeros((4, 2, 2))
    grad[0, 0, 0] = grad[0, 1, 1] = 1.0  # agent 0 pulls on both targets
    grad[1:, 0, 0] = 1.0
    data = one_target_each(g=grad)
    layout = socp_step._Layout(data, shape_of())
    assert layout.folded.tolist() == [1, 2, 3] and layout.agents.tolist() == [0]
    rows = PairRows(np.array([1]), np.array([2]), np.array([[1.0, 0.0]]), np.array([0.05]))  # 1, 2 must part
    data = StepData(rho=data.rho, at=data.at, collision=rows)
    layout = socp_step._Layout(data, shape_of(collision=True))
    assert layout.folded.tolist() == [3] and layout.agents.tolist() == [0, 1, 2]


def test_no_fold_when_the_cost_is_not_t_unless_acquiring():
    data = one_target_each()
    assert socp_step._Layout(data, shape_of(objective="min_motion")).folded.size == 0
    acquiring = StepData(rho=data.rho, at=data.at, acquire=True)
    assert socp_step._Layout(acquiring, shape_of(objective="min_motion")).folded.size == 4
    assert socp_step._Layout(data, None).folded.size == 0


def test_k2_the_largest_weight_is_folded_too(monkeypatch):
    """k = 2: sum less the largest is nondecreasing in every weight, so the agents that can be a
    target's largest weight are folded too; their L_j >= v_ij rows become one constant bound.
    Target 0: weights 0.9 + 0.1 and 0.1 + 0.1 and two zeros, so 3 t <= 1.2 - 1.0; target 1:
    0.5 + 0.1 twice, 3 t <= 0.6."""
    f = np.array([[0.9, 0.0], [0.1, 0.0], [0.0, 0.5], [0.0, 0.5]])
    grad = np.zeros((4, 2, 2))
    grad[:2, 0, 0] = 1.0
    grad[2:, 1, 1] = 1.0
    data = StepData(rho=np.full(4, 0.1), at=Linear(f, grad))
    shape = shape_of(k=2)
    layout = socp_step._Layout(data, shape)
    assert layout.folded.tolist() == [0, 1, 2, 3] and layout.agents.size == 0
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7) and out.t == pytest.approx(0.2 / 3, abs=1e-7)
    assert out.dx == pytest.approx(np.array([[0.1, 0.0], [0.1, 0.0], [0.0, 0.1], [0.0, 0.1]]), abs=1e-12)


def test_k2_bound_of_held_and_folded_agents_is_their_largest_weight(monkeypatch):
    """Every agent sees target 0 (no zero weights' row): the constant bound on L_0 is the largest
    of the folded agents' weights at their steps (0.7 + 0.2), not the first nor 0; agent 3 does
    not move (rho 0) and its weight 0.8 stays. 3 t <= (0.9 + 0.4 + 0.3 + 0.8) - 0.9."""
    f = np.array([[0.7, 0.0], [0.2, 0.0], [0.3, 0.0], [0.8, 0.0]])
    grad = np.zeros((4, 2, 2))
    grad[:3, 0, 0] = [2.0, 2.0, 0.0]
    grad[2, 0, 1] = 1e-9  # agent 2: moves 0.2 along y, its weight 0.3 + 2e-10
    grad[3, 0, 0] = 1.0
    data = StepData(rho=np.array([0.1, 0.1, 0.2, 0.0]), at=Linear(f, grad))
    shape = shape_of(k=2, m=1)
    layout = socp_step._Layout(data, shape)
    assert layout.folded.tolist() == [0, 1, 2]
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    assert out.t == pytest.approx((0.9 + 0.4 + 0.3 + 0.8 - 0.9) / 3, abs=1e-7)


def test_a_tiny_gradient_folds_to_a_full_finite_step():
    """A gradient of 1e-200 (its square underflows): the folded step is still rho_i along it."""
    grad = np.zeros((4, 2, 2))
    grad[:2, 0, :] = [3e-200, 4e-200]
    grad[2:, 1, 1] = 1.0
    data = one_target_each(g=grad)
    layout = socp_step._Layout(data, shape_of())
    assert layout.folded.tolist() == [0, 1, 2, 3]
    assert np.all(np.isfinite(layout.fixed))
    assert layout.fixed[:2] == pytest.approx(np.array([[0.06, 0.08], [0.06, 0.08]]), abs=1e-15)
    out = ConicStep(shape_of()).solve(data, "CLARABEL", {})
    assert out.ok and np.all(np.isfinite(out.dx))


def _both(monkeypatch, data, shape):
    """(folded solve, unfolded solve) of data."""
    out = ConicStep(shape).solve(data, "CLARABEL", {})
    monkeypatch.setattr(socp_step, "FOLD", False)
    whole = ConicStep(shape).solve(data, "CLARABEL", {})
    monkeypatch.setattr(socp_step, "FOLD", True)
    assert out.ok and whole.ok
    return out, whole


def _folded_case(monkeypatch, f, grad, k):
    """(layout, folded solve) of four agents with weights f, gradients grad (rho 0.1), k-coverage
    by sum_smallest; the folded optimum is the unfolded one."""
    data = StepData(rho=np.full(4, 0.1), at=Linear(f, grad))
    shape = shape_of(k=k)
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    return socp_step._Layout(data, shape), out


def test_a_weight_that_does_not_move_gets_no_other_targets_gain(monkeypatch):
    """k = 3 (sum_smallest's own rows): agent 0 has a weight on target 0 that does not move
    (gradient 0) and pulls on target 1 only, so it is folded on target 1; target 0's row for it
    keeps its weight alone."""
    f = np.array([[0.05, 0.3], [0.2, 0.5], [0.3, 0.5], [0.5, 0.4]])  # agent 0 is target 0's smallest
    grad = np.zeros((4, 2, 2))
    grad[0, 1] = [0.0, 1.0]
    grad[1:3, 0] = [1.0, 0.0]
    grad[3, 1] = [0.0, 2.0]
    layout, out = _folded_case(monkeypatch, f, grad, 3)
    assert 0 in layout.folded and layout.target[0] == 1
    assert out.t == pytest.approx((0.05 + 0.3) / 2, abs=1e-7)  # target 0's two smallest: 0.05, 0.2 + 0.1


def test_an_agent_in_a_seen_row_keeps_its_columns(monkeypatch):
    """Acquiring, a seen row whose gradient points against the coverage gradient holds agent 0
    back: it is not folded, and the step keeps the seen row."""
    data = one_target_each()
    seen_g = np.zeros((4, 2, 2))
    seen_g[0, 0] = [-1.0, 0.0]
    seen_f = np.zeros((4, 2))
    seen_f[0, 0] = 0.1
    data = StepData(rho=data.rho, at=data.at, acquire=True, seen=Linear(seen_f, seen_g),
                    b_seen=np.array([0.07, socp_step.OFF]))  # 0.1 - dx_0x >= 0.07: dx_0x <= 0.03
    shape = shape_of()
    layout = socp_step._Layout(data, shape)
    assert 0 in layout.agents and layout.folded.tolist() == [1, 2, 3]
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    assert violation(data, shape, out.dx, out.t) <= 1e-7
    assert out.dx[0, 0] <= 0.03 + 1e-7


def test_a_seen_row_with_a_positive_gradient_keeps_its_agent_too(monkeypatch):
    """The same with the signs turned: agent 0's coverage pulls along -x, its seen row along +x
    (a gradient with no negative entry): still not folded, the seen row kept."""
    f = np.zeros((4, 2))
    f[:2, 0], f[2:, 1] = 0.5, 0.4
    grad = np.zeros((4, 2, 2))
    grad[:2, 0, 0] = -1.0
    grad[2:, 1, 1] = -2.0
    seen_g = np.zeros((4, 2, 2))
    seen_g[0, 0] = [1.0, 0.0]
    seen_f = np.zeros((4, 2))
    seen_f[0, 0] = 0.1
    data = StepData(rho=np.full(4, 0.1), at=Linear(f, grad), acquire=True, seen=Linear(seen_f, seen_g),
                    b_seen=np.array([0.07, socp_step.OFF]))  # 0.1 + dx_0x >= 0.07: dx_0x >= -0.03
    shape = shape_of()
    assert 0 in socp_step._Layout(data, shape).agents
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    assert violation(data, shape, out.dx, out.t) <= 1e-7
    assert out.dx[0, 0] >= -0.03 - 1e-7


def test_an_agent_with_a_band_cap_keeps_its_columns(monkeypatch):
    """A band row u . dx_0 >= low that caps agent 0's step along its gradient: not folded, and
    the step keeps the row."""
    from coordinator.solvers.data import BandCaps

    data = one_target_each()
    band = BandCaps(agent=np.array([0]), target=np.array([0]), p=np.array([[0.2, 0.0]]),
                    u=np.array([[-1.0, 0.0]]), cap=np.array([1.0]), low=np.array([-0.04]))
    data = StepData(rho=data.rho, at=data.at, band=band)
    shape = shape_of()
    layout = socp_step._Layout(data, shape)
    assert 0 in layout.agents and 0 not in layout.folded
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    assert out.dx[0, 0] <= 0.04 + 1e-7


# -- held agents: nothing pulls them, their pair rows cannot break while they stay put ----------


def _rows(pairs, rhs, d=2):
    """Collision rows u = e_x for the pairs (i, j) with these right sides."""
    i, j = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    u = np.zeros((len(pairs), d))
    u[:, 0] = 1.0
    return PairRows(i, j, u, np.asarray(rhs, dtype=float))


def idle_team(rows=None, links=None, n=5, rho=0.1):
    """Agent 0 pulls on both targets (so it is never folded); agents 1.. see nothing."""
    f = np.zeros((n, 2))
    f[0] = 0.5
    grad = np.zeros((n, 2, 2))
    grad[0, 0, 0] = grad[0, 1, 1] = 1.0
    return StepData(rho=np.full(n, rho), at=Linear(f, grad), collision=rows, links=links)


def test_idle_agents_whose_rows_cannot_break_are_held():
    """1-2: both idle, apart (rhs <= 0): held. 0-3: 3 idle next to the pulled agent 0, which
    cannot reach it (-rhs >= rho_0): held. 0-4: 0 can run into 4 (-rhs < rho_0): 4 must be free
    to make way."""
    data = idle_team(_rows([(1, 2), (0, 3), (0, 4)], [-0.01, -0.11, -0.05]))
    shape = shape_of(n=5, m=2, collision=True)
    layout = socp_step._Layout(data, shape)
    assert layout.held.tolist() == [1, 2, 3]
    assert layout.keep_collision.tolist() == [False, False, True]
    assert sorted(layout.agents.tolist()) == [0, 4]


def test_holding_is_dropped_along_a_chain_until_every_row_holds():
    """2 must stay free (0 can reach it); then 1's row with the free 2 is one 2 can break
    (-rhs < rho_2): 1 is free too; 3's row with 1 cannot be broken by 1 (-rhs >= rho_1): held."""
    data = idle_team(_rows([(0, 2), (1, 2), (1, 3)], [-0.05, -0.05, -0.2]))
    layout = socp_step._Layout(data, shape_of(n=5, m=2, collision=True))
    assert layout.held.tolist() == [3]  # 4 has no row and no pull: it has no columns either way
    assert sorted(layout.agents.tolist()) == [0, 1, 2]


def test_a_row_broken_at_rest_or_a_soft_row_is_never_held():
    """Two idle agents closer than d_min now (rhs > 0: dx = 0 breaks the row) stay free; so do
    the agents of a soft row (its slack is paid for)."""
    data = idle_team(_rows([(1, 2)], [0.003]))
    layout = socp_step._Layout(data, shape_of(n=5, m=2, collision=True))
    assert layout.held.size == 0 and {1, 2} <= set(layout.agents.tolist())
    soft = PairRows(np.array([1]), np.array([2]), np.array([[1.0, 0.0]]), np.array([-0.2]),
                    push=np.array([0.005]), w_sep=1.0)  # far enough that either end alone could stay
    layout = socp_step._Layout(idle_team(soft), shape_of(n=5, m=2, collision=True))
    assert layout.held.size == 0
    # a hard-only row (push OFF) next to a soft one: only the soft row's agents stay free
    mixed = PairRows(np.array([1, 3]), np.array([2, 4]), np.array([[1.0, 0.0], [1.0, 0.0]]), np.array([-0.01, -0.2]),
                     push=np.array([socp_step.OFF, 0.005]), w_sep=1.0)
    layout = socp_step._Layout(idle_team(mixed), shape_of(n=5, m=2, collision=True))
    assert layout.held.tolist() == [1, 2] and {3, 4} <= set(layout.agents.tolist())


def test_the_other_ends_own_step_bound_decides():
    """Agent 4 pulls (on two targets) and may move 0.2, idle agent 1 only 0.05: the row 1-4 (rhs -0.1) can be
    broken by 4, so 1 stays free; with 4's bound 0.05 it cannot, and 1 is held. The same for a
    link 1-4 (length 0.3, cap 0.45). A row exactly at the other end's reach (-rhs = rho) is not
    trusted: the agent stays free."""
    from coordinator.solvers.data import PairCones

    f = np.zeros((5, 2))
    f[4] = 0.5
    grad = np.zeros((5, 2, 2))
    grad[4, 0, 0] = grad[4, 1, 1] = 1.0  # on both targets: never folded
    rows = PairRows(np.array([1]), np.array([4]), np.array([[1.0, 0.0]]), np.array([-0.1]))
    link = PairCones(np.array([1]), np.array([4]), np.array([[0.3, 0.0]]), np.array([0.45]), np.array([True]))
    shape = shape_of(n=5, m=2, collision=True)
    for part in ({"collision": rows}, {"links": link}):
        for rho4, held in ((0.2, []), (0.05, [1])):
            data = StepData(rho=np.array([0.1, 0.05, 0.1, 0.1, rho4]), at=Linear(f, grad), **part)
            assert socp_step._Layout(data, shape).held.tolist() == held, (part, rho4)
    tight = PairRows(np.array([1]), np.array([4]), np.array([[1.0, 0.0]]), np.array([-0.05]))
    data = StepData(rho=np.array([0.1, 0.05, 0.1, 0.1, 0.05]), at=Linear(f, grad), collision=tight)
    assert socp_step._Layout(data, shape).held.size == 0
    snug = PairCones(np.array([1]), np.array([4]), np.array([[0.3, 0.0]]), np.array([0.3 + 0.05]), np.array([True]))
    data = StepData(rho=np.array([0.1, 0.05, 0.1, 0.1, 0.05]), at=Linear(f, grad), links=snug)
    assert socp_step._Layout(data, shape).held.size == 0
    # the idle agent as the pair's second end: 0 pulls (idle_team), 3 is idle
    rows = PairRows(np.array([0]), np.array([3]), np.array([[1.0, 0.0]]), np.array([-0.1]))
    link = PairCones(np.array([0]), np.array([3]), np.array([[0.3, 0.0]]), np.array([0.45]), np.array([True]))
    base = idle_team()
    for part in ({"collision": rows}, {"links": link}):
        for rho0, held in ((0.2, []), (0.05, [3])):
            data = StepData(rho=np.array([rho0, 0.1, 0.1, 0.05, 0.1]), at=base.at, **part)
            assert socp_step._Layout(data, shape).held.tolist() == held, (part, rho0)


def test_an_idle_agent_with_a_band_cap_is_not_held():
    from coordinator.solvers.data import BandCaps

    band = BandCaps(agent=np.array([1]), target=np.array([0]), p=np.array([[0.25, 0.0]]), u=np.array([[-1.0, 0.0]]),
                    cap=np.array([0.3]), low=np.array([-0.2]))
    data = idle_team(_rows([(1, 2)], [-0.01]))
    data = StepData(rho=data.rho, at=data.at, collision=data.collision, band=band)
    layout = socp_step._Layout(data, shape_of(n=5, m=2, collision=True))
    assert 1 not in layout.held and 1 in layout.agents


def test_link_cones_hold_an_idle_agent_only_where_the_other_end_cannot_stretch_them():
    """A link 0-1 of length 0.3 with cap 0.45: agent 0 moves 0.1 at most, so 1 is held; with cap
    0.35, 0 could stretch it: 1 stays free. A link between two idle agents within its cap: held."""
    from coordinator.solvers.data import PairCones

    def link(cap, pair=(0, 1)):
        return PairCones(np.array([pair[0]]), np.array([pair[1]]), np.array([[0.3, 0.0]]), np.array([cap]),
                         np.array([True]))

    shape = shape_of(n=5, m=2)
    assert socp_step._Layout(idle_team(links=link(0.45)), shape).held.tolist() == [1]
    assert socp_step._Layout(idle_team(links=link(0.35)), shape).held.size == 0
    assert socp_step._Layout(idle_team(links=link(0.31, (2, 3))), shape).held.tolist() == [2, 3]


@pytest.mark.parametrize("collision,network,k,dim", list(itertools.product((0.06,), (None, "spanning_tree"),
                                                                          (None, 2), (2, 3))))
def test_held_agents_leave_the_optimum_as_it_is(monkeypatch, collision, network, k, dim):
    """Teams with a crowd of agents that see no target next to the ones that do (the planner's
    own solves): some agents are held, the optimum is the one with every agent free and every
    row kept, to 1e-6, and the step keeps every row."""
    rng = np.random.default_rng(zlib.crc32(repr((collision, network, k, dim)).encode()))
    cfg = config("socp", collision, network, k, dim)
    x, o = spread(rng, dim, m=2, per=6)
    grid = np.stack(np.meshgrid(0.08 * np.arange(4), 0.08 * np.arange(2)), axis=-1).reshape(-1, 2)
    crowd = np.zeros((8, dim))
    crowd[:, :2] = o[0, :2] + [-0.62, -0.04] + grid  # outside target 0's band (0.3), 0.08 apart
    crowd[-1, 0] += 0.26  # the last one near target 0's agents, the next 0.34 - 0.08 away
    x = np.concatenate([x, crowd])
    backend, solves = recorded(monkeypatch, cfg, x, o, steps=3)
    assert backend is ConicStep
    held = 0
    for step, data in solves:
        layout = socp_step._Layout(data, step.shape)
        held += layout.held.size
        fast = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "HOLD", False)
        monkeypatch.setattr(socp_step, "FOLD", False)
        whole = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "HOLD", True)
        monkeypatch.setattr(socp_step, "FOLD", True)
        assert fast.ok and whole.ok
        assert fast.t == pytest.approx(whole.t, abs=1e-6 * max(1.0, abs(whole.t)))
        assert violation(data, step.shape, fast.dx, fast.t) <= 1e-6
        assert np.all(fast.dx[layout.held] == 0.0)
    assert held > 0


def test_an_agent_whose_step_keeps_its_rows_is_folded_and_one_that_would_run_in_is_not(monkeypatch):
    """Agents 0 and 1 pull on target 0, 2 and 3 on target 1, all along +x, each first agent
    behind the second (u = (x_i - x_j) / |x_i - x_j| = -x). Rows u . (dx_i - dx_j) >= rhs: 0-1
    with rhs -0.01 holds at their steps (moving alike: 0 >= -0.01), so both are folded; 2-3
    with rhs 0.05 (they must part by 0.05) breaks there, so both keep their columns. The optimum
    is the unfolded one."""
    f = np.array([[0.5, 0.0], [0.5, 0.0], [0.0, 0.4], [0.0, 0.4]])
    grad = np.zeros((4, 2, 2))
    grad[:2, 0, 0] = 1.0
    grad[2:, 1, 0] = 1.0
    rows = PairRows(np.array([0, 2]), np.array([1, 3]), np.array([[-1.0, 0.0], [-1.0, 0.0]]), np.array([-0.01, 0.05]))
    data = StepData(rho=np.full(4, 0.1), at=Linear(f, grad), collision=rows)
    shape = shape_of(collision=True)
    layout = socp_step._Layout(data, shape)
    assert layout.folded.tolist() == [0, 1] and sorted(layout.agents.tolist()) == [2, 3]
    assert layout.keep_collision.tolist() == [False, True]
    monkeypatch.setattr(socp_step, "HOLD", True)
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    assert violation(data, shape, out.dx, out.t) <= 1e-7


def test_a_still_agent_and_an_overlong_solver_step_give_finite_steps_within_bounds():
    """The step read back from the solution: an agent with rho 0 (a live agent that cannot
    move) gets exactly 0, never NaN; a solver step beyond rho (its tolerance) is scaled back
    onto the cone, not past it."""
    data = one_target_each()
    data = StepData(rho=np.array([0.1, 0.0, 0.1, 0.1]), at=data.at)
    monkey = socp_step._Layout(data, None)  # nothing folded: every moving agent has columns
    x = np.zeros(monkey.program.size)
    x[monkey.col[0]:monkey.col[0] + 2] = [0.2, 0.0]  # twice agent 0's bound
    dx = monkey.steps(x, data.rho)
    assert np.all(np.isfinite(dx)) and np.all(dx[1] == 0.0)
    assert dx[0] == pytest.approx([0.1, 0.0], abs=1e-15)


def test_k2_a_folded_agents_constant_weight_on_another_target_bounds_it_without_its_gain(monkeypatch):
    """Agent 0 pulls on target 1 only (folded there) and holds target 0's largest weight as a
    constant (its gradient for target 0 is 0); agent 3 the other way round. Each target's bound
    on L_j is that constant weight, without the agent's gain on its other target. Target 0:
    3 t <= (0.6 + 0.3 + 0.3 + 0.2) - 0.6; target 1: 3 t <= (0.4 + 0.16 + 0.16 + 0.9) - 0.9, the
    smaller."""
    f = np.array([[0.6, 0.3], [0.2, 0.16], [0.2, 0.16], [0.1, 0.9]])
    grad = np.zeros((4, 2, 2))
    grad[0, 1] = [0.0, 1.0]
    grad[1:3, 0] = [1.0, 0.0]
    grad[3, 0] = [1.0, 0.0]
    layout, out = _folded_case(monkeypatch, f, grad, 2)
    assert layout.target[0] == 1 and layout.target[3] == 0 and {0, 3} <= set(layout.folded.tolist())
    assert out.t == pytest.approx(0.72 / 3, abs=1e-7)


def test_a_weight_that_does_not_move_on_a_later_target_gets_no_gain_either(monkeypatch):
    """k = 3, the mirror of the test above: agent 3 is folded on target 0 and is target 1's
    smallest weight, a constant 0.05."""
    f = np.array([[0.3, 0.5], [0.2, 0.2], [0.3, 0.3], [0.4, 0.05]])
    grad = np.zeros((4, 2, 2))
    grad[:2, 0] = [1.0, 0.0]
    grad[2, 1] = [0.0, 1.0]
    grad[1, 1] = [0.0, 0.0]
    grad[3, 0] = [1.0, 0.0]
    grad[0, 1] = [0.0, 0.0]
    layout, out = _folded_case(monkeypatch, f, grad, 3)
    assert 3 in layout.folded and layout.target[3] == 0
    assert out.t == pytest.approx((0.05 + 0.2) / 2, abs=1e-7)  # target 1: 0.05 and agent 1's 0.2


def test_an_agent_with_a_trace_gradient_is_not_held():
    """min_trace_covariance while tracking (the SOCP's linearised trace): an agent that sees no
    target but whose step moves the trace keeps its columns; one without a trace gradient, in a
    row that cannot break, is held."""
    from coordinator.solvers.data import TraceCost

    base = idle_team(_rows([(1, 2), (3, 4)], [-0.01, -0.01]))
    grad = np.zeros((5, 2))
    grad[1] = [-0.3, 0.0]
    trace = TraceCost(grad=grad, curv=np.tile(np.eye(2), (5, 1, 1)))
    data = StepData(rho=base.rho, at=base.at, collision=base.collision, trace=trace)
    layout = socp_step._Layout(data, shape_of(n=5, m=2, objective="min_motion", collision=True))
    assert 1 in layout.agents and layout.held.tolist() == [3, 4]


def _two_on_one_target(direction_0, direction_1, rows=None, links=None, rho=0.1):
    """Agents 0 and 1 pull on target 0 along these directions (folding candidates); agents 2 and
    3 pull on both targets (never folded)."""
    f = np.array([[0.5, 0.0], [0.5, 0.0], [0.3, 0.3], [0.3, 0.3]])
    grad = np.zeros((4, 2, 2))
    grad[0, 0], grad[1, 0] = direction_0, direction_1
    grad[2:, 0, 0] = grad[2:, 1, 1] = 1.0
    return StepData(rho=np.full(4, rho), at=Linear(f, grad), collision=rows, links=links)


def test_two_agents_whose_steps_run_into_each_other_are_not_folded(monkeypatch):
    """0 at x_1 + (0.06, 0) steps -x, 1 steps +x: u . (s_0 - s_1) = -0.2 breaks the row
    (rhs -0.05) at their steps, and neither end alone can keep it (the other's cone reaches
    0.1): both keep their columns, and the step keeps the row."""
    rows = PairRows(np.array([0]), np.array([1]), np.array([[1.0, 0.0]]), np.array([-0.05]))
    data = _two_on_one_target([-1.0, 0.0], [1.0, 0.0], rows=rows)
    shape = shape_of(collision=True)
    layout = socp_step._Layout(data, shape)
    assert layout.folded.size == 0 and {0, 1} <= set(layout.agents.tolist())
    out, whole = _both(monkeypatch, data, shape)
    assert out.t == pytest.approx(whole.t, abs=1e-7)
    assert violation(data, shape, out.dx, out.t) <= 1e-7
    # both stepping -x, 1 a little slower (0.09): the gap shrinks by 0.01 only, within the 0.05
    slow = StepData(rho=np.array([0.1, 0.09, 0.1, 0.1]), at=_two_on_one_target([-1.0, 0.0], [-1.0, 0.0]).at,
                    collision=rows)
    layout = socp_step._Layout(slow, shape)
    assert layout.folded.tolist() == [0, 1] and layout.keep_collision.tolist() == [False]


def _free_first(direction_1, rows=None, links=None):
    """Agent 0 pulls on both targets (free); agent 1 pulls on target 0 along direction_1 (a
    folding candidate, the pair's second end)."""
    f = np.array([[0.3, 0.3], [0.5, 0.0], [0.3, 0.3], [0.3, 0.3]])
    grad = np.zeros((4, 2, 2))
    grad[0, 0, 0] = grad[0, 1, 1] = grad[2:, 0, 0] = grad[2:, 1, 1] = 1.0
    grad[1, 0] = direction_1
    return StepData(rho=np.full(4, 0.1), at=Linear(f, grad), collision=rows, links=links)


def test_the_fixed_ends_own_step_is_what_keeps_the_row():
    """A row u . (dx_i - dx_j) >= -0.05 with u = +x (i on j's +x side) and the free end's reach
    0.1: it holds for every step of the free end only with the fixed end's own step away from
    it (0.1 - 0.1 >= -0.05), not at rest. Agent 1 as the second end stepping -x (away from 0):
    folded, the row left out; stepping +y (not away): not folded. The same with agent 1 as the
    first end: the pair 1-2 with u = -x (1 on 2's -x side), stepping -x (away) folded, +x not."""
    rows = PairRows(np.array([0]), np.array([1]), np.array([[1.0, 0.0]]), np.array([-0.05]))
    shape = shape_of(collision=True)
    layout = socp_step._Layout(_free_first([-1.0, 0.0], rows=rows), shape)
    assert 1 in layout.folded and layout.keep_collision.tolist() == [False]
    assert 1 not in socp_step._Layout(_free_first([0.0, 1.0], rows=rows), shape).folded
    rows = PairRows(np.array([1]), np.array([2]), np.array([[-1.0, 0.0]]), np.array([-0.05]))
    layout = socp_step._Layout(_free_first([-1.0, 0.0], rows=rows), shape)
    assert 1 in layout.folded and layout.keep_collision.tolist() == [False]
    assert 1 not in socp_step._Layout(_free_first([1.0, 0.0], rows=rows), shape).folded


def test_link_cones_at_the_folded_steps():
    """Links of length 0.3, cap 0.45, the free ends' reach 0.1. Two candidates stepping apart:
    0.5 at their steps, neither folded; moving alike: 0.3, both folded. A candidate stepping away
    from a free agent: 0.4 + 0.1 breaks the cap, not folded; toward it: 0.2 + 0.1, folded (as
    the link's first end, and as its second)."""
    from coordinator.solvers.data import PairCones

    def link(i, j, p, cap=0.45):
        return PairCones(np.array([i]), np.array([j]), np.array([p]), np.array([cap]), np.array([True]))

    shape = shape_of()
    apart = _two_on_one_target([1.0, 0.0], [-1.0, 0.0], links=link(0, 1, [0.3, 0.0]))
    assert socp_step._Layout(apart, shape).folded.size == 0
    toward = _two_on_one_target([1.0, 0.0], [1.0, 0.0], links=link(0, 1, [0.3, 0.0]))
    assert socp_step._Layout(toward, shape).folded.tolist() == [0, 1]  # moving alike: 0.3 <= 0.45
    away = _two_on_one_target([0.0, 1.0], [-1.0, 0.0], links=link(1, 2, [-0.3, 0.0]))
    assert 1 not in socp_step._Layout(away, shape).folded
    near = _two_on_one_target([0.0, 1.0], [1.0, 0.0], links=link(1, 2, [-0.3, 0.0]))
    assert 1 in socp_step._Layout(near, shape).folded
    # agent 1 as the link's second end, agent 0 free: p = x_0 - x_1 = +x
    assert 1 not in socp_step._Layout(_free_first([-1.0, 0.0], links=link(0, 1, [0.3, 0.0])), shape).folded
    assert 1 in socp_step._Layout(_free_first([1.0, 0.0], links=link(0, 1, [0.3, 0.0])), shape).folded


def test_trace_lmi_agents_are_not_held():
    """The SDP's trace LMIs (min_trace_covariance while tracking): an idle agent whose step
    moves a target's information matrix keeps its columns; the one that does not is held."""
    from coordinator.solvers.data import TraceCost

    base = idle_team(_rows([(1, 3), (2, 4)], [-0.01, -0.01]), n=6)
    for sign in (1.0, -1.0):
        dj = np.zeros((3, 2, 2, 2))
        dj[0, 0, 0, 0] = 0.5 * sign  # agent 1 moves target 0's J; agents 2 and 5's pairs have dj = 0
        trace = TraceCost(j0=np.tile(np.eye(2), (2, 1, 1)), agent=np.array([1, 2, 5]), target=np.array([0, 1, 0]),
                          dj=dj, weight=np.ones(2))
        data = StepData(rho=base.rho, at=base.at, collision=base.collision, trace=trace)
        layout = socp_step._Layout(data, shape_of(n=6, m=2, objective="min_motion", collision=True))
        assert {1, 3} <= set(layout.agents.tolist()) and layout.held.tolist() == [2, 4]
