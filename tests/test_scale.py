"""Every guarantee at every team size (issue 13): the shipped large-full and huge-full keep
coverage >= k, lambda2(L_N) > 0 and separation >= d_min on every step, measured here from the
positions alone; a configuration too large for this machine is refused in one line before
anything is built; SIGTERM and Ctrl-C end a run promptly, also in the middle of a solve."""

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from coordinator.solvers.pairs import components, pairs_within
from swarm.run.sim import run_sim
from swarm.scenario import load_scenario


def positions_per_step(sc, certificates=None):
    """(agents, targets) after every step of a swarm sim run of sc (certificates: a list that
    gets each step report's network_certificate)."""
    seen = []

    def record(k, res, x, targets):
        seen.append((np.array(x), np.array(targets)))
        if certificates is not None:
            certificates.append(res.report.network_certificate)

    run_sim(sc, on_step=record, progress=False)
    return seen


def check_guarantees(sc, states, dense_lambda2: bool) -> int:
    """Assert every guarantee of sc at each (x, o); returns the number of steps checked."""
    s, k, q_max, d_min = sc.sensing, sc.coverage.k[0], sc.network.q_max, sc.collision.d_min
    for step, (x, o) in enumerate(states):
        dist = np.linalg.norm(x[:, None, :] - o[None, :, :], axis=2)
        observers = ((dist >= s.standoff - s.tolerance_low) & (dist <= s.standoff + s.tolerance_high)).sum(axis=0)
        assert observers.min() >= k, (step, observers)
        i, j, d = pairs_within(x, q_max)
        assert components(x.shape[0], i, j) == 1, step
        if dense_lambda2:  # lambda2 of f_N (eq. 10) by an eigensolve of the whole Laplacian
            diff = np.linalg.norm(x[:, None] - x[None, :], axis=2)
            span = q_max - sc.network.q_min
            f = np.where(diff <= sc.network.q_min, 1.0,
                         np.where(diff <= q_max, np.exp(-5.0 * (diff - sc.network.q_min) / span), 0.0))
            np.fill_diagonal(f, 0.0)
            assert np.linalg.eigvalsh(np.diag(f.sum(axis=1)) - f)[1] > 0.0, step
        near = pairs_within(x, 2.0 * d_min)[2]
        assert near.size == 0 or near.min() >= d_min * (1.0 - 1e-9), (step, near.min())
    return len(states)


def test_large_full_keeps_every_guarantee_every_step():
    sc = load_scenario("large-full")
    assert sc.n_agents == 150 and sc.formulation == "socp" and sc.network.method == "spanning_tree"
    certificates = []
    assert check_guarantees(sc, positions_per_step(sc, certificates), dense_lambda2=True) == sc.steps
    assert set(certificates) == {"spanning_tree"}  # the step report says which certificate held


def test_huge_full_keeps_every_guarantee_every_step():
    sc = load_scenario("huge-full").with_overrides(steps=8)
    assert sc.n_agents == 1000
    states = positions_per_step(sc)
    assert check_guarantees(sc, states, dense_lambda2=False) == 8
    check_guarantees(sc, states[-1:], dense_lambda2=True)  # one full eigensolve of the 1000-agent L_N


def test_the_guarantee_check_can_fail():
    """The same check refuses a run whose agents collide or fall apart."""
    sc = load_scenario("large-full")
    x, o = positions_per_step(sc.with_overrides(steps=1))[0]
    bad = x.copy()
    bad[1] = bad[0] + 0.1 * sc.collision.d_min
    with pytest.raises(AssertionError):
        check_guarantees(sc, [(bad, o)], dense_lambda2=False)
    far = x.copy()
    far[0] = 100.0
    with pytest.raises(AssertionError):
        check_guarantees(sc, [(far, o)], dense_lambda2=False)


BIG_SDP = """name = "big-sdp"
dim = 2
dt = 0.1
steps = {steps}
formulation = "{formulation}"
[sensing]
standoff = 0.2
tolerance = 0.1
gamma = "scale_free"
agent_agent = 1
[network]
q_min = 0.1
q_max = 0.6
[collision]
d_min = 0.01
[agents]
speed = 0.2
random = {{ count = {count}, center = [0.0, 0.0], sigma = 0.3 }}
[[targets]]
position = [-0.2, 0.0]
[[targets]]
position = [0.2, 0.1]
"""


def swarm(*args, **kw):
    return subprocess.run([sys.executable, "-m", "swarm.run.cli", *args], capture_output=True, text=True,
                          timeout=120, **kw)


@pytest.mark.parametrize("formulation,count,solver,fix", [
    ("sdp", 1000, "auto", "spanning_tree"),  # the structured interior point: ~6 min a step
    ("socp", 1000, "auto", "spanning_tree"),  # the SOCP with the network LMI: the same
    ("socp", 400, "CLARABEL", "solver.name = 'auto'"),  # cvxpy with every pair: hundreds of GiB
])
def test_a_step_too_large_is_refused_in_one_line(tmp_path, formulation, count, solver, fix):
    """Refused before anything is built, naming the file, the fields and what would fit."""
    path = tmp_path / "big.toml"
    text = BIG_SDP.format(steps=3, formulation=formulation, count=count).replace("q_max = 0.6",
                                                                                  'q_max = 0.6\nmethod = "lmi"')
    path.write_text(text + f'[solver]\nname = "{solver}"\n')
    out = swarm("sim", str(path))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    line = lines[0]
    assert str(path) in line and "network.method = 'lmi'" in line and f"agents: {count}" in line
    assert "at most" in line and fix in line


def test_the_same_team_with_the_spanning_tree_is_accepted(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(BIG_SDP.format(steps=1, formulation="socp", count=400))
    out = swarm("sim", str(path), "--json")
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_run_in_the_middle_of_a_solve(tmp_path, signum):
    """A 400-agent SDP step with the network LMI takes several seconds; the signal arrives
    inside one, and the run ends with the signal's status, the log complete (a run that
    waited for the step to end would take the rest of the step, and the next)."""
    path, log = tmp_path / "slow.toml", tmp_path / "slow.mcap"
    path.write_text(BIG_SDP.format(steps=50, formulation="sdp", count=400))
    proc = subprocess.Popen([sys.executable, "-m", "swarm.run.cli", "sim", str(path), "--log", str(log), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0
    while not log.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # the log opens at start-up, just before the first step
    assert log.exists(), proc.communicate()
    time.sleep(3.0)  # then inside the first step's solve (its interior point runs ~20 s here)
    assert proc.poll() is None, proc.communicate()
    sent = time.monotonic()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    took = time.monotonic() - sent
    assert proc.returncode == 128 + signum, err
    assert "stopped by" in err and "Traceback" not in err
    assert took < 3.0, took  # the step in progress alone takes longer than this
    info = swarm("log", "info", str(log))
    assert info.returncode == 0 and "complete" in info.stdout, info.stdout + info.stderr


def _crowd(tmp_path, count, sigma=0.3, formulation="socp", dim=2):
    path = tmp_path / f"crowd-{count}-{sigma}-{dim}.toml"
    text = BIG_SDP.format(steps=3, formulation=formulation, count=count).replace("sigma = 0.3", f"sigma = {sigma}")
    if dim == 3:
        for old, new in (("dim = 2", "dim = 3"), ("center = [0.0, 0.0]", "center = [0.0, 0.0, 0.0]"),
                         ("[-0.2, 0.0]", "[-0.2, 0.0, 0.0]"), ("[0.2, 0.1]", "[0.2, 0.1, 0.1]")):
            assert old in text
            text = text.replace(old, new)
    path.write_text(text)
    return path


def _crowd_refusal(path):
    from coordinator.errors import ConfigError
    from coordinator.from_scenario import planner_config

    try:
        planner_config(load_scenario(path))
    except ConfigError as exc:
        return str(exc)
    return None


def test_a_crowd_too_dense_is_refused_in_one_line(tmp_path):
    """20,000 agents from N(0, 0.3) with collision rows: ~1.4 million pairs that can meet in a
    step, a first step of more than 16 minutes (docs/performance.md, session 17). The team's
    size alone does not show it: refused at load, before anything is built, in one line."""
    path = _crowd(tmp_path, 20000)
    out = swarm("sim", str(path))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    line = lines[0]
    assert str(path) in line and "agents: 20000" in line and "[collision]" in line
    assert "pairs of agents that can meet within one step" in line and "limit 120 s" in line
    assert "agents of the same spread fit" in line and "as spread out" in line and "collision.d_min" in line


@pytest.mark.parametrize("dim,count", [(2, 20000), (3, 30000)])
def test_the_team_and_the_spread_the_refusal_suggests_fit(tmp_path, dim, count):
    """In R^3 the factor fills in faster at the same pairs (30,000 agents, 194,036 pairs: 212 s
    a step; 10,000 in R^2 with 347,233 pairs: 64-109 s): each dimension has its own fit."""
    import re

    line = _crowd_refusal(_crowd(tmp_path, count, dim=dim))
    fit = int(re.search(r"about ([\d,]+) agents", line).group(1).replace(",", ""))
    wider = float(re.search(r"starts ([\d.]+)x as spread out", line).group(1))
    assert count / 2 < fit < count and 1.0 < wider < 2.0
    assert _crowd_refusal(_crowd(tmp_path, int(0.95 * fit), dim=dim)) is None
    assert _crowd_refusal(_crowd(tmp_path, int(1.05 * fit), dim=dim)) is not None
    assert _crowd_refusal(_crowd(tmp_path, count, sigma=round(0.3 * wider, 6), dim=dim)) is None
    assert _crowd_refusal(_crowd(tmp_path, count, sigma=round(0.3 * (1 + (wider - 1) / 2), 6), dim=dim)) is not None


def test_the_crowd_check_counts_the_planners_collision_rows():
    """size.crowd_pairs is the number of pairs the planner gives collision rows at those
    positions (pairs.meeting_pairs), without listing them."""
    from coordinator import size
    from coordinator.config import CollisionConfig, PlannerConfig
    from coordinator.solvers.pairs import meeting_pairs

    rng = np.random.default_rng(3)
    for dim, n in ((2, 3000), (3, 4000)):
        x = rng.normal(0.0, 0.3, (n, dim))
        config = PlannerConfig(dim=dim, dt=0.1, speeds=0.2, formulation="socp", collision=CollisionConfig(0.01))
        i, _, _ = meeting_pairs(x, np.full(n, 0.02), 0.01)
        got = size.crowd_pairs(config, x)
        assert isinstance(got, int) and got == i.size > 1000


def test_the_crowd_check_is_for_the_cone_programs_collision_rows_only(tmp_path):
    """No collision rows, or another backend (the SDP's interior point has its own n^3 guard):
    the crowd's pairs are not counted against it."""
    text = _crowd(tmp_path, 20000).read_text().replace("[collision]\nd_min = 0.01\n", "")
    plain = tmp_path / "plain.toml"
    plain.write_text(text)
    assert _crowd_refusal(plain) is None
    sdp = _crowd_refusal(_crowd(tmp_path, 20000, formulation="sdp"))
    assert sdp is not None and "one SDP step would take" in sdp and "pairs of agents" not in sdp


def test_the_crowd_check_leaves_the_other_backends_to_their_own_guards():
    """The same dense starts, refused on the cone program, pass for every other backend."""
    from coordinator import size
    from coordinator.config import CollisionConfig, PlannerConfig
    from coordinator.errors import ConfigError

    x = np.random.default_rng(0).normal(0.0, 0.3, (20000, 2))
    config = PlannerConfig(dim=2, dt=0.1, speeds=0.2, formulation="socp", collision=CollisionConfig(0.01))
    with pytest.raises(ConfigError, match="pairs of agents"):
        size.check_crowd(config, x, "cone")
    for backend in ("newton", "sdp_ipm", "cvxpy"):
        size.check_crowd(config, x, backend)


def test_a_crowd_estimated_at_the_limit_is_taken(monkeypatch):
    """The limit is the most a step may take: a crowd whose step is estimated at exactly
    TIME_LIMIT_S runs, one a hair above it is refused."""
    from coordinator import size
    from coordinator.config import CollisionConfig, PlannerConfig
    from coordinator.errors import ConfigError

    x = np.random.default_rng(1).normal(0.0, 0.3, (500, 2))
    config = PlannerConfig(dim=2, dt=0.1, speeds=0.2, formulation="socp", collision=CollisionConfig(0.01))
    monkeypatch.setattr(size, "crowd_seconds", lambda pairs, dim: size.TIME_LIMIT_S)
    size.check_crowd(config, x, "cone")
    monkeypatch.setattr(size, "crowd_seconds", lambda pairs, dim: size.TIME_LIMIT_S * (1.0 + 1e-12))
    with pytest.raises(ConfigError, match="limit 120 s"):
        size.check_crowd(config, x, "cone")
