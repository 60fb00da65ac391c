"""The planner's per-step record for its backends: what one convex solve of the step is built
from, typed (frozen dataclasses of numpy arrays), with sparse pair sets (only the agent pairs
that can matter within one step have a row: memory O(n + pairs)).

    maximise  t                                  (acquire, or an ascent objective)
    or minimise the objective's J(dx)           (e.g. min_motion: sum_i ||dx_i||;
                                                 min_trace_covariance: see TraceCost)
    s.t.  ||dx_i|| <= rho_i                                          step cones (eq. 14)
          t <= metric(at + at.g . dx)                                 SOCP / k-coverage / L_V
          t >= b_cov                       (is_on(b_cov): the coverage guarantee is promised)
          lambda2(L_N(net)) >= net.bound                              network LMI (eq. 7)
          ||p_e + dx_i - dx_j|| <= cap_e             links: link caps and spanning-tree links
          u_p . (dx_i - dx_j) >= rhs_p               collision (section 7, linearised)
          u_p . (dx_i - dx_j) + s_p >= push_p, s_p >= 0, + w_sep sum s   (separation acquired)
          ||p_b + dx_a|| <= cap_b, u_b . dx_a >= low_b                band caps (chosen pairs)
          sum_i (seen.f + seen.g . dx_i)_j >= b_seen_j              acquiring: seen stay seen

Linearised weights are f + g . dx_i (eq. 11, gradients w.r.t. the agent). Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.solvers.outcome import OFF, is_on


@dataclass(frozen=True)
class Linear:
    """Linearised agent-target weights: f (n, m), g (n, m, d)."""

    f: np.ndarray
    g: np.ndarray


@dataclass(frozen=True)
class PairLinear:
    """Linearised agent-agent weights, dense: f (n, n) symmetric, zero diagonal; g (n, n, d)
    with g[i, j] = grad_{x_i} f_ij (antisymmetric), the change is g_ij . (dx_i - dx_j)."""

    f: np.ndarray
    g: np.ndarray


@dataclass(frozen=True)
class NetworkLmi:
    """lambda2(L_N(f + g (dx_i - dx_j))) >= bound (eq. 7, 13); bound OFF: not enforced."""

    weights: PairLinear
    bound: float


@dataclass(frozen=True)
class PairCones:
    """||p_e + dx_i - dx_j||_2 <= cap_e for the pairs e = (i_e, j_e), i < j: i, j (E,) int,
    p (E, d) = x_i - x_j now, cap (E,) >= ||p_e|| (dx = 0 stays feasible). `tree` (E,) bool
    marks the spanning-tree links (the rest are link caps)."""

    i: np.ndarray
    j: np.ndarray
    p: np.ndarray
    cap: np.ndarray
    tree: np.ndarray

    @property
    def size(self) -> int:
        return int(self.i.shape[0])


@dataclass(frozen=True)
class PairRows:
    """Collision rows u . (dx_i - dx_j) >= rhs for the pairs that can meet within one step:
    i, j (P,) int (i < j), u (P, d) unit, rhs (P,). push (P,): the soft rows' right-hand side
    (OFF where a pair has none) with weight w_sep > 0 on the slacks; push None: no soft rows."""

    i: np.ndarray
    j: np.ndarray
    u: np.ndarray
    rhs: np.ndarray
    push: np.ndarray | None = None
    w_sep: float = 0.0

    @property
    def size(self) -> int:
        return int(self.i.shape[0])


@dataclass(frozen=True)
class BandCaps:
    """Chosen agent-target pairs kept inside the band: ||p + dx_a|| <= cap and u . dx_a >= low;
    agent, target (B,) int, p, u (B, d), cap, low (B,)."""

    agent: np.ndarray
    target: np.ndarray
    p: np.ndarray
    u: np.ndarray
    cap: np.ndarray
    low: np.ndarray

    @property
    def size(self) -> int:
        return int(self.agent.shape[0])


@dataclass(frozen=True)
class TraceCost:
    """The objective min_trace_covariance's model (coordinator.information), normalised so that
    its value at dx = 0 is 1. One of two forms:
    - SOCP ("linearised trace"): minimise sum_i grad_i . dx_i + 1/2 dx_i^T curv_i dx_i;
      grad (n, d), curv (n, d, d) PSD (agent-diagonal Gauss-Newton blocks);
    - SDP ("trace LMIs"): minimise sum_j weight_j tr(T_j) s.t. [[T_j, I], [I, J_j(dx)]] >= 0 with
      J_j(dx) = j0_j + sum_{p: target_p = j} sum_k dj_p[k] dx_{agent_p, k}; j0 (m, d, d), the
      pairs agent, target (P,) and dj (P, d, d, d) (symmetric d x d blocks), weight (m,) > 0."""

    grad: np.ndarray | None = None
    curv: np.ndarray | None = None
    j0: np.ndarray | None = None
    agent: np.ndarray | None = None
    target: np.ndarray | None = None
    dj: np.ndarray | None = None
    weight: np.ndarray | None = None

    @property
    def lmi(self) -> bool:
        """The SDP's form (Schur-complement LMIs), else the SOCP's linear-quadratic cost."""
        return self.j0 is not None

    def dense_j(self, n: int) -> np.ndarray:
        """(m, d, d, n, d): dJ_j / d dx_{i,k} at [j, :, :, i, k] (the cvxpy reference's layout)."""
        m, d = self.j0.shape[0], self.j0.shape[1]
        out = np.zeros((m, d, d, n, d))
        out[self.target, :, :, self.agent, :] = self.dj.transpose(0, 2, 3, 1)
        return out


@dataclass(frozen=True)
class StepData:
    """One solve of the step (module docstring). acquire: maximise t whatever the objective
    (a guarantee is still being acquired); else the scenario's objective."""

    rho: np.ndarray  # (n,) step bounds, length
    at: Linear  # the coverage guarantee's weights (and t's metric unless obj is given)
    b_cov: float = OFF
    acquire: bool = False
    obj: Linear | None = None  # the objective's own weights (SDP: Gaussian tails kept)
    aa: PairLinear | None = None  # agent-agent potential f_V^a (SDP, agent_agent = "potential")
    seen: Linear | None = None
    b_seen: np.ndarray | None = None  # (m,) OFF where a target has no seen row
    network: NetworkLmi | None = None
    links: PairCones | None = None
    collision: PairRows | None = None
    band: BandCaps | None = None
    trace: TraceCost | None = None  # min_trace_covariance while tracking (None: acquiring, other objectives)

    @property
    def n(self) -> int:
        return int(self.at.f.shape[0])

    @property
    def m(self) -> int:
        return int(self.at.f.shape[1])

    @property
    def d(self) -> int:
        return int(self.at.g.shape[2])

    def seen_rows(self) -> np.ndarray:
        """The targets with a seen row (int indices)."""
        if self.seen is None or self.b_seen is None:
            return np.zeros(0, dtype=int)
        return np.flatnonzero(np.asarray(self.b_seen) > 0.5 * OFF)

    @property
    def coverage_on(self) -> bool:
        return is_on(self.b_cov)

    @property
    def pushing(self) -> bool:
        """Soft separation rows are present."""
        c = self.collision
        return c is not None and c.push is not None and c.w_sep > 0.0 and bool(np.any(c.push > 0.5 * OFF))


def empty_pairs(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, p) of no pairs in R^d."""
    return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros((0, d))
