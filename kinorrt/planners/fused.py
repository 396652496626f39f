"""The converging planner's iteration with fewer Python steps: once a solution exists, Near
with branch and bound, the gathering of the kept candidates and ChooseParent run in one C
call (``kr_step_choose``), over the informed samples waiting in the buffer for as long as
their iterations add no node (``kr_step_run``), and the chosen node is grown in the same
call (``kr_step_grow``: the node added to the tree's arrays, the grid and the node bounds;
Rewire's branch and bound, the gathering of the near states and Rewire's selection and
steering, ``kr_step_rewire``; the node's goal edge in FIXED goal mode); `kinorrt.kernels.step`.

`FusedStep` stands for `kinorrt.world.grid.GridIndex.within_hopeful`, the fancy indexing of
the tree's states and costs, `kinorrt.planners.informed.BoundedChoose` over
`kinorrt.planners.connect.ExactChoose`'s kernel, `Tree.add`, `GridIndex.add`,
`NodeBounds.added`, `BoundedRewire` over `KernelRewire` and `Connect`'s goal edge: the same
candidates in the same order reach the same kernels (``kr_choose``, ``kr_rewire``) and the
same values the same arrays, so the tree, the costs and the counts are those of the path it
replaces (tested). It applies to ``kino-informed`` with the compiled kernels and the C grid;
the numpy twin is that path itself (``KINORRT_KERNELS=0``, or ``Planner.fused = False``).
Up to SMALL kept candidates go back to the Python path (its untested batch), and the parent
it chooses is grown by ``kr_step_grow`` (`FusedStep.grow_from`). Connect's rewires (a few
nodes per hundred iterations) and the offer of the node as the best solution stay in Python.
"""
from __future__ import annotations

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.kernels.step import CHOSEN, DOOMED, EMPTY, NONE, ROOM, SCANNED, \
    GROWN, SMALL as SMALL_BATCH, GoalArrays, GrowArrays, StepCall, TreeArrays
from kinorrt.planners.connect import CHUNK, SMALL, Connect, ExactChoose, KernelRewire
from kinorrt.planners.edges import ClosedFormEdges
from kinorrt.planners.goal import INVALID, NO_EDGE, UNKNOWN, VALID
from kinorrt.planners.counts import Count
from kinorrt.planners.exact import SAFETY
from kinorrt.planners.informed import BoundedChoose, BoundedRewire, InformedSpace
from kinorrt.planners.kernels import _Batch
from kinorrt.planners.parts import RewireRows
from kinorrt.steering.protocol import KIND_CODE, SteerKind

_EMPTY = np.zeros(0, dtype=np.int64)


class FusedStep:
    """ChooseParent and Rewire of ``kino-informed`` in one C call each (see the module doc);
    `build` returns None where it does not apply."""

    def __init__(self, call: StepCall, tree, index, goal, nodes, counts: dict, kind, n: int,
                 space, connect, anytime):
        self.call, self.tree, self.index, self.goal = call, tree, index, goal
        self.nodes, self.counts, self.n = nodes, counts, n
        self.space, self.connect, self.anytime = space, connect, anytime
        self.kind_code = KIND_CODE[kind]
        self.out = call.c._out
        self._rows = _KeptRows(tree, index)
        self._tree = TreeArrays(tree)
        self._edge = call.c._out_ptr
        # FIXED goal mode and the closed-form solver: Connect's goal edge is set in C
        self._connect_here = goal.mode is SteerKind.FIXED and type(connect) is Connect and \
            connect.solver is connect.edges and type(connect.edges) is ClosedFormEdges
        self.edges = connect.edges
        self._goal = GoalArrays(goal, self._connect_here, (goal._fixed_code, NO_EDGE,
                                                           UNKNOWN, VALID, INVALID))
        # kr_step_run grows the node it chose, unless a goal ball leaves the region to Python
        self._grow = None if self._goal.ball else \
            GrowArrays(call, self._tree, self._goal, self.kind_code, SMALL, SAFETY)

    @classmethod
    def build(cls, planner) -> "FusedStep | None":
        """The fused step of ``planner`` (a `kinorrt.planners.core.Planner`) when it is
        ``kino-informed`` with the ChooseParent and Rewire kernels, the exact test, the C
        grid and optimal arrival times; else None."""
        ch, rw, ck, rk = planner.chooser, planner.rewirer, planner.choose_kernel, \
            planner.rewire_kernel
        lib = getattr(planner.index, "_lib", None)
        if not (isinstance(ch, BoundedChoose) and isinstance(ch.inner, ExactChoose) and
                ch.inner.kernel is ck and ck is not None and not ck.delayed and
                isinstance(rw, BoundedRewire) and isinstance(rw.inner, KernelRewire) and
                rw.inner.kernel is rk and rk is not None and not rk.delayed and
                planner.arrival.optimal and lib is not None and
                hasattr(planner.index, "scored_query") and
                isinstance(planner.space, InformedSpace) and planner.nlp is None and
                planner.solver is planner.edges and ck._chunk == CHUNK and
                ck._safety == SAFETY):
            return None
        return cls(StepCall(lib, ck._call, rk._call, planner.sampled, planner.step),
                   planner.tree, planner.index,
                   planner.goal, planner.anytime.nodes, planner.counts, planner.parent_kind,
                   planner.model.n, planner.space, planner.connect, planner.anytime)

    def choose(self, z, radius: float, best: float):
        """(outcome, near ids, kept positions or the chosen position): DOOMED and NONE
        (counted: the iteration adds no node), EMPTY (no near node), SMALL (the near ids
        and the kept positions, for the Python path), CHOSEN (the near ids and the
        parent's position; the edge in ``self.out``)."""
        tree, index = self.tree, self.index
        pp = index.scored_query(z, radius, tree.cost, self.nodes.go, best)
        while True:
            code, m, h, j = self.call.choose(pp, tree.states, tree.cost, SMALL, CHUNK, SAFETY,
                                             self._rows)
            if code != ROOM:
                break
            index.grow_answer(m)
        counts = self.counts
        if code == DOOMED:
            counts[Count.BNB_PRUNED] += m
            counts[Count.NO_PARENT] += 1
            return code, None, None
        if code == NONE:
            counts[Count.BNB_PRUNED] += m - h
            counts[Count.NO_PARENT] += 1
            return code, None, None
        return (code, *self._answer(code, m, h, j))

    def run(self, wait, radius: float, best: float, limit: int):
        """``kr_step_run`` over the informed samples waiting in ``space``'s buffer, for at
        most ``limit`` iterations: (iterations run, None) when all of them added no node
        (counted) or when the sample that ended the run was CHOSEN and grown in the same
        call (the rest of its iteration run here: `_grown`), else (iterations, (z, outcome,
        near ids, kept positions)) for the sample z that ended the run with EMPTY or SMALL,
        or (z, CHOSEN, K, j) as `choose`'s. ``wait``: `InformedSpace.waiting`'s buffer."""
        Z, lb, start = wait
        space = self.space
        tree, index = self.tree, self.index
        nodes = self.nodes
        pp = index.scored_query(None, radius, tree.cost, nodes.go, best)  # q: set in C
        i, listed, gw = self._room()
        if gw is not None:
            gw = gw.address(i, listed, space._go, nodes.go)
        done = None
        while True:
            code, info = self.call.run(pp, tree.states, tree.cost, SMALL, CHUNK, SAFETY,
                                       self._rows, Z, lb, start, best, limit, gw)
            if code != ROOM:
                break
            # the iterations before sample info[3] ran and added no node (their kernel
            # counts are in): resume at that sample, with their own counts kept
            done = info[4:] if done is None else [a + b for a, b in zip(done, info[4:])]
            start, limit = info[3], limit - info[4]
            index.grow_answer(info[0])
        if done is not None:
            info[4:] = [a + b for a, b in zip(done, info[4:])]
        m, h, j, k, its, rejected, idle, cut, none = info
        counts = self.counts
        if idle:
            counts[Count.BNB_PRUNED] += cut
            counts[Count.NO_PARENT] += idle
        if code == SCANNED:
            space.passed(k, rejected)
            return its, None
        z = space.took(k, rejected)
        if code == GROWN:
            counts[Count.BNB_PRUNED] += m - h
            self._grown(z, i, listed, *self._grow.grown())
            return its, None
        return its, (z, code, *self._answer(code, m, h, j))

    def _room(self):
        """Room for the next node i in the tree, the goal edges, the grid and the node
        bounds: (i, whether the grid lists it, the `GrowArrays` when kr_step_run can grow
        it, else None)."""
        tree, goal, index = self.tree, self.goal, self.index
        i = tree.room()
        if goal.cap < tree.cap:
            goal.grow(tree.cap)
        if index._n != i:
            raise UsageError("index", f"holds {index._n} points for tree node {i}; expected "
                                      "the grid to number its points as the tree")
        listed = index.room()
        self.nodes.room(i)
        return i, listed, self._grow

    def _answer(self, code, m: int, h: int, j: int):
        """(near ids, kept positions) of an EMPTY or SMALL outcome over m near ids, h of
        them kept; (m, the chosen position) of a CHOSEN one (branch and bound's cut
        counted; the near ids stay in the grid's answer buffer for `grow`)."""
        if code == EMPTY:
            return _EMPTY, _EMPTY
        if code == SMALL_BATCH:
            return self.index.answer(m, h)
        self.counts[Count.BNB_PRUNED] += m - h
        return m, j

    def grow(self, z, K: int, j: int) -> None:
        """The rest of an iteration whose parent `choose` or `run` chose (at position j of
        the K near ids of the last grid query; z the sample queried):
        `kinorrt.planners.core.Planner._search`'s steps after ChooseParent, with the node's
        addition (the tree, the grid, its ``lb_go``), Rewire's selection and batch
        (`BoundedRewire` over `KernelRewire`, counted) and, in FIXED goal mode, the node's
        goal edge in one C call (``kr_step_grow``); then `Connect`'s rewires and the
        node's offer as the best solution."""
        i, listed, _ = self._room()
        nodes, ga, n = self.nodes, self._goal, self.n
        if ga.ball:
            ga.region(self.out[4 + n:4 + 2 * n])
        self._grown(z, i, listed, *self.call.grow(
            self._tree, self.index._pp, ga, self._edge, i, j, self.kind_code, nodes.of(z),
            nodes.go, listed, K, self.goal.best_cost, SMALL, SAFETY))

    def grow_from(self, z, K: int, j: int, b, q: int) -> None:
        """`grow` of the parent that the Python path chose among the K near ids of the last
        grid query (the SMALL batch ``b``, its row q at position j): its edge written to
        the chosen edge's buffer (tf, cost, running, penalty, lam, xf) first."""
        o, n = self.out, self.n
        o[0], o[1], o[2], o[3] = b.tf[q], b.cost[q], b.running[q], b.penalty[q]
        o[4:4 + n] = b.lam[q]
        o[4 + n:4 + 2 * n] = b.xf[q]
        self.grow(z, K, j)

    def _grown(self, z, i: int, listed: bool, rewired, fixed_goal: bool) -> None:
        """The rest of the iteration of node i, grown by ``kr_step_grow`` (its Rewire
        outputs ``rewired`` and whether the goal row is there): the counts of the tree and
        the grid, the counts, `Connect`'s rewires and the node's offer as the best."""
        others, rows, cut, nan = rewired
        tree, goal = self.tree, self.goal
        tree.n = i + 1
        self.index.added(listed)
        counts = self.counts
        counts[Count.BNB_REWIRE] += cut
        if nan:
            counts[Count.NAN_COSTS] += nan
        if self._connect_here:
            k = len(others)
            if k:      # Connect's rewires (the costs of ``others`` from the tree)
                self.edges.rewire(goal, i, tree.states[i], others, None,
                                  _Batch(*self.call.batch(rows)), k, None, True)
            goal.offer_one(i)
        else:
            self.connect(i, tree.states[i], z, others, None, None, None,
                         RewireRows(None, _Batch(*self.call.batch(rows)) if rows else None,
                                    fixed_goal, True))
        self.anytime.iteration_end()


class _KeptRows:
    """The states of the kept candidates of the current ``kr_step_choose``, by their row in
    its batch (k: the k-th kept near id), for the edge checks called back from C."""

    def __init__(self, tree, index):
        self.tree, self.index = tree, index

    def __getitem__(self, k: int):
        index = self.index
        return self.tree.states[int(index._out[index._pos[k]])]
