"""Turning a planner's tree and goal edges into a `kinorrt.result.Result`."""
from __future__ import annotations

import math

from kinorrt.planners.counts import Count
from kinorrt.result import Edge, Result, Status
from kinorrt.steering.protocol import SteerKind


def solution_path(tree, goal, nlp=None, node: int | None = None) -> list[Edge]:
    """The best solution as Edges: the tree edges from the root to ``goal.best_node`` (or
    ``node``, a node with a valid goal edge), then its goal edge (none when the node lies in
    the goal region); ``nlp``: the planner's `kinorrt.planners.nlp.NlpEdges`, whose dense
    edges are attached."""
    b = goal.best_node if node is None else int(node)
    path: list[Edge] = []
    nodes = tree.path(b)
    for p, c in zip(nodes[:-1], nodes[1:]):
        path.append(Edge(x0=tree.states[p].copy(), x1=tree.states[c].copy(),
                         tf=float(tree.tf[c]), cost=float(tree.edge_cost[c]),
                         lam=tree.lam[c].copy(), kind=SteerKind.of_code(tree.kind[c]),
                         penalty=float(tree.penalty[c]),
                         dense=None if nlp is None else nlp.dense(nlp.tree.get(c))))
    if goal.kind[b] >= 0:
        path.append(Edge(x0=tree.states[b].copy(), x1=goal.xf[b].copy(),
                         tf=float(goal.tf[b]), cost=float(goal.cost[b]),
                         lam=goal.lam[b].copy(), kind=SteerKind.of_code(goal.kind[b]),
                         penalty=float(goal.pen[b]),
                         dense=None if nlp is None else nlp.dense(nlp.goal.get(b))))
    return path


def build_result(planner, status: Status) -> Result:
    """The Result of a planner: the best path as Edges (tree edges, then the goal edge),
    cost, counts, history and the tree arrays."""
    tree, goal = planner.tree, planner.goal
    path: list[Edge] = []
    cost = math.inf
    if status is Status.EXACT:
        path = solution_path(tree, goal, planner.nlp)
        b = goal.best_node
        cost = float(tree.cost[b] + goal.cost[b])
    counts = dict(planner.counts)
    counts[Count.GOAL_CHECKS] = goal.checks
    for k, v in planner.checker.counts.items():
        counts[f"checker_{k}"] = v
    n = tree.n
    return Result(status=status, planner=planner.name, seed=_seed_of(planner.rng), cost=cost,
                  path=path, nodes=n, iterations=planner.iterations, elapsed=planner.elapsed,
                  history=list(planner.history), tree_states=tree.states[:n].copy(),
                  tree_parents=tree.parent[:n].copy(), counts=counts)


def _seed_of(rng) -> int | None:
    """The integer seed of a Generator made by ``default_rng(int)``, when recoverable."""
    try:
        seed = rng.bit_generator.seed_seq.entropy
    except AttributeError:
        return None
    return int(seed) if isinstance(seed, int) else None
