"""NearestIndex against brute force, on random data and on integer grids with many ties."""
import numpy as np
import pytest

from kinorrt.errors import UsageError
from kinorrt.world.nearest import NearestIndex


def brute_d(P, q):
    return np.sqrt(((P - q) ** 2).sum(1))


def check_all(idx, P, rng, queries, k=5, r=1.0):
    for q in queries:
        d = brute_d(P, q)
        i = idx.nearest(q)
        assert d[i] == d.min()
        got = idx.knearest(q, k)
        assert len(got) == min(k, len(P)) and len(set(got)) == len(got)
        np.testing.assert_array_equal(d[got], np.sort(d)[: len(got)])
        np.testing.assert_array_equal(idx.within(q, r), np.flatnonzero(d <= r))


@pytest.mark.parametrize("dim", [1, 2, 3, 6])
def test_random_interleaved_against_brute_force(dim):
    rng = np.random.default_rng(dim)
    idx = NearestIndex(dim, buffer_size=16, fraction=0.25, brute_max=100)
    P = rng.uniform(-5, 5, (1500, dim))
    for n in range(len(P)):
        assert idx.add(P[n]) == n
        if n % 97 == 0 or n < 40:
            check_all(idx, P[: n + 1], rng, rng.uniform(-6, 6, (3, dim)), k=7, r=1.5)
    assert len(idx) == len(P)
    np.testing.assert_array_equal(idx.points, P)
    assert len(idx._trees) == 2 and len(idx) - idx._b <= 16


def test_ties_on_integer_grid():
    rng = np.random.default_rng(7)
    idx = NearestIndex(2, buffer_size=8, fraction=0.5, brute_max=0)
    G = rng.integers(0, 6, (600, 2)).astype(float)       # many duplicates and equal distances
    for n, p in enumerate(G):
        idx.add(p)
        if n % 23 == 0:
            Q = rng.integers(0, 6, (4, 2)) + rng.choice([0.0, 0.5], (4, 2))
            check_all(idx, G[: n + 1], rng, Q, k=9, r=2.0)   # r hits points exactly at r


@pytest.mark.parametrize("dim", [2, 3])
def test_default_scans_below_brute_max_and_matches_brute_force(dim):
    """The default index scans (no tree) up to brute_max points, then builds trees; both
    answer like brute force, ties (integer grid) included."""
    rng = np.random.default_rng(11)
    idx = NearestIndex(dim)
    G = rng.integers(0, 12, (idx.brute_max + 300, dim)).astype(float)
    for n, p in enumerate(G):
        idx.add(p)
        if n in (0, 5, 1000, idx.brute_max - 1, idx.brute_max + 299):
            assert bool(idx._trees) == (n >= idx.brute_max)
            Q = rng.integers(0, 12, (4, dim)) + rng.choice([0.0, 0.5], (4, dim))
            check_all(idx, G[: n + 1], rng, Q, k=9, r=2.0)


def test_nearest_tie_prefers_lower_id_across_levels():
    idx = NearestIndex(2, buffer_size=4, brute_max=0)
    for _ in range(30):
        idx.add([1.0, 0.0])
    idx.add([-1.0, 0.0])
    assert idx.nearest([0.0, 0.0]) < 30
    ids = idx.knearest([0.0, 0.0], 40)
    assert len(ids) == 31 and ids[0] == 0


def test_extend_points_view_and_errors():
    idx = NearestIndex(3)
    with pytest.raises(UsageError, match="empty"):
        idx.nearest([0, 0, 0])
    ids = idx.extend(np.eye(3))
    np.testing.assert_array_equal(ids, [0, 1, 2])
    with pytest.raises(ValueError):
        idx.points[0, 0] = 5.0
    with pytest.raises(UsageError, match="expected 3 finite"):
        idx.add([1.0, np.nan, 0.0])
    with pytest.raises(UsageError, match="shape"):
        idx.nearest([0.0, 0.0])
    with pytest.raises(UsageError, match="k >= 1"):
        idx.knearest([0, 0, 0], 0)
    with pytest.raises(UsageError, match="r >= 0"):
        idx.within([0, 0, 0], -1.0)
    with pytest.raises(UsageError, match="dim"):
        NearestIndex(0)
    with pytest.raises(UsageError, match="brute_max"):
        NearestIndex(2, brute_max=-1)
    assert idx.within([9, 9, 9], 0.1).size == 0


@pytest.mark.parametrize("brute_max", [0, 2048, 10000])
def test_growth_beyond_initial_capacity_keeps_trees_valid(brute_max):
    rng = np.random.default_rng(3)
    idx = NearestIndex(2, buffer_size=32, fraction=0.125, brute_max=brute_max)
    P = rng.normal(size=(5000, 2))
    idx.extend(P)
    assert bool(idx._trees) is (brute_max < 5000)
    check_all(idx, P, rng, rng.normal(size=(20, 2)), k=12, r=0.2)


def test_nearest_radius_guess_fallbacks():
    """Clustered data and far queries defeat the radius guessed for nearest(): the answer
    must still be exact (the trees are then queried exactly), with ties to the lower id."""
    rng = np.random.default_rng(5)
    idx = NearestIndex(2, buffer_size=64, fraction=0.25, brute_max=0)
    far = rng.uniform(-100, 100, (40, 2))
    P = np.vstack([rng.normal(0, 0.01, (3000, 2)), far, rng.normal(50, 0.01, (200, 2))])
    idx.extend(P)
    queries = np.vstack([rng.uniform(-120, 120, (60, 2)), rng.normal(0, 0.02, (30, 2)),
                         rng.normal(50, 0.5, (30, 2))])
    for q in rng.permutation(queries):            # alternate near and far queries
        d = brute_d(P, q)
        assert d[idx.nearest(q)] == d.min()
    dup = NearestIndex(2, buffer_size=8, brute_max=0)
    for _ in range(3):
        dup.extend(np.zeros((50, 2)))             # equal points in both trees and the buffer
        assert dup.nearest([1.0, 1.0]) == 0 and dup.nearest([0.0, 0.0]) == 0
        np.testing.assert_array_equal(dup.knearest([0.5, 0.0], 5), np.arange(5))
