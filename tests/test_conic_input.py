"""What the cone program hands Clarabel (coordinator/solvers/conic.py `_run`): the matrices as
Python lists (`_Lists`, a faster copy into Clarabel's binding) give the very solution that
scipy's arrays give, and a CSC matrix that is not canonical (duplicate entries) is summed, as
Clarabel sums it from scipy."""

import clarabel
import numpy as np
import scipy.sparse as sp

from coordinator.solvers import conic


def _program(rng, n=12, m=30):
    """A random feasible SOCP: min q.x s.t. ||x||_2 <= 1 (one cone) and m random halfspaces
    that hold at x = 0."""
    A_lin = sp.random(m, n, density=0.3, random_state=rng, format="coo")
    A = sp.vstack([sp.csc_matrix(np.vstack([np.zeros((1, n)), -np.eye(n)])), A_lin]).tocsc()
    b = np.concatenate([[1.0], np.zeros(n), rng.uniform(0.1, 1.0, m)])
    q = rng.normal(size=n)
    cones = [clarabel.SecondOrderConeT(n + 1), clarabel.NonnegativeConeT(m)]
    return sp.csc_matrix((n, n)), q, A, b, cones


def _direct(P, q, A, b, cones):
    settings = conic._settings(clarabel, {})
    return clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()


def test_lists_hold_the_matrix_entry_for_entry():
    rng = np.random.default_rng(1)
    M = sp.random(7, 5, density=0.4, random_state=rng, format="csc")
    L = conic._Lists(M)
    assert L.shape == M.shape and L.has_canonical_format
    assert L.data == M.data.tolist() and L.indices == M.indices.tolist() and L.indptr == M.indptr.tolist()
    assert all(type(v) is float for v in L.data) and all(type(v) is int for v in L.indices + L.indptr)


def test_the_solution_from_lists_is_the_one_from_scipy_arrays():
    rng = np.random.default_rng(2)
    for _ in range(5):
        P, q, A, b, cones = _program(rng)
        ours = conic._run(clarabel, P, q, A, b, cones, {})
        ref = _direct(P, q, A, b, cones)
        assert str(ours.status) == str(ref.status) == "Solved"
        assert ours.iterations == ref.iterations
        np.testing.assert_array_equal(np.asarray(ours.x), np.asarray(ref.x))


def test_duplicate_entries_are_summed():
    rng = np.random.default_rng(3)
    P, q, A, b, cones = _program(rng)
    coo = A.tocoo()
    # each entry split in two halves: the same matrix, not canonical
    rows = np.concatenate([coo.row, coo.row])
    cols = np.concatenate([coo.col, coo.col])
    vals = np.concatenate([coo.data * 0.25, coo.data * 0.75])
    order = np.lexsort((rows, cols))
    indptr = np.searchsorted(cols[order], np.arange(A.shape[1] + 1))
    split = sp.csc_matrix((vals[order], rows[order], indptr), shape=A.shape)
    assert not split.has_canonical_format
    ours = conic._run(clarabel, P, q, split, b, cones, {})
    ref = _direct(P, q, A, b, cones)
    assert str(ours.status) == "Solved"
    np.testing.assert_allclose(np.asarray(ours.x), np.asarray(ref.x), atol=1e-9)
