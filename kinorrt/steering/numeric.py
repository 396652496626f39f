"""The plain numpy/scipy steering route, for comparison in `kinorrt bench steer`.

What a user would write without the generator: the Gramian from a Van Loan matrix
exponential at each trial time (on a short step plus doubling when A is not nilpotent), the
cost t + delta^T G^-1 delta (PFF: minimised in closed form over the free state), a
log-spaced scan over tf and a bounded Brent refinement of the best scan point. It is slower by orders of magnitude and, being a scan, can miss narrow minima."""
from __future__ import annotations

import numpy as np
from scipy import linalg, optimize

from kinorrt.steering.protocol import SteerKind


class NumericSteer:
    def __init__(self, model):
        self.model = model
        n = model.n
        BRB = model.B @ np.linalg.solve(model.R, model.B.T)
        self.M = np.zeros((2 * n + 1, 2 * n + 1))
        self.M[:n, :n], self.M[:n, n:2 * n], self.M[n:2 * n, n:2 * n] = model.A, BRB, -model.A.T
        self.M[:n, 2 * n] = model.c

    def blocks(self, t: float):
        """e^{At}, the Gramian and the drift at t. Nilpotent A: one Van Loan exponential
        (polynomial blocks). Otherwise Van Loan on a short step h = t / 2^k (|A| h <= 1/4),
        then k doublings G(2h) = G(h) + Phi(h) G(h) Phi(h)^T: with damping, the single
        exponential's e^{-A^T t} block grows and G = E12 Phi^T cancels (costs of 39 where
        the true cost is 1640, at t = 38 with poles -1, -2)."""
        n = self.model.n
        k = 0
        if not self.model.nilpotent:
            scale = max(1.0, float(np.abs(self.model.A).max()))
            k = max(0, int(np.ceil(np.log2(max(t, 1e-300) * scale / 0.25))))
        E = linalg.expm(self.M * (t / 2.0 ** k))
        phi, drift = E[:n, :n], E[:n, 2 * n]
        with np.errstate(over="ignore", invalid="ignore"):   # e^{-A^T t} overflows at large t
            G = E[:n, n:2 * n] @ phi.T
            for _ in range(k):
                G = G + phi @ G @ phi.T
                drift = phi @ drift + drift
                phi = phi @ phi
        return phi, G, drift

    def cost(self, kind: str, x0, target, t: float) -> float:
        n, mdl = self.model.n, self.model
        phi, G, drift = self.blocks(t)
        xbar = phi @ x0 + drift
        if kind == SteerKind.FIXED:
            d = target - xbar
            return t + d @ np.linalg.solve(G, d)
        W = np.linalg.inv(G)
        i1, i2 = mdl.sampled, mdl.free
        S = mdl.S if (kind == SteerKind.PFFS and mdl.S is not None) else np.zeros((len(i2),) * 2)
        e1 = target - xbar[i1]
        x2 = np.linalg.solve(2 * W[np.ix_(i2, i2)] + S,
                             2 * W[np.ix_(i2, i2)] @ xbar[i2] - 2 * W[np.ix_(i2, i1)] @ e1)
        e = np.empty(n)
        e[i1], e[i2] = e1, x2 - xbar[i2]
        return t + e @ W @ e + 0.5 * x2 @ S @ x2

    def _safe(self, kind, x0, target, t):
        """The cost at t, or inf where it cannot be right: a numerically singular Gramian
        (tiny t) or a cost below t (J(t) >= t; with damping, e^{-A^T t} in the Van Loan
        block grows until the Gramian's cancellation gives costs of -1e13 at t = 1000)."""
        try:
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
