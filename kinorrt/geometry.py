"""The world (domain box, obstacles, robot radius) and edge validity checking.

Polynomial edges (nilpotent models) are decided exactly: Bernstein control points on
[0, tf] give a cheap conservative accept/reject, and only undecided cases fall back to
polynomial extrema (companion-matrix roots of the derivative, endpoints included).
Touching an obstacle or a bound is allowed up to a tolerance of ``REL_TOL`` relative to the
domain size (obstacles, domain) or to the bound's magnitude (state and input bounds).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import comb

import numpy as np

from kinorrt.errors import ProblemError

REL_TOL = 1e-9


def _vector(field: str, value, dim: int | None = None, finite: bool = True) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ProblemError(field, f"expected an array of numbers, got {value!r}") from None
    if a.ndim != 1:
        raise ProblemError(field, f"expected a 1-D array, got shape {a.shape}")
    if dim is not None and a.shape[0] != dim:
        raise ProblemError(field, f"expected length {dim}, got {a.shape[0]}")
    if np.isnan(a).any() or (finite and not np.isfinite(a).all()):
        raise ProblemError(field, f"expected {'finite ' if finite else ''}numbers, got {a}")
    a.setflags(write=False)
    return a


def _radius(field: str, value) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError):
        r = np.nan
    if not (np.isfinite(r) and r >= 0):
        raise ProblemError(field, f"expected a finite number >= 0, got {value!r}")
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
            raise ProblemError("box", f"expected lo <= hi, got lo={lo}, hi={hi}")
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

    Inflation is exact (the Minkowski sum): a sphere grows to radius ``radius + r``, a box
    becomes a rounded box (points within distance ``r`` of the box). A point collides if its
    distance to an obstacle is below the inflated radius minus ``tol``; it is in the domain
    if it lies in ``[lower - tol, upper + tol]``; ``tol = REL_TOL * max(1, domain size)``.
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
            raise ProblemError("world", f"expected lower <= upper, got {lower}, {upper}")
        rr = _radius("world.robot_radius", self.robot_radius)
        obstacles = tuple(self.obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, (Box, Sphere)):
                raise ProblemError(f"world.obstacles[{i}]",
                                   f"expected a Box or Sphere, got {type(ob).__name__}")
            if ob.dim != d:
                raise ProblemError(f"world.obstacles[{i}]",
                                   f"expected dimension {d}, got {ob.dim}")
        tol = REL_TOL * max(1.0, float((upper - lower).max()))
        sph = [o for o in obstacles if isinstance(o, Sphere)]
        box = [o for o in obstacles if isinstance(o, Box)]
        # Touching is allowed up to tol: spheres shrink by tol; boxes lose tol from the
        # rounding radius, or from their sides when the robot radius is below tol.
        shrink = max(tol - rr, 0.0)
        derived = dict(
            lower=lower, upper=upper, obstacles=obstacles, robot_radius=rr, tol=tol,
            _sc=np.array([o.center for o in sph]).reshape(-1, d),
            _sr=np.array([o.radius + rr - tol for o in sph]),
            _blo=np.array([o.lo for o in box]).reshape(-1, d) + shrink,
            _bhi=np.array([o.hi for o in box]).reshape(-1, d) - shrink,
            _br=np.full(len(box), max(rr - tol, 0.0)))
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
        """True if the robot centred at ``p`` (d,) is in the domain and collision free."""
        return bool(self.points_free(np.asarray(p, dtype=float).reshape(1, -1))[0])

    def points_free(self, P, margin=0.0) -> np.ndarray:
        """Vectorised ``point_free`` over rows of ``P`` (K, d); obstacles and the domain
        boundary are inflated by ``margin`` (scalar or (K,)) when it is given."""
        P = np.asarray(P, dtype=float)
        if P.ndim != 2 or P.shape[1] != self.dim:
            raise ProblemError("points", f"expected shape (K, {self.dim}), got {P.shape}")
        m = np.broadcast_to(np.asarray(margin, dtype=float), P.shape[:1])[:, None]
        ok = ((P >= self.lower + m - self.tol) & (P <= self.upper - m + self.tol)).all(1)
        return ok & ~self._hits(P, m)

    def _hits(self, P, m) -> np.ndarray:
        hit = np.zeros(P.shape[0], dtype=bool)
        if self._sr.size:
            diff = P[:, None, :] - self._sc[None]
            rad = np.maximum(self._sr[None] + m, 0.0)
            hit |= (np.einsum("ksd,ksd->ks", diff, diff) < rad * rad).any(1)
        if self._br.size:
            g = np.maximum(self._blo[None] - P[:, None, :], P[:, None, :] - self._bhi[None])
            out = np.maximum(g, 0.0)
            d2 = np.einsum("kbd,kbd->kb", out, out)
            sd = np.where(d2 > 0, np.sqrt(d2), g.max(-1))
            hit |= (sd < self._br[None] + m).any(1)
        return hit


def sample_step(max_speed: float, clearance: float) -> float:
    """Largest sampling step for which ``sampled_valid`` inflates obstacles by at most
    ``clearance`` (the centre is within ``max_speed * dt / 2`` of a sample)."""
    if not (max_speed > 0 and clearance > 0):
        raise ProblemError("sample_step", f"expected positive values, got {max_speed}, "
                           f"{clearance}")
    return 2.0 * clearance / max_speed


# ---------------------------------------------------------------- polynomial tools
# Polynomials are ascending coefficient arrays in the normalised time tau = s / tf in [0, 1].

@lru_cache(maxsize=None)
def _mats(k: int):
    """Constant matrices for degree k: power->Bernstein (b = a @ T) for degrees k and 2k,
    the maps taking P^T P and c^T P (P: (d, k+1) power rows) to the Bernstein
    coefficients of |p|^2 and -2 c.p, and the degree-2k Bernstein basis at 5 points."""
    def bern(n):
        return np.array([[comb(j, i) / comb(n, i) if i <= j else 0.0 for j in range(n + 1)]
                         for i in range(n + 1)])
    sq = np.zeros(((k + 1) ** 2, 2 * k + 1))
    sq[np.arange((k + 1) ** 2), (np.arange(k + 1)[:, None] + np.arange(k + 1)).ravel()] = 1
    T, T2 = bern(k), bern(2 * k)
    tau = np.linspace(0.0, 1.0, 5)
    j = np.arange(2 * k + 1)[:, None]
    basis = np.array([comb(2 * k, i) for i in range(2 * k + 1)])[:, None] * tau ** j * (
        1 - tau) ** (2 * k - j)                              # Bernstein basis at tau
    out = (T, T2, sq @ T2, -2.0 * T2[: k + 1], basis)
    for m in out:
        m.setflags(write=False)
    return out


def _polyval(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    v = np.full_like(t, a[-1])
    for c in a[-2::-1]:
        v = v * t + c
    return v


def _real_roots(a: np.ndarray) -> np.ndarray:
    """Real parts of all roots of the rows of ``a`` (m, k+1) or of one polynomial (k+1,),
    as one flat array (companion eigenvalues, batched; near-zero leading coefficients are
    trimmed). Complex roots are kept as their real parts: callers only use them as extra
    cut or evaluation points, which is harmless, so near-double real roots that come out
    slightly complex are never lost."""
    a = np.atleast_2d(a)
    if a.shape[1] < 2 or a.shape[0] == 0:
        return np.empty(0)
    scale = np.abs(a).max(1)
    full = np.abs(a[:, -1]) > 1e-14 * scale
    out = []
    if not full.all():                                   # lower the degree of these rows
        for row, sc in zip(a[~full], scale[~full]):
            nz = np.flatnonzero(np.abs(row) > 1e-14 * sc)
            if nz.size and nz[-1] > 0:
                out.append(_real_roots(row[: nz[-1] + 1]))
        a = a[full]
    n = a.shape[1] - 1
    if a.shape[0] and n == 1:
        out.append(-a[:, 0] / a[:, 1])
    elif a.shape[0] and n == 2:              # stable formula; -b/2q for complex pairs
        c, b, q = a.T
        h = -0.5 * (b + np.copysign(np.sqrt(np.maximum(b * b - 4 * q * c, 0.0)), b))
        safe = np.where(h != 0, h, 1.0)
        out.append(np.concatenate([h / q, np.where(h != 0, c / safe, 0.0)]))
    elif a.shape[0] and n >= 3:
        comp = np.zeros((a.shape[0], n, n))
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        comp[:, :, -1] = -a[:, :-1] / a[:, -1:]
        out.append(np.linalg.eigvals(comp).real.reshape(-1))
    return np.concatenate(out) if out else np.empty(0)


def _critical_points(a: np.ndarray) -> np.ndarray:
    """Endpoints 0, 1 and the derivative's roots clipped to [0, 1]: the extrema of ``a``
    on [0, 1] are attained among these points."""
    r = _real_roots(a[1:] * np.arange(1, a.shape[0]))
    return np.concatenate([[0.0, 1.0], np.clip(r, 0.0, 1.0)])


def _range01(a: np.ndarray) -> tuple[float, float]:
    v = _polyval(a, _critical_points(a))
    return float(v.min()), float(v.max())


def _box_hit(A: np.ndarray, lo: np.ndarray, hi: np.ndarray, r: float) -> bool:
    """Exact test whether the curve with power rows ``A`` (d, k+1), tau in [0, 1], comes
    closer than r to the box [lo, hi] (or enters its interior when r == 0).

    Cut [0, 1] where a coordinate crosses a face; on each piece every axis is below, inside
    or above its slab, so the squared distance to the box is one polynomial g; compare its
    minimum over the piece (endpoints and critical points) with r^2."""
    d, k1 = A.shape
    tau = np.linspace(0.0, 1.0, 9)
    V = A @ tau ** np.arange(k1)[:, None]                    # quick samples first
    g = np.maximum(lo[:, None] - V, V - hi[:, None])
    if ((g < 0).all(0) | ((np.maximum(g, 0) ** 2).sum(0) < r * r)).any():
        return True
    F = np.concatenate([A, A])
    F[:, 0] -= np.concatenate([lo, hi])
    Bf = F @ _mats(k1 - 1)[0]
    cross = ~((Bf > 0).all(1) | (Bf < 0).all(1))         # rows that may change sign
    t = np.unique(np.concatenate([[0.0, 1.0], _real_roots(F[cross]).clip(0, 1)]))
    mid = 0.5 * (t[:-1] + t[1:])
    V = A @ mid[None, :] ** np.arange(k1)[:, None]
    below, above = V <= lo[:, None], V >= hi[:, None]
    if (~(below | above)).all(0).any():
        return True
    if r <= 0:
        return False
    keys = below.astype(int) - above.astype(int)           # (d, pieces): +1 below, -1 above
    groups: dict = {}
    for j, key in enumerate(map(tuple, keys.T)):
        groups.setdefault(key, []).append(j)
    for key, pieces in groups.items():
        g = np.zeros(2 * k1 - 1)
        g[0] = -r * r
        for i, side in enumerate(key):
            if side:
                q = F[i] if side > 0 else F[d + i]
                g += np.convolve(q, q)
        crit = _critical_points(g)
        for j in pieces:
            c = crit[(crit >= t[j]) & (crit <= t[j + 1])]
            if _polyval(g, np.concatenate([c, t[j:j + 2]])).min() < 0:
                return True
    return False


# ---------------------------------------------------------------- edge checking

_COUNTERS = ("checks", "rejected_obstacle", "rejected_domain", "rejected_state_bound",
             "rejected_input_bound", "exact_solves")


def _tol(v: np.ndarray, side: int) -> np.ndarray:
    """Bound ``v`` relaxed by REL_TOL relative to its magnitude (infinite stays infinite)."""
    v = np.asarray(v, dtype=float)
    return v + side * REL_TOL * np.maximum(1.0, np.abs(np.where(np.isfinite(v), v, 0.0)))


def _bounds(kind: str, lower, upper):
    if lower is None and upper is None:
        return None, None
    if lower is None or upper is None:
        raise ProblemError(f"{kind}_bounds", "expected both lower and upper, or neither")
    lo = _vector(f"{kind}_lower", lower, finite=False)
    hi = _vector(f"{kind}_upper", upper, lo.shape[0], finite=False)
    if (lo > hi).any():
        raise ProblemError(f"{kind}_bounds", f"expected lower <= upper, got {lo}, {hi}")
    return lo, hi


class EdgeChecker:
    """Validity of edges against a world and state/input bounds (``+-inf`` = unbounded).

    ``position`` holds the state indices of the robot centre's d coordinates. ``counts``
    records checks, rejections by cause, and ``exact_solves`` (edges the Bernstein
    prefilter left undecided, per polynomial solved).
    """

    def __init__(self, world: World, position, state_lower=None, state_upper=None,
                 input_lower=None, input_upper=None):
        if not isinstance(world, World):
            raise ProblemError("world", f"expected a World, got {type(world).__name__}")
        pos = np.asarray(position)
        d = world.dim
        if (pos.ndim != 1 or pos.shape[0] != d or pos.dtype.kind not in "iu"
                or (pos < 0).any() or np.unique(pos).size != d):
            raise ProblemError("position", f"expected {d} distinct state indices, "
                               f"got {position!r}")
        self.world, self.position = world, pos.astype(int)
        self._pmax = int(pos.max())
        slo, shi = _bounds("state", state_lower, state_upper)
        ulo, uhi = _bounds("input", input_lower, input_upper)
        self.n = None if slo is None else slo.shape[0]
        if self.n is not None and self._pmax >= self.n:
            raise ProblemError("position", f"index {self._pmax} out of range for {self.n} "
                               "states")
        self.state_lower, self.state_upper = slo, shi
        if slo is not None:
            self._slo, self._shi = _tol(slo, -1), _tol(shi, 1)
        self.input_lower, self.input_upper = ulo, uhi
        # Rows checked on every edge: the positions first (domain and state bounds merged),
        # then the other state rows with a finite bound. Bounds include the tolerance.
        self._dlo, self._dhi = world.lower - world.tol, world.upper + world.tol
        lo, hi, rows = self._dlo.copy(), self._dhi.copy(), list(self.position)
        if slo is not None:
            lo = np.maximum(lo, _tol(slo[self.position], -1))
            hi = np.minimum(hi, _tol(shi[self.position], 1))
            extra = [i for i in range(self.n) if i not in rows
                     and (np.isfinite(slo[i]) or np.isfinite(shi[i]))]
            rows += extra
            lo = np.concatenate([lo, _tol(slo[extra], -1)])
            hi = np.concatenate([hi, _tol(shi[extra], 1)])
        self._rows, self._lo, self._hi = np.array(rows), lo[:, None], hi[:, None]
        self._urows = np.array([], dtype=int)
        if ulo is not None:
            self._urows = np.flatnonzero(np.isfinite(ulo) | np.isfinite(uhi))
            self._ulo = _tol(ulo[self._urows], -1)[:, None]
            self._uhi = _tol(uhi[self._urows], 1)[:, None]
        keep = world._sr > 0
        self._sc, self._sr2 = world._sc[keep], world._sr[keep] ** 2
        self._scc = (np.einsum("sd,sd->s", self._sc, self._sc) - self._sr2)[:, None]
        keep = (world._br > 0) | (world._blo <= world._bhi).all(1)
        self._blo, self._bhi, self._br = world._blo[keep], world._bhi[keep], world._br[keep]
        self._ar = np.arange(64, dtype=float)
        self.counts = dict.fromkeys(_COUNTERS, 0)

    def _reject(self, cause: str) -> bool:
        self.counts[cause] += 1
        return False

    def _leaves(self, a, B, lo, hi) -> bool:
        """True if the polynomial row ``a`` (Bernstein coefficients ``B``) leaves [lo, hi]
        on [0, 1]: endpoint values first, exact extrema only if still undecided."""
        if not (lo <= B[0] <= hi and lo <= B[-1] <= hi):
            if not (np.isfinite(B[0]) and np.isfinite(B[-1])):
                raise ProblemError("edge", f"expected finite coefficients, got {a}")
            return True
        self.counts["exact_solves"] += 1
        vmin, vmax = _range01(a)
        return vmin < lo or vmax > hi

    def poly_valid(self, Cx, Cu, tf) -> bool:
        """Exact validity of the polynomial edge ``x_i(s) = sum_k Cx[i, k] s**k`` with
        control ``u_j(s) = sum_k Cu[j, k] s**k`` for s in [0, tf]: domain, obstacles, state
        and input bounds. ``Cu`` may be None when there are no input bounds."""
        self.counts["checks"] += 1
        Cx = np.asarray(Cx, dtype=float)
        tf = float(tf)
        if not (0.0 <= tf < np.inf):
            raise ProblemError("tf", f"expected a finite duration >= 0, got {tf}")
        if Cx.ndim != 2 or Cx.shape[0] <= self._pmax or (
                self.n is not None and Cx.shape[0] != self.n):
            raise ProblemError("Cx", f"expected shape ({self.n or 'n'}, k+1), got {Cx.shape}")
        k = Cx.shape[1] - 1
        T, _, M1, M2, _ = _mats(k)
        A = Cx[self._rows] * tf ** self._ar[: k + 1]            # power basis in tau
        B = A @ T
        d = self.world.dim
        inside = (B >= self._lo) & (B <= self._hi)              # False for NaN too
        if not inside.all():
            lo, hi = self._lo[:, 0], self._hi[:, 0]
            for i in np.flatnonzero(~inside.all(1)):
                if self._leaves(A[i], B[i], lo[i], hi[i]):
                    out = i < d and self._leaves(A[i], B[i], self._dlo[i], self._dhi[i])
                    return self._reject("rejected_domain" if out else "rejected_state_bound")
        if self._urows.size:
            Cu = np.asarray(Cu, dtype=float)
            if Cu.ndim != 2 or Cu.shape[0] != self.input_lower.shape[0]:
                raise ProblemError("Cu", f"expected shape ({self.input_lower.shape[0]}, "
                                   f"j+1), got {Cu.shape}")
            Au = Cu[self._urows] * tf ** self._ar[: Cu.shape[1]]
            Bu = Au @ _mats(Cu.shape[1] - 1)[0]
            inside = (Bu >= self._ulo) & (Bu <= self._uhi)
            if not inside.all():
                for i in np.flatnonzero(~inside.all(1)):
                    if self._leaves(Au[i], Bu[i], self._ulo[i, 0], self._uhi[i, 0]):
                        return self._reject("rejected_input_bound")
        P = A[:d]
        if self._sr2.size:
            # Bernstein coefficients of |p - c|^2 - r^2 for every sphere at once.
            Bf = (P.T @ P).reshape(-1) @ M1 + (self._sc @ P) @ M2 + self._scc
            if Bf.min() < 0 and self._spheres_hit(P, Bf):
                return self._reject("rejected_obstacle")
        if self._br.size:
            pmin, pmax = B[:d].min(1), B[:d].max(1)
            r = self._br[:, None]
            near = ((pmax > self._blo - r) & (pmin < self._bhi + r)).all(1)
            for j in np.flatnonzero(near):
                self.counts["exact_solves"] += 1
                if _box_hit(P, self._blo[j], self._bhi[j], self._br[j]):
                    return self._reject("rejected_obstacle")
        return True

    def _spheres_hit(self, P, Bf) -> bool:
        """Decide the spheres whose Bernstein coefficients were not all >= 0."""
        und = np.flatnonzero(Bf.min(1) < 0)
        if (Bf[und] @ _mats(P.shape[1] - 1)[4] < 0).any():       # values at 5 points
            return True
        sq = np.convolve(P[0], P[0])
        for i in range(1, P.shape[0]):
            sq += np.convolve(P[i], P[i])
        k = P.shape[1] - 1
        for s in und:
            self.counts["exact_solves"] += 1
            f = sq.copy()
            f[: k + 1] -= 2.0 * (self._sc[s] @ P)
            f[0] += self._scc[s, 0]
            if _range01(f)[0] < 0:
                return True
        return False

    def sampled_valid(self, t, X, U=None, max_speed=0.0) -> bool:
        """Conservative validity of an edge known only at samples ``X`` (T, n) (and inputs
        ``U`` (T, m)) at non-decreasing times ``t`` (T,).

        ``max_speed`` must bound the centre's speed on the edge. A point at time s in
        [t_k, t_k+1] lies within ``max_speed * dt_k / 2`` of the nearer sample, so each
        sample is checked against obstacles and the domain boundary inflated by that
        margin (the larger of its two adjacent intervals): no collision between samples
        can be missed. State and input bounds are checked at the samples only.
        """
        self.counts["checks"] += 1
        t, X = np.asarray(t, dtype=float), np.asarray(X, dtype=float)
        if t.ndim != 1 or X.ndim != 2 or X.shape[0] != t.shape[0] or t.size == 0 or (
                X.shape[1] <= self._pmax or (self.n is not None and X.shape[1] != self.n)):
            raise ProblemError("samples", f"expected t (T,) and X (T, n), got {t.shape}, "
                               f"{X.shape}")
        dt = np.diff(t)
        if (dt < 0).any() or not np.isfinite(X).all() or not (0 <= max_speed < np.inf):
            raise ProblemError("samples", "expected non-decreasing times, finite states and"
                               f" a finite max_speed >= 0, got max_speed={max_speed}")
        gaps = np.concatenate([[0.0], dt, [0.0]])
        m = 0.5 * max_speed * np.maximum(gaps[:-1], gaps[1:])[:, None]
        P = X[:, self.position]
        w = self.world
        if not ((P >= w.lower + m - w.tol) & (P <= w.upper - m + w.tol)).all():
            return self._reject("rejected_domain")
        if self.state_lower is not None and not (
                (X >= self._slo) & (X <= self._shi)).all():
            return self._reject("rejected_state_bound")
        if self._urows.size and U is not None:
            Uc = np.asarray(U, dtype=float)[:, self._urows]
            if not ((Uc >= self._ulo[:, 0]) & (Uc <= self._uhi[:, 0])).all():
                return self._reject("rejected_input_bound")
        if w._hits(P, m).any():
            return self._reject("rejected_obstacle")
        return True
