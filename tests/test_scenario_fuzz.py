"""Scenario values fuzzed, not only scenario shapes (issue #18).

Hypothesis draws extreme values into a small scenario: 0, tiny (5e-324, 1e-300), huge (1e300,
1e20), negative, inf and nan, coincident points and a target far outside every band, one to
three fields at a time. Every draw either runs `swarm sim` for two steps cleanly (no numpy
warning, no error) or is refused by the scenario file's validation in one line that names a
field the draw changed. (Before: a target at 1e300 ran into numpy overflow warnings and
ended in `StepReport.lambda2_visibility_linear: a finite float, got nan`, a message naming
an internal field, not the user's mistake.)
"""

from __future__ import annotations

import math
import os
import warnings

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from swarm.errors import ScenarioError  # noqa: E402
from swarm.run.sim import run_sim  # noqa: E402
from swarm.scenario import parse_scenario  # noqa: E402

BASE = {
    "": {"name": "fuzz", "dim": 2, "dt": 0.1, "steps": 2, "formulation": "sdp",
         "objective": "max_lambda2_visibility", "margin": 1e-4},
    "sensing": {"standoff": 0.1, "tolerance": 0.04, "gamma": "paper", "agent_agent": 0.0},
    "network": {"q_min": 0.08, "q_max": 0.3},
    "collision": {"d_min": 0.01},
    "agents": {"speed": 0.1, "positions": [[0.0, 0.0], [0.1, 0.02], [0.05, 0.1]]},
    "targets": [{"position": [0.05, 0.05], "motion": "constant_velocity", "velocity": [0.01, 0.0]},
                {"position": [0.1, 0.1]}],
}

SPECIAL = [0.0, -0.0, 5e-324, 1e-300, 1e-12, 1e-7, 1e7, 1e20, 1e300, -1e300, -1.0, -1e-12,
           math.inf, -math.inf, math.nan]
numbers = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True),
                    st.floats(-10.0, 10.0))
big = st.sampled_from([1e5, 1e6, 1e7, 1e20, 1e300, -1e300, math.inf, math.nan])


def _point(values):
    return st.lists(values, min_size=2, max_size=2)


SCALARS = [("", "dt"), ("", "margin"), ("sensing", "standoff"), ("sensing", "tolerance"),
           ("sensing", "gamma"), ("sensing", "agent_agent"), ("network", "q_min"), ("network", "q_max"),
           ("collision", "d_min"), ("agents", "speed")]


@st.composite
def changes(draw):
    """1-3 (table, key, value) changes; table 'targets[j]' for a target's keys."""
    out = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["scalar", "scalar", "agent_point", "agents_coincident", "target_point",
                                     "target_far", "target_on_agent", "velocity", "formulation"]))
        if kind == "scalar":
            table, key = draw(st.sampled_from(SCALARS))
            out.append((table, key, draw(numbers)))
        elif kind == "agent_point":
            pts = [list(p) for p in BASE["agents"]["positions"]]
            pts[draw(st.integers(0, 2))] = draw(_point(st.one_of(numbers, big)))
            out.append(("agents", "positions", pts))
        elif kind == "agents_coincident":
            p = draw(_point(st.one_of(st.floats(-1, 1), big)))
            out.append(("agents", "positions", [p, list(p), list(p)]))
        elif kind == "target_point":
            out.append((f"targets[{draw(st.integers(0, 1))}]", "position", draw(_point(st.one_of(numbers, big)))))
        elif kind == "target_far":  # far outside every band, on one axis or both
            far = draw(big)
            out.append((f"targets[{draw(st.integers(0, 1))}]", "position", [far, draw(st.sampled_from([0.0, far]))]))
        elif kind == "target_on_agent":
            out.append(("targets[1]", "position", list(BASE["agents"]["positions"][0])))
        elif kind == "velocity":
            out.append(("targets[0]", "velocity", draw(_point(st.one_of(numbers, big)))))
        else:
            f = draw(st.sampled_from(["sdp", "socp"]))
            out.append(("", "formulation", f))
            out.append(("", "objective", "max_lambda2_visibility" if f == "sdp" else "max_min_coverage"))
    return out


def _toml_value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    return repr(v)


def scenario_text(chg) -> str:
    tables = {k: (dict(v) if isinstance(v, dict) else [dict(t) for t in v]) for k, v in BASE.items()}
    for table, key, value in chg:
        if table.startswith("targets["):
            tables["targets"][int(table[8:-1])][key] = value
        else:
            tables[table][key] = value
    lines = [f"{k} = {_toml_value(v)}" for k, v in tables[""].items()]
    for name in ("sensing", "network", "collision", "agents"):
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in tables[name].items()]
    for t in tables["targets"]:
        lines.append("[[targets]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in t.items()]
    return "\n".join(lines) + "\n"


def _changed_fields(chg) -> set[str]:
    """Dotted fields the draw changed, and the table each lives in."""
    out = set()
    for table, key, _ in chg:
        field = f"{table}.{key}" if table else key
        out |= {field, table} if table else {field}
    return out


def _names_a_changed_field(field: str, changed: set[str]) -> bool:
    # targets[j].position[1] names targets[j].position; q_max's check may name q_min's table
    return any(field == c or field.startswith(c + "[") or field.startswith(c + ".") for c in changed)


# SWARM_FUZZ_EXAMPLES=2000 for a deeper, randomised run (the default run: 150 fixed draws, ~4 s)
EXAMPLES = int(os.environ.get("SWARM_FUZZ_EXAMPLES", "150"))


@settings(max_examples=EXAMPLES, deadline=None, derandomize="SWARM_FUZZ_EXAMPLES" not in os.environ,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(changes())
def test_extreme_values_run_cleanly_or_name_the_field(chg):
    text = scenario_text(chg)
    try:
        sc = parse_scenario(text, "fuzz.toml")
    except ScenarioError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith("fuzz.toml: ")
        assert _names_a_changed_field(exc.field, _changed_fields(chg)), (message, chg)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy overflow and invalid-value warnings fail the draw
        result = run_sim(sc, progress=False)
    assert len(result.reports) == sc.steps


def test_a_target_at_1e300_names_the_target():
    text = scenario_text([("targets[0]", "position", [1e300, 0.0])])
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "fuzz.toml")
    assert err.value.field == "targets[0].position[0]"
    assert "\n" not in str(err.value)


def test_a_target_far_outside_every_band_runs_cleanly():
    text = scenario_text([("targets[0]", "position", [1e5, -1e5])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = run_sim(parse_scenario(text, "fuzz.toml"), progress=False)
    assert len(result.reports) == 2
