"""Agent pairs found with a spatial index (scipy.spatial.cKDTree), never an n x n array: the
pairs that can meet within one step (collision rows), the radio links and a maximum spanning
tree of them (connectivity without an LMI, DESIGN §4), and the links that make that tree
2-edge-connected (cover_tree). Memory O(n + pairs).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, depth_first_order, minimum_spanning_tree
from scipy.spatial import Delaunay, QhullError, cKDTree


def pairs_within(x: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, dist) of the pairs i < j with ||x_i - x_j|| <= radius (in no particular order)."""
    n = x.shape[0]
    if n < 2 or not radius > 0.0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
    found = cKDTree(x).query_pairs(radius, output_type="ndarray")
    if found.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
    i, j = found[:, 0].astype(np.int64), found[:, 1].astype(np.int64)  # cKDTree gives i < j
    diff = x[i] - x[j]
    return i, j, np.sqrt(np.einsum("ij,ij->i", diff, diff))


def meeting_pairs(x: np.ndarray, rho: np.ndarray, d_min: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs that can come within d_min in one step: dist <= d_min + rho_i + rho_j."""
    reach = 2.0 * float(np.max(rho)) if rho.size else 0.0
    i, j, dist = pairs_within(x, d_min + reach)
    keep = dist <= d_min + rho[i] + rho[j]
    return i[keep], j[keep], dist[keep]


def delaunay_links(x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(i, j), i < j, the edges of x's Delaunay triangulation: they hold a Euclidean minimum
    spanning tree, so the minimum spanning forest of the links within any radius is among them
    (~3n edges in R^2, ~7n in R^3, against ~10^5 pairs within q_max for a dense team of 1000).
    None where Qhull leaves points out or cannot triangulate: coincident agents, a team on a
    line (or a plane in R^3), fewer than d + 2 agents."""
    n, d = x.shape
    if n < d + 2:
        return None
    try:
        tri = Delaunay(x)
    except (QhullError, ValueError):
        return None
    if tri.coplanar.shape[0]:
        return None
    indptr, nbr = tri.vertex_neighbor_vertices
    i = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    j = nbr.astype(np.int64)
    keep = i < j
    return i[keep], j[keep]


def components(n: int, i: np.ndarray, j: np.ndarray) -> int:
    """Number of connected components of the graph on n nodes with edges (i, j)."""
    if n == 0:
        return 0
    graph = coo_matrix((np.ones(i.shape[0]), (i, j)), shape=(n, n))
    return int(connected_components(graph, directed=False)[0])


def spanning_tree(n: int, i: np.ndarray, j: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Indices into the links (i, j), i < j, of a minimum spanning tree of the link lengths (a
    forest where the links do not connect every agent): a maximum spanning tree of f_N and of
    any other quality that falls with the length, since a spanning tree's optimality depends on
    the order of the weights only. (A tiny offset keeps coincident agents' links: csgraph
    drops zero weights.)"""
    if i.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    weight = length + 1e-12 * (float(length.max()) + 1.0)
    graph = coo_matrix((weight, (i, j)), shape=(n, n)).tocsr()
    tree = minimum_spanning_tree(graph).tocoo()
    ti, tj = np.minimum(tree.row, tree.col), np.maximum(tree.row, tree.col)
    keys = i.astype(np.int64) * n + j
    order = np.argsort(keys)
    return order[np.searchsorted(keys[order], ti.astype(np.int64) * n + tj)]


class RootedForest:
    """A forest (i, j) on n nodes rooted in each component: parent (-1 at a root), depth,
    the edge to the parent (`up`, -1 at a root), the component of each node, and a depth-first
    preorder (`tin`: each node's place in it; `size`: its subtree's, which follows it there)."""

    def __init__(self, n: int, i: np.ndarray, j: np.ndarray) -> None:
        graph = coo_matrix((np.ones(i.shape[0]), (i, j)), shape=(n, n)).tocsr()
        _, comp = connected_components(graph, directed=False)
        self.n, self.comp = n, comp
        self.parent = np.full(n, -1, dtype=np.int64)
        sym = (graph + graph.T).tocsr()
        orders = []
        for root in np.unique(comp, return_index=True)[1]:
            order, pred = depth_first_order(sym, int(root), directed=False)
            self.parent[order[1:]] = pred[order[1:]]
            orders.append(order)
        order = np.concatenate(orders)
        self.tin = np.empty(n, dtype=np.int64)
        self.tin[order] = np.arange(n)
        depth, size, par = [0] * n, [1] * n, self.parent.tolist()
        for v in order.tolist():  # parents come first in a preorder
            if par[v] >= 0:
                depth[v] = depth[par[v]] + 1
        for v in reversed(order.tolist()):
            if par[v] >= 0:
                size[par[v]] += size[v]
        self.depth, self.size = np.asarray(depth, dtype=np.int64), np.asarray(size, dtype=np.int64)
        child = np.where(self.parent[i] == j, i, j)  # each edge's end below the other
        self.up = np.full(n, -1, dtype=np.int64)
        self.up[child] = np.arange(i.shape[0])

    def below(self, v: int) -> np.ndarray:
        """Whether each node is in v's subtree (v included)."""
        return (self.tin >= self.tin[v]) & (self.tin < self.tin[v] + self.size[v])


def cover_tree(forest: RootedForest, ci: np.ndarray, cj: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Greedily, in the order given (shortest first), the candidate links (ci, cj) (none of them
    a forest edge) that each cover a forest edge still uncovered: a link covers the edges of the
    forest path between its ends, and a forest edge with a covering link is no bridge of the
    forest plus the links. `covered` (bool per forest edge) is updated in place; returns the
    indices of the links picked. A union-find climbs past covered edges, so each edge is
    covered once: O((n + links) alpha(n))."""
    parent, depth, up, comp = forest.parent, forest.depth, forest.up, forest.comp
    top = np.arange(forest.n)  # top[v] == v while the edge above v is uncovered (or v is a root)
    top[up >= 0] = np.where(covered[up[up >= 0]], parent[up >= 0], np.flatnonzero(up >= 0))
    top = top.tolist()
    par, dep, upl, comps = parent.tolist(), depth.tolist(), up.tolist(), comp.tolist()
    cov = covered.tolist()
    left = cov.count(False)

    def find(v: int) -> int:
        while top[v] != v:
            top[v] = top[top[v]]
            v = top[v]
        return v

    picked = []
    for k, (a, b) in enumerate(zip(ci.tolist(), cj.tolist())):
        if left == 0:
            break
        if comps[a] != comps[b]:
            continue
        a, b = find(a), find(b)
        used = False
        while a != b:
            if dep[a] < dep[b]:
                a, b = b, a
            cov[upl[a]] = True  # the uncovered edge above the deeper end
            left -= 1
            used = True
            top[a] = par[a]
            a = find(a)
        if used:
            picked.append(k)
    covered[:] = cov
    return np.asarray(picked, dtype=np.int64)


def implied_rows(i: np.ndarray, j: np.ndarray, u: np.ndarray, rhs: np.ndarray, rho: np.ndarray,
                 room: float = 1e-6, nearest: int = 1 << 30) -> np.ndarray:
    """(P,) bool: the collision rows u_p . (dx_i - dx_j) >= rhs_p (i < j, rhs <= 0 as
    step_rows.collision_rows makes them) that two shorter ones imply in the step cones ||dx|| <=
    rho (n,), through a common neighbour k.

    With w = u_p and the rows of (i, k) and (k, j) oriented as w1 . (dx_i - dx_k) >= r1 and
    w2 . (dx_k - dx_j) >= r2: w . (dx_i - dx_j) = w1 . (dx_i - dx_k) + (w - w1) . (dx_i - dx_k)
    + w2 . (dx_k - dx_j) + (w - w2) . (dx_k - dx_j) >= r1 + r2 - ||w - w1|| (rho_i + rho_k) -
    ||w - w2|| (rho_k + rho_j). Where that is >= rhs_p (with `room` rho_i + rho_j to spare, for
    the solver's tolerance on the rows kept), row p holds wherever the other two do. Only rows
    with a larger rhs (shorter pairs) imply one, so the implications have no cycle: by induction
    on rhs the rows that are not implied imply every row, and the program without the implied
    ones has the same feasible set. In a crowd packed closer than the rows' reach (d_min + rho_i
    + rho_j), a pair across a neighbour is such a row: on the issue's N(0, 0.3) scenario at 1000
    agents, 3,281 of its 7,523 rows."""
    P = i.shape[0]
    out = np.zeros(P, dtype=bool)
    if P < 3:
        return out
    n = rho.shape[0]
    # the oriented edges (a -> b, row, sign: sign u_row . (dx_a - dx_b) >= rhs_row), each
    # agent's shortest first (the largest rhs): the rows shorter than one of an agent's rows
    # are the ones before it in the agent's list
    src = np.concatenate([i, j])
    dst = np.concatenate([j, i])
    row = np.concatenate([np.arange(P), np.arange(P)])
    by_rhs = np.empty(P, dtype=np.int64)
    by_rhs[np.argsort(-rhs)] = np.arange(P)  # each row's place, shortest first
    order = np.argsort(src * P + by_rhs[row])
    src, dst, row = src[order], dst[order], row[order]
    sgn = np.where(src == i[row], 1.0, -1.0)
    indptr = np.searchsorted(src, np.arange(n))  # each agent's first edge
    rank = np.empty(2 * P, dtype=np.int64)
    rank[order] = np.arange(2 * P) - indptr[src]  # an edge's place in its agent's list
    key = src * n + dst
    by_key = np.argsort(key)
    key_sorted = np.append(key[by_key], n * n)  # past every key: a lookup never runs off the end
    # from the end where fewer rows are shorter: a = start, b = end, w . (dx_a - dx_b) >= rhs
    flip = rank[P:] < rank[:P]
    a, b = np.where(flip, j, i), np.where(flip, i, j)
    w = np.where(flip[:, None], -u, u)
    count = np.minimum(np.minimum(rank[:P], rank[P:]), nearest)
    total = int(count.sum())
    if total == 0:
        return out
    e1 = np.repeat(indptr[a] - np.cumsum(count) + count, count) + np.arange(total)
    # the row (a, k) alone, with the row (k, b) at its loosest (r2 <= 0 for these rows, ||w -
    # w2|| >= 0), must already reach rhs_p: k lies nearly on the way from a to b. 1-D gathers
    # throughout (edge-ordered copies of rhs and of the oriented directions' coordinates)
    r_edge = rhs[row]
    w_edge = sgn[:, None] * u[row]
    sq = np.einsum("pd,pd->p", u, u)  # 1 up to rounding (unit directions), used as it is
    cos = np.zeros(total)
    for c in range(u.shape[1]):
        cos += np.repeat(w[:, c], count) * np.ascontiguousarray(w_edge[:, c])[e1]
    rp = np.repeat(rhs, count)
    r1, k = r_edge[e1], dst[e1]
    spread = np.repeat(rho[a], count) + rho[k]
    d1 = np.sqrt(np.maximum(np.repeat(sq, count) + sq[row[e1]] - 2.0 * cos, 0.0))  # ||w - w1||
    near = np.flatnonzero((r1 > rp) & (r1 - d1 * spread >= rp))
    p = np.repeat(np.arange(P), count)[near]
    k, r1, d1, spread = k[near], r1[near], d1[near], spread[near]
    query = k * n + b[p]
    at = np.searchsorted(key_sorted, query)
    found = key_sorted[at] == query
    p, e2, k, r1, d1, spread = p[found], by_key[at[found]], k[found], r1[found], d1[found], spread[found]
    r2, rp = r_edge[e2], rhs[p]
    d2 = np.sqrt(np.maximum(sq[p] + sq[row[e2]] - 2.0 * np.einsum("pd,pd->p", w[p], w_edge[e2]), 0.0))
    low = r1 + r2 - d1 * spread - d2 * (rho[k] + rho[b[p]])
    ok = (r1 > rp) & (r2 > rp) & (low >= rp + room * (rho[a[p]] + rho[b[p]]))  # shorter, and enough
    out[p[ok]] = True
    return out
