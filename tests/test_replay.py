"""Replay: timing, rate, topics, loop, offset, pause (fake publish, virtual clock) and the
``swarm replay`` CLI over a real zenoh router on loopback (conftest's ``router``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import python_env
from test_recorder import DT_NS, RUN, write_synthetic_log
from worldsim.logtools import LogError
from worldsim.replay import key_matches, replay

ROOT = Path(__file__).resolve().parents[1]


class VirtualTime:
    """clock/sleep pair: sleeping advances the clock, nothing really waits."""

    def __init__(self) -> None:
        self.now = 100.0

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds > 0
        self.now += seconds


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> tuple[Path, list]:
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    return path, write_synthetic_log(path)


def _run(path, **kwargs):
    vt, got = VirtualTime(), []
    result = replay(lambda k, d: got.append((k, d, vt.now)), path, clock=vt.clock,
                    sleep=vt.sleep, **kwargs)
    return result, got, vt


def test_replays_every_raw_message_in_order_with_recorded_timing(log):
    path, recorded = log
    result, got, _ = _run(path)
    assert [(k, d) for k, d, _ in got] == [(k, d) for k, d, _ in recorded]
    assert result.messages == len(recorded) and result.passes == 1
    t0_wall, t0_log = got[0][2], recorded[0][2]
    for (_, _, wall), (_, _, t_ns) in zip(got, recorded):
        assert wall - t0_wall == pytest.approx((t_ns - t0_log) / 1e9, abs=1e-6)


def test_rate_scales_the_time_axis(log):
    path, recorded = log
    span_s = (recorded[-1][2] - recorded[0][2]) / 1e9
    for rate in (2.0, 0.5):
        result, got, _ = _run(path, rate=rate)
        assert got[-1][2] - got[0][2] == pytest.approx(span_s / rate, rel=1e-6)
        assert [d for _, d, _ in got] == [d for _, d, _ in recorded]


@pytest.mark.parametrize("topics, expect", [
    ([f"swarm/{RUN}/agent/1/pose"], lambda k: k == f"swarm/{RUN}/agent/1/pose"),
    ([f"swarm/{RUN}/agent/*/pose"], lambda k: k.endswith("/pose")),
    (["swarm/**/report", f"swarm/{RUN}/world/targets"],
     lambda k: k.endswith("/report") or k.endswith("/targets")),
    (["swarm/**"], lambda k: True),
])
def test_topics_filter_with_exact_keys_and_wildcards(log, topics, expect):
    path, recorded = log
    _, got, _ = _run(path, topics=topics)
    assert [(k, d) for k, d, _ in got] == [(k, d) for k, d, _ in recorded if expect(k)]


def test_key_matching_is_zenoh_style():
    assert key_matches("a/*/c", "a/b/c") and not key_matches("a/*/c", "a/b/x/c")
    assert key_matches("a/**/c", "a/c") and key_matches("a/**/c", "a/b/x/c")
    assert key_matches("**", "a/b") and not key_matches("a/*", "a")


def test_loop_repeats_until_stopped(log):
    path, recorded = log
    stop, got = threading.Event(), []

    def publish(key: str, data: bytes) -> None:
        got.append(data)
        if len(got) == int(2.5 * len(recorded)):
            stop.set()

    vt = VirtualTime()
    result = replay(publish, path, loop=True, clock=vt.clock, sleep=vt.sleep, stop=stop)
    assert result.passes == 3 and result.messages == len(got) == int(2.5 * len(recorded))
    assert got[:len(recorded)] == got[len(recorded):2 * len(recorded)]


def test_start_offset_skips_the_beginning(log):
    path, recorded = log
    _, got, _ = _run(path, start_offset_s=5 * DT_NS / 1e9)
    origin = recorded[0][2] + 5 * DT_NS
    assert [d for _, d, _ in got] == [d for _, d, t in recorded if t >= origin]


def test_start_paused_waits_before_the_first_message(log):
    path, _ = log
    events, vt = [], VirtualTime()
    replay(lambda k, d: events.append("msg"), path, start_paused=True,
           wait=lambda: events.append("wait"), clock=vt.clock, sleep=vt.sleep)
    assert events[0] == "wait" and events.count("wait") == 1


def test_bad_arguments_and_logs(tmp_path, log):
    with pytest.raises(ValueError, match="rate"):
        replay(lambda k, d: None, log[0], rate=0)
    with pytest.raises(LogError, match="no such file"):
        replay(lambda k, d: None, tmp_path / "missing.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log[0].read_bytes()[:5000])
    with pytest.raises(LogError, match="recover"):
        replay(lambda k, d: None, cut)


# ----------------------------------------------------------------------- real zenoh
@pytest.fixture()
def subscriber(router):
    """Messages (key, bytes, monotonic s) a client session receives on swarm/{RUN}/**."""
    from swarm import transport

    got: list[tuple[str, bytes, float]] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    opts = transport.TransportOptions(connect=(router,))
    with transport.open_session(opts) as session:
        sub = session.declare_subscriber(f"swarm/{RUN}/**", on_sample)
        time.sleep(0.3)  # let the router learn the subscription
        yield got
        sub.undeclare()


def _cli(endpoint: str, log_path: Path, *args: str) -> subprocess.Popen:
    code = "import sys; from worldsim.replay import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, str(log_path), "--connect", endpoint,
                             *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, env=python_env(), text=True)


def _wait_for(got: list, count: int, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        time.sleep(0.02)


def test_cli_replay_over_zenoh_is_byte_identical_in_order_at_rate(router, subscriber, log):
    path, recorded = log
    proc = _cli(router, path, "--rate", "2")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    _wait_for(subscriber, len(recorded))
    assert [(k, d) for k, d, _ in subscriber] == [(k, d) for k, d, _ in recorded]
    span_s = (recorded[-1][2] - recorded[0][2]) / 1e9
    took_s = subscriber[-1][2] - subscriber[0][2]
    assert 0.3 < took_s / span_s < 0.8, (took_s, span_s)  # rate 2: about half
    assert f"replayed {len(recorded)} messages" in out


def test_cli_topics_filter_over_zenoh(router, subscriber, log):
    path, recorded = log
    proc = _cli(router, path, "--rate", "4", "--topics", f"swarm/{RUN}/agent/*/pose")
    assert proc.wait(timeout=60) == 0
    expected = [(k, d) for k, d, _ in recorded if k.endswith("/pose")]
    _wait_for(subscriber, len(expected))
    time.sleep(0.2)
    assert [(k, d) for k, d, _ in subscriber] == expected


def test_cli_loop_repeats_until_sigint(router, subscriber, log):
    path, recorded = log
    proc = _cli(router, path, "--rate", "8", "--loop")
    try:
        _wait_for(subscriber, 2 * len(recorded) + 10, timeout_s=30)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert proc.returncode == 0
    data = [d for _, d, _ in subscriber]
    assert data[:len(recorded)] == data[len(recorded):2 * len(recorded)]


def test_cli_start_paused_waits_for_sigusr1(router, subscriber, log):
    path, recorded = log
    proc = _cli(router, path, "--rate", "8", "--start-paused")
    try:
        line = ""
        while "paused" not in line:
            line = proc.stderr.readline()
            assert line, "replay exited before pausing"
        time.sleep(0.3)
        assert subscriber == []
        os.kill(proc.pid, signal.SIGUSR1)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    _wait_for(subscriber, len(recorded))
    assert len(subscriber) == len(recorded)


def test_cli_bad_log_is_a_one_line_error_exit_2(tmp_path, router):
    proc = _cli(router, tmp_path / "nope.mcap")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "no such file" in err
