"""ChooseParent and Rewire of one planner iteration (see `kinorrt.planners.core`).

Functions of a `kinorrt.planners.core.Planner` (its steering, checks, counters, tree and goal):
`choose_parent` (the valid candidate edge of least cost-to-come + edge cost: with the exact
test of `kinorrt.planners.exact` in estimated order, in growing batches, else staged and pruned
by the certified cost bound), `parent_batch` (the candidates' steering batch) and
`rewire_and_goal` (rewire near nodes through the new node, then connect it to the goal).
"""
from __future__ import annotations

import math

import numpy as np

MIN_TF = 1e-6          # floor of the heuristic arrival time (coincident points)
STAGE1 = 16            # ChooseParent candidates steered before the cost bound prunes the rest
CHUNK = 3              # ... with the exact test: the first batch steered (then doubling)
SMALL = 4              # ... and at most this many candidates are steered at once, untested


def _ascending(a: np.ndarray) -> tuple[list, list]:
    """(a as a list, its row order by increasing value, ties by row): the order of
    ``sorted(range(len(a)), key=...)``, by a stable numpy sort for long NaN-free rows."""
    v = a.tolist()
    if len(v) > 32 and not np.isnan(a).any():
        return v, np.argsort(a, kind="stable").tolist()
    return v, sorted(range(len(v)), key=v.__getitem__)


def choose_parent(planner, cand, x0, xnew, dist, c0):
    """ChooseParent over all candidates: the valid edge of least cost-to-come + edge
    cost. Returns (candidate index, batch, row in batch, NLP edge or None) or None.

    With pruning and an `ExactCost` (chains of integrators), `_choose_exact`. Else with
    pruning (not for the delayed variants, whose fixed-time evaluations are cheap
    next to a second call), the STAGE1 candidates of least cost-to-come + sampled distance are
    steered first; the best valid one gives an upper bound U, and only the remaining
    candidates with cost-to-come < U (edge costs are positive) are steered in a second
    batch. The result is the same parent as steering all of them at once. c0: the
    candidates' costs-to-come."""
    k = len(cand)
    if planner.delayed and planner.choose_kernel is not None:
        return planner.choose_kernel.choose(
            x0, xnew, c0, np.maximum(dist / planner.settings.avg_speed, MIN_TF))
    if planner.exact_parent and k > SMALL:
        if planner.choose_kernel is not None:
            return planner.choose_kernel.choose(
                x0, xnew[planner.parent_rows] if planner.full else xnew, c0)
        return _choose_exact(planner, x0, xnew, c0)
    if planner.prune and k > STAGE1 and not planner.delayed:
        first = np.argpartition(c0 + dist, STAGE1 - 1)[:STAGE1]
        first.sort()
    else:
        first = None
    if first is not None:
        x1 = x0[first]
        b = parent_batch(planner, x1, xnew, dist[first])
        tot, order = _ascending(c0[first] + b.cost)
    else:
        x1, b = x0, parent_batch(planner, x0, xnew, dist)
        tot, order = _ascending(c0 + b.cost)
    best, q_best, e_best = math.inf, -1, None
    for q in order:
        if not tot[q] < math.inf:
            break
        ok, e = _parent_ok(planner, x1[q], xnew, b, q)
        if ok:
            best, q_best, e_best = tot[q], q, e
            break
    found = None if q_best < 0 else (int(first[q_best]) if first is not None else q_best,
                                    b, q_best, e_best)
    if first is None:
        return found
    rest = c0 < best
    rest[first] = False
    rest = rest.nonzero()[0]
    if len(rest) and planner.prune and planner.bound_parent is not None and best < math.inf:
        tg = xnew[planner.parent_rows] if planner.full else xnew   # Kino: xnew is z_new
        keep = planner.bound_parent.can_matter(x0[rest], tg, best - c0[rest])
        planner.counts["bound_pruned"] += len(rest) - int(np.count_nonzero(keep))
        rest = rest[keep]
    if len(rest) == 0:
        return found
    better = _first_valid(planner, rest, x0, xnew, c0, best)   # staged: never delayed
    return found if better is None else better[:4]


def _choose_exact(planner, x0, xnew, c0):
    """`choose_parent` with the exact cost test (`kinorrt.planners.exact`): candidates in
    increasing cost-to-come + estimated edge cost, steered in batches of CHUNK, 2 CHUNK,
    4 CHUNK, ... until one is valid; its total U leaves only the candidates whose exact
    test allows an edge cost below U - cost-to-come, steered in one more batch."""
    ex = planner.bound_parent
    h = ex.h(x0, xnew[planner.parent_rows] if planner.full else xnew)
    order = np.argsort(c0 + ex.estimate(h), kind="stable")
    k = len(order)
    best, found, pos, size = math.inf, None, 0, CHUNK
    while found is None and pos < k:
        rows = order[pos:pos + size]
        pos += size
        size *= 2                # many invalid edges (full-state samples): larger batches
        found = _first_valid(planner, rows, x0, xnew, c0, best)
    if found is None or pos >= k:
        return found if found is None else found[:4]
    best = found[4]
    rest = order[pos:]
    rest = rest[c0[rest] < best]
    if len(rest):
        keep = ex.can_matter_h(h, best - c0[rest], rest)
        planner.counts["bound_pruned"] += len(rest) - int(np.count_nonzero(keep))
        rest = rest[keep]
    if len(rest):
        rest.sort()
        better = _first_valid(planner, rest, x0, xnew, c0, best)
        if better is not None:
            return better[:4]
    return found[:4]


def _first_valid(planner, rows, x0, xnew, c0, best):
    """Steer the candidates ``rows``; the valid one of least total below ``best``, as
    (candidate index, batch, row, NLP edge, total), or None."""
    b = parent_batch(planner, x0[rows], xnew, None)       # never delayed here
    tot, order = _ascending(c0[rows] + b.cost)
    for q in order:
        if not tot[q] < best:
            break
        ok, e = _parent_ok(planner, x0[rows[q]], xnew, b, q)
        if ok:
            return int(rows[q]), b, q, e, tot[q]
    return None


def _parent_ok(planner, x0, xnew, b, q):
    """(valid, NLP edge or None) of row q of a ChooseParent batch: the closed-form check,
    then with NLP mode "accepted" the edge solved on f and checked."""
    if not planner._valid(x0, b.lam[q], b.tf[q]):
        return False, None
    if planner.nlp is None:
        return True, None
    e = planner.nlp.accept(planner.parent_kind, x0, xnew, float(b.tf[q]), b.lam[q])
    return e is not None, e


def parent_batch(planner, x0, xnew, dist):
    """The steering batch of ChooseParent from the candidates x0 to xnew (delayed
    variants: at the heuristic arrival times dist / avg_speed)."""
    target = np.repeat(xnew[None, :], len(x0), axis=0)
    if planner.delayed:
        return planner._steer(planner.parent_kind, x0, target,
                              np.maximum(dist / planner.settings.avg_speed, MIN_TF))
    return planner._steer(planner.parent_kind, x0, target)


def rewire_and_goal(planner, i, xnew, znew, others, x_others, dist, c_others=None,
                    batch=None):
    """Rewire ``others`` (their states ``x_others``, sampled distances ``dist`` to
    z_new -- used by the delayed variants -- and current costs ``c_others``, looked up
    when None) through the new node i, then connect i to the goal. ``batch``: (the fixed
    steering from i to others and the goal, whether the goal row is there), already
    computed (`kinorrt.planners.kernels.RewireKernel`)."""
    tree, goal = planner.tree, planner.goal
    k = len(others)
    dg = goal.distance(znew) if planner.delayed else None
    if batch is not None:
        b, fixed_goal = batch
        rows = 0
    else:
        fixed_goal = goal.needs_edge(xnew)
        rows = k + (1 if fixed_goal else 0)
        b = None
    if rows:
        targets = np.concatenate((x_others, goal.state[None, :])) if fixed_goal \
            else x_others
        x0 = np.repeat(xnew[None, :], rows, axis=0)
        if planner.delayed:
            tf = np.maximum(np.append(dist, dg) / planner.settings.avg_speed if fixed_goal
                            else dist / planner.settings.avg_speed, MIN_TF)
            b = planner._steer("fixed", x0, targets, tf)
        else:
            b = planner._steer("fixed", x0, targets)
    if k and planner.nlp is not None:
        planner.nlp.rewire(i, xnew, others, x_others, b, k)
    elif k:
        cost_i = tree.cost[i]
        newc = cost_i + b.cost[:k]
        better = (newc < (tree.cost[others] if c_others is None else c_others)).nonzero()[0]
        if len(better):
            for q in better[np.argsort(newc[better], kind="stable")].tolist():
                node = int(others[q])
                c = float(b.cost[q])
                if not (c > 0 and cost_i + c < tree.cost[node]):
                    continue   # an earlier rewire in this loop already lowered it
                if planner._valid(xnew, b.lam[q], b.tf[q]):
                    sub = tree.set_edge(node, i, float(b.running[q]), float(b.tf[q]),
                                        b.lam[q], 0, 0.0, not planner.delayed)
                    planner.counts["rewires"] += 1
                    goal.offer(sub)
    # goal connection of the new node
    if not fixed_goal:
        goal.set_reached(i)
    else:
        pff = None
        if goal.mode == "pff":
            if planner.delayed:
                pff = planner._steer(planner.pff_kind, xnew, goal.z,
                                     np.array([max(dg / planner.settings.avg_speed, MIN_TF)]))
            else:
                pff = planner._steer(planner.pff_kind, xnew, goal.z)
        edge = goal.pick(pff, 0, b, k)
        goal.set(i, edge, not planner.delayed)
        if planner.nlp is not None and planner.nlp.every:
            planner.nlp.goal_added(i)
    goal.offer_one(i)
