"""Zero-order-hold trajectories of nilpotent models, shared by the route transcriptions
(`kinorrt.nlp.refine`: sampled constraints; `kinorrt.nlp.route.RouteNlp`: certified).

N intervals of one length h = T / N under constant controls. With A^q = 0 the
discretisation is exact (``x_{k+1} = Ad(h) x_k + Bd(h) u_k + cd(h)``, polynomials in h) and
every interval is a polynomial edge; `verify` checks each one exactly like a tree edge.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from kinorrt.errors import UsageError
from kinorrt.world.geometry import EdgeChecker

INTERVALS = 120
MAX_ITER = 3000
GOAL_EXACT = 1e-9                       # exact goal components: reached within this


@dataclass(frozen=True)
class Refined:
    """A zero-order-hold trajectory: knots X (N+1, n), controls U (N, m), interval h.

    cost = T + h sum u^T R u (the planner's cost); valid: every interval passed the exact
    edge check and X[-1] lies in the goal region; status: ipopt's return status."""
    X: np.ndarray
    U: np.ndarray
    h: float
    cost: float
    valid: bool
    margin: float
    status: str

    @property
    def duration(self) -> float:
        return self.h * self.U.shape[0]

    def samples(self, model, dt_max: float = 0.01) -> dict:
        """Dense samples t (T,), x (T, n), u (T, m), exact between the knots. Every interior
        knot appears twice at the same time: with the control of the interval it ends
        (left) and then with the one it starts (right), so linear interpolation of u
        reproduces the zero-order hold."""
        per = max(1, int(math.ceil(self.h / dt_max - 1e-9)))
        s = np.arange(per + 1) * (self.h / per)                    # both ends of an interval
        N = self.U.shape[0]
        Cx, _ = interval_polys(model, self.X[:-1], self.U)          # (N, n, q+1)
        x = np.einsum("kij,sj->ksi", Cx, s[:, None] ** np.arange(Cx.shape[2]))
        x[:, -1] = self.X[1:]                                       # the knots themselves
        t = (np.arange(N)[:, None] * self.h + s).reshape(-1)
        return {"t": t, "x": x.reshape(N * (per + 1), -1),
                "u": np.repeat(self.U, per + 1, axis=0)}


def nilpotency(model) -> int:
    """q with A^q = 0; UsageError for a model whose A is not nilpotent (refinement needs
    polynomial edges)."""
    A = np.asarray(model.A, float)
    P = np.eye(A.shape[0])
    for q in range(1, A.shape[0] + 1):
        P = P @ A
        if not P.any():
            return q
    raise UsageError("model", f"{model.name}: refinement needs a nilpotent A "
                                "(polynomial edges)")


def interval_polys(model, X, U):
    """Coefficients (ascending powers of s) of K zero-order-hold intervals from the states
    X (K, n) under the constant controls U (K, m): state (K, n, q+1), control (K, m, 1)."""
    A = np.asarray(model.A, float)
    q = nilpotency(model)
    X, U = np.asarray(X, float), np.asarray(U, float)
    drive = U @ np.asarray(model.B, float).T + np.asarray(model.c, float)
    cols, Ax, Ad = [X], X, drive
    for j in range(1, q + 1):
        Ax = Ax @ A.T
        cols.append((Ax + Ad) / math.factorial(j))
        Ad = Ad @ A.T
    return np.stack(cols, axis=2), U[:, :, None]


def interval_poly(model, x, u):
    """`interval_polys` of one interval: state (n, q+1), control (m, 1)."""
    Cx, Cu = interval_polys(model, np.asarray(x, float)[None], np.asarray(u, float)[None])
    return Cx[0], Cu[0]


def _discretise(model, h):
    """Exact Ad(h), Bd(h), cd(h) as CasADi expressions of the symbol h."""
    A, B, c = (np.asarray(v, float) for v in (model.A, model.B, model.c))
    n, q = A.shape[0], nilpotency(model)
    Ad, Gd = ca.DM.eye(n), ca.DM.zeros(n, n)       # Gd = int_0^h e^{Ar} dr
    P = np.eye(n)
    for j in range(q + 1):
        if j:
            Ad = Ad + ca.DM(P) * h ** j / math.factorial(j)
        Gd = Gd + ca.DM(P) * h ** (j + 1) / math.factorial(j + 1)
        P = P @ A
    return Ad, ca.mtimes(Gd, ca.DM(B)), ca.mtimes(Gd, ca.DM(c))


def _inputs_and_goal(opti, X, U, T, model, problem) -> None:
    """The finite input bounds on every interval, the goal region at the last knot (box
    tolerances and the goal ball) and a positive duration T."""
    N = U.shape[1]
    ulo, uhi = np.asarray(problem.input_lower, float), np.asarray(problem.input_upper, float)
    for j in range(model.m):
        if np.isfinite(ulo[j]):
            opti.subject_to(U[j, :] >= ulo[j])
        if np.isfinite(uhi[j]):
            opti.subject_to(U[j, :] <= uhi[j])
    g, tol = problem.goal.state, problem.goal.tolerance
    for i in range(model.n):
        if tol[i] == 0:
            opti.subject_to(X[i, N] == g[i])
        elif np.isfinite(tol[i]):     # shrunk so that ipopt's feasibility tolerance stays in
            inner = tol[i] - 1e-6 * max(1.0, tol[i])
            opti.subject_to(opti.bounded(g[i] - inner, X[i, N], g[i] + inner))
    r = float(getattr(problem.goal, "radius", 0.0))
    if r > 0:                          # the goal ball, shrunk like the box tolerances
        inner = r - 1e-6 * max(1.0, r)
        opti.subject_to(sum((X[i, N] - g[i]) ** 2 for i in problem.goal.ball) <= inner ** 2)
    opti.subject_to(T >= 1e-3)


def verify(model, problem, X, U, h, checker=None) -> tuple[bool, float]:
    """(valid, cost) of a zero-order-hold trajectory: every interval checked exactly by the
    planner's edge checker, the knots consistent with the dynamics (1e-6), X[-1] in the goal
    region (its exact components within GOAL_EXACT)."""
    checker = checker or EdgeChecker.for_problem(problem)
    goal = problem.goal
    miss = np.abs(X[-1] - goal.state) - np.where(goal.tolerance == 0, GOAL_EXACT,
                                                  goal.tolerance)
    ok = bool(np.allclose(X[0], problem.start, atol=1e-9, rtol=0)) and bool(np.all(miss <= 0))
    if getattr(goal, "radius", 0.0) > 0:
        b = list(goal.ball)
        ok = ok and float(np.linalg.norm(X[-1][b] - goal.state[b])) <= goal.radius
    R = np.asarray(model.R, float)
    Cx, Cu = interval_polys(model, X[:-1], U)
    ends = Cx @ (h ** np.arange(Cx.shape[2]))
    ok = ok and bool(np.allclose(ends, X[1:], atol=1e-6, rtol=1e-9))
    for k in range(U.shape[0]):
        ok = ok and checker.poly_valid(Cx[k], Cu[k], h)
    cost = h * U.shape[0] + h * float(np.einsum("ki,ij,kj->", U, R, U))
    return ok, cost


def resample(model, X, U, h, intervals: int):
    """(X0, U0, T) of `path_guess` for a zero-order-hold trajectory (X, U, h): its states
    at the knots and its controls at the midpoints of ``intervals`` equal intervals."""
    N = U.shape[0]
    T = h * N
    Cx, _ = interval_polys(model, X[:-1], U)
    tk = np.linspace(0.0, T, intervals + 1)
    k = np.clip((tk / h).astype(int), 0, N - 1)
    s = tk - k * h
    X0 = np.einsum("kij,kj->ki", Cx[k], s[:, None] ** np.arange(Cx.shape[2]))
    X0[0], X0[-1] = X[0], X[-1]
    tm = 0.5 * (tk[:-1] + tk[1:])
    return X0, U[np.clip((tm / h).astype(int), 0, N - 1)], T


def path_guess(path, model, intervals: int):
    """(X0, U0, T): a path of closed-form edges sampled at the knots (states) and the
    interval midpoints (controls) of ``intervals`` equal intervals of its duration T."""
    T = float(sum(e.tf for e in path))
    ends = np.cumsum([0.0] + [float(e.tf) for e in path])
    tk = np.linspace(0.0, T, intervals + 1)
    tm = 0.5 * (tk[:-1] + tk[1:])
    X0, U0 = np.empty((intervals + 1, model.n)), np.empty((intervals, model.m))
    for t_all, out, col in ((tk, X0, 0), (tm, U0, 1)):
        edge = np.clip(np.searchsorted(ends, t_all, side="right") - 1, 0, len(path) - 1)
        for k, e in enumerate(path):
            sel = edge == k
            if sel.any():
                x, u = model.trajectory(np.asarray(e.x0, float), np.asarray(e.lam, float),
                                        float(e.tf), np.clip(t_all[sel] - ends[k], 0, e.tf),
                                        x1=np.asarray(e.x1, float))
                out[sel] = (x, u)[col]
    return X0, U0, T
