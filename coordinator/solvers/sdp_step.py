"""The SDP step (eq. 14, shift form) with a structured interior point of our own
(sdp_ipm.py: NT scaling, Mehrotra, the Schur complement in the p = d n + 1 core variables with
the extras eliminated, sdp_kkt.py), numpy and scipy only; method "cvxopt" runs CVXOPT's
cone-LP driver with the same Newton system as its KKT solver instead (kept for comparison;
needs cvxopt).

The program is StepProblem's for the SDP (sdp_rows.py builds it from data.StepData): the
visibility LMI(s) or k-coverage (sum_smallest), the network LMI, link and band cones, seen
rows, hard and soft collision rows; every objective: max_lambda2_visibility and
max_min_coverage ("maximise t", acquiring or not), min_motion (epigraph cones s_a >= ||dx_a||)
and min_trace_covariance (the SOCP's linearised trace as a quadratic cost; the SDP's trace
LMIs as small dense PSD blocks, sdp_blocks.DenseLmi). Every Laplacian LMI basis matrix is a
weighted Laplacian of the edges at one agent, so the Schur complement H_ij = tr(F_i P F_j P)
is built from sums of squared quadratic forms beta^T P beta' (sdp_lmi.py) instead of forming
W^-T G (p N^3). Agents with speed 0 keep dx = 0 (their columns leave the program); whatever
the interior point does not solve to optimality (no interior, infeasible, iteration limit, a
singular system), and the shapes it does not build (k-coverage by combinations past
sdp_rows.MAX_STAR, the agent-agent potential), go to Clarabel through the cvxpy StepProblem
where that fits (coordinator.size), else fail (the planner shortens the step, then holds).
"""

from __future__ import annotations

import contextlib
import time

import numpy as np

from coordinator.solvers import sdp_ipm
from coordinator.solvers.data import StepData
from coordinator.solvers.outcome import OFF, SolveOutcome
from coordinator.solvers.sdp_blocks import Blocks, fix_agents
from coordinator.solvers.sdp_kkt import Kkt, RowSplit
from coordinator.solvers.sdp_rows import HELD, blocks_from_data, supported

# Below this many agents Clarabel is faster (docs/performance.md, "SDP (eq. 14)").
MIN_AGENTS = 12
# BLAS threads while our interior point runs (threadpoolctl, when installed; None: leave them).
# Its matrices are at most a few hundred wide: on this 2-core machine OpenBLAS's default two
# threads made the 50-agent step 4x slower (605 vs 140 ms), the 150-agent step 3x.
BLAS_THREADS: int | None = 1
_controller = None


def available() -> bool:
    """The structured SDP path needs numpy and scipy only."""
    return True


def cvxopt_available() -> bool:
    try:
        import cvxopt  # noqa: F401
    except ImportError:
        return False
    return True


def blas_threads(limit: int | None):
    """Context limiting the BLAS libraries (numpy's and scipy's) to `limit` threads; a no-op
    without threadpoolctl or for limit None."""
    global _controller
    if limit is None:
        return contextlib.nullcontext()
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _controller = False
        else:
            import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS is loaded by then)

            _controller = ThreadpoolController()
    return _controller.limit(limits=limit, user_api="blas") if _controller else contextlib.nullcontext()


def eligible(shape) -> bool:
    """Whether the interior point solves the programs of this ProblemShape (sdp_rows.supported:
    the SDP, or the SOCP with the network LMI, any objective, any of the network LMI, pair
    cones, collision rows and k-coverage; the visibility LMI with a constant agent-agent
    weight)."""
    return supported(shape)


class SdpStep:
    """The SDP step of one team shape (interface of StepProblem); agents with a step bound of 0
    are held (sdp_blocks.fix_agents); Clarabel through the cvxpy StepProblem when the interior
    point does not finish (a status other than optimal and optimal_inaccurate, sdp_ipm.NEAR) or
    the shape is not one it builds, unless `fallback` is False (the reference would not fit: a
    failed solve instead). `iterations` and `fallbacks` count."""

    def __init__(self, shape, options: dict | None = None, method: str = "ipm", fallback: bool = True) -> None:
        self.shape = shape
        self.method = method
        self.fallback = fallback  # False: the cvxpy reference would not fit (coordinator.size): no fallback
        self.ipm_options = {"feastol": 1e-8, "abstol": 1e-8, "reltol": 1e-8, "maxiters": 60}
        self.iterations = 0
        self.options = {"show_progress": False, "abstol": 1e-8, "reltol": 1e-8, "feastol": 1e-8,
                        "maxiters": 60, **(options or {})}
        self._fallback = None
        self.fallbacks = 0

    def solve(self, data: StepData, solver: str, options: dict) -> SolveOutcome:
        """The step for `data`."""
        start = time.perf_counter()
        if not supported(self.shape):
            return self._clarabel(data, options)
        rho = np.asarray(data.rho, dtype=float)
        blocks = blocks_from_data(self.shape, data)
        fixed = rho <= HELD  # dx_i = 0 is the whole cone (no interior): solve without dx_i
        if np.any(fixed):
            blocks = fix_agents(blocks, fixed)
            if blocks is None:
                return self._clarabel(data, options)
        x, status = self._run(blocks, start, options.get("time_limit"))
        ms = 1e3 * (time.perf_counter() - start)
        if status in ("time_limit", "stopped"):  # no time left for Clarabel either
            return SolveOutcome(status, None, None, ms, ms)
        if x is None or status not in ("optimal", "optimal_inaccurate") or not np.all(np.isfinite(x)):
            return self._clarabel(data, options)
        n, d = self.shape.n, self.shape.d
        dx = x[: n * d].reshape(n, d)
        norm = np.linalg.norm(dx, axis=1)
        dx = dx * np.minimum(1.0, rho / np.maximum(norm, 1e-300))[:, None]
        return SolveOutcome(status, dx, float(x[n * d]), ms, ms)

    def _run(self, blocks: Blocks, start: float, limit):
        """(x, status) of the interior point (limit: the realtime budget in s, as Clarabel's)."""
        try:
            if self.method == "cvxopt":
                return _conelp(blocks, self.options)
            deadline = None if limit is None else start + float(limit)
            with blas_threads(BLAS_THREADS):
                x, status, self.iterations = sdp_ipm.solve(blocks, **self.ipm_options, deadline=deadline)
            return x, status
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            return None, "error"

    def _clarabel(self, data: StepData, options) -> SolveOutcome:
        """Clarabel through the cvxpy StepProblem of the same shape (built on first use), where it
        fits; else a failed solve (the planner retries on a shorter step, then holds)."""
        self.fallbacks += 1
        if not self.fallback:
            return SolveOutcome("solver_error: the interior point did not finish and the cvxpy reference "
                                "is too large for this team", None, None, 0.0, None)
        if self._fallback is None:
            from coordinator.formulation.problem import StepProblem

            self._fallback = StepProblem(self.shape)
        return self._fallback.solve(data, "CLARABEL", options)


def _conelp(blocks: Blocks, options: dict):
    from cvxopt import matrix, solvers

    c, h, dims = blocks.c, blocks.h(), blocks.dims()
    split = RowSplit(blocks.lin, blocks.p + blocks.n_dense)

    def G(u, v, alpha=1.0, beta=0.0, trans="N"):
        uu = np.array(u, dtype=float).reshape(-1)
        out = blocks.apply(uu) if trans == "N" else blocks.apply_t(uu)
        v[:] = matrix(alpha * out + beta * np.array(v, dtype=float).reshape(-1))

    def kkt(W):
        return _cvxopt_kkt(blocks, split, W)

    old = dict(solvers.options)
    try:
        solvers.options.clear()
        solvers.options.update(options)
        sol = solvers.conelp(matrix(c), G, matrix(h), dims, kktsolver=kkt)
    finally:
        solvers.options.clear()
        solvers.options.update(old)
    x = None if sol["x"] is None else np.array(sol["x"]).reshape(-1)
    return x, sol["status"]


def _cvxopt_kkt(blocks: Blocks, split: RowSplit, W):
    """CVXOPT's kktsolver: factor H = G^T W^-1 W^-T G from its scaling W, return solve(x, y, z)."""
    from cvxopt import matrix, misc

    d = blocks.d
    v = np.array([np.array(vk).reshape(-1) for vk in W["v"]]) if W["v"] else np.zeros((0, d + 1))
    beta = np.array(W["beta"], dtype=float)
    jv = v.copy()
    jv[:, 1:] *= -1.0
    J = np.diag(np.r_[1.0, -np.ones(d)])
    winv = (2.0 * jv[:, :, None] * jv[:, None, :] - J) / beta[:, None, None]
    P = [np.array(r) @ np.array(r).T for r in W["rti"]]
    K = Kkt(blocks, split, np.array(W["di"]).reshape(-1) ** 2, np.einsum("kab,kbc->kac", winv, winv), P)

    def solve(x, y, z):
        misc.scale(z, W, trans="T", inverse="I")  # z := W^-T bz
        w = matrix(z)
        misc.scale(w, W, inverse="I")  # w := W^-1 W^-T bz
        ux = K.solve(np.array(x).reshape(-1) + blocks.apply_t(np.array(w).reshape(-1)))
        gu = matrix(blocks.apply(ux))
        misc.scale(gu, W, trans="T", inverse="I")
        z[:] = gu - z
        x[:] = matrix(ux)

    return solve


__all__ = ["SdpStep", "available", "eligible", "OFF"]
