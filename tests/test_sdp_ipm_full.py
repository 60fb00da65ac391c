"""The SDP fast path with every constraint a real team needs, on StepData
(coordinator/solvers/sdp_rows.blocks_from_data): the network LMI, collision rows (hard, soft
with slacks), k-coverage (sum_smallest, combinations), pair cones, band caps
and seen rows, against a cvxpy + Clarabel program written from StepData alone (t within 1e-6
relative, every constraint kept to 1e-6); the near-optimal exit; imports without cvxpy.
Planner-like instances from coordinator/solvers/sdp_instances.py. No timing assertions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from coordinator.solvers import sdp_ipm
from coordinator.solvers import sdp_step as sdp_fast
from coordinator.solvers.sdp_rows import HELD, blocks_from_data

CLARABEL_TIGHT = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}

LAMBDA2_T = ("max_lambda2_visibility", "min_motion")  # the objectives whose t stands for lambda2(L_V) (SDP)
COMBOS = [(net, col, cov) for net in (False, True) for col in ("off", "hard", "soft")
          for cov in ("off", "sum_smallest", "combinations")]


def _vis_lmis(shape, data) -> list:
    """(weights, bound) of each visibility LMI of the step; bound None: t (ahead of cvxpy)."""
    if shape.coverage_ks is not None or shape.formulation == "socp":
        return []
    at_bound = [(data.at, data.b_cov)] if data.coverage_on else []
    if shape.objective_tails:
        return at_bound + [(data.obj, None)]
    return [(data.at, None)] if shape.objective in LAMBDA2_T else at_bound


def _t_below(shape) -> bool:
    """t >= b_cov is a constraint of its own (else b_cov bounds the band weights' LMI)."""
    return (shape.coverage_ks is not None or shape.formulation == "socp"
            or (shape.objective in LAMBDA2_T and not shape.objective_tails))


def _binodal_t(shape) -> bool:
    """t <= the bi-nodal weights mean_i w_ij (the SOCP, or max_min_coverage)."""
    return shape.coverage_ks is None and (shape.formulation == "socp" or shape.objective == "max_min_coverage")


def _coverage_reference(shape, data, dx, t) -> list:
    """The coverage constraints of the step in cvxpy (visibility LMIs or k-coverage, t >= b_cov)."""
    import cvxpy as cp

    from coordinator.formulation.base import shift_lmi
    from coordinator.formulation.kcoverage import star_laplacian_expr
    from coordinator.graph import combination_matrix

    n, m = data.n, data.m

    def lin(lw):
        return cp.vstack([lw.f[:, j] + cp.sum(cp.multiply(lw.g[:, j, :], dx), axis=1) for j in range(m)]).T

    cons = [t >= data.b_cov] if data.coverage_on and _t_below(shape) else []
    for weights, bound in _vis_lmis(shape, data):
        w_at = lin(weights)
        lap = cp.bmat([[cp.diag(cp.sum(w_at, axis=1) + (n - 1.0)) - (np.ones((n, n)) - np.eye(n)), -w_at],
                       [-w_at.T, cp.diag(cp.sum(w_at, axis=0))]])
        cons.append(shift_lmi(lap, n + m, t if bound is None else bound))
    w = lin(data.at)
    if _binodal_t(shape):
        cons.append(t <= cp.sum(w, axis=0) / n)
    for j, k in enumerate(shape.coverage_ks or ()):
        if shape.coverage_method == "sum_smallest":
            cons.append(t <= cp.sum_smallest(w[:, j], n - k + 1) / (n - k + 1))
        else:
            mat = combination_matrix(n, k)
            cons.append(shift_lmi(star_laplacian_expr(mat @ w[:, j]), mat.shape[0] + 1, t))
    for j in data.seen_rows():
        cons.append(cp.sum(data.seen.f[:, j] + cp.sum(cp.multiply(data.seen.g[:, j, :], dx), axis=1)) >= data.b_seen[j])
    return cons


def _pair_reference(data, dx) -> list:
    """The network LMI, link and band cones in cvxpy."""
    import cvxpy as cp

    from coordinator.formulation.base import shift_lmi

    n, d, cons = data.n, data.d, []
    if data.network is not None and data.network.bound > 0.5 * sdp_fast.OFF:
        nw = data.network.weights
        W = nw.f + sum(cp.multiply(nw.g[:, :, k], cp.reshape(dx[:, k], (n, 1), order="F") @ np.ones((1, n))
                                   - np.ones((n, 1)) @ cp.reshape(dx[:, k], (1, n), order="F")) for k in range(d))
        cons.append(shift_lmi(cp.diag(cp.sum(W, axis=1)) - W, n, data.network.bound))
    if data.links is not None:
        L = data.links
        cons.append(cp.norm(L.p + dx[L.i] - dx[L.j], 2, axis=1) <= L.cap)
    if data.band is not None:
        b = data.band
        cons += [cp.norm(b.p + dx[b.agent], 2, axis=1) <= b.cap, cp.sum(cp.multiply(b.u, dx[b.agent]), axis=1) >= b.low]
    return cons


def solve_reference(shape, data, cost_of):
    """The step's program in cvxpy, written from StepData alone, with the cost cost_of(dx, t) ->
    (expression, its own constraints) plus the soft collision rows' penalty, solved with
    Clarabel, tight: (the problem, dx, t)."""
    import cvxpy as cp

    dx, t = cp.Variable((data.n, data.d)), cp.Variable()
    cost, own = cost_of(dx, t)
    cons = (list(own) + [cp.norm(dx, 2, axis=1) <= data.rho] + _coverage_reference(shape, data, dx, t)
            + _pair_reference(data, dx))
    c = data.collision
    if c is not None and c.size:
        rel = cp.sum(cp.multiply(c.u, dx[c.i] - dx[c.j]), axis=1)
        cons.append(rel >= c.rhs)
        if data.pushing:
            s = cp.Variable(c.size, nonneg=True)
            cons.append(rel + s >= c.push)
            cost = cost + c.w_sep * cp.sum(s)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver="CLARABEL", **CLARABEL_TIGHT)
    assert prob.status == "optimal", prob.status
    return prob, dx, t


def reference(shape, data):
    """The same program in cvxpy (maximise t); (t, dx) with Clarabel, tight."""
    _, dx, t = solve_reference(shape, data, lambda dx, t: (-t, []))
    return float(t.value), dx.value


def violation(shape, data, dx: np.ndarray, t: float) -> float:
    """The largest violation of any constraint of the step (numpy, exact for the linearised model)."""
    from coordinator import graph

    n, m = data.n, data.m
    w = data.at.f + np.einsum("ajk,ak->aj", data.at.g, dx)
    out = [np.max(np.linalg.norm(dx, axis=1) - data.rho)]
    shift = lambda lap, b: -np.linalg.eigvalsh(lap + 2.0 - b * np.eye(lap.shape[0]))[0]  # noqa: E731
    for weights, bound in _vis_lmis(shape, data):
        wv = weights.f + np.einsum("ajk,ak->aj", weights.g, dx)
        W = np.block([[np.ones((n, n)) - np.eye(n), wv], [wv.T, np.zeros((m, m))]])
        out.append(shift(graph.laplacian(W), t if bound is None else bound))
    if _binodal_t(shape):
        out.append(np.max(t - w.mean(axis=0)))
    for j, k in enumerate(shape.coverage_ks or ()):
        if shape.coverage_method == "sum_smallest":
            out.append(t - np.sort(w[:, j])[: n - k + 1].mean())
        else:
            out.append(t - graph.star_lambda2(graph.combination_matrix(n, k) @ w[:, j]))
    if data.coverage_on and _t_below(shape):
        out.append(data.b_cov - t)
    if data.network is not None and data.network.bound > 0.5 * sdp_fast.OFF:
        nw = data.network.weights
        W = nw.f + np.einsum("abk,ak->ab", nw.g, dx) - np.einsum("abk,bk->ab", nw.g, dx)
        out.append(shift(graph.laplacian(W), data.network.bound))
    if data.links is not None:
        L = data.links
        out.append(np.max(np.linalg.norm(L.p + dx[L.i] - dx[L.j], axis=1) - L.cap, initial=-1.0))
    if data.band is not None:
        b = data.band
        out += [np.max(np.linalg.norm(b.p + dx[b.agent], axis=1) - b.cap),
                np.max(b.low - np.sum(b.u * dx[b.agent], axis=1))]
    for j in data.seen_rows():
        out.append(data.b_seen[j] - np.sum(data.seen.f[:, j] + np.sum(data.seen.g[:, j, :] * dx, axis=1)))
    c = data.collision
    if c is not None and c.size:
        out.append(np.max(c.rhs - np.sum(c.u * (dx[c.i] - dx[c.j]), axis=1)))
    return float(max(out))


def combo_step(rng, net: bool, col: str, cov: str, links: bool, d: int, **spec):
    """A random planner-like step (sdp_instances) of the combination; n from 5 to 30 (8 with
    k-coverage by combinations), some agents closer than d_min for the soft rows."""
    from coordinator.bench import instance
    from coordinator.solvers.sdp_instances import Spec, shape_of, step_data

    n = int(rng.integers(5, 9 if cov == "combinations" else 31))
    m = int(rng.integers(1, max(2, min(4, n // 2))))
    x, o = instance(n, m, d, int(rng.integers(1 << 30)))
    x[1] = x[0] + 0.004 * rng.normal(size=d)  # a pair closer than d_min
    spec = Spec(**{"network": (0.2, 0.6) if net else None, "d_min": None if col == "off" else 0.03,
                   "push": col == "soft", "k": None if cov == "off" else 2, "method": cov, "links": links,
                   "band": 3 if links else 0, "acquire": bool(rng.random() < 0.3), **spec})
    rho = rng.uniform(0.01, 0.03, n)
    return shape_of(n, m, d, spec), step_data(x, o, rho, spec, rng)


@pytest.mark.parametrize("net,col,cov", COMBOS)
def test_every_constraint_agrees_with_a_cvxpy_reference(net, col, cov):
    """{network LMI} x {collision off / hard / hard + soft} x {k-coverage off / sum_smallest k = 2
    / combinations k = 2 (n <= 8)} x {pair cones off / on}, R^2 and R^3, two
    seeds: t equals the cvxpy + Clarabel reference's to 1e-6 relative, dx keeps every constraint
    to 1e-6."""
    for seed, d, links in itertools.product((0, 1), (2, 3), (False, True)):
        rng = np.random.default_rng([seed, COMBOS.index((net, col, cov)), d, links])
        shape, data = combo_step(rng, net, col, cov, links, d)
        step = sdp_fast.SdpStep(shape)
        out = step.solve(data, "auto", CLARABEL_TIGHT)
        assert step.fallbacks == 0, (seed, d, links, out.status)
        assert out.status in ("optimal", "optimal_inaccurate"), out.status
        t_ref, _ = reference(shape, data)
        assert abs(out.t - t_ref) <= 1e-6 * max(1.0, abs(t_ref)), (seed, d, links, data.n, out.t, t_ref)
        assert violation(shape, data, out.dx, out.t) <= 1e-6, (seed, d, links, data.n)


def test_the_fast_path_imports_without_cvxpy():
    """coordinator.solvers' SDP modules import numpy and scipy only (cvxpy for the fallback, lazily)."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['cvxpy'] = None\n"
            "from coordinator.solvers import sdp_step, sdp_rows, sdp_ipm, sdp_kkt, socp_step, fast_step, socp_fast, data, outcome, conic, pairs\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_an_iteration_stopped_near_the_optimum_is_optimal_inaccurate():
    """The iteration limit one short of the optimum: the last iterate that met sdp_ipm.NEAR is
    returned as optimal_inaccurate (t within 1e-6), not handed to Clarabel; far from the
    optimum (3 iterations) the limit stays a failure."""
    shape, data = combo_step(np.random.default_rng(3), True, "soft", "sum_smallest", True, 2)
    B = blocks_from_data(shape, data)
    x, status, its = sdp_ipm.solve(B)
    assert status == "optimal"
    x2, status2, its2 = sdp_ipm.solve(B, maxiters=its - 1)
    assert status2 == "optimal_inaccurate" and its2 <= its - 1
    assert abs(x2[B.p - 1] - x[B.p - 1]) <= 1e-6 * max(1.0, abs(x[B.p - 1]))
    assert sdp_ipm.solve(B, maxiters=3)[1] == "maxiters"


@pytest.mark.parametrize("objective,tails", [("max_min_coverage", False), ("max_lambda2_visibility", True)])
def test_the_other_visibility_programs_agree(objective, tails):
    """max_min_coverage (L_V >= b_cov, t <= the bi-nodal weights) and the objective's own
    tails LMI (L_V(band) >= b_cov, L_V(obj) >= t), with the network and collision rows; b_cov
    near the value now, so that its LMI binds."""
    from dataclasses import replace

    from coordinator.solvers.data import Linear

    for seed, d in itertools.product((0, 1), (2, 3)):
        rng = np.random.default_rng([seed, d, tails])
        shape, data = combo_step(rng, True, "hard", "off", True, d, objective=objective, tails=0.3 if tails else 0.0,
                                 share=0.999, acquire=False)
        if tails:  # an objective that pulls against the band weights: their LMI (b_cov) binds
            data = replace(data, obj=Linear(data.obj.f, -data.obj.g))
        lmis = blocks_from_data(shape, data).lmis
        assert [(b.kind, b.has_t) for b in lmis if b.kind == "vis"] == [("vis", False)] + [("vis", True)] * tails
        out = sdp_fast.SdpStep(shape).solve(data, "auto", {})
        t_ref, _ = reference(shape, data)
        assert abs(out.t - t_ref) <= 1e-6 * max(1.0, abs(t_ref)), (seed, d, out.t, t_ref)
        assert violation(shape, data, out.dx, out.t) <= 1e-6


def motion_reference(shape, data) -> float:
    """min_motion's program in cvxpy (sum_a ||dx_a|| plus the soft rows' penalty, t free above
    b_cov), written from StepData alone: its optimal cost with Clarabel, tight."""
    import cvxpy as cp

    return float(solve_reference(shape, data, lambda dx, t: (cp.sum(cp.norm(dx, 2, axis=1)), []))[0].value)


def soft_penalty(data, dx: np.ndarray) -> float:
    """The soft collision rows' penalty at dx: w_sep sum_p max(0, push_p - u_p . (dx_i - dx_j))."""
    if not data.pushing:
        return 0.0
    c = data.collision
    soft = c.push > 0.5 * sdp_fast.OFF
    rel = np.sum(c.u * (dx[c.i] - dx[c.j]), axis=1)
    return c.w_sep * float(np.sum(np.maximum(0.0, c.push[soft] - rel[soft])))


def motion_cost(data, dx: np.ndarray) -> float:
    """min_motion's cost at dx: sum_a ||dx_a|| plus the soft rows' penalty."""
    return float(np.linalg.norm(dx, axis=1).sum()) + soft_penalty(data, dx)


@pytest.mark.parametrize("formulation", ["sdp", "socp"])
def test_min_motion_agrees_with_a_cvxpy_reference(formulation):
    """min_motion while tracking on the interior point (the motion epigraphs s_a >= ||dx_a||):
    the SDP's visibility LMI or the SOCP's bi-nodal rows with the network LMI, x collision (off
    / hard / hard + soft) x k-coverage (off / sum_smallest / combinations) x pair cones, R^2
    and R^3; b_cov a little above the value now (or the soft rows) makes the agents move. The
    cost equals the cvxpy + Clarabel reference's to 1e-6 relative, no fallback, every constraint
    kept to 1e-6; an agent of speed 0 (held) has no epigraph and does not move."""
    from dataclasses import replace

    moved = 0
    for net, col, cov in COMBOS:
        if formulation == "socp" and not net:
            continue  # the SOCP without an LMI is the sparse cone program's (socp_step)
        for seed, d in itertools.product((0, 1), (2, 3)):
            rng = np.random.default_rng([seed, COMBOS.index((net, col, cov)), d, 17])
            shape, data = combo_step(rng, net, col, cov, bool(seed), d, objective="min_motion", acquire=False,
                                     share=1.01)
            shape = replace(shape, formulation=formulation)
            if formulation == "socp" and cov == "off":  # b_cov on the bi-nodal weights, a little above them
                data = replace(data, b_cov=1.01 * float(data.at.f.mean(axis=0).min()))
            data = replace(data, rho=np.where(np.arange(data.n) == data.n - 1, HELD, data.rho))  # held: rho at HELD
            step = sdp_fast.SdpStep(shape)
            out = step.solve(data, "auto", CLARABEL_TIGHT)
            assert step.fallbacks == 0 and out.status in ("optimal", "optimal_inaccurate"), (net, col, cov, seed, d)
            ref = motion_reference(shape, data)
            got = motion_cost(data, out.dx)
            assert abs(got - ref) <= 1e-6 * max(1.0, ref), (net, col, cov, seed, d, got, ref)
            assert violation(shape, data, out.dx, out.t) <= 1e-6, (net, col, cov, seed, d)
            assert np.all(out.dx[-1] == 0.0)
            moved += ref > 1e-3
    assert moved >= 8, moved  # the programs make the agents move: the cost is not 0 = 0


def test_the_socp_trace_cost_with_the_network_lmi_agrees_with_a_cvxpy_reference():
    """min_trace_covariance on the SOCP with the network LMI (the linearised trace: grad . dx +
    1/2 sum_a dx_a^T curv_a dx_a, the interior point's quadratic cost) x collision x k-coverage
    x pair cones, R^2 and R^3, against the same program in cvxpy + Clarabel: the cost to 1e-6
    relative, no fallback, every constraint kept to 1e-6, a held agent unmoved."""
    import cvxpy as cp
    from dataclasses import replace

    from coordinator.solvers.data import TraceCost

    for (net, col, cov), seed, d in itertools.product([c for c in COMBOS if c[0]], (0, 1), (2, 3)):
        rng = np.random.default_rng([seed, COMBOS.index((net, col, cov)), d, 23])
        shape, data = combo_step(rng, net, col, cov, bool(seed), d, objective="min_trace_covariance", acquire=False)
        shape = replace(shape, formulation="socp")
        if cov == "off":
            data = replace(data, b_cov=0.5 * float(data.at.f.mean(axis=0).min()))
        a = rng.normal(size=(data.n, d, d))
        trace = TraceCost(grad=rng.normal(size=(data.n, d)), curv=np.einsum("akl,aml->akm", a, a) * 50.0)
        data = replace(data, trace=trace, rho=np.where(np.arange(data.n) == 0, 0.0, data.rho))
        step = sdp_fast.SdpStep(shape)
        out = step.solve(data, "auto", CLARABEL_TIGHT)
        assert step.fallbacks == 0 and out.status in ("optimal", "optimal_inaccurate"), (net, col, cov, seed, d)
        prob, _, _ = solve_reference(shape, data, lambda dx, t: (
            cp.sum(cp.multiply(trace.grad, dx)) + 0.5 * sum(cp.quad_form(dx[i], trace.curv[i]) for i in range(data.n)), []))
        got = (float(np.sum(trace.grad * out.dx)) + 0.5 * float(np.einsum("ak,akl,al->", out.dx, trace.curv, out.dx))
               + soft_penalty(data, out.dx))
        assert abs(got - prob.value) <= 1e-6 * max(1.0, abs(prob.value)), (net, col, cov, seed, d, got, prob.value)
        assert violation(shape, data, out.dx, out.t) <= 1e-6, (net, col, cov, seed, d)
        assert np.all(out.dx[0] == 0.0)


def random_trace_lmis(rng, data, d: int):
    """A TraceCost in the SDP's form (trace LMIs) on the step's observed pairs: j0 PD, dj
    symmetric, weights > 0."""
    from coordinator.solvers.data import TraceCost

    agent, target = np.nonzero(data.at.f > 0.0)
    a = rng.normal(size=(data.m, d, d))
    j0 = np.einsum("jkl,jml->jkm", a, a) + 0.5 * np.eye(d)
    dj = rng.normal(size=(agent.size, d, d, d))
    dj = 3.0 * (dj + dj.transpose(0, 1, 3, 2))
    return TraceCost(j0=j0, agent=agent, target=target, dj=dj, weight=rng.uniform(0.5, 2.0, data.m))


def trace_lmi_reference(trace, dx, d: int):
    """(cost, constraints) of the trace LMIs in cvxpy: sum_j weight_j tr(T_j), [[T_j, I], [I, J_j(dx)]] >= 0."""
    import cvxpy as cp

    cost, cons = 0.0, []
    for j in range(trace.j0.shape[0]):
        T = cp.Variable((d, d), symmetric=True)
        J = trace.j0[j] + sum(trace.dj[p, k] * dx[trace.agent[p], k]
                              for p in np.flatnonzero(trace.target == j) for k in range(d))
        M = cp.bmat([[T, np.eye(d)], [np.eye(d), J]])
        cons.append(0.5 * (M + M.T) >> 0)
        cost = cost + trace.weight[j] * cp.trace(T)
    return cost, cons


def trace_lmi_value(trace, dx: np.ndarray) -> float:
    """sum_j weight_j tr(J_j(dx)^-1): the trace LMIs' optimal cost at dx."""
    d = dx.shape[1]
    total = 0.0
    for j in range(trace.j0.shape[0]):
        J = trace.j0[j] + sum(trace.dj[p, k] * dx[trace.agent[p], k]
                              for p in np.flatnonzero(trace.target == j) for k in range(d))
        total += trace.weight[j] * float(np.trace(np.linalg.inv(J)))
    return total


@pytest.mark.parametrize("net,col,cov", [(False, "off", "off"), (True, "hard", "off"), (True, "soft", "sum_smallest"),
                                         (False, "hard", "combinations")])
def test_the_sdp_trace_lmis_agree_with_a_cvxpy_reference(net, col, cov):
    """min_trace_covariance on the SDP (the trace LMIs [[T_j, I], [I, J_j(dx)]], sdp_blocks.DenseLmi)
    with the visibility LMI or k-coverage, the network LMI, collision rows and pair cones, R^2
    and R^3, against the same program in cvxpy + Clarabel: the cost to 1e-6 relative, no
    fallback, every constraint kept to 1e-6, a held agent unmoved."""
    from dataclasses import replace

    for seed, d in itertools.product((0, 1), (2, 3)):
        rng = np.random.default_rng([seed, d, 29, COMBOS.index((net, col, cov))])
        shape, data = combo_step(rng, net, col, cov, bool(seed), d, objective="min_trace_covariance", acquire=False)
        trace = random_trace_lmis(rng, data, d)
        data = replace(data, trace=trace, rho=np.where(np.arange(data.n) == 0, 0.0, data.rho))
        step = sdp_fast.SdpStep(shape)
        out = step.solve(data, "auto", CLARABEL_TIGHT)
        assert step.fallbacks == 0 and out.status in ("optimal", "optimal_inaccurate"), (seed, d, out.status)
        prob, _, _ = solve_reference(shape, data, lambda dx, t: trace_lmi_reference(trace, dx, d))
        got = trace_lmi_value(trace, out.dx) + soft_penalty(data, out.dx)
        assert abs(got - prob.value) <= 1e-6 * max(1.0, abs(prob.value)), (seed, d, got, prob.value)
        assert trace_lmi_value(trace, out.dx) < trace_lmi_value(trace, np.zeros_like(out.dx)) - 1e-3  # it moved for it
        assert violation(shape, data, out.dx, out.t) <= 1e-6, (seed, d)
        assert np.all(out.dx[0] == 0.0)
