"""TEMPORARY adapter between the planner's string-keyed Parameter values (today's
StepProblem.solve(values)) and the typed StepData, until the planner builds StepData itself and
StepProblem.solve(data) lands: SdpStep accepts a values dict (data_from_values) and hands its
Clarabel fallback a values dict (values_from_data). Delete with the values dict.

The dense pair arrays of the values dict (one row per pair i < j, in np.triu_indices order;
an inactive row has a zero direction or offset) become sparse pair sets and back.
"""

from __future__ import annotations

import numpy as np

from coordinator.solvers.data import BandCaps, Linear, NetworkLmi, PairCones, PairLinear, PairRows, StepData
from coordinator.solvers.outcome import OFF

INACTIVE = -1.0  # formulation.collision.INACTIVE (that module imports cvxpy)
FREE = 1e3  # formulation.caps.FREE


def _stack(values: dict, prefix: str, d: int) -> np.ndarray:
    return np.stack([np.asarray(values[f"{prefix}{k}"], dtype=float) for k in range(d)], axis=-1)


def _linear(values: dict, name: str, d: int) -> Linear | None:
    if f"f_{name}" not in values:
        return None
    return Linear(np.asarray(values[f"f_{name}"], dtype=float), _stack(values, f"g_{name}_", d))


def data_from_values(shape, values: dict) -> StepData:
    """StepData of a values dict (rows switched off by their neutral values are left out)."""
    n, d = shape.n, shape.d
    rho = np.asarray(values["rho"], dtype=float)
    network = None
    if shape.network and "net_f" in values:
        network = NetworkLmi(PairLinear(np.asarray(values["net_f"], dtype=float), _stack(values, "net_g_", d)),
                             float(values.get("b_net", OFF)))
    i, j = np.triu_indices(n, 1)
    links = collision = band = None
    if "link_p" in values:
        p, cap = np.asarray(values["link_p"], dtype=float), np.asarray(values["link_cap"], dtype=float)
        on = np.any(p != 0.0, axis=1) | (cap < rho[i] + rho[j])
        links = PairCones(i[on], j[on], p[on], cap[on], np.zeros(int(on.sum()), dtype=bool))
    if "col_rhs" in values:
        u = _stack(values, "col_u_", d)
        on = np.any(u != 0.0, axis=1)
        push = np.asarray(values.get("col_push", np.full(i.size, INACTIVE)), dtype=float)
        collision = PairRows(i[on], j[on], u[on], np.asarray(values["col_rhs"], dtype=float)[on],
                             np.where(push[on] > INACTIVE, push[on], OFF), float(values.get("w_sep", 0.0)))
    if "band_p" in values:
        bp, low = np.asarray(values["band_p"], dtype=float), np.asarray(values["band_low"], dtype=float)
        on = np.flatnonzero(np.any(bp != 0.0, axis=1) | (low > -0.5))
        band = BandCaps(on // shape.m, on % shape.m, bp[on], np.asarray(values["band_u"], dtype=float)[on],
                        np.asarray(values["band_cap"], dtype=float)[on], low[on])
    b_seen = values.get("b_seen")
    return StepData(rho=rho, at=_linear(values, "at", d), b_cov=float(values["b_cov"]),
                    acquire=float(values.get("w_acq", 0.0)) > 0.0, obj=_linear(values, "obj", d),
                    seen=_linear(values, "seen", d), b_seen=None if b_seen is None else np.asarray(b_seen),
                    network=network, links=links, collision=collision, band=band)


def _put(out: dict, prefix: str, lin: Linear) -> None:
    out[f"f_{prefix}"] = lin.f
    out.update({f"g_{prefix}_{k}": lin.g[..., k] for k in range(lin.g.shape[-1])})


def values_from_data(shape, data: StepData) -> dict:
    """The values dict of StepData for today's StepProblem(shape); ValueError for pair cones
    without the network (StepProblem has link caps only with it)."""
    n, m, d = shape.n, shape.m, shape.d
    out: dict = {"rho": data.rho, "b_cov": data.b_cov, "w_obj": 0.0 if data.acquire else 1.0,
                 "w_acq": 1.0 if data.acquire else 0.0}
    _put(out, "at", data.at)
    if data.obj is not None and shape.objective_tails:
        _put(out, "obj", data.obj)
    if data.seen is not None and data.b_seen is not None:
        _put(out, "seen", data.seen)
        out["b_seen"] = np.asarray(data.b_seen, dtype=float)
    if data.network is not None and shape.network:
        out["net_f"] = data.network.weights.f
        out.update({f"net_g_{k}": data.network.weights.g[..., k] for k in range(d)})
        out["b_net"] = data.network.bound
    pair = (lambda a, b: a * n - a * (a + 1) // 2 + b - a - 1)  # index of (a, b), a < b, in triu order
    P = n * (n - 1) // 2
    if data.links is not None and data.links.size:
        if not shape.network:
            raise ValueError("values_from_data: pair cones need the network in today's StepProblem")
        L, lp, cap = data.links, np.zeros((P, d)), np.full(P, FREE)
        e = pair(L.i, L.j)
        lp[e] = L.p
        np.minimum.at(cap, e, L.cap)
        out.update(link_p=lp, link_cap=cap)
    if data.collision is not None and shape.collision:
        c, u, rhs, push = data.collision, np.zeros((P, d)), np.full(P, INACTIVE), np.full(P, INACTIVE)
        e = pair(c.i, c.j)
        u[e], rhs[e] = c.u, c.rhs
        if c.push is not None:
            push[e] = np.where(c.push > 0.5 * OFF, c.push, INACTIVE)
        out.update({f"col_u_{k}": u[:, k] for k in range(d)}, col_rhs=rhs, col_push=push, w_sep=c.w_sep)
    if data.band is not None and data.band.size and shape.band_caps:
        b, r = data.band, data.band.agent * m + data.band.target
        bp, bu, cap, low = np.zeros((n * m, d)), np.zeros((n * m, d)), np.full(n * m, FREE), np.full(n * m, INACTIVE)
        bp[r], bu[r], cap[r], low[r] = b.p, b.u, b.cap, b.low
        out.update(band_p=bp, band_u=bu, band_cap=cap, band_low=low)
    return out
