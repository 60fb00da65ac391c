"""Independent blocks of the cone program (coordinator/solvers/blocks.py) and the collision rows
two shorter ones imply (coordinator/solvers/pairs.py `implied_rows`).

Blocks: on the planner's own solves of teams around targets far apart (one crowd each), for
every combination of the cone program, split into blocks whatever their size and solved on one
thread and on several: the optimum is the one program's and the cvxpy reference's to 1e-6, and
the step keeps every row (checked from StepData alone). The split itself, on small programs
built by hand: which programs it refuses, rows in t alone in every block, a block without t,
small blocks solved together, a verdict from one block, the time limit over all of them.

Implied rows: against a plain search over every common neighbour; each row found implied is
never below its rhs where the rows kept hold (its least value over the kept rows and the step
cones, by cvxpy); and on packed crowds the program without them has the same optimum.
"""

import itertools
import zlib

import cvxpy as cp
import numpy as np
import pytest

import coordinator.solvers.blocks as blocks
import coordinator.solvers.socp_step as socp_step
from coordinator.formulation.problem import StepProblem
from coordinator.solvers.conic import Program
from coordinator.solvers.pairs import implied_rows, meeting_pairs
from coordinator.solvers.socp_step import ConicStep
from coordinator.step_rows import collision_rows
from test_fast_paths_agree import TIGHT, recorded, violation
from test_fold import COMBOS, acquiring_solves, config, spread


@pytest.fixture(autouse=True)
def any_size(monkeypatch):
    """Programs of any size may split here (blocks.MIN_ENTRIES keeps small ones whole)."""
    monkeypatch.setattr(blocks, "MIN_ENTRIES", 0)


def _split_spy(monkeypatch):
    """Every split's block count, recorded."""
    counts = []
    split = blocks.split

    def spy(*args, **kw):
        out = split(*args, **kw)
        counts.append(0 if out is None else len(out))
        return out

    monkeypatch.setattr(blocks, "split", spy)
    return counts


@pytest.mark.parametrize("formulation,collision,network,k,dim", COMBOS)
def test_blocks_solved_apart_have_the_one_programs_optimum(monkeypatch, formulation, collision, network, k, dim):
    rng = np.random.default_rng(zlib.crc32(repr(("blocks", formulation, collision, network, k, dim)).encode()))
    cfg = config(formulation, collision, network, k, dim)
    x, o = spread(rng, dim)
    backend, solves = recorded(monkeypatch, cfg, x, o, steps=3)
    assert backend is ConicStep
    monkeypatch.setattr(blocks, "MIN_ENTRIES", 0)  # again: recorded() undid the fixture's
    monkeypatch.setattr(socp_step, "FOLD", False)  # every agent in the program: crowds, not singletons
    monkeypatch.setattr(socp_step, "HOLD", False)
    counts = _split_spy(monkeypatch)
    compared = 0
    for step, data in solves:
        monkeypatch.setattr(blocks, "MIN_COLUMNS", 10**9)
        whole = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
        apart = [step.solve(data, "CLARABEL", {"max_threads": threads}) for threads in (1, 3)]
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        assert whole.ok == ref.ok and all(a.ok == ref.ok for a in apart), (whole.status, ref.status)
        if not ref.ok:
            continue
        compared += 1
        scale = 1e-6 * max(1.0, abs(ref.t))
        for a in apart:
            assert a.t == pytest.approx(whole.t, abs=scale) and a.t == pytest.approx(ref.t, abs=scale)
            assert violation(data, step.shape, a.dx, a.t) <= 1e-6
    assert compared >= 1
    assert max(counts) >= 2, "no program split: the test's teams do not reach the blocks"


# -- the split on programs built by hand -------------------------------------------------------

def _two_crowds(gains=(1.0, 2.0), bound=None, per=3):
    """max t s.t. t <= sum of each crowd's steps along +x (one row a crowd, t's coefficient 1),
    |dx_i| <= 1 (boxes as rows), t >= bound where given: crowd c's optimum is gains[c] * per."""
    prog = Program()
    cols = [prog.var(per) for _ in gains]
    t = prog.var(1)
    prog.maximise(t)
    for c, g in zip(cols, gains):  # t - g sum x <= 0
        prog.nonneg(np.zeros(per + 1), np.concatenate([[t], c + np.arange(per)]),
                    np.concatenate([[1.0], -g * np.ones(per)]), np.zeros(1))
        prog.nonneg(np.arange(per), c + np.arange(per), np.ones(per), np.ones(per))  # x <= 1
    if bound is not None:
        prog.nonneg(np.zeros(1), np.full(1, t), -np.ones(1), np.array([-bound]))
    return prog, t


def _feasible(prog, x, tol=1e-7) -> bool:
    """Whether b - A x is in the program's cones at x (nonnegative rows, second-order cones)."""
    rows, cols, vals = (np.concatenate(p) for p in (prog.rows, prog.cols, prog.vals))
    slack = np.concatenate(prog.b) - np.bincount(rows, weights=vals * x[cols], minlength=prog.height)
    start, ok = 0, True
    for kind, *rest in prog.cones:
        if kind == "l":
            ok &= bool(np.all(slack[start:start + rest[0]] >= -tol))
            start += rest[0]
        else:
            size, count = rest
            s = slack[start:start + size * count].reshape(count, size)
            ok &= bool(np.all(s[:, 0] >= np.linalg.norm(s[:, 1:], axis=1) - tol))
            start += size * count
    return ok


def test_two_crowds_give_the_least_of_their_optima(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    counts = _split_spy(monkeypatch)
    prog, t = _two_crowds()
    status, x, _ = prog.solve({})
    assert counts == [2]
    assert status == "optimal" and x[t] == pytest.approx(3.0, abs=1e-7) and _feasible(prog, x)
    assert np.all(x[:3] == pytest.approx(1.0, abs=1e-6))  # the bottleneck crowd at its optimum


def test_a_row_in_t_alone_is_in_every_block(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    prog, t = _two_crowds(bound=3.5)  # t >= 3.5 > crowd 0's optimum 3
    status, x, _ = prog.solve({})
    assert status == "infeasible" and x is None
    prog, t = _two_crowds(bound=2.5)
    status, x, _ = prog.solve({})
    assert status == "optimal" and x[t] == pytest.approx(3.0, abs=1e-7) and _feasible(prog, x)
    prog, t = _two_crowds(bound=1.0)
    prog.nonneg(np.zeros(1), np.full(1, t), np.ones(1), np.array([2.5]))  # and t <= 2.5: two such rows
    counts = _split_spy(monkeypatch)
    status, x, _ = prog.solve({})
    assert counts == [2]
    assert status == "optimal" and x[t] == pytest.approx(2.5, abs=1e-7) and _feasible(prog, x)


def test_a_block_whose_rows_have_no_t_is_only_made_feasible(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    prog, t = _two_crowds()
    free = prog.var(2)  # 1 <= y_0 + y_1 <= 2, y >= 0: rows without t
    prog.nonneg(np.array([0, 0, 1, 1, 2, 3]), free + np.array([0, 1, 0, 1, 0, 1]),
                np.array([1.0, 1.0, -1.0, -1.0, -1.0, -1.0]), np.array([2.0, -1.0, 0.0, 0.0]))
    counts = _split_spy(monkeypatch)
    status, x, _ = prog.solve({})
    assert counts == [3]
    assert status == "optimal" and x[t] == pytest.approx(3.0, abs=1e-7)
    y = x[free:free + 2]
    assert 1.0 - 1e-7 <= y.sum() <= 2.0 + 1e-7 and np.all(y >= -1e-7) and _feasible(prog, x)


@pytest.mark.parametrize("case", ["negative t", "t in a cone", "one block", "small blocks"])
def test_programs_that_are_not_split(monkeypatch, case):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 4 if case == "small blocks" else 1)
    prog, t = _two_crowds(gains=(1.0,) if case == "one block" else (1.0, 2.0))
    if case == "negative t":  # t enters a row with other columns with a coefficient < 0
        prog.nonneg(np.zeros(2), np.array([t, 0]), np.array([-1.0, 1.0]), np.array([5.0]))
    if case == "t in a cone":
        prog.soc(2, np.array([1, 1]), np.array([t, 0]), np.array([-1.0, -1.0]), np.array([10.0, 0.0]))
    counts = _split_spy(monkeypatch)
    status, x, _ = prog.solve({})
    assert counts == [0]
    assert status == "optimal" and _feasible(prog, x)


def test_a_program_with_psd_cones_is_not_split(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    prog, t = _two_crowds()
    prog.psd(2, np.array([0, 2]), np.array([0, 1]), np.array([-1.0, -1.0]), np.array([2.0, 0.0, 2.0]))
    rows, cols, vals = (np.concatenate(p) for p in (prog.rows, prog.cols, prog.vals))
    assert blocks.split(rows, cols, vals, np.concatenate(prog.b), prog.cones, prog.size, t) is None
    status, x, _ = prog.solve({})
    assert status == "optimal" and x[t] == pytest.approx(3.0, abs=1e-6)


def test_small_blocks_are_solved_together(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 3)
    prog, t = _two_crowds(gains=(1.0, 2.0, 0.5, 0.25), per=3)
    small = prog.var(1)  # a crowd of one column: t <= 4 y, y <= 1
    prog.nonneg(np.zeros(2), np.array([t, small]), np.array([1.0, -4.0]), np.zeros(1))
    prog.nonneg(np.zeros(1), np.array([small]), np.ones(1), np.ones(1))
    rows, cols, vals = (np.concatenate(p) for p in (prog.rows, prog.cols, prog.vals))
    parts = blocks.split(rows, cols, vals, np.concatenate(prog.b), prog.cones, prog.size, t)
    assert [p.cols.size for p in parts] == [4, 4, 4, 4, 2]  # 4 crowds of 3 (+ t), the one column (+ t)
    status, x, _ = prog.solve({})
    assert status == "optimal" and x[t] == pytest.approx(0.75, abs=1e-7) and _feasible(prog, x)


def _balls(gains=(1.0, 2.0), per=2, coef=1.0, free_first=False, bound=None):
    """max t s.t. t <= coef^-1 g_c (sum of crowd c's x-steps), each agent's step (x, y) in a
    ball of radius 1 (a second-order cone of 3 rows); free_first: a crowd without t (its step
    cone only, y_0 >= 0.5) whose columns come before t's."""
    prog = Program()
    free = prog.var(2) if free_first else None
    agents = [prog.var(2 * per) for _ in gains]
    t = prog.var(1)
    prog.maximise(t)
    for c, g in zip(agents, gains):  # coef t - g sum x_i <= 0
        prog.nonneg(np.zeros(per + 1), np.concatenate([[t], c + 2 * np.arange(per)]),
                    np.concatenate([[coef], -g * np.ones(per)]), np.zeros(1))
    if free is not None:  # -y_0 <= -0.5
        prog.nonneg(np.zeros(1), np.array([free]), -np.ones(1), -0.5 * np.ones(1))
    if bound is not None:
        prog.nonneg(np.zeros(1), np.full(1, t), -np.ones(1), np.array([-bound]))
    starts = [a + 2 * k for a in agents for k in range(per)] + ([free] if free is not None else [])
    for a in starts:  # (1, x, y) in Q^3
        prog.soc(3, np.array([1, 2]), np.array([a, a + 1]), -np.ones(2), np.array([1.0, 0.0, 0.0]))
    return prog, t, free


@pytest.mark.parametrize("coef", [1.0, 0.5])
def test_agents_step_cones_stay_whole_in_their_blocks(monkeypatch, coef):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 4)
    prog, t, _ = _balls(per=2, coef=coef)  # two crowds of 2 agents: 4 columns each (2 MIN + 1 in all)
    rows, cols, vals = (np.concatenate(p) for p in (prog.rows, prog.cols, prog.vals))
    parts = blocks.split(rows, cols, vals, np.concatenate(prog.b), prog.cones, prog.size, t)
    assert [(p.cols.size, p.A.shape[0], p.cones) for p in parts] == [(5, 7, [("l", 1), ("q", 3, 1), ("q", 3, 1)])] * 2
    status, x, _ = prog.solve({})
    assert status == "optimal" and x[t] == pytest.approx(2.0 / coef, abs=1e-6) and _feasible(prog, x)


def test_a_block_without_t_whose_columns_come_first(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 2)
    for bound in (None, 1.0):
        prog, t, free = _balls(free_first=True, bound=bound)
        counts = _split_spy(monkeypatch)
        status, x, _ = prog.solve({})
        assert counts == [3]
        assert status == "optimal" and x[t] == pytest.approx(2.0, abs=1e-6) and _feasible(prog, x)
        assert x[free] >= 0.5 - 1e-7


def test_a_row_of_no_column_is_kept_once(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    for b, want in ((1.0, "optimal"), (-1.0, "infeasible")):
        prog, t = _two_crowds()
        prog.nonneg(np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0), np.array([b]))  # 0 <= b
        counts = _split_spy(monkeypatch)
        status, x, _ = prog.solve({})
        assert counts == [2] and status == want


def test_programs_below_the_size_floor_are_solved_whole(monkeypatch):
    prog, t = _two_crowds(per=3)
    nnz = sum(r.size for r in prog.rows)
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 3)  # 7 columns = 2 * 3 + 1: just large enough
    monkeypatch.setattr(blocks, "MIN_ENTRIES", nnz)
    counts = _split_spy(monkeypatch)
    prog.solve({})
    monkeypatch.setattr(blocks, "MIN_ENTRIES", nnz + 1)
    prog.solve({})
    monkeypatch.setattr(blocks, "MIN_ENTRIES", 0)
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 4)
    prog.solve({})
    assert counts == [2, 0, 0]


def test_threads_for_the_blocks():
    assert blocks.threads_for({}, 3) == 3
    assert blocks.threads_for({}, 50) == blocks.MAX_THREADS
    assert blocks.threads_for({"max_threads": 0}, 3) == 3
    assert blocks.threads_for({"max_threads": 1}, 3) == 1
    assert blocks.threads_for({"max_threads": 2}, 5) == 2
    assert blocks.threads_for({"max_threads": 4}, 1) == 1
    assert blocks.threads_for({"max_threads": -2}, 3) == 3  # not a count: as if unset


@pytest.mark.parametrize("threads", [1, 2])
def test_the_worst_verdict_of_the_blocks_is_the_programs(threads):
    """blocks.solve's bookkeeping with a stand-in for Clarabel (pure code): x side by side, t the
    least, "optimal_inaccurate" if one block is, the first failure otherwise."""
    prog, t = _two_crowds()
    rows, cols, vals = (np.concatenate(p) for p in (prog.rows, prog.cols, prog.vals))
    saved = blocks.MIN_COLUMNS
    blocks.MIN_COLUMNS = 1
    try:
        parts = blocks.split(rows, cols, vals, np.concatenate(prog.b), prog.cones, prog.size, t)
    finally:
        blocks.MIN_COLUMNS = saved
    answers = {0: ("optimal", np.array([1.0, 2.0, 3.0, 5.0])), 1: ("optimal_inaccurate", np.array([4.0, 5.0, 6.0, 7.0]))}
    run = lambda block: answers[int(block.cols[0] >= 3)]  # noqa: E731
    status, x = blocks.solve(parts, prog.size, t, run, threads)
    assert status == "optimal_inaccurate" and np.array_equal(x, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 5.0])
    answers[0] = ("infeasible", None)
    assert blocks.solve(parts, prog.size, t, run, threads) == ("infeasible", None)


def test_a_time_limit_is_on_the_whole_solve(monkeypatch):
    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    prog, t = _two_crowds()
    status, x, _ = prog.solve({"time_limit": 1e-9, "max_threads": 1})
    assert status == "time_limit" and x is None


# -- implied rows ----------------------------------------------------------------------------

def _slow_implied(i, j, u, rhs, rho, room=1e-6):
    """Every row against every common neighbour (the definition, one triple at a time)."""
    rows = {}
    for p, (a, b) in enumerate(zip(i.tolist(), j.tolist())):
        rows[(a, b)], rows[(b, a)] = (p, 1.0), (p, -1.0)
    nbr = {}
    for a, b in zip(i.tolist(), j.tolist()):
        nbr.setdefault(a, set()).add(b)
        nbr.setdefault(b, set()).add(a)
    out = np.zeros(i.size, dtype=bool)
    for p, (a, b) in enumerate(zip(i.tolist(), j.tolist())):
        for k in nbr[a] & nbr[b]:
            p1, s1 = rows[(a, k)]
            p2, s2 = rows[(k, b)]
            if not (rhs[p1] > rhs[p] and rhs[p2] > rhs[p]):
                continue
            low = (rhs[p1] + rhs[p2] - np.linalg.norm(u[p] - s1 * u[p1]) * (rho[a] + rho[k])
                   - np.linalg.norm(u[p] - s2 * u[p2]) * (rho[k] + rho[b]))
            if low >= rhs[p] + room * (rho[a] + rho[b]):
                out[p] = True
                break
    return out


def _crowd(seed, n, d, spacing, rho):
    """n agents packed at about `spacing` in R^d (jittered grid), their collision rows for
    d_min = spacing and step bounds rho."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n ** (1.0 / d)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * d, indexing="ij"), axis=-1).reshape(-1, d)[:n]
    x = spacing * (grid + rng.uniform(-0.2, 0.2, (n, d)))
    r = np.full(n, rho) * rng.uniform(0.5, 1.0, n)
    return x, r, collision_rows(x, r, spacing, push=False)


@pytest.mark.parametrize("seed,d,rho", [(0, 2, 0.02), (1, 2, 0.02), (2, 3, 0.02), (3, 2, 0.02), (7, 2, 0.008),
                                        (8, 3, 0.03), (9, 2, 0.05)])
def test_implied_rows_are_the_definitions(seed, d, rho):
    x, r, rows = _crowd(seed, 60 if d == 2 else 64, d, 0.01, rho)
    fast = implied_rows(rows.i, rows.j, rows.u, rows.rhs, r)
    slow = _slow_implied(rows.i, rows.j, rows.u, rows.rhs, r)
    assert fast.any()
    assert np.array_equal(fast, slow)
    few = implied_rows(rows.i, rows.j, rows.u, rows.rhs, r, nearest=2)
    assert np.all(few <= fast) and few.sum() < fast.sum()  # fewer neighbours looked at: a subset


@pytest.mark.parametrize("seed,d", [(4, 2), (5, 3)])
def test_an_implied_row_holds_wherever_the_kept_rows_do(seed, d):
    x, r, rows = _crowd(seed, 30 if d == 2 else 27, d, 0.01, 0.02)
    implied = implied_rows(rows.i, rows.j, rows.u, rows.rhs, r, room=0.0)
    assert implied.any()
    keep = ~implied
    dx = cp.Variable((x.shape[0], d))
    cons = [cp.norm(dx, 2, axis=1) <= r,
            cp.sum(cp.multiply(rows.u[keep], dx[rows.i[keep]] - dx[rows.j[keep]]), axis=1) >= rows.rhs[keep]]
    for p in np.flatnonzero(implied)[:12]:
        lhs = rows.u[p] @ (dx[rows.i[p]] - dx[rows.j[p]])
        cp.Problem(cp.Minimize(lhs), cons).solve(solver="CLARABEL")
        assert lhs.value >= rows.rhs[p] - 1e-7


@pytest.mark.parametrize("middle", [0, 1, 2])
def test_the_agent_between_may_have_any_index(middle):
    """Three agents on a line 0.01 apart, the middle one numbered 0, 1 or 2 (the edge looked
    up is then the first, a middle or the last of the sorted keys), and a fourth agent out of
    everyone's reach but the first's (a lookup past every key)."""
    order = [k for k in range(3) if k != middle]
    x = np.zeros((4, 2))
    x[order[0]], x[middle], x[order[1]] = [0.0, 0.0], [0.01, 0.0], [0.02, 0.0]
    x[3] = [-0.011, 0.0]
    r = np.full(4, 0.006)
    rows = collision_rows(x, r, 0.01, push=False)
    got = implied_rows(rows.i, rows.j, rows.u, rows.rhs, r)
    far = (np.minimum(*order), np.maximum(*order))
    want = (rows.i == far[0]) & (rows.j == far[1])
    assert np.array_equal(got, want | _slow_implied(rows.i, rows.j, rows.u, rows.rhs, r)) and got[want].all()


def test_small_random_teams_match_the_definition():
    """Teams of 4-8 agents in a 0.03 square, step bounds drawn from {0, 0.002, 0.01, 0.02}: rows
    out of some pairs' reach, lookups of rows that are not there."""
    for seed in range(150):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(4, 9))
        x = rng.uniform(0.0, 0.03, (n, 2))
        r = rng.choice([0.0, 0.002, 0.01, 0.02], n)
        rows = collision_rows(x, r, 0.01, push=False)
        fast = implied_rows(rows.i, rows.j, rows.u, rows.rhs, r)
        assert np.array_equal(fast, _slow_implied(rows.i, rows.j, rows.u, rows.rhs, r)), seed


def test_rows_of_equal_length_never_imply_each_other():
    """Agent 0 and two agents at one point 0.012 away, those two still (rho 0): the rows (0, 1)
    and (0, 2) are equal and (1, 2) has rhs 0, so with no room each of the first two would imply
    the other through the third agent; only a shorter row may imply one (else both would go)."""
    x = np.array([[0.0, 0.0], [0.012, 0.0], [0.012, 0.0]])
    r = np.array([0.01, 0.0, 0.0])
    rows = collision_rows(x, r, 0.01, push=False)
    assert rows.size == 3
    assert not implied_rows(rows.i, rows.j, rows.u, rows.rhs, r, room=0.0).any()
    # the mover numbered 1, with a still neighbour of its own (agent 3, 0.009 off): the row (1, 2)
    # is then looked at from agent 2, through 0, and it is the row (0, 1) beyond that ties
    x = np.array([[0.012, 0.0], [0.0, 0.0], [0.012, 0.0], [-0.009, 0.0]])
    r = np.array([0.0, 0.01, 0.0, 0.0])
    rows = collision_rows(x, r, 0.01, push=False)
    assert rows.size == 4
    assert not implied_rows(rows.i, rows.j, rows.u, rows.rhs, r, room=0.0).any()


def test_the_room_is_for_both_ends_step_bounds():
    """The room asked of an implication is room (rho_i + rho_j): found by bisection, the room at
    which the far row of three agents nearly on a line stops being implied is its margin
    divided by rho_i + rho_j, for unequal bounds."""
    x = np.array([[0.0, 0.0], [0.01, 0.0005], [0.02, 0.0]])
    r = np.array([0.002, 0.0045, 0.01])
    rows = collision_rows(x, r, 0.01, push=False)
    far = np.flatnonzero((rows.i == 0) & (rows.j == 2))

    def implied(room):
        return bool(implied_rows(rows.i, rows.j, rows.u, rows.rhs, r, room=room)[far][0])

    assert implied(0.0)
    lo, hi = 0.0, 10.0
    assert not implied(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if implied(mid) else (lo, mid)
    p1 = np.flatnonzero((rows.i == 0) & (rows.j == 1))[0]
    p2 = np.flatnonzero((rows.i == 1) & (rows.j == 2))[0]
    u = rows.u[far[0]]
    low = (rows.rhs[p1] + rows.rhs[p2] - np.linalg.norm(u - rows.u[p1]) * (r[0] + r[1])
           - np.linalg.norm(u - rows.u[p2]) * (r[1] + r[2]))
    assert lo == pytest.approx((low - rows.rhs[far[0]]) / (r[0] + r[2]), rel=1e-9)


def test_rows_that_no_shorter_pair_explains_are_kept():
    # three agents on a line 0.01 apart (d_min 0.01): (0, 2) is implied through 1; turn the
    # middle one aside and it is not
    x = np.array([[0.0, 0.0], [0.01, 0.0], [0.02, 0.0]])
    r = np.full(3, 0.006)  # (0, 2) is a row: 0.02 <= 0.01 + 2 * 0.006
    rows = collision_rows(x, r, 0.01, push=False)
    far = np.flatnonzero((rows.i == 0) & (rows.j == 2))
    assert implied_rows(rows.i, rows.j, rows.u, rows.rhs, r)[far].all()
    x[1, 1] = 0.006
    rows = collision_rows(x, r, 0.01, push=False)
    far = np.flatnonzero((rows.i == 0) & (rows.j == 2))
    assert not implied_rows(rows.i, rows.j, rows.u, rows.rhs, r)[far].any()


@pytest.mark.parametrize("k,dim", list(itertools.product((None, 2), (2, 3))))
def test_the_program_without_implied_rows_has_the_same_optimum(monkeypatch, k, dim):
    """A crowd packed closer than the rows' reach (d_min 0.01, steps 0.02): the planner's own
    solves, with and without the implied rows, against the cvxpy reference."""
    rng = np.random.default_rng(zlib.crc32(repr(("implied", k, dim)).encode()))
    cfg = config("socp", 0.01, None, k, dim)
    o = np.zeros((2, dim))
    o[1, 0] = 0.3
    grid = np.stack(np.meshgrid(np.arange(5), np.arange(4), indexing="ij"), axis=-1).reshape(-1, 2)
    blob = np.zeros((20, dim))
    blob[:, :2] = 0.0125 * grid + rng.uniform(-0.001, 0.001, (20, 2))
    x = np.concatenate([o[0] + blob, o[1] + blob])
    x[:20, 0] -= 0.19 + 0.05  # a crowd outside each target's standoff, agents 0.0125 apart
    x[20:, 0] += 0.19
    backend, solves = recorded(monkeypatch, cfg, x, o, steps=2)
    assert backend is ConicStep
    monkeypatch.setattr(socp_step, "IMPLIED_DENSITY", 0.0)
    found = 0
    for step, data in solves:
        layout = socp_step._Layout(data, step.shape)
        found += 0 if layout.implied is None else int(layout.implied.sum())
        fast = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "IMPLIED_DENSITY", 1e9)
        every = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "IMPLIED_DENSITY", 0.0)
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        assert fast.ok == every.ok == ref.ok
        if not ref.ok:
            continue
        scale = 1e-6 * max(1.0, abs(ref.t))
        assert fast.t == pytest.approx(every.t, abs=scale) and fast.t == pytest.approx(ref.t, abs=scale)
        assert violation(data, step.shape, fast.dx, fast.t) <= 1e-6
    assert found > 0, "no row was implied: the crowd is not packed closer than the rows' reach"


def test_meeting_pairs_of_a_crowd_include_pairs_across_a_neighbour():
    """The premise: at d_min 0.01 and steps of 0.02 a row reaches 0.05, five spacings."""
    x, r, rows = _crowd(6, 100, 2, 0.01, 0.02)
    i, j, dist = meeting_pairs(x, r, 0.01)
    assert dist.max() > 0.03 and i.size > 4 * x.shape[0]


@pytest.mark.parametrize("threads", [1, 3])
def test_the_stop_flag_ends_every_blocks_solve(monkeypatch, threads):
    """SIGTERM / Ctrl-C set outcome.STOP (swarm/run/cli.py): each block's solve ends at its next
    iteration, on whichever thread, and the program reports "stopped" (the planner holds)."""
    from coordinator.solvers.outcome import STOP

    monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
    prog, t = _two_crowds()
    STOP.set()
    try:
        status, x, _ = prog.solve({"max_threads": threads})
    finally:
        STOP.clear()
    assert status == "stopped" and x is None


@pytest.mark.parametrize("objective", ["max_min_coverage", "min_motion", "min_trace_covariance"])
def test_every_objective_acquiring_and_tracking(monkeypatch, objective):
    """The other objectives, from a start where target 0 is unseen (acquiring, the cost -t;
    then tracking), every block whatever its size: under the cost -t the program's optimum is
    the one program's, and max_min_coverage splits while tracking; min_motion and
    min_trace_covariance (their own costs) are never split; every row holds."""
    solves = acquiring_solves(monkeypatch, objective, None, 2, zlib.crc32(repr(("blocks", objective)).encode()))
    monkeypatch.setattr(blocks, "MIN_ENTRIES", 0)
    monkeypatch.setattr(socp_step, "FOLD", False)
    monkeypatch.setattr(socp_step, "HOLD", False)
    counts = _split_spy(monkeypatch)
    split = {True: 0, False: 0}
    for step, data in solves:
        monkeypatch.setattr(blocks, "MIN_COLUMNS", 10**9)
        whole = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
        before = len(counts)
        apart = step.solve(data, "CLARABEL", {})
        split[data.acquire] += sum(c >= 2 for c in counts[before:])
        assert apart.ok and whole.ok
        if data.acquire or objective == "max_min_coverage":
            assert apart.t == pytest.approx(whole.t, abs=1e-6 * max(1.0, abs(whole.t)))
        assert violation(data, step.shape, apart.dx, apart.t if apart.t is not None else -np.inf) <= 1e-6
    # (acquiring, the weights' Gaussian tails pull every agent toward several targets: one block)
    assert (split[False] > 0) == (objective == "max_min_coverage")
    assert any(d.acquire for _, d in solves) and any(not d.acquire for _, d in solves)


@pytest.mark.parametrize("options, field", [('{ max_threads = "two" }', "max_threads"), ("{ max_threads = -1 }", "max_threads"),
                                            ("{ max_threads = 1.5 }", "max_threads"), ('{ tol_gap_abs = "tight" }', "tol_gap_abs"),
                                            ('{ verbose = "yes" }', "verbose")])
def test_a_clarabel_option_of_the_wrong_type_is_one_line_naming_it(tmp_path, options, field):
    """`swarm sim` of a scenario whose [solver] option is one of Clarabel's settings with the
    wrong type or range: exit 2 and one line that names the file and the field (Clarabel's own
    check, before the run), not a traceback at the first solve. The right types run."""
    import subprocess
    import sys

    from swarm.scenario import SCENARIO_DIR

    base = (SCENARIO_DIR / "large-full.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(base + f'\n[solver]\nname = "auto"\noptions = {options}\n')
    res = subprocess.run([sys.executable, "-m", "swarm.run.cli", "sim", str(bad), "--steps", "1"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert f"bad.toml: solver.options.{field}: expected " in lines[0] and ", got " in lines[0]


def test_clarabel_options_of_the_right_type_pass_the_check():
    from coordinator.errors import ConfigError
    from coordinator.solvers.conic import check_options

    check_options({"max_threads": 1, "time_limit": 5, "tol_gap_abs": 1e-7, "verbose": False, "max_iters": "x"})
    with pytest.raises(ConfigError, match=r"^solver\.options\.max_iter: expected an integer >= 0"):
        check_options({"max_iter": 2.5})
    with pytest.raises(ConfigError, match=r"^solver\.options\.max_iter: expected"):  # past a key not Clarabel's
        check_options({"max_iters": "x", "max_iter": 2.5})


# -- Clarabel's KKT solver -------------------------------------------------------------------

def test_the_kkt_solver_by_the_programs_width():
    """QDLDL up to LDL_COLUMNS columns, above Clarabel's own choice; one thread either way (faer's
    two threads yield to each other on this machine: docs/performance.md, session 16)."""
    from coordinator.solvers import conic

    assert conic.linear_solver(1) == conic.linear_solver(conic.LDL_COLUMNS) == {"direct_solve_method": "qdldl",
                                                                                 "max_threads": 1}
    assert conic.linear_solver(conic.LDL_COLUMNS + 1) == {"direct_solve_method": "auto", "max_threads": 1}


def _settings_spy(monkeypatch):
    """The options of every Clarabel run of conic (the real runs: the spy only records)."""
    from coordinator.solvers import conic

    seen, run = [], conic._run

    def spy(clarabel, P, q, A, b, cones, options):
        seen.append(dict(options))
        return run(clarabel, P, q, A, b, cones, options)

    monkeypatch.setattr(conic, "_run", spy)
    return seen


def test_clarabel_gets_that_solver_unless_the_scenario_sets_its_own(monkeypatch):
    from coordinator.solvers import conic

    seen = _settings_spy(monkeypatch)
    answers = {}
    for name, width, options in [("narrow", None, {}), ("wide", 0, {}),
                                 ("scenario", None, {"direct_solve_method": "faer", "max_threads": 2})]:
        if width is not None:
            monkeypatch.setattr(conic, "LDL_COLUMNS", width)
        prog, t = _two_crowds()
        status, x, _ = prog.solve(options)
        assert status == "optimal"
        answers[name] = x
    narrow, wide, scenario = seen
    assert narrow["direct_solve_method"] == "qdldl" and narrow["max_threads"] == 1
    assert wide["direct_solve_method"] == "auto" and wide["max_threads"] == 1
    assert scenario["direct_solve_method"] == "faer" and scenario["max_threads"] == 2
    assert all(conic.FAST.items() <= o.items() for o in seen)
    prog, t = _two_crowds()  # the width is the columns: 7 here, against 8 rows
    monkeypatch.setattr(conic, "LDL_COLUMNS", prog.size)
    assert prog.solve({})[0] == "optimal" and seen[-1]["direct_solve_method"] == "qdldl"
    monkeypatch.setattr(conic, "LDL_COLUMNS", prog.size - 1)
    assert prog.solve({})[0] == "optimal" and seen[-1]["direct_solve_method"] == "auto"
    for x in answers.values():
        assert x[-1] == pytest.approx(3.0, abs=1e-7)  # the crowds' least optimum, 1 * 3, whichever solver


def test_the_retry_with_clarabels_defaults_keeps_the_solver(monkeypatch):
    """A numerical failure (here: an iteration limit) is solved once more without FAST, with the
    same KKT solver."""
    from coordinator.solvers import conic

    seen = _settings_spy(monkeypatch)
    prog, t = _two_crowds()
    status, x, _ = prog.solve({"max_iter": 1})
    assert status == "max_iterations" and x is None
    first, retry = seen
    assert conic.FAST.items() <= first.items() and not conic.FAST.keys() & retry.keys()
    assert first["direct_solve_method"] == retry["direct_solve_method"] == "qdldl" and retry["max_threads"] == 1


def test_a_scenario_that_sets_every_fast_setting_gets_no_retry(monkeypatch):
    """The retry is with Clarabel's defaults for what FAST changes; a scenario that sets all of
    it (here FAST is max_iter alone) has chosen them, and its failure stands."""
    from coordinator.solvers import conic

    monkeypatch.setattr(conic, "FAST", {"max_iter": 3})
    seen = _settings_spy(monkeypatch)
    for options in ({"max_iter": 1}, {"max_iter": 1, "verbose": False}):  # all of FAST, and more
        seen.clear()
        prog, t = _two_crowds()
        status, x, _ = prog.solve(options)
        assert status == "max_iterations" and len(seen) == 1 and seen[0]["max_iter"] == 1
    monkeypatch.setattr(conic, "FAST", {"max_iter": 1, "verbose": False})  # the scenario sets none of it
    seen.clear()
    prog, t = _two_crowds()
    status, x, _ = prog.solve({})
    assert len(seen) == 2 and "max_iter" not in seen[1]  # the retry, with Clarabel's own limit, solves it
    assert status == "optimal" and x[-1] == pytest.approx(3.0, abs=1e-7)


def test_only_the_kkt_solver_lists_what_clarabel_has(monkeypatch):
    """Another setting Clarabel's constructor refused would be named with Clarabel's reason and
    no list (this Clarabel refuses none: the reason comes from a stand-in here)."""
    from coordinator.errors import ConfigError
    from coordinator.solvers import conic

    monkeypatch.setattr(conic, "_refused", lambda clarabel, options: "out of range" if "tol_feas" in options else "")
    with pytest.raises(ConfigError) as err:
        conic.check_options({"tol_feas": 1e-3})
    assert str(err.value) == "solver.options.tol_feas: Clarabel refuses 0.001 (out of range)"


@pytest.mark.parametrize("method, why", [("mkl", "not available"), ("bogus", "Bad value"), ("QDLDL", "Bad value")])
def test_a_kkt_solver_clarabel_lacks_is_one_line_naming_the_ones_it_has(method, why):
    """Clarabel takes any string for direct_solve_method and refuses it only at its constructor
    (a traceback at the first solve): the check builds it once."""
    from coordinator.errors import ConfigError
    from coordinator.solvers.conic import check_options

    with pytest.raises(ConfigError) as err:
        check_options({"direct_solve_method": method})
    line = str(err.value)
    assert line.startswith(f"solver.options.direct_solve_method: Clarabel refuses {method!r} (") and why in line
    has = line.split("; this Clarabel has ")[-1].split(", ")
    assert {"auto", "qdldl"} <= set(has) and method not in has and "\n" not in line
    check_options({"direct_solve_method": "faer", "max_threads": 1})  # what it has passes


def test_swarm_sim_with_a_kkt_solver_clarabel_lacks_is_one_line(tmp_path):
    import subprocess
    import sys

    from swarm.scenario import SCENARIO_DIR

    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIO_DIR / "large-full.toml").read_text()
                   + '\n[solver]\nname = "auto"\noptions = { direct_solve_method = "bogus" }\n')
    res = subprocess.run([sys.executable, "-m", "swarm.run.cli", "sim", str(bad), "--steps", "1"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert "bad.toml: solver.options.direct_solve_method: Clarabel refuses 'bogus'" in lines[0]
