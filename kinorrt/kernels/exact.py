"""`ExactKernel`: `kinorrt.planners.exact.ExactCost`'s h, estimate and sign test for a batch
of edges in C (``kr_exact_*``, ``csrc/exact.c``), on the `ExactArrays` that
``ExactCost.kernel_params`` exports."""
from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from kinorrt.kernels import layout
from kinorrt.kernels.build import Pinned, arr, enabled, library
from kinorrt.steering.carray import address


@dataclass(frozen=True)
class ExactArrays:
    """The polynomial form of one ExactCost: ``W = x0 @ M + target @ T + cst`` per level
    (E levels of r rows), h of degree N with the power ``b2``, and the matrices of its tests
    and of its estimate (the GRID times, ``coarse`` of them first, then those within
    ``reach`` of the best)."""
    r: int
    E: int
    N: int
    b2: int
    M: np.ndarray                # (n, E r)
    T: np.ndarray                # (r, E r)
    cst: np.ndarray              # (E r,)
    bern1: np.ndarray            # (N + 1, N + 1): P -> Bernstein on [0, 1]
    bern: np.ndarray             # (pieces (N + 1), N + 1): P -> Bernstein on the pieces
    vgrid: np.ndarray            # (grid, N + 1): h -> c at the GRID times
    coarse: np.ndarray           # GRID indices tried first, ascending
    reach: int


class ExactKernel:
    """ExactCost's h, estimate and can_matter_h in C; ``address`` is its ExactParams for
    the ChooseParent and Rewire kernels."""

    def __init__(self, lib, a: ExactArrays):
        N1 = a.N + 1
        pin = Pinned()
        self._p = layout.ExactParams(
            n=a.M.shape[0], r=a.r, E=a.E, N=a.N, b2=a.b2, pieces=a.bern.shape[0] // N1,
            grid=a.vgrid.shape[0], M=pin.ptr(a.M), T=pin.ptr(a.T), cst=pin.ptr(a.cst),
            bern1=pin.ptr(a.bern1), bern=pin.ptr(a.bern), vgrid=pin.ptr(a.vgrid),
            ncoarse=len(a.coarse), reach=a.reach, coarse=pin.ptr(a.coarse, np.int64))
        self._pin, self.address = pin, ctypes.addressof(self._p)
        self._lib, self.N1 = lib, N1

    @classmethod
    def for_params(cls, a: ExactArrays | None):
        """The kernel of these arrays, or None (none given, kernels off or unavailable, or
        h beyond the C limit)."""
        if a is None or not enabled() or a.N + 1 > layout.HMAX:
            return None
        lib = library()
        return None if lib is None else cls(lib, a)

    def h(self, x0, target) -> np.ndarray:
        """h (N + 1, K), as ``ExactCost.h``."""
        x0 = arr(x0)
        target = arr(target)
        K = len(x0) if x0.ndim == 2 else len(target)
        out = np.empty((self.N1, K))
        if self._lib.kr_exact_h(self.address, K, address(x0),
                                x0.shape[1] if x0.ndim == 2 else 0, address(target),
                                target.shape[1] if target.ndim == 2 else 0, address(out)):
            raise MemoryError("kr_exact_h: out of memory")
        return out

    def estimate(self, h) -> np.ndarray:
        h = arr(h)
        out = np.empty(h.shape[1])
        self._lib.kr_exact_est(self.address, h.shape[1], address(h), address(out))
        return out

    def keep(self, h, rows, slack, safety) -> np.ndarray:
        """Boolean mask over the columns ``rows`` of h (None: all): edges that may beat
        the slack (`kinorrt.planners.exact.ExactCost.can_matter_h`)."""
        h = arr(h)
        slack = arr(slack)
        K = len(slack)
        out = np.empty(K, dtype=np.uint8)
        rp = None
        if rows is not None:
            rows = arr(rows, np.int64)
            rp = address(rows)
        self._lib.kr_exact_keep(self.address, K, address(h), h.shape[1], rp,
                                address(slack), safety, address(out))
        return out.view(bool)
