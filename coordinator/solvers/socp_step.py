"""The step as a sparse cone program for Clarabel's own API (coordinator.solvers.conic): every
combination without a network or visibility LMI — the SOCP (eq. 20), and the SDP with
k-coverage (sum_smallest, or combinations with k <= 2) and no network LMI — with collision
rows, pair cones (link caps, spanning-tree links), band caps and seen rows (the program of
coordinator.solvers.data, the same as StepProblem's).

Only agents that can matter get columns: those with a step bound > 0 and a gradient, or a
pair row or cone. The others keep dx = 0, which is an optimum of theirs (nothing in the
program pulls them). The size is O(n m + pairs); nothing is n x n.

k-coverage (sum_smallest): sum_smallest(v, s) = max_mu s mu - sum_i max(0, mu - v_i), so
t s <= s mu_j - c_j w_j - sum_{i in S_j} z_ij, z_ij >= 0, z_ij >= mu_j - v_ij(dx), w_j >= 0,
w_j >= mu_j, where S_j are the agents whose weight for target j is not identically 0 and the
c_j others (weight 0) share one w_j.

k-coverage (combinations, eq. 17, k <= 2): lambda2 of target j's star with leaves w_1..w_q (the
combinations' mean weights, affine in dx) is >= t iff diag(w - t) + (t / N) 11^T >= 0 (N = q + 1;
L - t (I - 11^T / N) in the basis (1, e_leaves)), iff diag(y) >= 0 on the complement of 1 with
y = (w_1 - t, .., w_q - t, t / N) (v = (u, -sum u)). Split the coordinates into two groups A, B:
min sum_A y_i v_i^2 over sum_A v_i = 1 is H_A = 1 / sum_A (1 / y_i), and diag(y) >= 0 there iff
it holds on A and on B and H_A + H_B >= 0. So a binary tree over y: each node's H <= H_a H_b /
(H_a + H_b) = H_a - H_a^2 / (H_a + H_b), concave where H_a + H_b > 0 and increasing in both (a
rotated cone, `_star`), the root H_a + H_b >= 0: exact, with q - 1 cones of size 3. The leaves
take S_j <= sum_i v_ij(dx) (one variable; the leaves only grow with it) and t_j >= t (one per
target: t stays in linear rows, so far crowds are still blocks). The tree pairs the leaves in a
reverse Cuthill-McKee order of the agents' pair rows (`_pair_order`), so its subtrees are pieces
of the crowd and the KKT system's factor stays sparse. k = 1: one leaf, the mean: t <= 2 S_j / n.
k >= 3 has C(n, k - 1) leaves (the agent pairs for k = 3): not built here.

min_trace_covariance (data.TraceCost, while tracking): the SOCP's "linearised trace" is the
cost grad . dx + 1/2 sum_i dx_i^T C_i dx_i (P's d x d blocks on the agents' columns); the SDP's
"trace LMIs" (with k-coverage by sum_smallest and no network LMI, the only SDP shape here) are
per target a PSD cone [[T_j, I], [I, J_j(dx)]] of size 2d with T_j's svec as variables and cost
sum_j weight_j tr(T_j).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from coordinator.solvers.conic import Program, svec
from coordinator.solvers.data import StepData
from coordinator.solvers.outcome import OFF, SolveOutcome
from coordinator.solvers.pairs import implied_rows

# Room for rounding when a k = 2 row L_j >= v_ij is judged unable to bind (_all_but_largest),
# relative to the weights (at most 1).
BIND_ROOM = 1e-9
OBJECTIVES = ("max_lambda2_visibility", "max_min_coverage", "min_motion", "min_trace_covariance")
TRACE = "min_trace_covariance"
# Agents whose weight moves for one target only take their best step outside the program where
# their pair rows allow (_Layout, "folded"); False: every pulled agent has columns (the tests'
# reference).
FOLD = True
# Agents that nothing pulls are held at dx = 0 where their pair rows allow, and those rows left
# out (_Layout, "held"); False: they keep their columns.
HOLD = True
# Collision rows an agent (of those in rows) from which the rows that two shorter ones imply are
# looked for and left out (_implied); 0: always (the tests), a large number: never.
IMPLIED_DENSITY = 4.0
# Each row is checked against this many of its end's shortest rows (pairs.implied_rows).
IMPLIED_NEAREST = 8


def eligible(shape) -> bool:
    """Whether the step of this ProblemShape is a cone program this module builds: no network
    LMI, no visibility LMI, combination stars only for k <= 2 (as second-order cones; the only
    PSD blocks are min_trace_covariance's small Schur LMIs)."""
    if shape.network or shape.objective not in OBJECTIVES:
        return False
    if shape.coverage_ks is not None:
        if shape.coverage_method == "combinations":  # k <= 2: the star's leaves are the agents (_star)
            return max(shape.coverage_ks) <= 2
        return shape.coverage_method == "sum_smallest"
    return shape.formulation == "socp"


class ConicStep:
    """The step of one team shape solved by Clarabel on a sparse program built every solve."""

    def __init__(self, shape) -> None:
        self.shape = shape

    def solve(self, data: StepData, solver: str, options: dict) -> SolveOutcome:
        start = time.perf_counter()
        layout = _Layout(data, self.shape)
        prog = layout.program
        t = prog.var(1)
        _objective(prog, layout, data, self.shape, t)
        _coverage(prog, layout, data, self.shape, t)
        _pairs(prog, layout, data)
        _steps(prog, layout, data)
        status, x, seconds = prog.solve(options)
        ms = 1e3 * (time.perf_counter() - start)
        if x is None:
            return SolveOutcome(status, None, None, ms, 1e3 * seconds)
        return SolveOutcome(status, layout.steps(x, data.rho), float(x[t]), ms, 1e3 * seconds)


class _Layout:
    """Which agents have columns, and where: col[i] = the first of agent i's d columns, -1
    for an agent whose step is not a variable: held at dx = 0 (nothing pulls it), or folded.

    Folded: under the cost -t, an agent whose weight moves for one target j only (and no seen
    row, band cap, soft collision row or objective term moves with it). Every coverage metric
    is nondecreasing in each weight v_ij = f_ij + g_ij . dx_i: the mean (the SOCP), the sum of
    the n - k + 1 smallest (sum_smallest), and for k = 2 the sum less the largest (raising
    the largest raises both). So raising v_ij to its top in the cone, dx_i = rho_i g_ij /
    ||g_ij||, keeps t feasible whatever the others do (the plain dual Newton folds the same
    agents into F), as long as its pair rows hold there (below): the agent has no columns, and
    its weight is a constant f_ij + rho_i ||g_ij|| in the rows (the target rows' right sides;
    k = 2's L_j >= v_ij, a bound on L_j). gain (n,) is rho_i ||g_ij|| on the agent's one target
    `target` (n,) (0 and -1 elsewhere).

    Held: an agent that nothing pulls (no coverage weight, seen row, band cap, soft collision
    row or objective term moves with it) changes the cost only through its pair rows, and dx = 0
    is an optimum of its own (for any of the costs here) as long as they hold there.

    Either takes its step when each of its pair rows and cones holds there for every step of
    the other end in its cone, or at the other end's step where that one is fixed too
    (`_fixed`: for u . (dx_i - dx_j) >= rhs with dx_i = s_i, u . s_i - rho_j ||u|| >= rhs;
    ||p + s_i|| + rho_j <= cap). Those rows are left out (`keep_collision`, `keep_links`). On a
    large team most agents are fixed: the ones on two targets, and the ones a neighbour could
    run into, stay. On huge-full's first steps ~700 of 1000 agents see no target; a third to a
    half of them are held, with as many of the collision rows."""

    def __init__(self, data: StepData, shape=None) -> None:
        n, d = data.n, data.d
        self.at_pull = np.any(data.at.g != 0.0, axis=2)  # (n, m): the coverage weights that move
        pulled = self.at_pull.any(axis=1)
        special = _pulled_otherwise(data)
        paired = np.zeros(n, dtype=bool)  # in a collision row or a pair cone
        for part in (data.links, data.collision):
            if part is not None and part.size:
                paired[part.i] = True
                paired[part.j] = True
        rho = np.asarray(data.rho, dtype=float)
        self.implied = _implied(data.collision, paired, rho)
        moving = (pulled | special | paired) & (rho > 0.0)
        self.gain, self.target = np.zeros(n), np.full(n, -1, dtype=np.int64)
        step = np.zeros((n, d))  # the candidates' steps: their best (folded) or 0 (held)
        cand = moving & ~pulled & ~special if HOLD else np.zeros(n, dtype=bool)
        if FOLD and shape is not None and _cost_is_t(data, shape):
            one = np.flatnonzero(moving & ~special & (self.at_pull.sum(axis=1) == 1))
            j = np.argmax(self.at_pull[one], axis=1)
            g = data.at.g[one, j]
            big = np.abs(g).max(axis=1)  # > 0: the agent pulls on j; the norm scaled (no underflow)
            unit = g / big[:, None]
            size = np.linalg.norm(unit, axis=1)
            step[one] = unit * (rho[one] / size)[:, None]
            self.target[one] = j
            self.gain[one] = rho[one] * big * size
            cand[one] = True
        fixed = _fixed(data, cand, step, rho, self.implied) if cand.any() else cand
        self.target[~fixed] = -1
        self.gain[~fixed] = 0.0
        fold, hold = fixed & pulled, fixed & ~pulled
        self.fixed = step[fold]  # the folded agents' steps
        self.held = np.flatnonzero(hold)
        self.keep_collision = self.keep_links = None  # None: every row and cone
        for name, part in (("keep_collision", data.collision), ("keep_links", data.links)):
            if part is not None and part.size and fixed.any():
                setattr(self, name, ~(fixed[part.i] | fixed[part.j]))
        if self.implied is not None:
            self.keep_collision = ~self.implied if self.keep_collision is None else self.keep_collision & ~self.implied
        self.folded = np.flatnonzero(fold)
        self.agents = np.flatnonzero(moving & ~fixed)
        self.program = Program()
        base = self.program.var(self.agents.size * d)
        self.col = np.full(n, -1, dtype=np.int64)
        self.col[self.agents] = base + d * np.arange(self.agents.size)
        self.d = d
        self._m = data.m

    def gain_on(self, agents: np.ndarray, targets) -> np.ndarray:
        """rho_i ||g_ij|| of these agents where they are folded on these targets, else 0."""
        return np.where(self.target[agents] == targets, self.gain[agents], 0.0)

    def target_gain(self, targets: np.ndarray) -> np.ndarray:
        """sum_i g_ij . dx_i over the folded agents, for these targets."""
        if not self.folded.size:
            return np.zeros(targets.size)
        total = np.bincount(self.target[self.folded], weights=self.gain[self.folded], minlength=self._m)
        return total[targets]

    def terms(self, agents: np.ndarray, coef: np.ndarray, rows: np.ndarray):
        """COO entries coef[r] . dx_{agents[r]} in rows[r] (coef (R, d)), for moving agents."""
        c = self.col[agents]
        on = c >= 0
        cols = (c[on, None] + np.arange(self.d)).reshape(-1)
        return np.repeat(rows[on], self.d), cols, coef[on].reshape(-1)

    def steps(self, x: np.ndarray, rho: np.ndarray) -> np.ndarray:
        """dx (n, d) from the solution, scaled back onto the step cones (solver tolerance)."""
        dx = np.zeros((self.col.shape[0], self.d))
        dx[self.agents] = x[self.col[self.agents, None] + np.arange(self.d)]
        dx[self.folded] = self.fixed
        norm = np.linalg.norm(dx, axis=1)
        scale = np.minimum(1.0, np.asarray(rho) / np.maximum(norm, 1e-300))
        return dx * scale[:, None]


def _pulled_otherwise(data: StepData) -> np.ndarray:
    """(n,) the agents whose step moves something besides their pair rows and coverage
    weights: a seen row, the objective's weights or its trace terms, a band cap, a soft
    collision row (its slack's cost)."""
    out = np.zeros(data.n, dtype=bool)
    if data.obj is not None:
        out |= np.any(data.obj.g != 0.0, axis=(1, 2))
    seen = data.seen_rows()
    if seen.size:
        out |= np.any(data.seen.g[:, seen] != 0.0, axis=(1, 2))
    if data.trace is not None:
        if data.trace.lmi:
            out[data.trace.agent[np.any(data.trace.dj != 0.0, axis=(1, 2, 3))]] = True
        else:
            out |= np.any(data.trace.grad != 0.0, axis=1)
    if data.band is not None and data.band.size:
        out[data.band.agent] = True
    if data.pushing:
        c = data.collision
        soft = c.push > 0.5 * OFF
        out[c.i[soft]] = True
        out[c.j[soft]] = True
    return out


def _implied(rows, paired: np.ndarray, rho: np.ndarray) -> np.ndarray | None:
    """(P,) the collision rows two shorter ones imply (pairs.implied_rows), or None where the
    rows are too few for any to be: fewer than IMPLIED_DENSITY rows an agent in them (a crowd
    at d_min spacing has 2-3, and none implied; one packed closer than the rows' reach, 10-25)."""
    if rows is None or rows.size < IMPLIED_DENSITY * max(int(paired.sum()), 1):
        return None
    implied = implied_rows(rows.i, rows.j, rows.u, rows.rhs, rho, nearest=IMPLIED_NEAREST)
    return implied if implied.any() else None


def _fixed(data: StepData, cand: np.ndarray, step: np.ndarray, rho: np.ndarray,
           implied: np.ndarray | None = None) -> np.ndarray:
    """(n,) the largest set within `cand` whose agents can take their `step` (n, d) whatever the
    free agents do (_Layout's docstring): start from all of them and drop, until none is dropped,
    each agent of a row or cone that can break, with both ends fixed (at their steps) or one
    (for some step of the free end in its cone). The room of 1e-12 is for rounding."""
    fixed = cand.copy()
    parts = []
    c = data.collision
    if c is not None and implied is not None:  # the rows the others imply hold where those do
        c = replace(c, i=c.i[~implied], j=c.j[~implied], u=c.u[~implied], rhs=c.rhs[~implied], push=None)
    if c is not None and c.size:  # u . (dx_i - dx_j) >= rhs
        reach = np.linalg.norm(c.u, axis=1) * (1.0 + 1e-12)
        ui = np.einsum("pk,pk->p", c.u, step[c.i])
        uj = np.einsum("pk,pk->p", c.u, step[c.j])
        both = ui - uj
        parts.append((c.i, c.j, both - 1e-12 * np.abs(both) >= c.rhs,
                      ui - 1e-12 * np.abs(ui) - rho[c.j] * reach >= c.rhs,
                      -uj - 1e-12 * np.abs(uj) - rho[c.i] * reach >= c.rhs))
    links = data.links
    if links is not None and links.size:  # ||p + dx_i - dx_j|| <= cap
        grow = 1.0 + 1e-12
        pi, pj = links.p + step[links.i], links.p - step[links.j]
        parts.append((links.i, links.j, np.linalg.norm(pi - step[links.j], axis=1) * grow <= links.cap,
                      (np.linalg.norm(pi, axis=1) + rho[links.j]) * grow <= links.cap,
                      (np.linalg.norm(pj, axis=1) + rho[links.i]) * grow <= links.cap))
    while fixed.any():
        drop = np.zeros(fixed.size, dtype=bool)
        for i, j, still, i_still, j_still in parts:
            fi, fj = fixed[i], fixed[j]
            both = fi & fj & ~still
            drop[i[both | (fi & ~fj & ~i_still)]] = True
            drop[j[both | (fj & ~fi & ~j_still)]] = True
        if not drop.any():
            break
        fixed &= ~drop
    return fixed


def _cost_is_t(data: StepData, shape) -> bool:
    """Whether the program's cost is -t (maximise t): acquiring, or an ascent objective."""
    return data.acquire or shape.objective not in ("min_motion", TRACE)


def _objective(prog: Program, layout: _Layout, data: StepData, shape, t: int) -> None:
    """Cost: -t (maximise t), sum_i ||dx_i|| (min_motion: epigraph cones), or min_trace_covariance's."""
    if _cost_is_t(data, shape):
        prog.maximise(t)
        return
    if shape.objective == TRACE:
        if data.trace is not None:
            (_trace_lmis if data.trace.lmi else _trace_cost)(prog, layout, data.trace)
        return
    k, d = layout.agents.size, layout.d
    s = prog.var(k)
    prog.cost(np.arange(s, s + k), 1.0)
    rows = np.arange(k) * (d + 1)
    cols = layout.col[layout.agents, None] + np.arange(d)
    r = np.concatenate([rows, (rows[:, None] + 1 + np.arange(d)).reshape(-1)])
    c = np.concatenate([s + np.arange(k), cols.reshape(-1)])
    prog.soc(d + 1, r, c, -np.ones(r.size), np.zeros(k * (d + 1)))


def _trace_cost(prog: Program, layout: _Layout, trace) -> None:
    """The linearised trace: grad . dx + 1/2 sum_i dx_i^T C_i dx_i on the moving agents."""
    a, d = layout.agents, layout.d
    cols = layout.col[a, None] + np.arange(d)  # (k, d)
    prog.cost(cols.reshape(-1), trace.grad[a].reshape(-1))
    r, c = np.triu_indices(d)
    prog.quadratic(cols[:, r].reshape(-1), cols[:, c].reshape(-1), trace.curv[a][:, r, c].reshape(-1))


def _trace_lmis(prog: Program, layout: _Layout, trace) -> None:
    """Per target [[T_j, I], [I, J_j(dx)]] in the PSD cone (svec rows), cost weight_j tr(T_j)."""
    m, d = trace.j0.shape[0], trace.j0.shape[1]
    tri = d * (d + 1) // 2
    rows, cols, scale = svec(2 * d)
    size = rows.size
    top = (rows < d) & (cols < d)  # T_j's entries, in svec order: T's own svec
    low = rows >= d  # the J block (rows <= cols, so cols >= d too)
    tcol = prog.var(m * tri)
    diag = np.flatnonzero(rows[top] == cols[top])
    prog.cost((tcol + np.arange(m)[:, None] * tri + diag).reshape(-1), np.repeat(trace.weight, d))
    b = np.zeros((m, size))
    b[:, (rows < d) & (cols >= d)] = np.where(rows[(rows < d) & (cols >= d)] == cols[(rows < d) & (cols >= d)] - d,
                                              np.sqrt(2.0), 0.0)
    ja, jb = rows[low] - d, cols[low] - d
    b[:, low] = trace.j0[:, ja, jb] * scale[low]
    # s = b - A x: T entries with A = -scale; J entries with A = -scale * dj[k] at agent's column k
    r_t = (np.arange(m)[:, None] * size + np.flatnonzero(top)).reshape(-1)
    c_t = (tcol + np.arange(m)[:, None] * tri + np.arange(tri)).reshape(-1)
    v_t = np.tile(-scale[top], m)
    lrows = np.flatnonzero(low)  # (L,)
    coef = trace.dj[:, :, ja, jb] * scale[low]  # (P, d_k, L)
    r_j, c_j, v_j = layout.terms(np.repeat(trace.agent, lrows.size),
                                 -coef.transpose(0, 2, 1).reshape(-1, d),
                                 (trace.target[:, None] * size + lrows).reshape(-1))
    prog.psd(2 * d, np.concatenate([r_t, r_j]), np.concatenate([c_t, c_j]), np.concatenate([v_t, v_j]), b.reshape(-1))


def _weights_rows(layout: _Layout, f: np.ndarray, g: np.ndarray, targets: np.ndarray, scale: float,
                  pull: np.ndarray | None = None):
    """COO of -scale * sum_i g_ij . dx_i in row r for target targets[r], and b = scale sum_i f_ij
    (pull: g's nonzero pattern (n, len(targets)) where the caller has it)."""
    sub = g[:, targets, :]
    agents, rows = np.nonzero(np.any(sub != 0.0, axis=2) if pull is None else pull)  # most agents see no target
    r, c, v = layout.terms(agents, -scale * sub[agents, rows], rows)
    return r, c, v, scale * f[:, targets].sum(axis=0)


def _coverage(prog: Program, layout: _Layout, data: StepData, shape, t: int) -> None:
    """t <= the metric; t >= b_cov when the guarantee is promised; seen rows."""
    m = data.m
    if shape.coverage_ks is not None and shape.coverage_method == "combinations":
        _combinations(prog, layout, data, shape.coverage_ks, t)
    elif shape.coverage_ks is not None:
        _sum_smallest(prog, layout, data, shape.coverage_ks, t)
    else:  # t <= (1/n) sum_i (f + g . dx_i)_j: b - A x >= 0 with A = [-g/n, +1 at t]
        r, c, v, b = _weights_rows(layout, data.at.f, data.at.g, np.arange(m), 1.0 / data.n, layout.at_pull)
        prog.nonneg(np.concatenate([r, np.arange(m)]), np.concatenate([c, np.full(m, t)]),
                    np.concatenate([v, np.ones(m)]), b + layout.target_gain(np.arange(m)) / data.n)
    if data.coverage_on:
        prog.nonneg(np.zeros(1), np.full(1, t), -np.ones(1), np.array([-float(data.b_cov)]))
    seen = data.seen_rows()
    if seen.size:
        r, c, v, b = _weights_rows(layout, data.seen.f, data.seen.g, seen, 1.0)
        prog.nonneg(r, c, v, b - np.asarray(data.b_seen)[seen])


def _sum_smallest(prog: Program, layout: _Layout, data: StepData, ks, t: int) -> None:
    """t (n - k_j + 1) <= sum_smallest(w_j(dx), n - k_j + 1) per target (module docstring)."""
    f, g, n = data.at.f, data.at.g, data.n
    ks = np.asarray(ks, dtype=int)
    two = np.flatnonzero(ks == 2)
    if two.size:
        _all_but_largest(prog, layout, f, g, two, n, t, np.asarray(data.rho, dtype=float))
    for j in np.flatnonzero(ks != 2):
        active = np.flatnonzero((f[:, j] != 0.0) | layout.at_pull[:, j])
        _smallest(prog, layout, f[active, j], g[active, j, :], active, n - int(ks[j]) + 1, n, t, int(j))


def _all_but_largest(prog: Program, layout: _Layout, f, g, targets: np.ndarray, n: int, t: int,
                     rho: np.ndarray) -> None:
    """k = 2 for these targets, without one auxiliary per agent: the n - 1 smallest are the sum
    less the largest, so (n - 1) t <= sum_i v_ij - L_j with L_j >= v_ij (and L_j >= 0, the zero
    weights, when any), over each target's active agents (a weight that is not 0 or moves).
    All targets at once: the active pairs (q, i) target-major, q indexing `targets`.

    A row L_j >= v_ij that no step can make bind is left out: in the step cones v_ij stays
    within f_ij -+ ||g_ij|| rho_i, so the kept rows give L_j >= low_j, the largest lower end
    (or 0, the zero weights' row), and a row whose upper end is below it holds wherever they
    do. The feasible set is the same; only the agents that can be a target's largest weight
    keep a row (at 10,000 agents and 200 targets, once the trust region has settled, ~2,000 of
    ~17,500 rows are left, and the step takes 0.30 s instead of 0.40 s). An agent without
    columns (held or folded: _Layout) is its weight at its step: a constant on the target
    row's right side and, where its row is kept, a constant bound on L_j."""
    m = targets.size
    active = (f[:, targets] != 0.0) | layout.at_pull[:, targets]
    q, i = np.nonzero(active.T)
    fv, gv = f[i, targets[q]], g[i, targets[q], :]
    L = prog.var(m) + np.arange(m)
    each = np.arange(m)
    r, c, v = layout.terms(i, -gv, q)  # row q: (n - 1) t + L_q - sum_i g_iq . dx_i <= sum_i f_iq
    prog.nonneg(np.concatenate([each, each, r]), np.concatenate([np.full(m, t), L, c]),
                np.concatenate([np.full(m, n - 1.0), np.ones(m), v]),
                np.bincount(q, weights=fv, minlength=m) + layout.target_gain(targets))
    count = np.bincount(q, minlength=m)
    reach = np.sqrt(np.einsum("pd,pd->p", gv, gv)) * rho[i]  # |v_iq(dx) - f_iq| <= reach in the cones
    low = np.where(count < n, 0.0, -np.inf)  # L_q >= low_q wherever the kept rows hold
    np.maximum.at(low, q, fv - reach)
    can = fv + reach >= low[q] - BIND_ROOM * np.maximum(np.abs(low[q]), 1.0)
    q, i, fv, gv = q[can], i[can], fv[can], gv[can]
    var = layout.col[i] >= 0
    # Agents without columns (held, folded) bound L_q by a constant, their v_iq at their step:
    # one row per target, the largest of these and 0 (the zero weights, when any).
    qc, ic = q[~var], i[~var]
    bound = np.where(count < n, 0.0, -np.inf)
    np.maximum.at(bound, qc, fv[~var] + layout.gain_on(ic, targets[qc]))
    q, i, fv, gv = q[var], i[var], fv[var], gv[var]
    pairs = np.arange(i.size)
    r, c, v = layout.terms(i, gv, pairs)  # g_iq . dx_i - L_q <= -f_iq
    low = np.flatnonzero(bound > -np.inf)  # -L_q <= -bound_q
    extra = i.size + np.arange(low.size)
    prog.nonneg(np.concatenate([r, pairs, extra]), np.concatenate([c, L[q], L[low]]),
                np.concatenate([v, -np.ones(i.size + low.size)]), np.concatenate([-fv, -bound[low]]))


def _combinations(prog: Program, layout: _Layout, data: StepData, ks, t: int) -> None:
    """t <= lambda2 of target j's star over its combinations (eq. 17), k_j in {1, 2}, as second-order
    cones (module docstring): the leaves are the combinations' mean weights (k = 1: one, all n
    agents; k = 2: n, all agents but a) through S_j <= sum_i v_ij(dx), one variable per target
    (the leaves only grow with it, so the bound is exact); the agents whose weight for j is
    identically 0 share one leaf value, c copies of it one item of value y / c with y >= 0."""
    f, g, n = data.at.f, data.at.g, data.n
    rank = _pair_order(data)
    for j, k in enumerate(ks):
        active = np.flatnonzero((f[:, j] != 0.0) | layout.at_pull[:, j])
        active = active[np.argsort(rank[active], kind="stable")]  # neighbours in one subtree
        # t <= t_j <= lambda2 of j's star: t only in linear rows, so far crowds stay apart (blocks)
        tj = prog.var(1)
        prog.nonneg(np.zeros(2, dtype=np.int64), np.array([t, tj]), np.array([1.0, -1.0]), np.zeros(1))
        S = prog.var(1)
        # S_j - sum_i g_ij . dx_i <= sum_i f_ij (+ the folded agents' gains)
        r, c, v = layout.terms(active, -g[active, j, :], np.zeros(active.size, dtype=np.int64))
        prog.nonneg(np.concatenate([[0], r]), np.concatenate([[S], c]), np.concatenate([[1.0], v]),
                    np.array([f[active, j].sum() + layout.target_gain(np.array([j]))[0]]))
        size = n - int(k) + 1  # the members of a combination
        items = []  # (columns, values, constant) of the tree's items other than the agents' leaves
        cols, vals, const = np.zeros((0, 2 + layout.d), dtype=np.int64), np.zeros((0, 2 + layout.d)), np.zeros(0)
        if k == 1:  # one leaf, the mean: S / n - t
            items.append(((S, tj), (1.0 / size, -1.0)))
        else:  # leaf a: (S - v_a) / (n - 1) - t, v_a = f_a (+ its gain if folded) + g_a . dx_a
            moving = layout.col[active] >= 0
            dxc = np.where(moving[:, None], layout.col[active, None] + np.arange(layout.d), -1)
            cols = np.concatenate([np.tile([S, tj], (active.size, 1)), dxc], axis=1)
            vals = np.concatenate([np.tile([1.0 / size, -1.0], (active.size, 1)),
                                   np.where(moving[:, None], -g[active, j, :] / size, 0.0)], axis=1)
            const = -(f[active, j] + layout.gain_on(active, j)) / size
            idle = n - active.size  # leaves S / (n - 1) - t each
            if idle == 1:
                items.append(((S, tj), (1.0 / size, -1.0)))
            elif idle > 1:  # c copies y: an item y / c, y >= 0
                prog.nonneg(np.zeros(2, dtype=np.int64), np.array([S, tj]), np.array([-1.0 / size, 1.0]), np.zeros(1))
                items.append(((S, tj), (1.0 / (size * idle), -1.0 / idle)))
        items.append(((tj,), (1.0 / (math.comb(n, size) + 1),)))  # t / N, N = the leaves + 1
        more_c = np.full((len(items), cols.shape[1]), -1, dtype=np.int64)
        more_v = np.zeros(more_c.shape)
        for row, (c_, v_) in enumerate(items):
            more_c[row, :len(c_)], more_v[row, :len(v_)] = c_, v_
        _star(prog, np.concatenate([cols, more_c]), np.concatenate([vals, more_v]),
              np.concatenate([const, np.zeros(len(items))]))


def _pair_order(data: StepData) -> np.ndarray:
    """(n,) each agent's place in a reverse Cuthill-McKee order of the graph of its pair rows and
    cones: the star's tree (_star) pairs neighbours in this order, so its subtrees are pieces of
    the crowd, and the factorisation of the program's KKT system stays sparse (in index order,
    its binary tree across a 330-agent jam made each interior point iteration ~40 ms)."""
    n = data.n
    parts = [p for p in (data.collision, data.links) if p is not None and p.size]
    if not parts:
        return np.arange(n)
    i = np.concatenate([p.i for p in parts])
    j = np.concatenate([p.j for p in parts])
    graph = sp.csr_matrix((np.ones(2 * i.size), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    rank = np.empty(n, dtype=np.int64)
    rank[reverse_cuthill_mckee(graph, symmetric_mode=True)] = np.arange(n)
    return rank


def _star(prog: Program, cols: np.ndarray, vals: np.ndarray, const: np.ndarray) -> None:
    """diag(y) >= 0 on the complement of 1 (y = (leaves - t, t / N): lambda2 of the star >= t),
    y_i = const_i + vals_i . x[cols_i] (cols -1: no entry), as a binary tree whose nodes each
    hold h <= y_a y_b / (y_a + y_b) with y_a + y_b >= 0 (concave there: y_a - y_a^2 / (y_a + y_b);
    a rotated cone y_a^2 <= (y_a - h)(y_a + y_b)), the root y_a + y_b >= 0 (module docstring)."""
    while const.size > 2:
        pairs = const.size // 2
        a, b = slice(0, 2 * pairs, 2), slice(1, 2 * pairs, 2)
        h = prog.var(pairs) + np.arange(pairs)
        hc, hv = h[:, None], np.ones((pairs, 1))
        # s = (2 y_a + y_b - h, -y_b - h, 2 y_a) in Q^3, as b - A x: A = -coefficients, b = constants
        s0c = np.concatenate([cols[a], cols[b], hc], axis=1)
        s0v = np.concatenate([2.0 * vals[a], vals[b], -hv], axis=1)
        s1c = np.concatenate([cols[b], hc, np.full_like(cols[a], -1)], axis=1)
        s1v = np.concatenate([-vals[b], -hv, np.zeros_like(vals[a])], axis=1)
        s2c = np.concatenate([cols[a], np.full_like(cols[b], -1), np.full_like(hc, -1)], axis=1)
        s2v = np.concatenate([2.0 * vals[a], np.zeros_like(vals[b]), np.zeros_like(hv)], axis=1)
        rc = np.stack([s0c, s1c, s2c], axis=1).reshape(3 * pairs, -1)
        rv = np.stack([s0v, s1v, s2v], axis=1).reshape(3 * pairs, -1)
        rb = np.stack([2.0 * const[a] + const[b], -const[b], 2.0 * const[a]], axis=1).reshape(-1)
        row, col = np.nonzero(rc >= 0)
        prog.soc(3, row, rc[row, col], -rv[row, col], rb)
        width = cols.shape[1]
        nxt_c = np.pad(hc, ((0, 0), (0, width - 1)), constant_values=-1)
        nxt_v = np.pad(hv, ((0, 0), (0, width - 1)))
        if const.size % 2:  # the odd one out goes up a level as it is
            nxt_c, nxt_v = np.concatenate([nxt_c, cols[-1:]]), np.concatenate([nxt_v, vals[-1:]])
            const = np.append(np.zeros(pairs), const[-1])
        else:
            const = np.zeros(pairs)
        cols, vals = nxt_c, nxt_v
    # the root: y_a + y_b >= 0, i.e. -(coefficients) . x <= constants
    row, col = np.nonzero(cols >= 0)
    prog.nonneg(np.zeros(row.size, dtype=np.int64), cols[row, col], -vals[row, col], np.array([const.sum()]))


def _smallest(prog: Program, layout: _Layout, f, g, active, size: int, n: int, t: int, j: int) -> None:
    """size t <= sum_smallest(v, size) by its dual (module docstring): mu, w, z per agent."""
    a, c_zero = active.size, n - active.size
    mu, w = prog.var(1), prog.var(1)
    za = prog.var(a) + np.arange(a)
    # size t - size mu + c w + sum z <= 0
    prog.nonneg(np.zeros(a + 3), np.concatenate([[t, mu, w], za]),
                np.concatenate([[size, -size, c_zero], np.ones(a)]), np.zeros(1))
    # mu - z_i - g_i . dx_i <= f_i ; -z_i <= 0 ; mu - w <= 0 ; -w <= 0
    rows = np.arange(a)
    r, c, v = layout.terms(active, -g, rows)
    prog.nonneg(np.concatenate([rows, rows, r]), np.concatenate([np.full(a, mu), za, c]),
                np.concatenate([np.ones(a), -np.ones(a), v]), f + layout.gain_on(active, j))
    prog.nonneg(np.concatenate([rows, [a, a, a + 1]]), np.concatenate([za, [mu, w, w]]),
                np.concatenate([-np.ones(a), [1.0, -1.0, -1.0]]), np.zeros(a + 2))


def _pairs(prog: Program, layout: _Layout, data: StepData) -> None:
    """Collision rows (hard, and soft with slacks), band inner rows; then their cones."""
    c = data.collision
    if c is not None and c.size:
        keep = np.arange(c.size) if layout.keep_collision is None else np.flatnonzero(layout.keep_collision)
        rows = np.arange(keep.size)
        ri, ci, vi = layout.terms(c.i[keep], -c.u[keep], rows)
        rj, cj, vj = layout.terms(c.j[keep], c.u[keep], rows)
        prog.nonneg(np.concatenate([ri, rj]), np.concatenate([ci, cj]), np.concatenate([vi, vj]), -c.rhs[keep])
        if data.pushing:
            soft = np.flatnonzero(c.push > 0.5 * OFF)
            s = prog.var(soft.size)
            prog.cost(s + np.arange(soft.size), float(c.w_sep))
            sr = np.arange(soft.size)
            ri, ci, vi = layout.terms(c.i[soft], -c.u[soft], sr)
            rj, cj, vj = layout.terms(c.j[soft], c.u[soft], sr)
            prog.nonneg(np.concatenate([ri, rj, sr]), np.concatenate([ci, cj, s + sr]),
                        np.concatenate([vi, vj, -np.ones(soft.size)]), -c.push[soft])
            prog.nonneg(sr, s + sr, -np.ones(soft.size), np.zeros(soft.size))
    band = data.band
    if band is not None and band.size:  # u . dx_a >= low
        r, cc, v = layout.terms(band.agent, -band.u, np.arange(band.size))
        prog.nonneg(r, cc, v, -band.low)


def _steps(prog: Program, layout: _Layout, data: StepData) -> None:
    """Second-order cones: each moving agent's step, the pair cones, the band's outer caps."""
    d, k = layout.d, layout.agents.size
    rows = (np.arange(k)[:, None] * (d + 1) + 1 + np.arange(d)).reshape(-1)
    cols = (layout.col[layout.agents, None] + np.arange(d)).reshape(-1)
    b = np.zeros((k, d + 1))
    b[:, 0] = np.asarray(data.rho)[layout.agents]
    prog.soc(d + 1, rows, cols, -np.ones(rows.size), b.reshape(-1))
    links = data.links
    if links is not None and links.size:  # (cap, p + dx_i - dx_j)
        k = slice(None) if layout.keep_links is None else layout.keep_links
        _pair_cones(prog, layout, links.i[k], links.j[k], links.p[k], links.cap[k])
    band = data.band
    if band is not None and band.size:
        _pair_cones(prog, layout, band.agent, None, band.p, band.cap)


def _pair_cones(prog: Program, layout: _Layout, i, j, p, cap) -> None:
    """(cap_e, p_e + dx_i - dx_j) in Q^(d+1) (j None: p_e + dx_i)."""
    d, e = layout.d, cap.shape[0]
    rows = np.arange(e)[:, None] * (d + 1) + 1 + np.arange(d)  # (E, d)
    unit = np.ones((e, d))
    ri, ci, vi = _cone_terms(layout, i, rows, -unit)
    parts = [(ri, ci, vi)]
    if j is not None:
        parts.append(_cone_terms(layout, j, rows, unit))
    b = np.concatenate([cap[:, None], p], axis=1)
    prog.soc(d + 1, *(np.concatenate(a) for a in zip(*parts)), b.reshape(-1))


def _cone_terms(layout: _Layout, agents: np.ndarray, rows: np.ndarray, coef: np.ndarray):
    """COO of coef[e, k] dx_{agents[e], k} in rows[e, k] (moving agents only)."""
    c = layout.col[agents]
    on = c >= 0
    cols = c[on, None] + np.arange(layout.d)
    return rows[on].reshape(-1), cols.reshape(-1), coef[on].reshape(-1)
