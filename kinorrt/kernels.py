"""Compiled fast paths of the planner's hot loops (``kernels.c``, loaded through ctypes).

`EdgeKernel` decides most polynomial edges in one call: it runs the model's generated
``kr_batch_poly`` and the 8-piece Bernstein certificates of `kinorrt.geometry.EdgeChecker`
(hull inside the bounds, hull clear of every obstacle, or a value of the curve inside an
obstacle). What it leaves undecided goes to ``EdgeChecker.poly_valid``. `ExactKernel`
computes `kinorrt.planner_exact.ExactCost`'s h, estimate and sign test for a batch.

``kernels.c`` is compiled on first use into the artifact cache (`kinorrt.artifacts.build`).
Without a C compiler, with the model's serialized backend, or with ``KINORRT_KERNELS=0`` the
kernels are unavailable (``None``) and the numpy paths run: same decisions, slower.
"""
from __future__ import annotations

import ctypes
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from kinorrt import artifacts
from kinorrt import polynomial as poly

_P = ctypes.POINTER
_D = _P(ctypes.c_double)
_L = _P(ctypes.c_longlong)
_ll = ctypes.c_longlong
SOURCE = Path(__file__).with_name("kernels.c")
KMAX, RMAX, WMAX, HMAX = 16, 64, 256, 64      # the array limits of kernels.c


class _EdgeParams(ctypes.Structure):
    _fields_ = [(k, _ll) for k in ("n", "m", "k1", "ku1", "nrows", "nurows", "d", "ns", "nb")] \
        + [("rows", _L), ("urows", _L)] \
        + [(k, _D) for k in ("lo", "hi", "ulo", "uhi", "sc", "sr2", "glo", "ghi", "blo",
                             "bhi", "br", "S8", "S8u", "S2")]


class _ExactParams(ctypes.Structure):
    _fields_ = [(k, _ll) for k in ("n", "r", "E", "N", "b2", "pieces", "grid")] \
        + [(k, _D) for k in ("M", "T", "cst", "bern1", "bern", "vgrid")] \
        + [("ncoarse", _ll), ("reach", _ll), ("coarse", _L)]


def enabled() -> bool:
    """Whether the kernels may be used (``KINORRT_KERNELS=0`` turns them off)."""
    return os.environ.get("KINORRT_KERNELS", "1") != "0"


@lru_cache(maxsize=None)
def _library():
    cc = artifacts.compiler()
    if cc is None:
        return None
    # no fused multiply-adds: the kernels round like the numpy paths they replace
    lib = ctypes.CDLL(str(artifacts.build(SOURCE, cc, ("-ffp-contract=off",))))
    vp = ctypes.c_void_p
    lib.kr_edge.argtypes = [vp, vp, vp, vp, ctypes.c_double]
    lib.kr_edge.restype = ctypes.c_int
    lib.kr_exact_h.argtypes = [vp, _ll, vp, _ll, vp, _ll, vp]
    lib.kr_exact_est.argtypes = [vp, _ll, vp, vp]
    lib.kr_exact_keep.argtypes = [vp, _ll, vp, _ll, vp, vp, ctypes.c_double, vp]
    for f in (lib.kr_exact_h, lib.kr_exact_est, lib.kr_exact_keep):
        f.restype = None
    lib.kr_choose.argtypes = [vp, _ll, vp, vp, vp, _ll, ctypes.c_double, vp, vp]
    lib.kr_choose.restype = ctypes.c_longlong
    lib.kr_rewire_select.argtypes = [vp, _ll, vp, vp, vp, ctypes.c_double, _ll, _ll,
                                     ctypes.c_double, vp, vp]
    lib.kr_rewire_select.restype = ctypes.c_longlong
    lib.kr_rewire.argtypes = [vp, _ll, vp, vp, vp, ctypes.c_double, _ll, _ll, ctypes.c_double,
                              vp, vp, vp, _ll, vp]
    lib.kr_rewire.restype = ctypes.c_longlong
    lib.kr_within.argtypes = [vp, _ll, _ll, _ll, _ll, vp, ctypes.c_double, vp]
    lib.kr_within.restype = ctypes.c_longlong
    return lib


def _arr(a, dtype=float) -> np.ndarray:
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
        return a.ctypes.data_as(_L if dtype is np.int64 else _D)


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
        S2 = poly._pieces(2 * dx, 8)
        d = checker.world.dim
        self._p = p = _EdgeParams(
            n=n, m=m, k1=k1, ku1=ku1, nrows=len(checker._rows), nurows=len(checker._urows),
            d=d, ns=len(ob._sr2), nb=len(ob._br),
            rows=pin.ptr(checker._rows, np.int64), urows=pin.ptr(checker._urows, np.int64),
            lo=pin.ptr(checker._lo_t), hi=pin.ptr(checker._hi_t),
            ulo=pin.ptr(getattr(checker, "_ulo_t", [])), uhi=pin.ptr(getattr(checker, "_uhi_t", [])),
            sc=pin.ptr(ob._sc.reshape(-1)), sr2=pin.ptr(ob._sr2),
            glo=pin.ptr(ob._glo.reshape(-1)), ghi=pin.ptr(ob._ghi.reshape(-1)),
            blo=pin.ptr(ob._blo.reshape(-1)), bhi=pin.ptr(ob._bhi.reshape(-1)),
            br=pin.ptr(ob._br), S8=pin.ptr(S8), S8u=pin.ptr(S8u), S2=pin.ptr(S2))
        self._pin = pin
        self._pp = ctypes.addressof(p)
        self._poly = ctypes.cast(model._call.lib.kr_batch_poly, ctypes.c_void_p).value
        self._x0, self._lam = np.empty(n), np.empty(n)
        self._a0, self._al = self._x0.ctypes.data, self._lam.ctypes.data
        self._fn = lib.kr_edge

    @classmethod
    def for_planner(cls, checker, model):
        """The kernel for a nilpotent compiled ``model``, or None (no compiler, serialized
        backend, kernels off, or sizes beyond the C limits)."""
        if not enabled() or not getattr(model, "nilpotent", False):
            return None
        call = getattr(model, "_call", None)
        if call is None or not hasattr(getattr(call, "lib", None), "kr_batch_poly"):
            return None
        dx, du = model.poly_degrees
        if max(dx, du) + 1 > KMAX or 2 * dx + 1 > 2 * KMAX or len(checker._rows) > RMAX or \
                len(checker._urows) > RMAX or model.n * (dx + 1) > KMAX * RMAX or \
                model.m * (du + 1) > KMAX * RMAX or \
                checker.world.dim > len(checker._rows):
            return None
        lib = _library()
        return None if lib is None else cls(lib, checker, model)

    def valid(self, x0, lam, tf):
        """True (valid), False (collides with an obstacle) or None (undecided)."""
        self._x0[:] = x0
        self._lam[:] = lam
        r = self._fn(self._poly, self._pp, self._a0, self._al, tf)
        if r < 0:
            return None
        c = self._checker.counts
        c["checks"] += 1
        if r == 0:
            c["rejected_obstacle"] += 1
            return False
        return True


class ExactKernel:
    """`kinorrt.planner_exact.ExactCost`'s h, estimate and can_matter_h in C."""

    def __init__(self, lib, ex):
        from kinorrt.planner_exact import COARSE, REACH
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
        if ex is None or not enabled() or ex.E * ex.r > WMAX or ex.N + 1 > HMAX:
            return None
        lib = _library()
        return None if lib is None else cls(lib, ex)

    def h(self, x0, target) -> np.ndarray:
        """h (N + 1, K), as ``ExactCost.h``."""
        x0 = _arr(x0)
        target = _arr(target)
        K = len(x0) if x0.ndim == 2 else len(target)
        out = np.empty((self.N1, K))
        self._lib.kr_exact_h(self._pp, K, x0.ctypes.data, x0.shape[1] if x0.ndim == 2 else 0,
                             target.ctypes.data, target.shape[1] if target.ndim == 2 else 0,
                             out.ctypes.data)
        return out

    def estimate(self, h) -> np.ndarray:
        h = _arr(h)
        out = np.empty(h.shape[1])
        self._lib.kr_exact_est(self._pp, h.shape[1], h.ctypes.data, out.ctypes.data)
        return out

    def keep(self, h, rows, slack, safety) -> np.ndarray:
        """Boolean mask over the columns ``rows`` of h (None: all): edges that may beat
        the slack (`kinorrt.planner_exact.ExactCost.can_matter_h`)."""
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
        if not q.flags.c_contiguous:
            q = np.ascontiguousarray(q)
        c = fn(X.ctypes.data, X.shape[1], X.shape[0], lo, hi, q.ctypes.data, r2,
               out.ctypes.data)
        return out[:c].copy()
    return scan


class _ChooseParams(ctypes.Structure):
    _fields_ = [("ex", ctypes.c_void_p), ("ep", ctypes.c_void_p), ("steer", ctypes.c_void_p),
                ("poly", ctypes.c_void_p), ("undecided", ctypes.c_void_p),
                ("n", _ll), ("tw", _ll), ("nout", _ll), ("widths", _L)]


_EDGE_CB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_longlong, _D, ctypes.c_double)
STEER_OUTPUTS = ("tf", "cost", "running", "penalty", "lam", "xf")


class ChooseKernel:
    """`kinorrt.planner_connect._choose_exact` in one C call (``kr_choose``): the exact
    test, the estimate order, the growing steering batches (the model's compiled
    ``kr_batch_<kind>_opt``) and the edge checks (`EdgeKernel`, with
    ``EdgeChecker.poly_valid`` called back for undecided edges). Same parent, same counts."""

    def __init__(self, lib, planner, exact: ExactKernel, edge: EdgeKernel):
        model, kind = planner.model, planner.parent_kind
        self._planner, self._lib = planner, lib
        name = f"{kind}_opt"
        call = model._call
        widths = call.widths[name]
        self._width = sum(widths)
        self.n = n = model.n
        self._tw = n if kind == "fixed" else len(model.sampled)
        self._widths = np.array(widths, dtype=np.int64)
        self._error = None
        self._x0 = None
        self._cb = _EDGE_CB(self._undecided)
        self._p = _ChooseParams(
            ex=exact._pp, ep=edge._pp,
            steer=ctypes.cast(getattr(call.lib, f"kr_batch_{name}"), ctypes.c_void_p).value,
            poly=edge._poly, undecided=ctypes.cast(self._cb, ctypes.c_void_p).value,
            n=n, tw=self._tw, nout=len(widths),
            widths=self._widths.ctypes.data_as(_L))
        self._keep = (exact, edge)
        self._pp = ctypes.addressof(self._p)
        self._out = np.empty(self._width + 1)
        self._counts = np.zeros(7, dtype=np.int64)
        self._out_ptr, self._counts_ptr = self._out.ctypes.data, self._counts.ctypes.data
        from kinorrt.planner_connect import CHUNK
        from kinorrt.planner_exact import SAFETY
        self._chunk, self._safety = CHUNK, SAFETY
        self._fn = lib.kr_choose

    @classmethod
    def for_planner(cls, planner):
        """The kernel of a planner whose ChooseParent uses the exact test on compiled
        steering with an `EdgeKernel`, and no NLP edges; else None."""
        ex = planner.bound_parent
        ek = planner.edge_kernel
        if ek is None or planner.nlp is not None or planner.delayed or \
                getattr(ex, "_kernel", None) is None:
            return None
        sig = planner.model.manifest["functions"].get(f"{planner.parent_kind}_opt")
        if sig is None or tuple(o[0] for o in sig["outputs"][:6]) != STEER_OUTPUTS or \
                len(sig["outputs"]) > 16:
            return None
        lib = _library()
        return None if lib is None else cls(lib, planner, ex._kernel, ek)

    def _undecided(self, row, lam, tf):
        try:
            x0 = self._x0[row]
            lam = np.ctypeslib.as_array(lam, (self.n,)).copy()
            return int(bool(self._planner._poly_valid(x0, lam, tf)))
        except BaseException as e:      # re-raised in choose: nothing may escape into C
            self._error = e
            return -1

    def flush(self):
        """Add the counts gathered in C since the last flush to the planner's and checker's."""
        steer, cand, checks, rej_k, rej_cb, kern, pruned = self._counts.tolist()
        self._counts[:] = 0
        c = self._planner.counts
        c["steer_calls"] += steer
        c["candidates"] += cand
        c["collision_checks"] += checks
        c["edges_rejected"] += rej_k + rej_cb
        c["bound_pruned"] += pruned
        cc = self._planner.checker.counts
        cc["checks"] += kern
        cc["rejected_obstacle"] += rej_k

    def choose(self, x0, target, c0):
        """(candidate index, the chosen edge as a one-row batch, 0, None), or None. The
        counts gather in C until `flush`."""
        if not x0.flags.c_contiguous:
            x0 = np.ascontiguousarray(x0)
        if not target.flags.c_contiguous:
            target = np.ascontiguousarray(target)
        if not c0.flags.c_contiguous:
            c0 = np.ascontiguousarray(c0)
        self._x0 = x0
        j = self._fn(self._pp, len(x0), x0.ctypes.data, target.ctypes.data, c0.ctypes.data,
                     self._chunk, self._safety, self._out_ptr, self._counts_ptr)
        self._x0 = None
        if j < 0:
            if j == -2:
                self.flush()
                err, self._error = self._error, None
                raise err if err is not None else RuntimeError(
                    "kr_choose: a generated function failed")
            return None
        return int(j), _Row(self._out.copy(), self.n), 0, None


class _Row:
    """The chosen edge of `ChooseKernel.choose`, with the fields of a one-row
    `kinorrt.steering.SteerBatch` (tf, cost, running, penalty, lam, xf)."""
    __slots__ = ("tf", "cost", "running", "penalty", "lam", "xf")

    def __init__(self, o, n):
        self.tf, self.cost, self.running, self.penalty = o[0:1], o[1:2], o[2:3], o[3:4]
        self.lam, self.xf = o[4:4 + n].reshape(1, n), o[4 + n:4 + 2 * n].reshape(1, n)


class RewireKernel:
    """Rewire's candidate selection (nodes dearer than the new one, then the exact test)
    and its fixed-steering batch (goal row last) in one C call (``kr_rewire``)."""

    def __init__(self, lib, planner, exact: ExactKernel):
        model = planner.model
        call = model._call
        widths = call.widths["fixed_opt"]
        self._planner, self.n = planner, model.n
        self._widths = np.array(widths, dtype=np.int64)
        self._p = _ChooseParams(
            ex=exact._pp, ep=None,
            steer=ctypes.cast(call.lib.kr_batch_fixed_opt, ctypes.c_void_p).value,
            poly=None, undecided=None, n=model.n, tw=model.n, nout=len(widths),
            widths=self._widths.ctypes.data_as(_L))
        self._keep = exact
        self._pp = ctypes.addressof(self._p)
        self._counts = np.zeros(7, dtype=np.int64)
        self._counts_ptr = self._counts.ctypes.data
        self._cap = 0
        self._grow(256)
        self._fn = lib.kr_rewire

    def _grow(self, cap):
        self._cap = cap
        self._res = np.empty(cap * int(self._widths.sum()))
        self._sel = np.empty(cap, dtype=np.int64)
        self._res_ptr, self._sel_ptr = self._res.ctypes.data, self._sel.ctypes.data
        offs = np.concatenate([[0], np.cumsum(self._widths[:6]) * cap]).tolist()
        self._offs = offs

    @classmethod
    def for_planner(cls, planner):
        """The kernel of a non-delayed planner whose Rewire uses the exact test on compiled
        fixed steering, or None."""
        ex = planner.bound_rewire
        kern = getattr(ex, "_kernel", None)
        if kern is None or planner.delayed or planner.nlp is not None:
            return None
        call = getattr(planner.model, "_call", None)
        if not hasattr(getattr(call, "lib", None), "kr_batch_fixed_opt"):
            return None
        sig = planner.model.manifest["functions"].get("fixed_opt")
        if sig is None or \
                tuple(o[0] for o in sig["outputs"][:6]) != STEER_OUTPUTS or \
                len(sig["outputs"]) > 16:
            return None
        lib = _library()
        return None if lib is None else cls(lib, planner, kern)

    def flush(self):
        steer, cand, _, _, _, _, pruned = self._counts.tolist()
        self._counts[:] = 0
        c = self._planner.counts
        c["steer_calls"] += steer
        c["candidates"] += cand
        c["bound_pruned"] += pruned

    def rewire(self, x0, start, c0, ci, j, small, safety, goal):
        """(indices of the Rewire candidates among the rows of x0, their fixed-steering
        batch from ``start`` with the goal's row last when ``goal`` is not None, or None
        when there are no rows)."""
        K = len(c0)
        if K + 1 > self._cap:
            self._grow(2 * (K + 1))
        if not x0.flags.c_contiguous:
            x0 = np.ascontiguousarray(x0)
        if not c0.flags.c_contiguous:
            c0 = np.ascontiguousarray(c0)
        if not start.flags.c_contiguous:
            start = np.ascontiguousarray(start)
        m = self._fn(self._pp, K, x0.ctypes.data, start.ctypes.data, c0.ctypes.data, ci, j,
                     small, safety, None if goal is None else goal.ctypes.data, self._sel_ptr,
                     self._res_ptr, self._cap, self._counts_ptr)
        if m == -2:
            self.flush()
            raise RuntimeError("kr_rewire: the generated fixed steering failed")
        sel = self._sel[:m].copy()
        rows = m + (goal is not None)
        if not rows:
            return sel, None
        r, o, n = self._res, self._offs, self.n
        b = _Batch(r[o[0]:o[0] + rows].copy(), r[o[1]:o[1] + rows].copy(),
                   r[o[2]:o[2] + rows].copy(), r[o[3]:o[3] + rows].copy(),
                   r[o[4]:o[4] + rows * n].reshape(rows, n).copy(),
                   r[o[5]:o[5] + rows * n].reshape(rows, n).copy())
        return sel, b


class _Batch:
    """Steering results of K rows, with the fields of `kinorrt.steering.SteerBatch`."""
    __slots__ = ("tf", "cost", "running", "penalty", "lam", "xf")

    def __init__(self, tf, cost, running, penalty, lam, xf):
        self.tf, self.cost, self.running, self.penalty, self.lam, self.xf = \
            tf, cost, running, penalty, lam, xf

    def __len__(self) -> int:
        return self.tf.shape[0]
