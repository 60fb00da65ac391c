"""The plain transcription of the paper, for benchmarks only: the problem is rebuilt from
scratch every step (no Parameters), the LMIs use the paper's basis form P^T L P >= t I
(eq. 5-7), and Clarabel solves it. It is what `swarm bench --baseline` times against.
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np
import scipy.linalg
import scipy.sparse

from coordinator import graph
from coordinator.config import PlannerConfig
from coordinator.weights import agent_weights, linearised, network_weights, target_weights


def _basis(size: int) -> np.ndarray:
    """An orthonormal basis P (size, size-1) of the complement of 1 (eq. 5)."""
    return scipy.linalg.null_space(np.ones((1, size)))


def _difference_basis(size: int) -> scipy.sparse.csc_matrix:
    """The sparse basis D (size, size-1) of the complement of 1 with columns e_k - e_(k+1)."""
    k = np.arange(size - 1)
    return scipy.sparse.csc_matrix((np.r_[np.ones(size - 1), -np.ones(size - 1)], (np.r_[k, k + 1], np.r_[k, k])),
                                   shape=(size, size - 1))


def _lmi(lap: cp.Expression, size: int, bound, form: str = "P") -> cp.Constraint:
    """lambda2(lap) >= bound in one of three forms:
    - "P" (the paper's, eq. 5): P^T L P >= bound I with an orthonormal (dense) basis P;
    - "sparse": D^T L D >= bound D^T D with the difference basis D (any basis B of the complement
      of 1 gives lambda2 >= bound as B^T (L - bound I) B >= 0; D's entries of D^T L D involve
      four entries of L each where P's involve all of them);
    - "shift" (DESIGN section 4): L + 2 11^T - bound I >= 0 (beta = 2 size as in
      formulation.base.shift_lmi)."""
    if form == "shift":
        sym = 0.5 * (lap + lap.T)
        return sym + 2.0 * np.ones((size, size)) - bound * np.eye(size) >> 0
    if form == "sparse":
        d = _difference_basis(size)
        inner = d.T @ lap @ d
        return 0.5 * (inner + inner.T) - bound * (d.T @ d).toarray() >> 0
    p = _basis(size)
    inner = p.T @ lap @ p
    return 0.5 * (inner + inner.T) - bound * np.eye(size - 1) >> 0


def baseline_step(config: PlannerConfig, x: np.ndarray, o: np.ndarray, solver: str = "CLARABEL",
                  form: str = "P") -> tuple[np.ndarray, float]:
    """One step of eq. 14 (SDP, LMIs in `form`) or eq. 20 (SOCP; form "loop": one constraint
    per agent and per target, as eq. 20 is written), built anew; returns (dx, ms). A solve the
    solver gives up on (SolverError: the plain program can be infeasible where the planner
    switches a bound off) returns dx = 0 and the time it took."""
    start = time.perf_counter()
    n, d = x.shape
    m = o.shape[0]
    dx = cp.Variable((n, d))
    t = cp.Variable()
    rho = np.asarray(config.speeds_for(n)) * config.dt
    at = target_weights(x, o, config.sensing)
    cons = [cp.norm(dx, 2, axis=1) <= rho]
    if config.formulation == "socp" and form == "loop":
        return _socp_loop(x, at, rho, solver, start)
    if config.formulation == "socp":  # sum_i (f_ij + g_ij . dx_i) per target, as (m,) expressions
        cons.append(t <= (at.f.sum(axis=0) + sum(at.g[..., k].T @ dx[:, k] for k in range(d))) / n)
    else:
        w_at = at.f + sum(cp.multiply(at.g[..., k], cp.reshape(dx[:, k], (n, 1), order="F") @ np.ones((1, m)))
                          for k in range(d))
        aa = agent_weights(x, config.sensing).f
        top = cp.diag(cp.sum(w_at, axis=1) + aa.sum(axis=1)) - aa
        lap = cp.bmat([[top, -w_at], [-w_at.T, cp.diag(cp.sum(w_at, axis=0))]])
        cons.append(_lmi(lap, n + m, t, form))
        if config.network is not None:
            net = network_weights(x, config.network)
            w = net.f
            for k in range(d):
                col = cp.reshape(dx[:, k], (n, 1), order="F") @ np.ones((1, n))
                w = w + cp.multiply(net.g[..., k], col - col.T)
            cons.append(_lmi(cp.diag(cp.sum(w, axis=1)) - w, n, config.margin, form))
    try:
        cp.Problem(cp.Maximize(t), cons).solve(solver=solver)
    except cp.error.SolverError:  # e.g. a network bound no step can reach: timed all the same
        pass
    value = np.zeros((n, d)) if dx.value is None else dx.value
    return value, 1e3 * (time.perf_counter() - start)


def step_quality(config: PlannerConfig, x: np.ndarray, o: np.ndarray, dx: np.ndarray) -> tuple[float, float, float | None]:
    """What an SDP step dx (n, d) at (x, o) is worth under the program's own linearised model:
    (t = lambda2 of the linearised visibility Laplacian, the objective; the largest speed excess
    max_i |dx_i| - rho_i; the network slack lambda2 of the linearised network Laplacian - margin,
    None without the network). A negative excess or slack is a constraint the step keeps."""
    at, aa = target_weights(x, o, config.sensing), agent_weights(x, config.sensing)
    t = graph.lambda2(graph.visibility_laplacian(linearised(at, dx), linearised(aa, dx, dx)))
    rho = np.asarray(config.speeds_for(x.shape[0])) * config.dt
    excess = float((np.linalg.norm(dx, axis=1) - rho).max())
    slack = None
    if config.network is not None:
        net = network_weights(x, config.network)
        slack = graph.lambda2(graph.laplacian(linearised(net, dx, dx))) - config.margin
    return t, excess, slack


def _socp_loop(x: np.ndarray, at, rho: np.ndarray, solver: str, start: float) -> tuple[np.ndarray, float]:
    """Eq. 20 transcribed constraint by constraint (the issue's "built one by one" baseline)."""
    n, m = at.f.shape
    dx = [cp.Variable(x.shape[1]) for _ in range(n)]
    t = cp.Variable()
    cons = [cp.norm(dx[i], 2) <= rho[i] for i in range(n)]
    for j in range(m):
        cons.append(t <= sum(at.f[i, j] + at.g[i, j] @ dx[i] for i in range(n)) / n)
    cp.Problem(cp.Maximize(t), cons).solve(solver=solver)
    value = np.array([np.zeros(x.shape[1]) if v.value is None else v.value for v in dx])
    return value, 1e3 * (time.perf_counter() - start)
