"""Paper-style figures of a run (the kind of the paper's Fig. 3/4/6/7).

One PNG, exactly ``width_px`` x ``height_px``: on the left the trajectories (agents solid,
targets dashed; a circle marks the start, a dot the end; 3-D axes for R^3 runs), on the
right λ2(L_V) and λ2(L_N) over the steps and, below, the solve time per step (ms).

``plot_log`` reads a recorder log's raw bus channels (poses, target states, step reports,
decoded with ``swarm.protocol``); ``plot_history`` draws the same figure from in-process
data. Matplotlib's object API with the Agg canvas: no pyplot, no global backend switch.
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
    elif isinstance(message, protocol.StepReport):
        series.reports[message.step] = message.to_dict()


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
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
    three_d = series.dim == 3
    traj = fig.add_subplot(grid[:, 0], projection="3d" if three_d else None)
    _draw_tracks(traj, series, three_d)
    lam = fig.add_subplot(grid[0, 1])
    ms = fig.add_subplot(grid[1, 1], sharex=lam)
    _draw_reports(lam, ms, series.reports)
    if series.title:
        fig.suptitle(series.title)
    fig.savefig(os.fspath(out_png), dpi=dpi, format="png")
    width, height = fig.canvas.get_width_height()
    if (width, height) != (width_px, height_px):  # matplotlib truncates fractional inches
        log.warning("figure is %dx%d px, %dx%d requested", width, height, width_px, height_px)


def _draw_tracks(ax: Any, series: RunSeries, three_d: bool) -> None:
    colors = [f"C{k % 10}" for k in range(max(len(series.agents), 1))]
    for color, (agent_id, track) in zip(colors, sorted(series.agents.items())):
        _track(ax, np.asarray(track), color, "-", f"agent {agent_id}")
    for j, track in sorted(series.targets.items()):
        _track(ax, np.asarray(track), "k", "--", "targets" if j == 0 else None)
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
