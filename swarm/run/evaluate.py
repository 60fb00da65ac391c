"""Monte Carlo evaluation of estimation runs (issue #15): the same scenario over many seeds,
from the --json summaries `swarm sim` prints (swarm.run.summary), nothing else.

- consistency: per target and step after the first fixes, the average position NEES over
  the N seeds; a consistent filter keeps it inside the two-sided 95 % chi-square interval
  of N * dim degrees of freedom, divided by N (the standard Monte Carlo test, e.g.
  Bar-Shalom, Li & Kirubarajan, Estimation with Applications to Tracking, 5.4);
- coverage on the truth: every step after the first fixes, every target seen by at least
  k agents (the world-sim's TruthReport);
- mean tr P (position covariance) and RMSE (estimate error) over every seed, target and
  step after the first fixes.

"After the first fixes" is from the step after the first one at which every target of every
seed has an estimate: the step of a fix reports the filter's prior around it (initial_sigma),
not an estimate that has seen a measurement since.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from swarm.run.sim import run_sim
from swarm.run.summary import summarize
from swarm.scenario import Scenario


def run_seeds(sc: Scenario, seeds: range | list[int], objective: str | None = None) -> list[dict]:
    """The --json summary of `swarm sim` of `sc` for each seed (objective: replaced if given)."""
    from dataclasses import replace

    out = []
    for seed in seeds:
        s = sc.with_overrides(seed=seed)
        if objective is not None:
            s = replace(s, objective=objective)
        r = run_sim(s, progress=False)
        out.append(summarize(s, r.reports, r.agent_positions, r.target_positions, truths=r.truths))
    return out


def _table(summaries: list[dict], field: str) -> np.ndarray:
    """(seeds, steps, targets) of a per-target history field, NaN where null."""
    rows = [[[np.nan if v is None else v for v in h[field]] for h in s["history"]] for s in summaries]
    steps = min(len(r) for r in rows)
    return np.array([r[:steps] for r in rows], dtype=float)


@dataclass(frozen=True)
class Evaluation:
    seeds: int
    dim: int
    first: int  # the first step after the first fixes (every seed, every target)
    steps: int
    nees_interval: tuple[float, float]
    consistent: float  # share of target-steps whose average NEES lies inside the interval
    mean_nees: float
    coverage_truth: float  # share of steps (all seeds) with coverage on the truth
    min_observers: int  # the fewest observers of any target, any seed, any step (truth)
    mean_trace: float
    rmse: float

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def evaluate(summaries: list[dict]) -> Evaluation:
    """The issue's measures over the seeds' summaries of one scenario and objective."""
    dim = int(summaries[0]["dim"])
    nees, err, trace = (_table(summaries, f) for f in ("nees", "estimate_error", "trace_covariance"))
    tracked = np.all(np.isfinite(nees), axis=(0, 2))
    if not tracked.any():
        raise ValueError("no step at which every target of every seed has an estimate")
    first = int(np.argmax(tracked)) + 1
    n = len(summaries)
    lo, hi = chi2.ppf([0.025, 0.975], n * dim) / n
    avg = np.nanmean(nees[:, first:, :], axis=0)  # (steps, targets)
    inside = (avg >= lo) & (avg <= hi)
    steps = nees.shape[1]
    cov = np.array([[h["coverage_truth"] for h in s["history"][first:steps]] for s in summaries], dtype=bool)
    obs = np.array([[h["observers_truth"] for h in s["history"][first:steps]] for s in summaries])
    e = err[:, first:, :]
    return Evaluation(seeds=n, dim=dim, first=first, steps=steps, nees_interval=(float(lo), float(hi)),
                      consistent=float(inside.mean()), mean_nees=float(np.nanmean(avg)),
                      coverage_truth=float(cov.mean()), min_observers=int(obs.min()),
                      mean_trace=float(np.nanmean(trace[:, first:, :])),
                      rmse=float(np.sqrt(np.nanmean(e * e))))
