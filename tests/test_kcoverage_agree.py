"""The two k-coverage methods are the same guarantee: both are > 0 on exactly the same set of
steps, and their bounds are nested. For target j with combination leaf weights c (the mean
f_V^t of each (n-k+1)-subset), sum_smallest asks c_(1) >= b and combinations asks
lambda2(star(c)) >= b; by interlacing c_(1) <= lambda2(star(c)) <= 1.5 c_(1). So

    sum_smallest at b  is feasible  =>  combinations at b is   (m_comb(b) <= m_sum(b)),
    combinations at b  is feasible  =>  sum_smallest at b / 1.5 is (m_sum(b / 1.5) <= m_comb(b)),

for the least motions m, exactly, on every instance. The bound is large enough (1e-3) that
the motions (1e-4 to 1e-1) are four orders above the solver's tolerance, and the tolerance
below is 1e-6 relative: a method that asks for a different quantity fails (issue #18: at the
former bound 1e-9 every motion was 1e-12 to 4e-7, far below its abs=1e-5 tolerance)."""

import numpy as np
import pytest

from coordinator.formulation.problem import ProblemShape, StepProblem
from test_planner import _kcov_values

BOUND = 1e-3
OPTIONS = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}


def _least_motion(problems, n, k, method, vals):
    shape = ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), method, False)
    problem = problems.setdefault(shape, StepProblem(shape))
    out = problem.solve_values(dict(vals), "CLARABEL", OPTIONS)
    return None if not out.ok else float(np.linalg.norm(out.dx, axis=1).sum())


def _leq(a, b):
    """a <= b to the solver's tolerance (1e-6 relative, 1e-9 absolute)."""
    return a <= b * (1 + 1e-6) + 1e-9


@pytest.mark.parametrize("k", [2, 3])
def test_least_motion_to_k_coverage_agrees(k):
    rng = np.random.default_rng(100 + k)
    problems, compared, moved = {}, 0, 0
    for trial in range(20):
        n = int(rng.integers(k, 7))
        base = ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), "combinations", False)
        vals = _kcov_values(base, rng, BOUND)
        comb = _least_motion(problems, n, k, "combinations", vals)
        total = _least_motion(problems, n, k, "sum_smallest", vals)
        relaxed = _least_motion(problems, n, k, "sum_smallest", {**vals, "b_cov": BOUND / 1.5})
        if total is not None:  # sum_smallest at b feasible => combinations at b, with no more motion
            assert comb is not None and _leq(comb, total), (trial, comb, total)
        if comb is not None:  # combinations at b feasible => sum_smallest at b / 1.5
            assert relaxed is not None and _leq(relaxed, comb), (trial, relaxed, comb)
            compared += 1
            moved += comb > 1e-5
    assert compared >= 5 and moved >= 3  # the comparisons were made on steps that had to move
