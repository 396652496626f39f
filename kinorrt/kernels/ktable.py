"""`KTableKernel`: the C passes (``csrc/ktable.c``) of the K(t) table search of
`kinorrt.steering.ktable` (the twin there; the same operations, bit for bit). Importing
`kinorrt.kernels` registers it with the steering layer, which cannot import the kernels."""
from __future__ import annotations

import ctypes

import numpy as np

from kinorrt.kernels import layout
from kinorrt.kernels.build import Pinned, enabled, library
from kinorrt.steering import ktable
from kinorrt.steering.carray import address


class KTableKernel:
    """kr_ktable_coef / _locate / _certify over one `ktable.KTable`."""

    def __init__(self, lib, tab: ktable.KTable):
        self.lib, self.tab = lib, tab
        self._pin = Pinned()
        P = self.params = layout.KtabParams()
        for k, v in (("N", tab.N), ("M", tab.M), ("nc", tab.nc), ("d", tab.d),
                     ("samples", ktable.SAMPLES), ("newton", ktable.NEWTON),
                     ("max_evals", ktable.MAX_EVALS)):
            setattr(P, k, int(v))
        P.rnd, P.hmin = float(tab.rnd), float(ktable.HMIN)
        for k in ("iu0", "iu1", "bad"):
            setattr(P, k, self._pin.ptr(np.asarray(getattr(tab, k), np.int64), np.int64))
        for k in ("zmap", "T", "Wd", "Sc", "cab", "lo", "hi", "lm", "lh", "edges", "tmax"):
            setattr(P, k, self._pin.ptr(getattr(tab, k)))
        self._p = ctypes.addressof(P)

    @staticmethod
    def active() -> bool:
        return enabled()

    def coefficients(self, raw):
        K, tab = raw.shape[0], self.tab
        raw = np.ascontiguousarray(raw, dtype=float)
        f = np.empty((K, tab.nc, tab.d + 1))
        e, lb = np.empty((K, tab.nc)), np.empty((K, tab.nc))
        self.lib.kr_ktable_coef(self._p, K, address(raw), address(f), address(e), address(lb))
        return f, e, lb

    def locate(self, f, lb):
        out = np.empty((f.shape[0], 5))
        self.lib.kr_ktable_locate(self._p, f.shape[0], address(f), address(lb), address(out))
        return out

    def certify(self, f, e, lb, thr):
        ok = np.empty(f.shape[0], np.int64)
        thr = np.ascontiguousarray(thr, dtype=float)
        self.lib.kr_ktable_certify(self._p, f.shape[0], address(f), address(e), address(lb),
                                   address(thr), address(ok))
        return ok


def make(tab: ktable.KTable):
    """The kernel of a table, or None (no library, or a table past the C limits)."""
    lib = library()
    if lib is None or tab.N > layout.KT_NMAX or tab.nc > layout.KT_CMAX:
        return None
    return KTableKernel(lib, tab)


ktable.register_kernel(make)
