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

from coordinator.solvers.data import BandCaps, PairCones, PairRows
from coordinator.solvers.outcome import OFF
from coordinator.solvers.pairs import components, delaunay_links, meeting_pairs, pairs_within, spanning_tree

# A capped pair ends strictly inside its limit, with room for the solver's tolerance; a pair
# already closer to the limit than that is capped where it is (dx = 0 stays feasible).
CAP_FRACTION = 1e-4
# A spanning tree with links at risk is recomputed after this many steps (a new maximum
# spanning tree costs a Delaunay triangulation of the team: 38 ms at 10,000 agents).
REFRESH_STEPS = 10
# Relative room when a row or cone is judged out of a solve's reach (rows_within_reach).
REACH_ROOM = 1e-6
NO_PAIRS = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))


def collision_rows(x: np.ndarray, rho: np.ndarray, d_min: float, push: bool) -> PairRows:
    """Rows for the pairs that can meet within one step; push (separation being acquired):
    pairs closer than d_min get a soft row asking for d_min - distance more, weighted so it
    dominates the coverage objective (w_sep = 10 / d_min)."""
    n, d = x.shape
    i, j, dist = meeting_pairs(x, rho, d_min)
    p = x[i] - x[j]
    u = virtual_directions(n, d, i, j)  # any unit vector is a subgradient at p = 0
    np.divide(p, dist[:, None], out=u, where=dist[:, None] > 0.0)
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
    """A spanning tree (a forest where the links do not connect the team) of the radio links:
    edges (i, j), i < j, over n agents."""

    n: int
    i: np.ndarray
    j: np.ndarray
    age: int = 0  # steps since it was computed

    @property
    def spanning(self) -> bool:
        return self.i.shape[0] == self.n - 1

    def lengths(self, x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(x[self.i] - x[self.j], axis=1)

    def holds(self, x: np.ndarray, q_max: float) -> bool:
        """Every agent connected through tree links within range at x: lambda2(L_N) > 0."""
        return self.spanning and bool(np.all(self.lengths(x) <= q_max))


def max_spanning_tree(x: np.ndarray, q_min: float, q_max: float) -> Tree:
    """A maximum spanning tree of f_N over the links within q_max: the Euclidean minimum
    spanning tree (f_N falls with the length). Its links are no longer than the bottleneck
    distance, so the pairs within a radius r already hold it once they connect the team: the
    radius starts at q_max / 8 and doubles up to q_max (a dense team never lists all its
    links: at 10,000 agents those within q_max are ~10^6). Where Qhull triangulates the team,
    the tree is taken from the Delaunay edges (pairs.delaunay_links) instead, when they span."""
    n, r = x.shape[0], q_max / 8.0
    links = delaunay_links(x)
    if links is not None:
        i, j = links
        dist = np.linalg.norm(x[i] - x[j], axis=1)
        within = dist <= q_max
        i, j, dist = i[within], j[within], dist[within]
        pick = spanning_tree(n, i, j, dist)
        if pick.size == n - 1:  # a forest here: the radius search below decides
            return Tree(n=n, i=i[pick], j=j[pick])
    while True:
        i, j, dist = pairs_within(x, r)
        if r >= q_max or components(n, i, j) == 1:
            break
        r = min(q_max, 2.0 * r)
    pick = spanning_tree(n, i, j, dist)
    return Tree(n=n, i=i[pick], j=j[pick])


def keep_tree(old: Tree | None, x: np.ndarray, rho: np.ndarray, q_min: float, q_max: float) -> Tree:
    """The tree for this step: the last one while it spans and holds at x, and either none of
    its links can reach q_max within one step (it constrains nothing) or it is younger than
    REFRESH_STEPS; else a new maximum spanning tree of the current links (the most slack).
    A kept tree is as good a certificate as a new one: only the slack differs."""
    if old is not None and old.n == x.shape[0] and old.holds(x, q_max):
        relaxed = np.all(old.lengths(x) + rho[old.i] + rho[old.j] <= (1.0 - CAP_FRACTION) * q_max)
        if relaxed or old.age < REFRESH_STEPS:
            return Tree(old.n, old.i, old.j, old.age + 1)
    return max_spanning_tree(x, q_min, q_max)


def tree_cones(tree: Tree, x: np.ndarray, rho: np.ndarray, q_max: float) -> PairCones | None:
    """Cones on the tree's links that can reach q_max within one step (the others cannot break)."""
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
