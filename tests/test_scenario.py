"""swarm/scenario.py: valid files parse to the documented fields; broken ones are refused
with a one-line ScenarioError naming the field."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from swarm.errors import ScenarioError
from swarm.scenario import (SCENARIO_DIR, Scenario, find_scenario, load_scenario, parse_scenario,
                            shipped_scenarios)

FULL = """\
name = "full"
description = "every section"
dim = 2
dt = 0.1
steps = 20
seed = 7
formulation = "sdp"
objective = "max_min_coverage"
margin = 1e-3
max_backtracks = 2

[sensing]
standoff = 0.1
tolerance_low = 0.03
tolerance_high = 0.05
gamma = "scale_free"
agent_agent = 1
cutoff = false

[network]
q_min = 0.08
q_max = 0.18

[coverage]
k = [2, 1, 1]
method = "sum_smallest"

[collision]
d_min = 0.02

[agents]
speed = [0.1, 0.2, 0.3]
positions = [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]

[[targets]]
position = [0.5, 0.5]
motion = "waypoints"
waypoints = [[0.6, 0.5], [0.6, 0.6]]
speed = 0.05
loop = true
bounds = [[0.0, 0.0], [1.0, 1.0]]

[[targets]]
position = [0.2, 0.2]
motion = "evasive"
speed = 0.04
flee_radius = 0.3

[[targets]]
position = [0.3, 0.1]
motion = "random_walk"
sigma = 0.01

[solver]
name = "SCS"
options = { max_iters = 500, eps = 1e-6, verbose = false }
"""

MINIMAL = """\
name = "minimal"
dim = 2
dt = 0.1
steps = 5
[sensing]
standoff = 0.1
tolerance = 0.04
[agents]
speed = 0.2
random = { count = 4, center = [0.0, 0.0], sigma = 0.15 }
[[targets]]
position = [0.0, 0.0]
"""


def edit(text: str, old: str, new: str) -> str:
    """Replace `old` (which must occur) by `new`, so a broken case cannot silently be valid."""
    assert old in text, old
    return text.replace(old, new, 1)


BROKEN = [  # (id, text, the field the message must name)
    ("missing name", edit(FULL, 'name = "full"\n', ""), "name"),
    ("missing sensing", edit(MINIMAL, "[sensing]\nstandoff = 0.1\ntolerance = 0.04\n", ""), "sensing"),
    ("missing tolerance", edit(MINIMAL, "tolerance = 0.04\n", ""), "sensing.tolerance"),
    ("dt wrong type", edit(FULL, "dt = 0.1", 'dt = "fast"'), "dt"),
    ("dim 4", edit(FULL, "dim = 2", "dim = 4"), "dim"),
    ("dim float", edit(FULL, "dim = 2", "dim = 2.0"), "dim"),
    ("steps zero", edit(FULL, "steps = 20", "steps = 0"), "steps"),
    ("bool as number", edit(FULL, "standoff = 0.1", "standoff = true"), "sensing.standoff"),
    ("nan", edit(FULL, "dt = 0.1", "dt = nan"), "dt"),
    ("inf", edit(FULL, "d_min = 0.02", "d_min = inf"), "collision.d_min"),
    ("unknown top key", edit(FULL, "seed = 7", "seed = 7\nsteps_max = 3"), "steps_max"),
    ("unknown sensing key", edit(FULL, "cutoff = false", "cutof = false"), "sensing.cutof"),
    ("unknown motion", edit(FULL, '"random_walk"', '"teleport"'), "targets[2].motion"),
    ("param of another motion", edit(FULL, "sigma = 0.01", "sigma = 0.01\nvelocity = [1.0, 0.0]"),
     "targets[2].velocity"),
    ("negative speed", edit(FULL, "speed = [0.1, 0.2, 0.3]", "speed = [0.1, -0.2, 0.3]"), "agents.speed[1]"),
    ("speed list wrong length", edit(FULL, "speed = [0.1, 0.2, 0.3]", "speed = [0.1, 0.2]"), "agents.speed"),
    ("negative target speed", edit(FULL, "speed = 0.04", "speed = -0.04"), "targets[1].speed"),
    ("k > agents", edit(MINIMAL, "[agents]", "[coverage]\nk = 5\n[agents]"), "coverage.k"),
    ("k list entry > agents", edit(FULL, "k = [2, 1, 1]", "k = [2, 4, 1]"), "coverage.k[1]"),
    ("k list wrong length", edit(FULL, "k = [2, 1, 1]", "k = [2, 1]"), "coverage.k"),
    ("k zero", edit(FULL, "k = [2, 1, 1]", "k = 0"), "coverage.k"),
    ("coverage method", edit(FULL, '"sum_smallest"', '"greedy"'), "coverage.method"),
    ("target position wrong length", edit(FULL, "position = [0.3, 0.1]", "position = [0.3, 0.1, 0.0]"),
     "targets[2].position"),
    ("agent position wrong length", edit(FULL, "[0.1, 0.0], [0.0, 0.1]]", "[0.1], [0.0, 0.1]]"),
     "agents.positions[1]"),
    ("agent count vs speeds", edit(FULL, ", [0.0, 0.1]]", "]"), "agents.speed"),
    ("bad TOML", edit(FULL, "dt = 0.1", "dt 0.1"), "line 4"),
    ("bad TOML unterminated", edit(FULL, 'name = "full"', 'name = "full'), "line 1"),
    ("both positions and random",
     edit(FULL, "speed = [0.1, 0.2, 0.3]", "speed = 0.1\nrandom = {count = 3, center = [0.0, 0.0], sigma = 0.1}"),
     "agents.positions"),
    ("neither positions nor random", edit(FULL, "positions = [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]\n", ""),
     "agents.positions"),
    ("random count zero", edit(MINIMAL, "count = 4", "count = 0"), "agents.random.count"),
    ("random unknown key", edit(MINIMAL, "sigma = 0.15", "sigma = 0.15, seed = 3"), "agents.random.seed"),
    ("q_max <= q_min", edit(FULL, "q_max = 0.18", "q_max = 0.08"), "network.q_max"),
    ("q_min missing", edit(FULL, "q_min = 0.08\n", ""), "network.q_min"),
    ("gamma rule", edit(FULL, '"scale_free"', '"exact"'), "sensing.gamma"),
    ("gamma negative", edit(FULL, 'gamma = "scale_free"', "gamma = -2.0"), "sensing.gamma"),
    ("agent_agent out of range", edit(FULL, "agent_agent = 1", "agent_agent = 2"), "sensing.agent_agent"),
    ("tolerance twice", edit(FULL, "tolerance_low = 0.03", "tolerance = 0.04\ntolerance_low = 0.03"),
     "sensing.tolerance"),
    ("cutoff not bool", edit(FULL, "cutoff = false", "cutoff = 0"), "sensing.cutoff"),
    ("formulation", edit(FULL, 'formulation = "sdp"', 'formulation = "lp"'), "formulation"),
    ("objective", edit(FULL, '"max_min_coverage"', '"max_fun"'), "objective"),
    ("seed negative", edit(FULL, "seed = 7", "seed = -1"), "seed"),
    ("no targets", MINIMAL.split("[[targets]]")[0], "targets"),
    ("targets not tables", "targets = [1, 2]\n" + MINIMAL.split("[[targets]]")[0], "targets"),
    ("sensing not a table", edit(MINIMAL, "[sensing]\nstandoff = 0.1\ntolerance = 0.04\n",
                                 "sensing = 3\n"), "sensing"),
    ("waypoints missing", edit(FULL, "waypoints = [[0.6, 0.5], [0.6, 0.6]]\n", ""), "targets[0].waypoints"),
    ("waypoint wrong length", edit(FULL, "[0.6, 0.6]]", "[0.6]]"), "targets[0].waypoints[1]"),
    ("waypoint outside bounds", edit(FULL, "[0.6, 0.6]]", "[0.6, 1.6]]"), "targets[0].waypoints[1]"),
    ("position outside bounds", edit(FULL, "position = [0.5, 0.5]", "position = [1.5, 0.5]"),
     "targets[0].position"),
    ("bounds lo >= hi", edit(FULL, "[[0.0, 0.0], [1.0, 1.0]]", "[[0.0, 1.0], [1.0, 1.0]]"), "targets[0].bounds"),
    ("loop not bool", edit(FULL, "loop = true", 'loop = "yes"'), "targets[0].loop"),
    ("constant_velocity without velocity", edit(MINIMAL, "position = [0.0, 0.0]",
                                               'position = [0.0, 0.0]\nmotion = "constant_velocity"'),
     "targets[0].velocity"),
    ("diverging with velocity and speed",
     edit(MINIMAL, "position = [0.0, 0.0]", 'position = [0.0, 0.0]\nmotion = "diverging"\nspeed = 1.0\n'
                                            "velocity = [1.0, 0.0]"), "targets[0].velocity"),
    ("diverging at the centroid", edit(MINIMAL, "position = [0.0, 0.0]",
                                      'position = [0.0, 0.0]\nmotion = "diverging"\nspeed = 1.0'),
     "targets[0].speed"),
    ("random_walk sigma zero", edit(FULL, "sigma = 0.01", "sigma = 0.0"), "targets[2].sigma"),
    ("solver option nested", edit(FULL, "verbose = false", "verbose = { a = 1 }"), "solver.options.verbose"),
    ("solver name empty", edit(FULL, 'name = "SCS"', 'name = ""'), "solver.name"),
]


@pytest.mark.parametrize("text, field", [c[1:] for c in BROKEN], ids=[c[0] for c in BROKEN])
def test_broken_scenario_is_refused_naming_the_field(text: str, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "bad.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"bad.toml: {field}: "), message
    assert ", got " in message
    assert info.value.field == field


def test_the_broken_table_is_large_and_distinct() -> None:
    assert len(BROKEN) >= 15
    assert len({c[1] for c in BROKEN}) == len(BROKEN)


def test_full_scenario_fields() -> None:
    s = parse_scenario(FULL, "full.toml")
    assert (s.name, s.description, s.dim, s.dt, s.steps, s.seed) == ("full", "every section", 2, 0.1, 20, 7)
    assert (s.formulation, s.objective, s.margin, s.max_backtracks) == ("sdp", "max_min_coverage", 1e-3, 2)
    assert s.sensing.tolerance_low == 0.03 and s.sensing.tolerance_high == 0.05
    assert s.sensing.gamma == "scale_free" and s.sensing.agent_agent == 1.0 and s.sensing.cutoff is False
    assert s.sensing.agent_standoff == 0.1 and s.sensing.agent_tolerance == pytest.approx(0.04)
    assert (s.network.q_min, s.network.q_max) == (0.08, 0.18)
    assert s.coverage.k == (2, 1, 1) and s.coverage.method == "sum_smallest"
    assert s.collision.d_min == 0.02
    assert s.agents.speeds == (0.1, 0.2, 0.3) and s.agents.random is None
    assert s.n_agents == 3 and s.n_targets == 3
    np.testing.assert_array_equal(s.initial_agent_positions(), [[0, 0], [0.1, 0], [0, 0.1]])
    np.testing.assert_array_equal(s.initial_target_positions(), [[0.5, 0.5], [0.2, 0.2], [0.3, 0.1]])
    t0, t1, t2 = s.targets
    assert t0.motion == "waypoints" and t0.waypoints == ((0.6, 0.5), (0.6, 0.6)) and t0.loop
    assert t0.bounds == ((0.0, 0.0), (1.0, 1.0)) and t0.speed == 0.05
    assert t1.motion == "evasive" and t1.flee_radius == 0.3
    assert t2.motion == "random_walk" and t2.sigma == 0.01
    assert s.solver.name == "SCS" and s.solver.options_dict() == {"max_iters": 500, "eps": 1e-6, "verbose": False}
    assert s.source == "full.toml" and s.text == FULL


def test_round_trip_through_the_stored_text_and_pickle() -> None:
    s = parse_scenario(FULL, "full.toml")
    assert parse_scenario(s.text, s.source) == s
    assert pickle.loads(pickle.dumps(s)) == s
    assert s.with_overrides() == s and s.with_overrides(seed=7) == s
    with pytest.raises(AttributeError):
        s.steps = 3  # frozen


def test_defaults() -> None:
    s = parse_scenario(MINIMAL)
    assert (s.seed, s.formulation, s.objective, s.margin, s.max_backtracks) == (
        0, "sdp", "max_lambda2_visibility", 1e-4, 3)
    assert s.network is None and s.coverage is None and s.collision is None
    assert s.sensing.gamma == "paper" and s.sensing.agent_agent == 0.0 and s.sensing.cutoff is True
    assert s.sensing.agent_standoff == 0.1 and s.sensing.agent_tolerance == 0.04
    assert s.targets[0].motion == "static" and math.isinf(s.targets[0].flee_radius)
    assert s.solver.name == "auto" and s.solver.options == ()
    assert s.agents.speeds == (0.2,) * 4 and s.description == "" and s.source == "<string>"


def test_coverage_k_scalar_is_expanded_per_target() -> None:
    text = edit(FULL, "k = [2, 1, 1]", "k = 2")
    assert parse_scenario(text).coverage.k == (2, 2, 2)


def test_random_starts_are_deterministic_per_seed_and_differ_across_seeds() -> None:
    a = parse_scenario(MINIMAL)
    b = parse_scenario(MINIMAL)
    np.testing.assert_array_equal(a.initial_agent_positions(), b.initial_agent_positions())
    c = parse_scenario(edit(MINIMAL, "steps = 5", "steps = 5\nseed = 1"))
    assert not np.array_equal(a.initial_agent_positions(), c.initial_agent_positions())
    assert a.initial_agent_positions().shape == (4, 2)
    overridden = a.with_overrides(seed=1, steps=9)
    assert overridden.agents == c.agents and overridden.seed == 1 and overridden.steps == 9
    expected = 0.15 * np.random.default_rng(1).standard_normal((4, 2))
    np.testing.assert_array_equal(c.initial_agent_positions(), expected)


def test_overrides_are_validated() -> None:
    s = parse_scenario(MINIMAL)
    with pytest.raises(ScenarioError, match="steps"):
        s.with_overrides(steps=0)
    with pytest.raises(ScenarioError, match="seed"):
        s.with_overrides(seed=-3)


def test_diverging_speed_points_away_from_the_centroid() -> None:
    text = edit(MINIMAL, "position = [0.0, 0.0]\n",
                'position = [-1.0, 0.0]\nmotion = "diverging"\nspeed = 0.5\n'
                '[[targets]]\nposition = [1.0, 0.0]\nmotion = "diverging"\nspeed = 0.5\n')
    s = parse_scenario(text)
    assert s.targets[0].velocity == (-0.5, 0.0) and s.targets[1].velocity == (0.5, 0.0)


def test_three_dimensional_scenario() -> None:
    text = (MINIMAL.replace("dim = 2", "dim = 3").replace("[0.0, 0.0]", "[0.0, 0.0, 1.0]"))
    s = parse_scenario(text)
    assert s.initial_agent_positions().shape == (4, 3) and s.targets[0].position == (0.0, 0.0, 1.0)


def test_load_and_find(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(MINIMAL, encoding="utf-8")
    s = load_scenario(path)
    assert isinstance(s, Scenario) and s.source == str(path) and s.name == "minimal"
    assert find_scenario(path) == path
    with pytest.raises(ScenarioError) as info:
        find_scenario(tmp_path / "absent.toml")
    assert "shipped scenario" in str(info.value) and "\n" not in str(info.value)
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(MINIMAL, "dim = 2", "dim = 4"), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"bad\.toml: dim: "):
        load_scenario(bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ScenarioError, match="UTF-8"):
        load_scenario(binary)


def test_shipped_scenarios_are_found_by_name_and_all_parse() -> None:
    assert SCENARIO_DIR.is_dir()
    for name in shipped_scenarios():
        assert find_scenario(name) == SCENARIO_DIR / f"{name}.toml"
        assert find_scenario(f"{name}.toml") == SCENARIO_DIR / f"{name}.toml"
        assert load_scenario(name).n_targets >= 1


def test_error_message_is_one_line_and_truncates_long_values() -> None:
    err = ScenarioError("f.toml", "agents.positions", "a list\nof points", list(range(1000)))
    text = str(err)
    assert "\n" not in text and len(text) < 300 and text.startswith("f.toml: agents.positions: a list of points")
    assert isinstance(err, ValueError)
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == text and again.field == "agents.positions"


def imported_modules(path: Path) -> set[str]:
    """Every module a source file imports (absolute names)."""
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    return names | {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}


def test_scenario_kinematics_errors_are_pure_leaves() -> None:
    root = Path(__file__).resolve().parents[1]
    allowed = {"__future__", "math", "re", "sys", "typing", "tomllib", "dataclasses", "pathlib", "numpy",
               "swarm.errors"}
    for name in ("swarm/scenario_targets.py", "swarm/errors.py"):
        assert imported_modules(root / name) <= allowed, name
    assert imported_modules(root / "swarm/kinematics.py") <= allowed | {"swarm.point"}
    # what an agent process runs: the standard library only (no numpy, issue #17)
    for name in ("swarm/point.py", "swarm/measurement_spec.py", "swarm/errors.py"):
        assert not {m.split(".")[0] for m in imported_modules(root / name)} & {"numpy", "scipy", "cvxpy"}, name
    assert imported_modules(root / "swarm/scenario.py") <= allowed | {"swarm.scenario_targets", "swarm.measurement"}
    # the sensor models: numpy and the band formulas, no process code
    assert imported_modules(root / "swarm/measurement.py") <= allowed | {"swarm.visibility", "swarm.measurement_spec"}
    for name in ("worldsim/motion.py", "worldsim/world.py"):
        mods = imported_modules(root / name)
        assert not {m.split(".")[0] for m in mods} & {"zenoh", "cvxpy", "coordinator"}, name
        assert {m for m in mods if m.startswith("swarm")} <= {"swarm.scenario", "swarm.errors", "swarm.arrays"}, name


def test_network_method_defaults_by_formulation_and_rejects_others(tmp_path) -> None:
    """[network] method: the SDP's LMI and the SOCP's spanning tree by default; anything else
    is a one-line error naming the field."""
    from swarm.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "large-full.toml").read_text().replace('method = "spanning_tree"\n', "")
    for formulation, expected in (("socp", "spanning_tree"), ("sdp", "lmi")):
        path = tmp_path / f"{formulation}.toml"
        path.write_text(text.replace('formulation = "socp"', f'formulation = "{formulation}"'))
        assert load_scenario(path).network.method == expected
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("q_max = 0.6", 'q_max = 0.6\nmethod = "tree"'))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert "network.method" in str(err.value) and "'tree'" in str(err.value) and "\n" not in str(err.value)


ESTIMATION_TABLES = '\n[measurement]\nmodel = "bearing"\nsigma_bearing = 0.03\ndetection = 0.8\n[estimation]\nprocess_noise = 0.01\n'


def test_measurement_and_estimation_tables_parse():
    base = (SCENARIO_DIR / "fig6.toml").read_text()
    sc = parse_scenario(base + ESTIMATION_TABLES, "s.toml")
    assert sc.estimating and sc.measurement.model == "bearing" and sc.measurement.sigma_bearing == 0.03
    assert sc.measurement.detection == 0.8 and sc.estimation.process_noise == 0.01
    assert sc.estimation.initial_sigma == 0.1  # the pinned default
    assert not parse_scenario(base, "s.toml").estimating  # without the tables: targets known


@pytest.mark.parametrize("extra, field", [
    ('\n[measurement]\nmodel = "sonar"\n', "measurement.model"),
    ('\n[measurement]\nmodel = "bearing"\ndetection = 0\n', "measurement.detection"),
    ('\n[measurement]\nmodel = "bearing"\ndetection = 1.5\n', "measurement.detection"),
    ('\n[measurement]\nmodel = "position"\nsigma_position = -1\n', "measurement.sigma_position"),
    ('\n[measurement]\nmodel = "position"\ncolour = 1\n', "measurement.colour"),
    ('\n[estimation]\nprocess_noise = 0.1\n', "measurement"),
    ('\n[measurement]\nmodel = "position"\n[estimation]\nprocess_noise = -0.1\n', "estimation.process_noise"),
])
def test_measurement_and_estimation_errors_name_the_field(extra, field):
    base = (SCENARIO_DIR / "fig6.toml").read_text()
    with pytest.raises(ScenarioError) as err:
        parse_scenario(base + extra, "s.toml")
    assert str(err.value).startswith(f"s.toml: {field}"), str(err.value)
    assert "\n" not in str(err.value)


def test_min_trace_covariance_needs_sensors():
    base = (SCENARIO_DIR / "fig6.toml").read_text().replace('"max_min_coverage"', '"min_trace_covariance"')
    with pytest.raises(ScenarioError, match="needs sensors"):
        parse_scenario(base, "s.toml")
    assert parse_scenario(base + ESTIMATION_TABLES, "s.toml").objective == "min_trace_covariance"


def test_acceleration_noise_is_the_filters_process_model():
    """A static target with acceleration_noise q wanders with the constant-velocity model's
    covariance: per axis, position variance q t^3 / 3 after t seconds; q = 0 leaves it still."""
    from worldsim.world import World
    base = (SCENARIO_DIR / "fig6.toml").read_text()
    text = base.replace('motion = "diverging"\nvelocity = [-0.01, 0.0]', 'motion = "static"\nacceleration_noise = 0.5')
    text = text.replace('motion = "diverging"\nvelocity = [0.01, 0.0]', 'motion = "static"')
    finals = []
    for seed in range(300):
        w = World(parse_scenario(text, "s.toml").with_overrides(seed=seed))
        start = w.targets()
        for _ in range(10):
            w.advance(np.zeros((0, 2)))
        finals.append(w.targets() - start)
        np.testing.assert_array_equal(finals[-1][1], 0.0)  # q = 0: not moved
    var = np.var(np.array(finals)[:, 0, :], axis=0)
    expected = 0.5 * 1.0**3 / 3.0  # t = 10 steps x dt 0.1
    assert np.all(np.abs(var / expected - 1.0) < 0.25), var / expected


def test_coverage_method_defaults_to_sum_smallest_and_stays_on_the_cone_program(tmp_path) -> None:
    """[coverage] without a method: sum_smallest (the same guarantee as the combinations, O(n) per
    target for any k), the sparse cone program; method = "combinations" still asks for eq. 16-17:
    second-order cones for k = 2, a star LMI per target for k = 3."""
    from coordinator.config import CoverageConfig
    from coordinator.errors import ConfigError
    from coordinator.from_scenario import planner_config
    from coordinator.planner import Planner

    text = (SCENARIO_DIR / "large-full.toml").read_text().replace('method = "sum_smallest"\n', "")
    assert 'method = "sum_smallest"' not in text and "k = 2" in text
    path = tmp_path / "k2.toml"
    path.write_text(text)
    sc = load_scenario(path)
    assert sc.coverage.method == "sum_smallest" and CoverageConfig(k=2).method == "sum_smallest"
    assert Planner(planner_config(sc)).backend(150, 3) == "cone"
    path.write_text(text.replace("\nk = 2\n", '\nk = 2\nmethod = "combinations"\n'))
    explicit = load_scenario(path)
    assert explicit.coverage.method == "combinations"
    assert Planner(planner_config(explicit)).backend(150, 3) == "cone"
    path.write_text(text.replace("\nk = 2\n", '\nk = 3\nmethod = "combinations"\n'))
    with pytest.raises(ConfigError) as err:  # 150 agents, C(150, 2) leaves a target: refused in one line
        planner_config(load_scenario(path))
    assert "coverage.method = 'combinations'" in str(err.value) and "\n" not in str(err.value)
