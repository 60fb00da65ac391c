"""Scenario files (TOML) -> frozen, validated dataclasses.

A scenario describes one run: the team, the targets and how they move, the sensing and
radio models, the guarantees asked for, and the solver. Units: lengths in the scenario's
length unit, times in seconds, speeds in length/s. Unknown keys are errors. Every error is
a one-line ScenarioError naming the file, the dotted field and what was expected.

Pure leaf: imports only the standard library, numpy and swarm.errors.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from swarm.errors import (MISSING, Fields, ScenarioError, check_choice, check_integer, check_number,
                          check_points, toml_error)
from swarm.measurement import MODELS as MEASUREMENT_MODELS, MeasurementModel
# the [[targets]] part lives in swarm.scenario_targets; its public names are re-exported here
from swarm.scenario_targets import MOTION_PARAMS, MOTIONS, Point, TargetSpec, parse_targets  # noqa: F401

DIMS = (2, 3)
FORMULATIONS = ("sdp", "socp")
OBJECTIVES = ("max_lambda2_visibility", "max_min_coverage", "min_motion", "min_trace_covariance")
COVERAGE_METHODS = ("combinations", "sum_smallest")
# [coverage] method when a scenario does not say: sum_smallest keeps the same guarantee as the
# combinations (>= k observers, Theorem 1) in O(n) per target for any k, on the sparse cone
# program at any team size; combinations (eq. 16-17, exact) are second-order cones for k <= 2
# (3-4x the step) and a star LMI of C(n, k - 1) + 1 per target for k >= 3 (docs/planner.md).
DEFAULT_COVERAGE_METHOD = "sum_smallest"
NETWORK_METHODS = ("lmi", "spanning_tree")
EDGE_CONNECTIVITY = (1, 2)  # [network] edge_connectivity: 2 keeps links that cover the tree's
GAMMA_RULES = ("paper", "scale_free")
SCENARIO_DIR = Path(__file__).parent / "scenarios"

_TOP_KEYS = ("name", "description", "dim", "dt", "steps", "seed", "formulation", "objective",
             "margin", "max_backtracks", "sensing", "network", "coverage", "collision", "agents",
             "targets", "solver", "measurement", "estimation")
_MEASUREMENT_KEYS = ("model", "sigma_position", "sigma_range", "sigma_bearing", "detection")
_SENSING_KEYS = ("standoff", "tolerance", "tolerance_low", "tolerance_high", "gamma",
                 "agent_agent", "agent_standoff", "agent_tolerance", "cutoff", "acquire_tails",
                 "track_tails")


@dataclass(frozen=True)
class SensingSpec:
    """f_V^t (eq. 9): observed when standoff - tolerance_low <= d <= standoff + tolerance_high.

    gamma is "paper" (sqrt(7/eps)), "scale_free" (sqrt(7)/eps) or a number; agent_agent is
    f_V^a, a constant in [0, 1] or "potential" (a Gaussian with agent_standoff and
    agent_tolerance, which default to standoff and the mean tolerance); cutoff: f_V^t is 0
    outside the band in the optimised model.
    """

    standoff: float
    tolerance_low: float
    tolerance_high: float
    gamma: str | float
    agent_agent: str | float
    agent_standoff: float
    agent_tolerance: float
    cutoff: bool
    acquire_tails: float = 0.1
    track_tails: float = 0.01


@dataclass(frozen=True)
class NetworkSpec:
    """f_N (eq. 10): link quality 1 below q_min, decaying to 0 at q_max (lengths).

    method: how connectivity is kept: "lmi" (lambda2(L_N) >= margin, eq. 7: the SDP's default)
    or "spanning_tree" (every link of a maximum spanning tree stays within q_max, a cone per
    link: the SOCP's default, O(n)).
    edge_connectivity: 2 (spanning_tree only) also keeps the links that cover the tree's
    edges, so that the loss of any one link leaves the team connected where the links allow.
    """

    q_min: float
    q_max: float
    method: str = "lmi"
    edge_connectivity: int = 1


@dataclass(frozen=True)
class CoverageSpec:
    """k-coverage (section 6): k[j] observers for target j (already one per target)."""

    k: tuple[int, ...]
    method: str


@dataclass(frozen=True)
class CollisionSpec:
    """Agents keep at least d_min (length) apart."""

    d_min: float


@dataclass(frozen=True)
class EstimationSpec:
    """The coordinator's filter per target (issue #15): a constant-velocity model with white
    acceleration of spectral density process_noise (length^2/s^3), started from the first fix
    with a prior std of initial_sigma (length; velocity: initial_sigma per second)."""

    process_noise: float = 0.05
    initial_sigma: float = 0.1


@dataclass(frozen=True)
class RandomStart:
    """Random agent starts: count points drawn from N(center, sigma^2 I) with the scenario seed."""

    count: int
    center: Point
    sigma: float

    def draw(self, seed: int) -> tuple[Point, ...]:
        """The starts for `seed`: numpy.random.default_rng(seed), standard normals, row-major."""
        rng = np.random.default_rng(seed)
        pts = np.asarray(self.center) + self.sigma * rng.standard_normal((self.count, len(self.center)))
        return tuple(tuple(float(x) for x in row) for row in pts)


@dataclass(frozen=True)
class AgentsSpec:
    """The team: one speed (length/s) and one initial position per agent."""

    speeds: tuple[float, ...]
    initial_positions: tuple[Point, ...]
    random: RandomStart | None = None

    def redrawn(self, seed: int) -> AgentsSpec:
        """The same team with random starts re-drawn for `seed` (given positions are kept)."""
        if self.random is None:
            return self
        return replace(self, initial_positions=self.random.draw(seed))


@dataclass(frozen=True)
class SolverSpec:
    """The solver of the step: "auto" (the project's structured methods where they apply —
    the SOCP's own interior point, the SDP's — else Clarabel through cvxpy), "FAST", or any
    conic solver cvxpy knows; its options passed through as (key, value) pairs."""

    name: str = "auto"
    options: tuple[tuple[str, object], ...] = ()

    def options_dict(self) -> dict[str, object]:
        return dict(self.options)


@dataclass(frozen=True)
class Scenario:
    """One validated scenario. `text` is the raw TOML (for logs); it is not compared."""

    name: str
    description: str
    dim: int
    dt: float
    steps: int
    seed: int
    formulation: str
    objective: str
    margin: float
    max_backtracks: int
    sensing: SensingSpec
    network: NetworkSpec | None
    coverage: CoverageSpec | None
    collision: CollisionSpec | None
    agents: AgentsSpec
    targets: tuple[TargetSpec, ...]
    solver: SolverSpec
    measurement: MeasurementModel | None = None  # None: the targets are known (the paper's setting)
    estimation: EstimationSpec | None = None  # set exactly when measurement is
    source: str = "<string>"
    text: str = field(default="", repr=False, compare=False)

    @property
    def estimating(self) -> bool:
        """The agents measure the targets and the coordinator plans from its estimates."""
        return self.measurement is not None

    @property
    def n_agents(self) -> int:
        return len(self.agents.initial_positions)

    @property
    def n_targets(self) -> int:
        return len(self.targets)

    def initial_agent_positions(self) -> np.ndarray:
        """(n, dim) float array, a fresh copy."""
        return np.array(self.agents.initial_positions, dtype=float).reshape(self.n_agents, self.dim)

    def initial_target_positions(self) -> np.ndarray:
        """(m, dim) float array, a fresh copy."""
        return np.array([t.position for t in self.targets], dtype=float).reshape(self.n_targets, self.dim)

    def agent_speeds(self) -> np.ndarray:
        """(n,) float array of speeds, length/s."""
        return np.array(self.agents.speeds, dtype=float)

    def with_overrides(self, steps: int | None = None, seed: int | None = None) -> Scenario:
        """A copy with steps and/or seed replaced; a new seed re-draws random agent starts."""
        changes: dict[str, object] = {}
        if steps is not None:
            changes["steps"] = check_integer(self.source, "steps (override)", steps, 1)
        if seed is not None:
            changes["seed"] = check_integer(self.source, "seed (override)", seed, 0)
            changes["agents"] = self.agents.redrawn(changes["seed"])
        return replace(self, **changes)


# ----------------------------------------------------------------------------- public API


def shipped_scenarios() -> tuple[str, ...]:
    """Names (without .toml) of the scenarios shipped in swarm/scenarios/."""
    return tuple(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))


def find_scenario(name_or_path: str | Path) -> Path:
    """An existing file path as is, else the shipped scenario of that name (.toml optional)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    stem = path.name[:-5] if path.name.endswith(".toml") else path.name
    shipped = SCENARIO_DIR / f"{stem}.toml"
    if path.parent == Path(".") and shipped.is_file():
        return shipped
    names = ", ".join(shipped_scenarios()) or "none are shipped"
    raise ScenarioError(str(name_or_path), "scenario",
                        f"an existing file or a shipped scenario name ({names})", str(name_or_path))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (a path, or a shipped name: see find_scenario)."""
    found = find_scenario(path)
    try:
        text = found.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(str(found), "file", "UTF-8 text", exc.reason) from None
    except OSError as exc:
        raise ScenarioError(str(found), "file", "a readable file", exc.strerror) from None
    return parse_scenario(text, str(found))


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML text; `source` names the file in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise toml_error(source, text, exc) from None
    return _build(Fields(source, "", data), text)


# ----------------------------------------------------------------------------- sections


def _build(top: Fields, text: str) -> Scenario:
    top.only(_TOP_KEYS)
    name, description = top.string("name"), top.string("description", "", nonempty=False)
    dim, dt, steps = top.choice("dim", DIMS), top.num("dt", scale=True), top.integer("steps", 1)
    seed = top.integer("seed", 0, default=0)
    formulation = top.choice("formulation", FORMULATIONS, "sdp")
    objective = top.choice("objective", OBJECTIVES, "max_lambda2_visibility")
    margin, max_backtracks = top.num("margin", 1e-4, positive=True), top.integer("max_backtracks", 0, 3)
    sensing = _sensing(top.table("sensing", _SENSING_KEYS, required=True))
    network = _network(top.table("network", ("q_min", "q_max", "method", "edge_connectivity")), formulation)
    collision = _collision(top.table("collision", ("d_min",)))
    agents = _agents(top.table("agents", ("speed", "positions", "random"), required=True), dim, seed)
    targets = parse_targets(top, dim)
    coverage = _coverage(top.table("coverage", ("k", "method")), len(agents.speeds), len(targets))
    measurement, estimation = _estimation(top, objective)
    return Scenario(name=name, description=description, dim=dim, dt=dt, steps=steps, seed=seed,
                    formulation=formulation, objective=objective, margin=margin,
                    max_backtracks=max_backtracks, sensing=sensing, network=network, coverage=coverage,
                    collision=collision, agents=agents, targets=targets,
                    solver=_solver(top.table("solver", ("name", "options"))), measurement=measurement,
                    estimation=estimation, source=top.src, text=text)


def _estimation(top: Fields, objective: str) -> tuple[MeasurementModel | None, EstimationSpec | None]:
    m = top.table("measurement", _MEASUREMENT_KEYS)
    e = top.table("estimation", ("process_noise", "initial_sigma"))
    if m is None:
        if e is not None:
            raise ScenarioError(top.src, "measurement", "a [measurement] table (the [estimation] table needs one)",
                                MISSING)
        if objective == "min_trace_covariance":
            raise ScenarioError(top.src, "measurement",
                                "a [measurement] table (objective min_trace_covariance needs sensors)", MISSING)
        return None, None
    d = MeasurementModel()
    model = MeasurementModel(model=m.choice("model", MEASUREMENT_MODELS),
                             sigma_position=m.num("sigma_position", d.sigma_position, scale=True),
                             sigma_range=m.num("sigma_range", d.sigma_range, scale=True),
                             sigma_bearing=m.num("sigma_bearing", d.sigma_bearing, scale=True),
                             detection=m.num("detection", d.detection, lo=0.0, hi=1.0))
    if model.detection <= 0.0:
        raise ScenarioError(top.src, "measurement.detection", "a probability in (0, 1]", model.detection)
    est = EstimationSpec()
    if e is not None:
        est = EstimationSpec(process_noise=e.num("process_noise", est.process_noise, lo=0.0),
                             initial_sigma=e.num("initial_sigma", est.initial_sigma, scale=True))
    return model, est


def _sensing(t: Fields) -> SensingSpec:
    standoff = t.num("standoff", scale=True)
    split = "tolerance_low" in t or "tolerance_high" in t
    if "tolerance" in t and split:
        want = "either tolerance or tolerance_low + tolerance_high, not both"
        raise ScenarioError(t.src, t.fld("tolerance"), want, t.data["tolerance"])
    if split:
        low, high = t.num("tolerance_low", scale=True), t.num("tolerance_high", scale=True)
    elif "tolerance" in t:
        low = high = t.num("tolerance", scale=True)
    else:
        raise ScenarioError(t.src, t.fld("tolerance"),
                            "a finite number > 0 (or tolerance_low + tolerance_high)", MISSING)
    gamma = t.data.get("gamma", "paper")
    if isinstance(gamma, (str, bool)):
        gamma = check_choice(t.src, t.fld("gamma"), gamma, GAMMA_RULES)
    else:
        gamma = t.num("gamma", scale=True)
    agent_agent = t.data.get("agent_agent", 0.0)
    if isinstance(agent_agent, str):
        agent_agent = check_choice(t.src, t.fld("agent_agent"), agent_agent, ("potential",))
    else:
        agent_agent = t.num("agent_agent", 0.0, lo=0.0, hi=1.0)
    return SensingSpec(standoff=standoff, tolerance_low=low, tolerance_high=high, gamma=gamma,
                       agent_agent=agent_agent,
                       agent_standoff=t.num("agent_standoff", standoff, scale=True),
                       agent_tolerance=t.num("agent_tolerance", 0.5 * (low + high), scale=True),
                       cutoff=t.boolean("cutoff", True),
                       acquire_tails=t.num("acquire_tails", SensingSpec.acquire_tails, lo=0.0, hi=1.0),
                       track_tails=t.num("track_tails", SensingSpec.track_tails, lo=0.0, hi=1.0))


def _network(t: Fields | None, formulation: str) -> NetworkSpec | None:
    if t is None:
        return None
    q_min, q_max = t.num("q_min", scale=True), t.num("q_max", scale=True)
    if not q_max > q_min:
        raise ScenarioError(t.src, t.fld("q_max"), f"a number > network.q_min = {q_min}", t.data["q_max"])
    method = t.choice("method", NETWORK_METHODS, "lmi" if formulation == "sdp" else "spanning_tree")
    edges = t.choice("edge_connectivity", EDGE_CONNECTIVITY, 1)
    if edges == 2 and method != "spanning_tree":
        raise ScenarioError(t.src, t.fld("edge_connectivity"), "1 with method = 'lmi' (2 needs method = 'spanning_tree')", edges)
    return NetworkSpec(q_min, q_max, method, edges)


def _coverage(t: Fields | None, n: int, m: int) -> CoverageSpec | None:
    if t is None:
        return None
    k = t.data.get("k", 1)
    if isinstance(k, list):
        if len(k) != m:
            want = f"an integer >= 1 or a list of {m} integers (one per target)"
            raise ScenarioError(t.src, t.fld("k"), want, k)
        fields = [(f"{t.fld('k')}[{j}]", v) for j, v in enumerate(k)]
    else:
        fields = [(t.fld("k"), k)] * m
    ks = tuple(check_integer(t.src, f, v, 1) for f, v in fields)
    for f, v in fields:
        if v > n:
            raise ScenarioError(t.src, f, f"an integer <= the number of agents ({n})", v)
    return CoverageSpec(k=ks, method=t.choice("method", COVERAGE_METHODS, DEFAULT_COVERAGE_METHOD))


def _collision(t: Fields | None) -> CollisionSpec | None:
    return None if t is None else CollisionSpec(t.num("d_min", scale=True))


def _agents(t: Fields, dim: int, seed: int) -> AgentsSpec:
    if ("positions" in t) == ("random" in t):
        raise ScenarioError(t.src, t.fld("positions"), "exactly one of agents.positions or agents.random",
                            ["positions", "random"] if "random" in t else MISSING)
    random = None
    if "positions" in t:
        positions = check_points(t.src, t.fld("positions"), t.data["positions"], dim)
    else:
        r = t.table("random", ("count", "center", "sigma"), required=True)
        random = RandomStart(count=r.integer("count", 1), center=r.vec("center", dim),
                             sigma=r.num("sigma", scale=True))
        positions = random.draw(seed)
    return AgentsSpec(speeds=_per_agent_speeds(t, len(positions)), initial_positions=positions,
                      random=random)


def _per_agent_speeds(t: Fields, n: int) -> tuple[float, ...]:
    speed = t.data.get("speed", MISSING)
    if not isinstance(speed, list):
        return (t.num("speed", scale=True),) * n
    if len(speed) != n:
        raise ScenarioError(t.src, t.fld("speed"), f"a number > 0 or a list of {n} (one per agent)", speed)
    return tuple(check_number(t.src, f"agents.speed[{i}]", s, scale=True) for i, s in enumerate(speed))


def _solver(t: Fields | None) -> SolverSpec:
    if t is None:
        return SolverSpec()
    opts = t.data.get("options", {})
    if not isinstance(opts, dict):
        raise ScenarioError(t.src, t.fld("options"), "a table of solver options", opts)
    options = tuple((k, _option(t.src, f"solver.options.{k}", v)) for k, v in opts.items())
    return SolverSpec(name=t.string("name", SolverSpec.name), options=options)


def _option(src: str, fld: str, v: object) -> object:
    """A solver option: a string, bool, finite number, or a list of those (as a tuple)."""
    if isinstance(v, list):
        return tuple(_option(src, f"{fld}[{i}]", x) for i, x in enumerate(v))
    if isinstance(v, (str, bool, int)) or (isinstance(v, float) and math.isfinite(v)):
        return v
    raise ScenarioError(src, fld, "a string, boolean, finite number or list of those", v)
