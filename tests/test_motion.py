"""worldsim/motion.py and worldsim/world.py: each motion model's behaviour, bounds, clock,
determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.scenario import TargetSpec, parse_scenario
from worldsim.motion import MOTIONS, StepContext, make_motion, reflect
from worldsim.world import World

HEADER = """\
name = "motion"
dim = 2
dt = 0.1
steps = 50
seed = {seed}
[sensing]
standoff = 0.1
tolerance = 0.04
[agents]
speed = 0.2
random = {{ count = 3, center = [0.0, 0.0], sigma = 0.1 }}
"""


def world(targets: str, seed: int = 0) -> World:
    return World(parse_scenario(HEADER.format(seed=seed) + targets))


def run(w: World, agents: np.ndarray, steps: int) -> list[np.ndarray]:
    out = [w.targets()]
    for _ in range(steps):
        out.append(w.advance(agents))
    return out


def ctx(agents=np.zeros((0, 2)), dt: float = 0.1) -> StepContext:
    return StepContext(index=0, k=0, dt=dt, targets=np.zeros((1, 2)), agents=agents,
                       rng=np.random.default_rng(0))


def test_registry_holds_every_scenario_motion() -> None:
    from swarm.scenario import MOTIONS as NAMES

    assert set(MOTIONS) == set(NAMES)
    with pytest.raises(ValueError, match="motion"):
        make_motion(TargetSpec(position=(0.0, 0.0), motion="teleport"))


def test_static_stays() -> None:
    w = world('[[targets]]\nposition = [0.3, 0.4]\n')
    traj = run(w, np.zeros((3, 2)), 5)
    assert all(np.array_equal(p, [[0.3, 0.4]]) for p in traj)


def test_constant_velocity() -> None:
    w = world('[[targets]]\nposition = [0.0, 0.0]\nmotion = "constant_velocity"\nvelocity = [1.0, -2.0]\n')
    traj = run(w, np.zeros((3, 2)), 10)
    np.testing.assert_allclose(traj[-1], [[1.0, -2.0]], atol=1e-12)


def test_evasive_increases_the_distance_to_the_nearest_agent() -> None:
    w = world('[[targets]]\nposition = [0.2, 0.1]\nmotion = "evasive"\nspeed = 0.3\n')
    agents = np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 0.5]])
    traj = run(w, agents, 10)
    nearest = [np.min(np.linalg.norm(agents - p[0], axis=1)) for p in traj]
    assert all(b > a for a, b in zip(nearest, nearest[1:]))
    step = np.linalg.norm(traj[1][0] - traj[0][0])
    assert step == pytest.approx(0.3 * 0.1)
    direction = (traj[1][0] - traj[0][0]) / step
    np.testing.assert_allclose(direction, np.array([0.2, 0.1]) / np.hypot(0.2, 0.1))


def test_evasive_outside_flee_radius_holds_and_flees_when_close() -> None:
    spec = TargetSpec(position=(0.0, 0.0), motion="evasive", speed=1.0, flee_radius=0.5)
    model = make_motion(spec)
    far = model.step(np.array([0.0, 0.0]), ctx(agents=np.array([[1.0, 0.0]])))
    assert np.array_equal(far, [0.0, 0.0])
    near = model.step(np.array([0.0, 0.0]), ctx(agents=np.array([[0.4, 0.0]])))
    np.testing.assert_allclose(near, [-0.1, 0.0])
    assert np.array_equal(model.step(np.array([0.0, 0.0]), ctx()), [0.0, 0.0])  # no agents


def test_diverging_increases_pairwise_distance() -> None:
    targets = "".join(
        f'[[targets]]\nposition = {p}\nmotion = "diverging"\nspeed = 0.1\n'
        for p in ("[0.0, 0.0]", "[0.2, 0.0]", "[0.1, 0.2]"))
    w = world(targets)
    traj = run(w, np.zeros((3, 2)), 10)

    def pairwise(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)[np.triu_indices(len(p), 1)]

    dists = [pairwise(p) for p in traj]
    assert all(np.all(b > a) for a, b in zip(dists, dists[1:]))


def test_diverging_with_opposite_velocities() -> None:
    w = world('[[targets]]\nposition = [0.0, 0.0]\nmotion = "diverging"\nvelocity = [-0.5, 0.0]\n'
              '[[targets]]\nposition = [0.1, 0.0]\nmotion = "diverging"\nvelocity = [0.5, 0.0]\n')
    traj = run(w, np.zeros((3, 2)), 4)
    gaps = [p[1, 0] - p[0, 0] for p in traj]
    np.testing.assert_allclose(gaps, [0.1, 0.2, 0.3, 0.4, 0.5])


def test_waypoints_are_reached_in_order_then_the_target_stops() -> None:
    w = world('[[targets]]\nposition = [0.0, 0.0]\nmotion = "waypoints"\nspeed = 1.0\n'
              'waypoints = [[0.25, 0.0], [0.25, 0.35]]\n')
    traj = run(w, np.zeros((3, 2)), 12)
    np.testing.assert_allclose(traj[2][0], [0.2, 0.0])
    np.testing.assert_allclose(traj[3][0], [0.25, 0.05], atol=1e-12)  # spends the leftover on the next leg
    assert np.array_equal(traj[6][0], [0.25, 0.35])  # exactly on the last waypoint
    assert all(np.array_equal(p[0], [0.25, 0.35]) for p in traj[6:])
    steps = [np.linalg.norm(b - a) for a, b in zip(traj, traj[1:])]
    assert max(steps) <= 0.1 + 1e-12


def test_waypoints_loop_returns_to_the_first() -> None:
    spec = TargetSpec(position=(0.0, 0.0), motion="waypoints", speed=1.0,
                      waypoints=((1.0, 0.0), (0.0, 0.0)), loop=True)
    model = make_motion(spec)
    p, seen = np.array([0.0, 0.0]), []
    for _ in range(40):
        p = model.step(p, ctx(dt=0.25))
        seen.append(p.copy())
    assert any(np.allclose(s, [1.0, 0.0]) for s in seen[:4])
    assert np.allclose(seen[7], [0.0, 0.0]) and np.allclose(seen[11], [1.0, 0.0])


def test_random_walk_increments_have_sigma_sqrt_dt() -> None:
    spec = TargetSpec(position=(0.0, 0.0), motion="random_walk", sigma=0.5)
    model = make_motion(spec)
    rng = np.random.default_rng(3)
    c = StepContext(index=0, k=0, dt=0.04, targets=np.zeros((1, 2)), agents=np.zeros((0, 2)), rng=rng)
    incs = np.array([model.step(np.zeros(2), c) for _ in range(4000)])
    assert np.std(incs) == pytest.approx(0.5 * 0.2, rel=0.05)
    assert abs(np.mean(incs)) < 0.01


@pytest.mark.parametrize("motion", [
    'motion = "constant_velocity"\nvelocity = [0.7, -0.3]',
    'motion = "random_walk"\nsigma = 1.0',
    'motion = "evasive"\nspeed = 0.9',
    'motion = "diverging"\nvelocity = [1.3, 0.4]',
])
def test_bounds_are_respected(motion: str) -> None:
    w = world(f'[[targets]]\nposition = [0.5, 0.5]\n{motion}\nbounds = [[0.0, 0.2], [1.0, 0.8]]\n')
    agents = np.array([[0.45, 0.45], [0.6, 0.6], [0.0, 0.0]])
    for p in run(w, agents, 200):
        assert np.all(p >= [0.0, 0.2]) and np.all(p <= [1.0, 0.8])


def test_constant_velocity_bounces_off_a_wall() -> None:
    w = world('[[targets]]\nposition = [0.5, 0.5]\nmotion = "constant_velocity"\nvelocity = [2.0, 0.0]\n'
              'bounds = [[0.0, 0.0], [1.0, 1.0]]\n')
    traj = run(w, np.zeros((3, 2)), 5)
    xs = [round(float(p[0, 0]), 9) for p in traj]
    assert xs == [0.5, 0.7, 0.9, 0.9, 0.7, 0.5]


@settings(max_examples=200, deadline=None)
@given(st.floats(-50, 50), st.floats(-3, 3), st.floats(0.01, 5))
def test_reflect_stays_inside_and_keeps_inside_points_exact(x: float, lo: float, width: float) -> None:
    lo_a, hi_a = np.array([lo]), np.array([lo + width])
    folded, _ = reflect(np.array([x]), lo_a, hi_a)
    assert lo_a[0] <= folded[0] <= hi_a[0]
    if lo <= x <= lo + width:
        assert folded[0] == x


TRACK = ('[[targets]]\nposition = [0.0, 0.0]\nmotion = "random_walk"\nsigma = 0.2\n'
         '[[targets]]\nposition = [0.3, 0.0]\nmotion = "evasive"\nspeed = 0.1\n'
         '[[targets]]\nposition = [0.0, 0.3]\nmotion = "waypoints"\nspeed = 0.1\nwaypoints = [[1.0, 1.0]]\n')


def test_world_is_deterministic_bit_for_bit_and_seed_dependent() -> None:
    agents = np.array([[0.1, 0.1], [0.2, -0.1], [0.0, 0.0]])
    a, b = run(world(TRACK, seed=4), agents, 30), run(world(TRACK, seed=4), agents, 30)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = run(world(TRACK, seed=5), agents, 30)
    assert not np.array_equal(a[-1][0], c[-1][0])  # the random walk changed
    assert np.array_equal(a[-1][2], c[-1][2])  # the waypoint follower did not


def test_world_clock_and_copies() -> None:
    w = world(TRACK)
    assert (w.step, w.time_ns, w.n_targets) == (0, 0, 3)
    t = w.targets()
    t[0, 0] = 99.0
    assert w.targets()[0, 0] == 0.0
    out = w.advance(np.zeros((3, 2)))
    out[1, 1] = 42.0
    assert w.targets()[1, 1] != 42.0
    w.advance(np.zeros((0, 2)))
    assert (w.step, w.time_ns) == (2, 200_000_000)
    assert w.targets().shape == (3, 2)


@pytest.mark.parametrize("agents", [np.zeros((3, 3)), np.full((2, 2), np.nan), [[0.0, "x"]]])
def test_world_rejects_bad_agent_positions(agents) -> None:
    with pytest.raises(ValueError, match="^agent_positions: "):
        world(TRACK).advance(agents)
