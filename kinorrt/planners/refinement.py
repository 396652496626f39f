"""Route refinement of the converging planner ``kino-informed``, fed back into the tree.

Each improved solution (by IMPROVED below the last
refined one, at most once per REGROW growth of the tree; a new best is left one iteration
so that the progress callback reports it first) is optimised within its route by
`kinorrt.nlp.route.RouteNlp` (a direct transcription whose constraints certify every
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
**Finer routes as the tree grows**: at FINER_FROM nodes, and then at every FINER_GROWTH
x growth, the transcription's intervals grow FINER x (at most MAX_FINE) and the best
route is refined at once at the new resolution (from its path, no scout), the finer one
used from then on (the coarse one leaves the process's cache, `RouteNlp.forget`: its
memory goes to the finer one, a later planner builds it again). A zero-order hold of N
intervals is a restriction of the continuous problem, so the refined cost falls with N
(di2d: 17.1650 / 17.1626 / 17.1620 at 60 / 120 / 240 intervals from the same route; the
rectangle world 32.45 / 32.30 / 32.24), and
with it the tree's: the cost keeps improving with n once the tree holds the coarse
route optimum.
**Other routes**: every OTHER_REGROW growth of the tree without a refinement, the cheapest
solution through another route than the best's is refined (`RouteRefine._other`). Every
refined route is remembered with its path, its refined path and the optimum found; a
candidate within DEVIATE of one of them is refined again only if the tree's path through
it got IMPROVED cheaper and that optimum is below the best (a route whose optimum is above
the best cannot give a cheaper solution however its tree path improves).
"""
from __future__ import annotations

import math
import time

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.planners.admissible import NodeBounds
from kinorrt.planners.counts import Count
from kinorrt.planners.goal import INVALID
from kinorrt.planners.parts import RewireRows
from kinorrt.planners.result import solution_path
from kinorrt.steering.protocol import SteerKind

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
TRIED_POINTS = 31      # knots of a refined route kept for the distances to it
SCOUT_INTERVALS = 30   # box worlds: the free-plane scout's intervals ...
SCOUT_ITER = 50        # ... and ipopt iterations (its solution is only the guess)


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
        self.tried = []                 # routes refined: [[path, refined path], cost, optimum]
        self._dev = ((), np.zeros(0))   # the best path and its nodes' distances to it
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
            from kinorrt.nlp.route import RouteNlp     # LAZY: casadi, kino-informed only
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
            from kinorrt.nlp.route import RouteNlp     # LAZY: as in __init__
            self.intervals = min(MAX_FINE, FINER * self.intervals)
            coarse, self.nlp = self.nlp, None     # no longer used here: its memory (di2d:
            RouteNlp.forget(coarse)               # ~20 MB at 30 intervals) serves the finer
            del coarse                            # one unless another planner holds it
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
        if improved:           # the best route, remembered as tried like the others
            route = tree.states[tree.path(node)][:, self.sampled]
            self.tried.append([[route], best, math.inf])
        r = self.nlp.refine(solution_path(tree, goal, node=node), self.checker,
                            margins[self.margin:self.margin + TRIES_PER_ROUTE],
                            scout=None if self.again or finer else self.scout)
        if r.valid:            # the optimum found within the route just tried, and its path
            X = np.asarray(r.X)[:, self.sampled]
            self.tried[-1][0].append(X[np.unique(np.linspace(0, len(X) - 1, TRIED_POINTS)
                                                 .round().astype(int))])
            self.tried[-1][2] = min(self.tried[-1][2], float(r.cost))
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
        route refined so far (the best's too) unless it got IMPROVED cheaper and the optimum
        its refinement found there is below the best. Keeps the search from
        settling into the best route's local optimum when another route's optimum is lower
        (di2d_region)."""
        tree, goal = self.tree, self.goal
        n, best = tree.n, goal.best_cost
        tot = tree.cost[:n] + goal.cost[:n]
        cand = np.flatnonzero((goal.status[:n] != INVALID) & (tot < OTHER * best))
        if not len(cand):
            return None
        Z = tree.states[:n][:, self.sampled]
        path = tree.path(goal.best_node)
        far = DEVIATE * self.diagonal
        dev = self._deviation(Z, path)       # per node; a path's deviation: max over it
        worst, cur = dev[cand].copy(), tree.parent[cand]
        live = cur >= 0
        while live.any():
            worst[live] = np.maximum(worst[live], dev[cur[live]])
            cur[live] = tree.parent[cur[live]]
            live = cur >= 0
        cand = cand[worst > far]
        C = cand[np.argsort(tot[cand], kind="stable")][:OTHER_SCAN]
        if not len(C):
            return None
        # the nodes of every path of C (pairs: candidate k, node), each node's distance to a
        # tried route computed once; a path's distance: the max over its nodes
        ks, nodes, k, cur = [np.arange(len(C))], [C], np.arange(len(C)), tree.parent[C]
        live = cur >= 0
        while live.any():
            k, cur = k[live], cur[live]
            ks.append(k)
            nodes.append(cur)
            cur = tree.parent[cur]
            live = cur >= 0
        ks = np.concatenate(ks)
        U, inv = np.unique(np.concatenate(nodes), return_inverse=True)
        skip = np.zeros(len(C), dtype=bool)
        for olds, c, opt in self.tried:
            scal = (tot[C] >= c * (1.0 - IMPROVED)) | (opt >= best)
            for old in olds if scal.any() else ():
                m = np.full(len(C), -np.inf)
                np.maximum.at(m, ks, _to_polyline(Z[U], old)[inv])
                skip |= scal & (m <= far)
        for i in C[~skip].tolist():
            if not goal.validate(i):
                continue
            self.tried.append([[Z[tree.path(i)]], float(tot[i]), math.inf])
            return i
        return None

    def _deviation(self, Z, path) -> np.ndarray:
        """Distance of every node (sampled points Z) to the polyline of the nodes ``path``;
        kept for the nodes seen while the path stays the same (node states do not change),
        so only the nodes added since are measured."""
        key, (old_key, dev) = tuple(path), self._dev
        if key != old_key:
            dev = np.zeros(0)
        if len(dev) < len(Z):
            dev = np.concatenate([dev, _to_polyline(Z[len(dev):], Z[path])])
        self._dev = (key, dev)
        return dev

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
