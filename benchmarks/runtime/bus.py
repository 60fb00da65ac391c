"""The benchmark's own zenoh client on the run's bus, and what it heard.

The callbacks only append (arrival wall-clock ns, payload); decoding happens after the run.
Measured from the messages: missed and late steps, schedule slip, solve_ms and data_age_ms
(the reports), tick-to-waypoint delivery and tick to the last waypoint of a step, pose
transit, pose-to-waypoint and the agents' reaction; the startup times.
"""

from __future__ import annotations

import bisect
import time

from benchmarks.runtime.common import DT, pct
from swarm import membership
from swarm import protocol as P


class Listener:
    """Our own zenoh client: raw (arrival ns, payload) of reports, waypoints and poses."""

    def __init__(self, session, run: str) -> None:
        self.reports: list[tuple[int, bytes]] = []
        self.waypoints: list[tuple[int, bytes]] = []
        self.poses: list[tuple[int, bytes]] = []
        self.alive_at: dict[int, float] = {}
        self.gone: list[tuple[float, object]] = []
        self.first_report_mono: float | None = None
        self.last_report_mono: float | None = None
        self.subs = [
            session.declare_subscriber(P.report_key(run), self._on_report),
            session.declare_subscriber(P.all_agents_key(run, "waypoint"),
                                       lambda s: self.waypoints.append((time.time_ns(), s.payload.to_bytes()))),
            session.declare_subscriber(P.all_poses_key(run),
                                       lambda s: self.poses.append((time.time_ns(), s.payload.to_bytes()))),
        ]
        self.watcher = membership.AliveWatcher(session, run, "agent", on_alive=self._on_alive,
                                               on_gone=lambda m: self.gone.append((time.monotonic(), m)))

    def _on_report(self, sample) -> None:
        now = time.monotonic()
        self.reports.append((time.time_ns(), sample.payload.to_bytes()))
        if self.first_report_mono is None:
            self.first_report_mono = now
        self.last_report_mono = now

    def _on_alive(self, member) -> None:
        if isinstance(member, int):
            self.alive_at.setdefault(member, time.monotonic())

    def close(self) -> None:
        self.watcher.close()
        for s in self.subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing already
                pass


def _decoded(raw, cls, bad: list[int]):
    """(arrival, message) for each raw (arrival, payload) that decodes as cls; bad[0] counts
    the others."""
    for arr, data in raw:
        try:
            yield arr, P.decode(data, cls)
        except P.ProtocolError:
            bad[0] += 1


Reports = dict[int, tuple[int, P.StepReport]]  # step -> (arrival ns, report)


def steps(res: dict, lis: Listener, n_steps: int, launcher_steps: set[int] | None, bad: list[int]) -> Reports:
    """The reports' part: which steps ran, their timing; returns the first report of each step."""
    reports: Reports = {}
    for arr, r in _decoded(lis.reports, P.StepReport, bad):
        reports.setdefault(r.step, (arr, r))
    ks = sorted(k for k in reports if k < n_steps)
    if ks:
        res["tick_window_wall"] = (reports[ks[0]][1].t_ns / 1e9, reports[ks[-1]][1].t_ns / 1e9)
    res["steps_reported"] = len(ks)
    # missed: a step neither we nor the launcher's follower heard a report of (zenoh's default
    # congestion control drops samples toward a slow subscriber, so one listener may miss some)
    seen = set(ks) | {k for k in (launcher_steps or ()) if 0 <= k < n_steps}
    res["steps_missed"] = n_steps - len(seen)
    res["steps_launcher_saw"] = None if launcher_steps is None else len({k for k in launcher_steps if 0 <= k < n_steps})
    res["reports_lost_to_bench"] = len(seen) - len(ks)
    ticks = [reports[k][1].t_ns for k in ks]
    intervals = [(ticks[i] - ticks[i - 1]) / 1e6 for i in range(1, len(ticks))]
    res["late_steps"] = sum(1 for iv in intervals if iv > 1.5 * DT * 1e3)
    res["interval_ms_max"] = max(intervals) if intervals else None
    res["interval_ms_p99"] = pct(intervals, 99)
    if ticks:
        slip = [(reports[k][1].t_ns - ticks[0] - (k - ks[0]) * DT * 1e9) / 1e6 for k in ks]
        res["slip_ms_p99"], res["slip_ms_max"] = pct(slip, 99), max(slip)
        res["behind_by_dt"] = sum(1 for s in slip if s > DT * 1e3)
    kept = {k: reports[k] for k in ks}
    _report_fields(res, kept)
    return kept


def _report_fields(res: dict, reports: Reports) -> None:
    rs = [r for _, r in reports.values()]
    solve, age = [r.solve_ms for r in rs], [r.data_age_ms for r in rs]
    res["solve_ms_p50"], res["solve_ms_p99"], res["solve_ms_max"] = pct(solve, 50), pct(solve, 99), max(solve, default=None)
    res["data_age_ms_p50"], res["data_age_ms_p99"] = pct(age, 50), pct(age, 99)
    res["tick_to_report_ms_p50"] = pct([(a - r.t_ns) / 1e6 for a, r in reports.values()], 50)
    planned = [len(r.agents) for r in rs]
    res["planned_min"], res["planned_max"] = min(planned, default=0), max(planned, default=0)
    res["steps_with_all_agents"] = sum(1 for p in planned if p == res["agents"])
    res["lost_agents"] = sorted({a for r in rs for a in r.lost})
    statuses: dict[str, int] = {}
    for r in rs:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    res["statuses"] = statuses


Waypoints = list[tuple[int, int, int, int]]  # (agent, step, t_ns, arrival ns)


def waypoints(res: dict, lis: Listener, reports: Reports, bad: list[int]) -> Waypoints:
    """The waypoints' part: delivery after the tick, to every agent and to the last one."""
    per_step: dict[int, list[int]] = {}
    wps: Waypoints = []
    for arr, w in _decoded(lis.waypoints, P.Waypoint, bad):
        wps.append((w.agent_id, w.step, w.t_ns, arr))
        per_step.setdefault(w.step, []).append(arr - w.t_ns)
    deliver = [(a - t) / 1e6 for _, _, t, a in wps]
    res["tick_to_wp_ms_p50"], res["tick_to_wp_ms_p99"] = pct(deliver, 50), pct(deliver, 99)
    last = {k: max(v) / 1e6 for k, v in per_step.items() if k in reports}
    res["tick_to_last_wp_ms_p50"], res["tick_to_last_wp_ms_p99"] = pct(last.values(), 50), pct(last.values(), 99)
    res["tick_to_last_wp_ms_max"] = max(last.values(), default=None)
    got = {(i, k) for i, k, _, _ in wps if k in reports}
    res["waypoints_missing"] = sum(len(r.agents) for _, r in reports.values()) - len(got)
    summed = [last[k] + r.data_age_ms for k, (_, r) in reports.items() if k in last and r.data_age_ms is not None]
    res["age_plus_last_ms_p50"], res["age_plus_last_ms_p99"] = pct(summed, 50), pct(summed, 99)
    post_solve = [last[k] - r.solve_ms for k, (_, r) in reports.items() if k in last]
    res["last_wp_minus_solve_ms_p50"], res["last_wp_minus_solve_ms_p99"] = pct(post_solve, 50), pct(post_solve, 99)
    return wps


def poses(res: dict, lis: Listener, wps: Waypoints, bad: list[int]) -> None:
    """The poses' part: transit, pose to waypoint and the agents' reaction to a waypoint."""
    pose_t: dict[int, list[int]] = {}
    first_ack: dict[tuple[int, int], int] = {}
    transit = []
    for arr, p in _decoded(lis.poses, P.AgentPose, bad):
        pose_t.setdefault(p.agent_id, []).append(p.t_ns)
        transit.append((arr - p.t_ns) / 1e6)
        first_ack.setdefault((p.agent_id, p.waypoint_step), arr)
    res["bad_messages"] = bad[0]  # reports, waypoints and poses that did not decode
    for v in pose_t.values():
        v.sort()
    res["pose_transit_ms_p50"], res["pose_transit_ms_p99"] = pct(transit, 50), pct(transit, 99)
    p2w, react = [], []
    for i, k, t, a in wps:
        ts = pose_t.get(i)
        j = bisect.bisect_right(ts, t) - 1 if ts else -1
        if j >= 0:
            p2w.append((a - ts[j]) / 1e6)
        ack = first_ack.get((i, k))
        if ack is not None:
            react.append((ack - a) / 1e6)
    res["pose_to_wp_ms_p50"], res["pose_to_wp_ms_p99"] = pct(p2w, 50), pct(p2w, 99)
    res["agent_react_ms_p50"], res["agent_react_ms_p99"] = pct(react, 50), pct(react, 99)


def startup(res: dict, lis: Listener, n: int, t_launch: float) -> None:
    if lis.alive_at:
        res["agents_alive_max"] = len(lis.alive_at)
        if len(lis.alive_at) >= n:
            res["all_alive_s"] = max(lis.alive_at.values()) - t_launch
    if lis.first_report_mono is not None:
        res["first_step_s"] = lis.first_report_mono - t_launch
    res["agents_gone_during_run"] = len(lis.gone)


def pose_rate(res: dict, lis: Listener, n: int) -> None:
    """Poses received per agent per second, between the first and the last report."""
    if len(lis.reports) >= 2:
        w0, w1 = min(a for a, _ in lis.reports), max(a for a, _ in lis.reports)
        inwin = sum(1 for a, _ in lis.poses if w0 <= a <= w1)
        res["poses_per_agent_s"] = inwin / max(n, 1) / max((w1 - w0) / 1e9, 1e-9)
