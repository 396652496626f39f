"""The planners of `kinorrt.settings.PLANNERS`, one `solve(budget) -> Result` interface.

* ``kinodynamic`` -- Kinodynamic RRT* (Webb and van den Berg): full-state samples,
  fixed-final-state free-final-time steering for ChooseParent, Rewire and the goal.
* ``kino`` -- Kino-RRT* (paper Algorithms 1-3): samples only ``x1 = model.sampled``;
  ChooseParent uses PFF steering ("pffs" when the model has a terminal penalty, else "pff"),
  which fixes the new node's free state; Rewire uses fixed steering to the near node's
  full state. The tree cost is the running cost (tf + control energy); the penalty only
  shapes the free state (parents are ranked by cost-to-come + total PFF cost, penalty
  included) and is reported on the edge.
* ``kino-delayed`` / ``kinodynamic-delayed`` -- the paper's delayed, intermittent update
  (section IV-A): edges are grown at a heuristic arrival time ``tf = |dz| / avg_speed``
  (distance in the sampled subspace, `model.cost_at`, no root finding); every
  ``update_every`` nodes, and once at the end of `solve`, every edge not yet solved at its
  optimal time is re-solved with `model.steer`. The re-solve uses *fixed* steering to the
  child's current full state, so no node state changes (re-solving a PFF edge with PFF
  would move the child's free state and invalidate its children's edges); the new edge
  replaces the old one only if it is cheaper and valid (collision and bounds), else the
  old edge stays. Costs are then propagated to all descendants. Goal edges are re-solved
  the same way. Under velocity bounds the heuristic speed is lowered to what the bound
  allows (`kinorrt.planners.arrival.bounded_speed`); with ``fallback`` set (off by
  default), ChooseParent steers the candidates at their optimal times when none is valid at
  the heuristic times (`kinorrt.planners.connect.FallbackChoose`).
* ``kino-informed`` -- the converging anytime planner (issue 14): Kino-RRT* with informed
  sampling and branch and bound on admissible cost bounds, refinement of each improved
  solution within its route fed back into the tree, and a rewiring radius above the
  Karaman-Frazzoli threshold (`kinorrt.planners.informed`).

The variants are sets of parts (`kinorrt.planners.parts`), assembled from `VARIANTS` and
the model's cost tests: a `SampleSpace`, an `ArrivalTime` policy, a ChooseParent and a
Rewire selection (`kinorrt.planners.connect`) and an edge solver (closed form,
`kinorrt.planners.edges`, or NLP, `kinorrt.planners.nlp`); `Planner` is the one loop.

Per iteration: sample; Nearest (Euclidean, sampled subspace, `NearestIndex`); Shrink to
``step``; point check of the new sampled part; Near within ``radius`` (or the shrinking
``min(radius, gamma (log n / n)^(1/d))``), plus the nearest node (one `within` query serves
as Nearest and Near when a node lies within the radius of the sample); the TRUE steering
cost of the candidates in batched calls; candidates collision-checked lazily in increasing
cost-to-come + edge cost until one is valid (the node is added if any candidate edge is
valid -- a superset of the paper's "nearest edge must be valid"); Rewire with one batched
fixed-steering call from the new node to the other candidates (the fixed goal edge rides in
the same batch); a rewired node's whole subtree gets its cost shifted (`Tree.set_edge`).

Exact pruning (``prune``, on by default; setting it re-assembles the parts; the tree is the
same as without it, tested): for
chains of integrators (`kinorrt.planners.exact.ExactCost`: "can this edge cost less than a
slack?" decided by the sign of a polynomial on (0, slack)), ChooseParent orders the
candidates by cost-to-come + an estimated edge cost and steers them in batches of CHUNK
(doubling) until one is valid; its total U leaves only the candidates that can beat it,
steered in one more batch.
Other nilpotent models use the relaxed bound `kinorrt.planners.bound.CostBound` (edge cost
>= 0, Gramian monotonicity, Bernstein bound): the STAGE1 most promising candidates are
steered first, then those whose bound can beat U. Rewire steers only near nodes j whose
test allows cost(new) + edge < cost(j). Up to SMALL candidates are steered untested (a
batch that small costs less than the test). The delayed variants skip the tests (their
fixed-time evaluations cost less) and the staging.

``kino-informed`` with the kernels runs ChooseParent (with the grid query and branch and
bound) and Rewire in one C call each (`kinorrt.planners.fused.FusedStep`; ``Planner.fused``,
the same tree either way), and the iterations of the informed samples waiting in the buffer
in one call for as long as they add no node (within `Termination.free_run`).

Edges are checked by the edge solver (`kinorrt.planners.edges`).
`solve` may be called again to continue growing the same tree; budgets on iterations and
time count per call, the node budget is the tree size.

Nonlinear dynamics (``nlp``, a `kinorrt.nlp.solver.NlpSteer` on f; ``model`` is then the closed form
of f's linearization): ``nlp_mode`` "accepted" solves f only for the edges about to be
accepted, "every" for every candidate edge; see `kinorrt.planners.nlp`.
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.kernels import EdgeKernel
from kinorrt.planners.arrival import HeuristicArrival, OptimalArrival, bounded_speed
from kinorrt.planners.bound import CostBound
from kinorrt.planners.connect import (  # noqa: F401 - STAGE1, SMALL, MIN_TF re-exported
    MIN_TF, SMALL, STAGE1, AllRewire, Connect, ExactChoose, FallbackChoose, KernelChooseAt,
    KernelRewire, PlainChoose, PrunedRewire, StagedChoose)
from kinorrt.planners.counts import Count, new_counts
from kinorrt.planners.edges import ClosedFormEdges
from kinorrt.planners.exact import ExactCost
from kinorrt.planners.goal import GoalEdges
from kinorrt.planners.fused import CHOSEN, FusedStep
from kinorrt.planners.informed import (BoundedChoose, BoundedRewire, CostBounds,
                                       InformedSpace, KaramanFrazzoliRadius, NodeBounds,
                                       RouteRefine)
from kinorrt.planners.kernels import ChooseKernel, RewireKernel
from kinorrt.planners.parts import Candidates, RewireRows
from kinorrt.planners.result import build_result
from kinorrt.planners.sampling import FullSpace, Sampler, SubspaceSpace
from kinorrt.planners.tree import Tree
from kinorrt.planners.update import DelayedUpdate
from kinorrt.result import Result, Status
from kinorrt.settings import PLANNERS, Budget, PlannerSettings
from kinorrt.planners.termination import Termination
from kinorrt.steering.protocol import SteerKind, check_steering
from kinorrt.world.geometry import EdgeChecker
from kinorrt.world.grid import make_index
from kinorrt.world.nearest import NearestIndex

PROGRESS_EVERY = 100   # iterations between progress(...) calls


class Variant(NamedTuple):
    """A planner name's parts: its sample space and its arrival-time policy, and whether it
    is the converging planner (`kinorrt.planners.informed`)."""
    full_state: bool       # FullSpace (else SubspaceSpace)
    delayed: bool          # HeuristicArrival with the delayed update (else OptimalArrival)
    informed: bool = False  # informed sampling, branch and bound, refinement, KF radius


VARIANTS = {"kino": Variant(False, False), "kinodynamic": Variant(True, False),
            "kino-delayed": Variant(False, True), "kinodynamic-delayed": Variant(True, True),
            "kino-informed": Variant(False, False, True)}


def make_planner(name: str, model, problem, rng: np.random.Generator, checker=None,
                 settings: PlannerSettings | None = None, index=None, nlp=None,
                 nlp_mode: str = "accepted"):
    """A planner ``name`` (one of `kinorrt.settings.PLANNERS`) for ``problem``.

    model: a `kinorrt.steering.protocol.ClosedFormSteering`; checker: an `EdgeChecker`
    (built from the problem's world and bounds when None); settings: overrides
    ``problem.planner``; index: a `NearestIndex`-like object over the sampled subspace (a
    fresh `kinorrt.world.nearest.NearestIndex` when None); nlp: None (edges are the closed
    form's) or a `kinorrt.nlp.solver.NlpSteer` on the nonlinear dynamics, used per
    ``nlp_mode`` "accepted" or "every" (`kinorrt.planners.nlp`; not for delayed planners)."""
    if name not in PLANNERS or name not in VARIANTS:
        raise UsageError("planner", f"unknown planner {name!r}; known: {list(PLANNERS)}")
    if not isinstance(rng, np.random.Generator):
        raise UsageError("rng", f"expected a numpy.random.Generator, got "
                                f"{type(rng).__name__}")
    return Planner(name, model, problem, rng, checker, settings, index, nlp, nlp_mode)


class Planner:
    """The tree-growing loop over a variant's parts (see the module doc). The compiled
    kernels (`kinorrt.planners.kernels`) are built from explicit parts: the model, the
    parent kind, the bounds, the closed-form edge solver ``edges`` (its ``poly_valid`` for
    the edges the C leaves undecided), the `EdgeKernel` and the count tables."""

    def __init__(self, name, model, problem, rng, checker=None, settings=None, index=None,
                 nlp=None, nlp_mode="accepted"):
        variant = VARIANTS[name]
        check_steering(model)
        if model.n != problem.n:
            raise UsageError("model", f"the model has {model.n} states, the problem "
                                      f"{problem.n} (start {list(problem.start)}); load the "
                                      "problem's model (problem.model)")
        if nlp is not None and (variant.delayed or variant.informed):
            raise UsageError("nlp", f"planner {name!r} has no NLP mode; use 'kino' or "
                                    "'kinodynamic'")
        self.name = name
        self.model, self.problem, self.rng = model, problem, rng
        self.settings = s = settings if settings is not None else problem.planner
        self.pff_kind = SteerKind.pff_of(model.kinds)
        self.sampled = np.asarray(model.sampled, dtype=np.int64)
        self.d = len(self.sampled)
        # the sampled part as a basic slice (a view, no copy) when it is a prefix
        self._zsel = slice(0, self.d) if np.array_equal(self.sampled, np.arange(self.d)) \
            else self.sampled
        self.checker = checker if checker is not None else EdgeChecker.for_problem(problem)
        if index is None:      # the converging planner: a grid (its radius shrinks)
            index = make_index(self.d, np.asarray(problem.sample_lower)[self.sampled],
                               np.asarray(problem.sample_upper)[self.sampled]) \
                if variant.informed else NearestIndex(self.d)
        self.index = index
        self.world = problem.world
        pos = [int(p) for p in problem.position]
        where = {int(k): j for j, k in enumerate(self.sampled)}
        # positions inside the sampled part: CollisionPoint(z_new) (paper line 6)
        self.point_sel = np.array([where[p] for p in pos]) if all(p in where for p in pos) \
            else None
        self.step, self.radius = float(s.step), float(s.radius)
        self.tree = tree = Tree(problem.start, capacity=1024)
        self.counts = new_counts(nlp is not None, variant.informed,
                                 variant.delayed and s.fallback)
        self.edge_kernel = EdgeKernel.for_planner(self.checker, model)
        self.edges = edges = ClosedFormEdges(model, self.checker, problem.position,
                                             self.counts, tree, self.edge_kernel)
        sampler = Sampler(problem.sample_lower, problem.sample_upper, self.sampled,
                          problem.goal.state, rng, full=variant.full_state,
                          goal_bias=s.goal_bias)
        self.sampler = sampler
        self.parent_kind = SteerKind.FIXED if variant.full_state else self.pff_kind
        self.nlp = None
        self.solver = edges
        if nlp is not None:
            from kinorrt.planners.nlp import NlpEdges    # LAZY: scipy.integrate, .interpolate
            self.nlp = self.solver = NlpEdges(nlp, nlp_mode, model, edges, self.counts,
                                              problem.position, self.parent_kind,
                                              self.pff_kind)
        tol = np.asarray(problem.goal.tolerance, dtype=float)
        mode = SteerKind.FIXED if variant.full_state or \
            np.all(tol[np.asarray(model.free)] == 0) else SteerKind.PFF
        self.goal = GoalEdges(tree, problem.goal, model, mode, self.pff_kind, self.solver,
                              self._improved)
        self.anytime = self.radius_policy = None
        if variant.full_state:
            self.space = FullSpace(sampler, self.sampled, model.n)
        elif variant.informed:
            bounds = CostBounds(model, edges, problem.start, problem.goal)
            free = None if self.point_sel is None else \
                (lambda Z, w=self.world, sel=self.point_sel: w.points_free(Z[:, sel]))
            self.space = InformedSpace(sampler, self.sampled, self.pff_kind, bounds, self.goal,
                                       self.counts, free)
            self.radius_policy = KaramanFrazzoliRadius(sampler.lower, sampler.upper, s.radius,
                                                       self.space.informed_share)
        else:
            self.space = SubspaceSpace(sampler, self.sampled, self.pff_kind)
        if variant.delayed:
            speed = bounded_speed(s.avg_speed, model.A, problem.position, problem.state_lower,
                                  problem.state_upper)
            self.arrival = HeuristicArrival(speed, s.update_every, DelayedUpdate(
                tree, self.goal, edges, self.counts, self.pff_kind))
        else:
            self.arrival = OptimalArrival()
        self.delayed = not self.arrival.optimal
        self._on_growth = self.arrival.on_growth
        self.bound_parent = self.bound_rewire = None
        # fixed-time evaluations are cheaper than the bound; costs on f are not bounded
        if self.arrival.uses_bounds and not (self.nlp is not None and self.nlp.every):
            rows = self.space.parent_rows
            self.bound_parent = ExactCost.for_model(model, rows) or \
                CostBound.for_model(model, rows)
            self.bound_rewire = ExactCost.for_model(model, np.arange(model.n)) or \
                CostBound.for_model(model, np.arange(model.n))
        self.choose_kernel = self.rewire_kernel = None
        if self.nlp is None:
            checker_counts = self.checker.counts
            self.choose_kernel = ChooseKernel.build(model, self.parent_kind, self.bound_parent,
                                                    self.delayed, edges, self.edge_kernel,
                                                    self.counts, checker_counts)
            self.rewire_kernel = RewireKernel.build(model, self.bound_rewire, self.delayed,
                                                    self.counts, checker_counts)
        self.connect = Connect(tree, self.goal, edges, self.solver, self.arrival,
                               self.pff_kind)
        if variant.informed:
            self.anytime = RouteRefine(model, problem, self.checker, tree, self.goal, edges,
                                       self.index, self.connect,
                                       NodeBounds(self.space.bounds, tree, self.sampled,
                                                  self.space),
                                       self.counts, self.sampled)
        self._prune = True
        self._fuse = True
        self._assemble()
        self.history: list[tuple[float, int, float]] = []
        self.iterations = 0
        self.elapsed = 0.0
        self._t0 = None
        self._clock = time.perf_counter      # the current solve's Budget.now
        self._status = None
        self._started = False
        self._report = False      # a new best since the last progress call: report it now

    def _assemble(self) -> None:
        """The ChooseParent and Rewire parts for the current ``prune``."""
        kind, edges, arrival, solver, counts = (self.parent_kind, self.edges, self.arrival,
                                                self.solver, self.counts)
        ck, rk, prune = self.choose_kernel, self.rewire_kernel, self._prune
        target = self.space.parent_target
        if self.nlp is not None and self.nlp.every:
            from kinorrt.planners.nlp import NlpChoose   # LAZY: as NlpEdges
            self.chooser = NlpChoose(self.nlp, edges, kind)
        elif not arrival.optimal and ck is not None:
            self.chooser = KernelChooseAt(ck, arrival)
        elif prune and isinstance(self.bound_parent, ExactCost):
            self.chooser = ExactChoose(kind, edges, arrival, solver, counts, self.bound_parent,
                                       target, ck)
        elif prune and arrival.optimal:
            self.chooser = StagedChoose(kind, edges, arrival, solver, counts,
                                        self.bound_parent, target)
        else:
            self.chooser = PlainChoose(kind, edges, arrival, solver, counts)
        if not arrival.optimal and self.settings.fallback:
            self.chooser = FallbackChoose(self.chooser, PlainChoose(
                kind, edges, OptimalArrival(), solver, counts), counts)
        if prune and rk is not None:
            self.rewirer = KernelRewire(rk, arrival)
        elif prune:
            self.rewirer = PrunedRewire(self.bound_rewire, counts)
        else:
            self.rewirer = AllRewire()
        self._base_chooser = self.chooser
        self._hopeless = self._scored = self._fused = None
        if self.anytime is not None:
            self._scored = getattr(self.index, "within_hopeful", None)
            self.chooser = BoundedChoose(self.chooser, self.anytime.nodes, self.goal, counts)
            self._hopeless = self.chooser.hopeless
            self.rewirer = BoundedRewire(self.rewirer, self.anytime.nodes, self.goal, counts)
            if self._fuse:
                self._fused = FusedStep.build(self)
        self._needs_dist = self.chooser.needs_dist or not arrival.optimal

    @property
    def prune(self) -> bool:
        """Whether ChooseParent and Rewire prune with the cost tests (same tree either way)."""
        return self._prune

    @prune.setter
    def prune(self, on: bool) -> None:
        self._prune = bool(on)
        self._assemble()

    @property
    def fused(self) -> bool:
        """Whether ChooseParent and Rewire run as `kinorrt.planners.fused.FusedStep` (the
        converging planner with the kernels; same tree either way)."""
        return self._fused is not None

    @fused.setter
    def fused(self, on: bool) -> None:
        self._fuse = bool(on)
        self._assemble()

    @property
    def exact_parent(self) -> bool:
        """ChooseParent uses the exact cost test (`kinorrt.planners.exact`)."""
        return isinstance(self._base_chooser, ExactChoose)

    def near_radius(self) -> float:
        """The Near radius at the current tree size."""
        s = self.settings
        n = self.tree.n
        if self.radius_policy is not None:
            return self.radius_policy(n)
        if not s.shrinking_radius or n < 2:
            return self.radius
        return min(self.radius, s.gamma * (math.log(n) / n) ** (1.0 / self.d))

    def _improved(self):
        now = self.elapsed + (self._clock() - self._t0 if self._t0 is not None else 0.0)
        self.history.append((now, self.tree.n, self.goal.best_cost))
        self._report = True

    # ---------------------------------------------------------------- one iteration
    def _iterate(self, limit: int = 1) -> int:
        """One iteration; with `FusedStep` and informed samples waiting, up to ``limit``
        (those that add no node change nothing but the counts). Returns how many ran."""
        fused, space = self._fused, self.space
        if fused is not None:
            best = self.goal.best_cost
            wait = space.waiting() if best < math.inf else None
            if wait is not None and (self.point_sel is None or space.free is not None):
                radius = self.near_radius()     # n and the informed share stay as they are
                if radius <= self.step:
                    its, found = fused.run(wait, radius, best, limit)
                    self.iterations += its
                    if found is not None:
                        z, code, near, hope = found
                        if code == CHOSEN:
                            fused.grow(z, near, hope)
                        else:
                            self._search(z, z, radius, near, hope)
                        return its
                    if its:
                        return its
        self.iterations += 1
        xr, zr = space.sample()
        self._search(xr, zr, self.near_radius())
        return 1

    def _search(self, xr, zr, radius, near=None, hope=None):
        """The iteration of sample (xr, zr) from Near on (``near``, ``hope``: Near's answer
        with branch and bound, when `FusedStep.run` gave it)."""
        tree, step, zsel, space = self.tree, self.step, self._zsel, self.space
        cand = None                  # hope: the positions in cand that branch and bound keeps
        in_grid = False
        if radius <= step:
            # One index query in the common case: if some node lies within the Near radius
            # of the sample, the nearest node is the closest of them, Shrink leaves the
            # sample as it is, and Near(z_new) is that same set.
            best = self.goal.best_cost
            scored = self._scored is not None and best < math.inf
            fused = self._fused
            in_grid = fused is not None     # Near's ids in the grid's answer, q at zr
            if near is not None:
                pass           # from FusedStep.run: EMPTY or SMALL
            elif scored and fused is not None and (self.point_sel is None or
                                                   zr is space.free_z):
                code, near, hope = fused.choose(zr, radius, best)    # (kinorrt.planners.fused)
                if code == CHOSEN:
                    return fused.grow(zr, near, hope)
                if near is None:
                    return      # no candidate left, or none valid (counted)
            elif scored:       # the grid finds the candidates branch and bound leaves
                in_grid = False
                near, hope = self._scored(zr, radius, tree.cost, self.anytime.nodes.go, best)
            else:
                near = self.index.within(zr, radius)
            if len(near):
                if self.point_sel is not None and zr is not space.free_z and \
                        not self.world.point_free(zr[self.point_sel]):
                    self.counts[Count.SAMPLES_REJECTED] += 1
                    return
                cand = near if near.dtype == np.int64 else near.astype(np.int64)
                if scored and not len(hope):
                    self.counts[Count.BNB_PRUNED] += len(cand)
                    self.counts[Count.NO_PARENT] += 1
                    return
                if not scored and self._hopeless is not None and \
                        self._hopeless(cand, tree.cost):
                    self.counts[Count.NO_PARENT] += 1
                    return
                x0 = tree.states[cand]
                xnew, znew = xr, zr
        if cand is None:
            hope = None
            inear = self.index.nearest(zr)
            xn = tree.states[inear]
            xnew, znew = space.extend(xn, xr, xn[zsel], zr, step)
            if self.point_sel is not None and znew is not space.free_z and \
                    not self.world.point_free(znew[self.point_sel]):
                self.counts[Count.SAMPLES_REJECTED] += 1
                return
            if near is not None and znew is zr:
                # Shrink left the sample as it is: Near(z_new) is the empty set found above
                cand = np.array([inear], dtype=np.int64)
            else:
                near = np.asarray(self.index.within(znew, radius), dtype=np.int64)
                cand = near if np.any(near == inear) else np.append(near, inear)
            if self._hopeless is not None and self._hopeless(cand, tree.cost):
                self.counts[Count.NO_PARENT] += 1
                return
            x0 = tree.states[cand]
        dist = None            # sampled distances: for the heuristic times and the staging
        if self._needs_dist:
            t = x0[:, zsel] - znew
            dist = np.sqrt((t * t).sum(axis=1))
        c0 = tree.cost[cand]       # unchanged until the rewires below (i is not in cand)
        c = Candidates(cand, x0, c0, xnew, znew, dist)
        found = self.chooser.choose(c) if hope is None else self.chooser.choose_kept(c, hope)
        if found is None:
            self.counts[Count.NO_PARENT] += 1
            return
        j = found.index
        if hope is not None and in_grid and found.nlp_edge is None:
            # the SMALL batch's parent (Near from the fused step): the rest as the fused step's
            return self._fused.grow_from(zr, len(cand), j, found.batch, found.row)
        i = self.solver.add_node(space.node_state(xnew, found.batch, found.row), found,
                                 int(cand[j]), self.parent_kind, xnew, self.arrival.optimal)
        state = tree.states[i]
        if self.goal.cap < tree.cap:
            self.goal.grow(tree.cap)
        id_ = self.index.add(znew)
        if id_ != i:
            raise UsageError("index", f"returned id {id_} for tree node {i}; expected a "
                                      "NearestIndex-like object numbering its points 0, 1, "
                                      "2, ... in the order they are added")
        anytime = self.anytime
        if anytime is not None:
            anytime.added(i, znew)
        rows = self.rewirer.select(c, j, state, float(tree.cost[i]), self.goal)
        sel = rows.sel
        self.connect(i, state, znew, cand[sel], x0[sel],
                     None if dist is None or self.arrival.optimal else dist[sel], c0[sel],
                     rows)
        if self._on_growth:
            self.arrival.grown(tree.n)
        if anytime is not None:
            anytime.iteration_end()

    # ---------------------------------------------------------------- solve
    def _check_endpoints(self) -> Status | None:
        p = self.problem
        pos = np.asarray(p.position)

        def ok(x):
            return bool(self.world.point_free(np.asarray(x, float)[pos])) and \
                bool(np.all(x >= p.state_lower) and np.all(x <= p.state_upper))
        if not ok(p.start):
            return Status.INVALID_START
        if not ok(p.goal.state):
            return Status.INVALID_GOAL
        return None

    def solve(self, budget: Budget, progress=None) -> Result:
        """Grow the tree until the first budget limit; ``progress(iterations, nodes,
        best_cost)`` is called every PROGRESS_EVERY iterations and after each new best, when
        given."""
        if not isinstance(budget, Budget):
            raise UsageError("budget", f"expected a kinorrt.settings.Budget, got "
                                       f"{type(budget).__name__}")
        self._clock = clock = budget.now        # wall or process CPU time (Budget.clock)
        self._t0 = t0 = clock()
        if not self._started:
            self._started = True
            self._status = self._check_endpoints()
            if self._status is None:
                i = self.index.add(self.tree.states[0][self.sampled])
                if i != 0:
                    raise UsageError("index", f"returned id {i} for the root; expected an "
                                              "empty NearestIndex-like object (ids 0, 1, 2, "
                                              "... in insertion order)")
                self._connect_root()
        if self._status is not None:
            self.elapsed += clock() - t0
            self._t0 = None
            return build_result(self, self._status)
        term = Termination(budget, self, t0)
        tree, goal = self.tree, self.goal
        if self.anytime is not None:
            # time budgets only: refinement under node / iteration budgets stays deterministic
            self.anytime.deadline = term.deadline
            self.anytime.clock = clock
            if not self.anytime.started:
                self.anytime.started = t0
        it = 0
        fused = self._fused is not None
        while not term.check(it):
            it += self._iterate(term.free_run(it, PROGRESS_EVERY if progress else 0)
                                if fused else 1)
            if progress is not None and (it % PROGRESS_EVERY == 0 or self._report):
                self._report = False
                progress(self.iterations, tree.n, goal.best_cost)
        self.arrival.finish()
        for k in (self.choose_kernel, self.rewire_kernel):
            if k is not None:
                k.flush()
        if progress is not None:
            progress(self.iterations, tree.n, goal.best_cost)
        self.elapsed += clock() - t0
        self._t0 = None
        self.history.append((self.elapsed, tree.n, goal.best_cost))
        status = Status.EXACT if goal.best_node >= 0 else Status.TIMEOUT
        return term.annotate(build_result(self, status))

    def _connect_root(self):
        """The start itself may already reach the goal."""
        x = self.tree.states[0]
        self.connect(0, x, x[self.sampled], np.zeros(0, dtype=np.int64), np.zeros((0, len(x))),
                     np.zeros(0), None, RewireRows(np.zeros(0, dtype=np.int64)))
