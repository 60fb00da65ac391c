"""A primal-dual interior point of our own for the SDP step's cone program (sdp_blocks.Blocks):

    minimise c^T x + 1/2 x^T P x   s.t.   G x + s = h,   s in R+^l x (Q^(d+1))^K x S+^N1 x ...

(c = B.c: -t, plus the soft collision rows' weights on their slacks; or min_motion's epigraphs;
P = B.quad, agent-diagonal, min_trace_covariance's linearised trace, usually none: then the
Newton system is CVXOPT's coneqp's, H = P + G^T (W^T W)^-1 G, and the costs carry 1/2 x^T P x).

Infeasible start (CVXOPT's least-squares point shifted into the cone, balanced as Mehrotra's),
NT scaling computed once per iteration (a PSD block: two Cholesky factors and one symmetric
eigendecomposition) and used for the predictor, the corrector and the step lengths (the
smallest eigenvalue of each scaled step against the diagonal lambda), Mehrotra's
predictor-corrector with separate primal and dual step lengths, and the Schur complement
H = G^T (W^T W)^-1 G from sdp_kkt.Kkt (the p = d n + 1 core variables and the extras that stay, one
Cholesky factor; the other extras eliminated). Cone vectors are
`Cone(l (ml,), q (K, d + 1), s (list of symmetric N x N))`; numpy and scipy only.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpotrf, dsyevr

from coordinator.solvers.outcome import STOP
from coordinator.solvers.sdp_blocks import Blocks
from coordinator.solvers.sdp_kkt import Kkt, RowSplit

STEP = 0.99  # fraction of the step to the boundary
# lambda from A = Lz^T Ls: "eigh" of A A^T (half an SVD's time) unless its eigenvalues spread
# beyond 1 / EIGH_MIN (then lambda_min^2 loses digits), else the SVD of A as CVXOPT does.
PSD_SCALING = "eigh"
# Rounds of iterative refinement of a Newton solve (_refined): REFINE[0] until the relative gap
# is below REFINE_GAP, REFINE[1] from there on (one more round costs ~3 % of an iteration).
REFINE, REFINE_GAP = (1, 3), 1e-5
# An iteration that breaks down (an iterate leaves the cone, the iteration limit) after an iterate
# met these tolerances (feasibility NEAR, and the gap NEAR_GAP absolute or relative) returns that
# iterate as "optimal_inaccurate" (Clarabel's "almost solved", whose own reduced tolerances are
# 5e-5 on the gap and 1e-4 on feasibility): the cost then agrees to ~NEAR_GAP relative. The
# trace LMIs' dual blocks stall the gap at 2e-7 .. 7e-7 relative on some steps at 150 agents
# (their smallest eigenvalues 1e-11 against 1 with the network LMI beside them), then leave
# the cone: NEAR_GAP = NEAR held those steps (the planner's hold, docs/perf/scenarios-150.md).
NEAR = 1e-7
NEAR_GAP = 1e-6
SEPARATE = True  # primal (x, s) and dual (z) step lengths of their own
# Halvings of a step whose end the scaling cannot take (a PSD block that rounding leaves not
# positive definite near the optimum, seen on the trace LMIs at relative gap 1.5e-7).
BACKTRACKS = 4
EIGH_MIN = 1e-10


class Cone(NamedTuple):
    l: np.ndarray
    q: np.ndarray
    s: list


def _dot(a: Cone, b: Cone) -> float:
    return float(a.l @ b.l + np.sum(a.q * b.q) + sum(np.sum(x * y) for x, y in zip(a.s, b.s)))


def _comb(a: Cone, ca: float, b: Cone, cb: float) -> Cone:
    """ca a + cb b."""
    return Cone(ca * a.l + cb * b.l, ca * a.q + cb * b.q, [ca * x + cb * y for x, y in zip(a.s, b.s)])


def _cholesky(a: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor (LAPACK directly: the wrappers cost more than the factor at N ~ 50)."""
    c, info = dpotrf(a, lower=1, clean=1)
    if info != 0:
        raise ArithmeticError("iterate left the cone")
    return c


def _scale(a: Cone, ca: float) -> Cone:
    return Cone(ca * a.l, ca * a.q, [ca * x for x in a.s])


def _identity(like: Cone) -> Cone:
    q = np.zeros_like(like.q)
    q[:, 0] = 1.0
    return Cone(np.ones_like(like.l), q, [np.eye(x.shape[0]) for x in like.s])


def _g(B: Blocks, x: np.ndarray) -> Cone:
    """G x."""
    return Cone(*B.g_parts(x))


def _gt(B: Blocks, z: Cone) -> np.ndarray:
    """G^T z (z's PSD parts symmetric)."""
    return B.gt_parts(z.l, z.q, z.s)


def _h(B: Blocks) -> Cone:
    return Cone(*B.h_parts())


def _soc_w(w0, w1, eta, u, inverse=False):
    """W u (W^-1 u) for NT scalings eta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]], u (K, d + 1)."""
    u0, u1 = u[:, 0], u[:, 1:]
    wu = np.sum(w1 * u1, axis=1)
    v1 = u1 + (wu / (1.0 + w0))[:, None] * w1
    if inverse:
        return np.concatenate([((w0 * u0 - wu) / eta)[:, None], (v1 - u0[:, None] * w1) / eta[:, None]], axis=1)
    return np.concatenate([(eta * (w0 * u0 + wu))[:, None], eta[:, None] * (v1 + u0[:, None] * w1)], axis=1)


class Scaling:
    """The NT scaling at (s, z): W z = W^-T s = lambda; lam_l (ml,), lam_q (K, d + 1), lam_s
    the eigenvalues of each PSD block's lambda (diagonal). PSD: W u = r^T u r, W^-1 u = rti u rti^T,
    W^-T u = rti^T u rti (rti = r^-T)."""

    def __init__(self, s: Cone, z: Cone) -> None:
        self.lw = np.sqrt(s.l / z.l)
        self.lam_l = np.sqrt(s.l * z.l)
        with np.errstate(invalid="ignore"):  # an iterate outside a cone: NaN, the ArithmeticError below
            ns = np.sqrt(s.q[:, 0] ** 2 - np.sum(s.q[:, 1:] ** 2, axis=1))
            nz = np.sqrt(z.q[:, 0] ** 2 - np.sum(z.q[:, 1:] ** 2, axis=1))
        if not (np.all(ns > 0) and np.all(nz > 0) and np.all(self.lam_l > 0)):
            raise ArithmeticError("iterate left the cone")
        sb, zb = s.q / ns[:, None], z.q / nz[:, None]
        g2 = 2.0 * np.sqrt(0.5 * (1.0 + np.sum(sb * zb, axis=1)))
        self.w0, self.w1 = (sb[:, 0] + zb[:, 0]) / g2, (sb[:, 1:] - zb[:, 1:]) / g2[:, None]
        self.eta = np.sqrt(ns / nz)
        self.lam_q = _soc_w(self.w0, self.w1, self.eta, z.q)
        self.rti, self.lam_s = [], []
        for S, Z in zip(s.s, z.s):
            ls, lz = _cholesky(S), _cholesky(Z)
            A = lz.T @ ls  # = U diag(lambda) V^T; rti = lz U lambda^-1/2 (r = rti^-T is not needed)
            ev, U = np.linalg.eigh(A @ A.T) if PSD_SCALING == "eigh" else (None, None)
            if ev is None or not ev[0] > EIGH_MIN * ev[-1]:  # squared: too ill-conditioned for eigh
                U, sv, _ = np.linalg.svd(A)
            else:
                sv = np.sqrt(ev)
            self.rti.append((lz @ U) * (1.0 / np.sqrt(sv)))
            self.lam_s.append(sv)
        self.lam = Cone(self.lam_l, self.lam_q, [np.diag(v) for v in self.lam_s])

    def winv(self, u: Cone) -> Cone:
        return Cone(u.l / self.lw, _soc_w(self.w0, self.w1, self.eta, u.q, inverse=True),
                    [r @ x @ r.T for r, x in zip(self.rti, u.s)])

    def winv_t(self, u: Cone) -> Cone:
        """W^-T u (W is symmetric on the linear and second-order parts)."""
        return Cone(u.l / self.lw, _soc_w(self.w0, self.w1, self.eta, u.q, inverse=True),
                    [r.T @ x @ r for r, x in zip(self.rti, u.s)])

    def schur_data(self):
        """(lin_w, soc_w, P) for sdp_kkt.Kkt: soc_w (K, d + 1, d + 1) = W_k^-2 per cone."""
        K, d1 = self.w1.shape[0], self.w1.shape[1] + 1
        cols = np.eye(d1)[None].repeat(K, axis=0)  # W^-1 column by column, (K, d1, d1)
        winv = np.stack([_soc_w(self.w0, self.w1, self.eta, cols[:, :, c], inverse=True) for c in range(d1)], axis=2)
        return 1.0 / self.lw**2, np.einsum("kab,kbc->kac", winv, winv), [r @ r.T for r in self.rti]

    def lam_squared(self) -> Cone:
        """lambda o lambda (diagonal on the PSD blocks: no products)."""
        q = self.lam_q
        q2 = np.concatenate([np.sum(q * q, axis=1)[:, None], 2.0 * q[:, :1] * q[:, 1:]], axis=1)
        return Cone(self.lam_l**2, q2, [np.diag(v * v) for v in self.lam_s])

    def jordan_solve(self, r: Cone) -> Cone:
        """u with lambda o u = r."""
        a0, a1, b0, b1 = self.lam_q[:, 0], self.lam_q[:, 1:], r.q[:, 0], r.q[:, 1:]
        u0 = (a0 * b0 - np.sum(a1 * b1, axis=1)) / (a0 * a0 - np.sum(a1 * a1, axis=1))
        u1 = (b1 - u0[:, None] * a1) / a0[:, None]
        return Cone(r.l / self.lam_l, np.concatenate([u0[:, None], u1], axis=1),
                    [2.0 * x / (v[:, None] + v[None, :]) for v, x in zip(self.lam_s, r.s)])

    def max_step(self, u: Cone, cap: float = np.inf) -> float:
        """min(cap, largest a with lambda + a u in the cone). A PSD block where lambda + cap u is
        positive definite (one Cholesky factor) needs no eigenvalue."""
        steps = [cap]
        neg = u.l < 0
        if neg.any():
            steps.append(float(np.min(-self.lam_l[neg] / u.l[neg])))
        if u.q.shape[0]:
            lam = self.lam_q
            a = u.q[:, 0] ** 2 - np.sum(u.q[:, 1:] ** 2, axis=1)
            b = lam[:, 0] * u.q[:, 0] - np.sum(lam[:, 1:] * u.q[:, 1:], axis=1)
            c = lam[:, 0] ** 2 - np.sum(lam[:, 1:] ** 2, axis=1)  # f(a) = c + 2 b a + a a^2 > 0 at 0
            disc = b * b - a * c
            real = disc >= 0
            sq = np.sqrt(np.where(real, disc, 0.0))
            qq = -(b + np.where(b >= 0, sq, -sq))  # roots qq / a and c / qq
            with np.errstate(divide="ignore", invalid="ignore"):
                roots = np.concatenate([np.where(real, qq / a, np.inf), np.where(real, c / qq, np.inf)])
            roots = roots[np.isfinite(roots) & (roots > 0)]
            if roots.size:  # the first zero of f is where the path leaves the cone
                steps.append(float(roots.min()))
        for v, x in zip(self.lam_s, u.s):
            isq = 1.0 / np.sqrt(v)
            M = x * np.outer(isq, isq)
            if np.isfinite(cap):
                C = cap * M
                C.flat[:: C.shape[0] + 1] += 1.0
                if dpotrf(C, lower=1, clean=0, overwrite_a=1)[1] == 0:
                    continue
            w, _, _, _, info = dsyevr(M, compute_v=0, range="I", il=1, iu=1)
            if info != 0:
                raise ArithmeticError("dsyevr failed")
            low = w[0]
            if low < 0:
                steps.append(-1.0 / low)
        return min(steps)


def _jordan(a: Cone, b: Cone) -> Cone:
    q0 = np.sum(a.q * b.q, axis=1)
    q1 = a.q[:, :1] * b.q[:, 1:] + b.q[:, :1] * a.q[:, 1:]
    return Cone(a.l * b.l, np.concatenate([q0[:, None], q1], axis=1), [0.5 * (x @ y + y @ x) for x, y in zip(a.s, b.s)])


def _shift_into_cone(u: Cone) -> Cone:
    """u + (1 + a) e where a = -(smallest eigenvalue) >= 0 (CVXOPT's starting point)."""
    low = [np.inf]
    if u.l.size:
        low.append(float(u.l.min()))
    if u.q.shape[0]:
        low.append(float(np.min(u.q[:, 0] - np.linalg.norm(u.q[:, 1:], axis=1))))
    low += [float(np.linalg.eigvalsh(x)[0]) for x in u.s]
    a = -min(low)
    nrm = np.sqrt(_dot(u, u))
    if a >= -1e-8 * max(nrm, 1.0):
        return _comb(u, 1.0, _identity(u), 1.0 + a)
    return u


def _start(s: Cone, z: Cone):
    """CVXOPT's shift into the cone, then Mehrotra's balance: both shifted by half the gap over
    the other's trace (a few iterations fewer on the planner's steps)."""
    s, z = _shift_into_cone(s), _shift_into_cone(z)
    e, half = _identity(s), 0.5 * _dot(s, z)
    return _comb(s, 1.0, e, half / _dot(e, z)), _comb(z, 1.0, e, half / _dot(e, s))


def _refined(B: Blocks, W: Scaling, kkt: Kkt, r: np.ndarray, rounds: int) -> np.ndarray:
    """H^-1 r with `rounds` rounds of iterative refinement against H u = G^T W^-1 W^-T G u
    (+ u on the held agents' columns): the eliminated extras' Woodbury and the Schur
    complement lose digits near the optimum, where the weights of active and inactive rows
    part by 1e16 (measured: one round left the dual residual at 1e-7 on 1 of 120 steps)."""
    u = kkt.solve(r)
    cols = np.flatnonzero(np.repeat(B.fixed, B.d)) if B.fixed is not None else np.zeros(0, dtype=int)
    for _ in range(rounds):
        res = r - _gt(B, W.winv(W.winv_t(_g(B, u)))) - B.quad_x(u)
        res[cols] -= u[cols]
        u = u + kkt.solve(res)
    return u


def solve(B: Blocks, feastol: float = 1e-8, abstol: float = 1e-8, reltol: float = 1e-8, maxiters: int = 60,
          deadline: float | None = None):
    """(x, status, iterations): status "optimal", "optimal_inaccurate" (NEAR), or why not ("infeasible": G^T z ~ 0 with
    h^T z < 0, "maxiters", "time_limit": time.perf_counter() passed `deadline`, "error": a
    singular system or an iterate that left the cone); x is then the last iterate or None."""
    near: dict = {}
    try:
        x, status, it = _solve(B, feastol, abstol, reltol, maxiters, deadline, near)
    except (LinAlgError, ArithmeticError, ValueError):
        x, status, it = None, "error", near.get("it", 0)
    if status in ("error", "maxiters") and "x" in near:
        return near["x"], "optimal_inaccurate", near["it"]
    return x, status, it


class _Res(NamedTuple):
    """The residuals and costs of an iterate (pres, dres relative to max(1, |h|), max(1, |c|))."""

    rd: np.ndarray
    rp: Cone
    gap: float
    pcost: float
    dcost: float
    pres: float
    dres: float
    relgap: float
    gtz: np.ndarray  # G^T z
    hz: float  # -h^T z


def _residuals(B: Blocks, h: Cone, x: np.ndarray, s: Cone, z: Cone) -> _Res:
    c, px = B.c, B.quad_x(x)
    gtz = _gt(B, z)
    rd = gtz + c + px
    rp = _comb(_comb(_g(B, x), 1.0, s, 1.0), 1.0, h, -1.0)
    half = 0.5 * float(x @ px)  # the cost's quadratic part (0 without one)
    gap, pcost, dcost = _dot(s, z), float(c @ x) + half, -_dot(h, z) - half
    pres = np.sqrt(_dot(rp, rp)) / max(1.0, np.sqrt(_dot(h, h)))
    dres = float(np.linalg.norm(rd)) / max(1.0, float(np.linalg.norm(c)))
    relgap = gap / -pcost if pcost < 0 else (gap / dcost if dcost > 0 else np.inf)
    return _Res(rd, rp, gap, pcost, dcost, pres, dres, relgap, gtz, -_dot(h, z))


def _verdict(B: Blocks, r: _Res, feastol: float, abstol: float, reltol: float) -> str | None:
    """"optimal", "infeasible", "error" (not finite), or None: iterate on."""
    if not np.isfinite(r.gap + r.pres + r.dres):
        return "error"
    if r.pres <= feastol and r.dres <= feastol and (r.gap <= abstol or r.relgap <= reltol):
        return "optimal"
    if r.hz > 0 and float(np.linalg.norm(r.gtz)) <= feastol * r.hz:
        # z / (-h^T z) is a Farkas certificate to feastol: a feasible x would need |x| >= 1 / feastol
        return "infeasible"
    return None


def _solve(B: Blocks, feastol: float, abstol: float, reltol: float, maxiters: int, deadline: float | None,
           near: dict):
    split = RowSplit(B.lin, B.p + B.n_dense)
    h = _h(B)
    K = h.q.shape[0]
    kkt0 = Kkt(B, split, np.ones(h.l.size), np.broadcast_to(np.eye(B.d + 1), (K, B.d + 1, B.d + 1)),
               [np.eye(x.shape[0]) for x in h.s])
    x = kkt0.solve(_gt(B, h))
    s, z = _start(_comb(h, 1.0, _g(B, x), -1.0), _g(B, -kkt0.solve(B.c)))
    W = Scaling(s, z)
    for it in range(maxiters + 1):
        res = _residuals(B, h, x, s, z)
        status = _verdict(B, res, feastol, abstol, reltol)
        if status is not None:
            return x, status, it
        if res.pres <= NEAR and res.dres <= NEAR and min(res.gap, res.relgap) <= NEAR_GAP:
            near.update(x=x, it=it)
        if it == maxiters:
            break
        if deadline is not None and time.perf_counter() > deadline:
            return x, "time_limit", it
        if STOP.is_set():
            return x, "stopped", it
        x, s, z, W = _iterate(B, split, res, x, s, z, W)
    return x, "maxiters", maxiters


def _iterate(B: Blocks, split: RowSplit, res: _Res, x: np.ndarray, s: Cone, z: Cone, W: Scaling):
    """One Mehrotra predictor-corrector step from (x, s, z) with its scaling W: the next iterate
    and its scaling."""
    kkt = Kkt(B, split, *W.schur_data())
    lam, e = W.lam, _identity(s)
    mu = res.gap / sum([s.l.size, s.q.shape[0]] + [v.shape[0] for v in s.s])
    bz = _scale(res.rp, -1.0)
    pre_x = -res.rd + _gt(B, W.winv(W.winv_t(bz)))
    rounds = REFINE[res.relgap < REFINE_GAP]

    def direction(q: Cone):
        """(dx, ds, ds~, dz~) for G^T dz = -rd, G dx + ds = -rp, ds~ + dz~ = q (ds~ = W^-T ds, dz~ = W dz)."""
        dx = _refined(B, W, kkt, pre_x - _gt(B, W.winv(q)), rounds)
        ds = _comb(bz, 1.0, _g(B, dx), -1.0)
        g = W.winv_t(ds)
        return dx, ds, g, _comb(q, 1.0, g, -1.0)

    _, _, dsa, dza = direction(_scale(lam, -1.0))
    tp, td = W.max_step(dsa, 1.0), W.max_step(dza, 1.0)
    if not SEPARATE:
        tp = td = min(tp, td)
    gap_a = res.gap + tp * _dot(lam, dsa) + td * _dot(lam, dza) + tp * td * _dot(dsa, dza)
    sigma = min(1.0, max(0.0, gap_a / res.gap)) ** 3
    rc = _comb(_comb(e, sigma * mu, W.lam_squared(), -1.0), 1.0, _jordan(dsa, dza), -1.0)
    dx, ds, dst, dzt = direction(W.jordan_solve(rc))
    tp, td = min(1.0, STEP * W.max_step(dst, 1.0 / STEP)), min(1.0, STEP * W.max_step(dzt, 1.0 / STEP))
    if not SEPARATE:
        tp = td = min(tp, td)
    dz = W.winv(dzt)
    for back in range(BACKTRACKS + 1):  # a step that rounding takes out of a cone is shortened
        s2, z2 = _comb(s, 1.0, ds, tp), _comb(z, 1.0, dz, td)
        try:
            return x + tp * dx, s2, z2, Scaling(s2, z2)
        except ArithmeticError:
            if back == BACKTRACKS:
                raise
            tp, td = 0.5 * tp, 0.5 * td
    raise AssertionError("unreachable")
