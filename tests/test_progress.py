"""The progress line (swarm/run/progress.py): a step that runs long shows how long it has run,
the line is quiet where stderr is not a terminal, and the ticker ends with the bar. Pure code:
a fake clock, stderr captured."""

from __future__ import annotations

import threading

from swarm.run import progress
from swarm.run.progress import Progress


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _bar(capsys, clock, total=3, enabled=True):
    bar = Progress(total, "run", enabled=enabled, clock=clock, ticker=False)
    capsys.readouterr()
    return bar


def test_a_long_step_shows_its_time_so_far(capsys):
    clock = Clock()
    bar = _bar(capsys, clock)
    clock.now += 1.0
    bar.tick()
    assert capsys.readouterr().err == ""  # under LONG_STEP_S: nothing new to say
    clock.now += 74.0
    bar.tick()
    err = capsys.readouterr().err
    assert "step 1: 75 s so far" in err and "0/3" in err
    bar.update(1, "optimal")
    err = capsys.readouterr().err
    assert "1/3" in err and "optimal" in err and "so far" not in err
    clock.now += progress.LONG_STEP_S + 0.5
    bar.tick()
    assert "step 2: 2 s so far" in capsys.readouterr().err  # counted from the end of step 1


def test_the_running_note_survives_the_followers_redraws(capsys):
    """swarm up redraws every 0.1 s with the same count: a long step stays on the line."""
    clock = Clock()
    bar = _bar(capsys, clock)
    bar.update(1)
    clock.now += 30.0
    bar.update(1)
    assert "step 2: 30 s so far" in capsys.readouterr().err


def test_no_running_note_after_the_last_step(capsys):
    clock = Clock()
    bar = _bar(capsys, clock, total=2)
    bar.update(2, "optimal")
    capsys.readouterr()
    clock.now += 60.0
    bar.tick()
    assert capsys.readouterr().err == ""


def test_quiet_when_not_a_terminal(capsys):
    clock = Clock()
    bar = Progress(3, "run", enabled=False, clock=clock)
    assert bar._ticker is None  # no thread either
    clock.now += 60.0
    bar.tick()
    bar.update(1)
    bar.close()
    assert capsys.readouterr().err == ""


def test_the_ticker_draws_a_long_step_and_ends_with_close(capsys, monkeypatch):
    monkeypatch.setattr(progress, "TICK_S", 0.01)
    clock = Clock()
    drawn = threading.Event()
    bar = Progress(3, "run", enabled=True, clock=clock)
    original = bar._draw

    def spy(now):
        original(now)
        drawn.set()

    monkeypatch.setattr(bar, "_draw", spy)
    clock.now += 10.0
    assert drawn.wait(5.0)
    bar.close()
    assert not bar._ticker.is_alive()
    assert "step 1: 10 s so far" in capsys.readouterr().err
    drawn.clear()
    bar.tick()  # closed: nothing more
    assert not drawn.is_set()


def test_swarm_sim_closes_the_bar_when_a_step_raises(monkeypatch):
    """The ticker must not draw over the error a failed run prints (swarm/run/sim.py _run)."""
    import pytest

    from swarm.run import sim
    from swarm.scenario import load_scenario

    closed = []

    class Recorded(Progress):
        def close(self) -> None:
            closed.append(self)
            super().close()

    real = sim._Swarm.step
    calls = []

    def step(self, k):
        calls.append(k)
        if k == 1:
            raise RuntimeError("a step that fails")
        return real(self, k)

    monkeypatch.setattr(sim, "Progress", Recorded)
    monkeypatch.setattr(sim._Swarm, "step", step)
    with pytest.raises(RuntimeError, match="a step that fails"):
        sim.run_sim(load_scenario("fig7").with_overrides(steps=3), progress=True)
    assert calls == [0, 1] and len(closed) == 1 and not closed[0]._ticker.is_alive()
