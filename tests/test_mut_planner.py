"""The planner's verify-and-backtrack on its own (issue #18): a scripted solver proposes a
candidate step (scaled with the step bound it is given, as the real programs' steps are), and
the planner's exact checks at the candidate (graph.assess: separation, coverage, connectivity,
with the real weights) must reject every promised guarantee it breaks -- at the edge, e.g.
0.995 d_min -- shrink and re-solve, and hold position when nothing passes. The solver is the
only stand-in: the convex programs are tested on their own (test_mut_formulation.py,
test_guarantee_edges.py); here a weakened row would be hidden by exactly these checks.
What `scripts/mutants.sh coordinator/planner.py` is aimed at.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coordinator import graph
from coordinator.config import CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig
from coordinator.errors import InputError
from coordinator.planner import Planner
from coordinator.solvers.outcome import SolveOutcome

SENSING = SensingConfig(standoff=0.1, tolerance_low=0.04, tolerance_high=0.04, gamma="paper")
SPEED, DT = 0.5, 0.1  # rho = 0.05


class Scripted:
    """A backend that proposes `step` (n, d) at the full step bound, scaled as the bound shrinks;
    `fixed`: the same step whatever the bound; `status`: a failed solve (no step)."""

    def __init__(self, step: np.ndarray, fixed: bool = False, status: str = "optimal", t=None) -> None:
        self.step, self.fixed, self.status, self.scales = np.asarray(step, float), fixed, status, []
        self.t, self.data = t, []  # t(dx): the predicted value of the epigraph variable

    def solve(self, data, solver, options) -> SolveOutcome:
        scale = float(data.rho[0]) / (SPEED * DT)
        self.scales.append(scale)
        self.data.append(data)
        if self.status != "optimal":
            return SolveOutcome(self.status, None, None, 0.1, None)
        step = self.step[min(len(self.data), len(self.step)) - 1] if self.step.ndim == 3 else self.step
        dx = step * (1.0 if self.fixed else scale)
        return SolveOutcome("optimal", dx, None if self.t is None else self.t(dx), 0.1, None)


def planner_with(backend: Scripted, **kw) -> Planner:
    kw = {"formulation": "socp", "trust_region": False, **kw}
    config = PlannerConfig(dim=2, dt=DT, speeds=SPEED, objective="max_min_coverage", sensing=SENSING, **kw)
    planner = Planner(config)
    planner.problem_for = lambda n, m: backend  # noqa: the scripted solve is the only stand-in
    return planner


def on_circle(angles_deg, radius=0.1, centre=(0.0, 0.0)) -> np.ndarray:
    a = np.radians(np.asarray(angles_deg, float))
    return np.c_[centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)]


O = np.zeros((1, 2))


# ----------------------------------------------------------------------------- separation


def separation_case(factor: float):
    """Two agents on the band's circle 0.12 apart (d_min 0.1); the candidate brings them to
    factor * d_min, moving agent 1 straight toward agent 0."""
    x = on_circle([0.0, 2 * math.degrees(math.asin(0.6))])  # chord 2 r sin(theta / 2) = 0.12
    u = (x[0] - x[1]) / np.linalg.norm(x[0] - x[1])
    step = np.zeros((2, 2))
    step[1] = (0.12 - factor * 0.1) * u
    return x, step


@pytest.mark.parametrize("factor", [0.995, 0.9999])
def test_separation_broken_at_the_edge_is_shrunk(factor):
    x, step = separation_case(factor)
    backend = Scripted(step)
    plan = planner_with(backend, collision=CollisionConfig(d_min=0.1)).step(x, O)
    r = plan.report
    assert r.promised.get("separation") is True
    assert r.backtracks == 1 and r.solves == 2 and backend.scales == [1.0, 0.5]
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * step, rtol=0, atol=1e-15)
    assert r.min_distance >= 0.1 and r.guarantees["separation"] is True
    assert r.status.endswith(":backtracked") and r.step_scale == 0.5


def test_separation_at_d_min_is_accepted():
    x, step = separation_case(1.0 + 1e-12)
    backend = Scripted(step)
    plan = planner_with(backend, collision=CollisionConfig(d_min=0.1)).step(x, O)
    assert plan.report.backtracks == 0 and backend.scales == [1.0]
    np.testing.assert_allclose(plan.waypoints, x + step, rtol=0, atol=1e-15)


@pytest.mark.parametrize("max_backtracks", [0, 1, 3])
def test_a_step_that_never_passes_holds_after_max_backtracks(max_backtracks):
    x, step = separation_case(0.5)
    backend = Scripted(step, fixed=True)
    plan = planner_with(backend, collision=CollisionConfig(d_min=0.1), max_backtracks=max_backtracks).step(x, O)
    assert plan.report.solves == max_backtracks + 1 and len(backend.scales) == max_backtracks + 1
    assert backend.scales == [0.5**k for k in range(max_backtracks + 1)]
    np.testing.assert_array_equal(plan.waypoints, x)  # hold: every guarantee that holds now holds
    assert plan.report.status == "hold:verify_failed:separation"
    assert plan.report.step_scale == 0.0 and plan.report.guarantees["separation"] is True


# ----------------------------------------------------------------------------- coverage


@pytest.mark.parametrize("reach,shrunk", [(0.0405, True), (0.0399, False)])
def test_coverage_lost_past_the_band_is_shrunk(reach, shrunk):
    """One agent at the standoff 0.1; the candidate moves it out to 0.1 + reach (band edge 0.14)."""
    x = np.array([[0.1, 0.0]])
    step = np.array([[reach, 0.0]])
    backend = Scripted(step)
    plan = planner_with(backend).step(x, O)
    assert plan.report.promised["coverage"] is True and plan.report.guarantees["coverage"] is True
    assert plan.report.backtracks == (1 if shrunk else 0)
    want = x + (0.5 if shrunk else 1.0) * step
    np.testing.assert_allclose(plan.waypoints, want, rtol=0, atol=1e-15)


def test_k_coverage_lost_is_shrunk():
    """k = 2: two observers; the candidate takes one out of the band."""
    x = on_circle([0.0, 90.0])
    step = np.array([[0.0, 0.0], [0.0, 0.045]])
    plan = planner_with(Scripted(step), coverage=CoverageConfig(k=2)).step(x, O)
    assert plan.report.backtracks == 1 and plan.report.observers == (2,)
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * step, rtol=0, atol=1e-15)


def test_a_target_seen_while_acquiring_stays_seen():
    """Coverage not held (target 1 unseen): target 0's only observer may not lose it."""
    o = np.array([[0.0, 0.0], [5.0, 5.0]])
    x = np.array([[0.1, 0.0]])
    step = np.array([[0.045, 0.0]])
    plan = planner_with(Scripted(step)).step(x, o)
    assert plan.report.promised.get("coverage") is None and plan.report.observers == (1, 0)
    assert plan.report.backtracks == 1
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * step, rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- connectivity


@pytest.mark.parametrize("method", ["spanning_tree", "lmi"])
def test_connectivity_lost_past_q_max_is_not_taken(method):
    """Agents 0.15 apart, q_max 0.16, each on its own target; the candidate moves agent 1 0.06
    sideways (link 0.1616 > q_max, still in its band); at half the step the link is 0.153."""
    o = np.array([[0.0, 0.0], [0.35, 0.0]])
    x = np.array([[0.1, 0.0], [0.25, 0.0]])
    step = np.array([[0.0, 0.0], [0.0, 0.06]])
    backend = Scripted(step)
    plan = planner_with(backend, network=NetworkConfig(q_min=0.05, q_max=0.16, method=method)).step(x, o)
    r = plan.report
    assert r.promised["connectivity"] is True and r.guarantees["connectivity"] is True
    assert np.linalg.norm(plan.waypoints[0] - plan.waypoints[1]) <= 0.16
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * step, rtol=0, atol=1e-15)
    assert backend.scales[-1] == 0.5 and r.backtracks == 1
    if method == "lmi":  # the lost link is capped and the step re-solved once at full size first
        assert backend.scales == [1.0, 1.0, 0.5] and r.solves == 3
        cones = backend.data[1].links
        assert (cones.i.tolist(), cones.j.tolist(), cones.tree.tolist()) == ([0], [1], [False])
        assert backend.data[0].links is None and r.capped_links == 1  # still at risk after the step
    else:  # the tree's link at risk is a cone from the first solve; no caps
        assert backend.scales == [1.0, 0.5] and r.solves == 2 and r.capped_links == 0
        assert backend.data[0].links.tree.tolist() == [True]


# ----------------------------------------------------------------------------- failures, input


def test_a_failed_solve_is_retried_once_shrunk_then_holds():
    x = np.array([[0.1, 0.0]])
    backend = Scripted(np.zeros((1, 2)), status="solver_error")
    plan = planner_with(backend, max_backtracks=5).step(x, O)
    assert backend.scales == [1.0, 0.5] and plan.report.solves == 2
    np.testing.assert_array_equal(plan.waypoints, x)
    assert plan.report.status == "hold:solver_error"


@pytest.mark.parametrize("speeds", [[0.1, -0.1], [0.1, float("nan")], [0.1, float("inf")], [0.1], [0.1] * 3, "fast"])
def test_speeds_are_checked(speeds):
    x = on_circle([0.0, 90.0])
    with pytest.raises(InputError, match=r"^speeds: expected shape \(2,\) of finite numbers >= 0"):
        planner_with(Scripted(np.zeros((2, 2)))).step(x, O, speeds=speeds)


def test_speeds_are_the_step_bound():
    x = on_circle([0.0, 90.0])
    backend = Scripted(np.zeros((2, 2)))
    planner_with(backend).step(x, O, speeds=np.array([0.0, 0.5]))  # 0 is a valid speed (holds)
    assert backend.scales == [0.0]  # agent 0's bound: 0 * dt
    seen = []
    planner = planner_with(backend)
    planner.problem_for = lambda n, m: type("B", (), {"solve": lambda self, d, s, o: seen.append(d.rho.copy())
                                                      or SolveOutcome("optimal", np.zeros((2, 2)), None, 0.1, None)})()
    planner.step(x, O, speeds=np.array([0.3, 0.7]))
    planner.step(x, O)
    np.testing.assert_allclose(seen[0], [0.03, 0.07], rtol=1e-15)
    np.testing.assert_allclose(seen[1], [0.05, 0.05], rtol=1e-15)


def test_k_larger_than_the_team_is_an_input_error():
    x = on_circle([0.0, 90.0, 180.0])  # 3 agents in 2-D: the team size is not the dimension
    with pytest.raises(InputError, match=r"^coverage\.k: expected k <= number of agents \(3\), got 4$"):
        planner_with(Scripted(np.zeros((3, 2))), coverage=CoverageConfig(k=4)).step(x, O)
    for k in (1, 3):  # k < n and k = n are fine
        planner_with(Scripted(np.zeros((3, 2))), coverage=CoverageConfig(k=k)).step(x, O)


def link_case():
    o = np.array([[0.0, 0.0], [0.35, 0.0]])
    x = np.array([[0.1, 0.0], [0.25, 0.0]])
    return o, x, np.array([[0.0, 0.0], [0.0, 0.06]])


def test_caps_are_remembered_and_not_added_twice():
    """Step 2 loses the link capped in step 1 again: no new cap, so no cap round (shrink at once)."""
    o, x, step = link_case()
    backend = Scripted(step)
    planner = planner_with(backend, network=NetworkConfig(q_min=0.05, q_max=0.16))
    planner.step(x, o)
    assert planner.step(x, o).report.solves == 2 and backend.scales[3:] == [1.0, 0.5]
    assert backend.data[3].links.i.tolist() == [0] and backend.data[3].links.j.tolist() == [1]


def test_no_cap_rounds_left_is_a_backtrack():
    o, x, step = link_case()
    backend = Scripted(step)
    plan = planner_with(backend, network=NetworkConfig(q_min=0.05, q_max=0.16), link_cap_rounds=0).step(x, o)
    assert backend.scales == [1.0, 0.5] and plan.report.backtracks == 1 and plan.report.capped_links == 1


def test_sdp_caps_a_track_lost_past_the_band_then_shrinks():
    """SDP, coverage promised: the candidate takes the only observer out of the band; the track
    is capped (a band cap on that pair) and re-solved once, then shrunk."""
    x = np.array([[0.1, 0.0]])
    step = np.array([[0.045, 0.0]])
    backend = Scripted(step)
    plan = planner_with(backend, formulation="sdp").step(x, O)
    assert backend.scales == [1.0, 1.0, 0.5] and plan.report.backtracks == 1
    assert backend.data[0].band is None
    band = backend.data[1].band
    assert band.agent.tolist() == [0] and band.target.tolist() == [0]
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * step, rtol=0, atol=1e-15)


def test_socp_caps_no_track():
    x = np.array([[0.1, 0.0]])
    backend = Scripted(np.array([[0.045, 0.0]]))
    planner_with(backend).step(x, O)
    assert backend.scales == [1.0, 0.5] and all(d.band is None for d in backend.data)


# ----------------------------------------------------------------------------- trust region


def coverage_metric(x: np.ndarray) -> float:
    """max_min_coverage's t: min_j mean_i f_V^t (band weights) at x, for the target at O."""
    d = np.linalg.norm(x - O[0], axis=1)
    gamma2 = 7.0 / 0.04  # "paper": gamma^2 = 7 / eps
    f = np.exp(-0.5 * gamma2 * (d - 0.1) ** 2) * ((d >= 0.06) & (d <= 0.14))
    return float(f.mean())


def trust_case(ratio: float, **kw):
    """One agent at 0.12 from the target moving toward the standoff; the solver predicts the
    exact gain / ratio."""
    x = np.array([[0.12, 0.0]])
    step = np.array([[-0.015, 0.0]])
    base = coverage_metric(x)
    backend = Scripted(step, t=lambda dx: base + (coverage_metric(x + dx) - base) / ratio)
    planner = planner_with(backend, trust_region=True, **kw)
    return planner, backend, x


@pytest.mark.parametrize("ratio,grown", [(0.8, True), (0.5, False), (0.1, False)])
def test_trust_region_accepts_at_the_accept_ratio(ratio, grown):
    planner, backend, x = trust_case(ratio)
    planner._memory_for(1, 1).scale = 0.5  # a region shrunk by earlier steps
    plan = planner.step(x, O)
    assert backend.scales == [0.5] and plan.report.backtracks == 0
    assert plan.report.trust_scale == (1.0 if grown else 0.5)


def test_trust_region_shrinks_below_the_accept_ratio_down_to_min_scale():
    planner, backend, x = trust_case(0.09, min_scale=0.25)
    plan = planner.step(x, O)
    assert backend.scales == [1.0, 0.5, 0.25] and plan.report.status == "hold:no_progress"
    np.testing.assert_array_equal(plan.waypoints, x)
    assert plan.report.trust_scale == 0.25  # remembered, never below min_scale
    planner, backend, x = trust_case(0.09, min_scale=0.5)
    assert planner.step(x, O).report.solves == 2 and backend.scales == [1.0, 0.5]


def test_trust_region_accepts_after_shrinking_when_the_ratio_recovers():
    x = np.array([[0.12, 0.0]])
    base = coverage_metric(x)
    calls = []

    def t(dx):  # the full step predicts 20x the gain, the half step 2x
        calls.append(1)
        return base + (coverage_metric(x + dx) - base) * (20.0 if len(calls) == 1 else 2.0)

    backend = Scripted(np.array([[-0.015, 0.0]]), t=t)
    plan = planner_with(backend, trust_region=True).step(x, O)
    assert backend.scales == [1.0, 0.5] and plan.report.trust_scale == 0.5
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * backend.step, rtol=0, atol=1e-15)


def test_a_stationary_prediction_holds_as_converged():
    x = np.array([[0.12, 0.0]])
    base = coverage_metric(x)
    for gain, status in ((1e-8, "converged"), (1e-6, "optimal")):
        backend = Scripted(np.array([[-0.015, 0.0]]), t=lambda dx, g=gain: base + g)
        plan = planner_with(backend, trust_region=True).step(x, O)
        assert plan.report.status == status, gain
        if status == "converged":
            np.testing.assert_array_equal(plan.waypoints, x)


def test_a_failed_solve_leaves_the_trust_region_alone():
    x = np.array([[0.12, 0.0]])
    planner = planner_with(Scripted(np.zeros((1, 2)), status="solver_error"), trust_region=True)
    planner._memory_for(1, 1).scale = 0.5
    plan = planner.step(x, O)
    assert plan.report.trust_scale == 0.5 and plan.report.status == "hold:solver_error"


def test_trust_region_with_collision_tested_while_separated():
    """Separation holds: the trust region applies (a ratio of 0.09 is shrunk, not accepted)."""
    x = np.array([[0.12, 0.0], [-0.12, 0.0]])
    step = np.array([[-0.015, 0.0], [0.015, 0.0]])
    base = coverage_metric(x)
    backend = Scripted(step, t=lambda dx: base + (coverage_metric(x + dx) - base) / 0.09)
    plan = planner_with(backend, trust_region=True, collision=CollisionConfig(d_min=0.1), min_scale=0.5).step(x, O)
    assert plan.report.promised.get("separation") is True and backend.scales == [1.0, 0.5]


def test_per_target_k_is_checked_against_the_team():
    """k per target (3 targets in 2-D, 4 agents): the largest k against the number of agents."""
    x = on_circle([0.0, 90.0, 180.0, 270.0])
    o = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(InputError, match=r"^coverage\.k: expected k <= number of agents \(4\), got 5$"):
        planner_with(Scripted(np.zeros((4, 2))), coverage=CoverageConfig(k=(1, 5, 1))).step(x, o)


def test_caps_no_longer_at_risk_are_dropped():
    """Step 1 caps the link; in step 2 the agents are slow (reach 0.001): 0.15 + 0.002 < q_max,
    the link cannot break, so the cap is dropped before the solve."""
    o, x, step = link_case()
    backend = Scripted(step)
    planner = planner_with(backend, network=NetworkConfig(q_min=0.05, q_max=0.16))
    assert planner.step(x, o).report.capped_links == 1
    plan = planner.step(x, o, speeds=np.array([0.01, 0.01]))
    assert backend.data[3].links is None and plan.report.capped_links == 0


def test_cap_rounds_are_counted_one_per_new_cap():
    """Three agents in a row, 0.15 apart (q_max 0.16): solve 1 loses link (0, 1), solve 2 link
    (1, 2) (a new cap each time), solve 3 moves nobody. link_cap_rounds = 1 allows one cap round
    (then the step is shrunk), 2 allows both."""
    o = np.array([[0.0, 0.0], [0.35, 0.0], [0.7, 0.0]])
    x = np.array([[0.1, 0.0], [0.25, 0.0], [0.4, 0.0]])
    steps = np.array([[[0.0, -0.06], [0.0, 0.0], [0.0, 0.0]],
                      [[0.0, 0.0], [0.0, 0.0], [0.0, 0.06]],
                      [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    for rounds, scales in ((1, [1.0, 1.0, 0.5]), (2, [1.0, 1.0, 1.0])):
        backend = Scripted(steps)
        planner_with(backend, network=NetworkConfig(q_min=0.05, q_max=0.16), link_cap_rounds=rounds).step(x, o)
        assert backend.scales == scales, rounds
        assert backend.data[1].links.size == 1 and backend.data[1].links.j.tolist() == [1]


def test_link_caps_of_three_agents_are_the_lost_pairs():
    """n = 3 agents in 2-D: the pair keys are i n + j with n the team size."""
    o = np.array([[0.0, 0.0], [0.35, 0.0], [5.0, 5.0]])
    x = np.array([[0.1, 0.0], [0.25, 0.0], [0.25, 0.1]])
    step = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.07]])  # agent 2 leaves both 0.16 links
    backend = Scripted(step)
    planner_with(backend, network=NetworkConfig(q_min=0.05, q_max=0.16), max_backtracks=0).step(x, o)
    cones = backend.data[1].links
    assert sorted(zip(cones.i.tolist(), cones.j.tolist())) == [(1, 2)]


def test_sdp_caps_only_the_tracks_lost():
    """Two targets, the agent sees only the first and loses it: one band cap (agent 0, target 0)."""
    o = np.array([[0.0, 0.0], [5.0, 0.0]])
    x = np.array([[0.1, 0.0]])
    backend = Scripted(np.array([[0.045, 0.0]]))
    planner_with(backend, formulation="sdp").step(x, o)
    band = backend.data[1].band
    assert band.agent.tolist() == [0] and band.target.tolist() == [0]


def test_sdp_failed_solve_drops_the_track_caps():
    x = np.array([[0.1, 0.0]])
    backend = Scripted(np.zeros((1, 2)), status="solver_error")
    planner_with(backend, formulation="sdp").step(x, O)
    assert [d.band for d in backend.data] == [None, None]


def test_a_broken_guarantee_leaves_the_trust_region_alone():
    """Trust region on, separation promised, every step breaks it: shrink and hold; the
    remembered fraction is not touched by shrinks for a broken guarantee."""
    x, step = separation_case(0.5)
    backend = Scripted(step, fixed=True)
    plan = planner_with(backend, trust_region=True, collision=CollisionConfig(d_min=0.1), min_scale=0.5).step(x, O)
    assert plan.report.trust_scale == 1.0 and len(backend.scales) == 4  # max_backtracks 3, not min_scale


def test_stationary_is_measured_at_the_step_fraction():
    """A remembered fraction of 0.5: a predicted gain of 1e-7 is above STATIONARY * 0.5, so the
    step is judged (and accepted), not held as converged."""
    x = np.array([[0.12, 0.0]])
    base = coverage_metric(x)
    backend = Scripted(np.array([[-0.015, 0.0]]), t=lambda dx: base + 1e-7)
    planner = planner_with(backend, trust_region=True)
    planner._memory_for(1, 1).scale = 0.5
    plan = planner.step(x, O)
    assert plan.report.status == "optimal" and backend.scales == [0.5]


def test_stationary_at_its_exact_edge_is_converged():
    """A predicted gain exactly equal to STATIONARY * scale * size is stationary (`<=`): the
    remembered fraction s is chosen so that the threshold 1e-7 * s is 2^-24 bit for bit, and t
    is the planner's own base + 2^-24 (base in (0.5, 1): size 1, ulp 2^-53, so t - base is
    2^-24 exactly). `<` would judge the step instead (and accept it: the metric rises)."""
    x = np.array([[0.12, 0.0]])
    edge = 2.0**-24
    s = edge / 1e-7
    assert 1e-7 * s * max(1.0, coverage_metric(x)) == edge  # the threshold, computed as the planner does
    seen = []

    def t(dx):  # base: the metric the planner measured at x for this step (cached for the model)
        base = planner._last_metric[1]
        assert base == pytest.approx(coverage_metric(x), rel=1e-12) and 0.5 < base < 1.0
        seen.append((base + edge) - base)
        return base + edge

    backend = Scripted(np.array([[-0.015, 0.0]]), t=t)
    planner = planner_with(backend, trust_region=True)
    planner._memory_for(1, 1).scale = s
    plan = planner.step(x, O)
    assert seen == [edge] and backend.scales == [s]
    assert plan.report.status == "converged" and plan.report.backtracks == 0
    np.testing.assert_array_equal(plan.waypoints, x)
    # one ulp above the edge is judged and accepted at the fraction
    backend = Scripted(np.array([[-0.015, 0.0]]), t=lambda dx: planner._last_metric[1] + 2.0**-24 + 2.0**-53)
    planner = planner_with(backend, trust_region=True)
    planner._memory_for(1, 1).scale = s
    plan = planner.step(x, O)
    assert plan.report.status == "optimal"
    np.testing.assert_allclose(plan.waypoints, x + s * backend.step, rtol=0, atol=1e-15)


def test_stationary_is_relative_to_a_metric_above_one():
    """SDP, agent-agent weights 1: lambda2(L_V) of four observers is above 1, and a predicted gain
    of 1e-7 is below STATIONARY times it (converged), though above STATIONARY alone."""
    s = SensingConfig(standoff=0.1, tolerance_low=0.04, tolerance_high=0.04, gamma="paper", agent_agent=1.0)
    x = on_circle([0.0, 90.0, 180.0, 270.0])
    planner = Planner(PlannerConfig(dim=2, dt=DT, speeds=SPEED, formulation="sdp", sensing=s, trust_region=True))
    base = graph.assess(planner.config, x, O).lambda2_visibility
    assert base > 1.5
    backend = Scripted(np.zeros((4, 2)), t=lambda dx: base + 1e-7)
    planner.problem_for = lambda n, m: backend
    assert planner.step(x, O).report.status == "converged"


def test_trace_objective_accepts_on_the_exact_trace():
    """min_trace_covariance, trust region: agent 1 moving 0.03 away around the target raises the
    exact sum tr(P+) (1.117e-5 against 1.049e-5 now) although the model predicts a fall: no
    progress, shrunk; at half the step the exact trace falls (1.037e-5): accepted there."""
    from coordinator import information
    from coordinator.weights import target_band
    from swarm.measurement import MeasurementModel

    cfg = PlannerConfig(dim=2, dt=DT, speeds=SPEED, formulation="socp", objective="min_trace_covariance",
                        sensing=SENSING, measurement=MeasurementModel(model="bearing", sigma_bearing=0.02))
    x, cov = on_circle([0.0, 60.0]), np.stack([np.eye(2) * 0.02 ** 2])
    step = np.array([[0.0, 0.0], [0.0, -0.03]])

    def exact(p):
        band = target_band(p, O, cfg.sensing, gradient=False)[0]
        return information.exact_trace(p, O, band.f, information.prior_information(cov, 1, 2), cfg.measurement)

    assert exact(x + step) > exact(x) > exact(x + 0.5 * step)
    backend = Scripted(step)
    planner = Planner(cfg)
    planner.problem_for = lambda n, m: backend
    plan = planner.step(x, O, covariances=cov)
    assert backend.scales == [1.0, 0.5] and plan.report.status == "optimal:backtracked"
    np.testing.assert_allclose(plan.waypoints, x + 0.5 * step, rtol=0, atol=1e-15)
