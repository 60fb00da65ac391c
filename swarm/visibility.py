"""The weights of the paper's graphs as plain formulas: f_V^t (eq. 9) with its band and f_N
(eq. 10), on distances, with every parameter a plain float. Pure leaf (numpy only), so the
world-sim's viewer and the coordinator evaluate the same maths without either importing the
other; coordinator/weights.py adds the gradients (eq. 11) and the planner's variants.

Arrays: distances of any shape (lengths); the weights have the same shape.
"""

from __future__ import annotations

import math

import numpy as np

GAMMA_RULES = ("paper", "scale_free")


def resolve_gamma(gamma: str | float, eps: float) -> float:
    """gamma as a number: "paper" is sqrt(7 / eps), "scale_free" sqrt(7) / eps (eps: the
    tolerance, a length); a number is taken as is."""
    if gamma == "paper":
        return math.sqrt(7.0 / eps)
    if gamma == "scale_free":
        return math.sqrt(7.0) / eps
    return float(gamma)


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """||a_i - b_j|| (na, nb) for points a (na, d) and b (nb, d)."""
    diff = a[:, None, :] - b[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def zeros_as(a: np.ndarray) -> np.ndarray:
    """Zeros of a's shape and memory layout (its axes in the order of their strides), from the
    allocator's zeroed pages: np.zeros_like writes every byte, which at 10,000 agents and 200
    targets costs ~10 ms an array that is then filled in a few places."""
    if a.ndim < 2 or a.flags.c_contiguous:
        return np.zeros(a.shape)
    order = np.argsort([-stride for stride in a.strides], kind="stable")
    return np.zeros([a.shape[k] for k in order]).transpose(np.argsort(order))


def in_band(dist: np.ndarray, standoff: float, tolerance_low: float, tolerance_high: float) -> np.ndarray:
    """True where standoff - tolerance_low <= d <= standoff + tolerance_high (eq. 8): observed."""
    return (dist >= standoff - tolerance_low) & (dist <= standoff + tolerance_high)


def band_weight(dist: np.ndarray, standoff: float, tolerance_low: float, tolerance_high: float,
                gamma: float) -> np.ndarray:
    """f_V^t (eq. 9 with the cutoff): exp(-gamma^2 (d - standoff)^2 / 2) inside the band, 0
    outside; gamma a number (resolve_gamma). Only the band's entries are evaluated (a large team
    sees few of its agent-target pairs in the band); the result keeps dist's layout."""
    dist = np.asarray(dist, dtype=float)
    band = in_band(dist, standoff, tolerance_low, tolerance_high)
    out = zeros_as(dist)
    off = dist[band] - standoff
    out[band] = np.exp((-0.5 * gamma**2) * (off * off))
    return out if out.ndim else out[()]


def link_weight(dist: np.ndarray, q_min: float, q_max: float) -> np.ndarray:
    """f_N (eq. 10): 1 up to q_min, exp(-5 (d - q_min) / (q_max - q_min)) on (q_min, q_max],
    0 beyond."""
    decay = (dist > q_min) & (dist <= q_max)
    return np.where(dist <= q_min, 1.0, np.where(decay, np.exp(-5.0 * (dist - q_min) / (q_max - q_min)), 0.0))


def network_matrix(points: np.ndarray, q_min: float, q_max: float) -> np.ndarray:
    """f_N between every two of points (n, d): (n, n), zero diagonal (no self-links)."""
    f = link_weight(distances(points, points), q_min, q_max)
    np.fill_diagonal(f, 0.0)
    return f
