"""The per-step planner: Planner(config).step(agents, targets) -> Plan.

One step:
1. check the input; assess the guarantees exactly at the current positions;
2. a guarantee that holds now is promised for the next step (its bound is the margin); one
   that does not hold yet is being acquired (bound off). While coverage is acquired the
   objective is "maximise the coverage metric" with a share of the Gaussian tails, so agents
   that see nothing are pulled toward the targets, and every target seen now stays seen;
   while separation is acquired, pairs closer than d_min are pushed apart (a soft row);
   while tracking (SDP) the objective's graph keeps a small share of the tails
   (sensing.track_tails) and coverage is a second LMI on the band weights;
3. solve the convex program (built once per team shape, re-solved with new Parameters);
4. judge the candidate with the exact weights at the new positions (the fallback ladder):
   - it lost radio links past q_max or tracks past the band's edge (the weights' cliffs, which
     the linearisation cannot see) and was rejected: cap those pairs (exact cones, see
     formulation/caps.py) and re-solve, up to `link_cap_rounds` times;
   - a promised guarantee fails, or (trust region, while tracking an ascent objective) the
     exact metric gains less than `accept_ratio` of the linearised gain: shrink the step bound
     and re-solve (`max_backtracks` times); a linearised gain of ~0 is a stationary point:
     hold ("converged");
   - the solver fails (error, infeasible, non-finite): re-solve once with the step shrunk;
   - else hold position (always safe: every guarantee that holds now holds at dx = 0).
It never raises for an infeasible or failed solve and never returns a non-finite waypoint.
The trust-region fraction and the link caps are remembered per team shape between steps.
"""

from __future__ import annotations

import time

import numpy as np

from coordinator import graph
from coordinator.config import PlannerConfig
from coordinator.errors import ConfigError, InputError
from coordinator.formulation import fast_step
from coordinator.solvers import sdp_step as sdp_fast
from coordinator.formulation.base import OFF, SolveOutcome
from coordinator.formulation.collision import collision_values
from coordinator.formulation.caps import at_risk, band_values, link_values, lost_links
from coordinator.formulation.problem import ProblemShape, StepProblem
from coordinator.objectives import OBJECTIVES
from coordinator.plan import Plan, PlanReport, _Ladder, _Memory, _Model, _array
from coordinator.weights import (Weights, agent_weights, linearised, network_weights, observed, target_band,
                                 target_weights)

# A linearised gain per full step bound below this (relative to the metric, at least 1) is a
# stationary point of the model: the planner holds ("converged"). The gain at a fraction s of
# the step bound is at least s times the gain at the full bound (the model is convex and dx = 0
# is feasible), so gain / s bounds the full-step gain from above.
STATIONARY = 1e-7
# A step whose exact gain is at least this share of the predicted gain grows the trust region.
GROW_RATIO = 0.75


class Planner:
    """Plans one step at a time for a team of any size (a problem is built per team shape)."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        c = config
        self.fast = fast_step.eligible(c.formulation, c.network is not None, c.collision is not None,
                                       c.coverage is not None, c.objective)
        name = c.solver.name.upper()
        if name == fast_step.FAST and not self.fast:
            raise ConfigError("solver.name: FAST solves the SOCP without network, collision and k-coverage, "
                              f"with objective max_lambda2_visibility or max_min_coverage; got {c.formulation!r}")
        self.fast = self.fast and name in (fast_step.FAST, fast_step.AUTO)
        self.sdp_fast = (name == fast_step.AUTO and sdp_fast.available()
                         and sdp_fast.eligible(c.formulation, c.objective, c.coverage is not None,
                                               c.collision is not None, c.sensing.agent_agent))
        self._solver = fast_step.cvxpy_solver(c.solver.name)
        self._options = c.solver.options_dict()
        self._problems: dict[tuple[int, int], object] = {}
        self._memory: dict[tuple[int, int], _Memory] = {}
        self._speeds: dict[int, np.ndarray] = {}
        self._last_metric: tuple[object, float] = (None, 0.0)

    def problem_for(self, n: int, m: int):
        """The step's program for n agents and m targets, built once per team shape:
        solve_socp_fast's (solver FAST, or AUTO where it applies), the structured SDP interior
        point of our own (AUTO, from sdp_fast.MIN_AGENTS agents), else the cvxpy DPP problem."""
        key = (n, m)
        if key not in self._problems:
            shape = self._shape(n, m)
            if self.fast:
                self._problems[key] = fast_step.FastSocpStep(shape)
            elif self.sdp_fast and n >= sdp_fast.MIN_AGENTS:
                self._problems[key] = sdp_fast.SdpStep(shape)
            else:
                self._problems[key] = StepProblem(shape)
        return self._problems[key]

    def _shape(self, n: int, m: int) -> ProblemShape:
        c = self.config
        ks = c.coverage.k_per_target(m) if c.coverage else None
        return ProblemShape(n=n, m=m, d=c.dim, formulation=c.formulation, objective=c.objective,
                            agent_agent=c.sensing.agent_agent, network=c.network is not None,
                            coverage_ks=ks, coverage_method=c.coverage.method if c.coverage else "combinations",
                            collision=c.collision is not None, objective_tails=self._split(),
                            band_caps=c.formulation == "sdp")

    def step(self, agent_positions: np.ndarray, target_positions: np.ndarray,
             speeds: np.ndarray | None = None) -> Plan:
        """Plan the next step. agents (n, d), targets (m, d); speeds (n,) overrides the
        configured speeds (e.g. live agents). Returns the waypoints (n, d) and a report."""
        start = time.perf_counter()
        x, o = self._check(agent_positions, target_positions)
        n, m = x.shape[0], o.shape[0]
        rho_full = self._rho(n, speeds)
        band = target_band(x, o, self.config.sensing)
        now = graph.assess(self.config, x, o, band=band, diagnostics=False)
        promised = {k: v for k, v in now.guarantees().items() if v}
        model = self._model(x, o, tracking=now.coverage, band=band[0])
        values = self._values(x, o, model, now, rho_full, band[0])
        memory = self._memory_for(n, m)
        self._remember(memory, x, rho_full)  # caps remembered from an earlier step must still apply here
        ladder, outcome = self._descend(x, o, model, values, now, promised, rho_full, memory)
        held = outcome is None or ladder.judged is None
        if held:  # the plan is x itself: the assessment at x (with the diagnostics, where they add any)
            dx = np.zeros(x.shape)
            new_x = x + dx
            new = graph.assess(self.config, x, o, band=band) if graph.diagnostics_extra(self.config, n, m) else now
        else:  # the accepted candidate was judged at x + dx: its positions and assessment
            dx, (new_x, new) = outcome.dx, ladder.judged
        self._remember(memory, new_x, rho_full)
        extra = {"step_scale": ladder.scale if outcome is not None else 0.0,
                 "capped_links": int(np.count_nonzero(memory.capped)), "solves": ladder.solves, "trust_scale": memory.scale}
        return self._plan(x, new_x, dx, model, outcome, ladder, (now.coverage, new), promised, start, extra)

    def _memory_for(self, n: int, m: int) -> _Memory:
        """The memory of this team shape (link caps only with the network: P = n(n-1)/2 flags)."""
        if (n, m) not in self._memory:
            pairs = n * (n - 1) // 2 if self.config.network is not None else 0
            self._memory[(n, m)] = _Memory(capped=np.zeros(pairs, dtype=bool))
        return self._memory[(n, m)]

    # -- the fallback ladder ------------------------------------------------------------------

    def _descend(self, x, o, model, values, now, promised, rho_full, memory) -> tuple[_Ladder, SolveOutcome | None]:
        """Solve, judge, and climb down the ladder until a step is accepted or the planner holds."""
        c = self.config
        problem = self.problem_for(x.shape[0], o.shape[0])
        tested = self._trust_tested(now)
        ladder = _Ladder(scale=memory.scale if tested else 1.0, tracks=np.zeros((x.shape[0], o.shape[0]), dtype=bool))
        base = self._metric(model) if tested else None
        while True:
            self._cap_values(values, x, o, rho_full, memory, ladder)
            values["rho"] = rho_full if ladder.scale == 1.0 else rho_full * ladder.scale
            outcome = problem.solve(values, self._solver, self._options)
            ladder.solves += 1
            if outcome.solver_ms is not None:  # a rejected candidate's solve counts too
                ladder.solver_ms = (ladder.solver_ms or 0.0) + outcome.solver_ms
            verdict, detail = self._judge(x, o, model, outcome, now, promised, base, memory, ladder)
            if verdict == "accept":
                ladder.status = outcome.status if ladder.solves == 1 else f"{outcome.status}:backtracked"
                grow = ladder.ratio >= GROW_RATIO
                memory.scale = (min(1.0, ladder.scale / c.shrink) if grow else ladder.scale) if tested else 1.0
                return ladder, outcome
            if verdict == "stationary":
                ladder.status = "converged"
                return ladder, None
            if not self._retry(ladder, verdict, detail, memory, tested):
                return ladder, None

    def _retry(self, ladder: _Ladder, verdict: str, detail: str, memory: _Memory, tested: bool) -> bool:
        """Take the next rung for a rejected candidate; False: hold position."""
        c = self.config
        ladder.status = f"hold:{detail}"
        if verdict == "cap" and ladder.cap_rounds < c.link_cap_rounds:
            ladder.cap_rounds += 1
            return True
        if verdict == "failed":  # caps are feasible at dx = 0, but drop them for the retry all the same
            ladder.failures += 1
            ok = ladder.failures <= 1
            memory.capped[:] = False
            ladder.tracks[:] = False
        else:
            ladder.backtracks += 1
            ok = ladder.backtracks <= c.max_backtracks
        ladder.scale *= c.shrink
        if tested and verdict == "no_progress":
            memory.scale = max(c.min_scale, ladder.scale)
            ok = ok and ladder.scale >= c.min_scale
        return ok

    def _judge(self, x, o, model, outcome, now, promised, base, memory, ladder) -> tuple[str, str]:
        """The verdict on a candidate: accept, stationary, cap, shrink, no_progress or failed.
        While coverage is acquired, a target seen now must stay seen ("seen" below)."""
        if not outcome.ok:
            return "failed", outcome.status
        new_x = x + outcome.dx
        band = target_band(new_x, o, self.config.sensing, gradient=False)
        new = graph.assess(self.config, new_x, o, band=band)
        ladder.judged = (new_x, new)
        holds = new.guarantees()
        broken = [k for k in promised if not holds.get(k, False)]
        if not now.coverage and np.any((np.asarray(now.observers) > 0) & (np.asarray(new.observers) == 0)):
            broken.append("seen")
        if broken:
            verdict, detail = "shrink", "verify_failed:" + ",".join(broken)
        elif base is None:
            return "accept", ""
        else:
            predicted = (outcome.t if outcome.t is not None else base) - base
            if predicted <= STATIONARY * ladder.scale * max(1.0, abs(base)):
                return "stationary", ""
            gained = self._check_metric(new_x, o, band[0]) - base
            ladder.ratio = gained / predicted
            if ladder.ratio >= self.config.accept_ratio:
                return "accept", ""
            verdict, detail = "no_progress", "no_progress"
        if self._cap_losses(x, o, new_x, model, promised, detail, memory, ladder):
            return "cap", detail
        return verdict, detail

    def _cap_losses(self, x, o, new_x, model, promised, detail, memory, ladder) -> bool:
        """Cap the radio links and (while coverage is promised) the tracks the rejected
        candidate lost at a cliff; True if any new cap was added."""
        added = False
        if model.net is not None and x.shape[0] > 1:
            lost = lost_links(model.net.f, network_weights(new_x, self.config.network).f) & ~memory.capped
            memory.capped |= lost
            added = bool(lost.any())
        if self.config.formulation == "sdp" and ("coverage" in promised or "seen" in detail):
            s = self.config.sensing
            lost_t = observed(x, o, s) & ~observed(new_x, o, s) & ~ladder.tracks
            ladder.tracks |= lost_t
            added = added or bool(lost_t.any())
        return added

    def _cap_values(self, values, x, o, rho_full, memory, ladder) -> None:
        """The caps' parameter values for this solve (links: remembered; tracks: this step)."""
        s = self.config.sensing
        if self.config.formulation == "sdp":
            values.update(band_values(x, o, rho_full, ladder.tracks, s.standoff - s.tolerance_low,
                                      s.standoff + s.tolerance_high))
        if self.config.network is not None and x.shape[0] > 1:
            values.update(link_values(x, rho_full, memory.capped, self.config.network.q_max))

    def _trust_tested(self, now: graph.Assessment) -> bool:
        """The trust region applies while tracking (coverage and separation held) an ascent objective."""
        c = self.config
        return (c.trust_region and OBJECTIVES[c.objective].ascent and now.coverage
                and now.separation is not False)

    def _remember(self, memory: _Memory, new_x: np.ndarray, rho_full: np.ndarray) -> None:
        """Keep only the caps on links that can still pass q_max within one step."""
        if self.config.network is not None and new_x.shape[0] > 1:
            memory.capped &= at_risk(new_x, rho_full, self.config.network.q_max)

    # -- pieces -------------------------------------------------------------------------------

    def _check(self, agents: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = _array("agent_positions", agents, self.config.dim)
        o = _array("target_positions", targets, self.config.dim)
        if self.config.coverage is not None:
            ks = self.config.coverage.k_per_target(o.shape[0])
            if max(ks) > x.shape[0]:
                raise InputError(f"coverage.k: expected k <= number of agents ({x.shape[0]}), got {max(ks)}")
        return x, o

    def _rho(self, n: int, speeds: np.ndarray | None) -> np.ndarray:
        """The full step bounds (n,) in length units: speed * dt."""
        if speeds is None:
            if n not in self._speeds:
                self._speeds[n] = np.asarray(self.config.speeds_for(n)) * self.config.dt
            return self._speeds[n]
        try:
            v = np.array(speeds, dtype=float)
        except (TypeError, ValueError):
            v = np.full(0, np.nan)
        if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise InputError(f"speeds: expected shape ({n},) of finite numbers >= 0, got {np.shape(speeds)}")
        return v * self.config.dt

    def _split(self) -> bool:
        """The objective's visibility graph has weights of its own (a second LMI, see
        ProblemShape.objective_tails): SDP, no k-coverage, visibility metric, tails kept."""
        c = self.config
        return (c.formulation == "sdp" and c.coverage is None and OBJECTIVES[c.objective].metric == "visibility"
                and (c.sensing.track_tails > 0.0 or not c.sensing.cutoff))

    def _model(self, x: np.ndarray, o: np.ndarray, tracking: bool, network: bool = True,
               band: Weights | None = None, check: bool = False) -> _Model:
        """The weights to linearise at x (n, d), o (m, d): the guarantee's and the objective's
        (band: the band weights at x, reused where the model asks for exactly those; check:
        only the weights are read, band may have no gradient)."""
        s = self.config.sensing
        configured = 0.0 if s.cutoff else 1.0
        tails = max(s.track_tails if tracking else s.acquire_tails, configured)
        outside = configured if tracking else max(s.acquire_tails, configured)
        if self._split():
            at = band if band is not None else target_weights(x, o, s, outside=0.0)
            obj = target_weights(x, o, s, outside=tails)
        else:
            at = obj = band if band is not None and outside == 0.0 else target_weights(x, o, s, outside=outside)
        net = network_weights(x, self.config.network) if self.config.network and network else None
        aa = None
        if self.config.formulation == "sdp" or (not check and graph.visibility_reported(self.config, *x.shape[:1], o.shape[0])):
            aa = agent_weights(x, s, outside=None if tracking else max(s.acquire_tails, configured))
        return _Model(at=at, obj=obj, aa=aa, net=net)

    def _values(self, x: np.ndarray, o: np.ndarray, model: _Model, now: graph.Assessment, rho: np.ndarray,
                band: Weights) -> dict:
        c, d = self.config, x.shape[1]
        vals: dict[str, object] = {"f_at": model.at.f, "G_at": model.at.g}
        if not self.fast:  # FastSocpStep reads G_at (and adds the columns for its cvxpy fallback)
            vals.update({f"g_at_{k}": model.at.g[..., k] for k in range(d)})
        if self._split():
            vals["f_obj"] = model.obj.f
            vals.update({f"g_obj_{k}": model.obj.g[..., k] for k in range(d)})
        if isinstance(c.sensing.agent_agent, str) and model.aa is not None:
            vals["aa_f"] = model.aa.f
            vals.update({f"aa_g_{k}": model.aa.g[..., k] for k in range(d)})
        vals["b_cov"] = min(c.margin, 0.5 * self._coverage_value(model)) if now.coverage else OFF
        vals.update(self._seen_values(band, now))
        if model.net is not None:
            vals["net_f"] = model.net.f
            vals.update({f"net_g_{k}": model.net.g[..., k] for k in range(d)})
            vals["b_net"] = min(c.margin, 0.5 * now.lambda2_network) if now.connectivity else OFF
        if c.collision is not None:
            vals.update(collision_values(x, rho, c.collision.d_min, push=now.separation is False))
        vals["w_obj"], vals["w_acq"] = (1.0, 0.0) if now.coverage else (0.0, 1.0)
        return vals

    def _seen_values(self, band: Weights, now: graph.Assessment) -> dict:
        """While coverage is acquired, every target seen now stays seen: sum_i f_band(i, j) >=
        b_seen_j on the linearised band weights (OFF for unseen targets and while tracking)."""
        if now.coverage:  # tracking: no seen rows (the problem's neutral values switch them off)
            return {}
        total = band.f.sum(axis=0)
        keep = (np.asarray(now.observers) > 0) & (total > 0.0)
        out = {"f_seen": band.f, "b_seen": np.where(keep, np.minimum(self.config.margin, 0.5 * total), OFF)}
        out.update({f"g_seen_{k}": band.g[..., k] for k in range(band.g.shape[-1])})
        return out

    def _coverage_value(self, model: _Model) -> float:
        """The coverage guarantee's value at dx = 0 under the model weights (what b_cov bounds)."""
        c = self.config
        if c.coverage is None and c.formulation == "sdp":
            return graph.lambda2(graph.visibility_laplacian(model.at.f, model.aa.f))
        if model.obj is model.at:  # the same weights and the same function as _metric
            return self._metric(model)
        return graph.t_metric(c, model.at.f, None if model.aa is None else model.aa.f)

    def _metric(self, model: _Model) -> float:
        """What the epigraph variable t stands for, exactly, with the objective's weights
        (remembered for the last model: the step asks for it twice)."""
        if self._last_metric[0] is not model:
            self._last_metric = (model, graph.t_metric(self.config, model.obj.f, None if model.aa is None else model.aa.f))
        return self._last_metric[1]

    def _check_metric(self, new_x: np.ndarray, o: np.ndarray, band: Weights) -> float:
        """_metric of the model at new_x (tracking, the band weights `band` at new_x given)."""
        if self.config.formulation == "socp" and self.config.sensing.cutoff:  # that model's weights are the band's
            return graph.t_metric(self.config, band.f, None)
        return self._metric(self._model(new_x, o, tracking=True, network=False, band=band, check=True))

    def _plan(self, x, new_x, dx, model, outcome: SolveOutcome | None, ladder: _Ladder, states, promised,
              start, extra) -> Plan:
        """The plan (waypoints new_x = x + dx) and its report; states = (tracking, the assessment
        at new_x)."""
        tracking, new = states
        lam_v_lin = None
        if model.aa is not None:
            lam_v_lin = graph.lambda2(graph.visibility_laplacian(linearised(model.at, dx), linearised(model.aa, dx, dx)))
        lam_n_lin = None
        if model.net is not None:
            lam_n_lin = graph.lambda2(graph.laplacian(linearised(model.net, dx, dx)))
        report = PlanReport(
            status=ladder.status, mode="track" if tracking else "acquire",
            objective=self._objective_value(new, dx), objective_linear=None if outcome is None else outcome.t,
            lambda2_visibility=new.lambda2_visibility, lambda2_visibility_linear=lam_v_lin,
            lambda2_network=new.lambda2_network, lambda2_network_linear=lam_n_lin,
            lambda2_targets=new.lambda2_targets, observers=new.observers, min_distance=new.min_distance,
            solve_ms=1e3 * (time.perf_counter() - start),
            solver_ms=ladder.solver_ms, backtracks=ladder.backtracks,
            promised=promised, guarantees=new.guarantees(), **extra)
        return Plan(waypoints=new_x, report=report)

    def _objective_value(self, new: graph.Assessment, dx: np.ndarray) -> float:
        """The maximised quantity, exact, at the new positions (the paper's -Psi for its objective)."""
        c = self.config
        if c.objective == "min_motion":
            return float(np.linalg.norm(dx, axis=1).sum())
        if c.coverage is not None or c.formulation == "socp" or OBJECTIVES[c.objective].metric == "coverage":
            return float(min(new.lambda2_targets)) / (1.0 if c.coverage is not None else 2.0)
        return new.lambda2_visibility
