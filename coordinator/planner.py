"""The per-step planner: Planner(config).step(agents, targets) -> Plan.

One step:
1. check the input; assess the guarantees exactly at the current positions;
2. a guarantee that holds now is promised for the next step (its bound is the margin); one
   that does not hold yet is being acquired (bound off; the objective becomes "maximise the
   coverage metric" and the visibility model keeps its Gaussian tails, so agents that see
   nothing are still pulled toward the targets);
3. solve the convex program (built once per team shape, re-solved with new Parameters);
4. verify with the exact weights at the new positions; if a promised guarantee fails,
   shrink the step bound and re-solve (max_backtracks times), else hold position.
It never raises for an infeasible or failed solve and never returns a non-finite waypoint.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from coordinator import graph
from coordinator.config import PlannerConfig
from coordinator.errors import InputError
from coordinator.formulation.base import OFF, SolveOutcome
from coordinator.formulation.collision import collision_values
from coordinator.formulation.problem import ProblemShape, StepProblem
from coordinator.objectives import OBJECTIVES
from coordinator.weights import Weights, agent_weights, linearised, network_weights, target_weights


@dataclass(frozen=True)
class PlanReport:
    """Diagnostics of one step. lambda2 values are exact (band weights) unless `_linear`."""

    status: str
    mode: str  # "track" (coverage promised) or "acquire" (coverage not yet held)
    objective: float | None
    objective_linear: float | None
    lambda2_visibility: float
    lambda2_visibility_linear: float | None
    lambda2_network: float | None
    lambda2_network_linear: float | None
    lambda2_targets: tuple[float, ...]
    observers: tuple[int, ...]
    min_distance: float | None
    solve_ms: float
    solver_ms: float | None
    backtracks: int
    promised: dict[str, bool] = field(default_factory=dict)
    guarantees: dict[str, bool] = field(default_factory=dict)


@dataclass(frozen=True)
class Plan:
    waypoints: np.ndarray  # (n, d): where each agent must be at the end of the step
    report: PlanReport


@dataclass(frozen=True)
class _Model:
    """The weights the program is linearised with at this step."""

    at: Weights
    aa: Weights
    net: Weights | None


class Planner:
    """Plans one step at a time for a team of any size (a problem is built per team shape)."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self._problems: dict[tuple[int, int], StepProblem] = {}

    def problem_for(self, n: int, m: int) -> StepProblem:
        key = (n, m)
        if key not in self._problems:
            self._problems[key] = StepProblem(self._shape(n, m))
        return self._problems[key]

    def _shape(self, n: int, m: int) -> ProblemShape:
        c = self.config
        ks = c.coverage.k_per_target(m) if c.coverage else None
        return ProblemShape(n=n, m=m, d=c.dim, formulation=c.formulation, objective=c.objective,
                            agent_agent=c.sensing.agent_agent, network=c.network is not None,
                            coverage_ks=ks, coverage_method=c.coverage.method if c.coverage else "combinations",
                            collision=c.collision is not None)

    def step(self, agent_positions: np.ndarray, target_positions: np.ndarray,
             speeds: np.ndarray | None = None) -> Plan:
        """Plan the next step. speeds (n,) overrides the configured speeds (e.g. live agents)."""
        start = time.perf_counter()
        x, o = self._check(agent_positions, target_positions)
        n, m = x.shape[0], o.shape[0]
        rho_full = (np.asarray(self.config.speeds_for(n)) if speeds is None else np.asarray(speeds, float)) * self.config.dt
        now = graph.assess(self.config, x, o)
        promised = {k: v for k, v in now.guarantees().items() if v}
        model = self._model(x, o, tracking=now.coverage)
        values = self._values(x, model, now, rho_full)
        problem = self.problem_for(n, m)
        scale, backtracks, status = 1.0, 0, "hold"
        outcome = None
        while True:
            values["rho"] = rho_full * scale
            outcome = problem.solve(values, self.config.solver.name, self.config.solver.options_dict())
            if outcome.ok:
                new = graph.assess(self.config, x + outcome.dx, o)
                broken = [k for k in promised if not new.guarantees().get(k, False)]
                if not broken:
                    status = outcome.status if backtracks == 0 else f"{outcome.status}:backtracked"
                    break
                status = "hold:verify_failed:" + ",".join(broken)
            else:
                status = f"hold:{outcome.status}"
            if backtracks >= self.config.max_backtracks:
                outcome = None
                break
            backtracks += 1
            scale *= self.config.shrink
        dx = outcome.dx if outcome is not None else np.zeros_like(x)
        return self._plan(x, o, dx, model, outcome, status, now.coverage, promised, backtracks, start)

    # -- pieces -------------------------------------------------------------------------------

    def _check(self, agents: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = _array("agent_positions", agents, self.config.dim)
        o = _array("target_positions", targets, self.config.dim)
        if self.config.coverage is not None:
            ks = self.config.coverage.k_per_target(o.shape[0])
            if max(ks) > x.shape[0]:
                raise InputError(f"coverage.k: expected k <= number of agents ({x.shape[0]}), got {max(ks)}")
        return x, o

    def _model(self, x: np.ndarray, o: np.ndarray, tracking: bool) -> _Model:
        sensing = self.config.sensing
        outside = None if tracking else max(sensing.acquire_tails, 0.0 if sensing.cutoff else 1.0)
        net = network_weights(x, self.config.network) if self.config.network else None
        return _Model(at=target_weights(x, o, sensing, outside=outside),
                      aa=agent_weights(x, sensing, outside=outside), net=net)

    def _values(self, x: np.ndarray, model: _Model, now: graph.Assessment, rho: np.ndarray) -> dict:
        c, d = self.config, x.shape[1]
        vals: dict[str, object] = {"f_at": model.at.f}
        vals.update({f"g_at_{k}": model.at.g[..., k] for k in range(d)})
        if isinstance(c.sensing.agent_agent, str):
            vals["aa_f"] = model.aa.f
            vals.update({f"aa_g_{k}": model.aa.g[..., k] for k in range(d)})
        vals["b_cov"] = min(c.margin, 0.5 * self._coverage_value(model)) if now.coverage else OFF
        if model.net is not None:
            vals["net_f"] = model.net.f
            vals.update({f"net_g_{k}": model.net.g[..., k] for k in range(d)})
            vals["b_net"] = min(c.margin, 0.5 * now.lambda2_network) if now.connectivity else OFF
        if c.collision is not None:
            vals.update(collision_values(x, rho, c.collision.d_min))
        vals["w_obj"], vals["w_acq"] = (1.0, 0.0) if now.coverage else (0.0, 1.0)
        return vals

    def _coverage_value(self, model: _Model) -> float:
        """The coverage guarantee's value at dx = 0 under the model weights (what b_cov bounds)."""
        c, f = self.config, model.at.f
        n, m = f.shape
        if c.coverage is not None:
            ks = c.coverage.k_per_target(m)
            if c.coverage.method == "combinations":
                return min(graph.star_lambda2(graph.combination_matrix(n, k) @ f[:, j]) for j, k in enumerate(ks))
            return min(graph.smallest_combination_weight(f[:, j], k) for j, k in enumerate(ks))
        if c.formulation == "socp":
            return float(f.mean(axis=0).min())
        return graph.lambda2(graph.visibility_laplacian(f, model.aa.f))

    def _plan(self, x, o, dx, model, outcome: SolveOutcome | None, status, tracking, promised, backtracks, start) -> Plan:
        new_x = x + dx
        new = graph.assess(self.config, new_x, o)
        lin_at = linearised(model.at, dx)
        lin_aa = linearised(model.aa, dx, dx)
        lam_v_lin = graph.lambda2(graph.visibility_laplacian(lin_at, lin_aa))
        lam_n_lin = None
        if model.net is not None:
            lam_n_lin = graph.lambda2(graph.laplacian(linearised(model.net, dx, dx)))
        report = PlanReport(
            status=status, mode="track" if tracking else "acquire",
            objective=self._objective_value(new, dx), objective_linear=None if outcome is None else outcome.t,
            lambda2_visibility=new.lambda2_visibility, lambda2_visibility_linear=lam_v_lin,
            lambda2_network=new.lambda2_network, lambda2_network_linear=lam_n_lin,
            lambda2_targets=new.lambda2_targets, observers=new.observers, min_distance=new.min_distance,
            solve_ms=1e3 * (time.perf_counter() - start),
            solver_ms=None if outcome is None else outcome.solver_ms, backtracks=backtracks,
            promised=promised, guarantees=new.guarantees())
        return Plan(waypoints=new_x, report=report)

    def _objective_value(self, new: graph.Assessment, dx: np.ndarray) -> float:
        """The maximised quantity, exact, at the new positions (the paper's -Psi for its objective)."""
        c = self.config
        if c.objective == "min_motion":
            return float(np.linalg.norm(dx, axis=1).sum())
        if c.coverage is not None or c.formulation == "socp" or OBJECTIVES[c.objective].metric == "coverage":
            return float(min(new.lambda2_targets)) / (1.0 if c.coverage is not None else 2.0)
        return new.lambda2_visibility


def _array(name: str, value: object, dim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected an array of shape (count, {dim}) of numbers ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] < 1:
        raise InputError(f"{name}: expected shape (count >= 1, {dim}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, got NaN or inf")
    return arr
