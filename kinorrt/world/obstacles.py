"""`CurveObstacles`: whether a polynomial curve collides with a world's obstacles as checked
(spheres, rounded boxes, polytopes), from its 8-piece Bernstein coefficients first (used by
`kinorrt.world.geometry.EdgeChecker`; the tests themselves are in `kinorrt.world.polynomial`
and `kinorrt.world.polytope`).
"""
from __future__ import annotations

import numpy as np

from kinorrt.world.polynomial import (PY_OBSTACLES, box_point_hit, boxes_hit, sample_rows,
                                      spheres_hit)
from kinorrt.world.polytope import polytopes_hit


class CurveObstacles:
    """Spheres (centres ``sc`` (S, d), radii ``sr`` > 0), boxes ``[blo, bhi]`` (B, d)
    with rounding radii ``br`` (B,) and polytopes (`kinorrt.world.polytope.Halfspaces`), all
    already inflated/shrunk for the robot and the tolerance; `hit` decides whether a
    polynomial curve collides with any of them."""

    def __init__(self, sc, sr, blo, bhi, br, polytopes=()):
        self._polys = tuple(polytopes)
        self._sc, self._sr2 = sc, sr ** 2
        self._scc = (np.einsum("sd,sd->s", sc, sc) - self._sr2)[:, None]
        self._sph = list(zip(sc.tolist(), self._sr2.tolist()))
        self._sc_rows = [sc[j: j + 1] for j in range(len(sc))]
        self._scc_rows = [self._scc[j: j + 1] for j in range(len(sc))]
        self._blo, self._bhi, self._br = blo, bhi, br
        self._glo = (blo - br[:, None])[:, None, :]             # boxes grown by br,
        self._ghi = (bhi + br[:, None])[:, None, :]             # (B, 1, d)
        self._box = list(zip(blo.tolist(), bhi.tolist(), br.tolist()))
        self._grown = list(zip(self._glo[:, 0].tolist(), self._ghi[:, 0].tolist()))

    def kernel_arrays(self) -> dict:
        """The obstacles as fields of `kinorrt.kernels.EdgeArrays`: sphere centres ``sc``
        and squared radii ``sr2``, boxes ``blo``, ``bhi`` (B, d) with rounding radii ``br``,
        and the boxes grown by them, ``glo``, ``ghi``; the polytopes' faces stacked, ``pa``
        (F, d) and ``pb`` (F,), polytope j owning faces ``pstart[j]:pstart[j + 1]``, and their
        bounding boxes ``plo``, ``phi`` (P, d)."""
        d = self._sc.shape[1] if self._sc.ndim == 2 else self._blo.shape[1]
        ps = self._polys
        return dict(sc=self._sc, sr2=self._sr2, blo=self._blo, bhi=self._bhi, br=self._br,
                    glo=self._glo[:, 0], ghi=self._ghi[:, 0],
                    pa=np.concatenate([h.A for h in ps]) if ps else np.zeros((0, d)),
                    pb=np.concatenate([h.b for h in ps]) if ps else np.zeros(0),
                    pstart=np.cumsum([0] + [len(h.b) for h in ps]).astype(np.int64),
                    plo=np.array([h.lo for h in ps]).reshape(-1, d),
                    phi=np.array([h.hi for h in ps]).reshape(-1, d))

    def hit(self, P, W, hmin, hmax) -> tuple[bool, int]:
        """Whether the curve ``P`` (d, k+1) in tau, with 8-piece Bernstein coefficients
        ``W`` (d, 8 (k+1)) and hull box [hmin, hmax] (lists), collides; and the number of
        obstacles decided by root finding."""
        solved = 0
        if self._sph:
            hit, solved = self._spheres(P, W, hmin, hmax)
            if hit:
                return True, solved
        if self._box:
            hit, more = self._boxes(P, W, hmin, hmax)
            solved += more
            if hit:
                return True, solved
        if self._polys:
            hit, more = polytopes_hit(P, W, hmin, hmax, self._polys)
            return hit, solved + more
        return False, solved

    def _spheres(self, P, W, hmin, hmax) -> tuple[bool, int]:
        """The hull box far from a sphere clears it, a value at tau = j / 8 inside one
        rejects (plain floats), `spheres_hit` decides the others."""
        if len(self._sph) <= PY_OBSTACLES:
            s = []
            for j, (c, r2) in enumerate(self._sph):
                e = 0.0
                for x, lo, hi in zip(c, hmin, hmax):
                    if x < lo:
                        e += (lo - x) * (lo - x)
                    elif x > hi:
                        e += (x - hi) * (x - hi)
                if e < r2:
                    s.append(j)
        else:
            C = self._sc
            e = np.minimum(np.maximum(C, hmin), hmax) - C
            s = np.flatnonzero(np.einsum("sd,sd->s", e, e) < self._sr2)
        if not len(s):
            return False, 0
        for p in zip(*sample_rows(W, P.shape[1])):
            for j in s:
                c, r2 = self._sph[j]
                e = 0.0
                for x, cx in zip(p, c):
                    e += (x - cx) * (x - cx)
                if e < r2:
                    return True, 0
        if len(s) == 1:                                 # the common case: no fancy indexing
            return spheres_hit(P, self._sc_rows[s[0]] @ P, self._scc_rows[s[0]])
        return spheres_hit(P, self._sc[s] @ P, self._scc[s])

    def _boxes(self, P, W, hmin, hmax) -> tuple[bool, int]:
        """The hull box missing a grown box clears it, a value at tau = j / 8 in collision
        rejects (plain floats), `boxes_hit` decides the others."""
        if len(self._box) <= PY_OBSTACLES:
            b = [j for j, (lo, hi) in enumerate(self._grown)
                 if all(a < h and c > l for a, c, l, h in zip(hmin, hmax, lo, hi))]
            if not b:
                return False, 0
            for p in zip(*sample_rows(W, P.shape[1])):
                for j in b:
                    if box_point_hit(p, *self._box[j]):
                        return True, 0
            b = np.array(b)
        else:
            b = np.flatnonzero(((np.array(hmax) > self._glo[:, 0])
                                & (np.array(hmin) < self._ghi[:, 0])).all(1))
            if not b.size:
                return False, 0
        return boxes_hit(P, W, self._glo[b], self._ghi[b], self._blo[b], self._bhi[b],
                         self._br[b])
