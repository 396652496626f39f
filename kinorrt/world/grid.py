"""`GridIndex`: a uniform-grid nearest-neighbour index in C (with a numpy twin) for
low-dimensional sampled subspaces whose query radius shrinks as the tree grows (the
converging planner's Karaman-Frazzoli radius).

`kinorrt.world.nearest.NearestIndex` answers a radius query with up to two ``cKDTree`` calls
and a scan (20-35 us per call at 10k-100k points in 2-D, most of it the trees' per-call
overhead and the conversion of their lists); here one C call (``kr_grid_within``,
``kinorrt/kernels/csrc/grid.c``) walks the cells of q +- r (4-10 us). The points live in
one coordinate-major array in insertion order (ids 0..N-1) as in NearestIndex. The grid
stores them by cell (a counting sort: ids and coordinates contiguous per cell, so a cell is
one sequential read), and the points added since in per-cell linked lists (read at random:
at 30k points in 2-D, lists as long as the stored part made a query 3x slower); it is
rebuilt when those reach 1 / LIST_SHARE of the stored ones, and when a radius query asks
for r below the cell side (then with side r / 2, so a query scans at most
(2 r + 2 side)^d, 2-3x the ball's box; the converging planner's radius halves only when
the tree grows about 4-8x), with at most ``max(START_CELLS^d, CELLS_PER_POINT N)`` cells. Coordinates are binned into the box
given at construction (the sampling box), points outside it into the boundary cells.
Same answers as NearestIndex: within is exact (squared distances summed in
NearestIndex._d2's order, compared with r * r), ids ascending; nearest breaks ties towards
the lower id.

The numpy twin (without the kernels: no compiler, ``KINORRT_KERNELS=0``) keeps the same
cells, stored the same way (a stable sort by cell), and scans the points added since the last
build as one block instead of per-cell lists; its radius query reads each run of cells that
is contiguous along the last axis as one slice, and its nearest query asks radius queries of
doubling radius until one finds a point (then every point nearer was seen). Same answers as
the C, in the same order (within: ascending ids; within_scored: sorted even when no score
is below the limit).

`make_index` returns a GridIndex where it applies (1 to MAX_DIM dimensions, a box of
positive widths; the C kernel when built, else the numpy twin) and a NearestIndex otherwise.
"""
from __future__ import annotations

import ctypes
import itertools
import math

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.kernels import enabled, library
from kinorrt.kernels.layout import GridParams
from kinorrt.steering.carray import address
from kinorrt.world.nearest import NearestIndex

MAX_DIM = 3           # GridIndex up to this dimension (cells per query grow as 3^d)
MAX_CELLS = 1 << 22   # cells of a grid at most (8 bytes each)
START_CELLS = 64      # cells along the widest axis before the first radius query
CELLS_PER_POINT = 4   # a finer grid waits for more points
LIST_SHARE = 16       # points in the per-cell lists before a rebuild: 1 / LIST_SHARE of
LIST_MIN = 512        # the stored ones, at least LIST_MIN (rebuilds: O(N) each)


def make_index(dim: int, lower, upper):
    """A `GridIndex` over the box [lower, upper] when ``dim <= MAX_DIM`` (in C when the
    kernels are available, else its numpy twin), else a
    `kinorrt.world.nearest.NearestIndex`."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if not 1 <= dim <= MAX_DIM or lower.shape != (dim,) or \
            upper.shape != (dim,) or not np.all(np.isfinite(upper - lower)) or \
            not np.all(upper > lower):
        return NearestIndex(dim)
    return GridIndex(dim, lower, upper, library() if enabled() else None)


class GridIndex:
    """Insert points of dimension ``dim``; query nearest and radius neighbours (see the
    module doc). Distances are Euclidean; ties towards the lower id. ``lib``: the kernels'
    library (`kinorrt.kernels.library`), or None for the numpy twin."""

    def __init__(self, dim: int, lower, upper, lib=None):
        self.dim = int(dim)
        self.lower = np.ascontiguousarray(lower, dtype=float)
        self.width = np.ascontiguousarray(upper, dtype=float) - self.lower
        self._lib = lib
        self._p = GridParams()                 # every array below, as pointers
        self._pp = ctypes.addressof(self._p)
        self._X = np.empty((self.dim, 1024))
        self._next = np.empty(1024, dtype=np.int64)
        self._out = np.empty(1024, dtype=np.int64)    # a query's ids (grown to the largest)
        self._pos = np.empty(1024, dtype=np.int64)    # ... their positions (within_hopeful)
        self._d2 = np.empty(1)
        self._dp = address(self._d2)
        self._hope = np.zeros(1, dtype=np.int64)
        self._sa = self._sb = None     # the score arrays of the last within_scored
        self._n = 0
        self._m = 0                    # points stored by cell at the last build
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
        self._params()
        if self._lib is not None:
            tmp = np.empty(max(n, 1), dtype=np.int64)      # held over the call
            self._lib.kr_grid_build(self._pp, n, address(tmp))
        else:
            self._np_build(n)
        self._m = n

    def _np_bins(self, P) -> np.ndarray:
        """The cell of every row of P (K, dim), binned as kr_grid_build bins (clamped to
        the first / last cell along each axis, NaN to the first)."""
        g, nc, d = self._g, self._nc, self.dim
        cell = np.zeros(len(P), dtype=np.int64)
        for a in range(d):
            f = np.floor((P[:, a] - g[a]) * g[d + a])
            f = np.minimum(np.where(f >= 0.0, f, 0.0), float(nc[a] - 1))
            cell = cell * nc[a] + f.astype(np.int64)
        return cell

    def _np_build(self, n: int) -> None:
        """kr_grid_build in numpy: ids [0, n) by cell (ascending within a cell)."""
        cell = self._np_bins(self._X[:, :n].T)
        order = np.argsort(cell, kind="stable")
        self._sid[:n] = order
        self._sxy[:n] = self._X[:, order].T
        self._start[:] = np.searchsorted(cell[order], np.arange(len(self._start)))

    def _np_bin(self, a: int, x: float) -> int:
        """grid_bin of the C: the cell of coordinate x along axis a (clamped, NaN to 0)."""
        g, top = self._g, int(self._nc[a]) - 1
        v = (x - g[a]) * g[self.dim + a]
        if not v >= 0.0:
            return 0
        return top if v >= top else int(v)

    def _np_within(self, q, r2: float, r: float) -> np.ndarray:
        """kr_grid_within in numpy: the ids (ascending) within sqrt(r2) <= r of q."""
        d, nc = self.dim, self._nc
        lo = [self._np_bin(a, q[a] - r) for a in range(d)]
        hi = [self._np_bin(a, q[a] + r) for a in range(d)]
        ids = []
        for lead in itertools.product(*[range(lo[a], hi[a] + 1) for a in range(d - 1)]):
            base = 0
            for a, c in enumerate(lead):
                base = base * nc[a] + c
            base *= nc[d - 1]
            k0, k1 = self._start[base + lo[-1]], self._start[base + hi[-1] + 1]
            if k1 > k0:
                ids.append(self._sid[k0:k1][self._d2_rows(self._sxy[k0:k1], q) <= r2])
        if self._n > self._m:
            X, m, n = self._X, self._m, self._n
            t = X[0, m:n] - q[0]
            d2 = t * t
            for a in range(1, d):
                t = X[a, m:n] - q[a]
                d2 += t * t
            ids.append(np.flatnonzero(d2 <= r2) + m)
        if not ids:
            return np.zeros(0, dtype=np.int64)
        out = np.concatenate(ids)
        out.sort()
        return out

    def _d2_rows(self, P, q) -> np.ndarray:
        """Squared distances of the rows of P to q, summed in the order of the C."""
        t = P[:, 0] - q[0]
        d2 = t * t
        for a in range(1, self.dim):
            t = P[:, a] - q[a]
            d2 += t * t
        return d2

    def _np_nearest(self, q) -> int:
        """kr_grid_nearest in numpy: radius queries of doubling radius from one cell side
        until one finds a point (every point nearer than the nearest found lies within
        that radius); once the radius's cells cover the whole grid, a scan of all points."""
        r, d, nc = self._side, self.dim, self._nc
        while True:
            if all(self._np_bin(a, q[a] - r) == 0 and self._np_bin(a, q[a] + r) == nc[a] - 1
                   for a in range(d)):
                ids = np.arange(self._n)
                break
            ids = self._np_within(q, r * r, r)
            if len(ids):
                break
            r *= 2.0
        P = self._X[:, ids].T
        return int(ids[int(np.argmin(self._d2_rows(P, q)))])

    def _params(self) -> None:
        """The pointers and sizes of `GridParams`, after any array was replaced."""
        p = self._p
        for name in ("start", "sid", "head", "next", "nc", "sxy", "X", "g", "out", "hope",
                     "pos"):
            setattr(p, name, address(getattr(self, "_" + name)))
        p.cap, p.dim, p.nout = self._X.shape[1], self.dim, len(self._out)

    def add(self, p) -> int:
        """Insert point ``p`` (dim,) and return its id; the points are stored by cell again
        once those added since the last build reach 1 / LIST_SHARE of the stored ones (and
        LIST_MIN): list entries are read at random, stored ones in sequence."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.dim,) or not all(map(math.isfinite, p.tolist())):
            raise UsageError("point", f"expected {self.dim} finite numbers, got {p!r}")
        return self.add_checked(p)

    def add_checked(self, p) -> int:
        """`add` of a point already known to be ``dim`` finite floats (the planner's own
        samples)."""
        n = self._n
        listed = self.room()
        self._X[:, n] = p
        if listed and self._lib is not None:
            self._lib.kr_grid_insert(self._pp, n, n + 1)
        return self.added(listed)

    def room(self) -> bool:
        """Room for the next point (id ``len(self)``); whether it goes to its cell's list
        (else `added` rebuilds the grid)."""
        n = self._n
        if n == self._X.shape[1]:
            X = np.empty((self.dim, 2 * n))
            X[:, :n] = self._X[:, :n]
            self._X = X
            self._next = np.concatenate([self._next, np.empty(n, dtype=np.int64)])
            self._params()
        return n - self._m < max(LIST_MIN, self._m // LIST_SHARE)

    def added(self, listed: bool) -> int:
        """The next point stored in the column of `room` (and, when ``listed``, put in its
        cell's list: ``kr_grid_insert``) is added; the grid is rebuilt when not listed.
        Returns its id."""
        n = self._n
        self._n = n + 1
        if not listed:
            self._grid(self._side)
        return n

    def extend(self, P) -> np.ndarray:
        """Insert the rows of ``P`` (K, dim); return their ids."""
        return np.array([self.add(p) for p in np.asarray(P, dtype=float)], dtype=int)

    def _query(self, q) -> np.ndarray:
        """q as the query point of `GridParams` (a C-contiguous float copy unless it is
        one; the caller keeps it alive over the call)."""
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.dim,)
                and q.flags.c_contiguous):
            q = np.ascontiguousarray(q, dtype=float)
            if q.shape != (self.dim,):
                raise UsageError("query", f"expected shape ({self.dim},), got {q.shape}")
        if self._n == 0:
            raise UsageError("query", "the GridIndex is empty: add a point first")
        self._p.q = address(q)
        return q

    def _radius(self, r: float) -> None:
        if 0 < r < self._side and self._n >= self._retry:
            self._grid(0.5 * r)
        p = self._p
        p.r, p.r2 = r, r * r

    def _call(self) -> int:
        """kr_grid_within, again with room for its answer if ``_out`` was too short."""
        m = self._lib.kr_grid_within(self._pp)
        if m > len(self._out):
            self._out = np.empty(2 * m, dtype=np.int64)
            self._pos = np.empty(2 * m, dtype=np.int64)
            self._params()
            m = self._lib.kr_grid_within(self._pp)
        return m

    def within(self, q, r: float) -> np.ndarray:
        """Ids (ascending) of all points at distance <= ``r`` from ``q``. A radius below
        the cell side rebuilds the grid with cells of half the radius (a query then scans
        about (2 r + 2 side)^d, at most 3^d times the ball's box)."""
        if not r >= 0:
            raise UsageError("r", f"expected r >= 0, got {r}")
        q = self._query(q)
        if not math.isfinite(r):
            return np.arange(self._n, dtype=np.int64)
        self._radius(r)
        if self._lib is None:
            return self._np_within(q, r * r, r)
        p = self._p
        p.sa = p.sb = None
        self._sa = self._sb = None
        m = self._call()                # may replace _out
        return self._out[:m].copy()

    def within_scored(self, q, r: float, a, b, limit: float):
        """(`within`, h): h the number of those ids with ``a[id] + b[id] < limit`` (a, b:
        C-contiguous float arrays indexed by id); when h is 0 the ids are not sorted."""
        if not 0 <= r < math.inf:
            raise UsageError("r", f"expected 0 <= r < inf, got {r}")
        q = self._query(q)
        self._radius(r)
        if self._lib is None:
            ids = self._np_within(q, r * r, r)
            return ids, int(np.count_nonzero(a[ids] + b[ids] < limit))
        p = self._p
        if a is not self._sa or b is not self._sb:     # held here: their addresses stay
            self._sa, self._sb = a, b
            p.sa, p.sb = address(a), address(b)
        p.limit = limit
        m = self._call()
        return self._out[:m].copy(), int(self._hope[0])

    def within_hopeful(self, q, r: float, a, b, limit: float):
        """(`within`, pos): pos the positions in those ids (ascending) of the ids with
        ``a[id] + b[id] < limit`` (a, b as `within_scored`'s); when pos is empty the ids
        are not sorted."""
        if self._lib is None:
            ids, _ = self.within_scored(q, r, a, b, limit)
            return ids, np.flatnonzero(a[ids] + b[ids] < limit)
        if not 0 <= r < math.inf:
            raise UsageError("r", f"expected 0 <= r < inf, got {r}")
        if not (type(q) is np.ndarray and q.dtype == np.float64 and
                q.shape == (self.dim,) and q.flags.c_contiguous) or not self._n:
            q = self._query(q)          # converted, or the errors of a bad query
        p = self._p
        p.q = address(q)
        if r != p.r:
            self._radius(r)
        if a is not self._sa or b is not self._sb:
            self._sa, self._sb = a, b
            p.sa, p.sb = address(a), address(b)
        p.limit = limit
        m = self._call()   # as within_scored, one call level less
        return self._out[:m].copy(), self._pos[:self._hope[0]].copy()

    def scored_query(self, q, r: float, a, b, limit: float) -> int:
        """Set up `within_hopeful`'s query in `GridParams` without running it, for a kernel
        that runs it (``kr_step_choose``); q must be a C-contiguous float array of shape
        (dim,) kept alive by the caller, or None for a kernel that sets the query point
        itself (``kr_step_run``). Returns the address of the parameters."""
        if self._lib is None or not self._n:
            raise UsageError("grid", "scored_query needs the C grid and at least one point")
        p = self._p
        if q is not None:
            p.q = address(q)
        if r != p.r:
            self._radius(r)
        if a is not self._sa or b is not self._sb:
            self._sa, self._sb = a, b
            p.sa, p.sb = address(a), address(b)
        p.limit = limit
        return self._pp

    def grow_answer(self, m: int) -> None:
        """Room for an answer of ``m`` ids (after a kernel reported it too short)."""
        if m > len(self._out):
            self._out = np.empty(2 * m, dtype=np.int64)
            self._pos = np.empty(2 * m, dtype=np.int64)
            self._params()

    def answer_address(self) -> int:
        """The address of the last query's ids (valid until the next query or
        `grow_answer`; `add` leaves them)."""
        return self._p.out

    def answer(self, m: int, h: int):
        """The last query's ids and, when ``h``, the positions of the h kept ones (copies)."""
        return self._out[:m].copy(), self._pos[:h].copy()

    def nearest(self, q) -> int:
        """Id of the point nearest to ``q``."""
        q = self._query(q)
        if self._lib is None:
            return self._np_nearest(q)
        return int(self._lib.kr_grid_nearest(self._pp, self._dp))

    def knearest(self, q, k: int) -> np.ndarray:
        """Ids of the ``min(k, N)`` points nearest to ``q``, nearest first (a scan)."""
        self._query(q)
        if k < 1:
            raise UsageError("k", f"expected k >= 1, got {k}")
        D = self._X[:, : self._n] - np.asarray(q, float)[:, None]
        d2 = (D * D).sum(0)
        return np.lexsort((np.arange(self._n), d2))[:k].astype(int)
