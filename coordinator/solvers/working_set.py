"""Collision rows as a working set (issue 13): the step's program carries only the collision
rows that can bind, and grows until its answer keeps every other row too.

A step's collision rows are the pairs that can meet within one step (coordinator.step_rows),
but few of them bind: 565 of 12,548 on the 1000-agent, 3-target bench instance. The program
without the others is a relaxation, so its optimum, once it keeps every row left out, is an
optimum of the whole program: nothing is approximated. The loop (ConicStep.solve):

1. the guess: the rows that bound at the team's previous step (pairs named by (i, j)), the
   rows the previous step's motion, repeated, would break or come near, and the rows of pairs
   already close for their step bounds;
2. solve with those rows;
3. check every row left out at the answer (numpy, over the whole array); add the broken ones
   and those NEAR breaking; repeat from 2. Each round adds a row, so the loop ends, at the
   latest with every row in. A numerical failure on part of the rows is decided by the whole
   program; an infeasible part means an infeasible whole.

Session 9 tried rows added lazily from none: two or three programs a step. The memory of
the previous step is what makes one program the usual case (every step after the second of
the 1000-agent bench run).

Pure numpy.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from coordinator.solvers.data import PairRows

# Fewer rows than this are solved whole (the guess and the check would cost more than they save).
MIN_ROWS = 256
# The first guess holds the rows of pairs this close already: -rhs (how far the row is from
# breaking at dx = 0) within this fraction of the pair's reach (rho_i + rho_j, the most one step
# can move it).
CLOSE = 0.75
# A row left out counts as near breaking when its slack is below this fraction of the largest
# reach (a slow agent's next step may be a fast one's); such rows are added with the broken ones,
# and those near breaking under the previous step's motion are in the first guess.
NEAR = 0.5
# A guess of more than this fraction of the rows is the whole program: a crowded team whose
# pairs are mostly close saves little by leaving the rest out, and a second round would cost a
# whole solve (measured on the N(0, 0.3) scenario at 1000 agents: 75 % of the rows
# guessed, and a second round most steps).
WHOLE = 0.5
# A row binds when its slack at the answer is below this fraction of the pair's reach; those
# are remembered for the team's next step.
BINDS = 1e-3


def slack(rows: PairRows, dx: np.ndarray) -> np.ndarray:
    """u_p . (dx_i - dx_j) - rhs_p for every row (>= 0: kept)."""
    return np.einsum("pd,pd->p", rows.u, dx[rows.i] - dx[rows.j]) - rows.rhs


def subset(rows: PairRows, keep: np.ndarray) -> PairRows:
    """The rows where keep (bool (P,)) holds."""
    push = None if rows.push is None else rows.push[keep]
    return replace(rows, i=rows.i[keep], j=rows.j[keep], u=rows.u[keep], rhs=rows.rhs[keep], push=push)


class WorkingSet:
    """What one team shape's previous step leaves for the next guess: the keys i * n + j of the
    rows that bound (sorted), and the step's motion dx (n, d)."""

    def __init__(self) -> None:
        self.bound = np.zeros(0, dtype=np.int64)
        self.motion: np.ndarray | None = None

    def guess(self, rows: PairRows, rho: np.ndarray) -> np.ndarray:
        """bool (P,): the rows of the first solve (module docstring, 1)."""
        n = rho.shape[0]
        keep = -rows.rhs <= CLOSE * (rho[rows.i] + rho[rows.j])
        if self.bound.size:
            keep |= np.isin(rows.i * n + rows.j, self.bound, assume_unique=False)
        if self.motion is not None and self.motion.shape[0] == n:
            keep |= slack(rows, _full_speed(self.motion, rho)) < _near(rho)
        if np.count_nonzero(keep) > WHOLE * keep.size:
            keep[:] = True
        return keep

    def grow(self, rows: PairRows, rho: np.ndarray, keep: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """bool (P,): the rows left out that the answer dx breaks or nearly breaks (empty: dx
        keeps every row; module docstring, 3)."""
        s = slack(rows, dx)
        out = ~keep & (s < 0.0)
        if not out.any():
            return out
        return ~keep & (s < _near(rho))

    def remember(self, rows: PairRows, rho: np.ndarray, dx: np.ndarray) -> None:
        """Keep the rows that bind at the answer dx, and dx, for the next step's guess."""
        n = rho.shape[0]
        s = slack(rows, dx)
        tight = s <= BINDS * (rho[rows.i] + rho[rows.j])
        self.bound = np.sort(rows.i[tight] * n + rows.j[tight])
        self.motion = dx

    def forget(self) -> None:
        self.bound = np.zeros(0, dtype=np.int64)
        self.motion = None


def _near(rho: np.ndarray) -> float:
    """The slack under which a row left out is near breaking (NEAR)."""
    return NEAR * 2.0 * float(rho.max(initial=0.0))


def _full_speed(dx: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The previous motion's directions at this step's full step bounds (an agent that moved
    less last step may move its whole bound now)."""
    norm = np.linalg.norm(dx, axis=1)
    return dx * (rho / np.maximum(norm, 1e-300))[:, None] * (norm > 0.0)[:, None]
