"""The objective registry: a name (as written in scenario files) -> how to build it.

Every formulation exposes an epigraph variable t bounded by a coverage metric (see
coordinator.formulation.problem): lambda2 of the linearised visibility graph, the per-target
lambda2 or weight, ... `metric` says which one t stands for under this objective. `build`
returns the convex expression to MINIMISE, given the formulation's context (cvxpy objects:
ctx.cp, ctx.dx (n, d) the step, ctx.t). While a guarantee is still being acquired the planner
maximises t instead (see Planner), so every objective first reaches coverage, then optimises.
For an `ascent` objective (maximise t) the planner accepts a step only when the exact value of
t's metric improves by a fair share of the linearised promise (a trust region, see Planner).
A `descent` objective is judged the same way by its own exact value: the planner accepts a
step when the exact decrease is a fair share of the model's predicted decrease
(min_trace_covariance: coordinator.information); its cost carries its own Parameters, which
are neutral (zero cost) while a guarantee is acquired, instead of the factor w_obj.
Registering one here is all it takes to make it selectable from a scenario file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class Objective:
    name: str
    metric: str  # "visibility" or "coverage": what the epigraph variable t is bounded by
    build: Callable[[Any], Any]
    doc: str
    ascent: bool = True  # the objective is "maximise t": the planner's trust region tests its progress
    descent: bool = False  # minimised and judged by its exact value (trust region on the exact decrease)


def _neg_t(ctx: Any) -> Any:
    return -ctx.t


def _motion(ctx: Any) -> Any:
    return ctx.cp.sum(ctx.cp.norm(ctx.dx, 2, axis=1))


def _trace(ctx: Any) -> Any:
    from coordinator.formulation.trace import add_trace  # cvxpy only where a cvxpy problem is built

    return add_trace(ctx)


OBJECTIVES: dict[str, Objective] = {
    o.name: o
    for o in (
        Objective("max_lambda2_visibility", "visibility", _neg_t,
                  "maximise lambda2 of the linearised visibility graph (the paper's Psi = -lambda2(L_V)); "
                  "SOCP: the smallest bi-nodal weight (eq. 20); k-coverage: the smallest per-target lambda2"),
        Objective("max_min_coverage", "coverage", _neg_t,
                  "maximise the smallest per-target coverage: the bi-nodal weight mean_i f_V^t (SDP, SOCP), "
                  "lambda2 of the target's combination graph (k-coverage, combinations) or its smallest "
                  "combination weight (sum_smallest)"),
        Objective("min_motion", "visibility", _motion,
                  "least total motion sum_i ||dx_i|| subject to the guarantees", ascent=False),
        Objective("min_trace_covariance", "visibility", _trace,
                  "least expected sum_j tr(P+_j) of the targets' covariances after the step's measurements "
                  "(coordinator.information; SDP: the information linearised, tr_inv by Schur-complement LMIs; "
                  "SOCP: the linearised trace, a linear cost with agent-diagonal Gauss-Newton terms) subject "
                  "to the guarantees", ascent=False, descent=True),
    )
}
