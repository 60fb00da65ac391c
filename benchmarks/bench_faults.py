"""Benchmark (not a test): what a router loss and a partition cost, over three test hosts
(issue #17). Needs root and iproute2 (network namespaces, scripts/hosts.sh); runs the same
runs as tests/test_hosts.py, ``--repeat`` times each on fresh hosts and a fresh mesh:

* **router killed** (lockstep fig8-ring, 40 steps, router 2 SIGKILLed after step 10): how
  long until each of its agents has a TCP link to another router (``ss`` polled every 10 ms,
  so the resolution is one poll, ~20 ms under load), steps lost, agents left out of a step;
* **router killed, realtime** (100 steps, Δt = 0.1 s, after step 20): the same, and from
  the kill the first report planning the whole team again with every guarantee held, the
  steps planned without one of the router's agents, and the log's completeness as below;
* **partition** (realtime fig8-ring, Δt = 0.1 s, host 3's link down for ``--cut`` s after
  step 20): the coordinator's report naming host 3's agents lost (from the cut), the first
  report planning the whole team again and the first with every guarantee held as well (from
  the link's return), steps missing from the log, steps whose planned agents lack a waypoint
  in the log, and the longest a report took from the coordinator to the recorder.

Prints one line per run, then the medians, and with ``--steps`` the per-step rows of the last
partition around the fault (step, time from the cut, planned, lost, every guarantee held,
every planned agent's waypoint in the log).

    sudo python benchmarks/bench_faults.py [--repeat 3] [--cut 4] [--steps]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout's swarm, installed or not
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import netns  # noqa: E402
import test_hosts  # noqa: E402


def router_runs(repeat: int) -> list[dict]:
    out = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp, netns.Hosts.made(3, Path(tmp)) as hosts:
            hosts.mesh()
            got = test_hosts.kill_router(hosts, Path(tmp))
            seen = {r["step"] for r in got["reports"]}
            moved = list(got["moved"].values())  # None: not on another router within 5 s
            out.append({"moved_max_s": None if None in moved else max(moved),
                        "steps_lost": 40 - len(got["table"]),
                        "steps_short_of_agents": sum(r["agents"] != list(range(10)) for r in got["table"]),
                        "reports_missed_by_a_client_of_router_1": 40 - len(seen)})
        print("router killed:", json.dumps(out[-1]), flush=True)
    return out


def realtime_router_runs(repeat: int) -> list[dict]:
    out = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp, netns.Hosts.made(3, Path(tmp)) as hosts:
            hosts.mesh()
            got = test_hosts.kill_router(hosts, Path(tmp), steps=100, kill_at=20, mode="realtime")
            moved = list(got["moved"].values())
            end = got["killed"] + (max(moved) if None not in moved else 0.0)
            s = netns.fault_summary(got["table"], range(10), test_hosts.HOST_AGENTS[2], got["killed"], end)
            victims = set(test_hosts.HOST_AGENTS[2])
            out.append({"moved_max_s": None if None in moved else max(moved),
                        "held_again_after_kill_s": None if s["held_again_after_s"] is None
                        else round(s["held_again_after_s"] + end - got["killed"], 3),
                        "steps_without_them": sum(not victims <= set(r["agents"]) for r in got["table"]
                                                  if r["t"] >= got["killed"]),
                        "missing_steps": len(s["missing_steps"]),
                        "steps_short_of_waypoints": len(s["steps_short_of_waypoints"]),
                        "delivery_lag_max_s": s["delivery_lag_max_s"]})
        print("router killed (realtime):", json.dumps(out[-1]), flush=True)
    return out


def partition_runs(repeat: int, cut_s: float) -> tuple[list[dict], dict]:
    out, last = [], {}
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp, netns.Hosts.made(3, Path(tmp)) as hosts:
            hosts.mesh()
            last = test_hosts.partition(hosts, Path(tmp), cut_s)
            s = last["summary"]
            out.append({k: s[k] for k in ("lost_after_s", "planned_again_after_s", "held_again_after_s",
                                          "delivery_lag_max_s")}
                       | {"missing_steps": len(s["missing_steps"]),
                          "steps_short_of_waypoints": len(s["steps_short_of_waypoints"])})
        print(f"partition {cut_s:g} s:", json.dumps(out[-1]), flush=True)
    return out, last


def medians(rows: list[dict]) -> dict:
    return {k: round(statistics.median(r[k] for r in rows), 3) for k in rows[0]
            if all(r[k] is not None for r in rows)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--cut", type=float, default=4.0, help="partition length, s (default 4)")
    p.add_argument("--steps", action="store_true", help="print the last partition's steps around it")
    a = p.parse_args(argv)
    reason = netns.unavailable()
    if reason:
        print(f"bench_faults.py: {reason}", file=sys.stderr)
        return 2
    kills = router_runs(a.repeat)
    rt_kills = realtime_router_runs(a.repeat)
    parts, last = partition_runs(a.repeat, a.cut)
    print("median, router killed:", json.dumps(medians(kills)))
    print("median, router killed (realtime):", json.dumps(medians(rt_kills)))
    print(f"median, partition {a.cut:g} s:", json.dumps(medians(parts)))
    if a.steps and last:
        print("step  t-cut  planned  lost  held  waypoints")
        for r in last["table"]:
            t = r["t"] - last["down"]
            if -0.5 < t < last["up"] - last["down"] + 1.5:
                print(f"{r['step']:4d} {t:6.2f}  {len(r['agents']):7d}  {len(r['lost']):4d}  "
                      f"{'yes' if r['held'] else 'no':4s}  {'all' if set(r['agents']) <= set(r['waypoints']) else 'SHORT'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
