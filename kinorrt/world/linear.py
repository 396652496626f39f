"""Certified validity of edges of linear models that are not polynomials (A not nilpotent).

An optimal edge of ``x' = A x + B u + c`` has the control ``u = -1/2 R^-1 B^T mu`` with the
costate ``mu(s) = e^{A^T (tf - s)} lam``. Its velocity and the costate's rate, ``w = [x';
mu']``, obey the linear system ``w' = H w``, ``H = [[A, -BRB / 2], [0, -A^T]]`` (BRB =
B R^-1 B^T). With ``H = D Hb D^-1`` balanced (`scipy.linalg.matrix_balance`, D diagonal,
powers of 2: a cart-pole's |H|_2 = 34 becomes |Hb|_2 = 6.6) and z = D^-1 w,
``|z(s) - z(t_k)| <= (e^{h |s - t_k|} - 1) |z(t_k)|`` with h = |Hb|_2, so within a radius rho
of a sample t_k

    |x_i(s) - x_i(t_k)| <= |x_i'(t_k)| rho + D_ii |z(t_k)| g(rho),  g(rho) = (e^{h rho} - 1 - h rho) / h

(the position rows: their Euclidean norm, and the largest D_ii), and ``|u_j(s) - u_j(t_k)|
<= |row_j(R^-1 B^T)| / 2 (|mu'(t_k)| rho + max_mu D_ii |z(t_k)| g(rho))``.

`CertifiedSampling.valid` samples the edge on a coarse uniform grid (COARSE intervals), each
sample covering its neighbourhood of radius rho = half a step (more intervals where h rho
would exceed 1, `CertifiedSampling.intervals`), and tests every sample against
obstacles, domain, state and input bounds inflated by those margins
(`kinorrt.world.geometry.EdgeChecker.sample_verdict`). A sample that is itself invalid rejects
the edge; one whose inflated test fails is replaced by SPLIT samples of a quarter of its
radius (one compiled trajectory call per level for all of them), up to LEVELS splits or MAX_SAMPLES
samples, after which the edge is rejected. So an accepted edge is valid (every point of [0, tf]
lies in a certified neighbourhood), and a valid edge may be rejected only near tangency,
where the finest neighbourhood still overlaps an obstacle or a bound. Evaluation rounding is
the samples' own (the bounds use the sampled values).

The samples are evaluated here, not by the model's generated ``traj`` (a few us per time):
the costates backward from lam, ``mu_k = e^{A^T (tf - t_k)} lam`` (`costates`: powers of
e^{A^T dt} by doubling; backward is the decaying direction of the costate of a stable mode),
the states forward from x0 one step at a time, ``x_{k+1} = Phi x_k + Gam mu_k + gam`` with
``[Phi Gam gam]`` the state rows of ``e^{Hc dt}`` (`states`: a prefix scan; e^{A^T dt} is
the transpose of its state block), ``Hc = [[A, -BRB / 2, c], [0, -A^T, 0],
[0, 0, 0]]`` (so nothing is propagated over more than one step in a growing direction but
the state of an unstable mode, as in any forward evaluation), the controls
``u = -1/2 R^-1 B^T mu``. A model with unstable modes evaluates its coarse samples from both
ends instead (``evaluate``: `Model.trajectory_ends`, a few us per time) at anchors every
2 q + 1 samples (`anchors`), the others by at most q steps of e^{+-Hc dt} from the nearest
anchor, e^{h q dt} <= 1e3 (relative error about 1e3 eps); without the final state it
refuses an edge whose growth 2 mu tf exceeds `TRAJ_GROWTH` (rejected_unevaluable, as
`Model.trajectory`'s NaN). A split sample's children come from its own state and costate
over at most its radius, ``y(t_k + o) = e^{Hc o} y(t_k)``. `expm` is one stacked Taylor
scaling-and-squaring (about 20 us where `scipy.linalg.expm` takes 40-600 us on these small
matrices).

`kinorrt.kernels.CertKernel` (``csrc/cert.c``) is the compiled twin of `CertifiedSampling.valid`:
the same evaluation, margins, verdicts and splits in one C call, the same decisions and
counts (tests/kernels/test_cert.py).

`linear_speed_bound` is the single global bound of the older uniform sampling
(`EdgeChecker.sampled_valid`'s ``max_speed``), kept for callers that sample themselves.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import matrix_balance

from kinorrt.kernels.cert import CertArrays

COARSE = 16            # intervals of the first grid, at least
HRHO = 1.0             # ... and at most this h rho per sample
SPLIT = 4              # children of a sample whose neighbourhood is undecided
LEVELS = 6             # splits of a sample's radius before an edge is rejected (4^-6)
MAX_SAMPLES = 20000    # samples per edge over all levels before it is rejected
_OFFSETS = (2.0 * np.arange(SPLIT) + 1.0 - SPLIT) / SPLIT      # children's centres / rho
TAYLOR = 14            # degree of expm's Taylor polynomial at |M|_inf <= 1/2: error < 3e-17
TRAJ_GROWTH = 16.0     # largest 2 mu tf evaluated forward (kinorrt.steering.model's)
ANCHOR_LOG = float(np.log(1e3))   # growth of the steps from a two-sided anchor: e^{h q dt}


def expm(M: np.ndarray) -> np.ndarray:
    """e^M of a matrix or a stack (..., n, n): scaling to |M / 2^s|_inf <= 1/2, the Taylor
    polynomial of the lowest degree (at most TAYLOR) whose remainder is below 2^-56 (Horner),
    s squarings: the rounding of scipy's scaling and squaring, for the small matrices of one
    model in a few stacked numpy products."""
    M = np.asarray(M, dtype=float)
    norm = float(np.abs(M).sum(-1).max()) if M.size else 0.0
    if not np.isfinite(norm):
        return np.full(M.shape, np.nan)
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M * (1.0 / 2.0 ** s)
    # the lowest degree whose remainder x^(m+1) / (m+1)! e^x (x = |X|) is below 2^-56
    x, term, m = norm / 2.0 ** s, 1.0, 0
    while m < TAYLOR and term * x * 1.65 > 2.0 ** -56:
        m += 1
        term *= x / m
    m = max(m, 1)
    eye = np.eye(M.shape[-1])
    E = eye + X * (1.0 / m)
    for k in range(m - 1, 0, -1):
        E = X @ E
        E *= 1.0 / k
        E += eye
    for _ in range(s):
        E = E @ E
    return E


def _g(h: float, rho: float) -> float:
    """An upper bound of (e^{h rho} - 1 - h rho) / h (no cancellation for small h rho)."""
    x = h * rho
    if x < 0.1:
        return 0.5 * h * rho * rho * float(np.exp(x))   # sum_{k>=2} x^k / k! <= x^2/2 e^x
    return float((np.expm1(x) - x) / h)


class CertifiedSampling:
    """Per model constants of the certified check (module docstring): A, B, R, c as arrays,
    the model's largest unstable rate (`Model.unstable_rate`; from A when None)."""

    def __init__(self, A, B, R, c, unstable_rate: float | None = None):
        A, B = np.asarray(A, float), np.asarray(B, float)
        self.A, self.B, self.c = A, B, np.asarray(c, float)
        RB = np.linalg.solve(np.asarray(R, float), B.T)          # R^-1 B^T (m, n)
        n = A.shape[0]
        self.n, self.m = n, B.shape[1]
        self.AT = np.ascontiguousarray(A.T)
        self.URB = -0.5 * RB                                     # u = URB mu
        # the largest unstable rate (A's eigenvalues when not given): forward growth e^{rate t}
        self.rate = float(max(0.0, np.linalg.eigvals(A).real.max()) if unstable_rate is None
                          else unstable_rate)
        H = np.block([[A, -0.5 * (B @ RB)], [np.zeros((n, n)), -A.T]])
        self.Hc = np.zeros((2 * n + 1, 2 * n + 1))               # [x; mu; 1]' = Hc [x; mu; 1]
        self.Hc[:2 * n, :2 * n] = H
        self.Hc[:n, 2 * n] = self.c
        Hb, (d, _) = matrix_balance(H, permute=False, separate=True)   # Hb = D^-1 H D
        self.h = max(float(np.linalg.norm(Hb, 2)), 1e-300)
        self.d, self.dx, self.dmu = d, d[:n], float(d[n:].max())
        self.dinv = 1.0 / d
        self._dpos: dict = {}
        self.urow = 0.5 * np.linalg.norm(RB, axis=1)             # |row_j(R^-1 B^T)| / 2

    def intervals(self, tf: float) -> int:
        """Intervals of the first grid: COARSE, more where h rho would exceed HRHO (the
        margins' second-order term grows like e^{h rho})."""
        return max(COARSE, int(np.ceil(0.5 * self.h * tf / HRHO)))

    def costates(self, lam, tf: float, t: np.ndarray, P=None) -> np.ndarray:
        """mu at the uniform grid t (ending at tf): e^{A^T (tf - t_k)} lam, the powers of
        P = e^{A^T dt} (`expm` when not given) by doubling (log2 len(t) products)."""
        T = t.size
        out = np.asarray(lam, float).reshape(1, -1)
        if T == 1:
            return out
        if P is None:
            P = expm(self.AT * (t[1] - t[0]))
        while out.shape[0] < T:               # rows j: e^{A^T j dt} lam
            out = np.concatenate([out, out @ P.T])
            P = P @ P
        return out[:T][::-1]

    def margins(self, X, U, mus, rho: float, position, state: bool = True,
                inputs: bool = True):
        """(position (T,), state (T, n), input (T, m)) margins of samples of radius rho; the
        state and input margins are None unless asked for (``state``, ``inputs``)."""
        xdot = X @ self.A.T + U @ self.B.T + self.c
        mudot = mus @ self.A                              # -(mu') as rows: only norms used
        w = np.concatenate([xdot, mudot], axis=1) * self.dinv
        z = np.sqrt(np.einsum("ij,ij->i", w, w))
        gz = _g(self.h, rho) * z                          # int_0^rho |z(s) - z_k| ds bound
        xp = xdot[:, position]
        pos = np.sqrt(np.einsum("ij,ij->i", xp, xp)) * rho + self.dpos(position) * gz
        st = np.abs(xdot) * rho + self.dx[None, :] * gz[:, None] if state else None
        inp = None
        if inputs:
            dmu = np.sqrt(np.einsum("ij,ij->i", mudot, mudot)) * rho + self.dmu * gz
            inp = self.urow[None, :] * dmu[:, None]
        return pos, st, inp

    def dpos(self, position) -> float:
        """The largest scaling D_ii of the position rows."""
        key = tuple(np.asarray(position).tolist())
        v = self._dpos.get(key)
        if v is None:
            v = self._dpos[key] = float(self.dx[list(key)].max())
        return v

    def states(self, x0, mus: np.ndarray, E: np.ndarray) -> np.ndarray:
        """States (T, n) at the uniform grid from x0 driven by the costates mus (T, n) at its
        times, E = e^{Hc dt}: x_{k+1} = Phi x_k + Gam mu_k + gam (module docstring), as a
        prefix scan (x_k = sum_j Phi^{k-j} f_j, f_0 = x0, f_j = Gam mu_{j-1} + gam: log2 T
        rounds of Y_k += Phi^d Y_{k-d})."""
        n = self.n
        Phi, Gam, gam = E[:n, :n], E[:n, n:2 * n], E[:n, 2 * n]
        T = mus.shape[0]
        Y = np.empty((T, n))
        Y[0] = x0
        Y[1:] = mus[:-1] @ Gam.T + gam
        P, d = Phi, 1
        while d < T:
            Y[d:] = Y[d:] + Y[:-d] @ P.T
            d *= 2
            if d < T:
                P = P @ P
        return Y

    def coarse(self, x0, lam, tf: float, N: int, evaluate=None):
        """Times (N + 1,), states, controls and costates of the first grid, or None for the
        states when the edge cannot be evaluated forward (growth beyond TRAJ_GROWTH)."""
        t = np.linspace(0.0, tf, N + 1)
        if evaluate is not None:
            return (t, *self.anchored(t, evaluate))
        if 2.0 * self.rate * tf > TRAJ_GROWTH:
            return t, None, None, None
        n = self.n
        E = expm(self.Hc * (t[1] - t[0]))           # its state block is e^{A dt}
        mus = self.costates(lam, tf, t, E[:n, :n].T)
        X = self.states(np.asarray(x0, float), mus, E)
        return t, X, mus @ self.URB.T, mus

    def anchors(self, N: int, dt: float) -> np.ndarray:
        """Indices of the first grid (N + 1 samples of step dt) evaluated from both ends:
        every 2 q + 1-th and the last, q = floor(ln ANCHOR_GROWTH / (h dt)) steps of e^{Hc dt}
        (at most ANCHOR_GROWTH growth in the balanced norm) reaching the others."""
        q = int(np.floor(ANCHOR_LOG / (self.h * dt))) if self.h * dt > 0 else N
        a = np.arange(0, N + 1, 2 * max(q, 0) + 1)
        return a if a[-1] == N else np.append(a, N)

    def anchored(self, t: np.ndarray, evaluate):
        """States, controls and costates at the uniform grid t: ``evaluate`` (from both
        ends) at the `anchors`, the others from their nearest anchor (the lower one on a
        tie) by steps of e^{+-Hc dt}."""
        N, n = t.size - 1, self.n
        dt = t[1] - t[0]
        a = self.anchors(N, dt)
        Xa, Ua, Ma = evaluate(t[a])
        X, U, M = np.empty((N + 1, n)), np.empty((N + 1, self.m)), np.empty((N + 1, n))
        X[a], U[a], M[a] = Xa, Ua, Ma
        if a.size == N + 1:
            return X, U, M
        # sample k of the gap (lo, hi]: k - lo steps forward from lo up to the gap's middle,
        # else hi - k steps backward from hi; e^{+-Hc j dt} (j <= q) applied all at once
        gap = np.repeat(np.arange(a.size - 1), np.diff(a))         # the gaps of 1..N
        k = np.arange(1, N + 1)
        lo, hi = a[gap], a[gap + 1]
        inner = k < hi
        k, gap, lo, hi = k[inner], gap[inner], lo[inner], hi[inner]
        fwd = k <= lo + (hi - lo) // 2
        steps = np.where(fwd, k - lo, hi - k)
        src = np.where(fwd, gap, gap + 1)
        q = int(steps.max())
        Ya = np.concatenate([Xa, Ma, np.ones((a.size, 1))], axis=1)
        for E, sel in ((expm(self.Hc * dt), fwd), (expm(self.Hc * -dt), ~fwd)):
            if sel.any():
                P = np.stack([np.eye(2 * n + 1), E])
                while P.shape[0] <= q:
                    P = np.concatenate([P, P[-1] @ P[1:]])
                Y = np.einsum("kab,kb->ka", P[steps[sel]], Ya[src[sel]])
                X[k[sel]], M[k[sel]] = Y[:, :n], Y[:, n:2 * n]
        U[k] = M[k] @ self.URB.T
        return X, U, M

    def offsets(self, off: np.ndarray) -> np.ndarray:
        """e^{Hc o} at the children's offsets ``rho * _OFFSETS`` (-3/4, -1/4, 1/4, 3/4 rho):
        the inner two by `expm`, the outer two as their cubes."""
        E = expm(self.Hc[None] * off[1:3, None, None])
        return np.stack([(E[0] @ E[0]) @ E[0], E[0], E[1], (E[1] @ E[1]) @ E[1]])

    def children(self, X, mus, off: np.ndarray):
        """States and costates (K, SPLIT, n) at offsets off (SPLIT,) from samples X, mus
        (K, n): e^{Hc o} [x; mu; 1]."""
        n = self.n
        E = self.offsets(off)                                      # (SPLIT, 2n+1, 2n+1)
        Xc = np.einsum("jab,kb->kja", E[:, :n, :n], X) \
            + np.einsum("jab,kb->kja", E[:, :n, n:2 * n], mus) + E[None, :, :n, 2 * n]
        return Xc, np.einsum("jab,kb->kja", E[:, n:2 * n, n:2 * n], mus)

    def kernel_params(self, checker) -> CertArrays | None:
        """What `kinorrt.kernels.CertKernel` needs to decide edges as `valid` does for
        ``checker``: this model's constants and limits and the checker's
        ``sample_params()``; None when the checker does not export them (a subclass, whose
        checks the kernel would bypass)."""
        world = checker.sample_params() if hasattr(checker, "sample_params") else None
        if world is None:
            return None
        ints = dict(n=self.n, m=self.m, d=len(world["pos"]), coarse=COARSE, levels=LEVELS,
                    max_samples=MAX_SAMPLES, taylor=TAYLOR)
        floats = dict(hrho=HRHO, rate=self.rate, traj_growth=TRAJ_GROWTH,
                      anchor_log=ANCHOR_LOG, h=self.h,
                      dmu=self.dmu, dpos=self.dpos(world["pos"]), tol=world.pop("tol"))
        arrays = dict(A=self.A, B=self.B, c=self.c, AT=self.AT, Hc=self.Hc, URB=self.URB,
                      dinv=self.dinv, dx=self.dx, urow=self.urow, **world)
        return CertArrays(ints, floats, arrays)

    def valid(self, checker, x0, lam, tf: float, evaluate=None) -> bool:
        """Certified validity of the edge from x0 with costate lam at tf, of duration tf, for
        ``checker`` (an `EdgeChecker`); ``evaluate(t)``, when given, returns the states (T, n),
        controls (T, m) and costates (T, n) of the first grid t (T,) (models with unstable
        modes: from both ends). Counts one check."""
        checker.counts["checks"] += 1
        tf = float(tf)
        N = self.intervals(tf)
        rho = 0.5 * tf / N
        t, X, U, mus = self.coarse(x0, lam, tf, N, evaluate)
        if X is None:
            return checker.rejected("rejected_unevaluable")
        total = t.size
        pos = checker.position
        need = (checker.state_lower is not None, checker.input_lower is not None)
        for level in range(LEVELS + 1):
            if not (np.isfinite(X).all() and np.isfinite(U).all() and np.isfinite(mus).all()):
                return checker.rejected("rejected_unevaluable")
            undecided = checker.sample_verdict(X, U, *self.margins(X, U, mus, rho, pos, *need))
            if undecided is None:
                return False                       # a sample itself is invalid (counted)
            if not undecided.any():
                return True
            total += SPLIT * int(undecided.sum())
            if level == LEVELS or total > MAX_SAMPLES:
                return checker.rejected("rejected_unresolved")
            # SPLIT children of radius rho / SPLIT tile each undecided neighbourhood
            off = rho * _OFFSETS
            tc = t[undecided][:, None] + off[None, :]
            keep = (tc >= 0.0) & (tc <= tf)
            t = tc[keep]
            Xc, Mc = self.children(X[undecided], mus[undecided], off)
            X, mus = Xc[keep], Mc[keep]
            U = mus @ self.URB.T
            rho = rho / SPLIT
        return checker.rejected("rejected_unresolved")   # pragma: no cover (loop returns)


def linear_speed_bound(A, BRB, c, t, X, lam, tf, position=None, mus=None) -> float:
    """A proven bound on |x'(s)| over [t_0, t_-1] for an optimal edge of x' = A x + B u + c
    (u = -1/2 R^-1 B^T mu, mu(s) = e^{A^T (tf - s)} lam), from its samples X at times t.

    Within d/2 of a sample (d the largest step: `EdgeChecker.sampled_valid` measures from the
    nearer sample) |P x'(s)| <= |P x'(t_k)| + (e^{|H|_2 d / 2} - 1) |w(t_k)| for the rows P of
    ``position`` (all states when None; w and H as in the module docstring); the largest value
    over the samples bounds the centre's speed there, which is what
    `EdgeChecker.sampled_valid` needs to be exact. The costate at the samples is propagated
    backward from lam with e^{A^T d} per interval (uniform t) unless the costates at the
    samples are given (mus (T, n): a two-sided evaluation, `Model.trajectory_ends`)."""
    A, BRB, c = np.asarray(A, float), np.asarray(BRB, float), np.asarray(c, float)
    t, X = np.asarray(t, float), np.asarray(X, float)
    n = A.shape[0]
    na = max(1.0, float(np.linalg.norm(A, 2)))
    alpha = max(float(np.linalg.norm(BRB, 2)), 1e-300) / (2 * na)
    H = np.block([[A, -BRB / (2 * alpha)], [np.zeros((n, n)), -A.T]])
    dt = np.diff(t)
    if mus is not None:
        mus = np.asarray(mus, float)
    elif dt.size and np.ptp(dt) > 1e-9 * max(dt.max(), 1e-300):
        mus = np.array([expm(A.T * (tf - s)) @ lam for s in t])
    else:
        mus = np.empty((t.size, n))
        mus[-1] = expm(A.T * (tf - t[-1])) @ lam
        if t.size > 1:
            step = expm(A.T * dt[0])
            for k in range(t.size - 2, -1, -1):
                mus[k] = step @ mus[k + 1]
    xdot = X @ A.T - 0.5 * mus @ BRB.T + c
    mudot = -mus @ A
    w = np.sqrt((xdot ** 2).sum(1) + alpha ** 2 * (mudot ** 2).sum(1))
    d = float(dt.max()) if dt.size else 0.0
    rows = xdot if position is None else xdot[:, np.asarray(position)]
    grow = float(np.expm1(np.linalg.norm(H, 2) * d / 2))
    return float(np.max(np.sqrt((rows ** 2).sum(1)) + grow * w))
