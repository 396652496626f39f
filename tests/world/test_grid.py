"""GridIndex (the converging planner's uniform grid in C, and its numpy twin) against brute
force: radius and nearest queries on random data with a shrinking radius (grid rebuilds,
points stored by cell and in lists), ties on integer grids, points and queries outside the
box, the twin against the C, and the fallback of make_index."""
import numpy as np
import pytest

from kinorrt.errors import UsageError
from kinorrt.kernels import enabled, library
from kinorrt.world import grid as gmod
from kinorrt.world.nearest import NearestIndex

HAVE_C = enabled() and library() is not None
needs_c = pytest.mark.skipif(not HAVE_C, reason="no C compiler, or KINORRT_KERNELS=0")


@pytest.fixture(params=["c", "numpy"])
def make(request):
    """GridIndex(dim, lower, upper) in C or as the numpy twin."""
    if request.param == "c" and not HAVE_C:
        pytest.skip("no C compiler, or KINORRT_KERNELS=0")
    lib = library() if request.param == "c" else None
    return lambda dim, lo, hi: gmod.GridIndex(dim, np.asarray(lo, float),
                                              np.asarray(hi, float), lib)


def brute(P, q):
    return ((P - q) ** 2).sum(1)


def check(idx, P, q, r):
    d2 = brute(P, q)
    np.testing.assert_array_equal(idx.within(q, r), np.flatnonzero(d2 <= r * r))
    assert idx.nearest(q) == int(np.lexsort((np.arange(len(P)), d2))[0])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_random_shrinking_radius_against_brute_force(dim, make):
    rng = np.random.default_rng(dim)
    lo, hi = np.zeros(dim), np.array([20.0, 10.0, 5.0][:dim])
    idx = make(dim, lo, hi)
    P = rng.uniform(lo - 1, hi + 1, (3000, dim))       # some points beyond the box
    P[200:210] = P[150]                                # duplicates
    sides = set()
    for n in range(len(P)):
        assert idx.add(P[n]) == n
        if n % 37 == 0 or n < 50:
            r = 1.5 * (np.log(n + 2) / (n + 2)) ** (1.0 / dim)
            for q in (rng.uniform(lo, hi), rng.uniform(lo - 3, hi + 3), P[n // 2]):
                check(idx, P[: n + 1], q, r)
            sides.add(idx.side)
    assert len(sides) >= 2 and idx._m < len(P)        # rebuilt, with points in the lists
    np.testing.assert_array_equal(idx.points, P)
    check(idx, P, P[9], 50.0)                     # more ids than the answer's first room
    got = idx.knearest(P[7], 4)
    np.testing.assert_array_equal(brute(P, P[7])[got], np.sort(brute(P, P[7]))[:4])


def test_ties_on_an_integer_grid_go_to_the_lower_id(make):
    idx = make(2, [0, 0], [10, 10])
    rng = np.random.default_rng(5)
    P = rng.integers(0, 11, (800, 2)).astype(float)
    for p in P:
        idx.add(p)
    idx.within(np.array([5.0, 5.0]), 0.7)             # cells of 0.35
    for q in rng.integers(0, 11, (60, 2)) + rng.choice([0.0, 0.5], (60, 2)):
        check(idx, P, q.astype(float), 1.0)
        check(idx, P, q.astype(float), 0.0)


def test_same_answers_as_nearest_index(make):
    rng = np.random.default_rng(11)
    a, b = make(2, [0, 0], [20, 20]), NearestIndex(2, brute_max=100)
    for n, p in enumerate(rng.uniform(0, 20, (2500, 2))):
        assert a.add(p) == b.add(p) == n
        if n % 50 == 0:
            q, r = rng.uniform(0, 20, 2), 3.0 * (np.log(n + 2) / (n + 2)) ** 0.5
            np.testing.assert_array_equal(a.within(q, r), b.within(q, r))
            assert a.nearest(q) == b.nearest(q)


def test_make_index_falls_back_and_bad_input_is_refused(monkeypatch, make):
    assert isinstance(gmod.make_index(4, np.zeros(4), np.ones(4)), NearestIndex)
    assert isinstance(gmod.make_index(2, [0, 0], [0, 1]), NearestIndex)
    monkeypatch.setenv("KINORRT_KERNELS", "0")
    idx = gmod.make_index(2, [0, 0], [1, 1])
    assert isinstance(idx, gmod.GridIndex) and idx._lib is None      # the numpy twin
    monkeypatch.delenv("KINORRT_KERNELS")
    assert (gmod.make_index(2, [0, 0], [1, 1])._lib is None) == (not HAVE_C)
    idx = make(2, [0, 0], [1, 1])
    with pytest.raises(UsageError, match="empty"):
        idx.nearest(np.zeros(2))
    with pytest.raises(UsageError, match="2 finite numbers"):
        idx.add([0.0, np.nan])
    idx.add([0.5, 0.5])
    with pytest.raises(UsageError, match="r >= 0"):
        idx.within(np.zeros(2), -1.0)
    with pytest.raises(UsageError, match=r"shape \(2,\)"):
        idx.within(np.zeros(3), 1.0)
    np.testing.assert_array_equal(idx.within(np.zeros(2), np.inf), [0])


def test_within_scored_counts_the_scores_below_the_limit(make):
    """within_scored: the ids of within (sorted when any score is below the limit) and the
    number with a[id] + b[id] < limit."""
    rng = np.random.default_rng(2)
    idx = make(2, [0, 0], [10, 10])
    P = rng.uniform(0, 10, (3000, 2))
    for p in P:
        idx.add(p)
    a, b = rng.uniform(0, 1, 4000), rng.uniform(0, 1, 4000)
    for q in rng.uniform(0, 10, (50, 2)):
        ids = np.flatnonzero(brute(P, q) <= 0.5 ** 2)
        for limit in (0.0, 0.8, 3.0):
            got, h = idx.within_scored(q, 0.5, a, b, limit)
            assert h == int(np.count_nonzero(a[ids] + b[ids] < limit))
            np.testing.assert_array_equal(np.sort(got), ids)
            if h:
                np.testing.assert_array_equal(got, ids)
        np.testing.assert_array_equal(idx.within(q, 0.5), ids)     # no scores left behind
        for limit in (0.0, 0.8, 3.0):
            got, pos = idx.within_hopeful(q, 0.5, a, b, limit)
            want = np.flatnonzero(a[ids] + b[ids] < limit)
            np.testing.assert_array_equal(pos, want)
            if len(pos):
                np.testing.assert_array_equal(got, ids)
    for q in rng.uniform(0, 10, (3, 2)):                 # answers longer than the first room
        got, pos = idx.within_hopeful(q, 20.0, a, b, 1.0)
        np.testing.assert_array_equal(got, np.arange(len(P)))
        np.testing.assert_array_equal(pos, np.flatnonzero(a[:len(P)] + b[:len(P)] < 1.0))


@needs_c
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_the_numpy_twin_answers_as_the_c(dim):
    """Both backends fed the same points: the same ids in the same order (within_scored: the
    same count, the same set, sorted by the twin), the same nearest, and the same grid (cell
    side, points stored by cell), with queries inside, outside and far from the box."""
    rng = np.random.default_rng(30 + dim)
    lo, hi = np.zeros(dim), np.array([20.0, 10.0, 5.0][:dim])
    a, b = gmod.GridIndex(dim, lo, hi, library()), gmod.GridIndex(dim, lo, hi, None)
    P = rng.uniform(lo - 1, hi + 1, (4000, dim))
    P[300:310] = P[250]
    s1, s2 = rng.uniform(0, 1, 5000), rng.uniform(0, 1, 5000)
    for n in range(len(P)):
        assert a.add(P[n]) == b.add(P[n]) == n
        if n % 11 == 0:
            r = 1.5 * (np.log(n + 2) / (n + 2)) ** (1.0 / dim)
            for q in (rng.uniform(lo, hi), rng.uniform(lo - 3, hi + 3), P[n // 2],
                      np.full(dim, 1e3)):
                np.testing.assert_array_equal(a.within(q, r), b.within(q, r))
                assert a.nearest(q) == b.nearest(q)
                (x, hx), (y, hy) = (g.within_scored(q, r, s1, s2, 0.9) for g in (a, b))
                assert hx == hy
                np.testing.assert_array_equal(np.sort(x), y)
                if hx:
                    np.testing.assert_array_equal(x, y)
                (x, px), (y, py) = (g.within_hopeful(q, r, s1, s2, 0.9) for g in (a, b))
                np.testing.assert_array_equal(px, py)
                assert len(px) == hx
            assert a.side == b.side and a._m == b._m
    assert a._m < len(P)
