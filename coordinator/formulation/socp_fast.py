"""Fast exact solver for the linearised SOCP relaxation (paper eq. 20) via its m-variable dual.

max s s.t. s <= (1/n) sum_i (f_ij + G_ij . dx_i) (all j), |dx_i| <= rho_i [, s >= margin]. Dual:
min over the simplex of Phi(lam)/n, Phi = F . lam + sum_i |u_i|, F = sum_i f_i, u_i = rho_i G_i^T lam,
dx_i = rho_i u_i/|u_i| where u_i != 0. (1) Active-set Newton on Phi (Q_i = rho_i^2 G_i G_i^T formed
once; ~5 steps) unless an agent ends at a kink (u_i = 0: its best step is interior); then (2) a
primal-dual interior point (NT scaling, Mehrotra) on lam, slacks, y_i = dx_i/rho_i and multipliers
tau_i, reduced to m x m, and a polish. Both stop on a certified gap Phi/n - s(dx) <= tol.
`SocpProblem` / `solve_socp_cvxpy`: the cvxpy DPP (Clarabel) reference; `..._rebuild`: per call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from coordinator.errors import InputError

__all__ = ["FastSocpResult", "solve_socp_fast", "SocpProblem", "solve_socp_cvxpy",
           "solve_socp_cvxpy_rebuild"]

_NEWTON_STEPS = 12
_IPM_STEPS = 100


@dataclass(frozen=True)
class FastSocpResult:
    """dx (n, d) steps (length, |dx_i| <= rho_i); s: the value dx achieves; status "optimal" or
    "infeasible" (enforce, optimum < margin - tol; dx, s: the max-s step); iterations; lam (m,)
    dual target weights (simplex); gap: certified bound on optimum - s."""

    dx: np.ndarray
    s: float
    status: str
    iterations: int
    lam: np.ndarray
    gap: float = 0.0


def _validate(f, G, rho, margin, tol):
    """Convert and check the inputs; raise InputError (a ValueError) naming the argument."""
    f, G, rho = (np.asarray(a, dtype=float) for a in (f, G, rho))
    n, m = f.shape if f.ndim == 2 and min(f.shape) >= 1 else (0, 0)
    for name, arr, ok in (("f", f, n > 0), ("G", G, G.ndim == 3 and G.shape[:2] == (n, m)),
                          ("rho", rho, rho.shape == (n,))):
        if not ok or min(arr.shape, default=0) < 1:
            raise InputError(f"{name}: bad shape {arr.shape} (f (n, m), G (n, m, d), rho (n,))")
        if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):  # fast path: one sum
            raise InputError(f"{name}: contains non-finite values")
    for name, bad in (("rho: step radii must be >= 0", np.any(rho < 0)),
                      (f"margin: must be finite, got {margin!r}", not np.isfinite(margin)),
                      (f"tol: must be positive and finite, got {tol!r}", not 0 < tol < np.inf)):
        if bad:
            raise InputError(name)
    return f, G, rho


def _prepare(G, rho):
    """Column layout of the k agents with rho_i G_i != 0: keep (n,), Gc (m, d, k) = rho_i G_i,
    Qc (m*m, k) = the Q_i (symmetric: lam @ Qc.reshape(m, m*k) gives every Q_i lam)."""
    m, Gc = G.shape[1], np.ascontiguousarray(G.transpose(1, 2, 0)) * rho
    Qc = np.einsum("jdi,ldi->jli", Gc, Gc).reshape(m * m, -1)
    keep = Qc[:: m + 1].sum(axis=0) > 0
    if not keep.all():
        Gc, Qc = Gc[:, :, keep], np.ascontiguousarray(Qc[:, keep])
    return keep, Gc, Qc


def _dot(a, b):
    """Columnwise dot products of two (d, k) arrays -> (k,)."""
    return (a * b).sum(axis=0)


def _kkt_inverse(M, pinv=False):
    """(K^-1, h) for K = [[M, -h 1], [h 1^T, 0]], h = mean diag M: [d; y] = K^-1 [b; 0] solves
    M d - nu 1 = b, 1^T d = 0, nu = h y. pinv (rcond 1e-10) on request or when singular gives
    least-norm steps along flat directions (e.g. duplicated targets)."""
    k, h = M.shape[0], max(float(np.trace(M)) / M.shape[0], 1e-300)
    K = np.block([[M, np.full((k, 1), -h)], [np.full((1, k), h), np.zeros((1, 1))]])
    try:
        return (np.linalg.pinv(K, rcond=1e-10) if pinv else np.linalg.inv(K)), h
    except np.linalg.LinAlgError:
        return np.linalg.pinv(K, rcond=1e-10), h


def _dual_value(Qc, F, lam):
    """(v (m, k) = Q_i lam, q (k,) = lam^T Q_i lam, r = sqrt q, Phi(lam)), sum units."""
    v = (lam @ Qc.reshape(lam.shape[0], -1)).reshape(lam.shape[0], -1)
    r = np.sqrt(np.maximum(q := lam @ v, 0.0))
    return v, q, r, float(F @ lam + r.sum())


def _newton_direction(sigma, H, active):
    """Newton step on the simplex face of `active` (first letting in the target whose gradient
    is below the face's multiplier); returns (d (m,), active)."""
    while True:
        idx = np.flatnonzero(active)
        Hs = H[np.ix_(idx, idx)] if idx.size < active.size else H
        for pinv in (False, True):  # pinv when the plain solve is huge (flat directions)
            Kinv, h = _kkt_inverse(Hs, pinv)
            if np.all(np.abs(sol := Kinv[:, : idx.size] @ (-sigma[idx]))[:-1] <= 10.0):
                break
        if idx.size == active.size or sigma[~active].min() >= h * sol[-1]:
            break
        active = active.copy()
        active[np.flatnonzero(~active)[np.argmin(sigma[~active])]] = True
    d = np.zeros(sigma.shape[0])
    d[idx] = sol[:-1]
    return d, active


def _phi_search(Qc, F, lam, d, slope, phi):
    """Armijo backtracking on Phi along d in the simplex; (lam, v, q, r, phi) or None.
    A step reaching the boundary sets the blocking weight to exactly 0 (it leaves the face)."""
    ratios = [-lj / dj if dj < 0 else np.inf for lj, dj in zip(lam.tolist(), d.tolist())]
    t = min(1.0, tmax := ratios[block := int(np.argmin(ratios))])
    for _ in range(20):
        new = lam + t * d
        if t == tmax:
            new[block] = 0.0
            new = np.maximum(new, 0.0)
        new /= new.sum()
        v, q, r, phi2 = _dual_value(Qc, F, new)
        if phi2 <= phi + 1e-4 * t * slope + 1e-15 * abs(phi):
            return new, v, q, r, phi2
        t *= 0.5
    return None


def _newton(Qc, F, gap_tol, lam=None, patience=3):
    """Active-set Newton on Phi over the simplex from lam (default uniform); gradient sigma =
    F + sum_i v_i / r_i, Hessian sum_i Q_i / r_i - v_i v_i^T / r_i^3. (lam, iterations); lam None
    if an agent is at a kink (r_i -> 0) from step `patience`, steps stall, or _NEWTON_STEPS pass."""
    m = F.shape[0]
    trQ, lam = Qc[:: m + 1].sum(axis=0), np.full(m, 1.0 / m) if lam is None else lam
    active, (v, q, r, phi) = lam > 0, _dual_value(Qc, F, lam)
    for it in range(1, _NEWTON_STEPS + 1):
        if (kink := q <= 1e-10 * trQ).any() and it >= patience:
            return None, it
        gam = 1.0 / np.sqrt(np.maximum(q, 1e-16 * trQ))
        sigma = F + v @ gam
        if phi - sigma.min() <= gap_tol and not kink.any():
            return lam, it
        H = (Qc @ gam).reshape(m, m) - (v * gam**3) @ v.T
        with np.errstate(all="ignore"):
            d, active = _newton_direction(sigma, H, active)
            ok = np.isfinite(d).all() and np.abs(d).max() > 1e-12  # else: stalled at a kink
            step = _phi_search(Qc, F, lam, d, float(sigma @ d), phi) if ok else None
        if step is None:
            return None, it
        (lam, v, q, r, phi), active = step, step[0] > 0
    return None, _NEWTON_STEPS


def _scale(S, x0, x1, inverse=False):
    """W x (W^-1 x) on the agent cones, x = (x0 (k,), x1 (d, k)); NT scaling in S:
    W = eta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]]."""
    wx = _dot(S.w1, x1)
    x1 = x1 + (wx / (1.0 + S.w0)) * S.w1
    if inverse:
        return (S.w0 * x0 - wx) / S.eta, (x1 - x0 * S.w1) / S.eta
    return S.eta * (S.w0 * x0 + wx), S.eta * (x1 + x0 * S.w1)


def _jordan(a0, a1, b0, b1, solve=False):
    """Jordan product a o b of second-order-cone vectors, or (solve) r with a o r = b."""
    if solve:
        r0 = (a0 * b0 - _dot(a1, b1)) / (a0 * a0 - _dot(a1, a1))
        return r0, (b1 - r0 * a1) / a0
    return a0 * b0 + _dot(a1, b1), a0 * b1 + b0 * a1


class _System:
    """Interior-point data at st = (lam, z, nu, tau, y): cones s_i = (1, y_i), z_i = (tau_i, -u_i),
    NT scaling (eta, w0, w1), scaled point l, residual r1 = sigma - nu - z, gap, m x m system."""

    def __init__(self, Gc, Qc, F, st):
        (lam, z, nu, tau, y), (m, d, k) = st, Gc.shape
        self.u = u = (lam @ Gc.reshape(m, -1)).reshape(d, k)
        ps = Gc.reshape(m, -1) @ y.reshape(-1)
        self.gap = float(F @ lam + np.sqrt(_dot(u, u)).sum() - (F + ps).min())
        self.r1, self.c = F + ps - nu - z, 1.0 - _dot(y, y)
        ns = np.sqrt(np.maximum(self.c, 1e-300))
        nz = np.sqrt(np.maximum(tau * tau - _dot(u, u), 1e-300))
        g2 = 2.0 * np.sqrt(0.5 * (1.0 + (tau - _dot(y, u)) / (ns * nz)))
        self.w0, self.w1, self.eta = (1 / ns + tau / nz) / g2, (y / ns + u / nz) / g2, np.sqrt(ns / nz)
        self.l0, self.l1 = _scale(self, tau, -u)
        self.mu = float(lam @ z + self.l0 @ self.l0 + np.sum(self.l1 * self.l1)) / (m + k)
        self.a00, self.e2 = 1.0 + 2.0 * _dot(self.w1, self.w1), self.eta**2
        pw = np.einsum("jdi,di->ji", Gc, self.w1)
        M = (Qc @ self.e2).reshape(m, m) - (pw * (2.0 * self.e2 / self.a00)) @ pw.T
        self.Kinv, self.h = _kkt_inverse(M + np.diag(z / lam))
        self.Kinv = self.Kinv[:, :m]

    def direction(self, Gc, st, rc0, rc1, r4):
        """Newton direction for cone rhs W dz + W^-1 ds = rc (ds_i = (0, dy_i), dz_i = (dtau_i,
        -du_i)) and simplex rhs r4 = lam dz + z dlam; returns (dlam, dnu, dtau, dz, du, dy)."""
        lam, z, _, _, y = st
        wr0, wr1 = _scale(self, rc0, rc1)
        const = wr1 - (2.0 * self.w0 / self.a00) * wr0 * self.w1
        G2 = Gc.reshape(lam.shape[0], -1)
        dl = (sol := self.Kinv @ (r4 / lam - self.r1 - G2 @ const.reshape(-1)))[:-1]
        du = (dl @ G2).reshape(y.shape)
        wdu = _dot(self.w1, du)
        dy = const + self.e2 * (du - (2.0 / self.a00) * wdu * self.w1)
        dtau = (wr0 + 2.0 * self.e2 * self.w0 * wdu) / (self.e2 * self.a00)
        return dl, self.h * sol[-1], dtau, (r4 - z * dl) / lam, du, dy


def _max_step(S, st, D):
    """Largest step along D keeping lam, z > 0, |y_i| < 1 and |u_i| < tau_i."""
    (lam, z, _, tau, y), (dl, _, dtau, dz, du, dy) = st, D
    x, dxx = np.concatenate((lam, z)), np.concatenate((dl, dz))
    neg = dxx < 0
    t = float(np.min(-x[neg] / dxx[neg])) if neg.any() else np.inf
    a = np.concatenate((_dot(dy, dy), _dot(du, du) - dtau**2))  # first t > 0 with
    b = np.concatenate((_dot(y, dy), _dot(S.u, du) - tau * dtau))  # a t^2 + 2 b t = c
    c = np.concatenate((S.c, tau * tau - _dot(S.u, S.u)))
    disc = np.sqrt(np.maximum(b * b + a * c, 0.0))
    roots = np.where(b > 0, c / (b + disc), (disc - b) / a)
    return min([t] + roots[roots > 0].tolist())


def _ipm_start(Gc, Qc, F, gap_tol):
    """y_i = u_i / tau_i, tau_i = mu/2 + sqrt(mu^2/4 + |u_i|^2) at the uniform lam; slacks
    z = sigma(y) - nu (no primal residual); lam = mu' / z (central); tau_i = |u_i| + mu."""
    (m, d, k), G2 = Gc.shape, Gc.reshape(Gc.shape[0], -1)
    v, q, sq, phi = _dual_value(Qc, F, lam := np.full(m, 1.0 / m))
    mu = max(phi - float((F + v @ (1 / np.maximum(sq, 1e-300))).min()), gap_tol) / (m + k)
    u = (lam @ G2).reshape(d, k)
    y = u / (0.5 * mu + np.sqrt(0.25 * mu * mu + _dot(u, u)))
    nu = float((sigma := F + G2 @ y.reshape(-1)).min()) - m * mu
    lam = (1.0 / (sigma - nu)) / (1.0 / (sigma - nu)).sum()
    u = (lam @ G2).reshape(d, k)
    return lam, sigma - nu, nu, np.sqrt(_dot(u, u)) + mu, y


def _ipm(Gc, Qc, F, gap_tol):
    """Primal-dual interior point (NT scaling, Mehrotra, mu >= gap_tol / 10 (m + k)); returns
    the iterate of smallest certified gap: (lam, y, iterations)."""
    (m, _, k), st = Gc.shape, _ipm_start(Gc, Qc, F, gap_tol)
    best, stall = (np.inf, st), 0
    for it in range(1, _IPM_STEPS + 1):
        with np.errstate(all="ignore"):
            S = _System(Gc, Qc, F, st)
            best, stall = ((S.gap, st), 0) if S.gap < best[0] else (best, stall + 1)
            if S.gap <= gap_tol or stall >= 5 or not np.isfinite(S.gap + S.mu):
                break
            lam, z, nu, tau, y = st
            dl, _, dtau, dz, du, dy = Da = S.direction(Gc, st, -S.l0, -S.l1, -lam * z)
            ta = min(1.0, _max_step(S, st, Da))
            sa = _dot(y + ta * dy, S.u + ta * du)
            mu_a = float((lam + ta * dl) @ (z + ta * dz) + (tau + ta * dtau - sa).sum()) / (m + k)
            mu_t = max(min(mu_a / S.mu, 1.0) ** 3 * S.mu, 0.1 * gap_tol / (m + k))
            c0, c1 = _jordan(*_scale(S, np.zeros(k), dy, inverse=True), *_scale(S, dtau, -du))
            l0, l1 = _jordan(S.l0, S.l1, S.l0, S.l1)
            rc = _jordan(S.l0, S.l1, mu_t - l0 - c0, -l1 - c1, solve=True)
            D = S.direction(Gc, st, *rc, mu_t - lam * z - dl * dz)
            t = min(1.0, 0.99 * _max_step(S, st, D))
        lam = lam + t * D[0]
        st = (lam / lam.sum(), z + t * D[3], nu + t * D[1], tau + t * D[2], y + t * D[5])
    return best[1][0], best[1][4], it


def _kink_polish(Gc, Qc, F, lam, y):
    """Newton polish with kinked agents K (|y_i| < 1 or u_i = 0) on the active targets A: lam_A
    (simplex, G_i^T lam = 0 on K) and s solve N^T (F + sum_{i not in K} G_i u_i/|u_i| - s) = 0, N perp
    range B, B = [G_{A,i}]_{i in K}; others snap to u_i/|u_i|, y_K closes the rest (least norm)."""
    (m, d, k), A = Gc.shape, np.flatnonzero(lam > 1e-7)
    u = (lam @ Gc.reshape(m, -1)).reshape(d, k)
    kink = (_dot(y, y) < 1.0 - 1e-4) | (_dot(u, u) <= 1e-12 * Qc[:: m + 1].sum(axis=0))
    ev, V = np.linalg.eigh(Qc[:, kink].sum(axis=1).reshape(m, m)[np.ix_(A, A)])  # B B^T
    big = ev > 1e-10 * max(ev.max(), 1e-300)
    R, N, Qn, one = V[:, big], V[:, ~big], Qc[:, ~kink], np.ones(A.size)
    lam = np.where(lam > 1e-7, lam, 0.0) / lam[A].sum()
    for _ in range(3):
        v, q, r, _ = _dual_value(Qn, F, lam)
        gam = 1.0 / np.sqrt(np.maximum(q, 1e-300))
        g = (F + v @ gam)[A]
        H = ((Qn @ gam).reshape(m, m) - (v * gam**3) @ v.T)[np.ix_(A, A)]
        K = np.block([[N.T @ H, -(N.T @ one)[:, None]], [R.T, np.zeros((R.shape[1], 1))],
                      [one[None], np.zeros((1, 1))]])
        rhs = np.concatenate((-N.T @ g, -R.T @ lam[A], [0.0]))
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        lam[A] += sol[:-1]
        if np.any(lam < 0):
            return None
    lam /= lam.sum()
    nrm = np.sqrt(_dot(u := (lam @ Gc.reshape(m, -1)).reshape(d, k), u))
    y = np.where(kink, y, u / np.where(kink | (nrm == 0), 1.0, nrm))
    excess = (F + Gc.reshape(m, -1) @ y.reshape(-1))[A] - sol[-1]  # B dy_K = -excess
    omega = R @ ((R.T @ -excess) / ev[big])
    y[:, kink] += np.einsum("j,jdi->di", omega, Gc[A][:, :, kink])
    return (lam, y) if np.all(_dot(y, y)[kink] <= 1.0) else None


def _finish(f, rho, keep, Gc, lam, y=None):
    """The step and its certificate, recomputed from Gc: (dx (n, d), s, gap), true units.
    dx_i = rho_i y_i (interior point) or rho_i u_i / |u_i| (Newton; 0 where u_i = 0)."""
    (n, m), d = f.shape, Gc.shape[1]
    nrm = np.sqrt(_dot(u := (lam @ Gc.reshape(m, -1)).reshape(d, -1), u))
    y = (u * np.divide(1.0, nrm, out=np.zeros_like(nrm), where=nrm > 0) if y is None
         else y / np.maximum(1.0, np.sqrt(_dot(y, y))))
    dx, F = np.zeros((n, d)), f.sum(axis=0)
    dx[keep] = (y * rho[keep]).T
    s = float((F + Gc.reshape(m, -1) @ y.reshape(-1)).min()) / n
    return dx, s, max(float(F @ lam + nrm.sum()) / n - s, 0.0)


def solve_socp_fast(f, G, rho, margin=0.0, enforce=False, tol=1e-9) -> FastSocpResult:
    """Solve eq. 20 to tol (absolute on s, a certified duality gap). f (n, m) weights in [0, 1];
    G (n, m, d) their gradients w.r.t. agent positions (per length); rho (n,) step radii v_i dt
    (length, >= 0); with enforce, status "infeasible" if the optimum is below margin - tol.
    Bad shapes or non-finite values raise InputError (a ValueError) naming the argument."""
    f, G, rho = _validate(f, G, rho, margin, tol)
    n, m, _ = G.shape
    keep, Gc, Qc = _prepare(G, rho)
    F, lam, y, it = f.sum(axis=0), np.zeros(m), None, 0
    if m == 1 or not keep.any():
        lam[0 if m == 1 else int(np.argmin(F))] = 1.0
    else:
        lam, it = _newton(Qc, F, n * tol)
        if lam is None:
            lam, y, it2 = _ipm(Gc, Qc, F, n * tol)
            it += it2
    dx, s, gap = _finish(f, rho, keep, Gc, lam, y)
    if y is not None:  # polish: Newton from the interior point's lam, else the kink clean-up
        start = np.where(lam > 1e-9 * lam.max(), lam, 0.0)
        lam2, _ = _newton(Qc, F, n * tol, start / start.sum(), patience=1)
        polished = (lam2, None) if lam2 is not None else _kink_polish(Gc, Qc, F, lam, y)
        out = _finish(f, rho, keep, Gc, *polished) if polished is not None else (0, 0, np.inf)
        if out[2] <= max(tol, gap):
            (dx, s, gap), lam = out, polished[0]
    status = "infeasible" if enforce and s + gap < margin - tol else "optimal"
    return FastSocpResult(dx, s, status, it, lam.copy(), gap)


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
