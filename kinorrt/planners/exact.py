"""Exact sign test of steering costs against a slack, for chains of integrators.

For a chain of integrators the weighted Gramian scales in time, ``G(t) = T G(1) T`` with
``T = diag(t^a_i)`` (`CostBound._homogeneous` detects it), so the edge cost
``c(t) = t + delta(t)^T G(t)^-1 delta(t)`` (fixed final state; PFF without a terminal penalty
uses the sampled rows and the ``G11`` block) is, times ``t^(2b)`` with ``b = max a_i``,

    t^(2b) c(t) = t^(2b+1) + Z(t)^T G(1)^-1 Z(t),    Z_i(t) = t^(b - a_i) delta_i(t),

a polynomial ``h(t)`` once every ``b - a_i`` is an integer; it depends only on the edge's end
points. An edge can have cost below a slack ``s`` only at some ``t < s`` (``c(t) >= t``), so
"min_t c(t) < s" is exactly "``P(u) = (h(s u) - s (s u)^(2b)) / s^(2b)`` is negative somewhere
on (0, 1)". `can_matter` keeps an edge unless the Bernstein coefficients of P on [0, 1], or
else on 2^PIECES equal pieces of [0, 1], are all >= 0 (a certificate that P >= 0), tested at
the slack widened by SAFETY, so rounding never prunes an edge that steering finds below the
slack. The pieces make the test tight: only edges whose
cost lies within a hair of the slack, or whose P grazes zero, are kept needlessly.

With a terminal penalty (PFF "pffs") the penalty-free Schur form is a lower bound of the cost,
so the same test is exact in the penalty-free part and safe (never prunes a winner).
`estimate` gives a cheap upper estimate of each edge's optimal cost (c on a time grid), used
to order ChooseParent candidates. Batched over the candidates of one node: in C
(`kinorrt.kernels.ExactKernel`, on the arrays `ExactCost.kernel_params` exports) when the kernels
are available, else in numpy.
"""
from __future__ import annotations

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.kernels import ExactArrays, ExactKernel
from kinorrt.planners.bound import CostBound
from kinorrt.world.bernstein import bernstein, mmc, subdivided

SAFETY = 1e-6          # relative widening of the slack (plus 1e-12 absolute)
PIECES = 4             # Bernstein coefficients on 2^4 equal pieces of [0, 1]
TWO_STAGE = 64         # above this many edges, the one-piece test goes first
GRID = np.geomspace(0.02, 50.0, 40)   # arrival times of `estimate`: every 4th first
COARSE = np.array(list(range(0, len(GRID), 4)) + [len(GRID) - 1])
REACH = 3                             # ... then those within 3 of the best of them


class ExactCost:
    """Polynomial form of the steering cost of one model (kind) on its bounded rows."""

    def __init__(self, cb: CostBound):
        chain = cb.chain
        if chain is None:
            raise UsageError("ExactCost", "expected a chain of integrators")
        a = chain.a
        b = float(a.max())
        shift = b - a
        if np.any(np.abs(2 * a - np.round(2 * a)) > 1e-12) or \
                np.any(np.abs(shift - np.round(shift)) > 1e-12):
            raise UsageError("ExactCost", "expected exponents that are half-integers of one "
                                          "parity")
        shift = np.round(shift).astype(int)
        self.b2 = int(round(2 * b))                    # the power 2b
        ax, cc = chain.ax, chain.cc                    # (D, r, n), (D, r)
        D, r, n = ax.shape
        nz = np.array([[np.any(ax[k, i]) or cc[k, i] != 0 or k == 0 for i in range(r)]
                       for k in range(D)])
        E = 1 + max(k + shift[i] for k in range(D) for i in range(r) if nz[k, i])
        # Z (E levels x r rows) = x0 @ M + const, plus target on the k = 0 slots
        M = np.zeros((n, E, r))
        const = np.zeros((E, r))
        for k in range(D):
            for i in range(r):
                if nz[k, i]:
                    M[:, k + shift[i], i] = -ax[k, i]
                    const[k + shift[i], i] = -cc[k, i]
        L = np.linalg.cholesky(chain.g1inv)            # G(1)^-1 = L L^T
        Lbig = np.kron(np.eye(E), L)
        self._M = M.reshape(n, E * r) @ Lbig           # W = Z L per level, fused
        self._const = const.reshape(-1) @ Lbig
        tsel = np.zeros((r, E, r))
        for i in range(r):
            tsel[i, shift[i], i] = 1.0
        self._T = tsel.reshape(r, E * r) @ Lbig        # target rows -> W
        self._MT, self._TT = self._M.T.copy(), self._T.T.copy()
        self.E, self.r = E, r
        N = max(2 * (E - 1), self.b2 + 1)
        self.N = N
        # q_m = sum_{e + f = m} W_e . W_f: elementwise products, then one product
        sc = np.zeros((E, E, r, N + 1))
        for e in range(E):
            for f in range(E):
                sc[e, f, :, e + f] = 1.0
        self._scq = sc.reshape(E * E * r, N + 1).T.copy()       # (N + 1, E E r)
        self._bern = subdivided(bernstein(N), PIECES).T.copy()  # (pieces (N + 1), N + 1)
        self._bern1 = bernstein(N).T.copy()
        self._vgrid = (GRID[None, :] ** (np.arange(N + 1) - self.b2)[:, None]).T.copy()
        self._pow = (np.arange(N + 1) - self.b2)[:, None].astype(float)
        self.kernel = ExactKernel.for_params(self.kernel_params())

    def kernel_params(self) -> ExactArrays:
        """What `kinorrt.kernels.ExactKernel` needs to compute `h`, `estimate` and
        `can_matter_h` as they are computed here."""
        return ExactArrays(r=self.r, E=self.E, N=self.N, b2=self.b2, M=self._M, T=self._T,
                           cst=self._const, bern1=self._bern1, bern=self._bern,
                           vgrid=self._vgrid, coarse=COARSE, reach=REACH)

    @classmethod
    def for_model(cls, model, rows):
        cb = CostBound.for_model(model, rows)
        if cb is None or cb.chain is None:
            return None
        try:
            return cls(cb)
        except (ValueError, np.linalg.LinAlgError):
            return None

    def h(self, x0, target) -> np.ndarray:
        """Coefficients (N + 1, K) of h(t) = t^(2b) c(t) = t^(2b+1) + Z^T G(1)^-1 Z (ascending
        powers of t; one column per edge). x0 is (K, n) or one state (n,); target (K, r) or
        one row (r,)."""
        if self.kernel is not None:
            return self.kernel.h(x0, target)
        if x0.ndim == 1:                 # one start for all (Rewire)
            W = mmc(self._TT, target.T)
            W += (x0 @ self._M + self._const)[:, None]
        else:
            W = mmc(self._MT, x0.T)
            if target.ndim == 1:         # one target for all (ChooseParent)
                W += (target @ self._T + self._const)[:, None]
            else:
                W += mmc(self._TT, target.T)
                W += self._const[:, None]
        E, r, K = self.E, self.r, W.shape[1]
        prod = W.reshape(E, 1, r, K) * W.reshape(1, E, r, K)
        h = mmc(self._scq, prod.reshape(E * E * r, K))
        h[self.b2 + 1] += 1.0
        return h

    def can_matter(self, x0, target, s) -> np.ndarray:
        """Boolean mask: edges whose optimal cost may be below the slack s > 0 (K,)."""
        return self.can_matter_h(self.h(np.asarray(x0, dtype=float),
                                        np.asarray(target, dtype=float)), s)

    def can_matter_h(self, h, s, rows=None) -> np.ndarray:
        """`can_matter` from the coefficients `h` (N + 1, K) (or its columns ``rows``). Many
        edges are settled by the Bernstein coefficients on all of [0, 1]; the others are
        subdivided."""
        if self.kernel is not None:
            return self.kernel.keep(h, rows, s, SAFETY)
        if rows is not None:
            h = h[:, rows]
        s = s * (1.0 + SAFETY) + 1e-12
        P = s ** self._pow                             # h(s u) / s^(2b) - s u^(2b)
        P *= h
        P[self.b2] -= s
        if P.shape[1] <= TWO_STAGE:
            return ~(mmc(self._bern, P).min(axis=0) >= 0.0)
        keep = ~((self._bern1 @ P).min(axis=0) >= 0.0)
        idx = keep.nonzero()[0]
        if len(idx):
            keep[idx] = ~(mmc(self._bern, P[:, idx]).min(axis=0) >= 0.0)
        return keep

    def estimate(self, h) -> np.ndarray:
        """Upper estimates (K,) of the optimal costs: the least cost at the COARSE times of
        the GRID and at the GRID times within REACH of the best of them."""
        if self.kernel is not None:
            return self.kernel.estimate(h)
        V = mmc(self._vgrid[COARSE], h)                     # (coarse, K)
        near = COARSE[V.argmin(axis=0)][:, None] + np.arange(-REACH, REACH + 1)
        near = np.clip(near, 0, len(GRID) - 1)               # (K, 2 REACH + 1)
        fine = np.einsum("kjm,mk->kj", self._vgrid[near], h)
        return np.minimum(V.min(axis=0), fine.min(axis=1))
