"""The SOCP certificate is never negative (issue #18): at the optimum the computed duality gap
Phi(lam)/n - s is 0 up to rounding, and about one instance in forty rounds it below 0 (-1e-17);
the reported gap is a bound on the distance to the optimum, so it is clamped at 0 -- both in
_finish (the active-set Newton and the interior point) and in _single (one target per agent).
Kills the survivors `max(gap, -1.0)` of the socp_fast run (tests/test_guarantee_edges.py
asserts the gap to 1e-12, which a gap of -1e-17 passes).
"""

from __future__ import annotations

import numpy as np

from coordinator.solvers.socp_fast import solve_socp_fast


def test_the_gap_is_never_negative_one_target_per_agent():
    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(300):
        n, m = int(rng.integers(3, 30)), int(rng.integers(2, 5))
        own = np.arange(n) % m
        mask = np.arange(m) == own[:, None]
        f = rng.uniform(0, 1, (n, m)) * mask
        G = rng.normal(size=(n, m, 2)) * mask[..., None]
        gaps.append(solve_socp_fast(f, G, rng.uniform(0.01, 0.1, n)).gap)
        rng.uniform(0, 1, (n, m)), rng.normal(size=(n, m, 2)), rng.uniform(0.0, 0.1, n)  # the stream of the general test
    assert min(gaps) >= 0.0 and max(gaps) <= 1e-9


def test_the_gap_is_never_negative():
    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(300):
        n, m = int(rng.integers(3, 30)), int(rng.integers(2, 5))
        rng.uniform(0, 1, (n, m)), rng.normal(size=(n, m, 2)), rng.uniform(0.01, 0.1, n)  # the stream of the test above
        f, G, rho = rng.uniform(0, 1, (n, m)), rng.normal(size=(n, m, 2)), rng.uniform(0.0, 0.1, n)
        gaps.append(solve_socp_fast(f, G, rho).gap)
    assert min(gaps) >= 0.0 and max(gaps) <= 1e-9
