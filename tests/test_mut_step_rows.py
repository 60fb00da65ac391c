"""coordinator/step_rows.py beyond the collision rows (issue #18): the caps at the weights'
cliffs, the spanning tree kept for connectivity and the exact connectivity check, each at its
edges and against brute force (all pairs, a union-find, scipy's MST on the dense lengths).
The planner's verify-and-backtrack hides a weakened cap or a wrong certificate from the
planner tests; these are what `scripts/mutants.sh coordinator/step_rows.py` is aimed at.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import minimum_spanning_tree

from coordinator import step_rows
from coordinator.step_rows import CAP_FRACTION, REFRESH_STEPS, Tree


def brute_connected(x: np.ndarray, q_max: float) -> bool:
    """Union-find over every pair within q_max (inclusive)."""
    n = x.shape[0]
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in itertools.combinations(range(n), 2):
        if np.linalg.norm(x[a] - x[b]) <= q_max:
            parent[find(a)] = find(b)
    return len({find(a) for a in range(n)}) <= 1


def line(n: int, gap: float, d: int = 2) -> np.ndarray:
    x = np.zeros((n, d))
    x[:, 0] = gap * np.arange(n)
    return x


# ----------------------------------------------------------------------------- caps


def test_pair_cones_cap_inside_the_limit_or_where_the_pair_is():
    x = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.99995], [3.0, 4.0]])
    i, j = np.array([0, 0, 0]), np.array([1, 2, 3])
    cones = step_rows.pair_cones(x, i, j, 1.0, np.array([True, False, True]))
    np.testing.assert_array_equal(cones.p, x[i] - x[j])
    # 0.5 and 0.99995 are below (1 - 1e-4) * 1 = 0.9999 / above it; 5 is beyond the limit
    assert cones.cap.tolist() == [1.0 - 1e-4, 0.99995, 5.0]
    assert cones.tree.tolist() == [True, False, True] and cones.i.tolist() == [0, 0, 0]
    assert cones.j.tolist() == [1, 2, 3] and CAP_FRACTION == 1e-4


def test_pair_cones_cap_scales_with_the_limit():
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.5]])
    cones = step_rows.pair_cones(x, np.array([0, 0]), np.array([1, 2]), 2.0, np.array([False, False]))
    assert cones.cap.tolist() == [2.0 * (1 - 1e-4), 2.5]


def test_join_cones_keeps_both_in_order_and_none_is_the_other():
    x = line(4, 0.3)
    a = step_rows.pair_cones(x, np.array([0]), np.array([1]), 1.0, np.array([True]))
    b = step_rows.pair_cones(x, np.array([1, 2]), np.array([3, 3]), 2.0, np.array([False, False]))
    assert step_rows.join_cones(None, None) is None
    assert step_rows.join_cones(a, None) is a and step_rows.join_cones(None, b) is b
    ab = step_rows.join_cones(a, b)
    assert ab.i.tolist() == [0, 1, 2] and ab.j.tolist() == [1, 3, 3]
    assert ab.tree.tolist() == [True, False, False]
    np.testing.assert_array_equal(ab.p, np.concatenate([a.p, b.p]))
    np.testing.assert_array_equal(ab.cap, np.concatenate([a.cap, b.cap]))


def test_band_caps_outer_cone_and_inner_row():
    o = np.array([[0.0, 0.0], [10.0, 0.0]])
    x = np.array([[0.1, 0.0], [0.0, 0.06], [10.0, 0.1399999], [10.0, 0.0]])
    capped = np.array([[True, False], [True, False], [False, True], [False, True]])
    caps = step_rows.band_caps(x, o, capped, 0.06, 0.14)
    assert caps.agent.tolist() == [0, 1, 2, 3] and caps.target.tolist() == [0, 0, 1, 1]
    dist = np.array([0.1, 0.06, 0.1399999, 0.0])
    np.testing.assert_allclose(caps.p, x - o[[0, 0, 1, 1]], rtol=0, atol=0)
    # outer: (1 - 1e-4) * 0.14 unless already beyond it
    np.testing.assert_allclose(caps.cap, np.maximum(0.14 * (1 - 1e-4), dist), rtol=1e-15, atol=0)
    assert caps.cap[2] == pytest.approx(0.1399999, rel=1e-15) and caps.cap[0] == pytest.approx(0.139986, rel=1e-12)
    # inner: u . dx >= min((1 + 1e-4) low, dist) - dist (0 for a pair already inside the margin)
    np.testing.assert_allclose(caps.low, np.minimum(0.06 * (1 + 1e-4), dist) - dist, rtol=1e-12, atol=1e-18)
    assert caps.low[0] == pytest.approx(0.060006 - 0.1, rel=1e-12) and caps.low[1] == 0.0
    np.testing.assert_allclose(caps.u[:3], (x[:3] - o[[0, 0, 1]]) / dist[:3, None], rtol=1e-15)
    assert caps.u[3].tolist() == [0.0, 0.0]  # on the target: no direction, not NaN
    assert step_rows.band_caps(x, o, np.zeros((4, 2), dtype=bool), 0.06, 0.14) is None


def test_band_caps_inner_row_is_a_true_lower_bound():
    """The inner row ||p|| + u . dx >= (1 + 1e-4) low keeps the true distance above low."""
    rng = np.random.default_rng(3)
    o = np.zeros((1, 2))
    x = rng.normal(size=(200, 2)) * 0.2
    caps = step_rows.band_caps(x, o, np.ones((200, 1), dtype=bool), 0.06, 0.14)
    dist = np.linalg.norm(x, axis=1)
    for a in range(200):
        dx = rng.normal(size=2) * 0.05
        if caps.u[a] @ dx >= caps.low[a] and dist[a] > 0.06 * (1 + 1e-4):
            assert np.linalg.norm(x[a] + dx) >= 0.06 * (1 + 1e-4) - 1e-15


def test_link_caps_and_lost_links():
    x = line(3, 0.5)
    assert step_rows.link_caps(x, (np.zeros(0, dtype=int), np.zeros(0, dtype=int)), 1.0) is None
    cones = step_rows.link_caps(x, (np.array([0]), np.array([2])), 1.0)
    assert cones.tree.tolist() == [False] and cones.cap.tolist() == [1.0]  # at 1.0 already: where it is
    before = np.array([[0, 0.5, 0.2], [0.5, 0, 0.0], [0.2, 0.0, 0]])
    after = np.array([[0, 0.0, 0.3], [0.0, 0, 0.4], [0.3, 0.4, 0]])
    i, j = step_rows.lost_links(before, after)
    assert i.tolist() == [0] and j.tolist() == [1]  # (1, 2) was not linked; (0, 2) kept
    i, j = step_rows.lost_links(before, np.full((3, 3), -1.0))  # f <= 0: lost
    assert list(zip(i.tolist(), j.tolist())) == [(0, 1), (0, 2)]
    assert step_rows.lost_links(before, before)[0].size == 0


def test_at_risk_are_the_linked_pairs_that_can_pass_q_max():
    x = np.array([[0.0, 0.0], [0.9, 0.0], [1.0, 0.0], [1.2, 0.0], [0.9, 0.95]])
    rho = np.full(5, 0.05)
    pairs = (np.array([0, 0, 0, 0, 1]), np.array([1, 2, 3, 4, 4]))
    i, j = step_rows.at_risk(x, rho, 1.0, pairs)
    # 0-1: 0.9 + 0.1 = 1.0 is not > 1 (cannot pass); 0-2: at q_max exactly, linked, can pass;
    # 0-3: beyond q_max (not linked); 0-4: 1.31 (not linked); 1-4: 0.95 + 0.1 > 1: at risk
    assert list(zip(i.tolist(), j.tolist())) == [(0, 2), (1, 4)]


# ----------------------------------------------------------------------------- the tree


def test_tree_spanning_lengths_holds():
    x = line(4, 0.5)
    t = Tree(n=4, i=np.array([0, 1, 2]), j=np.array([1, 2, 3]))
    assert t.spanning and t.lengths(x).tolist() == [0.5, 0.5, 0.5] and t.age == 0
    assert t.holds(x, 0.5) and not t.holds(x, 0.4999999)
    forest = Tree(n=4, i=np.array([0, 1]), j=np.array([1, 2]))
    assert not forest.spanning and not forest.holds(x, 10.0)
    assert not Tree(n=4, i=np.array([0, 1, 2, 0]), j=np.array([1, 2, 3, 3])).spanning


@pytest.fixture(params=["delaunay", "radius"])
def tree_path(request, monkeypatch):
    """Both ways max_spanning_tree finds its tree: the Delaunay edges (where Qhull triangulates
    the team) and the radius search (delaunay_links None: what a degenerate team takes)."""
    if request.param == "radius":
        monkeypatch.setattr(step_rows, "delaunay_links", lambda x: None)
    return request.param


@pytest.mark.parametrize("seed", range(6))
def test_max_spanning_tree_is_a_minimum_spanning_tree_of_the_links(seed, tree_path):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 30))
    x = rng.uniform(0, 2.0, (n, 2))
    q_max = 1.0
    t = step_rows.max_spanning_tree(x, 0.2, q_max)
    assert np.all(t.i < t.j) and np.all(t.lengths(x) <= q_max)
    dense = np.linalg.norm(x[:, None] - x[None], axis=2)
    links = np.where(dense <= q_max, dense + 1e-9, 0.0)
    np.fill_diagonal(links, 0.0)
    want = minimum_spanning_tree(links)
    assert t.i.size == want.nnz  # spanning iff the links connect the team, else the forest
    assert t.lengths(x).sum() == pytest.approx(want.sum() - 1e-9 * want.nnz, rel=1e-9)
    assert t.spanning == brute_connected(x, q_max)


def test_max_spanning_tree_needs_the_full_radius(tree_path):
    """A chain of links of 0.9 q_max: the radius must double all the way to q_max."""
    x = line(6, 0.9)
    t = step_rows.max_spanning_tree(x, 0.1, 1.0)
    assert t.spanning and sorted(zip(t.i.tolist(), t.j.tolist())) == [(a, a + 1) for a in range(5)]
    x = line(6, 1.0)  # exactly q_max: still linked
    assert step_rows.max_spanning_tree(x, 0.1, 1.0).spanning
    x = line(6, 1.0000001)
    assert step_rows.max_spanning_tree(x, 0.1, 1.0).i.size == 0


def test_max_spanning_tree_dense_team_uses_short_links(tree_path):
    x = line(9, 0.1)  # connected at q_max / 8 already
    t = step_rows.max_spanning_tree(x, 0.1, 1.0)
    assert t.spanning and np.allclose(t.lengths(x), 0.1)


def test_keep_tree_keeps_refreshes_and_ages():
    x, rho = line(4, 0.5), np.full(4, 0.01)
    star = Tree(n=4, i=np.array([0, 0, 0]), j=np.array([1, 2, 3]))  # 0-3 is 1.5: does not hold at 1.0
    assert star.holds(x, 2.0) and not star.holds(x, 1.0)
    assert step_rows.keep_tree(star, x, rho, 0.1, 2.0).i.tolist() == [0, 0, 0]  # relaxed? 1.52 <= 1.9998: kept
    kept = step_rows.keep_tree(star, x, rho, 0.1, 2.0)
    assert kept.age == 1 and kept.n == 4
    new = step_rows.keep_tree(star, x, rho, 0.1, 1.0)  # does not hold: a new tree
    assert new.age == 0 and sorted(zip(new.i.tolist(), new.j.tolist())) == [(0, 1), (1, 2), (2, 3)]
    other = Tree(n=5, i=np.array([0, 1, 2, 3]), j=np.array([1, 2, 3, 4]))  # of another team
    assert step_rows.keep_tree(other, x, rho, 0.1, 1.0).n == 4
    assert step_rows.keep_tree(None, x, rho, 0.1, 1.0).spanning


def test_keep_tree_at_risk_refreshed_after_refresh_steps():
    x, rho = line(3, 0.5), np.full(3, 0.3)
    chain = Tree(n=3, i=np.array([0, 1]), j=np.array([1, 2]))
    far = Tree(n=3, i=np.array([0, 0]), j=np.array([1, 2]), age=REFRESH_STEPS - 1)  # 0-2: 1.0 long
    # links of 0.5 with reach 0.6 can pass q_max = 1.0: not relaxed, so age decides
    young = step_rows.keep_tree(far, x, rho, 0.1, 1.0)
    assert young.i.tolist() == [0, 0] and young.age == REFRESH_STEPS
    old = Tree(n=3, i=far.i, j=far.j, age=REFRESH_STEPS)
    fresh = step_rows.keep_tree(old, x, rho, 0.1, 1.0)
    assert fresh.age == 0 and sorted(zip(fresh.i.tolist(), fresh.j.tolist())) == [(0, 1), (1, 2)]
    # relaxed: every link + reach below (1 - 1e-4) q_max keeps even an old tree
    calm = Tree(n=3, i=chain.i, j=chain.j, age=10 * REFRESH_STEPS)
    assert step_rows.keep_tree(calm, x, np.full(3, 0.2), 0.1, 1.0).age == 10 * REFRESH_STEPS + 1
    # 0.5 + 0.25 + 0.24995 = 0.99995 > 0.9999: at the margin, not relaxed
    edge = step_rows.keep_tree(calm, x, np.array([0.25, 0.24995, 0.25]), 0.1, 1.0)
    assert edge.age == 0


def test_tree_cones_only_the_links_at_risk():
    x, tree = line(4, 0.5), Tree(n=4, i=np.array([0, 1, 2]), j=np.array([1, 2, 3]))
    assert step_rows.tree_cones(tree, x, np.full(4, 0.2), 1.0) is None  # 0.9 <= 0.9999
    rho = np.array([0.2, 0.2, 0.3, 0.3])
    cones = step_rows.tree_cones(tree, x, rho, 1.0)  # 1-2: 1.0, 2-3: 1.1 > 0.9999
    assert cones.i.tolist() == [1, 2] and cones.j.tolist() == [2, 3] and cones.tree.tolist() == [True, True]
    assert cones.cap.tolist() == [1.0 - 1e-4] * 2
    edge = step_rows.tree_cones(tree, x, np.array([0.0, 0.0, 0.0, 0.49990001]), 1.0)  # 0.99990001
    assert edge.i.tolist() == [2]
    assert step_rows.tree_cones(tree, x, np.array([0.0, 0.0, 0.0, 0.4999]), 1.0) is None  # == 0.9999


@pytest.mark.parametrize("seed", range(8))
def test_connected_against_union_find(seed):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 25))
    x = rng.uniform(0, 3.0, (n, 2))
    q_max = float(rng.uniform(0.5, 1.5))
    assert step_rows.connected(x, q_max) == brute_connected(x, q_max)


def test_connected_edges_and_the_tree_certificate():
    x = line(3, 1.0)
    assert step_rows.connected(x, 1.0) and not step_rows.connected(x, 0.999999)
    assert step_rows.connected(np.zeros((1, 2)), 0.1)
    holds = Tree(n=3, i=np.array([0, 1]), j=np.array([1, 2]))
    assert step_rows.connected(x, 1.0, holds)
    # a tree that does not hold falls back to the links (here: connected another way)
    y = np.array([[0.0, 0.0], [0.5, 0.0], [0.25, 0.3]])
    bad = Tree(n=3, i=np.array([0, 0]), j=np.array([1, 2]))
    assert step_rows.connected(y, 0.6, Tree(n=3, i=np.array([1]), j=np.array([2])))
    assert not step_rows.connected(line(3, 2.0), 1.0, bad)
    assert not step_rows.connected(line(3, 2.0), 1.0, Tree(n=2, i=np.array([0]), j=np.array([1])))
    # a tree of another team that holds at x certifies nothing: agent 2 is far
    z = np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]])
    assert not step_rows.connected(z, 1.0, Tree(n=2, i=np.array([0]), j=np.array([1])))


def test_keep_tree_and_tree_cones_margins_scale_with_q_max():
    """The relaxed margin and the risk test are (1 - 1e-4) q_max, at q_max = 2."""
    x = line(3, 1.0)
    chain = Tree(n=3, i=np.array([0, 1]), j=np.array([1, 2]), age=REFRESH_STEPS)
    # 1.0 + 0.45 + 0.5 = 1.95 <= 1.9998: relaxed, kept although old
    assert step_rows.keep_tree(chain, x, np.array([0.45, 0.5, 0.45]), 0.1, 2.0).age == REFRESH_STEPS + 1
    # 1.0 + 0.5 + 0.49995 = 1.99995 > 1.9998: at risk, refreshed
    assert step_rows.keep_tree(chain, x, np.array([0.5, 0.49995, 0.5]), 0.1, 2.0).age == 0
    assert step_rows.tree_cones(chain, x, np.array([0.45, 0.5, 0.45]), 2.0) is None
    cones = step_rows.tree_cones(chain, x, np.array([0.5, 0.49995, 0.0]), 2.0)
    assert cones.i.tolist() == [0] and cones.cap.tolist() == [2.0 * (1 - 1e-4)]


def test_a_tree_of_a_smaller_or_larger_team_is_not_kept_nor_a_certificate():
    x = line(4, 0.5)
    small = Tree(n=3, i=np.array([0, 1]), j=np.array([1, 2]))  # holds on the first three agents
    assert small.holds(x, 1.0)
    kept = step_rows.keep_tree(small, x, np.full(4, 0.01), 0.1, 1.0)
    assert kept.n == 4 and kept.spanning and kept.age == 0
    far = np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]])
    assert not step_rows.connected(far, 1.0, small)  # 3 agents, a tree of 3 that does not hold
    big = Tree(n=4, i=np.array([0, 1, 2]), j=np.array([1, 2, 3]))
    assert not step_rows.connected(far, 1.0, big)  # a tree of 4 is not read on 3 agents
    assert step_rows.connected(line(3, 0.5), 1.0, big)  # the links decide: connected


def test_max_spanning_tree_does_not_stop_at_a_forest(tree_path):
    """Two tight clusters 0.3 apart: at q_max / 8 they are two components; the tree spans them."""
    a = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]])
    x = np.concatenate([a, a + [0.35, 0.0]])
    t = step_rows.max_spanning_tree(x, 0.05, 1.0)
    assert t.spanning and t.lengths(x).max() == pytest.approx(0.3, rel=1e-12)


def test_max_spanning_tree_of_a_wide_team_doubles_to_q_max(tree_path):
    """q_max = 100, links of 90: the radius 12.5 doubles to 100 and ends (a schedule that does
    not reach q_max never ends)."""
    t = step_rows.max_spanning_tree(line(5, 90.0), 5.0, 100.0)
    assert t.spanning and t.lengths(line(5, 90.0)).tolist() == [90.0] * 4


def test_relaxed_and_at_risk_at_their_exact_edges():
    x = line(3, 0.5)
    a = 0.9999 - 0.5  # exact: 0.5 + a == 0.9999 == (1 - 1e-4) * 1.0
    assert 0.5 + a + 0.0 == (1.0 - CAP_FRACTION) * 1.0
    old = Tree(n=3, i=np.array([0, 1]), j=np.array([1, 2]), age=REFRESH_STEPS)
    assert step_rows.keep_tree(old, x, np.array([a, 0.0, 0.0]), 0.1, 1.0).age == REFRESH_STEPS + 1  # <=: relaxed
    # at_risk: a linked pair that cannot reach q_max is not kept
    i, j = step_rows.at_risk(x, np.full(3, 0.1), 1.0, (np.array([0, 0]), np.array([1, 2])))
    assert list(zip(i.tolist(), j.tolist())) == [(0, 2)]  # 0-1: 0.7 < 1; 0-2: 1.0 + 0.2 > 1


def test_a_tree_of_a_smaller_team_is_no_certificate():
    x = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [9.0, 0.0]])
    chain = Tree(n=3, i=np.array([0, 1]), j=np.array([1, 2]))
    assert chain.holds(x, 1.0) and not step_rows.connected(x, 1.0, chain)


def dense_msf_length(x: np.ndarray, q_max: float) -> tuple[int, float]:
    """(edges, total length) of a minimum spanning forest of the links within q_max, dense."""
    dense = np.linalg.norm(x[:, None] - x[None], axis=2)
    links = np.where(dense <= q_max, dense + 1e-9, 0.0)
    np.fill_diagonal(links, 0.0)
    want = minimum_spanning_tree(links)
    return want.nnz, float(want.sum() - 1e-9 * want.nnz)


@pytest.mark.parametrize("d,seed", [(2, s) for s in range(4)] + [(3, s) for s in range(4)])
def test_delaunay_tree_is_a_minimum_spanning_tree_of_the_links(d, seed):
    """The tree from the Delaunay edges (a team Qhull triangulates) against the dense minimum
    spanning tree of every link, in R^2 and R^3; the edges are few (<= 3n in R^2)."""
    from coordinator.solvers.pairs import delaunay_links

    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(d + 2, 60))
    x = rng.normal(0.0, 0.3, (n, d))
    links = delaunay_links(x)
    assert links is not None and np.all(links[0] < links[1])
    if d == 2:
        assert links[0].size <= 3 * n
    q_max = 0.8
    t = step_rows.max_spanning_tree(x, 0.1, q_max)
    edges, length = dense_msf_length(x, q_max)
    assert t.i.size == edges and t.lengths(x).sum() == pytest.approx(length, rel=1e-9)


def test_delaunay_links_leave_degenerate_teams_to_the_radius_search():
    from coordinator.solvers.pairs import delaunay_links

    assert delaunay_links(line(6, 0.5)) is None  # on a line
    assert delaunay_links(np.zeros((3, 2))) is None  # fewer than d + 2
    x = np.random.default_rng(1).uniform(0, 1, (10, 2))
    assert delaunay_links(x) is not None
    x[3] = x[4]  # coincident agents: Qhull leaves one out
    assert delaunay_links(x) is None
    t = step_rows.max_spanning_tree(x, 0.1, 2.0)  # the radius search keeps both
    assert t.spanning and t.lengths(x).min() == 0.0
    flat = np.concatenate([np.random.default_rng(2).uniform(0, 1, (8, 2)), np.zeros((8, 1))], axis=1)
    assert delaunay_links(flat) is None  # a plane in R^3
    assert step_rows.max_spanning_tree(flat, 0.1, 2.0).spanning


def test_a_team_in_two_clusters_beyond_q_max_gets_the_forest():
    """Delaunay edges that do not span within q_max fall through to the radius search: the
    same forest (two trees), not a tree through a link longer than q_max."""
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 0.2, (8, 2))
    x = np.concatenate([a, a + [5.0, 0.0]])
    t = step_rows.max_spanning_tree(x, 0.1, 1.0)
    assert not t.spanning and t.i.size == 14 and t.lengths(x).max() <= 1.0


def test_radius_search_lists_the_fewest_pairs(monkeypatch):
    """The radius search starts at q_max / 8 and doubles only until the pairs connect the team:
    a dense team never lists its pairs within q_max."""
    monkeypatch.setattr(step_rows, "delaunay_links", lambda x: None)
    radii = []
    real = step_rows.pairs_within
    monkeypatch.setattr(step_rows, "pairs_within", lambda x, r: radii.append(r) or real(x, r))
    step_rows.max_spanning_tree(line(9, 0.1), 0.1, 1.0)
    assert radii == [0.125]
    radii.clear()
    step_rows.max_spanning_tree(line(6, 0.9), 0.1, 1.0)
    assert radii == [0.125, 0.25, 0.5, 1.0]
    radii.clear()
    step_rows.max_spanning_tree(line(5, 90.0), 5.0, 100.0)
    assert radii == [12.5, 25.0, 50.0, 100.0]


def test_a_team_qhull_triangulates_takes_the_delaunay_tree(monkeypatch):
    """No radius search where the Delaunay edges within q_max span the team, also when the
    longest tree link is exactly q_max; the tree is the minimum spanning tree."""
    def no_search(x, r):
        raise AssertionError("the radius search ran")

    monkeypatch.setattr(step_rows, "pairs_within", no_search)
    rng = np.random.default_rng(11)
    x = rng.uniform(0, 1.0, (40, 2))
    t = step_rows.max_spanning_tree(x, 0.1, 2.0)
    edges, length = dense_msf_length(x, 2.0)
    assert t.spanning and t.lengths(x).sum() == pytest.approx(length, rel=1e-12)
    a = np.array([[0.0, 0.0], [-0.3, 0.4], [-0.3, -0.4]])  # two triangles whose closest pair is 1.0 apart, exactly
    x = np.concatenate([a, a * [-1.0, 1.0] + [1.0, 0.0]])
    t = step_rows.max_spanning_tree(x, 0.1, 1.0)
    assert t.spanning and t.lengths(x).max() == 1.0


def test_delaunay_links_need_d_plus_two_agents():
    """Fewer than d + 2 agents: None (the radius search); d + 2 in general position: the edges."""
    from coordinator.solvers.pairs import delaunay_links

    tri = np.array([[0.0, 0.0], [1.0, 0.1], [0.2, 1.0]])
    assert delaunay_links(tri) is None
    four = np.concatenate([tri, [[1.0, 1.0]]])
    links = delaunay_links(four)
    assert links is not None and 5 <= links[0].size <= 6 and np.all(links[0] < links[1])
    tet = np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.0, 0.1], [0.1, 0.2, 1.0]])
    assert delaunay_links(tet) is None
    five = np.concatenate([tet, [[1.0, 1.0, 1.0]]])
    links = delaunay_links(five)
    assert links is not None and links[0].size >= 9
