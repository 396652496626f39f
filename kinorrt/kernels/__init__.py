"""Compiled fast paths of the planner's hot loops (``kinorrt/kernels/csrc/*.c``, through ctypes).

`EdgeKernel` decides most polynomial edges in one call: it runs the model's generated
``kr_batch_poly`` and the 8-piece Bernstein certificates of `kinorrt.world.geometry.EdgeChecker`
(hull inside the bounds, hull clear of every obstacle, or a value of the curve inside an
obstacle). What it leaves undecided goes to ``EdgeChecker.poly_valid``. `ExactKernel`
computes `kinorrt.planners.exact.ExactCost`'s h, estimate and sign test for a batch;
`within_scan` is `kinorrt.world.nearest.NearestIndex`'s brute-force radius scan. ChooseParent and
Rewire in one call each are in `kinorrt.planners.kernels`.

The C files of ``kinorrt/kernels/csrc`` are compiled on first use, as one unit, into the artifact
cache (`kinorrt.steering.artifacts.build_text`).
Without a C compiler, with the model's serialized backend, or with ``KINORRT_KERNELS=0`` the
kernels are unavailable (``None``) and the numpy paths run: same decisions, slower.
"""
from __future__ import annotations

import ctypes
import os
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

from kinorrt.steering import artifacts
from kinorrt.world import polynomial as poly
from kinorrt.world.bernstein import pieces
from kinorrt.errors import BuildError, ConfigError

_P = ctypes.POINTER
_D = _P(ctypes.c_double)
_L = _P(ctypes.c_longlong)
_ll = ctypes.c_longlong
# the C files, compiled in this order as one translation unit (each uses the ones before)
SOURCES = tuple(Path(__file__).with_name("csrc") / f
                for f in ("edge.c", "exact.c", "choose.c", "rewire.c", "scan.c"))
KMAX, RMAX, HMAX = 16, 64, 64          # the array limits of csrc/edge.c and exact.c
CAUSES = {0: "rejected_obstacle", 2: "rejected_domain", 3: "rejected_state_bound",
          4: "rejected_input_bound"}                # kr_edge's verdicts -> checker counts


class _EdgeParams(ctypes.Structure):
    _fields_ = [(k, _ll) for k in ("n", "m", "k1", "ku1", "nrows", "nurows", "d", "ns", "nb")] \
        + [("rows", _L), ("urows", _L)] \
        + [(k, _D) for k in ("lo", "hi", "ulo", "uhi", "sc", "sr2", "glo", "ghi", "blo",
                             "bhi", "br", "S8", "S8u", "S2")] \
        + [("dom_only", _P(ctypes.c_ubyte))]


class _ExactParams(ctypes.Structure):
    _fields_ = [(k, _ll) for k in ("n", "r", "E", "N", "b2", "pieces", "grid")] \
        + [(k, _D) for k in ("M", "T", "cst", "bern1", "bern", "vgrid")] \
        + [("ncoarse", _ll), ("reach", _ll), ("coarse", _L)]


_SWITCH = {"": True, "1": True, "on": True, "true": True, "yes": True,
           "0": False, "off": False, "false": False, "no": False}


def enabled() -> bool:
    """Whether the kernels may be used: ``KINORRT_KERNELS`` unset, empty or 1 / on / true /
    yes; 0 / off / false / no turns them off; any other value is a ConfigError."""
    value = os.environ.get("KINORRT_KERNELS", "")
    on = _SWITCH.get(value.strip().lower())
    if on is None:
        raise ConfigError(f"KINORRT_KERNELS: expected 1/on/true/yes or 0/off/false/no, "
                          f"got {value!r}")
    return on


@lru_cache(maxsize=None)
def _library():
    """The compiled kernels, or None (no compiler; a failed build warns once)."""
    cc = artifacts.compiler()
    if cc is None:
        return None
    text = b"".join(f.read_bytes() for f in SOURCES)
    try:      # no fused multiply-adds: the kernels round like the numpy paths they replace
        lib = ctypes.CDLL(str(artifacts.build_text("kernels", text, cc,
                                                   ("-ffp-contract=off",))))
    except (BuildError, OSError) as e:
        warnings.warn(f"kinorrt kernels unavailable, using the numpy paths: {e}",
                      RuntimeWarning, stacklevel=2)
        return None
    vp = ctypes.c_void_p
    lib.kr_edge.argtypes = [vp, vp, vp, vp, ctypes.c_double]
    lib.kr_edge.restype = ctypes.c_int
    lib.kr_exact_h.argtypes = [vp, _ll, vp, _ll, vp, _ll, vp]
    lib.kr_exact_est.argtypes = [vp, _ll, vp, vp]
    lib.kr_exact_keep.argtypes = [vp, _ll, vp, _ll, vp, vp, ctypes.c_double, vp]
    lib.kr_exact_h.restype = ctypes.c_int
    for f in (lib.kr_exact_est, lib.kr_exact_keep):
        f.restype = None
    lib.kr_choose.argtypes = [vp, _ll, vp, vp, vp, _ll, ctypes.c_double, vp, vp]
    lib.kr_choose.restype = ctypes.c_longlong
    lib.kr_rewire.argtypes = [vp, _ll, vp, vp, vp, ctypes.c_double, _ll, _ll, ctypes.c_double,
                              vp, vp, vp, _ll, vp]
    lib.kr_rewire.restype = ctypes.c_longlong
    dbl = ctypes.c_double
    lib.kr_choose_at.argtypes = [vp, _ll, vp, vp, vp, vp, vp, vp]
    lib.kr_choose_at.restype = ctypes.c_longlong
    lib.kr_rewire_at.argtypes = [vp, _ll, vp, vp, vp, dbl, _ll, vp, dbl, dbl, vp, dbl, vp, vp,
                                 _ll, vp, vp]
    lib.kr_rewire_at.restype = ctypes.c_longlong
    lib.kr_within.argtypes = [vp, _ll, _ll, _ll, _ll, vp, ctypes.c_double, vp]
    lib.kr_within.restype = ctypes.c_longlong
    return lib


def _arr(a, dtype=float) -> np.ndarray:
    """``a`` as a C-contiguous array of ``dtype``: itself when it already is one (no copy,
    the common case on the hot paths)."""
    if type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(np.asarray(a, dtype=dtype))


class _Pinned:
    """Keeps the arrays a ctypes structure points into alive."""

    def __init__(self):
        self.keep: list = []

    def ptr(self, a, dtype=float):
        a = _arr(a, dtype)
        if a.size == 0:
            a = np.zeros(1, dtype=dtype)
        self.keep.append(a)
        ct = {np.int64: _L, np.uint8: _P(ctypes.c_ubyte)}.get(dtype, _D)
        return a.ctypes.data_as(ct)


class EdgeKernel:
    """``valid(x0, lam, tf)`` -> True / False / None (undecided) for one edge of ``model``
    against ``checker``; `for_planner` gives None when it does not apply."""

    def __init__(self, lib, checker, model):
        self._lib, self._checker = lib, checker
        n, m = model.n, model.m
        dx, du = model.poly_degrees
        k1, ku1 = dx + 1, du + 1
        ob = checker._obstacles
        pin = _Pinned()
        S8 = poly.edge_mats(dx)["S"][8]
        S8u = poly.edge_mats(du)["S"][8]
        S2 = pieces(2 * dx, 8)
        d = checker.world.dim
        self._p = p = _EdgeParams(
            n=n, m=m, k1=k1, ku1=ku1, nrows=len(checker._rows), nurows=len(checker._urows),
            d=d, ns=len(ob._sr2), nb=len(ob._br),
            rows=pin.ptr(checker._rows, np.int64), urows=pin.ptr(checker._urows, np.int64),
            lo=pin.ptr(checker._lo_t), hi=pin.ptr(checker._hi_t),
            ulo=pin.ptr(getattr(checker, "_ulo_t", [])),
            uhi=pin.ptr(getattr(checker, "_uhi_t", [])),
            sc=pin.ptr(ob._sc.reshape(-1)), sr2=pin.ptr(ob._sr2),
            glo=pin.ptr(ob._glo.reshape(-1)), ghi=pin.ptr(ob._ghi.reshape(-1)),
            blo=pin.ptr(ob._blo.reshape(-1)), bhi=pin.ptr(ob._bhi.reshape(-1)),
            br=pin.ptr(ob._br), S8=pin.ptr(S8), S8u=pin.ptr(S8u), S2=pin.ptr(S2),
            dom_only=pin.ptr(checker._dom_only, np.uint8))
        self._pin = pin
        self._pp = ctypes.addressof(p)
        self._poly = ctypes.cast(model._call.lib.kr_batch_poly, ctypes.c_void_p).value
        self._x0, self._lam = np.empty(n), np.empty(n)
        self._a0, self._al = self._x0.ctypes.data, self._lam.ctypes.data
        self._fn = lib.kr_edge

    @classmethod
    def for_planner(cls, checker, model):
        """The kernel for a nilpotent compiled ``model`` and a plain `EdgeChecker` (not a
        subclass, whose checks the kernel would bypass), or None (no compiler, serialized
        backend, kernels off, or sizes beyond the C limits)."""
        from kinorrt.world.geometry import EdgeChecker
        if not enabled() or not getattr(model, "nilpotent", False) or \
                type(checker) is not EdgeChecker:     # a subclass may decide differently
            return None
        call = getattr(model, "_call", None)
        if call is None or not hasattr(getattr(call, "lib", None), "kr_batch_poly"):
            return None
        dx, du = model.poly_degrees
        if max(dx, du) + 1 > KMAX or len(checker._rows) > RMAX or \
                len(checker._urows) > RMAX or model.n * (dx + 1) > KMAX * RMAX or \
                model.m * (du + 1) > KMAX * RMAX:
            return None
        lib = _library()
        return None if lib is None else cls(lib, checker, model)

    def valid(self, x0, lam, tf):
        """True (valid), False (an obstacle or a bound; counted as `EdgeChecker.poly_valid`
        counts it) or None (undecided)."""
        self._x0[:] = x0
        self._lam[:] = lam
        r = self._fn(self._poly, self._pp, self._a0, self._al, tf)
        if r < 0:
            return None
        c = self._checker.counts
        c["checks"] += 1
        if r == 1:
            return True
        c[CAUSES[r]] += 1
        return False


class ExactKernel:
    """`kinorrt.planners.exact.ExactCost`'s h, estimate and can_matter_h in C."""

    def __init__(self, lib, ex):
        from kinorrt.planners.exact import COARSE, REACH
        N1 = ex.N + 1
        pin = _Pinned()
        self._p = _ExactParams(
            n=ex._M.shape[0], r=ex.r, E=ex.E, N=ex.N, b2=ex.b2,
            pieces=ex._bern.shape[0] // N1, grid=ex._vgrid.shape[0],
            M=pin.ptr(ex._M), T=pin.ptr(ex._T), cst=pin.ptr(ex._const),
            bern1=pin.ptr(ex._bern1), bern=pin.ptr(ex._bern), vgrid=pin.ptr(ex._vgrid),
            ncoarse=len(COARSE), reach=REACH, coarse=pin.ptr(COARSE, np.int64))
        self._pin, self._pp = pin, ctypes.addressof(self._p)
        self._lib, self.N1 = lib, N1

    @classmethod
    def for_cost(cls, ex):
        if ex is None or not enabled() or ex.N + 1 > HMAX:
            return None
        lib = _library()
        return None if lib is None else cls(lib, ex)

    def h(self, x0, target) -> np.ndarray:
        """h (N + 1, K), as ``ExactCost.h``."""
        x0 = _arr(x0)
        target = _arr(target)
        K = len(x0) if x0.ndim == 2 else len(target)
        out = np.empty((self.N1, K))
        if self._lib.kr_exact_h(self._pp, K, x0.ctypes.data,
                                x0.shape[1] if x0.ndim == 2 else 0, target.ctypes.data,
                                target.shape[1] if target.ndim == 2 else 0, out.ctypes.data):
            raise MemoryError("kr_exact_h: out of memory")
        return out

    def estimate(self, h) -> np.ndarray:
        h = _arr(h)
        out = np.empty(h.shape[1])
        self._lib.kr_exact_est(self._pp, h.shape[1], h.ctypes.data, out.ctypes.data)
        return out

    def keep(self, h, rows, slack, safety) -> np.ndarray:
        """Boolean mask over the columns ``rows`` of h (None: all): edges that may beat
        the slack (`kinorrt.planners.exact.ExactCost.can_matter_h`)."""
        h = _arr(h)
        slack = _arr(slack)
        K = len(slack)
        out = np.empty(K, dtype=np.uint8)
        rp = None
        if rows is not None:
            rows = _arr(rows, np.int64)
            rp = rows.ctypes.data
        self._lib.kr_exact_keep(self._pp, K, h.ctypes.data, h.shape[1], rp, slack.ctypes.data,
                                safety, out.ctypes.data)
        return out.view(bool)


def within_scan():
    """``scan(X, lo, hi, q, r2) -> ids`` in C (ids ascending in [lo, hi) with squared
    distance <= r2, X a C-contiguous (dim, cap) array), or None without the kernels."""
    lib = _library() if enabled() else None
    if lib is None:
        return None
    fn = lib.kr_within
    buf = [np.empty(1024, dtype=np.int64)]

    def scan(X, lo, hi, q, r2):
        if buf[0].shape[0] < hi - lo:
            buf[0] = np.empty(2 * (hi - lo), dtype=np.int64)
        out = buf[0]
        q = _arr(q)
        c = fn(X.ctypes.data, X.shape[1], X.shape[0], lo, hi, q.ctypes.data, r2,
               out.ctypes.data)
        return out[:c].copy()
    return scan
