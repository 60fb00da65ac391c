"""The SDP interior point's certificates recomputed independently (issue #18): _residuals
against a dense cone program written out here (G as a matrix, the PSD block as its full
vectorisation), every branch of the relative gap and the max(1, |h|), max(1, |c|) scalings;
_verdict at the edges of each of its exits. What `scripts/mutants.sh
coordinator/solvers/sdp_ipm.py` is aimed at, with test_guarantee_edges.py.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from coordinator.solvers import sdp_ipm
from coordinator.solvers.sdp_ipm import Cone

ML, K, N = 3, 2, 2  # a linear part of 3, two cones Q^3, one 2 x 2 PSD block
ROWS = ML + 3 * K + N * N


def vec(c: Cone) -> np.ndarray:
    return np.concatenate([c.l, c.q.ravel(), *(m.ravel() for m in c.s)])


def unvec(v: np.ndarray) -> Cone:
    return Cone(v[:ML].copy(), v[ML:ML + 3 * K].reshape(K, 3).copy(), [v[ML + 3 * K:].reshape(N, N).copy()])


def dense_program(rng, p: int, h_scale: float, c_scale: float, quad=None):
    """A stand-in Blocks over a dense G (ROWS, p) whose PSD rows are symmetric; quad: the
    cost's P (p, p), else none."""
    g = rng.normal(size=(ROWS, p))
    s0 = ML + 3 * K
    g[s0 + 2] = g[s0 + 1]  # entries (1, 0) and (0, 1) of the PSD block: the same row
    h = rng.normal(size=ROWS)
    h[s0 + 2] = h[s0 + 1]
    h *= h_scale / np.linalg.norm(h)
    c = rng.normal(size=p)
    c *= c_scale / np.linalg.norm(c)
    B = SimpleNamespace(c=c, g_parts=lambda x: tuple(unvec(g @ x)), h_parts=lambda: tuple(unvec(h)),
                        gt_parts=lambda zl, zq, zs: g.T @ vec(Cone(zl, zq, zs)),
                        quad_x=lambda x: np.zeros_like(x) if quad is None else quad @ x)
    return B, g, h, c


def sym_cone(rng) -> Cone:
    m = rng.normal(size=(N, N))
    return Cone(rng.normal(size=ML), rng.normal(size=(K, 3)), [m + m.T])


@pytest.mark.parametrize("h_scale,c_scale", [(0.5, 0.25), (7.0, 3.0), (0.5, 9.0), (12.0, 0.1)])
@pytest.mark.parametrize("seed,quadratic", [(0, False), (1, False), (2, True)])
def test_residuals_against_the_dense_program(h_scale, c_scale, seed, quadratic):
    """rd = G^T z + c + P x, rp = G x + s - h, gap s . z, pcost c x + x P x / 2, dcost -h z - x P x / 2
    (P the cost's quadratic part, or none), pres and dres relative; G^T z and -h z kept apart."""
    rng = np.random.default_rng(seed)
    p = 5
    a = rng.normal(size=(p, p))
    P = a @ a.T if quadratic else np.zeros((p, p))
    B, g, h, c = dense_program(rng, p, h_scale, c_scale, quad=P if quadratic else None)
    x, s, z = rng.normal(size=p), sym_cone(rng), sym_cone(rng)
    r = sdp_ipm._residuals(B, sdp_ipm._h(B), x, s, z)
    rd, rp = g.T @ vec(z) + c + P @ x, g @ x + vec(s) - h
    np.testing.assert_allclose(r.rd, rd, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(r.gtz, g.T @ vec(z), rtol=1e-13, atol=1e-14)
    assert r.hz == pytest.approx(-h @ vec(z), rel=1e-13, abs=1e-15)
    np.testing.assert_allclose(vec(r.rp), rp, rtol=1e-13, atol=1e-14)
    gap, pcost, dcost = vec(s) @ vec(z), c @ x + 0.5 * x @ P @ x, -h @ vec(z) - 0.5 * x @ P @ x
    assert r.gap == pytest.approx(gap, rel=1e-13, abs=1e-14)
    assert r.pcost == pytest.approx(pcost, rel=1e-13, abs=1e-15)
    assert r.dcost == pytest.approx(dcost, rel=1e-13, abs=1e-15)
    assert r.pres == pytest.approx(np.linalg.norm(rp) / max(1.0, h_scale), rel=1e-12)
    assert r.dres == pytest.approx(np.linalg.norm(rd) / max(1.0, c_scale), rel=1e-12)


def relgap_case(pcost_sign: float, dcost_sign: float):
    """x and z scaled so that c x and -h z have the given signs; s = z's copy: gap = |z|^2 > 0."""
    rng = np.random.default_rng(5)
    B, g, h, c = dense_program(rng, 4, 2.0, 2.0)
    x, z = rng.normal(size=4), sym_cone(rng)
    x = x * pcost_sign * np.sign(c @ x)
    zv = vec(z) * dcost_sign * np.sign(-h @ vec(z))
    z = unvec(zv)
    s = unvec(zv.copy())
    return B, x, s, z, float(c @ x), float(-h @ zv), float(zv @ zv)


def test_relative_gap_branches():
    B, x, s, z, pcost, dcost, gap = relgap_case(-1.0, 1.0)
    assert sdp_ipm._residuals(B, sdp_ipm._h(B), x, s, z).relgap == pytest.approx(gap / -pcost, rel=1e-12)
    B, x, s, z, pcost, dcost, gap = relgap_case(1.0, 1.0)
    assert pcost > 0 and dcost > 0
    assert sdp_ipm._residuals(B, sdp_ipm._h(B), x, s, z).relgap == pytest.approx(gap / dcost, rel=1e-12)
    B, x, s, z, pcost, dcost, gap = relgap_case(1.0, -1.0)
    assert sdp_ipm._residuals(B, sdp_ipm._h(B), x, s, z).relgap == np.inf
    B, x, s, z, pcost, dcost, gap = relgap_case(-1.0, -1.0)  # pcost < 0 decides first
    assert sdp_ipm._residuals(B, sdp_ipm._h(B), x, s, z).relgap == pytest.approx(gap / -pcost, rel=1e-12)


def test_relative_gap_at_zero_costs():
    rng = np.random.default_rng(6)
    B, g, h, c = dense_program(rng, 4, 2.0, 2.0)
    z = sym_cone(rng)
    r = sdp_ipm._residuals(B, sdp_ipm._h(B), np.zeros(4), z, Cone(np.zeros(ML), np.zeros((K, 3)), [np.zeros((N, N))]))
    assert r.pcost == 0.0 and r.dcost == 0.0 and r.gap == 0.0 and r.relgap == np.inf


# ----------------------------------------------------------------------------- _verdict


def res(pres=0.0, dres=0.0, gap=0.0, relgap=0.0, dcost=-1.0, rd=None):
    """A _Res of a linear cost (G^T z = rd - c, -h z = dcost)."""
    rd = np.zeros(3) if rd is None else rd
    return sdp_ipm._Res(rd=rd, rp=None, gap=gap, pcost=-1.0, dcost=dcost, pres=pres, dres=dres, relgap=relgap,
                        gtz=rd - C3.c, hz=dcost)


C3 = SimpleNamespace(c=np.array([0.0, 3.0, -4.0]))  # |c| = 5


@pytest.mark.parametrize("kw,tols,want", [
    ({"pres": 2e-6, "dres": 2e-6, "gap": 3e-7, "relgap": 1.0}, (2e-6, 3e-7, 1e-9), "optimal"),  # each tolerance its own
    ({"pres": 2e-6, "dres": 2e-6, "gap": 1.0, "relgap": 1e-9}, (2e-6, 3e-7, 1e-9), "optimal"),
    ({"pres": 2.1e-6}, (2e-6, 3e-7, 1e-9), None),
    ({"dres": 2.1e-6}, (2e-6, 3e-7, 1e-9), None),
    ({"gap": 3.1e-7, "relgap": 1.1e-9}, (2e-6, 3e-7, 1e-9), None),
    ({"gap": 3e-7, "relgap": 5.0, "pres": 1e-7}, (1e-7, 3e-7, 1e-9), "optimal"),
    ({"gap": 1e-9, "relgap": 5.0}, (1e-7, 3e-7, 1e-9), "optimal"),   # below the absolute gap alone
    ({"gap": 5.0, "relgap": 1e-10}, (1e-7, 3e-7, 1e-9), "optimal"),  # below the relative gap alone
    ({"gap": -np.inf}, (1e-8, 1e-8, 1e-8), "error"),
    ({"relgap": np.nan, "gap": 1.0}, (1e-8, 1e-8, 1e-8), None),  # relgap is not a finiteness test
])
def test_verdict_tolerances_are_each_their_own(kw, tols, want):
    assert sdp_ipm._verdict(C3, res(**kw), *tols) == want


def test_verdict_infeasibility_scales_with_dcost():
    """|rd - c| <= feastol * dcost with dcost 4: the certificate's residual edge at 4 feastol."""
    big = {"pres": 1.0, "gap": 1.0, "relgap": 1.0, "dcost": 4.0}
    edge = C3.c + np.array([4e-6, 0.0, 0.0])
    assert sdp_ipm._verdict(C3, res(rd=edge, **big), 1e-6, 1e-8, 1e-8) == "infeasible"
    assert sdp_ipm._verdict(C3, res(rd=C3.c + np.array([4.01e-6, 0.0, 0.0]), **big), 1e-6, 1e-8, 1e-8) is None
    assert sdp_ipm._verdict(C3, res(rd=C3.c, **{**big, "dcost": -4.0}), 1e-6, 1e-8, 1e-8) is None
    assert sdp_ipm._verdict(C3, res(rd=C3.c, **{**big, "dcost": 1e-300}), 1e-6, 1e-8, 1e-8) == "infeasible"
    # optimal takes precedence over infeasible when both hold
    both = res(rd=C3.c, pres=0.0, dres=0.0, gap=0.0, relgap=0.0, dcost=4.0)
    assert sdp_ipm._verdict(C3, both, 1e-6, 1e-8, 1e-8) == "optimal"


def test_relative_gap_over_a_small_positive_dual_cost():
    """pcost >= 0 and 0 < dcost < 1: relgap = gap / dcost (not inf)."""
    rng = np.random.default_rng(8)
    B, g, h, c = dense_program(rng, 4, 2.0, 2.0)
    z = sym_cone(rng)
    zv = vec(z) * np.sign(-h @ vec(z))
    zv *= 0.25 / (-h @ zv)  # dcost = 0.25
    z, s = unvec(zv), unvec(zv.copy())
    x = np.zeros(4)  # pcost = 0
    r = sdp_ipm._residuals(B, sdp_ipm._h(B), x, s, z)
    assert r.pcost == 0.0 and r.dcost == pytest.approx(0.25, rel=1e-12)
    assert r.relgap == pytest.approx((zv @ zv) / 0.25, rel=1e-12)


@pytest.mark.parametrize("kw,want", [
    ({"gap": 1e308, "dres": 1e308, "pres": 1.0}, "error"),      # the sum overflows: not finite
    ({"gap": 1e308, "pres": 1e308}, "error"),
    ({"gap": 1e200, "pres": 1e200, "relgap": 1.0}, None),       # huge but finite: iterate on
    ({"pres": 1e200, "dres": 1e200, "relgap": 1.0}, None),
    ({"gap": np.inf, "pres": 0.0}, "error"),
])
def test_verdict_error_is_a_residual_sum_that_is_not_finite(kw, want):
    assert sdp_ipm._verdict(C3, res(**kw), 1e-8, 1e-8, 1e-8) == want
