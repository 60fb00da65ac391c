"""The shared step of sim and coordinator: waypoints reachable exactly, reports complete,
and a solve over its time budget (realtime) ends on the fallback ladder, not in an error."""

import numpy as np

from coordinator.stepper import RunPlanner, with_time_limit
from swarm.kinematics import step_toward_all
from swarm.scenario import load_scenario


def test_waypoints_are_reachable_exactly():
    sc = load_scenario("fig6")
    rp = RunPlanner(sc)
    x, o = sc.initial_agent_positions(), sc.initial_target_positions()
    res = rp.plan(0, 0, tuple(range(4)), x, o)
    moved = step_toward_all(x, res.waypoints, sc.agent_speeds() * sc.dt)
    np.testing.assert_array_equal(moved, res.waypoints)
    assert res.report.agents == (0, 1, 2, 3) and len(res.report.waypoints) == 4


def test_solve_over_budget_is_a_reported_hold():
    sc = load_scenario("fig3")
    rp = RunPlanner(sc, time_limit_s=1e-5)
    x, o = sc.initial_agent_positions(), sc.initial_target_positions()
    res = rp.plan(0, 0, tuple(range(8)), x, o)
    assert np.all(np.isfinite(res.waypoints))
    if res.report.status.startswith("hold"):
        np.testing.assert_array_equal(res.waypoints, x)
    assert "user_limit" in res.report.status or res.report.status.startswith("optimal")


def test_time_limit_keeps_a_scenario_setting():
    sc = load_scenario("fig3")
    cfg = RunPlanner(sc).config
    assert with_time_limit(cfg, None) is cfg
    limited = with_time_limit(cfg, 0.08)
    assert limited.solver.options_dict()["time_limit"] == 0.08
    assert with_time_limit(limited, 0.5).solver.options_dict()["time_limit"] == 0.08


def test_subset_of_agents_uses_their_own_speeds():
    sc = load_scenario("fig6")
    rp = RunPlanner(sc)
    x, o = sc.initial_agent_positions(), sc.initial_target_positions()
    res = rp.plan(0, 0, (0, 2, 3), x[[0, 2, 3]], o)
    assert res.report.agents == (0, 2, 3)
    steps = np.linalg.norm(res.waypoints - x[[0, 2, 3]], axis=1)
    assert np.all(steps <= sc.agent_speeds()[[0, 2, 3]] * sc.dt * (1 + 1e-12))
