"""The cone data of the SDP step for sdp_step.py: G x + s = h, s in (linear rows) x (second-order
cones of size d + 1) x (PSD cones), minimise c^T x (+ a quadratic part, below).

minimise c^T x + 1/2 sum_a dx_a^T quad_a dx_a (quad: min_trace_covariance's agent-diagonal
Gauss-Newton blocks, else none).

x = (dx (n d, agent-major), t, extras): the first p = n d + 1 entries are the step and the
epigraph variable, which every kind of block may hold; the extras (k-coverage's auxiliaries,
the soft collision rows' slacks) appear in linear rows only, but for the motion epigraphs
(min_motion: s_a >= ||dx_a||, the first entry of a cone). Of the extras, the first `n_dense`
stay in the Schur complement (the epigraphs among them); the other `n_elim` are eliminated from
it (sdp_kkt.py): every linear row holds at most one of them, except a few "dense" rows (at most
a handful per target).

The linear rows are one sparse matrix (scipy CSR); the cones hold (radius, dx_i + offset)
(soc_j = -1) or (radius, dx_i - dx_j + offset), or (s_a, dx_a) where soc_s names the column of
s_a (radius and offset 0); the LMIs are sdp_lmi.Lmi. The Schur complement's part of the cones
and LMIs over the p core variables is `core_schur`, the epigraphs' part `epigraph_schur`, the
linear rows' part is sdp_kkt's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from coordinator.solvers.sdp_lmi import SCHUR, Lmi, edge_forms, laplacian_of


@dataclass
class DenseLmi:
    """A small PSD block with its basis matrices written out: c0 + sum_c x[cols[c]] F[c] >= 0
    (cols (q,) columns of x, each once: dx entries or dense extras; F (q, N, N) symmetric;
    c0 (N, N)); min_trace_covariance's [[T_j, I], [I, J_j(dx)]] (2d x 2d) per target."""

    cols: np.ndarray
    F: np.ndarray
    c0: np.ndarray

    def schur(self, P: np.ndarray) -> np.ndarray:
        """(q, q): tr(F_a P F_b P), the block's part of H over its columns."""
        M = np.einsum("ij,cjk,kl->cil", P, self.F, P)
        return M.reshape(M.shape[0], -1) @ self.F.reshape(self.F.shape[0], -1).T


@dataclass
class Blocks:
    n: int
    m: int
    d: int
    lin: sp.csr_matrix  # (ml, nx) rows of G
    lin_h: np.ndarray  # (ml,)
    soc_i: np.ndarray  # (K,) agent of each cone; the cone holds dx_i - dx_j (j = -1: dx_i)
    soc_j: np.ndarray
    soc_r: np.ndarray  # (K,) radius
    soc_o: np.ndarray  # (K, d) offset
    lmis: list = field(default_factory=list)
    fixed: np.ndarray | None = None  # (n,) agents held at dx = 0 (their G columns are zero)
    n_dense: int = 0
    n_elim: int = 0
    c: np.ndarray | None = None  # (nx,) the objective; None: maximise t
    soc_s: np.ndarray | None = None  # (K,) the column of a cone's first entry (a dense extra), -1: its radius
    quad: np.ndarray | None = None  # (n, d, d) PSD: the cost's 1/2 sum_a dx_a^T quad_a dx_a (None: a linear cost)
    dense: list = field(default_factory=list)  # DenseLmi blocks, after the LMIs

    def __post_init__(self) -> None:
        self.lin = sp.csr_matrix(self.lin, shape=(self.lin_h.shape[0], self.nx))
        if self.soc_s is None:
            self.soc_s = np.full(self.soc_i.shape[0], -1, dtype=np.int64)
        self.epi = np.flatnonzero(self.soc_s >= 0)  # the cones with a variable first entry
        if self.c is None:
            self.c = np.zeros(self.nx)
            self.c[self.p - 1] = -1.0

    @property
    def p(self) -> int:
        return self.n * self.d + 1

    @property
    def nx(self) -> int:
        return self.p + self.n_dense + self.n_elim

    def dims(self) -> dict:
        return {"l": self.lin_h.shape[0], "q": [self.d + 1] * self.soc_i.shape[0],
                "s": [lmi.c0.shape[0] for lmi in self.lmis + self.dense]}

    def h_parts(self) -> tuple:
        return (self.lin_h.copy(), np.concatenate([self.soc_r[:, None], self.soc_o], axis=1),
                [lmi.c0.copy() for lmi in self.lmis + self.dense])

    def quad_x(self, x: np.ndarray) -> np.ndarray:
        """P x for the cost's quadratic part (zeros without one)."""
        out = np.zeros(x.shape[0])
        if self.quad is not None:
            dx = x[: self.p - 1].reshape(self.n, self.d)
            out[: self.p - 1] = np.einsum("akl,al->ak", self.quad, dx).reshape(-1)
        return out

    def add_quad(self, H: np.ndarray) -> None:
        """H += P (agent-diagonal d x d blocks on the dx columns), in place."""
        if self.quad is None:
            return
        d = self.d
        cols = np.arange(self.n)[:, None] * d + np.arange(d)
        H[cols[:, :, None], cols[:, None, :]] += self.quad

    def h(self) -> np.ndarray:
        return flatten(*self.h_parts())

    def moves(self, dx: np.ndarray) -> np.ndarray:
        """(K, d): what each cone's vector part holds (dx_i - dx_j)."""
        out = dx[self.soc_i].copy()
        pair = self.soc_j >= 0
        out[pair] -= dx[self.soc_j[pair]]
        return out

    def g_parts(self, x: np.ndarray) -> tuple:
        """G x as (linear (ml,), cones (K, d + 1), [PSD blocks])."""
        dx, t = x[: self.p - 1].reshape(self.n, self.d), x[self.p - 1]
        q = np.concatenate([np.zeros((self.soc_i.shape[0], 1)), -self.moves(dx)], axis=1)
        q[self.epi, 0] = -x[self.soc_s[self.epi]]
        mats = []
        for lmi in self.lmis:
            mat = -laplacian_of(lmi, dx, self.n)
            if lmi.has_t:
                mat[np.diag_indices_from(mat)] += t
            mats.append(mat)
        mats += [-np.einsum("c,cij->ij", x[D.cols], D.F) for D in self.dense]
        return self.lin @ x, q, mats

    def gt_parts(self, zl: np.ndarray, zq: np.ndarray, zs: list) -> np.ndarray:
        """G^T z from its parts (PSD parts symmetric)."""
        out = self.lin.T @ zl
        np.add.at(out, self.soc_s[self.epi], -zq[self.epi, 0])
        z1 = zq[:, 1:]
        grad = np.zeros((self.n, self.d))
        np.add.at(grad, self.soc_i, -z1)
        pair = self.soc_j >= 0
        np.add.at(grad, self.soc_j[pair], z1[pair])
        for lmi, Z in zip(self.lmis, zs):
            grad -= edge_forms(lmi, Z, self.n)
            if lmi.has_t:
                out[self.p - 1] += np.trace(Z)
        out[: self.p - 1] += grad.reshape(-1)
        for D, Z in zip(self.dense, zs[len(self.lmis):]):
            out[D.cols] -= np.einsum("cij,ij->c", D.F, Z)
        return out

    def apply(self, x: np.ndarray) -> np.ndarray:
        """G x as one cone vector (CVXOPT's layout)."""
        return flatten(*self.g_parts(x))

    def apply_t(self, z: np.ndarray) -> np.ndarray:
        """G^T z (z a cone vector in CVXOPT's layout; PSD parts read from their lower triangles)."""
        ml, K, d = self.lin_h.shape[0], self.soc_i.shape[0], self.d
        mats, pos = [], ml + K * (d + 1)
        for lmi in self.lmis + self.dense:
            size = lmi.c0.shape[0]
            low = np.tril(z[pos: pos + size * size].reshape(size, size).T)
            mats.append(low + np.tril(low, -1).T)
            pos += size * size
        return self.gt_parts(z[:ml], z[ml: ml + K * (d + 1)].reshape(K, d + 1), mats)

    def core_schur(self, soc_b: np.ndarray, P: list) -> np.ndarray:
        """The cones' and LMIs' part of H = G^T (W^T W)^-1 G over the p core variables: soc_b
        (K, d, d) the vector parts of W_k^-2 per cone, P the PSD scalings (u -> P u P)."""
        p = self.p
        H = np.zeros((p, p))
        H[:-1, :-1] = self._soc_schur(soc_b)
        if self.fixed is not None:  # zero columns: H = I there, so their dx stays 0
            cols = np.flatnonzero(np.repeat(self.fixed, self.d))
            H[cols, cols] += 1.0
        for lmi, Pk in zip(self.lmis, P):
            hx, ht, htt = SCHUR[lmi.kind](lmi, Pk, self.n)
            H[:-1, :-1] += hx
            if lmi.has_t:
                H[:-1, -1] -= ht
                H[-1, :-1] -= ht
                H[-1, -1] += htt
        return H

    def epigraph_schur(self, H: np.ndarray, soc_w: np.ndarray) -> None:
        """Add the epigraph cones' terms in their first entry to H (py, py) in place: cone k holds
        (s, dx_i) with G_k x = -(x_s, dx_i), so G_k^T M_k G_k (M_k = W_k^-2 (K, d + 1, d + 1))
        adds M_k[0, 0] at (s, s) and M_k[0, 1:] between s and dx_i (the dx_i block is core_schur's)."""
        if not self.epi.size:
            return
        k, d = self.epi, self.d
        s, i = self.soc_s[k], self.soc_i[k]
        np.add.at(H, (s, s), soc_w[k, 0, 0])
        rows = np.repeat(s, d)
        cols = (i[:, None] * d + np.arange(d)).reshape(-1)
        cross = soc_w[k, 0, 1:].reshape(-1)
        np.add.at(H, (rows, cols), cross)
        np.add.at(H, (cols, rows), cross)

    def dense_schur(self, H: np.ndarray, P: list) -> None:
        """Add the DenseLmi blocks' terms to H (py, py) in place (P: their scalings, in order)."""
        for D, Pk in zip(self.dense, P):
            H[np.ix_(D.cols, D.cols)] += D.schur(Pk)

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


def flatten(l: np.ndarray, q: np.ndarray, s: list) -> np.ndarray:
    return np.concatenate([l, q.reshape(-1)] + [x.reshape(-1) for x in s])


def fix_agents(B: Blocks, fixed: np.ndarray) -> Blocks | None:
    """The program with dx_a = 0 for the agents in `fixed` ((n,) bool, e.g. speed 0: their step
    cone has no interior): their gradients and linear-row columns become 0, a pair cone with one
    fixed agent holds the other one alone, a cone of fixed agents only is a constant (left out;
    None when it is violated: then no step is feasible, and None for a motion epigraph of a fixed
    agent, which blocks_from_data never builds)."""
    keep_col = np.ones(B.nx)
    keep_col[: B.p - 1] = ~np.repeat(fixed, B.d)
    lin = B.lin @ sp.diags(keep_col)
    i, j, r, o = B.soc_i, B.soc_j, B.soc_r, B.soc_o
    fi = fixed[i]
    fj = np.where(j >= 0, fixed[np.maximum(j, 0)], True)  # no second agent counts as fixed
    if np.any(fi[B.epi]):  # blocks_from_data gives a held agent no epigraph (its motion is 0)
        return None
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
        lmis.append(Lmi(lmi.kind, g, lmi.c0, lmi.has_t, lmi.inc))
    dense = []
    for D in B.dense:  # a held agent's dx columns leave its blocks
        on = (D.cols >= B.p - 1) | ~fixed[np.minimum(D.cols, B.p - 2) // B.d]
        dense.append(DenseLmi(D.cols[on], D.F[on], D.c0))
    quad = None if B.quad is None else np.where(fixed[:, None, None], 0.0, B.quad)
    c = B.c * keep_col  # a held agent's dx is 0: no cost on it (its columns of H are I)
    return Blocks(B.n, B.m, B.d, lin, B.lin_h, i2[keep], j2[keep], r[keep], o2[keep], lmis=lmis,
                  fixed=np.asarray(fixed, dtype=bool), n_dense=B.n_dense, n_elim=B.n_elim, c=c,
                  soc_s=B.soc_s[keep], quad=quad, dense=dense)
