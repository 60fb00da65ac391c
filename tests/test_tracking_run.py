"""Estimation runs end to end (issue #15) on the real nodes: the agents' sensors, the
coordinator's filter, the world-sim's truth report, the --json history, and the coordinator
never touching the truth. (The filter itself: test_estimation.py; the objective:
test_trace_objective.py; lockstep == sim: test_one_path.py; the ACL: test_acl.py.)"""

from __future__ import annotations

import json
import subprocess
import sys
import numpy as np
import pytest

from swarm import protocol as P
from swarm.bus import LocalBus
from swarm.run.sim import run_sim
from swarm.run.summary import summarize
from swarm.scenario import load_scenario, parse_scenario, shipped_scenarios
from swarm.sensor import Sensor

ESTIMATION = [n for n in shipped_scenarios() if load_scenario(n).estimating]


def test_four_estimation_scenarios_are_shipped():
    models = {load_scenario(n).measurement.model for n in ESTIMATION}
    dims = {load_scenario(n).dim for n in ESTIMATION}
    assert len(ESTIMATION) >= 4 and {"bearing", "range_bearing"} <= models and dims == {2, 3}
    bearing_k2 = [n for n in ESTIMATION if load_scenario(n).measurement.model == "bearing"
                  and load_scenario(n).coverage and min(load_scenario(n).coverage.k) == 2]
    assert bearing_k2, "the paper's camera case: bearing-only with k = 2"


@pytest.mark.parametrize("name", ESTIMATION)
def test_json_history_has_the_estimation_fields(name):
    done = subprocess.run([sys.executable, "-m", "swarm.run.cli", "sim", name, "--steps", "6", "--json"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    s = json.loads(done.stdout)
    m = s["targets"]
    for h in s["history"]:
        for f in ("estimate_error", "trace_covariance", "nees", "observers_truth"):
            assert len(h[f]) == m, (f, h[f])
        assert isinstance(h["coverage_truth"], bool)
    last = s["history"][-1]
    assert all(isinstance(v, float) and v >= 0 for f in ("estimate_error", "trace_covariance", "nees")
               for v in last[f]), last
    # the error is small next to the band (the filter tracks), and consistent with tr P
    assert max(last["estimate_error"]) < 0.2 * load_scenario(name).sensing.standoff


def test_truth_report_matches_the_truth_and_the_estimates():
    sc = load_scenario("track-bearing").with_overrides(steps=5)
    r = run_sim(sc, progress=False)
    assert sorted(r.truths) == list(range(5))
    for k, t in r.truths.items():
        assert t.step == k and len(t.estimate_error) == sc.n_targets
        assert t.coverage == all(o >= 2 for o in t.observers)  # k = 2 in track-bearing
    hist = summarize(sc, r.reports, r.agent_positions, r.target_positions, truths=r.truths)["history"]
    assert [h["coverage_truth"] for h in hist] == [r.truths[k].coverage for k in range(5)]


def test_the_coordinator_never_subscribes_to_the_truth(monkeypatch):
    keys: list[str] = []
    real = LocalBus.subscribe

    def spy(self, key_expr, callback):
        keys.append(key_expr)
        return real(self, key_expr, callback)

    from coordinator import node as cnode
    monkeypatch.setattr(LocalBus, "subscribe", spy)
    sc = load_scenario("track-evaders").with_overrides(steps=2)
    bus = LocalBus()
    import threading
    coord = cnode.CoordinatorNode(bus, sc, "t", "lockstep", threading.Event())
    try:
        assert P.targets_key("t") not in keys and P.truth_key("t") not in keys
        assert P.clock_key("t") in keys and P.all_agents_key("t", "measurement") in keys
    finally:
        coord.close()
    keys.clear()
    plain = cnode.CoordinatorNode(bus, load_scenario("fig7"), "u", "lockstep", threading.Event())
    try:
        assert P.targets_key("u") in keys  # the paper's setting: the targets are known
    finally:
        plain.close()


def test_no_fix_yet_holds_every_agent():
    text = (load_scenario("track-evaders").text
            .replace("positions = [[-0.15, 0.0], [-0.09, 0.0], [-0.03, 0.0], [0.03, 0.0], [0.09, 0.0], [0.15, 0.0]]",
                     "positions = [[-2.0, 0.0], [-2.1, 0.0], [-2.2, 0.0], [2.0, 0.0], [2.1, 0.0], [2.2, 0.0]]"))
    sc = parse_scenario(text).with_overrides(steps=3)
    r = run_sim(sc, progress=False)
    assert [rep.status for rep in r.reports] == ["hold:no_estimates"] * 3
    np.testing.assert_array_equal(r.agent_positions, sc.initial_agent_positions())
    assert all(v is None for t in r.truths.values() for v in t.estimate_error)


def test_bad_measurements_are_dropped_and_counted():
    sc = load_scenario("track-evaders")
    import threading
    from coordinator.node import CoordinatorNode
    bus = LocalBus()
    coord = CoordinatorNode(bus, sc, "t", "lockstep", threading.Event())
    try:
        good = Sensor.of(sc).measure(0, 0, 0, (0.0, 0.0), P.TargetStates(0, 0, ((0.05, 0.0),) * 3))
        bus.put(P.measurement_key("t", 1), good.encode())  # agent 0's measurement on agent 1's key
        bus.put(P.measurement_key("t", 0), b"\x93garbage")
        wrong = P.Measurement(agent_id=0, step=0, t_ns=0, position=(0.0, 0.0), model="bearing",
                              target_ids=(0,), values=((0.1,),))
        bus.put(P.measurement_key("t", 0), wrong.encode())
        bus.drain()
        dropped = dict(coord.drops.snapshot())
        assert dropped.get("unknown_agent") == 1 and sum(dropped.values()) >= 2, dropped
        assert coord.state.measurements.get(1) is None
        # a measurement of another model is taken in but refused by the tracker, counted
        assert not coord.tracker.usable(wrong)
        assert dict(coord.drops.snapshot()).get("measurement_model") == 1
    finally:
        coord.close()


def _combo(model: str, dim: int, formulation: str, objective: str, extra: str = "") -> str:
    z = ", 0.0" if dim == 3 else ""
    pos = ", ".join(f"[{x}, {y}{z}]" for x, y in ((-0.06, 0.05), (-0.05, -0.05), (0.06, 0.04), (0.05, -0.06)))
    return f"""name = "combo"
dim = {dim}
dt = 0.1
steps = 4
formulation = "{formulation}"
objective = "{objective}"
[sensing]
standoff = 0.07
tolerance = 0.04
gamma = "scale_free"
[measurement]
model = "{model}"
detection = 0.9
[estimation]
process_noise = 0.0001
initial_sigma = 0.05
[agents]
speed = 0.02
positions = [{pos}]
[[targets]]
position = [-0.05, 0.0{z}]
motion = "constant_velocity"
velocity = [-0.01, 0.0{z}]
acceleration_noise = 0.0001
[[targets]]
position = [0.05, 0.0{z}]
motion = "static"
{extra}"""


EXTRAS = {"": "", "k2": '[coverage]\nk = 2\nmethod = "sum_smallest"\n',
          "network+collision": "[network]\nq_min = 0.1\nq_max = 0.3\n[collision]\nd_min = 0.01\n"}


@pytest.mark.parametrize("extra", list(EXTRAS))
@pytest.mark.parametrize("formulation", ["sdp", "socp"])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("model", ["position", "range_bearing", "bearing"])
def test_every_sensor_model_dimension_and_formulation_runs(model, dim, formulation, extra):
    """Every combination a scenario with sensors allows (model x dimension x formulation x the
    constraints) runs min_trace_covariance: finite estimates, covariances and waypoints, and
    every guarantee held on the estimates once the filter has settled (while a fresh fix is
    still being corrected by millimetres, a promise made on the old estimate can fail on the
    new one and the planner re-acquires, as for any moved target)."""
    sc = parse_scenario(_combo(model, dim, formulation, "min_trace_covariance", EXTRAS[extra])).with_overrides(steps=12)
    r = run_sim(sc, progress=False)
    for rep in r.reports:
        assert rep.status.startswith(("optimal", "hold", "converged")), rep.status
        assert np.all(np.isfinite(np.array(rep.waypoints)))
    fixed = [k for k, t in r.truths.items() if all(e is not None for e in t.estimate_error)]
    assert fixed, "no step with every target fixed"
    for k in fixed[1:]:
        assert all(np.isfinite(v) for v in r.truths[k].trace_covariance)
        assert max(r.truths[k].estimate_error) < 0.03
    settled = [dict(rep.guarantees) for rep in r.reports[8:]]
    assert all(all(g.values()) for g in settled), settled


def test_realtime_run_on_processes_tracks_from_measurements():
    """`swarm up --mode realtime`: the same nodes on zenoh and the wall clock; the coordinator
    filters the newest measurement of each agent per tick and the world-sim reports on the
    truth (the first tick may come before any measurement: a hold, not a crash)."""
    steps = 24
    done = subprocess.run([sys.executable, "-m", "swarm.run.cli", "up", "track-evaders", "--mode", "realtime",
                           "--steps", str(steps), "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    s = json.loads(done.stdout)
    hist = s["history"]
    assert len(hist) == steps and all(h["status"].startswith(("optimal", "hold", "converged")) for h in hist)
    fixed = [h for h in hist if "estimate_error" in h and all(e is not None for e in h["estimate_error"])]
    # every target fixed from the 11th tick on at the latest, and to the end (quiet: from the
    # 2nd, 23 of 24 in 3 runs; beside two busy processes, whose nice 0 starves the agents at
    # `swarm up`'s nice 19, target 0 only from the 10th, twice: its observers' first
    # measurements came late)
    assert len(fixed) >= steps - 10 and fixed[-1] is hist[-1], [h.get("estimate_error") for h in hist]
    assert max(fixed[-1]["estimate_error"]) < 0.02
    assert sum(h["coverage_truth"] for h in fixed) >= len(fixed) - 2


def test_tracker_drops_a_measurement_older_than_the_filter():
    """Realtime: a measurement of an older state than the one the filter is at (it arrived
    late) is counted and dropped; the filter never goes back in time."""
    from coordinator.tracking import Tracker
    from swarm.inbox import DropCounter
    sc = load_scenario("track-evaders")
    drops = DropCounter()
    tr = Tracker(sc, drops)
    sensor = Sensor.of(sc)
    truth = P.TargetStates(0, 0, ((0.06, 0.0), (1.0, 1.0), (2.0, 2.0)))
    first = sensor.measure(0, 5, 500_000_000, (0.0, 0.0), truth)
    tr.update(first.t_ns, [first])
    assert tr.filter.tracked[0]
    late = sensor.measure(1, 4, 400_000_000, (0.0, 0.0), truth)
    tr.update(late.t_ns, [late])  # would go back 0.1 s
    assert dict(drops.snapshot()).get("stale_measurement") == 1
    assert tr.last_ns == 500_000_000 and tr.filter.t_s == 0.0
