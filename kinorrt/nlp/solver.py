"""NLP steering on nonlinear dynamics x' = f(x, u) with CasADi and ipopt (runtime; no sympy).

Problem (one edge): minimise ``J = tf + int_0^tf u^T R u dt`` (plus ``1/2 x2(tf)^T S x2(tf)``
for kind "pffs") over the free final time tf and the control, subject to ``x' = f(x, u)``,
``x(0) = x0``, and ``x(tf) = target`` ("fixed") or ``x1(tf) = target`` ("pff", "pffs"; x1 are
the sampled components, x2 the free ones), input bounds, optional state bounds at the nodes,
and ``tf_min <= tf <= tf_max``.

Discretisation: direct multiple shooting on N equal intervals of length ``h = tf / N`` (tf is a
decision variable). Decision variables are tf, node states X_0..X_N and node controls
U_0..U_N; the control is continuous and piecewise linear,
``u(t) = U_k + (t - t_k) / h (U_{k+1} - U_k)`` on ``[t_k, t_k + h]``. Each interval is
integrated by `substeps` classical RK4 steps (stage controls from the same interpolation) and
``X_{k+1} = F(X_k, U_k, U_{k+1}, h)`` is a constraint. The control energy is integrated
exactly, ``h/3 (U_k'R U_k + U_k'R U_{k+1} + U_{k+1}'R U_{k+1})``, and bounds on the node
controls bound the whole control. On a double integrator this is exact: its optimal control is
linear in time (inside the class) and RK4 integrates ``x' = A x + B u`` with ``A^2 = 0`` and
linear u without error, so the NLP optimum is the continuous optimum up to ipopt's tolerance.
On nonlinear f the RK4 error remains: check edges with `verify_edge`
(kinorrt.nlp.verify, re-exported here with the other edge checks).

One ipopt solver per kind is built on first use (x0 and target are parameters) and reused.
Warm starts (`NlpGuess`, e.g. `closed_form_guess`) are resampled onto the grid. Without one,
a straight line in the state (zero control) is solved first at a fixed tf = `tf_guess`, then
with free tf from there: straight to free tf, ipopt's first step often collapses tf.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from kinorrt.errors import ArtifactError, SettingsError, UsageError
from kinorrt.nlp.edge import NlpEdge, NlpGuess  # noqa: F401 - also kinorrt.nlp.solver.<name>
from kinorrt.nlp.verify import (  # noqa: F401 - re-exported: the old import paths
    EdgeCheck, Verification, _Evaluator, accept_edge, check_edge, closed_form_guess,
    dense_states, dense_trajectory, end_state_error, verify_edge)
from kinorrt.steering.artifacts import regenerate_hint
from kinorrt.steering.protocol import SteerKind


F_FILE = "nlp_f.casadi"
JSON_FILE = "nlp.json"
FORMAT = 1
SUCCESS_STATUS = "Solve_Succeeded"


@dataclass(frozen=True)
class NlpSettings:
    """Discretisation and solver settings.

    intervals: shooting intervals N. substeps: RK4 steps per interval.
    tf_min, tf_max: bounds of the final time. tf_guess: initial tf without a warm start
    (None: 1 + distance between x0 and target in the sampled components).
    max_iter, tol: ipopt's iteration limit and convergence tolerance.
    ipopt: extra ipopt options as (name, value) pairs, e.g. (("print_level", 5),).
    """
    intervals: int = 30
    substeps: int = 2
    tf_min: float = 1e-2
    tf_max: float = 100.0
    tf_guess: float | None = None
    max_iter: int = 300
    tol: float = 1e-10
    ipopt: tuple = ()

    def __post_init__(self):
        for name in ("intervals", "substeps", "max_iter"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise SettingsError(f"NlpSettings.{name}", f"expected a positive integer, got {v!r}")
        for name in ("tf_min", "tf_max", "tol"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not (0 < v < math.inf):
                raise SettingsError(f"NlpSettings.{name}", f"expected a positive number, got {v!r}")
        if not self.tf_min < (self.tf_guess or self.tf_max) <= self.tf_max:
            raise SettingsError("NlpSettings", "expected tf_min < tf_guess (if given) <= "
                                f"tf_max, got {self.tf_min}, {self.tf_guess}, {self.tf_max}")


@dataclass
class NlpStats:
    """Counters of one NlpSteer: solves run, failures (success False), total seconds."""
    solves: int = 0
    failures: int = 0
    seconds: float = 0.0
    iterations: int = 0

    def as_counts(self) -> dict:
        """For Result.counts: nlp_solves, nlp_failures, nlp_seconds, nlp_iterations."""
        return {f"nlp_{k}": v for k, v in asdict(self).items()}


def _vector(v, size: int | None, name: str, default: float) -> np.ndarray:
    if v is None:
        return np.full(size, default)
    a = np.asarray([default if x is None else x for x in v], dtype=float).ravel()
    if size is not None and a.shape != (size,):
        raise UsageError(name, f"expected {size} values, got shape {a.shape}")
    return a


class NlpSteer:
    """Free-final-time two-point boundary value problems on f by direct multiple shooting."""

    def __init__(self, f: ca.Function, n: int, m: int, R, S=None, sampled=(), free=(),
                 input_lower=None, input_upper=None, state_lower=None, state_upper=None,
                 settings: NlpSettings | None = None, name: str = ""):
        if f.n_in() != 2 or f.size1_in(0) != n or f.size1_in(1) != m or f.size1_out(0) != n:
            raise UsageError("f", f"expected f(x[{n}], u[{m}]) -> xdot[{n}], got {f}")
        self.f = f if f.is_a("SXFunction") else f.expand()
        self.n, self.m, self.name = n, m, name
        self.R = np.asarray(R, dtype=float).reshape(m, m)
        self.sampled = np.asarray(sampled, dtype=int).ravel()
        self.free = np.asarray(free, dtype=int).ravel()
        if sorted(self.sampled.tolist() + self.free.tolist()) != list(range(n)):
            raise UsageError("sampled, free", f"{self.sampled.tolist()} and "
                             f"{self.free.tolist()} must cover 0..{n - 1} exactly once")
        self.S = None if S is None else np.asarray(S, dtype=float).reshape(len(self.free),
                                                                          len(self.free))
        self.input_lower = _vector(input_lower, m, "input_lower", -math.inf)
        self.input_upper = _vector(input_upper, m, "input_upper", math.inf)
        self.state_lower = _vector(state_lower, n, "state_lower", -math.inf)
        self.state_upper = _vector(state_upper, n, "state_upper", math.inf)
        for lo, hi, what in ((self.input_lower, self.input_upper, "input"),
                             (self.state_lower, self.state_upper, "state")):
            if np.any(lo > hi):
                raise UsageError(f"{what}_lower", f"exceeds {what}_upper: {lo} > {hi}")
        self.settings = settings or NlpSettings()
        self.kinds = (SteerKind.FIXED, SteerKind.PFF) + ((SteerKind.PFFS,) if self.S is not None
                                                             else ())
        self.stats = NlpStats()
        self._solvers: dict[str, ca.Function] = {}

    @classmethod
    def linear(cls, A, B, c=None, **kwargs) -> "NlpSteer":
        """An NlpSteer on f = A x + B u + c (for checks against the closed form)."""
        A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        n, m = B.shape
        c = np.zeros(n) if c is None else np.asarray(c, dtype=float)
        x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
        f = ca.Function("f", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)
                                      + ca.DM(c)], ["x", "u"], ["xdot"])
        return cls(f, n, m, **kwargs)

    def grid(self, tf: float) -> np.ndarray:
        """The node times for final time tf, (N + 1,)."""
        return np.linspace(0.0, tf, self.settings.intervals + 1)

    def _step(self) -> ca.Function:
        """F(x, ua, ub, h): `substeps` RK4 steps over one interval, u linear from ua to ub."""
        n, m, M = self.n, self.m, self.settings.substeps
        x0, ua, ub, h = ca.SX.sym("x", n), ca.SX.sym("ua", m), ca.SX.sym("ub", m), ca.SX.sym("h")
        x, dt = x0, h / M
        for i in range(M):
            u0, um, u1 = (ua + (ub - ua) * (s / M) for s in (i, i + 0.5, i + 1))
            k1 = self.f(x, u0)
            k2 = self.f(x + dt / 2 * k1, um)
            k3 = self.f(x + dt / 2 * k2, um)
            k4 = self.f(x + dt * k3, u1)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("rk4", [x0, ua, ub, h], [x])

    def _build(self, kind: str) -> ca.Function:
        n, m, N = self.n, self.m, self.settings.intervals
        tf = ca.SX.sym("tf")
        X, U = ca.SX.sym("X", n, N + 1), ca.SX.sym("U", m, N + 1)
        x0 = ca.SX.sym("x0", n)
        target = ca.SX.sym("target", n if kind == SteerKind.FIXED else len(self.sampled))
        h = tf / N
        step, R = self._step(), ca.DM(self.R)
        g = [X[:, 0] - x0]
        energy = 0
        for k in range(N):
            g.append(step(X[:, k], U[:, k], U[:, k + 1], h) - X[:, k + 1])
            a, b = U[:, k], U[:, k + 1]
            energy += ca.bilin(R, a, a) + ca.bilin(R, a, b) + ca.bilin(R, b, b)
        xN = X[:, N]
        g.append(xN - target if kind == SteerKind.FIXED else xN[self.sampled.tolist()] - target)
        J = tf + h / 3 * energy
        if kind == SteerKind.PFFS:
            x2 = xN[self.free.tolist()]
            J += 0.5 * ca.bilin(ca.DM(self.S), x2, x2)
        nlp = {"x": ca.vertcat(tf, ca.vec(X), ca.vec(U)), "p": ca.vertcat(x0, target),
               "f": J, "g": ca.vertcat(*g)}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": self.settings.max_iter, "ipopt.tol": self.settings.tol,
                "error_on_fail": False}
        opts.update({f"ipopt.{k}": v for k, v in self.settings.ipopt})
        return ca.nlpsol(f"nlp_{kind}", "ipopt", nlp, opts)

    def _solver(self, kind: str) -> ca.Function:
        if kind not in self.kinds:
            raise UsageError("kind", f"expected one of {self.kinds}, got {kind!r}")
        if kind not in self._solvers:
            self._solvers[kind] = self._build(kind)
        return self._solvers[kind]

    def _bounds(self):
        N = self.settings.intervals + 1
        lbx = np.concatenate([[self.settings.tf_min], np.tile(self.state_lower, N),
                              np.tile(self.input_lower, N)])
        ubx = np.concatenate([[self.settings.tf_max], np.tile(self.state_upper, N),
                              np.tile(self.input_upper, N)])
        return lbx, ubx

    def _initial(self, kind, x0, target, warm) -> np.ndarray:
        """Decision vector [tf, vec(X), vec(U)] from a warm start or a straight line."""
        if warm is None:
            xf = target.copy() if kind == SteerKind.FIXED else x0.copy()
            if kind != SteerKind.FIXED:
                xf[self.sampled] = target
            tf = self.settings.tf_guess or 1.0 + float(np.linalg.norm(
                xf[self.sampled] - x0[self.sampled]))
            s = np.linspace(0.0, 1.0, self.settings.intervals + 1)[:, None]
            X, U = (1 - s) * x0 + s * xf, np.zeros((len(s), self.m))
        else:
            tf = float(warm.tf)
            grid = self.grid(tf)
            t = getattr(warm, "t", None)
            X, U = np.asarray(warm.X, dtype=float), np.asarray(warm.U, dtype=float)
            if t is None and (X.shape[0] != len(grid) or U.shape[0] != len(grid)):
                raise UsageError("warm", f"X and U must have N + 1 = {len(grid)} rows without "
                                 f"t, got {X.shape} and {U.shape}")
            if t is not None:
                t = np.asarray(t, dtype=float) * (tf / float(t[-1]) if t[-1] > 0 else 1.0)
                X = np.stack([np.interp(grid, t, X[:, i]) for i in range(self.n)], axis=1)
                U = np.stack([np.interp(grid, t, U[:, j]) for j in range(self.m)], axis=1)
        tf = min(max(tf, self.settings.tf_min), self.settings.tf_max)
        U = np.clip(U, self.input_lower, self.input_upper)
        return np.concatenate([[tf], X.ravel(), U.ravel()])

    def solve(self, kind: str, x0, target, warm: NlpGuess | NlpEdge | None = None) -> NlpEdge:
        """Solve one edge. Solver failures give success=False with ipopt's status, never raise;
        malformed arguments raise UsageError."""
        solver = self._solver(kind)
        x0 = _vector(x0, self.n, "x0", 0.0)
        width = self.n if kind == SteerKind.FIXED else len(self.sampled)
        target = _vector(target, width, "target", 0.0)
        w0 = self._initial(kind, x0, target, warm)
        lbx, ubx = self._bounds()
        p = np.concatenate([x0, target])
        N, n, m = self.settings.intervals, self.n, self.m
        start = time.perf_counter()
        iterations = 0
        if warm is None:   # cold: first solve at the guessed tf, then free tf from there
            lo, hi = lbx.copy(), ubx.copy()
            lo[0] = hi[0] = w0[0]
            status, its, w = self._run(solver, w0, p, lo, hi)
            iterations += its
            if np.all(np.isfinite(w)):
                w0 = w
        status, its, w = self._run(solver, w0, p, lbx, ubx)
        iterations += its
        seconds = time.perf_counter() - start
        tf = float(w[0])
        X = w[1:1 + n * (N + 1)].reshape(N + 1, n)
        U = w[1 + n * (N + 1):].reshape(N + 1, m)
        h = tf / N
        a, b = U[:-1], U[1:]
        quad = lambda p, q: np.einsum("ki,ij,kj->k", p, self.R, q)  # noqa: E731
        running = tf + h / 3 * float(np.sum(quad(a, a) + quad(a, b) + quad(b, b)))
        penalty = 0.0
        if kind == SteerKind.PFFS:
            x2 = X[-1, self.free]
            penalty = 0.5 * float(x2 @ self.S @ x2)
        success = status == SUCCESS_STATUS and bool(np.all(np.isfinite(w)))
        self.stats.solves += 1
        self.stats.failures += 0 if success else 1
        self.stats.seconds += seconds
        self.stats.iterations += iterations
        return NlpEdge(success=success, status=status, kind=kind, tf=tf,
                       cost=running + penalty, running=running, penalty=penalty,
                       t=self.grid(tf), X=X, U=U, iterations=iterations, seconds=seconds)

    @staticmethod
    def _run(solver, w0, p, lbx, ubx):
        """One ipopt call -> (status, iterations, solution vector); never raises."""
        try:
            sol = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
            stats = solver.stats()
            return (str(stats.get("return_status", "unknown")), int(stats.get("iter_count", 0)),
                    np.asarray(sol["x"], dtype=float).ravel())
        except RuntimeError as exc:   # evaluation errors inside casadi
            return f"error: {exc}", 0, np.asarray(w0, dtype=float)

    def verify(self, edge: NlpEdge, tol: float = 1e-4) -> Verification:
        """`verify_edge` under this steer's f."""
        return verify_edge(self.f, edge, tol)


def load_nlp(folder: str | Path, settings: NlpSettings | None = None) -> NlpSteer:
    """An NlpSteer from generated/<name>/ (nlp.json + nlp_f.casadi). Settings default to the
    discretisation recorded there; a missing or altered file raises ArtifactError."""
    folder = Path(folder)
    fix = f"regenerate with: {regenerate_hint(folder)}"
    try:
        info = json.loads((folder / JSON_FILE).read_text())
        text = (folder / info["function"]["file"]).read_text()
    except (FileNotFoundError, KeyError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{folder}: no usable NLP artifacts ({exc}); NLP steering needs "
                            f"a model spec with a [nonlinear] table; {fix}") from None
    if info.get("format") != FORMAT:
        raise ArtifactError(f"{folder / JSON_FILE}: format {info.get('format')!r}, expected "
                            f"{FORMAT}; {fix}")
    if hashlib.sha256(text.encode()).hexdigest() != info["function"]["sha256"]:
        raise ArtifactError(f"{folder / info['function']['file']}: hash does not match "
                            f"{JSON_FILE}; {fix}")
    manifest = folder / "manifest.json"
    if manifest.is_file() and json.loads(manifest.read_text()).get("spec_hash") != \
            info.get("spec_hash"):
        raise ArtifactError(f"{folder / JSON_FILE} is stale: its spec hash differs from "
                            f"manifest.json; {fix}")
    f = ca.Function.deserialize(text)
    if settings is None:
        d = info["discretisation"]
        settings = NlpSettings(intervals=d["intervals"], substeps=d["substeps"])
    b = info["bounds"]
    return NlpSteer(f, len(info["state"]), len(info["input"]), info["R"], info["S"],
                    info["sampled"], info["free"], b["input_lower"], b["input_upper"],
                    b["state_lower"], b["state_upper"], settings=settings, name=info["name"])
