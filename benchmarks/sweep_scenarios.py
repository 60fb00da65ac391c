"""Every combination of the options a scenario allows, run as a user runs them: `swarm sim` (in
one process, lockstep) on the issue-13 scenario (benchmarks/scenario_constraints.py: N(0, 0.3)
random starts, 3 random-walk targets, standoff 0.2, tolerance 0.1, speed 0.2, dt 0.1) for
formulation x objective x [collision] x [network] method x [coverage] k and method x dim.

    python benchmarks/sweep_scenarios.py --agents 150 [--dims 2 3] [--steps 6] [--limit 240]

Each cell is a child process with a time limit (--limit s) and an address-space limit (10 GiB),
so a configuration that runs away is reported, not waited for. Writes
docs/perf/scenarios-<agents>.json and .md (scenarios-<agents>-r3 for --dims 3 alone): per cell
the median step after the first, the first, the slowest, the statuses, the guarantees broken on
any step, or the size guard's one-line refusal. Progress on stderr. (min_trace_covariance gets a
range-bearing sensor and a filter, as in track-ring.toml.)
"""

from __future__ import annotations

import argparse
import itertools
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

OUT = ROOT / "docs" / "perf"
OBJECTIVES = ("max_lambda2_visibility", "max_min_coverage", "min_motion", "min_trace_covariance")
NETWORKS = ("off", "spanning_tree", "spanning_tree, 2-edge", "lmi")
COVERAGE = ("off", "k=2", "k=3", "k=2 combinations")
SENSORS = ('[measurement]\nmodel = "range_bearing"\nsigma_range = 0.05\nsigma_bearing = 0.01\ndetection = 0.9\n'
           '[estimation]\nprocess_noise = 0.0005\ninitial_sigma = 0.1\n')
ADDRESS_SPACE = 10 * 2**30


def scenario_text(formulation: str, agents: int, dim: int, objective: str, collision: bool, network: str,
                  coverage: str, steps: int) -> str:
    """The issue's scenario with these options (the [coverage] table without a method where the
    cell is the default, sum_smallest)."""
    import scenario_constraints

    text = scenario_constraints.base(formulation, agents, steps, objective, dim)
    if objective == "min_trace_covariance":
        text += SENSORS
    if collision:
        text += scenario_constraints.EXTRA["+ collision"]
    if network != "off":
        text += scenario_constraints.EXTRA["+ network"]
        text += 'method = "lmi"\n' if network == "lmi" else 'method = "spanning_tree"\n'
        text += "edge_connectivity = 2\n" if network.endswith("2-edge") else ""
    if coverage != "off":
        text += f"[coverage]\nk = {coverage[2]}\n"
        text += 'method = "combinations"\n' if coverage.endswith("combinations") else ""
    return text


def run_cell(args: list[str]) -> dict:
    """One cell in this process (the child's side)."""
    from swarm.run.sim import run_sim
    from swarm.scenario import load_scenario

    formulation, agents, dim, objective, collision, network, coverage, steps = args
    folder = Path(tempfile.mkdtemp())
    path = folder / "cell.toml"
    path.write_text(scenario_text(formulation, int(agents), int(dim), objective, collision == "1", network,
                                  coverage, int(steps)))
    try:
        result = run_sim(load_scenario(path), progress=False)
    except Exception as exc:  # the size guard's ConfigError, or whatever a cell hits: reported
        return {"error": f"{type(exc).__name__}: {exc}".replace(str(path), path.name)}  # no temp path
    ms = [r.solve_ms for r in result.reports]
    later = ms[1:] or ms
    broken = sorted({k for r in result.reports for k, ok in r.guarantees if not ok})
    return {"first_ms": ms[0], "median_ms": statistics.median(later), "max_ms": max(later),
            "statuses": sorted({r.status.split(":")[0] for r in result.reports}), "broken": broken,
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def cells(agents: int, dims: list[int]):
    for dim, formulation, objective, collision, network, coverage in itertools.product(
            dims, ("socp", "sdp"), OBJECTIVES, (False, True), NETWORKS, COVERAGE):
        yield {"formulation": formulation, "agents": agents, "dim": dim, "objective": objective,
               "collision": collision, "network": network, "coverage": coverage}


def measure(cell: dict, steps: int, limit: float) -> dict:
    args = [cell["formulation"], str(cell["agents"]), str(cell["dim"]), cell["objective"],
            "1" if cell["collision"] else "0", cell["network"], cell["coverage"], str(steps)]
    start = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, __file__, "--cell", *args], capture_output=True, text=True,
                              timeout=limit, preexec_fn=_limit)
    except subprocess.TimeoutExpired:
        return {**cell, "outcome": f"no answer within {limit:g} s"}
    wall = time.perf_counter() - start
    if done.returncode != 0 or not done.stdout.strip():
        return {**cell, "outcome": f"exit {done.returncode}: {done.stderr.strip().splitlines()[-1:]}"}
    out = json.loads(done.stdout.strip().splitlines()[-1])
    return {**cell, **out, "wall_s": wall}


def row(r: dict) -> str:
    options = [r["objective"], "collision" if r["collision"] else "", r["network"] if r["network"] != "off" else "",
               r["coverage"] if r["coverage"] != "off" else ""]
    name = f"{r['formulation']} R^{r['dim']} " + " + ".join(o for o in options if o)
    if "outcome" in r:
        return f"| {name} | {r['outcome']} | | | | |"
    if "error" in r:
        why = r["error"].split(": ", 1)[-1].replace("|", "\\|")  # the whole one-line refusal
        return f"| {name} | refused: {why} | | | | |"
    broken = ", ".join(r["broken"]) or "none"
    return (f"| {name} | {r['median_ms']:.1f} | {r['first_ms']:.1f} | {r['max_ms']:.1f} | "
            f"{'/'.join(r['statuses'])} | {broken} |")


def write(rows: list[dict], agents: int, dims: list[int], steps: int) -> Path:
    """docs/perf/scenarios-<agents>.json and .md of these cells (scenarios-<agents>-r3 for
    --dims 3 alone); the .md's path."""
    OUT.mkdir(parents=True, exist_ok=True)
    stem = OUT / (f"scenarios-{agents}" if 2 in dims else f"scenarios-{agents}-r3")
    stem.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = [f"`python benchmarks/sweep_scenarios.py --agents {agents} --dims {' '.join(map(str, dims))} "
             f"--steps {steps}`: the median step after the first, the first and the slowest (ms, "
             "StepReport.solve_ms), the statuses, the guarantees broken on any step.", "",
             "| configuration | median ms | first ms | max ms | statuses | broken |", "|---|---:|---:|---:|---|---|"]
    lines += [row(r) for r in rows]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return stem.with_suffix(".md")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=150)
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--limit", type=float, default=240.0, help="seconds a cell may take (default 240)")
    p.add_argument("--cell", nargs=8, help=argparse.SUPPRESS)
    ns = p.parse_args(argv)
    if ns.cell:
        print(json.dumps(run_cell(ns.cell)))
        return 0
    todo = list(cells(ns.agents, ns.dims))
    rows = []
    for i, cell in enumerate(todo):
        rows.append(measure(cell, ns.steps, ns.limit))
        sys.stderr.write(f"\r{i + 1}/{len(todo)} cells")
        sys.stderr.flush()
    sys.stderr.write("\n")
    print(write(rows, ns.agents, ns.dims, ns.steps))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
