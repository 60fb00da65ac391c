"""The fast paths of the planner give what the cvxpy path gives: the SOCP step through
solve_socp_fast (solver "auto" / "FAST") against Clarabel through cvxpy (solver "CLARABEL"), a
forced solver choice is honoured, and a large SOCP team's report (lambda2_V and the smallest
distance left out) goes through the protocol. No timing assertions."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.config import PlannerConfig, SensingConfig, SolverConfig
from coordinator.errors import ConfigError
from coordinator.solvers.fast_step import FastSocpStep
from coordinator.formulation.problem import StepProblem
from coordinator.planner import Planner
from coordinator.stepper import to_message
from swarm.protocol import StepReport, decode

TIGHT = (("tol_gap_abs", 1e-11), ("tol_gap_rel", 1e-11), ("tol_feas", 1e-11))
SENSING = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free")


def socp_config(solver: str, options=(), **kw) -> PlannerConfig:
    return PlannerConfig(dim=kw.pop("dim", 2), dt=0.1, speeds=0.2, formulation="socp", sensing=SENSING,
                         solver=SolverConfig(solver, options), **kw)


def overlapping(rng, n, m, d):
    """Targets within 0.03 of the origin, agents about 0.2 from it: every agent sees every
    target with a nonzero gradient, so the optimal step of every agent is unique."""
    o = rng.uniform(-0.03, 0.03, (m, d))
    u = rng.normal(size=(n, d))
    return 0.2 * rng.uniform(0.85, 1.15, (n, 1)) * u / np.linalg.norm(u, axis=1, keepdims=True), o


def separate(rng, n, m, d):
    """Targets far apart, agent i near target i mod m (each sees one target): the optimum is
    unique in value only (agents of the targets that do not bind may move in many ways)."""
    o = rng.uniform(-1.0, 1.0, (m, d)) * 3.0
    u = rng.normal(size=(n, d))
    return o[np.arange(n) % m] + 0.2 * rng.uniform(0.8, 1.2, (n, 1)) * u / np.linalg.norm(u, axis=1, keepdims=True), o


@pytest.mark.parametrize("objective", ["max_lambda2_visibility", "max_min_coverage"])
def test_fast_and_cvxpy_paths_give_the_same_waypoints(objective):
    """20 random instances (n 1..60, m 1..4, R^2 and R^3), three steps each from the same
    positions: the waypoints agree to 1e-6 and so do status, objective and guarantees."""
    rng = np.random.default_rng(11)
    for trial in range(20):
        n, m, d = int(rng.integers(1, 61)), int(rng.integers(1, 5)), int(rng.integers(2, 4))
        fast = Planner(socp_config("auto", objective=objective, dim=d))
        ref = Planner(socp_config("CLARABEL", TIGHT, objective=objective, dim=d))
        x, o = overlapping(rng, n, m, d)
        for _ in range(3):
            a, b = fast.step(x, o), ref.step(x, o)
            assert a.report.status == b.report.status, (trial, a.report.status, b.report.status)
            np.testing.assert_allclose(a.waypoints, b.waypoints, atol=1e-6, rtol=0, err_msg=str(trial))
            assert a.report.guarantees == b.report.guarantees
            if b.report.objective_linear is not None:
                assert a.report.objective_linear == pytest.approx(b.report.objective_linear, abs=1e-6)
            x = b.waypoints


def test_fast_and_cvxpy_paths_agree_in_value_where_steps_are_not_unique():
    """Each agent sees one target: the optimum (the smallest linearised bi-nodal weight) agrees
    to 1e-6 and every promise is kept by both. (The steps differ: where the optimum is not
    unique, the fast path moves the agents of the targets that do not bind to raise their own
    targets as far as possible, Clarabel stops near the middle of the optimal face.)"""
    rng = np.random.default_rng(12)
    for trial in range(10):
        n, m = int(rng.integers(3, 80)), int(rng.integers(2, 5))
        fast, ref = Planner(socp_config("FAST")), Planner(socp_config("CLARABEL", TIGHT))
        x, o = separate(rng, n, m, 2)
        a, b = fast.step(x, o), ref.step(x, o)
        # the values are 1e-12 .. 3.4e-7 (the Gaussian tails of the unseen target) and agree to
        # 2.2e-12 (measured 2026-12-17); abs=1e-6 was above every value: a fast path that
        # reported 0 passed (issue #18's tolerance sweep)
        assert a.report.objective_linear == pytest.approx(b.report.objective_linear, rel=1e-4, abs=2e-11), trial
        for plan in (a, b):
            assert all(plan.report.guarantees[k] for k in plan.report.promised)


def test_acquisition_with_seen_rows_matches_cvxpy():
    """A target nobody sees (coverage acquired, seen targets must stay seen): the fast path
    either keeps the seen rows at its optimum or hands the step to cvxpy; the value agrees."""
    rng = np.random.default_rng(13)
    for trial in range(6):
        x, o = overlapping(rng, 12, 2, 2)
        o = np.vstack([o, [[0.6, 0.0]]])  # a third target out of everyone's band
        fast, ref = Planner(socp_config("auto")), Planner(socp_config("CLARABEL", TIGHT))
        a, b = fast.step(x, o), ref.step(x, o)
        assert a.report.mode == b.report.mode == "acquire"
        # the values are 1e-12 .. 3.4e-7 (the Gaussian tails of the unseen target) and agree to
        # 2.2e-12 (measured 2026-12-17); abs=1e-6 was above every value: a fast path that
        # reported 0 passed (issue #18's tolerance sweep)
        assert a.report.objective_linear == pytest.approx(b.report.objective_linear, rel=1e-4, abs=2e-11), trial
        assert a.report.observers[:2] == b.report.observers[:2] and min(a.report.observers[:2]) >= 1


def test_seen_row_violated_at_the_fast_optimum_goes_to_cvxpy():
    """One agent at the outer edge of target 0's band, target 1 unseen beyond it: the max-min
    optimum without the seen row walks out of target 0's band, so the fast path hands the step
    (the gradient columns included) to cvxpy, and the plan is Clarabel's."""
    x, o = np.array([[0.2951, -0.0224]]), np.array([[0.0, 0.0], [0.6609, 0.0]])
    fast, ref = Planner(socp_config("auto")), Planner(socp_config("CLARABEL", TIGHT))
    a, b = fast.step(x, o), ref.step(x, o)
    assert fast.problem_for(1, 2).fallbacks == 1
    assert a.report.mode == b.report.mode == "acquire" and a.report.status == b.report.status
    np.testing.assert_allclose(a.waypoints, b.waypoints, atol=1e-6)
    assert a.report.observers[0] >= 1


def test_forced_solver_choice_is_honoured():
    x, o = overlapping(np.random.default_rng(1), 8, 2, 2)
    auto, clarabel, fast = (Planner(socp_config(name)) for name in ("auto", "CLARABEL", "FAST"))
    for planner, kind in ((auto, FastSocpStep), (fast, FastSocpStep), (clarabel, StepProblem)):
        planner.step(x, o)
        assert isinstance(planner.problem_for(8, 2), kind)
    sdp = Planner(PlannerConfig(sensing=SENSING, solver=SolverConfig("auto")))
    assert isinstance(sdp.problem_for(4, 1), StepProblem)  # auto: Clarabel where the fast path does not apply
    assert sdp.step(x[:4], o[:1]).report.solves >= 1
    with pytest.raises(ConfigError, match="solver.name"):
        Planner(PlannerConfig(sensing=SENSING, solver=SolverConfig("FAST")))  # SDP: not the fast path's problem
    with pytest.raises(ConfigError, match="solver.name"):
        Planner(socp_config("FAST", objective="min_motion"))


def test_large_socp_team_report_without_lambda2_visibility():
    """500 agents: lambda2_V (an eigensolve of the 503 x 503 Laplacian) and the smallest
    distance are left out (None); the report still goes through the protocol."""
    x, o = separate(np.random.default_rng(2), 500, 3, 2)
    planner = Planner(socp_config("auto"))
    for _ in range(2):
        plan = planner.step(x, o)
        x = plan.waypoints
    rep = plan.report
    assert rep.lambda2_visibility is None and rep.lambda2_visibility_linear is None and rep.min_distance is None
    assert rep.guarantees["coverage"] and min(rep.observers) >= 1 and rep.objective is not None
    msg = to_message(1, 0, rep, tuple(range(500)), x, (), None, ())
    back = decode(msg.encode(), StepReport)
    assert back.lambda2_visibility is None and back.observers == rep.observers
    small = Planner(socp_config("auto")).step(x[:12], o).report
    assert small.lambda2_visibility is not None and small.min_distance is not None


def test_socp_baselines_solve_the_planners_program():
    """`swarm bench --baseline` times eq. 20 as the planner solves it: the vectorised and the
    one-by-one transcriptions reach solve_socp_fast's optimum (each agent sees every target
    here, so the step is unique) to Clarabel's default accuracy."""
    from coordinator.formulation.baseline import baseline_step
    from coordinator.solvers.socp_fast import solve_socp_fast
    from coordinator.weights import target_weights

    rng = np.random.default_rng(14)
    config = socp_config("auto")
    for n, m, forms in ((9, 2, ("P", "loop")), (40, 3, ("P",))):
        x, o = overlapping(rng, n, m, 2)
        w = target_weights(x, o, config.sensing)
        rho = np.full(n, config.dt * 0.2)
        fast = solve_socp_fast(w.f, w.g, rho)
        for form in forms:
            dx, ms = baseline_step(config, x, o, form=form)
            value = float((w.f.sum(axis=0) + np.einsum("ijd,id->j", w.g, dx)).min()) / n
            assert value == pytest.approx(fast.s, abs=1e-6) and ms > 0.0
            np.testing.assert_allclose(dx, fast.dx, atol=1e-4)


SDP_TIGHT = (("tol_gap_abs", 1e-9), ("tol_gap_rel", 1e-9), ("tol_feas", 1e-9))


def _plain(status: str) -> str:
    return status.replace("optimal_inaccurate", "optimal")


def sdp_config(solver: str, options=(), network=True, **kw) -> PlannerConfig:
    from coordinator.config import NetworkConfig

    sensing = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=1.0)
    return PlannerConfig(dim=kw.pop("dim", 2), dt=0.1, speeds=0.2, sensing=sensing,
                         network=NetworkConfig(q_min=0.2, q_max=2.0) if network else None,
                         solver=SolverConfig(solver, options), **kw)


@pytest.mark.parametrize("network", [True, False])
def test_structured_sdp_matches_clarabel(monkeypatch, network):
    """The SDP through the structured interior point (solver auto, sdp_ipm) against
    Clarabel: same status, objective (the linearised lambda2 bound t) within 1e-6 relative, and
    every promise kept; 8 random teams of 2-12 agents, R^2 and R^3, two steps each."""
    from coordinator.solvers import sdp_step as sdp_fast

    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    rng = np.random.default_rng(21)
    for trial in range(8):
        n, m, d = int(rng.integers(2, 13)), int(rng.integers(1, 4)), int(rng.integers(2, 4))
        fast = Planner(sdp_config("auto", network=network, dim=d))
        ref = Planner(sdp_config("CLARABEL", SDP_TIGHT, network=network, dim=d))
        x, o = separate(rng, n, m, d)
        x = 0.1 * x  # a team close enough for the radio links
        o = 0.1 * o
        for _ in range(2):
            a, b = fast.step(x, o), ref.step(x, o)
            assert isinstance(fast.problem_for(n, m), sdp_fast.SdpStep)
            assert _plain(a.report.status) == _plain(b.report.status), (trial, a.report.status, b.report.status)
            if b.report.objective_linear is not None:
                assert a.report.objective_linear == pytest.approx(b.report.objective_linear, rel=1e-6, abs=1e-8), trial
            assert all(a.report.guarantees[k] for k in a.report.promised)
            x = b.waypoints


def test_structured_sdp_holds_zero_speed_agents(monkeypatch):
    """An agent with speed 0 stays where it is; the others' step is the interior point's own."""
    from coordinator.solvers import sdp_step as sdp_fast

    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    x, o = separate(np.random.default_rng(3), 5, 2, 2)
    planner = Planner(sdp_config("auto"))
    plan = planner.step(0.1 * x, 0.1 * o, speeds=np.array([0.2, 0.0, 0.2, 0.2, 0.2]))
    assert planner.problem_for(5, 2).fallbacks == 0
    np.testing.assert_array_equal(plan.waypoints[1], 0.1 * x[1])


def test_fast_paths_on_hard_instances(monkeypatch):
    """The hard instances of test_planner (teams of 1-8, coincident agents, zero speeds, targets
    far away, R^2 and R^3) through the fast paths (solver auto: the SOCP's fast solver, the
    structured SDP with and without the network): no exception, finite waypoints within the
    step bounds, every promise kept."""
    from coordinator.config import NetworkConfig
    from coordinator.solvers import sdp_step as sdp_fast

    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    sens = SensingConfig(standoff=0.1, tolerance_low=0.04, tolerance_high=0.04, gamma="scale_free", agent_agent=1.0)
    net = NetworkConfig(q_min=0.05, q_max=0.3)
    configs = [PlannerConfig(sensing=sens, formulation="socp", solver=SolverConfig("auto")),
               PlannerConfig(dim=3, sensing=sens, formulation="socp", solver=SolverConfig("auto"),
                             objective="max_min_coverage"),
               PlannerConfig(sensing=sens, network=net, solver=SolverConfig("auto")),
               PlannerConfig(dim=3, sensing=sens, solver=SolverConfig("auto"))]
    planners = [Planner(cfg) for cfg in configs]
    rng = np.random.default_rng(2025)
    for trial in range(120):
        planner = planners[trial % len(planners)]
        dim = planner.config.dim
        n, m = int(rng.integers(1, 9)), int(rng.integers(1, 3))
        x = rng.normal(0.0, rng.choice([1e-6, 0.02, 0.1, 0.5]), (n, dim))
        if n > 1 and rng.random() < 0.3:
            x[1] = x[0]
        o = rng.normal(0.0, 0.1, (m, dim)) + (rng.choice([0.0, 5.0, 1e3]) if rng.random() < 0.4 else 0.0)
        speeds = rng.choice([0.0, 1e-9, 0.1, 5.0], size=n) if rng.random() < 0.5 else None
        plan = planner.step(x, o, speeds=speeds)
        assert plan.waypoints.shape == x.shape and np.all(np.isfinite(plan.waypoints)), trial
        bound = (np.full(n, 0.1) if speeds is None else speeds) * planner.config.dt
        assert np.all(np.linalg.norm(plan.waypoints - x, axis=1) <= bound * (1 + 1e-6) + 1e-9), trial
        for name in plan.report.promised:
            assert plan.report.guarantees[name], (trial, plan.report)


def test_scenario_bench_replays_the_lockstep_run():
    """`swarm bench --scenario` times the steps of a lockstep run: the inputs it records are the
    run's own (a fresh planner given them makes the plans swarm sim made, step by step), and
    the command reports them as one JSON object (real process)."""
    import json
    import subprocess
    import sys

    from swarm.run.bench import scenario_inputs
    from coordinator.from_scenario import planner_config
    from swarm.run.sim import run_sim
    from swarm.scenario import load_scenario

    sc = load_scenario("fig7").with_overrides(steps=12)
    inputs = scenario_inputs(sc, progress=False)
    reports = run_sim(sc, progress=False).reports
    assert len(inputs) == len(reports) == 12
    np.testing.assert_array_equal(inputs[0][0], sc.initial_agent_positions())
    assert not np.array_equal(inputs[0][1], inputs[-1][1])  # the targets moved
    planner = Planner(planner_config(sc))
    speeds = np.asarray(sc.agent_speeds(), dtype=float)
    for (x, o, cov, ids), rep in zip(inputs, reports):
        assert cov is None and ids is None  # the targets are known
        got = planner.step(x, o, speeds=speeds).report
        assert (got.status, got.objective) == (rep.status, rep.objective)
    # an estimation run: the inputs are the coordinator's (estimates and their covariances)
    est = load_scenario("track-evaders").with_overrides(steps=6)
    est_inputs = scenario_inputs(est, progress=False)
    est_reports = run_sim(est, progress=False).reports
    planner = Planner(planner_config(est))
    speeds = np.asarray(est.agent_speeds(), dtype=float)
    assert len(est_inputs) == 6
    for (x, o, cov, ids), rep in zip(est_inputs, est_reports):
        assert cov.shape == (len(o), 2, 2) and ids == tuple(range(len(o)))
        got = planner.step(x, o, speeds=speeds, covariances=cov).report
        assert (got.status, got.objective) == (rep.status, rep.objective)
    res = subprocess.run([sys.executable, "-m", "swarm.run.cli", "bench", "--scenario", "fig7", "--steps", "5",
                          "--baseline", "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["scenario"] == "fig7" and out["steps"] == 4 and out["agents"] == 3
    assert out["p99_ms"] >= out["median_ms"] > 0 and out["baseline_median_ms"] > 0
    assert out["solver_median_ms"] is not None and out["overhead_total"] is not None


def test_baseline_times_a_failed_solve(monkeypatch):
    """The plain transcription can be a program Clarabel gives up on (a fig8-ring step did:
    SolverError); the baseline then returns dx = 0 and the time spent, and `swarm bench`
    goes on instead of ending in a traceback."""
    import cvxpy as cp

    from coordinator.formulation.baseline import baseline_step

    def give_up(self, *args, **kwargs):
        raise cp.error.SolverError("Solver 'CLARABEL' failed.")

    monkeypatch.setattr(cp.Problem, "solve", give_up)
    rng = np.random.default_rng(3)
    x, o = separate(rng, 6, 2, 2)
    dx, ms = baseline_step(sdp_config("auto"), 0.1 * x, 0.1 * o)
    assert dx.shape == (6, 2) and not dx.any() and ms > 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_sdp_baseline_forms_reach_the_same_optimum(dim):
    """The three LMI forms of the plain transcription (the paper's orthonormal P, the shift form,
    the sparse difference basis D^T L D >= t D^T D) state the same lambda2 bounds: the same
    optimum t, read off each returned step with the exact linearised lambda2."""
    from coordinator.formulation.baseline import baseline_step, step_quality
    from coordinator.bench import bench_config, build_parser, instance

    config = bench_config(build_parser().parse_args(["--formulation", "sdp", "--agents", "7", "--dim", str(dim)]))
    x, o = instance(7, 3, dim, seed=5)
    rho = float(config.speeds_for(7)[0]) * config.dt
    ts = {}
    for form in ("P", "shift", "sparse"):
        dx, _ = baseline_step(config, x, o, form=form)
        ts[form], excess, slack = step_quality(config, x, o, dx)
        assert excess <= 1e-6 * rho and slack >= -1e-7
    assert ts["sparse"] == pytest.approx(ts["P"], rel=1e-6) and ts["shift"] == pytest.approx(ts["P"], rel=1e-6)
    assert ts["P"] > step_quality(config, x, o, np.zeros_like(x))[0]  # the step improves lambda2
