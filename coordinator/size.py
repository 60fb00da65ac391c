"""The size guard: before anything is built, estimate what the step's program will cost for a
team of n agents and m targets, and refuse a configuration that would not fit this machine,
in one line that names the scenario fields that make it large and says what would fit.

Which backend a configuration gets decides its size (coordinator.planner.problem_for):
- the sparse cone program (solvers/socp_step.py) and the SOCP dual Newton: O(n m + pairs),
  whose memory always fits (min_trace_covariance's Schur LMIs there are m cones of 2d x 2d);
  but the time of its collision rows grows faster than the pairs where the crowd is dense, and
  the team's size does not show that: `check_crowd` counts the pairs at the starts;
- the structured SDP interior point (solvers/sdp_step.py): the Schur complement in the
  p = d n + 1 variables and the LMIs' n x n blocks; its time grows as n^3 per iteration;
- the cvxpy reference (formulation/, for what no fast path covers, or an explicit solver
  name): carries every agent pair; cvxpy's compiled parameter map grows as the rows of each
  constraint times its parameter entries. Measured: 8.8 GB resident for the SOCP with
  collision at 150 agents, killed past 24 GB with the network LMI. Its time (Clarabel): a PSD
  block of size k puts a dense (k(k+1)/2)^2 block into Clarabel's KKT system, so each LMI that
  grows with the team costs ~(k(k+1)/2)^3 (measured for min_trace_covariance, which has no
  interior-point path yet, with two (n + 3)-sized visibility LMIs: 0.9 s at 30 agents, 2.3 s at
  40, 8.5 s at 50, 25 s at 60; with one, 5-6 s at 60; the network LMI and combination stars
  alike).
Pure.
"""

from __future__ import annotations

import math

from coordinator.errors import ConfigError

# The most memory a step's program may take (bytes), and the longest a step may be expected
# to take (s), before the configuration is refused.
MEMORY_LIMIT = 8 * 2**30
TIME_LIMIT_S = 120.0
# cvxpy's DPP map: bytes per (row x parameter entry) of one constraint (fitted to the two
# measurements in the module docstring: 8.8 GB at P = 11,175 pairs; > 24 GB for a 150 x 150 LMI).
CVXPY_BYTES = 16.0
# Clarabel (through cvxpy): seconds per (k(k+1)/2)^3 of each PSD block of size k (fitted to the
# measurements in the module docstring, 1.1-1.5e-9 from 40 agents on).
CVXPY_PSD_SECONDS = 1.5e-9
# The SDP interior point: ~40 iterations of 12 d^2 n^3 flops per LMI, at the rate that gives
# the measured 0.5-0.6 s per step at 150 agents (network LMI + collision + k = 2).
SDP_FLOPS = 1e10
# The sparse cone program's collision rows in a dense crowd: its KKT factor fills in faster than
# the rows grow, and faster in R^3. One step of the issue-13 scenario (N(0, 0.3) starts, speed
# 0.2, dt 0.1, d_min 0.01) by the agent pairs that can meet within a step at the starts
# (docs/performance.md, sessions 16 and 17). R^2: 13,660 pairs 0.37 s (2000 agents), 30,818
# 2.2 s, 85,919 12.8 s, 347,233 64-109 s (10,000 agents), 1,380,956 more than 990 s (20,000;
# stopped). R^3: 86,485 pairs 26-30 s (20,000 agents), 194,036 212 s (30,000). Per dimension
# (pairs, seconds, power): seconds * (p / pairs)^power, through the largest point measured and
# above the smaller ones.
CROWD_FIT = {2: (347_233, 64.0, 1.6), 3: (194_036, 212.0, 2.5)}


def cvxpy_bytes(config, n: int, m: int) -> float:
    """The cvxpy reference program's parameter map for n agents, m targets (bytes)."""
    d, pairs = config.dim, n * (n - 1) / 2
    parts = [(m + n * (d + 1), n * m * (d + 1))]  # coverage rows, step cones
    if config.formulation == "sdp" and config.coverage is None:
        parts.append(((n + m) ** 2, n * m * (d + 1) * _visibility_lmis(config)))
    if config.network is not None:
        if config.network.method == "lmi":
            parts.append((n * n, n * n * (d + 1)))
        parts.append((pairs * (d + 1), pairs * (d + 1)))  # link caps / tree links: every pair
    if config.collision is not None:
        parts.append((2 * pairs, pairs * (d + 2)))
    if config.formulation == "sdp":
        parts.append((n * m * (d + 2), n * m * (2 * d + 2)))  # band caps
    if config.coverage is not None and config.coverage.method == "combinations":
        q = max(math.comb(n, n - k + 1) for k in config.coverage.k_per_target(m))
        parts.append((m * (q + 1) ** 2, n * m * (d + 1)))
    if config.objective == "min_trace_covariance":
        if config.formulation == "sdp":  # per target a (2d)^2 Schur LMI on J_j0 (d^2) and dJ_j/d dx (d^2 n d)
            parts.append((m * (2 * d) ** 2, d * d * (n * d + 1)))
        else:  # the linearised trace: one cost row on n d gradient and n d^2 Gauss-Newton entries
            parts.append((1 + d, n * d * (d + 1)))
    return CVXPY_BYTES * sum(r * p for r, p in parts)


def cvxpy_seconds(config, n: int, m: int) -> float:
    """The cvxpy reference program's expected step time with Clarabel (s): its LMIs that grow
    with the team (visibility, network, combination stars); another solver: not estimated (0)."""
    if config.solver.name.upper() not in ("AUTO", "FAST", "CLARABEL"):
        return 0.0
    sizes = []
    if config.formulation == "sdp" and config.coverage is None:
        sizes += [n + m] * _visibility_lmis(config)
    if config.network is not None and config.network.method == "lmi":
        sizes.append(n)
    if config.coverage is not None and config.coverage.method == "combinations":
        sizes += [math.comb(n, n - k + 1) + 1 for k in config.coverage.k_per_target(m)]
    return CVXPY_PSD_SECONDS * sum((k * (k + 1) / 2) ** 3 for k in sizes)


def _visibility_lmis(config) -> int:
    """The SDP's visibility LMIs without k-coverage: two where the objective's graph keeps tails
    of its own (Planner._split), else one."""
    from coordinator.objectives import OBJECTIVES  # pure; late, as config.py does

    tails = config.sensing.track_tails > 0 and OBJECTIVES[config.objective].ascent
    return 2 if tails or not config.sensing.cutoff else 1


def sdp_seconds(config, n: int) -> float:
    """The structured SDP interior point's expected step time (s)."""
    lmis = ((config.network is not None and config.network.method == "lmi")
            + (config.coverage is None and config.formulation == "sdp"))
    return 40 * 12 * config.dim**2 * n**3 * max(lmis, 1) / SDP_FLOPS


def cvxpy_fits(config, n: int, m: int) -> bool:
    """Whether the cvxpy reference of this step fits the limits `check` holds it to (the
    structured interior point's fallback runs only where it does)."""
    return cvxpy_bytes(config, n, m) <= MEMORY_LIMIT and cvxpy_seconds(config, n, m) <= TIME_LIMIT_S


def check(config, n: int, m: int, backend: str, backend_for=None) -> None:
    """Refuse (ConfigError, one line) a configuration whose step would not fit; backend is
    the planner's choice for it ("cone", "newton", "sdp_ipm" or "cvxpy"), backend_for(k) its
    choice for k agents (default: the same backend at every size). The line's "at most N agents
    fit" is a team that passes this whole check on its own backend, and N + 1 agents do not:
    N found by bisection over both limits, so a team sized by the line is not refused again by
    the other limit or on another backend."""
    why = _refusal(config, n, m, backend)
    if why is None:
        return
    if "{fit}" in why:
        backend_for = backend_for or (lambda k: backend)
        fit = _largest(lambda k: _refusal(config, k, m, backend_for(k)) is None, n)
        why = why.replace("{fit}", str(fit))
    raise ConfigError(why)


def _refusal(config, n: int, m: int, backend: str) -> str | None:
    """Why a step of n agents on this backend would not fit (its "{fit}" for the team that
    does, `check`), or None where it fits."""
    if backend == "cvxpy":
        need = cvxpy_bytes(config, n, m)
        if need > MEMORY_LIMIT:
            return (f"{_fields(config, n)}: the step's program (cvxpy, every agent pair) would "
                    f"need ~{need / 2**30:.0f} GiB (limit {MEMORY_LIMIT / 2**30:.0f} GiB); "
                    f"at most {{fit}} agents fit, or {_instead(config)}")
        need = cvxpy_seconds(config, n, m)
        if need > TIME_LIMIT_S:
            return (f"{_fields(config, n)}: one step of the program (cvxpy + Clarabel, its LMIs dense in "
                    f"Clarabel's KKT system) would take ~{need:.0f} s (limit {TIME_LIMIT_S:.0f} s); "
                    f"at most {{fit}} agents fit, or {_instead(config)}")
    elif backend == "newton" and 8.0 * m * m * n > MEMORY_LIMIT:  # solver FAST named explicitly
        return (f"{_fields(config, n)}, targets: {m}: the SOCP's dual Newton keeps an m x m matrix "
                f"per agent (~{8.0 * m * m * n / 2**30:.0f} GiB); solver.name = 'auto' solves it as a "
                "sparse cone program")
    elif backend == "sdp_ipm":
        need = sdp_seconds(config, n)
        if need > TIME_LIMIT_S:
            return (f"{_fields(config, n)}: one SDP step would take ~{need:.0f} s "
                    f"(limit {TIME_LIMIT_S:.0f} s); at most {{fit}} agents fit, or {_instead(config)}")
    return None


def crowd_pairs(config, x) -> int:
    """The agent pairs at positions x (n, d) that can come within d_min in one step (closer
    than d_min + 2 speed dt, the fastest agent's speed): the collision rows of a step there.
    Counted with a spatial index, no pair list (O(n log n + pairs), no n x n array)."""
    from scipy.spatial import cKDTree  # late: the rest of the guard is pure

    speeds = (config.speeds,) if isinstance(config.speeds, (int, float)) else config.speeds
    reach = config.collision.d_min + 2.0 * max(speeds) * config.dt
    tree = cKDTree(x)
    return int(tree.count_neighbors(tree, reach) - x.shape[0]) // 2


def crowd_seconds(pairs: int, dim: int) -> float:
    """The expected step time (s) of the sparse cone program with this many collision pairs."""
    at, seconds, power = CROWD_FIT[dim]
    return seconds * (pairs / at) ** power


def check_crowd(config, x, backend: str) -> None:
    """Refuse (ConfigError, one line) starts x (n, d) so dense that one step of the sparse cone
    program's collision rows would take past TIME_LIMIT_S (`crowd_seconds`); the size of the
    team does not show it: 10,000 agents spread over a field have a few pairs each, packed
    into N(0, 0.3) they have ~70 (the line says how many agents of the same spread, or how much
    wider a spread, would fit)."""
    if backend != "cone" or config.collision is None:
        return
    n = x.shape[0]
    pairs = crowd_pairs(config, x)
    need = crowd_seconds(pairs, config.dim)
    if need <= TIME_LIMIT_S:
        return
    at, seconds, power = CROWD_FIT[config.dim]
    most = at * (TIME_LIMIT_S / seconds) ** (1.0 / power)  # the pairs that fit
    fit = int(n * math.sqrt(most / pairs))  # pairs grow as n^2 at the same spread
    wider = math.ceil(10.0 * (pairs / most) ** (1.0 / config.dim)) / 10.0  # and as spread^-d
    raise ConfigError(f"{_fields(config, n)}: the starts hold {pairs:,} pairs of agents that can meet within "
                      f"one step; one step's collision rows would take ~{need:.0f} s (limit {TIME_LIMIT_S:.0f} s); "
                      f"about {fit:,} agents of the same spread fit, or starts {wider:g}x as spread out, "
                      "or a smaller speed or collision.d_min")


def _largest(fits, n: int) -> int:
    lo, hi = 1, n
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid - 1)
    return lo


def _fields(config, n: int) -> str:
    parts = [f"agents: {n}", f"formulation = {config.formulation!r}"]
    if config.objective == "min_trace_covariance":
        parts.append(f"objective = {config.objective!r}")
    if config.network is not None:
        parts.append(f"network.method = {config.network.method!r}")
    if config.collision is not None:
        parts.append("[collision]")
    if config.coverage is not None:
        parts.append(f"coverage.method = {config.coverage.method!r}")
    if config.solver.name.upper() not in ("AUTO", "FAST"):
        parts.append(f"solver.name = {config.solver.name!r}")
    return ", ".join(parts)


def _instead(config) -> str:
    """What would make the same team fit."""
    if config.solver.name.upper() not in ("AUTO", "FAST"):
        return "solver.name = 'auto' (the sparse fast paths)"
    if config.objective == "min_trace_covariance" and config.formulation == "sdp":  # the trace LMIs: the cone program is faster
        lmi = config.network is not None and config.network.method == "lmi"
        change = ["network.method = 'spanning_tree'"] if lmi else []
        if config.coverage is None or config.coverage.method != "sum_smallest":
            change.append("[coverage] method = 'sum_smallest'")
        return f"{' and '.join(change)} (the sparse cone program with the trace LMIs), or formulation = 'socp'"
    if config.network is not None and config.network.method == "lmi":
        return "network.method = 'spanning_tree' with formulation = 'socp' (O(n) per step)"
    if config.coverage is not None and config.coverage.method == "combinations":
        return "coverage.method = 'sum_smallest' (O(n) per target)"
    return "formulation = 'socp' (the sparse cone program, O(n + pairs) per step)"
