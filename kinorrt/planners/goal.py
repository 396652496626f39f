"""Goal connections of the planners' tree nodes, and the best solution.

Every new node tries to reach the goal (`GoalEdges.connect` stores the edge); an edge is
collision-checked lazily, only when it could improve the best solution (now, or later when
a rewire or a delayed update lowers the node's cost). The best solution is
``min_i cost[i] + goal_cost[i]`` over nodes with a valid goal edge; node costs only ever
decrease, so `offer` on the nodes whose cost changed keeps it exact.

Goal rule (``mode``, a `SteerKind`): FIXED -- fixed-final-state steering to the goal state
(the goal's free-able components all have tolerance 0, or the planner is Kinodynamic RRT*);
PFF -- PFF steering to the goal's sampled part, accepted when the reached free state lies
within the goal tolerance (always, for infinite tolerances), else the fixed edge to the goal
state. A node that already lies in the goal region is a solution with no extra edge (kind
-1).
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.planners.parts import GoalEdge
from kinorrt.steering.protocol import SteerKind

UNKNOWN, VALID, INVALID = 0, 1, -1
NO_EDGE = -1


class GoalEdges:
    """Per-node goal edges in preallocated arrays, grown with the tree.

    Collaborators: the planner's ``tree`` (costs-to-come), the edge ``solver`` that checks a
    goal edge (``solver.goal_valid(goal, i)``; with NLP edges it may replace the edge's
    cost) and ``on_improved()``, called when the best solution improves."""

    def __init__(self, tree, goal, model, mode: SteerKind, pff_kind: SteerKind, solver=None,
                 on_improved=None):
        self.tree, self.solver = tree, solver
        self.on_improved = on_improved if on_improved is not None else _nothing
        self.state = np.asarray(goal.state, dtype=float)
        self.tol = np.asarray(goal.tolerance, dtype=float)
        self.z = self.state[np.asarray(model.sampled)]
        self.free = np.asarray(model.free, dtype=np.int64)
        self.mode = mode
        self.pff_kind = pff_kind
        self._pff_code, self._fixed_code = pff_kind.code, SteerKind.FIXED.code
        self.free_tol = self.tol[self.free]
        self.free_unbounded = bool(np.all(np.isinf(self.free_tol)))
        sampled = np.asarray(model.sampled)
        # nodes can land inside the region only if it has volume in the sampled subspace
        self.region = bool(np.all(self.tol[sampled] > 0))
        self._state_list, self._tol_list = self.state.tolist(), self.tol.tolist()
        self._ball = [(i, self._state_list[i]) for i in goal.ball]
        self._r2 = float(goal.radius) ** 2
        self._free_state = self.state[self.free]
        self.best_cost = math.inf
        self.best_node = -1
        self.checks = 0
        self._alloc(0, tree.cap)

    def grow(self, cap: int) -> None:
        """Room for ``cap`` nodes (the tree's capacity), keeping the current rows."""
        if self.cap < cap:
            self._alloc(min(self.tree.n, self.cap), cap)

    def _alloc(self, n: int, cap: int):
        dim = self.state.shape[0]
        new = dict(cost=np.full(cap, math.inf), tf=np.zeros(cap), pen=np.zeros(cap),
                   lam=np.zeros((cap, dim)), xf=np.zeros((cap, dim)),
                   kind=np.full(cap, NO_EDGE, dtype=np.int8),
                   status=np.full(cap, INVALID, dtype=np.int8), opt=np.ones(cap, dtype=bool))
        for k, v in new.items():
            if n:
                v[:n] = getattr(self, k)[:n]
            setattr(self, k, v)
        self.cap = cap

    def in_region(self, x) -> bool:
        """|x - goal| <= tolerance componentwise and inside the goal ball when there is one
        (plain floats: x is a short vector)."""
        xs = x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
        for a, g, t in zip(xs, self._state_list, self._tol_list):
            if not abs(a - g) <= t:
                return False
        return not self._ball or sum((xs[i] - g) ** 2 for i, g in self._ball) <= self._r2

    def needs_edge(self, x) -> bool:
        """Whether a node at x needs an edge to the goal (it does not lie in the region)."""
        return not self.region or not self.in_region(x)

    def distance(self, z) -> float:
        """Euclidean distance from a sampled part z to the goal's (over avg_speed: the
        delayed variants' heuristic arrival time of a goal edge)."""
        return math.sqrt(float(np.sum((z - self.z) ** 2)))

    def pick(self, pff, kp: int, fixed, k: int):
        """Choose row kp of the PFF batch if its free state is within tolerance, else row k
        of the fixed batch, as a `GoalEdge`."""
        if pff is not None and math.isfinite(pff.cost[kp]):
            xf = pff.xf[kp]
            if self.free_unbounded or np.all(np.abs(xf[self.free] - self._free_state)
                                             <= self.free_tol):
                return GoalEdge(float(pff.running[kp]), float(pff.penalty[kp]),
                                float(pff.tf[kp]), pff.lam[kp], xf, self._pff_code)
        return GoalEdge(float(fixed.running[k]), 0.0, float(fixed.tf[k]), fixed.lam[k],
                        self.state, self._fixed_code)

    def set(self, i: int, edge: GoalEdge, optimal: bool):
        if i >= self.cap:
            self._alloc(i, max(2 * self.cap, i + 1))
        cost, pen, tf, lam, xf, kind = edge
        if not math.isfinite(cost) or not tf > 0:
            self.cost[i], self.status[i] = math.inf, INVALID
            return
        self.cost[i], self.pen[i], self.tf[i] = cost, pen, tf
        self.lam[i], self.xf[i], self.kind[i] = lam, xf, kind
        self.status[i], self.opt[i] = UNKNOWN, optimal

    def set_reached(self, i: int):
        """Node i lies in the goal region: a solution with no extra edge."""
        if i >= self.cap:
            self._alloc(i, max(2 * self.cap, i + 1))
        self.cost[i], self.pen[i], self.tf[i], self.kind[i] = 0.0, 0.0, 0.0, NO_EDGE
        self.status[i], self.opt[i] = VALID, True

    def validate(self, i: int) -> bool:
        """Whether node i's goal edge is valid (checked once, on first use)."""
        st = self.status[i]
        if st == UNKNOWN:
            self.checks += 1
            ok = self.solver.goal_valid(self, i)     # with NLP, may replace the edge's cost
            self.status[i] = st = VALID if ok else INVALID
        return st == VALID

    def offer_one(self, i: int):
        """Node i just got its goal edge, or its cost dropped."""
        cost = self.tree.cost
        tot = cost[i] + self.cost[i]
        if tot < self.best_cost and self.validate(i):
            tot = cost[i] + self.cost[i]
            if tot < self.best_cost:
                self.best_cost, self.best_node = float(tot), int(i)
                self.on_improved()

    def offer(self, nodes: np.ndarray):
        """Nodes whose cost dropped: the best may now pass through one of them."""
        if len(nodes) == 1:
            return self.offer_one(int(nodes[0]))
        tot = self.tree.cost[nodes] + self.cost[nodes]
        sel = (tot < self.best_cost).nonzero()[0]
        if len(sel) == 0:
            return
        for k in sel[np.argsort(tot[sel], kind="stable")].tolist():
            i = int(nodes[k])
            if self.validate(i):
                t = float(self.tree.cost[i] + self.cost[i])   # NLP may have changed it
                if t < self.best_cost:
                    self.best_cost, self.best_node = t, i
                    self.on_improved()
                    return

    def recompute(self):
        """Rescan every node (after a delayed update changed many costs)."""
        n = self.tree.n
        self.offer(np.arange(n, dtype=np.int64))


def _nothing() -> None:
    pass
