"""The SDP step's own interior point (coordinator/solvers/sdp_ipm.py): its algebra (the
structured Schur complement is the dense G^T (W^T W)^-1 G, G^T the adjoint of G, the NT
scaling maps s and z to the same lambda; the Newton system with extras eliminated) and its
answers against Clarabel on the planner's step data (status, objective within 1e-6 relative,
promises kept, also with collision and k-coverage), with the Clarabel fallback for a program
without an interior optimum; agents of speed 0 held. Every constraint on random StepData:
test_sdp_ipm_full.py. No timing assertions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from coordinator.config import NetworkConfig, PlannerConfig, SensingConfig, SolverConfig
from coordinator.solvers import sdp_ipm
from coordinator.solvers import sdp_step as sdp_fast
from coordinator.formulation.problem import StepProblem
from coordinator.solvers.sdp_blocks import Blocks, DenseLmi
from coordinator.solvers.sdp_kkt import Kkt, RowSplit
from coordinator.solvers.sdp_lmi import Lmi
from coordinator.solvers.sdp_rows import blocks_from_data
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


def backend(planner: Planner, n: int, m: int):
    """The planner's backend of the shape (unwrapped from planner._ValuesStep while that
    TEMPORARY wrapper still hands SdpStep a values dict)."""
    step = planner.problem_for(n, m)
    return getattr(step, "inner", step)


def recorded_data(monkeypatch, cfg, x, o, steps=2, speeds=None):
    """The planner's SdpStep inputs (shape, StepData) over a few steps from (x, o)."""
    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    seen = []
    solve = sdp_fast.SdpStep.solve

    def spy(self, data, solver, options):
        seen.append((self.shape, data))
        return solve(self, data, solver, options)

    monkeypatch.setattr(sdp_fast.SdpStep, "solve", spy)
    planner = Planner(cfg)
    for _ in range(steps):
        x = planner.step(x, o, speeds=speeds).waypoints
    monkeypatch.setattr(sdp_fast.SdpStep, "solve", solve)
    return seen


def random_lin(rng, p: int, n_dense: int, n_elim: int) -> np.ndarray:
    """Linear rows over (core, dense extras, eliminated extras): three rows without eliminated
    extras, two rows per eliminated extra (it alone; it with core and dense entries) and two
    dense rows holding every eliminated extra."""
    py = p + n_dense
    rows = [np.r_[rng.normal(size=py), np.zeros(n_elim)] for _ in range(3)]
    for k in range(n_elim):
        e = np.zeros(n_elim)
        e[k] = -1.0
        rows += [np.r_[np.zeros(py), e], np.r_[rng.normal(size=py) * (rng.random(py) < 0.3), -0.5 * e]]
    rows += [np.r_[rng.normal(size=py), rng.uniform(0.1, 1.0, n_elim)] for _ in range(2 if n_elim else 0)]
    return np.array(rows)


def random_blocks(rng, n=6, m=2, d=2, extras=(0, 0), epigraphs=(), quad=False, dense=False) -> Blocks:
    """Cone data with every kind of row: linear rows (with extras: some holding the eliminated
    ones), step cones and pair cones, two visibility LMIs (with and without t), a network LMI
    and a combination star (with t); `epigraphs`: agents with a motion epigraph cone (s, dx_a),
    s the dense extras in turn; quad: a cost with agent-diagonal PSD quadratic terms; dense: a
    DenseLmi block on a few dx columns and the last dense extra."""
    p = n * d + 1
    pairs = np.array([(0, 1), (2, 5), (1, 3), (4, 0)])
    epi = np.asarray(epigraphs, dtype=int)
    soc_i = np.r_[np.arange(n), pairs[:, 0], epi]
    soc_j = np.r_[np.full(n, -1), pairs[:, 1], np.full(epi.size, -1)]
    soc_s = np.r_[np.full(n + pairs.shape[0], -1), p + np.arange(epi.size)]
    inc = rng.uniform(size=(4, n)) * (rng.random((4, n)) < 0.7)
    lmis = [Lmi("vis", rng.normal(size=(n, m, d)), np.eye(n + m), True),
            Lmi("vis", rng.normal(size=(n, m, d)), np.eye(n + m), False),
            Lmi("net", rng.normal(size=(n, n, d)), np.eye(n), False),
            Lmi("star", rng.normal(size=(n, d)), np.eye(5), True, inc)]
    lin = random_lin(rng, p, *extras)
    radius, offset = rng.uniform(0.5, 1.0, soc_i.size), 0.1 * rng.normal(size=(soc_i.size, d))
    radius[soc_s >= 0], offset[soc_s >= 0] = 0.0, 0.0
    a = rng.normal(size=(n, d, d))
    blocks = []
    if dense:
        cols = np.r_[0, 3, 2 * d + 1, p - 2, p - 1, p + extras[0] - 1]  # dx_0, dx_1, dx_2, dx_(n-1) entries, t, an extra
        F = rng.normal(size=(cols.size, 4, 4))
        blocks = [DenseLmi(cols, F + F.transpose(0, 2, 1), 3.0 * np.eye(4))]
    return Blocks(n, m, d, lin, rng.normal(size=lin.shape[0]), soc_i, soc_j, radius, offset, lmis=lmis,
                  n_dense=extras[0], n_elim=extras[1], soc_s=soc_s,
                  quad=np.einsum("akl,aml->akm", a, a) if quad else None, dense=blocks)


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


def dense_newton(B: Blocks, W: sdp_ipm.Scaling) -> np.ndarray:
    """G^T (W^T W)^-1 G from the columns of G, plus I on the held agents' columns."""
    cols = [sdp_ipm._g(B, e) for e in np.eye(B.nx)]
    G = np.stack([flat(c) for c in cols], axis=1)
    M = np.stack([flat(W.winv(W.winv_t(c))) for c in cols], axis=1)
    held = np.zeros(B.nx)
    if B.fixed is not None:
        held[: B.p - 1] = np.repeat(B.fixed, B.d)
    quad = np.stack([B.quad_x(e) for e in np.eye(B.nx)], axis=1)  # the cost's P, column by column
    return G.T @ M + np.diag(held) + quad


@pytest.mark.parametrize("extras,epigraphs,quad,dense", [((0, 0), (), False, False), ((2, 0), (), False, False),
                                                          ((0, 4), (), False, False), ((3, 5), (), False, False),
                                                          ((2, 0), (1, 3), False, False),
                                                          ((3, 5), (5, 2, 1), False, False), ((0, 4), (), True, False),
                                                          ((3, 5), (1,), True, True)])
def test_newton_system_is_the_dense_one_and_gt_is_the_adjoint(extras, epigraphs, quad, dense):
    """sdp_kkt.Kkt solves with the dense P + G^T (W^T W)^-1 G (extras in the Schur complement or
    eliminated, dense rows through Woodbury, motion epigraphs' first entries, the cost's
    quadratic part P, DenseLmi blocks); G^T is the adjoint of G; held agents get I (and no
    quadratic cost, and leave the DenseLmi blocks)."""
    from coordinator.solvers.sdp_blocks import fix_agents

    rng = np.random.default_rng(1 + sum(extras) + len(epigraphs) + quad + 2 * dense)
    B = random_blocks(rng, extras=extras, epigraphs=epigraphs, quad=quad, dense=dense)
    r = rng.normal(size=B.nx)
    for blocks in (B, fix_agents(B, np.isin(np.arange(B.n), [0, 4]))):
        h = sdp_ipm._h(blocks)
        W = sdp_ipm.Scaling(interior(rng, h), interior(rng, h))
        kkt = Kkt(blocks, RowSplit(blocks.lin, blocks.p + blocks.n_dense), *W.schur_data())
        np.testing.assert_allclose(kkt.solve(r), np.linalg.solve(dense_newton(blocks, W), r), rtol=1e-8, atol=1e-9)
        z = interior(rng, h)
        G = np.stack([flat(sdp_ipm._g(blocks, e)) for e in np.eye(blocks.nx)], axis=1)
        np.testing.assert_allclose(sdp_ipm._gt(blocks, z), G.T @ flat(z), rtol=1e-12, atol=1e-12)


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
        for shape, data in recorded_data(monkeypatch, config(d, network, speeds), x, o):
            ours = sdp_fast.SdpStep(shape)
            a = ours.solve(data, "auto", {})
            b = ref.setdefault(shape, StepProblem(shape)).solve(data, "CLARABEL", CLARABEL_TIGHT)
            assert ours.fallbacks == 0 and ours.iterations > 0, (trial, n, m)
            assert a.status == b.status.replace("optimal_inaccurate", "optimal") == "optimal"
            assert a.t == pytest.approx(b.t, rel=1e-6, abs=1e-8), (trial, n, m)
            assert np.all(np.linalg.norm(a.dx, axis=1) <= data.rho * (1 + 1e-9))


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
            assert isinstance(backend(fast, n, m), sdp_fast.SdpStep)
            assert a.report.status == b.report.status.replace("optimal_inaccurate", "optimal")
            if b.report.objective_linear is not None:
                assert a.report.objective_linear == pytest.approx(b.report.objective_linear, rel=1e-6, abs=1e-8)
            assert a.report.promised and all(a.report.guarantees[k] for k in a.report.promised), trial
            x = b.waypoints
        assert backend(fast, n, m).fallbacks == 0


@pytest.mark.parametrize("d,network", [(2, True), (3, False)])
def test_agents_with_speed_zero_are_held_without_clarabel(monkeypatch, d, network):
    """Speed 0 leaves no interior to the agent's step cone: the interior point holds those
    agents (dx = 0 exactly) and solves for the others, with Clarabel's status and t."""
    rng = np.random.default_rng(6 + d)
    x, o = team(rng, 9, 2, d)
    speeds = np.full(9, 0.2)
    speeds[[3, 7]] = 0.0
    for shape, data in recorded_data(monkeypatch, config(d, network), x, o, steps=2, speeds=speeds):
        step = sdp_fast.SdpStep(shape)
        out = step.solve(data, "auto", {})
        ref = StepProblem(shape).solve(data, "CLARABEL", CLARABEL_TIGHT)
        assert step.fallbacks == 0 and out.status == ref.status.replace("optimal_inaccurate", "optimal")
        assert np.all(out.dx[[3, 7]] == 0.0)
        assert out.t == pytest.approx(ref.t, rel=1e-6, abs=1e-8)


def test_fixed_agents_keep_the_cones_of_their_partners():
    """fix_agents: a pair cone with one held agent holds the other alone (sign and offset),
    a violated constant cone makes the program infeasible (None)."""
    from coordinator.solvers.sdp_blocks import fix_agents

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
    B2 = Blocks(B.n, B.m, B.d, B.lin, B.lin_h, np.r_[B.soc_i, 1], np.r_[B.soc_j, 2], np.r_[B.soc_r, 0.5],
                np.vstack([B.soc_o, [[3.0, 0.0]]]), lmis=B.lmis)  # a cone of two held agents, violated
    assert fix_agents(B2, fixed) is None
    B3 = Blocks(B.n, B.m, B.d, B.lin, B.lin_h, np.r_[B.soc_i, 1], np.r_[B.soc_j, 2], np.r_[B.soc_r, 0.5],
                np.vstack([B.soc_o, [[0.5, 0.0]]]), lmis=B.lmis)  # a cone of two held agents on its boundary
    assert fix_agents(B3, fixed) is not None
    full = random_blocks(np.random.default_rng(9), extras=(3, 5), quad=True, dense=True)
    full.c[: full.p - 1] = 1.0
    F = fix_agents(full, np.isin(np.arange(full.n), [0, 5]))
    assert F.dims()["s"] == full.dims()["s"]  # the same LMIs and DenseLmi blocks
    held = np.repeat(F.fixed, F.d)
    for col in range(F.nx):
        e = np.zeros(F.nx)
        e[col] = 1.0
        if col < F.p - 1 and held[col]:  # a held agent's dx is in no row, cone, LMI or cost
            assert not np.any(flat(sdp_ipm._g(F, e))) and F.c[col] == 0.0 and not np.any(F.quad_x(e)), col
        else:  # every other column keeps its LMI and DenseLmi entries and its cost
            for a, b in zip(sdp_ipm._g(F, e).s, sdp_ipm._g(full, e).s):
                np.testing.assert_array_equal(a, b)
            assert F.c[col] == full.c[col] and np.array_equal(F.quad_x(e), full.quad_x(e)), col
    moving = random_blocks(np.random.default_rng(9), extras=(2, 0), epigraphs=(0, 3))  # epigraphs of free agents
    assert fix_agents(moving, fixed) is not None
    assert fix_agents(random_blocks(np.random.default_rng(9), extras=(2, 0), epigraphs=(0, 2)), fixed) is None


def test_a_program_without_a_solution_is_not_reported_optimal(monkeypatch):
    """A network bound no step can reach: the interior point finds the certificate (not an
    optimum), the step goes to Clarabel and reports Clarabel's status (infeasible)."""
    rng = np.random.default_rng(7)
    x, o = team(rng, 8, 2, 2)
    shape, data = recorded_data(monkeypatch, config(), x, o, steps=1)[0]
    data = replace(data, network=replace(data.network, bound=50.0))
    x_ipm, status, iterations = sdp_ipm.solve(blocks_from_data(shape, data))
    assert status == "infeasible" and iterations < 30  # a Farkas certificate, not the iteration limit
    step = sdp_fast.SdpStep(shape)
    out = step.solve(data, "auto", {})
    ref = StepProblem(shape).solve(data, "CLARABEL", CLARABEL_TIGHT)
    assert step.fallbacks == 1 and out.status == ref.status and "infeasible" in ref.status


@pytest.mark.parametrize("formulation,d", [("sdp", 2), ("socp", 3)])
def test_min_motion_through_the_planner_agrees_with_clarabel(monkeypatch, formulation, d):
    """min_motion with the network LMI through the planner (14 agents): the interior point's
    solves reach the cvxpy StepProblem's objective to 1e-6 without a fallback: t while acquiring;
    while tracking sum ||dx||, which is 0 here (dx = 0 keeps every promise: nothing makes a
    covered team move; test_sdp_ipm_full's programs make it move); the plans keep every promise."""
    from dataclasses import replace as dc_replace

    rng = np.random.default_rng(41 + d)
    x, o = team(rng, 14, 2, d)
    cfg = dc_replace(config(d, network=True), objective="min_motion", formulation=formulation)
    tracked = 0
    for shape, data in recorded_data(monkeypatch, cfg, x, o, steps=3):
        ours = sdp_fast.SdpStep(shape)
        a = ours.solve(data, "auto", {})
        b = StepProblem(shape).solve(data, "CLARABEL", CLARABEL_TIGHT)
        assert ours.fallbacks == 0 and a.ok and b.ok, (a.status, b.status)
        if data.acquire:
            assert a.t == pytest.approx(b.t, rel=1e-6, abs=1e-8)
        else:
            tracked += 1
            cost = lambda dx: float(np.linalg.norm(dx, axis=1).sum())  # noqa: E731
            assert cost(a.dx) == pytest.approx(cost(b.dx), rel=1e-6, abs=1e-8) and cost(a.dx) <= 1e-6
    assert tracked >= 1
    planner = Planner(cfg)
    for _ in range(2):
        plan = planner.step(x, o)
        assert all(plan.report.guarantees[k] for k in plan.report.promised), plan.report
        x = plan.waypoints


def test_a_large_team_never_falls_back_to_the_cvxpy_reference(monkeypatch):
    """150 agents (the SDP's visibility LMI): where the interior point does not finish, the cvxpy
    reference (~GiBs, minutes a step at this size) is not built; the solve fails and the planner
    holds its team where it is, every promise kept. A small team still falls back."""
    import coordinator.formulation.problem as problem

    built = []
    monkeypatch.setattr(problem.StepProblem, "__init__", lambda self, shape: built.append(shape.n) or None)
    monkeypatch.setattr(problem.StepProblem, "solve", lambda self, data, solver, options: sdp_fast.SolveOutcome(
        "infeasible", None, None, 0.0, None))
    monkeypatch.setattr(sdp_ipm, "solve", lambda B, **kw: (None, "error", 3))
    rng = np.random.default_rng(4)
    x, o = team(rng, 150, 3, 2)
    planner = Planner(config(2, network=False))
    plan = planner.step(x, o)
    assert built == [] and backend(planner, 150, 3).fallbacks >= 1
    assert plan.report.status.startswith("hold") and np.array_equal(plan.waypoints, x)
    x, o = team(rng, 14, 2, 2)
    Planner(config(2, network=False)).step(x, o)
    assert built == [14]  # the reference fits a small team: the fallback stays


def test_the_cvxopt_method_gives_the_same_step(monkeypatch):
    """method="cvxopt" (CVXOPT's cone LP with the same Schur complement, kept for comparison)."""
    pytest.importorskip("cvxopt")
    rng = np.random.default_rng(8)
    x, o = team(rng, 10, 3, 2)
    shape, data = recorded_data(monkeypatch, config(), x, o, steps=1)[0]
    a = sdp_fast.SdpStep(shape).solve(data, "auto", {})
    b = sdp_fast.SdpStep(shape, method="cvxopt").solve(data, "auto", {})
    assert a.status == b.status == "optimal" and a.t == pytest.approx(b.t, rel=1e-6)


def test_a_time_limit_stops_the_interior_point(monkeypatch):
    """The realtime budget (solver option time_limit, s) ends our interior point as it ends
    Clarabel: no step, status time_limit, no Clarabel solve after it."""
    rng = np.random.default_rng(10)
    x, o = team(rng, 12, 2, 2)
    shape, data = recorded_data(monkeypatch, config(), x, o, steps=1)[0]
    step = sdp_fast.SdpStep(shape)
    out = step.solve(data, "auto", {"time_limit": 1e-9})
    assert out.status == "time_limit" and out.dx is None and step.fallbacks == 0
    assert step.solve(data, "auto", {"time_limit": 60.0}).status == "optimal"


@pytest.mark.parametrize("d,method", [(2, "sum_smallest"), (3, "sum_smallest"), (2, "combinations")])
def test_the_planner_with_collision_and_k_coverage(monkeypatch, d, method):
    """Through the planner: network LMI + collision + k = 2
    coverage with solver auto give Clarabel's status and linearised objective, and keep every
    promise, without a single Clarabel fallback."""
    from coordinator.config import CollisionConfig, CoverageConfig

    monkeypatch.setattr(sdp_fast, "MIN_AGENTS", 1)
    rng = np.random.default_rng(40 + d)
    extra = dict(coverage=CoverageConfig(k=2, method=method), collision=CollisionConfig(d_min=0.03))
    n = 12 if method == "sum_smallest" else 6
    x, o = team(rng, n, 2, d)
    x[1] = x[0] + 0.01  # closer than d_min: separation is acquired first (soft rows)
    fast = Planner(PlannerConfig(dim=d, dt=0.1, speeds=0.2, sensing=SENSING, network=NetworkConfig(0.2, 2.0),
                                 solver=SolverConfig("auto"), **extra))
    ref = Planner(PlannerConfig(dim=d, dt=0.1, speeds=0.2, sensing=SENSING, network=NetworkConfig(0.2, 2.0),
                                solver=SolverConfig("CLARABEL", tuple(CLARABEL_TIGHT.items())), **extra))
    for _ in range(3):
        a, b = fast.step(x, o), ref.step(x, o)
        assert isinstance(backend(fast, n, 2), sdp_fast.SdpStep)
        assert a.report.status == b.report.status.replace("optimal_inaccurate", "optimal")
        if b.report.objective_linear is not None:
            assert a.report.objective_linear == pytest.approx(b.report.objective_linear, rel=1e-6, abs=1e-8)
        assert all(a.report.guarantees[k] for k in a.report.promised)
        x = b.waypoints
    assert backend(fast, n, 2).fallbacks == 0
