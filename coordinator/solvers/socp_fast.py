"""Fast exact solver for the linearised SOCP relaxation (paper eq. 20) via its m-variable dual.

max s s.t. s <= (1/n) sum_i (f_ij + G_ij . dx_i) (all j), |dx_i| <= rho_i [, s >= margin]. Dual:
min over the simplex of Phi(lam)/n, Phi = F . lam + sum_i |u_i|, F = sum_i f_i, u_i = rho_i G_i^T lam,
dx_i = rho_i u_i/|u_i| where u_i != 0. The planner's weights have exact zeros (f_V^t is cut off
outside the band), so most agents pull on one target only: (1) such an agent's term is linear
in lam and its best step is along its one gradient whatever lam is: it is folded into F. (2)
Active-set Newton on Phi for the others (Q_i = rho_i^2 G_i G_i^T formed once; ~5 steps); an
agent that sees none of the targets on the optimum's face (u_i = 0 exactly) is left off the
face, and the agents left off are settled by the same problem on the targets they see (their
steps then raise the other targets as far as possible: a lexicographic max-min), which either
certifies the face or gives a descent direction out of it. (3) Only an agent at a genuine kink
(u_i ~ 0 although it sees an active target) falls back to the interior point of socp_ipm.py.
Every path stops on a certified gap Phi/n - s(dx) <= tol. `SocpProblem` / `solve_socp_cvxpy`
(DPP, Clarabel) and `solve_socp_cvxpy_rebuild` (built per call) are the cvxpy references.
"""

from __future__ import annotations

import math

import numpy as np

from coordinator.solvers.socp_ipm import _dot, _dual_value, _ipm, _kink_polish
from coordinator.solvers.socp_types import FastSocpResult, validate as _validate

__all__ = ["FastSocpResult", "solve_socp_fast"]

_NEWTON_STEPS = 40
# Newton gives up (the interior point decides) when the gap has not halved for this many
# steps: on the planner's steps a converging run never went 4 steps without halving it, and
# a stalled one (an iterate at a vertex next to a near-kink optimum) crawled on for 30 more
# steps of ~0.7 ms each (several line searches per step).
_STALL_STEPS = 5


def _checked(f, G, rho, margin, tol):
    """socp_types.validate with a fast path: float arrays of the right shapes whose one sum is
    finite, rho >= 0 and a finite margin and tol pass at once (anything else: the full check)."""
    if (isinstance(f, np.ndarray) and isinstance(G, np.ndarray) and isinstance(rho, np.ndarray)
            and f.dtype == G.dtype == rho.dtype == np.float64 and f.ndim == 2 and f.size > 0
            and G.shape[:2] == f.shape and G.ndim == 3 and G.shape[2] > 0 and rho.shape == f.shape[:1]
            and math.isfinite(f.sum() + G.sum() + rho.sum()) and rho.min() >= 0.0
            and math.isfinite(margin) and 0.0 < tol < math.inf):
        return f, G, rho
    return _validate(f, G, rho, margin, tol)


def _prepare(G, rho):
    """Column layout of the k agents with rho_i G_i != 0: keep (n,), Gc (m, d, k) = rho_i G_i,
    pull (m, k) = |rho_i G_ij|^2, count (k,) targets each agent pulls on. Pulls up to 1e-60 of
    the largest (a Gaussian tail far out) are set to exactly 0: they change s by less than the
    rounding of F, and their squares would be subnormal. (The Gram matrices Q_i are formed by
    _gram only for the agents that need them.)"""
    Gc = np.multiply(G.transpose(1, 2, 0), rho, order="C")
    pull = np.einsum("jdi,jdi->ji", Gc, Gc)
    nz = pull > 1e-60 * pull.max()
    Gc *= nz[:, None, :]
    pull *= nz
    count = nz.sum(axis=0)
    keep = count > 0
    if count.min() == 0:
        Gc, pull, count = Gc[:, :, keep], pull[:, keep], count[keep]
    return keep, Gc, pull, count


def _gram(Gc):
    """Qc (m*m, k): the Q_i = Gc_i Gc_i^T, symmetric, so lam @ Qc.reshape(m, m*k) gives every Q_i lam."""
    m = Gc.shape[0]
    return np.einsum("jdi,ldi->jli", Gc, Gc).reshape(m * m, -1)


def _kkt_solve(M, b, least=False):
    """(sol, h): sol = K^-1 [b; 0] for socp_ipm._kkt_inverse's K = [[M, -h 1], [h 1^T, 0]], h =
    mean diag M, by one LAPACK solve; least (or K singular): the least-norm least-squares
    solution, which is pinv(K, rcond 1e-10) [b; 0] at half the cost of the pseudo-inverse."""
    k, h = M.shape[0], max(float(M.trace()) / M.shape[0], 1e-300)
    K = np.zeros((k + 1, k + 1))
    K[:k, :k], K[:k, k], K[k, :k] = M, -h, h
    rhs = np.append(b, 0.0)
    if not least:
        try:
            return np.linalg.solve(K, rhs), h
        except np.linalg.LinAlgError:
            pass
    return np.linalg.lstsq(K, rhs, rcond=1e-10)[0], h


def _newton_direction(entry, H, active, lam):
    """Newton step on the simplex face of `active`, first letting in the target whose one-sided
    gradient `entry` is below the face's multiplier; a target at lam = 0 whose step would be
    negative leaves the face again (and stays out). Returns (d (m,), active)."""
    out = np.zeros(entry.shape[0], dtype=bool)
    while True:
        idx = np.flatnonzero(active)
        Hs = H[np.ix_(idx, idx)] if idx.size < active.size else H
        for least in (False, True):  # least norm when the plain solve is huge (flat directions)
            sol, h = _kkt_solve(Hs, -entry[idx], least)
            if np.abs(sol[:-1]).max() <= 10.0:
                break
        if (wrong := (lam[idx] <= 0.0) & (sol[:-1] < 0.0)).any() and idx.size > 1:
            active, out = active.copy(), out.copy()
            active[idx[wrong]], out[idx[wrong]] = False, True
            continue
        can = ~active & ~out
        if not can.any() or entry[can].min() >= h * sol[-1]:
            break
        active = active.copy()
        active[np.flatnonzero(can)[np.argmin(entry[can])]] = True
    d = np.zeros(entry.shape[0])
    d[idx] = sol[:-1]
    return d, active


def _phi_search(Qc, F, lam, d, slope, phi, t0=1.0):
    """Armijo backtracking on Phi along d in the simplex from the step t0 (<= 1); (lam, v, q, r,
    phi) or None. A step reaching the boundary sets the blocking weight to exactly 0 (it leaves
    the face)."""
    ratios = [-lj / dj if dj < 0 else math.inf for lj, dj in zip(lam.tolist(), d.tolist())]
    tmax = min(ratios)  # plain Python: m is small, and np.argmin of a list costs ~10 us
    block, t = ratios.index(tmax), min(t0, tmax)
    if not t > 0.0:  # the step leaves the simplex at once: no progress along d
        return None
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
    F + sum_i v_i / r_i, Hessian sum_i Q_i / r_i - v_i v_i^T / r_i^3 over the agents on the face
    (u_i != 0); an agent off the face (it sees no target with lam > 0) adds its one-sided pull
    |rho_i G_ij| to the entry gradient of target j. (lam, iterations, off (k,) bool); lam None if
    an on-face agent is at a kink (r_i -> 0) from step `patience`, steps stall, the gap has
    not halved in _STALL_STEPS steps, or _NEWTON_STEPS pass. With agents off the face,
    convergence is only certified by _settle."""
    m = F.shape[0]
    diag = Qc[:: m + 1]
    root, trQ, lam = np.sqrt(diag), diag.sum(axis=0), np.full(m, 1.0 / m) if lam is None else lam
    active, (v, q, r, phi) = lam > 0, _dual_value(Qc, F, lam)
    best, since, last = math.inf, 0, math.inf
    with np.errstate(all="ignore"):  # non-finite values are checked where they matter (H, d)
        for it in range(1, _NEWTON_STEPS + 1):
            scale = (lam * lam) @ diag
            off = scale <= 0.0
            if (kink := (q <= 1e-10 * scale) & ~off).any() and it >= patience:
                return None, it, off
            gam = np.where(off, 0.0, 1.0 / np.sqrt(np.maximum(q, 1e-16 * trQ)))
            sigma = F + v @ gam
            entry = np.where(active, sigma, sigma + root @ off)
            if (gap := phi - entry.min()) <= gap_tol and not kink.any():
                return lam, it, off
            best, since = (gap, 0) if gap < 0.5 * best else (best, since + 1)
            if since >= _STALL_STEPS:
                return None, it, off
            slow, last = gap > 0.5 * last, gap  # the last step did not halve the gap
            H = (Qc @ gam).reshape(m, m) - (v * gam**3) @ v.T
            if not np.isfinite(H).all():  # LAPACK may not return on non-finite input
                return None, it, off
            d, active = _newton_direction(entry, H, active, lam)
            ok = np.isfinite(d).all() and np.abs(d).max() > 1e-12  # else: stalled at a kink
            step = _phi_search(Qc, F, lam, d, float(entry @ d), phi) if ok else None
            # Frank-Wolfe as well where Newton makes little progress, once a step has failed to
            # halve the gap (while Newton converges its decrease is far below the FW gap)
            if step is None or (slow and phi - step[4] < 0.1 * gap):
                step = _better(step, _frank_wolfe(Qc, F, lam, entry, phi, H))
            if step is None:
                return None, it, off
            (lam, v, q, r, phi), active = step, step[0] > 0
    return None, _NEWTON_STEPS, off


def _frank_wolfe(Qc, F, lam, entry, phi, H):
    """A line search toward the vertex of the smallest one-sided gradient: the step that makes
    progress where Newton cannot (a flat face: targets no agent can move are linear in lam).
    It starts at the minimiser of the quadratic model (Hessian H; the full step where H has no
    curvature along d): near the optimum the FW step is short, and halving from 1 took ~10
    evaluations of Phi."""
    d, j = -lam, int(np.argmin(entry))
    d[j] += 1.0
    slope, curve = float(entry[j] - phi), float(d @ H @ d)
    t0 = min(1.0, -slope / curve) if curve > 0.0 and np.isfinite(curve) and slope < 0.0 else 1.0
    return _phi_search(Qc, F, lam, d, slope, phi, t0)


def _better(a, b):
    """The line-search result with the lower Phi (either may be None)."""
    return b if a is None or (b is not None and b[4] < a[4]) else a


def _fold(Gc, pull, count, F):
    """Agents that pull on one target only: (F plus their pulls, their unit steps (d, k) (0 for
    the others), indices of the others). Whole-array operations (no gather over agents)."""
    single = count == 1
    if not single.any():
        return F, np.zeros(Gc.shape[1:]), np.arange(Gc.shape[2])
    sq = np.sqrt(pull)
    root = sq.sum(axis=0)  # |rho_i G_ij| of a single agent's one target (the others are exact 0)
    y = Gc.sum(axis=0) * np.divide(1.0, root, out=np.zeros_like(root), where=single)
    return F + sq @ single, y, np.flatnonzero(~single)


def _faces(Gc, pull, count, F, gap_tol):
    """Exact solve unless an agent is at a genuine kink: (lam (m,), y (d, k) unit steps,
    iterations), or None (then the interior point decides)."""
    m = F.shape[0]
    F, y, multi = _fold(Gc, pull, count, F)
    if multi.size == 0:
        lam = np.zeros(m)
        lam[int(np.argmin(F))] = 1.0
        return lam, y, 0
    Gm = Gc if multi.size == Gc.shape[2] else Gc[:, :, multi]
    Qm, lam, total = _gram(Gm), None, 0
    for _ in range(m + 1):
        lam, it, off = _newton(Qm, F, gap_tol, lam)
        total += it
        if lam is None:
            return None
        u = (lam @ Gm.reshape(m, -1)).reshape(Gm.shape[1], -1)
        nrm = np.sqrt((u * u).sum(axis=0))
        ym = u / np.where(off, 1.0, nrm)
        if off.any():
            settled = _settle(Gm, Qm, F, lam, ym, off, gap_tol)
            if settled is None:
                return None
            lam, done = settled
            if not done:
                continue
        y[:, multi] = ym
        return lam, y, total
    return None


def _settle(Gm, Qm, F, lam, ym, off, gap_tol):
    """Agents off the face (ym[:, off] = 0 on entry): the same problem on the targets off the
    face, offsets b_j - Phi. Optimum >= 0: the face is optimal, their steps fill ym in place;
    returns (lam, True). Else its lam is a descent direction: (the lam after a line search,
    False). None if that fails."""
    m = F.shape[0]
    b = F + Gm.reshape(m, -1) @ ym.reshape(-1)
    phi = _dual_value(Qm, F, lam)[3]
    out = lam <= 0.0
    sub_G = np.ascontiguousarray(Gm[out][:, :, off])
    sub_Q, sub_pull = _gram(sub_G), np.einsum("jdi,jdi->ji", sub_G, sub_G)
    sub_F = b[out] - phi
    solved = _faces(sub_G, sub_pull, (sub_pull > 0.0).sum(axis=0), sub_F, gap_tol)
    if solved is None:
        return None
    lam_s, y_s, _ = solved
    if (sub_F + sub_G.reshape(sub_F.shape[0], -1) @ y_s.reshape(-1)).min() >= -gap_tol:
        ym[:, off] = y_s
        return lam, True
    slope = _dual_value(sub_Q, sub_F, lam_s)[3]
    if not slope < 0.0:
        return None
    d = -lam.copy()
    d[out] += lam_s
    with np.errstate(all="ignore"):
        step = _phi_search(Qm, F, lam, d, slope, phi)
    return None if step is None else (step[0], False)


def _interior(n, rho, keep, Gc, F, tol):
    """The interior point from the uniform lam, then a polish: Newton from its lam, else the kink
    clean-up. (dx, s, gap), lam, iterations."""
    Qc = _gram(Gc)
    lam, y, it = _ipm(Gc, Qc, F, n * tol)
    (dx, s, gap) = _finish(F, n, rho, keep, Gc, lam, y)
    start = np.where(lam > 1e-9 * lam.max(), lam, 0.0)
    lam2, _, off = _newton(Qc, F, n * tol, start / start.sum(), patience=1)
    polished = (lam2, None) if lam2 is not None and not off.any() else _kink_polish(Gc, Qc, F, lam, y)
    out = _finish(F, n, rho, keep, Gc, *polished) if polished is not None else (0, 0, np.inf)
    if out[2] <= max(tol, gap):
        return out, polished[0], it
    return (dx, s, gap), lam, it


def _single(F, n, rho, keep, Gc, pull):
    """_faces and _finish where every agent pulls on one target only: its step is along that
    pull whatever lam is, Phi is linear and lam the vertex of the smallest F + sum of pulls.
    ((dx, s, gap) certified as in _finish, lam)."""
    sq = np.sqrt(pull)
    root = np.add.reduce(sq, axis=0)  # |rho_i G_ij| of the agent's one target (the others are exact 0)
    phi = F + np.add.reduce(sq, axis=1)
    j = int(phi.argmin())
    y = np.add.reduce(Gc, axis=0) / root
    y /= np.maximum(1.0, np.sqrt(_dot(y, y)))  # |y_i| <= 1 also for subnormal gradients
    lam = np.zeros(F.shape[0])
    lam[j] = 1.0
    s = float((F + Gc.reshape(F.shape[0], -1) @ y.reshape(-1)).min()) / n
    return (_steps(n, rho, keep, y), s, max(float(phi[j]) / n - s, 0.0)), lam


def _steps(n, rho, keep, y):
    """dx (n, d): rho_i y_i for the kept agents (columns of y), 0 for the others."""
    if y.shape[1] == n:
        return np.ascontiguousarray((y * rho).T)
    dx = np.zeros((n, y.shape[0]))
    dx[keep] = (y * rho[keep]).T
    return dx


def _finish(F, n, rho, keep, Gc, lam, y=None):
    """The step and its certificate, recomputed from Gc: (dx (n, d), s, gap), true units; F (m,)
    = sum_i f_i. dx_i = rho_i y_i (interior point) or rho_i u_i / |u_i| (Newton; 0 where u_i = 0)."""
    (m, d, k), G2 = Gc.shape, Gc.reshape(Gc.shape[0], -1)
    nrm = np.sqrt(_dot(u := (lam @ G2).reshape(d, k), u))
    y = u * np.divide(1.0, nrm, out=np.zeros_like(nrm), where=nrm > 0) if y is None else y
    y = y / np.maximum(1.0, np.sqrt(_dot(y, y)))  # |y_i| <= 1 also for subnormal gradients
    s = float((F + G2 @ y.reshape(-1)).min()) / n
    return _steps(n, rho, keep, y), s, max(float(F @ lam + nrm.sum()) / n - s, 0.0)


def solve_socp_fast(f, G, rho, margin=0.0, enforce=False, tol=1e-9, check=True) -> FastSocpResult:
    """Solve eq. 20 to tol (absolute on s, a certified duality gap). f (n, m) weights in [0, 1];
    G (n, m, d) their gradients w.r.t. agent positions (per length); rho (n,) step radii v_i dt
    (length, >= 0); with enforce, status "infeasible" if the optimum is below margin - tol.
    Bad shapes or non-finite values raise InputError (a ValueError) naming the argument.
    check=False skips that check: for callers whose float arrays are finite by construction."""
    if check:
        f, G, rho = _checked(f, G, rho, margin, tol)
    n, m, _ = G.shape
    keep, Gc, pull, count = _prepare(G, rho)
    F, lam, it, out = np.add.reduce(f, axis=0), None, 0, None
    if m == 1 or Gc.shape[2] == 0:
        lam = np.zeros(m)
        lam[0 if m == 1 else int(np.argmin(F))] = 1.0
        out = _finish(F, n, rho, keep, Gc, lam)
    elif count.max() == 1:  # every agent pulls on one target only
        out, lam = _single(F, n, rho, keep, Gc, pull)
    elif (faced := _faces(Gc, pull, count, F, 0.5 * n * tol)) is not None:
        lam, y, it = faced
        out = _finish(F, n, rho, keep, Gc, lam, y)
    if out is None or out[2] > tol:
        out, lam, it2 = _interior(n, rho, keep, Gc, F, tol)
        it += it2
    dx, s, gap = out
    status = "infeasible" if enforce and s + gap < margin - tol else "optimal"
    return FastSocpResult(dx, s, status, it, lam.copy(), gap)
