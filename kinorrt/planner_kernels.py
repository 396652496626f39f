"""ChooseParent and Rewire of `kinorrt.planner` in single C calls (``kernels.c``).

`ChooseKernel` runs `kinorrt.planner_connect._choose_exact` (exact test, estimate order,
growing steering batches, edge checks) in ``kr_choose``; `RewireKernel` runs Rewire's
candidate selection and its fixed-steering batch in ``kr_rewire``. Both call the model's
compiled ``kr_batch_*`` functions directly, gather their counts in C (`flush` adds them to the
planner's), and exist only where the numpy path they replace would run the exact test on
compiled steering (see `kinorrt.kernels`). The trees and counts equal the numpy path's
(tests/test_kernels.py).
"""
from __future__ import annotations

import ctypes

import numpy as np

from kinorrt.kernels import _L, _D, _ll, EdgeKernel, ExactKernel, _library


class _ChooseParams(ctypes.Structure):
    _fields_ = [("ex", ctypes.c_void_p), ("ep", ctypes.c_void_p), ("steer", ctypes.c_void_p),
                ("poly", ctypes.c_void_p), ("undecided", ctypes.c_void_p),
                ("n", _ll), ("tw", _ll), ("nout", _ll), ("widths", _L)]


_EDGE_CB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_longlong, _D, ctypes.c_double)
STEER_OUTPUTS = ("tf", "cost", "running", "penalty", "lam", "xf")
N_COUNTS = 10          # the counts of kr_choose and kr_rewire (the C_* enum of kernels.c)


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
        self._counts = np.zeros(N_COUNTS, dtype=np.int64)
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
        steer, cand, checks, rej_k, rej_cb, kern, pruned, dom, state, inp = \
            self._counts.tolist()
        self._counts[:] = 0
        c = self._planner.counts
        c["steer_calls"] += steer
        c["candidates"] += cand
        c["collision_checks"] += checks
        c["edges_rejected"] += rej_k + rej_cb + dom + state + inp
        c["bound_pruned"] += pruned
        cc = self._planner.checker.counts
        cc["checks"] += kern
        cc["rejected_obstacle"] += rej_k
        cc["rejected_domain"] += dom
        cc["rejected_state_bound"] += state
        cc["rejected_input_bound"] += inp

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
        self._counts = np.zeros(N_COUNTS, dtype=np.int64)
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
        steer, cand, pruned = self._counts[[0, 1, 6]].tolist()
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
