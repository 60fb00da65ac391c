"""The SDP step (eq. 14, shift form) with a structured interior point of our own
(sdp_ipm.py: NT scaling, Mehrotra, the Schur complement in the p = d n + 1 variables), numpy and
scipy only; method "cvxopt" runs CVXOPT's cone-LP driver with the same Schur complement as
its KKT solver instead (the previous path, kept for comparison; needs cvxopt).

Program (what StepProblem builds for the SDP without k-coverage, collision or agent-agent
potential, objective max_lambda2_visibility; rows switched off by their OFF bound are left out,
so are caps on pairs that are not capped):

    maximise t  s.t.  ||dx_i|| <= rho_i
                      L_V(f_at + g_at dx) + 2 11^T - b I >= 0     (b = t, or b_cov with the tails LMI)
                      L_V(f_obj + g_obj dx) + 2 11^T - t I >= 0   (objective_tails)
                      L_N(f_N + g_N (dx_i - dx_j)) + 2 11^T - b_net I >= 0
                      t >= b_cov (no tails LMI), link and band caps, seen rows

Every LMI basis matrix is a weighted Laplacian of the edges at one agent: F_(a,k) = sum_e
g_e,k beta_e beta_e^T. With the scaling W (P = rti rti^T per LMI) the Schur complement
H_ij = tr(F_i P F_j P) is then built from sums of squared quadratic forms beta^T P beta' —
O(n^2 m^2 d) for L_V, a dozen n x n products per pair of coordinates for L_N — instead of
forming W^-T G (p N^3). Agents with speed 0 keep dx = 0 (their columns leave the program);
whatever the interior point does not solve to optimality (no interior, infeasible, iteration
limit, a singular system) goes to Clarabel through the cvxpy StepProblem with the same values.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np

from coordinator.formulation import sdp_ipm
from coordinator.formulation.base import OFF, SolveOutcome
from coordinator.formulation.sdp_blocks import Blocks, blocks_from_values, fix_agents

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


def eligible(formulation: str, objective: str, kcoverage: bool, collision: bool, agent_agent) -> bool:
    return (formulation == "sdp" and objective == "max_lambda2_visibility" and not kcoverage
            and not collision and not isinstance(agent_agent, str))


class SdpStep:
    """The SDP step of one team shape (interface of StepProblem); agents with a step bound of 0
    are held (sdp_blocks.fix_agents); Clarabel through the cvxpy StepProblem when the interior
    point does not finish (status other than optimal). `iterations` and `fallbacks` count."""

    def __init__(self, shape, options: dict | None = None, method: str = "ipm") -> None:
        self.shape = shape
        self.method = method
        self.ipm_options = {"feastol": 1e-8, "abstol": 1e-8, "reltol": 1e-8, "maxiters": 60}
        self.iterations = 0
        self.options = {"show_progress": False, "abstol": 1e-8, "reltol": 1e-8, "feastol": 1e-8,
                        "maxiters": 60, **(options or {})}
        self._fallback = None
        self.fallbacks = 0

    def solve(self, values: dict, solver: str, options: dict) -> SolveOutcome:
        start = time.perf_counter()
        rho = np.asarray(values["rho"], dtype=float)
        blocks = blocks_from_values(self.shape, values)
        fixed = rho <= 1e-12  # dx_i = 0 is the whole cone (no interior): solve without dx_i
        if np.any(fixed):
            blocks = fix_agents(blocks, fixed)
            if blocks is None:
                return self._clarabel(values, options)
        try:
            if self.method == "cvxopt":
                x, status = _conelp(blocks, self.options)
            else:
                limit = options.get("time_limit")  # the realtime budget (s), as Clarabel's
                deadline = None if limit is None else start + float(limit)
                with blas_threads(BLAS_THREADS):
                    x, status, self.iterations = sdp_ipm.solve(blocks, **self.ipm_options, deadline=deadline)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            x, status = None, "error"
        ms = 1e3 * (time.perf_counter() - start)
        if status == "time_limit":  # no time left for Clarabel either
            return SolveOutcome(status, None, None, ms, ms)
        if x is None or status != "optimal" or not np.all(np.isfinite(x)):
            return self._clarabel(values, options)
        n, d = self.shape.n, self.shape.d
        dx = x[: n * d].reshape(n, d)
        norm = np.linalg.norm(dx, axis=1)
        dx = dx * np.minimum(1.0, rho / np.maximum(norm, 1e-300))[:, None]
        return SolveOutcome("optimal", dx, float(x[n * d]), ms, ms)

    def _clarabel(self, values, options) -> SolveOutcome:
        self.fallbacks += 1
        if self._fallback is None:
            from coordinator.formulation.problem import StepProblem

            self._fallback = StepProblem(self.shape)
        return self._fallback.solve_values(values, "CLARABEL", options)


def _conelp(blocks: Blocks, options: dict):
    from cvxopt import matrix, solvers

    c = np.zeros(blocks.p)
    c[-1] = -1.0
    h, dims = blocks.h(), blocks.dims()

    def G(u, v, alpha=1.0, beta=0.0, trans="N"):
        uu = np.array(u, dtype=float).reshape(-1)
        out = blocks.apply(uu) if trans == "N" else blocks.apply_t(uu)
        v[:] = matrix(alpha * out + beta * np.array(v, dtype=float).reshape(-1))

    def kkt(W):
        return blocks.kkt(W)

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


__all__ = ["SdpStep", "available", "eligible", "OFF"]
