"""Independent blocks of a cone program whose cost is -t (coordinator.solvers.conic): the
columns other than t fall into groups that share no row, and each group with its rows is solved
on its own, as max t_B over its rows. The program's optimum is t* = min_B t_B, at the blocks'
own solutions put side by side: a row holds at t* because t enters every row with other columns
with a coefficient >= 0 in b - A x >= 0 (lowering t only loosens it), and the rows in t alone
(t >= b_cov) are in every block. A block whose rows have no t is a feasibility problem (cost 0).

On the planner's programs the blocks are the crowds around the targets once the agents that
fold or are held have left the program (socp_step._Layout): 3 at 1000 agents and 3 targets,
each a jam of ~330 agents with ~700 collision rows. Solving them apart (and on several cores:
Clarabel releases the GIL) costs less than the one program: its KKT system is the sum of theirs
and each interior point iteration factors all of it. Blocks of fewer than MIN_COLUMNS columns
are solved together as one (several small solves cost more than one), and a program is split
only where at least two blocks are that large.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

# The least columns of a block solved apart (smaller blocks are solved together as one).
MIN_COLUMNS = 192
# The least entries of A of a program that is split (a smaller one is solved whole: its solve is
# mostly Clarabel's fixed costs, and the split's own ~1 ms would not pay).
MIN_ENTRIES = 8000
# The most threads the blocks take where the scenario does not set `max_threads`.
MAX_THREADS = 8
_POOL: dict[int, ThreadPoolExecutor] = {}


@dataclass(frozen=True)
class Block:
    """One block: its rows and columns (original indices: its own in their order, then the
    rows in t alone and, for the first block, the rows of no column; its own columns, then t),
    `t` the block's index of the program's t (-1 where its rows have no t), its A (CSC), b, q
    and cone spec (Program.cones' format, in the order of its rows)."""

    rows: np.ndarray
    cols: np.ndarray
    t: int
    A: sp.csc_matrix
    b: np.ndarray
    q: np.ndarray
    cones: list


def split(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray, cones: list, size: int,
          t: int) -> list[Block] | None:
    """The blocks of the program min -t s.t. b - A x in K (A's COO entries, K by Program.cones),
    or None where it does not split into two or more blocks of MIN_COLUMNS columns, where it is
    smaller than MIN_ENTRIES entries, has PSD cones, or t enters a row in a way that does not
    allow it (a cone row, or a negative coefficient in a row with other columns)."""
    if size < 2 * MIN_COLUMNS + 1 or rows.size < MIN_ENTRIES or any(kind == "s" for kind, *_ in cones):
        return None  # (PSD cones come with min_trace_covariance's cost, never -t)
    height = b.shape[0]
    group, linear = _groups(cones, height)
    at_t = cols == t
    other = ~at_t
    n_nodes = height + size
    r, c = group[rows[other]], height + cols[other]
    graph = sp.coo_matrix((np.ones(r.size, dtype=np.int8), (r, c)), shape=(n_nodes, n_nodes))
    _, label = connected_components(graph, directed=False)
    touched_col = np.zeros(size, dtype=bool)
    touched_col[cols[other]] = True
    touched_col[t] = False
    touched_row = np.zeros(height, dtype=bool)
    touched_row[group[rows[other]]] = True
    touched_row = touched_row[group]  # a row of a touched cone is touched
    # t: in linear rows only, with a coefficient >= 0 where the row has other columns
    t_rows, t_vals = rows[at_t], vals[at_t]
    if not linear[t_rows].all() or np.any(t_vals[touched_row[t_rows]] < 0.0):
        return None
    col_label = label[height + np.arange(size)]
    counts = np.bincount(col_label[touched_col], minlength=label.max() + 1)
    big = np.flatnonzero(counts >= MIN_COLUMNS)
    if big.size < 2:
        return None
    # block ids: each big component its own, the rest (small components) one block, last
    block_of = np.full(label.max() + 1, big.size, dtype=np.int64)
    block_of[big] = np.arange(big.size)
    n_blocks = big.size + int(np.any(touched_col & (counts[col_label] < MIN_COLUMNS)))
    row_block = np.where(touched_row, block_of[label[group]], -1)  # -1: in t alone, or constant
    only_t = np.zeros(height, dtype=bool)
    only_t[t_rows[~touched_row[t_rows]]] = True
    col_block = np.where(touched_col, block_of[col_label], -1)
    entry_block = row_block[rows]
    has_t = np.zeros(n_blocks, dtype=bool)
    has_t[entry_block[at_t & (entry_block >= 0)]] = True
    shared = np.flatnonzero(only_t)  # rows in t alone: every block with t, after its own rows
    constant = np.flatnonzero(~touched_row & ~only_t)  # rows of no column: the first block's, last
    if not linear[constant].all():
        return None
    # each row and column's place among its block's own (their order kept: the cones stay whole)
    row_order = np.argsort(row_block, kind="stable")
    row_starts = np.searchsorted(row_block[row_order], np.arange(-1, n_blocks + 1))
    row_pos = np.empty(height, dtype=np.int64)
    row_pos[row_order] = np.arange(height) - row_starts[row_block[row_order] + 1]
    col_order = np.argsort(col_block, kind="stable")
    col_starts = np.searchsorted(col_block[col_order], np.arange(-1, n_blocks + 1))
    col_pos = np.empty(size, dtype=np.int64)
    col_pos[col_order] = np.arange(size) - col_starts[col_block[col_order] + 1]
    entry_block = row_block[rows]
    order = np.argsort(entry_block, kind="stable")
    bounds = np.searchsorted(entry_block[order], np.arange(-1, n_blocks + 1))
    shared_entries = order[bounds[0]:bounds[1]]  # the entries of the rows in t alone (all at t)
    shared_entries = shared_entries[only_t[rows[shared_entries]]]
    shared_at = np.searchsorted(shared, rows[shared_entries])
    out = []
    for k in range(n_blocks):
        own_rows = row_order[row_starts[k + 1]:row_starts[k + 2]]
        own_cols = col_order[col_starts[k + 1]:col_starts[k + 2]]
        entries = order[bounds[k + 1]:bounds[k + 2]]
        if not has_t[k]:
            entries = entries[cols[entries] != t]
        ri, ci, vi = row_pos[rows[entries]], col_pos[cols[entries]], vals[entries]
        ci = np.where(cols[entries] == t, own_cols.size, ci)  # t after the block's own columns
        extra = [shared] if has_t[k] and shared.size else []
        if has_t[k] and shared.size:
            ri = np.concatenate([ri, own_rows.size + shared_at])
            ci = np.concatenate([ci, np.full(shared_entries.size, own_cols.size)])
            vi = np.concatenate([vi, vals[shared_entries]])
        if k == 0 and constant.size:
            extra.append(constant)
        block_rows = np.concatenate([own_rows, *extra])
        block_cols = np.concatenate([own_cols, [t]]) if has_t[k] else own_cols
        A = sp.csc_matrix((vi, (ri, ci)), shape=(block_rows.size, block_cols.size))
        q = np.zeros(block_cols.size)
        if has_t[k]:
            q[-1] = -1.0
        spec = _spec(cones, own_rows) + [("l", int(e.size)) for e in extra]
        out.append(Block(block_rows, block_cols, own_cols.size if has_t[k] else -1, A, b[block_rows], q, spec))
    return out


def solve(blocks: list[Block], size: int, t: int, run, threads: int):
    """Solve each block by run(A, b, q, cones) -> (status name, x or None); (status, x) of the
    whole program: the first block that is not solved gives its status; else x side by side with
    x[t] = the least of the blocks' t and status the worst of "optimal" / "optimal_inaccurate"."""
    work = sorted(range(len(blocks)), key=lambda k: -blocks[k].A.nnz)  # the largest first
    if threads > 1 and len(blocks) > 1:
        pool = _POOL.get(threads)
        if pool is None:
            pool = _POOL[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="conic-block")
        results = dict(zip(work, pool.map(lambda k: run(blocks[k]), work)))
    else:
        results = {k: run(blocks[k]) for k in work}
    x = np.zeros(size)
    status, best = "optimal", np.inf
    for k, block in enumerate(blocks):
        name, xb = results[k]
        if xb is None:
            return name, None
        if name != "optimal":
            status = name
        x[block.cols] = xb
        if block.t >= 0:
            best = min(best, float(xb[block.t]))
    x[t] = best
    return status, x


def threads_for(options: dict, blocks: int) -> int:
    """Threads for the blocks: one a block (more than the cores: 3 blocks on 2 cores take 1.5
    solves' time, not 2), at most the scenario's Clarabel `max_threads` where it is set (> 0),
    else MAX_THREADS."""
    n = int(options.get("max_threads", 0) or 0)
    return max(1, min(blocks, n if n > 0 else MAX_THREADS))


def _groups(cones: list, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(group (height,): a row's cone as the index of its first row, a nonnegative row its own;
    linear (height,): the nonnegative rows). Second-order cones only (split refuses PSD ones)."""
    group = np.arange(height)
    linear = np.zeros(height, dtype=bool)
    start = 0
    for kind, *rest in cones:
        if kind == "l":
            linear[start:start + rest[0]] = True
            start += rest[0]
            continue
        size, count = rest
        span = size * count
        group[start:start + span] = start + (np.arange(span) // size) * size
        start += span
    return group, linear


def _spec(cones: list, rows: np.ndarray) -> list:
    """The cone spec of these rows (sorted) of a program with spec `cones` (nonnegative rows and
    second-order cones): each segment of the spec keeps the rows it has (whole cones, the split
    never cuts one)."""
    out = []
    start = 0
    for kind, *rest in cones:
        span = rest[0] if kind == "l" else rest[0] * rest[1]
        have = int(np.searchsorted(rows, start + span) - np.searchsorted(rows, start))
        start += span
        if have:
            out.append(("l", have) if kind == "l" else (kind, rest[0], have // rest[0]))
    return out
