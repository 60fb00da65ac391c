"""The issue #15 goals on the shipped estimation scenarios, measured: for each scenario and
each of the objectives min_trace_covariance and max_lambda2_visibility, `swarm sim` over N
seeds (the same starts and seeds for both), then (swarm.run.evaluate):

- consistency: the share of target-steps after the first fixes whose average NEES over the
  seeds lies inside the two-sided 95 % chi-square interval (goal: >= 90 %);
- coverage on the truth (goal for the bearing-only scenario: k = 2 observers every step);
- mean tr P and RMSE, and their ratio min_trace / max_lambda2 (goals: tr P <= 0.8x, RMSE
  lower).

    python benchmarks/estimation_eval.py [--seeds 20] [--scenarios track-bearing ...]
        [--out docs/perf/estimation] [--figure docs/figures/estimation.png]

Writes OUT.json and OUT.md (the table) and a PNG of tr P and the error over time (mean over
the seeds, first target) for each scenario and objective. Progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.run.evaluate import _table, evaluate, run_seeds  # noqa: E402
from swarm.scenario import load_scenario  # noqa: E402

SCENARIOS = ("track-bearing", "track-ring", "track-evaders", "track-3d")
OBJECTIVES = ("min_trace_covariance", "max_lambda2_visibility")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    p.add_argument("--out", default="docs/perf/estimation")
    p.add_argument("--figure", default="docs/figures/estimation.png")
    a = p.parse_args(argv)
    results: dict[str, dict] = {}
    curves: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    for name in a.scenarios:
        sc = load_scenario(name)
        for obj in OBJECTIVES:
            t0 = time.perf_counter()
            runs = run_seeds(sc, range(a.seeds), objective=obj)
            ev = evaluate(runs)
            results.setdefault(name, {})[obj] = ev.as_dict() | {"seconds": time.perf_counter() - t0}
            curves[name, obj] = (np.nanmean(_table(runs, "trace_covariance"), axis=(0, 2)),
                                 np.sqrt(np.nanmean(_table(runs, "estimate_error") ** 2, axis=(0, 2))))
            print(f"{name} {obj}: consistent {ev.consistent:.0%}, coverage_truth {ev.coverage_truth:.0%}, "
                  f"tr P {ev.mean_trace:.3g}, RMSE {ev.rmse:.3g} ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"seeds": a.seeds, "results": results}, indent=1) + "\n")
    out.with_suffix(".md").write_text(table(results, a.seeds))
    figure(curves, a.scenarios, Path(a.figure))
    print(table(results, a.seeds))
    return 0


def table(results: dict[str, dict], seeds: int) -> str:
    rows = [f"Seeds: {seeds}. Consistency: the share of target-steps after the first fixes whose mean NEES "
            "lies in the 95 % chi-square interval (goal >= 90 %).", "",
            "| scenario | objective | consistent | mean NEES (interval) | coverage on truth | min observers | "
            "mean tr P | RMSE | tr P ratio | RMSE ratio |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, by in results.items():
        base = by.get("max_lambda2_visibility")
        for obj, r in by.items():
            lo, hi = r["nees_interval"]
            ratio = (f"{r['mean_trace'] / base['mean_trace']:.2f}", f"{r['rmse'] / base['rmse']:.2f}") \
                if base and obj != "max_lambda2_visibility" else ("", "")
            rows.append(f"| {name} | {obj} | {r['consistent']:.0%} | {r['mean_nees']:.2f} ({lo:.2f}-{hi:.2f}) | "
                        f"{r['coverage_truth']:.0%} | {r['min_observers']} | {r['mean_trace']:.3g} | "
                        f"{r['rmse']:.3g} | {ratio[0]} | {ratio[1]} |")
    return "\n".join(rows) + "\n"


def figure(curves, names, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0 * len(names), 6.0), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(names), squeeze=False)
    for c, name in enumerate(names):
        for obj, style in zip(OBJECTIVES, ("-", "--")):
            trace, rmse = curves[name, obj]
            axes[0, c].semilogy(trace, style, label=obj)
            axes[1, c].plot(rmse, style, label=obj)
        axes[0, c].set_title(f"{name}: mean tr P")
        axes[1, c].set_title(f"{name}: RMSE")
        axes[1, c].set_xlabel("step")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


if __name__ == "__main__":
    sys.exit(main())
