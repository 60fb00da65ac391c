"""The cvxpy references for the linearised SOCP of eq. 20 (what solve_socp_fast is tested
against): `SocpProblem` / `solve_socp_cvxpy`, a DPP problem compiled once per (n, m, d) and
re-solved (Clarabel by default), and `solve_socp_cvxpy_rebuild`, built anew per call.
"""

from __future__ import annotations

import functools

import numpy as np

from coordinator.solvers.socp_types import FastSocpResult, validate as _validate


def _cvxpy_problem(cp, F, Gd, rho, margin, enforce):
    """max s s.t. s <= F + sum_k Gd[k]^T dx[:, k], |dx_i| <= rho_i [, s >= margin]; F, Gd, rho
    (already divided by n) constants or cp.Parameters. Returns (problem, dx, s, linear part)."""
    n, d = rho.shape[0], len(Gd)
    dx, s = cp.Variable((n, d)), cp.Variable()
    lin = s <= F + sum(Gd[k].T @ dx[:, k] for k in range(d))
    cons = [lin, cp.norm(dx, 2, axis=1) <= rho] + ([s >= margin] if enforce else [])
    return cp.Problem(cp.Maximize(s), cons), dx, s, lin


def _cvxpy_result(built, solver, solver_opts):
    """Solve and wrap as a FastSocpResult (dx, s, lam NaN when infeasible)."""
    prob, dx, s, lin = built
    prob.solve(solver=solver, **solver_opts)
    if prob.status in ("optimal", "optimal_inaccurate"):
        return FastSocpResult(np.asarray(dx.value, dtype=float), float(s.value), "optimal",
                              int(prob.solver_stats.num_iters or 0), np.ravel(lin.dual_value))
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        return FastSocpResult(np.full(dx.shape, np.nan), np.nan, "infeasible", 0, np.nan)
    raise RuntimeError(f"cvxpy reported status {prob.status!r}")


class SocpProblem:
    """The SOCP as a cvxpy DPP problem for fixed (n, m, d), compiled once and re-solved;
    parameters F (m,) = sum_i f_i / n, G_d (n, m) = G[:, :, d] / n, rho (n,) >= 0, margin."""

    def __init__(self, n: int, m: int, d: int):
        import cvxpy as cp
        self.n, self.F, self.margin = n, cp.Parameter(m), cp.Parameter()
        self.Gd, self.rho = [cp.Parameter((n, m)) for _ in range(d)], cp.Parameter(n, nonneg=True)
        self._built = {e: _cvxpy_problem(cp, self.F, self.Gd, self.rho, self.margin, e)
                       for e in (False, True)}

    def solve(self, f, G, rho, margin=0.0, enforce=False, solver="CLARABEL", **solver_opts):
        """Solve for f (n, m), G (n, m, d), rho (n,); returns a FastSocpResult (gap 0)."""
        f, G, rho = _validate(f, G, rho, margin, 1.0)
        self.F.value, self.rho.value, self.margin.value = f.sum(axis=0) / self.n, rho, margin
        for k, par in enumerate(self.Gd):
            par.value = G[:, :, k] / self.n
        return _cvxpy_result(self._built[bool(enforce)], solver, solver_opts)


@functools.lru_cache(maxsize=64)
def _cached_problem(n, m, d):
    return SocpProblem(n, m, d)


def solve_socp_cvxpy(f, G, rho, margin=0.0, enforce=False, solver="CLARABEL", **solver_opts):
    """Reference solve with the cached DPP SocpProblem of this (n, m, d)."""
    return _cached_problem(*np.shape(G)).solve(f, G, rho, margin, enforce, solver, **solver_opts)


def solve_socp_cvxpy_rebuild(f, G, rho, margin=0.0, enforce=False, solver="CLARABEL",
                             **solver_opts):
    """The plain transcription: a constant-data cvxpy problem built and solved every call."""
    import cvxpy as cp
    f, G, rho = _validate(f, G, rho, margin, 1.0)
    Gd = [G[:, :, k] / len(f) for k in range(G.shape[2])]
    built = _cvxpy_problem(cp, f.sum(axis=0) / len(f), Gd, rho, margin, enforce)
    return _cvxpy_result(built, solver, solver_opts)
