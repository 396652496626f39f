"""`EdgeKernel`: most polynomial edges decided in one C call (``kr_edge``, ``csrc/edge.c``).

It runs the model's generated ``kr_batch_poly`` and the 8-piece Bernstein certificates of
`kinorrt.world.geometry.EdgeChecker` (hull inside the bounds, hull clear of every obstacle,
or a value of the curve inside an obstacle) on the `EdgeArrays` the checker exports
(``EdgeChecker.kernel_params``). What it leaves undecided goes back to
``EdgeChecker.poly_valid``.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from kinorrt.kernels import layout
from kinorrt.kernels.build import Pinned, enabled, library
from kinorrt.steering.protocol import CompiledSteering

# kr_edge's verdicts -> the checker's counts (as EdgeChecker.poly_valid records them)
CAUSES = {layout.VERDICTS["KR_OBSTACLE"]: "rejected_obstacle",
          layout.VERDICTS["KR_DOMAIN"]: "rejected_domain",
          layout.VERDICTS["KR_STATE"]: "rejected_state_bound",
          layout.VERDICTS["KR_INPUT"]: "rejected_input_bound"}
VALID = layout.VERDICTS["KR_VALID"]


def verdict(r: int, counts, causes: dict) -> bool | None:
    """A kernel's verdict as the checker's answer: None (undecided, r < 0: the caller's twin
    decides), else counted as a check and True (valid) or False (its cause counted)."""
    if r < 0:
        return None
    counts["checks"] += 1
    if r == VALID:
        return True
    counts[causes[r]] += 1
    return False


@dataclass(frozen=True)
class EdgeArrays:
    """What kr_edge needs of an edge checker, for states of degree ``dx`` and inputs of
    degree ``du``: bounded state rows (positions first) with their bounds, bounded input
    rows with theirs, the obstacles as the curve test sees them, and the piece matrices.
    Bounds and obstacles already include the tolerance and the robot radius."""
    d: int                       # positions (the first d of rows)
    rows: np.ndarray             # (R,) state indices
    lo: np.ndarray               # (R,) lower bounds of those rows
    hi: np.ndarray
    dom_only: np.ndarray         # (d,) bool: the position's bound is the domain's alone
    urows: np.ndarray            # (U,) input indices
    ulo: np.ndarray              # (U,)
    uhi: np.ndarray
    sc: np.ndarray               # (S, d) sphere centres
    sr2: np.ndarray              # (S,) squared radii
    blo: np.ndarray              # (B, d) boxes
    bhi: np.ndarray
    br: np.ndarray               # (B,) their rounding radii
    glo: np.ndarray              # (B, d) the boxes grown by br
    ghi: np.ndarray
    pa: np.ndarray               # (F, d) polytope faces' unit normals, all polytopes stacked
    pb: np.ndarray               # (F,): a . p < b on every face of one polytope: inside
    pstart: np.ndarray           # (P + 1,) polytope j owns faces pstart[j]:pstart[j + 1]
    plo: np.ndarray              # (P, d) their bounding boxes
    phi: np.ndarray
    S8: np.ndarray               # (dx + 1, 8 (dx + 1)) power -> Bernstein on 8 pieces
    S8u: np.ndarray              # (du + 1, 8 (du + 1))
    S2: np.ndarray               # (2 dx + 1, 8 (2 dx + 1)) the same for degree 2 dx


@runtime_checkable
class EdgeExport(Protocol):
    """A checker whose arrays the kernel can check against (`kinorrt.world.geometry.EdgeChecker`):
    ``kernel_params(dx, du)`` is its `EdgeArrays` for edges of these polynomial degrees, or
    None when the kernel would bypass its checks."""

    def kernel_params(self, dx: int, du: int) -> "EdgeArrays | None": ...


class EdgeKernel:
    """``valid(x0, lam, tf)`` -> True / False / None (undecided) for one edge of ``model``
    against ``checker``; `for_planner` gives None when it does not apply. ``address`` is
    its EdgeParams for the other kernels, ``poly`` the model's ``kr_batch_poly``."""

    def __init__(self, lib, checker, arrays: EdgeArrays, n: int, m: int, poly: int):
        self._checker = checker
        a = arrays
        pin = Pinned()
        self._p = p = layout.EdgeParams(
            n=n, m=m, k1=a.S8.shape[0], ku1=a.S8u.shape[0], nrows=len(a.rows),
            nurows=len(a.urows), d=a.d, ns=len(a.sr2), nb=len(a.br), np=len(a.plo),
            rows=pin.ptr(a.rows, np.int64), urows=pin.ptr(a.urows, np.int64),
            lo=pin.ptr(a.lo), hi=pin.ptr(a.hi), ulo=pin.ptr(a.ulo), uhi=pin.ptr(a.uhi),
            sc=pin.ptr(a.sc.reshape(-1)), sr2=pin.ptr(a.sr2),
            glo=pin.ptr(a.glo.reshape(-1)), ghi=pin.ptr(a.ghi.reshape(-1)),
            blo=pin.ptr(a.blo.reshape(-1)), bhi=pin.ptr(a.bhi.reshape(-1)),
            br=pin.ptr(a.br), S8=pin.ptr(a.S8), S8u=pin.ptr(a.S8u), S2=pin.ptr(a.S2),
            dom_only=pin.ptr(a.dom_only, np.uint8), pstart=pin.ptr(a.pstart, np.int64),
            pa=pin.ptr(a.pa.reshape(-1)), pb=pin.ptr(a.pb), plo=pin.ptr(a.plo.reshape(-1)),
            phi=pin.ptr(a.phi.reshape(-1)))
        self._pin = pin
        self.address = ctypes.addressof(p)
        self.poly = poly
        self._x0, self._lam = np.empty(n), np.empty(n)
        self._a0, self._al = self._x0.ctypes.data, self._lam.ctypes.data
        self._fn = lib.kr_edge

    @classmethod
    def for_planner(cls, checker, model):
        """The kernel for a nilpotent compiled ``model`` and a checker that exports its
        `EdgeArrays` (``kernel_params``; a plain `EdgeChecker`, not a subclass, whose checks
        the kernel would bypass), or None (no compiler, serialized backend, kernels off,
        or sizes beyond the C limits)."""
        if not enabled() or not isinstance(model, CompiledSteering) or not model.nilpotent \
                or not isinstance(checker, EdgeExport):
            return None
        poly = model.batch_function("poly")
        if poly is None:
            return None
        dx, du = model.poly_degrees
        K, R = layout.KMAX, layout.RMAX
        if max(dx, du) + 1 > K or model.n * (dx + 1) > K * R or model.m * (du + 1) > K * R:
            return None
        arrays = checker.kernel_params(dx, du)
        if arrays is None or len(arrays.rows) > R or len(arrays.urows) > R:
            return None
        lib = library()
        return None if lib is None else cls(lib, checker, arrays, model.n, model.m, poly[0])

    def valid(self, x0, lam, tf):
        """True (valid), False (an obstacle or a bound; counted as `EdgeChecker.poly_valid`
        counts it) or None (undecided)."""
        self._x0[:] = x0
        self._lam[:] = lam
        return verdict(self._fn(self.poly, self.address, self._a0, self._al, tf),
                       self._checker.counts, CAUSES)
