"""Certified lower bounds on steering costs, to skip candidates that cannot win (exact).

ChooseParent only needs candidates whose cost-to-come + edge cost can beat an upper bound
U; Rewire only needs near nodes j with cost(new) + edge cost < cost(j). Either way an edge
matters only if its cost is below a slack ``s`` (``U - cost(i)``, ``cost(j) - cost(new)``).
Since the cost is ``c(t) = t + E(t)`` with the control energy E >= 0, that needs an arrival
time ``t < s``; and the weighted Gramian ``G(t)`` grows with t (its integrand is positive
semi-definite), so for ``t <= s``::

    E(t) = delta(t)^T G(t)^-1 delta(t) >= delta(t)^T G(s)^-1 delta(t),

with ``delta(t) = x1 - xbar(t)`` (fixed final state) or its sampled rows with the
``G11`` block (PFF: minimising over the free final state leaves the Schur form
``delta1^T G11^-1 delta1``; a terminal penalty only adds a non-negative term). For a
nilpotent A, ``delta(t)`` is a polynomial in t, so ``f(t) = t + delta(t)^T G(s)^-1 delta(t)``
is a polynomial on [0, s], and the least of its Bernstein coefficients bounds its minimum
from below. An edge with bound >= s cannot matter and is not steered. Batched numpy over
all candidates of a node; the planner result is unchanged (tested against no pruning).
"""
from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.steering.protocol import ClosedFormSteering
from kinorrt.world.bernstein import bernstein, mm, subdivided

SAFETY = 1e-6          # relative margin: prune only when the bound clears the slack by it
SUBDIVIDE = 3          # Bernstein bound over 2^3 equal pieces of the time window


class IntegratorChain(NamedTuple):
    """A chain of integrators' cost in homogeneous form (`CostBound.chain`): on the bounded
    rows, ``G(s) = T G(1) T`` with ``T = diag(s^a)``, and ``delta(t) = x1 - sum_k t^k
    (ax[k] x0 + cc[k])``."""
    a: np.ndarray          # (r,) half-integer exponents
    ax: np.ndarray         # (D, r, n)
    cc: np.ndarray         # (D, r)
    g1inv: np.ndarray      # (r, r) G(1)^-1


class CostBound:
    """Lower bounds of ``min_{0 < t <= s} c(t)`` for batches of edges of one model.

    Available for nilpotent models exposing A, B, R (and c); ``CostBound.for_model``
    returns None otherwise."""

    def __init__(self, A, B, R, c, rows):
        A, B, R = (np.asarray(a, dtype=float) for a in (A, B, R))
        n = A.shape[0]
        c = np.zeros(n) if c is None else np.asarray(c, dtype=float)
        powers = [np.eye(n)]
        while np.any(powers[-1]) and len(powers) <= n:
            powers.append(powers[-1] @ A)
        if np.any(powers[-1]):
            raise UsageError("CostBound", "expected a nilpotent A")
        P = len(powers) - 1                          # Phi(t) = sum_{k<P} A^k t^k / k!
        self.rows = np.asarray(rows, dtype=np.int64)
        r = self.rows
        Q = B @ np.linalg.solve(R, B.T)
        # G(s) = sum_{k,l} A^k Q A^T^l s^(k+l+1) / (k! l! (k+l+1))
        gm = np.zeros((2 * P, len(r), len(r)))
        for k in range(P):
            for l in range(P):
                term = powers[k] @ Q @ powers[l].T / (math.factorial(k) * math.factorial(l)
                                                      * (k + l + 1))
                gm[k + l + 1] += term[np.ix_(r, r)]
        self._gm = gm                                  # (2P, r, r), power m of s
        # delta(t) = x1 - sum_k t^k A^k x0 / k! - sum_{j>=1} t^j A^(j-1) c / j!
        deg = P                                        # powers 0..P of t in delta
        self._ax = np.stack([powers[k][r] / math.factorial(k) if k < P
                             else np.zeros((len(r), n)) for k in range(deg + 1)])
        self._cc = np.stack([np.zeros(len(r))] + [(powers[j - 1] @ c)[r] / math.factorial(j)
                                                  for j in range(1, deg + 1)])
        if not np.any(self._cc):
            # c = 0: the top power is empty (A^P = 0); drop it
            deg = P - 1 if P > 0 else 0
            self._ax, self._cc = self._ax[:deg + 1], self._cc[:deg + 1]
        self.deg = deg
        D = deg + 1
        scatter = np.zeros((D * D, 2 * deg + 1))
        for k in range(D):
            for l in range(D):
                scatter[k * D + l, k + l] = 1.0
        nf = max(2 * deg, 1) + 1                      # coefficients of f (at least t^0, t^1)
        self._scatter = np.zeros((D * D, nf))
        self._scatter[:, :2 * deg + 1] = scatter
        self._bern = subdivided(bernstein(nf - 1), SUBDIVIDE)
        self._pow_f = np.arange(nf)
        self._pow_g = np.arange(2 * P)
        self._r, self._d = len(r), D
        self._gm_flat = gm.reshape(2 * P, -1)
        self._ax_flat = self._ax.transpose(2, 0, 1).reshape(n, -1)            # (n, D*r)
        self._homogeneous()

    def _homogeneous(self):
        """Chains of integrators scale in time: G(s) = T G(1) T, T = diag(s^a_i). Then
        G(s)^-1 needs no per-candidate solve. Detected from the monomial structure."""
        self._a = None
        gm = self._gm
        nz = np.abs(gm) > 1e-14 * max(1.0, float(np.abs(gm).max()))
        if not np.all(nz.sum(axis=0) == np.any(nz, axis=0)):   # >1 power in some entry
            return
        diag = np.array([np.flatnonzero(nz[:, i, i])[0] if nz[:, i, i].any() else -1
                         for i in range(self._r)])
        if np.any(diag < 0):
            return
        a = diag / 2.0
        for i in range(self._r):
            for j in range(self._r):
                if nz[:, i, j].any() and np.flatnonzero(nz[:, i, j])[0] != a[i] + a[j]:
                    return
        self._a = a
        self._g1inv = np.linalg.inv(gm.sum(axis=0))          # G(1)^-1
        self._fast_setup()

    def _fast_setup(self):
        """Constants of the fused homogeneous bound (`_lower_homogeneous`): with
        u = t / s on [0, 1], f(u) = s u + sum_{k,l} Z_k^T G(1)^-1 Z_l u^(k+l), where
        Z_k = s^(k - a) * (coefficient k of delta), maps linearly onto the Bernstein
        coefficients of the pieces."""
        D = self._d
        self._negax = -self._ax_flat                                          # (n, D*r)
        self._negcc = (-self._cc).reshape(-1)                                 # (D*r,)
        self._expo = (np.arange(D)[:, None] - self._a[None, :]).reshape(-1)   # (D*r,)
        self._sb = self._scatter @ self._bern                                 # (D*D, nb)
        self._b1 = self._bern[1].copy()                                       # the s u term
        # few coefficients (double integrators): one product of the elementwise
        # Y_k[i] Y_l[i] (Y_k = L^T Z_k, G(1)^-1 = L L^T) is faster than Z G^-1 Z^T
        self._outer = D * self._r <= 8
        if self._outer:
            self._lbig = np.kron(np.eye(D), np.linalg.cholesky(self._g1inv))
            self._sbr = np.repeat(self._sb, self._r, axis=0)                  # (D*D*r, nb)

    @property
    def chain(self) -> "IntegratorChain | None":
        """The homogeneous form of a chain of integrators (`_homogeneous`), which
        `kinorrt.planners.exact.ExactCost` builds on, or None for other models."""
        if self._a is None:
            return None
        return IntegratorChain(self._a, self._ax, self._cc, self._g1inv)

    def general(self) -> "CostBound":
        """A copy that always takes the general path (a Gramian solve per candidate), even
        for a chain of integrators: the reference the fused bound is tested against."""
        out = copy.copy(self)
        out._a = None
        return out

    @classmethod
    def for_model(cls, model: ClosedFormSteering, rows):
        """The bound of a nilpotent closed-form model's edges to ``rows``, or None."""
        if not model.nilpotent:
            return None
        try:
            return cls(model.A, model.B, model.R, model.c, rows)
        except (ValueError, np.linalg.LinAlgError):
            return None

    def _delta(self, x0, target, K):
        """Coefficients (K, D, r) of delta(t) = x1 - xbar(t) on the bounded rows."""
        D = (x0 @ self._ax_flat).reshape(K, self._d, self._r)
        D += self._cc[None]
        np.negative(D, out=D)
        D[:, 0, :] += target
        return D

    def _energy(self, D0, s):
        """Coefficients (K, nf) of delta^T G(s)^-1 delta as a polynomial in t."""
        if self._a is not None:
            D = D0 * np.power.outer(s, -self._a)[:, None, :]                   # T^-1 delta
            W = (D @ self._g1inv).transpose(0, 2, 1)
        else:
            K = len(s)
            G = (np.power.outer(s, self._pow_g) @ self._gm_flat).reshape(K, self._r, self._r)
            D, W = D0, np.linalg.solve(G, D0.transpose(0, 2, 1))               # G^-1 delta
        return (D @ W).reshape(len(s), -1) @ self._scatter

    def _bern_on(self, E, s):
        """Bernstein coefficients of the polynomial E(t) on the pieces of [0, s]."""
        return (E * np.power.outer(s, self._pow_f)) @ self._bern

    def _lower_homogeneous(self, x0, target, s):
        """`lower` for chains of integrators, fused (about a dozen numpy calls): equal to
        the general path up to rounding (the SAFETY margin covers it)."""
        D, r = self._d, self._r
        K = s.shape[0]
        if x0.ndim == 1:                      # one start for all (Rewire)
            Z = np.empty((K, D * r))
            Z[:] = x0 @ self._negax + self._negcc
            Z[:, :r] += target
        elif target.ndim == 1:                # one target for all (ChooseParent)
            c = self._negcc.copy()
            c[:r] += target
            Z = mm(x0, self._negax)
            Z += c
        else:
            Z = mm(x0, self._negax)
            Z += self._negcc
            Z[:, :r] += target
        Z *= s[:, None] ** self._expo
        if self._outer:
            Y = mm(Z, self._lbig)
            B = mm((Y.reshape(K, D, 1, r) * Y.reshape(K, 1, D, r)).reshape(K, -1),
                    self._sbr)
        else:
            Zr = Z.reshape(K * D, r)
            W = mm(Zr, self._g1inv).reshape(K, D, r)
            Q = Zr.reshape(K, D, r) @ W.transpose(0, 2, 1)                    # (K, D, D)
            B = mm(Q.reshape(K, D * D), self._sb)
        B += s[:, None] * self._b1
        return B.min(axis=1)

    def lower(self, x0, target, s) -> np.ndarray:
        """Lower bounds (K,) of the edge costs from x0 (K, n) to target (K, len(rows)),
        valid wherever the cost is below s (K,), s > 0: the least Bernstein coefficient of
        t + delta^T G(s)^-1 delta over 2^SUBDIVIDE equal pieces of [0, s]. x0 may be one
        state (n,) shared by all, or target one row (len(rows),) shared by all."""
        s = np.asarray(s, dtype=float)
        x0 = np.asarray(x0, dtype=float)
        target = np.asarray(target, dtype=float)
        if x0.ndim == 1 and (target.ndim == 1 or self._a is None):
            x0 = np.broadcast_to(x0, (len(s), x0.shape[0]))
        if self._a is not None:
            return self._lower_homogeneous(x0, target, s)
        E = self._energy(self._delta(x0, target, len(s)), s)
        E[:, 1] += 1.0
        return self._bern_on(E, s).min(axis=1)

    def can_matter(self, x0, target, s) -> np.ndarray:
        """Boolean mask: edges whose cost may be below the slack s > 0 (K,); the others
        cannot be (their bound reaches s). NaN bounds (ill-conditioned) never prune.
        (Cutting the window into geometric pieces, each with its own G, was tried: it
        pruned under 1% more on the double integrator, so it is not done.)"""
        s = np.asarray(s, dtype=float)
        lb = self.lower(x0, target, s)
        return ~(lb >= s * (1.0 + SAFETY) + 1e-12)
