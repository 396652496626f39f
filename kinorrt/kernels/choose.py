"""ChooseParent and Rewire in single C calls over plain arrays (``csrc/choose.c``,
``csrc/rewire.c``): `ChooseCall` (``kr_choose`` / ``kr_choose_at``) and `RewireCall`
(``kr_rewire`` / ``kr_rewire_at``). They steer through a model's compiled ``kr_batch_*``
(an address and its output widths), test with an `ExactKernel` (None: the delayed variants,
at given arrival times) and check edges with an `EdgeKernel`, and gather their `Counts` in
C. The planner's side (which kernel applies, its counters) is `kinorrt.planners.kernels`.
"""
from __future__ import annotations

import ctypes

import numpy as np

from kinorrt.errors import ArtifactError
from kinorrt.kernels import layout
from kinorrt.kernels.build import arr
from kinorrt.kernels.edge import EdgeKernel
from kinorrt.kernels.exact import ExactKernel
from kinorrt.steering.carray import address

_EDGE_CB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_longlong, layout._D, ctypes.c_double)
FAILED = -2                 # a kernel's result when a called function or memory failed


class Counts:
    """The counts (`kinorrt.kernels.layout.COUNTS`) a kernel adds to in C."""

    def __init__(self):
        self.array = np.zeros(len(layout.COUNTS), dtype=np.int64)
        self.ptr = self.array.ctypes.data

    def take(self) -> dict:
        """The counts by name since the last take; zeroes them."""
        out = dict(zip(layout.COUNTS, self.array.tolist()))
        self.array[:] = 0
        return out


def _params(exact, edge, steer, undecided, n, tw, widths):
    return layout.ChooseParams(
        ex=None if exact is None else exact.address, ep=None if edge is None else edge.address,
        steer=steer, poly=None if edge is None else edge.poly, undecided=undecided, n=n,
        tw=tw, nout=len(widths), widths=widths.ctypes.data_as(layout._L),
        at=int(exact is None))


class ChooseCall:
    """ChooseParent in one C call: candidates ``x0`` (K, n) to ``target`` (tw,) with
    costs-to-come ``c0``, steered by ``steer`` (``<kind>_opt``, or with ``exact`` None
    ``<kind>_cost`` at given arrival times) and checked by ``edge``; ``undecided(x0_row,
    lam, tf) -> bool`` decides the edges kr_edge leaves open (an exception it raises is
    re-raised by the call)."""

    def __init__(self, lib, exact: ExactKernel | None, edge: EdgeKernel, steer: int,
                 widths, n: int, tw: int, undecided):
        self.delayed = exact is None
        self.n = n
        self._widths = np.array(widths, dtype=np.int64)
        self._check, self._error, self._x0 = undecided, None, None
        self._cb = _EDGE_CB(self._undecided)
        self._p = _params(exact, edge, steer, ctypes.cast(self._cb, ctypes.c_void_p).value,
                          n, tw, self._widths)
        self._keep = (exact, edge)
        self._pp = ctypes.addressof(self._p)
        self._out = np.empty(layout.ROW_WIDTH0 + 2 * n + 1)     # the edge and its total
        self.counts = Counts()
        self._out_ptr = self._out.ctypes.data
        self._fn = lib.kr_choose_at if self.delayed else lib.kr_choose

    def _undecided(self, row, lam, tf):
        try:
            x0 = self._x0[row]
            lam = np.ctypeslib.as_array(lam, (self.n,)).copy()
            return int(bool(self._check(x0, lam, tf)))
        except BaseException as e:      # re-raised in choose: nothing may escape into C
            self._error = e
            return -1

    def choose(self, x0, target, c0, chunk=0, safety=0.0, tf=None):
        """(candidate index, the chosen edge: tf, cost, running, penalty, lam (n), xf (n),
        total) or None. Non-delayed: steering batches of ``chunk``, 2 ``chunk``, ... and the
        exact test widened by ``safety``; delayed: the arrival times ``tf``."""
        x0, target, c0 = arr(x0), arr(target), arr(c0)
        self._x0 = x0
        if self.delayed:
            tf = arr(tf)
            j = self._fn(self._pp, len(x0), address(x0), address(target), address(c0),
                         address(tf), self._out_ptr, self.counts.ptr)
        else:
            j = self._fn(self._pp, len(x0), address(x0), address(target), address(c0),
                         chunk, safety, self._out_ptr, self.counts.ptr)
        self._x0 = None
        if j < 0:
            if j == FAILED:
                err, self._error = self._error, None
                raise err if err is not None else ArtifactError(
                    "ChooseParent kernel: a generated steering function failed (or memory "
                    "ran out)")
            return None
        return int(j), self._out.copy()


class RewireCall:
    """Rewire's candidates (rows of ``x0`` dearer than the new node; with ``exact``: then
    the exact test) and their fixed-steering batch from the new node, goal row last, in
    one C call: ``steer`` is ``fixed_opt`` (optimal arrival times) or, with ``exact`` None,
    ``fixed_cost`` (heuristic arrival times)."""

    def __init__(self, lib, exact: ExactKernel | None, steer: int, widths, n: int):
        self.delayed = exact is None
        self.n = n
        self._widths = np.array(widths, dtype=np.int64)
        self._p = _params(exact, None, steer, None, n, n, self._widths)
        self._keep = exact
        self._pp = ctypes.addressof(self._p)
        self.counts = Counts()
        self._cap = 0
        self._grow(256)
        self._fn = lib.kr_rewire_at if self.delayed else lib.kr_rewire
        self._goal, self._goal_ptr = None, None   # the last goal state and its address

    def _grow(self, cap):
        self._cap = cap
        self._res = np.empty(cap * int(self._widths.sum()))
        self._sel = np.empty(cap, dtype=np.int64)
        self._tf = np.empty(cap)
        self._res_ptr, self._sel_ptr = self._res.ctypes.data, self._sel.ctypes.data
        self._tf_ptr = self._tf.ctypes.data
        self._offs = np.concatenate([[0], np.cumsum(self._widths[:6]) * cap]).tolist()

    def rewire(self, x0, start, c0, ci, j, goal, small=0, safety=0.0, dist=None, speed=1.0,
               min_tf=0.0, goal_dist=0.0):
        """(indices of the candidates among the rows of x0, their outputs (tf, cost,
        running, penalty, lam, xf) with the goal's row last when ``goal`` is not None, or
        None when there are no rows). Non-delayed: ``small``, ``safety`` as the exact
        test's; delayed: arrival times max(dist / speed, min_tf), the goal's from
        ``goal_dist``."""
        K = len(c0)
        if K + 1 > self._cap:
            self._grow(2 * (K + 1))
        x0, c0, start = arr(x0), arr(c0), arr(start)
        if goal is None:
            g = None
        elif goal is self._goal:     # the same array (the planner's goal state, read-only:
            g = self._goal_ptr       # its address through the slow route), held here
        else:
            self._goal, self._goal_ptr = goal, address(goal)
            g = self._goal_ptr
        if self.delayed:
            dist = arr(dist)
            m = self._fn(self._pp, K, address(x0), address(start), address(c0), ci,
                         j, address(dist), speed, min_tf, g, goal_dist, self._sel_ptr,
                         self._res_ptr, self._cap, self._tf_ptr, self.counts.ptr)
        else:
            m = self._fn(self._pp, K, address(x0), address(start), address(c0), ci,
                         j, small, safety, g, self._sel_ptr, self._res_ptr, self._cap,
                         self.counts.ptr)
        if m == FAILED:
            raise ArtifactError("Rewire kernel: the generated fixed steering failed (or memory "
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
        return sel, (tf, r[o[1]:o[1] + rows].copy(), r[o[2]:o[2] + rows].copy(),
                     r[o[3]:o[3] + rows].copy(),
                     r[o[4]:o[4] + rows * n].reshape(rows, n).copy(),
                     r[o[5]:o[5] + rows * n].reshape(rows, n).copy())
