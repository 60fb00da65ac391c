"""The objective registry: a name (as written in scenario files) -> how to build it.

Each objective is a function of the formulation's context (coordinator.formulation.base.Context)
returning a cvxpy objective. The functions use only what the context exposes, so adding one
here is all it takes to make it selectable from a scenario file. No cvxpy import at module
level: the context carries cvxpy objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class Objective:
    name: str
    needs: str  # "visibility" (t <= lambda2(L_V)), "coverage" (t <= per-target coverage), "none"
    build: Callable[[Any], Any]
    doc: str


def _max_t(ctx: Any) -> Any:
    return ctx.cp.Maximize(ctx.t)


def _min_motion(ctx: Any) -> Any:
    return ctx.cp.Minimize(ctx.cp.sum(ctx.cp.norm(ctx.dx, 2, axis=1)))


OBJECTIVES: dict[str, Objective] = {
    o.name: o
    for o in (
        Objective("max_lambda2_visibility", "visibility", _max_t,
                  "maximise lambda2 of the linearised visibility graph (the paper's Psi = -lambda2(L_V)); "
                  "SOCP: the smallest bi-nodal weight; k-coverage: the smallest per-target lambda2"),
        Objective("max_min_coverage", "coverage", _max_t,
                  "maximise the smallest per-target coverage: bi-nodal weight (SOCP), lambda2 of the "
                  "target's combination graph (k-coverage, combinations) or smallest combination weight "
                  "(sum_smallest); with k = 1 under the SDP, the smallest per-target total weight"),
        Objective("min_motion", "none", _min_motion,
                  "least total motion sum_i ||dx_i|| subject to the guarantees"),
    )
}
