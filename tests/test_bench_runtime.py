"""The runtime benchmark's analysis (benchmarks/runtime/), on messages and logs made here:
no run, no zenoh session, no processes."""

import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

pytest.importorskip("psutil")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.runtime import logs, report  # noqa: E402
from benchmarks.runtime.common import pct  # noqa: E402
from benchmarks.runtime.run import analyse  # noqa: E402
from swarm import protocol as P  # noqa: E402

MS = 1_000_000  # ns


def listener(steps: int, n: int, skip: int, late: int) -> SimpleNamespace:
    """Reports every 100 ms (step `late` 100 ms later, step `skip` absent); each agent's
    waypoint 2 ms + i ms after the tick, its pose acknowledging it 3 ms later."""
    reports, wps, poses = [], [], []
    t0 = 1_000_000 * MS
    for k in range(steps):
        if k == skip:
            continue
        t = t0 + k * 100 * MS + (100 * MS if k >= late else 0)
        rows = tuple((0.0, float(i)) for i in range(n))
        reports.append((t + 1 * MS, P.StepReport(k, t, "optimal", solve_ms=1.0, agents=tuple(range(n)),
                                                 data_age_ms=50.0, waypoints=rows).encode()))
        for i in range(n):
            wps.append((t + (2 + i) * MS, P.Waypoint(i, k, t, rows[i]).encode()))
            poses.append((t + (5 + i) * MS, P.AgentPose(i, k + 1, t + (4 + i) * MS, rows[i], k, 0.2).encode()))
    return SimpleNamespace(reports=reports, waypoints=wps, poses=poses, alive_at={i: 1.0 for i in range(n)},
                           gone=[], first_report_mono=2.0, last_report_mono=2.0 + 0.1 * steps)


def sampler() -> SimpleNamespace:
    return SimpleNamespace(procs={}, backlog={}, machine=[], loads=[], self_cpu=[])


def test_analyse_counts_missed_and_late_steps_and_the_last_waypoint():
    res = analyse(3, 10, listener(10, 3, skip=4, late=7), sampler(), t_launch=0.5, t_connected=0.6)
    assert res["steps_reported"] == 9 and res["steps_missed"] == 1
    assert res["late_steps"] == 2  # 3 -> 5 (skip) and 6 -> 7 (late)
    assert res["tick_to_last_wp_ms_p50"] == pytest.approx(4.0)  # agent 2: 2 + 2 ms
    assert res["tick_to_wp_ms_p50"] == pytest.approx(3.0)
    assert res["agent_react_ms_p50"] == pytest.approx(3.0)
    assert res["waypoints_missing"] == 0 and res["bad_messages"] == 0
    assert res["slip_ms_max"] == pytest.approx(100.0) and res["behind_by_dt"] == 0
    assert res["all_alive_s"] == pytest.approx(0.5) and res["first_step_s"] == pytest.approx(1.5)


def test_the_launchers_steps_count_as_seen():
    res = analyse(2, 10, listener(10, 2, skip=4, late=99), sampler(), 0.0, 0.0, seen_by_launcher={4})
    assert res["steps_missed"] == 0 and res["reports_lost_to_bench"] == 1


def test_percentiles_interpolate_and_skip_none():
    assert pct([None, 1.0, 3.0], 50) == 2.0 and pct([], 99) is None


def _stamp(t: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t)) + ",000"


def test_logs_count_inside_the_window_and_find_loss_bursts(tmp_path):
    t = 1_800_000_000.0
    (tmp_path / "agent-0.log").write_text(f"{_stamp(t - 5)} WARNING holding position\n"
                                          f"{_stamp(t + 1)} WARNING holding position\n")
    lost = [f"{_stamp(t + 2)} INFO agent {i} lost" for i in range(4)] + [f"{_stamp(t + 9)} INFO agent 9 lost"]
    (tmp_path / "coordinator.log").write_text("\n".join(lost) + "\nTraceback\n")
    counts = logs.scan_logs(tmp_path, 8, (t, t + 10))
    assert counts["agent_holding"] == 1 and counts["coordinator_lost"] == 5
    assert counts["mass_loss_events"] == 1 and counts["tracebacks"] == 1


def test_write_doc_regenerates_only_its_own_section(tmp_path):
    doc = tmp_path / "runtime.md"
    doc.write_text("intro\n<!-- bench:begin -->\nold\n<!-- bench:end -->\nhand-written\n")
    report.write_doc(doc, "<!-- bench:begin costs -->\nc\n<!-- bench:end costs -->", "costs")
    report.write_doc(doc, "<!-- bench:begin -->\nnew\n<!-- bench:end -->")
    text = doc.read_text()
    assert "old" not in text and "new" in text and "hand-written" in text and text.endswith("costs -->\n")
