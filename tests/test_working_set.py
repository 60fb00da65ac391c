"""Collision rows as a working set (coordinator.solvers.working_set, issue 13): the step's
program carries the rows that can bind, grows until its answer keeps every row, and its
optimum is the whole program's.

The unit tests build PairRows by hand; the others record the solves of real planner steps on a
crowded team (hundreds of collision rows, most of them slack) and solve each one whole as well.
"""

import numpy as np
import pytest

from coordinator.bench import instance
from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.planner import Planner
from coordinator.solvers import working_set
from coordinator.solvers.data import PairRows
from coordinator.solvers.socp_step import ConicStep
from coordinator.solvers.working_set import WorkingSet, slack, subset


def rows(i, j, u, rhs):
    return PairRows(i=np.asarray(i), j=np.asarray(j), u=np.asarray(u, dtype=float), rhs=np.asarray(rhs, dtype=float))


def test_slack_and_subset():
    r = rows([0, 1], [1, 2], [[1.0, 0.0], [0.0, 1.0]], [-0.1, -0.2])
    dx = np.array([[0.05, 0.0], [-0.05, 0.0], [0.0, 0.3]])
    assert slack(r, dx) == pytest.approx([0.1 + 0.1, -0.3 + 0.2])
    s = subset(r, np.array([False, True]))
    assert s.i.tolist() == [1] and s.j.tolist() == [2] and s.rhs.tolist() == [-0.2] and s.push is None


def padded(i, j, u, rhs, far=6):
    """rows(...) and `far` rows of pairs (10 + k, 11 + k) that are far apart (rhs -1)."""
    k = np.arange(far)
    return rows(list(i) + list(10 + 2 * k), list(j) + list(11 + 2 * k), list(u) + [[1.0, 0.0]] * far,
                list(rhs) + [-1.0] * far)


def test_first_guess_holds_the_close_pairs_only():
    rho = np.full(30, 0.1)  # reach 0.2 per pair
    r = padded([0, 0, 1], [1, 2, 3], [[1.0, 0.0]] * 3,
               [-0.1, -working_set.CLOSE * 0.2 - 1e-9, -working_set.CLOSE * 0.2 + 1e-9])
    assert WorkingSet().guess(r, rho).tolist() == [True, False, True] + [False] * 6


def test_a_guess_of_most_rows_is_the_whole_program():
    rho = np.full(30, 0.1)
    close = -0.5 * working_set.CLOSE * 0.2
    assert WorkingSet().guess(padded([0, 1, 2], [5, 6, 7], [[1.0, 0.0]] * 3, [close] * 3, far=2), rho).all()
    assert WorkingSet().guess(padded([0, 1, 2], [5, 6, 7], [[1.0, 0.0]] * 3, [close] * 3, far=3), rho).tolist() == \
        [True] * 3 + [False] * 3  # half the rows is not more than half


def test_guess_holds_the_rows_that_bound_and_those_the_last_motion_nears():
    rho = np.full(30, 0.1)
    far = -0.19  # farther than CLOSE of the reach: not close
    r = padded([0, 0, 2], [1, 2, 3], [[1.0, 0.0]] * 3, [far] * 3)
    work = WorkingSet()
    # the last answer: the (0, 2) row bound (slack 0), the others had room
    motion = np.zeros((30, 2))
    motion[0, 0], motion[2, 0] = -0.095, 0.095
    work.remember(r, rho, motion)
    assert work.bound.tolist() == [0 * 30 + 2]
    # that motion at full speed (0.1): (0, 1) keeps slack 0.09 (near: < NEAR * 0.2), (2, 3) 0.29
    assert work.guess(r, rho).tolist() == [True, True, False] + [False] * 6
    work.forget()
    assert not work.guess(r, rho).any()


def test_grow_adds_the_broken_rows_and_those_near_breaking():
    rho = np.full(4, 0.1)
    r = rows([0, 0, 1], [1, 2, 3], [[1.0, 0.0]] * 3, [0.0, 0.0, 0.0])
    keep = np.array([True, False, False])
    dx = np.zeros((4, 2))
    assert not WorkingSet().grow(r, rho, keep, dx).any()  # every row left out holds (slack 0)
    dx[0, 0] = -1e-9  # (0, 2) broken by 1e-9; (0, 1) is kept whatever it does; (1, 3) holds at 0, near
    assert WorkingSet().grow(r, rho, keep, dx).tolist() == [False, True, True]


def config(dim=2):
    return PlannerConfig(
        dim=dim, dt=0.1, speeds=0.2, formulation="socp",
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=0.0),
        network=NetworkConfig(0.1, 0.6, "spanning_tree"), coverage=CoverageConfig(k=2, method="sum_smallest"),
        collision=CollisionConfig(0.01), solver=SolverConfig("auto"), max_backtracks=0)


def recorded(monkeypatch, n, m, dim, steps):
    """(the team's ProblemShape, the StepData of every solve of `steps` planner steps of a
    crowded bench instance)."""
    planner = Planner(config(dim))
    assert isinstance(planner.problem_for(n, m), ConicStep)
    shape = planner.problem_for(n, m).shape
    seen = []
    solve = ConicStep.solve

    def spy(self, data, solver, options):
        seen.append(data)
        return solve(self, data, solver, options)

    monkeypatch.setattr(ConicStep, "solve", spy)
    x, o = instance(n, m, dim, seed=3)
    for _ in range(steps):
        x = planner.step(x, o).waypoints
    monkeypatch.undo()
    return shape, seen


def whole(shape, data):
    """The same step with every collision row (no working set)."""
    return ConicStep(shape)._solve(data, {})


@pytest.mark.parametrize("dim", [2, 3])
def test_working_set_answers_are_the_whole_programs_optima(monkeypatch, dim):
    shape, solves = recorded(monkeypatch, 300 if dim == 2 else 500, 3, dim, steps=5)
    step = ConicStep(shape)
    laden = 0
    for data in solves:
        if data.collision is None or data.collision.size < working_set.MIN_ROWS or data.pushing:
            continue
        laden += 1
        got, ref = step.solve(data, "CLARABEL", {}), whole(shape, data)
        assert got.ok and ref.ok
        assert got.t == pytest.approx(ref.t, abs=1e-6 * max(1.0, abs(ref.t)))
        assert slack(data.collision, got.dx).min() >= -1e-7  # every row, also those never in the program
    assert laden >= 3


def test_a_guess_that_misses_binding_rows_is_grown_until_every_row_holds(monkeypatch):
    """With nothing guessed (no close pairs, no memory), the first program has no collision
    rows; its answer breaks some, the loop adds them, and the last answer is the whole
    program's optimum and keeps every row."""
    shape, solves = recorded(monkeypatch, 300, 3, 2, steps=3)
    data = next(d for d in solves[1:] if d.collision is not None and d.collision.size >= working_set.MIN_ROWS
                and not d.pushing)
    monkeypatch.setattr(working_set, "CLOSE", -1.0)
    step = ConicStep(shape)
    assert not step.work.guess(data.collision, np.asarray(data.rho)).any()
    got, ref = step.solve(data, "CLARABEL", {}), whole(shape, data)
    assert step.rounds >= 2
    assert got.t == pytest.approx(ref.t, abs=1e-6 * max(1.0, abs(ref.t)))
    assert slack(data.collision, got.dx).min() >= -1e-7
    # what it learnt: the rows that bind, a guess the next solve of this step needs no more than
    assert step.work.bound.size > 0
    again = ConicStep(shape)
    again.work = step.work
    again.solve(data, "CLARABEL", {})
    assert again.rounds == 1


def test_planner_steps_keep_separation_with_the_working_set():
    """A crowded team's run: no step brings a pair closer than d_min (or than it started, for
    pairs that start closer), measured from the positions."""
    planner = Planner(config())
    x, o = instance(300, 3, 2, seed=5)

    def closest(x):
        diff = x[:, None, :] - x[None, :, :]
        return float((np.sqrt((diff ** 2).sum(axis=2)) + np.eye(x.shape[0])).min())

    floor = min(0.01, closest(x))
    for _ in range(6):
        x = planner.step(x, o).waypoints
        assert closest(x) >= floor - 1e-9


@pytest.mark.parametrize("status,rounds", [("solver_error", 2), ("max_iterations", 2), ("infeasible", 1),
                                           ("stopped", 1), ("time_limit", 1)])
def test_a_failed_round_is_decided_by_the_whole_program_unless_it_says_enough(monkeypatch, status, rounds):
    """A numerical failure on part of the rows: the whole program is solved. Infeasible (the
    part is a relaxation: the whole is infeasible too), stopped (SIGTERM) and time_limit end
    the step at once."""
    from coordinator.solvers.outcome import SolveOutcome

    shape, solves = recorded(monkeypatch, 300, 3, 2, steps=4)
    step = ConicStep(shape)
    for data in solves[:-1]:  # the memory of the earlier steps
        step.solve(data, "CLARABEL", {})
    data = solves[-1]
    sizes = []
    real = ConicStep._solve

    def failing_once(self, part, options):
        sizes.append(part.collision.size)
        if len(sizes) == 1:
            return SolveOutcome(status, None, None, 1.0, 1.0)
        return real(self, part, options)

    monkeypatch.setattr(ConicStep, "_solve", failing_once)
    out = step.solve(data, "CLARABEL", {})
    assert step.rounds == rounds and len(sizes) == rounds
    assert sizes[0] < data.collision.size
    if rounds == 2:
        assert out.ok and sizes[1] == data.collision.size
    else:
        assert out.status == status and not out.ok and step.work.motion is None
