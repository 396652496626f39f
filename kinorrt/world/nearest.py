"""Dynamic Euclidean nearest-neighbour index: brute force while small, then static k-d trees
plus a brute-force buffer.

Points live in one growing coordinate-major array ``(dim, capacity)`` in insertion order (ids
0..N-1), so a brute-force scan is a few contiguous vector operations. Up to ``brute_max``
points (default 8192: in 2-D and 3-D such a scan costs less than a tree query and merging
its answer) nothing else is kept: a query is one scan. Beyond that the points are covered by a
big ``cKDTree`` over ``[0, a)``, possibly a small one over ``[a, b)``, and an unindexed
buffer ``[b, N)`` scanned by brute force. Without a small tree the buffer grows to
``brute_max`` points; then either the big tree is rebuilt over everything (when the points
after it exceed ``fraction`` of it) or a small tree is built over them, which from then on
is rebuilt whenever its buffer exceeds ``buffer_size``. So up to ``brute_max / fraction``
points a query costs one tree and one scan; beyond, two trees and a scan. Rebuilding is
amortised O(log n / fraction) per insertion for the big tree and O(fraction * n log n /
buffer_size) for the small one.

Queries avoid ``cKDTree.query`` (about 10 us of fixed overhead per call): radius queries use
``query_ball_point(..., return_sorted=False)`` (a few us), and ``nearest`` scans the buffer,
then asks the trees for the points within a radius guessed from recent answers (capped by
the buffer's best distance). The answer is exact whenever the best distance found is within
that radius (every point within it was seen); otherwise the trees are queried exactly.
Distances of candidates are always recomputed with numpy, so answers do not depend on the
tree's rounding.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kinorrt.errors import UsageError
from kinorrt.kernels import within_scan

_INFLATE = 1.0 + 1e-9      # radius queries used as candidate filters are widened by this
_SURE = 1.0 + 5e-10       # ... and certify every point within this factor of the radius


class NearestIndex:
    """Insert points of dimension ``dim``; query nearest, k nearest and radius neighbours.

    Distances are Euclidean; ties between equidistant points are broken towards the lower id.
    """

    def __init__(self, dim: int, buffer_size: int = 1024, fraction: float = 1 / 64,
                 brute_max: int = 8192):
        if int(dim) != dim or dim < 1:
            raise UsageError("dim", f"expected a positive integer, got {dim!r}")
        if buffer_size < 1 or not 0 < fraction <= 1 or brute_max < 0:
            raise UsageError("buffer_size, fraction, brute_max", "expected buffer_size >= 1, "
                             f"0 < fraction <= 1 and brute_max >= 0, got {buffer_size}, {fraction}, {brute_max}")
        self.dim, self.buffer_size, self.fraction = int(dim), int(buffer_size), fraction
        self.brute_max = int(brute_max)
        self._X = np.empty((self.dim, 64))
        self._n = 0
        self._trees: list[tuple[int, cKDTree]] = []      # (first id, tree) for big, small
        self._b = 0                                      # first id in the buffer
        self._guess = np.inf                             # radius guess for nearest()
        self._scan = within_scan()                       # C scan for within(), or None

    def __len__(self) -> int:
        return self._n

    @property
    def points(self) -> np.ndarray:
        """Read-only view (N, dim) of the points in id order."""
        v = self._X[:, : self._n].T
        v.flags.writeable = False
        return v

    def add(self, p) -> int:
        """Insert point ``p`` (dim,) and return its id."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.dim,) or not np.isfinite(p).all():
            raise UsageError("point", f"expected {self.dim} finite numbers, got {p!r}")
        n = self._n
        if n == self._X.shape[1]:
            grown = np.empty((self.dim, 2 * n))
            grown[:, :n] = self._X[:, :n]
            self._X = grown
        self._X[:, n] = p
        self._n = n + 1
        if self._n - self._b > (self.buffer_size if len(self._trees) > 1 else self.brute_max):
            self._rebuild()
        return n

    def extend(self, P) -> np.ndarray:
        """Insert the rows of ``P`` (K, dim); return their ids."""
        return np.array([self.add(p) for p in np.asarray(P, dtype=float)], dtype=int)

    def _rebuild(self) -> None:
        big = self._trees[0][1].n if self._trees else 0
        start = 0 if self._n - big > self.fraction * big else big   # 0: the big tree
        tree = cKDTree(self._X[:, start: self._n].T, balanced_tree=False,  # copies the rows
                       compact_nodes=False)
        self._trees = ([] if start == 0 else self._trees[:1]) + [(start, tree)]
        self._b = self._n

    def _query(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dim,):
            raise UsageError("query", f"expected shape ({self.dim},), got {q.shape}")
        if self._n == 0:
            raise UsageError("query", "the NearestIndex is empty: add a point first")
        return q

    def _d2(self, q, lo: int, hi: int) -> np.ndarray:
        """Squared distances from ``q`` to the points with ids in [lo, hi)."""
        X = self._X
        t = X[0, lo:hi] - q[0]
        d2 = t * t
        for i in range(1, self.dim):
            t = X[i, lo:hi] - q[i]
            t *= t
            d2 += t
        return d2

    def _d2_ids(self, q, ids) -> np.ndarray:
        D = self._X[:, ids] - q[:, None]
        D *= D
        return D.sum(0)

    def _ball(self, q, r: float):
        """Ids (unsorted array, or None) of the tree points within ``r`` of ``q``."""
        out = None
        for start, tree in self._trees:
            got = tree.query_ball_point(q, r, return_sorted=False)
            if got:
                a = np.array(got, dtype=np.intp)
                if start:
                    a += start
                out = a if out is None else np.concatenate([out, a])
        return out

    def _best(self, q, ids, best_d2: float, best: int) -> tuple[float, int]:
        """Nearest of the tree candidates ``ids`` and the buffer's (best_d2, best); ties go
        to the lower id (tree ids are below buffer ids)."""
        ids.sort()
        d2 = self._d2_ids(q, ids)
        j = int(d2.argmin())
        if d2[j] <= best_d2:
            return float(d2[j]), int(ids[j])
        return best_d2, best

    def nearest(self, q) -> int:
        """Id of the point nearest to ``q``."""
        q = self._query(q)
        b, n = self._b, self._n
        best_d2, best = np.inf, -1
        if n > b:
            d2 = self._d2(q, b, n)
            j = int(d2.argmin())
            best_d2, best = float(d2[j]), b + j
        if not self._trees:
            return best
        if n > b:                    # the buffer's best, scaled to the density of all points
            db = best_d2 ** 0.5
            rho = min(db, 3.0 * db * ((n - b) / n) ** (1.0 / self.dim))
        else:
            rho = self._guess
        if not rho < np.inf:                            # no guess yet: one exact query
            rho = min(tree.query(q)[0] for _, tree in self._trees)
        for attempt in range(2):
            found = self._ball(q, rho * _INFLATE)
            if found is not None:
                best_d2, best = self._best(q, found, best_d2, best)
            if best_d2 <= (rho * _SURE) ** 2:           # every point within rho was seen
                break
            # not certified: the exact nearest distance from the trees, then the ball again
            rho = min([best_d2 ** 0.5] + [tree.query(q)[0] for _, tree in self._trees])
        self._guess = 3.0 * best_d2 ** 0.5
        return best

    def knearest(self, q, k: int) -> np.ndarray:
        """Ids of the ``min(k, N)`` points nearest to ``q``, nearest first."""
        q = self._query(q)
        if k < 1:
            raise UsageError("k", f"expected k >= 1, got {k}")
        ids = [np.arange(self._b, self._n)]
        for start, tree in self._trees:
            _, i = tree.query(q, k=min(k, tree.n))
            ids.append(start + np.atleast_1d(i))
        ids = np.concatenate(ids)
        d2 = self._d2_ids(q, ids)
        kth = np.partition(d2, min(k, len(d2)) - 1)[min(k, len(d2)) - 1]
        if self._trees:         # points tied with the k-th may be missing from a tree's k
            ball = self._ball(q, np.sqrt(kth) * _INFLATE)
            ids = np.unique(np.concatenate([ids[d2 < kth], np.arange(self._b, self._n)]
                                           + ([] if ball is None else [ball])))
            d2 = self._d2_ids(q, ids)
        order = np.lexsort((ids, d2))[:k]
        return ids[order].astype(int)

    def within(self, q, r: float) -> np.ndarray:
        """Ids (ascending) of all points at distance <= ``r`` from ``q``."""
        q = self._query(q)
        if not r >= 0:
            raise UsageError("r", f"expected r >= 0, got {r}")
        if not self._trees:                             # one scan, ascending already
            if self._scan is not None:
                return self._scan(self._X, 0, self._n, q, r * r)
            return np.flatnonzero(self._d2(q, 0, self._n) <= r * r)
        res = self._ball(q, r)
        if self._n > self._b:
            if self._scan is not None:
                hit = self._scan(self._X, self._b, self._n, q, r * r)
            else:
                hit = np.flatnonzero(self._d2(q, self._b, self._n) <= r * r) + self._b
            if hit.size:
                res = hit if res is None else np.concatenate([res, hit])
        if res is None:
            return np.empty(0, dtype=np.intp)
        res.sort()
        return res
