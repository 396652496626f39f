"""`KTableKernel`: the C passes (``csrc/ktable.c``) of the K(t) table search of
`kinorrt.steering.ktable` (the twin: `kinorrt.steering.ktable_twin`; the same operations, bit
for bit). Importing this module registers it with the steering layer, which cannot import the
kernels; ``kinorrt/__init__.py`` imports it, so any import of kinorrt does."""
from __future__ import annotations

import ctypes

import numpy as np

from kinorrt.kernels import layout
from kinorrt.kernels.build import Pinned, enabled, library
from kinorrt.steering import ktable
from kinorrt.steering.carray import address


class KTableKernel:
    """kr_ktable_bounds / _locate / _certify over one `ktable.KTable`."""

    def __init__(self, lib, tab: ktable.KTable):
        self.lib, self.tab = lib, tab
        self._pin = Pinned()
        P = self.params = layout.KtabParams()
        for k, v in (("N", tab.N), ("M", tab.M), ("nc", tab.nc), ("d", tab.d),
                     ("samples", ktable.SAMPLES), ("newton", ktable.NEWTON),
                     ("max_evals", ktable.MAX_EVALS), ("exact_z", tab.exact_z)):
            setattr(P, k, int(v))
        P.rnd, P.hmin = float(tab.rnd), float(ktable.HMIN)
        P.gz, P.infl = float(tab.gz), float(tab.infl)
        for k in ("iu0", "iu1", "bad"):
            setattr(P, k, self._pin.ptr(np.asarray(getattr(tab, k), np.int64), np.int64))
        for k in ("zmap", "T", "Wd", "Sc", "cab", "lo", "hi", "lm", "lh", "edges", "tmax",
                  "TL", "gsm", "smax", "tm0", "tm1", "zabs", "cabs"):
            setattr(P, k, self._pin.ptr(getattr(tab, k)))
        self._p = ctypes.addressof(P)

    @staticmethod
    def active() -> bool:
        return enabled()

    def bounds(self, raw):
        K, tab = raw.shape[0], self.tab
        raw = np.ascontiguousarray(raw, dtype=float)
        q = np.empty((K, tab.M))
        e, lb = np.empty((K, tab.nc)), np.empty((K, tab.nc))
        self.lib.kr_ktable_bounds(self._p, K, address(raw), address(q), address(e), address(lb))
        return q, e, lb

    def locate(self, q, e, lb):
        out = np.empty((q.shape[0], 5))
        self.lib.kr_ktable_locate(self._p, q.shape[0], address(q), address(e), address(lb),
                                  address(out))
        return out

    def certify(self, q, e, lb, thr):
        ok = np.empty(q.shape[0], np.int64)
        thr = np.ascontiguousarray(thr, dtype=float)
        self.lib.kr_ktable_certify(self._p, q.shape[0], address(q), address(e), address(lb),
                                   address(thr), address(ok))
        return ok


def make(tab: ktable.KTable):
    """The kernel of a table, or None (no library, or a table past the C limits)."""
    lib = library()
    if lib is None or tab.N > layout.KT_NMAX or tab.nc > layout.KT_CMAX \
            or tab.d + 1 > layout.KT_DMAX:
        return None
    return KTableKernel(lib, tab)


ktable.register_kernel(make)
