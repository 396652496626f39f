"""A large-tf reference for the steering cost: the value function's Riccati ODE.

Independent of codegen/ and of tests/reference.py's float paths (it shares with `mp_cost`
only `reference.mp_blocks`, the mpmath Van Loan exponential, evaluated once, at the start
time). Why: the float reference's doubling drifts for unstable A past ~1e4 s (2e-8 relative
there, 4e-4 at 2.4e5 s) and mpmath's cost needs ~2 |mu| t / ln 10 digits (4000 at t = 1e3
on the cart-pole).

The cost of steering from x0 to a target y in time tf is J = tf + V(x0, tf), V the optimal
energy plus terminal penalty as a function of the start state and the time to go. V is a
quadratic form in z = [x0; y; 1] (y the full final state for `fixed`, its sampled part for
the PFF kinds), V = z^T K(tau) z with

    K = [[P, Q, q], [Q^T, N, n], [q^T, n^T, r]],

and the Hamilton-Jacobi-Bellman equation dV/dtau = V_x^T (A x + c) - V_x^T (B R^-1 B^T / 4) V_x
is, since z' = Az z + Bz u (Az = [[A, 0, c], [0, 0, 0], [0, 0, 0]], Bz = [B; 0; 0]), the one
Riccati equation K' = K Az + Az^T K - K Mz K, Mz = Bz R^-1 Bz^T; in blocks, with M = B R^-1 B^T
and the closed loop Acl = A - M P,

    P' = P A + A^T P - P M P,   Q' = Acl^T Q,   q' = Acl^T q + P c,
    N' = -Q^T M Q,   n' = Q^T c - Q^T M q,   r' = 2 q^T c - q^T M q.

All of it stays bounded for every A (P tends to a solution of the algebraic Riccati
equation, and the unstable free response never appears: nothing is e^{mu t}), and the
equation is contractive forward in tau (the linearised P' is dP Acl + Acl^T dP with Acl the
optimal closed loop), so a stiff solver at rtol 1e-12 integrates it to 1e9 s. K(t0) comes
from the exact quadratic form at a short t0 in mpmath (`_mp_K`): for `fixed`,
V = (y - Phi x0 - g)^T G^-1 (y - Phi x0 - g); for PFF the exact minimum over the free final
state (a Schur complement). K is independent of the pairs, so one integration (its dense
output, a piece per decade) serves a whole sweep.

Accuracy (tested against mp_cost, tests/steering/test_reference_long.py): 1e-10 relative on
the bundled models from t0 to 30 s, and against the float reference where that is sound.
"""
from __future__ import annotations

import numpy as np
from scipy import integrate

from reference import NumericModel, mp_blocks

RTOL = 1e-12
METHOD = "BDF"            # stiff throughout (LSODA's switch to Adams stalled past 1e5 s)
ATOL = 1e-20              # per unit of t (`LongReference._extend`)


def default_t0(A):
    """The start time: 50 / the largest |Re eig(A)| (10 without real parts). A short start
    loses digits: K(t0) then holds the Gramian's t^-3 grading, which later cancels (the
    cart-pole's cost at 12 s was off by 7e-13 from t0 = 1, 2e-16 from t0 = 10)."""
    rate = float(np.abs(np.linalg.eigvals(np.asarray(A, float)).real).max())
    return 50.0 / rate if rate > 1e-9 else 10.0


def _mp_K(model, kind, t, digits=60):
    """K(t) (float, (2n'+1) square) from the exact form at t in mpmath (Van Loan)."""
    import mpmath as mp
    A = np.asarray(model.A, float)
    n = A.shape[0]
    with mp.workdps(digits + int(2 * float(np.abs(np.linalg.eigvals(A).real).max()) * t)):
        phi, G, g = mp_blocks(model, t)
        W = mp.inverse(G)
        rows = list(range(n)) if kind == "fixed" else [int(i) for i in model.sampled]
        m = len(rows)
        # e = L z + Mf x2, z = [x0; y; 1], x2 the free final state (PFF)
        L = mp.zeros(n, n + m + 1)
        for i in range(n):
            for j in range(n):
                L[i, j] = -phi[i, j]
            L[i, n + m] = -g[i]
        for k, i in enumerate(rows):
            L[i, n + k] = 1
        Wz = W
        if kind != "fixed":
            free = [int(i) for i in model.free]
            Mf = mp.zeros(n, len(free))
            for k, i in enumerate(free):
                Mf[i, k] = 1
            S = np.zeros((len(free),) * 2) if (kind != "pffs" or model.S is None) \
                else np.asarray(model.S, float)
            H = Mf.T * W * Mf + mp.matrix(S.tolist()) / 2
            Wz = W - W * Mf * mp.inverse(H) * Mf.T * W
        K = L.T * Wz * L
        return np.array([[float(K[i, j]) for j in range(K.cols)] for i in range(K.rows)])


class LongReference:
    """J(t) = t + z^T K(t) z for one model and kind at any t >= t0 (module docstring)."""

    def __init__(self, model, kind, t0=None):
        A, B, R, c = (np.asarray(v, float) for v in (model.A, model.B, model.R, model.c))
        self.c = c.reshape(-1)
        self.M = B @ np.linalg.solve(R, B.T)
        self.n = n = A.shape[0]
        self.kind = str(kind)
        self.m = n if self.kind == "fixed" else len(model.sampled)
        self.t0 = float(t0) if t0 is not None else default_t0(A)
        # z = [x; y; 1] evolves by z' = Az z + Bz u (y and 1 constant), so K is one Riccati
        # solution: K' = K Az + Az^T K - K Mz K, Mz = Bz R^-1 Bz^T
        self.N = N = n + self.m + 1
        self.Az, self.Mz = np.zeros((N, N)), np.zeros((N, N))
        self.Az[:n, :n], self.Az[:n, -1] = A, self.c
        self.Mz[:n, :n] = self.M
        self._y = _mp_K(model, self.kind, self.t0).ravel()
        self._pieces, self._ends = [], [self.t0]

    def _rhs(self, _t, y):
        K = y.reshape(self.N, self.N)
        return (K @ self.Az + self.Az.T @ K - K @ self.Mz @ K).ravel()

    def _jac(self, _t, y):
        """d vec(K') / d vec(K) (row-major): dK Acl + Acl^T dK, Acl = Az - Mz K."""
        Acl = self.Az - self.Mz @ y.reshape(self.N, self.N)
        eye = np.eye(self.N)
        return np.kron(eye, Acl.T) + np.kron(Acl.T, eye)

    def _extend(self, t1):
        """Integrate on, a decade per piece, until the pieces reach t1: BDF in log time
        s = ln t (dK/ds = t K', smooth in s once the fast modes have settled) with the
        absolute tolerance ATOL t (J >= t: an error of ATOL t |z|^2 is 1e-11 of J for
        |z|^2 <= 1e9; a tighter one stalls on entries that have decayed below rounding, like
        12 / t^3), each piece keeping its dense output (the BDF interpolant, of the step's
        order)."""
        f = lambda s, v: np.exp(s) * self._rhs(0.0, v)
        jac = lambda s, v: np.exp(s) * self._jac(0.0, v)
        while self._ends[-1] < t1:
            a = self._ends[-1]
            b = 10 * a
            r = integrate.solve_ivp(f, (np.log(a), np.log(b)), self._y, method=METHOD,
                                    rtol=RTOL, atol=ATOL * a, jac=jac, dense_output=True)
            if not r.success:
                raise RuntimeError(f"Riccati reference failed at t = {np.exp(r.t[-1])}: "
                                   f"{r.message}")
            self._pieces.append(r.sol)
            self._ends.append(b)
            self._y = r.y[:, -1]

    def K(self, t):
        """K (flattened) at each t (array, every t >= t0)."""
        t = np.atleast_1d(np.asarray(t, float))
        if (t < self.t0).any():
            raise ValueError(f"t below t0 = {self.t0}")
        self._extend(float(t.max()) if t.size else self.t0)
        out = np.empty((len(t), self.N * self.N))
        piece = np.clip(np.searchsorted(self._ends, t, side="left") - 1, 0, None)
        for k in np.unique(piece):
            sel = piece == k
            out[sel] = self._pieces[k](np.log(t[sel])).T
        return out

    def costs(self, x0, target, t):
        """Costs (K, len(t)) of K pairs at every t >= t0."""
        x0, target = np.atleast_2d(x0), np.atleast_2d(target)
        t = np.atleast_1d(np.asarray(t, float))
        out = np.empty((len(x0), len(t)))
        z = np.hstack([x0, target, np.ones((len(x0), 1))])
        K = self.K(t).reshape(len(t), self.N, self.N)
        return t[None] + np.einsum("ki,tij,kj->kt", z, K, z, optimize=True)


class HybridReference(NumericModel):
    """tests/reference.py's NumericModel below t_long and the Riccati ODE (`LongReference`,
    one per kind, cached) from t_long = `default_t0` on, for models with unstable modes,
    whose float doubling drifts at large t; the log search grid runs on to t_hi."""

    def __init__(self, model):
        super().__init__(model.A, model.B, model.c, model.R, model.sampled, model.free, model.S)
        self.model = model
        self.t_long = default_t0(model.A)
        self._long = {}

    def long(self, kind):
        kind = str(kind)
        if kind not in self._long:
            self._long[kind] = LongReference(self.model, kind, t0=self.t_long)
        return self._long[kind]

    def costs(self, kind, x0, target, t):
        t = np.atleast_1d(np.asarray(t, float))
        lo = t < self.t_long
        out = np.empty((len(x0), len(t)))
        if lo.any():
            out[:, lo] = super().costs(kind, x0, target, t[lo])
        if not lo.all():
            out[:, ~lo] = self.long(kind).costs(x0, target, t[~lo])
        return out

    def costs_at(self, kind, x0, target, t):
        t = np.asarray(t, float)
        lo = t < self.t_long
        out = np.empty(len(t))
        if lo.any():
            out[lo] = super().costs_at(kind, x0[lo], target[lo], t[lo])
        hi = np.flatnonzero(~lo)
        if hi.size:
            z = np.hstack([x0[hi], target[hi], np.ones((hi.size, 1))])
            L = self.long(kind)
            K = L.K(t[hi]).reshape(hi.size, L.N, L.N)
            out[hi] = t[hi] + np.einsum("ki,kij,kj->k", z, K, z)
        return out

    def search_grid(self, t_hi, log=3000, per_period=32, cap=40000):
        """The float reference's grid, its log part cut at t_hi (J >= t: no t beyond a known
        cost can beat it) and continued at the same density to t_hi when that is above 1e5."""
        grid = super().search_grid(t_hi, log, per_period, cap)
        if t_hi > 1e5:
            step = np.log(1e5 / 1e-5) / (log - 1)
            grid = np.union1d(grid, np.exp(np.arange(np.log(1e5), np.log(t_hi) + step, step)))
        return grid[grid <= max(t_hi, self.t_long)]


def reference_for(model):
    """The sweep's reference: HybridReference with unstable modes, else NumericModel."""
    ev = np.linalg.eigvals(np.asarray(model.A, float))
    if (ev.real > 1e-9 * max(1.0, float(np.abs(ev).max()))).any():
        return HybridReference(model)
    return NumericModel.of(model)
