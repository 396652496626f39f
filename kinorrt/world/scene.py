"""The world: the domain box of the robot's centre, its obstacles (boxes, spheres, polytopes)
inflated by the robot radius, and point tests (``World.point_free`` on plain floats,
``World.points_free`` vectorised, with margins). Touching an obstacle or the domain boundary is
allowed up to a tolerance of ``REL_TOL`` relative to the domain size. Edges are checked
against a world by `kinorrt.world.geometry.EdgeChecker` (which re-exports these names).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinorrt.errors import GeometryError
from kinorrt.world import polynomial as poly
from kinorrt.world.polytope import Polytope, depth

REL_TOL = 1e-9


def _vector(field: str, value, dim: int | None = None, finite: bool = True) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GeometryError(field, f"expected an array of numbers, got {value!r}") from None
    if a.ndim != 1:
        raise GeometryError(field, f"expected a 1-D array, got shape {a.shape}")
    if dim is not None and a.shape[0] != dim:
        raise GeometryError(field, f"expected length {dim}, got {a.shape[0]}")
    if np.isnan(a).any() or (finite and not np.isfinite(a).all()):
        raise GeometryError(field, f"expected {'finite ' if finite else ''}numbers, got {a}")
    a.setflags(write=False)
    return a


def _radius(field: str, value) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError):
        r = np.nan
    if not (np.isfinite(r) and r >= 0):
        raise GeometryError(field, f"expected a finite number >= 0, got {value!r}")
    return r


def _arrays_equal(a, b) -> bool:
    return type(a) is type(b) and all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box obstacle ``[lo, hi]`` (lo <= hi componentwise)."""
    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        lo = _vector("box.lo", self.lo)
        hi = _vector("box.hi", self.hi, lo.shape[0])
        if (lo > hi).any():
            raise GeometryError("box", f"expected lo <= hi, got lo={lo}, hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def dim(self) -> int:
        return self.lo.shape[0]

    __eq__ = _arrays_equal


@dataclass(frozen=True, eq=False)
class Sphere:
    """Ball obstacle (a circle in 2-D) with ``radius >= 0``."""
    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", _vector("sphere.center", self.center))
        object.__setattr__(self, "radius", _radius("sphere.radius", self.radius))

    @property
    def dim(self) -> int:
        return self.center.shape[0]

    __eq__ = _arrays_equal


@dataclass(frozen=True, eq=False)
class World:
    """Domain box for the robot centre plus obstacles inflated by ``robot_radius``.

    Spheres and boxes are inflated exactly (the Minkowski sum): a sphere grows to radius
    ``radius + r``, a box becomes a rounded box (points within distance ``r`` of the box). A
    point collides if its distance to one of them is below the inflated radius minus ``tol``;
    it is in the domain if it lies in ``[lower - tol, upper + tol]``; ``tol = REL_TOL *
    max(1, domain size)``. A polytope's faces move out by ``r - tol`` (a conservative
    superset of its Minkowski sum near corners, see `kinorrt.world.polytope`).

    The obstacles as checked are plain attributes: ``sphere_centers`` (S, d) and
    ``sphere_radii`` (S,); ``box_lower``, ``box_upper`` (B, d) and their rounding radii
    ``box_radii`` (B,); ``polytopes``, a tuple of `kinorrt.world.polytope.Halfspaces`
    (collision where A p < b). Tolerance and robot radius are already applied.
    """
    lower: np.ndarray
    upper: np.ndarray
    obstacles: tuple = ()
    robot_radius: float = 0.0

    def __post_init__(self):
        lower = _vector("world.lower", self.lower)
        d = lower.shape[0]
        upper = _vector("world.upper", self.upper, d)
        if d == 0 or (lower > upper).any():
            raise GeometryError("world", f"expected lower <= upper, got {lower}, {upper}")
        rr = _radius("world.robot_radius", self.robot_radius)
        obstacles = tuple(self.obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, (Box, Sphere, Polytope)):
                raise GeometryError(f"world.obstacles[{i}]",
                                   f"expected a Box, Sphere or Polytope, got {type(ob).__name__}")
            if ob.dim != d:
                raise GeometryError(f"world.obstacles[{i}]",
                                   f"expected dimension {d}, got {ob.dim}")
        tol = REL_TOL * max(1.0, float((upper - lower).max()))
        sph = [o for o in obstacles if isinstance(o, Sphere)]
        box = [o for o in obstacles if isinstance(o, Box)]
        # Touching is allowed up to tol: spheres shrink by tol; boxes lose tol from the
        # rounding radius, or from their sides when the robot radius is below tol;
        # polytopes move their faces out by the robot radius minus tol.
        shrink = max(tol - rr, 0.0)
        polys = [o.checked(rr - tol) for o in obstacles if isinstance(o, Polytope)]
        derived = dict(
            lower=lower, upper=upper, obstacles=obstacles, robot_radius=rr, tol=tol,
            sphere_centers=np.array([o.center for o in sph]).reshape(-1, d),
            sphere_radii=np.array([o.radius + rr - tol for o in sph]),
            box_lower=np.array([o.lo for o in box]).reshape(-1, d) + shrink,
            box_upper=np.array([o.hi for o in box]).reshape(-1, d) - shrink,
            box_radii=np.full(len(box), max(rr - tol, 0.0)),
            polytopes=tuple(h for h in polys if h is not None))
        # plain-float copies for point_free (a single point is cheaper without numpy)
        derived.update(
            _dom=tuple(zip((lower - tol).tolist(), (upper + tol).tolist())),
            _sph=tuple((c, max(r, 0.0) ** 2) for c, r in zip(
                derived["sphere_centers"].tolist(), derived["sphere_radii"].tolist())),
            _box=tuple(zip(derived["box_lower"].tolist(), derived["box_upper"].tolist(),
                           derived["box_radii"].tolist())),
            _poly=tuple((h.A.tolist(), h.b.tolist()) for h in derived["polytopes"]))
        for k, v in derived.items():
            object.__setattr__(self, k, v)

    @property
    def dim(self) -> int:
        return self.lower.shape[0]

    def __eq__(self, other):
        return (type(other) is World and np.array_equal(self.lower, other.lower)
                and np.array_equal(self.upper, other.upper)
                and self.obstacles == other.obstacles
                and self.robot_radius == other.robot_radius)

    def point_free(self, p) -> bool:
        """True if the robot centred at ``p`` (d,) is in the domain and collision free
        (the same tests as `points_free`, on plain floats)."""
        if len(self._sph) + len(self._box) + len(self._poly) > poly.PY_OBSTACLES:
            return bool(self.points_free(np.asarray(p, dtype=float).reshape(1, -1))[0])
        try:
            v = (p if type(p) is np.ndarray else np.asarray(p, dtype=float)).ravel().tolist()
        except (TypeError, ValueError):
            raise GeometryError("points", f"expected {self.dim} numbers, got {p!r}") from None
        if len(v) != len(self._dom):
            raise GeometryError("points", f"expected shape (K, {self.dim}), got (1, {len(v)})")
        for x, (lo, hi) in zip(v, self._dom):
            if not lo <= x <= hi:                                     # NaN fails too
                return False
        for c, r2 in self._sph:
            s = 0.0
            for x, cx in zip(v, c):
                s += (x - cx) * (x - cx)
            if s < r2:
                return False
        for lo, hi, r in self._box:
            if poly.box_point_hit(v, lo, hi, r):
                return False
        for A, b in self._poly:
            if all(sum(a * x for a, x in zip(row, v)) < c for row, c in zip(A, b)):
                return False
        return True

    def points_free(self, P, margin=0.0) -> np.ndarray:
        """Vectorised ``point_free`` over rows of ``P`` (K, d); obstacles and the domain
        boundary are inflated by ``margin`` (scalar or (K,)) when it is given."""
        P = np.asarray(P, dtype=float)
        if P.ndim != 2 or P.shape[1] != self.dim:
            raise GeometryError("points", f"expected shape (K, {self.dim}), got {P.shape}")
        m = np.broadcast_to(np.asarray(margin, dtype=float), P.shape[:1])[:, None]
        ok = ((P >= self.lower + m - self.tol) & (P <= self.upper - m + self.tol)).all(1)
        return ok & ~self._hits(P, m)

    def _hits(self, P, m) -> np.ndarray:
        hit = np.zeros(P.shape[0], dtype=bool)
        if self.sphere_radii.size:
            diff = P[:, None, :] - self.sphere_centers[None]
            rad = np.maximum(self.sphere_radii[None] + m, 0.0)
            hit |= (np.einsum("ksd,ksd->ks", diff, diff) < rad * rad).any(1)
        if self.box_radii.size:
            g = np.maximum(self.box_lower[None] - P[:, None, :],
                           P[:, None, :] - self.box_upper[None])
            out = np.maximum(g, 0.0)
            d2 = np.einsum("kbd,kbd->kb", out, out)
            sd = np.where(d2 > 0, np.sqrt(d2), g.max(-1))
            hit |= (sd < self.box_radii[None] + m).any(1)
        for h in self.polytopes:         # depth is 1-Lipschitz: a margin m covers a ball
            hit |= depth(P, h.A, h.b) < m[:, 0]
        return hit
