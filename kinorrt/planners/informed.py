"""Parts of the converging anytime planner ``kino-informed`` (Kino-RRT* plus four parts).

* **Admissible cost bounds** (`CostBounds`). Solution costs are running costs
  ``tf + int u^T R u``, and the closed form is the unconstrained optimum, so for a state whose
  sampled part is z:
  ``lb_come(z) = PFF(start -> z)`` (penalty-free "pff": the optimum over the free final
  state and tf) bounds any cost-to-come from below; ``lb_go(z)`` bounds any cost-to-go from
  (z, any free state) to the goal region from below. For linear models that are
  time-reversible (c = 0 and a diagonal D = +-1 with ``D A D = -A``, ``D B = B S``,
  ``S R S = R``: chains of integrators) and separable (every chain of coupled components
  holds at most one sampled component), reversing time turns the cost-to-go into a PFF cost
  from the goal: ``lb_go(z) = PFF(D g -> D clamp(z, goal box))``, exact when the goal's
  non-sampled components are exact and their drift leaves the sampled part in place (a goal
  at rest); when every non-sampled goal component is free, ``lb_go = 0`` (the infimum:
  coast in). Otherwise ``lb_go = 0`` (still admissible).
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
* **Route refinement** (`RouteRefine`): each improved solution (by IMPROVED below the last
  refined one, at most once per REGROW growth of the tree; a new best is left one iteration
  so that the progress callback reports it first) is optimised within its route by
  `kinorrt.nlp.refine.RouteNlp` (a direct transcription whose constraints certify every
  interval, built once per process and problem when the planner is made, verified exactly
  like a tree edge; INTERVALS per integrator order, BOX_INTERVALS in box-only worlds, at most
  MAX_INTERVALS; at most TRIES_PER_ROUTE obstacle margins per refinement; with a time budget,
  at most SHARE of the time and none that would likely overrun the deadline); when valid and
  cheaper, its knots are fed back into the tree as a chain of closed-form fixed edges from
  the root (each checked like any edge; each costs at most the refined segment it spans,
  being the unconstrained optimum between the same states; the last knot's exact goal
  components set to the goal's), every chain node connected to the goal. So the tree holds
  the refined solution's cost or better and keeps growing from it. In a box world a kept
  refinement is refined again at once (the box planes re-chosen from the refined route).
  In a world with boxes each refinement but those re-runs starts from a **scout**: the
  same transcription, coarser (SCOUT_INTERVALS, at most SCOUT_ITER ipopt iterations), with
  the box planes as variables (`RouteNlp`'s ``free_planes``), whose solution (verified or
  not) is the fixed-plane refinement's guess, the path's guess used if none verifies. With
  fixed planes a route whose timing shifts along the walls only creeps, a little per
  re-solve; the scout lets it move (quadrotor_code: 10.88-11.08 from the first solution's
  route in one scouted refinement of ~0.3 CPU-s, where the fixed planes gave 13.7-16.3).
* **Finer routes as the tree grows**: at FINER_FROM nodes, and then at every FINER_GROWTH
  x growth, the transcription's intervals grow FINER x (at most MAX_FINE) and the best
  route is refined at once at the new resolution (from its path, no scout), the finer one
  used from then on. A zero-order hold of N intervals is a restriction of the continuous
  problem, so the refined cost falls with N (di2d: 17.1650 / 17.1626 / 17.1620 at 60 /
  120 / 240 intervals from the same route; the rectangle world 32.45 / 32.30 / 32.24), and
  with it the tree's: the cost keeps improving with n once the tree holds the coarse
  route optimum.
* **Radius** (`KaramanFrazzoliRadius`): ``r(n) = min(eta, gamma (log n / n)^(1/d))`` (eta the
  problem's constant Near radius: Karaman and Frazzoli allow any fixed cap) with
  ``gamma = GAMMA_FACTOR * 2 (1 + 1/d)^(1/d) (mu / zeta_d)^(1/d)``, d the sampled dimension,
  zeta_d the unit d-ball's volume: Karaman and Frazzoli's (2011) threshold for asymptotic
  optimality of RRT*, with a 10% margin. mu is the measure of the space the samples are
  drawn from: the sampling box of the sampled subspace (>= the free space's) until a
  solution exists, then the free informed set, as in Gammell et al.'s Informed RRT* (2014),
  whose radius uses the informed subset's measure: ``mu = share * box``, share an upper
  bound of the fraction of the box's draws that are free and informed
  (`InformedSpace.informed_share`: about three standard deviations above the count of the
  draws at the current c*, never above the share at a higher c*). On di2d share is about
  0.52 from the first solution on, so r is 0.72x the box's.
"""
from __future__ import annotations

import math
import time

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.planners.counts import Count
from kinorrt.planners.goal import INVALID
from kinorrt.planners.parts import Candidates, RewireRows
from kinorrt.planners.result import solution_path
from kinorrt.planners.sampling import SubspaceSpace
from kinorrt.steering.protocol import SteerKind

GAMMA_FACTOR = 1.1     # gamma above the Karaman-Frazzoli threshold
DRAWS = 64             # informed samples drawn per batch
TRIES = 8              # ... batches before a plain draw is used anyway
REGROW = 1.5           # refine again only after the tree grew this much
OTHER_REGROW = 1.25    # ... and another route than the best's
IMPROVED = 0.01        # ... and the best cost fell by this fraction below the last refined
INTERVALS = 15         # refinement intervals per order of the chains of integrators ...
BOX_INTERVALS = 30     # ... in worlds of boxes only (one plane per box and interval: finer
MAX_INTERVALS = 60     # intervals round corners closer); at most this many
REFINE_FROM = 200      # the first refinement waits for a tree this large
MAX_ITER = 100         # ipopt iterations per refinement (verified either way)
TRIES_PER_ROUTE = 4    # margins tried per refinement, from the last one that worked
SHARE = 0.5            # time budgets: refinement takes at most this share of the solve time
SEGMENTS = 12          # chain edges fed back per refined route (halved where invalid)
OTHER = 1.5            # other routes refined: total cost below this times the best ...
DEVIATE = 0.1          # ... straying from the best path by this share of the diagonal
OTHER_SCAN = 512       # ... among this many cheapest goal-connected nodes (validated)
FINER_FROM = 16000     # the first finer transcription (FINER x the intervals, at most
FINER = 4              # MAX_FINE) waits for a tree this large, each next one for
FINER_GROWTH = 8       # FINER_GROWTH x the tree
MAX_FINE = 240
POLYLINE_ROWS = 4096   # points per block of the distances to a route
SHARE_DRAWS = 256      # informed draws before their share sets the radius's measure
SCOUT_INTERVALS = 30   # box worlds: the free-plane scout's intervals ...
SCOUT_ITER = 50        # ... and ipopt iterations (its solution is only the guess)


def unit_ball_volume(d: int) -> float:
    return math.pi ** (d / 2) / math.gamma(d / 2 + 1)


def kf_gamma(measure: float, d: int, factor: float = GAMMA_FACTOR) -> float:
    """``factor`` times Karaman and Frazzoli's RRT* threshold
    ``2 (1 + 1/d)^(1/d) (measure / zeta_d)^(1/d)``."""
    return factor * 2.0 * (1.0 + 1.0 / d) ** (1.0 / d) * \
        (measure / unit_ball_volume(d)) ** (1.0 / d)


class KaramanFrazzoliRadius:
    """``r(n) = min(cap, gamma (log n / n)^(1/d))`` (see the module doc); with ``fraction``
    (a callable: an upper bound of the share of the box that is free and informed, in
    (0, 1]) gamma is that of the measure ``fraction() * box``."""

    def __init__(self, lower, upper, cap: float, fraction=None):
        width = np.asarray(upper, float) - np.asarray(lower, float)
        self.d = len(width)
        self.measure = float(np.prod(width))
        self.gamma = kf_gamma(self.measure, self.d)
        self.cap = float(cap)
        self.fraction = fraction
        self._f, self._g = 1.0, self.gamma      # the last fraction and its gamma
        self._n, self._r = -1, self.cap         # the last n and its radius

    def __call__(self, n: int) -> float:
        if n < 2:
            return self.cap
        gamma = self.gamma
        if self.fraction is not None:
            f = self.fraction()
            if f != self._f:
                self._f, self._g = f, self.gamma * f ** (1.0 / self.d)
                self._n = -1
            gamma = self._g
        if n != self._n:             # the same n (an iteration that added no node): cached
            self._n, self._r = n, min(self.cap, gamma * (math.log(n) / n) ** (1.0 / self.d))
        return self._r


def _reversal(model):
    """(D, S): the state and input sign flips that reverse time, or None."""
    A, B, R, c = (np.asarray(v, float) for v in (model.A, model.B, model.R, model.c))
    n = A.shape[0]
    if np.any(c != 0) or np.any(np.diag(A) != 0):
        return None
    D = np.zeros(n)
    for root in list(model.sampled) + list(range(n)):
        if D[root]:
            continue
        D[root], stack = 1.0, [root]
        while stack:
            i = stack.pop()
            for j in np.flatnonzero((A[i] != 0) | (A[:, i] != 0)):
                if not D[j]:
                    D[j] = -D[i]
                    stack.append(j)
    if not np.array_equal(D[:, None] * A * D[None, :], -A):
        return None
    S = np.ones(B.shape[1])
    for k in range(B.shape[1]):
        rows = np.flatnonzero(B[:, k])
        if len(rows):
            if not np.all(D[rows] == D[rows[0]]):
                return None
            S[k] = D[rows[0]]
    if not np.array_equal(S[:, None] * R * S[None, :], R):
        return None
    return D, S


def _separable(model) -> bool:
    """Every group of coupled components (through A, a shared input, or R) holds at most
    one sampled component."""
    A, B, R = (np.asarray(v, float) for v in (model.A, model.B, model.R))
    n = A.shape[0]
    link = (A != 0) | (A.T != 0)
    inputs = (B != 0).astype(float)
    link |= (inputs @ ((R != 0).astype(float)) @ inputs.T) > 0
    group = -np.ones(n, dtype=int)
    for root in range(n):
        if group[root] >= 0:
            continue
        group[root], stack = root, [root]
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(link[i]):
                if group[j] < 0:
                    group[j] = root
                    stack.append(j)
    g = group[np.asarray(model.sampled)]
    return len(set(g.tolist())) == len(g)


class CostBounds:
    """Admissible lower bounds of the cost-to-come and cost-to-go of a sampled point (see
    the module doc); steering through ``edges`` (counted)."""

    def __init__(self, model, edges, start, goal):
        if SteerKind.PFF not in model.kinds:
            raise UsageError("model", f"kino-informed needs the penalty-free PFF kind; "
                                        f"the model has {list(model.kinds)}")
        self.edges = edges
        self.start = np.asarray(start, float)
        sampled = np.asarray(model.sampled)
        free = np.asarray(model.free)
        state, tol = np.asarray(goal.state, float), np.asarray(goal.tolerance, float)
        self.lo, self.hi = (state - tol)[sampled], (state + tol)[sampled]
        self.mode = "zero"
        rev = _reversal(model)
        if np.all(np.isinf(tol[free])):
            self.mode = "zero"             # the infimum: coast into the goal
        elif rev is not None and _separable(model) and np.all(tol[free] == 0):
            D = rev[0]
            Ak, drift = np.eye(model.n), True
            for _ in range(model.n):
                Ak = Ak @ np.asarray(model.A, float)
                drift &= bool(np.allclose((Ak @ (D * state))[sampled], 0.0))
            if drift:
                self.mode = "reversed"
                self.from_goal = D * state
                self.d_sampled = D[sampled]
                self.sampled = sampled

    def come(self, Z) -> np.ndarray:
        Z = np.atleast_2d(Z)
        return self.edges.steer(SteerKind.PFF, np.repeat(self.start[None], len(Z), 0), Z).cost

    def go(self, Z) -> np.ndarray:
        Z = np.atleast_2d(Z)
        if self.mode == "zero":
            return np.zeros(len(Z))
        x0 = np.repeat(self.from_goal[None], len(Z), 0)      # D g, at the nearest goal point
        x0[:, self.sampled] = self.d_sampled * np.clip(Z, self.lo, self.hi)
        return self.edges.steer(SteerKind.PFF, x0, self.d_sampled * Z).cost


class NodeBounds:
    """``lb_go`` of every tree node's sampled part, grown with the tree."""

    def __init__(self, bounds: CostBounds, tree, sampled, space=None):
        self.bounds, self.tree, self.space = bounds, tree, space
        self.go = np.zeros(tree.cap)
        self.go[0] = float(bounds.go(tree.states[0][np.asarray(sampled)])[0])

    def added(self, i: int, z) -> None:
        if i >= len(self.go):
            grown = np.zeros(max(2 * len(self.go), i + 1))
            grown[:len(self.go)] = self.go
            self.go = grown
        space = self.space
        if space is not None and z is space.last_z:      # the sample itself: known already
            self.go[i] = space.last_go
        else:
            self.go[i] = float(self.bounds.go(z)[0])


def _to_polyline(P, line, rows: int = POLYLINE_ROWS) -> np.ndarray:
    """Distance of every point P[k] to the polyline through ``line``'s points (in blocks of
    ``rows`` points: the temporaries are (rows, segments, d))."""
    if len(line) == 1:
        return np.linalg.norm(P - line[0], axis=1)
    if len(P) > rows:
        return np.concatenate([_to_polyline(P[k:k + rows], line, rows)
                               for k in range(0, len(P), rows)])
    a, b = line[:-1], line[1:]
    ab = b - a
    L = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    t = np.clip(np.einsum("kij,ij->ki", P[:, None] - a[None], ab) / L, 0.0, 1.0)
    near = a[None] + t[..., None] * ab[None]
    return np.sqrt(np.min(np.sum((P[:, None] - near) ** 2, axis=2), axis=1))


def _nilpotency(model) -> int:
    """q with A^q = 0 (the model is nilpotent)."""
    A = np.asarray(model.A, float)
    P, q = A, 1
    while P.any():
        P, q = P @ A, q + 1
    return q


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
        return None if found is None else found._replace(index=int(idx[found.index]))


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

    def select(self, c: Candidates, j: int, state, ci: float, goal) -> RewireRows:
        best = self.goal.best_cost
        if not math.isfinite(best):
            return self.inner.select(c, j, state, ci, goal)
        cap = best - self.nodes.go[c.ids]
        keep = ci < cap
        keep[j] = True                       # the parent: the inner selection leaves it out
        idx = keep.nonzero()[0]
        self.counts[Count.BNB_REWIRE] += len(c.ids) - len(idx)
        rows = self.inner.select(Candidates(c.ids[idx], c.x0[idx],
                                            np.minimum(c.c0[idx], cap[idx]), c.x, c.z,
                                            None if c.dist is None else c.dist[idx]),
                                 int(np.searchsorted(idx, j)), state, ci, goal)
        return rows._replace(sel=idx[rows.sel])


class RouteRefine:
    """Refine improved solutions within their routes and feed the refined knots back into
    the tree (see the module doc)."""

    def __init__(self, model, problem, checker, tree, goal, edges, index, connect,
                 nodes: NodeBounds, counts: dict, sampled, intervals: int | None = None):
        self.model, self.problem, self.checker = model, problem, checker
        self.tree, self.goal, self.edges, self.index = tree, goal, edges, index
        self.connect, self.nodes, self.counts = connect, nodes, counts
        self.sampled = np.asarray(sampled, dtype=np.int64)
        self.enabled = bool(model.nilpotent)     # the transcription is exact for nilpotent A
        per = BOX_INTERVALS if len(problem.world.sphere_centers) == 0 else INTERVALS
        self.intervals = int(intervals) if intervals is not None else \
            min(MAX_INTERVALS, per * _nilpotency(model)) if self.enabled else 0
        self.refined_at = math.inf      # the best cost last refined
        self.next_n = REFINE_FROM
        self.next_other = REFINE_FROM   # ... and of another route than the best's
        self.again = False              # refine the best route again at once (box planes)
        self.margin = 0                 # the first margin tried: the last one that worked
        self.tried = []                 # other routes refined: (sampled points, cost)
        self.diagonal = float(np.linalg.norm(np.asarray(problem.world.upper, float) -
                                             np.asarray(problem.world.lower, float)))
        self.nlp = None                 # the prebuilt transcription
        self.scout = None               # ... and its free-plane scout (box worlds)
        self.next_finer = FINER_FROM if intervals is None and self.enabled and \
            self.intervals < MAX_FINE else math.inf     # the next finer transcription
        self.deadline = math.inf        # of the current solve (time budgets): no refinement
        self.last_seconds = 0.0         # that would likely overrun it, nor more than SHARE
        self.started = 0.0              # of the time since the planner's first solve
        self.clock = time.perf_counter  # the solve's clock (Budget.now), set by the planner
        self.seen = math.inf            # the best cost at the last iteration_end
        if self.enabled:                # built with the planner (setup, like the steering)
            from kinorrt.nlp.refine import RouteNlp     # LAZY: casadi, kino-informed only
            self.nlp = RouteNlp.cached(model, problem, self.intervals, MAX_ITER)
            if len(problem.world.box_lower) and intervals is None:
                self.scout = RouteNlp.cached(model, problem, SCOUT_INTERVALS, SCOUT_ITER,
                                             free_planes=True)

    def added(self, i: int, z) -> None:
        self.nodes.added(i, z)

    def iteration_end(self) -> None:
        goal, tree = self.goal, self.tree
        if not self.enabled or goal.best_node < 0:
            return
        if goal.best_cost != self.seen:     # a new best: reported (progress) before refining
            self.seen = goal.best_cost
            return
        if tree.n < self.next_n and not self.again:
            return
        finer = tree.n >= self.next_finer and not self.again
        improved = finer or self.again or goal.best_cost < self.refined_at * (1.0 - IMPROVED)
        if not improved and tree.n < self.next_other:
            return
        t0 = self.clock()
        if math.isfinite(self.deadline) and (
                t0 + self.last_seconds > self.deadline or
                self.counts[Count.REFINE_SECONDS] > SHARE * (t0 - self.started)):
            return
        if finer:              # the transcription's resolution grows with the tree
            from kinorrt.nlp.refine import RouteNlp     # LAZY: as in __init__
            self.intervals = min(MAX_FINE, FINER * self.intervals)
            self.nlp = RouteNlp.cached(self.model, self.problem, self.intervals, MAX_ITER)
            self.next_finer = math.inf if self.intervals >= MAX_FINE else \
                int(math.ceil(tree.n * FINER_GROWTH))
            self.counts[Count.REFINE_FINER] += 1
        node = goal.best_node if improved else self._other()
        if node is None:
            self.next_other = int(math.ceil(tree.n * OTHER_REGROW))
            return
        c = self.counts
        c[Count.REFINE_RUNS] += 1
        if not improved:
            c[Count.REFINE_OTHER] += 1
        best = goal.best_cost
        margins = self.nlp.margins
        r = self.nlp.refine(solution_path(tree, goal, node=node), self.checker,
                            margins[self.margin:self.margin + TRIES_PER_ROUTE],
                            scout=None if self.again or finer else self.scout)
        if r.valid:
            self.margin = margins.index(r.margin)
        else:          # the next refinement starts from the largest margin tried
            self.margin = min(self.margin + TRIES_PER_ROUTE - 1, len(margins) - 1)
        self.again = False
        if r.valid and r.cost < best:
            c[Count.REFINE_KEPT] += 1
            self._feed(r.X, r.h)
            # box planes chosen from the refined route itself may let it round corners closer
            self.again = self.nlp.boxes and r.cost < best * (1.0 - IMPROVED)
        if improved:
            self.refined_at = goal.best_cost
        self.next_n = int(math.ceil(tree.n * REGROW))
        self.next_other = int(math.ceil(tree.n * OTHER_REGROW))
        self.last_seconds = self.clock() - t0
        c[Count.REFINE_SECONDS] += self.last_seconds
        self.seen = goal.best_cost

    def _other(self):
        """The cheapest solution through another route than the best's, not refined yet at
        (nearly) its cost, or None: a node with a valid goal edge and a total cost below OTHER
        times the best, whose path strays from the best path's polyline (in the sampled
        subspace) by more than DEVIATE times the sampling box's diagonal, and from every
        other route refined so far unless it got IMPROVED cheaper. Keeps the search from
        settling into the best route's local optimum when another route's optimum is lower
        (di2d_region)."""
        tree, goal = self.tree, self.goal
        n, best = tree.n, goal.best_cost
        tot = tree.cost[:n] + goal.cost[:n]
        cand = np.flatnonzero((goal.status[:n] != INVALID) & (tot < OTHER * best))
        if not len(cand):
            return None
        Z = tree.states[:n][:, self.sampled]
        line = Z[tree.path(goal.best_node)]
        far = DEVIATE * self.diagonal
        dev = _to_polyline(Z, line)          # per node; a path's deviation: max over it
        worst, cur = dev[cand].copy(), tree.parent[cand]
        live = cur >= 0
        while live.any():
            worst[live] = np.maximum(worst[live], dev[cur[live]])
            cur[live] = tree.parent[cur[live]]
            live = cur >= 0
        cand = cand[worst > far]
        for i in cand[np.argsort(tot[cand], kind="stable")][:OTHER_SCAN].tolist():
            route = Z[tree.path(i)]
            if any(tot[i] >= c * (1.0 - IMPROVED) and
                   _to_polyline(route, old).max() <= far for old, c in self.tried):
                continue
            if not goal.validate(i):
                continue
            self.tried.append((route, float(tot[i])))
            return i
        return None

    def _edge(self, xa, xb, duration):
        """A valid closed-form fixed edge from xa to xb (optimal time, else at the refined
        segment's duration), or None."""
        edges = self.edges
        for tf in (None, duration):
            b = edges.steer(SteerKind.FIXED, xa, xb) if tf is None else \
                edges.steer_at(SteerKind.FIXED, xa, xb, np.array([tf]))
            if math.isfinite(b.cost[0]) and b.cost[0] > 0 and b.tf[0] > 0 and \
                    edges.valid(xa, b.lam[0], b.tf[0], b.xf[0]):
                return b
        return None

    def _feed(self, X, h: float) -> None:
        """Add the knots X[k] as a chain of fixed edges from the root, SEGMENTS of them
        (halved where an edge is invalid; the chain stops where one knot interval is). The
        last knot's exact goal components (verified within GOAL_EXACT) are set to the goal's,
        so that the chain's last node lies in the goal region (its edge is checked as any)."""
        tree, goal = self.tree, self.goal
        N = len(X) - 1
        exact = np.asarray(self.problem.goal.tolerance) == 0
        X = np.array(X, dtype=float)
        X[-1, exact] = np.asarray(self.problem.goal.state, float)[exact]
        stride = max(1, N // SEGMENTS)
        prev, k = 0, 0
        empty = np.zeros(0, dtype=np.int64)
        while k < N:
            s = min(stride, N - k)
            while True:
                xb = np.ascontiguousarray(X[k + s])
                b = self._edge(tree.states[prev], xb, s * h)
                if b is not None or s == 1:
                    break
                s //= 2
            if b is None:
                return
            i = tree.add(xb, prev, float(b.running[0]), float(b.tf[0]), b.lam[0],
                         SteerKind.FIXED.code, 0.0, True)
            goal.grow(tree.cap)
            z = xb[self.sampled]
            if self.index.add(z) != i:
                raise UsageError("index", f"out of step with tree node {i}: expected a "
                                          "NearestIndex numbering its points in order")
            self.nodes.added(i, z)
            self.counts[Count.REFINE_NODES] += 1
            self.connect(i, tree.states[i], z, empty, np.zeros((0, tree.dim)), np.zeros(0),
                         None, RewireRows(empty))
            prev, k = i, k + s
