"""Independent numeric steering for tests: scipy expm / quadrature Gramians and brute-force
minimisation over tf. Shares no code with codegen/ or the generated functions."""
from __future__ import annotations

import numpy as np
from scipy import integrate, linalg, optimize


class NumericModel:
    def __init__(self, A, B, c, R, sampled, free, S=None):
        self.A, self.B, self.c = (np.asarray(v, float) for v in (A, B, c))
        self.R = np.asarray(R, float)
        self.n = self.A.shape[0]
        self.BRB = self.B @ np.linalg.solve(self.R, self.B.T)
        self.sampled, self.free = np.asarray(sampled), np.asarray(free)
        self.S = None if S is None else np.asarray(S, float)

    @classmethod
    def of(cls, model):
        return cls(model.A, model.B, model.c, model.R, model.sampled, model.free, model.S)

    def blocks(self, t):
        """Phi, drift and Gramian at times t (array): one Van Loan expm at t / 2^k <= 1/4,
        then k doublings G(2h) = G(h) + Phi(h) G(h) Phi(h)^T (stable also with damping)."""
        n = self.n
        t = np.atleast_1d(np.asarray(t, float))
        k = np.maximum(0, np.ceil(np.log2(np.maximum(t, 1e-300) / 0.25))).astype(int)
        h = t / 2.0 ** k
        M = np.zeros((2 * n + 1, 2 * n + 1))
        M[:n, :n], M[:n, n:2 * n], M[n:2 * n, n:2 * n] = self.A, self.BRB, -self.A.T
        M[:n, 2 * n] = self.c
        E = linalg.expm(h[:, None, None] * M[None])
        phi = E[:, :n, :n]
        gram = E[:, :n, n:2 * n] @ np.swapaxes(phi, 1, 2)
        drift = E[:, :n, 2 * n]
        for j in range(int(k.max()) if len(k) else 0):
            sel = k > j
            P, G, d = phi[sel], gram[sel], drift[sel]
            gram[sel] = G + P @ G @ np.swapaxes(P, 1, 2)
            drift[sel] = np.einsum("tij,tj->ti", P, d) + d
            phi[sel] = P @ P
        return phi, drift, gram

    def gram_quad(self, t):
        f = lambda s: (linalg.expm(self.A * (t - s)) @ self.BRB @ linalg.expm(self.A.T * (t - s)))
        return integrate.quad_vec(f, 0.0, t, epsabs=1e-13, epsrel=1e-12)[0]

    def costs(self, kind, x0, target, t):
        """Costs (K, len(t)) of K pairs at every t; PFF minimises exactly over x2."""
        phi, drift, gram, W, ok = self._grid(t)
        out = np.full((x0.shape[0], len(t)), np.inf)
        tt = t[ok]
        xbar = np.einsum("tij,kj->kti", phi, x0) + drift[None]
        if kind == "fixed":
            delta = target[:, None, :] - xbar
            out[:, ok] = tt[None] + np.einsum("kti,tij,ktj->kt", delta, W, delta, optimize=True)
            return out
        cols = np.flatnonzero(ok)
        for j in range(len(tt)):
            out[:, cols[j]] = self._pff_costs_vec(kind, xbar[:, j], target, tt[j], W[j])
        return out

    def _grid(self, t):
        """Blocks and inverse Gramians at times t, cached for the last grid used."""
        key = (t.shape, float(t[0]), float(t[-1]), float(t.sum()))
        if getattr(self, "_key", None) != key:
            phi, drift, gram = self.blocks(t)
            ok = np.linalg.cond(gram) < 1e15          # numerically singular at tiny t: skip
            self._cache = (phi[ok], drift[ok], gram[ok], np.linalg.inv(gram[ok]), ok)
            self._key = key
        return self._cache

    def _pff_costs_vec(self, kind, xbar, target, t, W):
        """min over x2 of t + e^T W e + 1/2 x2^T S x2, e = [xc; x2] - xbar, W = G^-1."""
        i1, i2 = self.sampled, self.free
        S = self.S if (kind == "pffs" and self.S is not None) else np.zeros((len(i2), len(i2)))
        W22, W21 = W[np.ix_(i2, i2)], W[np.ix_(i2, i1)]
        e1 = target - xbar[:, i1]
        # stationarity: 2 W22 (x2 - xbar2) + 2 W21 e1 + S x2 = 0
        H = 2 * W22 + S
        rhs = 2 * (W22 @ xbar[:, i2].T).T - 2 * (W21 @ e1.T).T
        x2 = np.linalg.solve(H, rhs.T).T
        e = np.empty_like(xbar)
        e[:, i1], e[:, i2] = e1, x2 - xbar[:, i2]
        return t + np.einsum("ki,ij,kj->k", e, W, e) + 0.5 * np.einsum("ki,ij,kj->k", x2, S, x2)

    def pff_free_state(self, kind, x0, target, t):
        """x2(tf) by a numeric minimisation over x2 (scipy.optimize), for cross-checks."""
        phi, drift, gram = (b[0] for b in self.blocks([t]))
        xbar = phi @ x0 + drift
        W = np.linalg.inv(gram)
        S = self.S if (kind == "pffs" and self.S is not None) else np.zeros((len(self.free),) * 2)

        i1, i2 = self.sampled, self.free

        def full(x2):
            x = np.empty(self.n)
            x[i1], x[i2] = target, x2
            return x - xbar

        def J(x2):
            e = full(x2)
            return e @ W @ e + 0.5 * x2 @ S @ x2

        def grad(x2):
            return 2 * (W @ full(x2))[i2] + S @ x2
        hess = 2 * W[np.ix_(i2, i2)] + S
        res = optimize.minimize(J, xbar[i2], jac=grad, hess=lambda x2: hess,
                                method="trust-exact", options={"gtol": 1e-10})
        return res.x, t + res.fun

    def brute_force(self, kind, x0, target, grid=None, refine=3):
        """Global min over tf per pair: dense log grid, then Brent around the best minima."""
        grid = np.geomspace(1e-5, 1e5, 3000) if grid is None else grid
        C = self.costs(kind, x0, target, grid)
        best_t, best_c = np.empty(len(x0)), np.empty(len(x0))
        for k in range(len(x0)):
            c = C[k]
            loc = np.flatnonzero((c[1:-1] <= c[:-2]) & (c[1:-1] <= c[2:])) + 1
            loc = loc[np.argsort(c[loc])][:refine] if len(loc) else [int(np.argmin(c))]
            best_t[k], best_c[k] = grid[np.argmin(c)], c.min()
            for j in loc:
                lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
                f = lambda t: self.costs(kind, x0[k:k + 1], target[k:k + 1], np.array([t]))[0, 0]
                r = optimize.minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                             options={"xatol": 1e-12 * hi})
                if r.fun < best_c[k]:
                    best_t[k], best_c[k] = r.x, r.fun
        return best_t, best_c
