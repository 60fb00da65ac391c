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
     exact metric gains less than `accept_ratio` of the linearised gain (a descent objective,
     min_trace_covariance: the exact decrease less than that share of the model's): shrink the
     step bound and re-solve (`max_backtracks` times); a predicted gain of ~0 is a stationary
     point: hold ("converged");
   - the solver fails (error, infeasible, non-finite): re-solve once with the step shrunk;
   - else hold position (always safe: every guarantee that holds now holds at dx = 0).
It never raises for an infeasible or failed solve and never returns a non-finite waypoint.
The trust-region fraction and the link caps are remembered per team shape between steps.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from coordinator import graph, information, size, step_rows
from coordinator.config import PlannerConfig
from coordinator.errors import ConfigError, InputError
from coordinator.objectives import OBJECTIVES
from coordinator.plan import Plan, PlanReport, _Ladder, _Memory, _Model, _array
from coordinator.shape import ProblemShape
from coordinator.solvers import conic, fast_step, socp_step
from coordinator.solvers import sdp_step
from coordinator.solvers.data import Linear, NetworkLmi, PairLinear, StepData
from coordinator.solvers.outcome import OFF, SolveOutcome
from coordinator.weights import (Weights, agent_weights, linearised, network_weights, observed, target_band,
                                 target_weights)

# A linearised gain per full step bound below this (relative to the metric, at least 1) is a
# stationary point of the model: the planner holds ("converged"). The gain at a fraction s of
# the step bound is at least s times the gain at the full bound (the model is convex and dx = 0
# is feasible), so gain / s bounds the full-step gain from above.
STATIONARY = 1e-7
# The collision rows ask for this share of d_min more than d_min, where dx = 0 still meets them.
ROW_SLACK = 1e-6
# A step whose exact gain is at least this share of the predicted gain grows the trust region.
GROW_RATIO = 0.75
# The SOCP's dual Newton keeps an m x m Gram matrix per agent (m targets): past this many bytes
# (10,000 agents and ~120 targets) AUTO takes the sparse cone program instead (200 targets at
# 10,000 agents took 3 GB and the kernel's kill).
NEWTON_BYTES = 2**30


class Planner:
    """Plans one step at a time for a team of any size (a problem is built per team shape)."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        c = config
        name = c.solver.name.upper()
        self.fast = fast_step.eligible(c.formulation, c.network is not None, c.collision is not None,
                                       c.coverage is not None, c.objective)
        if name == fast_step.FAST and not self.fast:
            raise ConfigError("solver.name: FAST solves the SOCP without network, collision and k-coverage, "
                              f"with objective max_lambda2_visibility or max_min_coverage; got {c.formulation!r}")
        self.fast = self.fast and name in (fast_step.FAST, fast_step.AUTO)
        self.auto = name == fast_step.AUTO
        self.tree_method = c.network is not None and c.network.method == "spanning_tree"
        self._solver = fast_step.cvxpy_solver(c.solver.name)
        self._options = c.solver.options_dict()
        if name in (fast_step.AUTO, "CLARABEL"):
            conic.check_options(self._options)
        self._problems: dict[tuple[int, int], object] = {}
        self._memory: dict[tuple[int, int], _Memory] = {}
        self._speeds: dict[int, np.ndarray] = {}
        self._last_metric: tuple[object, float] = (None, 0.0)
        self.trace = OBJECTIVES[c.objective].descent  # min_trace_covariance: the step needs the prior covariances

    def problem_for(self, n: int, m: int):
        """The step's backend for n agents and m targets, built once per team shape:
        solve_socp_fast (solver FAST, or AUTO where it applies), the sparse cone program for
        Clarabel's own API (AUTO, every program without an LMI), the structured SDP interior
        point (AUTO, the SDP's LMIs, from sdp_step.MIN_AGENTS agents), else the cvxpy DPP
        problem (the reference; also what an explicit solver name asks for)."""
        key = (n, m)
        if key not in self._problems:
            shape, kind = self._shape(n, m), self.backend(n, m)
            size.check(self.config, n, m, kind, lambda k: self.backend(k, m))
            if kind == "newton":
                self._problems[key] = fast_step.FastSocpStep(shape)
            elif kind == "cone":
                self._problems[key] = socp_step.ConicStep(shape)
            elif kind == "sdp_ipm":
                self._problems[key] = sdp_step.SdpStep(shape, fallback=size.cvxpy_fits(self.config, n, m))
            else:
                from coordinator.formulation.problem import StepProblem  # cvxpy: only where no fast path applies

                self._problems[key] = StepProblem(shape)
        return self._problems[key]

    def backend(self, n: int, m: int) -> str:
        """Which backend solves the step of n agents and m targets: "newton" (solve_socp_fast),
        "cone" (the sparse cone program), "sdp_ipm" (the structured SDP interior point) or
        "cvxpy" (the reference)."""
        shape = self._shape(n, m)
        if self.fast and (m * m * n * 8 <= NEWTON_BYTES or not self.auto):
            return "newton"
        if self.auto and socp_step.eligible(shape):
            return "cone"
        if self.auto and n >= sdp_step.MIN_AGENTS and sdp_step.eligible(shape):
            return "sdp_ipm"
        return "cvxpy"

    def check_size(self, n: int, m: int, starts: np.ndarray | None = None) -> None:
        """Refuse, in one line (ConfigError), a team whose step would not fit (coordinator.size),
        and starts (n, d) so dense that its collision rows would not (size.check_crowd)."""
        backend = self.backend(n, m)
        size.check(self.config, n, m, backend, lambda k: self.backend(k, m))
        if starts is not None:
            size.check_crowd(self.config, starts, backend)

    def _shape(self, n: int, m: int) -> ProblemShape:
        c = self.config
        ks = c.coverage.k_per_target(m) if c.coverage else None
        return ProblemShape(n=n, m=m, d=c.dim, formulation=c.formulation, objective=c.objective,
                            agent_agent=c.sensing.agent_agent, network=c.network is not None and not self.tree_method,
                            coverage_ks=ks, coverage_method=c.coverage.method if c.coverage else "combinations",
                            collision=c.collision is not None, objective_tails=self._split(),
                            band_caps=c.formulation == "sdp", link_cones=c.network is not None)

    def step(self, agent_positions: np.ndarray, target_positions: np.ndarray,
             speeds: np.ndarray | None = None, covariances: np.ndarray | None = None) -> Plan:
        """Plan the next step. agents (n, d), targets (m, d); speeds (n,) overrides the
        configured speeds (e.g. live agents); covariances (m, d, d): the targets' PRIOR position
        covariances for the step's measurements (required by min_trace_covariance, ignored by
        the other objectives). Returns the waypoints (n, d) and a report."""
        start = time.perf_counter()
        x, o = self._check(agent_positions, target_positions)
        prior = information.prior_information(covariances, o.shape[0], x.shape[1]) if self.trace else None
        n, m = x.shape[0], o.shape[0]
        rho_full = self._rho(n, speeds)
        memory = self._memory_for(n, m)
        net = self._net_weights(x)
        if self.tree_method:
            memory.tree = step_rows.keep_tree(memory.tree, x, rho_full, self.config.network.q_min,
                                              self.config.network.q_max, self.config.network.edge_connectivity)
        band = target_band(x, o, self.config.sensing)
        now = graph.assess(self.config, x, o, band=band, diagnostics=False, net=net, tree=memory.tree, lambdas=False,
                           spacing=memory.spacing)
        promised = {k: v for k, v in now.guarantees().items() if v}
        model = self._model(x, o, tracking=now.coverage, band=band[0], net=net)
        if prior is not None:
            model = replace(model, info=information.expand(x, o, band[0], prior, self.config.measurement))
        self._remember(memory, x, rho_full)  # caps remembered from an earlier step must still apply here
        ladder, outcome = self._descend(x, o, model, now, promised, rho_full, memory, band[0])
        held = outcome is None or ladder.judged is None
        if held:  # the plan is x itself: the assessment at x (with the diagnostics, where they add any)
            dx = np.zeros(x.shape)
            new_x = x + dx
            new = (graph.assess(self.config, x, o, band=band, net=net, tree=memory.tree)
                   if graph.diagnostics_extra(self.config, n, m) else graph.with_target_lambdas(self.config, now, band[0].f))
        else:  # the accepted candidate was judged at x + dx: its positions and assessment
            dx, (new_x, new, band_f) = outcome.dx, ladder.judged
            new = graph.with_target_lambdas(self.config, new, band_f)  # a report: for the accepted one only
        self._remember(memory, new_x, rho_full)
        memory.spacing = (new_x.copy(), new.min_distance)
        extra = {"step_scale": ladder.scale if outcome is not None else 0.0,
                 "capped_links": int(memory.capped[0].size), "solves": ladder.solves, "trust_scale": memory.scale,
                 "network_certificate": new.network_certificate}
        if model.info is not None:  # the exact sum_j tr(P+_j) at the plan
            extra["trace"] = model.info.value if held else ladder.trace
        return self._plan(x, new_x, dx, model, outcome, ladder, (now.coverage, new), promised, start, extra)

    def _net_weights(self, x: np.ndarray) -> Weights | None:
        """f_N at x, dense, where the network LMI (or its lambda2 diagnostic) needs it."""
        c = self.config.network
        if c is None or (self.tree_method and x.shape[0] > graph.NETWORK_EIG_MAX):
            return None
        return network_weights(x, c)

    def _memory_for(self, n: int, m: int) -> _Memory:
        """The memory of this team shape."""
        if (n, m) not in self._memory:
            self._memory[(n, m)] = _Memory()
        return self._memory[(n, m)]

    # -- the fallback ladder ------------------------------------------------------------------

    def _descend(self, x, o, model, now, promised, rho_full, memory, band) -> tuple[_Ladder, SolveOutcome | None]:
        """Solve, judge, and climb down the ladder until a step is accepted or the planner holds."""
        c = self.config
        problem = self.problem_for(x.shape[0], o.shape[0])
        tested = self._trust_tested(now)
        ladder = _Ladder(scale=memory.scale if tested else 1.0, tracks=np.zeros((x.shape[0], o.shape[0]), dtype=bool))

        def bounds():  # this solve's step bounds
            return rho_full if ladder.scale == 1.0 else rho_full * ladder.scale

        fixed = self._fixed_rows(x, now, bounds(), memory)  # every solve of the step: the ladder only shrinks them
        base = None if not tested else model.info.value if model.info is not None else self._metric(model)
        while True:
            rho = bounds()
            data = self._data(x, o, model, now, rho, band, memory, ladder, fixed)
            outcome = problem.solve(data, self._solver, self._options)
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
            if outcome.status == "stopped" or not self._retry(ladder, verdict, detail, memory, tested):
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
            memory.capped = step_rows.NO_PAIRS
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
        net = self._net_weights(new_x)
        new = graph.assess(self.config, new_x, o, band=band, net=net, tree=memory.tree, lambdas=False)
        ladder.judged = (new_x, new, band[0].f)
        if model.info is not None:  # the exact objective at the candidate (judged and reported)
            ladder.trace = information.exact_trace(new_x, o, band[0].f, model.info.prior, self.config.measurement)
        holds = new.guarantees()
        broken = [k for k in promised if not holds.get(k, False)]
        if not now.coverage and np.any((np.asarray(now.observers) > 0) & (np.asarray(new.observers) == 0)):
            broken.append("seen")
        if broken:
            verdict, detail = "shrink", "verify_failed:" + ",".join(broken)
        elif base is None:
            return "accept", ""
        else:
            predicted, size_ = self._predicted(model, outcome, base)
            if math.isfinite(predicted) and predicted <= STATIONARY * ladder.scale * size_:
                return "stationary", ""
            gained = base - ladder.trace if model.info is not None else self._check_metric(new_x, o, band[0]) - base
            ladder.ratio = gained / predicted
            if ladder.ratio >= self.config.accept_ratio:
                return "accept", ""
            verdict, detail = "no_progress", "no_progress"
        if self._cap_losses(x, o, new_x, model, net, promised, detail, memory, ladder):
            return "cap", detail
        return verdict, detail

    def _predicted(self, model: _Model, outcome: SolveOutcome, base: float) -> tuple[float, float]:
        """(the model's predicted gain of the candidate, the scale a stationary gain is measured
        against): the linearised gain of t (ascent), or the decrease of the trace model (SDP: the
        linearised information's exact tr_inv; SOCP: the linearised trace), relative to F."""
        if model.info is not None:
            return base - model.info.model_value(outcome.dx, self.config.formulation), base
        return (outcome.t if outcome.t is not None else base) - base, max(1.0, abs(base))

    def _cap_losses(self, x, o, new_x, model, net_new, promised, detail, memory, ladder) -> bool:
        """Cap the radio links (network LMI) and (while coverage is promised, SDP) the tracks the
        rejected candidate lost at a cliff; True if any new cap was added."""
        added = False
        if model.net is not None and net_new is not None and not self.tree_method and x.shape[0] > 1:
            n = x.shape[0]
            old = memory.capped[0] * n + memory.capped[1]
            lost_i, lost_j = step_rows.lost_links(model.net.f, net_new.f)
            keys = np.union1d(old, lost_i * n + lost_j)
            if keys.size > old.size:
                memory.capped = (keys // n, keys % n)
                added = True
        if self.config.formulation == "sdp" and ("coverage" in promised or "seen" in detail):
            s = self.config.sensing
            lost_t = observed(x, o, s) & ~observed(new_x, o, s) & ~ladder.tracks
            ladder.tracks |= lost_t
            added = added or bool(lost_t.any())
        return added

    def _trust_tested(self, now: graph.Assessment) -> bool:
        """The trust region applies while tracking (coverage and separation held) an ascent or
        descent objective."""
        c = self.config
        objective = OBJECTIVES[c.objective]
        return (c.trust_region and (objective.ascent or objective.descent) and now.coverage
                and now.separation is not False)

    def _remember(self, memory: _Memory, new_x: np.ndarray, rho_full: np.ndarray) -> None:
        """Keep only the caps on links that can still pass q_max within one step."""
        if self.config.network is not None and new_x.shape[0] > 1 and memory.capped[0].size:
            memory.capped = step_rows.at_risk(new_x, rho_full, self.config.network.q_max, memory.capped)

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
        ProblemShape.objective_tails): SDP, no k-coverage, visibility metric, tails kept (while
        tracking an ascent objective: track_tails; the others leave t unused while tracking, and
        acquiring, one LMI on the acquisition's weights is the same program)."""
        c = self.config
        tails = c.sensing.track_tails > 0.0 and OBJECTIVES[c.objective].ascent
        return (c.formulation == "sdp" and c.coverage is None and OBJECTIVES[c.objective].metric == "visibility"
                and (tails or not c.sensing.cutoff))

    def _model(self, x: np.ndarray, o: np.ndarray, tracking: bool, network: bool = True,
               band: Weights | None = None, check: bool = False, net: Weights | None = None) -> _Model:
        """The weights to linearise at x (n, d), o (m, d): the guarantee's and the objective's
        (band: the band weights at x, reused where the model asks for exactly those; check:
        only the weights are read, band may have no gradient; net: f_N at x, where the caller
        has it; the spanning-tree method linearises no network weights)."""
        s = self.config.sensing
        configured = 0.0 if s.cutoff else 1.0
        tails = max(s.track_tails if tracking else s.acquire_tails, configured)
        outside = configured if tracking else max(s.acquire_tails, configured)
        if self._split():
            at = band if band is not None else target_weights(x, o, s, outside=0.0)
            obj = target_weights(x, o, s, outside=tails)
        else:
            at = obj = band if band is not None and outside == 0.0 else target_weights(x, o, s, outside=outside)
        if not network or self.tree_method:
            net = None
        elif net is None and self.config.network is not None:
            net = network_weights(x, self.config.network)
        aa = None
        c = self.config
        lmi = c.formulation == "sdp" and (c.coverage is None or isinstance(s.agent_agent, str))  # L_V in the program
        if lmi or (not check and graph.visibility_reported(c, *x.shape[:1], o.shape[0])):
            aa = agent_weights(x, s, outside=None if tracking else max(s.acquire_tails, configured))
        return _Model(at=at, obj=obj, aa=aa, net=net)

    def _fixed_rows(self, x, now: graph.Assessment, rho, memory: _Memory):
        """(collision rows, spanning-tree cones) of this step for the first solve's step bounds
        `rho` (the full bounds times the trust region's scale): every solve of the ladder shares
        them (its bounds only shrink, and rows_within_reach keeps the ones in reach)."""
        c = self.config
        collision = tree = None
        if c.collision is not None and x.shape[0] > 1:
            collision = step_rows.collision_rows(x, rho, c.collision.d_min, push=now.separation is False)
            # a binding row leaves a pair at d_min less the solver's tolerance, below what the exact
            # check accepts (d_min (1 - 1e-9)): ask for ROW_SLACK more wherever dx = 0 keeps it
            collision = replace(collision, rhs=np.minimum(collision.rhs + ROW_SLACK * c.collision.d_min, 0.0))
        if self.tree_method and x.shape[0] > 1:
            tree = step_rows.tree_cones(memory.tree, x, rho, c.network.q_max)
        return collision, tree

    def _data(self, x, o, model: _Model, now: graph.Assessment, rho, band: Weights,
              memory: _Memory, ladder: _Ladder, fixed) -> StepData:
        """The typed record of one solve (coordinator.solvers.data): the model's weights, the
        guarantees' bounds, and the sparse pair parts (collision rows for the pairs that can meet,
        link caps and spanning-tree links at risk, band caps on this step's capped tracks)."""
        c = self.config
        network = None
        if model.net is not None and not self.tree_method:
            bound = min(c.margin, 0.5 * now.lambda2_network) if now.connectivity else OFF
            network = NetworkLmi(PairLinear(model.net.f, model.net.g), bound)
        collision, tree = fixed
        collision = step_rows.rows_within_reach(collision, rho)  # the rows and cones this solve can break
        links = None
        if c.network is not None and x.shape[0] > 1:
            links = step_rows.join_cones(step_rows.link_caps(x, memory.capped, c.network.q_max), tree)
            links = step_rows.cones_within_reach(links, rho)
        bands = None
        if c.formulation == "sdp" and ladder.tracks.any():
            s = c.sensing
            bands = step_rows.band_caps(x, o, ladder.tracks, s.standoff - s.tolerance_low, s.standoff + s.tolerance_high)
        seen, b_seen = self._seen(band, now)
        aa = model.aa if isinstance(c.sensing.agent_agent, str) and model.aa is not None else None
        trace = model.info.terms(c.formulation) if model.info is not None and now.coverage else None
        return StepData(rho=rho, at=Linear(model.at.f, model.at.g),
                        b_cov=min(c.margin, 0.5 * self._coverage_value(model)) if now.coverage else OFF,
                        acquire=not now.coverage, obj=Linear(model.obj.f, model.obj.g) if self._split() else None,
                        aa=None if aa is None else PairLinear(aa.f, aa.g), seen=seen, b_seen=b_seen,
                        network=network, links=links, collision=collision, band=bands, trace=trace)

    def _seen(self, band: Weights, now: graph.Assessment) -> tuple[Linear | None, np.ndarray | None]:
        """While coverage is acquired, every target seen now stays seen: sum_i f_band(i, j) >=
        b_seen_j on the linearised band weights (OFF for unseen targets; none while tracking)."""
        if now.coverage:
            return None, None
        total = band.f.sum(axis=0)
        keep = (np.asarray(now.observers) > 0) & (total > 0.0)
        return Linear(band.f, band.g), np.where(keep, np.minimum(self.config.margin, 0.5 * total), OFF)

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
        linear = None if outcome is None else outcome.t  # min_trace_covariance: the model's sum tr P+
        if model.info is not None and outcome is not None:
            linear = model.info.model_value(outcome.dx, self.config.formulation)
        report = PlanReport(
            status=ladder.status, mode="track" if tracking else "acquire",
            objective=self._objective_value(new, dx, extra.pop("trace", None)), objective_linear=linear,
            lambda2_visibility=new.lambda2_visibility, lambda2_visibility_linear=lam_v_lin,
            lambda2_network=new.lambda2_network, lambda2_network_linear=lam_n_lin,
            lambda2_targets=new.lambda2_targets, observers=new.observers, min_distance=new.min_distance,
            solve_ms=1e3 * (time.perf_counter() - start),
            solver_ms=ladder.solver_ms, backtracks=ladder.backtracks,
            promised=promised, guarantees=new.guarantees(), **extra)
        return Plan(waypoints=new_x, report=report)

    def _objective_value(self, new: graph.Assessment, dx: np.ndarray, trace: float | None) -> float:
        """The maximised quantity, exact, at the new positions (the paper's -Psi for its objective);
        min_trace_covariance: the minimised sum_j tr(P+_j), exact (`trace`)."""
        c = self.config
        if trace is not None:
            return trace
        if c.objective == "min_motion":
            return float(np.linalg.norm(dx, axis=1).sum())
        if c.coverage is not None or c.formulation == "socp" or OBJECTIVES[c.objective].metric == "coverage":
            return float(min(new.lambda2_targets)) / (1.0 if c.coverage is not None else 2.0)
        return new.lambda2_visibility

