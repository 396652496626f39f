"""ChooseParent and Rewire of `kinorrt.planners.core` in single C calls (``csrc/choose.c``,
``csrc/rewire.c``).

`ChooseKernel` runs `kinorrt.planners.connect._choose_exact` (exact test, estimate order,
growing steering batches, edge checks) in ``kr_choose``, or for the delayed variants
`choose_parent`'s heuristic-time batch in ``kr_choose_at``; `RewireKernel` runs Rewire's
candidate selection and its fixed-steering batch in ``kr_rewire`` / ``kr_rewire_at``. Both
call the model's compiled ``kr_batch_*`` functions directly, gather their counts in C (`flush`
adds them to the planner's), and exist only for compiled steering without NLP edges, where
the kernels are enabled (see `kinorrt.kernels`). The trees and counts equal the numpy path's
(tests/test_kernels.py).
"""
from __future__ import annotations

import ctypes

import numpy as np

from kinorrt.kernels import _D, _L, EdgeKernel, ExactKernel, _arr, _library, _ll, enabled
from kinorrt.planners.connect import CHUNK
from kinorrt.planners.exact import SAFETY


class _ChooseParams(ctypes.Structure):
    _fields_ = [("ex", ctypes.c_void_p), ("ep", ctypes.c_void_p), ("steer", ctypes.c_void_p),
                ("poly", ctypes.c_void_p), ("undecided", ctypes.c_void_p),
                ("n", _ll), ("tw", _ll), ("nout", _ll), ("widths", _L), ("at", _ll)]


_EDGE_CB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_longlong, _D, ctypes.c_double)
STEER_OUTPUTS = ("tf", "cost", "running", "penalty", "lam", "xf")    # <kind>_opt
COST_OUTPUTS = STEER_OUTPUTS[1:]                                        # <kind>_cost
N_COUNTS = 10          # the counts of kr_choose and kr_rewire (the C_* enum of csrc/choose.c)


def _batch_fn(planner, name: str, outputs: tuple):
    """Address of the model's compiled ``kr_batch_<name>`` when its outputs begin with
    ``outputs`` (at most 16 outputs), else None."""
    call = getattr(planner.model, "_call", None)
    f = getattr(getattr(call, "lib", None), f"kr_batch_{name}", None)
    if f is None:
        return None
    sig = planner.model.manifest["functions"].get(name)
    if sig is None or tuple(o[0] for o in sig["outputs"][:len(outputs)]) != outputs or \
            len(sig["outputs"]) > 16:
        return None
    return ctypes.cast(f, ctypes.c_void_p).value


def _parts(planner, kind: str, bound):
    """(exact kernel, steering address) of a kernel for ``kind``: delayed, no exact kernel
    and ``kr_batch_<kind>_cost``; else ``bound``'s exact kernel and ``kr_batch_<kind>_opt``.
    None when something is missing."""
    if planner.delayed:
        exact, steer = None, _batch_fn(planner, f"{kind}_cost", COST_OUTPUTS)
    else:
        exact = getattr(bound, "_kernel", None)
        if exact is None:
            return None
        steer = _batch_fn(planner, f"{kind}_opt", STEER_OUTPUTS)
    return None if steer is None else (exact, steer)


def _flush(counts: np.ndarray, planner) -> None:
    """Add the counts a kernel gathered in C (the C_* enum of csrc/choose.c) to the
    planner's and its checker's, and zero them."""
    steer, cand, checks, rej_k, rej_cb, kern, pruned, dom, state, inp = counts.tolist()
    counts[:] = 0
    c = planner.counts
    c["steer_calls"] += steer
    c["candidates"] += cand
    c["collision_checks"] += checks
    c["edges_rejected"] += rej_k + rej_cb + dom + state + inp
    c["bound_pruned"] += pruned
    cc = planner.checker.counts
    cc["checks"] += kern
    cc["rejected_obstacle"] += rej_k
    cc["rejected_domain"] += dom
    cc["rejected_state_bound"] += state
    cc["rejected_input_bound"] += inp


class ChooseKernel:
    """ChooseParent in one C call. Non-delayed (``kr_choose``):
    `kinorrt.planners.connect._choose_exact`'s exact test, estimate order and growing
    steering batches (the model's compiled ``kr_batch_<kind>_opt``); delayed
    (``kr_choose_at``): every candidate at its heuristic arrival time (``<kind>_cost``), in
    increasing total. Edges are checked by `EdgeKernel`, with ``EdgeChecker.poly_valid``
    called back for undecided ones. Same parent, same counts as the numpy path."""

    def __init__(self, lib, planner, exact: ExactKernel | None, edge: EdgeKernel, steer: int):
        model, kind = planner.model, planner.parent_kind
        self._planner, self._lib = planner, lib
        self.delayed = exact is None
        name = f"{kind}_cost" if self.delayed else f"{kind}_opt"
        call = model._call
        widths = call.widths[name]
        self.n = n = model.n
        self._tw = n if kind == "fixed" else len(model.sampled)
        self._widths = np.array(widths, dtype=np.int64)
        self._error = None
        self._x0 = None
        self._cb = _EDGE_CB(self._undecided)
        self._p = _ChooseParams(
            ex=None if exact is None else exact._pp, ep=edge._pp, steer=steer,
            poly=edge._poly, undecided=ctypes.cast(self._cb, ctypes.c_void_p).value,
            n=n, tw=self._tw, nout=len(widths),
            widths=self._widths.ctypes.data_as(_L), at=int(self.delayed))
        self._keep = (exact, edge)
        self._pp = ctypes.addressof(self._p)
        self._out = np.empty(4 + 2 * n + 1)           # the edge (ROW_WIDTH) and its total
        self._counts = np.zeros(N_COUNTS, dtype=np.int64)
        self._out_ptr, self._counts_ptr = self._out.ctypes.data, self._counts.ctypes.data
        self._chunk, self._safety = CHUNK, SAFETY
        self._fn = lib.kr_choose_at if self.delayed else lib.kr_choose

    @classmethod
    def for_planner(cls, planner):
        """The kernel of a planner with an `EdgeKernel`, no NLP edges and compiled
        steering whose ChooseParent uses the exact test (non-delayed) or the heuristic
        arrival times (delayed); else None."""
        ek = planner.edge_kernel
        if ek is None or planner.nlp is not None:
            return None
        parts = _parts(planner, planner.parent_kind, planner.bound_parent)
        lib = _library() if parts is not None else None
        return None if lib is None else cls(lib, planner, parts[0], ek, parts[1])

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
        _flush(self._counts, self._planner)

    def choose(self, x0, target, c0, tf=None):
        """(candidate index, the chosen edge as a one-row batch, 0, None), or None; the
        delayed kernel takes the candidates' arrival times ``tf``. The counts gather in C
        until `flush`."""
        x0, target, c0 = _arr(x0), _arr(target), _arr(c0)
        self._x0 = x0
        if self.delayed:
            tf = _arr(tf)
            j = self._fn(self._pp, len(x0), x0.ctypes.data, target.ctypes.data,
                         c0.ctypes.data, tf.ctypes.data, self._out_ptr, self._counts_ptr)
        else:
            j = self._fn(self._pp, len(x0), x0.ctypes.data, target.ctypes.data,
                         c0.ctypes.data, self._chunk, self._safety, self._out_ptr,
                         self._counts_ptr)
        self._x0 = None
        if j < 0:
            if j == -2:
                self.flush()
                err, self._error = self._error, None
                raise err if err is not None else RuntimeError(
                    "ChooseKernel: a generated steering function failed (or memory ran out)")
            return None
        o, n = self._out.copy(), self.n            # the chosen edge as a one-row batch
        return int(j), _Batch(o[0:1], o[1:2], o[2:3], o[3:4], o[4:4 + n].reshape(1, n),
                              o[4 + n:4 + 2 * n].reshape(1, n)), 0, None


class RewireKernel:
    """Rewire's candidates (nodes dearer than the new one; non-delayed: then the exact
    test) and their fixed-steering batch from the new node, goal row last, in one C call:
    ``kr_rewire`` (optimal arrival times, ``fixed_opt``) or, delayed, ``kr_rewire_at``
    (heuristic arrival times, ``fixed_cost``)."""

    def __init__(self, lib, planner, exact: ExactKernel | None, steer: int):
        model = planner.model
        self.delayed = exact is None
        widths = model._call.widths["fixed_cost" if self.delayed else "fixed_opt"]
        self._planner, self.n = planner, model.n
        self._widths = np.array(widths, dtype=np.int64)
        self._p = _ChooseParams(
            ex=None if exact is None else exact._pp, ep=None, steer=steer, poly=None,
            undecided=None, n=model.n, tw=model.n, nout=len(widths),
            widths=self._widths.ctypes.data_as(_L), at=int(self.delayed))
        self._keep = exact
        self._pp = ctypes.addressof(self._p)
        self._counts = np.zeros(N_COUNTS, dtype=np.int64)
        self._counts_ptr = self._counts.ctypes.data
        self._cap = 0
        self._grow(256)
        self._fn = lib.kr_rewire_at if self.delayed else lib.kr_rewire

    def _grow(self, cap):
        self._cap = cap
        self._res = np.empty(cap * int(self._widths.sum()))
        self._sel = np.empty(cap, dtype=np.int64)
        self._tf = np.empty(cap)
        self._res_ptr, self._sel_ptr = self._res.ctypes.data, self._sel.ctypes.data
        self._tf_ptr = self._tf.ctypes.data
        self._offs = np.concatenate([[0], np.cumsum(self._widths[:6]) * cap]).tolist()

    @classmethod
    def for_planner(cls, planner):
        """The kernel of a planner without NLP edges on compiled fixed steering whose
        Rewire uses the exact test (non-delayed) or the heuristic times (delayed), or None."""
        if planner.nlp is not None or not enabled():
            return None
        parts = _parts(planner, "fixed", planner.bound_rewire)
        lib = _library() if parts is not None else None
        return None if lib is None else cls(lib, planner, *parts)

    def flush(self):
        """Add the counts gathered in C since the last flush to the planner's."""
        _flush(self._counts, self._planner)

    def rewire(self, x0, start, c0, ci, j, goal, small=0, safety=0.0, dist=None, speed=1.0,
               min_tf=0.0, goal_dist=0.0):
        """(indices of the Rewire candidates among the rows of x0, their fixed-steering
        batch from ``start`` with the goal's row last when ``goal`` is not None, or None
        when there are no rows). Non-delayed: ``small``, ``safety`` as the exact test's;
        delayed: arrival times max(dist / speed, min_tf), the goal's from ``goal_dist``."""
        K = len(c0)
        if K + 1 > self._cap:
            self._grow(2 * (K + 1))
        x0, c0, start = _arr(x0), _arr(c0), _arr(start)
        g = None if goal is None else goal.ctypes.data
        if self.delayed:
            dist = _arr(dist)
            m = self._fn(self._pp, K, x0.ctypes.data, start.ctypes.data, c0.ctypes.data, ci,
                         j, dist.ctypes.data, speed, min_tf, g, goal_dist, self._sel_ptr,
                         self._res_ptr, self._cap, self._tf_ptr, self._counts_ptr)
        else:
            m = self._fn(self._pp, K, x0.ctypes.data, start.ctypes.data, c0.ctypes.data, ci,
                         j, small, safety, g, self._sel_ptr, self._res_ptr, self._cap,
                         self._counts_ptr)
        if m == -2:
            self.flush()
            raise RuntimeError("RewireKernel: the generated fixed steering failed (or memory "
                               "ran out)")
        sel = self._sel[:m].copy()
        rows = m + (goal is not None)
        if not rows:
            return sel, None
        r, o, n = self._res, self._offs, self.n
        if self.delayed:      # fixed_cost: cost, running, penalty, lam, xf, ...
            tf, o = self._tf[:rows].copy(), [None] + o
        else:
            tf = r[o[0]:o[0] + rows].copy()
        b = _Batch(tf, r[o[1]:o[1] + rows].copy(), r[o[2]:o[2] + rows].copy(),
                   r[o[3]:o[3] + rows].copy(), r[o[4]:o[4] + rows * n].reshape(rows, n).copy(),
                   r[o[5]:o[5] + rows * n].reshape(rows, n).copy())
        return sel, b


class _Batch:
    """Steering results of K rows, with the fields of `kinorrt.steering.model.SteerBatch`."""
    __slots__ = ("tf", "cost", "running", "penalty", "lam", "xf")

    def __init__(self, tf, cost, running, penalty, lam, xf):
        self.tf, self.cost, self.running, self.penalty, self.lam, self.xf = \
            tf, cost, running, penalty, lam, xf

    def __len__(self) -> int:
        return self.tf.shape[0]
