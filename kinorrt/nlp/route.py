"""`RouteNlp`: the anytime planner's certified route transcription (see its doc)."""
from __future__ import annotations

import hashlib
import math
from math import comb

import casadi as ca
import numpy as np

from kinorrt.errors import UsageError
from kinorrt.nlp.zoh import (INTERVALS, MAX_ITER, Refined, _discretise, _inputs_and_goal,
                             interval_polys, nilpotency, path_guess, resample, verify)
from kinorrt.world.geometry import EdgeChecker

_ROUTES: dict = {}
SPLIT = 2               # sub-pieces per interval of the sphere certificates (RouteNlp)
ROUTE_MARGINS = (1e-6, 1e-4, 1e-3)   # RouteNlp: the constraints certify, margins cover ipopt


def bernstein_matrix(q: int, t0: float = 0.0, t1: float = 1.0) -> np.ndarray:
    """M (q+1, q+1): the Bernstein coefficients of degree q on the piece [t0, t1] of
    [0, 1] of the polynomial with ascending power coefficients a (in tau in [0, 1]) are
    ``M @ a``."""
    P = np.zeros((q + 1, q + 1))              # a' = P a: powers of sigma, tau = t0 + w sigma
    w = t1 - t0
    for j in range(q + 1):
        for k in range(j, q + 1):
            P[j, k] = comb(k, j) * t0 ** (k - j) * w ** j
    Bm = np.array([[comb(i, j) / comb(q, j) if j <= i else 0.0 for j in range(q + 1)]
                   for i in range(q + 1)])
    return Bm @ P


def product_weights(q: int) -> np.ndarray:
    """W (2q+1, q+1, q+1): the Bernstein coefficients of degree 2q of a product of two
    degree-q polynomials with Bernstein coefficients b, c are ``sum_ij W[k, i, j] b_i c_j``."""
    W = np.zeros((2 * q + 1, q + 1, q + 1))
    for i in range(q + 1):
        for j in range(q + 1):
            W[i + j, i, j] = comb(q, i) * comb(q, j) / comb(2 * q, i + j)
    return W


def plane_normals(d: int) -> np.ndarray:
    """Unit normals of the faces, edges and corners of a d-box: {-1, 0, 1}^d without 0."""
    grid = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * d, indexing="ij")).reshape(d, -1).T
    grid = grid[np.any(grid != 0, axis=1)]
    return grid / np.linalg.norm(grid, axis=1, keepdims=True)


class RouteNlp:
    """The anytime planner's route transcription: `kinorrt.nlp.refine.refine`'s direct
    transcription (same exact zero-order-hold dynamics, cost, inputs, start and goal), built
    once for a model, a problem and an interval count, with constraints that *certify*
    every interval instead of sampling it, so that a converged solve passes the exact
    verification at the first margin:

    * each interval's state is a polynomial of degree q (A^q = 0); its Bernstein
      coefficients on the interval (linear in the knot and the control, polynomial in h)
      bound it (convex hull);
    * domain and state bounds: every Bernstein coefficient of the bounded rows inside;
    * boxes (inflated: rounded by the robot radius): every coefficient of the position in
      one half-plane ``n . p >= support(n) + margin``, n a face, edge or corner normal of
      the box chosen per interval from the guess (the one that separates the guess's points
      there most: `plane_normals`), so the route keeps its side of every box and rounds
      corners without cutting them;
    * polytopes (faces moved out by the robot radius): every coefficient of the position
      beyond one face, ``a_i . p >= b_i + margin``, the face chosen per interval from the
      guess (the one that separates its points there most);
    * spheres: on each of SPLIT sub-pieces of an interval, the Bernstein coefficients of
      degree 2q of ``|p(s) - c|^2`` (`product_weights`) at least ``(r + margin)^2``.

    The planes are parameters (chosen per guess), the margin is one, the guess is the
    initial point; one refinement is one call (ipopt, SX-expanded). The result is verified
    exactly like a tree edge either way (`verify`).

    With ``free_planes`` the boxes' planes are variables too, started at the guess's
    choice: per box and interval (n, o) with ``|n| <= 1``, ``n . v + r <= o`` at the box's
    corners v (so the rounded box lies below: its support is at most ``max n . v + r|n|``)
    and ``n . p >= o + margin`` on the coefficients. The planes then turn with the route as
    it moves (fixed planes hold each interval to the side of the box its guess was on, so
    a route whose timing shifts along the boxes can only creep, a little per re-solve:
    quadrotor_code seed 0, 12.82 after one solve, 11.57 after ten). Bilinear, so about 4x
    the time per ipopt iteration: used coarse, as a scout whose solution is the guess of a
    fixed-plane refinement (`refine`'s ``scout``)."""

    def __init__(self, model, problem, intervals: int = INTERVALS, max_iter: int = MAX_ITER,
                 free_planes: bool = False):
        q = nilpotency(model)
        self.model, self.problem, self.N, self.q = model, problem, int(intervals), q
        world, pos = problem.world, np.asarray(problem.position, int)
        self.pos, self.world = pos, world
        N, n, m, d = self.N, model.n, model.m, len(pos)
        A, B, c = (np.asarray(v, float) for v in (model.A, model.B, model.c))
        opti = ca.Opti()
        X, U, T = opti.variable(n, N + 1), opti.variable(m, N), opti.variable()
        margin = opti.parameter()
        nb = len(world.box_lower) + len(world.polytopes)       # planar: boxes, polytopes
        ns = len(world.sphere_centers)
        planes = opti.parameter(d + 1, max(1, N * nb))   # per obstacle and interval: normal, offset
        h = T / N
        Ad, Bd, cd = _discretise(model, h)
        R = ca.DM(R_ := np.asarray(model.R, float))
        Xk = X[:, :N]
        opti.minimize(T + h * ca.sum2(ca.sum1(U * ca.mtimes(ca.DM(R_), U))))
        opti.subject_to(X[:, 0] == ca.DM(problem.start))
        opti.subject_to(ca.vec(X[:, 1:] - ca.mtimes(Ad, Xk) - ca.mtimes(Bd, U) -
                               ca.repmat(cd, 1, N)) == 0)
        drive = ca.mtimes(ca.DM(B), U) + ca.repmat(ca.DM(c), 1, N)
        coef, Ax, Adr = [Xk], Xk, drive                  # tau powers: col_j h^j
        for j in range(1, q + 1):
            Ax = ca.mtimes(ca.DM(A), Ax)
            coef.append((Ax + Adr) * (h ** j / math.factorial(j)))
            Adr = ca.mtimes(ca.DM(A), Adr)
        M = bernstein_matrix(q)
        bern = [sum(M[i, j] * coef[j] for j in range(q + 1) if M[i, j]) for i in range(q + 1)]
        slo, shi = np.asarray(problem.state_lower, float), np.asarray(problem.state_upper, float)
        rows = sorted(set(np.flatnonzero(np.isfinite(slo) | np.isfinite(shi)).tolist()))
        for b in bern[1:q]:                  # the knots themselves: below, with the rest
            for i in rows:
                self._bound(opti, b[i, :], slo[i], shi[i])
            for a, i in enumerate(pos):
                self._bound(opti, b[int(i), :], world.lower[a], world.upper[a])
        for i in rows:
            self._bound(opti, X[i, 1:], slo[i], shi[i])
        for a, i in enumerate(pos):
            self._bound(opti, X[int(i), 1:], world.lower[a], world.upper[a])
        P = [b[list(pos), :] for b in bern]                    # (d, N) each
        nbox = len(world.box_lower)
        self.free_planes = bool(free_planes) and nbox > 0
        if self.free_planes:      # the boxes' planes are variables, started at `planes`
            free = opti.variable(d + 1, N * nbox)
            corners = np.array(np.meshgrid(*[[0.0, 1.0]] * d, indexing="ij")).reshape(d, -1).T
            for k, (lo, hi, r) in enumerate(zip(world.box_lower, world.box_upper,
                                                world.box_radii)):
                cols = slice(k * N, (k + 1) * N)
                nrm, off = free[:d, cols], free[d, cols]
                V = ca.DM(lo + corners * (hi - lo))                       # (2^d, d)
                # |n| <= 1 and n . v + r <= off at every corner: the rounded box is below
                opti.subject_to(ca.vec(ca.mtimes(V, nrm) + r - ca.repmat(off, V.shape[0], 1))
                                <= 0)
                opti.subject_to(ca.sum1(nrm * nrm) <= 1)
        for k in range(nb):
            src = free if self.free_planes and k < nbox else planes
            nrm, off = src[:d, k * N:(k + 1) * N], src[d, k * N:(k + 1) * N]
            for Pi in P:             # the knots too: each interval has its own plane
                opti.subject_to(ca.sum1(nrm * Pi) - off >= margin)
        if ns:
            W = product_weights(q)
            for s in range(SPLIT):
                S = bernstein_matrix(q, s / SPLIT, (s + 1) / SPLIT) @ np.linalg.inv(M)
                Q = [sum(S[i, j] * P[j] for j in range(q + 1) if S[i, j]) for i in range(q + 1)]
                for cen, r in zip(world.sphere_centers, world.sphere_radii):
                    D = [Qi - ca.repmat(ca.DM(cen), 1, N) for Qi in Q]
                    dots = {(i, j): ca.sum1(D[i] * D[j]) for i in range(q + 1)
                            for j in range(i, q + 1)}
                    for kk in range(2 * q + 1):
                        e = 0
                        for i in range(q + 1):
                            j = kk - i
                            if 0 <= j <= q and W[kk, i, j]:
                                e = e + W[kk, i, j] * dots[(min(i, j), max(i, j))]
                        opti.subject_to(e >= (r + margin) ** 2)
        _inputs_and_goal(opti, X, U, T, model, problem)
        opti.solver("ipopt", {"print_time": False, "expand": True},
                    {"print_level": 0, "sb": "yes", "max_iter": int(max_iter), "tol": 1e-10,
                     "acceptable_tol": 1e-8, "constr_viol_tol": 1e-10})
        if self.free_planes:
            self._fn = opti.to_function("route", [X, U, T, margin, planes, free],
                                        [X, U, T])
        else:
            self._fn = opti.to_function("route", [X, U, T, margin, planes], [X, U, T])
        self.margins = ROUTE_MARGINS
        self._nb, self._d = nb, d
        self.boxes = nb > 0
        self._normals = plane_normals(d)
        self._R = R

    @staticmethod
    def _bound(opti, e, lo: float, hi: float) -> None:
        if np.isfinite(lo):
            opti.subject_to(e >= lo)
        if np.isfinite(hi):
            opti.subject_to(e <= hi)

    @classmethod
    def cached(cls, model, problem, intervals: int = INTERVALS,
               max_iter: int = MAX_ITER, free_planes: bool = False) -> "RouteNlp":
        """One transcription per model, problem content and size in this process (built
        functions are reused like `kinorrt.steering.model.load_model`'s models)."""
        w = problem.world
        parts = [np.asarray(v, float).tobytes() for v in (
            problem.start, problem.goal.state, problem.goal.tolerance, problem.state_lower,
            problem.state_upper, problem.input_lower, problem.input_upper, problem.position,
            w.lower, w.upper, w.sphere_centers, w.sphere_radii, w.box_lower, w.box_upper,
            w.box_radii, *[v for h in w.polytopes for v in (h.A, h.b)], model.A, model.B,
            model.c, model.R)]
        key = (model.name, int(intervals), int(max_iter), bool(free_planes),
               hashlib.sha256(b"".join(parts)).hexdigest())
        if key not in _ROUTES:
            _ROUTES[key] = cls(model, problem, intervals, max_iter, free_planes)
        return _ROUTES[key]

    @staticmethod
    def forget(nlp) -> None:
        """Drop ``nlp`` from the process's cache of `cached` (its holders keep it): a
        planner that moved to a finer transcription frees the coarser one's memory unless
        another planner holds it; a later `cached` call builds it again."""
        for key in [k for k, v in _ROUTES.items() if v is nlp]:
            del _ROUTES[key]

    def planes(self, G) -> np.ndarray:
        """Per box and interval, the half-plane (unit normal, offset = the inflated box's
        support) that separates the points G[k] (N, K, d) of interval k most, among
        `plane_normals` and the direction from the box to the point of G[k] nearest to it;
        per polytope and interval, the face (of the checked polytope) that does."""
        world, d, N = self.world, self._d, self.N
        fixed = self._normals                                     # (C, d)
        out = np.zeros((d + 1, max(1, N * self._nb)))
        boxes = list(zip(world.box_lower, world.box_upper, world.box_radii))
        for b, hs in enumerate(world.polytopes, len(boxes)):    # a face of the polytope
            sep = np.einsum("fd,kpd->kfp", hs.A, G).min(axis=2) - hs.b     # (N, F)
            best = np.argmax(sep, axis=1)
            out[:d, b * N:(b + 1) * N] = hs.A[best].T
            out[d, b * N:(b + 1) * N] = hs.b[best]
        for b, (lo, hi, r) in enumerate(boxes):
            gap = G - np.clip(G, lo, hi)                                 # (N, K, d)
            dist = np.linalg.norm(gap, axis=2)
            near = gap[np.arange(N), np.argmax(-dist, axis=1)]            # (N, d)
            size = np.linalg.norm(near, axis=1, keepdims=True)
            own = np.where(size > 0, near / np.maximum(size, 1e-300), fixed[0])
            nrm = np.concatenate([np.broadcast_to(fixed, (N,) + fixed.shape),
                                  own[:, None]], axis=1)                 # (N, C+1, d)
            support = np.maximum(nrm * lo, nrm * hi).sum(axis=2) + r     # (N, C+1)
            sep = np.einsum("kcd,kpd->kcp", nrm, G).min(axis=2) - support
            best = np.where(sep[:, -1] >= 0, sep.shape[1] - 1, np.argmax(sep, axis=1))
            out[:d, b * N:(b + 1) * N] = nrm[np.arange(N), best].T
            out[d, b * N:(b + 1) * N] = support[np.arange(N), best]
        return out

    def positions(self, X, U, h, fine: int = 4) -> np.ndarray:
        """(N, fine + 1, d): the positions of a trajectory at fine + 1 equally spaced times
        of every interval (exact: the interval polynomials)."""
        Cx, _ = interval_polys(self.model, X[:-1], U)
        s = np.linspace(0.0, h, fine + 1)
        return np.einsum("kij,sj->ksi", Cx[:, self.pos], s[:, None] ** np.arange(Cx.shape[2]))

    def solve(self, X0, U0, T0, margin: float, G=None):
        """(X, U, h) from the guess, at ``margin``; G (N, K, d): the guess's positions in
        each interval that choose the box planes (default: the knots and their midpoint)."""
        if G is None:
            P0 = X0[:, self.pos]
            G = np.stack([P0[:-1], 0.5 * (P0[:-1] + P0[1:]), P0[1:]], axis=1)
        planes = self.planes(G)
        if self.free_planes:         # the boxes' planes start where `planes` puts them
            X, U, T = self._fn(X0.T, U0.T, T0, margin, planes,
                               planes[:, :self.N * len(self.world.box_lower)])
        else:
            X, U, T = self._fn(X0.T, U0.T, T0, margin, planes)
        n, m, N = self.model.n, self.model.m, self.N
        return np.array(X).T.reshape(N + 1, n), np.array(U).T.reshape(N, m), float(T) / N

    def guess(self, path, fine: int = 4):
        """(X0, U0, T0, G): `path_guess` of a planner path, and its positions at ``fine``
        + 1 equally spaced times of every interval (G, for the box planes)."""
        X0, U0, T0 = path_guess(path, self.model, self.N)
        Xf = path_guess(path, self.model, self.N * fine)[0][:, self.pos]
        idx = np.arange(self.N)[:, None] * fine + np.arange(fine + 1)[None]
        return X0, U0, T0, Xf[idx]

    def guess_of(self, X, U, h, fine: int = 4):
        """`guess` of a zero-order-hold trajectory (X, U, h) with any interval count
        (`resample`)."""
        X0, U0, T0 = resample(self.model, X, U, h, self.N)
        Xf = resample(self.model, X, U, h, self.N * fine)[0][:, self.pos]
        idx = np.arange(self.N)[:, None] * fine + np.arange(fine + 1)[None]
        return X0, U0, T0, Xf[idx]

    def refine(self, path, checker=None, margins=None, polish: int = 0,
               scout: "RouteNlp | None" = None) -> Refined:
        """`refine` of a planner path with this prebuilt transcription: the first margin
        whose result verifies, then up to ``polish`` re-solves from it with the box planes
        chosen from it (kept while valid and cheaper). With ``scout`` (a coarser RouteNlp
        with ``free_planes``), the guess is the scout's solution from the path (valid or
        not, it only places the route; this transcription certifies the result)."""
        if not path:
            raise UsageError("path", "expected a solution path with at least one edge")
        checker = checker or EdgeChecker.for_problem(self.problem)
        guesses = [self.guess(path)]
        if scout is not None:
            X0, U0, T0, G = scout.guess(path)
            Xs, Us, hs = scout.solve(X0, U0, T0, self.margins[0], G)
            if np.all(np.isfinite(Xs)) and np.all(np.isfinite(Us)) and hs > 0:
                guesses.insert(0, self.guess_of(Xs, Us, hs))   # the path's if none verifies
        last = None
        for X0, U0, T0, G in guesses:
            for margin in (self.margins if margins is None else margins):
                X, U, h = self.solve(X0, U0, T0, margin, G)
                valid, cost = verify(self.model, self.problem, X, U, h, checker)
                last = Refined(X, U, h, cost, valid, margin, "route_nlp")
                if valid:
                    break
            if last.valid:
                break
        for _ in range(polish if last.valid and self._nb else 0):
            # the box planes again, from the refined trajectory itself (sequential)
            X, U, h = self.solve(last.X, last.U, last.duration, last.margin,
                                 self.positions(last.X, last.U, last.h))
            valid, cost = verify(self.model, self.problem, X, U, h, checker)
            if not (valid and cost < last.cost):
                break
            last = Refined(X, U, h, cost, valid, last.margin, "route_nlp")
        return last
