"""Checking NLP edges (kinorrt.nlp.solver) before they enter a tree, and warm-starting them.

`verify_edge` integrates an edge's control under f with scipy and compares with its node
states; `dense_states` / `dense_trajectory` interpolate between the nodes (cubic Hermite with
slopes f); `check_edge` combines convergence, dense collision/bound checks and verification;
`closed_form_guess` warm-starts a solve from the linearization's closed form, and
`accept_edge` is the two together. `end_state_error` measures how far any edge misses its end
state on f.
"""
from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

from kinorrt.nlp.edge import NlpEdge, NlpGuess
from kinorrt.result import DenseTrajectory

if TYPE_CHECKING:       # type only: kinorrt.nlp.solver imports this module
    from kinorrt.nlp.solver import NlpSteer


class Verification(NamedTuple):
    ok: bool        # edge.success and error <= tol
    error: float    # max over nodes of |x(t_k) - X_k|_inf, x integrated by solve_ivp under f


def closed_form_guess(model, nlp: NlpSteer, kind: str, x0, target) -> NlpGuess | None:
    """Warm start from the closed form of the linearization (a kinorrt.steering.model Model): its
    optimal tf and x(t), u(t) on the NLP grid; None when the closed form has no finite tf."""
    b = model.steer(kind, x0, target)
    tf = float(b.tf[0])
    if not (math.isfinite(tf) and tf > 0):
        return None
    X, U = model.trajectory(x0, b.lam[0], tf, nlp.grid(tf), x1=b.xf[0])
    return NlpGuess(tf, X, U)


def dense_states(f, edge: NlpEdge, t) -> np.ndarray:
    """States (T, n) at times t: cubic Hermite through the nodes with slopes f(X_k, U_k)
    (error O(h^4), for collision checking between the nodes)."""
    slopes = np.asarray(f(edge.X.T, edge.U.T), dtype=float).T
    return CubicHermiteSpline(edge.t, edge.X, slopes, axis=0)(np.asarray(t, dtype=float))


class EdgeCheck(enum.Enum):
    """Outcome of `check_edge`."""
    OK = "ok"
    FAILED = "failed"           # ipopt did not converge (edge.success False)
    UNVERIFIED = "unverified"   # scipy under f does not reproduce the node states within tol
    INVALID = "invalid"         # collision or bound violation on the dense samples


def check_edge(nlp: NlpSteer, edge: NlpEdge, checker, position, dt: float = 0.01,
               tol: float = 1e-4) -> EdgeCheck:
    """Whether a solved edge may enter a tree: ipopt converged, `checker.sampled_valid`
    accepts its dense Hermite samples every <= dt seconds (position: state indices of the
    robot centre; speed bound 2 x the largest secant speed), and `verify_edge` is within tol
    (checked last: it costs the most)."""
    if not edge.success:
        return EdgeCheck.FAILED
    t = np.linspace(0.0, edge.tf, max(2, int(math.ceil(edge.tf / dt)) + 1))
    X = dense_states(nlp.f, edge, t)
    speed = float(np.max(np.linalg.norm(np.diff(X[:, position], axis=0), axis=1)) / t[1])
    if not checker.sampled_valid(t, X, edge.control(t), 2.0 * speed):
        return EdgeCheck.INVALID
    if not nlp.verify(edge, tol).ok:
        return EdgeCheck.UNVERIFIED
    return EdgeCheck.OK


def dense_trajectory(f, edge: NlpEdge) -> DenseTrajectory:
    """The edge as a `kinorrt.result.DenseTrajectory` (nodes, slopes f(X_k, U_k), controls)."""
    slopes = np.asarray(f(edge.X.T, edge.U.T), dtype=float).T
    return DenseTrajectory(edge.t.copy(), edge.X.copy(), slopes, edge.U.copy())


def accept_edge(nlp: NlpSteer, model, kind: str, x0, target, checker, position,
                dt: float = 0.01, tol: float = 1e-4) -> NlpEdge | None:
    """'Rank with the closed form, solve the NLP for accepted edges': the NLP warm-started
    from the closed form, kept only if `check_edge` passes."""
    edge = nlp.solve(kind, x0, target, warm=closed_form_guess(model, nlp, kind, x0, target))
    ok = check_edge(nlp, edge, checker, position, dt, tol) is EdgeCheck.OK
    return edge if ok else None


class _Evaluator:
    """f(x, u) -> xdot as numpy for one point, through a CasADi evaluation buffer (about
    1 us a call instead of about 30 us for ``f(x, u)``, which converts to DM each time);
    falls back to the plain call for functions without buffers (non-CasADi callables)."""

    def __init__(self, f, n: int, m: int):
        self.f = f
        self.x, self.u, self.out = np.zeros(n), np.zeros(m), np.zeros(n)
        try:
            self.buf, self.run = f.buffer()
            self.buf.set_arg(0, memoryview(self.x))
            self.buf.set_arg(1, memoryview(self.u))
            self.buf.set_res(0, memoryview(self.out))
        except (AttributeError, RuntimeError, TypeError):
            self.run = None

    def __call__(self, x, u) -> np.ndarray:
        if self.run is None:
            return np.asarray(self.f(x, u), dtype=float).ravel()
        self.x[:] = x
        self.u[:] = u
        self.run()
        return self.out.copy()


def verify_edge(f, edge: NlpEdge, tol: float = 1e-4, rtol: float = 1e-10,
                atol: float = 1e-10) -> Verification:
    """Integrate the edge's piecewise-linear control under f (solve_ivp, DOP853, interval by
    interval from X_0) and compare with the node states; ok needs edge.success too."""
    fx = _Evaluator(f, edge.X.shape[1], edge.U.shape[1])

    def rhs_for(k):
        t0, h = edge.t[k], edge.t[k + 1] - edge.t[k]
        ua, ub = edge.U[k], edge.U[k + 1]
        return lambda t, x: fx(x, ua + (t - t0) / h * (ub - ua))
    x = np.asarray(edge.X[0], dtype=float)
    error = 0.0
    for k in range(len(edge.t) - 1):
        if not edge.t[k + 1] > edge.t[k]:
            return Verification(False, math.inf)
        sol = solve_ivp(rhs_for(k), (edge.t[k], edge.t[k + 1]), x, method="DOP853",
                        rtol=rtol, atol=atol)
        if not sol.success:
            return Verification(False, math.inf)
        x = sol.y[:, -1]
        error = max(error, float(np.max(np.abs(x - edge.X[k + 1]))))
    return Verification(bool(edge.success and error <= tol), error)


def end_state_error(f, x0, x1, tf: float, control, rtol: float = 1e-10,
                    atol: float = 1e-10) -> float:
    """|x(tf) - x1|_inf for x integrated from x0 under f with the input control(t) -> (m,)
    (solve_ivp, DOP853): how far an edge misses its end state on f (inf if scipy fails)."""
    x0 = np.asarray(x0, dtype=float)
    fx = _Evaluator(f, len(x0), len(np.atleast_1d(control(0.0))))
    sol = solve_ivp(lambda t, x: fx(x, control(t)), (0.0, float(tf)), x0, method="DOP853",
                    rtol=rtol, atol=atol)
    if not sol.success:
        return math.inf
    return float(np.max(np.abs(sol.y[:, -1] - np.asarray(x1, dtype=float))))
