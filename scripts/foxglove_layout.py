"""Writes docs/foxglove-layout.json, the Foxglove layout for a swarmtrack log or live view
(foxglove-sdk's layout builder): the 3D panel with /scene in the world frame, and plots of
lambda2_V and lambda2_N, the observers per target, and the solve time, from /report.

    python scripts/foxglove_layout.py [OUT]
"""

from __future__ import annotations

import sys
from pathlib import Path

import foxglove.layouts as L

OUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"


def plot(title: str, *series: tuple[str, str]) -> L.PlotPanel:
    return L.PlotPanel(title=title, config=L.PlotConfig(show_legend=True, paths=[
        L.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")
        for path, label in series]))


def layout() -> L.Layout:
    scene = L.ThreeDeePanel(title="scene", config=L.ThreeDeeConfig(
        follow_tf="world", topics={"/scene": L.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plots = L.SplitContainer(direction="column", items=[
        L.SplitItem(content=plot("lambda2", ("/report.lambda2_visibility", "lambda2_V"),
                                 ("/report.lambda2_network", "lambda2_N"))),
        L.SplitItem(content=plot("observers per target", ("/report.observers[:]", "observers"))),
        L.SplitItem(content=plot("solve time (ms)", ("/report.solve_ms", "solve_ms"))),
    ])
    return L.Layout(content=L.SplitContainer(direction="row", items=[
        L.SplitItem(proportion=2, content=scene), L.SplitItem(proportion=1, content=plots)]))


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    out.write_text(layout().to_json() + "\n")
    print(out)
