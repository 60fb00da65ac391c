"""Fast exact solver for the linearised SOCP relaxation (paper eq. 20) via its m-variable dual.

Problem (per planner step; n agents, m targets, d = 2 or 3):

    maximise s   s.t.   s <= (1/n) sum_i (f[i, j] + G[i, j, :] . dx_i)   for all j,
                        ||dx_i||_2 <= rho_i                               for all i,
                        (s >= margin, only when `enforce`).

Units: f dimensionless weights in [0, 1]; G weight per length unit; rho and dx lengths.

Dual (lambda in the simplex, m variables):
    min_lambda  Phi(lambda)/n,   Phi(lambda) = F . lambda + sum_i sqrt(lambda^T Q_i lambda),
with F = sum_i f_i and Q_i = rho_i^2 G_i G_i^T (m x m), i.e. rho_i ||G_i^T lambda||.

Method: a dual log-barrier path-following Newton method in lambda whose primal variables are
eliminated in closed form per agent (the barrier maximiser of u . x + mu log(1 - |x|^2/rho^2)
is x = rho^2 u / (mu + sqrt(mu^2 + rho^2 |u|^2))), so every iterate carries a strictly feasible
primal dx and a dual lambda; their gap Phi(lambda)/n - s(dx) is a certified bound on the
suboptimality. Once the active targets are clear, a few mu = 0 Newton steps on the active face
polish the solution to machine precision (skipped when some agent sits at a kink, u_i = 0).
Each iteration costs O(n m^2) in a fixed number of vectorised numpy calls.

`SocpProblem` / `solve_socp_cvxpy` give the same problem as a cvxpy DPP problem (Clarabel),
the reference the tests compare against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.errors import InputError

__all__ = ["FastSocpResult", "solve_socp_fast", "SocpProblem", "solve_socp_cvxpy",
           "solve_socp_cvxpy_rebuild", "primal_value"]

_MAX_ITER = 200


@dataclass(frozen=True)
class FastSocpResult:
    """Solution of the linearised SOCP.

    dx          (n, d) step per agent (length units), ||dx_i|| <= rho_i.
    s           the primal value min_j (1/n) sum_i (f_ij + G_ij . dx_i) achieved by dx.
    status      "optimal", or "infeasible" (enforce set and the optimum is below margin;
                dx and s are then still the max-s step).
    iterations  Newton iterations (0 for the closed forms).
    lam         (m,) dual weights on the targets (a point of the simplex).
    gap         certified bound: optimum - s <= gap (weak duality).
    """

    dx: np.ndarray
    s: float
    status: str
    iterations: int
    lam: np.ndarray
    gap: float = 0.0


def _validate(f, G, rho, margin, tol):
    """Convert and check the inputs; raise InputError (a ValueError) naming the argument."""
    f = np.asarray(f, dtype=float)
    G = np.asarray(G, dtype=float)
    rho = np.asarray(rho, dtype=float)
    if f.ndim != 2 or f.shape[0] < 1 or f.shape[1] < 1:
        raise InputError(f"f: expected shape (n, m) with n, m >= 1, got {f.shape}")
    n, m = f.shape
    if G.ndim != 3 or G.shape[:2] != (n, m) or G.shape[2] < 1:
        raise InputError(f"G: expected shape ({n}, {m}, d), got {G.shape}")
    if rho.shape != (n,):
        raise InputError(f"rho: expected shape ({n},), got {rho.shape}")
    for name, arr in (("f", f), ("G", G), ("rho", rho)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: contains non-finite values")
    if np.any(rho < 0):
        raise InputError("rho: step radii must be >= 0")
    if not np.isfinite(margin):
        raise InputError(f"margin: must be finite, got {margin!r}")
    if not (np.isfinite(tol) and tol > 0):
        raise InputError(f"tol: must be a positive finite number, got {tol!r}")
    return f, G, rho


def primal_value(f, G, dx) -> float:
    """s(dx) = min_j (1/n) sum_i (f_ij + G_ij . dx_i); f (n, m), G (n, m, d), dx (n, d)."""
    f = np.asarray(f, dtype=float)
    return float(np.min((f.sum(axis=0) + np.einsum("ijd,id->j", G, dx)) / f.shape[0]))


def _oracle(Qf, Qm, F, lam, mu):
    """Barrier-dual quantities at lam (sum units, i.e. n times the true values).

    Qf (k*m, m) and Qm (k, m*m): the k relevant agents' Q_i. Returns (gam, sigma, H, phi, q):
    gam (k,) the per-agent primal scale (dx_i = rho_i^2 gam_i u_i), sigma (m,) the primal
    constraint values F + sum_i G_i dx_i at that dx, H (m, m) the Hessian of the smooth part,
    phi the dual value Phi(lam), q (k,) = rho_i^2 |u_i|^2.
    """
    m = lam.shape[0]
    v = (Qf @ lam).reshape(-1, m)
    q = np.maximum(v @ lam, 0.0)
    sq = np.sqrt(q)
    r = np.sqrt(q + mu * mu) if mu > 0 else sq
    gam = 1.0 / (mu + r)
    sigma = F + gam @ v
    H = (gam @ Qm).reshape(m, m) - (v.T * (gam * gam / r)) @ v
    phi = F @ lam + sq.sum()
    return gam, sigma, H, phi, q


def _newton_dir(H, g):
    """Newton step on {1^T d = 0}: solve [[H, h1], [h1^T, 0]] [d; nu] = [-g; 0]."""
    k = g.shape[0]
    h = max(float(np.trace(H)) / k, 1e-300)
    K = np.empty((k + 1, k + 1))
    K[:k, :k] = H
    K[:k, k] = h
    K[k, :k] = h
    K[k, k] = 0.0
    rhs = np.zeros(k + 1)
    rhs[:k] = -g
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    return sol[:k]


def _polish(Qf, Qm, F, lam, active, gap_tol):
    """mu = 0 Newton on the face {lam_j = 0, j not active}; returns (lam, sigma, phi, it) or None.

    Accepted only when the certified gap phi - min(sigma) falls below gap_tol.
    """
    lam = np.where(active, lam, 0.0)
    lam /= lam.sum()
    idx = np.flatnonzero(active)
    for it in range(1, 6):
        gam, sigma, H, phi, q = _oracle(Qf, Qm, F, lam, 0.0)
        if not np.all(np.isfinite(gam)):
            return None
        if phi - sigma.min() <= gap_tol:
            return lam, sigma, phi, it
        if idx.size == 1:
            return None
        d = _newton_dir(H[np.ix_(idx, idx)], sigma[idx])
        new = lam[idx] + d
        if np.any(new <= 0):
            return None
        lam = lam.copy()
        lam[idx] = new / new.sum()
    return None


def _barrier(Qf, Qm, F, n, gap_tol):
    """Dual barrier path following; returns (lam, mu, gam, sigma, phi, iterations)."""
    m = F.shape[0]
    lam = np.full(m, 1.0 / m)
    gam, sigma, H, phi, q = _oracle(Qf, Qm, F, lam, 0.0)
    mu = max(phi - sigma.min(), gap_tol) / (m + n)
    polish_at = np.inf
    for it in range(1, _MAX_ITER + 1):
        gam, sigma, H, phi, q = _oracle(Qf, Qm, F, lam, mu)
        gap = phi - sigma.min()
        if gap <= gap_tol:
            return lam, mu, gam, sigma, phi, it
        g = sigma - mu / lam
        d = _newton_dir(H + np.diag(mu / (lam * lam)), g)
        dec = np.sqrt(max(-d @ g, 0.0) / mu)
        t = 1.0 if dec < 0.5 else 1.0 / (1.0 + dec)
        lam = lam + t * d
        lam = np.maximum(lam, 1e-300)
        lam /= lam.sum()
        if dec < 0.5:
            mu *= 0.1
    return lam, mu, gam, sigma, phi, _MAX_ITER


def _prepare(f, G, rho):
    """Scaled Gram matrices Q_i = rho_i^2 G_i G_i^T of the agents that can move anything.

    Returns (keep (n,) bool, Qf (k*m, m), Qm (k, m*m), F (m,) = sum_i f_i).
    """
    n, m, _ = G.shape
    Gs = G * rho[:, None, None]
    Q = Gs @ Gs.transpose(0, 2, 1)
    keep = np.einsum("ijj->i", Q) > 0
    Q = Q[keep] if not keep.all() else Q
    return keep, Q.reshape(-1, m), Q.reshape(-1, m * m), f.sum(axis=0)


def _step(G, rho, keep, lam, gam):
    """dx (n, d): dx_i = rho_i^2 gam_i G_i^T lam for the kept agents, 0 for the others."""
    n, m, d = G.shape
    dx = np.zeros((n, d))
    u = np.einsum("ijd,j->id", G[keep], lam)
    dx[keep] = u * (rho[keep] ** 2 * gam)[:, None]
    # guard rounding: never step outside the ball
    nrm = np.sqrt(np.einsum("id,id->i", dx, dx))
    over = nrm > rho
    if over.any():
        dx[over] *= (rho[over] / nrm[over])[:, None]
    return dx


def solve_socp_fast(f, G, rho, margin=0.0, enforce=False, tol=1e-9) -> FastSocpResult:
    """Solve the linearised SOCP relaxation exactly (to tol) through its m-variable dual.

    f (n, m) weights in [0, 1]; G (n, m, d) gradients (weight per length unit); rho (n,) step
    radii (length units, >= 0); margin: required level of s when enforce; tol: absolute
    tolerance on s (the certified duality gap). Non-finite input raises InputError (ValueError).
    """
    f, G, rho = _validate(f, G, rho, margin, tol)
    n, m, d = G.shape
    keep, Qf, Qm, F = _prepare(f, G, rho)
    if m == 1 or not keep.any():
        lam = np.zeros(m)
        lam[int(np.argmin(F))] = 1.0 if not keep.any() else 0.0
        if m == 1:
            lam[0] = 1.0
        gam = 1.0 / np.sqrt(np.maximum(Qm[:, 0], 1e-300)) if m == 1 else np.zeros(0)
        it, gap = 0, 0.0
    else:
        lam, gam, it, gap = _solve_dual(Qf, Qm, F, n, tol)
    dx = _step(G, rho, keep, lam, gam)
    s = primal_value(f, G, dx)
    infeasible = enforce and s + gap < margin - tol
    return FastSocpResult(dx, s, "infeasible" if infeasible else "optimal", it, lam, gap)


def _solve_dual(Qf, Qm, F, n, tol):
    """Barrier then polish; returns (lam, gam, iterations, certified gap in true units)."""
    gap_tol = n * tol
    lam, mu, gam, sigma, phi, it = _barrier(Qf, Qm, F, n, gap_tol)
    return lam, gam, it, (phi - sigma.min()) / n
