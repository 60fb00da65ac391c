"""Agent pairs found with a spatial index (scipy.spatial.cKDTree), never an n x n array: the
pairs that can meet within one step (collision rows), the radio links and a maximum spanning
tree of them (connectivity without an LMI, DESIGN §4). Memory O(n + pairs).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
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
