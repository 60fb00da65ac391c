"""swarm/protocol.py's cross-field checks and decoding at their edges (issue #18): every
count that must match (value rows per target id, rows per target, covariance rows per
dimension) in both directions, the exact one-line errors, the lower bounds of the optional
floats, the bounded list of offending keys. What `scripts/mutants.sh swarm/protocol.py` is
aimed at, with test_protocol.py and test_fields.py.
"""

from __future__ import annotations

import pytest

from swarm import protocol as P


def measurement(position, values, ids=(1,), model="bearing"):
    return P.Measurement(agent_id=0, step=0, t_ns=0, position=position, model=model, target_ids=ids, values=values)


def test_measurement_rows_per_target_id_both_ways():
    with pytest.raises(P.ProtocolError, match=r"^Measurement\.values: 1 rows \(one per target id\), got '2 rows'$"):
        measurement((0.0, 0.0), ((0.1,), (0.2,)))
    with pytest.raises(P.ProtocolError, match=r"^Measurement\.values: 2 rows \(one per target id\), got '1 rows'$"):
        measurement((0.0, 0.0), ((0.1,),), ids=(1, 2))
    assert measurement((0.0, 0.0), ((0.1,), (0.2,)), ids=(1, 2)).values == ((0.1,), (0.2,))
    assert measurement((0.0, 0.0), (), ids=()).values == ()  # looked and saw nothing


def test_measurement_row_size_both_ways():
    with pytest.raises(P.ProtocolError, match=r"^Measurement\.values: rows of 2 \(a bearing measurement in R\^3\), got 'rows of 1'$"):
        measurement((0.0, 0.0, 0.0), ((0.1,),))
    with pytest.raises(P.ProtocolError, match=r"^Measurement\.values: rows of 1 \(a bearing measurement in R\^2\), got 'rows of 2'$"):
        measurement((0.0, 0.0), ((0.1, 0.2),))
    assert measurement((0.0, 0.0, 0.0), ((0.1, 0.2),)).values == ((0.1, 0.2),)


def estimates(dim, cov_len, m=1):
    return P.TargetEstimates(step=0, t_ns=0, tracked=(True,) * m, positions=((0.0,) * dim,) * m,
                             velocities=((0.0,) * dim,) * m, covariances=((0.0,) * cov_len,) * m)


@pytest.mark.parametrize("dim,cov_len,want", [(2, 36, 16), (3, 16, 36)])
def test_estimates_covariance_rows_per_dimension_both_ways(dim, cov_len, want):
    for m in (1, 2):
        with pytest.raises(P.ProtocolError, match=rf"^TargetEstimates\.covariances: rows of {want}, got {cov_len}$"):
            estimates(dim, cov_len, m)
    assert len(estimates(dim, want).covariances[0]) == want


@pytest.mark.parametrize("field", ["estimate_error", "trace_covariance", "nees"])
def test_truth_report_optional_floats_are_at_least_zero(field):
    ok = {"estimate_error": (0.0, None), "trace_covariance": (0.0, None), "nees": (0.0, None)}
    assert getattr(P.TruthReport(step=0, t_ns=0, coverage=True, observers=(1, 0), **ok), field) == (0.0, None)
    bad = {**ok, field: (None, -1e-300)}
    with pytest.raises(P.ProtocolError, match=rf"^TruthReport\.{field}\[1\]: a finite float >= 0\.0, got -1e-300$"):
        P.TruthReport(step=0, t_ns=0, coverage=True, observers=(1, 0), **bad)


def test_non_str_keys_are_listed_three_at_most():
    with pytest.raises(P.ProtocolError, match=r"^message\.payload: str keys only, got \[1, 2, 3\]$"):
        P.from_dict({1: "a", 2: "b", 3: "c", 4: "d", "type": "Clock"})
    with pytest.raises(P.ProtocolError, match=r"^message\.payload: str keys only, got \[7\]$"):
        P.from_dict({7: "a", "type": "Clock"})


def raises(match: str, build) -> None:
    with pytest.raises(P.ProtocolError, match=match):
        build()


def test_field_bounds_at_their_edges():
    pose = dict(agent_id=0, step=0, t_ns=0, position=(0.0, 0.0), waypoint_step=-1, speed=1e-300)
    assert P.AgentPose(**pose).waypoint_step == -1  # -1: no waypoint yet; a speed just above 0
    raises(r"^AgentPose\.waypoint_step: an int >= -1, got -2$", lambda: P.AgentPose(**{**pose, "waypoint_step": -2}))
    raises(r"^AgentPose\.speed: a finite float > 0\.0, got 0\.0$", lambda: P.AgentPose(**{**pose, "speed": 0.0}))
    assert P.Clock(step=0, t_ns=0, dt_ns=1, mode="realtime").dt_ns == 1
    raises(r"^Clock\.dt_ns: an int >= 1, got 0$", lambda: P.Clock(step=0, t_ns=0, dt_ns=0, mode="lockstep"))
    report = dict(step=0, t_ns=0, status="optimal")
    ok = P.StepReport(**report, solve_ms=0.0, backtracks=0, min_distance=0.0, dropped=(("bad", 0),))
    assert (ok.solve_ms, ok.backtracks, ok.min_distance, ok.dropped) == (0.0, 0, 0.0, (("bad", 0),))
    raises(r"^StepReport\.solve_ms: a finite float >= 0\.0, got -0\.5$", lambda: P.StepReport(**report, solve_ms=-0.5))
    raises(r"^StepReport\.backtracks: an int >= 0, got -1$", lambda: P.StepReport(**report, backtracks=-1))
    raises(r"^StepReport\.min_distance: a finite float >= 0\.0, got -1e-300$",
           lambda: P.StepReport(**report, min_distance=-1e-300))
    raises(r"^StepReport\.dropped\[0\]: an int >= 0, got -1$", lambda: P.StepReport(**report, dropped=(("bad", -1),)))


def test_defaults_are_the_documented_ones():
    clock = P.Clock(step=0, t_ns=0, dt_ns=1, mode="lockstep")
    assert clock.done is False and P.Waypoint(agent_id=0, step=0, t_ns=0, position=(0.0, 0.0)).hold is False
    r = P.StepReport(step=0, t_ns=0, status="x")
    assert (r.objective, r.lambda2_visibility, r.lambda2_network, r.min_distance, r.data_age_ms) == (None,) * 5
    assert (r.solve_ms, r.backtracks, r.agents, r.waypoints, r.network_certificate) == (0.0, 0, (), (), "")


def test_report_agents_and_waypoints():
    base = dict(step=0, t_ns=0, status="x")
    raises(r"^StepReport\.agents: distinct agent ids, got \(1, 1\)$",
           lambda: P.StepReport(**base, agents=(1, 1), waypoints=((0.0, 0.0), (0.0, 0.0))))
    raises(r"^StepReport\.waypoints: 1 rows \(one per agent\), got '0 rows'$", lambda: P.StepReport(**base, agents=(1,)))
    raises(r"^StepReport\.waypoints: 0 rows \(one per agent\), got '1 rows'$",
           lambda: P.StepReport(**base, waypoints=((0.0, 0.0),)))


def test_decode_refuses_with_one_line_each():
    import msgpack

    clock = {"v": 1, "type": "Clock", "step": 0, "t_ns": 0, "dt_ns": 1, "mode": "lockstep", "done": False}
    assert P.decode(msgpack.packb(clock)) == P.Clock(step=0, t_ns=0, dt_ns=1, mode="lockstep")
    raises(r"^Waypoint\.type: 'Waypoint', got 'Clock'$", lambda: P.decode(msgpack.packb(clock), P.Waypoint))
    raises(r"^Clock\.v: protocol version 1, got 2$", lambda: P.decode(msgpack.packb({**clock, "v": 2})))
    raises(r"^Clock\.done: a value, got 'missing'$",
           lambda: P.decode(msgpack.packb({k: v for k, v in clock.items() if k != "done"})))
    raises(r"^Clock\.x: no such field, got 1$", lambda: P.decode(msgpack.packb({**clock, "x": 1})))
    raises(r"^message\.payload: valid msgpack, got 'ValueError: msgpack ext type 3 is not allowed'$",
           lambda: P.decode(msgpack.packb(msgpack.ExtType(3, b"ab"))))
    raises(r"^message\.payload: at most 1048576 bytes, got '1048577 bytes'$",
           lambda: P.decode(b"\x00" * (P.MAX_MESSAGE_BYTES + 1)))
    raises(r"^message\.payload: bytes, got 'str'$", lambda: P.decode("str"))
    raises(r"^message\.type: one of \(", lambda: P.decode(msgpack.packb({**clock, "type": "Nope"})))
    big = P.MAX_MESSAGE_BYTES
    raises(r"^message\.payload: valid msgpack", lambda: P.decode(b"\xc1" * big))  # exactly the limit: read, and bad


def test_encode_at_exactly_the_size_limit():
    """A report padded (float rows and a status string) to exactly 1 MiB is allowed; one byte
    more is refused. The padding is measured, not hard-coded, so a field added to StepReport
    keeps the test at the edge: a float is 9 bytes, a status of 32..255 characters 2 + chars."""
    floats = 116_465

    def report(chars: int, n: int = floats) -> P.StepReport:
        return P.StepReport(step=0, t_ns=0, status="s" * chars, lambda2_targets=(0.5,) * n)

    fixed = len(report(32, 70_000).encode()) - 9 * 70_000 - 32  # everything but floats and status
    chars = P.MAX_MESSAGE_BYTES - fixed - 9 * floats
    assert 32 <= chars < 255
    assert len(report(chars).encode()) == P.MAX_MESSAGE_BYTES == 1 << 20
    raises(r"^StepReport\.payload: at most 1048576 bytes, got 1048577$", lambda: report(chars + 1).encode())


def test_distinct_target_ids_and_rows_per_target():
    raises(r"^Measurement\.target_ids: distinct target ids, got \(1, 1\)$",
           lambda: measurement((0.0, 0.0), ((0.1,), (0.2,)), ids=(1, 1)))
    one = dict(step=0, t_ns=0, tracked=(True,), positions=((0.0, 0.0),), velocities=((0.0, 0.0),),
               covariances=((0.0,) * 16,))
    for field, rows in (("positions", ((0.0, 0.0),) * 2), ("velocities", ()), ("covariances", ((0.0,) * 16,) * 2)):
        n = len(rows)
        raises(rf"^TargetEstimates\.{field}: 1 rows \(one per target\), got '{n} rows'$",
               lambda f=field, r=rows: P.TargetEstimates(**{**one, f: r}))


def test_range_bearing_in_3d_has_rows_of_three():
    m = measurement((0.0, 0.0, 0.0), ((1.0, 0.1, 0.2),), model="range_bearing")
    assert m.values == ((1.0, 0.1, 0.2),)


def test_decode_refuses_non_str_keys_at_the_unpacker():
    """msgpack's strict_map_key refuses an int key while unpacking (from_dict's own check is for
    maps built in Python)."""
    import msgpack

    raises(r"^message\.payload: valid msgpack, got 'ValueError: ",
           lambda: P.decode(msgpack.packb({1: "a", "type": "Clock"})))
