"""`GridIndex`: a uniform-grid nearest-neighbour index in C for low-dimensional sampled
subspaces whose query radius shrinks as the tree grows (the converging planner's
Karaman-Frazzoli radius).

`kinorrt.world.nearest.NearestIndex` answers a radius query with up to two ``cKDTree`` calls
and a scan (20-35 us per call at 10k-100k points in 2-D, most of it the trees' per-call
overhead and the conversion of their lists); here one C call (``kr_grid_within``,
``kinorrt/kernels/csrc/grid.c``) walks the cells of q +- r (4-10 us). The points live in
one coordinate-major array in insertion order (ids 0..N-1) as in NearestIndex. The grid
stores them by cell (a counting sort: ids and coordinates contiguous per cell, so a cell is
one sequential read), and the points added since in per-cell linked lists; it is rebuilt
when those outnumber the stored ones, and when a radius query asks for r below the cell
side (then with side r / 2, so a query scans at most (2 r + 2 side)^d, 2-3x the ball's
box; the converging planner's radius halves only when the tree grows about 4-8x), with at
most ``max(START_CELLS^d, CELLS_PER_POINT N)`` cells. Coordinates are binned into the box
given at construction (the sampling box), points outside it into the boundary cells.
Same answers as NearestIndex: within is exact (squared distances summed in
NearestIndex._d2's order, compared with r * r), ids ascending; nearest breaks ties towards
the lower id.

`make_index` returns a GridIndex where it applies (the kernels built, 1 to MAX_DIM
dimensions, a box of positive widths) and a NearestIndex otherwise.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.kernels import enabled, library
from kinorrt.steering.carray import address
from kinorrt.world.nearest import NearestIndex

MAX_DIM = 3           # GridIndex up to this dimension (cells per query grow as 3^d)
MAX_CELLS = 1 << 22   # cells of a grid at most (8 bytes each)
START_CELLS = 64      # cells along the widest axis before the first radius query
CELLS_PER_POINT = 4   # a finer grid waits for more points


def make_index(dim: int, lower, upper):
    """A `GridIndex` over the box [lower, upper] when the kernels are available and
    ``dim <= MAX_DIM``, else a `kinorrt.world.nearest.NearestIndex`."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    lib = library() if enabled() else None
    if lib is None or not 1 <= dim <= MAX_DIM or lower.shape != (dim,) or \
            upper.shape != (dim,) or not np.all(np.isfinite(upper - lower)) or \
            not np.all(upper > lower):
        return NearestIndex(dim)
    return GridIndex(dim, lower, upper, lib)


class GridIndex:
    """Insert points of dimension ``dim``; query nearest and radius neighbours (see the
    module doc). Distances are Euclidean; ties towards the lower id."""

    def __init__(self, dim: int, lower, upper, lib=None):
        lib = lib if lib is not None else library()
        if lib is None:
            raise UsageError("lib", "GridIndex needs the compiled kernels; use make_index")
        self.dim = int(dim)
        self.lower = np.ascontiguousarray(lower, dtype=float)
        self.width = np.ascontiguousarray(upper, dtype=float) - self.lower
        self._lib = lib
        self._X = np.empty((self.dim, 1024))
        self._next = np.empty(1024, dtype=np.int64)
        self._out = np.empty(1024, dtype=np.int64)
        self._d2 = np.empty(1)
        self._n = 0
        self._m = 0                    # points stored by cell at the last build
        self._q = np.empty(self.dim)
        self._retry = 0
        self._grid(float(self.width.max()) / START_CELLS)

    def __len__(self) -> int:
        return self._n

    @property
    def points(self) -> np.ndarray:
        """Read-only view (N, dim) of the points in id order."""
        v = self._X[:, : self._n].T
        v.flags.writeable = False
        return v

    @property
    def side(self) -> float:
        """The cell side."""
        return self._side

    def _grid(self, side: float) -> None:
        """Rebuild the grid with cells of ``side``, or fewer, larger cells: at most
        ``max(START_CELLS^d, CELLS_PER_POINT N)`` (memory) and MAX_CELLS; a grid held
        coarser by these is rebuilt finer once N has doubled. Every point is stored by cell
        (`kr_grid_build`)."""
        limit = min(MAX_CELLS, max(START_CELLS ** self.dim, CELLS_PER_POINT * self._n))
        cells = np.maximum(1, np.ceil(self.width / side)).astype(np.int64)
        self._retry = 0
        while int(np.prod(cells)) > limit:
            side *= 1.25
            cells = np.maximum(1, np.ceil(self.width / side)).astype(np.int64)
            self._retry = 2 * self._n
        self._side = side
        self._nc = cells
        self._g = np.concatenate([self.lower, np.full(self.dim, 1.0 / side), [side]])
        k, n = int(np.prod(cells)), self._n
        self._head = np.empty(k, dtype=np.int64)
        self._start = np.empty(k + 1, dtype=np.int64)
        self._sid = np.empty(max(n, 1), dtype=np.int64)
        self._sxy = np.empty((max(n, 1), self.dim))
        self._lib.kr_grid_build(address(self._X), self._X.shape[1], self.dim, n,
                                address(self._g), address(self._nc), address(self._start),
                                address(self._sid), address(self._sxy), address(self._head),
                                address(self._out))
        self._m = n
        self._ptrs()

    def _ptrs(self) -> None:
        self._hp, self._np, self._xp = address(self._head), address(self._next), \
            address(self._X)
        self._gp, self._ncp, self._op = address(self._g), address(self._nc), \
            address(self._out)
        self._qp, self._dp = address(self._q), address(self._d2)
        self._sp, self._ip, self._xyp = address(self._start), address(self._sid), \
            address(self._sxy)

    def add(self, p) -> int:
        """Insert point ``p`` (dim,) and return its id; the points are stored by cell again
        once those added since the last build outnumber the stored ones (and 1024)."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.dim,) or not np.isfinite(p).all():
            raise UsageError("point", f"expected {self.dim} finite numbers, got {p!r}")
        n = self._n
        if n == self._X.shape[1]:
            X = np.empty((self.dim, 2 * n))
            X[:, :n] = self._X[:, :n]
            self._X = X
            self._next = np.concatenate([self._next, np.empty(n, dtype=np.int64)])
            self._out = np.empty(2 * n, dtype=np.int64)
            self._ptrs()
        self._X[:, n] = p
        self._n = n + 1
        if n - self._m >= max(1024, self._m):
            self._grid(self._side)
        else:
            self._lib.kr_grid_insert(self._hp, self._np, self._xp, self._X.shape[1],
                                     self.dim, n, n + 1, self._gp, self._ncp)
        return n

    def extend(self, P) -> np.ndarray:
        """Insert the rows of ``P`` (K, dim); return their ids."""
        return np.array([self.add(p) for p in np.asarray(P, dtype=float)], dtype=int)

    def _query(self, q) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dim,):
            raise UsageError("query", f"expected shape ({self.dim},), got {q.shape}")
        if self._n == 0:
            raise UsageError("query", "the GridIndex is empty: add a point first")
        self._q[:] = q

    def within(self, q, r: float) -> np.ndarray:
        """Ids (ascending) of all points at distance <= ``r`` from ``q``. A radius below
        the cell side rebuilds the grid with cells of half the radius (a query then scans
        about (2 r + 2 side)^d, at most 3^d times the ball's box)."""
        self._query(q)
        if not r >= 0:
            raise UsageError("r", f"expected r >= 0, got {r}")
        if not math.isfinite(r):
            return np.arange(self._n, dtype=np.int64)
        if 0 < r < self._side and self._n >= self._retry:
            self._grid(0.5 * r)
        m = self._lib.kr_grid_within(self._sp, self._ip, self._xyp, self._hp, self._np,
                                     self._xp, self._X.shape[1], self.dim, self._gp,
                                     self._ncp, self._qp, r, r * r, self._op)
        return self._out[:m].copy()

    def nearest(self, q) -> int:
        """Id of the point nearest to ``q``."""
        self._query(q)
        return int(self._lib.kr_grid_nearest(self._sp, self._ip, self._xyp, self._hp,
                                             self._np, self._xp, self._X.shape[1], self.dim,
                                             self._gp, self._ncp, self._qp, self._dp))

    def knearest(self, q, k: int) -> np.ndarray:
        """Ids of the ``min(k, N)`` points nearest to ``q``, nearest first (a scan)."""
        self._query(q)
        if k < 1:
            raise UsageError("k", f"expected k >= 1, got {k}")
        D = self._X[:, : self._n] - self._q[:, None]
        d2 = (D * D).sum(0)
        return np.lexsort((np.arange(self._n), d2))[:k].astype(int)
