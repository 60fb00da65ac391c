"""Every combination of the constraints a scenario allows, timed with `swarm bench` (the planner
step on the paper's timing instances) for docs/performance.md: collision {off, d_min 0.01} x
network {off, lmi, spanning_tree} x k-coverage {off, k = 2 sum_smallest}, for the SOCP and the
SDP at several team sizes, in one run (so the ratios to the plain step are pair by pair).

    python benchmarks/sweep_constraints.py socp    # n = 150, 1000 (and 10,000: plain and all on)
    python benchmarks/sweep_constraints.py sdp     # n = 50, 150

Writes docs/perf/constraints-<part>.json and .md; progress on stderr. A combination the size
guard refuses (coordinator.size) is listed as refused, with its one-line reason.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.bench import build_parser, run_bench  # noqa: E402
from coordinator.errors import ConfigError  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "perf"
SIZES = {"socp": (150, 1000), "sdp": (50, 150)}
COMBOS = list(itertools.product((None, 0.01), (None, "lmi", "spanning_tree"), (None, 2)))
# Links as the scenarios have them (q_min 0.1, q_max 0.6); 1.0 at 10,000 agents, so
# the 200 target clusters of the timing instance are connected.
Q = {150: "0.6", 1000: "0.6", 50: "0.6", 10000: "1.0"}


def flags(formulation: str, n: int, combo) -> list[str]:
    collision, network, k = combo
    out = ["--formulation", formulation, "--agents", str(n), "--targets", str(max(3, n // 50)),
           "--q-min", "0.1", "--q-max", Q[n], "--json"]
    out += ["--collision", str(collision)] if collision else []
    out += ["--network", "--network-method", network] if network else ["--no-network"]
    out += ["--k", str(k), "--method", "sum_smallest"] if k else []
    return out


def row(formulation: str, n: int, combo, steps: int) -> dict:
    name = "+".join(p for p in (("collision" if combo[0] else ""), combo[1] or "", ("k=2" if combo[2] else "")) if p)
    base = {"formulation": formulation, "agents": n, "constraints": name or "plain"}
    try:
        out = run_bench(build_parser().parse_args(flags(formulation, n, combo) + ["--steps", str(steps)]))
    except ConfigError as exc:
        return {**base, "refused": str(exc)}
    keep = ("median_ms", "first_ms", "p99_ms", "solver_median_ms", "backend", "peak_rss_mib")
    return {**base, **{k: out[k] for k in keep}}


def table(rows: list[dict]) -> str:
    lines = ["| formulation | agents | constraints | median ms | first ms | p99 ms | x plain | backend | peak MiB |",
             "|---|---:|---|---:|---:|---:|---:|---|---:|"]
    plain = {(r["formulation"], r["agents"]): r.get("median_ms") for r in rows if r["constraints"] == "plain"}
    for r in rows:
        if "refused" in r:
            lines.append(f"| {r['formulation']} | {r['agents']} | {r['constraints']} | refused by the size guard "
                         "| | | | | |")
            continue
        ratio = r["median_ms"] / plain[(r["formulation"], r["agents"])] if plain.get((r["formulation"], r["agents"])) else None
        lines.append(f"| {r['formulation']} | {r['agents']} | {r['constraints']} | {r['median_ms']:.2f} | "
                     f"{r['first_ms']:.2f} | {r['p99_ms']:.2f} | {'' if ratio is None else f'{ratio:.1f}'} | "
                     f"{r['backend']} | {r['peak_rss_mib']:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("part", choices=("socp", "sdp"))
    p.add_argument("--steps", type=int, default=10)
    ns = p.parse_args(argv)
    rows = []
    jobs = [(n, c) for n in SIZES[ns.part] for c in COMBOS]
    if ns.part == "socp":
        jobs += [(10000, (None, None, None)), (10000, (0.01, "spanning_tree", 2))]
    for done, (n, combo) in enumerate(jobs, 1):
        rows.append(row(ns.part, n, combo, ns.steps if n < 10000 else 4))
        print(f"[{done}/{len(jobs)}] {rows[-1]}", file=sys.stderr, flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / f"constraints-{ns.part}.json").write_text(json.dumps(rows, indent=1) + "\n")
    (OUT / f"constraints-{ns.part}.md").write_text(table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
