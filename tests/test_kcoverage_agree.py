"""The two k-coverage methods are the same guarantee: with a vanishing margin they have the
same feasible steps, so the least motion that reaches k-coverage is the same to tolerance."""

import numpy as np
import pytest

from coordinator.formulation.problem import ProblemShape, StepProblem
from test_planner import _kcov_values


@pytest.mark.parametrize("k", [2, 3])
def test_least_motion_to_k_coverage_agrees(k):
    rng = np.random.default_rng(100 + k)
    problems, compared = {}, 0
    for trial in range(20):
        n = int(rng.integers(k, 7))
        base = ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), "combinations", False)
        vals = _kcov_values(base, rng, 1e-9)
        motion = []
        for method in ("combinations", "sum_smallest"):
            shape = ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), method, False)
            problem = problems.setdefault(shape, StepProblem(shape))
            out = problem.solve_values(dict(vals), "CLARABEL", {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10})
            motion.append(None if not out.ok else float(np.linalg.norm(out.dx, axis=1).sum()))
        assert (motion[0] is None) == (motion[1] is None), (trial, motion)
        if motion[0] is not None:
            compared += 1
            assert motion[0] == pytest.approx(motion[1], abs=1e-5, rel=1e-4), (trial, motion)
    assert compared >= 5
