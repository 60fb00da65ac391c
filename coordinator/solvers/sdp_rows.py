"""The SDP step's cone data (sdp_blocks.Blocks) from the planner's typed record (data.StepData):
what StepProblem builds for the SDP, with every pair set sparse and every row family added as
whole arrays (COO triplets), never row by row.

    maximise t (+ the soft collision rows' penalty); min_motion while tracking: minimise
    sum_a s_a with s_a >= ||dx_a|| (a cone whose first entry is the dense extra s_a, for every
    agent that can move), t free between b_cov and its metric; min_trace_covariance while
    tracking: the SOCP's grad . dx + 1/2 sum_a dx_a^T curv_a dx_a, the SDP's sum_j weight_j
    tr(T_j) with [[T_j, I], [I, J_j(dx)]] >= 0 (sdp_blocks.DenseLmi), t free likewise
    s.t. ||dx_i|| <= rho_i;  t <= the coverage metric (below), t >= b_cov
         k-coverage "sum_smallest" (no visibility LMI): per target j, with s_j = n - k_j + 1,
             t s_j <= s_j mu_j - sum_i z_ij - c_j y_j,  z_ij >= 0, z_ij >= mu_j - w_ij(dx),
             y_j >= 0, y_j >= mu_j     (sum_smallest(w, s) = max_mu s mu - sum_i max(0, mu - w_i))
           over the agents whose weight for j is not identically 0; the c_j others share y_j;
         k-coverage "combinations" (eq. 17, q = C(n, n - k + 1) <= MAX_STAR): per target the
           star LMI of its combinations >= t (sdp_lmi.star_lmi)
         else the visibility LMI(s) (max_lambda2_visibility: t bounds L_V; max_min_coverage:
           L_V >= b_cov and t <= the bi-nodal weights mean_i w_ij)
         the network LMI, link and band cones, seen rows, collision rows (hard, soft with slacks)

Rows or cones no step can make bind (a cone whose offset plus both step bounds stays inside,
a bound at OFF) are left out. Variables: x = (dx, t, mu (dense extras), z, y, slacks
(eliminated extras)). Pure numpy / scipy.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.sparse as sp

from coordinator.objectives import OBJECTIVES
from coordinator.solvers.data import StepData
from coordinator.solvers.outcome import OFF, is_on
from coordinator.solvers.sdp_blocks import Blocks, DenseLmi
from coordinator.solvers.sdp_lmi import net_lmi, star_lmi, vis_lmi

ELIM = 1 << 40  # column code of eliminated extra k: ELIM + k (resolved by RowSet.finish)
ASCENT = ("max_lambda2_visibility", "max_min_coverage")  # "maximise t" objectives
MOTION = "min_motion"  # sum_a ||dx_a|| while tracking, "maximise t" while acquiring
TRACE = "min_trace_covariance"  # the SOCP's linearised trace, the SDP's trace LMIs, while tracking
# An agent whose step bound is at most this is held at dx = 0 (sdp_step: its cone has no interior).
HELD = 1e-12
# The widest combination star (q = C(n, n - k + 1) leaves) the interior point takes; beyond,
# Clarabel (k = 2: q = n, so teams up to MAX_STAR agents).
MAX_STAR = 400


class RowSet:
    """Linear rows G_l x <= h_l collected as COO triplets over x = (dx, t, extras)."""

    def __init__(self, n: int, d: int) -> None:
        self.n, self.d, self.p = n, d, n * d + 1
        self.rows, self.cols, self.vals, self.h = [], [], [], []
        self.count = self.n_dense = self.n_elim = 0
        self.cost: list[tuple[np.ndarray, np.ndarray | float]] = []  # (column codes, their weights in c)
        self.maximise = True  # the cost -t; False: t is free (the objective's own cost only)

    def dx(self, agents: np.ndarray) -> np.ndarray:
        """(len, d) the columns of dx_a."""
        return np.asarray(agents)[:, None] * self.d + np.arange(self.d)[None, :]

    def new(self, k: int, dense: bool = False) -> np.ndarray:
        """k new extras' column codes."""
        if dense:
            self.n_dense += k
            return self.p + np.arange(self.n_dense - k, self.n_dense)
        self.n_elim += k
        return ELIM + np.arange(self.n_elim - k, self.n_elim)

    def add(self, cols: np.ndarray, vals: np.ndarray, h: np.ndarray) -> None:
        """Rows vals . x[cols] <= h: cols, vals (r, w) (w nonzeros per row), h (r,)."""
        cols, h = np.atleast_2d(cols), np.atleast_1d(np.asarray(h, dtype=float))
        vals = np.broadcast_to(vals, cols.shape)
        self.rows.append(np.repeat(np.arange(self.count, self.count + h.size), cols.shape[1]))
        self.cols.append(cols.reshape(-1)), self.vals.append(vals.reshape(-1)), self.h.append(h)
        self.count += h.size

    def finish(self) -> tuple:
        """(G_l csr (ml, nx), h_l, n_dense, n_elim, c)."""
        nx = self.p + self.n_dense + self.n_elim
        cat = (lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dtype=dt))
        cols = cat(self.cols, np.int64)
        cols = np.where(cols >= ELIM, cols - ELIM + self.p + self.n_dense, cols)
        G = sp.csr_matrix((cat(self.vals, float), (cat(self.rows, np.int64), cols)), shape=(self.count, nx))
        c = np.zeros(nx)
        c[self.p - 1] = -1.0 if self.maximise else 0.0
        for codes, weight in self.cost:
            c[np.where(codes >= ELIM, codes - ELIM + self.p + self.n_dense, codes)] = weight
        return G, cat(self.h, float), self.n_dense, self.n_elim, c


def supported(shape) -> bool:
    """Whether blocks_from_data builds this shape's program (else: Clarabel through cvxpy): the
    SDP, and the SOCP where it has an LMI (the network's) and its bi-nodal rows otherwise, for
    the "maximise t" objectives, min_motion and min_trace_covariance (the SOCP's linearised
    trace: a linear cost plus agent-diagonal quadratic terms; the SDP's trace LMIs: DenseLmi
    blocks)."""
    if shape.formulation not in ("sdp", "socp") or shape.objective not in ASCENT + (MOTION, TRACE):
        return False
    if shape.formulation == "socp" and shape.coverage_ks is None:
        return True
    if shape.coverage_ks is not None:
        if shape.coverage_method == "combinations":
            return all(1 <= k <= shape.n and math.comb(shape.n, shape.n - k + 1) <= MAX_STAR for k in shape.coverage_ks)
        return shape.coverage_method == "sum_smallest"
    return not isinstance(shape.agent_agent, str)  # the potential f_V^a is not in sdp_lmi


def blocks_from_data(shape, data: StepData) -> Blocks:
    """The cone data of the step (module docstring); ValueError for a shape it does not build."""
    if not supported(shape):
        raise ValueError(f"blocks_from_data: the SDP fast path does not build {shape}")
    n, d = data.n, data.d
    rows, lmis = RowSet(n, d), []
    t = rows.p - 1
    if shape.coverage_ks is not None and shape.coverage_method == "combinations":
        lmis += _combinations(data, shape.coverage_ks)
    elif shape.coverage_ks is not None:
        _sum_smallest(rows, data, np.asarray(shape.coverage_ks, dtype=int))
    elif shape.formulation == "socp":
        _binodal(rows, data)
    else:
        lmis += _visibility(rows, shape, data)
    if is_on(data.b_cov) and (shape.coverage_ks is not None or shape.formulation == "socp" or _bounds_t_below(shape)):
        rows.add(np.array([[t]]), -1.0, [-data.b_cov])
    net = data.network
    if net is not None and n > 1 and is_on(net.bound):
        lmis.append(net_lmi(net.weights.f, net.weights.g, net.bound))
    _seen(rows, data)
    _collision(rows, data)
    soc = _cones(rows, data)
    epi, dense, quad = None, [], None
    if shape.objective in (MOTION, TRACE) and not data.acquire:  # the objective's own cost, t free
        rows.maximise = False
        trace = data.trace if shape.objective == TRACE else None
        if shape.objective == MOTION:
            soc, epi = _motion(rows, data, soc)
        elif trace is not None and trace.lmi:
            dense = _trace_lmis(rows, trace)
        elif trace is not None:  # grad . dx + 1/2 sum_a dx_a^T curv_a dx_a
            rows.cost.append((np.arange(t), trace.grad.reshape(-1)))
            quad = np.asarray(trace.curv, dtype=float)
    G, h, n_dense, n_elim, c = rows.finish()
    return Blocks(n, data.m, d, G, h, *soc, lmis=lmis, n_dense=n_dense, n_elim=n_elim, c=c, soc_s=epi, quad=quad,
                  dense=dense)


def _trace_lmis(rows: RowSet, trace) -> list:
    """min_trace_covariance's trace LMIs (the SDP): per target [[T_j, I], [I, J_j(dx)]] >= 0 with
    J_j(dx) = j0_j + sum_(pairs p of j) sum_k dj_p[k] dx_(agent_p, k), T_j symmetric (its upper
    triangle: d (d + 1) / 2 dense extras), and their cost sum_j weight_j tr(T_j)."""
    m, d = trace.j0.shape[0], trace.j0.shape[1]
    r, cc = np.triu_indices(d)
    T = np.zeros((r.size, 2 * d, 2 * d))  # T's basis: E_rc + E_cr (E_rr on the diagonal)
    T[np.arange(r.size), r, cc] = 1.0
    T[np.arange(r.size), cc, r] = 1.0
    c0 = np.zeros((m, 2 * d, 2 * d))
    c0[:, :d, d:] = c0[:, d:, :d] = np.eye(d)
    c0[:, d:, d:] = trace.j0
    blocks = []
    for j in range(m):
        tj = rows.new(r.size, dense=True)
        pairs = np.flatnonzero(trace.target == j)
        F = np.zeros((pairs.size * d, 2 * d, 2 * d))  # dx_(agent_p, k): dj_p[k] in the J block
        F[:, d:, d:] = trace.dj[pairs].reshape(-1, d, d)
        cols = np.concatenate([rows.dx(trace.agent[pairs]).reshape(-1), tj])
        blocks.append(DenseLmi(cols.astype(np.int64), np.concatenate([F, T]), c0[j]))
        rows.cost.append((tj[r == cc], float(trace.weight[j])))
    return blocks


def _motion(rows: RowSet, data: StepData, soc: tuple) -> tuple:
    """min_motion's epigraph cones (s_a, dx_a), one per agent that can move (rho_a > HELD), after
    the other cones, and their cost sum_a s_a: (the cones' arrays, soc_s: -1 for the other cones,
    s_a's column for these)."""
    movers = np.flatnonzero(np.asarray(data.rho, dtype=float) > HELD)
    s = rows.new(movers.size, dense=True)
    rows.cost.append((s, 1.0))
    ci, cj, cr, co = soc
    epi = np.concatenate([np.full(ci.size, -1, dtype=np.int64), s.astype(np.int64)])
    return (np.concatenate([ci, movers]), np.concatenate([cj, np.full(movers.size, -1)]),
            np.concatenate([cr, np.zeros(movers.size)]), np.concatenate([co, np.zeros((movers.size, data.d))])), epi


def _t_is_lambda2(shape) -> bool:
    """t stands for lambda2(L_V) (objectives.OBJECTIVES' metric "visibility": every objective but
    max_min_coverage), else for the bi-nodal weights."""
    return OBJECTIVES[shape.objective].metric == "visibility"


def _bounds_t_below(shape) -> bool:
    """t >= b_cov is a row of its own: t bounds L_V itself (else b_cov bounds an LMI)."""
    return _t_is_lambda2(shape) and not shape.objective_tails


def _tails_lmi(shape, data: StepData) -> bool:
    """Two visibility LMIs: b_cov bounds the band weights', t the objective's (f_obj, g_obj)."""
    if not (shape.objective_tails and _t_is_lambda2(shape)):
        return False
    if data.obj is None:
        raise ValueError("blocks_from_data: the shape has objective_tails but the data no obj weights")
    return True


def _visibility(rows: RowSet, shape, data: StepData) -> list:
    """The visibility LMI(s) and, for max_min_coverage, t <= mean_i w_ij per target."""
    c, at = float(shape.agent_agent), data.at
    if _tails_lmi(shape, data):
        out = [vis_lmi(at.f, at.g, c, data.b_cov, False)] if is_on(data.b_cov) else []
        return out + [vis_lmi(data.obj.f, data.obj.g, c, 0.0, True)]
    if _t_is_lambda2(shape):
        return [vis_lmi(at.f, at.g, c, 0.0, True)]
    _binodal(rows, data)
    return [vis_lmi(at.f, at.g, c, data.b_cov, False)] if is_on(data.b_cov) else []


def _binodal(rows: RowSet, data: StepData) -> None:
    """t <= the bi-nodal weights mean_i w_ij (eq. 18-20), per target j:
    t - (1/n) sum_i g_ij . dx_i <= (1/n) sum_i f_ij."""
    n, m, at = data.n, data.m, data.at
    cols = np.concatenate([np.full((m, 1), rows.p - 1), np.tile(np.arange(n * data.d), (m, 1))], axis=1)
    vals = np.concatenate([np.ones((m, 1)), -at.g.transpose(1, 0, 2).reshape(m, -1) / n], axis=1)
    rows.add(cols, vals, at.f.sum(axis=0) / n)


def _sum_smallest(rows: RowSet, data: StepData, ks: np.ndarray) -> None:
    """t <= (1/s_j) sum_smallest(w_j(dx), s_j) per target (module docstring), O(active pairs)."""
    n, m, d = data.n, data.m, data.d
    f, g = data.at.f, data.at.g
    agent, target = np.nonzero((f != 0.0) | np.any(g != 0.0, axis=2))
    s = (n - ks + 1).astype(float)
    mu, z = rows.new(m, dense=True), rows.new(agent.size)
    rows.add(z[:, None], -1.0, np.zeros(agent.size))  # z >= 0
    cols = np.concatenate([mu[target][:, None], z[:, None], rows.dx(agent)], axis=1)  # mu - z - g.dx <= f
    vals = np.concatenate([np.ones((agent.size, 1)), -np.ones((agent.size, 1)), -g[agent, target]], axis=1)
    rows.add(cols, vals, f[agent, target])
    shared = n - np.bincount(target, minlength=m)  # c_j agents with weight 0 for j
    tj = np.flatnonzero(shared > 0)
    y = rows.new(tj.size)
    rows.add(y[:, None], -1.0, np.zeros(tj.size))  # y >= 0
    rows.add(np.stack([mu[tj], y], axis=1), np.array([1.0, -1.0]), np.zeros(tj.size))  # y >= mu
    for j in range(m):  # t - mu_j + (1/s_j)(sum_i z_ij + c_j y_j) <= 0: the few dense rows
        zj, yj = z[target == j], y[tj == j]
        cols = np.concatenate([[rows.p - 1, mu[j]], zj, yj])
        vals = np.concatenate([[1.0, -1.0], np.full(zj.size, 1.0 / s[j]), np.full(yj.size, shared[j] / s[j])])
        rows.add(cols[None, :], vals[None, :], [0.0])


def _combinations(data: StepData, ks) -> list:
    """k-coverage by combinations (eq. 17): per target the star LMI of its combinations >= t."""
    return [star_lmi(data.at.f[:, j], data.at.g[:, j, :], _combination_matrix(data.n, int(k)), 0.0, True)
            for j, k in enumerate(ks)]


@functools.lru_cache(maxsize=16)
def _combination_matrix(n: int, k: int) -> np.ndarray:
    from coordinator.graph import combination_matrix

    out = combination_matrix(n, k)
    out.flags.writeable = False
    return out


def _seen(rows: RowSet, data: StepData) -> None:
    """sum_i (f_seen + g_seen . dx_i)_j >= b_seen_j for the targets with a seen row."""
    js = data.seen_rows()
    if js.size == 0:
        return
    g = data.seen.g[:, js, :].transpose(1, 0, 2).reshape(js.size, -1)
    rows.add(np.tile(np.arange(data.n * data.d), (js.size, 1)), -g,
             data.seen.f[:, js].sum(axis=0) - np.asarray(data.b_seen)[js])


def _collision(rows: RowSet, data: StepData) -> None:
    """u . (dx_i - dx_j) >= rhs (hard); u . (dx_i - dx_j) + s >= push, s >= 0, cost w_sep s (soft)."""
    c = data.collision
    if c is None or c.size == 0:
        return
    cols = np.concatenate([rows.dx(c.i), rows.dx(c.j)], axis=1)
    vals = np.concatenate([-c.u, c.u], axis=1)
    rows.add(cols, vals, -np.asarray(c.rhs, dtype=float))
    if not data.pushing:
        return
    on = np.flatnonzero(np.asarray(c.push) > 0.5 * OFF)
    slack = rows.new(on.size)
    rows.add(slack[:, None], -1.0, np.zeros(on.size))
    rows.add(np.concatenate([cols[on], slack[:, None]], axis=1),
             np.concatenate([vals[on], -np.ones((on.size, 1))], axis=1), -np.asarray(c.push)[on])
    rows.cost.append((slack, float(c.w_sep)))


def _cones(rows: RowSet, data: StepData) -> tuple:
    """Step cones, then the link and band cones that a step can make bind, and the band rows."""
    n, d, rho = data.n, data.d, np.asarray(data.rho, dtype=float)
    ci, cj, cr, co = [np.arange(n)], [np.full(n, -1)], [rho], [np.zeros((n, d))]
    if data.links is not None and data.links.size:
        L = data.links
        on = np.linalg.norm(L.p, axis=1) + rho[L.i] + rho[L.j] > L.cap
        ci.append(L.i[on]), cj.append(L.j[on]), cr.append(L.cap[on]), co.append(L.p[on])
    if data.band is not None and data.band.size:
        b = data.band
        on = np.linalg.norm(b.p, axis=1) + rho[b.agent] > b.cap
        ci.append(b.agent[on]), cj.append(np.full(int(on.sum()), -1)), cr.append(b.cap[on]), co.append(b.p[on])
        low = b.low > -rho[b.agent]  # u . dx_a >= low: -u . dx_a <= -low
        rows.add(rows.dx(b.agent[low]), -b.u[low], -b.low[low])
    return (np.concatenate(ci).astype(int), np.concatenate(cj).astype(int), np.concatenate(cr).astype(float),
            np.concatenate(co).astype(float))
