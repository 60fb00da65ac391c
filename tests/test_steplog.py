"""The lockstep log's order (worldsim/steplog.py), case by case: which step a message goes to,
when a step is written, the done clock, the order within a step, and a step ended twice. The
mutation run of the module (docs/testing.md, session 18) found each of these untested.
`written(log)` is the count of steps written so far: the log's own `_open`, the one state that
says when a step went out before the log closes."""

import msgpack
import pytest

from swarm import protocol as P
from test_bus import RUN, _logged, _pose, _report, _state, _waypoint, recorder  # noqa: F401 - the fixture
from worldsim import steplog
from worldsim.steplog import StepLog

START, DT = 1000, 10


def written(log: StepLog) -> int:
    return log._open


def _log(recorder) -> StepLog:  # noqa: F811 - the fixture's name
    return StepLog(recorder, RUN, start_ns=START, dt_ns=DT)


def _garbage(step, name="junk", **extra) -> tuple[str, bytes]:
    """A map on a key that carries no message type, naming `step` (None: no step field)."""
    value = {"x": 1, **extra} if step is None else {"step": step, **extra}
    return f"swarm/{RUN}/{name}", msgpack.packb(value)


def _whole_step(log, k, agents=(0,)):
    for key, data in [*_state(k, START + k * DT), *(_pose(i, k, START + k * DT) for i in agents),
                      *(_waypoint(i, k, START + k * DT) for i in agents), _report(k, START + k * DT, agents)]:
        log.add(key, data)


def test_a_step_is_written_once_its_expected_messages_are_in_and_no_more(recorder):  # noqa: F811
    """The pose, waypoint and report are all that step 0 waits for: with nothing else naming
    it, they write it at once."""
    log = _log(recorder)
    for key, data in [_pose(0, 0, START), _waypoint(0, 0, START), _report(0, START, (0,))]:
        log.add(key, data)
    log.end_step(0, (0,))
    assert written(log) == 1


def test_the_final_poses_alone_are_what_the_wait_for_them_needs(recorder):  # noqa: F811
    log = _log(recorder)
    _whole_step(log, 0)
    log.end_step(0, (0,))
    log.add(*_pose(0, 1, START + DT))  # nothing else names step 1
    assert log.wait_poses(1, (0,), 0.0)


def test_the_next_step_forces_a_waiting_step_out_at_once(recorder):  # noqa: F811
    """Step 0 waits for a late pose; the world ending step 1 writes step 0 then, not at close."""
    log = _log(recorder)
    for key, data in [*_state(0, START), _waypoint(0, 0, START), _report(0, START, (0,))]:
        log.add(key, data)
    log.end_step(0, (0,))
    assert written(log) == 0
    log.end_step(1, (0,))
    assert written(log) == 1
    log.end_step(3, (0,))  # steps 1 and 2 out now, step 3 waits
    assert written(log) == 3


def test_the_last_step_is_written_by_the_done_clock_and_only_a_true_done(recorder):  # noqa: F811
    log = _log(recorder)
    _whole_step(log, 0)
    log.end_step(0, (0,))
    log.add(*_pose(0, 1, START + DT))
    log.end_step(1, (0,), report=False)
    assert written(log) == 1  # the final poses are in, the done clock is not
    for done in (1, "yes", False):  # not a done clock
        log.add(P.clock_key(RUN), msgpack.packb({"step": 1, "t_ns": START + DT, "done": done}))
        assert written(log) == 1, done
    log.add(P.clock_key(RUN), P.Clock(1, START + DT, DT, "lockstep", done=True).encode())
    assert written(log) == 2


@pytest.mark.parametrize("step", [True, 0.5, "1", -1, steplog.LEAD + 1, 50])
def test_a_message_whose_step_is_not_the_next_one_goes_to_the_step_in_progress(recorder, step):  # noqa: F811
    """A step field that is no step (a bool, a float, a string, negative) or one more than LEAD
    steps ahead is logged in the step in progress; the log closes."""
    log = _log(recorder)
    log.add(*_garbage(step))
    log.add(*_garbage(None, "marker"))
    _whole_step(log, 0)
    log.end_step(0, (0,))
    assert written(log) == 1
    log.close()
    assert ([RUN, "junk"], START) in _logged(recorder)


def test_a_pose_up_to_three_steps_ahead_waits_for_its_own_step(recorder):  # noqa: F811
    """Lockstep under load: the world has published state(k + 1) but not yet ended step k in the
    log, nor step k - 1, whose messages are all in; an agent already answers waypoint(k + 1)
    with pose(k + 2). Here k = 3: pose(4) and pose(5) are logged in their own steps, not in
    step 2 (with one step of lead they were: a failover run's log differed from `swarm sim`'s
    in session 19's CI)."""
    assert steplog.LEAD == 3
    log = _log(recorder)
    for k in range(3):
        _whole_step(log, k)
    log.end_step(0, (0,))
    log.end_step(1, (0,))
    assert written(log) == 2  # step 2 is in progress: its end_step has not come
    for key, data in _state(3, START + 3 * DT):
        log.add(key, data)
    log.add(*_waypoint(0, 3, START + 3 * DT))
    log.add(*_pose(0, 4, START + 4 * DT))  # 2 ahead
    log.add(*_pose(0, 5, START + 5 * DT))  # 3 ahead (a lag one step longer)
    log.end_step(2, (0,))
    log.close()
    poses = [t for (key, t) in _logged(recorder) if key == ["0", "pose"]]
    assert poses == [START + k * DT for k in range(6) if k != 3], poses


def test_a_message_for_a_step_already_written_goes_to_the_step_in_progress(recorder):  # noqa: F811
    log = _log(recorder)
    _whole_step(log, 0)
    log.end_step(0, (0,))
    assert written(log) == 1
    log.add(*_garbage(0))  # late: step 0 is out
    log.add(*_state(1, START + DT)[0])
    log.close()
    assert ([RUN, "junk"], START + DT) in _logged(recorder)


def test_a_map_with_keys_that_are_not_strings_still_names_its_step(recorder):  # noqa: F811
    log = _log(recorder)
    log.add(f"swarm/{RUN}/junk", msgpack.packb({1: "x", "step": 1}))  # early: step 0 in progress
    _whole_step(log, 0)
    log.end_step(0, (0,))
    log.add(*_state(1, START + DT)[0])
    log.end_step(1, ())
    log.close()
    assert ([RUN, "junk"], START + DT) in _logged(recorder)


def test_messages_of_one_rank_keep_their_order_of_arrival(recorder):  # noqa: F811
    """Two messages on keys of no type, "b" before "a": logged in that order, not by key."""
    log = _log(recorder)
    log.add(*_garbage(0, "b"))
    log.add(*_garbage(0, "a"))
    _whole_step(log, 0)
    log.end_step(0, (0,))
    log.close()
    names = [topic[-1] for topic, _ in _logged(recorder) if topic[-1] in ("a", "b")]
    assert names == ["b", "a"]


def test_a_step_ended_again_after_it_was_written_records_its_extras_at_its_time(recorder):  # noqa: F811
    log = _log(recorder)
    _whole_step(log, 0)
    _whole_step(log, 1)
    log.end_step(1, (0,))  # writes step 0 (and step 1: complete)
    assert written(log) == 2
    times = []
    log.end_step(0, (0,), extras=times.append)
    assert times == [START]
    log.end_step(1, (0,), extras=times.append)
    assert times == [START, START + DT] and written(log) == 2
