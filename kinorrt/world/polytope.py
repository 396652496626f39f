"""Convex polytope obstacles: construction, validation, and the exact curve test.

A `Polytope` is ``{p : A p <= b}`` with unit-norm rows of A (normalised on construction),
bounded and with a non-empty interior; `Polytope.from_vertices` builds one from the vertices
of a convex polygon (2-D, in order around it) or from points in convex position (any d).

The robot radius r inflates a polytope by its half-spaces, ``A p < b + r``: a superset of the
exact Minkowski sum (the rounded polytope), equal to it except near vertices and edges, where
it reaches at most ``r (1 / cos(theta / 2) - 1)`` beyond (theta the turning angle of the
boundary there). Checking against it is conservative: an edge it accepts is valid; a valid
edge passing close to a corner may be rejected. The plots draw this checked polytope.

A polynomial curve p(tau), tau in [0, 1], enters the open checked polytope iff for some tau
every face polynomial ``f_i(tau) = a_i . p(tau) - b_i`` is < 0: an intersection of polynomial
sign conditions. `polytopes_hit` decides it as `kinorrt.world.polynomial.boxes_hit` decides
boxes: piecewise Bernstein coefficients (8, then 64 pieces) clear a piece when one face's
coefficients are all >= 0 on it, a value of the curve at a piece end with every face < 0
rejects, and what is left is cut at the face polynomials' real roots (one batched companion
call), where each piece's midpoint decides (on it no face changes sign).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from kinorrt.errors import GeometryError
from kinorrt.world.polynomial import PIECES, edge_mats, real_roots, rows_at, sample_rows

INTERIOR = 1e-9           # smallest inradius, relative to the polytope's size


def _matrix(field: str, value, cols: int | None = None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GeometryError(field, f"expected a list of rows of numbers, got {value!r}") from None
    if a.ndim != 2 or a.shape[0] == 0 or (cols is not None and a.shape[1] != cols):
        want = f"rows of {cols} numbers" if cols is not None else "a non-empty list of rows"
        raise GeometryError(field, f"expected {want}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise GeometryError(field, f"expected finite numbers, got {a.tolist()}")
    return a


def chebyshev(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the largest ball in ``{A p <= b}`` (unit rows of A); radius -inf
    when the set is empty, inf when the ball is unbounded."""
    d = A.shape[1]
    c = np.zeros(d + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([A, np.ones((A.shape[0], 1))]), b_ub=b,
                  bounds=[(None, None)] * d + [(None, None)], method="highs")
    if res.status == 3:
        return np.zeros(d), np.inf
    if res.status != 0:
        return np.zeros(d), -np.inf
    return res.x[:d], float(res.x[-1])


def vertices_of(A: np.ndarray, b: np.ndarray, interior: np.ndarray) -> np.ndarray:
    """The vertices (V, d) of the bounded ``{A p <= b}`` with ``interior`` strictly inside."""
    hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), interior)
    V = hs.intersections
    keep = np.ones(len(V), bool)
    scale = max(1.0, float(np.abs(V).max()))
    for i in range(len(V)):          # the same vertex from several degenerate facets
        if keep[i]:
            same = np.abs(V[i + 1:] - V[i]).max(1) <= 1e-12 * scale
            keep[i + 1:] &= ~same
    return V[keep]


@dataclass(frozen=True, eq=False)
class Polytope:
    """Convex polytope obstacle ``{p : A p <= b}``: A (F, d) with non-zero rows (stored
    normalised to unit norm, b scaled with them), bounded, with a non-empty interior.
    ``vertices`` (V, d), ``center`` and ``inradius`` (the largest inscribed ball) are
    derived."""
    A: np.ndarray
    b: np.ndarray

    def __post_init__(self):
        A = _matrix("polytope.A", self.A)
        d = A.shape[1]
        if d < 1:
            raise GeometryError("polytope.A", "expected rows of at least one number")
        try:
            b = np.array(self.b, dtype=float)
        except (TypeError, ValueError):
            raise GeometryError("polytope.b", f"expected a list of numbers, got "
                                f"{self.b!r}") from None
        if b.shape != (A.shape[0],) or not np.isfinite(b).all():
            raise GeometryError("polytope.b", f"expected {A.shape[0]} finite numbers (one per "
                                f"row of A), got {b.tolist()}")
        norm = np.linalg.norm(A, axis=1)
        if (norm <= 1e-12 * max(1.0, float(norm.max()))).any():
            raise GeometryError("polytope.A", f"expected non-zero rows, got row "
                                f"{int(np.argmin(norm))} = {A[np.argmin(norm)].tolist()}")
        A, b = A / norm[:, None], b / norm
        for i in range(d):               # bounded: every coordinate bounded both ways
            for s in (1.0, -1.0):
                c = np.zeros(d)
                c[i] = -s
                res = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * d, method="highs")
                if res.status == 3:
                    raise GeometryError("polytope", f"expected a bounded polytope: "
                                        f"{'+-'[s < 0]}x{i} is unbounded on A p <= b")
        center, radius = chebyshev(A, b)
        scale = max(1.0, float(np.abs(b).max()))
        if not radius > INTERIOR * scale:
            raise GeometryError("polytope", "expected a non-empty interior: A p <= b is "
                                + ("empty" if radius < 0 else
                                   f"flat (largest inscribed ball radius {radius:.3g})"))
        for name, v in (("A", A), ("b", b), ("center", center)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        V = vertices_of(A, b, center)
        V.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "inradius", radius)

    @property
    def dim(self) -> int:
        return self.A.shape[1]

    def _rows(self) -> np.ndarray:
        M = np.hstack([self.A, self.b[:, None]]) + 0.0               # -0.0 -> 0.0
        return M[np.lexsort(M.T[::-1])]

    def __eq__(self, other):
        """The same half-spaces, in any order."""
        return (type(other) is Polytope and self.A.shape == other.A.shape
                and np.array_equal(self._rows(), other._rows()))

    @classmethod
    def from_vertices(cls, vertices, field: str = "polytope.vertices") -> "Polytope":
        """The convex hull of points in convex position (every point a vertex of it); in 2-D
        the points must be the polygon's vertices in order (either orientation)."""
        V = _matrix(field, vertices)
        d = V.shape[1]
        if d == 2:
            return cls(*_polygon_halfspaces(V, field))
        if V.shape[0] < d + 1:
            raise GeometryError(field, f"expected at least {d + 1} points in {d}-D, got "
                                f"{V.shape[0]}")
        try:
            hull = ConvexHull(V)
        except QhullError:
            raise GeometryError(field, "expected a non-empty interior: the points lie in a "
                                "lower-dimensional subspace") from None
        inner = sorted(set(range(len(V))) - set(hull.vertices.tolist()))
        if inner:
            raise GeometryError(field, f"expected points in convex position (each a vertex "
                                f"of their hull): point {inner[0]} = {V[inner[0]].tolist()} "
                                "is not")
        eq = np.unique(np.round(hull.equations, 12), axis=0)      # coplanar facets merge
        return cls(eq[:, :d], -eq[:, d])

    def checked(self, grow: float) -> "Halfspaces | None":
        """The polytope as the edge checker sees it: half-spaces moved out by ``grow`` (the
        robot radius minus the tolerance; negative shrinks), or None if that leaves no
        interior."""
        b = self.b + grow
        if grow < 0 and self.inradius + grow <= 0:
            return None
        V = vertices_of(self.A, b, self.center)
        return Halfspaces(self.A, b, V, V.min(0), V.max(0))


def _polygon_halfspaces(V: np.ndarray, field: str) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces of the convex polygon with vertices V (k, 2) in order; GeometryError if it
    is degenerate (repeated or collinear consecutive vertices), not convex, or not simple."""
    k = V.shape[0]
    if k < 3:
        raise GeometryError(field, f"expected at least 3 vertices, got {k}")
    e = np.roll(V, -1, axis=0) - V                                  # edge i: V[i] -> V[i+1]
    length = np.linalg.norm(e, axis=1)
    scale = max(1.0, float(np.abs(V).max()))
    if (length <= 1e-12 * scale).any():
        i = int(np.argmin(length))
        raise GeometryError(field, f"expected distinct consecutive vertices: {i} and "
                            f"{(i + 1) % k} coincide at {V[i].tolist()}")
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    flat = np.abs(cross) <= 1e-12 * length * np.roll(length, -1)
    if flat.any():
        i = (int(np.argmax(flat)) + 1) % k
        raise GeometryError(field, f"expected a strictly convex polygon (no three consecutive "
                            f"vertices collinear): vertex {i} = {V[i].tolist()} is on a "
                            "straight line")
    sign = np.sign(cross)
    if (sign != sign[0]).any():
        i = (int(np.argmax(sign != sign[0])) + 1) % k
        raise GeometryError(field, "expected a convex polygon, its vertices in order around "
                            f"it: it turns the other way at vertex {i} = {V[i].tolist()}")
    turning = np.arctan2(cross, (e * np.roll(e, -1, axis=0)).sum(1)).sum()
    if abs(abs(turning) - 2 * np.pi) > 1e-6:
        raise GeometryError(field, "expected a convex polygon, its vertices in order around "
                            "it: they wind around it more than once (a star)")
    n = np.stack([e[:, 1], -e[:, 0]], 1) * sign[0]                  # outward normals
    return n, (n * V).sum(1)


@dataclass(frozen=True, eq=False)
class Halfspaces:
    """A polytope as checked: ``A p < b`` (unit rows) is a collision; its ``vertices`` and
    bounding box [lo, hi]."""
    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def depth(P: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``max_i (a_i . p - b_i)`` for the rows p of P (K, d): < 0 inside; a 1-Lipschitz lower
    bound on the distance outside (unit rows of A)."""
    return (P @ A.T - b).max(1)


# ---------------------------------------------------------------- curves

def entered(P: np.ndarray, polys) -> bool:
    """Exact test whether the curve ``P`` (d, k+1) in tau enters one of the open
    polytopes ``polys`` (a list of `Halfspaces`): the roots of the face polynomials that may
    change sign on [0, 1], all at once, cut [0, 1]; on each piece no face changes sign, so
    its midpoint decides (cuts from other faces or polytopes only split pieces)."""
    k1 = P.shape[1]
    F = np.concatenate([h.A @ P for h in polys])
    F[:, 0] -= np.concatenate([h.b for h in polys])
    Bf = F @ edge_mats(k1 - 1)["T"]
    cross = ~((Bf > 0).all(1) | (Bf < 0).all(1))
    t = np.unique(np.concatenate([[0.0, 1.0], real_roots(F[cross]).clip(0, 1)]))
    V = rows_at(P, 0.5 * (t[:-1] + t[1:])).T                       # (pieces, d)
    return any((depth(V, h.A, h.b) < 0).any() for h in polys)


def polytopes_hit(P: np.ndarray, W: np.ndarray, hmin, hmax, polys) -> tuple[bool, int]:
    """Whether the curve ``P`` (d, k+1) (8-piece Bernstein ``W`` (d, 8 (k+1)), hull box
    [hmin, hmax]) enters one of ``polys`` (`Halfspaces`), and how many polytopes needed root
    finding. The hull box missing a polytope's box clears it, a value at tau = j / 8 inside
    one rejects, then piece certificates (8, 64 pieces), then `entered`."""
    d, k1 = P.shape
    lo, hi = np.asarray(hmin), np.asarray(hmax)
    open_ = [h for h in polys if (hi > h.lo).all() and (lo < h.hi).all()]
    if not open_:
        return False, 0
    pts = np.array(sample_rows(W, k1)).T                              # (9, d)
    if any((depth(pts, h.A, h.b) < 0).any() for h in open_):
        return True, 0
    for L in PIECES:
        Wl = W if L == PIECES[0] else P @ edge_mats(k1 - 1)["S"][L]
        keep = []
        for h in open_:
            Fw = (h.A @ Wl - h.b[:, None]).reshape(len(h.b), L, k1)
            if L != PIECES[0]:
                ends = np.concatenate([Fw[:, :, 0], Fw[:, -1:, -1]], 1)   # (F, L + 1)
                if (ends.max(0) < 0).any():
                    return True, 0
            if not (Fw.min(2) >= 0).any(0).all():                      # a piece not cleared
                keep.append(h)
        if not keep:
            return False, 0
        open_ = keep
    return entered(P, open_), len(open_)


# ---------------------------------------------------------------- drawing

def outline(V: np.ndarray, i: int, j: int) -> np.ndarray:
    """The boundary (k, 2) of the projection of the convex hull of ``V`` on axes (i, j), in
    order (the polytope's shadow, as a plot draws it)."""
    Q = V[:, [i, j]]
    try:
        return Q[ConvexHull(Q).vertices]
    except QhullError:                   # the shadow is a segment (or a point)
        return Q[np.lexsort(Q.T[::-1])]


def edges(A: np.ndarray, b: np.ndarray, V: np.ndarray) -> list:
    """The polytope's edges as vertex pairs (2, d): two vertices sharing d - 1 faces."""
    scale = max(1.0, float(np.abs(V).max()))
    active = np.abs(V @ A.T - b) <= 1e-9 * scale                    # (V, F)
    d = A.shape[1]
    return [V[[u, v]] for u in range(len(V)) for v in range(u + 1, len(V))
            if (active[u] & active[v]).sum() >= d - 1]
