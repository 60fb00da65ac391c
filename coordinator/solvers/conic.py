"""A sparse conic program assembled from vectorised blocks and solved by Clarabel's own API
(no cvxpy): minimise 1/2 x^T P x + q . x subject to A x + s = b, s in K, with K a product of
nonnegative orthants, second-order cones and PSD cones, in the order the blocks were added.

Blocks are given as COO triplets over (block row, variable column) and are stacked as they
come; a block of second-order cones of size k holds k consecutive rows per cone
(s_0 >= ||s_1..k-1||); a PSD cone of a k x k matrix S holds its k (k + 1) / 2 upper-triangle
entries by columns, the off-diagonal ones times sqrt(2) (Clarabel's PSDTriangleConeT; `svec`
gives the row of each entry). P is given by its upper-triangle entries. Building costs
O(nonzeros); nothing here is n x n.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from coordinator.errors import ConfigError
from coordinator.solvers import blocks
from coordinator.solvers.outcome import STOP


_OK = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}
_STATUS = {"PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible_inaccurate",
           "DualInfeasible": "unbounded", "AlmostDualInfeasible": "unbounded_inaccurate",
           "MaxIterations": "max_iterations", "MaxTime": "time_limit", "NumericalError": "solver_error",
           "InsufficientProgress": "insufficient_progress", "CallbackTerminated": "stopped",
           "Unsolved": "solver_error"}
# Clarabel options a scenario may set (the rest of DefaultSettings is left at its default).
OPTIONS = ("max_iter", "time_limit", "tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio",
           "equilibrate_enable", "presolve_enable", "static_regularization_constant", "verbose",
           "max_threads", "direct_solve_method", "iterative_refinement_enable")
# Tried first, unless the scenario sets them: no presolve (it only drops rows with an infinite
# bound, and these programs have none) and no iterative refinement of the KKT solves (a third of
# the solve at 10,000 agents; the termination test still measures the true residuals, so a
# "Solved" answer meets the same tolerances). A numerical failure (max iterations, insufficient
# progress, an almost-infeasible verdict) is solved again with Clarabel's defaults
# (docs/performance.md has the figures).
FAST = {"presolve_enable": False, "iterative_refinement_enable": False}
# Clarabel's linear solver, unless the scenario sets it (`linear_solver`). Its default "auto"
# takes faer's supernodal LDL^T where the factor is dense enough (Clarabel's rule: an AMD
# ordering's flops per factor entry >= 40) and QDLDL otherwise, and runs faer on every core
# (max_threads 0). On this 2-core machine faer's two threads spend their time yielding to each
# other: on the collision programs of a dense crowd (the N(0, 0.3) scenario at 2,000 to
# 10,000 agents) a solve took 3-4x as long as on one thread. Up to LDL_COLUMNS columns QDLDL is
# faster than faer on one thread too (2,000 agents: 0.37 against 0.75 s, 3,000: 2.2 against
# 3.1 s); above, faer on one thread is (5,000 agents: 12.8 against 23.4 s; 10,000: 64 s, QDLDL
# over 300 s). docs/performance.md, session 16.
LDL_COLUMNS = 9000
_RETRY = {"MaxIterations", "NumericalError", "InsufficientProgress", "AlmostPrimalInfeasible",
          "AlmostDualInfeasible", "Unsolved"}


@dataclass
class Program:
    """The program under construction: `var(k)` reserves k columns; `nonneg(...)` and
    `soc(...)` add rows; `solve()` hands it to Clarabel."""

    size: int = 0
    q: list = field(default_factory=list)  # (column, cost) pairs
    quad: list = field(default_factory=list)  # (row, column, value) of P's upper triangle
    rows: list = field(default_factory=list)
    cols: list = field(default_factory=list)
    vals: list = field(default_factory=list)
    b: list = field(default_factory=list)
    cones: list = field(default_factory=list)  # ("l", rows) or ("q", cone size, count)
    height: int = 0
    ascent: int | None = None  # the column t of the cost -t (`maximise`), else None

    def var(self, k: int) -> int:
        """Reserve k columns; the first one's index."""
        start = self.size
        self.size += int(k)
        return start

    def cost(self, cols: np.ndarray, values: np.ndarray | float) -> None:
        cols = np.atleast_1d(np.asarray(cols, dtype=np.int64))
        self.q.append((cols, np.broadcast_to(np.asarray(values, dtype=float), cols.shape)))

    def maximise(self, t: int) -> None:
        """The cost -t, t one column: where the other columns fall into blocks that share no
        row, `solve` solves them apart (coordinator.solvers.blocks)."""
        self.cost(t, -1.0)
        self.ascent = int(t)

    def quadratic(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray) -> None:
        """Entries of P (the cost's 1/2 x^T P x), upper triangle only (row <= column); repeated
        entries add up."""
        rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
        if np.any(rows > cols):
            raise ValueError("Program.quadratic: upper-triangle entries only (row <= column)")
        self.quad.append((rows, cols, np.asarray(values, dtype=float)))

    def nonneg(self, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray) -> None:
        """len(b) rows b - A x >= 0; (rows, cols, vals) the COO entries of A (rows 0-based in
        this block)."""
        if len(b) == 0:
            return
        self._block(rows, cols, vals, b)
        if self.cones and self.cones[-1][0] == "l":
            self.cones[-1] = ("l", self.cones[-1][1] + len(b))
        else:
            self.cones.append(("l", len(b)))

    def soc(self, size: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray) -> None:
        """len(b) / size second-order cones of `size` consecutive rows each (b - A x in Q)."""
        if len(b) == 0:
            return
        self._block(rows, cols, vals, b)
        self.cones.append(("q", size, len(b) // size))

    def psd(self, size: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray) -> None:
        """len(b) / (size (size + 1) / 2) PSD cones of size x size matrices, each in svec order."""
        if len(b) == 0:
            return
        self._block(rows, cols, vals, b)
        self.cones.append(("s", size, len(b) // (size * (size + 1) // 2)))

    def _block(self, rows, cols, vals, b) -> None:
        self.rows.append(np.asarray(rows, dtype=np.int64) + self.height)
        self.cols.append(np.asarray(cols, dtype=np.int64))
        self.vals.append(np.asarray(vals, dtype=float))
        self.b.append(np.asarray(b, dtype=float))
        self.height += len(b)

    def solve(self, options: dict | None = None) -> tuple[str, np.ndarray | None, float]:
        """(status, x or None, solver seconds); statuses as cvxpy names them."""
        import clarabel

        rows, cols, vals = (np.concatenate(part) for part in (self.rows, self.cols, self.vals))
        q = np.zeros(self.size)
        for c, values in self.q:
            np.add.at(q, c, values)
        A_b = np.concatenate(self.b)
        options = options or {}
        parts = None
        start = time.perf_counter()
        if self.ascent is not None and not self.quad and np.count_nonzero(q) == 1:
            parts = blocks.split(rows, cols, vals, A_b, self.cones, self.size, self.ascent)
        if parts is not None:
            limit = options.get("time_limit")
            deadline = None if limit is None else start + float(limit)

            def one(block):
                own = options
                if deadline is not None:  # the scenario's limit is on the whole solve
                    left = deadline - time.perf_counter()
                    if left <= 0.0:
                        return "time_limit", None
                    own = {**options, "time_limit": left}
                return _answer(_solve(clarabel, sp.csc_matrix((block.cols.size, block.cols.size)), block.q,
                                      block.A, block.b, _cones(clarabel, block.cones), own))
            status, x = blocks.solve(parts, self.size, self.ascent, one, blocks.threads_for(options, len(parts)))
            return status, x, time.perf_counter() - start
        A = sp.csc_matrix((vals, (rows, cols)), shape=(self.height, self.size))
        if self.quad:
            r, c, v = (np.concatenate(part) for part in zip(*self.quad))
            P = sp.csc_matrix((v, (r, c)), shape=(self.size, self.size))
        else:
            P = sp.csc_matrix((self.size, self.size))
        cones = _cones(clarabel, self.cones)
        start = time.perf_counter()  # the solver's time: the program as Clarabel takes it, solved
        status, x = _answer(_solve(clarabel, P, q, A, A_b, cones, options))
        return status, x, time.perf_counter() - start


def linear_solver(columns: int) -> dict:
    """Clarabel's KKT solver for a program of this many columns (LDL_COLUMNS): QDLDL, or
    Clarabel's own choice on one thread."""
    return {"direct_solve_method": "qdldl" if columns <= LDL_COLUMNS else "auto", "max_threads": 1}


def _solve(clarabel, P, q, A, b, cones, options: dict):
    """Clarabel's solution with the FAST settings, and once more with its defaults on a
    numerical failure (unless the scenario sets them); the linear solver is `linear_solver`'s
    in both, unless the scenario sets it."""
    own = {**linear_solver(A.shape[1]), **options}
    sol = _run(clarabel, P, q, A, b, cones, {**FAST, **own})
    if str(sol.status) in _RETRY and not FAST.keys() <= options.keys():
        sol = _run(clarabel, P, q, A, b, cones, own)  # Clarabel's own defaults, once
    return sol


def _answer(sol) -> tuple[str, np.ndarray | None]:
    """(status as cvxpy names it, x or None)."""
    name = str(sol.status)
    if name in _OK:
        x = np.asarray(sol.x, dtype=float)
        if np.all(np.isfinite(x)):
            return _OK[name], x
        return "solver_error", None
    return _STATUS.get(name, name.lower()), None


class _Lists:
    """A CSC matrix as Clarabel's Python binding reads it (`data`, `indices`, `indptr`, `shape`,
    `has_canonical_format`), its arrays as Python lists. The binding copies each array into Rust
    element by element under the GIL; from a numpy array each element goes through a numpy
    scalar, from a list it does not: the constructor of a 2,900 x 670 block took 4.4 ms from
    numpy arrays and 3.7 ms from lists (docs/performance.md, session 18)."""

    __slots__ = ("data", "indices", "indptr", "shape", "has_canonical_format")

    def __init__(self, M: sp.csc_matrix) -> None:
        self.data, self.indices, self.indptr = M.data.tolist(), M.indices.tolist(), M.indptr.tolist()
        self.shape = M.shape
        self.has_canonical_format = M.has_canonical_format


def _run(clarabel, P, q, A, b, cones, options: dict):
    solver = clarabel.DefaultSolver(_Lists(P), np.asarray(q, dtype=float).tolist(), _Lists(A),
                                    np.asarray(b, dtype=float).tolist(), cones, _settings(clarabel, options))
    solver.set_termination_callback(lambda _info: STOP.is_set())
    return solver.solve()


def svec(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, column, scale) of the entries of a size x size PSD cone's svec, in its order:
    the upper triangle by columns, off-diagonal entries scaled by sqrt(2)."""
    c, r = np.nonzero(np.tril(np.ones((size, size), dtype=bool)))  # (col, row) pairs with row <= col, by columns
    return r, c, np.where(r == c, 1.0, np.sqrt(2.0))


def _cones(clarabel, spec) -> list:
    out = []
    for kind, *rest in spec:
        if kind == "l":
            out.append(clarabel.NonnegativeConeT(rest[0]))
        elif kind == "s":
            size, count = rest
            out.extend(clarabel.PSDTriangleConeT(size) for _ in range(count))
        else:
            size, count = rest
            out.extend(clarabel.SecondOrderConeT(size) for _ in range(count))
    return out


_KINDS = {bool: "true or false", int: "an integer >= 0", float: "a number", str: "a string"}


def check_options(options: dict) -> None:
    """Each option that is one of Clarabel's settings takes its type and range (Clarabel's own
    check, on a fresh DefaultSettings): a wrong one is a ConfigError naming it, not a traceback
    at the first solve."""
    import clarabel

    settings = clarabel.DefaultSettings()
    for key, value in options.items():
        if not hasattr(settings, key):
            continue
        try:
            setattr(settings, key, value)
        except (TypeError, ValueError, OverflowError):
            kind = _KINDS.get(type(getattr(settings, key)), "a value of Clarabel's type")
            raise ConfigError(f"solver.options.{key}: expected {kind} (Clarabel's setting), got {value!r}") from None
    for key, value in options.items():  # the values Clarabel takes only at its constructor (e.g. a KKT solver it lacks)
        if key in OPTIONS and (why := _refused(clarabel, {key: value})):
            hint = ""
            if key == "direct_solve_method":
                hint = f"; this Clarabel has {', '.join(m for m in _METHODS if not _refused(clarabel, {key: m}))}"
            raise ConfigError(f"solver.options.{key}: Clarabel refuses {value!r} ({why}){hint}")


_METHODS = ("auto", "qdldl", "faer", "mkl", "panua")


def _refused(clarabel, options: dict) -> str:
    """Why Clarabel's constructor refuses these settings on a one-variable program ("": it takes them)."""
    try:
        clarabel.DefaultSolver(sp.csc_matrix((1, 1)), np.zeros(1), sp.csc_matrix(np.ones((1, 1))), np.ones(1),
                               [clarabel.NonnegativeConeT(1)], _settings(clarabel, options))
    except Exception as exc:  # Clarabel raises a bare Exception ("Bad settings: ...")
        return str(exc).removeprefix("Bad settings: ")
    return ""


def _settings(clarabel, options: dict):
    s = clarabel.DefaultSettings()
    s.verbose = False
    for name, value in options.items():
        if name in OPTIONS:
            setattr(s, name, value)
    return s
