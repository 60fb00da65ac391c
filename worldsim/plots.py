"""Paper-style figures of a run (the kind of the paper's Fig. 3/4/6/7).

One PNG, exactly ``width_px`` x ``height_px``: on the left the trajectories (agents solid,
targets dashed; a circle marks the start, a dot the end; 3-D axes for R^3 runs), on the
right λ2(L_V) and λ2(L_N) over the steps and, below, the solve time per step (ms).

Estimation runs (issue #15: the log has TargetEstimates or TruthReports) get a third row
and column: the estimated target tracks (dotted, tracked steps only) join the trajectories,
and per target, over the steps,
- the estimation error ‖ô_j − o_j‖ (estimate vs the true target of the same step, read
  from TargetEstimates and TargetStates) with its 2σ bound 2·sqrt(tr P_pos,j) (dashed):
  E‖e‖² = tr P_pos, so the bound is twice the RMS error the filter expects; for a
  consistent filter with isotropic P_pos ‖e‖ exceeds it with probability e^-4 ≈ 1.8 % in
  R² (χ²₂ > 8) and 0.7 % in R³ (χ²₃ > 12); log scale (the first fix's prior is
  orders of magnitude above the tracked error);
- tr P_pos, the trace of the position covariance block (log scale);
- the position NEES e^T P_pos^-1 e with the two-sided 95 % interval of χ²_d (log scale);
- coverage held per step: the coordinator's own (its report's ``coverage`` guarantee, on
  its estimates) and on the truth (the world-sim's TruthReport).
A log without estimation messages is drawn exactly as before (the same figure).

``plot_log`` reads a recorder log's raw bus channels (poses, target states, step reports,
estimates, truth reports, decoded with ``swarm.protocol``); ``plot_history`` draws the
same figure from in-process data. ``build_figure`` returns the figure without writing it.
Matplotlib's object API with the Agg canvas: no pyplot, no global backend switch.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarm import protocol
from worldsim import logtools
from worldsim.logtools import LogError
from worldsim.recorder import RAW_ENCODING

log = logging.getLogger(__name__)


@dataclass
class RunSeries:
    """What a figure shows. Tracks are lists of positions (metres) in time order."""

    agents: dict[int, list[tuple[float, ...]]] = field(default_factory=dict)
    targets: dict[int, list[tuple[float, ...]]] = field(default_factory=dict)
    reports: dict[int, dict[str, Any]] = field(default_factory=dict)  # step -> report
    title: str = ""
    # estimation runs: the true targets (m, d), the coordinator's TargetEstimates and the
    # world-sim's TruthReport (to_dict) of each step
    truth: dict[int, np.ndarray] = field(default_factory=dict)
    estimates: dict[int, protocol.TargetEstimates] = field(default_factory=dict)
    truths: dict[int, dict[str, Any]] = field(default_factory=dict)

    @property
    def estimating(self) -> bool:
        """The log is an estimation run's (it carries estimates or truth reports)."""
        return bool(self.estimates or self.truths)

    @property
    def dim(self) -> int:
        for track in (*self.agents.values(), *self.targets.values()):
            if track:
                return len(track[0])
        return 2

    def add_targets(self, positions: Sequence[Sequence[float]]) -> None:
        for j, p in enumerate(positions):
            self.targets.setdefault(j, []).append(tuple(float(x) for x in p))


def series_from_log(path: str | os.PathLike) -> RunSeries:
    """Poses, target states and reports of a complete log (LogError if it has none)."""
    series = RunSeries()
    metadata = logtools.log_metadata(path)
    series.title = " · ".join(v for v in (metadata.get("scenario_name", ""),
                                          metadata.get("run", "")) if v)
    bad = 0
    for message in logtools.iter_messages(path):
        if message.message_encoding != RAW_ENCODING:
            continue
        kind = protocol.message_type_for_key(message.topic)
        if kind is None:
            continue
        try:
            decoded = protocol.decode(message.data, expected=kind)
        except protocol.ProtocolError:
            bad += 1
            continue
        _add_message(series, decoded)
    if bad:
        log.warning("%s: skipped %d undecodable messages", path, bad)
    if not series.agents and not series.targets and not series.reports:
        raise LogError(path, "no pose, target or report messages to plot")
    return series


def _add_message(series: RunSeries, message: Any) -> None:
    if isinstance(message, protocol.AgentPose):
        series.agents.setdefault(message.agent_id, []).append(message.position)
    elif isinstance(message, protocol.TargetStates):
        series.add_targets(message.positions)
        series.truth.setdefault(message.step, np.asarray(message.positions, dtype=float))
    elif isinstance(message, protocol.StepReport):
        series.reports[message.step] = message.to_dict()
    elif isinstance(message, protocol.TargetEstimates):
        series.estimates.setdefault(message.step, message)
    elif isinstance(message, protocol.TruthReport):
        series.truths.setdefault(message.step, message.to_dict())


def plot_log(path: str | os.PathLike, out_png: str | os.PathLike, width_px: int = 1600,
             height_px: int = 1000, dpi: int = 100) -> None:
    """Write the figure of the run logged at ``path`` to ``out_png``."""
    _check_size(width_px, height_px, dpi)
    render(series_from_log(path), out_png, width_px, height_px, dpi)


def plot_history(history: Sequence[dict[str, Any]], out_png: str | os.PathLike, *,
                 agent_positions: Sequence[Any] = (), target_positions: Sequence[Any] = (),
                 title: str = "", width_px: int = 1600, height_px: int = 1000,
                 dpi: int = 100) -> None:
    """The same figure without a log: ``history`` is the step reports (``to_dict()``),
    ``agent_positions`` one (n, d) array per step, ``target_positions`` one (m, d) per step.
    """
    _check_size(width_px, height_px, dpi)
    series = RunSeries(title=title)
    for positions in agent_positions:
        for i, p in enumerate(np.asarray(positions, dtype=float).tolist()):
            series.agents.setdefault(i, []).append(tuple(p))
    for positions in target_positions:
        series.add_targets(np.asarray(positions, dtype=float).tolist())
    for report in history:
        series.reports[int(report["step"])] = dict(report)
    render(series, out_png, width_px, height_px, dpi)


def _check_size(width_px: int, height_px: int, dpi: int) -> None:
    for name, value in (("width_px", width_px), ("height_px", height_px), ("dpi", dpi)):
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"{name}: expected an int > 0, got {value!r}")


def render(series: RunSeries, out_png: str | os.PathLike, width_px: int, height_px: int,
           dpi: int) -> None:
    """Draw ``series`` into a PNG of exactly width_px x height_px pixels."""
    fig = build_figure(series, width_px, height_px, dpi)
    fig.savefig(os.fspath(out_png), dpi=dpi, format="png")
    width, height = fig.canvas.get_width_height()
    if (width, height) != (width_px, height_px):  # matplotlib truncates fractional inches
        log.warning("figure is %dx%d px, %dx%d requested", width, height, width_px, height_px)


def build_figure(series: RunSeries, width_px: int = 1600, height_px: int = 1000,
                 dpi: int = 100) -> Figure:
    """The figure of ``series`` (Agg canvas), not yet written."""
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    three_d = series.dim == 3
    if not series.estimating:
        grid = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
        traj = fig.add_subplot(grid[:, 0], projection="3d" if three_d else None)
        _draw_tracks(traj, series, three_d)
        lam = fig.add_subplot(grid[0, 1])
        ms = fig.add_subplot(grid[1, 1], sharex=lam)
        _draw_reports(lam, ms, series.reports)
    else:
        grid = fig.add_gridspec(3, 3, width_ratios=(1.15, 1.0, 1.0))
        traj = fig.add_subplot(grid[:, 0], projection="3d" if three_d else None)
        est = estimation_series(series)
        _draw_tracks(traj, series, three_d, est)
        if three_d:  # a narrower column: keep the z label off the next column
            traj.set_box_aspect(None, zoom=0.85)
        lam = fig.add_subplot(grid[0, 1])
        ms = fig.add_subplot(grid[1, 1], sharex=lam)
        _draw_reports(lam, ms, series.reports)
        cover = fig.add_subplot(grid[2, 1], sharex=lam)
        _draw_coverage(cover, series)
        err = fig.add_subplot(grid[0, 2], sharex=lam)
        trace = fig.add_subplot(grid[1, 2], sharex=lam)
        nees = fig.add_subplot(grid[2, 2], sharex=lam)
        _draw_estimation(err, trace, nees, est, series.dim)
    if series.title:
        fig.suptitle(series.title)
    return fig


@dataclass(frozen=True)
class EstimationSeries:
    """Per step (rows, steps ascending) and target (columns): NaN where the target is not
    tracked or the step's truth is missing. positions (K, m, d) the estimates."""

    steps: np.ndarray
    positions: np.ndarray
    error: np.ndarray
    trace: np.ndarray
    nees: np.ndarray

    @property
    def bound(self) -> np.ndarray:
        """The 2σ bound of the error: 2 sqrt(tr P_pos)."""
        return 2.0 * np.sqrt(self.trace)


def estimation_series(series: RunSeries) -> EstimationSeries:
    """Error, tr P_pos and NEES of every logged estimate against the same step's truth,
    vectorised over steps and targets."""
    steps = sorted(k for k, e in series.estimates.items() if any(e.tracked))
    d = series.dim
    m = max((len(series.estimates[k].tracked) for k in steps), default=0)
    shape = (len(steps), m)
    pos, truth = np.full(shape + (d,), np.nan), np.full(shape + (d,), np.nan)
    cov = np.tile(np.eye(d), shape + (1, 1))
    tracked = np.zeros(shape, dtype=bool)
    for row, k in enumerate(steps):
        e = series.estimates[k]
        n = len(e.tracked)
        if len(e.positions[0]) != d:
            continue
        tracked[row, :n] = e.tracked
        pos[row, :n] = np.asarray(e.positions, dtype=float)
        cov[row, :n] = np.asarray(e.covariances, dtype=float).reshape(n, 2 * d, 2 * d)[:, :d, :d]
        t = series.truth.get(k)
        if t is not None and t.shape == (n, d):
            truth[row, :n] = t
    pos[~tracked] = np.nan
    err = pos - truth
    trace = np.where(tracked, np.trace(cov, axis1=-2, axis2=-1), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.linalg.pinv(cov, hermitian=True)
        nees = np.einsum("...i,...ij,...j->...", err, inv, err)
    return EstimationSeries(np.asarray(steps, dtype=float), pos, np.linalg.norm(err, axis=-1),
                            trace, nees)


# χ²_d two-sided 95 % interval (scipy.stats.chi2.ppf at 0.025 and 0.975)
_CHI2_95 = {2: (0.05063561596857975, 7.377758908227871), 3: (0.21579528262389785, 9.348403604496148)}


def _draw_estimation(err: Any, trace: Any, nees: Any, est: EstimationSeries, dim: int) -> None:
    m = est.error.shape[1] if est.error.ndim == 2 else 0
    for j in range(m):
        color = f"C{j % 10}"
        err.plot(est.steps, est.error[:, j], "-", color=color, lw=1.4, label=f"target {j}")
        err.plot(est.steps, est.bound[:, j], "--", color=color, lw=1.0,
                 label="2√tr P_pos" if j == 0 else None)
        trace.plot(est.steps, est.trace[:, j], "-", color=color, lw=1.4, label=f"target {j}")
        nees.plot(est.steps, est.nees[:, j], "-", color=color, lw=1.2, label=f"target {j}")
    err.set_title("estimation error ‖ô−o‖ and its 2σ bound 2√tr P_pos")
    err.set_ylabel("error (m)")
    trace.set_title("tr P_pos per target")
    trace.set_ylabel("tr P_pos (m²)")
    lo, hi = _CHI2_95.get(dim, (np.nan, np.nan))
    nees.axhspan(lo, hi, color="grey", alpha=0.15, label=f"χ²_{dim} 95 %")
    nees.axhline(dim, color="grey", lw=0.8)
    nees.set_title(f"position NEES (dof {dim})")
    nees.set_xlabel("step")
    for ax in (err, trace, nees):
        ax.grid(True, alpha=0.3)
        if m and m <= 8:
            ax.legend(loc="best", fontsize="small")
    for ax, values in ((err, est.error), (trace, est.trace), (nees, est.nees)):
        if (np.isfinite(values) & (values > 0)).any():
            ax.set_yscale("log")


def _coverage_flags(items: dict[int, Any], pick: Any) -> tuple[np.ndarray, np.ndarray]:
    steps = sorted(items)
    values = [pick(items[k]) for k in steps]
    return np.array(steps, dtype=float), np.array([np.nan if v is None else float(v) for v in values])


def _report_coverage(report: dict[str, Any]) -> bool | None:
    pairs = report.get("guarantees") or []
    found = dict(pairs) if not isinstance(pairs, dict) else pairs
    value = found.get("coverage")
    return None if value is None else bool(value)


def _draw_coverage(ax: Any, series: RunSeries) -> None:
    """Coverage held per step: the coordinator's (on its estimates) and on the truth."""
    parts = []
    for items, pick, style, offset, label in (
            (series.reports, _report_coverage, "-", 0.0, "coordinator (estimates)"),
            (series.truths, lambda t: t.get("coverage"), "--", -0.06, "truth")):
        steps, held = _coverage_flags(items, pick)
        if len(steps):
            ax.step(steps, held + offset, style, where="mid", lw=1.4, label=label)
        finite = held[np.isfinite(held)]
        parts.append(f"{label.split()[0]} {int(finite.sum())}/{len(finite)}")
    ax.set_yticks([0.0, 1.0], ["lost", "held"])
    ax.set_ylim(-0.3, 1.3)
    ax.set_title("coverage held: " + ", ".join(parts))
    ax.set_xlabel("step")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def _draw_tracks(ax: Any, series: RunSeries, three_d: bool,
                 est: EstimationSeries | None = None) -> None:
    colors = [f"C{k % 10}" for k in range(max(len(series.agents), 1))]
    for color, (agent_id, track) in zip(colors, sorted(series.agents.items())):
        _track(ax, np.asarray(track), color, "-", f"agent {agent_id}")
    for j, track in sorted(series.targets.items()):
        _track(ax, np.asarray(track), "k", "--", "targets" if j == 0 else None)
    if est is not None:  # the estimated tracks: the tracked steps (NaN elsewhere: gaps)
        for j in range(est.positions.shape[1] if est.positions.ndim == 3 else 0):
            ax.plot(*est.positions[:, j].T, ":", color="purple", lw=1.6,
                    label="estimates" if j == 0 else None)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if three_d:
        ax.set_zlabel("z (m)")
    else:
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    ax.set_title("trajectories")
    if len(series.agents) <= 12:
        ax.legend(loc="best", fontsize="small")


def _track(ax: Any, points: np.ndarray, color: str, style: str, label: str | None) -> None:
    coords = points.T
    ax.plot(*coords, style, color=color, lw=1.4, label=label)
    ax.plot(*points[0][:, None], "o", color=color, mfc="none", ms=6)
    ax.plot(*points[-1][:, None], "o", color=color, ms=4)


def _series(reports: dict[int, dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray]:
    steps = np.array(sorted(reports), dtype=float)
    values = [reports[int(s)].get(key) for s in steps]
    return steps, np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def _min_target_lambda2(reports: dict[int, dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    steps = np.array(sorted(reports), dtype=float)
    values = [reports[int(s)].get("lambda2_targets") or [] for s in steps]
    return steps, np.array([min(v) if v else np.nan for v in values], dtype=float)


def _draw_reports(lam: Any, ms: Any, reports: dict[int, dict[str, Any]]) -> None:
    for key, label in (("lambda2_visibility", "λ2(L_V)"), ("lambda2_network", "λ2(L_N)")):
        steps, values = _series(reports, key)
        if np.isfinite(values).any():
            lam.plot(steps, values, "-", lw=1.4, label=label)
    steps, per_target = _min_target_lambda2(reports)
    if np.isfinite(per_target).any():  # the per-target graphs: k-coverage (sec. 6), bi-nodal (sec. 8)
        lam.plot(steps, per_target, "--", lw=1.4, label="min_j λ2(L_Vj)")
    lam.axhline(0.0, color="grey", lw=0.8)
    lam.set_ylabel("λ2")
    lam.set_title("algebraic connectivity per step")
    if lam.lines[:-1]:
        lam.legend(loc="best", fontsize="small")
    lam.grid(True, alpha=0.3)
    steps, solve = _series(reports, "solve_ms")
    if len(steps):
        ms.bar(steps, np.nan_to_num(solve), width=0.8, color="C2")
    ms.set_xlabel("step")
    ms.set_ylabel("solve time (ms)")
    ms.grid(True, alpha=0.3)


def main(argv: list[str] | None = None) -> int:
    """``swarm plot LOG -o FIG.png [--width PX] [--height PX] [--dpi N]``; exit 2 on a bad
    log, size or output path (one line on stderr)."""
    parser = argparse.ArgumentParser(prog="swarm plot", description="Plot a recorded run.")
    parser.add_argument("log", metavar="LOG")
    parser.add_argument("-o", "--output", required=True, metavar="FIG.png")
    parser.add_argument("--width", type=int, default=1600, help="pixels (default 1600)")
    parser.add_argument("--height", type=int, default=1000, help="pixels (default 1000)")
    parser.add_argument("--dpi", type=int, default=100)
    ns = parser.parse_args(argv)
    try:
        plot_log(ns.log, ns.output, ns.width, ns.height, ns.dpi)
    except (LogError, ValueError) as exc:
        print(f"swarm plot: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"swarm plot: {ns.output}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote {ns.output} ({ns.width}x{ns.height} px)")
    return 0
