"""Edge validity checking against a world (`kinorrt.world.scene`: World, Box, Sphere, also
importable from here) and state and input bounds.

Polynomial edges (nilpotent models) are decided exactly (`kinorrt.world.polynomial`): one matrix
product gives the Bernstein coefficients of the curve on 8 pieces of [0, tf], whose hulls
accept (per row for bounds; per obstacle, after a plain-float test of the curve's hull box)
and whose end values, real points of the curve, reject. What is left is subdivided into 64
pieces, and only what is still undecided (grazing, tangency) falls back to polynomial
extrema or face crossings: companion-matrix roots, batched into one eigenvalue call.
Touching an obstacle or a bound is allowed up to a tolerance of ``REL_TOL`` relative to the
domain size (obstacles, domain) or to the bound's magnitude (state and input bounds).
"""
from __future__ import annotations

from math import inf

import numpy as np

from kinorrt.world import polynomial as poly
from kinorrt.world.obstacles import CurveObstacles
from kinorrt.world.bernstein import pieces
from kinorrt.world.scene import (  # noqa: F401 - also kinorrt.world.geometry.<name>
    REL_TOL, Box, Sphere, World, _vector)
from kinorrt.errors import GeometryError
from kinorrt.kernels import EdgeArrays

def sample_step(max_speed: float, clearance: float) -> float:
    """Largest sampling step for which ``sampled_valid`` inflates obstacles by at most
    ``clearance`` (the centre is within ``max_speed * dt / 2`` of a sample)."""
    if not (max_speed > 0 and clearance > 0):
        raise GeometryError("sample_step", f"expected positive values, got {max_speed}, "
                           f"{clearance}")
    return 2.0 * clearance / max_speed


# ---------------------------------------------------------------- edge checking

_COUNTERS = ("checks", "rejected_obstacle", "rejected_domain", "rejected_state_bound",
             "rejected_input_bound", "rejected_unresolved", "rejected_unevaluable",
             "exact_solves")


def _tol(v: np.ndarray, side: int) -> np.ndarray:
    """Bound ``v`` relaxed by REL_TOL relative to its magnitude (infinite stays infinite)."""
    v = np.asarray(v, dtype=float)
    return v + side * REL_TOL * np.maximum(1.0, np.abs(np.where(np.isfinite(v), v, 0.0)))


def _bounds(kind: str, lower, upper):
    if lower is None and upper is None:
        return None, None
    if lower is None or upper is None:
        raise GeometryError(f"{kind}_bounds", "expected both lower and upper, or neither")
    lo = _vector(f"{kind}_lower", lower, finite=False)
    hi = _vector(f"{kind}_upper", upper, lo.shape[0], finite=False)
    if (lo > hi).any():
        raise GeometryError(f"{kind}_bounds", f"expected lower <= upper, got {lo}, {hi}")
    return lo, hi


class EdgeChecker:
    """Validity of edges against a world and state/input bounds (``+-inf`` = unbounded).

    ``position`` holds the state indices of the robot centre's d coordinates. ``counts``
    records checks, rejections by cause, and ``exact_solves`` (polynomials or obstacles the
    Bernstein prefilters left undecided, decided by root finding).
    """

    def __init__(self, world: World, position, state_lower=None, state_upper=None,
                 input_lower=None, input_upper=None):
        if not isinstance(world, World):
            raise GeometryError("world", f"expected a World, got {type(world).__name__}")
        pos = np.asarray(position)
        d = world.dim
        if (pos.ndim != 1 or pos.shape[0] != d or pos.dtype.kind not in "iu"
                or (pos < 0).any() or np.unique(pos).size != d):
            raise GeometryError("position", f"expected {d} distinct state indices, "
                               f"got {position!r}")
        self.world, self.position = world, pos.astype(int)
        self._pmax = int(pos.max())
        slo, shi = _bounds("state", state_lower, state_upper)
        ulo, uhi = _bounds("input", input_lower, input_upper)
        self.n = None if slo is None else slo.shape[0]
        if self.n is not None and self._pmax >= self.n:
            raise GeometryError("position", f"index {self._pmax} out of range for {self.n} "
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
        self._rows = np.array(rows)
        self._urows = np.array([], dtype=int)
        if ulo is not None:
            self._urows = np.flatnonzero(np.isfinite(ulo) | np.isfinite(uhi))
            self._ulo = _tol(ulo[self._urows], -1)[:, None]
            self._uhi = _tol(uhi[self._urows], 1)[:, None]
        w = world
        keep = (w.box_radii > 0) | (w.box_lower <= w.box_upper).all(1)   # boxes one can enter
        sr = w.sphere_radii > 0
        self._obstacles = CurveObstacles(w.sphere_centers[sr], w.sphere_radii[sr],
                                              w.box_lower[keep], w.box_upper[keep],
                                              w.box_radii[keep], w.polytopes)
        self._mats: dict = {}                # k + 1 -> (0..k as floats, 8-piece matrix)
        self._nrows = len(rows)
        self._prefix = bool(np.array_equal(self._rows, np.arange(len(rows))))  # Cx[:R]
        # positions whose merged bound is the domain's: leaving it is a domain rejection
        self._dom_only = (lo[:d] == self._dlo) & (hi[:d] == self._dhi)
        self._lo_t, self._hi_t = lo.tolist(), hi.tolist()
        if ulo is not None:
            self._ulo_t, self._uhi_t = self._ulo[:, 0].tolist(), self._uhi[:, 0].tolist()
        self.counts = dict.fromkeys(_COUNTERS, 0)

    @classmethod
    def for_problem(cls, problem) -> "EdgeChecker":
        """The checker of a `kinorrt.problem.load.Problem`: its world, position indices and state
        and input bounds."""
        return cls(problem.world, problem.position, state_lower=problem.state_lower,
                   state_upper=problem.state_upper, input_lower=problem.input_lower,
                   input_upper=problem.input_upper)

    def kernel_params(self, dx: int, du: int) -> EdgeArrays | None:
        """What `kinorrt.kernels.EdgeKernel` needs to decide edges as `poly_valid` does, for
        states of degree ``dx`` and inputs of degree ``du``; None for a subclass (its checks
        may differ, so the kernel must not bypass them)."""
        if type(self) is not EdgeChecker:
            return None
        bounded = self.input_lower is not None
        return EdgeArrays(
            d=self.world.dim, rows=self._rows, lo=np.array(self._lo_t),
            hi=np.array(self._hi_t), dom_only=self._dom_only, urows=self._urows,
            ulo=self._ulo[:, 0] if bounded else np.zeros(0),
            uhi=self._uhi[:, 0] if bounded else np.zeros(0), S8=poly.edge_mats(dx)["S"][8],
            S8u=poly.edge_mats(du)["S"][8], S2=pieces(2 * dx, 8),
            **self._obstacles.kernel_arrays())

    def sample_params(self) -> dict | None:
        """What `sample_verdict` tests, as plain arrays for `kinorrt.kernels.CertKernel`
        (through ``CertifiedSampling.kernel_params``): position indices, the domain with and
        without its tolerance, state bounds (None: none) and bounded inputs with their
        tolerance, the obstacles as ``World._hits`` tests them; None for a subclass (its
        checks may differ, so the kernel must not bypass them)."""
        if type(self) is not EdgeChecker:
            return None
        w = self.world
        polys = w.polytopes
        bounded = self._urows.size > 0
        return dict(
            pos=self.position, urows=self._urows, tol=float(w.tol),
            lower=w.lower, upper=w.upper, dlo=self._dlo, dhi=self._dhi,
            slo=self._slo if self.state_lower is not None else None,
            shi=self._shi if self.state_lower is not None else None,
            ulo=self._ulo[:, 0] if bounded else np.zeros(0),
            uhi=self._uhi[:, 0] if bounded else np.zeros(0),
            sc=w.sphere_centers, sr=w.sphere_radii, blo=w.box_lower, bhi=w.box_upper,
            br=w.box_radii,
            pstart=np.cumsum([0] + [h.A.shape[0] for h in polys]),
            pa=np.concatenate([h.A for h in polys]) if polys else np.zeros((0, w.dim)),
            pb=np.concatenate([h.b for h in polys]) if polys else np.zeros(0))

    def _load(self, k1: int):
        self._mats[k1] = m = (np.arange(k1, dtype=float), poly.edge_mats(k1 - 1)["S"][8])
        return m

    def _reject(self, cause: str) -> bool:
        self.counts[cause] += 1
        return False

    def _verdict_reject(self, cause: str) -> None:
        self.counts[cause] += 1

    def rejected(self, cause: str) -> bool:
        """False, counted under ``cause`` (one of the checker's ``counts``): a rejection
        decided outside the checker (`kinorrt.world.linear`)."""
        if cause not in self.counts:
            raise GeometryError("cause", f"expected one of {sorted(self.counts)}, got {cause!r}")
        return self._reject(cause)

    def poly_valid(self, Cx, Cu, tf) -> bool:
        """Exact validity of the polynomial edge ``x_i(s) = sum_k Cx[i, k] s**k`` with
        control ``u_j(s) = sum_k Cu[j, k] s**k`` for s in [0, tf]: domain, obstacles, state
        and input bounds. ``Cu`` may be None when there are no input bounds. Each test is
        decided by the cheapest certificate that applies (see the module docstring)."""
        self.counts["checks"] += 1
        Cx = np.asarray(Cx, dtype=float)
        tf = float(tf)
        if not (0.0 <= tf < inf):
            raise GeometryError("tf", f"expected a finite duration >= 0, got {tf}")
        if Cx.ndim != 2 or Cx.shape[0] <= self._pmax or (
                self.n is not None and Cx.shape[0] != self.n):
            raise GeometryError("Cx", f"expected shape ({self.n or 'n'}, k+1), got {Cx.shape}")
        k1 = Cx.shape[1]
        ar, S8 = self._mats.get(k1) or self._load(k1)
        A = (Cx[: self._nrows] if self._prefix else Cx[self._rows]) * tf ** ar  # in tau
        W = A @ S8                                               # 8-piece Bernstein
        hmin, hmax = W.min(1).tolist(), W.max(1).tolist()       # hull of each row
        for a, b, lo, hi in zip(hmin, hmax, self._lo_t, self._hi_t):
            if not (lo <= a and b <= hi):                       # NaN fails too
                i = self._leaving_row(A, W, self._lo_t, self._hi_t, hmin, hmax)
                if i >= 0:
                    return self._reject(self._bound_cause(A, i))
                break
        if self._urows.size:
            Cu = np.asarray(Cu, dtype=float)
            if Cu.ndim != 2 or Cu.shape[0] != self.input_lower.shape[0]:
                raise GeometryError("Cu", f"expected shape ({self.input_lower.shape[0]}, "
                                   f"j+1), got {Cu.shape}")
            ar, S8 = self._mats.get(Cu.shape[1]) or self._load(Cu.shape[1])
            Au = Cu[self._urows] * tf ** ar
            Wu = Au @ S8
            umin, umax = Wu.min(1).tolist(), Wu.max(1).tolist()
            if not all(lo <= a and b <= hi for a, b, lo, hi in
                       zip(umin, umax, self._ulo_t, self._uhi_t)):
                if self._leaving_row(Au, Wu, self._ulo_t, self._uhi_t, umin, umax) >= 0:
                    return self._reject("rejected_input_bound")
        d = self.world.dim
        hit, solved = self._obstacles.hit(A[:d], W[:d], hmin[:d], hmax[:d])
        self.counts["exact_solves"] += solved
        return self._reject("rejected_obstacle") if hit else True

    def _leaving_row(self, A, W, lo, hi, hmin, hmax) -> int:
        i, solved = poly.leaving_row(A, W, lo, hi, hmin, hmax)
        self.counts["exact_solves"] += solved
        return i

    def _bound_cause(self, A, i: int) -> str:
        if i >= self.world.dim:
            return "rejected_state_bound"
        if self._dom_only[i]:
            return "rejected_domain"
        vmin, vmax = poly.range01(A[i])
        out = vmin < self._dlo[i] or vmax > self._dhi[i]
        return "rejected_domain" if out else "rejected_state_bound"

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
            raise GeometryError("samples", f"expected t (T,) and X (T, n), got {t.shape}, "
                               f"{X.shape}")
        dt = np.diff(t)
        if (dt < 0).any() or not np.isfinite(X).all() or not (0 <= max_speed < np.inf):
            raise GeometryError("samples", "expected non-decreasing times, finite states and"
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

    def sample_verdict(self, X, U, mpos, mstate, minput):
        """Samples X (T, n), U (T, m) of an edge, each standing for its neighbourhood, whose
        points lie within ``mpos`` (T,) of the sample's position, within ``mstate`` (T, n) of
        its states and ``minput`` (T, m) of its inputs (`kinorrt.world.linear`): None when a
        sample itself is invalid (the rejection is counted by cause), else a bool mask (T,)
        of the samples whose neighbourhood is not proven valid."""
        P = X[:, self.position]
        w = self.world
        m = np.asarray(mpos, dtype=float)[:, None]
        und = ~((P >= w.lower + m - w.tol) & (P <= w.upper - m + w.tol)).all(1)
        if und.any() and not ((P >= self._dlo) & (P <= self._dhi)).all():
            return self._verdict_reject("rejected_domain")
        if self.state_lower is not None:
            if not ((X >= self._slo) & (X <= self._shi)).all():
                return self._verdict_reject("rejected_state_bound")
            und |= ~((X - mstate >= self._slo) & (X + mstate <= self._shi)).all(1)
        if self._urows.size:
            Uc, mu = U[:, self._urows], minput[:, self._urows]
            if not ((Uc >= self._ulo[:, 0]) & (Uc <= self._uhi[:, 0])).all():
                return self._verdict_reject("rejected_input_bound")
            und |= ~((Uc - mu >= self._ulo[:, 0]) & (Uc + mu <= self._uhi[:, 0])).all(1)
        hit = w._hits(P, m)
        if hit.any():
            if w._hits(P[hit], np.zeros((int(hit.sum()), 1))).any():
                return self._verdict_reject("rejected_obstacle")
            und |= hit
        return und
