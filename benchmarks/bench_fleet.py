"""Benchmark (not a test): a fleet of N agent processes in one `swarm up` run on this machine,
and what one agent process costs in memory (issue #17).

It writes the runtime benchmark's scenario cut to N agents (benchmarks/runtime/run.py
SCENARIO: SOCP, 3 random-walk targets, agents from ``random = {count = N, ...}``, Δt = 0.1 s),
computes the reference in one process (``swarm sim``'s run_sim and summary), then runs

    swarm up SCENARIO --mode MODE --steps S --run RUN --port PORT --process-logs DIR --json

as a child process and watches it from outside:

* a zenoh client of its own (127.0.0.1) on the step reports (arrival times) and the agents'
  liveliness tokens (join times); nothing per agent, so it adds no per-agent traffic;
* every second, /proc of the launcher's children: each process's role (its command line),
  VmRSS, VmHWM (peak) and RssAnon (the private part); the load average.

Reported: the outcome, steps reported / expected, the wall time between consecutive step
reports (lockstep: a step's whole round, poses in to waypoints out and back; median, p90, p99,
max), the startup (all agent processes spawned, all alive, first step), the agents' memory
(VmRSS and VmHWM median / max, RssAnon median) and the other roles', the load, and in lockstep
whether the run equals ``swarm sim`` (every number of the two ``--json`` summaries within
1e-9, timing fields aside). The section between ``<!-- bench:begin fleet-LABEL -->`` markers
of docs/runtime.md is regenerated.

    python benchmarks/bench_fleet.py --agents 400 --steps 100 --mode lockstep
    python benchmarks/bench_fleet.py --agents 10 --steps 300 --mode realtime --label rss

Bounded: the launcher is stopped after ``--timeout`` seconds (SIGINT, then SIGTERM, SIGKILL
by its PID; then any child PID left); nothing is killed by name. Linux only (/proc).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.runtime.common import DT, end_launcher, free_port, pct, swarm_command  # noqa: E402
from benchmarks.runtime.report import write_doc  # noqa: E402
from benchmarks.runtime.run import SCENARIO  # noqa: E402
from swarm import membership, transport  # noqa: E402
from swarm import protocol as P  # noqa: E402

ATOL = 1e-9  # lockstep equals sim: every number within this
ROLES = ("router", "worldsim", "coordinator", "agent")


def say(msg: str) -> None:
    print(f"[bench_fleet {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- /proc
def _status(pid: int) -> dict[str, int]:
    """VmRSS, VmHWM, RssAnon (kB) of a process; {} if it is gone."""
    out = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key in ("VmRSS", "VmHWM", "RssAnon", "PPid"):
                    out[key] = int(rest.split()[0])
    except (OSError, ValueError, IndexError):
        return {}
    return out


def _role(pid: int) -> str | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    words = [a.decode(errors="replace") for a in argv]
    if "swarm.run.cli" in words:
        i = words.index("swarm.run.cli")
        if i + 1 < len(words) and words[i + 1] in ROLES:
            return words[i + 1]
    return None


class Sampler(threading.Thread):
    """Every ``period`` s: the launcher's children by role, with their memory (the peak seen
    of each process, and its last VmHWM), and the load average."""

    def __init__(self, launcher_pid: int, period: float = 1.0) -> None:
        super().__init__(daemon=True)
        self.launcher_pid, self.period = launcher_pid, period
        self.roles: dict[int, str] = {}
        self.first_seen: dict[int, float] = {}
        self.mem: dict[int, dict[str, int]] = {}  # pid -> max of each field seen
        self.loads: list[float] = []
        self.stop_ev = threading.Event()

    def children(self) -> list[int]:
        pids = []
        for name in os.listdir("/proc"):
            if name.isdigit() and _status(int(name)).get("PPid") == self.launcher_pid:
                pids.append(int(name))
        return pids

    def sample(self) -> None:
        now = time.monotonic()
        for pid in self.children():
            if pid not in self.roles:
                role = _role(pid)
                if role is None:
                    continue  # forked, not exec'd yet
                self.roles[pid], self.first_seen[pid] = role, now
            st = _status(pid)
            if st:
                seen = self.mem.setdefault(pid, {})
                for key in ("VmRSS", "VmHWM", "RssAnon"):
                    seen[key] = max(seen.get(key, 0), st.get(key, 0))
        self.loads.append(os.getloadavg()[0])

    def run(self) -> None:
        while not self.stop_ev.wait(self.period):
            self.sample()

    def of(self, role: str) -> list[int]:
        return [p for p, r in self.roles.items() if r == role]


class Listener:
    """The benchmark's zenoh client: arrival of each step's first report, agents' join times."""

    def __init__(self, session, run: str) -> None:
        self.reports: dict[int, tuple[float, bytes]] = {}
        self.alive_at: dict[int, float] = {}
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(P.report_key(run), self._on_report)
        self.watcher = membership.AliveWatcher(session, run, "agent", on_alive=self._on_alive)

    def _on_report(self, sample) -> None:
        now, data = time.monotonic(), sample.payload.to_bytes()
        try:
            step = P.decode(data, P.StepReport).step
        except P.ProtocolError:
            return
        with self.lock:
            self.reports.setdefault(step, (now, data))

    def _on_alive(self, member) -> None:
        if isinstance(member, int):
            self.alive_at.setdefault(member, time.monotonic())

    def close(self) -> None:
        self.watcher.close()
        try:
            self.sub.undeclare()
        except Exception:  # noqa: BLE001 - the session may be closing already
            pass


# --------------------------------------------------------------------------- the run
def reference(sc_path: Path, steps: int) -> dict:
    """``swarm sim``'s summary of the scenario (the same function its --json prints)."""
    from swarm.run.sim import run_sim
    from swarm.run.summary import summarize
    from swarm.scenario import load_scenario

    sc = load_scenario(sc_path).with_overrides(steps=steps)
    res = run_sim(sc, progress=False)
    return json.loads(json.dumps(summarize(sc, res.reports, res.agent_positions, res.target_positions,
                                           truths=res.truths)))


def largest_difference(a, b, path: str = "") -> tuple[float, str]:
    """(the largest |a - b| over the numbers of two JSON values, where); inf at the first
    place they differ otherwise (type, length, key, string)."""
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str):
        return (0.0, "") if a == b else (math.inf, path)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return abs(float(a) - float(b)), path
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return math.inf, f"{path} keys {sorted(set(a) ^ set(b))[:4]}"
        items = [largest_difference(a[k], b[k], f"{path}.{k}") for k in a]
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return math.inf, f"{path} lengths {len(a)} != {len(b)}"
        items = [largest_difference(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b))]
    else:
        return math.inf, f"{path} types {type(a).__name__} != {type(b).__name__}"
    return max(items, default=(0.0, ""), key=lambda t: t[0])


def stop_launcher(proc: subprocess.Popen, sampler: Sampler) -> int:
    """SIGINT the launcher (its clean stop), then SIGTERM / SIGKILL; then any child left.
    Returns how many children had to be killed after the launcher was gone."""
    end_launcher(proc, (30.0, 10.0, 5.0), say)
    time.sleep(1.0)
    left = [p for p in sampler.roles if _status(p)]
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return len(left)


def run_fleet(ns: argparse.Namespace, workdir: Path) -> dict:
    steps = ns.steps
    run = f"fleet-{ns.agents}-{uuid.uuid4().hex[:6]}"
    sc_path = workdir / f"bench-fleet-{ns.agents}.toml"
    sc_path.write_text(SCENARIO.format(n=ns.agents, dt=DT, steps=steps).replace("bench-runtime-", "bench-fleet-"))
    ref = None
    if ns.mode == "lockstep" and not ns.no_compare:
        say(f"reference: swarm sim of {ns.agents} agents, {steps} steps (in this process)")
        t0 = time.monotonic()
        ref = reference(sc_path, steps)
        say(f"reference done in {time.monotonic() - t0:.1f}s")
    port = free_port()
    cmd = [*swarm_command(), "up", str(sc_path), "--mode", ns.mode, "--steps", str(steps), "--run", run,
           "--port", str(port), "--process-logs", str(workdir / "logs"), "--json"]
    shown = " ".join(["swarm", *cmd[len(swarm_command()):]]).replace(str(sc_path), sc_path.name) \
        .replace(str(workdir / "logs"), "logs")
    say(shown)
    load_before = os.getloadavg()
    t_launch = time.monotonic()
    out_path, err_path = workdir / "up.out", workdir / "up.err"
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err, cwd=str(workdir))
    sampler = Sampler(proc.pid)
    sampler.start()
    session = lis = None
    outcome = "completed"
    try:
        session = transport.connect(transport.TransportOptions(connect=(f"tcp/127.0.0.1:{port}",),
                                                               open_timeout_s=60.0))
        lis = Listener(session, run)
        deadline, last_say = t_launch + ns.timeout, 0.0
        while proc.poll() is None:
            now = time.monotonic()
            if now > deadline:
                outcome = f"timeout after {ns.timeout:.0f}s"
                break
            if now - last_say >= 10.0:
                last_say = now
                say(f"  t={now - t_launch:6.1f}s agents spawned {len(sampler.of('agent'))}/{ns.agents}, "
                    f"alive {len(lis.alive_at)}, steps {len(lis.reports)}/{steps}, load {os.getloadavg()[0]:.1f}")
            time.sleep(0.2)
        if outcome == "completed" and proc.returncode != 0:
            outcome = f"launcher exit {proc.returncode}"
    finally:
        killed = stop_launcher(proc, sampler)
        sampler.stop_ev.set()
        sampler.join(5.0)
        if lis is not None:
            lis.close()
        if session is not None:
            transport._close(session)
    t_end = time.monotonic()
    res = measure(ns, steps, lis, sampler, t_launch)
    res.update(command=shown, run=run, outcome=outcome, wall_s=t_end - t_launch, killed_after=killed,
               load_before=list(load_before), load_after=list(os.getloadavg()),
               launcher_tail=err_path.read_text(errors="replace")[-800:] if outcome != "completed" else "")
    if ref is not None:
        res.update(compare(ref, out_path))
    return res


def compare(ref: dict, out_path: Path) -> dict:
    from swarm.run.summary import strip_timing

    try:
        got = json.loads(out_path.read_text().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError):
        return {"equals_sim": False, "sim_difference": "no summary from swarm up"}
    diff, where = largest_difference(strip_timing(got), strip_timing(ref))
    return {"equals_sim": diff <= ATOL, "sim_difference": f"{diff:.3g}" + (f" at {where}" if diff > ATOL else "")}


def measure(ns: argparse.Namespace, steps: int, lis: Listener | None, smp: Sampler, t_launch: float) -> dict:
    res: dict = {"agents": ns.agents, "mode": ns.mode, "steps_expected": steps}
    reports = dict(lis.reports) if lis else {}
    ks = sorted(k for k in reports if k < steps)
    res["steps_reported"] = len(ks)
    res["missing_steps"] = [k for k in range(steps) if k not in reports][:10]
    gaps = [(reports[b][0] - reports[a][0]) * 1e3 for a, b in zip(ks, ks[1:]) if b == a + 1]
    res["step_ms"] = {q: pct(gaps, v) for q, v in (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))}
    if ks:
        rep = [P.decode(reports[k][1], P.StepReport) for k in ks]
        res["agents_planned"] = (min(len(r.agents) for r in rep), max(len(r.agents) for r in rep))
        res["solve_ms"] = {"p50": pct([r.solve_ms for r in rep], 50), "p99": pct([r.solve_ms for r in rep], 99)}
        res["first_step_s"] = reports[ks[0]][0] - t_launch
        res["steps_s"] = reports[ks[-1]][0] - reports[ks[0]][0]
    agents = smp.of("agent")
    res["agent_processes"] = len(agents)
    if agents:
        res["all_spawned_s"] = max(smp.first_seen[p] for p in agents) - t_launch
    if lis and lis.alive_at:
        res["alive"] = len(lis.alive_at)
        res["all_alive_s"] = max(lis.alive_at.values()) - t_launch if len(lis.alive_at) >= ns.agents else None
    mem = [smp.mem[p] for p in agents if p in smp.mem]

    def mb(values: list[int], q: float) -> float | None:
        return None if not values else pct(values, q) / 1024.0

    res["agent_rss_mb"] = {"p50": mb([m["VmRSS"] for m in mem], 50), "max": mb([m["VmRSS"] for m in mem], 100)}
    res["agent_hwm_mb"] = {"p50": mb([m["VmHWM"] for m in mem], 50), "max": mb([m["VmHWM"] for m in mem], 100)}
    res["agent_anon_mb"] = mb([m["RssAnon"] for m in mem], 50)
    res["agents_total_rss_gb"] = sum(m["VmRSS"] for m in mem) / 1024.0 ** 2
    res["roles_rss_mb"] = {r: mb([smp.mem[p]["VmHWM"] for p in smp.of(r) if p in smp.mem], 100)
                           for r in ("router", "worldsim", "coordinator")}
    res["load1"] = {"mean": statistics.fmean(smp.loads) if smp.loads else None,
                    "max": max(smp.loads, default=None)}
    return res


# --------------------------------------------------------------------------- report
def _f(v, nd: int = 1) -> str:
    return "–" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def markdown(r: dict, argv: list[str], started: str) -> str:
    cmd = "python benchmarks/bench_fleet.py " + " ".join(argv)
    s, rss, hwm = r.get("step_ms", {}), r.get("agent_rss_mb", {}), r.get("agent_hwm_mb", {})
    rows = [
        ("outcome", r.get("outcome")),
        ("steps reported / expected", f"{r.get('steps_reported')} / {r.get('steps_expected')}"),
        ("missing steps (first 10)", r.get("missing_steps") or "none"),
        ("equals `swarm sim` (every number within 1e-9)",
         "not compared" if "equals_sim" not in r else
         f"{'yes' if r['equals_sim'] else 'NO'} (largest difference {r.get('sim_difference')})"),
        ("agent processes seen / alive on the bus", f"{r.get('agent_processes')} / {r.get('alive')}"),
        ("agents planned per step min / max", "/".join(map(str, r.get("agents_planned", ("–", "–"))))),
        ("startup: all agent processes spawned / all alive / first step, s after launch",
         f"{_f(r.get('all_spawned_s'))} / {_f(r.get('all_alive_s'))} / {_f(r.get('first_step_s'))}"),
        ("step to step (report arrivals) p50 / p90 / p99 / max, ms",
         " / ".join(_f(s.get(q)) for q in ("p50", "p90", "p99", "max"))),
        ("solve_ms p50 / p99", f"{_f(r.get('solve_ms', {}).get('p50'))} / {_f(r.get('solve_ms', {}).get('p99'))}"),
        ("first to last step, s", _f(r.get("steps_s"))),
        ("**agent VmRSS** median / max, MB (peak sampled each second)", f"{_f(rss.get('p50'))} / {_f(rss.get('max'))}"),
        ("agent VmHWM median / max, MB", f"{_f(hwm.get('p50'))} / {_f(hwm.get('max'))}"),
        ("agent RssAnon median, MB (private)", _f(r.get("agent_anon_mb"))),
        ("all agents' VmRSS summed, GB (shared pages counted in each)", _f(r.get("agents_total_rss_gb"), 2)),
        ("VmHWM router / worldsim / coordinator, MB",
         " / ".join(_f(r.get("roles_rss_mb", {}).get(k), 0) for k in ("router", "worldsim", "coordinator"))),
        ("load average (1 min) before / mean during / max during / after",
         f"{_f(r['load_before'][0], 2)} / {_f(r['load1']['mean'], 2)} / {_f(r['load1']['max'], 2)} / "
         f"{_f(r['load_after'][0], 2)}"),
        ("wall, s (launch to launcher gone)", _f(r.get("wall_s"))),
    ]
    label = ns_label(r)
    lines = [f"<!-- bench:begin {label} -->", "",
             f"Generated by `{cmd.strip()}` on {started} ({platform.node() or 'host'}, {os.cpu_count()} CPUs, "
             f"Python {platform.python_version()}): {r['agents']} agent processes, {r['mode']}. The run:", "",
             f"    {r.get('command')}", "", "| metric | value |", "|---|---:|"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    if r.get("launcher_tail"):
        lines += ["", f"Launcher's stderr (tail): `{' '.join(r['launcher_tail'].split())[-400:]}`"]
    lines += ["", f"<!-- bench:end {label} -->"]
    return "\n".join(lines)


def ns_label(r: dict) -> str:
    return r.get("label") or f"fleet-{r['mode']}-{r['agents']}"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=400)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--mode", choices=P.RUN_MODES, default="lockstep")
    ap.add_argument("--timeout", type=float, default=900.0, help="hard stop of the run, s (default 900)")
    ap.add_argument("--no-compare", action="store_true", help="lockstep: skip the swarm sim reference")
    ap.add_argument("--label", help="the doc section's label (default fleet-MODE-N)")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "runtime.md"))
    ap.add_argument("--no-doc", action="store_true", help="print only, do not write the doc")
    ap.add_argument("--json", action="store_true", help="print the measurements as one JSON object")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (scenario, process logs)")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ns = parser().parse_args(argv)
    started = time.strftime("%Y-%m-%d %H:%M %Z")
    workdir = Path(tempfile.mkdtemp(prefix="bench_fleet-"))
    try:
        res = run_fleet(ns, workdir)
    finally:
        if ns.keep:
            say(f"kept {workdir}")
        else:
            import shutil

            shutil.rmtree(workdir, ignore_errors=True)
    res["label"] = ns.label
    body = markdown(res, argv, started)
    print(json.dumps(res, default=str) if ns.json else body)
    if not ns.no_doc:
        write_doc(Path(ns.doc), body, ns_label(res))
        say(f"wrote {ns.doc}")
    return 0 if res["outcome"] == "completed" and res.get("equals_sim", True) else 1


if __name__ == "__main__":
    sys.exit(main())
