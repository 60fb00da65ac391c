"""Edge weights of the paper's graphs and their gradients, vectorised over all pairs.

- f_V^t (eq. 9): agent-target visibility, a Gaussian well around the standoff r, zero outside
  the band r - eps_l <= d <= r + eps_u when `cutoff` is on.
- f_V^a: agent-agent visibility, a constant or a Gaussian potential like f_V^t.
- f_N (eq. 10): radio link quality, 1 below q_min, exponential decay to q_max, 0 beyond.

Gradients are taken with respect to the FIRST endpoint (agent i); eq. 11 and its f_N analogue:
grad_i f(||x_i - y||) = tau * (x_i - y) with tau = f'(d) / d. Where d = 0 the direction is
undefined and the gradient is 0. Arrays: agents (n, d), targets (m, d); weights (n, m) or
(n, n); gradients (n, m, d) or (n, n, d). Pure numpy.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from coordinator.config import NetworkConfig, SensingConfig
from swarm.visibility import band_weight, in_band, link_weight, zeros_as  # noqa: F401  (in_band re-exported)


# Past this many agent-target pairs target_band takes the pairs in the band from a k-d tree
# (_sparse_band) instead of the n x m offsets: at 10,000 agents and 200 targets, 1 % of the
# pairs are in the band, and the dense offsets are 48 MB a call.
SPARSE_BAND = 200_000


@dataclass(frozen=True)
class Weights:
    """Edge weights f (..., k) and their gradients g (..., k, d) w.r.t. the first endpoint."""

    f: np.ndarray
    g: np.ndarray


def pair_offsets(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offsets a_i - b_j (na, nb, d) and their lengths (na, nb)."""
    diff = a[:, None, :] - b[None, :, :]
    return diff, np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def target_offsets(agents: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """pair_offsets(agents, targets) stored target-major: the offsets (n, m, d) are a view of an
    (m, d, n) array and the lengths (n, m) of an (m, n) one, so every loop runs over the agents
    (fast for m << n) and the fast SOCP solver's (m, d, n) layout is a free transpose."""
    diff = agents.T.copy()[None, :, :] - targets[:, :, None]
    return diff.transpose(2, 0, 1), np.sqrt((diff * diff).sum(axis=1)).T


def gaussian_weights(diff: np.ndarray, dist: np.ndarray, r: float, gamma: float,
                     band: np.ndarray | None, outside: float = 0.0) -> Weights:
    """exp(-gamma^2 (d - r)^2 / 2), scaled by `outside` where not in `band` (None: no band).
    With the cutoff (outside 0) and most pairs out of the band (a large team: each agent near a
    few of the targets), only the band's pairs are evaluated; the rest are 0, as before."""
    if band is not None and outside == 0.0 and dist.ndim == 2 and 4 * np.count_nonzero(band) < band.size:
        return _band_only(diff, dist, r, gamma, band)
    off = dist - r
    f = np.exp((-0.5 * gamma**2) * (off * off))
    if band is not None:
        f = f * band if outside == 0.0 else np.where(band, f, outside * f)
    if dist.min() > 0.0:
        tau = (off * f) / dist
    else:  # where d = 0 the direction is undefined and the gradient 0
        tau = np.divide(off * f, dist, out=np.zeros_like(dist), where=dist > 0.0)
    tau *= -(gamma**2)
    return Weights(f=f, g=tau[..., None] * diff)


def _band_only(diff: np.ndarray, dist: np.ndarray, r: float, gamma: float, band: np.ndarray) -> Weights:
    """gaussian_weights with the cutoff on the band's pairs only (the same operations, in the
    same order, on those entries; every other weight and gradient exactly 0). The results keep
    the layout of dist and diff: target_offsets' target-major arrays are filled through their
    (m, n) and (m, d, n) bases, one gradient component at a time (scattered writes across the
    (n, m, d) view cost 4x more at 10,000 agents)."""
    major = dist.T.flags.c_contiguous and diff.transpose(1, 2, 0).flags.c_contiguous
    base, dbase = (dist.T, diff.transpose(1, 2, 0)) if major else (dist, diff)
    at = np.nonzero(band.T if major else band)  # (target, agent) pairs if major, else (agent, target)
    f_at, tau = _gauss_at(base[at], r, gamma)
    f, g = zeros_as(dist), zeros_as(diff)
    f_base, g_base = (f.T, g.transpose(1, 2, 0)) if major else (f, g)
    f_base[at] = f_at
    if major:
        for k in range(g_base.shape[1]):
            g_base[at[0], k, at[1]] = tau * dbase[at[0], k, at[1]]
    else:
        g_base[at] = tau[:, None] * dbase[at]
    return Weights(f=f, g=g)


def _gauss_at(d_at: np.ndarray, r: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """(f, tau) of the Gaussian weight at the distances d_at (1-D, the pairs in the band), as
    gaussian_weights computes them: g = tau (x_i - o_j), tau 0 where d = 0."""
    off = d_at - r
    f_at = np.exp((-0.5 * gamma**2) * (off * off))
    tau = np.divide(off * f_at, d_at, out=np.zeros_like(d_at), where=d_at > 0.0)
    tau *= -(gamma**2)
    return f_at, tau


def target_weights(agents: np.ndarray, targets: np.ndarray, sensing: SensingConfig,
                   outside: float | None = None) -> Weights:
    """f_V^t(x_i, o_j) (n, m) and grad_{x_i} (n, m, d) (eq. 9, 11).

    outside: the factor on the Gaussian outside the band: 0 is eq. 9's cutoff, 1 keeps the
    tails; None takes the configured model (sensing.cutoff).
    """
    scale = (0.0 if sensing.cutoff else 1.0) if outside is None else outside
    diff, dist = target_offsets(agents, targets)
    band = in_band(dist, sensing.standoff, sensing.tolerance_low, sensing.tolerance_high)
    return gaussian_weights(diff, dist, sensing.standoff, sensing.gamma_value, band, scale)


def target_band(agents: np.ndarray, targets: np.ndarray, sensing: SensingConfig,
                gradient: bool = True) -> tuple[Weights, np.ndarray]:
    """The band weights (eq. 9 with the cutoff: what the guarantees count) and the observed
    mask (n, m) bool, from one distance computation; gradient=False: g is None (a check)."""
    if agents.shape[0] * targets.shape[0] > SPARSE_BAND:
        return _sparse_band(agents, targets, sensing, gradient)
    diff, dist = target_offsets(agents, targets)
    band = in_band(dist, sensing.standoff, sensing.tolerance_low, sensing.tolerance_high)
    if not gradient:
        f = band_weight(dist, sensing.standoff, sensing.tolerance_low, sensing.tolerance_high, sensing.gamma_value)
        return Weights(f=f, g=None), band
    return gaussian_weights(diff, dist, sensing.standoff, sensing.gamma_value, band, 0.0), band


def _sparse_band(agents: np.ndarray, targets: np.ndarray, sensing: SensingConfig,
                 gradient: bool) -> tuple[Weights, np.ndarray]:
    """target_band of a large team from the pairs a k-d tree finds within the band's outer
    radius, never the n x m offsets: the same distances (x_i - o_j, squared and summed one
    axis at a time, as target_offsets does), the same weights and gradients as _band_only, in
    the same target-major layouts (f and the mask are views of (m, n) arrays, g of (m, d, n));
    everything outside the band is exactly 0."""
    n, d = agents.shape
    m = targets.shape[0]
    r, low, high = sensing.standoff, sensing.tolerance_low, sensing.tolerance_high
    found = cKDTree(agents).query_ball_point(targets, (r + high) * (1.0 + 1e-9) + 1e-300, return_sorted=True)
    j = np.repeat(np.arange(m), [len(a) for a in found])
    i = np.fromiter(itertools.chain.from_iterable(found), dtype=np.int64, count=j.size)
    diff = agents[i] - targets[j]  # (P, d)
    sq = diff[:, 0] * diff[:, 0]
    for k in range(1, d):
        sq = sq + diff[:, k] * diff[:, k]
    dist = np.sqrt(sq)
    inside = in_band(dist, r, low, high)
    i, j, diff, dist = i[inside], j[inside], diff[inside], dist[inside]
    band_base = np.zeros((m, n), dtype=bool)
    band_base[j, i] = True
    f_at, tau = _gauss_at(dist, r, sensing.gamma_value)
    f_base = np.zeros((m, n))
    f_base[j, i] = f_at
    if not gradient:
        return Weights(f=f_base.T, g=None), band_base.T
    g_base = np.zeros((m, d, n))
    for k in range(d):
        g_base[j, k, i] = tau * diff[:, k]
    return Weights(f=f_base.T, g=g_base.transpose(2, 0, 1)), band_base.T


def observed(agents: np.ndarray, targets: np.ndarray, sensing: SensingConfig) -> np.ndarray:
    """(n, m) bool: agent i observes target j (inside the band of eq. 8)."""
    _, dist = target_offsets(agents, targets)
    return in_band(dist, sensing.standoff, sensing.tolerance_low, sensing.tolerance_high)


def agent_weights(agents: np.ndarray, sensing: SensingConfig, outside: float | None = None) -> Weights:
    """f_V^a between agents (n, n), zero diagonal, and grad w.r.t. the row agent (n, n, d)."""
    n, d = agents.shape
    if not isinstance(sensing.agent_agent, str):
        f = np.full((n, n), float(sensing.agent_agent))
        np.fill_diagonal(f, 0.0)
        return Weights(f=f, g=np.zeros((n, n, d)))
    scale = (0.0 if sensing.cutoff else 1.0) if outside is None else outside
    diff, dist = pair_offsets(agents, agents)
    r, eps = sensing.agent_standoff, sensing.agent_tolerance
    w = gaussian_weights(diff, dist, r, sensing.agent_gamma_value, in_band(dist, r, eps, eps), scale)
    eye = np.eye(n, dtype=bool)
    return Weights(f=np.where(eye, 0.0, w.f), g=np.where(eye[..., None], 0.0, w.g))


def network_weights(agents: np.ndarray, network: NetworkConfig) -> Weights:
    """f_N (eq. 10) between agents (n, n), zero diagonal, and grad w.r.t. the row agent.

    The gradient is tau_N (x_i - x_j) on (q_min, q_max] and 0 elsewhere (f_N is flat below
    q_min and beyond q_max; the jump at q_max has no derivative).
    """
    n = agents.shape[0]
    diff, dist = pair_offsets(agents, agents)
    span = network.q_max - network.q_min
    decay = (dist > network.q_min) & (dist <= network.q_max)
    f = link_weight(dist, network.q_min, network.q_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(decay, -5.0 * f / (span * dist), 0.0)
    eye = np.eye(n, dtype=bool)
    f = np.where(eye, 0.0, f)
    g = np.where(eye[..., None], 0.0, tau[..., None] * diff)
    return Weights(f=f, g=g)


def linearised(w: Weights, dx_first: np.ndarray, dx_second: np.ndarray | None = None) -> np.ndarray:
    """The first-order prediction f + g . (dx_i - dx_j) of every weight after a move.

    dx_first (na, d) moves the first endpoints; dx_second (nb, d) the second ones (None: fixed,
    as targets are). For agent-agent weights g_ji = -g_ij, so the change is g_ij . (dx_i - dx_j).
    """
    change = np.einsum("ijk,ik->ij", w.g, dx_first)
    if dx_second is not None:
        change -= np.einsum("ijk,jk->ij", w.g, dx_second)
    return w.f + change
