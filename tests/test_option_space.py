"""Every combination of the options a scenario allows, at the team sizes users run: each one is
built on a fast path (the SOCP dual Newton, the sparse cone program, the structured SDP interior
point) or refused before anything is built, in one line that names the scenario fields. The
SOCP, and any formulation with k-coverage by sum_smallest (the default) or by combinations with
k <= 2, never reaches cvxpy at any size.
(benchmarks/sweep_scenarios.py times the same space as `swarm sim` runs it; docs/performance.md.)
"""

from __future__ import annotations

import itertools

import pytest

from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.errors import ConfigError
from coordinator.planner import Planner
from swarm.measurement import MeasurementModel

OBJECTIVES = ("max_lambda2_visibility", "max_min_coverage", "min_motion", "min_trace_covariance")
NETWORKS = (None, "spanning_tree", "two_edge", "lmi")
COVERAGE = (None, (2, None), (3, None), (2, "combinations"), (3, "combinations"))  # (k, method); None: the default
SPACE = list(itertools.product(("socp", "sdp"), OBJECTIVES, (False, True), NETWORKS, COVERAGE, (2, 3)))
FAST = {"newton", "cone", "sdp_ipm"}


def config(formulation, objective, collision, network, coverage, dim) -> PlannerConfig:
    net = None
    if network is not None:
        net = NetworkConfig(q_min=0.1, q_max=0.6, method="lmi" if network == "lmi" else "spanning_tree",
                            edge_connectivity=2 if network == "two_edge" else 1)
    cov = None
    if coverage is not None:
        k, method = coverage
        cov = CoverageConfig(k=k) if method is None else CoverageConfig(k=k, method=method)
    extra = {"measurement": MeasurementModel(model="range_bearing")} if objective == "min_trace_covariance" else {}
    return PlannerConfig(dim=dim, dt=0.1, speeds=0.2, formulation=formulation, objective=objective,
                         sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1,
                                               gamma="scale_free", agent_agent=1.0),
                         network=net, coverage=cov, collision=CollisionConfig(0.01) if collision else None,
                         solver=SolverConfig("auto"), **extra)


def always_sparse(combo) -> bool:
    """No LMI in the program: the SOCP, or k-coverage by its default method (sum_smallest) or by
    combinations with k <= 2 (second-order cones), with no network LMI."""
    formulation, _, _, network, coverage, _ = combo
    if network == "lmi" or (coverage is not None and coverage[1] == "combinations" and coverage[0] > 2):
        return False
    return formulation == "socp" or coverage is not None


def outcome(cfg: PlannerConfig, n: int, m: int = 3) -> str:
    """The backend the planner builds for n agents, or "refused" (after checking the refusal
    is one line that names a scenario field and what would fit)."""
    planner = Planner(cfg)
    try:
        planner.check_size(n, m)
    except ConfigError as err:
        text = str(err)
        assert "\n" not in text and f"agents: {n}" in text and ("at most" in text or "fit" in text), text
        return "refused"
    return planner.backend(n, m)


@pytest.mark.parametrize("n", [150, 1000])
def test_every_combination_is_on_a_fast_path_or_refused_in_one_line(n):
    seen = {}
    for combo in SPACE:
        got = outcome(config(*combo), n)
        assert got in FAST | {"refused"}, (combo, got)
        seen[combo] = got
        if always_sparse(combo):
            assert got in ("newton", "cone"), (combo, got)  # the SOCP and the default k-coverage: O(n) always
    # the space holds both outcomes: a test that cannot tell them apart would pass on anything
    assert "refused" in seen.values() and "cone" in seen.values()


def _refusal(cfg: PlannerConfig, n: int, m: int = 3) -> str | None:
    try:
        Planner(cfg).check_size(n, m)
    except ConfigError as err:
        return str(err)
    return None


def test_the_team_a_refusal_says_fits_does_and_one_more_agent_does_not():
    """"At most N agents fit": N agents pass the whole check, on the backend the planner picks
    for N, and N + 1 do not. Before, N came from the one limit that refused: a team sized by the
    line could be refused again by the other limit (k = 3 by combinations, 60 agents: "at most
    38", then at 38 "at most 36"), and 32 cells at 1000 agents named fewer than fit (the
    structured interior point takes more than cvxpy)."""
    import dataclasses
    import re

    kinds = set()
    for solver in ("auto", "CLARABEL"):
        for n in (60, 150, 1000):
            for combo in SPACE:
                cfg = dataclasses.replace(config(*combo), solver=SolverConfig(solver))
                line = _refusal(cfg, n)
                if line is None:
                    continue
                kinds.add("GiB" if "GiB" in line else "cvxpy + Clarabel" if "cvxpy + Clarabel" in line else "SDP")
                fit = int(re.search(r"at most (\d+) agents fit", line).group(1))
                assert 1 <= fit < n, (combo, solver, n, line)
                assert _refusal(cfg, fit) is None, (combo, solver, n, fit, _refusal(cfg, fit))
                assert _refusal(cfg, fit + 1) is not None, (combo, solver, n, fit)
    assert kinds == {"GiB", "cvxpy + Clarabel", "SDP"}  # every limit's line was tried


def test_small_teams_reach_the_reference_only_where_no_fast_path_builds():
    """At 8 agents nothing is refused; cvxpy only for what no fast path builds (an LMI under
    min_motion or min_trace_covariance, or fewer agents than the structured interior point takes)."""
    for combo in SPACE:
        got = outcome(config(*combo), 8)
        assert got != "refused", combo
        if always_sparse(combo):
            assert got in ("newton", "cone"), (combo, got)


def test_the_sweep_runs_a_cell_as_swarm_sim_does_and_reports_a_refusal_without_temp_paths():
    """benchmarks/sweep_scenarios.py --cell: one configuration in a child process, as `swarm sim`
    runs it (its median step, statuses, guarantees broken), or the size guard's refusal, with the
    cell file named without this machine's temporary folder."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "sweep_scenarios.py"

    def cell(*args):
        done = subprocess.run([sys.executable, str(script), "--cell", *args], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    ran = cell("socp", "20", "2", "max_lambda2_visibility", "1", "spanning_tree", "k=2 combinations", "3")
    assert ran["statuses"] == ["optimal"] and ran["broken"] == [] and ran["median_ms"] > 0.0
    refused = cell("sdp", "1000", "2", "min_trace_covariance", "1", "lmi", "off", "2")
    assert refused["error"].startswith("ConfigError: cell.toml: agents: 1000") and "/" not in refused["error"].split(":")[1]
