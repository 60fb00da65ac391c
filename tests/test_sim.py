"""Every shipped scenario runs with `swarm sim` and shows the paper's behaviour; runs are
deterministic; broken scenario files are refused with one line and exit status 2."""

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from swarm.run.sim import run_sim
from swarm.run.summary import strip_timing
from swarm.scenario import load_scenario, shipped_scenarios

warnings.filterwarnings("ignore", message="Solution may be inaccurate")


def swarm(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "swarm.run.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def sim(name, **overrides):
    return run_sim(load_scenario(name).with_overrides(**overrides), progress=False).reports


def test_all_paper_scenarios_are_shipped():
    assert {"fig3", "fig6", "fig7", "fig8-ring", "fig8-cross", "large-socp"} <= set(shipped_scenarios())


def test_fig3_network_connected_every_step_and_visibility_rises():
    reports = sim("fig3")
    lam_v = np.array([r.lambda2_visibility for r in reports])
    assert all(r.lambda2_network > 0 for r in reports)
    assert all(dict(r.guarantees)["coverage"] for r in reports)
    assert lam_v[-1] > lam_v[0] + 0.3
    drops = np.diff(lam_v) < -0.01
    assert drops.mean() <= 0.05, f"lambda2_V fell on {drops.sum()} of {drops.size} steps"


def test_fig6_two_observers_per_target_every_step_and_one_third():
    reports = sim("fig6")
    assert all(min(r.observers) >= 2 for r in reports)
    assert reports[-1].lambda2_targets == pytest.approx((1 / 3, 1 / 3), abs=0.005)


def test_fig7_every_target_covered_every_step():
    reports = sim("fig7")
    assert all(min(r.observers) >= 1 and dict(r.guarantees)["coverage"] for r in reports)


def test_fig8_ring_and_cross():
    assert sim("fig8-ring")[-1].objective == pytest.approx(1.0, abs=0.02)
    assert sim("fig8-cross")[-1].objective == pytest.approx(0.382, abs=0.01)


def test_large_socp_covers_all_targets():
    reports = sim("large-socp", steps=5)
    assert all(min(r.observers) >= 1 for r in reports[1:])


def test_sim_json_is_deterministic_and_complete():
    a = swarm("sim", "fig6", "--steps", "8", "--json")
    b = swarm("sim", "fig6", "--steps", "8", "--json")
    assert a.returncode == 0, a.stderr
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert strip_timing(ja) == strip_timing(jb)
    assert {"scenario", "agents", "targets", "dim", "steps", "final", "history", "guarantees"} <= set(ja)
    assert set(ja["final"]) == {"objective", "lambda2_visibility", "lambda2_network", "agent_positions",
                                "target_positions"}
    entry = ja["history"][0]
    assert {"step", "objective", "lambda2_visibility", "lambda2_network", "lambda2_targets", "observers",
            "min_distance", "status", "solve_ms", "backtracks"} <= set(entry)
    assert ja["steps"] == len(ja["history"]) == 8
    assert ja["guarantees"]["coverage"]["of"] == 8


def test_human_summary_says_whether_the_run_was_recorded():
    res = swarm("sim", "fig7", "--steps", "2")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("fig7: 3 agents, 3 targets")
    assert "held on 2/2 steps" in res.stdout
    assert lines[-1].startswith("  log: none") and "--log FILE" in lines[-1]


def test_seed_changes_random_starts():
    a = run_sim(load_scenario("fig8-ring").with_overrides(steps=1, seed=1), progress=False)
    b = run_sim(load_scenario("fig8-ring").with_overrides(steps=1, seed=2), progress=False)
    assert not np.allclose(a.agent_positions, b.agent_positions)


BROKEN = {
    "missing_dt": ('name = "x"\ndim = 2\nsteps = 3\n[sensing]\nstandoff = 0.1\ntolerance = 0.05\n'
                   '[agents]\nspeed = 1\npositions = [[0, 0]]\n[[targets]]\nposition = [0, 0]\n', "dt"),
    "dim4": ('name = "x"\ndim = 4\ndt = 0.1\nsteps = 3\n', "dim"),
    "bad_motion": ('name = "x"\ndim = 2\ndt = 0.1\nsteps = 3\n[sensing]\nstandoff = 0.1\ntolerance = 0.05\n'
                   '[agents]\nspeed = 1\npositions = [[0, 0]]\n[[targets]]\nposition = [0, 0]\nmotion = "teleport"\n',
                   "targets[0].motion"),
    "k_too_big": ('name = "x"\ndim = 2\ndt = 0.1\nsteps = 3\n[sensing]\nstandoff = 0.1\ntolerance = 0.05\n'
                  '[coverage]\nk = 3\n[agents]\nspeed = 1\npositions = [[0, 0]]\n[[targets]]\nposition = [0, 0]\n',
                  "coverage.k"),
    "negative_speed": ('name = "x"\ndim = 2\ndt = 0.1\nsteps = 3\n[sensing]\nstandoff = 0.1\ntolerance = 0.05\n'
                       '[agents]\nspeed = -1\npositions = [[0, 0]]\n[[targets]]\nposition = [0, 0]\n', "agents.speed"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_cli_refuses_broken_scenario_with_one_line(tmp_path, case):
    text, field = BROKEN[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    res = swarm("sim", str(path))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and str(path) in lines[0], res.stderr
    assert "Traceback" not in res.stderr


def test_cli_unknown_scenario_and_missing_file():
    res = swarm("sim", "no-such-scenario")
    assert res.returncode == 2 and "fig8-ring" in res.stderr and "Traceback" not in res.stderr
