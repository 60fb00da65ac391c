"""The LMI blocks of the SDP step in the shift form (DESIGN section 4): C0 + sum_i x_i F_i >= 0
with F_(a,k) the Laplacian of the edges at agent a weighted by their gradients g[a, :, k]
(visibility: edges a - (n + j) to the targets; network: edges a - b), and F_t = -I where the
bound is t. Here: the Laplacian of a step, the edge forms tr(F_(a,k) Z) (G^T), and the blocks
tr(F_i P F_j P) of the Schur complement, all from quadratic forms beta^T P beta' (no basis
matrix is ever formed). Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Lmi:
    kind: str  # "vis" (agents + targets), "net" (agents) or "star" (k-coverage combinations)
    g: np.ndarray  # (n, m, d) or (n, n, d) edge gradients; star: (n, d) the target's
    c0: np.ndarray  # (N, N) constant part
    has_t: bool
    inc: np.ndarray | None = None  # star: (q, n) combination matrix, leaf c weighs inc[c] @ w


def _star(leaf: np.ndarray) -> np.ndarray:
    """Laplacian of a star: leaves 0..q-1 joined to the centre q with weights `leaf`."""
    q = leaf.shape[0]
    out = np.zeros((q + 1, q + 1))
    out[np.arange(q), np.arange(q)] = leaf
    out[:q, q], out[q, :q], out[q, q] = -leaf, -leaf, leaf.sum()
    return out


def star_lmi(f: np.ndarray, g: np.ndarray, inc: np.ndarray, bound: float, has_t: bool) -> Lmi:
    """k-coverage by combinations (eq. 17) for one target: the star of the q combinations,
    leaf c weighing inc[c] @ (f + g dx), in the shift form (f (n,), g (n, d), inc (q, n))."""
    q = inc.shape[0]
    return Lmi("star", np.asarray(g, dtype=float), _star(inc @ f) + 2.0 - bound * np.eye(q + 1), has_t, inc)


def vis_lmi(f: np.ndarray, g: np.ndarray, c: float, bound: float, has_t: bool) -> Lmi:
    """L_V(f + g dx) + 2 11^T - b I >= 0 (b = bound, minus t when has_t); c the constant
    agent-agent weight."""
    n, m = f.shape
    w = np.zeros((n + m, n + m))
    w[:n, :n] = c * (1.0 - np.eye(n))
    w[:n, n:], w[n:, :n] = f, f.T
    c0 = np.diag(w.sum(axis=1)) - w + 2.0 - bound * np.eye(n + m)
    return Lmi("vis", np.asarray(g, dtype=float), c0, has_t)


def net_lmi(f: np.ndarray, g: np.ndarray, bound: float) -> Lmi:
    """L_N(f + g (dx_i - dx_j)) + 2 11^T - bound I >= 0 (f (n, n) symmetric, g (n, n, d))."""
    n = f.shape[0]
    return Lmi("net", np.asarray(g, dtype=float), np.diag(f.sum(axis=1)) - f + 2.0 - bound * np.eye(n), False)


def laplacian_of(lmi: Lmi, dx: np.ndarray, n: int) -> np.ndarray:
    """sum_(a,k) dx[a, k] F_(a,k): the Laplacian of the edge weights g . dx."""
    if lmi.kind == "star":
        return _star(lmi.inc @ np.einsum("ak,ak->a", lmi.g, dx))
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


def edge_forms(lmi: Lmi, Z: np.ndarray, n: int) -> np.ndarray:
    """(n, d): tr(F_(a,k) Z) = sum_e g_e,k beta_e^T Z beta_e."""
    zd = np.diag(Z)
    if lmi.kind == "star":
        q = zd.shape[0] - 1
        return lmi.g * (lmi.inc.T @ (zd[:q] + zd[q] - 2.0 * Z[:q, q]))[:, None]
    if lmi.kind == "vis":
        q = zd[:n, None] + zd[None, n:] - 2.0 * Z[:n, n:]
        return np.einsum("ajk,aj->ak", lmi.g, q)
    q = zd[:, None] + zd[None, :] - 2.0 * Z
    return np.einsum("abk,ab->ak", lmi.g, q)


def vis_schur(lmi: Lmi, P: np.ndarray, n: int):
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


def net_schur(lmi: Lmi, P: np.ndarray, n: int):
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



def star_schur(lmi: Lmi, P: np.ndarray, n: int):
    """tr(F_(a,k) P F_(b,l) P) = g[a, k] g[b, l] (inc^T E inc)[a, b], E[c, c'] = (beta_c^T P
    beta_c')^2 over the leaf edges beta_c = e_c - e_q."""
    q, g = lmi.inc.shape[0], lmi.g
    E = P[:q, :q] - P[:q, q][:, None] - P[q, :q][None, :] + P[q, q]
    A = lmi.inc.T @ (E * E) @ lmi.inc
    H = np.einsum("ak,ab,bl->akbl", g, A, g).reshape(n * g.shape[1], n * g.shape[1])
    P2 = P @ P
    p2d = np.diag(P2)
    ht = (g * (lmi.inc.T @ (p2d[:q] + p2d[q] - 2.0 * P2[:q, q]))[:, None]).reshape(-1)
    return H, ht, float(np.sum(P * P))


SCHUR = {"vis": vis_schur, "net": net_schur, "star": star_schur}
