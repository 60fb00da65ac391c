"""The planner reaches the paper's numbers from random starts, keeps every promise it made,
and turns bad input into named ValueErrors and infeasible steps into reported holds."""

import warnings

import numpy as np
import pytest

from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig,
                                SensingConfig, SolverConfig)
from coordinator import graph
from coordinator.errors import InputError
from coordinator.formulation.problem import ProblemShape, StepProblem
from coordinator.planner import Planner

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

CROSS = np.array([[0.0, 0.0], [0.35, 0.0], [-0.35, 0.0], [0.0, 0.35], [0.0, -0.35]])


def at_fixed_point(planner, rep):
    """The process has terminated (the paper stops when the gain falls below 1e-9): the model
    is stationary, or the trust region is at its floor and rejected even the smallest step.
    The planner is deterministic, so further steps from here repeat this hold."""
    return rep.status == "converged" or (rep.status == "hold:no_progress"
                                         and rep.trust_scale <= planner.config.min_scale)


def run(planner, x, o, steps):
    """Step the planner with static targets until it terminates (at most `steps` steps); check
    that a promise, once held, is kept."""
    held: set[str] = set()
    for _ in range(steps):
        plan = planner.step(x, o)
        rep = plan.report
        assert np.all(np.isfinite(plan.waypoints))
        for name in held:
            assert rep.guarantees[name], f"{name} was held and is lost: {rep}"
        held |= {k for k, v in rep.guarantees.items() if v}
        x = plan.waypoints
        if at_fixed_point(planner, rep):
            break
    return x, rep, held


def ring_config(**kw):
    # f_V^a = 0 (no agent-agent edges): the star K_{1,10} of unit weights has lambda2 = 1.
    return PlannerConfig(dim=2, dt=0.1, speeds=0.2, sensing=SensingConfig(
        standoff=0.30, tolerance_low=0.15, tolerance_high=0.15, gamma="paper", agent_agent=0.0),
        network=NetworkConfig(q_min=0.05, q_max=0.45), **kw)


@pytest.mark.parametrize("seed", range(10))
def test_ring_converges_to_psi_one(seed):
    """Section 9, Fig. 8 left: 10 agents from N(target, 0.15) -> Psi = lambda2(L_V) ~ 1, with
    the network (decay 0.05 to 0.45) connected throughout once it holds. f_V^a = 0.

    Seed 7 starts with a radio link near q_max as the only bridge (lambda2_N ~ 0.003): the
    linearised network LMI cannot see f_N's jump to 0 at q_max, so every step broke the link
    until the planner learnt to cap links lost in a rejected candidate (formulation/caps.py).
    Measured: 10 of 10 seeds reach Psi = 1.000 and terminate in 21-25 steps; Psi is 1 - 7e-8 at
    worst (2026-12-17). The tolerance was 0.02: a planner that stops 30000 times too early
    (STATIONARY 3e-3) ends at 0.9995 on every seed and passed (issue #18's tolerance sweep)."""
    x = np.random.default_rng(seed).normal(0.0, 0.15, (10, 2))
    _, rep, held = run(Planner(ring_config()), x, np.zeros((1, 2)), 60)
    assert rep.objective == pytest.approx(1.0, abs=1e-5)
    assert {"coverage", "connectivity"} <= held
    assert rep.lambda2_network > 0


def cross_config(**sensing):
    return PlannerConfig(dim=2, dt=0.1, speeds=0.2, sensing=SensingConfig(
        standoff=0.175, tolerance_low=0.125, tolerance_high=0.125, gamma="paper", agent_agent=0.0, **sensing),
        network=NetworkConfig(q_min=0.05, q_max=0.45))


def test_cross_paper_optimum_is_not_global_with_this_band():
    """The paper's 'globally optimal' cross configuration (agents at the arms' midpoints,
    lambda2 = (3 - sqrt 5) / 2 = 0.382) is beaten by four agents at the corners (+-0.175,
    +-0.175): each is 0.247 from the centre and from two arm targets, inside the band
    0.05..0.30, with weight 0.865 to three targets: lambda2 = 0.863 (the planner's four-corner
    runs, corners slightly adjusted, end at 0.8907)."""
    cfg = cross_config()
    mid = np.array([[0.175, 0.0], [-0.175, 0.0], [0.0, 0.175], [0.0, -0.175]])
    corners = np.array([[0.175, 0.175], [-0.175, 0.175], [0.175, -0.175], [-0.175, -0.175]])
    assert graph.assess(cfg, mid, CROSS).lambda2_visibility == pytest.approx((3 - 5 ** 0.5) / 2, abs=1e-6)
    assert graph.assess(cfg, corners, CROSS).lambda2_visibility == pytest.approx(0.8632, abs=1e-3)


def test_cross_reaches_the_paper_optimum_from_random_starts():
    """Section 9, Fig. 8 right: 4 agents, the 5-target cross (spacing 0.35, standoff 0.175,
    eps = 0.125), f_V^a = 0, N(centre, 0.15) starts. The paper: 8 of 10 trials converged to
    Psi ~ 0.382, its stated global optimum; the rest to local optima.

    With eq. 9's band 0.05..0.30 that value is not the global optimum (see the test above), so
    what we assert is the paper's claim in value: Psi >= 0.382 - 0.01 in at least 8 of 10.
    Measured with this test's loop (at most 60 steps, stopping at the fixed point) on seeds
    0..9 and 10..39:
      - objective with tails during tracking (sensing.track_tails = 0.01, the default; the
        coverage guarantee stays a separate LMI on band weights): Psi >= 0.372 in 10/10 and
        30/30; Psi ~ 0.382 in 7/10 and 10/30, the four corners (0.89) in 2/10 and 17/30, the
        rest ~0.44-0.49; no run ends below 0.382;
      - band weights only (track_tails = 0): Psi >= 0.372 in 6/10 and 16/30, ~0.382 in 5/10
        and 9/30; the rest stall at 0.22-0.33 (two agents on one arm's midpoint, or one
        corner agent holding three targets): an agent whose tracks are redundant sees no
        gradient toward the targets it does not see, since f_V^t is 0 outside the band.
    The acquisition phase keeps every target seen so far seen (without that, seed 7 collapsed
    all four agents onto the centre, where the tails' symmetric pull balances)."""
    results = []
    for seed in range(10):
        x = np.random.default_rng(seed).normal(0.0, 0.15, (4, 2))
        _, rep, held = run(Planner(cross_config()), x, CROSS, 60)
        assert {"coverage", "connectivity"} <= held
        results.append(rep.objective)
    assert sum(v >= 0.382 - 0.01 for v in results) >= 8, results


def test_k2_coverage_reaches_one_third():
    """Section 6: 4 agents, two targets, k = 2, standoff 0.07 sensing within 0.11 -> each
    target's combination graph reaches lambda2 = 1/3 with two agents at the standoff."""
    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.1, objective="max_min_coverage", sensing=SensingConfig(
        standoff=0.07, tolerance_low=0.04, tolerance_high=0.04, gamma="paper", agent_agent=0.0),
        coverage=CoverageConfig(k=2, method="combinations"))
    o = np.array([[-0.15, 0.0], [0.15, 0.0]])
    x = o[[0, 0, 1, 1]] + np.random.default_rng(0).normal(0.0, 0.03, (4, 2))
    x, rep, held = run(Planner(cfg), x, o, 40)
    assert rep.lambda2_targets == pytest.approx((1 / 3, 1 / 3), abs=0.01)
    assert all(obs >= 2 for obs in rep.observers) and "coverage" in held
    d = np.linalg.norm(x[:, None] - o[None], axis=2).min(axis=1)
    np.testing.assert_allclose(d, 0.07, atol=0.005)


def test_collision_avoidance_keeps_separation_once_held():
    cfg = ring_config(collision=CollisionConfig(d_min=0.12))
    rng = np.random.default_rng(3)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 10))
    x = 0.3 * np.c_[np.cos(angles), np.sin(angles)] + rng.normal(0, 0.01, (10, 2))
    x, rep, held = run(Planner(cfg), x, np.zeros((1, 2)), 40)
    assert rep.min_distance >= 0.12 * (1 - 1e-9)
    assert "separation" in held


def test_socp_covers_every_target_3d():
    cfg = PlannerConfig(dim=3, dt=0.1, speeds=0.3, formulation="socp", sensing=SensingConfig(
        standoff=0.06, tolerance_low=0.04, tolerance_high=0.04, gamma="scale_free"))
    rng = np.random.default_rng(1)
    o = rng.uniform(-0.3, 0.3, (3, 3))
    x = o[[0, 1, 2, 0, 1, 2]] + rng.normal(0, 0.02, (6, 3))
    _, rep, held = run(Planner(cfg), x, o, 15)
    assert "coverage" in held and min(rep.observers) >= 1


@pytest.mark.parametrize("formulation, coverage, network", [
    ("sdp", None, True), ("sdp", (2, 3), True), ("socp", None, False), ("sdp", (2,), False)])
@pytest.mark.parametrize("objective", ["max_lambda2_visibility", "max_min_coverage", "min_motion"])
def test_every_problem_is_dpp(formulation, coverage, network, objective):
    m = 1 if coverage == (2,) else 2
    for d in (2, 3):
        for method, tails in (("combinations", False), ("sum_smallest", True)):
            shape = ProblemShape(n=5, m=m, d=d, formulation=formulation, objective=objective,
                                 agent_agent="potential", network=network, coverage_ks=coverage,
                                 coverage_method=method, collision=True, objective_tails=tails)
            assert StepProblem(shape).is_dpp()


def _kcov_values(shape, rng, bound):
    """Random linearised weights: some agents already see a target (f > 0), some can reach it
    (g != 0), some can do neither (so some instances are infeasible)."""
    n, m, d = shape.n, shape.m, shape.d
    vals = {"f_at": rng.random((n, m)) * (rng.random((n, m)) < 0.4), "rho": np.full(n, rng.uniform(0.01, 0.2)),
            "b_cov": bound, "w_obj": 1.0, "w_acq": 0.0}
    reach = rng.random((n, m)) < 0.5
    vals.update({f"g_at_{k}": rng.normal(0, 2.0, (n, m)) * reach for k in range(d)})
    return vals


@pytest.mark.parametrize("k", [2, 3])
def test_kcoverage_methods_agree(k):
    """Same feasibility, consistent least motion on random instances (n <= 6).

    The methods bound different quantities that are > 0 on exactly the same set: lambda2 of the
    combination star and its smallest leaf weight c_(1). By interlacing c_(1) <= lambda2(star)
    <= c_(2), and lambda2(star) <= 1.5 c_(1) (the two-leaf star is the extreme), so with the
    bound b = margin the sum_smallest constraint implies the star's, and the star's asks for
    at least b / 1.5: the least motions satisfy m_comb <= m_sum <= 1.5 m_comb (the motion
    needed is linear in the weight to be gained)."""
    rng = np.random.default_rng(10 + k)
    feasible, problems = set(), {}
    for trial in range(25):
        n = int(rng.integers(k, 7))
        vals = _kcov_values(ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), "", False), rng, 1e-4)
        outcomes = []
        for method in ("combinations", "sum_smallest"):
            shape = ProblemShape(n, 2, 2, "sdp", "min_motion", 0.0, False, (k, k), method, False)
            if shape not in problems:
                problems[shape] = StepProblem(shape)
            problem = problems[shape]
            outcomes.append(problem.solve_values(dict(vals), "CLARABEL", {}))
        a, b = outcomes
        assert a.ok == b.ok, (trial, a.status, b.status)
        feasible.add(a.ok)
        if a.ok:
            ma, mb = (np.linalg.norm(o.dx, axis=1).sum() for o in outcomes)
            assert ma <= mb * (1 + 1e-3) + 1e-7 and mb <= 1.5 * ma * (1 + 1e-3) + 1e-7, (trial, ma, mb)
    assert feasible == {True, False}


def test_target_out_of_reach_is_a_reported_hold():
    cfg = ring_config()
    x = np.random.default_rng(0).normal(0.0, 0.15, (10, 2))
    planner = Planner(cfg)
    x, rep, _ = run(planner, x, np.zeros((1, 2)), 30)
    assert rep.guarantees["coverage"]
    plan = planner.step(x, np.array([[5.0, 5.0]]))  # the target jumped far away
    assert np.all(np.isfinite(plan.waypoints))
    assert not plan.report.guarantees["coverage"]
    assert plan.report.mode == "acquire"


def test_hold_when_promise_cannot_be_kept():
    """A network that holds but whose every move breaks it: the planner holds, it never lies."""
    cfg = ring_config()
    planner = Planner(cfg)
    x = np.array([[0.3, 0.0], [-0.3, 0.0], [0.0, 0.3]])
    plan = planner.step(x, np.zeros((1, 2)))
    assert np.all(np.isfinite(plan.waypoints))
    if plan.report.status.startswith("hold"):
        np.testing.assert_array_equal(plan.waypoints, x)
    for name in plan.report.promised:
        assert plan.report.guarantees[name]


@pytest.mark.parametrize("agents, targets, field", [
    (np.zeros((3, 3)), np.zeros((1, 2)), "agent_positions"),
    (np.zeros((3, 2)), np.zeros((2,)), "target_positions"),
    (np.array([[0.0, np.nan]]), np.zeros((1, 2)), "agent_positions"),
    (np.zeros((2, 2)), np.array([[np.inf, 0.0]]), "target_positions"),
    (np.zeros((0, 2)), np.zeros((1, 2)), "agent_positions"),
    ("abc", np.zeros((1, 2)), "agent_positions"),
])
def test_bad_input_is_a_named_value_error(agents, targets, field):
    with pytest.raises(ValueError, match=field):
        Planner(ring_config()).step(agents, targets)


def test_k_greater_than_n_is_refused():
    cfg = ring_config(coverage=CoverageConfig(k=3))
    with pytest.raises(InputError, match="coverage.k"):
        Planner(cfg).step(np.zeros((2, 2)), np.zeros((1, 2)))


def _hard_configs():
    """A few planners covering network on/off, collision on/off, k-coverage, SOCP, R^3."""
    sens = SensingConfig(standoff=0.1, tolerance_low=0.04, tolerance_high=0.04, gamma="scale_free")
    net, col = NetworkConfig(q_min=0.05, q_max=0.3), CollisionConfig(d_min=0.05)
    return [PlannerConfig(sensing=sens, network=net, collision=col),
            PlannerConfig(sensing=sens),
            PlannerConfig(sensing=sens, network=net, coverage=CoverageConfig(k=1, method="sum_smallest")),
            PlannerConfig(sensing=sens, collision=col, coverage=CoverageConfig(k=1, method="combinations"),
                          objective="max_min_coverage"),
            PlannerConfig(sensing=sens, formulation="socp", collision=col),
            PlannerConfig(dim=3, sensing=sens, network=net, collision=col)]


def _hard_instance(rng, dim):
    """Random team of 1-8 agents: clustered, coincident, or spread; 1-2 targets, near or far."""
    n, m = int(rng.integers(1, 9)), int(rng.integers(1, 3))
    x = rng.normal(0.0, rng.choice([1e-6, 0.02, 0.1, 0.5]), (n, dim))
    if n > 1 and rng.random() < 0.3:
        x[1] = x[0]  # two agents on top of each other
    o = rng.normal(0.0, 0.1, (m, dim)) + (rng.choice([0.0, 5.0, 1e3]) if rng.random() < 0.4 else 0.0)
    speeds = rng.choice([0.0, 1e-9, 0.1, 5.0], size=n) if rng.random() < 0.5 else None
    return x, o, speeds


def test_no_exception_and_finite_waypoints_on_hard_instances():
    """200 random hard instances (team sizes 1-8, targets far away, coincident agents, zero
    speeds, network on/off, collision on/off, k-coverage, SOCP, R^3): every step returns finite
    waypoints, never raises, never moves an agent farther than its step bound, and every
    guarantee it promised holds at the waypoints."""
    rng = np.random.default_rng(2024)
    planners = [Planner(cfg) for cfg in _hard_configs()]
    for trial in range(200):
        planner = planners[trial % len(planners)]
        x, o, speeds = _hard_instance(rng, planner.config.dim)
        plan = planner.step(x, o, speeds=speeds)
        assert plan.waypoints.shape == x.shape and np.all(np.isfinite(plan.waypoints)), trial
        bound = (np.full(len(x), 0.1) if speeds is None else speeds) * planner.config.dt
        assert np.all(np.linalg.norm(plan.waypoints - x, axis=1) <= bound * (1 + 1e-6) + 1e-9), trial
        for name in plan.report.promised:
            assert plan.report.guarantees[name], (trial, plan.report)


def test_failed_solve_is_retried_once_shrunk_then_held():
    """A solver that cannot finish (Clarabel with max_iter = 1): one retry with the step shrunk,
    then a reported hold at the current positions, not an exception."""
    cfg = ring_config(solver=SolverConfig(options=(("max_iter", 1),)))
    x = np.random.default_rng(0).normal(0.0, 0.15, (10, 2))
    plan = Planner(cfg).step(x, np.zeros((1, 2)))
    assert plan.report.status.startswith("hold:") and plan.report.solves == 2, plan.report
    np.testing.assert_array_equal(plan.waypoints, x)


def test_coincident_agents_separate_and_stay_apart():
    """Three agents on one point, collision avoidance on: the distance form of section 7's
    linearisation has a direction even at p = 0 (a subgradient), so they spread out until
    separation holds, and keep it."""
    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.2, sensing=SensingConfig(standoff=0.1),
                        collision=CollisionConfig(d_min=0.05))
    x = np.tile([[0.1, 0.0]], (3, 1))
    x, rep, held = run(Planner(cfg), x, np.zeros((1, 2)), 15)
    assert "separation" in held and rep.min_distance >= 0.05 * (1 - 1e-9)


@pytest.mark.parametrize("kw, field", [
    ({"accept_ratio": 1.0}, "accept_ratio"), ({"min_scale": 0.0}, "min_scale"),
    ({"link_cap_rounds": -1}, "link_cap_rounds"),
    ({"sensing": None, "track_tails": 2.0}, "sensing.track_tails")])
def test_new_settings_are_validated(kw, field):
    with pytest.raises(ValueError, match=field):
        if "track_tails" in kw:
            SensingConfig(track_tails=kw["track_tails"])
        else:
            PlannerConfig(**kw)


def test_speeds_override_is_validated():
    with pytest.raises(ValueError, match="speeds"):
        Planner(ring_config()).step(np.zeros((2, 2)), np.zeros((1, 2)), speeds=[0.1, -1.0])


def test_each_position_set_has_its_weights_computed_once(monkeypatch):
    """One step computes the band weights and f_N once at the current positions and once at
    each judged candidate (they were computed up to five times)."""
    import coordinator.graph as graph_mod
    import coordinator.planner as planner_mod
    from coordinator.config import CollisionConfig, NetworkConfig, PlannerConfig, SensingConfig

    calls = {"band": [], "net": []}
    for mod in (planner_mod, graph_mod):
        for name, key in (("target_band", "band"), ("network_weights", "net")):
            real = getattr(mod, name)

            def counted(x, *a, _real=real, _key=key, **kw):
                calls[_key].append(np.asarray(x).tobytes())
                return _real(x, *a, **kw)
            monkeypatch.setattr(mod, name, counted)
    cfg = PlannerConfig(dim=2, formulation="sdp", sensing=SensingConfig(standoff=0.2, agent_agent=1.0),
                        network=NetworkConfig(0.2, 0.6), collision=CollisionConfig(0.02), max_backtracks=2)
    rng = np.random.default_rng(3)
    x, o = rng.normal(0.0, 0.2, (6, 2)), np.array([[0.0, 0.0], [0.3, 0.1]])
    planner = Planner(cfg)
    for _ in range(3):
        calls["band"].clear(), calls["net"].clear()
        plan = planner.step(x, o)
        for key in ("band", "net"):
            assert len(calls[key]) == len(set(calls[key])), (key, len(calls[key]), len(set(calls[key])))
        assert len(set(calls["band"])) <= plan.report.solves + 1
        x = plan.waypoints
