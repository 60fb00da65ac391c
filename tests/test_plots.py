"""Plots: exact PNG size for R^2 and R^3 logs, plot_history, one-line LogError for bad logs."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from swarm import protocol as P
from test_recorder import synthetic_step, write_synthetic_log
from worldsim.logtools import LogError
from worldsim.plots import main, plot_history, plot_log, series_from_log
from worldsim.recorder import Recorder


@pytest.fixture(scope="module", params=[2, 3], ids=["R2", "R3"])
def run_log(request, tmp_path_factory) -> tuple[Path, int]:
    path = tmp_path_factory.mktemp(f"plot{request.param}") / "run.mcap"
    write_synthetic_log(path, n=4, m=2, steps=15, dim=request.param)
    return path, request.param


@pytest.mark.parametrize("width, height, dpi", [(1600, 1000, 100), (1234, 777, 96)])
def test_png_has_the_requested_pixel_size(tmp_path, run_log, width, height, dpi):
    path, _ = run_log
    out = tmp_path / "fig.png"
    plot_log(path, out, width_px=width, height_px=height, dpi=dpi)
    image = mpimg.imread(out)
    assert image.shape[:2] == (height, width)
    assert image[..., :3].std() > 0.01  # something was drawn


def test_series_reads_poses_targets_and_reports(run_log):
    path, dim = run_log
    series = series_from_log(path)
    assert series.dim == dim and sorted(series.agents) == [0, 1, 2, 3]
    assert all(len(track) == 15 for track in series.agents.values())
    assert sorted(series.targets) == [0, 1] and len(series.targets[0]) == 15
    assert sorted(series.reports) == list(range(15))
    assert series.reports[3]["lambda2_visibility"] == pytest.approx(0.43)
    assert "synthetic" in series.title


def test_plot_history_without_a_log(tmp_path):
    agents, targets, history = [], [], []
    for k in range(10):
        a, t = synthetic_step(k, 3, 1, 2)
        agents.append(a)
        targets.append(t)
        history.append(P.StepReport(k, k, "optimal", lambda2_visibility=0.1 * k,
                                    solve_ms=1.0, agents=(0, 1, 2), waypoints=a).to_dict())
    out = tmp_path / "hist.png"
    plot_history(history, out, agent_positions=agents, target_positions=targets,
                 width_px=640, height_px=480, dpi=80)
    assert mpimg.imread(out).shape[:2] == (480, 640)


@pytest.mark.parametrize("content, problem", [
    (None, "no such file"), (b"not an mcap file\n", "not an MCAP"), (b"\x89MCAP0\r\n" + b"x" * 40,
                                                                 "truncated")])
def test_missing_or_corrupt_log_is_a_one_line_log_error(tmp_path, content, problem):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogError) as err:
        plot_log(path, tmp_path / "out.png")
    message = str(err.value)
    assert problem in message and str(path) in message and "\n" not in message
    assert not (tmp_path / "out.png").exists()


def test_truncated_log_tells_the_user_to_recover(tmp_path, run_log):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run_log[0].read_bytes()[:6000])
    with pytest.raises(LogError, match="recover"):
        plot_log(cut, tmp_path / "out.png")


def test_log_without_swarm_messages_is_a_log_error(tmp_path):
    path = tmp_path / "empty.mcap"
    with Recorder(path, scenario_text="", scenario_name="s", run="r") as rec:
        rec.record_raw("other/key", b"\x01", 0)
        rec.record_viewer(0, 0, np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(LogError, match="no pose, target or report"):
        plot_log(path, tmp_path / "out.png")


def test_bad_size_is_a_value_error(tmp_path, run_log):
    with pytest.raises(ValueError, match="width_px"):
        plot_log(run_log[0], tmp_path / "x.png", width_px=0)


def test_plot_cli_exit_status(tmp_path, run_log, capsys):
    out = tmp_path / "cli.png"
    assert main([str(run_log[0]), "-o", str(out), "--width", "800", "--height", "500"]) == 0
    assert mpimg.imread(out).shape[:2] == (500, 800)
    assert main([str(tmp_path / "missing.mcap"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err
