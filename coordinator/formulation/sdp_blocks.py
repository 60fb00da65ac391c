"""The cone data of the SDP step for sdp_fast.py: G x + s = h, s in (linear rows) x (second-order
cones of size d + 1) x (PSD cones), x = (dx (n d, agent-major), t), and the structured
Schur complement H = G^T W^-1 W^-T G of CVXOPT's scaling W.

An LMI block is C0 + sum_i x_i F_i >= 0 with F_(a,k) the Laplacian of the edges at agent a
weighted by their gradients g[a, :, k] (targets: edges a - (n + j); network: edges a - b), and
F_t = -I where the bound is t. s = vec(C0 + F x), so G = -vec(F), h = vec(C0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coordinator.formulation.base import OFF


@dataclass
class Lmi:
    kind: str  # "vis" (agents + targets) or "net" (agents)
    g: np.ndarray  # (n, m, d) or (n, n, d) edge gradients
    c0: np.ndarray  # (N, N) constant part
    has_t: bool


@dataclass
class Blocks:
    n: int
    m: int
    d: int
    lin_g: np.ndarray  # (ml, p) rows of G
    lin_h: np.ndarray  # (ml,)
    soc_i: np.ndarray  # (K,) agent of each cone; the cone holds dx_i - dx_j (j = -1: dx_i)
    soc_j: np.ndarray
    soc_r: np.ndarray  # (K,) radius
    soc_o: np.ndarray  # (K, d) offset
    lmis: list = field(default_factory=list)
    fixed: np.ndarray | None = None  # (n,) agents held at dx = 0 (their G columns are zero)

    @property
    def p(self) -> int:
        return self.n * self.d + 1

    def dims(self) -> dict:
        return {"l": self.lin_h.shape[0], "q": [self.d + 1] * self.soc_i.shape[0],
                "s": [lmi.c0.shape[0] for lmi in self.lmis]}

    def h(self) -> np.ndarray:
        soc = np.concatenate([self.soc_r[:, None], self.soc_o], axis=1).reshape(-1)
        return np.concatenate([self.lin_h, soc] + [lmi.c0.reshape(-1) for lmi in self.lmis])

    def _moves(self, dx: np.ndarray) -> np.ndarray:
        """(K, d): what each cone's vector part holds (dx_i - dx_j)."""
        out = dx[self.soc_i].copy()
        pair = self.soc_j >= 0
        out[pair] -= dx[self.soc_j[pair]]
        return out

    def apply(self, x: np.ndarray) -> np.ndarray:
        """G x as one cone vector."""
        dx, t = x[:-1].reshape(self.n, self.d), x[-1]
        soc = np.concatenate([np.zeros((self.soc_i.shape[0], 1)), -self._moves(dx)], axis=1).reshape(-1)
        parts = [self.lin_g @ x, soc]
        for lmi in self.lmis:
            mat = -_laplacian_of(lmi, dx, self.n)
            if lmi.has_t:
                mat[np.diag_indices_from(mat)] += t
            parts.append(mat.reshape(-1))
        return np.concatenate(parts)

    def apply_t(self, z: np.ndarray) -> np.ndarray:
        """G^T z (z a cone vector; PSD parts read from their lower triangles)."""
        ml, K, d = self.lin_h.shape[0], self.soc_i.shape[0], self.d
        out = self.lin_g.T @ z[:ml]
        z1 = z[ml: ml + K * (d + 1)].reshape(K, d + 1)[:, 1:]
        grad = np.zeros((self.n, d))
        np.add.at(grad, self.soc_i, -z1)
        pair = self.soc_j >= 0
        np.add.at(grad, self.soc_j[pair], z1[pair])
        pos = ml + K * (d + 1)
        for lmi in self.lmis:
            size = lmi.c0.shape[0]
            low = np.tril(z[pos: pos + size * size].reshape(size, size).T)
            Z = low + np.tril(low, -1).T
            grad -= _edge_forms(lmi, Z, self.n)
            if lmi.has_t:
                out[-1] += np.trace(Z)
            pos += size * size
        out[:-1] += grad.reshape(-1)
        return out

    def kkt(self, W):
        """CVXOPT's kktsolver: factor H = G^T W^-1 W^-T G, return solve(x, y, z)."""
        from cvxopt import matrix, misc

        from scipy.linalg import LinAlgError, cho_factor, cho_solve

        H = self._schur(W)
        try:
            chol = cho_factor(H, lower=True, check_finite=False)
        except LinAlgError:
            chol = cho_factor(H + 1e-12 * max(np.trace(H) / H.shape[0], 1.0) * np.eye(H.shape[0]), lower=True)

        def solve(x, y, z):
            misc.scale(z, W, trans="T", inverse="I")  # z := W^-T bz
            w = matrix(z)
            misc.scale(w, W, inverse="I")  # w := W^-1 W^-T bz
            rhs = np.array(x).reshape(-1) + self.apply_t(np.array(w).reshape(-1))
            ux = cho_solve(chol, rhs, check_finite=False)
            gu = matrix(self.apply(ux))
            misc.scale(gu, W, trans="T", inverse="I")
            z[:] = gu - z
            x[:] = matrix(ux)

        return solve

    def _schur(self, W) -> np.ndarray:
        """H from CVXOPT's scaling W (see schur)."""
        v = np.array([np.array(vk).reshape(-1) for vk in W["v"]]) if W["v"] else np.zeros((0, self.d + 1))
        beta = np.array(W["beta"], dtype=float)
        jv = v.copy()
        jv[:, 1:] *= -1.0
        J = np.diag(np.r_[1.0, -np.ones(self.d)])
        winv = (2.0 * jv[:, :, None] * jv[:, None, :] - J) / beta[:, None, None]
        B = np.einsum("kab,kbc->kac", winv, winv)[:, 1:, 1:]
        rti = [np.array(r) for r in W["rti"]]
        return self.schur(np.array(W["di"]).reshape(-1) ** 2, B, [R @ R.T for R in rti])

    def schur(self, lin_w: np.ndarray, soc_b: np.ndarray, P: list) -> np.ndarray:
        """H = G^T (W^T W)^-1 G: lin_w (ml,) the diagonal of (W^T W)^-1 on the linear rows,
        soc_b (K, d, d) the vector parts of W_k^-2 per cone, P the PSD scalings (u -> P u P)."""
        H = (self.lin_g.T * lin_w) @ self.lin_g
        H[:-1, :-1] += self._soc_schur(soc_b)
        if self.fixed is not None:  # zero columns: H = I there, so their dx stays 0
            cols = np.flatnonzero(np.repeat(self.fixed, self.d))
            H[cols, cols] += 1.0
        for lmi, Pk in zip(self.lmis, P):
            hx, ht, htt = (_vis_schur if lmi.kind == "vis" else _net_schur)(lmi, Pk, self.n)
            H[:-1, :-1] += hx
            if lmi.has_t:
                H[:-1, -1] -= ht
                H[-1, :-1] -= ht
                H[-1, -1] += htt
        return 0.5 * (H + H.T)

    def _soc_schur(self, B: np.ndarray) -> np.ndarray:
        """sum over cones of S_k^T B_k S_k, S_k x = dx_i - dx_j (B_k = (W_k^-2)[1:, 1:])."""
        n, d = self.n, self.d
        pair = self.soc_j >= 0
        i, j = self.soc_i, self.soc_j[pair]
        ip, Bf, Bp = i[pair], B.reshape(-1, d * d), B[pair].reshape(-1, d * d)
        idx = np.concatenate([i * (n + 1), j * (n + 1), ip * n + j, j * n + ip])
        w = np.concatenate([Bf, Bp, -Bp, -Bp])
        H4 = np.stack([np.bincount(idx, w[:, c], minlength=n * n) for c in range(d * d)], axis=1)
        H4 = H4.reshape(n, n, d, d)
        return H4.transpose(0, 2, 1, 3).reshape(n * d, n * d)


def _laplacian_of(lmi: Lmi, dx: np.ndarray, n: int) -> np.ndarray:
    """sum_(a,k) dx[a, k] F_(a,k): the Laplacian of the edge weights g . dx."""
    if lmi.kind == "vis":
        w = np.einsum("ajk,ak->aj", lmi.g, dx)
        m = w.shape[1]
        out = np.zeros((n + m, n + m))
        out[:n, n:], out[n:, :n] = -w, -w.T
        out[np.arange(n), np.arange(n)] = w.sum(axis=1)
        out[np.arange(n, n + m), np.arange(n, n + m)] = w.sum(axis=0)
        return out
    w = np.einsum("abk,ak->ab", lmi.g, dx)
    w = w + w.T  # edge (a, b) moves with g_ab . dx_a + g_ba . dx_b
    return np.diag(w.sum(axis=1)) - w


def _edge_forms(lmi: Lmi, Z: np.ndarray, n: int) -> np.ndarray:
    """(n, d): tr(F_(a,k) Z) = sum_e g_e,k beta_e^T Z beta_e."""
    zd = np.diag(Z)
    if lmi.kind == "vis":
        q = zd[:n, None] + zd[None, n:] - 2.0 * Z[:n, n:]
        return np.einsum("ajk,aj->ak", lmi.g, q)
    q = zd[:, None] + zd[None, :] - 2.0 * Z
    return np.einsum("abk,ab->ak", lmi.g, q)


def _vis_schur(lmi: Lmi, P: np.ndarray, n: int):
    """tr(F_i P F_j P) over the agent-target edges, from the squared forms E_jl[a, b] =
    (beta_aj^T P beta_bl)^2 = (P_ab - P_a,n+l - P_b,n+j + P_n+j,n+l)^2, one n x n array per
    pair of targets: H[(a, k), (b, q)] = sum_jl g[a, j, k] E_jl[a, b] g[b, l, q]."""
    g = lmi.g
    m, d = g.shape[1], g.shape[2]
    Paa, Pat, Ptt = P[:n, :n], P[:n, n:], P[n:, n:]
    H = np.zeros((d, d, n, n))  # [k, q, a, b]
    for j in range(m):
        base = Paa - Pat[:, j][None, :]
        M = np.zeros((d, n, n))  # sum_l E_jl g[b, l, q]
        for l in range(m):
            E = base - (Pat[:, l] - Ptt[j, l])[:, None]
            np.square(E, out=E)
            for q in range(d):
                M[q] += E * g[:, l, q][None, :]
        for k in range(d):
            H[k] += g[:, j, k][None, :, None] * M
    H = H.transpose(2, 0, 3, 1).reshape(n * d, n * d)
    P2 = P @ P
    p2d = np.diag(P2)
    forms = p2d[:n, None] + p2d[None, n:] - 2.0 * P2[:n, n:]  # beta_aj^T P^2 beta_aj
    ht = np.einsum("ajk,aj->ak", g, forms).reshape(-1)  # tr(F_i P^2) = -tr(F_i P F_t P)
    return H, ht, float(np.sum(P * P))


def _net_schur(lmi: Lmi, P: np.ndarray, n: int):
    """tr(F_(a,k) P F_(b,q) P), F_(a,k) = sum_c g[a, c, k] beta_ac beta_ac^T, expanded into
    n x n products: (P_ab - P_ad' - P_cb + P_cd')^2 summed with weights g[a, c, k] g[b, d', q]."""
    g, d = lmi.g, lmi.g.shape[2]
    Q = P * P
    s = g.sum(axis=1)  # (n, d)
    H = np.zeros((n, d, n, d))
    GP = [g[:, :, k] @ P for k in range(d)]
    GQ = [g[:, :, k] @ Q for k in range(d)]
    for k in range(d):
        Gk = g[:, :, k]
        for q in range(k, d):  # H[:, q, :, k] = H[:, k, :, q]^T
            Gq = g[:, :, q]
            PGq = GP[q].T  # P G_q^T (P symmetric)
            GkPGq = GP[k] @ Gq.T
            term = (Q * np.outer(s[:, k], s[:, q]) + s[:, k][:, None] * GQ[q].T + s[:, q][None, :] * GQ[k]
                    + GQ[k] @ Gq.T - 2.0 * P * (s[:, k][:, None] * PGq) - 2.0 * P * (s[:, q][None, :] * GP[k])
                    + 2.0 * P * GkPGq + 2.0 * GP[k] * PGq - 2.0 * (P * GP[k]) @ Gq.T - 2.0 * Gk @ (P * PGq))
            H[:, k, :, q] = term
            H[:, q, :, k] = term.T
    return H.reshape(n * d, n * d), None, 0.0


def blocks_from_values(shape, values: dict) -> Blocks:
    """The cone data of the step from the planner's Parameter values (see sdp_fast.py)."""
    n, m, d = shape.n, shape.m, shape.d
    p = n * d + 1
    lin_g, lin_h, lmis = [], [], []
    c = float(shape.agent_agent)
    b_cov = float(values["b_cov"])
    at = (values["f_at"], _stack(values, "g_at_", d))
    if shape.objective_tails:
        if b_cov > 0.5 * OFF:
            lmis.append(_vis_lmi(*at, c, b_cov, False))
        lmis.append(_vis_lmi(values["f_obj"], _stack(values, "g_obj_", d), c, 0.0, True))
    else:
        lmis.append(_vis_lmi(*at, c, 0.0, True))
        if b_cov > 0.5 * OFF:
            row = np.zeros(p)
            row[-1] = -1.0
            lin_g.append(row), lin_h.append(-b_cov)
    if shape.network and n > 1 and float(values.get("b_net", OFF)) > 0.5 * OFF:
        f, g = values["net_f"], _stack(values, "net_g_", d)
        lmis.append(Lmi("net", g, np.diag(f.sum(axis=1)) - f + 2.0 - float(values["b_net"]) * np.eye(n), False))
    _seen_rows(values, n, d, lin_g, lin_h)
    soc = _cones(values, n, m, d, lin_g, lin_h)
    G = np.array(lin_g).reshape(-1, p)
    return Blocks(n, m, d, G, np.array(lin_h, dtype=float), *soc, lmis=lmis)


def fix_agents(B: Blocks, fixed: np.ndarray) -> Blocks | None:
    """The program with dx_a = 0 for the agents in `fixed` ((n,) bool, e.g. speed 0: their step
    cone has no interior): their gradients and linear-row columns become 0, a pair cone with one
    fixed agent holds the other one alone, a cone of fixed agents only is a constant (left out;
    None when it is violated: then no step is feasible)."""
    lin_g = B.lin_g.copy()
    lin_g[:, :-1][:, np.repeat(fixed, B.d)] = 0.0
    i, j, r, o = B.soc_i, B.soc_j, B.soc_r, B.soc_o
    fi = fixed[i]
    fj = np.where(j >= 0, fixed[np.maximum(j, 0)], True)  # no second agent counts as fixed
    const = fi & fj
    if np.any(np.linalg.norm(o[const], axis=1) > r[const]):
        return None
    swap = fi & ~fj  # ||o + 0 - dx_j|| = ||-o + dx_j||
    i2, o2 = np.where(swap, j, i), np.where(swap[:, None], -o, o)
    j2 = np.where(fi | fj, -1, j)
    keep = ~const
    lmis = []
    for lmi in B.lmis:
        g = lmi.g.copy()
        g[fixed] = 0.0
        lmis.append(Lmi(lmi.kind, g, lmi.c0, lmi.has_t))
    return Blocks(B.n, B.m, B.d, lin_g, B.lin_h, i2[keep], j2[keep], r[keep], o2[keep], lmis=lmis,
                  fixed=np.asarray(fixed, dtype=bool))


def _stack(values: dict, prefix: str, d: int) -> np.ndarray:
    return np.stack([np.asarray(values[f"{prefix}{k}"], dtype=float) for k in range(d)], axis=-1)


def _vis_lmi(f: np.ndarray, g: np.ndarray, c: float, bound: float, has_t: bool) -> Lmi:
    n, m = f.shape
    w = np.zeros((n + m, n + m))
    w[:n, :n] = c * (1.0 - np.eye(n))
    w[:n, n:], w[n:, :n] = f, f.T
    c0 = np.diag(w.sum(axis=1)) - w + 2.0 - bound * np.eye(n + m)
    return Lmi("vis", np.asarray(g, dtype=float), c0, has_t)


def _seen_rows(values: dict, n: int, d: int, lin_g: list, lin_h: list) -> None:
    """sum_i (f_seen + g_seen . dx_i)_j >= b_seen_j where b_seen_j > OFF."""
    bound = values.get("b_seen")
    if bound is None:
        return
    g = _stack(values, "g_seen_", d) if "g_seen_0" in values else None
    for j in np.flatnonzero(np.asarray(bound) > 0.5 * OFF):
        row = np.zeros(n * d + 1)
        row[:-1] = -g[:, j, :].reshape(-1)
        lin_g.append(row), lin_h.append(float(values["f_seen"][:, j].sum() - bound[j]))


def _cones(values: dict, n: int, m: int, d: int, lin_g: list, lin_h: list):
    """Step cones, then the capped links and band pairs (uncapped rows never bind: left out)."""
    rho = np.asarray(values["rho"], dtype=float)
    ci, cj, cr, co = [np.arange(n)], [np.full(n, -1)], [rho], [np.zeros((n, d))]
    if "link_p" in values:
        i, j = np.triu_indices(n, 1)
        lp, cap = np.asarray(values["link_p"]), np.asarray(values["link_cap"])
        on = np.any(lp != 0.0, axis=1) | (cap < rho[i] + rho[j])
        ci.append(i[on]), cj.append(j[on]), cr.append(cap[on]), co.append(lp[on])
    if "band_p" in values:
        bp, low = np.asarray(values["band_p"]), np.asarray(values["band_low"])
        on = np.flatnonzero(np.any(bp != 0.0, axis=1) | (low > -0.5))
        agent = on // m
        ci.append(agent), cj.append(np.full(on.size, -1)), cr.append(np.asarray(values["band_cap"])[on])
        co.append(bp[on])
        for r, a in zip(on, agent):  # band_u . dx_a >= band_low
            row = np.zeros(n * d + 1)
            row[a * d: (a + 1) * d] = -np.asarray(values["band_u"])[r]
            lin_g.append(row), lin_h.append(-float(low[r]))
    return (np.concatenate(ci).astype(int), np.concatenate(cj).astype(int), np.concatenate(cr),
            np.concatenate(co))
