"""The plain numpy/scipy steering route, for comparison in `kinorrt bench steer`.

What a user would write without the generator: the Gramian from a Van Loan matrix
exponential at each trial time (on a short step plus doubling when A is not nilpotent), the
cost t + delta^T G^-1 delta (PFF: minimised in closed form over the free state), a
log-spaced scan over tf and a bounded Brent refinement of the best scan point. It is slower
by orders of magnitude and, being a scan, can miss narrow minima. With unstable modes the
cost is evaluated in a modal split (stable part forward, unstable part in reversed time), as
any sound evaluation must be: G grows like e^{2 mu t} in the unstable directions only, its
condition number passes 1e16 within a few seconds on the cart-pole and the plain formula then
returns costs several times too low."""
from __future__ import annotations

import numpy as np
from scipy import linalg, optimize

from kinorrt.steering.protocol import SteerKind


def _modal_split(A: np.ndarray):
    """(V, ns) with V^-1 A V = diag(As, Au), Au the modes with Re > 0 (a sorted real Schur
    form, decoupled by its Sylvester equation), or None without unstable modes."""
    n = A.shape[0]
    tol = 1e-9 * max(1.0, float(np.abs(A).max()))
    T, Q, ns = linalg.schur(A, output="real", sort=lambda re, im: re <= tol)
    if ns == n:
        return None
    X = linalg.solve_sylvester(T[:ns, :ns], -T[ns:, ns:], -T[:ns, ns:])
    M = np.eye(n)
    M[:ns, ns:] = X
    return Q @ M, int(ns)


class NumericSteer:
    def __init__(self, model):
        self.model = model
        n = model.n
        BRB = model.B @ np.linalg.solve(model.R, model.B.T)
        self.M = np.zeros((2 * n + 1, 2 * n + 1))
        self.M[:n, :n], self.M[:n, n:2 * n], self.M[n:2 * n, n:2 * n] = model.A, BRB, -model.A.T
        self.M[:n, 2 * n] = model.c
        A = np.asarray(model.A, float)
        self.split = None if model.nilpotent else _modal_split(A)
        if self.split is not None:
            V, ns = self.split
            Vi = np.linalg.inv(V)
            Az = Vi @ A @ V
            Az[:ns, ns:] = 0
            Az[ns:, :ns] = 0
            self.Mz = np.zeros_like(self.M)
            self.Mz[:n, :n], self.Mz[:n, n:2 * n], self.Mz[n:2 * n, n:2 * n] = \
                Az, Vi @ BRB @ Vi.T, -Az.T
            self.Mz[:n, 2 * n] = Vi @ np.asarray(model.c, float)
            self.Vi, self.Au = Vi, Az[ns:, ns:]
            self.mu = float(np.linalg.eigvals(A).real.max())

    def _steps(self, t: float, A) -> int:
        scale = max(1.0, float(np.abs(A).max()))
        return max(0, int(np.ceil(np.log2(max(t, 1e-300) * scale / 0.25))))

    def blocks(self, t: float):
        """e^{At}, the Gramian and the drift at t. Nilpotent A: one Van Loan exponential
        (polynomial blocks). Otherwise Van Loan on a short step h = t / 2^k (|A| h <= 1/4),
        then k doublings G(2h) = G(h) + Phi(h) G(h) Phi(h)^T: with damping, the single
        exponential's e^{-A^T t} block grows and G = E12 Phi^T cancels (costs of 39 where
        the true cost is 1640, at t = 38 with poles -1, -2)."""
        n = self.model.n
        k = 0 if self.model.nilpotent else self._steps(t, self.model.A)
        E = linalg.expm(self.M * (t / 2.0 ** k))
        phi, drift = E[:n, :n], E[:n, 2 * n]
        with np.errstate(over="ignore", invalid="ignore"):   # e^{-A^T t} overflows at large t
            G = E[:n, n:2 * n] @ phi.T
            for _ in range(k):
                G = G + phi @ G @ phi.T
                drift = phi @ drift + drift
                phi = phi @ phi
        return phi, G, drift

    def scaled_blocks(self, t: float):
        """(F, D, g, G) with the cost t + e^T G^-1 e, e = D x1 - F x0 - g: in z = V^-1 x,
        D = diag(I, e^{-Au t}) scales the constraint so that nothing grows (F = D e^{Azt},
        G = D Gz D^T, g = D gz), by the same short step and doublings G(2h) = F G F^T +
        D G D^T, g(2h) = F g + D g; for mu t <= 1 (nothing has grown) the plain blocks."""
        n = self.model.n
        if self.split is None or t * self.mu <= 1.0:
            phi, G, drift = self.blocks(t)
            return phi, np.eye(n), drift, G
        V, ns = self.split
        k = self._steps(t, self.Mz[:n, :n])
        h = t / 2.0 ** k
        E = linalg.expm(self.Mz * h)
        ez = E[:n, :n]
        F, D = np.eye(n), np.eye(n)
        F[:ns, :ns] = ez[:ns, :ns]
        D[ns:, ns:] = linalg.expm(-h * self.Au)
        G = D @ (E[:n, n:2 * n] @ ez.T) @ D.T
        g = D @ E[:n, 2 * n]
        for _ in range(k):
            G = F @ G @ F.T + D @ G @ D.T
            g = F @ g + D @ g
            F, D = F @ F, D @ D
        return V @ F @ self.Vi, V @ D @ self.Vi, V @ g, V @ G @ V.T

    def cost(self, kind: str, x0, target, t: float) -> float:
        n, mdl = self.model.n, self.model
        i1, i2 = mdl.sampled, mdl.free
        S = mdl.S if (kind == SteerKind.PFFS and mdl.S is not None) else np.zeros((len(i2),) * 2)
        if self.split is not None:
            return self._cost_scaled(kind, x0, target, t, S)
        phi, G, drift = self.blocks(t)
        xbar = phi @ x0 + drift
        if kind == SteerKind.FIXED:
            d = target - xbar
            return t + d @ np.linalg.solve(G, d)
        W = np.linalg.inv(G)
        e1 = target - xbar[i1]
        x2 = np.linalg.solve(2 * W[np.ix_(i2, i2)] + S,
                             2 * W[np.ix_(i2, i2)] @ xbar[i2] - 2 * W[np.ix_(i2, i1)] @ e1)
        e = np.empty(n)
        e[i1], e[i2] = e1, x2 - xbar[i2]
        return t + e @ W @ e + 0.5 * x2 @ S @ x2

    def _cost_scaled(self, kind, x0, target, t, S) -> float:
        """The cost from the scaled blocks; PFF minimises exactly over the free state x2
        (e = D [x1; x2] - F x0 - g is affine in x2)."""
        F, D, g, G = self.scaled_blocks(t)
        free = F @ x0 + g
        if kind == SteerKind.FIXED:
            e = D @ target - free
            return t + e @ np.linalg.solve(G, e)
        W = np.linalg.inv(G)
        i1, i2 = self.model.sampled, self.model.free
        a = D[:, i1] @ target - free
        M = D[:, i2]
        x2 = np.linalg.solve(2 * M.T @ W @ M + S, -2 * M.T @ W @ a)
        e = a + M @ x2
        return t + e @ W @ e + 0.5 * x2 @ S @ x2

    def _safe(self, kind, x0, target, t):
        """The cost at t, or inf where it cannot be right: a numerically singular Gramian
        (tiny t) or a cost below t (J(t) >= t; with damping, e^{-A^T t} in the Van Loan
        block grows until the Gramian's cancellation gives costs of -1e13 at t = 1000)."""
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                c = self.cost(kind, x0, target, t)
        except np.linalg.LinAlgError:      # Gramian numerically singular at tiny t
            return np.inf
        return c if c >= t else np.inf

    def steer(self, kind: str, x0, target, scan: int = 40) -> tuple[float, float]:
        """(tf, cost) by a log scan over [1e-2, 1e3] and Brent around the best point."""
        ts = np.geomspace(1e-2, 1e3, scan)
        cs = [self._safe(kind, x0, target, t) for t in ts]
        j = int(np.argmin(cs))
        lo, hi = ts[max(j - 1, 0)], ts[min(j + 1, scan - 1)]
        r = optimize.minimize_scalar(lambda t: self._safe(kind, x0, target, t), bounds=(lo, hi),
                                     method="bounded", options={"xatol": 1e-10})
        return (r.x, r.fun) if r.fun < cs[j] else (ts[j], cs[j])
