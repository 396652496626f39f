"""Dynamic Euclidean nearest-neighbour index: static k-d trees plus a brute-force buffer.

Points live in one growing array in insertion order (ids 0..N-1). They are covered by a big
``cKDTree`` over ``[0, a)``, a small one over ``[a, b)`` and an unindexed buffer ``[b, N)``.
When the buffer exceeds ``buffer_size`` the small tree is rebuilt to absorb it; when the small
tree exceeds ``fraction`` of the big one, the big tree is rebuilt over everything. A query is
two tree queries plus a numpy scan of at most ``buffer_size`` points. Rebuilding the big
tree is geometric (amortised O(log n / fraction) per insertion); the small tree costs
amortised O(fraction * n log n / buffer_size), a few microseconds at 100k points.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


class NearestIndex:
    """Insert points of dimension ``dim``; query nearest, k nearest and radius neighbours.

    Distances are Euclidean; ties between equidistant points are broken deterministically
    (towards the lower id across the trees and the buffer, by the tree's order within one).
    """

    def __init__(self, dim: int, buffer_size: int = 256, fraction: float = 0.125):
        if int(dim) != dim or dim < 1:
            raise ValueError(f"dim: expected a positive integer, got {dim!r}")
        if buffer_size < 1 or not 0 < fraction <= 1:
            raise ValueError(f"expected buffer_size >= 1 and 0 < fraction <= 1, got "
                             f"{buffer_size}, {fraction}")
        self.dim, self.buffer_size, self.fraction = int(dim), int(buffer_size), fraction
        self._pts = np.empty((64, self.dim))
        self._n = 0
        self._trees: list[tuple[int, cKDTree]] = []      # (first id, tree) for big, small
        self._b = 0                                      # first id in the buffer

    def __len__(self) -> int:
        return self._n

    @property
    def points(self) -> np.ndarray:
        """Read-only view (N, dim) of the points in id order."""
        v = self._pts[: self._n]
        v.flags.writeable = False
        return v

    def add(self, p) -> int:
        """Insert point ``p`` (dim,) and return its id."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.dim,) or not np.isfinite(p).all():
            raise ValueError(f"point: expected {self.dim} finite numbers, got {p!r}")
        if self._n == self._pts.shape[0]:
            grown = np.empty((2 * self._n, self.dim))
            grown[: self._n] = self._pts[: self._n]
            self._pts = grown
        self._pts[self._n] = p
        self._n += 1
        if self._n - self._b > self.buffer_size:
            self._rebuild()
        return self._n - 1

    def extend(self, P) -> np.ndarray:
        """Insert the rows of ``P`` (K, dim); return their ids."""
        return np.array([self.add(p) for p in np.asarray(P, dtype=float)], dtype=int)

    def _rebuild(self) -> None:
        big = self._trees[0][1].n if self._trees else 0
        small_start = big
        if self._n - big > self.fraction * big:
            small_start = 0                              # rebuild the big tree
        # the tree keeps a view of the rows (no copy): inserted rows are never modified
        tree = cKDTree(self._pts[small_start: self._n], balanced_tree=False)
        self._trees = ([] if small_start == 0 else self._trees[:1]) + [(small_start, tree)]
        self._b = self._n

    def _query(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dim,):
            raise ValueError(f"query: expected shape ({self.dim},), got {q.shape}")
        if self._n == 0:
            raise LookupError("query on an empty NearestIndex")
        return q

    def _buffer_d2(self, q) -> np.ndarray:
        diff = self._pts[self._b: self._n] - q
        return np.einsum("ij,ij->i", diff, diff)

    def nearest(self, q) -> int:
        """Id of the point nearest to ``q``."""
        q = self._query(q)
        best_d, best = np.inf, -1
        for start, tree in self._trees:
            dist, i = tree.query(q)
            if dist < best_d:
                best_d, best = dist, start + int(i)
        if self._n > self._b:
            d2 = self._buffer_d2(q)
            j = int(d2.argmin())
            if np.sqrt(d2[j]) < best_d:
                best = self._b + j
        return best

    def knearest(self, q, k: int) -> np.ndarray:
        """Ids of the ``min(k, N)`` points nearest to ``q``, nearest first."""
        q = self._query(q)
        if k < 1:
            raise ValueError(f"k: expected k >= 1, got {k}")
        ids, dists = [], []
        for start, tree in self._trees:
            dist, i = tree.query(q, k=min(k, tree.n))
            ids.append(start + np.atleast_1d(i))
            dists.append(np.atleast_1d(dist))
        if self._n > self._b:
            ids.append(np.arange(self._b, self._n))
            dists.append(np.sqrt(self._buffer_d2(q)))
        ids, dists = np.concatenate(ids), np.concatenate(dists)
        order = np.lexsort((ids, dists))[:k]
        return ids[order].astype(int)

    def within(self, q, r: float) -> np.ndarray:
        """Ids (ascending) of all points at distance <= ``r`` from ``q``."""
        q = self._query(q)
        if not r >= 0:
            raise ValueError(f"r: expected r >= 0, got {r}")
        out = [start + np.asarray(tree.query_ball_point(q, r), dtype=int)
               for start, tree in self._trees]
        if self._n > self._b:
            out.append(self._b + np.flatnonzero(self._buffer_d2(q) <= r * r))
        return np.sort(np.concatenate(out)) if out else np.empty(0, dtype=int)
