"""The constraints a real team needs, timed as a new user meets them: `swarm sim` on a scenario
with N(0, 0.3) random starts and 3 random-walk targets (sigma 0.01), standoff 0.2, tolerance
0.1, gamma "scale_free", agent_agent = 1, speed 0.2, dt 0.1, run plain and with each of
[collision] d_min = 0.01, [network] q_min = 0.1, q_max = 0.6 (the formulation's default
method), [coverage] k = 2, method = "sum_smallest", and all three at once.

    python benchmarks/scenario_constraints.py [--agents 50 150] [--steps 10]
        [--objective NAME] [--dim 2|3] [--formulations socp sdp]

(--dim 3 puts the agents' centre and the targets in R^3, the third target 0.1 off the plane.)

Prints a markdown table: the median step after the first, and the first step, from the run's
own per-step solve times (StepReport.solve_ms), or the size guard's refusal.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.errors import ConfigError  # noqa: E402
from swarm.errors import ScenarioError  # noqa: E402
from swarm.run.sim import run_sim  # noqa: E402
from swarm.scenario import SCENARIO_DIR, load_scenario  # noqa: E402

def base(formulation: str, count: int, steps: int, objective: str = "max_lambda2_visibility", dim: int = 2) -> str:
    """The shipped large-socp scenario (the issue's setting) with this team, formulation,
    objective and dimension."""
    text = (SCENARIO_DIR / "large-socp.toml").read_text()
    swaps = [('count = 150', f'count = {count}'), ('formulation = "socp"', f'formulation = "{formulation}"'),
             ('steps = 40', f'steps = {steps}'), ('gamma = "scale_free"', 'gamma = "scale_free"\nagent_agent = 1'),
             ('objective = "max_lambda2_visibility"', f'objective = "{objective}"')]
    if dim == 3:
        swaps += [("dim = 2", "dim = 3"), ("center = [0.0, 0.0]", "center = [0.0, 0.0, 0.0]"),
                  ("position = [-0.2, 0.0]", "position = [-0.2, 0.0, 0.0]"),
                  ("position = [0.2, 0.1]", "position = [0.2, 0.1, 0.0]"),
                  ("position = [0.0, -0.25]", "position = [0.0, -0.25, 0.1]")]
    for old, new in swaps:
        assert old in text, old
        text = text.replace(old, new)
    return text


EXTRA = {"plain": "", "+ collision": "[collision]\nd_min = 0.01\n",
         "+ network": "[network]\nq_min = 0.1\nq_max = 0.6\n",
         "+ k = 2": '[coverage]\nk = 2\nmethod = "sum_smallest"\n'}
EXTRA["all"] = EXTRA["+ collision"] + EXTRA["+ network"] + EXTRA["+ k = 2"]


def cell(formulation: str, count: int, extra: str, steps: int, folder: Path,
         objective: str = "max_lambda2_visibility", dim: int = 2) -> str:
    path = folder / f"{formulation}-{count}-{abs(hash(extra))}.toml"
    path.write_text(base(formulation, count, steps, objective, dim) + extra)
    try:
        result = run_sim(load_scenario(path), progress=False)
    except (ConfigError, ScenarioError) as exc:
        return "refused: " + str(exc).split(": ", 1)[-1][:60]
    ms = [r.solve_ms for r in result.reports]
    return f"{_fmt(statistics.median(ms[1:]))} / {_fmt(ms[0])}"


def _fmt(ms: float) -> str:
    return f"{ms:.1f} ms" if ms < 1000 else f"{ms / 1000:.2f} s"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, nargs="+", default=[50, 150])
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--objective", default="max_lambda2_visibility",
                   choices=("max_lambda2_visibility", "max_min_coverage", "min_motion"))
    p.add_argument("--dim", type=int, choices=(2, 3), default=2)
    p.add_argument("--formulations", nargs="+", choices=("socp", "sdp"), default=["socp", "sdp"])
    ns = p.parse_args(argv)
    print("| agents, formulation | " + " | ".join(EXTRA) + " |")
    print("|---|" + "---|" * len(EXTRA))
    with tempfile.TemporaryDirectory() as tmp:
        for count in ns.agents:
            for formulation in ns.formulations:
                cells = [cell(formulation, count, extra, ns.steps, Path(tmp), ns.objective, ns.dim)
                         for extra in EXTRA.values()]
                print(f"| {count}, {formulation.upper()} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
