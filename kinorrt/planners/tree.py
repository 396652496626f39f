"""The planner's tree: preallocated numpy arrays (grown by doubling), no per-node objects.

Node ``i`` holds its full state, cost-to-come, parent, and the edge from its parent (running
cost, arrival time, costate at tf, steering kind, terminal penalty, and whether the edge was
solved at its optimal arrival time). Children are kept as intrusive sibling lists
(``first_child`` / ``next_sibling`` / ``prev_sibling``) so re-parenting is O(1) and a subtree
walk is iterative (no recursion limit). Invariant, checked by :meth:`Tree.max_cost_error`:
``cost[i] == cost[parent[i]] + edge_cost[i]`` for every non-root node.
"""
from __future__ import annotations

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.steering.protocol import SteerKind

KINDS = tuple(SteerKind)       # ``kind[i]`` is the code of the edge's `SteerKind`


class Tree:
    """A rooted tree of full states. The root is node 0 with cost 0 and parent -1."""

    _FLOAT1 = ("cost", "edge_cost", "tf", "penalty")
    _INT1 = ("parent", "depth", "first_child", "next_sibling", "prev_sibling")

    def __init__(self, root, capacity: int = 1024):
        root = np.asarray(root, dtype=float)
        self.dim = root.shape[0]
        cap = max(int(capacity), 2)
        self.n = 0
        self._alloc(cap)
        self.n = 1
        self.states[0] = root
        self.cost[0] = 0.0
        self.edge_cost[0] = 0.0
        self.parent[0] = -1
        self.depth[0] = 0

    # -- storage -------------------------------------------------------------------------
    def _alloc(self, cap: int):
        n = self.n
        old = {k: getattr(self, k) for k in self._FLOAT1 + self._INT1
               + ("states", "lam", "kind", "optimal")} if n else None
        self.states = np.zeros((cap, self.dim))
        self.lam = np.zeros((cap, self.dim))
        for k in self._FLOAT1:
            setattr(self, k, np.zeros(cap))
        for k in self._INT1:
            setattr(self, k, np.full(cap, -1, dtype=np.int64))
        self.kind = np.zeros(cap, dtype=np.int8)
        self.optimal = np.ones(cap, dtype=bool)
        if old:
            for k, v in old.items():
                getattr(self, k)[:n] = v[:n]
        self.cap = cap

    def __len__(self) -> int:
        return self.n

    def nbytes(self) -> int:
        """Bytes held by the node arrays (capacity, not just the used part)."""
        return sum(getattr(self, k).nbytes for k in self._FLOAT1 + self._INT1
                   + ("states", "lam", "kind", "optimal"))

    # -- mutation ------------------------------------------------------------------------
    def add(self, state, parent: int, edge_cost: float, tf: float, lam, kind: int = 0,
            penalty: float = 0.0, optimal: bool = True) -> int:
        """Append a leaf under ``parent``; returns its index."""
        i = self.room()
        self.states[i] = state
        self.lam[i] = lam
        self.parent[i] = parent
        self.edge_cost[i] = edge_cost
        self.cost[i] = self.cost[parent] + edge_cost
        self.tf[i] = tf
        self.kind[i] = kind
        self.penalty[i] = penalty
        self.optimal[i] = optimal
        self.depth[i] = self.depth[parent] + 1
        self._attach(i, parent)
        self.n = i + 1
        return i

    def room(self) -> int:
        """Room for the next node (its index, returned): the arrays doubled when full."""
        i = self.n
        if i == self.cap:
            self._alloc(2 * self.cap)
        return i

    def _attach(self, c: int, p: int):
        f = self.first_child[p]
        self.next_sibling[c] = f
        self.prev_sibling[c] = -1
        if f >= 0:
            self.prev_sibling[f] = c
        self.first_child[p] = c

    def _detach(self, c: int):
        p, nx = self.prev_sibling[c], self.next_sibling[c]
        if p >= 0:
            self.next_sibling[p] = nx
        else:
            self.first_child[self.parent[c]] = nx
        if nx >= 0:
            self.prev_sibling[nx] = p

    def set_edge(self, child: int, parent: int, edge_cost: float, tf: float, lam, kind: int,
                 penalty: float = 0.0, optimal: bool = True) -> np.ndarray:
        """Replace ``child``'s incoming edge (re-parenting if ``parent`` differs) and shift
        the cost of its whole subtree by the change. Returns the subtree's node indices
        (whose costs changed). The caller guarantees ``parent`` is not in the subtree."""
        old_parent = self.parent[child]
        if parent != old_parent:
            self._detach(child)
            self.parent[child] = parent
            self._attach(child, parent)
        self.edge_cost[child] = edge_cost
        self.tf[child] = tf
        self.lam[child] = lam
        self.kind[child] = kind
        self.penalty[child] = penalty
        self.optimal[child] = optimal
        delta = self.cost[parent] + edge_cost - self.cost[child]
        ddepth = self.depth[parent] + 1 - self.depth[child]
        sub = self.subtree(child)
        if len(sub) == 1:
            self.cost[child] += delta
            self.depth[child] += ddepth
        else:
            self.cost[sub] += delta
            if ddepth:
                self.depth[sub] += ddepth
        return sub

    def propagate(self):
        """Recompute every cost from the edge costs, level by level (root first)."""
        n = self.n
        if n <= 1:
            return
        depth = self.depth[1:n]
        order = np.argsort(depth, kind="stable") + 1
        d_sorted = depth[order - 1]
        bounds = np.flatnonzero(np.diff(d_sorted)) + 1
        for level in np.split(order, bounds):
            self.cost[level] = self.cost[self.parent[level]] + self.edge_cost[level]

    # -- queries -------------------------------------------------------------------------
    def subtree(self, i: int) -> np.ndarray:
        """Indices of ``i`` and all its descendants (preorder, iterative)."""
        first, nxt = self.first_child, self.next_sibling
        if first[i] < 0:
            return np.array([i], dtype=np.int64)
        out = [i]
        stack = [i]
        while stack:
            v = stack.pop()
            c = int(first[v])
            while c >= 0:
                out.append(c)
                if first[c] >= 0:
                    stack.append(c)
                c = int(nxt[c])
        return np.array(out, dtype=np.int64)

    def children(self, i: int) -> list[int]:
        out, c = [], int(self.first_child[i])
        while c >= 0:
            out.append(c)
            c = int(self.next_sibling[c])
        return out

    def path(self, i: int) -> list[int]:
        """Node indices from the root to ``i``."""
        out = []
        while i >= 0:
            out.append(int(i))
            i = self.parent[i]
            if len(out) > self.n:
                raise UsageError("parent", f"node {out[0]}'s parents form a cycle: expected "
                                           "a tree (set_edge to a descendant?)")
        return out[::-1]

    def max_cost_error(self) -> float:
        """Largest relative violation of cost[i] = cost[parent[i]] + edge_cost[i]."""
        n = self.n
        if n <= 1:
            return 0.0
        p = self.parent[1:n]
        want = self.cost[p] + self.edge_cost[1:n]
        got = self.cost[1:n]
        return float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))))

    def check_structure(self):
        """Raise AssertionError unless parents, children lists and depths agree."""
        n = self.n
        seen = np.zeros(n, dtype=np.int64)
        for v in range(n):
            for c in self.children(v):
                assert self.parent[c] == v, f"child {c} of {v} has parent {self.parent[c]}"
                assert self.depth[c] == self.depth[v] + 1, f"depth of {c}"
                seen[c] += 1
        assert seen[0] == 0 and np.all(seen[1:] == 1), "every non-root node is one child"
        assert len(self.subtree(0)) == n, "all nodes reachable from the root"
