"""Weighted Laplacians (eq. 3, 12, 13), lambda2, the k-coverage graphs (section 6) and the
exact checks the planner verifies every step with. Pure numpy.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from coordinator.config import PlannerConfig
from coordinator.objectives import OBJECTIVES
from coordinator.step_rows import connected
from coordinator.weights import Weights, agent_weights, network_weights, pair_offsets, target_band

# Above this many combinations per target the exact k-coverage graph is not materialised.
MAX_COMBINATIONS = 2000
# lambda2(L_V) is the SDP's coverage guarantee without k-coverage and always computed there.
# For the SOCP and for k-coverage (whose guarantees are per target) it is a diagnostic, computed
# while n + m <= this (the SDP with k = 2 at 1000 agents spent 270 of its 280 ms a step on three
# such eigensolves and the n x n agent-agent weights behind them): an eigensolve of
# the (n + m)^2 Laplacian costs 0.02 ms at 13, 0.14 ms at 53 (0.5 ms under load), 1.3 ms at 153
# and grows as (n + m)^3 (measured): at 153 more than the whole rest of the SOCP step.
VISIBILITY_EIG_MAX = 32
# Above this many agents the smallest distance comes from a k-d tree instead of all pairs, and
# is computed only where it is a guarantee (collision avoidance): 0.23 ms at 150 agents, 18 ms
# at 10,000 (measured), more than the rest of a large SOCP step.
PAIRWISE_MAX = 64
# With the spanning-tree method lambda2(L_N) is computed (a dense eigensolve, a diagnostic:
# the guarantee is certified by the tree or the links' components) up to this many agents.
NETWORK_EIG_MAX = 64


def laplacian(w: np.ndarray) -> np.ndarray:
    """L = diag(W 1) - W for a symmetric weight matrix W with zero diagonal (eq. 3)."""
    w = np.asarray(w, dtype=float)
    return np.diag(w.sum(axis=1)) - w


def lambda2(lap: np.ndarray) -> float:
    """Second-smallest eigenvalue of a symmetric matrix (algebraic connectivity)."""
    if lap.shape[0] < 2:
        return 0.0
    return float(np.linalg.eigvalsh(0.5 * (lap + lap.T))[1])


def visibility_weight_matrix(w_at: np.ndarray, w_aa: np.ndarray) -> np.ndarray:
    """The (n+m, n+m) weight matrix of G_V: agents first, then targets (eq. 12)."""
    n, m = w_at.shape
    w = np.zeros((n + m, n + m))
    w[:n, :n] = w_aa
    w[:n, n:] = w_at
    w[n:, :n] = w_at.T
    return w


def visibility_laplacian(w_at: np.ndarray, w_aa: np.ndarray) -> np.ndarray:
    return laplacian(visibility_weight_matrix(w_at, w_aa))


@functools.lru_cache(maxsize=64)
def combination_matrix(n: int, k: int) -> np.ndarray:
    """(q, n) averaging matrix over the q = C(n, n-k+1) agent combinations of section 6.

    Row c holds 1/(n-k+1) at the members of combination c: its weight is the mean of their
    f_V^t (the combination weight f_{V_j}^{A_i}).
    """
    if not 1 <= k <= n:
        raise ValueError(f"k: expected 1 <= k <= n = {n}, got {k}")
    size = n - k + 1
    q = math.comb(n, size)
    if q > MAX_COMBINATIONS:
        raise ValueError(f"k-coverage: C({n}, {size}) = {q} combinations exceed {MAX_COMBINATIONS}; "
                         "use coverage.method = 'sum_smallest'")
    mat = np.zeros((q, n))
    for row, combo in enumerate(itertools.combinations(range(n), size)):
        mat[row, list(combo)] = 1.0 / size
    mat.flags.writeable = False  # cached: shared by every caller
    return mat


def star_laplacian(leaf_weights: np.ndarray) -> np.ndarray:
    """Laplacian of a star: leaves 0..q-1 joined to one centre (the target) at index q."""
    q = leaf_weights.shape[0]
    w = np.zeros((q + 1, q + 1))
    w[:q, q] = leaf_weights
    w[q, :q] = leaf_weights
    return laplacian(w)


def star_lambda2(leaf_weights: np.ndarray, counts: np.ndarray | None = None) -> float:
    """lambda2 of the star with these leaf weights (>= 0), without an eigensolve: for lambda not
    a leaf weight, L v = lambda v gives the secular equation sum_i w_i / (lambda - w_i) = 1,
    whose left side falls from +inf to -inf on (w_(1), w_(2)): lambda2 is its one root there
    (`_secular`: Newton inside the bracket, bisecting its exponent where a step would leave it,
    never onto a leaf, even for 1e-300 .. 1e300 and subnormal leaves; within an ulp of the root);
    w_(1) when the two smallest are equal or adjacent floats; 0 when a leaf has
    weight 0 (it is cut off). One leaf: the two-node graph, 2 w. counts: how many leaves have
    each weight (a weight held by c leaves is c terms of the sum; a count of 0 is no leaf)."""
    w = np.asarray(leaf_weights, dtype=float)
    c = np.ones(w.size) if counts is None else np.asarray(counts, dtype=float)
    w, c = w[c > 0], c[c > 0]  # a weight held by no leaf is not in the star (nor lo nor hi)
    order = np.argsort(w, kind="stable")
    w, c = w[order], c[order]
    if c.sum() == 0:
        return 0.0
    if c.sum() == 1:
        return 2.0 * max(float(w[0]), 0.0)
    lo, hi = float(w[0]), float(w[0] if c[0] > 1 else w[1])
    if lo <= 0.0:
        return 0.0
    if not hi > lo:
        return lo
    return _secular(w, c, lo, hi)[0]


def _secular(w: np.ndarray, c: np.ndarray, lo: float, hi: float) -> tuple[float, int]:
    """(the root of sum_i c_i w_i / (lam - w_i) = 1 in (lo, hi) = (w_(1), w_(2)), the number of
    times the secular function was evaluated). Newton from the bracket's exponent midpoint; a
    Newton step that rounds to nothing (|h / h'| below half an ulp of lam) is convergence, tested
    before the safeguard (a converged step from just below the root rounds onto hi, and bisecting
    then crawled ~25 halvings back to it). A step that would leave the bracket bisects it
    (`_inside`: its exponent, 1e-300 .. 1e300 in 11 halvings, then its width); so does a step of
    0 from an h' that overflowed. Every evaluation is strictly inside the bracket and moves one
    of its ends there, so the floats inside it run out: the loop ends without a bound on the
    count, and never at a leaf (a pole), also for subnormal leaves. (h'' is strictly decreasing
    on the bracket, so h is convex, then concave: a Newton step from below the root passes it
    only where h is concave, and there no point above the root has been evaluated yet, so hi is
    still w_(2), which no step reaches; docs/testing.md has the argument.)"""
    lam = _inside(lo, hi)
    count = 0
    while lam != lo:  # lam strictly inside (lo, hi); lo: no float is, lo is within an ulp of the root
        count += 1
        r = w / (lam - w)
        h = float(c @ r) - 1.0
        if h > 0.0:
            lo = lam
        else:
            hi = lam
        with np.errstate(over="ignore"):  # h' beyond 1e308 (leaves near 1e-300): a step of 0, bisected
            slope = float(c @ (r * r / w))  # -h' = sum_i w_i / (lam - w_i)^2 (all w_i >= lo > 0)
            nxt = lam + h / slope
        if nxt == lam and slope < math.inf:  # Newton has converged
            return lam, count
        lam = nxt if lo < nxt < hi else _inside(lo, hi)
    return lam, count


def _inside(lo: float, hi: float) -> float:
    """A point of (lo, hi), 0 < lo < hi: the power of two halfway between their binary exponents
    (halving the bracket's exponent: 1e-300 .. 1e300 in 11 steps), else the middle; lo when no
    float lies strictly between. With lo = m 2^e and hi = m' 2^e' (frexp: 1/2 <= m, m' < 1) and
    e < e', the power 2^k, k = (e + e') // 2, is in (lo, hi]: lo < 2^e <= 2^k <= 2^(e' - 1) <= hi
    (no overflow), and equal to hi only when hi is that power, which is checked. So the secular
    function is never evaluated at a leaf weight (a pole: a division by zero, and the leaf
    returned as the root, 2 ulps above it)."""
    e, e_hi = math.frexp(lo)[1], math.frexp(hi)[1]
    if e < e_hi:
        power = math.ldexp(1.0, (e + e_hi) // 2)
        if power < hi:
            return power
    mid = lo + 0.5 * (hi - lo)
    return mid if lo < mid < hi else lo


def kcoverage_lambda2(w_col: np.ndarray, k: int) -> float | None:
    """lambda2 of target j's combination graph G_{V_j} given f_V^t(., o_j) (n,), or None if
    the graph is too large to materialise."""
    n = w_col.shape[0]
    if k == 2 and n >= 2:  # the combinations leave one agent out: leaf weights (sum - w_a) / (n - 1)
        seen = w_col[w_col != 0.0]
        total = float(seen.sum())
        leaves, counts = (total - seen) / (n - 1), np.ones(seen.size)
        if seen.size < n:  # the agents that see nothing share one leaf weight
            leaves, counts = np.append(leaves, total / (n - 1)), np.append(counts, n - seen.size)
        return star_lambda2(leaves, counts)
    if math.comb(n, n - k + 1) > MAX_COMBINATIONS:
        return None
    return star_lambda2(combination_matrix(n, k) @ w_col)


def smallest_combination_weight(w_col: np.ndarray, k: int) -> float:
    """min over combinations of the mean weight = mean of the n-k+1 smallest weights."""
    size = w_col.shape[0] - k + 1
    return float(np.sort(w_col)[:size].mean())


def t_metric(config: PlannerConfig, w_at: np.ndarray, w_aa: np.ndarray) -> float:
    """What the formulation's epigraph variable t is bounded by, at weights w_at (n, m) and
    w_aa (n, n): the smallest per-target lambda2 of the combination graphs or the smallest
    combination weight (k-coverage), the smallest bi-nodal weight mean_i w_at[i, j] (SOCP or
    the coverage metric), else lambda2 of the visibility graph."""
    n, m = w_at.shape
    if config.coverage is not None:
        ks = config.coverage.k_per_target(m)
        if config.coverage.method == "combinations":  # k = 2 without the (n, n) combination matrix
            return min(_target_lambda2(w_at[:, j], k, exact=True) for j, k in enumerate(ks))
        return min(smallest_combination_weight(w_at[:, j], k) for j, k in enumerate(ks))
    if config.formulation == "socp" or OBJECTIVES[config.objective].metric == "coverage":
        return float(w_at.sum(axis=0).min()) / n
    return lambda2(visibility_laplacian(w_at, w_aa))


def min_distance(agents: np.ndarray) -> float | None:
    """Smallest distance between two agents (None for a single agent); O(n log n) for large teams."""
    n = agents.shape[0]
    if n < 2:
        return None
    if n > PAIRWISE_MAX:
        from scipy.spatial import cKDTree

        return float(cKDTree(agents).query(agents, k=2)[0][:, 1].min())
    _, dist = pair_offsets(agents, agents)
    return float(dist[np.triu_indices(n, 1)].min())


def visibility_reported(config: PlannerConfig, n: int, m: int) -> bool:
    """Whether lambda2(L_V) is computed for a team of n agents and m targets (see VISIBILITY_EIG_MAX)."""
    return (config.formulation == "sdp" and config.coverage is None) or n + m <= VISIBILITY_EIG_MAX


def diagnostics_extra(config: PlannerConfig, n: int, m: int) -> bool:
    """Whether assess(diagnostics=True) computes more than assess(diagnostics=False) for a team
    of n agents and m targets (lambda2(L_V) or the smallest distance as a diagnostic only)."""
    guarantee = config.formulation == "sdp" and config.coverage is None
    return ((visibility_reported(config, n, m) and not guarantee)
            or (config.collision is None and 2 <= n <= PAIRWISE_MAX))


def target_lambda2s(w_at: np.ndarray, ks: tuple[int, ...]) -> tuple[float, ...]:
    """Per target the lambda2 of its coverage graph at weights w_at (n, m): for k = 1 the star
    of one combination (all agents, weight the mean f_V^t) is a two-node graph: 2 * mean."""
    two_mean = (w_at.sum(axis=0) * (2.0 / w_at.shape[0])).tolist()
    if max(ks) == 1:
        return tuple(two_mean)
    return tuple(two_mean[j] if k == 1 else _target_lambda2(w_at[:, j], k) for j, k in enumerate(ks))


@dataclass(frozen=True)
class Assessment:
    """The exact state of the guarantees at one configuration (band weights, no linearisation)."""

    lambda2_visibility: float | None  # None: not computed (a large SOCP or k-coverage team, see visibility_reported)
    lambda2_network: float | None
    lambda2_targets: tuple[float, ...] | None  # None: not computed (assess(lambdas=False))
    observers: tuple[int, ...]
    min_distance: float | None
    coverage: bool
    connectivity: bool | None
    separation: bool | None
    network_certificate: str | None = None  # what showed lambda2(L_N) > 0 (or not): lambda2, spanning_tree, two_edge_connected, components

    def guarantees(self) -> dict[str, bool]:
        out = {"coverage": self.coverage}
        if self.connectivity is not None:
            out["connectivity"] = self.connectivity
        if self.separation is not None:
            out["separation"] = self.separation
        return out


def assess(config: PlannerConfig, agents: np.ndarray, targets: np.ndarray, tol: float = 1e-9,
           band: tuple[Weights, np.ndarray] | None = None, diagnostics: bool = True,
           net: Weights | None = None, tree=None, lambdas: bool = True,
           spacing: tuple[np.ndarray, float | None] | None = None) -> Assessment:
    """Evaluate every guarantee exactly at (agents, targets) with the band weights (`band`:
    weights.target_band at these positions when the caller has it).

    coverage: SDP without k-coverage -> lambda2(L_V) > tol (eq. 4); with k-coverage -> every
    target j has >= k_j observers (Theorem 1); SOCP -> every target has an observer (eq. 19).
    For a large SOCP team the assessment is O(n m): lambda2(L_V) is left out (None, see
    visibility_reported) and so is the smallest distance unless collision avoidance asks for it.
    diagnostics=False: lambda2(L_V) and the distance only where they are guarantees.
    net: network_weights at these positions when the caller has them; tree: the spanning tree
    the planner keeps (network.method "spanning_tree"), whose links within q_max certify
    connectivity (else the components of the links do, exactly). lambdas=False: the per-target
    lambda2s (a report, not a guarantee: coverage counts observers) are left out (None); the
    planner's assessment before the step needs them only where it holds (with_target_lambdas).
    spacing: (positions, their min_distance) known to the caller, used where `agents` equals
    those positions exactly.
    """
    n, m = agents.shape[0], targets.shape[0]
    at, seen = target_band(agents, targets, config.sensing) if band is None else band
    lam_v = None
    guarantee = config.formulation == "sdp" and config.coverage is None
    if visibility_reported(config, n, m) and (diagnostics or guarantee):
        lam_v = lambda2(visibility_laplacian(at.f, agent_weights(agents, config.sensing, outside=0.0).f))
    obs = seen.sum(axis=0)
    ks = _coverage_ks(config, m)
    if config.coverage is not None:
        coverage = bool(np.all(obs >= np.array(ks)))
    elif config.formulation == "socp":
        coverage = bool(obs.min() >= 1)
    else:
        coverage = lam_v > tol
    lam_n, conn, cert = _network(config, agents, tol, net, tree)
    dmin = None
    if config.collision is not None or (diagnostics and n <= PAIRWISE_MAX):
        known = spacing is not None and spacing[0].shape == agents.shape and np.array_equal(spacing[0], agents)
        dmin = spacing[1] if known else min_distance(agents)
    sep = None if config.collision is None else (dmin is None or dmin >= config.collision.d_min * (1 - 1e-9))
    lam_t = target_lambda2s(at.f, ks) if lambdas else None
    return Assessment(lam_v, lam_n, lam_t, tuple(obs.tolist()), dmin, coverage, conn, sep, cert)


def with_target_lambdas(config: PlannerConfig, assessment: Assessment, w_at: np.ndarray) -> Assessment:
    """The assessment with its per-target lambda2s, at the band weights w_at (n, m) it was made
    at (a no-op where it has them)."""
    if assessment.lambda2_targets is not None:
        return assessment
    return replace(assessment, lambda2_targets=target_lambda2s(w_at, _coverage_ks(config, w_at.shape[1])))


def _coverage_ks(config: PlannerConfig, m: int) -> tuple[int, ...]:
    """k per target (1 without k-coverage)."""
    return config.coverage.k_per_target(m) if config.coverage else (1,) * m


def _network(config: PlannerConfig, agents: np.ndarray, tol: float, net: Weights | None, tree):
    """(lambda2(L_N) or None, connected, certificate) at agents (None, None, None: no network)."""
    c = config.network
    if c is None:
        return None, None, None
    n = agents.shape[0]
    lam = None
    if c.method == "lmi" or n <= NETWORK_EIG_MAX:
        lam = lambda2(laplacian((net if net is not None else network_weights(agents, c)).f))
    if c.method == "lmi":
        return lam, lam > tol, "lambda2"
    if tree is not None and tree.n == n and tree.holds(agents, c.q_max):
        return lam, True, "two_edge_connected" if tree.two_edge else "spanning_tree"
    return lam, n < 2 or connected(agents, c.q_max), "components"


def _target_lambda2(w_col: np.ndarray, k: int, exact: bool = False) -> float:
    """lambda2 of target j's combination star (kcoverage_lambda2); past MAX_COMBINATIONS leaves the
    smallest combination weight (a report), or with `exact` combination_matrix's ValueError."""
    lam = kcoverage_lambda2(w_col, k)
    if lam is not None:
        return lam
    return star_lambda2(combination_matrix(w_col.shape[0], k) @ w_col) if exact else smallest_combination_weight(w_col, k)
