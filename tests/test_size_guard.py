"""The size guard's estimates and lines (coordinator/size.py `check`, `_refusal`, `cvxpy_fits`,
`sdp_seconds`), in process: the figures a refusal gives are the estimates', each limit holds
at its boundary, the dual Newton's m x m matrices are refused past 8 GiB, and the SDP's time
counts its LMIs. The mutation run of these functions (docs/testing.md, session 18) found each
of these untested. Session 19's run of cvxpy_bytes and cvxpy_seconds: the estimates against the
measurements they are fitted to, and the refusal lines users read, whole (LINES)."""

import dataclasses

import pytest

from coordinator import size
from coordinator.config import SolverConfig
from coordinator.errors import ConfigError
from coordinator.planner import Planner
from test_option_space import config


def _line(cfg, n: int, m: int = 3) -> str | None:
    try:
        Planner(cfg).check_size(n, m)
    except ConfigError as err:
        return str(err)
    return None


def _clarabel(*combo):
    return dataclasses.replace(config(*combo), solver=SolverConfig("CLARABEL"))


COLLISION = ("socp", "max_lambda2_visibility", True, None, None, 2)  # cvxpy: every pair's rows
LMI = ("sdp", "max_lambda2_visibility", False, "lmi", None, 2)  # cvxpy: the LMIs dense in the KKT


def _time_bound(cfg) -> int:
    """The least team whose cvxpy step is past the time limit while its memory fits."""
    n = next(k for k in range(10, 200) if size.cvxpy_seconds(cfg, k, 3) > size.TIME_LIMIT_S)
    assert size.cvxpy_bytes(cfg, n, 3) <= size.MEMORY_LIMIT
    return n


def test_the_memory_line_gives_the_programs_estimate_and_the_limit():
    cfg = _clarabel(*COLLISION)
    line = _line(cfg, 150)
    assert f"would need ~{size.cvxpy_bytes(cfg, 150, 3) / 2**30:.0f} GiB (limit 8 GiB)" in line, line
    assert size.cvxpy_bytes(cfg, 150, 3) / 2**30 > 10  # ~15 GiB: the figure is not the limit's


def test_the_time_line_gives_the_programs_estimate_and_the_limit():
    cfg = _clarabel(*LMI)
    n = _time_bound(cfg)
    line = _line(cfg, n)
    assert "cvxpy + Clarabel" in line and f"would take ~{size.cvxpy_seconds(cfg, n, 3):.0f} s (limit 120 s)" in line


def test_cvxpy_fits_needs_both_limits():
    cfg = _clarabel(*LMI)
    n = _time_bound(cfg)
    assert size.cvxpy_fits(cfg, 60, 3)  # 1.1 GiB, 34 s
    assert not size.cvxpy_fits(cfg, n, 3)  # memory fits, time does not
    assert not size.cvxpy_fits(_clarabel(*COLLISION), 150, 3)  # memory does not
    assert size.cvxpy_fits(_clarabel(*COLLISION), 100, 3)


def test_the_sdp_step_time_counts_its_lmis_and_grows_as_n_cubed():
    """The network LMI and the visibility LMI (no k-coverage) on the interior point: twice the
    one LMI's time; ~192 s at 1000 agents for one (docs/performance.md, session 16)."""
    two, one = config(*LMI), config("sdp", "max_lambda2_visibility", False, "lmi", (2, None), 2)
    assert size.sdp_seconds(one, 1000) == pytest.approx(192.0, rel=0.01)
    assert size.sdp_seconds(two, 1000) == pytest.approx(2 * size.sdp_seconds(one, 1000))
    assert size.sdp_seconds(config("sdp", "max_lambda2_visibility", False, None, None, 2), 1000) == \
        pytest.approx(size.sdp_seconds(one, 1000))  # the visibility LMI alone
    assert size.sdp_seconds(one, 2000) == pytest.approx(8 * size.sdp_seconds(one, 1000))
    line = _line(two, 1000)
    assert f"would take ~{size.sdp_seconds(two, 1000):.0f} s (limit 120 s)" in line and "at most 678 agents" in line
    assert "at most 854 agents" in _line(one, 1000)


def test_the_dual_newton_is_refused_past_8_gib_of_its_matrices():
    """solver FAST keeps an m x m matrix per agent: 1000 agents and 1037 targets are 8.01 GiB,
    1036 targets 7.996 GiB."""
    fast = dataclasses.replace(config("socp", "max_lambda2_visibility", False, None, None, 2),
                               solver=SolverConfig("FAST"))
    assert Planner(fast).backend(1000, 1037) == "newton"
    line = _line(fast, 1000, 1037)
    assert line is not None and "targets: 1037" in line and "(~8 GiB)" in line and "solver.name = 'auto'" in line
    assert _line(fast, 1000, 1036) is None


@pytest.mark.parametrize("limit", ["memory", "time", "sdp"])
def test_each_limit_is_the_most_a_step_may_take(monkeypatch, limit):
    """At exactly a limit the step runs; a hair above it is refused."""
    cfg = config(*LMI)
    at = {"memory": size.MEMORY_LIMIT, "time": size.TIME_LIMIT_S, "sdp": size.TIME_LIMIT_S}[limit]
    backend = "sdp_ipm" if limit == "sdp" else "cvxpy"

    def patch(value):
        monkeypatch.setattr(size, "cvxpy_bytes", lambda *a: value if limit == "memory" else 0.0)
        monkeypatch.setattr(size, "cvxpy_seconds", lambda *a: value if limit == "time" else 0.0)
        monkeypatch.setattr(size, "sdp_seconds", lambda *a: value if limit == "sdp" else 0.0)

    patch(at)
    size.check(cfg, 50, 3, backend)
    patch(at * (1.0 + 1e-12))
    with pytest.raises(ConfigError):
        size.check(cfg, 50, 3, backend)


def test_the_sdp_step_time_counts_only_the_network_lmi_and_the_sdps_visibility_lmi():
    """The spanning tree is no LMI; the SOCP's visibility is no LMI; a program with neither still
    costs one (its trace LMIs)."""
    one = size.sdp_seconds(config("sdp", "max_lambda2_visibility", False, "lmi", (2, None), 2), 1000)
    assert size.sdp_seconds(config("sdp", "max_lambda2_visibility", False, "spanning_tree", None, 2), 1000) == \
        pytest.approx(one)
    assert size.sdp_seconds(config("socp", "max_lambda2_visibility", False, "lmi", None, 2), 1000) == pytest.approx(one)
    assert size.sdp_seconds(config("sdp", "min_trace_covariance", False, None, (2, None), 2), 1000) == \
        pytest.approx(one)


def test_each_backend_is_held_to_its_own_limit_only():
    """The m x m matrices are the dual Newton's alone: the same 1037 targets pass on the cone
    program and, for a small team, on the SDP interior point."""
    cfg = config(*LMI)
    size.check(cfg, 1000, 1037, "cone")
    size.check(cfg, 100, 4000, "sdp_ipm")
    with pytest.raises(ConfigError, match="dual Newton"):
        size.check(cfg, 1000, 1037, "newton")


def test_cvxpy_fits_at_exactly_both_limits(monkeypatch):
    cfg = config(*LMI)
    monkeypatch.setattr(size, "cvxpy_bytes", lambda *a: size.MEMORY_LIMIT)
    monkeypatch.setattr(size, "cvxpy_seconds", lambda *a: size.TIME_LIMIT_S)
    assert size.cvxpy_fits(cfg, 50, 3)


def test_the_sdp_step_time_grows_as_the_dimension_squared():
    """R^3: 9/4 of R^2's time (d^2 of the Schur complement's d n columns, squared over n^3)."""
    r2, r3 = config(*LMI), config(*LMI[:-1], 3)
    assert size.sdp_seconds(r3, 400) == pytest.approx(9 / 4 * size.sdp_seconds(r2, 400))
    assert size.sdp_seconds(r3, 150) == pytest.approx(40 * 12 * 9 * 150**3 * 2 / size.SDP_FLOPS)


def test_the_dual_newton_at_exactly_8_gib_runs():
    """1024 agents x 1024 targets x 1024 x 8 bytes is 8 GiB to the byte: at the limit, not past it."""
    fast = dataclasses.replace(config("socp", "max_lambda2_visibility", False, None, None, 2),
                               solver=SolverConfig("FAST"))
    assert 8.0 * 1024 * 1024 * 1024 == size.MEMORY_LIMIT
    size.check(fast, 1024, 1024, "newton")
    with pytest.raises(ConfigError, match="dual Newton"):
        size.check(fast, 1025, 1024, "newton")


@pytest.mark.parametrize("most", [1, 2, 3, 7, 499, 999, 1000])
def test_the_largest_team_that_fits_is_found_by_bisection(most):
    """`_largest` finds the last k that fits (1 always does) in O(log n) looks, not one by one:
    a refusal's "at most N" costs ~log2(n) size estimates."""
    looked = []

    def fits(k):
        looked.append(k)
        return k <= most

    assert size._largest(fits, 1000) == most
    assert len(looked) <= 11, looked  # ceil(log2(1000)) + 1
    assert all(1 <= k <= 1000 for k in looked)


def test_the_memory_estimate_is_what_cvxpy_took_or_more():
    """The two measurements the estimate is fitted to (coordinator/size.py): the SOCP with
    collision at 150 agents held 8.8 GB resident; with the network LMI it was killed past 24 GB.
    The estimate is at least that, and not more than twice it where the run finished."""
    collision = _clarabel(*COLLISION)
    assert 8.8e9 <= size.cvxpy_bytes(collision, 150, 3) <= 2 * 8.8e9
    assert size.cvxpy_bytes(_clarabel("socp", "max_lambda2_visibility", False, "lmi", None, 2), 150, 3) >= 24e9
    assert size.cvxpy_bytes(collision, 150, 3) > 10 * size.cvxpy_bytes(_clarabel(*COLLISION[:2], False, None, None, 2), 150, 3)


@pytest.mark.parametrize("n, lmis, measured", [(30, 2, 0.9), (40, 2, 2.3), (50, 2, 8.5), (60, 2, 25.0), (60, 1, 5.5)])
def test_the_time_estimate_is_within_a_factor_of_the_measured_step(n, lmis, measured):
    """min_trace_covariance on the SDP through cvxpy + Clarabel, 3 targets: its visibility LMIs of
    size n + 3 (two without the weights' cutoff, one with it) took these seconds a step
    (coordinator/size.py's docstring); the estimate is within 2.5x of each."""
    cfg = _clarabel("sdp", "min_trace_covariance", False, None, None, 2)
    cfg = dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, cutoff=lmis == 1))
    assert size._visibility_lmis(cfg) == lmis
    assert measured / 2.5 <= size.cvxpy_seconds(cfg, n, 3) <= 2.5 * measured


# The refusal lines users read, whole, for seven configurations chosen so that each term of
# cvxpy_bytes and cvxpy_seconds decides at least one of them: a change to any term that moves a
# line anywhere in the option space (tests/test_option_space.SPACE x solvers "auto" and
# "CLARABEL" x 30 to 5000 agents x 3 or 20 targets) moves one of these (the mutation run of
# session 19, docs/testing.md). A recalibration of the estimates changes them on purpose:
# update them, and docs/perf's sweep tables, with the new lines.
# (solver, combination as tests/test_option_space.config takes it, agents, targets, the line)
LINES = [
    ('auto', ('sdp', 'min_trace_covariance', True, 'lmi', (2, 'combinations'), 3), 5000, 3,
     "agents: 5000, formulation = 'sdp', objective = 'min_trace_covariance', network.method = "
     "'lmi', [collision], coverage.method = 'combinations': the step's program (cvxpy, every agent "
     'pair) would need ~97831893 GiB (limit 8 GiB); at most 400 agents fit, or network.method = '
     "'spanning_tree' and [coverage] method = 'sum_smallest' (the sparse cone program with the "
     "trace LMIs), or formulation = 'socp'"),
    ('CLARABEL', ('sdp', 'max_lambda2_visibility', False, 'lmi', None, 2), 1000, 3,
     "agents: 1000, formulation = 'sdp', network.method = 'lmi', solver.name = 'CLARABEL': the "
     "step's program (cvxpy, every agent pair) would need ~78438 GiB (limit 8 GiB); at most 74 "
     "agents fit, or solver.name = 'auto' (the sparse fast paths)"),
    ('auto', ('socp', 'max_lambda2_visibility', False, None, (3, 'combinations'), 2), 30, 3,
     "agents: 30, formulation = 'socp', coverage.method = 'combinations': one step of the program "
     "(cvxpy + Clarabel, its LMIs dense in Clarabel's KKT system) would take ~3890687 s (limit 120 "
     "s); at most 28 agents fit, or coverage.method = 'sum_smallest' (O(n) per target)"),
    ('CLARABEL', ('socp', 'max_lambda2_visibility', False, 'spanning_tree', (2, None), 2), 1000, 3,
     "agents: 1000, formulation = 'socp', network.method = 'spanning_tree', coverage.method = "
     "'sum_smallest', solver.name = 'CLARABEL': the step's program (cvxpy, every agent pair) would "
     "need ~33461 GiB (limit 8 GiB); at most 124 agents fit, or solver.name = 'auto' (the sparse "
     'fast paths)'),
    ('CLARABEL', ('socp', 'min_trace_covariance', False, None, None, 3), 5000, 3,
     "agents: 5000, formulation = 'socp', objective = 'min_trace_covariance', solver.name = "
     "'CLARABEL': the step's program (cvxpy, every agent pair) would need ~18 GiB (limit 8 GiB); "
     "at most 3343 agents fit, or solver.name = 'auto' (the sparse fast paths)"),
    ('auto', ('sdp', 'min_trace_covariance', False, 'spanning_tree', (3, 'combinations'), 3), 5000, 20,
     "agents: 5000, formulation = 'sdp', objective = 'min_trace_covariance', network.method = "
     "'spanning_tree', coverage.method = 'combinations': the step's program (cvxpy, every agent "
     'pair) would need ~18619041880492 GiB (limit 8 GiB); at most 28 agents fit, or [coverage] '
     "method = 'sum_smallest' (the sparse cone program with the trace LMIs), or formulation = "
     "'socp'"),
    ('auto', ('sdp', 'max_lambda2_visibility', False, 'spanning_tree', (3, 'combinations'), 3), 5000, 3,
     "agents: 5000, formulation = 'sdp', network.method = 'spanning_tree', coverage.method = "
     "'combinations': the step's program (cvxpy, every agent pair) would need ~418964842474 GiB "
     "(limit 8 GiB); at most 28 agents fit, or coverage.method = 'sum_smallest' (O(n) per target)"),
]


@pytest.mark.parametrize("solver, combo, n, m, line", LINES)
def test_the_refusal_lines_users_read(solver, combo, n, m, line):
    cfg = dataclasses.replace(config(*combo), solver=SolverConfig(solver))
    assert _line(cfg, n, m) == line


def test_the_sdp_counts_a_second_visibility_lmi_only_for_tails_it_keeps():
    """With the weights' cutoff, an ascent objective keeps a second LMI for the tails only when
    track_tails > 0; without the cutoff there are always two."""
    cfg = config("sdp", "max_lambda2_visibility", False, None, None, 2)
    assert cfg.sensing.cutoff and cfg.sensing.track_tails > 0 and size._visibility_lmis(cfg) == 2
    none = dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, track_tails=0.0))
    assert size._visibility_lmis(none) == 1
    uncut = dataclasses.replace(none, sensing=dataclasses.replace(none.sensing, cutoff=False))
    assert size._visibility_lmis(uncut) == 2


def test_the_time_of_a_solver_other_than_clarabel_is_not_estimated():
    assert size.cvxpy_seconds(_clarabel(*LMI), 150, 3) > 0.0
    other = dataclasses.replace(config(*LMI), solver=SolverConfig("SCS"))
    assert size.cvxpy_seconds(other, 150, 3) == 0.0
