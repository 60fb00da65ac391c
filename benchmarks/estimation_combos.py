"""Every combination an estimation scenario allows, timed as a user meets it: `swarm sim` of
a small team (4 agents, 2 targets, tests/test_tracking_run.py's scenario) for each sensor model
x dimension x formulation x constraint set, with min_trace_covariance and with
max_lambda2_visibility, 12 steps each. Prints a markdown table of the median step (the run's own
StepReport.solve_ms, after the first step) and the first step.

    python benchmarks/estimation_combos.py
"""

from __future__ import annotations

import itertools
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from swarm.run.sim import run_sim  # noqa: E402
from swarm.scenario import parse_scenario  # noqa: E402
from test_tracking_run import EXTRAS, _combo  # noqa: E402

OBJECTIVES = ("min_trace_covariance", "max_lambda2_visibility")


def main() -> int:
    print("| model | dim | formulation | constraints | " + " | ".join(f"{o} median (first) ms" for o in OBJECTIVES) + " |")
    print("|---|---|---|---|" + "---|" * len(OBJECTIVES))
    for model, dim, form, extra in itertools.product(("position", "range_bearing", "bearing"), (2, 3),
                                                     ("sdp", "socp"), EXTRAS):
        cells = []
        for obj in OBJECTIVES:
            sc = parse_scenario(_combo(model, dim, form, obj, EXTRAS[extra])).with_overrides(steps=12)
            times = [r.solve_ms for r in run_sim(sc, progress=False).reports]
            cells.append(f"{statistics.median(times[1:]):.1f} ({times[0]:.1f})")
        print(f"| {model} | {dim} | {form} | {extra or 'none'} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
