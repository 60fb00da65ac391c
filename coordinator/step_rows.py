"""The pair parts of the planner's StepData from positions, sparse (coordinator.solvers.pairs:
a k-d tree, never n x n): collision rows, link caps, band caps and the spanning tree kept for
connectivity. Pure numpy/scipy.

Collision (section 7): ||x_i - x_j|| is convex, so u . D with u = p / ||p|| bounds the change
of the distance from below: ||p|| + u . (dx_i - dx_j) >= d_min keeps the TRUE distance >= d_min
(coincident agents get consistent virtual directions). Caps at the weights' cliffs (see
coordinator.planner): ||p + dx_i - dx_j|| <= cap is exact; a capped pair stays linked.
Spanning tree (DESIGN §4): if every link of a spanning tree of the current links stays within
q_max, the network is connected after the step and lambda2(L_N) > 0 by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from coordinator.solvers.data import BandCaps, PairCones, PairRows
from coordinator.solvers.outcome import OFF
from coordinator.solvers.pairs import (RootedForest, components, cover_tree, delaunay_links, meeting_pairs, pairs_within,
                                      spanning_tree)

# A capped pair ends strictly inside its limit, with room for the solver's tolerance; a pair
# already closer to the limit than that is capped where it is (dx = 0 stays feasible).
CAP_FRACTION = 1e-4
# A spanning tree with links at risk is recomputed after this many steps (a new maximum
# spanning tree costs a Delaunay triangulation of the team: 38 ms at 10,000 agents).
REFRESH_STEPS = 10
# Relative room when a row or cone is judged out of a solve's reach (rows_within_reach).
REACH_ROOM = 1e-6
NO_PAIRS = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
# network.edge_connectivity = 2: the bridges left by the Delaunay links are looked for among all
# the links within q_max (a k-d tree query from the smaller side) for at most this many of them.
BRIDGE_SEARCH = 32


def collision_rows(x: np.ndarray, rho: np.ndarray, d_min: float, push: bool) -> PairRows:
    """Rows for the pairs that can meet within one step; push (separation being acquired):
    pairs closer than d_min get a soft row asking for d_min - distance more, weighted so it
    dominates the coverage objective (w_sep = 10 / d_min)."""
    n, d = x.shape
    i, j, dist = meeting_pairs(x, rho, d_min)
    p = x[i] - x[j]
    u = np.divide(p, dist[:, None], out=np.zeros_like(p), where=dist[:, None] > 0.0)
    same = np.flatnonzero(dist == 0.0)
    if same.size:  # any unit vector is a subgradient at p = 0
        u[same] = virtual_directions(n, d, i[same], j[same])
    rhs = np.minimum(d_min, dist) - dist
    soft = np.where(dist < d_min, d_min - dist, OFF) if push else None
    return PairRows(i=i, j=j, u=u, rhs=rhs, push=soft, w_sep=10.0 / d_min if push else 0.0)


def rows_within_reach(rows: PairRows | None, rho: np.ndarray) -> PairRows | None:
    """The collision rows this solve's step bounds can break. The rows are made once a step, for
    the full bounds; a solve on a smaller scale (the trust region, the fallback ladder) reaches
    fewer: u . (dx_i - dx_j) >= -(rho_i + rho_j) in the step cones, so a row with -rhs >= rho_i
    + rho_j holds for every step there (REACH_ROOM: the backends keep ||dx_i|| within rho_i to
    far better than that). Exact: the program without them has the same optimum. Pairs with a
    soft row (separation being acquired) are kept. On the 1000-agent bench run the trust region
    settles at 1/8 of the full bound, and 2,200 of 12,000 rows are left."""
    if rows is None or not rows.size:
        return rows
    keep = -rows.rhs < (rho[rows.i] + rho[rows.j]) * (1.0 + REACH_ROOM)
    if rows.push is not None:
        keep |= rows.push > 0.5 * OFF
    if keep.all():
        return rows
    push = None if rows.push is None else rows.push[keep]
    return replace(rows, i=rows.i[keep], j=rows.j[keep], u=rows.u[keep], rhs=rows.rhs[keep], push=push)


def cones_within_reach(cones: PairCones | None, rho: np.ndarray) -> PairCones | None:
    """The pair cones this solve's step bounds can break: ||p + dx_i - dx_j|| <= ||p|| + rho_i +
    rho_j, so a cone with ||p|| + (rho_i + rho_j) (1 + REACH_ROOM) <= cap holds for every step
    (rows_within_reach). None when none is left."""
    if cones is None or not cones.size:
        return cones
    keep = np.linalg.norm(cones.p, axis=1) + (rho[cones.i] + rho[cones.j]) * (1.0 + REACH_ROOM) > cones.cap
    if keep.all():
        return cones
    if not keep.any():
        return None
    return PairCones(i=cones.i[keep], j=cones.j[keep], p=cones.p[keep], cap=cones.cap[keep], tree=cones.tree[keep])


def virtual_directions(n: int, d: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(P, d) unit vectors for coincident pairs, as if agent a sat on a tiny circle at angle
    2 pi a / n (first two axes): consistent for any number of agents on one point."""
    angle = 2.0 * np.pi * np.arange(n) / max(n, 1)
    ring = np.zeros((n, d))
    ring[:, 0], ring[:, 1] = np.cos(angle), np.sin(angle)
    v = ring[i] - ring[j]
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def pair_cones(x: np.ndarray, i: np.ndarray, j: np.ndarray, limit: float, tree: np.ndarray) -> PairCones:
    """||x_i - x_j + dx_i - dx_j|| <= max((1 - CAP_FRACTION) limit, ||x_i - x_j||)."""
    p = x[i] - x[j]
    cap = np.maximum((1.0 - CAP_FRACTION) * limit, np.linalg.norm(p, axis=1))
    return PairCones(i=i, j=j, p=p, cap=cap, tree=tree)


def join_cones(a: PairCones | None, b: PairCones | None) -> PairCones | None:
    if a is None or b is None:
        return a if b is None else b
    return PairCones(*(np.concatenate([u, v]) for u, v in zip((a.i, a.j, a.p, a.cap, a.tree),
                                                                (b.i, b.j, b.p, b.cap, b.tree))))


def band_caps(x: np.ndarray, o: np.ndarray, capped: np.ndarray, low: float, high: float) -> BandCaps | None:
    """Caps on the agent-target pairs `capped` ((n, m) bool) inside low <= ||x_a - o_j|| <= high."""
    agent, target = np.nonzero(capped)
    if agent.size == 0:
        return None
    p = x[agent] - o[target]
    dist = np.linalg.norm(p, axis=1)
    u = np.zeros_like(p)
    np.divide(p, dist[:, None], out=u, where=dist[:, None] > 0.0)
    cap = np.maximum((1.0 - CAP_FRACTION) * high, dist)
    inner = np.minimum((1.0 + CAP_FRACTION) * low, dist) - dist
    return BandCaps(agent=agent, target=target, p=p, u=u, cap=cap, low=inner)


@dataclass(frozen=True)
class Tree:
    """The kept links: a spanning tree (a forest where the links do not connect the team) of
    the radio links, its first `size` edges (i, j), i < j, over n agents; after them, for
    network.edge_connectivity = 2, the links that cover its edges (2-edge-connected where the
    links allow; `bridges` tree edges are left uncovered)."""

    n: int
    i: np.ndarray
    j: np.ndarray
    age: int = 0  # steps since it was computed
    size: int = -1  # the spanning tree's edges (-1: all of i, j)
    bridges: int = -1  # tree edges no kept link covers (-1: not asked for)

    @property
    def tree_edges(self) -> int:
        return self.i.shape[0] if self.size < 0 else self.size

    @property
    def spanning(self) -> bool:
        return self.tree_edges == self.n - 1

    @property
    def two_edge(self) -> bool:
        """Whether the kept links are 2-edge-connected (no link's loss disconnects them)."""
        return self.spanning and self.bridges == 0 and self.n > 2

    def lengths(self, x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(x[self.i] - x[self.j], axis=1)

    def holds(self, x: np.ndarray, q_max: float) -> bool:
        """Every kept link within range at x: the tree connects every agent, lambda2(L_N) > 0
        (and with 2-edge-connected links, the loss of any one link leaves it connected)."""
        return self.spanning and bool(np.all(self.lengths(x) <= q_max))


def max_spanning_tree(x: np.ndarray, q_min: float, q_max: float, edge_connectivity: int = 1) -> Tree:
    """A maximum spanning tree of f_N over the links within q_max: the Euclidean minimum
    spanning tree (f_N falls with the length). Its links are no longer than the bottleneck
    distance, so the pairs within a radius r already hold it once they connect the team: the
    radius starts at q_max / 8 and doubles up to q_max (a dense team never lists all its
    links: at 10,000 agents those within q_max are ~10^6). Where Qhull triangulates the team,
    the tree is taken from the Delaunay edges (pairs.delaunay_links) instead, when they span.
    edge_connectivity = 2: with the links that cover its edges (two_edge_links)."""
    n, r = x.shape[0], q_max / 8.0
    links = delaunay_links(x)
    tree = None
    if links is not None:
        i, j = links
        dist = np.linalg.norm(x[i] - x[j], axis=1)
        within = dist <= q_max
        i, j, dist = i[within], j[within], dist[within]
        pick = spanning_tree(n, i, j, dist)
        if pick.size == n - 1:  # a forest here: the radius search below decides
            tree = Tree(n=n, i=i[pick], j=j[pick])
    if tree is None:
        while True:
            i, j, dist = pairs_within(x, r)
            if r >= q_max or components(n, i, j) == 1:
                break
            r = min(q_max, 2.0 * r)
        pick = spanning_tree(n, i, j, dist)
        tree = Tree(n=n, i=i[pick], j=j[pick])
    return two_edge_links(tree, x, q_max, links) if edge_connectivity == 2 else tree


def two_edge_links(tree: Tree, x: np.ndarray, q_max: float, links=None) -> Tree:
    """The tree with links (within q_max) that cover its edges, so that the kept links are
    2-edge-connected where the links allow it. The Delaunay links within q_max are tried
    shortest first (pairs.cover_tree: each picked link covers a tree edge no shorter one
    does), or where Qhull cannot triangulate the team the pairs within twice the tree's longest
    link; a tree edge they leave uncovered is a bridge of their graph, and is looked for among
    all the links within q_max, the shortest one across it (BRIDGE_SEARCH of them at most).
    Where no link crosses, the edge stays a bridge (`bridges` counts them)."""
    n = tree.n
    ti, tj = tree.i[:tree.tree_edges], tree.j[:tree.tree_edges]
    forest = RootedForest(n, ti, tj)
    covered = np.zeros(ti.shape[0], dtype=bool)
    extra = [NO_PAIRS]
    links = delaunay_links(x) if links is None else links
    if links is None and ti.size:  # no triangulation: the pairs within twice the longest tree link
        i, j, _ = pairs_within(x, min(q_max, 2.0 * float(np.linalg.norm(x[ti] - x[tj], axis=1).max())))
        links = i, j
    if links is not None:
        i, j = links
        dist = np.linalg.norm(x[i] - x[j], axis=1)
        on_tree = np.isin(i * n + j, ti * n + tj)
        keep = (dist <= q_max) & ~on_tree
        i, j, dist = i[keep], j[keep], dist[keep]
        order = np.argsort(dist, kind="stable")
        picked = order[cover_tree(forest, i[order], j[order], covered)]
        extra.append((i[picked], j[picked]))
    open_edges = np.flatnonzero(~covered)
    for e in open_edges[:BRIDGE_SEARCH]:
        if not covered[e]:
            link = _across(x, forest, int(e), q_max, ti, tj)
            if link is not None:
                a, b = np.array([link[0]]), np.array([link[1]])
                cover_tree(forest, a, b, covered)
                extra.append((a, b))
    ei = np.concatenate([p[0] for p in extra]).astype(np.int64)
    ej = np.concatenate([p[1] for p in extra]).astype(np.int64)
    lo, hi = np.minimum(ei, ej), np.maximum(ei, ej)
    return Tree(n=n, i=np.concatenate([ti, lo]), j=np.concatenate([tj, hi]), age=tree.age,
                size=ti.shape[0], bridges=int((~covered).sum()))


def _across(x: np.ndarray, forest: RootedForest, e: int, q_max: float, ti: np.ndarray, tj: np.ndarray):
    """The shortest link within q_max across tree edge e (between the subtree below it and the
    rest of its component), other than e itself, or None."""
    child = int(ti[e]) if forest.parent[ti[e]] == tj[e] else int(tj[e])
    inside = forest.below(child)
    rest = (forest.comp == forest.comp[child]) & ~inside
    a, b = np.flatnonzero(inside), np.flatnonzero(rest)  # never empty: e's ends are one on each side
    pairs = cKDTree(x[a]).sparse_distance_matrix(cKDTree(x[b]), q_max, output_type="ndarray")
    pa, pb, dist = a[pairs["i"]], b[pairs["j"]], pairs["v"]
    other = ~(((pa == ti[e]) & (pb == tj[e])) | ((pa == tj[e]) & (pb == ti[e])))
    if not other.any():
        return None
    k = np.flatnonzero(other)[np.argmin(dist[other])]
    return int(pa[k]), int(pb[k])


def keep_tree(old: Tree | None, x: np.ndarray, rho: np.ndarray, q_min: float, q_max: float,
              edge_connectivity: int = 1) -> Tree:
    """The kept links for this step: the last ones while they span and hold at x, and either
    none of them can reach q_max within one step (they constrain nothing) or they are younger
    than REFRESH_STEPS; else a new maximum spanning tree of the current links (the most slack),
    with its covering links for edge_connectivity = 2. A kept tree is as good a certificate as
    a new one: only the slack differs."""
    if old is not None and old.n == x.shape[0] and old.holds(x, q_max) and (old.bridges >= 0) == (edge_connectivity == 2):
        relaxed = np.all(old.lengths(x) + rho[old.i] + rho[old.j] <= (1.0 - CAP_FRACTION) * q_max)
        if relaxed or old.age < REFRESH_STEPS:
            return replace(old, age=old.age + 1)
    return max_spanning_tree(x, q_min, q_max, edge_connectivity)


def tree_cones(tree: Tree, x: np.ndarray, rho: np.ndarray, q_max: float) -> PairCones | None:
    """Cones on the kept links that can reach q_max within one step (the others cannot break)."""
    length = tree.lengths(x)
    risk = length + rho[tree.i] + rho[tree.j] > (1.0 - CAP_FRACTION) * q_max
    if not np.any(risk):
        return None
    return pair_cones(x, tree.i[risk], tree.j[risk], q_max, np.ones(int(risk.sum()), dtype=bool))


def connected(x: np.ndarray, q_max: float, tree: Tree | None = None) -> bool:
    """lambda2(L_N) > 0 at x, exactly: the tree's certificate where it holds, else the
    connected components of the links within q_max."""
    if tree is not None and tree.n == x.shape[0] and tree.holds(x, q_max):
        return True
    i, j, _ = pairs_within(x, q_max)
    return components(x.shape[0], i, j) == 1


def link_caps(x: np.ndarray, capped: tuple[np.ndarray, np.ndarray], q_max: float) -> PairCones | None:
    """Cones on the capped links (i, j) (the LMI method's caps at the q_max cliff)."""
    i, j = capped
    if i.size == 0:
        return None
    return pair_cones(x, i, j, q_max, np.zeros(i.size, dtype=bool))


def lost_links(f_before: np.ndarray, f_after: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(i, j), i < j: linked before (f_N > 0, dense (n, n), the LMI method) and not after."""
    i, j = np.nonzero(np.triu((f_before > 0.0) & (f_after <= 0.0), 1))
    return i, j


def at_risk(x: np.ndarray, rho: np.ndarray, q_max: float, pairs: tuple[np.ndarray, np.ndarray]):
    """The pairs (i, j) linked at x that can pass q_max within one step (caps worth keeping)."""
    i, j = pairs
    dist = np.linalg.norm(x[i] - x[j], axis=1)
    keep = (dist <= q_max) & (dist + rho[i] + rho[j] > q_max)
    return i[keep], j[keep]
