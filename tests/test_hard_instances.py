"""Issue 6: over 500 random hard instances no waypoint is ever non-finite and no exception
escapes a step (the instance generator and planners of tests/test_planner.py)."""

import numpy as np

from coordinator.planner import Planner
from test_planner import _hard_configs, _hard_instance


def test_500_hard_instances_never_raise_never_non_finite():
    rng = np.random.default_rng(500)
    planners = [Planner(cfg) for cfg in _hard_configs()]
    statuses = set()
    for trial in range(500):
        planner = planners[trial % len(planners)]
        x, o, speeds = _hard_instance(rng, planner.config.dim)
        plan = planner.step(x, o, speeds=speeds)
        assert plan.waypoints.shape == x.shape and np.all(np.isfinite(plan.waypoints)), trial
        for name in plan.report.promised:
            assert plan.report.guarantees[name], (trial, plan.report)
        statuses.add(plan.report.status.split(":")[0])
    assert len(statuses) >= 2, statuses  # the instances do reach the fallback ladder
