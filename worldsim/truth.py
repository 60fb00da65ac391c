"""What the world-sim measures on the truth in an estimation run (issue #15), next to the
coordinator's view on its estimates: a TruthReport per step.

Step k's report compares the coordinator's TargetEstimates(k) (the filter after step k's
measurements) with the true targets at step k, and counts coverage where it happens: the
positions the coordinator planned for the agents (the report's waypoints, where they are
at time k + 1) against the true targets at time k + 1 -- the coordinator plans against its
estimates predicted to k + 1, so this is its own coverage guarantee with the truth in the
place of the prediction. A target is covered when at least k of the agents see it inside
the band (eq. 8; k = 1 without a [coverage] table). Per target: the distance between the
estimate and the truth, the trace of the estimate's position covariance, and the position
NEES e^T P^-1 e (dof = dim); None before the first fix. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from swarm import protocol as P
from swarm.scenario import Scenario
from swarm.visibility import distances, in_band


def truth_report(sc: Scenario, step: int, t_ns: int, agents: np.ndarray, truth: np.ndarray,
                 truth_next: np.ndarray, estimates: P.TargetEstimates | None) -> P.TruthReport:
    """The TruthReport of step ``step``: agents (n, d) the planned positions, truth (m, d)
    the targets at step k, truth_next (m, d) at step k + 1."""
    s, m, d = sc.sensing, len(truth), sc.dim
    agents = np.asarray(agents, dtype=float).reshape(-1, d)
    seen = in_band(distances(agents, np.asarray(truth_next, dtype=float).reshape(m, d)),
                   s.standoff, s.tolerance_low, s.tolerance_high)
    observers = seen.sum(axis=0).astype(int)
    ks = np.asarray(sc.coverage.k if sc.coverage is not None else (1,) * m)
    error: list[float | None] = [None] * m
    trace: list[float | None] = [None] * m
    nees: list[float | None] = [None] * m
    if estimates is not None and len(estimates.tracked) == m:
        est = np.asarray(estimates.positions, dtype=float).reshape(m, d)
        cov = np.asarray(estimates.covariances, dtype=float).reshape(m, 2 * d, 2 * d)[:, :d, :d]
        on = np.flatnonzero(estimates.tracked)
        e = (est - truth)[on]
        if len(on):  # every tracked target at once
            q = np.einsum("ti,ti->t", e, np.linalg.solve(cov[on], e[:, :, None])[:, :, 0])
            for j, err, tr, ne in zip(on, np.linalg.norm(e, axis=1), np.trace(cov[on], axis1=1, axis2=2),
                                      np.maximum(q, 0.0)):
                error[j], trace[j], nees[j] = float(err), float(tr), float(ne)
    return P.TruthReport(step=step, t_ns=t_ns, coverage=bool(np.all(observers >= ks)),
                         observers=tuple(int(o) for o in observers), estimate_error=tuple(error),
                         trace_covariance=tuple(trace), nees=tuple(nees))
