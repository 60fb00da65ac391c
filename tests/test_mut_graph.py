"""coordinator/graph.py's star_lambda2 at the edges the mutation run found (issue #18): a
count of 0 is no leaf, and the Newton safeguards inside the bisection bracket matter when
the bracket spans many orders of magnitude (bisection alone does not converge in 100 steps).
Each against the dense eigensolve of the star or the two-leaf closed form.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from coordinator import graph


def star_eig(leaves: np.ndarray) -> float:
    q = leaves.size
    w = np.zeros((q + 1, q + 1))
    w[:q, q] = w[q, :q] = leaves
    lap = np.diag(w.sum(axis=1)) - w
    return float(np.sort(np.linalg.eigvalsh(lap))[1])


def two_leaf(a: float, b: float) -> float:
    """The root in (a, b) of a/(l - a) + b/(l - b) = 1 (stable form)."""
    s = a + b  # scaled by s: no overflow at 1e300
    return 3 * a * (b / s) / (1.0 + math.sqrt(1.0 - 3 * (a / s) * (b / s)))


@pytest.mark.parametrize("w,c,star", [
    ([0.1, 0.5, 0.7], [0, 1, 1], [0.5, 0.7]),      # the smallest weight held by no leaf
    ([0.1, 0.5, 0.7], [1, 0, 1], [0.1, 0.7]),      # the second smallest held by none
    ([0.1, 0.5], [0, 1], [0.5]),                   # one leaf left: 2 w
    ([0.0, 0.5, 0.7], [0, 2, 1], [0.5, 0.5, 0.7]),  # a weight 0 held by no leaf cuts nothing
    ([0.3, 0.2, 0.9], [2, 0, 3], [0.3, 0.3, 0.9, 0.9, 0.9]),
])
def test_star_lambda2_a_count_of_zero_is_no_leaf(w, c, star):
    got = graph.star_lambda2(np.array(w), np.array(c, dtype=float))
    assert got == pytest.approx(star_eig(np.array(star)), rel=1e-12)


def test_star_lambda2_zero_counts_everywhere_is_no_star():
    assert graph.star_lambda2(np.array([0.1, 0.5]), np.array([0.0, 0.0])) == 0.0


@pytest.mark.parametrize("a,b", [(1e-300, 1e300), (1e-200, 1e200), (1e-30, 1e30), (1e-12, 1e12), (3.0, 1e300)])
def test_star_lambda2_newton_across_a_wide_bracket(a, b):
    """(a, b) spans up to 600 decades: 100 bisection steps alone leave the root far behind, so
    a Newton step taken the wrong way, or a safeguard that lets it leave the bracket, or a
    stopping test that stops early, gives a wrong lambda2."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = graph.star_lambda2(np.array([a, b]))
        assert got == pytest.approx(two_leaf(a, b), rel=1e-12, abs=0.0)
        got = graph.star_lambda2(np.array([b, a, b]), np.array([1.0, 1.0, 2.0]))  # b held by 3
        assert a < got < b


def secular_root(w: np.ndarray, c: np.ndarray) -> float:
    """An independent, slow lambda2 of a star with distinct smallest leaves: plain bisections
    of sum_i c_i w_i / (lam - w_i) = 1 on the exponent, in Python floats, to the last bit
    (2000 decades need 63 halvings)."""
    w, c = w[np.argsort(w)], c[np.argsort(w)]
    lo, hi = math.log(w[0]), math.log(w[1])
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lam = math.exp(mid)
        if lam <= w[0] or lam >= w[1]:
            break
        if sum(ci * wi / (lam - wi) for wi, ci in zip(w, c)) > 1.0:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


@pytest.mark.parametrize("seed", range(4))
def test_star_lambda2_spread_stars(seed):
    """Leaves spread over 1e-250 .. 1e250 against the slow root (the eigensolve is accurate only
    to eps times the largest leaf)."""
    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(40):
            q = int(rng.integers(2, 7))
            w = 10.0 ** rng.uniform(-250, 250, q)
            c = rng.integers(1, 4, q).astype(float)
            c[np.argmin(w)] = 1.0  # a distinct smallest leaf: the root is inside (w_(1), w_(2))
            assert graph.star_lambda2(w, c) == pytest.approx(secular_root(w, c), rel=1e-12, abs=0.0)


def test_star_lambda2_tiny_leaf_against_many_heavy_leaves():
    """A leaf near 1e-300 against leaves up to 1e300 held by up to 1e6 leaves each: h' passes
    1e308 (no warning: the step is bisected), and a safeguard that takes a Newton step at or
    beyond the bracket's ends gives a root off in the 8th digit."""
    w = np.array([2.075654225877819e-194, 3.835948592068227e-298, 1.3843152314746627e-36, 9.420781649006407e+259,
                  1.78484326209252e-31, 3.1274090628170914e+69, 1.1071210412370355e+250, 3.276884018055085e+217,
                  7.4659486539795175e+143])
    c = np.array([3581.0, 1.0, 31057.0, 320.0, 17285.0, 22.0, 440720.0, 10.0, 55535.0])
    rng = np.random.default_rng(7)
    cases = [(w, c)]
    for _ in range(150):
        q = int(rng.integers(2, 10))
        w = np.concatenate([[10.0 ** rng.uniform(-300, 0)], 10.0 ** rng.uniform(0, 300, q - 1)])
        c = np.round(10.0 ** rng.uniform(0, 6, q))
        c[0] = 1.0
        cases.append((w, c))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for w, c in cases:
            assert graph.star_lambda2(w, c) == pytest.approx(secular_root(w, c), rel=1e-12, abs=0.0)


def test_star_lambda2_subnormal_leaves_without_a_warning():
    """A subnormal smallest leaf: the bracket runs out of floats next to it, and the secular
    function is not evaluated at the leaf (it was: a divide-by-zero warning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for w in ([5e-324, 1.0], [5e-324, 1e-300], [2e-323, 3e-323], [5e-324, 2e-323]):
            got = graph.star_lambda2(np.array(w))
            assert w[0] <= got < w[1]


def test_star_lambda2_a_zero_leaf_is_cut_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert graph.star_lambda2(np.array([0.0, 0.5, 0.7])) == 0.0
        assert graph.star_lambda2(np.array([0.5, 0.0]), np.array([3.0, 1.0])) == 0.0


@pytest.mark.parametrize("wide", [1e50, 1e100, 1e200])
def test_star_lambda2_newton_is_not_scaled_by_lam(wide):
    """Two leaves (s, s * wide), s = 8.000592...: the root is 1.5 s. A proposal lam * h / h'
    (for lam + h / h') is, in units of s, s * l * g(l) with g = h / h' ~ x - 2 x^2 (x = l - 1)
    at most 1/8 at l = 1.25: for s just above 8 it sits just above l in a narrow window below the
    root and is taken (inside the bracket) step after step, a bottleneck that crawls (under the
    old cap of 100 evaluations it returned 10.018, not 12.0009; without a cap it runs on)."""
    s = 8.000592016006696
    w = np.array([s, s * wide])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = graph.star_lambda2(w)
    assert got == pytest.approx(two_leaf(s, s * wide), rel=1e-12, abs=0.0)
    assert got == pytest.approx(secular_root(w, np.ones(2)), rel=1e-12, abs=0.0)
    assert got == pytest.approx(1.5 * s, rel=1e-6)


def _exact_root(w, c):
    """The secular root in exact rationals (70 halvings of (w_(1), w_(2)): far below an ulp)."""
    from fractions import Fraction

    order = sorted(range(len(w)), key=lambda i: w[i])
    ws, cs = [Fraction(w[i]) for i in order], [int(c[i]) for i in order]
    lo, hi = ws[0], ws[1]
    for _ in range(70):
        mid = (lo + hi) / 2
        if sum(ci * wi / (mid - wi) for wi, ci in zip(ws, cs)) > 1:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


@pytest.mark.parametrize("seed", range(3))
def test_star_lambda2_leaves_a_few_ulps_apart(seed):
    """The two smallest leaves 1-8 ulps apart, across the exponent range: no warning, an
    answer in [w_(1), w_(2)) within an ulp of the exact root (3 before Newton's convergence was
    tested ahead of the bracket: the bracket's 4e-16 stop left up to 3). (The geometric mean of the first
    bracket used to round onto w_(2): the secular function at its pole, a divide-by-zero
    warning, and w_(2) returned, ~2 ulps above the root.)"""
    from fractions import Fraction

    rng = np.random.default_rng(seed)
    for _ in range(150):
        a = 10.0 ** rng.uniform(-300, 300)
        k = int(rng.choice([1, 2, 3, 4, 6, 8]))
        w = [a, a + k * math.ulp(a)] + ([a * 10 ** rng.uniform(0, 3)] if rng.random() < 0.5 else [])
        c = [1.0] + [float(rng.choice([1, 2, 10, 1000, 10**6])) for _ in w[1:]]
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got = graph.star_lambda2(np.array(w), np.array(c))
        assert w[0] <= got < w[1], (w, c, got)
        root = _exact_root(w, c)
        assert abs(Fraction(got) - root) <= Fraction(math.ulp(float(root))), (w, c, got, float(root))


def _h_exact(w, c, lam: float):
    """sum_i c_i w_i / (lam - w_i) - 1 in exact rationals."""
    from fractions import Fraction

    x = Fraction(lam)
    return sum(int(ci) * Fraction(wi) / (x - Fraction(wi)) for wi, ci in zip(w, c)) - 1


def _spread_star(rng):
    q = int(rng.integers(2, 6))
    w = rng.uniform(0.1, 1.0, q) if rng.random() < 0.5 else 10.0 ** rng.uniform(-5, 5, q)
    c = np.round(10 ** rng.uniform(0, rng.choice([0.6, 6]), q))
    c[np.argmin(w)] = 1.0  # a distinct smallest leaf: the root is inside (w_(1), w_(2))
    return w, c


@pytest.mark.parametrize("seed", range(3))
def test_star_lambda2_is_within_an_ulp_of_the_root(seed):
    """The exact root lies strictly between the answer's neighbouring floats: h > 0 just below,
    h < 0 just above, in exact rationals. (Stopping on the bracket instead of on Newton's
    vanishing step left up to 3.25 ulps, e.g. the two leaves below; the top binade's leaves
    exercise the power-of-two bisection point without an overflow.)"""
    rng = np.random.default_rng(seed)
    stars = [(np.array([0.1729282270798313, 0.6475464343886066]), np.ones(2)),
             (np.array([1.5e308, 1.7e308]), np.ones(2)), (np.array([1.5, 4.0]), np.ones(2)),
             (np.array([1e-320, 1e-300]), np.ones(2)), (np.array([1e-322, 1.0, 2.0]), np.array([1.0, 2.0, 5.0]))]
    stars += [_spread_star(rng) for _ in range(150)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for w, c in stars:
            got = graph.star_lambda2(w, c)
            assert _h_exact(w, c, math.nextafter(got, 0.0)) > 0 > _h_exact(w, c, math.nextafter(got, math.inf)), (w, c, got)


def test_star_lambda2_newton_needs_few_evaluations():
    """Newton converges in a handful of evaluations of the secular function: bisection alone
    (a safeguard that rejects Newton's steps inside the bracket) takes 48 or more on these
    stars, and bisecting after a converged step rounded onto the bracket's end crawled ~25
    halvings back to it (28 on the first star)."""
    w = np.array([0.5637930049379278, 0.8245026313708421, 0.8271467107628444])
    assert graph._secular(w, np.ones(3), float(w[0]), float(w[1]))[1] <= 8
    rng = np.random.default_rng(4)
    counts = []
    for _ in range(300):
        w, c = _spread_star(rng)
        order = np.argsort(w)
        w, c = w[order], c[order]
        counts.append(graph._secular(w, c, float(w[0]), float(w[1]))[1])
    assert np.median(counts) <= 16 and max(counts) <= 45, (np.median(counts), max(counts))


def test_inside_is_strictly_inside_the_bracket():
    """graph._inside gives a float strictly between lo and hi, or lo when there is none: brackets
    whose upper end is the power of two halfway between the exponents (it is not taken), ends in
    the top binade (no overflow), subnormals, adjacent floats, and spans of 1e-300 .. 1e300."""
    cases = [(1.5, 4.0), (3.0, 4.0), (0.75, 1.0), (1.5e308, 1.7e308), (1e-310, 1e308), (5e-324, 1e-323),
             (5e-324, 1.5e-323), (1.0, math.nextafter(1.0, 2.0)), (1e-300, 1e300), (2.0 ** -1074, 2.0 ** 1023)]
    rng = np.random.default_rng(9)
    for _ in range(2000):
        a, b = sorted(10.0 ** rng.uniform(-320, 308, 2))
        cases.append((a, b))
        cases.append((a, a + int(rng.integers(1, 5)) * math.ulp(a)))
        cases.append((float(2.0 ** int(rng.integers(-1000, 1000))), b))
    for lo, hi in cases:
        if not lo < hi:
            continue
        got = graph._inside(lo, hi)
        if math.nextafter(lo, math.inf) == hi:
            assert got == lo
        else:
            assert lo < got < hi, (lo, hi, got)
    assert graph._inside(1.5, 4.0) == 2.75  # 4 = 2^((1 + 3) // 2) is hi itself: the middle
    assert graph._inside(1e-300, 1e300) == 1.0  # 2^((-996 + 997) // 2): the exponents halved


class _Counted(np.ndarray):
    """Leaf weights that count the divisions by (lam - w) (one per evaluation of the secular
    function: r = w / (lam - w)); r * r / w divides by w itself, which is not counted."""

    divisions = 0

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if ufunc is np.true_divide and inputs[0] is self:
            type(self).divisions += 1
        plain = [x.view(np.ndarray) if isinstance(x, _Counted) else x for x in inputs]
        return getattr(ufunc, method)(*plain, **kwargs)


def test_secular_reports_how_often_it_evaluated():
    """_secular's count is the number of evaluations of the secular function, counted here from
    the outside: 0 for adjacent smallest leaves (none is needed), and exactly the evaluations
    made on spread and wide stars."""
    rng = np.random.default_rng(12)
    stars = [(np.array([1.0, math.nextafter(1.0, 2.0), 3.0]), np.ones(3))]
    stars += [_spread_star(rng) for _ in range(40)]
    stars += [(10.0 ** np.sort(rng.uniform(-300, 300, 3)), np.array([1.0, 3.0, 10.0])) for _ in range(20)]
    for w, c in stars:
        order = np.argsort(w)
        w, c = w[order], c[order]
        counted = w.view(_Counted)
        _Counted.divisions = 0
        lam, count = graph._secular(counted, c, float(w[0]), float(w[1]))
        assert count == _Counted.divisions, (w, c, count, _Counted.divisions)
        assert lam == graph._secular(w, c, float(w[0]), float(w[1]))[0]
    assert graph._secular(stars[0][0], stars[0][1], 1.0, math.nextafter(1.0, 2.0)) == (1.0, 0)
