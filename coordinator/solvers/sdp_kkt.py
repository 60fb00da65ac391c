"""The Newton system of the SDP step's interior point: H u = r with H = P + G^T (W^T W)^-1 G
(P the cost's quadratic part, Blocks.quad, agent-diagonal; usually none) over
x = (y, z), y the p = n d + 1 core variables and the dense extras (sdp_blocks.Blocks), z the
eliminated extras.

The cones and LMIs hold y only (Blocks.core_schur). The linear rows are split once per program:
"sparse" rows hold at most one z, "dense" rows (a few: k-coverage's per-target rows) hold many.
With row weights w (the diagonal of (W^T W)^-1 on the linear rows):

    H_yy = core + A_sy^T W_s A_sy + P_y P_y^T,   H_yz = Bm + P_y P_z^T,   H_zz = D + P_z P_z^T

where Bm = A_sy^T W_s A_sz (sparse), D = diag(A_sz^T W_s A_sz) (diagonal: one z per sparse row)
and P = A_d^T W_d^1/2 (one column per dense row). Eliminating z (Woodbury on H_zz, M = I + R,
R = P_z^T D^-1 P_z, Q = Bm D^-1 P_z) leaves the dense Schur complement

    S = core + A_sy^T W_s A_sy - Bm D^-1 Bm^T + (P_y - Q) M^-1 (P_y - Q)^T

(every term positive semidefinite but the elimination's own), one Cholesky factor of size
p + n_dense; the z part of a solve is then diagonal plus rank (dense rows). Without extras
the dense rows join H_yy directly.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import LinAlgError, cho_factor, cho_solve


class RowSplit:
    """The linear rows of a program split by how many eliminated extras they hold."""

    def __init__(self, lin: sp.csr_matrix, py: int) -> None:
        lin = sp.csr_matrix(lin)
        nz = np.diff(lin[:, py:].tocsr().indptr)
        self.dense = np.flatnonzero(nz > 1)
        self.sparse = np.flatnonzero(nz <= 1)
        s, d = lin[self.sparse], lin[self.dense]
        self.sy, self.sz = s[:, :py].tocsc(), s[:, py:].tocsc()
        self.dy, self.dz = d[:, :py].toarray(), d[:, py:].toarray()
        self.sz2 = self.sz.multiply(self.sz).T.tocsr()  # (ez, rows): D = sz2 @ w_s
        self.py, self.ez = py, lin.shape[1] - py


def factor(H: np.ndarray):
    try:
        return cho_factor(H, lower=True, check_finite=False)
    except LinAlgError:
        reg = 1e-12 * max(float(np.trace(H)) / H.shape[0], 1.0)
        return cho_factor(H + reg * np.eye(H.shape[0]), lower=True, check_finite=False)


class Kkt:
    """H factored for the scaling (lin_w, soc_w, P) of Blocks B (soc_w (K, d + 1, d + 1): W_k^-2
    per cone); `solve(r)` returns H^-1 r."""

    def __init__(self, B, split: RowSplit, lin_w: np.ndarray, soc_w: np.ndarray, P: list) -> None:
        self.split = sp_ = split
        py = sp_.py
        H = np.zeros((py, py))
        H[: B.p, : B.p] = B.core_schur(soc_w[:, 1:, 1:], P)
        B.epigraph_schur(H, soc_w)
        B.dense_schur(H, P[len(B.lmis):])
        B.add_quad(H)  # the cost's quadratic part: H = P + G^T (W^T W)^-1 G
        ws, wd = lin_w[sp_.sparse], lin_w[sp_.dense]
        H += (sp_.sy.T @ sp.diags(ws) @ sp_.sy).toarray()
        Py = sp_.dy.T * np.sqrt(wd)
        if sp_.ez == 0:
            self.chol = factor(0.5 * (H + H.T) + Py @ Py.T)
            return
        D = sp_.sz2 @ ws
        if not np.all(D > 0.0):
            raise ArithmeticError("an eliminated variable has no row of its own")
        self.dinv, self.Pz, self.Py = 1.0 / D, sp_.dz.T * np.sqrt(wd), Py
        self.Bm = (sp_.sy.T @ sp.diags(ws) @ sp_.sz).tocsr()
        DPz = self.dinv[:, None] * self.Pz
        self.minv = np.linalg.inv(np.eye(wd.size) + self.Pz.T @ DPz)
        V = Py - self.Bm @ DPz
        H -= (self.Bm @ sp.diags(self.dinv) @ self.Bm.T).toarray()
        H += V @ self.minv @ V.T
        self.chol = factor(0.5 * (H + H.T))

    def _zinv(self, v: np.ndarray) -> np.ndarray:
        """H_zz^-1 v (Woodbury)."""
        dv = self.dinv * v
        return dv - self.dinv * (self.Pz @ (self.minv @ (self.Pz.T @ dv)))

    def solve(self, r: np.ndarray) -> np.ndarray:
        py = self.split.py
        if self.split.ez == 0:
            return cho_solve(self.chol, r, check_finite=False)
        ry, rz = r[:py], r[py:]
        zr = self._zinv(rz)
        y = cho_solve(self.chol, ry - self.Bm @ zr - self.Py @ (self.Pz.T @ zr), check_finite=False)
        z = self._zinv(rz - self.Bm.T @ y - self.Pz @ (self.Py.T @ y))
        return np.concatenate([y, z])
