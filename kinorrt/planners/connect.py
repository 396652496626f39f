"""ChooseParent and Rewire of one planner iteration (see `kinorrt.planners.core`), as parts.

ChooseParent (`kinorrt.planners.parts.ChooseParent`): the valid candidate edge of least
cost-to-come + edge cost --

* `PlainChoose` -- every candidate steered in one batch (at the arrival policy's times),
  checked in increasing total until one is valid;
* `StagedChoose` -- the STAGE1 candidates of least cost-to-come + sampled distance first;
  the best valid one gives an upper bound U and only the remaining candidates with
  cost-to-come < U (edge costs are positive) whose certified bound
  (`kinorrt.planners.bound.CostBound`) can beat U are steered in a second batch;
* `ExactChoose` -- chains of integrators (`kinorrt.planners.exact.ExactCost`): candidates in
  increasing cost-to-come + estimated edge cost, steered in batches of CHUNK (doubling) until
  one is valid; its total U leaves only the candidates whose exact test allows an edge cost
  below U - cost-to-come, steered in one more batch (in C with `ChooseKernel`);
* `KernelChooseAt` -- the delayed variants' heuristic-time batch in C.

All give the parent of `PlainChoose`. Up to SMALL candidates are steered untested (a batch
that small costs less than the test).

Rewire (`kinorrt.planners.parts.RewireSelect`, then `Connect`): the near nodes that the new
node could make cheaper (`PrunedRewire`: dearer than the new node, then the cost test;
`AllRewire`: all; `KernelRewire`: selection and steering in C) get one batched fixed-steering
call from the new node, the fixed goal edge riding in the same batch; `Connect` re-parents
them through the edge solver and connects the new node to the goal.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.planners.arrival import MIN_TF
from kinorrt.planners.counts import Count
from kinorrt.planners.exact import SAFETY
from kinorrt.planners.parts import Candidates, ParentChoice, RewireRows, ScoredChoice
from kinorrt.steering.protocol import SteerKind

STAGE1 = 16            # ChooseParent candidates steered before the cost bound prunes the rest
CHUNK = 3              # ... with the exact test: the first batch steered (then doubling)
SMALL = 4              # ... and at most this many candidates are steered at once, untested

_FIXED, _PFF = SteerKind.FIXED, SteerKind.PFF     # bound once: Enum lookups are slow

__all__ = ["MIN_TF", "STAGE1", "CHUNK", "SMALL", "PlainChoose", "FallbackChoose", "StagedChoose",
           "ExactChoose",
           "KernelChooseAt", "PrunedRewire", "AllRewire", "KernelRewire", "Connect"]


def _ascending(a: np.ndarray) -> tuple[list, list]:
    """(a as a list, its row order by increasing value, ties by row): the order of
    ``sorted(range(len(a)), key=...)``, by a stable numpy sort for long NaN-free rows."""
    v = a.tolist()
    if len(v) > 32 and not np.isnan(a).any():
        return v, np.argsort(a, kind="stable").tolist()
    return v, sorted(range(len(v)), key=v.__getitem__)


class _Steered:
    """What every ChooseParent needs: the parent kind, the edges that steer and check, the
    arrival-time policy, the edge solver that accepts an edge, and the counters."""

    def __init__(self, kind: SteerKind, edges, arrival, solver, counts: dict):
        self.kind, self.edges, self.arrival, self.solver = kind, edges, arrival, solver
        self.counts = counts

    def batch(self, x0, x, dist):
        """The steering batch from the candidates x0 to x (at the arrival policy's times)."""
        target = np.repeat(x[None, :], len(x0), axis=0)
        return self.arrival.steer(self.edges, self.kind, x0, target, dist)

    def optimal_batch(self, x0, x):
        return self.edges.steer(self.kind, x0, np.repeat(x[None, :], len(x0), axis=0))

    def first(self, ids, x0, x, b, tot, order, best=math.inf) -> ScoredChoice | None:
        """The first row in ``order`` below ``best`` whose edge is accepted."""
        for q in order:
            if not tot[q] < best:
                break
            ok, e = self.solver.accept_parent(self.kind, x0[q], x, b, q)
            if ok:
                return ScoredChoice(ParentChoice(int(ids[q]), b, q, e), tot[q])
        return None

    def first_valid(self, rows, x0, x, c0, best) -> ScoredChoice | None:
        """Steer the candidates ``rows`` at their optimal times; the accepted one of least
        total below ``best``."""
        b = self.optimal_batch(x0[rows], x)
        tot, order = _ascending(c0[rows] + b.cost)
        return self.first(rows, x0[rows], x, b, tot, order, best)

    def plain(self, c: Candidates) -> ParentChoice | None:
        b = self.batch(c.x0, c.x, c.dist)
        tot, order = _ascending(c.c0 + b.cost)
        found = self.first(range(len(c.x0)), c.x0, c.x, b, tot, order)
        return None if found is None else found.choice


class PlainChoose(_Steered):
    needs_dist = True

    def choose(self, c: Candidates) -> ParentChoice | None:
        return self.plain(c)


class FallbackChoose:
    """A delayed variant's ChooseParent with the optional fallback
    (``PlannerSettings.fallback``): when ``inner`` finds no valid candidate at the heuristic
    arrival times (an edge that breaks a state or input bound there, say), ``optimal``
    steers them at their optimal arrival times. The edge is still marked for the delayed
    update (which re-solves it at the same optimal time and keeps it)."""

    def __init__(self, inner, optimal, counts: dict):
        self.inner, self.optimal, self.counts = inner, optimal, counts
        self.needs_dist = inner.needs_dist or optimal.needs_dist

    def choose(self, c: Candidates) -> ParentChoice | None:
        found = self.inner.choose(c)
        if found is None:
            found = self.optimal.choose(c)
            if found is not None:
                self.counts[Count.FALLBACK_PARENTS] += 1
        return found


class StagedChoose(_Steered):
    needs_dist = True

    def __init__(self, kind, edges, arrival, solver, counts, bound, target):
        super().__init__(kind, edges, arrival, solver, counts)
        self.bound, self.target = bound, target

    def choose(self, c: Candidates) -> ParentChoice | None:
        if len(c.ids) <= STAGE1:
            return self.plain(c)
        x0, c0 = c.x0, c.c0
        first = np.argpartition(c0 + c.dist, STAGE1 - 1)[:STAGE1]
        first.sort()
        x1 = x0[first]
        b = self.optimal_batch(x1, c.x)
        tot, order = _ascending(c0[first] + b.cost)
        found = self.first(first, x1, c.x, b, tot, order)
        best = math.inf if found is None else found.total
        rest = c0 < best
        rest[first] = False
        rest = rest.nonzero()[0]
        if len(rest) and self.bound is not None and best < math.inf:
            keep = self.bound.can_matter(x0[rest], self.target(c.x), best - c0[rest])
            self.counts[Count.BOUND_PRUNED] += len(rest) - int(np.count_nonzero(keep))
            rest = rest[keep]
        if len(rest):
            better = self.first_valid(rest, x0, c.x, c0, best)
            if better is not None:
                return better.choice
        return None if found is None else found.choice


class ExactChoose(_Steered):
    needs_dist = False

    def __init__(self, kind, edges, arrival, solver, counts, exact, target, kernel=None):
        super().__init__(kind, edges, arrival, solver, counts)
        self.exact, self.target, self.kernel = exact, target, kernel

    def choose(self, c: Candidates) -> ParentChoice | None:
        if len(c.ids) <= SMALL:
            return self.plain(c)
        if self.kernel is not None:
            return _chosen(self.kernel.choose(c.x0, self.target(c.x), c.c0))
        x0, c0, x = c.x0, c.c0, c.x
        ex = self.exact
        h = ex.h(x0, self.target(x))
        order = np.argsort(c0 + ex.estimate(h), kind="stable")
        k = len(order)
        found, pos, size = None, 0, CHUNK
        while found is None and pos < k:
            rows = order[pos:pos + size]
            pos += size
            size *= 2                # many invalid edges (full-state samples): larger batches
            found = self.first_valid(rows, x0, x, c0, math.inf)
        if found is None or pos >= k:
            return None if found is None else found.choice
        best = found.total
        rest = order[pos:]
        rest = rest[c0[rest] < best]
        if len(rest):
            keep = ex.can_matter_h(h, best - c0[rest], rest)
            self.counts[Count.BOUND_PRUNED] += len(rest) - int(np.count_nonzero(keep))
            rest = rest[keep]
        if len(rest):
            rest.sort()
            better = self.first_valid(rest, x0, x, c0, best)
            if better is not None:
                return better.choice
        return found.choice


class KernelChooseAt:
    """The delayed variants' ChooseParent in C: every candidate at its heuristic time."""
    needs_dist = True

    def __init__(self, kernel, arrival):
        self.kernel, self.arrival = kernel, arrival

    def choose(self, c: Candidates) -> ParentChoice | None:
        return _chosen(self.kernel.choose(c.x0, c.x, c.c0, self.arrival.times(c.dist)))


def _chosen(found) -> ParentChoice | None:
    """A kernel's (index, batch, row, None) as a `ParentChoice`."""
    return None if found is None else ParentChoice(*found)


# ---------------------------------------------------------------- Rewire
class AllRewire:
    """Every candidate but the parent (no pruning)."""

    def select(self, c: Candidates, j: int, state, ci: float, goal) -> RewireRows:
        keep = np.ones(len(c.ids), bool)
        keep[j] = False
        return RewireRows(keep.nonzero()[0])


class PrunedRewire:
    """Candidates dearer than the new node (an edge cost is positive), then the cost test
    ``bound.can_matter`` when there are more than SMALL of them."""
    dearer_only = True     # selects only among the rows with c0 > ci (`BoundedRewire`)

    def __init__(self, bound, counts: dict):
        self.bound, self.counts = bound, counts

    def select(self, c: Candidates, j: int, state, ci: float, goal) -> RewireRows:
        keep = c.c0 > ci
        keep[j] = False
        sel = keep.nonzero()[0]        # ascending, as the boolean selection
        if self.bound is not None and len(sel) > SMALL:
            ok = self.bound.can_matter(state, c.x0[sel], c.c0[sel] - ci)
            self.counts[Count.BOUND_PRUNED] += len(sel) - int(np.count_nonzero(ok))
            sel = sel[ok]
        return RewireRows(sel)


class KernelRewire:
    """`PrunedRewire`'s selection and the fixed-steering batch (goal row last) in one C call
    (`kinorrt.planners.kernels.RewireKernel`): optimal times with the exact test, or the
    heuristic times (delayed)."""
    dearer_only = True     # as PrunedRewire's (kr_rewire_select)

    def __init__(self, kernel, arrival):
        self.kernel, self.arrival = kernel, arrival

    def select(self, c: Candidates, j: int, state, ci: float, goal) -> RewireRows:
        fixed_goal = goal.needs_edge(state)
        gs = goal.state if fixed_goal else None
        a = self.arrival
        if a.optimal:
            sel, b = self.kernel.rewire(c.x0, state, c.c0, ci, j, gs, small=SMALL,
                                        safety=SAFETY)
        else:
            sel, b = self.kernel.rewire(c.x0, state, c.c0, ci, j, gs, dist=c.dist,
                                        speed=a.speed, min_tf=MIN_TF,
                                        goal_dist=goal.distance(c.z))
        return RewireRows(sel, b, fixed_goal, True)


class Connect:
    """Rewire the selected near nodes through the new node, then connect it to the goal."""

    def __init__(self, tree, goal, edges, solver, arrival, pff_kind: SteerKind):
        self.tree, self.goal, self.edges, self.solver = tree, goal, edges, solver
        self.arrival, self.pff_kind = arrival, pff_kind

    def __call__(self, i, x, z, others, x_others, dist, c_others=None, rows=None):
        """Rewire ``others`` (their states ``x_others``, sampled distances ``dist`` to z --
        used by heuristic arrival times -- and current costs ``c_others``, looked up when
        None) through the new node i at x, then connect i to the goal. ``rows``: a
        `RewireRows` whose batch is already computed (`KernelRewire`)."""
        goal, arrival, edges = self.goal, self.arrival, self.edges
        k = len(others)
        dg = None if arrival.optimal else goal.distance(z)
        if rows is not None and rows.steered:
            b, fixed_goal = rows.batch, rows.goal_row
        else:
            fixed_goal = goal.needs_edge(x)
            b = None
            if k + fixed_goal:
                targets = np.concatenate((x_others, goal.state[None, :])) if fixed_goal \
                    else x_others
                x0 = np.repeat(x[None, :], k + fixed_goal, axis=0)
                b = arrival.steer(edges, _FIXED, x0, targets,
                                  None if dg is None else
                                  (np.append(dist, dg) if fixed_goal else dist))
        if k:
            self.solver.rewire(goal, i, x, others, x_others, b, k, c_others, arrival.optimal)
        # goal connection of the new node
        if not fixed_goal:
            goal.set_reached(i)
        else:
            pff = None
            if goal.mode is _PFF:
                pff = arrival.steer(edges, self.pff_kind, x, goal.z,
                                    None if dg is None else np.array([dg]))
            goal.set(i, goal.pick(pff, 0, b, k), arrival.optimal)
            self.solver.goal_added(goal, i)
        goal.offer_one(i)
