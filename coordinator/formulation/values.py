"""StepData (coordinator.solvers.data, sparse) -> the Parameter values of the cvxpy StepProblem,
which carries every agent pair (dense: P = n(n-1)/2 rows, the reference for small teams).

A pair (i, j), i < j, is row i n - i(i+1)/2 + (j - i - 1) of the pair arrays (np.triu_indices
order); an agent-target pair (a, j) is row a m + j of the band arrays. Rows a StepData leaves
out get their neutral values (never binding).
"""

from __future__ import annotations

import numpy as np

from coordinator.formulation.caps import FREE
from coordinator.formulation.collision import INACTIVE
from coordinator.formulation.trace import trace_values
from coordinator.solvers.data import Linear, PairLinear, StepData
from coordinator.solvers.outcome import OFF


def pair_index(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Row of the pairs (i, j), i < j, in np.triu_indices(n, 1) order."""
    i, j = np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64)
    return i * n - (i * (i + 1)) // 2 + (j - i - 1)


def parameter_values(data: StepData, shape) -> dict[str, object]:
    """Every Parameter value of StepProblem(shape) for this step's data."""
    n, m, d = data.n, data.m, data.d
    vals: dict[str, object] = {"rho": np.asarray(data.rho, dtype=float), "b_cov": float(data.b_cov)}
    vals.update(_linear("at", data.at))
    vals["w_obj"], vals["w_acq"] = (0.0, 1.0) if data.acquire else (1.0, 0.0)
    if shape.objective_tails:
        vals.update(_linear("obj", data.obj if data.obj is not None else data.at))
    if isinstance(shape.agent_agent, str):
        vals.update(_pairs("aa", data.aa if data.aa is not None else _zero_pairs(n, d)))
    if data.seen is not None and data.b_seen is not None:
        vals.update(_linear("seen", data.seen))
        vals["b_seen"] = np.asarray(data.b_seen, dtype=float)
    if shape.network:
        net = data.network
        vals.update(_pairs("net", net.weights if net is not None else _zero_pairs(n, d)))
        vals["b_net"] = float(net.bound) if net is not None else OFF
    if getattr(shape, "link_cones", shape.network) and data.links is not None and n > 1:
        vals.update(_links(data, n, d))
    if shape.band_caps and data.band is not None:
        vals.update(_band(data, n, m, d))
    if shape.collision and data.collision is not None and n > 1:
        vals.update(_collision(data, n, d))
    if shape.objective == "min_trace_covariance":
        vals.update(trace_values(data.trace, n, m, d, shape.formulation))
    return vals


def _linear(prefix: str, w: Linear) -> dict[str, np.ndarray]:
    out = {f"f_{prefix}": np.asarray(w.f, dtype=float)}
    out.update({f"g_{prefix}_{k}": np.ascontiguousarray(w.g[..., k]) for k in range(w.g.shape[-1])})
    return out


def _pairs(prefix: str, w: PairLinear) -> dict[str, np.ndarray]:
    out = {f"{prefix}_f": np.asarray(w.f, dtype=float)}
    out.update({f"{prefix}_g_{k}": np.ascontiguousarray(w.g[..., k]) for k in range(w.g.shape[-1])})
    return out


def _zero_pairs(n: int, d: int) -> PairLinear:
    return PairLinear(f=np.zeros((n, n)), g=np.zeros((n, n, d)))


def _links(data: StepData, n: int, d: int) -> dict[str, np.ndarray]:
    P = n * (n - 1) // 2
    rows = pair_index(n, data.links.i, data.links.j)
    p, cap = np.zeros((P, d)), np.full(P, FREE)
    p[rows], cap[rows] = data.links.p, data.links.cap
    return {"link_p": p, "link_cap": cap}


def _band(data: StepData, n: int, m: int, d: int) -> dict[str, np.ndarray]:
    b, rows = data.band, data.band.agent * m + data.band.target
    p, u = np.zeros((n * m, d)), np.zeros((n * m, d))
    cap, low = np.full(n * m, FREE), np.full(n * m, INACTIVE)
    p[rows], u[rows], cap[rows], low[rows] = b.p, b.u, b.cap, b.low
    return {"band_p": p, "band_u": u, "band_cap": cap, "band_low": low}


def _collision(data: StepData, n: int, d: int) -> dict[str, object]:
    c, P = data.collision, n * (n - 1) // 2
    rows = pair_index(n, c.i, c.j)
    u, rhs, push = np.zeros((P, d)), np.full(P, INACTIVE), np.full(P, INACTIVE)
    u[rows], rhs[rows] = c.u, c.rhs
    if c.push is not None:
        push[rows] = np.where(c.push > 0.5 * OFF, c.push, INACTIVE)
    out: dict[str, object] = {f"col_u_{k}": np.ascontiguousarray(u[:, k]) for k in range(d)}
    out.update({"col_rhs": rhs, "col_push": push, "w_sep": float(c.w_sep) if c.push is not None else 0.0})
    return out
