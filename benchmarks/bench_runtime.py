"""Benchmark (not a test): the distributed runtime in realtime mode, 10/50/100 agent processes.

For each team size it writes a scenario TOML (SOCP, 3 random-walk targets, agents from
``random = {count, center, sigma}``, speed 0.2, standoff 0.2, tolerance 0.1, gamma
"scale_free", Δt = 0.1 s), runs

    swarm up SCENARIO --mode realtime --steps N --run RUN --port PORT --process-logs DIR --json

as a child process (``--port`` so that it knows where the router is, ``--json`` for the
launcher's own list of the steps it saw), and watches the run from outside:

* its own zenoh client session (127.0.0.1 only) subscribed to ``swarm/RUN/coordinator/report``,
  ``swarm/RUN/agent/*/waypoint``, ``swarm/RUN/agent/*/pose`` and the agents' liveliness tokens;
  the callbacks only append (arrival wall-clock ns, payload); decoding happens after the run;
* every second, with psutil: RSS and its anonymous part and the CPU time of every process
  whose command line contains the run name, plus the router (the launcher's child with
  ``router`` in its command line), the whole machine's CPU time and os.getloadavg(), and the
  bytes queued toward the coordinator, the world-sim and this benchmark (the router's send
  queue to each plus its receive queue; the queue lengths from /proc/net/tcp).

Measured per size: missed steps (absent reports), late steps (tick interval > 1.5·Δt),
schedule slip, solve_ms, data_age_ms, tick-to-waypoint delivery, tick to the last waypoint of
a step, pose-to-waypoint, RSS per agent, CPU of each role. Prints a markdown table, writes
docs/runtime.md (only the part between the ``bench:begin``/``bench:end`` markers is
regenerated; text outside them is kept).

    python benchmarks/bench_runtime.py [--sizes 10 50 100] [--seconds 60] [--json]

Variants, each written to its own labelled section of the doc: ``--solver auto`` (a
``[solver]`` table in the scenario), ``--nice-agents 10`` (an experiment: the benchmark
renices every agent thread, which changes the system under test), ``--costs`` (one agent's
CPU at --rate 10/5/2 (2 = the default at Δt = 0.1 s) with a run's traffic, and the
coordinator's 100-waypoint fan-out, in isolation).

Bounded: each run is stopped after ``--timeout`` seconds (default 150 + 2·seconds) by
signalling the launcher's PID, then its children's PIDs; nothing is killed by name.

The work is done by the modules of benchmarks/runtime/, one job each; this file parses the
flags. Needs psutil (``pip install 'swarmtrack[bench]'``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

try:
    import psutil  # noqa: F401
except ModuleNotFoundError:
    sys.exit("bench_runtime: needs psutil (pip install 'swarmtrack[bench]', or pip install psutil)")

from benchmarks.runtime.common import say  # noqa: E402
from benchmarks.runtime.costs import costs_markdown, measure_costs  # noqa: E402
from benchmarks.runtime.report import generated, goals, table, write_doc  # noqa: E402
from benchmarks.runtime.run import Variant, run_size  # noqa: E402


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    ap.add_argument("--seconds", type=float, default=60.0, help="realtime seconds per size (steps = seconds/Δt)")
    ap.add_argument("--timeout", type=float, help="hard stop per size, s (default 150 + 2·seconds)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "runtime.md"), help="markdown file to (re)write")
    ap.add_argument("--no-doc", action="store_true", help="do not write the doc")
    ap.add_argument("--nice-agents", type=int, default=0, metavar="NI",
                    help="experiment, off by default: renice every agent thread to NI (a scheduling "
                         "priority below the coordinator's); changes the system under test")
    ap.add_argument("--agent-nice", type=int, metavar="N",
                    help="pass --agent-nice N to swarm up (default: the launcher's default)")
    ap.add_argument("--solver", help="write [solver] name = SOLVER into the scenario (default: none, "
                                     "so the scenario default applies)")
    ap.add_argument("--label", default="", help="regenerate the doc section of this label (default: the main one)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (scenarios, process logs)")
    ap.add_argument("--costs", action="store_true",
                    help="instead: one agent's CPU at --rate 10/5/2 (2 = the default at Δt = 0.1 s) with a run's "
                         "traffic, and the coordinator's 100-waypoint fan-out, in isolation (about 40 s)")
    return ap


def costs(ns: argparse.Namespace) -> int:
    started = time.strftime("%Y-%m-%d %H:%M %Z")
    say("measuring one agent's CPU and the 100-waypoint fan-out in isolation")
    c = measure_costs()
    print(json.dumps(c) if ns.json else costs_markdown(c, started))
    if not ns.no_doc:
        write_doc(Path(ns.doc), costs_markdown(c, started), "costs")
        say(f"wrote {ns.doc}")
    return 0


def sizes(ns: argparse.Namespace, argv: list[str]) -> int:
    timeout = ns.timeout or 150.0 + 2.0 * ns.seconds
    started = time.strftime("%Y-%m-%d %H:%M %Z")
    load0 = os.getloadavg()
    workdir = Path(tempfile.mkdtemp(prefix="bench_runtime-"))
    variant = Variant(ns.nice_agents, ns.solver, ns.agent_nice)
    results = []
    try:
        for n in ns.sizes:
            results.append(run_size(n, ns.seconds, timeout, workdir, variant))
            time.sleep(2.0)  # let the previous run's processes leave before the next
    finally:
        if ns.keep:
            say(f"kept {workdir}")
        else:
            shutil.rmtree(workdir, ignore_errors=True)
    load1 = os.getloadavg()
    if ns.json:
        print(json.dumps({"started": started, "load_before": load0, "load_after": load1, "results": results},
                         default=str))
    else:
        print(table(results))
        print()
        print("\n".join(goals(results)))
    if not ns.no_doc:
        write_doc(Path(ns.doc), generated(results, argv, started, load0, load1, ns.label), ns.label)
        say(f"wrote {ns.doc}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ns = parser().parse_args(argv)
    return costs(ns) if ns.costs else sizes(ns, argv)


if __name__ == "__main__":
    sys.exit(main())
