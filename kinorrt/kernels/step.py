"""kino-informed's ChooseParent and Rewire with branch and bound over the tree's own arrays
(``csrc/step.c``): `StepCall` runs ``kr_step_choose`` (the grid's scored query, the
candidates branch and bound keeps gathered in C, ``kr_choose``), ``kr_step_run`` (that over
the informed samples waiting in a buffer, for as long as they add no node, and the growth of
the node the last one chose: `GrowArrays`) and ``kr_step_grow`` (the chosen node added to
the tree's arrays, `TreeArrays`, to the grid and to the node bounds; ``kr_step_rewire``: the
bound's costs ``min(cost, c* - lb_go)`` and the near states gathered in C, ``kr_rewire``;
the node's goal edge, `GoalArrays`) through the parameters, buffers and counts of a
`ChooseCall` and a `RewireCall`. The planner's side is `kinorrt.planners.fused`.
"""
from __future__ import annotations

import ctypes
import weakref

import numpy as np

from kinorrt.errors import ArtifactError
from kinorrt.kernels import layout
from kinorrt.kernels.choose import FAILED, ChooseCall, RewireCall
from kinorrt.kernels.layout import GoalParams, GrowParams, TreeParams
from kinorrt.steering.carray import address

ROOM, EMPTY, DOOMED, SMALL, NONE, CHOSEN, SCANNED, GROWN = range(len(layout.STEPS))


_NO_IDS = np.zeros(0, dtype=np.int64)
_NO_IDS.flags.writeable = False


def _dead():
    return None


class TreeArrays:
    """The `TreeParams` of a `kinorrt.planners.tree.Tree`: the addresses of its node arrays,
    taken again when they were replaced (``Tree._alloc`` replaces them all together)."""

    FIELDS = tuple(f for f, _ in TreeParams._fields_ if f != "dim")

    def __init__(self, tree):
        self.tree = tree
        self._p = TreeParams()
        self._p.dim = tree.dim
        self._ptr = ctypes.addressof(self._p)
        self._states = _dead          # (weak) the states array the addresses are of

    def address(self) -> int:
        """The address of the parameters, for the tree's current arrays."""
        t = self.tree
        if self._states() is not t.states:
            p = self._p
            for f in self.FIELDS:
                setattr(p, f, address(getattr(t, f)))
            self._states = weakref.ref(t.states)
        return self._ptr


class GoalArrays:
    """The `GoalParams` of a `kinorrt.planners.goal.GoalEdges`: its goal, region rule and
    codes, and the addresses of its per-node arrays, taken again when they were replaced
    (``GoalEdges._alloc`` replaces them all together). ``connect``: kr_step_grow sets the
    new node's goal edge (FIXED mode). A goal ball is left to `GoalEdges.needs_edge`
    (`region`)."""

    FIELDS = ("cost", "pen", "tf", "lam", "xf", "kind", "status", "opt")

    def __init__(self, goal, connect: bool, codes):
        self.goal = goal
        self._p = p = GoalParams()
        self._state = np.ascontiguousarray(goal.state, dtype=float)
        self._tol = np.ascontiguousarray(goal.tol, dtype=float)
        p.state, p.tol = self._state.ctypes.data, self._tol.ctypes.data
        self.ball = bool(goal._ball)
        p.region = 1 if goal.region and not self.ball else 0
        p.connect = int(connect)
        p.fixed_code, p.no_edge, p.unknown, p.valid, p.invalid = codes
        self._ptr = ctypes.addressof(p)
        self._cost = _dead

    def region(self, x) -> None:
        """With a goal ball: whether a node at x lies in the region, decided here
        (`GoalEdges.needs_edge`) for the next call."""
        self._p.region = 0 if self.goal.needs_edge(x) else 2

    def address(self) -> int:
        """The address of the parameters, for the goal's current arrays."""
        g = self.goal
        if self._cost() is not g.cost:
            p = self._p
            for f in self.FIELDS:
                setattr(p, f, address(getattr(g, f)))
            self._cost = weakref.ref(g.cost)
        return self._ptr


class GrowArrays:
    """The `GrowParams` with which ``kr_step_run`` grows the node it chose in the same call
    (`StepCall.run`): the tree, goal and Rewire kernel of ``call``, the parent ``kind``,
    ``small`` and ``safety`` fixed; node i, insert and the bound arrays per run."""

    def __init__(self, call: "StepCall", tree: TreeArrays, goal: GoalArrays, kind: int,
                 small: int, safety: float):
        self.call, self.tree, self.goal = call, tree, goal
        self._p = p = GrowParams()
        r = call.r
        p.cp, p.counts, p.kind, p.small, p.safety = r._pp, r.counts.ptr, kind, small, safety
        self.info = np.zeros(3, dtype=np.int64)
        p.info = self.info.ctypes.data
        self._ptr = ctypes.addressof(p)
        self._cap = -1
        self._arrays = [_dead, _dead]       # (weak) gobuf, go

    def address(self, i: int, insert: bool, gobuf, go) -> int:
        """The parameters for node i (listed in its grid cell when ``insert``), the lb_go
        of the waiting samples ``gobuf`` and of the nodes ``go`` (room for i)."""
        p, r = self._p, self.call.r
        if r._cap != self._cap:
            self._cap = p.cap = r._cap
            p.sel, p.res = r._sel_ptr, r._res_ptr
        if self._arrays[0]() is not gobuf:
            self._arrays[0], p.gobuf = weakref.ref(gobuf), address(gobuf)
        if self._arrays[1]() is not go:
            self._arrays[1], p.go = weakref.ref(go), address(go)
        p.tp, p.gl = self.tree.address(), self.goal.address()
        p.i, p.insert = i, insert
        return self._ptr

    def grown(self):
        """(`StepCall._rewired`'s outputs, whether the goal row is there) of the node
        grown."""
        m = self._p.m
        if m == FAILED:
            self.call._rewired(m, False, self.info)      # raises
        cut, nan, needs = self.info.tolist()
        return (self.call.r._sel[:m].copy() if m else _NO_IDS, m + needs, cut, nan), \
            bool(needs)


class StepCall:
    """``kr_step_choose`` / ``kr_step_run`` / ``kr_step_grow`` with the parameters of
    ``choose`` (a non-delayed `ChooseCall`) and ``rewire`` (a non-delayed `RewireCall`);
    ``sampled``: the sampled components of a state, ``step``: Shrink's step (when no node
    lies within the radius, the nearest one within step is the one candidate; 0: never)."""

    def __init__(self, lib, choose: ChooseCall, rewire: RewireCall, sampled, step: float):
        if choose.delayed or rewire.delayed:
            raise ArtifactError("StepCall: the delayed kernels have no step")
        self.c, self.r = choose, rewire
        self._sel = np.array(sampled, dtype=np.int64)    # the sampled components of a state
        self._sel_ptr, self.step = address(self._sel), float(step)
        self._choose = lib.kr_step_choose
        self._run, self._grow_fn = lib.kr_step_run, lib.kr_step_grow
        self._info = np.zeros(9, dtype=np.int64)
        self._cut = np.zeros(1, dtype=np.int64)
        self._info_ptr, self._cut_ptr = address(self._info), address(self._cut)
        self._arrays = [_dead] * 5      # states, cost, go, Z, lb (weak) and their addresses
        self._ptrs = [0] * 5

    def _address(self, k: int, a) -> int:
        """The address of ``a``, kept with a weak reference to it (an array the planner
        replaced, when it grew, is freed at once, as without the kernels)."""
        if self._arrays[k]() is not a:
            self._arrays[k], self._ptrs[k] = weakref.ref(a), address(a)
        return self._ptrs[k]

    def _choose_failed(self):
        """Raise what made ``kr_step_choose`` / ``kr_step_run`` fail: the steering's own
        error when it left one, else an ArtifactError."""
        c = self.c
        err, c._error = c._error, None
        raise err if err is not None else ArtifactError(
            "ChooseParent step kernel: a generated steering function failed (or memory "
            "ran out)")

    def choose(self, grid_params: int, states, cost, small: int, chunk: int,
               safety: float, rows):
        """(outcome, m, h, j): the outcome of ``kr_step_choose`` (ROOM ... CHOSEN), the
        near ids' count m, the kept count h and the chosen position j (CHOSEN: the edge in
        ``self.c._out`` as `ChooseCall.choose`'s). ``states`` (C-contiguous, (cap, n)) and
        ``cost``: the tree's arrays; ``rows[k]``: the state of the k-th kept candidate (for
        the edges kr_edge leaves undecided)."""
        c = self.c
        c._x0 = rows
        try:
            code = self._choose(grid_params, c._pp, self._address(0, states),
                                self._address(1, cost), small, chunk, safety, self._sel_ptr,
                                self.step, c._out_ptr, c.counts.ptr, self._info_ptr)
        finally:
            c._x0 = None
        if code == FAILED:
            self._choose_failed()
        m, h, j = self._info[:3].tolist()
        return code, m, h, j

    def run(self, grid_params: int, states, cost, small: int, chunk: int, safety: float,
            rows, Z, lb, start: int, best: float, limit: int, grow=None):
        """(outcome, [m, h, j, k, iterations, rejected, idle, cut, none]) of
        ``kr_step_run`` over the samples ``Z[start:]`` (C-contiguous) with their lower
        bounds ``lb`` (see ``csrc/step.c``); ``grow``: a `GrowArrays` address (GROWN: the
        node chosen was grown, `GrowArrays.grown`) or None."""
        c = self.c
        c._x0 = rows
        arrays = self._arrays
        if arrays[0]() is not states or arrays[1]() is not cost:
            self._address(0, states), self._address(1, cost)
        if arrays[3]() is not Z or arrays[4]() is not lb:
            self._address(3, Z), self._address(4, lb)
        ptrs = self._ptrs
        try:
            code = self._run(grid_params, c._pp, ptrs[0], ptrs[1], small, chunk, safety,
                             self._sel_ptr, self.step, c._out_ptr, c.counts.ptr, ptrs[3],
                             ptrs[4], start, len(lb), best, limit, self._info_ptr, grow)
        finally:
            c._x0 = None
        if code == FAILED:
            self._choose_failed()
        return code, self._info.tolist()

    def grow(self, tree: TreeArrays, grid_params: int, goal: GoalArrays, edge_ptr: int,
             i: int, j: int, kind: int, go_i: float, go, insert: bool, K: int, best: float,
             small: int, safety: float):
        """``kr_step_grow``: node i (the tree's next, with room for it in the tree, the
        grid, the goal edges and ``go``) added under near id j of the last grid query (K
        ids) with the edge at ``edge_ptr`` (as ``ChooseCall``'s out), its sampled part the
        query point (listed in its cell when ``insert``), ``go[i] = go_i``; Rewire
        (``kr_step_rewire``: branch and bound, ``kr_rewire``) with the goal row when the
        node needs a goal edge; the node's goal edge
        set when ``goal`` connects. (`_rewired`'s outputs, whether the goal row is
        there.)"""
        r = self.r
        if K + 1 > r._cap:
            r._grow(2 * (K + 1))
        m = self._grow_fn(tree.address(), grid_params, r._pp, goal.address(), edge_ptr, i, j,
                          kind, go_i, self._address(2, go), insert, K, best, small, safety,
                          r._sel_ptr, r._res_ptr, r._cap, r.counts.ptr, self._info_ptr)
        needs = bool(self._info[2])
        return self._rewired(m, needs, self._info), needs

    def _rewired(self, m: int, goal: bool, info):
        """(ids of the Rewire candidates selected, the number of batch rows -- the goal's
        last when ``goal`` --, the candidates branch and bound cut, the rows with a NaN
        cost) after ``kr_step_rewire`` returned m with its ``info``; the rows: `batch`."""
        if m == FAILED:
            raise ArtifactError("Rewire step kernel: the generated fixed steering failed (or "
                                "memory ran out)")
        cut, nan = info[:2].tolist()
        return self.r._sel[:m].copy() if m else _NO_IDS, m + goal, cut, nan

    def batch(self, rows: int):
        """The last Rewire batch's ``rows`` rows (tf, cost, running, penalty, lam, xf):
        views of the kernel's buffers, valid until its next call."""
        r = self.r
        res, o, n = r._res, r._offs, r.n
        return (res[o[0]:o[0] + rows], res[o[1]:o[1] + rows], res[o[2]:o[2] + rows],
                res[o[3]:o[3] + rows], res[o[4]:o[4] + rows * n].reshape(rows, n),
                res[o[5]:o[5] + rows * n].reshape(rows, n))
