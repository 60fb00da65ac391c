"""The SDP step's own interior point (coordinator/formulation/sdp_ipm.py): its algebra (the
structured Schur complement is the dense G^T (W^T W)^-1 G, G^T the adjoint of G, the NT
scaling maps s and z to the same lambda) and its answers against Clarabel on the same step
values (status, objective within 1e-6 relative, promises kept), with the Clarabel fallback
for a speed of 0 and for a program without an interior optimum. No timing assertions."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.config import NetworkConfig, PlannerConfig, SensingConfig, SolverConfig
from coordinator.formulation import sdp_fast, sdp_ipm
from coordinator.formulation.problem import StepProblem
from coordinator.formulation.sdp_blocks import Blocks, Lmi, blocks_from_values
from coordinator.planner import Planner

CLARABEL_TIGHT = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}
SENSING = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=1.0)


def config(d=2, network=True, speeds=0.2, q=(0.2, 2.0)) -> PlannerConfig:
    return PlannerConfig(dim=d, dt=0.1, speeds=speeds, sensing=SENSING, solver=SolverConfig("auto"),
                         network=NetworkConfig(q_min=q[0], q_max=q[1]) if network else None)


def team(rng, n, m, d, spread=0.02):
    """Targets near the origin, agent i about the standoff from target i mod m."""
    o = rng.uniform(-spread, spread, (m, d))
    u = rng.normal(size=(n, d))
    return o[np.arange(n) % m] + 0.2 * rng.uniform(0.85, 1.15, (n, 1)) * u / np.linalg.norm(u, axis=1, keepdims=True), o


def recorded_values(monkeypatch, cfg, x, o, steps=2, speeds=None):
    """The planner's SdpStep inputs (shape, values) over a few steps from (x, o)."""
    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    seen = []
    solve = sdp_fast.SdpStep.solve

    def spy(self, values, solver, options):
        seen.append((self.shape, {k: np.array(v, copy=True) for k, v in values.items()}))
        return solve(self, values, solver, options)

    monkeypatch.setattr(sdp_fast.SdpStep, "solve", spy)
    planner = Planner(cfg)
    for _ in range(steps):
        x = planner.step(x, o, speeds=speeds).waypoints
    monkeypatch.setattr(sdp_fast.SdpStep, "solve", solve)
    return seen


def random_blocks(rng, n=6, m=2, d=2) -> Blocks:
    """Cone data with every kind of row: linear rows, step cones and pair cones, two
    visibility LMIs (with and without t) and a network LMI."""
    p = n * d + 1
    pairs = np.array([(0, 1), (2, 5), (1, 3)])
    soc_i = np.r_[np.arange(n), pairs[:, 0]]
    soc_j = np.r_[np.full(n, -1), pairs[:, 1]]
    lmis = [Lmi("vis", rng.normal(size=(n, m, d)), np.eye(n + m), True),
            Lmi("vis", rng.normal(size=(n, m, d)), np.eye(n + m), False),
            Lmi("net", rng.normal(size=(n, n, d)), np.eye(n), False)]
    return Blocks(n, m, d, rng.normal(size=(3, p)), rng.normal(size=3), soc_i, soc_j,
                  rng.uniform(0.5, 1.0, soc_i.size), 0.1 * rng.normal(size=(soc_i.size, d)), lmis=lmis)


def interior(rng, like: sdp_ipm.Cone) -> sdp_ipm.Cone:
    q = rng.normal(size=like.q.shape)
    q[:, 0] = np.linalg.norm(q[:, 1:], axis=1) + rng.uniform(0.1, 1.0, q.shape[0])
    mats = []
    for x in like.s:
        a = rng.normal(size=x.shape)
        mats.append(a @ a.T + 0.1 * np.eye(x.shape[0]))
    return sdp_ipm.Cone(rng.uniform(0.1, 2.0, like.l.shape), q, mats)


def flat(u: sdp_ipm.Cone) -> np.ndarray:
    return np.concatenate([u.l, u.q.reshape(-1)] + [x.reshape(-1) for x in u.s])


def test_schur_complement_is_the_dense_one_and_gt_is_the_adjoint():
    rng = np.random.default_rng(1)
    B = random_blocks(rng)
    h = sdp_ipm._h(B)
    W = sdp_ipm.Scaling(interior(rng, h), interior(rng, h))
    cols = [sdp_ipm._g(B, e) for e in np.eye(B.p)]
    G = np.stack([flat(c) for c in cols], axis=1)
    M = np.stack([flat(W.winv(W.winv_t(c))) for c in cols], axis=1)
    np.testing.assert_allclose(B.schur(*W.schur_data()), G.T @ M, rtol=1e-10, atol=1e-10)
    z = interior(rng, h)
    np.testing.assert_allclose(sdp_ipm._gt(B, z), G.T @ flat(z), rtol=1e-12, atol=1e-12)
    from coordinator.formulation.sdp_blocks import fix_agents

    fixed = np.zeros(B.n, dtype=bool)
    fixed[[0, 4]] = True  # held agents: zero columns, identity in H
    F = fix_agents(B, fixed)
    hf = sdp_ipm._h(F)
    W = sdp_ipm.Scaling(interior(rng, hf), interior(rng, hf))
    cols = [sdp_ipm._g(F, e) for e in np.eye(F.p)]
    G = np.stack([flat(c) for c in cols], axis=1)
    M = np.stack([flat(W.winv(W.winv_t(c))) for c in cols], axis=1)
    eye = np.diag(np.r_[np.repeat(fixed, B.d), False].astype(float))
    np.testing.assert_allclose(F.schur(*W.schur_data()), G.T @ M + eye, rtol=1e-10, atol=1e-10)


def test_nt_scaling_maps_s_and_z_to_one_lambda():
    rng = np.random.default_rng(2)
    h = sdp_ipm._h(random_blocks(rng))
    s, z = interior(rng, h), interior(rng, h)
    W = sdp_ipm.Scaling(s, z)
    lam = flat(W.lam)
    np.testing.assert_allclose(flat(W.winv_t(s)), lam, atol=1e-10)  # W^-T s = lambda
    np.testing.assert_allclose(flat(W.winv(W.lam)), flat(z), atol=1e-10)  # W^-1 lambda = z
    u = interior(rng, h)
    np.testing.assert_allclose(flat(sdp_ipm._jordan(W.lam, W.jordan_solve(u))), flat(u), atol=1e-10)
    np.testing.assert_allclose(flat(W.lam_squared()), flat(sdp_ipm._jordan(W.lam, W.lam)), atol=1e-12)
    a = W.max_step(sdp_ipm._scale(W.lam, -2.0))  # lambda - a 2 lambda stays inside for a < 1/2
    assert a == pytest.approx(0.5)


@pytest.mark.parametrize("d,network,speeds", [(2, True, 0.2), (3, True, 0.2), (2, False, 0.2), (2, True, 0.02),
                                              (3, False, 0.005)])
def test_agrees_with_clarabel_on_the_same_values(monkeypatch, d, network, speeds):
    """Random teams of 6-20 agents (R^2 and R^3, with and without the network LMI, normal and
    tight speed bounds): our interior point solves every step itself (no fallback) with
    Clarabel's status and objective t (1e-6 relative), and its step keeps the step bounds."""
    rng = np.random.default_rng(30 + d + 10 * network + int(1000 * speeds))
    for trial in range(2):
        n, m = int(rng.integers(6, 21)), int(rng.integers(1, 4))
        x, o = team(rng, n, m, d)
        ref = {}
        for shape, values in recorded_values(monkeypatch, config(d, network, speeds), x, o):
            ours = sdp_fast.SdpStep(shape)
            a = ours.solve(values, "auto", {})
            b = ref.setdefault(shape, StepProblem(shape)).solve(values, "CLARABEL", CLARABEL_TIGHT)
            assert ours.fallbacks == 0 and ours.iterations > 0, (trial, n, m)
            assert a.status == b.status.replace("optimal_inaccurate", "optimal") == "optimal"
            assert a.t == pytest.approx(b.t, rel=1e-6, abs=1e-8), (trial, n, m)
            assert np.all(np.linalg.norm(a.dx, axis=1) <= values["rho"] * (1 + 1e-9))


def test_the_planner_keeps_its_promises_with_the_interior_point(monkeypatch):
    """Through the planner (solver auto): the same status and linearised objective as the
    planner with Clarabel, and every promise (coverage, network LMI at the new positions) kept."""
    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    rng = np.random.default_rng(5)
    for trial, d in enumerate((2, 3, 2)):
        n, m = int(rng.integers(8, 18)), int(rng.integers(2, 4))
        x, o = team(rng, n, m, d)
        fast = Planner(config(d))
        ref = Planner(PlannerConfig(dim=d, dt=0.1, speeds=0.2, sensing=SENSING, network=NetworkConfig(0.2, 2.0),
                                    solver=SolverConfig("CLARABEL", tuple(CLARABEL_TIGHT.items()))))
        for _ in range(2):
            a, b = fast.step(x, o), ref.step(x, o)
            assert isinstance(fast.problem_for(n, m), sdp_fast.SdpStep)
            assert a.report.status == b.report.status.replace("optimal_inaccurate", "optimal")
            if b.report.objective_linear is not None:
                assert a.report.objective_linear == pytest.approx(b.report.objective_linear, rel=1e-6, abs=1e-8)
            assert a.report.promised and all(a.report.guarantees[k] for k in a.report.promised), trial
            x = b.waypoints
        assert fast.problem_for(n, m).fallbacks == 0


@pytest.mark.parametrize("d,network", [(2, True), (3, False)])
def test_agents_with_speed_zero_are_held_without_clarabel(monkeypatch, d, network):
    """Speed 0 leaves no interior to the agent's step cone: the interior point holds those
    agents (dx = 0 exactly) and solves for the others, with Clarabel's status and t."""
    rng = np.random.default_rng(6 + d)
    x, o = team(rng, 9, 2, d)
    speeds = np.full(9, 0.2)
    speeds[[3, 7]] = 0.0
    for shape, values in recorded_values(monkeypatch, config(d, network), x, o, steps=2, speeds=speeds):
        step = sdp_fast.SdpStep(shape)
        out = step.solve(values, "auto", {})
        ref = StepProblem(shape).solve(values, "CLARABEL", CLARABEL_TIGHT)
        assert step.fallbacks == 0 and out.status == ref.status.replace("optimal_inaccurate", "optimal")
        assert np.all(out.dx[[3, 7]] == 0.0)
        assert out.t == pytest.approx(ref.t, rel=1e-6, abs=1e-8)


def test_fixed_agents_keep_the_cones_of_their_partners():
    """fix_agents: a pair cone with one held agent holds the other alone (sign and offset),
    a violated constant cone makes the program infeasible (None)."""
    from coordinator.formulation.sdp_blocks import fix_agents

    rng = np.random.default_rng(9)
    B = random_blocks(rng)
    fixed = np.zeros(B.n, dtype=bool)
    fixed[[1, 2]] = True
    F = fix_agents(B, fixed)
    dx = rng.normal(size=(B.n, B.d))
    dx[fixed] = 0.0
    x = np.r_[dx.reshape(-1), 0.7]
    full, held = sdp_ipm._g(B, x), sdp_ipm._g(F, x)
    kept = ~fixed[B.soc_i] | (B.soc_j >= 0) & ~fixed[np.maximum(B.soc_j, 0)]
    sf, sh = sdp_ipm._h(B).q - full.q, sdp_ipm._h(F).q - held.q  # s = h - G x per cone
    np.testing.assert_allclose(sh[:, 0], sf[kept, 0])  # same radii, same distances to the cone
    np.testing.assert_allclose(np.linalg.norm(sh[:, 1:], axis=1), np.linalg.norm(sf[kept, 1:], axis=1))
    for a, b in zip(full.s, held.s):
        np.testing.assert_allclose(a, b)
    B2 = Blocks(B.n, B.m, B.d, B.lin_g, B.lin_h, np.r_[B.soc_i, 1], np.r_[B.soc_j, 2], np.r_[B.soc_r, 0.5],
                np.vstack([B.soc_o, [[3.0, 0.0]]]), lmis=B.lmis)  # a cone of two held agents, violated
    assert fix_agents(B2, fixed) is None


def test_a_program_without_a_solution_is_not_reported_optimal(monkeypatch):
    """A network bound no step can reach: the interior point finds the certificate (not an
    optimum), the step goes to Clarabel and reports Clarabel's status (infeasible)."""
    rng = np.random.default_rng(7)
    x, o = team(rng, 8, 2, 2)
    shape, values = recorded_values(monkeypatch, config(), x, o, steps=1)[0]
    values = dict(values, b_net=np.array(50.0))
    x_ipm, status, iterations = sdp_ipm.solve(blocks_from_values(shape, values))
    assert status == "infeasible" and iterations < 30  # a Farkas certificate, not the iteration limit
    step = sdp_fast.SdpStep(shape)
    out = step.solve(values, "auto", {})
    ref = StepProblem(shape).solve(values, "CLARABEL", CLARABEL_TIGHT)
    assert step.fallbacks == 1 and out.status == ref.status and "infeasible" in ref.status


def test_the_cvxopt_method_gives_the_same_step(monkeypatch):
    """method="cvxopt" (CVXOPT's cone LP with the same Schur complement, kept for comparison)."""
    pytest.importorskip("cvxopt")
    rng = np.random.default_rng(8)
    x, o = team(rng, 10, 3, 2)
    shape, values = recorded_values(monkeypatch, config(), x, o, steps=1)[0]
    a = sdp_fast.SdpStep(shape).solve(values, "auto", {})
    b = sdp_fast.SdpStep(shape, method="cvxopt").solve(values, "auto", {})
    assert a.status == b.status == "optimal" and a.t == pytest.approx(b.t, rel=1e-6)


def test_a_time_limit_stops_the_interior_point(monkeypatch):
    """The realtime budget (solver option time_limit, s) ends our interior point as it ends
    Clarabel: no step, status time_limit, no Clarabel solve after it."""
    rng = np.random.default_rng(10)
    x, o = team(rng, 12, 2, 2)
    shape, values = recorded_values(monkeypatch, config(), x, o, steps=1)[0]
    step = sdp_fast.SdpStep(shape)
    out = step.solve(values, "auto", {"time_limit": 1e-9})
    assert out.status == "time_limit" and out.dx is None and step.fallbacks == 0
    assert step.solve(values, "auto", {"time_limit": 60.0}).status == "optimal"
