"""The interior-point fallback of solve_socp_fast (coordinator/formulation/socp_fast.py) and the
helpers both of its methods share. The fallback is a primal-dual interior point (NT scaling,
Mehrotra) on the dual target weights lam, slacks, unit steps y_i = dx_i / rho_i and multipliers
tau_i, reduced to an m x m system per iteration, with a Newton polish for agents at a kink.
Arrays: Gc (m, d, k) = rho_i G_i per kept agent i, Qc (m*m, k) = the Q_i = Gc_i Gc_i^T, F (m,).
"""

from __future__ import annotations

import numpy as np

_IPM_STEPS = 100


def _dot(a, b):
    """Columnwise dot products of two (d, k) arrays -> (k,)."""
    return (a * b).sum(axis=0)


def _kkt_inverse(M, pinv=False):
    """(K^-1, h) for K = [[M, -h 1], [h 1^T, 0]], h = mean diag M: [d; y] = K^-1 [b; 0] solves
    M d - nu 1 = b, 1^T d = 0, nu = h y. pinv (rcond 1e-10) on request or when singular gives
    least-norm steps along flat directions (e.g. duplicated targets)."""
    k, h = M.shape[0], max(float(M.trace()) / M.shape[0], 1e-300)
    K = np.zeros((k + 1, k + 1))
    K[:k, :k], K[:k, k], K[k, :k] = M, -h, h
    try:
        return (np.linalg.pinv(K, rcond=1e-10) if pinv else np.linalg.inv(K)), h
    except np.linalg.LinAlgError:
        return np.linalg.pinv(K, rcond=1e-10), h


def _dual_value(Qc, F, lam):
    """(v (m, k) = Q_i lam, q (k,) = lam^T Q_i lam, r = sqrt q, Phi(lam)), sum units."""
    v = (lam @ Qc.reshape(lam.shape[0], -1)).reshape(lam.shape[0], -1)
    r = np.sqrt(np.maximum(q := lam @ v, 0.0))
    return v, q, r, float(F @ lam + r.sum())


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
