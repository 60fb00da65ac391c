"""k-coverage by combinations (eq. 16-17) on the sparse cone program (socp_step._combinations,
_star): lambda2 of each target's star >= t as second-order cones, exact.

- The tree of parallel sums (_star) against the eigenvalues of the star: for random leaves
  (spread, equal, one negative as linearised weights can be, one leaf), max t is the least
  eigenvalue of L + 2 11^T (the reference's shift form) to 1e-6 (Clarabel's default tolerances).
- On the planner's own solves, k in {1, 2} x {SOCP, SDP} x collision x spanning tree x R^2/R^3:
  the program's optimum equals the unfolded program's, the blocks' (split however small) and
  the cvxpy reference's (the star LMI) to 1e-6, and every row holds, checked from StepData
  alone (test_fast_paths_agree.violation: each star's eigenvalues at the step).
- k >= 3 by combinations stays off the cone program (its leaves are the agent pairs).
"""

from __future__ import annotations

import itertools
import zlib
from dataclasses import replace

import numpy as np
import pytest

from coordinator import graph
from coordinator.formulation.problem import StepProblem
from coordinator.planner import Planner
from coordinator.solvers import blocks, socp_step
from coordinator.solvers.conic import Program
from coordinator.solvers.socp_step import ConicStep
from test_fast_paths_agree import TIGHT, recorded, violation
from test_fold import config, spread


def _star_optimum(leaves: np.ndarray, cap: float = 5.0) -> float:
    """max t s.t. lambda2 of the star with these (constant) leaves >= t, t <= cap, by _star."""
    q = leaves.size
    prog = Program()
    t = prog.var(1)
    prog.maximise(t)
    prog.nonneg(np.zeros(1, dtype=np.int64), np.array([t]), np.array([1.0]), np.array([cap]))
    cols = np.full((q + 1, 1), t)
    vals = np.concatenate([-np.ones((q, 1)), [[1.0 / (q + 1)]]])
    socp_step._star(prog, cols, vals, np.append(leaves, 0.0))
    status, x, _ = prog.solve({})
    assert status in ("optimal", "optimal_inaccurate"), status  # (almost solved: 1 in 33 here, to 1e-8)
    return float(x[t])


def _shift_value(leaves: np.ndarray, cap: float = 5.0) -> float:
    """The largest t with L + 2 11^T - t I >= 0 (the reference's shift form), capped."""
    q = leaves.size
    return min(cap, float(np.linalg.eigvalsh(graph.star_laplacian(leaves) + 2.0 * np.ones((q + 1, q + 1)))[0]))


@pytest.mark.parametrize("case", ["spread", "close", "equal", "negative", "one", "two", "zeros"])
def test_the_tree_of_parallel_sums_is_the_stars_lambda2(case):
    rng = np.random.default_rng(zlib.crc32(case.encode()))
    for _ in range(25):
        q = {"one": 1, "two": 2}.get(case, int(rng.integers(3, 70)))
        leaves = rng.uniform(0.0, 1.0, q)
        if case == "close":
            leaves = rng.uniform(0.3, 0.3001, q)
        elif case == "equal":
            leaves[:] = leaves[0]
        elif case == "negative":
            leaves[int(rng.integers(q))] = -rng.uniform(0.01, 0.5)
        elif case == "zeros":
            leaves[rng.uniform(size=q) < 0.4] = 0.0
        assert _star_optimum(leaves) == pytest.approx(_shift_value(leaves), abs=1e-6)
        if case not in ("negative",) and q > 1:  # and it is graph.star_lambda2 (the exact check's)
            assert _star_optimum(leaves) == pytest.approx(graph.star_lambda2(leaves), abs=1e-6)


def test_an_odd_and_an_even_count_of_leaves_alike():
    """The item left over at a level of the tree goes up as it is: every count from 1 to 33."""
    rng = np.random.default_rng(7)
    for q in range(1, 34):
        leaves = rng.uniform(0.1, 0.9, q)
        assert _star_optimum(leaves) == pytest.approx(_shift_value(leaves), abs=1e-6), q


COMBOS = [c for c in itertools.product(("socp", "sdp"), (None, 0.06), (None, "spanning_tree"), (1, 2), (2, 3))]


@pytest.mark.parametrize("formulation,collision,network,k,dim", COMBOS)
def test_combinations_on_the_cone_program_are_the_reference(monkeypatch, formulation, collision, network, k, dim):
    rng = np.random.default_rng(zlib.crc32(repr(("star", formulation, collision, network, k, dim)).encode()))
    cfg = config(formulation, collision, network, k, dim, method="combinations")
    x, o = spread(rng, dim)
    backend, solves = recorded(monkeypatch, cfg, x, o, steps=3)
    assert backend is ConicStep
    compared = folded = split = 0
    for step, data in solves:
        folded += socp_step._Layout(data, step.shape).folded.size
        fast = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(socp_step, "FOLD", False)
        monkeypatch.setattr(socp_step, "HOLD", False)
        whole = step.solve(data, "CLARABEL", {})
        monkeypatch.setattr(blocks, "MIN_ENTRIES", 0)
        monkeypatch.setattr(blocks, "MIN_COLUMNS", 1)
        counts = []
        real = blocks.split
        monkeypatch.setattr(blocks, "split", lambda *a: counts.append(real(*a)) or counts[-1])
        apart = step.solve(data, "CLARABEL", {"max_threads": 2})
        split += int(bool(counts and counts[-1] is not None and len(counts[-1]) >= 2))
        monkeypatch.undo()
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        assert fast.ok == whole.ok == apart.ok == ref.ok, (fast.status, whole.status, apart.status, ref.status)
        if not ref.ok:
            continue
        compared += 1
        scale = 1e-6 * max(1.0, abs(ref.t))
        for got in (fast, whole, apart):
            assert got.t == pytest.approx(ref.t, abs=scale)
            assert violation(data, step.shape, got.dx, got.t) <= 1e-6
    assert compared >= 1
    assert folded > 0 and split > 0, (folded, split)


def test_combinations_stay_off_the_cone_program_past_k_2():
    """k = 3 by combinations has the agent pairs as leaves: not the cone program (the structured
    interior point's star LMIs or the reference); k <= 2 is, at any team size."""
    for n in (8, 150, 1000):
        assert Planner(config("socp", 0.06, "spanning_tree", 2, 2, method="combinations")).backend(n, 3) == "cone"
        assert Planner(config("socp", 0.06, "spanning_tree", 3, 2, method="combinations")).backend(n, 3) != "cone"
    assert Planner(config("sdp", None, None, (1, 2), 2, method="combinations")).backend(20, 2) == "cone"


@pytest.mark.parametrize("idle", [0, 1, 2, 3])
@pytest.mark.parametrize("k", [1, 2])
@pytest.mark.parametrize("seeing", [4, 5])  # an odd and an even count of the tree's items
def test_agents_that_see_nothing_share_one_leaf_value(monkeypatch, idle, k, seeing):
    """One target (its star bounds t): none, 1, 2 or 3 agents far away (their leaves are one value, a
    single leaf or c copies of it) and one exactly at the standoff (a weight of 1 with no
    gradient: a leaf of its own although nothing pulls it); the cone program's optimum is the
    star LMI's, folded or not. The steps are short (speed 0.01): with room to move, the optimum
    ties the two smallest leaves, where lambda2 is the smallest whatever the others are."""
    o = np.zeros((1, 2))
    angle = np.array([0.3, 1.4, 2.6, 4.0, 5.2])[:seeing]
    radius = np.array([0.15, 0.26, 0.17, 0.23, 0.19])[:seeing]
    band = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    far = np.array([[1.0, 0.5], [1.2, -0.4], [-1.1, 0.7]])[:idle]
    x = np.concatenate([band, [[0.2, 0.0]], far])
    cfg = replace(config("socp", None, None, k, 2, method="combinations"), speeds=0.01)
    backend, solves = recorded(monkeypatch, cfg, x, o, steps=2)
    assert backend is ConicStep
    data = solves[0][1]
    at = seeing  # the agent at the standoff
    assert np.sum(data.at.f[:, 0] == 0.0) == idle and data.at.f[at, 0] == 1.0 and not np.any(data.at.g[at, 0])
    compared = 0
    for step, data in solves:
        ref = StepProblem(step.shape).solve(data, "CLARABEL", TIGHT)
        for fold in (True, False):
            monkeypatch.setattr(socp_step, "FOLD", fold)
            got = step.solve(data, "CLARABEL", {})
            assert got.ok == ref.ok
            if ref.ok:
                compared += 1
                assert got.t == pytest.approx(ref.t, abs=1e-6 * max(1.0, abs(ref.t)))
                assert violation(data, step.shape, got.dx, got.t) <= 1e-6
    assert compared >= 2
