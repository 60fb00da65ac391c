"""What bounds the sparse cone program's solve: Clarabel's time per interior-point iteration
against the factorisations an interior point of its own would need, on the programs the
planner builds (swarm bench's instances with every constraint on, or a scenario's steps).

    python benchmarks/solver_floor.py [--agents 1000] [--targets 3] [--dim 2] [--steps 12]
    python benchmarks/solver_floor.py --scenario-agents 1000 [--steps 12]   # the issue's N(0, 0.3) scenario

For the last step's program it prints: Clarabel's setup, solve, iterations and time per
iteration (the planner's settings, conic.FAST); the same for the program with only the
collision rows that bind at its optimum (the floor of any constraint generation: the rows
that bind, known before the solve); a QDLDL factorisation (the `qdldl` package, cvxpy's
dependency: the same LDL^T code as Clarabel's default) of Clarabel's own KKT matrix
[[d I, A^T], [A, -(W^2 + d I)]]; and of the reduced normal matrix A_s^T W^-2 A_s (an
interior point on the normal equations, with the rows of more than 40 entries, the target
rows, left to a small dense Schur complement). W is a random positive scaling with the
program's block structure (a diagonal for the rows, a (d+1) x (d+1) block per cone): the
pattern, and so the factorisation's cost, is the one of every iteration.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import coordinator.solvers.conic as conic  # noqa: E402

DENSE_ROW = 40


def captured(ns: argparse.Namespace) -> dict:
    """The last cone program the planner solved (A, b, q, cones, and `collision`: the range of
    its hard collision rows) on ns's run."""
    import coordinator.solvers.socp_step as socp_step

    programs, marks = [], {}
    solve, pairs = conic.Program.solve, socp_step._pairs

    def mark(prog, layout, data):
        start, c = prog.height, data.collision
        rows = 0 if c is None else c.size if layout.keep_collision is None else int(layout.keep_collision.sum())
        pairs(prog, layout, data)
        marks["collision"] = (start, start + rows)

    def keep(self, options=None):
        A = sp.csc_matrix((np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))),
                          shape=(self.height, self.size))
        q = np.zeros(self.size)
        for cols, values in self.q:
            np.add.at(q, cols, values)
        programs.append({"A": A, "b": np.concatenate(self.b), "q": q, "cones": list(self.cones),
                         "collision": marks.pop("collision", (0, 0))})
        return solve(self, options)

    conic.Program.solve = keep
    socp_step._pairs = mark
    try:
        if ns.scenario_agents:
            import scenario_constraints as sc
            from swarm.run.sim import run_sim
            from swarm.scenario import load_scenario

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "s.toml"
                path.write_text(sc.base("socp", ns.scenario_agents, ns.steps, dim=ns.dim) + sc.EXTRA["all"])
                run_sim(load_scenario(path), progress=False)
        else:
            from coordinator import bench
            from coordinator.planner import Planner

            flags = ["--formulation", "socp", "--collision", "0.01", "--network", "--network-method", "spanning_tree",
                     "--k", "2", "--method", "sum_smallest", "--q-min", "0.1", "--q-max", "0.6",
                     "--agents", str(ns.agents), "--targets", str(ns.targets), "--dim", str(ns.dim)]
            bns = bench.build_parser().parse_args(flags)
            planner = Planner(bench.bench_config(bns))
            x, o = bench.instance(ns.agents, ns.targets, ns.dim, 0)
            for _ in range(ns.steps + 1):
                x = planner.step(x, o).waypoints
    finally:
        conic.Program.solve, socp_step._pairs = solve, pairs
    return programs[-1]


def without_rows(A: sp.csc_matrix, b: np.ndarray, cones: list, drop: np.ndarray):
    """(A, b, cones) without the rows `drop` (nonnegative rows only)."""
    keep = np.ones(A.shape[0], dtype=bool)
    keep[drop] = False
    out, at = [], 0
    for kind, *rest in cones:
        rows = rest[0] if kind == "l" else rest[1] * (rest[0] if kind == "q" else rest[0] * (rest[0] + 1) // 2)
        out.append(("l", int(keep[at:at + rows].sum())) if kind == "l" else (kind, *rest))
        at += rows
    return sp.csr_matrix(A)[keep].tocsc(), b[keep], out


def scaling(cones: list, rng: np.random.Generator) -> sp.csr_matrix:
    """A random positive block-diagonal scaling W^2 with the cones' blocks: a diagonal for the
    nonnegative rows, a positive definite block per cone."""
    parts = []
    for kind, *rest in cones:
        if kind == "l":
            parts.append(sp.diags(rng.uniform(1e-2, 1e2, rest[0])))
        else:
            size, count = rest
            B = rng.normal(size=(count, size, size))
            parts.extend(sp.csr_matrix(b) for b in B @ B.transpose(0, 2, 1) + np.eye(size))
    return sp.block_diag(parts).tocsr()


def timed(f, repeat: int = 7) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main(argv=None) -> int:
    import clarabel
    import qdldl

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=1000)
    p.add_argument("--targets", type=int, default=3)
    p.add_argument("--dim", type=int, choices=(2, 3), default=2)
    p.add_argument("--steps", type=int, default=12)
    p.add_argument("--scenario-agents", type=int, default=0)
    ns = p.parse_args(argv)
    prog = captured(ns)
    A, b, q, cones = prog["A"], prog["b"], prog["q"], prog["cones"]
    m, n = A.shape
    P = sp.csc_matrix((n, n))
    spec = conic._cones(clarabel, cones)

    def clarabel_times(A, b, spec):
        setup, solve, sol = [], [], None
        for _ in range(5):
            start = time.perf_counter()
            solver = clarabel.DefaultSolver(P, q, A, b, spec, conic._settings(clarabel, conic.FAST))
            mid = time.perf_counter()
            sol = solver.solve()
            setup.append(mid - start)
            solve.append(time.perf_counter() - mid)
        return 1e3 * statistics.median(setup), 1e3 * statistics.median(solve), sol

    clarabel_setup, clarabel_solve, sol = clarabel_times(A, b, spec)
    iterations = sol.iterations
    # the floor of a constraint generation: the same program with only the collision rows that
    # bind at its optimum (slack < 1e-7), as if they were known before the solve
    lo, hi = prog["collision"]
    slack = b[lo:hi] - A[lo:hi] @ np.asarray(sol.x)
    idle = lo + np.flatnonzero(slack >= 1e-7)
    Ab, bb, cb = without_rows(A, b, cones, idle)
    bind_setup, bind_solve, bind_sol = clarabel_times(Ab, bb, conic._cones(clarabel, cb))

    rng = np.random.default_rng(0)
    W2 = scaling(cones, rng)
    kkt = sp.bmat([[1e-8 * sp.eye(n), A.T], [A, -(W2 + 1e-8 * sp.eye(m))]]).tocsc()
    upper = sp.triu(kkt).tocsc()
    full = qdldl.Solver(upper, upper=True)
    kkt_ms = timed(lambda: full.update(upper, upper=True))
    kkt_l = full.factors()[0].nnz

    Ar = sp.csr_matrix(A)
    dense = np.diff(Ar.indptr) > DENSE_ROW
    sparse_rows = np.flatnonzero(~dense)
    As = Ar[sparse_rows]
    N = (As.T @ W2[sparse_rows][:, sparse_rows] @ As).tocsc()
    touched = np.flatnonzero(np.diff(N.indptr) > 0)
    N = N[touched][:, touched] + 1e-12 * sp.eye(touched.size)
    Nu = sp.triu(N).tocsc()
    normal = qdldl.Solver(Nu, upper=True)
    normal_ms = timed(lambda: normal.update(Nu, upper=True))
    normal_l = normal.factors()[0].nnz

    print(f"program: {m} rows x {n} columns, {A.nnz} entries, {int(dense.sum())} rows of more than {DENSE_ROW} entries")
    print(f"Clarabel: setup {clarabel_setup:.1f} ms, solve {clarabel_solve:.1f} ms, {iterations} iterations, "
          f"{clarabel_solve / max(iterations, 1):.2f} ms an iteration")
    print(f"the binding collision rows alone ({hi - lo - idle.size} of {hi - lo}): setup {bind_setup:.1f} ms, "
          f"solve {bind_solve:.1f} ms, {bind_sol.iterations} iterations, the same optimum to "
          f"{abs(bind_sol.obj_val - sol.obj_val):.1e}")
    print(f"QDLDL of Clarabel's KKT matrix ({m + n} x {m + n}, L {kkt_l} entries): {kkt_ms:.2f} ms")
    print(f"QDLDL of the reduced normal matrix ({touched.size} x {touched.size}, L {normal_l} entries): {normal_ms:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
