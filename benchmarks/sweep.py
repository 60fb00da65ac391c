"""Sweeps of `swarm bench` for docs/performance.md: markdown tables and a figure like the paper's
Fig. 7 (right), time per step against the team size for the SDP and the SOCP, planner and
baseline (the plain transcription rebuilt every step, P form, Clarabel) in the same run.

    python benchmarks/sweep.py socp        # SOCP n = 10, 50, 150, 1000, 10000
    python benchmarks/sweep.py sdp         # SDP with the network LMI, n = 5 ... 150
    python benchmarks/sweep.py kcoverage   # k-coverage, both methods, n = 4 ... 12, k = 2, 3
    python benchmarks/sweep.py plot        # docs/performance.png from the saved results
    python benchmarks/sweep.py tables      # rewrite the markdown tables from the saved rows

Each part writes docs/perf/<part>.md (the table) and docs/perf/<part>.json (the rows, for the
figure); progress goes to stderr. A run (planner or baseline) whose step is predicted to take
longer than --limit-s (from the growth between the two sizes before) is skipped and marked so.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.bench import build_parser, run_bench  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "perf"
SIZES = {"socp": (10, 50, 150, 1000, 10000), "sdp": (5, 10, 25, 50, 100, 150)}
KCOV_SIZES, KCOV_KS = (4, 6, 8, 10, 12), (2, 3)


def _bench(args: list[str]) -> dict:
    return run_bench(build_parser().parse_args(args + ["--json"]))


def _predict(history: list[tuple[int, float]], n: int) -> float:
    """Expected ms at n from the last two (n, ms) points (power law, exponent at least 1)."""
    if len(history) < 2:
        return history[-1][1] * n / history[-1][0] if history else 0.0
    (n0, t0), (n1, t1) = history[-2:]
    slope = max(1.0, math.log(max(t1, 1e-9) / max(t0, 1e-9)) / math.log(n1 / n0))
    return t1 * (n / n1) ** slope


def sweep_sizes(part: str, limit_ms: float, save=lambda rows: None) -> list[dict]:
    """One row per size: the planner (if predicted within the limit) and the baseline (same);
    save(rows) after each size, so an interrupted sweep keeps what it measured."""
    rows, plan_hist, base_hist = [], [], []
    for n in SIZES[part]:
        steps = "3" if part == "sdp" else ("5" if n >= 10000 else "10")
        row: dict = {"agents": n}
        if _predict(plan_hist, n) <= limit_ms:
            _progress(f"{part} n={n}: planner")
            with_base = _predict(base_hist, n) <= limit_ms
            if with_base:
                _progress(f"{part} n={n}: planner and baseline")
            loop = ["--baseline-loop"] if part == "socp" and n <= 1000 else []
            row = _bench(["--formulation", part, "--agents", str(n), "--steps", steps]
                         + (["--baseline"] if with_base else []) + loop)
            plan_hist.append((n, row["median_ms"]))
            if "baseline_median_ms" in row:
                base_hist.append((n, row["baseline_median_ms"]))
            else:
                row["baseline_skipped_ms"] = _predict(base_hist, n)
        else:
            row["planner_skipped_ms"] = _predict(plan_hist, n)
        rows.append(row)
        save(rows)
    return rows


def sweep_kcoverage(limit_ms: float, save=lambda rows: None) -> list[dict]:
    """k = 2, 3 by n, both methods; a run predicted (first step included) above the limit is
    skipped: the exact combinations method's first step grows with C(n, n-k+1)."""
    rows = []
    for k in KCOV_KS:
        for method in ("combinations", "sum_smallest"):
            hist: list[tuple[int, float]] = []
            for n in KCOV_SIZES:
                row = {"k": k, "agents": n, "method": method}
                if _predict(hist, n) > limit_ms:
                    row["planner_skipped_ms"] = _predict(hist, n)
                else:
                    _progress(f"kcoverage k={k} n={n} {method}")
                    row = _bench(["--formulation", "kcoverage", "--agents", str(n), "--k", str(k),
                                  "--method", method, "--steps", "5"])
                    hist.append((n, max(row["first_ms"], row["median_ms"])))
                rows.append(row)
                save(rows)
    return rows


def _fmt(v: float | None, digits: int = 2) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}" if v < 100 else f"{v:.0f}"


def table(part: str, rows: list[dict]) -> str:
    if part == "kcoverage":
        head = "| k | n | method | median ms | p90 ms | solver ms | first step ms |\n|---:|---:|---|---:|---:|---:|---:|\n"
        return head + "".join(
            f"| {r['k']} | {r['agents']} | {r['method']} | {_fmt(r['median_ms'])} | {_fmt(r['p90_ms'])} | "
            f"{_fmt(r['solver_median_ms'])} | {_fmt(r['first_ms'])} |\n" if "median_ms" in r else
            f"| {r['k']} | {r['agents']} | {r['method']} | skipped (predicted > limit) | | | |\n"
            for r in rows)
    loop = part == "socp"
    head = ("| n | planner median ms | p90 ms | solver ms | overhead | first step ms | baseline median ms "
            "| baseline / planner |" + (" one-by-one baseline ms | its ratio |" if loop else "") + "\n"
            "|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|---:|" if loop else "") + "\n")
    lines = []
    for r in rows:
        if "median_ms" not in r:
            lines.append(f"| {r['agents']} | skipped (predicted > limit) | | | | | | |")
            continue
        solver = r["solver_median_ms"]
        over = f"{100 * (r['median_ms'] - solver) / solver:.0f} %" if solver else "-"
        base = (_fmt(r["baseline_median_ms"]) if "baseline_median_ms" in r
                else "skipped (predicted > limit)")
        ratio = f"{r['speedup']:.1f}x" if "speedup" in r else "-"
        extra = ""
        if loop:
            extra = (f" {_fmt(r['baseline_loop_median_ms'])} | {r['speedup_loop']:.0f}x |" if "speedup_loop" in r
                     else " skipped | - |")
        lines.append(f"| {r['agents']} | {_fmt(r['median_ms'], 3)} | {_fmt(r['p90_ms'], 3)} | {_fmt(solver, 3)} | "
                     f"{over} | {_fmt(r['first_ms'])} | {base} | {ratio} |" + extra)
    return head + "\n".join(lines) + "\n"


def plot() -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    for part, color in (("sdp", "C0"), ("socp", "C1")):
        path = OUT / f"{part}.json"
        if not path.exists():
            continue
        rows = json.loads(path.read_text())["rows"]
        for key, style, label in (("median_ms", "-o", "planner"), ("baseline_median_ms", "--s", "baseline")):
            pts = [(r["agents"], r[key]) for r in rows if key in r]
            if pts:
                ax.loglog(*zip(*pts), style, color=color, label=f"{part.upper()} {label}")
    ax.set_xlabel("agents n (3 targets, R^2)")
    ax.set_ylabel("time per step (ms, median)")
    ax.set_title("planner step vs the plain transcription (rebuilt, P form, Clarabel)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    out = OUT.parent / "performance.png"
    fig.tight_layout()
    fig.savefig(out)
    return out


def _progress(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("part", choices=("socp", "sdp", "kcoverage", "plot", "tables"))
    p.add_argument("--limit-s", type=float, default=60.0, help="skip runs predicted to take longer per step")
    p.add_argument("--out", type=Path, default=None, help="folder for the tables and rows (default docs/perf)")
    ns = p.parse_args()
    warnings.filterwarnings("ignore")
    out = OUT if ns.out is None else ns.out
    out.mkdir(parents=True, exist_ok=True)
    if ns.part == "plot":
        print(plot())
        return 0
    if ns.part == "tables":  # rewrite the markdown from the saved rows
        for part in ("socp", "sdp", "kcoverage"):
            if (path := out / f"{part}.json").exists():
                saved = json.loads(path.read_text())
                (out / f"{part}.md").write_text(f"{saved['note']}\n\n{table(part, saved['rows'])}")
        return 0
    t0, load = time.perf_counter(), os.getloadavg()

    def save(rows: list[dict], done: bool = False) -> str:
        note = (f"machine: {os.cpu_count()} cpus, load average at start {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, "
                f"now {os.getloadavg()[0]:.2f}; {'took' if done else 'partial after'} {time.perf_counter() - t0:.0f} s")
        text = f"{note}\n\n{table(ns.part, rows)}"
        (out / f"{ns.part}.md").write_text(text)
        (out / f"{ns.part}.json").write_text(json.dumps({"note": note, "rows": rows}, indent=1))
        return text

    rows = (sweep_kcoverage(1e3 * ns.limit_s, save) if ns.part == "kcoverage"
            else sweep_sizes(ns.part, 1e3 * ns.limit_s, save))
    print(save(rows, done=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
