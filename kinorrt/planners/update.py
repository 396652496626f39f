"""The delayed, intermittent arrival-time update (paper section IV-A, "KinoD-RRT*").

Every edge grown at the heuristic arrival time (``tree.optimal[i]`` false) is re-solved at
its optimal arrival time with fixed-final-state steering from the parent's state to the
child's CURRENT full state, so no node state moves and the children's edges stay exact.
The new edge replaces the old one when it is cheaper and passes the collision and bound
check; otherwise the old edge is kept (the paper: "if the updated edge is in-collision, we
will use the original edge"). Either way the edge is marked as solved, so each edge is
re-solved once. Costs are then recomputed root-first for the whole tree, and the goal edges
grown at the heuristic time are re-solved the same way (PFF goal edges keep the goal rule:
PFF when its free state is within tolerance, else fixed). Costs only decrease, so the best
solution never gets worse.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.planners.counts import Count
from kinorrt.planners.goal import UNKNOWN, VALID
from kinorrt.planners.parts import GoalEdge
from kinorrt.steering.protocol import SteerKind


class DelayedUpdate:
    """The update of one planner's tree and goal edges, through its closed-form edges."""

    def __init__(self, tree, goal, edges, counts: dict, pff_kind: SteerKind):
        self.tree, self.goal, self.edges, self.counts = tree, goal, edges, counts
        self.pff_kind = pff_kind

    def run(self) -> None:
        tree, goal, counts, edges = self.tree, self.goal, self.counts, self.edges
        n = tree.n
        idx = np.flatnonzero(~tree.optimal[1:n]) + 1
        gidx = np.flatnonzero(~goal.opt[:n] & np.isfinite(goal.cost[:n]))
        if len(idx) == 0 and len(gidx) == 0:
            return
        counts[Count.UPDATES] += 1
        if len(idx):
            par = tree.parent[idx]
            b = edges.steer(SteerKind.FIXED, tree.states[par], tree.states[idx])
            better = np.flatnonzero(np.isfinite(b.cost) & (b.cost < tree.edge_cost[idx]))
            for q in better.tolist():
                node = int(idx[q])
                if edges.valid(tree.states[par[q]], b.lam[q], b.tf[q], b.xf[q]):
                    tree.edge_cost[node] = b.running[q]
                    tree.tf[node] = b.tf[q]
                    tree.lam[node] = b.lam[q]
                    tree.kind[node] = 0
                    tree.penalty[node] = 0.0
                    counts[Count.UPDATE_REPLACED] += 1
                else:
                    counts[Count.UPDATE_KEPT] += 1
            tree.optimal[idx] = True
            tree.propagate()
        if len(gidx):
            self._goal_edges(gidx)
        goal.recompute()

    def _goal_edges(self, gidx: np.ndarray) -> None:
        tree, goal, edges = self.tree, self.goal, self.edges
        x0 = tree.states[gidx]
        k = len(gidx)
        fixed = edges.steer(SteerKind.FIXED, x0, np.repeat(goal.state[None, :], k, axis=0))
        pff = edges.steer(self.pff_kind, x0, np.repeat(goal.z[None, :], k, axis=0)) \
            if goal.mode == SteerKind.PFF else None
        for q in range(k):
            i = int(gidx[q])
            edge = goal.pick(pff, q, fixed, q)
            if not (edge.cost < goal.cost[i] and math.isfinite(edge.cost)):
                goal.opt[i] = True
                continue
            if i == goal.best_node:
                # never lose the current solution: switch only to a checked, valid edge
                old = GoalEdge(goal.cost[i], goal.pen[i], goal.tf[i], goal.lam[i].copy(),
                               goal.xf[i].copy(), int(goal.kind[i]))
                goal.set(i, edge, True)
                if not goal.validate(i):
                    goal.set(i, old, True)
                    goal.status[i] = VALID
            else:
                goal.set(i, edge, True)
                goal.status[i] = UNKNOWN
