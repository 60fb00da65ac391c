"""worldsim/replay.py's key matching (issue #18): topic_filter over every pattern given
(any of them), a generator read once and the predicate called many times, None as
everything, and no pattern a one-line error. swarm.bus.key_matches itself is tested in
test_log_records.py and test_bus.py. What `scripts/mutants.sh worldsim/replay.py` is aimed at.
"""

from __future__ import annotations

import pytest

from worldsim.replay import topic_filter

KEYS = ["swarm/r/agent/1/pose", "swarm/r/agent/2/pose", "swarm/r/world/clock", "swarm/r/world/targets",
        "swarm/r/coordinator/report", "other/r/agent/1/pose"]


def test_any_pattern_matches():
    wanted = topic_filter(["swarm/r/agent/2/pose", "swarm/r/world/clock"])
    assert [k for k in KEYS if wanted(k)] == ["swarm/r/agent/2/pose", "swarm/r/world/clock"]
    last = topic_filter(["nothing/here", "swarm/r/coordinator/report"])  # the last pattern counts too
    assert [k for k in KEYS if last(k)] == ["swarm/r/coordinator/report"]
    assert not any(topic_filter(["nothing/here"])(k) for k in KEYS)


def test_wildcards_through_key_matches():
    assert [k for k in KEYS if topic_filter(["swarm/r/agent/*/pose"])(k)] == KEYS[:2]
    assert [k for k in KEYS if topic_filter(["swarm/**"])(k)] == KEYS[:5]
    assert [k for k in KEYS if topic_filter(["**/pose"])(k)] == [KEYS[0], KEYS[1], KEYS[5]]


def test_a_generator_is_read_once_and_the_filter_kept():
    wanted = topic_filter(p for p in ["swarm/r/world/clock", "swarm/r/agent/1/pose"])
    for _ in range(3):
        assert [k for k in KEYS if wanted(k)] == ["swarm/r/agent/1/pose", "swarm/r/world/clock"]


def test_none_is_everything_and_no_pattern_an_error():
    everything = topic_filter(None)
    assert all(everything(k) for k in KEYS + ["", "x"])
    with pytest.raises(ValueError, match=r"^topics: expected at least one key or pattern, got none$"):
        topic_filter([])
    with pytest.raises(ValueError, match="^topics"):
        topic_filter(iter(()))
