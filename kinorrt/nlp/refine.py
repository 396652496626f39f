"""Local optimisation of a solution within its route, verified like a tree edge.

RRT* returns a path of closed-form edges through knots it sampled; the best trajectory through
the same gaps between obstacles is usually cheaper. `refine` finds it, `optimise_route` does
the same from a drawn polyline (to compare routes that the planner did not find).

Method (direct transcription, nilpotent A only):

* N zero-order-hold intervals of one length h = T / N, T free. With A^q = 0 the
  discretisation is exact: ``x_{k+1} = Ad(h) x_k + Bd(h) (u_k) + cd(h)``, ``Ad = sum_j A^j
  h^j / j!``, ``Bd = sum_j A^j h^(j+1) / (j+1)! B`` (polynomials in h), and the cost
  ``T + h sum_k u_k^T R u_k`` is the problem's cost of that control, exactly.
* Constraints at every knot and interval midpoint (the midpoint state is exact too): spheres
  as squared distance >= (inflated radius + margin)^2; a box or a polytope by the one face
  that separates the initial guess there (linear, keeps the route's side; a guess point
  inside gets the face nearest to leaving); domain and state bounds; input
  bounds on u_k (exact, u is constant per interval); the start; the goal region.
* ipopt solves it from the given path (or polyline).
* Verification: every interval is a polynomial edge ``x(s), u(s)`` and is checked by the
  planner's `EdgeChecker.poly_valid`, exactly (obstacles, domain, bounds); the goal region
  and the cost are recomputed. When an interval fails, the margin grows tenfold and ipopt
  runs again (MAX_TRIES); a result is returned with ``valid`` False rather than hidden if
  no margin works, and `refine` keeps the planner's path unless the refined one is valid
  and cheaper.

`Refined`, `verify` and the zero-order-hold helpers live in `kinorrt.nlp.zoh`, the certified
transcription `RouteNlp` in `kinorrt.nlp.route` (both re-exported here).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from kinorrt.errors import UsageError
from kinorrt.nlp.route import (  # noqa: F401 - re-exported
    ROUTE_MARGINS, SPLIT, RouteNlp, bernstein_matrix, plane_normals, product_weights)
from kinorrt.nlp.zoh import (  # noqa: F401 - re-exported
    GOAL_EXACT, INTERVALS, MAX_ITER, Refined, _discretise, _inputs_and_goal, interval_poly,
    interval_polys, nilpotency, path_guess, resample, verify)
from kinorrt.world.geometry import EdgeChecker

MARGINS = (1e-4, 1e-3, 1e-2, 5e-2)     # obstacle margins tried in turn


def _box_face(p, lo, hi):
    """(axis, side) of the face of box [lo, hi] that separates point p most (side +1: p
    above hi, -1: p below lo)."""
    g = np.concatenate([lo - p, p - hi])
    i = int(np.argmax(g))
    d = lo.shape[0]
    return (i - d, 1) if i >= d else (i, -1)


def _polytope_face(p, hs) -> int:
    """The face of the checked polytope ``hs`` (`kinorrt.world.polytope.Halfspaces`) that
    separates point p most (the largest a_i . p - b_i)."""
    return int(np.argmax(hs.A @ p - hs.b))


def _state_bounds(opti, x, bounded, slo, shi) -> None:
    """The finite state bounds ``slo``/``shi`` of the components ``bounded`` on the point x."""
    for i in bounded:
        if np.isfinite(slo[i]):
            opti.subject_to(x[int(i)] >= slo[i])
        if np.isfinite(shi[i]):
            opti.subject_to(x[int(i)] <= shi[i])


def _solve(model, problem, X0, U0, T0, margin, max_iter=MAX_ITER):
    """One ipopt solve from the guess (X0, U0, T0); returns (X, U, h, status)."""
    world, pos = problem.world, np.asarray(problem.position, int)
    N, n = U0.shape[0], model.n
    opti = ca.Opti()
    X, U, T = opti.variable(n, N + 1), opti.variable(model.m, N), opti.variable()
    h = T / N
    Ad, Bd, cd = _discretise(model, h)
    Ah, Bh, ch = _discretise(model, h / 2)
    R = ca.DM(np.asarray(model.R, float))
    energy = sum(ca.bilin(R, U[:, k], U[:, k]) for k in range(N))
    opti.minimize(T + h * energy)
    opti.subject_to(X[:, 0] == ca.DM(problem.start))
    pts, guess = [], []
    for k in range(N):
        opti.subject_to(X[:, k + 1] == ca.mtimes(Ad, X[:, k]) + ca.mtimes(Bd, U[:, k]) + cd)
        mid = ca.mtimes(Ah, X[:, k]) + ca.mtimes(Bh, U[:, k]) + ch
        pts += [X[:, k + 1], mid]
        guess += [X0[k + 1], 0.5 * (X0[k] + X0[k + 1])]
    slo, shi = np.asarray(problem.state_lower, float), np.asarray(problem.state_upper, float)
    dlo, dhi = world.lower, world.upper
    bounded = np.flatnonzero(np.isfinite(slo) | np.isfinite(shi))
    for x, xg in zip(pts, guess):
        p = x[list(pos)]
        for c, r in zip(world.sphere_centers, world.sphere_radii):
            opti.subject_to(ca.sumsqr(p - ca.DM(c)) >= (r + margin) ** 2)
        for lo, hi, r in zip(world.box_lower, world.box_upper, world.box_radii):
            axis, side = _box_face(xg[pos], lo, hi)
            face = hi[axis] + r + margin if side > 0 else lo[axis] - r - margin
            opti.subject_to(side * (p[axis] - face) >= 0)
        for hs in world.polytopes:
            i = _polytope_face(xg[pos], hs)
            opti.subject_to(ca.dot(ca.DM(hs.A[i]), p) - hs.b[i] >= margin)
        opti.subject_to(opti.bounded(dlo, p, dhi))
        _state_bounds(opti, x, bounded, slo, shi)
    _inputs_and_goal(opti, X, U, T, model, problem)
    opti.set_initial(X, X0.T)
    opti.set_initial(U, U0.T)
    opti.set_initial(T, T0)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-10,
                 "acceptable_tol": 1e-8, "constr_viol_tol": 1e-10})
    try:
        sol = opti.solve()
        status = "Solve_Succeeded"
    except RuntimeError:
        sol = opti.debug
        status = str(opti.stats().get("return_status", "failed"))
    Xs, Us = np.atleast_2d(sol.value(X)).reshape(n, N + 1).T, \
        np.atleast_2d(sol.value(U)).reshape(model.m, N).T
    return Xs, Us, float(sol.value(T)) / N, status


def _from_guess(model, problem, X0, U0, T0, checker=None, margins=MARGINS,
                max_iter=MAX_ITER) -> Refined:
    checker = checker or EdgeChecker.for_problem(problem)     # one for every margin
    last = None
    for margin in margins:
        X, U, h, status = _solve(model, problem, X0, U0, T0, margin, max_iter)
        valid, cost = verify(model, problem, X, U, h, checker)
        last = Refined(X, U, h, cost, valid, margin, status)
        if valid:
            return last
    return last


def refine(path, model, problem, intervals: int = INTERVALS, checker=None,
           margins=MARGINS, max_iter: int = MAX_ITER) -> Refined:
    """Optimise a planner path (a list of closed-form `Edge`s) within its route; the
    obstacle ``margins`` are tried in turn until the result verifies (ipopt stops after
    ``max_iter`` iterations; the result is verified either way)."""
    if not path:
        raise UsageError("path", "expected a solution path with at least one edge")
    if any(getattr(e, "dense", None) is not None for e in path):
        raise UsageError("path", "refinement needs closed-form edges (no NLP edges)")
    nilpotency(model)
    X0, U0, T = path_guess(path, model, intervals)
    return _from_guess(model, problem, X0, U0, T, checker, margins, max_iter)


def optimise_route(via, model, problem, intervals: int = INTERVALS, speed: float = 1.5,
                   checker=None) -> Refined:
    """Optimise from a polyline start -> via points -> goal, travelled at ``speed`` (the
    guess); the optimum keeps the polyline's side of every box, and usually of every
    sphere."""
    pos = np.asarray(problem.position, int)
    expected = f"expected a list of points with {pos.shape[0]} coordinates each"
    try:
        via = np.asarray(via, float)
    except (TypeError, ValueError):
        raise UsageError("via", f"{expected}, got {via!r}") from None
    if via.ndim != 2 or via.shape[1] != pos.shape[0] or not np.isfinite(via).all():
        raise UsageError("via", f"{expected} (finite numbers), got {via.tolist()!r}")
    nilpotency(model)
    pts = np.vstack([problem.start[pos], via, problem.goal.state[pos]])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    T = float(arc[-1] / speed)
    s = np.linspace(0.0, arc[-1], intervals + 1)
    X0 = np.tile(np.asarray(problem.start, float), (intervals + 1, 1))
    X0[-1] = problem.goal.state
    X0[:, pos] = np.stack([np.interp(s, arc, pts[:, i]) for i in range(pos.shape[0])], 1)
    return _from_guess(model, problem, X0, np.zeros((intervals, model.m)), T, checker)
