"""Parts of the converging anytime planner ``kino-informed`` (Kino-RRT* plus four parts):
informed sampling and branch and bound here; the cost bounds in
`kinorrt.planners.admissible`, route refinement in `kinorrt.planners.refinement`, the radius in
`kinorrt.planners.radius` (their names are re-exported).

* **Informed sampling** (`InformedSpace`): once a solution of cost c* exists, samples of the
  sampled subspace are drawn uniformly from the box and kept only when their positions are
  free and ``lb_come(z) + lb_go(z) < c*`` (a superset of the points through which a cheaper
  solution can pass), in batches of DRAWS (both bounds in one steering call each), kept
  samples buffered and re-tested against the current c* when taken; at most TRIES batches
  (then a plain draw is used).
  A node's ``lb_go`` is the one its sample was kept with, when Shrink left the sample as is.
* **Branch and bound** (`BoundedChoose`): a ChooseParent candidate j with
  ``cost(j) + lb_go(z_j) >= c*`` cannot lead to a cheaper solution and is not steered.
  Rewire targets j are steered only if the edge can make them both cheaper and
  promising, ``cost(new) + edge + lb_go(z_j) < c*`` (`BoundedRewire`): otherwise they would
  still be cut as parents, and neither they nor their subtrees could carry a cheaper
  solution.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.planners.admissible import (  # noqa: F401 - re-exported
    CostBounds, NodeBounds, _reversal, _separable)
from kinorrt.planners.counts import Count
from kinorrt.planners.parts import Candidates, ParentChoice, RewireRows
from kinorrt.planners.radius import (  # noqa: F401 - re-exported
    GAMMA_FACTOR, KaramanFrazzoliRadius, kf_gamma, unit_ball_volume)
from kinorrt.planners.refinement import (  # noqa: F401 - re-exported
    RouteRefine, _to_polyline)
from kinorrt.planners.sampling import SubspaceSpace

DRAWS = 64             # informed samples drawn per batch
TRIES = 8              # ... batches before a plain draw is used anyway
SHARE_DRAWS = 256      # informed draws before their share sets the radius's measure


class InformedSpace(SubspaceSpace):
    """Kino-RRT*'s sampled subspace, sampled in the free informed set once a solution
    exists: uniform draws from the box in batches of DRAWS, kept when free (``free``: the
    world's point test of the positions among the sampled components, or None) and when
    ``lb_come + lb_go < c*``, with both bounds in one steering call per batch; kept samples
    wait in a buffer and are re-tested against the current c* (it only falls) when taken.
    After TRIES batches with none kept, the last draw is used anyway."""

    def __init__(self, sampler, sampled, pff_kind, bounds: CostBounds, goal, counts: dict,
                 free=None):
        super().__init__(sampler, sampled, pff_kind)
        self.bounds, self.goal, self.counts, self.free = bounds, goal, counts, free
        self.last_z, self.last_go = None, 0.0     # the last informed sample and its lb_go
        self.free_z = None                        # ... when its positions are free
        self._Z = np.zeros((0, sampler.dim))      # kept samples, their lb sums and lb_go
        self._lb, self._go = np.zeros(0), np.zeros(0)
        self._next = 0
        self._at = math.inf                       # the best cost the counts below are for
        self._drawn = self._kept = 0              # box draws and those free and informed
        self._share = 1.0                         # the share estimated for a higher best
        self._share_at, self._share_now = -1, 1.0  # the last estimate, at that many draws

    def informed_share(self) -> float:
        """An upper bound of the share of the sampling box that is free and informed
        (``lb_come + lb_go < c*``): ``(k + 3 sqrt(k) + 3) / n`` of the n draws at the
        current c* of which k were kept (about three standard deviations above the
        estimate), once n >= SHARE_DRAWS; until then the share of the previous c* (an upper
        bound: the informed set only shrinks as c* falls); 1 before any solution."""
        if self._drawn < SHARE_DRAWS:
            return self._share
        if self._drawn != self._share_at:
            k = self._kept
            self._share_at = self._drawn
            self._share_now = min(self._share, (k + 3.0 * math.sqrt(k) + 3.0) / self._drawn)
        return self._share_now

    def _take(self, best):
        Z, lb, k = self._Z, self._lb, self._next
        while k < len(Z):
            if lb[k] < best:
                self._next = k + 1
                z = Z[k]                    # one object: NodeBounds knows it by identity
                self.last_z, self.last_go = z, float(self._go[k])
                if self.free is not None:   # its positions were tested in the batch
                    self.free_z = z
                return z
            self.counts[Count.INFORMED_REJECTED] += 1
            k += 1
        self._next = k
        return None

    def waiting(self):
        """(samples, lb sums, index of the next) of the buffer when samples wait in it."""
        return (self._Z, self._lb, self._next) if self._next < len(self._Z) else None

    def took(self, k: int, rejected: int):
        """Sample k of the buffer is taken (as `_take` takes it), after ``rejected`` were
        rejected before it (counted); returns it."""
        self.counts[Count.INFORMED_REJECTED] += rejected
        self._next = k + 1
        z = self._Z[k]
        self.last_z, self.last_go = z, float(self._go[k])
        if self.free is not None:
            self.free_z = z
        return z

    def passed(self, k: int, rejected: int) -> None:
        """The samples of the buffer before k were taken or rejected (``rejected``, counted)."""
        self.counts[Count.INFORMED_REJECTED] += rejected
        self._next = k

    def sample(self):
        best = self.goal.best_cost
        if not math.isfinite(best):
            return super().sample()
        z = self._take(best)
        if z is not None:
            return z, z
        s = self.sampler
        if best != self._at:
            if self._drawn >= SHARE_DRAWS:
                self._share = self.informed_share()
            self._at, self._drawn, self._kept, self._share_at = best, 0, 0, -1
        for _ in range(TRIES):
            Z = s.lower + s.width * s.rng.random((DRAWS, s.dim))
            self._drawn += DRAWS
            if self.free is not None:
                ok = self.free(Z)
                self.counts[Count.SAMPLES_REJECTED] += DRAWS - int(np.count_nonzero(ok))
                Z = Z[ok]
            if len(Z):
                go = self.bounds.go(Z)
                lb = self.bounds.come(Z) + go
                keep = lb < best
                self._kept += int(np.count_nonzero(keep))
                self.counts[Count.INFORMED_REJECTED] += len(Z) - int(np.count_nonzero(keep))
                self._Z, self._lb, self._go, self._next = Z[keep], lb[keep], go[keep], 0
                z = self._take(best)
                if z is not None:
                    return z, z
        self.counts[Count.INFORMED_EXHAUSTED] += 1
        Z = s.lower + s.width * s.rng.random((1, s.dim))
        self.last_z, self.last_go = Z[0], float(self.bounds.go(Z)[0])
        return Z[0], Z[0]


class BoundedChoose:
    """Branch and bound in front of a ChooseParent: candidates j with
    ``cost(j) + lb_go(z_j) >= c*`` are not offered to ``inner``."""

    def __init__(self, inner, nodes: NodeBounds, goal, counts: dict):
        self.inner, self.nodes, self.goal, self.counts = inner, nodes, goal, counts
        self.needs_dist = inner.needs_dist

    def hopeless(self, ids, cost) -> bool:
        """Whether every candidate of ``ids`` (``cost``: the tree's costs) is cut (counted):
        the iteration can add no node, before its states are gathered."""
        best = self.goal.best_cost
        if best == math.inf or (cost[ids] + self.nodes.go[ids] < best).any():
            return False
        self.counts[Count.BNB_PRUNED] += len(ids)
        return True

    def choose_kept(self, c: Candidates, idx):
        """`choose` with the positions ``idx`` (ascending) of the candidates it keeps known
        (`kinorrt.world.grid.GridIndex.within_hopeful`), not empty."""
        if len(idx) == len(c.ids):
            return self.inner.choose(c)
        self.counts[Count.BNB_PRUNED] += len(c.ids) - len(idx)
        found = self.inner.choose(Candidates(c.ids[idx], c.x0[idx], c.c0[idx], c.x, c.z,
                                             None if c.dist is None else c.dist[idx]))
        if found is None:
            return None
        return ParentChoice(int(idx[found.index]), found.batch, found.row, found.nlp_edge)

    def choose(self, c: Candidates):
        best = self.goal.best_cost
        if not math.isfinite(best):
            return self.inner.choose(c)
        keep = c.c0 + self.nodes.go[c.ids] < best
        if keep.all():
            return self.inner.choose(c)
        idx = keep.nonzero()[0]
        self.counts[Count.BNB_PRUNED] += len(c.ids) - len(idx)
        if not len(idx):
            return None
        found = self.inner.choose(Candidates(c.ids[idx], c.x0[idx], c.c0[idx], c.x, c.z,
                                             None if c.dist is None else c.dist[idx]))
        if found is None:
            return None
        return ParentChoice(int(idx[found.index]), found.batch, found.row, found.nlp_edge)


class BoundedRewire:
    """Branch and bound in front of a Rewire selection: near node j is offered to ``inner``
    with the cost ``min(cost(j), c* - lb_go(z_j))`` in place of cost(j), so that it is
    selected (and steered) only if the edge from the new node can make j both cheaper and
    promising: ``cost(new) + edge < cost(j)`` and ``cost(new) + edge + lb_go(z_j) < c*``
    (those with ``cost(new) + lb_go(z_j) >= c*`` are not offered at all). The rewire itself
    compares with cost(j) (`Connect`). Exact for the solution cost: every solution through j
    or its subtree costs at least ``cost(j) + lb_go(z_j)`` (``lb_go(z_j)`` bounds any path
    from j to the goal, through its children too), so a j left at or above c* could carry
    none; c* only falls, and such a j is cut as a parent (`BoundedChoose`) either way."""

    def __init__(self, inner, nodes: NodeBounds, goal, counts: dict):
        self.inner, self.nodes, self.goal, self.counts = inner, nodes, goal, counts
        self.dearer = bool(getattr(inner, "dearer_only", False))

    def select(self, c: Candidates, j: int, state, ci: float, goal) -> RewireRows:
        best = self.goal.best_cost
        if not math.isfinite(best):
            return self.inner.select(c, j, state, ci, goal)
        cap = best - self.nodes.go[c.ids]
        if self.dearer:
            # the inner selection keeps only rows with c0 > ci (and not j): with c0 lowered
            # to cap there, the cut rows (cap <= ci) drop out in it, with the same selection
            # and order among the others as from their subset
            cut = len(cap) - int(np.count_nonzero(cap > ci)) - (not cap[j] > ci)
            self.counts[Count.BNB_REWIRE] += cut
            np.minimum(cap, c.c0, out=cap)
            return self.inner.select(Candidates(c.ids, c.x0, cap, c.x, c.z, c.dist), j,
                                     state, ci, goal)
        keep = cap > ci
        keep[j] = True                       # the parent: the inner selection leaves it out
        idx = keep.nonzero()[0]
        self.counts[Count.BNB_REWIRE] += len(keep) - len(idx)
        np.minimum(cap, c.c0, out=cap)
        rows = self.inner.select(Candidates(c.ids[idx], c.x0[idx], cap[idx], c.x, c.z,
                                            None if c.dist is None else c.dist[idx]),
                                 int(idx.searchsorted(j)), state, ci, goal)
        return RewireRows(idx[rows.sel], rows.batch, rows.goal_row, rows.steered)
