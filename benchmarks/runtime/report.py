"""The runtime benchmark's output: the markdown table of every size, the goals of the issue
(100 agents: no missed step, agent RSS under 60 MB, tick to last waypoint p99 <= 50 ms) and
the generated part of docs/runtime.md, between the ``bench:begin``/``bench:end`` markers of
its label (text outside them is kept)."""

from __future__ import annotations

import os
import platform
from pathlib import Path

from benchmarks.runtime.common import ROLES

BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def f(v, nd: int = 1) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def pair(r: dict, a: str, b: str, nd: int = 1) -> str:
    return f"{f(r.get(a), nd)} / {f(r.get(b), nd)}"


ROWS = [
    ("outcome", lambda r: r.get("outcome", "–"), ""),
    ("steps reported / expected", lambda r: f"{r.get('steps_reported', 0)} / {r['steps_expected']}", ""),
    ("steps the launcher's follower saw", lambda r: f(r.get("steps_launcher_saw")), ""),
    ("**missed steps** (no report, neither here nor in the launcher)", lambda r: f(r.get("steps_missed")), "0 (100 agents)"),
    ("reports the launcher got and this benchmark did not (dropped on the way)", lambda r: f(r.get("reports_lost_to_bench")), ""),
    ("late steps (tick interval > 1.5·Δt)", lambda r: f(r.get("late_steps")), ""),
    ("tick interval p99 / max, ms", lambda r: pair(r, "interval_ms_p99", "interval_ms_max"), ""),
    ("schedule slip p99 / max, ms (tick k − (tick 0 + k·Δt))", lambda r: pair(r, "slip_ms_p99", "slip_ms_max"), ""),
    ("agents planned per step min / max", lambda r: f"{r.get('planned_min', '–')} / {r.get('planned_max', '–')}", ""),
    ("solve_ms p50 / p99 (report)", lambda r: pair(r, "solve_ms_p50", "solve_ms_p99"), ""),
    ("data_age_ms p50 / p99 (report: oldest pose at the tick)", lambda r: pair(r, "data_age_ms_p50", "data_age_ms_p99"), ""),
    ("tick → waypoint delivered p50 / p99, ms (all agents)", lambda r: pair(r, "tick_to_wp_ms_p50", "tick_to_wp_ms_p99"), ""),
    ("**tick → last waypoint of the step** p50 / p99, ms", lambda r: pair(r, "tick_to_last_wp_ms_p50", "tick_to_last_wp_ms_p99"), "p99 ≤ 50"),
    ("  of which after the solve (last − solve_ms) p50 / p99, ms", lambda r: pair(r, "last_wp_minus_solve_ms_p50", "last_wp_minus_solve_ms_p99"), ""),
    ("data_age + tick → last waypoint p50 / p99, ms", lambda r: pair(r, "age_plus_last_ms_p50", "age_plus_last_ms_p99"), ""),
    ("pose → waypoint per agent p50 / p99, ms", lambda r: pair(r, "pose_to_wp_ms_p50", "pose_to_wp_ms_p99"), ""),
    ("pose transit (agent put → bench) p50 / p99, ms", lambda r: pair(r, "pose_transit_ms_p50", "pose_transit_ms_p99"), ""),
    ("agent reaction (waypoint → its pose) p50 / p99, ms", lambda r: pair(r, "agent_react_ms_p50", "agent_react_ms_p99"), ""),
    ("waypoints this benchmark did not receive", lambda r: f(r.get("waypoints_missing")), ""),
    ("TCP backlog toward the coordinator p50 / max, kB (router send queue + its receive queue)",
     lambda r: pair(r, "backlog_kb_coordinator_p50", "backlog_kb_coordinator_max", 0), ""),
    ("TCP backlog toward the world-sim / this benchmark, max kB",
     lambda r: f"{f(r.get('backlog_kb_worldsim_max'), 0)} / {f(r.get('backlog_kb_benchmark_max'), 0)}", ""),
    ("**agent RSS median / max, MB** (VmRSS)", lambda r: pair(r, "agent_rss_mb_median", "agent_rss_mb_max"), "max < 60 (100 agents)"),
    ("agent RssAnon median, MB (private part)", lambda r: f(r.get("agent_anon_mb_median")), ""),
    ("RSS router / worldsim / coordinator, MB", lambda r: f"{f(r.get('router_rss_mb'), 0)} / {f(r.get('worldsim_rss_mb'), 0)} / {f(r.get('coordinator_rss_mb'), 0)}", ""),
    ("CPU % router", lambda r: f(r.get("cpu_pct", {}).get("router")), ""),
    ("CPU % worldsim", lambda r: f(r.get("cpu_pct", {}).get("worldsim")), ""),
    ("CPU % coordinator", lambda r: f(r.get("cpu_pct", {}).get("coordinator")), ""),
    ("coordinator CPU per step, ms (CPU % × window / steps)", lambda r: f(r.get("coordinator_cpu_ms_per_step")), ""),
    ("CPU % agents total / per agent", lambda r: f"{f(r.get('cpu_pct', {}).get('agent'))} / {f(r.get('cpu_pct_per_agent'), 2)}", ""),
    ("CPU % launcher / this benchmark", lambda r: f"{f(r.get('cpu_pct', {}).get('launcher'))} / {f(r.get('bench_cpu_pct'))}", ""),
    ("machine busy % (of 200) / not ours", lambda r: f"{f(r.get('machine_busy_pct'))} / {f(r.get('other_cpu_pct'))}", ""),
    ("load average (1 min) mean / max during the run", lambda r: pair(r, "load1_mean", "load1_max", 2), ""),
    ("startup: all agent processes up / all alive / first step, s after launch",
     lambda r: f"{f(r.get('all_spawned_s'))} / {f(r.get('all_alive_s'))} / {f(r.get('first_step_s'))}", ""),
    ("coordinator saw every agent lost at once (events)", lambda r: f(r.get("logs", {}).get("mass_loss_events")), ""),
    ("agent 'no waypoint for 2 s: holding' events", lambda r: f(r.get("logs", {}).get("agent_holding")), ""),
    ("processes found (router, worldsim, coordinator, agents)", lambda r: ", ".join(str(r.get("process_counts", {}).get(k, 0)) for k in ROLES), ""),
    ("poses received per agent per s", lambda r: f(r.get("poses_per_agent_s")), ""),
]


def table(results: list[dict]) -> str:
    head = "| metric | " + " | ".join(f"{r['agents']} agents" for r in results) + " | goal |"
    sep = "|---|" + "---:|" * len(results) + "---|"
    lines = [head, sep]
    for name, fn, goal in ROWS:
        lines.append(f"| {name} | " + " | ".join(fn(r) for r in results) + f" | {goal} |")
    return "\n".join(lines)


def goals(results: list[dict]) -> list[str]:
    out = []
    for r in results:
        if r["agents"] != 100:
            continue
        missed_ok = r.get("steps_missed") == 0
        rss_ok = r.get("agent_rss_mb_max") is not None and r["agent_rss_mb_max"] < 60
        lat = r.get("tick_to_last_wp_ms_p99")
        lat_ok = lat is not None and lat <= 50
        late = r.get("late_steps") or 0
        verdict = "NOT met" if not missed_ok else ("met" if not late else "met to the letter only")
        detail = f"{r.get('steps_missed')} missed, {late} late"
        if missed_ok and late:
            detail += (f": every step ran, but {late} of {r['steps_expected']} came more than 1.5·Δt after "
                       f"the previous one, and the run fell up to {f(r.get('slip_ms_max', 0) / 1e3)} s behind schedule")
        out.append(f"- 100 agents, no missed step over {r['steps_expected']} steps: {verdict} ({detail})")
        out.append(f"- 100 agents, agent RSS under 60 MB: {'met' if rss_ok else 'NOT met'} "
                   f"(max {f(r.get('agent_rss_mb_max'))} MB)")
        out.append(f"- 100 agents, tick to last waypoint delivered p99 ≤ 50 ms: "
                   f"{'met' if lat_ok else 'NOT met'} ({f(lat)} ms)")
    return out


def markers(label: str) -> tuple[str, str]:
    return (BEGIN, END) if not label else (f"<!-- bench:begin {label} -->", f"<!-- bench:end {label} -->")


def _loads(xs) -> str:
    return "/".join(f"{x:.2f}" for x in xs)


def _variants(results: list[dict]) -> list[str]:
    """The lines naming a renice experiment or a scenario solver, if any size had one."""
    nice = sorted({r.get("nice_agents", 0) for r in results})
    exp = ([f"**Experiment**: every agent thread reniced to {', '.join(map(str, nice))} by the benchmark "
            "(not what `swarm up` does).", ""]
           if nice != [0] else [])
    solvers = sorted({r.get("solver", "(scenario default)") for r in results})
    exp += ([f"**Scenario solver**: `[solver] name = \"{', '.join(solvers)}\"` written into the scenario.", ""]
            if solvers != ["(scenario default)"] else [])
    return exp


def _machine(results: list[dict], load0, load1) -> list[str]:
    lines = [f"Machine load (os.getloadavg, 1/5/15 min): before the benchmark {_loads(load0)}, "
             f"after {_loads(load1)}; per size:", ""]
    for r in results:
        lines.append(f"- {r['agents']} agents: before {_loads(r.get('load_before', []))}, "
                     f"after {_loads(r.get('load_after', []))}, during the run 1-min mean "
                     f"{f(r.get('load1_mean'), 2)}, max {f(r.get('load1_max'), 2)}")
    return lines


def _details(results: list[dict]) -> list[str]:
    notes = []
    for r in results:
        notes.append(f"- {r['agents']} agents: run `{r.get('run')}`, {r.get('outcome')}, wall {f(r.get('wall_s'))} s, "
                     f"statuses {r.get('statuses')}, lost agents {r.get('lost_agents')}, "
                     f"leftover processes after the launcher {r.get('leftover_processes')}, "
                     f"process-log counts {r.get('logs', {})}")
        if r.get("launcher_tail"):
            notes.append(f"  launcher output tail: `{r['launcher_tail'].strip()[-300:]}`")
    return notes


def generated(results: list[dict], argv: list[str], started: str, load0, load1, label: str = "") -> str:
    """The doc section of one invocation: command, machine, table, goals, run details."""
    cmd = "python benchmarks/bench_runtime.py " + " ".join(argv)
    begin, end = markers(label)
    lines = [begin, "", *_variants(results), f"Generated by `{cmd.strip()}` on {started} "
             f"({platform.node() or 'host'}, {os.cpu_count()} CPUs, Python {platform.python_version()}).", "",
             "Each size ran (from a temporary directory holding the scenario file):", ""]
    lines += [f"    {r.get('command', '')}" for r in results]
    lines += ["", *_machine(results, load0, load1)]
    lines += ["", table(results), "", "Goals:", "", *(goals(results) or ["- (no 100-agent run in this invocation)"]), ""]
    lines += ["Run details:", "", *_details(results), "", end]
    return "\n".join(lines)


DOC_HEAD = """# The distributed runtime in realtime: 10, 50, 100 agent processes

What `swarm up --mode realtime` does on this 2-core machine at Δt = 0.1 s, measured from
outside the run by `benchmarks/bench_runtime.py` (a benchmark, not a test). The table between
the markers is regenerated by each run of the benchmark; the discussion after it is written
by hand against those numbers.

"""


def write_doc(path: Path, body: str, label: str = "") -> None:
    begin, end = markers(label)
    if path.exists():
        text = path.read_text()
        if begin in text and end in text:
            pre, rest = text.split(begin, 1)
            post = rest.split(end, 1)[1]
            path.write_text(pre + body + post)
        else:
            path.write_text(text.rstrip("\n") + "\n\n" + body + "\n")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(DOC_HEAD + body + "\n")
