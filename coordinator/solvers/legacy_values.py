"""TEMPORARY adapter: the string-keyed Parameter values of the cvxpy StepProblem back to the
typed StepData, while the planner still hands SdpStep a values dict (planner._ValuesStep,
formulation.values.parameter_values). Delete with that wrapper.

The dense pair arrays of the values dict (one row per pair i < j, in np.triu_indices order;
an inactive row has a zero direction or offset) become sparse pair sets.
"""

from __future__ import annotations

import numpy as np

from coordinator.solvers.data import BandCaps, Linear, NetworkLmi, PairCones, PairLinear, PairRows, StepData
from coordinator.solvers.outcome import OFF

INACTIVE = -1.0  # formulation.collision.INACTIVE (that module imports cvxpy)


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
