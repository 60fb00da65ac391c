"""[network] edge_connectivity = 2 (issue #13's "optionally add the edges that make it
2-edge-connected, for slack"): the links kept with the spanning tree, the union-find that picks
them (pairs.cover_tree over a pairs.RootedForest), the search across the bridges the Delaunay
links leave, the configuration's checks, and planner runs whose radio network stays
2-edge-connected on every step, measured exactly (every link within q_max removed in turn).
"""

from __future__ import annotations

import collections
import itertools
import re

import numpy as np
import pytest

from coordinator import step_rows
from coordinator.config import NetworkConfig
from coordinator.errors import ConfigError
from coordinator.solvers.pairs import RootedForest, components, cover_tree, pairs_within
from coordinator.step_rows import BRIDGE_SEARCH, Tree
from swarm.errors import ScenarioError
from swarm.run.sim import run_sim
from swarm.scenario import find_scenario, load_scenario


def bridges(n: int, i: np.ndarray, j: np.ndarray) -> int | None:
    """The bridges of the graph (i, j) on n nodes, by removing each edge in turn (None: not
    connected)."""
    if components(n, i, j) != 1:
        return None
    keep = np.ones(i.shape[0], dtype=bool)
    count = 0
    for k in range(i.shape[0]):
        keep[k] = False
        count += components(n, i[keep], j[keep]) != 1
        keep[k] = True
    return count


def link_bridges(x: np.ndarray, q_max: float) -> int | None:
    i, j, _ = pairs_within(x, q_max)
    return bridges(x.shape[0], i, j)


def team(seed: int) -> tuple[np.ndarray, float]:
    """Small teams of every kind the tree search meets: random, with coincident agents, flat
    (a line in R^2, a plane in R^3: no triangulation), on a grid."""
    rng = np.random.default_rng(seed)
    n, d = int(rng.integers(3, 36)), int(rng.integers(2, 4))
    x = rng.normal(size=(n, d)) * rng.uniform(0.1, 1.0)
    kind = seed % 4
    if kind == 1:
        x[1] = x[0]
    elif kind == 2:
        x[:, -1] = 0.0
    elif kind == 3:
        x = np.round(x * 3.0) / 3.0
    return x, float(rng.uniform(0.2, 1.5))


@pytest.mark.parametrize("seed", range(120))
def test_kept_links_are_two_edge_connected_where_the_links_are(seed):
    x, q_max = team(seed)
    n = x.shape[0]
    t = step_rows.max_spanning_tree(x, 0.05, q_max, edge_connectivity=2)
    assert np.all(t.lengths(x) <= q_max)  # links only
    assert np.all(t.i < t.j) and t.size == t.tree_edges
    keys = t.i * n + t.j
    assert np.unique(keys).size == keys.size  # no link kept twice, none of the tree's again
    plain = step_rows.max_spanning_tree(x, 0.05, q_max)
    assert np.array_equal(t.i[:t.size], plain.i) and np.array_equal(t.j[:t.size], plain.j)  # the same tree first
    links = link_bridges(x, q_max)
    if links is None:  # the links do not connect the team: a forest, not promised
        assert not t.spanning
        return
    kept = bridges(n, t.i, t.j)
    assert t.spanning and kept is not None
    assert kept == t.bridges  # the count it reports is exact
    assert t.two_edge == (kept == 0 and n > 2)
    if links == 0:
        assert kept == 0  # where the links allow it, the kept ones are 2-edge-connected


def test_each_kept_link_covers_a_bridge_no_shorter_one_does():
    """A ring of 8 at 0.5 with a chord: the tree is 7 ring links, the one more ring link closes
    the ring; nothing else is kept."""
    angle = 2 * np.pi * np.arange(8) / 8
    x = np.column_stack([np.cos(angle), np.sin(angle)]) * (0.5 / (2 * np.sin(np.pi / 8)))
    t = step_rows.max_spanning_tree(x, 0.05, 0.55, edge_connectivity=2)
    assert t.size == 7 and t.i.size == 8 and t.bridges == 0 and t.two_edge
    assert np.allclose(t.lengths(x), 0.5)


def test_a_bridge_of_the_links_stays_and_is_counted():
    """Two triangles joined by one link: that link is a bridge of every graph of links."""
    tri = np.array([[0.0, 0.0], [0.3, 0.0], [0.15, 0.25]])
    x = np.vstack([tri, tri + [0.8, 0.0]])
    t = step_rows.max_spanning_tree(x, 0.05, 0.55, edge_connectivity=2)
    assert link_bridges(x, 0.55) == 1
    assert t.spanning and t.bridges == 1 and not t.two_edge
    assert bridges(6, t.i, t.j) == 1 and t.i.size == 7  # 5 tree links and one that closes each triangle
    assert step_rows.max_spanning_tree(x, 0.05, 0.55).bridges == -1  # not asked for
    rho = np.full(6, 0.01)
    kept = step_rows.keep_tree(t, x, rho, 0.05, 0.55, edge_connectivity=2)
    assert kept.age == 1 and kept.bridges == 1  # a bridge left is no reason to recompute


def test_a_plain_tree_is_not_reported_two_edge_connected():
    angle = 2 * np.pi * np.arange(8) / 8
    x = np.column_stack([np.cos(angle), np.sin(angle)]) * (0.5 / (2 * np.sin(np.pi / 8)))
    plain = step_rows.max_spanning_tree(x, 0.05, 0.55)
    assert plain.spanning and plain.bridges == -1 and not plain.two_edge


def test_a_covering_link_of_exactly_q_max_is_a_link():
    """A square of side 0.5 with q_max = 0.5: the sides are links (f_N > 0 up to q_max
    inclusive), so the fourth closes the tree's three."""
    x = np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]])
    t = step_rows.max_spanning_tree(x, 0.05, 0.5, edge_connectivity=2)
    assert t.size == 3 and t.i.size == 4 and t.bridges == 0 and t.two_edge
    assert np.all(t.lengths(x) == 0.5)


def test_the_delaunay_links_alone_cover_what_they_can(monkeypatch):
    """Without the search across bridges (BRIDGE_SEARCH = 0) the candidates do it alone: the
    square's fourth side (exactly q_max) and the ring's closing link."""
    monkeypatch.setattr(step_rows, "BRIDGE_SEARCH", 0)
    x = np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]])
    assert step_rows.max_spanning_tree(x, 0.05, 0.5, edge_connectivity=2).bridges == 0
    angle = 2 * np.pi * np.arange(8) / 8
    ring = np.column_stack([np.cos(angle), np.sin(angle)]) * (0.5 / (2 * np.sin(np.pi / 8)))
    assert step_rows.max_spanning_tree(ring, 0.05, 0.55, edge_connectivity=2).bridges == 0


def test_two_agents_are_never_two_edge_connected():
    x = np.array([[0.0, 0.0], [0.1, 0.0]])
    t = step_rows.max_spanning_tree(x, 0.05, 0.5, edge_connectivity=2)
    assert t.spanning and t.bridges == 1 and not t.two_edge
    empty = np.zeros(0, dtype=np.int64)  # nor one: fewer than 3 agents have no two disjoint paths to keep
    assert Tree(n=1, i=empty, j=empty, size=0, bridges=0).spanning
    assert not Tree(n=1, i=empty, j=empty, size=0, bridges=0).two_edge
    assert Tree(n=3, i=np.array([0, 1, 0]), j=np.array([1, 2, 2]), size=2, bridges=0).two_edge


@pytest.mark.parametrize("seed", range(20))
def test_bridges_the_candidates_leave_are_found_among_all_links(seed):
    """No candidates but the tree's own links (links=): every tree edge is a bridge of them, so
    the search across bridges (pairs within q_max) does all the work, BRIDGE_SEARCH at most."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(4, 30))
    x = rng.uniform(0, 1.0, (n, 2))
    q_max = 0.6
    tree = step_rows.max_spanning_tree(x, 0.05, q_max)
    if not tree.spanning:
        pytest.skip("a forest")
    t = step_rows.two_edge_links(tree, x, q_max, links=(tree.i, tree.j))
    assert np.all(t.lengths(x) <= q_max)
    assert bridges(n, t.i, t.j) == t.bridges
    if link_bridges(x, q_max) == 0 and n - 1 <= BRIDGE_SEARCH:
        assert t.bridges == 0


@pytest.mark.parametrize("seed", range(12))
def test_across_is_the_shortest_link_across_the_edge(seed):
    """step_rows._across against brute force: for every tree edge, the shortest pair within
    q_max with one end below the edge and the other in the rest of the component, the edge
    itself left out (on a grid, so that links share ends)."""
    rng = np.random.default_rng(200 + seed)
    n = int(rng.integers(4, 25))
    x = np.round(rng.uniform(0, 1.0, (n, 2)) * 6) / 6 + rng.normal(0, 1e-3, (n, 2))
    q_max = float(rng.uniform(0.3, 0.7))
    tree = step_rows.max_spanning_tree(x, 0.05, q_max)
    forest = RootedForest(n, tree.i, tree.j)
    for e in range(tree.i.size):
        child = tree.i[e] if forest.parent[tree.i[e]] == tree.j[e] else tree.j[e]
        inside = forest.below(int(child))
        best = None
        for a, b in itertools.product(np.flatnonzero(inside), np.flatnonzero(~inside & (forest.comp == forest.comp[child]))):
            d = np.linalg.norm(x[a] - x[b])
            if d <= q_max and {int(a), int(b)} != {int(tree.i[e]), int(tree.j[e])} and (best is None or d < best[0]):
                best = (d, {int(a), int(b)})
        got = step_rows._across(x, forest, e, q_max, tree.i, tree.j)
        assert (got is None) == (best is None)
        if got is not None:
            assert set(got) == best[1]


def test_a_long_line_is_covered_by_the_pairs_within_twice_its_longest_tree_link():
    """60 agents on a line, 0.1 apart, links up to 0.25 (Qhull cannot triangulate a line): the
    tree is the 59 links between neighbours, and the links to the agent after next (0.2, twice
    the longest tree link) cover them all, more tree edges than the bridge search would take."""
    x = np.zeros((60, 2))
    x[:, 0] = 0.1 * np.arange(60)
    assert step_rows.delaunay_links(x) is None
    t = step_rows.max_spanning_tree(x, 0.05, 0.25, edge_connectivity=2)
    assert t.size == 59 > BRIDGE_SEARCH and t.bridges == 0 and t.two_edge
    assert np.allclose(t.lengths(x)[59:], 0.2)


def test_the_bridge_search_stops_after_bridge_search_edges():
    x = np.zeros((BRIDGE_SEARCH + 12, 2))
    x[:, 0] = 0.1 * np.arange(x.shape[0])
    x[1::2, 1] = 0.05  # a zigzag: every agent links to its next two
    tree = Tree(n=x.shape[0], i=np.arange(x.shape[0] - 1), j=np.arange(1, x.shape[0]))
    t = step_rows.two_edge_links(tree, x, 0.25, links=(tree.i, tree.j))
    assert link_bridges(x, 0.25) == 0
    assert t.bridges > 0  # the search gave up: what it reports is what is left
    assert bridges(x.shape[0], t.i, t.j) == t.bridges


@pytest.mark.parametrize("seed", range(15))
def test_rooted_forest_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    x = rng.uniform(0, 1.0, (n, 2))
    tree = step_rows.max_spanning_tree(x, 0.05, float(rng.uniform(0.1, 0.5)))
    f = RootedForest(n, tree.i, tree.j)
    children = collections.defaultdict(list)
    for v in range(n):
        if f.parent[v] >= 0:
            children[f.parent[v]].append(v)
            assert f.depth[v] == f.depth[f.parent[v]] + 1
            e = f.up[v]
            assert {int(tree.i[e]), int(tree.j[e])} == {v, int(f.parent[v])}
        else:
            assert f.parent[v] == -1 and f.depth[v] == 0 and f.up[v] == -1
    assert np.array_equal(np.sort(f.up[f.up >= 0]), np.arange(tree.i.size))  # each edge above one node
    assert np.array_equal(np.sort(f.tin), np.arange(n))
    for v in range(n):
        sub, todo = set(), [v]
        while todo:
            a = todo.pop()
            sub.add(a)
            todo += children[a]
        assert set(np.flatnonzero(f.below(v)).tolist()) == sub and f.size[v] == len(sub)


def test_cover_tree_counts_each_edge_once_and_skips_links_across_components():
    # two paths 0-1-2-3 and 4-5; link 0-3 covers the first's three edges, 1-2 then nothing, 3-4 joins components
    f = RootedForest(6, np.array([0, 1, 2, 4]), np.array([1, 2, 3, 5]))
    covered = np.zeros(4, dtype=bool)
    picked = cover_tree(f, np.array([3, 0, 1]), np.array([4, 3, 2]), covered)
    assert picked.tolist() == [1] and covered.tolist() == [True, True, True, False]
    covered = np.array([False, True, False, False])  # already covered edges are not counted again
    assert cover_tree(f, np.array([1]), np.array([3]), covered).tolist() == [0]
    assert covered.tolist() == [False, True, True, False]
    assert cover_tree(f, np.array([1]), np.array([2]), covered).size == 0
    covered = np.zeros(4, dtype=bool)  # a link from the second component to the first: skipped too
    assert cover_tree(f, np.array([4, 5]), np.array([3, 0]), covered).size == 0 and not covered.any()


def test_cover_tree_goes_on_until_every_edge_is_covered():
    """A path of 4 edges and two links covering 2 each: both are needed (the count of edges left
    ends the loop early only at 0)."""
    f = RootedForest(5, np.array([0, 1, 2, 3]), np.array([1, 2, 3, 4]))
    covered = np.zeros(4, dtype=bool)
    assert cover_tree(f, np.array([0, 2, 1]), np.array([2, 4, 3]), covered).tolist() == [0, 1]
    assert covered.all()


def test_keep_tree_keeps_the_covering_links_and_recomputes_when_asked_otherwise():
    angle = 2 * np.pi * np.arange(8) / 8
    x = np.column_stack([np.cos(angle), np.sin(angle)]) * (0.5 / (2 * np.sin(np.pi / 8)))
    rho = np.full(8, 0.01)
    t = step_rows.keep_tree(None, x, rho, 0.05, 0.55, edge_connectivity=2)
    kept = step_rows.keep_tree(t, x, rho, 0.05, 0.55, edge_connectivity=2)
    assert kept.age == 1 and np.array_equal(kept.i, t.i) and kept.bridges == 0 and kept.size == 7
    plain = step_rows.keep_tree(t, x, rho, 0.05, 0.55, edge_connectivity=1)
    assert plain.bridges == -1 and plain.i.size == 7 and plain.age == 0  # the setting changed: a new tree
    again = step_rows.keep_tree(plain, x, rho, 0.05, 0.55, edge_connectivity=2)
    assert again.bridges == 0 and again.i.size == 8 and again.age == 0  # and back: the covering links again
    cones = step_rows.tree_cones(kept, x, np.full(8, 0.1), 0.55)
    assert cones.i.size == 8 and cones.tree.all()  # every kept link at risk gets its cone
    moved = x.copy()
    moved[0] *= 1.5  # the closing link breaks: recomputed
    assert not kept.holds(moved, 0.55)


def test_configuration_checks():
    with pytest.raises(ConfigError, match="network.edge_connectivity: 2 needs method = 'spanning_tree'"):
        NetworkConfig(0.1, 0.6, "lmi", edge_connectivity=2)
    with pytest.raises(ConfigError, match="network.edge_connectivity: expected 1 or 2, got 3"):
        NetworkConfig(0.1, 0.6, "spanning_tree", edge_connectivity=3)
    with pytest.raises(ConfigError, match="expected 1 or 2, got True"):
        NetworkConfig(0.1, 0.6, "spanning_tree", edge_connectivity=True)
    assert NetworkConfig(0.1, 0.6).edge_connectivity == 1


def relay_text(**swaps: str) -> str:
    """The shipped `relay` scenario's text with some of its settings swapped (by key: edges,
    formulation, count, steps; each setting's own line, not the comments)."""
    text = find_scenario("relay").read_text()
    patterns = {"edges": r"^edge_connectivity = 2$", "formulation": r'^formulation = "socp"$',
                "count": r"count = 24,", "steps": r"^steps = 80$"}
    for key, new in swaps.items():
        text, count = re.subn(patterns[key], lambda _m, new=new: new, text, flags=re.M)
        assert count == 1, key
    return text


def relay_run(tmp_path, edges: int, **swaps: str):
    """The shipped `relay` scenario with network.edge_connectivity = edges."""
    path = tmp_path / f"relay-{edges}.toml"
    path.write_text(relay_text(edges=f"edge_connectivity = {edges}", **swaps))
    result = run_sim(load_scenario(path), progress=False)
    return [np.asarray(r.waypoints) for r in result.reports], result.reports


def test_the_network_stays_two_edge_connected_on_every_step(tmp_path):
    """`relay`: two targets 1.2 apart, links of at most 0.3. With edge_connectivity = 2 the
    network has no bridge on any step (every link within q_max removed in turn) and the
    reports say so; with the tree alone the same run relays through single links."""
    positions, reports = relay_run(tmp_path, 2)
    assert len(positions) == 80
    assert [link_bridges(x, 0.3) for x in positions] == [0] * 80
    assert {r.network_certificate for r in reports} == {"two_edge_connected"}
    assert all(dict(r.guarantees)["connectivity"] and dict(r.guarantees)["separation"] for r in reports)
    covered = [dict(r.guarantees)["coverage"] for r in reports]
    assert True in covered and all(covered[covered.index(True):])  # acquired, then held
    positions, reports = relay_run(tmp_path, 1)
    counts = [link_bridges(x, 0.3) for x in positions]
    assert None not in counts and sum(c > 0 for c in counts) >= 10  # the setting matters
    assert {r.network_certificate for r in reports} == {"spanning_tree"}


def test_the_sdp_interior_point_takes_the_covering_links(tmp_path):
    from coordinator.from_scenario import planner_config
    from coordinator.planner import Planner

    swaps = {"formulation": 'formulation = "sdp"', "count": "count = 14,", "steps": "steps = 8"}
    path = tmp_path / "relay-sdp.toml"
    path.write_text(relay_text(**swaps))
    assert Planner(planner_config(load_scenario(path))).backend(14, 2) == "sdp_ipm"
    positions, reports = relay_run(tmp_path, 2, **swaps)
    assert [link_bridges(x, 0.3) for x in positions] == [0] * len(positions)
    assert {r.network_certificate for r in reports} == {"two_edge_connected"}


@pytest.mark.parametrize("value", ["edge_connectivity = 3", "edge_connectivity = 2.0",
                                   'edge_connectivity = 2\nmethod = "lmi"'])
def test_scenario_field_checks(tmp_path, value):
    path = tmp_path / "bad.toml"
    text = relay_text(edges=value)
    if "lmi" in value:
        text = text.replace('method = "spanning_tree"\n', "")
    path.write_text(text)
    with pytest.raises(ScenarioError, match="network.edge_connectivity") as err:
        load_scenario(path)
    assert str(path) in str(err.value)
