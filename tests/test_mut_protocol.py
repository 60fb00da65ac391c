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
